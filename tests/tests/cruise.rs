#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 27: what the speed study reports at cruise speed. Its peaks are of the motion before
//! a physical event, recomputed here from the tick engine's own samples; the voltage columns
//! against the supply limit; and the resonances it names against the free decay of the
//! standing vehicle simulated in the tick engine (time domain, not the eigenvalue solver).

mod harness;
use emslev_cosim::msg::{names, EventMsg, PlantStateMsg, Stamped};
use emslev_cosim::Scenario;
use harness::*;

fn scenario_file(file: &str, o: &[&str]) -> Scenario {
    let v: Vec<String> = o.iter().map(|s| s.to_string()).collect();
    Scenario::load(Some(std::path::Path::new(&harness::scenario(file))), &v).unwrap()
}

/// The same, on an ideal supply (its `[actuator]` left out).
fn ideal_supply_file(file: &str, o: &[&str]) -> Scenario {
    let mut s = scenario_file(file, o);
    s.actuator = Default::default();
    s
}

/// Per magnet, every state sample of the run, and the tick of the first physical event.
fn states_and_event(s: &Scenario) -> (Vec<Vec<PlantStateMsg>>, Option<u64>) {
    let mut eng = emslev_cosim::models::engine(s, 0).unwrap();
    let g = eng.graph().clone();
    let n = s.vehicle.magnets_m.len();
    let ch: Vec<usize> = (1..=n)
        .map(|j| g.channel(&names::magnet(j, "state")).unwrap())
        .collect();
    let ev = g.channel(names::EVENTS).unwrap();
    let mut out = vec![Vec::new(); n];
    let mut event = None;
    while let Some(v) = eng.tick() {
        for (j, &c) in ch.iter().enumerate() {
            out[j].push(v.first(c).unwrap().get::<PlantStateMsg>().unwrap());
        }
        for e in v.channel(ev) {
            let m = e.get::<EventMsg>().unwrap();
            if emslev_cosim::sim::event_kind(m.kind).is_some() && event.is_none() {
                event = Some(e.header().tick);
            }
        }
        if v.last {
            break;
        }
    }
    (out, event)
}

/// At 700 km/h with the force switch the bundled vehicle strikes the rail: the study names the
/// contact, and its peaks are the motion's while every gap was still within δ₀/2 … 2δ₀ — the
/// last tick in that band found here from the tick engine's own samples. What follows is the
/// event's approach: on the 3 kV chopper, which cannot turn the current down, the bare 1/δ² law
/// (no iron saturation) pulls the magnet in at kilo-g (its report took those samples, and
/// before them the blown-up step of the contact itself: 10¹³ mm and 10¹³ A).
#[test]
fn the_peaks_stop_where_the_vehicle_was_last_held() {
    for file_or_ideal in ["file", "ideal"] {
        let o = ["model.force_switch=true", "vehicle.speed_m_s=194.44"];
        let s = if file_or_ideal == "file" {
            scenario_file("guideway-continuous.toml", &o)
        } else {
            ideal_supply_file("guideway-continuous.toml", &o)
        };
        let row = emslev_cosim::study::speed_point(&s, 194.44).unwrap();
        let (ev_name, ev_t) = row.event.clone().expect("the vehicle strikes the rail");
        assert_eq!(ev_name, "RailContact", "{file_or_ideal}");
        let (states, tick) = states_and_event(&s);
        let tick = tick.unwrap() as usize;
        assert!(
            (ev_t - tick as f64 * s.sim.tick_s).abs() < 1e-9,
            "{ev_t} vs tick {tick}"
        );
        let target = s.magnet.target_gap_m;
        let held = |k: usize| {
            states
                .iter()
                .all(|st| (0.5 * target..=2.0 * target).contains(&st[k].gap_m))
        };
        let last = (0..tick).rev().find(|&k| held(k)).unwrap();
        assert!(
            last + 1 < tick,
            "{file_or_ideal}: the approach is not one tick"
        );
        let out_t = states[0][last + 1].header.time_ns as f64 * 1e-9;
        assert_eq!(row.out_of_band_s, Some(out_t), "{file_or_ideal}");
        for (j, st) in states.iter().enumerate() {
            let before = &st[..=last];
            let peak_i = before.iter().map(|m| m.current_a).fold(0.0, f64::max);
            let dev = before
                .iter()
                .map(|m| (m.gap_m - target).abs())
                .fold(0.0, f64::max);
            let peak_u = before.iter().map(|m| m.voltage_v.abs()).fold(0.0, f64::max);
            assert_eq!(row.peak_current_a[j], peak_i, "magnet {}", j + 1);
            assert_eq!(row.max_gap_deviation_m[j], dev, "magnet {}", j + 1);
            assert_eq!(row.peak_voltage_v[j], peak_u, "magnet {}", j + 1);
            // Physical numbers: a gap within the band, a current of tens of amperes.
            assert!(
                dev <= target && peak_i < 200.0,
                "{file_or_ideal}, magnet {}: {dev} m, {peak_i} A",
                j + 1
            );
        }
        assert!(
            row.acc_peak_m_s2.is_finite() && row.acc_peak_m_s2 < 100.0,
            "{file_or_ideal}: {}",
            row.acc_peak_m_s2
        );
    }
}

/// The bundled thesis-magnet guideways carry a 3 kV chopper and the force switch, and say so;
/// at each file's own speed the thesis's gains hold the vehicle within the supply, and at
/// 300 km/h they strike the rail: the row names the contact, its peak |u| is the supply itself
/// and the voltage stood at it a share of the time. The text says the supply.
#[test]
fn the_bundled_guideways_carry_a_real_supply_and_show_where_it_binds() {
    for file in ["guideway-continuous.toml", "guideway-simply-supported.toml"] {
        let text = std::fs::read_to_string(harness::scenario(file)).unwrap();
        assert!(
            text.contains("DC link"),
            "{file} says nothing of its supply"
        );
        let s = scenario_file(file, &[]);
        assert!(s.model.force_switch, "{file}");
        let u_s = s.actuator.supply_v.expect("a supply limit");
        assert!((1000.0..=3300.0).contains(&u_s), "{file}: {u_s} V");
        let own = s.vehicle.speed_m_s * 3.6;
        let faster = 300.0;
        let speeds = format!("{own}:{faster}:2");
        let study = [
            "study",
            "speed",
            &harness::scenario(file),
            "--speed",
            &speeds,
            "--set",
            "guideway.spans=6",
        ];
        let out = emslev(&study);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            String::from_utf8_lossy(&out.stdout).contains(&format!("supply: |u| ≤ {u_s} V")),
            "{file}"
        );
        let v = emslev_json(&study);
        let (held, lost) = (&v["points"][0], &v["points"][1]);
        assert!(held["event"].is_null(), "{file} at {own} km/h: {held}");
        let share = |p: &serde_json::Value| {
            p["at_limit_share"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .fold(0.0, f64::max)
        };
        assert!(share(held) < 0.5, "{file}: {held}");
        for dev in held["max_gap_deviation_m"].as_array().unwrap() {
            assert!(dev.as_f64().unwrap() < 0.005, "{file}: {held}");
        }
        assert_eq!(
            lost["event"][0], "RailContact",
            "{file} at {faster} km/h: {lost}"
        );
        assert!(share(lost) > 0.05, "{file}: {lost}");
        let peak_u = lost["peak_voltage_v"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .fold(0.0, f64::max);
        assert_eq!(peak_u, u_s, "{file}");
        // `--set actuator.ideal=true` is the file without its [actuator] table, bit for bit.
        let dir = TempDir::new("ideal-supply");
        let row = |sc: &str, extra: &[&str]| {
            let mut a = vec!["study", "speed", sc, "--speed", "300:300:1"];
            a.extend_from_slice(&["--set", "guideway.spans=6"]);
            a.extend_from_slice(extra);
            emslev_json(&a)["points"][0].clone()
        };
        let ideal = row(&harness::scenario(file), &["--set", "actuator.ideal=true"]);
        assert_eq!(
            ideal,
            row(&harness::ideal_supply(&dir, file), &[]),
            "{file}"
        );
        // … which holds where the 3 kV supply could not, on more than it.
        assert!(ideal["event"].is_null(), "{file}: {ideal}");
        assert!(share(&ideal) == 0.0, "{file}: {ideal}");
    }
    let out = emslev(&[
        "simulate",
        &harness::scenario("guideway-continuous.toml"),
        "--set",
        "actuator.ideal=yes",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("actuator.ideal"));
}

/// With a supply limit the study reports the peak |u| (the limit itself when it is reached)
/// and the share of ticks the voltage stood at it, counted here from the samples.
#[test]
fn the_voltage_columns_count_the_ticks_at_the_supply_limit() {
    // A short track, a 2-magnet vehicle the thesis never had at 500 km/h, the controller's own
    // bound of 1.6 u₀ as the only supply limit (the file's 3 kV chopper left out).
    let mut s = ideal_supply_file(
        "guideway-simply-supported.toml",
        &[
            "vehicle.speed_m_s=138.9",
            "guideway.spans=4",
            "vehicle.mass_kg=30000",
            "vehicle.magnets_m=[-3.0, 3.0]",
            "controller.kp=30000",
            "controller.kd=30000",
            "sim.duration_s=0.5",
        ],
    );
    // u₀ of a magnet carrying its share (half) of the vehicle.
    let v = emslev_cosim::vehicle::Vehicle::of(&s);
    let limit = 1.6 * v.magnet_params(&s.params(), 0).eq_voltage_v();
    s.controller.voltage_limit_v = Some(limit);
    s.validate().unwrap();
    let speed = s.vehicle.speed_m_s;
    let row = emslev_cosim::study::speed_point(&s, speed).unwrap();
    let (states, tick) = states_and_event(&s);
    // With an event, the shares are of the motion while every gap was in δ₀/2 … 2δ₀.
    let target = s.magnet.target_gap_m;
    let end = tick.map_or(states[0].len(), |t| {
        1 + (0..t as usize)
            .rev()
            .find(|&k| {
                states
                    .iter()
                    .all(|st| (0.5 * target..=2.0 * target).contains(&st[k].gap_m))
            })
            .unwrap()
    });
    for (j, st) in states.iter().enumerate() {
        let at = st[..end]
            .iter()
            .filter(|m| m.voltage_v.abs() >= limit)
            .count();
        assert!(st[..end].iter().all(|m| m.voltage_v.abs() <= limit));
        assert_eq!(
            row.at_limit_share[j],
            at as f64 / end as f64,
            "magnet {}",
            j + 1
        );
        assert!(
            at > 0,
            "magnet {}: the irregularity drives the supply to its limit",
            j + 1
        );
        assert_eq!(row.peak_voltage_v[j], limit);
    }
    // Without a limit nothing is at it.
    s.controller.voltage_limit_v = None;
    let free = emslev_cosim::study::speed_point(&s, speed).unwrap();
    assert!(free.at_limit_share.iter().all(|&x| x == 0.0));
    assert!(free.peak_voltage_v.iter().all(|&u| u > limit));
}

/// The resonance `study speed` names: a lightly damped mode of the standing loop, whose
/// frequency and damping the free decay of the standing vehicle in the tick engine shows
/// (zero crossings and the envelope's slope of the rail deflection under a magnet, once the
/// controller's fast modes have died out), met by v/L at f·L.
#[test]
fn the_named_resonance_is_the_standing_vehicles_free_decay() {
    // One mode per beam, one magnet of 12 t (the thesis never had either) on 20 m simple
    // spans: the heave on the PD is lightly damped (ζ ≈ 0.6 %), the beam mode (25 Hz) decays
    // 4× faster, the current's mode at tens of 1/s.
    let s = scenario_file(
        "guideway-simply-supported.toml",
        &[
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
        ],
    );
    let res = emslev_cosim::study::passing_resonances(&s, 0.05, 2, (0.0, 1e4)).unwrap();
    assert!(!res.is_empty(), "no lightly damped mode");
    let first = res.iter().find(|r| r.harmonic == 1).unwrap();
    assert!(
        (first.speed_kmh - first.frequency_hz * 20.0 * 3.6).abs() < 1e-9,
        "{first:?}"
    );
    let second = res
        .iter()
        .find(|r| r.harmonic == 2 && r.frequency_hz == first.frequency_hz)
        .unwrap();
    assert!((second.speed_kmh - first.speed_kmh / 2.0).abs() < 1e-9);
    // The free decay: the rail under the magnet, from 1.5 s on (the beam mode is down to
    // 10 % of the heave by then), about its mean.
    let w: Vec<f64> = engine_series::<emslev_cosim::msg::RailMsg>(&s, &names::magnet(1, "rail"))
        .iter()
        .map(|m| m.deflection_m)
        .collect();
    let (f, zeta) = free_decay(&w, s.sim.tick_s, 1.5);
    assert!(
        (f - first.frequency_hz).abs() < 0.01 * first.frequency_hz,
        "free decay at {f} Hz, the named mode at {} Hz",
        first.frequency_hz
    );
    assert!(
        (zeta - first.damping_ratio).abs() < 0.15 * first.damping_ratio,
        "free decay ζ {zeta}, the named mode ζ {}",
        first.damping_ratio
    );
}

/// The text names the resonance near the speeds it runs, and the supply.
#[test]
fn study_speed_prints_the_resonance_and_the_supply() {
    let out = emslev(&[
        "study",
        "speed",
        &harness::scenario("guideway-continuous.toml"),
        "--speed",
        "690:700:2",
        "--set",
        "guideway.spans=2",
        "--set",
        "actuator.supply_v=20000",
        "--set",
        "sim.duration_s=0.05",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("supply: |u| ≤ 20000 V"), "{text}");
    assert!(text.contains("n = 1 at 7"), "{text}");
    assert!(text.contains("(near the "), "{text}");
}

/// A command beyond the supply: the chopper applies U_s, and the coil's current rises at the
/// slope of its circuit at rest, di/dt = δ/(2C)·(U_s − R i), C = μ₀N²A/4 — computed here from
/// the parameters, against the first tick of the tick engine.
#[test]
fn a_step_beyond_the_supply_gives_the_coils_slope() {
    // Standing, two magnets of 12 t each (a vehicle the thesis never had), a gap 5 mm above
    // its target: the PD commands u₀ + K_p·5 mm = u₀ + 200 V; the supply gives u₀ + 60 V.
    let mut s = scenario_file(
        "guideway-simply-supported.toml",
        &[
            "guideway.spans=4",
            "irregularity.kind=none",
            "vehicle.mass_kg=24000",
            "vehicle.magnets_m=[-3.0, 3.0]",
            "vehicle.speed_m_s=0",
            "vehicle.entry_m=45",
            "magnet.turns=700",
            "magnet.resistance_ohm=7.5",
            "initial.gap_m=0.020",
            "sim.duration_s=0.001",
        ],
    );
    let (n, a, r, d0) = (700.0f64, s.magnet.pole_area_m2, 7.5, 0.020);
    let c = 4e-7 * std::f64::consts::PI * n * n * a / 4.0;
    let i0 = s.magnet.target_gap_m * (12000.0 * s.sim.gravity_m_s2 / c).sqrt();
    let supply = r * i0 + 60.0;
    s.actuator.supply_v = Some(supply);
    s.validate().unwrap();
    let mut eng = emslev_cosim::models::engine(&s, 0).unwrap();
    let g = eng.graph().clone();
    let cmd = g.channel(&names::magnet(1, "command")).unwrap();
    let volt = g.channel(&names::magnet(1, "voltage")).unwrap();
    let state = g.channel(&names::magnet(1, "state")).unwrap();
    let mut rows = Vec::new();
    while let Some(v) = eng.tick() {
        let get = |c| *v.first(c).unwrap();
        rows.push((
            get(cmd).get::<emslev_cosim::msg::VoltageMsg>().unwrap(),
            get(volt).get::<emslev_cosim::msg::VoltageMsg>().unwrap(),
            get(state).get::<PlantStateMsg>().unwrap(),
        ));
        if rows.len() == 3 {
            break;
        }
    }
    let (c0, u0, x0) = rows[0];
    assert!(
        (x0.current_a - i0).abs() < 1e-9 * i0,
        "{} vs {i0}",
        x0.current_a
    );
    assert!(c0.voltage_v > supply + 100.0, "command {}", c0.voltage_v);
    assert_eq!(u0.voltage_v, supply);
    assert_eq!(
        x0.voltage_v, supply,
        "the coil gets what the chopper applies"
    );
    // The command's parts are the controller's.
    assert_eq!((u0.p_v, u0.d_v, u0.error_m), (c0.p_v, c0.d_v, c0.error_m));
    let h = s.sim.tick_s;
    let slope = d0 / (2.0 * c) * (supply - r * i0);
    let measured = (rows[1].2.current_a - x0.current_a) / h;
    assert!(
        (measured - slope).abs() < 2e-3 * slope,
        "di/dt {measured} A/s, the circuit's {slope} A/s"
    );
}

/// A supply above every command changes nothing: the same coil voltages and states, bit for
/// bit, as the ideal supply (the chopper passes the command through).
#[test]
fn a_chopper_that_never_binds_changes_nothing() {
    let s = scenario_file("guideway-continuous.toml", &["sim.duration_s=0.2"]);
    let mut t = s.clone();
    t.actuator.supply_v = Some(1e9);
    t.actuator.current_limit_a = Some(1e6);
    t.validate().unwrap();
    let (a, ea) = states_and_event(&s);
    let (b, eb) = states_and_event(&t);
    assert_eq!(ea, eb);
    assert_eq!(a, b);
}

/// The run with choppers in processes (every block its own process) records what the
/// in-process run records, and `replay drive` re-drives a chopper bit for bit.
#[test]
fn choppers_run_as_processes_and_replay_identically() {
    let dir = TempDir::new("chopper-run");
    let (p, i) = (dir.path("p.mcap"), dir.path("i.mcap"));
    let sc = harness::scenario("guideway-continuous.toml");
    // The whole cascade: controller j commands a current, current/j a voltage, chopper/j
    // what the coil gets.
    let common = [
        "--set",
        "actuator.supply_v=9000",
        "--set",
        "actuator.bridge=half",
        "--set",
        "controller.output=current",
        "--set",
        "controller.kp=3000",
        "--set",
        "controller.kd=60",
        "--set",
        "actuator.current_kp_v_per_a=20000",
        "--set",
        "actuator.current_ki_v_per_a_s=1000",
        "--set",
        "sim.duration_s=0.05",
    ];
    let mut a = vec![sc.as_str()];
    a.extend(common);
    a.extend(["--out", p.as_str()]);
    let v = run_ok(&a);
    assert_eq!(v["outcome"], "completed", "{v}");
    let mut b = vec![sc.as_str(), "--transport", "inproc"];
    b.extend(common);
    b.extend(["--out", i.as_str()]);
    run_ok(&b);
    let (pp, ii) = (payloads(&p), payloads(&i));
    for topic in ["/magnet/4/command", "/magnet/4/current_command"] {
        assert!(pp.contains_key(topic), "{topic}: {:?}", pp.keys());
    }
    assert_eq!(pp, ii);
    for node in ["chopper/3", "current/2"] {
        let d = emslev_json(&["replay", "drive", &p, "--node", node]);
        assert_eq!(d["identical"], true, "{node}: {d}");
    }
}

/// Limits that cannot hold the vehicle, or are no limits, are refused by key.
#[test]
fn bad_supply_limits_are_refused_by_key() {
    let sc = harness::scenario("guideway-continuous.toml");
    for (set, key) in [
        ("actuator.supply_v=-400", "actuator.supply_v"),
        ("actuator.supply_v=100", "actuator.supply_v"),
        ("actuator.supply_v=nan", "actuator.supply_v"),
        ("actuator.current_limit_a=0", "actuator.current_limit_a"),
        ("actuator.current_limit_a=10", "actuator.current_limit_a"),
        ("actuator.bridge=quarter", "actuator.bridge"),
        ("actuator.supply=400", "actuator.supply"),
    ] {
        let out = emslev(&["simulate", &sc, "--engine", "tick", "--set", set]);
        assert_eq!(out.status.code(), Some(2), "{set}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(key), "{set}: {err}");
    }
    // A chopper on the thesis's models is refused (they have an ideal supply).
    let out = emslev(&[
        "simulate",
        &harness::scenario("ch6-pd.toml"),
        "--set",
        "actuator.supply_v=400",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("model.kind") && err.contains("[actuator]"),
        "{err}"
    );
}

/// Tuning at speed: the bundled vehicle falls at 700 km/h (2 seeds, a 180 m guideway); the
/// tuner finds gains with which it holds there within the gap band, the scenario it writes
/// holds on the full 600 m guideway over seeds it was not tuned on, and a second run given the
/// journal replays every evaluation without running one.
#[test]
fn tune_at_speed_finds_gains_that_hold_and_resumes_from_its_journal() {
    let dir = TempDir::new("tune-speed");
    let (journal, tuned) = (dir.path("j.jsonl"), dir.path("tuned.toml"));
    // PD gains for the thesis's magnets at 700 km/h exist on an ideal supply, not on 3 kV.
    let sc = harness::ideal_supply(&dir, "guideway-continuous.toml");
    let args = [
        "tune",
        sc.as_str(),
        "--speeds",
        "700",
        "--seeds",
        "1,2",
        "--set",
        "guideway.spans=6",
        "--max-evals",
        "12",
        "--journal",
        journal.as_str(),
        "--write-scenario",
        tuned.as_str(),
    ];
    let v = emslev_json(&args);
    assert!(v["scenario"]["violations"][0]
        .as_str()
        .unwrap()
        .starts_with("held: RailContact"));
    let best = &v["best"];
    assert!(best["violations"].as_array().unwrap().is_empty(), "{best}");
    for r in best["runs"].as_array().unwrap() {
        assert!(r["event"].is_null(), "{r}");
        assert!(r["gap_deviation_m"].as_f64().unwrap() < 0.006, "{r}");
    }
    let made = v["evaluations"].as_u64().unwrap();
    assert!((2..=14).contains(&made), "{made}");
    // The written scenario, on the whole guideway, with seeds it never saw.
    for seed in ["3", "4"] {
        let row = emslev_json(&[
            "study",
            "speed",
            &tuned,
            "--speed",
            "700:700:1",
            "--set",
            &format!("irregularity.seed={seed}"),
        ]);
        let p = &row["points"][0];
        assert!(p["event"].is_null(), "seed {seed}: {p}");
    }
    // Resumed: the same answer, nothing run again.
    let again = emslev_json(&args);
    assert_eq!(again["evaluations"], 0, "{again}");
    assert_eq!(again["replayed"].as_u64().unwrap(), made);
    assert_eq!(again["best"]["values"], best["values"]);
    // Another problem in the same journal is refused.
    let mut other = args.to_vec();
    other[3] = "600";
    let out = emslev(&other);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("another problem"));
    // So is it as a shard's journal to merge (--journal-from), naming the file.
    let merged = dir.path("merged.jsonl");
    let mut merge = other.clone();
    let at = merge.len() - 3;
    merge[at] = merged.as_str();
    merge.extend(["--journal-from", journal.as_str()]);
    let out = emslev(&merge);
    assert_eq!(out.status.code(), Some(2), "{merge:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--journal-from")
            && err.contains("j.jsonl")
            && err.contains("another problem"),
        "{err}"
    );
}

/// Without a feasible point the tuner says which constraint binds at the nearest one found.
#[test]
fn an_infeasible_tuning_names_what_binds() {
    let sc = harness::scenario("guideway-continuous.toml");
    let dir = TempDir::new("tune-infeasible");
    let tuned = dir.path("tuned.toml");
    let (v, err) = emslev_json_and_stderr(&[
        "tune",
        &sc,
        "--speeds",
        "700",
        "--set",
        "guideway.spans=6",
        "--max-evals",
        "10",
        "--voltage-limit-v",
        "5000",
        "--write-scenario",
        &tuned,
    ]);
    assert!(v["best"].is_null(), "{v}");
    // Nothing to write, and it says so.
    assert!(!std::path::Path::new(&tuned).exists());
    assert!(v["written"].is_null(), "{v}");
    assert!(
        err.contains("no point met every constraint") && err.contains("tuned.toml"),
        "{err}"
    );
    let n = &v["nearest"];
    let why: Vec<&str> = n["violations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_str().unwrap())
        .collect();
    assert!(why.iter().any(|w| w.starts_with("peak |u|")), "{why:?}");
}

/// Bad tuning arguments are refused by name before anything runs.
#[test]
fn bad_tuning_arguments_are_refused_by_name() {
    let gw = harness::scenario("guideway-continuous.toml");
    let ch6 = harness::scenario("ch6-pd.toml");
    for (args, needle) in [
        (
            vec!["tune", &gw, "--speeds", "700", "--max-wz", "0"],
            "--max-wz",
        ),
        (
            vec!["tune", &gw, "--speeds", "700", "--max-wz=-2"],
            "--max-wz",
        ),
        (
            vec![
                "tune",
                &gw,
                "--speeds",
                "700",
                "--param",
                "controller.kq=1:2",
            ],
            "controller.kq",
        ),
        (
            vec![
                "tune",
                &gw,
                "--speeds",
                "700",
                "--param",
                "controller.kp=5:1",
            ],
            "LO < HI",
        ),
        (vec!["tune", &gw, "--speeds", "9000"], "--speeds"),
        (
            vec!["tune", &gw, "--speeds", "700", "--objective", "settling"],
            "--objective",
        ),
        (vec!["tune", &ch6, "--speeds", "700"], "guideway"),
        (
            vec!["tune", &gw, "--speeds", "700", "--min-delay-margin-us", "0"],
            "--min-delay-margin-us",
        ),
        (vec!["tune", &ch6, "--max-wz", "2.5"], "--speeds"),
        // Sharding for a batch scheduler: each shard needs its own journal, and something to run.
        (
            vec!["tune", &gw, "--speeds", "700", "--shard", "0/2"],
            "--journal",
        ),
        (
            vec![
                "tune",
                &gw,
                "--speeds",
                "700",
                "--starts",
                "2",
                "--shard",
                "0/3",
                "--journal",
                "j.jsonl",
            ],
            "--shard 0/3",
        ),
        (
            vec![
                "tune",
                &gw,
                "--speeds",
                "700",
                "--shard",
                "2/2",
                "--journal",
                "j.jsonl",
            ],
            "--shard",
        ),
        (vec!["tune", &ch6, "--shard", "0/2"], "--speeds"),
        (
            vec![
                "tune",
                &gw,
                "--speeds",
                "700",
                "--journal-from",
                "/nonexistent/shard-0.jsonl",
            ],
            "shard-0.jsonl",
        ),
    ] {
        let out = emslev(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// The EMS cascade: with a fast inner current loop the magnet is current-controlled, and PD on
/// the commanded current holds it iff K_p > i₀/δ₀ (m s² + k_i K_d s + k_i K_p − k_s, k_i =
/// 2Ci₀/δ₀², k_s = 2Ci₀²/δ₀³: the closed form, computed here from the parameters) — 10 % either
/// side of the boundary, for two magnets the thesis never had.
#[test]
fn the_current_cascade_holds_on_the_stable_side_of_kp_equal_i0_over_delta0() {
    for (turns, mass) in [(800.0f64, 12000.0f64), (650.0, 9000.0)] {
        let area = 0.25;
        let c = 4e-7 * std::f64::consts::PI * turns * turns * area / 4.0;
        let (d0, g) = (0.015, 9.81);
        let i0 = d0 * (mass * g / c).sqrt();
        let boundary = i0 / d0;
        let ki = 2.0 * c * i0 / (d0 * d0);
        for (f, holds) in [(1.1, true), (0.9, false)] {
            let kp = f * boundary;
            // K_d for ζ ≈ 0.7 at 1.1× (well damped, not near the K_d boundary 0).
            let omega = (0.1 * 2.0 * mass * g / d0 / mass).sqrt();
            let kd = 2.0 * 0.7 * omega * mass / ki;
            let s = scenario_file(
                "guideway-simply-supported.toml",
                &[
                    "guideway.spans=1",
                    "guideway.modes=1",
                    "guideway.mode_mass_kg=1e6",
                    "guideway.mode_stiffness_n_m=1e13",
                    "irregularity.kind=none",
                    &format!("vehicle.mass_kg={mass}"),
                    "vehicle.magnets_m=[0.0]",
                    "vehicle.speed_m_s=0",
                    "vehicle.entry_m=15",
                    &format!("magnet.turns={turns}"),
                    "initial.gap_m=0.0152",
                    "controller.output=current",
                    &format!("controller.kp={kp}"),
                    &format!("controller.kd={kd}"),
                    "actuator.current_kp_v_per_a=20000",
                    "sim.duration_s=2",
                ],
            );
            let (st, ev) = states_and_event(&s);
            let last = st[0].last().unwrap();
            if holds {
                assert!(
                    ev.is_none(),
                    "{turns} turns, K_p {f}× i₀/δ₀: lost at tick {ev:?}"
                );
                assert!(
                    (last.gap_m - d0).abs() < 2e-6,
                    "{turns}: gap {}",
                    last.gap_m
                );
                assert!(
                    (last.current_a - i0).abs() < 1e-3 * i0,
                    "{} vs {i0}",
                    last.current_a
                );
            } else {
                assert!(ev.is_some(), "{turns} turns, K_p {f}× i₀/δ₀ held: {last:?}");
            }
        }
    }
    // Bad cascades are refused by key.
    let gw = harness::scenario("guideway-continuous.toml");
    for (sets, key) in [
        (
            vec!["controller.output=current"],
            "actuator.current_kp_v_per_a",
        ),
        (vec!["actuator.current_kp_v_per_a=100"], "controller.output"),
        (
            vec![
                "controller.output=current",
                "actuator.current_kp_v_per_a=-5",
            ],
            "actuator.current_kp_v_per_a",
        ),
        (
            vec![
                "controller.output=current",
                "actuator.current_kp_v_per_a=100",
                "controller.voltage_limit_v=900",
            ],
            "controller.voltage_limit_v",
        ),
    ] {
        let mut a = vec!["simulate", gw.as_str(), "--engine", "tick"];
        for s in &sets {
            a.extend(["--set", s]);
        }
        let out = emslev(&a);
        assert_eq!(out.status.code(), Some(2), "{sets:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(key), "{sets:?}: {err}");
    }
}

/// At speed the standing loop's delay margin is a constraint too: a bound above what any PD
/// point reaches is named with the margin found, and the journal of the evaluation carries it
/// (`analyze standing`'s figure for the scenario's own gains).
#[test]
fn tune_at_speed_bounds_the_delay_margin() {
    let sc = harness::scenario("guideway-continuous.toml");
    let standing = emslev_json(&["analyze", "standing", &sc]);
    let margin_s = standing["delay_margin_s"].as_f64().unwrap();
    assert!(margin_s > 1e-4 && margin_s < 0.1, "{standing}");
    let v = emslev_json(&[
        "tune",
        &sc,
        "--speeds",
        "600",
        "--set",
        "guideway.spans=4",
        "--max-evals",
        "10",
        "--min-delay-margin-us",
        "1000000",
    ]);
    assert!(v["best"].is_null(), "{v}");
    let why: Vec<&str> = v["nearest"]["violations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_str().unwrap())
        .collect();
    assert!(
        why.iter()
            .any(|w| w.starts_with("delay margin:") && w.ends_with("< 1000000.000 µs")),
        "{why:?}"
    );
    // The nearest point is the scenario's own gains (no PD point gets near a second): its
    // margin is analyze standing's.
    let n = &v["nearest"];
    let d = n["delay_margin_s"].as_f64().unwrap_or(f64::NAN);
    let kp = n["values"][0].as_f64().unwrap();
    if (kp - 40000.0).abs() < 1e-6 {
        assert!(
            (d - margin_s).abs() < 1e-9 * margin_s,
            "{d} vs {margin_s}: {n}"
        );
    } else {
        assert!(d > 0.0 && d < 1.0, "{n}");
    }
}
