//! `emslev run`: starts the node processes of one co-simulation run, supervises them, shows
//! progress, and prints the summary from the recorded MCAP. Every run has its own run id and
//! iceoryx2 prefix; whatever it put in /dev/shm or iceoryx2's directories is removed at the end,
//! whether the run succeeded or not.

use crate::{summary_text, usage, ScenarioArgs};
use anyhow::{anyhow, bail, Context, Result};
use emslev_cosim::codec::Encoding;
use emslev_cosim::graph::Graph;
use emslev_cosim::log::Recording;
use emslev_cosim::msg::{progress_topic, Header, ProgressMsg, RECORDER_NODE};
use emslev_cosim::node::{proc_stat, process_is_stopped};
use emslev_cosim::placement::Layout;
use emslev_cosim::transport::iox::{remove_run_files, run_files, validate_run_id, Iceoryx2};
use emslev_cosim::transport::routed::Routed;
use emslev_cosim::transport::zenoh::{Endpoints, Zenoh};
use emslev_cosim::transport::{Receive, StopFlag, Transport, TransportError, WaitStrategy};
use emslev_cosim::Scenario;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use serde_json::json;
use std::collections::HashMap;
use std::path::PathBuf;
use std::process::Stdio;
use std::time::Duration;
use tokio::io::AsyncBufReadExt;

/// `emslev run`
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Scenario.
    #[command(flatten)]
    pub s: ScenarioArgs,
    /// MCAP file to record to.
    #[arg(long, default_value = "run.mcap", value_name = "FILE")]
    pub out: emslev_sys::OutFile,
    /// Run id (default: a fresh one); runs with different ids never see each other.
    #[arg(long, value_name = "ID")]
    pub run_id: Option<String>,
    /// Recorded payload encoding: cdr (Foxglove, ROS 2 tools) or bincode (compact).
    #[arg(long, default_value = "cdr")]
    pub encoding: Encoding,
    /// Chunk compression of the record: lz4 (the fastest run with a record: 0.73× the rate
    /// without one vs 0.64× for zstd, coupled, 4 processes), zstd (files ~35 % smaller) or
    /// none (files ~3× the lz4 size, no faster).
    #[arg(long, default_value = "lz4")]
    pub compression: emslev_cosim::log::Compression,
    /// Pace ticks to the wall clock; overruns are counted and reported.
    #[arg(long)]
    pub realtime: bool,
    /// Stop the run when no tick progress is seen for this long [s].
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS")]
    pub hang_timeout_s: f64,
    /// How nodes wait for input (see `plant-node --help`).
    #[arg(long, default_value = "yield:200", value_name = "STRATEGY")]
    pub wait: WaitStrategy,
    /// Do not start this node: an external process takes its place (e.g.
    /// examples/python/pd_controller.py for `controller`).
    #[arg(long, value_name = "NODE", value_parser = ["controller"])]
    pub external: Option<String>,
    /// `iceoryx2`: one process per node over shared memory (the product); `inproc`: the same
    /// nodes as threads of this process over in-process queues (for comparison and tests).
    #[arg(long, default_value = "iceoryx2", value_name = "TRANSPORT")]
    pub transport: TransportArg,
    /// Plain lockstep: every node takes each input's sample of tick k before tick k. By
    /// default a node runs ahead of a producer by the link's fixed delay (lookahead), waiting
    /// only for the sample it will use; the record is the same either way.
    #[arg(long)]
    pub no_lookahead: bool,
    /// Print the command line of every node process, host by host (`[placement]`), and
    /// exit without running: start the nodes of the other hosts with these.
    #[arg(long)]
    pub print_commands: bool,
    /// The launcher's credentials for the agents of `[placement.hosts]`: a file holding one
    /// line `user:password` (a user of each agent's `--users` file), readable by its owner
    /// only.
    #[arg(long, value_name = "FILE")]
    pub credentials: Option<emslev_sys::InFile>,
    /// The credentials every node of a placed run presents to the others and requires of
    /// them (one line `user:password`, private; the same file on every host). Without it a
    /// run whose other hosts all have agents makes a fresh one per run; a run with nodes
    /// started by hand has unauthenticated links between hosts.
    #[arg(long, value_name = "FILE")]
    pub link_auth: Option<emslev_sys::InFile>,
    /// Serve the run live to Foxglove (its WebSocket protocol; Foxglove: Open connection →
    /// Foxglove WebSocket → ws://ADDR): the record's topics, schemas and CDR encoding,
    /// decimated to --live-rate-hz, simulated time as the clock. ADDR defaults to
    /// 127.0.0.1:8765; another than loopback is printed as a warning. A slow or vanished
    /// client never holds the run back (a client on the same host takes CPU from it:
    /// BENCHMARKS.md).
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = emslev_cosim::live::DEFAULT_ADDR)]
    pub live: Option<String>,
    /// Live view: samples per channel per second of simulated time (events all; the record
    /// stays complete).
    #[arg(long, default_value_t = emslev_cosim::live::DEFAULT_RATE_HZ, value_name = "HZ")]
    pub live_rate_hz: f64,
}

/// The live-view options of `emslev run`, checked: a parsable address that can be listened
/// on now (before any node starts), a positive rate; the warning for a non-loopback address
/// printed.
fn live_options(a: &RunArgs) -> Result<Option<emslev_cosim::live::LiveOptions>> {
    use emslev_cosim::live;
    let Some(text) = &a.live else {
        return Ok(None);
    };
    let addr = live::parse_addr(text).map_err(|e| {
        if std::path::Path::new(text).exists() {
            usage(format!(
                "--live {text}: that is a file, not an address: put --live after the scenario \
                 or write --live={}",
                live::DEFAULT_ADDR
            ))
        } else {
            usage(format!("--live: {e}"))
        }
    })?;
    live::check_rate(a.live_rate_hz).map_err(|e| usage(format!("--live-rate-hz: {e}")))?;
    // Port 0 asks the recorder to pick one: nothing to check.
    if addr.port() != 0 {
        std::net::TcpListener::bind(addr).map_err(|e| {
            usage(format!(
                "--live {addr}: cannot listen there: {} (another live view or program has it; \
                 pick another port, e.g. --live 127.0.0.1:{})",
                emslev_cosim::log::io_text(&e),
                addr.port().wrapping_add(1).max(1024)
            ))
        })?;
    }
    if let Some(w) = live::exposure_warning(&addr) {
        errln!("[launch] {w}");
    }
    Ok(Some(live::LiveOptions {
        addr,
        rate_hz: a.live_rate_hz,
    }))
}

/// The shortest hang timeout [s]: a node reports progress at least twice a second.
const MIN_HANG_TIMEOUT_S: f64 = 1.0;
/// The longest hang timeout [s]: a day.
const MAX_HANG_TIMEOUT_S: f64 = 86_400.0;

/// Transport choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TransportArg {
    /// Processes over iceoryx2 shared memory.
    Iceoryx2,
    /// Threads over in-process queues.
    Inproc,
}

/// Runs every block of a scenario's graph as a thread over the in-process transport, with
/// the recorder, and records to `out` (through `part`, a part file made beside it, when given):
/// the same blocks and the same per-block runner as the processes. `stop` ends the run in
/// order (the record is finished). Returns the wall time and whether `stop` ended it.
pub fn run_inprocess(
    s: &Scenario,
    (out, part): (&std::path::Path, Option<&std::path::Path>),
    (encoding, compression): (Encoding, emslev_cosim::log::Compression),
    run_id: &str,
    lookahead: bool,
    live: Option<emslev_cosim::live::LiveOptions>,
    stop: &StopFlag,
) -> Result<(f64, bool)> {
    use emslev_cosim::node::{NodeError, NodeOptions, NodeReport};
    use emslev_cosim::runner::{run_node, standard_blocks, Clock};
    use emslev_cosim::transport::inproc::InProcess;
    let g = Graph::of(s).map_err(usage)?;
    let blocks = standard_blocks(&g, s).map_err(usage)?;
    let bus = InProcess::new(stop.clone());
    let o = NodeOptions {
        lookahead,
        ..NodeOptions::default()
    };
    let ro = recorder::RecorderOptions {
        out: out.to_path_buf(),
        part: part.map(std::path::Path::to_path_buf),
        encoding,
        compression,
        chunk_s: 0.1,
        run_id: run_id.to_string(),
        scenario_text: None,
        live,
    };
    let start = now();
    let clock = Clock::of(s);
    // A failing block stops the others through this flag, not the caller's (which means a
    // signal).
    let failed = std::sync::atomic::AtomicBool::new(false);
    let results: Vec<(String, Result<NodeReport, NodeError>)> = std::thread::scope(|sc| {
        let g = &g;
        let ro = &ro;
        let failed = &failed;
        let mut hs = Vec::new();
        let (b, st) = (bus.clone(), stop.clone());
        hs.push((
            "recorder".to_string(),
            sc.spawn(move || {
                let r = recorder::run(&b, s, g, &o, ro);
                if r.as_ref().is_err_and(|e| !e.is_stop()) {
                    failed.store(true, std::sync::atomic::Ordering::SeqCst);
                    st.set()
                }
                r
            }),
        ));
        for (i, block) in blocks.into_iter().enumerate() {
            let (b, st) = (bus.clone(), stop.clone());
            hs.push((
                g.blocks[i].name.clone(),
                sc.spawn(move || {
                    let r = run_node(&b, g, i, block, clock, &o);
                    if r.as_ref().is_err_and(|e| !e.is_stop()) {
                        failed.store(true, std::sync::atomic::Ordering::SeqCst);
                        st.set()
                    }
                    r
                }),
            ));
        }
        hs.into_iter()
            .map(|(n, h)| {
                let r = h
                    .join()
                    .unwrap_or_else(|_| Err(NodeError::Panicked { node: n.clone() }));
                (n, r)
            })
            .collect()
    });
    // The first failure is the cause; the others were stopped because of it.
    if let Some((n, e)) = results
        .iter()
        .find_map(|(n, r)| r.as_ref().err().filter(|e| !e.is_stop()).map(|e| (n, e)))
    {
        bail!("in-process {n} failed: {e}");
    }
    let interrupted = stop.is_set() && !failed.load(std::sync::atomic::Ordering::SeqCst);
    if !interrupted {
        if let Some((n, e)) = results
            .iter()
            .find_map(|(n, r)| r.as_ref().err().map(|e| (n, e)))
        {
            bail!("in-process {n} failed: {e}");
        }
    }
    Ok((start.elapsed().as_secs_f64(), interrupted))
}

#[allow(clippy::disallowed_methods)] // wall clock for supervision time-outs and ticks/s
fn now() -> std::time::Instant {
    std::time::Instant::now()
}

/// Holds the run id for this process's life (`emslev_sys::lock`): an exclusive `flock` on
/// `/dev/shm/emslev_<id>.lock` naming the record this run writes. A second `emslev run` (or
/// `replay republish`) with a run id in use, or writing the same record, is refused before it
/// touches anything (exit 2).
fn lock_run_id(run_id: &str, out: Option<&std::path::Path>) -> Result<emslev_sys::lock::RunLock> {
    use emslev_sys::lock::{LockError, RunLock};
    RunLock::acquire(run_id, out).map_err(|e| match e {
        LockError::Io { .. } => anyhow::Error::new(e),
        e => usage(e),
    })
}

/// After the recorder is gone: a part it left (killed, a write error) is kept under the
/// record's name (it reads to its last chunk) or removed when empty.
fn settle(record: emslev_sys::Pending, out: &std::path::Path) {
    if let Err(e) = record.settle() {
        errln!(
            "[launch] the partial record stays beside {}: {e}",
            out.display()
        );
    }
}

fn fresh_run_id() -> String {
    let mut b = [0u8; 6];
    if let Ok(mut f) = std::fs::File::open("/dev/urandom") {
        use std::io::Read;
        let _ = f.read_exact(&mut b);
    }
    let hex: String = b.iter().map(|x| format!("{x:02x}")).collect();
    format!("r{}_{hex}", std::process::id())
}

struct ChildState {
    /// Progress code: graph index or RECORDER_NODE.
    code: u64,
    bin: String,
    pid: i32,
    child: tokio::process::Child,
    status: Option<std::process::ExitStatus>,
    exited_at: Option<std::time::Instant>,
    /// The node's last `error: …` line on stderr: the cause a failure is named by.
    last_error: std::sync::Arc<std::sync::Mutex<Option<String>>>,
}

#[derive(Debug, Clone, Copy, Default)]
struct Progress {
    tick: u64,
    done: bool,
    waiting_since: Option<std::time::Instant>,
    updated: Option<std::time::Instant>,
    overruns: u64,
    written: u64,
}

/// How a run ended.
#[derive(Debug)]
enum Outcome {
    Completed,
    Failed(String),
    Interrupted,
}

fn describe(status: &std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(s)) => format!("signal {s}{}", if s == 9 { " (SIGKILL)" } else { "" }),
        _ => "unknown status".into(),
    }
}

/// Runs the co-simulation; returns the process exit code.
pub fn run(a: RunArgs) -> Result<i32> {
    let s = a.s.load().map_err(usage)?;
    // Nodes report progress every 512 ticks and at least twice a second; on a busy host a
    // node may wait its turn for a few hundred milliseconds: a shorter timeout stops healthy
    // runs. A day at most (the nodes' input timeout is three of them).
    if !(a.hang_timeout_s.is_finite()
        && (MIN_HANG_TIMEOUT_S..=MAX_HANG_TIMEOUT_S).contains(&a.hang_timeout_s))
    {
        return Err(usage(format!(
            "--hang-timeout-s = {:?}: from {MIN_HANG_TIMEOUT_S} s (nodes report progress twice a second; a shorter timeout stops healthy runs) to {MAX_HANG_TIMEOUT_S} s",
            a.hang_timeout_s
        )));
    }
    let run_id = a.run_id.clone().unwrap_or_else(fresh_run_id);
    validate_run_id(&run_id).map_err(usage)?;
    let layout = placement(&a, &s)?;
    if a.print_commands {
        print_commands(&a, &s, &run_id, layout.as_deref())?;
        return Ok(0);
    }
    if layout.is_some() && a.transport == TransportArg::Inproc {
        return Err(usage(
            "[placement] puts nodes on other hosts: that needs --transport iceoryx2",
        ));
    }
    let creds = match (s.placement.hosts.keys().next(), &a.credentials) {
        (_, Some(p)) => Some(
            emslev_cosim::agent::read_credentials(p)
                .map_err(|e| usage(format!("--credentials {e}")))?,
        ),
        (Some(h), None) if layout.is_some() => {
            return Err(usage(format!(
                "host {h} has an agent ([placement.hosts.{h}]): give --credentials FILE (one line user:password that the agent's --users file holds)"
            )))
        }
        _ => None,
    };
    if let Some(f) = &a.link_auth {
        emslev_cosim::agent::read_credentials(f).map_err(|e| usage(format!("--link-auth {e}")))?;
    }
    let live = live_options(&a)?;
    if a.transport == TransportArg::Inproc {
        if a.external.is_some() {
            return Err(usage("--external needs --transport iceoryx2"));
        }
        if a.realtime {
            return Err(usage("--realtime needs --transport iceoryx2"));
        }
    }
    // The run id and the record: locked, checked (not the scenario, not another live run's
    // record, a regular file) and a private part made beside it, before anything starts —
    // whatever the transport.
    let _lock = lock_run_id(&run_id, Some(&a.out))?;
    let (_, record) = emslev_sys::Output::create_record(&a.out, "--out").map_err(usage)?;
    let part = record.part_path();
    if a.transport == TransportArg::Inproc {
        // Ctrl-C, SIGTERM, SIGHUP: the blocks stop in order, the record is finished and renamed.
        let stop = StopFlag::on_signals()?;
        let format = (a.encoding, a.compression);
        let r = run_inprocess(
            &s,
            (&a.out, Some(&part)),
            format,
            &run_id,
            !a.no_lookahead,
            live,
            &stop,
        );
        settle(record, &a.out);
        let (wall, interrupted) = r?;
        let outcome = if interrupted {
            Outcome::Interrupted
        } else {
            Outcome::Completed
        };
        return report(&a, &s, &run_id, outcome, wall, 0);
    }
    // Zenoh (a placed run) refuses tokio's current-thread scheduler: one worker then.
    let rt = match layout {
        None => tokio::runtime::Builder::new_current_thread(),
        Some(_) => {
            let mut b = tokio::runtime::Builder::new_multi_thread();
            b.worker_threads(1);
            b
        }
    }
    .enable_all()
    .build()?;
    // From here a signal stops the run in order (supervise watches the flag), also one that
    // comes while the nodes are starting.
    let interrupt = StopFlag::on_signals()?;
    // A private directory (exactly 0700 whatever the umask, created exclusively under a random
    // name) for the resolved scenario: nobody else can enter it, so nothing in it is swapped.
    let work = emslev_sys::dir::PrivateDir::new(&format!("emslev-{run_id}-"))
        .context("creating the run's private temporary directory")?;
    let resolved = work
        .write_file("scenario.toml", s.to_toml().as_bytes())
        .context("writing the run's resolved scenario")?;
    emslev_sys::read::declare_input(&resolved);
    // The links between hosts: the user's credentials, or a fresh pair for this run when
    // every other host has an agent (which hands it to its nodes), or none.
    let link = match (&layout, &a.link_auth) {
        (None, _) => None,
        (Some(_), Some(f)) => Some((
            f.0.clone(),
            emslev_cosim::agent::read_credentials(f).map_err(usage)?,
        )),
        (Some(l), None) => {
            let by_hand: Vec<&str> = l
                .hosts()
                .into_iter()
                .filter(|h| *h != l.launcher_host && !s.placement.hosts.contains_key(*h))
                .collect();
            if by_hand.is_empty() {
                let c = emslev_cosim::agent::Credentials::random("emslev-run")
                    .map_err(|e| anyhow!(e))?;
                let f = work.path().join("link-auth");
                c.write_private(&f).map_err(|e| anyhow!(e))?;
                Some((f, c))
            } else {
                errln!(
                    "[launch] warning: the Zenoh links to host{} {} are not authenticated (give --link-auth FILE, the same file on every host, or run an agent there)",
                    if by_hand.len() == 1 { "" } else { "s" },
                    by_hand.join(", ")
                );
                None
            }
        }
    };
    let auth = RunAuth {
        agents: creds,
        link,
    };
    let result = rt.block_on(supervise(
        &a,
        &s,
        &run_id,
        (&resolved, &part),
        layout,
        &auth,
        &interrupt,
    ));
    // The recorder renames its part when it finishes; one it left (killed, or a write error)
    // is kept under the record's name or removed when empty.
    settle(record, &a.out);
    // Clean up, success or not: nothing of this run stays in /dev/shm or iceoryx2's dirs.
    let removed = remove_run_files(&run_id).unwrap_or_default();
    let left = run_files(&run_id);
    drop(work);
    if !left.is_empty() {
        errln!(
            "[launch] warning: could not remove {} file(s) of run {run_id}: {:?}",
            left.len(),
            left
        );
    }
    tracing::debug!("removed {} file(s) of run {run_id}", removed.len());
    let (outcome, wall_s, overruns) = result?;
    report(&a, &s, &run_id, outcome, wall_s, overruns)
}

async fn supervise(
    a: &RunArgs,
    s: &Scenario,
    run_id: &str,
    (resolved, part): (&std::path::Path, &std::path::Path),
    layout: Option<std::sync::Arc<Layout>>,
    auth: &RunAuth,
    interrupt: &StopFlag,
) -> Result<(Outcome, f64, u64)> {
    let (creds, link) = (auth.agents.as_ref(), auth.link.as_ref());
    let exe = std::env::current_exe()?;
    let dir = exe
        .parent()
        .ok_or_else(|| anyhow!("no directory of {}", exe.display()))?
        .to_path_buf();
    let g = Graph::of(s).map_err(usage)?;
    // (progress code, instance, binary): the recorder first, then every block of the graph.
    let mut roles: Vec<(u64, String, String)> =
        vec![(RECORDER_NODE, "recorder".into(), "recorder".into())];
    // Node processes an agent starts on their host.
    let mut remote: Vec<Remote> = Vec::new();
    // One process per entry of the graph's processes (a `[processes]` group runs its blocks in
    // one).
    for p in &g.processes {
        let b = &g.blocks[p.members[0]];
        if a.external.as_deref() == Some(b.kind.as_str()) {
            errln!(
                "[launch] waiting for the external {}: python3 examples/python/pd_controller.py --run-id {run_id} --scenario {}",
                b.kind,
                resolved.display()
            );
            continue;
        }
        if let Some(l) = &layout {
            let host = l
                .party(&p.name)
                .map_or(l.launcher_host.as_str(), |q| l.parties[q].host.as_str());
            if host != l.launcher_host && s.placement.hosts.contains_key(host) {
                remote.push(Remote {
                    process: p.name.clone(),
                    host: host.to_string(),
                    bin: format!("{}-node", b.kind),
                    code: p.code(),
                    status: None,
                    last_error: None,
                });
                continue;
            }
            if host != l.launcher_host {
                errln!(
                    "[launch] {} runs on host {host}: start it there with\n    {}",
                    p.name,
                    shell_line(&node_command(
                        a,
                        run_id,
                        &format!("{}-node", b.kind),
                        &p.name
                    ))
                );
                continue;
            }
        }
        roles.push((p.code(), p.name.clone(), format!("{}-node", b.kind)));
    }
    let paced = g.instances_of("plant").next().map(|i| i as u64);

    // The launcher is an iceoryx2 node too: it watches /progress.
    let stop = StopFlag::new();
    let iox = Iceoryx2::new(run_id, "launch", stop.clone(), WaitStrategy::Sleep).map_err(|e| {
        match e {
            // Another user's files: refused before anything starts.
            TransportError::NotOurs(_) => usage(e),
            e => anyhow!("{e}"),
        }
    })?;
    // A placed run: the launcher reads the progress of the other hosts' nodes over Zenoh.
    let (bus, mut progress_sub): (LauncherBus, Box<dyn Receive<ProgressMsg>>) = match &layout {
        None => {
            let sub = iox
                .subscriber(&progress_topic())
                .map_err(|e| anyhow!("{e}"))?;
            (LauncherBus::Local(iox), Box::new(sub))
        }
        Some(l) => {
            let me = l.launcher;
            let (listen, connect) = l.endpoints(me);
            let z = Zenoh::new(
                run_id,
                emslev_cosim::placement::LAUNCHER,
                stop.clone(),
                WaitStrategy::Sleep,
                &Endpoints {
                    listen,
                    connect,
                    link_auth: link.map(|(f, _)| f.clone()),
                },
            )
            .map_err(|e| anyhow!("{e}"))?;
            let r = Routed::new(iox, Some(z), l.clone(), me);
            let sub = r
                .subscriber(&progress_topic())
                .map_err(|e| anyhow!("{e}"))?;
            (LauncherBus::Placed(Box::new(r)), Box::new(sub))
        }
    };

    let mut children: Vec<ChildState> = Vec::new();
    let wait = match a.wait {
        WaitStrategy::Sleep => "sleep".to_string(),
        WaitStrategy::BusyPoll => "busy".to_string(),
        WaitStrategy::YieldThenSleep { spin_us } => format!("yield:{spin_us}"),
    };
    let input_timeout_s = (a.hang_timeout_s * 3.0).max(30.0);
    // The agents start their hosts' nodes first (they wait at the start barrier for ours).
    let mut agents = if remote.is_empty() {
        None
    } else {
        let list: Vec<(String, String)> = s
            .placement
            .hosts
            .iter()
            .filter(|(h, _)| remote.iter().any(|r| r.host == **h))
            .map(|(h, x)| (h.clone(), x.agent.clone()))
            .collect();
        let c = emslev_cosim::agent::AgentClient::connect(run_id, &list, creds)
            .map_err(|e| anyhow!(e))?;
        let text = s.to_toml();
        for r in &remote {
            let req = emslev_cosim::agent::StartRequest {
                run_id: run_id.to_string(),
                scenario: text.clone(),
                process: r.process.clone(),
                wait: wait.clone(),
                input_timeout_s,
                no_lookahead: a.no_lookahead,
                link_auth: link.map(|(_, c)| format!("{}:{}", c.user, c.password())),
            };
            let pid = c
                .start(&r.host, &req, Duration::from_secs(10))
                .map_err(|e| anyhow!("starting {} on host {}: {e}", r.process, r.host))?;
            errln!(
                "[launch] the agent on host {} started {} pid {pid} (run {run_id})",
                r.host,
                r.bin
            );
        }
        Some(c)
    };
    for (code, name, bin) in &roles {
        let path = dir.join(bin);
        if !path.exists() {
            bail!(
                "{} not found next to {} (build the workspace: cargo build --release --workspace)",
                path.display(),
                exe.display()
            );
        }
        let mut cmd = tokio::process::Command::new(&path);
        cmd.arg("--scenario")
            .arg(resolved)
            .args(["--run-id", run_id, "--wait", &wait]);
        cmd.args(["--input-timeout-s", &format!("{input_timeout_s}")]);
        // A killed launcher: its nodes notice and stop in order.
        cmd.args(["--launcher-pid", &std::process::id().to_string()]);
        if let Some((f, _)) = link {
            cmd.arg("--link-auth").arg(f);
        }
        if let Some(x) = &a.external {
            // Another program in that node's place takes no part in the start handshake.
            cmd.args(["--external", x]);
        }
        if *code != RECORDER_NODE {
            cmd.args(["--instance", name]);
            if a.no_lookahead {
                cmd.arg("--no-lookahead");
            }
        }
        if *code == RECORDER_NODE {
            cmd.arg("--out")
                .arg(&a.out)
                .arg("--part")
                .arg(part)
                .args(["--encoding", a.encoding.message_encoding()])
                .arg("--compression")
                .arg(a.compression.to_string());
            if let Some(p) = &a.s.scenario {
                cmd.arg("--attach").arg(p);
            }
            // Checked by live_options before anything started.
            if let Some(l) = a.live.as_deref() {
                cmd.arg("--live")
                    .arg(l)
                    .arg("--live-rate-hz")
                    .arg(format!("{}", a.live_rate_hz));
            }
        }
        if Some(*code) == paced && a.realtime {
            cmd.arg("--realtime");
        }
        cmd.stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .kill_on_drop(true);
        let last_error = std::sync::Arc::new(std::sync::Mutex::new(None));
        let mut child = cmd
            .spawn()
            .with_context(|| format!("starting {}", path.display()))?;
        let pid = child.id().map(|p| p as i32).unwrap_or(-1);
        errln!("[launch] started {bin} pid {pid} (run {run_id})");
        if let Some(err) = child.stderr.take() {
            let name = name.clone();
            let last = last_error.clone();
            tokio::spawn(async move {
                let mut lines = tokio::io::BufReader::new(err).lines();
                while let Ok(Some(l)) = lines.next_line().await {
                    if let Some(e) = error_of(&l) {
                        if let Ok(mut g) = last.lock() {
                            *g = Some(e.to_string());
                        }
                    }
                    errln!("[{name}] {l}");
                }
            });
        }
        children.push(ChildState {
            code: *code,
            bin: bin.clone(),
            pid,
            child,
            status: None,
            exited_at: None,
            last_error,
        });
    }

    let start = now();
    let mut prog: HashMap<u64, Progress> = HashMap::new();
    let mut last_advance = now();
    let mut max_tick: u64 = 0;
    let mut last_print = now();
    let mut rate_mark = (now(), 0u64);
    let mut rate = 0.0;
    let total = s.ticks();
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut interval = tokio::time::interval(Duration::from_millis(50));
    let mut outcome: Option<Outcome> = None;
    let mut failed_child: Option<u64> = None;
    let mut failed_remote: Option<usize> = None;
    // CPU seconds of each node when the run last advanced (slow vs stuck).
    let mut cpu_at_advance: HashMap<u64, f64> = HashMap::new();
    loop {
        interval.tick().await;
        // SIGINT, SIGTERM, SIGHUP (a closed terminal): the run stops in order.
        if interrupt.is_set() {
            outcome.get_or_insert(Outcome::Interrupted);
        }
        let mut advanced = false;
        while let Ok(Some(p)) = progress_sub.try_recv() {
            let e = prog.entry(p.node).or_default();
            let t = now();
            if p.header.flags & Header::WAITING != 0 {
                e.waiting_since.get_or_insert(t);
            } else {
                e.waiting_since = None;
                e.tick = e.tick.max(p.header.tick);
            }
            e.done |= p.header.is_final();
            e.updated = Some(t);
            e.overruns = e.overruns.max(p.overruns);
            e.written = e.written.max(p.written);
            if p.header.tick > max_tick && p.header.flags & Header::WAITING == 0 {
                max_tick = p.header.tick;
                last_advance = t;
                advanced = true;
            }
        }
        if advanced || cpu_at_advance.is_empty() {
            cpu_at_advance = children
                .iter()
                .filter_map(|c| proc_stat(c.pid).map(|(_, cpu)| (c.code, cpu)))
                .collect();
        }
        for c in children.iter_mut().filter(|c| c.status.is_none()) {
            if let Ok(Some(st)) = c.child.try_wait() {
                c.status = Some(st);
                c.exited_at = Some(now());
                if outcome.is_none() && !st.success() {
                    failed_child = Some(c.code);
                    let tick = prog.get(&c.code).map_or(max_tick, |p| p.tick).max(max_tick);
                    outcome = Some(Outcome::Failed(format!(
                        "{} {} ({}) near tick {tick} (t = {:.6} s)",
                        c.bin,
                        if st.code() == Some(3) {
                            "was stopped"
                        } else {
                            "failed"
                        },
                        describe(&st),
                        tick as f64 * s.sim.tick_s
                    )));
                }
            }
        }
        if let Some(c) = &agents {
            for (i, fail) in absorb(c, &mut remote) {
                if outcome.is_none() {
                    let tick = prog
                        .get(&remote[i].code)
                        .map_or(max_tick, |p| p.tick)
                        .max(max_tick);
                    failed_remote = Some(i);
                    outcome = Some(Outcome::Failed(format!(
                        "{fail} near tick {tick} (t = {:.6} s)",
                        tick as f64 * s.sim.tick_s
                    )));
                }
            }
        }
        if children.iter().all(|c| c.status.is_some()) && remote.iter().all(|r| r.status.is_some())
        {
            break;
        }
        // Before the first progress report the nodes are still starting (and waiting for each
        // other at the start barrier): allow at least 30 s for that.
        let limit = if max_tick == 0 {
            // A placed run waits for nodes someone starts by hand on other hosts: the nodes'
            // own start barrier (30 s) names the missing ones first.
            a.hang_timeout_s
                .max(if layout.is_some() { 40.0 } else { 30.0 })
        } else {
            a.hang_timeout_s
        };
        let stalled_s = last_advance.elapsed().as_secs_f64();
        // Slow is not stuck: a running node that is not waiting for input and burns CPU is
        // computing (a huge `sim.substeps`, a loaded host), and one in uninterruptible sleep
        // (state D: the recorder's write held up by a slow disk) is waiting for the host; either
        // gets up to three hang timeouts.
        let computing = stalled_s > limit && stalled_s < 3.0 * limit && {
            let now: Vec<(u64, char, f64)> = children
                .iter()
                .filter(|c| c.status.is_none())
                .filter(|c| prog.get(&c.code).is_none_or(|p| p.waiting_since.is_none()))
                .filter_map(|c| proc_stat(c.pid).map(|(st, cpu)| (c.code, st, cpu)))
                .collect();
            now.iter().any(|(code, st, cpu)| {
                *st == 'D'
                    || cpu_at_advance
                        .get(code)
                        .is_some_and(|before| cpu - before > 0.25 * stalled_s)
            })
        };
        if outcome.is_none() && stalled_s > limit && !computing {
            // Blame a node that exited early, else a running one that is not waiting for input.
            let early = children.iter().find(|c| {
                c.status.is_some_and(|st| st.success())
                    && !prog.get(&c.code).is_some_and(|p| p.done)
            });
            // An external process in a node's place that never attached: say so, not "hung".
            let absent = a.external.as_deref().filter(|_| max_tick == 0).filter(|x| {
                g.blocks.iter().filter(|b| b.kind == *x).all(|b| {
                    b.outputs.iter().all(|p| {
                        emslev_cosim::transport::iox::publishers_of(
                            bus.iox().node(),
                            &p.topic,
                            p.kind,
                        )
                        .is_ok_and(|n| n == 0)
                    })
                })
            });
            let msg = if let Some(x) = absent {
                format!(
                    "no {x} attached: the external {x} never connected to run {run_id} within {limit:.1} s (start it with the same --run-id, e.g. python3 examples/python/pd_controller.py --run-id {run_id} --scenario {})",
                    a.s.scenario.as_deref().unwrap_or(resolved).display()
                )
            } else if let Some(c) = early {
                format!(
                    "{} exited early (exit status 0) at tick {}; the run stalled",
                    c.bin,
                    prog.get(&c.code).map_or(0, |p| p.tick)
                )
            } else {
                let running: Vec<&ChildState> =
                    children.iter().filter(|c| c.status.is_none()).collect();
                // A stopped process (SIGSTOP, a debugger) is the one; else one that is not
                // waiting for input.
                let stuck = running
                    .iter()
                    .find(|c| process_is_stopped(c.pid))
                    .or_else(|| {
                        running
                            .iter()
                            .find(|c| prog.get(&c.code).is_none_or(|p| p.waiting_since.is_none()))
                    })
                    .or(running.first());
                match stuck {
                    Some(c) => format!(
                        "{} hung: no tick progress for {:.1} s (last tick {max_tick}, t = {:.6} s){}",
                        c.bin,
                        limit,
                        max_tick as f64 * s.sim.tick_s,
                        if process_is_stopped(c.pid) {
                            "; the process is stopped (SIGSTOP or a debugger)"
                        } else {
                            ""
                        }
                    ),
                    None => format!("no tick progress for {:.1} s at tick {max_tick}", limit),
                }
            };
            outcome = Some(Outcome::Failed(msg));
        }
        if let Some(o) = &outcome {
            if !matches!(o, Outcome::Completed) {
                stop_all(&mut children).await;
                break;
            }
        }
        // Progress on stderr: simulated time, ticks/s, ETA.
        if rate_mark.0.elapsed().as_secs_f64() >= 1.0 {
            rate =
                (max_tick.saturating_sub(rate_mark.1)) as f64 / rate_mark.0.elapsed().as_secs_f64();
            rate_mark = (now(), max_tick);
        }
        let every = if tty { 0.2 } else { 5.0 };
        if last_print.elapsed().as_secs_f64() >= every && start.elapsed().as_secs_f64() > 1.0 {
            last_print = now();
            let eta = if rate > 0.0 {
                format!("{:.0} s", total.saturating_sub(max_tick) as f64 / rate)
            } else {
                "-".into()
            };
            let line = format!(
                "[launch] sim {:.3}/{:.3} s | {:.0} ticks/s | ETA {eta}",
                max_tick as f64 * s.sim.tick_s,
                total as f64 * s.sim.tick_s,
                rate
            );
            if tty {
                err!("\r{line}   ");
            } else {
                errln!("{line}");
            }
        }
    }
    if tty {
        errln!();
    }
    // The agents stop what still runs of this run on their hosts; their reports follow.
    if let Some(c) = agents.as_mut() {
        c.release();
        let until = now() + Duration::from_secs(7);
        // (Not past a lost link: no report can come then.)
        while remote.iter().any(|r| r.status.is_none()) && now() < until && c.reachable() {
            absorb(c, &mut remote);
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        for r in remote.iter().filter(|r| r.status.is_none()) {
            errln!(
                "[launch] warning: no word of {} on host {} after the run",
                r.process,
                r.host
            );
        }
    }
    drop(agents);
    // Let the log forwarders drain.
    tokio::time::sleep(Duration::from_millis(50)).await;
    // A node that failed is named with its own words.
    if let (Some(Outcome::Failed(m)), Some(code)) = (&mut outcome, failed_child) {
        let cause = children
            .iter()
            .find(|c| c.code == code)
            .and_then(|c| c.last_error.lock().ok().and_then(|g| g.clone()));
        if let Some(cause) = cause {
            m.push_str(": ");
            m.push_str(&emslev_cosim::scenario::cut(&cause, 300));
        }
    }
    if let (Some(Outcome::Failed(m)), Some(i)) = (&mut outcome, failed_remote) {
        if let Some(cause) = &remote[i].last_error {
            m.push_str(": ");
            m.push_str(&emslev_cosim::scenario::cut(cause, 300));
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let overruns = paced.and_then(|p| prog.get(&p)).map_or(0, |p| p.overruns);
    drop(progress_sub);
    drop(bus);
    let outcome = match outcome {
        Some(o) => o,
        None => {
            let failed: Vec<String> = children
                .iter()
                .filter(|c| !c.status.is_some_and(|st| st.success()))
                .map(|c| {
                    format!(
                        "{} ({})",
                        c.bin,
                        c.status.as_ref().map_or("running".into(), describe)
                    )
                })
                .collect();
            if failed.is_empty() {
                Outcome::Completed
            } else {
                Outcome::Failed(failed.join(", "))
            }
        }
    };
    Ok((outcome, wall, overruns))
}

/// A placed run's secrets: the launcher's credentials for the agents, and the run's link
/// credentials (file, pair) that every node's Zenoh session presents and requires.
struct RunAuth {
    agents: Option<emslev_cosim::agent::Credentials>,
    link: Option<(PathBuf, emslev_cosim::agent::Credentials)>,
}

/// The cause in a node's stderr line: `error: …` (argument errors) or a tracing line
/// `… ERROR node: …`.
fn error_of(l: &str) -> Option<String> {
    l.strip_prefix("error: ")
        .or_else(|| {
            l.find(" ERROR ").map(|i| {
                let rest = &l[i + 7..];
                rest.split_once(": ").map_or(rest, |x| x.1)
            })
        })
        .map(String::from)
}

/// A node process an agent started on another host.
struct Remote {
    process: String,
    host: String,
    bin: String,
    /// Its progress code.
    code: u64,
    /// How it ended (`None`: running).
    status: Option<String>,
    /// The last error line it wrote.
    last_error: Option<String>,
}

/// Takes the agents' reports: prints the remote nodes' lines, notes their ends; returns the
/// failures as `(remote index, text)`.
fn absorb(c: &emslev_cosim::agent::AgentClient, remote: &mut [Remote]) -> Vec<(usize, String)> {
    use emslev_cosim::agent::Event;
    let mut fails = Vec::new();
    for (host, e) in c.events() {
        match e {
            Event::Line { process, line } => {
                errln!("[{process}@{host}] {line}");
                if let Some(r) = remote
                    .iter_mut()
                    .find(|r| r.host == host && r.process == process)
                {
                    if let Some(e) = error_of(&line) {
                        r.last_error = Some(e);
                    }
                }
            }
            Event::Exit {
                process,
                code,
                status,
            } => {
                if let Some(i) = remote
                    .iter()
                    .position(|r| r.host == host && r.process == process && r.status.is_none())
                {
                    let r = &mut remote[i];
                    if code != Some(0) {
                        fails.push((
                            i,
                            format!(
                                "{} on host {host} {} ({status})",
                                r.bin,
                                if code == Some(3) {
                                    "was stopped"
                                } else {
                                    "failed"
                                }
                            ),
                        ));
                    }
                    r.status = Some(status);
                }
            }
            Event::AgentGone => {
                for (i, r) in remote.iter_mut().enumerate() {
                    if r.host == host && r.status.is_none() {
                        fails.push((
                            i,
                            format!(
                                "the agent on host {host} is gone (stopped, or the link to it is down) while {} ran",
                                r.bin
                            ),
                        ));
                        r.status = Some("agent gone".into());
                    }
                }
            }
        }
    }
    fails
}

/// The launcher's buses: iceoryx2, and Zenoh too in a placed run.
enum LauncherBus {
    Local(Iceoryx2),
    Placed(Box<Routed>),
}

impl LauncherBus {
    fn iox(&self) -> &Iceoryx2 {
        match self {
            LauncherBus::Local(i) => i,
            LauncherBus::Placed(r) => r.local(),
        }
    }
}

/// The layout of a scenario whose `[placement]` puts nodes on other hosts (`None`: all here).
fn placement(a: &RunArgs, s: &Scenario) -> Result<Option<std::sync::Arc<Layout>>> {
    if !s.placement.is_distributed() {
        return Ok(None);
    }
    if a.external.is_some() {
        return Err(usage("--external cannot be combined with [placement]"));
    }
    let g = Graph::of(s).map_err(usage)?;
    let l = Layout::of(s, &g, true).map_err(usage)?;
    Ok(Some(std::sync::Arc::new(l)))
}

/// The command line that starts node process `name` (binary `bin`) of this run on any host:
/// the user's scenario file and overrides (each host needs the same file), the run id.
fn node_command(a: &RunArgs, run_id: &str, bin: &str, name: &str) -> Vec<String> {
    let mut v = vec![bin.to_string()];
    if let Some(p) = &a.s.scenario {
        v.extend(["--scenario".into(), p.display().to_string()]);
    }
    for o in &a.s.set {
        v.extend(["--set".into(), o.clone()]);
    }
    v.extend(["--run-id".into(), run_id.into()]);
    if bin != "recorder" {
        v.extend(["--instance".into(), name.into()]);
        if a.no_lookahead {
            v.push("--no-lookahead".into());
        }
    } else {
        v.extend(["--out".into(), a.out.display().to_string()]);
        v.extend(["--encoding".into(), a.encoding.message_encoding().into()]);
        v.extend(["--compression".into(), a.compression.to_string()]);
        if let Some(l) = &a.live {
            v.extend([
                "--live".into(),
                l.clone(),
                "--live-rate-hz".into(),
                format!("{}", a.live_rate_hz),
            ]);
        }
    }
    v.extend([
        "--input-timeout-s".into(),
        format!("{}", (a.hang_timeout_s * 3.0).max(30.0)),
    ]);
    if let Some(f) = &a.link_auth {
        v.extend(["--link-auth".into(), f.display().to_string()]);
    }
    v
}

/// One command line as a shell would take it (arguments quoted where needed).
fn shell_line(v: &[String]) -> String {
    v.iter()
        .map(|x| {
            if !x.is_empty()
                && x.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_./:=+@%,".contains(c))
            {
                x.clone()
            } else {
                format!("'{}'", x.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// `emslev run --print-commands`: every node process's command line, host by host.
fn print_commands(a: &RunArgs, s: &Scenario, run_id: &str, layout: Option<&Layout>) -> Result<()> {
    let g = Graph::of(s).map_err(usage)?;
    let launcher_host = layout.map_or(s.placement.launcher.as_str(), |l| l.launcher_host.as_str());
    let host_of = |name: &str| -> String {
        layout
            .and_then(|l| l.party(name).map(|q| l.parties[q].host.clone()))
            .unwrap_or_else(|| launcher_host.to_string())
    };
    let mut lines: Vec<(String, String)> = vec![(
        launcher_host.to_string(),
        shell_line(&node_command(a, run_id, "recorder", "recorder")),
    )];
    for p in &g.processes {
        let bin = format!("{}-node", g.blocks[p.members[0]].kind);
        lines.push((
            host_of(&p.name),
            shell_line(&node_command(a, run_id, &bin, &p.name)),
        ));
    }
    let hosts: Vec<String> = match layout {
        Some(l) => l.hosts().into_iter().map(String::from).collect(),
        None => vec![launcher_host.to_string()],
    };
    for h in hosts {
        outln!(
            "# host {h}{}",
            if h == launcher_host {
                " (the launcher's)"
            } else {
                ""
            }
        );
        for (_, l) in lines.iter().filter(|(x, _)| *x == h) {
            outln!("{l}");
        }
    }
    Ok(())
}

/// SIGTERM to every running node (the recorder closes its file), SIGKILL after 5 s.
async fn stop_all(children: &mut [ChildState]) {
    for c in children.iter().filter(|c| c.status.is_none()) {
        let _ = kill(Pid::from_raw(c.pid), Signal::SIGTERM);
    }
    let deadline = now() + Duration::from_secs(5);
    loop {
        for c in children.iter_mut().filter(|c| c.status.is_none()) {
            if let Ok(Some(st)) = c.child.try_wait() {
                c.status = Some(st);
            }
        }
        if children.iter().all(|c| c.status.is_some()) {
            return;
        }
        if now() > deadline {
            for c in children.iter_mut().filter(|c| c.status.is_none()) {
                errln!("[launch] {} did not stop on SIGTERM; killing it", c.bin);
                let _ = c.child.start_kill();
                let _ = c.child.wait().await;
            }
            return;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn report(
    a: &RunArgs,
    s: &Scenario,
    run_id: &str,
    outcome: Outcome,
    wall_s: f64,
    overruns: u64,
) -> Result<i32> {
    let rec = emslev_cosim::replay::stream_summary(&a.out, Some(s));
    let mut v = json!({"run_id": run_id, "mcap": a.out.display().to_string(), "wall_s": wall_s});
    let mut text = String::new();
    let mut record_ok = false;
    match &rec {
        Ok(st) => {
            let r = &st.rec;
            let ticks = st.states as f64;
            if let Some(summary) = &st.metrics {
                text += &summary_text(summary, s.magnet.target_gap_m);
                v["summary"] = serde_json::to_value(summary)?;
            }
            let g = Graph::of(s).map_err(usage)?;
            text += &format!(
                "  latency            {}\n",
                g.describe_latency(s.sim.tick_s)
            );
            text += &format!("  run                {run_id}: {} ticks in {:.3} s wall = {:.0} ticks/s ({:.3}× real time)\n", st.states, wall_s, ticks / wall_s, ticks * s.sim.tick_s / wall_s);
            if a.realtime {
                text += &format!("  realtime overruns  {overruns}\n");
            }
            text += &format!(
                "  record             {}{}\n",
                a.out.display(),
                if r.recovered {
                    " (recovered: file was cut short)"
                } else {
                    ""
                }
            );
            for (topic, n) in r.counts() {
                text += &format!("    {topic:<22} {n} messages\n");
            }
            for c in &r.corrupt {
                text += &format!("  CORRUPT (skipped): {c}\n");
            }
            for p in &st.problems {
                text += &format!("  INCONSISTENT: {p}\n");
            }
            record_ok = st.states > 0 && r.corrupt.is_empty() && !r.recovered;
            v["counts"] = serde_json::to_value(r.counts())?;
            v["ticks_per_s"] = json!(ticks / wall_s);
            v["overruns"] = json!(overruns);
            v["loop_delay_s"] = json!((g.loop_delay_ticks() as f64 + 0.5) * s.sim.tick_s);
        }
        Err(e) => text += &format!("  no record: {e}\n"),
    }
    // A run whose record is missing, unreadable or incomplete never reports success.
    let outcome = match outcome {
        Outcome::Completed if !record_ok => Outcome::Failed(match &rec {
            Err(e) => format!("the record cannot be read: {e}"),
            Ok(st) if st.states == 0 => {
                format!("the record {} holds no plant state", a.out.display())
            }
            Ok(_) => format!("the record {} is incomplete or corrupt", a.out.display()),
        }),
        o => o,
    };
    let code = match &outcome {
        Outcome::Completed => 0,
        Outcome::Failed(_) => 1,
        Outcome::Interrupted => 130,
    };
    v["outcome"] = json!(match &outcome {
        Outcome::Completed => "completed".to_string(),
        Outcome::Failed(m) => format!("failed: {m}"),
        Outcome::Interrupted => "interrupted".to_string(),
    });
    if a.s.json {
        outln!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        out!("{text}");
    }
    match outcome {
        Outcome::Completed => {}
        Outcome::Failed(m) => errln!("error: run {run_id} failed: {m}"),
        Outcome::Interrupted => {
            errln!("error: run {run_id} interrupted; the record holds everything received so far")
        }
    }
    Ok(code)
}

/// `emslev clean --run-id ID`.
pub fn clean(run_id: &str) -> Result<()> {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;
    validate_run_id(run_id).map_err(usage)?;
    emslev_cosim::transport::iox::quiet_logs();
    let cfg = emslev_cosim::transport::iox::config(run_id).map_err(|e| anyhow!("{e}"))?;
    let mut alive = Vec::new();
    let mut dead = 0;
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        match state {
            NodeState::Alive(n) => alive.push(format!("{:?}", n.id())),
            NodeState::Dead(n) => {
                dead += 1;
                let _ = n.try_remove_stale_resources();
            }
            _ => {}
        }
        CallbackProgression::Continue
    });
    if !alive.is_empty() {
        return Err(usage(format!(
            "run {run_id} still has live nodes: {}",
            alive.join(", ")
        )));
    }
    let removed = remove_run_files(run_id)?;
    outln!(
        "run {run_id}: {dead} dead node(s) cleaned, {} file(s) removed",
        removed.len()
    );
    let left = run_files(run_id);
    if !left.is_empty() {
        bail!("could not remove {:?}", left);
    }
    Ok(())
}

/// `emslev replay republish`: publishes the recorded samples on iceoryx2 under a (new) run id,
/// at the recorded cadence times `speed`, or as fast as possible with `max`.
pub fn republish(
    mcap: &std::path::Path,
    run_id: Option<String>,
    speed: f64,
    max: bool,
    wait_subscribers: usize,
    linger_s: f64,
) -> Result<i32> {
    use emslev_cosim::msg::{names, MsgKind, Stamped};
    use emslev_cosim::transport::{any_publisher, await_subscribers, AnyPub};
    let rec = Recording::read(mcap).map_err(usage)?;
    if !(speed.is_finite() && (1e-6..=1e9).contains(&speed)) {
        return Err(usage(format!("--speed = {speed:?}: from 1e-6 to 1e9")));
    }
    if !(linger_s.is_finite() && (0.0..=MAX_HANG_TIMEOUT_S).contains(&linger_s)) {
        return Err(usage(format!(
            "--linger-s = {linger_s:?}: from 0 to {MAX_HANG_TIMEOUT_S} s"
        )));
    }
    // iceoryx2 services are made with room for this many subscribers: more never attach.
    let cap = emslev_cosim::transport::iox::MAX_SUBSCRIBERS;
    if wait_subscribers > cap {
        return Err(usage(format!(
            "--wait-subscribers {wait_subscribers}: at most {cap} subscribers can attach to a topic of a run"
        )));
    }
    let run_id = run_id.unwrap_or_else(fresh_run_id);
    validate_run_id(&run_id).map_err(usage)?;
    let _lock = lock_run_id(&run_id, None)?;
    // Every recorded channel, typed by its schema; messages in log-time order, channels in
    // file order within a tick.
    let mut topics: Vec<(String, MsgKind)> = Vec::new();
    let mut all: Vec<(u64, usize, emslev_cosim::msg::AnyMsg)> = Vec::new();
    for (topic, c) in &rec.channels {
        let kind = MsgKind::from_schema(&c.schema).ok_or_else(|| {
            usage(format!(
                "{}: channel {topic} has schema `{}`, not an emslev message",
                mcap.display(),
                c.schema
            ))
        })?;
        let enc = Encoding::from_message_encoding(&c.encoding)
            .ok_or_else(|| usage(format!("{topic}: unknown encoding {}", c.encoding)))?;
        let i = topics.len();
        topics.push((topic.clone(), kind));
        for (_, d) in &c.messages {
            let m = emslev_cosim::codec::decode_any(enc, kind, d).map_err(|e| anyhow!("{e}"))?;
            all.push((m.header().time_ns, i, m));
        }
    }
    all.sort_by_key(|m| (m.0, m.1));
    let stop = StopFlag::on_signals()?;
    let bus = Iceoryx2::new(&run_id, "republish", stop.clone(), WaitStrategy::Sleep)
        .map_err(|x| anyhow!("{x}"))?;
    let err = |x: emslev_cosim::transport::TransportError| anyhow!("{x}");
    let mut pubs: Vec<AnyPub> = Vec::new();
    for (topic, kind) in &topics {
        pubs.push(any_publisher(&bus, topic, *kind).map_err(err)?);
    }
    errln!(
        "[republish] {} messages from {} on run id {run_id} ({})",
        all.len(),
        mcap.display(),
        if max {
            "as fast as the subscribers take them".to_string()
        } else {
            format!("{speed}× recorded cadence")
        }
    );
    if wait_subscribers > 0 {
        let watch = topics
            .iter()
            .position(|(t, _)| t == names::STATE)
            .unwrap_or(0);
        errln!(
            "[republish] waiting for {wait_subscribers} subscriber(s) on {}",
            topics.get(watch).map_or("", |t| t.0.as_str())
        );
        if let Some(p) = pubs.get(watch) {
            await_subscribers(
                p.as_ref(),
                wait_subscribers,
                &stop,
                Duration::from_secs(600),
            )
            .map_err(err)?;
        }
    }
    let start = now();
    let mut sent = 0usize;
    for (t, i, m) in &all {
        if stop.is_set() {
            break;
        }
        if !max {
            let due = start + Duration::from_secs_f64(*t as f64 * 1e-9 / speed);
            let n = now();
            if due > n {
                std::thread::sleep(due - n);
            }
        }
        match pubs[*i].send(m) {
            Ok(()) => sent += 1,
            // A send blocked on a full queue is released by Ctrl-C.
            Err(emslev_cosim::transport::TransportError::Stopped) => break,
            Err(x) => return Err(err(x)),
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    // iceoryx2 drops the samples a subscriber has not taken when their publisher goes away:
    // stay until every subscriber has left (it has taken the FINAL sample), or `linger_s`.
    let subscribed = || pubs.iter().map(|p| p.subscribers()).sum::<usize>();
    if subscribed() > 0 && !stop.is_set() {
        errln!(
            "[republish] all sent; waiting up to {linger_s} s for the subscribers to take the last samples and leave (--linger-s)"
        );
        let t0 = now();
        while subscribed() > 0 && !stop.is_set() && t0.elapsed().as_secs_f64() < linger_s {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let interrupted = sent < all.len();
    outln!(
        "republished {sent} of {} messages in {elapsed:.3} s on run id {run_id}{}",
        all.len(),
        if interrupted { " (interrupted)" } else { "" }
    );
    drop(pubs);
    drop(bus);
    let _ = clean(&run_id);
    Ok(if interrupted { 130 } else { 0 })
}
