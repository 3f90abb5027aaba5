#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 10: the loop's rightmost characteristic roots against the delay (Chebyshev
//! collocation of the delay equation, Newton on the quasi-polynomial) cross the imaginary axis
//! at `analyze delay-margin`'s exact value (the |p(jω)| = |n(jω)| method, which shares no code
//! with the spectral one), for both placements of the delay, the rigid and the coupled loop,
//! PID, and a parameter set the thesis never used; the thesis's placement (eqs. 9.5–9.7) gives
//! the ~1.7× larger margin the issue names for the thesis loop.

mod harness;
use harness::*;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn spectral_crossing_is_the_exact_delay_margin() {
    let dir = TempDir::new("dspec");
    let ch8 = scenario("ch8-coupled.toml");
    let cases: Vec<Vec<&str>> = vec![
        vec![],
        vec![&ch8],
        vec!["--set", "controller.ki=20000"],
        vec![
            "--set",
            "model.kind=coupled",
            "--set",
            "vehicle.mass_kg=9000",
            "--set",
            "track.mass_kg=3000",
            "--set",
            "track.stiffness_n_per_m=6e7",
            "--set",
            "controller.kp=15000",
            "--set",
            "controller.kd=30000",
        ],
    ];
    for case in &cases {
        let mut a = vec!["analyze", "delay-margin"];
        a.extend_from_slice(case);
        let dm = emslev_json(&a);
        for (placement, exact) in [
            ("output", f(&dm["delay_margin_s"])),
            ("thesis", f(&dm["thesis_placement"]["delay_margin_s"])),
        ] {
            let range = format!("0:{}:31", 2.0 * exact * 1e6);
            let png = dir.path("d.png");
            let mut a = vec![
                "analyze",
                "delay-spectrum",
                "--placement",
                placement,
                "--delay-us",
                &range,
                "--png",
                &png,
            ];
            a.extend_from_slice(case);
            let v = emslev_json(&a);
            let c = f(&v["crossing_delay_s"]);
            assert!(
                (c - exact).abs() < 1e-7 * exact,
                "{case:?} {placement}: {c} vs {exact}"
            );
            assert_eq!(f(&v["exact_delay_margin_s"]), exact);
            // At τ = 0 the roots are the closed loop's eigenvalues, whatever the placement.
            let eig = {
                let mut a = vec!["analyze", "eigen"];
                a.extend_from_slice(case);
                emslev_json(&a)
            };
            let right = eig["eigenvalues"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| f(&e[0]))
                .fold(f64::NEG_INFINITY, f64::max);
            let r0 = f(&v["points"][0]["roots"][0][0]);
            assert!(
                (r0 - right).abs() < 1e-7 * right.abs().max(1.0),
                "{r0} vs {right}"
            );
            assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
        }
    }
    // The thesis loop: its placement's margin is about 1.7 times the output placement's.
    let dm = emslev_json(&["analyze", "delay-margin", &scenario("ch6-pd.toml")]);
    let ratio = f(&dm["thesis_placement"]["ratio_to_output"]);
    assert!((1.65..1.75).contains(&ratio), "{ratio}");
}
