//! every node → launcher: liveness and tick progress (lossy, latest only; not recorded).

use super::{Header, Message, Value};
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// `/progress`: a node's last completed tick, now and then.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("EmsProgressV1")]
pub struct ProgressMsg {
    /// Stamp of the last completed tick (FINAL when the node is done).
    pub header: Header,
    /// Node role: 0 plant, 1 track, 2 controller, 3 recorder.
    pub node: u64,
    /// Realtime overruns so far.
    pub overruns: u64,
    /// Messages written so far (recorder) or 0.
    pub written: u64,
}

impl Message for ProgressMsg {
    const TOPIC: &'static str = "/progress";
    const SCHEMA: &'static str = "emslev_msgs/msg/Progress";
    const ROS2MSG: &'static str =
        "uint64 tick\nuint64 time_ns\nuint64 flags\nuint64 node\nuint64 overruns\nuint64 written\n";
    fn header(&self) -> &Header {
        &self.header
    }
    fn values(&self) -> Vec<Value> {
        vec![
            Value::U64(self.node),
            Value::U64(self.overruns),
            Value::U64(self.written),
        ]
    }
}
