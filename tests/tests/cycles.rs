#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 10: periodic orbits found directly (shooting, continued in a gain), checked against
//! computations that share nothing with them but the model: a long reference-engine simulation
//! (adaptive Dormand–Prince) that settles on the stable cycle, the first Lyapunov coefficient's
//! small-amplitude prediction near the Hopf point, and the geometry of the branch (every fold
//! of cycles is a real Floquet multiplier through +1, so stability flips there and only there).
//! The textbook normal forms with their exact radii are unit tests of `emslev_model::cycles`.

mod harness;
use harness::*;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The stable cycle past a supercritical Hopf point, by shooting, is the cycle a 1 000–1 600 s
/// simulation settles on: amplitude and period, for the thesis's rigid loop and for another
/// parameter set.
#[test]
fn shooting_finds_the_cycle_a_long_simulation_settles_on() {
    for extra in [
        vec![],
        vec![
            "vehicle.mass_kg=9000",
            "magnet.resistance_ohm=6",
            "magnet.turns=700",
            "controller.kd=20000",
        ],
    ] {
        let mut a = vec!["analyze", "hopf"];
        for e in &extra {
            a.extend(["--set", e]);
        }
        let v = emslev_json(&a);
        let sim = &v["limit_cycle"];
        assert_eq!(sim["settled"], true, "{v}");
        let orbits = v["cycles"]["at_simulated"].as_array().unwrap();
        assert_eq!(orbits.len(), 1, "{v}");
        let o = &orbits[0];
        assert_eq!(o["stable"], true);
        let (a_sim, a_shoot) = (f(&sim["amplitude_m"]), f(&o["amplitude"]));
        assert!(
            (a_sim - a_shoot).abs() < 2e-3 * a_shoot,
            "{a_sim} vs {a_shoot}"
        );
        let (t_sim, t_shoot) = (f(&sim["period_s"]), f(&o["period_s"]));
        assert!(
            (t_sim - t_shoot).abs() < 2e-3 * t_shoot,
            "{t_sim} vs {t_shoot}"
        );
        // The trivial Floquet multiplier is 1 to the integration's accuracy.
        assert!((f(&o["trivial_multiplier"]) - 1.0).abs() < 1e-6, "{o}");
        assert_eq!(v["normal_form"]["kind"], "supercritical");
    }
}

/// Near the Hopf point the normal form's amplitude 2|q_δ|√(−α/Re c₁) is the shooting cycle's,
/// with an error that shrinks in proportion to the distance (10× closer: ≥ 5× smaller).
#[test]
fn lyapunov_coefficient_predicts_the_small_cycle() {
    let mut errs = Vec::new();
    for past in ["0.01", "0.001"] {
        let v = emslev_json(&["analyze", "hopf", "--past", past, "--max-duration-s", "1"]);
        let pred = f(&v["normal_form"]["predicted_amplitude_m"]);
        let shoot = f(&v["cycles"]["at_simulated"][0]["amplitude"]);
        let e = (pred - shoot).abs() / shoot;
        assert!(e < 0.02, "past {past}: {pred} vs {shoot}");
        errs.push(e);
    }
    assert!(errs[1] < errs[0] / 5.0, "{errs:?}");
}

/// The case (the thesis's coupled scenario, force switch on): coupled K_d 80 000 at 1 % past the Hopf point. A run capped at 600 s grows
/// linearly (0.27 mm) and must not be called settled; 2 000 s reach the stable large cycle that
/// shooting finds beyond the subcritical point's folds (2.99 mm).
#[test]
fn a_capped_linear_growth_is_not_a_settled_cycle() {
    let sc = scenario("ch8-coupled.toml");
    let base = ["analyze", "hopf", &sc, "--kd", "80000"];
    let mut a = base.to_vec();
    a.extend(["--max-duration-s", "600"]);
    let short = emslev_json(&a);
    assert_eq!(short["limit_cycle"]["settled"], false, "{short}");
    assert_eq!(short["normal_form"]["kind"], "subcritical");
    let mut a = base.to_vec();
    a.extend(["--max-duration-s", "2000"]);
    let long = emslev_json(&a);
    assert_eq!(long["limit_cycle"]["settled"], true, "{long}");
    let stable: Vec<_> = long["cycles"]["at_simulated"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["stable"] == true)
        .collect();
    assert_eq!(stable.len(), 1, "{long}");
    let (a_sim, a_shoot) = (
        f(&long["limit_cycle"]["amplitude_m"]),
        f(&stable[0]["amplitude"]),
    );
    assert!(
        (a_sim - a_shoot).abs() < 5e-3 * a_shoot,
        "{a_sim} vs {a_shoot}"
    );
    assert!((2.9e-3..3.1e-3).contains(&a_shoot), "{a_shoot}");
}

/// The Hopf type per region (README "where the thesis differs"): supercritical in the rigid
/// model, in the coupled model supercritical below K_d ≈ 67 800 and subcritical above, and
/// subcritical with vehicle-position feedback at K_d 56 000.
#[test]
fn hopf_type_per_region() {
    let kind = |args: &[&str]| {
        let mut a = vec!["analyze", "hopf", "--max-duration-s", "1"];
        a.extend_from_slice(args);
        emslev_json(&a)["normal_form"]["kind"]
            .as_str()
            .unwrap()
            .to_string()
    };
    for kd in ["28000", "40000", "80000"] {
        assert_eq!(kind(&["--kd", kd]), "supercritical", "rigid K_d {kd}");
    }
    let sc = scenario("ch8-coupled.toml");
    let c = [sc.as_str()];
    assert_eq!(
        kind(&[&c[..], &["--kd", "67500"]].concat()),
        "supercritical"
    );
    assert_eq!(kind(&[&c[..], &["--kd", "68100"]].concat()), "subcritical");
    assert_eq!(
        kind(
            &[
                &c[..],
                &["--kd", "56000", "--set", "controller.feedback=vehicle"]
            ]
            .concat()
        ),
        "subcritical"
    );
}

/// `analyze cycles` over K_p for the thesis's coupled scenario at K_d 80 000: the branch leaves the Hopf
/// point unstable and backwards (subcritical), every fold flips the stability of the branch and
/// nothing else does, the CSV holds every orbit and the PNG is drawn.
#[test]
fn bifurcation_diagram_of_the_subcritical_coupled_loop() {
    let dir = TempDir::new("cycles");
    let (csv, png) = (dir.path("bif.csv"), dir.path("bif.png"));
    let sc = scenario("ch8-coupled.toml");
    let v = emslev_json(&[
        "analyze",
        "cycles",
        &sc,
        "--set",
        "controller.kd=80000",
        "--param",
        "controller.kp=100000:200000:21",
        "--max-points",
        "120",
        "--csv",
        &csv,
        "--png",
        &png,
    ]);
    let b = v["branches"].as_array().unwrap();
    assert_eq!(b.len(), 1, "{v}");
    let hopf = f(&b[0]["hopf"]["value"]);
    let stab = emslev_json(&["analyze", "stability", &sc, "--set", "controller.kd=80000"]);
    assert!(
        (hopf - f(&stab["kp_max"])).abs() < 1e-6 * hopf,
        "{hopf} vs {stab}"
    );
    let orbits = b[0]["orbits"].as_array().unwrap();
    assert!(orbits.len() > 50, "{}", b[0]["stopped"]);
    assert_eq!(orbits[0]["stable"], false);
    assert!(
        f(&orbits[1]["p"]) < hopf,
        "subcritical: the branch bends back"
    );
    let folds = b[0]["folds"].as_array().unwrap();
    let flips = orbits
        .windows(2)
        .filter(|w| w[0]["stable"] != w[1]["stable"])
        .count();
    assert!(folds.len() >= 2, "{folds:?}");
    assert_eq!(flips, folds.len(), "{folds:?}");
    // The lowest fold bounds the unstable cycles: below it no cycle is born at the Hopf point.
    let lowest = folds
        .iter()
        .map(|x| f(&x["p"]))
        .fold(f64::INFINITY, f64::min);
    assert!(lowest < hopf && lowest > 0.98 * hopf, "{lowest}");
    let rows = std::fs::read_to_string(&csv).unwrap().lines().count();
    assert_eq!(rows, orbits.len() + 1);
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
}

/// `study basin --edge`: between the fold (K_p 111 516) and the Hopf point (112 481) of the
/// coupled K_d 80 000 loop the equilibrium is ringed by unstable cycles; the study finds the
/// ones `analyze hopf` finds at that K_p, and runs started just inside the bisected edge
/// follow one of them for a period or more (the edge is its stable manifold there). The thesis
/// loop has no unstable cycle; its edge runs pass neither it nor the negative-current saddle
/// (they graze the rail), which the study says.
#[test]
fn basin_edge_names_the_unstable_cycle_that_bounds_it() {
    let sc = scenario("ch8-coupled.toml");
    let v = emslev_json(&[
        "study",
        "basin",
        &sc,
        "--set",
        "controller.kd=80000",
        "--set",
        "controller.kp=112000",
        "--set",
        "sim.duration_s=30",
        "--edge",
        "--gap",
        "0.0125:0.0175:5",
        "--gap-rate=-0.14:0.14:5",
    ]);
    let e = &v["edge"];
    let amps: Vec<f64> = e["unstable_cycles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| f(&c["amplitude_m"]))
        .collect();
    let h = emslev_json(&[
        "analyze",
        "hopf",
        &sc,
        "--kd",
        "80000",
        "--max-duration-s",
        "1",
        "--past",
        &format!("{}", 1.0 - 112000.0 / 112481.43568710449),
    ]);
    let mirror: Vec<f64> = h["cycles"]["at_mirror"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["stable"] == false)
        .map(|o| f(&o["amplitude"]))
        .collect();
    assert_eq!(amps.len(), mirror.len(), "{amps:?} vs {mirror:?}");
    for (a, b) in amps.iter().zip(&mirror) {
        assert!((a - b).abs() < 1e-3 * b, "{amps:?} vs {mirror:?}");
    }
    assert!(f(&e["via_cycle"]) >= 1.0, "{e}");
    let t = emslev_json(&[
        "study",
        "basin",
        &scenario("ch6-pd.toml"),
        "--edge",
        "--gap",
        "0.01:0.03:6",
        "--gap-rate=-0.6:0.6:5",
    ]);
    let te = &t["edge"];
    assert!(te["unstable_cycles"].as_array().unwrap().is_empty());
    assert!((f(&te["saddle"][0]) - 1.313684e-3).abs() < 1e-8, "{te}");
    assert_eq!(f(&te["via_cycle"]), 0.0);
    assert!(f(&te["via_neither"]) > 0.0);
}
