//! Bench binary for FMU blocks (issue 28 item 4), side by side in one run on the coupled model
//! (`scenarios/ch8-coupled.toml`): the built-in blocks, the plant exported as an FMU and imported
//! back as the plant block, and all three blocks (plant, controller, track) as exported FMUs —
//! each in the tick engine (`emslev simulate --engine tick`) and in 4 processes (`emslev run`,
//! every block its own process and the recorder); and the same three FMUs stepped by FMPy in one
//! Python process (`tests/tests/fmus/master.py`, FMPy 0.3.32 in a venv made here once).
//!
//! `cargo build --release --workspace && cargo bench -p emslev --bench fmi [-- SECONDS]`
//! (default 2 s of simulated time, 200 001 ticks; FMPy runs a tenth of it).
#![allow(
    clippy::disallowed_macros,
    clippy::disallowed_methods,
    clippy::unwrap_used
)] // a benchmark reads the wall clock

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn bins() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(|d| d.parent()).unwrap().to_path_buf();
    assert!(
        dir.join("emslev").exists() && dir.join("libemslev_fmu.so").exists(),
        "build first: cargo build --release --workspace"
    );
    dir
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn emslev(args: &[&str]) -> f64 {
    let t = Instant::now();
    let o = Command::new(bins().join("emslev"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "emslev {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    t.elapsed().as_secs_f64()
}

fn fmpy_python(dir: &Path) -> PathBuf {
    let venv = dir.join("venv");
    if !venv.join("bin/python").exists() {
        let ok = Command::new("python3")
            .args(["-m", "venv"])
            .arg(&venv)
            .status()
            .unwrap()
            .success()
            && Command::new(venv.join("bin/pip"))
                .args(["install", "-q", "fmpy==0.3.32"])
                .status()
                .unwrap()
                .success();
        assert!(ok, "a venv with fmpy 0.3.32 in {}", venv.display());
    }
    venv.join("bin/python")
}

fn best(n: usize, mut f: impl FnMut() -> f64) -> f64 {
    (0..n).map(|_| f()).fold(f64::INFINITY, f64::min)
}

fn main() {
    let seconds: f64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(2.0);
    let tick = 1e-5;
    let ticks = (seconds / tick).round() as u64 + 1;
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bench-fmi");
    std::fs::create_dir_all(&dir).unwrap();
    let base = std::fs::read_to_string(root().join("scenarios/ch8-coupled.toml")).unwrap();
    let base = base.replace("duration_s = 5.0", &format!("duration_s = {seconds:?}"));
    let sc = dir.join("coupled.toml");
    std::fs::write(&sc, &base).unwrap();
    let s = sc.to_str().unwrap();
    let mut fmus = Vec::new();
    for (block, v) in [("plant", "3"), ("controller", "2"), ("track", "3")] {
        let f = dir.join(format!("{block}.fmu"));
        emslev(&[
            "export",
            "fmu",
            s,
            "--block",
            block,
            "--out",
            f.to_str().unwrap(),
            "--fmi",
            v,
        ]);
        fmus.push((block, f));
    }
    let entry = |block: &str, f: &Path| {
        let d = emslev_fmu::Fmu::inspect(f).unwrap();
        let e = emslev_cosim::models::fmu::export::entry_by_name(block, f.to_str().unwrap(), &d);
        format!("\n{e}")
    };
    let plant_fmu = dir.join("plant-fmu.toml");
    std::fs::write(&plant_fmu, format!("{base}{}", entry("plant", &fmus[0].1))).unwrap();
    let all_fmu = dir.join("all-fmu.toml");
    let mut all = base.clone();
    for (b, f) in &fmus {
        all.push_str(&entry(b, f));
    }
    std::fs::write(&all_fmu, all).unwrap();
    let rec = dir.join("bench.mcap");
    let rec = rec.to_str().unwrap();
    println!(
        "coupled model, {seconds} s = {ticks} ticks (tick 10 µs); each figure the best of 3\n"
    );
    println!("| blocks | tick engine | per tick | 4 processes (`emslev run`) | per tick |");
    println!("|---|---|---|---|---|");
    for (name, file) in [
        ("built in", &sc),
        ("plant as exported FMU", &plant_fmu),
        ("plant, controller, track as exported FMUs", &all_fmu),
    ] {
        let f = file.to_str().unwrap();
        let engine = best(3, || emslev(&["simulate", f, "--engine", "tick"]));
        let procs = best(3, || emslev(&["run", f, "--out", rec]));
        println!(
            "| {name} | {engine:.2} s | {:.2} µs | {procs:.2} s | {:.2} µs |",
            engine / ticks as f64 * 1e6,
            procs / ticks as f64 * 1e6
        );
    }
    // FMPy: a tenth of the simulated time (its rate does not depend on the length).
    let py = fmpy_python(&dir);
    let short = seconds / 10.0;
    let short_ticks = (short / tick).round() as u64 + 1;
    let master = root().join("tests/tests/fmus/master.py");
    let fmpy = best(3, || {
        let t = Instant::now();
        let o = Command::new(&py)
            .arg(&master)
            .args(["1e-5", &format!("{short:?}"), "/plant/state.gap_m"])
            .args(fmus.iter().map(|(_, f)| f))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        t.elapsed().as_secs_f64()
    });
    println!(
        "| plant, controller, track as exported FMUs, FMPy 0.3.32 stepping them in one process ({short_ticks} ticks) | {fmpy:.2} s | {:.2} µs | | |",
        fmpy / short_ticks as f64 * 1e6
    );
    let _ = std::fs::remove_file(rec);
}
