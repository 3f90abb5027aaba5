//! `emslev agent`: starts the node processes `[placement]` puts on its host, for a launcher
//! that authenticates (issue 11). One Zenoh session per agent, listening on its endpoint with
//! Zenoh's user/password authentication: a session that presents no user in the agent's
//! `--users` file is refused at the link, before any query reaches the agent.
//!
//! The protocol (keys under `emslev/agent/`):
//! - `<host>/start` (queryable): a [`StartRequest`] as JSON. The agent validates the scenario
//!   text itself (the model crate's rules), derives the graph and the placement, and starts
//!   `<its directory>/<kind>-node` for a process placed on its own host — never any other
//!   program, never arguments from the request beyond the validated ones. The reply is the
//!   pid, or an error text.
//! - `<host>/event/<run>`: the node's stderr line by line and its exit ([`Event`], JSON).
//! - `launcher/<run>` (liveliness, the launcher's): while it lives the run goes on; when it
//!   goes (the run ended, failed, was interrupted, the launcher died or its link broke) the
//!   agent stops the run's nodes (SIGTERM, SIGKILL after 5 s) and removes their files.
//! - `alive/<host>` (liveliness, the agent's): the launcher notices a lost agent.

use crate::graph::Graph;
use crate::placement::Layout;
use crate::transport::zenoh::{config, Endpoints};
use crate::transport::{StopFlag, WaitStrategy};
use crate::Scenario;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use zenoh::sample::SampleKind;
use zenoh::Wait;

/// The wall clock: an agent supervises processes, it runs no simulated time.
#[allow(clippy::disallowed_methods)]
fn now() -> Instant {
    Instant::now()
}

/// The largest start request an agent reads  [bytes].
pub const MAX_REQUEST_BYTES: usize = 4 << 20;

/// How long a run's nodes may live before the launcher's liveliness token is seen  [s].
const TOKEN_GRACE_S: f64 = 5.0;

pub use crate::credentials::{check_users_file, read_credentials, Credentials};

/// What a launcher asks an agent: start node process `process` of run `run_id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartRequest {
    /// The run id (`--run-id` of every node of the run).
    pub run_id: String,
    /// The resolved scenario, TOML text (the agent validates it).
    pub scenario: String,
    /// A node process of the scenario's graph, placed on the agent's host.
    pub process: String,
    /// How the node waits for input (`sleep`, `busy`, `yield:MICROSECONDS`).
    pub wait: String,
    /// The node's input timeout  [s].
    pub input_timeout_s: f64,
    /// Plain lockstep (no lookahead).
    pub no_lookahead: bool,
    /// The run's link credentials (`user:password`): the node's Zenoh session presents them
    /// and requires them of its peers; `None`: unauthenticated links.
    #[serde(default)]
    pub link_auth: Option<String>,
}

/// What an agent reports of a node it started.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Event {
    /// A line the node wrote on stderr.
    Line {
        /// Node process.
        process: String,
        /// The line.
        line: String,
    },
    /// The node ended.
    Exit {
        /// Node process.
        process: String,
        /// Exit code (none: killed by a signal).
        code: Option<i32>,
        /// `exit status 1`, `signal 9 (SIGKILL)`.
        status: String,
    },
    /// The agent of this host is gone (its session closed, its lease expired).
    AgentGone,
}

fn start_key(host: &str) -> String {
    format!("emslev/agent/{host}/start")
}
fn event_key(host: &str, run: &str) -> String {
    format!("emslev/agent/{host}/event/{run}")
}
fn launcher_key(run: &str) -> String {
    format!("emslev/agent/launcher/{run}")
}
fn alive_key(host: &str) -> String {
    format!("emslev/agent/alive/{host}")
}

fn zerr(what: &str, e: impl std::fmt::Display) -> String {
    format!("{what}: {e}")
}

fn set(c: &mut zenoh::Config, k: &str, v: &str) -> Result<(), String> {
    c.insert_json5(k, v).map_err(|e| zerr(k, e))
}

fn session_config(
    listen: Vec<String>,
    connect: Vec<String>,
    own: Option<&Credentials>,
    users: Option<&Path>,
) -> Result<zenoh::Config, String> {
    let mut c = config(&Endpoints {
        listen,
        connect,
        link_auth: None,
    })
    .map_err(|e| e.to_string())?;
    // Agents and launchers meet only at the endpoints given: no peer learnt by gossip.
    set(&mut c, "scouting/gossip/enabled", "false")?;
    if let Some(cr) = own {
        set(
            &mut c,
            "transport/auth/usrpwd/user",
            &format!("\"{}\"", cr.user),
        )?;
        set(
            &mut c,
            "transport/auth/usrpwd/password",
            &format!("\"{}\"", cr.password),
        )?;
    }
    if let Some(u) = users {
        let p = u
            .to_str()
            .ok_or_else(|| format!("{}: not a UTF-8 path", u.display()))?;
        set(
            &mut c,
            "transport/auth/usrpwd/dictionary_file",
            &serde_json::to_string(p).map_err(|e| e.to_string())?,
        )?;
    }
    Ok(c)
}

/// How an agent runs.
#[derive(Debug, Clone)]
pub struct AgentOptions {
    /// Its host's name in `[placement]`.
    pub host: String,
    /// The endpoint it listens on (`tcp/ADDR:PORT`).
    pub listen: String,
    /// The users file (lines `user:password`) a launcher must match.
    pub users: PathBuf,
    /// The directory of the node binaries (the agent's own).
    pub bin_dir: PathBuf,
}

struct Kid {
    process: String,
    child: std::process::Child,
    reader: Option<std::thread::JoinHandle<()>>,
    done: bool,
}

struct RunState {
    dir: emslev_sys::dir::PrivateDir,
    kids: Vec<Kid>,
    since: Instant,
    seen_launcher: bool,
    term_at: Option<Instant>,
}

fn describe(st: &std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(s)) => format!("signal {s}{}", if s == 9 { " (SIGKILL)" } else { "" }),
        _ => "unknown status".into(),
    }
}

/// The checked form of a start request: the binary and its arguments.
struct Launch {
    bin: PathBuf,
    wait: WaitStrategy,
}

/// Validates a start request for the agent of `host` with node binaries in `bin_dir`.
fn check_request(req: &StartRequest, host: &str, bin_dir: &Path) -> Result<Launch, String> {
    crate::transport::iox::validate_run_id(&req.run_id)?;
    let s = Scenario::from_toml_str(&req.scenario, "(the launcher's scenario)", &[])
        .and_then(|s| crate::models::validate(&s).map(|()| s))
        .map_err(|e| format!("the scenario is invalid: {e}"))?;
    let g = Graph::of(&s).map_err(|e| format!("the scenario's graph: {e}"))?;
    let l = Layout::of(&s, &g, true)?;
    let Some(p) = g.processes.iter().find(|p| p.name == req.process) else {
        return Err(format!(
            "`{}` is not a node process of this scenario (it has: {}); an agent starts emslev's node processes only",
            crate::scenario::cut(&req.process, 80),
            g.processes
                .iter()
                .map(|p| p.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    };
    let placed = l
        .party(&p.name)
        .map_or(l.launcher_host.as_str(), |q| l.parties[q].host.as_str());
    if placed != host {
        return Err(format!(
            "{} is placed on host {placed}, not on this agent's host {host}",
            p.name
        ));
    }
    let kind = &g.blocks[p.members[0]].kind;
    let bin = bin_dir.join(format!("{kind}-node"));
    if !bin.is_file() {
        return Err(format!(
            "{} is not installed beside this agent ({} missing)",
            kind,
            bin.display()
        ));
    }
    let w: WaitStrategy = req
        .wait
        .parse()
        .map_err(|e| format!("wait {:?}: {e}", crate::scenario::cut(&req.wait, 40)))?;
    let wait = w;
    if !(req.input_timeout_s.is_finite() && (1.0..=86_400.0).contains(&req.input_timeout_s)) {
        return Err(format!(
            "input_timeout_s = {}: must be 1 to 86400",
            req.input_timeout_s
        ));
    }
    Ok(Launch { bin, wait })
}

/// Serves until `stop` is set (SIGINT, SIGTERM): starts nodes for authenticated launchers,
/// reports their output and exits, stops a run's nodes when its launcher goes. `log` gets
/// one line per action.
pub fn serve(o: &AgentOptions, stop: StopFlag, log: &dyn Fn(&str)) -> Result<(), String> {
    let users = check_users_file(&o.users)?;
    crate::scenario::check_endpoint(&o.listen)
        .map_err(|e| format!("--listen {}: {e}", o.listen))?;
    let cfg = session_config(vec![o.listen.clone()], vec![], None, Some(&o.users))?;
    let session = zenoh::open(cfg)
        .wait()
        .map_err(|e| zerr(&format!("cannot listen on {}", o.listen), e))?;
    let _alive = session
        .liveliness()
        .declare_token(alive_key(&o.host))
        .wait()
        .map_err(|e| zerr("liveliness token", e))?;
    let queries = session
        .declare_queryable(start_key(&o.host))
        .wait()
        .map_err(|e| zerr("queryable", e))?;
    let launchers = session
        .liveliness()
        .declare_subscriber("emslev/agent/launcher/*")
        .history(true)
        .wait()
        .map_err(|e| zerr("liveliness subscriber", e))?;
    log(&format!(
        "agent of host {} listening on {} ({} user{})",
        o.host,
        o.listen,
        users.len(),
        if users.len() == 1 { "" } else { "s" }
    ));
    let mut live: HashSet<String> = HashSet::new();
    let mut runs: HashMap<String, RunState> = HashMap::new();
    let publish = |run: &str, e: &Event| {
        if let Ok(j) = serde_json::to_vec(e) {
            let _ = session.put(event_key(&o.host, run), j).wait();
        }
    };
    loop {
        while let Ok(Some(s)) = launchers.handler().try_recv() {
            let Some(run) = s.key_expr().as_str().rsplit('/').next() else {
                continue;
            };
            match s.kind() {
                SampleKind::Put => {
                    live.insert(run.to_string());
                }
                SampleKind::Delete => {
                    live.remove(run);
                }
            }
        }
        let stopping = stop.is_set();
        if !stopping {
            if let Ok(Some(q)) = queries.handler().recv_timeout(Duration::from_millis(100)) {
                let answer = handle(o, &q, &mut runs, &session, log);
                let _ = match answer {
                    Ok(pid) => q
                        .reply(q.key_expr().clone(), format!("{{\"pid\":{pid}}}"))
                        .wait(),
                    Err(e) => {
                        log(&format!("refused a start request: {e}"));
                        q.reply_err(e).wait()
                    }
                };
            }
        } else {
            std::thread::sleep(Duration::from_millis(50));
        }
        // Reap, report, stop what lost its launcher.
        let mut finished = Vec::new();
        for (run, st) in runs.iter_mut() {
            if live.contains(run) {
                st.seen_launcher = true;
            }
            let orphan = stopping
                || if st.seen_launcher {
                    !live.contains(run)
                } else {
                    st.since.elapsed().as_secs_f64() > TOKEN_GRACE_S
                };
            for k in st.kids.iter_mut().filter(|k| !k.done) {
                if let Ok(Some(status)) = k.child.try_wait() {
                    k.done = true;
                    if let Some(r) = k.reader.take() {
                        let _ = r.join();
                    }
                    log(&format!(
                        "run {run}: {} ended ({})",
                        k.process,
                        describe(&status)
                    ));
                    publish(
                        run,
                        &Event::Exit {
                            process: k.process.clone(),
                            code: status.code(),
                            status: describe(&status),
                        },
                    );
                }
            }
            let running = st.kids.iter().any(|k| !k.done);
            if orphan && running {
                match st.term_at {
                    None => {
                        log(&format!(
                            "run {run}: {}; stopping its nodes",
                            if stopping {
                                "the agent stops"
                            } else {
                                "its launcher is gone"
                            }
                        ));
                        for k in st.kids.iter().filter(|k| !k.done) {
                            let _ = nix::sys::signal::kill(
                                nix::unistd::Pid::from_raw(k.child.id() as i32),
                                nix::sys::signal::Signal::SIGTERM,
                            );
                        }
                        st.term_at = Some(now());
                    }
                    Some(t) if t.elapsed() > Duration::from_secs(5) => {
                        for k in st.kids.iter_mut().filter(|k| !k.done) {
                            log(&format!(
                                "run {run}: {} ignored SIGTERM; killing it",
                                k.process
                            ));
                            let _ = k.child.kill();
                        }
                    }
                    _ => {}
                }
            }
            if !running {
                finished.push(run.clone());
            }
        }
        for run in finished {
            if let Some(st) = runs.remove(&run) {
                // What iceoryx2 keeps of the run on this host, unless other nodes of it still
                // run here (a launcher on the same machine).
                if crate::transport::iox::live_nodes(&run) == 0 {
                    let _ = crate::transport::iox::remove_run_files(&run);
                }
                drop(st.dir);
            }
        }
        if stopping && runs.is_empty() {
            log("agent stopped");
            return Ok(());
        }
    }
}

fn handle(
    o: &AgentOptions,
    q: &zenoh::query::Query,
    runs: &mut HashMap<String, RunState>,
    session: &zenoh::Session,
    log: &dyn Fn(&str),
) -> Result<u32, String> {
    let bytes = q
        .payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default();
    if bytes.len() > MAX_REQUEST_BYTES {
        return Err(format!(
            "request of {} bytes: at most {MAX_REQUEST_BYTES}",
            bytes.len()
        ));
    }
    let req: StartRequest = serde_json::from_slice(&bytes).map_err(|e| {
        format!(
            "not a start request: {}",
            crate::scenario::cut(&e.to_string(), 200)
        )
    })?;
    let launch = check_request(&req, &o.host, &o.bin_dir)?;
    if let Some(st) = runs.get(&req.run_id) {
        if st.kids.iter().any(|k| k.process == req.process && !k.done) {
            return Err(format!(
                "run {}: {} runs here already",
                req.run_id, req.process
            ));
        }
        if st.term_at.is_some() {
            return Err(format!("run {} is stopping", req.run_id));
        }
    }
    let st = match runs.entry(req.run_id.clone()) {
        std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
        std::collections::hash_map::Entry::Vacant(e) => {
            let dir = emslev_sys::dir::PrivateDir::new(&format!("emslev-agent-{}-", req.run_id))
                .map_err(|e| format!("private directory: {e}"))?;
            e.insert(RunState {
                dir,
                kids: Vec::new(),
                since: now(),
                seen_launcher: false,
                term_at: None,
            })
        }
    };
    let file = st.dir.path().join(format!(
        "{}.toml",
        crate::handshake::bounded_name(&req.process).replace(['/', '+'], "_")
    ));
    let name = file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let _ = std::fs::remove_file(&file);
    st.dir
        .write_file(&name, req.scenario.as_bytes())
        .map_err(|e| format!("{}: {e}", file.display()))?;
    let link = match &req.link_auth {
        None => None,
        Some(text) => {
            let (u, p) = text
                .split_once(':')
                .ok_or_else(|| "link_auth: expected user:password".to_string())?;
            let c = Credentials::new(u, p).map_err(|e| format!("link_auth: {e}"))?;
            let f = st.dir.path().join(format!(
                "{}.link",
                crate::handshake::bounded_name(&req.process).replace(['/', '+'], "_")
            ));
            let _ = std::fs::remove_file(&f);
            c.write_private(&f)?;
            Some(f)
        }
    };
    let spec = crate::launch_spec::NodeSpec {
        scenario: Some(file.clone()),
        instance: Some(req.process.clone()),
        wait: Some(launch.wait),
        no_lookahead: req.no_lookahead,
        // The node stops in order when the agent is gone.
        launcher_pid: Some(std::process::id()),
        link_auth: link,
        ..crate::launch_spec::NodeSpec::new(
            &launch.bin.file_name().unwrap_or_default().to_string_lossy(),
            &req.run_id,
            req.input_timeout_s,
        )
    };
    let mut cmd = std::process::Command::new(&launch.bin);
    cmd.args(spec.args());
    cmd.current_dir(st.dir.path())
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped());
    let mut child = cmd
        .spawn()
        .map_err(|e| format!("starting {}: {e}", launch.bin.display()))?;
    let pid = child.id();
    log(&format!(
        "run {}: started {} ({}) pid {pid}",
        req.run_id,
        req.process,
        launch.bin.display()
    ));
    let reader = child.stderr.take().map(|err| {
        let s = session.clone();
        let key = event_key(&o.host, &req.run_id);
        let process = req.process.clone();
        std::thread::spawn(move || {
            use std::io::BufRead as _;
            for line in std::io::BufReader::new(err).lines() {
                let Ok(line) = line else { break };
                let e = Event::Line {
                    process: process.clone(),
                    line,
                };
                if let Ok(j) = serde_json::to_vec(&e) {
                    let _ = s.put(&key, j).wait();
                }
            }
        })
    });
    st.kids.push(Kid {
        process: req.process.clone(),
        child,
        reader,
        done: false,
    });
    Ok(pid)
}

/// A launcher's link to the agents of a run.
pub struct AgentClient {
    session: zenoh::Session,
    token: Option<zenoh::liveliness::LivelinessToken>,
    events: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    alive: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    /// Agent endpoints by host.
    agents: Vec<(String, String)>,
}

impl AgentClient {
    /// Opens the launcher's session of run `run_id` to the agents `(host, endpoint)`, with
    /// credentials (`None`: none presented — an agent refuses such a session).
    pub fn connect(
        run_id: &str,
        agents: &[(String, String)],
        creds: Option<&Credentials>,
    ) -> Result<Self, String> {
        crate::transport::iox::validate_run_id(run_id)?;
        let connect: Vec<String> = agents.iter().map(|(_, e)| e.clone()).collect();
        let cfg = session_config(vec![], connect, creds, None)?;
        let session = zenoh::open(cfg)
            .wait()
            .map_err(|e| zerr("opening the launcher's session to the agents", e))?;
        let events = session
            .declare_subscriber(format!("emslev/agent/*/event/{run_id}"))
            .wait()
            .map_err(|e| zerr("subscriber", e))?;
        let alive = session
            .liveliness()
            .declare_subscriber("emslev/agent/alive/*")
            .wait()
            .map_err(|e| zerr("liveliness subscriber", e))?;
        let token = session
            .liveliness()
            .declare_token(launcher_key(run_id))
            .wait()
            .map_err(|e| zerr("liveliness token", e))?;
        Ok(Self {
            session,
            token: Some(token),
            events,
            alive,
            agents: agents.to_vec(),
        })
    }

    /// Sends one raw request to the agent of `host`: its reply text, or its refusal.
    pub fn request_raw(
        &self,
        host: &str,
        body: Vec<u8>,
        timeout: Duration,
    ) -> Result<String, String> {
        let endpoint = self
            .agents
            .iter()
            .find(|(h, _)| h == host)
            .map_or("?", |(_, e)| e.as_str())
            .to_string();
        // The session connects in the background: give it the timeout to find the agent.
        let deadline = now() + timeout;
        let replies = loop {
            let r = self
                .session
                .get(start_key(host))
                .payload(body.clone())
                .timeout(Duration::from_secs(5))
                .wait()
                .map_err(|e| zerr("query", e))?;
            let mut got = Vec::new();
            while let Ok(reply) = r.recv() {
                got.push(reply);
            }
            if !got.is_empty() || now() > deadline {
                break got;
            }
            std::thread::sleep(Duration::from_millis(200));
        };
        let Some(reply) = replies.into_iter().next() else {
            return Err(self.no_answer(host, &endpoint));
        };
        match reply.result() {
            Ok(s) => Ok(s
                .payload()
                .try_to_string()
                .map(|c| c.into_owned())
                .unwrap_or_default()),
            Err(e) => Err(format!(
                "the agent on host {host} refused: {}",
                e.payload()
                    .try_to_string()
                    .map(|c| c.into_owned())
                    .unwrap_or_else(|_| "(no text)".into())
            )),
        }
    }

    fn no_answer(&self, host: &str, endpoint: &str) -> String {
        let addr = endpoint
            .strip_prefix("tcp/")
            .and_then(|a| std::net::ToSocketAddrs::to_socket_addrs(a).ok())
            .and_then(|mut a| a.next());
        let listening = addr.is_some_and(|a| {
            std::net::TcpStream::connect_timeout(&a, Duration::from_secs(2)).is_ok()
        });
        if listening {
            format!("no agent answered on host {host} at {endpoint}: something listens there but refused this session — the credentials are not in the agent's --users file (or it is no emslev agent for host {host})")
        } else {
            format!("no agent answered on host {host} at {endpoint}: nothing listens there (start `emslev agent --host {host} --listen {endpoint} --users FILE` on that host)")
        }
    }

    /// Asks the agent of `host` to start a node process; its pid.
    pub fn start(&self, host: &str, req: &StartRequest, timeout: Duration) -> Result<u32, String> {
        let body = serde_json::to_vec(req).map_err(|e| e.to_string())?;
        let text = self.request_raw(host, body, timeout)?;
        #[derive(Deserialize)]
        struct Pid {
            pid: u32,
        }
        serde_json::from_str::<Pid>(&text)
            .map(|p| p.pid)
            .map_err(|e| format!("the agent on host {host} answered {text:?}: {e}"))
    }

    /// What the agents reported since the last call: `(host, event)`, in order.
    pub fn events(&self) -> Vec<(String, Event)> {
        let mut v = Vec::new();
        while let Ok(Some(s)) = self.alive.handler().try_recv() {
            if s.kind() == SampleKind::Delete {
                if let Some(h) = s.key_expr().as_str().rsplit('/').next() {
                    v.push((h.to_string(), Event::AgentGone));
                }
            }
        }
        while let Ok(Some(s)) = self.events.handler().try_recv() {
            let host = s
                .key_expr()
                .as_str()
                .split('/')
                .nth(2)
                .unwrap_or("?")
                .to_string();
            if let Ok(e) = serde_json::from_slice::<Event>(&s.payload().to_bytes()) {
                v.push((host, e));
            }
        }
        v
    }

    /// Whether the session still has a link to any agent (a lost link ends within the lease).
    pub fn reachable(&self) -> bool {
        self.session.info().peers_zid().wait().next().is_some()
    }

    /// Ends the run for the agents: they stop its nodes still running.
    pub fn release(&mut self) {
        if let Some(t) = self.token.take() {
            let _ = t.undeclare().wait();
        }
    }
}

impl Drop for AgentClient {
    fn drop(&mut self) {
        self.release();
        let _ = self.session.close().wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secret_files_must_be_private_and_well_formed() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("c");
        std::fs::write(&p, "alice:s3cret\n").unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = read_credentials(&p).unwrap_err();
        assert!(e.contains("chmod 600"), "{e}");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        let c = read_credentials(&p).unwrap();
        assert_eq!(c.user, "alice");
        assert!(!format!("{c:?}").contains("s3cret"));
        std::fs::write(&p, "alice\n").unwrap();
        assert!(read_credentials(&p).unwrap_err().contains(":1: expected"));
        std::fs::write(&p, "a:b\nc:d\n").unwrap();
        assert!(read_credentials(&p).unwrap_err().contains("2 lines"));
        assert_eq!(check_users_file(&p).unwrap(), vec!["a", "c"]);
        std::fs::write(&p, "a:b\na:d\n").unwrap();
        assert!(check_users_file(&p).unwrap_err().contains("twice"));
        std::fs::write(&p, "a:b c\n").unwrap();
        assert!(check_users_file(&p).is_err());
    }

    #[test]
    fn a_request_for_anything_but_a_node_placed_here_is_refused() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("controller-node"), "").unwrap();
        let placed = "[placement]\nlauncher = \"lab\"\n[placement.nodes.controller]\nhost = \"bench\"\nendpoint = \"tcp/127.0.0.1:7001\"\n";
        let req = |process: &str, scenario: &str| StartRequest {
            run_id: "t1".into(),
            scenario: scenario.into(),
            process: process.into(),
            wait: "sleep".into(),
            input_timeout_s: 30.0,
            no_lookahead: false,
            link_auth: None,
        };
        assert!(check_request(&req("controller", placed), "bench", d.path()).is_ok());
        for (r, want) in [
            (req("recorder", placed), "not a node process"),
            (req("/bin/sh", placed), "not a node process"),
            (req("plant", placed), "placed on host lab"),
            (req("controller", placed), "not on this agent's host other"),
            (
                req("controller", "[model]\nkind = \"nonsense\"\n"),
                "invalid",
            ),
        ] {
            let host = if want.contains("other") {
                "other"
            } else {
                "bench"
            };
            let e = check_request(&r, host, d.path()).err().unwrap();
            assert!(e.contains(want), "{e}");
        }
        let mut r = req("controller", placed);
        r.run_id = "../x".into();
        assert!(check_request(&r, "bench", d.path()).is_err());
        let mut r = req("controller", placed);
        r.wait = "sh -c x".into();
        assert!(check_request(&r, "bench", d.path()).is_err());
        // The track node is not installed in that directory.
        let e = check_request(
            &req(
                "track",
                &placed
                    .replace("nodes.controller", "nodes.track")
                    .replace("[placement]", "[model]\nkind = \"coupled\"\n[placement]"),
            ),
            "bench",
            d.path(),
        )
        .err()
        .unwrap();
        assert!(e.contains("not installed"), "{e}");
        // Unknown fields (a `command`) are refused by the parser.
        let e = serde_json::from_str::<StartRequest>(
            r#"{"run_id":"a","scenario":"","process":"controller","wait":"sleep","input_timeout_s":1,"no_lookahead":false,"command":"sh"}"#,
        )
        .unwrap_err();
        assert!(e.to_string().contains("unknown field"), "{e}");
    }
}

#[cfg(test)]
mod link_tests {
    use super::*;
    use crate::msg::{names, SensorMsg, Topic};
    use crate::transport::zenoh::Zenoh;
    use crate::transport::{await_subscribers, Transport};

    fn port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    }

    /// With link credentials, a node's session joins only peers presenting the same: one
    /// without any, or with another password, never sees the subscriber.
    #[test]
    fn link_credentials_keep_foreign_sessions_out() {
        let d = tempfile::tempdir().unwrap();
        let run = format!("la{}", std::process::id());
        let good = d.path().join("good");
        let c = Credentials::random("emslev-run").unwrap();
        c.write_private(&good).unwrap();
        let other = d.path().join("other");
        Credentials::random("emslev-run")
            .unwrap()
            .write_private(&other)
            .unwrap();
        let ep = format!("tcp/127.0.0.1:{}", port());
        let session = |name: &str, listen: bool, auth: Option<&Path>| {
            Zenoh::new(
                &run,
                name,
                StopFlag::new(),
                WaitStrategy::default(),
                &Endpoints {
                    listen: if listen { vec![ep.clone()] } else { vec![] },
                    connect: if listen { vec![] } else { vec![ep.clone()] },
                    link_auth: auth.map(Path::to_path_buf),
                },
            )
            .unwrap()
        };
        let hub = session("hub", true, Some(&good));
        let topic = Topic::<SensorMsg>::new(names::SENSOR);
        let _sub = hub.subscriber(&topic).unwrap();
        let t = Duration::from_secs(3);
        for (name, auth) in [("none", None), ("other", Some(other.as_path()))] {
            let z = session(name, false, auth);
            let p = z.publisher(&topic).unwrap();
            assert!(
                await_subscribers(&p, 1, &StopFlag::new(), t).is_err(),
                "{name}: a foreign session found the subscriber"
            );
        }
        let z = session("friend", false, Some(&good));
        let p = z.publisher(&topic).unwrap();
        await_subscribers(&p, 1, &StopFlag::new(), Duration::from_secs(10)).unwrap();
    }
}
