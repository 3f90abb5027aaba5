//! The track node: the rail's first bending mode as an SDOF beam. The physics is
//! `emslev_core::model::TrackStep`, a Moore machine; this crate runs it in lockstep: publish
//! w_k, ẇ_k → receive F_k → advance over [t_k, t_{k+1}] holding F_k, until the plant's FINAL
//! force sample or the last tick.

use emslev_core::latency::{DelayLine, LatencyPlan};
use emslev_core::msg::{DeflectionMsg, ForceMsg, Header, ProgressMsg};
use emslev_core::node::{
    at, report, wait_input, Credits, NodeError, NodeOptions, NodeReport, Role, BARRIER_TIMEOUT,
    LINGER_TIMEOUT, PROGRESS_EVERY,
};
use emslev_core::transport::{await_subscribers, Publish, Transport};
use emslev_core::Scenario;

pub use emslev_core::model::TrackStep;

/// Runs the beam for the whole scenario.
pub fn run<T: Transport>(t: &T, s: &Scenario, o: &NodeOptions) -> Result<NodeReport, NodeError> {
    const R: Role = Role::Track;
    let mut force = t.subscriber::<ForceMsg>().map_err(at(R, 0))?;
    let mut defl = t.publisher::<DeflectionMsg>().map_err(at(R, 0))?;
    let mut progress = t.publisher::<ProgressMsg>().map_err(at(R, 0))?;
    let mut credits = Credits::new(if o.recorder {
        Some(t.subscriber::<ProgressMsg>().map_err(at(R, 0))?)
    } else {
        None
    });
    let stop = t.stop();
    await_subscribers(&defl, 1 + usize::from(o.recorder), stop, BARRIER_TIMEOUT)
        .map_err(at(R, 0))?;
    let mut beam = TrackStep::new(s);
    let mut line = DelayLine::<ForceMsg>::new(LatencyPlan::of(s).force);
    let n = s.ticks();
    let tick_ns = s.tick_ns();
    for k in 0..=n {
        let (w, wd) = beam.output();
        if !(w.is_finite() && wd.is_finite()) {
            return Err(NodeError::NonFinite {
                role: R.name(),
                what: "beam state",
                tick: k,
            });
        }
        let header = Header::new(k, tick_ns, k == n);
        defl.send(&DeflectionMsg {
            header,
            deflection_m: w,
            deflection_rate_m_s: wd,
        })
        .map_err(at(R, k))?;
        if k == n {
            report(&mut progress, R, header, 0, 0);
            credits.linger(stop, LINGER_TIMEOUT);
            return Ok(NodeReport {
                last_tick: k,
                ..Default::default()
            });
        }
        let raw: ForceMsg = wait_input(&mut force, &mut progress, t, o, R, tick_ns, k)?;
        let f = line.push(raw);
        if raw.header.is_final() {
            report(&mut progress, R, Header::new(k, tick_ns, true), 0, 0);
            credits.linger(stop, LINGER_TIMEOUT);
            return Ok(NodeReport {
                last_tick: k,
                ..Default::default()
            });
        }
        if k.is_multiple_of(PROGRESS_EVERY) {
            report(&mut progress, R, header, 0, 0);
        }
        beam.advance(f.force_n, s.sim.tick_s);
    }
    Ok(NodeReport {
        last_tick: n,
        ..Default::default()
    })
}
