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
    /// The run's link credentials: a private file with one line `user:password`, presented
    /// to every peer and required of every peer (Zenoh user/password authentication); `None`:
    /// links are not authenticated.
    pub link_auth: Option<std::path::PathBuf>,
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
    if let Some(f) = &e.link_auth {
        let cr =
            crate::credentials::read_credentials(f).map_err(|d| err("link credentials", "", d))?;
        let path = f
            .to_str()
            .ok_or_else(|| err("link credentials", "", "not a UTF-8 path"))?;
        let q = |x: &str| serde_json::to_string(x).unwrap_or_default();
        set(&mut c, "transport/auth/usrpwd/user", &q(&cr.user))?;
        set(&mut c, "transport/auth/usrpwd/password", &q(cr.password()))?;
        set(&mut c, "transport/auth/usrpwd/dictionary_file", &q(path))?;
    }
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
    /// The node's stop flag (a put released by closing the session reports Stopped).
    stop: StopFlag,
    /// Coalesce samples into one Zenoh message until the node waits (see [`Zenoh::flush`]).
    batching: std::sync::atomic::AtomicBool,
    /// Some publisher holds samples not yet put.
    pending: std::sync::atomic::AtomicBool,
    /// Every publisher's batch, for [`Zenoh::flush`].
    batches: Mutex<Vec<std::sync::Weak<Mutex<Batch>>>>,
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
            stop: stop.clone(),
            batching: Default::default(),
            pending: Default::default(),
            batches: Default::default(),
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

    /// Coalesce samples: a publisher keeps what it sends until [`MAX_BATCH`] samples or
    /// [`MAX_BATCH_BYTES`] are together, or until this node waits for input (any of its
    /// subscribers finds nothing: [`Zenoh::flush`]), then puts them as one Zenoh message. A
    /// node never waits holding samples, so the lockstep cannot deadlock and a round trip is
    /// not delayed; a node running ahead on a lookahead link sends its samples by the
    /// hundred instead of one TCP write each (the cost per sample on this host: ~80 µs of CPU
    /// one by one). A stream's last sample (FINAL) and lossy topics (`/progress`) are never
    /// held. Off by default; not for paced (realtime) runs, which sleep between ticks.
    pub fn set_batching(&self, on: bool) {
        let was = self.inner.batching.swap(on, Ordering::SeqCst);
        if !on {
            let _ = self.flush();
            return;
        }
        if was {
            return;
        }
        // A node may also wait for what is no input (a start barrier, the end of a run) or
        // find every input there for a long while: no sample stays held for longer than
        // FLUSH_EVERY. A put blocked here counts as a blocked send for the stop watcher.
        let weak = Arc::downgrade(&self.inner);
        let _ = std::thread::Builder::new()
            .name("zenoh-flush".into())
            .spawn(move || loop {
                std::thread::sleep(FLUSH_EVERY);
                let Some(i) = weak.upgrade() else { return };
                if !i.batching.load(Ordering::Relaxed) || i.session.is_closed() {
                    return;
                }
                let _ = flush_inner(&i);
            });
    }

    /// Puts every sample a publisher of this session holds back.
    pub fn flush(&self) -> Result<(), TransportError> {
        flush_inner(&self.inner)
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

/// Longest a sample is held in a batch while its node is busy  (see [`Zenoh::set_batching`]).
pub const FLUSH_EVERY: Duration = Duration::from_millis(5);

/// Most samples in one Zenoh message.
pub const MAX_BATCH: usize = 256;
/// Most bytes in one Zenoh message (a batch is put once it reaches this).
pub const MAX_BATCH_BYTES: usize = 16 * 1024;

/// The samples a publisher holds: each its CDR bytes after a little-endian u32 length.
struct Batch {
    publ: zenoh::pubsub::Publisher<'static>,
    buf: Vec<u8>,
    n: usize,
    topic: String,
}

fn put_batch(inner: &Inner, b: &mut Batch) -> Result<(), TransportError> {
    if b.n == 0 {
        return Ok(());
    }
    if inner.stop.is_set() && inner.session.is_closed() {
        return Err(TransportError::Stopped);
    }
    inner.sends.fetch_add(1, Ordering::SeqCst);
    let r = b.publ.put(b.buf.as_slice()).wait();
    inner.sent.fetch_add(1, Ordering::SeqCst);
    b.buf.clear();
    b.n = 0;
    match r {
        Ok(()) if !inner.session.is_closed() => Ok(()),
        _ if inner.stop.is_set() => Err(TransportError::Stopped),
        Ok(()) => Err(err("send", &b.topic, "the zenoh session is closed")),
        Err(e) => Err(err("send", &b.topic, e)),
    }
}

fn flush_inner(inner: &Inner) -> Result<(), TransportError> {
    if !inner.pending.swap(false, Ordering::SeqCst) {
        return Ok(());
    }
    let batches: Vec<Arc<Mutex<Batch>>> = {
        let mut g = inner.batches.lock().unwrap_or_else(|p| p.into_inner());
        g.retain(|w| w.strong_count() > 0);
        g.iter().filter_map(|w| w.upgrade()).collect()
    };
    let mut first = Ok(());
    for b in batches {
        let mut b = b.lock().unwrap_or_else(|p| p.into_inner());
        let r = put_batch(inner, &mut b);
        if first.is_ok() {
            first = r;
        }
    }
    first
}

/// A publisher.
pub struct ZPub<M: Message> {
    batch: Arc<Mutex<Batch>>,
    inner: Arc<Inner>,
    stop: StopFlag,
    subs: Watch,
    _token: zenoh::liveliness::LivelinessToken,
    buf: Vec<u8>,
    topic: String,
    _m: std::marker::PhantomData<fn(M)>,
}

impl<M: Message> Drop for ZPub<M> {
    fn drop(&mut self) {
        let mut b = self.batch.lock().unwrap_or_else(|p| p.into_inner());
        let _ = put_batch(&self.inner, &mut b);
    }
}

impl<M: Message> Publish<M> for ZPub<M> {
    fn send(&mut self, m: &M) -> Result<(), TransportError> {
        crate::codec::encode(crate::codec::Encoding::Cdr, m, &mut self.buf);
        if self.stop.is_set() && self.inner.session.is_closed() {
            return Err(TransportError::Stopped);
        }
        let mut b = self.batch.lock().unwrap_or_else(|p| p.into_inner());
        b.buf
            .extend_from_slice(&(self.buf.len() as u32).to_le_bytes());
        b.buf.extend_from_slice(&self.buf);
        b.n += 1;
        // The last sample of a stream and the lossy reports (the recorder's acknowledgement)
        // leave at once: their sender may wait next on something that is no input.
        if !self.inner.batching.load(Ordering::Relaxed)
            || !M::LOSSLESS
            || m.header().is_final()
            || b.n >= MAX_BATCH
            || b.buf.len() >= MAX_BATCH_BYTES
        {
            put_batch(&self.inner, &mut b)
        } else {
            self.inner.pending.store(true, Ordering::SeqCst);
            Ok(())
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
    inner: Arc<Inner>,
    pubs: Watch,
    _token: zenoh::liveliness::LivelinessToken,
    /// Samples of batches received and not yet taken.
    queue: std::collections::VecDeque<M>,
    seen_publisher: bool,
    topic: String,
    _m: std::marker::PhantomData<fn() -> M>,
}

impl<M: Message> ZSub<M> {
    /// Splits a Zenoh message into its samples, in order, onto the queue.
    fn unpack(&mut self, s: &Sample) -> Result<(), TransportError> {
        let bytes = s.payload().to_bytes();
        let mut rest: &[u8] = &bytes;
        while !rest.is_empty() {
            let bad = || err("decode", &self.topic, "a batch cut short");
            let len = u32::from_le_bytes(
                rest.get(..4)
                    .ok_or_else(bad)?
                    .try_into()
                    .map_err(|_| bad())?,
            ) as usize;
            let one = rest.get(4..4 + len).ok_or_else(bad)?;
            let m = crate::codec::decode::<M>(crate::codec::Encoding::Cdr, one)
                .map_err(|e| err("decode", &self.topic, e))?;
            self.queue.push_back(m);
            rest = &rest[4 + len..];
        }
        Ok(())
    }

    fn fill(&mut self) -> Result<(), TransportError> {
        while self.queue.is_empty() {
            match self
                .sub
                .try_recv()
                .map_err(|e| err("receive", &self.topic, e))?
            {
                Some(s) => self.unpack(&s)?,
                None => return Ok(()),
            }
        }
        Ok(())
    }
}

impl<M: Message> Receive<M> for ZSub<M> {
    fn try_recv(&mut self) -> Result<Option<M>, TransportError> {
        self.fill()?;
        match self.queue.pop_front() {
            Some(m) => Ok(Some(m)),
            None => {
                // About to wait: nothing this node holds back may be what the others wait for.
                flush_inner(&self.inner)?;
                Ok(None)
            }
        }
    }
    fn sleep(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.fill()?;
        if !self.queue.is_empty() {
            return Ok(());
        }
        flush_inner(&self.inner)?;
        let n = self.pubs.count();
        self.seen_publisher |= n > 0;
        if n == 0 && self.seen_publisher && M::LOSSLESS {
            // Every producer of this topic left (its session closed or its lease ran out)
            // and nothing is queued: no sample will come.
            self.fill()?;
            if !self.queue.is_empty() {
                return Ok(());
            }
            return Err(TransportError::Backend {
                what: "peer lost",
                topic: self.topic.clone(),
                detail: "every producer of this topic left the run (session closed, lease expired or link down)".into(),
            });
        }
        if let Some(s) = self
            .sub
            .recv_timeout(timeout)
            .map_err(|e| err("receive", &self.topic, e))?
        {
            self.unpack(&s)?;
        }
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
        let batch = Arc::new(Mutex::new(Batch {
            publ,
            buf: Vec::with_capacity(1024),
            n: 0,
            topic: name.to_string(),
        }));
        self.inner
            .batches
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(Arc::downgrade(&batch));
        Ok(ZPub {
            batch,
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
            inner: self.inner.clone(),
            pubs,
            _token: token,
            queue: Default::default(),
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
