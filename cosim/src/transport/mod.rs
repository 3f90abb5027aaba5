//! How nodes exchange messages. Nodes are generic over [`Transport`]; the two backends are
//! [`inproc::InProcess`] (threads and real queues, always compiled) and [`iox::Iceoryx2`]
//! (zero-copy shared memory between processes). One conformance suite runs on both.
//!
//! Every topic is lossless except `/progress`, which keeps the latest samples only. With safe
//! overflow off, iceoryx2 0.10 blocks a publisher on a full subscriber queue only once that
//! subscriber has attached to the publisher (it does so when it next polls after the publisher
//! appeared); until then a full queue drops the sample, and samples a subscriber has not taken
//! yet are dropped when their publisher goes away. A blocked send ends with
//! [`TransportError::Stopped`] when the stop flag is set. So losslessness is also kept one
//! level up, in [`crate::node::Credits`]: the plant, which paces the loop, never runs more
//! than [`CREDIT_WINDOW`] ticks ahead of what the recorder has written, and no node drops its
//! ports before the recorder reports it is done. A receiver waits with a [`WaitStrategy`]: a bounded
//! phase of polling with `sched_yield` between polls, then sleeping on a wake-up the publisher
//! sends after every sample.

pub mod inproc;
pub mod iox;
#[cfg(feature = "zenoh")]
pub mod routed;
#[cfg(feature = "zenoh")]
pub mod zenoh;

use crate::msg::{AnyMsg, Header, KindVisitor, Message, MsgKind, Stamped, Topic};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Transport failures.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The backend refused (iceoryx2 error text).
    #[error("{what} on {topic}: {detail}")]
    Backend {
        /// Operation.
        what: &'static str,
        /// Topic.
        topic: String,
        /// Backend message.
        detail: String,
    },
    /// A file or directory of the shared-memory bus is not this user's to use.
    #[error("{0}")]
    NotOurs(String),
    /// A stop was requested (SIGTERM/SIGINT or in-process stop).
    #[error("stop requested")]
    Stopped,
    /// No sample arrived in time.
    #[error("no sample on {topic} for tick {tick} within {timeout_s} s")]
    Timeout {
        /// Topic.
        topic: String,
        /// Tick waited for.
        tick: u64,
        /// Timeout  [s].
        timeout_s: f64,
    },
    /// A sample of another tick arrived: lockstep is broken.
    #[error("{topic}: expected tick {expected}, got tick {got}")]
    WrongTick {
        /// Topic.
        topic: String,
        /// Tick expected.
        expected: u64,
        /// Tick received.
        got: u64,
    },
    /// A lossless sample reached only some of the connected subscribers (one attached late
    /// and its queue had overflowed meanwhile).
    #[error("{topic}: sample of tick {tick} reached {delivered} of {subscribers} subscribers")]
    Undelivered {
        /// Topic.
        topic: String,
        /// Tick of the sample.
        tick: u64,
        /// Subscribers that took it.
        delivered: usize,
        /// Subscribers connected.
        subscribers: usize,
    },
    /// The producer ended its run (FINAL) before the tick waited for.
    #[error("{topic}: producer ended at tick {last}, waiting for tick {tick}")]
    Ended {
        /// Topic.
        topic: String,
        /// Producer's last tick.
        last: u64,
        /// Tick waited for.
        tick: u64,
    },
}

/// How a receiver waits for its next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitStrategy {
    /// Poll with `sched_yield` for up to `spin_us` µs, then sleep on the publisher's wake-up.
    YieldThenSleep {
        /// Polling budget before sleeping  [µs].
        spin_us: u64,
    },
    /// Sleep on the wake-up at once (lowest CPU use, highest latency).
    Sleep,
    /// Poll without yielding or sleeping (only for as many processes as cores).
    BusyPoll,
}

impl Default for WaitStrategy {
    fn default() -> Self {
        WaitStrategy::YieldThenSleep { spin_us: 200 }
    }
}

impl std::str::FromStr for WaitStrategy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sleep" => Ok(Self::Sleep),
            "busy" => Ok(Self::BusyPoll),
            "yield" => Ok(Self::default()),
            other => match other.strip_prefix("yield:") {
                Some(us) => us
                    .parse()
                    .map(|spin_us| Self::YieldThenSleep { spin_us })
                    .map_err(|_| format!("`{s}`: expected yield:MICROSECONDS")),
                None => Err(format!(
                    "`{s}`: expected sleep, busy, yield or yield:MICROSECONDS"
                )),
            },
        }
    }
}

/// The text [`WaitStrategy::from_str`] reads back (`sleep`, `busy`, `yield:MICROSECONDS`): a
/// node's `--wait` argument.
impl std::fmt::Display for WaitStrategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WaitStrategy::Sleep => f.write_str("sleep"),
            WaitStrategy::BusyPoll => f.write_str("busy"),
            WaitStrategy::YieldThenSleep { spin_us } => write!(f, "yield:{spin_us}"),
        }
    }
}

/// A stop flag shared by a node's loops; set by a signal handler or the in-process runner.
#[derive(Debug, Clone, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// A flag that is not set.
    pub fn new() -> Self {
        Self::default()
    }

    /// A flag set by SIGTERM, SIGINT and SIGHUP (a closed terminal stops a node in order too):
    /// from now on those signals stop this process in order instead of ending it
    /// (`emslev_sys::proc::orderly_stop`).
    pub fn on_signals() -> std::io::Result<Self> {
        let f = Self::new();
        emslev_sys::proc::orderly_stop(f.0.clone());
        Ok(f)
    }

    /// Requests the stop.
    pub fn set(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether a stop was requested.
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// Sending side of a topic.
pub trait Publish<M: Stamped> {
    /// Sends one sample (blocks while a lossless subscriber's queue is full).
    fn send(&mut self, m: &M) -> Result<(), TransportError>;
    /// Subscribers currently connected.
    fn subscribers(&self) -> usize;
    /// The topic name.
    fn topic(&self) -> &str;
}

/// Receiving side of a topic.
pub trait Receive<M: Stamped> {
    /// The next sample if one is there.
    fn try_recv(&mut self) -> Result<Option<M>, TransportError>;
    /// Blocks up to `timeout` for the publisher's wake-up (may wake spuriously).
    fn sleep(&mut self, timeout: Duration) -> Result<(), TransportError>;
    /// Publishers currently on the topic (the end of a run: the recorder stays until every
    /// producer has gone).
    fn publishers(&self) -> usize;
    /// The topic name.
    fn topic(&self) -> &str;
}

/// A message bus: creates the ports of one run.
pub trait Transport {
    /// Publisher port type.
    type Pub<M: Message>: Publish<M> + 'static;
    /// Subscriber port type.
    type Sub<M: Message>: Receive<M> + 'static;
    /// A publisher on a topic.
    fn publisher<M: Message>(&self, topic: &Topic<M>) -> Result<Self::Pub<M>, TransportError>;
    /// A subscriber on a topic.
    fn subscriber<M: Message>(&self, topic: &Topic<M>) -> Result<Self::Sub<M>, TransportError>;
    /// The stop flag of this node.
    fn stop(&self) -> &StopFlag;
    /// How receivers wait.
    fn strategy(&self) -> WaitStrategy;
}

/// A publisher of any message kind (graph runners): the typed port behind one interface.
pub type AnyPub = Box<dyn Publish<AnyMsg>>;
/// A subscriber of any message kind.
pub type AnySub = Box<dyn Receive<AnyMsg>>;

struct Erased<M, P>(P, std::marker::PhantomData<fn() -> M>);

impl<M: Message, P: Publish<M>> Publish<AnyMsg> for Erased<M, P> {
    fn send(&mut self, m: &AnyMsg) -> Result<(), TransportError> {
        match M::from_any(m) {
            Some(m) => self.0.send(&m),
            None => Err(TransportError::Backend {
                what: "send",
                topic: self.0.topic().to_string(),
                detail: format!("a {:?} on a topic of {}", m.kind(), M::SCHEMA),
            }),
        }
    }
    fn subscribers(&self) -> usize {
        self.0.subscribers()
    }
    fn topic(&self) -> &str {
        self.0.topic()
    }
}

impl<M: Message, S: Receive<M>> Receive<AnyMsg> for Erased<M, S> {
    fn try_recv(&mut self) -> Result<Option<AnyMsg>, TransportError> {
        Ok(self.0.try_recv()?.map(Into::into))
    }
    fn sleep(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.0.sleep(timeout)
    }
    fn publishers(&self) -> usize {
        self.0.publishers()
    }
    fn topic(&self) -> &str {
        self.0.topic()
    }
}

/// A publisher on `topic` for messages of `kind`, behind the any-kind interface.
pub fn any_publisher<T: Transport>(
    t: &T,
    topic: &str,
    kind: MsgKind,
) -> Result<AnyPub, TransportError> {
    struct V<'a, T>(&'a T, &'a str);
    impl<T: Transport> KindVisitor for V<'_, T> {
        type Out = Result<AnyPub, TransportError>;
        fn visit<M: Message>(self) -> Self::Out {
            let p = self.0.publisher(&Topic::<M>::new(self.1))?;
            Ok(Box::new(Erased::<M, _>(p, std::marker::PhantomData)))
        }
    }
    kind.visit(V(t, topic))
}

/// A subscriber on `topic` for messages of `kind`, behind the any-kind interface.
pub fn any_subscriber<T: Transport>(
    t: &T,
    topic: &str,
    kind: MsgKind,
) -> Result<AnySub, TransportError> {
    struct V<'a, T>(&'a T, &'a str);
    impl<T: Transport> KindVisitor for V<'_, T> {
        type Out = Result<AnySub, TransportError>;
        fn visit<M: Message>(self) -> Self::Out {
            let s = self.0.subscriber(&Topic::<M>::new(self.1))?;
            Ok(Box::new(Erased::<M, _>(s, std::marker::PhantomData)))
        }
    }
    kind.visit(V(t, topic))
}

/// Queue depth of lossless subscriptions: the lockstep needs a few samples in flight, the
/// recorder may lag by up to [`CREDIT_WINDOW`] plus one progress interval.
pub const QUEUE_DEPTH: usize = 8192;

/// How many ticks the plant may run ahead of the recorder's last reported tick.
pub const CREDIT_WINDOW: u64 = 4096;

/// A `sched_yield` that returns after longer than this gave the core to another process
/// for a whole time slice (a CPU-bound process beside the run).
const LOADED_YIELD_S: f64 = 1.5e-3;

/// Waits that sleep on the wake-up at once after a yield showed a loaded host.
const SKIP_WAITS: u32 = 4096;

/// Two long yields this close together show a loaded host; one alone does not. On a host
/// with a CPU-bound process beside the run nearly every yield is long, so the second comes
/// within a few waits. Beside the recorder (a fourth process on two cores that now and then
/// holds a core for a burst) a long yield comes about once a second: taking each for a busy
/// host put the three lockstep nodes into sleeping on every wake-up for 4096 waits, 10–30
/// times a run, and left a sixth of both cores idle (`perf`: 9 000 sleeps a second in the
/// plant alone).
const LOADED_AGAIN_S: f64 = 0.05;

thread_local! {
    /// Waits left before `yield:` polling is tried again (per thread: per node).
    static SKIP_POLLING: std::cell::Cell<u32> = const { std::cell::Cell::new(0) };
    /// The thread's clock and the time of its last long yield on it  [s].
    static LAST_LONG_YIELD: std::cell::Cell<(crate::pacing::Stopwatch, Option<f64>)> =
        std::cell::Cell::new((crate::pacing::Stopwatch::start(), None));
}

/// Notes a long yield; true when the one before was less than [`LOADED_AGAIN_S`] ago.
fn long_yield_again() -> bool {
    LAST_LONG_YIELD.with(|c| {
        let (mut clock, prev) = c.get();
        let now = clock.elapsed_s();
        c.set((clock, Some(now)));
        prev.is_some_and(|p| now - p < LOADED_AGAIN_S)
    })
}

/// Receives the next sample of `sub`, waiting by `strategy`, until `timeout` passes.
pub fn recv_wait<M: Stamped, R: Receive<M> + ?Sized>(
    sub: &mut R,
    strategy: WaitStrategy,
    stop: &StopFlag,
    timeout: Duration,
    tick_for_errors: u64,
) -> Result<M, TransportError> {
    if let Some(m) = sub.try_recv()? {
        return Ok(m);
    }
    let mut clock = crate::pacing::Stopwatch::start();
    let timeout_s = timeout.as_secs_f64();
    let timed_out = |clock: &mut crate::pacing::Stopwatch| clock.elapsed_s() > timeout_s;
    let poll = match strategy {
        WaitStrategy::YieldThenSleep { .. } => SKIP_POLLING.with(|c| {
            let n = c.get();
            if n > 0 {
                c.set(n - 1);
            }
            n == 0
        }),
        WaitStrategy::BusyPoll => true,
        WaitStrategy::Sleep => false,
    };
    if poll {
        let budget = match strategy {
            WaitStrategy::YieldThenSleep { spin_us } => spin_us as f64 * 1e-6,
            _ => timeout_s,
        };
        let yield_between = !matches!(strategy, WaitStrategy::BusyPoll);
        let mut n: u32 = 0;
        let mut last = 0.0;
        loop {
            if let Some(m) = sub.try_recv()? {
                return Ok(m);
            }
            n = n.wrapping_add(1);
            if yield_between {
                std::thread::yield_now();
                // Adaptive: a yield that took long means another runnable process had the
                // core. This wait sleeps on the wake-up now; a second long yield soon after
                // means a busy host — polling does not pay, and every poll costs a whole
                // time slice of someone else: sleep at once for the next waits, then try
                // polling again.
                let e = clock.elapsed_s();
                if e - last > LOADED_YIELD_S {
                    if long_yield_again() {
                        SKIP_POLLING.with(|c| c.set(SKIP_WAITS));
                    }
                    break;
                }
                last = e;
                if e > budget {
                    break;
                }
                if n.is_multiple_of(64) && stop.is_set() {
                    return Err(TransportError::Stopped);
                }
            } else {
                std::hint::spin_loop();
                if n.is_multiple_of(64) {
                    if stop.is_set() {
                        return Err(TransportError::Stopped);
                    }
                    if clock.elapsed_s() > budget {
                        break;
                    }
                }
            }
        }
    }
    loop {
        if stop.is_set() {
            return Err(TransportError::Stopped);
        }
        if let Some(m) = sub.try_recv()? {
            return Ok(m);
        }
        if timed_out(&mut clock) {
            return Err(TransportError::Timeout {
                topic: sub.topic().to_string(),
                tick: tick_for_errors,
                timeout_s,
            });
        }
        sub.sleep(Duration::from_millis(50))?;
    }
}

/// Receives the sample of exactly tick `k`; anything else is a lockstep error.
pub fn recv_tick<M: Stamped, R: Receive<M> + ?Sized>(
    sub: &mut R,
    strategy: WaitStrategy,
    stop: &StopFlag,
    timeout: Duration,
    k: u64,
) -> Result<M, TransportError> {
    let m = recv_wait(sub, strategy, stop, timeout, k)?;
    let h: &Header = m.header();
    if h.tick != k {
        if h.tick < k && h.is_final() {
            return Err(TransportError::Ended {
                topic: sub.topic().to_string(),
                last: h.tick,
                tick: k,
            });
        }
        return Err(TransportError::WrongTick {
            topic: sub.topic().to_string(),
            expected: k,
            got: h.tick,
        });
    }
    Ok(m)
}

/// Waits until a publisher has `n` subscribers (the start barrier: samples sent before a
/// subscriber connects would never reach it).
pub fn await_subscribers<M: Stamped, P: Publish<M> + ?Sized>(
    p: &P,
    n: usize,
    stop: &StopFlag,
    timeout: Duration,
) -> Result<(), TransportError> {
    let mut clock = crate::pacing::Stopwatch::start();
    while p.subscribers() < n {
        if stop.is_set() {
            return Err(TransportError::Stopped);
        }
        if clock.elapsed_s() > timeout.as_secs_f64() {
            return Err(TransportError::Backend {
                what: "start barrier",
                topic: p.topic().to_string(),
                detail: format!(
                    "{} of {n} subscribers connected after {:?}",
                    p.subscribers(),
                    timeout
                ),
            });
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

#[cfg(test)]
mod conformance;

#[cfg(test)]
mod tests {
    /// One long yield is a burst beside the run, two within [`super::LOADED_AGAIN_S`] a busy
    /// host; after a quiet spell the count starts over.
    #[test]
    fn only_a_second_long_yield_soon_after_means_a_busy_host() {
        // A fresh thread: the record is per thread.
        std::thread::spawn(|| {
            assert!(!super::long_yield_again(), "the first long yield alone");
            assert!(super::long_yield_again(), "a second one at once");
            std::thread::sleep(std::time::Duration::from_secs_f64(
                super::LOADED_AGAIN_S * 2.0,
            ));
            assert!(!super::long_yield_again(), "one after a quiet spell");
        })
        .join()
        .unwrap();
    }
}
