//! The scenario's physical sections: the model kind, the vehicle, the magnet, the SDOF track,
//! the controller, the initial state and the simulation settings.

use super::*;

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
pub(super) fn intern(name: &str) -> &'static str {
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

/// The bridge of a coil's chopper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Bridge {
    /// Four quadrants (an H bridge): either voltage at either current (the default).
    #[default]
    Full,
    /// The asymmetric half bridge of EMS choppers: either voltage while current flows, the
    /// current one way only (no negative voltage at i ≤ 0).
    Half,
}

/// `[actuator]`: the chopper that feeds every levitation coil (docs/ACTUATOR-MODEL.md). With
/// neither limit set (the default) the supply is ideal: the coil gets what the controller
/// commands, and the graph has no chopper block. `ideal = true` in the document (e.g.
/// `--set actuator.ideal=true`) drops a file's limits before this is read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorSection {
    /// DC-link voltage U_s: |u| ≤ supply_v  [V].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub supply_v: Option<f64>,
    /// Current limit I_max  [A]: at i ≥ I_max the chopper applies at most R·I_max.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub current_limit_a: Option<f64>,
    /// `full` (H bridge, the default) or `half` (current one way).
    pub bridge: Bridge,
    /// The inner current loop's proportional gain  [V/A] (with `controller.output =
    /// "current"`): u = R i* + K_p,i (i* − i) + K_i,i ∫(i* − i) dt.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub current_kp_v_per_a: Option<f64>,
    /// …and its integral gain  [V/(A·s)] (default 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub current_ki_v_per_a_s: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl ActuatorSection {
    /// Whether the coil has a chopper (a supply or current limit, or a half bridge).
    pub fn has_chopper(&self) -> bool {
        self.supply_v.is_some() || self.current_limit_a.is_some() || self.bridge != Bridge::Full
    }

    /// Whether the supply is ideal and there is no current loop (no actuator block: today's
    /// graph, today's records).
    pub fn is_ideal(&self) -> bool {
        !self.has_chopper() && self.current_kp_v_per_a.is_none() && self.current_ki_v_per_a_s == 0.0
    }
}

/// What the gap controller commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerOutput {
    /// The coil voltage (the thesis's law; the default).
    #[default]
    Voltage,
    /// The coil current, followed by an inner current loop (`[actuator]` current gains):
    /// the EMS cascade. The gains are then in A/m, A·s/m, A/(m·s).
    Current,
}

impl ControllerOutput {
    fn is_voltage(&self) -> bool {
        *self == Self::Voltage
    }
}

/// The gap controllers' law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerLaw {
    /// Each magnet's PD/PID on its own gap (thesis eq. 6.1, 9.2; the default).
    #[default]
    Pid,
    /// State feedback u = u₀ − K x̂ from an observer of the vehicle (guideway model;
    /// `[controller.lqr]`, gains from `emslev design lqr`).
    Lqr,
}

impl ControllerLaw {
    fn is_pid(&self) -> bool {
        *self == Self::Pid
    }
}

/// A feed-forward beside the gap law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Feedforward {
    /// None (the default).
    #[default]
    None,
    /// The voltage that makes each magnet follow the guideway's static deflection line under
    /// the vehicle's weight, computed ahead from the track's modes (guideway model).
    StaticDeflection,
}

impl Feedforward {
    fn is_none(&self) -> bool {
        *self == Self::None
    }
}

/// Which track the state feedback's design and observer model has under the magnets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LqrTrack {
    /// A rigid, straight rail (the default): the model holds the vehicle's body and coils;
    /// the guideway's motion is a disturbance the gaps show.
    #[default]
    Rigid,
    /// The guideway's modes of the beams under the standing vehicle (a standing vehicle only:
    /// at speed the beams under the magnets change).
    Flexible,
}

/// `[controller.lqr]`: the state feedback's gains and its observer's noise model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LqrSection {
    /// The design model's track (default `rigid`).
    pub track: LqrTrack,
    /// The design model's states, in the order of the gains' columns (as `emslev design lqr`
    /// writes them; checked against the model).
    pub states: Vec<String>,
    /// K: one row per magnet, one column per state  [V per state unit].
    pub gains: Vec<Vec<f64>>,
    /// The observer's gap noise (rms at its samples)  [m] (default 10 µm).
    pub gap_sigma_m: f64,
    /// The observer's gap-rate noise  [m/s] (default 1 mm/s).
    pub gap_rate_sigma_m_s: f64,
    /// The observer's current noise  [A] (default 0.1 A).
    pub current_sigma_a: f64,
    /// The force disturbance per magnet the observer expects, as a share of its static load
    /// (default 0.05).
    pub force_sigma_share: f64,
    /// The voltage disturbance per coil the observer expects (the chopper's ripple, the
    /// coil's heating), as a share of its equilibrium voltage (default 0.05).
    pub voltage_sigma_share: f64,
}

impl Default for LqrSection {
    fn default() -> Self {
        Self {
            track: LqrTrack::Rigid,
            states: Vec::new(),
            gains: Vec::new(),
            gap_sigma_m: 1e-5,
            gap_rate_sigma_m_s: 1e-3,
            current_sigma_a: 0.1,
            force_sigma_share: 0.05,
            voltage_sigma_share: 0.05,
        }
    }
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
    /// A vehicle as built: the magnets on modules (bogies) under a passenger cabin on a
    /// secondary suspension. Absent: one rigid body carries the magnets (`mass_kg` is the
    /// body's). Present: `mass_kg` and `pitch_inertia_kg_m2` are the cabin's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub modules: Option<ModulesSection>,
    /// Guideway model: the magnets' lateral places from the centre of mass, toward the right
    /// rail positive [m], one per entry of `magnets_m` (default unset: the body does not roll).
    /// Set (not all 0), the body rolls (φ, right side down positive) and magnet j sits at
    /// z + a_j θ + b_j φ (docs/GUIDEWAY-MODEL.md, "Roll").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub magnets_lateral_m: Option<Vec<f64>>,
    /// Guideway model: roll inertia I_x about the centre of mass [kg·m²] (with
    /// `magnets_lateral_m`; default: the body's mass shared out over its magnets, m Σ b_j² / n).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub roll_inertia_kg_m2: Option<f64>,
}

/// `[vehicle.modules]`: magnet modules (bogies), each a rigid body in heave and pitch carrying
/// the magnets nearest its centre, and the cabin resting on them on a spring and a damper per
/// support (docs/GUIDEWAY-MODEL.md, "A vehicle as built").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModulesSection {
    /// Module centres along the vehicle from the cabin's centre of mass, forward positive
    /// [m] (default `[-5, 5]`); each magnet of `vehicle.magnets_m` belongs to the nearest.
    pub centres_m: Vec<f64>,
    /// Mass of each module with its magnets  [kg] (default 2 000).
    pub mass_kg: f64,
    /// Pitch inertia of each module about its centre  [kg·m²] (default: its mass shared out
    /// over its magnets, m Σ a'² / n; none for a module of one magnet).
    pub pitch_inertia_kg_m2: Option<f64>,
    /// The cabin's supports on each module, from the module's centre, forward positive  [m]
    /// (default `[0]`: one support at its centre).
    pub supports_m: Vec<f64>,
    /// Secondary spring per support  [N/m] (default 2·10⁵: a 20 t cabin on 4 supports at 1 Hz).
    pub stiffness_n_m: f64,
    /// Secondary damper per support  [N·s/m] (default 2·10⁴).
    pub damping_n_s_m: f64,
}

impl Default for ModulesSection {
    fn default() -> Self {
        Self {
            centres_m: vec![-5.0, 5.0],
            mass_kg: 2000.0,
            pitch_inertia_kg_m2: None,
            supports_m: vec![0.0],
            stiffness_n_m: 2.0e5,
            damping_n_s_m: 2.0e4,
        }
    }
}

impl ModulesSection {
    fn validate(&self, v: &VehicleSection) -> Result<(), ConfigError> {
        let key = |k: &str| format!("vehicle.modules.{k}");
        if self.centres_m.is_empty() || self.centres_m.len() > MAX_MAGNETS {
            return Err(ConfigError::Invalid {
                key: key("centres_m"),
                value: format!("{} centres", self.centres_m.len()),
                reason: format!("must list 1 to {MAX_MAGNETS} module centres"),
            });
        }
        for &c in &self.centres_m {
            finite(&key("centres_m"), c)?;
        }
        if self.supports_m.is_empty() || self.supports_m.len() > 4 {
            return Err(ConfigError::Invalid {
                key: key("supports_m"),
                value: format!("{} supports", self.supports_m.len()),
                reason: "must list 1 to 4 supports per module".into(),
            });
        }
        for &s in &self.supports_m {
            finite(&key("supports_m"), s)?;
        }
        finite(&key("mass_kg"), self.mass_kg)?;
        if self.mass_kg <= 0.0 {
            return Err(invalid(
                &key("mass_kg"),
                self.mass_kg,
                "must be greater than zero",
            ));
        }
        if let Some(j) = self.pitch_inertia_kg_m2 {
            finite(&key("pitch_inertia_kg_m2"), j)?;
            if j <= 0.0 {
                return Err(invalid(
                    &key("pitch_inertia_kg_m2"),
                    j,
                    "must be greater than zero",
                ));
            }
        }
        finite(&key("stiffness_n_m"), self.stiffness_n_m)?;
        if self.stiffness_n_m <= 0.0 {
            return Err(invalid(
                &key("stiffness_n_m"),
                self.stiffness_n_m,
                "must be greater than zero (the springs carry the cabin)",
            ));
        }
        finite(&key("damping_n_s_m"), self.damping_n_s_m)?;
        if self.damping_n_s_m < 0.0 {
            return Err(invalid(
                &key("damping_n_s_m"),
                self.damping_n_s_m,
                "must not be negative",
            ));
        }
        if v.kind == VehicleKind::MovingForce {
            return Err(ConfigError::Invalid {
                key: "vehicle.modules".into(),
                value: "moving-force".into(),
                reason: "a moving force has no body to build of modules (vehicle.kind = \"levitated\" or \"sprung-mass\")".into(),
            });
        }
        // Centres, magnets and supports must carry the cabin and the modules without a moment.
        crate::body::module_layout(
            &v.magnets_m,
            &self.centres_m,
            &self.supports_m,
            v.mass_kg,
            self.mass_kg,
        )
        .map(|_| ())
        .map_err(|reason| ConfigError::Invalid {
            key: key("centres_m"),
            value: format!("{:?}", self.centres_m),
            reason,
        })
    }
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
            modules: None,
            magnets_lateral_m: None,
            roll_inertia_kg_m2: None,
        }
    }
}

impl VehicleSection {
    /// Each magnet's static share of the vehicle's weight under gravity `g`  [N] (the body's
    /// weight without moment; on modules, each module's weight with its share of the cabin's).
    pub fn magnet_loads_n(&self, g: f64) -> Vec<f64> {
        match &self.modules {
            None => crate::body::static_shares(&self.magnets_m, self.mass_kg * g),
            Some(m) => crate::body::module_layout(
                &self.magnets_m,
                &m.centres_m,
                &m.supports_m,
                self.mass_kg * g,
                m.mass_kg * g,
            )
            .map(|l| l.magnet_loads_n)
            .unwrap_or_else(|_| vec![0.0; self.magnets_m.len()]),
        }
    }

    /// The whole vehicle's mass: the body, or the cabin and its modules  [kg].
    pub fn total_mass_kg(&self) -> f64 {
        self.mass_kg
            + self
                .modules
                .as_ref()
                .map_or(0.0, |m| m.mass_kg * m.centres_m.len() as f64)
    }

    /// The body rolls: lateral places given and not all 0.
    pub fn rolls(&self) -> bool {
        self.magnets_lateral_m
            .as_ref()
            .is_some_and(|b| b.iter().any(|&x| x != 0.0))
    }

    fn validate_roll(&self) -> Result<(), ConfigError> {
        const KEY: &str = "vehicle.magnets_lateral_m";
        if let Some(i) = self.roll_inertia_kg_m2 {
            finite("vehicle.roll_inertia_kg_m2", i)?;
            if i <= 0.0 {
                return Err(invalid(
                    "vehicle.roll_inertia_kg_m2",
                    i,
                    "must be greater than zero",
                ));
            }
            if !self.rolls() {
                return Err(invalid(
                    "vehicle.roll_inertia_kg_m2",
                    i,
                    "the body rolls on magnets left and right of its centre: set vehicle.magnets_lateral_m too",
                ));
            }
        }
        let Some(b) = &self.magnets_lateral_m else {
            return Ok(());
        };
        if b.len() != self.magnets_m.len() {
            return Err(ConfigError::Invalid {
                key: KEY.into(),
                value: format!("{} places", b.len()),
                reason: format!(
                    "must give one lateral place per magnet of vehicle.magnets_m ({})",
                    self.magnets_m.len()
                ),
            });
        }
        for &x in b {
            finite(KEY, x)?;
            if x.abs() > 10.0 {
                return Err(invalid(
                    KEY,
                    x,
                    "must lie within 10 m of the centre of mass",
                ));
            }
        }
        if !self.rolls() {
            return Err(ConfigError::Invalid {
                key: KEY.into(),
                value: format!("{b:?}"),
                reason: "every magnet at the centre line: the body cannot roll on them (leave the key out for a body in heave and pitch)".into(),
            });
        }
        if self.modules.is_some() {
            return Err(ConfigError::Invalid {
                key: KEY.into(),
                value: format!("{b:?}"),
                reason: "a rolling body is one rigid body; with vehicle.modules (a cabin on magnet modules) it is not built".into(),
            });
        }
        if self.kind == VehicleKind::MovingForce {
            return Err(ConfigError::Invalid {
                key: KEY.into(),
                value: "moving-force".into(),
                reason: "a moving force has no body to roll (vehicle.kind = \"levitated\" or \"sprung-mass\")".into(),
            });
        }
        // The static shares (from the places along the body) must not roll it either.
        let shares = crate::body::static_shares(&self.magnets_m, 1.0);
        let moment: f64 = shares.iter().zip(b).map(|(s, x)| s * x).sum();
        let reach = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if moment.abs() > 1e-9 * reach {
            return Err(ConfigError::Invalid {
                key: KEY.into(),
                value: format!("{b:?}"),
                reason: format!(
                    "the magnets' shares of the weight would roll the body (Σ b_j F_j = {:.4} m times the weight): place them left and right of the centre of mass in balance",
                    moment
                ),
            });
        }
        Ok(())
    }

    pub(super) fn validate(&self) -> Result<(), ConfigError> {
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
        self.validate_roll()?;
        if let Some(m) = &self.modules {
            return m.validate(self);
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
    /// What it commands: `voltage` (default) or `current` (guideway model, with an inner
    /// current loop, `[actuator] current_kp_v_per_a`).
    #[serde(skip_serializing_if = "ControllerOutput::is_voltage")]
    pub output: ControllerOutput,
    /// Guideway model: gain K_v on the magnet's absolute vertical velocity ż_j (an
    /// accelerometer's integral: "skyhook" damping)  [V·s/m] (default 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub kv: f64,
    /// Guideway model: gain K_a on the magnet's absolute vertical acceleration z̈_j (an
    /// accelerometer; the controller differences ż_j over its sampling period)  [V·s²/m]
    /// (default 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub ka: f64,
    /// The law: `pid` (default) or `lqr` (state feedback with an observer, `[controller.lqr]`).
    #[serde(skip_serializing_if = "ControllerLaw::is_pid")]
    pub law: ControllerLaw,
    /// The state feedback (with `law = "lqr"`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lqr: Option<LqrSection>,
    /// A feed-forward added to every controller's voltage (default `none`).
    #[serde(skip_serializing_if = "Feedforward::is_none")]
    pub feedforward: Feedforward,
}

/// Largest controller period accepted  [ticks].
pub const MAX_CONTROLLER_PERIOD_TICKS: u64 = 1_000_000;

/// Most guidance pairs along one body (`guidance.pairs_at_m`).
pub const MAX_GUIDANCE_PAIRS: usize = 16;

impl Default for ControllerSection {
    fn default() -> Self {
        Self {
            kp: 20_000.0,
            kd: 28_000.0,
            ki: 0.0,
            feedback: Feedback::Gap,
            voltage_limit_v: None,
            period_ticks: 1,
            output: ControllerOutput::Voltage,
            kv: 0.0,
            ka: 0.0,
            law: ControllerLaw::Pid,
            lqr: None,
            feedforward: Feedforward::None,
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

/// `[guidance]`: one differential pair of lateral guidance magnets (left and right of the
/// vehicle, each pulling toward its own guidance rail) and its controller on the lateral
/// offset, Δu = K_p y + K_d ẏ + K_i ∫y (docs/LATERAL-MODEL.md). The defaults are a pair sized
/// for the thesis vehicle (not from the thesis, which has no guidance).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuidanceSection {
    /// Coil turns N [-] (default 400).
    pub turns: f64,
    /// Pole area A [m²] (default 0.1).
    pub pole_area_m2: f64,
    /// Coil resistance R [Ω] (default 4).
    pub resistance_ohm: f64,
    /// Nominal lateral gap s₀ of each magnet [m] (default 0.012).
    pub gap_m: f64,
    /// Bias current i₀ of both coils [A] (default 20).
    pub bias_current_a: f64,
    /// The body mass the pair guides [kg] (default: `vehicle.mass_kg`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mass_kg: Option<f64>,
    /// K_p on the lateral offset [V/m] (default 12 000).
    pub kp: f64,
    /// K_d [V·s/m] (default 5 000).
    pub kd: f64,
    /// K_i [V/(m·s)] (default 0).
    pub ki: f64,
    /// The guidance controller samples every n ticks and holds its output (default 1), as
    /// `controller.period_ticks` does for the levitation controller.
    pub period_ticks: u64,
    /// The levitation magnets' pole width w, the width of the rail heads under them [m]
    /// (default unset: the sway does not feel the levitation magnets). Set, a sway y pulls
    /// the levitation magnets back toward their rails and costs them lift (docs/LATERAL-MODEL.md,
    /// "The levitation magnet offset under its rail"): heave and sway interact.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lev_pole_width_m: Option<f64>,
    /// Each guidance coil's chopper supply U [V]: the coil voltage u₀ ∓ Δu is held within ±U
    /// (default unset: an ideal supply). It must exceed the bias voltage R i₀.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub supply_v: Option<f64>,
    /// The guidance magnets' length along the line ℓ [m] (default unset: a magnet sees the
    /// rails' alignment at one point). Set, each magnet's gap is the mean over its length:
    /// an alignment wave of wavenumber Ω is seen scaled by sin(Ωℓ/2)/(Ωℓ/2).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub magnet_length_m: Option<f64>,
    /// Several pairs along the body: their places from the body's centre, forward positive
    /// [m] (default unset: one pair, the body sways only). Set (two or more), the pairs hold
    /// one rigid body of mass `guidance.mass_kg` (shared equally) in sway and yaw, each pair
    /// with its own controller on its own offset from the rails at its place
    /// (docs/LATERAL-MODEL.md, "Several pairs: the body's yaw").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pairs_at_m: Option<Vec<f64>>,
    /// The body's yaw moment of inertia about its centre [kg·m²] (with `pairs_at_m`; default:
    /// each pair's share of the mass at its place, Σ (M/n) x_p²).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub yaw_inertia_kg_m2: Option<f64>,
    /// The guidance magnets' line of action above the body's centre of mass h_g [m] (with a
    /// rolling body, `vehicle.magnets_lateral_m`; default unset: 0, the guidance does not roll
    /// the body). Set, the guidance forces roll the body (moment h_g ΣF_y, the one pair's force
    /// scaled to the body as `vehicle.mass_kg / guidance.mass_kg` pairs) and its roll moves the
    /// guidance magnets sideways by h_g φ (docs/GUIDEWAY-MODEL.md, "Roll").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub roll_height_m: Option<f64>,
}

impl Default for GuidanceSection {
    fn default() -> Self {
        Self {
            turns: 400.0,
            pole_area_m2: 0.1,
            resistance_ohm: 4.0,
            gap_m: 0.012,
            bias_current_a: 20.0,
            mass_kg: None,
            kp: 12_000.0,
            kd: 5_000.0,
            ki: 0.0,
            period_ticks: 1,
            lev_pole_width_m: None,
            supply_v: None,
            magnet_length_m: None,
            pairs_at_m: None,
            yaw_inertia_kg_m2: None,
            roll_height_m: None,
        }
    }
}

/// `[curve]`: the line's horizontal curve (docs/LATERAL-MODEL.md, "Through a curve"): straight
/// track, a clothoid entry transition, a circular arc at full cant, an exit transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CurveSection {
    /// The arc's radius R [m] (default 5 000).
    pub radius_m: f64,
    /// The whole curve, both transitions and the arc [m] (default 1 500).
    pub length_m: f64,
    /// Each transition's length [m] (default 300).
    pub transition_m: f64,
    /// The arc's cant θ [rad] (default 0); the unbalanced lateral force is
    /// m (v²/R cos θ − g sin θ).
    pub cant_rad: f64,
    /// Straight track before the curve [m] (default 100).
    pub entry_m: f64,
}

impl Default for CurveSection {
    fn default() -> Self {
        Self {
            radius_m: 5_000.0,
            length_m: 1_500.0,
            transition_m: 300.0,
            cant_rad: 0.0,
            entry_m: 100.0,
        }
    }
}

impl CurveSection {
    /// The curve it describes.
    pub fn curve(&self) -> crate::curve::Curve {
        crate::curve::Curve {
            entry_m: self.entry_m,
            length_m: self.length_m,
            transition_m: self.transition_m,
            radius_m: self.radius_m,
            cant_rad: self.cant_rad,
        }
    }
}

/// `[gust]`: a lateral gust on the body, a constant force over an interval of the run
/// (`study curve`), positive toward the right (outer) rail.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GustSection {
    /// The force [N] (default 2 000).
    pub force_n: f64,
    /// When it starts, from the run's start [s] (default 1).
    pub start_s: f64,
    /// How long it blows [s] (default 0.5).
    pub duration_s: f64,
    /// Its centre of pressure ahead of the body's centre [m] (default 0): a yaw moment
    /// force × lever on a body held by several pairs (`guidance.pairs_at_m`).
    #[serde(skip_serializing_if = "is_zero")]
    pub lever_m: f64,
}

impl Default for GustSection {
    fn default() -> Self {
        Self {
            force_n: 2_000.0,
            start_s: 1.0,
            duration_s: 0.5,
            lever_m: 0.0,
        }
    }
}

impl GustSection {
    /// The gust it describes.
    pub fn gust(&self) -> crate::guidance::Gust {
        crate::guidance::Gust {
            force_n: self.force_n,
            start_s: self.start_s,
            duration_s: self.duration_s,
        }
    }
}

/// `[switch]`: a lane switch with no moving track parts (docs/LATERAL-MODEL.md, "A lane
/// switch"): over `length_m` from `at_m` the vehicle's route has a guidance rail on the side
/// it follows only; the other side's coils are off from `off_lead_m` before the stretch to
/// `on_lag_m` after it. The route's curvature (a branch) is `[curve]`'s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwitchSection {
    /// Where the one-sided stretch starts, from the run's start s = v t [m] (default 100).
    pub at_m: f64,
    /// The one-sided stretch's length [m] (default 60).
    pub length_m: f64,
    /// The side whose rail the vehicle follows: "right" or "left" (default "right").
    pub follow: crate::guidance::Side,
    /// How far before the stretch the other side's coils go off [m] (default 0).
    pub off_lead_m: f64,
    /// How far after the stretch they come back on [m] (default 0).
    pub on_lag_m: f64,
}

impl Default for SwitchSection {
    fn default() -> Self {
        Self {
            at_m: 100.0,
            length_m: 60.0,
            follow: crate::guidance::Side::Right,
            off_lead_m: 0.0,
            on_lag_m: 0.0,
        }
    }
}

impl SwitchSection {
    /// The switch it describes.
    pub fn switch(&self) -> crate::guidance::Switch {
        crate::guidance::Switch {
            at_m: self.at_m,
            length_m: self.length_m,
            follow: self.follow,
            off_lead_m: self.off_lead_m,
            on_lag_m: self.on_lag_m,
        }
    }
}

/// Kind of rail alignment (`[alignment]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum AlignmentKind {
    /// Straight rails (the default).
    #[default]
    None,
    /// r = amplitude · sin(2πs/wavelength).
    Sine,
    /// A seeded random profile of the alignment PSD (docs/LATERAL-MODEL.md).
    Random,
}

/// `[alignment]`: the guidance rails' lateral deviation r(s) from their design line, toward
/// the right rail positive (docs/LATERAL-MODEL.md, "The rails' alignment"); the body is at
/// s = v t from the run's start, like `[curve]` and `[switch]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlignmentSection {
    /// Kind (default `none`).
    pub kind: AlignmentKind,
    /// Sine amplitude [m] (default 0.001).
    pub amplitude_m: f64,
    /// Sine wavelength [m] (default 20).
    pub wavelength_m: f64,
    /// Grade of a random profile (default `low`: A_a = 2.119·10⁻⁷ m·rad; `high`:
    /// 6.125·10⁻⁷ m·rad).
    pub grade: TrackGrade,
    /// A_a given directly [m·rad] (instead of the grade).
    pub a_a_m_rad: Option<f64>,
    /// Shortest wavelength of a random profile [m] (default 1).
    pub min_wavelength_m: f64,
    /// Longest wavelength [m] (default 100).
    pub max_wavelength_m: f64,
    /// Number of cosines (log-spaced bins; default 400).
    pub components: usize,
    /// Seed of the phases (default 1).
    pub seed: u64,
}

impl Default for AlignmentSection {
    fn default() -> Self {
        Self {
            kind: AlignmentKind::None,
            amplitude_m: 0.001,
            wavelength_m: 20.0,
            grade: TrackGrade::Low,
            a_a_m_rad: None,
            min_wavelength_m: 1.0,
            max_wavelength_m: 100.0,
            components: 400,
            seed: 1,
        }
    }
}

impl AlignmentSection {
    /// A_a of a random profile [m·rad].
    pub fn a_a(&self) -> f64 {
        self.a_a_m_rad.unwrap_or(match self.grade {
            TrackGrade::Low => crate::alignment::A_A_LOW,
            TrackGrade::High => crate::alignment::A_A_HIGH,
        })
    }

    /// The profile r(s) (`None` for straight rails).
    pub fn profile(&self) -> Option<crate::irregularity::Profile> {
        use crate::irregularity::Profile;
        match self.kind {
            AlignmentKind::None => None,
            AlignmentKind::Sine => Some(Profile::sine(self.amplitude_m, self.wavelength_m)),
            AlignmentKind::Random => Some(Profile::random(
                self.a_a(),
                self.min_wavelength_m,
                self.max_wavelength_m,
                self.components,
                self.seed,
            )),
        }
    }
}
