//! The controller node: PD/PID on the coil voltage. The law is
//! `emslev_core::control::ControllerStep`, a Mealy machine u_k = f(y_k); this crate runs it in
//! lockstep over any transport: receive y_k → publish u_k, until the plant's FINAL sample.

use emslev_core::latency::{noisy, DelayLine, LatencyPlan};
use emslev_core::msg::{Header, ProgressMsg, SensorMsg, VoltageMsg};
use emslev_core::node::{
    at, report, wait_input, Credits, NodeError, NodeOptions, NodeReport, Role, BARRIER_TIMEOUT,
    LINGER_TIMEOUT, PROGRESS_EVERY,
};
use emslev_core::transport::{await_subscribers, Publish, Transport};
use emslev_core::Scenario;

pub use emslev_core::control::{ControllerStep, Pid, PidOutput};

/// Runs the controller until the plant's last tick.
pub fn run<T: Transport>(t: &T, s: &Scenario, o: &NodeOptions) -> Result<NodeReport, NodeError> {
    const R: Role = Role::Controller;
    let mut sensor = t.subscriber::<SensorMsg>().map_err(at(R, 0))?;
    let mut volt = t.publisher::<VoltageMsg>().map_err(at(R, 0))?;
    let mut progress = t.publisher::<ProgressMsg>().map_err(at(R, 0))?;
    let mut credits = Credits::new(if o.recorder {
        Some(t.subscriber::<ProgressMsg>().map_err(at(R, 0))?)
    } else {
        None
    });
    let stop = t.stop();
    await_subscribers(&volt, 1 + usize::from(o.recorder), stop, BARRIER_TIMEOUT)
        .map_err(at(R, 0))?;
    let mut c = ControllerStep::new(s);
    let plan = LatencyPlan::of(s).sensor;
    let mut line = DelayLine::<SensorMsg>::new(plan);
    let tick_ns = s.tick_ns();
    let mut k = 0;
    loop {
        let raw: SensorMsg = wait_input(&mut sensor, &mut progress, t, o, R, tick_ns, k)?;
        let y = noisy(&plan, line.push(raw));
        let out = c.step(&emslev_core::model::SensorSample {
            gap_m: y.gap_m,
            gap_rate_m_s: y.gap_rate_m_s,
            current_a: y.current_a,
            position_m: y.position_m,
            velocity_m_s: y.velocity_m_s,
            force_n: 0.0,
        });
        let last = raw.header.is_final();
        let header = Header::new(k, tick_ns, last);
        volt.send(&VoltageMsg {
            header,
            voltage_v: out.voltage_v,
            error_m: out.error_m,
            p_v: out.p_v,
            d_v: out.d_v,
            i_v: out.i_v,
        })
        .map_err(at(R, k))?;
        if last || k.is_multiple_of(PROGRESS_EVERY) {
            report(&mut progress, R, header, 0, 0);
        }
        if last {
            credits.linger(stop, LINGER_TIMEOUT);
            return Ok(NodeReport {
                last_tick: k,
                ..Default::default()
            });
        }
        k += 1;
    }
}
