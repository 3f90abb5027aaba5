#![allow(dead_code)] // each test crate uses part of the harness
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

/// A copy in `dir` of a bundled scenario with its `[actuator]` table left out: the same vehicle
/// on an ideal supply, for the checks of physics the supply would only cut short (the bundled
/// thesis-magnet guideways carry a 3 kV chopper, which their gains outrun from 300 km/h).
pub fn ideal_supply(dir: &TempDir, name: &str) -> String {
    let text = std::fs::read_to_string(scenario(name)).expect("bundled scenario");
    let mut out = String::new();
    let (mut skip, mut had) = (false, false);
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with('[') {
            skip = t.starts_with("[actuator]");
            had |= skip;
        }
        if !skip {
            out.push_str(line);
            out.push('\n');
        }
    }
    assert!(had, "{name} has no [actuator] table");
    let p = dir.path(&format!("ideal-supply-{name}"));
    std::fs::write(&p, out).expect("write the twin");
    p
}

/// Runs `emslev` with arguments.
pub fn emslev(args: &[&str]) -> Output {
    Command::new(bin("emslev"))
        .args(args)
        .output()
        .expect("start emslev")
}

/// `emslev run SCENARIO --run-id ID --set sim.duration_s=SECONDS --out OUT`.
pub fn short_run(sc: &str, id: &str, seconds: &str, out: &str) -> Output {
    let duration = format!("sim.duration_s={seconds}");
    emslev(&["run", sc, "--run-id", id, "--set", &duration, "--out", out])
}

/// Runs `emslev CMD --set S …` for every command and every case (the `--set`s, a needle) and
/// asserts each is refused before it starts: exit 2 and one line of stderr naming the needle
/// (the key).
pub fn assert_refused_by_key(commands: &[&[&str]], cases: &[(&[&str], &str)]) {
    for cmd in commands {
        for (sets, needle) in cases {
            let mut a: Vec<&str> = cmd.to_vec();
            for s in *sets {
                a.extend(["--set", s]);
            }
            let o = emslev(&a);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{a:?}: {err}");
            assert!(
                err.contains(needle) && err.lines().count() == 1,
                "{a:?}: {err}"
            );
        }
    }
}

/// Runs `emslev ... --json`, asserts success and parses stdout.
pub fn emslev_json(args: &[&str]) -> serde_json::Value {
    emslev_json_and_stderr(args).0
}

/// Runs `emslev ... --json`, asserts success; stdout parsed, and stderr.
pub fn emslev_json_and_stderr(args: &[&str]) -> (serde_json::Value, String) {
    let mut a = args.to_vec();
    a.push("--json");
    let out = emslev(&a);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "emslev {a:?} failed: {err}");
    let v = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "emslev {a:?}: not JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    });
    (v, err)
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

/// A co-simulation run started in the background, its stderr collected line by line.
pub struct RunningRun {
    /// The `emslev run` process.
    pub child: std::process::Child,
    lines: std::sync::mpsc::Receiver<String>,
    /// Lines seen so far.
    pub seen: Vec<String>,
}

impl RunningRun {
    /// Starts `emslev run` with arguments.
    pub fn start(args: &[&str]) -> Self {
        let mut child = Command::new(bin("emslev"))
            .arg("run")
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("start emslev run");
        let err = child.stderr.take().expect("stderr");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            use std::io::BufRead;
            for l in std::io::BufReader::new(err).lines().map_while(Result::ok) {
                let _ = tx.send(l);
            }
        });
        Self {
            child,
            lines: rx,
            seen: Vec::new(),
        }
    }

    /// Waits (up to `secs`) for a stderr line containing `needle`; returns it.
    pub fn wait_line(&mut self, needle: &str, secs: f64) -> String {
        let deadline = std::time::Duration::from_secs_f64(secs);
        let start = std::time::Instant::now();
        if let Some(l) = self.seen.iter().find(|l| l.contains(needle)) {
            return l.clone();
        }
        while start.elapsed() < deadline {
            if let Ok(l) = self
                .lines
                .recv_timeout(std::time::Duration::from_millis(50))
            {
                self.seen.push(l.clone());
                if l.contains(needle) {
                    return l;
                }
            }
        }
        panic!(
            "no stderr line with `{needle}` within {secs} s; got:\n{}",
            self.seen.join("\n")
        );
    }

    /// Pid of a node from the launcher's "started NAME pid N" line.
    pub fn pid_of(&mut self, bin_name: &str) -> i32 {
        let l = self.wait_line(&format!("started {bin_name} pid "), 20.0);
        l.split("pid ")
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|p| p.parse().ok())
            .expect("pid")
    }

    /// The run id from the launcher's start lines.
    pub fn run_id(&mut self) -> String {
        let l = self.wait_line("(run ", 20.0);
        l.split("(run ")
            .nth(1)
            .map(|r| r.trim_end_matches(')').to_string())
            .expect("run id")
    }

    /// Waits for the exit (up to `secs`), draining stderr; returns (exit code, stdout, stderr).
    pub fn finish(mut self, secs: f64) -> (Option<i32>, String, String) {
        let start = std::time::Instant::now();
        loop {
            while let Ok(l) = self.lines.try_recv() {
                self.seen.push(l);
            }
            if let Some(st) = self.child.try_wait().expect("wait") {
                std::thread::sleep(std::time::Duration::from_millis(100));
                while let Ok(l) = self.lines.try_recv() {
                    self.seen.push(l);
                }
                let mut out = String::new();
                if let Some(mut o) = self.child.stdout.take() {
                    use std::io::Read;
                    let _ = o.read_to_string(&mut out);
                }
                return (st.code(), out, self.seen.join("\n"));
            }
            if start.elapsed().as_secs_f64() > secs {
                let _ = self.child.kill();
                panic!(
                    "emslev run did not end within {secs} s; stderr:\n{}",
                    self.seen.join("\n")
                );
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
}

/// Sends a signal to a process.
pub fn signal(pid: i32, sig: &str) {
    let st = Command::new("kill")
        .args([&format!("-{sig}"), &pid.to_string()])
        .status()
        .expect("kill");
    assert!(st.success(), "kill -{sig} {pid}");
}

/// Files of a run left in /dev/shm or iceoryx2's directory.
pub fn leftovers(run_id: &str) -> Vec<String> {
    let prefix = format!("emslev_{run_id}.");
    let mut v = Vec::new();
    let root = emslev_cosim::transport::iox::root_dir();
    for dir in [PathBuf::from("/dev/shm"), root] {
        let mut stack = vec![dir];
        while let Some(d) = stack.pop() {
            if let Ok(rd) = std::fs::read_dir(&d) {
                for e in rd.flatten() {
                    let p = e.path();
                    if p.is_dir() {
                        stack.push(p);
                    } else if e.file_name().to_string_lossy().starts_with(&prefix) {
                        v.push(p.display().to_string());
                    }
                }
            }
        }
    }
    v
}

/// Waits (up to `secs`) until `path` holds more than `min_bytes` — the recorder has written
/// its first chunk, i.e. the run is well under way whatever the machine's load.
/// A record is written to a private `.NAME.XXXXXX.part` beside it until it is complete.
pub fn wait_for_record(path: &str, min_bytes: u64, secs: f64) {
    let start = std::time::Instant::now();
    while start.elapsed().as_secs_f64() < secs {
        if std::fs::metadata(path).map(|m| m.len()).unwrap_or(0) > min_bytes {
            return;
        }
        if part_of(path)
            .is_some_and(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0) > min_bytes)
        {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    panic!("{path} did not grow past {min_bytes} bytes within {secs} s");
}

/// A 200 s run of a bundled scenario that is well under way (its record has grown past its
/// first chunk): the starting point of the tests that disturb a run.
pub struct LongRun {
    /// The `emslev run` process.
    pub run: RunningRun,
    /// Its run id.
    pub id: String,
    /// Pid of the node named at the start.
    pub pid: i32,
    /// The record being written.
    pub mcap: String,
    _dir: TempDir,
}

impl LongRun {
    /// Starts `emslev run SCENARIO --set sim.duration_s=200 --out … EXTRA` and waits for the
    /// record to grow; `node` is the binary whose pid is wanted.
    pub fn start(tag: &str, scenario_file: &str, node: &str, extra: &[&str]) -> Self {
        let dir = TempDir::new(tag);
        let mcap = dir.path(&format!("{tag}.mcap"));
        let sc = scenario(scenario_file);
        let mut args = vec![sc.as_str(), "--set", "sim.duration_s=200", "--out", &mcap];
        args.extend_from_slice(extra);
        let mut run = RunningRun::start(&args);
        let id = run.run_id();
        let pid = run.pid_of(node);
        // ~130 bytes a tick compressed: 400 kB is some 3 000 ticks under way.
        wait_for_record(&mcap, 400_000, 60.0);
        Self {
            run,
            id,
            pid,
            mcap,
            _dir: dir,
        }
    }
}

/// The part file a record at `path` is being written to, if there is one.
pub fn part_of(path: &str) -> Option<PathBuf> {
    let p = std::path::Path::new(path);
    let name = p.file_name()?.to_string_lossy().into_owned();
    let dir = p.parent()?;
    std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .find(|q| {
            q.file_name().is_some_and(|n| {
                let n = n.to_string_lossy();
                n.starts_with(&format!(".{name}.")) && n.ends_with(".part")
            })
        })
}

/// Bytes written so far of the record at `path` (its part file while the run goes on).
pub fn record_size(path: &str) -> u64 {
    let size = |p: &std::path::Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    size(std::path::Path::new(path)).max(part_of(path).map_or(0, |p| size(&p)))
}

/// The launcher's private directories of a run (`emslev-<id>-XXXXXX`) still in the
/// temporary directory.
pub fn private_dirs(run_id: &str) -> Vec<String> {
    std::fs::read_dir(std::env::temp_dir())
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&format!("emslev-{run_id}-")))
                .collect()
        })
        .unwrap_or_default()
}

/// Every channel's payload bytes of a record, in order (what "identical records" compares).
pub fn payloads(path: &str) -> std::collections::BTreeMap<String, Vec<Vec<u8>>> {
    emslev_cosim::log::Recording::read(std::path::Path::new(path))
        .expect("a readable record")
        .channels
        .into_iter()
        .map(|(k, v)| (k, v.messages.into_iter().map(|m| m.1).collect()))
        .collect()
}

/// `emslev run ARGS --json`: asserts success and that the run left nothing behind; its JSON.
pub fn run_ok(args: &[&str]) -> serde_json::Value {
    let mut a = vec!["run"];
    a.extend_from_slice(args);
    a.push("--json");
    let out = emslev(&a);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "emslev {a:?}: {err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    let id = v["run_id"].as_str().expect("run_id").to_string();
    assert!(
        leftovers(&id).is_empty(),
        "run {id} left {:?}",
        leftovers(&id)
    );
    v
}

/// Frequency [Hz] and damping ratio of the free decay in `w` (sampled every `h` seconds)
/// from `from_s` on, about its mean: the upward zero crossings (interpolated) give the
/// frequency, the log of each period's largest |x| against time the envelope's slope.
pub fn free_decay(w: &[f64], h: f64, from_s: f64) -> (f64, f64) {
    let from = (from_s / h) as usize;
    let seg = &w[from..];
    let mean = seg.iter().sum::<f64>() / seg.len() as f64;
    let x: Vec<f64> = seg.iter().map(|v| v - mean).collect();
    let ups: Vec<f64> = x
        .windows(2)
        .enumerate()
        .filter(|(_, p)| p[0] < 0.0 && p[1] >= 0.0)
        .map(|(i, p)| (i as f64 + p[0] / (p[0] - p[1])) * h)
        .collect();
    assert!(ups.len() > 10, "{} crossings", ups.len());
    let f = (ups.len() - 1) as f64 / (ups[ups.len() - 1] - ups[0]);
    let peaks: Vec<(f64, f64)> = ups
        .windows(2)
        .map(|p| {
            let (a, b) = ((p[0] / h) as usize, (p[1] / h) as usize);
            let m = x[a..b].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            (0.5 * (p[0] + p[1]), m.ln())
        })
        .collect();
    let n = peaks.len() as f64;
    let (st, sl) = peaks.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mt, ml) = (st / n, sl / n);
    let sigma = peaks.iter().map(|p| (p.0 - mt) * (p.1 - ml)).sum::<f64>()
        / peaks.iter().map(|p| (p.0 - mt).powi(2)).sum::<f64>();
    (f, -sigma / (2.0 * std::f64::consts::PI * f))
}

/// The first sample of each tick on `topic` in a tick-engine run of `s`, as the typed message
/// (one per tick up to the run's last).
pub fn engine_series<M: emslev_cosim::msg::Message>(
    s: &emslev_cosim::Scenario,
    topic: &str,
) -> Vec<M> {
    // (This process runs FMU blocks, like every emslev binary.)
    emslev_fmu::register();
    let mut eng = emslev_cosim::models::engine(s, 0).expect("the scenario's engine");
    let c = eng.graph().channel(topic).expect("a channel of the graph");
    let mut out = Vec::new();
    while let Some(v) = eng.tick() {
        out.push(
            v.first(c)
                .and_then(|m| M::from_any(m))
                .expect("a sample each tick"),
        );
        if v.last {
            break;
        }
    }
    out
}

/// Every channel's encoded samples of a tick-engine run of `s`, as a record would hold them
/// (compare with [`payloads`] of a record).
pub fn engine_payloads(
    s: &emslev_cosim::Scenario,
) -> std::collections::BTreeMap<String, Vec<Vec<u8>>> {
    emslev_fmu::register();
    let mut eng = emslev_cosim::models::engine(s, 0).expect("the scenario's engine");
    let topics: Vec<String> = eng
        .graph()
        .channels
        .iter()
        .map(|c| c.topic.clone())
        .collect();
    let mut out: std::collections::BTreeMap<String, Vec<Vec<u8>>> = Default::default();
    while let Some(v) = eng.tick() {
        for (c, topic) in topics.iter().enumerate() {
            for m in v.channel(c) {
                let mut b = Vec::new();
                emslev_cosim::codec::encode_any(emslev_cosim::codec::Encoding::Cdr, m, &mut b);
                out.entry(topic.clone()).or_default().push(b);
            }
        }
    }
    assert!(eng.failure().is_none(), "{:?}", eng.failure());
    out
}

/// `emslev run SC` twice in `dir`, every block its own process and every block a thread
/// (`--transport inproc`): asserts both end without an event and record the same payloads;
/// the records' paths (processes first) and the runs' JSON.
pub fn processes_and_threads(dir: &TempDir, sc: &str) -> Vec<(String, serde_json::Value)> {
    let mut runs = Vec::new();
    for (name, extra) in [
        ("procs.mcap", &[][..]),
        ("threads.mcap", &["--transport", "inproc"][..]),
    ] {
        let out = dir.path(name);
        let mut a = vec![sc, "--out", &out];
        a.extend_from_slice(extra);
        let v = run_ok(&a);
        assert_eq!(
            v["summary"]["events"].as_array().map(Vec::len),
            Some(0),
            "{name}: {v}"
        );
        runs.push((out, v));
    }
    assert!(
        payloads(&runs[1].0) == payloads(&runs[0].0),
        "the threads' record differs from the processes'"
    );
    runs
}
