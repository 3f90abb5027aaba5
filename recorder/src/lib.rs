//! The recorder node: a sink over every channel of the run's graph. It writes every sample
//! to MCAP — losslessly (its subscriptions back-pressure the run rather than drop) and in a
//! fixed order (tick by tick, channels in the graph's recording order, events after the
//! per-tick channels), so the same scenario gives the same bytes of payload whatever the
//! scheduling. Chunks are sized to `chunk_s` of simulated time: a killed recorder loses at
//! most that much.
//!
//! End of the run: the last tick L is the earliest FINAL tick on any per-tick channel; once
//! every per-tick channel has delivered tick L the recorder drains the events, closes the
//! file, sends its final report (the acknowledgement the nodes wait for) and stays until no
//! publisher is left on any recorded topic.

use emslev_cosim::codec::Encoding;
use emslev_cosim::graph::Graph;
use emslev_cosim::log::McapSink;
use emslev_cosim::msg::{AnyMsg, Header, Stamped, RECORDER_NODE};
use emslev_cosim::node::{
    await_producers_gone, report, NodeError, NodeOptions, NodeReport, LINGER_TIMEOUT,
    PROGRESS_EVERY,
};
use emslev_cosim::pacing::Stopwatch;
use emslev_cosim::runner::STOP_DRAIN;
use emslev_cosim::transport::{any_subscriber, AnySub, Receive, Transport, TransportError};
use emslev_cosim::Scenario;
use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Fewer ticks than this written in one round: the recorder has caught up and pauses.
const BATCH_TICKS: u64 = 256;

/// Ticks written between two `sched_yield`s of a catching-up recorder. The kernel here does
/// not preempt (`PREEMPT_NONE`, 250 Hz): a recorder writing a backlog of thousands of ticks
/// holds its core for milliseconds, and a lockstep node that yielded to it waits that long.
/// 32 ticks are ~0.1 ms of writing.
const YIELD_EVERY_TICKS: u64 = 32;

/// Recorder settings.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// Output file.
    pub out: PathBuf,
    /// The private file the record is written to until it is complete (renamed to `out`).
    pub part: Option<PathBuf>,
    /// Payload encoding.
    pub encoding: Encoding,
    /// Chunk compression.
    pub compression: emslev_cosim::log::Compression,
    /// Simulated time per chunk  [s].
    pub chunk_s: f64,
    /// Run id for the metadata.
    pub run_id: String,
    /// The scenario file as given (attached verbatim), if any.
    pub scenario_text: Option<String>,
    /// Also serve the channels live (Foxglove WebSocket), decimated.
    pub live: Option<emslev_cosim::live::LiveOptions>,
}

/// Where the recorder's samples go: the record, every one; the live view, if any, what it
/// takes of them.
struct Out<W: std::io::Write + std::io::Seek> {
    sink: McapSink<W>,
    live: Option<emslev_cosim::live::LiveServer>,
}

impl<W: std::io::Write + std::io::Seek> Out<W> {
    fn write(&mut self, i: usize, m: &AnyMsg) -> Result<(), NodeError> {
        self.sink.write(i, m).map_err(log_err)?;
        if let Some(l) = &mut self.live {
            l.offer(i, m);
        }
        Ok(())
    }
}

/// One recorded channel: its subscription and what arrived but is not written yet.
struct Chan {
    sub: AnySub,
    q: VecDeque<AnyMsg>,
    per_tick: bool,
    last_final: Option<u64>,
}

impl Chan {
    fn poll(&mut self) -> Result<bool, TransportError> {
        let mut got = false;
        while let Some(m) = self.sub.try_recv()? {
            if self.per_tick && m.header().is_final() {
                self.last_final = Some(m.header().tick);
            }
            self.q.push_back(m);
            got = true;
        }
        Ok(got)
    }

    fn front_tick(&self) -> Option<u64> {
        self.q.front().map(|m| m.header().tick)
    }

    fn back_tick(&self) -> Option<u64> {
        self.q.back().map(|m| m.header().tick)
    }
}

fn log_err(e: emslev_cosim::log::LogError) -> NodeError {
    NodeError::Log {
        node: "recorder".into(),
        source: e,
    }
}

fn tx(k: u64) -> impl Fn(TransportError) -> NodeError {
    move |source| NodeError::Transport {
        node: "recorder".into(),
        tick: k,
        source,
    }
}

/// Writes the metadata records and the scenario attachment.
fn header_records<W: std::io::Write + std::io::Seek>(
    sink: &mut McapSink<W>,
    s: &Scenario,
    g: &Graph,
    ro: &RecorderOptions,
) -> Result<(), NodeError> {
    let toml = s.to_toml();
    sink.metadata(
        "scenario",
        BTreeMap::from([("toml".to_string(), toml.clone())]),
    )
    .map_err(log_err)?;
    sink.metadata(
        "run",
        BTreeMap::from([
            ("run_id".to_string(), ro.run_id.clone()),
            (
                "emslev_version".to_string(),
                env!("CARGO_PKG_VERSION").to_string(),
            ),
            ("model".to_string(), s.model.kind.name().to_string()),
            ("tick_s".to_string(), format!("{}", s.sim.tick_s)),
            ("tick_ns".to_string(), s.tick_ns().to_string()),
            ("last_tick".to_string(), s.ticks().to_string()),
            ("seed".to_string(), s.sim.seed.to_string()),
            (
                "encoding".to_string(),
                ro.encoding.message_encoding().to_string(),
            ),
            (
                "blocks".to_string(),
                g.blocks
                    .iter()
                    .map(|b| format!("{}:{}", b.name, b.kind))
                    .collect::<Vec<_>>()
                    .join(" "),
            ),
            (
                "time".to_string(),
                "log_time = simulated time in ns from 0".to_string(),
            ),
        ]),
    )
    .map_err(log_err)?;
    let mut lat = BTreeMap::from([
        ("plan".to_string(), g.describe_latency(s.sim.tick_s)),
        (
            "loop_delay_s".to_string(),
            format!("{}", (g.loop_delay_ticks() as f64 + 0.5) * s.sim.tick_s),
        ),
    ]);
    for (block, port) in g.links() {
        let p = port.link;
        // The thesis graph's four links keep their scenario names; any other link is named
        // by consumer and topic.
        let key = emslev_cosim::latency::Link::ALL
            .iter()
            .find(|l| l.endpoint() == (block.name.as_str(), port.topic.as_str()))
            .map_or_else(
                || format!("{}<{}", block.name, port.topic),
                |l| l.name().to_string(),
            );
        lat.insert(format!("{key}_delay_ticks"), p.delay_ticks.to_string());
        lat.insert(format!("{key}_jitter_ticks"), p.jitter_ticks.to_string());
        lat.insert(format!("{key}_drop"), p.drop_probability.to_string());
        if p.noise_m > 0.0 || key == "sensor" {
            lat.insert(format!("{key}_noise_m"), p.noise_m.to_string());
        }
    }
    sink.metadata("latency", lat).map_err(log_err)?;
    let text = ro.scenario_text.clone().unwrap_or(toml);
    sink.attach("scenario.toml", "application/toml", text.as_bytes())
        .map_err(log_err)
}

/// The recorder binary's body: [`run`] with these options over the node's transport.
pub struct Body<'a>(pub &'a RecorderOptions);

impl emslev_cosim::node::NodeBody for Body<'_> {
    fn run<T: Transport>(
        self,
        t: &T,
        s: &Scenario,
        g: &Graph,
        _members: &[usize],
        o: &NodeOptions,
    ) -> Result<NodeReport, NodeError> {
        run(t, s, g, o, self.0)
    }
}

/// Records a run until every per-tick channel delivered the run's last tick (or a stop), then
/// closes the file and acknowledges. On a stop it writes everything received so far.
pub fn run<T: Transport>(
    t: &T,
    s: &Scenario,
    g: &Graph,
    o: &NodeOptions,
    ro: &RecorderOptions,
) -> Result<NodeReport, NodeError> {
    let mut ch: Vec<Chan> = Vec::new();
    for c in &g.channels {
        ch.push(Chan {
            sub: any_subscriber(t, &c.topic, c.kind).map_err(tx(0))?,
            q: VecDeque::new(),
            per_tick: c.per_tick,
            last_final: None,
        });
    }
    let mut progress = t
        .publisher(&emslev_cosim::msg::progress_topic())
        .map_err(tx(0))?;
    // The nodes' reports, read after a stop: which have sent their last sample.
    let mut progress_in = t
        .subscriber(&emslev_cosim::msg::progress_topic())
        .map_err(tx(0))?;
    let mut finished: std::collections::HashSet<u64> = std::collections::HashSet::new();
    let mut drain_since: Option<Stopwatch> = None;
    let per_tick = ch.iter().filter(|c| c.per_tick).count().max(1) as u64;
    let chunk_ticks = ((ro.chunk_s / s.sim.tick_s).round() as u64).max(1);
    let mut sink = McapSink::create_record(
        &ro.out,
        ro.part.as_deref(),
        (ro.encoding, ro.compression),
        chunk_ticks * per_tick,
    )
    .map_err(log_err)?;
    for c in &g.channels {
        sink.add_channel(&c.topic, c.kind).map_err(log_err)?;
    }
    header_records(&mut sink, s, g, ro)?;
    let live = match &ro.live {
        None => None,
        Some(lo) => {
            let l = emslev_cosim::live::LiveServer::start(
                lo,
                g.channels
                    .iter()
                    .map(|c| (c.topic.as_str(), c.kind, c.per_tick)),
            )
            .map_err(|source| NodeError::Live {
                node: "recorder".into(),
                source,
            })?;
            emslev_sys::errln!(
                "recorder: live view on ws://{} ({} channels, {} samples per channel per \
                 simulated second; Foxglove: Open connection → Foxglove WebSocket)",
                l.addr(),
                g.channels.len(),
                lo.rate_hz
            );
            Some(l)
        }
    };
    let mut sink = Out { sink, live };

    let tick_ns = s.tick_ns();
    let stop = t.stop().clone();
    let mut next: u64 = 0;
    let mut idle = Stopwatch::start();
    let mut last_wait_report = 0.0;
    let mut outcome: Result<(), NodeError> = Ok(());
    loop {
        let mut got = false;
        for c in ch.iter_mut() {
            match c.poll() {
                Ok(g) => got |= g,
                Err(e) => {
                    outcome = Err(tx(next)(e));
                    break;
                }
            }
        }
        if outcome.is_err() {
            break;
        }
        // Write every complete tick, in channel order, then that tick's events.
        let round_start = next;
        while ch
            .iter()
            .filter(|c| c.per_tick)
            .all(|c| c.front_tick() == Some(next))
        {
            write_tick(&mut ch, &mut sink, next)?;
            if next.is_multiple_of(PROGRESS_EVERY) {
                report(
                    &mut progress,
                    RECORDER_NODE,
                    Header::new(next, tick_ns, false),
                    0,
                    sink.sink.written,
                );
            }
            next += 1;
            if next.is_multiple_of(YIELD_EVERY_TICKS) {
                std::thread::yield_now();
            }
        }
        if let Err(e) = check_order(&ch, g, next) {
            outcome = Err(tx(next)(e));
            break;
        }
        let end = ch.iter().filter_map(|c| c.last_final).min();
        if end.is_some_and(|l| next > l) {
            // Every producer sends its events of a tick before its later samples of that
            // tick: one more poll takes the last ones.
            for c in ch.iter_mut().filter(|c| !c.per_tick) {
                let _ = c.poll();
            }
            drain_events(&mut ch, &mut sink)?;
            break;
        }
        if stop.is_set() {
            // Stopped: keep every sample the nodes sent. Each stopped node says so on
            // /progress (FINAL) after its last sample and waits for this recorder to close the
            // record; write until every producer has said it (or left), at most STOP_DRAIN.
            let clock = drain_since.get_or_insert_with(Stopwatch::start);
            while let Ok(Some(p)) = progress_in.try_recv() {
                if p.header.is_final() {
                    finished.insert(p.node);
                }
            }
            let all_in = ch.iter().zip(&g.channels).all(|(c, spec)| {
                finished.contains(&(spec.producer.0 as u64)) || c.sub.publishers() == 0
            });
            if all_in || clock.elapsed_s() > STOP_DRAIN.as_secs_f64() {
                outcome = Err(tx(next)(TransportError::Stopped));
                break;
            }
            if !got {
                std::thread::sleep(Duration::from_micros(200));
            }
            continue;
        }
        if got {
            idle = Stopwatch::start();
            last_wait_report = 0.0;
            // The recorder is a throughput consumer: when it has caught up, let the lockstep
            // nodes have the cores for a while and take a batch next time (its queues hold
            // 8192 ticks; the credit window keeps the nodes within 4096).
            if next - round_start < BATCH_TICKS {
                pause(o.strategy, Duration::from_micros(300));
            }
        } else {
            let waited = idle.elapsed_s();
            if waited - last_wait_report > 1.0 {
                last_wait_report = waited;
                let mut h = Header::new(next, tick_ns, false);
                h.flags |= Header::WAITING;
                report(&mut progress, RECORDER_NODE, h, 0, sink.sink.written);
            }
            if waited > o.input_timeout.as_secs_f64() {
                let waiting = ch
                    .iter()
                    .find(|c| c.per_tick && c.front_tick() != Some(next))
                    .map_or("", |c| c.sub.topic())
                    .to_string();
                outcome = Err(tx(next)(TransportError::Timeout {
                    topic: waiting,
                    tick: next,
                    timeout_s: o.input_timeout.as_secs_f64(),
                }));
                break;
            }
            if let Some(c) = ch.iter_mut().find(|c| c.per_tick) {
                let _ = c.sub.sleep(Duration::from_millis(2));
            }
        }
    }
    // Stopped or failed: keep everything received so far, in tick order (the tick in flight
    // may be partial).
    if outcome.is_err() {
        for c in ch.iter_mut() {
            let _ = c.poll();
        }
        let first = ch
            .iter()
            .filter(|c| c.per_tick)
            .filter_map(Chan::front_tick)
            .min();
        let last = ch
            .iter()
            .filter(|c| c.per_tick)
            .filter_map(Chan::back_tick)
            .max();
        if let (Some(first), Some(last)) = (first, last) {
            for k in first..=last {
                write_tick(&mut ch, &mut sink, k)?;
            }
            next = next.max(last + 1);
        }
        drain_events(&mut ch, &mut sink)?;
    }
    let complete = outcome.is_ok();
    let Out { mut sink, live } = sink;
    sink.metadata(
        "result",
        BTreeMap::from([
            ("complete".to_string(), complete.to_string()),
            ("written".to_string(), sink.written.to_string()),
            ("ticks_written".to_string(), next.to_string()),
            (
                "error".to_string(),
                outcome
                    .as_ref()
                    .err()
                    .map(|e| e.to_string())
                    .unwrap_or_default(),
            ),
        ]),
    )
    .map_err(log_err)?;
    let written = sink.written;
    sink.finish().map_err(log_err)?;
    // The acknowledgement: every node waits for it before it lets its ports go, and the
    // recorder stays until they have (its report would vanish with its publisher).
    report(
        &mut progress,
        RECORDER_NODE,
        Header::new(next.saturating_sub(1), tick_ns, true),
        0,
        written,
    );
    // The live view ends with the run (its clients see the connection close).
    if let Some(l) = live {
        l.stop();
    }
    let subs: Vec<&dyn Receive<AnyMsg>> = ch.iter().map(|c| c.sub.as_ref()).collect();
    await_producers_gone(&subs, &stop, LINGER_TIMEOUT);
    outcome.map(|_| NodeReport {
        last_tick: next.saturating_sub(1),
        overruns: 0,
        written,
    })
}

/// Writes the samples of tick k that are there, in channel order, then its events.
fn write_tick<W: std::io::Write + std::io::Seek>(
    ch: &mut [Chan],
    sink: &mut Out<W>,
    k: u64,
) -> Result<(), NodeError> {
    for (i, c) in ch.iter_mut().enumerate() {
        if c.per_tick && c.front_tick() == Some(k) {
            if let Some(m) = c.q.pop_front() {
                sink.write(i, &m)?;
            }
        }
    }
    for (i, c) in ch.iter_mut().enumerate() {
        if !c.per_tick {
            while c.front_tick().is_some_and(|t| t <= k) {
                if let Some(m) = c.q.pop_front() {
                    sink.write(i, &m)?;
                }
            }
        }
    }
    Ok(())
}

fn drain_events<W: std::io::Write + std::io::Seek>(
    ch: &mut [Chan],
    sink: &mut Out<W>,
) -> Result<(), NodeError> {
    for (i, c) in ch.iter_mut().enumerate() {
        if !c.per_tick {
            while let Some(m) = c.q.pop_front() {
                sink.write(i, &m)?;
            }
        }
    }
    Ok(())
}

/// Each channel delivers its ticks in order: a front other than `next` means a lost or
/// repeated sample.
fn check_order(ch: &[Chan], g: &Graph, next: u64) -> Result<(), TransportError> {
    for (c, spec) in ch.iter().zip(&g.channels) {
        if let Some(f) = c.front_tick().filter(|f| c.per_tick && *f != next) {
            return Err(TransportError::WrongTick {
                topic: spec.topic.clone(),
                expected: next,
                got: f,
            });
        }
    }
    Ok(())
}

/// Gives the cores to the lockstep nodes for a while. When the nodes poll (`yield:…`, `busy`)
/// they keep both cores busy and the recorder sleeps; when they sleep on every wake-up
/// (`sleep`) the cores idle between hops, and a sleeping recorder would let an idle vCPU halt —
/// its wake-up then slows every hop (measured: 15 600 → 8 600 ticks/s coupled) — so the
/// recorder yields instead, keeping a core awake.
fn pause(strategy: emslev_cosim::transport::WaitStrategy, d: Duration) {
    if strategy == emslev_cosim::transport::WaitStrategy::Sleep {
        let mut t = Stopwatch::start();
        while t.elapsed_s() < d.as_secs_f64() {
            std::thread::yield_now();
        }
    } else {
        std::thread::sleep(d);
    }
}

/// Reads the scenario file text for the attachment (a regular file within a scenario's size).
pub fn scenario_text(path: Option<&Path>) -> Result<Option<String>, emslev_sys::FileError> {
    path.map(|p| emslev_sys::read::read_text(p, emslev_sys::Kind::ATTACHMENT))
        .transpose()
}

/// Recorder node of an emslev co-simulation: subscribes to every channel of the scenario's
/// graph (for the thesis's models /track/deflection, /plant/sensor, /plant/force, /events,
/// /plant/state, /controller/voltage) and writes them, losslessly, to an MCAP file (open it in
/// Foxglove; `cdr` channels decode there and in ROS 2 tools). (The binary's command line, here
/// so that tests enumerate its arguments.)
#[derive(Debug, clap::Parser)]
#[command(name = "recorder", version)]
pub struct Cli {
    #[command(flatten)]
    pub node: emslev_cosim::node::NodeArgs,
    /// Output MCAP file.
    #[arg(long, value_name = "FILE", default_value = "run.mcap")]
    pub out: emslev_sys::OutFile,
    /// Payload encoding: cdr (ros2msg schemas; Foxglove, ROS 2, mcap-ros2-support) or bincode.
    #[arg(long, default_value = "cdr")]
    pub encoding: emslev_cosim::codec::Encoding,
    /// Chunk compression: lz4 (the least cost to the lockstep nodes: 0.73× their rate without
    /// a recorder vs 0.64× for zstd, coupled), zstd (files ~35 % smaller) or none (files ~3×
    /// the lz4 size, no faster).
    #[arg(long, default_value = "lz4")]
    pub compression: emslev_cosim::log::Compression,
    /// File to attach as `scenario.toml` (default: the --scenario file).
    #[arg(long, value_name = "FILE")]
    pub attach: Option<emslev_sys::InFile>,
    /// The private file to write until the record is complete, then renamed to --out
    /// (`emslev run` makes it; by default one is made beside --out). Internal: the launcher's.
    #[arg(long, value_name = "FILE", hide = true)]
    pub part: Option<PathBuf>,
    /// Simulated time per MCAP chunk [s]: a killed recorder loses at most this much.
    #[arg(long, default_value_t = 0.1)]
    pub chunk_s: f64,
    /// Also serve the run live to Foxglove (WebSocket protocol) on this address: same topics,
    /// schemas and encoding as the record, decimated to --live-rate-hz, simulated time as the
    /// clock. A port alone means loopback; 0 picks a free port.
    #[arg(long, value_name = "ADDR")]
    pub live: Option<String>,
    /// Live view: samples per channel per second of simulated time (the record stays complete).
    #[arg(long, default_value_t = emslev_cosim::live::DEFAULT_RATE_HZ, value_name = "HZ")]
    pub live_rate_hz: f64,
}
