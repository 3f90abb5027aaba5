//! Zenoh backend: nodes on several hosts (issue 11). Each node opens one Zenoh session in peer
//! mode over TCP (multicast scouting off: the endpoints are given, [`Endpoints`]); a topic is
//! the key `emslev/<run>/data<topic>`, its samples the CDR bytes the record uses.
//!
//! - **Lossless and ordered**: per-tick topics publish reliably with congestion control
//!   Block and `express` (no batching: the lockstep sends one small sample per hop); a
//!   subscriber's FIFO holds [`QUEUE_DEPTH`] samples and blocks Zenoh's reception when full,
//!   which back-pressures the TCP link and the publisher — never a drop. Zenoh has no
//!   end-to-end acknowledgement, so the lockstep's tick stamps ([`super::recv_tick`]) are what
//!   detects a gap. `/progress` is lossy (congestion control Drop, a ring of 16).
//! - **Start barrier**: every port declares a liveliness token
//!   (`emslev/<run>/sub<topic>/<node>/<n>`, `…/pub…`) after its subscriber or publisher, on
//!   the same session, so a publisher that sees a subscriber's token has its declaration too
//!   (samples put before a route exists vanish in Zenoh); `subscribers()` and `publishers()`
//!   count the tokens, and `await_subscribers` waits on them as on iceoryx2.
//! - **A lost peer** (its session closed, its lease expired, the link down) drops its tokens:
//!   a subscriber waiting for a sample whose producers are all gone fails at once, naming the
//!   topic, instead of waiting for the input timeout; the lease is [`LEASE_MS`].

use super::{Publish, Receive, StopFlag, Transport, TransportError, WaitStrategy, QUEUE_DEPTH};
use crate::msg::{Message, Topic};
use std::collections::HashSet;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::handlers::{FifoChannel, FifoChannelHandler, RingChannel, RingChannelHandler};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};
use zenoh::Wait;

/// How long a peer may be silent before its session counts as lost  [ms] (Zenoh's default is
/// 10 s; a lost peer should stop a run within a few seconds).
pub const LEASE_MS: u64 = 3000;

/// Where a node's session listens and whom it connects to (`tcp/ADDR:PORT`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Endpoints {
    /// Endpoints this session listens on.
    pub listen: Vec<String>,
    /// Endpoints this session connects to.
    pub connect: Vec<String>,
}

fn err(what: &'static str, topic: &str, e: impl std::fmt::Display) -> TransportError {
    TransportError::Backend {
        what,
        topic: topic.to_string(),
        detail: e.to_string(),
    }
}

/// The Zenoh configuration of a node: peer mode, TCP only, no multicast scouting, the given
/// endpoints, a short lease.
pub fn config(e: &Endpoints) -> Result<zenoh::Config, TransportError> {
    let list = |v: &[String]| -> String {
        let q: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
        format!("[{}]", q.join(","))
    };
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v).map_err(|e| err("zenoh config", k, e))
    };
    set(&mut c, "mode", "\"peer\"")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "listen/endpoints", &list(&e.listen))?;
    set(&mut c, "connect/endpoints", &list(&e.connect))?;
    set(&mut c, "transport/link/tx/lease", &LEASE_MS.to_string())?;
    set(&mut c, "transport/link/tx/keep_alive", "4")?;
    // A publisher blocked by back-pressure waits this long before Zenoh closes the session
    // [µs] (Zenoh's default): closing the session is also the only way to release a put
    // blocked on a consumer that takes nothing, so a stop with such a consumer takes up to
    // this long (the launcher escalates to SIGKILL after 5 s). The lockstep's credits keep
    // queues from filling in a run; a dead peer ends by its lease.
    set(
        &mut c,
        "transport/link/tx/queue/congestion_control/block/wait_before_close",
        "5000000",
    )?;
    // Connect retries: a peer that starts later is found within a few hundred ms.
    set(
        &mut c,
        "connect/retry",
        "{ period_init_ms: 50, period_max_ms: 500, period_increase_factor: 2 }",
    )?;
    set(&mut c, "connect/timeout_ms", "-1")?;
    // Small socket buffers: a lockstep keeps a few samples in flight, and a consumer's full
    // queue must back-pressure its publisher at once, not after megabytes of buffering (a
    // reception blocked on a full queue for longer than the lease loses the link: Zenoh
    // closes it, and the lockstep then fails on the gap — never silently).
    set(&mut c, "transport/link/tcp/so_sndbuf", "131072")?;
    set(&mut c, "transport/link/tcp/so_rcvbuf", "131072")?;
    Ok(c)
}

/// One node's session on the bus of a run.
#[derive(Clone)]
pub struct Zenoh {
    inner: Arc<Inner>,
    run: String,
    node: String,
    stop: StopFlag,
    strategy: WaitStrategy,
    ports: Arc<AtomicU64>,
}

struct Inner {
    session: zenoh::Session,
    /// Sends begun and sends ended: a send is in progress while they differ.
    sends: AtomicU64,
    sent: AtomicU64,
}

impl Zenoh {
    /// Opens the session of node `node` of run `run_id`.
    pub fn new(
        run_id: &str,
        node: &str,
        stop: StopFlag,
        strategy: WaitStrategy,
        endpoints: &Endpoints,
    ) -> Result<Self, TransportError> {
        let session = zenoh::open(config(endpoints)?)
            .wait()
            .map_err(|e| err("open zenoh session", node, e))?;
        let inner = Arc::new(Inner {
            session,
            sends: AtomicU64::new(0),
            sent: AtomicU64::new(0),
        });
        // A put blocked by a consumer that takes nothing does not see the stop flag: once a
        // stop is requested and the same send has been blocked for 150 ms, close the session,
        // which releases it (the send then reports Stopped). The watcher ends with the node.
        let weak = Arc::downgrade(&inner);
        let flag = stop.clone();
        std::thread::Builder::new()
            .name("zenoh-stop".into())
            .spawn(move || {
                let mut blocked = (u64::MAX, 0u32);
                loop {
                    std::thread::sleep(Duration::from_millis(50));
                    let Some(i) = weak.upgrade() else { return };
                    let (a, b) = (
                        i.sends.load(Ordering::SeqCst),
                        i.sent.load(Ordering::SeqCst),
                    );
                    if !flag.is_set() || a == b {
                        blocked = (u64::MAX, 0);
                        continue;
                    }
                    blocked = if blocked.0 == a {
                        (a, blocked.1 + 1)
                    } else {
                        (a, 1)
                    };
                    if blocked.1 >= 3 {
                        let _ = i.session.close().wait();
                        return;
                    }
                }
            })
            .map_err(|e| err("start thread", node, e))?;
        Ok(Self {
            inner,
            run: run_id.to_string(),
            node: node.replace('/', "-"),
            stop,
            strategy,
            ports: Arc::new(AtomicU64::new(0)),
        })
    }

    /// The session (for liveliness of whole nodes, agents).
    pub fn session(&self) -> &zenoh::Session {
        &self.inner.session
    }

    fn data_key(&self, topic: &str) -> String {
        format!("emslev/{}/data{topic}", self.run)
    }

    fn token_key(&self, side: &str, topic: &str) -> String {
        let n = self.ports.fetch_add(1, Ordering::Relaxed);
        format!(
            "emslev/{}/{side}{topic}/{}/{}-{n}",
            self.run,
            self.node,
            std::process::id()
        )
    }

    /// Counts the live tokens of one side of a topic.
    fn watch(&self, side: &str, topic: &str) -> Result<Watch, TransportError> {
        let set: Arc<Mutex<HashSet<String>>> = Arc::default();
        let s2 = set.clone();
        let sub = self
            .inner
            .session
            .liveliness()
            .declare_subscriber(format!("emslev/{}/{side}{topic}/*/*", self.run))
            .history(true)
            .callback(move |s: Sample| {
                let mut g = s2.lock().unwrap_or_else(|p| p.into_inner());
                let k = s.key_expr().to_string();
                match s.kind() {
                    SampleKind::Put => {
                        g.insert(k);
                    }
                    SampleKind::Delete => {
                        g.remove(&k);
                    }
                }
            })
            .wait()
            .map_err(|e| err("liveliness subscriber", topic, e))?;
        Ok(Watch { set, _sub: sub })
    }
}

/// The live tokens of one side of a topic.
struct Watch {
    set: Arc<Mutex<HashSet<String>>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl Watch {
    fn count(&self) -> usize {
        self.set.lock().unwrap_or_else(|p| p.into_inner()).len()
    }
}

/// A publisher.
pub struct ZPub<M: Message> {
    publ: zenoh::pubsub::Publisher<'static>,
    inner: Arc<Inner>,
    stop: StopFlag,
    subs: Watch,
    _token: zenoh::liveliness::LivelinessToken,
    buf: Vec<u8>,
    topic: String,
    _m: std::marker::PhantomData<fn(M)>,
}

impl<M: Message> Publish<M> for ZPub<M> {
    fn send(&mut self, m: &M) -> Result<(), TransportError> {
        crate::codec::encode(crate::codec::Encoding::Cdr, m, &mut self.buf);
        if self.stop.is_set() && self.inner.session.is_closed() {
            return Err(TransportError::Stopped);
        }
        self.inner.sends.fetch_add(1, Ordering::SeqCst);
        let r = self.publ.put(self.buf.as_slice()).wait();
        self.inner.sent.fetch_add(1, Ordering::SeqCst);
        match r {
            Ok(()) if !self.inner.session.is_closed() => Ok(()),
            _ if self.stop.is_set() => Err(TransportError::Stopped),
            Ok(()) => Err(err("send", &self.topic, "the zenoh session is closed")),
            Err(e) => Err(err("send", &self.topic, e)),
        }
    }
    fn subscribers(&self) -> usize {
        self.subs.count()
    }
    fn topic(&self) -> &str {
        &self.topic
    }
}

/// A lossless subscriber's FIFO, or the ring of a lossy one.
enum Handler {
    Fifo(zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>),
    Ring(zenoh::pubsub::Subscriber<RingChannelHandler<Sample>>),
}

impl Handler {
    fn try_recv(&self) -> zenoh::Result<Option<Sample>> {
        match self {
            Self::Fifo(s) => s.handler().try_recv(),
            Self::Ring(s) => s.handler().try_recv(),
        }
    }
    fn recv_timeout(&self, t: Duration) -> zenoh::Result<Option<Sample>> {
        match self {
            Self::Fifo(s) => s.handler().recv_timeout(t),
            Self::Ring(s) => s.handler().recv_timeout(t),
        }
    }
}

/// A subscriber.
pub struct ZSub<M: Message> {
    sub: Handler,
    pubs: Watch,
    _token: zenoh::liveliness::LivelinessToken,
    pending: Option<Sample>,
    seen_publisher: bool,
    topic: String,
    _m: std::marker::PhantomData<fn() -> M>,
}

impl<M: Message> ZSub<M> {
    fn decode(&self, s: &Sample) -> Result<M, TransportError> {
        let bytes = s.payload().to_bytes();
        crate::codec::decode::<M>(crate::codec::Encoding::Cdr, &bytes)
            .map_err(|e| err("decode", &self.topic, e))
    }

    fn take(&mut self) -> Result<Option<Sample>, TransportError> {
        if let Some(s) = self.pending.take() {
            return Ok(Some(s));
        }
        self.sub
            .try_recv()
            .map_err(|e| err("receive", &self.topic, e))
    }
}

impl<M: Message> Receive<M> for ZSub<M> {
    fn try_recv(&mut self) -> Result<Option<M>, TransportError> {
        match self.take()? {
            Some(s) => self.decode(&s).map(Some),
            None => Ok(None),
        }
    }
    fn sleep(&mut self, timeout: Duration) -> Result<(), TransportError> {
        if self.pending.is_some() {
            return Ok(());
        }
        let n = self.pubs.count();
        self.seen_publisher |= n > 0;
        if n == 0 && self.seen_publisher && M::LOSSLESS {
            // Every producer of this topic left (its session closed or its lease ran out)
            // and nothing is queued: no sample will come.
            if let Some(s) = self.take()? {
                self.pending = Some(s);
                return Ok(());
            }
            return Err(TransportError::Backend {
                what: "peer lost",
                topic: self.topic.clone(),
                detail: "every producer of this topic left the run (session closed, lease expired or link down)".into(),
            });
        }
        self.pending = self
            .sub
            .recv_timeout(timeout)
            .map_err(|e| err("receive", &self.topic, e))?;
        Ok(())
    }
    fn publishers(&self) -> usize {
        self.pubs.count()
    }
    fn topic(&self) -> &str {
        &self.topic
    }
}

impl Transport for Zenoh {
    type Pub<M: Message> = ZPub<M>;
    type Sub<M: Message> = ZSub<M>;

    fn publisher<M: Message>(&self, topic: &Topic<M>) -> Result<ZPub<M>, TransportError> {
        let name = topic.name();
        let publ = self
            .inner
            .session
            .declare_publisher(self.data_key(name))
            .congestion_control(if M::LOSSLESS {
                CongestionControl::Block
            } else {
                CongestionControl::Drop
            })
            .express(true)
            .wait()
            .map_err(|e| err("publisher", name, e))?;
        let subs = self.watch("sub", name)?;
        let token = self
            .inner
            .session
            .liveliness()
            .declare_token(self.token_key("pub", name))
            .wait()
            .map_err(|e| err("liveliness token", name, e))?;
        Ok(ZPub {
            publ,
            inner: self.inner.clone(),
            stop: self.stop.clone(),
            subs,
            _token: token,
            buf: Vec::with_capacity(256),
            topic: name.to_string(),
            _m: std::marker::PhantomData,
        })
    }

    fn subscriber<M: Message>(&self, topic: &Topic<M>) -> Result<ZSub<M>, TransportError> {
        let name = topic.name();
        let key = self.data_key(name);
        let b = self.inner.session.declare_subscriber(key);
        let sub = if M::LOSSLESS {
            Handler::Fifo(
                b.with(FifoChannel::new(QUEUE_DEPTH))
                    .wait()
                    .map_err(|e| err("subscriber", name, e))?,
            )
        } else {
            Handler::Ring(
                b.with(RingChannel::new(16))
                    .wait()
                    .map_err(|e| err("subscriber", name, e))?,
            )
        };
        let pubs = self.watch("pub", name)?;
        let token = self
            .inner
            .session
            .liveliness()
            .declare_token(self.token_key("sub", name))
            .wait()
            .map_err(|e| err("liveliness token", name, e))?;
        Ok(ZSub {
            sub,
            pubs,
            _token: token,
            pending: None,
            seen_publisher: false,
            topic: name.to_string(),
            _m: std::marker::PhantomData,
        })
    }

    fn stop(&self) -> &StopFlag {
        &self.stop
    }

    fn strategy(&self) -> WaitStrategy {
        self.strategy
    }
}
