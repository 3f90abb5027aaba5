#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 27, item 3: state feedback with an observer (`controller.law = "lqr"`,
//! `emslev design lqr`) and the feed-forward of the static deflection line
//! (`controller.feedforward = "static-deflection"`). The gains and the observer's gain against SciPy's Riccati solver on the
//! same linearisation; the loop's spectrum (`analyze standing`) against the separation
//! principle's eig(A − BK) ∪ eig(A − LC), computed by NumPy; the delay margin against the tick
//! engine's controllers with the latency injected; the design at speed and as processes;
//! bad input refused by key.

mod harness;
use emslev_cosim::msg::names;
use emslev_cosim::Scenario;
use harness::*;

/// A Python with NumPy and SciPy, installed into `dir` (the test's own, removed after).
fn scipy_python(dir: &TempDir) -> String {
    let venv = dir.path("venv");
    let ok = std::process::Command::new("python3")
        .args(["-m", "venv", &venv])
        .status()
        .unwrap()
        .success();
    assert!(ok, "python3 -m venv");
    let py = format!("{venv}/bin/python");
    let out = std::process::Command::new(&py)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "numpy",
            "scipy",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "pip install scipy: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    py
}

/// Compares a design's K and observer gain with SciPy's `solve_continuous_are` on the matrices
/// it printed, and `analyze standing`'s spectrum of the written scenario (when given) with
/// NumPy's eigenvalues of A − BK and A − LC.
const CHECK: &str = r#"
import json, sys
import numpy as np
from scipy.linalg import solve_continuous_are
d = json.load(open(sys.argv[1]))
A, B, Q, C = (np.array(d[k]) for k in ("a", "b", "q", "c"))
R = d["r"] * np.eye(B.shape[1])
X = solve_continuous_are(A, B, Q, R)
K = np.linalg.solve(R, B.T @ X)
k = np.array(d["k"])
ek = np.abs(K - k).max() / np.abs(K).max()
W, V = np.array(d["observer_w"]), np.array(d["observer_v"])
P = solve_continuous_are(A.T, C.T, W, V)
L = P @ C.T @ np.linalg.inv(V)
l = np.array(d["observer_gain"])
el = np.abs(L - l).max() / np.abs(L).max()
out = {"k_rel_err": ek, "l_rel_err": el, "k_max": float(np.abs(K).max())}
if len(sys.argv) > 2:
    a = json.load(open(sys.argv[2]))
    want = np.concatenate([np.linalg.eigvals(A - B @ K), np.linalg.eigvals(A - L @ C)])
    got = np.array([complex(re, im) for re, im in a["eigenvalues"]])
    assert len(got) == len(want), (len(got), len(want))
    # Each computed eigenvalue's nearest partner, relative to its size.
    err = max(np.abs(got - w).min() / max(abs(w), 1.0) for w in want)
    out["eig_rel_err"] = float(err)
    out["n"] = len(want)
print(json.dumps(out))
"#;

/// The scenario a design wrote, and the design's JSON.
fn design(dir: &TempDir, tag: &str, sc: &str, args: &[&str]) -> (String, String) {
    let file = dir.path(&format!("{tag}.toml"));
    let json = dir.path(&format!("{tag}.json"));
    let mut a = vec!["design", "lqr", sc, "--json", "--write-scenario", &file];
    a.extend(args);
    let out = emslev(&a);
    assert!(
        out.status.success(),
        "{tag}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::write(&json, &out.stdout).unwrap();
    (file, json)
}

/// LQR gains and the Kalman observer's gain against SciPy, for a vehicle none of the
/// scenarios has (3 magnets placed unevenly, its own magnet and weights) on a rigid rail and
/// for the built cruise vehicle over the flexible guideway standing; for the flexible designs,
/// the loop `analyze standing` analyses (plant + observer + feedback, built from the
/// nonlinear model) has the separation principle's spectrum.
#[test]
fn lqr_and_observer_match_scipy_and_the_loop_is_their_union() {
    let dir = TempDir::new("lqr-scipy");
    let py = scipy_python(&dir);
    let check = dir.path("check.py");
    std::fs::write(&check, CHECK).unwrap();
    let cases: Vec<(&str, String, Vec<&str>, bool)> = vec![
        (
            "rigid3",
            scenario("guideway-continuous.toml"),
            vec![
                "--set",
                "vehicle.mass_kg=41000",
                "--set",
                "vehicle.magnets_m=[-6.0, -1.0, 4.5]",
                "--set",
                "magnet.turns=520",
                "--set",
                "magnet.resistance_ohm=0.9",
                "--q",
                "gap=4e6",
                "--q",
                "i*=0.3",
                "--q",
                "zdot=10",
                "--r",
                "2e-7",
            ],
            false,
        ),
        (
            "flex4",
            scenario("guideway-continuous.toml"),
            vec![
                "--set",
                "vehicle.speed_m_s=0",
                "--set",
                "guideway.modes=3",
                "--track",
                "flexible",
            ],
            true,
        ),
        (
            "cruise-flex",
            scenario("cruise-700.toml"),
            vec![
                "--set",
                "vehicle.speed_m_s=0",
                "--set",
                "guideway.modes=2",
                "--track",
                "flexible",
                "--q",
                "gap=2e6",
            ],
            true,
        ),
    ];
    for (tag, sc, args, flexible) in cases {
        let (file, json) = design(&dir, tag, &sc, &args);
        let mut pa = vec![check.clone(), json];
        if flexible {
            let a = emslev(&["analyze", "standing", &file, "--json"]);
            assert!(
                a.status.success(),
                "{tag}: {}",
                String::from_utf8_lossy(&a.stderr)
            );
            let p = dir.path(&format!("{tag}-standing.json"));
            std::fs::write(&p, &a.stdout).unwrap();
            pa.push(p);
        }
        let out = std::process::Command::new(&py).args(&pa).output().unwrap();
        assert!(
            out.status.success(),
            "{tag}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert!(v["k_rel_err"].as_f64().unwrap() < 1e-6, "{tag}: {v}");
        assert!(v["l_rel_err"].as_f64().unwrap() < 1e-6, "{tag}: {v}");
        if flexible {
            assert!(v["eig_rel_err"].as_f64().unwrap() < 1e-5, "{tag}: {v}");
        }
    }
}

/// The standing LQR loop's delay margin (`analyze standing`: the continuous loop with its
/// observer) is where the tick engine's controller — running the discretised observer — goes
/// from decaying to growing with the dead time injected on its output: 20 % below it a gap
/// disturbance decays, 20 % above an oscillation at the crossing's frequency grows. One 12 t
/// magnet on a 20 m span (a case no scenario has), the design model on a rigid rail.
#[test]
fn the_lqr_delay_margin_is_where_the_injected_latency_destabilises() {
    let dir = TempDir::new("lqr-delay");
    let case = [
        "guideway.spans=3",
        "guideway.span_m=20",
        "guideway.modes=1",
        "guideway.damping_ratio=0.01",
        "irregularity.kind=none",
        "vehicle.mass_kg=12000",
        "vehicle.magnets_m=[0.0]",
        "vehicle.speed_m_s=0",
        "vehicle.entry_m=30",
    ];
    let mut args: Vec<&str> = Vec::new();
    for c in &case {
        args.push("--set");
        args.push(c);
    }
    let (file, json) = design(
        &dir,
        "standing",
        &scenario("guideway-simply-supported.toml"),
        &args,
    );
    let d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let margin = d["delay_margin_s"].as_f64().unwrap();
    let w = d["delay_crossover_rad_s"].as_f64().unwrap() / (2.0 * std::f64::consts::PI);
    let base = ["initial.gap_m=0.0152", "sim.duration_s=2"];
    let load = |extra: Option<String>| {
        let mut sets: Vec<String> = case.iter().chain(&base).map(|s| s.to_string()).collect();
        sets.extend(extra);
        Scenario::load(Some(std::path::Path::new(&file)), &sets).unwrap()
    };
    let h = load(None).sim.tick_s;
    let below = ((0.8 * margin / h) - 0.5).floor() as u64;
    let above = ((1.2 * margin / h) - 0.5).ceil() as u64;
    for (ticks, grows) in [(below, false), (above, true)] {
        let s = load(Some(format!("latency.actuator_ticks={ticks}")));
        let gap: Vec<f64> =
            engine_series::<emslev_cosim::msg::SensorMsg>(&s, &names::magnet(1, "sensor"))
                .iter()
                .map(|y| y.gap_m)
                .collect();
        if grows {
            // Growing: it swings ever wider until it touches the rail or falls (the run ends
            // early), at the crossing's frequency: the upward crossings of the gap about its
            // moving mean over one period.
            assert!(
                (gap.len() as u64) < s.ticks() + 1,
                "{ticks} ticks: held to the end"
            );
            let p = (1.0 / (w * h)) as usize;
            let x: Vec<f64> = (p..gap.len() - p)
                .map(|i| {
                    gap[i] - gap[i - p / 2..i + p / 2].iter().sum::<f64>() / (p / 2 * 2) as f64
                })
                .collect();
            let ups: Vec<usize> = (1..x.len())
                .filter(|&i| x[i - 1] < 0.0 && x[i] >= 0.0)
                .collect();
            let f = (ups.len() - 1) as f64 / ((ups[ups.len() - 1] - ups[0]) as f64 * h);
            assert!(
                (f - w).abs() < 0.15 * w,
                "{ticks} ticks: {f} Hz vs the crossing's {w} Hz"
            );
        } else {
            assert_eq!(
                gap.len() as u64,
                s.ticks() + 1,
                "{ticks} ticks: ended early"
            );
            let settled = gap[gap.len() - 1000..].iter().sum::<f64>() / 1000.0;
            let dev = |from: f64, to: f64| {
                gap[(from / h) as usize..(to / h) as usize]
                    .iter()
                    .map(|g| (g - settled).abs())
                    .fold(0.0f64, f64::max)
            };
            let (early, late) = (dev(0.0, 0.3), dev(1.5, 2.0));
            assert!(late < 0.05 * early, "{ticks} ticks: {early} then {late}");
        }
    }
}

/// The state feedback designed with the defaults for the built cruise vehicle (rigid design
/// model, so it runs at speed) holds it at 700 km/h within the supply, with a smaller gap
/// deviation than the tuned PD of cruise-700.toml; a vehicle none of the scenarios has holds too.
#[test]
fn lqr_holds_the_vehicle_at_speed() {
    let dir = TempDir::new("lqr-speed");
    for (tag, sc, sets, bound_mm) in [
        ("cruise", scenario("cruise-700.toml"), vec![], 1.5),
        (
            "other",
            scenario("guideway-simply-supported.toml"),
            vec![
                "--set",
                "vehicle.mass_kg=30000",
                "--set",
                "vehicle.magnets_m=[-4.0, 0.5, 5.0]",
                "--set",
                "vehicle.speed_m_s=120",
                "--set",
                "guideway.spans=6",
            ],
            3.0,
        ),
    ] {
        let (file, _) = design(&dir, tag, &sc, &sets);
        let speed = if tag == "cruise" {
            "700:700:1"
        } else {
            "432:432:1"
        };
        let v = emslev_json(&["study", "speed", &file, "--speed", speed]);
        let p = &v["points"][0];
        assert_eq!(p["event"], serde_json::Value::Null, "{tag}: {p}");
        let dev = p["max_gap_deviation_m"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .fold(0.0f64, f64::max);
        assert!(dev < bound_mm * 1e-3, "{tag}: {dev} m");
        if let Some(supply) = v["voltage_limit_v"].as_f64() {
            for u in p["peak_voltage_v"].as_array().unwrap() {
                assert!(u.as_f64().unwrap() <= supply + 1e-9, "{tag}: {p}");
            }
        }
    }
}

/// The LQR design as processes: every controller its own process (each reading every
/// magnet's sensor over shared memory), the record replaying identically, one controller
/// re-driven from it bit for bit.
#[test]
fn lqr_runs_as_processes_and_replays_identically() {
    let dir = TempDir::new("lqr-run");
    let (file, _) = design(&dir, "run", &scenario("guideway-continuous.toml"), &[]);
    let rec = dir.path("p.mcap");
    let id = format!("lqr_{}", std::process::id());
    let cmds = emslev(&["run", &file, "--print-commands"]);
    let text = String::from_utf8_lossy(&cmds.stdout);
    assert_eq!(
        text.lines()
            .filter(|l| l.starts_with("controller-node"))
            .count(),
        4,
        "{text}"
    );
    let v = run_ok(&[
        &file,
        "--run-id",
        &id,
        "--set",
        "sim.duration_s=0.02",
        "--out",
        &rec,
    ]);
    assert_eq!(v["counts"]["/magnet/4/voltage"], 2001, "{v}");
    let r = emslev_json(&["replay", "resim", &rec]);
    assert_eq!(r["identical"], true, "{r}");
    let d = emslev_json(&["replay", "drive", &rec, "--node", "controller/3"]);
    assert_eq!(d["identical"], true, "{d}");
}

/// Bad state-feedback input is refused by key, exit 2, before anything runs.
#[test]
fn bad_lqr_input_is_refused_by_key() {
    let dir = TempDir::new("lqr-bad");
    let (file, _) = design(&dir, "ok", &scenario("guideway-continuous.toml"), &[]);
    // Without the chopper, which the thesis's models refuse first (by model.kind).
    let ideal = ideal_supply(&dir, "guideway-continuous.toml");
    let (file_ideal, _) = design(&dir, "ideal", &ideal, &[]);
    let gw = scenario("guideway-continuous.toml");
    for (sc, sets, words) in [
        (
            gw.as_str(),
            vec!["controller.law=\"lqr\""],
            "controller.lqr",
        ),
        (
            file.as_str(),
            vec!["vehicle.magnets_m=[-5.0, 0.0, 5.0]"],
            "controller.lqr.gains",
        ),
        (
            file.as_str(),
            vec!["controller.lqr.states=[\"a\", \"b\", \"c\", \"d\", \"e\", \"f\", \"g\", \"h\"]"],
            "controller.lqr.states",
        ),
        (file.as_str(), vec!["controller.ka=5"], "controller.ka"),
        (
            file.as_str(),
            vec!["controller.lqr.gap_sigma_m=0"],
            "controller.lqr.gap_sigma_m",
        ),
        (
            file.as_str(),
            vec!["controller.lqr.track=\"flexible\""],
            "controller.lqr.track",
        ),
        (
            file.as_str(),
            vec!["controller.output=\"current\""],
            "controller.output",
        ),
        (
            file_ideal.as_str(),
            vec!["model.kind=\"coupled\""],
            "controller.law",
        ),
        (file.as_str(), vec!["model.kind=\"coupled\""], "[actuator]"),
    ] {
        let mut a = vec!["simulate", sc, "--engine", "tick"];
        for s in &sets {
            a.push("--set");
            a.push(s);
        }
        let out = emslev(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{sets:?}: {err}");
        assert!(err.contains(words), "{sets:?}: {err}");
    }
    for (args, words) in [
        (vec!["--r", "0"], "--r"),
        (vec!["--q", "gap"], "--q gap"),
        (vec!["--q", "warp=1"], "no such state"),
        (vec!["--q", "gap=-1"], "not negative"),
        (vec!["--track", "flexible"], "--track flexible"),
    ] {
        let mut a = vec!["design", "lqr", gw.as_str()];
        a.extend(&args);
        let out = emslev(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(words), "{args:?}: {err}");
    }
    let out = emslev(&["design", "lqr", &scenario("ch6-pd.toml")]);
    assert_eq!(out.status.code(), Some(2));
}

/// One speed-study point as (peak |u| over the magnets, largest gap deviation, cabin rms
/// acceleration, event).
fn point(sc: &str, speed: &str, sets: &[&str]) -> (f64, f64, f64, serde_json::Value) {
    let mut a = vec!["study", "speed", sc, "--speed", speed];
    for s in sets {
        a.push("--set");
        a.push(s);
    }
    let v = emslev_json(&a);
    let p = &v["points"][0];
    let max = |k: &str| {
        p[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .fold(0.0f64, f64::max)
    };
    (
        max("peak_voltage_v"),
        max("max_gap_deviation_m"),
        p["acc_rms_m_s2"].as_f64().unwrap(),
        p["event"].clone(),
    )
}

/// The feed-forward of the static deflection line lets the magnets follow the rail the
/// vehicle's weight bends without waiting for a gap error: on the cruise design at 700 km/h
/// (smooth rail) the cabin's rms acceleration falls to under half (measured 0.0213 → 0.0079
/// m/s²); on the four thesis magnets with the thesis's PD gains over simple spans at 400 km/h
/// the peak voltage and the gap deviation both fall by more than 15 % (measured 26 %, 23 %).
#[test]
fn feedforward_of_the_static_line_eases_the_ride() {
    let ff = "controller.feedforward=\"static-deflection\"";
    let smooth = "irregularity.kind=\"none\"";
    let cruise = scenario("cruise-700.toml");
    let (_, _, a0, e0) = point(&cruise, "700:700:1", &[smooth]);
    let (_, _, a1, e1) = point(&cruise, "700:700:1", &[smooth, ff]);
    assert!(e0.is_null() && e1.is_null(), "{e0} {e1}");
    assert!(a1 < 0.5 * a0, "cabin rms {a0} -> {a1} m/s²");
    // The thesis's magnets at 400 km/h need more than their 3 kV chopper: on an ideal supply.
    let dir = TempDir::new("ff-simple");
    let simple = ideal_supply(&dir, "guideway-simply-supported.toml");
    let (u0, g0, _, _) = point(&simple, "400:400:1", &[smooth]);
    let (u1, g1, _, e) = point(&simple, "400:400:1", &[smooth, ff]);
    assert!(e.is_null(), "{e}");
    assert!(u1 < 0.85 * u0, "peak |u| {u0} -> {u1} V");
    assert!(g1 < 0.85 * g0, "gap deviation {g0} -> {g1} m");
}
