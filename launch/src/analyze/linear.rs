//! The linearised loop: fixed points, equilibrium, eigenvalues, the K_p stability interval,
//! the stability map over (K_p, K_d), the delay margin, the standing (spectral abscissa) table
//! and the root locus over any scenario value.

use super::*;

/// `emslev analyze fixed-points`.
pub(super) fn fixed_points(a: &ScenarioArgs) -> Result<()> {
    let s = load_thesis(a, "analyze fixed-points")?;
    let m = Model::from_scenario(&s);
    let fps = analysis::fixed_points(&m);
    let v = json!({
        "model": s.model.kind.name(),
        "force_switch": s.model.force_switch,
        "fixed_points": fps,
    });
    print(a.json, &v, || {
        let mut t = format!(
            "fixed points of the {} model (K_p {}, K_d {}, K_i {}, force switch {}): {}\n",
            s.model.kind.name(),
            s.controller.kp,
            s.controller.kd,
            s.controller.ki,
            if s.model.force_switch { "on" } else { "off" },
            fps.len()
        );
        for f in &fps {
            t += &format!(
                "  {}: gap {:.6} mm, current {:+.6} A, voltage {:+.4} V, deflection {:.6} mm — {}\n",
                f.branch,
                f.gap_m * 1e3,
                f.current_a,
                f.voltage_v,
                f.deflection_m * 1e3,
                if f.unstable_count == 0 {
                    "stable".to_string()
                } else {
                    format!("unstable ({} eigenvalues in the right half-plane)", f.unstable_count)
                }
            );
            t += &format!(
                "    eigenvalues: {}\n",
                f.eigenvalues
                    .iter()
                    .map(|c| format!("{:+.4}{:+.4}j", c.re, c.im))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        t
    })
}

/// `emslev analyze equilibrium`.
pub(super) fn equilibrium(a: &ScenarioArgs) -> Result<()> {
    let s = load_thesis(a, "analyze equilibrium")?;
    let m = Model::from_scenario(&s);
    let x = m.equilibrium();
    let p = &m.params;
    let v = json!({
        "model": s.model.kind.name(),
        "gap_m": p.target_gap_m,
        "current_a": x[emslev_cosim::model::I],
        "voltage_v": p.eq_voltage_v(),
        "beam_deflection_m": x[emslev_cosim::model::W],
        "vehicle_position_m": x[emslev_cosim::model::Z],
        "magnet_constant_h_m": p.magnet_constant(),
        "force_n": m.force(&x),
    });
    print(a.json, &v, || {
        format!(
            "equilibrium of the {} model\n  gap              {:.6} m\n  current          {:.6} A\n  voltage          {:.6} V\n  beam deflection  {:.6e} m\n  vehicle position {:.6} m\n  magnet constant  {:.6e} H·m\n  force            {:.3} N (= m g)\n",
            s.model.kind.name(), p.target_gap_m, x[emslev_cosim::model::I], p.eq_voltage_v(),
            x[emslev_cosim::model::W], x[emslev_cosim::model::Z], p.magnet_constant(), m.force(&x)
        )
    })
}

/// `emslev analyze eigen`.
pub(super) fn eigen(a: &ScenarioArgs, open_loop: bool, vectors: bool) -> Result<()> {
    let s = load_thesis(a, "analyze eigen")?;
    let m = Model::from_scenario(&s);
    let l = Linear::of(&m);
    let g = if open_loop {
        Gains {
            kp: 0.0,
            kd: 0.0,
            ki: 0.0,
        }
    } else {
        Gains::of(&m)
    };
    let a_cl = l.closed_matrix(g);
    let e = analysis::eigenvalues(&a_cl);
    let stable = e.iter().all(|c| c.re < 0.0);
    let names: Vec<&str> = l
        .states
        .iter()
        .map(|&i| emslev_cosim::model::STATE_NAMES[i])
        .collect();
    let vecs: Vec<Vec<analysis::Complex<f64>>> = if vectors {
        e.iter()
            .map(|&lam| {
                let v = emslev_cosim::cycles::eigenvector(&a_cl, lam).unwrap_or_default();
                let pivot = if !v.is_empty() && v[0].norm() > 1e-12 * v.norm() {
                    v[0]
                } else {
                    v.iter()
                        .copied()
                        .max_by(|a, b| a.norm().total_cmp(&b.norm()))
                        .unwrap_or(analysis::Complex::new(1.0, 0.0))
                };
                // A real eigenvalue has a real vector: drop the rounding's imaginary parts.
                v.iter()
                    .map(|c| c / pivot)
                    .map(|c| {
                        if lam.im == 0.0 {
                            analysis::Complex::new(c.re, 0.0)
                        } else {
                            c
                        }
                    })
                    .collect()
            })
            .collect()
    } else {
        Vec::new()
    };
    let mut v = json!({
        "model": s.model.kind.name(),
        "open_loop": open_loop || !m.has_input(),
        "kp": g.kp, "kd": g.kd, "ki": g.ki,
        "eigenvalues": e.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>(),
        "stable": stable,
    });
    if vectors {
        v["states"] = json!(names);
        v["eigenvectors"] = json!(vecs
            .iter()
            .map(|v| v.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>())
            .collect::<Vec<_>>());
    }
    print(a.json, &v, || {
        let mut t = format!(
            "eigenvalues of the {} model{} (K_p {}, K_d {}, K_i {})\n",
            s.model.kind.name(),
            if open_loop || !m.has_input() {
                ", open loop"
            } else {
                ""
            },
            g.kp,
            g.kd,
            g.ki
        );
        for (k, c) in e.iter().enumerate() {
            t += &format!("  {:+.6} {:+.6}j\n", c.re, c.im);
            if let Some(v) = vecs.get(k) {
                t += &format!(
                    "      vector [{}]\n",
                    v.iter()
                        .zip(&names)
                        .map(|(c, n)| if c.im == 0.0 {
                            format!("{n} {:+.6}", c.re)
                        } else {
                            format!("{n} {:+.6}{:+.6}j", c.re, c.im)
                        })
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
        }
        t += &format!("  {}\n", if stable { "stable" } else { "unstable" });
        t
    })
}

/// `emslev analyze stability`.
pub(super) fn stability(a: &ScenarioArgs, kd: Option<f64>) -> Result<()> {
    let s = load_thesis(a, "analyze stability")?;
    controlled(&s)?;
    let kd = finite_arg("kd", kd.unwrap_or(s.controller.kd))?;
    let l = Linear::of(&Model::from_scenario(&s));
    let st = analysis::kp_stability(&l, kd, s.controller.ki)?;
    let main = st.main();
    let kp_min = main.and_then(|iv| iv.lo.map(|c| c.value));
    let kp_max = main.and_then(|iv| iv.hi.map(|c| c.value));
    let hopf = main.and_then(|iv| iv.hi).filter(|c| c.is_hopf());
    let v = json!({
        "model": s.model.kind.name(),
        "kd": kd,
        "ki": s.controller.ki,
        "kp_min": kp_min,
        "kp_max": kp_max,
        "hopf_kp": hopf.map(|c| c.value),
        "hopf_omega_rad_s": hopf.map(|c| c.omega_rad_s),
        "intervals": st.intervals.iter().map(interval_json).collect::<Vec<_>>(),
        "confirmed_by_eigenvalues": st.confirmed_by_eigenvalues,
    });
    print(a.json, &v, || {
        let mut t = format!(
            "stable K_p at K_d = {kd} ({} model, K_i {}):\n",
            s.model.kind.name(),
            s.controller.ki
        );
        if st.intervals.is_empty() {
            t += "  none: no K_p stabilises the loop at this K_d\n";
        }
        for iv in &st.intervals {
            let end = |c: Option<analysis::Crossing>, inf: &str| match c {
                None => inf.to_string(),
                Some(c) if c.is_hopf() => {
                    format!("{:.4} (Hopf, ω = {:.4} rad/s)", c.value, c.omega_rad_s)
                }
                Some(c) if c.omega_rad_s == 0.0 => {
                    format!("{:.4} (real root through 0)", c.value)
                }
                Some(c) => format!("{:.4}", c.value),
            };
            t += &format!("  {} < K_p < {}\n", end(iv.lo, "-inf"), end(iv.hi, "+inf"));
        }
        t += &format!(
            "  eigenvalue check: {}\n",
            if st.confirmed_by_eigenvalues {
                "agrees"
            } else {
                "DISAGREES"
            }
        );
        t
    })
}

/// `emslev analyze stability-map`.
pub(super) fn stability_map(
    a: &ScenarioArgs,
    kp: GridRange,
    kd: GridRange,
    lines: Option<usize>,
    csv: Option<OutFile>,
    png: Option<OutFile>,
) -> Result<()> {
    let s = load_thesis(a, "analyze stability-map")?;
    controlled(&s)?;
    let (csv_out, png_out) = (
        create_out(csv.as_ref(), "--csv")?,
        create_out(png.as_ref(), "--png")?,
    );
    let l = Linear::of(&Model::from_scenario(&s));
    let cells = kp.n.saturating_mul(kd.n);
    if cells > MAX_MAP_CELLS {
        return Err(usage(format!(
            "--kp/--kd: {} × {} = {cells} cells; a stability map holds at most {MAX_MAP_CELLS} (4 000 × 4 000)",
            kp.n, kd.n
        )));
    }
    let lines = lines.unwrap_or(kd.n.max(200));
    if lines > 100_000 {
        return Err(usage(format!("--lines {lines}: at most 100000")));
    }
    let map = analysis::stability_map(&l, kp, kd, s.controller.ki, lines)?;
    if let Some(w) = csv_out {
        let mut t = Table::new(w, &["kp", "kd", "stable", "spectral_abscissa"])?;
        for c in &map.cells {
            t.row([
                &c.kp as &dyn Display,
                &c.kd,
                &u8::from(c.stable),
                &c.spectral_abscissa,
            ])?;
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    if let Some(o) = png_out {
        plot::stability_map_png(&map, s.model.kind.name(), o)?;
    }
    let stable = map.cells.iter().filter(|c| c.stable).count();
    let v = json!({
        "model": s.model.kind.name(),
        "cells": map.cells.len(),
        "stable_cells": stable,
        "disagreements": map.disagreements,
        "boundaries": map.boundaries.iter().map(|b| json!({
            "kd": b.kd,
            "intervals": b.intervals.iter().map(interval_json).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "csv": csv.as_ref().map(|p| p.display().to_string()),
        "png": png.as_ref().map(|p| p.display().to_string()),
    });
    print(a.json, &v, || {
        let mut t = format!(
            "stability map of the {} model: {} of {} grid points stable; Liénard–Chipart and eigenvalues disagree on {}\n",
            s.model.kind.name(), stable, map.cells.len(), map.disagreements
        );
        let n = map.boundaries.len();
        for b in map.boundaries.iter().step_by((n / 8).max(1)) {
            let iv = b.intervals.first();
            t += &format!(
                "  K_d {:>10.1}: K_p from {} to {}\n",
                b.kd,
                iv.and_then(|i| i.lo)
                    .map_or("-".into(), |c| format!("{:.1}", c.value)),
                iv.and_then(|i| i.hi).map_or("-".into(), |c| format!(
                    "{:.1}{}",
                    c.value,
                    if c.is_hopf() { " (Hopf)" } else { "" }
                )),
            );
        }
        if let Some(p) = &csv {
            t += &format!("  grid written to {}\n", p.display());
        }
        if let Some(p) = &png {
            t += &format!("  map drawn to {}\n", p.display());
        }
        t
    })
}

/// `emslev analyze delay-margin`.
pub(super) fn delay_margin(a: &ScenarioArgs) -> Result<()> {
    let s = load_thesis(a, "analyze delay-margin")?;
    controlled(&s)?;
    let m = Model::from_scenario(&s);
    let l = Linear::of(&m);
    let g = Gains::of(&m);
    let d = analysis::delay_margin(&l, g).map_err(usage)?;
    let th = emslev_cosim::delay::DelayedLoop::new(&l, g, emslev_cosim::delay::Placement::Thesis)
        .and_then(|t| t.margin())
        .map_err(usage)?;
    let v = json!({
        "model": s.model.kind.name(),
        "kp": g.kp, "kd": g.kd, "ki": g.ki,
        "placement": "output",
        "meaning": emslev_cosim::delay::Placement::Output.meaning(),
        "delay_margin_s": d.delay_margin_s,
        "crossover_rad_s": d.crossover_rad_s,
        "taylor_delay_margin_s": d.taylor_delay_margin_s,
        "tick_s": s.sim.tick_s,
        "delay_margin_ticks": d.delay_margin_s.map(|t| t / s.sim.tick_s),
        "thesis_placement": {
            "meaning": emslev_cosim::delay::Placement::Thesis.meaning(),
            "delay_margin_s": th.delay_margin_s,
            "crossover_rad_s": th.crossover_rad_s,
            "taylor_delay_margin_s": th.taylor_delay_margin_s,
            "ratio_to_output": match (th.delay_margin_s, d.delay_margin_s) { (Some(a), Some(b)) => Some(a / b), _ => None },
        },
    });
    let us = |t: Option<f64>| {
        t.map_or("none (no delay destabilises)".to_string(), |t| {
            format!("{:.3} µs", t * 1e6)
        })
    };
    print(a.json, &v, || {
        format!(
            "delay margin of the {} loop (K_p {}, K_d {}, K_i {}), dead time on the controller output:\n  exact            {}\n  crossover        {}\n  Taylor (ch. 9)   {}\n  in ticks of {} s: {}\nwith the delay placed as the thesis does (eqs. 9.5–9.7: the current equation's gap and gap-rate terms delayed, back-EMF included):\n  exact            {}\n  crossover        {}\n  Taylor (eq. 9.8) {}\n  ratio to the output placement: {}\n",
            s.model.kind.name(), g.kp, g.kd, g.ki,
            us(d.delay_margin_s),
            fmt_opt(d.crossover_rad_s, "rad/s"),
            d.taylor_delay_margin_s.map_or("none".into(), |t| format!("{:.3} µs", t * 1e6)),
            s.sim.tick_s,
            d.delay_margin_s.map_or("-".into(), |t| format!("{:.2}", t / s.sim.tick_s)),
            us(th.delay_margin_s),
            fmt_opt(th.crossover_rad_s, "rad/s"),
            th.taylor_delay_margin_s.map_or("none".into(), |t| format!("{:.3} µs", t * 1e6)),
            match (th.delay_margin_s, d.delay_margin_s) { (Some(a), Some(b)) => format!("{:.3}", a / b), _ => "-".into() },
        )
    })
}

/// The spectral abscissa of the standing loop of a scenario (`None`: no fixed point).
pub(super) fn standing_abscissa(s: &emslev_cosim::Scenario) -> Option<f64> {
    let l = emslev_cosim::vehicle::StandingLoop::of(s).ok()?;
    let e = l.eigenvalues().ok()?;
    e.iter().map(|c| c.re).reduce(f64::max)
}

/// `analyze standing`.
pub(super) fn standing(
    a: &crate::ScenarioArgs,
    gain: Option<emslev_cosim::study::SweepAxis>,
    show: usize,
) -> Result<()> {
    use emslev_cosim::vehicle::StandingLoop;
    let s = crate::load_model(a, "analyze standing")?;
    if s.model.kind != emslev_cosim::ModelKind::Guideway {
        return Err(usage(format!(
            "analyze standing analyses the guideway model; this scenario's model.kind is `{}` (analyze eigen and analyze stability cover it)",
            s.model.kind.name()
        )));
    }
    let l = StandingLoop::of(&s).map_err(usage)?;
    let eig = l.eigenvalues().map_err(anyhow::Error::msg)?;
    let abscissa = eig.iter().map(|c| c.re).fold(f64::NEG_INFINITY, f64::max);
    let mut right: Vec<_> = eig.clone();
    right.sort_by(|x, y| y.re.total_cmp(&x.re).then(y.im.total_cmp(&x.im)));
    let text_base = s.to_toml();
    let mut sweep = Vec::new();
    let mut intervals: Vec<(Option<f64>, Option<f64>)> = Vec::new();
    if let Some(g) = &gain {
        if g.range.n > 2000 {
            return Err(usage(format!("--gain: {} points; at most 2000", g.range.n)));
        }
        let at = |v: f64| -> Result<Option<f64>> {
            let sc = emslev_cosim::Scenario::from_toml_str(
                &text_base,
                "the scenario",
                &[format!("{}={v}", g.key)],
            )
            .map_err(usage)?;
            Ok(standing_abscissa(&sc))
        };
        let vals = g.range.values();
        for &v in &vals {
            sweep.push((v, at(v)?));
        }
        // Bisect every sign change of the spectral abscissa between neighbours.
        let mut start: Option<f64> = sweep
            .first()
            .and_then(|p| p.1)
            .filter(|x| *x < 0.0)
            .map(|_| f64::NEG_INFINITY);
        for w in sweep.windows(2) {
            let ((x0, a0), (x1, a1)) = (w[0], w[1]);
            let (Some(a0), Some(a1)) = (a0, a1) else {
                continue;
            };
            if (a0 < 0.0) == (a1 < 0.0) {
                continue;
            }
            let (mut lo, mut hi) = (x0, x1);
            for _ in 0..60 {
                // At a real root through 0 the fixed point's Jacobian is singular: where
                // Newton fails at the middle, try beside it.
                let mut probe = None;
                for f in [0.5, 0.3, 0.7] {
                    let mid = lo + f * (hi - lo);
                    if let Some(am) = at(mid)? {
                        probe = Some((mid, am));
                        break;
                    }
                }
                match probe {
                    Some((mid, am)) if (am < 0.0) == (a0 < 0.0) => lo = mid,
                    Some((mid, _)) => hi = mid,
                    None => break,
                }
                if (hi - lo).abs() <= 1e-9 * hi.abs().max(lo.abs()).max(1e-300) {
                    break;
                }
            }
            let b = 0.5 * (lo + hi);
            if a0 >= 0.0 {
                start = Some(b);
            } else {
                intervals.push((start.filter(|x| x.is_finite()), Some(b)));
                start = None;
            }
        }
        if let Some(st) = start {
            intervals.push((Some(st).filter(|x| x.is_finite()), None));
        }
    }
    let names = l.state_names();
    let margin = if abscissa < 0.0 {
        l.delay_margin().map_err(anyhow::Error::msg)?
    } else {
        None
    };
    let v = json!({
        "states": l.dim(),
        "state_names": names,
        "spectral_abscissa_per_s": abscissa,
        "stable": abscissa < 0.0,
        "delay_margin_s": margin.map(|m| m.delay_s),
        "delay_crossover_rad_s": margin.map(|m| m.crossover_rad_s),
        "eigenvalues": right.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>(),
        "gain": gain.as_ref().map(|g| g.key.clone()),
        "sweep": sweep.iter().map(|(v, a)| json!({"value": v, "spectral_abscissa_per_s": a})).collect::<Vec<_>>(),
        "stable_intervals": intervals.iter().map(|(lo, hi)| json!({"from": lo, "to": hi})).collect::<Vec<_>>(),
    });
    print(a.json, &v, || {
        let mut t = format!(
            "standing vehicle: {} magnets at x = {:.3} m over {} ({} modes per beam): {} states\n  spectral abscissa {:.6} 1/s: {}\n",
            s.vehicle.magnets_m.len(),
            emslev_cosim::vehicle::Vehicle::of(&s).entry_m,
            match s.guideway.layout {
                emslev_cosim::scenario::GuidewayLayout::SimplySupported => "simply supported spans".to_string(),
                emslev_cosim::scenario::GuidewayLayout::Continuous => format!("continuous beams of {} spans", s.guideway.spans_per_beam),
                // StandingLoop::of refused these above.
                emslev_cosim::scenario::GuidewayLayout::Periodic | emslev_cosim::scenario::GuidewayLayout::Bed => "an endless line".to_string(),
            },
            s.guideway.modes,
            l.dim(),
            abscissa,
            if abscissa < 0.0 { "stable" } else { "UNSTABLE" }
        );
        if abscissa < 0.0 {
            t += &match margin {
                Some(m) => format!(
                    "  delay margin {:.3} µs ({:.1} ticks) on every controller's output, crossing at {:.3} Hz\n",
                    m.delay_s * 1e6,
                    m.delay_s / s.sim.tick_s,
                    m.crossover_rad_s / (2.0 * std::f64::consts::PI)
                ),
                None => "  delay margin: no crossing between 0.0016 Hz and 16 kHz\n".into(),
            };
        }
        t += "  rightmost eigenvalues (1/s; frequency Hz, damping ratio):\n";
        for c in right.iter().filter(|c| c.im >= 0.0).take(show) {
            let w = c.norm();
            t += &format!(
                "    {:>+14.6} {:>+14.6}i   {:>9.3} Hz  ζ {:>+.5}\n",
                c.re,
                c.im,
                c.im / (2.0 * std::f64::consts::PI),
                if w > 0.0 { -c.re / w } else { 0.0 }
            );
        }
        if let Some(g) = &gain {
            t += &format!("  {} swept over {} points:\n", g.key, sweep.len());
            if intervals.is_empty() {
                t += "    no stable value on the grid\n";
            }
            for (lo, hi) in &intervals {
                t += &format!(
                    "    stable for {} < {} < {}\n",
                    lo.map_or("(below the grid)".to_string(), |x| format!("{x:.6}")),
                    g.key,
                    hi.map_or("(above the grid)".to_string(), |x| format!("{x:.6}"))
                );
            }
        }
        t
    })
}

/// Closed-loop eigenvalues of a scenario at its fixed point (thesis models: analytic Jacobian
/// at the equilibrium; guideway: the standing loop).
pub(super) fn closed_eigenvalues(
    s: &emslev_cosim::Scenario,
) -> std::result::Result<Vec<emslev_cosim::analysis::Complex<f64>>, String> {
    if s.model.kind == emslev_cosim::ModelKind::Guideway {
        return emslev_cosim::vehicle::StandingLoop::of(s).and_then(|l| l.eigenvalues());
    }
    let m = Model::from_scenario(s);
    let l = Linear::of(&m);
    Ok(analysis::eigenvalues(&l.closed_matrix(Gains::of(&m))))
}

/// Bisects a sign change of `f` between `lo` (sign of `f_lo`) and `hi` to 1e-10 relative.
pub(super) fn bisect_sign(
    f: &dyn Fn(f64) -> Result<Option<f64>>,
    mut lo: f64,
    mut hi: f64,
    f_lo_negative: bool,
) -> Result<f64> {
    for _ in 0..80 {
        let mut probe = None;
        for frac in [0.5, 0.3, 0.7] {
            let mid = lo + frac * (hi - lo);
            if let Some(v) = f(mid)? {
                probe = Some((mid, v));
                break;
            }
        }
        match probe {
            Some((mid, v)) if (v < 0.0) == f_lo_negative => lo = mid,
            Some((mid, _)) => hi = mid,
            None => break,
        }
        if (hi - lo).abs() <= 1e-10 * hi.abs().max(lo.abs()).max(1e-300) {
            break;
        }
    }
    Ok(0.5 * (lo + hi))
}

/// `analyze locus`.
pub(super) fn locus(
    a: &crate::ScenarioArgs,
    param: &emslev_cosim::study::SweepAxis,
    csv: Option<OutFile>,
    png: Option<OutFile>,
) -> Result<()> {
    let base = crate::load_model(a, "analyze locus")?;
    let (csv_out, png_out) = (
        create_out(csv.as_ref(), "--csv")?,
        create_out(png.as_ref(), "--png")?,
    );
    if param.range.n > 5000 {
        return Err(usage(format!(
            "--param: {} values; at most 5000",
            param.range.n
        )));
    }
    let text = base.to_toml();
    let scenario_at = |v: f64| -> Result<emslev_cosim::Scenario> {
        emslev_cosim::Scenario::from_toml_str(
            &text,
            "the scenario",
            &[format!("{}={v}", param.key)],
        )
        .map_err(usage)
    };
    let values = param.range.values();
    let mut rows: Vec<(f64, Vec<emslev_cosim::analysis::Complex<f64>>)> = Vec::new();
    for &v in &values {
        let sc = scenario_at(v)?;
        let e = closed_eigenvalues(&sc).unwrap_or_default();
        rows.push((v, e));
    }
    let abscissa = |v: f64| -> Result<Option<f64>> {
        let sc = scenario_at(v)?;
        Ok(closed_eigenvalues(&sc)
            .ok()
            .and_then(|e| e.iter().map(|c| c.re).reduce(f64::max)))
    };
    let mut crossings = Vec::new();
    for w in rows.windows(2) {
        let a0 = w[0].1.iter().map(|c| c.re).reduce(f64::max);
        let a1 = w[1].1.iter().map(|c| c.re).reduce(f64::max);
        let (Some(a0), Some(a1)) = (a0, a1) else {
            continue;
        };
        if (a0 < 0.0) != (a1 < 0.0) {
            let x = bisect_sign(&abscissa, w[0].0, w[1].0, a0 < 0.0)?;
            let e = closed_eigenvalues(&scenario_at(x)?).unwrap_or_default();
            let omega = e
                .iter()
                .max_by(|p, q| p.re.total_cmp(&q.re))
                .map_or(0.0, |c| c.im.abs());
            crossings.push((
                x,
                omega,
                if a0 < 0.0 {
                    "becomes unstable"
                } else {
                    "becomes stable"
                },
            ));
        }
    }
    if let Some(w) = csv_out {
        let mut t = Table::new(w, &[param.key.as_str(), "index", "re", "im"])?;
        for (v, e) in &rows {
            for (i, c) in e.iter().enumerate() {
                t.row([v as &dyn Display, &i, &c.re, &c.im])?;
            }
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    if let Some(p) = png_out {
        plot::locus_png(
            &param.key,
            &rows,
            &crossings.iter().map(|c| c.0).collect::<Vec<_>>(),
            p,
        )?;
    }
    let v = json!({
        "model": base.model.kind.name(),
        "param": param.key,
        "points": rows.iter().map(|(v, e)| json!({
            "value": v,
            "eigenvalues": e.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>(),
            "spectral_abscissa_per_s": e.iter().map(|c| c.re).reduce(f64::max),
        })).collect::<Vec<_>>(),
        "crossings": crossings.iter().map(|(x, w, k)| json!({"value": x, "omega_rad_s": w, "what": k})).collect::<Vec<_>>(),
    });
    print(a.json, &v, || {
        let mut t = format!(
            "root locus of the {} model over {} = {} … {} ({} values)\n  {:>14}  {:>14}  rightmost eigenvalue\n",
            base.model.kind.name(),
            param.key,
            param.range.start,
            param.range.end,
            rows.len(),
            param.key,
            "abscissa 1/s"
        );
        for (v, e) in &rows {
            match e.iter().max_by(|p, q| {
                p.re.total_cmp(&q.re)
                    .then(p.im.abs().total_cmp(&q.im.abs()))
            }) {
                Some(c) => {
                    t += &format!(
                        "  {v:>14.6}  {:>+14.6}  {:+.6} {:+.6}j\n",
                        c.re,
                        c.re,
                        c.im.abs()
                    )
                }
                None => t += &format!("  {v:>14.6}  no fixed point\n"),
            }
        }
        for (x, w, k) in &crossings {
            t += &format!("  {} = {x:.6}: {k} (ω = {w:.4} rad/s)\n", param.key);
        }
        if let Some(p) = &csv {
            t += &format!("csv: {}\n", p.display());
        }
        if let Some(p) = &png {
            t += &format!("png: {}\n", p.display());
        }
        t
    })
}
