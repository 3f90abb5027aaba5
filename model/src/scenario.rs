//! The scenario file: one TOML document into typed sections, with `--set section.key=value`
//! overrides merged into the same document before the one validation every input goes through.
//!
//! Keys carry their unit in the name (`mass_kg`, `tick_s`). Unknown keys, wrong types,
//! non-finite and non-physical values are all [`ConfigError`]s naming the key, the value and
//! the reason, so a binary can print one line and exit with status 2.

use crate::params::Params;
use serde::{Deserialize, Serialize};
use std::path::Path;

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

/// Which equations are simulated (MODEL.md, "Coordinates and states").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ModelKind {
    /// z, ż with the current fixed at its initial value (thesis §4.1).
    RigidFixedCurrent,
    /// z, ż, i on a rigid rail (thesis §4.2–7).
    #[default]
    Rigid,
    /// z, ż, w, ẇ, i with the rail as an SDOF beam (thesis §8).
    Coupled,
    /// A vehicle at speed with n magnets (heave and pitch) over the modal guideway of
    /// `[guideway]` with the rail irregularity of `[irregularity]` (docs/GUIDEWAY-MODEL.md).
    Guideway,
    /// A model kind another crate registers with the co-simulation (`emslev_cosim::models`),
    /// by its name: this crate has no equations for it, and the co-simulation refuses a name
    /// no kind registered.
    Other(&'static str),
}

/// The model kinds this crate has equations for, by name.
pub const BUILT_IN_KINDS: [ModelKind; 4] = [
    ModelKind::RigidFixedCurrent,
    ModelKind::Rigid,
    ModelKind::Coupled,
    ModelKind::Guideway,
];

impl ModelKind {
    /// The name used in scenario files and JSON output.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::RigidFixedCurrent => "rigid-fixed-current",
            ModelKind::Rigid => "rigid",
            ModelKind::Coupled => "coupled",
            ModelKind::Guideway => "guideway",
            ModelKind::Other(n) => n,
        }
    }

    /// One of the thesis's models (one magnet; the equations of MODEL.md, which the analyses
    /// and the reference engine integrate).
    pub fn is_thesis(self) -> bool {
        matches!(
            self,
            ModelKind::RigidFixedCurrent | ModelKind::Rigid | ModelKind::Coupled
        )
    }

    /// The kind named `name`: a built-in one, else a registered kind's name (1 to 40 of
    /// a-z 0-9 -, interned once per distinct name so that the kind stays `Copy`).
    pub fn from_name(name: &str) -> Result<Self, String> {
        if let Some(k) = BUILT_IN_KINDS.iter().find(|k| k.name() == name) {
            return Ok(*k);
        }
        let ok = !name.is_empty()
            && name.len() <= 40
            && name
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-');
        if !ok {
            return Err(format!(
                "unknown value `{}`, expected one of {}",
                name.chars().take(48).collect::<String>(),
                BUILT_IN_KINDS
                    .iter()
                    .map(|k| format!("`{}`", k.name()))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        Ok(ModelKind::Other(intern(name)))
    }
}

/// One `&'static str` per distinct registered kind name (a sweep parses its scenario once a
/// point: the names do not pile up).
fn intern(name: &str) -> &'static str {
    static NAMES: std::sync::Mutex<Vec<&'static str>> = std::sync::Mutex::new(Vec::new());
    let mut v = match NAMES.lock() {
        Ok(v) => v,
        Err(p) => p.into_inner(),
    };
    if let Some(n) = v.iter().find(|n| **n == name) {
        return n;
    }
    let n: &'static str = Box::leak(name.to_string().into_boxed_str());
    v.push(n);
    n
}

impl Serialize for ModelKind {
    fn serialize<S: serde::Serializer>(&self, ser: S) -> Result<S::Ok, S::Error> {
        ser.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for ModelKind {
    fn deserialize<D: serde::Deserializer<'de>>(de: D) -> Result<Self, D::Error> {
        let name = String::deserialize(de)?;
        ModelKind::from_name(&name).map_err(serde::de::Error::custom)
    }
}

/// What the controller measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Feedback {
    /// The air gap δ = z − w and its rate (the default; MODEL.md explains why).
    #[default]
    Gap,
    /// The vehicle position z − z* and ż (thesis chapter 8 as written).
    Vehicle,
}

/// `[model]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelSection {
    /// Model kind (default `rigid`).
    pub kind: ModelKind,
    /// Chapter-7 force switch i_e = max(i, 0) (default false).
    pub force_switch: bool,
}

impl Default for ModelSection {
    fn default() -> Self {
        Self {
            kind: ModelKind::Rigid,
            force_switch: false,
        }
    }
}

/// What travels over the guideway (`model.kind = "guideway"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum VehicleKind {
    /// A rigid body in heave and pitch held by its magnets and their controllers (default).
    #[default]
    Levitated,
    /// Constant forces (each magnet's static share of the weight): the bridge-dynamics
    /// literature's moving load.
    MovingForce,
    /// The body on a spring and damper at every magnet station, whose contact point follows
    /// the rail: the literature's moving sprung mass.
    SprungMass,
}

/// Most spans of one guideway (3 000 km of 30 m spans).
pub const MAX_SPANS: usize = 100_000;

/// Most magnets on one vehicle.
pub const MAX_MAGNETS: usize = 16;

/// `[vehicle]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleSection {
    /// Lumped oscillator mass m  [kg] (default 15 300); for `model.kind = "guideway"` the car
    /// body's mass, carried by all its magnets.
    pub mass_kg: f64,
    /// Guideway model: what travels (default `levitated`).
    pub kind: VehicleKind,
    /// Guideway model: the magnets' longitudinal positions from the body's centre of mass,
    /// forward positive  [m] (default `[-7.5, -2.5, 2.5, 7.5]`: four magnets 5 m apart;
    /// `[0]` is the thesis's one magnet).
    pub magnets_m: Vec<f64>,
    /// Guideway model: pitch inertia J about the centre of mass  [kg·m²] (default: the body's
    /// mass shared out over its magnet stations, J = m Σ a_j² / n).
    pub pitch_inertia_kg_m2: Option<f64>,
    /// Guideway model: constant speed v  [m/s] (default 0).
    pub speed_m_s: f64,
    /// Guideway model: the centre of mass's position along the track at t = 0  [m] (default:
    /// the middle of the first span standing still, the front magnet at the track's start
    /// moving).
    pub entry_m: Option<f64>,
    /// Sprung mass: suspension stiffness per station  [N/m] (default 2·10⁶).
    pub suspension_stiffness_n_m: f64,
    /// Sprung mass: suspension damping per station  [N·s/m] (default 2·10⁴).
    pub suspension_damping_n_s_m: f64,
}

impl Default for VehicleSection {
    fn default() -> Self {
        Self {
            mass_kg: 15_300.0,
            kind: VehicleKind::default(),
            magnets_m: vec![-7.5, -2.5, 2.5, 7.5],
            pitch_inertia_kg_m2: None,
            speed_m_s: 0.0,
            entry_m: None,
            suspension_stiffness_n_m: 2.0e6,
            suspension_damping_n_s_m: 2.0e4,
        }
    }
}

impl VehicleSection {
    fn validate(&self) -> Result<(), ConfigError> {
        let n = self.magnets_m.len();
        if n == 0 || n > MAX_MAGNETS {
            return Err(ConfigError::Invalid {
                key: "vehicle.magnets_m".into(),
                value: format!("{} positions", n),
                reason: format!("must list 1 to {MAX_MAGNETS} magnet positions"),
            });
        }
        for &a in &self.magnets_m {
            finite("vehicle.magnets_m", a)?;
            if a.abs() > 1000.0 {
                return Err(invalid(
                    "vehicle.magnets_m",
                    a,
                    "must lie within 1 km of the centre of mass",
                ));
            }
        }
        finite("vehicle.speed_m_s", self.speed_m_s)?;
        if !(0.0..=2000.0).contains(&self.speed_m_s) {
            return Err(invalid(
                "vehicle.speed_m_s",
                self.speed_m_s,
                "must be 0 to 2000 m/s",
            ));
        }
        if let Some(x) = self.entry_m {
            finite("vehicle.entry_m", x)?;
        }
        if let Some(j) = self.pitch_inertia_kg_m2 {
            finite("vehicle.pitch_inertia_kg_m2", j)?;
            if j <= 0.0 {
                return Err(invalid(
                    "vehicle.pitch_inertia_kg_m2",
                    j,
                    "must be greater than zero",
                ));
            }
        }
        for (key, v) in [
            (
                "vehicle.suspension_stiffness_n_m",
                self.suspension_stiffness_n_m,
            ),
            (
                "vehicle.suspension_damping_n_s_m",
                self.suspension_damping_n_s_m,
            ),
        ] {
            finite(key, v)?;
            if v < 0.0 {
                return Err(invalid(key, v, "must not be negative"));
            }
        }
        // The weight must be carried without a moment: the magnets cannot all stand on one
        // side of the centre of mass, nor all at one point away from it.
        let lo = self.magnets_m.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = self
            .magnets_m
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        if lo > 0.0 || hi < 0.0 || (lo == hi && lo != 0.0) {
            return Err(ConfigError::Invalid {
                key: "vehicle.magnets_m".into(),
                value: format!("{:?}", self.magnets_m),
                reason: "the magnets must stand on both sides of the centre of mass (or one at it) to carry the weight without pitching".into(),
            });
        }
        Ok(())
    }
}

/// `[magnet]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MagnetSection {
    /// Coil turns N (default 800).
    pub turns: f64,
    /// Pole area A_m  [m²] (default 0.25).
    pub pole_area_m2: f64,
    /// Coil resistance R  [Ω] (default 9.71).
    pub resistance_ohm: f64,
    /// Target air gap δ₀  [m] (default 0.015).
    pub target_gap_m: f64,
}

impl Default for MagnetSection {
    fn default() -> Self {
        Self {
            turns: 800.0,
            pole_area_m2: 0.25,
            resistance_ohm: 9.71,
            target_gap_m: 0.015,
        }
    }
}

/// `[track]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackSection {
    /// Equivalent beam mass M  [kg] (default 1941.7).
    pub mass_kg: f64,
    /// Equivalent stiffness k  [N/m] (default 1.2892·10⁸).
    pub stiffness_n_per_m: f64,
    /// Damping ratio ξ (default 0.01).
    pub damping_ratio: f64,
}

impl Default for TrackSection {
    fn default() -> Self {
        Self {
            mass_kg: 1941.7,
            stiffness_n_per_m: 1.2892e8,
            damping_ratio: 0.01,
        }
    }
}

/// How the guideway's spans are supported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum GuidewayLayout {
    /// A series of simply supported spans (the default).
    #[default]
    SimplySupported,
    /// Continuous beams over `spans_per_beam` equal spans each.
    Continuous,
}

/// `[guideway]`: the track as an Euler–Bernoulli beam (docs/GUIDEWAY-MODEL.md). Its section
/// comes from the tube's geometry (thesis §3.1) unless `bending_stiffness_n_m2` and
/// `mass_per_m_kg` are given. The thesis's models (`rigid`, `coupled`) do not use it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuidewaySection {
    /// Span length L  [m] (default 30).
    pub span_m: f64,
    /// Support layout (default `simply-supported`).
    pub layout: GuidewayLayout,
    /// Spans per continuous beam, for `layout = "continuous"` (default 2).
    pub spans_per_beam: usize,
    /// Bending modes per span (default 5).
    pub modes: usize,
    /// Modal damping ratio of every mode (default 0.005, the thesis's rail).
    pub damping_ratio: f64,
    /// Tube inner radius r  [m] (default 1.75).
    pub tube_inner_radius_m: f64,
    /// Tube wall t  [m] (default 0.018).
    pub tube_wall_m: f64,
    /// Rail width b  [m] (default 0.25).
    pub rail_width_m: f64,
    /// Rail height h  [m] (default 0.1).
    pub rail_height_m: f64,
    /// Rails' centroid offset d from the tube's axis  [m] (default 0.866: the value that
    /// gives the thesis's k_eq; its I_eq = 0.35 m⁴ would need 0.9185).
    pub rail_offset_m: f64,
    /// Young's modulus E  [Pa] (default 210e9, S355).
    pub youngs_modulus_pa: f64,
    /// Density ρ  [kg/m³] (default 7800).
    pub density_kg_m3: f64,
    /// EI given directly  [N·m²] (instead of the geometry; with `mass_per_m_kg`).
    pub bending_stiffness_n_m2: Option<f64>,
    /// Mass per metre given directly  [kg/m] (with `bending_stiffness_n_m2`).
    pub mass_per_m_kg: Option<f64>,
    /// Number of spans of the track (default 1); the track is `spans × span_m` long.
    pub spans: usize,
    /// The first mode's modal mass, instead of m'·(beam length)/2  [kg] (with
    /// `mode_stiffness_n_m`: the thesis's SDOF beam as one mode).
    pub mode_mass_kg: Option<f64>,
    /// The first mode's modal stiffness, instead of M₁ω₁²  [N/m].
    pub mode_stiffness_n_m: Option<f64>,
    /// The span whose mid-span deflection is published on `/track/watch` (1-based; default
    /// the middle span of the track).
    pub watch_span: Option<usize>,
}

impl Default for GuidewaySection {
    fn default() -> Self {
        let g = crate::guideway::TubeGeometry::thesis();
        Self {
            span_m: 30.0,
            layout: GuidewayLayout::default(),
            spans_per_beam: 2,
            modes: 5,
            damping_ratio: 0.005,
            tube_inner_radius_m: g.inner_radius_m,
            tube_wall_m: g.wall_m,
            rail_width_m: g.rail_width_m,
            rail_height_m: g.rail_height_m,
            rail_offset_m: g.rail_offset_m,
            youngs_modulus_pa: g.youngs_modulus_pa,
            density_kg_m3: g.density_kg_m3,
            bending_stiffness_n_m2: None,
            mass_per_m_kg: None,
            spans: 1,
            mode_mass_kg: None,
            mode_stiffness_n_m: None,
            watch_span: None,
        }
    }
}

impl GuidewaySection {
    /// The tube's geometry.
    pub fn geometry(&self) -> crate::guideway::TubeGeometry {
        crate::guideway::TubeGeometry {
            inner_radius_m: self.tube_inner_radius_m,
            wall_m: self.tube_wall_m,
            rail_width_m: self.rail_width_m,
            rail_height_m: self.rail_height_m,
            rail_offset_m: self.rail_offset_m,
            youngs_modulus_pa: self.youngs_modulus_pa,
            density_kg_m3: self.density_kg_m3,
        }
    }

    /// (EI  [N·m²], m'  [kg/m]): given directly, or from the geometry.
    pub fn beam(&self) -> (f64, f64) {
        match (self.bending_stiffness_n_m2, self.mass_per_m_kg) {
            (Some(ei), Some(m)) => (ei, m),
            _ => {
                let s = self.geometry().section();
                (s.bending_stiffness_n_m2, s.mass_per_m_kg)
            }
        }
    }

    /// Spans per beam of the layout (1 for simply supported).
    pub fn spans_per_beam(&self) -> usize {
        match self.layout {
            GuidewayLayout::SimplySupported => 1,
            GuidewayLayout::Continuous => self.spans_per_beam,
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("guideway.span_m", self.span_m),
            ("guideway.tube_inner_radius_m", self.tube_inner_radius_m),
            ("guideway.tube_wall_m", self.tube_wall_m),
            ("guideway.youngs_modulus_pa", self.youngs_modulus_pa),
            ("guideway.density_kg_m3", self.density_kg_m3),
        ];
        for (key, v) in positive {
            finite(key, v)?;
            if v <= 0.0 {
                return Err(invalid(key, v, "must be greater than zero"));
            }
        }
        let non_negative = [
            ("guideway.damping_ratio", self.damping_ratio),
            ("guideway.rail_width_m", self.rail_width_m),
            ("guideway.rail_height_m", self.rail_height_m),
            ("guideway.rail_offset_m", self.rail_offset_m),
        ];
        for (key, v) in non_negative {
            finite(key, v)?;
            if v < 0.0 {
                return Err(invalid(key, v, "must not be negative"));
            }
        }
        if self.damping_ratio >= 1.0 {
            return Err(invalid(
                "guideway.damping_ratio",
                self.damping_ratio,
                "must be below 1 (an underdamped mode)",
            ));
        }
        for (key, v) in [
            (
                "guideway.bending_stiffness_n_m2",
                self.bending_stiffness_n_m2,
            ),
            ("guideway.mass_per_m_kg", self.mass_per_m_kg),
            ("guideway.mode_mass_kg", self.mode_mass_kg),
            ("guideway.mode_stiffness_n_m", self.mode_stiffness_n_m),
        ] {
            if let Some(v) = v {
                finite(key, v)?;
                if v <= 0.0 {
                    return Err(invalid(key, v, "must be greater than zero"));
                }
            }
        }
        if self.bending_stiffness_n_m2.is_some() != self.mass_per_m_kg.is_some() {
            return Err(ConfigError::Invalid {
                key: "guideway.bending_stiffness_n_m2".into(),
                value: "only one of the two".into(),
                reason: "give both bending_stiffness_n_m2 and mass_per_m_kg, or neither (then the geometry gives them)".into(),
            });
        }
        let max_spans = crate::guideway::MAX_SPANS_PER_BEAM;
        if self.spans_per_beam == 0 || self.spans_per_beam > max_spans {
            return Err(ConfigError::Invalid {
                key: "guideway.spans_per_beam".into(),
                value: self.spans_per_beam.to_string(),
                reason: format!("must be 1 to {max_spans}"),
            });
        }
        let max_modes = crate::guideway::MAX_MODES;
        if self.modes == 0 || self.modes * self.spans_per_beam() > max_modes {
            return Err(ConfigError::Invalid {
                key: "guideway.modes".into(),
                value: self.modes.to_string(),
                reason: format!(
                    "must be at least 1, and modes × spans per beam at most {max_modes}"
                ),
            });
        }
        Ok(())
    }
}

/// Kind of rail irregularity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum IrregularityKind {
    /// A perfect rail (the default).
    #[default]
    None,
    /// p = amplitude · sin(2πx/wavelength).
    Sine,
    /// Every other span `step_m` lower: a step at every joint.
    JointStep,
    /// A seeded random profile of the vertical PSD (docs/GUIDEWAY-MODEL.md).
    Random,
}

/// Track grade of a random profile: the PSD's A_v.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TrackGrade {
    /// A_v = 4.032·10⁻⁷ m·rad (good track; the default).
    #[default]
    Low,
    /// A_v = 1.080·10⁻⁶ m·rad (poor track).
    High,
}

/// `[irregularity]`: the rail's deviation p(x) from its design line (downward positive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IrregularitySection {
    /// Kind (default `none`).
    pub kind: IrregularityKind,
    /// Sine amplitude  [m] (default 0.001).
    pub amplitude_m: f64,
    /// Sine wavelength  [m] (default 20).
    pub wavelength_m: f64,
    /// Joint step  [m] (default 0.0005).
    pub step_m: f64,
    /// Grade of a random profile (default `low`).
    pub grade: TrackGrade,
    /// A_v given directly  [m·rad] (instead of the grade).
    pub a_v_m_rad: Option<f64>,
    /// Shortest wavelength of a random profile  [m] (default 1: shorter ones are filtered by
    /// the magnet's pole length and, at 300 m/s, last fewer than 400 ticks of 10 µs).
    pub min_wavelength_m: f64,
    /// Longest wavelength  [m] (default 100).
    pub max_wavelength_m: f64,
    /// Number of cosines (log-spaced bins; default 400).
    pub components: usize,
    /// Seed of the phases (default 1).
    pub seed: u64,
}

impl Default for IrregularitySection {
    fn default() -> Self {
        Self {
            kind: IrregularityKind::None,
            amplitude_m: 0.001,
            wavelength_m: 20.0,
            step_m: 0.0005,
            grade: TrackGrade::Low,
            a_v_m_rad: None,
            min_wavelength_m: 1.0,
            max_wavelength_m: 100.0,
            components: 400,
            seed: 1,
        }
    }
}

/// Most cosines of a random profile.
pub const MAX_IRREGULARITY_COMPONENTS: usize = 100_000;

impl IrregularitySection {
    /// A_v of the profile  [m·rad].
    pub fn a_v(&self) -> f64 {
        self.a_v_m_rad.unwrap_or(match self.grade {
            TrackGrade::Low => crate::irregularity::A_V_LOW,
            TrackGrade::High => crate::irregularity::A_V_HIGH,
        })
    }

    /// The profile over a guideway of `span_m` spans.
    pub fn profile(&self, span_m: f64) -> crate::irregularity::Profile {
        use crate::irregularity::Profile;
        match self.kind {
            IrregularityKind::None => Profile::Flat,
            IrregularityKind::Sine => Profile::sine(self.amplitude_m, self.wavelength_m),
            IrregularityKind::JointStep => Profile::JointSteps {
                span_m,
                height_m: self.step_m,
            },
            IrregularityKind::Random => Profile::random(
                self.a_v(),
                self.min_wavelength_m,
                self.max_wavelength_m,
                self.components,
                self.seed,
            ),
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        for (key, v) in [
            ("irregularity.amplitude_m", self.amplitude_m),
            ("irregularity.step_m", self.step_m),
        ] {
            finite(key, v)?;
        }
        for (key, v) in [
            ("irregularity.wavelength_m", self.wavelength_m),
            ("irregularity.min_wavelength_m", self.min_wavelength_m),
            ("irregularity.max_wavelength_m", self.max_wavelength_m),
        ] {
            finite(key, v)?;
            if v <= 0.0 {
                return Err(invalid(key, v, "must be greater than zero"));
            }
        }
        if let Some(a) = self.a_v_m_rad {
            finite("irregularity.a_v_m_rad", a)?;
            if a < 0.0 {
                return Err(invalid("irregularity.a_v_m_rad", a, "must not be negative"));
            }
        }
        if self.max_wavelength_m <= self.min_wavelength_m {
            return Err(invalid(
                "irregularity.max_wavelength_m",
                self.max_wavelength_m,
                "must exceed irregularity.min_wavelength_m",
            ));
        }
        if self.components == 0 || self.components > MAX_IRREGULARITY_COMPONENTS {
            return Err(ConfigError::Invalid {
                key: "irregularity.components".into(),
                value: self.components.to_string(),
                reason: format!("must be 1 to {MAX_IRREGULARITY_COMPONENTS}"),
            });
        }
        Ok(())
    }
}

/// `[controller]`: u = u₀ + K_p e + K_d ė + K_i ∫e dt.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSection {
    /// Proportional gain K_p  [V/m] (default 20 000).
    pub kp: f64,
    /// Derivative gain K_d  [V·s/m] (default 28 000).
    pub kd: f64,
    /// Integral gain K_i  [V/(m·s)] (default 0).
    pub ki: f64,
    /// Measured signal (default `gap`).
    pub feedback: Feedback,
    /// Optional symmetric limit |u| ≤ voltage_limit_v  [V]; the integrator stops winding up
    /// while the limit holds the output.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub voltage_limit_v: Option<f64>,
    /// Sampling period of a digital controller  [ticks] (default 1): the controller samples
    /// its input at every `period_ticks`-th tick (k ≡ 0 mod n) and holds its output in between
    /// (zero-order hold); its integrator steps by n·h per sample.
    pub period_ticks: u64,
}

/// Largest controller period accepted  [ticks].
pub const MAX_CONTROLLER_PERIOD_TICKS: u64 = 1_000_000;

impl Default for ControllerSection {
    fn default() -> Self {
        Self {
            kp: 20_000.0,
            kd: 28_000.0,
            ki: 0.0,
            feedback: Feedback::Gap,
            voltage_limit_v: None,
            period_ticks: 1,
        }
    }
}

/// `[initial]`: the state at t = 0; every key defaults to the equilibrium.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct InitialSection {
    /// Air gap δ(0)  [m] (default δ₀).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gap_m: Option<f64>,
    /// Gap rate δ̇(0)  [m/s] (default 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gap_rate_m_s: Option<f64>,
    /// Coil current i(0)  [A] (default i₀).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub current_a: Option<f64>,
    /// Beam deflection w(0)  [m] (coupled only; default w*).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deflection_m: Option<f64>,
    /// Beam deflection rate ẇ(0)  [m/s] (coupled only; default 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deflection_rate_m_s: Option<f64>,
}

/// `[sim]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSection {
    /// Co-simulation tick h  [s] (default 10 µs).
    pub tick_s: f64,
    /// Simulated duration  [s] (default 10).
    pub duration_s: f64,
    /// Gravity g  [m/s²] (default 9.81).
    pub gravity_m_s2: f64,
    /// RK4 substeps per tick in the plant and track (default 1).
    pub substeps: u32,
    /// Gap beyond which the vehicle counts as fallen away  [m] (default 4 δ₀).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gap_limit_m: Option<f64>,
    /// Relative tolerance of the reference integrator (default 1e-10).
    pub rtol: f64,
    /// Seed for everything random in a run (default 0).
    pub seed: u64,
}

impl Default for SimSection {
    fn default() -> Self {
        Self {
            tick_s: 1e-5,
            duration_s: 10.0,
            gravity_m_s2: 9.81,
            substeps: 1,
            gap_limit_m: None,
            rtol: 1e-10,
            seed: 0,
        }
    }
}

/// `[latency]`: injected latency per link (see `latency`). A delay is given in ticks
/// (`actuator_ticks`) or in seconds that must be a whole number of ticks (`actuator_s`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct LatencySection {
    /// plant → controller delay  [ticks].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_ticks: Option<u64>,
    /// plant → controller delay  [s].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_s: Option<f64>,
    /// plant → controller jitter: extra 0..=J ticks, order preserved.
    pub sensor_jitter_ticks: u64,
    /// plant → controller drop probability.
    pub sensor_drop: f64,
    /// Standard deviation of Gaussian noise on the measured gap  [m].
    pub sensor_noise_m: f64,
    /// controller → plant delay  [ticks].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actuator_ticks: Option<u64>,
    /// controller → plant delay  [s].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actuator_s: Option<f64>,
    /// controller → plant jitter  [ticks].
    pub actuator_jitter_ticks: u64,
    /// controller → plant drop probability.
    pub actuator_drop: f64,
    /// plant → track delay  [ticks].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub force_ticks: Option<u64>,
    /// plant → track delay  [s].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub force_s: Option<f64>,
    /// plant → track jitter  [ticks].
    pub force_jitter_ticks: u64,
    /// plant → track drop probability.
    pub force_drop: f64,
    /// track → plant delay  [ticks].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deflection_ticks: Option<u64>,
    /// track → plant delay  [s].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deflection_s: Option<f64>,
    /// track → plant jitter  [ticks].
    pub deflection_jitter_ticks: u64,
    /// track → plant drop probability.
    pub deflection_drop: f64,
    /// Latency on any link of the graph, by consumer and topic (`[[latency.link]]`); an entry
    /// replaces what the named keys above set on the same link.
    #[serde(rename = "link", skip_serializing_if = "Vec::is_empty")]
    pub links: Vec<LinkLatency>,
}

/// One `[[latency.link]]` entry: the latency on the link into block `to` on `topic`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct LinkLatency {
    /// Consuming block instance (`controller`, `plant`, `track`, …).
    pub to: String,
    /// Topic of the link (`/plant/sensor`, …).
    pub topic: String,
    /// Fixed delay  [ticks].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delay_ticks: Option<u64>,
    /// Fixed delay  [s] (a whole number of ticks).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delay_s: Option<f64>,
    /// Extra random delay 0..=J  [ticks], order preserved.
    pub jitter_ticks: u64,
    /// Drop probability (the consumer holds the last sample).
    pub drop: f64,
    /// Standard deviation of Gaussian noise on the gap (sensor samples only)  [m].
    pub noise_m: f64,
}

/// Largest delay + jitter of a link  [ticks].
pub const MAX_LATENCY_TICKS: u64 = 1_000_000;

/// `[processes]`: which block instances of a co-simulation share one process (every other
/// instance runs in its own). A process runs its blocks in the schedule's order in one thread;
/// the recorded bytes are the same however the blocks are grouped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessesSection {
    /// Groups of instance names of one block type (`[["controller/1", "controller/2"]]`;
    /// `"controller/*"` names every instance of the type).
    pub groups: Vec<Vec<String>>,
}

/// `[placement]`: which host runs which node process. Empty (the default): every node on the
/// host of `emslev run`. Links between two nodes of one host stay on iceoryx2; a link between
/// hosts goes over Zenoh, each end's node speaking Zenoh for that port.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlacementSection {
    /// Name of the host `emslev run` runs on, with the recorder and every node not placed.
    pub launcher: String,
    /// Node processes placed by name (an instance such as `controller` or `controller/2`, or
    /// a `[processes]` group's name `controller/1+controller/2`).
    pub nodes: std::collections::BTreeMap<String, NodePlacement>,
    /// Hosts by name: where each host's `emslev agent` listens (a host without one has its
    /// nodes started by hand: `emslev run` prints their command lines).
    pub hosts: std::collections::BTreeMap<String, HostPlacement>,
}

/// One host of a placed run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostPlacement {
    /// The Zenoh endpoint `emslev agent --listen` listens on there, `tcp/ADDRESS:PORT`:
    /// `emslev run` asks it to start the nodes placed on the host.
    pub agent: String,
}

/// Where one node process runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodePlacement {
    /// Host name (any name; nodes with the same name share a host and iceoryx2).
    pub host: String,
    /// The Zenoh endpoint this node listens on, `tcp/ADDRESS:PORT` (the nodes of other hosts
    /// connect to it).
    pub endpoint: String,
    /// The endpoint the other hosts connect to when it is not `endpoint` (a relay, a NAT or a
    /// tunnel in between); by default `endpoint`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub connect: Option<String>,
}

impl NodePlacement {
    /// The endpoint the nodes of other hosts connect to.
    pub fn reach(&self) -> &str {
        self.connect.as_deref().unwrap_or(&self.endpoint)
    }
}

/// The launcher's host name when `[placement]` does not name it.
pub const DEFAULT_LAUNCHER_HOST: &str = "local";

impl Default for PlacementSection {
    fn default() -> Self {
        Self {
            launcher: DEFAULT_LAUNCHER_HOST.into(),
            nodes: Default::default(),
            hosts: Default::default(),
        }
    }
}

impl PlacementSection {
    /// Whether the section is the default one (nothing placed; not written out).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Whether some node runs on another host than the launcher's.
    pub fn is_distributed(&self) -> bool {
        self.nodes.values().any(|n| n.host != self.launcher)
    }

    /// The host of a node process named `name` (or of one of its instances).
    pub fn host_of<'a>(&'a self, names: &[&str]) -> &'a str {
        names
            .iter()
            .find_map(|n| self.nodes.get(*n))
            .map_or(self.launcher.as_str(), |p| p.host.as_str())
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let host_ok = |h: &str| {
            !h.is_empty()
                && h.len() <= 64
                && h.chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        };
        if !host_ok(&self.launcher) {
            return Err(ConfigError::Invalid {
                key: "placement.launcher".into(),
                value: format!("{:?}", self.launcher),
                reason: "a host name is 1 to 64 letters, digits, `-`, `_` or `.`".into(),
            });
        }
        let mut seen = std::collections::BTreeMap::new();
        for (name, n) in &self.nodes {
            if !host_ok(&n.host) {
                return Err(ConfigError::Invalid {
                    key: format!("placement.nodes.{name}.host"),
                    value: format!("{:?}", n.host),
                    reason: "a host name is 1 to 64 letters, digits, `-`, `_` or `.`".into(),
                });
            }
            check_endpoint(&n.endpoint).map_err(|reason| ConfigError::Invalid {
                key: format!("placement.nodes.{name}.endpoint"),
                value: format!("{:?}", n.endpoint),
                reason,
            })?;
            if let Some(other) = seen.insert(n.endpoint.clone(), name.clone()) {
                return Err(ConfigError::Invalid {
                    key: format!("placement.nodes.{name}.endpoint"),
                    value: format!("{:?}", n.endpoint),
                    reason: format!("{other} listens there already: every node has its own"),
                });
            }
            if let Some(c) = &n.connect {
                check_endpoint(c).map_err(|reason| ConfigError::Invalid {
                    key: format!("placement.nodes.{name}.connect"),
                    value: format!("{c:?}"),
                    reason,
                })?;
            }
        }
        for (host, h) in &self.hosts {
            let key = format!("placement.hosts.{host}.agent");
            if !host_ok(host) {
                return Err(ConfigError::Invalid {
                    key,
                    value: format!("{host:?}"),
                    reason: "a host name is 1 to 64 letters, digits, `-`, `_` or `.`".into(),
                });
            }
            let invalid = |reason: String| ConfigError::Invalid {
                key: key.clone(),
                value: format!("{:?}", h.agent),
                reason,
            };
            check_endpoint(&h.agent).map_err(&invalid)?;
            if *host == self.launcher {
                return Err(invalid(format!(
                    "{host} is the launcher's host: emslev run starts its nodes itself"
                )));
            }
            if !self.nodes.values().any(|n| n.host == *host) {
                return Err(invalid(format!("no node is placed on host {host}")));
            }
            if let Some(other) = seen.get(&h.agent) {
                return Err(invalid(format!(
                    "{other} listens there: the agent needs an endpoint of its own"
                )));
            }
        }
        Ok(())
    }
}

/// Checks a Zenoh TCP endpoint `tcp/HOST:PORT` (an IPv4 or IPv6 address or a host name).
pub fn check_endpoint(e: &str) -> Result<(), String> {
    let Some(rest) = e.strip_prefix("tcp/") else {
        return Err("must be tcp/ADDRESS:PORT (Zenoh over TCP)".into());
    };
    let Some((host, port)) = rest.rsplit_once(':') else {
        return Err("must be tcp/ADDRESS:PORT (no port given)".into());
    };
    match port.parse::<u16>() {
        Ok(p) if p > 0 => {}
        _ => return Err(format!("port `{port}` must be 1 to 65535")),
    }
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let ok = host.parse::<std::net::IpAddr>().is_ok()
        || (!host.is_empty()
            && host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '.')));
    if ok {
        Ok(())
    } else {
        Err(format!("`{host}` is no address or host name"))
    }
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
    /// `[processes]`
    pub processes: ProcessesSection,
    /// `[placement]`
    #[serde(skip_serializing_if = "PlacementSection::is_default")]
    pub placement: PlacementSection,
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
    "processes",
    "placement",
];

impl Scenario {
    /// Reads a scenario file (or the defaults when `path` is `None`) and applies overrides.
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Self, ConfigError> {
        let (text, origin) = match path {
            Some(p) => (
                emslev_sys::read::read_text(p, emslev_sys::Kind::SCENARIO)?,
                p.display().to_string(),
            ),
            None => (String::new(), "(defaults)".to_string()),
        };
        Self::from_toml_str(&text, &origin, overrides)
    }

    /// Parses TOML text, merges overrides, deserialises and validates.
    pub fn from_toml_str(
        text: &str,
        origin: &str,
        overrides: &[String],
    ) -> Result<Self, ConfigError> {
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
            apply_override(&mut table, o)?;
        }
        let scenario: Scenario = serde_path_to_error::deserialize(toml::Value::Table(table))
            .map_err(|e| {
                let key = e.path().to_string();
                ConfigError::Schema {
                    key: if key == "." {
                        "(top level)".into()
                    } else {
                        key
                    },
                    reason: plain_words(e.inner().message()),
                }
            })?;
        scenario.validate()?;
        Ok(scenario)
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
        self.placement.validate()?;
        if self.model.kind == ModelKind::Guideway {
            self.validate_guideway_run()?;
        }
        self.validate_latency()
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
        let loads =
            crate::body::static_shares(offsets, self.vehicle.mass_kg * self.sim.gravity_m_s2);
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

fn invalid(key: &str, v: f64, reason: &str) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        value: short_number(v),
        reason: reason.to_string(),
    }
}

/// Applies one `section.key=value` override to the TOML tree. The value is parsed as a TOML
/// value (`12000`, `1.5e-5`, `true`, `"gap"`); a bare word that is not TOML is taken as a
/// string, so `--set model.kind=coupled` works without quotes.
fn apply_override(table: &mut toml::Table, text: &str) -> Result<(), ConfigError> {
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
    if key.is_empty() || key.contains('.') {
        return Err(bad("expected exactly one section and one key"));
    }
    if !SECTIONS.contains(&section) {
        return Err(ConfigError::Schema {
            key: path.to_string(),
            reason: format!(
                "unknown section `{section}`, expected one of {}",
                SECTIONS.join(", ")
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
    let sec = entry.as_table_mut().ok_or_else(|| ConfigError::Schema {
        key: section.to_string(),
        reason: "is not a table".into(),
    })?;
    sec.insert(key.to_string(), value);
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
