#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 30 (first part): Timoshenko spans (`guideway.theory = "timoshenko"`) as a user runs
//! them. `analyze guideway` against the frequency equation and Cowper's κ written out here for
//! a tube that is not the thesis's; `study moving-load` against the moving-force series over the
//! Timoshenko modes; the vehicle over continuous Timoshenko beams as processes, as threads and
//! in the tick engine, identical byte for byte and replayed identically; bad keys refused by
//! name, exit 2, in every command that reads a scenario.

mod harness;
use emslev_cosim::log::Recording;
use emslev_cosim::Scenario;
use harness::*;
use std::f64::consts::PI;

/// Another tube: r 1.2 m, wall 0.015 m, rails 0.2 × 0.08 m at 0.6 m, ν 0.28, 18 m spans.
const TUBE: [&str; 8] = [
    "guideway.tube_inner_radius_m=1.2",
    "guideway.tube_wall_m=0.015",
    "guideway.rail_width_m=0.2",
    "guideway.rail_height_m=0.08",
    "guideway.rail_offset_m=0.6",
    "guideway.poisson_ratio=0.28",
    "guideway.span_m=18",
    "guideway.theory=\"timoshenko\"",
];

/// (EI, m', S = κGA_tube, ρI) of TUBE, from the section formulas and Cowper's thin tube.
fn tube() -> (f64, f64, f64, f64) {
    let (r, t, b, h, d, nu) = (1.2f64, 0.015f64, 0.2f64, 0.08f64, 0.6f64, 0.28f64);
    let a_tube = PI * ((r + t).powi(2) - r * r);
    let i = PI / 4.0 * ((r + t).powi(4) - r.powi(4)) + 2.0 * (b * h.powi(3) / 12.0 + b * h * d * d);
    let kappa = 2.0 * (1.0 + nu) / (4.0 + 3.0 * nu);
    let g = 210e9 / (2.0 * (1.0 + nu));
    (
        210e9 * i,
        7800.0 * (a_tube + 2.0 * b * h),
        kappa * g * a_tube,
        7800.0 * i,
    )
}

/// The bending branch of (m'J'/S) ω⁴ − (J'k² + m'EIk²/S + m') ω² + EIk⁴ = 0, k = nπ/L, and
/// the modal mass (L/2)(m' + J'Ψ²) of w = sin kx  [rad/s, kg].
fn timoshenko(n: usize, l: f64) -> (f64, f64) {
    let (ei, m, s, j) = tube();
    let k = n as f64 * PI / l;
    let (a, b, c) = (
        m * j / s,
        j * k * k + m * ei * k * k / s + m,
        ei * k.powi(4),
    );
    let w2 = (b - (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
    let psi = (s * k * k - m * w2) / (s * k);
    (w2.sqrt(), l / 2.0 * (m + j * psi * psi))
}

fn with_tube(args: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    for t in TUBE {
        a.push("--set".into());
        a.push(t.into());
    }
    a
}

#[test]
fn analyze_guideway_prints_both_theories_and_where_shear_matters() {
    let a = with_tube(&[
        "analyze",
        "guideway",
        "--set",
        "guideway.modes=4",
        "--set",
        "guideway.layout=\"continuous\"",
        "--set",
        "guideway.spans_per_beam=3",
    ]);
    let v = emslev_json(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(v["theory"], "timoshenko");
    let tm = &v["timoshenko"];
    let (ei, m, s, j) = tube();
    let close = |got: f64, want: f64, what: &str| {
        assert!((got / want - 1.0).abs() < 1e-9, "{what}: {got} vs {want}")
    };
    close(tm["shear_stiffness_n"].as_f64().unwrap(), s, "κGA");
    close(tm["rotary_inertia_kg_m"].as_f64().unwrap(), j, "ρI");
    close(
        tm["cutoff_hz"].as_f64().unwrap(),
        (s / j).sqrt() / (2.0 * PI),
        "cutoff",
    );
    let bend = tm["simply_supported_bending_hz"].as_array().unwrap();
    let eb = v["simply_supported_hz"].as_array().unwrap();
    for n in 1..=4 {
        let want = timoshenko(n, 18.0).0 / (2.0 * PI);
        close(bend[n - 1].as_f64().unwrap(), want, &format!("mode {n}"));
        let e = (n as f64 * PI / 18.0).powi(2) * (ei / m).sqrt() / (2.0 * PI);
        close(eb[n - 1].as_f64().unwrap(), e, "Euler–Bernoulli");
        assert!(want < e);
    }
    // Three continuous spans: the first is the span's; all twelve below the cutoff.
    let cont = tm["continuous_hz"].as_array().unwrap();
    assert_eq!(cont.len(), 12);
    assert!((cont[0].as_f64().unwrap() / bend[0].as_f64().unwrap() - 1.0).abs() < 1e-8);
    // At the printed span lengths the first mode is 1 % and 5 % under Euler–Bernoulli's.
    for (key, f) in [
        ("span_below_which_1pct_m", 0.01),
        ("span_below_which_5pct_m", 0.05),
    ] {
        let l = tm[key].as_f64().unwrap();
        let eb1 = (PI / l).powi(2) * (ei / m).sqrt();
        let r = timoshenko(1, l).0 / eb1;
        assert!((1.0 - r - f).abs() < 1e-8, "{key}: L {l} gives {r}");
    }
    // The critical speeds are the Timoshenko span's: 2 f₁ L.
    let v1 = v["critical_speeds_m_s"][0].as_f64().unwrap();
    close(v1, 2.0 * bend[0].as_f64().unwrap() * 18.0, "v₁");
}

/// A constant force crossing a simply supported Timoshenko span, undamped: the series over its
/// modes w(L/2, t) = Σ F/(M_n(ω_n² − (nΩ)²)) [sin nΩt − (nΩ/ω_n) sin ω_n t] sin(nπ/2),
/// Ω = πv/L (Frýba's ch. 1 solution with the Timoshenko ω_n and M_n), summed here.
#[test]
fn study_moving_load_follows_the_timoshenko_series() {
    let modes = 4;
    let a = with_tube(&[
        "study",
        "moving-load",
        "--set",
        "guideway.modes=4",
        "--set",
        "guideway.damping_ratio=0",
        "--speed-kmh",
        "300:1500:3",
        "--step-s",
        "2e-6",
    ]);
    let v = emslev_json(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(v["theory"], "timoshenko");
    let f = v["force_n"].as_f64().unwrap();
    let l = 18.0;
    for p in v["points"].as_array().unwrap() {
        let speed = p["speed_m_s"].as_f64().unwrap();
        let big = PI * speed / l;
        let t_end = l / speed;
        // On the span the forced series; after it the free vibration from where it left off,
        // for one period of the first mode (as the study watches).
        let period = 2.0 * PI / timoshenko(1, l).0;
        let mut max = 0.0f64;
        for i in 0..=40_000 {
            let t = (t_end + period) * i as f64 / 40_000.0;
            let w: f64 = (1..=modes)
                .map(|n| {
                    let (wn, mn) = timoshenko(n, l);
                    let (nf, s) = (n as f64, (n as f64 * PI / 2.0).sin());
                    let amp = f / (mn * (wn * wn - (nf * big).powi(2)));
                    let q = |t: f64| amp * ((nf * big * t).sin() - nf * big / wn * (wn * t).sin());
                    let q = if t <= t_end {
                        q(t)
                    } else {
                        let qd = amp * nf * big * ((nf * big * t_end).cos() - (wn * t_end).cos());
                        let dt = t - t_end;
                        q(t_end) * (wn * dt).cos() + qd / wn * (wn * dt).sin()
                    };
                    q * s
                })
                .sum();
            max = max.max(w);
        }
        let got = p["max_deflection_m"].as_f64().unwrap();
        assert!(
            (got / max - 1.0).abs() < 2e-3,
            "{speed} m/s: {got} vs series {max}"
        );
        let stat: f64 = (1..=modes)
            .map(|n| {
                let (wn, mn) = timoshenko(n, l);
                f * (n as f64 * PI / 2.0).sin().powi(2) / (mn * wn * wn)
            })
            .sum();
        assert!((p["static_deflection_m"].as_f64().unwrap() / stat - 1.0).abs() < 1e-9);
    }
}

/// The vehicle over continuous two-span Timoshenko beams with a random rail, as 7 processes,
/// as threads and in the tick engine: every payload identical; every block re-driven from the
/// record identically; and the spans deflect more than Euler–Bernoulli ones under the same
/// vehicle, by less than the static shear share.
#[test]
fn the_vehicle_over_timoshenko_spans_is_identical_in_every_runner() {
    let dir = TempDir::new("timoshenko-runners");
    let sc = dir.path("t.toml");
    std::fs::write(
        &sc,
        "[model]\nkind = \"guideway\"\n[vehicle]\nmass_kg = 61200\nmagnets_m = [-7.5, -2.5, 2.5, 7.5]\nspeed_m_s = 120\n[guideway]\nlayout = \"continuous\"\nspans_per_beam = 2\nspans = 4\nmodes = 6\ntheory = \"timoshenko\"\n[irregularity]\nkind = \"random\"\ncomponents = 40\n[controller]\nkp = 40000\nkd = 56000\n[sim]\nduration_s = 0.08\n",
    )
    .unwrap();
    let s = Scenario::load(Some(std::path::Path::new(&sc)), &[]).unwrap();
    let engine = engine_payloads(&s);
    let recs: Vec<String> = processes_and_threads(&dir, &sc)
        .into_iter()
        .map(|r| r.0)
        .collect();
    assert!(
        payloads(&recs[0]) == engine,
        "the record differs from the tick engine's"
    );
    for node in ["plant", "track", "controller/2"] {
        let d = emslev_json(&["replay", "drive", &recs[0], "--node", node]);
        assert_eq!(d["identical"], true, "{node}: {d}");
    }
    // `study speed` over the same spans: a row per speed, every magnet held.
    let st = emslev_json(&["study", "speed", &sc, "--speed", "60:120:2"]);
    let pts = st["points"].as_array().unwrap();
    assert_eq!(pts.len(), 2);
    for p in pts {
        assert!(p["event"].is_null(), "{p}");
        assert_eq!(p["max_gap_deviation_m"].as_array().unwrap().len(), 4);
    }
    // The rail under the front magnet on Timoshenko spans against Euler–Bernoulli ones (same vehicle).
    let rail = |path: &str| -> f64 {
        let rec = Recording::read(std::path::Path::new(path)).unwrap();
        let w: Vec<emslev_cosim::msg::RailMsg> = rec.decode("/magnet/4/rail").unwrap();
        w.iter()
            .map(|r| r.deflection_m.abs())
            .fold(0.0f64, f64::max)
    };
    let eb = dir.path("eb.mcap");
    run_ok(&[
        sc.as_str(),
        "--out",
        &eb,
        "--transport",
        "inproc",
        "--set",
        "guideway.theory=\"euler-bernoulli\"",
    ]);
    // Softer, by less than a point load's static shear share 12EI/(κGA L²) on a 30 m span.
    let (wt, we) = (rail(&recs[0]), rail(&eb));
    let sec = s.guideway.geometry().section();
    let share = 12.0 * sec.bending_stiffness_n_m2
        / (s.guideway.shear().unwrap().shear_stiffness_n * 30f64.powi(2));
    assert!((0.1..0.12).contains(&share), "{share}");
    assert!(
        wt > 1.01 * we && wt < (1.0 + share) * we,
        "Timoshenko {wt} vs Euler–Bernoulli {we}"
    );
}

#[test]
fn bad_timoshenko_keys_are_refused_by_name_in_every_command() {
    let dir = TempDir::new("timoshenko-bad");
    let sc = dir.path("g.toml");
    std::fs::write(&sc, "[model]\nkind = \"guideway\"\n[guideway]\ntheory = \"timoshenko\"\n[sim]\nduration_s = 0.01\n").unwrap();
    let cases = [
        ("guideway.theory=\"shell\"", "guideway.theory"),
        ("guideway.poisson_ratio=0.7", "guideway.poisson_ratio"),
        ("guideway.shear_coefficient=0", "guideway.shear_coefficient"),
        (
            "guideway.shear_coefficient=1.5",
            "guideway.shear_coefficient",
        ),
        (
            "guideway.shear_stiffness_n=-1",
            "guideway.shear_stiffness_n",
        ),
        (
            "guideway.rotary_inertia_kg_m=-3",
            "guideway.rotary_inertia_kg_m",
        ),
        ("guideway.modes=12", "below the cutoff"),
        ("guideway.mode_mass_kg=1941.7", "guideway.mode_mass_kg"),
    ];
    let commands: [&[&str]; 5] = [
        &["analyze", "guideway"],
        &["simulate", "--engine", "tick"],
        &["run", "--run-id", "timobad"],
        &["study", "speed", "--speed", "0:100:2"],
        &["study", "moving-load"],
    ];
    for cmd in commands {
        for (set, needle) in cases {
            let mut a: Vec<&str> = cmd.to_vec();
            a.extend([sc.as_str(), "--set", set]);
            let o = emslev(&a);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{a:?}: {err}");
            assert!(err.contains(needle), "{a:?}: {err}");
        }
        // EI given directly needs the shear terms too.
        let mut a: Vec<&str> = cmd.to_vec();
        a.extend([
            sc.as_str(),
            "--set",
            "guideway.bending_stiffness_n_m2=7e10",
            "--set",
            "guideway.mass_per_m_kg=1900",
        ]);
        let o = emslev(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{a:?}: {err}");
        assert!(err.contains("guideway.shear_stiffness_n"), "{err}");
    }
    assert!(leftovers("timobad").is_empty());
}
