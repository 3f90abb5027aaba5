//! plant → recorder: the full plant state for the record.

use super::{Header, Message, Value};
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// `/plant/state`: the plant at t_k with the voltage it applies over the tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("EmsPlantStateV1")]
pub struct PlantStateMsg {
    /// Stamp.
    pub header: Header,
    /// Vehicle position z  [m].
    pub position_m: f64,
    /// Vehicle velocity ż  [m/s].
    pub velocity_m_s: f64,
    /// Coil current  [A].
    pub current_a: f64,
    /// Air gap  [m].
    pub gap_m: f64,
    /// Magnet force  [N].
    pub force_n: f64,
    /// Voltage applied over [t_k, t_{k+1}]  [V].
    pub voltage_v: f64,
}

impl Message for PlantStateMsg {
    const TOPIC: &'static str = "/plant/state";
    const SCHEMA: &'static str = "emslev_msgs/msg/PlantState";
    const ROS2MSG: &'static str = "uint64 tick\nuint64 time_ns\nuint64 flags\nfloat64 position_m\nfloat64 velocity_m_s\nfloat64 current_a\nfloat64 gap_m\nfloat64 force_n\nfloat64 voltage_v\n";
    fn header(&self) -> &Header {
        &self.header
    }
    fn values(&self) -> Vec<Value> {
        [
            self.position_m,
            self.velocity_m_s,
            self.current_a,
            self.gap_m,
            self.force_n,
            self.voltage_v,
        ]
        .map(Value::F64)
        .to_vec()
    }
}
