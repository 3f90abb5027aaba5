#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 29: the guideway body's roll (`vehicle.magnets_lateral_m`) and the guidance forces
//! that roll it (`guidance.roll_height_m`), run as a user runs it. scenarios/roll-curve.toml
//! on its curve as processes (each of the eight magnets' controllers and the guidance
//! controller its own process) and as threads, equal to the tick engine byte for byte and
//! replayed identically, the roll moment in the record the guidance force it was made of. A
//! standing body under a steady lateral push settles at the roll the static balance written
//! out here gives (each magnet's closed-loop stiffness from MODEL.md's force law and coil at
//! rest under the PD law); without the coupling the body does not roll at all. Bad keys
//! refused by name, exit 2, in every command that reads them.

mod harness;
use emslev_cosim::log::Recording;
use emslev_cosim::msg::{names, RollStateMsg, SwayStateMsg};
use emslev_cosim::Scenario;
use harness::*;

/// roll-curve.toml with its curve from the start, entered by a 5 m clothoid (the arc from
/// 0.18 s on), 0.35 s, its coils on an ideal supply (no choppers: 12 processes, not 20).
fn on_the_curve(dir: &TempDir) -> String {
    let text = std::fs::read_to_string(scenario("roll-curve.toml")).unwrap();
    let text = text
        .replace("[actuator]\nsupply_v = 3000.0\n", "")
        .replace("duration_s = 4.0", "duration_s = 0.35")
        .replace("transition_m = 30.0", "transition_m = 5.0")
        .replace("entry_m = 10.0", "entry_m = 0.0");
    let p = dir.path("roll-on-curve.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn a_rolling_body_runs_as_processes_equal_to_threads_and_the_engine_and_replays_identically() {
    let dir = TempDir::new("roll-curve");
    let sc = on_the_curve(&dir);
    let cmds = emslev(&["run", &sc, "--print-commands"]);
    let text = String::from_utf8_lossy(&cmds.stdout);
    assert_eq!(
        text.lines()
            .filter(|l| l.starts_with("controller-node"))
            .count(),
        8,
        "{text}"
    );
    let mut recs = Vec::new();
    for (out, v) in processes_and_threads(&dir, &sc) {
        let r = &v["summary"]["roll"];
        assert!(r["peak_roll_rad"].as_f64().unwrap() > 1e-5, "{v}");
        recs.push(out);
    }
    let s = Scenario::load(Some(std::path::Path::new(&sc)), &[]).unwrap();
    let rec = Recording::read(std::path::Path::new(&recs[0])).unwrap();
    let roll = rec.decode::<RollStateMsg>(names::VEHICLE_ROLL).unwrap();
    let sway = rec.decode::<SwayStateMsg>(names::GUIDANCE_STATE).unwrap();
    let engine = engine_series::<RollStateMsg>(&s, names::VEHICLE_ROLL);
    assert_eq!(roll.len(), engine.len());
    for (a, b) in roll.iter().zip(&engine) {
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }
    // The guidance pair 0.5 m above the centre of mass, standing for 61 200 / 7 650 = 8 pairs:
    // the roll moment of tick k is h · 8 · F_y of tick k; the magnets' moment is −Σ b_j F_j of
    // the record's own forces.
    assert_eq!(roll.len(), sway.len());
    let forces: Vec<Vec<emslev_cosim::msg::ForceMsg>> = (1..=8)
        .map(|j| rec.decode(&names::magnet(j, "force")).unwrap())
        .collect();
    let b = [-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0];
    let mut pushed = 0.0f64;
    for (k, (r, y)) in roll.iter().zip(&sway).enumerate() {
        let want = 0.5 * 8.0 * y.force_n;
        assert!(
            (r.guidance_moment_n_m - want).abs() <= 1e-12 * want.abs().max(1.0),
            "tick {k}: {} vs {want}",
            r.guidance_moment_n_m
        );
        let m: f64 = -(0..8).map(|j| b[j] * forces[j][k].force_n).sum::<f64>();
        assert!(
            (r.magnets_moment_n_m - m).abs() <= 1e-9 * m.abs().max(1.0),
            "tick {k}"
        );
        pushed = pushed.max(want.abs());
    }
    // On the arc the pair carries an eighth of M a_unc (0.559 m/s²): ~17 kN·m of roll moment.
    assert!(pushed > 1.0e4, "{pushed}");
    for node in ["plant", "guidance", "controller/1", "controller/8"] {
        let d = emslev_json(&["replay", "drive", &recs[0], "--node", node]);
        assert_eq!(d["identical"], true, "{node}: {d}");
    }
    let r = emslev_json(&["replay", "resim", &recs[0]]);
    assert_eq!(r["identical"], true, "{r}");
    let sum = emslev_json(&["replay", "summary", &recs[0]]);
    let peak = roll.iter().map(|r| r.roll_rad.abs()).fold(0.0, f64::max);
    assert_eq!(
        sum["metrics"]["roll"]["peak_roll_rad"].as_f64().unwrap(),
        peak
    );
}

#[test]
fn a_steady_push_on_a_standing_body_rolls_it_by_the_static_balance() {
    let dir = TempDir::new("roll-steady");
    let text = std::fs::read_to_string(scenario("roll-curve.toml")).unwrap();
    let p = dir.path("roll-steady.toml");
    // A 4 kN push toward the right rail on the pair's share of the body, from 0.05 s on.
    std::fs::write(
        &p,
        format!("{text}\n[gust]\nforce_n = 4000.0\nstart_s = 0.05\nduration_s = 100.0\n"),
    )
    .unwrap();
    let v = emslev_json(&[
        "simulate",
        &p,
        "--engine",
        "tick",
        "--set",
        "vehicle.speed_m_s=0",
        "--set",
        "irregularity.kind=none",
        "--set",
        "sim.duration_s=8",
        // (The statics do not depend on the step: 20 µs ticks halve the run.)
        "--set",
        "sim.tick_s=2e-5",
    ]);
    // At rest the pair's force balances the push, F = −4 kN, on each of the body's 8 pairs; the
    // moment h · 8 · F rolls the body until the magnets' forces balance it. Each magnet's
    // static closed-loop stiffness: with di/dt = 0 the coil carries i = u/R under
    // u = u₀ + K_p (δ − δ₀), and F = C i²/δ² gives dF/dδ = −2F₀/δ₀ + (2F₀/i₀) K_p/R, so
    // k_s = 2F₀ (K_p/(R i₀) − 1/δ₀); magnet j's gap opens by b_j φ: Σ b_j² k_s φ = h · 8 · F.
    let (turns, area, r, d0, kp) = (800.0, 0.125, 4.855, 0.015, 20_000.0);
    let c = 4.0e-7 * std::f64::consts::PI * turns * turns * area / 4.0;
    let f0 = 61_200.0 * 9.81 / 8.0;
    let i0 = d0 * (f0 / c).sqrt();
    let ks = 2.0 * f0 * (kp / (r * i0) - 1.0 / d0);
    let want = 0.5 * 8.0 * -4000.0 / (8.0 * ks);
    let got = v["roll"]["end_roll_rad"].as_f64().unwrap();
    assert!(
        (got - want).abs() < 0.01 * want.abs(),
        "{got} rad vs {want} rad: {v}"
    );
    assert!(want < -1e-4, "{want}");
}

#[test]
fn without_the_guidance_coupling_the_body_does_not_roll_at_all() {
    // The random rail lies under both sides alike: heave and pitch move, the roll stays 0.
    let v = emslev_json(&[
        "simulate",
        &scenario("roll-curve.toml"),
        "--engine",
        "tick",
        "--set",
        "guidance.roll_height_m=0",
        "--set",
        "sim.duration_s=1",
    ]);
    assert_eq!(v["roll"]["peak_roll_rad"].as_f64().unwrap(), 0.0, "{v}");
    assert_eq!(v["roll"]["peak_roll_rate_rad_s"].as_f64().unwrap(), 0.0);
    assert!(v["max_gap_deviation_m"].as_f64().unwrap() > 1e-4, "{v}");
}

#[test]
fn bad_roll_keys_are_refused_by_key_in_every_command() {
    let sc = scenario("roll-curve.toml");
    let cases: [(&[&str], &str); 6] = [
        (
            &["--set", "vehicle.magnets_lateral_m=[1.0]"],
            "vehicle.magnets_lateral_m",
        ),
        (
            &[
                "--set",
                "vehicle.magnets_lateral_m=[0, 0, 0, 0, 0, 0, 0, 0]",
            ],
            "vehicle.magnets_lateral_m",
        ),
        (
            // Three magnets on the right, one on the left at the rear station: it would roll.
            &[
                "--set",
                "vehicle.magnets_lateral_m=[1, 1, -1, 1, -1, 1, -1, 1]",
            ],
            "vehicle.magnets_lateral_m",
        ),
        (
            &["--set", "vehicle.roll_inertia_kg_m2=-5.0"],
            "vehicle.roll_inertia_kg_m2",
        ),
        (
            &["--set", "guidance.roll_height_m=nan"],
            "guidance.roll_height_m",
        ),
        (
            &["--set", "guidance.lev_pole_width_m=0.06"],
            "guidance.lev_pole_width_m",
        ),
    ];
    for cmd in [
        &["run"][..],
        &["simulate"][..],
        &["analyze", "standing"][..],
        &["study", "speed"][..],
    ] {
        for (extra, key) in &cases {
            let mut a: Vec<&str> = cmd.to_vec();
            a.push(&sc);
            a.extend_from_slice(extra);
            let o = emslev(&a);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{a:?}: {err}");
            assert!(err.contains(key), "{a:?}: {err}");
        }
    }
    // A rolling body of modules; the thesis's one mass; a guidance height on a body that
    // does not roll.
    for (sc, set, key) in [
        (
            "lateral-spans.toml",
            "vehicle.magnets_lateral_m=[-1, 1, -1, 1, -1, 1, -1, 1]",
            "vehicle.magnets_lateral_m",
        ),
        (
            "ch6-pd.toml",
            "vehicle.magnets_lateral_m=[-1, 1, -1, 1]",
            "vehicle.magnets_lateral_m",
        ),
        (
            "lateral-spans.toml",
            "guidance.roll_height_m=0.5",
            "guidance.roll_height_m",
        ),
    ] {
        let o = emslev(&["simulate", &scenario(sc), "--set", set]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{sc} {set}: {err}");
        assert!(err.contains(key), "{sc} {set}: {err}");
    }
}
