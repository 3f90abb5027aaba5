#![allow(clippy::unwrap_used)] // tests: a panic is a failure
//! The record's MCAP writer (`emslev_cosim::mcap_write`) against the `mcap` crate's writer, an
//! independent implementation of the same specification: given the same records, an
//! uncompressed file is byte for byte the one the `mcap` crate writes; lz4 and zstd files hold
//! the same records, pass every CRC the `mcap` crate checks (chunks, data section, summary),
//! and their summary and message indexes locate every message.

use emslev_cosim::log::Compression;
use emslev_cosim::mcap_write::Writer;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::Cursor;

/// What both writers are given, in order.
enum Op {
    Schema(&'static str, &'static str, Vec<u8>),
    /// (schema index into the schemas declared so far, topic, encoding)
    Channel(usize, &'static str, &'static str),
    /// (channel index, log time, payload)
    Message(usize, u64, Vec<u8>),
    Metadata(&'static str, BTreeMap<String, String>),
    Attachment(&'static str, &'static str, Vec<u8>),
}

/// A recorder-like sequence: metadata and an attachment first, three channels (one declared
/// mid-stream, one sharing a schema), messages of varying size, metadata at the end.
fn ops() -> Vec<Op> {
    let meta = |k: &str, v: &str| BTreeMap::from([(k.to_string(), v.to_string())]);
    let mut v = vec![
        Op::Metadata("scenario", meta("toml", "[sim]\ntick_s = 1e-5\n")),
        Op::Metadata("run", meta("run_id", "test-1")),
        Op::Attachment("scenario.toml", "application/toml", b"[sim]\n".to_vec()),
        Op::Schema("emslev_msgs/msg/A", "ros2msg", b"float64 gap_m\n".to_vec()),
        Op::Schema(
            "emslev_msgs/msg/B",
            "ros2msg",
            b"float64 v\nuint8 f\n".to_vec(),
        ),
        Op::Channel(0, "/a", "cdr"),
        Op::Channel(1, "/b", "cdr"),
    ];
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    for k in 0..6000u64 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let t = k * 10_000;
        v.push(Op::Message(0, t, (t as f64).sin().to_le_bytes().to_vec()));
        let n = 4 + (x % 40) as usize;
        v.push(Op::Message(
            1,
            t,
            (0..n).map(|i| (x >> (i % 8)) as u8).collect(),
        ));
        if k == 2500 {
            v.push(Op::Channel(0, "/a2", "cdr"));
        }
        if k > 2500 && k % 3 == 0 {
            v.push(Op::Message(2, t + 5, vec![k as u8; 12]));
        }
    }
    v.push(Op::Metadata("result", meta("complete", "true")));
    v
}

fn ours(c: Compression, chunk_size: usize) -> Vec<u8> {
    let mut w = Writer::new(
        Cursor::new(Vec::new()),
        ("", "emslev test"),
        c,
        1,
        chunk_size,
    )
    .unwrap();
    let (mut schemas, mut chans, mut seq) = (Vec::new(), Vec::new(), Vec::new());
    for op in ops() {
        match op {
            Op::Schema(n, e, d) => schemas.push(w.add_schema(n, e, &d).unwrap()),
            Op::Channel(s, t, e) => {
                chans.push(w.add_channel(schemas[s], t, e).unwrap());
                seq.push(0u32);
            }
            Op::Message(ch, t, d) => {
                w.message(chans[ch], seq[ch], (t, t), &d).unwrap();
                seq[ch] += 1;
            }
            Op::Metadata(n, m) => w.metadata(n, &m).unwrap(),
            Op::Attachment(n, m, d) => w.attachment(n, m, &d).unwrap(),
        }
    }
    w.finish().unwrap().into_inner()
}

fn theirs(c: Compression, chunk_size: usize) -> Vec<u8> {
    let opts = mcap::WriteOptions::new()
        .compression(match c {
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::None => None,
        })
        .compression_level(1)
        .compression_threads(0)
        .chunk_size(Some(chunk_size as u64))
        .profile("")
        .library("emslev test");
    let mut w = mcap::Writer::with_options(Cursor::new(Vec::new()), opts).unwrap();
    let (mut schemas, mut chans, mut seq) = (Vec::new(), Vec::new(), Vec::new());
    for op in ops() {
        match op {
            Op::Schema(n, e, d) => schemas.push(w.add_schema(n, e, &d).unwrap()),
            Op::Channel(s, t, e) => {
                chans.push(w.add_channel(schemas[s], t, e, &BTreeMap::new()).unwrap());
                seq.push(0u32);
            }
            Op::Message(ch, t, d) => {
                let h = mcap::records::MessageHeader {
                    channel_id: chans[ch],
                    sequence: seq[ch],
                    log_time: t,
                    publish_time: t,
                };
                w.write_to_known_channel(&h, &d).unwrap();
                seq[ch] += 1;
            }
            Op::Metadata(n, m) => w
                .write_metadata(&mcap::records::Metadata {
                    name: n.to_string(),
                    metadata: m,
                })
                .unwrap(),
            Op::Attachment(n, m, d) => w
                .attach(&mcap::Attachment {
                    log_time: 0,
                    create_time: 0,
                    name: n.to_string(),
                    media_type: m.to_string(),
                    data: Cow::Owned(d),
                })
                .unwrap(),
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn an_uncompressed_file_is_byte_for_byte_the_mcap_crates() {
    for chunk_size in [4096, 50_000, 1 << 20] {
        let a = ours(Compression::None, chunk_size);
        let b = theirs(Compression::None, chunk_size);
        assert_eq!(a.len(), b.len(), "chunk size {chunk_size}");
        if let Some(i) = a.iter().zip(&b).position(|(x, y)| x != y) {
            panic!(
                "chunk size {chunk_size}: first difference at byte {i} of {}",
                a.len()
            );
        }
    }
}

/// Every record of a file through the `mcap` crate's linear reader with every CRC checked;
/// chunks opened (their records listed in place of the chunk), message indexes left out
/// (their offsets are checked against the summary below).
fn records(bytes: &[u8]) -> Vec<String> {
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut r = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true),
    );
    let mut rest = bytes;
    let mut out = Vec::new();
    while let Some(ev) = r.next_event() {
        match ev.unwrap() {
            LinearReadEvent::ReadRequest(n) => {
                let n = n.min(rest.len());
                r.insert(n).copy_from_slice(&rest[..n]);
                r.notify_read(n);
                rest = &rest[n..];
            }
            LinearReadEvent::Record { opcode, data } => {
                let rec = mcap::parse_record(opcode, data).unwrap();
                let s = match rec {
                    mcap::records::Record::MessageIndex(_) => continue,
                    mcap::records::Record::ChunkIndex(ix) => format!(
                        "ChunkIndex {} {} {} {}",
                        ix.message_start_time,
                        ix.message_end_time,
                        ix.uncompressed_size,
                        ix.compression
                    ),
                    // Offsets differ where the compressed sizes do (zstd's one-call and streamed
                    // output differ); they are checked by locating the records below.
                    mcap::records::Record::MetadataIndex(ix) => {
                        format!("MetadataIndex {}", ix.name)
                    }
                    mcap::records::Record::AttachmentIndex(ix) => {
                        format!(
                            "AttachmentIndex {} {} {}",
                            ix.name, ix.media_type, ix.data_size
                        )
                    }
                    mcap::records::Record::Footer(_) => "Footer".into(),
                    mcap::records::Record::SummaryOffset(o) => {
                        format!("SummaryOffset {}", o.group_opcode)
                    }
                    mcap::records::Record::DataEnd(_) => "DataEnd".into(),
                    other => format!("{other:?}"),
                };
                out.push(s);
            }
        }
    }
    out
}

#[test]
fn lz4_and_zstd_files_hold_the_mcap_crates_records_and_index_every_message() {
    for c in [Compression::Lz4, Compression::Zstd] {
        let chunk_size = 50_000;
        let a = ours(c, chunk_size);
        let b = theirs(c, chunk_size);
        let (ra, rb) = (records(&a), records(&b));
        assert!(ra.len() > 13_000, "{c}: {} records", ra.len());
        if let Some(i) = (0..ra.len().max(rb.len())).find(|&i| ra.get(i) != rb.get(i)) {
            panic!(
                "{c}: record {i} differs: {:?} vs {:?}",
                ra.get(i),
                rb.get(i)
            );
        }
        // The summary: the same statistics, schemas, channels; every chunk index points at
        // a chunk whose message indexes point at its messages.
        let (sa, sb) = (
            mcap::Summary::read(&a).unwrap().unwrap(),
            mcap::Summary::read(&b).unwrap().unwrap(),
        );
        assert_eq!(sa.stats, sb.stats, "{c}");
        assert_eq!(sa.schemas, sb.schemas, "{c}");
        assert_eq!(sa.channels, sb.channels, "{c}");
        assert_eq!(sa.chunk_indexes.len(), sb.chunk_indexes.len(), "{c}");
        assert!(sa.chunk_indexes.len() > 10, "{c}");
        assert_eq!(sa.attachment_indexes.len(), 1);
        assert_eq!(sa.metadata_indexes.len(), 3);
        let mut seen = 0u64;
        for ci in &sa.chunk_indexes {
            let ix = sa.read_message_indexes(&a, ci).unwrap();
            for (ch, entries) in ix {
                for e in entries {
                    let m = sa.seek_message(&a, ci, &e).unwrap();
                    assert_eq!(m.channel.id, ch.id, "{c}");
                    assert_eq!(m.log_time, e.log_time, "{c}");
                    seen += 1;
                }
            }
        }
        assert_eq!(
            Some(seen),
            sa.stats.as_ref().map(|s| s.message_count),
            "{c}"
        );
        // Attachment and metadata indexes locate their records.
        let at = mcap::read::attachment(&a, &sa.attachment_indexes[0]).unwrap();
        assert_eq!(
            (at.name.as_str(), &at.data[..]),
            ("scenario.toml", &b"[sim]\n"[..])
        );
        for mi in &sa.metadata_indexes {
            assert_eq!(mcap::read::metadata(&a, mi).unwrap().name, mi.name);
        }
    }
}

/// A writer killed mid-chunk (the file copied while a chunk is open, its placeholder header
/// and some of its pieces on disk): our reader reads every message of the closed chunks, in
/// order, marks the file recovered and passes nothing of the open chunk on.
#[test]
fn a_file_cut_in_an_open_chunk_reads_to_its_last_closed_chunk() {
    use emslev_cosim::codec::Encoding;
    use emslev_cosim::log::{McapSink, Recording};
    use emslev_cosim::msg::{AnyMsg, Header, MsgKind, SensorMsg};
    let dir = std::env::temp_dir().join(format!("emslev-mcapcut-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for c in [Compression::Lz4, Compression::Zstd, Compression::None] {
        let out = dir.join(format!("{c}.mcap"));
        let cut = dir.join(format!("{c}-cut.mcap"));
        let mut sink = McapSink::create_record(&out, None, (Encoding::Cdr, c), 3000).unwrap();
        let (part, _) = sink.part().unwrap().clone();
        let ch = sink
            .add_channel("/plant/sensor", MsgKind::SensorMsg)
            .unwrap();
        let mut copied = 0;
        for k in 0..20_000u64 {
            let m: AnyMsg = SensorMsg {
                header: Header::new(k, 10_000, false),
                gap_m: 0.015 + k as f64 * 1e-9,
                ..Default::default()
            }
            .into();
            sink.write(ch, &m).unwrap();
            // Mid-chunk: a third of the way into the sixth chunk.
            if k == 5 * 3000 + 1000 {
                std::fs::copy(&part, &cut).unwrap();
                copied = k + 1;
            }
        }
        sink.finish().unwrap();
        let r = Recording::read_lenient(&cut).unwrap_or_else(|e| panic!("{c}: {e}"));
        assert!(r.recovered, "{c}");
        assert!(r.corrupt.is_empty(), "{c}: {:?}", r.corrupt);
        let got: Vec<SensorMsg> = r.decode("/plant/sensor").unwrap();
        // Chunks close after ~3000 messages' worth of bytes: at least four closed, the open
        // one not passed on.
        assert!(
            got.len() >= 4 * 2900 && (got.len() as u64) < copied,
            "{c}: {} of {copied}",
            got.len()
        );
        for (k, m) in got.iter().enumerate() {
            assert_eq!(m.header.tick, k as u64, "{c}");
        }
        let full = Recording::read(&out).unwrap();
        assert_eq!(full.channels["/plant/sensor"].messages.len(), 20_000);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
