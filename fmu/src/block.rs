//! The FMU block: one co-simulation FMU instance stepped tick by tick (the block of a
//! scenario's `[blocks."NAME"]` entry, `emslev_cosim::models::fmu`).
//!
//! Tick k (communication step n ticks, `period_ticks`; k_s the sampling tick k − k mod n):
//! 1. outputs — at k_s: the output-stage inputs of tick k_s set, then the output-stage outputs
//!    read (after the `doStep` that ended at t_k, or initialisation at k = 0); between, held;
//! 2. hold — the same for the advance-stage ports;
//! 3. advance — at k_s the advance-stage inputs set; at the last tick of a step,
//!    `doStep(t_{k_s}, n·h)`.
//!
//! A call the FMU refuses (Discard, Error, Fatal) or an FMU that asks to terminate ends the run
//! at that tick, in order: the block writes its last outputs (FINAL) and names the instance,
//! the FMU, the call and the tick ([`FmuBlock::failure`]).

use crate::{Fmu, Instance, StepEnd, Variable};
use emslev_cosim::block::{Block, Flow, Inputs, Outbox};
use emslev_cosim::graph::{BlockSpec, Stage};
use emslev_cosim::models::fmu::Mapping;
use emslev_cosim::msg::{AnyMsg, EventKindCode, Header, Value};
use emslev_cosim::scenario::Scenario;
use std::path::PathBuf;

struct Live {
    // Dropped first: the instance, then the unpacked archive it came from.
    inst: Instance,
    _fmu: Fmu,
}

/// An FMU instance as a block ([`super`]).
pub struct FmuBlock {
    spec: BlockSpec,
    path: PathBuf,
    live: Option<Live>,
    variables: Vec<Variable>,
    mapping: Mapping,
    period: u64,
    tick_s: f64,
    /// Per FMU input variable set by a port or a constant: its values.
    inputs: Vec<(usize, Vec<f64>)>,
    /// Per FMU output variable read: its values.
    outputs: Vec<(usize, Vec<f64>)>,
    /// Per stage (outputs, hold): (input port, field, slot of `inputs`, element) of the
    /// mapped inputs read, and the slots they touch (each set once).
    in_binds: [Vec<Bind>; 2],
    in_sets: [Vec<usize>; 2],
    /// Per stage: (output port, field, slot of `outputs`, element) of the mapped outputs
    /// written, and the slots they read (each got once).
    out_binds: [Vec<Bind>; 2],
    out_gets: [Vec<usize>; 2],
    /// Per stage: the value references of its inputs set and outputs read when all are scalar
    /// Float64 (FMI 2.0: Real) — one call each a tick instead of one per variable — and their
    /// values in the order of `in_sets` / `out_gets`.
    in_batch: [Option<(Vec<u32>, Vec<f64>)>; 2],
    out_batch: [Option<(Vec<u32>, Vec<f64>)>; 2],
    /// Per stage, per bind of `in_binds` / `out_binds`: its place in the stage's batch.
    in_bi: [Vec<usize>; 2],
    out_bi: [Vec<usize>; 2],
    /// The advance-stage inputs of this tick were set (by the hold): 1 + the tick.
    advance_set: u64,
    /// Per stage: its output ports; the binds (of `out_binds`) whose value decides whether
    /// their port is written (a port not written every tick) or ends the run (run events);
    /// and those ports.
    stage_ports: [Vec<usize>; 2],
    watched: [Vec<usize>; 2],
    watched_ports: [Vec<usize>; 2],
    /// Per output port: the message last computed.
    msgs: Vec<AnyMsg>,
    /// Per output port not written every tick (run events): it got a value other than 0 at
    /// the last read, so it is written at this tick.
    fresh: Vec<bool>,
    /// A run event that ends the run came at this tick (FINAL).
    last: bool,
    /// Why the run ends at the next output (a refused call, the FMU's own request).
    end: Option<String>,
    failed: bool,
}

/// (port, message field, slot of the block's value buffers, element of the variable).
type Bind = (usize, usize, usize, usize);

fn stage_index(st: Stage) -> usize {
    usize::from(st == Stage::Advance)
}

fn slot(list: &mut Vec<(usize, Vec<f64>)>, var: usize, len: usize, start: &[f64]) -> usize {
    if let Some(i) = list.iter().position(|(v, _)| *v == var) {
        return i;
    }
    let mut x = vec![0.0; len];
    for (a, b) in x.iter_mut().zip(start) {
        *a = *b;
    }
    list.push((var, x));
    list.len() - 1
}

impl FmuBlock {
    /// The FMU instance of `spec` (its `[blocks."NAME"]` entry): unpacked, instantiated,
    /// parameters set and initialised. A failure here ends the run at tick 0, named.
    pub fn new(spec: &BlockSpec, s: &Scenario) -> Self {
        let sec = s.blocks.get(&spec.name);
        let mut b = Self {
            spec: spec.clone(),
            path: sec.map(|x| x.fmu.clone()).unwrap_or_default(),
            live: None,
            variables: Vec::new(),
            mapping: Mapping {
                inputs: Vec::new(),
                constants: Vec::new(),
                outputs: Vec::new(),
                parameters: Vec::new(),
            },
            period: sec.map_or(1, |x| x.period_ticks.max(1)),
            tick_s: s.sim.tick_s,
            inputs: Vec::new(),
            outputs: Vec::new(),
            in_binds: [Vec::new(), Vec::new()],
            in_sets: [Vec::new(), Vec::new()],
            out_binds: [Vec::new(), Vec::new()],
            out_gets: [Vec::new(), Vec::new()],
            in_batch: [None, None],
            out_batch: [None, None],
            in_bi: [Vec::new(), Vec::new()],
            out_bi: [Vec::new(), Vec::new()],
            advance_set: 0,
            stage_ports: [0, 1].map(|st| {
                (0..spec.outputs.len())
                    .filter(|&p| stage_index(spec.outputs[p].stage) == st)
                    .collect()
            }),
            watched: [Vec::new(), Vec::new()],
            watched_ports: [Vec::new(), Vec::new()],
            msgs: spec
                .outputs
                .iter()
                .map(|p| AnyMsg::default_of(p.kind))
                .collect(),
            fresh: vec![false; spec.outputs.len()],
            last: false,
            end: None,
            failed: false,
        };
        let Some(sec) = sec else {
            b.fail(
                0,
                format!("no [blocks.\"{}\"] entry in the scenario", spec.name),
            );
            return b;
        };
        if let Err(e) = b.start(sec, s) {
            b.fail(0, e);
        }
        b
    }

    fn start(
        &mut self,
        sec: &emslev_cosim::scenario::FmuBlockSection,
        s: &Scenario,
    ) -> Result<(), String> {
        let fmu = Fmu::open(&sec.fmu).map_err(|e| e.to_string())?;
        let d = &fmu.description;
        // The mapping again, over the ports the graph gave this instance (its inputs' topics
        // are the producers', its outputs the ports it writes).
        let producers = self
            .spec
            .inputs
            .iter()
            .map(|p| (p.topic.clone(), (p.kind, true)))
            .collect();
        let (_, mapping) = emslev_cosim::models::fmu::spec_of(
            &self.spec.name,
            sec,
            d,
            Some(&self.spec),
            &producers,
        )
        .map_err(|e| e.to_string())?;
        self.variables = d.variables.clone();
        // Where each mapped value goes, per stage, worked out once (nothing searched or
        // allocated per tick).
        for &(port, field, ref r) in &mapping.inputs {
            let v = &d.variables[r.var];
            let at = slot(&mut self.inputs, r.var, r.len, &v.start);
            let st = stage_index(self.spec.inputs[port].stage);
            self.in_binds[st].push((port, field, at, r.elem));
            if !self.in_sets[st].contains(&at) {
                self.in_sets[st].push(at);
            }
        }
        for (r, _) in &mapping.constants {
            let v = &d.variables[r.var];
            slot(&mut self.inputs, r.var, r.len, &v.start);
        }
        for &(port, field, ref r) in &mapping.outputs {
            let at = slot(&mut self.outputs, r.var, r.len, &[]);
            let st = stage_index(self.spec.outputs[port].stage);
            self.out_binds[st].push((port, field, at, r.elem));
            if !self.out_gets[st].contains(&at) {
                self.out_gets[st].push(at);
            }
        }
        let scalar = |var: usize| {
            let v = &d.variables[var];
            v.ty == crate::VarType::Float64 && v.dims.is_empty()
        };
        for st in 0..2 {
            let ins: Vec<usize> = self.in_sets[st]
                .iter()
                .map(|&at| self.inputs[at].0)
                .collect();
            if ins.iter().all(|&v| scalar(v)) {
                let vrs: Vec<u32> = ins.iter().map(|&v| d.variables[v].vr).collect();
                self.in_batch[st] = Some((vrs, vec![0.0; ins.len()]));
            }
            let outs: Vec<usize> = self.out_gets[st]
                .iter()
                .map(|&at| self.outputs[at].0)
                .collect();
            if outs.iter().all(|&v| scalar(v)) {
                let vrs: Vec<u32> = outs.iter().map(|&v| d.variables[v].vr).collect();
                self.out_batch[st] = Some((vrs, vec![0.0; outs.len()]));
            }
            let place = |sets: &[usize], at: usize| sets.iter().position(|&a| a == at).unwrap_or(0);
            self.in_bi[st] = self.in_binds[st]
                .iter()
                .map(|b| place(&self.in_sets[st], b.2))
                .collect();
            self.out_bi[st] = self.out_binds[st]
                .iter()
                .map(|b| place(&self.out_gets[st], b.2))
                .collect();
            let spec = &self.spec;
            let watch = |p: usize| {
                !spec.outputs[p].per_tick
                    || spec.outputs[p].kind == emslev_cosim::msg::MsgKind::EventMsg
            };
            self.watched[st] = (0..self.out_binds[st].len())
                .filter(|&b| watch(self.out_binds[st][b].0))
                .collect();
            let mut ports: Vec<usize> = self.watched[st]
                .iter()
                .map(|&b| self.out_binds[st][b].0)
                .collect();
            ports.sort_unstable();
            ports.dedup();
            self.watched_ports[st] = ports;
        }
        let mut inst = fmu
            .instantiate(&self.spec.name)
            .map_err(|e| e.to_string())?;
        let structural: Vec<(&Variable, Vec<f64>)> = mapping
            .parameters
            .iter()
            .filter(|(v, _)| d.variables[*v].causality == crate::Causality::StructuralParameter)
            .map(|(v, x)| (&d.variables[*v], x.clone()))
            .collect();
        inst.configure(&structural).map_err(|e| e.to_string())?;
        for (v, x) in &mapping.parameters {
            let var = &d.variables[*v];
            if var.causality != crate::Causality::StructuralParameter {
                inst.set(var, x).map_err(|e| e.to_string())?;
            }
        }
        let stop = s.ticks() as f64 * s.sim.tick_s;
        inst.enter_initialization(0.0, stop)
            .map_err(|e| e.to_string())?;
        for (r, c) in &mapping.constants {
            let i = slot(&mut self.inputs, r.var, r.len, &[]);
            self.inputs[i].1[r.elem] = *c;
        }
        // Constants (and the start values of the mapped inputs) before initialisation ends.
        for (var, x) in &self.inputs {
            inst.set(&d.variables[*var], x).map_err(|e| e.to_string())?;
        }
        inst.exit_initialization().map_err(|e| e.to_string())?;
        inst.calls_done();
        self.mapping = mapping;
        self.live = Some(Live { inst, _fmu: fmu });
        Ok(())
    }

    fn fail(&mut self, k: u64, why: String) {
        let msg = format!(
            "FMU block {} ({}) stopped the run at tick {k}: {why}",
            self.spec.name,
            self.path.display()
        );
        tracing::error!("{msg}");
        crate::no_call_under_way();
        self.failed = true;
        self.end = Some(msg);
        self.live = None;
    }

    /// Sets the inputs of stage `st` from the tick's samples.
    fn set_inputs(&mut self, st: Stage, inputs: &Inputs<'_>) -> Result<(), String> {
        let Some(live) = &mut self.live else {
            return Ok(());
        };
        let st = stage_index(st);
        let value = |port: usize, field: usize| match inputs.msg(port).map(|m| m.value(field)) {
            Some(Value::F64(x)) => Some(x),
            Some(Value::U64(n)) => Some(n as f64),
            None => None,
        };
        if let Some((vrs, x)) = &mut self.in_batch[st] {
            if vrs.is_empty() {
                return Ok(());
            }
            // Scalars: each bound field straight into the batch, one call.
            for (&(port, field, _, _), &bi) in self.in_binds[st].iter().zip(&self.in_bi[st]) {
                if let (Some(v), Some(slot)) = (value(port, field), x.get_mut(bi)) {
                    *slot = v;
                }
            }
            return live.inst.set_scalars(vrs, x).map_err(|e| e.to_string());
        }
        for &(port, field, at, elem) in &self.in_binds[st] {
            if let Some(v) = value(port, field) {
                self.inputs[at].1[elem] = v;
            }
        }
        for &at in &self.in_sets[st] {
            let (var, x) = &self.inputs[at];
            live.inst
                .set(&self.variables[*var], x)
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    /// Reads the outputs of the ports of stage `st` into their messages.
    fn get_outputs(&mut self, st: Stage) -> Result<(), String> {
        let Some(live) = &mut self.live else {
            return Ok(());
        };
        let st = stage_index(st);
        if let Some((vrs, x)) = &mut self.out_batch[st] {
            if !vrs.is_empty() {
                live.inst.get_scalars(vrs, x).map_err(|e| e.to_string())?;
            }
            // Scalars: each bound field straight from the batch.
            for (&(port, field, _, _), &bi) in self.out_binds[st].iter().zip(&self.out_bi[st]) {
                self.msgs[port].set_value(field, x.get(bi).copied().unwrap_or(0.0));
            }
        } else {
            for &at in &self.out_gets[st] {
                let (var, x) = &mut self.outputs[at];
                live.inst
                    .get(&self.variables[*var], x)
                    .map_err(|e| e.to_string())?;
            }
            for &(port, field, at, elem) in &self.out_binds[st] {
                self.msgs[port].set_value(field, self.outputs[at].1[elem]);
            }
        }
        // Whether a port not written every tick got a value, whether a run event came.
        for &p in &self.watched_ports[st] {
            self.fresh[p] = false;
        }
        for &b in &self.watched[st] {
            let (port, _, at, elem) = self.out_binds[st][b];
            let v = match &self.out_batch[st] {
                Some((_, x)) => x.get(self.out_bi[st][b]).copied().unwrap_or(0.0),
                None => self.outputs[at].1[elem],
            };
            self.fresh[port] |= v != 0.0;
        }
        self.events(st);
        Ok(())
    }

    /// A run event other than run-started ends the run at this tick, like a plant's (FINAL).
    fn events(&mut self, st: usize) {
        for &port in &self.watched_ports[st] {
            if let AnyMsg::EventMsg(e) = &mut self.msgs[port] {
                let ends = self.fresh[port] && e.kind != EventKindCode::RunStarted as u64;
                e.header.flags = if ends { Header::FINAL } else { 0 };
                self.last |= ends;
            }
        }
    }

    /// Writes the ports of stage `st`: every tick the per-tick ones, the others (run events)
    /// at the tick the FMU gave them a value.
    fn put(&mut self, st: Stage, out: &mut Outbox<'_>) {
        for &p in &self.stage_ports[stage_index(st)] {
            // (`fresh` is cleared either way: a run event is written once.)
            let fresh = std::mem::take(&mut self.fresh[p]);
            if self.spec.outputs[p].per_tick || fresh {
                out.put(p, self.msgs[p]);
            }
        }
    }

    fn phase(&mut self, k: u64, st: Stage, inputs: &Inputs<'_>, out: &mut Outbox<'_>) {
        if self.end.is_none() && k.is_multiple_of(self.period) {
            if let Some(l) = &self.live {
                l.inst.at_tick(k);
            }
            let r = self
                .set_inputs(st, inputs)
                .and_then(|()| self.get_outputs(st));
            if st == Stage::Advance && r.is_ok() {
                self.advance_set = k + 1;
            }
            if let Some(l) = &self.live {
                l.inst.calls_done();
            }
            if let Err(e) = r {
                self.fail(k, e);
            }
        }
        self.put(st, out);
    }
}

impl Block for FmuBlock {
    fn spec(&self) -> &BlockSpec {
        &self.spec
    }

    fn output(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
        self.phase(k, Stage::Output, inputs, out);
        if self.end.is_some() || self.last {
            Flow::Last
        } else {
            Flow::Continue
        }
    }

    fn hold(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) {
        self.phase(k, Stage::Advance, inputs, out);
    }

    /// Why this block ended the run, if an FMU call failed (named: instance, FMU, call, tick).
    fn failure(&self) -> Option<String> {
        if self.failed {
            self.end.clone()
        } else {
            None
        }
    }

    fn advance(&mut self, k: u64, inputs: &Inputs<'_>) {
        if self.end.is_some() {
            return;
        }
        if let Some(l) = &self.live {
            l.inst.at_tick(k);
        }
        let mut r = Ok(());
        // (The hold of this tick set them already when the block has advance-stage outputs.)
        if k.is_multiple_of(self.period) && self.advance_set != k + 1 {
            r = self.set_inputs(Stage::Advance, inputs);
        }
        if r.is_ok() && (k + 1).is_multiple_of(self.period) {
            let t0 = (k + 1 - self.period) as f64 * self.tick_s;
            let h = self.period as f64 * self.tick_s;
            if let Some(live) = &mut self.live {
                match live.inst.do_step(t0, h) {
                    Ok(StepEnd::Done) => {}
                    Ok(StepEnd::Terminate) => {
                        let msg = format!(
                            "FMU block {} ({}) asked to end the run after tick {k}",
                            self.spec.name,
                            self.path.display()
                        );
                        tracing::info!("{msg}");
                        self.end = Some(msg);
                    }
                    Err(e) => r = Err(e.to_string()),
                }
            }
        }
        if let Some(l) = &self.live {
            l.inst.calls_done();
        }
        if let Err(e) = r {
            self.fail(k, e);
        }
    }
}

impl Drop for FmuBlock {
    fn drop(&mut self) {
        if let Some(live) = &mut self.live {
            let _ = live.inst.terminate();
        }
    }
}
