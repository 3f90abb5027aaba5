//! Messages between nodes: `#[repr(C)]`, `Copy`, fixed size, numbers only, unit-suffixed
//! field names, each with a [`Header`] carrying its tick. One file per direction of flow; the
//! topic names are defined once here and are also the MCAP channel names.
//!
//! Every field is an 8-byte number, so no struct has padding and the byte layout is the field
//! order, little-endian on the platforms iceoryx2 runs on (see README, "Message layout").

mod controller_to_plant;
mod events;
mod plant_to_controller;
mod plant_to_record;
mod plant_to_track;
mod progress;
mod track_to_plant;

pub use controller_to_plant::VoltageMsg;
pub use events::{EventKindCode, EventMsg};
pub use plant_to_controller::SensorMsg;
pub use plant_to_record::PlantStateMsg;
pub use plant_to_track::ForceMsg;
pub use progress::ProgressMsg;
pub use track_to_plant::DeflectionMsg;

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Stamp of every message: the tick it belongs to and its simulated time.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("EmsHeaderV1")]
pub struct Header {
    /// Tick k.
    pub tick: u64,
    /// Simulated time t_k = k·h  [ns].
    pub time_ns: u64,
    /// Bit flags, [`Header::FINAL`].
    pub flags: u64,
}

impl Header {
    /// This is the producer's last sample of the run (normal end or physical event).
    pub const FINAL: u64 = 1;
    /// Progress only: the node is waiting for an input of this tick for longer than a second.
    pub const WAITING: u64 = 2;

    /// Header of tick k.
    pub fn new(tick: u64, tick_ns: u64, last: bool) -> Self {
        Self {
            tick,
            time_ns: tick * tick_ns,
            flags: if last { Self::FINAL } else { 0 },
        }
    }

    /// Whether the FINAL flag is set.
    pub fn is_final(&self) -> bool {
        self.flags & Self::FINAL != 0
    }
}

/// A message type that travels on one topic.
pub trait Message:
    Copy
    + Default
    + std::fmt::Debug
    + PartialEq
    + Send
    + ZeroCopySend
    + Serialize
    + for<'de> Deserialize<'de>
    + 'static
{
    /// Topic (also the MCAP channel name).
    const TOPIC: &'static str;
    /// Schema name (ROS 2 style `package/msg/Type`) and the iceoryx2 type name.
    const SCHEMA: &'static str;
    /// `ros2msg` schema text: one `float64 name` / `uint64 name` line per field, in order.
    const ROS2MSG: &'static str;
    /// The header.
    fn header(&self) -> &Header;
    /// The fields after the header, in order (all numbers), for CDR and CSV.
    fn values(&self) -> Vec<Value>;
}

/// A field value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// An unsigned integer.
    U64(u64),
    /// A float.
    F64(f64),
}

/// Header lines of every `ros2msg` schema.
pub const HEADER_ROS2MSG: &str = "uint64 tick\nuint64 time_ns\nuint64 flags\n";

/// Topics in recording order.
pub const TOPICS: [&str; 6] = [
    DeflectionMsg::TOPIC,
    SensorMsg::TOPIC,
    PlantStateMsg::TOPIC,
    ForceMsg::TOPIC,
    VoltageMsg::TOPIC,
    EventMsg::TOPIC,
];

#[cfg(test)]
mod tests {
    use super::*;

    fn check<M: Message>(fields: usize) {
        // header (3 × 8 bytes) + fields × 8 bytes, no padding, 8-byte alignment
        assert_eq!(std::mem::size_of::<M>(), 24 + 8 * fields, "{}", M::SCHEMA);
        assert_eq!(std::mem::align_of::<M>(), 8);
        assert_eq!(M::default().values().len(), fields);
        assert_eq!(M::ROS2MSG.lines().count(), 3 + fields);
    }

    #[test]
    fn layouts_are_packed_and_schemas_match() {
        check::<SensorMsg>(5);
        check::<ForceMsg>(1);
        check::<DeflectionMsg>(2);
        check::<VoltageMsg>(5);
        check::<PlantStateMsg>(6);
        check::<EventMsg>(2);
        check::<ProgressMsg>(3);
    }
}
