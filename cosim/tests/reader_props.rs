#![allow(clippy::unwrap_used)] // tests: a panic is a failure
//! Property tests of the record reader on mutated files (issue 8): bytes flipped, the file cut
//! anywhere, garbage spliced in — reading returns a recording (corrupt parts listed) or an
//! error, never a panic, never a hang, never more messages than the file had.

use emslev_cosim::codec::Encoding;
use emslev_cosim::log::{Compression, McapSink, Recording};
use emslev_cosim::msg::{AnyMsg, Header, MsgKind, SensorMsg};
use proptest::prelude::*;
use std::path::PathBuf;

/// A small record: 3 000 sensor samples in chunks of ~200 messages, with metadata; lz4 chunks
/// (a run's record) or zstd ones (a rewritten record).
fn original(lz4: bool) -> (PathBuf, Vec<u8>, usize) {
    let dir = std::env::temp_dir().join(format!("emslev-props-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("orig.mcap");
    let mut sink = if lz4 {
        McapSink::create_record(&p, None, (Encoding::Cdr, Compression::Lz4), 200).unwrap()
    } else {
        McapSink::create(&p, Encoding::Cdr, 200).unwrap()
    };
    let c = sink
        .add_channel("/plant/sensor", MsgKind::SensorMsg)
        .unwrap();
    sink.metadata("run", [("run_id".to_string(), "props".to_string())].into())
        .unwrap();
    let n = 3000;
    for k in 0..n {
        let m: AnyMsg = SensorMsg {
            header: Header::new(k, 10_000, false),
            gap_m: 0.015 + k as f64 * 1e-9,
            ..Default::default()
        }
        .into();
        sink.write(c, &m).unwrap();
    }
    sink.finish().unwrap();
    let bytes = std::fs::read(&p).unwrap();
    (dir, bytes, n as usize)
}

fn read_back(dir: &std::path::Path, bytes: &[u8], case: u64) -> Option<usize> {
    let p = dir.join(format!("m{case}.mcap"));
    std::fs::write(&p, bytes).unwrap();
    let r = Recording::read_lenient(&p);
    let _ = std::fs::remove_file(&p);
    r.ok().map(|r| r.channels.values().map(|c| c.count).sum())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn mutated_records_never_panic(
        flips in proptest::collection::vec((any::<prop::sample::Index>(), 1u8..=255), 0..6),
        cut in proptest::option::of(any::<prop::sample::Index>()),
        splice in proptest::option::of((any::<prop::sample::Index>(), proptest::collection::vec(any::<u8>(), 1..64))),
        case in any::<u64>(),
    ) {
        let (dir, orig, n) = original(case % 2 == 0);
        let mut b = orig.clone();
        for (i, x) in flips {
            let at = i.index(b.len());
            b[at] ^= x;
        }
        if let Some((i, g)) = splice {
            let at = i.index(b.len());
            b.splice(at..at, g);
        }
        if let Some(i) = cut {
            b.truncate(i.index(b.len() + 1));
        }
        if let Some(count) = read_back(&dir, &b, case) {
            prop_assert!(count <= n, "{count} messages from a file of {n}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
