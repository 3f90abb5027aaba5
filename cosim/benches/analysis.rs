//! Bench binary: wall time of the analysis and the monolithic engines.
//! `cargo bench -p emslev-cosim --bench analysis` — numbers go to BENCHMARKS.md.
#![allow(clippy::disallowed_macros, clippy::disallowed_methods)] // a benchmark reads the wall clock by definition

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
    // Issue 10: periodic orbits, delay spectra, tuning.
    let ch8 = scenario(&[
        "model.kind=coupled",
        "model.force_switch=true",
        "controller.kp=40000",
        "controller.kd=80000",
    ]);
    let m8 = Model::from_scenario(&ch8);
    let hp = emslev_cosim::analysis::hopf_points(&Linear::of(&m8), 80000.0, 0.0)
        .expect("hopf")
        .into_iter()
        .last()
        .expect("a Hopf point");
    time(
        "cycles: coupled K_d 80 000 branch, 200 orbits by shooting",
        3,
        || {
            use emslev_cosim::cycles::*;
            let (f, nf) = ModelFlow::kp_line(&m8, 80000.0, hp.kp).expect("l1");
            let b = continue_from_hopf(
                &f,
                nf,
                &ContinueOptions {
                    p_range: [100000.0, 200000.0],
                    observe_range: [0.0003, 0.045],
                    max_points: 200,
                    first_r: 1e-3,
                    shoot: ShootOptions::default(),
                },
                &mut |_| {},
            );
            assert!(b.orbits.len() > 100);
        },
    );
    let rigid = scenario(&[]);
    let lr = Linear::of(&Model::from_scenario(&rigid));
    time(
        "delay spectrum: rigid loop, 61 delays, 40 Chebyshev nodes",
        5,
        || {
            use emslev_cosim::delay::*;
            let d = DelayedLoop::new(
                &lr,
                emslev_cosim::analysis::Gains {
                    kp: 20000.0,
                    kd: 28000.0,
                    ki: 0.0,
                },
                Placement::Output,
            )
            .expect("loop");
            for k in 0..61 {
                let r = d.rightmost_roots(k as f64 * 1e-5, 40, 4);
                assert!(!r.is_empty());
            }
        },
    );
    time(
        "tune: rigid thesis gains, settling, 2 starts x 50 evaluations",
        3,
        || {
            use emslev_cosim::tune::*;
            let spec = TuneSpec {
                objective: Objective::Settling,
                min_delay_margin_s: Some(150e-6),
                min_boundary_distance: 0.05,
                voltage_limit_v: None,
                disturbances: vec![(1e-4, 0.0), (-1e-4, 0.0), (1e-3, 0.0), (-3e-4, 0.0)],
                max_evals: 50,
                starts: 2,
            };
            let r = tune(&rigid, &spec, &|_| {});
            assert!(r.best.is_some());
        },
    );
}
