//! Live view over the Foxglove WebSocket protocol (the `foxglove` SDK's server): a running
//! co-simulation's channels, decimated to a display rate, with simulated time as the clock
//! ([`LiveServer`], fed by the recorder), and a record served with a timeline
//! ([`serve_record`]: play, pause, speed, seek).
//!
//! The channels carry the record's topics, schema names, `ros2msg` schemas and CDR payloads,
//! so a Foxglove layout made for a record works on the live view and back. Logging never
//! blocks the caller: the SDK queues messages per client (bounded, the oldest dropped when a
//! client does not read), so a slow or vanished client costs the run nothing but the
//! encoding of the decimated samples.

use crate::codec::{encode_any, Encoding};
use crate::log::{LogError, Recording};
use crate::msg::{AnyMsg, MsgKind, Stamped};
use foxglove::websocket::{
    Capability, PlaybackCommand, PlaybackControlRequest, PlaybackState, PlaybackStatus,
    ServerListener,
};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The default live-view address: loopback, Foxglove's usual port.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Samples per channel per second of simulated time, by default.
pub const DEFAULT_RATE_HZ: f64 = 1000.0;

/// Wall time between two hand-overs of the live samples to the server (a display refreshes at
/// 60 Hz at most).
const FLUSH: Duration = Duration::from_millis(20);
/// … or after this many samples, well inside a client's queue.
const FLUSH_MESSAGES: usize = 1024;

/// How long a stopping live view waits for connected clients to take the last burst.
const LINGER: Duration = Duration::from_millis(300);

/// Per-client message queue of the server (messages; the oldest are dropped when full).
const BACKLOG: usize = 4096;
/// The same for a served record (a client that seeks takes a burst).
const SERVE_BACKLOG: usize = 1 << 16;

/// What went wrong with a live view.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// An address that is not `host:port`.
    #[error("live address `{addr}`: {reason}")]
    Address {
        /// As given.
        addr: String,
        /// Why.
        reason: String,
    },
    /// The server could not start (the port is taken, no permission).
    #[error("cannot serve the live view on {addr}: {reason}")]
    Start {
        /// Address.
        addr: SocketAddr,
        /// The SDK's or the system's word.
        reason: String,
    },
    /// A display rate that is not a positive number.
    #[error("live rate {0} Hz: must be a positive number")]
    Rate(f64),
    /// The record could not be read.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The record holds nothing to serve.
    #[error("{0}: no messages to serve")]
    Empty(String),
}

/// Where and how fast a live view publishes.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    /// Address to listen on.
    pub addr: SocketAddr,
    /// Samples per channel per second of simulated time (events are always passed on).
    pub rate_hz: f64,
}

/// Parses a live-view address: `host:port`, `ws://host:port`, or a port alone (loopback).
pub fn parse_addr(s: &str) -> Result<SocketAddr, LiveError> {
    let bad = |reason: &str| LiveError::Address {
        addr: s.to_string(),
        reason: reason.to_string(),
    };
    let t = s.trim();
    let t = t.strip_prefix("ws://").unwrap_or(t).trim_end_matches('/');
    if t.is_empty() {
        return Err(bad("empty; give host:port, e.g. 127.0.0.1:8765"));
    }
    if let Ok(port) = t.parse::<u16>() {
        return Ok(SocketAddr::from(([127, 0, 0, 1], port)));
    }
    if !t.contains(':') {
        return Err(bad("no port; give host:port, e.g. 127.0.0.1:8765"));
    }
    let mut it = t
        .to_socket_addrs()
        .map_err(|e| bad(&format!("not host:port ({e})")))?;
    it.next().ok_or_else(|| bad("the host name has no address"))
}

/// The warning printed for an address other hosts can reach, if it is one.
pub fn exposure_warning(addr: &SocketAddr) -> Option<String> {
    (!addr.ip().is_loopback()).then(|| {
        format!(
            "warning: the live view listens on {addr}, not on loopback: anyone who can reach \
             this host on port {} sees the run (no authentication)",
            addr.port()
        )
    })
}

/// Checks the rate option.
pub fn check_rate(rate_hz: f64) -> Result<(), LiveError> {
    if rate_hz.is_finite() && rate_hz > 0.0 {
        Ok(())
    } else {
        Err(LiveError::Rate(rate_hz))
    }
}

/// The Foxglove channel of a topic of `kind`, as in the record (CDR, `ros2msg`).
fn channel(ctx: &Arc<Context>, topic: &str, kind: MsgKind) -> Result<Arc<RawChannel>, String> {
    let (name, text) = (kind.schema(), kind.ros2msg());
    raw_channel(
        ctx,
        topic,
        "cdr",
        Schema::new(name, "ros2msg", text.as_bytes()),
    )
}

fn raw_channel(
    ctx: &Arc<Context>,
    topic: &str,
    encoding: &str,
    schema: Schema,
) -> Result<Arc<RawChannel>, String> {
    ChannelBuilder::new(topic)
        .message_encoding(encoding)
        .schema(schema)
        .context(ctx)
        .build_raw()
        .map_err(|e| format!("channel {topic}: {e}"))
}

/// A runtime of one worker thread for the server: the lockstep nodes keep the cores.
fn runtime() -> Result<tokio::runtime::Runtime, String> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("emslev-live")
        .enable_all()
        .build()
        .map_err(|e| e.to_string())
}

fn start(
    ctx: &Arc<Context>,
    rt: &tokio::runtime::Runtime,
    addr: SocketAddr,
    backlog: usize,
    caps: Vec<Capability>,
    range: Option<(u64, u64)>,
    listener: Option<Arc<dyn ServerListener>>,
) -> Result<foxglove::WebSocketServerHandle, LiveError> {
    // Checked first with a plain bind: the SDK's error for a taken port does not say which.
    drop(
        std::net::TcpListener::bind(addr).map_err(|e| LiveError::Start {
            addr,
            reason: crate::log::io_text(&e),
        })?,
    );
    let mut s = WebSocketServer::new()
        .name(format!("emslev {}", env!("CARGO_PKG_VERSION")))
        .bind(addr.ip().to_string(), addr.port())
        .capabilities(caps)
        .supported_encodings(["cdr"])
        .message_backlog_size(backlog)
        .tokio_runtime(rt.handle())
        .context(ctx);
    if let Some((a, b)) = range {
        s = s.playback_time_range(a, b);
    }
    if let Some(l) = listener {
        s = s.listener(l);
    }
    rt.block_on(s.start()).map_err(|e| LiveError::Start {
        addr,
        reason: e.to_string(),
    })
}

/// One live channel: where it goes and when its next sample is due (simulated ns).
struct LiveChan {
    ch: Arc<RawChannel>,
    per_tick: bool,
    next_due: u64,
}

/// A run's live view: the recorder offers it every sample it writes; one per `period` of
/// simulated time and channel goes out (every event), and simulated time is broadcast as the
/// clock. Dropping it stops the server.
pub struct LiveServer {
    chans: Vec<LiveChan>,
    period_ns: u64,
    /// Encoded samples not yet handed to the server: (channel, time, end in `buf`).
    pending: Vec<(usize, u64, usize)>,
    buf: Vec<u8>,
    scratch: Vec<u8>,
    last_flush: std::time::Instant,
    handle: Option<foxglove::WebSocketServerHandle>,
    addr: SocketAddr,
    sent: u64,
    // The server holds its context weakly: kept here for the server's life.
    _ctx: Arc<Context>,
    // Last: the runtime outlives the server's handle.
    rt: Option<tokio::runtime::Runtime>,
}

impl LiveServer {
    /// Starts the server on `o.addr` with one channel per (topic, kind, per_tick).
    pub fn start<'a>(
        o: &LiveOptions,
        channels: impl IntoIterator<Item = (&'a str, MsgKind, bool)>,
    ) -> Result<Self, LiveError> {
        check_rate(o.rate_hz)?;
        let ctx = Context::new();
        let rt = runtime().map_err(|reason| LiveError::Start {
            addr: o.addr,
            reason,
        })?;
        let mut chans = Vec::new();
        for (topic, kind, per_tick) in channels {
            let ch = channel(&ctx, topic, kind).map_err(|reason| LiveError::Start {
                addr: o.addr,
                reason,
            })?;
            chans.push(LiveChan {
                ch,
                per_tick,
                next_due: 0,
            });
        }
        let handle = start(
            &ctx,
            &rt,
            o.addr,
            BACKLOG,
            vec![Capability::Time],
            None,
            None,
        )?;
        let addr = SocketAddr::new(o.addr.ip(), handle.port());
        Ok(Self {
            chans,
            period_ns: ((1e9 / o.rate_hz).round() as u64).max(1),
            pending: Vec::with_capacity(1024),
            buf: Vec::with_capacity(64 * 1024),
            scratch: Vec::with_capacity(256),
            last_flush: now(),
            handle: Some(handle),
            addr,
            sent: 0,
            _ctx: ctx,
            rt: Some(rt),
        })
    }

    /// The address it listens on (the port chosen when 0 was asked for).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.handle.as_ref().map_or(0, |h| h.client_count())
    }

    /// Messages passed to the server so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Offers the message about to be recorded on channel `i`: published when due. Never
    /// blocks.
    pub fn offer(&mut self, i: usize, m: &AnyMsg) {
        let t = m.header().time_ns;
        let Some(c) = self.chans.get_mut(i) else {
            return;
        };
        // The last sample of a run goes out whatever the rate: the view ends where the run did.
        if c.per_tick && !m.header().is_final() {
            if t < c.next_due {
                return;
            }
            // The next due time on the grid after t: a run faster than the display rate
            // keeps a steady cadence, one slower sends every sample.
            c.next_due = (t / self.period_ns + 1) * self.period_ns;
        }
        if !c.ch.has_sinks() {
            return;
        }
        // Encoded into one buffer and handed over in bursts (FLUSH of wall time): the server's
        // thread then wakes once per burst, not once per sample, and leaves the cores to the
        // lockstep nodes.
        let start = self.buf.len();
        let mut one = std::mem::take(&mut self.scratch);
        encode_any(Encoding::Cdr, m, &mut one);
        self.buf.extend_from_slice(&one);
        self.scratch = one;
        self.pending.push((i, t, start));
        if self.pending.len() >= FLUSH_MESSAGES || now().duration_since(self.last_flush) >= FLUSH {
            self.flush();
        }
    }

    /// Hands the pending samples to the server, then the clock (the latest time).
    fn flush(&mut self) {
        self.last_flush = now();
        let mut latest = None;
        for (k, &(i, t, start)) in self.pending.iter().enumerate() {
            let end = self.pending.get(k + 1).map_or(self.buf.len(), |p| p.2);
            self.chans[i]
                .ch
                .log_with_meta(&self.buf[start..end], PartialMetadata::with_log_time(t));
            self.sent += 1;
            latest = latest.max(Some(t));
        }
        if let (Some(t), Some(h)) = (latest, &self.handle) {
            h.broadcast_time(t);
        }
        self.pending.clear();
        self.buf.clear();
    }

    /// Stops the server (clients see the connection close).
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if self.handle.is_some() {
            self.flush();
            // A stopping server drops what its clients' queues still hold: a connected client
            // gets a moment to take the last burst (the run's FINAL samples) first.
            if self.clients() > 0 {
                std::thread::sleep(LINGER);
            }
        }
        if let (Some(h), Some(rt)) = (self.handle.take(), self.rt.as_ref()) {
            let s = h.stop();
            let _ =
                rt.block_on(async { tokio::time::timeout(Duration::from_secs(2), s.wait()).await });
        }
        if let Some(rt) = self.rt.take() {
            rt.shutdown_timeout(Duration::from_millis(500));
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// How a served record plays.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeOptions {
    /// Address to listen on.
    pub addr: SocketAddr,
    /// Keep at most this many samples per channel per second of simulated time (None: all).
    pub rate_hz: Option<f64>,
    /// Initial speed, a factor of real time.
    pub speed: f64,
    /// Start playing at once (else wait for the client's play).
    pub play: bool,
    /// Loop back to the start at the end (else stop there, `Ended`).
    pub repeat: bool,
}

/// One message of a served record.
struct Msg {
    t: u64,
    chan: usize,
    data: Vec<u8>,
}

/// The record in time order, what the server's channels are, and where the player stands.
struct Player {
    msgs: Vec<Msg>,
    start: u64,
    end: u64,
    status: PlaybackStatus,
    speed: f64,
    /// Simulated time reached  [ns] and the next message to send.
    now: u64,
    cursor: usize,
    did_seek: bool,
}

impl Player {
    fn state(&self, request_id: Option<String>) -> PlaybackState {
        PlaybackState {
            status: self.status,
            current_time: self.now,
            playback_speed: self.speed as f32,
            did_seek: self.did_seek,
            request_id,
        }
    }

    fn seek(&mut self, t: u64) {
        let t = t.clamp(self.start, self.end);
        self.now = t;
        self.cursor = self.msgs.partition_point(|m| m.t < t);
        self.did_seek = true;
        if self.status == PlaybackStatus::Ended && t < self.end {
            self.status = PlaybackStatus::Paused;
        }
    }
}

struct Control(Arc<Mutex<Player>>);

impl ServerListener for Control {
    fn on_playback_control_request(&self, r: PlaybackControlRequest) -> Option<PlaybackState> {
        let mut p = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if r.playback_speed.is_finite() && r.playback_speed > 0.0 {
            p.speed = f64::from(r.playback_speed);
        }
        if let Some(t) = r.seek_time {
            p.seek(t);
        }
        p.status = match r.playback_command {
            PlaybackCommand::Play if p.now >= p.end => PlaybackStatus::Ended,
            PlaybackCommand::Play => PlaybackStatus::Playing,
            PlaybackCommand::Pause => PlaybackStatus::Paused,
        };
        let s = p.state(Some(r.request_id));
        p.did_seek = false;
        Some(s)
    }
}

/// What [`serve_record`] reports when it has started.
#[derive(Debug, Clone)]
pub struct Serving {
    /// Address it listens on.
    pub addr: SocketAddr,
    /// Messages it serves.
    pub messages: usize,
    /// Channels.
    pub channels: usize,
    /// First and last message time  [ns].
    pub range: (u64, u64),
}

/// Reads a record and serves it with a timeline until `stop()` says so. `ready` is called
/// once the server listens.
pub fn serve_record(
    path: &std::path::Path,
    o: &ServeOptions,
    ready: &mut dyn FnMut(&Serving),
    stop: &dyn Fn() -> bool,
) -> Result<(), LiveError> {
    if let Some(r) = o.rate_hz {
        check_rate(r)?;
    }
    let period = o.rate_hz.map(|r| ((1e9 / r).round() as u64).max(1));
    // Read chunk by chunk, keeping the decimated messages only (a long record served at a
    // display rate fits in memory); channel ids are the record's topics in order.
    let mut topics: Vec<String> = Vec::new();
    let mut due: Vec<u64> = Vec::new();
    let mut msgs: Vec<Msg> = Vec::new();
    let rec = Recording::scan_bounded(path, &mut |c, t, d| {
        let i = match topics.iter().position(|x| x == c.topic) {
            Some(i) => i,
            None => {
                topics.push(c.topic.to_string());
                due.push(0);
                topics.len() - 1
            }
        };
        // Events (emslev's /events) pass whatever the rate.
        let every = c.topic.ends_with("events");
        if let Some(p) = period.filter(|_| !every) {
            if t < due[i] {
                return 0;
            }
            due[i] = (t / p + 1) * p;
        }
        msgs.push(Msg {
            t,
            chan: i,
            data: d.to_vec(),
        });
        d.len() + 48
    })?;
    // Time order, file order among equal times (a record's chunks are in time order already).
    msgs.sort_by_key(|m| m.t);
    let (Some(first), Some(last)) = (msgs.first(), msgs.last()) else {
        return Err(LiveError::Empty(path.display().to_string()));
    };
    let (start_t, end_t) = (first.t, last.t);
    let ctx = Context::new();
    let rt = runtime().map_err(|reason| LiveError::Start {
        addr: o.addr,
        reason,
    })?;
    let mut chans = Vec::new();
    for t in &topics {
        let c = &rec.channels[t];
        let schema = Schema::new(
            c.schema.clone(),
            c.schema_encoding.clone(),
            c.schema_data.clone(),
        );
        chans.push(raw_channel(&ctx, t, &c.encoding, schema).map_err(|reason| {
            LiveError::Start {
                addr: o.addr,
                reason,
            }
        })?);
    }
    let n = msgs.len();
    let player = Arc::new(Mutex::new(Player {
        msgs,
        start: start_t,
        end: end_t,
        status: if o.play {
            PlaybackStatus::Playing
        } else {
            PlaybackStatus::Paused
        },
        speed: o.speed,
        now: start_t,
        cursor: 0,
        did_seek: false,
    }));
    let handle = start(
        &ctx,
        &rt,
        o.addr,
        SERVE_BACKLOG,
        vec![Capability::Time, Capability::PlaybackControl],
        Some((start_t, end_t)),
        Some(Arc::new(Control(player.clone()))),
    )?;
    ready(&Serving {
        addr: SocketAddr::new(o.addr.ip(), handle.port()),
        messages: n,
        channels: topics.len(),
        range: (start_t, end_t),
    });
    play(&player, &chans, &handle, o.repeat, stop);
    let s = handle.stop();
    let _ = rt.block_on(async { tokio::time::timeout(Duration::from_secs(2), s.wait()).await });
    rt.shutdown_timeout(Duration::from_millis(500));
    Ok(())
}

#[allow(clippy::disallowed_methods)]
fn now() -> std::time::Instant {
    std::time::Instant::now()
}

/// The playback loop: every 5 ms of wall time, simulated time advances by 5 ms × speed and
/// the messages up to it go out, with the clock.
fn play(
    player: &Mutex<Player>,
    chans: &[Arc<RawChannel>],
    h: &foxglove::WebSocketServerHandle,
    repeat: bool,
    stop: &dyn Fn() -> bool,
) {
    let step = Duration::from_millis(5);
    let mut last = now();
    let mut was = None;
    while !stop() {
        std::thread::sleep(step);
        let wall = now();
        let dt = wall.duration_since(last).as_secs_f64();
        last = wall;
        // Waits with no client: a connecting app starts at the beginning.
        if h.client_count() == 0 {
            continue;
        }
        let mut p = player.lock().unwrap_or_else(|e| e.into_inner());
        if p.status == PlaybackStatus::Playing {
            let to = (p.now as f64 + dt * p.speed * 1e9).min(p.end as f64) as u64;
            while let Some(m) = p.msgs.get(p.cursor).filter(|m| m.t <= to) {
                chans[m.chan].log_with_meta(&m.data, PartialMetadata::with_log_time(m.t));
                p.cursor += 1;
            }
            p.now = to;
            h.broadcast_time(to);
            if p.cursor >= p.msgs.len() {
                if repeat {
                    let s = p.start;
                    p.seek(s);
                } else {
                    p.status = PlaybackStatus::Ended;
                }
            }
        }
        let changed = was != Some(p.status);
        was = Some(p.status);
        if changed || p.did_seek {
            h.broadcast_playback_state(p.state(None));
            p.did_seek = false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse_and_non_loopback_warns() {
        assert_eq!(
            parse_addr("127.0.0.1:8765").unwrap(),
            "127.0.0.1:8765".parse().unwrap()
        );
        assert_eq!(
            parse_addr("ws://127.0.0.1:9000/").unwrap(),
            "127.0.0.1:9000".parse().unwrap()
        );
        assert_eq!(
            parse_addr("9001").unwrap(),
            "127.0.0.1:9001".parse().unwrap()
        );
        assert_eq!(
            parse_addr("[::1]:8765").unwrap(),
            "[::1]:8765".parse().unwrap()
        );
        for bad in ["", "localhost", "1.2.3.4:99999", "host name:1"] {
            assert!(parse_addr(bad).is_err(), "{bad}");
        }
        assert!(exposure_warning(&"127.0.0.1:1".parse().unwrap()).is_none());
        assert!(exposure_warning(&"[::1]:1".parse().unwrap()).is_none());
        let w = exposure_warning(&"0.0.0.0:8765".parse().unwrap()).unwrap();
        assert!(w.contains("not on loopback") && w.contains("8765"), "{w}");
        assert!(check_rate(0.0).is_err() && check_rate(f64::NAN).is_err());
        assert!(check_rate(1000.0).is_ok());
    }

    #[test]
    fn a_taken_port_is_a_clear_error() {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        let e = LiveServer::start(
            &LiveOptions {
                addr,
                rate_hz: 1000.0,
            },
            [("/plant/state", MsgKind::PlantStateMsg, true)],
        )
        .err()
        .unwrap();
        let s = e.to_string();
        assert!(s.contains(&addr.to_string()) && s.contains("in use"), "{s}");
    }

    #[test]
    fn the_player_seeks_to_the_first_message_at_or_after_the_time() {
        let msgs = (0..10)
            .map(|k| Msg {
                t: 100 + 10 * k,
                chan: 0,
                data: vec![],
            })
            .collect();
        let mut p = Player {
            msgs,
            start: 100,
            end: 190,
            status: PlaybackStatus::Ended,
            speed: 1.0,
            now: 190,
            cursor: 10,
            did_seek: false,
        };
        p.seek(135);
        assert_eq!(
            (p.now, p.cursor, p.status),
            (135, 4, PlaybackStatus::Paused)
        );
        p.seek(0);
        assert_eq!((p.now, p.cursor), (100, 0));
        p.seek(10_000);
        assert_eq!((p.now, p.cursor), (190, 9));
    }
}
