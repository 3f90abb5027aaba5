//! `emslev run`: starts the node processes of one co-simulation run, supervises them, shows
//! progress, and prints the summary from the recorded MCAP. Every run has its own run id and
//! iceoryx2 prefix; whatever it put in /dev/shm or iceoryx2's directories is removed at the end,
//! whether the run succeeded or not.

mod spawn;
mod supervise;
mod watch;

use crate::{summary_text, usage, ScenarioArgs};
use anyhow::{anyhow, bail, Context, Result};
use emslev_cosim::codec::Encoding;
use emslev_cosim::graph::Graph;
use emslev_cosim::placement::Layout;
use emslev_cosim::transport::iox::{remove_run_files, run_files, validate_run_id};
use emslev_cosim::transport::{StopFlag, WaitStrategy};
use emslev_cosim::Scenario;
use serde_json::json;
use std::path::PathBuf;
use watch::Outcome;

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
pub(crate) const MAX_HANG_TIMEOUT_S: f64 = 86_400.0;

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
    use emslev_cosim::models::standard_blocks;
    use emslev_cosim::node::{NodeError, NodeOptions, NodeReport};
    use emslev_cosim::runner::{run_node, Clock};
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
pub(crate) fn now() -> std::time::Instant {
    std::time::Instant::now()
}

/// Holds the run id for this process's life (`emslev_sys::lock`): an exclusive `flock` on
/// `/dev/shm/emslev_<id>.lock` naming the record this run writes. A second `emslev run` (or
/// `replay republish`) with a run id in use, or writing the same record, is refused before it
/// touches anything (exit 2).
pub(crate) fn lock_run_id(
    run_id: &str,
    out: Option<&std::path::Path>,
) -> Result<emslev_sys::lock::RunLock> {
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

pub(crate) fn fresh_run_id() -> String {
    let mut b = [0u8; 6];
    if let Ok(mut f) = std::fs::File::open("/dev/urandom") {
        use std::io::Read;
        let _ = f.read_exact(&mut b);
    }
    let hex: String = b.iter().map(|x| format!("{x:02x}")).collect();
    format!("r{}_{hex}", std::process::id())
}

/// Runs the co-simulation; returns the process exit code.
pub fn run(a: RunArgs) -> Result<i32> {
    // The scenario parsed once; its graph, built by the check, serves the whole command.
    let (s, g) = a.s.load_with_graph().map_err(usage)?;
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
    let layout = placement(&a, &s, &g)?;
    if a.print_commands {
        spawn::print_commands(&a, &s, &g, &run_id, layout.as_deref())?;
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
        return report(&a, (&s, &g), &run_id, outcome, wall, 0);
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
    let result = rt.block_on(supervise::supervise(
        &a,
        (&s, &g),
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
    report(&a, (&s, &g), &run_id, outcome, wall_s, overruns)
}

/// A placed run's secrets: the launcher's credentials for the agents, and the run's link
/// credentials (file, pair) that every node's Zenoh session presents and requires.
struct RunAuth {
    agents: Option<emslev_cosim::agent::Credentials>,
    link: Option<(PathBuf, emslev_cosim::agent::Credentials)>,
}

/// The layout of a scenario whose `[placement]` puts nodes on other hosts (`None`: all here).
fn placement(a: &RunArgs, s: &Scenario, g: &Graph) -> Result<Option<std::sync::Arc<Layout>>> {
    if !s.placement.is_distributed() {
        return Ok(None);
    }
    if a.external.is_some() {
        return Err(usage("--external cannot be combined with [placement]"));
    }
    let l = Layout::of(s, g, true).map_err(usage)?;
    Ok(Some(std::sync::Arc::new(l)))
}

fn report(
    a: &RunArgs,
    (s, g): (&Scenario, &Graph),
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
