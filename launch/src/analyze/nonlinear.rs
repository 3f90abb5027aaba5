//! Beyond the linearisation: the Hopf point and its cycle, branches of periodic orbits, and
//! the open-loop phase portrait.

use super::*;

/// `emslev analyze hopf`.
pub(super) fn hopf(
    a: &ScenarioArgs,
    kd: Option<f64>,
    past: f64,
    max_duration_s: f64,
) -> Result<()> {
    let s = load_thesis(a, "analyze hopf")?;
    controlled(&s)?;
    let kd = finite_arg("kd", kd.unwrap_or(s.controller.kd))?;
    if !(past.is_finite() && past > 0.0 && past < 1.0) {
        return Err(usage(format!("--past = {past}: must be between 0 and 1")));
    }
    if !(max_duration_s.is_finite() && max_duration_s > 0.0) {
        return Err(usage(format!(
            "--max-duration-s = {max_duration_s}: must be positive"
        )));
    }
    let h = emslev_cosim::study::hopf_study(&s, kd, past, max_duration_s).map_err(|e| match e {
        emslev_cosim::study::StudyError::NoHopf { .. } => usage(e),
        other => anyhow::Error::new(other),
    })?;
    let v = serde_json::to_value(&h)?;
    print(a.json, &v, || {
        let mut t = format!(
            "Hopf point at K_d = {} ({} model):\n  K_p,Hopf         {:.4}\n  crossing         {:.4} rad/s ({:.4} Hz)\n  simulated at     K_p = {:.4} (linear growth {:.4} 1/s) for {:.1} s\n",
            h.kd, s.model.kind.name(), h.kp_hopf, h.omega_rad_s, h.frequency_hz, h.kp_simulated, h.linear_growth_rate_per_s, h.duration_s
        );
        match (&h.limit_cycle, &h.event) {
            (_, Some(e)) => {
                t += &format!("  no bounded cycle: {:?} at t = {:.4} s\n", e.kind, e.t_s)
            }
            (Some(c), None) => {
                t += &format!(
                    "  simulated cycle  gap amplitude {:.4} mm, period {} ({})\n",
                    c.amplitude_m * 1e3,
                    c.period_s.map_or("-".into(), |p| format!("{p:.4} s")),
                    if c.settled {
                        "settled".to_string()
                    } else {
                        format!(
                            "not settled: amplitude still grows at {:.4} 1/s; raise --max-duration-s",
                            c.growth_rate_per_s
                        )
                    }
                )
            }
            (None, None) => t += "  run too short to measure a cycle\n",
        }
        if let Some(nf) = &h.normal_form {
            t += &format!(
                "  normal form      l1 = {:.6e} ({}), Re c1 = {:.6e} 1/s, dα/dK_p = {:.4e}\n",
                nf.l1, nf.kind, nf.re_c1, nf.dalpha_dkp
            );
            t += &match nf.predicted_amplitude_m {
                Some(a) => format!("  predicted cycle  gap amplitude {:.4} mm at K_p = {:.4} (small-amplitude theory)\n", a * 1e3, h.kp_simulated),
                None => format!("  predicted cycle  none at K_p = {:.4}: a subcritical point has its small cycle on the stable side\n", h.kp_simulated),
            };
        }
        if let Some(c) = &h.cycles {
            let list = |t: &mut String, kp: f64, os: &[emslev_cosim::cycles::Orbit]| {
                if os.is_empty() {
                    *t += &format!("  periodic orbits  none on the branch at K_p = {kp:.4}\n");
                }
                for o in os {
                    let mu = o.multipliers.first().map_or(0.0, |m| m.norm());
                    *t += &format!(
                        "  periodic orbit   K_p = {kp:.4}: gap amplitude {:.4} mm (gap {:.4} … {:.4} mm), period {:.5} s, largest Floquet multiplier |μ| {:.5}: {}\n",
                        o.amplitude * 1e3, o.range[0] * 1e3, o.range[1] * 1e3, o.period_s, mu,
                        if o.stable { "stable" } else { "unstable" }
                    );
                }
            };
            list(&mut t, h.kp_simulated, &c.at_simulated);
            list(&mut t, c.kp_mirror, &c.at_mirror);
            for f in &c.folds {
                t += &format!(
                    "  fold of cycles   K_p = {:.4}, gap amplitude {:.4} mm\n",
                    f.p,
                    f.amplitude * 1e3
                );
            }
            t += &format!(
                "  branch           {} orbits by shooting from the Hopf point; ended: {}\n",
                c.branch_points, c.branch_stopped
            );
        }
        t
    })
}

/// `analyze cycles`.
pub(super) fn cycles(
    a: &crate::ScenarioArgs,
    param: &emslev_cosim::study::SweepAxis,
    max_points: usize,
    csv: Option<OutFile>,
    png: Option<OutFile>,
) -> Result<()> {
    use emslev_cosim::cycles::{
        continue_from_hopf, lyapunov, ContinueOptions, Flow, ModelFlow, ShootOptions,
    };
    let base = load_thesis(a, "analyze cycles")?;
    let (csv_out, png_out) = (
        create_out(csv.as_ref(), "--csv")?,
        create_out(png.as_ref(), "--png")?,
    );
    controlled(&base)?;
    if !(2..=5000).contains(&param.range.n) {
        return Err(usage(format!(
            "--param: {} values; between 2 and 5000",
            param.range.n
        )));
    }
    if !(3..=5000).contains(&max_points) {
        return Err(usage(format!(
            "--max-points {max_points}: between 3 and 5000"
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
    // Every value of the grid must be a valid scenario (the constraints are intervals, so the
    // values between them are too).
    let layout = Model::from_scenario(&base).active();
    for &v in &values {
        if Model::from_scenario(&scenario_at(v)?.physics).active() != layout {
            return Err(usage(format!(
                "{} = {v} changes the model's state (K_i from 0 adds the integral); vary another value",
                param.key
            )));
        }
    }
    let make = |v: f64| Model::from_scenario(&scenario_at(v).expect("validated over the range"));
    let p0 = values[0];
    let f = ModelFlow::new(make, p0);
    let abscissa = |v: f64| -> Option<f64> {
        let x = f.equilibrium(v);
        analysis::eigenvalues(&f.jacobian(v, &x))
            .iter()
            .map(|c| c.re)
            .reduce(f64::max)
    };
    let eq: Vec<(f64, Option<f64>)> = values.iter().map(|&v| (v, abscissa(v))).collect();
    let mut hopfs = Vec::new();
    for w in eq.windows(2) {
        let (Some(a0), Some(a1)) = (w[0].1, w[1].1) else {
            continue;
        };
        if (a0 < 0.0) == (a1 < 0.0) {
            continue;
        }
        let g = |v: f64| -> Result<Option<f64>> { Ok(abscissa(v)) };
        let x = bisect_sign(&g, w[0].0, w[1].0, a0 < 0.0)?;
        let xe = f.equilibrium(x);
        match lyapunov(&f, x, &xe, &|p| f.alpha(p)) {
            Ok(nf) if nf.re_lambda.abs() < 1e-6 * nf.omega_rad_s.max(1.0) => hopfs.push(nf),
            // A real eigenvalue crossed: a fold of equilibria or a transcritical point, no cycle.
            _ => {}
        }
    }
    let (lo, hi) = (
        param.range.start.min(param.range.end),
        param.range.start.max(param.range.end),
    );
    let d0 = base.magnet.target_gap_m;
    let bar = indicatif::ProgressBar::new((hopfs.len() * max_points) as u64);
    if a.json || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let branches: Vec<_> = hopfs
        .into_iter()
        .map(|nf| {
            continue_from_hopf(
                &f,
                nf,
                &ContinueOptions {
                    p_range: [lo, hi],
                    observe_range: [0.02 * d0, 3.0 * d0],
                    max_points,
                    first_r: 1e-3,
                    shoot: ShootOptions::default(),
                },
                &mut |_| bar.inc(1),
            )
        })
        .collect();
    bar.finish_and_clear();
    if let Some(w) = csv_out {
        let mut t = Table::new(
            w,
            &[
                "branch",
                param.key.as_str(),
                "amplitude_m",
                "gap_min_m",
                "gap_max_m",
                "period_s",
                "max_multiplier",
                "stable",
            ],
        )?;
        for (k, b) in branches.iter().enumerate() {
            for o in &b.orbits {
                t.row([
                    &k as &dyn Display,
                    &o.p,
                    &o.amplitude,
                    &o.range[0],
                    &o.range[1],
                    &o.period_s,
                    &o.multipliers.first().map_or(0.0, |m| m.norm()),
                    &o.stable,
                ])?;
            }
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    if let Some(p) = png_out {
        plot::bifurcation_png(&param.key, &eq, &branches, p)?;
    }
    let v = json!({
        "model": base.model.kind.name(),
        "param": param.key,
        "equilibrium": eq.iter().map(|(v, a)| json!({"value": v, "spectral_abscissa_per_s": a})).collect::<Vec<_>>(),
        "branches": branches.iter().map(|b| json!({
            "hopf": {"value": b.hopf.p, "omega_rad_s": b.hopf.omega_rad_s, "l1": b.hopf.l1,
                     "re_c1": b.hopf.re_c1, "dalpha_dp": b.hopf.dalpha_dp, "kind": b.hopf.kind},
            "orbits": b.orbits,
            "folds": b.folds,
            "stopped": b.stopped,
        })).collect::<Vec<_>>(),
    });
    print(a.json, &v, || {
        let mut t = format!(
            "periodic orbits of the {} model over {} = {} … {}\n",
            base.model.kind.name(),
            param.key,
            param.range.start,
            param.range.end
        );
        if branches.is_empty() {
            t += "  no Hopf point of the equilibrium in the range\n";
        }
        for (k, b) in branches.iter().enumerate() {
            let h = &b.hopf;
            t += &format!(
                "branch {k}: Hopf point at {} = {:.6} (ω = {:.4} rad/s), l1 = {:.4e}: {}\n",
                param.key, h.p, h.omega_rad_s, h.l1, h.kind
            );
            t += &format!(
                "  {:>14}  {:>12}  {:>19}  {:>10}  {:>9}  stability\n",
                param.key, "amplitude mm", "gap range mm", "period s", "max |μ|"
            );
            let step = (b.orbits.len() / 25).max(1);
            for (i, o) in b.orbits.iter().enumerate() {
                if i % step != 0 && i + 1 != b.orbits.len() {
                    continue;
                }
                t += &format!(
                    "  {:>14.4}  {:>12.5}  {:>8.4} … {:>8.4}  {:>10.6}  {:>9.5}  {}\n",
                    o.p,
                    o.amplitude * 1e3,
                    o.range[0] * 1e3,
                    o.range[1] * 1e3,
                    o.period_s,
                    o.multipliers.first().map_or(0.0, |m| m.norm()),
                    if o.stable { "stable" } else { "unstable" }
                );
            }
            for fo in &b.folds {
                t += &format!(
                    "  fold of cycles at {} = {:.4}, amplitude {:.4} mm\n",
                    param.key,
                    fo.p,
                    fo.amplitude * 1e3
                );
            }
            t += &format!("  {} orbits; ended: {}\n", b.orbits.len(), b.stopped);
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

/// `analyze open-loop`.
pub(super) fn open_loop(
    a: &crate::ScenarioArgs,
    gaps: GridRange,
    rates: GridRange,
    csv: Option<OutFile>,
    png: Option<OutFile>,
) -> Result<()> {
    use analysis::{OpenLoopClass, OpenLoopPortrait};
    let s = load_thesis(a, "analyze open-loop")?;
    let (csv_out, png_out) = (
        create_out(csv.as_ref(), "--csv")?,
        create_out(png.as_ref(), "--png")?,
    );
    if gaps.n * rates.n > 4_000_000 {
        return Err(usage("--gap × --gap-rate: at most 4 000 000 starts"));
    }
    let p = s.params();
    let current = s.initial.current_a.unwrap_or(p.eq_current_a());
    if !(current.is_finite() && current != 0.0) {
        return Err(usage(format!(
            "held current {current} A: must be finite and non-zero"
        )));
    }
    let op = OpenLoopPortrait::new(&p, current);
    let classes: Vec<Vec<OpenLoopClass>> = (0..rates.n)
        .map(|j| {
            (0..gaps.n)
                .map(|i| op.classify(gaps.at(i), rates.at(j), 1e-12))
                .collect()
        })
        .collect();
    let all = [
        OpenLoopClass::FallsAway,
        OpenLoopClass::FallsThrough,
        OpenLoopClass::PulledToRail,
        OpenLoopClass::StuckAtRail,
        OpenLoopClass::Separatrix,
    ];
    let count = |c: OpenLoopClass| classes.iter().flatten().filter(|&&x| x == c).count();
    if let Some(w) = csv_out {
        let mut t = Table::new(w, &["gap_m", "gap_rate_m_s", "class", "region"])?;
        for (j, row) in classes.iter().enumerate() {
            for (i, c) in row.iter().enumerate() {
                let class = serde_json::to_value(c)?;
                t.row([
                    &gaps.at(i) as &dyn Display,
                    &rates.at(j),
                    &class.as_str().unwrap_or(""),
                    &c.number(),
                ])?;
            }
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    if let Some(path) = png_out {
        plot::open_loop_png(&op, &gaps, &rates, &classes, path)?;
    }
    let v = json!({
        "model": "single degree of freedom, current held",
        "current_a": current,
        "saddle_gap_m": op.saddle_m,
        "saddle_energy_m2_s2": op.saddle_energy,
        "eigenvalues_per_s": [-op.eigenvalue_per_s, op.eigenvalue_per_s],
        "eigenvectors": [[1.0, -op.eigenvalue_per_s], [1.0, op.eigenvalue_per_s]],
        "counts": all.iter().map(|&c| (serde_json::to_value(c).unwrap_or_default().as_str().unwrap_or("").to_string(), count(c))).collect::<std::collections::BTreeMap<_, _>>(),
        "gaps_m": gaps.values(),
        "gap_rates_m_s": rates.values(),
        "regions": classes.iter().map(|r| r.iter().map(|c| c.number()).collect::<Vec<_>>()).collect::<Vec<_>>(),
    });
    print(a.json, &v, || {
        let mut t = format!(
            "open-loop vehicle, current held at {current:.4} A (thesis §4.1): z̈ = g − K/z², K = C i²/m = {:.6e} m³/s²\n  saddle at gap {:.4} mm, eigenvalues ±{:.4} 1/s, eigenvectors [1, ∓{:.4}] (z, ż)\n  separatrices: ż = ±√(2(E* − V(z))), V(z) = −g z − K/z, E* = V(z*) = {:.6} m²/s²\n",
            op.k, op.saddle_m * 1e3, op.eigenvalue_per_s, op.eigenvalue_per_s, op.saddle_energy
        );
        for (c, what) in [
            (
                OpenLoopClass::FallsAway,
                "below the saddle's energy on the far side: falls away (weight wins)",
            ),
            (
                OpenLoopClass::FallsThrough,
                "above the saddle's energy moving away from the rail: falls away (speed wins)",
            ),
            (
                OpenLoopClass::PulledToRail,
                "carried up over the barrier, strikes the rail",
            ),
            (
                OpenLoopClass::StuckAtRail,
                "trapped on the rail side (or above the rail), strikes it",
            ),
        ] {
            t += &format!("  region {}: {:>7} starts — {what}\n", c.number(), count(c));
        }
        if count(OpenLoopClass::Separatrix) > 0 {
            t += &format!("  on a separatrix: {}\n", count(OpenLoopClass::Separatrix));
        }
        t += "  gap rate [m/s] ↓  gap [mm] → (region number)\n";
        let step_j = (rates.n / 25).max(1);
        let step_i = (gaps.n / 70).max(1);
        for (j, row) in classes.iter().enumerate().rev() {
            if j % step_j != 0 {
                continue;
            }
            t += &format!(
                "  {:>+7.3} {}\n",
                rates.at(j),
                row.iter()
                    .step_by(step_i)
                    .map(|c| char::from(b'0' + c.number()))
                    .collect::<String>()
            );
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
