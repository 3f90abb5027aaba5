#![allow(clippy::unwrap_used)] // tests: a panic is a failure
//! Property tests of the scenario parser and its `--set` overrides (issue 8): whatever the
//! text, parsing returns a value or one clear error — no panic, no hang, a bounded message.

use emslev_model::Scenario;
use proptest::prelude::*;

/// Keys a scenario has, to make overrides that reach the validator.
const KEYS: &[&str] = &[
    "vehicle.mass_kg",
    "magnet.turns",
    "magnet.pole_area_m2",
    "magnet.resistance_ohm",
    "magnet.target_gap_m",
    "track.mass_kg",
    "track.stiffness_n_per_m",
    "track.damping_ratio",
    "controller.kp",
    "controller.kd",
    "controller.ki",
    "controller.voltage_limit_v",
    "controller.period_ticks",
    "initial.gap_m",
    "sim.tick_s",
    "sim.duration_s",
    "sim.substeps",
    "sim.rtol",
    "sim.seed",
    "latency.sensor_ticks",
    "latency.sensor_s",
    "latency.actuator_jitter_ticks",
    "latency.sensor_drop",
    "model.kind",
];

fn check(r: Result<Scenario, emslev_model::ConfigError>) {
    if let Err(e) = r {
        let m = e.to_string();
        assert!(!m.is_empty());
        assert!(!m.contains('\n'), "one line: {m:?}");
        assert!(
            m.chars().count() < 600,
            "bounded: {} chars",
            m.chars().count()
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Any text as a scenario file.
    #[test]
    fn any_text_is_parsed_or_refused_in_one_line(text in "\\PC{0,400}") {
        check(Scenario::from_toml_str(&text, "p.toml", &[]));
    }

    /// TOML-ish text built from the real sections and keys with random values.
    #[test]
    fn scenario_like_text(
        lines in proptest::collection::vec(
            (0..KEYS.len(), prop_oneof![
                any::<f64>().prop_map(|v| format!("{v:e}")),
                any::<i64>().prop_map(|v| v.to_string()),
                "[a-z\"\\[\\]{}=.,-]{0,12}".prop_map(|s| s),
            ]),
            0..12,
        )
    ) {
        let mut text = String::new();
        for (k, v) in lines {
            let (sec, key) = KEYS[k].split_once('.').unwrap();
            text += &format!("[{sec}]\n{key} = {v}\n");
        }
        check(Scenario::from_toml_str(&text, "p.toml", &[]));
    }

    /// Random `--set` overrides, on real keys and on garbage.
    #[test]
    fn any_override(
        k in 0..KEYS.len(),
        v in prop_oneof![
            any::<f64>().prop_map(|v| v.to_string()),
            any::<u64>().prop_map(|v| v.to_string()),
            "\\PC{0,40}",
        ],
        garbage in "\\PC{0,40}",
    ) {
        check(Scenario::from_toml_str("", "p.toml", &[format!("{}={v}", KEYS[k])]));
        check(Scenario::from_toml_str("", "p.toml", &[garbage]));
    }
}
