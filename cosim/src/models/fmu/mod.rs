//! Co-simulation FMUs as blocks (docs/FMI.md): a scenario's `[blocks."NAME"]` entries take the
//! place of a block of its model's graph, or join it as new instances, whatever the model kind.
//!
//! Ports from the mapping: one input port per topic the FMU's inputs read, one output port per
//! topic its outputs write. An input port is read by the block's outputs of tick k (a Mealy
//! port, [`Stage::Output`]) when some FMU output on an output-stage port depends on one of its
//! variables directly (the model description's dependencies), else only by the advance; an
//! output port keeps the stage of the port it replaces (a new topic is an output-stage port).

pub mod archive;
pub mod description;
pub mod error;
pub mod export;

use crate::graph::{BlockSpec, Graph, GraphError, InPort, OutPort, Stage};
use crate::msg::{AnyMsg, MsgKind};
use crate::scenario::{FmuBlockSection, InputSource, Scenario};
use description::{Causality, Description, Variable};
use std::collections::BTreeMap;

/// The block type of an FMU instance (its node binary: `fmu-node`).
pub const KIND: &str = "fmu";

fn err(key: String, reason: impl Into<String>) -> GraphError {
    GraphError::Fmu {
        key,
        reason: reason.into(),
    }
}

/// A port name for the graph: the names an FMU's ports get are made once per process.
fn intern(s: &str) -> &'static str {
    static NAMES: std::sync::Mutex<Vec<&'static str>> = std::sync::Mutex::new(Vec::new());
    let mut v = match NAMES.lock() {
        Ok(v) => v,
        Err(p) => p.into_inner(),
    };
    if let Some(n) = v.iter().find(|n| **n == s) {
        return n;
    }
    let n: &'static str = Box::leak(s.to_string().into_boxed_str());
    v.push(n);
    n
}

/// An FMU variable as the mapping names it: `u` or `u[i]` (1-based, FMI 3.0 arrays).
#[derive(Debug, Clone, PartialEq)]
pub struct VarRef {
    /// Index in the model description's variables.
    pub var: usize,
    /// Element (0-based) of the variable's values.
    pub elem: usize,
    /// Number of elements of the variable.
    pub len: usize,
}

/// Resolves `name` (`u`, `u[2]`) in a model description; `want`: the causalities allowed.
fn resolve(
    d: &Description,
    name: &str,
    key: &str,
    want: &[Causality],
    structural: &dyn Fn(u32) -> Option<f64>,
) -> Result<VarRef, GraphError> {
    let (base, index) = match name.strip_suffix(']').and_then(|n| n.split_once('[')) {
        Some((b, i)) => {
            let i: usize =
                i.parse().ok().filter(|&i| i >= 1).ok_or_else(|| {
                    err(key.into(), format!("`{name}`: an element is [1], [2], …"))
                })?;
            (b, Some(i - 1))
        }
        None => (name, None),
    };
    let var = d
        .variables
        .iter()
        .position(|v| v.name == base)
        .ok_or_else(|| {
            err(
                key.into(),
                format!("the FMU has no variable `{base}` (model {})", d.model_name),
            )
        })?;
    let v = &d.variables[var];
    if !want.contains(&v.causality) {
        return Err(err(
            key.into(),
            format!(
                "`{base}` is a variable of causality {}, not {}",
                v.causality.name(),
                want.iter()
                    .map(|c| c.name())
                    .collect::<Vec<_>>()
                    .join(" or ")
            ),
        ));
    }
    let len = if v.dims.is_empty() {
        1
    } else {
        d.elements(v, structural)
    };
    let elem = match index {
        Some(_) if v.dims.is_empty() => {
            return Err(err(
                key.into(),
                format!("`{base}` is a scalar, not an array"),
            ))
        }
        Some(i) if i >= len => {
            return Err(err(
                key.into(),
                format!("`{name}`: `{base}` has {len} elements"),
            ))
        }
        Some(i) => i,
        None if len != 1 => {
            return Err(err(
                key.into(),
                format!("`{base}` is an array of {len} elements: name one, `{base}[1]`"),
            ))
        }
        None => 0,
    };
    Ok(VarRef { var, elem, len })
}

/// `TOPIC.FIELD` split at the last dot (topics have none).
fn topic_field(s: &str) -> Option<(&str, &str)> {
    s.rsplit_once('.')
        .filter(|(t, f)| !t.is_empty() && !f.is_empty())
}

/// The field index of `field` in messages of `kind` (an integer field — a run event's kind —
/// carries the variable's value as a whole number).
fn field_of(kind: MsgKind, topic: &str, field: &str, key: &str) -> Result<usize, GraphError> {
    let fields = AnyMsg::fields(kind);
    match fields.iter().position(|f| f.name == field) {
        Some(i) => Ok(i),
        None => Err(err(
            key.into(),
            format!(
                "{topic} ({}) has no field `{field}`; it has {}",
                kind.schema(),
                fields.iter().map(|f| f.name).collect::<Vec<_>>().join(", ")
            ),
        )),
    }
}

/// How an FMU instance's variables meet its ports: what [`FmuBlock`] runs by.
#[derive(Debug, Clone, PartialEq)]
pub struct Mapping {
    /// (input port, field of its message, FMU variable).
    pub inputs: Vec<(usize, usize, VarRef)>,
    /// (FMU variable, constant).
    pub constants: Vec<(VarRef, f64)>,
    /// (output port, field of its message, FMU variable).
    pub outputs: Vec<(usize, usize, VarRef)>,
    /// (variable index, values), structural parameters first.
    pub parameters: Vec<(usize, Vec<f64>)>,
}

/// The spec of FMU instance `name` and how its variables meet its ports; `old` is the block it
/// replaces, `producers` every other block's output ports by topic.
pub fn spec_of(
    name: &str,
    sec: &FmuBlockSection,
    d: &Description,
    old: Option<&BlockSpec>,
    producers: &BTreeMap<String, (MsgKind, bool)>,
) -> Result<(BlockSpec, Mapping), GraphError> {
    let key = |k: &str| format!("blocks.{name}.{k}");
    if sec.period_ticks == 0 {
        return Err(err(key("period_ticks"), "at least 1"));
    }
    // Parameters first: structural ones fix array sizes.
    let mut structural: BTreeMap<u32, f64> = BTreeMap::new();
    let mut parameters = Vec::new();
    for (p, value) in &sec.parameters {
        let k = key(&format!("parameters.{p}"));
        let var = d
            .variables
            .iter()
            .position(|v| v.name == *p)
            .ok_or_else(|| err(k.clone(), format!("the FMU has no variable `{p}`")))?;
        let v: &Variable = &d.variables[var];
        if !v.is_settable_parameter() {
            return Err(err(
                k,
                format!(
                    "`{p}` is not a settable parameter (causality {}, variability {}): only a \
                     parameter or structural parameter that is fixed or tunable is set",
                    v.causality.name(),
                    v.variability.name()
                ),
            ));
        }
        if matches!(v.ty, description::VarType::Other(_)) {
            return Err(err(
                k,
                format!("`{p}` is a {} variable", v.ty.name(d.version)),
            ));
        }
        let x = value.values();
        if v.causality == Causality::StructuralParameter {
            if let [one] = x[..] {
                structural.insert(v.vr, one);
            }
        }
        parameters.push((var, x));
    }
    let sizes = |vr: u32| structural.get(&vr).copied();
    for (var, x) in &parameters {
        let v = &d.variables[*var];
        let n = if v.dims.is_empty() {
            1
        } else {
            d.elements(v, &sizes)
        };
        if x.len() != n {
            return Err(err(
                key(&format!("parameters.{}", v.name)),
                format!("`{}` has {n} elements, {} given", v.name, x.len()),
            ));
        }
    }
    parameters.sort_by_key(|(v, _)| d.variables[*v].causality != Causality::StructuralParameter);

    let mut spec = BlockSpec::new(KIND, name);
    let mut mapping = Mapping {
        inputs: Vec::new(),
        constants: Vec::new(),
        outputs: Vec::new(),
        parameters,
    };
    // The ports of the replaced block that the mapping writes and reads keep its order (the
    // record's channels and a block's writes within a tick come in port order).
    let topic_of = |t: &str| topic_field(t).map_or(t, |(t, _)| t).to_string();
    if let Some(o) = old {
        for p in &o.outputs {
            if sec.outputs.values().any(|t| topic_of(t) == p.topic) {
                spec = spec.output(p.name, &p.topic, p.kind, p.stage, p.per_tick);
            }
        }
        for p in &o.inputs {
            let read = sec
                .inputs
                .values()
                .any(|s| matches!(s, InputSource::Field(f) if topic_of(f) == p.topic));
            if read
                && producers
                    .get(&p.topic)
                    .is_some_and(|(k, t)| *k == p.kind && *t)
            {
                spec = spec
                    .input(p.name, &p.topic, p.kind, Stage::Advance)
                    .every(sec.period_ticks);
                if let Some(q) = spec.inputs.last_mut() {
                    q.link = p.link;
                }
            }
        }
    }
    // Outputs: one port per topic.
    for (var, target) in &sec.outputs {
        let k = key(&format!("outputs.{var}"));
        let r = resolve(d, var, &k, &[Causality::Output], &sizes)?;
        if !d.variables[r.var].ty.is_float() {
            return Err(err(
                k,
                format!(
                    "`{var}` is a {} variable; a port carries Float64 or Float32",
                    d.variables[r.var].ty.name(d.version)
                ),
            ));
        }
        let replaced = |topic: &str| -> Option<&OutPort> {
            old.and_then(|o| o.outputs.iter().find(|p| p.topic == topic))
        };
        // `TOPIC.FIELD`, or a bare `TOPIC`: a topic of its own, carrying `value`.
        let bare = topic_field(target).is_none();
        let (t, f) = topic_field(target).unwrap_or((target.as_str(), "value"));
        let (topic, kind, field, stage, per_tick, port_name) = if let Some(p) = replaced(t) {
            if bare && p.kind != MsgKind::SignalMsg {
                return Err(err(
                    k,
                    format!("{t} is a topic of the graph: name its field, `{t}.FIELD`"),
                ));
            }
            (t.to_string(), p.kind, f, p.stage, p.per_tick, p.name)
        } else if producers.contains_key(t) {
            return Err(err(
                k,
                format!("{t} is published by another block (an FMU output writes a topic of the block it replaces, or a new one)"),
            ));
        } else if !bare {
            return Err(err(
                k,
                format!("{t} is no topic of the block this FMU replaces; a new topic is named without a field (`{t}`, carrying `value`)"),
            ));
        } else if !t.starts_with('/') {
            return Err(err(k, format!("`{t}`: a topic starts with `/`")));
        } else {
            (
                t.to_string(),
                MsgKind::SignalMsg,
                "value",
                Stage::Output,
                true,
                intern(t.trim_start_matches('/')),
            )
        };
        let field = field_of(kind, &topic, field, &k)?;
        let port = match spec.outputs.iter().position(|p| p.topic == topic) {
            Some(i) => i,
            None => {
                spec = spec.output(port_name, &topic, kind, stage, per_tick);
                spec.outputs.len() - 1
            }
        };
        if mapping
            .outputs
            .iter()
            .any(|(p, f, _)| *p == port && *f == field)
        {
            return Err(err(
                k,
                format!(
                    "{topic}.{} is written by two FMU outputs",
                    AnyMsg::fields(kind)[field].name
                ),
            ));
        }
        mapping.outputs.push((port, field, r));
    }
    // Inputs: one port per topic, Mealy if an output-stage output depends on it.
    for (var, src) in &sec.inputs {
        let k = key(&format!("inputs.{var}"));
        let r = resolve(d, var, &k, &[Causality::Input], &sizes)?;
        let v = &d.variables[r.var];
        match src {
            InputSource::Constant(c) => {
                if matches!(v.ty, description::VarType::Other(_)) {
                    return Err(err(
                        k,
                        format!("`{var}` is a {} variable", v.ty.name(d.version)),
                    ));
                }
                mapping.constants.push((r, *c));
            }
            InputSource::Field(s) => {
                if !v.ty.is_float() {
                    return Err(err(
                        k,
                        format!("`{var}` is a {} variable; a port carries Float64 or Float32 (a constant may set it)", v.ty.name(d.version)),
                    ));
                }
                let (topic, field) = topic_field(s).ok_or_else(|| {
                    err(k.clone(), format!("`{s}`: an input reads TOPIC.FIELD (`/plant/sensor.gap_m`) or is a number"))
                })?;
                let (kind, per_tick) = match producers.get(topic) {
                    Some(p) => *p,
                    None if spec.outputs.iter().any(|p| p.topic == topic) => {
                        return Err(err(k, format!("{topic} is this FMU's own output")))
                    }
                    None => return Err(err(k, format!("no block publishes {topic}"))),
                };
                if !per_tick {
                    return Err(err(k, format!("{topic} has no sample every tick")));
                }
                let field = field_of(kind, topic, field, &k)?;
                let mealy = mapping.outputs.iter().any(|(p, _, o)| {
                    spec.outputs[*p].stage == Stage::Output
                        && d.depends(d.variables[o.var].vr, v.vr)
                });
                let port = match spec.inputs.iter().position(|p| p.topic == topic) {
                    Some(i) => {
                        if mealy {
                            spec.inputs[i].stage = Stage::Output;
                        }
                        i
                    }
                    None => {
                        let old_port: Option<&InPort> =
                            old.and_then(|o| o.inputs.iter().find(|p| p.topic == topic));
                        let name = old_port
                            .map_or_else(|| intern(topic.trim_start_matches('/')), |p| p.name);
                        let stage = if mealy { Stage::Output } else { Stage::Advance };
                        spec = spec.input(name, topic, kind, stage).every(sec.period_ticks);
                        if let (Some(o), Some(p)) = (old_port, spec.inputs.last_mut()) {
                            p.link = o.link;
                        }
                        spec.inputs.len() - 1
                    }
                };
                mapping.inputs.push((port, field, r));
            }
        }
    }
    if spec.outputs.is_empty() {
        return Err(err(
            key("outputs"),
            "an FMU block writes at least one output",
        ));
    }
    Ok((spec, mapping))
}

/// The graph with the scenario's FMU blocks in it (unchanged when it has none): each entry
/// named like a block of `g` takes its place, any other joins; the links' latency and
/// `[processes]` groups applied again over the result.
pub fn splice(g: Graph, s: &Scenario) -> Result<Graph, GraphError> {
    if s.blocks.is_empty() {
        return Ok(g);
    }
    let mut blocks = g.blocks;
    let mut specs = Vec::new();
    for (name, sec) in &s.blocks {
        let d = describe(name, sec)?;
        let at = blocks.iter().position(|b| b.name == *name);
        let producers: BTreeMap<String, (MsgKind, bool)> = blocks
            .iter()
            .filter(|b| b.name != *name)
            .flat_map(|b| {
                b.outputs
                    .iter()
                    .map(|p| (p.topic.clone(), (p.kind, p.per_tick)))
            })
            .collect();
        let (spec, _) = spec_of(name, sec, &d, at.map(|i| &blocks[i]), &producers)?;
        specs.push((at, spec));
    }
    for (at, spec) in specs {
        match at {
            Some(i) => blocks[i] = spec,
            None => blocks.push(spec),
        }
    }
    let mut g = Graph::new(blocks)?;
    g.link_entries(s)?;
    g.group_processes(s)?;
    Ok(g)
}

/// The scenario's `[blocks]` entries that take the place of a block of its model's own graph
/// (not those that add an instance): what a linear analysis of the model would not see.
pub fn replacing(s: &Scenario) -> Vec<String> {
    let Ok(g) = super::of(s).and_then(|k| k.graph(s)) else {
        return Vec::new();
    };
    s.blocks
        .keys()
        .filter(|n| g.block(n).is_some())
        .cloned()
        .collect()
}

/// The model description of entry `name` (read from the archive, not unpacked), its errors
/// named by the entry's `fmu` key.
pub fn describe(name: &str, sec: &FmuBlockSection) -> Result<Description, GraphError> {
    archive::inspect(&sec.fmu).map_err(|e| {
        err(
            format!("blocks.{name}.fmu"),
            format!("{}: {e}", sec.fmu.display()),
        )
    })
}

/// What makes the block of an FMU instance's spec: the FMU's library loaded and called
/// (`emslev_fmu::register` installs it; cosim itself calls no foreign code).
pub type Factory = fn(&BlockSpec, &Scenario) -> Box<dyn crate::block::Block>;

static FACTORY: std::sync::OnceLock<Factory> = std::sync::OnceLock::new();

/// Installs the factory of FMU blocks for this process (once; later calls are ignored). Every
/// emslev binary that runs blocks calls `emslev_fmu::register()` at its start.
pub fn register(f: Factory) {
    let _ = FACTORY.set(f);
}

/// The block of an FMU instance's spec, or `None` for another block type. Without a
/// registered factory ([`register`]), a block that ends the run at tick 0 saying so.
pub fn block(spec: &BlockSpec, s: &Scenario) -> Option<Box<dyn crate::block::Block>> {
    if spec.kind != KIND {
        return None;
    }
    Some(match FACTORY.get() {
        Some(make) => make(spec, s),
        None => Box::new(Unsupported(spec.clone())),
    })
}

/// An FMU block in a process that cannot load FMUs: it ends the run at tick 0, named.
struct Unsupported(BlockSpec);

impl Unsupported {
    fn why(&self) -> String {
        format!(
            "FMU block {}: this program was built without FMU support (emslev_fmu::register \
             was not called at its start)",
            self.0.name
        )
    }
}

impl crate::block::Block for Unsupported {
    fn spec(&self) -> &BlockSpec {
        &self.0
    }
    fn output(
        &mut self,
        _k: u64,
        _inputs: &crate::block::Inputs<'_>,
        _out: &mut crate::block::Outbox<'_>,
    ) -> crate::block::Flow {
        crate::block::Flow::Last
    }
    fn advance(&mut self, _k: u64, _inputs: &crate::block::Inputs<'_>) {}
    fn failure(&self) -> Option<String> {
        Some(self.why())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A program that never registered the FMU factory (`emslev_fmu::register`) runs an FMU
    /// block as one that ends the run at tick 0 and says why — not as a silent default.
    #[test]
    fn an_fmu_block_without_the_factory_ends_the_run_saying_why() {
        let spec = BlockSpec::new(KIND, "controller");
        let s = Scenario::default();
        let mut b = block(&spec, &s).expect("an FMU block");
        let (flow, _) = crate::block::output_of(&mut b, 0, &[]);
        assert_eq!(flow, crate::block::Flow::Last);
        let why = b.failure().expect("a failure");
        assert!(
            why.contains("controller") && why.contains("emslev_fmu::register"),
            "{why}"
        );
        assert!(block(&BlockSpec::new("plant", "plant"), &s).is_none());
    }
}
