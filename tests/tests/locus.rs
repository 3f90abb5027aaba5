#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 10 (first part): `emslev analyze locus`, the closed loop's eigenvalues against any
//! scenario value. Its crossings of the imaginary axis are checked against the stability
//! boundaries of `analyze stability` (D-decomposition with Liénard–Chipart: an independent
//! method), for the thesis's coupled model and for a parameter set the thesis never used, and
//! the guideway model's one-magnet standing loop gives the coupled model's locus.

mod harness;
use harness::*;

fn crossings(v: &serde_json::Value) -> Vec<(f64, f64)> {
    v["crossings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["value"].as_f64().unwrap(),
                c["omega_rad_s"].as_f64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn locus_crossings_are_the_stability_boundaries() {
    let dir = TempDir::new("locus");
    for extra in [
        vec!["model.kind=coupled", "controller.kd=28000"],
        vec![
            "model.kind=coupled",
            "controller.kd=20000",
            "vehicle.mass_kg=9000",
            "track.mass_kg=3000",
            "track.stiffness_n_per_m=6e7",
            "track.damping_ratio=0.03",
        ],
    ] {
        let mut a = vec!["analyze", "stability"];
        for e in &extra {
            a.extend(["--set", e]);
        }
        let st = emslev_json(&a);
        let (lo, hi) = (
            st["kp_min"].as_f64().unwrap(),
            st["kp_max"].as_f64().unwrap(),
        );
        let omega = st["hopf_omega_rad_s"].as_f64().unwrap();
        let grid = format!("controller.kp={}:{}:23", 0.8 * lo, 1.2 * hi);
        let csv = dir.path("locus.csv");
        let png = dir.path("locus.png");
        let mut l = vec![
            "analyze", "locus", "--param", &grid, "--csv", &csv, "--png", &png,
        ];
        for e in &extra {
            l.extend(["--set", e]);
        }
        let v = emslev_json(&l);
        let c = crossings(&v);
        assert_eq!(c.len(), 2, "{v}");
        assert!(
            (c[0].0 / lo - 1.0).abs() < 1e-8 && c[0].1 < 1e-6,
            "{c:?} vs {lo}"
        );
        assert!((c[1].0 / hi - 1.0).abs() < 1e-8, "{c:?} vs {hi}");
        assert!((c[1].1 / omega - 1.0).abs() < 1e-5, "{c:?} vs ω {omega}");
        // Every value's 5 eigenvalues (z, ż, w, ẇ, i) in the CSV.
        let rows = std::fs::read_to_string(&csv).unwrap().lines().count();
        assert_eq!(rows, 1 + 23 * 5);
        assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
        // The guideway model's standing loop of one magnet on one mode with the SDOF's values.
        let s = emslev_cosim::Scenario::from_toml_str(
            "",
            "t",
            &extra.iter().map(|x| x.to_string()).collect::<Vec<_>>(),
        )
        .unwrap();
        let mm = format!("guideway.mode_mass_kg={}", s.track.mass_kg);
        let kk = format!("guideway.mode_stiffness_n_m={}", s.track.stiffness_n_per_m);
        let zz = format!("guideway.damping_ratio={}", s.track.damping_ratio);
        let mut g = vec!["analyze", "locus", "--param", &grid];
        for e in &extra {
            g.extend(["--set", e]);
        }
        g.extend([
            "--set",
            "model.kind=guideway",
            "--set",
            "vehicle.magnets_m=[0]",
            "--set",
            "guideway.modes=1",
            "--set",
            &mm,
            "--set",
            &kk,
            "--set",
            &zz,
        ]);
        let cg = crossings(&emslev_json(&g));
        assert_eq!(cg.len(), 2);
        assert!(
            (cg[0].0 / lo - 1.0).abs() < 1e-5 && (cg[1].0 / hi - 1.0).abs() < 1e-5,
            "{cg:?}"
        );
    }
    let r = emslev(&["analyze", "locus", "--param", "controller.nope=1:2:3"]);
    assert_eq!(r.status.code(), Some(2));
}
