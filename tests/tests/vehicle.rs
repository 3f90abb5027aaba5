#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 9: the vehicle at speed over the modal guideway, in the graph. Checked against
//! independent references: the thesis's `coupled` model (n = 1, v = 0, one mode with the SDOF's
//! modal mass and stiffness), Frýba's closed-form series for a constant force crossing a
//! simply supported span, and an independent fine-step integration of a moving sprung mass;
//! and the co-simulation (real binaries) against the tick engine, bit for bit.

mod harness;
use emslev_cosim::codec::{encode_any, Encoding};
use emslev_cosim::log::Recording;
use emslev_cosim::msg::{names, PlantStateMsg, TrackWatchMsg, VehicleStateMsg};
use emslev_cosim::Scenario;
use harness::*;
use std::collections::BTreeMap;
use std::f64::consts::PI;

fn scenario(o: &[&str]) -> Scenario {
    let v: Vec<String> = o.iter().map(|s| s.to_string()).collect();
    Scenario::from_toml_str("", "vehicle test", &v).unwrap()
}

/// Every channel of every tick of the tick engine: (topic → messages).
fn run_engine(s: &Scenario) -> BTreeMap<String, Vec<emslev_cosim::msg::AnyMsg>> {
    let mut eng = emslev_cosim::models::engine(s, 0).unwrap();
    let topics: Vec<String> = eng
        .graph()
        .channels
        .iter()
        .map(|c| c.topic.clone())
        .collect();
    let mut out: BTreeMap<String, Vec<_>> = BTreeMap::new();
    while let Some(v) = eng.tick() {
        for (c, t) in topics.iter().enumerate() {
            for m in v.channel(c) {
                out.entry(t.clone()).or_default().push(*m);
            }
        }
    }
    out
}

fn series<M: emslev_cosim::msg::Message>(
    run: &BTreeMap<String, Vec<emslev_cosim::msg::AnyMsg>>,
    topic: &str,
) -> Vec<M> {
    run[topic].iter().map(|m| m.get::<M>().unwrap()).collect()
}

/// The thesis's one magnet standing on one mode whose modal mass and stiffness are the SDOF's
/// is today's `coupled` model: the same gap and current at every tick within the integrators'
/// tolerance (the coupled beam is RK4-stepped, the modal beam stepped exactly), for the thesis
/// defaults and for parameter sets the thesis never used. The deflections differ by the
/// beam's own weight, M_eq g / k_eq, which the SDOF includes and the guideway leaves out.
#[test]
fn one_magnet_on_one_mode_is_the_coupled_model() {
    let cases: &[&[&str]] = &[
        &[
            "initial.gap_m=0.0165",
            "controller.kp=40000",
            "controller.kd=56000",
        ],
        &[
            "initial.gap_m=0.014",
            "vehicle.mass_kg=9000",
            "track.mass_kg=3000",
            "track.stiffness_n_per_m=6e7",
            "track.damping_ratio=0.03",
            "controller.kp=30000",
            "controller.kd=40000",
            "controller.ki=2000",
            "magnet.turns=700",
        ],
    ];
    for case in cases {
        let mut common = vec!["sim.duration_s=0.4"];
        common.extend_from_slice(case);
        let mut c = common.clone();
        c.push("model.kind=coupled");
        let coupled = scenario(&c);
        let m = format!("guideway.mode_mass_kg={}", coupled.track.mass_kg);
        let k = format!(
            "guideway.mode_stiffness_n_m={}",
            coupled.track.stiffness_n_per_m
        );
        let z = format!("guideway.damping_ratio={}", coupled.track.damping_ratio);
        let mut g = common.clone();
        g.extend_from_slice(&[
            "model.kind=guideway",
            "vehicle.magnets_m=[0]",
            "guideway.modes=1",
            &m,
            &k,
            &z,
        ]);
        let guideway = scenario(&g);
        let a = run_engine(&coupled);
        let b = run_engine(&guideway);
        let sa: Vec<PlantStateMsg> = series(&a, names::STATE);
        let sb: Vec<PlantStateMsg> = series(&b, names::MAGNET1_STATE);
        assert_eq!(sa.len(), sb.len(), "{case:?}");
        let self_weight = coupled.track.mass_kg * 9.81 / coupled.track.stiffness_n_per_m;
        let (mut dg, mut di, mut dz, mut swing) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for (x, y) in sa.iter().zip(&sb) {
            dg = dg.max((x.gap_m - y.gap_m).abs());
            di = di.max((x.current_a - y.current_a).abs());
            dz = dz.max((x.position_m - self_weight - y.position_m).abs());
            swing = swing.max((x.gap_m - coupled.magnet.target_gap_m).abs());
        }
        assert!(swing > 5e-4, "{case:?}: the run must move ({swing})");
        assert!(
            dg < 1e-9 && dz < 1e-9 && di < 1e-6,
            "{case:?}: gap {dg}, z {dz}, current {di}"
        );
    }
}

/// Frýba's moving constant force on a simply supported span, undamped (L. Frýba, Vibration of
/// Solids and Structures under Moving Loads, 3rd ed., §1.3, eq. 1.30): at mid-span
/// w(L/2, t) = (2FL³/π⁴EI) Σ_n sin(nπ/2)/(n²(n² − α²)) [sin(nωt) − (α/n) sin(ω_n t)],
/// ω = πv/L, α = v/(2f₁L). Run as a scenario (the moving-force vehicle over the guideway
/// track block, the track's `/track/watch` at mid-span), for another beam than the thesis's.
#[test]
fn a_constant_force_crossing_a_span_follows_frybas_series() {
    let (l, ei, mp, mass) = (24.0f64, 4.0e10f64, 1500.0f64, 8000.0f64);
    let f = mass * 9.81;
    let w1 = (PI / l).powi(2) * (ei / mp).sqrt();
    let f1 = w1 / (2.0 * PI);
    for alpha in [0.1, 0.25, 0.5] {
        let v = alpha * 2.0 * f1 * l;
        let s = scenario(&[
            "model.kind=guideway",
            "vehicle.kind=moving-force",
            "vehicle.magnets_m=[0]",
            &format!("vehicle.mass_kg={mass}"),
            &format!("vehicle.speed_m_s={v}"),
            "vehicle.entry_m=0",
            &format!("guideway.span_m={l}"),
            &format!("guideway.bending_stiffness_n_m2={ei}"),
            &format!("guideway.mass_per_m_kg={mp}"),
            "guideway.modes=9",
            "guideway.damping_ratio=0",
            "sim.tick_s=1e-5",
            "sim.duration_s=10",
        ]);
        let run = run_engine(&s);
        let watch: Vec<TrackWatchMsg> = series(&run, names::TRACK_WATCH);
        let w_fryba = |t: f64| {
            let om = PI * v / l;
            (1..=99)
                .step_by(2)
                .map(|n| {
                    let n = n as f64;
                    let wn = n * n * w1;
                    (n * PI / 2.0).sin() / (n * n * (n * n - alpha * alpha))
                        * ((n * om * t).sin() - alpha / n * (wn * t).sin())
                })
                .sum::<f64>()
                * 2.0
                * f
                * l.powi(3)
                / (PI.powi(4) * ei)
        };
        let static_mid = f * l.powi(3) / (48.0 * ei);
        let (mut max_e, mut max_w) = (0.0f64, 0.0f64);
        for m in &watch {
            let t = m.header.time_ns as f64 * 1e-9;
            max_e = max_e.max((m.deflection_m - w_fryba(t)).abs());
            max_w = max_w.max(m.deflection_m);
        }
        let max_f = (0..watch.len())
            .map(|k| w_fryba(k as f64 * 1e-5))
            .fold(0.0, f64::max);
        assert!(
            max_e < 0.002 * static_mid,
            "α {alpha}: largest difference {max_e} of {static_mid}"
        );
        assert!(
            (max_w / max_f - 1.0).abs() < 0.002,
            "α {alpha}: {max_w} vs {max_f}"
        );
        // The run ends as the force leaves the span: L / v.
        let t_end = watch.last().unwrap().header.time_ns as f64 * 1e-9;
        assert!((t_end - l / v).abs() <= 1e-5, "{t_end} vs {}", l / v);
    }
}

/// A moving sprung mass (mass M on spring k and damper c, its contact point following the
/// beam) crossing a simply supported span, against an independent integration: the coupled
/// continuous equations (modes and the mass in one state, the contact force at the exact
/// moving position) stepped by RK4 at a tenth of the tick, with no zero-order hold. The
/// soft-suspension case approaches the moving force (Frýba's amplification at the same α).
#[test]
fn a_moving_sprung_mass_matches_an_independent_fine_integration() {
    let (l, ei, mp) = (25.0f64, 2.87e9f64, 2303.0f64);
    let (mass, k, c, v) = (5750.0f64, 1.595e6f64, 1.0e4f64, 27.78f64);
    let n_modes = 5;
    let s = scenario(&[
        "model.kind=guideway",
        "vehicle.kind=sprung-mass",
        "vehicle.magnets_m=[0]",
        &format!("vehicle.mass_kg={mass}"),
        &format!("vehicle.suspension_stiffness_n_m={k}"),
        &format!("vehicle.suspension_damping_n_s_m={c}"),
        &format!("vehicle.speed_m_s={v}"),
        "vehicle.entry_m=0",
        &format!("guideway.span_m={l}"),
        &format!("guideway.bending_stiffness_n_m2={ei}"),
        &format!("guideway.mass_per_m_kg={mp}"),
        &format!("guideway.modes={n_modes}"),
        "guideway.damping_ratio=0.02",
        "sim.tick_s=1e-4",
        "sim.duration_s=10",
    ]);
    let run = run_engine(&s);
    let watch: Vec<TrackWatchMsg> = series(&run, names::TRACK_WATCH);
    let body: Vec<VehicleStateMsg> = series(&run, names::VEHICLE_STATE);
    // Independent: y = [q_1..q_N, q̇_1..q̇_N, z, ż], z from the mass's static place.
    let g = 9.81;
    let mm = mp * l / 2.0;
    let om: Vec<f64> = (1..=n_modes)
        .map(|n| (n as f64 * PI / l).powi(2) * (ei / mp).sqrt())
        .collect();
    let rhs = |t: f64, y: &[f64], dy: &mut [f64]| {
        let x = v * t;
        let on = (0.0..=l).contains(&x);
        let (mut w, mut wd) = (0.0, 0.0);
        for n in 0..n_modes {
            let kn = (n + 1) as f64 * PI / l;
            if on {
                w += (kn * x).sin() * y[n];
                wd += (kn * x).sin() * y[n_modes + n] + v * kn * (kn * x).cos() * y[n];
            }
        }
        let z = y[2 * n_modes];
        let zd = y[2 * n_modes + 1];
        let force = mass * g + k * (z - w) + c * (zd - wd);
        for n in 0..n_modes {
            let kn = (n + 1) as f64 * PI / l;
            let p = if on { force * (kn * x).sin() / mm } else { 0.0 };
            dy[n] = y[n_modes + n];
            dy[n_modes + n] = p - 2.0 * 0.02 * om[n] * y[n_modes + n] - om[n] * om[n] * y[n];
        }
        dy[2 * n_modes] = zd;
        dy[2 * n_modes + 1] = g - force / mass;
    };
    let dim = 2 * n_modes + 2;
    let mut y = vec![0.0; dim];
    let h = 1e-5;
    let steps = (watch.len() - 1) * 10;
    let mut mid = vec![0.0; watch.len()];
    let mut zs = vec![0.0; watch.len()];
    let mid_of = |y: &[f64]| -> f64 {
        (0..n_modes)
            .map(|n| ((n + 1) as f64 * PI / 2.0).sin() * y[n])
            .sum()
    };
    let (mut k1, mut k2, mut k3, mut k4, mut tmp) = (
        vec![0.0; dim],
        vec![0.0; dim],
        vec![0.0; dim],
        vec![0.0; dim],
        vec![0.0; dim],
    );
    for i in 0..=steps {
        if i % 10 == 0 {
            mid[i / 10] = mid_of(&y);
            zs[i / 10] = y[2 * n_modes];
        }
        if i == steps {
            break;
        }
        let t = i as f64 * h;
        rhs(t, &y, &mut k1);
        for j in 0..dim {
            tmp[j] = y[j] + 0.5 * h * k1[j];
        }
        rhs(t + 0.5 * h, &tmp, &mut k2);
        for j in 0..dim {
            tmp[j] = y[j] + 0.5 * h * k2[j];
        }
        rhs(t + 0.5 * h, &tmp, &mut k3);
        for j in 0..dim {
            tmp[j] = y[j] + h * k3[j];
        }
        rhs(t + h, &tmp, &mut k4);
        for j in 0..dim {
            y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }
    let peak_ref = mid.iter().copied().fold(0.0, f64::max);
    let peak = watch.iter().map(|m| m.deflection_m).fold(0.0, f64::max);
    let z_ref = zs.iter().map(|z| z.abs()).fold(0.0, f64::max);
    let (mut dw, mut dz) = (0.0f64, 0.0f64);
    for i in 0..watch.len() {
        dw = dw.max((watch[i].deflection_m - mid[i]).abs());
        dz = dz.max((body[i].heave_m - zs[i]).abs());
    }
    // The held contact point moves v·h = 2.8 mm a tick: a first-order error, about 1 %.
    assert!(dw < 0.02 * peak_ref, "mid-span {dw} of {peak_ref}");
    assert!(dz < 0.02 * z_ref, "body {dz} of {z_ref}");
    assert!((peak / peak_ref - 1.0).abs() < 0.01, "{peak} vs {peak_ref}");
}

/// The 4-magnet vehicle at speed over two simply supported spans with a random irregularity,
/// as a co-simulation of 7 processes (track, plant, 4 controllers, recorder) over iceoryx2:
/// every recorded payload equals the tick engine's, bit for bit.
#[test]
fn the_four_magnet_cosimulation_is_the_tick_engine_bit_for_bit() {
    let dir = TempDir::new("vehicle-bits");
    let sc = dir.path("v.toml");
    std::fs::write(
        &sc,
        "[model]\nkind = \"guideway\"\n[vehicle]\nmass_kg = 61200\nmagnets_m = [-7.5, -2.5, 2.5, 7.5]\nspeed_m_s = 150\n[guideway]\nspans = 2\nmodes = 3\n[irregularity]\nkind = \"random\"\ncomponents = 50\n[controller]\nkp = 40000\nkd = 56000\n[latency]\nsensor_ticks = 2\n[[latency.link]]\nto = \"controller/3\"\ntopic = \"/magnet/3/sensor\"\ndelay_ticks = 7\n[sim]\nduration_s = 0.05\n",
    )
    .unwrap();
    let s = Scenario::load(Some(std::path::Path::new(&sc)), &[]).unwrap();
    let engine = run_engine(&s);
    assert!(engine.contains_key("/magnet/4/voltage") && engine.contains_key("/magnet/3/rail"));
    // The one delayed link acts on its magnet alone: controller 3 answers at tick k what
    // magnet 3 measured at k − 7; controller 2 what magnet 2 measured at k − 2.
    let g = emslev_cosim::graph::Graph::of(&s).unwrap();
    let delay = |b: &str, t: &str| {
        g.links()
            .find(|(x, p)| x.name == b && p.topic == t)
            .unwrap()
            .1
            .link
            .delay_ticks
    };
    assert_eq!(delay("controller/3", "/magnet/3/sensor"), 7);
    assert_eq!(delay("controller/2", "/magnet/2/sensor"), 2);
    let sensor3: Vec<emslev_cosim::msg::SensorMsg> = series(&engine, "/magnet/3/sensor");
    let volt3: Vec<emslev_cosim::msg::VoltageMsg> = series(&engine, "/magnet/3/voltage");
    for k in [100, 2000, 4000] {
        let e = sensor3[k - 7].gap_m - s.magnet.target_gap_m;
        assert!((volt3[k].error_m - e).abs() < 1e-15, "tick {k}");
    }
    // One process per controller (7 processes), then the four controllers in one (4).
    for (id, group, controllers) in [
        ("vehbits1", None, 4),
        ("vehbits2", Some("processes.groups=[[\"controller/*\"]]"), 1),
    ] {
        let out = dir.path(&format!("{id}.mcap"));
        let mut args = vec!["run", sc.as_str(), "--out", &out, "--run-id", id];
        if let Some(g) = group {
            args.extend(["--set", g]);
        }
        let r = emslev(&args);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(r.status.success(), "{err}");
        assert_eq!(
            err.matches("started controller-node").count(),
            controllers,
            "{err}"
        );
        let rec = Recording::read(std::path::Path::new(&out)).unwrap();
        assert_eq!(rec.channels.len(), engine.len());
        for (topic, msgs) in &engine {
            let ch = &rec.channels[topic];
            assert_eq!(ch.messages.len(), msgs.len(), "{id} {topic}");
            for (i, (m, (_, bytes))) in msgs.iter().zip(&ch.messages).enumerate() {
                let mut b = Vec::new();
                encode_any(Encoding::Cdr, m, &mut b);
                assert_eq!(&b, bytes, "{id} {topic} message {i}");
            }
        }
        assert!(leftovers(id).is_empty(), "{:?}", leftovers(id));
        // The record replays: every block re-driven bit for bit, the plot per magnet.
        for node in ["plant", "track", "controller/3"] {
            let d = emslev_json(&["replay", "drive", &out, "--node", node]);
            assert_eq!(d["identical"], true, "{id} {node}: {d}");
        }
        let png = dir.path(&format!("{id}.png"));
        let p = emslev(&["plot", &out, "--out", &png]);
        assert!(p.status.success(), "{}", String::from_utf8_lossy(&p.stderr));
        assert!(String::from_utf8_lossy(&p.stdout).contains("4 magnets"));
        assert!(std::fs::metadata(&png).unwrap().len() > 20_000);
    }
    // A group naming no block, or mixing types, is refused before anything starts.
    for (g, want) in [
        (
            "processes.groups=[[\"controller/9\"]]",
            "names `controller/9`",
        ),
        (
            "processes.groups=[[\"plant\", \"track\"]]",
            "blocks of one type",
        ),
    ] {
        let r = emslev(&["run", &sc, "--set", g, "--run-id", "vehbits3"]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{err}");
        assert!(err.contains(want), "{err}");
    }
}

/// Frýba's mid-span deflection of an undamped simply supported span under a constant force F
/// crossing at v (the series of the test above).
fn fryba_mid(f: f64, l: f64, ei: f64, mp: f64, v: f64, t: f64) -> f64 {
    let w1 = (PI / l).powi(2) * (ei / mp).sqrt();
    let alpha = v / (2.0 * (w1 / (2.0 * PI)) * l);
    let om = PI * v / l;
    (1..=99)
        .step_by(2)
        .map(|n| {
            let n = n as f64;
            (n * PI / 2.0).sin() / (n * n * (n * n - alpha * alpha))
                * ((n * om * t).sin() - alpha / n * (n * n * w1 * t).sin())
        })
        .sum::<f64>()
        * 2.0
        * f
        * l.powi(3)
        / (PI.powi(4) * ei)
}

/// The load's place held over a tick is a first-order error: halving the tick halves the
/// largest deviation from Frýba's series (α = 0.3, 12 modes, ticks 80, 40, 20 µs).
#[test]
fn the_held_load_place_converges_at_first_order_in_the_tick() {
    let (l, ei, mp, mass) = (30.0f64, 7.2516e10f64, 1941.72f64, 15300.0f64);
    let w1 = (PI / l).powi(2) * (ei / mp).sqrt();
    let v = 0.3 * 2.0 * (w1 / (2.0 * PI)) * l;
    let errs: Vec<f64> = [8e-5, 4e-5, 2e-5]
        .iter()
        .map(|&h| {
            let s = scenario(&[
                "model.kind=guideway",
                "vehicle.kind=moving-force",
                "vehicle.magnets_m=[0]",
                &format!("vehicle.mass_kg={mass}"),
                &format!("vehicle.speed_m_s={v}"),
                "vehicle.entry_m=0",
                &format!("guideway.bending_stiffness_n_m2={ei}"),
                &format!("guideway.mass_per_m_kg={mp}"),
                "guideway.modes=12",
                "guideway.damping_ratio=0",
                &format!("sim.tick_s={h}"),
                "sim.duration_s=10",
            ]);
            let run = run_engine(&s);
            let watch: Vec<TrackWatchMsg> = series(&run, names::TRACK_WATCH);
            watch
                .iter()
                .map(|m| {
                    let t = m.header.time_ns as f64 * 1e-9;
                    (m.deflection_m - fryba_mid(mass * 9.81, l, ei, mp, v, t)).abs()
                })
                .fold(0.0, f64::max)
        })
        .collect();
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        assert!((1.6..2.5).contains(&ratio), "{errs:?}");
    }
}

/// `emslev study speed`: one row per speed with every magnet, CSV columns per magnet, shards
/// that split the speeds, and the amplification of a moving force against Frýba's series
/// (its largest mid-span deflection while crossing over FL³/48EI).
#[test]
fn study_speed_reports_every_magnet_and_frybas_amplification() {
    let dir = TempDir::new("study-speed");
    let csv = dir.path("speed.csv");
    let png = dir.path("speed.png");
    let v = emslev_json(&[
        "study",
        "speed",
        "--set",
        "model.kind=guideway",
        "--set",
        "vehicle.mass_kg=61200",
        "--set",
        "vehicle.magnets_m=[-7.5, -2.5, 2.5, 7.5]",
        "--set",
        "guideway.spans=3",
        "--set",
        "guideway.modes=3",
        "--set",
        "controller.kp=40000",
        "--set",
        "controller.kd=56000",
        "--set",
        "sim.duration_s=1",
        "--speed",
        "0:400:3",
        "--csv",
        &csv,
        "--png",
        &png,
    ]);
    let pts = v["points"].as_array().unwrap();
    assert_eq!(pts.len(), 3);
    for p in pts {
        assert_eq!(p["max_gap_deviation_m"].as_array().unwrap().len(), 4);
        assert_eq!(p["peak_current_a"].as_array().unwrap().len(), 4);
        assert!(p["event"].is_null(), "{p}");
    }
    // Standing on span 1, the vehicle never loads the watched middle span.
    assert!(pts[0]["amplification"].is_null());
    let daf = pts[2]["amplification"].as_f64().unwrap();
    assert!(daf > 1.0 && daf < 2.0, "{daf}");
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text
        .lines()
        .next()
        .unwrap()
        .contains("max_gap_deviation_4_m,peak_current_4_a"));
    assert_eq!(text.lines().count(), 4);
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
    let shard = emslev_json(&[
        "study",
        "speed",
        "--set",
        "model.kind=guideway",
        "--set",
        "sim.duration_s=0.05",
        "--speed",
        "10:30:3",
        "--shard",
        "1/2",
    ]);
    let sp = shard["points"].as_array().unwrap();
    assert_eq!(sp.len(), 1);
    assert!((sp[0]["speed_kmh"].as_f64().unwrap() - 20.0).abs() < 1e-9);
    // A moving force over one undamped span, α = 0.4: Frýba's amplification.
    let (l, ei, mp, mass) = (30.0f64, 7.2516e10f64, 1941.72f64, 20000.0f64);
    let w1 = (PI / l).powi(2) * (ei / mp).sqrt();
    let speed = 0.4 * 2.0 * (w1 / (2.0 * PI)) * l;
    let f = mass * 9.81;
    let t_cross = l / speed;
    let fryba = (0..=20_000)
        .map(|i| fryba_mid(f, l, ei, mp, speed, t_cross * i as f64 / 20_000.0))
        .fold(0.0, f64::max)
        / (f * l.powi(3) / (48.0 * ei));
    let kmh = format!("{0}:{0}:1", speed * 3.6);
    let v = emslev_json(&[
        "study",
        "speed",
        "--set",
        "model.kind=guideway",
        "--set",
        "vehicle.kind=moving-force",
        "--set",
        "vehicle.magnets_m=[0]",
        "--set",
        &format!("vehicle.mass_kg={mass}"),
        "--set",
        "guideway.modes=15",
        "--set",
        "guideway.damping_ratio=0",
        "--set",
        "sim.duration_s=5",
        "--speed",
        &kmh,
    ]);
    let got = v["points"][0]["amplification"].as_f64().unwrap();
    assert!((got / fryba - 1.0).abs() < 3e-3, "{got} vs Frýba {fryba}");
    // A scenario of another model is refused by name.
    let r = emslev(&["study", "speed", "--speed", "0:10:2"]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("model.kind"));
}

/// `analyze standing`: one magnet standing on one mode with the SDOF's modal mass and
/// stiffness has the coupled model's stable K_p interval (`analyze stability`, found by
/// D-decomposition — an independent method) by sweeping and bisecting the spectral abscissa,
/// for the thesis values and for another parameter set.
#[test]
fn the_standing_vehicles_stable_interval_is_the_coupled_models() {
    for extra in [
        vec!["controller.kd=28000"],
        vec![
            "controller.kd=20000",
            "vehicle.mass_kg=9000",
            "track.mass_kg=3000",
            "track.stiffness_n_per_m=6e7",
            "track.damping_ratio=0.03",
        ],
    ] {
        let mut c = vec!["analyze", "stability", "--set", "model.kind=coupled"];
        for e in &extra {
            c.extend(["--set", e]);
        }
        let want = emslev_json(&c);
        let s = scenario(&[&["model.kind=coupled"][..], &extra[..]].concat());
        let mm = format!("guideway.mode_mass_kg={}", s.track.mass_kg);
        let kk = format!("guideway.mode_stiffness_n_m={}", s.track.stiffness_n_per_m);
        let zz = format!("guideway.damping_ratio={}", s.track.damping_ratio);
        let (lo, hi) = (
            want["kp_min"].as_f64().unwrap(),
            want["kp_max"].as_f64().unwrap(),
        );
        let grid = format!("controller.kp={}:{}:17", 0.5 * lo, 1.5 * hi);
        let mut g = vec![
            "analyze",
            "standing",
            "--set",
            "model.kind=guideway",
            "--set",
            "guideway.modes=1",
            "--set",
            "vehicle.magnets_m=[0]",
            "--set",
            &mm,
            "--set",
            &kk,
            "--set",
            &zz,
            "--gain",
            &grid,
        ];
        for e in &extra {
            g.extend(["--set", e]);
        }
        let got = emslev_json(&g);
        let iv = got["stable_intervals"].as_array().unwrap();
        assert_eq!(iv.len(), 1, "{got}");
        let (a, b) = (
            iv[0]["from"].as_f64().unwrap(),
            iv[0]["to"].as_f64().unwrap(),
        );
        assert!(
            (a / lo - 1.0).abs() < 1e-5 && (b / hi - 1.0).abs() < 1e-5,
            "{a}..{b} vs {lo}..{hi}"
        );
    }
}

/// The 4-magnet vehicle standing on a continuous beam: the K_d boundary of the linear
/// analysis separates runs of the nonlinear co-simulation semantics (tick engine) whose gap
/// oscillation decays from runs where it grows.
#[test]
fn the_standing_vehicles_boundary_separates_decaying_and_growing_runs() {
    let base = [
        "model.kind=guideway",
        "vehicle.mass_kg=61200",
        "vehicle.magnets_m=[-7.5, -2.5, 2.5, 7.5]",
        "vehicle.entry_m=30",
        "guideway.layout=continuous",
        "guideway.spans=2",
        "guideway.modes=3",
        "controller.kp=40000",
    ];
    let mut args = vec![
        "analyze",
        "standing",
        "--gain",
        "controller.kd=10000:90000:9",
    ];
    for b in &base {
        args.extend(["--set", b]);
    }
    let v = emslev_json(&args);
    let kd = v["stable_intervals"][0]["from"].as_f64().unwrap();
    assert!(v["stable_intervals"][0]["to"].is_null(), "{v}");
    let swing = |kd_run: f64| -> (f64, f64) {
        let k = format!("controller.kd={kd_run}");
        let mut o: Vec<&str> = base.to_vec();
        o.extend([k.as_str(), "initial.gap_m=0.0152", "sim.duration_s=6"]);
        let run = run_engine(&scenario(&o));
        let st: Vec<PlantStateMsg> = series(&run, names::MAGNET1_STATE);
        let n = st.len();
        let amp = |r: std::ops::Range<usize>| {
            let (lo, hi) = st[r]
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), m| {
                    (l.min(m.gap_m), h.max(m.gap_m))
                });
            hi - lo
        };
        (amp(n / 6..2 * n / 6), amp(5 * n / 6..n))
    };
    let (early, late) = swing(1.3 * kd);
    assert!(late < 0.5 * early, "K_d {}: {early} → {late}", 1.3 * kd);
    let (early, late) = swing(0.7 * kd);
    assert!(late > 2.0 * early, "K_d {}: {early} → {late}", 0.7 * kd);
}
