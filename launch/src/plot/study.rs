//! Plots of the studies: the critical delay, the basin of attraction, the vehicle–track
//! interaction and the speed study.

use super::*;

/// Growth rate of the gap oscillation against the injected delay, with the exact delay margin
/// (and the Taylor figure) marked.
pub fn delay_study_png(d: &emslev_cosim::study::DelayStudy, out: emslev_sys::Output) -> Result<()> {
    register_font();
    let per = if d.link == emslev_cosim::study::DelayLink::Both {
        2.0
    } else {
        1.0
    };
    let base = d
        .loop_delay_s
        .zip(d.critical_delay_s)
        .map_or(0.5 * d.tick_s, |(l, c)| l - per * c);
    let pts: Vec<(f64, f64)> = d
        .growth_rate_per_delay
        .iter()
        .map(|&(k, g)| {
            (
                (base + per * k as f64 * d.tick_s) * 1e6,
                if g.is_finite() { g } else { f64::NAN },
            )
        })
        .collect();
    let finite: Vec<(f64, f64)> = pts.iter().copied().filter(|p| p.1.is_finite()).collect();
    let x_hi = pts.iter().map(|p| p.0).fold(1.0f64, f64::max) * 1.05;
    let (y_lo, y_hi) = finite
        .iter()
        .fold((-0.1f64, 0.1f64), |(l, h), p| (l.min(p.1), h.max(p.1)));
    let pad = 0.1 * (y_hi - y_lo);
    render(out, (900, 600), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "Delay study ({:?} link): growth rate of the gap oscillation",
                    d.link
                ),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..x_hi, (y_lo - pad)..(y_hi + pad))
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc("total loop delay (injected + h/2)  [µs]")
            .y_desc("envelope growth rate  [1/s]")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(draw_err)?;
        chart
            .draw_series(LineSeries::new(
                vec![(0.0, 0.0), (x_hi, 0.0)],
                BLACK.mix(0.4),
            ))
            .map_err(draw_err)?;
        chart
            .draw_series(LineSeries::new(finite.clone(), BLUE.stroke_width(2)))
            .map_err(draw_err)?
            .label("co-simulation runs")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLUE.stroke_width(2)));
        chart
            .draw_series(finite.iter().map(|p| Circle::new(*p, 3, BLUE.filled())))
            .map_err(draw_err)?;
        if let Some(m) = d.analytic_delay_margin_s {
            let x = m * 1e6;
            chart
                .draw_series(LineSeries::new(
                    vec![(x, y_lo - pad), (x, y_hi + pad)],
                    RED.stroke_width(2),
                ))
                .map_err(draw_err)?
                .label(format!("exact delay margin {x:.1} µs"))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], RED.stroke_width(2)));
        }
        if let Some(m) = d.taylor_delay_margin_s {
            let x = m * 1e6;
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(x, y_lo - pad), (x, y_hi + pad)],
                    6,
                    4,
                    GREEN.stroke_width(1),
                ))
                .map_err(draw_err)?
                .label(format!("Taylor (ch. 9) {x:.1} µs"))
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 15, y)], GREEN.stroke_width(1))
                });
        }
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

/// The basin of attraction: caught starts shaded, the outer boundary drawn along the cell
/// edges between caught and not caught, the equilibrium marked.
pub fn basin_png(
    b: &emslev_cosim::study::Basin,
    s: &emslev_cosim::Scenario,
    edge: Option<&emslev_cosim::study::BasinEdge>,
    out: emslev_sys::Output,
) -> Result<()> {
    register_font();
    let (g, r) = (&b.gaps_m, &b.gap_rates_m_s);
    let dg = if g.len() > 1 {
        (g[g.len() - 1] - g[0]) / (g.len() - 1) as f64
    } else {
        1e-3
    } * 1e3;
    let dr = if r.len() > 1 {
        (r[r.len() - 1] - r[0]) / (r.len() - 1) as f64
    } else {
        0.1
    };
    render(out, (900, 700), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let mut c = ChartBuilder::on(&root)
            .caption(
                format!(
                    "Caught and held: K_p {}, K_d {}, force switch {}",
                    s.controller.kp,
                    s.controller.kd,
                    if s.model.force_switch { "on" } else { "off" }
                ),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(
                (g[0] * 1e3 - dg / 2.0)..(g[g.len() - 1] * 1e3 + dg / 2.0),
                (r[0] - dr / 2.0)..(r[r.len() - 1] + dr / 2.0),
            )
            .map_err(draw_err)?;
        c.configure_mesh()
            .x_desc("initial gap  [mm]")
            .y_desc("initial gap rate  [m/s]")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(draw_err)?;
        let green = RGBColor(170, 220, 170);
        let mut cells = Vec::new();
        let mut edges = Vec::new();
        for (j, row) in b.caught.iter().enumerate() {
            for (i, &ok) in row.iter().enumerate() {
                let (x, y) = (g[i] * 1e3, r[j]);
                if ok {
                    cells.push(Rectangle::new(
                        [(x - dg / 2.0, y - dr / 2.0), (x + dg / 2.0, y + dr / 2.0)],
                        green.filled(),
                    ));
                }
                // Edges to the right and above where the classification changes (or at the border).
                let right = row.get(i + 1).copied().unwrap_or(false);
                if ok != right {
                    edges.push(vec![
                        (x + dg / 2.0, y - dr / 2.0),
                        (x + dg / 2.0, y + dr / 2.0),
                    ]);
                }
                let up = b.caught.get(j + 1).is_some_and(|rw| rw[i]);
                if ok != up {
                    edges.push(vec![
                        (x - dg / 2.0, y + dr / 2.0),
                        (x + dg / 2.0, y + dr / 2.0),
                    ]);
                }
                if i == 0 && ok {
                    edges.push(vec![
                        (x - dg / 2.0, y - dr / 2.0),
                        (x - dg / 2.0, y + dr / 2.0),
                    ]);
                }
                if j == 0 && ok {
                    edges.push(vec![
                        (x - dg / 2.0, y - dr / 2.0),
                        (x + dg / 2.0, y - dr / 2.0),
                    ]);
                }
            }
        }
        c.draw_series(cells)
            .map_err(draw_err)?
            .label("caught and held")
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], green.filled()));
        c.draw_series(
            edges
                .into_iter()
                .map(|e| PathElement::new(e, BLACK.stroke_width(2))),
        )
        .map_err(draw_err)?;
        if let Some(e) = edge {
            let (x0, x1) = (g[0] * 1e3 - dg / 2.0, g[g.len() - 1] * 1e3 + dg / 2.0);
            let (y0, y1) = (r[0] - dr / 2.0, r[r.len() - 1] + dr / 2.0);
            let inside = move |p: &(f64, f64)| p.0 >= x0 && p.0 <= x1 && p.1 >= y0 && p.1 <= y1;
            let blue = RGBColor(30, 80, 220);
            c.draw_series(
                e.points
                    .iter()
                    .map(|p| (p[0] * 1e3, p[1]))
                    .filter(inside)
                    .map(|p| Circle::new(p, 3, blue.filled())),
            )
            .map_err(draw_err)?
            .label("edge (bisected)")
            .legend(move |(x, y)| Circle::new((x + 7, y), 3, blue.filled()));
            for cy in &e.unstable_cycles {
                let mut pts: Vec<(f64, f64)> =
                    cy.trace.iter().map(|q| (q[0] * 1e3, q[1])).collect();
                if let Some(&p0) = pts.first() {
                    pts.push(p0);
                }
                c.draw_series(LineSeries::new(
                    pts.into_iter().filter(inside),
                    RED.stroke_width(2),
                ))
                .map_err(draw_err)?
                .label("unstable cycle (projection)")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], RED.stroke_width(2)));
            }
            if let Some(sd) = e.saddle {
                let p = (sd[0] * 1e3, 0.0);
                if inside(&p) {
                    c.draw_series(std::iter::once(TriangleMarker::new(p, 7, BLACK.filled())))
                        .map_err(draw_err)?
                        .label("negative-current saddle")
                        .legend(|(x, y)| TriangleMarker::new((x + 7, y), 5, BLACK.filled()));
                }
            }
        }
        c.draw_series(std::iter::once(Cross::new(
            (s.magnet.target_gap_m * 1e3, 0.0),
            7,
            RED.stroke_width(2),
        )))
        .map_err(draw_err)?
        .label("equilibrium")
        .legend(|(x, y)| Cross::new((x + 7, y), 5, RED.stroke_width(2)));
        c.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(draw_err)?;
        root.present().map_err(draw_err)?;
        Ok(())
    })
}

/// The interaction study: gap (coupled and rigid), vehicle displacement, beam deflection and
/// force on the beam against time.
pub fn interaction_png(
    r: &emslev_cosim::study::Interaction,
    s: &emslev_cosim::Scenario,
    out: emslev_sys::Output,
) -> Result<()> {
    register_font();
    let p = s.params();
    let mut c = s.clone();
    c.model.kind = emslev_cosim::ModelKind::Coupled;
    let eq = emslev_cosim::model::Model::from_scenario(&c).equilibrium();
    render(out, (1000, 900), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root
            .titled(
                &format!(
                    "Vehicle–track interaction, K_p {}, K_d {}",
                    s.controller.kp, s.controller.kd
                ),
                ("sans-serif", 20),
            )
            .map_err(draw_err)?;
        let panels = root.split_evenly((4, 1));
        let t_end = r.coupled.last().map_or(1.0, |x| x.t_s).max(1e-9);
        type G = fn(&emslev_cosim::sim::Sample, f64) -> f64;
        let rows: [(&str, G, f64, bool); 4] = [
            (
                "gap − δ₀ [µm]",
                |x, e| (x.gap_m - e) * 1e6,
                p.target_gap_m,
                true,
            ),
            (
                "vehicle z − z* [µm]",
                |x, e| (x.z_m - e) * 1e6,
                eq[emslev_cosim::model::Z],
                false,
            ),
            (
                "beam w − w* [µm]",
                |x, e| (x.w_m - e) * 1e6,
                eq[emslev_cosim::model::W],
                false,
            ),
            (
                "force − m g [N]",
                |x, e| x.force_n - e,
                p.mass_kg * p.gravity_m_s2,
                false,
            ),
        ];
        for (area, (name, get, eqv, with_rigid)) in panels.iter().zip(rows) {
            let pc: Vec<(f64, f64)> = r.coupled.iter().map(|x| (x.t_s, get(x, eqv))).collect();
            let pr: Vec<(f64, f64)> = if with_rigid {
                r.rigid.iter().map(|x| (x.t_s, get(x, eqv))).collect()
            } else {
                Vec::new()
            };
            let (lo, hi) = pc
                .iter()
                .chain(&pr)
                .fold((0.0f64, 0.0f64), |(l, h), q| (l.min(q.1), h.max(q.1)));
            let pad = ((hi - lo) * 0.08).max(1e-9);
            let mut ch = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(22)
                .y_label_area_size(75)
                .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))
                .map_err(draw_err)?;
            ch.configure_mesh()
                .y_desc(name)
                .x_labels(8)
                .y_labels(4)
                .label_style(("sans-serif", 12))
                .axis_desc_style(("sans-serif", 13))
                .draw()
                .map_err(draw_err)?;
            ch.draw_series(LineSeries::new(pc, BLUE.stroke_width(1)))
                .map_err(draw_err)?
                .label("coupled")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLUE));
            if with_rigid {
                ch.draw_series(LineSeries::new(pr, RED.stroke_width(1)))
                    .map_err(draw_err)?
                    .label("rigid track")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], RED));
                ch.configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 12))
                    .draw()
                    .map_err(draw_err)?;
            }
        }
        root.present().map_err(draw_err)?;
        Ok(())
    })
}

/// `study speed`: the dynamic amplification and the worst magnet's largest gap deviation
/// against speed, the critical speeds 2 f₁ L / i marked.
pub fn speed_study_png(
    rows: &[emslev_cosim::study::SpeedRow],
    critical_m_s: &[f64],
    out: emslev_sys::Output,
) -> Result<()> {
    register_font();
    let daf: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.amplification.is_finite())
        .map(|r| (r.speed_kmh, r.amplification))
        .collect();
    let dev: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| {
            (
                r.speed_kmh,
                r.max_gap_deviation_m.iter().copied().fold(0.0, f64::max) * 1e3,
            )
        })
        .filter(|p| p.1.is_finite())
        .collect();
    let x_hi = rows.iter().map(|r| r.speed_kmh).fold(1.0f64, f64::max) * 1.02;
    let y1 = daf.iter().map(|p| p.1).fold(1.2f64, f64::max) * 1.1;
    let y2 = dev.iter().map(|p| p.1).fold(0.1f64, f64::max) * 1.1;
    render(out, (1000, 650), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Speed study: guideway amplification and gap deviation",
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .right_y_label_area_size(70)
            .build_cartesian_2d(0.0..x_hi, 0.0..y1)
            .map_err(draw_err)?
            .set_secondary_coord(0.0..x_hi, 0.0..y2);
        chart
            .configure_mesh()
            .x_desc("speed  [km/h]")
            .y_desc("dynamic amplification (mid-span)")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(draw_err)?;
        chart
            .configure_secondary_axes()
            .y_desc("largest |gap − target|, worst magnet  [mm]")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(draw_err)?;
        let marks: Vec<f64> = critical_m_s
            .iter()
            .map(|c| c * 3.6)
            .filter(|x| *x <= x_hi)
            .collect();
        for (i, &x) in marks.iter().enumerate() {
            let series = chart
                .draw_series(DashedLineSeries::new(
                    vec![(x, 0.0), (x, y1)],
                    6,
                    4,
                    BLACK.mix(0.5).stroke_width(1),
                ))
                .map_err(draw_err)?;
            if i == 0 {
                series
                    .label("critical speeds 2f₁L/i")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLACK.mix(0.5)));
            }
        }
        let ended: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.event.is_some())
            .map(|r| {
                (
                    r.speed_kmh,
                    r.max_gap_deviation_m.iter().copied().fold(0.0, f64::max) * 1e3,
                )
            })
            .collect();
        if !ended.is_empty() {
            chart
                .draw_secondary_series(
                    ended
                        .iter()
                        .map(|p| Cross::new((p.0, p.1.min(y2)), 7, BLACK.stroke_width(2))),
                )
                .map_err(draw_err)?
                .label("run ended by an event (rail contact, falling away)")
                .legend(|(x, y)| Cross::new((x + 7, y), 5, BLACK.stroke_width(2)));
        }
        chart
            .draw_series(LineSeries::new(daf.clone(), BLUE.stroke_width(2)))
            .map_err(draw_err)?
            .label("amplification")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLUE.stroke_width(2)));
        chart
            .draw_series(daf.iter().map(|p| Circle::new(*p, 3, BLUE.filled())))
            .map_err(draw_err)?;
        chart
            .draw_secondary_series(LineSeries::new(dev.clone(), RED.stroke_width(2)))
            .map_err(draw_err)?
            .label("gap deviation (right axis)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], RED.stroke_width(2)));
        chart
            .draw_secondary_series(dev.iter().map(|p| Circle::new(*p, 3, RED.filled())))
            .map_err(draw_err)?;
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

/// `study tracks`: the worst magnet's largest gap deviation against speed, a line per track
/// model (runs that ended in an event left out).
pub fn tracks_png(series: &[(&str, Vec<(f64, f64)>)], out: emslev_sys::Output) -> Result<()> {
    register_font();
    let x_hi = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.0))
        .fold(1.0f64, f64::max)
        * 1.05;
    let y_hi = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.1))
        .fold(0.1f64, f64::max)
        * 1.15;
    let colours = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    render(out, (1000, 650), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption("The same vehicle over each track model", ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..x_hi, 0.0..y_hi)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc("speed  [km/h]")
            .y_desc("largest |gap − target|, worst magnet  [mm]")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(draw_err)?;
        for (i, (name, pts)) in series.iter().enumerate() {
            let c = colours[i % colours.len()];
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                .map_err(draw_err)?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 15, y)], c.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 3, c.filled())))
                .map_err(draw_err)?;
        }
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
