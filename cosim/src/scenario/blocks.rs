//! `[blocks."NAME"]`: block instances a scenario brings itself — today co-simulation FMUs
//! (docs/FMI.md). An entry named like a block of the model's graph (`controller`) takes its
//! place; any other name adds an instance.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One `[blocks."NAME"]` entry: an FMU as a block instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FmuBlockSection {
    /// The FMU file (relative to the scenario file's directory).
    pub fmu: PathBuf,
    /// FMU input variable (`u`, or an array element `u[1]`) ← a topic's field
    /// (`/plant/sensor.gap_m`) or a constant.
    #[serde(default)]
    pub inputs: BTreeMap<String, InputSource>,
    /// FMU output variable → a topic's field (`/controller/voltage.voltage_v`: a port of the
    /// block it replaces), or a new topic of its own (`/ball/h`: one `value` a tick).
    #[serde(default)]
    pub outputs: BTreeMap<String, String>,
    /// Parameters (and FMI 3.0 structural parameters) set before initialisation: a number, or
    /// an array variable's elements in row-major order.
    #[serde(default)]
    pub parameters: BTreeMap<String, ParameterValue>,
    /// Communication step in ticks: `doStep` covers this many ticks, its inputs are read at
    /// the first of them and its outputs held over them (1: every tick).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub period_ticks: u64,
}

fn one() -> u64 {
    1
}

fn is_one(n: &u64) -> bool {
    *n == 1
}

/// Where an FMU input's value comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum InputSource {
    /// A constant for the whole run.
    Constant(f64),
    /// `TOPIC.FIELD` of a channel of the graph.
    Field(String),
}

/// A parameter's value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ParameterValue {
    /// A scalar.
    One(f64),
    /// An array's elements, row-major.
    Many(Vec<f64>),
}

impl ParameterValue {
    /// Its elements.
    pub fn values(&self) -> Vec<f64> {
        match self {
            ParameterValue::One(x) => vec![*x],
            ParameterValue::Many(v) => v.clone(),
        }
    }
}

/// Makes every relative FMU path relative to `dir` (the scenario file's directory), so that
/// every process of a run, whatever its working directory, opens the same file.
pub fn anchor(blocks: &mut BTreeMap<String, FmuBlockSection>, dir: &Path) {
    for b in blocks.values_mut() {
        if b.fmu.is_relative() {
            b.fmu = dir.join(&b.fmu);
        }
    }
}
