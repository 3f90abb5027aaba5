//! End-to-end tests: start the real `emslev` binary (built next to this test executable) and
//! check what a user sees. Reference values are computed here from the formulas of MODEL.md,
//! independently of the library, or taken from the thesis.

mod harness;

use harness::{emslev, emslev_json, scenario, TempDir};

const MU0: f64 = 4.0e-7 * std::f64::consts::PI;

#[test]
fn equilibrium_json_matches_the_formulas_for_other_parameters() {
    let v = emslev_json(&[
        "analyze",
        "equilibrium",
        "--set",
        "model.kind=coupled",
        "--set",
        "vehicle.mass_kg=12000",
        "--set",
        "magnet.target_gap_m=0.02",
        "--set",
        "magnet.resistance_ohm=7.5",
    ]);
    let c = MU0 * 800.0 * 800.0 * 0.25 / 4.0;
    let i0 = 0.02 * (12000.0 * 9.81 / c).sqrt();
    let w = (1941.7 + 12000.0) * 9.81 / 1.2892e8;
    for (k, want) in [
        ("gap_m", 0.02),
        ("current_a", i0),
        ("voltage_v", 7.5 * i0),
        ("beam_deflection_m", w),
        ("vehicle_position_m", 0.02 + w),
    ] {
        let got = v[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {v}"));
        assert!(
            (got - want).abs() <= 1e-12 * want.abs().max(1e-3),
            "{k}: {got} vs {want}"
        );
    }
}

#[test]
fn eigen_of_the_bundled_open_loop_scenario_to_four_decimals() {
    let v = emslev_json(&["analyze", "eigen", &scenario("ch4-open-loop.toml")]);
    assert_eq!(v["model"], "rigid");
    assert_eq!(v["stable"], false);
    let re: Vec<f64> = v["eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e[0].as_f64().unwrap())
        .collect();
    for (g, w) in re.iter().zip([-51.5155, -0.7243, 50.7910]) {
        assert!((g - w).abs() < 5e-5, "{re:?}");
    }
    let v = emslev_json(&[
        "analyze",
        "eigen",
        &scenario("ch4-open-loop.toml"),
        "--set",
        "model.kind=rigid-fixed-current",
    ]);
    let re: Vec<f64> = v["eigenvalues"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e[0].as_f64().unwrap())
        .collect();
    assert!(
        (re[0] + 36.1663).abs() < 5e-5 && (re[1] - 36.1663).abs() < 5e-5,
        "{re:?}"
    );
    let v = emslev_json(&["analyze", "eigen", &scenario("ch6-pd.toml")]);
    assert_eq!(v["stable"], true);
}

#[test]
fn stability_interval_json_against_the_thesis_and_the_closed_form() {
    let v = emslev_json(&[
        "analyze",
        "stability",
        &scenario("ch6-pd.toml"),
        "--kd",
        "28000",
    ]);
    let (lo, hi) = (v["kp_min"].as_f64().unwrap(), v["kp_max"].as_f64().unwrap());
    assert!((lo - 16783.35).abs() / 16783.35 < 1e-3, "{v}");
    let fit = 1.4496236 * 28000.0 - 16785.332;
    assert!((hi - fit).abs() / fit < 2e-3, "{v}");
    assert_eq!(v["kd"], 28000.0);
    assert_eq!(v["confirmed_by_eigenvalues"], true);
    // Other parameters: K_p,min = R√(mg/C), K_p,max = R δ₀/(2C)·K_d − K_p,min (closed form).
    let v = emslev_json(&[
        "analyze",
        "stability",
        "--kd",
        "50000",
        "--set",
        "vehicle.mass_kg=8000",
        "--set",
        "magnet.resistance_ohm=6",
        "--set",
        "magnet.target_gap_m=0.012",
    ]);
    let c = MU0 * 800.0 * 800.0 * 0.25 / 4.0;
    let left = 6.0 * (8000.0 * 9.81 / c).sqrt();
    let right = 6.0 * 0.012 / (2.0 * c) * 50000.0 - left;
    assert!(
        (v["kp_min"].as_f64().unwrap() - left).abs() < 1e-6 * left,
        "{v}"
    );
    assert!(
        (v["kp_max"].as_f64().unwrap() - right).abs() < 1e-6 * right,
        "{v}"
    );
    // No stabilising K_p at K_d = 0 (P control): nulls.
    let v = emslev_json(&["analyze", "stability", "--kd", "0"]);
    assert!(v["kp_min"].is_null() && v["kp_max"].is_null(), "{v}");
}

#[test]
fn delay_margin_json_and_taylor_figure() {
    let v = emslev_json(&["analyze", "delay-margin", &scenario("ch6-pd.toml")]);
    let d = v["delay_margin_s"].as_f64().unwrap();
    let t = v["taylor_delay_margin_s"].as_f64().unwrap();
    let w = v["crossover_rad_s"].as_f64().unwrap();
    // A fraction of a millisecond (MODEL.md), crossing near the dominant pair's 23.4 rad/s.
    assert!(d > 1e-4 && d < 1e-3, "{v}");
    assert!((w - 23.4).abs() < 0.5, "{v}");
    assert!((t - d).abs() / d < 0.01, "{v}");
    // Larger near the left boundary.
    let near_left = emslev_json(&[
        "analyze",
        "delay-margin",
        &scenario("ch6-pd.toml"),
        "--set",
        "controller.kp=17000",
    ]);
    assert!(near_left["delay_margin_s"].as_f64().unwrap() > d);
}

#[test]
fn stability_map_writes_csv_and_png() {
    let dir = TempDir::new("map");
    let csv = dir.path("map.csv");
    let png = dir.path("map.png");
    let v = emslev_json(&[
        "analyze",
        "stability-map",
        &scenario("ch8-coupled.toml"),
        "--kp",
        "0:100000:41",
        "--kd",
        "0:100000:21",
        "--csv",
        &csv,
        "--png",
        &png,
    ]);
    assert_eq!(v["cells"], 41 * 21);
    assert_eq!(v["disagreements"], 0);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 1 + 41 * 21);
    assert!(text.starts_with("kp,kd,stable,spectral_abscissa"));
    // K_p = 40000, K_d = 55000 is inside eq. 8.8's region; K_p = 10000 is left of it.
    let row = |kp: f64, kd: f64| {
        text.lines()
            .skip(1)
            .find(|l| {
                let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
                f[0] == kp && f[1] == kd
            })
            .unwrap()
            .to_string()
    };
    assert!(row(40000.0, 55000.0).split(',').nth(2) == Some("1"));
    assert!(row(10000.0, 55000.0).split(',').nth(2) == Some("0"));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert!(bytes.len() > 10_000, "a drawn map, not an empty image");
}

#[test]
fn simulate_holds_the_equilibrium_and_recovers_from_a_perturbation() {
    let dir = TempDir::new("sim");
    let csv = dir.path("eq.csv");
    for engine in ["reference", "tick"] {
        let v = emslev_json(&[
            "simulate",
            &scenario("ch8-coupled.toml"),
            "--engine",
            engine,
            "--set",
            "initial.gap_m=0.015",
            "--set",
            "sim.duration_s=0.5",
            "--csv",
            &csv,
        ]);
        assert!(
            v["max_gap_deviation_m"].as_f64().unwrap() < 1e-9,
            "{engine}: {v}"
        );
        let text = std::fs::read_to_string(&csv).unwrap();
        assert_eq!(
            text.lines().next().unwrap(),
            "t_s,z_m,zdot_m_s,w_m,wdot_m_s,current_a,voltage_v,gap_m,force_n"
        );
        assert_eq!(text.lines().count(), 1 + 501, "{engine}");
    }
    let v = emslev_json(&[
        "simulate",
        &scenario("ch6-pd.toml"),
        "--set",
        "sim.duration_s=30",
    ]);
    let last = &v["final"];
    assert!(
        (last["gap_m"].as_f64().unwrap() - 0.015).abs() < 5e-7,
        "{v}"
    );
    assert!(v["settling_time_s"].as_f64().is_some(), "{v}");
    assert!(v["events"].as_array().unwrap().is_empty());
    // P control falls away or touches the rail: a named event, not NaN.
    let v = emslev_json(&["simulate", &scenario("ch5-p-control.toml")]);
    let ev = &v["events"][0];
    assert!(
        ev["kind"] == "fell-away" || ev["kind"] == "rail-contact",
        "{v}"
    );
    assert!(ev["t_s"].as_f64().unwrap() > 0.0);
}

#[test]
fn hopf_json_reports_a_settled_limit_cycle() {
    let v = emslev_json(&[
        "analyze",
        "hopf",
        &scenario("ch6-pd.toml"),
        "--kd",
        "28000",
        "--past",
        "0.04",
    ]);
    let kp = v["kp_hopf"].as_f64().unwrap();
    assert!(kp > 23_700.0 && kp < 24_200.0, "{v}");
    let c = &v["limit_cycle"];
    assert_eq!(c["settled"], true, "{v}");
    let a = c["amplitude_m"].as_f64().unwrap();
    assert!(a > 1e-4 && a < 0.015, "{v}");
}

#[test]
fn text_output_is_readable() {
    let out = emslev(&["analyze", "stability", &scenario("ch6-pd.toml")]);
    assert!(out.status.success());
    let t = String::from_utf8_lossy(&out.stdout);
    assert!(
        t.contains("Hopf") && t.contains("real root through 0"),
        "{t}"
    );
}
