#![allow(
    clippy::disallowed_macros,
    clippy::unwrap_used,
    clippy::disallowed_methods
)] // tests: panics are failures; wall clock for sampling
//! The soak run of issue 8 (ignored by default; CI runs it with `--ignored`): 10 M ticks of
//! the 4-process coupled run with the recorder, every sample counted, the recorder's and the
//! nodes' resident memory sampled once a second and flat.

mod harness;
use harness::*;

/// Resident set of a process  [kB], from /proc.
fn rss_kb(pid: i32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

#[test]
#[ignore = "10 M ticks, about 2.5 minutes: run with --ignored (CI does)"]
fn soak_10m_ticks_every_sample_counted_memory_flat() {
    let d = TempDir::new("soak");
    let out = d.path("soak.mcap");
    let sc = scenario("ch8-coupled.toml");
    let id = format!("soak{}", std::process::id());
    let ticks: u64 = 10_000_000;
    let mut run = RunningRun::start(&[
        &sc,
        "--run-id",
        &id,
        "--set",
        "sim.duration_s=100",
        "--out",
        &out,
    ]);
    let nodes = ["recorder", "plant-node", "controller-node", "track-node"];
    let pids: Vec<i32> = nodes.iter().map(|b| run.pid_of(b)).collect();
    let mut samples: Vec<Vec<u64>> = vec![Vec::new(); nodes.len()];
    let t0 = std::time::Instant::now();
    while run.child.try_wait().unwrap().is_none() {
        for (i, p) in pids.iter().enumerate() {
            if let Some(kb) = rss_kb(*p) {
                samples[i].push(kb);
            }
        }
        std::thread::sleep(std::time::Duration::from_secs(1));
        assert!(t0.elapsed().as_secs() < 1800, "soak run took over 30 min");
    }
    let took = t0.elapsed().as_secs_f64();
    let (code, _stdout, err) = run.finish(10.0);
    assert_eq!(code, Some(0), "{err}");
    // Every sample of every channel, in order (the reader checks every chunk's CRC).
    let rec = emslev_cosim::log::Recording::read(std::path::Path::new(&out)).unwrap();
    for (topic, n) in rec.counts() {
        if topic != "/events" {
            assert_eq!(n as u64, ticks + 1, "{topic}");
        }
    }
    let s = emslev(&["replay", "summary", &out]);
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stdout));
    // Flat: past the first tenth (start-up, first chunks), the last quarter's peak is within
    // 4 MB and 10 % of the second quarter's peak, for every process.
    for (i, name) in nodes.iter().enumerate() {
        let v = &samples[i];
        assert!(v.len() >= 20, "{name}: only {} samples", v.len());
        let q = v.len() / 4;
        let early = *v[q..2 * q].iter().max().unwrap();
        let late = *v[3 * q..].iter().max().unwrap();
        let peak = *v.iter().max().unwrap();
        eprintln!(
            "{name}: RSS {} kB at 1 s, {early} kB (2nd quarter peak), {late} kB (last quarter peak), {peak} kB peak; {} samples",
            v[0],
            v.len()
        );
        assert!(
            late <= early + 4096 && (late as f64) <= early as f64 * 1.10,
            "{name}: RSS grew from {early} kB to {late} kB"
        );
    }
    eprintln!(
        "soak: {ticks} ticks in {took:.0} s ({:.0} ticks/s), record {} MB",
        ticks as f64 / took,
        std::fs::metadata(&out).unwrap().len() / 1_000_000
    );
    assert!(leftovers(&id).is_empty(), "{:?}", leftovers(&id));
}

/// Largest resident set of the children this test process has waited for  [kB].
fn children_max_rss_kb() -> i64 {
    nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_CHILDREN)
        .unwrap()
        .max_rss()
}

/// A long record (1 M ticks, some 600 MB as messages in memory) is drawn and exported in
/// bounded memory (streamed a chunk at a time, the plot decimated), and a command that holds a
/// record in memory (`replay drive`) refuses one past its budget with one line instead of
/// being killed by the kernel. (Here, not in the e2e binary: RUSAGE_CHILDREN covers every
/// child of the test process, and this binary's only other test is ignored.)
#[test]
fn long_records_are_read_in_bounded_memory() {
    let d = TempDir::new("bounded");
    let mcap = d.path("long.mcap");
    let sc = scenario("ch6-pd.toml");
    let o = short_run(&sc, &format!("bm{}", std::process::id()), "10", &mcap);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let before = children_max_rss_kb();
    let png = d.path("long.png");
    let o = emslev(&["plot", &mcap, "--out", &png]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
    let csv = d.path("long.csv");
    let o = emslev(&["replay", "export", &mcap, "--csv", &csv]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = std::io::BufRead::lines(std::io::BufReader::new(std::fs::File::open(&csv).unwrap()))
        .count();
    assert_eq!(rows, 1_000_002, "header + every tick");
    let after = children_max_rss_kb();
    // The emslev run before may have set the maximum; plot and export must stay below 64 MB.
    assert!(
        after <= before.max(64 * 1024),
        "plot/export peaked at {after} kB (before: {before} kB)"
    );
    let o = std::process::Command::new(bin("emslev"))
        .args(["replay", "drive", &mcap, "--node", "controller"])
        .env("EMSLEV_MEMORY_MB", "64")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("too large to hold in memory") && err.lines().count() == 1,
        "{err}"
    );
    // With the default budget the same record drives, bit for bit.
    let o = emslev(&["replay", "drive", &mcap, "--node", "controller"]);
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("bit for bit"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
}
