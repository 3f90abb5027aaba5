//! The plant node: vehicle and magnet. The physics is `emslev_core::model::PlantStep`, a
//! Moore machine; this crate runs it in lockstep over any transport.
//!
//! Tick k: receive w_k, ẇ_k (coupled) → publish the sensor sample y_k and the force F_k →
//! receive u_k → publish the plant state (with the applied voltage) → advance over
//! [t_k, t_{k+1}] holding u_k, w_k, ẇ_k. Ticks run 0..=N; the samples of the last tick carry
//! the FINAL flag, and so do those of a tick where the gap leaves (0, gap limit).

use emslev_core::latency::{DelayLine, LatencyPlan};
use emslev_core::msg::{
    DeflectionMsg, EventKindCode, EventMsg, ForceMsg, Header, PlantStateMsg, ProgressMsg,
    SensorMsg, VoltageMsg,
};
use emslev_core::node::{
    at, report, wait_input, Credits, NodeError, NodeOptions, NodeReport, Role, BARRIER_TIMEOUT,
    LINGER_TIMEOUT, PROGRESS_EVERY,
};
use emslev_core::pacing::Pacer;
use emslev_core::transport::{await_subscribers, Publish, Transport};
use emslev_core::{ModelKind, Scenario};

pub use emslev_core::model::{PlantStep, SensorSample};

/// Runs the plant for the whole scenario.
pub fn run<T: Transport>(t: &T, s: &Scenario, o: &NodeOptions) -> Result<NodeReport, NodeError> {
    const R: Role = Role::Plant;
    let coupled = s.model.kind == ModelKind::Coupled;
    let fixed_current = s.model.kind == ModelKind::RigidFixedCurrent;
    let u0 = s.params().eq_voltage_v();
    let rec = usize::from(o.recorder);
    let mut defl = if coupled {
        Some(t.subscriber::<DeflectionMsg>().map_err(at(R, 0))?)
    } else {
        None
    };
    let mut volt = t.subscriber::<VoltageMsg>().map_err(at(R, 0))?;
    let mut sensor = t.publisher::<SensorMsg>().map_err(at(R, 0))?;
    let mut force = if coupled {
        Some(t.publisher::<ForceMsg>().map_err(at(R, 0))?)
    } else {
        None
    };
    let mut state = t.publisher::<PlantStateMsg>().map_err(at(R, 0))?;
    let mut events = t.publisher::<EventMsg>().map_err(at(R, 0))?;
    let mut progress = t.publisher::<ProgressMsg>().map_err(at(R, 0))?;
    let mut credits = Credits::new(if o.recorder {
        Some(t.subscriber::<ProgressMsg>().map_err(at(R, 0))?)
    } else {
        None
    });
    let stop = t.stop();
    await_subscribers(&sensor, 1 + rec, stop, BARRIER_TIMEOUT).map_err(at(R, 0))?;
    if let Some(f) = &force {
        await_subscribers(f, 1 + rec, stop, BARRIER_TIMEOUT).map_err(at(R, 0))?;
    }
    await_subscribers(&state, rec, stop, BARRIER_TIMEOUT).map_err(at(R, 0))?;
    await_subscribers(&events, rec, stop, BARRIER_TIMEOUT).map_err(at(R, 0))?;

    let mut plant = PlantStep::new(s);
    let plan = LatencyPlan::of(s);
    let mut defl_line = DelayLine::<DeflectionMsg>::new(plan.deflection);
    let mut volt_line = DelayLine::<VoltageMsg>::new(plan.actuator);
    let n = s.ticks();
    let tick_ns = s.tick_ns();
    let h = s.sim.tick_s;
    let limit = s.gap_limit_m();
    let mut pacer = o.realtime.then(|| Pacer::new(tick_ns));
    for k in 0..=n {
        if let Some(p) = pacer.as_mut() {
            p.wait_for(k);
        }
        credits
            .wait_for(k, stop, o.input_timeout)
            .map_err(at(R, k))?;
        let (w, wd) = match defl.as_mut() {
            Some(d) => {
                let raw: DeflectionMsg = wait_input(d, &mut progress, t, o, R, tick_ns, k)?;
                let m = defl_line.push(raw);
                (m.deflection_m, m.deflection_rate_m_s)
            }
            None => (0.0, 0.0),
        };
        let y = plant.output(w, wd);
        if !(y.gap_m.is_finite() && y.current_a.is_finite() && y.velocity_m_s.is_finite()) {
            return Err(NodeError::NonFinite {
                role: R.name(),
                what: "plant state",
                tick: k,
            });
        }
        let event = if y.gap_m <= 0.0 {
            Some(EventKindCode::RailContact)
        } else if y.gap_m >= limit {
            Some(EventKindCode::FellAway)
        } else if k == n {
            Some(EventKindCode::RunCompleted)
        } else {
            None
        };
        let header = Header::new(k, tick_ns, event.is_some());
        sensor
            .send(&SensorMsg {
                header,
                gap_m: y.gap_m,
                gap_rate_m_s: y.gap_rate_m_s,
                current_a: y.current_a,
                position_m: y.position_m,
                velocity_m_s: y.velocity_m_s,
            })
            .map_err(at(R, k))?;
        if let Some(f) = force.as_mut() {
            f.send(&ForceMsg {
                header,
                force_n: y.force_n,
            })
            .map_err(at(R, k))?;
        }
        if k == 0 {
            events
                .send(&EventMsg {
                    header: Header::new(0, tick_ns, false),
                    kind: EventKindCode::RunStarted as u64,
                    value: n as f64,
                })
                .map_err(at(R, k))?;
        }
        let raw: VoltageMsg = wait_input(&mut volt, &mut progress, t, o, R, tick_ns, k)?;
        let v = volt_line.push(raw);
        let applied = if fixed_current { u0 } else { v.voltage_v };
        if let Some(e) = event {
            let value = if e == EventKindCode::RunCompleted {
                n as f64
            } else {
                y.gap_m
            };
            events
                .send(&EventMsg {
                    header,
                    kind: e as u64,
                    value,
                })
                .map_err(at(R, k))?;
        }
        state
            .send(&PlantStateMsg {
                header,
                position_m: y.position_m,
                velocity_m_s: y.velocity_m_s,
                current_a: y.current_a,
                gap_m: y.gap_m,
                force_n: y.force_n,
                voltage_v: applied,
            })
            .map_err(at(R, k))?;
        let overruns = pacer.as_ref().map_or(0, |p| p.overruns);
        if event.is_some() {
            report(&mut progress, R, header, overruns, 0);
            credits.linger(stop, LINGER_TIMEOUT);
            return Ok(NodeReport {
                last_tick: k,
                overruns,
                written: 0,
            });
        }
        if k.is_multiple_of(PROGRESS_EVERY) {
            report(&mut progress, R, header, overruns, 0);
        }
        plant.advance(applied, w, wd, h);
    }
    unreachable_end(n)
}

fn unreachable_end(n: u64) -> Result<NodeReport, NodeError> {
    // The loop returns at k = n at the latest (RunCompleted).
    Ok(NodeReport {
        last_tick: n,
        overruns: 0,
        written: 0,
    })
}
