#![allow(
    clippy::disallowed_macros,
    clippy::unwrap_used,
    clippy::disallowed_methods
)] // tests: panics are failures; the wall clock only times out a hang
//! Every command that writes a file, against every hostile output; every command with a
//! closed stdout and a closed stderr; Ctrl-C. The commands and their outputs are taken from the
//! CLI definitions themselves (`emslev`'s and the recorder's): an argument typed `OutFile` or
//! `OutDir` is an output, `InFile` an input, and a plain path is refused here — so a command
//! added without the one safe way to read and write fails this test until it has one, and one
//! added without a base invocation below fails it until it has one.
//!
//! Hostile outputs (each checked to be unchanged afterwards, with no part file left): an input
//! of the same command, a directory, a device node made with mknod in the test's directory
//! (text outputs are written to it directly, records refused), a symbolic link planted by
//! another user, a FIFO nobody reads, a full tmpfs (a file already there is kept), a read-only
//! directory. The mknod, tmpfs and other-user cases need root (as CI runs); as another user they
//! are skipped and say so.

mod harness;

use clap::CommandFactory;
use harness::{bin, scenario, TempDir};
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// An argument of a command, classified by its value type.
#[derive(Debug, Clone, PartialEq)]
enum Role {
    Out,
    OutDir,
    In,
    Other,
}

/// (command path, id of the argument, role) for every leaf command of a CLI.
fn leaves(
    cmd: &clap::Command,
    path: &mut Vec<String>,
    out: &mut Vec<(String, Vec<(String, Role)>)>,
) {
    let subs: Vec<&clap::Command> = cmd
        .get_subcommands()
        .filter(|c| c.get_name() != "help")
        .collect();
    if subs.is_empty() {
        let args = cmd
            .get_arguments()
            .filter(|a| !a.is_hide_set())
            .map(|a| {
                let t = a.get_value_parser().type_id();
                let role = if t == std::any::TypeId::of::<emslev_sys::OutFile>() {
                    Role::Out
                } else if t == std::any::TypeId::of::<emslev_sys::OutDir>() {
                    Role::OutDir
                } else if t == std::any::TypeId::of::<emslev_sys::InFile>() {
                    Role::In
                } else {
                    assert!(
                        t != std::any::TypeId::of::<PathBuf>(),
                        "`{} --{}` takes a plain path: type it InFile (an input) or OutFile/OutDir (an output), so it is read or written the one safe way",
                        path.join(" "),
                        a.get_id()
                    );
                    Role::Other
                };
                (a.get_id().to_string(), role)
            })
            .collect();
        out.push((path.join(" "), args));
        return;
    }
    for s in subs {
        path.push(s.get_name().to_string());
        leaves(s, path, out);
        path.pop();
    }
}

fn all_leaves() -> Vec<(String, Vec<(String, Role)>)> {
    let mut v = Vec::new();
    leaves(
        &emslev_launch::Cli::command(),
        &mut vec!["emslev".into()],
        &mut v,
    );
    leaves(
        &recorder::Cli::command(),
        &mut vec!["recorder".into()],
        &mut v,
    );
    v
}

/// How a command is tried: its base invocation with placeholders — `{sc}` (ch6-pd), `{sc8}`
/// (ch8-coupled), `{gw}` (the guideway), `{rec}` (a short run's record), `{shard}` (a sweep's
/// CSV of 2 points), `{users}` (an agent's users file), `{id}` (a fresh run id), and `{out:ID}`
/// for each output argument ID. `server`: it runs until a signal (it is stopped after a second).
/// `waits`: it waits for a run's other processes (only its refusals are tried).
struct Base {
    cmd: &'static str,
    args: &'static str,
    server: bool,
    waits: bool,
}

const fn b(cmd: &'static str, args: &'static str) -> Base {
    Base {
        cmd,
        args,
        server: false,
        waits: false,
    }
}

const BASES: &[Base] = &[
    b("emslev analyze equilibrium", "{sc}"),
    b("emslev analyze eigen", "{sc}"),
    b("emslev analyze stability", "{sc}"),
    b(
        "emslev analyze stability-map",
        "{sc} --kp 0:120000:5 --kd 0:100000:5 --lines 5 --csv {out:csv} --png {out:png}",
    ),
    b("emslev analyze delay-margin", "{sc}"),
    b(
        "emslev study curve",
        "{sc} --set guidance.kp=12000 --set curve.radius_m=5000 --speed 300:300:1 --csv {out:csv}",
    ),
    b(
        "emslev study switch",
        "{sc} --set guidance.kp=16000 --set switch.at_m=20 --set vehicle.speed_m_s=100 --set sim.duration_s=1 --speed 360:360:1 --settle-s 0.05 --csv {out:csv}",
    ),
    b(
        "emslev analyze guidance",
        "{sc} --set guidance.kp=12000 --speed-km-h 300 --radius-m 4000",
    ),
    b("emslev analyze sampled", "{sc} --max-delay-ticks 20"),
    b(
        "emslev analyze delay-spectrum",
        "{sc} --delay-us 0:100:3 --nodes 12 --csv {out:csv} --png {out:png}",
    ),
    b(
        "emslev analyze open-loop",
        "{sc} --gap 0.001:0.04:5 --gap-rate=-1:1:5 --csv {out:csv} --png {out:png}",
    ),
    b("emslev analyze fixed-points", "{sc}"),
    b(
        "emslev analyze locus",
        "{sc} --param controller.kp=15000:26000:5 --csv {out:csv} --png {out:png}",
    ),
    b(
        "emslev analyze cycles",
        "{sc} --param controller.kp=23700:23900:3 --max-points 3 --csv {out:csv} --png {out:png}",
    ),
    b("emslev analyze standing", "{gw}"),
    b("emslev analyze guideway", "{gw}"),
    b(
        "emslev analyze bed",
        "{gw} --set guideway.bed_stiffness_n_m2=1e8 --speed-kmh 100:1000:3 --csv {out:csv}",
    ),
    b(
        "emslev study tracks",
        "{gw} --speed 100:100:1 --set sim.duration_s=0.02 --csv {out:csv} --png {out:png}",
    ),
    b(
        "emslev analyze periodic",
        "{gw} --set guideway.pillar_stiffness_n_m=5e8 --speed-kmh 100:1000:3 --csv {out:csv}",
    ),
    b(
        "emslev analyze irregularity",
        "{gw} --length-m 10 --step-m 1 --csv {out:csv}",
    ),
    b("emslev analyze hopf", "{sc} --set sim.duration_s=0.5"),
    b(
        "emslev simulate",
        "{sc} --set sim.duration_s=0.05 --csv {out:csv}",
    ),
    b(
        "emslev run",
        "{sc} --set sim.duration_s=0.02 --run-id {id} --out {out:out}",
    ),
    b(
        "emslev study delay",
        "{sc} --duration-s 0.05 --set sim.tick_s=1e-4 --png {out:png}",
    ),
    b(
        "emslev study interaction",
        "{sc8} --set sim.duration_s=0.1 --png {out:png}",
    ),
    b(
        "emslev study basin",
        "{sc} --gap 0.01:0.02:2 --gap-rate=-0.1:0.1:2 --set sim.duration_s=0.05 --png {out:png}",
    ),
    b(
        "emslev study moving-load",
        "{gw} --speed-kmh 100:200:2 --step-s 1e-3 --csv {out:csv}",
    ),
    b(
        "emslev study speed",
        "{gw} --speed 300:400:2 --set guideway.spans=2 --set sim.tick_s=1e-4 --csv {out:csv} --png {out:png}",
    ),
    b(
        "emslev study sweep",
        "{sc} --grid controller.kp=17000:24000:2 --set sim.duration_s=0.05 --csv {out:csv}",
    ),
    b("emslev study merge", "--points 2 {shard} --out {out:out}"),
    b(
        "emslev tune",
        "{gw} --set actuator.ideal=true --speeds 300 --set guideway.spans=2 --set sim.tick_s=1e-4 --max-evals 10 --journal {out:journal} --write-scenario {out:write_scenario}",
    ),
    b("emslev design lqr", "{gw} --write-scenario {out:write_scenario}"),
    b("emslev export fmu", "{sc8} --block plant --out {out:out}"),
    b("emslev reproduce thesis", "--fast --out {out:out}"),
    b("emslev replay summary", "{rec}"),
    b(
        "emslev replay republish",
        "{rec} --max --run-id {id} --linger-s 0",
    ),
    Base {
        cmd: "emslev replay serve",
        args: "{rec} 127.0.0.1:0",
        server: true,
        waits: false,
    },
    b("emslev replay recover", "{rec} {out:output}"),
    b("emslev replay export", "{rec} --csv {out:csv}"),
    b("emslev replay drive", "{rec} --node controller"),
    b("emslev replay resim", "{rec}"),
    b("emslev plot", "{rec} --out {out:out}"),
    Base {
        cmd: "emslev agent",
        args: "--host h --listen tcp/127.0.0.1:{port} --users {users}",
        server: true,
        waits: false,
    },
    b("emslev clean", "--run-id {id}"),
    Base {
        cmd: "recorder",
        args: "--scenario {sc} --run-id {id} --input-timeout-s 1 --out {out:out}",
        server: false,
        waits: true,
    },
];

/// The outputs that are records (written to a regular file only).
fn is_record(cmd: &str, id: &str) -> bool {
    matches!(
        (cmd, id),
        ("emslev run", "out") | ("emslev replay recover", "output") | ("recorder", "out")
    )
}

/// A TCP port free on loopback now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn root() -> bool {
    nix::unistd::geteuid().is_root()
}

/// The test's fixtures: scenario copies, a record, a shard, a users file — in a directory of
/// its own (nothing of the checkout is written or depended on).
struct Fixtures {
    dir: TempDir,
    sc: String,
    sc8: String,
    gw: String,
    rec: String,
    shard: String,
    users: String,
}

static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

fn fresh_id() -> String {
    format!(
        "hx{}_{}",
        std::process::id(),
        N.fetch_add(1, std::sync::atomic::Ordering::SeqCst)
    )
}

impl Fixtures {
    fn new(tag: &str) -> Self {
        let dir = TempDir::new(tag);
        let copy = |name: &str| {
            let p = dir.path(name);
            std::fs::copy(scenario(name), &p).unwrap();
            p
        };
        let sc = copy("ch6-pd.toml");
        let sc8 = copy("ch8-coupled.toml");
        let gw = copy("guideway-continuous.toml");
        let rec = dir.path("fixture.mcap");
        let o = Command::new(bin("emslev"))
            .args([
                "run",
                &sc,
                "--set",
                "sim.duration_s=0.05",
                "--run-id",
                &fresh_id(),
                "--out",
                &rec,
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let shard = dir.path("shard.csv");
        let o = Command::new(bin("emslev"))
            .args([
                "study",
                "sweep",
                &sc,
                "--grid",
                "controller.kp=17000:24000:2",
                "--set",
                "sim.duration_s=0.05",
                "--csv",
                &shard,
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let users = dir.path("users");
        std::fs::write(&users, "alice:s3cret\n").unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&users, std::fs::Permissions::from_mode(0o600)).unwrap();
        Self {
            dir,
            sc,
            sc8,
            gw,
            rec,
            shard,
            users,
        }
    }

    /// The base invocation's argv, outputs at `outs[id]` (an absent one: `benign/ID`).
    fn argv(&self, base: &Base, outs: &[(String, String)], benign: &Path) -> Vec<String> {
        let mut v: Vec<String> = base.cmd.split_whitespace().map(String::from).collect();
        v.extend(self.args(base, outs, benign));
        v
    }

    fn args(&self, base: &Base, outs: &[(String, String)], benign: &Path) -> Vec<String> {
        base.args
            .split_whitespace()
            .map(|w| {
                let w = w
                    .replace("{sc8}", &self.sc8)
                    .replace("{sc}", &self.sc)
                    .replace("{gw}", &self.gw)
                    .replace("{rec}", &self.rec)
                    .replace("{shard}", &self.shard)
                    .replace("{users}", &self.users)
                    .replace("{id}", &fresh_id())
                    .replace("{port}", &free_port().to_string());
                if let Some(id) = w.strip_prefix("{out:").and_then(|r| r.strip_suffix('}')) {
                    outs.iter()
                        .find(|(k, _)| k == id)
                        .map(|(_, v)| v.clone())
                        .unwrap_or_else(|| {
                            benign
                                .join(format!("{id}.{}", ext(base.cmd, id)))
                                .display()
                                .to_string()
                        })
                } else {
                    w
                }
            })
            .collect()
    }
}

fn ext(cmd: &str, id: &str) -> &'static str {
    match id {
        "png" => "png",
        "csv" => "csv",
        _ if cmd.contains("plot") => "png",
        _ if cmd.contains("merge") => "csv",
        _ if cmd.contains("reproduce") => "d",
        _ => "mcap",
    }
}

fn outputs_of(base: &Base) -> Vec<String> {
    base.args
        .split_whitespace()
        .filter_map(|w| w.strip_prefix("{out:").and_then(|r| r.strip_suffix('}')))
        .map(String::from)
        .collect()
}

struct Ran {
    code: Option<i32>,
    signal: Option<i32>,
    stderr: String,
}

/// Runs a command (the first word: the binary) with a time limit: a hang is a failure.
fn run_cmd(argv: &[String], limit_s: f64) -> Ran {
    let (exe, rest) = argv.split_first().unwrap();
    let errf = tempfile_path("stderr");
    let mut child = Command::new(bin(exe))
        .args(rest)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&errf).unwrap())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let status = wait_bounded(&mut child, t0, limit_s, &format!("{argv:?}"));
    use std::os::unix::process::ExitStatusExt;
    let stderr = std::fs::read_to_string(&errf).unwrap_or_default();
    let _ = std::fs::remove_file(&errf);
    Ran {
        code: status.code(),
        signal: status.signal(),
        stderr,
    }
}

/// Waits for `child` until `limit_s` after `t0`; past that it is killed and the test fails (a
/// hang).
fn wait_bounded(
    child: &mut std::process::Child,
    t0: Instant,
    limit_s: f64,
    what: &str,
) -> std::process::ExitStatus {
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if t0.elapsed().as_secs_f64() > limit_s {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not end within {limit_s} s (a hang)");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn tempfile_path(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!(
        "emslev-hx-{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, std::sync::atomic::Ordering::SeqCst)
    ))
}

fn part_files(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.ends_with(".part"))
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn every_path_argument_is_typed_and_every_command_has_a_base_invocation() {
    for (cmd, args) in all_leaves() {
        let base = BASES
            .iter()
            .find(|b| b.cmd == cmd)
            .unwrap_or_else(|| panic!("`{cmd}` has no base invocation in tests/tests/hostile.rs: add one (its outputs as {{out:ID}})"));
        let mut outs: Vec<String> = args
            .iter()
            .filter(|(_, r)| matches!(r, Role::Out | Role::OutDir))
            .map(|(id, _)| id.clone())
            .collect();
        outs.sort();
        let mut given = outputs_of(base);
        given.sort();
        assert_eq!(
            outs, given,
            "`{cmd}`: its outputs by the CLI are {outs:?}, its base invocation writes {given:?}"
        );
    }
    for b in BASES {
        assert!(
            all_leaves().iter().any(|(c, _)| c == b.cmd),
            "base invocation of `{}`, which is no command",
            b.cmd
        );
    }
}

/// A small tmpfs mounted by the test (root only), unmounted on drop.
struct Mount(PathBuf);

impl Mount {
    fn tmpfs(dir: &Path, opts: &str) -> Self {
        std::fs::create_dir_all(dir).unwrap();
        let st = Command::new("mount")
            .args(["-t", "tmpfs", "-o", opts, "tmpfs"])
            .arg(dir)
            .status()
            .unwrap();
        assert!(st.success(), "mount tmpfs {opts} {}", dir.display());
        Self(dir.to_path_buf())
    }
}

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// What a hostile object is, to check it is unchanged afterwards.
fn snapshot(p: &Path) -> String {
    match std::fs::symlink_metadata(p) {
        Err(_) => "missing".into(),
        Ok(m) if m.file_type().is_symlink() => {
            format!("link->{:?} uid {}", std::fs::read_link(p).ok(), m.uid())
        }
        Ok(m) if m.file_type().is_char_device() => format!("chardev {}", m.rdev()),
        Ok(m) if m.file_type().is_fifo() => "fifo".into(),
        Ok(m) if m.is_dir() => "dir".into(),
        Ok(_) => format!("file {:?}", std::fs::read(p).unwrap_or_default()),
    }
}

fn check(what: &str, argv: &[String], r: &Ran, want: &[i32], needle: &str) {
    assert!(
        r.signal.is_none() && r.code != Some(101) && !r.stderr.contains("panicked"),
        "{what}: {argv:?} crashed ({:?} {:?}): {}",
        r.code,
        r.signal,
        r.stderr
    );
    assert!(
        r.code.is_some_and(|c| want.contains(&c)),
        "{what}: {argv:?} exited {:?}, wanted one of {want:?}: {}",
        r.code,
        r.stderr
    );
    assert!(
        needle.is_empty() || r.stderr.contains(needle),
        "{what}: {argv:?}: stderr does not say `{needle}`: {}",
        r.stderr
    );
}

#[test]
fn every_output_of_every_command_refuses_or_survives_hostile_paths() {
    let fx = Fixtures::new("hostile-out");
    let benign = PathBuf::from(fx.dir.path("benign"));
    std::fs::create_dir_all(&benign).unwrap();
    let nobody = nix::unistd::User::from_name("nobody").ok().flatten();
    let mut tried = 0;
    for base in BASES {
        for id in outputs_of(base) {
            let dir_out = base.cmd == "emslev reproduce thesis";
            let record = is_record(base.cmd, &id);
            let case_dir = PathBuf::from(fx.dir.path(&format!("case{tried}")));
            std::fs::create_dir_all(&case_dir).unwrap();
            let with = |p: &Path| fx.argv(base, &[(id.clone(), p.display().to_string())], &benign);
            // 1. An input of the command (the scenario, the record, the shard).
            let argv0 = with(Path::new("X"));
            if let Some(input) = [&fx.sc, &fx.sc8, &fx.gw, &fx.rec, &fx.shard]
                .into_iter()
                .find(|i| argv0.iter().any(|a| a == *i))
                .filter(|_| !dir_out)
            {
                let before = std::fs::read(input).unwrap();
                let argv = with(Path::new(input));
                let r = run_cmd(&argv, 60.0);
                check(
                    "an input as the output",
                    &argv,
                    &r,
                    &[2],
                    "input of this command",
                );
                assert_eq!(
                    std::fs::read(input).unwrap(),
                    before,
                    "{argv:?} changed its input"
                );
                assert!(part_files(Path::new(input).parent().unwrap()).is_empty());
            }
            // 2. A directory at the name (not for an output directory).
            if !dir_out {
                let d = case_dir.join("adir");
                std::fs::create_dir(&d).unwrap();
                let argv = with(&d);
                let r = run_cmd(&argv, 60.0);
                check("a directory", &argv, &r, &[2], "directory");
            }
            // 3. A FIFO nobody reads: refused at once, never waited on.
            let fifo = case_dir.join("fifo");
            nix::unistd::mkfifo(&fifo, nix::sys::stat::Mode::from_bits_truncate(0o600)).unwrap();
            let argv = with(&fifo);
            let r = run_cmd(&argv, 60.0);
            check("a FIFO nobody reads", &argv, &r, &[2], "");
            assert_eq!(snapshot(&fifo), "fifo");
            // 4. /dev/stdout: root's link to /proc/self/fd/1 (here /dev/null): text is written
            // through it directly, a record or a directory refused; the link stays.
            if record || !base.waits {
                let argv = with(Path::new("/dev/stdout"));
                let r = run_cmd(&argv, 300.0);
                let want: &[i32] = if record || dir_out { &[2] } else { &[0] };
                check("/dev/stdout", &argv, &r, want, "");
                assert!(std::fs::symlink_metadata("/dev/stdout")
                    .unwrap()
                    .file_type()
                    .is_symlink());
            }
            if !root() {
                tried += 1;
                continue;
            }
            // 4. A device node (a /dev/null made with mknod here): written directly when the
            // output is text or a picture, refused for a record or a directory; never replaced.
            if record || !base.waits {
                let dev = case_dir.join("dev");
                nix::sys::stat::mknod(
                    &dev,
                    nix::sys::stat::SFlag::S_IFCHR,
                    nix::sys::stat::Mode::from_bits_truncate(0o666),
                    nix::sys::stat::makedev(1, 3),
                )
                .unwrap();
                let before = snapshot(&dev);
                let argv = with(&dev);
                let r = run_cmd(&argv, 300.0);
                if record || dir_out {
                    check("a device", &argv, &r, &[2], "");
                } else {
                    check("a device", &argv, &r, &[0], "");
                }
                assert_eq!(snapshot(&dev), before, "{argv:?} replaced the device node");
                assert!(
                    part_files(&case_dir).is_empty(),
                    "{argv:?}: {:?}",
                    part_files(&case_dir)
                );
            }
            // 5. A symbolic link another user planted (to a file of ours): not followed.
            if let Some(u) = &nobody {
                let victim = case_dir.join("victim");
                std::fs::write(&victim, "precious\n").unwrap();
                let link = case_dir.join("planted");
                std::os::unix::fs::symlink(&victim, &link).unwrap();
                nix::unistd::fchownat(
                    None,
                    &link,
                    Some(u.uid),
                    Some(u.gid),
                    nix::fcntl::AtFlags::AT_SYMLINK_NOFOLLOW,
                )
                .unwrap();
                let before = snapshot(&link);
                let argv = with(&link);
                let r = run_cmd(&argv, 60.0);
                check("another user's link", &argv, &r, &[2], "another user");
                assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious\n");
                assert_eq!(snapshot(&link), before);
            }
            // 6. A read-only directory (a read-only tmpfs: root writes through mode bits).
            {
                let ro = case_dir.join("ro");
                let _m = Mount::tmpfs(&ro, "ro,size=64k");
                let argv = with(&ro.join(if dir_out { "report" } else { "x" }));
                let r = run_cmd(&argv, 60.0);
                check("a read-only directory", &argv, &r, &[2], "Read-only");
            }
            // 7. A full disk: the file already there is kept, no part is left.
            if !base.waits {
                let full = case_dir.join("full");
                let _m = Mount::tmpfs(&full, "size=64k");
                let name = full.join(if dir_out { "report" } else { "x" });
                // A file already there must survive (a sweep's CSV and a tuning's journal are
                // appended to instead: each must be its command's own, so it starts without
                // one).
                let appended = base.cmd == "emslev study sweep"
                    || (base.cmd == "emslev tune" && id == "journal");
                let keep = !dir_out && !appended;
                if keep {
                    std::fs::write(&name, "old\n").unwrap();
                }
                let filler = full.join("filler");
                let _ = std::fs::write(&filler, vec![0u8; 64 << 10]);
                let mut f = std::fs::OpenOptions::new()
                    .append(true)
                    .open(&filler)
                    .unwrap();
                use std::io::Write;
                while f.write_all(&[0u8; 4096]).is_ok() {}
                drop(f);
                let argv = with(&name);
                let r = run_cmd(&argv, 300.0);
                check("a full disk", &argv, &r, &[1, 2], "");
                assert!(
                    r.stderr.contains("No space left") || r.stderr.contains("ENOSPC"),
                    "a full disk: {argv:?}: {}",
                    r.stderr
                );
                if keep {
                    assert_eq!(std::fs::read_to_string(&name).unwrap(), "old\n", "{argv:?}");
                }
                assert!(
                    part_files(&full).is_empty(),
                    "{argv:?}: {:?}",
                    part_files(&full)
                );
                assert!(
                    part_files(&name).is_empty(),
                    "{argv:?}: {:?}",
                    part_files(&name)
                );
            }
            tried += 1;
        }
    }
    assert!(tried >= 20, "only {tried} outputs tried");
    assert!(part_files(&benign).is_empty());
}

/// Every command (servers stopped after 1.5 s) with a closed stdout, a stdout whose reader
/// has gone, and a closed stderr: the same exit status as with both open, no panic, and the
/// work that matters done (its outputs written).
#[test]
fn every_command_survives_a_closed_stdout_and_stderr() {
    let fx = Fixtures::new("hostile-stdio");
    for base in BASES.iter().filter(|b| !b.waits) {
        let mut normal: Option<i32> = None;
        for mode in [
            "normal",
            "stdout closed",
            "stdout reader gone",
            "stderr closed",
        ] {
            let out = PathBuf::from(fx.dir.path(&format!(
                "stdio-{}-{}",
                base.cmd.replace(' ', "_"),
                mode.replace(' ', "_")
            )));
            std::fs::create_dir_all(&out).unwrap();
            let argv = fx.argv(base, &[], &out);
            let (exe, rest) = argv.split_first().unwrap();
            // `exec`: the shell becomes the command (its pid, its exit status).
            let script = match mode {
                "normal" => "exec \"$@\"",
                "stdout closed" => "exec \"$@\" >&-",
                "stdout reader gone" => "exec \"$@\" > >(exec true)",
                _ => "exec \"$@\" 2>&-",
            };
            let errf = tempfile_path("err");
            let mut child = Command::new("bash")
                .arg("-c")
                .arg(script)
                .arg("bash")
                .arg(bin(exe))
                .args(rest)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(std::fs::File::create(&errf).unwrap())
                .spawn()
                .unwrap();
            let t0 = Instant::now();
            if base.server {
                std::thread::sleep(Duration::from_millis(1500));
                nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(child.id() as i32),
                    nix::sys::signal::Signal::SIGINT,
                )
                .unwrap();
            }
            let st = wait_bounded(&mut child, t0, 300.0, &format!("{mode}: {argv:?}"));
            let err = std::fs::read_to_string(&errf).unwrap_or_default();
            let _ = std::fs::remove_file(&errf);
            use std::os::unix::process::ExitStatusExt;
            assert!(
                st.signal().is_none() && st.code() != Some(101) && !err.contains("panicked"),
                "{mode}: {argv:?} crashed ({st:?}): {err}"
            );
            if mode == "normal" {
                normal = st.code();
                assert!(
                    st.code()
                        .is_some_and(|c| c == 0 || (base.server && c == 130)),
                    "{argv:?} failed: {err}"
                );
            } else {
                assert_eq!(st.code(), normal, "{mode}: {argv:?}: {err}");
            }
            for id in outputs_of(base) {
                let p = out.join(format!("{id}.{}", ext(base.cmd, &id)));
                assert!(
                    p.exists(),
                    "{mode}: {argv:?} did not write {} (the work that matters)",
                    p.display()
                );
            }
            assert!(part_files(&out).is_empty());
        }
    }
}

/// Ctrl-C of a long command: exit 130, no part file left, an output already there unchanged.
#[test]
fn ctrl_c_ends_every_kind_of_command_with_130_and_nothing_half_written() {
    let fx = Fixtures::new("hostile-int");
    let cases: &[(&str, &str)] = &[
        ("simulate", "{sc} --set sim.duration_s=500 --csv {out}"),
        (
            "analyze stability-map",
            "{sc} --kp 0:120000:2000 --kd 0:100000:2000 --csv {out}",
        ),
        (
            "study sweep",
            "{sc} --grid controller.kp=17000:24000:400 --set sim.duration_s=5 --csv {out}",
        ),
        (
            "run",
            "{sc} --transport inproc --set sim.duration_s=500 --run-id {id} --out {out}",
        ),
        (
            "study basin",
            "{sc} --gap 0.005:0.03:40 --gap-rate=-1:1:40 --png {out}",
        ),
    ];
    for (cmd, args) in cases {
        let dir = PathBuf::from(fx.dir.path(&format!("int-{}", cmd.replace(' ', "_"))));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("out");
        // A sweep's CSV is its progress (appended to): it starts without one.
        if *cmd != "study sweep" {
            std::fs::write(&out, "old\n").unwrap();
        }
        let mut argv: Vec<String> = cmd.split_whitespace().map(String::from).collect();
        let id = fresh_id();
        argv.extend(args.split_whitespace().map(|w| {
            w.replace("{sc}", &fx.sc)
                .replace("{id}", &id)
                .replace("{out}", &out.display().to_string())
        }));
        let mut child = Command::new(bin("emslev"))
            .args(&argv)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(1500));
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(child.id() as i32),
            nix::sys::signal::Signal::SIGINT,
        )
        .unwrap();
        let t0 = Instant::now();
        let st = wait_bounded(&mut child, t0, 60.0, &format!("after Ctrl-C: {argv:?}"));
        let mut err = String::new();
        use std::io::Read;
        let _ = child.stderr.take().unwrap().read_to_string(&mut err);
        assert_eq!(st.code(), Some(130), "{argv:?}: {err}");
        assert!(
            part_files(&dir).is_empty(),
            "{argv:?}: {:?}",
            part_files(&dir)
        );
        if *cmd == "run" {
            // The run stops in order: its record is finished and renamed into place.
            let rec = emslev_cosim::log::Recording::read(&out).unwrap();
            assert!(rec.counts()["/plant/state"] > 100, "{argv:?}");
        } else if *cmd == "study sweep" {
            // A sweep's CSV is its progress: the rows of the points that finished are kept.
            let t = std::fs::read_to_string(&out).unwrap();
            assert!(t.starts_with("index,") && t.ends_with('\n'), "{t}");
        } else {
            assert_eq!(std::fs::read_to_string(&out).unwrap(), "old\n", "{argv:?}");
        }
        let _ = harness::leftovers(&id);
    }
}
