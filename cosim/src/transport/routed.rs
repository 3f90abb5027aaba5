//! The transport of a placed run (`[placement]`): each port on iceoryx2 when the other end is
//! on this host, on Zenoh when it is on another, on both when there are ends on both (a
//! publisher fans out: the plant's sensor goes to the recorder by shared memory and to a
//! remote controller over Zenoh). Which ports are which comes from the run's
//! [`crate::placement::Layout`]: the node itself speaks Zenoh for its cross-host ports, no
//! bridge process (a bridge would add two shared-memory hops, each a cross-core wake-up of
//! tens of µs here, to every sample that leaves the host).

use super::iox::{Iceoryx2, IoxPub, IoxSub};
use super::zenoh::{ZPub, ZSub, Zenoh};
use super::{Publish, Receive, StopFlag, Transport, TransportError, WaitStrategy};
use crate::msg::{Message, Topic};
use crate::placement::Layout;
use std::sync::Arc;
use std::time::Duration;

/// A node's ports on its host's iceoryx2 bus and, for other hosts, its Zenoh session.
pub struct Routed {
    local: Iceoryx2,
    remote: Option<Zenoh>,
    layout: Arc<Layout>,
    me: usize,
}

impl Routed {
    /// The transport of party `me` of `layout`; `remote` is its Zenoh session, needed when
    /// [`Layout::speaks_zenoh`] says so.
    pub fn new(local: Iceoryx2, remote: Option<Zenoh>, layout: Arc<Layout>, me: usize) -> Self {
        Self {
            local,
            remote,
            layout,
            me,
        }
    }

    /// The iceoryx2 side.
    pub fn local(&self) -> &Iceoryx2 {
        &self.local
    }

    fn zenoh(&self, topic: &str) -> Result<&Zenoh, TransportError> {
        self.remote.as_ref().ok_or_else(|| TransportError::Backend {
            what: "placement",
            topic: topic.to_string(),
            detail: "the other end is on another host, and this node has no Zenoh session".into(),
        })
    }
}

/// A publisher of a placed run.
pub enum RoutedPub<M: Message> {
    /// Every consumer on this host.
    Local(IoxPub<M>),
    /// Every consumer on other hosts.
    Remote(ZPub<M>),
    /// Consumers on both.
    Both(IoxPub<M>, ZPub<M>),
}

impl<M: Message> Publish<M> for RoutedPub<M> {
    fn send(&mut self, m: &M) -> Result<(), TransportError> {
        match self {
            Self::Local(p) => p.send(m),
            Self::Remote(p) => p.send(m),
            // The remote copy first: it has the longer way to go.
            Self::Both(l, r) => {
                r.send(m)?;
                l.send(m)
            }
        }
    }
    fn subscribers(&self) -> usize {
        match self {
            Self::Local(p) => p.subscribers(),
            Self::Remote(p) => p.subscribers(),
            Self::Both(l, r) => l.subscribers() + r.subscribers(),
        }
    }
    fn topic(&self) -> &str {
        match self {
            Self::Local(p) => p.topic(),
            Self::Remote(p) | Self::Both(_, p) => p.topic(),
        }
    }
}

/// A subscriber of a placed run.
pub enum RoutedSub<M: Message> {
    /// The producers are on this host (with the node's Zenoh session, flushed before it
    /// sleeps).
    Local(IoxSub<M>, Option<Zenoh>),
    /// The producers are on other hosts (named in errors).
    Remote(ZSub<M>, String),
    /// Producers on both (only `/progress`, whose readers take any order).
    Both(IoxSub<M>, ZSub<M>),
}

fn name_host(e: TransportError, producers: &str) -> TransportError {
    match e {
        TransportError::Backend {
            what,
            topic,
            detail,
        } => TransportError::Backend {
            what,
            topic,
            detail: format!("{detail} (produced by {producers})"),
        },
        e => e,
    }
}

impl<M: Message> Receive<M> for RoutedSub<M> {
    fn try_recv(&mut self) -> Result<Option<M>, TransportError> {
        match self {
            Self::Local(s, _) => s.try_recv(),
            Self::Remote(s, who) => s.try_recv().map_err(|e| name_host(e, who)),
            Self::Both(l, r) => match l.try_recv()? {
                Some(m) => Ok(Some(m)),
                None => r.try_recv(),
            },
        }
    }
    fn sleep(&mut self, timeout: Duration) -> Result<(), TransportError> {
        match self {
            // A wait on this host that outlasts its polling: send what this node's Zenoh
            // side holds back (a wait on another host's input flushes at once; a producer
            // here seldom waits on the remote end, so the batches stay whole — the plant
            // and the track exchange every tick).
            Self::Local(s, z) => {
                if let Some(z) = z {
                    z.flush()?;
                }
                s.sleep(timeout)
            }
            Self::Remote(s, who) => s.sleep(timeout).map_err(|e| name_host(e, who)),
            // Two wake-ups cannot be awaited at once: a short nap on each.
            Self::Both(l, r) => {
                let half = (timeout / 2).min(Duration::from_millis(1));
                l.sleep(half)?;
                r.sleep(half)
            }
        }
    }
    fn publishers(&self) -> usize {
        match self {
            Self::Local(s, _) => s.publishers(),
            Self::Remote(s, _) => s.publishers(),
            Self::Both(l, r) => l.publishers() + r.publishers(),
        }
    }
    fn topic(&self) -> &str {
        match self {
            Self::Local(s, _) => s.topic(),
            Self::Remote(s, _) | Self::Both(_, s) => s.topic(),
        }
    }
}

impl Transport for Routed {
    type Pub<M: Message> = RoutedPub<M>;
    type Sub<M: Message> = RoutedSub<M>;

    fn publisher<M: Message>(&self, topic: &Topic<M>) -> Result<RoutedPub<M>, TransportError> {
        Ok(match self.layout.sides(self.me, topic.name(), true) {
            (true, false) => RoutedPub::Local(self.local.publisher(topic)?),
            (false, _) => RoutedPub::Remote(self.zenoh(topic.name())?.publisher(topic)?),
            (true, true) => RoutedPub::Both(
                self.local.publisher(topic)?,
                self.zenoh(topic.name())?.publisher(topic)?,
            ),
        })
    }

    fn subscriber<M: Message>(&self, topic: &Topic<M>) -> Result<RoutedSub<M>, TransportError> {
        Ok(match self.layout.sides(self.me, topic.name(), false) {
            (true, false) => RoutedSub::Local(self.local.subscriber(topic)?, self.remote.clone()),
            (false, _) => RoutedSub::Remote(
                self.zenoh(topic.name())?.subscriber(topic)?,
                self.layout.remote_producers(self.me, topic.name()),
            ),
            (true, true) => RoutedSub::Both(
                self.local.subscriber(topic)?,
                self.zenoh(topic.name())?.subscriber(topic)?,
            ),
        })
    }

    fn stop(&self) -> &StopFlag {
        self.local.stop()
    }

    fn strategy(&self) -> WaitStrategy {
        self.local.strategy()
    }
}
