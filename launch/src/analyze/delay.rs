//! The loop with a dead time and the digital controller: the delay spectrum over the dead
//! time and the sampled loop's stability.

use super::*;

/// `analyze delay-spectrum`.
pub(super) fn delay_spectrum(
    a: &crate::ScenarioArgs,
    delays: GridRange,
    placement: emslev_cosim::delay::Placement,
    roots: usize,
    nodes: usize,
    csv: Option<OutFile>,
    png: Option<OutFile>,
) -> Result<()> {
    let s = load_thesis(a, "analyze delay-spectrum")?;
    let (csv_out, png_out) = (
        create_out(csv.as_ref(), "--csv")?,
        create_out(png.as_ref(), "--png")?,
    );
    controlled(&s)?;
    if !(1..=20).contains(&roots) {
        return Err(usage(format!("--roots {roots}: between 1 and 20")));
    }
    if !(8..=200).contains(&nodes) {
        return Err(usage(format!("--nodes {nodes}: between 8 and 200")));
    }
    if delays.start < 0.0 || delays.end < 0.0 || delays.n > 5000 {
        return Err(usage("--delay-us: delays ≥ 0, at most 5000 values"));
    }
    let m = Model::from_scenario(&s);
    let l = Linear::of(&m);
    let g = Gains::of(&m);
    let dl = emslev_cosim::delay::DelayedLoop::new(&l, g, placement).map_err(usage)?;
    // An unstable loop has no margin, but its roots against the delay still show how far.
    let margin = match dl.margin() {
        Ok(m) => m,
        Err(analysis::AnalysisError::UnstableWithoutDelay { .. }) => analysis::DelayMargin {
            delay_margin_s: None,
            crossover_rad_s: None,
            taylor_delay_margin_s: None,
        },
        Err(e) => return Err(usage(e)),
    };
    let taus: Vec<f64> = delays.values().iter().map(|us| us * 1e-6).collect();
    let rows: Vec<(f64, Vec<analysis::Complex<f64>>)> = taus
        .iter()
        .map(|&t| (t, dl.rightmost_roots(t, nodes, roots)))
        .collect();
    // The first sign change of the rightmost root's real part, bisected.
    let mut crossing = None;
    for w in rows.windows(2) {
        let (Some(a0), Some(a1)) = (w[0].1.first(), w[1].1.first()) else {
            continue;
        };
        if (a0.re < 0.0) != (a1.re < 0.0) {
            let f = |t: f64| -> Result<Option<f64>> { Ok(dl.abscissa(t, nodes)) };
            let t = bisect_sign(&f, w[0].0, w[1].0, a0.re < 0.0)?;
            let w = dl
                .rightmost_roots(t, nodes, 1)
                .first()
                .map_or(0.0, |c| c.im.abs());
            crossing = Some((t, w));
            break;
        }
    }
    if let Some(w) = csv_out {
        let mut t = Table::new(w, &["delay_s", "index", "re", "im"])?;
        for (tau, r) in &rows {
            for (i, c) in r.iter().enumerate() {
                t.row([tau as &dyn Display, &i, &c.re, &c.im])?;
            }
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    if let Some(p) = png_out {
        plot::delay_spectrum_png(
            &rows,
            crossing.map(|c| c.0),
            margin.delay_margin_s,
            placement,
            p,
        )?;
    }
    let v = json!({
        "model": s.model.kind.name(),
        "kp": g.kp, "kd": g.kd, "ki": g.ki,
        "placement": placement,
        "meaning": placement.meaning(),
        "nodes": nodes,
        "points": rows.iter().map(|(t, r)| json!({
            "delay_s": t,
            "roots": r.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "crossing_delay_s": crossing.map(|c| c.0),
        "crossing_omega_rad_s": crossing.map(|c| c.1),
        "exact_delay_margin_s": margin.delay_margin_s,
        "exact_crossover_rad_s": margin.crossover_rad_s,
    });
    print(a.json, &v, || {
        let mut t = format!(
            "rightmost roots of the {} loop (K_p {}, K_d {}, K_i {}) against the delay\n  placement: {}\n  {:>10}  rightmost roots (re ± im j, 1/s)\n",
            s.model.kind.name(), g.kp, g.kd, g.ki, placement.meaning(), "delay µs"
        );
        for (tau, r) in &rows {
            t += &format!(
                "  {:>10.3}  {}\n",
                tau * 1e6,
                r.iter()
                    .filter(|c| c.im >= 0.0)
                    .map(|c| if c.im > 0.0 {
                        format!("{:+.4} ± {:.4}j", c.re, c.im)
                    } else {
                        format!("{:+.4}", c.re)
                    })
                    .collect::<Vec<_>>()
                    .join(",  ")
            );
        }
        t += &match crossing {
            Some((d, w)) => format!(
                "  the rightmost root crosses the imaginary axis at {:.4} µs (ω = {:.4} rad/s)\n",
                d * 1e6,
                w
            ),
            None => "  no crossing in the range\n".into(),
        };
        t += &format!(
            "  exact delay margin (|p(jω)| = |n(jω)|): {}\n",
            margin.delay_margin_s.map_or(
                if rows
                    .first()
                    .and_then(|r| r.1.first())
                    .is_some_and(|c| c.re > 0.0)
                {
                    "none: unstable without delay".to_string()
                } else {
                    "none".to_string()
                },
                |m| format!(
                    "{:.4} µs (ω = {:.4} rad/s)",
                    m * 1e6,
                    margin.crossover_rad_s.unwrap_or(0.0)
                )
            )
        );
        if let Some(p) = &csv {
            t += &format!("csv: {}\n", p.display());
        }
        if let Some(p) = &png {
            t += &format!("png: {}\n", p.display());
        }
        t
    })
}

/// `analyze sampled`: the digital controller's loop.
pub(super) fn sampled(
    a: &ScenarioArgs,
    period_ticks: Option<u64>,
    delay_ticks: Option<u64>,
    kd: Option<f64>,
    max_delay_ticks: u64,
) -> Result<()> {
    use emslev_cosim::sampled;
    let s = load_thesis(a, "analyze sampled")?;
    controlled(&s)?;
    let n = period_ticks.unwrap_or(s.controller.period_ticks);
    if n == 0 || n > emslev_cosim::scenario::MAX_CONTROLLER_PERIOD_TICKS {
        return Err(usage(format!(
            "--period-ticks {n}: must be 1 to {}",
            emslev_cosim::scenario::MAX_CONTROLLER_PERIOD_TICKS
        )));
    }
    if max_delay_ticks == 0 || max_delay_ticks > 20_000 {
        return Err(usage(format!(
            "--max-delay-ticks {max_delay_ticks}: must be 1 to 20000 (each tick of delay is one more state)"
        )));
    }
    let plan = emslev_cosim::latency::LatencyPlan::of(&s);
    let d = delay_ticks.unwrap_or(plan.loop_delay_ticks());
    if d > max_delay_ticks {
        return Err(usage(format!(
            "--delay-ticks {d}: must not exceed --max-delay-ticks {max_delay_ticks}"
        )));
    }
    let kd = finite_arg("kd", kd.unwrap_or(s.controller.kd))?;
    let m = Model::from_scenario(&s);
    let l = Linear::of(&m);
    let h = s.sim.tick_s;
    let t = n as f64 * h;
    let st = sampled::sampled_kp_stability(&l, h, n, d, kd, s.controller.ki).map_err(usage)?;
    let cont = analysis::kp_stability(&l, kd, s.controller.ki).map_err(usage)?;
    let g = Gains::of(&m);
    let sl = sampled::SampledLoop::new(&l, h, n, d).map_err(usage)?;
    let radius = sl.spectral_radius(g);
    let margin = match sampled::sampled_delay_margin(&l, h, n, g, max_delay_ticks) {
        Ok(m) => Some(m),
        Err(analysis::AnalysisError::UnstableWithoutDelay { .. }) => None,
        Err(e) => return Err(usage(e)),
    };
    let cont_margin = analysis::delay_margin(&l, g).ok();
    // Where a root crosses the unit circle: z = 1, z = −1, or a pair at angle ωT.
    let end_json = |c: Option<analysis::Crossing>| match c {
        None => Value::Null,
        Some(c) => json!({
            "kp": c.value,
            "omega_rad_s": c.omega_rad_s,
            "z": if c.omega_rad_s == 0.0 { "1" } else if (c.omega_rad_s * t - std::f64::consts::PI).abs() < 1e-9 { "-1" } else { "pair" },
        }),
    };
    let v = json!({
        "model": s.model.kind.name(),
        "period_ticks": n,
        "period_s": t,
        "sample_rate_hz": 1.0 / t,
        "delay_ticks": d,
        "tick_s": h,
        "kd": kd,
        "ki": s.controller.ki,
        "intervals": st.intervals.iter().map(|iv| json!({"lo": end_json(iv.lo), "hi": end_json(iv.hi)})).collect::<Vec<_>>(),
        "confirmed_by_eigenvalues": st.confirmed_by_eigenvalues,
        "continuous_intervals": cont.intervals.iter().map(interval_json).collect::<Vec<_>>(),
        "gains": {"kp": g.kp, "kd": g.kd, "ki": g.ki},
        "spectral_radius": radius,
        "stable": radius < 1.0,
        "equivalent_abscissa_per_s": radius.ln() / t,
        "critical_delay_ticks": margin.and_then(|m| m.critical_delay_ticks),
        "critical_delay_s": margin.and_then(|m| m.critical_delay_ticks).map(|d| d as f64 * h),
        "delay_searched_to_ticks": margin.map(|m| m.searched_to_ticks),
        "continuous_delay_margin_s": cont_margin.and_then(|m| m.delay_margin_s),
    });
    print(a.json, &v, || {
        let mut o = format!(
            "sampled loop of the {} model: controller every {n} ticks (T = {:.3} µs, {:.1} Hz), zero-order hold, total loop delay {d} ticks ({:.3} µs)\n",
            s.model.kind.name(),
            t * 1e6,
            1.0 / t,
            d as f64 * h * 1e6
        );
        o += &format!("stable K_p at K_d = {kd} (K_i {}):\n", s.controller.ki);
        if st.intervals.is_empty() {
            o += "  none: no K_p stabilises the sampled loop at this K_d\n";
        }
        let end = |c: Option<analysis::Crossing>, inf: &str| match c {
            None => inf.to_string(),
            Some(c) if c.omega_rad_s == 0.0 => format!("{:.4} (z = 1)", c.value),
            Some(c) if (c.omega_rad_s * t - std::f64::consts::PI).abs() < 1e-9 => {
                format!("{:.4} (z = -1)", c.value)
            }
            Some(c) => format!("{:.4} (pair at {:.4} rad/s)", c.value, c.omega_rad_s),
        };
        for iv in &st.intervals {
            o += &format!("  {} < K_p < {}\n", end(iv.lo, "-inf"), end(iv.hi, "+inf"));
        }
        for iv in &cont.intervals {
            o += &format!(
                "  continuous loop, no delay: {} < K_p < {}\n",
                iv.lo.map_or("-inf".into(), |c| format!("{:.4}", c.value)),
                iv.hi.map_or("+inf".into(), |c| format!("{:.4}", c.value))
            );
        }
        o += &format!(
            "  eigenvalue check: {}\n",
            if st.confirmed_by_eigenvalues {
                "agrees"
            } else {
                "DISAGREES"
            }
        );
        o += &format!(
            "at the scenario's gains (K_p {}, K_d {}, K_i {}): spectral radius {:.9} ({}; ln ρ / T = {:.4} 1/s)\n",
            g.kp, g.kd, g.ki, radius,
            if radius < 1.0 { "stable" } else { "unstable" },
            radius.ln() / t
        );
        o += &match margin {
            None => "delay margin: the sampled loop is unstable without delay\n".to_string(),
            Some(m) => match m.critical_delay_ticks {
                Some(c) => format!(
                    "delay margin: unstable from a total loop delay of {c} ticks ({:.3} µs); stable up to {} ticks\n",
                    c as f64 * h * 1e6,
                    c - 1
                ),
                None => format!("delay margin: stable for every total loop delay up to {} ticks\n", m.searched_to_ticks),
            },
        };
        if let Some(cm) = cont_margin.and_then(|m| m.delay_margin_s) {
            o += &format!(
                "  continuous controller: {:.3} µs of dead time on the output ({:.2} ticks)\n",
                cm * 1e6,
                cm / h
            );
        }
        o
    })
}
