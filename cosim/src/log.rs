//! The record: MCAP files written by the recorder and read back by `emslev run`'s summary (and
//! replay). log_time and publish_time are simulated time in ns from 0; one channel per topic,
//! named as the topic; chunks zstd-compressed and sized to a span of simulated time.

use crate::codec::{self, Encoding};
use crate::msg::{names, AnyMsg, DeflectionMsg, KindVisitor, Message, MsgKind, PlantStateMsg};
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};
use std::path::Path;

/// Record failures.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// File system.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Error.
        source: std::io::Error,
    },
    /// MCAP library.
    #[error("{path}: MCAP: {source}")]
    Mcap {
        /// File.
        path: String,
        /// Error.
        source: mcap::McapError,
    },
    /// Payload.
    #[error("{path}: {source}")]
    Codec {
        /// File.
        path: String,
        /// Error.
        source: codec::CodecError,
    },
    /// Not an emslev recording.
    #[error("{path}: {reason}")]
    Content {
        /// File.
        path: String,
        /// What is missing.
        reason: String,
    },
}

/// Writes messages into an MCAP file, on channels declared up front.
pub struct McapSink<W: Write + Seek> {
    w: mcap::Writer<W>,
    path: String,
    enc: Encoding,
    /// MCAP channel id and next sequence number of each declared channel.
    channels: Vec<(u16, u32)>,
    raw_seq: HashMap<u16, u32>,
    buf: Vec<u8>,
    /// Messages written so far.
    pub written: u64,
}

/// Approximate bytes one message adds to the record (payload and record overhead), for sizing
/// chunks to a span of simulated time.
pub const BYTES_PER_MESSAGE: u64 = 64 + 31;

impl McapSink<std::io::BufWriter<std::fs::File>> {
    /// Creates `path`; chunks hold about `chunk_messages` messages.
    pub fn create(path: &Path, enc: Encoding, chunk_messages: u64) -> Result<Self, LogError> {
        let p = path.display().to_string();
        let f = std::fs::File::create(path).map_err(|source| LogError::Io {
            path: p.clone(),
            source,
        })?;
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // Level 1: the recorder's CPU is taken from the lockstep nodes on a busy host;
            // level 1 cost 20 % less recorder time than the default (3) in a coupled run here,
            // for a file ~10 % larger (f64 samples hardly compress anyway).
            .compression_level(1)
            // In the recorder's own thread: mcap's default (a zstd worker per physical CPU)
            // adds threads that take cores from the lockstep nodes, and a mutex hand-off per
            // write; single-threaded took 10-20 % less recorder CPU here (3 A/B runs each).
            .compression_threads(0)
            .chunk_size(Some((chunk_messages.max(1) * BYTES_PER_MESSAGE).max(4096)))
            .profile("")
            .library(format!("emslev {}", env!("CARGO_PKG_VERSION")));
        let w = mcap::Writer::with_options(std::io::BufWriter::new(f), opts).map_err(|source| {
            LogError::Mcap {
                path: p.clone(),
                source,
            }
        })?;
        Ok(Self {
            w,
            path: p,
            enc,
            channels: Vec::new(),
            raw_seq: HashMap::new(),
            buf: Vec::with_capacity(128),
            written: 0,
        })
    }
}

impl<W: Write + Seek> McapSink<W> {
    fn mcap_err(&self, source: mcap::McapError) -> LogError {
        LogError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    /// Declares a channel for messages of `kind` on `topic`; returns its index for
    /// [`McapSink::write`].
    pub fn add_channel(&mut self, topic: &str, kind: MsgKind) -> Result<usize, LogError> {
        struct Schema;
        impl KindVisitor for Schema {
            type Out = (&'static str, &'static str);
            fn visit<M: Message>(self) -> Self::Out {
                (M::SCHEMA, M::ROS2MSG)
            }
        }
        let (schema, ros2msg) = kind.visit(Schema);
        let schema_data: &[u8] = match self.enc {
            Encoding::Cdr => ros2msg.as_bytes(),
            Encoding::Bincode => b"",
        };
        let sid = self
            .w
            .add_schema(schema, self.enc.schema_encoding(), schema_data)
            .map_err(|e| self.mcap_err(e))?;
        let cid = self
            .w
            .add_channel(sid, topic, self.enc.message_encoding(), &BTreeMap::new())
            .map_err(|e| self.mcap_err(e))?;
        self.channels.push((cid, 0));
        Ok(self.channels.len() - 1)
    }

    /// Writes one message on a declared channel at its simulated time (no allocation).
    pub fn write(&mut self, channel: usize, m: &AnyMsg) -> Result<(), LogError> {
        use crate::msg::Stamped;
        let Some(&(cid, seq)) = self.channels.get(channel) else {
            return Err(LogError::Content {
                path: self.path.clone(),
                reason: format!("channel {channel} not declared"),
            });
        };
        codec::encode_any(self.enc, m, &mut self.buf);
        let t = m.header().time_ns;
        let header = mcap::records::MessageHeader {
            channel_id: cid,
            sequence: seq,
            log_time: t,
            publish_time: t,
        };
        self.channels[channel].1 = seq.wrapping_add(1);
        let r = self.w.write_to_known_channel(&header, &self.buf);
        r.map_err(|e| self.mcap_err(e))?;
        self.written += 1;
        Ok(())
    }

    /// A metadata record.
    pub fn metadata(&mut self, name: &str, map: BTreeMap<String, String>) -> Result<(), LogError> {
        let r = self.w.write_metadata(&mcap::records::Metadata {
            name: name.to_string(),
            metadata: map,
        });
        r.map_err(|e| self.mcap_err(e))
    }

    /// An attachment.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<(), LogError> {
        let a = mcap::Attachment {
            log_time: 0,
            create_time: 0,
            name: name.to_string(),
            media_type: media_type.to_string(),
            data: Cow::Borrowed(data),
        };
        let r = self.w.attach(&a);
        r.map_err(|e| self.mcap_err(e))
    }

    /// Declares a channel from a recording's description (for rewriting files).
    pub fn add_raw_channel(&mut self, topic: &str, c: &ChannelData) -> Result<u16, LogError> {
        let sid = self
            .w
            .add_schema(&c.schema, &c.schema_encoding, &c.schema_data)
            .map_err(|e| self.mcap_err(e))?;
        let cid = self
            .w
            .add_channel(sid, topic, &c.encoding, &BTreeMap::new())
            .map_err(|e| self.mcap_err(e))?;
        Ok(cid)
    }

    /// Writes an already encoded message.
    pub fn write_raw(&mut self, channel: u16, log_time: u64, data: &[u8]) -> Result<(), LogError> {
        let seq = self.raw_seq.entry(channel).or_insert(0);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *seq,
            log_time,
            publish_time: log_time,
        };
        *seq += 1;
        let r = self.w.write_to_known_channel(&header, data);
        r.map_err(|e| self.mcap_err(e))?;
        self.written += 1;
        Ok(())
    }

    /// Finishes the file (summary, footer) and flushes it.
    pub fn finish(mut self) -> Result<u64, LogError> {
        self.w.finish().map_err(|e| LogError::Mcap {
            path: self.path.clone(),
            source: e,
        })?;
        let mut inner = self.w.into_inner();
        inner.flush().map_err(|source| LogError::Io {
            path: self.path.clone(),
            source,
        })?;
        Ok(self.written)
    }
}

/// One channel of a recording, read back.
#[derive(Debug, Clone, Default)]
pub struct ChannelData {
    /// Message encoding.
    pub encoding: String,
    /// Schema name.
    pub schema: String,
    /// Schema encoding.
    pub schema_encoding: String,
    /// Schema text.
    pub schema_data: Vec<u8>,
    /// (log_time, payload) in file order (empty for channels a filtered read skipped).
    pub messages: Vec<(u64, Vec<u8>)>,
    /// Messages in the file on this channel (also for skipped channels).
    pub count: usize,
    /// log_time of the channel's last message  [ns].
    pub last_log_time: Option<u64>,
}

/// A recording read back.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// File.
    pub path: String,
    /// Channels by topic.
    pub channels: BTreeMap<String, ChannelData>,
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachment names and sizes.
    pub attachments: Vec<(String, usize)>,
    /// Attachments (name, media type, bytes).
    pub attachment_data: Vec<(String, String, Vec<u8>)>,
    /// The file was cut short (no valid end); `channels` holds what could be read.
    pub recovered: bool,
}

impl Recording {
    /// Reads a file; a file cut off mid-chunk (killed recorder) is read up to its last
    /// complete record and marked `recovered`.
    pub fn read(path: &Path) -> Result<Self, LogError> {
        Self::read_topics(path, None)
    }

    /// Like [`Recording::read`], but keeps the payloads of the listed topics only (the others
    /// are counted): a summary of a long run needs three channels, not all of them in memory.
    pub fn read_topics(path: &Path, keep: Option<&[&str]>) -> Result<Self, LogError> {
        let p = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| LogError::Io {
            path: p.clone(),
            source,
        })?;
        let mut rec = Recording {
            path: p.clone(),
            ..Default::default()
        };
        let complete = bytes.len() >= 16 && bytes[bytes.len() - 8..] == mcap::MAGIC[..];
        rec.recovered = !complete;
        let opts: enumset::EnumSet<mcap::read::Options> = if complete {
            enumset::EnumSet::empty()
        } else {
            mcap::read::Options::IgnoreEndMagic.into()
        };
        let stream =
            mcap::read::ChunkFlattener::new_with_options(&bytes, opts).map_err(|source| {
                LogError::Mcap {
                    path: p.clone(),
                    source,
                }
            })?;
        let mut schemas: HashMap<u16, (String, String, Vec<u8>)> = HashMap::new();
        let mut chans: HashMap<u16, String> = HashMap::new();
        for r in stream {
            let r = match r {
                Ok(r) => r,
                Err(e) => {
                    if complete {
                        return Err(LogError::Mcap { path: p, source: e });
                    }
                    break;
                }
            };
            use mcap::records::Record;
            match r {
                Record::Schema { header, data } => {
                    schemas.insert(
                        header.id,
                        (
                            header.name.clone(),
                            header.encoding.clone(),
                            data.into_owned(),
                        ),
                    );
                }
                Record::Channel(c) => {
                    chans.insert(c.id, c.topic.clone());
                    let e = rec.channels.entry(c.topic.clone()).or_default();
                    e.encoding = c.message_encoding.clone();
                    if let Some((n, enc, d)) = schemas.get(&c.schema_id) {
                        e.schema = n.clone();
                        e.schema_encoding = enc.clone();
                        e.schema_data = d.clone();
                    }
                }
                Record::Message { header, data } => {
                    if let Some(t) = chans.get(&header.channel_id) {
                        let wanted = keep.is_none_or(|k| k.contains(&t.as_str()));
                        if let Some(c) = rec.channels.get_mut(t) {
                            c.count += 1;
                            c.last_log_time = Some(header.log_time);
                            if wanted {
                                c.messages.push((header.log_time, data.into_owned()));
                            }
                        }
                    }
                }
                Record::Metadata(m) => {
                    rec.metadata.insert(m.name.clone(), m.metadata.clone());
                }
                Record::Attachment { header, data, .. } => {
                    rec.attachments.push((header.name.clone(), data.len()))
                }
                _ => {}
            }
        }
        Ok(rec)
    }

    /// Decodes every message of the channel `topic` as `M` (none if the channel is absent).
    pub fn decode<M: Message>(&self, topic: &str) -> Result<Vec<M>, LogError> {
        let Some(c) = self.channels.get(topic) else {
            return Ok(Vec::new());
        };
        let enc =
            Encoding::from_message_encoding(&c.encoding).ok_or_else(|| LogError::Content {
                path: self.path.clone(),
                reason: format!("{topic}: unknown encoding {}", c.encoding),
            })?;
        c.messages
            .iter()
            .map(|(_, d)| {
                codec::decode::<M>(enc, d).map_err(|source| LogError::Codec {
                    path: self.path.clone(),
                    source,
                })
            })
            .collect()
    }

    /// Messages per channel.
    pub fn counts(&self) -> BTreeMap<String, usize> {
        self.channels
            .iter()
            .map(|(k, v)| (k.clone(), v.count))
            .collect()
    }

    /// The time series of the plant state as simulator samples.
    pub fn samples(&self) -> Result<Vec<crate::sim::Sample>, LogError> {
        let states = self.decode::<PlantStateMsg>(names::STATE)?;
        let defl: HashMap<u64, DeflectionMsg> = self
            .decode::<DeflectionMsg>(names::DEFLECTION)?
            .into_iter()
            .map(|d| (d.header.tick, d))
            .collect();
        Ok(states
            .iter()
            .map(|s| {
                let d = defl.get(&s.header.tick).copied().unwrap_or_default();
                crate::sim::Sample {
                    t_s: s.header.time_ns as f64 * 1e-9,
                    z_m: s.position_m,
                    zdot_m_s: s.velocity_m_s,
                    w_m: d.deflection_m,
                    wdot_m_s: d.deflection_rate_m_s,
                    current_a: s.current_a,
                    voltage_v: s.voltage_v,
                    gap_m: s.gap_m,
                    force_n: s.force_n,
                }
            })
            .collect())
    }

    /// Checks that every channel of a graph is present.
    pub fn expect_channels(&self, g: &crate::graph::Graph) -> Result<(), LogError> {
        let missing: Vec<&str> = g
            .channels
            .iter()
            .map(|c| c.topic.as_str())
            .filter(|t| !self.channels.contains_key(*t))
            .collect();
        if missing.is_empty() {
            Ok(())
        } else {
            Err(LogError::Content {
                path: self.path.clone(),
                reason: format!("channel(s) {} missing", missing.join(", ")),
            })
        }
    }
}
