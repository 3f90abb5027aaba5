#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures; the harness times out on the wall clock
//! Digital controllers (issue 11): `controller.period_ticks = n` samples every n-th tick and
//! holds its output. The real binaries: the co-simulation over iceoryx2 and in-process
//! threads and the tick engine give the same bytes; the held voltage changes only at samples;
//! `analyze sampled`'s exact critical delay is the one `study delay` finds by running the tick
//! engine, and its spectral radius gives the runs' growth rates — for the thesis's values and
//! another parameter set with PID.

mod harness;

use emslev_cosim::log::Recording;
use emslev_cosim::msg::{names, VoltageMsg};
use harness::{emslev, emslev_json, payloads, run_ok, scenario, TempDir};
use std::path::Path;

#[test]
fn digital_controller_holds_between_samples_identically_in_every_runner() {
    let dir = TempDir::new("digital");
    let (a, b) = (dir.path("a.mcap"), dir.path("b.mcap"));
    let sc = scenario("ch8-coupled.toml");
    let set = [
        "--set",
        "sim.duration_s=0.2",
        "--set",
        "initial.gap_m=0.0162",
        "--set",
        "controller.period_ticks=7",
        "--set",
        "controller.ki=5000",
        "--set",
        "latency.actuator_ticks=3",
    ];
    let mut x = vec![sc.as_str()];
    x.extend_from_slice(&set);
    let mut xa = x.clone();
    xa.extend_from_slice(&["--out", &a]);
    run_ok(&xa);
    let mut xb = x.clone();
    xb.extend_from_slice(&["--out", &b, "--transport", "inproc"]);
    run_ok(&xb);
    assert!(payloads(&a) == payloads(&b), "transports differ");
    let rec = Recording::read(Path::new(&a)).unwrap();
    let u = rec.decode::<VoltageMsg>(names::VOLTAGE).unwrap();
    assert_eq!(u.len(), 20_001);
    let mut changes = 0;
    for w in u.windows(2) {
        let k = w[1].header.tick;
        if k % 7 == 0 {
            changes += usize::from(w[1].voltage_v != w[0].voltage_v);
        } else {
            assert_eq!(w[1].voltage_v, w[0].voltage_v, "tick {k}: not held");
            assert_eq!(w[1].i_v, w[0].i_v, "tick {k}: integral part not held");
        }
    }
    assert!(
        changes > 20_000 / 7 - 5,
        "{changes} samples changed the output"
    );
    // The applied voltage (plant state) is the controller's of 3 ticks before.
    let samples = rec.samples().unwrap();
    // The tick engine gives the same gap at every sampled tick.
    let csv = dir.path("tick.csv");
    let mut xs = vec![
        "simulate",
        sc.as_str(),
        "--csv",
        csv.as_str(),
        "--sample-s",
        "1e-3",
    ];
    xs.extend_from_slice(&set);
    let out = emslev(&xs);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut rows = 0;
    for l in std::fs::read_to_string(&csv).unwrap().lines().skip(1) {
        let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        let k = (f[0] / 1e-5).round() as usize;
        assert_eq!(samples[k].gap_m, f[7], "tick {k}");
        assert_eq!(
            samples[k].voltage_v,
            u[k.saturating_sub(3)].voltage_v,
            "tick {k}"
        );
        rows += 1;
    }
    assert!(rows > 150);
    // The reference engine integrates a continuous controller: refused by name.
    let out = emslev(&[
        "simulate",
        &sc,
        "--engine",
        "reference",
        "--set",
        "controller.period_ticks=7",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("digital controller"));
    let out = emslev(&["simulate", &sc, "--set", "controller.period_ticks=0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("controller.period_ticks"));
}

/// `study delay` (tick-engine runs, bisected on whole ticks) against `analyze sampled` (the
/// discrete-time loop's eigenvalues): the same critical delay, and each run's growth rate is
/// ln ρ / T of its delay.
fn delay_agrees(sc: &str, set: &[&str], n: u64, growth_tol: f64) -> u64 {
    let mut args = vec!["study", "delay", sc, "--duration-s", "20"];
    let ps = format!("controller.period_ticks={n}");
    args.extend_from_slice(&["--set", &ps]);
    for s in set {
        args.extend_from_slice(&["--set", s]);
    }
    let study = emslev_json(&args);
    let crit = study["critical_delay_ticks"].as_u64().unwrap();
    assert_eq!(
        study["sampled_critical_delay_ticks"].as_u64(),
        Some(crit),
        "{study}"
    );
    let mut an = vec!["analyze", "sampled", sc];
    for s in set {
        an.extend_from_slice(&["--set", s]);
    }
    let nt = n.to_string();
    an.extend_from_slice(&["--period-ticks", &nt]);
    let a = emslev_json(&an);
    assert_eq!(a["critical_delay_ticks"].as_u64(), Some(crit), "{a}");
    assert_eq!(a["confirmed_by_eigenvalues"], true);
    // Growth rates of the stable runs, well away from the critical delay.
    let mut checked = 0;
    for r in study["growth_rate_per_delay"].as_array().unwrap() {
        let (d, g) = (r[0].as_u64().unwrap(), r[1].as_f64());
        let Some(g) = g else { continue };
        if d + 2 > crit {
            continue;
        }
        let dt = d.to_string();
        let mut x = an.clone();
        x.extend_from_slice(&["--delay-ticks", &dt]);
        let v = emslev_json(&x);
        let rate = v["equivalent_abscissa_per_s"].as_f64().unwrap();
        assert!(
            (rate - g).abs() < growth_tol,
            "delay {d}: runs grow at {g}, ln ρ / T = {rate}"
        );
        checked += 1;
    }
    assert!(checked >= 3, "{study}");
    crit
}

#[test]
fn sampled_analysis_is_the_critical_delay_of_the_tick_engine() {
    let ch6 = scenario("ch6-pd.toml");
    // Thesis gains at 10 kHz: 20 ticks (the 100 kHz tick alone: 25; continuous 24.74).
    assert_eq!(delay_agrees(&ch6, &[], 10, 0.01), 20);
    // Another parameter set, PID, a 7-tick controller.
    let other = [
        "vehicle.mass_kg=9000",
        "magnet.resistance_ohm=6",
        "magnet.turns=700",
        "controller.kd=20000",
        "controller.kp=12000",
        "controller.ki=2000",
    ];
    let c = delay_agrees(&ch6, &other, 7, 0.02);
    assert!(c > 0);
    // The coupled loop: plant and beam exchange one sample per tick; the analysis steps them
    // the same way.
    let ch8 = scenario("ch8-coupled.toml");
    let c8 = delay_agrees(&ch8, &[], 10, 0.03);
    assert_eq!(c8, 5);
}

#[test]
fn sampled_stable_range_brackets_decaying_and_growing_runs() {
    // 2 kHz (n = 50) shrinks the thesis's K_p range at K_d 28 000: its upper end, checked by
    // tick-engine runs 1 % inside (decays) and 1 % outside (grows).
    let ch6 = scenario("ch6-pd.toml");
    let a = emslev_json(&["analyze", "sampled", &ch6, "--period-ticks", "50"]);
    let hi = a["intervals"][0]["hi"]["kp"].as_f64().unwrap();
    let lo = a["intervals"][0]["lo"]["kp"].as_f64().unwrap();
    let cont_hi = a["continuous_intervals"][0]["hi"]["kp"].as_f64().unwrap();
    assert!(hi < 0.9 * cont_hi, "{hi} vs continuous {cont_hi}");
    assert!((lo - 16778.94).abs() < 0.1, "{lo}");
    for (kp, grows) in [(0.99 * hi, false), (1.01 * hi, true)] {
        let k = format!("controller.kp={kp}");
        let v = emslev_json(&[
            "study",
            "delay",
            &ch6,
            "--set",
            &k,
            "--set",
            "controller.period_ticks=50",
            "--duration-s",
            "20",
        ]);
        // The run with no injected delay is the first entry.
        let g0 = &v["growth_rate_per_delay"][0];
        assert_eq!(g0[0], 0);
        let g = g0[1].as_f64().unwrap_or(f64::INFINITY);
        assert_eq!(g > 0.0, grows, "K_p {kp}: growth {g}");
    }
}

/// A digital controller runs ahead of the plant between its samples (the lookahead its
/// period gives the links out of it); with a plant that ends between two samples (it falls
/// away, 2 ticks of sensor delay) the record is the same in the lookahead runner, the plain
/// lockstep and the threads.
#[test]
fn a_digital_controller_whose_plant_falls_away_records_the_same_in_every_runner() {
    let dir = TempDir::new("digital-end");
    let set = [
        "--set",
        "controller.kp=2000",
        "--set",
        "controller.period_ticks=7",
        "--set",
        "latency.sensor_ticks=2",
        "--set",
        "initial.gap_m=0.0153",
        "--set",
        "sim.duration_s=1",
        "--set",
        "sim.gap_limit_m=0.02",
    ];
    let mut recs = Vec::new();
    for (name, extra) in [
        ("ahead.mcap", &[][..]),
        ("plain.mcap", &["--no-lookahead"][..]),
        ("threads.mcap", &["--transport", "inproc"][..]),
    ] {
        let out = dir.path(name);
        let mut a: Vec<&str> = vec!["run"];
        a.extend_from_slice(&set);
        a.extend_from_slice(&["--out", &out, "--json"]);
        a.extend_from_slice(extra);
        // The run reports the fall (exit 0: an event is a result, not a failure).
        let o = emslev(&a);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        recs.push(out);
    }
    let p0 = payloads(&recs[0]);
    for r in &recs[1..] {
        assert!(payloads(r) == p0, "{r} differs from the lookahead run");
    }
    // The record ends with the plant (the recorder keeps every topic up to the plant's last
    // state); the controller's own end rule is the unit test's
    // (`a_sampled_input_is_needed_and_its_end_noticed_at_sampling_ticks_only`).
    let rec = Recording::read(Path::new(&recs[0])).unwrap();
    let states = rec.samples().unwrap();
    assert!(states.len() < 99_000, "the plant did not fall away");
    let u = rec.decode::<VoltageMsg>(names::VOLTAGE).unwrap();
    assert_eq!(u.len(), states.len());
}
