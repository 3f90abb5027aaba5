//! What one node of a lockstep run uses while it runs, below the runner: its options, errors
//! and report, progress reports, the recorder's flow control and acknowledgement (credits),
//! the waits of the end-of-run protocol, and their time limits.

use crate::msg::{AnyMsg, Header, ProgressMsg, Stamped, RECORDER_NODE};
use crate::transport::{AnyPub, Publish, Receive, StopFlag, TransportError, WaitStrategy};
use std::time::Duration;

/// Options of a node run beyond the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeOptions {
    /// Whether a recorder takes part (publishers wait for it at the start barrier).
    pub recorder: bool,
    /// Longest wait for any one input  [s]; beyond it the node fails naming topic and tick.
    pub input_timeout: Duration,
    /// Pace ticks to the wall clock (the launcher asks this of the plant; the others follow).
    pub realtime: bool,
    /// How receivers wait.
    pub strategy: WaitStrategy,
    /// Let a block run ahead of a producer by its link's fixed delay (conservative
    /// lookahead: it waits only for the sample it will use). Off: plain lockstep, the same
    /// results with more waiting.
    pub lookahead: bool,
}

impl Default for NodeOptions {
    fn default() -> Self {
        Self {
            recorder: true,
            input_timeout: Duration::from_secs(30),
            realtime: false,
            strategy: WaitStrategy::default(),
            lookahead: true,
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
    #[error("{node} at tick {tick}: {source}")]
    Transport {
        /// Node (instance name).
        node: String,
        /// Tick.
        tick: u64,
        /// Error.
        source: TransportError,
    },
    /// Record.
    #[error("{node}: {source}")]
    Log {
        /// Node.
        node: String,
        /// Error.
        source: crate::log::LogError,
    },
    /// The graph or the block set cannot run.
    #[error("{0}")]
    Graph(#[from] crate::graph::GraphError),
    /// The start handshake failed: another scenario, or a node that never came.
    #[error("{node}: {source}")]
    Handshake {
        /// Node.
        node: String,
        /// Error.
        source: crate::handshake::HandshakeError,
    },
    /// The live view could not start.
    #[cfg(feature = "live")]
    #[error("{node}: {source}")]
    Live {
        /// Node.
        node: String,
        /// Error.
        source: crate::live::LiveError,
    },
    /// A block ended the run because it failed ([`crate::block::Block::failure`]).
    #[error("{node}: {reason}")]
    Block {
        /// Node.
        node: String,
        /// What failed (the block names itself, the call and the tick).
        reason: String,
    },
    /// A block thread panicked (in-process runs).
    #[error("{node}: panicked")]
    Panicked {
        /// Node.
        node: String,
    },
}

impl NodeError {
    /// Whether the failure is a requested stop (exit code 3 rather than 1).
    pub fn is_stop(&self) -> bool {
        match self {
            NodeError::Transport {
                source: TransportError::Stopped,
                ..
            } => true,
            NodeError::Handshake { source, .. } => source.is_stop(),
            _ => false,
        }
    }
}

/// Shorthand to attach node and tick to a transport error.
pub fn at(node: &str, tick: u64) -> impl Fn(TransportError) -> NodeError + '_ {
    move |source| NodeError::Transport {
        node: node.to_string(),
        tick,
        source,
    }
}

/// Progress reports every this many ticks (the recorder's reports are the nodes' credits).
pub const PROGRESS_EVERY: u64 = 512;

/// Sends a progress report (lossy topic: never blocks the run). `node` is the graph index or
/// [`RECORDER_NODE`].
pub fn report<P: Publish<ProgressMsg> + ?Sized>(
    p: &mut P,
    node: u64,
    header: Header,
    overruns: u64,
    written: u64,
) {
    let _ = p.send(&ProgressMsg {
        header,
        node,
        overruns,
        written,
    });
}

/// Wall-clock limit of the start barrier.
pub const BARRIER_TIMEOUT: Duration = Duration::from_secs(30);

/// Receives the sample of tick `k`, reporting `WAITING` progress every second it waits, and
/// failing after the node's input timeout.
#[allow(clippy::too_many_arguments)]
pub fn wait_input<S, P>(
    sub: &mut S,
    progress: &mut P,
    t: &impl crate::transport::Transport,
    o: &NodeOptions,
    node: &str,
    code: u64,
    tick_ns: u64,
    k: u64,
) -> Result<AnyMsg, NodeError>
where
    S: Receive<AnyMsg> + ?Sized,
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
                    return Err(at(node, k)(TransportError::Timeout {
                        topic: sub.topic().to_string(),
                        tick: k,
                        timeout_s: o.input_timeout.as_secs_f64(),
                    }));
                }
                let mut h = Header::new(k, tick_ns, false);
                h.flags |= Header::WAITING;
                report(progress, code, h, 0, 0);
            }
            Err(e) => return Err(at(node, k)(e)),
        }
    }
}

/// Flow control against the recorder over `/progress`: the recorder reports the last tick it
/// wrote; a node waits while it is more than [`crate::transport::CREDIT_WINDOW`] ticks ahead.
/// The recorder's final report is its acknowledgement of the run: a node keeps its ports until
/// it has seen it (iceoryx2 drops the samples a subscriber has not taken when their publisher
/// goes away), and the recorder keeps its own until every node has left.
pub struct Credits<S: Receive<ProgressMsg>> {
    sub: Option<S>,
    written: Option<u64>,
    done: bool,
}

impl<S: Receive<ProgressMsg>> Credits<S> {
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
                if p.node == RECORDER_NODE && p.header.flags & Header::WAITING == 0 {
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
        stop: &StopFlag,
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
                    topic: crate::msg::names::PROGRESS.to_string(),
                    tick: k,
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            if let Some(s) = self.sub.as_mut() {
                s.sleep(Duration::from_micros(200))?;
            }
        }
    }

    /// Waits (up to `timeout`) for the recorder's acknowledgement, its final report.
    pub fn linger(&mut self, stop: &StopFlag, timeout: Duration) {
        let mut clock = crate::pacing::Stopwatch::start();
        while !self.done && !stop.is_set() && clock.elapsed_s() < timeout.as_secs_f64() {
            if self.poll().is_err() {
                return;
            }
            if let Some(s) = self.sub.as_mut() {
                let _ = s.sleep(Duration::from_millis(5));
            } else {
                return;
            }
        }
    }
}

/// The end of a run without a recorder: waits (up to `timeout`) until no consumer is left on
/// any of a node's lossless outputs — each has taken its last sample and gone.
pub fn await_consumers_gone(pubs: &[AnyPub], stop: &StopFlag, timeout: Duration) {
    let mut clock = crate::pacing::Stopwatch::start();
    while pubs.iter().any(|p| p.subscribers() > 0)
        && !stop.is_set()
        && clock.elapsed_s() < timeout.as_secs_f64()
    {
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The recorder's side of the end: after its final report, waits (up to `timeout`) until no
/// publisher is left on any recorded topic — every node has seen the acknowledgement and gone.
pub fn await_producers_gone<M: Stamped>(
    subs: &[&dyn Receive<M>],
    stop: &StopFlag,
    timeout: Duration,
) {
    let mut clock = crate::pacing::Stopwatch::start();
    while subs.iter().any(|s| s.publishers() > 0)
        && !stop.is_set()
        && clock.elapsed_s() < timeout.as_secs_f64()
    {
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Longest wait for the recorder, or for consumers, at the end of a run.
pub const LINGER_TIMEOUT: Duration = Duration::from_secs(20);
