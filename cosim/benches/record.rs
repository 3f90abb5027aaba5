//! Bench binary: the record writer's cost per message, single-threaded, no IPC — what the
//! recorder pays for each sample of a run on top of receiving it. Writes 300 000 ticks of the
//! coupled run's five per-tick channels (1.5 M messages) through `McapSink` (emslev's own
//! writer, `mcap_write`: records compressed in 64 KB pieces, message indexes, summary) for each
//! chunk compression, and, for comparison, the same Message records framed into one buffer per
//! chunk and compressed in one call, without indexes or summary (the floor of a chunk writer).
//! The finish (last chunk, summary, fsync, rename) is timed apart.
//! `cargo bench -p emslev-cosim --bench record` — numbers go to BENCHMARKS.md.
#![allow(
    clippy::disallowed_macros,
    clippy::disallowed_methods,
    clippy::unwrap_used
)] // a benchmark reads the wall clock

use emslev_cosim::codec::{self, Encoding};
use emslev_cosim::log::{Compression, McapSink};
use emslev_cosim::msg::{
    AnyMsg, DeflectionMsg, ForceMsg, Header, MsgKind, PlantStateMsg, SensorMsg, VoltageMsg,
};
use std::io::Write;
use std::time::Instant;

const TICKS: u64 = 300_000;
/// Messages per chunk: 0.1 s of the 10 µs tick, five channels (the recorder's sizing).
const CHUNK: u64 = 50_000;

fn tick(k: u64) -> [AnyMsg; 5] {
    let t = k as f64 * 1e-5;
    let h = Header::new(k, 10_000, false);
    let g = 0.015 + 1e-4 * (40.0 * t).sin();
    [
        SensorMsg {
            header: h,
            gap_m: g,
            ..Default::default()
        }
        .into(),
        PlantStateMsg {
            header: h,
            gap_m: g,
            ..Default::default()
        }
        .into(),
        VoltageMsg {
            header: h,
            voltage_v: 40.0 + (k % 97) as f64 * 0.37,
            ..Default::default()
        }
        .into(),
        ForceMsg {
            header: h,
            ..Default::default()
        }
        .into(),
        DeflectionMsg {
            header: h,
            ..Default::default()
        }
        .into(),
    ]
}

const KINDS: [MsgKind; 5] = [
    MsgKind::SensorMsg,
    MsgKind::PlantStateMsg,
    MsgKind::VoltageMsg,
    MsgKind::ForceMsg,
    MsgKind::DeflectionMsg,
];

/// Through the record writer the recorder uses.
/// (seconds writing the messages, file size, seconds finishing: the last chunk, the summary,
/// fsync and rename).
fn sink(c: Compression, dir: &std::path::Path) -> (f64, u64, f64) {
    let out = dir.join(format!("bench-{c}.mcap"));
    let t0 = Instant::now();
    let mut s = McapSink::create_record(&out, None, (Encoding::Cdr, c), CHUNK).unwrap();
    let ch: Vec<usize> = KINDS
        .iter()
        .enumerate()
        .map(|(i, k)| s.add_channel(&format!("/c{i}"), *k).unwrap())
        .collect();
    for k in 0..TICKS {
        for (i, m) in tick(k).iter().enumerate() {
            s.write(ch[i], m).unwrap();
        }
    }
    let dt = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    s.finish().unwrap();
    let fin = t1.elapsed().as_secs_f64();
    let size = std::fs::metadata(&out).unwrap().len();
    std::fs::remove_file(&out).unwrap();
    (dt, size, fin)
}

/// The same Message records (opcode, length, channel, sequence, two times, payload) framed into
/// one buffer per chunk, compressed in one call and written out: the floor of a chunk writer.
fn bulk(c: Compression, dir: &std::path::Path) -> (f64, u64, f64) {
    let out = dir.join(format!("bench-bulk-{c}.bin"));
    let t0 = Instant::now();
    let mut f = std::io::BufWriter::new(std::fs::File::create(&out).unwrap());
    let mut chunk: Vec<u8> = Vec::with_capacity(8 << 20);
    let mut payload = Vec::with_capacity(128);
    let mut n = 0u64;
    let flush = |chunk: &mut Vec<u8>, f: &mut std::io::BufWriter<std::fs::File>| {
        let crc = crc32fast::hash(chunk);
        let body = match c {
            Compression::None => std::mem::take(chunk),
            Compression::Zstd => zstd::bulk::compress(chunk, 1).unwrap(),
            Compression::Lz4 => {
                let mut e = lz4::EncoderBuilder::new()
                    .build(Vec::with_capacity(chunk.len()))
                    .unwrap();
                e.write_all(chunk).unwrap();
                let (v, r) = e.finish();
                r.unwrap();
                v
            }
        };
        f.write_all(&crc.to_le_bytes()).unwrap();
        f.write_all(&body).unwrap();
        chunk.clear();
    };
    for k in 0..TICKS {
        for (i, m) in tick(k).iter().enumerate() {
            codec::encode_any(Encoding::Cdr, m, &mut payload);
            chunk.push(0x05);
            chunk.extend_from_slice(&(22 + payload.len() as u64).to_le_bytes());
            chunk.extend_from_slice(&(i as u16).to_le_bytes());
            chunk.extend_from_slice(&(k as u32).to_le_bytes());
            chunk.extend_from_slice(&(k * 10_000).to_le_bytes());
            chunk.extend_from_slice(&(k * 10_000).to_le_bytes());
            chunk.extend_from_slice(&payload);
            n += 1;
            if n.is_multiple_of(CHUNK) {
                flush(&mut chunk, &mut f);
            }
        }
    }
    let dt = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    flush(&mut chunk, &mut f);
    f.flush().unwrap();
    drop(f);
    let fin = t1.elapsed().as_secs_f64();
    let size = std::fs::metadata(&out).unwrap().len();
    std::fs::remove_file(&out).unwrap();
    (dt, size, fin)
}

fn main() {
    let dir = std::env::temp_dir();
    let msgs = (TICKS * 5) as f64;
    println!("## record writer, {TICKS} ticks × 5 channels = {msgs} messages, chunks of {CHUNK} (median of 3)");
    for c in [Compression::Lz4, Compression::Zstd, Compression::None] {
        for (what, f) in [
            ("McapSink", sink as fn(_, &_) -> (f64, u64, f64)),
            ("one buffer per chunk", bulk),
        ] {
            let mut r: Vec<(f64, u64, f64)> = (0..3).map(|_| f(c, &dir)).collect();
            r.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (dt, size, fin) = r[1];
            println!(
                "{:<5} {what:<22} {:>7.0} ns/message   {:>6.2} µs/tick   finish {:>6.1} ms   {:>6.1} MB",
                c.to_string(),
                dt / msgs * 1e9,
                dt / TICKS as f64 * 1e6,
                fin * 1e3,
                size as f64 / 1e6
            );
        }
    }
}
