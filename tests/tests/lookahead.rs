#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures; the harness times out on the wall clock
//! Lookahead (issue 11): a node runs ahead of a producer by its link's fixed delay, waiting
//! only for the sample it will use. The real binaries: the record is byte-identical with and
//! without lookahead, over iceoryx2 processes and in-process threads, and equal to the tick
//! engine's — also for a run that ends early by an event while a consumer is ahead (the end
//! of the run travels with the link's delay), with jitter and drops on the links.

mod harness;

use emslev_cosim::log::Recording;
use harness::{emslev, payloads, run_ok, scenario, TempDir};
use std::path::Path;

fn three_ways(dir: &TempDir, sc: &str, set: &[&str]) -> (serde_json::Value, String) {
    let (a, b, c) = (dir.path("a.mcap"), dir.path("b.mcap"), dir.path("c.mcap"));
    let mut x = vec![sc];
    x.extend_from_slice(set);
    let with = |out: &str, extra: &[&str]| {
        let mut y = x.clone();
        y.extend_from_slice(&["--out", out]);
        y.extend_from_slice(extra);
        run_ok(&y)
    };
    let v = with(&a, &[]);
    with(&b, &["--no-lookahead"]);
    with(&c, &["--transport", "inproc"]);
    let pa = payloads(&a);
    assert!(pa == payloads(&b), "lookahead and plain lockstep differ");
    assert!(pa == payloads(&c), "processes and threads differ");
    // The tick engine: the same gap at every sampled tick.
    let csv = dir.path("tick.csv");
    let mut xs = vec![
        "simulate",
        sc,
        "--engine",
        "tick",
        "--csv",
        &csv,
        "--sample-s",
        "1e-3",
    ];
    xs.extend_from_slice(set);
    let out = emslev(&xs);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let samples = Recording::read(Path::new(&a)).unwrap().samples().unwrap();
    let mut rows = 0;
    for l in std::fs::read_to_string(&csv).unwrap().lines().skip(1) {
        let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        let k = (f[0] / 1e-5).round() as usize;
        assert_eq!(samples[k].gap_m, f[7], "tick {k}");
        rows += 1;
    }
    assert!(rows > 10);
    (v, a)
}

#[test]
fn lookahead_keeps_the_record_of_a_delayed_loop() {
    let dir = TempDir::new("la-ok");
    let sc = scenario("ch6-pd.toml");
    let (v, _) = three_ways(
        &dir,
        &sc,
        &[
            "--set",
            "sim.duration_s=0.5",
            "--set",
            "initial.gap_m=0.0152",
            "--set",
            "latency.actuator_ticks=20",
            "--set",
            "latency.sensor_ticks=3",
            "--set",
            "latency.sensor_jitter_ticks=2",
        ],
    );
    assert_eq!(v["outcome"], "completed", "{v}");
    assert_eq!(v["counts"]["/plant/state"], 50_001);
}

#[test]
fn a_run_that_ends_early_while_a_consumer_is_ahead_keeps_its_record() {
    // Coupled, 70 ticks of loop delay (beyond its margin of 10): the vehicle is lost early.
    // The controller runs up to 40 ticks ahead of the plant (sensor link), the plant up to 30
    // ahead of the controller, the beam and the plant a few ahead of each other.
    let dir = TempDir::new("la-end");
    let sc = scenario("ch8-coupled.toml");
    let (v, a) = three_ways(
        &dir,
        &sc,
        &[
            "--set",
            "sim.duration_s=2",
            "--set",
            "latency.sensor_ticks=40",
            "--set",
            "latency.actuator_ticks=30",
            "--set",
            "latency.actuator_drop=0.05",
            "--set",
            "latency.force_ticks=5",
            "--set",
            "latency.deflection_ticks=3",
            "--set",
            "latency.deflection_jitter_ticks=2",
            "--set",
            "sim.seed=5",
        ],
    );
    let events = v["summary"]["events"].as_array().unwrap();
    assert!(!events.is_empty(), "{v}");
    let ticks = v["counts"]["/plant/state"].as_u64().unwrap();
    assert!(ticks < 200_001, "ended early: {ticks} ticks");
    // Every per-tick channel stops at the plant's last tick.
    let rec = Recording::read(Path::new(&a)).unwrap();
    for (topic, c) in &rec.channels {
        if topic != "/events" {
            assert_eq!(c.messages.len() as u64, ticks, "{topic}");
        }
    }
}
