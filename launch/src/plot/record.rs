//! Plots of a record: the run's trajectories, and a guideway record's per-magnet series.

use super::*;

/// A recorded run: five time series (gap, current, voltage, force, beam deflection) with the
/// equilibrium dashed, and the phase portrait gap vs gap rate (thesis Fig. 6.8 style), drawn
/// from its samples (every tick or a decimated set) and its sensor messages.
pub(crate) fn draw_run(
    name: &str,
    samples: &[emslev_cosim::sim::Sample],
    sensor: &[emslev_cosim::msg::SensorMsg],
    sway: &[SwayPoint],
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
        // With the body's sway recorded: the phase portrait above, the sway below.
        let right = if sway.is_empty() {
            right
        } else {
            let (top, bottom) = right.split_vertically(500);
            let halves = bottom.split_evenly((2, 1));
            type SwayGetter = fn(&SwayPoint) -> f64;
            let series: [(&str, SwayGetter); 2] = [
                ("lateral offset [mm]", |p| p.1 * 1e3),
                ("passenger lateral [m/s²]", |p| p.2),
            ];
            let t_end = sway.last().map_or(1.0, |p| p.0).max(1e-9);
            for (area, (desc, get)) in halves.iter().zip(series) {
                let pts: Vec<(f64, f64)> = sway
                    .iter()
                    .map(|p| (p.0, get(p)))
                    .filter(|p| p.0.is_finite() && p.1.is_finite())
                    .collect();
                let (lo, hi) = pts
                    .iter()
                    .fold((0.0f64, 0.0f64), |(l, h), p| (l.min(p.1), h.max(p.1)));
                let pad = ((hi - lo) * 0.08).max(1e-9 * (hi.abs() + 1.0));
                let mut c = ChartBuilder::on(area)
                    .margin(8)
                    .x_label_area_size(22)
                    .y_label_area_size(60)
                    .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))
                    .map_err(draw_err)?;
                c.configure_mesh()
                    .y_desc(desc)
                    .x_labels(5)
                    .y_labels(4)
                    .label_style(("sans-serif", 12))
                    .axis_desc_style(("sans-serif", 13))
                    .draw()
                    .map_err(draw_err)?;
                c.draw_series(LineSeries::new(pts, BLUE.stroke_width(1)))
                    .map_err(draw_err)?;
            }
            top
        };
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

/// One sample of the body's sway: (t, lateral offset y, the passenger's lateral acceleration).
pub(crate) type SwayPoint = (f64, f64, f64);

/// Whether a topic carries a sway state: one pair's (`/guidance/state`) or pair p's of several
/// (`/guidance/p/state`).
fn is_sway(topic: &str) -> bool {
    topic == emslev_cosim::msg::names::GUIDANCE_STATE
        || emslev_cosim::msg::names::guidance_pair_state(topic).is_some()
}

/// Of several pairs' series, the one whose offset reaches farthest (the pair a run's summary
/// reports as the worst); one pair's as it is.
fn worst_pair<T>(
    series: std::collections::BTreeMap<String, Vec<T>>,
    offset: fn(&T) -> f64,
) -> Vec<T> {
    series
        .into_values()
        .max_by(|a, b| {
            let far = |v: &Vec<T>| v.iter().map(|p| offset(p).abs()).fold(0.0, f64::max);
            far(a).total_cmp(&far(b))
        })
        .unwrap_or_default()
}

/// The body's sway of a record (`/guidance/state`; with several pairs the pair whose offset
/// reaches farthest), decimated to 4 000–8 000 points.
pub(crate) fn read_sway(mcap: &Path) -> Result<Vec<SwayPoint>> {
    use emslev_cosim::codec::{decode, Encoding};
    use emslev_cosim::msg::SwayStateMsg;
    let mut ds: std::collections::BTreeMap<String, emslev_cosim::replay::Decimator<SwayPoint>> =
        Default::default();
    emslev_cosim::log::Recording::scan(mcap, &mut |c, _t, data| {
        if !is_sway(c.topic) {
            return;
        }
        let d = ds
            .entry(c.topic.to_string())
            .or_insert_with(|| emslev_cosim::replay::Decimator::new(4000));
        let Some(enc) = Encoding::from_message_encoding(&c.data.encoding) else {
            return;
        };
        if let Ok(m) = decode::<SwayStateMsg>(enc, data) {
            d.push(
                m.header.tick,
                (
                    m.header.time_ns as f64 * 1e-9,
                    m.offset_m,
                    m.passenger_acc_m_s2,
                ),
            );
        }
    })
    .map_err(crate::usage)?;
    let series = ds
        .into_iter()
        .map(|(k, d)| (k, d.kept.into_iter().map(|(_, p)| p).collect::<Vec<_>>()))
        .collect();
    Ok(worst_pair(series, |p: &SwayPoint| p.1))
}

/// One magnet's sample: (t, gap, current, voltage, force).
pub(super) type MagnetPoint = (f64, f64, f64, f64, f64);

/// What a guideway record holds per tick, decimated for drawing.
#[derive(Default)]
pub(super) struct GuidewaySeries {
    /// Per magnet.
    pub(super) magnets: Vec<Vec<MagnetPoint>>,
    /// Per magnet: (t, deflection, irregularity) under it.
    rail: Vec<Vec<(f64, f64, f64)>>,
    /// (t, heave, pitch).
    body: Vec<(f64, f64, f64)>,
    /// (t, mid-span deflection of the watched span).
    watch: Vec<(f64, f64)>,
    /// With `[guidance]`: (t, offset from the rails, passenger's and track's lateral
    /// acceleration).
    sway: Vec<(f64, f64, f64, f64)>,
    /// With `guideway.lateral_modes`: (t, the rails' lateral bending under the pair, at the
    /// watched mid-span).
    lateral: Vec<(f64, f64, f64)>,
}

/// Every `every`-th tick of a guideway record (per magnet and per topic), in one pass.
pub(super) fn read_guideway(mcap: &Path, every: u64) -> Result<(GuidewaySeries, u64, String)> {
    use emslev_cosim::codec::{decode, Encoding};
    use emslev_cosim::msg::{
        LateralRailMsg, PlantStateMsg, RailMsg, SwayStateMsg, TrackWatchMsg, VehicleStateMsg,
    };
    let mut g = GuidewaySeries::default();
    let mut sways: std::collections::BTreeMap<String, Vec<(f64, f64, f64, f64)>> =
        Default::default();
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
        } else if is_sway(c.topic) {
            if let Ok(m) = decode::<SwayStateMsg>(enc, data) {
                if m.header.tick.is_multiple_of(every) {
                    sways.entry(c.topic.to_string()).or_default().push((
                        m.header.time_ns as f64 * 1e-9,
                        m.offset_m,
                        m.passenger_acc_m_s2,
                        m.track_acc_m_s2,
                    ));
                }
            }
        } else if c.topic == emslev_cosim::msg::names::GUIDANCE_RAIL {
            if let Ok(m) = decode::<LateralRailMsg>(enc, data) {
                if m.header.tick.is_multiple_of(every) {
                    g.lateral
                        .push((m.header.time_ns as f64 * 1e-9, m.deflection_m, m.watch_m));
                }
            }
        }
    })
    .map_err(crate::usage)?;
    g.sway = worst_pair(sways, |p: &(f64, f64, f64, f64)| p.1);
    let rec = rec.trusted().map_err(crate::usage)?;
    Ok((g, ticks, rec.path.clone()))
}

/// A guideway record: per magnet gap, current, voltage and force, the rail under each magnet
/// (deflection and irregularity), the car body's heave and pitch, and the watched span's
/// mid-span deflection, against simulated time; with `[guidance]` the body's offset from the
/// rails (and their lateral bending) and the lateral accelerations.
pub(super) fn draw_guideway(name: &str, g: &GuidewaySeries, out: emslev_sys::Output) -> Result<()> {
    register_font();
    if g.magnets.iter().all(Vec::is_empty) {
        return Err(anyhow!("{name}: no /magnet/j/state samples to draw"));
    }
    let t_hi = g
        .magnets
        .iter()
        .flat_map(|m| m.last().map(|x| x.0))
        .fold(1e-9f64, f64::max);
    // With the body's sway recorded, a fourth row: the lateral offset (and the rails' lateral
    // bending) and the lateral accelerations.
    let rows = if g.sway.is_empty() { 3 } else { 4 };
    render(out, (1400, 40 + 387 * rows as u32), |root| {
        root.fill(&WHITE).map_err(draw_err)?;
        let (title, body) = root.split_vertically(40);
        title
            .titled(
                &format!("{name}: {} magnets", g.magnets.len()),
                ("sans-serif", 22),
            )
            .map_err(draw_err)?;
        let panels = body.split_evenly((rows, 2));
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
        if rows == 4 {
            let mut lines: Vec<Line> = vec![(
                "offset from the rails [mm]".into(),
                g.sway.iter().map(|x| (x.0, x.1 * 1e3)).collect(),
            )];
            if !g.lateral.is_empty() {
                lines.push((
                    "rails' lateral bending under the pair [mm]".into(),
                    g.lateral.iter().map(|x| (x.0, x.1 * 1e3)).collect(),
                ));
                lines.push((
                    "at the watched mid-span [mm]".into(),
                    g.lateral.iter().map(|x| (x.0, x.2 * 1e3)).collect(),
                ));
            }
            draw(&panels[6], "lateral  [mm]", lines)?;
            draw(
                &panels[7],
                "lateral acceleration  [m/s²]",
                vec![
                    (
                        "passenger".into(),
                        g.sway.iter().map(|x| (x.0, x.2)).collect(),
                    ),
                    (
                        "track's unbalanced".into(),
                        g.sway.iter().map(|x| (x.0, x.3)).collect(),
                    ),
                ],
            )?;
        }
        root.present().map_err(draw_err)?;
        Ok(())
    })
}
