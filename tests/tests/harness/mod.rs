//! A tiny harness: finds the workspace's built executables next to this test executable
//! (never builds them), runs them, and gives each test its own scratch directory.

use std::path::PathBuf;
use std::process::{Command, Output};

/// Path of a workspace binary in the same target directory as the running test.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    // target/<profile>/deps/e2e-... -> target/<profile>/<name>
    let dir = exe.parent().and_then(|d| d.parent()).expect("target dir");
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} not built: run the README's test command (cargo test --release --workspace)",
        p.display()
    );
    p
}

/// Path of a bundled scenario.
pub fn scenario(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    p.to_str().expect("utf-8 path").to_string()
}

/// Runs `emslev` with arguments.
pub fn emslev(args: &[&str]) -> Output {
    Command::new(bin("emslev"))
        .args(args)
        .output()
        .expect("start emslev")
}

/// Runs `emslev ... --json`, asserts success and parses stdout.
pub fn emslev_json(args: &[&str]) -> serde_json::Value {
    let mut a = args.to_vec();
    a.push("--json");
    let out = emslev(&a);
    assert!(
        out.status.success(),
        "emslev {a:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "emslev {a:?}: not JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// A scratch directory removed on drop.
pub struct TempDir(PathBuf);

impl TempDir {
    /// A fresh directory named after the test.
    pub fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("emslev-e2e-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("create temp dir");
        Self(p)
    }

    /// A file path inside.
    pub fn path(&self, name: &str) -> String {
        self.0.join(name).to_str().expect("utf-8 path").to_string()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
