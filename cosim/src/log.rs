//! The record: MCAP files written by the recorder and read back by `emslev run`'s summary (and
//! replay). log_time and publish_time are simulated time in ns from 0; one channel per topic,
//! named as the topic; chunks lz4- (a run's record) or zstd-compressed and sized to a span of
//! simulated time. Written by [`crate::mcap_write`], read with the `mcap` crate's parser.

use crate::codec::{self, Encoding};
use crate::msg::{names, AnyMsg, DeflectionMsg, Message, MsgKind, PlantStateMsg};
use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};

/// Record failures.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// File system.
    #[error("{path}: {}", io_text(source))]
    Io {
        /// File.
        path: String,
        /// Error.
        source: std::io::Error,
    },
    /// MCAP library.
    #[error("{path}: MCAP: {}", mcap_text(source))]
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
    /// Not an MCAP file at all.
    #[error("{path}: not an MCAP file ({reason})")]
    NotMcap {
        /// File.
        path: String,
        /// What was found.
        reason: String,
    },
    /// An MCAP file, but not an emslev record.
    #[error("{path}: not an emslev record (channels {channels}; no `run` metadata)")]
    NotEmslev {
        /// File.
        path: String,
        /// Its channels.
        channels: String,
    },
    /// A record too large for a command that holds it in memory.
    #[error("{path}: too large to hold in memory for this command (its messages pass {budget_mb} MB: half the memory available, or EMSLEV_MEMORY_MB); `replay summary`, `replay export` and `plot` stream a record of any length")]
    TooLarge {
        /// File.
        path: String,
        /// The budget  [MB].
        budget_mb: usize,
    },
    /// Chunks that fail their CRC or do not decode.
    #[error("{path}: corrupt record: {spans}")]
    Corrupt {
        /// File.
        path: String,
        /// What is corrupt where.
        spans: String,
    },
    /// A file that cannot be written or read as asked (`emslev_sys`'s rules).
    #[error(transparent)]
    File(#[from] emslev_sys::FileError),
    /// Not an emslev recording.
    #[error("{path}: {reason}")]
    Content {
        /// File.
        path: String,
        /// What is missing.
        reason: String,
    },
}

impl LogError {
    /// Whether the user must fix the input (exit 2): a file that cannot be read as given, is no
    /// MCAP or no emslev record, or is refused by the one safe way to read and write
    /// (`emslev_sys`); otherwise the reading or writing itself failed (exit 1).
    pub fn is_input_error(&self) -> bool {
        match self {
            LogError::Io { .. } | LogError::NotMcap { .. } | LogError::NotEmslev { .. } => true,
            LogError::File(e) => e.refused,
            _ => false,
        }
    }
}

/// Writes messages into an MCAP file, on channels declared up front.
pub struct McapSink<W: Write + Seek> {
    w: crate::mcap_write::Writer<W>,
    path: String,
    enc: Encoding,
    /// MCAP channel id and next sequence number of each declared channel.
    channels: Vec<(u16, u32)>,
    raw_seq: HashMap<u16, u32>,
    buf: Vec<u8>,
    /// Messages written so far.
    pub written: u64,
    /// The part file and its rename into place when finished.
    commit: Option<Commit>,
}

/// The pending rename of a record's part file.
struct Commit {
    /// `None` once committed.
    pending: Option<emslev_sys::Pending>,
    /// A record that is not finished keeps what reached the disk under its name (a run's
    /// record); otherwise the part is removed.
    keep_partial: bool,
}

impl Drop for Commit {
    fn drop(&mut self) {
        // Not finished (an error, a panic): a run's record keeps what reached the disk (it
        // reads to its last chunk); any other file is removed (the pending's own drop). The
        // sink's writer is dropped, and so flushed, before this.
        if let Some(p) = self.pending.take() {
            if self.keep_partial {
                let _ = p.settle();
            }
        }
    }
}

pub use crate::mcap_write::Compression;

/// Approximate bytes one message adds to the record (payload and record overhead), for sizing
/// chunks to a span of simulated time.
pub const BYTES_PER_MESSAGE: u64 = 64 + 31;

pub use emslev_sys::io_text;

fn mcap_text(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => io_text(io),
        other => other.to_string(),
    }
}

impl McapSink<std::io::BufWriter<std::fs::File>> {
    /// Creates `path` (zstd chunks) the way every output is written (`emslev_sys::Output`):
    /// beside its name and renamed into place by [`McapSink::finish`]; an unfinished file is
    /// removed. Chunks hold about `chunk_messages` messages.
    pub fn create(path: &Path, enc: Encoding, chunk_messages: u64) -> Result<Self, LogError> {
        let (f, pending) = emslev_sys::Output::create_record(path, "output")?;
        let mut s = Self::on_file(
            f,
            path.display().to_string(),
            (enc, Compression::Zstd),
            chunk_messages,
        )?;
        s.commit = Some(Commit {
            pending: Some(pending),
            keep_partial: false,
        });
        Ok(s)
    }

    /// A run's record for `out`: written to a private part file beside it and renamed to `out`
    /// by [`McapSink::finish`] — never a half-written `out`. `part` is the part `emslev run`
    /// made for the recorder (`None`: one is made here). A record left unfinished (a full
    /// disk, an error) keeps what reached the disk under its name: it reads to its last chunk.
    pub fn create_record(
        out: &Path,
        part: Option<&Path>,
        format: (Encoding, Compression),
        chunk_messages: u64,
    ) -> Result<Self, LogError> {
        let (f, pending) = match part {
            Some(p) => emslev_sys::Pending::adopt(out, p, "--out")?,
            None => emslev_sys::Output::create_record(out, "--out")?,
        };
        let mut s = Self::on_file(f, out.display().to_string(), format, chunk_messages)?;
        s.commit = Some(Commit {
            pending: Some(pending),
            keep_partial: true,
        });
        Ok(s)
    }

    /// The part file being written and its final name.
    pub fn part(&self) -> Option<(PathBuf, PathBuf)> {
        let p = self.commit.as_ref()?.pending.as_ref()?;
        Some((p.part_path(), p.target()))
    }

    fn on_file(
        f: std::fs::File,
        p: String,
        (enc, compression): (Encoding, Compression),
        chunk_messages: u64,
    ) -> Result<Self, LogError> {
        let library = format!("emslev {}", env!("CARGO_PKG_VERSION"));
        // zstd at level 1: the recorder's CPU is taken from the lockstep nodes on a busy host;
        // level 1 cost 20 % less recorder time than zstd's default (3) in a coupled run here,
        // for a file ~10 % larger. Compression runs in the recorder's own thread (a worker
        // pool would take cores from the nodes).
        let chunk_size = (chunk_messages.max(1) * BYTES_PER_MESSAGE).max(4096);
        let w = crate::mcap_write::Writer::new(
            std::io::BufWriter::new(f),
            ("", &library),
            compression,
            1,
            usize::try_from(chunk_size).unwrap_or(usize::MAX),
        )
        .map_err(|source| LogError::Io {
            path: p.clone(),
            source,
        })?;
        Ok(Self {
            w,
            path: p,
            enc,
            channels: Vec::new(),
            raw_seq: HashMap::new(),
            buf: Vec::with_capacity(128),
            written: 0,
            commit: None,
        })
    }
}

impl<W: Write + Seek> McapSink<W> {
    fn io_err(&self, source: std::io::Error) -> LogError {
        LogError::Io {
            path: self.path.clone(),
            source,
        }
    }

    /// Declares a channel for messages of `kind` on `topic`; returns its index for
    /// [`McapSink::write`].
    pub fn add_channel(&mut self, topic: &str, kind: MsgKind) -> Result<usize, LogError> {
        let (schema, ros2msg) = (kind.schema(), kind.ros2msg());
        let schema_data: &[u8] = match self.enc {
            Encoding::Cdr => ros2msg.as_bytes(),
            Encoding::Bincode => b"",
        };
        let sid = self
            .w
            .add_schema(schema, self.enc.schema_encoding(), schema_data)
            .map_err(|e| self.io_err(e))?;
        let cid = self
            .w
            .add_channel(sid, topic, self.enc.message_encoding())
            .map_err(|e| self.io_err(e))?;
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
        self.channels[channel].1 = seq.wrapping_add(1);
        let r = self.w.message(cid, seq, (t, t), &self.buf);
        r.map_err(|e| self.io_err(e))?;
        self.written += 1;
        Ok(())
    }

    /// A metadata record.
    pub fn metadata(&mut self, name: &str, map: BTreeMap<String, String>) -> Result<(), LogError> {
        let r = self.w.metadata(name, &map);
        r.map_err(|e| self.io_err(e))
    }

    /// An attachment.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<(), LogError> {
        let r = self.w.attachment(name, media_type, data);
        r.map_err(|e| self.io_err(e))
    }

    /// Declares a channel from a recording's description (for rewriting files).
    pub fn add_raw_channel(&mut self, topic: &str, c: &ChannelData) -> Result<u16, LogError> {
        let sid = self
            .w
            .add_schema(&c.schema, &c.schema_encoding, &c.schema_data)
            .map_err(|e| self.io_err(e))?;
        let cid = self
            .w
            .add_channel(sid, topic, &c.encoding)
            .map_err(|e| self.io_err(e))?;
        Ok(cid)
    }

    /// Writes an already encoded message.
    pub fn write_raw(&mut self, channel: u16, log_time: u64, data: &[u8]) -> Result<(), LogError> {
        let seq = self.raw_seq.entry(channel).or_insert(0);
        let sequence = *seq;
        *seq += 1;
        let r = self
            .w
            .message(channel, sequence, (log_time, log_time), data);
        r.map_err(|e| self.io_err(e))?;
        self.written += 1;
        Ok(())
    }

    /// Finishes the file (summary, footer) and flushes it; the writer and the pending
    /// rename are returned.
    fn close(mut self) -> Result<(u64, W, Option<Commit>), LogError> {
        let commit = self.commit.take();
        let inner = self.w.finish().map_err(|source| LogError::Io {
            path: self.path.clone(),
            source,
        })?;
        Ok((self.written, inner, commit))
    }
}

impl McapSink<std::io::BufWriter<std::fs::File>> {
    /// Finishes the file (summary, footer), flushes it, syncs it and renames it into place.
    pub fn finish(self) -> Result<u64, LogError> {
        let (written, inner, commit) = self.close()?;
        let f = inner.into_inner().map_err(|e| LogError::Io {
            path: "record".into(),
            source: e.into_error(),
        })?;
        if let Some(p) = commit.and_then(|mut c| c.pending.take()) {
            p.commit(&f)?;
        }
        Ok(written)
    }
}

/// One channel of a recording, read back.
#[derive(Debug, Clone, Default, PartialEq)]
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
    /// The writer named in the file's header (`emslev 0.1.0` for emslev's records, which
    /// always carry every CRC: a zero CRC there is not "not computed" but a changed file).
    pub library: String,
    /// Chunks whose CRC or content did not check out: skipped, never passed on.
    pub corrupt: Vec<CorruptSpan>,
}

/// A part of a record that could not be trusted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CorruptSpan {
    /// Bytes of the file read when it was found (about where it is).
    pub offset: u64,
    /// Its first message's time  [ns], where known.
    pub start_ns: Option<u64>,
    /// Its last message's time  [ns], where known.
    pub end_ns: Option<u64>,
    /// The channels it held, where known.
    pub channels: Vec<String>,
    /// What was wrong.
    pub reason: String,
}

impl std::fmt::Display for CorruptSpan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.start_ns, self.end_ns) {
            (Some(a), Some(b)) => write!(
                f,
                "chunk t = {:.6} .. {:.6} s",
                a as f64 * 1e-9,
                b as f64 * 1e-9
            )?,
            _ => write!(f, "near byte {}", self.offset)?,
        }
        if !self.channels.is_empty() {
            write!(f, " ({})", self.channels.join(", "))?;
        }
        write!(f, ": {}", self.reason)
    }
}

/// A message's channel while a record is scanned: its topic and what is kept of it.
pub struct MessageChannel<'a> {
    /// Topic.
    pub topic: &'a str,
    /// The channel's data (push to `messages` to keep the payload).
    pub data: &'a mut ChannelData,
    /// The metadata records read so far (emslev writes the scenario's before any message).
    pub metadata: &'a BTreeMap<String, BTreeMap<String, String>>,
}

/// The trajectory sample of a plant state and the deflection of its tick.
pub fn sample_of(m: &PlantStateMsg, d: &DeflectionMsg) -> emslev_model::sim::Sample {
    emslev_model::sim::Sample {
        t_s: m.header.time_ns as f64 * 1e-9,
        z_m: m.position_m,
        zdot_m_s: m.velocity_m_s,
        w_m: d.deflection_m,
        wdot_m_s: d.deflection_rate_m_s,
        current_a: m.current_a,
        voltage_v: m.voltage_v,
        gap_m: m.gap_m,
        force_n: m.force_n,
    }
}

/// The memory a command may fill with a record's payloads: `EMSLEV_MEMORY_MB` if set, else
/// half of what the kernel reports available (`MemAvailable`), at least 256 MB.
pub fn memory_budget() -> usize {
    if let Some(mb) = std::env::var("EMSLEV_MEMORY_MB")
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok())
    {
        return mb.max(1).saturating_mul(1 << 20);
    }
    let kb = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|m| {
            m.lines()
                .find(|l| l.starts_with("MemAvailable:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<usize>().ok())
        })
        .unwrap_or(4 << 20);
    (kb.saturating_mul(1024) / 2).max(256 << 20)
}

/// Largest record a reader accepts (a chunk holds 0.1 s of a run: a few MB).
const MAX_RECORD_BYTES: usize = 256 << 20;

/// Decompresses a chunk's records into `out` and checks its CRC.
fn open_chunk(
    h: &mcap::records::ChunkHeader,
    data: &[u8],
    out: &mut Vec<u8>,
    crc_required: bool,
) -> Result<(), String> {
    out.clear();
    if h.uncompressed_size > MAX_RECORD_BYTES as u64 {
        return Err(format!("claims {} bytes uncompressed", h.uncompressed_size));
    }
    match h.compression.as_str() {
        "" => out.extend_from_slice(data),
        "zstd" => {
            *out = zstd::bulk::decompress(data, h.uncompressed_size as usize)
                .map_err(|e| format!("does not decompress: {e}"))?;
        }
        "lz4" => {
            // An LZ4 frame; read at most the size the header claims (plus one byte, so a
            // frame that holds more is seen as such).
            use std::io::Read;
            // A frame with a content checksum (XXH32; the mcap crate's lz4 chunks, records
            // before emslev wrote its own chunks) finds a flipped bit before the CRC.
            let bad = |e: std::io::Error| {
                format!(
                    "does not decompress (lz4: {e}): a corrupt chunk, its messages are not used"
                )
            };
            let d = lz4::Decoder::new(data).map_err(bad)?;
            d.take(h.uncompressed_size + 1)
                .read_to_end(out)
                .map_err(bad)?;
        }
        other => return Err(format!("unknown compression {other:?}")),
    }
    if out.len() as u64 != h.uncompressed_size {
        return Err(format!(
            "{} bytes uncompressed, header says {}",
            out.len(),
            h.uncompressed_size
        ));
    }
    if h.uncompressed_crc == 0 && crc_required {
        return Err(
            "CRC missing (0) in a record of emslev, which always writes one: the file was changed, its messages are not used"
                .into(),
        );
    }
    if h.uncompressed_crc != 0 {
        let crc = crc32fast::hash(out);
        if crc != h.uncompressed_crc {
            return Err(format!(
                "CRC mismatch (stored {:08x}, computed {crc:08x}): a corrupt chunk, its messages are not used",
                h.uncompressed_crc
            ));
        }
    }
    Ok(())
}

impl Recording {
    /// Reads a file; a file cut off mid-chunk (killed recorder) is read up to its last
    /// complete record and marked `recovered`.
    ///
    /// Refused: a file that is not MCAP ([`LogError::NotMcap`]), an MCAP file that is not an
    /// emslev record ([`LogError::NotEmslev`]), and one with a corrupt chunk
    /// ([`LogError::Corrupt`]; `replay recover` keeps the intact chunks around it).
    pub fn read(path: &Path) -> Result<Self, LogError> {
        Self::read_topics(path, None)?.trusted()
    }

    /// Like [`Recording::read`], but a corrupt chunk is skipped and listed in `corrupt`.
    pub fn read_lenient(path: &Path) -> Result<Self, LogError> {
        let r = Self::read_topics(path, None)?;
        r.require_emslev()?;
        Ok(r)
    }

    /// Itself if it is an emslev record without corrupt chunks.
    pub fn trusted(self) -> Result<Self, LogError> {
        self.require_emslev()?;
        if !self.corrupt.is_empty() {
            return Err(LogError::Corrupt {
                path: self.path.clone(),
                spans: self
                    .corrupt
                    .iter()
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
                    .join("; "),
            });
        }
        Ok(self)
    }

    /// An emslev record: its `run` metadata, or channels of emslev's schemas.
    pub fn require_emslev(&self) -> Result<(), LogError> {
        let ours = self.metadata.contains_key("run")
            || self
                .channels
                .values()
                .any(|c| c.schema.starts_with("emslev_msgs/"));
        if ours {
            return Ok(());
        }
        let chans: Vec<String> = self
            .channels
            .iter()
            .take(8)
            .map(|(t, c)| format!("{t} [{}]", crate::scenario::cut(&c.schema, 40)))
            .collect();
        Err(LogError::NotEmslev {
            path: self.path.clone(),
            channels: if chans.is_empty() {
                "none".into()
            } else {
                chans.join(", ")
            },
        })
    }

    /// Like [`Recording::read`], but keeps the payloads of the listed topics only (the others
    /// are counted): a summary of a long run needs three channels, not all of them in memory.
    ///
    /// The payloads kept are bounded by half the memory available
    /// ([`memory_budget`]): a larger record is [`LogError::TooLarge`], read no further,
    /// instead of a process the kernel kills.
    pub fn read_topics(path: &Path, keep: Option<&[&str]>) -> Result<Self, LogError> {
        Self::scan_bounded(path, &mut |c, t, d| {
            if keep.is_none_or(|k| k.contains(&c.topic)) {
                c.data.messages.push((t, d.to_vec()));
                // The payload, its Vec and the (time, Vec) slot.
                d.len() + 40
            } else {
                0
            }
        })
    }

    /// [`Recording::scan`] for a caller that keeps what `on_message` returns the size of:
    /// once that passes [`memory_budget`] the read stops and is [`LogError::TooLarge`].
    pub fn scan_bounded(
        path: &Path,
        on_message: &mut dyn FnMut(MessageChannel<'_>, u64, &[u8]) -> usize,
    ) -> Result<Self, LogError> {
        let budget = memory_budget();
        let held = std::cell::Cell::new(0usize);
        let r = Self::scan_until(
            path,
            &mut |c, t, d| held.set(held.get() + on_message(c, t, d)),
            &|| held.get() > budget,
        )?;
        if held.get() > budget {
            return Err(LogError::TooLarge {
                path: path.display().to_string(),
                budget_mb: budget >> 20,
            });
        }
        Ok(r)
    }

    /// Reads a file front to back in bounded memory (a chunk at a time, whatever the file's
    /// size), calling `on_message` with every message; channels, metadata and attachments
    /// are kept, message payloads only where `on_message` keeps them.
    ///
    /// Every chunk's CRC is checked: a corrupt chunk is skipped and listed in `corrupt`
    /// (with its time span and channels), never passed on. A file cut short is read to its
    /// last complete record and marked `recovered`. A file that is not MCAP at all is
    /// [`LogError::NotMcap`].
    pub fn scan(
        path: &Path,
        on_message: &mut dyn FnMut(MessageChannel<'_>, u64, &[u8]),
    ) -> Result<Self, LogError> {
        Self::scan_until(path, on_message, &|| false)
    }

    /// [`Recording::scan`], ending early (before the next read) once `enough()` says so.
    pub fn scan_until(
        path: &Path,
        on_message: &mut dyn FnMut(MessageChannel<'_>, u64, &[u8]),
        enough: &dyn Fn() -> bool,
    ) -> Result<Self, LogError> {
        use mcap::records::Record;
        use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
        use std::io::Read;
        let p = path.display().to_string();
        let io = |source| LogError::Io {
            path: p.clone(),
            source,
        };
        // A regular file (a device or a FIFO is refused before a byte is read), noted as an
        // input: no output of this command may replace it.
        let mut f = emslev_sys::read::open(path, emslev_sys::Kind::RECORD)?;
        let mut rec = Recording {
            path: p.clone(),
            ..Default::default()
        };
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_end_magic(false)
                .with_emit_chunks(true)
                .with_validate_data_section_crc(true)
                .with_record_length_limit(MAX_RECORD_BYTES),
        );
        let mut schemas: HashMap<u16, (String, String, Vec<u8>)> = HashMap::new();
        let mut chans: HashMap<u16, String> = HashMap::new();
        let mut offset: u64 = 0;
        let mut seen_magic = false;
        let mut ended = false;
        let mut eof = false;
        let mut chunk_buf: Vec<u8> = Vec::new();
        while let Some(ev) = reader.next_event() {
            let ev = match ev {
                Ok(ev) => ev,
                Err(e) => {
                    if !seen_magic {
                        return Err(LogError::NotMcap {
                            path: p.clone(),
                            reason: format!("{e}"),
                        });
                    }
                    // Every chunk checked out, but the data section as a whole does not: bytes
                    // outside the chunks' own CRCs (an index, a metadata record) were changed.
                    if let mcap::McapError::BadDataCrc { saved, calculated } = e {
                        rec.corrupt.push(CorruptSpan {
                            offset,
                            start_ns: None,
                            end_ns: None,
                            channels: Vec::new(),
                            reason: format!(
                                "the data section's CRC does not match (stored {saved:08x}, computed {calculated:08x}): the file was changed after it was written"
                            ),
                        });
                        break;
                    }
                    // A chunk still being written when the writer died (killed, disk full)
                    // has mcap's placeholder length: the file was cut short there.
                    let in_progress =
                        matches!(e, mcap::McapError::RecordTooLarge { len: u64::MAX, .. });
                    if eof || in_progress || matches!(e, mcap::McapError::UnexpectedEof) {
                        rec.recovered = true;
                        break;
                    }
                    // A broken record frame: nothing after it can be located.
                    rec.recovered = true;
                    rec.corrupt.push(CorruptSpan {
                        offset,
                        start_ns: None,
                        end_ns: None,
                        channels: Vec::new(),
                        reason: format!("unreadable from here on: {e}"),
                    });
                    break;
                }
            };
            match ev {
                LinearReadEvent::ReadRequest(n) => {
                    if enough() {
                        break;
                    }
                    let buf = reader.insert(n.min(8 << 20));
                    let got = f.read(buf).map_err(io)?;
                    reader.notify_read(got);
                    if got == 0 {
                        if !seen_magic {
                            return Err(LogError::NotMcap {
                                path: p.clone(),
                                reason: "too short to be an MCAP file".into(),
                            });
                        }
                        eof = true;
                        if !ended {
                            rec.recovered = true;
                            break;
                        }
                    }
                    offset += got as u64;
                }
                LinearReadEvent::Record { opcode, data } => {
                    seen_magic = true;
                    let r = mcap::parse_record(opcode, data).map_err(|source| LogError::Mcap {
                        path: p.clone(),
                        source,
                    })?;
                    let mut visit = |r: Record<'_>, rec: &mut Recording| match r {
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
                                if let Some(c) = rec.channels.get_mut(t) {
                                    c.count += 1;
                                    c.last_log_time = Some(header.log_time);
                                    on_message(
                                        MessageChannel {
                                            topic: t,
                                            data: c,
                                            metadata: &rec.metadata,
                                        },
                                        header.log_time,
                                        &data,
                                    );
                                }
                            }
                        }
                        Record::Metadata(m) => {
                            rec.metadata.insert(m.name.clone(), m.metadata.clone());
                        }
                        Record::Attachment { header, data, .. } => {
                            rec.attachments.push((header.name.clone(), data.len()));
                            rec.attachment_data.push((
                                header.name.clone(),
                                header.media_type.clone(),
                                data.into_owned(),
                            ));
                        }
                        Record::DataEnd(_) | Record::Footer(_) => ended = true,
                        _ => {}
                    };
                    let emslev_writer = rec.library.starts_with("emslev ");
                    match r {
                        Record::Header(h) => rec.library = h.library.clone(),
                        Record::DataEnd(d) if d.data_section_crc == 0 && emslev_writer => {
                            ended = true;
                            rec.corrupt.push(CorruptSpan {
                                offset,
                                start_ns: None,
                                end_ns: None,
                                channels: Vec::new(),
                                reason: "the data section's CRC is missing (0) in a record of emslev, which always writes one: the file was changed".into(),
                            });
                        }
                        Record::Chunk { header, data } => {
                            match open_chunk(&header, &data, &mut chunk_buf, emslev_writer) {
                                Ok(()) => {
                                    let plain = mcap::records::ChunkHeader {
                                        compression: String::new(),
                                        compressed_size: chunk_buf.len() as u64,
                                        ..header
                                    };
                                    let inner = mcap::read::ChunkReader::new(plain, &chunk_buf)
                                        .map_err(|source| LogError::Mcap {
                                            path: p.clone(),
                                            source,
                                        })?;
                                    for r in inner {
                                        match r {
                                            Ok(r) => visit(r, &mut rec),
                                            Err(e) => {
                                                rec.corrupt.push(CorruptSpan {
                                                    offset,
                                                    start_ns: Some(header.message_start_time),
                                                    end_ns: Some(header.message_end_time),
                                                    channels: Vec::new(),
                                                    reason: format!("a record inside: {e}"),
                                                });
                                                break;
                                            }
                                        }
                                    }
                                }
                                Err(reason) => rec.corrupt.push(CorruptSpan {
                                    offset,
                                    start_ns: Some(header.message_start_time),
                                    end_ns: Some(header.message_end_time),
                                    channels: Vec::new(),
                                    reason,
                                }),
                            }
                        }
                        Record::MessageIndex(ix) => {
                            // Follows its chunk: names the channels a corrupt chunk held.
                            if let Some(c) = rec.corrupt.last_mut().filter(|c| c.offset == offset) {
                                if let Some(t) = chans.get(&ix.channel_id) {
                                    c.channels.push(t.clone());
                                }
                            }
                        }
                        other => visit(other, &mut rec),
                    }
                }
            }
        }
        if !seen_magic {
            return Err(LogError::NotMcap {
                path: p,
                reason: "empty".into(),
            });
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
    pub fn samples(&self) -> Result<Vec<emslev_model::sim::Sample>, LogError> {
        let states = self.decode::<PlantStateMsg>(names::STATE)?;
        let defl: HashMap<u64, DeflectionMsg> = self
            .decode::<DeflectionMsg>(names::DEFLECTION)?
            .into_iter()
            .map(|d| (d.header.tick, d))
            .collect();
        Ok(states
            .iter()
            .map(|s| sample_of(s, &defl.get(&s.header.tick).copied().unwrap_or_default()))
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
