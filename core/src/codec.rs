//! Payload encodings of the recorded messages — the one module that knows bincode.
//!
//! - `cdr`: ROS 2 CDR (little-endian encapsulation header `00 01 00 00`, then the fields; all
//!   8-byte, so no padding), with a `ros2msg` schema per channel: Foxglove, ROS 2 tools and the
//!   Python `mcap-ros2-support` package decode it.
//! - `bincode`: bincode 2 with the standard configuration (little-endian, varint integers),
//!   compact and native, no schema; Foxglove shows it as unsupported.

use crate::msg::{Message, Value};
use serde::{Deserialize, Serialize};

/// A message encoding of the recorder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Encoding {
    /// ROS 2 CDR with ros2msg schemas (default).
    #[default]
    Cdr,
    /// bincode 2.
    Bincode,
}

impl Encoding {
    /// MCAP message encoding name.
    pub fn message_encoding(self) -> &'static str {
        match self {
            Encoding::Cdr => "cdr",
            Encoding::Bincode => "bincode",
        }
    }

    /// MCAP schema encoding name.
    pub fn schema_encoding(self) -> &'static str {
        match self {
            Encoding::Cdr => "ros2msg",
            Encoding::Bincode => "",
        }
    }

    /// From the MCAP message encoding name.
    pub fn from_message_encoding(s: &str) -> Option<Self> {
        match s {
            "cdr" => Some(Encoding::Cdr),
            "bincode" => Some(Encoding::Bincode),
            _ => None,
        }
    }
}

impl std::str::FromStr for Encoding {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::from_message_encoding(s).ok_or_else(|| format!("`{s}`: expected cdr or bincode"))
    }
}

/// Why a payload could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// Wrong size or header.
    #[error("{schema}: {reason}")]
    Malformed {
        /// Schema name.
        schema: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// Encodes a message.
pub fn encode<M: Message>(enc: Encoding, m: &M, out: &mut Vec<u8>) {
    out.clear();
    match enc {
        Encoding::Cdr => {
            out.extend_from_slice(&[0, 1, 0, 0]);
            let h = m.header();
            for v in [h.tick, h.time_ns, h.flags] {
                out.extend_from_slice(&v.to_le_bytes());
            }
            for v in m.values() {
                match v {
                    Value::U64(x) => out.extend_from_slice(&x.to_le_bytes()),
                    Value::F64(x) => out.extend_from_slice(&x.to_le_bytes()),
                }
            }
        }
        Encoding::Bincode => {
            // Serialising a plain struct of numbers into a Vec cannot fail.
            if let Ok(v) = bincode::serde::encode_to_vec(m, bincode::config::standard()) {
                out.extend_from_slice(&v);
            }
        }
    }
}

/// Decodes a message.
pub fn decode<M: Message>(enc: Encoding, data: &[u8]) -> Result<M, CodecError> {
    let bad = |reason: String| CodecError::Malformed {
        schema: M::SCHEMA,
        reason,
    };
    match enc {
        Encoding::Cdr => {
            let n = std::mem::size_of::<M>();
            if data.len() != 4 + n {
                return Err(bad(format!(
                    "CDR payload of {} bytes, expected {}",
                    data.len(),
                    4 + n
                )));
            }
            if data[..4] != [0, 1, 0, 0] {
                return Err(bad("not little-endian plain CDR".into()));
            }
            // The struct is repr(C) of 8-byte numbers in schema order: read them back through
            // a little-endian bincode fixint view of the same sequence.
            let cfg = bincode::config::standard()
                .with_fixed_int_encoding()
                .with_little_endian();
            bincode::serde::decode_from_slice::<M, _>(&data[4..], cfg)
                .map(|(m, _)| m)
                .map_err(|e| bad(e.to_string()))
        }
        Encoding::Bincode => {
            bincode::serde::decode_from_slice::<M, _>(data, bincode::config::standard())
                .map(|(m, _)| m)
                .map_err(|e| bad(e.to_string()))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{Header, SensorMsg};

    #[test]
    fn cdr_is_header_then_little_endian_fields() {
        let m = SensorMsg {
            header: Header {
                tick: 7,
                time_ns: 70_000,
                flags: 1,
            },
            gap_m: 0.015,
            gap_rate_m_s: -0.5,
            current_a: 25.9,
            position_m: 0.015,
            velocity_m_s: -0.5,
        };
        let mut b = Vec::new();
        encode(Encoding::Cdr, &m, &mut b);
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(b.len(), 4 + 8 * 8);
        assert_eq!(u64::from_le_bytes(b[4..12].try_into().unwrap()), 7);
        assert_eq!(f64::from_le_bytes(b[28..36].try_into().unwrap()), 0.015);
        assert_eq!(decode::<SensorMsg>(Encoding::Cdr, &b).unwrap(), m);
        encode(Encoding::Bincode, &m, &mut b);
        assert_eq!(decode::<SensorMsg>(Encoding::Bincode, &b).unwrap(), m);
        assert!(decode::<SensorMsg>(Encoding::Cdr, &b[..10]).is_err());
    }
}
