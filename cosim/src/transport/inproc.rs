//! In-process backend: every node a thread, every subscription a bounded queue with condition
//! variables. A real transport with the same semantics as iceoryx2 (lossless back-pressure,
//! latest-only progress), not a mock.

use super::{Publish, Receive, StopFlag, Transport, TransportError, WaitStrategy, QUEUE_DEPTH};
use crate::msg::{Message, Topic};
use std::any::Any;
use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

struct Chan<M> {
    q: Mutex<VecDeque<M>>,
    data: Condvar,
    space: Condvar,
    /// Threads waiting on `data` / `space`, counted under `q`'s lock: a push or pop notifies
    /// only when someone waits (a condition variable's notify is a futex syscall even when
    /// no one does — two per message, most of the in-process run's cost before).
    data_waiters: AtomicUsize,
    space_waiters: AtomicUsize,
    cap: usize,
    lossless: bool,
    /// Set when the subscriber goes away: a publisher no longer waits for it (as iceoryx2
    /// skips a disconnected receiver).
    closed: std::sync::atomic::AtomicBool,
}

struct Subs<M> {
    name: String,
    subs: Mutex<Vec<Arc<Chan<M>>>>,
    /// Bumped under `subs`' lock on every subscribe and unsubscribe: a publisher refreshes
    /// its copy of the list only then (no allocation per message).
    generation: AtomicU64,
    publishers: AtomicUsize,
}

/// The shared bus of one in-process run.
#[derive(Default)]
pub struct Bus {
    topics: Mutex<HashMap<String, Arc<dyn Any + Send + Sync>>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Bus {
    fn topic<M: Message>(&self, name: &str) -> Result<Arc<Subs<M>>, TransportError> {
        let mut t = lock(&self.topics);
        let e = t
            .entry(name.to_string())
            .or_insert_with(|| {
                Arc::new(Subs::<M> {
                    name: name.to_string(),
                    subs: Mutex::new(Vec::new()),
                    generation: AtomicU64::new(0),
                    publishers: AtomicUsize::new(0),
                }) as Arc<dyn Any + Send + Sync>
            })
            .clone();
        // One type per topic name, as iceoryx2 refuses a service opened with another type.
        e.downcast::<Subs<M>>()
            .map_err(|_| TransportError::Backend {
                what: "open topic",
                topic: name.to_string(),
                detail: format!("already used with another type than {}", M::SCHEMA),
            })
    }
}

/// A node's handle on an in-process bus.
#[derive(Clone)]
pub struct InProcess {
    bus: Arc<Bus>,
    stop: StopFlag,
    strategy: WaitStrategy,
}

impl InProcess {
    /// A new bus. Receivers wait as the processes do by default: poll with `sched_yield` for
    /// a while, then sleep on the condition variable.
    pub fn new(stop: StopFlag) -> Self {
        Self {
            bus: Arc::new(Bus::default()),
            stop,
            strategy: WaitStrategy::default(),
        }
    }

    /// With another wait strategy.
    pub fn with_strategy(mut self, s: WaitStrategy) -> Self {
        self.strategy = s;
        self
    }
}

/// Publisher port.
pub struct InPub<M> {
    topic: Arc<Subs<M>>,
    /// The subscriptions as of `generation`.
    subs: Vec<Arc<Chan<M>>>,
    generation: u64,
    stop: StopFlag,
}

impl<M> Drop for InPub<M> {
    fn drop(&mut self) {
        self.topic.publishers.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Subscriber port; dropping it unsubscribes.
pub struct InSub<M> {
    chan: Arc<Chan<M>>,
    topic: Arc<Subs<M>>,
}

impl<M> Drop for InSub<M> {
    fn drop(&mut self) {
        self.chan.closed.store(true, Ordering::SeqCst);
        {
            let mut subs = lock(&self.topic.subs);
            subs.retain(|c| !Arc::ptr_eq(c, &self.chan));
            self.topic.generation.fetch_add(1, Ordering::SeqCst);
        }
        // Taken under the queue's lock, so a publisher that saw `closed` unset is waiting.
        drop(lock(&self.chan.q));
        self.chan.space.notify_all();
    }
}

impl<M: Message> Publish<M> for InPub<M> {
    fn send(&mut self, m: &M) -> Result<(), TransportError> {
        let generation = self.topic.generation.load(Ordering::SeqCst);
        if generation != self.generation {
            let subs = lock(&self.topic.subs);
            self.subs.clone_from(&subs);
            self.generation = self.topic.generation.load(Ordering::SeqCst);
        }
        for c in &self.subs {
            let mut q = lock(&c.q);
            if c.lossless {
                while q.len() >= c.cap && !c.closed.load(Ordering::SeqCst) {
                    if self.stop.is_set() {
                        return Err(TransportError::Stopped);
                    }
                    c.space_waiters.fetch_add(1, Ordering::SeqCst);
                    q = c
                        .space
                        .wait_timeout(q, Duration::from_millis(50))
                        .unwrap_or_else(|p| p.into_inner())
                        .0;
                    c.space_waiters.fetch_sub(1, Ordering::SeqCst);
                }
            } else if q.len() >= c.cap {
                q.pop_front();
            }
            q.push_back(*m);
            let wake = c.data_waiters.load(Ordering::SeqCst) > 0;
            drop(q);
            if wake {
                c.data.notify_all();
            }
        }
        Ok(())
    }

    fn subscribers(&self) -> usize {
        lock(&self.topic.subs).len()
    }

    fn topic(&self) -> &str {
        &self.topic.name
    }
}

impl<M: Message> Receive<M> for InSub<M> {
    fn try_recv(&mut self) -> Result<Option<M>, TransportError> {
        let mut q = lock(&self.chan.q);
        let m = q.pop_front();
        let wake = m.is_some() && self.chan.space_waiters.load(Ordering::SeqCst) > 0;
        drop(q);
        if wake {
            self.chan.space.notify_all();
        }
        Ok(m)
    }

    fn sleep(&mut self, timeout: Duration) -> Result<(), TransportError> {
        let q = lock(&self.chan.q);
        if q.is_empty() {
            self.chan.data_waiters.fetch_add(1, Ordering::SeqCst);
            let r = self.chan.data.wait_timeout(q, timeout);
            self.chan.data_waiters.fetch_sub(1, Ordering::SeqCst);
            drop(r);
        }
        Ok(())
    }

    fn publishers(&self) -> usize {
        self.topic.publishers.load(Ordering::SeqCst)
    }

    fn topic(&self) -> &str {
        &self.topic.name
    }
}

impl Transport for InProcess {
    type Pub<M: Message> = InPub<M>;
    type Sub<M: Message> = InSub<M>;

    fn publisher<M: Message>(&self, topic: &Topic<M>) -> Result<InPub<M>, TransportError> {
        let topic = self.bus.topic::<M>(topic.name())?;
        topic.publishers.fetch_add(1, Ordering::SeqCst);
        Ok(InPub {
            topic,
            subs: Vec::new(),
            generation: u64::MAX,
            stop: self.stop.clone(),
        })
    }

    fn subscriber<M: Message>(&self, topic: &Topic<M>) -> Result<InSub<M>, TransportError> {
        let lossless = M::LOSSLESS;
        let chan = Arc::new(Chan {
            q: Mutex::new(VecDeque::new()),
            data: Condvar::new(),
            space: Condvar::new(),
            data_waiters: AtomicUsize::new(0),
            space_waiters: AtomicUsize::new(0),
            cap: if lossless { QUEUE_DEPTH } else { 16 },
            lossless,
            closed: std::sync::atomic::AtomicBool::new(false),
        });
        let topic = self.bus.topic::<M>(topic.name())?;
        {
            let mut subs = lock(&topic.subs);
            subs.push(chan.clone());
            topic.generation.fetch_add(1, Ordering::SeqCst);
        }
        Ok(InSub { chan, topic })
    }

    fn stop(&self) -> &StopFlag {
        &self.stop
    }

    fn strategy(&self) -> WaitStrategy {
        self.strategy
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{Header, SensorMsg};

    fn sensor(k: u64) -> SensorMsg {
        SensorMsg {
            header: Header::new(k, 10_000, false),
            ..Default::default()
        }
    }

    /// The publisher keeps its own copy of the subscriber list: a subscriber that comes after
    /// its first send still gets the later samples, one that went away is no longer waited
    /// for, even with its queue full.
    #[test]
    fn a_publisher_follows_subscribers_that_come_and_go() {
        let t = InProcess::new(StopFlag::new());
        let topic = Topic::<SensorMsg>::new("/test/sensor");
        let mut p = t.publisher(&topic).unwrap();
        p.send(&sensor(0)).unwrap(); // nobody yet
        let mut a = t.subscriber(&topic).unwrap();
        p.send(&sensor(1)).unwrap();
        let mut b = t.subscriber(&topic).unwrap();
        p.send(&sensor(2)).unwrap();
        assert_eq!(a.try_recv().unwrap().map(|m| m.header.tick), Some(1));
        assert_eq!(a.try_recv().unwrap().map(|m| m.header.tick), Some(2));
        assert_eq!(b.try_recv().unwrap().map(|m| m.header.tick), Some(2));
        assert_eq!(p.subscribers(), 2);
        // Fill b's queue, then drop it: the publisher must not block on it.
        for k in 3..3 + QUEUE_DEPTH as u64 {
            p.send(&sensor(k)).unwrap();
            a.try_recv().unwrap();
        }
        drop(b);
        p.send(&sensor(99_999)).unwrap();
        assert_eq!(p.subscribers(), 1);
        assert_eq!(a.try_recv().unwrap().map(|m| m.header.tick), Some(99_999));
    }

    /// A notification is sent only when someone waits: a subscriber asleep on its queue is
    /// woken by the next sample long before its time-out (a lost wake-up would cost all 30 s);
    /// a publisher blocked on a full queue is counted as waiting and released by a take.
    #[test]
    fn sleepers_on_either_side_are_woken() {
        let t = InProcess::new(StopFlag::new());
        let topic = Topic::<SensorMsg>::new("/test/sensor");
        let mut sub = t.subscriber(&topic).unwrap();
        let mut p = t.publisher(&topic).unwrap();
        let sender = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            p.send(&sensor(1)).unwrap();
            // Then fill the queue and one more: this send waits for the take below.
            for k in 2..QUEUE_DEPTH as u64 + 3 {
                p.send(&sensor(k)).unwrap();
            }
        });
        let mut clock = crate::pacing::Stopwatch::start();
        sub.sleep(Duration::from_secs(30)).unwrap();
        assert!(
            clock.elapsed_s() < 20.0,
            "the sleeping subscriber was not woken"
        );
        assert_eq!(sub.try_recv().unwrap().map(|m| m.header.tick), Some(1));
        // Wait until the publisher is blocked on the full queue, then take one.
        while lock(&sub.chan.q).len() < QUEUE_DEPTH
            || sub.chan.space_waiters.load(Ordering::SeqCst) == 0
        {
            std::thread::sleep(Duration::from_millis(1));
        }
        // (A blocked publisher also looks again every 50 ms, so its wake-up is not timed.)
        assert!(sub.try_recv().unwrap().is_some());
        sender.join().unwrap();
        assert_eq!(sub.chan.space_waiters.load(Ordering::SeqCst), 0);
        let mut n = 0;
        while sub.try_recv().unwrap().is_some() {
            n += 1;
        }
        assert_eq!(n, QUEUE_DEPTH, "the queue held all but the one taken");
    }
}
