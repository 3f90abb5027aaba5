//! Payload encodings of the recorded messages — the one module that knows bincode.
//!
//! - `cdr`: ROS 2 CDR (little-endian encapsulation header `00 01 00 00`, then the fields; all
//!   8-byte, so no padding), with a `ros2msg` schema per channel: Foxglove, ROS 2 tools and the
//!   Python `mcap-ros2-support` package decode it.
//! - `bincode`: bincode 2 with the standard configuration (little-endian, varint integers),
//!   compact and native, no schema; Foxglove shows it as unsupported.
//!
//! Encoding writes into a buffer the caller keeps, so recording allocates nothing per message.

use crate::msg::{AnyMsg, KindVisitor, Message, MsgKind};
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

/// CDR encapsulation header: plain CDR, little-endian.
const CDR_LE: [u8; 4] = [0, 1, 0, 0];

/// Encodes a message into `out` (cleared first; no allocation once `out` has grown).
pub fn encode<M: Message>(enc: Encoding, m: &M, out: &mut Vec<u8>) {
    out.clear();
    match enc {
        Encoding::Cdr => {
            out.extend_from_slice(&CDR_LE);
            m.write_le(out);
        }
        Encoding::Bincode => {
            // Serialising a plain struct of numbers into a Vec cannot fail.
            let _ = bincode::serde::encode_into_std_write(m, out, bincode::config::standard());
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
            if data[..4] != CDR_LE {
                return Err(bad("not little-endian plain CDR".into()));
            }
            M::read_le(&data[4..]).ok_or_else(|| bad("wrong size".into()))
        }
        Encoding::Bincode => {
            bincode::serde::decode_from_slice::<M, _>(data, bincode::config::standard())
                .map(|(m, _)| m)
                .map_err(|e| bad(e.to_string()))
        }
    }
}

/// Encodes a message of any kind.
pub fn encode_any(enc: Encoding, m: &AnyMsg, out: &mut Vec<u8>) {
    struct Enc<'a>(Encoding, &'a AnyMsg, &'a mut Vec<u8>);
    impl KindVisitor for Enc<'_> {
        type Out = ();
        fn visit<M: Message>(self) {
            if let Some(m) = M::from_any(self.1) {
                encode(self.0, &m, self.2);
            }
        }
    }
    m.kind().visit(Enc(enc, m, out));
}

/// Decodes a message of a known kind.
pub fn decode_any(enc: Encoding, kind: MsgKind, data: &[u8]) -> Result<AnyMsg, CodecError> {
    struct Dec<'a>(Encoding, &'a [u8]);
    impl KindVisitor for Dec<'_> {
        type Out = Result<AnyMsg, CodecError>;
        fn visit<M: Message>(self) -> Self::Out {
            decode::<M>(self.0, self.1).map(Into::into)
        }
    }
    kind.visit(Dec(enc, data))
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
        let any = decode_any(Encoding::Cdr, MsgKind::SensorMsg, &b).unwrap();
        let mut again = Vec::new();
        encode_any(Encoding::Cdr, &any, &mut again);
        assert_eq!(again, b);
        encode(Encoding::Bincode, &m, &mut b);
        assert_eq!(decode::<SensorMsg>(Encoding::Bincode, &b).unwrap(), m);
        assert!(decode::<SensorMsg>(Encoding::Cdr, &b[..10]).is_err());
    }

    /// The recorder's hot path: once the buffer has grown, encoding allocates nothing.
    #[test]
    fn encoding_reuses_the_buffer() {
        let m = SensorMsg::default();
        for enc in [Encoding::Cdr, Encoding::Bincode] {
            let mut b = Vec::with_capacity(256);
            let p = b.as_ptr();
            for _ in 0..1000 {
                encode(enc, &m, &mut b);
            }
            assert_eq!(b.as_ptr(), p, "{enc:?} reallocated");
            assert!(b.capacity() == 256);
        }
    }
}
