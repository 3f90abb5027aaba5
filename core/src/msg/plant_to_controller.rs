//! plant → controller: the sensor sample y_k.

use super::{Header, Message, Value};
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// `/plant/sensor`: what the gap sensor and current probe read at tick k.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("EmsSensorV1")]
pub struct SensorMsg {
    /// Stamp.
    pub header: Header,
    /// Air gap δ  [m].
    pub gap_m: f64,
    /// Gap rate δ̇  [m/s].
    pub gap_rate_m_s: f64,
    /// Coil current  [A].
    pub current_a: f64,
    /// Vehicle position z (for `feedback = "vehicle"`)  [m].
    pub position_m: f64,
    /// Vehicle velocity ż  [m/s].
    pub velocity_m_s: f64,
}

impl Message for SensorMsg {
    const TOPIC: &'static str = "/plant/sensor";
    const SCHEMA: &'static str = "emslev_msgs/msg/Sensor";
    const ROS2MSG: &'static str = "uint64 tick\nuint64 time_ns\nuint64 flags\nfloat64 gap_m\nfloat64 gap_rate_m_s\nfloat64 current_a\nfloat64 position_m\nfloat64 velocity_m_s\n";
    fn header(&self) -> &Header {
        &self.header
    }
    fn values(&self) -> Vec<Value> {
        [
            self.gap_m,
            self.gap_rate_m_s,
            self.current_a,
            self.position_m,
            self.velocity_m_s,
        ]
        .map(Value::F64)
        .to_vec()
    }
}
