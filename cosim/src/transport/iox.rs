//! iceoryx2 backend: zero-copy shared memory between processes. Each topic is a
//! publish-subscribe service paired with an event service of the same name; a publisher
//! notifies after every send so that sleeping receivers wake. Every service is built by
//! [`pubsub_service`] / [`event_service`] so that whichever node creates it first creates it
//! with the same settings. A run's services live under their own iceoryx2 prefix
//! (`emslev_<run id>.`), so concurrent runs never see each other.

use super::{Publish, Receive, StopFlag, Transport, TransportError, WaitStrategy, QUEUE_DEPTH};
use crate::msg::{Message, Topic};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::port_factory::PortFactory as _;
use std::time::Duration;

fn err(what: &'static str, topic: &str, e: impl std::fmt::Debug) -> TransportError {
    TransportError::Backend {
        what,
        topic: topic.to_string(),
        detail: format!("{e:?}"),
    }
}

/// Checks a run id: 1–40 characters of `[A-Za-z0-9_-]`, not starting with `-` (a node's
/// argument parser would read it as an option).
pub fn validate_run_id(id: &str) -> Result<(), String> {
    let shown: String = id.chars().take(48).collect();
    if id.is_empty()
        || id.len() > 40
        || id.starts_with('-')
        || !id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(format!(
            "run id `{shown}`: use 1 to 40 characters of A-Z a-z 0-9 _ -, not starting with -"
        ));
    }
    Ok(())
}

/// The iceoryx2 file prefix of a run: `emslev_<run id>.` — the dot is not allowed in a run
/// id, so no run's prefix is a prefix of another's (`pc.` vs `pc_b.`): clean-up of one run can
/// never touch another's files.
pub fn prefix(run_id: &str) -> String {
    format!("emslev_{run_id}.")
}

/// The iceoryx2 configuration of a run: its own prefix, and this user's own directory of
/// iceoryx2's node and service files ([`root_dir`]).
pub fn config(run_id: &str) -> Result<Config, TransportError> {
    let mut c = Config::default();
    c.global.prefix =
        FileName::new(prefix(run_id).as_bytes()).map_err(|e| err("prefix", run_id, e))?;
    let root = root_dir();
    c.global.set_root_path(
        &iceoryx2::prelude::Path::new(root.to_string_lossy().as_bytes())
            .map_err(|e| err("root path", run_id, e))?,
    );
    Ok(c)
}

/// iceoryx2's directory of node and service files for this user: `/tmp/iceoryx2-emslev-<uid>`.
/// iceoryx2's default `/tmp/iceoryx2` belongs to whoever made it first (mode 0750): another
/// user cannot run there after root did, and root would follow a symlink a user left there.
/// [`Iceoryx2::new`] makes it (0700) or checks that it is this user's own directory.
pub fn root_dir() -> std::path::PathBuf {
    std::path::PathBuf::from(format!("/tmp/iceoryx2-emslev-{}", nix::unistd::geteuid()))
}

/// Makes this user's iceoryx2 directory (0700, never through a symlink), or checks the one
/// there: a directory, owned by this user, writable by nobody else.
fn ensure_root_dir() -> Result<(), TransportError> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    let dir = root_dir();
    match std::fs::DirBuilder::new().mode(0o700).create(&dir) {
        Ok(()) => return Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => {
            return Err(TransportError::NotOurs(format!(
                "cannot make iceoryx2's directory {}: {e}",
                dir.display()
            )))
        }
    }
    let m = std::fs::symlink_metadata(&dir).map_err(|e| {
        TransportError::NotOurs(format!("iceoryx2's directory {}: {e}", dir.display()))
    })?;
    let me = nix::unistd::geteuid().as_raw();
    let problem = if m.file_type().is_symlink() {
        Some("is a symbolic link".to_string())
    } else if !m.is_dir() {
        Some("is not a directory".to_string())
    } else if m.uid() != me {
        Some(format!(
            "belongs to uid {}, not to this user (uid {me})",
            m.uid()
        ))
    } else if m.permissions().mode() & 0o022 != 0 {
        Some(format!(
            "is writable by others (mode {:o})",
            m.permissions().mode() & 0o7777
        ))
    } else {
        None
    };
    match problem {
        Some(p) => Err(TransportError::NotOurs(format!(
            "iceoryx2's directory {} {p}: not used (remove it)",
            dir.display()
        ))),
        None => Ok(()),
    }
}

/// Refuses a run whose files another user holds (a run of theirs with the same id, or files
/// made in advance to break this run).
fn check_owner(run_id: &str) -> Result<(), TransportError> {
    use std::os::unix::fs::MetadataExt;
    let me = nix::unistd::geteuid().as_raw();
    for f in run_files(run_id) {
        if let Ok(m) = std::fs::symlink_metadata(&f) {
            if m.uid() != me {
                return Err(TransportError::NotOurs(format!(
                    "run id {run_id}: {} belongs to uid {} (another user's run with this id, or a file left to break it): choose another --run-id",
                    f.display(),
                    m.uid()
                )));
            }
        }
    }
    Ok(())
}

/// iceoryx2 0.10 makes its per-prefix `…global_mgmt` segment (a node counter) world-writable
/// (mode 0666, hard-coded `enable_global_access`). Every process of a run is one user's, so
/// iceoryx2's files are created under a umask of 077 ([`private_files`]): the segment is 0600
/// from its first instant, and no local user can open it in between (which made runs fail
/// with `UnableToGenerateUniqueNodeId`). Checked again here, for a segment another version
/// of iceoryx2 made.
fn restrict_global_mgmt(run_id: &str) {
    use std::os::unix::fs::PermissionsExt;
    for f in run_files(run_id) {
        let global = f
            .file_name()
            .is_some_and(|n| n.to_string_lossy().ends_with("global_mgmt"));
        if let Ok(m) = std::fs::symlink_metadata(&f) {
            if global && m.is_file() && m.permissions().mode() & 0o077 != 0 {
                let _ = std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600));
            }
        }
    }
}

/// Runs `f` (which makes iceoryx2 files: a node, its services) with the process's umask at
/// 077, so whatever it creates is this user's only from the start. The umask is the process's:
/// the calls that change it are serialised, and the old one is put back.
pub fn private_files<R>(f: impl FnOnce() -> R) -> R {
    static UMASK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _g = UMASK.lock();
    let old = nix::sys::stat::umask(nix::sys::stat::Mode::from_bits_truncate(0o077));
    let r = f();
    nix::sys::stat::umask(old);
    r
}

/// Silences iceoryx2's "No config file was loaded" and other info output unless IOX2_LOG_LEVEL
/// asks for it.
pub fn quiet_logs() {
    set_log_level_from_env_or(LogLevel::Warn);
}

/// Service name of a topic.
fn service_name(topic: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(&format!("emslev{topic}")).map_err(|e| err("service name", topic, e))
}

/// Most processes of one run on the topics every process uses (progress, the start
/// handshake): 16 controllers, plant, track, recorder and the launcher, with room to spare.
pub const MAX_PROCESSES: usize = 24;

/// Most entries a process sends in the start handshake (its flattened scenario).
pub const HELLO_DEPTH: usize = 2048;

/// Port limits of a topic: (subscriber buffer, publishers, subscribers, nodes). Per-tick data
/// has one producer and few consumers; progress has a publisher in every process and the
/// launcher, the recorder and every process reading it; a handshake topic is read by every
/// other process.
/// Most subscribers (and publishers) of a run's per-tick topic: the recorder, the nodes that
/// read it, a live view or an external reader.
pub const MAX_SUBSCRIBERS: usize = 8;

fn limits(topic: &str, lossless: bool) -> (usize, usize, usize, usize) {
    if topic.starts_with("/hello/") {
        (HELLO_DEPTH, 2, MAX_PROCESSES, MAX_PROCESSES + 8)
    } else if topic == crate::msg::names::PROGRESS {
        (16, MAX_PROCESSES, MAX_PROCESSES, MAX_PROCESSES + 8)
    } else {
        (
            if lossless { QUEUE_DEPTH } else { 16 },
            MAX_SUBSCRIBERS,
            MAX_SUBSCRIBERS,
            16,
        )
    }
}

/// The one place that creates or opens a topic's publish-subscribe service.
pub fn pubsub_service<M: Message>(
    node: &Node<ipc::Service>,
    topic: &str,
) -> Result<PortFactory<ipc::Service, M, ()>, TransportError> {
    let lossless = M::LOSSLESS;
    let (buffer, pubs, subs, nodes) = limits(topic, lossless);
    let name = service_name(topic)?;
    private_files(|| {
        node.service_builder(&name)
            .publish_subscribe::<M>()
            .enable_safe_overflow(!lossless)
            .subscriber_max_buffer_size(buffer)
            .history_size(0)
            .max_publishers(pubs)
            .max_subscribers(subs)
            .max_nodes(nodes)
            .open_or_create()
    })
    .map_err(|e| err("open pub/sub service", topic, e))
}

/// How many publishers a topic of message kind `kind` has now (without a port of one's own:
/// the launcher asks whether an external process has attached).
pub fn publishers_of(
    node: &Node<ipc::Service>,
    topic: &str,
    kind: crate::msg::MsgKind,
) -> Result<usize, TransportError> {
    struct V<'a>(&'a Node<ipc::Service>, &'a str);
    impl crate::msg::KindVisitor for V<'_> {
        type Out = Result<usize, TransportError>;
        fn visit<M: Message>(self) -> Self::Out {
            Ok(pubsub_service::<M>(self.0, self.1)?
                .dynamic_config()
                .number_of_publishers())
        }
    }
    kind.visit(V(node, topic))
}

/// The one place that creates or opens a topic's wake-up event service.
pub fn event_service(
    node: &Node<ipc::Service>,
    topic: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, TransportError> {
    let (_, pubs, subs, nodes) = limits(topic, true);
    let name = service_name(topic)?;
    private_files(|| {
        node.service_builder(&name)
            .event()
            .max_notifiers(pubs)
            .max_listeners(subs)
            .max_nodes(nodes)
            .open_or_create()
    })
    .map_err(|e| err("open event service", topic, e))
}

/// A node's handle on the shared-memory bus of one run.
pub struct Iceoryx2 {
    node: Node<ipc::Service>,
    stop: StopFlag,
    strategy: WaitStrategy,
}

impl Iceoryx2 {
    /// Creates the iceoryx2 node `name` in the run `run_id`.
    pub fn new(
        run_id: &str,
        name: &str,
        stop: StopFlag,
        strategy: WaitStrategy,
    ) -> Result<Self, TransportError> {
        validate_run_id(run_id).map_err(|e| err("run id", run_id, e))?;
        quiet_logs();
        let cfg = config(run_id)?;
        ensure_root_dir()?;
        check_owner(run_id)?;
        let node_name = NodeName::new(name).map_err(|e| err("node name", name, e))?;
        let node = private_files(|| {
            NodeBuilder::new()
                .name(&node_name)
                .config(&cfg)
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
        })
        .map_err(|e| err("create node", name, e))?;
        restrict_global_mgmt(run_id);
        Ok(Self {
            node,
            stop,
            strategy,
        })
    }

    /// The underlying iceoryx2 node.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }
}

/// Publisher port: the sample goes out zero-copy, then the wake-up.
pub struct IoxPub<M: Message> {
    topic: String,
    stop: StopFlag,
    lossless: bool,
    /// Subscribers that took the previous sample.
    delivered_last: usize,
    service: PortFactory<ipc::Service, M, ()>,
    publisher: Publisher<ipc::Service, M, ()>,
    notifier: Notifier<ipc::Service>,
}

/// Subscriber port with its wake-up listener.
pub struct IoxSub<M: Message> {
    topic: String,
    service: PortFactory<ipc::Service, M, ()>,
    subscriber: Subscriber<ipc::Service, M, ()>,
    listener: Listener<ipc::Service>,
}

impl<M: Message> IoxPub<M> {
    /// One zero-copy send and its wake-up; returns how many subscribers took the sample.
    fn send_once(&mut self, m: &M) -> Result<usize, TransportError> {
        let s = self
            .publisher
            .loan_uninit()
            .map_err(|e| err("loan", &self.topic, e))?;
        let s = s.write_payload(*m);
        let delivered = s.send().map_err(|e| {
            if self.stop.is_set() {
                TransportError::Stopped
            } else {
                err("send", &self.topic, e)
            }
        })?;
        self.notifier
            .notify()
            .map_err(|e| err("notify", &self.topic, e))?;
        Ok(delivered)
    }
}

impl<M: Message> Publish<M> for IoxPub<M> {
    /// Lossless topics: a subscriber that has not attached yet (it attaches on its first poll
    /// after this publisher appeared) gets samples into its queue until the queue is full, and
    /// then iceoryx2 0.10 skips it without an error, counting it out of the recipients. A send
    /// that reached none of the connected subscribers is therefore repeated until the
    /// subscriber has attached and made room (nobody got it, so nobody gets it twice); one
    /// that reached only some of them is an error, never a silent loss.
    fn send(&mut self, m: &M) -> Result<(), TransportError> {
        let delivered = self.send_once(m)?;
        if !self.lossless {
            return Ok(());
        }
        if delivered == 0 {
            let mut pause = Duration::from_micros(50);
            while self.subscribers() > 0 && self.send_once(m)? == 0 {
                if self.stop.is_set() {
                    return Err(TransportError::Stopped);
                }
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_millis(5));
            }
            return Ok(());
        }
        // Counting the subscribers costs more than the send: only when fewer took this
        // sample than took the last one (one left, or one's unattached queue overflowed).
        if delivered < self.delivered_last {
            let subscribers = self.subscribers();
            if delivered < subscribers {
                return Err(TransportError::Undelivered {
                    topic: self.topic.clone(),
                    tick: m.header().tick,
                    delivered,
                    subscribers,
                });
            }
        }
        self.delivered_last = delivered;
        Ok(())
    }

    fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    fn topic(&self) -> &str {
        &self.topic
    }
}

impl<M: Message> Receive<M> for IoxSub<M> {
    fn try_recv(&mut self) -> Result<Option<M>, TransportError> {
        match self
            .subscriber
            .receive()
            .map_err(|e| err("receive", &self.topic, e))?
        {
            Some(s) => Ok(Some(*s)),
            None => Ok(None),
        }
    }

    fn sleep(&mut self, timeout: Duration) -> Result<(), TransportError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            // A signal (SIGTERM/SIGINT) interrupts the wait: a wake-up like any other; the
            // caller then sees its stop flag.
            Ok(_) | Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(err("wait", &self.topic, e)),
        }
    }

    fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    fn topic(&self) -> &str {
        &self.topic
    }
}

impl Transport for Iceoryx2 {
    type Pub<M: Message> = IoxPub<M>;
    type Sub<M: Message> = IoxSub<M>;

    fn publisher<M: Message>(&self, topic: &Topic<M>) -> Result<IoxPub<M>, TransportError> {
        let name = topic.name();
        let service = pubsub_service::<M>(&self.node, name)?;
        let keep = M::LOSSLESS;
        let strategy = if keep {
            BackpressureStrategy::RetryUntilDelivered
        } else {
            BackpressureStrategy::DiscardData
        };
        // A full lossless queue blocks the send (iceoryx2 retries while the subscriber is
        // connected); the handler ends the wait when a stop is requested, so a stalled
        // consumer cannot make a node or `replay republish` deaf to Ctrl-C.
        // (The handler must answer `Retry` itself: after `FollowBackpressureyStrategy`
        // iceoryx2 stops asking it.)
        let stop = self.stop.clone();
        let publisher = service
            .publisher_builder()
            .backpressure_strategy(strategy)
            .set_backpressure_handler(move |_: &BackpressureInfo| {
                if stop.is_set() {
                    BackpressureAction::DiscardDataAndFail
                } else if keep {
                    BackpressureAction::Retry
                } else {
                    BackpressureAction::DiscardData
                }
            })
            .max_loaned_samples(4)
            .create()
            .map_err(|e| err("create publisher", name, e))?;
        let notifier = event_service(&self.node, name)?
            .notifier_builder()
            .create()
            .map_err(|e| err("create notifier", name, e))?;
        Ok(IoxPub {
            topic: name.to_string(),
            stop: self.stop.clone(),
            lossless: keep,
            delivered_last: 0,
            service,
            publisher,
            notifier,
        })
    }

    fn subscriber<M: Message>(&self, topic: &Topic<M>) -> Result<IoxSub<M>, TransportError> {
        let name = topic.name();
        let service = pubsub_service::<M>(&self.node, name)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(limits(name, M::LOSSLESS).0)
            .create()
            .map_err(|e| err("create subscriber", name, e))?;
        let listener = event_service(&self.node, name)?
            .listener_builder()
            .create()
            .map_err(|e| err("create listener", name, e))?;
        Ok(IoxSub {
            topic: name.to_string(),
            service,
            subscriber,
            listener,
        })
    }

    fn stop(&self) -> &StopFlag {
        &self.stop
    }

    fn strategy(&self) -> WaitStrategy {
        self.strategy
    }
}

/// Removes what a finished run left in shared memory and iceoryx2's directories: every file
/// whose name starts with the run's prefix (iceoryx2 keeps one `…global_mgmt` file per prefix).
/// Returns the paths removed. Call only when no process of the run is alive.
pub fn remove_run_files(run_id: &str) -> std::io::Result<Vec<std::path::PathBuf>> {
    let prefix = prefix(run_id);
    let mut removed = Vec::new();
    let root = std::path::PathBuf::from(
        config(run_id)
            .map(|c| c.global.root_path().to_string())
            .unwrap_or_else(|_| root_dir().to_string_lossy().to_string()),
    );
    for dir in [std::path::PathBuf::from("/dev/shm"), root] {
        walk_remove(&dir, &prefix, &mut removed)?;
    }
    Ok(removed)
}

fn walk_remove(
    dir: &std::path::Path,
    prefix: &str,
    removed: &mut Vec<std::path::PathBuf>,
) -> std::io::Result<()> {
    let mut found = Vec::new();
    collect(dir, prefix, &mut found);
    for p in found {
        if std::fs::remove_file(&p).is_ok() {
            removed.push(p);
        }
    }
    Ok(())
}

/// Number of live iceoryx2 nodes of a run (dead ones' resources are removed on the way).
pub fn live_nodes(run_id: &str) -> usize {
    let Ok(cfg) = config(run_id) else {
        return 0;
    };
    let mut alive = 0;
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        match state {
            NodeState::Alive(_) => alive += 1,
            NodeState::Dead(n) => {
                let _ = n.try_remove_stale_resources();
            }
            _ => {}
        }
        CallbackProgression::Continue
    });
    alive
}

/// Files of a run still present (for tests and the launcher's final check).
pub fn run_files(run_id: &str) -> Vec<std::path::PathBuf> {
    let prefix = prefix(run_id);
    let mut found = Vec::new();
    let root = std::path::PathBuf::from(
        config(run_id)
            .map(|c| c.global.root_path().to_string())
            .unwrap_or_else(|_| root_dir().to_string_lossy().to_string()),
    );
    for dir in [std::path::PathBuf::from("/dev/shm"), root] {
        collect(&dir, &prefix, &mut found);
    }
    found
}

fn collect(dir: &std::path::Path, prefix: &str, found: &mut Vec<std::path::PathBuf>) {
    collect_at(dir, prefix, found, 0);
}

/// The run's files under `dir`: entries named with its prefix, in `dir` and in the directories
/// below it (iceoryx2's own tree: a few levels). Never follows a symbolic link (a link in
/// /dev/shm to `/`, or a loop, made every run hang), never descends more than 4 levels, and
/// leaves the run's lock file to its holder (`emslev_sys::lock`).
fn collect_at(
    dir: &std::path::Path,
    prefix: &str,
    found: &mut Vec<std::path::PathBuf>,
    depth: usize,
) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let lock =
        emslev_sys::lock::lock_name(prefix.trim_start_matches("emslev_").trim_end_matches('.'));
    for e in rd.flatten() {
        let name = e.file_name();
        let name = name.to_string_lossy();
        // The entry's own type, not its target's.
        let Ok(ft) = e.file_type() else { continue };
        if ft.is_dir() {
            if depth < 4 {
                collect_at(&e.path(), prefix, found, depth + 1);
            }
        } else if name.starts_with(prefix) && *name != *lock {
            found.push(e.path());
        }
    }
}
