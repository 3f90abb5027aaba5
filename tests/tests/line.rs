#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 30 (parts 2 and 3 in a run): the vehicle over an endless line — on a Kelvin bed
//! (`guideway.layout = "bed"`) or on periodic supports (`"periodic"`) — run as a window of
//! finite elements that moves with it. Against references the window does not use: at t = 0 the
//! rail under the magnets is Hetényi's static line of their weights, and at speed the rail under
//! them is the moving-frame steady state of their forces (model/src/guideway/bed.rs, itself
//! checked against the Fourier integral by quadrature). The record identical as processes, as
//! threads and in the tick engine; `study speed` over both lines; pillars shaking the vehicle at
//! the support-passing frequency v/L where a bed of the same mean stiffness does not; the
//! combinations a line does not take refused by key, exit 2.

mod harness;
use emslev_cosim::guideway::bed::Bed;
use emslev_cosim::log::Recording;
use emslev_cosim::msg::{ForceMsg, RailMsg};
use emslev_cosim::Scenario;
use harness::*;

/// A section given directly (not the thesis tube's) on a soft bed, ζ 0.1: v_cr 614 m/s.
const BED: &str = "[model]\nkind = \"guideway\"\n[vehicle]\nmass_kg = 61200\nmagnets_m = [-7.5, -2.5, 2.5, 7.5]\nspeed_m_s = 300\n[guideway]\nlayout = \"bed\"\nbending_stiffness_n_m2 = 4e10\nmass_per_m_kg = 1500\nbed_stiffness_n_m2 = 2e6\nbed_damping_n_s_m2 = 10954.45\nspans = 40\n[controller]\nkp = 40000\nkd = 56000\n[sim]\nduration_s = 1.2\n";

fn bed() -> Bed {
    Bed {
        ei: 4e10,
        mass_per_m: 1500.0,
        stiffness_n_m2: 2e6,
        damping_n_s_m2: 10954.45,
    }
}

#[test]
fn the_vehicle_over_a_bed_rides_its_moving_frame_steady_state() {
    let dir = TempDir::new("line-bed");
    let sc = dir.path("bed.toml");
    std::fs::write(&sc, BED).unwrap();
    let out = dir.path("bed.mcap");
    run_ok(&[&sc, "--out", &out, "--transport", "inproc"]);
    let rec = Recording::read(std::path::Path::new(&out)).unwrap();
    let b = bed();
    let offsets = [-7.5f64, -2.5, 2.5, 7.5];
    let rails: Vec<Vec<RailMsg>> = (1..=4)
        .map(|j| rec.decode(&format!("/magnet/{j}/rail")).unwrap())
        .collect();
    let forces: Vec<Vec<ForceMsg>> = (1..=4)
        .map(|j| rec.decode(&format!("/magnet/{j}/force")).unwrap())
        .collect();
    // t = 0: Hetényi's line of the four static weights (61200 kg × g / 4 each).
    let beta = b.beta_per_m();
    let w = 61200.0 * 9.81 / 4.0;
    for j in 0..4 {
        let want: f64 = offsets
            .iter()
            .map(|o| {
                let d = beta * (offsets[j] - o).abs();
                w * beta / (2.0 * b.stiffness_n_m2) * (-d).exp() * (d.cos() + d.sin())
            })
            .sum();
        let got = rails[j][0].deflection_m;
        assert!(
            (got / want - 1.0).abs() < 1e-4,
            "magnet {}: {got} vs {want}",
            j + 1
        );
    }
    // At speed (α = 0.49), after 360 m: the steady state of the four forces of the last tick.
    let st = b.steady(300.0).unwrap();
    let w0 = b.static_deflection_m(1.0);
    let last = rails[0].len() - 1;
    for j in 0..4 {
        let want: f64 = (0..4)
            .map(|i| forces[i][last - 1].force_n * w0 * st.deflection(offsets[j] - offsets[i]))
            .sum();
        let got = rails[j][last].deflection_m;
        assert!(
            (got - want).abs() < 0.01 * want.abs(),
            "magnet {}: {got} vs steady state {want}",
            j + 1
        );
    }
}

#[test]
fn the_vehicle_over_an_endless_line_is_identical_in_every_runner() {
    let dir = TempDir::new("line-runners");
    for (name, guideway) in [
        ("periodic", "layout = \"periodic\"\nspans = 6\n"),
        (
            "pillars",
            "layout = \"periodic\"\npillar_stiffness_n_m = 4e8\npillar_damping_n_s_m = 5e5\nelement_m = 5\nwindow_m = 90\nspans = 6\n",
        ),
        ("bed", "layout = \"bed\"\nbed_stiffness_n_m2 = 2e7\nbed_damping_n_s_m2 = 3e4\nspans = 6\n"),
    ] {
        let sc = dir.path(&format!("{name}.toml"));
        std::fs::write(
            &sc,
            format!("[model]\nkind = \"guideway\"\n[vehicle]\nmass_kg = 61200\nmagnets_m = [-7.5, -2.5, 2.5, 7.5]\nspeed_m_s = 120\n[guideway]\n{guideway}[irregularity]\nkind = \"random\"\ncomponents = 40\n[controller]\nkp = 40000\nkd = 56000\n[sim]\nduration_s = 0.06\n"),
        )
        .unwrap();
        let s = Scenario::load(Some(std::path::Path::new(&sc)), &[]).unwrap();
        let engine = engine_payloads(&s);
        let recs: Vec<String> = processes_and_threads(&dir, &sc)
            .into_iter()
            .map(|r| r.0)
            .collect();
        assert!(payloads(&recs[0]) == engine, "{name}: the record differs from the tick engine's");
        let d = emslev_json(&["replay", "drive", &recs[0], "--node", "track"]);
        assert_eq!(d["identical"], true, "{name}: {d}");
        // `study speed` over the same line: a row per speed, every magnet held.
        let st = emslev_json(&["study", "speed", &sc, "--speed", "60:120:2"]);
        let pts = st["points"].as_array().unwrap();
        assert_eq!(pts.len(), 2, "{name}");
        for p in pts {
            assert!(p["event"].is_null(), "{name}: {p}");
            assert!(p["static_deflection_m"].as_f64().unwrap() > 0.0, "{name}: {p}");
        }
        assert!(!st["critical_speeds_kmh"].as_array().unwrap().is_empty(), "{name}");
    }
}

#[test]
fn what_a_line_does_not_take_is_refused_by_key() {
    let cases: [(&[&str], &str); 8] = [
        (&["guideway.layout=\"bed\""], "guideway.bed_stiffness_n_m2"),
        (
            &[
                "guideway.layout=\"periodic\"",
                "guideway.theory=\"timoshenko\"",
            ],
            "guideway.theory",
        ),
        (
            &["guideway.layout=\"periodic\"", "guideway.lateral_modes=2"],
            "guideway.lateral_modes",
        ),
        (
            &["guideway.layout=\"periodic\"", "controller.law=\"lqr\""],
            "controller.law",
        ),
        (
            &["guideway.layout=\"periodic\"", "guideway.element_m=7"],
            "guideway.element_m",
        ),
        (
            &["guideway.layout=\"periodic\"", "guideway.window_m=0"],
            "guideway.window_m",
        ),
        (&["guideway.element_m=2"], "guideway.element_m"),
        (
            &[
                "guideway.layout=\"periodic\"",
                "guideway.mode_mass_kg=5000",
                "guideway.mode_stiffness_n_m=1e8",
            ],
            "guideway.mode_mass_kg",
        ),
    ];
    let commands: [&[&str]; 3] = [
        &[
            "simulate",
            "--set",
            "model.kind=\"guideway\"",
            "--set",
            "sim.duration_s=0.01",
        ],
        &[
            "study",
            "speed",
            "--set",
            "model.kind=\"guideway\"",
            "--speed",
            "50:60:2",
        ],
        &["analyze", "guideway"],
    ];
    assert_refused_by_key(&commands, &cases);
    // A constant force crossing modal spans is not the line's (analyze bed / periodic are).
    let o = emslev(&[
        "study",
        "moving-load",
        "--set",
        "guideway.layout=\"bed\"",
        "--set",
        "guideway.bed_stiffness_n_m2=1e7",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("guideway.layout") && err.contains("analyze bed"),
        "{err}"
    );
    // The standing loop is linearised over modal spans.
    let o = emslev(&[
        "analyze",
        "standing",
        "--set",
        "model.kind=\"guideway\"",
        "--set",
        "guideway.layout=\"periodic\"",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("standing loop"), "{err}");
}

/// The gap's amplitude at frequency `f` over the last `periods` periods of 1/f0 in a
/// `simulate --csv` table (columns t_s … gap_m)  [m].
fn gap_amplitude(csv: &str, f0: f64, periods: f64, f: f64) -> f64 {
    let rows: Vec<(f64, f64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (c[0], c[7])
        })
        .collect();
    let end = rows.last().unwrap().0;
    let sel: Vec<(f64, f64)> = rows
        .into_iter()
        .filter(|r| r.0 >= end - periods / f0 - 1e-9)
        .collect();
    let mean = sel.iter().map(|r| r.1).sum::<f64>() / sel.len() as f64;
    let w = std::f64::consts::TAU * f;
    let (c, s) = sel.iter().fold((0.0, 0.0), |(c, s), (t, g)| {
        (
            c + (g - mean) * (w * t).cos(),
            s + (g - mean) * (w * t).sin(),
        )
    });
    2.0 * c.hypot(s) / sel.len() as f64
}

/// Support passing: a vehicle over pillars every 30 m at 100 m/s is shaken at v/L = 3.33 Hz;
/// over the same mean stiffness spread as a bed (k/L) it is not (the gap's spectrum of a
/// smooth rail, after the start).
#[test]
fn pillars_shake_the_vehicle_at_the_support_passing_frequency() {
    let dir = TempDir::new("line-passing");
    let mut amp = Vec::new();
    for (name, g) in [
        (
            "pillars",
            "layout = \"periodic\"\npillar_stiffness_n_m = 2e8\n",
        ),
        ("bed", "layout = \"bed\"\nbed_stiffness_n_m2 = 6.6667e6\n"),
    ] {
        let sc = dir.path(&format!("{name}.toml"));
        std::fs::write(
            &sc,
            format!("[model]\nkind = \"guideway\"\n[vehicle]\nmass_kg = 61200\nmagnets_m = [-7.5, -2.5, 2.5, 7.5]\nspeed_m_s = 100\n[guideway]\n{g}spans = 40\n[controller]\nkp = 40000\nkd = 56000\n[sim]\nduration_s = 2.2\n"),
        )
        .unwrap();
        let csv = dir.path(&format!("{name}.csv"));
        let o = emslev(&["simulate", &sc, "--engine", "tick", "--csv", &csv]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = std::fs::read_to_string(&csv).unwrap();
        let f0 = 100.0 / 30.0;
        amp.push((
            gap_amplitude(&text, f0, 6.0, f0),
            gap_amplitude(&text, f0, 6.0, 1.5 * f0),
        ));
    }
    let ((p, p_off), (b, _)) = (amp[0], amp[1]);
    // Measured: 255 µm at v/L on the pillars, 22 µm at 1.5 v/L, 0.7 µm on the bed.
    assert!(p > 50.0 * b, "pillars {p}, bed {b}");
    assert!(p > 5.0 * p_off, "pillars at v/L {p}, at 1.5 v/L {p_off}");
}
