//! plant → track: the magnet force on the rail.

use super::{Header, Message, Value};
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// `/plant/force`: F_k, held by the track over [t_k, t_{k+1}].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("EmsForceV1")]
pub struct ForceMsg {
    /// Stamp.
    pub header: Header,
    /// Magnet force, attracting rail and magnet  [N].
    pub force_n: f64,
}

impl Message for ForceMsg {
    const TOPIC: &'static str = "/plant/force";
    const SCHEMA: &'static str = "emslev_msgs/msg/Force";
    const ROS2MSG: &'static str = "uint64 tick\nuint64 time_ns\nuint64 flags\nfloat64 force_n\n";
    fn header(&self) -> &Header {
        &self.header
    }
    fn values(&self) -> Vec<Value> {
        vec![Value::F64(self.force_n)]
    }
}
