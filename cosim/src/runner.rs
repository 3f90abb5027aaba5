//! Runners: the one per-block tick logic ([`BlockRun`]) and the ways of executing a graph with
//! it — one block per process or thread over a transport ([`run_node`]), all blocks in one
//! thread ([`TickEngine`]), and one block fed from a record (`replay drive`, in
//! [`crate::replay`]). Each runner only moves samples; what a block sees and when is decided
//! in [`BlockRun`] alone, so the runners agree bit for bit by construction.

use crate::block::{Block, Flow, Inputs, Outbox, Written, OWN};
use crate::graph::{Graph, Stage};
use crate::latency::{noisy_any, DelayLine, LinkPlan};
use crate::lockstep::{
    at, report, wait_input, Credits, NodeError, NodeOptions, NodeReport, BARRIER_TIMEOUT,
    LINGER_TIMEOUT, PROGRESS_EVERY,
};
use crate::msg::{AnyMsg, Header, Stamped};
use crate::pacing::{Pacer, Stopwatch};
use crate::scenario::Scenario;
use crate::transport::{
    any_publisher, any_subscriber, await_subscribers, AnyPub, AnySub, Transport,
};

/// Timing of a run: the tick and the planned last tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Clock {
    /// Tick h  [ns].
    pub tick_ns: u64,
    /// Last tick N (ticks run 0..=N).
    pub last_tick: u64,
}

impl Clock {
    /// The clock of a scenario.
    pub fn of(s: &Scenario) -> Self {
        Self {
            tick_ns: s.tick_ns(),
            last_tick: s.ticks(),
        }
    }
}

/// One block with what its runner keeps for it: the delay line of each input link, the
/// private slots of the inputs it cannot read in place, what it wrote in each phase of the
/// current tick, and whether this tick is its last. Every runner feeds it the lockstep sample
/// of tick k on each input it must copy and sends what it wrote.
///
/// Its output slots live in a table of the runner: the tick engine's one table for the graph
/// (one slot per channel, where consumers read them in place), or the run's own (a process,
/// `replay drive`: [`Self::output`], [`Self::hold`]).
pub struct BlockRun<B: Block = Box<dyn Block>> {
    /// The block.
    pub block: B,
    lines: Vec<DelayLine<AnyMsg>>,
    plans: Vec<LinkPlan>,
    identity: Vec<bool>,
    /// Per input: how many ticks the producer may lag (the link's fixed delay, when the
    /// runner uses lookahead), the newest producer tick fed, and its FINAL tick.
    lookahead: Vec<u64>,
    /// Per input: read only every n ticks ([`crate::graph::InPort::every`]).
    every: Vec<u64>,
    /// Whether `need` asks for a sampled input only at its sampling ticks (lookahead on).
    sampled_ahead: bool,
    have: Vec<Option<u64>>,
    raw_end: Vec<Option<u64>>,
    /// The private input slots (input i's is `own[i]`; unused for an input read in place).
    own: Vec<AnyMsg>,
    /// Per input: its slot ([`Inputs`]).
    map: Vec<u32>,
    /// Per stage: the inputs read in place from the table (the tick engine's undelayed links
    /// whose producer has written by the time they are read).
    in_place: [Vec<usize>; 2],
    /// Its output slots in the table: `range.0 .. range.1`.
    range: (u32, u32),
    /// Its output slots when it runs alone (a process, `replay drive`).
    local: Vec<AnyMsg>,
    /// What it wrote in the current tick: [output phase, hold phase].
    outs: [Written; 2],
    output_in: Vec<usize>,
    advance_in: Vec<usize>,
    /// Per stage, the inputs whose sample is chosen at the tick (a delayed link or a sampled
    /// input); an undelayed input read every tick is what was fed, with nothing to choose.
    chosen: [Vec<usize>; 2],
    clock: Clock,
    last: bool,
    /// It has an output of the hold phase (else its hold, which could write nothing, is not
    /// called).
    holds: bool,
}

impl<B: Block> BlockRun<B> {
    /// Wraps a block for a clock, to run alone: every input in a private slot, its outputs
    /// in slots of its own.
    pub fn new(block: B, clock: Clock) -> Self {
        let spec = block.spec();
        let plans: Vec<LinkPlan> = spec.inputs.iter().map(|p| p.link).collect();
        let stage = |s: Stage| -> Vec<usize> {
            spec.inputs
                .iter()
                .enumerate()
                .filter(|(_, p)| p.stage == s)
                .map(|(i, _)| i)
                .collect()
        };
        let n = plans.len();
        let per_tick: Vec<bool> = spec.outputs.iter().map(|p| p.per_tick).collect();
        Self {
            lines: plans.iter().map(|p| DelayLine::new(*p)).collect(),
            identity: plans.iter().map(LinkPlan::is_identity).collect(),
            lookahead: plans.iter().map(|p| p.delay_ticks).collect(),
            every: spec.inputs.iter().map(|p| p.every.max(1)).collect(),
            sampled_ahead: true,
            have: vec![None; n],
            raw_end: vec![None; n],
            own: spec
                .inputs
                .iter()
                .map(|p| AnyMsg::default_of(p.kind))
                .collect(),
            map: (0..n as u32).map(|i| OWN | i).collect(),
            in_place: [Vec::new(), Vec::new()],
            range: (0, spec.outputs.len() as u32),
            local: spec
                .outputs
                .iter()
                .map(|p| AnyMsg::default_of(p.kind))
                .collect(),
            outs: [Written::new(per_tick.clone()), Written::new(per_tick)],
            chosen: [Stage::Output, Stage::Advance].map(|st| {
                stage(st)
                    .into_iter()
                    .filter(|&i| !plans[i].is_identity() || spec.inputs[i].every > 1)
                    .collect()
            }),
            output_in: stage(Stage::Output),
            advance_in: stage(Stage::Advance),
            holds: spec.outputs.iter().any(|p| p.stage == Stage::Advance),
            plans,
            clock,
            last: false,
            block,
        }
    }

    /// Turns lookahead off: the runner then takes every input's sample of tick k before tick
    /// k, as a plain lockstep (same results, more waiting).
    pub fn without_lookahead(mut self) -> Self {
        self.lookahead.iter_mut().for_each(|l| *l = 0);
        self.sampled_ahead = false;
        self
    }

    /// Places it in a runner's table: its outputs are the slots `range`, and input i is read
    /// in place from table slot `src` where `in_place[i] = Some(src)`.
    fn in_table(mut self, range: (u32, u32), in_place: &[Option<u32>]) -> Self {
        self.range = range;
        self.local.clear();
        let spec = self.block.spec();
        let mut lists = [Vec::new(), Vec::new()];
        for (i, src) in in_place.iter().enumerate() {
            if let Some(s) = *src {
                self.map[i] = s;
                let st = usize::from(spec.inputs[i].stage == Stage::Advance);
                lists[st].push(i);
            }
        }
        self.in_place = lists;
        self
    }

    /// The producer tick a runner must still feed on input `i` before tick `k`'s phase of
    /// that input, or `None` when it has all it needs. With lookahead a link of fixed delay d
    /// needs only the sample of tick k − d (jitter and drops only make the used sample
    /// older), and an input read every n ticks only what its last sampling tick uses; after
    /// the producer's FINAL sample nothing more comes.
    #[inline]
    pub fn need(&self, i: usize, k: u64) -> Option<u64> {
        if self.raw_end[i].is_some() {
            return None;
        }
        let k = if self.sampled_ahead {
            k - k % self.every[i]
        } else {
            k
        };
        let want = k.saturating_sub(self.lookahead[i]);
        match self.have[i] {
            Some(h) if h >= want => None,
            Some(h) => Some(h + 1),
            None => Some(0),
        }
    }

    /// Inputs read by the outputs of a tick.
    pub fn output_inputs(&self) -> &[usize] {
        &self.output_in
    }

    /// Inputs read only by the advance.
    pub fn advance_inputs(&self) -> &[usize] {
        &self.advance_in
    }

    /// Takes the producer's next sample on input `i` (runners feed each input's samples in
    /// tick order: the lockstep one of tick k, or with lookahead up to d ticks older). On a
    /// link without latency it is what the block sees, and a FINAL sample makes this tick the
    /// last; on a delayed link the sample the block sees is chosen at its tick, and the end of
    /// the run travels with the link's delay (the consumer ends when it uses the FINAL
    /// sample).
    #[inline]
    pub fn feed(&mut self, i: usize, raw: &AnyMsg) {
        let h = raw.header();
        self.have[i] = Some(h.tick);
        if h.is_final() {
            self.raw_end[i] = Some(h.tick);
        }
        if self.identity[i] {
            // A sampled input's end counts at its next sampling tick ([`Self::select`]),
            // whenever the runner happened to feed it.
            self.last |= h.is_final() && self.every[i] == 1;
            self.own[i] = *raw;
        } else {
            self.lines[i].push_raw(*raw);
        }
    }

    /// Chooses the sample of tick k on every delayed input of a phase.
    #[inline]
    fn select(&mut self, stage: Stage, k: u64) {
        let list = match stage {
            Stage::Output => &self.chosen[0],
            Stage::Advance => &self.chosen[1],
        };
        for &i in list {
            let every = self.every[i];
            if every > 1 && !k.is_multiple_of(every) {
                // Not read at this tick: nothing chosen, no end noticed (the lockstep and the
                // lookahead runner know the same at sampling ticks only).
                continue;
            }
            if self.identity[i] {
                self.last |= every > 1 && self.raw_end[i].is_some_and(|e| k >= e);
                continue;
            }
            if let Some(m) = self.lines[i].select(k) {
                let m = noisy_any(&self.plans[i], m);
                let plan = &self.plans[i];
                // The FINAL sample used, or (dropped) every sample up to it has arrived.
                self.last |= m.header().is_final()
                    || self.raw_end[i]
                        .is_some_and(|e| k >= e + plan.delay_ticks + plan.jitter_ticks);
                self.own[i] = m;
            }
        }
    }

    /// A FINAL sample of tick k read in place ends this tick, as a fed one does.
    #[inline]
    fn notice_end_in_place(&mut self, st: usize, k: u64, table: &[AnyMsg]) {
        for &i in &self.in_place[st] {
            if let Some(m) = table.get(self.map[i] as usize) {
                let h = m.header();
                self.last |= h.tick == k && h.is_final();
            }
        }
    }

    /// Runs phase `st` (0: outputs, 1: holds) of tick k over the runner's table; `finals`:
    /// some sample of this tick carries FINAL already (else no input read in place can).
    #[inline(always)]
    fn phase(&mut self, st: usize, k: u64, table: &mut [AnyMsg], finals: bool) {
        if !self.chosen[st].is_empty() {
            self.select(
                if st == 0 {
                    Stage::Output
                } else {
                    Stage::Advance
                },
                k,
            );
        }
        if finals && !self.in_place[st].is_empty() {
            self.notice_end_in_place(st, k, table);
        }
        if st == 0 {
            self.last |= k >= self.clock.last_tick;
            self.outs[1].clear();
        } else if !self.holds {
            return;
        }
        let (lo, rest) = table.split_at_mut(self.range.0 as usize);
        let (mine, hi) = rest.split_at_mut((self.range.1 - self.range.0) as usize);
        let inputs = Inputs::new(lo, hi, self.range.1, &self.own, &self.map);
        let w = &mut self.outs[st];
        w.begin(k, k * self.clock.tick_ns, self.last);
        let mut out = Outbox::new(mine, w);
        if st == 0 {
            if self.block.output(k, &inputs, &mut out) == Flow::Last {
                self.last = true;
                out.mark_last();
            }
        } else {
            self.block.hold(k, &inputs, &mut out);
        }
    }

    /// Advances over [t_k, t_{k+1}] reading the runner's table.
    #[inline]
    fn advance_in(&mut self, k: u64, table: &[AnyMsg]) {
        let (lo, rest) = table.split_at(self.range.0 as usize);
        let hi = rest
            .get((self.range.1 - self.range.0) as usize..)
            .unwrap_or(&[]);
        let inputs = Inputs::new(lo, hi, self.range.1, &self.own, &self.map);
        self.block.advance(k, &inputs);
    }

    /// Runs a phase on its own output slots.
    fn phase_alone(&mut self, st: usize, k: u64) {
        let mut table = std::mem::take(&mut self.local);
        self.phase(st, k, &mut table, false);
        self.local = table;
    }

    /// The outputs of tick k, stamped (running alone): (port, message) in the order written.
    #[inline]
    pub fn output(&mut self, k: u64) -> impl Iterator<Item = (usize, &AnyMsg)> {
        self.phase_alone(0, k);
        self.outs[0].iter(&self.local)
    }

    /// The outputs of tick k that need the advance inputs, stamped (running alone).
    #[inline]
    pub fn hold(&mut self, k: u64) -> impl Iterator<Item = (usize, &AnyMsg)> {
        self.phase_alone(1, k);
        self.outs[1].iter(&self.local)
    }

    /// The outputs of the current tick of both phases (running alone).
    pub fn outputs(&self) -> impl Iterator<Item = (usize, &AnyMsg)> {
        self.outs[0]
            .iter(&self.local)
            .chain(self.outs[1].iter(&self.local))
    }

    /// Whether the current tick is the last.
    pub fn is_last(&self) -> bool {
        self.last
    }

    /// Advances over [t_k, t_{k+1}] (running alone).
    #[inline]
    pub fn advance(&mut self, k: u64) {
        let table = std::mem::take(&mut self.local);
        self.advance_in(k, &table);
        self.local = table;
    }
}

/// All blocks of a graph in one thread: the tick engine. Outputs of a tick in schedule order,
/// then the holds, then every block advances. The samples are one table with one slot per
/// channel, which its producer writes and its consumers read in place (an undelayed link
/// whose producer comes first in the tick); only a delayed or sampled input, or one whose
/// producer comes later, is copied into the consumer's private slot — and only a sample of this
/// tick is (a producer later in the schedule still holds its previous tick's: none is fed, as
/// on a transport). Generic over the block type: over a model kind's [`crate::block_enum!`]
/// the block calls are static; over `Box<dyn Block>` (the default) any blocks run.
pub struct TickEngine<B: Block = Box<dyn Block>> {
    /// The graph.
    pub graph: Graph,
    runs: Vec<BlockRun<B>>,
    /// One slot per channel: block b's outputs are the slots of its range.
    table: Vec<AnyMsg>,
    /// Per phase (outputs, holds), in schedule order.
    steps: [Vec<Step>; 2],
    /// Per channel: (producing block, its output port).
    producer: Vec<(usize, usize)>,
    /// Per channel: its slot in `table`.
    chan_slot: Vec<usize>,
    k: u64,
    started: bool,
    finished: bool,
}

/// One block's turn in a phase of the tick engine: (block, [(input port, source slot)]) — the
/// inputs it copies (those read in place are not listed).
type Step = (usize, Vec<(usize, usize)>);

/// A tick engine whatever its block type: what the simulations and studies drive
/// ([`engine`] builds the scenario's, through its model kind).
pub trait Engine: Send {
    /// The graph.
    fn graph(&self) -> &Graph;
    /// Runs the next tick (advancing over the previous one first); `None` once the last tick
    /// is past.
    fn tick(&mut self) -> Option<TickView<'_>>;
    /// Why a block ended the run, if one failed ([`Block::failure`]).
    fn failure(&self) -> Option<String>;
}

/// The outputs of every block of an engine's current tick, whatever the block type.
trait Produced {
    /// What block `b` wrote in the tick (output phase, hold phase) and where its output
    /// slots start in the table.
    fn of(&self, b: usize) -> (&Written, &Written, usize);
}

impl<B: Block> Produced for Vec<BlockRun<B>> {
    fn of(&self, b: usize) -> (&Written, &Written, usize) {
        let r = &self[b];
        (&r.outs[0], &r.outs[1], r.range.0 as usize)
    }
}

/// What one tick of the engine produced.
pub struct TickView<'a> {
    /// Tick k.
    pub k: u64,
    /// This tick is the run's last.
    pub last: bool,
    runs: &'a dyn Produced,
    table: &'a [AnyMsg],
    producer: &'a [(usize, usize)],
    /// Per channel: its slot in `table`.
    chan_slot: &'a [usize],
}

impl<'a> TickView<'a> {
    /// The table slot of channel `c` and whether it is known not to have been written in this
    /// tick (a port's first message of a tick is in its slot, stamped with the tick; at tick 0
    /// a slot never written looks the same, so there the list of what was written decides).
    #[inline]
    fn slot(&self, c: usize) -> (Option<&'a AnyMsg>, bool) {
        let m = self.chan_slot.get(c).and_then(|&at| self.table.get(at));
        let quiet = self.k > 0 && m.is_none_or(|m| m.header().tick != self.k);
        (m, quiet)
    }

    /// The samples of tick k on channel `c` (a per-tick channel has one; events none or
    /// several), in the order they were written.
    pub fn channel(&self, c: usize) -> impl Iterator<Item = &'a AnyMsg> + 'a {
        let (b, port) = self.producer[c];
        let (_, quiet) = self.slot(c);
        let table = self.table;
        (!quiet)
            .then(|| self.runs.of(b))
            .into_iter()
            .flat_map(move |(o, h, at)| {
                let slots = table.get(at..).unwrap_or(&[]);
                o.iter(slots)
                    .chain(h.iter(slots))
                    .filter(move |(p, _)| *p == port)
                    .map(|(_, m)| m)
            })
    }

    /// The first sample of tick k on channel `c`.
    #[inline]
    pub fn first(&self, c: usize) -> Option<&'a AnyMsg> {
        match self.slot(c) {
            (_, true) => None,
            (m, false) if self.k > 0 => m,
            _ => self.channel(c).next(),
        }
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.producer.len()
    }
}

impl<B: Block> TickEngine<B> {
    /// An engine over blocks given in the graph's block order.
    pub fn new(graph: Graph, blocks: Vec<B>, clock: Clock) -> Self {
        let producer: Vec<(usize, usize)> = graph.channels.iter().map(|c| c.producer).collect();
        // The table: block b's outputs at the slots of its range, in block order.
        let mut ranges = Vec::with_capacity(graph.blocks.len());
        let mut slot_of: Vec<Vec<usize>> = Vec::with_capacity(graph.blocks.len());
        let mut table = Vec::new();
        for spec in &graph.blocks {
            let lo = table.len();
            slot_of.push((lo..lo + spec.outputs.len()).collect());
            table.extend(spec.outputs.iter().map(|p| AnyMsg::default_of(p.kind)));
            ranges.push((lo as u32, table.len() as u32));
        }
        // When a port is written or read in a tick: (phase, place in the schedule).
        let place: Vec<usize> = {
            let mut p = vec![usize::MAX; graph.blocks.len()];
            for (i, &b) in graph.order.iter().enumerate() {
                p[b] = i;
            }
            p
        };
        let phase_of = |s: Stage| usize::from(s == Stage::Advance);
        let mut in_place: Vec<Vec<Option<u32>>> = Vec::with_capacity(graph.blocks.len());
        for (b, spec) in graph.blocks.iter().enumerate() {
            in_place.push(
                spec.inputs
                    .iter()
                    .enumerate()
                    .map(|(i, p)| {
                        let (sb, sp) = producer[graph.sources[b][i]];
                        let written = (phase_of(graph.blocks[sb].outputs[sp].stage), place[sb]);
                        let read = (phase_of(p.stage), place[b]);
                        (p.link.is_identity() && p.every <= 1 && sb != b && written < read)
                            .then_some(slot_of[sb][sp] as u32)
                    })
                    .collect(),
            );
        }
        let runs: Vec<BlockRun<B>> = blocks
            .into_iter()
            .enumerate()
            .map(|(b, block)| BlockRun::new(block, clock).in_table(ranges[b], &in_place[b]))
            .collect();
        let phase = |stage: Stage| -> Vec<Step> {
            graph
                .order
                .iter()
                .map(|&b| {
                    let feeds = graph.blocks[b]
                        .inputs
                        .iter()
                        .enumerate()
                        .filter(|(i, p)| p.stage == stage && in_place[b][*i].is_none())
                        .map(|(i, _)| {
                            let (sb, sp) = producer[graph.sources[b][i]];
                            (i, slot_of[sb][sp])
                        })
                        .collect();
                    (b, feeds)
                })
                .collect()
        };
        Self {
            steps: [phase(Stage::Output), phase(Stage::Advance)],
            chan_slot: producer.iter().map(|&(b, p)| slot_of[b][p]).collect(),
            producer,
            runs,
            table,
            graph,
            k: 0,
            started: false,
            finished: false,
        }
    }

    /// The block of instance `b`.
    pub fn block(&self, b: usize) -> &B {
        &self.runs[b].block
    }

    /// Runs the next tick (advancing over the previous one first); `None` once the last tick
    /// is past.
    #[inline]
    pub fn tick(&mut self) -> Option<TickView<'_>> {
        if self.started {
            if self.finished {
                return None;
            }
            for &b in &self.graph.order {
                self.runs[b].advance_in(self.k, &self.table);
            }
            self.k += 1;
        }
        self.started = true;
        let k = self.k;
        let mut finals = false;
        run_phase::<B, 0>(
            &mut self.runs,
            &mut self.table,
            &self.steps[0],
            k,
            &mut finals,
        );
        run_phase::<B, 1>(
            &mut self.runs,
            &mut self.table,
            &self.steps[1],
            k,
            &mut finals,
        );
        let last = self.runs.iter().any(BlockRun::is_last);
        self.finished = last;
        Some(TickView {
            k,
            last,
            runs: &self.runs,
            table: &self.table,
            producer: &self.producer,
            chan_slot: &self.chan_slot,
        })
    }
}

/// Phase `ST` (0: outputs, 1: holds) of tick k of the tick engine, in schedule order.
#[inline(always)]
fn run_phase<B: Block, const ST: usize>(
    runs: &mut [BlockRun<B>],
    table: &mut [AnyMsg],
    steps: &[Step],
    k: u64,
    finals: &mut bool,
) {
    for (b, feeds) in steps {
        let Some(run) = runs.get_mut(*b) else {
            continue;
        };
        for &(i, src) in feeds {
            // Only a sample of this tick is fed (a producer later in the schedule still
            // holds its previous tick's: none is fed, as on a transport).
            if let Some(m) = table.get(src) {
                if m.header().tick == k {
                    run.feed(i, m);
                }
            }
        }
        run.phase(ST, k, table, *finals);
        *finals |= run.outs[ST].wrote_final();
    }
}

impl<B: Block> Engine for TickEngine<B> {
    fn graph(&self) -> &Graph {
        &self.graph
    }

    fn failure(&self) -> Option<String> {
        self.runs.iter().find_map(|r| r.block.failure())
    }

    fn tick(&mut self) -> Option<TickView<'_>> {
        TickEngine::tick(self)
    }
}

/// Runs block `b` of a graph over a transport, in lockstep with the others: the process (and
/// thread) runner of one block ([`run_group`] of one).
pub fn run_node<T: Transport>(
    t: &T,
    g: &Graph,
    b: usize,
    block: Box<dyn Block>,
    clock: Clock,
    o: &NodeOptions,
) -> Result<NodeReport, NodeError> {
    run_group(t, g, vec![(b, block)], clock, o)
}

/// One member of a process: its block run and its ports.
struct Member {
    b: usize,
    run: BlockRun,
    subs: Vec<AnySub>,
    pubs: Vec<AnyPub>,
    done: bool,
}

/// Runs blocks of a graph (one process: `(index, block)`) over a transport, in lockstep with
/// the others. Every tick the members take their turns in schedule order, outputs first, then
/// holds, then every advance — the order the tick engine uses — so a member's input from
/// another member of the process is already there when it reads it. Publishers wait at the
/// start barrier for every consumer (and the recorder); at the end the process stays until
/// the recorder acknowledges the run (its final report), or, without a recorder, until every
/// consumer of its outputs has left. Progress is reported under every member's code.
pub fn run_group<T: Transport>(
    t: &T,
    g: &Graph,
    mut blocks: Vec<(usize, Box<dyn Block>)>,
    clock: Clock,
    o: &NodeOptions,
) -> Result<NodeReport, NodeError> {
    let pos = |b: usize| g.order.iter().position(|&x| x == b).unwrap_or(usize::MAX);
    blocks.sort_by_key(|(b, _)| pos(*b));
    let first = blocks.first().map_or(0, |(b, _)| *b);
    let name = g
        .process_of(first)
        .map_or_else(|| g.blocks[first].name.clone(), |p| p.name.clone());
    let name = name.as_str();
    let rec = usize::from(o.recorder);
    let mut members: Vec<Member> = Vec::new();
    for (b, block) in blocks {
        let spec = &g.blocks[b];
        let mut subs: Vec<AnySub> = Vec::new();
        for p in &spec.inputs {
            subs.push(any_subscriber(t, &p.topic, p.kind).map_err(at(name, 0))?);
        }
        let mut pubs: Vec<AnyPub> = Vec::new();
        for p in &spec.outputs {
            pubs.push(any_publisher(t, &p.topic, p.kind).map_err(at(name, 0))?);
        }
        let run = BlockRun::new(block, clock);
        members.push(Member {
            b,
            run: if o.lookahead {
                run
            } else {
                run.without_lookahead()
            },
            subs,
            pubs,
            done: false,
        });
    }
    let mut progress = t
        .publisher(&crate::msg::progress_topic())
        .map_err(at(name, 0))?;
    let mut credits = Credits::new(if o.recorder {
        Some(
            t.subscriber(&crate::msg::progress_topic())
                .map_err(at(name, 0))?,
        )
    } else {
        None
    });
    let stop = t.stop();
    for m in &members {
        for (p, port) in m.pubs.iter().zip(&g.blocks[m.b].outputs) {
            await_subscribers(
                p.as_ref(),
                g.consumers(&port.topic) + rec,
                stop,
                BARRIER_TIMEOUT,
            )
            .map_err(at(name, 0))?;
        }
    }
    let tick_ns = clock.tick_ns;
    let mut pacer = o.realtime.then(|| Pacer::new(tick_ns));
    let mut k: u64 = 0;
    let mut since_report = Stopwatch::start();
    // The ticks; on a stop or a failure the samples sent so far must still reach the recorder.
    let mut ticks = || loop {
        if let Some(p) = pacer.as_mut() {
            p.wait_for(k);
        }
        credits
            .wait_for(k, stop, o.input_timeout)
            .map_err(at(name, k))?;
        for stage in [Stage::Output, Stage::Advance] {
            for m in members.iter_mut().filter(|m| !m.done) {
                let code = m.b as u64;
                let n_in = match stage {
                    Stage::Output => m.run.output_in.len(),
                    Stage::Advance => m.run.advance_in.len(),
                };
                for j in 0..n_in {
                    let i = match stage {
                        Stage::Output => m.run.output_in[j],
                        Stage::Advance => m.run.advance_in[j],
                    };
                    while let Some(want) = m.run.need(i, k) {
                        let msg = wait_input(
                            m.subs[i].as_mut(),
                            &mut progress,
                            t,
                            o,
                            name,
                            code,
                            tick_ns,
                            want,
                        )?;
                        m.run.feed(i, &msg);
                    }
                }
                let st = usize::from(stage == Stage::Advance);
                m.run.phase_alone(st, k);
                for (port, msg) in m.run.outs[st].iter(&m.run.local) {
                    m.pubs[port].send(msg).map_err(at(name, k))?;
                }
            }
        }
        let overruns = pacer.as_ref().map_or(0, |p| p.overruns);
        for m in members.iter_mut().filter(|m| !m.done && m.run.is_last()) {
            m.done = true;
            m.subs.clear();
            report(
                &mut progress,
                m.b as u64,
                Header::new(k, tick_ns, true),
                overruns,
                0,
            );
        }
        if members.iter().all(|m| m.done) {
            if o.recorder {
                credits.linger(stop, LINGER_TIMEOUT);
            } else {
                let pubs: Vec<AnyPub> = members.iter_mut().flat_map(|m| m.pubs.drain(..)).collect();
                crate::lockstep::await_consumers_gone(&pubs, stop, LINGER_TIMEOUT);
            }
            // A block that ended the run because it failed (an FMU call refused) fails the
            // process, after the run ended in order.
            if let Some((m, why)) = members
                .iter()
                .find_map(|m| m.run.block.failure().map(|w| (m, w)))
            {
                return Err(NodeError::Block {
                    node: g.blocks[m.b].name.clone(),
                    reason: why,
                });
            }
            return Ok(NodeReport {
                last_tick: k,
                overruns,
                written: 0,
            });
        }
        // Every PROGRESS_EVERY ticks, and at least twice a second when ticks are slow (a
        // node with a huge `sim.substeps` is slow, not hung: the launcher sees it advance).
        let due = k.is_multiple_of(PROGRESS_EVERY)
            || (k.is_multiple_of(8) && since_report.elapsed_s() > 0.5);
        if due {
            since_report = Stopwatch::start();
            for m in members.iter().filter(|m| !m.done) {
                report(
                    &mut progress,
                    m.b as u64,
                    Header::new(k, tick_ns, false),
                    overruns,
                    0,
                );
            }
        }
        for m in members.iter_mut().filter(|m| !m.done) {
            m.run.advance(k);
        }
        k += 1;
    };
    let result = ticks();
    if result.is_err() {
        // Stopped (Ctrl-C) or failed: tell the recorder that nothing more comes from this
        // process, and keep the ports until it has taken everything sent and closed the
        // record (iceoryx2 drops what a subscriber has not taken when its publisher goes away).
        let mut h = Header::new(k, tick_ns, true);
        h.flags |= Header::STOPPED;
        for m in &members {
            report(&mut progress, m.b as u64, h, 0, 0);
        }
        if o.recorder {
            credits.linger(&crate::transport::StopFlag::new(), STOP_LINGER);
        }
    }
    result
}

/// Longest stay of a stopped node for the recorder to take its last samples (the recorder
/// drains for at most [`STOP_DRAIN`]; `emslev run` escalates to SIGKILL after 5 s).
pub const STOP_LINGER: std::time::Duration = std::time::Duration::from_millis(2500);
/// Longest drain of a stopped recorder: it writes what every node sent until each has said it
/// sends no more.
pub const STOP_DRAIN: std::time::Duration = std::time::Duration::from_millis(1500);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::BlockSpec;
    use crate::msg::{MsgKind, SensorMsg, VoltageMsg};

    /// A source that writes x_k = k on /x (and, at tick `end`, says it is the last) and a
    /// consumer that writes y_k = 2 x_k + (its previous x) on /y: one input read in place
    /// (`x`, undelayed, producer first) and, on the consumer's second input, the consumer's
    /// own previous output (/y fed back, read in its advance: a private, copied slot).
    struct Src(BlockSpec, u64);
    struct Dst(BlockSpec, f64);

    impl Block for Src {
        fn spec(&self) -> &BlockSpec {
            &self.0
        }
        fn output(&mut self, k: u64, _: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
            out.put(
                0,
                SensorMsg {
                    gap_m: k as f64,
                    ..Default::default()
                },
            );
            if k == self.1 {
                Flow::Last
            } else {
                Flow::Continue
            }
        }
        fn advance(&mut self, _: u64, _: &Inputs<'_>) {}
    }

    impl Block for Dst {
        fn spec(&self) -> &BlockSpec {
            &self.0
        }
        fn output(&mut self, _: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
            let x: SensorMsg = inputs.get(0);
            out.put(
                0,
                VoltageMsg {
                    voltage_v: 2.0 * x.gap_m + self.1,
                    ..Default::default()
                },
            );
            Flow::Continue
        }
        fn advance(&mut self, _: u64, inputs: &Inputs<'_>) {
            self.1 = inputs.get::<VoltageMsg>(1).voltage_v;
        }
    }

    fn blocks(end: u64) -> (Graph, Vec<Box<dyn Block>>) {
        let src =
            BlockSpec::new("src", "src").output("x", "/x", MsgKind::SensorMsg, Stage::Output, true);
        let dst = BlockSpec::new("dst", "dst")
            .input("x", "/x", MsgKind::SensorMsg, Stage::Output)
            .input("y", "/y", MsgKind::VoltageMsg, Stage::Advance)
            .output("y", "/y", MsgKind::VoltageMsg, Stage::Output, true);
        let g = Graph::new(vec![dst.clone(), src.clone()]).unwrap();
        let b: Vec<Box<dyn Block>> = vec![Box::new(Dst(dst, 0.0)), Box::new(Src(src, end))];
        (g, b)
    }

    /// (tick, flags, value bits) of every /y sample.
    type Trace = Vec<(u64, u64, u64)>;

    /// The engine reads x in place and y through a copy, and ends the consumer's tick on the
    /// FINAL x it read in place: the same samples, bit for bit and flag for flag, as each block
    /// run alone and fed by hand (the process runners' way), and as the closed form.
    #[test]
    fn inputs_read_in_place_give_what_fed_copies_give() {
        let clock = Clock {
            tick_ns: 10,
            last_tick: 100,
        };
        let (g, b) = blocks(5);
        let y = g.channel("/y").unwrap();
        let mut eng = TickEngine::new(g, b, clock);
        // x is read in place, the fed-back y is copied.
        assert_eq!(eng.runs[0].in_place[0], vec![0]);
        assert!(eng.runs[0].in_place[1].is_empty());
        let mut engine: Trace = Vec::new();
        while let Some(v) = eng.tick() {
            for m in v.channel(y) {
                let h = m.header();
                let u = m.get::<VoltageMsg>().unwrap().voltage_v;
                engine.push((h.tick, h.flags, u.to_bits()));
            }
        }
        // Alone: the source's samples fed to the consumer, its own output fed back.
        let (_, mut b) = blocks(5);
        let mut src = BlockRun::new(b.pop().unwrap(), clock);
        let mut dst = BlockRun::new(b.pop().unwrap(), clock);
        let mut alone: Trace = Vec::new();
        for k in 0..=clock.last_tick {
            let x: Vec<AnyMsg> = src.output(k).map(|(_, m)| *m).collect();
            dst.feed(0, &x[0]);
            let out: Vec<AnyMsg> = dst.output(k).map(|(_, m)| *m).collect();
            dst.feed(1, &out[0]);
            for m in &out {
                let u = m.get::<VoltageMsg>().unwrap().voltage_v;
                alone.push((m.header().tick, m.header().flags, u.to_bits()));
            }
            if src.is_last() || dst.is_last() {
                break;
            }
            src.advance(k);
            dst.advance(k);
        }
        assert_eq!(engine, alone);
        // y_k = 2k + y_{k-1}: 0, 2, 6, 12, 20, 30; FINAL on the last (tick 5) only.
        let want: Vec<f64> = (0..=5u64)
            .scan(0.0, |prev, k| {
                *prev += 2.0 * k as f64;
                Some(*prev)
            })
            .collect();
        let got: Vec<f64> = engine.iter().map(|t| f64::from_bits(t.2)).collect();
        assert_eq!(got, want);
        let finals: Vec<bool> = engine.iter().map(|t| t.1 & Header::FINAL != 0).collect();
        assert_eq!(finals, [false, false, false, false, false, true]);
    }
}
