//! Issue 12: the live view (`emslev run --live`) and `emslev replay serve`, checked with a
//! Foxglove WebSocket client none of us wrote (Foxglove's npm packages under Node: protocol
//! client, ros2msg parser, CDR decoder; see emslev_tests::live_client) against the record of
//! the same run.
#![allow(clippy::unwrap_used, clippy::disallowed_methods)]

mod harness;

use emslev_cosim::log::Recording;
use emslev_cosim::msg::{Message, Value};
use emslev_tests::live_client;
use harness::{bin, scenario, RunningRun, TempDir};
use serde_json::Value as J;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

/// A JSON number or a decimal string (the client writes 64-bit integers as strings).
fn num(v: &J) -> f64 {
    match v {
        J::String(s) => s.parse().unwrap(),
        v => v.as_f64().unwrap(),
    }
}

fn int(v: &J) -> u64 {
    match v {
        J::String(s) => s.parse().unwrap(),
        v => v.as_u64().unwrap(),
    }
}

/// Every field of a received message equals the recorded message's, bit for bit.
fn same<M: Message>(got: &J, rec: &M) -> Result<(), String> {
    let h = rec.header();
    for (name, want) in [("tick", h.tick), ("time_ns", h.time_ns), ("flags", h.flags)] {
        if int(&got[name]) != want {
            return Err(format!("{name}: {} != {want}", got[name]));
        }
    }
    for (i, f) in M::FIELDS.iter().enumerate() {
        let ok = match rec.value(i) {
            Value::F64(x) => num(&got[f.name]).to_bits() == x.to_bits(),
            Value::U64(x) => int(&got[f.name]) == x,
        };
        if !ok {
            return Err(format!("{}: {} != {:?}", f.name, got[f.name], rec.value(i)));
        }
    }
    Ok(())
}

/// The record's messages of one topic by tick.
fn by_tick<M: Message>(rec: &Recording, topic: &str) -> BTreeMap<u64, M> {
    rec.decode::<M>(topic)
        .unwrap()
        .into_iter()
        .map(|m| (m.header().tick, m))
        .collect()
}

fn wait_exit(c: &mut std::process::Child, secs: f64) -> std::process::ExitStatus {
    let t = Instant::now();
    loop {
        if let Some(s) = c.try_wait().unwrap() {
            return s;
        }
        if t.elapsed().as_secs_f64() > secs {
            let _ = c.kill();
            panic!("the client did not end within {secs} s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Runs `scenario` with `--live` and the client subscribed to `topics`; returns the client's
/// lines, the record and the run's stderr.
fn live_run(
    tag: &str,
    sc: &str,
    extra: &[&str],
    topics: &[&str],
    client_args: &[&str],
) -> (Vec<J>, Recording, String, TempDir) {
    let dir = TempDir::new(tag);
    let out = dir.path("run.mcap");
    let got = dir.path("client.jsonl");
    let port = live_client::free_port();
    let addr = format!("127.0.0.1:{port}");
    let id = format!("live_{tag}_{}", std::process::id());
    // The client first (it retries until the server listens): the whole run is seen.
    let topics = topics.join(",");
    let mut args = vec!["--topics", topics.as_str(), "--timeout-s", "120"];
    args.extend_from_slice(client_args);
    let mut client = live_client::spawn(&format!("ws://{addr}"), Path::new(&got), &args);
    let mut a = vec![sc, "--run-id", &id, "--out", &out, "--live", &addr];
    a.extend_from_slice(extra);
    let run = RunningRun::start(&a);
    let (code, _, err) = run.finish(300.0);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains(&format!("live view on ws://{addr}")), "{err}");
    assert!(!err.contains("not on loopback"), "{err}");
    if client_args.contains(&"--stall-after") {
        let _ = client.kill();
        let _ = client.wait();
    } else {
        let st = wait_exit(&mut client, 60.0);
        assert!(st.success(), "client: {st}");
    }
    assert!(harness::leftovers(&id).is_empty(), "{id} left files");
    let rec = Recording::read(Path::new(&out)).unwrap();
    (live_client::lines(Path::new(&got)), rec, err, dir)
}

fn messages<'a>(lines: &'a [J], topic: &str) -> Vec<&'a J> {
    lines
        .iter()
        .filter(|l| l["kind"] == "message" && l["topic"] == topic)
        .collect()
}

/// Checks one topic's live stream against the record: same values at the same ticks, one per
/// `stride` ticks with none missing, stamped with simulated time, ending at the run's end.
fn check_topic<M: Message>(lines: &[J], rec: &Recording, topic: &str, stride: u64, tick_ns: u64) {
    let want = by_tick::<M>(rec, topic);
    let got = messages(lines, topic);
    let last = *want.keys().last().unwrap();
    assert!(
        got.len() as u64 * stride * 3 > last,
        "{topic}: {} live samples of {} ticks at one per {stride}: the client saw less than a third of the run",
        got.len(),
        last + 1
    );
    let mut prev: Option<u64> = None;
    for g in &got {
        let m = &g["msg"];
        let k = int(&m["tick"]);
        let r = want
            .get(&k)
            .unwrap_or_else(|| panic!("{topic}: tick {k} not in the record"));
        same(m, r).unwrap_or_else(|e| panic!("{topic} tick {k}: {e}"));
        // The stream's time is simulated time: the message's own stamp, not the wall clock.
        assert_eq!(int(&g["t"]), k * tick_ns, "{topic} tick {k}");
        if k != last {
            assert_eq!(k % stride, 0, "{topic}: tick {k} off the display grid");
        }
        if let Some(p) = prev {
            assert_eq!(
                k,
                (p + stride).min(last),
                "{topic}: after tick {p} came {k}"
            );
        }
        prev = Some(k);
    }
    assert_eq!(prev, Some(last), "{topic}: the live view ends with the run");
}

/// The clock messages: simulated time, in order, up to the run's end.
fn check_clock(lines: &[J], end_ns: u64, tick_ns: u64) {
    let t: Vec<u64> = lines
        .iter()
        .filter(|l| l["kind"] == "time")
        .map(|l| int(&l["t"]))
        .collect();
    assert!(t.len() > 10, "{} clock messages", t.len());
    assert!(t.windows(2).all(|w| w[0] <= w[1]), "the clock goes back");
    assert!(t.iter().all(|x| x % tick_ns == 0 && *x <= end_ns));
    assert!(*t.last().unwrap() + 2_000_000 >= end_ns, "{:?}", t.last());
}

fn advertised<'a>(lines: &'a [J], topic: &str) -> &'a J {
    lines
        .iter()
        .find(|l| l["kind"] == "advertise" && l["topic"] == topic)
        .unwrap_or_else(|| panic!("{topic} not advertised"))
}

/// The server's capabilities as the client read them.
fn capabilities(lines: &[J]) -> Vec<String> {
    let i = lines
        .iter()
        .find(|l| l["kind"] == "serverInfo")
        .expect("a serverInfo");
    i["capabilities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap().to_string())
        .collect()
}

/// The channel as the record has it: schema name, CDR, ros2msg.
fn check_advertised(lines: &[J], rec: &Recording) {
    for (topic, c) in &rec.channels {
        let a = advertised(lines, topic);
        assert_eq!(a["schemaName"], c.schema.as_str(), "{topic}");
        assert_eq!(a["encoding"], "cdr", "{topic}");
        assert_eq!(a["schemaEncoding"], "ros2msg", "{topic}");
    }
}

#[test]
fn a_foxglove_client_sees_the_thesis_run_live_with_the_records_values_and_simulated_time() {
    use emslev_cosim::msg::{PlantStateMsg, VoltageMsg};
    // 3 s of the chapter-6 run paced to the wall clock, at the default 1 000 samples per
    // channel and simulated second (one per 100 ticks of 10 µs).
    let (lines, rec, _err, _d) = live_run(
        "thesis",
        &scenario("ch6-pd.toml"),
        &["--set", "sim.duration_s=3", "--realtime"],
        &["/plant/state", "/controller/voltage"],
        &[],
    );
    check_advertised(&lines, &rec);
    // The server says it sends a clock (simulated time, checked below), and no timeline.
    assert_eq!(capabilities(&lines), ["time"]);
    check_topic::<PlantStateMsg>(&lines, &rec, "/plant/state", 100, 10_000);
    check_topic::<VoltageMsg>(&lines, &rec, "/controller/voltage", 100, 10_000);
    check_clock(&lines, 3_000_000_000, 10_000);
    // Only what was asked for is sent; the record stays complete.
    assert!(messages(&lines, "/plant/sensor").is_empty());
    assert_eq!(rec.channels["/plant/state"].count, 300_001);
    assert_eq!(rec.channels["/plant/sensor"].count, 300_001);
}

#[test]
fn a_foxglove_client_sees_each_magnet_of_the_guideway_run_live() {
    use emslev_cosim::msg::{PlantStateMsg, VehicleStateMsg};
    // Four magnets at 500 km/h over 20 simply supported spans; 0.5 s, at 200 samples per
    // simulated second (one per 500 ticks), as fast as it runs.
    let (lines, rec, _err, _d) = live_run(
        "guideway",
        &scenario("guideway-simply-supported.toml"),
        &["--set", "sim.duration_s=0.5", "--live-rate-hz", "200"],
        &["/magnet/2/state", "/vehicle/state"],
        &[],
    );
    check_advertised(&lines, &rec);
    check_topic::<PlantStateMsg>(&lines, &rec, "/magnet/2/state", 500, 10_000);
    check_topic::<VehicleStateMsg>(&lines, &rec, "/vehicle/state", 500, 10_000);
    check_clock(&lines, 500_000_000, 10_000);
}

#[test]
fn a_client_that_stops_reading_never_holds_the_run_back() {
    // The coupled 4-process run, every sample of every channel offered live (far more than
    // the socket buffers and the server's 4 096-message queue hold); the client reads 50
    // messages, then never again. The run completes with a complete record.
    let (lines, rec, err, _d) = live_run(
        "stall",
        &scenario("ch8-coupled.toml"),
        &["--set", "sim.duration_s=1.5", "--live-rate-hz", "100000"],
        &[
            "/plant/state",
            "/plant/sensor",
            "/track/deflection",
            "/plant/force",
            "/controller/voltage",
        ],
        &["--stall-after", "50"],
    );
    assert!(
        lines.iter().any(|l| l["kind"] == "stalled"),
        "the client never stalled: {} lines",
        lines.len()
    );
    for (t, c) in &rec.channels {
        if t != "/events" {
            assert_eq!(c.count, 150_001, "{t}: the record is incomplete");
        }
    }
    assert_eq!(
        rec.metadata["result"]["complete"], "true",
        "{:?}\n{err}",
        rec.metadata["result"]
    );
}

#[test]
fn replay_serve_plays_every_message_in_order_and_seeks_to_the_asked_time() {
    let dir = TempDir::new("serve");
    let out = dir.path("short.mcap");
    let o = harness::emslev(&[
        "run",
        &scenario("ch6-pd.toml"),
        "--set",
        "sim.duration_s=0.05",
        "--out",
        &out,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rec = Recording::read(Path::new(&out)).unwrap();
    let port = live_client::free_port();
    let addr = format!("127.0.0.1:{port}");
    let mut serve = std::process::Command::new(bin("emslev"))
        .args(["replay", "serve", &out, &addr])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let got = dir.path("client.jsonl");
    // Play at a tenth of real time (50 ms of record in 0.5 s); at the end, seek to 25 ms and
    // play to the end again.
    let mut client = live_client::spawn(
        &format!("ws://{addr}"),
        Path::new(&got),
        &[
            "--play",
            "0.1",
            "--seek-ns",
            "25000000",
            "--timeout-s",
            "60",
        ],
    );
    let st = wait_exit(&mut client, 90.0);
    harness::signal(serve.id() as i32, "INT");
    let code = serve.wait().unwrap();
    let mut err = String::new();
    use std::io::Read;
    serve
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(st.success(), "client {st}");
    assert_eq!(code.code(), Some(0), "{err}");
    assert!(err.contains(&format!("on ws://{addr}")), "{err}");
    let lines = live_client::lines(Path::new(&got));
    check_advertised(&lines, &rec);
    let caps = capabilities(&lines);
    assert!(
        caps.contains(&"playbackControl".to_string()) && caps.contains(&"time".to_string()),
        "{caps:?}"
    );
    let states: Vec<&J> = lines.iter().filter(|l| l["kind"] == "state").collect();
    // Paused until asked to play; Ended at the record's end; the seek answered where asked.
    assert_eq!(states[0]["status"], 1, "{states:?}");
    assert!(states
        .iter()
        .any(|s| s["status"] == 3 && int(&s["t"]) == 50_000_000));
    let seek = states
        .iter()
        .find(|s| s["request_id"] == "seek-1")
        .expect("an answer to the seek");
    assert_eq!(seek["did_seek"], true);
    assert_eq!(int(&seek["t"]), 25_000_000);
    // Two passes, each in time order: all of the record, then from 25 ms on.
    let msgs: Vec<&J> = lines.iter().filter(|l| l["kind"] == "message").collect();
    let times: Vec<u64> = msgs.iter().map(|m| int(&m["t"])).collect();
    let cut = times
        .windows(2)
        .position(|w| w[1] < w[0])
        .map(|i| i + 1)
        .expect("a second pass after the seek");
    assert!(
        times[cut..].windows(2).all(|w| w[0] <= w[1]),
        "a third pass"
    );
    assert_eq!(
        times[cut], 25_000_000,
        "the seek landed at {} ns",
        times[cut]
    );
    for (topic, c) in &rec.channels {
        let pass = |ms: &[&J]| -> Vec<Vec<u8>> {
            ms.iter()
                .filter(|m| m["topic"] == topic.as_str())
                .map(|m| int(&m["msg"]["tick"]).to_le_bytes().to_vec())
                .collect()
        };
        let all: Vec<Vec<u8>> = c
            .messages
            .iter()
            .map(|(t, _)| (t / 10_000).to_le_bytes().to_vec())
            .collect();
        let from: Vec<Vec<u8>> = c
            .messages
            .iter()
            .filter(|(t, _)| *t >= 25_000_000)
            .map(|(t, _)| (t / 10_000).to_le_bytes().to_vec())
            .collect();
        assert_eq!(pass(&msgs[..cut]), all, "{topic}: first pass");
        assert_eq!(pass(&msgs[cut..]), from, "{topic}: after the seek");
    }
    // The values too, on the plant's state.
    let want = by_tick::<emslev_cosim::msg::PlantStateMsg>(&rec, "/plant/state");
    for m in msgs.iter().filter(|m| m["topic"] == "/plant/state") {
        let k = int(&m["msg"]["tick"]);
        same(&m["msg"], &want[&k]).unwrap_or_else(|e| panic!("tick {k}: {e}"));
    }
}

#[test]
fn bad_live_options_are_refused_before_anything_starts() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let sc = scenario("ch6-pd.toml");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--live".into(), format!("127.0.0.1:{port}")],
            "cannot listen there",
        ),
        (vec!["--live".into(), "nonsense".into()], "no port"),
        (
            vec![
                "--live".into(),
                "127.0.0.1:0".into(),
                "--live-rate-hz".into(),
                "0".into(),
            ],
            "must be a positive number",
        ),
    ];
    for (extra, needle) in cases {
        let mut a: Vec<&str> = vec!["run", &sc, "--set", "sim.duration_s=0.01"];
        a.extend(extra.iter().map(String::as_str));
        let o = harness::emslev(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{a:?}: {err}");
        assert!(err.contains(needle), "{a:?}: {err}");
        assert!(!err.contains("started"), "{a:?} started nodes: {err}");
    }
    // `--live` before the scenario takes it as the address: said so.
    let o = harness::emslev(&["run", "--live", &sc]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("that is a file, not an address"), "{err}");
    // A non-loopback address is the user's choice, said as a warning (port 0: a free one).
    let dir = TempDir::new("exposed");
    let out = dir.path("run.mcap");
    let o = harness::emslev(&[
        "run",
        &sc,
        "--set",
        "sim.duration_s=0.01",
        "--out",
        &out,
        "--live",
        "0.0.0.0:0",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert_eq!(err.matches("not on loopback").count(), 1, "{err}");
    // replay serve: a missing file, an empty address.
    let o = harness::emslev(&["replay", "serve", &dir.path("none.mcap")]);
    assert_eq!(o.status.code(), Some(2));
    drop(taken);
}

#[test]
fn the_foxglove_layout_plots_fields_that_the_bundled_graphs_publish() {
    use emslev_cosim::graph::Graph;
    use emslev_cosim::msg::KindVisitor;
    struct Names;
    impl KindVisitor for Names {
        type Out = Vec<&'static str>;
        fn visit<M: Message>(self) -> Self::Out {
            M::FIELDS.iter().map(|f| f.name).collect()
        }
    }
    let mut known = std::collections::BTreeSet::new();
    for sc in [
        "ch6-pd.toml",
        "ch8-coupled.toml",
        "guideway-simply-supported.toml",
        "lateral-curve.toml",
        "lateral-spans.toml",
        "yaw-curve.toml",
        "roll-curve.toml",
    ] {
        let s = emslev_cosim::Scenario::load(Some(Path::new(&scenario(sc))), &[]).unwrap();
        for c in Graph::of(&s).unwrap().channels {
            for f in c.kind.visit(Names) {
                known.insert(format!("{}.{f}", c.topic));
            }
            known.insert(c.topic.clone());
        }
    }
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/foxglove-layout.json");
    let v: J = serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
    let mut n = 0;
    for (id, c) in v["configById"].as_object().unwrap() {
        let mut paths: Vec<&str> = c["paths"]
            .as_array()
            .map(|a| a.iter().map(|p| p["value"].as_str().unwrap()).collect())
            .unwrap_or_default();
        paths.extend(c["xAxisPath"]["value"].as_str());
        paths.extend(c["topicPath"].as_str());
        assert!(!paths.is_empty(), "{id} shows nothing");
        for p in paths {
            assert!(
                known.contains(p),
                "{id}: {p} is published by no bundled scenario"
            );
            n += 1;
        }
    }
    assert!(n >= 20, "{n} paths");
    // Every panel the layout tree names is configured, and every configured one is placed.
    fn leaves<'a>(t: &'a J, out: &mut Vec<&'a str>) {
        match t {
            J::String(s) => out.push(s),
            J::Object(o) => {
                leaves(&o["first"], out);
                leaves(&o["second"], out);
            }
            _ => panic!("layout node {t}"),
        }
    }
    let mut placed = Vec::new();
    leaves(&v["layout"], &mut placed);
    placed.sort();
    let mut ids: Vec<&str> = v["configById"]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    ids.sort();
    assert_eq!(placed, ids);
}

/// An FMU block is served live like any block: ch6-pd's plant exported as an FMU
/// (`emslev export fmu`) and run back as the plant block (in `fmu-node`), its state seen by the
/// client with the record's values.
#[test]
fn a_foxglove_client_sees_an_fmu_blocks_channel_live() {
    use emslev_cosim::msg::PlantStateMsg;
    let dir = TempDir::new("live-fmu");
    let fmu = dir.path("plant.fmu");
    let sc = scenario("ch6-pd.toml");
    let o = harness::emslev(&["export", "fmu", &sc, "--block", "plant", "--out", &fmu]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let d = emslev_fmu::Fmu::inspect(Path::new(&fmu)).unwrap();
    let with = dir.path("fmu-plant.toml");
    std::fs::write(
        &with,
        format!(
            "{}\n{}",
            std::fs::read_to_string(&sc).unwrap(),
            emslev_cosim::models::fmu::export::entry_by_name("plant", &fmu, &d)
        ),
    )
    .unwrap();
    let (lines, rec, _err, _d) = live_run(
        "fmu",
        &with,
        &["--set", "sim.duration_s=0.5", "--live-rate-hz", "200"],
        &["/plant/state"],
        &[],
    );
    check_advertised(&lines, &rec);
    check_topic::<PlantStateMsg>(&lines, &rec, "/plant/state", 500, 10_000);
    check_clock(&lines, 500_000_000, 10_000);
    assert_eq!(rec.channels["/plant/state"].count, 50_001);
}
