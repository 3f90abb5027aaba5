//! One conformance suite, run against every backend: ordering and content, lossless
//! back-pressure, the start barrier, lockstep tick checks, and the stop flag.

use super::inproc::InProcess;
use super::iox::{remove_run_files, run_files, Iceoryx2};
use super::*;
use crate::msg::{ForceMsg, Header, SensorMsg};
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

fn ordering_within_the_queue_depth<B: Backend>(b: &B) {
    let n = (QUEUE_DEPTH - 8) as u64;
    let rx = b.node("rx");
    let mut sub = rx.subscriber::<SensorMsg>().unwrap();
    let received = AtomicU64::new(0);
    std::thread::scope(|s| {
        s.spawn(|| {
            let tx = b.node("tx");
            let mut p = tx.publisher::<SensorMsg>().unwrap();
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
        let stop = StopFlag::new();
        for k in 0..n {
            let m = recv_tick(
                &mut sub,
                WaitStrategy::default(),
                &stop,
                Duration::from_secs(5),
                k,
            )
            .unwrap();
            assert_eq!(m, sensor(k), "sample {k} changed in transit");
            received.store(k + 1, Ordering::SeqCst);
        }
    });
}

/// The in-process backend is stronger: a full queue blocks the publisher.
fn inprocess_blocks_on_a_full_queue(b: &InBackend) {
    let n = (QUEUE_DEPTH + 500) as u64;
    let sent = AtomicU64::new(0);
    let rx = b.node("rx");
    let mut sub = rx.subscriber::<SensorMsg>().unwrap();
    std::thread::scope(|s| {
        s.spawn(|| {
            let mut p = b.node("tx").publisher::<SensorMsg>().unwrap();
            for k in 0..n {
                p.send(&sensor(k)).unwrap();
                sent.store(k + 1, Ordering::SeqCst);
            }
        });
        std::thread::sleep(Duration::from_millis(200));
        assert_eq!(
            sent.load(Ordering::SeqCst),
            QUEUE_DEPTH as u64,
            "publisher must stop at a full queue"
        );
        let stop = StopFlag::new();
        for k in 0..n {
            assert_eq!(
                recv_tick(
                    &mut sub,
                    WaitStrategy::default(),
                    &stop,
                    Duration::from_secs(5),
                    k
                )
                .unwrap(),
                sensor(k)
            );
        }
    });
}

fn lockstep_checks<B: Backend>(b: &B) {
    let rx = b.node("rx2");
    let mut sub = rx.subscriber::<ForceMsg>().unwrap();
    let tx = b.node("tx2");
    let mut p = tx.publisher::<ForceMsg>().unwrap();
    let stop = StopFlag::new();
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
    inprocess_blocks_on_a_full_queue(&InBackend(InProcess::new(StopFlag::new())));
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
    }
    remove_run_files(&id).unwrap();
    assert!(run_files(&id).is_empty(), "{:?}", run_files(&id));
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
