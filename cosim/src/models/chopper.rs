//! The chopper on one coil (`chopper/j`): what the coil gets of its controller's command
//! within the supply (model: `emslev_model::actuator`, docs/ACTUATOR-MODEL.md). A model kind
//! puts one between each controller and its coil when the scenario's `[actuator]` is not
//! ideal.

use crate::actuator::Chopper;
use crate::block::{input, Block, Flow, Inputs, Outbox};
use crate::graph::BlockSpec;
use crate::msg::{Header, SensorMsg, VoltageMsg};
use crate::scenario::Scenario;

/// The chopper, a Mealy block: u_k = chopper(command_k, i_k). Its output is the voltage the
/// coil gets, on the controller's message type with the controller's parts (error, P, D, I)
/// carried over, so the coil's input is what it was without a chopper.
pub struct ChopperBlock {
    spec: BlockSpec,
    command: usize,
    sensor: usize,
    voltage: usize,
    chopper: Chopper,
}

impl ChopperBlock {
    /// The chopper of a scenario for the graph's spec of it.
    pub fn new(spec: &BlockSpec, s: &Scenario) -> Self {
        Self {
            command: spec.input_index("command").unwrap_or(usize::MAX),
            sensor: spec.input_index("sensor").unwrap_or(usize::MAX),
            voltage: spec.output_index("voltage").unwrap_or(usize::MAX),
            spec: spec.clone(),
            chopper: Chopper::from_scenario(s),
        }
    }
}

impl Block for ChopperBlock {
    fn spec(&self) -> &BlockSpec {
        &self.spec
    }

    fn output(&mut self, _k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
        let c: VoltageMsg = input(inputs, self.command);
        let y: SensorMsg = input(inputs, self.sensor);
        let a = self.chopper.apply(c.voltage_v, y.current_a);
        out.put(
            self.voltage,
            VoltageMsg {
                header: Header::default(),
                voltage_v: a.voltage_v,
                ..c
            },
        );
        Flow::Continue
    }

    fn advance(&mut self, _k: u64, _inputs: &Inputs<'_>) {}
}
