//! The scenario file: one TOML document into typed sections, with `--set section.key=value`
//! overrides merged into the same document before the one validation every input goes through.
//!
//! Keys carry their unit in the name (`mass_kg`, `tick_s`). Unknown keys, wrong types,
//! non-finite and non-physical values are all [`ConfigError`]s naming the key, the value and
//! the reason, so a binary can print one line and exit with status 2.

use crate::params::Params;
use serde::{Deserialize, Serialize};
use std::path::Path;

mod guideway;
mod latency;
mod sections;

pub use guideway::*;
pub use latency::*;
pub use sections::*;

/// Why a scenario or an override was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read, or is not a file to read (a device, a FIFO, too large).
    #[error("cannot read {0}")]
    Read(#[from] emslev_sys::FileError),
    /// The text is not TOML.
    #[error("scenario {origin} is not valid TOML: {message}")]
    Syntax {
        /// File name or `--set`.
        origin: String,
        /// The parser's message.
        message: String,
    },
    /// An override is not of the form `section.key=value`.
    #[error("override `{text}`: {reason}")]
    Override {
        /// The override as given.
        text: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A key is unknown or its value has the wrong type.
    #[error("{key}: {reason}")]
    Schema {
        /// Dotted key path (`controller.kp`).
        key: String,
        /// Serde's reason (unknown field, invalid type, …).
        reason: String,
    },
    /// A value has the right type but is not physical.
    #[error("{key} = {value}: {reason}")]
    Invalid {
        /// Dotted key path.
        key: String,
        /// The offending value as text.
        value: String,
        /// Why it is refused.
        reason: String,
    },
}

/// A whole scenario. `Scenario::default()` is the thesis case of chapter 6 (K_p 20 000,
/// K_d 28 000, rigid rail, equilibrium start).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// `[model]`
    pub model: ModelSection,
    /// `[vehicle]`
    pub vehicle: VehicleSection,
    /// `[magnet]`
    pub magnet: MagnetSection,
    /// `[track]`
    pub track: TrackSection,
    /// `[controller]`
    pub controller: ControllerSection,
    /// `[initial]`
    pub initial: InitialSection,
    /// `[sim]`
    pub sim: SimSection,
    /// `[latency]`
    pub latency: LatencySection,
    /// `[guideway]`
    pub guideway: GuidewaySection,
    /// `[irregularity]`
    pub irregularity: IrregularitySection,
    /// `[actuator]`
    #[serde(skip_serializing_if = "ActuatorSection::is_ideal")]
    pub actuator: ActuatorSection,
    /// `[guidance]` (the lateral guidance pair; absent: no guidance loop)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guidance: Option<GuidanceSection>,
    /// `[curve]` (the line's horizontal curve; absent: straight track)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub curve: Option<CurveSection>,
    /// `[gust]` (a lateral gust on the body in `study curve`; absent: none)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gust: Option<GustSection>,
    /// `[switch]` (a lane switch; absent: both guidance rails everywhere)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub switch: Option<SwitchSection>,
    /// `[alignment]` (the guidance rails' lateral irregularity; absent: straight rails)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alignment: Option<AlignmentSection>,
}

/// A scenario file's text and its name for messages (empty, "(defaults)" without a file).
pub fn read_document(path: Option<&Path>) -> Result<(String, String), ConfigError> {
    Ok(match path {
        Some(p) => (
            emslev_sys::read::read_text(p, emslev_sys::Kind::SCENARIO)?,
            p.display().to_string(),
        ),
        None => (String::new(), "(defaults)".to_string()),
    })
}

/// Sections an override may name; anything else is refused before deserialising.
const SECTIONS: &[&str] = &[
    "model",
    "vehicle",
    "magnet",
    "track",
    "controller",
    "initial",
    "sim",
    "latency",
    "guideway",
    "irregularity",
    "actuator",
    "guidance",
    "curve",
    "gust",
    "switch",
    "alignment",
];

impl Scenario {
    /// Reads a scenario file (or the defaults when `path` is `None`) and applies overrides.
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Self, ConfigError> {
        let (text, origin) = read_document(path)?;
        Self::from_toml_str(&text, &origin, overrides)
    }

    /// Parses TOML text, merges overrides, deserialises and validates.
    pub fn from_toml_str(
        text: &str,
        origin: &str,
        overrides: &[String],
    ) -> Result<Self, ConfigError> {
        Self::from_toml_str_with(text, origin, overrides, &[]).map(|(s, _)| s)
    }

    /// Like [`Self::from_toml_str`] in a document that also has the sections named in
    /// `beside` (what a front door adds to the physics, e.g. the co-simulation's
    /// `[placement]`): overrides may name them too; they are taken out of the document before
    /// the physics is read, and returned as they are for their owner to read
    /// ([`from_value`]).
    pub fn from_toml_str_with(
        text: &str,
        origin: &str,
        overrides: &[String],
        beside: &[&str],
    ) -> Result<(Self, toml::Table), ConfigError> {
        let mut table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Syntax {
                    origin: match e.span() {
                        Some(r) => {
                            let (line, col) = line_col(text, r.start);
                            format!("{origin}:{line}:{col}")
                        }
                        None => origin.to_string(),
                    },
                    message: one_line(e.message()),
                })?;
        for o in overrides {
            apply_override(&mut table, o, beside)?;
        }
        take_ideal_supply(&mut table)?;
        let mut rest = toml::Table::new();
        for name in beside {
            if let Some(v) = table.remove(*name) {
                rest.insert((*name).to_string(), v);
            }
        }
        let scenario: Scenario = from_value(toml::Value::Table(table), "")?;
        scenario.validate()?;
        Ok((scenario, rest))
    }

    /// The scenario as TOML text (for logs' metadata and `--print-scenario`).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise scenario: {e}\n"))
    }

    /// Checks every value for finiteness and physical sense.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("vehicle.mass_kg", self.vehicle.mass_kg),
            ("magnet.turns", self.magnet.turns),
            ("magnet.pole_area_m2", self.magnet.pole_area_m2),
            ("magnet.resistance_ohm", self.magnet.resistance_ohm),
            ("magnet.target_gap_m", self.magnet.target_gap_m),
            ("track.mass_kg", self.track.mass_kg),
            ("track.stiffness_n_per_m", self.track.stiffness_n_per_m),
            ("sim.tick_s", self.sim.tick_s),
            ("sim.duration_s", self.sim.duration_s),
            ("sim.gravity_m_s2", self.sim.gravity_m_s2),
            ("sim.rtol", self.sim.rtol),
        ];
        for (key, v) in positive {
            finite(key, v)?;
            if v <= 0.0 {
                return Err(invalid(key, v, "must be greater than zero"));
            }
        }
        let any_finite = [
            ("track.damping_ratio", self.track.damping_ratio),
            ("controller.kp", self.controller.kp),
            ("controller.kd", self.controller.kd),
            ("controller.ki", self.controller.ki),
        ];
        for (key, v) in any_finite {
            finite(key, v)?;
        }
        if self.track.damping_ratio < 0.0 {
            return Err(invalid(
                "track.damping_ratio",
                self.track.damping_ratio,
                "must not be negative",
            ));
        }
        if self.controller.period_ticks == 0
            || self.controller.period_ticks > MAX_CONTROLLER_PERIOD_TICKS
        {
            return Err(invalid(
                "controller.period_ticks",
                self.controller.period_ticks as f64,
                &format!("must be 1 to {MAX_CONTROLLER_PERIOD_TICKS} ticks"),
            ));
        }
        if let Some(v) = self.controller.voltage_limit_v {
            finite("controller.voltage_limit_v", v)?;
            if v <= 0.0 {
                return Err(invalid(
                    "controller.voltage_limit_v",
                    v,
                    "must be greater than zero",
                ));
            }
            let u0 = self.params().eq_voltage_v();
            if v <= u0 {
                return Err(invalid(
                    "controller.voltage_limit_v",
                    v,
                    &format!("must exceed the equilibrium voltage u0 = {u0:.4} V, or the vehicle cannot be held"),
                ));
            }
        }
        if let Some(v) = self.initial.gap_m {
            finite("initial.gap_m", v)?;
            if v <= 0.0 {
                return Err(invalid(
                    "initial.gap_m",
                    v,
                    "must be greater than zero (gap 0 is rail contact)",
                ));
            }
        }
        for (key, v) in [
            ("initial.gap_rate_m_s", self.initial.gap_rate_m_s),
            ("initial.current_a", self.initial.current_a),
            ("initial.deflection_m", self.initial.deflection_m),
            (
                "initial.deflection_rate_m_s",
                self.initial.deflection_rate_m_s,
            ),
        ] {
            if let Some(v) = v {
                finite(key, v)?;
            }
        }
        if self.sim.substeps == 0 {
            return Err(invalid("sim.substeps", 0.0, "must be at least 1"));
        }
        if self.sim.tick_s > self.sim.duration_s {
            return Err(invalid(
                "sim.tick_s",
                self.sim.tick_s,
                "must not exceed sim.duration_s",
            ));
        }
        if self.sim.tick_s < 1e-9 {
            return Err(invalid(
                "sim.tick_s",
                self.sim.tick_s,
                "must be at least 1 ns (time is kept in integer nanoseconds)",
            ));
        }
        let tick_ns = self.sim.tick_s * 1e9;
        if (tick_ns - tick_ns.round()).abs() > 1e-6 * tick_ns.max(1.0) {
            return Err(invalid(
                "sim.tick_s",
                self.sim.tick_s,
                "must be a whole number of nanoseconds",
            ));
        }
        if self.sim.duration_s / self.sim.tick_s > 1e10 {
            return Err(invalid(
                "sim.duration_s",
                self.sim.duration_s,
                &format!(
                    "is {:.3e} ticks of sim.tick_s = {}; at most 1e10 ticks",
                    self.sim.duration_s / self.sim.tick_s,
                    self.sim.tick_s
                ),
            ));
        }
        if self.sim.rtol >= 1e-2 {
            return Err(invalid("sim.rtol", self.sim.rtol, "must be below 1e-2"));
        }
        if self.sim.rtol < MIN_RTOL {
            return Err(invalid(
                "sim.rtol",
                self.sim.rtol,
                &format!("is below what f64 arithmetic resolves (ε = 2.2e-16; the adaptive step would shrink without end); use at least {MIN_RTOL:e}"),
            ));
        }
        if self.sim.substeps > MAX_SUBSTEPS {
            return Err(invalid(
                "sim.substeps",
                f64::from(self.sim.substeps),
                &format!("must be at most {MAX_SUBSTEPS} (RK4 steps per tick)"),
            ));
        }
        if self.sim.duration_s * 1e9 >= MAX_TIME_NS {
            return Err(invalid(
                "sim.duration_s",
                self.sim.duration_s,
                "is past 2^63 ns (292 years) of simulated time: times are kept in u64 nanoseconds",
            ));
        }
        if let Some(v) = self.sim.gap_limit_m {
            finite("sim.gap_limit_m", v)?;
            if v <= self.magnet.target_gap_m {
                return Err(invalid(
                    "sim.gap_limit_m",
                    v,
                    "must exceed magnet.target_gap_m",
                ));
            }
        }
        if let Some(g) = self.initial.gap_m {
            if g >= self.gap_limit_m() {
                return Err(invalid("initial.gap_m", g, "must be below sim.gap_limit_m"));
            }
        }
        self.guideway.validate()?;
        self.irregularity.validate()?;
        self.vehicle.validate()?;
        for (key, v) in [
            ("controller.kv", self.controller.kv),
            ("controller.ka", self.controller.ka),
        ] {
            finite(key, v)?;
            if v < 0.0 {
                return Err(invalid(
                    key,
                    v,
                    "must not be negative (a negative gain feeds the motion back as anti-damping)",
                ));
            }
            if v != 0.0 && self.model.kind != ModelKind::Guideway {
                return Err(ConfigError::Invalid {
                    key: key.into(),
                    value: format!("{v}"),
                    reason: "absolute velocity and acceleration feedback are the guideway model's (model.kind = \"guideway\"); the thesis's models have the PD/PID law of MODEL.md".into(),
                });
            }
        }
        if self.vehicle.magnets_lateral_m.is_some() && self.model.kind != ModelKind::Guideway {
            return Err(ConfigError::Invalid {
                key: "vehicle.magnets_lateral_m".into(),
                value: format!("{:?}", self.model.kind.name()),
                reason: "a rolling body on magnets left and right is a vehicle of the guideway model (model.kind = \"guideway\"); the thesis's models move one mass".into(),
            });
        }
        if self.vehicle.modules.is_some() && self.model.kind != ModelKind::Guideway {
            return Err(ConfigError::Invalid {
                key: "vehicle.modules".into(),
                value: format!("{:?}", self.model.kind.name()),
                reason: "magnet modules under a cabin are a vehicle of the guideway model (model.kind = \"guideway\"); the thesis's models move one mass".into(),
            });
        }
        if self.model.kind == ModelKind::Guideway {
            self.validate_guideway_run()?;
        }
        self.validate_actuator()?;
        self.validate_guidance()?;
        self.validate_lateral_spans()?;
        self.validate_curve()?;
        self.validate_gust()?;
        self.validate_switch()?;
        self.validate_alignment()?;
        self.validate_law()?;
        self.validate_latency()
    }

    fn validate_guidance(&self) -> Result<(), ConfigError> {
        let Some(g) = &self.guidance else {
            return Ok(());
        };
        let positive = [
            ("guidance.turns", g.turns),
            ("guidance.pole_area_m2", g.pole_area_m2),
            ("guidance.resistance_ohm", g.resistance_ohm),
            ("guidance.gap_m", g.gap_m),
            ("guidance.bias_current_a", g.bias_current_a),
            (
                "guidance.mass_kg",
                g.mass_kg.unwrap_or(self.vehicle.mass_kg),
            ),
        ];
        for (key, v) in positive {
            finite(key, v)?;
            if v <= 0.0 {
                return Err(invalid(key, v, "must be greater than zero"));
            }
        }
        for (key, v) in [
            ("guidance.kp", g.kp),
            ("guidance.kd", g.kd),
            ("guidance.ki", g.ki),
        ] {
            finite(key, v)?;
        }
        if let Some(l) = g.magnet_length_m {
            finite("guidance.magnet_length_m", l)?;
            if l <= 0.0 {
                return Err(invalid(
                    "guidance.magnet_length_m",
                    l,
                    "must be greater than zero",
                ));
            }
        }
        if let Some(w) = g.lev_pole_width_m {
            finite("guidance.lev_pole_width_m", w)?;
            if w <= 0.0 {
                return Err(invalid(
                    "guidance.lev_pole_width_m",
                    w,
                    "must be greater than zero",
                ));
            }
        }
        if let Some(u) = g.supply_v {
            finite("guidance.supply_v", u)?;
            let bias = g.resistance_ohm * g.bias_current_a;
            if u <= bias {
                return Err(invalid(
                    "guidance.supply_v",
                    u,
                    &format!(
                        "must exceed the coils' bias voltage R i₀ = {} V",
                        short_number(bias)
                    ),
                ));
            }
        }
        if let Some(places) = &g.pairs_at_m {
            let value = format!("{places:?}");
            let bad = |reason: &str| ConfigError::Invalid {
                key: "guidance.pairs_at_m".into(),
                value: value.clone(),
                reason: reason.into(),
            };
            if places.len() < 2 || places.len() > MAX_GUIDANCE_PAIRS {
                return Err(bad(&format!(
                    "two to {MAX_GUIDANCE_PAIRS} places along the body (one pair: leave it unset)"
                )));
            }
            if places.iter().any(|x| !x.is_finite()) {
                return Err(bad("every place must be a finite number"));
            }
            let mut sorted = places.clone();
            sorted.sort_by(f64::total_cmp);
            if sorted.windows(2).any(|w| w[1] - w[0] < 1e-3) {
                return Err(bad(
                    "two pairs at one place (at least 1 mm apart): they would guide no yaw",
                ));
            }
            if self.guideway.lateral_modes > 0 {
                return Err(ConfigError::Invalid {
                    key: "guideway.lateral_modes".into(),
                    value: self.guideway.lateral_modes.to_string(),
                    reason: "the spans' lateral bending is loaded by one guidance pair; with \
                             guidance.pairs_at_m (several pairs, the body's yaw) it is not \
                             built yet (docs/LATERAL-MODEL.md, what is left out)"
                        .into(),
                });
            }
        }
        if let Some(i) = g.yaw_inertia_kg_m2 {
            finite("guidance.yaw_inertia_kg_m2", i)?;
            if g.pairs_at_m.is_none() {
                return Err(invalid(
                    "guidance.yaw_inertia_kg_m2",
                    i,
                    "the body yaws between several pairs: set guidance.pairs_at_m too",
                ));
            }
            if i <= 0.0 {
                return Err(invalid(
                    "guidance.yaw_inertia_kg_m2",
                    i,
                    "must be greater than zero",
                ));
            }
        }
        if let Some(h) = g.roll_height_m {
            finite("guidance.roll_height_m", h)?;
            if h.abs() > 10.0 {
                return Err(invalid(
                    "guidance.roll_height_m",
                    h,
                    "must lie within 10 m of the centre of mass",
                ));
            }
            if !self.vehicle.rolls() {
                return Err(invalid(
                    "guidance.roll_height_m",
                    h,
                    "the guidance rolls a body that can roll: set vehicle.magnets_lateral_m too (model.kind = \"guideway\")",
                ));
            }
        }
        if let (Some(w), true) = (g.lev_pole_width_m, self.vehicle.rolls()) {
            return Err(invalid(
                "guidance.lev_pole_width_m",
                w,
                "the levitation magnets' lateral pull is built for a body that does not roll; with \
                 vehicle.magnets_lateral_m each magnet would be offset by its roll too: not built \
                 yet (docs/GUIDEWAY-MODEL.md, \"Roll\")",
            ));
        }
        if g.period_ticks == 0 || g.period_ticks > MAX_CONTROLLER_PERIOD_TICKS {
            return Err(invalid(
                "guidance.period_ticks",
                g.period_ticks as f64,
                &format!("must be 1 to {MAX_CONTROLLER_PERIOD_TICKS} ticks"),
            ));
        }
        Ok(())
    }

    /// `guideway.lateral_modes`: the spans' lateral bending needs spans (the guideway model)
    /// and the lateral forces that load them (`[guidance]`).
    fn validate_lateral_spans(&self) -> Result<(), ConfigError> {
        let n = self.guideway.lateral_modes;
        if n == 0 {
            return Ok(());
        }
        let refuse = |reason: &str| ConfigError::Invalid {
            key: "guideway.lateral_modes".into(),
            value: n.to_string(),
            reason: reason.into(),
        };
        if self.model.kind != ModelKind::Guideway {
            return Err(refuse(
                "the spans' lateral bending is the guideway model's (model.kind = \"guideway\"); \
                 the thesis's models have no spans",
            ));
        }
        if self.guidance.is_none() {
            return Err(refuse(
                "the spans bend sideways under the guidance pair's forces: it needs [guidance]",
            ));
        }
        Ok(())
    }

    fn validate_switch(&self) -> Result<(), ConfigError> {
        let Some(w) = &self.switch else {
            return Ok(());
        };
        if self.guidance.is_none() {
            return Err(invalid(
                "switch.at_m",
                w.at_m,
                "a lane switch needs the guidance pair ([guidance])",
            ));
        }
        let line = self.vehicle.speed_m_s * self.sim.duration_s;
        w.switch()
            .check(line)
            .map_err(|(key, v, reason)| invalid(key, v, &reason))
    }

    fn validate_alignment(&self) -> Result<(), ConfigError> {
        let Some(a) = &self.alignment else {
            return Ok(());
        };
        finite("alignment.amplitude_m", a.amplitude_m)?;
        guideway::validate_band(
            "alignment",
            a.wavelength_m,
            (a.min_wavelength_m, a.max_wavelength_m),
            ("a_a_m_rad", a.a_a_m_rad),
            a.components,
        )?;
        if a.kind != AlignmentKind::None {
            if self.guidance.is_none() {
                return Err(ConfigError::Invalid {
                    key: "alignment.kind".into(),
                    value: format!("{:?}", a.kind).to_lowercase(),
                    reason: "the rails' alignment moves the guidance rails: it needs the \
                             guidance pair ([guidance])"
                        .into(),
                });
            }
            // The rails must stay clear of the magnets by themselves.
            let reach = match a.kind {
                AlignmentKind::Sine => a.amplitude_m.abs(),
                _ => 0.0,
            };
            let gap = self.guidance.as_ref().map_or(f64::INFINITY, |g| g.gap_m);
            if reach >= gap {
                return Err(invalid(
                    "alignment.amplitude_m",
                    a.amplitude_m,
                    &format!(
                        "must be smaller than the lateral gap guidance.gap_m = {} m",
                        short_number(gap)
                    ),
                ));
            }
        }
        Ok(())
    }

    fn validate_gust(&self) -> Result<(), ConfigError> {
        let Some(g) = &self.gust else {
            return Ok(());
        };
        finite("gust.force_n", g.force_n)?;
        finite("gust.lever_m", g.lever_m)?;
        for (key, v) in [
            ("gust.start_s", g.start_s),
            ("gust.duration_s", g.duration_s),
        ] {
            finite(key, v)?;
            if v < 0.0 {
                return Err(invalid(key, v, "must not be negative"));
            }
        }
        Ok(())
    }

    fn validate_curve(&self) -> Result<(), ConfigError> {
        match &self.curve {
            None => Ok(()),
            Some(c) => c
                .curve()
                .check()
                .map_err(|(key, v, reason)| invalid(key, v, reason)),
        }
    }

    fn validate_law(&self) -> Result<(), ConfigError> {
        let c = &self.controller;
        let bad = |key: &str, value: String, reason: &str| ConfigError::Invalid {
            key: key.into(),
            value,
            reason: reason.into(),
        };
        if self.model.kind == ModelKind::Guideway && self.guideway.layout.is_line() {
            let why = "is designed on modal spans; guideway.layout = \"periodic\" or \"bed\" is an endless line of finite elements";
            if c.law == ControllerLaw::Lqr {
                return Err(bad("controller.law", "lqr".into(), why));
            }
            if c.feedforward != Feedforward::None {
                return Err(bad(
                    "controller.feedforward",
                    "static-deflection".into(),
                    why,
                ));
            }
        }
        if c.feedforward != Feedforward::None {
            if self.model.kind != ModelKind::Guideway {
                return Err(bad(
                    "controller.feedforward",
                    "static-deflection".into(),
                    "feeds forward the guideway's deflection line (model.kind = \"guideway\")",
                ));
            }
            if c.output != ControllerOutput::Voltage {
                return Err(bad(
                    "controller.feedforward",
                    "static-deflection".into(),
                    "is a voltage: it needs controller.output = \"voltage\"",
                ));
            }
        }
        if c.law == ControllerLaw::Pid {
            if c.lqr.is_some() {
                return Err(bad(
                    "controller.lqr",
                    "given".into(),
                    "is the state feedback's; set controller.law = \"lqr\" to use it, or remove the table",
                ));
            }
            return Ok(());
        }
        if self.model.kind != ModelKind::Guideway {
            return Err(bad("controller.law", "lqr".into(), "state feedback is the guideway model's (model.kind = \"guideway\"), whose observer models the vehicle's body and coils"));
        }
        if self.vehicle.kind != VehicleKind::Levitated {
            return Err(bad(
                "controller.law",
                "lqr".into(),
                "only a levitated vehicle has coils to control",
            ));
        }
        for (key, v) in [
            ("controller.ki", c.ki),
            ("controller.kv", c.kv),
            ("controller.ka", c.ka),
        ] {
            if v != 0.0 {
                return Err(bad(key, format!("{v}"), "is a gain of the PD/PID law; with controller.law = \"lqr\" the gains are [controller.lqr] gains"));
            }
        }
        if c.output != ControllerOutput::Voltage {
            return Err(bad(
                "controller.output",
                "current".into(),
                "the state feedback commands the coil voltages (its model has the coils in it)",
            ));
        }
        let Some(l) = &c.lqr else {
            return Err(bad("controller.lqr", "missing".into(), "controller.law = \"lqr\" needs [controller.lqr] with its gains: write them with `emslev design lqr SCENARIO --write-scenario FILE`"));
        };
        let n = self.vehicle.magnets_m.len();
        if l.states.is_empty() {
            return Err(bad(
                "controller.lqr.states",
                "[]".into(),
                "names the design model's states (as `emslev design lqr` writes them)",
            ));
        }
        if l.gains.len() != n {
            return Err(bad(
                "controller.lqr.gains",
                format!("{} rows", l.gains.len()),
                &format!("needs one row per magnet: {n}"),
            ));
        }
        for (j, row) in l.gains.iter().enumerate() {
            if row.len() != l.states.len() {
                return Err(bad(
                    "controller.lqr.gains",
                    format!("row {} has {} entries", j + 1, row.len()),
                    &format!(
                        "needs one per state of controller.lqr.states: {}",
                        l.states.len()
                    ),
                ));
            }
            if let Some(v) = row.iter().find(|v| !v.is_finite()) {
                return Err(bad(
                    "controller.lqr.gains",
                    format!("{v}"),
                    "must be finite",
                ));
            }
        }
        for (key, v) in [
            ("controller.lqr.gap_sigma_m", l.gap_sigma_m),
            ("controller.lqr.gap_rate_sigma_m_s", l.gap_rate_sigma_m_s),
            ("controller.lqr.current_sigma_a", l.current_sigma_a),
            ("controller.lqr.force_sigma_share", l.force_sigma_share),
            ("controller.lqr.voltage_sigma_share", l.voltage_sigma_share),
        ] {
            finite(key, v)?;
            if v <= 0.0 {
                return Err(invalid(key, v, "must be greater than zero (a noise-free channel makes the observer's gain infinite)"));
            }
        }
        if l.track == LqrTrack::Flexible && self.vehicle.speed_m_s != 0.0 {
            return Err(bad("controller.lqr.track", "flexible".into(), "models the beams under a standing vehicle; at speed the beams under the magnets change: use track = \"rigid\""));
        }
        Ok(())
    }

    fn validate_latency(&self) -> Result<(), ConfigError> {
        let l = &self.latency;
        let h = self.sim.tick_s;
        for (name, ticks, secs, jitter, drop) in [
            (
                "sensor",
                l.sensor_ticks,
                l.sensor_s,
                l.sensor_jitter_ticks,
                l.sensor_drop,
            ),
            (
                "actuator",
                l.actuator_ticks,
                l.actuator_s,
                l.actuator_jitter_ticks,
                l.actuator_drop,
            ),
            (
                "force",
                l.force_ticks,
                l.force_s,
                l.force_jitter_ticks,
                l.force_drop,
            ),
            (
                "deflection",
                l.deflection_ticks,
                l.deflection_s,
                l.deflection_jitter_ticks,
                l.deflection_drop,
            ),
        ] {
            check_link(
                &format!("latency.{name}_ticks"),
                &format!("latency.{name}_s"),
                &format!("latency.{name}_drop"),
                ticks,
                secs,
                jitter,
                drop,
                h,
            )?;
        }
        for (i, e) in l.links.iter().enumerate() {
            let key = |k: &str| format!("latency.link[{i}].{k}");
            if e.to.is_empty() || e.topic.is_empty() {
                return Err(ConfigError::Invalid {
                    key: key("to"),
                    value: format!("{:?} {:?}", e.to, e.topic),
                    reason: "every [[latency.link]] needs `to` (a block) and `topic`".into(),
                });
            }
            check_link(
                &key("delay_ticks"),
                &key("delay_s"),
                &key("drop"),
                e.delay_ticks,
                e.delay_s,
                e.jitter_ticks,
                e.drop,
                h,
            )?;
            finite(&key("noise_m"), e.noise_m)?;
            if e.noise_m < 0.0 {
                return Err(invalid(&key("noise_m"), e.noise_m, "must not be negative"));
            }
        }
        finite("latency.sensor_noise_m", l.sensor_noise_m)?;
        if l.sensor_noise_m < 0.0 {
            return Err(invalid(
                "latency.sensor_noise_m",
                l.sensor_noise_m,
                "must not be negative",
            ));
        }
        Ok(())
    }

    /// What a guideway run needs beyond each section's own checks.
    /// `[actuator]`: positive limits that can hold the vehicle (every magnet's equilibrium
    /// voltage and current within them), on a model with choppers.
    fn validate_actuator(&self) -> Result<(), ConfigError> {
        let a = &self.actuator;
        let current = self.controller.output == ControllerOutput::Current;
        if current != a.current_kp_v_per_a.is_some() {
            return Err(ConfigError::Invalid {
                key: if current {
                    "actuator.current_kp_v_per_a".into()
                } else {
                    "controller.output".into()
                },
                value: if current {
                    "(none)".into()
                } else {
                    format!("{:?}", "voltage")
                },
                reason: "a gap controller that commands a current (controller.output = \"current\") needs the inner current loop's gain actuator.current_kp_v_per_a, and that gain needs it".into(),
            });
        }
        if current && self.controller.voltage_limit_v.is_some() {
            return Err(ConfigError::Invalid {
                key: "controller.voltage_limit_v".into(),
                value: format!("{:?}", self.controller.voltage_limit_v),
                reason: "bounds a voltage command; with controller.output = \"current\" the supply is actuator.supply_v".into(),
            });
        }
        if a.current_ki_v_per_a_s != 0.0 && a.current_kp_v_per_a.is_none() {
            return Err(invalid(
                "actuator.current_ki_v_per_a_s",
                a.current_ki_v_per_a_s,
                "needs actuator.current_kp_v_per_a (the current loop)",
            ));
        }
        if a.is_ideal() {
            return Ok(());
        }
        if let Some(k) = a.current_kp_v_per_a {
            finite("actuator.current_kp_v_per_a", k)?;
            if k <= 0.0 {
                return Err(invalid(
                    "actuator.current_kp_v_per_a",
                    k,
                    "must be greater than zero",
                ));
            }
        }
        finite("actuator.current_ki_v_per_a_s", a.current_ki_v_per_a_s)?;
        if a.current_ki_v_per_a_s < 0.0 {
            return Err(invalid(
                "actuator.current_ki_v_per_a_s",
                a.current_ki_v_per_a_s,
                "must not be negative",
            ));
        }
        if self.model.kind != ModelKind::Guideway {
            return Err(ConfigError::Invalid {
                key: "model.kind".into(),
                value: format!("{:?}", self.model.kind.name()),
                reason: "[actuator] (a chopper, a current loop) feeds the guideway model's coils only (model.kind = \"guideway\"); the thesis's models have an ideal supply (controller.voltage_limit_v bounds the command)".into(),
            });
        }
        // The heaviest share sets the largest equilibrium current and voltage.
        let share = self
            .vehicle
            .magnet_loads_n(self.sim.gravity_m_s2)
            .into_iter()
            .fold(0.0f64, f64::max);
        let p = crate::params::Params {
            mass_kg: share / self.sim.gravity_m_s2,
            ..self.params()
        };
        let (i0, u0) = (p.eq_current_a(), p.eq_voltage_v());
        if let Some(u) = a.supply_v {
            finite("actuator.supply_v", u)?;
            if u <= 0.0 {
                return Err(invalid("actuator.supply_v", u, "must be greater than zero"));
            }
            if u <= u0 {
                return Err(invalid(
                    "actuator.supply_v",
                    u,
                    &format!("must exceed the most loaded magnet's equilibrium voltage u0 = {u0:.4} V, or the vehicle cannot be held"),
                ));
            }
        }
        if let Some(l) = a.current_limit_a {
            finite("actuator.current_limit_a", l)?;
            if l <= 0.0 {
                return Err(invalid(
                    "actuator.current_limit_a",
                    l,
                    "must be greater than zero",
                ));
            }
            if l <= i0 {
                return Err(invalid(
                    "actuator.current_limit_a",
                    l,
                    &format!("must exceed the most loaded magnet's equilibrium current i0 = {i0:.4} A, or the vehicle cannot be held"),
                ));
            }
        }
        if self.vehicle.kind != VehicleKind::Levitated {
            return Err(ConfigError::Invalid {
                key: "actuator".into(),
                value: format!("vehicle.kind = {:?}", self.vehicle.kind),
                reason: "only a levitated vehicle has coils to feed".into(),
            });
        }
        Ok(())
    }

    fn validate_guideway_run(&self) -> Result<(), ConfigError> {
        let g = &self.guideway;
        if g.spans == 0 || g.spans > MAX_SPANS {
            return Err(ConfigError::Invalid {
                key: "guideway.spans".into(),
                value: g.spans.to_string(),
                reason: format!("must be 1 to {MAX_SPANS}"),
            });
        }
        if !g.spans.is_multiple_of(g.spans_per_beam()) {
            return Err(ConfigError::Invalid {
                key: "guideway.spans".into(),
                value: g.spans.to_string(),
                reason: format!(
                    "must be a multiple of guideway.spans_per_beam = {} (continuous beams of equal length)",
                    g.spans_per_beam()
                ),
            });
        }
        if g.mode_mass_kg.is_some() != g.mode_stiffness_n_m.is_some() {
            return Err(ConfigError::Invalid {
                key: "guideway.mode_mass_kg".into(),
                value: format!("{:?}", g.mode_mass_kg),
                reason: "give guideway.mode_mass_kg and guideway.mode_stiffness_n_m together"
                    .into(),
            });
        }
        if let Some(w) = g.watch_span {
            if w == 0 || w > g.spans {
                return Err(ConfigError::Invalid {
                    key: "guideway.watch_span".into(),
                    value: w.to_string(),
                    reason: format!("must be 1 to guideway.spans = {}", g.spans),
                });
            }
        }
        let offsets = &self.vehicle.magnets_m;
        let loads = self.vehicle.magnet_loads_n(self.sim.gravity_m_s2);
        if let Some(j) = loads.iter().position(|&f| f <= 0.0) {
            return Err(ConfigError::Invalid {
                key: "vehicle.magnets_m".into(),
                value: format!("{:?}", self.vehicle.magnets_m),
                reason: format!(
                    "magnet {} at {} m would have to push (its share of the weight is {:.1} N): place the magnets around the centre of mass",
                    j + 1,
                    offsets[j],
                    loads[j]
                ),
            });
        }
        let length = g.span_m * g.spans as f64;
        let vs = &self.vehicle;
        let entry = crate::body::entry_m(vs.entry_m, vs.speed_m_s, offsets, g.span_m);
        if crate::body::leaves_at_s(offsets, entry, vs.speed_m_s, length).is_some_and(|t| t <= 0.0)
        {
            return Err(ConfigError::Invalid {
                key: "vehicle.entry_m".into(),
                value: format!("{entry}"),
                reason: format!("the vehicle starts past the end of the {length} m track"),
            });
        }
        if self.controller.feedback != Feedback::Gap {
            return Err(ConfigError::Invalid {
                key: "controller.feedback".into(),
                value: "vehicle".into(),
                reason: "the guideway model's controllers measure their magnet's gap (feedback = \"gap\")".into(),
            });
        }
        Ok(())
    }

    /// The physical parameters.
    pub fn params(&self) -> Params {
        Params {
            mass_kg: self.vehicle.mass_kg,
            gravity_m_s2: self.sim.gravity_m_s2,
            resistance_ohm: self.magnet.resistance_ohm,
            turns: self.magnet.turns,
            pole_area_m2: self.magnet.pole_area_m2,
            target_gap_m: self.magnet.target_gap_m,
            beam_mass_kg: self.track.mass_kg,
            beam_stiffness_n_per_m: self.track.stiffness_n_per_m,
            beam_damping_ratio: self.track.damping_ratio,
        }
    }

    /// The gap beyond which the vehicle has fallen away  [m].
    pub fn gap_limit_m(&self) -> f64 {
        self.sim
            .gap_limit_m
            .unwrap_or(4.0 * self.magnet.target_gap_m)
    }

    /// Tick in integer nanoseconds.
    pub fn tick_ns(&self) -> u64 {
        (self.sim.tick_s * 1e9).round() as u64
    }

    /// Number of ticks in the run, ⌈duration / tick⌉; a vehicle at speed on the guideway ends
    /// its run earlier once its last magnet has left the track.
    pub fn ticks(&self) -> u64 {
        let mut d = self.sim.duration_s;
        if self.model.kind == ModelKind::Guideway {
            let length = self.guideway.span_m * self.guideway.spans as f64;
            let v = &self.vehicle;
            let entry =
                crate::body::entry_m(v.entry_m, v.speed_m_s, &v.magnets_m, self.guideway.span_m);
            if let Some(t) = crate::body::leaves_at_s(&v.magnets_m, entry, v.speed_m_s, length) {
                d = d.min(t.max(self.sim.tick_s));
            }
        }
        let n = d / self.sim.tick_s;
        let r = n.round();
        if (n - r).abs() < 1e-9 * n.max(1.0) {
            r as u64
        } else {
            n.ceil() as u64
        }
    }
}

/// Checks one link's delay (ticks or whole-tick seconds, not both), jitter and drop
/// probability; returns the delay in ticks.
#[allow(clippy::too_many_arguments)]
fn check_link(
    ticks_key: &str,
    secs_key: &str,
    drop_key: &str,
    ticks: Option<u64>,
    secs: Option<f64>,
    jitter: u64,
    drop: f64,
    h: f64,
) -> Result<u64, ConfigError> {
    if let (Some(_), Some(s)) = (ticks, secs) {
        return Err(invalid(
            secs_key,
            s,
            &format!("give {ticks_key} or {secs_key}, not both"),
        ));
    }
    let mut d = ticks.unwrap_or(0);
    if let Some(s) = secs {
        finite(secs_key, s)?;
        if s < 0.0 {
            return Err(invalid(secs_key, s, "must not be negative"));
        }
        let n = s / h;
        if n > MAX_LATENCY_TICKS as f64 {
            return Err(invalid(
                secs_key,
                s,
                &format!(
                    "is {n:.3e} ticks; delay + jitter must not exceed {MAX_LATENCY_TICKS} ticks"
                ),
            ));
        }
        if (n - n.round()).abs() > 1e-6 * n.max(1.0) {
            return Err(invalid(
                secs_key,
                s,
                &format!("is not a whole number of ticks (sim.tick_s = {h} s gives {n:.4} ticks)"),
            ));
        }
        d = n.round() as u64;
    }
    finite(drop_key, drop)?;
    if !(0.0..1.0).contains(&drop) {
        return Err(invalid(drop_key, drop, "must be a probability in [0, 1)"));
    }
    if d.saturating_add(jitter) > MAX_LATENCY_TICKS {
        return Err(invalid(
            ticks_key,
            d as f64,
            &format!("delay + jitter must not exceed {MAX_LATENCY_TICKS} ticks"),
        ));
    }
    Ok(d)
}

fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(key, v, "must be a finite number"))
    }
}

/// `actuator.ideal = true` (for `--set` on a file that has a chopper): the supply's limits of
/// `[actuator]` are dropped (no `supply_v`, no `current_limit_a`, a full bridge), so the coil
/// gets what its controller commands, as without the table; a current loop's gains stay. The
/// key itself is taken out: the resolved scenario is the one without the limits.
fn take_ideal_supply(table: &mut toml::Table) -> Result<(), ConfigError> {
    let Some(toml::Value::Table(a)) = table.get_mut("actuator") else {
        return Ok(());
    };
    match a.remove("ideal") {
        None | Some(toml::Value::Boolean(false)) => {}
        Some(toml::Value::Boolean(true)) => {
            for k in ["supply_v", "current_limit_a", "bridge"] {
                a.remove(k);
            }
        }
        Some(v) => {
            return Err(ConfigError::Invalid {
                key: "actuator.ideal".into(),
                value: v.to_string(),
                reason: "must be true (drop the supply's limits) or false".into(),
            })
        }
    }
    Ok(())
}

fn invalid(key: &str, v: f64, reason: &str) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        value: short_number(v),
        reason: reason.to_string(),
    }
}

/// Reads a part of a scenario document into `T`, an error naming the key in the file
/// (`prefix` is where the part sits, e.g. `placement`; empty for the whole document).
pub fn from_value<T: serde::de::DeserializeOwned>(
    v: toml::Value,
    prefix: &str,
) -> Result<T, ConfigError> {
    serde_path_to_error::deserialize(v).map_err(|e| {
        let key = e.path().to_string();
        let key = match (prefix.is_empty(), key == ".") {
            (true, true) => "(top level)".into(),
            (true, false) => key,
            (false, true) => prefix.to_string(),
            (false, false) => format!("{prefix}.{key}"),
        };
        ConfigError::Schema {
            key,
            reason: plain_words(e.inner().message()),
        }
    })
}

/// Applies one `section.key=value` override to the TOML tree. The value is parsed as a TOML
/// value (`12000`, `1.5e-5`, `true`, `"gap"`); a bare word that is not TOML is taken as a
/// string, so `--set model.kind=coupled` works without quotes.
/// `beside`: sections other than the physics' that the document may have.
fn apply_override(table: &mut toml::Table, text: &str, beside: &[&str]) -> Result<(), ConfigError> {
    let bad = |reason: &str| ConfigError::Override {
        text: cut(text, 120),
        reason: reason.to_string(),
    };
    let (path, raw) = text
        .split_once('=')
        .ok_or_else(|| bad("expected section.key=value"))?;
    let path = path.trim();
    let (section, key) = path
        .split_once('.')
        .ok_or_else(|| bad("expected section.key=value"))?;
    if key.split('.').any(str::is_empty) {
        return Err(bad(
            "expected section.key=value (or section.table.key=value)",
        ));
    }
    if !SECTIONS.contains(&section) && !beside.contains(&section) {
        return Err(ConfigError::Schema {
            key: path.to_string(),
            reason: format!(
                "unknown section `{section}`, expected one of {}",
                SECTIONS
                    .iter()
                    .chain(beside)
                    .copied()
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        });
    }
    let raw = raw.trim();
    let value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").ok_or_else(|| bad("empty value"))?,
        Err(_) if !raw.is_empty() => toml::Value::String(raw.to_string()),
        Err(_) => return Err(bad("empty value")),
    };
    let entry = table
        .entry(section.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let mut sec = entry.as_table_mut().ok_or_else(|| ConfigError::Schema {
        key: section.to_string(),
        reason: "is not a table".into(),
    })?;
    // A nested key (`vehicle.modules.mass_kg`) walks into its tables, made when absent.
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().unwrap_or(key);
    let mut at = section.to_string();
    for p in parts {
        at = format!("{at}.{p}");
        sec = sec
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| ConfigError::Schema {
                key: at.clone(),
                reason: "is not a table".into(),
            })?;
    }
    sec.insert(last.to_string(), value);
    Ok(())
}

/// Smallest `sim.rtol`: a few hundred ε of f64; below it the adaptive integrator's error
/// estimate is rounding noise and its step shrinks without end.
pub const MIN_RTOL: f64 = 1e-13;

/// Largest `sim.substeps` (RK4 steps per tick).
pub const MAX_SUBSTEPS: u32 = 1_000_000;

/// Simulated times are u64 nanoseconds; runs stay below 2^63 ns.
const MAX_TIME_NS: f64 = 9.2e18;

/// 1-based line and column of byte `at` in `text`.
fn line_col(text: &str, at: usize) -> (usize, usize) {
    let before = &text[..at.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// A parser message on one line, cut to a sensible length.
fn one_line(m: &str) -> String {
    let s = m.split_whitespace().collect::<Vec<_>>().join(" ");
    cut(&s, 200)
}

/// `s` cut to `n` characters (with … when cut).
pub fn cut(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        format!("{}…", s.chars().take(n).collect::<String>())
    }
}

/// A serde message in the words of a scenario file: "unknown variant" is an unknown value, and
/// so on; one line, cut to a sensible length.
fn plain_words(m: &str) -> String {
    let s = one_line(m)
        .replace("unknown variant", "unknown value")
        .replace("unit variant", "a name")
        .replace("expected variant", "expected a name")
        .replace("newtype variant", "a value")
        .replace("invalid type: ", "wrong type: ")
        .replace("expected f64", "expected a number")
        .replace("expected u64", "expected a whole number ≥ 0")
        .replace("expected u32", "expected a whole number ≥ 0")
        .replace("expected usize", "expected a whole number ≥ 0")
        .replace("expected a boolean", "expected true or false");
    cut(&s, 240)
}

/// A number as a user would write it: plain in 1e-4 ≤ |v| < 1e9 (and 0), else with an exponent.
pub fn short_number(v: f64) -> String {
    if v == 0.0 || (1e-4..1e9).contains(&v.abs()) || !v.is_finite() {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str, overrides: &[&str]) -> Result<Scenario, ConfigError> {
        let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        Scenario::from_toml_str(text, "test.toml", &o)
    }

    #[test]
    fn empty_file_is_the_thesis_defaults() {
        assert_eq!(load("", &[]).unwrap(), Scenario::default());
    }

    #[test]
    fn overrides_go_through_the_same_types() {
        let s = load(
            "[controller]\nkp = 1.0\n",
            &[
                "vehicle.mass_kg=12000",
                "controller.kd=30000",
                "model.kind=coupled",
            ],
        )
        .unwrap();
        assert_eq!(s.vehicle.mass_kg, 12000.0);
        assert_eq!(s.controller.kd, 30000.0);
        assert_eq!(s.controller.kp, 1.0);
        assert_eq!(s.model.kind, ModelKind::Coupled);
    }

    #[test]
    fn unknown_key_is_named() {
        let e = load("[vehicle]\nmas_kg = 3\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("vehicle.mas_kg") && e.contains("unknown field"),
            "{e}"
        );
        let e = load("", &["vehicle.mas_kg=3"]).unwrap_err().to_string();
        assert!(e.contains("vehicle.mas_kg"), "{e}");
        let e = load("", &["vehicl.mass_kg=3"]).unwrap_err().to_string();
        assert!(e.contains("unknown section"), "{e}");
    }

    #[test]
    fn wrong_type_is_named() {
        let e = load("", &["controller.kp=fast"]).unwrap_err().to_string();
        assert!(e.starts_with("controller.kp"), "{e}");
        // A kind this crate does not know is any other registered model kind's: emslev-cosim's
        // registry refuses it by key when none runs it (`models::validate`, tested there).
        let s = load("", &["model.kind=flying"]).unwrap();
        assert_eq!(s.model.kind.name(), "flying");
        assert!(!s.model.kind.is_thesis());
        let e = load("", &["model.kind=3"]).unwrap_err().to_string();
        assert!(e.contains("model.kind"), "{e}");
    }

    #[test]
    fn non_physical_values_are_refused_with_key_value_reason() {
        for (o, key) in [
            ("vehicle.mass_kg=0", "vehicle.mass_kg = 0"),
            ("vehicle.mass_kg=-5", "vehicle.mass_kg = -5"),
            ("sim.tick_s=0", "sim.tick_s = 0"),
            ("initial.gap_m=-0.001", "initial.gap_m = -0.001"),
            ("controller.kp=nan", "controller.kp = NaN"),
            ("magnet.resistance_ohm=inf", "magnet.resistance_ohm = inf"),
            (
                "controller.voltage_limit_v=100",
                "controller.voltage_limit_v = 100",
            ),
        ] {
            let e = load("", &[o]).unwrap_err();
            assert!(matches!(e, ConfigError::Invalid { .. }), "{o}: {e}");
            assert!(e.to_string().starts_with(key), "{o}: {e}");
        }
    }

    #[test]
    fn scenario_round_trips_through_toml() {
        let s = load(
            "",
            &["controller.voltage_limit_v=400", "initial.gap_m=0.0175"],
        )
        .unwrap();
        let back = load(&s.to_toml(), &[]).unwrap();
        assert_eq!(s, back);
    }

    #[test]
    fn tick_count_is_exact_for_decimal_ticks() {
        let s = load("", &["sim.tick_s=1e-5", "sim.duration_s=1"]).unwrap();
        assert_eq!(s.ticks(), 100_000);
        assert_eq!(s.tick_ns(), 10_000);
    }
}
