//! The `emslev` command line as a user meets it: help text, bad input, exit codes.

use std::process::Command;

fn emslev(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_emslev"))
        .args(args)
        .output()
        .expect("start emslev")
}

#[test]
fn help_lists_the_commands() {
    let out = emslev(&["--help"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for c in ["analyze", "simulate"] {
        assert!(text.contains(c), "{text}");
    }
    let out = emslev(&["analyze", "--help"]);
    let text = String::from_utf8_lossy(&out.stdout);
    for c in [
        "equilibrium",
        "eigen",
        "stability",
        "stability-map",
        "delay-margin",
        "hopf",
    ] {
        assert!(text.contains(c), "{text}");
    }
}

#[test]
fn bad_input_exits_2_with_one_line_naming_key_value_and_reason() {
    for (args, needle) in [
        (
            vec!["analyze", "equilibrium", "--set", "vehicle.mass_kg=0"],
            "vehicle.mass_kg = 0: must be greater than zero",
        ),
        (
            vec!["analyze", "equilibrium", "--set", "sim.tick_s=-1e-5"],
            "sim.tick_s = -1e-5",
        ),
        (
            vec!["analyze", "equilibrium", "--set", "magnet.target_gap_m=0"],
            "magnet.target_gap_m = 0",
        ),
        (
            vec!["analyze", "equilibrium", "--set", "controller.kp=nan"],
            "controller.kp = NaN: must be a finite number",
        ),
        (
            vec!["analyze", "equilibrium", "--set", "vehicle.colour=red"],
            "vehicle.colour: unknown field",
        ),
        (
            vec!["analyze", "equilibrium", "--set", "controller.kd=fast"],
            "controller.kd: wrong type",
        ),
        (
            vec!["simulate", "--set", "model.kind=maglev"],
            "model.kind: unknown value `maglev`",
        ),
        (
            vec![
                "analyze",
                "stability",
                "--set",
                "model.kind=rigid-fixed-current",
            ],
            "no voltage input",
        ),
        (
            vec!["analyze", "delay-margin", "--set", "controller.kd=0"],
            "unstable without delay",
        ),
        (
            vec!["analyze", "stability-map", "--kp", "0:1"],
            "expected START:END:N",
        ),
        (
            vec!["analyze", "equilibrium", "no/such/file.toml"],
            "cannot read scenario",
        ),
    ] {
        let out = emslev(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        // The message is the first line (clap adds a "try --help" hint after its own errors).
        let first = err.lines().next().unwrap_or("");
        assert!(first.contains(needle), "{args:?}: {err}");
    }
}

#[test]
fn a_scenario_file_with_an_unknown_key_is_refused() {
    let dir = std::env::temp_dir().join(format!("emslev-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("bad.toml");
    std::fs::write(&f, "[controller]\nkp = 20000.0\nkq = 1.0\n").unwrap();
    let out = emslev(&["simulate", f.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(err.contains("controller.kq"), "{err}");
    std::fs::write(&f, "[controller\nkp = 1").unwrap();
    let out = emslev(&["simulate", f.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not valid TOML"));
    std::fs::remove_dir_all(&dir).unwrap();
}
