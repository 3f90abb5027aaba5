//! The Modelica Association's Reference FMUs (BSD-2, `vendor/Reference-FMUs`, upstream commit in
//! its UPSTREAM-COMMIT), built from source with CMake for FMI 3.0 and 2.0 into the tests'
//! scratch directory, once. CMake: the one on PATH, else pip's `cmake` installed into a venv
//! there (a missing tool is an error, not a skip).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

pub fn vendor() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../vendor/Reference-FMUs")
}

pub fn scratch() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("reference-fmus")
}

pub fn run(cmd: &mut Command) {
    let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

static VENV: Mutex<()> = Mutex::new(());

/// The scratch directory's venv with `packages` installed (pip, from PyPI), made once.
fn venv_with(packages: &[&str]) -> PathBuf {
    let _g = VENV.lock().unwrap_or_else(|p| p.into_inner());
    let venv = scratch().join("venv");
    if !venv.join("bin/python").exists() {
        std::fs::create_dir_all(scratch()).expect("scratch dir");
        run(Command::new("python3").args(["-m", "venv"]).arg(&venv));
    }
    for p in packages {
        let stamp = venv.join(format!("emslev-installed-{p}"));
        if !stamp.exists() {
            run(Command::new(venv.join("bin/pip")).args(["install", "-q", p]));
            std::fs::write(&stamp, b"").expect("stamp");
        }
    }
    venv
}

/// CMake: on PATH, or pip's `cmake` in the scratch directory's venv.
fn cmake() -> PathBuf {
    if Command::new("cmake")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        return PathBuf::from("cmake");
    }
    venv_with(&["cmake"]).join("bin/cmake")
}

/// A Python with FMPy 0.3.32 (PyPI) in the scratch directory's venv.
pub fn fmpy_python() -> PathBuf {
    venv_with(&["fmpy==0.3.32"]).join("bin/python")
}

static BUILD: Mutex<()> = Mutex::new(());

/// The built FMU `name` for FMI `version` (built once per scratch directory).
pub fn fmu(version: u8, name: &str) -> PathBuf {
    let _g = BUILD.lock().unwrap_or_else(|p| p.into_inner());
    let dir = scratch().join(format!("fmi{version}"));
    let stamp = dir.join("emslev-built");
    if !stamp.exists() {
        let cmake = cmake();
        run(Command::new(&cmake)
            .arg("-S")
            .arg(vendor())
            .arg("-B")
            .arg(&dir)
            .arg(format!("-DFMI_VERSION={version}"))
            .arg("-DCMAKE_BUILD_TYPE=Release"));
        // The models checked here (upstream's Resource model does not build with -Werror under
        // this gcc; it is not one of them).
        let mut targets = vec!["Dahlquist", "VanDerPol", "BouncingBall", "Feedthrough"];
        if version == 3 {
            targets.push("StateSpace");
        }
        run(Command::new(&cmake)
            .arg("--build")
            .arg(&dir)
            .args(["-j", "2", "--target"])
            .args(&targets));
        std::fs::write(&stamp, b"").unwrap();
    }
    let p = dir.join("fmus").join(format!("{name}.fmu"));
    assert!(p.exists(), "{} was not built", p.display());
    p
}

/// The tests' own failing FMU (failing.c, failing.xml: y = u, an Error or a segfault at a given
/// doStep), compiled with the C compiler and zipped into `dir`.
pub fn failing(dir: &Path) -> PathBuf {
    use std::io::Write;
    let here = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fmus");
    let so = dir.join("failing.so");
    run(Command::new("cc")
        .args(["-shared", "-fPIC", "-O1", "-Wall", "-Werror", "-o"])
        .arg(&so)
        .arg(here.join("failing.c")));
    let fmu = dir.join("failing.fmu");
    let mut z = zip::ZipWriter::new(std::fs::File::create(&fmu).expect("create the FMU"));
    let opts = zip::write::SimpleFileOptions::default();
    z.start_file("modelDescription.xml", opts).expect("zip");
    z.write_all(&std::fs::read(here.join("failing.xml")).expect("failing.xml"))
        .expect("zip");
    z.start_file("binaries/x86_64-linux/failing.so", opts)
        .expect("zip");
    z.write_all(&std::fs::read(&so).expect("failing.so"))
        .expect("zip");
    z.finish().expect("zip");
    fmu
}
