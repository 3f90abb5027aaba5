#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 10: the open-loop classification of thesis Fig. 4.3 (`analyze open-loop`, decided by
//! energy against the saddle's level) against simulation: every start of a sample of the grid
//! simulated by the reference engine ends where its class says (at the rail or fallen away),
//! on the thesis parameters and on another set; starts just either side of the separatrix go
//! opposite ways; the eigenpairs are the thesis's ±36.1663 with [1, ±36.1663] (eq. 4.18).

mod harness;
use harness::*;

/// Where a simulated start ends: Some(true) at the rail, Some(false) fallen away.
fn simulated_end(extra: &[&str], gap: f64, rate: f64) -> Option<bool> {
    let (g, r) = (
        format!("initial.gap_m={gap}"),
        format!("initial.gap_rate_m_s={rate}"),
    );
    let mut a = vec![
        "simulate",
        "--set",
        "model.kind=rigid-fixed-current",
        "--set",
        &g,
        "--set",
        &r,
        "--set",
        "sim.duration_s=3",
        "--set",
        "sim.gap_limit_m=0.2",
    ];
    for e in extra {
        a.extend(["--set", e]);
    }
    let v = emslev_json(&a);
    let fin = &v["final"];
    let (gap_end, rate_end) = (
        fin["gap_m"].as_f64().unwrap(),
        fin["zdot_m_s"].as_f64().unwrap(),
    );
    match v["events"][0]["kind"].as_str() {
        Some("rail-contact") => Some(true),
        Some("fell-away") => Some(false),
        // The force ∝ 1/δ² outruns the solver just before contact.
        Some("diverged") if gap_end < 1e-3 && rate_end < 0.0 => Some(true),
        _ if gap_end > 0.1 && rate_end > 0.0 => Some(false),
        _ => None,
    }
}

#[test]
fn classes_are_where_the_simulated_vehicle_ends() {
    for extra in [
        vec![],
        vec![
            "vehicle.mass_kg=9000",
            "magnet.turns=650",
            "magnet.target_gap_m=0.012",
        ],
    ] {
        let mut a = vec![
            "analyze",
            "open-loop",
            "--gap",
            "0.002:0.038:10",
            "--gap-rate=-0.9:0.9:10",
        ];
        for e in &extra {
            a.extend(["--set", e]);
        }
        let v = emslev_json(&a);
        let gaps: Vec<f64> = v["gaps_m"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let rates: Vec<f64> = v["gap_rates_m_s"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let regions = v["regions"].as_array().unwrap();
        let (k, zs) = (
            v["saddle_energy_m2_s2"].as_f64().unwrap(),
            v["saddle_gap_m"].as_f64().unwrap(),
        );
        let lam = v["eigenvalues_per_s"][1].as_f64().unwrap();
        // z* = √(K/g) and λ = √(2g/z*): at the target gap with i₀ for the thesis (eq. 4.18).
        if extra.is_empty() {
            assert!(
                (zs - 0.015).abs() < 1e-12 && (lam - 36.1663).abs() < 1e-4,
                "{v}"
            );
        }
        let mut seen = [0usize; 5];
        for (j, row) in regions.iter().enumerate() {
            for (i, c) in row.as_array().unwrap().iter().enumerate() {
                let c = c.as_u64().unwrap() as usize;
                seen[c] += 1;
                // Energy relative to the saddle's, to skip starts within 3 % of a separatrix
                // (there the outcome hangs on the integrator's last digits).
                let (z, zd) = (gaps[i], rates[j]);
                let kk = (k / -2.0).powi(2) / 9.81; // K = E*²/(4g)
                let e = 0.5 * zd * zd - 9.81 * z - kk / z;
                if ((e - k) / k).abs() < 0.03 || c == 0 {
                    continue;
                }
                let end = simulated_end(&extra, z, zd);
                assert_eq!(end, Some(c >= 3), "{extra:?} start ({z}, {zd}) region {c}");
            }
        }
        assert!(
            seen[1..5].iter().all(|&n| n > 0),
            "every class present: {seen:?}"
        );
    }
}

#[test]
fn the_separatrix_divides_the_outcomes_and_the_eigenvectors_are_the_thesis() {
    let v = emslev_json(&["analyze", "open-loop"]);
    let (es, zs) = (
        v["saddle_energy_m2_s2"].as_f64().unwrap(),
        v["saddle_gap_m"].as_f64().unwrap(),
    );
    let k = es * es / (4.0 * 9.81);
    // On the far side, moving up along the stable manifold, 1 % under and over its energy.
    let z = 0.025;
    for (de, rail) in [(-0.01, false), (0.01, true)] {
        let e = es * (1.0 - de);
        let rate = -(2.0 * (e + 9.81 * z + k / z)).sqrt();
        assert_eq!(simulated_end(&[], z, rate), Some(rail), "ΔE {de}");
    }
    assert!((zs - 0.015).abs() < 1e-12);
    let e = emslev_json(&[
        "analyze",
        "eigen",
        &scenario("ch4-open-loop.toml"),
        "--set",
        "model.kind=rigid-fixed-current",
        "--vectors",
    ]);
    for (val, vec) in e["eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .zip(e["eigenvectors"].as_array().unwrap())
    {
        let l = val[0].as_f64().unwrap();
        assert!((l.abs() - 36.1663).abs() < 1e-4, "{e}");
        assert_eq!(vec[0][0].as_f64().unwrap(), 1.0);
        assert!((vec[1][0].as_f64().unwrap() - l).abs() < 1e-9, "{e}");
    }
}
