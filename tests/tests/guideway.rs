#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures; the harness times its waits
//! Issue 9 (first part): `emslev analyze guideway`, checked against independent arithmetic for
//! a guideway that is not the thesis's.

mod harness;
use harness::*;

#[test]
fn analyze_guideway_gives_section_frequencies_and_critical_speeds() {
    // Another tube: r 1.6 m, wall 0.02 m, rails 0.3 × 0.12 m at 0.8 m, 25 m spans.
    let v = emslev_json(&[
        "analyze",
        "guideway",
        "--set",
        "guideway.tube_inner_radius_m=1.6",
        "--set",
        "guideway.tube_wall_m=0.02",
        "--set",
        "guideway.rail_width_m=0.3",
        "--set",
        "guideway.rail_height_m=0.12",
        "--set",
        "guideway.rail_offset_m=0.8",
        "--set",
        "guideway.span_m=25",
        "--set",
        "guideway.layout=continuous",
        "--set",
        "guideway.spans_per_beam=2",
        "--set",
        "guideway.modes=2",
    ]);
    let pi = std::f64::consts::PI;
    let (r, t, b, h, d, l) = (1.6f64, 0.02f64, 0.3f64, 0.12f64, 0.8f64, 25.0f64);
    let area = pi * ((r + t).powi(2) - r * r) + 2.0 * b * h;
    let inertia =
        pi / 4.0 * ((r + t).powi(4) - r.powi(4)) + 2.0 * (b * h.powi(3) / 12.0 + b * h * d * d);
    let (ei, mp) = (210e9 * inertia, 7800.0 * area);
    let close = |got: f64, want: f64, what: &str| {
        assert!((got / want - 1.0).abs() < 1e-9, "{what}: {got} vs {want}");
    };
    close(v["mass_per_m_kg"].as_f64().unwrap(), mp, "m'");
    close(v["bending_stiffness_n_m2"].as_f64().unwrap(), ei, "EI");
    let f1 = (pi / l).powi(2) * (ei / mp).sqrt() / (2.0 * pi);
    let ss = v["simply_supported_hz"].as_array().unwrap();
    close(ss[0].as_f64().unwrap(), f1, "f1");
    close(ss[1].as_f64().unwrap(), 4.0 * f1, "f2");
    let crit = v["critical_speeds_m_s"].as_array().unwrap();
    close(crit[0].as_f64().unwrap(), 2.0 * f1 * l, "v1");
    close(crit[1].as_f64().unwrap(), f1 * l, "v2");
    // Two continuous spans: βL = π, then the clamped–pinned root 3.92660 (tan x = tanh x;
    // Blevins, two equal spans), so f₂/f₁ = (3.92660/π)².
    let cont = v["continuous"]["frequencies_hz"].as_array().unwrap();
    assert_eq!(cont.len(), 4);
    close(cont[0].as_f64().unwrap(), f1, "continuous f1");
    let ratio = cont[1].as_f64().unwrap() / f1;
    assert!((ratio - (3.926_602_3 / pi).powi(2)).abs() < 1e-6, "{ratio}");
    // The thesis's own arithmetic is named where it differs from its formulas.
    let th = &v["thesis"];
    let c_beam = th["c_beam_from_eq_3_4"].as_f64().unwrap();
    let k_rail = 48.0 * 210e9 * (b * h.powi(3) / 12.0) / l.powi(3);
    close(
        c_beam,
        0.01 * (k_rail * b * h * 7800.0 * l).sqrt(),
        "c_beam",
    );
}

#[test]
fn the_thesis_tube_and_bad_guideway_input() {
    let v = emslev_json(&["analyze", "guideway"]);
    let th = &v["thesis"];
    // The thesis's SDOF beam (41 Hz) is about four times the 30 m span's first bending mode.
    let ratio = th["sdof_over_first_bending"].as_f64().unwrap();
    assert!((ratio - 3.845).abs() < 0.01, "{ratio}");
    assert!((v["mass_per_m_kg"].as_f64().unwrap() - 1941.7).abs() < 0.05);
    let c = th["c_beam_from_eq_3_4"].as_f64().unwrap();
    assert!((c - 67.45).abs() < 0.01, "{c}");
    for (set, needle) in [
        ("guideway.span_m=-3", "guideway.span_m"),
        ("guideway.spans_per_beam=0", "guideway.spans_per_beam"),
        ("guideway.modes=100000", "guideway.modes"),
        ("guideway.damping_ratio=1.5", "guideway.damping_ratio"),
        ("guideway.mass_per_m_kg=2000", "bending_stiffness_n_m2"),
        ("guideway.layout=\"zigzag\"", "guideway.layout"),
    ] {
        let o = emslev(&["analyze", "guideway", "--set", set]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{set}: {err}");
        assert!(
            err.contains(needle) && err.lines().count() == 1,
            "{set}: {err}"
        );
    }
}
