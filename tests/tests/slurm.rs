#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures; wall clock only for time-outs
//! Sweeps on a cluster (issue 11): the documented Slurm recipe (examples/slurm) run on a real
//! single-node Slurm that the test starts itself (tests/slurm/cluster.sh: slurm-wlm and munge
//! installed if missing, daemons without systemd, removed after), and `study merge`'s checks.

mod harness;

use harness::{bin, emslev, scenario, TempDir};
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

const GRID: [&str; 4] = [
    "--grid",
    "controller.kp=17000:24000:5",
    "--grid",
    "controller.kd=20000:30000:3",
];

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

/// The unsharded sweep, rows sorted by index (a sweep writes them as they finish).
fn unsharded(dir: &TempDir, extra: &[&str]) -> String {
    let csv = dir.path("all.csv");
    let sc = scenario("ch6-pd.toml");
    let mut a = vec!["study", "sweep", sc.as_str()];
    a.extend_from_slice(&GRID);
    a.extend_from_slice(extra);
    a.extend_from_slice(&["--csv", &csv]);
    let out = emslev(&a);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    sorted(&std::fs::read_to_string(&csv).unwrap())
}

fn sorted(text: &str) -> String {
    let mut lines = text.lines();
    let head = lines.next().unwrap().to_string();
    let mut rows: Vec<&str> = lines.collect();
    rows.sort_by_key(|l| l.split(',').next().unwrap().parse::<usize>().unwrap());
    let mut s = head + "\n";
    for r in rows {
        s += r;
        s += "\n";
    }
    s
}

/// Slurm's ports are fixed (tests/slurm/cluster.sh): the tests of this file take turns.
static ONE_CLUSTER: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The private cluster, stopped and removed on drop (then the next test may start its own).
struct Cluster {
    dir: String,
    conf: String,
    _turn: std::sync::MutexGuard<'static, ()>,
}

impl Cluster {
    /// Polls the queue until every job has left it, then checks that `n` jobs ran, all
    /// COMPLETED.
    fn wait_all_completed(&self, n: usize) {
        let t0 = Instant::now();
        loop {
            let q = self.cmd("squeue").arg("-h").output().unwrap();
            if q.status.success() && q.stdout.is_empty() {
                break;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(180),
                "jobs still queued: {}",
                String::from_utf8_lossy(&q.stdout)
            );
            std::thread::sleep(Duration::from_millis(250));
        }
        let jobs = self
            .cmd("scontrol")
            .args(["-o", "show", "job"])
            .output()
            .unwrap();
        let jobs = String::from_utf8_lossy(&jobs.stdout).to_string();
        let states: Vec<&str> = jobs
            .split_whitespace()
            .filter(|w| w.starts_with("JobState="))
            .collect();
        assert_eq!(states.len(), n, "{jobs}");
        assert!(
            states.iter().all(|s| *s == "JobState=COMPLETED"),
            "{states:?}"
        );
    }

    fn start(dir: &str) -> Self {
        // A test that failed while holding the turn poisons it; the next one still runs.
        let turn = ONE_CLUSTER.lock().unwrap_or_else(|p| p.into_inner());
        let out = Command::new("bash")
            .arg(repo("tests/slurm/cluster.sh"))
            .args(["start", dir])
            .output()
            .unwrap();
        let c = Self {
            dir: dir.to_string(),
            conf: format!("{dir}/slurm.conf"),
            _turn: turn,
        };
        assert!(
            out.status.success(),
            "slurm did not start (needs root): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        c
    }

    fn cmd(&self, prog: &str) -> Command {
        let mut c = Command::new(prog);
        c.env("SLURM_CONF", &self.conf);
        c
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(repo("tests/slurm/cluster.sh"))
            .args(["stop", &self.dir])
            .status();
    }
}

#[test]
fn slurm_job_array_recipe_merges_to_the_unsharded_sweep() {
    let dir = TempDir::new("slurm");
    let extra = ["--set", "sim.duration_s=2"];
    let want = unsharded(&dir, &extra);
    let cluster = Cluster::start(&format!("/tmp/emslev-slurm-{}", std::process::id()));
    let out_dir = dir.path("out");
    let mut c = cluster.cmd("bash");
    c.arg(repo("examples/slurm/submit.sh"))
        .args(["4", &out_dir, &scenario("ch6-pd.toml")])
        .args(GRID)
        .args(extra)
        .env("EMSLEV", bin("emslev"));
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "submit: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ids = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(ids.starts_with("array "), "{ids}");
    cluster.wait_all_completed(5);
    for i in 0..4 {
        let shard = std::fs::read_to_string(format!("{out_dir}/shard-{i}.csv")).unwrap();
        // 15 points over 4 shards: 4, 4, 4, 3 rows.
        assert_eq!(
            shard.lines().count() - 1,
            if i < 3 { 4 } else { 3 },
            "shard {i}"
        );
    }
    let merged = std::fs::read_to_string(format!("{out_dir}/sweep.csv")).unwrap();
    assert_eq!(merged, want, "merged sweep differs from the unsharded one");
    drop(cluster);
}

/// `tune --speeds` on the cluster (issue 27, item 4): examples/slurm/submit-tune.sh runs the
/// optimiser's starts as array tasks (`--shard I/N`, a journal each) and the merge replays
/// them all (`--journal-from`): it runs nothing again, and its best point is the unsharded
/// tune's, bit for bit.
#[test]
fn slurm_tune_recipe_merges_to_the_unsharded_tune() {
    let dir = TempDir::new("slurm-tune");
    let args = [
        "--speeds",
        "300",
        "--set",
        "guideway.spans=2",
        "--set",
        "sim.tick_s=1e-4",
        "--param",
        "controller.kp=15000:26000",
        "--param",
        "controller.kd=20000:40000",
        "--max-evals",
        "12",
        "--starts",
        "3",
    ];
    let gw = scenario("guideway-continuous.toml");
    let mut a = vec!["tune", gw.as_str(), "--json"];
    a.extend(args);
    let out = emslev(&a);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let want: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cluster = Cluster::start(&format!("/tmp/emslev-slurm-tune-{}", std::process::id()));
    let out_dir = dir.path("out");
    let mut c = cluster.cmd("bash");
    c.arg(repo("examples/slurm/submit-tune.sh"))
        .args(["3", &out_dir, &gw])
        .args(args)
        .env("EMSLEV", bin("emslev"));
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "submit: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    cluster.wait_all_completed(4);
    let got: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{out_dir}/tune.json")).unwrap())
            .unwrap();
    assert_eq!(got["evaluations"], 0, "the merge ran points again: {got}");
    assert_eq!(got["replayed"], want["evaluations"], "{got}\n{want}");
    assert_eq!(got["best"], want["best"], "{got}\n{want}");
    assert!(std::fs::read_to_string(format!("{out_dir}/tuned.toml"))
        .unwrap()
        .contains("kp"));
    drop(cluster);
}

#[test]
fn merge_refuses_missing_doubled_foreign_and_cut_points() {
    let dir = TempDir::new("merge");
    let sc = scenario("ch6-pd.toml");
    let shard = |i: usize, n: usize, file: &str| {
        let p = dir.path(file);
        let s = format!("{i}/{n}");
        let mut a = vec!["study", "sweep", sc.as_str()];
        a.extend_from_slice(&GRID);
        a.extend_from_slice(&["--set", "sim.duration_s=1", "--csv", &p, "--shard", &s]);
        assert!(emslev(&a).status.success());
        p
    };
    let (a, b, c) = (
        shard(0, 3, "a.csv"),
        shard(1, 3, "b.csv"),
        shard(2, 3, "c.csv"),
    );
    let out = dir.path("m.csv");
    let merge = |files: &[&str], extra: &[&str]| {
        let mut x = vec!["study", "merge", "--out", out.as_str()];
        x.extend_from_slice(extra);
        x.extend_from_slice(files);
        emslev(&x)
    };
    let err = |o: std::process::Output| {
        assert_eq!(o.status.code(), Some(2), "{o:?}");
        assert!(
            !std::path::Path::new(&out).exists(),
            "a failed merge left {out}"
        );
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let ok = merge(&[&a, &b, &c], &GRID);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let merged = std::fs::read_to_string(&out).unwrap();
    assert_eq!(merged.lines().count(), 16);
    std::fs::remove_file(&out).unwrap();
    // A shard missing: its points are named.
    let e = err(merge(&[&a, &b], &GRID));
    assert!(e.contains("5 of 15 points missing: 2, 5, 8, 11, 14"), "{e}");
    // The last point alone missing is seen only with the grid (or --points).
    let e = err(merge(&[&a, &b, &c], &["--points", "16"]));
    assert!(e.contains("1 of 16 points missing: 15"), "{e}");
    let e = err(merge(&[&a, &b, &c], &[]));
    assert!(e.contains("--grid"), "{e}");
    // A point twice (overlapping shards).
    let d = shard(0, 1, "d.csv");
    let e = err(merge(&[&a, &b, &c, &d], &GRID));
    assert!(e.contains("is doubled"), "{e}");
    // A shard of another sweep: the axis values do not match the index.
    let mut other = GRID;
    other[3] = "controller.kd=20000:31000:3";
    let e = err(merge(&[&a, &b, &c], &other));
    assert!(e.contains("a shard of another sweep"), "{e}");
    // A row cut short (a crash mid-write) names file and line.
    let text = std::fs::read_to_string(&c).unwrap();
    let cut = dir.path("cut.csv");
    let last = text.trim_end().rfind('\n').unwrap() + 1;
    let half = last + (text.len() - last) / 2;
    std::fs::write(&cut, &text[..half]).unwrap();
    let e = err(merge(&[&a, &b, &cut], &GRID));
    assert!(e.contains("cut.csv:") && e.contains("cut short"), "{e}");
    // Re-running that shard drops the cut row, runs its point again, and the merge is whole.
    let mut x = vec!["study", "sweep", sc.as_str()];
    x.extend_from_slice(&GRID);
    x.extend_from_slice(&["--set", "sim.duration_s=1", "--csv", &cut, "--shard", "2/3"]);
    let r = emslev(&x);
    assert!(r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("cut short"));
    let ok = merge(&[&a, &b, &cut], &GRID);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), merged);
    std::fs::remove_file(&out).unwrap();
    // Other columns.
    let head = dir.path("head.csv");
    std::fs::write(&head, text.replacen("index,", "idx,", 1)).unwrap();
    let e = err(merge(&[&a, &b, &head], &GRID));
    assert!(e.contains("other columns"), "{e}");
}
