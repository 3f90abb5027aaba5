//! Starting a run's node processes: where each process of the graph runs (this host, the host
//! of an agent, another host by hand, or an external program in its place), each described
//! by one launch spec ([`NodeSpec`]) and spawned here, asked of its host's agent, or printed
//! (`--print-commands`).

use super::RunArgs;
use anyhow::{anyhow, bail, Context, Result};
use emslev_cosim::graph::Graph;
use emslev_cosim::launch_spec::{input_timeout_s, shell_line, NodeSpec, RecordSpec};
use emslev_cosim::msg::RECORDER_NODE;
use emslev_cosim::placement::Layout;
use emslev_cosim::Scenario;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use tokio::io::AsyncBufReadExt;

/// A node process this launcher starts: its progress code (graph process code or the
/// recorder's), its process name, its binary.
#[derive(Debug, Clone, PartialEq)]
pub struct Role {
    /// Progress code.
    pub code: u64,
    /// The graph's process name (`recorder` for the recorder).
    pub name: String,
    /// Binary: `<type>-node` or `recorder`.
    pub bin: String,
}

/// A node process an agent starts on another host.
#[derive(Debug, Clone, PartialEq)]
pub struct Remote {
    /// The graph's process name.
    pub process: String,
    /// Its host.
    pub host: String,
    /// Binary.
    pub bin: String,
    /// Its progress code.
    pub code: u64,
    /// How it ended (`None`: running).
    pub status: Option<String>,
    /// The last error line it wrote.
    pub last_error: Option<String>,
}

/// Where every node process of a run goes.
#[derive(Debug, Default, PartialEq)]
pub struct Plan {
    /// Started here: the recorder first, then the graph's processes in order.
    pub local: Vec<Role>,
    /// Started by the agent of their host.
    pub remote: Vec<Remote>,
    /// On a host without an agent: (process, host); a person starts them with the line
    /// printed.
    pub by_hand: Vec<(Role, String)>,
    /// Block types an external program runs (`--external`).
    pub external: Vec<String>,
}

/// Where each process of graph `g` runs (pure: what the scenario's `[placement]` and the
/// arguments say).
pub fn plan(a: &RunArgs, s: &Scenario, g: &Graph, layout: Option<&Layout>) -> Plan {
    let mut p = Plan {
        local: vec![Role {
            code: RECORDER_NODE,
            name: "recorder".into(),
            bin: "recorder".into(),
        }],
        ..Plan::default()
    };
    for proc in &g.processes {
        let kind = &g.blocks[proc.members[0]].kind;
        let role = Role {
            code: proc.code(),
            name: proc.name.clone(),
            bin: format!("{kind}-node"),
        };
        if a.external.as_deref() == Some(kind.as_str()) {
            if !p.external.contains(kind) {
                p.external.push(kind.clone());
            }
            continue;
        }
        if let Some(l) = layout {
            let host = l
                .party(&proc.name)
                .map_or(l.launcher_host.as_str(), |q| l.parties[q].host.as_str());
            if host != l.launcher_host {
                if s.placement.hosts.contains_key(host) {
                    p.remote.push(Remote {
                        process: role.name,
                        host: host.to_string(),
                        bin: role.bin,
                        code: role.code,
                        status: None,
                        last_error: None,
                    });
                } else {
                    p.by_hand.push((role, host.to_string()));
                }
                continue;
            }
        }
        p.local.push(role);
    }
    p
}

/// How the launcher starts its own nodes: the resolved scenario it wrote, the record's part,
/// the link credentials file, and the node paced by `--realtime`.
pub struct Started<'a> {
    /// The resolved scenario file.
    pub resolved: &'a Path,
    /// The record's part file.
    pub part: &'a Path,
    /// The run's link credentials file (the user's or a fresh one).
    pub link: Option<&'a Path>,
    /// The progress code `--realtime` paces.
    pub paced: Option<u64>,
}

/// The launch spec of `role` in this run: as the launcher starts it (`started`), or, without,
/// as a person starts it on any host (the user's scenario file and overrides — each host
/// needs the same file — and `--link-auth`).
pub fn node_spec(a: &RunArgs, run_id: &str, role: &Role, started: Option<&Started>) -> NodeSpec {
    let recorder = role.code == RECORDER_NODE;
    let mut n = NodeSpec::new(&role.bin, run_id, input_timeout_s(a.hang_timeout_s));
    n.wait = Some(a.wait);
    n.instance = (!recorder).then(|| role.name.clone());
    n.no_lookahead = a.no_lookahead;
    match started {
        Some(st) => {
            n.scenario = Some(st.resolved.to_path_buf());
            // A killed launcher: its nodes notice and stop in order.
            n.launcher_pid = Some(std::process::id());
            n.link_auth = st.link.map(Path::to_path_buf);
            // Another program in that node's place takes no part in the start handshake.
            n.external = a.external.clone();
            n.realtime = a.realtime && Some(role.code) == st.paced;
        }
        None => {
            n.scenario = a.s.scenario.as_deref().map(Path::to_path_buf);
            n.sets = a.s.set.clone();
            n.link_auth = a.link_auth.as_deref().map(Path::to_path_buf);
        }
    }
    if recorder {
        n.record = Some(RecordSpec {
            out: a.out.to_path_buf(),
            part: started.map(|st| st.part.to_path_buf()),
            encoding: a.encoding.message_encoding().to_string(),
            compression: a.compression.to_string(),
            attach: started.and(a.s.scenario.as_deref().map(Path::to_path_buf)),
            // Checked by live_options before anything started.
            live: a.live.clone().map(|l| (l, a.live_rate_hz)),
        });
    }
    n
}

/// A node process this launcher started.
pub struct Child {
    /// Its role.
    pub role: Role,
    /// Its pid (-1 if unknown).
    pub pid: i32,
    /// The process.
    pub child: tokio::process::Child,
    /// How it ended (`None`: running).
    pub status: Option<std::process::ExitStatus>,
    /// The node's last `error: …` line on stderr: the cause a failure is named by.
    pub last_error: std::sync::Arc<std::sync::Mutex<Option<String>>>,
}

/// The cause in a node's stderr line: `error: …` (argument errors) or a tracing line
/// `… ERROR node: …`.
pub fn error_of(l: &str) -> Option<String> {
    l.strip_prefix("error: ")
        .or_else(|| {
            l.find(" ERROR ").map(|i| {
                let rest = &l[i + 7..];
                rest.split_once(": ").map_or(rest, |x| x.1)
            })
        })
        .map(String::from)
}

/// The directory of the node binaries: this executable's.
pub fn bin_dir() -> Result<(PathBuf, PathBuf)> {
    let exe = std::env::current_exe()?;
    let dir = exe
        .parent()
        .ok_or_else(|| anyhow!("no directory of {}", exe.display()))?
        .to_path_buf();
    Ok((exe, dir))
}

/// Spawns `spec` from `dir`; its stderr is forwarded line by line under `[name]`, and its
/// last error line kept.
pub fn spawn(role: &Role, spec: &NodeSpec, run_id: &str) -> Result<Child> {
    let (exe, dir) = bin_dir()?;
    let path = dir.join(&spec.bin);
    if !path.exists() {
        bail!(
            "{} not found next to {} (build the workspace: cargo build --release --workspace)",
            path.display(),
            exe.display()
        );
    }
    let mut cmd = tokio::process::Command::new(&path);
    cmd.args(spec.args())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true);
    let last_error = std::sync::Arc::new(std::sync::Mutex::new(None));
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting {}", path.display()))?;
    let pid = child.id().map(|p| p as i32).unwrap_or(-1);
    errln!("[launch] started {} pid {pid} (run {run_id})", role.bin);
    if let Some(err) = child.stderr.take() {
        let name = role.name.clone();
        let last = last_error.clone();
        tokio::spawn(async move {
            let mut lines = tokio::io::BufReader::new(err).lines();
            while let Ok(Some(l)) = lines.next_line().await {
                if let Some(e) = error_of(&l) {
                    if let Ok(mut g) = last.lock() {
                        *g = Some(e.to_string());
                    }
                }
                errln!("[{name}] {l}");
            }
        });
    }
    Ok(Child {
        role: role.clone(),
        pid,
        child,
        status: None,
        last_error,
    })
}

/// Asks the agents of the remote nodes' hosts to start them (they wait at the start barrier
/// for this host's nodes); the client that follows their reports.
pub fn start_remote(
    a: &RunArgs,
    s: &Scenario,
    run_id: &str,
    remote: &[Remote],
    creds: Option<&emslev_cosim::agent::Credentials>,
    link: Option<&emslev_cosim::agent::Credentials>,
) -> Result<Option<emslev_cosim::agent::AgentClient>> {
    if remote.is_empty() {
        return Ok(None);
    }
    let list: Vec<(String, String)> = s
        .placement
        .hosts
        .iter()
        .filter(|(h, _)| remote.iter().any(|r| r.host == **h))
        .map(|(h, x)| (h.clone(), x.agent.clone()))
        .collect();
    let c =
        emslev_cosim::agent::AgentClient::connect(run_id, &list, creds).map_err(|e| anyhow!(e))?;
    let text = s.to_toml();
    for r in remote {
        let req = emslev_cosim::agent::StartRequest {
            run_id: run_id.to_string(),
            scenario: text.clone(),
            process: r.process.clone(),
            wait: a.wait.to_string(),
            input_timeout_s: input_timeout_s(a.hang_timeout_s),
            no_lookahead: a.no_lookahead,
            link_auth: link.map(|c| format!("{}:{}", c.user, c.password())),
        };
        let pid = c
            .start(&r.host, &req, std::time::Duration::from_secs(10))
            .map_err(|e| anyhow!("starting {} on host {}: {e}", r.process, r.host))?;
        errln!(
            "[launch] the agent on host {} started {} pid {pid} (run {run_id})",
            r.host,
            r.bin
        );
    }
    Ok(Some(c))
}

/// Takes the agents' reports: prints the remote nodes' lines, notes their ends; returns the
/// failures as `(remote index, text)`.
pub fn absorb(c: &emslev_cosim::agent::AgentClient, remote: &mut [Remote]) -> Vec<(usize, String)> {
    use emslev_cosim::agent::Event;
    let mut fails = Vec::new();
    for (host, e) in c.events() {
        match e {
            Event::Line { process, line } => {
                errln!("[{process}@{host}] {line}");
                if let Some(r) = remote
                    .iter_mut()
                    .find(|r| r.host == host && r.process == process)
                {
                    if let Some(e) = error_of(&line) {
                        r.last_error = Some(e);
                    }
                }
            }
            Event::Exit {
                process,
                code,
                status,
            } => {
                if let Some(i) = remote
                    .iter()
                    .position(|r| r.host == host && r.process == process && r.status.is_none())
                {
                    let r = &mut remote[i];
                    if code != Some(0) {
                        fails.push((
                            i,
                            format!(
                                "{} on host {host} {} ({status})",
                                r.bin,
                                if code == Some(3) {
                                    "was stopped"
                                } else {
                                    "failed"
                                }
                            ),
                        ));
                    }
                    r.status = Some(status);
                }
            }
            Event::AgentGone => {
                for (i, r) in remote.iter_mut().enumerate() {
                    if r.host == host && r.status.is_none() {
                        fails.push((
                            i,
                            format!(
                                "the agent on host {host} is gone (stopped, or the link to it is down) while {} ran",
                                r.bin
                            ),
                        ));
                        r.status = Some("agent gone".into());
                    }
                }
            }
        }
    }
    fails
}

/// `emslev run --print-commands`: every node process's command line, host by host.
pub fn print_commands(
    a: &RunArgs,
    s: &Scenario,
    g: &Graph,
    run_id: &str,
    layout: Option<&Layout>,
) -> Result<()> {
    let launcher_host = layout.map_or(s.placement.launcher.as_str(), |l| l.launcher_host.as_str());
    let host_of = |name: &str| -> String {
        layout
            .and_then(|l| l.party(name).map(|q| l.parties[q].host.clone()))
            .unwrap_or_else(|| launcher_host.to_string())
    };
    let recorder = Role {
        code: RECORDER_NODE,
        name: "recorder".into(),
        bin: "recorder".into(),
    };
    let mut lines: Vec<(String, String)> = vec![(
        launcher_host.to_string(),
        shell_line(&node_spec(a, run_id, &recorder, None).words()),
    )];
    for p in &g.processes {
        let role = Role {
            code: p.code(),
            name: p.name.clone(),
            bin: format!("{}-node", g.blocks[p.members[0]].kind),
        };
        lines.push((
            host_of(&p.name),
            shell_line(&node_spec(a, run_id, &role, None).words()),
        ));
    }
    let hosts: Vec<String> = match layout {
        Some(l) => l.hosts().into_iter().map(String::from).collect(),
        None => vec![launcher_host.to_string()],
    };
    for h in hosts {
        outln!(
            "# host {h}{}",
            if h == launcher_host {
                " (the launcher's)"
            } else {
                ""
            }
        );
        for (_, l) in lines.iter().filter(|(x, _)| *x == h) {
            outln!("{l}");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser as _;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        run: RunArgs,
    }

    fn args(extra: &[&str]) -> RunArgs {
        let mut v = vec!["emslev"];
        v.extend_from_slice(extra);
        Cli::try_parse_from(v).unwrap().run
    }

    fn scenario(text: &str) -> Scenario {
        Scenario::from_toml_str(text, "t", &[]).unwrap()
    }

    #[test]
    fn the_plan_puts_the_recorder_first_and_every_process_once() {
        let s = scenario("[model]\nkind = \"coupled\"\n");
        let g = Graph::of(&s).unwrap();
        let p = plan(&args(&[]), &s, &g, None);
        let bins: Vec<&str> = p.local.iter().map(|r| r.bin.as_str()).collect();
        assert_eq!(bins[0], "recorder");
        assert_eq!(p.local.len(), g.processes.len() + 1);
        for b in ["track-node", "plant-node", "controller-node"] {
            assert_eq!(bins.iter().filter(|x| **x == b).count(), 1, "{bins:?}");
        }
        assert!(p.remote.is_empty() && p.by_hand.is_empty() && p.external.is_empty());
        // An external controller is not started here.
        let p = plan(&args(&["--external", "controller"]), &s, &g, None);
        assert_eq!(p.external, vec!["controller".to_string()]);
        assert!(!p.local.iter().any(|r| r.bin == "controller-node"));
    }

    #[test]
    fn a_placed_run_sends_agent_hosts_to_their_agent_and_the_others_by_hand() {
        let s = scenario(
            "[model]\nkind = \"coupled\"\n\
             [placement]\nlauncher = \"lab\"\n\
             [placement.hosts.bench]\nagent = \"tcp/127.0.0.1:7449\"\n\
             [placement.nodes.controller]\nhost = \"bench\"\nendpoint = \"tcp/127.0.0.1:7447\"\n\
             [placement.nodes.track]\nhost = \"rig\"\nendpoint = \"tcp/127.0.0.1:7448\"\n",
        );
        let g = Graph::of(&s).unwrap();
        let l = Layout::of(&s, &g, true).unwrap();
        let p = plan(&args(&[]), &s, &g, Some(&l));
        assert_eq!(p.remote.len(), 1);
        assert_eq!(
            (p.remote[0].bin.as_str(), p.remote[0].host.as_str()),
            ("controller-node", "bench")
        );
        assert_eq!(p.by_hand.len(), 1);
        assert_eq!(
            (p.by_hand[0].0.bin.as_str(), p.by_hand[0].1.as_str()),
            ("track-node", "rig")
        );
        let here: Vec<&str> = p.local.iter().map(|r| r.bin.as_str()).collect();
        assert_eq!(here, vec!["recorder", "plant-node"]);
    }

    #[test]
    fn the_launchers_spec_and_the_printed_one_differ_only_in_how_the_scenario_comes() {
        let a = args(&[
            "my.toml",
            "--set",
            "sim.duration_s=2",
            "--no-lookahead",
            "--realtime",
            "--wait",
            "busy",
            "--hang-timeout-s",
            "20",
        ]);
        let role = Role {
            code: 1,
            name: "plant".into(),
            bin: "plant-node".into(),
        };
        let st = Started {
            resolved: Path::new("/run/x/scenario.toml"),
            part: Path::new(".run.mcap.part"),
            link: None,
            paced: Some(1),
        };
        let by_launcher = node_spec(&a, "r9", &role, Some(&st));
        let by_hand = node_spec(&a, "r9", &role, None);
        assert_eq!(by_launcher.scenario.as_deref(), Some(st.resolved));
        assert!(by_launcher.sets.is_empty());
        assert_eq!(by_launcher.launcher_pid, Some(std::process::id()));
        assert!(by_launcher.realtime);
        assert_eq!(by_hand.scenario.as_deref(), Some(Path::new("my.toml")));
        assert_eq!(by_hand.sets, vec!["sim.duration_s=2".to_string()]);
        assert_eq!(by_hand.launcher_pid, None);
        for n in [&by_launcher, &by_hand] {
            assert_eq!(n.input_timeout_s, 60.0);
            assert!(n.no_lookahead);
            assert_eq!(n.instance.as_deref(), Some("plant"));
            assert_eq!(
                n.wait,
                Some(emslev_cosim::transport::WaitStrategy::BusyPoll)
            );
            assert!(n.record.is_none());
        }
        // The recorder gets the record's arguments; only the paced node --realtime.
        let rec = Role {
            code: RECORDER_NODE,
            name: "recorder".into(),
            bin: "recorder".into(),
        };
        let r = node_spec(&a, "r9", &rec, Some(&st));
        assert!(r.instance.is_none() && !r.realtime);
        let record = r.record.unwrap();
        assert_eq!(record.part.as_deref(), Some(st.part));
        assert_eq!(record.attach.as_deref(), Some(Path::new("my.toml")));
    }
}
