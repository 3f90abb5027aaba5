//! The inner current loop on one coil (`current/j`, the EMS cascade): the voltage that makes
//! the coil's current follow what its gap controller commands (`controller.output =
//! "current"`; model: `emslev_model::actuator::CurrentLoop`, docs/ACTUATOR-MODEL.md).

use crate::actuator::CurrentLoop;
use crate::block::{input, Block, Flow, Inputs, Outbox};
use crate::graph::BlockSpec;
use crate::msg::{CurrentCommandMsg, Header, SensorMsg, VoltageMsg};
use crate::scenario::Scenario;

/// The current loop, a Mealy block: u_k = R i*_k + K_p (i*_k − i_k) + K_i I_k. Its output is a
/// voltage command (to the chopper, or the coil itself with an ideal supply): `voltage_v` = u,
/// `p_v` = K_p (i* − i), `i_v` = K_i I, `d_v` = 0 (the rest, R i*, is the feed-forward), and
/// `error_m` the gap controller's error.
pub struct CurrentBlock {
    spec: BlockSpec,
    command: usize,
    sensor: usize,
    voltage: usize,
    lp: CurrentLoop,
}

impl CurrentBlock {
    /// The current loop of a scenario for the graph's spec of it (`None` without one).
    pub fn new(spec: &BlockSpec, s: &Scenario) -> Option<Self> {
        Some(Self {
            command: spec.input_index("command").unwrap_or(usize::MAX),
            sensor: spec.input_index("sensor").unwrap_or(usize::MAX),
            voltage: spec.output_index("voltage").unwrap_or(usize::MAX),
            spec: spec.clone(),
            lp: CurrentLoop::from_scenario(s)?,
        })
    }
}

impl Block for CurrentBlock {
    fn spec(&self) -> &BlockSpec {
        &self.spec
    }

    fn output(&mut self, _k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
        let c: CurrentCommandMsg = input(inputs, self.command);
        let y: SensorMsg = input(inputs, self.sensor);
        let integral = self.lp.integral;
        let u = self.lp.step(c.current_a, y.current_a);
        out.put(
            self.voltage,
            VoltageMsg {
                header: Header::default(),
                voltage_v: u,
                error_m: c.error_m,
                p_v: self.lp.kp_v_per_a * (c.current_a - y.current_a),
                d_v: 0.0,
                i_v: self.lp.ki_v_per_a_s * integral,
            },
        );
        Flow::Continue
    }

    fn advance(&mut self, _k: u64, _inputs: &Inputs<'_>) {}
}
