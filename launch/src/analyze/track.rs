//! The guideway: its sections, modes and critical speeds, and the rail irregularity profile.

use super::*;

/// `emslev analyze guideway`.
pub(super) fn guideway(s: &Scenario, json_mode: bool, speeds: usize) -> Result<()> {
    use emslev_cosim::guideway::{
        continuous_modes, critical_speeds, rail_offset_for_inertia, simply_supported_omega,
    };
    let gw = &s.guideway;
    let geom = gw.geometry();
    let sec = geom.section();
    let given = gw.bending_stiffness_n_m2.is_some();
    let (ei, mp) = gw.beam();
    let l = gw.span_m;
    let two_pi = 2.0 * std::f64::consts::PI;
    let n = gw.modes;
    let ss: Vec<f64> = (1..=n)
        .map(|i| simply_supported_omega(i, l, ei, mp) / two_pi)
        .collect();
    // The layout's beams, or (simply supported) a continuous beam of spans_per_beam ≥ 2 spans
    // beside it for comparison.
    let k = match gw.layout {
        emslev_cosim::scenario::GuidewayLayout::Continuous => gw.spans_per_beam,
        _ => gw.spans_per_beam.max(2),
    };
    let cont = continuous_modes(k, l, ei, mp, n * k);
    let f1 = ss[0];
    // The critical speeds of the run's theory.
    let tim = timoshenko_side(gw, k, n);
    let f1_run = match (&tim, gw.theory) {
        (Some(t), emslev_cosim::scenario::GuidewayTheory::Timoshenko) => t.bending_hz[0],
        _ => f1,
    };
    let v = critical_speeds(f1_run, l, speeds);
    let periodic = PeriodicSummary::of(s, None, 3);
    // The thesis's arithmetic, recomputed from its own formulas (§3.1, eqs. 3.1–3.7).
    let sdof_k = 48.0 * ei / l.powi(3);
    let sdof_m = mp * 1.0;
    let sdof_f = (sdof_k / sdof_m).sqrt() / two_pi;
    let (b, h) = (gw.rail_width_m, gw.rail_height_m);
    let k_rail = 48.0 * gw.youngs_modulus_pa * (b * h.powi(3) / 12.0) / l.powi(3);
    let m_rail = b * h * gw.density_kg_m3;
    let c_beam = 2.0 * 0.005 * (k_rail * m_rail * l).sqrt();
    let c_tube =
        0.03 * sec.tube_area_m2 * l * 1.27 * (1.0 - gw.tube_wall_m / gw.tube_inner_radius_m);
    let c_eq = 2.0 * c_beam + c_tube;
    let c_eq_thesis = 2.0 * 32.2492 + 0.2250;
    let xi_eq = c_eq_thesis / (2.0 * (1.2892e8 * 1941.7f64).sqrt());
    let d_for_035 = rail_offset_for_inertia(&geom, 0.35);
    // The spans' lateral bending: the layout's modes of E I_z (a run bends them with
    // guideway.lateral_modes > 0; listed with the vertical's count otherwise).
    let (ei_z, _) = gw.lateral_beam();
    let lateral_hz: Vec<f64> = {
        let mut g = gw.clone();
        if g.lateral_modes == 0 {
            g.lateral_modes = gw.modes;
        }
        emslev_cosim::vehicle::TrackModes::lateral(&g)
            .map(|m| m.omega_rad_s.iter().map(|w| w / two_pi).collect())
            .unwrap_or_default()
    };
    let value = json!({
        "timoshenko": tim.as_ref().map(|t| t.json(&ss)),
        "periodic": periodic.json(),
        "theory": match gw.theory {
            emslev_cosim::scenario::GuidewayTheory::EulerBernoulli => "euler-bernoulli",
            emslev_cosim::scenario::GuidewayTheory::Timoshenko => "timoshenko",
        },
        "section": if given { Value::Null } else { serde_json::to_value(sec)? },
        "bending_stiffness_n_m2": ei,
        "mass_per_m_kg": mp,
        "span_m": l,
        "layout": match gw.layout {
            emslev_cosim::scenario::GuidewayLayout::SimplySupported => "simply-supported",
            emslev_cosim::scenario::GuidewayLayout::Continuous => "continuous",
            emslev_cosim::scenario::GuidewayLayout::Periodic => "periodic",
            emslev_cosim::scenario::GuidewayLayout::Bed => "bed",
        },
        "simply_supported_hz": ss,
        "continuous": {
            "spans_per_beam": k,
            "frequencies_hz": cont.iter().map(|m| m.frequency_hz()).collect::<Vec<_>>(),
            "beta_l": cont.iter().map(|m| m.beta_l()).collect::<Vec<_>>(),
        },
        "critical_speeds_m_s": v,
        "lateral": {
            "inertia_m4": emslev_cosim::guideway::lateral_inertia_m4(&geom, gw.rail_lateral_offset_m),
            "bending_stiffness_n_m2": ei_z,
            "given": gw.lateral_bending_stiffness_n_m2.is_some(),
            "rail_lateral_offset_m": gw.rail_lateral_offset_m,
            "frequencies_hz": lateral_hz,
            "modes_in_run": gw.lateral_modes,
            "damping_ratio": gw.lateral_damping(),
        },
        "thesis": {
            "sdof_stiffness_n_m": sdof_k,
            "sdof_mass_kg": sdof_m,
            "sdof_frequency_hz": sdof_f,
            "sdof_over_first_bending": sdof_f / f1,
            "c_beam_from_eq_3_4": c_beam,
            "c_beam_printed": 32.2492,
            "c_tube_from_eq_3_5": c_tube,
            "c_eq_from_its_parts": c_eq,
            "damping_ratio_from_eq_3_7_c_eq": xi_eq,
            "damping_ratio_printed": 0.01,
            "rail_offset_for_i_eq_0_35_m": d_for_035,
        },
    });
    print(json_mode, &value, || {
        let mut t = String::new();
        let list = |f: &[f64]| {
            f.iter()
                .map(|x| format!("{x:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        if given {
            t += &format!(
                "guideway: EI {ei:.5e} N·m², mass per metre {mp:.2} kg/m (given), span {l} m\n"
            );
        } else {
            t += &format!(
                "guideway: tube r {} m, wall {} m; two rails {} × {} m at {} m from the axis; E {:.4e} Pa, ρ {} kg/m³\n",
                geom.inner_radius_m, geom.wall_m, b, h, geom.rail_offset_m, geom.youngs_modulus_pa, geom.density_kg_m3
            );
            t += &format!(
                "  area        tube {:.6} m², rails {:.6} m² → mass per metre {:.2} kg/m\n  inertia     tube {:.5} m⁴, rails {:.5} m⁴ → I {:.5} m⁴, EI {:.5e} N·m²\n  span        {l} m\n",
                sec.tube_area_m2, sec.rail_area_m2, mp, sec.tube_inertia_m4, sec.rail_inertia_m4, sec.inertia_m4, ei
            );
        }
        t += &format!("simply supported span: f_n = {} Hz\n", list(&ss));
        t += &format!(
            "continuous over {k} spans: f = {} Hz (βL = {})\n",
            list(&cont.iter().map(|m| m.frequency_hz()).collect::<Vec<_>>()),
            list(&cont.iter().map(|m| m.beta_l()).collect::<Vec<_>>())
        );
        t += &format!(
            "lateral bending ({}): EI_z {ei_z:.5e} N·m², f = {} Hz, ζ {}; {}\n",
            if gw.lateral_bending_stiffness_n_m2.is_some() {
                "given".to_string()
            } else {
                format!(
                    "the tube and the rails {} m to the side: I_z {:.5} m⁴",
                    gw.rail_lateral_offset_m,
                    emslev_cosim::guideway::lateral_inertia_m4(&geom, gw.rail_lateral_offset_m)
                )
            },
            list(&lateral_hz),
            gw.lateral_damping(),
            if gw.lateral_modes == 0 {
                "a run keeps the rails straight (guideway.lateral_modes = 0)".to_string()
            } else {
                format!(
                    "a run bends them in {} modes per beam under the guidance forces",
                    gw.lateral_modes
                )
            }
        );
        match &tim {
            Some(tm) => t += &tm.text(&ss, k, gw.theory == emslev_cosim::scenario::GuidewayTheory::Timoshenko),
            None => t += "Timoshenko beside it: not computed (EI given directly: give guideway.shear_stiffness_n and guideway.rotary_inertia_kg_m)\n",
        }
        t += &format!(
            "critical speeds of a moving load, 2·f₁·L/i ({} f₁ {f1_run:.3} Hz):",
            if f1_run == f1 {
                "Euler–Bernoulli"
            } else {
                "Timoshenko"
            }
        );
        for (i, v) in v.iter().enumerate() {
            t += &format!("  i={} {:.1} m/s ({:.0} km/h)", i + 1, v, v * 3.6);
        }
        t += "\n";
        t += &periodic.text(speeds);
        t += "the thesis's arithmetic (§3.1), recomputed from its formulas:\n";
        t += &format!(
            "  SDOF beam: k_eq = 48EI/L³ = {sdof_k:.5e} N/m with M_eq = m' × 1 m = {sdof_m:.1} kg (eq. 3.1, l = 1 m, not a modal mass) → {sdof_f:.2} Hz, {:.2} × the span's first bending frequency {f1:.2} Hz\n",
            sdof_f / f1
        );
        t += &format!(
            "  c_beam (eq. 3.4) = 2·0.005·√(k_rail·M_rail·L) = {c_beam:.4} N·s/m; the thesis prints 32.2492\n  c_tube (eq. 3.5) = {c_tube:.4} N·s/m (printed 0.2250); c_eq = 2 c_beam + c_tube = {c_eq:.4} N·s/m\n"
        );
        t += &format!(
            "  ξ_eq: its own c_eq = 64.7234 N·s/m gives c_eq/(2√(k_eq M_eq)) = {xi_eq:.3e}; the thesis takes 0.01 (eq. 3.7 adds two damping ratios instead)\n"
        );
        t += &format!(
            "  I_eq: the rails' offset d is not stated; I_eq = 0.35 m⁴ (eq. 3.2) needs d = {} m, k_eq = 1.2892e8 N/m (eq. 3.3) needs 0.866 m (the default)\n",
            d_for_035.map_or("-".into(), |d| format!("{d:.4}"))
        );
        t
    })
}

/// The Timoshenko beam beside the Euler–Bernoulli one in `analyze guideway`.
struct TimoshenkoSide {
    shear: emslev_cosim::guideway::timoshenko::Shear,
    kappa: Option<f64>,
    shear_modulus_pa: f64,
    /// Bending branch per n = 1…N  [Hz].
    bending_hz: Vec<f64>,
    /// The span's modes below the cutoff, at most N  [Hz].
    below: usize,
    continuous_hz: Vec<f64>,
    cutoff_hz: f64,
    span_1pct: Option<f64>,
    span_5pct: Option<f64>,
    span_m: f64,
}

fn timoshenko_side(
    gw: &emslev_cosim::scenario::GuidewaySection,
    k: usize,
    n: usize,
) -> Option<TimoshenkoSide> {
    use emslev_cosim::guideway::timoshenko as tm;
    let sh = gw.timoshenko_shear()?;
    let (ei, mp) = gw.beam();
    let l = gw.span_m;
    let two_pi = 2.0 * std::f64::consts::PI;
    Some(TimoshenkoSide {
        shear: sh,
        kappa: gw.shear_stiffness_n.is_none().then(|| gw.kappa()),
        shear_modulus_pa: gw.youngs_modulus_pa / (2.0 * (1.0 + gw.poisson_ratio)),
        bending_hz: (1..=n)
            .map(|i| tm::simply_supported_omegas(i, l, ei, mp, &sh)[0] / two_pi)
            .collect(),
        below: tm::simply_supported_modes(l, ei, mp, &sh, n).len(),
        continuous_hz: tm::continuous_modes(k, l, ei, mp, &sh, n * k)
            .iter()
            .map(|m| m.frequency_hz())
            .collect(),
        cutoff_hz: sh.cutoff_rad_s() / two_pi,
        span_1pct: tm::span_where_shear_matters(ei, mp, &sh, 0.01),
        span_5pct: tm::span_where_shear_matters(ei, mp, &sh, 0.05),
        span_m: l,
    })
}

impl TimoshenkoSide {
    fn json(&self, eb: &[f64]) -> Value {
        json!({
            "shear_coefficient": self.kappa,
            "shear_modulus_pa": self.shear_modulus_pa,
            "shear_stiffness_n": self.shear.shear_stiffness_n,
            "rotary_inertia_kg_m": self.shear.rotary_inertia_kg_m,
            "cutoff_hz": self.cutoff_hz,
            "simply_supported_bending_hz": self.bending_hz,
            "ratio_to_euler_bernoulli": self.bending_hz.iter().zip(eb).map(|(t, e)| t / e).collect::<Vec<_>>(),
            "simply_supported_below_cutoff": self.below,
            "continuous_hz": self.continuous_hz,
            "span_below_which_1pct_m": self.span_1pct,
            "span_below_which_5pct_m": self.span_5pct,
        })
    }

    fn text(&self, eb: &[f64], k: usize, in_run: bool) -> String {
        let list = |f: &mut dyn Iterator<Item = String>| f.collect::<Vec<_>>().join(", ");
        let mut t = format!(
            "Timoshenko beside it ({}): S = κGA {:.4e} N{}, ρI {:.1} kg·m; second spectrum from {:.1} Hz\n",
            if in_run { "the theory of a run: guideway.theory = \"timoshenko\"" } else { "a run keeps Euler–Bernoulli; guideway.theory = \"timoshenko\" takes this" },
            self.shear.shear_stiffness_n,
            self.kappa.map_or(" (given)".to_string(), |k| format!(
                " (κ {k:.4}, G {:.4e} Pa, the tube's wall area)",
                self.shear_modulus_pa
            )),
            self.shear.rotary_inertia_kg_m,
            self.cutoff_hz
        );
        t += "  simply supported span, mode n: Euler–Bernoulli Hz → Timoshenko Hz (ratio)\n   ";
        for (i, (e, tm)) in eb.iter().zip(&self.bending_hz).enumerate() {
            t += &format!(" n={} {e:.3} → {tm:.3} ({:.4})", i + 1, tm / e);
        }
        t += "\n";
        if self.below < eb.len() {
            t += &format!(
                "  (modes above n = {} lie above the cutoff: a Timoshenko run takes at most {} there)\n",
                self.below, self.below
            );
        }
        t += &format!(
            "  continuous over {k} spans: f = {} Hz{}\n",
            list(&mut self.continuous_hz.iter().map(|f| format!("{f:.3}"))),
            if self.continuous_hz.len() < eb.len() * k {
                " (all below the cutoff)"
            } else {
                ""
            }
        );
        let at = |x: Option<f64>| x.map_or("-".to_string(), |l| format!("{l:.2} m"));
        t += &format!(
            "  shear lowers the first mode by more than 1 % below a span of {}, 5 % below {} (mode n: n × those; this span {} m)\n",
            at(self.span_1pct),
            at(self.span_5pct),
            self.span_m
        );
        t
    }
}

/// One row of `analyze bed`: (ζ, v, α, the amplification and the peak's place behind the force;
/// `None` where no bounded steady state exists).
type BedRow = (f64, f64, f64, Option<(f64, f64)>);

/// Most rows of `analyze bed` (speeds × damping ratios).
const MAX_BED_ROWS: usize = 100_000;

/// `emslev analyze bed`.
pub(super) fn bed(
    s: &Scenario,
    json_mode: bool,
    speeds: GridRange,
    extra_zeta: &[f64],
    force_n: f64,
    csv: Option<OutFile>,
) -> Result<()> {
    use emslev_cosim::guideway::bed::Steady;
    let Some(b) = s.guideway.bed() else {
        return Err(usage(
            "analyze bed: the scenario has no bed; give guideway.bed_stiffness_n_m2 (and guideway.bed_damping_n_s_m2), e.g. --set guideway.bed_stiffness_n_m2=2e8",
        ));
    };
    if !(force_n.is_finite() && force_n > 0.0) {
        return Err(usage(format!("--force-n = {force_n}: must be positive")));
    }
    for z in extra_zeta {
        if !(z.is_finite() && *z >= 0.0) {
            return Err(usage(format!("--damping-ratio {z}: must be 0 or more")));
        }
    }
    let mut zetas = vec![b.damping_ratio()];
    zetas.extend(
        extra_zeta
            .iter()
            .copied()
            .filter(|z| *z != b.damping_ratio()),
    );
    if speeds.n * zetas.len() > MAX_BED_ROWS {
        return Err(usage(format!(
            "{} speeds × {} damping ratios: at most {MAX_BED_ROWS} rows",
            speeds.n,
            zetas.len()
        )));
    }
    let v: Vec<f64> = (0..speeds.n).map(|i| speeds.at(i) / 3.6).collect();
    if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
        return Err(usage(format!(
            "--speed-kmh: every speed must be 0 or more (got {} km/h)",
            x * 3.6
        )));
    }
    let (vcr, beta, w0) = (
        b.critical_speed_m_s(),
        b.beta_per_m(),
        b.static_deflection_m(force_n),
    );
    // The peak's place behind the force (a symmetric line's peak is under it: no −0.00).
    let behind = |at: f64| if at.abs() < 1e-6 / beta { 0.0 } else { -at };
    let rows: Vec<BedRow> = zetas
        .iter()
        .flat_map(|&z| {
            v.iter().map(move |&x| {
                let st = Steady::new(x / vcr, z, beta);
                (
                    z,
                    x,
                    x / vcr,
                    st.map(|st| st.peak()).map(|(d, at)| (d, behind(at))),
                )
            })
        })
        .collect();
    if let Some(w) = create_out(csv.as_ref(), "--csv")? {
        let mut t = Table::new(
            w,
            &[
                "damping_ratio",
                "speed_kmh",
                "speed_m_s",
                "alpha",
                "amplification",
                "peak_behind_m",
            ],
        )?;
        for (z, x, a, p) in &rows {
            let (d, at) = p.unwrap_or((f64::NAN, f64::NAN));
            t.row([*z, x * 3.6, *x, *a, d, at])?;
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    let value = json!({
        "bending_stiffness_n_m2": b.ei,
        "mass_per_m_kg": b.mass_per_m,
        "bed_stiffness_n_m2": b.stiffness_n_m2,
        "bed_damping_n_s_m2": b.damping_n_s_m2,
        "bed_damping_ratio": b.damping_ratio(),
        "beta_per_m": beta,
        "characteristic_length_m": 1.0 / beta,
        "critical_speed_m_s": vcr,
        "force_n": force_n,
        "static_deflection_m": w0,
        "points": rows.iter().map(|(z, x, a, p)| json!({
            "damping_ratio": z,
            "speed_m_s": x,
            "alpha": a,
            "amplification": p.map(|p| p.0),
            "peak_behind_m": p.map(|p| p.1),
        })).collect::<Vec<_>>(),
    });
    print(json_mode, &value, || {
        let mut t = format!(
            "beam on a Kelvin bed: EI {:.5e} N·m², m' {:.2} kg/m, k {:.4e} N/m², c {:.4e} N·s/m² (ζ {:.4})\n  β = (k/4EI)^¼ {beta:.5} 1/m (length 1/β {:.3} m); critical speed (4kEI/m'²)^¼ {vcr:.2} m/s ({:.0} km/h)\n  static deflection under {force_n} N: Pβ/(2k) = {:.4} mm\n",
            b.ei, b.mass_per_m, b.stiffness_n_m2, b.damping_n_s_m2, b.damping_ratio(), 1.0 / beta, vcr * 3.6, w0 * 1e3
        );
        t += "  steady state of the moving force: largest deflection / static (peak's place behind the force, m)\n  speed km/h   v/v_cr";
        for z in &zetas {
            t += &format!("      ζ {z:<8.4}");
        }
        t += "\n";
        for (i, x) in v.iter().enumerate() {
            t += &format!("  {:>10.1} {:>8.4}", x * 3.6, x / vcr);
            for j in 0..zetas.len() {
                t += &match rows[j * v.len() + i].3 {
                    Some((d, at)) => format!("  {d:>8.4} ({at:>6.2})"),
                    None => "        unbounded  ".to_string(),
                };
            }
            t += "\n";
        }
        t
    })
}

/// Most samples `analyze irregularity` takes.
pub(super) const MAX_PROFILE_SAMPLES: f64 = 1e8;

/// `emslev analyze irregularity`.
pub(super) fn irregularity(
    s: &Scenario,
    json_mode: bool,
    length_m: f64,
    step_m: f64,
    csv: Option<OutFile>,
) -> Result<()> {
    use emslev_cosim::irregularity::psd_variance;
    use emslev_cosim::scenario::IrregularityKind;
    if !(length_m.is_finite() && length_m > 0.0 && step_m.is_finite() && step_m > 0.0) {
        return Err(usage(format!(
            "--length-m {length_m}, --step-m {step_m}: both must be positive"
        )));
    }
    let n = (length_m / step_m).floor();
    if n > MAX_PROFILE_SAMPLES {
        return Err(usage(format!(
            "--length-m / --step-m = {n:.3e} samples; at most 1e8"
        )));
    }
    let n = n as usize;
    let ir = &s.irregularity;
    let p = ir.profile(s.guideway.span_m);
    let mut out = match create_out(csv.as_ref(), "--csv")? {
        Some(w) => Some(Table::new(w, &["x_m", "p_m"])?),
        None => None,
    };
    let (mut sum2, mut peak) = (0.0f64, 0.0f64);
    for i in 0..=n {
        let x = i as f64 * step_m;
        let v = p.at(x);
        sum2 += v * v;
        peak = peak.max(v.abs());
        if let Some(t) = out.as_mut() {
            t.row([x, v])?;
        }
    }
    if let Some(t) = out {
        t.into_inner()?.finish().map_err(file_err)?;
    }
    let sampled_rms = (sum2 / (n + 1) as f64).sqrt();
    let two_pi = 2.0 * std::f64::consts::PI;
    let band = (two_pi / ir.max_wavelength_m, two_pi / ir.min_wavelength_m);
    let psd_rms = (ir.kind == IrregularityKind::Random)
        .then(|| psd_variance(ir.a_v(), band.0, band.1).sqrt());
    let kind = match ir.kind {
        IrregularityKind::None => "none",
        IrregularityKind::Sine => "sine",
        IrregularityKind::JointStep => "joint-step",
        IrregularityKind::Random => "random",
    };
    let v = json!({
        "kind": kind,
        "rms_m": p.variance().sqrt(),
        "psd_rms_m": psd_rms,
        "sampled_rms_m": sampled_rms,
        "peak_m": peak,
        "a_v_m_rad": (ir.kind == IrregularityKind::Random).then(|| ir.a_v()),
        "band_rad_m": (ir.kind == IrregularityKind::Random).then_some([band.0, band.1]),
        "samples": n + 1,
    });
    print(json_mode, &v, || {
        let mut t = format!("rail irregularity: {kind}\n");
        if let Some(r) = psd_rms {
            t += &format!(
                "  PSD S(Ω) = A_v Ω_c²/((Ω²+Ω_c²)Ω²), A_v {:.4e} m·rad, Ω_c 0.8242 rad/m; band {:.4}–{:.4} rad/m (wavelengths {}–{} m), {} cosines, seed {}\n  rms from the PSD's integral over the band {:.4} mm\n",
                ir.a_v(), band.0, band.1, ir.min_wavelength_m, ir.max_wavelength_m, ir.components, ir.seed, r * 1e3
            );
        }
        t += &format!(
            "  rms of the profile {:.4} mm; sampled over {length_m} m every {step_m} m: rms {:.4} mm, peak {:.4} mm\n",
            p.variance().sqrt() * 1e3,
            sampled_rms * 1e3,
            peak * 1e3
        );
        t
    })
}
