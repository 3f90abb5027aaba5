//! Bench binary: wall time of the analysis and the monolithic engines.
//! `cargo bench -p emslev-cosim --bench analysis` — numbers go to BENCHMARKS.md.
#![allow(clippy::disallowed_methods)] // a benchmark reads the wall clock by definition

use emslev_cosim::analysis::{stability_map, GridRange, Linear};
use emslev_cosim::model::Model;
use emslev_cosim::sim::{simulate, Engine, SimOptions};
use emslev_cosim::Scenario;
use std::time::Instant;

fn time<F: FnMut()>(name: &str, reps: usize, mut f: F) {
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    println!(
        "{name:<58} median {:>9.4} s   min {:>9.4} s   ({reps} runs)",
        t[reps / 2],
        t[0]
    );
}

fn scenario(o: &[&str]) -> Scenario {
    let o: Vec<String> = o.iter().map(|s| s.to_string()).collect();
    Scenario::from_toml_str("", "bench", &o).expect("scenario")
}

fn main() {
    println!("threads: {}", rayon::current_num_threads());
    let coupled = scenario(&[
        "model.kind=coupled",
        "controller.kp=40000",
        "controller.kd=56000",
    ]);
    let lin = Linear::of(&Model::from_scenario(&coupled));
    let kp: GridRange = "0:160000:200".parse().expect("range");
    let kd: GridRange = "0:100000:200".parse().expect("range");
    time(
        "stability map 200x200 coupled (+200 exact boundary lines)",
        7,
        || {
            let m = stability_map(&lin, kp, kd, 0.0, 200).expect("map");
            assert_eq!(m.cells.len(), 40_000);
        },
    );
    for (name, o) in [
        ("rigid", &["initial.gap_m=0.0151", "sim.duration_s=60"][..]),
        (
            "coupled",
            &[
                "model.kind=coupled",
                "controller.kp=40000",
                "controller.kd=56000",
                "initial.gap_m=0.0151",
                "sim.duration_s=60",
            ],
        ),
    ] {
        let s = scenario(o);
        for engine in [Engine::Reference, Engine::Tick] {
            let label = format!("60 s {name} {engine:?} (metrics on the 10 µs tick grid)");
            time(&label, 5, || {
                let r = simulate(
                    &s,
                    &SimOptions {
                        engine,
                        sample_s: None,
                        actuator_delay_ticks: 0,
                    },
                    &mut |_| {},
                )
                .expect("sim");
                assert!(r.summary.events.is_empty());
            });
        }
    }
}
