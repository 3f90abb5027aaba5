#![allow(
    clippy::disallowed_macros,
    clippy::unwrap_used,
    clippy::disallowed_methods
)] // tests: panics are failures; wall clock only for time-outs
//! Issue 8 (hardening), with the real binaries: bad input gets one clear line naming the
//! problem and exit 2 before anything starts; a record is never lost or trusted blindly.

mod harness;
use harness::*;

/// Runs `emslev args`, expects exit 2 and exactly one line on stderr holding every `needle`.
fn refused(args: &[&str], needles: &[&str]) {
    let out = emslev(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "emslev {args:?}: {err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "emslev {args:?}: not one line: {err}");
    assert!(lines[0].len() < 400, "emslev {args:?}: too long: {err}");
    for n in needles {
        assert!(lines[0].contains(n), "emslev {args:?}: {n:?} not in {err}");
    }
    assert!(!err.contains("\x1b["), "ANSI in {err}");
    assert!(
        !err.contains("panicked") && !err.contains("Backtrace"),
        "{err}"
    );
}

/// Every number that becomes a count or a size is checked before use (exit 2, the key named).
#[test]
fn counts_and_sizes_are_bounded_before_use() {
    let pd = scenario("ch6-pd.toml");
    let pd = pd.as_str();
    // Seconds of latency that would overflow the tick count (was: 2^64-1 ticks, no delay).
    refused(
        &["simulate", pd, "--set", "latency.sensor_s=1e30"],
        &["latency.sensor_s", "ticks"],
    );
    // A relative tolerance below f64's resolution (was: the adaptive step shrank forever).
    refused(
        &["simulate", pd, "--set", "sim.rtol=1e-30"],
        &["sim.rtol", "1e-30", "f64"],
    );
    refused(
        &["simulate", pd, "--set", "sim.substeps=4000000000"],
        &["sim.substeps", "at most"],
    );
    // Simulated time past u64 nanoseconds (was: saturating times).
    refused(
        &[
            "simulate",
            pd,
            "--set",
            "sim.tick_s=1000",
            "--set",
            "sim.duration_s=1e12",
        ],
        &["sim.duration_s", "ns"],
    );
    refused(
        &["simulate", pd, "--set", "sim.duration_s=1e6"],
        &["sim.duration_s", "1e10 ticks"],
    );
    // Grids whose product is astronomically large (was: abort with a backtrace / memory).
    refused(
        &[
            "study",
            "sweep",
            pd,
            "--grid",
            "controller.kp=1:2:100000",
            "--grid",
            "controller.kd=1:2:100000",
            "--grid",
            "controller.ki=0:1:100000",
            "--csv",
            "/nonexistent/never-written.csv",
        ],
        &["--grid", "points", "at most"],
    );
    refused(
        &[
            "analyze",
            "stability-map",
            pd,
            "--kp",
            "0:1:100000",
            "--kd",
            "0:1:100000",
        ],
        &["cells", "at most"],
    );
}

/// Error text: one line, the file position for TOML syntax, the problem in words, long
/// values cut.
#[test]
fn scenario_errors_are_one_line_with_the_position_in_words() {
    let d = TempDir::new("errtext");
    let bad = d.path("bad.toml");
    std::fs::write(&bad, "# a comment\n[sim\ntick_s = 1e-5\n").unwrap();
    refused(&["simulate", &bad], &["bad.toml:2:", "TOML"]);
    let kind = d.path("kind.toml");
    std::fs::write(&kind, "[model]\nkind = \"rigidd\"\n").unwrap();
    refused(
        &["simulate", &kind],
        &["model.kind", "unknown value", "rigidd"],
    );
    let ty = d.path("type.toml");
    std::fs::write(&ty, "[sim]\ntick_s = \"fast\"\n").unwrap();
    refused(&["simulate", &ty], &["sim.tick_s", "expected a number"]);
    let long = format!("sim.seed={}", "x".repeat(5000));
    refused(&["simulate", "--set", &long], &["sim.seed"]);
    refused(
        &["simulate", "--set", "sim.seed=-1"],
        &["sim.seed", "whole number"],
    );
}

/// A short coupled run recorded to `name` in `dir` (in-process: quick), 0.3 s = 3 chunks+.
fn record(dir: &TempDir, name: &str) -> String {
    record_with(dir, name, &[])
}

/// The same with more `emslev run` arguments.
fn record_with(dir: &TempDir, name: &str, extra: &[&str]) -> String {
    let out = dir.path(name);
    let sc = scenario("ch8-coupled.toml");
    let mut args = vec![
        "run",
        &sc,
        "--transport",
        "inproc",
        "--set",
        "sim.duration_s=0.3",
        "--out",
        &out,
    ];
    args.extend_from_slice(extra);
    let o = emslev(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// The byte ranges of the records of every chunk of an MCAP file, read with an independent
/// parser of the format (magic, then opcode u8 + length u64 LE + body; chunk opcode 0x06:
/// start u64, end u64, uncompressed size u64, CRC u32, compression string, records length
/// u64, records).
fn chunk_records(bytes: &[u8]) -> Vec<std::ops::Range<usize>> {
    let u64_at = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().unwrap()) as usize;
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().unwrap()) as usize;
    let mut i = 8;
    let mut out = Vec::new();
    while i + 9 <= bytes.len() {
        let (op, len) = (bytes[i], u64_at(i + 1));
        let body = i + 9;
        if op == 0x06 {
            let comp_len = u32_at(body + 28);
            let rec_len_at = body + 32 + comp_len;
            let start = rec_len_at + 8;
            out.push(start..start + u64_at(rec_len_at));
        }
        if op == 0x02 {
            break; // footer
        }
        i = body + len;
    }
    out
}

/// A flipped bit inside a chunk is reported with its time and channels, never passed on;
/// `replay recover` keeps the intact chunks around it and the scenario attachment.
#[test]
fn a_corrupt_chunk_is_reported_and_recover_keeps_the_rest() {
    // A run's record (lz4: the frame's checksum usually finds the flip) and an uncompressed
    // one (only emslev's own CRC check can).
    for (compression, reason) in [("lz4", "lz4"), ("none", "CRC")] {
        corrupt_chunk_case(compression, reason);
    }
}

fn corrupt_chunk_case(compression: &str, reason: &str) {
    let d = TempDir::new(&format!("corrupt-{compression}"));
    let good = record_with(&d, "good.mcap", &["--compression", compression]);
    let v = emslev_json(&["replay", "summary", &good]);
    let total = v["messages"].as_u64().unwrap();
    assert!(v["corrupt"].as_array().unwrap().is_empty(), "{v}");
    let mut bytes = std::fs::read(&good).unwrap();
    let chunks = chunk_records(&bytes);
    assert!(chunks.len() >= 3, "{} chunks", chunks.len());
    let c = chunks[1].clone();
    bytes[c.start + c.len() / 2] ^= 0x10;
    let bad = d.path("bad.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    // summary: exit 1, the corrupt chunk named with its time span and channels.
    let o = emslev(&["replay", "summary", &bad]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(
        text.contains("CORRUPT") && text.contains("chunk t = "),
        "{text}"
    );
    assert!(text.contains("/plant/state"), "{text}");
    // Verbs that would pass samples on refuse it.
    for verb in [
        vec!["replay", "export", bad.as_str(), "--csv", "/dev/null"],
        vec!["replay", "drive", bad.as_str(), "--node", "controller"],
    ] {
        let o = emslev(&verb);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{verb:?}: {err}");
        assert!(err.contains("corrupt record"), "{verb:?}: {err}");
    }
    // recover: every other chunk kept, the attachment kept, the skip recorded.
    let fixed = d.path("fixed.mcap");
    let o = emslev(&["replay", "recover", &bad, &fixed]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("skipped a corrupt part"));
    let w = emslev_json(&["replay", "summary", &fixed]);
    let kept = w["messages"].as_u64().unwrap();
    assert!(kept < total && kept > total / 2, "{kept} of {total}");
    assert_eq!(w["complete"], false);
    let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&fixed)).unwrap();
    assert!(rec.attachments.iter().any(|a| a.0 == "scenario.toml"));
    let skipped = &rec.metadata["result"]["skipped"];
    assert!(
        skipped.contains(reason) || skipped.contains("CRC"),
        "{compression}: {skipped}"
    );
}

/// An MCAP writer at `path` (channels declared by the caller).
fn sink_at(path: &str) -> emslev_cosim::log::McapSink<std::io::BufWriter<std::fs::File>> {
    emslev_cosim::log::McapSink::create(
        std::path::Path::new(path),
        emslev_cosim::codec::Encoding::Cdr,
        1000,
    )
    .unwrap()
}

/// An empty file, random bytes and an MCAP file of another tool: exit 2 with what it is.
#[test]
fn files_that_are_not_emslev_records_are_named() {
    let d = TempDir::new("notrec");
    let empty = d.path("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let random = d.path("random.mcap");
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    let bytes: Vec<u8> = (0..100_000)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect();
    std::fs::write(&random, bytes).unwrap();
    let other = d.path("other.mcap");
    {
        let mut sink = sink_at(&other);
        let c = emslev_cosim::log::ChannelData {
            encoding: "json".into(),
            schema: "acme/Temperature".into(),
            schema_encoding: "jsonschema".into(),
            schema_data: b"{}".to_vec(),
            ..Default::default()
        };
        let id = sink.add_raw_channel("/acme/temp", &c).unwrap();
        for k in 0..10 {
            sink.write_raw(id, k, b"{\"t\": 21.5}").unwrap();
        }
        sink.finish().unwrap();
    }
    for (f, what) in [
        (&empty, "not an MCAP file"),
        (&random, "not an MCAP file"),
        (&other, "not an emslev record"),
    ] {
        for verb in ["summary", "export"] {
            let mut a = vec!["replay", verb, f.as_str()];
            if verb == "export" {
                a.extend(["--csv", "/dev/null"]);
            }
            refused(&a, &[what]);
        }
        refused(&["plot", f.as_str(), "--out", &d.path("p.png")], &[what]);
    }
    refused(
        &["replay", "summary", "/dev/null"],
        &["/dev/null", "character device, not a regular file"],
    );
}

/// `--out` is checked before any node starts: exit 2 naming the problem, nothing started.
#[test]
fn out_is_checked_before_anything_starts() {
    let d = TempDir::new("outchk");
    let sc_copy = d.path("s.toml");
    std::fs::copy(scenario("ch6-pd.toml"), &sc_copy).unwrap();
    let id = format!("oc{}", std::process::id());
    for (out, what) in [
        (
            "/dev/full".to_string(),
            "a record is written to a regular file",
        ),
        (d.path(""), "directory"),
        (d.path("no/such/dir/r.mcap"), "no/such/dir"),
        (sc_copy.clone(), "is an input of this command"),
    ] {
        refused(
            &["run", &sc_copy, "--run-id", &id, "--out", &out],
            &["--out", what],
        );
        assert!(leftovers(&id).is_empty(), "{:?}", leftovers(&id));
    }
    assert_eq!(
        std::fs::read_to_string(&sc_copy).unwrap(),
        std::fs::read_to_string(scenario("ch6-pd.toml")).unwrap(),
        "the scenario file is untouched"
    );
}

/// A tmpfs of a few MB mounted for the test (root, as on this machine and CI), unmounted on
/// drop.
struct SmallDisk(std::path::PathBuf);

impl SmallDisk {
    fn mount(tag: &str, size: &str) -> Option<Self> {
        let p = std::env::temp_dir().join(format!("emslev-disk-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&p).ok()?;
        let ok = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&p)
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            let _ = std::fs::remove_dir(&p);
            return None;
        }
        Some(Self(p))
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
        let _ = std::fs::remove_dir(&self.0);
    }
}

/// A full disk mid-run: the run fails naming ENOSPC and the recorder, and the record reads to
/// its last complete chunk.
#[test]
fn a_full_disk_is_named_and_the_record_reads_to_its_last_chunk() {
    let Some(disk) = SmallDisk::mount("full", "12m") else {
        assert!(
            !std::process::Command::new("id")
                .arg("-u")
                .output()
                .is_ok_and(|o| o.stdout.starts_with(b"0")),
            "root could not mount a tmpfs"
        );
        eprintln!("skipped: mounting a tmpfs needs root");
        return;
    };
    let out = disk.0.join("r.mcap");
    let out = out.to_str().unwrap();
    let id = format!("nospc{}", std::process::id());
    let sc = scenario("ch8-coupled.toml");
    let o = emslev(&[
        "run",
        &sc,
        "--run-id",
        &id,
        "--set",
        "sim.duration_s=5",
        "--out",
        out,
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let last = err.lines().last().unwrap_or("");
    assert!(
        last.contains("recorder failed") && last.contains("ENOSPC"),
        "{last}"
    );
    assert!(leftovers(&id).is_empty(), "{:?}", leftovers(&id));
    let v = emslev_json(&["replay", "summary", out]);
    assert_eq!(v["recovered"], true, "{v}");
    let n = v["channels"]["/plant/state"].as_u64().unwrap();
    assert!(n >= 10_000, "at least one 0.1 s chunk: {n}");
    assert!(v["corrupt"].as_array().unwrap().is_empty(), "{v}");
    assert!(part_of(out).is_none(), "no part file left");
}

/// SIGKILL of `emslev run` itself: its nodes notice within seconds, stop in order (the
/// recorder finishes and names the record), and remove every file of the run.
#[test]
fn a_killed_launcher_leaves_no_orphans_and_nothing_behind() {
    let id = format!("kl{}", std::process::id());
    let mut l = LongRun::start(
        "klaunch",
        "ch8-coupled.toml",
        "plant-node",
        &["--run-id", &id],
    );
    let pids: Vec<i32> = ["recorder", "track-node", "controller-node", "plant-node"]
        .iter()
        .map(|b| l.run.pid_of(b))
        .collect();
    signal(l.run.child.id() as i32, "KILL");
    let _ = l.run.child.wait();
    let t0 = std::time::Instant::now();
    let alive = |p: &i32| {
        std::path::Path::new(&format!("/proc/{p}")).exists() && {
            // A zombie is gone for our purpose (reaped by init soon).
            std::fs::read_to_string(format!("/proc/{p}/stat"))
                .map(|s| !s.contains(") Z "))
                .unwrap_or(false)
        }
    };
    while pids.iter().any(alive) && t0.elapsed().as_secs_f64() < 10.0 {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let still: Vec<&i32> = pids.iter().filter(|p| alive(p)).collect();
    assert!(
        still.is_empty(),
        "orphans after {:?}: {still:?}",
        t0.elapsed()
    );
    assert!(t0.elapsed().as_secs_f64() < 5.0, "took {:?}", t0.elapsed());
    // Give the last node a moment to finish its clean-up after its exit began.
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert!(leftovers(&id).is_empty(), "{:?}", leftovers(&id));
    assert!(
        !std::path::Path::new(&format!("/dev/shm/emslev_{id}.lock")).exists(),
        "run lock left"
    );
    let tmp = private_dirs(&id);
    assert!(tmp.is_empty(), "private dirs left: {tmp:?}");
    let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&l.mcap)).unwrap();
    assert!(rec.counts()["/plant/state"] > 1000);
    assert_eq!(rec.metadata["result"]["complete"], "false");
    assert!(part_of(&l.mcap).is_none());
    // The next run with the same id starts clean.
    let sc = scenario("ch6-pd.toml");
    let out = l.mcap.replace(".mcap", "-next.mcap");
    let o = short_run(&sc, &id, "0.05", &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// `emslev plot` on a record that lacks a channel (as a failed run leaves it) draws what is
/// there and says what is missing, in bounded time (it used to spin for ever).
#[test]
fn plot_draws_what_is_there_and_names_what_is_missing() {
    let d = TempDir::new("plotmiss");
    let good = record(&d, "good.mcap");
    let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&good)).unwrap();
    let cut = d.path("nosensor.mcap");
    {
        let mut sink = sink_at(&cut);
        for (name, m) in &rec.metadata {
            sink.metadata(name, m.clone()).unwrap();
        }
        for (topic, c) in rec.channels.iter().filter(|(t, _)| *t != "/plant/sensor") {
            let id = sink.add_raw_channel(topic, c).unwrap();
            for (t, data) in &c.messages {
                sink.write_raw(id, *t, data).unwrap();
            }
        }
        sink.finish().unwrap();
    }
    let png = d.path("p.png");
    let mut child = std::process::Command::new(bin("emslev"))
        .args(["plot", &cut, "--out", &png])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if t0.elapsed().as_secs() > 60 {
            let _ = child.kill();
            panic!("plot did not finish within 60 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let mut err = String::new();
    use std::io::Read;
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(status.success(), "{err}");
    assert!(err.contains("/plant/sensor"), "{err}");
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
}

/// The kill matrix (issue 8): SIGKILL and SIGSTOP of each node, and SIGKILL of the launcher,
/// at seeded random moments of a coupled run, twice each (the moments differ: 20 runs, about
/// 90 s; it was 5 times each, 230 s, which CI could not afford twice). Every run stops in time naming
/// the node, its record reads to its last chunk, nothing of it is left in /dev/shm,
/// iceoryx2's directory or the temporary directory, and the next run with the same id starts clean.
#[test]
fn kill_matrix() {
    let mut seed: u64 = 0x5eed_2026_1214;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let nodes = ["recorder", "plant-node", "controller-node", "track-node"];
    let mut cases: Vec<(&str, &str)> = Vec::new();
    for n in nodes {
        for sig in ["KILL", "STOP"] {
            cases.extend(std::iter::repeat_n((n, sig), 2));
        }
    }
    cases.extend(std::iter::repeat_n(("emslev", "KILL"), 2));
    cases.extend(std::iter::repeat_n(("emslev", "STOP"), 2));
    let sc = scenario("ch8-coupled.toml");
    for (i, (node, sig)) in cases.into_iter().enumerate() {
        let d = TempDir::new(&format!("km{i}"));
        let out = d.path("r.mcap");
        let id = format!("km{}_{i}", std::process::id());
        let mut run = RunningRun::start(&[
            &sc,
            "--run-id",
            &id,
            "--set",
            "sim.duration_s=200",
            "--hang-timeout-s",
            "1",
            "--out",
            &out,
        ]);
        let pids: Vec<i32> = nodes.iter().map(|b| run.pid_of(b)).collect();
        // A random moment past the first 0.1 s chunk (~1.3 MB compressed): 1.5 .. 4 MB into
        // the record (some 12 000 .. 30 000 ticks).
        let at = 1_500_000 + next() % 2_500_000;
        wait_for_record(&out, at, 60.0);
        let target = if node == "emslev" {
            run.child.id() as i32
        } else {
            pids[nodes.iter().position(|n| *n == node).unwrap()]
        };
        signal(target, sig);
        let mut killed_recorder_tick: Option<u64> = None;
        let t0 = std::time::Instant::now();
        let what = format!("case {i}: {sig} of {node} at {at} bytes");
        if node == "emslev" {
            if sig == "KILL" {
                let _ = run.child.wait();
            }
            let alive = |p: &i32| {
                std::fs::read_to_string(format!("/proc/{p}/stat"))
                    .is_ok_and(|s| !s.contains(") Z "))
            };
            while pids.iter().any(alive) && t0.elapsed().as_secs_f64() < 10.0 {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            assert!(
                !pids.iter().any(alive),
                "{what}: orphans after {:?}",
                t0.elapsed()
            );
            assert!(
                t0.elapsed().as_secs_f64() < 5.0,
                "{what}: {:?}",
                t0.elapsed()
            );
            if sig == "STOP" {
                // The nodes stopped the run themselves (nothing supervised it); continued,
                // the launcher reports why and removes what is left.
                signal(target, "CONT");
                let (code, _out, err) = run.finish(30.0);
                assert_eq!(code, Some(1), "{what}: {err}");
                let last = err.lines().last().unwrap_or("");
                assert!(
                    last.contains("launcher") && last.contains("SIGSTOP"),
                    "{what}: {last}"
                );
            }
            std::thread::sleep(std::time::Duration::from_millis(500));
        } else {
            let (code, _out, err) = run.finish(30.0);
            let took = t0.elapsed().as_secs_f64();
            // SIGKILL: noticed at the next supervision round; SIGSTOP: the 1 s hang timeout,
            // then SIGTERM, which a stopped process only gets as SIGKILL after 5 s.
            let limit = if sig == "KILL" { 5.0 } else { 1.0 + 5.0 + 4.0 };
            assert!(took < limit, "{what}: stopped after {took:.1} s\n{err}");
            assert_eq!(code, Some(1), "{what}: {err}");
            let last = err.lines().last().unwrap_or("");
            let named = if sig == "KILL" {
                format!("{node} failed (signal 9 (SIGKILL))")
            } else {
                format!("{node} hung")
            };
            assert!(last.contains(&named), "{what}: {last}");
            if node == "recorder" && sig == "KILL" {
                killed_recorder_tick = last
                    .split("near tick ")
                    .nth(1)
                    .and_then(|r| r.split_whitespace().next())
                    .and_then(|t| t.parse::<u64>().ok());
                assert!(killed_recorder_tick.is_some(), "{what}: {last}");
            }
        }
        let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&out))
            .unwrap_or_else(|e| panic!("{what}: {e}"));
        // A killed recorder loses at most what README says: its chunk in progress (0.1 s =
        // 10 000 ticks) and what the nodes ran ahead of it (the credit window, 4096 ticks, and
        // one progress interval, 512).
        if let Some(at) = killed_recorder_tick {
            let kept = rec.counts()["/plant/state"] as u64;
            assert!(
                at.saturating_sub(kept) <= 10_000 + 4096 + 512,
                "{what}: the nodes reached tick {at}, the record holds {kept} ticks"
            );
        }
        // A killed recorder loses at most its chunk in progress (0.1 s = 10 000 ticks).
        assert!(
            rec.counts()["/plant/state"] >= 10_000,
            "{what}: {:?}",
            rec.counts()
        );
        assert!(part_of(&out).is_none(), "{what}: part file left");
        assert!(leftovers(&id).is_empty(), "{what}: {:?}", leftovers(&id));
        let tmp = private_dirs(&id);
        assert!(tmp.is_empty(), "{what}: private dirs left: {tmp:?}");
        // The next run with the same id starts clean.
        let again = d.path("again.mcap");
        let o = short_run(&sc, &id, "0.02", &again);
        assert!(
            o.status.success(),
            "{what}: next run: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(leftovers(&id).is_empty(), "{what}: {:?}", leftovers(&id));
    }
}

/// Starts a node binary by hand (as a user would, without `emslev run`).
fn by_hand(binary: &str, args: &[&str]) -> std::process::Child {
    std::process::Command::new(bin(binary))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for a hand-started node: its exit code and stderr, within `secs`.
fn ended(mut c: std::process::Child, secs: f64) -> (Option<i32>, String) {
    let t0 = std::time::Instant::now();
    loop {
        if let Some(st) = c.try_wait().unwrap() {
            let mut err = String::new();
            use std::io::Read;
            let _ = c.stderr.take().unwrap().read_to_string(&mut err);
            return (st.code(), err);
        }
        if t0.elapsed().as_secs_f64() > secs {
            let _ = c.kill();
            panic!("node did not end within {secs} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Nodes started by hand with different scenarios (another `sim.tick_s`, another gain on the
/// controller) all stop before tick 0, each naming the key, both values and the other node —
/// they used to run on and leave a record ending at two times. The same nodes with the same
/// scenario run to the end, and the last one out leaves nothing behind.
#[test]
fn nodes_started_with_different_scenarios_all_stop_naming_the_difference() {
    let sc = scenario("ch8-coupled.toml");
    let d = TempDir::new("handshake");
    for (key, value, shown) in [
        ("sim.tick_s", "2e-5", "sim.tick_s = 1e-5 here, 2e-5 there"),
        ("track.damping_ratio", "0.5", "track.damping_ratio"),
    ] {
        let id = format!("hs{}_{}", std::process::id(), key.len());
        let out = d.path(&format!("{id}.mcap"));
        let common = ["--scenario", sc.as_str(), "--run-id", id.as_str()];
        let set = format!("{key}={value}");
        let odd: Vec<&str> = common.iter().copied().chain(["--set", &set]).collect();
        let nodes = vec![
            ("plant", by_hand("plant-node", &common)),
            ("track", by_hand("track-node", &common)),
            ("controller", by_hand("controller-node", &odd)),
            (
                "recorder",
                by_hand(
                    "recorder",
                    &common
                        .iter()
                        .copied()
                        .chain(["--out", out.as_str()])
                        .collect::<Vec<_>>(),
                ),
            ),
        ];
        for (name, c) in nodes {
            let (code, err) = ended(c, 15.0);
            assert_eq!(code, Some(1), "{key}: {name}: {err}");
            assert!(
                err.contains("runs another scenario"),
                "{key}: {name}: {err}"
            );
            assert!(err.contains(key), "{key}: {name}: {err}");
            if name == "controller" {
                assert!(
                    ["the plant node", "the track node", "the recorder node"]
                        .iter()
                        .any(|p| err.contains(p)),
                    "{name}: {err}"
                );
            } else {
                assert!(err.contains("the controller node"), "{name}: {err}");
                if key == "sim.tick_s" {
                    assert!(err.contains(shown), "{name}: {err}");
                }
            }
        }
        assert!(
            !std::path::Path::new(&out).exists(),
            "{key}: a record was left"
        );
        assert!(part_of(&out).is_none(), "{key}: part file left");
        assert!(leftovers(&id).is_empty(), "{key}: {:?}", leftovers(&id));
    }
    // The same scenario everywhere: the run goes through, and nothing is left.
    let id = format!("hs{}_ok", std::process::id());
    let out = d.path("ok.mcap");
    let common = [
        "--scenario",
        sc.as_str(),
        "--run-id",
        id.as_str(),
        "--set",
        "sim.duration_s=0.05",
    ];
    let mut rec_args = common.to_vec();
    rec_args.extend(["--out", out.as_str()]);
    let nodes = vec![
        by_hand("plant-node", &common),
        by_hand("track-node", &common),
        by_hand("controller-node", &common),
        by_hand("recorder", &rec_args),
    ];
    for c in nodes {
        let (code, err) = ended(c, 30.0);
        assert_eq!(code, Some(0), "{err}");
    }
    let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&out)).unwrap();
    assert_eq!(rec.counts()["/plant/state"], 5001);
    std::thread::sleep(std::time::Duration::from_millis(200));
    assert!(leftovers(&id).is_empty(), "{:?}", leftovers(&id));
}

/// The user `nobody`, for the tests that need a second Unix user (they run as root here and in
/// CI; as another user they cannot switch and say so).
fn second_user() -> Option<(u32, u32)> {
    if nix::unistd::geteuid().as_raw() != 0 {
        eprintln!("not root: cannot run as a second user; test not run");
        return None;
    }
    let u = nix::unistd::User::from_name("nobody").ok().flatten()?;
    Some((u.uid.as_raw(), u.gid.as_raw()))
}

/// A second Unix user runs emslev on a machine where root ran it before (iceoryx2's default
/// `/tmp/iceoryx2` is root's, mode 0750: "create node … InternalError"), nothing of a live run
/// in `/dev/shm` is writable by others (iceoryx2 made `…global_mgmt` 0666), and files another
/// user left for a run id or for iceoryx2's directory make the run stop before it starts
/// (exit 2, named) instead of being used.
#[test]
fn a_second_user_runs_after_root_and_files_of_others_are_refused() {
    let Some((uid, gid)) = second_user() else {
        return;
    };
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let d = TempDir::new("user2");
    std::fs::set_permissions(d.path(""), std::fs::Permissions::from_mode(0o777)).unwrap();
    // The second user gets its own copies of the binaries and the scenario, in a directory the
    // test makes for it: the checkout may be private (cloned into a 0700 directory), and a test
    // must not depend on where it lives or on its permissions.
    let kit = TempDir::new("user2-kit");
    std::fs::set_permissions(kit.path(""), std::fs::Permissions::from_mode(0o755)).unwrap();
    for b in [
        "emslev",
        "plant-node",
        "controller-node",
        "track-node",
        "recorder",
    ] {
        std::fs::copy(bin(b), kit.path(b)).unwrap();
        std::fs::set_permissions(kit.path(b), std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let sc = kit.path("ch6-pd.toml");
    std::fs::copy(scenario("ch6-pd.toml"), &sc).unwrap();
    std::fs::set_permissions(&sc, std::fs::Permissions::from_mode(0o644)).unwrap();
    // Root first: a live run, and nothing of it writable by others.
    let id = format!("u2r{}", std::process::id());
    let l = LongRun::start(
        "u2root",
        "ch8-coupled.toml",
        "plant-node",
        &["--run-id", &id],
    );
    let ours: Vec<(String, u32)> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(&format!("emslev_{id}."))
        })
        .map(|e| {
            (
                e.file_name().to_string_lossy().to_string(),
                e.metadata().unwrap().mode() & 0o7777,
            )
        })
        .collect();
    assert!(ours.len() > 10, "{ours:?}");
    for (name, mode) in &ours {
        assert_eq!(mode & 0o022, 0, "{name} is writable by others: {mode:o}");
    }
    signal(l.run.child.id() as i32, "INT");
    let _ = l.run.finish(30.0);
    // setpriv drops root's supplementary groups too (group root may read /tmp/iceoryx2).
    let as_user = |args: &[&str]| {
        std::process::Command::new("setpriv")
            .args([
                &format!("--reuid={uid}"),
                &format!("--regid={gid}"),
                "--clear-groups",
                "--",
            ])
            .arg(kit.path("emslev"))
            .args(args)
            .env("HOME", "/tmp")
            .current_dir(d.path(""))
            .output()
            .unwrap()
    };
    let user_dir = std::path::PathBuf::from(format!("/tmp/iceoryx2-emslev-{uid}"));
    let _ = std::fs::remove_dir_all(&user_dir);
    let _ = std::fs::remove_file(&user_dir);
    // A symlink where the user's iceoryx2 directory goes (made by someone else): refused.
    std::os::unix::fs::symlink(d.path(""), &user_dir).unwrap();
    let uid_s = format!("u2u{}", std::process::id());
    let out = d.path("user.mcap");
    let run = [
        "run",
        sc.as_str(),
        "--run-id",
        uid_s.as_str(),
        "--set",
        "sim.duration_s=0.2",
        "--out",
        out.as_str(),
    ];
    let o = as_user(&run);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("is a symbolic link"), "{err}");
    std::fs::remove_file(&user_dir).unwrap();
    // The user's own run, after root's.
    let o = as_user(&run);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "second user: {err}");
    let m = std::fs::metadata(&out).unwrap();
    assert_eq!(m.uid(), uid);
    let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&out)).unwrap();
    assert_eq!(rec.counts()["/plant/state"], 20_001);
    let left: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(&format!("emslev_{uid_s}."))
        })
        .collect();
    assert!(left.is_empty(), "{left:?}");
    // A file of another user under a run id: root's run with that id is refused, not used.
    let planted = format!("/dev/shm/emslev_{id}.planted");
    std::fs::write(&planted, b"").unwrap();
    std::os::unix::fs::chown(&planted, Some(uid), Some(gid)).unwrap();
    let o = short_run(&sc, &id, "0.05", &d.path("root2.mcap"));
    let err = String::from_utf8_lossy(&o.stderr);
    let _ = std::fs::remove_file(&planted);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&planted) && err.contains(&format!("uid {uid}")),
        "{err}"
    );
    assert!(!std::path::Path::new(&d.path("root2.mcap")).exists());
    let _ = std::fs::remove_dir_all(&user_dir);
    assert!(leftovers(&id).is_empty(), "{:?}", leftovers(&id));
}

/// `--external controller` with no controller ever started: the run fails naming what is
/// missing ("no controller attached"), not "plant-node hung", and leaves nothing behind.
#[test]
fn a_missing_external_controller_is_named() {
    let id = format!("ext{}", std::process::id());
    let d = TempDir::new("external");
    let sc = scenario("ch6-pd.toml");
    let out = d.path("ext.mcap");
    let o = emslev(&[
        "run",
        &sc,
        "--external",
        "controller",
        "--run-id",
        &id,
        "--hang-timeout-s",
        "1",
        "--out",
        &out,
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let last = err.lines().last().unwrap_or("");
    assert!(
        last.contains("no controller attached") && last.contains(&sc) && !last.contains("hung"),
        "{last}"
    );
    std::thread::sleep(std::time::Duration::from_millis(200));
    assert!(leftovers(&id).is_empty(), "{:?}", leftovers(&id));
}

/// emslev's records always carry their CRCs: a chunk whose CRC was zeroed (and whose bytes were
/// then changed) and a file changed outside its chunks (the data section's CRC) are corrupt,
/// not "CRC not computed".
#[test]
fn a_zeroed_chunk_crc_and_a_changed_data_section_are_corrupt() {
    let d = TempDir::new("crc0");
    let good = record_with(&d, "good.mcap", &["--compression", "none"]);
    let bytes = std::fs::read(&good).unwrap();
    let chunks = chunk_records(&bytes);
    // The chunk's CRC sits 33 bytes into its record (opcode, length, start, end, size).
    let mut i = 8;
    let mut chunk_at = Vec::new();
    while i + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[i + 1..i + 9].try_into().unwrap()) as usize;
        if bytes[i] == 0x06 {
            chunk_at.push(i);
        }
        if bytes[i] == 0x02 {
            break;
        }
        i += 9 + len;
    }
    let mut zeroed = bytes.clone();
    zeroed[chunk_at[1] + 33..chunk_at[1] + 37].fill(0);
    let c = chunks[1].clone();
    zeroed[c.start + c.len() / 2] ^= 0x10;
    let bad = d.path("crc0.mcap");
    std::fs::write(&bad, &zeroed).unwrap();
    let o = emslev(&["replay", "summary", &bad]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(text.contains("CRC missing (0)"), "{text}");
    let o = emslev(&["replay", "export", &bad, "--csv", &d.path("x.csv")]);
    assert_eq!(o.status.code(), Some(1));
    assert!(!std::path::Path::new(&d.path("x.csv")).exists());
    // A byte of the run's metadata (outside every chunk) changed: only the data section's CRC
    // sees it.
    let key = b"run_id";
    let at = bytes
        .windows(key.len())
        .position(|w| w == key)
        .expect("the run metadata");
    assert!(
        chunks.iter().all(|c| !c.contains(&at)),
        "metadata outside chunks"
    );
    let mut edited = bytes.clone();
    // The value follows its key (u32 length + bytes): change its first character.
    let v = at + key.len() + 4;
    edited[v] = if edited[v] == b'x' { b'y' } else { b'x' };
    let bad2 = d.path("edited.mcap");
    std::fs::write(&bad2, &edited).unwrap();
    let o = emslev(&["replay", "summary", &bad2]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(text.contains("data section's CRC does not match"), "{text}");
}

/// `replay export` of a record cut short writes what it read and says so (exit 1); of a record
/// whose chunks are out of time order (valid CRCs, another writer) it writes nothing (exit 2).
#[test]
fn export_of_a_cut_or_reordered_record_is_said_so() {
    let d = TempDir::new("exportbad");
    let good = record(&d, "good.mcap");
    let bytes = std::fs::read(&good).unwrap();
    let cut = d.path("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let csv = d.path("cut.csv");
    let o = emslev(&["replay", "export", &cut, "--csv", &csv]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("cut short"), "{err}");
    let rows = std::fs::read_to_string(&csv).unwrap().lines().count() - 1;
    assert!(rows > 1000 && rows < 30_001, "{rows}");
    // The second half of the ticks written before the first, every CRC right.
    let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&good)).unwrap();
    let swapped = d.path("swapped.mcap");
    {
        let mut sink = sink_at(&swapped);
        let mut ids = std::collections::BTreeMap::new();
        for (t, c) in &rec.channels {
            ids.insert(t.clone(), sink.add_raw_channel(t, c).unwrap());
        }
        for (n, m) in &rec.metadata {
            sink.metadata(n, m.clone()).unwrap();
        }
        for (n, media, data) in &rec.attachment_data {
            sink.attach(n, media, data).unwrap();
        }
        let mut all: Vec<(u64, u16, &[u8])> = rec
            .channels
            .iter()
            .flat_map(|(t, c)| c.messages.iter().map(|(lt, d)| (*lt, ids[t], d.as_slice())))
            .collect();
        all.sort_by_key(|m| m.0);
        let half = all.len() / 2;
        all.rotate_left(half);
        for (t, id, data) in all {
            sink.write_raw(id, t, data).unwrap();
        }
        sink.finish().unwrap();
    }
    let csv2 = d.path("swapped.csv");
    let o = emslev(&["replay", "export", &swapped, "--csv", &csv2]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("not in time order"), "{err}");
    assert!(!std::path::Path::new(&csv2).exists());
}

/// A guideway record (one channel per magnet) exports every per-tick channel's fields by tick,
/// each value the recorded one.
#[test]
fn a_guideway_record_exports_every_magnet_and_the_watched_span() {
    let d = TempDir::new("gwexport");
    let out = d.path("g.mcap");
    let sc = scenario("guideway-continuous.toml");
    let o = emslev(&[
        "run",
        &sc,
        "--transport",
        "inproc",
        "--set",
        "sim.duration_s=0.05",
        "--out",
        &out,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = d.path("g.csv");
    let o = emslev(&["replay", "export", &out, "--csv", &csv]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "/magnet/1/state.gap_m",
        "/magnet/4/state.current_a",
        "/magnet/2/rail.deflection_m",
        "/vehicle/state.heave_m",
        "/track/watch.deflection_m",
        "/magnet/3/voltage.voltage_v",
    ] {
        assert!(head.contains(&col), "{col} not in {head:?}");
    }
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 5001);
    let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&out)).unwrap();
    let gaps: Vec<emslev_cosim::msg::PlantStateMsg> = rec.decode("/magnet/1/state").unwrap();
    let c = head
        .iter()
        .position(|h| *h == "/magnet/1/state.gap_m")
        .unwrap();
    for k in [0usize, 1234, 5000] {
        assert_eq!(rows[k][0], k.to_string());
        assert_eq!(
            rows[k][c].parse::<f64>().unwrap(),
            gaps[k].gap_m,
            "tick {k}"
        );
    }
}

/// Values that could hang or overflow are refused by key (exit 2) or made to work: a digital
/// controller whose period lets the plant grow past f64 (it hung), waits beyond a service's
/// capacity (waited for ever), hang timeouts that stop a healthy run, a node's NaN timeout.
#[test]
fn values_that_hung_or_overflowed_are_refused_by_key() {
    let sc = scenario("ch6-pd.toml");
    let t0 = std::time::Instant::now();
    refused(
        &["analyze", "sampled", &sc, "--period-ticks", "1000000"],
        &["controller.period_ticks = 1000000", "at most"],
    );
    assert!(t0.elapsed().as_secs() < 10);
    // The study runs (the vehicle is lost at once) instead of hanging in its analysis.
    let o = emslev(&[
        "study",
        "delay",
        &sc,
        "--set",
        "controller.period_ticks=700000",
        "--duration-s",
        "1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(t0.elapsed().as_secs() < 120);
    refused(
        &["run", &sc, "--hang-timeout-s", "1e-9"],
        &["--hang-timeout-s", "from 1 s"],
    );
    refused(
        &["run", &sc, "--hang-timeout-s", "1e300"],
        &["--hang-timeout-s"],
    );
    let d = TempDir::new("bounds");
    let rec = record(&d, "r.mcap");
    refused(
        &["replay", "republish", &rec, "--wait-subscribers", "9"],
        &["--wait-subscribers 9", "at most 8"],
    );
    refused(
        &["replay", "republish", &rec, "--linger-s", "1e300"],
        &["--linger-s"],
    );
    refused(
        &["replay", "republish", &rec, "--speed", "1e-300"],
        &["--speed"],
    );
    let o = std::process::Command::new(bin("plant-node"))
        .args([
            "--scenario",
            &sc,
            "--run-id",
            "nanx",
            "--input-timeout-s",
            "NaN",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--input-timeout-s"));
}

/// `[processes]` may group any number of blocks: ten controllers in one process (their joined
/// name passed iceoryx2's name limit and failed at tick 0).
#[test]
fn a_group_of_ten_controllers_runs() {
    let d = TempDir::new("group10");
    let out = d.path("g.mcap");
    let sc = scenario("guideway-continuous.toml");
    let o = emslev(&[
        "run",
        &sc,
        "--set",
        "vehicle.magnets_m=[-9,-7,-5,-3,-1,1,3,5,7,9]",
        "--set",
        "vehicle.mass_kg=153000",
        "--set",
        "processes.groups=[[\"controller/*\"]]",
        "--set",
        "sim.duration_s=0.02",
        "--out",
        &out,
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&out)).unwrap();
    for j in 1..=10 {
        assert_eq!(rec.counts()[&format!("/magnet/{j}/voltage")], 2001, "{j}");
    }
}

/// The launcher's scratch directory is 0700 whatever the umask (it was 0777 under umask 000,
/// and another user swapped the scenario in it).
#[test]
fn the_scratch_directory_is_private_under_any_umask() {
    use std::os::unix::fs::MetadataExt;
    let d = TempDir::new("umask");
    let out = d.path("u.mcap");
    let id = format!("um{}", std::process::id());
    let sc = scenario("ch6-pd.toml");
    let mut child = std::process::Command::new("sh")
        .arg("-c")
        .arg("umask 000; exec \"$@\"")
        .arg("sh")
        .arg(bin("emslev"))
        .args([
            "run",
            &sc,
            "--run-id",
            &id,
            "--set",
            "sim.duration_s=30",
            "--out",
            &out,
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    let dir = loop {
        if let Some(n) = private_dirs(&id).first() {
            break std::env::temp_dir().join(n);
        }
        assert!(t0.elapsed().as_secs() < 30, "no scratch directory");
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let mode = std::fs::metadata(&dir).unwrap().mode() & 0o7777;
    // Under way (the record past its first chunk) before it is stopped: a run stopped while
    // its nodes start has nothing to record.
    wait_for_record(&out, 100_000, 60.0);
    let inner: Vec<u32> = std::fs::read_dir(&dir)
        .map(|rd| {
            rd.flatten()
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.mode() & 0o777)
                .collect()
        })
        .unwrap_or_default();
    signal(child.id() as i32, "INT");
    let st = child.wait().unwrap();
    assert_eq!(mode, 0o700, "{}", dir.display());
    assert!(inner.iter().all(|m| m & 0o077 == 0), "{inner:?}");
    assert_eq!(st.code(), Some(130));
    // The record is the user's file: 0666 less the umask (000).
    assert_eq!(std::fs::metadata(&out).unwrap().mode() & 0o777, 0o666);
    assert!(leftovers(&id).is_empty(), "{:?}", leftovers(&id));
}

/// Links and FIFOs in /dev/shm (in a private mount namespace with its own tmpfs there, so no
/// other run is disturbed): a link to `/` and a loop of links make no run hang, a FIFO under a
/// run's lock name is refused at once.
#[test]
fn links_and_fifos_in_dev_shm_never_hang_a_run() {
    if !nix::unistd::geteuid().is_root() {
        eprintln!("not root: cannot make a mount namespace; test not run");
        return;
    }
    let d = TempDir::new("shmns");
    let sc = scenario("ch6-pd.toml");
    let id = format!("ns{}", std::process::id());
    let script = format!(
        "set -e; mount -t tmpfs -o mode=1777 tmpfs /dev/shm; \
         ln -s / /dev/shm/emslev_{id}.root; ln -s / /dev/shm/emslev_{id}b.root; \
         ln -s a /dev/shm/b; ln -s b /dev/shm/a; mkdir /dev/shm/dir; ln -s /dev/shm /dev/shm/dir/up; \
         mkfifo /dev/shm/emslev_{id}f.lock; \
         \"$0\" run {sc} --run-id {id} --set sim.duration_s=0.05 --out {out} > /dev/null 2>&1; echo ok=$?; \
         \"$0\" run {sc} --run-id {id}f --set sim.duration_s=0.05 --out {out2} 2>&1 | tail -n1; \
         \"$0\" clean --run-id {id}b 2>&1 | tail -n1; ls /dev/shm",
        out = d.path("a.mcap"),
        out2 = d.path("b.mcap"),
    );
    let mut child = std::process::Command::new("unshare")
        .args(["-m", "sh", "-c", &script])
        .arg(bin("emslev"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(
            t0.elapsed().as_secs() < 60,
            "a run hung on /dev/shm's links"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("ok=0"),
        "{text} {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.contains("FIFO"), "{text}");
    assert!(!std::path::Path::new(&d.path("b.mcap")).exists());
    let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&d.path("a.mcap"))).unwrap();
    assert_eq!(rec.counts()["/plant/state"], 5001);
}

/// `--transport inproc` holds the run id like the processes do: a second run of the id is
/// refused, and it refuses an id in use.
#[test]
fn an_in_process_run_takes_the_run_lock() {
    let id = format!("ipl{}", std::process::id());
    let l = LongRun::start("ipl", "ch6-pd.toml", "plant-node", &["--run-id", &id]);
    let d = TempDir::new("ipl2");
    let sc = scenario("ch6-pd.toml");
    refused(
        &[
            "run",
            &sc,
            "--transport",
            "inproc",
            "--run-id",
            &id,
            "--out",
            &d.path("x.mcap"),
        ],
        &["in use"],
    );
    // Another id writing the live run's record: refused too.
    refused(
        &["run", &sc, "--transport", "inproc", "--out", &l.mcap],
        &["is writing it"],
    );
    signal(l.run.child.id() as i32, "INT");
    let _ = l.run.finish(30.0);
    assert!(leftovers(&id).is_empty());
}

/// Where a file is meant, a device, a FIFO or a directory is refused by name before a byte is
/// read (a scenario or a shard given as `/dev/zero`, `/dev/urandom` or a pipe was read until
/// memory ran out), and a secret must be the user's own file, not a link.
#[test]
fn inputs_that_are_not_files_are_refused_by_name() {
    let d = TempDir::new("notfiles");
    let fifo = d.path("fifo");
    nix::unistd::mkfifo(
        std::path::Path::new(&fifo),
        nix::sys::stat::Mode::from_bits_truncate(0o600),
    )
    .unwrap();
    for p in ["/dev/zero", "/dev/urandom", fifo.as_str(), "/tmp"] {
        refused(&["simulate", p], &["scenario", p, "not a regular file"]);
        refused(
            &[
                "study",
                "merge",
                "--points",
                "1",
                p,
                "--out",
                &d.path("m.csv"),
            ],
            &["shard", p, "not a regular file"],
        );
        refused(&["replay", "summary", p], &[p, "not a regular file"]);
    }
    // An agent's users file: a link, or a file of another user, is refused.
    let users = d.path("users");
    std::fs::write(&users, "alice:s3cret\n").unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&users, std::fs::Permissions::from_mode(0o600)).unwrap();
    let link = d.path("users-link");
    std::os::unix::fs::symlink(&users, &link).unwrap();
    let agent = |f: &str| {
        vec![
            "agent".to_string(),
            "--host".into(),
            "h".into(),
            "--listen".into(),
            "tcp/127.0.0.1:1".into(),
            "--users".into(),
            f.to_string(),
        ]
    };
    let a = agent(&link);
    refused(
        &a.iter().map(String::as_str).collect::<Vec<_>>(),
        &["symbolic link"],
    );
    if nix::unistd::geteuid().is_root() {
        let nobody = nix::unistd::User::from_name("nobody").unwrap().unwrap();
        std::os::unix::fs::chown(&users, Some(nobody.uid.as_raw()), None).unwrap();
        let a = agent(&users);
        refused(
            &a.iter().map(String::as_str).collect::<Vec<_>>(),
            &["belongs to uid"],
        );
    }
}
