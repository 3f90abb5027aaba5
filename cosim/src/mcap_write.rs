//! The MCAP writer behind [`crate::log::McapSink`]: a chunk's records are framed in memory and
//! handed to the compressor in pieces of [`PIECE`] bytes, whose output goes straight to the file
//! after the chunk's placeholder header; when the chunk is full its header is written over the
//! placeholder and its message indexes follow. The summary (schemas, channels, statistics,
//! chunk, attachment and metadata indexes, summary offsets) and the footer close the file. The
//! layout is the MCAP specification's (<https://mcap.dev/spec>), record for record what the
//! `mcap` crate writes (an uncompressed file is byte for byte its output: tests/mcap_writer.rs).
//!
//! Why not the `mcap` crate's writer (0.26), which the readers and the tests still use: it
//! writes each message as about seven small writes (opcode, length, four header fields,
//! payload), each one through the chunk's compressor and two CRC writers, and offers no way to
//! hand it records framed elsewhere. That path cost 546–613 ns a message whatever the
//! compression; this one 100–170 ns (`cargo bench -p emslev-cosim --bench record`,
//! BENCHMARKS.md) — and the recorder's CPU is taken from the lockstep nodes.
//!
//! Why pieces, not one call per chunk: a chunk holds 0.1 s of a run (~5 MB), and compressing
//! and writing it at once held the recorder's core for milliseconds on a kernel that does not
//! preempt (`PREEMPT_NONE`); a lockstep node queued behind it waited that long. Pieces bound
//! each burst to tens of microseconds.
//!
//! A writer killed mid-chunk leaves the placeholder header (length `u64::MAX`, as the `mcap`
//! crate's): readers see where the file was cut, and every chunk before it reads.

use std::collections::BTreeMap;
use std::io::{self, Seek, SeekFrom, Write};
use std::sync::{Arc, Mutex};

/// How a record's chunks are compressed. Every MCAP reader we know (Foxglove, the `mcap` CLI,
/// the Python and Rust libraries, this crate's reader) reads all three.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// LZ4 frames: a run's default. The recorder's CPU is taken from the lockstep nodes; with
    /// lz4 the 4-process coupled run keeps 0.73× its rate without a recorder, 0.64× with zstd,
    /// for files ~50 % larger than zstd's (BENCHMARKS.md).
    #[default]
    Lz4,
    /// zstd level 1: the smallest files (rewritten and re-simulated records use it).
    Zstd,
    /// Uncompressed chunks: files ~3× the lz4 size, and no faster a run than lz4 (the bytes
    /// written cost what the compression saves).
    None,
}

impl Compression {
    /// The chunk's compression name in MCAP (`""` for none).
    pub fn mcap_name(self) -> &'static str {
        match self {
            Compression::Lz4 => "lz4",
            Compression::Zstd => "zstd",
            Compression::None => "",
        }
    }
}

impl std::fmt::Display for Compression {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Compression::None => "none",
            c => c.mcap_name(),
        })
    }
}

impl std::str::FromStr for Compression {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "lz4" => Ok(Compression::Lz4),
            "zstd" => Ok(Compression::Zstd),
            "none" => Ok(Compression::None),
            _ => Err(format!("`{s}`: expected lz4, zstd or none")),
        }
    }
}

/// Records are passed to the compressor (and on to the file) in pieces of this many bytes:
/// lz4's block size, and about 100 µs of the recorder's work.
pub const PIECE: usize = 64 << 10;

/// The file's first and last eight bytes.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Record opcodes (MCAP specification, "Records").
mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const ATTACHMENT: u8 = 0x09;
    pub const ATTACHMENT_INDEX: u8 = 0x0A;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// Bytes of a Message record before its payload: opcode, length, channel id, sequence, log
/// time, publish time.
const MESSAGE_OVERHEAD: usize = 1 + 8 + 2 + 4 + 8 + 8;

fn u16le(b: &mut Vec<u8>, v: u16) {
    b.extend_from_slice(&v.to_le_bytes());
}
fn u32le(b: &mut Vec<u8>, v: u32) {
    b.extend_from_slice(&v.to_le_bytes());
}
fn u64le(b: &mut Vec<u8>, v: u64) {
    b.extend_from_slice(&v.to_le_bytes());
}

/// A length that the format stores in 32 bits; longer is refused rather than wrapped.
fn len32(n: usize, what: &str) -> io::Result<u32> {
    u32::try_from(n).map_err(|_| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{what} of {n} bytes does not fit MCAP's 32-bit length"),
        )
    })
}

/// `String`: u32 byte length, UTF-8 bytes.
fn string(b: &mut Vec<u8>, s: &str) -> io::Result<()> {
    u32le(b, len32(s.len(), "a string")?);
    b.extend_from_slice(s.as_bytes());
    Ok(())
}

/// A u32 byte-length prefix filled in once `body` has written the entries (maps, arrays).
fn prefixed32(
    b: &mut Vec<u8>,
    body: impl FnOnce(&mut Vec<u8>) -> io::Result<()>,
) -> io::Result<()> {
    let at = b.len();
    u32le(b, 0);
    body(b)?;
    let n = len32(b.len() - at - 4, "a map or array")?;
    b[at..at + 4].copy_from_slice(&n.to_le_bytes());
    Ok(())
}

/// `Map<string, string>`, in key order.
fn string_map(b: &mut Vec<u8>, m: &BTreeMap<String, String>) -> io::Result<()> {
    prefixed32(b, |b| {
        for (k, v) in m {
            string(b, k)?;
            string(b, v)?;
        }
        Ok(())
    })
}

/// One record: opcode, u64 content length, content.
fn record(
    b: &mut Vec<u8>,
    opcode: u8,
    body: impl FnOnce(&mut Vec<u8>) -> io::Result<()>,
) -> io::Result<()> {
    b.push(opcode);
    let at = b.len();
    u64le(b, 0);
    body(b)?;
    let n = (b.len() - at - 8) as u64;
    b[at..at + 8].copy_from_slice(&n.to_le_bytes());
    Ok(())
}

struct Schema {
    id: u16,
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct Channel {
    id: u16,
    schema_id: u16,
    topic: String,
    encoding: String,
    /// Messages on it so far.
    count: u64,
    /// (log time, offset in the chunk's records) of its messages in the open chunk.
    index: Vec<(u64, u64)>,
}

/// What the summary's Chunk Index record says of one chunk.
struct ChunkIndex {
    start_ns: u64,
    end_ns: u64,
    offset: u64,
    length: u64,
    message_index_offsets: Vec<(u16, u64)>,
    message_index_length: u64,
    compressed_size: u64,
    uncompressed_size: u64,
}

/// Where a Metadata or Attachment record is, for its index record.
struct Placed {
    offset: u64,
    length: u64,
    name: String,
    /// Attachments: media type and data size.
    attachment: Option<(String, u64)>,
}

/// Where the lz4 encoder writes: a buffer the writer drains after each piece (the encoder owns
/// its sink and gives no mutable access to it).
#[derive(Clone, Default)]
struct Shared(Arc<Mutex<Vec<u8>>>);

impl Shared {
    fn take_into(&self, out: &mut Vec<u8>) {
        if let Ok(mut v) = self.0.lock() {
            out.extend_from_slice(&v);
            v.clear();
        }
    }
}

impl Write for Shared {
    fn write(&mut self, b: &[u8]) -> io::Result<usize> {
        self.0
            .lock()
            .map_err(|_| io::Error::other("lz4 output buffer poisoned"))?
            .extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// The open chunk's compressor.
enum Packer {
    None,
    Lz4(lz4::Encoder<Shared>, Shared),
    Zstd(zstd::stream::write::Encoder<'static, Vec<u8>>),
}

impl Packer {
    fn new(c: Compression, zstd_level: i32) -> io::Result<Self> {
        Ok(match c {
            Compression::None => Packer::None,
            Compression::Zstd => {
                Packer::Zstd(zstd::stream::write::Encoder::new(Vec::new(), zstd_level)?)
            }
            Compression::Lz4 => {
                let sink = Shared::default();
                // No block checksums (as the mcap crate writes them: some MCAP tooling gets
                // them wrong) and no content checksum: the chunk's CRC covers the same bytes,
                // and the frame's XXH32 cost 39 ns a message here (bench `record`). 64 KB
                // blocks (lz4's default): each piece is compressed as it comes.
                let e = lz4::EncoderBuilder::new()
                    .block_checksum(lz4::liblz4::BlockChecksum::NoBlockChecksum)
                    .checksum(lz4::liblz4::ContentChecksum::NoChecksum)
                    .block_size(lz4::BlockSize::Max64KB)
                    .build(sink.clone())?;
                Packer::Lz4(e, sink)
            }
        })
    }

    /// Compresses `records`, appending what the compressor emits to `out`.
    fn pack(&mut self, records: &[u8], out: &mut Vec<u8>) -> io::Result<()> {
        match self {
            Packer::None => out.extend_from_slice(records),
            Packer::Lz4(e, sink) => {
                e.write_all(records)?;
                sink.take_into(out);
            }
            Packer::Zstd(e) => {
                e.write_all(records)?;
                out.append(e.get_mut());
            }
        }
        Ok(())
    }

    /// Ends the compressed stream, appending its last bytes to `out`.
    fn finish(self, out: &mut Vec<u8>) -> io::Result<()> {
        match self {
            Packer::None => {}
            Packer::Lz4(e, sink) => {
                let (_, r) = e.finish();
                r?;
                sink.take_into(out);
            }
            Packer::Zstd(e) => out.append(&mut e.finish()?),
        }
        Ok(())
    }
}

/// The chunk being written: its placeholder header is in the file, its compressed records
/// follow it as they are packed.
struct OpenChunk {
    /// File offset of its opcode.
    start: u64,
    /// CRC of the data section before it (its header is written last; the CRCs of the header
    /// and of the stored bytes are combined in file order then).
    before: crc32fast::Hasher,
    /// CRC of the stored (compressed) bytes written so far.
    stored_crc: crc32fast::Hasher,
    stored: u64,
    /// CRC and size of the records packed so far (uncompressed).
    records_crc: crc32fast::Hasher,
    records: u64,
    packer: Packer,
    /// First and last message log time.
    span: Option<(u64, u64)>,
}

/// Writes an MCAP file to `W`, chunked; see the module documentation.
pub struct Writer<W: Write + Seek> {
    /// `None` once finished (or after it was taken back by [`Writer::finish`]).
    w: Option<W>,
    /// Bytes written to `w`.
    pos: u64,
    /// CRC of the data section (the magic and everything before the Data End record).
    data_crc: crc32fast::Hasher,
    compression: Compression,
    zstd_level: i32,
    /// A chunk is closed once its records pass this many bytes.
    chunk_size: usize,
    open: Option<OpenChunk>,
    /// Records of the open chunk not yet packed (less than [`PIECE`] bytes).
    stage: Vec<u8>,
    /// Scratch: compressed output, records written outside chunks, message indexes.
    out: Vec<u8>,
    schemas: Vec<Schema>,
    channels: Vec<Channel>,
    chunks: Vec<ChunkIndex>,
    metadata: Vec<Placed>,
    attachments: Vec<Placed>,
    span: Option<(u64, u64)>,
    messages: u64,
    /// An earlier write to `w` failed: the file ends somewhere inside a record.
    failed: bool,
}

impl<W: Write + Seek> Writer<W> {
    /// Starts a file on `w` (magic and Header record); chunks of about `chunk_size`
    /// uncompressed bytes, compressed with `compression` (zstd at `zstd_level`).
    pub fn new(
        w: W,
        (profile, library): (&str, &str),
        compression: Compression,
        zstd_level: i32,
        chunk_size: usize,
    ) -> io::Result<Self> {
        let mut s = Self {
            w: Some(w),
            pos: 0,
            data_crc: crc32fast::Hasher::new(),
            compression,
            zstd_level,
            chunk_size: chunk_size.max(1),
            open: None,
            stage: Vec::with_capacity(PIECE + 4096),
            out: Vec::with_capacity(PIECE + 4096),
            schemas: Vec::new(),
            channels: Vec::new(),
            chunks: Vec::new(),
            metadata: Vec::new(),
            attachments: Vec::new(),
            span: None,
            messages: 0,
            failed: false,
        };
        let mut b = MAGIC.to_vec();
        record(&mut b, op::HEADER, |b| {
            string(b, profile)?;
            string(b, library)
        })?;
        s.emit_data(&b)?;
        Ok(s)
    }

    /// Writes `bytes` to the data section.
    fn emit_data(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.data_crc.update(bytes);
        self.emit(bytes)
    }

    /// The stream, unless an earlier write failed or the file is finished.
    fn stream(&mut self) -> io::Result<&mut W> {
        if self.failed {
            return Err(io::Error::other(
                "an earlier write to this record failed; it ends there",
            ));
        }
        self.w
            .as_mut()
            .ok_or_else(|| io::Error::other("the record is already finished"))
    }

    fn emit(&mut self, bytes: &[u8]) -> io::Result<()> {
        if let Err(e) = self.stream()?.write_all(bytes) {
            self.failed = true;
            return Err(e);
        }
        self.pos += bytes.len() as u64;
        Ok(())
    }

    /// Declares a schema (an identical one already declared is reused); its id (from 1).
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        if let Some(s) = self
            .schemas
            .iter()
            .find(|s| s.name == name && s.encoding == encoding && s.data == data)
        {
            return Ok(s.id);
        }
        let id = u16::try_from(self.schemas.len() + 1)
            .map_err(|_| io::Error::other("more than 65 535 schemas"))?;
        let s = Schema {
            id,
            name: name.to_string(),
            encoding: encoding.to_string(),
            data: data.to_vec(),
        };
        self.open_chunk()?;
        schema_record(&mut self.stage, &s)?;
        self.schemas.push(s);
        Ok(id)
    }

    /// Declares a channel on schema `schema_id` (0: none); its id (from 1, in order, as the
    /// `mcap` crate numbers them; an identical channel already declared is reused).
    pub fn add_channel(&mut self, schema_id: u16, topic: &str, encoding: &str) -> io::Result<u16> {
        if let Some(c) = self
            .channels
            .iter()
            .find(|c| c.schema_id == schema_id && c.topic == topic && c.encoding == encoding)
        {
            return Ok(c.id);
        }
        let id = u16::try_from(self.channels.len() + 1)
            .map_err(|_| io::Error::other("more than 65 535 channels"))?;
        if schema_id != 0 && !self.schemas.iter().any(|s| s.id == schema_id) {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("channel {topic}: schema {schema_id} not declared"),
            ));
        }
        let c = Channel {
            id,
            schema_id,
            topic: topic.to_string(),
            encoding: encoding.to_string(),
            count: 0,
            index: Vec::new(),
        };
        self.open_chunk()?;
        channel_record(&mut self.stage, &c)?;
        self.channels.push(c);
        Ok(id)
    }

    /// Appends a message to the open chunk (no allocation once the buffers have grown); a
    /// chunk past its size is closed before the next message goes in (the `mcap` crate's
    /// rule, so an uncompressed file is byte for byte the one it writes).
    pub fn message(
        &mut self,
        channel: u16,
        sequence: u32,
        (log_time, publish_time): (u64, u64),
        data: &[u8],
    ) -> io::Result<()> {
        if usize::from(channel).wrapping_sub(1) >= self.channels.len() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("channel {channel} not declared"),
            ));
        }
        if self
            .open
            .as_ref()
            .is_some_and(|o| o.records as usize + self.stage.len() > self.chunk_size)
        {
            self.close_chunk()?;
        }
        self.open_chunk()?;
        let Some(o) = self.open.as_mut() else {
            return Err(io::Error::other("no open chunk"));
        };
        let c = &mut self.channels[usize::from(channel) - 1];
        let b = &mut self.stage;
        c.index.push((log_time, o.records + b.len() as u64));
        c.count += 1;
        b.reserve(MESSAGE_OVERHEAD + data.len());
        b.push(op::MESSAGE);
        u64le(b, (MESSAGE_OVERHEAD - 9 + data.len()) as u64);
        u16le(b, channel);
        u32le(b, sequence);
        u64le(b, log_time);
        u64le(b, publish_time);
        b.extend_from_slice(data);
        o.span = Some(match o.span {
            None => (log_time, log_time),
            Some((a, z)) => (a.min(log_time), z.max(log_time)),
        });
        self.messages += 1;
        if self.stage.len() >= PIECE {
            self.pack_stage()?;
        }
        Ok(())
    }

    /// The chunk header: the placeholder (`None`: its sizes and CRC all ones, as the `mcap`
    /// crate writes it) or the real one; both of the same length.
    fn chunk_header(&self, o: Option<&OpenChunk>) -> io::Result<Vec<u8>> {
        let compression = self.compression.mcap_name();
        let mut h = Vec::with_capacity(64);
        h.push(op::CHUNK);
        match o {
            None => {
                u64le(&mut h, u64::MAX);
                u64le(&mut h, 0);
                u64le(&mut h, 0);
                u64le(&mut h, u64::MAX);
                u32le(&mut h, u32::MAX);
                string(&mut h, compression)?;
                u64le(&mut h, u64::MAX);
            }
            Some(o) => {
                let (start_ns, end_ns) = o.span.unwrap_or((0, 0));
                u64le(
                    &mut h,
                    (8 + 8 + 8 + 4 + 4 + compression.len() + 8) as u64 + o.stored,
                );
                u64le(&mut h, start_ns);
                u64le(&mut h, end_ns);
                u64le(&mut h, o.records);
                u32le(&mut h, o.records_crc.clone().finalize());
                string(&mut h, compression)?;
                u64le(&mut h, o.stored);
            }
        }
        Ok(h)
    }

    /// Opens a chunk if none is: its placeholder header goes to the file.
    fn open_chunk(&mut self) -> io::Result<()> {
        if self.open.is_some() {
            return Ok(());
        }
        let head = self.chunk_header(None)?;
        let start = self.pos;
        let before = self.data_crc.clone();
        // Outside the data CRC: the header counts there when the real one is written.
        self.emit(&head)?;
        self.open = Some(OpenChunk {
            start,
            before,
            stored_crc: crc32fast::Hasher::new(),
            stored: 0,
            records_crc: crc32fast::Hasher::new(),
            records: 0,
            packer: Packer::new(self.compression, self.zstd_level)?,
            span: None,
        });
        Ok(())
    }

    /// Compresses the staged records and writes what the compressor gave back.
    fn pack_stage(&mut self) -> io::Result<()> {
        let Some(o) = self.open.as_mut() else {
            return Ok(());
        };
        let mut out = std::mem::take(&mut self.out);
        out.clear();
        o.records_crc.update(&self.stage);
        o.records += self.stage.len() as u64;
        let r = o.packer.pack(&self.stage, &mut out);
        self.stage.clear();
        let r = r.and_then(|()| self.emit_stored(&out));
        self.out = out;
        r
    }

    /// Writes compressed bytes of the open chunk.
    fn emit_stored(&mut self, bytes: &[u8]) -> io::Result<()> {
        if bytes.is_empty() {
            return Ok(());
        }
        self.emit(bytes)?;
        if let Some(o) = self.open.as_mut() {
            o.stored_crc.update(bytes);
            o.stored += bytes.len() as u64;
        }
        Ok(())
    }

    /// Closes the open chunk (if any): the rest of its records packed, the compressed stream
    /// ended, its real header written over the placeholder, its message indexes after it;
    /// then a flush, so a killed writer leaves every closed chunk on disk.
    fn close_chunk(&mut self) -> io::Result<()> {
        if self.open.is_none() {
            return Ok(());
        }
        self.pack_stage()?;
        let mut out = std::mem::take(&mut self.out);
        out.clear();
        let r = match self.open.as_mut() {
            Some(o) => std::mem::replace(&mut o.packer, Packer::None).finish(&mut out),
            None => Ok(()),
        };
        let r = r.and_then(|()| self.emit_stored(&out));
        self.out = out;
        r?;
        let Some(o) = self.open.take() else {
            return Ok(());
        };
        let head = self.chunk_header(Some(&o))?;
        let end = self.pos;
        self.rewrite_at(o.start, &head)?;
        let mut crc = o.before.clone();
        crc.update(&head);
        crc.combine(&o.stored_crc);
        self.data_crc = crc;
        let length = end - o.start;
        // Message indexes, in channel order, for the channels with messages in the chunk.
        let mut ix = std::mem::take(&mut self.out);
        ix.clear();
        let mut offsets = Vec::new();
        let ix_start = self.pos;
        for c in &mut self.channels {
            if c.index.is_empty() {
                continue;
            }
            offsets.push((c.id, ix_start + ix.len() as u64));
            record(&mut ix, op::MESSAGE_INDEX, |b| {
                u16le(b, c.id);
                prefixed32(b, |b| {
                    for &(t, at) in &c.index {
                        u64le(b, t);
                        u64le(b, at);
                    }
                    Ok(())
                })
            })?;
            c.index.clear();
        }
        let r = self.emit_data(&ix);
        self.out = ix;
        r?;
        let (start_ns, end_ns) = o.span.unwrap_or((0, 0));
        self.chunks.push(ChunkIndex {
            start_ns,
            end_ns,
            offset: o.start,
            length,
            message_index_offsets: offsets,
            message_index_length: self.pos - ix_start,
            compressed_size: o.stored,
            uncompressed_size: o.records,
        });
        if let Some((a, z)) = o.span {
            self.span = Some(match self.span {
                None => (a, z),
                Some((a0, z0)) => (a0.min(a), z0.max(z)),
            });
        }
        self.flush()
    }

    /// Writes `bytes` at `offset` (before the end) and returns to the end.
    fn rewrite_at(&mut self, offset: u64, bytes: &[u8]) -> io::Result<()> {
        let end = self.pos;
        let w = self.stream()?;
        let r = w
            .seek(SeekFrom::Start(offset))
            .and_then(|_| w.write_all(bytes))
            .and_then(|()| w.seek(SeekFrom::Start(end)))
            .map(|_| ());
        if r.is_err() {
            self.failed = true;
        }
        r
    }

    fn flush(&mut self) -> io::Result<()> {
        if let Some(w) = self.w.as_mut() {
            if let Err(e) = w.flush() {
                self.failed = true;
                return Err(e);
            }
        }
        Ok(())
    }

    /// A Metadata record (the open chunk is written first, so records stay in order).
    pub fn metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> io::Result<()> {
        self.close_chunk()?;
        let mut b = std::mem::take(&mut self.out);
        b.clear();
        let r = record(&mut b, op::METADATA, |b| {
            string(b, name)?;
            string_map(b, map)
        });
        let offset = self.pos;
        let r = r.and_then(|()| self.emit_data(&b));
        let length = b.len() as u64;
        self.out = b;
        r?;
        self.metadata.push(Placed {
            offset,
            length,
            name: name.to_string(),
            attachment: None,
        });
        Ok(())
    }

    /// An Attachment record (log and create time 0), with its CRC.
    pub fn attachment(&mut self, name: &str, media_type: &str, data: &[u8]) -> io::Result<()> {
        self.close_chunk()?;
        let mut b = Vec::with_capacity(data.len() + 64 + name.len() + media_type.len());
        record(&mut b, op::ATTACHMENT, |b| {
            u64le(b, 0);
            u64le(b, 0);
            string(b, name)?;
            string(b, media_type)?;
            u64le(b, data.len() as u64);
            b.extend_from_slice(data);
            let crc = crc32fast::hash(&b[9..]);
            u32le(b, crc);
            Ok(())
        })?;
        let offset = self.pos;
        self.emit_data(&b)?;
        self.attachments.push(Placed {
            offset,
            length: b.len() as u64,
            name: name.to_string(),
            attachment: Some((media_type.to_string(), data.len() as u64)),
        });
        Ok(())
    }

    /// Writes the open chunk, the Data End record, the summary, the footer and the closing
    /// magic, flushes, and hands back the stream.
    pub fn finish(mut self) -> io::Result<W> {
        self.close()?;
        self.w
            .take()
            .ok_or_else(|| io::Error::other("the record is already finished"))
    }

    fn close(&mut self) -> io::Result<()> {
        self.close_chunk()?;
        let mut b = Vec::new();
        record(&mut b, op::DATA_END, |b| {
            u32le(b, self.data_crc.clone().finalize());
            Ok(())
        })?;
        self.emit(&b)?;
        let summary_start = self.pos;
        let mut s = Vec::new();
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        let mut group = |s: &mut Vec<u8>, opcode: u8, from: usize| {
            if s.len() > from {
                groups.push((opcode, summary_start + from as u64, (s.len() - from) as u64));
            }
        };
        let from = s.len();
        for x in &self.schemas {
            schema_record(&mut s, x)?;
        }
        group(&mut s, op::SCHEMA, from);
        let from = s.len();
        for c in &self.channels {
            channel_record(&mut s, c)?;
        }
        group(&mut s, op::CHANNEL, from);
        let from = s.len();
        record(&mut s, op::STATISTICS, |b| {
            u64le(b, self.messages);
            u16le(b, self.schemas.len() as u16);
            u32le(b, self.channels.len() as u32);
            u32le(b, self.attachments.len() as u32);
            u32le(b, self.metadata.len() as u32);
            u32le(b, self.chunks.len() as u32);
            let (a, z) = self.span.unwrap_or((0, 0));
            u64le(b, a);
            u64le(b, z);
            prefixed32(b, |b| {
                for c in self.channels.iter().filter(|c| c.count > 0) {
                    u16le(b, c.id);
                    u64le(b, c.count);
                }
                Ok(())
            })
        })?;
        group(&mut s, op::STATISTICS, from);
        let from = s.len();
        let compression = self.compression.mcap_name();
        for c in &self.chunks {
            record(&mut s, op::CHUNK_INDEX, |b| {
                u64le(b, c.start_ns);
                u64le(b, c.end_ns);
                u64le(b, c.offset);
                u64le(b, c.length);
                prefixed32(b, |b| {
                    for &(id, o) in &c.message_index_offsets {
                        u16le(b, id);
                        u64le(b, o);
                    }
                    Ok(())
                })?;
                u64le(b, c.message_index_length);
                string(b, compression)?;
                u64le(b, c.compressed_size);
                u64le(b, c.uncompressed_size);
                Ok(())
            })?;
        }
        group(&mut s, op::CHUNK_INDEX, from);
        let from = s.len();
        for a in &self.attachments {
            let (media_type, size) = a.attachment.clone().unwrap_or_default();
            record(&mut s, op::ATTACHMENT_INDEX, |b| {
                u64le(b, a.offset);
                u64le(b, a.length);
                u64le(b, 0);
                u64le(b, 0);
                u64le(b, size);
                string(b, &a.name)?;
                string(b, &media_type)
            })?;
        }
        group(&mut s, op::ATTACHMENT_INDEX, from);
        let from = s.len();
        for m in &self.metadata {
            record(&mut s, op::METADATA_INDEX, |b| {
                u64le(b, m.offset);
                u64le(b, m.length);
                string(b, &m.name)
            })?;
        }
        group(&mut s, op::METADATA_INDEX, from);
        let summary_offset_start = summary_start + s.len() as u64;
        for (opcode, start, length) in &groups {
            record(&mut s, op::SUMMARY_OFFSET, |b| {
                b.push(*opcode);
                u64le(b, *start);
                u64le(b, *length);
                Ok(())
            })?;
        }
        // The footer's CRC covers the summary up to and including its own offset fields.
        s.push(op::FOOTER);
        u64le(&mut s, 8 + 8 + 4);
        u64le(&mut s, summary_start);
        u64le(&mut s, summary_offset_start);
        let crc = crc32fast::hash(&s);
        u32le(&mut s, crc);
        s.extend_from_slice(MAGIC);
        self.emit(&s)?;
        self.flush()
    }
}

impl<W: Write + Seek> Drop for Writer<W> {
    /// A writer dropped unfinished (an error on the way out) still closes its file, as the
    /// `mcap` crate's does; errors then are ignored (the file reads to its last chunk).
    fn drop(&mut self) {
        if self.w.is_some() && !self.failed {
            let _ = self.close();
        }
    }
}

fn schema_record(b: &mut Vec<u8>, s: &Schema) -> io::Result<()> {
    record(b, op::SCHEMA, |b| {
        u16le(b, s.id);
        string(b, &s.name)?;
        string(b, &s.encoding)?;
        u32le(b, len32(s.data.len(), "a schema")?);
        b.extend_from_slice(&s.data);
        Ok(())
    })
}

fn channel_record(b: &mut Vec<u8>, c: &Channel) -> io::Result<()> {
    record(b, op::CHANNEL, |b| {
        u16le(b, c.id);
        u16le(b, c.schema_id);
        string(b, &c.topic)?;
        string(b, &c.encoding)?;
        string_map(b, &BTreeMap::new())
    })
}
