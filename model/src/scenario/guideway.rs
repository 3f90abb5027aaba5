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
    /// An endless line on supports every `span_m` (rigid, or the pillars of
    /// `pillar_stiffness_n_m`; the bed of `bed_stiffness_n_m2` beneath if given), run as a
    /// window of finite elements that moves with the vehicle (docs/GUIDEWAY-MODEL.md, "The
    /// moving window").
    Periodic,
    /// An endless line on the Kelvin bed of `bed_stiffness_n_m2` (no point supports), run as
    /// that moving window.
    Bed,
}

impl GuidewayLayout {
    /// An endless line run as a moving window (not modal spans).
    pub fn is_line(self) -> bool {
        matches!(self, Self::Periodic | Self::Bed)
    }
}

/// The beam theory of the guideway's spans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum GuidewayTheory {
    /// Bending only (the default).
    #[default]
    EulerBernoulli,
    /// Bending with shear deformation and rotary inertia (docs/GUIDEWAY-MODEL.md,
    /// "Timoshenko spans").
    Timoshenko,
}

/// `[guideway]`: the track as an Euler–Bernoulli (or Timoshenko) beam (docs/GUIDEWAY-MODEL.md). Its section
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
    /// Beam theory (default `euler-bernoulli`; `timoshenko` adds shear and rotary inertia).
    pub theory: GuidewayTheory,
    /// Poisson's ratio ν of the steel (default 0.3): G = E/(2(1+ν)) and Cowper's κ.
    pub poisson_ratio: f64,
    /// Shear coefficient κ (default Cowper's thin-walled tube, 2(1+ν)/(4+3ν)); the tube's
    /// wall carries the shear: S = κ G A_tube.
    pub shear_coefficient: Option<f64>,
    /// Shear stiffness κGA given directly  [N] (needed with `bending_stiffness_n_m2`).
    pub shear_stiffness_n: Option<f64>,
    /// Rotary inertia per metre ρI given directly  [kg·m] (needed with
    /// `bending_stiffness_n_m2`).
    pub rotary_inertia_kg_m: Option<f64>,
    /// A viscoelastic (Kelvin) bed under an infinite beam of this section: its stiffness per
    /// metre k  [N/m²] (`analyze bed`; docs/GUIDEWAY-MODEL.md, "A beam on a viscoelastic bed").
    pub bed_stiffness_n_m2: Option<f64>,
    /// The bed's damping per metre c  [N·s/m²] (default 0).
    pub bed_damping_n_s_m2: f64,
    /// Elastic pillars under the supports of the periodic line, stiffness k  [N/m] (default:
    /// rigid supports). `analyze guideway` and `analyze periodic` read it (docs/GUIDEWAY-MODEL.md,
    /// "A line on periodic supports"); runs keep rigid supports.
    pub pillar_stiffness_n_m: Option<f64>,
    /// The pillars' damping c  [N·s/m] (default 0; needs `pillar_stiffness_n_m`).
    pub pillar_damping_n_s_m: f64,
    /// The moving window's element length  [m] (`layout = "periodic"` or `"bed"`; default
    /// span_m/10 on supports, a fifth of the bed's length 1/β on a bed alone).
    pub element_m: Option<f64>,
    /// How far the moving window reaches ahead of the vehicle's centre and behind it  [m]
    /// (default 8 spans on supports, 20/β on a bed alone; its outer 40 % absorbs).
    pub window_m: Option<f64>,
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
            theory: GuidewayTheory::default(),
            poisson_ratio: 0.3,
            shear_coefficient: None,
            shear_stiffness_n: None,
            rotary_inertia_kg_m: None,
            bed_stiffness_n_m2: None,
            bed_damping_n_s_m2: 0.0,
            pillar_stiffness_n_m: None,
            pillar_damping_n_s_m: 0.0,
            element_m: None,
            window_m: None,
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

    /// The shear coefficient κ: given, or Cowper's for a thin-walled tube.
    pub fn kappa(&self) -> f64 {
        self.shear_coefficient.unwrap_or_else(|| {
            crate::guideway::timoshenko::thin_tube_shear_coefficient(self.poisson_ratio)
        })
    }

    /// The Timoshenko terms of the vertical bending whatever the theory (for comparisons):
    /// S = κGA_tube and J' = ρI from the geometry, or the keys given; `None` when EI is given
    /// directly without them.
    pub fn timoshenko_shear(&self) -> Option<crate::guideway::timoshenko::Shear> {
        let sec = self.geometry().section();
        let given = self.bending_stiffness_n_m2.is_some();
        let g = self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio));
        let s = self
            .shear_stiffness_n
            .or((!given).then(|| self.kappa() * g * sec.tube_area_m2))?;
        let j = self
            .rotary_inertia_kg_m
            .or((!given).then_some(self.density_kg_m3 * sec.inertia_m4))?;
        Some(crate::guideway::timoshenko::Shear {
            shear_stiffness_n: s,
            rotary_inertia_kg_m: j,
        })
    }

    /// The vertical bending's Timoshenko terms with `theory = "timoshenko"`, else `None`.
    pub fn shear(&self) -> Option<crate::guideway::timoshenko::Shear> {
        (self.theory == GuidewayTheory::Timoshenko)
            .then(|| self.timoshenko_shear())
            .flatten()
    }

    /// The lateral bending's: the same S (a round tube), J' = ρ I_z.
    pub fn lateral_shear(&self) -> Option<crate::guideway::timoshenko::Shear> {
        let s = self.shear()?;
        let iz = crate::guideway::lateral_inertia_m4(&self.geometry(), self.rail_lateral_offset_m);
        Some(crate::guideway::timoshenko::Shear {
            rotary_inertia_kg_m: self.density_kg_m3 * iz,
            ..s
        })
    }

    /// The beam on its bed (`bed_stiffness_n_m2` given), Euler–Bernoulli, this section's EI and m'.
    pub fn bed(&self) -> Option<crate::guideway::bed::Bed> {
        let (ei, m) = self.beam();
        Some(crate::guideway::bed::Bed {
            ei,
            mass_per_m: m,
            stiffness_n_m2: self.bed_stiffness_n_m2?,
            damping_n_s_m2: self.bed_damping_n_s_m2,
        })
    }

    /// The infinite line of this section on supports every `span_m` (rigid, or the pillars).
    pub fn periodic_line(&self) -> crate::guideway::periodic::PeriodicLine {
        use crate::guideway::periodic::{PeriodicLine, Support};
        let (ei, mass_per_m) = self.beam();
        PeriodicLine {
            ei,
            mass_per_m,
            span_m: self.span_m,
            support: match self.pillar_stiffness_n_m {
                None => Support::Rigid,
                Some(k) => Support::Pillar {
                    stiffness_n_m: k,
                    damping_n_s_m: self.pillar_damping_n_s_m,
                },
            },
        }
    }

    /// The lateral modes' damping ratio.
    pub fn lateral_damping(&self) -> f64 {
        self.lateral_damping_ratio.unwrap_or(self.damping_ratio)
    }

    /// Spans per beam of the layout (1 for simply supported).
    pub fn spans_per_beam(&self) -> usize {
        match self.layout {
            GuidewayLayout::SimplySupported | GuidewayLayout::Periodic | GuidewayLayout::Bed => 1,
            GuidewayLayout::Continuous => self.spans_per_beam,
        }
    }

    /// The endless line and its moving window (`layout = "periodic"` or `"bed"`; `None`
    /// otherwise).
    pub fn line(&self) -> Option<(crate::guideway::line::Line, crate::guideway::line::Window)> {
        use crate::guideway::line::{Line, Window};
        let bed = self.bed();
        let supports = match self.layout {
            GuidewayLayout::Periodic => Some((self.span_m, self.periodic_line().support)),
            GuidewayLayout::Bed => None,
            _ => return None,
        };
        let (ei, mp) = self.beam();
        let beta = bed.map(|b| b.beta_per_m());
        let element = self.element_m.unwrap_or(match (supports, beta) {
            (Some(_), _) => self.span_m / 10.0,
            (None, Some(b)) => 0.2 / b,
            (None, None) => 1.0,
        });
        let reach = self.window_m.unwrap_or(match (supports, beta) {
            (Some(_), _) => 8.0 * self.span_m,
            (None, Some(b)) => 20.0 / b,
            (None, None) => 240.0,
        });
        // The absorbing layers: four times m'ω_ref, ω_ref the bed's √(k/m') or the span's
        // first simply supported frequency, whichever is higher.
        let w_span = crate::guideway::simply_supported_omega(1, self.span_m, ei, mp);
        let w_bed = bed.map_or(0.0, |b| (b.stiffness_n_m2 / mp).sqrt());
        let reference = match supports {
            Some(_) => w_span.max(w_bed),
            None => w_bed,
        };
        Some((
            Line {
                ei,
                mass_per_m: mp,
                supports,
                bed: bed.map(|b| (b.stiffness_n_m2, b.damping_n_s_m2)),
                beam_damping: (self.damping_ratio, reference),
            },
            Window {
                element_m: element,
                ahead_m: reach,
                behind_m: reach,
                absorbing_m: 0.4 * reach,
                absorbing_n_s_m2: 4.0 * mp * reference,
            },
        ))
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
        self.validate_theory()?;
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
        self.validate_below_cutoff()
    }

    /// Timoshenko spans: the modes asked for must lie below the cutoff ω_c = √(S/J').
    fn validate_below_cutoff(&self) -> Result<(), ConfigError> {
        use crate::guideway::timoshenko as tm;
        let count = |ei: f64, m: f64, sh: &tm::Shear, n: usize| match self.layout {
            GuidewayLayout::SimplySupported | GuidewayLayout::Periodic | GuidewayLayout::Bed => {
                tm::simply_supported_modes(self.span_m, ei, m, sh, n).len()
            }
            GuidewayLayout::Continuous => {
                tm::continuous_count(self.spans_per_beam, self.span_m, ei, m, sh, n)
            }
        };
        let two_pi = 2.0 * std::f64::consts::PI;
        let (ei, m) = self.beam();
        if let Some(sh) = self.shear() {
            let have = count(ei, m, &sh, self.modes);
            if have < self.modes {
                return Err(ConfigError::Invalid {
                    key: "guideway.modes".into(),
                    value: self.modes.to_string(),
                    reason: format!(
                        "the Timoshenko spans have {have} modes per beam below the cutoff {:.1} Hz, where the second spectrum begins (docs/GUIDEWAY-MODEL.md, \"Timoshenko spans\"): at most {have}",
                        sh.cutoff_rad_s() / two_pi
                    ),
                });
            }
        }
        if let (Some(sh), true) = (self.lateral_shear(), self.lateral_modes > 0) {
            let (ei, m) = self.lateral_beam();
            let have = count(ei, m, &sh, self.lateral_modes);
            if have < self.lateral_modes {
                return Err(ConfigError::Invalid {
                    key: "guideway.lateral_modes".into(),
                    value: self.lateral_modes.to_string(),
                    reason: format!(
                        "the Timoshenko spans have {have} lateral modes per beam below the cutoff {:.1} Hz: at most {have}",
                        sh.cutoff_rad_s() / two_pi
                    ),
                });
            }
        }
        Ok(())
    }
}

impl GuidewaySection {
    fn validate_line(&self) -> Result<(), ConfigError> {
        for (key, v) in [
            ("guideway.element_m", self.element_m),
            ("guideway.window_m", self.window_m),
        ] {
            if let Some(v) = v {
                finite(key, v)?;
                if v <= 0.0 {
                    return Err(invalid(key, v, "must be greater than zero"));
                }
            }
        }
        let layout = match self.layout {
            GuidewayLayout::Periodic => "periodic",
            GuidewayLayout::Bed => "bed",
            _ => {
                for (key, given) in [
                    ("guideway.element_m", self.element_m),
                    ("guideway.window_m", self.window_m),
                ] {
                    if let Some(v) = given {
                        return Err(invalid(
                            key,
                            v,
                            "is the moving window's: it needs guideway.layout = \"periodic\" or \"bed\"",
                        ));
                    }
                }
                return Ok(());
            }
        };
        let refuse = |key: &str, value: String, what: &str| {
            ConfigError::Invalid {
            key: key.into(),
            value,
            reason: format!("{what} (guideway.layout = \"{layout}\" is an endless line of Euler–Bernoulli elements, not modal spans)"),
        }
        };
        if self.layout == GuidewayLayout::Bed && self.bed_stiffness_n_m2.is_none() {
            return Err(refuse(
                "guideway.bed_stiffness_n_m2",
                "missing".into(),
                "is needed: the line lies on the bed",
            ));
        }
        if self.theory == GuidewayTheory::Timoshenko {
            return Err(refuse(
                "guideway.theory",
                "timoshenko".into(),
                "is not taken by the moving window",
            ));
        }
        if self.lateral_modes > 0 {
            return Err(refuse(
                "guideway.lateral_modes",
                self.lateral_modes.to_string(),
                "must be 0: the rails' lateral bending is modal",
            ));
        }
        if self.mode_mass_kg.is_some() || self.mode_stiffness_n_m.is_some() {
            return Err(refuse(
                "guideway.mode_mass_kg",
                "given".into(),
                "sets a span's first mode; the line has no modes",
            ));
        }
        if let Some((line, window)) = self.line() {
            crate::guideway::line::LineTrack::new(line, window, 1e-4, 0.0).map_err(|e| {
                ConfigError::Invalid {
                    key: "guideway.element_m".into(),
                    value: format!("{}", window.element_m),
                    reason: e.to_string(),
                }
            })?;
        }
        Ok(())
    }

    fn validate_theory(&self) -> Result<(), ConfigError> {
        if let Some(k) = self.bed_stiffness_n_m2 {
            finite("guideway.bed_stiffness_n_m2", k)?;
            if k <= 0.0 {
                return Err(invalid(
                    "guideway.bed_stiffness_n_m2",
                    k,
                    "must be greater than zero",
                ));
            }
        }
        finite("guideway.bed_damping_n_s_m2", self.bed_damping_n_s_m2)?;
        if self.bed_damping_n_s_m2 < 0.0 {
            return Err(invalid(
                "guideway.bed_damping_n_s_m2",
                self.bed_damping_n_s_m2,
                "must not be negative",
            ));
        }
        if let Some(k) = self.pillar_stiffness_n_m {
            finite("guideway.pillar_stiffness_n_m", k)?;
            if k <= 0.0 {
                return Err(invalid(
                    "guideway.pillar_stiffness_n_m",
                    k,
                    "must be greater than zero (leave it out for rigid supports)",
                ));
            }
        }
        finite("guideway.pillar_damping_n_s_m", self.pillar_damping_n_s_m)?;
        if self.pillar_damping_n_s_m < 0.0 {
            return Err(invalid(
                "guideway.pillar_damping_n_s_m",
                self.pillar_damping_n_s_m,
                "must not be negative",
            ));
        }
        if self.pillar_damping_n_s_m > 0.0 && self.pillar_stiffness_n_m.is_none() {
            return Err(invalid(
                "guideway.pillar_damping_n_s_m",
                self.pillar_damping_n_s_m,
                "needs guideway.pillar_stiffness_n_m: rigid supports do not move, so they do not damp",
            ));
        }
        self.validate_line()?;
        let nu = self.poisson_ratio;
        finite("guideway.poisson_ratio", nu)?;
        if !(nu > -1.0 && nu <= 0.5) {
            return Err(invalid(
                "guideway.poisson_ratio",
                nu,
                "must be above -1 and at most 0.5",
            ));
        }
        if let Some(k) = self.shear_coefficient {
            finite("guideway.shear_coefficient", k)?;
            if !(k > 0.0 && k <= 1.0) {
                return Err(invalid(
                    "guideway.shear_coefficient",
                    k,
                    "must be above 0 and at most 1 (a thin tube's is about 0.53)",
                ));
            }
        }
        if let Some(v) = self.shear_stiffness_n {
            finite("guideway.shear_stiffness_n", v)?;
            if v <= 0.0 {
                return Err(invalid(
                    "guideway.shear_stiffness_n",
                    v,
                    "must be greater than zero",
                ));
            }
        }
        if let Some(v) = self.rotary_inertia_kg_m {
            finite("guideway.rotary_inertia_kg_m", v)?;
            if v < 0.0 {
                return Err(invalid(
                    "guideway.rotary_inertia_kg_m",
                    v,
                    "must not be negative",
                ));
            }
        }
        if self.theory != GuidewayTheory::Timoshenko {
            return Ok(());
        }
        let refuse = |key: &str, reason: &str| ConfigError::Invalid {
            key: key.into(),
            value: "given".into(),
            reason: reason.into(),
        };
        if self.bending_stiffness_n_m2.is_some()
            && (self.shear_stiffness_n.is_none() || self.rotary_inertia_kg_m.is_none())
        {
            return Err(refuse(
                "guideway.bending_stiffness_n_m2",
                "with theory = \"timoshenko\" and EI given directly, give guideway.shear_stiffness_n and guideway.rotary_inertia_kg_m too (the geometry gives them otherwise)",
            ));
        }
        if self.mode_mass_kg.is_some() || self.mode_stiffness_n_m.is_some() {
            return Err(refuse(
                "guideway.mode_mass_kg",
                "the thesis's SDOF beam as one mode is an Euler–Bernoulli stand-in: not with theory = \"timoshenko\"",
            ));
        }
        if self.lateral_modes > 0 && self.lateral_bending_stiffness_n_m2.is_some() {
            return Err(refuse(
                "guideway.lateral_bending_stiffness_n_m2",
                "with theory = \"timoshenko\" the lateral modes take their rotary inertia from the geometry's I_z: leave the lateral EI to the geometry",
            ));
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
