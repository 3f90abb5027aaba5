#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! FMI export: `emslev export fmu` writes a block of a scenario as a co-simulation FMU, checked by
//! code none of us wrote — FMPy's validator and its FMI 3.0 / 2.0 bindings (a small master,
//! `fmus/master.py`, steps the exported plant, controller and track together) — against
//! emslev's own tick engine, bit for bit; and an exported plant run back as the plant block of
//! `emslev run`, byte for byte.

mod fmus;
mod harness;

use harness::TempDir;
use std::process::Command;

/// `emslev export fmu SCENARIO --block B --out OUT` with extra arguments; asserts success.
fn export(scenario: &str, block: &str, out: &str, extra: &[&str]) {
    let mut a = vec!["export", "fmu", scenario, "--block", block, "--out", out];
    a.extend_from_slice(extra);
    let o = harness::emslev(&a);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{a:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(said.starts_with("wrote ") && said.contains(block), "{said}");
}

fn python(code: &str, args: &[&str]) -> String {
    let o = Command::new(fmus::fmpy_python())
        .arg("-c")
        .arg(code)
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "python: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Every exported block — the thesis's plant, track and controller, the guideway model's
/// vehicle (`plant`), beams (`track`), one of its controllers and choppers — passes FMPy's
/// `validate_fmu` with no problem, for FMI 3.0 and 2.0, and simulates in FMPy
/// (`simulate_fmu`, 200 communication points): the run events come out as outputs (run-started
/// at t = 0).
#[test]
fn exported_fmus_pass_fmpy_validation_and_simulate() {
    let dir = TempDir::new("fmi-export-validate");
    let cases = [
        ("ch8-coupled.toml", "plant"),
        ("ch8-coupled.toml", "track"),
        ("ch8-coupled.toml", "controller"),
        ("guideway-simply-supported.toml", "plant"),
        ("guideway-simply-supported.toml", "track"),
        ("guideway-simply-supported.toml", "controller/3"),
        ("guideway-simply-supported.toml", "chopper/2"),
    ];
    let mut files = Vec::new();
    for (i, (sc, block)) in cases.iter().enumerate() {
        for v in ["3", "2"] {
            let out = dir.path(&format!("b{i}-fmi{v}.fmu"));
            export(&harness::scenario(sc), block, &out, &["--fmi", v]);
            files.push(out);
        }
    }
    let code = r#"
import sys, json
from fmpy.validation import validate_fmu
from fmpy import simulate_fmu, read_model_description
out = {}
for f in sys.argv[1:]:
    problems = validate_fmu(f)
    md = read_model_description(f)
    step = float(md.defaultExperiment.stepSize)
    r = simulate_fmu(f, stop_time=200 * step, output_interval=step)
    names = r.dtype.names
    ev = [n for n in names if n.endswith("events.kind")]
    out[f] = dict(problems=problems, rows=len(r), first_event=float(r[ev[0]][0]) if ev else None,
                  version=md.fmiVersion, outputs=len(names) - 1)
print(json.dumps(out))
"#;
    let args: Vec<&str> = files.iter().map(String::as_str).collect();
    let v: serde_json::Value = serde_json::from_str(&python(code, &args)).unwrap();
    for f in &files {
        let r = &v[f.as_str()];
        assert_eq!(r["problems"], serde_json::json!([]), "{f}: {r}");
        assert_eq!(r["rows"], 201, "{f}: {r}");
        assert!(r["outputs"].as_u64().unwrap() >= 1, "{f}: {r}");
        let want = if f.contains("-fmi3") { "3.0" } else { "2.0" };
        assert_eq!(r["version"], want, "{f}");
        if !r["first_event"].is_null() {
            // run-started (1) at t = 0.
            assert_eq!(r["first_event"], 1.0, "{f}: {r}");
        }
    }
}

/// The coupled model's plant (FMI 3.0), controller (FMI 2.0) and track (FMI 3.0), exported and
/// stepped together by FMPy (`fmus/master.py`: connections by name, outputs in dependency
/// order, one tick per communication step), give `emslev simulate --engine tick`'s trajectory
/// of the same scenario bit for bit — at gains and a start that are not the thesis's.
#[test]
fn fmpy_stepping_the_exported_blocks_reproduces_the_tick_engine() {
    let dir = TempDir::new("fmi-export-master");
    let sc = harness::scenario("ch8-coupled.toml");
    let set = [
        "--set",
        "controller.kp=52000",
        "--set",
        "controller.kd=61000",
        "--set",
        "initial.gap_m=0.0153",
        "--set",
        "vehicle.mass_kg=14500",
        "--set",
        "sim.duration_s=0.03",
    ];
    let (p, c, t) = (dir.path("p.fmu"), dir.path("c.fmu"), dir.path("t.fmu"));
    export(&sc, "plant", &p, &set);
    export(&sc, "controller", &c, &[&set[..], &["--fmi", "2"]].concat());
    export(&sc, "track", &t, &set);
    let csv = dir.path("tick.csv");
    let mut a = vec!["simulate", sc.as_str(), "--engine", "tick", "--csv", &csv];
    a.extend_from_slice(&["--sample-s", "1e-5"]);
    a.extend_from_slice(&set);
    let o = harness::emslev(&a);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cols = [
        "/plant/state.position_m",
        "/plant/state.velocity_m_s",
        "/track/deflection.deflection_m",
        "/track/deflection.deflection_rate_m_s",
        "/plant/state.current_a",
        "/plant/state.voltage_v",
        "/plant/state.gap_m",
        "/plant/state.force_n",
    ];
    let master = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fmus/master.py");
    let o = Command::new(fmus::fmpy_python())
        .arg(&master)
        .args(["1e-5", "0.03", &cols.join(",")])
        .args([&p, &c, &t])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = |text: &str| -> Vec<Vec<f64>> {
        text.lines()
            .skip(1)
            .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
            .collect()
    };
    let fmpy = rows(&String::from_utf8_lossy(&o.stdout));
    let tick = rows(&std::fs::read_to_string(&csv).unwrap());
    assert_eq!(fmpy.len(), 3001);
    assert_eq!(tick.len(), fmpy.len());
    for (k, (a, b)) in fmpy.iter().zip(&tick).enumerate() {
        for j in 1..a.len() {
            assert_eq!(
                a[j].to_bits(),
                b[j].to_bits(),
                "tick {k}, {}: FMPy {} tick engine {}",
                cols[j - 1],
                a[j],
                b[j]
            );
        }
    }
    // The loop moved: the comparison is of a trajectory, not of a rest.
    let gap: Vec<f64> = tick.iter().map(|r| r[7]).collect();
    assert!((gap[0] - 0.0153).abs() < 1e-12, "{}", gap[0]);
    assert!(
        (gap[3000] - gap[0]).abs() > 1e-6,
        "{} {}",
        gap[0],
        gap[3000]
    );
}

/// The `[blocks."plant"]` entry that runs the exported FMU `fmu` (named `as_written` in the
/// entry) back as the plant.
fn plant_entry(fmu: &str, as_written: &str) -> String {
    let d = emslev_fmu::Fmu::inspect(std::path::Path::new(fmu)).unwrap();
    emslev_cosim::models::fmu::export::entry_by_name("plant", as_written, &d)
}

/// Round trip: the coupled model's plant exported as an FMU and run back as the plant block of
/// `emslev run` (its own process, `fmu-node`) records every channel the built-in plant's run
/// records, byte for byte — the run events included.
#[test]
fn an_exported_plant_runs_back_as_the_plant_byte_for_byte() {
    let dir = TempDir::new("fmi-export-roundtrip");
    let base = std::fs::read_to_string(harness::scenario("ch8-coupled.toml")).unwrap();
    let base = base.replace("duration_s = 5.0", "duration_s = 0.05");
    let sc = dir.path("coupled.toml");
    std::fs::write(&sc, &base).unwrap();
    let fmu = dir.path("plant.fmu");
    export(&sc, "plant", &fmu, &[]);
    let with = dir.path("with-fmu.toml");
    std::fs::write(&with, format!("{base}\n{}", plant_entry(&fmu, "plant.fmu"))).unwrap();
    let (a, b) = (dir.path("built-in.mcap"), dir.path("fmu.mcap"));
    harness::run_ok(&[&sc, "--out", &a]);
    harness::run_ok(&[&with, "--out", &b]);
    let (pa, pb) = (harness::payloads(&a), harness::payloads(&b));
    assert!(pa.len() >= 5, "{:?}", pa.keys());
    for (topic, samples) in &pa {
        assert!(!samples.is_empty(), "{topic}");
        assert!(
            pb.get(topic) == Some(samples),
            "{topic}: {} samples built in, {:?} with the exported plant",
            samples.len(),
            pb.get(topic).map(Vec::len)
        );
    }
    assert_eq!(pa["/plant/state"].len(), 5001);
}

/// What `export fmu` refuses, exit 2, naming what.
#[test]
fn export_refusals_exit_2_and_say_why() {
    let dir = TempDir::new("fmi-export-refusals");
    let sc = harness::scenario("ch8-coupled.toml");
    let out = dir.path("x.fmu");
    let with_blocks = dir.path("blocks.toml");
    std::fs::write(
        &with_blocks,
        format!(
            "{}\n[blocks.\"controller\"]\nfmu = \"x.fmu\"\n",
            std::fs::read_to_string(&sc).unwrap()
        ),
    )
    .unwrap();
    let missing = dir.path("missing.so");
    let cases: [(Vec<&str>, &str); 5] = [
        (
            vec!["export", "fmu", &sc, "--block", "magnet", "--out", &out],
            "no block `magnet` in this scenario's graph (its blocks: track, plant, controller)",
        ),
        (
            vec![
                "export",
                "fmu",
                &with_blocks,
                "--block",
                "plant",
                "--out",
                &out,
            ],
            "blocks.controller",
        ),
        (
            vec![
                "export", "fmu", &sc, "--block", "plant", "--out", &out, "--fmi", "1",
            ],
            "--fmi",
        ),
        (
            vec![
                "export",
                "fmu",
                &sc,
                "--block",
                "plant",
                "--out",
                &out,
                "--library",
                &missing,
            ],
            "missing.so",
        ),
        (
            vec![
                "export",
                "fmu",
                &sc,
                "--block",
                "plant",
                "--out",
                &out,
                "--set",
                "vehicle.mass_kg=-1",
            ],
            "vehicle.mass_kg",
        ),
    ];
    for (args, needle) in cases {
        let o = harness::emslev(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!std::path::Path::new(&out).exists(), "{args:?} wrote {out}");
    }
}
