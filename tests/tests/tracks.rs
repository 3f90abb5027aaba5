#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 30 (part 4): `emslev study tracks`, the same vehicle at the same speeds over each
//! track model. Each row is the run `study speed` makes over the same track set by its keys
//! (so the comparison is of the models, not of a second implementation); the SDOF track is the
//! thesis's eq. 3.1 beam, 48EI/L³ on m'·1 m, written out here for a section given directly;
//! the table as CSV and PNG; a scenario that is not the guideway model refused, exit 2.

mod harness;
use harness::*;

const SC: &str = "[model]\nkind = \"guideway\"\n[vehicle]\nmass_kg = 61200\nmagnets_m = [-7.5, -2.5, 2.5, 7.5]\nspeed_m_s = 100\n[guideway]\nbending_stiffness_n_m2 = 5e10\nmass_per_m_kg = 1700\nshear_stiffness_n = 6e9\nrotary_inertia_kg_m = 1900\nspan_m = 24\nspans = 12\nmodes = 4\n[controller]\nkp = 40000\nkd = 56000\n[sim]\nduration_s = 0.3\n";

#[test]
fn study_tracks_compares_the_track_models_run_by_run() {
    let dir = TempDir::new("tracks");
    let sc = dir.path("t.toml");
    std::fs::write(&sc, SC).unwrap();
    let (csv, png) = (dir.path("t.csv"), dir.path("t.png"));
    let v = emslev_json(&[
        "study",
        "tracks",
        &sc,
        "--speed",
        "150:450:2",
        "--csv",
        &csv,
        "--png",
        &png,
    ]);
    let names: Vec<&str> = v["tracks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "sdof",
            "simple-eb",
            "continuous-eb",
            "continuous-timoshenko",
            "periodic-line"
        ]
    );
    // The thesis's SDOF beam: 48EI/L³ on m'·1 m.
    let k = 48.0 * 5e10 / 24f64.powi(3);
    let f = (k / 1700.0).sqrt() / std::f64::consts::TAU;
    let what = v["tracks"][0]["what"].as_str().unwrap();
    assert!(
        what.contains(&format!("{k:.4e}")) && what.contains(&format!("{f:.2} Hz")),
        "{what}"
    );
    let pts = v["points"].as_array().unwrap();
    assert_eq!(pts.len(), 10);
    // Every row is `study speed`'s over the same track.
    let keys: [(&str, &[&str]); 5] = [
        (
            "sdof",
            &[
                "guideway.modes=1",
                "guideway.mode_mass_kg=1700",
                &format!("guideway.mode_stiffness_n_m={k}"),
            ],
        ),
        ("simple-eb", &[]),
        ("continuous-eb", &["guideway.layout=\"continuous\""]),
        (
            "continuous-timoshenko",
            &[
                "guideway.layout=\"continuous\"",
                "guideway.theory=\"timoshenko\"",
            ],
        ),
        ("periodic-line", &["guideway.layout=\"periodic\""]),
    ];
    for (name, sets) in keys {
        let mut a = vec!["study", "speed", sc.as_str(), "--speed", "150:450:2"];
        for s in sets {
            a.extend(["--set", s]);
        }
        let st = emslev_json(&a);
        for (i, p) in st["points"].as_array().unwrap().iter().enumerate() {
            let row = pts.iter().filter(|r| r["track"] == name).nth(i).unwrap();
            let worst = p["max_gap_deviation_m"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .fold(0.0, f64::max);
            assert_eq!(
                row["max_gap_deviation_m"].as_f64().unwrap(),
                worst,
                "{name} {i}"
            );
            assert_eq!(row["sperling_wz"], p["sperling_wz"], "{name} {i}");
        }
    }
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 11);
    assert!(text.starts_with("track,speed_kmh,max_gap_deviation_m"));
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    let o = emslev(&["study", "tracks"]);
    assert_eq!(o.status.code(), Some(2));
}
