//! The recorder node: subscribes to every topic of a run and writes every sample to MCAP —
//! losslessly (its subscriptions back-pressure the run rather than drop) and in a fixed order
//! (tick by tick, channels in `msg::TOPICS` order), so the same scenario gives the same bytes
//! of payload whatever the scheduling. Chunks are sized to `chunk_s` of simulated time: a
//! killed recorder loses at most that much.

use emslev_core::codec::Encoding;
use emslev_core::log::McapSink;
use emslev_core::msg::{
    DeflectionMsg, EventMsg, ForceMsg, Header, Message, PlantStateMsg, ProgressMsg, SensorMsg,
    VoltageMsg,
};
use emslev_core::node::{report, NodeError, NodeOptions, NodeReport, Role, PROGRESS_EVERY};
use emslev_core::pacing::Stopwatch;
use emslev_core::transport::{Receive, Transport, TransportError};
use emslev_core::{ModelKind, Scenario};
use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Recorder settings.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// Output file.
    pub out: PathBuf,
    /// Payload encoding.
    pub encoding: Encoding,
    /// Simulated time per chunk  [s].
    pub chunk_s: f64,
    /// Run id for the metadata.
    pub run_id: String,
    /// The scenario file as given (attached verbatim), if any.
    pub scenario_text: Option<String>,
}

struct Chan<M: Message, S: Receive<M>> {
    sub: S,
    q: VecDeque<M>,
    last_final: Option<u64>,
}

impl<M: Message, S: Receive<M>> Chan<M, S> {
    fn new(sub: S) -> Self {
        Self {
            sub,
            q: VecDeque::new(),
            last_final: None,
        }
    }

    fn poll(&mut self) -> Result<bool, TransportError> {
        let mut got = false;
        while let Some(m) = self.sub.try_recv()? {
            if m.header().is_final() {
                self.last_final = Some(m.header().tick);
            }
            self.q.push_back(m);
            got = true;
        }
        Ok(got)
    }

    fn ready(&self, k: u64) -> bool {
        self.q.front().is_some_and(|m| m.header().tick == k)
    }

    fn front_tick(&self) -> Option<u64> {
        self.q.front().map(|m| m.header().tick)
    }

    fn back_tick(&self) -> Option<u64> {
        self.q.back().map(|m| m.header().tick)
    }
}

fn log_err(e: emslev_core::log::LogError) -> NodeError {
    NodeError::Log {
        role: Role::Recorder.name(),
        source: e,
    }
}

fn tx(k: u64) -> impl Fn(TransportError) -> NodeError {
    emslev_core::node::at(Role::Recorder, k)
}

/// Writes the metadata records and the scenario attachment.
fn header_records<W: std::io::Write + std::io::Seek>(
    sink: &mut McapSink<W>,
    s: &Scenario,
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
                "time".to_string(),
                "log_time = simulated time in ns from 0".to_string(),
            ),
        ]),
    )
    .map_err(log_err)?;
    let plan = emslev_core::latency::LatencyPlan::of(s);
    let mut lat = BTreeMap::from([
        ("plan".to_string(), plan.describe(s.sim.tick_s)),
        (
            "loop_delay_s".to_string(),
            format!("{}", plan.loop_delay_s(s.sim.tick_s)),
        ),
    ]);
    for l in emslev_core::latency::Link::ALL {
        let p = plan.link(l);
        lat.insert(
            format!("{}_delay_ticks", l.name()),
            p.delay_ticks.to_string(),
        );
        lat.insert(
            format!("{}_jitter_ticks", l.name()),
            p.jitter_ticks.to_string(),
        );
        lat.insert(format!("{}_drop", l.name()), p.drop_probability.to_string());
    }
    lat.insert(
        "sensor_noise_m".to_string(),
        plan.sensor.noise_m.to_string(),
    );
    sink.metadata("latency", lat).map_err(log_err)?;
    let text = ro.scenario_text.clone().unwrap_or(toml);
    sink.attach("scenario.toml", "application/toml", text.as_bytes())
        .map_err(log_err)
}

/// Records a run until every channel delivered its FINAL sample (or a stop), then closes the
/// file. On stop it writes everything received so far.
pub fn run<T: Transport>(
    t: &T,
    s: &Scenario,
    o: &NodeOptions,
    ro: &RecorderOptions,
) -> Result<NodeReport, NodeError> {
    let mut ch = Channels::new(t, s.model.kind == ModelKind::Coupled).map_err(tx(0))?;
    let mut progress = t.publisher::<ProgressMsg>().map_err(tx(0))?;
    let chunk_ticks = ((ro.chunk_s / s.sim.tick_s).round() as u64).max(1);
    let mut sink = McapSink::create(&ro.out, ro.encoding, chunk_ticks).map_err(log_err)?;
    ch.declare(&mut sink)?;
    header_records(&mut sink, s, ro)?;

    let tick_ns = s.tick_ns();
    let stop = t.stop().clone();
    let mut next: u64 = 0;
    let mut idle = Stopwatch::start();
    let mut last_wait_report = 0.0;
    let mut outcome: Result<(), NodeError> = Ok(());
    loop {
        let got = match ch.poll() {
            Ok(g) => g,
            Err(e) => {
                outcome = Err(tx(next)(e));
                break;
            }
        };
        // Write every complete tick, in channel order, then that tick's events.
        while ch.complete(next) {
            ch.write_tick(&mut sink, next)?;
            if next.is_multiple_of(PROGRESS_EVERY) {
                report(
                    &mut progress,
                    Role::Recorder,
                    Header::new(next, tick_ns, false),
                    0,
                    sink.written,
                );
            }
            next += 1;
        }
        if let Err(e) = ch.check_order(next) {
            outcome = Err(tx(next)(e));
            break;
        }
        if ch.state.last_final.is_some_and(|f| next > f) {
            // The plant sends its last event before its last state sample.
            let _ = ch.events.poll();
            ch.drain_events(&mut sink)?;
            break;
        }
        if stop.is_set() {
            outcome = Err(tx(next)(TransportError::Stopped));
            break;
        }
        if got {
            idle = Stopwatch::start();
            last_wait_report = 0.0;
        } else {
            let waited = idle.elapsed_s();
            if waited - last_wait_report > 1.0 {
                last_wait_report = waited;
                let mut h = Header::new(next, tick_ns, false);
                h.flags |= Header::WAITING;
                report(&mut progress, Role::Recorder, h, 0, sink.written);
            }
            if waited > o.input_timeout.as_secs_f64() {
                outcome = Err(tx(next)(TransportError::Timeout {
                    topic: PlantStateMsg::TOPIC,
                    tick: next,
                    timeout_s: o.input_timeout.as_secs_f64(),
                }));
                break;
            }
            let _ = ch.state.sub.sleep(Duration::from_millis(2));
        }
    }
    // Stopped or failed: keep everything received so far, in tick order (the tick in flight
    // may be partial).
    if outcome.is_err() {
        let _ = ch.poll();
        if let Some((first, last)) = ch.span() {
            for k in first..=last {
                ch.write_tick(&mut sink, k)?;
            }
        }
        ch.drain_events(&mut sink)?;
    }
    let complete = outcome.is_ok();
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
    // iceoryx2 drops samples a subscriber has not taken when their publisher goes away: repeat
    // the final report for a moment so that lingering nodes and the launcher see it.
    for _ in 0..25 {
        report(
            &mut progress,
            Role::Recorder,
            Header::new(next.saturating_sub(1), tick_ns, true),
            0,
            written,
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    outcome.map(|_| NodeReport {
        last_tick: next.saturating_sub(1),
        overruns: 0,
        written,
    })
}

/// The recorder's subscriptions, in recording order (`msg::TOPICS`); deflection and force
/// only for the coupled model.
struct Channels<T: Transport> {
    defl: Option<Chan<DeflectionMsg, T::Sub<DeflectionMsg>>>,
    sensor: Chan<SensorMsg, T::Sub<SensorMsg>>,
    state: Chan<PlantStateMsg, T::Sub<PlantStateMsg>>,
    force: Option<Chan<ForceMsg, T::Sub<ForceMsg>>>,
    volt: Chan<VoltageMsg, T::Sub<VoltageMsg>>,
    events: Chan<EventMsg, T::Sub<EventMsg>>,
}

/// Writes the front sample of a channel if it belongs to tick k.
fn write_front<M: Message, S: Receive<M>, W: std::io::Write + std::io::Seek>(
    c: &mut Chan<M, S>,
    sink: &mut McapSink<W>,
    k: u64,
) -> Result<(), NodeError> {
    if c.ready(k) {
        if let Some(m) = c.q.pop_front() {
            sink.write(&m).map_err(log_err)?;
        }
    }
    Ok(())
}

impl<T: Transport> Channels<T> {
    fn new(t: &T, coupled: bool) -> Result<Self, TransportError> {
        Ok(Self {
            defl: coupled.then(|| t.subscriber().map(Chan::new)).transpose()?,
            sensor: Chan::new(t.subscriber()?),
            state: Chan::new(t.subscriber()?),
            force: coupled.then(|| t.subscriber().map(Chan::new)).transpose()?,
            volt: Chan::new(t.subscriber()?),
            events: Chan::new(t.subscriber()?),
        })
    }

    fn declare<W: std::io::Write + std::io::Seek>(
        &self,
        sink: &mut McapSink<W>,
    ) -> Result<(), NodeError> {
        if self.defl.is_some() {
            sink.add_channel::<DeflectionMsg>().map_err(log_err)?;
        }
        sink.add_channel::<SensorMsg>().map_err(log_err)?;
        sink.add_channel::<PlantStateMsg>().map_err(log_err)?;
        if self.force.is_some() {
            sink.add_channel::<ForceMsg>().map_err(log_err)?;
        }
        sink.add_channel::<VoltageMsg>().map_err(log_err)?;
        sink.add_channel::<EventMsg>().map_err(log_err)
    }

    /// Takes everything that arrived; whether anything did.
    fn poll(&mut self) -> Result<bool, TransportError> {
        let mut got = false;
        if let Some(c) = self.defl.as_mut() {
            got |= c.poll()?;
        }
        got |= self.sensor.poll()?;
        got |= self.state.poll()?;
        if let Some(c) = self.force.as_mut() {
            got |= c.poll()?;
        }
        got |= self.volt.poll()?;
        got |= self.events.poll()?;
        Ok(got)
    }

    /// Every per-tick channel holds its sample of tick k.
    fn complete(&self, k: u64) -> bool {
        self.defl.as_ref().is_none_or(|c| c.ready(k))
            && self.sensor.ready(k)
            && self.state.ready(k)
            && self.force.as_ref().is_none_or(|c| c.ready(k))
            && self.volt.ready(k)
    }

    /// Writes the samples of tick k that are there, in channel order, then its events.
    fn write_tick<W: std::io::Write + std::io::Seek>(
        &mut self,
        sink: &mut McapSink<W>,
        k: u64,
    ) -> Result<(), NodeError> {
        if let Some(c) = self.defl.as_mut() {
            write_front(c, sink, k)?;
        }
        write_front(&mut self.sensor, sink, k)?;
        write_front(&mut self.state, sink, k)?;
        if let Some(c) = self.force.as_mut() {
            write_front(c, sink, k)?;
        }
        write_front(&mut self.volt, sink, k)?;
        while self.events.q.front().is_some_and(|e| e.header.tick <= k) {
            if let Some(e) = self.events.q.pop_front() {
                sink.write(&e).map_err(log_err)?;
            }
        }
        Ok(())
    }

    fn drain_events<W: std::io::Write + std::io::Seek>(
        &mut self,
        sink: &mut McapSink<W>,
    ) -> Result<(), NodeError> {
        while let Some(e) = self.events.q.pop_front() {
            sink.write(&e).map_err(log_err)?;
        }
        Ok(())
    }

    /// (topic, front tick) of every per-tick channel.
    fn fronts(&self) -> [(&'static str, Option<u64>); 5] {
        [
            (
                DeflectionMsg::TOPIC,
                self.defl.as_ref().and_then(|c| c.front_tick()),
            ),
            (SensorMsg::TOPIC, self.sensor.front_tick()),
            (PlantStateMsg::TOPIC, self.state.front_tick()),
            (
                ForceMsg::TOPIC,
                self.force.as_ref().and_then(|c| c.front_tick()),
            ),
            (VoltageMsg::TOPIC, self.volt.front_tick()),
        ]
    }

    /// Each channel delivers its ticks in order: a front other than `next` means a lost or
    /// repeated sample.
    fn check_order(&self, next: u64) -> Result<(), TransportError> {
        for (topic, front) in self.fronts() {
            if let Some(f) = front.filter(|f| *f != next) {
                return Err(TransportError::WrongTick {
                    topic,
                    expected: next,
                    got: f,
                });
            }
        }
        Ok(())
    }

    /// First and last tick buffered on any per-tick channel.
    fn span(&self) -> Option<(u64, u64)> {
        let first = self.fronts().iter().filter_map(|f| f.1).min()?;
        let last = [
            self.defl.as_ref().and_then(|c| c.back_tick()),
            self.sensor.back_tick(),
            self.state.back_tick(),
            self.force.as_ref().and_then(|c| c.back_tick()),
            self.volt.back_tick(),
        ]
        .into_iter()
        .flatten()
        .max()?;
        Some((first, last))
    }
}

/// Reads the scenario file text for the attachment.
pub fn scenario_text(path: Option<&Path>) -> Option<String> {
    path.and_then(|p| std::fs::read_to_string(p).ok())
}
