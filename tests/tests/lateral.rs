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
            "curve.cant_rad=0.03",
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
        let kd = val("kd", 5000.0);
        let cant = extra
            .iter()
            .find_map(|s| s.strip_prefix("curve.cant_rad="))
            .map_or(0.05_f64, |x| x.parse().unwrap());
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
            &["analyze", "guidance", &sc, "--set", "curve.cant_rad=2"],
            "curve.cant_rad",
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

/// The force balance m a_unc + F_y(y, i₀ − K_p y/R, i₀ + K_p y/R) = 0 on the branch through
/// 0, solved here by Newton's method from the linear estimate (the product bisects).
fn pd_offset(c: f64, s0: f64, i0: f64, r: f64, kp: f64, f: f64) -> f64 {
    let bal = |y: f64| {
        let d = kp * y / r;
        c * (i0 - d).powi(2) / (s0 - y).powi(2) - c * (i0 + d).powi(2) / (s0 + y).powi(2) + f
    };
    let ks = 4.0 * c * i0 * i0 / s0.powi(3);
    let ki = 4.0 * c * i0 / (s0 * s0);
    let mut y = f / (ki * kp / r - ks);
    for _ in 0..50 {
        let h = 1e-9 * s0;
        let dy = bal(y) / ((bal(y + h) - bal(y - h)) / (2.0 * h));
        y -= dy;
        if dy.abs() < 1e-15 {
            break;
        }
    }
    y
}

#[test]
fn study_curve_reaches_the_steady_curve_and_refuses_bad_geometry() {
    let sc = scenario("guidance-pair.toml");
    let dir = TempDir::new("curve");
    let csv = dir.path("curve.csv");
    // A long arc, no cant: the sway settles before the arc's middle.
    let o = emslev(&[
        "study",
        "curve",
        &sc,
        "--speed",
        "300:500:2",
        "--radius",
        "3000:9000:2",
        "--set",
        "curve.cant_rad=0.0",
        "--set",
        "curve.length_m=4000",
        "--csv",
        &csv,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 4);
    let (n, area, r, s0, i0, m, kp) = (400.0, 0.1, 4.0, 0.012, 20.0, 1912.5, 12000.0);
    let c = 4e-7 * PI * n * n * area / 4.0;
    for row in &rows {
        let v = row[col("speed_kmh")] / 3.6;
        let radius = row[col("radius_m")];
        let a = v * v / radius;
        assert!((row[col("track_acc_m_s2")] - a).abs() < 1e-12 * a);
        let y = pd_offset(c, s0, i0, r, kp, m * a);
        let got = row[col("arc_offset_m")];
        assert!(
            ((got - y) / y).abs() < 0.03,
            "v {v} R {radius}: arc offset {got} vs balance {y}"
        );
        let ir = row[col("arc_current_right_a")];
        assert!((ir - (i0 - kp * got / r)).abs() < 0.01 * i0, "coil at u/R");
        // The largest offset is at least the steady one, and the passenger feels at least
        // the curve's acceleration and the clothoid's jerk v³/(R L_t) (the sway adds to both).
        assert!(row[col("max_offset_m")] >= 0.99 * y);
        assert!(row[col("peak_passenger_acc_m_s2")] >= 0.99 * a);
        let jerk = v * v * v / (radius * 400.0);
        assert!(
            row[col("peak_jerk_m_s3")] >= 0.95 * jerk,
            "jerk {} vs clothoid {jerk}",
            row[col("peak_jerk_m_s3")]
        );
        assert!(row[col("contact_s")].is_nan(), "no contact");
    }
    // Faster and tighter: a larger offset.
    let at = |v: f64, rr: f64| {
        rows.iter()
            .find(|x| x[col("speed_kmh")] == v && x[col("radius_m")] == rr)
            .unwrap()[col("max_offset_m")]
    };
    assert!(at(500.0, 3000.0) > at(300.0, 3000.0) && at(300.0, 3000.0) > at(300.0, 9000.0));
    // Bad geometry, refused by key before anything runs.
    let cases: [(&[&str], &str); 5] = [
        (&["--set", "gust.duration_s=-1"], "gust.duration_s"),
        (&["--set", "curve.radius_m=0"], "curve.radius_m"),
        (&["--set", "curve.transition_m=1200"], "curve.transition_m"),
        (&["--radius", "0:100:2"], "curve.radius_m"),
        (&["--set", "curve.entry_m=-5"], "curve.entry_m"),
    ];
    for (extra, key) in cases {
        let mut args = vec!["study", "curve", &sc, "--speed", "300:300:1"];
        args.extend_from_slice(extra);
        let o = emslev(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(key), "{extra:?} should name {key}: {err}");
    }
}

#[test]
fn the_lateral_ride_index_of_a_sine_is_sperlings_formula() {
    // W = 0.896 (a³ F(f)/f)^(1/10), a in cm/s², F the lateral weighting (Sperling 1941:
    // 0.8 f² to 5.4 Hz, 650/f² to 26 Hz, 1 above), written out here; one sine per band.
    for (f, a_m_s2, secs) in [(2.0, 0.3, 16.384), (9.5, 0.6, 7.3), (40.0, 1.1, 5.0)] {
        let dt = 1e-3;
        let n = (secs / dt) as usize;
        let acc: Vec<f64> = (0..n)
            .map(|k| a_m_s2 * (2.0 * PI * f * k as f64 * dt).sin())
            .collect();
        let got = emslev_cosim::study::sperling_wy(&acc, dt);
        let a = a_m_s2 * 100.0;
        let weight = if f < 5.4 {
            0.8 * f * f
        } else if f < 26.0 {
            650.0 / (f * f)
        } else {
            1.0
        };
        let want = 0.896 * (a * a * a * weight / f).powf(0.1);
        assert!((got - want).abs() < 0.01 * want, "{f} Hz: {got} vs {want}");
        // The vertical index of the same sine differs where the weightings do (below 20 Hz;
        // above 26 Hz both are 1).
        let wz = emslev_cosim::study::sperling_wz(&acc, dt);
        if f < 20.0 {
            assert!(
                (wz - got).abs() > 0.01 * want,
                "{f} Hz: W_z {wz} = W_y {got}?"
            );
        } else {
            assert!(
                (wz - got).abs() < 1e-12 * want,
                "{f} Hz: W_z {wz} vs W_y {got}"
            );
        }
    }
}
