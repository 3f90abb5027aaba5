//! any node → recorder: physical and run events.

use super::{Header, Message, Value};
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Event codes of [`EventMsg::kind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum EventKindCode {
    /// Start of the run (tick 0); `value` = planned last tick.
    RunStarted = 1,
    /// Gap ≤ 0; `value` = gap  [m].
    RailContact = 2,
    /// Gap beyond the limit; `value` = gap  [m].
    FellAway = 3,
    /// Normal end at the planned last tick.
    RunCompleted = 4,
}

impl EventKindCode {
    /// From the wire value.
    pub fn from_u64(v: u64) -> Option<Self> {
        Some(match v {
            1 => Self::RunStarted,
            2 => Self::RailContact,
            3 => Self::FellAway,
            4 => Self::RunCompleted,
            _ => return None,
        })
    }

    /// Name in summaries.
    pub fn name(self) -> &'static str {
        match self {
            Self::RunStarted => "run-started",
            Self::RailContact => "rail-contact",
            Self::FellAway => "fell-away",
            Self::RunCompleted => "run-completed",
        }
    }
}

/// `/events`: published by the plant at tick 0 and at its last tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("EmsEventV1")]
pub struct EventMsg {
    /// Stamp.
    pub header: Header,
    /// [`EventKindCode`] as u64.
    pub kind: u64,
    /// Kind-specific value.
    pub value: f64,
}

impl Message for EventMsg {
    const TOPIC: &'static str = "/events";
    const SCHEMA: &'static str = "emslev_msgs/msg/Event";
    const ROS2MSG: &'static str =
        "uint64 tick\nuint64 time_ns\nuint64 flags\nuint64 kind\nfloat64 value\n";
    fn header(&self) -> &Header {
        &self.header
    }
    fn values(&self) -> Vec<Value> {
        vec![Value::U64(self.kind), Value::F64(self.value)]
    }
}
