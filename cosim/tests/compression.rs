#![allow(clippy::unwrap_used)] // tests: a panic is a failure
//! A record's chunk compression: lz4 (a run's default), zstd and none hold the same messages,
//! byte for byte, as read by this crate's reader and by the `mcap` crate's own reader (an
//! independent decompressor path); each file names its compression in every chunk.

use emslev_cosim::codec::Encoding;
use emslev_cosim::log::{Compression, McapSink, Recording};
use emslev_cosim::msg::{AnyMsg, Header, MsgKind, SensorMsg, VoltageMsg};

/// Writes 20 000 ticks of two channels (a slowly varying gap, a noisy voltage) in chunks of
/// ~2 000 messages.
fn write(dir: &std::path::Path, c: Compression) -> std::path::PathBuf {
    let out = dir.join(format!("{c}.mcap"));
    let mut sink = McapSink::create_record(&out, None, (Encoding::Cdr, c), 2000).unwrap();
    let s = sink
        .add_channel("/plant/sensor", MsgKind::SensorMsg)
        .unwrap();
    let v = sink
        .add_channel("/controller/voltage", MsgKind::VoltageMsg)
        .unwrap();
    for k in 0..20_000u64 {
        let t = k as f64 * 1e-5;
        let m: AnyMsg = SensorMsg {
            header: Header::new(k, 10_000, k == 19_999),
            gap_m: 0.015 + 1e-4 * (40.0 * t).sin(),
            ..Default::default()
        }
        .into();
        sink.write(s, &m).unwrap();
        let m: AnyMsg = VoltageMsg {
            header: Header::new(k, 10_000, k == 19_999),
            voltage_v: 100.0 * (k.wrapping_mul(2_654_435_761) % 1000) as f64 / 1000.0,
            ..Default::default()
        }
        .into();
        sink.write(v, &m).unwrap();
    }
    sink.finish().unwrap();
    out
}

#[test]
fn lz4_zstd_and_uncompressed_records_hold_the_same_messages() {
    let dir = std::env::temp_dir().join(format!("emslev-compression-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let kinds = [Compression::Lz4, Compression::Zstd, Compression::None];
    let mut ours = Vec::new();
    let mut sizes = Vec::new();
    for c in kinds {
        let p = write(&dir, c);
        sizes.push(std::fs::metadata(&p).unwrap().len());
        let bytes = std::fs::read(&p).unwrap();
        // The mcap crate's own reader: every chunk says its compression, and its messages.
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(
            summary.chunk_indexes.len() >= 10,
            "{c}: {} chunks",
            summary.chunk_indexes.len()
        );
        for ci in &summary.chunk_indexes {
            assert_eq!(ci.compression, c.mcap_name(), "{c}");
        }
        let theirs: Vec<(u16, u64, Vec<u8>)> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.id, m.log_time, m.data.into_owned())
            })
            .collect();
        assert_eq!(theirs.len(), 40_000, "{c}");
        // Ours: the same payloads in the same order per channel.
        let r = Recording::read(&p).unwrap();
        assert!(r.corrupt.is_empty() && !r.recovered, "{c}");
        for (topic, id) in [("/plant/sensor", 0), ("/controller/voltage", 1)] {
            let ch = &r.channels[topic];
            let want: Vec<(u64, Vec<u8>)> = theirs
                .iter()
                .filter(|m| {
                    m.0 == summary
                        .channels
                        .values()
                        .find(|x| x.topic == topic)
                        .unwrap()
                        .id
                })
                .map(|m| (m.1, m.2.clone()))
                .collect();
            assert_eq!(ch.messages, want, "{c} {topic} ({id})");
        }
        let gaps: Vec<SensorMsg> = r.decode("/plant/sensor").unwrap();
        assert_eq!(gaps.len(), 20_000);
        assert!(gaps[19_999].header.is_final());
        ours.push(r.channels.clone());
    }
    for (c, o) in kinds.iter().zip(&ours).skip(1) {
        assert_eq!(o, &ours[0], "{c} differs from lz4");
    }
    // The trade: zstd smallest, none largest.
    assert!(
        sizes[1] < sizes[0] && sizes[0] < sizes[2],
        "sizes lz4/zstd/none {sizes:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn compression_names_parse_and_print() {
    for c in [Compression::Lz4, Compression::Zstd, Compression::None] {
        assert_eq!(c.to_string().parse::<Compression>().unwrap(), c);
    }
    let e = "gzip".parse::<Compression>().unwrap_err();
    assert!(e.contains("lz4, zstd or none"), "{e}");
    assert_eq!(Compression::default(), Compression::Lz4);
}
