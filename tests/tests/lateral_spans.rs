#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 29: the spans' lateral bending (`guideway.lateral_modes`) under the guidance pair, as
//! a user runs it. A standing vehicle under a steady gust bends a simply supported span by the
//! beam's static formula (written out here, not the modes); a laterally stiff span gives the
//! rigid rails' sway; the record is the same in every runner and replays identically; bad keys
//! are refused by name with exit 2.

mod harness;
use emslev_cosim::msg::{names, LateralForceMsg, LateralRailMsg, Message, SwayStateMsg};
use emslev_cosim::Scenario;
use harness::*;

/// A four-magnet vehicle standing on one span with the lane switch's guidance pair (an eighth
/// of the body: the rails carry 32 times its forces), a PID that brings the offset from the
/// rails to 0, and a gust that blows from 0.1 s to the end.
const STANDING: &str = r#"
[model]
kind = "guideway"
force_switch = true

[vehicle]
mass_kg = 61200.0
magnets_m = [-7.5, -2.5, 2.5, 7.5]
speed_m_s = 0.0
entry_m = 15.0

[guideway]
layout = "simply-supported"
span_m = 30.0
spans = 1
modes = 5
lateral_modes = 8
lateral_damping_ratio = 0.05

[controller]
kp = 40000.0
kd = 56000.0

[guidance]
turns = 400.0
pole_area_m2 = 0.1
resistance_ohm = 4.0
gap_m = 0.012
bias_current_a = 20.0
mass_kg = 1912.5
kp = 16000.0
kd = 7000.0
ki = 300000.0
lev_pole_width_m = 0.06

[gust]
force_n = 1250.0
start_s = 0.1
duration_s = 100.0

[sim]
tick_s = 1e-5
duration_s = 8.0
"#;

/// `/guidance/rail`, `/guidance/force` and `/guidance/state` of one tick-engine run of `s`,
/// every tick.
fn lateral_series(s: &Scenario) -> (Vec<LateralRailMsg>, Vec<LateralForceMsg>, Vec<SwayStateMsg>) {
    emslev_fmu::register();
    let mut eng = emslev_cosim::models::engine(s, 0).unwrap();
    let g = eng.graph();
    let c = [
        names::GUIDANCE_RAIL,
        names::GUIDANCE_FORCE,
        names::GUIDANCE_STATE,
    ]
    .map(|t| g.channel(t).unwrap());
    let (mut r, mut f, mut y) = (Vec::new(), Vec::new(), Vec::new());
    while let Some(v) = eng.tick() {
        r.push(v.first(c[0]).and_then(LateralRailMsg::from_any).unwrap());
        f.push(v.first(c[1]).and_then(LateralForceMsg::from_any).unwrap());
        y.push(v.first(c[2]).and_then(SwayStateMsg::from_any).unwrap());
        if v.last {
            break;
        }
    }
    (r, f, y)
}

/// The static deflection at x of a simply supported span L of bending stiffness EI under the
/// point loads (a, P): P b x (L² − b² − x²)/(6 L EI) left of a, b = L − a (and mirrored).
fn beam_deflection(x: f64, loads: &[(f64, f64)], l: f64, ei: f64) -> f64 {
    loads
        .iter()
        .map(|&(a, p)| {
            let (x, a) = if x <= a { (x, a) } else { (l - x, l - a) };
            let b = l - a;
            p * b * x * (l * l - b * b - x * x) / (6.0 * l * ei)
        })
        .sum()
}

/// The steady state of a standing vehicle under the gust, for the bundled defaults and a set
/// of its own (a shorter, softer span given by EI, the vehicle off the middle, the gust the
/// other way, the pair a sixteenth of the body): the rails' deflection the pair sees is the
/// share-weighted mean of the beam formula under the reactions (every station a quarter of
/// 32 (or 16) times the pair's force), within 0.1 % (8 modes truncate the static series at
/// ~0.05 %; 0.01 % here); the offset from the rails is back at 0 (the integral), so the body stands where
/// the rails have bent to; the mid-span watch is the formula at L/2.
#[test]
fn a_standing_vehicle_under_a_gust_bends_the_span_by_the_beam_formula() {
    let cases: [(&str, Vec<String>); 2] = [
        ("thesis tube", vec![]),
        (
            "own",
            vec![
                "guideway.span_m=26.0".into(),
                "guideway.lateral_bending_stiffness_n_m2=2.5e10".into(),
                "vehicle.entry_m=14.0".into(),
                "gust.force_n=-9000.0".into(),
                "guidance.mass_kg=3825.0".into(),
                "guidance.kp=30000.0".into(),
                "guidance.kd=14000.0".into(),
                "guidance.ki=800000.0".into(),
            ],
        ),
    ];
    for (name, set) in cases {
        let s = Scenario::from_toml_str(STANDING, name, &set).unwrap();
        let (rail, force, sway) = lateral_series(&s);
        let g = &s.guideway;
        let (ei, _) = g.lateral_beam();
        let l = g.span_m;
        let gust = s.gust.as_ref().unwrap().force_n;
        let scale = s.vehicle.mass_kg / s.guidance.as_ref().unwrap().mass_kg.unwrap();
        let entry = s.vehicle.entry_m.unwrap();
        let places: Vec<f64> = s.vehicle.magnets_m.iter().map(|a| entry + a).collect();
        // Steady: the magnets hold the body against the gust, the rails feel the gust.
        let loads: Vec<(f64, f64)> = places.iter().map(|&x| (x, gust * scale / 4.0)).collect();
        let want = places
            .iter()
            .map(|&x| beam_deflection(x, &loads, l, ei) / 4.0)
            .sum::<f64>();
        let last = rail.last().unwrap();
        assert!(
            (last.deflection_m / want - 1.0).abs() < 1e-3,
            "{name}: rails {} vs beam {want}",
            last.deflection_m
        );
        let mid = beam_deflection(l / 2.0, &loads, l, ei);
        assert!(
            (last.watch_m / mid - 1.0).abs() < 1e-3,
            "{name}: mid-span {} vs {mid}",
            last.watch_m
        );
        let f = force.last().unwrap();
        let held = f.guidance_force_n + f.levitation_force_n;
        assert!((held / -gust - 1.0).abs() < 1e-3, "{name}: {f:?}");
        let y = sway.last().unwrap();
        assert!(y.offset_m.abs() < 1e-3 * want.abs(), "{name}: {y:?}");
        // Before the gust nothing moves: the rails straight, the body on them.
        assert_eq!(rail[5000].deflection_m, 0.0, "{name}");
        assert_eq!(sway[5000].offset_m, 0.0, "{name}");
    }
}

/// Least squares of `y` (samples at `t`) on the damped cosines and sines of the eigenvalues
/// `eig` (Im ≥ 0; a real one gives one exponential) and a constant: the rms residual over the
/// rms signal.
fn modal_fit_residual(t: &[f64], y: &[f64], eig: &[(f64, f64)]) -> f64 {
    let mut cols: Vec<Box<dyn Fn(f64) -> f64>> = vec![Box::new(|_| 1.0)];
    for &(re, im) in eig {
        cols.push(Box::new(move |t| (re * t).exp() * (im * t).cos()));
        if im > 0.0 {
            cols.push(Box::new(move |t| (re * t).exp() * (im * t).sin()));
        }
    }
    let t0 = t[0];
    let a = nalgebra::DMatrix::from_fn(t.len(), cols.len(), |r, c| cols[c](t[r] - t0));
    let b = nalgebra::DVector::from_column_slice(y);
    let c = a.clone().svd(true, true).solve(&b, 1e-14).unwrap();
    let r = &a * c - &b;
    let rms = |v: &nalgebra::DVector<f64>| (v.norm_squared() / v.len() as f64).sqrt();
    let mean = b.mean();
    rms(&r) / rms(&b.map(|x| x - mean))
}

/// The eigenvalues `analyze guidance --json` gives for the sway and the spans together are
/// those of the nonlinear co-simulation: after a small gust pulse (the body then stays within
/// 0.2 % of its gap), the tick engine's offset from the rails and the rails' deflection are, from
/// 0.2 s to 1.2 s, sums of those damped modes to 1 % rms; the uncoupled ones (the sway alone
/// and the bare span modes side by side) leave most of the signal unexplained. For the bundled
/// pair and a set of its own.
#[test]
fn the_coupled_spectrum_is_the_cosims_free_response() {
    let dir = TempDir::new("spans-spectrum");
    let sc = dir.path("standing.toml");
    std::fs::write(&sc, STANDING).unwrap();
    let cases: [(&str, Vec<&str>); 2] = [
        ("thesis tube", vec![]),
        (
            "own",
            vec![
                "guideway.span_m=24.0",
                "guideway.lateral_modes=4",
                "guideway.rail_lateral_offset_m=0.8",
                "guideway.lateral_damping_ratio=0.02",
                "vehicle.entry_m=9.0",
                "guidance.mass_kg=3825.0",
                "guidance.kp=30000.0",
                "guidance.kd=14000.0",
                "guidance.ki=800000.0",
            ],
        ),
    ];
    for (name, own) in cases {
        let mut set: Vec<String> = own.iter().map(|x| x.to_string()).collect();
        set.extend(
            [
                "gust.force_n=125.0",
                "gust.duration_s=0.02",
                "sim.duration_s=1.2",
            ]
            .map(String::from),
        );
        let mut args = vec!["analyze", "guidance", &sc];
        for x in &set {
            args.extend_from_slice(&["--set", x]);
        }
        let v = emslev_json(&args);
        let sp = &v["lateral_spans"];
        assert_eq!(sp["stable"], true, "{name}: {sp}");
        let eig = |key: &str| -> Vec<(f64, f64)> {
            sp[key]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| (c[0].as_f64().unwrap(), c[1].as_f64().unwrap()))
                .filter(|&(re, im)| im >= 0.0 && re > -1500.0)
                .collect()
        };
        let coupled = eig("eigenvalues");
        let mut apart = eig("sway_alone");
        apart.extend(eig("span_modes_alone"));
        let s = Scenario::from_toml_str(STANDING, name, &set).unwrap();
        let (rail, _, sway) = lateral_series(&s);
        let (from, to, step) = (20_000, 120_000, 10);
        let t: Vec<f64> = (from..=to).step_by(step).map(|k| k as f64 * 1e-5).collect();
        let e: Vec<f64> = (from..=to)
            .step_by(step)
            .map(|k| sway[k].offset_m)
            .collect();
        let w: Vec<f64> = (from..=to)
            .step_by(step)
            .map(|k| rail[k].deflection_m)
            .collect();
        let peak = e.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(
            peak > 1e-7 && peak < 0.002 * 0.012,
            "{name}: peak offset {peak}"
        );
        for (what, y) in [("offset", &e), ("rails", &w)] {
            let fit = modal_fit_residual(&t, y, &coupled);
            assert!(fit < 0.01, "{name}: {what} fits the coupled modes to {fit}");
            let off = modal_fit_residual(&t, y, &apart);
            assert!(
                off > 0.2,
                "{name}: {what} fits the uncoupled modes to {off}"
            );
        }
    }
}

/// A vehicle rolling at 50 m/s over four spans that bend sideways, pushed by a gust: every
/// controller its own process, threads and plain lockstep record the same bytes; the record
/// holds the tick engine's rails and forces sample for sample; the plant, the track and the
/// guidance controller re-driven from the record answer what they sent, `replay resim`
/// reproduces it; the summary names the rails' bending in the run and in `replay summary`,
/// the plot draws the lateral row, and `simulate` of rigid rails names none. Without `guideway.lateral_modes` the graph has neither topic.
#[test]
fn the_bending_spans_run_in_every_runner_and_replay_identically() {
    let dir = TempDir::new("spans-runners");
    let sc = dir.path("rolling.toml");
    std::fs::write(&sc, STANDING).unwrap();
    let set = [
        "--set",
        "vehicle.speed_m_s=50.0",
        "--set",
        "vehicle.entry_m=8.0",
        "--set",
        "guideway.spans=4",
        "--set",
        "gust.duration_s=0.1",
        "--set",
        "sim.duration_s=0.3",
    ];
    let runners: [(&str, &[&str]); 3] = [
        ("procs.mcap", &[]),
        ("threads.mcap", &["--transport", "inproc"]),
        ("plain.mcap", &["--no-lookahead"]),
    ];
    let mut recs = Vec::new();
    for (name, extra) in runners {
        let out = dir.path(name);
        let mut a: Vec<&str> = vec![&sc];
        a.extend_from_slice(&set);
        a.extend_from_slice(&["--out", &out]);
        a.extend_from_slice(extra);
        let v = run_ok(&a);
        assert_eq!(v["counts"][names::GUIDANCE_RAIL], 30_001, "{name}: {v}");
        let r = &v["summary"]["rails_lateral"];
        let w = r["max_deflection_m"].as_f64().unwrap();
        assert!(w > 1e-6 && w < 1e-3, "{name}: {r}");
        recs.push(out);
    }
    let p0 = payloads(&recs[0]);
    for r in &recs[1..] {
        assert!(payloads(r) == p0, "{r} differs from the process run");
    }
    let over: Vec<String> = set
        .iter()
        .skip(1)
        .step_by(2)
        .map(|x| x.to_string())
        .collect();
    let s = Scenario::from_toml_str(STANDING, "rolling", &over).unwrap();
    let (rail, force, _) = lateral_series(&s);
    let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&recs[0])).unwrap();
    assert_eq!(
        rec.decode::<LateralRailMsg>(names::GUIDANCE_RAIL).unwrap(),
        rail
    );
    assert_eq!(
        rec.decode::<LateralForceMsg>(names::GUIDANCE_FORCE)
            .unwrap(),
        force
    );
    for node in ["plant", "track", "guidance"] {
        let d = emslev_json(&["replay", "drive", &recs[0], "--node", node]);
        assert_eq!(d["identical"], true, "{node}: {d}");
    }
    let r = emslev_json(&["replay", "resim", &recs[0]]);
    assert_eq!(r["identical"], true, "{r}");
    let t = emslev(&["replay", "summary", &recs[0]]);
    let text = String::from_utf8_lossy(&t.stdout);
    assert!(
        text.contains("rails lateral      largest deflection"),
        "{text}"
    );
    // The plot of a guideway record with the sway has its fourth row (PNG height in IHDR).
    let png = dir.path("run.png");
    let o = emslev(&["plot", &recs[0], "--out", &png]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = std::fs::read(&png).unwrap();
    assert_eq!(&img[1..4], b"PNG");
    let height = u32::from_be_bytes(img[20..24].try_into().unwrap());
    assert_eq!(height, 40 + 4 * 387);
    // Rigid rails: no such topic, no such summary.
    let mut a: Vec<&str> = vec!["simulate", &sc];
    a.extend_from_slice(&set);
    a.extend_from_slice(&["--set", "guideway.lateral_modes=0"]);
    let v = emslev_json(&a);
    assert!(v["summary"].get("rails_lateral").is_none(), "{v}");
    let mut rigid = s.clone();
    rigid.guideway.lateral_modes = 0;
    let g = emslev_cosim::models::engine(&rigid, 0).unwrap();
    assert!(g.graph().channel(names::GUIDANCE_RAIL).is_none());
    assert!(g.graph().channel(names::GUIDANCE_FORCE).is_none());
}

/// Bad keys of the spans' lateral bending are refused by name with exit 2 before anything
/// starts, in `run`, `simulate`, `analyze guideway` and `analyze guidance`: a negative lateral
/// EI or rail offset, a damping ratio of 1, too many modes, lateral modes on a thesis model
/// (no spans) or without `[guidance]` (nothing loads them).
#[test]
fn bad_lateral_span_keys_are_refused_by_key() {
    let dir = TempDir::new("spans-refused");
    let sc = dir.path("standing.toml");
    std::fs::write(&sc, STANDING).unwrap();
    let alone = dir.path("alone.toml");
    std::fs::write(
        &alone,
        "[model]\nkind = \"guideway\"\n[guideway]\nlateral_modes = 3\n[sim]\nduration_s = 0.1\n",
    )
    .unwrap();
    let cases: [(&str, &[&str], &str); 6] = [
        (
            &sc,
            &["--set", "guideway.lateral_bending_stiffness_n_m2=-1e10"],
            "guideway.lateral_bending_stiffness_n_m2",
        ),
        (
            &sc,
            &["--set", "guideway.rail_lateral_offset_m=-0.5"],
            "guideway.rail_lateral_offset_m",
        ),
        (
            &sc,
            &["--set", "guideway.lateral_damping_ratio=1.0"],
            "guideway.lateral_damping_ratio",
        ),
        (
            &sc,
            &["--set", "guideway.lateral_modes=100000"],
            "guideway.lateral_modes",
        ),
        (
            &sc,
            &["--set", "model.kind=\"rigid\""],
            "guideway.lateral_modes",
        ),
        (&alone, &[], "guideway.lateral_modes"),
    ];
    for cmd in [
        &["run"][..],
        &["simulate"][..],
        &["analyze", "guideway"][..],
        &["analyze", "guidance"][..],
    ] {
        for (file, extra, key) in &cases {
            let mut a: Vec<&str> = cmd.to_vec();
            a.push(file);
            a.extend_from_slice(extra);
            let o = emslev(&a);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{a:?}: {err}");
            assert!(err.contains(key), "{a:?}: {err}");
        }
    }
}

/// The rigid limit: as the spans stiffen sideways (EI_z 10⁴ and 10⁵ times the tube's) the sway
/// converges on that of rails that do not bend (`lateral_modes = 0`) as 1/EI_z: the largest
/// tick-for-tick difference of the offset falls tenfold (within 2 %; 10.05 here) and is below
/// 10⁻³ of the largest offset at 10⁵; the rails' deflection falls with it. (Much stiffer, the
/// first lateral mode passes a tenth of the tick rate and the force held over a tick no longer
/// resolves it: docs/LATERAL-MODEL.md.)
#[test]
fn laterally_stiff_spans_give_the_rigid_rails_sway() {
    let run = |extra: &str| {
        Scenario::from_toml_str(
            STANDING,
            extra,
            &["sim.duration_s=1.0".to_string(), extra.to_string()],
        )
        .unwrap()
    };
    let b: Vec<SwayStateMsg> =
        engine_series(&run("guideway.lateral_modes=0"), names::GUIDANCE_STATE);
    let peak = b.iter().fold(0.0f64, |m, x| m.max(x.offset_m.abs()));
    assert!(peak > 1e-5, "{peak}");
    let apart = |ei: f64| -> (f64, f64) {
        let (rail, _, a) = lateral_series(&run(&format!(
            "guideway.lateral_bending_stiffness_n_m2={ei:e}"
        )));
        assert_eq!(a.len(), b.len());
        let bent = rail.iter().fold(0.0f64, |m, x| m.max(x.deflection_m.abs()));
        let d = a
            .iter()
            .zip(&b)
            .fold(0.0f64, |m, (x, y)| m.max((x.offset_m - y.offset_m).abs()));
        (d, bent)
    };
    let (d5, w5) = apart(6.5e14);
    let (d6, w6) = apart(6.5e15);
    assert!(d6 > 0.0 && d6 < 1e-3 * peak, "{d6} vs {peak}");
    assert!((d5 / d6 / 10.0 - 1.0).abs() < 0.02, "{d5} then {d6}");
    assert!((w5 / w6 / 10.0 - 1.0).abs() < 0.02, "{w5} then {w6}");
}
