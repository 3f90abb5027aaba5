//! Test kit of the integration tests and the benchmarks: two network namespaces joined by a
//! veth pair ([`netns::Netns`]), a TCP relay that delays every byte ([`relay::Relay`], this
//! kernel has no `netem`), and a Foxglove WebSocket client under Node ([`live_client`]).
#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // test kit: a failure is a panic; relay timing is wall clock

pub mod netns {
    //! Network namespaces for placement tests and benchmarks.
    use std::process::Command;

    /// Two network namespaces joined by a veth pair (made here, removed on drop): the launcher's
    /// host `lab` at .1 and the controller's `bench` at .2. The controller also gets its own
    /// /dev/shm and iceoryx2 directory (a mount namespace), as on another machine.
    pub struct Netns {
        /// The launcher's namespace.
        pub a: String,
        /// The controller's namespace.
        pub b: String,
        veth_b: String,
        /// Address of A's end of the veth.
        pub addr_a: String,
        /// Address of B's end of the veth.
        pub addr_b: String,
    }

    fn ip(args: &[&str]) {
        let out = Command::new("ip")
            .args(args)
            .output()
            .expect("ip (iproute2)");
        assert!(
            out.status.success(),
            "ip {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }

    impl Netns {
        /// Makes the two namespaces and the veth pair (needs root; installs iproute2 if missing).
        pub fn new(tag: &str) -> Self {
            assert!(
                nix::unistd::geteuid().is_root(),
                "the network-namespace tests make namespaces and a veth pair: run them as root (CI does)"
            );
            // iproute2 on a fresh machine: installed here, as the Slurm test installs Slurm.
            if Command::new("ip").arg("-V").output().is_err() {
                let st = Command::new("sh")
                    .args(["-c", "apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq iproute2"])
                    .status()
                    .expect("apt-get");
                assert!(st.success(), "cannot install iproute2");
            }
            let n = std::process::id() % 200 + 20;
            let a = format!("emslev-{tag}-a{n}");
            let b = format!("emslev-{tag}-b{n}");
            let (va, vb) = (format!("ev{tag}a{n}"), format!("ev{tag}b{n}"));
            let _ = Command::new("ip").args(["netns", "del", &a]).output();
            let _ = Command::new("ip").args(["netns", "del", &b]).output();
            ip(&["netns", "add", &a]);
            ip(&["netns", "add", &b]);
            ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb]);
            ip(&["link", "set", &va, "netns", &a]);
            ip(&["link", "set", &vb, "netns", &b]);
            let net = format!("10.231.{n}");
            ip(&["-n", &a, "addr", "add", &format!("{net}.1/24"), "dev", &va]);
            ip(&["-n", &b, "addr", "add", &format!("{net}.2/24"), "dev", &vb]);
            for (ns, dev) in [(&a, &va), (&b, &vb)] {
                ip(&["-n", ns, "link", "set", dev, "up"]);
                ip(&["-n", ns, "link", "set", "lo", "up"]);
            }
            Self {
                a,
                b,
                veth_b: vb,
                addr_a: format!("{net}.1"),
                addr_b: format!("{net}.2"),
            }
        }

        /// Command prefix for the launcher's namespace.
        pub fn lab(&self) -> Vec<String> {
            ["ip", "netns", "exec", &self.a].map(String::from).to_vec()
        }

        /// `ip netns exec B unshare -m sh -c '…private /dev/shm and iceoryx2 dir… exec "$0" "$@"'`.
        pub fn bench(&self) -> Vec<String> {
            let iox = emslev_cosim::transport::iox::root_dir();
            let script = format!(
                "mount -t tmpfs -o mode=1777 tmpfs /dev/shm && mkdir -p -m 700 {d} && mount -t tmpfs -o mode=700 tmpfs {d} && exec \"$0\" \"$@\"",
                d = iox.display()
            );
            [
                "ip", "netns", "exec", &self.b, "unshare", "-m", "sh", "-c", &script,
            ]
            .map(String::from)
            .to_vec()
        }

        /// Takes B's end of the veth down.
        pub fn link_down(&self) {
            ip(&["-n", &self.b, "link", "set", &self.veth_b, "down"]);
        }
    }

    impl Drop for Netns {
        fn drop(&mut self) {
            // Deleting a namespace removes its end of the veth pair, and with it the other.
            let _ = Command::new("ip").args(["netns", "del", &self.a]).output();
            let _ = Command::new("ip").args(["netns", "del", &self.b]).output();
        }
    }
}

pub mod relay {
    //! A TCP relay that holds every byte for a fixed delay in each direction, listening in a
    //! network namespace of choice (its socket is made by a thread that entered it: a network
    //! namespace belongs to a thread, and a socket keeps the one it was made in).
    use std::io::{Read, Write};
    use std::net::{SocketAddr, TcpListener, TcpStream};
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
    use std::sync::Arc;
    use std::time::{Duration, Instant};

    /// A running relay; stops (and closes its connections) on drop.
    pub struct Relay {
        stop: Arc<AtomicBool>,
        /// Bytes relayed, both directions.
        pub bytes: Arc<AtomicU64>,
        accept: Option<std::thread::JoinHandle<()>>,
    }

    fn enter(netns: &str) {
        use std::os::fd::AsFd;
        let f = std::fs::File::open(format!("/var/run/netns/{netns}")).unwrap();
        nix::sched::setns(f.as_fd(), nix::sched::CloneFlags::CLONE_NEWNET).unwrap();
    }

    /// One direction: what `from` delivers is written to `to` `delay` after it was read. One
    /// thread per direction, no queue between threads: a hand-over to another thread costs a
    /// cross-core wake-up of tens of µs here, which would add to the delay. Bytes that arrive
    /// while a chunk waits out its delay are read after it, so they wait up to twice the delay
    /// (a lockstep has one message in flight per direction whenever it waits: exact then).
    fn pump(
        mut from: TcpStream,
        mut to: TcpStream,
        delay: Duration,
        stop: Arc<AtomicBool>,
        bytes: Arc<AtomicU64>,
    ) {
        // Timer slack 1 ns (the default 50 µs would be added to every sleep).
        let _ = nix::sys::prctl::set_timerslack(1);
        let mut buf = vec![0u8; 256 * 1024];
        from.set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        loop {
            match from.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    let due = Instant::now() + delay;
                    bytes.fetch_add(n as u64, Ordering::Relaxed);
                    // A sleep overshoots by ~30 µs here (the timer's wake-up): sleep to
                    // 40 µs before, then yield until due.
                    let now = Instant::now();
                    if due > now + Duration::from_micros(40) {
                        std::thread::sleep(due - now - Duration::from_micros(40));
                    }
                    while Instant::now() < due {
                        std::thread::yield_now();
                    }
                    if to.write_all(&buf[..n]).is_err() {
                        break;
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                }
                Err(_) => break,
            }
        }
        let _ = to.shutdown(std::net::Shutdown::Both);
        let _ = from.shutdown(std::net::Shutdown::Both);
    }

    impl Relay {
        /// Listens on `listen` inside network namespace `netns` (`None`: this one) and relays
        /// every connection to `target`, each direction held back by `delay`.
        pub fn start(
            netns: Option<&str>,
            listen: SocketAddr,
            target: SocketAddr,
            delay: Duration,
        ) -> Self {
            let stop = Arc::new(AtomicBool::new(false));
            let bytes = Arc::new(AtomicU64::new(0));
            let (ready_tx, ready_rx) = std::sync::mpsc::channel();
            let (s, b) = (stop.clone(), bytes.clone());
            let ns = netns.map(String::from);
            let accept = std::thread::spawn(move || {
                if let Some(ns) = &ns {
                    enter(ns);
                }
                let l = TcpListener::bind(listen).unwrap();
                l.set_nonblocking(true).unwrap();
                ready_tx.send(()).unwrap();
                while !s.load(Ordering::Relaxed) {
                    match l.accept() {
                        Ok((inbound, _)) => {
                            inbound.set_nonblocking(false).unwrap();
                            // Made by this thread: in the relay's namespace.
                            let Ok(outbound) = TcpStream::connect(target) else {
                                continue;
                            };
                            for c in [&inbound, &outbound] {
                                c.set_nodelay(true).unwrap();
                            }
                            let (i2, o2) =
                                (inbound.try_clone().unwrap(), outbound.try_clone().unwrap());
                            let (s1, s2, b1, b2) = (s.clone(), s.clone(), b.clone(), b.clone());
                            std::thread::spawn(move || pump(inbound, outbound, delay, s1, b1));
                            std::thread::spawn(move || pump(o2, i2, delay, s2, b2));
                        }
                        Err(_) => std::thread::sleep(Duration::from_millis(5)),
                    }
                }
            });
            ready_rx.recv_timeout(Duration::from_secs(10)).unwrap();
            Self {
                stop,
                bytes,
                accept: Some(accept),
            }
        }
    }

    impl Drop for Relay {
        fn drop(&mut self) {
            self.stop.store(true, Ordering::Relaxed);
            if let Some(a) = self.accept.take() {
                let _ = a.join();
            }
        }
    }
}

pub mod live_client {
    //! The Foxglove WebSocket client of the live-view tests and benchmarks: `tests/live/
    //! client.mjs` on Foxglove's own npm packages (@foxglove/ws-protocol, @foxglove/rosmsg,
    //! @foxglove/rosmsg2-serialization) under Node; and Foxglove's MCAP reader
    //! (`tests/live/read_mcap.mjs` on @mcap/core and @mcap/support) for records. Node and npm are installed with apt-get
    //! when missing (as root), the npm packages (pinned in tests/live/package.json) into
    //! `target/live-client`, once.
    use std::path::{Path, PathBuf};
    use std::process::{Child, Command, Stdio};

    fn have(cmd: &str) -> bool {
        Command::new(cmd)
            .arg("--version")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    }

    fn run(cmd: &mut Command) {
        let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
        assert!(
            out.status.success(),
            "{cmd:?}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }

    /// The directory holding client.mjs and its node_modules, made if needed.
    pub fn dir() -> PathBuf {
        static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
        DIR.get_or_init(install).clone()
    }

    fn install() -> PathBuf {
        if !(have("node") && have("npm")) {
            assert!(
                nix::unistd::geteuid().is_root(),
                "the live-view tests need Node and npm (apt-get install nodejs npm)"
            );
            run(Command::new("apt-get").args(["update", "-qq"]));
            run(Command::new("apt-get")
                .args([
                    "install",
                    "-y",
                    "-qq",
                    "--no-install-recommends",
                    "nodejs",
                    "npm",
                ])
                .env("DEBIAN_FRONTEND", "noninteractive"));
        }
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("live");
        let target = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target");
        let dst = target.join("live-client");
        let pkg = std::fs::read(src.join("package.json")).unwrap();
        let fresh = std::fs::read(dst.join("package.json")).is_ok_and(|p| p == pkg)
            && dst.join("node_modules/@foxglove/ws-protocol").exists();
        if !fresh {
            // Made aside and renamed: two test processes never see a half-made one.
            let tmp = target.join(format!("live-client.{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&tmp);
            std::fs::create_dir_all(&tmp).unwrap();
            std::fs::write(tmp.join("package.json"), &pkg).unwrap();
            run(Command::new("npm")
                .args(["install", "--no-audit", "--no-fund", "--loglevel=error"])
                .current_dir(&tmp));
            let _ = std::fs::remove_dir_all(&dst);
            if std::fs::rename(&tmp, &dst).is_err() {
                let _ = std::fs::remove_dir_all(&tmp);
            }
        }
        // The scripts themselves are always the workspace's.
        for name in ["client.mjs", "read_mcap.mjs"] {
            let script = std::fs::read(src.join(name)).unwrap();
            let tmp = dst.join(format!("{name}.{}", std::process::id()));
            std::fs::write(&tmp, script).unwrap();
            std::fs::rename(&tmp, dst.join(name)).unwrap();
        }
        dst
    }

    /// A record read by Foxglove's own MCAP reader (`tests/live/read_mcap.mjs`: @mcap/core
    /// indexed and streamed with CRCs validated): per topic count, first and last log time
    /// and a digest of the payloads, each way; chunk compressions; metadata and attachment
    /// names. Panics with the reader's error if it refuses the file.
    pub fn read_mcap(path: &Path) -> serde_json::Value {
        let d = dir();
        let out = Command::new("node")
            .arg(d.join("read_mcap.mjs"))
            .arg(path)
            .current_dir(&d)
            .output()
            .expect("start node");
        assert!(
            out.status.success(),
            "@mcap/core refused {}: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
    }

    /// Starts the client on `url` writing its JSON lines to `out`, with more arguments.
    pub fn spawn(url: &str, out: &Path, args: &[&str]) -> Child {
        let d = dir();
        Command::new("node")
            .arg(d.join("client.mjs"))
            .arg(url)
            .arg("--out")
            .arg(out)
            .args(args)
            .current_dir(&d)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start node")
    }

    /// The client's JSON lines.
    pub fn lines(out: &Path) -> Vec<serde_json::Value> {
        std::fs::read_to_string(out)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    }

    /// A free port on loopback (bound and released: the caller binds it next).
    pub fn free_port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    }
}
