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

/// `analyze fixed-points`: the negative-current branch of the PD loop with gap feedback sits
/// where the closed form says, δ = δ₀ (K_p − R s)/(K_p + R s), i = −s δ, s = √(m g / C) (derived
/// by hand from R i = u₀ + K_p (δ − δ₀) and C i²/δ² = m g), with a saddle's eigenvalue in the
/// right half-plane; the force switch removes it (its force is zero there).
#[test]
fn fixed_points_include_the_negative_current_branch() {
    for extra in [
        vec!["model.kind=rigid"],
        vec![
            "model.kind=coupled",
            "controller.kp=30000",
            "controller.kd=40000",
            "vehicle.mass_kg=9000",
            "magnet.resistance_ohm=7",
        ],
    ] {
        let mut a = vec!["analyze", "fixed-points"];
        for e in &extra {
            a.extend(["--set", e]);
        }
        let v = emslev_json(&a);
        let fp = v["fixed_points"].as_array().unwrap();
        assert_eq!(fp.len(), 2, "{v}");
        let s = emslev_cosim::Scenario::from_toml_str(
            "",
            "t",
            &extra.iter().map(|x| x.to_string()).collect::<Vec<_>>(),
        )
        .unwrap();
        let p = s.params();
        let sq = (p.mass_kg * p.gravity_m_s2 / p.magnet_constant()).sqrt();
        let rs = p.resistance_ohm * sq;
        let (kp, d0) = (s.controller.kp, p.target_gap_m);
        let gap = d0 * (kp - rs) / (kp + rs);
        let neg = &fp[1];
        assert_eq!(neg["branch"], "negative current");
        assert!(
            (neg["gap_m"].as_f64().unwrap() / gap - 1.0).abs() < 1e-9,
            "{neg} vs {gap}"
        );
        assert!((neg["current_a"].as_f64().unwrap() / (-sq * gap) - 1.0).abs() < 1e-9);
        assert!(neg["unstable_count"].as_u64().unwrap() >= 1);
        assert_eq!(fp[0]["unstable_count"], 0);
        assert!((fp[0]["gap_m"].as_f64().unwrap() - d0).abs() < 1e-12);
        let mut b = a.clone();
        b.extend(["--set", "model.force_switch=true"]);
        let v = emslev_json(&b);
        assert_eq!(v["fixed_points"].as_array().unwrap().len(), 1, "{v}");
    }
}
