//! The guideway's sections: its layout, sections and modes (`[guideway]`) and the rail
//! irregularity (`[irregularity]`).

use super::*;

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
    /// Lateral bending modes per beam (default 0: the rails do not bend sideways). With
    /// `[guidance]` on the guideway model, the guidance and levitation magnets' lateral
    /// forces load the spans' lateral bending modes and every magnet sees the rails where
    /// they have bent to (docs/LATERAL-MODEL.md, "The spans' lateral bending").
    pub lateral_modes: usize,
    /// Lateral EI given directly  [N·m²] (instead of the geometry's, E I_z).
    pub lateral_bending_stiffness_n_m2: Option<f64>,
    /// Each rail's centroid offset e to the side of the tube's axis  [m] (default 0; the
    /// rails add 2(h b³/12 + b h e²) to the tube's I_z).
    pub rail_lateral_offset_m: f64,
    /// Modal damping ratio of the lateral modes (default `damping_ratio`).
    pub lateral_damping_ratio: Option<f64>,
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
            lateral_modes: 0,
            lateral_bending_stiffness_n_m2: None,
            rail_lateral_offset_m: 0.0,
            lateral_damping_ratio: None,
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

    /// (lateral EI  [N·m²], m'  [kg/m]): E I_z of the tube and both rails at
    /// `rail_lateral_offset_m` to the side (or `lateral_bending_stiffness_n_m2`), with the
    /// vertical's mass per metre.
    pub fn lateral_beam(&self) -> (f64, f64) {
        let (_, m) = self.beam();
        let ei = self.lateral_bending_stiffness_n_m2.unwrap_or_else(|| {
            self.youngs_modulus_pa
                * crate::guideway::lateral_inertia_m4(&self.geometry(), self.rail_lateral_offset_m)
        });
        (ei, m)
    }

    /// The lateral modes' damping ratio.
    pub fn lateral_damping(&self) -> f64 {
        self.lateral_damping_ratio.unwrap_or(self.damping_ratio)
    }

    /// Spans per beam of the layout (1 for simply supported).
    pub fn spans_per_beam(&self) -> usize {
        match self.layout {
            GuidewayLayout::SimplySupported => 1,
            GuidewayLayout::Continuous => self.spans_per_beam,
        }
    }

    pub(super) fn validate(&self) -> Result<(), ConfigError> {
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
            ("guideway.rail_lateral_offset_m", self.rail_lateral_offset_m),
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
            (
                "guideway.lateral_bending_stiffness_n_m2",
                self.lateral_bending_stiffness_n_m2,
            ),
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
        if let Some(z) = self.lateral_damping_ratio {
            finite("guideway.lateral_damping_ratio", z)?;
            if !(0.0..1.0).contains(&z) {
                return Err(invalid(
                    "guideway.lateral_damping_ratio",
                    z,
                    "must be at least 0 and below 1 (an underdamped mode)",
                ));
            }
        }
        let max_modes = crate::guideway::MAX_MODES;
        if self.lateral_modes * self.spans_per_beam() > max_modes {
            return Err(ConfigError::Invalid {
                key: "guideway.lateral_modes".into(),
                value: self.lateral_modes.to_string(),
                reason: format!("lateral modes × spans per beam must be at most {max_modes}"),
            });
        }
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

    pub(super) fn validate(&self) -> Result<(), ConfigError> {
        for (key, v) in [
            ("irregularity.amplitude_m", self.amplitude_m),
            ("irregularity.step_m", self.step_m),
        ] {
            finite(key, v)?;
        }
        validate_band(
            "irregularity",
            self.wavelength_m,
            (self.min_wavelength_m, self.max_wavelength_m),
            ("a_v_m_rad", self.a_v_m_rad),
            self.components,
        )
    }
}

/// The checks a profile section's sine and random band share (`[irregularity]`,
/// `[alignment]`), keys named under `section`: wavelengths finite and above 0, the band the
/// right way round, the PSD's coefficient `coeff` (its key and value, when given) not
/// negative, 1 to [`MAX_IRREGULARITY_COMPONENTS`] cosines.
pub(super) fn validate_band(
    section: &str,
    wavelength_m: f64,
    (min_m, max_m): (f64, f64),
    coeff: (&str, Option<f64>),
    components: usize,
) -> Result<(), ConfigError> {
    let key = |k: &str| format!("{section}.{k}");
    for (k, v) in [
        ("wavelength_m", wavelength_m),
        ("min_wavelength_m", min_m),
        ("max_wavelength_m", max_m),
    ] {
        finite(&key(k), v)?;
        if v <= 0.0 {
            return Err(invalid(&key(k), v, "must be greater than zero"));
        }
    }
    if let (k, Some(a)) = coeff {
        finite(&key(k), a)?;
        if a < 0.0 {
            return Err(invalid(&key(k), a, "must not be negative"));
        }
    }
    if max_m <= min_m {
        return Err(invalid(
            &key("max_wavelength_m"),
            max_m,
            &format!("must exceed {}", key("min_wavelength_m")),
        ));
    }
    if components == 0 || components > MAX_IRREGULARITY_COMPONENTS {
        return Err(ConfigError::Invalid {
            key: key("components"),
            value: components.to_string(),
            reason: format!("must be 1 to {MAX_IRREGULARITY_COMPONENTS}"),
        });
    }
    Ok(())
}
