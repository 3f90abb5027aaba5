#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 30 (part 2, analysis): `emslev analyze bed`, an infinite beam on a Kelvin bed under a
//! moving force, for a section given directly: the critical speed, Hetényi's static deflection
//! and the undamped amplification 1/√(1 − α²) written out here; the table as CSV; bad values
//! refused by key, exit 2, in every command that reads a scenario.

mod harness;
use harness::*;

const SECTION: [&str; 6] = [
    "--set",
    "guideway.bending_stiffness_n_m2=4e10",
    "--set",
    "guideway.mass_per_m_kg=1500",
    "--set",
    "guideway.bed_stiffness_n_m2=5e7",
];

#[test]
fn analyze_bed_gives_the_critical_speed_and_the_amplification() {
    let dir = TempDir::new("bed");
    let csv = dir.path("bed.csv");
    let mut a = vec![
        "analyze",
        "bed",
        "--speed-kmh",
        "500:4000:8",
        "--damping-ratio",
        "0.1,0.3",
        "--csv",
        &csv,
    ];
    a.extend(SECTION);
    let v = emslev_json(&a);
    let (ei, m, k) = (4e10f64, 1500.0f64, 5e7f64);
    let vcr = (4.0 * k * ei / (m * m)).powf(0.25);
    let beta = (k / (4.0 * ei)).powf(0.25);
    let close = |got: f64, want: f64, what: &str| {
        assert!((got / want - 1.0).abs() < 1e-9, "{what}: {got} vs {want}")
    };
    close(v["critical_speed_m_s"].as_f64().unwrap(), vcr, "v_cr");
    close(
        v["static_deflection_m"].as_f64().unwrap(),
        1e5 * beta / (2.0 * k),
        "w₀",
    );
    assert_eq!(v["bed_damping_ratio"].as_f64().unwrap(), 0.0);
    let pts = v["points"].as_array().unwrap();
    assert_eq!(pts.len(), 8 * 3);
    for p in pts {
        let (z, alpha) = (
            p["damping_ratio"].as_f64().unwrap(),
            p["alpha"].as_f64().unwrap(),
        );
        close(alpha, p["speed_m_s"].as_f64().unwrap() / vcr, "α");
        match (z == 0.0, alpha < 1.0) {
            (true, true) => {
                let d = p["amplification"].as_f64().unwrap();
                assert!((d - 1.0 / (1.0 - alpha * alpha).sqrt()).abs() < 1e-8, "{p}");
                assert!(p["peak_behind_m"].as_f64().unwrap().abs() < 1e-9, "{p}");
            }
            (true, false) => assert!(p["amplification"].is_null(), "{p}"),
            (false, _) => {
                assert!(p["amplification"].as_f64().unwrap() > 0.0, "{p}");
                assert!(p["peak_behind_m"].as_f64().unwrap() >= 0.0, "{p}");
            }
        }
    }
    // More damping, a lower peak at every speed.
    for i in 0..8 {
        let (a1, a3) = (
            pts[8 + i]["amplification"].as_f64().unwrap(),
            pts[16 + i]["amplification"].as_f64().unwrap(),
        );
        assert!(a3 < a1, "{i}: {a3} vs {a1}");
    }
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 1 + 24);
    assert!(text.starts_with("damping_ratio,speed_kmh,speed_m_s,alpha,amplification,peak_behind_m"));
}

#[test]
fn bad_bed_values_are_refused_by_key_in_every_command() {
    let cases = [
        (
            "guideway.bed_stiffness_n_m2=-1e7",
            "guideway.bed_stiffness_n_m2",
        ),
        (
            "guideway.bed_stiffness_n_m2=0",
            "guideway.bed_stiffness_n_m2",
        ),
        (
            "guideway.bed_damping_n_s_m2=-5",
            "guideway.bed_damping_n_s_m2",
        ),
        (
            "guideway.bed_damping_n_s_m2=nan",
            "guideway.bed_damping_n_s_m2",
        ),
    ];
    let commands: [&[&str]; 4] = [
        &["analyze", "bed"],
        &["analyze", "guideway"],
        &[
            "simulate",
            "--set",
            "model.kind=\"guideway\"",
            "--set",
            "sim.duration_s=0.01",
        ],
        &["study", "moving-load"],
    ];
    let cases: Vec<(&[&str], &str)> = cases
        .iter()
        .map(|(s, n)| (std::slice::from_ref(s), *n))
        .collect();
    assert_refused_by_key(&commands, &cases);
    // No bed, or bad arguments: usage errors naming what to give.
    for (args, needle) in [
        (&["analyze", "bed"][..], "guideway.bed_stiffness_n_m2"),
        (
            &[
                "analyze",
                "bed",
                "--set",
                "guideway.bed_stiffness_n_m2=1e8",
                "--damping-ratio",
                "-0.1",
            ][..],
            "--damping-ratio",
        ),
        (
            &[
                "analyze",
                "bed",
                "--set",
                "guideway.bed_stiffness_n_m2=1e8",
                "--force-n",
                "0",
            ][..],
            "--force-n",
        ),
    ] {
        let o = emslev(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}
