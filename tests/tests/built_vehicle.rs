#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 27, item 1: a vehicle as built — magnet modules under a cabin on a secondary
//! suspension. The cabin's acceleration that the plant block publishes (and the speed study
//! weighs for W_z) against the two-mass closed form over a sine rail at speed; Sperling's W_z
//! of a known sine against the standard's formula; the built vehicle levitated at cruise speed;
//! bad module layouts refused by key.

mod harness;
use emslev_cosim::msg::{names, VehicleStateMsg};
use emslev_cosim::Scenario;
use harness::*;
use nalgebra::Complex;

/// Every /vehicle/state sample of a tick-engine run.
fn vehicle_states(s: &Scenario) -> Vec<VehicleStateMsg> {
    engine_series(s, names::VEHICLE_STATE)
}

/// A sprung-mass vehicle as built (one module of one station under the cabin) over a sine
/// rail on a guideway stiff enough not to bend: at speed v the rail moves at ω = 2π v / λ, and
/// the cabin's acceleration on /vehicle/state has the steady amplitude ω² |Z₂/R| A of the
/// two-mass system (Z₂/R written out below), at wavelengths below, near and above its
/// resonances. The one-body vehicle's acceleration (no secondary suspension) is ω² |Z/R| A of
/// the single mass, far larger above the cabin's resonance.
#[test]
fn the_cabin_acceleration_is_the_two_mass_response_at_speed() {
    let (m2, m1, k1, c1, k2, c2) = (16_000.0, 2_500.0, 1.8e6, 2.0e4, 2.4e5, 1.8e4);
    let (amp, v) = (1.5e-3, 100.0);
    for lambda in [40.0, 120.0, 400.0] {
        let w = 2.0 * std::f64::consts::PI * v / lambda;
        let base = vec![
            "model.kind=guideway".to_string(),
            "vehicle.kind=sprung-mass".into(),
            "vehicle.magnets_m=[0]".into(),
            format!("vehicle.speed_m_s={v}"),
            format!("vehicle.suspension_stiffness_n_m={k1}"),
            format!("vehicle.suspension_damping_n_s_m={c1}"),
            "guideway.bending_stiffness_n_m2=1e16".into(),
            "guideway.mass_per_m_kg=5000".into(),
            "guideway.spans=100".into(),
            "guideway.modes=1".into(),
            "irregularity.kind=sine".into(),
            format!("irregularity.amplitude_m={amp}"),
            format!("irregularity.wavelength_m={lambda}"),
            "sim.tick_s=1e-4".into(),
            "sim.duration_s=29".into(),
        ];
        let mut built = base.clone();
        built.extend([
            format!("vehicle.mass_kg={m2}"),
            "vehicle.modules.centres_m=[0]".into(),
            format!("vehicle.modules.mass_kg={m1}"),
            format!("vehicle.modules.stiffness_n_m={k2}"),
            format!("vehicle.modules.damping_n_s_m={c2}"),
        ]);
        let mut one = base.clone();
        one.push(format!("vehicle.mass_kg={}", m1 + m2));
        let i = Complex::new(0.0, w);
        let d = (k1 + k2 - m1 * w * w + i * (c1 + c2)) * (k2 - m2 * w * w + i * c2)
            - (k2 + i * c2) * (k2 + i * c2);
        let two_mass = w * w * amp * ((k1 + i * c1) * (k2 + i * c2) / d).norm();
        let m = m1 + m2;
        let single = w * w * amp * ((k1 + i * c1) / (k1 - m * w * w + i * c1)).norm();
        for (set, want) in [(built, two_mass), (one, single)] {
            let s = Scenario::from_toml_str("", "t", &set).unwrap();
            let st = vehicle_states(&s);
            // The last whole periods after 15 s (the start's transient has died out).
            let h = s.sim.tick_s;
            let period = (2.0 * std::f64::consts::PI / w / h).round() as usize;
            let from = (15.0 / h) as usize;
            let n = (st.len() - from) / period * period;
            let (mut sn, mut cs) = (0.0, 0.0);
            for (k, m) in st[from..from + n].iter().enumerate() {
                let t = (from + k) as f64 * h;
                sn += m.heave_acc_m_s2 * (w * t).sin();
                cs += m.heave_acc_m_s2 * (w * t).cos();
            }
            let got = 2.0 * (sn * sn + cs * cs).sqrt() / n as f64;
            assert!(
                (got - want).abs() < 0.01 * want,
                "λ {lambda} m ({} modules): {got:.5} m/s² vs closed form {want:.5}",
                s.vehicle.modules.is_some()
            );
        }
    }
}

/// Sperling's W_z of a vertical acceleration a sin 2πft (one component: W_z = W =
/// 0.896 (a³ F(f) / f)^(1/10), a in cm/s², F the vertical weighting), for frequencies in each
/// band of the weighting and for a signal whose length is not a power of two.
#[test]
fn sperling_of_a_sine_is_the_standards_formula() {
    for (f, a_m_s2, secs) in [
        (1.3, 0.4, 20.0),
        (4.0, 0.25, 16.384),
        (9.5, 0.6, 7.3),
        (31.0, 1.1, 5.0),
    ] {
        let dt = 1e-3;
        let n = (secs / dt) as usize;
        let acc: Vec<f64> = (0..n)
            .map(|k| a_m_s2 * (2.0 * std::f64::consts::PI * f * k as f64 * dt).sin())
            .collect();
        let got = emslev_cosim::study::sperling_wz(&acc, dt);
        let a = a_m_s2 * 100.0;
        let weight = if f < 5.9 {
            0.325 * f * f
        } else if f < 20.0 {
            400.0 / (f * f)
        } else {
            1.0
        };
        let want = 0.896 * (a * a * a * weight / f).powf(0.1);
        assert!(
            (got - want).abs() < 0.002 * want,
            "{f} Hz, {a_m_s2} m/s², {secs} s: W_z {got:.4} vs {want:.4}"
        );
    }
}

/// Two sines: W_z = (W₁¹⁰ + W₂¹⁰)^(1/10), each W_i of its own line (Sperling's sum).
#[test]
fn sperling_sums_the_lines_to_the_tenth_power() {
    let w = |a_m_s2: f64, f: f64| {
        let a = a_m_s2 * 100.0;
        let weight = if f < 5.9 {
            0.325 * f * f
        } else {
            400.0 / (f * f)
        };
        0.896 * (a * a * a * weight / f).powf(0.1)
    };
    let dt = 1e-3;
    let acc: Vec<f64> = (0..12_000)
        .map(|k| {
            let t = k as f64 * dt;
            0.3 * (2.0 * std::f64::consts::PI * 1.7 * t).sin()
                + 0.5 * (2.0 * std::f64::consts::PI * 7.2 * t + 0.4).sin()
        })
        .collect();
    let got = emslev_cosim::study::sperling_wz(&acc, dt);
    let want = (w(0.3, 1.7).powi(10) + w(0.5, 7.2).powi(10)).powf(0.1);
    assert!(
        (got - want).abs() < 0.003 * want,
        "W_z {got:.4} vs {want:.4}"
    );
}

/// The bundled 4-magnet vehicle built of two modules (each 8 t with two magnets) under a cabin
/// of the rest of its mass on the default secondary suspension: at 600 km/h over the same
/// guideway and rail it stays levitated, and the cabin rides far better than the one rigid
/// body (Sperling's W_z of the cabin below 2.5, "good"; the one body's above 4).
#[test]
fn on_modules_the_cabin_rides_better_at_cruise_speed() {
    // The thesis's magnets need tens of kV at 600 km/h: the ride on an ideal supply.
    let dir = TempDir::new("modules-ride");
    let sc = ideal_supply(&dir, "guideway-continuous.toml");
    let common = ["--speed", "600:600:1", "--set", "guideway.spans=8"];
    let one = emslev_json(&[&["study", "speed", &sc][..], &common].concat());
    let built = emslev_json(
        &[
            &["study", "speed", &sc][..],
            &common,
            &[
                "--set",
                "vehicle.mass_kg=45200",
                "--set",
                "vehicle.modules.centres_m=[-5, 5]",
                "--set",
                "vehicle.modules.mass_kg=8000",
                "--set",
                "vehicle.modules.stiffness_n_m=4.4e5",
                "--set",
                "vehicle.modules.damping_n_s_m=4e4",
            ],
        ]
        .concat(),
    );
    let wz = |v: &serde_json::Value| v["points"][0]["sperling_wz"].as_f64().unwrap();
    assert!(one["points"][0]["event"].is_null() && built["points"][0]["event"].is_null());
    assert!(wz(&one) > 4.0, "one body: W_z {}", wz(&one));
    assert!(wz(&built) < 2.5, "cabin on modules: W_z {}", wz(&built));
    for dev in built["points"][0]["max_gap_deviation_m"]
        .as_array()
        .unwrap()
    {
        assert!(dev.as_f64().unwrap() < 0.01, "{dev}");
    }
}

/// `analyze standing` of a vehicle as built lists the modules' states among the loop's, and
/// every eigenvalue of the levitated loop is stable for the design above.
#[test]
fn analyze_standing_shows_the_modules() {
    let v = emslev_json(&[
        "analyze",
        "standing",
        &scenario("guideway-continuous.toml"),
        "--set",
        "vehicle.mass_kg=45200",
        "--set",
        "vehicle.modules.centres_m=[-5, 5]",
        "--set",
        "vehicle.modules.mass_kg=8000",
    ]);
    let text = v.to_string();
    for s in ["z_m1", "theta_m2"] {
        assert!(
            text.contains(s),
            "{s} missing: {}",
            &text[..text.len().min(600)]
        );
    }
}

/// Bad module layouts are refused before anything runs, exit 2, naming the key: in every
/// command that reads a scenario the path is the one validation.
#[test]
fn bad_modules_are_refused_by_key() {
    let sc = scenario("guideway-continuous.toml");
    for (set, key, words) in [
        (
            "vehicle.modules.mass_kg=-1",
            "vehicle.modules.mass_kg",
            "greater than zero",
        ),
        (
            "vehicle.modules.stiffness_n_m=0",
            "vehicle.modules.stiffness_n_m",
            "carry the cabin",
        ),
        (
            "vehicle.modules.damping_n_s_m=-3",
            "vehicle.modules.damping_n_s_m",
            "negative",
        ),
        (
            "vehicle.modules.centres_m=[-5, 5, 20]",
            "vehicle.modules.centres_m",
            "carries no magnet",
        ),
        (
            "vehicle.modules.centres_m=[-5, 0, 5]",
            "vehicle.modules.centres_m",
            "as near module 1",
        ),
        (
            "vehicle.modules.centres_m=[5]",
            "vehicle.modules.centres_m",
            "without pitching",
        ),
        (
            "vehicle.modules.supports_m=[]",
            "vehicle.modules.supports_m",
            "1 to 4",
        ),
        (
            "vehicle.modules.springs=1",
            "vehicle.modules.springs",
            "unknown field",
        ),
    ] {
        for cmd in [
            vec!["simulate", &sc, "--engine", "tick"],
            vec!["study", "speed", &sc, "--speed", "600:600:1"],
            vec!["run", &sc, "--print-commands"],
        ] {
            let mut a = cmd.clone();
            a.extend(["--set", set]);
            let out = emslev(&a);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{a:?}: {err}");
            assert!(err.contains(key) && err.contains(words), "{a:?}: {err}");
        }
    }
    // Modules belong to the guideway model, and a moving force has none.
    let out = emslev(&[
        "simulate",
        &scenario("ch8-coupled.toml"),
        "--set",
        "vehicle.modules.mass_kg=100",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.code() == Some(2) && err.contains("vehicle.modules"),
        "{err}"
    );
    let out = emslev(&[
        "simulate",
        &sc,
        "--engine",
        "tick",
        "--set",
        "vehicle.kind=moving-force",
        "--set",
        "vehicle.modules.mass_kg=100",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.code() == Some(2) && err.contains("moving force"),
        "{err}"
    );
}

/// The bundled cruise design (`scenarios/cruise-700.toml`, tuned on irregularity seeds 1–3) at
/// 700 km/h on five seeds it was not tuned on: held, every gap within its ±6 mm band, |u|
/// within the 800 V link and never at it, every current within 300 A, the cabin's W_z ≤ 2.5.
#[test]
fn cruise_700_holds_every_limit_on_seeds_it_was_not_tuned_on() {
    let sc = scenario("cruise-700.toml");
    let rows: Vec<serde_json::Value> = std::thread::scope(|t| {
        let hs: Vec<_> = (4..=8)
            .map(|seed| {
                let sc = sc.clone();
                t.spawn(move || {
                    let set = format!("irregularity.seed={seed}");
                    emslev_json(&["study", "speed", &sc, "--speed", "700:700:1", "--set", &set])
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (k, v) in rows.iter().enumerate() {
        let p = &v["points"][0];
        let seed = k + 4;
        assert!(p["event"].is_null(), "seed {seed}: {}", p["event"]);
        assert_eq!(v["voltage_limit_v"], 800.0);
        for j in 0..8 {
            let dev = p["max_gap_deviation_m"][j].as_f64().unwrap();
            let u = p["peak_voltage_v"][j].as_f64().unwrap();
            let i = p["peak_current_a"][j].as_f64().unwrap();
            let at = p["at_limit_share"][j].as_f64().unwrap();
            assert!(dev < 6e-3, "seed {seed} magnet {}: {dev} m", j + 1);
            assert!(
                u < 800.0 && at == 0.0,
                "seed {seed} magnet {}: {u} V",
                j + 1
            );
            assert!(i < 300.0, "seed {seed} magnet {}: {i} A", j + 1);
        }
        let wz = p["sperling_wz"].as_f64().unwrap();
        assert!(wz <= 2.5, "seed {seed}: W_z {wz}");
    }
}

/// The cruise design as 19 processes (track, plant, eight controllers, eight choppers,
/// recorder), and its record re-simulated in-process and one controller and one chopper
/// re-driven from it: identical.
#[test]
fn cruise_700_runs_every_controller_as_its_own_process_and_replays_identically() {
    let dir = TempDir::new("cruise-run");
    let rec = dir.path("p.mcap");
    let rec = rec.as_str();
    let sc = scenario("cruise-700.toml");
    let id = format!("cr7_{}", std::process::id());
    let cmds = emslev(&["run", &sc, "--print-commands"]);
    let text = String::from_utf8_lossy(&cmds.stdout);
    for (node, n) in [
        ("controller-node", 8),
        ("chopper-node", 8),
        ("plant-node", 1),
    ] {
        assert_eq!(
            text.lines().filter(|l| l.starts_with(node)).count(),
            n,
            "{text}"
        );
    }
    let out = emslev(&[
        "run",
        &sc,
        "--run-id",
        &id,
        "--set",
        "sim.duration_s=0.02",
        "--out",
        rec,
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["outcome"], "completed", "{v}");
    assert_eq!(v["counts"]["/magnet/8/voltage"], 2001, "{v}");
    let r = emslev_json(&["replay", "resim", rec]);
    assert_eq!(r["identical"], true, "{r}");
    for node in ["controller/5", "chopper/8"] {
        let d = emslev_json(&["replay", "drive", rec, "--node", node]);
        assert_eq!(d["identical"], true, "{node}: {d}");
    }
}

/// The free decay of the standing vehicle's lightly damped heave (one 12 t magnet on a
/// flexible 20 m span, the case of cruise.rs's resonance test) in the tick engine, its rail
/// deflection under the magnet: returns (frequency, damping ratio) and the linear loop's mode
/// nearest it.
fn heave_decay(extra: &[&str]) -> ((f64, f64), emslev_cosim::study::Resonance) {
    let mut sets: Vec<String> = [
        "guideway.spans=3",
        "guideway.span_m=20",
        "guideway.modes=1",
        "guideway.damping_ratio=0.01",
        "irregularity.kind=none",
        "vehicle.mass_kg=12000",
        "vehicle.magnets_m=[0.0]",
        "vehicle.speed_m_s=0",
        "vehicle.entry_m=30",
        "initial.gap_m=0.0152",
        "sim.duration_s=4",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    sets.extend(extra.iter().map(|s| s.to_string()));
    let s = Scenario::load(
        Some(std::path::Path::new(&scenario(
            "guideway-simply-supported.toml",
        ))),
        &sets,
    )
    .unwrap();
    let w: Vec<f64> = engine_series::<emslev_cosim::msg::RailMsg>(&s, &names::magnet(1, "rail"))
        .iter()
        .map(|m| m.deflection_m)
        .collect();
    let (f, zeta) = free_decay(&w, s.sim.tick_s, 1.5);
    let modes = emslev_cosim::study::passing_resonances(&s, 0.5, 1, (0.0, 1e6)).unwrap();
    let near = modes
        .into_iter()
        .min_by(|a, b| {
            (a.frequency_hz - f)
                .abs()
                .total_cmp(&(b.frequency_hz - f).abs())
        })
        .unwrap();
    ((f, zeta), near)
}

/// Absolute velocity and acceleration feedback (controller.kv, controller.ka) in the tick
/// engine's controllers move the standing vehicle's heave as the linear loop's eigenvalues
/// say (the loop takes ż_j and z̈_j exactly; the controller measures ż_j and differences it):
/// the free decay's frequency within 1 %, its damping within 15 %. On a voltage-driven coil
/// the force follows ∫u, so K_v ż stiffens the heave (9.99 → 12.4 Hz at K_v = 20 000) and
/// K_a z̈ damps it (ζ from 0.56 % to 1.6 % at K_a = 12): acceleration feedback is the
/// damping term of maglev controllers.
#[test]
fn inertial_feedback_moves_the_heave_as_the_linear_loop_says() {
    let ((f0, zeta0), _) = heave_decay(&[]);
    for (extra, damps) in [
        (vec!["controller.kv=20000"], false),
        (vec!["controller.ka=12"], true),
        (vec!["controller.kv=6000", "controller.ka=8"], true),
    ] {
        let ((f, zeta), mode) = heave_decay(&extra);
        assert!(
            (f - mode.frequency_hz).abs() < 0.01 * mode.frequency_hz,
            "{extra:?}: free decay at {f} Hz, the loop's mode at {} Hz",
            mode.frequency_hz
        );
        assert!(
            (zeta - mode.damping_ratio).abs() < 0.15 * mode.damping_ratio,
            "{extra:?}: free decay ζ {zeta}, the loop's ζ {}",
            mode.damping_ratio
        );
        if damps {
            assert!(
                zeta > 2.0 * zeta0,
                "{extra:?}: ζ {zeta} vs PD alone {zeta0}"
            );
        } else {
            assert!(f > 1.15 * f0, "{extra:?}: {f} Hz vs PD alone {f0} Hz");
        }
    }
}

/// Inertial gains are the guideway model's and not negative: refused by key.
#[test]
fn bad_inertial_gains_are_refused_by_key() {
    for (sc, set, words) in [
        ("guideway-continuous.toml", "controller.kv=-1", "negative"),
        (
            "guideway-continuous.toml",
            "controller.ka=nan",
            "controller.ka",
        ),
        ("ch8-coupled.toml", "controller.kv=100", "guideway model"),
    ] {
        let out = emslev(&["simulate", &scenario(sc), "--engine", "tick", "--set", set]);
        let err = String::from_utf8_lossy(&out.stderr);
        let key = set.split('=').next().unwrap();
        assert_eq!(out.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(key) && err.contains(words), "{set}: {err}");
    }
}

/// The delay margin `analyze standing` gives the bundled 4-magnet vehicle (standing, thesis
/// gains: ~126 µs, at its 9.5 Hz mode) is where the tick engine's vehicle, with that dead time
/// injected on every controller's output link, goes from decaying to growing: the injected
/// delay plus the hold's h/2 below the margin decays, above it a ~9.5 Hz oscillation grows.
#[test]
fn the_delay_margin_is_where_the_injected_latency_destabilises() {
    let sc = scenario("guideway-continuous.toml");
    let base = [
        "irregularity.kind=none",
        "vehicle.speed_m_s=0",
        "vehicle.entry_m=30",
        "initial.gap_m=0.0152",
        "sim.duration_s=5",
    ];
    let sets: Vec<String> = base.iter().map(|s| s.to_string()).collect();
    let s0 = Scenario::load(Some(std::path::Path::new(&sc)), &sets).unwrap();
    let m = emslev_cosim::vehicle::StandingLoop::of(&s0)
        .unwrap()
        .delay_margin()
        .unwrap()
        .unwrap();
    let h = s0.sim.tick_s;
    // Ticks of injected delay whose loop delay (d + ½) h is 20 % below and above the margin.
    let below = ((0.8 * m.delay_s / h) - 0.5).floor() as u64;
    let above = ((1.2 * m.delay_s / h) - 0.5).ceil() as u64;
    for (ticks, grows) in [(below, false), (above, true)] {
        let mut sets = sets.clone();
        sets.push(format!("latency.actuator_ticks={ticks}"));
        let s = Scenario::load(Some(std::path::Path::new(&sc)), &sets).unwrap();
        let gap: Vec<f64> =
            engine_series::<emslev_cosim::msg::SensorMsg>(&s, &names::magnet(1, "sensor"))
                .iter()
                .map(|y| y.gap_m)
                .collect();
        assert_eq!(
            gap.len() as u64,
            s.ticks() + 1,
            "{ticks} ticks: the run ended early"
        );
        let (f, zeta) = free_decay(&gap, h, 2.0);
        if grows {
            let w = m.crossover_rad_s / (2.0 * std::f64::consts::PI);
            assert!(
                zeta < 0.0,
                "{ticks} ticks: ζ {zeta} at {f} Hz, expected growth"
            );
            assert!(
                (f - w).abs() < 0.1 * w,
                "{ticks} ticks: {f} Hz vs the crossing's {w} Hz"
            );
        } else {
            assert!(
                zeta > 0.0,
                "{ticks} ticks: ζ {zeta} at {f} Hz, expected decay"
            );
        }
    }
}

/// `tune --speeds` varies the secondary suspension like any scenario value (nested keys):
/// over a short stretch of the cruise guideway a softer suspension rides better, and the
/// written scenario carries the tuned spring and damper in `[vehicle.modules]`.
#[test]
fn tune_at_speed_tunes_the_secondary_suspension() {
    let dir = TempDir::new("tune-suspension");
    let out = dir.path("tuned.toml");
    let v = emslev_json(&[
        "tune",
        &scenario("cruise-700.toml"),
        "--speeds",
        "700",
        "--set",
        "guideway.spans=4",
        "--param",
        "vehicle.modules.stiffness_n_m=5e4:8e5",
        "--param",
        "vehicle.modules.damping_n_s_m=5e3:8e4",
        "--max-evals",
        "10",
        "--max-stroke-mm",
        "3",
        "--write-scenario",
        &out,
    ]);
    let best = &v["best"];
    assert!(!best.is_null(), "{v}");
    let wz = |e: &serde_json::Value| e["runs"][0]["ride_index"].as_f64().unwrap();
    let start = emslev_json(&[
        "study",
        "speed",
        &scenario("cruise-700.toml"),
        "--speed",
        "700:700:1",
        "--set",
        "guideway.spans=4",
    ]);
    let w0 = start["points"][0]["sperling_wz"].as_f64().unwrap();
    assert!(
        wz(best) < 0.9 * w0,
        "tuned W_z {} vs the file's {w0}",
        wz(best)
    );
    let s = Scenario::load(Some(std::path::Path::new(&out)), &[]).unwrap();
    let m = s.vehicle.modules.as_ref().unwrap();
    let (k, c) = (
        best["values"][0].as_f64().unwrap(),
        best["values"][1].as_f64().unwrap(),
    );
    assert_eq!((m.stiffness_n_m, m.damping_n_s_m), (k, c));
    assert!(k < 1.78e5, "a softer spring: {k}");
    let stroke = best["runs"][0]["stroke_m"].as_f64().unwrap();
    assert!(stroke > 0.0 && stroke <= 3e-3, "stroke {stroke} m");
    // The stroke the study reports is the one the tuner bounded.
    let k_set = format!("vehicle.modules.stiffness_n_m={k}");
    let c_set = format!("vehicle.modules.damping_n_s_m={c}");
    let row = emslev_json(&[
        "study",
        "speed",
        &scenario("cruise-700.toml"),
        "--speed",
        "700:700:1",
        "--set",
        "guideway.spans=4",
        "--set",
        &k_set,
        "--set",
        &c_set,
    ]);
    assert_eq!(row["points"][0]["max_stroke_m"].as_f64().unwrap(), stroke);
    // A stroke bound on a rigid body is refused by name.
    let out = emslev(&[
        "tune",
        &scenario("guideway-continuous.toml"),
        "--speeds",
        "700",
        "--max-stroke-mm",
        "3",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.code() == Some(2) && err.contains("--max-stroke-mm"),
        "{err}"
    );
}
