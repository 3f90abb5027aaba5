//! PNG rendering with plotters and an embedded font, so plots draw on a machine without
//! system fonts (CI included).

use anyhow::{anyhow, Result};
use emslev_cosim::analysis::StabilityMap;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Registers the embedded font as plotters' "sans-serif".
pub fn register_font() {
    REGISTER.call_once(|| {
        // The font is a valid TTF compiled into the binary; failure would be a build defect.
        if plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_err() {
            tracing::warn!("embedded font could not be registered; plots will have no text");
        }
    });
}

fn draw_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing failed: {e:?}")
}

/// Draws a picture of `size` in memory, then writes it as PNG to `out`, an output opened the one
/// safe way (`emslev_sys::Output`: opened before the work, written beside its name and renamed,
/// a device or a pipe written directly).
fn render(
    mut out: emslev_sys::Output,
    (w, h): (u32, u32),
    draw: impl for<'b> FnOnce(DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>) -> Result<()>,
) -> Result<()> {
    use image::ImageEncoder as _;
    let mut buf = vec![0u8; w as usize * h as usize * 3];
    draw(BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area())?;
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(&buf, w, h, image::ColorType::Rgb8)
        .map_err(|e| anyhow!("{}: encoding the PNG: {e}", out.path().display()))?;
    out.finish()?;
    Ok(())
}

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

/// A recorded run: five time series (gap, current, voltage, force, beam deflection) with the
/// equilibrium dashed, and the phase portrait gap vs gap rate (thesis Fig. 6.8 style), drawn
/// from its samples (every tick or a decimated set) and its sensor messages.
pub(crate) fn draw_run(
    name: &str,
    samples: &[emslev_cosim::sim::Sample],
    sensor: &[emslev_cosim::msg::SensorMsg],
    s: &emslev_cosim::Scenario,
    out: emslev_sys::Output,
) -> Result<()> {
    register_font();
    if samples.is_empty() {
        return Err(anyhow!("{name}: no /plant/state samples to draw"));
    }
    let step = (samples.len() / 4000).max(1);
    let p = s.params();
    let m = emslev_cosim::model::Model::from_scenario(s);
    let eq = m.equilibrium();
    let w_star = m.eq_deflection_m();
    type Getter = fn(&emslev_cosim::sim::Sample) -> f64;
    let series: [(&str, Getter, f64, f64); 5] = [
        ("gap [mm]", |x| x.gap_m, 1e3, p.target_gap_m),
        (
            "current [A]",
            |x| x.current_a,
            1.0,
            eq[emslev_cosim::model::I],
        ),
        ("voltage [V]", |x| x.voltage_v, 1.0, p.eq_voltage_v()),
        (
            "force [kN]",
            |x| x.force_n,
            1e-3,
            p.mass_kg * p.gravity_m_s2,
        ),
        ("beam deflection [mm]", |x| x.w_m, 1e3, w_star),
    ];
    render(out, (1200, 1000), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root
            .titled(
                &format!(
                    "{} — {} model, K_p {}, K_d {}",
                    name,
                    s.model.kind.name(),
                    s.controller.kp,
                    s.controller.kd
                ),
                ("sans-serif", 20),
            )
            .map_err(draw_err)?;
        let (left, right) = root.split_horizontally(760);
        let panels = left.split_evenly((5, 1));
        let t_end = samples.last().map_or(1.0, |x| x.t_s).max(1e-9);
        for (area, (name, get, scale, eqv)) in panels.iter().zip(series) {
            // Only finite values: a diverged run's last samples (or a corrupt value) must not
            // make an infinite axis, which plotters would try to label for ever.
            let pts: Vec<(f64, f64)> = samples
                .iter()
                .step_by(step)
                .map(|x| (x.t_s, get(x) * scale))
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .collect();
            let e = if (eqv * scale).is_finite() {
                eqv * scale
            } else {
                0.0
            };
            let (lo, hi) = pts
                .iter()
                .fold((e, e), |(l, h), p| (l.min(p.1), h.max(p.1)));
            let pad = ((hi - lo) * 0.08).max(1e-9 * (hi.abs() + 1.0));
            let mut c = ChartBuilder::on(area)
                .margin(6)
                .x_label_area_size(22)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))
                .map_err(draw_err)?;
            c.configure_mesh()
                .y_desc(name)
                .x_labels(6)
                .y_labels(4)
                .label_style(("sans-serif", 12))
                .axis_desc_style(("sans-serif", 13))
                .draw()
                .map_err(draw_err)?;
            c.draw_series(DashedLineSeries::new(
                vec![(0.0, eqv * scale), (t_end, eqv * scale)],
                6,
                4,
                RED.stroke_width(1),
            ))
            .map_err(draw_err)?;
            c.draw_series(LineSeries::new(pts, BLUE.stroke_width(1)))
                .map_err(draw_err)?;
        }
        // Phase portrait: gap [mm] vs gap rate [mm/s].
        let pts: Vec<(f64, f64)> = sensor
            .iter()
            .step_by(step)
            .map(|m| (m.gap_m * 1e3, m.gap_rate_m_s * 1e3))
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        if pts.is_empty() {
            errln!(
                "plot: {} has no {} samples: the phase portrait is left out",
                name,
                emslev_cosim::msg::names::SENSOR
            );
            right
                .draw(&Text::new(
                    format!(
                        "no {} samples in this record",
                        emslev_cosim::msg::names::SENSOR
                    ),
                    (20, 40),
                    ("sans-serif", 16),
                ))
                .map_err(draw_err)?;
            root.present().map_err(draw_err)?;
            return Ok(());
        }
        let (xl, xh) = pts
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                (l.min(p.0), h.max(p.0))
            });
        let (yl, yh) = pts
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                (l.min(p.1), h.max(p.1))
            });
        let (px, py) = (((xh - xl) * 0.08).max(1e-6), ((yh - yl) * 0.08).max(1e-6));
        let mut c = ChartBuilder::on(&right)
            .caption("phase portrait", ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((xl - px)..(xh + px), (yl - py)..(yh + py))
            .map_err(draw_err)?;
        c.configure_mesh()
            .x_desc("gap [mm]")
            .y_desc("gap rate [mm/s]")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(draw_err)?;
        c.draw_series(LineSeries::new(pts.clone(), BLUE.stroke_width(1)))
            .map_err(draw_err)?;
        if let Some(first) = pts.first() {
            c.draw_series(std::iter::once(Circle::new(
                *first,
                5,
                BLACK.stroke_width(2),
            )))
            .map_err(draw_err)?;
        }
        c.draw_series(std::iter::once(Cross::new(
            (p.target_gap_m * 1e3, 0.0),
            6,
            RED.stroke_width(2),
        )))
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

/// `emslev plot MCAP --out PNG`.
/// The record is streamed a chunk at a time and decimated to 4 000–8 000 points per series
/// (evenly spaced ticks), so any record length draws in bounded memory.
pub(crate) fn command(mcap: &Path, out: &emslev_sys::OutFile) -> Result<()> {
    use emslev_cosim::replay::Decimator;
    // A guideway record (one channel per magnet) gets its per-magnet plots.
    let seen = std::cell::Cell::new(0u32);
    let mut guideway = false;
    let probe = emslev_cosim::log::Recording::scan_until(
        mcap,
        &mut |c, _, _| {
            seen.set(seen.get() + 1);
            guideway |= c.topic == emslev_cosim::msg::names::MAGNET1_STATE;
        },
        &|| seen.get() >= 200,
    )
    .map_err(crate::usage)?;
    // The record is an input now (it was opened): the PNG may not replace it.
    let png = out.create("--out").map_err(crate::file_err)?;
    if guideway {
        let ticks = emslev_cosim::replay::scenario_of(&probe, &[])
            .map(|s| s.ticks())
            .unwrap_or(3000);
        let (g, read, name) = read_guideway(mcap, (ticks / 3000).max(1))?;
        draw_guideway(&name, &g, png)?;
        outln!(
            "{} drawn from {} ({read} ticks, {} magnets)",
            out.display(),
            mcap.display(),
            g.magnets.len()
        );
        return Ok(());
    }
    let mut samples = Decimator::new(4000);
    let mut sensor = Decimator::new(4000);
    let mut ticks = 0u64;
    let rec = emslev_cosim::replay::stream_samples(
        mcap,
        &mut |k, x| {
            ticks += 1;
            samples.push(k, *x);
        },
        &mut |m| sensor.push(m.header.tick, *m),
    )
    .map_err(crate::usage)?;
    let rec = rec.trusted().map_err(crate::usage)?;
    let s = emslev_cosim::replay::scenario_of(&rec, &[]).map_err(crate::usage)?;
    let samples: Vec<_> = samples.kept.into_iter().map(|(_, x)| x).collect();
    let sensor: Vec<_> = sensor.kept.into_iter().map(|(_, m)| m).collect();
    draw_run(&rec.path, &samples, &sensor, &s, png)?;
    outln!(
        "{} drawn from {} ({ticks} ticks)",
        out.display(),
        mcap.display(),
    );
    Ok(())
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

/// One magnet's sample: (t, gap, current, voltage, force).
type MagnetPoint = (f64, f64, f64, f64, f64);

/// What a guideway record holds per tick, decimated for drawing.
#[derive(Default)]
struct GuidewaySeries {
    /// Per magnet.
    magnets: Vec<Vec<MagnetPoint>>,
    /// Per magnet: (t, deflection, irregularity) under it.
    rail: Vec<Vec<(f64, f64, f64)>>,
    /// (t, heave, pitch).
    body: Vec<(f64, f64, f64)>,
    /// (t, mid-span deflection of the watched span).
    watch: Vec<(f64, f64)>,
}

/// Every `every`-th tick of a guideway record (per magnet and per topic), in one pass.
fn read_guideway(mcap: &Path, every: u64) -> Result<(GuidewaySeries, u64, String)> {
    use emslev_cosim::codec::{decode, Encoding};
    use emslev_cosim::msg::{PlantStateMsg, RailMsg, TrackWatchMsg, VehicleStateMsg};
    let mut g = GuidewaySeries::default();
    let mut ticks = 0u64;
    let magnet_of = |topic: &str, what: &str| -> Option<usize> {
        let rest = topic.strip_prefix("/magnet/")?;
        let (j, w) = rest.split_once('/')?;
        (w == what).then(|| j.parse::<usize>().ok()).flatten()
    };
    let rec = emslev_cosim::log::Recording::scan(mcap, &mut |c, _t, data| {
        let Some(enc) = Encoding::from_message_encoding(&c.data.encoding) else {
            return;
        };
        if let Some(j) = magnet_of(c.topic, "state").filter(|j| (1..=64).contains(j)) {
            if let Ok(m) = decode::<PlantStateMsg>(enc, data) {
                if j == 1 {
                    ticks += 1;
                }
                if m.header.tick.is_multiple_of(every) {
                    if g.magnets.len() < j {
                        g.magnets.resize(j, Vec::new());
                    }
                    g.magnets[j - 1].push((
                        m.header.time_ns as f64 * 1e-9,
                        m.gap_m,
                        m.current_a,
                        m.voltage_v,
                        m.force_n,
                    ));
                }
            }
        } else if let Some(j) = magnet_of(c.topic, "rail").filter(|j| (1..=64).contains(j)) {
            if let Ok(m) = decode::<RailMsg>(enc, data) {
                if m.header.tick.is_multiple_of(every) {
                    if g.rail.len() < j {
                        g.rail.resize(j, Vec::new());
                    }
                    g.rail[j - 1].push((
                        m.header.time_ns as f64 * 1e-9,
                        m.deflection_m,
                        m.irregularity_m,
                    ));
                }
            }
        } else if c.topic == emslev_cosim::msg::names::VEHICLE_STATE {
            if let Ok(m) = decode::<VehicleStateMsg>(enc, data) {
                if m.header.tick.is_multiple_of(every) {
                    g.body
                        .push((m.header.time_ns as f64 * 1e-9, m.heave_m, m.pitch_rad));
                }
            }
        } else if c.topic == emslev_cosim::msg::names::TRACK_WATCH {
            if let Ok(m) = decode::<TrackWatchMsg>(enc, data) {
                if m.header.tick.is_multiple_of(every) {
                    g.watch
                        .push((m.header.time_ns as f64 * 1e-9, m.deflection_m));
                }
            }
        }
    })
    .map_err(crate::usage)?;
    let rec = rec.trusted().map_err(crate::usage)?;
    Ok((g, ticks, rec.path.clone()))
}

/// A guideway record: per magnet gap, current, voltage and force, the rail under each magnet
/// (deflection and irregularity), the car body's heave and pitch, and the watched span's
/// mid-span deflection, against simulated time.
fn draw_guideway(name: &str, g: &GuidewaySeries, out: emslev_sys::Output) -> Result<()> {
    register_font();
    if g.magnets.iter().all(Vec::is_empty) {
        return Err(anyhow!("{name}: no /magnet/j/state samples to draw"));
    }
    let t_hi = g
        .magnets
        .iter()
        .flat_map(|m| m.last().map(|x| x.0))
        .fold(1e-9f64, f64::max);
    render(out, (1400, 1200), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let (title, body) = root.split_vertically(40);
        title
            .titled(
                &format!("{name}: {} magnets", g.magnets.len()),
                ("sans-serif", 22),
            )
            .map_err(draw_err)?;
        let panels = body.split_evenly((3, 2));
        let colours = [&BLUE, &RED, &GREEN, &MAGENTA, &CYAN, &BLACK];
        type Line = (String, Vec<(f64, f64)>);
        let draw = |area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
                    label: &str,
                    lines: Vec<Line>|
         -> Result<()> {
            let finite = lines
                .iter()
                .flat_map(|l| l.1.iter().map(|p| p.1))
                .filter(|v| v.is_finite());
            let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
                (l.min(v), h.max(v))
            });
            let (lo, hi) = if lo.is_finite() && hi > lo {
                let pad = 0.05 * (hi - lo);
                (lo - pad, hi + pad)
            } else if lo.is_finite() {
                (lo - 1.0, lo + 1.0)
            } else {
                (-1.0, 1.0)
            };
            let mut c = ChartBuilder::on(area)
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..t_hi, lo..hi)
                .map_err(draw_err)?;
            c.configure_mesh()
                .x_desc("t  [s]")
                .y_desc(label)
                .label_style(("sans-serif", 12))
                .axis_desc_style(("sans-serif", 14))
                .draw()
                .map_err(draw_err)?;
            for (i, (name, pts)) in lines.into_iter().enumerate() {
                let col = colours[i % colours.len()];
                let pts: Vec<(f64, f64)> = pts.into_iter().filter(|p| p.1.is_finite()).collect();
                c.draw_series(LineSeries::new(pts, col.stroke_width(1)))
                    .map_err(draw_err)?
                    .label(name)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 15, y)], col.stroke_width(2))
                    });
            }
            c.configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 12))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(draw_err)?;
            Ok(())
        };
        let per_magnet = |f: fn(&MagnetPoint) -> f64| -> Vec<Line> {
            g.magnets
                .iter()
                .enumerate()
                .map(|(j, m)| {
                    (
                        format!("magnet {}", j + 1),
                        m.iter().map(|x| (x.0, f(x))).collect(),
                    )
                })
                .collect()
        };
        draw(&panels[0], "gap  [mm]", per_magnet(|x| x.1 * 1e3))?;
        draw(&panels[1], "current  [A]", per_magnet(|x| x.2))?;
        draw(&panels[2], "voltage  [V]", per_magnet(|x| x.3))?;
        draw(&panels[3], "force  [kN]", per_magnet(|x| x.4 * 1e-3))?;
        let rail: Vec<Line> = g
            .rail
            .iter()
            .enumerate()
            .map(|(j, r)| {
                (
                    format!("rail under magnet {} (w + p)", j + 1),
                    r.iter().map(|x| (x.0, (x.1 + x.2) * 1e3)).collect(),
                )
            })
            .collect();
        draw(&panels[4], "rail position  [mm]", rail)?;
        let mut body_lines: Vec<Line> = vec![
            (
                "body heave [mm]".into(),
                g.body.iter().map(|x| (x.0, x.1 * 1e3)).collect(),
            ),
            (
                "body pitch [mrad]".into(),
                g.body.iter().map(|x| (x.0, x.2 * 1e3)).collect(),
            ),
        ];
        body_lines.push((
            "watched mid-span deflection [mm]".into(),
            g.watch.iter().map(|x| (x.0, x.1 * 1e3)).collect(),
        ));
        draw(&panels[5], "body and span", body_lines)?;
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
