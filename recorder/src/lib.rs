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
    let coupled = s.model.kind == ModelKind::Coupled;
    let mut defl = if coupled {
        Some(Chan::new(t.subscriber::<DeflectionMsg>().map_err(tx(0))?))
    } else {
        None
    };
    let mut sensor = Chan::new(t.subscriber::<SensorMsg>().map_err(tx(0))?);
    let mut state = Chan::new(t.subscriber::<PlantStateMsg>().map_err(tx(0))?);
    let mut force = if coupled {
        Some(Chan::new(t.subscriber::<ForceMsg>().map_err(tx(0))?))
    } else {
        None
    };
    let mut volt = Chan::new(t.subscriber::<VoltageMsg>().map_err(tx(0))?);
    let mut events = Chan::new(t.subscriber::<EventMsg>().map_err(tx(0))?);
    let mut progress = t.publisher::<ProgressMsg>().map_err(tx(0))?;
    let chunk_ticks = ((ro.chunk_s / s.sim.tick_s).round() as u64).max(1);
    let mut sink = McapSink::create(&ro.out, ro.encoding, chunk_ticks).map_err(log_err)?;
    if defl.is_some() {
        sink.add_channel::<DeflectionMsg>().map_err(log_err)?;
    }
    sink.add_channel::<SensorMsg>().map_err(log_err)?;
    sink.add_channel::<PlantStateMsg>().map_err(log_err)?;
    if force.is_some() {
        sink.add_channel::<ForceMsg>().map_err(log_err)?;
    }
    sink.add_channel::<VoltageMsg>().map_err(log_err)?;
    sink.add_channel::<EventMsg>().map_err(log_err)?;
    header_records(&mut sink, s, ro)?;

    let tick_ns = s.tick_ns();
    let stop = t.stop().clone();
    let mut next: u64 = 0;
    let mut idle = Stopwatch::start();
    let mut last_wait_report = 0.0;
    let mut outcome: Result<(), NodeError> = Ok(());
    loop {
        let mut got = false;
        let polled: Result<(), TransportError> = (|| {
            if let Some(c) = defl.as_mut() {
                got |= c.poll()?;
            }
            got |= sensor.poll()?;
            got |= state.poll()?;
            if let Some(c) = force.as_mut() {
                got |= c.poll()?;
            }
            got |= volt.poll()?;
            got |= events.poll()?;
            Ok(())
        })();
        if let Err(e) = polled {
            outcome = Err(tx(next)(e));
            break;
        }
        // Write every complete tick, in channel order, then that tick's events.
        loop {
            let ready = defl.as_ref().is_none_or(|c| c.ready(next))
                && sensor.ready(next)
                && state.ready(next)
                && force.as_ref().is_none_or(|c| c.ready(next))
                && volt.ready(next);
            if !ready {
                break;
            }
            write_tick(
                &mut sink,
                &mut defl,
                &mut sensor,
                &mut state,
                &mut force,
                &mut volt,
                &mut events,
                next,
            )?;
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
        // A sample ahead of `next` on a channel whose `next` is missing means a lost sample.
        for (topic, front) in [
            (
                DeflectionMsg::TOPIC,
                defl.as_ref().and_then(|c| c.front_tick()),
            ),
            (SensorMsg::TOPIC, sensor.front_tick()),
            (PlantStateMsg::TOPIC, state.front_tick()),
            (ForceMsg::TOPIC, force.as_ref().and_then(|c| c.front_tick())),
            (VoltageMsg::TOPIC, volt.front_tick()),
        ] {
            if let Some(f) = front {
                // Each channel delivers its ticks in order: a front other than `next` means a
                // lost or repeated sample.
                if f != next {
                    outcome = Err(tx(next)(TransportError::WrongTick {
                        topic,
                        expected: next,
                        got: f,
                    }));
                }
            }
        }
        if outcome.is_err() {
            break;
        }
        let done = state.last_final.is_some_and(|f| next > f);
        if done {
            // The plant sends its last event before its last state sample.
            let _ = events.poll();
            while let Some(e) = events.q.pop_front() {
                sink.write(&e).map_err(log_err)?;
            }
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
            let _ = state.sub.sleep(Duration::from_millis(2));
        }
    }
    // Stopped or failed: keep everything received so far, in tick order.
    if outcome.is_err() {
        flush_partial(
            &mut sink,
            &mut defl,
            &mut sensor,
            &mut state,
            &mut force,
            &mut volt,
            &mut events,
        )?;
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

#[allow(clippy::too_many_arguments)]
fn write_tick<W, SD, SS, SP, SF, SV, SE>(
    sink: &mut McapSink<W>,
    defl: &mut Option<Chan<DeflectionMsg, SD>>,
    sensor: &mut Chan<SensorMsg, SS>,
    state: &mut Chan<PlantStateMsg, SP>,
    force: &mut Option<Chan<ForceMsg, SF>>,
    volt: &mut Chan<VoltageMsg, SV>,
    events: &mut Chan<EventMsg, SE>,
    k: u64,
) -> Result<(), NodeError>
where
    W: std::io::Write + std::io::Seek,
    SD: Receive<DeflectionMsg>,
    SS: Receive<SensorMsg>,
    SP: Receive<PlantStateMsg>,
    SF: Receive<ForceMsg>,
    SV: Receive<VoltageMsg>,
    SE: Receive<EventMsg>,
{
    if let Some(c) = defl.as_mut() {
        if let Some(m) = c.q.pop_front() {
            sink.write(&m).map_err(log_err)?;
        }
    }
    if let Some(m) = sensor.q.pop_front() {
        sink.write(&m).map_err(log_err)?;
    }
    if let Some(m) = state.q.pop_front() {
        sink.write(&m).map_err(log_err)?;
    }
    if let Some(c) = force.as_mut() {
        if let Some(m) = c.q.pop_front() {
            sink.write(&m).map_err(log_err)?;
        }
    }
    if let Some(m) = volt.q.pop_front() {
        sink.write(&m).map_err(log_err)?;
    }
    while events.q.front().is_some_and(|e| e.header.tick <= k) {
        if let Some(e) = events.q.pop_front() {
            sink.write(&e).map_err(log_err)?;
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn flush_partial<W, SD, SS, SP, SF, SV, SE>(
    sink: &mut McapSink<W>,
    defl: &mut Option<Chan<DeflectionMsg, SD>>,
    sensor: &mut Chan<SensorMsg, SS>,
    state: &mut Chan<PlantStateMsg, SP>,
    force: &mut Option<Chan<ForceMsg, SF>>,
    volt: &mut Chan<VoltageMsg, SV>,
    events: &mut Chan<EventMsg, SE>,
) -> Result<(), NodeError>
where
    W: std::io::Write + std::io::Seek,
    SD: Receive<DeflectionMsg>,
    SS: Receive<SensorMsg>,
    SP: Receive<PlantStateMsg>,
    SF: Receive<ForceMsg>,
    SV: Receive<VoltageMsg>,
    SE: Receive<EventMsg>,
{
    let _ = defl.as_mut().map(|c| c.poll());
    let _ = sensor.poll();
    let _ = state.poll();
    let _ = force.as_mut().map(|c| c.poll());
    let _ = volt.poll();
    let _ = events.poll();
    let max_tick = [
        defl.as_ref()
            .and_then(|c| c.q.back().map(|m| m.header.tick)),
        sensor.q.back().map(|m| m.header.tick),
        state.q.back().map(|m| m.header.tick),
        force
            .as_ref()
            .and_then(|c| c.q.back().map(|m| m.header.tick)),
        volt.q.back().map(|m| m.header.tick),
    ]
    .into_iter()
    .flatten()
    .max();
    let Some(max_tick) = max_tick else {
        while let Some(e) = events.q.pop_front() {
            sink.write(&e).map_err(log_err)?;
        }
        return Ok(());
    };
    let start = [
        defl.as_ref().and_then(|c| c.front_tick()),
        sensor.front_tick(),
        state.front_tick(),
        force.as_ref().and_then(|c| c.front_tick()),
        volt.front_tick(),
    ]
    .into_iter()
    .flatten()
    .min()
    .unwrap_or(0);
    for k in start..=max_tick {
        macro_rules! take {
            ($c:expr) => {
                if $c.ready(k) {
                    if let Some(m) = $c.q.pop_front() {
                        sink.write(&m).map_err(log_err)?;
                    }
                }
            };
        }
        if let Some(c) = defl.as_mut() {
            take!(c);
        }
        take!(sensor);
        take!(state);
        if let Some(c) = force.as_mut() {
            take!(c);
        }
        take!(volt);
        while events.q.front().is_some_and(|e| e.header.tick <= k) {
            if let Some(e) = events.q.pop_front() {
                sink.write(&e).map_err(log_err)?;
            }
        }
    }
    while let Some(e) = events.q.pop_front() {
        sink.write(&e).map_err(log_err)?;
    }
    Ok(())
}

/// Reads the scenario file text for the attachment.
pub fn scenario_text(path: Option<&Path>) -> Option<String> {
    path.and_then(|p| std::fs::read_to_string(p).ok())
}
