//! Bench binary for the co-simulation: ticks per second for the in-process transport, for
//! three node processes over iceoryx2, and for three nodes plus the recorder, each for the
//! rigid and the coupled model; plus the iceoryx2 round-trip latency between two processes
//! for each wait strategy, measured with the same transport the nodes use, and the Zenoh round
//! trip over TCP on loopback (`-- --zenoh-only` for that alone). `-- --veth-only` (root: it
//! makes two network namespaces): the Zenoh round trip across a veth pair and a controller
//! placed in the other namespace behind an agent, with and without 100 µs added each way.
//!
//! `-- --rates-only`: the ticks-per-second table alone; `-- --live-only`: the live view's;
//! `-- --ratio-only [ROUNDS]`: the recorder's cost as a ratio, runs without it and with it
//! (lz4, zstd, uncompressed) alternated (default 7 rounds) so that a round sees one host.
//!
//! `cargo build --release --workspace && cargo bench -p emslev --bench cosim`
#![allow(
    clippy::disallowed_macros,
    clippy::disallowed_methods,
    clippy::unwrap_used
)] // a benchmark reads the wall clock

use emslev_cosim::msg::{names, Header, SensorMsg, Topic, VoltageMsg};
use emslev_cosim::transport::iox::{remove_run_files, Iceoryx2};
use emslev_cosim::transport::{
    await_subscribers, recv_tick, Publish, StopFlag, Transport, WaitStrategy,
};
use emslev_cosim::Scenario;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

fn bins() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(|d| d.parent()).unwrap().to_path_buf();
    assert!(
        dir.join("plant-node").exists(),
        "build first: cargo build --release --workspace"
    );
    dir
}

fn scenario(kind: &str, seconds: f64) -> (Scenario, Vec<String>) {
    let set = vec![
        format!("model.kind={kind}"),
        format!("sim.duration_s={seconds}"),
        "initial.gap_m=0.0151".to_string(),
    ];
    let mut s = Scenario::from_toml_str("", "bench", &set).unwrap();
    if kind == "coupled" {
        s.controller.kp = 40_000.0;
        s.controller.kd = 56_000.0;
    }
    let mut sets = set.clone();
    sets.push(format!("controller.kp={}", s.controller.kp));
    sets.push(format!("controller.kd={}", s.controller.kd));
    (s, sets)
}

/// Starts the node processes by hand (like a user in four shells) and times them.
fn processes(kind: &str, seconds: f64, recorder: bool, wait: &str) -> f64 {
    processes_with(kind, seconds, recorder, wait, &[], &[], &[])
}

/// The same with extra scenario overrides and node arguments.
fn processes_with(
    kind: &str,
    seconds: f64,
    recorder: bool,
    wait: &str,
    extra_sets: &[&str],
    node_args: &[&str],
    recorder_args: &[&str],
) -> f64 {
    let (s, mut sets) = scenario(kind, seconds);
    sets.extend(extra_sets.iter().map(|x| x.to_string()));
    let dir = bins();
    let id = format!("bench{}_{kind}_{recorder}", std::process::id());
    let out = std::env::temp_dir().join(format!("{id}.mcap"));
    let mut names = vec!["controller-node", "plant-node"];
    if kind == "coupled" {
        names.insert(0, "track-node");
    }
    if recorder {
        names.insert(0, "recorder");
    }
    let start = Instant::now();
    let mut kids = Vec::new();
    for n in names {
        let mut c = Command::new(dir.join(n));
        c.args(["--run-id", &id, "--wait", wait]);
        for x in &sets {
            c.args(["--set", x]);
        }
        if !recorder {
            c.arg("--no-recorder");
        }
        if n == "recorder" {
            c.arg("--out").arg(&out).args(recorder_args);
        } else {
            c.args(node_args);
        }
        kids.push(c.stderr(std::process::Stdio::null()).spawn().unwrap());
    }
    for mut k in kids {
        assert!(k.wait().unwrap().success());
    }
    let wall = start.elapsed().as_secs_f64();
    let _ = std::fs::remove_file(&out);
    remove_run_files(&id).unwrap();
    (s.ticks() + 1) as f64 / wall
}

fn inprocess(kind: &str, seconds: f64) -> f64 {
    let (s, _) = scenario(kind, seconds);
    let out = std::env::temp_dir().join(format!("bench-inproc-{}.mcap", std::process::id()));
    let (wall, _) = emslev_launch::run::run_inprocess(
        &s,
        (&out, None),
        (emslev_cosim::codec::Encoding::Cdr, Default::default()),
        "bench",
        true,
        None,
        &emslev_cosim::transport::StopFlag::new(),
    )
    .unwrap();
    let _ = std::fs::remove_file(&out);
    (s.ticks() + 1) as f64 / wall
}

const ROUNDS: u64 = 20_000;

/// The pong loop on any transport: echo every sensor sample as a voltage sample.
fn echo<T: Transport>(t: &T, wait: WaitStrategy) {
    let mut sub = t
        .subscriber(&Topic::<SensorMsg>::new(names::SENSOR))
        .unwrap();
    let mut publ = t
        .publisher(&Topic::<VoltageMsg>::new(names::VOLTAGE))
        .unwrap();
    await_subscribers(&publ, 1, t.stop(), Duration::from_secs(10)).unwrap();
    for k in 0..ROUNDS {
        let m = recv_tick(&mut sub, wait, t.stop(), Duration::from_secs(10), k).unwrap();
        publ.send(&VoltageMsg {
            header: m.header,
            ..Default::default()
        })
        .unwrap();
    }
}

/// The ping loop on any transport, against a pong started beside it: sorted round trips [µs].
fn ping<T: Transport>(t: &T, wait: WaitStrategy, child: Option<std::process::Child>) -> (f64, f64) {
    let mut sub = t
        .subscriber(&Topic::<VoltageMsg>::new(names::VOLTAGE))
        .unwrap();
    let mut publ = t
        .publisher(&Topic::<SensorMsg>::new(names::SENSOR))
        .unwrap();
    await_subscribers(&publ, 1, t.stop(), Duration::from_secs(10)).unwrap();
    let mut rtt = Vec::with_capacity(ROUNDS as usize);
    for k in 0..ROUNDS {
        let s = Instant::now();
        publ.send(&SensorMsg {
            header: Header::new(k, 1, false),
            ..Default::default()
        })
        .unwrap();
        recv_tick(&mut sub, wait, t.stop(), Duration::from_secs(10), k).unwrap();
        rtt.push(s.elapsed().as_secs_f64() * 1e6);
    }
    if let Some(mut c) = child {
        c.wait().unwrap();
    }
    rtt.sort_by(f64::total_cmp);
    (rtt[rtt.len() / 2], rtt[rtt.len() * 99 / 100])
}

/// The pong side, in a child process.
fn pong(id: &str, wait: WaitStrategy) {
    let t = Iceoryx2::new(id, "pong", StopFlag::new(), wait).unwrap();
    echo(&t, wait);
    std::thread::sleep(Duration::from_millis(200));
}

/// Round trip through iceoryx2 between two processes with a wait strategy: median and p99.
fn roundtrip(wait: &str) -> (f64, f64) {
    let strategy: WaitStrategy = wait.parse().unwrap();
    let id = format!("rtt{}", std::process::id());
    let t = Iceoryx2::new(&id, "ping", StopFlag::new(), strategy).unwrap();
    let child = Command::new(std::env::current_exe().unwrap())
        .args(["pong", &id, wait])
        .spawn()
        .unwrap();
    let r = ping(&t, strategy, Some(child));
    drop(t);
    remove_run_files(&id).unwrap();
    r
}

/// The pong side over Zenoh, in a child process listening on `ep`.
fn zpong(run: &str, ep: &str) {
    use emslev_cosim::transport::zenoh::{Endpoints, Zenoh};
    let wait = WaitStrategy::default();
    let e = Endpoints {
        listen: vec![ep.to_string()],
        connect: vec![],
        link_auth: None,
    };
    let t = Zenoh::new(run, "pong", StopFlag::new(), wait, &e).unwrap();
    echo(&t, wait);
    std::thread::sleep(Duration::from_millis(300));
}

/// Round trip over Zenoh (TCP on loopback) between two processes: median and p99.
fn zroundtrip() -> (f64, f64) {
    use emslev_cosim::transport::zenoh::{Endpoints, Zenoh};
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let run = format!("zrtt{}", std::process::id());
    let child = Command::new(std::env::current_exe().unwrap())
        .args(["zpong", &run, &ep])
        .spawn()
        .unwrap();
    let wait = WaitStrategy::default();
    let e = Endpoints {
        listen: vec![],
        connect: vec![ep],
        link_auth: None,
    };
    let t = Zenoh::new(&run, "ping", StopFlag::new(), wait, &e).unwrap();
    ping(&t, wait, Some(child))
}

/// The ping side over Zenoh in a process of its own (another network namespace), against a
/// pong listening at `ep`: prints the median and p99 [µs].
fn zping(run: &str, ep: &str) {
    use emslev_cosim::transport::zenoh::{Endpoints, Zenoh};
    let wait = WaitStrategy::default();
    let e = Endpoints {
        listen: vec![],
        connect: vec![ep.to_string()],
        link_auth: None,
    };
    let t = Zenoh::new(run, "ping", StopFlag::new(), wait, &e).unwrap();
    let (med, p99) = ping(&t, wait, None);
    println!("{med} {p99}");
}

fn prefixed(prefix: &[String], program: &std::path::Path) -> Command {
    let mut c = Command::new(&prefix[0]);
    c.args(&prefix[1..]).arg(program);
    c
}

/// Ticks per second that `emslev run --json` reports.
fn run_rate(mut c: Command) -> f64 {
    let out = c.output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|_| {
        panic!(
            "emslev run: {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    assert_eq!(v["outcome"], "completed", "{v}");
    v["ticks_per_s"].as_f64().unwrap()
}

/// Across a veth pair between two network namespaces (made here; root): the Zenoh round trip
/// (the floor), and the controller placed behind an agent in the other namespace against the
/// all-local run, with and without 100 µs added each way by a delaying relay.
fn veth_section() {
    use emslev_tests::{netns::Netns, relay::Relay};
    let net = Netns::new("bv");
    let (lab, bench) = (net.lab(), net.bench());
    let exe = std::env::current_exe().unwrap();
    let relay = Relay::start(
        Some(&net.a),
        format!("{}:9447", net.addr_a).parse().unwrap(),
        format!("{}:7447", net.addr_b).parse().unwrap(),
        Duration::from_micros(100),
    );
    let listen = format!("tcp/{}:7447", net.addr_b);
    let via_relay = format!("tcp/{}:9447", net.addr_a);
    println!("\n## veth between two network namespaces: Zenoh round trip, 64-byte samples, {ROUNDS} rounds");
    for (label, connect) in [
        ("direct", &listen),
        ("+100 µs each way (relay)", &via_relay),
    ] {
        let run = format!("vrtt{}", std::process::id());
        let mut pong = prefixed(&bench, &exe)
            .args(["zpong", &run, &listen])
            .spawn()
            .unwrap();
        let out = prefixed(&lab, &exe)
            .args(["zping", &run, connect])
            .output()
            .unwrap();
        pong.wait().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        let v: Vec<f64> = text
            .split_whitespace()
            .filter_map(|x| x.parse().ok())
            .collect();
        println!(
            "zenoh {label:<26} median {:>7.1} µs   p99 {:>7.1} µs",
            v[0], v[1]
        );
    }
    let dir = std::env::temp_dir().join(format!("emslev-bench-veth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let secret = |name: &str| {
        use std::os::unix::fs::PermissionsExt;
        let p = dir.join(name);
        std::fs::write(&p, "bench:b3nch-pw\n").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        p
    };
    let (users, creds) = (secret("users"), secret("credentials"));
    let agent_ep = format!("tcp/{}:7446", net.addr_b);
    let mut agent = prefixed(&bench, &bins().join("emslev"))
        .args(["agent", "--host", "bench", "--listen", &agent_ep, "--users"])
        .arg(&users)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(1));
    let emslev = bins().join("emslev");
    let mut n = 0;
    let mut rate = |base: &str, connect: Option<&str>, extra: &[&str]| -> f64 {
        n += 1;
        let f = dir.join(format!("s{n}.toml"));
        let mut text = base.to_string();
        if let Some(c) = connect {
            text += &format!(
                "[placement]\nlauncher = \"lab\"\n[placement.nodes.controller]\nhost = \"bench\"\nendpoint = \"{listen}\"\nconnect = \"{c}\"\n[placement.hosts.bench]\nagent = \"{agent_ep}\"\n"
            );
        }
        std::fs::write(&f, text).unwrap();
        let out = dir.join(format!("s{n}.mcap"));
        let mut c = match connect {
            None => Command::new(&emslev),
            Some(_) => prefixed(&lab, &emslev),
        };
        c.arg("run").arg(&f).arg("--out").arg(&out).arg("--json");
        c.arg("--credentials").arg(&creds).args(extra);
        let r = run_rate(c);
        let _ = std::fs::remove_file(&out);
        r
    };
    println!("\n## veth: controller behind an agent in the other namespace vs all-local, rigid, + recorder, loop held at its equilibrium; 10 001 ticks at d = 0, 200 001 else (the rates include the start: the nodes' Zenoh sessions find each other within ~0.1-0.5 s)");
    for d in [0u64, 25, 250] {
        let secs = if d == 0 { 0.1 } else { 2.0 };
        let base = format!("[sim]\nduration_s = {secs}\n[initial]\ngap_m = 0.015\n[latency]\nactuator_ticks = {d}\n");
        let local = rate(&base, None, &[]);
        let direct = rate(&base, Some(&listen), &[]);
        let delayed = rate(&base, Some(&via_relay), &[]);
        println!(
            "d = {d:>3} ticks   all-local {local:>9.0}   remote {direct:>9.0} ({:.2}x)   remote +100 µs each way {delayed:>9.0} ({:.2}x)",
            direct / local,
            delayed / local
        );
    }
    // Gains whose delay margin (411 µs, `emslev analyze delay-margin`) allows a loop delay
    // that covers the round trip through the relay (350-385 µs): 400 ticks of 1 µs + h/2 =
    // 400.5 µs; levitating, from 0.3 mm off the target gap. No lookahead: 10 001 ticks.
    let base = |secs: f64| {
        format!("[controller]\nkp = 17500\nkd = 28000\n[sim]\ntick_s = 1e-6\nduration_s = {secs}\n[initial]\ngap_m = 0.0153\n[latency]\nactuator_ticks = 400\n")
    };
    let local = rate(&base(0.5), None, &[]);
    let ahead = rate(&base(0.5), Some(&via_relay), &[]);
    let plain = rate(&base(0.01), Some(&via_relay), &["--no-lookahead"]);
    println!(
        "K_p 17500, K_d 28000, 1 µs tick, d = 400 ticks (400.5 µs loop delay), +100 µs each way, 500 001 ticks: all-local {local:>9.0}   remote, lookahead {ahead:>9.0} ({:.2}x)   remote, no lookahead {plain:>9.0} ({:.2}x)",
        ahead / local,
        plain / local
    );
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(agent.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    agent.wait().unwrap();
    drop(relay);
    let _ = std::fs::remove_dir_all(&dir);
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() >= 4 && args[1] == "pong" {
        pong(&args[2], args[3].parse().unwrap());
        return;
    }
    if args.len() >= 4 && args[1] == "zpong" {
        zpong(&args[2], &args[3]);
        return;
    }
    if args.len() >= 4 && args[1] == "zping" {
        zping(&args[2], &args[3]);
        return;
    }
    if args.iter().any(|a| a == "--veth-only") {
        veth_section();
        return;
    }
    if args.iter().any(|a| a == "--placed-only") {
        placed_section();
        return;
    }
    if args.iter().any(|a| a == "--rates-only") {
        emslev_cosim::transport::iox::quiet_logs();
        rates_section();
        return;
    }
    if let Some(i) = args.iter().position(|a| a == "--ratio-only") {
        emslev_cosim::transport::iox::quiet_logs();
        let pairs = args.get(i + 1).and_then(|a| a.parse().ok()).unwrap_or(7);
        ratio_section(pairs);
        return;
    }
    if args.iter().any(|a| a == "--live-only") {
        live_section();
        return;
    }
    if args.iter().any(|a| a == "--zenoh-only") {
        let (med, p99) = zroundtrip();
        println!("zenoh (TCP, loopback) median {med:>7.1} µs   p99 {p99:>7.1} µs");
        return;
    }
    emslev_cosim::transport::iox::quiet_logs();
    println!("## iceoryx2 round trip, 2 processes, 64-byte samples, {ROUNDS} rounds");
    for w in ["busy", "yield:200", "sleep"] {
        let (med, p99) = roundtrip(w);
        println!("{w:<10} median {med:>7.1} µs   p99 {p99:>7.1} µs");
    }
    let (med, p99) = zroundtrip();
    println!("zenoh (TCP, loopback, yield:200) median {med:>7.1} µs   p99 {p99:>7.1} µs");
    rates_section();
    println!("\n## lookahead: iceoryx2 nodes + recorder, delay d on the actuator link (the loop held at its equilibrium, so every run lasts 5 s simulated; best of 3)");
    for kind in ["rigid", "coupled"] {
        let best = |f: &dyn Fn() -> f64| (0..3).map(|_| f()).fold(0.0, f64::max);
        for d in [0u64, 25, 250] {
            let set = [
                format!("latency.actuator_ticks={d}"),
                "initial.gap_m=0.015".into(),
            ];
            let set: Vec<&str> = set.iter().map(String::as_str).collect();
            let with = best(&|| processes_with(kind, 5.0, true, "yield:200", &set, &[], &[]));
            let without = best(&|| {
                processes_with(kind, 5.0, true, "yield:200", &set, &["--no-lookahead"], &[])
            });
            println!(
                "{kind:<8} d = {d:>3} ticks   lookahead {with:>9.0}   plain lockstep {without:>9.0}   ratio {:.2}",
                with / without
            );
        }
    }
    placed_section();
    live_section();
}

/// Ticks per second of each runner, rigid and coupled (issue 7's table).
fn rates_section() {
    println!("\n## ticks per second (10 µs tick, 5 s simulated = 500 001 ticks; best of 3)");
    for kind in ["rigid", "coupled"] {
        let best = |f: &dyn Fn() -> f64| (0..3).map(|_| f()).fold(0.0, f64::max);
        let a = best(&|| inprocess(kind, 5.0));
        let b = best(&|| processes(kind, 5.0, false, "yield:200"));
        let c = best(&|| processes(kind, 5.0, true, "yield:200"));
        let d = best(&|| processes(kind, 5.0, true, "sleep"));
        println!("{kind:<8} in-process {a:>9.0}   iceoryx2 nodes {b:>9.0}   + recorder {c:>9.0}   + recorder, wait=sleep {d:>9.0}");
    }
}

/// The recorder's cost: the 3-process run and the same run with the recorder (lz4, the
/// default; zstd; uncompressed), alternated `pairs` times for each model in a rotating order,
/// so a host whose speed drifts over minutes (this one: 30-65 k ticks/s for one command in one
/// afternoon) moves every variant of a round together. Reports the median of each variant's
/// ratios to the run without the recorder of its round, and the median rates.
fn ratio_section(pairs: usize) {
    println!("\n## the recorder's cost: iceoryx2 nodes without and with the recorder, alternated, {pairs} rounds of 5 s simulated runs");
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let variants: [(&str, Option<&str>); 4] = [
        ("without", None),
        ("lz4", Some("lz4")),
        ("zstd", Some("zstd")),
        ("none", Some("none")),
    ];
    for kind in ["rigid", "coupled"] {
        let mut rates = vec![Vec::new(); variants.len()];
        for round in 0..pairs {
            let mut r = vec![0.0; variants.len()];
            for j in 0..variants.len() {
                let i = (j + round) % variants.len();
                r[i] = match variants[i].1 {
                    None => processes(kind, 5.0, false, "yield:200"),
                    Some(c) => processes_with(
                        kind,
                        5.0,
                        true,
                        "yield:200",
                        &[],
                        &[],
                        &["--compression", c],
                    ),
                };
            }
            print!("{kind:<8} round {round}: without {:>9.0}", r[0]);
            for (i, (name, _)) in variants.iter().enumerate().skip(1) {
                print!("   {name} {:>9.0} ({:.2})", r[i], r[i] / r[0]);
            }
            println!();
            for (i, x) in r.iter().enumerate() {
                rates[i].push(if i == 0 { *x } else { x / r[0] });
            }
        }
        print!("{kind:<8} median: without {:>9.0}", median(&rates[0]));
        for (i, (name, _)) in variants.iter().enumerate().skip(1) {
            let lo = rates[i].iter().copied().fold(f64::INFINITY, f64::min);
            let hi = rates[i].iter().copied().fold(0.0, f64::max);
            print!("   {name} {:.2}× ({lo:.2}-{hi:.2})", median(&rates[i]));
        }
        println!();
    }
}

/// The coupled 4-process run with the recorder, without and with the live view (issue 12):
/// no client, a Foxglove client reading every channel (Foxglove's npm client under Node, the
/// tests' client), a client that stops reading after 50 messages; at the default 1 000 samples
/// per channel and simulated second, and with every sample offered (100 000 Hz).
fn live_section() {
    use emslev_tests::live_client;
    println!("\n## live view: coupled, iceoryx2 nodes + recorder, 5 s simulated (best of 3)");
    let best = |f: &dyn Fn() -> f64| (0..3).map(|_| f()).fold(0.0, f64::max);
    let off = best(&|| processes("coupled", 5.0, true, "yield:200"));
    println!("without --live                              {off:>9.0} ticks/s");
    let topics = "/plant/state,/plant/sensor,/track/deflection,/plant/force,/controller/voltage";
    for rate in ["1000", "100000"] {
        for (what, client) in [
            ("no client", None),
            ("a client reading", Some(vec!["--quiet"])),
            (
                "a client stalled after 50",
                Some(vec!["--quiet", "--stall-after", "50"]),
            ),
        ] {
            let r = best(&|| {
                let port = live_client::free_port();
                let addr = format!("127.0.0.1:{port}");
                let out = std::env::temp_dir().join(format!("bench-live-{port}.jsonl"));
                let mut c = client.as_ref().map(|a| {
                    let mut args = vec!["--topics", topics, "--timeout-s", "120"];
                    args.extend_from_slice(a);
                    live_client::spawn(&format!("ws://{addr}"), &out, &args)
                });
                // The client connects first (it retries until the server listens).
                std::thread::sleep(Duration::from_millis(300));
                let rate_arg = ["--live", &addr, "--live-rate-hz", rate];
                let r = processes_with("coupled", 5.0, true, "yield:200", &[], &[], &rate_arg);
                if let Some(c) = c.as_mut() {
                    let _ = c.kill();
                    let _ = c.wait();
                }
                let _ = std::fs::remove_file(&out);
                r
            });
            println!(
                "--live-rate-hz {rate:>6}, {what:<26} {r:>9.0} ticks/s   {:.2}× without",
                r / off
            );
        }
    }
}

/// The controller placed on another "host" (`[placement]`, its links over Zenoh with
/// batching, on loopback) against the same nodes all on iceoryx2, for delays on the actuator
/// link of 0, 25 and 250 ticks (lookahead).
fn placed_section() {
    println!("\n## placed: controller on host `bench` over Zenoh (TCP loopback), the others on iceoryx2, + recorder; 0.5 s simulated = 50 001 ticks; best of 2");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let placement = format!(
        "placement.nodes={{controller={{host=\"bench\",endpoint=\"tcp/127.0.0.1:{port}\"}}}}"
    );
    for kind in ["rigid", "coupled"] {
        let best = |f: &dyn Fn() -> f64| (0..2).map(|_| f()).fold(0.0, f64::max);
        for d in [0u64, 25, 250] {
            let delay = format!("latency.actuator_ticks={d}");
            let local_set = [delay.as_str(), "initial.gap_m=0.015"];
            let placed_set = [
                delay.as_str(),
                "initial.gap_m=0.015",
                "placement.launcher=lab",
                placement.as_str(),
            ];
            let local =
                best(&|| processes_with(kind, 0.5, true, "yield:200", &local_set, &[], &[]));
            let placed =
                best(&|| processes_with(kind, 0.5, true, "yield:200", &placed_set, &[], &[]));
            let placed_plain = best(&|| {
                processes_with(
                    kind,
                    0.5,
                    true,
                    "yield:200",
                    &placed_set,
                    &["--no-lookahead"],
                    &[],
                )
            });
            println!(
                "{kind:<8} d = {d:>3} ticks   all-local {local:>9.0}   placed {placed:>9.0} ({:.2}x)   placed, no lookahead {placed_plain:>9.0}",
                placed / local
            );
        }
    }
    // A digital controller (period n): between its samples it runs ahead of the plant, so a
    // placed run pays a round trip per sample, not per tick — even with no delay.
    let best = |f: &dyn Fn() -> f64| (0..2).map(|_| f()).fold(0.0, f64::max);
    for n in [10u64, 50] {
        let period = format!("controller.period_ticks={n}");
        let local_set = [period.as_str(), "initial.gap_m=0.015"];
        let placed_set = [
            period.as_str(),
            "initial.gap_m=0.015",
            "placement.launcher=lab",
            placement.as_str(),
        ];
        let local = best(&|| processes_with("rigid", 0.5, true, "yield:200", &local_set, &[], &[]));
        let placed =
            best(&|| processes_with("rigid", 0.5, true, "yield:200", &placed_set, &[], &[]));
        let plain = best(&|| {
            processes_with(
                "rigid",
                0.5,
                true,
                "yield:200",
                &placed_set,
                &["--no-lookahead"],
                &[],
            )
        });
        println!(
            "rigid    d =   0, controller period {n:>2} ticks   all-local {local:>9.0}   placed {placed:>9.0} ({:.2}x)   placed, no lookahead {plain:>9.0}",
            placed / local
        );
    }
}
