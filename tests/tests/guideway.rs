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

/// `emslev study moving-load` of the first mode only, undamped, with `extra` arguments.
fn first_mode_undamped(extra: &[&str]) -> serde_json::Value {
    let mut a = vec![
        "study",
        "moving-load",
        "--set",
        "guideway.modes=1",
        "--set",
        "guideway.damping_ratio=0",
    ];
    a.extend_from_slice(extra);
    emslev_json(&a)
}

/// Frýba's moving constant force on a simply supported span (L. Frýba, Vibration of Solids and
/// Structures under Moving Loads, ch. 1, first-mode solution): the largest mid-span deflection
/// is about 1.743 × the static FL³/48EI, near α = v/(2 f₁ L) ≈ 0.62; slow crossings are
/// quasi-static; at α = 1/3 the first mode keeps no free vibration.
#[test]
fn study_moving_load_reproduces_frybas_amplification() {
    let d = TempDir::new("movingload");
    let csv = d.path("ml.csv");
    let v = first_mode_undamped(&["--speed-kmh", "1250:1650:81", "--csv", &csv]);
    let g = emslev_json(&["analyze", "guideway"]);
    let ei = g["bending_stiffness_n_m2"].as_f64().unwrap();
    let f1 = g["simply_supported_hz"][0].as_f64().unwrap();
    let static_exact = 1e5 * 30f64.powi(3) / (48.0 * ei);
    let (mut best, mut at) = (0.0f64, 0.0);
    for p in v["points"].as_array().unwrap() {
        let r = p["max_deflection_m"].as_f64().unwrap() / static_exact;
        if r > best {
            best = r;
            at = p["alpha"].as_f64().unwrap();
        }
        let speed = p["speed_m_s"].as_f64().unwrap();
        let alpha = p["alpha"].as_f64().unwrap();
        assert!((alpha - speed / (2.0 * f1 * 30.0)).abs() < 1e-12);
    }
    assert!((best - 1.743).abs() < 0.003, "largest {best} at α {at}");
    assert!((0.58..0.66).contains(&at), "α {at}");
    assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 82);
    // α = 1/3 against α = 1/4: the first mode's residual vibration vanishes.
    let speed = |alpha: f64| format!("{0}:{0}:1", alpha * 2.0 * f1 * 30.0 * 3.6);
    let residual = |alpha: f64| {
        first_mode_undamped(&["--step-s", "2e-6", "--speed-kmh", &speed(alpha)])["points"][0]
            ["residual_m"]
            .as_f64()
            .unwrap()
    };
    assert!(residual(1.0 / 3.0) < 2e-3 * residual(0.25));
    let o = emslev(&["study", "moving-load", "--speed-kmh", "0:100:3"]);
    assert_eq!(o.status.code(), Some(2));
}

/// A random rail profile of another A_v and band: its rms from the PSD (checked here by a
/// quadrature of S(Ω) = A_v Ω_c²/((Ω²+Ω_c²)Ω²)) and sampled along 20 km agree; the CSV holds
/// the profile; bad input is refused.
#[test]
fn analyze_irregularity_matches_its_psd() {
    let d = TempDir::new("irreg");
    let csv = d.path("p.csv");
    let (a_v, lmin, lmax) = (7.0e-7f64, 2.0f64, 60.0f64);
    let set = |k: &str, v: String| ["--set".to_string(), format!("irregularity.{k}={v}")];
    let mut args: Vec<String> = vec!["analyze".into(), "irregularity".into()];
    args.extend(set("kind", "\"random\"".into()));
    args.extend(set("a_v_m_rad", a_v.to_string()));
    args.extend(set("min_wavelength_m", lmin.to_string()));
    args.extend(set("max_wavelength_m", lmax.to_string()));
    args.extend(set("seed", "42".into()));
    args.extend(["--length-m", "20000", "--step-m", "0.1", "--csv", &csv].map(String::from));
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let v = emslev_json(&a);
    let two_pi = 2.0 * std::f64::consts::PI;
    let (w1, w2) = (two_pi / lmax, two_pi / lmin);
    let oc = 0.8242f64;
    let n = 100_000;
    let var: f64 = (0..n)
        .map(|i| {
            let w = w1 + (w2 - w1) * (i as f64 + 0.5) / n as f64;
            a_v * oc * oc / ((w * w + oc * oc) * w * w)
        })
        .sum::<f64>()
        * (w2 - w1)
        / n as f64;
    let psd_rms = v["psd_rms_m"].as_f64().unwrap();
    assert!(
        (psd_rms / var.sqrt() - 1.0).abs() < 1e-3,
        "{psd_rms} vs {}",
        var.sqrt()
    );
    let sampled = v["sampled_rms_m"].as_f64().unwrap();
    assert!(
        (sampled / psd_rms - 1.0).abs() < 0.05,
        "{sampled} vs {psd_rms}"
    );
    let lines = std::fs::read_to_string(&csv).unwrap().lines().count();
    assert_eq!(lines, 200_002);
    for (set, needle) in [
        (
            "irregularity.max_wavelength_m=0.5",
            "irregularity.max_wavelength_m",
        ),
        ("irregularity.components=0", "irregularity.components"),
        ("irregularity.kind=\"bumpy\"", "irregularity.kind"),
    ] {
        let o = emslev(&["analyze", "irregularity", "--set", set]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(needle), "{set}: {err}");
    }
}

/// A magnet that reaches the rail inside a tick strikes it there: the event is rail contact,
/// whatever the blown-up step left (the force ~1/δ² explodes once the gap is 0 inside a step;
/// the next tick's gap was past the limit, and the engine said "fell away"), and the same at a
/// tick five times finer — on the case that misled and on a thesis-model case (the plant near
/// the rail, moving at it).
#[test]
fn a_step_through_the_rail_is_rail_contact() {
    let sc = scenario("guideway-continuous.toml");
    let mut times = Vec::new();
    for tick in ["1e-5", "2e-6"] {
        let v = emslev_json(&[
            "simulate",
            &sc,
            "--set",
            "vehicle.speed_m_s=194.444",
            "--set",
            "irregularity.kind=none",
            "--set",
            &format!("sim.tick_s={tick}"),
        ]);
        let e = &v["events"][0];
        assert_eq!(e["kind"], "rail-contact", "tick {tick}: {v}");
        times.push(e["t_s"].as_f64().unwrap());
    }
    assert!((times[0] - times[1]).abs() < 1e-3, "{times:?}");
    // The thesis's rigid model thrown at the rail: rail contact in the tick engine as in the
    // reference engine (which locates the crossing), within a tick of each other.
    let ch6 = scenario("ch6-pd.toml");
    let mut t = Vec::new();
    for engine in ["tick", "reference"] {
        let v = emslev_json(&[
            "simulate",
            &ch6,
            "--engine",
            engine,
            "--set",
            "initial.gap_m=0.004",
            "--set",
            "initial.gap_rate_m_s=-3",
            "--set",
            "sim.duration_s=0.1",
        ]);
        assert_eq!(v["events"][0]["kind"], "rail-contact", "{engine}: {v}");
        t.push(v["events"][0]["t_s"].as_f64().unwrap());
    }
    assert!((t[0] - t[1]).abs() < 2e-5, "{t:?}");
}
