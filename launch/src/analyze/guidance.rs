//! `emslev analyze guidance`: the lateral guidance loop of `[guidance]` (docs/LATERAL-MODEL.md).

use super::{finite_arg, interval_json};
use crate::{load, print, usage, ScenarioArgs};
use anyhow::Result;
use emslev_cosim::analysis::{self, Gains};
use emslev_cosim::guidance::{curve_force_n, IL, IR, Y};
use serde_json::json;

/// Most speeds of `--alignment-speeds`.
const MAX_ALIGNMENT_SPEEDS: usize = 10_000;

/// The loop's closed forms, its exact PD/PID stability line, eigenvalues and delay margin at
/// the gains, and a steady curve when given.
pub(super) fn guidance(
    a: &ScenarioArgs,
    kd: Option<f64>,
    curve: Option<(f64, f64)>,
    alignment_speeds: Option<emslev_cosim::analysis::GridRange>,
) -> Result<()> {
    let s = load(a)?;
    let Some((pair, g)) = emslev_cosim::guidance::GuidancePair::of(&s) else {
        return Err(usage(
            "analyze guidance: the scenario has no [guidance] section (the lateral guidance \
             pair; docs/LATERAL-MODEL.md lists its keys)",
        ));
    };
    let kd_line = finite_arg("kd", kd.unwrap_or(g.kd))?;
    let cant = s.curve.as_ref().map_or(0.0, |x| x.cant_rad);
    let f_ext = match curve {
        None => 0.0,
        Some((v, r)) => {
            let v = finite_arg("speed-km-h", v)?;
            let r = finite_arg("radius-m", r)?;
            if v < 0.0 {
                return Err(usage(format!(
                    "--speed-km-h = {v}: a speed is not negative"
                )));
            }
            if r <= 0.0 {
                return Err(usage(format!(
                    "--radius-m = {r}: a curve's radius must be greater than zero"
                )));
            }
            curve_force_n(pair.mass_kg, v / 3.6, r, cant, s.sim.gravity_m_s2)
        }
    };
    let gains = Gains {
        kp: g.kp,
        kd: g.kd,
        ki: g.ki,
    };
    let line = pair
        .linear(g, 0.0)
        .ok_or_else(|| usage("analyze guidance: the pair has no equilibrium"))?;
    let st = analysis::kp_stability(&line, kd_line, g.ki)?;
    let eig = analysis::eigenvalues(&line.closed_matrix(gains));
    let stable = eig.iter().all(|c| c.re < 0.0);
    let margin = stable
        .then(|| analysis::delay_margin(&line, gains).ok())
        .flatten();
    let steady = pair.steady_state(g, f_ext);
    let steady_stable = steady
        .and(pair.linear(g, f_ext))
        .map(|l| analysis::spectral_abscissa(&l.closed_matrix(gains)) < 0.0);
    let main = st.main();
    // Heave and sway on one body (guidance.lev_pole_width_m, thesis kinds).
    let coupled = emslev_cosim::coupled::CoupledLoop::of(&s, f_ext).map(|c| (c.spectrum(), c));
    let coupled_json = coupled.as_ref().map(|(sp, c)| match sp {
        None => json!({"equilibrium": null}),
        Some(sp) => json!({
            "pole_width_m": c.pole_width_m,
            "share": c.share,
            "offset_m": sp.x[sp.heave_states],
            "coupling": sp.coupling,
            "stable": sp.coupled.iter().all(|e| e.re < 0.0),
            "eigenvalues": sp.coupled.iter().map(|e| json!([e.re, e.im])).collect::<Vec<_>>(),
            "heave_block": sp.heave.iter().map(|e| json!([e.re, e.im])).collect::<Vec<_>>(),
            "lateral_block": sp.lateral.iter().map(|e| json!([e.re, e.im])).collect::<Vec<_>>(),
        }),
    });
    // The rails' alignment, through the linear loop at the scenario's speed (and a sweep).
    let profile = emslev_cosim::alignment::Alignment::profile_of(&s);
    let speeds: Vec<f64> =
        match alignment_speeds {
            None => Vec::new(),
            Some(_) if profile.is_none() => return Err(usage(
                "--alignment-speeds: the scenario's rails are straight (no [alignment] of kind \
                 \"sine\" or \"random\"; docs/LATERAL-MODEL.md, \"The rails' alignment\")",
            )),
            Some(r) => {
                if r.n > MAX_ALIGNMENT_SPEEDS {
                    return Err(usage(format!(
                        "--alignment-speeds: {} speeds; at most {MAX_ALIGNMENT_SPEEDS}",
                        r.n
                    )));
                }
                let v = r.values();
                if let Some(x) = v
                    .iter()
                    .find(|x| !(x.is_finite() && **x > 0.0 && **x <= 7200.0))
                {
                    return Err(usage(format!(
                        "--alignment-speeds: {x} km/h; a speed above 0 and at most 7200 km/h"
                    )));
                }
                v
            }
        };
    let speed = s.vehicle.speed_m_s;
    let lev = emslev_cosim::guidance::SwayStep::of(&s).and_then(|st| st.levitation);
    let a_cl = emslev_cosim::alignment_response::closed_loop(&pair, g, lev.as_ref());
    let alignment = profile.as_ref().map(|p| {
        (
            emslev_cosim::alignment_response::linear_response(&a_cl, p, speed),
            lev.is_some(),
        )
    });
    let sweep: Vec<emslev_cosim::alignment_response::AlignmentResponse> = match &profile {
        Some(p) => speeds
            .iter()
            .filter_map(|v| emslev_cosim::alignment_response::linear_response(&a_cl, p, v / 3.6))
            .collect(),
        None => Vec::new(),
    };
    let spans = spans_spectrum(&s, &pair, &a_cl);
    let yaw = yaw_spectrum(&s, g, curve.map(|(v, r)| (v / 3.6, r, cant)));
    let yaw_json = yaw.as_ref().map(|y| {
        let list = |v: &[emslev_cosim::analysis::Complex<f64>]| {
            v.iter().map(|c| json!([c.re, c.im])).collect::<Vec<_>>()
        };
        json!({
            "places_m": y.body.places_m,
            "mass_kg": y.body.mass_kg,
            "yaw_inertia_kg_m2": y.body.inertia_kg_m2,
            "yaw_equivalent_mass_kg": y.yaw_mass,
            "symmetric": y.symmetric,
            "stable": y.eig.iter().all(|e| e.re < 0.0),
            "eigenvalues": list(&y.eig),
            "sway_alone": list(&y.sway),
            "yaw_alone": list(&y.yaw),
            "steady_curve": y.steady.as_ref().map(|(c, e)| json!({
                "centre_offset_m": c[0],
                "yaw_rad": c[1],
                "pair_offsets_m": e,
            })),
        })
    });
    // A rolling guideway body (vehicle.magnets_lateral_m): roll and sway through the pair's
    // height above the centre of mass.
    let roll = emslev_cosim::roll::RollSway::of(&s, f_ext)
        .map(|r| r.and_then(|r| Ok((r.spectrum()?, r.equilibrium()?, r))));
    let roll = roll
        .transpose()
        .map_err(|e| usage(format!("analyze guidance: roll: {e}")))?;
    let roll_json = roll.as_ref().map(|(sp, (v, l), r)| {
        let list = |v: &[emslev_cosim::analysis::Complex<f64>]| {
            v.iter().map(|c| json!([c.re, c.im])).collect::<Vec<_>>()
        };
        let phi = v[emslev_cosim::vehicle::ROLL];
        json!({
            "height_m": r.height_m,
            "pairs": r.pairs,
            "roll_inertia_kg_m2": r.standing.vehicle().roll_inertia_kg_m2,
            "coupling": sp.coupling,
            "stable": sp.coupled.iter().all(|e| e.re < 0.0),
            "eigenvalues": list(&sp.coupled),
            "vertical_alone": list(&sp.heave),
            "sway_alone": list(&sp.lateral),
            "steady": {
                "lateral_force_n": f_ext,
                "roll_rad": phi,
                "body_offset_m": l[Y],
                "pair_offset_m": l[Y] + r.height_m * phi,
                "roll_moment_n_m": r.height_m * r.pairs
                    * r.pair.force_n(l[Y] + r.height_m * phi, l[IR], l[IL]),
            },
        })
    });
    let spans_json = spans.as_ref().map(|sp| {
        let list = |v: &[emslev_cosim::analysis::Complex<f64>]| {
            v.iter().map(|c| json!([c.re, c.im])).collect::<Vec<_>>()
        };
        json!({
            "centre_m": sp.centre,
            "places_m": sp.places,
            "scale": sp.scale,
            "stable": sp.coupled.iter().all(|e| e.re < 0.0),
            "eigenvalues": list(&sp.coupled),
            "sway_alone": list(&sp.sway),
            "span_modes_alone": list(&sp.modes),
        })
    });
    let worst = sweep
        .iter()
        .max_by(|x, y| x.rms_offset_m.total_cmp(&y.rms_offset_m));
    let alignment_json = alignment.as_ref().map(|(r, lev)| match r {
        None => json!({"response": null}),
        Some(r) => json!({
            "speed_m_s": r.speed_m_s,
            "with_levitation_pull": lev,
            "rms_rail_m": r.rms_rail_m,
            "rms_rail_acc_m_s2": r.rms_rail_acc_m_s2,
            "rms_offset_m": r.rms_offset_m,
            "rms_passenger_acc_m_s2": r.rms_passenger_acc_m_s2,
            "peak_component_offset_m": r.peak_component_offset_m,
            "peak_component_wavelength_m": r.peak_component_wavelength_m,
            "share_of_gap": r.rms_offset_m / pair.gap_m,
        }),
    });
    let v = json!({
        "stiffness_n_per_m": pair.stiffness_n_per_m(),
        "current_gain_n_per_a": pair.current_gain_n_per_a(),
        "bias_force_n": pair.magnet_force_n(pair.gap_m, pair.bias_current_a),
        "bias_voltage_v": pair.bias_voltage_v(),
        "kd_min": pair.kd_min(),
        "kd": kd_line,
        "ki": g.ki,
        "kp_min": main.and_then(|iv| iv.lo.map(|c| c.value)),
        "kp_max": main.and_then(|iv| iv.hi.map(|c| c.value)),
        "intervals": st.intervals.iter().map(interval_json).collect::<Vec<_>>(),
        "confirmed_by_eigenvalues": st.confirmed_by_eigenvalues,
        "gains": {"kp": g.kp, "kd": g.kd, "ki": g.ki},
        "eigenvalues": eig.iter().map(|c| json!([c.re, c.im])).collect::<Vec<_>>(),
        "stable": stable,
        "delay_margin_s": margin.and_then(|m| m.delay_margin_s),
        "coupled": coupled_json,
        "lateral_spans": spans_json,
        "yaw": yaw_json,
        "roll": roll_json,
        "alignment": alignment_json,
        "alignment_speeds": sweep.iter().map(|r| json!({
            "speed_km_h": r.speed_m_s * 3.6,
            "rms_rail_acc_m_s2": r.rms_rail_acc_m_s2,
            "rms_offset_m": r.rms_offset_m,
            "rms_passenger_acc_m_s2": r.rms_passenger_acc_m_s2,
            "peak_component_wavelength_m": r.peak_component_wavelength_m,
        })).collect::<Vec<_>>(),
        "alignment_worst_speed_km_h": worst.map(|r| r.speed_m_s * 3.6),
        "curve": curve.map(|(v, r)| json!({
            "speed_km_h": v,
            "radius_m": r,
            "cant_rad": cant,
            "lateral_force_n": f_ext,
            "share_of_bias_force": f_ext / pair.magnet_force_n(pair.gap_m, pair.bias_current_a),
            "offset_m": steady.map(|x| x[Y]),
            "current_right_a": steady.map(|x| x[IR]),
            "current_left_a": steady.map(|x| x[IL]),
            "stable": steady_stable,
        })),
    });
    print(a.json, &v, || {
        let mut t = String::new();
        t += &format!(
            "guidance pair: stiffness k_s = 4C i0^2/s0^3 = {:.6e} N/m, current gain k_i = 4C i0/s0^2 = {:.6e} N/A\n",
            pair.stiffness_n_per_m(),
            pair.current_gain_n_per_a()
        );
        t += &format!(
            "  bias: {:.4} A at {:.4} V each coil, {:.1} N per magnet; guided mass {:.1} kg\n",
            pair.bias_current_a,
            pair.bias_voltage_v(),
            pair.magnet_force_n(pair.gap_m, pair.bias_current_a),
            pair.mass_kg
        );
        t += &format!(
            "  smallest K_d with a stable K_p (PD): 4C i0/s0^2 = {:.4} V·s/m\n",
            pair.kd_min()
        );
        t += &format!("stable K_p at K_d = {kd_line} (K_i {}):\n", g.ki);
        if st.intervals.is_empty() {
            t += "  none: no K_p stabilises the guidance loop at this K_d\n";
        }
        for iv in &st.intervals {
            let end = |c: Option<analysis::Crossing>| match c {
                None => "∞".to_string(),
                Some(c) if c.is_hopf() => {
                    format!("{:.4} (Hopf, ω = {:.4} rad/s)", c.value, c.omega_rad_s)
                }
                Some(c) => format!("{:.4} (real root through 0)", c.value),
            };
            t += &format!("  {} < K_p < {}\n", end(iv.lo), end(iv.hi));
        }
        t += &format!(
            "  confirmed by eigenvalues: {}\n",
            if st.confirmed_by_eigenvalues {
                "yes"
            } else {
                "NO"
            }
        );
        t += &format!(
            "at K_p = {}, K_d = {}, K_i = {}: {}\n",
            g.kp,
            g.kd,
            g.ki,
            if stable { "stable" } else { "UNSTABLE" }
        );
        for c in &eig {
            t += &format!("  {:+.6} {:+.6}i 1/s\n", c.re, c.im);
        }
        if let Some(m) = margin {
            match m.delay_margin_s {
                Some(d) => t += &format!("  delay margin: {:.3} ms\n", d * 1e3),
                None => t += "  delay margin: none (no delay destabilises the loop)\n",
            }
        }
        if let Some((v, r)) = curve {
            t += &format!(
                "steady curve: {v} km/h, R = {r} m, cant {cant} rad: lateral force {:.1} N ({:.1} % of one magnet's bias force)\n",
                f_ext,
                100.0 * f_ext / pair.magnet_force_n(pair.gap_m, pair.bias_current_a)
            );
            match steady {
                Some(x) => {
                    t += &format!(
                        "  offset {:.4} mm toward the outer rail, currents right {:.4} A, left {:.4} A, {}\n",
                        x[Y] * 1e3,
                        x[IR],
                        x[IL],
                        if steady_stable == Some(true) { "stable" } else { "UNSTABLE" }
                    );
                }
                None => t += "  no steady state: the pair cannot carry this force within its gap\n",
            }
        }
        match &alignment {
            None => {}
            Some((None, _)) => {
                t += "rails' alignment: the linear loop has no steady response (singular at a component's frequency)\n";
            }
            Some((Some(r), lev)) => {
                t += &format!(
                    "rails' alignment at {:.1} km/h (linear loop, continuous control{}): rails rms {:.4} mm, their acceleration rms {:.4} m/s²\n",
                    r.speed_m_s * 3.6,
                    if *lev { ", with the levitation magnets' pull" } else { "" },
                    r.rms_rail_m * 1e3,
                    r.rms_rail_acc_m_s2
                );
                t += &format!(
                    "  body's offset from the rails rms {:.4} mm ({:.2} % of the gap), passenger rms {:.4} m/s²; strongest wave {:.2} m ({:.4} mm)\n",
                    r.rms_offset_m * 1e3,
                    100.0 * r.rms_offset_m / pair.gap_m,
                    r.rms_passenger_acc_m_s2,
                    r.peak_component_wavelength_m,
                    r.peak_component_offset_m * 1e3
                );
                if r.rms_offset_m > 0.05 * pair.gap_m {
                    t += "  beyond 5 % of the gap the pull's curvature matters: the linear estimate is rough; `emslev simulate` runs the nonlinear body\n";
                }
            }
        }
        if !sweep.is_empty() {
            t += "  linear loop over speed:\n     km/h  rails' acc rms m/s²  offset rms mm  of gap %  passenger rms m/s²  strongest wave m\n";
            for r in &sweep {
                t += &format!(
                    "  {:>7.1}  {:>19.4}  {:>13.4}  {:>8.2}  {:>18.4}  {:>16.2}\n",
                    r.speed_m_s * 3.6,
                    r.rms_rail_acc_m_s2,
                    r.rms_offset_m * 1e3,
                    100.0 * r.rms_offset_m / pair.gap_m,
                    r.rms_passenger_acc_m_s2,
                    r.peak_component_wavelength_m
                );
            }
            if let Some(w) = worst {
                t += &format!(
                    "  largest offset at {:.1} km/h ({:.4} mm rms)\n",
                    w.speed_m_s * 3.6,
                    w.rms_offset_m * 1e3
                );
            }
        }
        if let Some(sp) = &spans {
            t += &format!(
                "sway and the spans' lateral bending ({} at {:.2} m, stations at {} m; the rails carry {:.3} × the pair's forces): {}\n",
                if s.vehicle.speed_m_s == 0.0 { "the vehicle standing, its centre" } else { "the moving vehicle frozen with its centre over the watched span's middle" },
                sp.centre,
                sp.places.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(", "),
                sp.scale,
                if sp.coupled.iter().all(|e| e.re < 0.0) { "stable" } else { "UNSTABLE" }
            );
            t += "  coupled eigenvalues 1/s (Im ≥ 0)  sway alone             span modes alone\n";
            let upper = |v: &[emslev_cosim::analysis::Complex<f64>]| -> Vec<String> {
                v.iter()
                    .filter(|c| c.im >= 0.0)
                    .map(|c| format!("{:+.5} {:+.5}i", c.re, c.im))
                    .collect()
            };
            let (c, w, m) = (upper(&sp.coupled), upper(&sp.sway), upper(&sp.modes));
            for k in 0..c.len().max(w.len()).max(m.len()) {
                let cell = |v: &[String]| v.get(k).cloned().unwrap_or_default();
                t += &format!("  {:<32} {:<22} {}\n", cell(&c), cell(&w), cell(&m));
            }
        }
        if let Some(y) = &yaw {
            t += &yaw_text(y, curve);
        }
        if let Some((sp, (v, l), r)) = &roll {
            let phi = v[emslev_cosim::vehicle::ROLL];
            t += &format!(
                "roll and sway coupled (the standing body on a rigid rail, roll inertia {:.1} kg·m²; the pair {:.3} m above the centre of mass, standing for {:.3} pairs): coupling {:.3e}, {}\n",
                r.standing.vehicle().roll_inertia_kg_m2,
                r.height_m,
                r.pairs,
                sp.coupling,
                if sp.coupled.iter().all(|e| e.re < 0.0) { "stable" } else { "UNSTABLE" }
            );
            t += &format!(
                "  under {:.1} N on the pair's share{}: roll {:.6} mrad, body offset {:.6} mm, the pair's offset from its rails {:.6} mm\n",
                f_ext,
                if curve.is_some() { " (the steady curve)" } else { "" },
                phi * 1e3,
                l[Y] * 1e3,
                (l[Y] + r.height_m * phi) * 1e3
            );
            t += "  coupled eigenvalues 1/s (Im ≥ 0)  vertical loop alone    sway alone\n";
            let upper = |v: &[emslev_cosim::analysis::Complex<f64>]| -> Vec<String> {
                let mut v: Vec<_> = v.iter().filter(|c| c.im >= 0.0).copied().collect();
                v.sort_by(|a, b| b.re.total_cmp(&a.re));
                v.iter()
                    .map(|c| format!("{:+.5} {:+.5}i", c.re, c.im))
                    .collect()
            };
            let (c, h, w) = (upper(&sp.coupled), upper(&sp.heave), upper(&sp.lateral));
            for k in 0..c.len().max(h.len()).max(w.len()) {
                let cell = |v: &[String]| v.get(k).cloned().unwrap_or_default();
                t += &format!("  {:<32} {:<22} {}\n", cell(&c), cell(&h), cell(&w));
            }
        }
        match &coupled {
            None => {}
            Some((None, _)) => {
                t += "heave and sway coupled: no equilibrium of the two loops on one body\n";
            }
            Some((Some(sp), c)) => {
                t += &format!(
                    "heave and sway coupled (levitation poles {} mm, the pair's share {:.4}): offset {:.4} mm, coupling {:.3e}, {}\n",
                    c.pole_width_m * 1e3,
                    c.share,
                    sp.x[sp.heave_states] * 1e3,
                    sp.coupling,
                    if sp.coupled.iter().all(|e| e.re < 0.0) { "stable" } else { "UNSTABLE" }
                );
                t += "  coupled eigenvalues 1/s           heave block alone      lateral block alone\n";
                let n = sp.coupled.len();
                let cell = |v: &[emslev_cosim::analysis::Complex<f64>], k: usize| {
                    v.get(k)
                        .map_or(String::new(), |c| format!("{:+.5} {:+.5}i", c.re, c.im))
                };
                for k in 0..n {
                    t += &format!(
                        "  {:<32} {:<22} {}\n",
                        cell(&sp.coupled, k),
                        cell(&sp.heave, k),
                        cell(&sp.lateral, k)
                    );
                }
            }
        }
        t
    })
}

/// The sway and the spans' lateral modes linearised together, for a vehicle standing where it
/// stands, or a moving one frozen with its centre over the watched span's middle
/// (`guideway.lateral_modes`; docs/LATERAL-MODEL.md, "The spans' lateral bending").
struct SpansSpectrum {
    centre: f64,
    places: Vec<f64>,
    scale: f64,
    coupled: Vec<emslev_cosim::analysis::Complex<f64>>,
    sway: Vec<emslev_cosim::analysis::Complex<f64>>,
    modes: Vec<emslev_cosim::analysis::Complex<f64>>,
}

fn spans_spectrum(
    s: &emslev_cosim::Scenario,
    pair: &emslev_cosim::guidance::GuidancePair,
    a_cl: &nalgebra::DMatrix<f64>,
) -> Option<SpansSpectrum> {
    use emslev_cosim::lateral_spans::{coupled_matrix, spectrum, SpanLoad};
    let load = SpanLoad::of(s)?;
    let modes = emslev_cosim::vehicle::TrackModes::lateral(&s.guideway)?;
    let v = emslev_cosim::vehicle::Vehicle::of(s);
    // Standing: where it stands; moving: frozen with its centre over the watched span's middle.
    let g = &s.guideway;
    let centre = if v.speed_m_s == 0.0 {
        v.entry_m
    } else {
        let w = g.watch_span.unwrap_or(g.spans.div_ceil(2).max(1));
        (w as f64 - 0.5) * g.span_m
    };
    let places: Vec<f64> = v.offsets_m.iter().map(|a| centre + a).collect();
    let a = coupled_matrix(a_cl, pair.mass_kg, &modes, &load, &places);
    let z = modes.damping_ratio;
    let mut bare: Vec<emslev_cosim::analysis::Complex<f64>> = modes
        .omega_rad_s
        .iter()
        .flat_map(|&w| {
            let d = w * (1.0 - z * z).sqrt();
            [-1.0, 1.0].map(|sg| emslev_cosim::analysis::Complex::new(-z * w, sg * d))
        })
        .collect();
    bare.sort_by(|x, y| x.im.total_cmp(&y.im));
    Some(SpansSpectrum {
        centre,
        places,
        scale: load.scale,
        coupled: spectrum(&a),
        sway: spectrum(a_cl),
        modes: bare,
    })
}

/// Several pairs holding the body in sway and yaw (`guidance.pairs_at_m`; docs/LATERAL-MODEL.md,
/// "Several pairs: the body's yaw"): the closed loop's eigenvalues at rest on straight track,
/// beside those of one pair guiding its share M/n in sway and one guiding the yaw's
/// equivalent mass I/Σx_p² (the two loops the body splits into when Σ x_p = 0), and the
/// steady state on an arc.
struct YawSpectrum {
    body: emslev_cosim::yaw::PairsBody,
    yaw_mass: f64,
    symmetric: bool,
    eig: Vec<emslev_cosim::analysis::Complex<f64>>,
    sway: Vec<emslev_cosim::analysis::Complex<f64>>,
    yaw: Vec<emslev_cosim::analysis::Complex<f64>>,
    /// On the arc of --speed-km-h/--radius-m: (centre offset, yaw) and every pair's offset.
    steady: Option<([f64; 2], Vec<f64>)>,
}

fn yaw_spectrum(
    s: &emslev_cosim::Scenario,
    g: emslev_cosim::guidance::GuidanceGains,
    arc: Option<(f64, f64, f64)>,
) -> Option<YawSpectrum> {
    let body = emslev_cosim::yaw::PairsBody::of(s)?;
    let (a, _) = body.linear(g);
    let eig = analysis::eigenvalues(&a);
    let sum_x2: f64 = body.places_m.iter().map(|x| x * x).sum();
    let sum_x: f64 = body.places_m.iter().sum();
    let spread = body.places_m.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    let yaw_mass = body.inertia_kg_m2 / sum_x2;
    // One pair with its share of the levitation magnets' pull, when the body feels it: over n
    // for the sway, each magnet weighted by x_j²/Σx_p² for the yaw (the pull is linear in
    // the lift).
    let n = body.places_m.len() as f64;
    let pull = |yaw: bool| {
        body.levitation
            .as_ref()
            .map(|l| emslev_cosim::offset_magnet::Levitation {
                pole_width_m: l.pole_width_m,
                share: l.share / if yaw { sum_x2 } else { n },
                magnets: l
                    .magnets
                    .iter()
                    .zip(&l.places_m)
                    .map(|(&(f, s), x)| (if yaw { f * x * x } else { f }, s))
                    .collect(),
            })
    };
    let one = |m: f64, lev: Option<emslev_cosim::offset_magnet::Levitation>| {
        let mut p = body.pair;
        p.mass_kg = m;
        let gains = Gains {
            kp: g.kp,
            kd: g.kd,
            ki: g.ki,
        };
        match lev {
            None => p
                .linear(g, 0.0)
                .map(|l| analysis::eigenvalues(&l.closed_matrix(gains)))
                .unwrap_or_default(),
            Some(lev) => {
                let a = emslev_cosim::alignment_response::closed_loop(&p, g, Some(&lev));
                let keep: Vec<usize> = (0..a.nrows())
                    .filter(|&i| g.ki != 0.0 || i != emslev_cosim::guidance::INT_Y)
                    .collect();
                analysis::eigenvalues(&a.select_rows(&keep).select_columns(&keep))
            }
        }
    };
    // The pull does not couple sway and yaw when its moment arm balances too.
    let lev_balanced = body.levitation.as_ref().is_none_or(|l| {
        let m: f64 = l
            .magnets
            .iter()
            .zip(&l.places_m)
            .map(|(f, x)| f.0 * x)
            .sum();
        let w: f64 = l.magnets.iter().map(|f| f.0).sum();
        m.abs() <= 1e-9 * w * spread.max(1.0)
    });
    let steady = arc.map(|(v, r, cant)| {
        let c = emslev_cosim::curve::Curve {
            entry_m: 0.0,
            length_m: 1e12,
            transition_m: 0.0,
            radius_m: r,
            cant_rad: cant,
        };
        body.steady_on_arc(g, &c, v, s.sim.gravity_m_s2)
    });
    Some(YawSpectrum {
        yaw_mass,
        symmetric: sum_x.abs() <= 1e-9 * spread && lev_balanced,
        sway: one(body.pair.mass_kg, pull(false)),
        yaw: one(yaw_mass, pull(true)),
        eig,
        body,
        steady: steady.flatten(),
    })
}

fn yaw_text(y: &YawSpectrum, curve: Option<(f64, f64)>) -> String {
    let mut t = format!(
        "sway and yaw between {} pairs at {} m (body {:.1} kg, yaw inertia {:.1} kg·m², the yaw's equivalent mass I/Σx² = {:.1} kg): {}\n",
        y.body.places_m.len(),
        y.body.places_m.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(", "),
        y.body.mass_kg,
        y.body.inertia_kg_m2,
        y.yaw_mass,
        if y.eig.iter().all(|e| e.re < 0.0) { "stable" } else { "UNSTABLE" }
    );
    t += &format!(
        "  eigenvalues 1/s (Im ≥ 0)          one pair, its share    one pair, the yaw's mass{}\n",
        if y.symmetric {
            ""
        } else {
            " (the pairs are not symmetric about the centre: sway and yaw couple)"
        }
    );
    let upper = |v: &[emslev_cosim::analysis::Complex<f64>]| -> Vec<String> {
        let mut v: Vec<_> = v.iter().filter(|c| c.im >= 0.0).copied().collect();
        v.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        v.iter()
            .map(|c| format!("{:+.5} {:+.5}i", c.re, c.im))
            .collect()
    };
    let (c, w, m) = (upper(&y.eig), upper(&y.sway), upper(&y.yaw));
    for k in 0..c.len().max(w.len()).max(m.len()) {
        let cell = |v: &[String]| v.get(k).cloned().unwrap_or_default();
        t += &format!("  {:<32} {:<22} {}\n", cell(&c), cell(&w), cell(&m));
    }
    match (&y.steady, curve) {
        (Some((c, e)), Some((v, r))) => {
            t += &format!(
                "  steady on the arc ({v} km/h, R = {r} m): centre {:.4} mm, yaw {:.4e} rad; pairs' offsets from their rails {} mm\n",
                c[0] * 1e3,
                c[1],
                e.iter().map(|x| format!("{:.4}", x * 1e3)).collect::<Vec<_>>().join(", ")
            );
        }
        (None, Some(_)) => t += "  steady on the arc: none found (the pairs cannot carry the force within their gaps, or the integrals wind up against each other)\n",
        _ => {}
    }
    t
}
