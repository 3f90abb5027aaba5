//! controller → plant: the coil voltage command u_k and its parts.

use super::{Header, Message, Value};
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// `/controller/voltage`: u_k = f(y_k), held by the plant over [t_k, t_{k+1}].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("EmsVoltageV1")]
pub struct VoltageMsg {
    /// Stamp.
    pub header: Header,
    /// Commanded voltage after the limit  [V].
    pub voltage_v: f64,
    /// Error e (gap or position minus target)  [m].
    pub error_m: f64,
    /// K_p e  [V].
    pub p_v: f64,
    /// K_d ė  [V].
    pub d_v: f64,
    /// K_i ∫e  [V].
    pub i_v: f64,
}

impl Message for VoltageMsg {
    const TOPIC: &'static str = "/controller/voltage";
    const SCHEMA: &'static str = "emslev_msgs/msg/Voltage";
    const ROS2MSG: &'static str = "uint64 tick\nuint64 time_ns\nuint64 flags\nfloat64 voltage_v\nfloat64 error_m\nfloat64 p_v\nfloat64 d_v\nfloat64 i_v\n";
    fn header(&self) -> &Header {
        &self.header
    }
    fn values(&self) -> Vec<Value> {
        [self.voltage_v, self.error_m, self.p_v, self.d_v, self.i_v]
            .map(Value::F64)
            .to_vec()
    }
}
