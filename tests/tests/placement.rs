#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures; the harness times out on the wall clock
//! Nodes on several hosts (issue 11): `[placement]` puts the controller on another host; the
//! links that cross go over Zenoh, the others stay on iceoryx2. The real binaries: the
//! launcher starts the nodes of its host and prints the command line of the others; the
//! record of the placed run is byte-identical to the all-local run's. On loopback here; the
//! network-namespace tests (`netns.rs`) put the controller behind a real link.

mod harness;

use harness::{bin, payloads, run_ok, TempDir};
use std::process::{Command, Stdio};

/// A free TCP port on loopback (bound and released).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn placed_scenario(dir: &TempDir, base: &str, endpoint: &str) -> (String, String) {
    let local = dir.path("local.toml");
    let placed = dir.path("placed.toml");
    std::fs::write(&local, base).unwrap();
    std::fs::write(
        &placed,
        format!(
            "{base}\n[placement]\nlauncher = \"lab\"\n[placement.nodes.controller]\nhost = \"bench\"\nendpoint = \"{endpoint}\"\n"
        ),
    )
    .unwrap();
    (local, placed)
}

/// Runs the placed scenario: the launcher, and the controller by the command line the
/// launcher printed for host `bench` (started through `wrap`, e.g. in another namespace).
/// Returns the launcher's exit code, stdout and stderr, and the controller's exit code.
pub fn run_placed(
    placed: &str,
    id: &str,
    out: &str,
    extra: &[&str],
) -> (Option<i32>, String, String, Option<i32>) {
    let mut args = vec!["run", placed, "--run-id", id, "--out", out, "--json"];
    args.extend_from_slice(extra);
    let mut launcher = Command::new(bin("emslev"))
        .args(&args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = launcher.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for l in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    // "[launch] controller runs on host bench: start it there with" and the command line.
    let mut seen = Vec::new();
    let command = loop {
        let l = rx
            .recv_timeout(std::time::Duration::from_secs(30))
            .unwrap_or_else(|_| panic!("no command line printed: {seen:?}"));
        if seen
            .last()
            .is_some_and(|p: &String| p.contains("runs on host bench: start it there with"))
        {
            break l.trim().to_string();
        }
        seen.push(l);
    };
    let mut words = command.split_whitespace();
    assert_eq!(words.next(), Some("controller-node"), "{command}");
    let ctl = Command::new(bin("controller-node"))
        .args(words)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let lout = launcher.wait_with_output().unwrap();
    let rest: Vec<String> = rx.try_iter().collect();
    seen.extend(rest);
    (
        lout.status.code(),
        String::from_utf8_lossy(&lout.stdout).into_owned(),
        seen.join("\n") + "\n" + &String::from_utf8_lossy(&ctl.stderr),
        ctl.status.code(),
    )
}

#[test]
fn a_controller_on_another_host_records_what_the_all_local_run_records() {
    let dir = TempDir::new("placed-loopback");
    let port = free_port();
    // Coupled, with a 20-tick actuator link (the lookahead that hides the round trip) and a
    // 3-tick sensor link with jitter: every kind of link crosses or stays.
    let base = "[model]\nkind = \"coupled\"\n[controller]\nkp = 40000\nkd = 56000\n\
                [sim]\nduration_s = 0.3\n[latency]\nactuator_ticks = 8\nsensor_ticks = 2\nsensor_jitter_ticks = 2\n";
    let (local, placed) = placed_scenario(&dir, base, &format!("tcp/127.0.0.1:{port}"));
    let a = dir.path("local.mcap");
    let b = dir.path("placed.mcap");
    let id = format!("pl{}", std::process::id());
    run_ok(&[&local, "--out", &a]);
    let (code, stdout, stderr, ctl) = run_placed(&placed, &id, &b, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(ctl, Some(0), "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["outcome"], "completed", "{stdout}");
    let (pa, pb) = (payloads(&a), payloads(&b));
    assert_eq!(pa.keys().collect::<Vec<_>>(), pb.keys().collect::<Vec<_>>());
    for (k, va) in &pa {
        assert_eq!(va.len(), pb[k].len(), "{k}: message counts differ");
        assert!(
            *va == pb[k],
            "{k}: payloads differ between placed and all-local"
        );
    }
    assert!(pa["/plant/sensor"].len() >= 30_000);
    // The controller spoke Zenoh, the plant and the track iceoryx2 between them.
    assert!(
        stderr.contains("Zenoh session for the links to other hosts host=bench"),
        "{stderr}"
    );
    assert!(
        harness::leftovers(&id).is_empty(),
        "{:?}",
        harness::leftovers(&id)
    );
}

#[test]
fn print_commands_lists_every_node_by_host() {
    let dir = TempDir::new("placed-print");
    let (_, placed) = placed_scenario(&dir, "[model]\nkind = \"coupled\"\n", "tcp/10.1.2.3:7447");
    let out = Command::new(bin("emslev"))
        .args(["run", &placed, "--run-id", "printme", "--print-commands"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let lab = text.find("# host lab").unwrap();
    let bench = text.find("# host bench").unwrap();
    let line = |bin: &str| text.lines().position(|l| l.starts_with(bin)).unwrap();
    let pos = |bin: &str| text.find(bin).unwrap();
    for b in ["recorder ", "plant-node ", "track-node "] {
        assert!(pos(b) > lab && pos(b) < bench, "{b} not under lab: {text}");
    }
    assert!(pos("controller-node ") > bench, "{text}");
    assert!(text
        .lines()
        .nth(line("controller-node"))
        .unwrap()
        .contains("--run-id printme"));
    // Nothing ran.
    assert!(harness::leftovers("printme").is_empty());
}

#[test]
fn placement_errors_are_usage_errors() {
    let dir = TempDir::new("placed-bad");
    let bad = dir.path("bad.toml");
    for (text, key) in [
        (
            "[placement.nodes.pilot]\nhost = \"b\"\nendpoint = \"tcp/127.0.0.1:1\"\n",
            "placement.nodes.pilot",
        ),
        (
            "[placement.nodes.controller]\nhost = \"b\"\nendpoint = \"tcp/127.0.0.1\"\n",
            "placement.nodes.controller.endpoint",
        ),
        (
            "[placement.nodes.recorder]\nhost = \"b\"\nendpoint = \"tcp/127.0.0.1:9\"\n",
            "placement.nodes.recorder",
        ),
    ] {
        std::fs::write(&bad, text).unwrap();
        let out = Command::new(bin("emslev"))
            .args(["run", &bad, "--out", &dir.path("x.mcap")])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(key), "{key}: {err}");
    }
}
