//! Bench binary: the floors the co-simulation is measured against, side by side in one run
//! (issue 26), on `scenarios/ch8-coupled.toml`:
//!
//! - **physics floor**: the coupled model's physics as one hand-written loop over the same model
//!   functions the blocks call (the track's SDOF beam, the plant's RK4, the PD law), no graph
//!   and no messages — checked bit for bit against the tick engine's last sample;
//! - the **tick engine** (`simulate --engine tick`, what every study runs on);
//! - the **guideway floor**: `scenarios/guideway-simply-supported.toml` (4 magnets, at 500 km/h,
//!   20 modal spans, a random rail, an ideal supply) as one loop over the vehicle, track and controller model
//!   functions, beside its tick engine, checked equal at the end;
//! - the **in-process run** (every block a thread, with the recorder: `run --transport inproc`);
//! - the **4-process run** (track, plant, controller and recorder over iceoryx2: `emslev run`), and
//!   the same three node processes without a recorder;
//! - **transport floor**: three processes passing one sample per tick around a ring over iceoryx2
//!   in the run's order (track → plant → controller → plant → track), the nodes' wait strategy,
//!   no physics and no recorder.
//!
//! `cargo build --release --workspace && cargo bench -p emslev --bench floor [-- ROUNDS] [engines]`
//! (ROUNDS alternations, default 3; each figure is the best of them; `engines`: only the
//! physics floor and the tick engine; `guideway`: the guideway model's floor and its tick
//! engine; `floor` or `engine`: that loop alone, for a profiler).
#![allow(
    clippy::disallowed_macros,
    clippy::disallowed_methods,
    clippy::unwrap_used
)] // a benchmark reads the wall clock and prints

use emslev_cosim::control::{ControllerStep, Measurement};
use emslev_cosim::model::{PlantStep, TrackStep};
use emslev_cosim::msg::{names, DeflectionMsg, ForceMsg, Header, SensorMsg, Topic, VoltageMsg};
use emslev_cosim::transport::iox::{remove_run_files, Iceoryx2};
use emslev_cosim::transport::{
    await_subscribers, recv_tick, Publish, StopFlag, Transport, WaitStrategy,
};
use emslev_cosim::Scenario;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

const SCENARIO: &str = include_str!("../../scenarios/ch8-coupled.toml");

fn scenario(seconds: f64) -> (Scenario, Vec<String>) {
    let sets = vec![format!("sim.duration_s={seconds}")];
    (
        Scenario::from_toml_str(SCENARIO, "ch8-coupled", &sets).unwrap(),
        sets,
    )
}

fn bins() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(|d| d.parent()).unwrap().to_path_buf();
    assert!(
        dir.join("emslev").exists(),
        "build first: cargo build --release --workspace"
    );
    dir
}

/// The coupled model's tick, written out: the track's w_k, ẇ_k; the plant's y_k and F_k from
/// its state at t_k and w_k; the PD law's u_k from y_k; then the plant's RK4 over the tick
/// holding u_k and w_k, and the beam's holding F_k. Returns (ticks per second, last y, last u).
fn physics_floor(s: &Scenario) -> (f64, [f64; 6]) {
    let mut plant = PlantStep::from_scenario(s);
    let mut track = TrackStep::from_scenario(s);
    let mut ctl = ControllerStep::from_scenario(s);
    let (h, n) = (s.sim.tick_s, s.ticks());
    let start = Instant::now();
    let mut last = [0.0; 6];
    for k in 0..=n {
        let (w, wd) = track.output();
        let y = plant.output(w, wd);
        let u = ctl.step(
            k,
            &Measurement {
                gap_m: y.gap_m,
                gap_rate_m_s: y.gap_rate_m_s,
                position_m: y.position_m,
                velocity_m_s: y.velocity_m_s,
            },
        );
        if k == n {
            last = [
                y.position_m,
                y.velocity_m_s,
                y.current_a,
                y.gap_m,
                y.force_n,
                u.voltage_v,
            ];
            break;
        }
        plant.advance(u.voltage_v, w, wd, h);
        track.advance(y.force_n, h);
    }
    ((n + 1) as f64 / start.elapsed().as_secs_f64(), last)
}

/// The tick engine on the same scenario; its last /plant/state sample.
fn tick_engine(s: &Scenario) -> (f64, [f64; 6]) {
    let mut eng = emslev_cosim::models::engine(s, 0).unwrap();
    let state = eng
        .graph()
        .channels
        .iter()
        .position(|c| c.topic == names::STATE)
        .unwrap();
    let start = Instant::now();
    let mut last = [0.0; 6];
    let mut ticks = 0u64;
    while let Some(v) = eng.tick() {
        ticks += 1;
        if v.last {
            if let Some(emslev_cosim::msg::AnyMsg::PlantStateMsg(p)) = v.first(state) {
                last = [
                    p.position_m,
                    p.velocity_m_s,
                    p.current_a,
                    p.gap_m,
                    p.force_n,
                    p.voltage_v,
                ];
            }
        }
    }
    (ticks as f64 / start.elapsed().as_secs_f64(), last)
}

const GUIDEWAY: &str = include_str!("../../scenarios/guideway-simply-supported.toml");

/// The 4-magnet guideway scenario at 500 km/h over 20 simply supported spans on an ideal supply
/// (the file's 3 kV chopper and 100 km/h left out: the floor has no chopper, and the figures of
/// BENCHMARKS.md are of this load), `seconds` long.
fn guideway_scenario(seconds: f64) -> Scenario {
    Scenario::from_toml_str(
        GUIDEWAY,
        "guideway-simply-supported",
        &[
            format!("sim.duration_s={seconds}"),
            "vehicle.speed_m_s=138.9".to_string(),
        ],
    )
    .map(|mut s| {
        s.actuator = Default::default();
        s
    })
    .unwrap()
}

/// The guideway model's tick, written out over the model functions its blocks call: the track
/// gives the rail under each magnet (deflection, irregularity along the magnet's path, their
/// rate) and the watched mid-span; the vehicle each magnet's gap and force from its state and
/// that rail; each magnet's PD law its voltage; then the vehicle's step holding voltages and
/// rail, and the track's holding forces at the magnets' places. Returns (ticks/s, magnet 1's
/// and the body's last values).
fn guideway_floor(s: &Scenario) -> (f64, [f64; 6]) {
    use emslev_cosim::control::ControllerStep;
    use emslev_cosim::irregularity::PathSampler;
    use emslev_cosim::vehicle::{GuidewayTrack, RailSample, Vehicle, VehicleStep};
    let v = Vehicle::of(s);
    let n = v.magnets();
    let profile = s.irregularity.profile(s.guideway.span_m);
    let mut track = GuidewayTrack::from_scenario(s);
    let start: Vec<f64> = (0..n)
        .map(|j| {
            let x = v.x(j, 0.0);
            track.deflection(0, x).0 + profile.at(x)
        })
        .collect();
    let mut track = GuidewayTrack::from_scenario(s);
    let mut plant = VehicleStep::from_scenario(s, &start);
    let mut paths: Vec<PathSampler> = (0..n)
        .map(|j| PathSampler::new(&profile, v.x(j, 0.0), v.speed_m_s, s.sim.tick_s))
        .collect();
    let mut ctl: Vec<ControllerStep> = (0..n)
        .map(|j| {
            let mut c = ControllerStep::from_scenario(s);
            c.pid.u0 = v.magnet_params(&s.params(), j).eq_voltage_v();
            c.signal.target_position_m = s.magnet.target_gap_m;
            c
        })
        .collect();
    let spans = s.guideway.spans;
    let watched = (s.guideway.watch_span.unwrap_or(spans.div_ceil(2).max(1)) as f64 - 0.5)
        * s.guideway.span_m;
    let (h, last_tick, tick_ns) = (s.sim.tick_s, s.ticks(), s.tick_ns());
    let mut rail = vec![RailSample::default(); n];
    let mut places = vec![0.0; n];
    let mut forces = vec![0.0; n];
    let mut u = vec![0.0; n];
    let mut loads = Vec::with_capacity(n);
    let mut last = [0.0; 6];
    let mut watch = 0.0;
    let start = Instant::now();
    for k in 0..=last_tick {
        let t = (k * tick_ns) as f64 * 1e-9;
        for j in 0..n {
            let x = v.x(j, t);
            places[j] = x;
            let (w, wt, wx) = track.deflection(k, x);
            let (p, dp) = paths[j].at(k);
            rail[j] = RailSample {
                position_m: w + p,
                rate_m_s: wt + v.speed_m_s * (wx + dp),
            };
        }
        watch += track.deflection(k, watched).0;
        let mut m1 = None;
        for j in 0..n {
            let y = plant.magnet(j, &rail[j]);
            forces[j] = y.force_n;
            u[j] = ctl[j]
                .step(
                    k,
                    &Measurement {
                        gap_m: y.gap_m,
                        gap_rate_m_s: y.gap_rate_m_s,
                        position_m: y.position_m,
                        velocity_m_s: y.velocity_m_s,
                    },
                )
                .voltage_v;
            if j == 0 {
                m1 = Some(y);
            }
        }
        let acc = plant.accelerations(&forces);
        if k == last_tick {
            let y = m1.unwrap_or_default();
            last = [y.gap_m, y.current_a, y.force_n, u[0], plant.state[0], acc.0];
            break;
        }
        plant.advance(&u, &rail, h);
        loads.clear();
        loads.extend(places.iter().zip(&forces).map(|(x, f)| (*x, *f)));
        track.advance(k, &loads);
    }
    std::hint::black_box(watch);
    ((last_tick + 1) as f64 / start.elapsed().as_secs_f64(), last)
}

/// The tick engine on the guideway scenario: magnet 1's and the body's last values.
fn guideway_engine(s: &Scenario) -> (f64, [f64; 6]) {
    use emslev_cosim::msg::AnyMsg;
    let mut eng = emslev_cosim::models::engine(s, 0).unwrap();
    let ch = |t: &str| {
        eng.graph()
            .channels
            .iter()
            .position(|c| c.topic == t)
            .unwrap()
    };
    let (state, body) = (ch(&names::magnet(1, "state")), ch(names::VEHICLE_STATE));
    let start = Instant::now();
    let mut last = [0.0; 6];
    let mut ticks = 0u64;
    while let Some(v) = eng.tick() {
        ticks += 1;
        if v.last {
            if let (Some(AnyMsg::PlantStateMsg(p)), Some(AnyMsg::VehicleStateMsg(b))) =
                (v.first(state), v.first(body))
            {
                last = [
                    p.gap_m,
                    p.current_a,
                    p.force_n,
                    p.voltage_v,
                    b.heave_m,
                    b.heave_acc_m_s2,
                ];
            }
        }
    }
    (ticks as f64 / start.elapsed().as_secs_f64(), last)
}

/// `emslev run` over the scenario (`--transport inproc` or the four processes): its rate.
fn run(sets: &[String], inproc: bool) -> f64 {
    let dir = std::env::temp_dir();
    let out = dir.join(format!("floor-{}-{inproc}.mcap", std::process::id()));
    let sc = dir.join(format!("floor-{}.toml", std::process::id()));
    std::fs::write(&sc, SCENARIO).unwrap();
    let mut c = Command::new(bins().join("emslev"));
    c.arg("run").arg(&sc).arg("--out").arg(&out).arg("--json");
    for x in sets {
        c.args(["--set", x]);
    }
    if inproc {
        c.args(["--transport", "inproc"]);
    }
    let o = c.output().unwrap();
    let _ = std::fs::remove_file(&out);
    let _ = std::fs::remove_file(&sc);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|_| panic!("emslev run: {}", String::from_utf8_lossy(&o.stderr)));
    assert_eq!(v["outcome"], "completed", "{v}");
    v["ticks_per_s"].as_f64().unwrap()
}

/// The three node processes started by hand without a recorder (`--no-recorder`): the rate.
fn nodes_without_recorder(s: &Scenario, sets: &[String]) -> f64 {
    let sc = std::env::temp_dir().join(format!("floor-n-{}.toml", std::process::id()));
    std::fs::write(&sc, SCENARIO).unwrap();
    let id = format!("floorn{}", std::process::id());
    let start = Instant::now();
    let kids: Vec<_> = ["track-node", "controller-node", "plant-node"]
        .iter()
        .map(|n| {
            let mut c = Command::new(bins().join(n));
            c.args(["--run-id", &id, "--no-recorder", "--scenario"])
                .arg(&sc);
            for x in sets {
                c.args(["--set", x]);
            }
            c.stderr(std::process::Stdio::null()).spawn().unwrap()
        })
        .collect();
    for mut k in kids {
        assert!(k.wait().unwrap().success());
    }
    let wall = start.elapsed().as_secs_f64();
    let _ = std::fs::remove_file(&sc);
    remove_run_files(&id).unwrap();
    (s.ticks() + 1) as f64 / wall
}

/// A ring node: in the run's order, per tick, what the node of that name receives and sends
/// (the same topics and message types), no physics.
fn ring_node(id: &str, who: &str, ticks: u64) {
    let wait = WaitStrategy::default();
    let t = Iceoryx2::new(id, who, StopFlag::new(), wait).unwrap();
    let stop = t.stop().clone();
    let to = Duration::from_secs(30);
    let h = |k: u64| Header::new(k, k * 10_000, k + 1 == ticks);
    match who {
        "track" => {
            let mut d = t
                .publisher(&Topic::<DeflectionMsg>::new(names::DEFLECTION))
                .unwrap();
            let mut f = t.subscriber(&Topic::<ForceMsg>::new(names::FORCE)).unwrap();
            await_subscribers(&d, 1, &stop, to).unwrap();
            for k in 0..ticks {
                d.send(&DeflectionMsg {
                    header: h(k),
                    ..Default::default()
                })
                .unwrap();
                recv_tick(&mut f, wait, &stop, to, k).unwrap();
            }
        }
        "plant" => {
            let mut d = t
                .subscriber(&Topic::<DeflectionMsg>::new(names::DEFLECTION))
                .unwrap();
            let mut y = t
                .publisher(&Topic::<SensorMsg>::new(names::SENSOR))
                .unwrap();
            let mut f = t.publisher(&Topic::<ForceMsg>::new(names::FORCE)).unwrap();
            let mut u = t
                .subscriber(&Topic::<VoltageMsg>::new(names::VOLTAGE))
                .unwrap();
            await_subscribers(&y, 1, &stop, to).unwrap();
            await_subscribers(&f, 1, &stop, to).unwrap();
            for k in 0..ticks {
                recv_tick(&mut d, wait, &stop, to, k).unwrap();
                y.send(&SensorMsg {
                    header: h(k),
                    ..Default::default()
                })
                .unwrap();
                f.send(&ForceMsg {
                    header: h(k),
                    ..Default::default()
                })
                .unwrap();
                recv_tick(&mut u, wait, &stop, to, k).unwrap();
            }
        }
        _ => {
            let mut y = t
                .subscriber(&Topic::<SensorMsg>::new(names::SENSOR))
                .unwrap();
            let mut u = t
                .publisher(&Topic::<VoltageMsg>::new(names::VOLTAGE))
                .unwrap();
            await_subscribers(&u, 1, &stop, to).unwrap();
            for k in 0..ticks {
                recv_tick(&mut y, wait, &stop, to, k).unwrap();
                u.send(&VoltageMsg {
                    header: h(k),
                    ..Default::default()
                })
                .unwrap();
            }
        }
    }
    // Stay until the others have taken the last samples.
    std::thread::sleep(Duration::from_millis(300));
}

/// The transport floor: the ring of three processes, the rate.
fn transport_floor(ticks: u64) -> f64 {
    let id = format!("floorr{}", std::process::id());
    let start = Instant::now();
    let kids: Vec<_> = ["track", "controller", "plant"]
        .iter()
        .map(|w| {
            Command::new(std::env::current_exe().unwrap())
                .args(["ring", &id, w, &ticks.to_string()])
                .spawn()
                .unwrap()
        })
        .collect();
    for mut k in kids {
        assert!(k.wait().unwrap().success());
    }
    // The 300 ms each node lingers are not the ring's.
    let wall = start.elapsed().as_secs_f64() - 0.3;
    remove_run_files(&id).unwrap();
    ticks as f64 / wall
}

/// A floor and its tick engine, one after the other on the same scenario: their rates
/// (ticks/s), after checking that both end on the same sample bit for bit.
type Loop = fn(&Scenario) -> (f64, [f64; 6]);
fn pair(s: &Scenario, (floor, engine): (Loop, Loop)) -> (f64, f64) {
    let (f, a) = floor(s);
    let (e, b) = engine(s);
    assert_eq!(
        a, b,
        "the floor and the tick engine end on different samples"
    );
    (f, e)
}

/// The coupled model's pair.
const COUPLED: (Loop, Loop) = (physics_floor, tick_engine);
/// The guideway model's pair.
const GUIDEWAY_PAIR: (Loop, Loop) = (guideway_floor, guideway_engine);

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() >= 5 && args[1] == "ring" {
        ring_node(&args[2], &args[3], args[4].parse().unwrap());
        return;
    }
    emslev_cosim::transport::iox::quiet_logs();
    let rounds: usize = args
        .iter()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(3);
    // 6 M ticks for the one-thread engines (the measure), 2 M for the processes.
    let (long, _) = scenario(60.0);
    // One loop alone, for a profiler: `-- N floor` or `-- N engine`.
    for (name, f) in [
        ("floor", physics_floor as fn(&Scenario) -> (f64, [f64; 6])),
        ("engine", tick_engine),
    ] {
        if args.iter().any(|a| a == name) {
            for r in 0..rounds {
                eprintln!("round {}: {name} {:.1} ns/tick", r + 1, 1e9 / f(&long).0);
            }
            return;
        }
    }
    if args.iter().any(|a| a == "guideway") {
        // The guideway model's floor and its tick engine (4 magnets, 1 s = 100 k ticks).
        let g = guideway_scenario(1.0);
        for r in 0..rounds {
            let (floor, engine) = pair(&g, GUIDEWAY_PAIR);
            eprintln!(
                "round {}: guideway floor {:.1} ns/tick, tick engine {:.1} ns/tick: {:.2}× the floor's time",
                r + 1,
                1e9 / floor,
                1e9 / engine,
                floor / engine
            );
        }
        return;
    }
    if args.iter().any(|a| a == "engines") {
        // Only the two one-thread loops, side by side (for work on the engine).
        for r in 0..rounds {
            let (floor, engine) = pair(&long, COUPLED);
            eprintln!(
                "round {}: floor {:.1} ns/tick, tick engine {:.1} ns/tick: {:.2}× the floor's time",
                r + 1,
                1e9 / floor,
                1e9 / engine,
                floor / engine
            );
        }
        return;
    }
    let (short, sets) = scenario(20.0);
    let guideway = guideway_scenario(1.0);
    let mut best = [0.0f64; 8];
    for r in 0..rounds {
        let (floor, engine) = pair(&long, COUPLED);
        let (gfloor, gengine) = pair(&guideway, GUIDEWAY_PAIR);
        let inproc = run(&sets, true);
        let procs = run(&sets, false);
        let bare = nodes_without_recorder(&short, &sets);
        let ring = transport_floor(short.ticks() + 1);
        let this = [floor, engine, inproc, procs, bare, ring, gfloor, gengine];
        for (b, x) in best.iter_mut().zip(this) {
            *b = b.max(x);
        }
        eprintln!(
            "round {}: floor {floor:.0}, tick engine {engine:.0}, in-process {inproc:.0}, 4 processes {procs:.0}, 3 without recorder {bare:.0}, ring {ring:.0} ticks/s",
            r + 1
        );
    }
    let [floor, engine, inproc, procs, bare, ring, gfloor, gengine] = best;
    println!("## Floors, scenarios/ch8-coupled.toml (best of {rounds} alternations)");
    println!("| what | ticks/s | ns/tick | ratio |");
    println!("|---|---|---|---|");
    let row = |what: &str, r: f64, ratio: String| {
        println!("| {what} | {r:.0} | {:.1} | {ratio} |", 1e9 / r);
    };
    row("physics floor (one loop, 6 M ticks)", floor, "1".into());
    row(
        "tick engine (6 M ticks)",
        engine,
        format!("floor/engine = {:.2}× the floor's time", floor / engine),
    );
    row(
        "guideway floor (4 magnets, one loop, 100 k ticks)",
        gfloor,
        "1 (guideway)".into(),
    );
    row(
        "guideway tick engine (100 k ticks)",
        gengine,
        format!("{:.2}× the guideway floor's time", gfloor / gengine),
    );
    row(
        "in-process run, with recorder (2 M ticks)",
        inproc,
        format!("{:.2}× the floor's time", floor / inproc),
    );
    row(
        "transport floor: 3-process ring (2 M ticks)",
        ring,
        "1 (transport)".into(),
    );
    row(
        "3 node processes, no recorder",
        bare,
        format!("{:.2}× the ring's rate", bare / ring),
    );
    row(
        "4 processes with the recorder (emslev run)",
        procs,
        format!("{:.2}× the rate without recorder", procs / bare),
    );
}
