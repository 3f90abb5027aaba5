//! Every engine of `simulate`: the reference integrator (`emslev_model::sim`) and the tick
//! engine, which is the co-simulation's exact semantics in one thread.

pub use emslev_model::sim::*;

use crate::msg::{names, DeflectionMsg, EventMsg, PlantStateMsg};
use crate::scenario::Scenario;

/// Runs a scenario with any engine. `progress` is called now and then with the simulated time
/// reached.
pub fn simulate(
    s: &Scenario,
    opts: &SimOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<SimResult, SimError> {
    match opts.engine {
        Engine::Reference => emslev_model::sim::simulate(s, opts, progress),
        Engine::Tick | Engine::Cosim => simulate_tick(s, opts, progress),
    }
}

/// The tick engine: exactly the co-simulation's semantics in one thread, latency included
/// ([`crate::runner::TickEngine`] over the scenario's graph). A non-finite state ends the run
/// with a [`EventKind::Diverged`] event, as in every engine.
fn simulate_tick(
    s: &Scenario,
    opts: &SimOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<SimResult, SimError> {
    let ticks = s.ticks();
    let every = sample_every(s.sim.tick_s, opts);
    let mut eng = crate::models::engine(s, opts.actuator_delay_ticks)
        .map_err(|e| SimError::Setup(e.to_string()))?;
    let g = eng.graph().clone();
    // The magnet the model kind watches (the guideway's first; every magnet is in the record).
    let kind = crate::models::of(s).map_err(|e| SimError::Setup(e.to_string()))?;
    let watch = kind.watch();
    let state = g.channel(watch.state);
    let defl = g.channel(names::DEFLECTION);
    let rail = watch.rail.and_then(|r| g.channel(r));
    let ev = g.channel(names::EVENTS);
    // One pair's sway, or several pairs' (each its own state) and the body's yaw.
    let sway_chs: Vec<_> = g
        .channels
        .iter()
        .enumerate()
        .filter(|(_, c)| {
            c.topic == names::GUIDANCE_STATE || names::guidance_pair_state(&c.topic).is_some()
        })
        .map(|(i, _)| i)
        .collect();
    let yaw_ch = g.channel(names::GUIDANCE_YAW);
    let roll_ch = g.channel(names::VEHICLE_ROLL);
    let mut roll = roll_ch.map(|_| emslev_model::sim::RollSummary::default());
    let mut yaw = yaw_ch.map(|_| emslev_model::yaw::YawSummary::default());
    let rails_ch = g.channel(names::GUIDANCE_RAIL);
    let mut rails = rails_ch.map(|_| emslev_model::sim::RailsLateral::default());
    let mut sway: Vec<_> = match s.guidance.as_ref() {
        Some(g) => sway_chs
            .iter()
            .map(|_| emslev_model::guidance::SwayMetrics::new(g.gap_m))
            .collect(),
        None => Vec::new(),
    };
    let mut metrics = Metrics::new(s.magnet.target_gap_m, ticks);
    let mut samples = Vec::new();
    let mut events = Vec::new();
    let mut last = Sample::default();
    let mut k = 0;
    let report_every = (ticks / 200).max(1);
    while let Some(view) = eng.tick() {
        k = view.k;
        let st: PlantStateMsg = state
            .and_then(|c| view.first(c))
            .and_then(|m| m.get())
            .unwrap_or_default();
        let mut d: DeflectionMsg = defl
            .and_then(|c| view.first(c))
            .and_then(|m| m.get())
            .unwrap_or_default();
        if let Some(r) = rail.and_then(|c| view.first(c)).and_then(|m| kind.rail(m)) {
            d.deflection_m = r.deflection_m;
            d.deflection_rate_m_s = r.deflection_rate_m_s;
        }
        let t = st.header.time_ns as f64 * 1e-9;
        let smp = Sample {
            t_s: t,
            z_m: st.position_m,
            zdot_m_s: st.velocity_m_s,
            w_m: d.deflection_m,
            wdot_m_s: d.deflection_rate_m_s,
            current_a: st.current_a,
            voltage_v: st.voltage_v,
            gap_m: st.gap_m,
            force_n: st.force_n,
        };
        for e in ev.into_iter().flat_map(|c| view.channel(c)) {
            if let Some(kind) = e.get::<EventMsg>().and_then(|e| event_kind(e.kind)) {
                events.push(Event { kind, t_s: t });
            }
        }
        if smp.gap_m.is_finite() && smp.current_a.is_finite() {
            metrics.push(t, smp.gap_m, smp.current_a);
        }
        for (m, &c) in sway.iter_mut().zip(&sway_chs) {
            let Some(y) = view
                .first(c)
                .and_then(|m| m.get::<crate::msg::SwayStateMsg>())
            else {
                continue;
            };
            m.push(
                y.header.time_ns,
                y.offset_m,
                (y.current_right_a, y.current_left_a),
                y.passenger_acc_m_s2,
                y.voltage_v,
                (y.gap_right_m, y.gap_left_m),
            );
        }
        if let (Some(w), Some(y)) = (
            yaw.as_mut(),
            yaw_ch
                .and_then(|c| view.first(c))
                .and_then(|m| m.get::<crate::msg::YawStateMsg>()),
        ) {
            w.push(y.yaw_rad, y.yaw_rate_rad_s, y.moment_n_m);
        }
        if let (Some(w), Some(r)) = (
            roll.as_mut(),
            roll_ch
                .and_then(|c| view.first(c))
                .and_then(|m| m.get::<crate::msg::RollStateMsg>()),
        ) {
            w.push(r.roll_rad, r.roll_rate_rad_s, r.guidance_moment_n_m);
        }
        if let (Some(m), Some(r)) = (
            rails.as_mut(),
            rails_ch
                .and_then(|c| view.first(c))
                .and_then(|m| m.get::<crate::msg::LateralRailMsg>()),
        ) {
            m.push(r.deflection_m, r.watch_m);
        }
        last = smp;
        if every.is_some_and(|e| k.is_multiple_of(e)) && !view.last {
            samples.push(smp);
        }
        if view.last {
            break;
        }
        if k.is_multiple_of(report_every) {
            progress(t);
        }
    }
    if let Some(why) = eng.failure() {
        return Err(SimError::Block(why));
    }
    if every.is_some() && samples.last() != Some(&last) {
        samples.push(last);
    }
    let mut summary = metrics.summary(Engine::Tick, s.model.kind, k, last, events, None);
    let sways: Vec<_> = sway.iter().filter_map(|m| m.summary()).collect();
    summary.sway = emslev_model::guidance::SwaySummary::worst(&sways);
    summary.rails_lateral = rails;
    summary.yaw = yaw;
    summary.roll = roll;
    Ok(SimResult { samples, summary })
}

/// The physical event of a recorded event code (start and completion are not events).
pub fn event_kind(code: u64) -> Option<EventKind> {
    match crate::msg::EventKindCode::from_u64(code)? {
        crate::msg::EventKindCode::RailContact => Some(EventKind::RailContact),
        crate::msg::EventKindCode::FellAway => Some(EventKind::FellAway),
        crate::msg::EventKindCode::Diverged => Some(EventKind::Diverged),
        crate::msg::EventKindCode::GuideContact => Some(EventKind::GuideContact),
        _ => None,
    }
}
