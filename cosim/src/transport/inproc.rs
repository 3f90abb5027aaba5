//! In-process backend: every node a thread, every subscription a bounded queue with condition
//! variables. A real transport with the same semantics as iceoryx2 (lossless back-pressure,
//! latest-only progress), not a mock.

use super::{Publish, Receive, StopFlag, Transport, TransportError, WaitStrategy, QUEUE_DEPTH};
use crate::msg::{Message, Topic};
use std::any::Any;
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

struct Chan<M> {
    q: Mutex<VecDeque<M>>,
    data: Condvar,
    space: Condvar,
    cap: usize,
    lossless: bool,
    /// Set when the subscriber goes away: a publisher no longer waits for it (as iceoryx2
    /// skips a disconnected receiver).
    closed: std::sync::atomic::AtomicBool,
}

struct Subs<M> {
    name: String,
    subs: Mutex<Vec<Arc<Chan<M>>>>,
    publishers: std::sync::atomic::AtomicUsize,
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
                    publishers: std::sync::atomic::AtomicUsize::new(0),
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
    stop: StopFlag,
}

impl<M> Drop for InPub<M> {
    fn drop(&mut self) {
        self.topic
            .publishers
            .fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
    }
}

/// Subscriber port; dropping it unsubscribes.
pub struct InSub<M> {
    chan: Arc<Chan<M>>,
    topic: Arc<Subs<M>>,
}

impl<M> Drop for InSub<M> {
    fn drop(&mut self) {
        self.chan
            .closed
            .store(true, std::sync::atomic::Ordering::SeqCst);
        lock(&self.topic.subs).retain(|c| !Arc::ptr_eq(c, &self.chan));
        self.chan.space.notify_all();
    }
}

impl<M: Message> Publish<M> for InPub<M> {
    fn send(&mut self, m: &M) -> Result<(), TransportError> {
        let subs: Vec<Arc<Chan<M>>> = lock(&self.topic.subs).clone();
        for c in subs {
            let mut q = lock(&c.q);
            if c.lossless {
                while q.len() >= c.cap && !c.closed.load(std::sync::atomic::Ordering::SeqCst) {
                    if self.stop.is_set() {
                        return Err(TransportError::Stopped);
                    }
                    q = c
                        .space
                        .wait_timeout(q, Duration::from_millis(50))
                        .unwrap_or_else(|p| p.into_inner())
                        .0;
                }
            } else if q.len() >= c.cap {
                q.pop_front();
            }
            q.push_back(*m);
            drop(q);
            c.data.notify_all();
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
        let m = lock(&self.chan.q).pop_front();
        if m.is_some() {
            self.chan.space.notify_all();
        }
        Ok(m)
    }

    fn sleep(&mut self, timeout: Duration) -> Result<(), TransportError> {
        let q = lock(&self.chan.q);
        if q.is_empty() {
            let _ = self.chan.data.wait_timeout(q, timeout);
        }
        Ok(())
    }

    fn publishers(&self) -> usize {
        self.topic
            .publishers
            .load(std::sync::atomic::Ordering::SeqCst)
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
        topic
            .publishers
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        Ok(InPub {
            topic,
            stop: self.stop.clone(),
        })
    }

    fn subscriber<M: Message>(&self, topic: &Topic<M>) -> Result<InSub<M>, TransportError> {
        let lossless = M::LOSSLESS;
        let chan = Arc::new(Chan {
            q: Mutex::new(VecDeque::new()),
            data: Condvar::new(),
            space: Condvar::new(),
            cap: if lossless { QUEUE_DEPTH } else { 16 },
            lossless,
            closed: std::sync::atomic::AtomicBool::new(false),
        });
        let topic = self.bus.topic::<M>(topic.name())?;
        lock(&topic.subs).push(chan.clone());
        Ok(InSub { chan, topic })
    }

    fn stop(&self) -> &StopFlag {
        &self.stop
    }

    fn strategy(&self) -> WaitStrategy {
        self.strategy
    }
}
