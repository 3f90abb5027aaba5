//! One conformance suite, run against every backend: ordering and content, lossless
//! back-pressure, the start barrier, lockstep tick checks, and the stop flag.

use super::inproc::InProcess;
use super::iox::{remove_run_files, run_files, Iceoryx2};
use super::*;
use crate::msg::{ForceMsg, Header, SensorMsg, Topic};
use std::sync::atomic::AtomicU64;

fn sensor(k: u64) -> SensorMsg {
    SensorMsg {
        header: Header::new(k, 10_000, false),
        gap_m: k as f64 * 1e-6,
        ..Default::default()
    }
}

/// A backend factory: each call gives a new node on the same bus.
trait Backend: Send + Sync {
    type T: Transport;
    fn node(&self, name: &str) -> Self::T;
    /// Samples a network link holds on the way (socket buffers, the sender's queue) beyond
    /// the subscriber's queue: 0 for shared memory and threads, where a full queue blocks the
    /// publisher at exactly [`QUEUE_DEPTH`].
    fn in_flight(&self) -> u64 {
        0
    }
}

/// Checks that a publisher sending `n` samples to a subscriber that takes none is blocked:
/// at exactly the queue depth without a network, or (with one) at a count that stays put,
/// short of `n`.
fn assert_blocked<B: Backend>(b: &B, sent: &AtomicU64, n: u64, what: &str) {
    let first = sent.load(Ordering::SeqCst);
    if b.in_flight() == 0 {
        assert_eq!(first, QUEUE_DEPTH as u64, "{what}");
        return;
    }
    // The link's buffers (TCP autotuning grows them) fill a while longer; then it holds.
    let (mut before, mut now) = (first, first);
    for _ in 0..8 {
        std::thread::sleep(Duration::from_millis(200));
        now = sent.load(Ordering::SeqCst);
        if now == before {
            break;
        }
        before = now;
    }
    assert!(
        now == before && now >= QUEUE_DEPTH as u64 && now < n,
        "{what}: sent {first}, then {before} and {now} of {n}"
    );
}

struct InBackend(InProcess);
impl Backend for InBackend {
    type T = InProcess;
    fn node(&self, _name: &str) -> InProcess {
        self.0.clone()
    }
}

struct IoxBackend(String, StopFlag);
impl Backend for IoxBackend {
    type T = Iceoryx2;
    fn node(&self, name: &str) -> Iceoryx2 {
        Iceoryx2::new(&self.0, name, self.1.clone(), WaitStrategy::default())
            .expect("iceoryx2 node")
    }
}

/// Receives ticks 0..n in order and unchanged, counting them in `received`.
fn take_in_order<S: Receive<SensorMsg>>(sub: &mut S, n: u64, received: &AtomicU64) {
    let stop = StopFlag::new();
    for k in 0..n {
        let m = recv_tick(
            sub,
            WaitStrategy::default(),
            &stop,
            Duration::from_secs(5),
            k,
        )
        .unwrap();
        assert_eq!(m, sensor(k), "sample {k} changed in transit");
        received.store(k + 1, Ordering::SeqCst);
    }
}

fn ordering_within_the_queue_depth<B: Backend>(b: &B) {
    let n = (QUEUE_DEPTH - 8) as u64;
    let rx = b.node("rx");
    let mut sub = rx
        .subscriber(&Topic::<SensorMsg>::new("/test/sensor"))
        .unwrap();
    let received = AtomicU64::new(0);
    std::thread::scope(|s| {
        s.spawn(|| {
            let tx = b.node("tx");
            let mut p = tx
                .publisher(&Topic::<SensorMsg>::new("/test/sensor"))
                .unwrap();
            await_subscribers(&p, 1, tx.stop(), Duration::from_secs(5)).unwrap();
            for k in 0..n {
                p.send(&sensor(k)).unwrap();
            }
            // Keep the publisher alive until everything is taken (iceoryx2 drops samples
            // of a publisher that goes away).
            while received.load(Ordering::SeqCst) < n {
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        // Nobody receives for a while: everything within the queue depth must wait for us.
        std::thread::sleep(Duration::from_millis(200));
        take_in_order(&mut sub, n, &received);
    });
}

/// Lets a subscriber attach to a publisher that has appeared: iceoryx2 connects the receiving
/// side when the subscriber next polls, and until then a full queue drops instead of blocking.
fn attach<M: Stamped, S: Receive<M>>(sub: &mut S, ready: &AtomicU64) {
    while ready.load(Ordering::SeqCst) == 0 {
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(sub.try_recv().unwrap().is_none());
    ready.store(2, Ordering::SeqCst);
}

fn await_attach(ready: &AtomicU64) {
    ready.store(1, Ordering::SeqCst);
    while ready.load(Ordering::SeqCst) != 2 {
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// A full lossless queue blocks the publisher until the subscriber takes samples; nothing is
/// lost or reordered on the way.
fn full_queue_blocks_the_publisher<B: Backend>(b: &B) {
    let n = (QUEUE_DEPTH + 500) as u64 + b.in_flight();
    let sent = AtomicU64::new(0);
    let received = AtomicU64::new(0);
    let ready = AtomicU64::new(0);
    let rx = b.node("rx3");
    let mut sub = rx
        .subscriber(&Topic::<SensorMsg>::new("/test/sensor"))
        .unwrap();
    std::thread::scope(|s| {
        s.spawn(|| {
            let tx = b.node("tx3");
            let mut p = tx
                .publisher(&Topic::<SensorMsg>::new("/test/sensor"))
                .unwrap();
            await_subscribers(&p, 1, tx.stop(), Duration::from_secs(5)).unwrap();
            await_attach(&ready);
            for k in 0..n {
                p.send(&sensor(k)).unwrap();
                sent.store(k + 1, Ordering::SeqCst);
            }
            while received.load(Ordering::SeqCst) < n {
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        attach(&mut sub, &ready);
        std::thread::sleep(Duration::from_millis(300));
        assert_blocked(b, &sent, n, "publisher must stop at a full queue");
        take_in_order(&mut sub, n, &received);
    });
}

/// A subscriber that exists before the publisher but polls only late (it has not attached
/// yet) still gets every sample: the publisher holds at a full queue instead of skipping it
/// (`replay republish --max` to an external subscriber once lost everything past the queue
/// depth this way).
fn late_attaching_subscriber_loses_nothing<B: Backend>(b: &B) {
    let n = (QUEUE_DEPTH + 500) as u64 + b.in_flight();
    let sent = AtomicU64::new(0);
    let received = AtomicU64::new(0);
    let rx = b.node("rx5");
    let mut sub = rx
        .subscriber(&Topic::<SensorMsg>::new("/test/sensor"))
        .unwrap();
    std::thread::scope(|s| {
        s.spawn(|| {
            let tx = b.node("tx5");
            let mut p = tx
                .publisher(&Topic::<SensorMsg>::new("/test/sensor"))
                .unwrap();
            await_subscribers(&p, 1, tx.stop(), Duration::from_secs(5)).unwrap();
            for k in 0..n {
                p.send(&sensor(k)).unwrap();
                sent.store(k + 1, Ordering::SeqCst);
            }
            while received.load(Ordering::SeqCst) < n {
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        // No poll at all until the publisher has long filled the queue.
        while sent.load(Ordering::SeqCst) < QUEUE_DEPTH as u64 {
            std::thread::sleep(Duration::from_millis(1));
        }
        std::thread::sleep(Duration::from_millis(300));
        assert_blocked(
            b,
            &sent,
            n,
            "publisher must hold at the full queue of a subscriber that has not attached",
        );
        take_in_order(&mut sub, n, &received);
    });
}

/// A publisher blocked on a consumer that never takes anything returns `Stopped` once the
/// stop flag is set (Ctrl-C must reach it). Sets the backend's stop flag: run it last.
fn stop_releases_a_blocked_publisher<B: Backend>(b: &B) {
    let rx = b.node("rx4");
    let mut sub = rx
        .subscriber(&Topic::<SensorMsg>::new("/test/sensor"))
        .unwrap();
    let tx = b.node("tx4");
    let mut p = tx
        .publisher(&Topic::<SensorMsg>::new("/test/sensor"))
        .unwrap();
    await_subscribers(&p, 1, tx.stop(), Duration::from_secs(5)).unwrap();
    let ready = AtomicU64::new(1);
    attach(&mut sub, &ready);
    let sent = AtomicU64::new(0);
    let flag = tx.stop().clone();
    let limit = QUEUE_DEPTH as u64 + 500 + b.in_flight();
    let mut since_last_send = 0.0;
    std::thread::scope(|s| {
        s.spawn(|| {
            // Once the publisher is blocked (the queue full, and over a network the link's
            // buffers too), request the stop.
            while sent.load(Ordering::SeqCst) < QUEUE_DEPTH as u64 {
                std::thread::sleep(Duration::from_millis(1));
            }
            assert_blocked(b, &sent, limit, "the publisher did not block");
            std::thread::sleep(Duration::from_millis(200));
            flag.set();
        });
        let mut k = 0;
        loop {
            let mut t = crate::pacing::Stopwatch::start();
            match p.send(&sensor(k)) {
                Ok(()) => {
                    k += 1;
                    sent.store(k, Ordering::SeqCst);
                    assert!(k < limit, "never blocked");
                }
                Err(TransportError::Stopped) => {
                    since_last_send = t.elapsed_s();
                    break;
                }
                other => panic!("blocked send not released by the stop flag: {other:?}"),
            }
        }
    });
    assert!(
        since_last_send >= 0.15,
        "the send did not block on the full queue ({since_last_send} s)"
    );
}

fn lockstep_checks<B: Backend>(b: &B) {
    let rx = b.node("rx2");
    let mut sub = rx
        .subscriber(&Topic::<ForceMsg>::new("/test/force"))
        .unwrap();
    let tx = b.node("tx2");
    let mut p = tx
        .publisher(&Topic::<ForceMsg>::new("/test/force"))
        .unwrap();
    let stop = StopFlag::new();
    // Samples sent before a route exists vanish on a network: the start barrier first.
    await_subscribers(&p, 1, tx.stop(), Duration::from_secs(5)).unwrap();
    p.send(&ForceMsg {
        header: Header::new(5, 1, false),
        force_n: 1.0,
    })
    .unwrap();
    match recv_tick(
        &mut sub,
        WaitStrategy::default(),
        &stop,
        Duration::from_secs(1),
        4,
    ) {
        Err(TransportError::WrongTick {
            expected: 4,
            got: 5,
            ..
        }) => {}
        other => panic!("wrong tick not detected: {other:?}"),
    }
    p.send(&ForceMsg {
        header: Header::new(6, 1, true),
        force_n: 1.0,
    })
    .unwrap();
    match recv_tick(
        &mut sub,
        WaitStrategy::default(),
        &stop,
        Duration::from_secs(1),
        7,
    ) {
        Err(TransportError::Ended {
            last: 6, tick: 7, ..
        }) => {}
        other => panic!("end not detected: {other:?}"),
    }
    match recv_tick(
        &mut sub,
        WaitStrategy::Sleep,
        &stop,
        Duration::from_millis(100),
        7,
    ) {
        Err(TransportError::Timeout { tick: 7, .. }) => {}
        other => panic!("timeout not reported: {other:?}"),
    }
    stop.set();
    match recv_tick(
        &mut sub,
        WaitStrategy::default(),
        &stop,
        Duration::from_secs(5),
        7,
    ) {
        Err(TransportError::Stopped) => {}
        other => panic!("stop not honoured: {other:?}"),
    }
}

#[test]
fn inprocess_backend_conforms() {
    let b = InBackend(InProcess::new(StopFlag::new()));
    ordering_within_the_queue_depth(&b);
    lockstep_checks(&b);
    full_queue_blocks_the_publisher(&b);
    late_attaching_subscriber_loses_nothing(&b);
    stop_releases_a_blocked_publisher(&b);
}

#[test]
fn iceoryx2_backend_conforms_and_cleans_up() {
    struct Cleanup(String);
    impl Drop for Cleanup {
        fn drop(&mut self) {
            let _ = remove_run_files(&self.0);
        }
    }
    let id = format!("conf{}", std::process::id());
    let _guard = Cleanup(id.clone());
    {
        let b = IoxBackend(id.clone(), StopFlag::new());
        ordering_within_the_queue_depth(&b);
        lockstep_checks(&b);
        full_queue_blocks_the_publisher(&b);
        late_attaching_subscriber_loses_nothing(&b);
        stop_releases_a_blocked_publisher(&b);
    }
    remove_run_files(&id).unwrap();
    assert!(run_files(&id).is_empty(), "{:?}", run_files(&id));
}

/// The Zenoh backend: every node a session of its own on loopback (listening on a free port,
/// connected to a hub session; gossip makes the mesh), as nodes on several hosts are.
#[cfg(feature = "zenoh")]
struct ZBackend {
    run: String,
    hub: String,
    stop: StopFlag,
    batching: bool,
}

#[cfg(feature = "zenoh")]
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

#[cfg(feature = "zenoh")]
impl Backend for ZBackend {
    type T = super::zenoh::Zenoh;
    fn node(&self, name: &str) -> Self::T {
        super::zenoh::Zenoh::new(
            &self.run,
            name,
            self.stop.clone(),
            WaitStrategy::default(),
            &super::zenoh::Endpoints {
                listen: vec![format!("tcp/127.0.0.1:{}", free_port())],
                connect: vec![self.hub.clone()],
                link_auth: None,
            },
        )
        .inspect(|z| z.set_batching(self.batching))
        .expect("zenoh session")
    }
    fn in_flight(&self) -> u64 {
        // A subscriber's FIFO counts Zenoh messages: batched, each holds up to MAX_BATCH
        // samples, so the queue blocks that much later.
        if self.batching {
            (QUEUE_DEPTH * super::zenoh::MAX_BATCH) as u64 + 100_000
        } else {
            100_000
        }
    }
}

/// Plain, then with batching (placed runs' nodes: samples held until the node waits, or
/// 5 ms). One after the other in one test: a full FIFO blocks the Zenoh reception task that
/// delivers into it, and the tasks are shared by every session of a process, so two suites
/// filling queues at once in one process starve each other (a node process has one session).
#[cfg(feature = "zenoh")]
#[test]
fn zenoh_backend_conforms() {
    zenoh_suite(false);
    zenoh_suite(true);
}

#[cfg(feature = "zenoh")]
fn zenoh_suite(batching: bool) {
    let hub = format!("tcp/127.0.0.1:{}", free_port());
    let run = format!(
        "conf{}{}",
        std::process::id(),
        if batching { "b" } else { "u" }
    );
    let _hub = super::zenoh::Zenoh::new(
        &run,
        "hub",
        StopFlag::new(),
        WaitStrategy::default(),
        &super::zenoh::Endpoints {
            listen: vec![hub.clone()],
            connect: vec![],
            link_auth: None,
        },
    )
    .unwrap();
    let b = ZBackend {
        run,
        hub,
        stop: StopFlag::new(),
        batching,
    };
    ordering_within_the_queue_depth(&b);
    lockstep_checks(&b);
    full_queue_blocks_the_publisher(&b);
    late_attaching_subscriber_loses_nothing(&b);
    stop_releases_a_blocked_publisher(&b);
}

#[test]
fn wait_strategies_parse() {
    assert_eq!(
        "yield:50".parse::<WaitStrategy>().unwrap(),
        WaitStrategy::YieldThenSleep { spin_us: 50 }
    );
    assert_eq!(
        "sleep".parse::<WaitStrategy>().unwrap(),
        WaitStrategy::Sleep
    );
    assert!("fast".parse::<WaitStrategy>().is_err());
}
