#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 29: the body's yaw between several guidance pairs (`guidance.pairs_at_m`), run as a
//! user runs it. scenarios/yaw-curve.toml through a lane switch in its curve as processes (each
//! pair's controller its own process) and as threads, equal to the tick engine byte for byte
//! and replayed identically; in the record, every pair sees its own rails: the switch reaches
//! the front pair 18 m before the rear one, and the pairs' offsets differ by 18 ψ less the
//! curve's versine at their places, integrated here by quadrature of κ (not the closed form the
//! code uses). `analyze guidance`'s sway and yaw loops against one pair's analysis. Bad keys
//! refused by name, exit 2, in every command that reads them.

mod harness;
use emslev_cosim::log::Recording;
use emslev_cosim::msg::{names, SwayStateMsg, YawStateMsg};
use emslev_cosim::Scenario;
use harness::*;

/// yaw-curve.toml with a lane switch on its arc: the right rail gone over [150, 190) m, the
/// right coils off from 120 m to 210 m, 2 s at 100 m/s.
fn switch_scenario(dir: &TempDir) -> String {
    let text = std::fs::read_to_string(scenario("yaw-curve.toml")).unwrap();
    let text = text.replace("duration_s = 5.0", "duration_s = 2.0");
    let p = dir.path("yaw-switch.toml");
    std::fs::write(
        &p,
        format!(
            "{text}\n[switch]\nat_m = 150.0\nlength_m = 40.0\nfollow = \"left\"\noff_lead_m = 30.0\non_lag_m = 20.0\n"
        ),
    )
    .unwrap();
    p
}

/// ∫₀ˣ (x − u) κ(s + u) du by composite Simpson over 20 000 panels, κ from the curve's
/// definition (linear over the transitions, 1/R on the arc).
fn versine(c: &emslev_cosim::scenario::CurveSection, s: f64, x: f64) -> f64 {
    let kappa = |z: f64| {
        let u = z - c.entry_m;
        let share = if u <= 0.0 || u >= c.length_m {
            0.0
        } else if u < c.transition_m {
            u / c.transition_m
        } else if u > c.length_m - c.transition_m {
            (c.length_m - u) / c.transition_m
        } else {
            1.0
        };
        share / c.radius_m
    };
    let n = 20_000;
    let h = x / n as f64;
    let f = |u: f64| (x - u) * kappa(s + u);
    let mut sum = f(0.0) + f(x);
    for k in 1..n {
        sum += if k % 2 == 1 { 4.0 } else { 2.0 } * f(k as f64 * h);
    }
    sum * h / 3.0
}

#[test]
fn several_pairs_run_as_processes_follow_their_own_rails_and_replay_identically() {
    let dir = TempDir::new("yaw-switch");
    let sc = switch_scenario(&dir);
    let cmds = emslev(&["run", &sc, "--print-commands"]);
    let text = String::from_utf8_lossy(&cmds.stdout);
    assert_eq!(
        text.lines()
            .filter(|l| l.starts_with("guidance-node"))
            .count(),
        2,
        "{text}"
    );
    let mut recs = Vec::new();
    for (out, v) in processes_and_threads(&dir, &sc) {
        let w = &v["summary"]["sway"];
        let gap = w["min_lateral_gap_m"].as_f64().unwrap();
        assert!(gap > 0.006 && gap < 0.012, "{out}: {w}");
        assert!(
            v["summary"]["yaw"]["peak_yaw_rad"].as_f64().unwrap() > 1e-5,
            "{v}"
        );
        recs.push(out);
    }
    let s = Scenario::load(Some(std::path::Path::new(&sc)), &[]).unwrap();
    let rec = Recording::read(std::path::Path::new(&recs[0])).unwrap();
    let (rear, front) = (pair_states(&rec, 1), pair_states(&rec, 2));
    let yaw = rec.decode::<YawStateMsg>(names::GUIDANCE_YAW).unwrap();
    assert!(
        rec.decode::<SwayStateMsg>(names::GUIDANCE_STATE).is_err() || {
            rec.decode::<SwayStateMsg>(names::GUIDANCE_STATE)
                .unwrap()
                .is_empty()
        }
    );
    for (topic, got) in [
        (names::guidance(1, "state"), &rear),
        (names::guidance(2, "state"), &front),
    ] {
        let engine = engine_series::<SwayStateMsg>(&s, &topic);
        assert_eq!(got.len(), engine.len());
        for (a, b) in got.iter().zip(&engine) {
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "{topic}");
        }
    }
    // 10 µs ticks at 100 m/s: s = k/1000 m. The right rail is gone for s + x_p in [150, 190):
    // the front pair (x = +9) over ticks [141 000, 181 000), the rear (−9) over [159 000,
    // 199 000); its coils off for s + x_p in [120, 210).
    let c = s.curve.clone().unwrap();
    let mut checked = 0;
    for k in (0..yaw.len()).step_by(499) {
        let sk = k as f64 / 1000.0;
        for (x, q) in [(-9.0, &rear[k]), (9.0, &front[k])] {
            let absent = (150.0..190.0).contains(&(sk + x));
            assert_eq!(q.gap_right_m.is_nan(), absent, "tick {k}, pair at {x}");
            assert!(q.gap_left_m.is_finite(), "tick {k}");
        }
        // e_p = y + x_p ψ − ρ_p with ρ_p = −versine(s, x_p): the difference of the two.
        let want = 18.0 * yaw[k].yaw_rad + versine(&c, sk, 9.0) - versine(&c, sk, -9.0);
        let got = front[k].offset_m - rear[k].offset_m;
        assert!((got - want).abs() < 1e-10, "tick {k}: {got} vs {want}");
        let m = 9.0 * (front[k].force_n - rear[k].force_n);
        assert!((yaw[k].moment_n_m - m).abs() <= 1e-9 * m.abs().max(1.0));
        checked += 1;
    }
    assert!(checked > 300);
    // In the clothoid the versine at the two ends differs by κ' x³/3 = 0.61 mm: the pairs disagree.
    let k = 100_000; // s = 100 m, half way up the entry transition
    assert!(
        (front[k].offset_m - rear[k].offset_m - 18.0 * yaw[k].yaw_rad).abs() > 2e-4,
        "{:?} {:?}",
        front[k],
        rear[k]
    );
    for node in ["plant", "guidance/1", "guidance/2", "controller"] {
        let d = emslev_json(&["replay", "drive", &recs[0], "--node", node]);
        assert_eq!(d["identical"], true, "{node}: {d}");
    }
    let r = emslev_json(&["replay", "resim", &recs[0]]);
    assert_eq!(r["identical"], true, "{r}");
    let sum = emslev_json(&["replay", "summary", &recs[0]]);
    let again = |k: &str| sum["metrics"]["yaw"][k].as_f64().unwrap();
    let peak = yaw.iter().map(|y| y.yaw_rad.abs()).fold(0.0, f64::max);
    assert_eq!(again("peak_yaw_rad"), peak);
}

/// Pair p's recorded states.
fn pair_states(rec: &Recording, p: usize) -> Vec<SwayStateMsg> {
    rec.decode::<SwayStateMsg>(&names::guidance(p, "state"))
        .unwrap()
}

/// `emslev analyze guidance SC` with the steady state on a 4 km arc at 360 km/h.
fn arc_analysis(sc: &str) -> serde_json::Value {
    emslev_json(&[
        "analyze",
        "guidance",
        sc,
        "--speed-km-h",
        "360",
        "--radius-m",
        "4000",
    ])
}

#[test]
fn analyze_guidance_splits_symmetric_pairs_into_one_pairs_sway_and_yaw() {
    let sc = scenario("yaw-curve.toml");
    let v = arc_analysis(&sc);
    let y = &v["yaw"];
    assert_eq!(y["symmetric"], true, "{y}");
    assert_eq!(y["stable"], true, "{y}");
    let eq_mass = y["yaw_equivalent_mass_kg"].as_f64().unwrap();
    assert!((eq_mass - 796_875.0 / 162.0).abs() < 1e-9, "{y}");
    // One pair guiding half the body, and one guiding I/Σx², by the single pair's analysis.
    let one = |m: f64| -> Vec<(f64, f64)> {
        let m = format!("guidance.mass_kg={m}");
        let w = emslev_json(&[
            "analyze",
            "guidance",
            &scenario("lateral-curve.toml"),
            "--set",
            &m,
        ]);
        let mut e: Vec<(f64, f64)> = w["eigenvalues"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| (c[0].as_f64().unwrap(), c[1].as_f64().unwrap()))
            .collect();
        e.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        e
    };
    let mut want = one(7_650.0);
    want.extend(one(eq_mass));
    want.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut got: Vec<(f64, f64)> = y["eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c[0].as_f64().unwrap(), c[1].as_f64().unwrap()))
        .collect();
    got.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    assert_eq!(got.len(), want.len());
    for (a, b) in got.iter().zip(&want) {
        assert!(
            (a.0 - b.0).abs() + (a.1 - b.1).abs() < 1e-5 * (b.0.hypot(b.1)).max(1.0),
            "{got:?} vs {want:?}"
        );
    }
    // On the arc the two pairs sit at one pair's steady offset (the body between, 8 mm inside
    // the tangent: x²/2R = 10.1 mm less the offset).
    let single = emslev_json(&[
        "analyze",
        "guidance",
        &scenario("lateral-curve.toml"),
        "--set",
        "guidance.mass_kg=7650",
        "--speed-km-h",
        "360",
        "--radius-m",
        "4000",
    ]);
    let off = single["curve"]["offset_m"].as_f64().unwrap();
    let st = &y["steady_curve"];
    for e in st["pair_offsets_m"].as_array().unwrap() {
        assert!((e.as_f64().unwrap() - off).abs() < 1e-9, "{st} vs {off}");
    }
    let centre = st["centre_offset_m"].as_f64().unwrap();
    assert!((centre - (off - 81.0 / 8000.0)).abs() < 1e-9, "{st}");
}

#[test]
fn bad_pairs_are_refused_by_key_in_every_command() {
    let sc = scenario("yaw-curve.toml");
    let cases: [(&[&str], &str); 5] = [
        (
            &["--set", "guidance.pairs_at_m=[3.0]"],
            "guidance.pairs_at_m",
        ),
        (
            &["--set", "guidance.pairs_at_m=[3.0, 3.0]"],
            "guidance.pairs_at_m",
        ),
        (
            &["--set", "guidance.pairs_at_m=[-3.0, nan]"],
            "guidance.pairs_at_m",
        ),
        (
            &["--set", "guidance.yaw_inertia_kg_m2=-5.0"],
            "guidance.yaw_inertia_kg_m2",
        ),
        (&["--set", "gust.lever_m=inf"], "gust.lever_m"),
    ];
    for cmd in [
        &["run"][..],
        &["simulate"][..],
        &["study", "curve"][..],
        &["analyze", "guidance"][..],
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
    // A yaw inertia without pairs; pairs with the spans' lateral bending.
    let o = emslev(&[
        "simulate",
        &scenario("lateral-curve.toml"),
        "--set",
        "guidance.yaw_inertia_kg_m2=1e5",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("guidance.pairs_at_m"), "{err}");
    let o = emslev(&[
        "simulate",
        &scenario("lateral-spans.toml"),
        "--set",
        "guidance.pairs_at_m=[-5.0, 5.0]",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("guideway.lateral_modes"), "{err}");
}

#[test]
fn with_the_levitation_pull_the_pairs_body_runs_alike_everywhere_and_settles_as_analysed() {
    // yaw-curve.toml with the levitation magnet's lateral pull (48 mm poles): heave and the
    // pairs' sway and yaw on one body. As processes and in the tick engine byte for byte; every
    // pair reports its share of the pull; on the arc the body's centre sits where `analyze
    // guidance` puts it (Newton on the force and moment balance with the pull, a separate
    // code path from the stepped body).
    let dir = TempDir::new("yaw-lev");
    let text = std::fs::read_to_string(scenario("yaw-curve.toml")).unwrap();
    let sc = dir.path("yaw-lev.toml");
    std::fs::write(
        &sc,
        text.replace("[guidance]\n", "[guidance]\nlev_pole_width_m = 0.048\n"),
    )
    .unwrap();
    let out = dir.path("lev.mcap");
    // As processes through the gust (0.1–0.3 s), against the tick engine.
    let v = run_ok(&[&sc, "--out", &out, "--set", "sim.duration_s=0.6"]);
    assert_eq!(v["summary"]["events"].as_array().unwrap().len(), 0, "{v}");
    let load = |d: &str| {
        Scenario::load(
            Some(std::path::Path::new(&sc)),
            &[format!("sim.duration_s={d}")],
        )
        .unwrap()
    };
    let s = load("0.6");
    let rec = Recording::read(std::path::Path::new(&out)).unwrap();
    let yaw = rec.decode::<YawStateMsg>(names::GUIDANCE_YAW).unwrap();
    let engine = engine_series::<YawStateMsg>(&s, names::GUIDANCE_YAW);
    assert_eq!(yaw.len(), engine.len());
    for (a, b) in yaw.iter().zip(&engine) {
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }
    let (rear, front) = (pair_states(&rec, 1), pair_states(&rec, 2));
    let mut pulled = 0.0f64;
    for (a, b) in rear.iter().zip(&front) {
        assert_eq!(a.levitation_force_n, b.levitation_force_n);
        pulled = pulled.max(a.levitation_force_n.abs());
    }
    assert!(pulled > 10.0, "{pulled}");
    let d = emslev_json(&["replay", "drive", &out, "--node", "plant"]);
    assert_eq!(d["identical"], true, "{d}");
    // Mid-arc (s = 250 m at 100 m/s): the centre against the steady state on a 4 km arc.
    let a = arc_analysis(&sc);
    let want = a["yaw"]["steady_curve"]["centre_offset_m"]
        .as_f64()
        .unwrap();
    let bare = arc_analysis(&scenario("yaw-curve.toml"))["yaw"]["steady_curve"]["centre_offset_m"]
        .as_f64()
        .unwrap();
    let got = engine_series::<YawStateMsg>(&load("2.5"), names::GUIDANCE_YAW)[250_000].offset_m;
    assert!((got - want).abs() < 0.02 * want.abs(), "{got} vs {want}");
    // The pull holds the centre nearer its rail than the pairs alone do.
    assert!(want.abs() < bare.abs() - 1e-4, "{want} vs {bare}");
}
