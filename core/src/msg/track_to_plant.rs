//! track → plant: the rail deflection at the magnet.

use super::{Header, Message, Value};
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// `/track/deflection`: w_k, ẇ_k, held by the plant over [t_k, t_{k+1}].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("EmsDeflectionV1")]
pub struct DeflectionMsg {
    /// Stamp.
    pub header: Header,
    /// Rail deflection w, downward  [m].
    pub deflection_m: f64,
    /// Deflection rate ẇ  [m/s].
    pub deflection_rate_m_s: f64,
}

impl Message for DeflectionMsg {
    const TOPIC: &'static str = "/track/deflection";
    const SCHEMA: &'static str = "emslev_msgs/msg/Deflection";
    const ROS2MSG: &'static str = "uint64 tick\nuint64 time_ns\nuint64 flags\nfloat64 deflection_m\nfloat64 deflection_rate_m_s\n";
    fn header(&self) -> &Header {
        &self.header
    }
    fn values(&self) -> Vec<Value> {
        vec![
            Value::F64(self.deflection_m),
            Value::F64(self.deflection_rate_m_s),
        ]
    }
}
