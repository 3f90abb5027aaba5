#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! FMI: the Modelica Association's Reference FMUs (`fmus`: built from source with CMake for FMI
//! 3.0 and 2.0) stepped through emslev-fmu and compared with the reference results upstream
//! ships beside each model (`*_out.csv`, made by upstream's own importer) — code none of us
//! wrote on both sides — and FMUs as blocks of emslev's graph in every runner.

mod fmus;
mod harness;

use emslev_cosim::msg::{names, PlantStateMsg, SignalMsg};
use emslev_fmu::{Causality, Fmu, FmuError, StepEnd, Variable};
use fmus::{fmu, vendor};
use harness::TempDir;

/// The reference result: its column names and rows (arrays as their elements in order).
fn reference(name: &str) -> (Vec<String>, Vec<Vec<Vec<f64>>>) {
    let text =
        std::fs::read_to_string(vendor().join(name).join(format!("{name}_out.csv"))).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .filter(|l| !l.is_empty())
        .map(|l| {
            l.split(',')
                .map(|c| {
                    c.split_whitespace()
                        .map(|t| match t {
                            "true" => 1.0,
                            "false" => 0.0,
                            _ => t.parse().unwrap_or(f64::NAN),
                        })
                        .collect()
                })
                .collect()
        })
        .collect();
    (head, rows)
}

/// Steps `name` (FMI `version`) as upstream's reference run did — communication points at the
/// CSV's times — and compares every floating-point output column; returns the rows compared.
fn check_against_reference(version: u8, name: &str) -> usize {
    let f = Fmu::open(&fmu(version, name)).unwrap();
    let d = &f.description;
    let (head, rows) = reference(name);
    let cols: Vec<(usize, &Variable)> = head
        .iter()
        .enumerate()
        .skip(1)
        .filter_map(|(i, n)| d.variable(n).filter(|v| v.ty.is_float()).map(|v| (i, v)))
        .collect();
    assert!(!cols.is_empty(), "{name}: no float column");
    let n_of = |v: &Variable| d.elements(v, &|_| None).max(1);
    let mut inst = f.instantiate(name).unwrap();
    let t_end = rows.last().unwrap()[0][0];
    inst.enter_initialization(0.0, t_end).unwrap();
    inst.exit_initialization().unwrap();
    let mut t = 0.0;
    for (r, row) in rows.iter().enumerate() {
        let tr = row[0][0];
        if r > 0 {
            let h = tr - t;
            assert_eq!(
                inst.do_step(t, h).unwrap(),
                StepEnd::Done,
                "{name} at t = {t}"
            );
            t = tr;
        }
        for &(i, v) in &cols {
            let mut got = vec![0.0; n_of(v)];
            inst.get(v, &mut got).unwrap();
            let want = &row[i];
            assert_eq!(got.len(), want.len(), "{name}.{} at t = {tr}", v.name);
            for (g, w) in got.iter().zip(want) {
                assert!(
                    (g - w).abs() <= 1e-12 * (1.0 + w.abs()),
                    "FMI {version} {name}.{} at t = {tr}: {g} against the reference {w}",
                    v.name
                );
            }
        }
    }
    inst.terminate().unwrap();
    rows.len()
}

/// What emslev-fmu reads of `name`'s float outputs stepping at the CSV's communication points,
/// row by row (time first).
fn stepped(version: u8, name: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let f = Fmu::open(&fmu(version, name)).unwrap();
    let d = &f.description;
    let (head, rows) = reference(name);
    let outs: Vec<&Variable> = head
        .iter()
        .skip(1)
        .filter_map(|n| {
            d.variable(n)
                .filter(|v| v.ty.is_float() && v.dims.is_empty())
        })
        .collect();
    let mut inst = f.instantiate(name).unwrap();
    inst.enter_initialization(0.0, rows.last().unwrap()[0][0])
        .unwrap();
    inst.exit_initialization().unwrap();
    let mut t = 0.0;
    let mut got = Vec::new();
    for (r, row) in rows.iter().enumerate() {
        if r > 0 {
            inst.do_step(t, row[0][0] - t).unwrap();
            t = row[0][0];
        }
        let mut line = vec![t];
        for v in &outs {
            let mut x = [0.0];
            inst.get(v, &mut x).unwrap();
            line.push(x[0]);
        }
        got.push(line);
    }
    (outs.iter().map(|v| v.name.clone()).collect(), got)
}

/// FMPy (0.3.32 from PyPI, a master none of us wrote) simulating the same FMUs with the same
/// communication step gives what emslev-fmu's stepping gives, to 1e-12.
#[test]
fn fmpy_steps_the_reference_fmus_as_emslev_does() {
    let py = fmus::fmpy_python();
    for v in [3u8, 2] {
        for name in ["Dahlquist", "VanDerPol", "BouncingBall"] {
            let (names, ours) = stepped(v, name);
            let (t_end, dt) = (ours.last().unwrap()[0], ours[1][0] - ours[0][0]);
            let script = format!(
                "import sys\nfrom fmpy import simulate_fmu\n\
                 r = simulate_fmu(sys.argv[1], start_time=0, stop_time={t_end:?}, output_interval={dt:?}, fmi_type='CoSimulation', output={names:?})\n\
                 for row in r: print(','.join(repr(float(x)) for x in row))\n"
            );
            let out = std::process::Command::new(&py)
                .args(["-c", &script])
                .arg(fmu(v, name))
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "FMPy on {name}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let theirs: Vec<Vec<f64>> = String::from_utf8_lossy(&out.stdout)
                .lines()
                .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
                .collect();
            assert_eq!(theirs.len(), ours.len(), "FMI {v} {name}: rows");
            for (a, b) in ours.iter().zip(&theirs) {
                for (x, y) in a.iter().zip(b) {
                    assert!(
                        (x - y).abs() <= 1e-12 * (1.0 + y.abs()),
                        "FMI {v} {name} at t = {}: emslev {x}, FMPy {y}",
                        a[0]
                    );
                }
            }
        }
    }
}

#[test]
fn dahlquist_van_der_pol_and_the_bouncing_ball_follow_upstreams_results_in_fmi_3_and_2() {
    for v in [3, 2] {
        // Dahlquist: x' = −x by forward Euler at 0.1 s (x_k = 0.9^k), 101 rows.
        assert_eq!(check_against_reference(v, "Dahlquist"), 101);
        assert_eq!(check_against_reference(v, "VanDerPol"), 2001);
        // The ball's bounces are state events the FMU handles inside doStep.
        assert_eq!(check_against_reference(v, "BouncingBall"), 301);
    }
}

#[test]
fn state_space_with_its_array_parameters_follows_upstreams_result() {
    assert_eq!(check_against_reference(3, "StateSpace"), 11);
}

/// Dahlquist's x_k = 0.9^k (its FMU's forward Euler at 0.1 s with k = 1), a closed form, and a
/// parameter set before initialisation changes it as the closed form says (k = 2: 0.8^k).
#[test]
fn a_parameter_set_before_initialisation_is_used() {
    for v in [3, 2] {
        let f = Fmu::open(&fmu(v, "Dahlquist")).unwrap();
        let d = &f.description;
        let k = d.variable("k").unwrap();
        assert!(k.is_settable_parameter());
        let x = d.variable("x").unwrap();
        let mut inst = f.instantiate("d").unwrap();
        inst.set(k, &[2.0]).unwrap();
        inst.enter_initialization(0.0, 10.0).unwrap();
        inst.exit_initialization().unwrap();
        let mut out = [0.0];
        for step in 1..=20 {
            inst.do_step((step - 1) as f64 * 0.1, 0.1).unwrap();
            inst.get(x, &mut out).unwrap();
            let want = 0.8f64.powi(step);
            assert!(
                (out[0] - want).abs() < 1e-12,
                "FMI {v} step {step}: {} vs {want}",
                out[0]
            );
        }
    }
}

/// Feedthrough's outputs follow its inputs within the step (a direct feedthrough, which its
/// model structure declares: the Mealy case), in both versions.
#[test]
fn feedthrough_outputs_follow_inputs_at_once_as_its_dependencies_say() {
    for v in [3, 2] {
        let f = Fmu::open(&fmu(v, "Feedthrough")).unwrap();
        let d = &f.description;
        let u = d.variable("Float64_continuous_input").unwrap();
        let y = d.variable("Float64_continuous_output").unwrap();
        assert_eq!(u.causality, Causality::Input);
        assert!(d.depends(y.vr, u.vr), "FMI {v}: y depends on u");
        let mut inst = f.instantiate("ft").unwrap();
        inst.enter_initialization(0.0, 2.0).unwrap();
        inst.exit_initialization().unwrap();
        let mut out = [0.0];
        for (i, x) in [3.5, -1.25, 1e-7].into_iter().enumerate() {
            inst.set(u, &[x]).unwrap();
            inst.get(y, &mut out).unwrap();
            assert_eq!(out[0], x, "FMI {v}");
            inst.do_step(i as f64 * 0.1, 0.1).unwrap();
        }
    }
}

/// A call the FMU refuses is an error naming the call, its status and the FMU's own message.
#[test]
fn a_refused_call_names_the_call_the_status_and_the_fmus_message() {
    let f = Fmu::open(&fmu(3, "Dahlquist")).unwrap();
    let mut inst = f.instantiate("d").unwrap();
    inst.enter_initialization(0.0, 1.0).unwrap();
    inst.exit_initialization().unwrap();
    // Past the stop time given at initialisation.
    let e = inst.do_step(0.0, 5.0).unwrap_err();
    let FmuError::Call { call, status } = &e else {
        panic!("{e:?}")
    };
    assert_eq!(*call, "fmi3DoStep");
    assert!(status.starts_with("Error: "), "{status}");
    assert!(status.contains("stop time"), "{status}");
}

fn zip_of(files: &[(&str, &[u8])]) -> tempfile::NamedTempFile {
    use std::io::Write;
    let f = tempfile::Builder::new()
        .prefix("emslev-fmu-test-")
        .suffix(".fmu")
        .tempfile()
        .unwrap();
    let mut z = zip::ZipWriter::new(f.reopen().unwrap());
    for (name, bytes) in files {
        z.start_file(*name, zip::write::SimpleFileOptions::default())
            .unwrap();
        z.write_all(bytes).unwrap();
    }
    z.finish().unwrap();
    f
}

/// Every malformed archive is refused with what is wrong, before anything is unpacked.
#[test]
fn malformed_fmus_are_refused_naming_what() {
    let refused = |files: &[(&str, &[u8])]| Fmu::open(zip_of(files).path()).unwrap_err();
    let cs = br#"<fmiModelDescription fmiVersion="3.0" modelName="m" instantiationToken="t">
        <CoSimulation modelIdentifier="m"/><ModelVariables/></fmiModelDescription>"#;
    // Not a zip.
    let text = tempfile::Builder::new()
        .prefix("emslev-fmu-test-")
        .tempfile()
        .unwrap();
    std::fs::write(text.path(), "not an archive").unwrap();
    let e = Fmu::open(text.path()).unwrap_err();
    assert!(matches!(e, FmuError::NotZip(_)), "{e}");
    assert!(e.to_string().starts_with("not a zip archive"), "{e}");
    assert_eq!(refused(&[("other.txt", b"x")]), FmuError::NoDescription);
    let e = refused(&[("modelDescription.xml", b"<fmiModelDescription fmiVersion=")]);
    assert!(matches!(e, FmuError::Xml(_)), "{e}");
    let e = refused(&[(
        "modelDescription.xml",
        b"<fmiModelDescription fmiVersion=\"3.0\">\n<a></b>",
    )]);
    assert!(e.to_string().contains("2:"), "the line is named: {e}");
    assert_eq!(
        refused(&[(
            "modelDescription.xml",
            br#"<fmiModelDescription fmiVersion="1.0"/>"#
        )]),
        FmuError::Version("1.0".into())
    );
    assert_eq!(
        refused(&[(
            "modelDescription.xml",
            br#"<fmiModelDescription fmiVersion="2.0"><ModelExchange modelIdentifier="m"/></fmiModelDescription>"#
        )]),
        FmuError::NoCoSimulation
    );
    assert_eq!(
        refused(&[
            ("modelDescription.xml", cs),
            ("binaries/win64/m.dll", b"MZ")
        ]),
        FmuError::NoBinary("binaries/x86_64-linux/m.so".into())
    );
    // A binary that is not a shared library: refused at instantiation, naming the call.
    let z = zip_of(&[
        ("modelDescription.xml", cs),
        ("binaries/x86_64-linux/m.so", b"not ELF"),
    ]);
    let f = Fmu::open(z.path()).unwrap();
    let e = f.instantiate("m").err().unwrap();
    assert!(
        matches!(
            &e,
            FmuError::Call {
                call: "fmi3InstantiateCoSimulation",
                ..
            }
        ),
        "{e}"
    );
}

/// The archive unpacks into a private directory that is gone once the FMU is dropped.
#[test]
fn the_unpacked_fmu_is_private_and_removed_when_dropped() {
    use std::os::unix::fs::PermissionsExt;
    let f = Fmu::open(&fmu(2, "Dahlquist")).unwrap();
    let dir = f.unpacked().to_path_buf();
    let mode = std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o700);
    assert!(dir.join("modelDescription.xml").exists());
    assert!(dir.join("binaries/linux64/Dahlquist.so").exists());
    drop(f);
    assert!(!dir.exists());
}

/// The thesis magnet's equilibrium voltage u₀ = R·δ₀·√(m g / k), k = μ₀N²A/4 (MODEL.md), for
/// the bundled ch6-pd scenario's values, computed here.
fn ch6_u0() -> f64 {
    let k = 4e-7 * std::f64::consts::PI * 800.0 * 800.0 * 0.25 / 4.0;
    9.71 * 0.015 * (15300.0 * 9.81 / k).sqrt()
}

/// ch6-pd with the Reference FMU `StateSpace` (FMI 3.0, a model none of us wrote) as its
/// controller: no states (A = B = C = 0) and y = D u with u = (gap, gap rate, 1), D's first row
/// (K_p, K_d, u₀ − K_p δ₀) — the PD law u₀ + K_p (δ − δ₀) + K_d δ̇ — written to a scenario file.
fn state_space_controller(dir: &TempDir, seconds: f64) -> String {
    let (kp, kd) = (20000.0, 28000.0);
    let zeros = format!("[{}]", ["0.0"; 9].join(", "));
    let text = format!(
        "{}\n[blocks.\"controller\"]\nfmu = \"{}\"\n\
         inputs = {{ \"u[1]\" = \"/plant/sensor.gap_m\", \"u[2]\" = \"/plant/sensor.gap_rate_m_s\", \"u[3]\" = 1.0 }}\n\
         outputs = {{ \"y[1]\" = \"/controller/voltage.voltage_v\" }}\n\
         parameters = {{ A = {zeros}, B = {zeros}, C = {zeros}, D = [{kp:?}, {kd:?}, {:?}, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] }}\n",
        std::fs::read_to_string(harness::scenario("ch6-pd.toml")).unwrap(),
        fmu(3, "StateSpace").display(),
        ch6_u0() - kp * 0.015,
    )
    .replace("duration_s = 10.0", &format!("duration_s = {seconds:?}"));
    let p = dir.path("state-space-pd.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// A controller FMU none of us wrote takes the controller's place and holds the vehicle: the
/// same gap trajectory as the built-in PD within 1e-9 m, tick for tick.
#[test]
fn a_state_space_fmu_takes_the_controllers_place_and_holds_the_vehicle() {
    let dir = TempDir::new("fmi-ss");
    let sc = state_space_controller(&dir, 3.0);
    let fmu_run =
        emslev_cosim::models::load_scenario(Some(std::path::Path::new(&sc)), &[]).unwrap();
    let g = emslev_cosim::graph::Graph::of(&fmu_run).unwrap();
    let c = &g.blocks[g.block("controller").unwrap()];
    assert_eq!(c.kind, "fmu");
    // StateSpace's y depends on u (no dependencies attribute): a Mealy input, read by the
    // outputs of the tick, as the built-in PD's.
    assert_eq!(c.inputs[0].stage, emslev_cosim::graph::Stage::Output);
    let builtin = emslev_cosim::models::load_scenario(
        Some(std::path::Path::new(&harness::scenario("ch6-pd.toml"))),
        &["sim.duration_s=3".into()],
    )
    .unwrap();
    let a: Vec<PlantStateMsg> = harness::engine_series(&fmu_run, names::STATE);
    let b: Vec<PlantStateMsg> = harness::engine_series(&builtin, names::STATE);
    assert_eq!(a.len(), 300_001);
    assert_eq!(a.len(), b.len());
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x.gap_m - y.gap_m).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-9, "largest gap difference {worst:e} m");
    // And it holds: within 0.6 mm of the target throughout, the swing dying away (poles near
    // −0.4 ± 23.4j 1/s: e^(−0.4·2) ≈ 0.45 from the first second to the last).
    assert!(a.iter().all(|m| (m.gap_m - 0.015).abs() < 6e-4));
    let swing = |r: std::ops::Range<usize>| {
        a[r].iter()
            .map(|m| (m.gap_m - 0.015).abs())
            .fold(0.0, f64::max)
    };
    assert!(swing(200_000..300_001) < 0.6 * swing(0..100_000));
}

/// The linear analyses, the tuners and `design lqr` analyse the model's own equations: with an
/// FMU in place of the controller they refuse by key (exit 2) rather than analyse the block the
/// FMU replaced; the engine's studies run it.
#[test]
fn analyses_of_the_model_refuse_a_scenario_whose_controller_is_an_fmu() {
    let dir = TempDir::new("fmi-analyse");
    let sc = state_space_controller(&dir, 0.05);
    for cmd in [
        vec!["analyze", "eigen", sc.as_str()],
        vec!["analyze", "stability", sc.as_str()],
        vec![
            "analyze",
            "locus",
            sc.as_str(),
            "--param",
            "controller.kp=10000:30000:3",
        ],
        vec!["tune", sc.as_str()],
    ] {
        let out = harness::emslev(&cmd);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{cmd:?}: {err}");
        assert!(
            err.contains("blocks.controller: ") && err.contains("replaces with an FMU"),
            "{cmd:?}: {err}"
        );
    }
}

/// An FMU block's record is byte-identical across the runners: the tick engine, every block a
/// thread (`--transport inproc`), every block its own process (`emslev run`, the FMU in
/// `fmu-node`), and `replay drive` of the FMU block from the record.
#[test]
fn an_fmu_blocks_record_is_identical_in_every_runner() {
    let dir = TempDir::new("fmi-runners");
    let sc = state_space_controller(&dir, 0.2);
    let s = emslev_cosim::models::load_scenario(Some(std::path::Path::new(&sc)), &[]).unwrap();
    let engine = harness::engine_payloads(&s);
    assert_eq!(engine[names::VOLTAGE].len(), 20_001);
    let (procs, inproc) = (dir.path("procs.mcap"), dir.path("inproc.mcap"));
    let tmp = dir.path("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    for extra in [
        &["--out", procs.as_str()][..],
        &["--out", &inproc, "--transport", "inproc"],
    ] {
        let mut a = vec!["run", sc.as_str()];
        a.extend_from_slice(extra);
        let out = emslev_tmp(&tmp, &a);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{a:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        // Nothing of the FMU is left unpacked, nor anything else of the run.
        assert!(unpacked(&tmp).is_empty(), "{:?}", unpacked(&tmp));
    }
    // The record keeps the events the launcher writes too; the channels the graph publishes
    // are the engine's, byte for byte.
    for (name, rec) in [("4 processes", &procs), ("in-process", &inproc)] {
        let p = harness::payloads(rec);
        for (topic, samples) in &engine {
            assert!(
                p.get(topic) == Some(samples),
                "{name}: {topic} differs from the tick engine"
            );
        }
    }
    let r = emslev_cosim::replay::drive(std::path::Path::new(&procs), "controller", &[]).unwrap();
    assert!(r.identical, "{r:?}");
    assert_eq!(r.samples, 20_001);
}

/// `emslev ARGS` with its temporary directory `tmp` (what it leaves there is its own).
fn emslev_tmp(tmp: &str, args: &[&str]) -> std::process::Output {
    std::process::Command::new(harness::bin("emslev"))
        .args(args)
        .env("TMPDIR", tmp)
        .output()
        .unwrap()
}

/// What is left in a temporary directory.
fn unpacked(tmp: &str) -> Vec<String> {
    std::fs::read_dir(tmp)
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// Reference FMUs as new instances beside the thesis's blocks, their outputs on topics of their
/// own: with the communication step of upstream's reference run (`period_ticks`: 0.1 s of
/// 10 µs ticks), the recorded samples at its communication points are upstream's results.
#[test]
fn reference_fmus_run_as_new_instances_and_follow_upstreams_results() {
    let dir = TempDir::new("fmi-new");
    for v in [3u8, 2] {
        let text = format!(
            "{}\n[blocks.\"dahlquist\"]\nfmu = \"{}\"\noutputs = {{ x = \"/dahlquist/x\" }}\nperiod_ticks = 10000\n\
             [blocks.\"vdp\"]\nfmu = \"{}\"\noutputs = {{ x0 = \"/vdp/x0\", x1 = \"/vdp/x1\" }}\nperiod_ticks = 1000\n",
            std::fs::read_to_string(harness::scenario("ch6-pd.toml")).unwrap(),
            fmu(v, "Dahlquist").display(),
            fmu(v, "VanDerPol").display(),
        )
        .replace("duration_s = 10.0", "duration_s = 2.0");
        let sc = dir.path(&format!("new-{v}.toml"));
        std::fs::write(&sc, text).unwrap();
        let s = emslev_cosim::models::load_scenario(Some(std::path::Path::new(&sc)), &[]).unwrap();
        for (topic, model, col, every) in [
            ("/dahlquist/x", "Dahlquist", 1, 10_000usize),
            ("/vdp/x0", "VanDerPol", 1, 1000),
            ("/vdp/x1", "VanDerPol", 2, 1000),
        ] {
            let got: Vec<SignalMsg> = harness::engine_series(&s, topic);
            assert_eq!(got.len(), 200_001);
            let (_, rows) = reference(model);
            let mut compared = 0;
            for (r, row) in rows.iter().enumerate() {
                let k = r * every;
                if k >= got.len() {
                    break;
                }
                let want = row[col][0];
                let g = got[k].value;
                assert!(
                    (g - want).abs() <= 1e-12 * (1.0 + want.abs()),
                    "FMI {v} {topic} at t = {}: {g} against {want}",
                    row[0][0]
                );
                compared += 1;
            }
            assert!(compared >= 20, "{topic}: {compared} points");
        }
    }
}

/// Bad `[blocks]` entries are refused before anything starts, exit 2, naming the key and what
/// is wrong — for `run` and `simulate` alike (the scenario loader they share).
#[test]
fn bad_fmu_entries_are_refused_by_key_with_exit_2() {
    let dir = TempDir::new("fmi-bad");
    let ss = fmu(3, "StateSpace");
    let dq = fmu(2, "Dahlquist");
    let base = std::fs::read_to_string(harness::scenario("ch6-pd.toml")).unwrap();
    let tmp = dir.path("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    let text_file = dir.path("not.fmu");
    std::fs::write(&text_file, "not an archive").unwrap();
    let cases: Vec<(String, &str, &str)> = vec![
        (format!("fmu = \"{}\"\noutputs = {{ x = \"/d/x\" }}", dir.path("missing.fmu")), "blocks.d.fmu", "cannot read"),
        (format!("fmu = \"{text_file}\"\noutputs = {{ x = \"/d/x\" }}"), "blocks.d.fmu", "not a zip archive"),
        (format!("fmu = \"{}\"\noutputs = {{ nope = \"/d/x\" }}", dq.display()), "blocks.d.outputs.nope", "no variable `nope`"),
        (format!("fmu = \"{}\"\noutputs = {{ k = \"/d/x\" }}", dq.display()), "blocks.d.outputs.k", "causality parameter"),
        (format!("fmu = \"{}\"\noutputs = {{ x = \"/d/x\" }}\nparameters = {{ x = 2.0 }}", dq.display()), "blocks.d.parameters.x", "not a settable parameter"),
        (format!("fmu = \"{}\"\noutputs = {{ x = \"/d/x\" }}\nparameters = {{ k = [1.0, 2.0] }}", dq.display()), "blocks.d.parameters.k", "has 1 elements, 2 given"),
        (format!("fmu = \"{}\"\noutputs = {{ \"y[1]\" = \"/d/y\" }}\ninputs = {{ \"u[1]\" = \"/plant/sensor.gapp_m\" }}", ss.display()), "blocks.d.inputs.u[1]", "no field `gapp_m`"),
        (format!("fmu = \"{}\"\noutputs = {{ \"y[1]\" = \"/d/y\" }}\ninputs = {{ \"u[1]\" = \"/nobody/sensor.gap_m\" }}", ss.display()), "blocks.d.inputs.u[1]", "no block publishes /nobody/sensor"),
        (format!("fmu = \"{}\"\noutputs = {{ y = \"/d/y\" }}", ss.display()), "blocks.d.outputs.y", "an array of 3 elements"),
        (format!("fmu = \"{}\"\noutputs = {{ \"y[4]\" = \"/d/y\" }}", ss.display()), "blocks.d.outputs.y[4]", "has 3 elements"),
        (format!("fmu = \"{}\"\noutputs = {{ x = \"/plant/sensor.gap_m\" }}", dq.display()), "blocks.d.outputs.x", "published by another block"),
        (format!("fmu = \"{}\"\noutputs = {{ x = \"/d/x\" }}\nperiod_ticks = 0", dq.display()), "blocks.d.period_ticks", "at least 1"),
        (format!("fmu = \"{}\"\noutputs = {{ x = \"/d/x\" }}\ncolour = 1", dq.display()), "blocks.d", "unknown field `colour`"),
    ];
    for (i, (entry, key, why)) in cases.iter().enumerate() {
        let sc = dir.path(&format!("bad{i}.toml"));
        std::fs::write(&sc, format!("{base}\n[blocks.\"d\"]\n{entry}\n")).unwrap();
        for cmd in [
            vec!["run", sc.as_str()],
            vec!["simulate", "--engine", "tick", sc.as_str()],
        ] {
            let out = emslev_tmp(&tmp, &cmd);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{cmd:?} {entry}: {err}");
            assert!(
                err.contains(key) && err.contains(why),
                "{cmd:?}: `{key}` … `{why}` in: {err}"
            );
        }
    }
    assert!(unpacked(&tmp).is_empty(), "{:?}", unpacked(&tmp));
}

/// ch6-pd for 0.2 s with the tests' failing FMU as a new instance `probe` (y = u on the gap),
/// failing at its doStep `fail_at` (5000: the advance of tick 4999).
fn with_failing_probe(dir: &TempDir, crash: bool) -> String {
    let text = format!(
        "{}\n[blocks.\"probe\"]\nfmu = \"{}\"\ninputs = {{ u = \"/plant/sensor.gap_m\" }}\n\
         outputs = {{ y = \"/probe/y\" }}\nparameters = {{ fail_at = 5000.0, crash = {} }}\n",
        std::fs::read_to_string(harness::scenario("ch6-pd.toml")).unwrap(),
        fmus::failing(std::path::Path::new(&dir.path(""))).display(),
        if crash { "1.0" } else { "0.0" },
    )
    .replace("duration_s = 10.0", "duration_s = 0.2");
    let p = dir.path(if crash { "crash.toml" } else { "fail.toml" });
    std::fs::write(&p, text).unwrap();
    p
}

/// An FMU that returns Error stops the run in order: the tick engine and the process run both
/// fail (exit 1) naming the instance, the FMU, the call, the tick and the FMU's own message; the
/// record keeps every tick up to the failure; nothing is left behind.
#[test]
fn an_fmu_returning_error_stops_the_run_in_order_named_with_the_record_kept() {
    let dir = TempDir::new("fmi-error");
    let sc = with_failing_probe(&dir, false);
    let tmp = dir.path("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    let named = "stopped the run at tick 4999: fmi3DoStep returned Error: the test FMU fails here on purpose";
    let out = emslev_tmp(&tmp, &["simulate", "--engine", "tick", &sc]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("FMU block probe (") && err.contains("failing.fmu)") && err.contains(named),
        "{err}"
    );
    let rec = dir.path("fail.mcap");
    let id = format!("fmierr{}", std::process::id());
    let out = emslev_tmp(&tmp, &["run", &sc, "--out", &rec, "--run-id", &id]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("fmu-node") && err.contains(named), "{err}");
    let p = harness::payloads(&rec);
    // Ticks 0 … 5000: the block wrote its last outputs (FINAL) at the tick after the step
    // that failed, and every other node stopped in order with the record complete to there.
    assert_eq!(p["/probe/y"].len(), 5001);
    assert!(p[names::STATE].len() >= 5001, "{}", p[names::STATE].len());
    assert!(
        harness::leftovers(&id).is_empty(),
        "{:?}",
        harness::leftovers(&id)
    );
    assert!(unpacked(&tmp).is_empty(), "{:?}", unpacked(&tmp));
}

/// A segfault inside an FMU's library kills its node; the run stops in order, names the node
/// and the FMU, keeps the record, and leaves nothing unpacked or in shared memory.
#[test]
fn a_segfault_inside_an_fmu_stops_the_run_in_order_with_the_record_kept() {
    let dir = TempDir::new("fmi-crash");
    let sc = with_failing_probe(&dir, true);
    let tmp = dir.path("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    let rec = dir.path("crash.mcap");
    let id = format!("fmicrash{}", std::process::id());
    let out = emslev_tmp(&tmp, &["run", &sc, "--out", &rec, "--run-id", &id]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("fmu-node (probe: ") && err.contains("failing.fmu) failed (signal 11"),
        "{err}"
    );
    // The node's own last word, from its crash handler: the instance, the FMU and the tick.
    let note = "crashed inside its library (SIGSEGV) at tick 4999";
    assert!(
        err.contains("FMU block probe (") && err.contains(note),
        "{err}"
    );
    let p = harness::payloads(&rec);
    // The probe's samples up to the tick it died in: ticks 0 … 4999.
    assert_eq!(p["/probe/y"].len(), 5000);
    assert!(
        harness::leftovers(&id).is_empty(),
        "{:?}",
        harness::leftovers(&id)
    );
    assert!(unpacked(&tmp).is_empty(), "{:?}", unpacked(&tmp));
}
