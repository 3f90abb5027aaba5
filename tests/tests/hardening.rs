#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures; wall clock only for time-outs
//! Issue 8 (hardening), with the real binaries: bad input gets one clear line naming the
//! problem and exit 2 before anything starts; a record is never lost or trusted blindly.

#[allow(dead_code)] // each test crate uses part of the harness
mod harness;
use harness::*;

/// Runs `emslev args`, expects exit 2 and exactly one line on stderr holding every `needle`.
fn refused(args: &[&str], needles: &[&str]) {
    let out = emslev(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "emslev {args:?}: {err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "emslev {args:?}: not one line: {err}");
    assert!(lines[0].len() < 400, "emslev {args:?}: too long: {err}");
    for n in needles {
        assert!(lines[0].contains(n), "emslev {args:?}: {n:?} not in {err}");
    }
    assert!(!err.contains("\x1b["), "ANSI in {err}");
    assert!(
        !err.contains("panicked") && !err.contains("Backtrace"),
        "{err}"
    );
}

/// Every number that becomes a count or a size is checked before use (exit 2, the key named).
#[test]
fn counts_and_sizes_are_bounded_before_use() {
    let pd = scenario("ch6-pd.toml");
    let pd = pd.as_str();
    // Seconds of latency that would overflow the tick count (was: 2^64-1 ticks, no delay).
    refused(
        &["simulate", pd, "--set", "latency.sensor_s=1e30"],
        &["latency.sensor_s", "ticks"],
    );
    // A relative tolerance below f64's resolution (was: the adaptive step shrank forever).
    refused(
        &["simulate", pd, "--set", "sim.rtol=1e-30"],
        &["sim.rtol", "1e-30", "f64"],
    );
    refused(
        &["simulate", pd, "--set", "sim.substeps=4000000000"],
        &["sim.substeps", "at most"],
    );
    // Simulated time past u64 nanoseconds (was: saturating times).
    refused(
        &[
            "simulate",
            pd,
            "--set",
            "sim.tick_s=1000",
            "--set",
            "sim.duration_s=1e12",
        ],
        &["sim.duration_s", "ns"],
    );
    refused(
        &["simulate", pd, "--set", "sim.duration_s=1e6"],
        &["sim.duration_s", "1e10 ticks"],
    );
    // Grids whose product is astronomically large (was: abort with a backtrace / memory).
    refused(
        &[
            "study",
            "sweep",
            pd,
            "--grid",
            "controller.kp=1:2:100000",
            "--grid",
            "controller.kd=1:2:100000",
            "--grid",
            "controller.ki=0:1:100000",
            "--csv",
            "/nonexistent/never-written.csv",
        ],
        &["--grid", "points", "at most"],
    );
    refused(
        &[
            "analyze",
            "stability-map",
            pd,
            "--kp",
            "0:1:100000",
            "--kd",
            "0:1:100000",
        ],
        &["cells", "at most"],
    );
}

/// Error text: one line, the file position for TOML syntax, the problem in words, long
/// values cut.
#[test]
fn scenario_errors_are_one_line_with_the_position_in_words() {
    let d = TempDir::new("errtext");
    let bad = d.path("bad.toml");
    std::fs::write(&bad, "# a comment\n[sim\ntick_s = 1e-5\n").unwrap();
    refused(&["simulate", &bad], &["bad.toml:2:", "TOML"]);
    let kind = d.path("kind.toml");
    std::fs::write(&kind, "[model]\nkind = \"rigidd\"\n").unwrap();
    refused(
        &["simulate", &kind],
        &["model.kind", "unknown value", "rigidd"],
    );
    let ty = d.path("type.toml");
    std::fs::write(&ty, "[sim]\ntick_s = \"fast\"\n").unwrap();
    refused(&["simulate", &ty], &["sim.tick_s", "expected a number"]);
    let long = format!("sim.seed={}", "x".repeat(5000));
    refused(&["simulate", "--set", &long], &["sim.seed"]);
    refused(
        &["simulate", "--set", "sim.seed=-1"],
        &["sim.seed", "whole number"],
    );
}
