#![allow(
    clippy::disallowed_macros,
    clippy::unwrap_used,
    clippy::disallowed_methods
)] // tests: panics are failures; the harness times out on the wall clock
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
    /// The controller started by hand, or the agent that started it.
    controller: std::process::Child,
    lines: std::sync::mpsc::Receiver<String>,
    seen: Vec<String>,
    /// The agent's stderr file (agent mode).
    agent_log: Option<String>,
}

/// An agent for host `bench` (its stderr to `log`), listening once it says so.
fn start_agent(prefix: &[&str], endpoint: &str, users: &str, log: &str) -> std::process::Child {
    let f = std::fs::File::create(log).unwrap();
    let agent = command(prefix, &bin("emslev"))
        .args([
            "agent", "--host", "bench", "--listen", endpoint, "--users", users,
        ])
        .stdout(Stdio::null())
        .stderr(f)
        .spawn()
        .unwrap();
    let t = std::time::Instant::now();
    while !std::fs::read_to_string(log)
        .unwrap_or_default()
        .contains("listening on")
    {
        assert!(
            t.elapsed().as_secs() < 20,
            "the agent did not start: {}",
            std::fs::read_to_string(log).unwrap_or_default()
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    agent
}

/// A private file (0600) holding `text`.
fn secret(path: &str, text: &str) -> String {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(path, text).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).unwrap();
    path.to_string()
}

/// `[placement.hosts.bench]` with the agent at `agent` appended to a placed scenario.
fn with_agent(placed: &str, agent: &str) -> String {
    let text = std::fs::read_to_string(placed).unwrap();
    let p = placed.replace(".toml", "-agent.toml");
    std::fs::write(
        &p,
        format!("{text}[placement.hosts.bench]\nagent = \"{agent}\"\n"),
    )
    .unwrap();
    p
}

/// `emslev args…` on the launcher's host, its stderr line by line.
fn launch(hosts: Hosts, args: &[&str]) -> (std::process::Child, std::sync::mpsc::Receiver<String>) {
    let mut launcher = command(hosts.lab, &bin("emslev"))
        .args(args)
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
    (launcher, lines)
}

impl PlacedRun {
    fn start(hosts: Hosts, placed: &str, id: &str, out: &str, extra: &[&str]) -> Self {
        let mut args = vec!["run", placed, "--run-id", id, "--out", out, "--json"];
        args.extend_from_slice(extra);
        let (launcher, lines) = launch(hosts, &args);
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
            agent_log: None,
        }
    }

    /// The placed run with the controller started by an agent in `hosts.bench` (listening on
    /// `agent`); the launcher authenticates with `credentials`.
    fn start_with_agent(
        hosts: Hosts,
        placed: &str,
        agent: &str,
        dir: &TempDir,
        id: &str,
        out: &str,
        extra: &[&str],
    ) -> Self {
        let users = secret(&dir.path("users"), "lab-launcher:Zq8-p4ss\n");
        let creds = secret(&dir.path("credentials"), "lab-launcher:Zq8-p4ss\n");
        let log = dir.path("agent.log");
        let agent_child = start_agent(hosts.bench, agent, &users, &log);
        let placed = with_agent(placed, agent);
        let mut args = vec!["run", &placed, "--run-id", id, "--out", out, "--json"];
        args.extend_from_slice(&["--credentials", &creds]);
        args.extend_from_slice(extra);
        let (launcher, lines) = launch(hosts, &args);
        Self {
            launcher,
            controller: agent_child,
            lines,
            seen: Vec::new(),
            agent_log: Some(log),
        }
    }

    /// The pid of the controller the agent started (from the launcher's line).
    fn agent_started_pid(&mut self) -> i32 {
        self.pid_after("the agent on host bench started controller-node pid ")
    }

    /// The number after `needle` in the launcher's stderr (waiting for the line).
    fn pid_after(&mut self, needle: &str) -> i32 {
        let num = |l: &str| -> Option<i32> {
            let rest = l.split(needle).nth(1)?;
            rest.split_whitespace().next()?.parse().ok()
        };
        if let Some(p) = self.seen.iter().find_map(|l| num(l)) {
            return p;
        }
        loop {
            let l = self
                .lines
                .recv_timeout(std::time::Duration::from_secs(30))
                .unwrap_or_else(|_| panic!("no {needle:?}: {:?}", self.seen));
            self.seen.push(l.clone());
            if let Some(p) = num(&l) {
                return p;
            }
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
        if let Some(log) = &self.agent_log {
            // The agent reports the node's end (within the lease after a lost link), serves
            // on until stopped, and stops in order on SIGTERM.
            let t = std::time::Instant::now();
            while !std::fs::read_to_string(log)
                .unwrap_or_default()
                .contains(" ended (")
                && t.elapsed().as_secs() < 10
            {
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
            harness::signal(self.controller.id() as i32, "TERM");
        }
        let ctl = self.controller.wait_with_output().unwrap();
        self.seen.extend(self.lines.try_iter());
        let agent = self
            .agent_log
            .as_deref()
            .map(|l| std::fs::read_to_string(l).unwrap_or_default())
            .unwrap_or_default();
        (
            (
                lout.status.code(),
                String::from_utf8_lossy(&lout.stdout).into_owned(),
                self.seen.join("\n") + "\n" + &String::from_utf8_lossy(&ctl.stderr) + &agent,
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
    // Started by hand without --link-auth: the launcher says the links are open.
    assert!(
        stderr.contains("the Zenoh links to host bench are not authenticated"),
        "{stderr}"
    );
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

use emslev_tests::netns::Netns;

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
    // The controller behind an agent in the other namespace.
    let agent = format!("tcp/{}:7446", net.addr_b);
    let run = PlacedRun::start_with_agent(hosts, &placed, &agent, &dir, &id, &b, &[]);
    let (code, stdout, stderr, ctl) = run.finish();
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(ctl, Some(0), "the agent's exit: {stderr}");
    assert!(stdout.contains("\"completed\""), "{stdout}");
    assert!(
        payloads(&a) == payloads(&b),
        "placed across the veth != all-local"
    );
    // The agent started the node, forwarded its lines, saw it end, and stopped in order.
    assert!(
        stderr.contains("started controller (")
            && stderr.contains("controller ended (exit status 0)"),
        "{stderr}"
    );
    assert!(stderr.contains("[controller@bench]"), "{stderr}");
    assert!(stderr.contains("agent stopped"), "{stderr}");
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
    let agent = format!("tcp/{}:7446", net.addr_b);
    let run = PlacedRun::start_with_agent(hosts, &placed, &agent, dir, id, &out, &[]);
    harness::wait_for_record(&out, 400_000, 60.0);
    run
}

/// The failure names the controller's host and a tick, and comes within a few seconds;
/// returns all stderr.
fn assert_fails_naming_host(run: PlacedRun, since: std::time::Instant, what: &str) -> String {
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
    stderr
}

#[test]
fn a_killed_remote_controller_stops_the_run_naming_host_and_tick() {
    let net = Netns::new("kl");
    let dir = TempDir::new("netns-kill");
    let id = format!("nk{}", std::process::id());
    let mut run = long_placed_run(&net, &dir, &id);
    let pid = run.agent_started_pid();
    harness::signal(pid, "KILL");
    let since = std::time::Instant::now();
    let stderr = assert_fails_naming_host(run, since, "controller killed");
    // The agent saw it die and said so.
    assert!(
        stderr.contains("controller ended (signal 9 (SIGKILL))"),
        "{stderr}"
    );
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
    let stderr = assert_fails_naming_host(run, since, "link down");
    // The controller ended by itself (its peers lost) or by its agent (the launcher lost),
    // before the test stopped the agent.
    assert!(stderr.contains("controller ended ("), "{stderr}");
    assert!(!stderr.contains("the agent stops; stopping"), "{stderr}");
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

#[test]
fn an_agent_starts_only_nodes_and_only_for_an_authenticated_launcher() {
    use emslev_cosim::agent::{AgentClient, Credentials, StartRequest};
    let dir = TempDir::new("agent-auth");
    let (port, agent_port) = (free_port(), free_port());
    let (_, placed) = placed_scenario(
        &dir,
        "[sim]\nduration_s = 0.05\n",
        &format!("tcp/127.0.0.1:{port}"),
    );
    let endpoint = format!("tcp/127.0.0.1:{agent_port}");
    let placed = with_agent(&placed, &endpoint);
    let users = secret(&dir.path("users"), "lab-launcher:Zq8-p4ss\nother:x\n");
    let good = secret(&dir.path("good"), "lab-launcher:Zq8-p4ss\n");
    let wrong = secret(&dir.path("wrong"), "lab-launcher:guess\n");
    let log = dir.path("agent.log");
    let mut agent = start_agent(&[], &endpoint, &users, &log);
    let id = format!("aa{}", std::process::id());
    let run = |extra: &[&str]| {
        let out = Command::new(bin("emslev"))
            .args([
                "run",
                &placed,
                "--run-id",
                &id,
                "--out",
                &dir.path("x.mcap"),
            ])
            .args(extra)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    // A wrong password: the agent's session refuses the link; nothing starts.
    let (code, err) = run(&["--credentials", &wrong]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("refused this session"), "{err}");
    // No credentials at all: refused before anything is tried.
    let (code, err) = run(&[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--credentials"), "{err}");
    let scenario = std::fs::read_to_string(&placed).unwrap();
    let request = |process: &str| StartRequest {
        run_id: id.clone(),
        scenario: scenario.clone(),
        process: process.into(),
        wait: "sleep".into(),
        input_timeout_s: 30.0,
        no_lookahead: false,
        link_auth: None,
    };
    let agents = [("bench".to_string(), endpoint.clone())];
    let t = std::time::Duration::from_secs(3);
    // A session that presents no user: refused at the link, the request never arrives.
    let anon = AgentClient::connect(&id, &agents, None).unwrap();
    let e = anon.start("bench", &request("controller"), t).unwrap_err();
    assert!(e.contains("refused this session"), "{e}");
    drop(anon);
    // Authenticated, but asking for what is not a node placed here.
    let c = AgentClient::connect(
        &id,
        &agents,
        Some(&Credentials::new("lab-launcher", "Zq8-p4ss").unwrap()),
    )
    .unwrap();
    let pwned = dir.path("pwned");
    for (body, want) in [
        (b"touch /tmp/x".to_vec(), "not a start request"),
        (
            format!(r#"{{"command":"touch {pwned}"}}"#).into_bytes(),
            "not a start request",
        ),
        (
            serde_json::to_vec(&request(&format!("controller; touch {pwned}"))).unwrap(),
            "not a node process",
        ),
        (
            serde_json::to_vec(&request("recorder")).unwrap(),
            "not a node process",
        ),
        (
            serde_json::to_vec(&request("/bin/sh")).unwrap(),
            "not a node process",
        ),
        (
            serde_json::to_vec(&request("plant")).unwrap(),
            "placed on host lab",
        ),
        (
            serde_json::to_vec(&StartRequest {
                wait: format!("sleep; touch {pwned}"),
                ..request("controller")
            })
            .unwrap(),
            "wait",
        ),
        (
            serde_json::to_vec(&StartRequest {
                link_auth: Some(format!("u:p $(touch {pwned})")),
                ..request("controller")
            })
            .unwrap(),
            "link_auth",
        ),
    ] {
        let e = c.request_raw("bench", body, t).unwrap_err();
        assert!(e.contains("refused") && e.contains(want), "{want}: {e}");
    }
    drop(c);
    assert!(!std::path::Path::new(&pwned).exists());
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(!text.contains("started"), "{text}");
    // The right credentials: the run completes with the controller started by the agent.
    let (code, err) = run(&["--credentials", &good]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("the agent on host bench started controller-node pid"),
        "{err}"
    );
    // Every other host has an agent: the run's links carry a fresh credential.
    assert!(!err.contains("not authenticated"), "{err}");
    harness::signal(agent.id() as i32, "TERM");
    let st = agent.wait().unwrap();
    assert!(st.success());
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.contains("controller ended (exit status 0)"), "{text}");
    assert!(text.contains("refused a start request"), "{text}");
    assert!(
        harness::leftovers(&id).is_empty(),
        "{:?}",
        harness::leftovers(&id)
    );
}

/// 100 µs added each way on the link (a delaying relay in the launcher's namespace: this
/// kernel has no netem). Gains whose delay margin (411 µs, `emslev analyze delay-margin`)
/// allows a loop delay covering the round trip through the relay (350-385 µs measured,
/// BENCHMARKS.md): 400 ticks of 1 µs. With lookahead and without, each run's record is its
/// all-local twin's, and the vehicle stays levitated from 0.3 mm off the target.
#[test]
fn with_100_us_added_each_way_the_lookahead_run_keeps_the_all_local_record() {
    use emslev_tests::relay::Relay;
    let net = Netns::new("rl");
    let relay = Relay::start(
        Some(&net.a),
        format!("{}:9447", net.addr_a).parse().unwrap(),
        format!("{}:7447", net.addr_b).parse().unwrap(),
        std::time::Duration::from_micros(100),
    );
    let dir = TempDir::new("netns-relay");
    let (lab, bench) = (net.lab(), net.bench());
    let hosts = Hosts {
        lab: &refs(&lab),
        bench: &refs(&bench),
    };
    for (secs, extra) in [(0.1, &[][..]), (0.004, &["--no-lookahead"][..])] {
        let base = format!(
            "[controller]\nkp = 17500\nkd = 28000\n[sim]\ntick_s = 1e-6\nduration_s = {secs}\n[initial]\ngap_m = 0.0153\n[latency]\nactuator_ticks = 400\n"
        );
        let local = dir.path("local.toml");
        std::fs::write(&local, &base).unwrap();
        let placed = dir.path("placed.toml");
        std::fs::write(
            &placed,
            format!(
                "{base}[placement]\nlauncher = \"lab\"\n[placement.nodes.controller]\nhost = \"bench\"\nendpoint = \"tcp/{b}:7447\"\nconnect = \"tcp/{a}:9447\"\n",
                a = net.addr_a,
                b = net.addr_b
            ),
        )
        .unwrap();
        let (a, b) = (dir.path("local.mcap"), dir.path("placed.mcap"));
        let v = run_ok(&[&local, "--out", &a]);
        let before = relay.bytes.load(std::sync::atomic::Ordering::Relaxed);
        let id = format!("rl{}{}", std::process::id(), extra.len());
        let agent = format!("tcp/{}:7446", net.addr_b);
        let run = PlacedRun::start_with_agent(hosts, &placed, &agent, &dir, &id, &b, extra);
        let (code, stdout, stderr, _) = run.finish();
        assert_eq!(code, Some(0), "{extra:?}: {stderr}");
        let w: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        assert!(
            payloads(&a) == payloads(&b),
            "{extra:?}: placed behind the relay != all-local"
        );
        // The samples went through the relay.
        let through = relay.bytes.load(std::sync::atomic::Ordering::Relaxed) - before;
        assert!(
            through > 100_000,
            "{extra:?}: {through} bytes through the relay"
        );
        // Levitating: no event, the gap within 2 mm of the target all along.
        let sm = &v["summary"];
        assert_eq!(sm["events"].as_array().map(Vec::len), Some(0), "{sm}");
        assert!(sm["max_gap_deviation_m"].as_f64().unwrap() < 2e-3, "{sm}");
        eprintln!(
            "{extra:?}: all-local {:.0} ticks/s, remote behind the relay {:.0} ticks/s ({through} bytes relayed)",
            v["ticks_per_s"].as_f64().unwrap_or(0.0),
            w["ticks_per_s"].as_f64().unwrap_or(0.0)
        );
        assert!(harness::leftovers(&id).is_empty());
    }
}

/// The agent stops its node when the run ends otherwise than by completing: the launcher
/// interrupted (Ctrl-C), and a node of the launcher's host killed.
#[test]
fn an_interrupted_or_failed_run_has_the_agent_stop_its_node() {
    for case in ["interrupted", "local node killed"] {
        let dir = TempDir::new("agent-stop");
        let (port, agent_port) = (free_port(), free_port());
        let (_, placed) = placed_scenario(
            &dir,
            "[sim]\nduration_s = 200\n",
            &format!("tcp/127.0.0.1:{port}"),
        );
        let out = dir.path("long.mcap");
        let id = format!("as{}{}", std::process::id(), case.len());
        let agent = format!("tcp/127.0.0.1:{agent_port}");
        let mut run = PlacedRun::start_with_agent(LOOPBACK, &placed, &agent, &dir, &id, &out, &[]);
        let controller = run.agent_started_pid();
        harness::wait_for_record(&out, 400_000, 60.0);
        if case == "interrupted" {
            harness::signal(run.launcher.id() as i32, "INT");
        } else {
            let plant = run.pid_after("[launch] started plant-node pid ");
            harness::signal(plant, "KILL");
        }
        let since = std::time::Instant::now();
        let ((code, stdout, stderr, agent_code), _) = run.finish_timed();
        assert_eq!(
            code,
            Some(if case == "interrupted" { 130 } else { 1 }),
            "{case}: {stdout}\n{stderr}"
        );
        // The agent reported the node's end (finish waits for it up to 10 s) and stopped in
        // order itself when the test was done with it.
        let took = since.elapsed().as_secs_f64();
        assert!(
            stderr.contains("run ") && stderr.contains("controller ended ("),
            "{case}: {stderr}"
        );
        assert_eq!(agent_code, Some(0), "{case}: {stderr}");
        // The node is gone.
        assert!(
            !std::path::Path::new(&format!("/proc/{controller}")).exists()
                || std::fs::read_to_string(format!("/proc/{controller}/stat"))
                    .is_ok_and(|s| s.contains(") Z ")),
            "{case}: controller {controller} still runs"
        );
        eprintln!("{case}: launcher and remote node stopped in {took:.1} s");
        assert!(
            harness::leftovers(&id).is_empty(),
            "{case}: {:?}",
            harness::leftovers(&id)
        );
    }
}
