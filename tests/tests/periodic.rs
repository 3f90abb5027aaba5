#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 30 (part 3, analysis): `emslev analyze periodic` and the periodic line in
//! `analyze guideway`, for a section given directly: Mead's band edges on rigid supports (the
//! n-th band from the span's n-th simply supported frequency, n²π²/L² √(EI/m'), to its n-th
//! clamped–clamped one; the roots of cos ε cosh ε = 1 from Blevins, table 8-1), the
//! support-passing table against those bands, the dispersion CSV, and bad values refused by
//! key, exit 2, in every command that reads a scenario.

mod harness;
use harness::*;
use std::f64::consts::{PI, TAU};

const SECTION: [&str; 6] = [
    "--set",
    "guideway.bending_stiffness_n_m2=4e10",
    "--set",
    "guideway.mass_per_m_kg=1500",
    "--set",
    "guideway.span_m=22",
];

#[test]
fn analyze_periodic_gives_meads_bands_and_the_passing_table() {
    let dir = TempDir::new("periodic");
    let csv = dir.path("dispersion.csv");
    let mut a = vec![
        "analyze",
        "periodic",
        "--speed-kmh",
        "200:2000:10",
        "--csv",
        &csv,
    ];
    a.extend(SECTION);
    let v = emslev_json(&a);
    let (ei, m, l) = (4e10f64, 1500.0f64, 22.0f64);
    let hz = |eps: f64| (eps / l).powi(2) * (ei / m).sqrt() / TAU;
    let cc = [4.730_040_74, 7.853_204_62, 10.995_607_8];
    let bands = v["line"]["bands"].as_array().unwrap();
    assert_eq!(bands.len(), 3, "{v}");
    for (n, b) in bands.iter().enumerate() {
        let (lo, hi) = (b["lo_hz"].as_f64().unwrap(), b["hi_hz"].as_f64().unwrap());
        assert!(
            (lo / hz((n + 1) as f64 * PI) - 1.0).abs() < 1e-8,
            "band {n}: {lo}"
        );
        assert!((hi / hz(cc[n]) - 1.0).abs() < 2e-7, "band {n}: {hi}");
    }
    for s in v["speeds"].as_array().unwrap() {
        let fp = s["support_passing_hz"].as_f64().unwrap();
        assert!((fp - s["speed_m_s"].as_f64().unwrap() / l).abs() < 1e-12);
        for (j, b) in s["harmonic_bands"].as_array().unwrap().iter().enumerate() {
            let f = fp * (j + 1) as f64;
            let inside = (0..3).find(|&n| f >= hz((n + 1) as f64 * PI) && f <= hz(cc[n]));
            assert_eq!(b.as_u64().map(|b| b as usize - 1), inside, "{s}");
        }
    }
    // Rigid supports: the fastest critical speed of the first band lies between the span's
    // 2f₁L and the clamped span's f_cc L (the branch 2π − μ runs between them).
    let band1: Vec<f64> = v["line"]["critical_speeds"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["band"] == 0)
        .map(|c| c["speed_m_s"].as_f64().unwrap())
        .collect();
    let fastest = band1.iter().copied().fold(0.0, f64::max);
    assert!(
        fastest > 2.0 * hz(PI) * l && fastest > hz(cc[0]) * l,
        "{band1:?}"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(
        text.starts_with("frequency_hz,mu1_over_pi,attenuation1_np,mu2_over_pi,attenuation2_np")
    );
    assert_eq!(text.lines().count(), 2001);
    // In the first band's middle the wave travels (no attenuation), μ between 0 and π.
    let mid = 0.5 * (hz(PI) + hz(cc[0]));
    let row = text
        .lines()
        .skip(1)
        .map(|r| {
            r.split(',')
                .map(|x| x.parse::<f64>().unwrap_or(f64::NAN))
                .collect::<Vec<_>>()
        })
        .min_by(|a, b| (a[0] - mid).abs().total_cmp(&(b[0] - mid).abs()))
        .unwrap();
    assert!(
        row[1] > 0.0 && row[1] < 1.0 && row[2].abs() < 1e-9,
        "{row:?}"
    );

    // analyze guideway carries the same bands.
    let mut g = vec!["analyze", "guideway"];
    g.extend(SECTION);
    let gv = emslev_json(&g);
    assert_eq!(gv["periodic"]["bands"], v["line"]["bands"]);
}

#[test]
fn bad_pillar_values_are_refused_by_key_in_every_command() {
    let cases = [
        (
            "guideway.pillar_stiffness_n_m=-1e8",
            "guideway.pillar_stiffness_n_m",
        ),
        (
            "guideway.pillar_stiffness_n_m=0",
            "guideway.pillar_stiffness_n_m",
        ),
        (
            "guideway.pillar_damping_n_s_m=1e5",
            "guideway.pillar_damping_n_s_m",
        ),
        ("guideway.span_m=0", "guideway.span_m"),
    ];
    let commands: [&[&str]; 4] = [
        &["analyze", "periodic"],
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
    for (args, needle) in [
        (&["analyze", "periodic", "--max-hz", "0"][..], "--max-hz"),
        (&["analyze", "periodic", "--max-hz", "1e6"][..], "--max-hz"),
        (
            &["analyze", "periodic", "--speed-kmh", "0:100:3"][..],
            "--speed-kmh",
        ),
        (
            &["analyze", "periodic", "--harmonics", "99"][..],
            "--harmonics",
        ),
    ] {
        let o = emslev(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}
