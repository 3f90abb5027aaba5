//! Bench binary: wall time of `study delay` on ch6-pd and of a 400-point sweep.
//! `cargo bench -p emslev --bench studies`
#![allow(
    clippy::disallowed_macros,
    clippy::disallowed_methods,
    clippy::unwrap_used
)] // a benchmark reads the wall clock and prints

use emslev_cosim::sim::Engine;
use emslev_cosim::study::{delay_study, sweep_point, sweep_run, DelayLink, SweepAxis};
use emslev_cosim::Scenario;
use rayon::prelude::*;
use std::time::Instant;

fn main() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/ch6-pd.toml"
    ))
    .unwrap();
    let s = Scenario::from_toml_str(&text, "ch6-pd.toml", &[]).unwrap();
    for _ in 0..3 {
        let t = Instant::now();
        let d = delay_study(&s, DelayLink::Actuator, 30.0).unwrap();
        println!(
            "study delay ch6-pd (30 s runs, 10 µs tick): {:.3} s wall, {} runs, critical {} ticks",
            t.elapsed().as_secs_f64(),
            d.growth_rate_per_delay.len(),
            d.critical_delay_ticks.unwrap()
        );
    }
    let axes: Vec<SweepAxis> = [
        "controller.kp=16000:25000:20",
        "controller.kd=20000:40000:20",
    ]
    .iter()
    .map(|a| a.parse().unwrap())
    .collect();
    for engine in [Engine::Reference, Engine::Tick] {
        let t = Instant::now();
        let rows: Vec<_> = (0..400)
            .into_par_iter()
            .map(|i| {
                let (sc, v) = sweep_point(&text, "ch6-pd.toml", &[], &axes, i).unwrap();
                sweep_run(&sc, engine, i, v).unwrap()
            })
            .collect();
        let stable = rows.iter().filter(|r| r.stable).count();
        println!("sweep 400 points (20x20 K_p x K_d, 10 s each, {engine:?}): {:.3} s wall, {stable} stable", t.elapsed().as_secs_f64());
    }
}
