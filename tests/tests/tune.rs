#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 10: `emslev tune` beats the scenario's hand-picked gains on the objective asked for
//! while meeting every constraint — and the constraints are re-checked here by other commands:
//! the delay margin by `analyze delay-margin`, being caught and held by `simulate` from every
//! start, the voltage limit from those runs — on the thesis scenario and on another parameter
//! set with a weighted objective and a voltage limit.

mod harness;
use harness::*;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn check(base: &[&str], extra: &[&str], min_dm_us: f64, vlimit: Option<f64>) {
    let mut a = vec!["tune"];
    a.extend_from_slice(base);
    a.extend_from_slice(extra);
    let v = emslev_json(&a);
    let (sc, best) = (&v["scenario"], &v["best"]);
    assert_eq!(
        sc["feasible"], true,
        "the scenario's gains meet the constraints: {v}"
    );
    assert_eq!(best["feasible"], true, "{v}");
    assert!(f(&best["objective"]) < f(&sc["objective"]), "{v}");
    for c in v["tick_engine_check"].as_array().unwrap() {
        assert_eq!(c["held"], true, "{v}");
    }
    let (kp, kd) = (f(&best["gains"]["kp"]), f(&best["gains"]["kd"]));
    let (skp, skd) = (format!("controller.kp={kp}"), format!("controller.kd={kd}"));
    let mut d = vec!["analyze", "delay-margin"];
    d.extend_from_slice(base);
    d.extend(["--set", &skp, "--set", &skd]);
    let dm = f(&emslev_json(&d)["delay_margin_s"]);
    assert!(dm >= min_dm_us * 1e-6 * (1.0 - 1e-9), "{dm}");
    for dist in v["constraints"]["disturbances"].as_array().unwrap() {
        let gap = format!("initial.gap_m={}", 0.015 + f(&dist[0]));
        let rate = format!("initial.gap_rate_m_s={}", f(&dist[1]));
        let dur = format!("sim.duration_s={}", f(&best["settling_s"]) + 2.0);
        let mut s = vec!["simulate"];
        s.extend_from_slice(base);
        s.extend([
            "--set", &skp, "--set", &skd, "--set", &gap, "--set", &rate, "--set", &dur,
        ]);
        let r = emslev_json(&s);
        assert!(r["events"].as_array().unwrap().is_empty(), "{r}");
        let off = f(&dist[0]).abs();
        let end = (f(&r["final"]["gap_m"]) - 0.015).abs();
        assert!(end <= 0.02 * off, "{dist}: {end}");
        if let Some(vl) = vlimit {
            assert!(f(&best["peak_voltage_v"]) <= vl);
        }
    }
}

#[test]
fn tuned_gains_beat_the_thesis_gains_and_meet_the_constraints() {
    let ch6 = scenario("ch6-pd.toml");
    check(
        &[&ch6],
        &[
            "--min-delay-margin-us",
            "150",
            "--max-evals",
            "50",
            "--starts",
            "2",
        ],
        150.0,
        None,
    );
}

#[test]
fn tuning_another_parameter_set_with_a_weighted_objective_and_a_voltage_limit() {
    let base = [
        "--set",
        "vehicle.mass_kg=9000",
        "--set",
        "magnet.resistance_ohm=6",
        "--set",
        "magnet.turns=700",
        "--set",
        "controller.kp=12000",
        "--set",
        "controller.kd=20000",
    ];
    check(
        &base,
        &[
            "--objective",
            "weighted:1,0.5,0.5",
            "--voltage-limit-v",
            "1000",
            "--min-delay-margin-us",
            "100",
            "--max-evals",
            "40",
            "--starts",
            "2",
        ],
        100.0,
        Some(1000.0),
    );
    // A weighted objective is normalised by the scenario's own figures: it scores 1+0.5+0.5.
    let mut a = vec!["tune"];
    a.extend_from_slice(&base);
    a.extend([
        "--objective",
        "weighted:1,0.5,0.5",
        "--max-evals",
        "10",
        "--starts",
        "1",
    ]);
    let v = emslev_json(&a);
    assert!((f(&v["scenario"]["objective"]) - 2.0).abs() < 1e-12, "{v}");
}

#[test]
fn bad_tune_arguments_are_refused_by_name() {
    for (args, needle) in [
        (vec!["tune", "--objective", "fastest"], "fastest"),
        (vec!["tune", "--objective", "weighted:1,2"], "three weights"),
        (vec!["tune", "--disturbance", "0,0"], "not both 0"),
        (
            vec!["tune", "--min-boundary-distance", "0.7"],
            "min-boundary-distance",
        ),
        (vec!["tune", "--set", "model.kind=guideway"], "guideway"),
    ] {
        let out = emslev(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}
