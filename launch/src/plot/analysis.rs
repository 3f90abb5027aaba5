//! Plots of the analyses: the stability map, the root locus, bifurcation branches, the delay
//! spectrum and the open-loop phase portrait.

use super::*;

/// Draws the K_p–K_d stability map: stable cells shaded, the exact left and right boundaries
/// as lines, and a marker wherever the boundary is a Hopf crossing (complex pair).
pub fn stability_map_png(map: &StabilityMap, model: &str, out: emslev_sys::Output) -> Result<()> {
    register_font();
    let kp_lo = map.cells.iter().map(|c| c.kp).fold(f64::INFINITY, f64::min);
    let kp_hi = map
        .cells
        .iter()
        .map(|c| c.kp)
        .fold(f64::NEG_INFINITY, f64::max);
    let kd_lo = map.cells.iter().map(|c| c.kd).fold(f64::INFINITY, f64::min);
    let kd_hi = map
        .cells
        .iter()
        .map(|c| c.kd)
        .fold(f64::NEG_INFINITY, f64::max);
    let (kp_hi, kd_hi) = (
        if kp_hi > kp_lo { kp_hi } else { kp_lo + 1.0 },
        if kd_hi > kd_lo { kd_hi } else { kd_lo + 1.0 },
    );
    let mut kps: Vec<f64> = map.cells.iter().map(|c| c.kp).collect();
    kps.sort_by(f64::total_cmp);
    kps.dedup();
    let mut kds: Vec<f64> = map.cells.iter().map(|c| c.kd).collect();
    kds.sort_by(f64::total_cmp);
    kds.dedup();
    let dkp = if kps.len() > 1 {
        (kp_hi - kp_lo) / (kps.len() - 1) as f64
    } else {
        kp_hi - kp_lo
    };
    let dkd = if kds.len() > 1 {
        (kd_hi - kd_lo) / (kds.len() - 1) as f64
    } else {
        kd_hi - kd_lo
    };

    render(out, (900, 700), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("Stability map, {model} model (exact boundaries)"),
                ("sans-serif", 24),
            )
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(
                kp_lo - dkp / 2.0..kp_hi + dkp / 2.0,
                kd_lo - dkd / 2.0..kd_hi + dkd / 2.0,
            )
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc("K_p  [V/m]")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .y_desc("K_d  [V·s/m]")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(draw_err)?;
        let stable = RGBColor(170, 220, 170);
        chart
            .draw_series(map.cells.iter().filter(|c| c.stable).map(|c| {
                Rectangle::new(
                    [
                        (c.kp - dkp / 2.0, c.kd - dkd / 2.0),
                        (c.kp + dkp / 2.0, c.kd + dkd / 2.0),
                    ],
                    stable.filled(),
                )
            }))
            .map_err(draw_err)?
            .label("stable (Liénard–Chipart)")
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], stable.filled()));
        let mut left = Vec::new();
        let mut right = Vec::new();
        let mut hopf = Vec::new();
        for b in &map.boundaries {
            if let Some(iv) = b.intervals.first() {
                if let Some(l) = iv.lo {
                    left.push((l.value, b.kd));
                }
                if let Some(h) = b.intervals.last().and_then(|iv| iv.hi) {
                    right.push((h.value, b.kd));
                    if h.is_hopf() {
                        hopf.push((h.value, b.kd));
                    }
                }
            }
        }
        let clip = |v: &Vec<(f64, f64)>| -> Vec<(f64, f64)> {
            v.iter()
                .copied()
                .filter(|(kp, _)| *kp >= kp_lo - dkp && *kp <= kp_hi + dkp)
                .collect()
        };
        chart
            .draw_series(LineSeries::new(clip(&left), BLUE.stroke_width(2)))
            .map_err(draw_err)?
            .label("left boundary (real root through 0)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLUE.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(clip(&right), RED.stroke_width(2)))
            .map_err(draw_err)?
            .label("right boundary")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], RED.stroke_width(2)));
        let step = (hopf.len() / 12).max(1);
        chart
            .draw_series(
                clip(&hopf)
                    .into_iter()
                    .step_by(step)
                    .map(|p| Circle::new(p, 4, BLACK.filled())),
            )
            .map_err(draw_err)?
            .label("Hopf point (complex pair crosses)")
            .legend(|(x, y)| Circle::new((x + 7, y), 4, BLACK.filled()));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(draw_err)?;
        root.present().map_err(draw_err)?;
        Ok(())
    })
}

/// `analyze locus`: the eigenvalues in the complex plane, each value's set coloured from the
/// first value (blue) to the last (red); the imaginary axis drawn; crossings listed.
pub fn locus_png(
    key: &str,
    rows: &[(f64, Vec<emslev_cosim::analysis::Complex<f64>>)],
    crossings: &[f64],
    out: emslev_sys::Output,
) -> Result<()> {
    register_font();
    let pts: Vec<(usize, f64, f64)> = rows
        .iter()
        .enumerate()
        .flat_map(|(i, (_, e))| e.iter().map(move |c| (i, c.re, c.im)))
        .filter(|p| p.1.is_finite() && p.2.is_finite())
        .collect();
    if pts.is_empty() {
        return Err(anyhow!("no eigenvalues to draw"));
    }
    // Zoom on the slow roots: the real axis from the 10th percentile of the real parts.
    let mut re: Vec<f64> = pts.iter().map(|p| p.1).collect();
    re.sort_by(f64::total_cmp);
    let lo = re[re.len() / 10].min(-1.0);
    let hi = re[re.len() - 1].max(1.0);
    let span = hi - lo;
    let (x0, x1) = (lo - 0.05 * span, hi + 0.05 * span);
    let ymax = pts
        .iter()
        .filter(|p| p.1 >= x0)
        .map(|p| p.2.abs())
        .fold(1.0f64, f64::max)
        * 1.1;
    render(out, (1000, 750), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let first = rows.first().map_or(0.0, |r| r.0);
        let last = rows.last().map_or(0.0, |r| r.0);
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("Root locus: {key} = {first} (blue) … {last} (red)"),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, -ymax..ymax)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc("Re λ  [1/s]")
            .y_desc("Im λ  [rad/s]")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(draw_err)?;
        chart
            .draw_series(LineSeries::new(
                vec![(0.0, -ymax), (0.0, ymax)],
                BLACK.stroke_width(1),
            ))
            .map_err(draw_err)?;
        let n = rows.len().max(2) - 1;
        chart
            .draw_series(pts.iter().filter(|p| p.1 >= x0).map(|&(i, x, y)| {
                let f = i as f64 / n as f64;
                let c = RGBColor((255.0 * f) as u8, 40, (255.0 * (1.0 - f)) as u8);
                Circle::new((x, y), 2, c.filled())
            }))
            .map_err(draw_err)?;
        let note = if crossings.is_empty() {
            "no crossing of the imaginary axis".to_string()
        } else {
            format!(
                "crosses the imaginary axis at {key} = {}",
                crossings
                    .iter()
                    .map(|c| format!("{c:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        root.draw(&Text::new(note, (90, 60), ("sans-serif", 15)))
            .map_err(draw_err)?;
        root.present().map_err(draw_err)?;
        Ok(())
    })
}

/// Bifurcation diagram: the equilibrium on the value axis (thick where stable) and each branch
/// of cycles as gap amplitude against the value (blue stable, red unstable), folds marked.
pub fn bifurcation_png(
    key: &str,
    eq: &[(f64, Option<f64>)],
    branches: &[emslev_cosim::cycles::Branch],
    out: emslev_sys::Output,
) -> Result<()> {
    register_font();
    let xs: Vec<f64> = eq
        .iter()
        .map(|e| e.0)
        .chain(branches.iter().flat_map(|b| b.orbits.iter().map(|o| o.p)))
        .collect();
    let (x0, x1) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    if !(x0.is_finite() && x1 > x0) {
        return Err(anyhow!("nothing to draw"));
    }
    let ymax = branches
        .iter()
        .flat_map(|b| b.orbits.iter().map(|o| o.amplitude * 1e3))
        .fold(0.1f64, f64::max)
        * 1.1;
    render(out, (1000, 700), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("Bifurcation diagram over {key}"),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, -0.02 * ymax..ymax)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc(key)
            .y_desc("gap amplitude of the cycle  [mm]")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(draw_err)?;
        for w in eq.windows(2) {
            let stable = w[0].1.is_some_and(|a| a < 0.0) && w[1].1.is_some_and(|a| a < 0.0);
            let style = if stable {
                BLACK.stroke_width(4)
            } else {
                RED.mix(0.5).stroke_width(1)
            };
            chart
                .draw_series(LineSeries::new(vec![(w[0].0, 0.0), (w[1].0, 0.0)], style))
                .map_err(draw_err)?;
        }
        let blue = RGBColor(30, 80, 220);
        for b in branches {
            for w in b.orbits.windows(2) {
                let stable = w[0].stable && w[1].stable;
                let pts = vec![
                    (w[0].p, w[0].amplitude * 1e3),
                    (w[1].p, w[1].amplitude * 1e3),
                ];
                if stable {
                    chart
                        .draw_series(LineSeries::new(pts, blue.stroke_width(3)))
                        .map_err(draw_err)?;
                } else {
                    chart
                        .draw_series(DashedLineSeries::new(pts, 6, 4, RED.stroke_width(2)))
                        .map_err(draw_err)?;
                }
            }
            chart
                .draw_series(
                    b.folds
                        .iter()
                        .map(|f| Cross::new((f.p, f.amplitude * 1e3), 6, BLACK.stroke_width(2))),
                )
                .map_err(draw_err)?;
            chart
                .draw_series(std::iter::once(Circle::new(
                    (b.hopf.p, 0.0),
                    5,
                    BLACK.filled(),
                )))
                .map_err(draw_err)?;
        }
        root.draw(&Text::new(
        "equilibrium: thick black stable, thin red unstable; cycles: blue stable, red dashed unstable; × fold, • Hopf",
        (90, 60),
        ("sans-serif", 14),
    ))
    .map_err(draw_err)?;
        root.present().map_err(draw_err)?;
        Ok(())
    })
}

/// Real parts of the rightmost characteristic roots against the delay (thesis Figs. 9.3–9.5).
pub fn delay_spectrum_png(
    rows: &[(f64, Vec<emslev_cosim::analysis::Complex<f64>>)],
    crossing_s: Option<f64>,
    exact_s: Option<f64>,
    placement: emslev_cosim::delay::Placement,
    out: emslev_sys::Output,
) -> Result<()> {
    register_font();
    let pts: Vec<(f64, f64, f64)> = rows
        .iter()
        .flat_map(|(t, r)| r.iter().map(move |c| (t * 1e6, c.re, c.im.abs())))
        .collect();
    if pts.is_empty() {
        return Err(anyhow!("no roots to draw"));
    }
    let x1 = rows.last().map_or(1.0, |r| r.0 * 1e6).max(1e-3);
    let x0 = rows.first().map_or(0.0, |r| r.0 * 1e6);
    let (lo, hi) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
            (l.min(p.1), h.max(p.1))
        });
    let pad = 0.05 * (hi - lo).max(1e-3);
    render(out, (1000, 650), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "Rightmost roots against the delay ({})",
                    match placement {
                        emslev_cosim::delay::Placement::Output => "delay on the controller output",
                        emslev_cosim::delay::Placement::Thesis => "thesis eqs. 9.5–9.7",
                    }
                ),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, (lo - pad).min(-pad)..(hi + pad).max(pad))
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc("delay  [µs]")
            .y_desc("Re λ  [1/s]")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(draw_err)?;
        chart
            .draw_series(LineSeries::new(
                vec![(x0, 0.0), (x1, 0.0)],
                BLACK.stroke_width(1),
            ))
            .map_err(draw_err)?;
        chart
            .draw_series(pts.iter().map(|&(t, re, im)| {
                let c = if im > 0.0 {
                    RGBColor(30, 80, 220)
                } else {
                    RGBColor(220, 120, 0)
                };
                Circle::new((t, re), 2, c.filled())
            }))
            .map_err(draw_err)?;
        if let Some(m) = exact_s {
            let m = m * 1e6;
            if m >= x0 && m <= x1 {
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(m, lo - pad), (m, hi + pad)],
                        6,
                        4,
                        RED.stroke_width(2),
                    ))
                    .map_err(draw_err)?;
            }
        }
        let note = format!(
        "blue: complex pairs, orange: real roots; red dashed: exact delay margin {}; crossing found {}",
        exact_s.map_or("none".into(), |m| format!("{:.2} µs", m * 1e6)),
        crossing_s.map_or("none".into(), |m| format!("{:.2} µs", m * 1e6)),
    );
        root.draw(&Text::new(note, (90, 60), ("sans-serif", 14)))
            .map_err(draw_err)?;
        root.present().map_err(draw_err)?;
        Ok(())
    })
}

/// The open-loop phase portrait: the four classes as coloured cells, the separatrices and the
/// saddle (thesis Fig. 4.3).
pub fn open_loop_png(
    op: &emslev_cosim::analysis::OpenLoopPortrait,
    gaps: &emslev_cosim::analysis::GridRange,
    rates: &emslev_cosim::analysis::GridRange,
    classes: &[Vec<emslev_cosim::analysis::OpenLoopClass>],
    out: emslev_sys::Output,
) -> Result<()> {
    register_font();
    let (g0, g1) = (
        gaps.start.min(gaps.end) * 1e3,
        gaps.start.max(gaps.end) * 1e3,
    );
    let (r0, r1) = (rates.start.min(rates.end), rates.start.max(rates.end));
    if !(g1 > g0 && r1 > r0) {
        return Err(anyhow!("the grid needs a range in both gap and rate"));
    }
    render(out, (1000, 750), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Open-loop vehicle, current held: behaviour classes (thesis Fig. 4.3)",
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(g0..g1, r0..r1)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc("initial gap  [mm]")
            .y_desc("initial gap rate  [m/s] (positive: away from the rail)")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(draw_err)?;
        let colour = |n: u8| match n {
            1 => RGBColor(250, 200, 120),
            2 => RGBColor(250, 150, 150),
            3 => RGBColor(150, 190, 250),
            4 => RGBColor(170, 230, 170),
            _ => RGBColor(0, 0, 0),
        };
        let dg = if gaps.n > 1 {
            (gaps.at(1) - gaps.at(0)).abs() * 1e3
        } else {
            g1 - g0
        };
        let dr = if rates.n > 1 {
            (rates.at(1) - rates.at(0)).abs()
        } else {
            r1 - r0
        };
        chart
            .draw_series(classes.iter().enumerate().flat_map(|(j, row)| {
                row.iter().enumerate().map(move |(i, c)| {
                    let (x, y) = (gaps.at(i) * 1e3, rates.at(j));
                    Rectangle::new(
                        [(x - dg / 2.0, y - dr / 2.0), (x + dg / 2.0, y + dr / 2.0)],
                        colour(c.number()).filled(),
                    )
                })
            }))
            .map_err(draw_err)?;
        let zs: Vec<f64> = (0..=800)
            .map(|k| g0 + (g1 - g0) * k as f64 / 800.0)
            .filter(|z| *z > 0.0)
            .collect();
        for sign in [1.0, -1.0] {
            chart
                .draw_series(LineSeries::new(
                    zs.iter()
                        .map(|&z| (z, sign * op.separatrix_rate(z * 1e-3)))
                        .filter(|p| p.1 >= r0 && p.1 <= r1),
                    BLACK.stroke_width(2),
                ))
                .map_err(draw_err)?;
        }
        chart
            .draw_series(std::iter::once(Circle::new(
                (op.saddle_m * 1e3, 0.0),
                6,
                BLACK.filled(),
            )))
            .map_err(draw_err)?;
        root.draw(&Text::new(
        "1 falls away, weight wins (orange) · 2 falls away, speed wins (red) · 3 pulled to the rail (blue) · 4 stuck at the rail (green); black: separatrices, • saddle",
        (90, 60),
        ("sans-serif", 13),
    ))
    .map_err(draw_err)?;
        root.present().map_err(draw_err)?;
        Ok(())
    })
}
