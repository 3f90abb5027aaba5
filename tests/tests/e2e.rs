#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures; wall clock only for time-outs
//! End-to-end tests: start the real `emslev` binary (built next to this test executable) and
//! check what a user sees. Reference values are computed here from the formulas of MODEL.md,
//! independently of the library, or taken from the thesis.

mod harness;

use harness::{emslev, emslev_json, scenario, TempDir};

const MU0: f64 = 4.0e-7 * std::f64::consts::PI;

#[test]
fn equilibrium_json_matches_the_formulas_for_other_parameters() {
    let v = emslev_json(&[
        "analyze",
        "equilibrium",
        "--set",
        "model.kind=coupled",
        "--set",
        "vehicle.mass_kg=12000",
        "--set",
        "magnet.target_gap_m=0.02",
        "--set",
        "magnet.resistance_ohm=7.5",
    ]);
    let c = MU0 * 800.0 * 800.0 * 0.25 / 4.0;
    let i0 = 0.02 * (12000.0 * 9.81 / c).sqrt();
    let w = (1941.7 + 12000.0) * 9.81 / 1.2892e8;
    for (k, want) in [
        ("gap_m", 0.02),
        ("current_a", i0),
        ("voltage_v", 7.5 * i0),
        ("beam_deflection_m", w),
        ("vehicle_position_m", 0.02 + w),
    ] {
        let got = v[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {v}"));
        assert!(
            (got - want).abs() <= 1e-12 * want.abs().max(1e-3),
            "{k}: {got} vs {want}"
        );
    }
}

#[test]
fn eigen_of_the_bundled_open_loop_scenario_to_four_decimals() {
    let v = emslev_json(&["analyze", "eigen", &scenario("ch4-open-loop.toml")]);
    assert_eq!(v["model"], "rigid");
    assert_eq!(v["stable"], false);
    let re: Vec<f64> = v["eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e[0].as_f64().unwrap())
        .collect();
    for (g, w) in re.iter().zip([-51.5155, -0.7243, 50.7910]) {
        assert!((g - w).abs() < 5e-5, "{re:?}");
    }
    let v = emslev_json(&[
        "analyze",
        "eigen",
        &scenario("ch4-open-loop.toml"),
        "--set",
        "model.kind=rigid-fixed-current",
    ]);
    let re: Vec<f64> = v["eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e[0].as_f64().unwrap())
        .collect();
    assert!(
        (re[0] + 36.1663).abs() < 5e-5 && (re[1] - 36.1663).abs() < 5e-5,
        "{re:?}"
    );
    let v = emslev_json(&["analyze", "eigen", &scenario("ch6-pd.toml")]);
    assert_eq!(v["stable"], true);
}

#[test]
fn stability_interval_json_against_the_thesis_and_the_closed_form() {
    let v = emslev_json(&[
        "analyze",
        "stability",
        &scenario("ch6-pd.toml"),
        "--kd",
        "28000",
    ]);
    let (lo, hi) = (v["kp_min"].as_f64().unwrap(), v["kp_max"].as_f64().unwrap());
    assert!((lo - 16783.35).abs() / 16783.35 < 1e-3, "{v}");
    let fit = 1.4496236 * 28000.0 - 16785.332;
    assert!((hi - fit).abs() / fit < 2e-3, "{v}");
    assert_eq!(v["kd"], 28000.0);
    assert_eq!(v["confirmed_by_eigenvalues"], true);
    // Other parameters: K_p,min = R√(mg/C), K_p,max = R δ₀/(2C)·K_d − K_p,min (closed form).
    let v = emslev_json(&[
        "analyze",
        "stability",
        "--kd",
        "50000",
        "--set",
        "vehicle.mass_kg=8000",
        "--set",
        "magnet.resistance_ohm=6",
        "--set",
        "magnet.target_gap_m=0.012",
    ]);
    let c = MU0 * 800.0 * 800.0 * 0.25 / 4.0;
    let left = 6.0 * (8000.0 * 9.81 / c).sqrt();
    let right = 6.0 * 0.012 / (2.0 * c) * 50000.0 - left;
    assert!(
        (v["kp_min"].as_f64().unwrap() - left).abs() < 1e-6 * left,
        "{v}"
    );
    assert!(
        (v["kp_max"].as_f64().unwrap() - right).abs() < 1e-6 * right,
        "{v}"
    );
    // No stabilising K_p at K_d = 0 (P control): nulls.
    let v = emslev_json(&["analyze", "stability", "--kd", "0"]);
    assert!(v["kp_min"].is_null() && v["kp_max"].is_null(), "{v}");
}

#[test]
fn delay_margin_json_and_taylor_figure() {
    let v = emslev_json(&["analyze", "delay-margin", &scenario("ch6-pd.toml")]);
    let d = v["delay_margin_s"].as_f64().unwrap();
    let t = v["taylor_delay_margin_s"].as_f64().unwrap();
    let w = v["crossover_rad_s"].as_f64().unwrap();
    // A fraction of a millisecond (MODEL.md), crossing near the dominant pair's 23.4 rad/s.
    assert!(d > 1e-4 && d < 1e-3, "{v}");
    assert!((w - 23.4).abs() < 0.5, "{v}");
    assert!((t - d).abs() / d < 0.01, "{v}");
    // Larger near the left boundary.
    let near_left = emslev_json(&[
        "analyze",
        "delay-margin",
        &scenario("ch6-pd.toml"),
        "--set",
        "controller.kp=17000",
    ]);
    assert!(near_left["delay_margin_s"].as_f64().unwrap() > d);
}

#[test]
fn stability_map_writes_csv_and_png() {
    let dir = TempDir::new("map");
    let csv = dir.path("map.csv");
    let png = dir.path("map.png");
    let v = emslev_json(&[
        "analyze",
        "stability-map",
        &scenario("ch8-coupled.toml"),
        "--kp",
        "0:100000:41",
        "--kd",
        "0:100000:21",
        "--csv",
        &csv,
        "--png",
        &png,
    ]);
    assert_eq!(v["cells"], 41 * 21);
    assert_eq!(v["disagreements"], 0);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 1 + 41 * 21);
    assert!(text.starts_with("kp,kd,stable,spectral_abscissa"));
    // K_p = 40000, K_d = 55000 is inside eq. 8.8's region; K_p = 10000 is left of it.
    let row = |kp: f64, kd: f64| {
        text.lines()
            .skip(1)
            .find(|l| {
                let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
                f[0] == kp && f[1] == kd
            })
            .unwrap()
            .to_string()
    };
    assert!(row(40000.0, 55000.0).split(',').nth(2) == Some("1"));
    assert!(row(10000.0, 55000.0).split(',').nth(2) == Some("0"));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert!(bytes.len() > 10_000, "a drawn map, not an empty image");
}

#[test]
fn simulate_holds_the_equilibrium_and_recovers_from_a_perturbation() {
    let dir = TempDir::new("sim");
    let csv = dir.path("eq.csv");
    for engine in ["reference", "tick"] {
        let v = emslev_json(&[
            "simulate",
            &scenario("ch8-coupled.toml"),
            "--engine",
            engine,
            "--set",
            "initial.gap_m=0.015",
            "--set",
            "sim.duration_s=0.5",
            "--csv",
            &csv,
        ]);
        assert!(
            v["max_gap_deviation_m"].as_f64().unwrap() < 1e-9,
            "{engine}: {v}"
        );
        let text = std::fs::read_to_string(&csv).unwrap();
        assert_eq!(
            text.lines().next().unwrap(),
            "t_s,z_m,zdot_m_s,w_m,wdot_m_s,current_a,voltage_v,gap_m,force_n"
        );
        assert_eq!(text.lines().count(), 1 + 501, "{engine}");
    }
    let v = emslev_json(&[
        "simulate",
        &scenario("ch6-pd.toml"),
        "--set",
        "sim.duration_s=30",
    ]);
    let last = &v["final"];
    assert!(
        (last["gap_m"].as_f64().unwrap() - 0.015).abs() < 5e-7,
        "{v}"
    );
    assert!(v["settling_time_s"].as_f64().is_some(), "{v}");
    assert!(v["events"].as_array().unwrap().is_empty());
    // P control falls away or touches the rail: a named event, not NaN.
    let v = emslev_json(&["simulate", &scenario("ch5-p-control.toml")]);
    let ev = &v["events"][0];
    assert!(
        ev["kind"] == "fell-away" || ev["kind"] == "rail-contact",
        "{v}"
    );
    assert!(ev["t_s"].as_f64().unwrap() > 0.0);
}

#[test]
fn hopf_json_reports_a_settled_limit_cycle() {
    let v = emslev_json(&[
        "analyze",
        "hopf",
        &scenario("ch6-pd.toml"),
        "--kd",
        "28000",
        "--past",
        "0.04",
    ]);
    let kp = v["kp_hopf"].as_f64().unwrap();
    assert!(kp > 23_700.0 && kp < 24_200.0, "{v}");
    let c = &v["limit_cycle"];
    assert_eq!(c["settled"], true, "{v}");
    let a = c["amplitude_m"].as_f64().unwrap();
    assert!(a > 1e-4 && a < 0.015, "{v}");
}

#[test]
fn text_output_is_readable() {
    let out = emslev(&["analyze", "stability", &scenario("ch6-pd.toml")]);
    assert!(out.status.success());
    let t = String::from_utf8_lossy(&out.stdout);
    assert!(
        t.contains("Hopf") && t.contains("real root through 0"),
        "{t}"
    );
}

// ---------------------------------------------------------------------------------------
// Co-simulation (issue 3): real processes over iceoryx2, checked through the MCAP record.

use emslev_cosim::log::Recording;
use emslev_cosim::msg::{names, DeflectionMsg, EventMsg, ForceMsg, PlantStateMsg, Topic};
use harness::{leftovers, payloads, run_ok, signal, LongRun, RunningRun};
use std::path::Path;

fn reference_csv(dir: &TempDir, args: &[&str]) -> Vec<Vec<f64>> {
    let csv = dir.path("ref.csv");
    let mut a = vec!["simulate"];
    a.extend_from_slice(args);
    a.extend_from_slice(&["--csv", &csv, "--sample-s", "1e-3"]);
    let out = emslev(&a);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read_to_string(&csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect()
}

/// Both bundled scenarios, shortened: every channel holds one message per tick, the record
/// decodes, and the gap follows the reference integrator to within the hold's first-order
/// error; the tick engine (same semantics, one thread) agrees bit for bit.
#[test]
fn cosim_rigid_and_coupled_match_the_reference() {
    for (name, coupled) in [("ch6-pd.toml", false), ("ch8-coupled.toml", true)] {
        let dir = TempDir::new(&format!("cosim-{coupled}"));
        let mcap = dir.path("run.mcap");
        let sc = scenario(name);
        let v = run_ok(&[&sc, "--set", "sim.duration_s=1", "--out", &mcap]);
        let ticks = 100_001;
        let counts = &v["counts"];
        for t in [names::SENSOR, names::STATE, names::VOLTAGE] {
            assert_eq!(counts[t], ticks, "{name} {t}: {counts}");
        }
        if coupled {
            assert_eq!(counts["/plant/force"], ticks);
            assert_eq!(counts["/track/deflection"], ticks);
        } else {
            assert!(counts.get("/track/deflection").is_none());
        }
        assert_eq!(counts["/events"], 2, "run-started and run-completed");
        let rec = Recording::read(Path::new(&mcap)).unwrap();
        assert!(!rec.recovered);
        let sc_parsed = emslev_cosim::Scenario::load(Some(Path::new(&sc)), &[]).unwrap();
        rec.expect_channels(&emslev_cosim::graph::Graph::of(&sc_parsed).unwrap())
            .unwrap();
        assert!(rec.metadata["scenario"]["toml"].contains("[controller]"));
        assert_eq!(rec.metadata["result"]["complete"], "true");
        assert!(rec
            .attachments
            .iter()
            .any(|(n, len)| n == "scenario.toml" && *len > 0));
        for (t, c) in &rec.channels {
            assert_eq!(c.encoding, "cdr", "{t}");
        }
        let ev = rec.decode::<EventMsg>(names::EVENTS).unwrap();
        assert_eq!(ev.len(), 2);
        let samples = rec.samples().unwrap();
        // Reference at the same parameters (1 ms samples = every 100th tick).
        let r = reference_csv(&dir, &[&sc, "--set", "sim.duration_s=1"]);
        let mut worst: f64 = 0.0;
        let mut swing: f64 = 0.0;
        for row in &r {
            let k = (row[0] / 1e-5).round() as usize;
            worst = worst.max((samples[k].gap_m - row[7]).abs());
            swing = swing.max((row[7] - 0.015).abs());
        }
        // The zero-order hold adds h/2 = 5 µs of loop delay, ~2 % of the delay margin: the
        // gap may differ by up to ~1 % of its swing (measured: 0.2 % for ch6, see
        // tick_engine_converges_to_the_reference for the first-order rate).
        assert!(
            worst < 0.01 * swing,
            "{name}: co-simulation vs reference gap error {worst} (swing {swing})"
        );
        // The tick engine in one thread gives the same numbers exactly.
        let csv = dir.path("tick.csv");
        let out = emslev(&[
            "simulate",
            &sc,
            "--set",
            "sim.duration_s=1",
            "--engine",
            "tick",
            "--csv",
            &csv,
            "--sample-s",
            "1e-3",
        ]);
        assert!(out.status.success());
        for l in std::fs::read_to_string(&csv).unwrap().lines().skip(1) {
            let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            let k = (f[0] / 1e-5).round() as usize;
            assert_eq!(samples[k].gap_m, f[7], "{name} tick {k}");
            assert_eq!(samples[k].current_a, f[5], "{name} tick {k}");
        }
    }
}

#[test]
fn cosim_holds_the_equilibrium_exactly() {
    let dir = TempDir::new("cosim-eq");
    let mcap = dir.path("eq.mcap");
    run_ok(&[
        &scenario("ch8-coupled.toml"),
        "--set",
        "initial.gap_m=0.015",
        "--set",
        "sim.duration_s=0.2",
        "--out",
        &mcap,
    ]);
    let rec = Recording::read(Path::new(&mcap)).unwrap();
    for s in rec.samples().unwrap() {
        assert!((s.gap_m - 0.015).abs() < 1e-12, "{s:?}");
    }
    let d = rec.decode::<DeflectionMsg>(names::DEFLECTION).unwrap();
    let w_star = (1941.7 + 15300.0) * 9.81 / 1.2892e8;
    assert!(d.iter().all(|m| (m.deflection_m - w_star).abs() < 1e-12));
}

/// Same scenario twice → byte-identical payloads; threads over in-process queues give the same
/// bytes as processes over iceoryx2.
#[test]
fn cosim_is_deterministic_across_runs_and_transports() {
    let dir = TempDir::new("det");
    let (a, b, c) = (dir.path("a.mcap"), dir.path("b.mcap"), dir.path("c.mcap"));
    let sc = scenario("ch8-coupled.toml");
    let base = [
        "--set",
        "sim.duration_s=0.3",
        "--set",
        "initial.gap_m=0.0162",
    ];
    let mut args = vec![sc.as_str()];
    args.extend_from_slice(&base);
    for out in [&a, &b] {
        let mut x = args.clone();
        x.extend_from_slice(&["--out", out]);
        run_ok(&x);
    }
    let mut x = args.clone();
    x.extend_from_slice(&["--out", &c, "--transport", "inproc"]);
    run_ok(&x);
    let (pa, pb, pc) = (payloads(&a), payloads(&b), payloads(&c));
    assert_eq!(pa.len(), 6);
    assert!(pa == pb, "two iceoryx2 runs differ");
    assert!(pa == pc, "in-process and iceoryx2 differ");
    // bincode is the compact option and decodes to the same values.
    let d = dir.path("d.mcap");
    let mut x = args.clone();
    x.extend_from_slice(&["--out", &d, "--encoding", "bincode"]);
    run_ok(&x);
    let (ra, rd) = (
        Recording::read(Path::new(&a)).unwrap(),
        Recording::read(Path::new(&d)).unwrap(),
    );
    assert_eq!(
        ra.decode::<ForceMsg>(names::FORCE).unwrap(),
        rd.decode::<ForceMsg>(names::FORCE).unwrap()
    );
    assert_eq!(rd.channels["/plant/force"].encoding, "bincode");
}

/// As the tick shrinks the co-simulation converges at first order to the reference.
#[test]
fn cosim_converges_as_the_tick_shrinks() {
    let dir = TempDir::new("conv");
    let sc = scenario("ch6-pd.toml");
    let r = reference_csv(
        &dir,
        &[
            &sc,
            "--set",
            "sim.duration_s=1",
            "--set",
            "initial.gap_m=0.016",
        ],
    );
    let mut errs = Vec::new();
    for tick in ["4e-4", "2e-4", "1e-4"] {
        let mcap = dir.path(&format!("h{tick}.mcap"));
        let set = format!("sim.tick_s={tick}");
        run_ok(&[
            &sc,
            "--set",
            "sim.duration_s=1",
            "--set",
            "initial.gap_m=0.016",
            "--set",
            &set,
            "--out",
            &mcap,
        ]);
        let samples = Recording::read(Path::new(&mcap))
            .unwrap()
            .samples()
            .unwrap();
        let h: f64 = tick.parse().unwrap();
        let mut worst: f64 = 0.0;
        for row in r
            .iter()
            .filter(|row| ((row[0] / h).round() * h - row[0]).abs() < 1e-9)
        {
            let k = (row[0] / h).round() as usize;
            worst = worst.max((samples[k].gap_m - row[7]).abs());
        }
        errs.push(worst);
    }
    assert!(
        errs[0] / errs[1] > 1.8 && errs[1] / errs[2] > 1.8,
        "errors {errs:?}"
    );
}

/// A node killed with SIGKILL mid-run stops the run within seconds: non-zero exit naming the
/// node and the tick, a readable record of what was received, nothing left in /dev/shm.
#[test]
fn killed_node_stops_the_run() {
    let l = LongRun::start("kill", "ch8-coupled.toml", "controller-node", &[]);
    signal(l.pid, "KILL");
    let t0 = std::time::Instant::now();
    let (code, _out, err) = l.run.finish(30.0);
    assert!(t0.elapsed().as_secs_f64() < 10.0, "took {:?}", t0.elapsed());
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("controller-node failed (signal 9 (SIGKILL)) near tick"),
        "{err}"
    );
    let rec = Recording::read(Path::new(&l.mcap)).unwrap();
    assert!(rec.counts()["/plant/state"] > 1000, "{:?}", rec.counts());
    assert_eq!(rec.metadata["result"]["complete"], "false");
    assert!(leftovers(&l.id).is_empty(), "{:?}", leftovers(&l.id));
}

/// A node that stops making progress (SIGSTOP) is found by the hang timeout and named.
#[test]
fn hung_node_is_detected_and_named() {
    let l = LongRun::start(
        "hang",
        "ch6-pd.toml",
        "plant-node",
        &["--hang-timeout-s", "2"],
    );
    signal(l.pid, "STOP");
    let (code, _out, err) = l.run.finish(30.0);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("plant-node hung: no tick progress for 2.0 s"),
        "{err}"
    );
    assert!(Recording::read(Path::new(&l.mcap)).unwrap().counts()["/plant/state"] > 1000);
    assert!(leftovers(&l.id).is_empty(), "{:?}", leftovers(&l.id));
}

/// Ctrl-C: the same orderly stop; the MCAP is complete and valid afterwards.
#[test]
fn ctrl_c_stops_in_order_and_keeps_a_valid_record() {
    let l = LongRun::start("int", "ch6-pd.toml", "plant-node", &[]);
    signal(l.run.child.id() as i32, "INT");
    let (code, out, err) = l.run.finish(30.0);
    assert_eq!(code, Some(130), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    let rec = Recording::read(Path::new(&l.mcap)).unwrap();
    assert!(!rec.recovered, "the recorder finished the file");
    let n = rec.counts()["/plant/state"];
    assert!(n > 1000);
    // Every tick every node produced is kept: each stopped node waits until the recorder has
    // taken its last samples, so the channels differ by at most the tick in flight (it used
    // to lose 3 000–8 000 ticks), and the record agrees with its metadata.
    for (topic, c) in rec.counts() {
        if topic != "/events" {
            assert!(c.abs_diff(n) <= 1, "{topic}: {c} samples, /plant/state {n}");
        }
    }
    let s = emslev(&["replay", "summary", &l.mcap]);
    assert!(
        s.status.success(),
        "{}{}",
        String::from_utf8_lossy(&s.stdout),
        String::from_utf8_lossy(&s.stderr)
    );
    assert_eq!(rec.metadata["result"]["complete"], "false");
    assert!(out.contains("/plant/state"), "summary printed: {out}");
    assert!(leftovers(&l.id).is_empty(), "{:?}", leftovers(&l.id));
}

/// Run ids are matched exactly: cleaning run `pcN` while `pcN_b` runs leaves `pcN_b` alone
/// (its iceoryx2 prefix `emslev_pcN_b.` does not start with `emslev_pcN.`); a run id that a
/// node's argument parser would read as an option is refused before anything starts.
#[test]
fn cleaning_a_run_id_never_touches_a_run_whose_id_extends_it() {
    let short = format!("pc{}", std::process::id());
    let long = format!("{short}_b");
    let l = LongRun::start("pcb", "ch6-pd.toml", "plant-node", &["--run-id", &long]);
    assert!(!leftovers(&long).is_empty(), "the live run has files");
    let out = emslev(&["clean", "--run-id", &short]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("0 file(s) removed"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    // The long run goes on: its record keeps growing.
    let before = harness::record_size(&l.mcap);
    harness::wait_for_record(&l.mcap, before + 50_000, 60.0);
    signal(l.run.child.id() as i32, "INT");
    let (code, _out, err) = l.run.finish(30.0);
    assert_eq!(code, Some(130), "interrupted, not hung or failed: {err}");
    assert!(leftovers(&long).is_empty(), "{:?}", leftovers(&long));

    for bad in ["-x", "--wait", "a b", "a/b", "a.b"] {
        let out = emslev(&["run", &format!("--run-id={bad}")]);
        assert_eq!(out.status.code(), Some(2), "run id {bad:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("run id"),
            "{bad:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// A run id in use is refused (exit 2) before anything starts — by `emslev run` and by
/// `replay republish` — and the run holding it goes on undisturbed.
#[test]
fn a_run_id_in_use_is_refused() {
    let id = format!("dup{}", std::process::id());
    let l = LongRun::start("dup", "ch6-pd.toml", "plant-node", &["--run-id", &id]);
    let dir = TempDir::new("dup2");
    let second = dir.path("second.mcap");
    let sc = scenario("ch6-pd.toml");
    let out = emslev(&["run", &sc, "--run-id", &id, "--out", &second]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("run id {id} is in use by another run")),
        "{err}"
    );
    assert!(!Path::new(&second).exists(), "nothing started");
    // Until the run ends its record is the part file beside --out.
    let part = harness::part_of(&l.mcap).expect("the record's part file");
    assert!(
        !Path::new(&l.mcap).exists(),
        "no --out before the record is complete"
    );
    let part = part.to_str().unwrap().to_string();
    let out = emslev(&["replay", "republish", &part, "--run-id", &id, "--max"]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("in use"));
    // Another run writing the same record is refused, whatever its run id.
    let out = emslev(&["run", &sc, "--out", &l.mcap]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("run {id} is writing it")), "{err}");
    let before = harness::record_size(&l.mcap);
    harness::wait_for_record(&l.mcap, before + 50_000, 60.0);
    signal(l.run.child.id() as i32, "INT");
    let (code, _out, err) = l.run.finish(30.0);
    assert_eq!(code, Some(130), "{err}");
    assert!(leftovers(&id).is_empty(), "{:?}", leftovers(&id));
}

/// SIGHUP to `emslev run` (a closed terminal) stops the run in order like Ctrl-C, and a closed
/// stdout (`emslev run … | head -n1`) is not a panic: the run completes, cleans up, and its
/// record is whole.
#[test]
fn sighup_and_a_closed_stdout_stop_nothing_out_of_order() {
    let l = LongRun::start("hup", "ch6-pd.toml", "plant-node", &[]);
    signal(l.run.child.id() as i32, "HUP");
    let (code, _out, err) = l.run.finish(30.0);
    assert_eq!(code, Some(130), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    let rec = Recording::read(Path::new(&l.mcap)).unwrap();
    assert!(!rec.recovered, "the recorder finished the file");
    assert!(leftovers(&l.id).is_empty(), "{:?}", leftovers(&l.id));

    let dir = TempDir::new("pipe");
    let mcap = dir.path("p.mcap");
    let id = format!("pipe{}", std::process::id());
    let mut child = std::process::Command::new(harness::bin("emslev"))
        .args([
            "run",
            &scenario("ch6-pd.toml"),
            "--set",
            "sim.duration_s=0.05",
            "--run-id",
            &id,
            "--out",
            &mcap,
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader goes away at once
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.code(), Some(0), "{err}");
    let rec = Recording::read(Path::new(&mcap)).unwrap();
    assert_eq!(rec.counts()["/plant/state"], 5001);
    assert!(leftovers(&id).is_empty(), "{:?}", leftovers(&id));
}

/// Two runs at once on one machine do not see each other.
#[test]
fn two_concurrent_runs_are_isolated() {
    let dir = TempDir::new("two");
    let (a, b) = (dir.path("a.mcap"), dir.path("b.mcap"));
    let ra = RunningRun::start(&[
        &scenario("ch6-pd.toml"),
        "--set",
        "sim.duration_s=1",
        "--out",
        &a,
    ]);
    let rb = RunningRun::start(&[
        &scenario("ch8-coupled.toml"),
        "--set",
        "sim.duration_s=1",
        "--set",
        "controller.kp=30000",
        "--out",
        &b,
    ]);
    let (ca, _, ea) = ra.finish(120.0);
    let (cb, _, eb) = rb.finish(120.0);
    assert_eq!(ca, Some(0), "{ea}");
    assert_eq!(cb, Some(0), "{eb}");
    let (x, y) = (
        Recording::read(Path::new(&a)).unwrap(),
        Recording::read(Path::new(&b)).unwrap(),
    );
    assert_eq!(x.counts()["/plant/state"], 100_001);
    assert_eq!(y.counts()["/plant/state"], 100_001);
    assert!(!x.channels.contains_key("/track/deflection"));
    assert!(y.metadata["scenario"]["toml"].contains("kp = 30000"));
}

/// The four nodes started by hand give the same record as `emslev run`.
#[test]
fn nodes_started_by_hand_match_emslev_run() {
    let dir = TempDir::new("hand");
    let (a, b) = (dir.path("a.mcap"), dir.path("b.mcap"));
    let sc = scenario("ch8-coupled.toml");
    run_ok(&[&sc, "--set", "sim.duration_s=0.2", "--out", &a]);
    let id = format!("hand{}", std::process::id());
    let common = [
        "--scenario",
        sc.as_str(),
        "--set",
        "sim.duration_s=0.2",
        "--run-id",
        id.as_str(),
    ];
    let mut kids = Vec::new();
    for (bin_name, extra) in [
        ("recorder", vec!["--out", b.as_str()]),
        ("track-node", vec![]),
        ("controller-node", vec![]),
        ("plant-node", vec![]),
    ] {
        kids.push(
            std::process::Command::new(harness::bin(bin_name))
                .args(common)
                .args(extra)
                .stderr(std::process::Stdio::null())
                .spawn()
                .unwrap(),
        );
    }
    for mut k in kids {
        assert!(k.wait().unwrap().success());
    }
    assert!(
        payloads(&a) == payloads(&b),
        "by hand and by emslev run differ"
    );
    let out = emslev(&["clean", "--run-id", &id]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(leftovers(&id).is_empty(), "{:?}", leftovers(&id));
}

// ---------------------------------------------------------------------------------------
// Latency injection and the delay study (issue 4).

/// Fixed delay, jitter, drops and gap noise act identically over iceoryx2 and in-process,
/// match the tick engine bit for bit, and are written to the record's metadata.
#[test]
fn issue_4_latency_is_identical_on_both_transports_and_recorded() {
    let dir = TempDir::new("lat");
    let (a, b) = (dir.path("a.mcap"), dir.path("b.mcap"));
    let sc = scenario("ch8-coupled.toml");
    let lat = [
        "--set",
        "sim.duration_s=0.3",
        "--set",
        "latency.actuator_ticks=7",
        "--set",
        "latency.sensor_jitter_ticks=4",
        "--set",
        "latency.force_drop=0.1",
        "--set",
        "latency.deflection_ticks=2",
        "--set",
        "latency.sensor_noise_m=1e-6",
        "--set",
        "sim.seed=11",
    ];
    let mut x = vec![sc.as_str()];
    x.extend_from_slice(&lat);
    let mut xa = x.clone();
    xa.extend_from_slice(&["--out", &a]);
    let v = run_ok(&xa);
    assert!(
        (v["loop_delay_s"].as_f64().unwrap() - 7.5e-5).abs() < 1e-12,
        "{v}"
    );
    let mut xb = x.clone();
    xb.extend_from_slice(&["--out", &b, "--transport", "inproc"]);
    run_ok(&xb);
    assert!(
        payloads(&a) == payloads(&b),
        "transports differ under latency"
    );
    let rec = Recording::read(Path::new(&a)).unwrap();
    let meta = &rec.metadata["latency"];
    assert_eq!(meta["actuator_delay_ticks"], "7");
    assert_eq!(meta["sensor_jitter_ticks"], "4");
    assert!(meta["plan"].contains("loop delay 75.000 µs"), "{meta:?}");
    // The tick engine has the same latency semantics.
    let csv = dir.path("tick.csv");
    let mut xs = vec![
        "simulate",
        sc.as_str(),
        "--engine",
        "tick",
        "--csv",
        csv.as_str(),
        "--sample-s",
        "1e-3",
    ];
    xs.extend_from_slice(&lat);
    assert!(emslev(&xs).status.success());
    let samples = rec.samples().unwrap();
    for l in std::fs::read_to_string(&csv).unwrap().lines().skip(1) {
        let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        let k = (f[0] / 1e-5).round() as usize;
        assert_eq!(samples[k].gap_m, f[7], "tick {k}");
    }
    // A delay in seconds must be a whole number of ticks.
    let out = emslev(&["run", &sc, "--set", "latency.actuator_s=2.5e-5"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr)
        .contains("latency.actuator_s = 2.5e-5: is not a whole number of ticks"));
}

#[test]
fn issue_4_study_delay_json_and_png() {
    let dir = TempDir::new("study");
    let png = dir.path("d.png");
    let v = emslev_json(&[
        "study",
        "delay",
        &scenario("ch6-pd.toml"),
        "--png",
        &png,
        "--duration-s",
        "20",
    ]);
    for k in [
        "critical_delay_ticks",
        "critical_delay_s",
        "loop_delay_s",
        "analytic_delay_margin_s",
        "taylor_delay_margin_s",
        "growth_rate_per_delay",
    ] {
        assert!(!v[k].is_null(), "{k}: {v}");
    }
    let (l, m) = (
        v["loop_delay_s"].as_f64().unwrap(),
        v["analytic_delay_margin_s"].as_f64().unwrap(),
    );
    assert!((l - m).abs() <= 2e-5, "{v}");
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
}

// ---------------------------------------------------------------------------------------
// Replay and plots (issue 4).

fn recorded(dir: &TempDir, name: &str, extra: &[&str]) -> String {
    let mcap = dir.path(name);
    let sc = scenario("ch8-coupled.toml");
    let mut a = vec![
        sc.as_str(),
        "--set",
        "sim.duration_s=0.5",
        "--out",
        mcap.as_str(),
    ];
    a.extend_from_slice(extra);
    run_ok(&a);
    mcap
}

#[test]
fn issue_4_replay_summary_export_and_a_truncated_file() {
    let dir = TempDir::new("replay");
    let mcap = recorded(&dir, "r.mcap", &["--set", "latency.actuator_ticks=3"]);
    let v = emslev_json(&["replay", "summary", &mcap]);
    assert_eq!(v["messages"], 5 * 50_001 + 2);
    assert_eq!(v["recovered"], false);
    assert!((v["duration_s"].as_f64().unwrap() - 0.5).abs() < 1e-12);
    assert_eq!(v["channels"]["/track/deflection"], 50_001);
    assert!(v["latency"].as_str().unwrap().contains("actuator 3 ticks"));
    assert_eq!(v["metrics"]["ticks"], 50_000);
    // Export: one CSV row per tick, equal to the recorded state.
    let csv = dir.path("r.csv");
    assert!(emslev(&["replay", "export", &mcap, "--csv", &csv])
        .status
        .success());
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 1 + 50_001);
    // A file cut off mid-chunk (as a killed recorder leaves it).
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = dir.path("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let v = emslev_json(&["replay", "summary", &cut]);
    assert_eq!(v["recovered"], true);
    let n = v["messages"].as_u64().unwrap();
    assert!(n > 1000 && n < 5 * 50_001, "{v}");
    let fixed = dir.path("fixed.mcap");
    assert!(emslev(&["replay", "recover", &cut, &fixed])
        .status
        .success());
    let w = emslev_json(&["replay", "summary", &fixed]);
    assert_eq!(w["recovered"], false);
    assert_eq!(w["messages"], n);
    assert_eq!(w["complete"], false);
    let out = emslev(&["replay", "summary", &dir.path("nope.mcap")]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn issue_4_drive_is_bit_exact_with_the_recorded_settings() {
    let dir = TempDir::new("drive");
    let mcap = recorded(
        &dir,
        "d.mcap",
        &[
            "--set",
            "latency.sensor_ticks=2",
            "--set",
            "latency.sensor_noise_m=1e-6",
            "--set",
            "latency.force_jitter_ticks=2",
        ],
    );
    for node in ["controller", "track", "plant"] {
        let v = emslev_json(&["replay", "drive", &mcap, "--node", node]);
        assert_eq!(v["identical"], true, "{node}: {v}");
        assert_eq!(v["differing_samples"], 0);
        assert!(v["first_divergent_tick"].is_null());
    }
    let v = emslev_json(&[
        "replay",
        "drive",
        &mcap,
        "--node",
        "controller",
        "--set",
        "controller.kd=56001",
    ]);
    assert_eq!(v["identical"], false);
    // The first tick's gap rate is 0, so the K_d change shows once the gap moves.
    assert!(v["first_divergent_tick"].as_u64().unwrap() <= 3, "{v}");
    let v = emslev_json(&[
        "replay",
        "drive",
        &mcap,
        "--node",
        "track",
        "--set",
        "track.stiffness_n_per_m=1.3e8",
    ]);
    assert_eq!(v["identical"], false);
    assert_eq!(v["first_divergent_tick"], 0, "w* changes at once: {v}");
    // The plant re-driven on the recorded voltage and deflection: another coil resistance
    // leaves the state of tick 0 (equilibrium current, independent of R) and changes di/dt.
    let v = emslev_json(&[
        "replay",
        "drive",
        &mcap,
        "--node",
        "plant",
        "--set",
        "magnet.resistance_ohm=9.8",
    ]);
    assert_eq!(v["identical"], false);
    assert_eq!(v["kind"], "plant");
    assert_eq!(v["first_divergent_tick"], 1, "{v}");
    let out = emslev(&["replay", "drive", &mcap, "--node", "magnet9"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no node `magnet9`"));
}

#[test]
fn issue_4_resim_confirms_or_names_the_difference() {
    let dir = TempDir::new("resim");
    let mcap = recorded(
        &dir,
        "s.mcap",
        &[
            "--set",
            "latency.actuator_jitter_ticks=5",
            "--set",
            "sim.seed=4",
        ],
    );
    let v = emslev_json(&["replay", "resim", &mcap]);
    assert_eq!(v["identical"], true, "{v}");
    // Tamper with one payload byte of the sensor channel in a rewritten copy: resim names it.
    let rec = Recording::read(Path::new(&mcap)).unwrap();
    let mut sink = emslev_cosim::log::McapSink::create(
        Path::new(&dir.path("t.mcap")),
        emslev_cosim::codec::Encoding::Cdr,
        10_000,
    )
    .unwrap();
    let mut ids = std::collections::BTreeMap::new();
    for (t, c) in &rec.channels {
        ids.insert(t.clone(), sink.add_raw_channel(t, c).unwrap());
    }
    for (n, m) in &rec.metadata {
        sink.metadata(n, m.clone()).unwrap();
    }
    for (t, c) in &rec.channels {
        for (i, (lt, d)) in c.messages.iter().enumerate() {
            let mut d = d.clone();
            if t == "/plant/sensor" && i == 777 {
                d[40] ^= 1;
            }
            sink.write_raw(ids[t], *lt, &d).unwrap();
        }
    }
    sink.finish().unwrap();
    let out = emslev(&["replay", "resim", &dir.path("t.mcap"), "--json"]);
    assert_eq!(out.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["first_difference"][0], "/plant/sensor", "{v}");
    assert_eq!(v["first_difference"][1], 777, "{v}");
}

#[test]
fn issue_4_plot_renders_without_system_fonts() {
    let dir = TempDir::new("plot");
    let mcap = recorded(&dir, "p.mcap", &[]);
    let png = dir.path("p.png");
    let out = emslev(&["plot", &mcap, "--out", &png]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let b = std::fs::read(&png).unwrap();
    assert_eq!(&b[..4], b"\x89PNG");
    assert!(b.len() > 30_000);
}

#[test]
fn issue_4_sweep_is_resumable_and_shardable() {
    let dir = TempDir::new("sweep");
    let csv = dir.path("s.csv");
    let base = [
        scenario("ch6-pd.toml"),
        "--grid".into(),
        "controller.kp=16000:25000:5".into(),
        "--grid".into(),
        "controller.kd=20000:40000:4".into(),
        "--csv".into(),
        csv.clone(),
        "--set".into(),
        "sim.duration_s=5".into(),
    ];
    let mut a: Vec<&str> = vec!["study", "sweep"];
    a.extend(base.iter().map(String::as_str));
    let mut s0 = a.clone();
    s0.extend(["--shard", "0/2"]);
    assert!(emslev(&s0).status.success());
    let after_half = std::fs::read_to_string(&csv).unwrap().lines().count() - 1;
    assert_eq!(after_half, 10, "shard 0/2 of 20 points");
    let v = emslev_json(&a);
    assert_eq!(v["ran"], 10, "the other half only: {v}");
    assert_eq!(v["skipped"], 10);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut idx: Vec<usize> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    idx.sort_unstable();
    assert_eq!(idx, (0..20).collect::<Vec<_>>());
    assert!(text.starts_with("index,controller.kp,controller.kd,stable,settling_time_s,peak_current_a,limit_cycle_amplitude_m,event,linear_stable"));
    // A point in the middle of the stable region is stable in both senses.
    let row = text.lines().find(|l| l.starts_with("10,")).unwrap();
    let f: Vec<&str> = row.split(',').collect();
    assert_eq!((f[1], f[2]), ("20500", "33333.333333333336"), "{row}");
    assert_eq!((f[3], f[8]), ("1", "1"), "{row}");
    let bad = emslev(&[
        "study",
        "sweep",
        "--grid",
        "controller.kq=1:2:2",
        "--csv",
        &dir.path("x.csv"),
    ]);
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn issue_4_basin_cli_and_png() {
    let dir = TempDir::new("basin");
    let png = dir.path("b.png");
    let v = emslev_json(&[
        "study",
        "basin",
        "--set",
        "controller.kp=60000",
        "--set",
        "controller.kd=100000",
        "--set",
        "model.force_switch=true",
        "--set",
        "sim.duration_s=8",
        "--gap",
        "0.003:0.035:9",
        "--gap-rate=-1.2:1.2:7",
        "--png",
        &png,
    ]);
    let n = v["caught_count"].as_u64().unwrap();
    assert!(n > 5 && n < 63, "{v}");
    assert_eq!(
        v["caught"][3][3], true,
        "the equilibrium start (0.015 m, 0 m/s)"
    );
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
}

/// The interaction study's spectra against the eigenvalues (an independent computation): the
/// beam and vehicle oscillation frequencies show up as dominant peaks.
#[test]
fn issue_4_interaction_spectra_match_the_eigenfrequencies() {
    let dir = TempDir::new("inter");
    let png = dir.path("i.png");
    let sc = scenario("ch8-coupled.toml");
    let v = emslev_json(&[
        "study",
        "interaction",
        &sc,
        "--sample-s",
        "2e-4",
        "--png",
        &png,
    ]);
    let e = emslev_json(&["analyze", "eigen", &sc]);
    let mut freqs: Vec<f64> = e["eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c[1].as_f64().unwrap() / (2.0 * std::f64::consts::PI))
        .filter(|f| *f > 0.5)
        .collect();
    freqs.sort_by(f64::total_cmp);
    assert_eq!(freqs.len(), 2, "{e}");
    let (vehicle_hz, beam_hz) = (freqs[0], freqs[1]);
    let has = |sig: &str, f: f64| {
        v[sig]["dominant_hz"]
            .as_array()
            .unwrap()
            .iter()
            .any(|x| (x.as_f64().unwrap() - f).abs() < 0.3)
    };
    assert!(
        has("gap", vehicle_hz),
        "gap spectrum lacks {vehicle_hz} Hz: {v}"
    );
    assert!(
        has("beam", beam_hz),
        "beam spectrum lacks {beam_hz} Hz: {v}"
    );
    assert!(
        v["beam"]["rms"].as_f64().unwrap() > 0.0 && v["rigid_gap"]["rms"].as_f64().unwrap() > 0.0
    );
    assert!(
        (v["beam_natural_frequency_hz"].as_f64().unwrap()
            - (1.2892e8f64 / 1941.7).sqrt() / (2.0 * std::f64::consts::PI))
            .abs()
            < 1e-9
    );
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
}

/// An external process subscribes under a new run id and receives every recorded sample,
/// also when it falls behind by more than a queue (`--max` goes as fast as it takes them);
/// republish stays until it has left; Ctrl-C releases a republish held back by a stalled
/// subscriber.
#[test]
fn issue_4_republish_reaches_an_external_subscriber() {
    use emslev_cosim::transport::iox::{remove_run_files, Iceoryx2};
    use emslev_cosim::transport::{recv_tick, StopFlag, Transport, WaitStrategy, QUEUE_DEPTH};
    let dir = TempDir::new("repub");
    let mcap = dir.path("r.mcap");
    run_ok(&[
        &scenario("ch6-pd.toml"),
        "--set",
        "sim.duration_s=0.2",
        "--out",
        &mcap,
    ]);
    let recorded = Recording::read(Path::new(&mcap))
        .unwrap()
        .decode::<PlantStateMsg>(names::STATE)
        .unwrap();
    assert!(recorded.len() > 2 * QUEUE_DEPTH);
    let republish = |id: &str| {
        std::process::Command::new(harness::bin("emslev"))
            .args([
                "replay",
                "republish",
                &mcap,
                "--run-id",
                id,
                "--max",
                "--wait-subscribers",
                "1",
            ])
            .stderr(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let stop = StopFlag::new();
    let recv = |sub: &mut _, k: usize| {
        recv_tick(
            sub,
            WaitStrategy::default(),
            &stop,
            std::time::Duration::from_secs(20),
            k as u64,
        )
        .unwrap()
    };

    let id = format!("repub{}", std::process::id());
    let bus = Iceoryx2::new(&id, "external", StopFlag::new(), WaitStrategy::default()).unwrap();
    let mut sub = bus
        .subscriber(&Topic::<PlantStateMsg>::new(names::STATE))
        .unwrap();
    let child = republish(&id);
    assert_eq!(recv(&mut sub, 0), recorded[0]);
    // Fall behind: the queue fills and holds the publisher back instead of dropping.
    std::thread::sleep(std::time::Duration::from_secs(1));
    for (k, want) in recorded.iter().enumerate().skip(1) {
        assert_eq!(&recv(&mut sub, k), want, "tick {k}");
    }
    // republish lingers while we are subscribed, and ends when we leave.
    std::thread::sleep(std::time::Duration::from_millis(300));
    drop(sub);
    let t0 = std::time::Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(t0.elapsed().as_secs_f64() < 8.0, "{:?}", t0.elapsed());
    assert!(out.status.success());
    let n = 3 * recorded.len() + 2;
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!("republished {n} of {n} messages")),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    drop(bus);
    remove_run_files(&id).unwrap();
    assert!(leftovers(&id).is_empty());

    // A subscriber that stops taking samples holds republish back until Ctrl-C.
    let id = format!("repubint{}", std::process::id());
    let bus = Iceoryx2::new(&id, "stalled", StopFlag::new(), WaitStrategy::default()).unwrap();
    let mut sub = bus
        .subscriber(&Topic::<PlantStateMsg>::new(names::STATE))
        .unwrap();
    let mut child = republish(&id);
    assert_eq!(recv(&mut sub, 0), recorded[0]);
    std::thread::sleep(std::time::Duration::from_millis(800));
    assert!(
        child.try_wait().unwrap().is_none(),
        "republish did not wait"
    );
    signal(child.id() as i32, "INT");
    let t0 = std::time::Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(t0.elapsed().as_secs_f64() < 5.0, "{:?}", t0.elapsed());
    assert_eq!(
        out.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("(interrupted)"));
    drop(sub);
    drop(bus);
    remove_run_files(&id).unwrap();
    assert!(leftovers(&id).is_empty());
}

/// A node that leaves early (SIGTERM to it alone: it stops with exit status 3) fails the run,
/// named, and the others are stopped.
#[test]
fn node_exiting_early_stops_the_run() {
    let l = LongRun::start("early", "ch8-coupled.toml", "track-node", &[]);
    signal(l.pid, "TERM");
    let (code, _out, err) = l.run.finish(30.0);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("track-node was stopped (exit status 3) near tick"),
        "{err}"
    );
    assert!(Recording::read(Path::new(&l.mcap)).unwrap().counts()["/plant/state"] > 1000);
    assert!(leftovers(&l.id).is_empty(), "{:?}", leftovers(&l.id));
}

/// --realtime paces ticks to the wall clock and reports overruns.
#[test]
fn realtime_run_takes_its_simulated_time() {
    let dir = TempDir::new("rt");
    let mcap = dir.path("rt.mcap");
    let t0 = std::time::Instant::now();
    let v = run_ok(&[
        &scenario("ch6-pd.toml"),
        "--set",
        "sim.duration_s=0.5",
        "--set",
        "sim.tick_s=1e-4",
        "--realtime",
        "--out",
        &mcap,
    ]);
    let wall = t0.elapsed().as_secs_f64();
    assert!(
        wall >= 0.5,
        "a 0.5 s run paced to the wall clock took {wall} s"
    );
    assert!(v["overruns"].is_u64(), "{v}");
    assert!(v["wall_s"].as_f64().unwrap() >= 0.5);
}

/// The compression named in each chunk of a record, read by the `mcap` crate.
fn chunk_compressions(path: &str) -> Vec<String> {
    let bytes = std::fs::read(path).unwrap();
    let s = mcap::Summary::read(&bytes).unwrap().unwrap();
    s.chunk_indexes
        .iter()
        .map(|c| c.compression.clone())
        .collect()
}

/// A run's record is lz4 unless `--compression` says otherwise (zstd, none), for the node
/// processes and the in-process mode alike; the three records hold the same messages, read by
/// our reader and by Foxglove's (@mcap/core under Node, indexed and streamed with CRCs
/// checked); an unknown name is a usage error before anything starts.
#[test]
fn a_runs_record_is_lz4_unless_asked_otherwise() {
    let dir = TempDir::new("comp");
    let sc = scenario("ch8-coupled.toml");
    let mut records = Vec::new();
    let mut digests = Vec::new();
    for (c, extra, want) in [
        (None, &[][..], "lz4"),
        (Some("zstd"), &["--transport", "inproc"][..], "zstd"),
        (Some("none"), &[][..], ""),
    ] {
        let out = dir.path(&format!("{want}x.mcap"));
        let mut args = vec![sc.as_str(), "--set", "sim.duration_s=0.3", "--out", &out];
        args.extend_from_slice(extra);
        if let Some(c) = c {
            args.extend(["--compression", c]);
        }
        run_ok(&args);
        let cs = chunk_compressions(&out);
        assert!(cs.len() >= 3, "{cs:?}");
        assert!(cs.iter().all(|x| x == want), "{c:?}: {cs:?}");
        records.push(payloads(&out));
        // Foxglove's own reader (@mcap/core, indexed and streamed with every CRC checked)
        // reads the same messages as ours, and the summary's indexes find everything.
        let fox = emslev_tests::live_client::read_mcap(Path::new(&out));
        assert_eq!(
            fox["indexed"], fox["streamed"],
            "{want}: indexed vs streamed"
        );
        assert_eq!(fox["footer"], true, "{want}");
        assert_eq!(fox["stream_done"], true, "{want}");
        let ours = Recording::read(Path::new(&out)).unwrap();
        for (topic, c) in &ours.channels {
            let f = &fox["indexed"][topic];
            assert_eq!(f["count"], c.messages.len() as u64, "{want} {topic}: {f}");
            let first = c.messages.first().map(|m| m.0.to_string());
            let last = c.messages.last().map(|m| m.0.to_string());
            assert_eq!(
                f["first_ns"].as_str().map(str::to_string),
                first,
                "{want} {topic}"
            );
            assert_eq!(
                f["last_ns"].as_str().map(str::to_string),
                last,
                "{want} {topic}"
            );
        }
        assert_eq!(
            fox["indexed"].as_object().map(|o| o.len()),
            Some(ours.channels.len()),
            "{want}"
        );
        assert!(fox["chunks"].as_array().unwrap().iter().all(|c| c == want));
        for name in ["scenario", "run", "latency", "result"] {
            assert!(
                fox["metadata"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|m| m == name),
                "{want}: {fox}"
            );
        }
        assert_eq!(fox["attachments"], serde_json::json!(["scenario.toml"]));
        digests.push(fox["indexed"].clone());
    }
    // The payloads hashed by Foxglove's reader are the same whatever the compression.
    assert_eq!(digests[0], digests[1], "lz4 and zstd differ for @mcap/core");
    assert_eq!(digests[0], digests[2], "lz4 and none differ for @mcap/core");
    assert_eq!(records[0], records[1], "lz4 and zstd records differ");
    assert_eq!(
        records[0], records[2],
        "lz4 and uncompressed records differ"
    );
    let out = emslev(&["run", &sc, "--compression", "gzip"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("expected lz4, zstd or none"), "{err}");
}
