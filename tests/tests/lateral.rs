#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 29 (first part): `emslev analyze guidance`, the lateral guidance loop of
//! `[guidance]`, run as a user runs it. Its boundaries and curve offset against closed forms and
//! a force balance written out here, for the bundled pair and a parameter set of its own; bad
//! keys and a curve of radius 0 refused by name with exit 2.

mod harness;
use harness::*;

const PI: f64 = std::f64::consts::PI;

#[test]
fn analyze_guidance_gives_the_closed_form_boundaries_and_the_curve_balance() {
    let sc = scenario("guidance-pair.toml");
    let sets: [&[&str]; 2] = [
        &[],
        &[
            "--set",
            "guidance.turns=610",
            "--set",
            "guidance.pole_area_m2=0.07",
            "--set",
            "guidance.resistance_ohm=2.3",
            "--set",
            "guidance.gap_m=0.017",
            "--set",
            "guidance.bias_current_a=31",
            "--set",
            "guidance.mass_kg=2600",
            "--set",
            "guidance.kd=9000",
            "--set",
            "guidance.cant_rad=0.03",
        ],
    ];
    for extra in sets {
        let mut args = vec![
            "analyze",
            "guidance",
            &sc,
            "--speed-km-h",
            "500",
            "--radius-m",
            "7000",
        ];
        args.extend_from_slice(extra);
        let v = emslev_json(&args);
        let get = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
        // The pair's values, from the scenario as the user wrote it.
        let val = |key: &str, default: f64| {
            extra
                .iter()
                .find_map(|s| s.strip_prefix(&format!("guidance.{key}=")))
                .map_or(default, |x| x.parse().unwrap())
        };
        let (n, area, r, s0, i0, m) = (
            val("turns", 400.0),
            val("pole_area_m2", 0.1),
            val("resistance_ohm", 4.0),
            val("gap_m", 0.012),
            val("bias_current_a", 20.0),
            val("mass_kg", 1912.5),
        );
        let (kd, cant) = (val("kd", 5000.0), val("cant_rad", 0.05));
        let c = 4e-7 * PI * n * n * area / 4.0;
        let rel = |a: f64, b: f64| ((a - b) / b).abs();
        assert!(rel(get("stiffness_n_per_m"), 4.0 * c * i0 * i0 / s0.powi(3)) < 1e-12);
        assert!(rel(get("current_gain_n_per_a"), 4.0 * c * i0 / (s0 * s0)) < 1e-12);
        assert!(rel(get("kp_min"), r * i0 / s0) < 1e-7, "{v}");
        assert!(
            rel(get("kp_max"), s0 * r / (2.0 * c) * kd - r * i0 / s0) < 1e-7,
            "{v}"
        );
        assert_eq!(v["confirmed_by_eigenvalues"], true);
        // The curve: the unbalanced force, and the offset and currents balancing it.
        let cv = &v["curve"];
        let speed = 500.0 / 3.6;
        let f = m * (speed * speed / 7000.0 * cant.cos() - 9.81 * cant.sin());
        assert!(rel(cv["lateral_force_n"].as_f64().unwrap(), f) < 1e-12);
        let y = cv["offset_m"].as_f64().unwrap();
        let (ir, il) = (
            cv["current_right_a"].as_f64().unwrap(),
            cv["current_left_a"].as_f64().unwrap(),
        );
        let kp = v["gains"]["kp"].as_f64().unwrap();
        let pull = c * ir * ir / ((s0 - y) * (s0 - y)) - c * il * il / ((s0 + y) * (s0 + y));
        assert!((pull + f).abs() < 1e-6 * f.abs(), "balance {pull} vs {f}");
        assert!(
            (ir - (i0 - kp * y / r)).abs() < 1e-9 * i0
                && (il - (i0 + kp * y / r)).abs() < 1e-9 * i0
        );
        assert!(y > 0.0 && y < s0, "pushed outward, within the gap: {y}");
    }
}

#[test]
fn bad_guidance_input_is_refused_by_name() {
    let sc = scenario("guidance-pair.toml");
    let sc6 = scenario("ch6-pd.toml");
    let cases: [(&[&str], &str); 6] = [
        (
            &["analyze", "guidance", &sc, "--set", "guidance.gap_m=0"],
            "guidance.gap_m",
        ),
        (
            &[
                "analyze",
                "guidance",
                &sc,
                "--set",
                "guidance.bias_current_a=-3",
            ],
            "guidance.bias_current_a",
        ),
        (
            &["analyze", "guidance", &sc, "--set", "guidance.cant_rad=2"],
            "guidance.cant_rad",
        ),
        (
            &["analyze", "guidance", &sc, "--set", "guidance.coils=2"],
            "coils",
        ),
        (
            &[
                "analyze",
                "guidance",
                &sc,
                "--speed-km-h",
                "300",
                "--radius-m",
                "0",
            ],
            "--radius-m",
        ),
        (&["analyze", "guidance", &sc6], "[guidance]"),
    ];
    for (args, named) in cases {
        let o = emslev(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(named), "{args:?} should name {named}: {err}");
    }
}
