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

/// How the two "hosts" are started: plain (loopback), or each in a network namespace.
#[derive(Clone, Copy)]
struct Hosts<'a> {
    /// Prefix of the launcher's command (`ip netns exec A`).
    lab: &'a [&'a str],
    /// Prefix of the remote controller's command.
    bench: &'a [&'a str],
}

const LOOPBACK: Hosts<'static> = Hosts {
    lab: &[],
    bench: &[],
};

fn command(prefix: &[&str], program: &std::path::Path) -> Command {
    match prefix.split_first() {
        None => Command::new(program),
        Some((first, rest)) => {
            let mut c = Command::new(first);
            c.args(rest).arg(program);
            c
        }
    }
}

/// A placed run under way: the launcher and the controller started by the command line the
/// launcher printed for host `bench`.
struct PlacedRun {
    launcher: std::process::Child,
    controller: std::process::Child,
    lines: std::sync::mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl PlacedRun {
    fn start(hosts: Hosts, placed: &str, id: &str, out: &str, extra: &[&str]) -> Self {
        let mut args = vec!["run", placed, "--run-id", id, "--out", out, "--json"];
        args.extend_from_slice(extra);
        let mut launcher = command(hosts.lab, &bin("emslev"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let err = launcher.stderr.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel::<String>();
        std::thread::spawn(move || {
            use std::io::BufRead;
            for l in std::io::BufReader::new(err).lines().map_while(Result::ok) {
                let _ = tx.send(l);
            }
        });
        // "[launch] controller runs on host bench: start it there with" and the command line.
        let mut seen: Vec<String> = Vec::new();
        let line = loop {
            let l = lines
                .recv_timeout(std::time::Duration::from_secs(30))
                .unwrap_or_else(|_| panic!("no command line printed: {seen:?}"));
            if seen
                .last()
                .is_some_and(|p| p.contains("runs on host bench: start it there with"))
            {
                break l.trim().to_string();
            }
            seen.push(l);
        };
        let mut words = line.split_whitespace();
        assert_eq!(words.next(), Some("controller-node"), "{line}");
        let controller = command(hosts.bench, &bin("controller-node"))
            .args(words)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        Self {
            launcher,
            controller,
            lines,
            seen,
        }
    }

    /// Waits for both (the launcher first); the launcher's exit code, stdout, both stderrs,
    /// the controller's code.
    fn finish(self) -> (Option<i32>, String, String, Option<i32>) {
        self.finish_timed().0
    }

    /// [`Self::finish`], and when the launcher ended.
    #[allow(clippy::type_complexity)]
    fn finish_timed(
        mut self,
    ) -> (
        (Option<i32>, String, String, Option<i32>),
        std::time::Instant,
    ) {
        let lout = self.launcher.wait_with_output().unwrap();
        let ended = std::time::Instant::now();
        let ctl = self.controller.wait_with_output().unwrap();
        self.seen.extend(self.lines.try_iter());
        (
            (
                lout.status.code(),
                String::from_utf8_lossy(&lout.stdout).into_owned(),
                self.seen.join("\n") + "\n" + &String::from_utf8_lossy(&ctl.stderr),
                ctl.status.code(),
            ),
            ended,
        )
    }
}

/// Runs the placed scenario to its end (see [`PlacedRun`]).
fn run_placed(
    hosts: Hosts,
    placed: &str,
    id: &str,
    out: &str,
    extra: &[&str],
) -> (Option<i32>, String, String, Option<i32>) {
    PlacedRun::start(hosts, placed, id, out, extra).finish()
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
    let (code, stdout, stderr, ctl) = run_placed(LOOPBACK, &placed, &id, &b, &[]);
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

/// Two network namespaces joined by a veth pair (made here, removed on drop): the launcher's
/// host `lab` at .1 and the controller's `bench` at .2. The controller also gets its own
/// /dev/shm and iceoryx2 directory (a mount namespace), as on another machine.
struct Netns {
    a: String,
    b: String,
    veth_b: String,
    addr_b: String,
}

fn ip(args: &[&str]) {
    let out = Command::new("ip")
        .args(args)
        .output()
        .expect("ip (iproute2)");
    assert!(
        out.status.success(),
        "ip {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

impl Netns {
    fn new(tag: &str) -> Self {
        assert!(
            nix::unistd::geteuid().is_root(),
            "the network-namespace tests make namespaces and a veth pair: run them as root (CI does)"
        );
        // iproute2 on a fresh machine: installed here, as the Slurm test installs Slurm.
        if Command::new("ip").arg("-V").output().is_err() {
            let st = Command::new("sh")
                .args(["-c", "apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq iproute2"])
                .status()
                .expect("apt-get");
            assert!(st.success(), "cannot install iproute2");
        }
        let n = std::process::id() % 200 + 20;
        let a = format!("emslev-{tag}-a{n}");
        let b = format!("emslev-{tag}-b{n}");
        let (va, vb) = (format!("ev{tag}a{n}"), format!("ev{tag}b{n}"));
        let _ = Command::new("ip").args(["netns", "del", &a]).output();
        let _ = Command::new("ip").args(["netns", "del", &b]).output();
        ip(&["netns", "add", &a]);
        ip(&["netns", "add", &b]);
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb]);
        ip(&["link", "set", &va, "netns", &a]);
        ip(&["link", "set", &vb, "netns", &b]);
        let net = format!("10.231.{n}");
        ip(&["-n", &a, "addr", "add", &format!("{net}.1/24"), "dev", &va]);
        ip(&["-n", &b, "addr", "add", &format!("{net}.2/24"), "dev", &vb]);
        for (ns, dev) in [(&a, &va), (&b, &vb)] {
            ip(&["-n", ns, "link", "set", dev, "up"]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
        }
        Self {
            a,
            b,
            veth_b: vb,
            addr_b: format!("{net}.2"),
        }
    }

    fn lab(&self) -> Vec<String> {
        ["ip", "netns", "exec", &self.a].map(String::from).to_vec()
    }

    /// `ip netns exec B unshare -m sh -c '…private /dev/shm and iceoryx2 dir… exec "$0" "$@"'`.
    fn bench(&self) -> Vec<String> {
        let iox = emslev_cosim::transport::iox::root_dir();
        let script = format!(
            "mount -t tmpfs -o mode=1777 tmpfs /dev/shm && mkdir -p -m 700 {d} && mount -t tmpfs -o mode=700 tmpfs {d} && exec \"$0\" \"$@\"",
            d = iox.display()
        );
        [
            "ip", "netns", "exec", &self.b, "unshare", "-m", "sh", "-c", &script,
        ]
        .map(String::from)
        .to_vec()
    }

    fn link_down(&self) {
        ip(&["-n", &self.b, "link", "set", &self.veth_b, "down"]);
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // Deleting a namespace removes its end of the veth pair, and with it the other.
        let _ = Command::new("ip").args(["netns", "del", &self.a]).output();
        let _ = Command::new("ip").args(["netns", "del", &self.b]).output();
    }
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

const COUPLED: &str = "[model]\nkind = \"coupled\"\n[controller]\nkp = 40000\nkd = 56000\n\
                       [latency]\nactuator_ticks = 8\nsensor_ticks = 2\nsensor_jitter_ticks = 2\n";

#[test]
fn across_a_veth_pair_the_record_is_the_all_local_one() {
    let net = Netns::new("id");
    let dir = TempDir::new("netns-identical");
    let base = format!("{COUPLED}[sim]\nduration_s = 0.3\n");
    let (local, placed) = placed_scenario(&dir, &base, &format!("tcp/{}:7447", net.addr_b));
    let (a, b) = (dir.path("local.mcap"), dir.path("placed.mcap"));
    run_ok(&[&local, "--out", &a]);
    let id = format!("ns{}", std::process::id());
    let (lab, bench) = (net.lab(), net.bench());
    let hosts = Hosts {
        lab: &refs(&lab),
        bench: &refs(&bench),
    };
    let (code, stdout, stderr, ctl) = run_placed(hosts, &placed, &id, &b, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(ctl, Some(0), "{stderr}");
    assert!(stdout.contains("\"completed\""), "{stdout}");
    assert!(
        payloads(&a) == payloads(&b),
        "placed across the veth != all-local"
    );
    assert!(
        stderr.contains(&format!("listen=[\"tcp/{}:7447\"]", net.addr_b)),
        "{stderr}"
    );
    assert!(harness::leftovers(&id).is_empty());
}

/// A long placed run under way across the veth (its record past its first chunk).
fn long_placed_run(net: &Netns, dir: &TempDir, id: &str) -> PlacedRun {
    let base = format!("{COUPLED}[sim]\nduration_s = 200\n");
    let (_, placed) = placed_scenario(dir, &base, &format!("tcp/{}:7447", net.addr_b));
    let out = dir.path("long.mcap");
    let (lab, bench) = (net.lab(), net.bench());
    let hosts = Hosts {
        lab: &refs(&lab),
        bench: &refs(&bench),
    };
    let run = PlacedRun::start(hosts, &placed, id, &out, &[]);
    harness::wait_for_record(&out, 400_000, 60.0);
    run
}

/// The failure names the controller's host and a tick, and comes within a few seconds.
fn assert_fails_naming_host(run: PlacedRun, since: std::time::Instant, what: &str) {
    let ((code, stdout, stderr, _), ended) = run.finish_timed();
    let took = (ended - since).as_secs_f64();
    assert_eq!(code, Some(1), "{what}: {stdout}\n{stderr}");
    let failed = stdout
        .lines()
        .find(|l| l.contains("\"outcome\""))
        .unwrap_or_default()
        .to_string();
    assert!(failed.contains("host bench"), "{what}: {failed}\n{stderr}");
    assert!(failed.contains("tick"), "{what}: {failed}");
    // The lease (3 s) runs out, checked every lease period: 3–6 s, then the launcher stops
    // its nodes (the recorder closes the record).
    assert!(took < 15.0, "{what}: the run took {took:.1} s to stop");
    eprintln!("{what}: stopped after {took:.1} s: {failed}\n{stderr}");
}

#[test]
fn a_killed_remote_controller_stops_the_run_naming_host_and_tick() {
    let net = Netns::new("kl");
    let dir = TempDir::new("netns-kill");
    let id = format!("nk{}", std::process::id());
    let run = long_placed_run(&net, &dir, &id);
    harness::signal(run.controller.id() as i32, "KILL");
    let since = std::time::Instant::now();
    assert_fails_naming_host(run, since, "controller killed");
    assert!(harness::leftovers(&id).is_empty());
}

#[test]
fn the_link_down_stops_the_run_naming_host_and_tick() {
    let net = Netns::new("ld");
    let dir = TempDir::new("netns-down");
    let id = format!("nd{}", std::process::id());
    let run = long_placed_run(&net, &dir, &id);
    net.link_down();
    let since = std::time::Instant::now();
    assert_fails_naming_host(run, since, "link down");
    assert!(harness::leftovers(&id).is_empty());
}

#[test]
fn a_remote_node_that_never_starts_is_named() {
    let dir = TempDir::new("placed-absent");
    let port = free_port();
    let (_, placed) = placed_scenario(
        &dir,
        "[sim]\nduration_s = 0.1\n",
        &format!("tcp/127.0.0.1:{port}"),
    );
    let id = format!("pa{}", std::process::id());
    let out = Command::new(bin("emslev"))
        .args([
            "run",
            &placed,
            "--run-id",
            &id,
            "--out",
            &dir.path("x.mcap"),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    // The nodes' start barrier names the missing node, not "hung". (A local node still
    // opening its Zenoh session to the absent one may be listed with it: "no plant,
    // controller node".)
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.contains("start barrier: no ") && last.contains("controller node after"),
        "{last}"
    );
    assert!(!last.contains("hung"), "{last}");
    assert!(harness::leftovers(&id).is_empty());
}
