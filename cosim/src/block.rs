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
//!
//! **Ports are read in place.** A runner keeps the samples in one table of slots: one slot
//! per output port of its blocks (the tick engine: one per channel of the graph) and, for an
//! input whose sample the runner must choose or copy (a delayed link, a sampled input, an
//! input from another process), one private slot. A block reads input i through [`Inputs`]
//! from the producer's own output slot where it can (the tick engine, an undelayed link whose
//! producer has written by then) and writes each output once, into its slot, through
//! [`Outbox`]; nothing is copied between them and nothing is allocated per tick.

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

/// Marks a slot index of [`Inputs`] as one of the block's private input slots.
pub(crate) const OWN: u32 = 1 << 31;

/// Where the inputs of a block are read: input i is a slot of the runner's table, either an
/// output slot of another block (read in place) or a private slot of this block.
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    /// The table's output slots before this block's own.
    lo: &'a [AnyMsg],
    /// The table's output slots after this block's own, from slot `hi_at` on.
    hi: &'a [AnyMsg],
    hi_at: u32,
    /// The block's private input slots.
    own: &'a [AnyMsg],
    /// Per input: its slot (an index of the table, or [`OWN`] | an index of `own`).
    map: &'a [u32],
}

impl<'a> Inputs<'a> {
    /// A view of plain input slots: input i is `slots[i]` (tests and tools calling a block by
    /// hand).
    pub fn of(slots: &'a [AnyMsg]) -> Inputs<'a> {
        Inputs {
            lo: &[],
            hi: &[],
            hi_at: 0,
            own: slots,
            map: &ALL_OWN[..slots.len().min(ALL_OWN.len())],
        }
    }

    /// The view a runner passes: `lo`/`hi` the table's slots around the block's own outputs
    /// (`hi` starting at slot `hi_at`), `own` its private input slots, `map` input → slot.
    pub(crate) fn new(
        lo: &'a [AnyMsg],
        hi: &'a [AnyMsg],
        hi_at: u32,
        own: &'a [AnyMsg],
        map: &'a [u32],
    ) -> Self {
        Self {
            lo,
            hi,
            hi_at,
            own,
            map,
        }
    }

    /// The sample of input `i` as it is stored.
    #[inline]
    pub fn msg(&self, i: usize) -> Option<&'a AnyMsg> {
        let s = *self.map.get(i)?;
        if s & OWN != 0 {
            self.own.get((s & !OWN) as usize)
        } else if s < self.hi_at {
            self.lo.get(s as usize)
        } else {
            self.hi.get((s - self.hi_at) as usize)
        }
    }

    /// The typed input `i` (a default message if the port carries another type, which the
    /// graph check rules out).
    #[inline]
    pub fn get<M: Message>(&self, i: usize) -> M {
        self.msg(i).and_then(M::from_any).unwrap_or_default()
    }
}

/// `OWN | i` for the first inputs: the map of [`Inputs::of`].
const ALL_OWN: [u32; 256] = {
    let mut m = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        m[i] = OWN | i as u32;
        i += 1;
    }
    m
};

/// No index of [`Written::more`]: the message is in the port's slot.
const IN_SLOT: u32 = u32::MAX;

/// What a block wrote in one phase of a tick, beside the slots: the ports in the order they
/// were written, and the second and later messages of a port in the tick (events) that its
/// one slot cannot hold. The runner keeps one per block and phase; it sends (or reads) the
/// messages from it, in the order written.
#[derive(Debug, Default)]
pub struct Written {
    tick: u64,
    time_ns: u64,
    last: bool,
    /// Per output port: whether it is per-tick, and the phase ([`Self::epoch`]) its slot
    /// last got a message in.
    ports: Vec<PortState>,
    /// Counts the phases begun: a port is written in this one when its epoch is this.
    epoch: u64,
    /// (port, [`IN_SLOT`] or an index of `more`), in the order written.
    list: Vec<(u32, u32)>,
    more: Vec<AnyMsg>,
    /// A message of this phase carries FINAL.
    wrote_final: bool,
}

/// An output port's state in [`Written`].
#[derive(Debug, Default, Clone, Copy)]
struct PortState {
    per_tick: bool,
    epoch: u64,
}

impl Written {
    /// For a block whose output port `p` is per-tick when `per_tick[p]`.
    pub fn new(per_tick: Vec<bool>) -> Self {
        Self {
            ports: per_tick
                .into_iter()
                .map(|per_tick| PortState { per_tick, epoch: 0 })
                .collect(),
            epoch: 1,
            ..Self::default()
        }
    }

    /// Empties it for tick k (keeps the allocations); `last`: tick k is the run's last so far.
    #[inline]
    pub fn begin(&mut self, tick: u64, time_ns: u64, last: bool) {
        self.clear();
        self.tick = tick;
        self.time_ns = time_ns;
        self.last = last;
    }

    /// Empties it (keeps the allocations).
    #[inline]
    pub fn clear(&mut self) {
        self.epoch += 1;
        self.list.clear();
        self.more.clear();
        self.wrote_final = false;
    }

    /// Whether a message of this phase carries FINAL.
    #[inline]
    pub fn wrote_final(&self) -> bool {
        self.wrote_final
    }

    /// What was written, in order: (port, message), the messages read from `slots` (the
    /// block's output slots) or from the overflow.
    #[inline]
    pub fn iter<'b>(&'b self, slots: &'b [AnyMsg]) -> impl Iterator<Item = (usize, &'b AnyMsg)> {
        self.list.iter().filter_map(move |&(p, w)| {
            let m = if w == IN_SLOT {
                slots.get(p as usize)?
            } else {
                self.more.get(w as usize)?
            };
            Some((p as usize, m))
        })
    }
}

/// Where a block writes its outputs in one phase of a tick: its output slots in the runner's
/// table, and the runner's [`Written`]. Each message is stamped as it is put (tick k, t_k and,
/// on a per-tick port of the run's last tick, FINAL) and stored once.
#[derive(Debug)]
pub struct Outbox<'a> {
    slots: &'a mut [AnyMsg],
    w: &'a mut Written,
}

impl<'a> Outbox<'a> {
    /// An outbox over a block's output slots (`slots[p]`: port p) and what it wrote.
    pub fn new(slots: &'a mut [AnyMsg], w: &'a mut Written) -> Self {
        Self { slots, w }
    }

    /// Writes `m` on output port `port`, stamped with the tick (the block leaves the header
    /// default; an event's own FINAL flag is kept). A port the block does not have is ignored.
    #[inline(always)]
    pub fn put<M: Stamped + Into<AnyMsg>>(&mut self, port: usize, mut m: M) {
        let w = &mut *self.w;
        let (Some(slot), Some(ps)) = (self.slots.get_mut(port), w.ports.get_mut(port)) else {
            return;
        };
        let flags = if w.last && ps.per_tick {
            Header::FINAL
        } else {
            m.header().flags
        };
        *m.header_mut() = Header {
            tick: w.tick,
            time_ns: w.time_ns,
            flags,
        };
        w.wrote_final |= flags & Header::FINAL != 0;
        if ps.epoch == w.epoch {
            w.list.push((port as u32, w.more.len() as u32));
            w.more.push(m.into());
        } else {
            ps.epoch = w.epoch;
            *slot = m.into();
            w.list.push((port as u32, IN_SLOT));
        }
    }

    /// Marks the tick as the run's last after the block said so: the per-tick outputs already
    /// put get FINAL (rare: once a run).
    pub fn mark_last(&mut self) {
        let w = &mut *self.w;
        if w.last {
            return;
        }
        w.last = true;
        for &(p, at) in &w.list {
            if !w.ports.get(p as usize).is_some_and(|s| s.per_tick) {
                continue;
            }
            let m = if at == IN_SLOT {
                self.slots.get_mut(p as usize)
            } else {
                w.more.get_mut(at as usize)
            };
            if let Some(m) = m {
                m.header_mut().flags = Header::FINAL;
                w.wrote_final = true;
            }
        }
    }
}

/// The typed input `i` (a default message if the port carries another type, which the graph
/// check rules out).
#[inline]
pub fn input<M: Message>(inputs: &Inputs<'_>, i: usize) -> M {
    inputs.get(i)
}

/// Calls a block's [`Block::output`] by hand for tick k on plain input slots (`inputs[i]`:
/// input i), not stamping FINAL: what it returned and wrote, in order (tests and tools).
pub fn output_of<B: Block + ?Sized>(
    b: &mut B,
    k: u64,
    inputs: &[AnyMsg],
) -> (Flow, Vec<(usize, AnyMsg)>) {
    let per_tick: Vec<bool> = b.spec().outputs.iter().map(|p| p.per_tick).collect();
    let mut slots: Vec<AnyMsg> = b
        .spec()
        .outputs
        .iter()
        .map(|p| AnyMsg::default_of(p.kind))
        .collect();
    let mut w = Written::new(per_tick);
    w.begin(k, 0, false);
    let flow = b.output(k, &Inputs::of(inputs), &mut Outbox::new(&mut slots, &mut w));
    let out = w.iter(&slots).map(|(p, m)| (p, *m)).collect();
    (flow, out)
}

/// Step logic of one block instance. See the module documentation for the call order.
pub trait Block: Send {
    /// Ports and names.
    fn spec(&self) -> &BlockSpec;
    /// Outputs of tick k (reads only [`Stage::Output`](crate::graph::Stage::Output) inputs).
    fn output(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow;
    /// Outputs of tick k that need the [`Stage::Advance`](crate::graph::Stage::Advance) inputs.
    /// Not called for a block that declares no output of that stage (it has nothing to write).
    fn hold(&mut self, _k: u64, _inputs: &Inputs<'_>, _out: &mut Outbox<'_>) {}
    /// Advances over [t_k, t_{k+1}] holding the inputs of tick k.
    fn advance(&mut self, k: u64, inputs: &Inputs<'_>);
    /// Why the block ended the run, if it failed rather than ended (an FMU call refused): the
    /// run still ends in order, and the runner then reports this as its failure.
    fn failure(&self) -> Option<String> {
        None
    }
}

/// A boxed block is a block: the runners' default, for a graph whose blocks are known only at
/// run time (one dynamic call per block and phase).
impl<T: Block + ?Sized> Block for Box<T> {
    #[inline]
    fn spec(&self) -> &BlockSpec {
        (**self).spec()
    }
    #[inline]
    fn output(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
        (**self).output(k, inputs, out)
    }
    #[inline]
    fn hold(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) {
        (**self).hold(k, inputs, out)
    }
    #[inline]
    fn advance(&mut self, k: u64, inputs: &Inputs<'_>) {
        (**self).advance(k, inputs)
    }
    fn failure(&self) -> Option<String> {
        (**self).failure()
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
                inputs: &$crate::block::Inputs<'_>,
                out: &mut $crate::block::Outbox<'_>,
            ) -> $crate::block::Flow {
                match self { $( $name::$var(b) => b.output(k, inputs, out), )+ }
            }
            #[inline]
            fn hold(
                &mut self,
                k: u64,
                inputs: &$crate::block::Inputs<'_>,
                out: &mut $crate::block::Outbox<'_>,
            ) {
                match self { $( $name::$var(b) => b.hold(k, inputs, out), )+ }
            }
            #[inline]
            fn advance(&mut self, k: u64, inputs: &$crate::block::Inputs<'_>) {
                match self { $( $name::$var(b) => b.advance(k, inputs), )+ }
            }
            fn failure(&self) -> Option<String> {
                match self { $( $name::$var(b) => b.failure(), )+ }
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
    out: &mut Outbox<'_>,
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
