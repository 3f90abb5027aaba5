//! The block interface: what every block of every model kind implements, and the helpers they
//! share. The blocks themselves live with their model kind ([`crate::models`]).
//!
//! A block is step logic that knows nothing of processes, transports or records (copper-rs
//! `CuTask` style): it declares its ports in a [`BlockSpec`] and is called, tick by tick, by
//! whichever runner of [`crate::runner`] executes the graph:
//!
//! 1. [`Block::output`] — the outputs of tick k from the state at t_k and the
//!    [`Stage::Output`](crate::graph::Stage::Output) inputs of tick k (none for a Moore block; the measurement for the
//!    controller, a Mealy block). It may end the run at this tick ([`Flow::Last`]).
//! 2. [`Block::hold`] — once the [`Stage::Advance`](crate::graph::Stage::Advance) inputs of tick k are there: the outputs
//!    that need them (the plant state with the voltage it applies), nothing else.
//! 3. [`Block::advance`] — over [t_k, t_{k+1}] holding the inputs of tick k (zero-order hold).
//!
//! Inputs arrive already delayed by their link's latency. The runner stamps every output
//! with tick k and, for per-tick outputs, the FINAL flag of the run's last tick.

use crate::graph::BlockSpec;
use crate::msg::{AnyMsg, EventKindCode, EventMsg, Header, Message, Stamped};

/// Whether the run goes on after this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Another tick follows.
    Continue,
    /// This tick is the block's (and the run's) last: a physical event or the end.
    Last,
}

/// The outputs a block writes in one phase of a tick: (output port, message), in order. Each
/// message is stamped as it is put (tick k, t_k and, on a per-tick port of the run's last
/// tick, FINAL), so a runner sends or reads it without another pass or copy.
#[derive(Debug, Default)]
pub struct Outbox {
    items: Vec<(usize, AnyMsg)>,
    tick: u64,
    time_ns: u64,
    last: bool,
    per_tick: Vec<bool>,
    /// Per output port, the index in `items` of its first message of this tick.
    first: Vec<Option<u32>>,
}

impl Outbox {
    /// An outbox for a block whose output port `p` is per-tick when `per_tick[p]`.
    pub fn new(per_tick: Vec<bool>) -> Self {
        Self {
            first: vec![None; per_tick.len()],
            per_tick,
            ..Self::default()
        }
    }

    /// Empties it for tick k (keeps the allocation); `last`: tick k is the run's last so far.
    pub fn begin(&mut self, tick: u64, time_ns: u64, last: bool) {
        self.clear();
        self.tick = tick;
        self.time_ns = time_ns;
        self.last = last;
    }

    /// Writes `m` on output port `port`, stamped with the tick (the block leaves the header
    /// default; an event's own FINAL flag is kept).
    #[inline]
    pub fn put<M: Message>(&mut self, port: usize, mut m: M) {
        // The stamp goes on the typed message as one header, before the one copy into the
        // list (stamping the copy field by field would make the next read of it wait on the
        // stores).
        let final_ = self.last && self.per_tick.get(port).copied().unwrap_or(false);
        let flags = if final_ {
            Header::FINAL
        } else {
            m.header().flags
        };
        *m.header_mut() = Header {
            tick: self.tick,
            time_ns: self.time_ns,
            flags,
        };
        if port >= self.first.len() {
            self.first.resize(port + 1, None);
        }
        if self.first[port].is_none() {
            self.first[port] = Some(self.items.len() as u32);
        }
        self.items.push((port, m.into()));
    }

    /// The first message written on output `port` in this tick.
    #[inline]
    pub fn first(&self, port: usize) -> Option<&AnyMsg> {
        let i = (*self.first.get(port)?)?;
        self.items.get(i as usize).map(|(_, m)| m)
    }

    /// Marks the tick as the run's last after the block said so: the per-tick outputs already
    /// put get FINAL (rare: once a run).
    pub fn mark_last(&mut self) {
        if self.last {
            return;
        }
        self.last = true;
        for (port, m) in &mut self.items {
            if self.per_tick.get(*port).copied().unwrap_or(false) {
                m.header_mut().flags = Header::FINAL;
            }
        }
    }

    /// What was written, in order.
    pub fn items(&self) -> &[(usize, AnyMsg)] {
        &self.items
    }

    /// Empties it (keeps the allocation).
    pub fn clear(&mut self) {
        if !self.items.is_empty() {
            self.items.clear();
            self.first.iter_mut().for_each(|f| *f = None);
        }
    }
}

/// The typed input `i` (a default message if the port carries another type, which the graph
/// check rules out).
pub fn input<M: Message>(inputs: &[AnyMsg], i: usize) -> M {
    inputs.get(i).and_then(M::from_any).unwrap_or_default()
}

/// Step logic of one block instance. See the module documentation for the call order.
pub trait Block: Send {
    /// Ports and names.
    fn spec(&self) -> &BlockSpec;
    /// Outputs of tick k (reads only [`Stage::Output`](crate::graph::Stage::Output) inputs).
    fn output(&mut self, k: u64, inputs: &[AnyMsg], out: &mut Outbox) -> Flow;
    /// Outputs of tick k that need the [`Stage::Advance`](crate::graph::Stage::Advance) inputs.
    fn hold(&mut self, _k: u64, _inputs: &[AnyMsg], _out: &mut Outbox) {}
    /// Advances over [t_k, t_{k+1}] holding the inputs of tick k.
    fn advance(&mut self, k: u64, inputs: &[AnyMsg]);
}

/// A boxed block is a block: the runners' default, for a graph whose blocks are known only at
/// run time (one dynamic call per block and phase).
impl<T: Block + ?Sized> Block for Box<T> {
    #[inline]
    fn spec(&self) -> &BlockSpec {
        (**self).spec()
    }
    #[inline]
    fn output(&mut self, k: u64, inputs: &[AnyMsg], out: &mut Outbox) -> Flow {
        (**self).output(k, inputs, out)
    }
    #[inline]
    fn hold(&mut self, k: u64, inputs: &[AnyMsg], out: &mut Outbox) {
        (**self).hold(k, inputs, out)
    }
    #[inline]
    fn advance(&mut self, k: u64, inputs: &[AnyMsg]) {
        (**self).advance(k, inputs)
    }
}

/// A model kind's blocks as one enum that is a [`Block`]: the tick engine over it calls them
/// statically (a `match`, inlined), not through a vtable. `block_enum! { pub enum Name {
/// Variant(Type), … } }` also gives `From<Type>` for each variant.
#[macro_export]
macro_rules! block_enum {
    ($(#[$m:meta])* $vis:vis enum $name:ident { $($var:ident($ty:ty)),+ $(,)? }) => {
        $(#[$m])*
        $vis enum $name {
            $(
                #[allow(missing_docs)]
                $var($ty),
            )+
        }
        impl $crate::block::Block for $name {
            #[inline]
            fn spec(&self) -> &$crate::graph::BlockSpec {
                match self { $( $name::$var(b) => b.spec(), )+ }
            }
            #[inline]
            fn output(
                &mut self,
                k: u64,
                inputs: &[$crate::msg::AnyMsg],
                out: &mut $crate::block::Outbox,
            ) -> $crate::block::Flow {
                match self { $( $name::$var(b) => b.output(k, inputs, out), )+ }
            }
            #[inline]
            fn hold(
                &mut self,
                k: u64,
                inputs: &[$crate::msg::AnyMsg],
                out: &mut $crate::block::Outbox,
            ) {
                match self { $( $name::$var(b) => b.hold(k, inputs, out), )+ }
            }
            #[inline]
            fn advance(&mut self, k: u64, inputs: &[$crate::msg::AnyMsg]) {
                match self { $( $name::$var(b) => b.advance(k, inputs), )+ }
            }
        }
        $(
            impl From<$ty> for $name {
                fn from(b: $ty) -> Self {
                    $name::$var(b)
                }
            }
        )+
    };
}

/// A plant's run events of tick k on its `events` port: `RunStarted` (value: the planned last
/// tick) at tick 0, then the event that ends the run at this tick, if any (FINAL), which makes
/// this tick the last. Every plant block writes them through here.
pub fn run_events(
    out: &mut Outbox,
    port: usize,
    k: u64,
    last_tick: u64,
    event: Option<(EventKindCode, f64)>,
) -> Flow {
    if k == 0 {
        out.put(
            port,
            EventMsg {
                header: Header::default(),
                kind: EventKindCode::RunStarted as u64,
                value: last_tick as f64,
            },
        );
    }
    match event {
        Some((e, value)) => {
            out.put(
                port,
                EventMsg {
                    header: Header {
                        flags: Header::FINAL,
                        ..Header::default()
                    },
                    kind: e as u64,
                    value,
                },
            );
            Flow::Last
        }
        None => Flow::Continue,
    }
}
