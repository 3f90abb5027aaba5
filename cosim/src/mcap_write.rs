//! The MCAP writer behind [`crate::log::McapSink`]: each chunk's records are framed into one
//! buffer in memory, compressed in one call and written out with their message indexes when
//! the chunk is full; the summary (schemas, channels, statistics, chunk, attachment and
//! metadata indexes, summary offsets) and the footer close the file. The layout is the MCAP
//! specification's (<https://mcap.dev/spec>), record for record what the `mcap` crate writes.
//!
//! Why not the `mcap` crate's writer (0.26), which the readers and the tests still use: it
//! writes each message as about seven small writes (opcode, length, four header fields,
//! payload), each one through the chunk's compressor and two CRC writers, and offers no way to
//! hand it a chunk built elsewhere. That path cost 546–613 ns a message whatever the
//! compression; the same records framed here cost 73–164 ns (`cargo bench -p emslev-cosim
//! --bench record`, BENCHMARKS.md) — and the recorder's CPU is taken from the lockstep nodes.
//!
//! Nothing reaches the file but whole records: a chunk is written (and flushed) once it is full
//! and the next message comes (the `mcap` crate's rule), so a writer killed at any point
//! leaves a file that reads to its last chunk.

use crate::log::Compression;
use std::collections::BTreeMap;
use std::io::{self, Write};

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

/// The compressor kept across chunks (zstd's context is worth reusing; lz4 frames are cheap
/// to start).
enum Codec {
    Zstd(Box<zstd::bulk::Compressor<'static>>),
    Lz4,
    None,
}

/// Writes an MCAP file to `W`, chunked; see the module documentation.
pub struct Writer<W: Write> {
    /// `None` once finished (or after it was taken back by [`Writer::finish`]).
    w: Option<W>,
    /// Bytes written to `w`.
    pos: u64,
    /// CRC of the data section (the magic and everything before the Data End record).
    data_crc: crc32fast::Hasher,
    codec: Codec,
    compression: Compression,
    /// A chunk is written once its records pass this many bytes.
    chunk_size: usize,
    /// The open chunk's records, uncompressed.
    chunk: Vec<u8>,
    /// The open chunk's first and last message log time.
    chunk_span: Option<(u64, u64)>,
    /// Scratch: a compressed chunk, records written outside chunks, message indexes.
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

impl<W: Write> Writer<W> {
    /// Starts a file on `w` (magic and Header record); chunks of about `chunk_size`
    /// uncompressed bytes, compressed with `compression` (zstd at `zstd_level`).
    pub fn new(
        w: W,
        (profile, library): (&str, &str),
        compression: Compression,
        zstd_level: i32,
        chunk_size: usize,
    ) -> io::Result<Self> {
        let codec = match compression {
            Compression::Zstd => Codec::Zstd(Box::new(zstd::bulk::Compressor::new(zstd_level)?)),
            Compression::Lz4 => Codec::Lz4,
            Compression::None => Codec::None,
        };
        let mut s = Self {
            w: Some(w),
            pos: 0,
            data_crc: crc32fast::Hasher::new(),
            codec,
            compression,
            chunk_size: chunk_size.max(1),
            chunk: Vec::with_capacity(chunk_size.saturating_add(4096).min(64 << 20)),
            chunk_span: None,
            out: Vec::new(),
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

    fn emit(&mut self, bytes: &[u8]) -> io::Result<()> {
        if self.failed {
            return Err(io::Error::other(
                "an earlier write to this record failed; it ends there",
            ));
        }
        let Some(w) = self.w.as_mut() else {
            return Err(io::Error::other("the record is already finished"));
        };
        if let Err(e) = w.write_all(bytes) {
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
        schema_record(&mut self.chunk, &s)?;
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
        channel_record(&mut self.chunk, &c)?;
        self.channels.push(c);
        Ok(id)
    }

    /// Appends a message to the open chunk (no allocation once the chunk's buffer has grown);
    /// a chunk past its size is written out before the next message goes in (the `mcap`
    /// crate's rule, so an uncompressed file is byte for byte the one it writes).
    pub fn message(
        &mut self,
        channel: u16,
        sequence: u32,
        (log_time, publish_time): (u64, u64),
        data: &[u8],
    ) -> io::Result<()> {
        if self.chunk.len() > self.chunk_size {
            self.write_chunk()?;
        }
        let Some(c) = usize::from(channel)
            .checked_sub(1)
            .and_then(|i| self.channels.get_mut(i))
        else {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("channel {channel} not declared"),
            ));
        };
        let b = &mut self.chunk;
        c.index.push((log_time, b.len() as u64));
        c.count += 1;
        b.reserve(MESSAGE_OVERHEAD + data.len());
        b.push(op::MESSAGE);
        u64le(b, (MESSAGE_OVERHEAD - 9 + data.len()) as u64);
        u16le(b, channel);
        u32le(b, sequence);
        u64le(b, log_time);
        u64le(b, publish_time);
        b.extend_from_slice(data);
        self.chunk_span = Some(match self.chunk_span {
            None => (log_time, log_time),
            Some((a, z)) => (a.min(log_time), z.max(log_time)),
        });
        self.messages += 1;
        Ok(())
    }

    /// Writes the open chunk (if it holds any record) and its message indexes, and flushes.
    fn write_chunk(&mut self) -> io::Result<()> {
        if self.chunk.is_empty() {
            return Ok(());
        }
        let uncompressed_size = self.chunk.len() as u64;
        let crc = crc32fast::hash(&self.chunk);
        let mut packed = std::mem::take(&mut self.out);
        packed.clear();
        match &mut self.codec {
            Codec::None => {}
            Codec::Zstd(z) => {
                packed.reserve(zstd::zstd_safe::compress_bound(self.chunk.len()));
                z.compress_to_buffer(&self.chunk, &mut packed)?;
            }
            Codec::Lz4 => {
                // No block checksums (as the mcap crate writes them: some MCAP tooling gets
                // them wrong) and no content checksum: the chunk's CRC covers the same bytes,
                // and the frame's XXH32 cost 39 ns a message here (209 → 170 ns, bench
                // `record`). 4 MB blocks (the frame format's largest; a chunk is ~5 MB):
                // 170 → 156 ns.
                let mut e = lz4::EncoderBuilder::new()
                    .block_checksum(lz4::liblz4::BlockChecksum::NoBlockChecksum)
                    .checksum(lz4::liblz4::ContentChecksum::NoChecksum)
                    .block_size(lz4::BlockSize::Max4MB)
                    .build(packed)?;
                e.write_all(&self.chunk)?;
                let (v, r) = e.finish();
                r?;
                packed = v;
            }
        }
        // The chunk's records as stored: compressed, or the records themselves.
        let body = match self.codec {
            Codec::None => {
                self.out = packed;
                std::mem::take(&mut self.chunk)
            }
            _ => packed,
        };
        let compression = self.compression.mcap_name();
        let span = self.chunk_span.take();
        let (start_ns, end_ns) = span.unwrap_or((0, 0));
        let mut head = Vec::with_capacity(64);
        head.push(op::CHUNK);
        u64le(
            &mut head,
            (8 + 8 + 8 + 4 + 4 + compression.len() + 8 + body.len()) as u64,
        );
        u64le(&mut head, start_ns);
        u64le(&mut head, end_ns);
        u64le(&mut head, uncompressed_size);
        u32le(&mut head, crc);
        string(&mut head, compression)?;
        u64le(&mut head, body.len() as u64);
        let offset = self.pos;
        let compressed_size = body.len() as u64;
        let r = self.emit_data(&head).and_then(|()| self.emit_data(&body));
        // The buffers go back where they came from, to be reused by the next chunk.
        match self.codec {
            Codec::None => self.chunk = body,
            _ => self.out = body,
        }
        self.chunk.clear();
        r?;
        let length = self.pos - offset;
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
                    for &(t, o) in &c.index {
                        u64le(b, t);
                        u64le(b, o);
                    }
                    Ok(())
                })
            })?;
            c.index.clear();
        }
        let r = self.emit_data(&ix);
        self.out = ix;
        r?;
        self.chunks.push(ChunkIndex {
            start_ns,
            end_ns,
            offset,
            length,
            message_index_offsets: offsets,
            message_index_length: self.pos - ix_start,
            compressed_size,
            uncompressed_size,
        });
        if let Some((a, z)) = span {
            self.span = Some(match self.span {
                None => (a, z),
                Some((a0, z0)) => (a0.min(a), z0.max(z)),
            });
        }
        self.flush()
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
        self.write_chunk()?;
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
        self.write_chunk()?;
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
        self.write_chunk()?;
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

impl<W: Write> Drop for Writer<W> {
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
