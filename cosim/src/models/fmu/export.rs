//! A block of a scenario's graph as a co-simulation FMU (`emslev export fmu`, docs/FMI.md):
//! its interface — variables from the block's ports and message declarations, parameters from
//! the scenario keys its model kind says it reads — the model description written from it,
//! and [`Exported`], the block stepped tick by tick over each communication step. All safe
//! code; `emslev-fmu` puts the FMI C functions around it and is the shared library inside the
//! archive.
//!
//! **Variables.** `time` (value reference 0, independent); one input per field of each input
//! port (`TOPIC.FIELD`, e.g. `/controller/voltage.voltage_v`, the field's unit); one output per
//! field of each output port; one parameter per number of the scenario sections the block
//! reads (`magnet.turns`, start: the scenario's value; `sim.tick_s` is the FMU's fixed
//! internal step and `sim.duration_s` follows the master's stop time). All Float64 (FMI 2.0:
//! Real); integer fields and keys are whole numbers in them.
//!
//! **A communication point t_k.** The block's outputs of tick k are computed at the first read
//! of an output after the point is reached: an output-stage port's by [`Block::output`] from
//! the inputs set so far, an advance-stage port's by [`Block::hold`] after it (the dependencies
//! say so: an output-stage output depends on the output-stage inputs only, an advance-stage
//! one on every input). Inputs set after a read reach the step (the advance), not the outputs
//! already read: a block computes a tick's outputs once. `doStep(t_k, n·h)` then runs ticks
//! k … k+n−1 (outputs, hold, advance each, the inputs held). A port that is not written every
//! tick (the run events) reads 0 at a point where the block wrote nothing on it.

use super::description::Version;
use crate::block::{Block, Flow, Inputs, Outbox, Written};
use crate::graph::{BlockSpec, Graph, Stage};
use crate::msg::{AnyMsg, Stamped, Value};
use crate::scenario::Scenario;
use std::fmt::Write as _;
use std::path::Path;

/// The scenario inside an exported FMU (`resources/`), as emslev resolved it.
pub const SCENARIO_FILE: &str = "scenario.toml";
/// The name of the exported block inside an exported FMU (`resources/`).
pub const BLOCK_FILE: &str = "block.txt";

/// What an exported variable is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Role {
    /// The independent variable `time` [s].
    Time,
    /// Field `field` of input port `port`.
    Input {
        /// Input port.
        port: usize,
        /// Field after the header.
        field: usize,
    },
    /// Field `field` of output port `port`.
    Output {
        /// Output port.
        port: usize,
        /// Field after the header.
        field: usize,
        /// The port's stage (what the output depends on).
        stage: Stage,
        /// The port is written every tick (else: 0 where nothing was written).
        per_tick: bool,
    },
    /// A number of the scenario; its key (`magnet.turns`) is the variable's name.
    Parameter {
        /// Written as an integer in the scenario.
        integer: bool,
    },
}

/// One variable of an exported block.
#[derive(Debug, Clone, PartialEq)]
pub struct Var {
    /// Name (`/plant/sensor.gap_m`, `magnet.turns`, `time`).
    pub name: String,
    /// Value reference (its index in [`Interface::vars`]).
    pub vr: u32,
    /// What it is.
    pub role: Role,
    /// Unit (`m`, `V`, …; empty: none).
    pub unit: &'static str,
    /// Start value (inputs, parameters).
    pub start: f64,
    /// What it is, in words.
    pub description: String,
}

/// The interface of one block of a scenario's graph, exported.
#[derive(Debug, Clone)]
pub struct Interface {
    /// The block's instance name.
    pub block: String,
    /// Its block type.
    pub kind: String,
    /// The scenario's `model.kind`.
    pub model: String,
    /// The tick [s]: the FMU's fixed internal step.
    pub tick_s: f64,
    /// The scenario's last tick.
    pub last_tick: u64,
    /// Every variable, by value reference.
    pub vars: Vec<Var>,
    /// The block's spec in the scenario's graph (its ports' stages give the dependencies).
    pub spec: BlockSpec,
}

/// The unit of a scenario key, from its suffix (emslev's keys end in their unit).
fn key_unit(key: &str) -> &'static str {
    const SUFFIXES: &[(&str, &str)] = &[
        ("_n_per_m", "N/m"),
        ("_n_s_per_m", "N.s/m"),
        ("_kg_m2", "kg.m2"),
        ("_m_s2", "m/s2"),
        ("_m_s", "m/s"),
        ("_rad_s", "rad/s"),
        ("_m2", "m2"),
        ("_kg", "kg"),
        ("_ohm", "Ohm"),
        ("_hz", "Hz"),
        ("_rad", "rad"),
        ("_m", "m"),
        ("_s", "s"),
        ("_n", "N"),
        ("_v", "V"),
        ("_a", "A"),
        ("_h", "H"),
    ];
    SUFFIXES
        .iter()
        .find(|(s, _)| key.ends_with(s))
        .map_or("", |(_, u)| u)
}

/// A field's unit as FMI names it (empty: a count or code, no unit).
fn field_unit(u: &'static str) -> &'static str {
    match u {
        "1" | "FMU" => "",
        "m/s²" => "m/s2",
        "rad/s²" => "rad/s2",
        u => u,
    }
}

/// The SI base-unit exponents of the units emslev's variables carry (kg, m, s, A, rad) and
/// their names, for `<UnitDefinitions>`.
fn base_units(u: &str) -> Option<&'static [(&'static str, i32)]> {
    Some(match u {
        "m" => &[("m", 1)],
        "m/s" => &[("m", 1), ("s", -1)],
        "m/s2" => &[("m", 1), ("s", -2)],
        "s" => &[("s", 1)],
        "kg" => &[("kg", 1)],
        "kg.m2" => &[("kg", 1), ("m", 2)],
        "m2" => &[("m", 2)],
        "N" => &[("kg", 1), ("m", 1), ("s", -2)],
        "N/m" => &[("kg", 1), ("s", -2)],
        "N.s/m" => &[("kg", 1), ("s", -1)],
        "A" => &[("A", 1)],
        "V" => &[("kg", 1), ("m", 2), ("s", -3), ("A", -1)],
        "Ohm" => &[("kg", 1), ("m", 2), ("s", -3), ("A", -2)],
        "H" => &[("kg", 1), ("m", 2), ("s", -2), ("A", -2)],
        "Hz" => &[("s", -1)],
        "rad" => &[("rad", 1)],
        "rad/s" => &[("rad", 1), ("s", -1)],
        "rad/s2" => &[("rad", 1), ("s", -2)],
        _ => return None,
    })
}

/// Every number under `t` (tables walked, arrays and strings left out), with its dotted key.
fn numbers(prefix: &str, t: &toml::Table, out: &mut Vec<(String, f64, bool)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Float(x) => out.push((key, *x, false)),
            toml::Value::Integer(n) => out.push((key, *n as f64, true)),
            toml::Value::Table(t) => numbers(&key, t, out),
            _ => {}
        }
    }
}

/// Keys that are not parameters of an exported block: the tick is the FMU's fixed step, the
/// duration the master's stop time, the latency the master's links.
fn not_a_parameter(key: &str) -> bool {
    key == "sim.tick_s" || key == "sim.duration_s" || key.starts_with("latency.")
}

impl Interface {
    /// The interface of block `name` of scenario `s`'s graph. Refused: a block that is not in
    /// the graph (the names listed), an FMU block, a scenario with `[blocks]`.
    pub fn of(s: &Scenario, name: &str) -> Result<Self, String> {
        if !s.blocks.is_empty() {
            return Err(format!(
                "the scenario has [blocks] entries ({}): export a block of the model itself, \
                 from a scenario without them",
                s.blocks.keys().cloned().collect::<Vec<_>>().join(", ")
            ));
        }
        let g = Graph::of(s).map_err(|e| e.to_string())?;
        let Some(b) = g.block(name) else {
            let names: Vec<&str> = g.blocks.iter().map(|b| b.name.as_str()).collect();
            return Err(format!(
                "no block `{name}` in this scenario's graph (its blocks: {})",
                names.join(", ")
            ));
        };
        let spec = &g.blocks[b];
        let kind = super::super::of(s).map_err(|e| e.to_string())?;
        let mut vars = vec![Var {
            name: "time".into(),
            vr: 0,
            role: Role::Time,
            unit: "s",
            start: 0.0,
            description: "Simulation time".into(),
        }];
        let mut push = |name: String, role: Role, unit: &'static str, start: f64, d: String| {
            let vr = vars.len() as u32;
            vars.push(Var {
                name,
                vr,
                role,
                unit,
                start,
                description: d,
            });
        };
        for (port, p) in spec.inputs.iter().enumerate() {
            for (field, f) in AnyMsg::fields(p.kind).iter().enumerate() {
                push(
                    format!("{}.{}", p.topic, f.name),
                    Role::Input { port, field },
                    field_unit(f.unit),
                    0.0,
                    format!("input `{}` ({:?}), field {}", p.name, p.kind, f.name),
                );
            }
        }
        for (port, p) in spec.outputs.iter().enumerate() {
            for (field, f) in AnyMsg::fields(p.kind).iter().enumerate() {
                push(
                    format!("{}.{}", p.topic, f.name),
                    Role::Output {
                        port,
                        field,
                        stage: p.stage,
                        per_tick: p.per_tick,
                    },
                    field_unit(f.unit),
                    0.0,
                    format!("output `{}` ({:?}), field {}", p.name, p.kind, f.name),
                );
            }
        }
        let table = toml::Table::try_from(&s.physics).map_err(|e| e.to_string())?;
        let sections = kind.reads(spec);
        let mut nums = Vec::new();
        for (sec, v) in &table {
            let read = sections.is_none_or(|l| l.contains(&sec.as_str()));
            if let (true, toml::Value::Table(t)) = (read, v) {
                numbers(sec, t, &mut nums);
            }
        }
        for (key, x, integer) in nums {
            if !not_a_parameter(&key) {
                let unit = key_unit(&key);
                push(
                    key,
                    Role::Parameter { integer },
                    unit,
                    x,
                    "scenario key".into(),
                );
            }
        }
        Ok(Self {
            block: spec.name.clone(),
            kind: spec.kind.clone(),
            model: s.model.kind.name().to_string(),
            tick_s: s.sim.tick_s,
            last_tick: s.ticks(),
            vars,
            spec: spec.clone(),
        })
    }

    /// The instantiation token (FMI 2.0: the GUID) of the FMU of this interface exported from
    /// scenario text `text`: a hash of both, in GUID form, so that a model description and
    /// resources that do not belong together are refused at instantiation.
    pub fn token(&self, text: &str) -> String {
        // FNV-1a, 128 bits as two 64-bit lanes with different offsets.
        let mut a: u64 = 0xcbf2_9ce4_8422_2325;
        let mut b: u64 = 0x6c62_272e_07bb_0142;
        for byte in text
            .bytes()
            .chain([0])
            .chain(self.block.bytes())
            .chain(self.vars.iter().flat_map(|v| v.name.bytes().chain([0])))
        {
            a = (a ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3);
            b = (b ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3);
        }
        format!(
            "{{{:08x}-{:04x}-{:04x}-{:04x}-{:012x}}}",
            a >> 32,
            (a >> 16) & 0xffff,
            a & 0xffff,
            b >> 48,
            b & 0xffff_ffff_ffff
        )
    }

    /// The value references an output depends on directly: an output-stage port's on the
    /// output-stage inputs, an advance-stage port's on every input.
    pub fn dependencies(&self, stage: Stage) -> Vec<u32> {
        self.vars
            .iter()
            .filter(|v| match v.role {
                Role::Input { port, .. } => {
                    stage == Stage::Advance || self.spec.inputs[port].stage == Stage::Output
                }
                _ => false,
            })
            .map(|v| v.vr)
            .collect()
    }

    /// The model description of this interface (FMI `version`), its binary named
    /// `model_identifier`.
    pub fn model_description(
        &self,
        version: Version,
        model_identifier: &str,
        token: &str,
    ) -> String {
        let mut x = Xml::default();
        x.raw("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
        let description = format!(
            "emslev block `{}` ({} of the {} model), stepped at its tick of {} s",
            self.block, self.kind, self.model, self.tick_s
        );
        let tool = format!("emslev {}", env!("CARGO_PKG_VERSION"));
        let name = format!("emslev {}", self.block);
        let step = fmt_f64(self.tick_s);
        let stop = fmt_f64(self.last_tick as f64 * self.tick_s);
        let mut units: Vec<&str> = self.vars.iter().map(|v| v.unit).collect();
        units.retain(|u| base_units(u).is_some());
        units.sort_unstable();
        units.dedup();
        let v3 = version == Version::Fmi3;
        let head: Vec<(&str, &str)> = if v3 {
            vec![
                ("fmiVersion", "3.0"),
                ("modelName", &name),
                ("description", &description),
                ("generationTool", &tool),
                ("instantiationToken", token),
                ("variableNamingConvention", "flat"),
            ]
        } else {
            vec![
                ("fmiVersion", "2.0"),
                ("modelName", &name),
                ("description", &description),
                ("generationTool", &tool),
                ("guid", token),
                ("variableNamingConvention", "flat"),
                ("numberOfEventIndicators", "0"),
            ]
        };
        x.open("fmiModelDescription", &head);
        if v3 {
            x.empty(
                "CoSimulation",
                &[
                    ("modelIdentifier", model_identifier),
                    ("canHandleVariableCommunicationStepSize", "true"),
                    ("fixedInternalStepSize", &step),
                    ("canGetAndSetFMUState", "false"),
                    ("canSerializeFMUState", "false"),
                    ("providesIntermediateUpdate", "false"),
                    ("hasEventMode", "false"),
                ],
            );
        } else {
            x.empty(
                "CoSimulation",
                &[
                    ("modelIdentifier", model_identifier),
                    ("canHandleVariableCommunicationStepSize", "true"),
                    ("canGetAndSetFMUstate", "false"),
                    ("canSerializeFMUstate", "false"),
                    ("canNotUseMemoryManagementFunctions", "true"),
                ],
            );
        }
        x.open("UnitDefinitions", &[]);
        for u in units {
            x.open("Unit", &[("name", u)]);
            let exps: Vec<(&str, String)> = base_units(u)
                .unwrap_or(&[])
                .iter()
                .map(|(b, e)| (*b, e.to_string()))
                .collect();
            let attrs: Vec<(&str, &str)> = exps.iter().map(|(b, e)| (*b, e.as_str())).collect();
            x.empty("BaseUnit", &attrs);
            x.close("Unit");
        }
        x.close("UnitDefinitions");
        x.empty(
            "DefaultExperiment",
            &[("startTime", "0"), ("stopTime", &stop), ("stepSize", &step)],
        );
        x.open("ModelVariables", &[]);
        for v in &self.vars {
            let vr = v.vr.to_string();
            let start = fmt_f64(v.start);
            let (causality, variability) = match &v.role {
                Role::Time => ("independent", "continuous"),
                Role::Input { .. } => ("input", "continuous"),
                Role::Output { per_tick: true, .. } => ("output", "continuous"),
                Role::Output { .. } => ("output", "discrete"),
                Role::Parameter { .. } => ("parameter", "fixed"),
            };
            let mut a = vec![
                ("name", v.name.as_str()),
                ("valueReference", vr.as_str()),
                ("description", v.description.as_str()),
                ("causality", causality),
                ("variability", variability),
            ];
            let has_start = matches!(v.role, Role::Input { .. } | Role::Parameter { .. });
            let mut ty: Vec<(&str, &str)> = Vec::new();
            if !v.unit.is_empty() && base_units(v.unit).is_some() {
                ty.push(("unit", v.unit));
            }
            if has_start {
                ty.push(("start", &start));
            }
            if v3 {
                a.extend(ty);
                x.empty("Float64", &a);
            } else {
                if matches!(v.role, Role::Parameter { .. }) {
                    a.push(("initial", "exact"));
                }
                x.open("ScalarVariable", &a);
                x.empty("Real", &ty);
                x.close("ScalarVariable");
            }
        }
        x.close("ModelVariables");
        x.open("ModelStructure", &[]);
        let outputs: Vec<(&Var, Stage)> = self
            .vars
            .iter()
            .filter_map(|v| match v.role {
                Role::Output { stage, .. } => Some((v, stage)),
                _ => None,
            })
            .collect();
        // FMI 2.0 names variables by their 1-based position in ModelVariables.
        let index = |vr: u32| (vr + 1).to_string();
        if !v3 {
            x.open("Outputs", &[]);
        }
        for (v, stage) in &outputs {
            let deps = self.dependencies(*stage);
            let list: Vec<String> = deps
                .iter()
                .map(|d| if v3 { d.to_string() } else { index(*d) })
                .collect();
            let list = list.join(" ");
            let at = if v3 { v.vr.to_string() } else { index(v.vr) };
            let kinds = vec!["dependent"; deps.len()].join(" ");
            let mut a = vec![
                (if v3 { "valueReference" } else { "index" }, at.as_str()),
                ("dependencies", list.as_str()),
            ];
            if !deps.is_empty() {
                a.push(("dependenciesKind", kinds.as_str()));
            }
            x.empty(if v3 { "Output" } else { "Unknown" }, &a);
        }
        if !v3 {
            x.close("Outputs");
            x.open("InitialUnknowns", &[]);
        }
        for (v, _) in &outputs {
            let at = if v3 { v.vr.to_string() } else { index(v.vr) };
            x.empty(
                if v3 { "InitialUnknown" } else { "Unknown" },
                &[(if v3 { "valueReference" } else { "index" }, at.as_str())],
            );
        }
        if !v3 {
            x.close("InitialUnknowns");
        }
        x.close("ModelStructure");
        x.close("fmiModelDescription");
        x.out
    }
}

/// The scenario entry that runs the FMU at `fmu` (as the entry will name it) as block `block`
/// when emslev exported it: every input and output variable mapped to the channel field it is
/// named after (`"/plant/sensor.gap_m" = "/plant/sensor.gap_m"`). `description`: its model
/// description. TOML text, `[blocks."BLOCK"]` and its keys.
pub fn entry_by_name(
    block: &str,
    fmu: &str,
    description: &super::description::Description,
) -> String {
    use super::description::Causality;
    let by_name = |c: Causality| -> toml::Table {
        description
            .variables
            .iter()
            .filter(|v| v.causality == c)
            .map(|v| (v.name.clone(), toml::Value::String(v.name.clone())))
            .collect()
    };
    let mut e = toml::Table::new();
    e.insert("fmu".into(), fmu.into());
    e.insert("inputs".into(), by_name(Causality::Input).into());
    e.insert("outputs".into(), by_name(Causality::Output).into());
    let mut blocks = toml::Table::new();
    blocks.insert(block.into(), e.into());
    let mut doc = toml::Table::new();
    doc.insert("blocks".into(), blocks.into());
    toml::to_string(&doc).unwrap_or_default()
}

/// A number as the model description writes it: the shortest text that reads back the same.
fn fmt_f64(x: f64) -> String {
    format!("{x:?}")
}

/// A small XML writer: elements with escaped attributes, two spaces of indent per level.
#[derive(Default)]
struct Xml {
    out: String,
    depth: usize,
}

impl Xml {
    fn raw(&mut self, s: &str) {
        self.out.push_str(s);
    }

    fn start(&mut self, name: &str, attrs: &[(&str, &str)]) {
        for _ in 0..self.depth {
            self.out.push_str("  ");
        }
        self.out.push('<');
        self.out.push_str(name);
        for (k, v) in attrs {
            let _ = write!(self.out, " {k}=\"");
            for c in v.chars() {
                match c {
                    '&' => self.out.push_str("&amp;"),
                    '<' => self.out.push_str("&lt;"),
                    '>' => self.out.push_str("&gt;"),
                    '"' => self.out.push_str("&quot;"),
                    c => self.out.push(c),
                }
            }
            self.out.push('"');
        }
    }

    fn open(&mut self, name: &str, attrs: &[(&str, &str)]) {
        self.start(name, attrs);
        self.out.push_str(">\n");
        self.depth += 1;
    }

    fn empty(&mut self, name: &str, attrs: &[(&str, &str)]) {
        self.start(name, attrs);
        self.out.push_str("/>\n");
    }

    fn close(&mut self, name: &str) {
        self.depth = self.depth.saturating_sub(1);
        for _ in 0..self.depth {
            self.out.push_str("  ");
        }
        let _ = writeln!(self.out, "</{name}>");
    }
}

/// Where an exported instance is in the FMI state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Instantiated,
    Initialization,
    Step,
    Terminated,
}

/// The block running: its ports' slots and what of tick k is computed.
struct Running {
    block: Box<dyn Block>,
    spec: BlockSpec,
    ins: Vec<AnyMsg>,
    outs: Vec<AnyMsg>,
    w: Written,
    has_hold: bool,
    tick_ns: u64,
    last_tick: u64,
    /// The tick of the current communication point.
    k: u64,
    out_done: bool,
    hold_done: bool,
    /// The block ended the run at tick k (its outputs of tick k are its last).
    ended: bool,
    /// Per output port: written at this point (a port not written every tick reads 0 else).
    written: Vec<bool>,
    /// The output ports not written every tick (the only ones `written` is kept for).
    sparse: Vec<usize>,
}

impl Running {
    fn begin(&mut self) {
        let k = self.k;
        self.w
            .begin(k, k.saturating_mul(self.tick_ns), k >= self.last_tick);
        for m in &mut self.ins {
            m.header_mut().tick = k;
            m.header_mut().time_ns = k.saturating_mul(self.tick_ns);
        }
    }

    fn note_written(&mut self) {
        if self.sparse.is_empty() {
            return;
        }
        for (p, _) in self.w.iter(&self.outs) {
            if let Some(x) = self.written.get_mut(p) {
                *x = true;
            }
        }
    }

    #[inline]
    fn output(&mut self) {
        if !self.out_done {
            self.compute_output();
        }
    }

    fn compute_output(&mut self) {
        for &p in &self.sparse {
            self.written[p] = false;
            self.outs[p] = AnyMsg::default_of(self.spec.outputs[p].kind);
        }
        self.begin();
        let flow = self.block.output(
            self.k,
            &Inputs::of(&self.ins),
            &mut Outbox::new(&mut self.outs, &mut self.w),
        );
        self.note_written();
        self.ended |= flow == Flow::Last;
        self.out_done = true;
    }

    #[inline]
    fn hold(&mut self) {
        if !self.hold_done {
            self.compute_hold();
        }
    }

    fn compute_hold(&mut self) {
        self.output();
        if self.has_hold {
            self.begin();
            self.block.hold(
                self.k,
                &Inputs::of(&self.ins),
                &mut Outbox::new(&mut self.outs, &mut self.w),
            );
            self.note_written();
        }
        self.hold_done = true;
    }

    /// One tick: the rest of tick k's outputs, the advance, on to k + 1. False: the run ended
    /// at tick k.
    fn tick(&mut self) -> bool {
        self.hold();
        if self.ended {
            return false;
        }
        self.block.advance(self.k, &Inputs::of(&self.ins));
        self.k += 1;
        self.out_done = false;
        self.hold_done = false;
        true
    }
}

/// How a `doStep` ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stepped {
    /// At the next communication point.
    Done,
    /// The block ended the run (a run event: rail contact, the planned end …) at the tick
    /// the FMU is now at; the master should terminate.
    Terminate,
}

/// An exported block's instance: the interface, the values set, the block once initialised.
pub struct Exported {
    /// The interface (variables by value reference).
    pub iface: Interface,
    text: String,
    values: Vec<f64>,
    stop: Option<f64>,
    mode: Mode,
    run: Option<Running>,
    /// Set since the block was built (in initialisation it is built again).
    dirty: bool,
}

impl std::fmt::Debug for Exported {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Exported")
            .field("block", &self.iface.block)
            .field("mode", &self.mode)
            .finish()
    }
}

impl Exported {
    /// The instance of the FMU whose resources are in `resources` (the scenario and the
    /// block's name `emslev export fmu` put there), checked against `token` when given.
    pub fn open(resources: &Path, token: Option<&str>) -> Result<Self, String> {
        let read = |f: &str| {
            emslev_sys::read::read_text(&resources.join(f), emslev_sys::Kind::SCENARIO)
                .map_err(|e| format!("resources/{f}: {e}"))
        };
        let text = read(SCENARIO_FILE)?;
        let block = read(BLOCK_FILE)?.trim().to_string();
        let s = Scenario::from_toml_str(&text, "resources/scenario.toml", &[])
            .map_err(|e| e.to_string())?;
        let iface = Interface::of(&s, &block)?;
        if let Some(t) = token {
            let ours = iface.token(&text);
            if t != ours {
                return Err(format!(
                    "instantiation token {t} is not this FMU's ({ours}): the model description \
                     and the resources do not belong together"
                ));
            }
        }
        Ok(Self {
            values: iface.vars.iter().map(|v| v.start).collect(),
            iface,
            text,
            stop: None,
            mode: Mode::Instantiated,
            run: None,
            dirty: true,
        })
    }

    /// Back to the state after instantiation (the values set are forgotten).
    pub fn reset(&mut self) {
        self.values = self.iface.vars.iter().map(|v| v.start).collect();
        self.stop = None;
        self.mode = Mode::Instantiated;
        self.run = None;
        self.dirty = true;
    }

    fn var(&self, vr: u32) -> Result<&Var, String> {
        self.iface
            .vars
            .get(vr as usize)
            .ok_or_else(|| format!("no variable with value reference {vr}"))
    }

    /// The scenario with the parameters set, and the block built from it.
    fn build(&self) -> Result<Running, String> {
        let mut set = Vec::new();
        for (v, x) in self.iface.vars.iter().zip(&self.values) {
            if let Role::Parameter { integer } = v.role {
                let key = &v.name;
                if x.to_bits() == v.start.to_bits() {
                    continue;
                }
                if integer {
                    if x.fract() != 0.0 || !x.is_finite() {
                        return Err(format!("{key} = {x}: a whole number"));
                    }
                    set.push(format!("{key}={}", *x as i64));
                } else {
                    set.push(format!("{key}={x:?}"));
                }
            }
        }
        if let Some(stop) = self.stop {
            set.push(format!("sim.duration_s={stop:?}"));
        }
        let s = Scenario::from_toml_str(&self.text, "resources/scenario.toml", &set)
            .map_err(|e| e.to_string())?;
        let g = Graph::of(&s).map_err(|e| e.to_string())?;
        let spec = g
            .block(&self.iface.block)
            .map(|b| g.blocks[b].clone())
            .ok_or_else(|| format!("no block `{}` in the graph", self.iface.block))?;
        let block = super::super::block(&spec, &s)
            .ok_or_else(|| format!("no block of type `{}`", spec.kind))?;
        let mut ins: Vec<AnyMsg> = spec
            .inputs
            .iter()
            .map(|p| AnyMsg::default_of(p.kind))
            .collect();
        for (v, x) in self.iface.vars.iter().zip(&self.values) {
            if let Role::Input { port, field } = v.role {
                ins[port].set_value(field, *x);
            }
        }
        let outs = spec
            .outputs
            .iter()
            .map(|p| AnyMsg::default_of(p.kind))
            .collect();
        let per_tick: Vec<bool> = spec.outputs.iter().map(|p| p.per_tick).collect();
        Ok(Running {
            block,
            has_hold: spec.outputs.iter().any(|p| p.stage == Stage::Advance),
            written: vec![false; spec.outputs.len()],
            sparse: (0..spec.outputs.len())
                .filter(|&p| !spec.outputs[p].per_tick)
                .collect(),
            spec,
            ins,
            outs,
            w: Written::new(per_tick),
            tick_ns: s.tick_ns(),
            last_tick: s.ticks(),
            k: 0,
            out_done: false,
            hold_done: false,
            ended: false,
        })
    }

    /// Sets variable `vr`: an input (any time), a parameter (before initialisation ends).
    pub fn set(&mut self, vr: u32, x: f64) -> Result<(), String> {
        let v = self.var(vr)?;
        match v.role {
            Role::Input { port, field } => {
                self.values[vr as usize] = x;
                match (&mut self.run, self.mode) {
                    (Some(r), Mode::Step) => r.ins[port].set_value(field, x),
                    _ => self.dirty = true,
                }
                Ok(())
            }
            Role::Parameter { .. } => {
                let key = &v.name;
                if self.mode == Mode::Step || self.mode == Mode::Terminated {
                    return Err(format!(
                        "{key} is a fixed parameter: set it before initialisation ends"
                    ));
                }
                if !x.is_finite() {
                    return Err(format!("{key} = {x}: not a finite number"));
                }
                self.values[vr as usize] = x;
                self.dirty = true;
                Ok(())
            }
            Role::Time | Role::Output { .. } => Err(format!(
                "{} is {}: it cannot be set",
                v.name,
                if v.role == Role::Time {
                    "the time"
                } else {
                    "an output"
                }
            )),
        }
    }

    /// Reads variable `vr` (an output of the current communication point is computed at its
    /// first read: the module documentation, "A communication point").
    pub fn get(&mut self, vr: u32) -> Result<f64, String> {
        let v = self.var(vr)?;
        let (port, field, stage, per_tick) = match v.role {
            Role::Time => return Ok(self.time()),
            Role::Input { .. } | Role::Parameter { .. } => return Ok(self.values[vr as usize]),
            Role::Output {
                port,
                field,
                stage,
                per_tick,
            } => (port, field, stage, per_tick),
        };
        if self.mode == Mode::Instantiated {
            return Err(format!(
                "{}: outputs are known from initialisation mode on",
                v.name
            ));
        }
        if self.dirty || self.run.is_none() {
            self.run = Some(self.build()?);
            self.dirty = false;
        }
        let r = self.run.as_mut().ok_or("no block")?;
        match stage {
            Stage::Output => r.output(),
            Stage::Advance => r.hold(),
        }
        if !per_tick && !r.written[port] {
            return Ok(0.0);
        }
        Ok(match r.outs[port].value(field) {
            Value::F64(x) => x,
            Value::U64(n) => n as f64,
        })
    }

    /// Reads variables `vrs` into `out` ([`Self::get`] for each; in step mode the outputs
    /// straight from the block's slots).
    pub fn get_many(&mut self, vrs: &[u32], out: &mut [f64]) -> Result<(), String> {
        if self.mode != Mode::Step || self.dirty || self.run.is_none() {
            for (vr, x) in vrs.iter().zip(out.iter_mut()) {
                *x = self.get(*vr)?;
            }
            return Ok(());
        }
        let tick = self.iface.tick_s;
        let Some(r) = self.run.as_mut() else {
            return Err("no block".into());
        };
        for (&vr, x) in vrs.iter().zip(out.iter_mut()) {
            *x = match self.iface.vars.get(vr as usize).map(|v| v.role) {
                Some(Role::Output {
                    port,
                    field,
                    stage,
                    per_tick,
                }) => {
                    match stage {
                        Stage::Output => r.output(),
                        Stage::Advance => r.hold(),
                    }
                    if !per_tick && !r.written[port] {
                        0.0
                    } else {
                        match r.outs[port].value(field) {
                            Value::F64(x) => x,
                            Value::U64(n) => n as f64,
                        }
                    }
                }
                Some(Role::Time) => r.k as f64 * tick,
                Some(_) => self.values[vr as usize],
                None => return Err(format!("no variable with value reference {vr}")),
            };
        }
        Ok(())
    }

    /// Sets variables `vrs` to `x` ([`Self::set`] for each; in step mode the inputs straight
    /// into the block's input slots).
    pub fn set_many(&mut self, vrs: &[u32], x: &[f64]) -> Result<(), String> {
        let inputs = |s: &Self| {
            vrs.iter()
                .all(|&vr| matches!(s.var(vr).map(|v| v.role), Ok(Role::Input { .. })))
        };
        if self.mode == Mode::Step && inputs(self) {
            if let Some(r) = self.run.as_mut() {
                for (&vr, &v) in vrs.iter().zip(x) {
                    let role = self.iface.vars.get(vr as usize).map(|v| v.role);
                    if let Some(Role::Input { port, field }) = role {
                        self.values[vr as usize] = v;
                        r.ins[port].set_value(field, v);
                    }
                }
                return Ok(());
            }
        }
        for (&vr, &v) in vrs.iter().zip(x) {
            self.set(vr, v)?;
        }
        Ok(())
    }

    /// The time of the current communication point [s] (`time`).
    pub fn time(&self) -> f64 {
        self.run
            .as_ref()
            .map_or(0.0, |r| r.k as f64 * self.iface.tick_s)
    }

    /// Enters initialisation for a run from `start` (0: a block's run starts at tick 0) to
    /// `stop` (the scenario's end when `None`).
    pub fn enter_initialization(&mut self, start: f64, stop: Option<f64>) -> Result<(), String> {
        if start != 0.0 {
            return Err(format!(
                "start time {start} s: an emslev block's run starts at t = 0"
            ));
        }
        if let Some(t) = stop {
            if !(t.is_finite() && t > 0.0) {
                return Err(format!("stop time {t} s: a positive number"));
            }
        }
        self.stop = stop;
        self.mode = Mode::Initialization;
        self.dirty = true;
        Ok(())
    }

    /// Leaves initialisation: the block is built from the scenario with the parameters set.
    pub fn exit_initialization(&mut self) -> Result<(), String> {
        if self.dirty || self.run.is_none() {
            self.run = Some(self.build()?);
            self.dirty = false;
        }
        self.mode = Mode::Step;
        Ok(())
    }

    /// `doStep(t, h)`: the ticks from t to t + h (h a whole number of ticks, t the current
    /// communication point).
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<Stepped, String> {
        if self.mode != Mode::Step {
            return Err("doStep before initialisation ended".into());
        }
        let tick = self.iface.tick_s;
        let n = (h / tick).round();
        if !(n >= 1.0 && (n * tick - h).abs() <= 1e-9 * h.max(tick)) {
            return Err(format!(
                "communication step {h} s is not a whole number of ticks of {tick} s"
            ));
        }
        let r = self.run.as_mut().ok_or("no block")?;
        let now = r.k as f64 * tick;
        if (t - now).abs() > 1e-6 * tick {
            return Err(format!(
                "doStep from t = {t} s, but the FMU is at t = {now} s (tick {})",
                r.k
            ));
        }
        for _ in 0..n as u64 {
            if !r.tick() {
                return Ok(Stepped::Terminate);
            }
            if let Some(why) = r.block.failure() {
                return Err(why);
            }
        }
        Ok(Stepped::Done)
    }

    /// Ends the run.
    pub fn terminate(&mut self) {
        self.mode = Mode::Terminated;
    }

    /// Why the block failed, if it did.
    pub fn failure(&self) -> Option<String> {
        self.run.as_ref().and_then(|r| r.block.failure())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const COUPLED: &str = include_str!("../../../../scenarios/ch8-coupled.toml");

    fn scenario(set: &[&str]) -> Scenario {
        let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
        Scenario::from_toml_str(COUPLED, "ch8", &set).unwrap()
    }

    /// An exported instance of `block` from scenario `s`, in step mode, written to a scratch
    /// resources directory.
    fn open(s: &Scenario, block: &str) -> Exported {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(SCENARIO_FILE), s.to_toml()).unwrap();
        std::fs::write(dir.path().join(BLOCK_FILE), block).unwrap();
        Exported::open(dir.path(), None).unwrap()
    }

    /// `n` ticks of an exported block with its inputs held at `inputs` (by value reference):
    /// every output at every point, as bits.
    fn run(e: &mut Exported, inputs: &[(u32, f64)], n: usize) -> Vec<u64> {
        e.enter_initialization(0.0, None).unwrap();
        e.exit_initialization().unwrap();
        for &(vr, x) in inputs {
            e.set(vr, x).unwrap();
        }
        let outs: Vec<u32> = e
            .iface
            .vars
            .iter()
            .filter(|v| matches!(v.role, Role::Output { .. }))
            .map(|v| v.vr)
            .collect();
        let tick = e.iface.tick_s;
        let mut bits = Vec::new();
        for k in 0..n {
            for &vr in &outs {
                bits.push(e.get(vr).unwrap().to_bits());
            }
            if e.do_step(k as f64 * tick, tick).unwrap() == Stepped::Terminate {
                break;
            }
        }
        bits
    }

    /// Inputs near the coupled case's operating point (the static deflection, the equilibrium
    /// voltage), so that every law's terms are live and the plant stays off the rail.
    fn live_inputs(e: &Exported) -> Vec<(u32, f64)> {
        e.iface
            .vars
            .iter()
            .filter_map(|v| match &v.role {
                Role::Input { .. } => Some((
                    v.vr,
                    match v.unit {
                        "m" => 0.00131,
                        "m/s" => 0.01,
                        "A" => 26.0,
                        "V" => 256.5,
                        "N" => 150_000.0,
                        _ => 0.5,
                    },
                )),
                _ => None,
            })
            .collect()
    }

    /// Every number of the scenario a block reads is one of its parameters: a key that is not
    /// one, changed, leaves the block's outputs bit for bit as they were (300 ticks, inputs
    /// held near the operating point). Guards each kind's [`super::super::Kind::reads`].
    #[test]
    fn a_key_that_is_not_a_parameter_changes_nothing() {
        let base = scenario(&[]);
        let table = toml::Table::try_from(&base.physics).unwrap();
        let mut all = Vec::new();
        for (sec, v) in &table {
            if let toml::Value::Table(t) = v {
                numbers(sec, t, &mut all);
            }
        }
        for block in ["plant", "track", "controller"] {
            let mut e = open(&base, block);
            let ins = live_inputs(&e);
            let params: Vec<String> = e
                .iface
                .vars
                .iter()
                .filter(|v| matches!(v.role, Role::Parameter { .. }))
                .map(|v| v.name.clone())
                .collect();
            assert!(!params.is_empty(), "{block}");
            let reference = run(&mut e, &ins, 300);
            let mut tried = 0;
            for (key, x, integer) in &all {
                if params.contains(key) || not_a_parameter(key) {
                    continue;
                }
                let y = if *integer {
                    format!("{}", *x as i64 + 1)
                } else if *x == 0.0 {
                    "0.001".to_string()
                } else {
                    format!("{:?}", x * 1.1)
                };
                let set = format!("{key}={y}");
                let Ok(s) = Scenario::from_toml_str(COUPLED, "ch8", std::slice::from_ref(&set))
                else {
                    continue; // a value the scenario refuses: nothing to compare
                };
                let mut f = open(&s, block);
                let ins = live_inputs(&f);
                assert_eq!(run(&mut f, &ins, 300), reference, "{block}: {set}");
                tried += 1;
            }
            assert!(tried > 5, "{block}: {tried} keys tried");
        }
    }

    /// A parameter set through the FMU is the scenario's key set: the block's outputs are
    /// those of the block built from the scenario with the key changed.
    #[test]
    fn a_parameter_is_its_scenario_key() {
        let base = scenario(&[]);
        let mut e = open(&base, "plant");
        let vr = e
            .iface
            .vars
            .iter()
            .find(|v| v.name == "vehicle.mass_kg")
            .map(|v| v.vr)
            .expect("vehicle.mass_kg is a parameter of the plant");
        assert_eq!(e.get(vr).unwrap(), base.vehicle.mass_kg);
        e.set(vr, base.vehicle.mass_kg * 1.3).unwrap();
        let ins = live_inputs(&e);
        let via_fmu = run(&mut e, &ins, 200);
        let m = format!("vehicle.mass_kg={:?}", base.vehicle.mass_kg * 1.3);
        let mut f = open(&scenario(&[m.as_str()]), "plant");
        let ins = live_inputs(&f);
        assert_eq!(run(&mut f, &ins, 200), via_fmu);
        let mut g = open(&base, "plant");
        let ins = live_inputs(&g);
        assert_ne!(run(&mut g, &ins, 200), via_fmu);
    }

    /// The FMI rules an exported block holds a master to, each refused with its reason.
    #[test]
    fn misuse_is_refused_and_named() {
        let s = scenario(&[]);
        let mut e = open(&s, "plant");
        let param = |e: &Exported, n: &str| e.iface.vars.iter().find(|v| v.name == n).unwrap().vr;
        let out = param(&e, "/plant/sensor.gap_m");
        let mass = param(&e, "vehicle.mass_kg");
        assert!(e.get(out).unwrap_err().contains("initialisation"));
        assert!(e.set(out, 1.0).unwrap_err().contains("an output"));
        assert!(e.set(0, 1.0).unwrap_err().contains("the time"));
        assert!(e.get(99_999).unwrap_err().contains("99999"));
        assert!(e
            .enter_initialization(1.0, None)
            .unwrap_err()
            .contains("t = 0"));
        e.enter_initialization(0.0, Some(0.01)).unwrap();
        e.set(mass, -5.0).unwrap();
        let err = e.exit_initialization().unwrap_err();
        assert!(err.contains("vehicle.mass_kg"), "{err}");
        e.set(mass, s.vehicle.mass_kg).unwrap();
        e.exit_initialization().unwrap();
        assert!(e.set(mass, 1.0).unwrap_err().contains("fixed parameter"));
        let h = s.sim.tick_s;
        let err = e.do_step(0.0, 1.5 * h).unwrap_err();
        assert!(err.contains("whole number of ticks"), "{err}");
        let err = e.do_step(3.0 * h, h).unwrap_err();
        assert!(err.contains("the FMU is at t = 0"), "{err}");
        // The stop time is the run's end: the planned last tick ends it (run-completed).
        let mut steps = 0;
        while e.do_step(steps as f64 * h, h).unwrap() == Stepped::Done {
            steps += 1;
        }
        assert_eq!(steps, 1000);
        let kind = param(&e, "/events.kind");
        assert_eq!(
            e.get(kind).unwrap(),
            crate::msg::EventKindCode::RunCompleted as u64 as f64
        );
        // Resources that are not this FMU's.
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(SCENARIO_FILE), s.to_toml()).unwrap();
        std::fs::write(dir.path().join(BLOCK_FILE), "plant").unwrap();
        let err = Exported::open(dir.path(), Some("{0}")).unwrap_err();
        assert!(err.contains("do not belong together"), "{err}");
        std::fs::write(dir.path().join(BLOCK_FILE), "tracks").unwrap();
        let err = Exported::open(dir.path(), None).unwrap_err();
        assert!(
            err.contains("no block `tracks`") && err.contains("track, plant"),
            "{err}"
        );
    }

    /// A step of n ticks is n steps of one tick (the inputs held): bit for bit.
    #[test]
    fn a_long_step_is_its_ticks() {
        let s = scenario(&[]);
        let mut a = open(&s, "plant");
        let ins = live_inputs(&a);
        let one = run(&mut a, &ins, 400);
        let mut b = open(&s, "plant");
        b.enter_initialization(0.0, None).unwrap();
        b.exit_initialization().unwrap();
        for &(vr, x) in &ins {
            b.set(vr, x).unwrap();
        }
        let h = s.sim.tick_s;
        let n_out = b
            .iface
            .vars
            .iter()
            .filter(|v| matches!(v.role, Role::Output { .. }))
            .count();
        assert_eq!(one.len(), 400 * n_out, "400 ticks, no event");
        let gap = b
            .iface
            .vars
            .iter()
            .filter(|v| matches!(v.role, Role::Output { .. }))
            .position(|v| v.name == "/plant/state.gap_m")
            .unwrap();
        let vr = b
            .iface
            .vars
            .iter()
            .find(|v| v.name == "/plant/state.gap_m")
            .unwrap()
            .vr;
        for j in 0..40 {
            assert_eq!(
                b.get(vr).unwrap().to_bits(),
                one[j * 10 * n_out + gap],
                "{j}"
            );
            b.do_step((j * 10) as f64 * h, 10.0 * h).unwrap();
        }
    }
}
