//! The body of every node binary: its arguments, the scenario and graph it loads, its
//! transport, the start handshake, the launcher watch and the clean-up. What a node of a
//! lockstep run uses while it runs (options, errors, progress, credits) is
//! [`crate::lockstep`], re-exported here; the per-tick logic is [`crate::runner::run_node`].

use crate::transport::{StopFlag, WaitStrategy};
use std::time::Duration;

pub use crate::lockstep::*;

/// Command-line arguments every node binary takes.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// Scenario TOML file (default: the thesis defaults). All nodes of a run must get the same.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<emslev_sys::InFile>,
    /// Override a scenario value (repeatable), validated like the file.
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub set: Vec<String>,
    /// Run id: nodes with the same id find each other (iceoryx2 prefix `emslev_<ID>.`).
    #[arg(long, value_name = "ID")]
    pub run_id: String,
    /// Which instance of this node type to run, by its name in the graph (default: the only
    /// one); a process of the scenario's `[processes]` groups by its name
    /// (`controller/1+controller/2`) runs all its instances.
    #[arg(long, value_name = "NAME")]
    pub instance: Option<String>,
    /// Run without a recorder (publishers do not wait for one).
    #[arg(long)]
    pub no_recorder: bool,
    /// Pace ticks to the wall clock (the others follow).
    #[arg(long)]
    pub realtime: bool,
    /// How to wait for input: `yield:MICROSECONDS` (poll with sched_yield, then sleep on the
    /// wake-up), `sleep`, or `busy`.
    #[arg(long, default_value = "yield:200", value_name = "STRATEGY")]
    pub wait: WaitStrategy,
    /// Fail when one input takes longer than this  [s].
    #[arg(long, default_value_t = 30.0, value_name = "SECONDS")]
    pub input_timeout_s: f64,
    /// Pid of the `emslev run` that started this node: when it is gone (killed), the node
    /// stops in order within a second and removes what the run left (set by `emslev run`).
    #[arg(long, value_name = "PID")]
    pub launcher_pid: Option<u32>,
    /// A node (by instance name or type) that another program replaces (the Python
    /// controller): it takes no part in the start handshake (repeatable).
    #[arg(long, value_name = "NAME")]
    pub external: Vec<String>,
    /// Plain lockstep: take every input's sample of tick k before tick k, even on a link with
    /// a delay (by default a block runs ahead of a producer by the link's fixed delay).
    #[arg(long)]
    pub no_lookahead: bool,
    /// A placed run's link credentials: a private file (0600) with one line `user:password`
    /// that every node's Zenoh session presents and requires of its peers (set by `emslev
    /// run` and by agents).
    #[arg(long, value_name = "FILE")]
    pub link_auth: Option<emslev_sys::InFile>,
}

impl NodeArgs {
    /// Node options from the arguments.
    pub fn options(&self) -> NodeOptions {
        NodeOptions {
            recorder: !self.no_recorder,
            input_timeout: Duration::from_secs_f64(self.input_timeout_s.clamp(0.01, 1e6)),
            realtime: self.realtime,
            strategy: self.wait,
            lookahead: !self.no_lookahead,
        }
    }
}

/// Exit codes of node binaries.
pub mod exit {
    /// Ran to its last tick.
    pub const OK: i32 = 0;
    /// Failed.
    pub const FAILED: i32 = 1;
    /// Bad input (scenario, arguments).
    pub const USAGE: i32 = 2;
    /// Stopped by SIGTERM/SIGINT before its last tick.
    pub const STOPPED: i32 = 3;
}

/// Sets up logging to stderr (`EMSLEV_LOG` filter, default info; the Foxglove SDK's own
/// per-client lines at warn).
pub fn init_logs() {
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("EMSLEV_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,foxglove=warn")),
        )
        .try_init();
}

/// What a node binary runs once its transport is up: generic over the transport, since a
/// placed run's node speaks iceoryx2 and Zenoh ([`crate::transport::routed::Routed`]) and
/// an all-local one iceoryx2 only.
pub trait NodeBody {
    /// Runs the process `members` of graph `g` over `t`.
    fn run<T: crate::transport::Transport>(
        self,
        t: &T,
        s: &crate::Scenario,
        g: &crate::graph::Graph,
        members: &[usize],
        o: &NodeOptions,
    ) -> Result<NodeReport, NodeError>;
}

/// The body of the plant, track and controller binaries: their standard blocks.
pub struct StandardBody;

impl NodeBody for StandardBody {
    fn run<T: crate::transport::Transport>(
        self,
        t: &T,
        s: &crate::Scenario,
        g: &crate::graph::Graph,
        members: &[usize],
        o: &NodeOptions,
    ) -> Result<NodeReport, NodeError> {
        crate::models::run_standard(t, s, g, members, o)
    }
}

/// The start handshake, then the body, over one transport.
#[allow(clippy::too_many_arguments)]
fn handshake_then<T: crate::transport::Transport, B: NodeBody>(
    t: &T,
    scenario: &crate::Scenario,
    graph: &crate::graph::Graph,
    members: &[usize],
    opts: &NodeOptions,
    name: &str,
    external: &[String],
    body: B,
) -> Result<NodeReport, NodeError> {
    // Before tick 0: every node process of the run has the same resolved scenario.
    let peers = crate::handshake::peers(graph, opts.recorder, external);
    match peers.iter().find(|p| p.name == name) {
        Some(me) => match crate::handshake::run(t, scenario, &peers, me, BARRIER_TIMEOUT) {
            Ok(hello) => {
                let r = body.run(t, scenario, graph, members, opts);
                drop(hello);
                r
            }
            Err(e) => Err(NodeError::Handshake {
                node: name.to_string(),
                source: e,
            }),
        },
        None => body.run(t, scenario, graph, members, opts),
    }
}

/// The body of every node binary: logs to stderr, scenario and graph, signals, iceoryx2 node
/// named after the instance (and, when `[placement]` puts a peer on another host, a Zenoh
/// session for the ports that cross), run, exit code. `body` gets the graph and the instance
/// index; `kind` is the block type this binary runs (`None`: the recorder). Returns the exit
/// code.
pub fn node_main<B: NodeBody>(kind: Option<&str>, args: &NodeArgs, body: B) -> i32 {
    init_logs();
    if let Err(e) = crate::transport::iox::validate_run_id(&args.run_id) {
        emslev_sys::errln!("error: {e}");
        return exit::USAGE;
    }
    if !(args.input_timeout_s.is_finite() && (0.01..=1e6).contains(&args.input_timeout_s)) {
        emslev_sys::errln!(
            "error: --input-timeout-s = {}: from 0.01 to 1e6 s",
            args.input_timeout_s
        );
        return exit::USAGE;
    }
    // Parsed once, the graph built once (by the check).
    let (scenario, graph) = match crate::models::load(args.scenario.as_deref(), &args.set) {
        Ok(x) => x,
        Err(e) => {
            emslev_sys::errln!("error: {e}");
            return exit::USAGE;
        }
    };
    let (members, name) = match kind {
        None => (vec![graph.blocks.len()], "recorder".to_string()),
        Some(kind) => match pick_process(&graph, kind, args.instance.as_deref()) {
            Ok(p) => (p.members.clone(), p.name.clone()),
            Err(e) => {
                emslev_sys::errln!("error: {e}");
                return exit::USAGE;
            }
        },
    };
    let opts = args.options();
    let layout = if scenario.placement.is_distributed() {
        match crate::placement::Layout::of(&scenario, &graph, opts.recorder) {
            Ok(l) => Some(std::sync::Arc::new(l)),
            Err(e) => {
                emslev_sys::errln!("error: {e}");
                return exit::USAGE;
            }
        }
    } else {
        None
    };
    let stop = match crate::transport::StopFlag::on_signals() {
        Ok(s) => s,
        Err(e) => {
            emslev_sys::errln!("error: cannot install signal handlers: {e}");
            return exit::FAILED;
        }
    };
    if let Some(pid) = args.launcher_pid {
        watch_launcher(pid, stop.clone(), name.clone());
    }
    // iceoryx2 bounds a node's name: a group of many blocks gets its first block's and a hash.
    let node_name = crate::handshake::bounded_name(&name).replace('/', "_");
    let t = match crate::transport::iox::Iceoryx2::new(
        &args.run_id,
        &node_name,
        stop.clone(),
        opts.strategy,
    ) {
        Ok(t) => t,
        Err(e) => {
            emslev_sys::errln!("error: {e}");
            return exit::FAILED;
        }
    };
    tracing::debug!(run_id = %args.run_id, "{name} node up");
    // The transport goes (its ports closed) before the cleanup below.
    let result = match &layout {
        None => handshake_then(
            &{ t },
            &scenario,
            &graph,
            &members,
            &opts,
            &name,
            &args.external,
            body,
        ),
        Some(layout) => match placed_transport(layout, &name, args, &node_name, t, stop, &opts) {
            Ok(routed) => handshake_then(
                &routed,
                &scenario,
                &graph,
                &members,
                &opts,
                &name,
                &args.external,
                body,
            ),
            Err(e) => {
                emslev_sys::errln!("error: {e}");
                return exit::FAILED;
            }
        },
    };
    if args
        .launcher_pid
        .is_some_and(|p| std::os::unix::process::parent_id() != p)
    {
        orphan_cleanup(&args.run_id, args.scenario.as_deref());
    } else if args.launcher_pid.is_none() && crate::transport::iox::live_nodes(&args.run_id) == 0 {
        // Nodes started by hand: the last one out removes what iceoryx2 keeps of the run
        // (its `…global_mgmt` file stays otherwise); with a launcher the launcher does.
        let _ = crate::transport::iox::remove_run_files(&args.run_id);
    }
    match result {
        Ok(r) => {
            tracing::info!(
                last_tick = r.last_tick,
                overruns = r.overruns,
                written = r.written,
                "done"
            );
            exit::OK
        }
        Err(e) if e.is_stop() => {
            tracing::warn!("{e}");
            exit::STOPPED
        }
        Err(e) => {
            tracing::error!("{e}");
            exit::FAILED
        }
    }
}

/// The transport of a node of a placed run: its iceoryx2 node and, when one of its ports
/// crosses to another host, a Zenoh session listening on its placement's endpoint and
/// connected to the endpoints of the nodes on other hosts.
#[cfg(feature = "zenoh")]
fn placed_transport(
    layout: &std::sync::Arc<crate::placement::Layout>,
    name: &str,
    args: &NodeArgs,
    node_name: &str,
    local: crate::transport::iox::Iceoryx2,
    stop: StopFlag,
    opts: &NodeOptions,
) -> Result<crate::transport::routed::Routed, String> {
    let (run_id, link_auth) = (args.run_id.as_str(), args.link_auth.as_deref());
    let me = layout
        .party(name)
        .ok_or_else(|| format!("placement: no party {name}"))?;
    let remote = if layout.speaks_zenoh(me) {
        let (listen, connect) = layout.endpoints(me);
        let p = &layout.parties[me];
        tracing::info!(
            host = %p.host,
            listen = ?listen,
            connect = ?connect,
            "{name}: Zenoh session for the links to other hosts"
        );
        Some(
            crate::transport::zenoh::Zenoh::new(
                run_id,
                node_name,
                stop,
                opts.strategy,
                &crate::transport::zenoh::Endpoints {
                    listen,
                    connect,
                    link_auth: link_auth.map(std::path::Path::to_path_buf),
                },
            )
            .inspect(|z| {
                // Samples leave in batches, flushed whenever the node waits (not for a paced
                // run, which sleeps between ticks).
                z.set_batching(!opts.realtime);
            })
            .map_err(|e| format!("{name} on host {}: {e}", p.host))?,
        )
    } else {
        None
    };
    Ok(crate::transport::routed::Routed::new(
        local,
        remote,
        layout.clone(),
        me,
    ))
}

/// Without the `zenoh` feature a placed run cannot start.
#[cfg(not(feature = "zenoh"))]
fn placed_transport(
    _: &std::sync::Arc<crate::placement::Layout>,
    _: &str,
    _: &NodeArgs,
    _: &str,
    _: crate::transport::iox::Iceoryx2,
    _: StopFlag,
    _: &NodeOptions,
) -> Result<crate::transport::iox::Iceoryx2, String> {
    Err(
        "[placement] puts nodes on other hosts, and this build has no Zenoh (feature `zenoh`)"
            .into(),
    )
}

/// Stops the node (like SIGTERM) once its launcher is gone: a killed `emslev run` makes its
/// nodes orphans, re-parented to init or a subreaper, so the parent pid changes. A launcher
/// stopped (SIGSTOP) for [`LAUNCHER_STOPPED_SAMPLES`] samples in a row supervises nothing any
/// more (no hang detection, no Ctrl-C): the run stops the same way. Samples are counted, not
/// wall time, so a Ctrl-Z that stops the launcher and its nodes together and a later `fg` do
/// not stop the run.
fn watch_launcher(pid: u32, stop: crate::transport::StopFlag, name: String) {
    let _ = std::thread::Builder::new()
        .name("launcher-watch".into())
        .spawn(move || {
            let mut stopped_samples = 0;
            loop {
                if std::os::unix::process::parent_id() != pid {
                    // Stop first: the launcher read this node's stderr, which may now be a
                    // broken pipe.
                    stop.set();
                    tracing::error!(
                        "{name}: the launcher (emslev run, pid {pid}) is gone; stopping"
                    );
                    return;
                }
                if process_is_stopped(pid as i32) {
                    stopped_samples += 1;
                    if stopped_samples >= LAUNCHER_STOPPED_SAMPLES {
                        stop.set();
                        tracing::error!(
                            "{name}: the launcher (emslev run, pid {pid}) has been stopped (SIGSTOP) for {:.1} s, nothing supervises the run; stopping",
                            LAUNCHER_STOPPED_SAMPLES as f64 * LAUNCHER_WATCH.as_secs_f64()
                        );
                        return;
                    }
                } else {
                    stopped_samples = 0;
                }
                std::thread::sleep(LAUNCHER_WATCH);
            }
        });
}

/// How often a node looks at its launcher.
const LAUNCHER_WATCH: Duration = Duration::from_millis(200);
/// Samples in a row of a stopped launcher before the node stops (2 s).
const LAUNCHER_STOPPED_SAMPLES: u32 = 10;

/// State letter and CPU seconds (user + system) of a process, from `/proc/PID/stat`.
pub fn proc_stat(pid: i32) -> Option<(char, f64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &text[text.rfind(')')? + 1..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let state = f.first()?.chars().next()?;
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // USER_HZ is 100 on Linux for every architecture emslev builds for.
    Some((state, ticks / 100.0))
}

/// Whether process `pid` is stopped by a signal (state `T`) or traced (`t`).
pub fn process_is_stopped(pid: i32) -> bool {
    proc_stat(pid).is_some_and(|(st, _)| st == 'T' || st == 't')
}

/// After the launcher was killed: the last node out removes the run's lock (free once the
/// launcher is dead) and the launcher's private directory of the resolved scenario
/// (`emslev-<id>-XXXXXX` holding only `scenario.toml`); iceoryx2's files go with each node.
fn orphan_cleanup(run_id: &str, scenario: Option<&std::path::Path>) {
    // The last node of the run to leave removes the run's iceoryx2 files (its own went with
    // its transport); the others may be a moment behind.
    for _ in 0..20 {
        if crate::transport::iox::live_nodes(run_id) == 0 {
            let _ = crate::transport::iox::remove_run_files(run_id);
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    // Taken (it is free once the launcher is dead) and removed while held.
    emslev_sys::lock::remove_if_stale(run_id);
    if let Some(dir) = scenario.and_then(|p| p.parent()) {
        let ours = dir.file_name().is_some_and(|n| {
            n.to_string_lossy()
                .starts_with(&format!("emslev-{run_id}-"))
        }) && dir.parent() == Some(std::env::temp_dir().as_path());
        let only_scenario = std::fs::read_dir(dir).is_ok_and(|rd| {
            rd.flatten()
                .all(|e| e.file_name() == std::ffi::OsStr::new("scenario.toml"))
        });
        // Other nodes may still read it at their start; by now every node has.
        if ours && only_scenario {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// The process of block type `kind` to run: the one named (a grouped process by its name, or
/// by any member's name when the group has that one member), or the only one.
pub fn pick_process<'g>(
    g: &'g crate::graph::Graph,
    kind: &str,
    name: Option<&str>,
) -> Result<&'g crate::graph::Process, String> {
    let of_kind: Vec<&crate::graph::Process> = g
        .processes
        .iter()
        .filter(|p| p.members.iter().all(|&b| g.blocks[b].kind == kind))
        .collect();
    if let Some(n) = name {
        if let Some(p) = of_kind.iter().find(|p| p.name == n) {
            return Ok(p);
        }
        if let Some(b) = g.block(n).filter(|&b| g.blocks[b].kind == kind) {
            let p = g.process_of(b).ok_or("no process")?;
            return Err(format!(
                "--instance {n}: the scenario's [processes] runs it in the process {}; start that one",
                p.name
            ));
        }
    }
    pick_instance(g, kind, name).and_then(|i| {
        g.process_of(i)
            .ok_or_else(|| format!("no process runs {}", g.blocks[i].name))
    })
}

/// The instance of block type `kind` to run: the one named, or the only one.
pub fn pick_instance(
    g: &crate::graph::Graph,
    kind: &str,
    name: Option<&str>,
) -> Result<usize, String> {
    let all: Vec<usize> = g.instances_of(kind).collect();
    match name {
        Some(n) => all
            .iter()
            .copied()
            .find(|&i| g.blocks[i].name == n)
            .ok_or_else(|| {
                format!(
                    "--instance {n}: the scenario's graph has no {kind} of that name (it has: {})",
                    all.iter()
                        .map(|&i| g.blocks[i].name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            }),
        None => match all[..] {
            [i] => Ok(i),
            [] => Err(format!("the scenario's graph has no {kind} block")),
            _ => Err(format!(
                "the scenario's graph has {} {kind} blocks: choose one with --instance",
                all.len()
            )),
        },
    }
}
