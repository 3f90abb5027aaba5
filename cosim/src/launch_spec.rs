//! One launch spec: the typed description of a node process of a run (a block process or the
//! recorder) and the one function that turns it into a command line. The launcher spawns it,
//! `emslev run --print-commands` prints it, and an agent starts it on its host from a
//! [`crate::agent::StartRequest`]; none of them builds a node's arguments by hand.

use crate::transport::WaitStrategy;
use std::ffi::OsString;
use std::path::PathBuf;

/// A node process of a run, as its binary is started.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSpec {
    /// The binary: `<type>-node` or `recorder`.
    pub bin: String,
    /// `--scenario`: the scenario file the node reads (none: the built-in defaults).
    pub scenario: Option<PathBuf>,
    /// `--set KEY=VALUE` overrides on top of it, in order.
    pub sets: Vec<String>,
    /// `--run-id`.
    pub run_id: String,
    /// `--instance`: the graph's process this node runs (`None`: the recorder).
    pub instance: Option<String>,
    /// `--wait`: how it waits for input (`None`: the binary's default).
    pub wait: Option<WaitStrategy>,
    /// `--input-timeout-s`  [s].
    pub input_timeout_s: f64,
    /// `--no-lookahead` (a block process only).
    pub no_lookahead: bool,
    /// `--launcher-pid`: the process whose end stops it in order.
    pub launcher_pid: Option<u32>,
    /// `--link-auth`: the run's link credentials file.
    pub link_auth: Option<PathBuf>,
    /// `--external TYPE`: another program runs the block type TYPE.
    pub external: Option<String>,
    /// `--realtime`: paced to the wall clock.
    pub realtime: bool,
    /// `--no-recorder`: no recorder takes part (the nodes run alone).
    pub no_recorder: bool,
    /// The recorder's own arguments (the recorder only).
    pub record: Option<RecordSpec>,
}

/// What the recorder writes and how.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSpec {
    /// `--out`: the record's name.
    pub out: PathBuf,
    /// `--part`: the file it writes until the run is settled (the launcher's part).
    pub part: Option<PathBuf>,
    /// `--encoding`: the MCAP message encoding.
    pub encoding: String,
    /// `--compression`.
    pub compression: String,
    /// `--attach`: the scenario file attached to the record.
    pub attach: Option<PathBuf>,
    /// `--live ADDRESS` and `--live-rate-hz`.
    pub live: Option<(String, f64)>,
}

/// The input timeout a run gives its nodes for a launcher hang timeout of `hang_timeout_s`:
/// three of them, at least 30 s (a node must not give up before the launcher names it).
pub fn input_timeout_s(hang_timeout_s: f64) -> f64 {
    (hang_timeout_s * 3.0).max(30.0)
}

impl NodeSpec {
    /// A block process or recorder `bin` of run `run_id`, everything else at its default.
    pub fn new(bin: &str, run_id: &str, input_timeout_s: f64) -> Self {
        Self {
            bin: bin.to_string(),
            scenario: None,
            sets: Vec::new(),
            run_id: run_id.to_string(),
            instance: None,
            wait: None,
            input_timeout_s,
            no_lookahead: false,
            launcher_pid: None,
            link_auth: None,
            external: None,
            realtime: false,
            no_recorder: false,
            record: None,
        }
    }

    /// The arguments after the binary, in one fixed order.
    pub fn args(&self) -> Vec<OsString> {
        let mut v: Vec<OsString> = Vec::new();
        let mut push = |a: &str| v.push(a.into());
        if let Some(p) = &self.scenario {
            push("--scenario");
            v.push(p.into());
        }
        for o in &self.sets {
            v.push("--set".into());
            v.push(o.into());
        }
        v.push("--run-id".into());
        v.push((&self.run_id).into());
        if let Some(w) = self.wait {
            v.push("--wait".into());
            v.push(w.to_string().into());
        }
        v.push("--input-timeout-s".into());
        v.push(format!("{}", self.input_timeout_s).into());
        if let Some(pid) = self.launcher_pid {
            v.push("--launcher-pid".into());
            v.push(pid.to_string().into());
        }
        if let Some(f) = &self.link_auth {
            v.push("--link-auth".into());
            v.push(f.into());
        }
        if let Some(x) = &self.external {
            v.push("--external".into());
            v.push(x.into());
        }
        if let Some(i) = &self.instance {
            v.push("--instance".into());
            v.push(i.into());
            if self.no_lookahead {
                v.push("--no-lookahead".into());
            }
        }
        if let Some(r) = &self.record {
            v.push("--out".into());
            v.push((&r.out).into());
            if let Some(p) = &r.part {
                v.push("--part".into());
                v.push(p.into());
            }
            v.push("--encoding".into());
            v.push((&r.encoding).into());
            v.push("--compression".into());
            v.push((&r.compression).into());
            if let Some(p) = &r.attach {
                v.push("--attach".into());
                v.push(p.into());
            }
            if let Some((addr, hz)) = &r.live {
                v.push("--live".into());
                v.push(addr.into());
                v.push("--live-rate-hz".into());
                v.push(format!("{hz}").into());
            }
        }
        if self.realtime {
            v.push("--realtime".into());
        }
        if self.no_recorder {
            v.push("--no-recorder".into());
        }
        v
    }

    /// The whole command line (binary first) as text, for a person to read or paste.
    pub fn words(&self) -> Vec<String> {
        std::iter::once(self.bin.clone())
            .chain(self.args().iter().map(|a| a.to_string_lossy().into_owned()))
            .collect()
    }
}

/// One command line as a POSIX shell takes it (arguments quoted where needed).
pub fn shell_line(v: &[String]) -> String {
    v.iter()
        .map(|x| {
            if !x.is_empty()
                && x.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_./:=+@%,".contains(c))
            {
                x.clone()
            } else {
                format!("'{}'", x.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field reaches the command line, and the line parses back with the node binaries'
    /// own argument definition to the same values.
    #[test]
    fn every_field_is_on_the_command_line_and_parses_back() {
        use clap::Parser as _;
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            node: crate::node::NodeArgs,
        }
        let mut s = NodeSpec::new("plant-node", "r1", 45.0);
        s.scenario = Some("/tmp/a b.toml".into());
        s.sets = vec!["sim.duration_s=1".into(), "controller.kp=5".into()];
        s.instance = Some("plant".into());
        s.wait = Some(WaitStrategy::YieldThenSleep { spin_us: 20 });
        s.no_lookahead = true;
        s.launcher_pid = Some(77);
        s.link_auth = Some("/tmp/l".into());
        s.external = Some("controller".into());
        s.realtime = true;
        s.no_recorder = true;
        let a = Cli::try_parse_from(s.words()).unwrap().node;
        assert_eq!(
            a.scenario.as_deref(),
            Some(std::path::Path::new("/tmp/a b.toml"))
        );
        assert_eq!(a.set, s.sets);
        assert_eq!(a.run_id, "r1");
        assert_eq!(a.instance.as_deref(), Some("plant"));
        assert_eq!(a.input_timeout_s, 45.0);
        assert_eq!(a.launcher_pid, Some(77));
        assert_eq!(a.external, vec!["controller".to_string()]);
        let o = a.options();
        assert!(!o.lookahead);
        assert!(o.realtime);
        assert!(!o.recorder);
        assert_eq!(o.strategy, WaitStrategy::YieldThenSleep { spin_us: 20 });
        for w in [
            WaitStrategy::Sleep,
            WaitStrategy::BusyPoll,
            WaitStrategy::YieldThenSleep { spin_us: 0 },
        ] {
            assert_eq!(w.to_string().parse::<WaitStrategy>(), Ok(w));
        }
        assert_eq!(
            shell_line(&s.words()[..3]),
            "plant-node --scenario '/tmp/a b.toml'"
        );
        // The recorder's arguments only on a recorder; no lookahead flag without an instance.
        let mut r = NodeSpec::new("recorder", "r1", 30.0);
        r.no_lookahead = true;
        r.record = Some(RecordSpec {
            out: "o.mcap".into(),
            part: Some(".o.part".into()),
            encoding: "cdr".into(),
            compression: "zstd".into(),
            attach: Some("s.toml".into()),
            live: Some(("127.0.0.1:8765".into(), 30.0)),
        });
        let w = r.words();
        assert!(!w.contains(&"--no-lookahead".to_string()), "{w:?}");
        for x in [
            "--out",
            "o.mcap",
            "--part",
            ".o.part",
            "--encoding",
            "cdr",
            "--compression",
            "zstd",
            "--attach",
            "s.toml",
            "--live",
            "127.0.0.1:8765",
            "--live-rate-hz",
            "30",
        ] {
            assert!(w.contains(&x.to_string()), "{x}: {w:?}");
        }
    }
}
