//! Replay of recorded runs: summary, recovery of a file cut short, CSV export, re-driving one
//! node on its recorded inputs (open loop) and comparing its outputs bit for bit, and
//! re-simulation comparison.

use crate::control::ControllerStep;
use crate::latency::{noisy, DelayLine, LatencyPlan};
use crate::log::{LogError, McapSink, Recording};
use crate::model::{SensorSample, TrackStep};
use crate::msg::PlantStateMsg;
use crate::msg::{
    DeflectionMsg, EventKindCode, EventMsg, ForceMsg, Message, SensorMsg, VoltageMsg,
};
use crate::sim::{summarize, Engine, Event, EventKind, Summary};
use crate::{ConfigError, Scenario};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Replay failures.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Reading or writing the file.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The scenario in the metadata (with overrides) is not valid.
    #[error("scenario in the record: {0}")]
    Config(#[from] ConfigError),
    /// Something the verb needs is not in the file.
    #[error("{0}")]
    Missing(String),
}

/// The scenario a recording was made with, with overrides applied.
pub fn scenario_of(rec: &Recording, overrides: &[String]) -> Result<Scenario, ReplayError> {
    let toml = rec
        .metadata
        .get("scenario")
        .and_then(|m| m.get("toml"))
        .ok_or_else(|| {
            ReplayError::Missing(format!(
                "{}: no `scenario` metadata (not an emslev recording?)",
                rec.path
            ))
        })?;
    Ok(Scenario::from_toml_str(
        toml,
        "the record's scenario",
        overrides,
    )?)
}

/// The channels a summary decodes.
pub const SUMMARY_TOPICS: [&str; 3] = [PlantStateMsg::TOPIC, DeflectionMsg::TOPIC, EventMsg::TOPIC];

/// `replay summary`.
#[derive(Debug, Clone, Serialize)]
pub struct RecordSummary {
    /// File.
    pub path: String,
    /// Messages in all channels.
    pub messages: usize,
    /// Messages per channel.
    pub channels: BTreeMap<String, usize>,
    /// Simulated time covered  [s].
    pub duration_s: f64,
    /// The file was cut short; this is what could be read.
    pub recovered: bool,
    /// Run metadata (run id, version, tick, seed, encoding).
    pub run: BTreeMap<String, String>,
    /// The latency plan.
    pub latency: Option<String>,
    /// Physical events.
    pub events: Vec<Event>,
    /// Whether the recorder finished the run (`result` metadata).
    pub complete: Option<bool>,
    /// The run summary (as `simulate` prints it), if the plant state is there.
    pub metrics: Option<Summary>,
    /// Target gap of the recorded scenario  [m].
    pub target_gap_m: Option<f64>,
}

fn events_of(rec: &Recording) -> Result<Vec<Event>, LogError> {
    Ok(rec
        .decode::<EventMsg>()?
        .iter()
        .filter_map(|e| {
            let kind = match EventKindCode::from_u64(e.kind)? {
                EventKindCode::RailContact => EventKind::RailContact,
                EventKindCode::FellAway => EventKind::FellAway,
                _ => return None,
            };
            Some(Event {
                kind,
                t_s: e.header.time_ns as f64 * 1e-9,
            })
        })
        .collect())
}

/// Summarises a recording (also one cut short by a crash).
pub fn summary(path: &Path) -> Result<RecordSummary, ReplayError> {
    let rec = Recording::read_topics(path, Some(&SUMMARY_TOPICS))?;
    let channels = rec.counts();
    let last_ns = rec
        .channels
        .values()
        .filter_map(|c| c.last_log_time)
        .max()
        .unwrap_or(0);
    let samples = rec.samples()?;
    let sc = scenario_of(&rec, &[]).ok();
    let metrics = match &sc {
        Some(s) if !samples.is_empty() => {
            Some(summarize(&samples, Engine::Cosim, s, events_of(&rec)?))
        }
        _ => None,
    };
    Ok(RecordSummary {
        path: rec.path.clone(),
        messages: channels.values().sum(),
        channels,
        duration_s: last_ns as f64 * 1e-9,
        recovered: rec.recovered,
        run: rec.metadata.get("run").cloned().unwrap_or_default(),
        latency: rec
            .metadata
            .get("latency")
            .and_then(|m| m.get("plan"))
            .cloned(),
        events: events_of(&rec)?,
        complete: rec
            .metadata
            .get("result")
            .and_then(|m| m.get("complete"))
            .map(|v| v == "true"),
        metrics,
        target_gap_m: sc.map(|s| s.magnet.target_gap_m),
    })
}

/// Rewrites a (possibly truncated) recording as a valid MCAP with everything readable.
/// Returns the messages written.
pub fn recover(input: &Path, output: &Path) -> Result<u64, ReplayError> {
    let rec = Recording::read(input)?;
    let tick_s: f64 = rec
        .metadata
        .get("run")
        .and_then(|m| m.get("tick_s"))
        .and_then(|v| v.parse().ok())
        .unwrap_or(1e-5);
    let enc = rec
        .channels
        .values()
        .next()
        .and_then(|c| crate::codec::Encoding::from_message_encoding(&c.encoding))
        .unwrap_or_default();
    let mut sink = McapSink::create(output, enc, ((0.1 / tick_s) as u64).max(1))?;
    let mut ids = BTreeMap::new();
    for (topic, c) in &rec.channels {
        ids.insert(topic.clone(), sink.add_raw_channel(topic, c)?);
    }
    for (name, m) in &rec.metadata {
        if name != "result" {
            sink.metadata(name, m.clone())?;
        }
    }
    let mut result = rec.metadata.get("result").cloned().unwrap_or_default();
    result.insert("recovered_from".into(), rec.path.clone());
    result
        .entry("complete".into())
        .or_insert_with(|| "false".into());
    sink.metadata("result", result)?;
    for (name, media, data) in &rec.attachment_data {
        sink.attach(name, media, data)?;
    }
    // Messages in log-time order, channels in recording order within a tick.
    let mut all: Vec<(u64, usize, u16, &[u8])> = Vec::new();
    let order: BTreeMap<&str, usize> = crate::msg::TOPICS
        .iter()
        .enumerate()
        .map(|(i, t)| (*t, i))
        .collect();
    for (topic, c) in &rec.channels {
        let ord = order.get(topic.as_str()).copied().unwrap_or(usize::MAX);
        for (t, d) in &c.messages {
            all.push((*t, ord, ids[topic], d));
        }
    }
    all.sort_by_key(|m| (m.0, m.1));
    for (t, _, id, d) in all {
        sink.write_raw(id, t, d)?;
    }
    Ok(sink.finish()?)
}

/// Writes the plant trajectory as CSV (the columns of `simulate --csv`).
pub fn export_csv(path: &Path, out: &Path) -> Result<usize, ReplayError> {
    let rec = Recording::read(path)?;
    let samples = rec.samples()?;
    let f = std::fs::File::create(out).map_err(|source| LogError::Io {
        path: out.display().to_string(),
        source,
    })?;
    crate::sim::write_csv(std::io::BufWriter::new(f), &samples).map_err(|source| LogError::Io {
        path: out.display().to_string(),
        source,
    })?;
    Ok(samples.len())
}

/// The node `drive` re-runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriveNode {
    /// Controller on the recorded `/plant/sensor`, compared with `/controller/voltage`.
    Controller,
    /// Track on the recorded `/plant/force`, compared with `/track/deflection`.
    Track,
}

/// Result of `replay drive`.
#[derive(Debug, Clone, Serialize)]
pub struct DriveReport {
    /// Node re-run.
    pub node: DriveNode,
    /// Samples compared.
    pub samples: usize,
    /// Every output equals the recorded one bit for bit.
    pub identical: bool,
    /// Outputs that differ.
    pub differing_samples: usize,
    /// First tick whose output differs.
    pub first_divergent_tick: Option<u64>,
    /// Largest difference of the main output (voltage [V] or deflection [m]).
    pub max_abs_difference: f64,
    /// The re-run outputs (tick, value) — for plots and exports.
    #[serde(skip)]
    pub outputs: Vec<(u64, f64)>,
}

/// Runs one node open loop on its recorded inputs (with the record's scenario plus overrides,
/// latency included) and compares its outputs with the recorded ones.
pub fn drive(
    path: &Path,
    node: DriveNode,
    overrides: &[String],
) -> Result<DriveReport, ReplayError> {
    let rec = Recording::read(path)?;
    let s = scenario_of(&rec, overrides)?;
    let plan = LatencyPlan::of(&s);
    let mut outputs = Vec::new();
    let mut differing = 0;
    let mut first = None;
    let mut max_diff: f64 = 0.0;
    let mut compare = |k: u64, mine: &[u64], theirs: &[u64], main: (f64, f64)| {
        if mine != theirs {
            differing += 1;
            first.get_or_insert(k);
        }
        max_diff = max_diff.max((main.0 - main.1).abs());
    };
    match node {
        DriveNode::Controller => {
            let sensor = rec.decode::<SensorMsg>()?;
            let volt = rec.decode::<VoltageMsg>()?;
            if sensor.is_empty() {
                return Err(ReplayError::Missing(format!(
                    "{}: no {} channel",
                    rec.path,
                    SensorMsg::TOPIC
                )));
            }
            let mut c = ControllerStep::new(&s);
            let mut line = DelayLine::<SensorMsg>::new(plan.sensor);
            for (raw, rv) in sensor.iter().zip(&volt) {
                let y = noisy(&plan.sensor, line.push(*raw));
                let out = c.step(&SensorSample {
                    gap_m: y.gap_m,
                    gap_rate_m_s: y.gap_rate_m_s,
                    current_a: y.current_a,
                    position_m: y.position_m,
                    velocity_m_s: y.velocity_m_s,
                    force_n: 0.0,
                });
                let k = raw.header.tick;
                let mine = VoltageMsg {
                    header: rv.header,
                    voltage_v: out.voltage_v,
                    error_m: out.error_m,
                    p_v: out.p_v,
                    d_v: out.d_v,
                    i_v: out.i_v,
                };
                let bits = |m: &VoltageMsg| {
                    [m.voltage_v, m.error_m, m.p_v, m.d_v, m.i_v].map(f64::to_bits)
                };
                compare(k, &bits(&mine), &bits(rv), (mine.voltage_v, rv.voltage_v));
                outputs.push((k, out.voltage_v));
            }
            differing += sensor.len().abs_diff(volt.len());
        }
        DriveNode::Track => {
            let force = rec.decode::<ForceMsg>()?;
            let defl = rec.decode::<DeflectionMsg>()?;
            if force.is_empty() || defl.is_empty() {
                return Err(ReplayError::Missing(format!(
                    "{}: no track channels (not a coupled run)",
                    rec.path
                )));
            }
            let mut beam = TrackStep::new(&s);
            let mut line = DelayLine::<ForceMsg>::new(plan.force);
            for (k, rd) in defl.iter().enumerate() {
                let (w, wd) = beam.output();
                compare(
                    rd.header.tick,
                    &[w.to_bits(), wd.to_bits()],
                    &[rd.deflection_m.to_bits(), rd.deflection_rate_m_s.to_bits()],
                    (w, rd.deflection_m),
                );
                outputs.push((rd.header.tick, w));
                if let Some(f) = force.get(k) {
                    beam.advance(line.push(*f).force_n, s.sim.tick_s);
                }
            }
        }
    }
    Ok(DriveReport {
        node,
        samples: outputs.len(),
        identical: differing == 0,
        differing_samples: differing,
        first_divergent_tick: first,
        max_abs_difference: max_diff,
        outputs,
    })
}

/// Where two recordings first differ.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// Every channel's payloads are identical.
    pub identical: bool,
    /// First differing (channel, tick), in tick order.
    pub first_difference: Option<(String, u64)>,
    /// Messages compared.
    pub messages: usize,
}

/// Compares the payloads of two recordings channel by channel.
pub fn compare(a: &Recording, b: &Recording) -> Comparison {
    let mut first: Option<(String, u64)> = None;
    let mut n = 0;
    let topics: std::collections::BTreeSet<&String> =
        a.channels.keys().chain(b.channels.keys()).collect();
    for t in topics {
        let (ca, cb) = (a.channels.get(t), b.channels.get(t));
        let (ma, mb) = (
            ca.map_or(&[][..], |c| &c.messages[..]),
            cb.map_or(&[][..], |c| &c.messages[..]),
        );
        n += ma.len().min(mb.len());
        let diff = ma
            .iter()
            .zip(mb)
            .position(|(x, y)| x.1 != y.1)
            .or_else(|| (ma.len() != mb.len()).then_some(ma.len().min(mb.len())));
        if let Some(i) = diff {
            let tick_ns = |c: Option<&crate::log::ChannelData>| {
                c.and_then(|c| c.messages.get(i).map(|m| m.0))
            };
            let t_ns = tick_ns(ca).or(tick_ns(cb)).unwrap_or(0);
            let tick_s: f64 = a
                .metadata
                .get("run")
                .and_then(|m| m.get("tick_ns"))
                .and_then(|v| v.parse::<f64>().ok())
                .unwrap_or(1.0);
            let tick = (t_ns as f64 / tick_s).round() as u64;
            if first.as_ref().is_none_or(|f| tick < f.1) {
                first = Some((t.clone(), tick));
            }
        }
    }
    Comparison {
        identical: first.is_none(),
        first_difference: first,
        messages: n,
    }
}
