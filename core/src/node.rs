//! What every node runner shares: options, errors, the start barrier counts, and progress
//! reports. The runners themselves live in the node crates, generic over the transport.

use crate::msg::{Header, Message, ProgressMsg};
use crate::transport::{Publish, TransportError, WaitStrategy};
use std::time::Duration;

/// Node roles, also the `node` field of [`ProgressMsg`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Vehicle + magnet.
    Plant = 0,
    /// Beam.
    Track = 1,
    /// Voltage controller.
    Controller = 2,
    /// MCAP recorder.
    Recorder = 3,
}

impl Role {
    /// Name (also the iceoryx2 node name and the log prefix).
    pub fn name(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Track => "track",
            Role::Controller => "controller",
            Role::Recorder => "recorder",
        }
    }

    /// From the progress code.
    pub fn from_code(c: u64) -> Option<Self> {
        Some(match c {
            0 => Role::Plant,
            1 => Role::Track,
            2 => Role::Controller,
            3 => Role::Recorder,
            _ => return None,
        })
    }
}

/// Options of a node run beyond the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeOptions {
    /// Whether a recorder takes part (publishers wait for it at the start barrier).
    pub recorder: bool,
    /// Longest wait for any one input  [s]; beyond it the node fails naming topic and tick.
    pub input_timeout: Duration,
    /// Pace ticks to the wall clock (plant only; the others follow).
    pub realtime: bool,
    /// How receivers wait.
    pub strategy: WaitStrategy,
}

impl Default for NodeOptions {
    fn default() -> Self {
        Self {
            recorder: true,
            input_timeout: Duration::from_secs(30),
            realtime: false,
            strategy: WaitStrategy::default(),
        }
    }
}

/// What a node reports when it ends.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NodeReport {
    /// Last tick handled.
    pub last_tick: u64,
    /// Realtime overruns.
    pub overruns: u64,
    /// Messages written (recorder).
    pub written: u64,
}

/// Why a node run failed.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// Transport.
    #[error("{role} at tick {tick}: {source}")]
    Transport {
        /// Node.
        role: &'static str,
        /// Tick.
        tick: u64,
        /// Error.
        source: TransportError,
    },
    /// Record.
    #[error("{role}: {source}")]
    Log {
        /// Node.
        role: &'static str,
        /// Error.
        source: crate::log::LogError,
    },
    /// The state became NaN or infinite.
    #[error("{role}: non-finite {what} at tick {tick}")]
    NonFinite {
        /// Node.
        role: &'static str,
        /// Quantity.
        what: &'static str,
        /// Tick.
        tick: u64,
    },
}

impl NodeError {
    /// Whether the failure is a requested stop (exit code 3 rather than 1).
    pub fn is_stop(&self) -> bool {
        matches!(
            self,
            NodeError::Transport {
                source: TransportError::Stopped,
                ..
            }
        )
    }
}

/// Shorthand to attach role and tick to a transport error.
pub fn at(role: Role, tick: u64) -> impl Fn(TransportError) -> NodeError {
    move |source| NodeError::Transport {
        role: role.name(),
        tick,
        source,
    }
}

/// Progress reports every this many ticks (the recorder's reports are the plant's credits).
pub const PROGRESS_EVERY: u64 = 512;

/// Sends a progress report (lossy topic: never blocks the run).
pub fn report<P: Publish<ProgressMsg>>(
    p: &mut P,
    role: Role,
    header: Header,
    overruns: u64,
    written: u64,
) {
    let _ = p.send(&ProgressMsg {
        header,
        node: role as u64,
        overruns,
        written,
    });
}

/// Wall-clock limit of the start barrier.
pub const BARRIER_TIMEOUT: Duration = Duration::from_secs(30);

/// Command-line arguments every node binary takes.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// Scenario TOML file (default: the thesis defaults). All nodes of a run must get the same.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<std::path::PathBuf>,
    /// Override a scenario value (repeatable), validated like the file.
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub set: Vec<String>,
    /// Run id: nodes with the same id find each other (iceoryx2 prefix `emslev_<ID>_`).
    #[arg(long, value_name = "ID")]
    pub run_id: String,
    /// Run without a recorder (publishers do not wait for one).
    #[arg(long)]
    pub no_recorder: bool,
    /// Pace ticks to the wall clock (plant; the others follow).
    #[arg(long)]
    pub realtime: bool,
    /// How to wait for input: `yield:MICROSECONDS` (poll with sched_yield, then sleep on the
    /// wake-up), `sleep`, or `busy`.
    #[arg(long, default_value = "yield:200", value_name = "STRATEGY")]
    pub wait: WaitStrategy,
    /// Fail when one input takes longer than this  [s].
    #[arg(long, default_value_t = 30.0, value_name = "SECONDS")]
    pub input_timeout_s: f64,
}

impl NodeArgs {
    /// Node options from the arguments.
    pub fn options(&self) -> NodeOptions {
        NodeOptions {
            recorder: !self.no_recorder,
            input_timeout: Duration::from_secs_f64(self.input_timeout_s.clamp(0.01, 1e6)),
            realtime: self.realtime,
            strategy: self.wait,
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

/// The body of every node binary: logs to stderr, scenario, signals, iceoryx2 node, run,
/// exit code. Returns the process exit code.
pub fn node_main<F>(role: Role, args: &NodeArgs, body: F) -> i32
where
    F: FnOnce(
        &crate::transport::iox::Iceoryx2,
        &crate::Scenario,
        &NodeOptions,
    ) -> Result<NodeReport, NodeError>,
{
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("EMSLEV_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .try_init();
    let scenario = match crate::Scenario::load(args.scenario.as_deref(), &args.set) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return exit::USAGE;
        }
    };
    if let Err(e) = crate::transport::iox::validate_run_id(&args.run_id) {
        eprintln!("error: {e}");
        return exit::USAGE;
    }
    let stop = match crate::transport::StopFlag::on_signals() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: cannot install signal handlers: {e}");
            return exit::FAILED;
        }
    };
    let opts = args.options();
    let t = match crate::transport::iox::Iceoryx2::new(
        &args.run_id,
        role.name(),
        stop,
        opts.strategy,
    ) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {e}");
            return exit::FAILED;
        }
    };
    tracing::debug!(run_id = %args.run_id, "{} node up", role.name());
    match body(&t, &scenario, &opts) {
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

/// Receives the sample of tick `k`, reporting `WAITING` progress every second it waits, and
/// failing after the node's input timeout.
pub fn wait_input<M, S, P>(
    sub: &mut S,
    progress: &mut P,
    t: &impl crate::transport::Transport,
    o: &NodeOptions,
    role: Role,
    tick_ns: u64,
    k: u64,
) -> Result<M, NodeError>
where
    M: crate::msg::Message,
    S: crate::transport::Receive<M>,
    P: Publish<ProgressMsg>,
{
    let step = Duration::from_secs(1).min(o.input_timeout);
    let mut waited = Duration::ZERO;
    loop {
        match crate::transport::recv_tick(sub, t.strategy(), t.stop(), step, k) {
            Ok(m) => return Ok(m),
            Err(TransportError::Timeout { .. }) => {
                waited += step;
                if waited >= o.input_timeout {
                    return Err(at(role, k)(TransportError::Timeout {
                        topic: M::TOPIC,
                        tick: k,
                        timeout_s: o.input_timeout.as_secs_f64(),
                    }));
                }
                let mut h = Header::new(k, tick_ns, false);
                h.flags |= Header::WAITING;
                report(progress, role, h, 0, 0);
            }
            Err(e) => return Err(at(role, k)(e)),
        }
    }
}

/// Flow control against the recorder over `/progress`: the recorder reports the last tick it
/// wrote; the plant waits while it is more than [`crate::transport::CREDIT_WINDOW`] ticks
/// ahead, and every node waits for the recorder's final report before dropping its ports
/// (iceoryx2 drops samples not yet taken when their publisher goes away).
pub struct Credits<S: crate::transport::Receive<ProgressMsg>> {
    sub: Option<S>,
    written: Option<u64>,
    done: bool,
}

impl<S: crate::transport::Receive<ProgressMsg>> Credits<S> {
    /// Credits from a `/progress` subscription; `None` when there is no recorder.
    pub fn new(sub: Option<S>) -> Self {
        Self {
            sub,
            written: None,
            done: false,
        }
    }

    fn poll(&mut self) -> Result<(), TransportError> {
        if let Some(s) = self.sub.as_mut() {
            while let Some(p) = s.try_recv()? {
                if p.node == Role::Recorder as u64 && p.header.flags & Header::WAITING == 0 {
                    self.written =
                        Some(self.written.map_or(p.header.tick, |w| w.max(p.header.tick)));
                    self.done |= p.header.is_final();
                }
            }
        }
        Ok(())
    }

    /// Blocks while tick `k` is beyond the recorder's window.
    pub fn wait_for(
        &mut self,
        k: u64,
        stop: &crate::transport::StopFlag,
        timeout: Duration,
    ) -> Result<(), TransportError> {
        if self.sub.is_none() || k < crate::transport::CREDIT_WINDOW {
            return Ok(());
        }
        if !k.is_multiple_of(64)
            && self
                .written
                .is_some_and(|w| k <= w + crate::transport::CREDIT_WINDOW / 2)
        {
            return Ok(());
        }
        let mut clock = crate::pacing::Stopwatch::start();
        loop {
            self.poll()?;
            if self.done
                || self
                    .written
                    .is_some_and(|w| k <= w + crate::transport::CREDIT_WINDOW)
            {
                return Ok(());
            }
            if stop.is_set() {
                return Err(TransportError::Stopped);
            }
            if clock.elapsed_s() > timeout.as_secs_f64() {
                return Err(TransportError::Timeout {
                    topic: ProgressMsg::TOPIC,
                    tick: k,
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            if let Some(s) = self.sub.as_mut() {
                s.sleep(Duration::from_micros(200))?;
            }
        }
    }

    /// Waits (up to `timeout`) for the recorder's final report; without a recorder, a short
    /// grace period for the lockstep partner to take the last sample.
    pub fn linger(&mut self, stop: &crate::transport::StopFlag, timeout: Duration) {
        if self.sub.is_none() {
            std::thread::sleep(Duration::from_millis(200));
            return;
        }
        let mut clock = crate::pacing::Stopwatch::start();
        while !self.done && !stop.is_set() && clock.elapsed_s() < timeout.as_secs_f64() {
            if self.poll().is_err() {
                return;
            }
            if let Some(s) = self.sub.as_mut() {
                let _ = s.sleep(Duration::from_millis(5));
            }
        }
    }
}

/// Longest wait for the recorder at the end of a run.
pub const LINGER_TIMEOUT: Duration = Duration::from_secs(20);
