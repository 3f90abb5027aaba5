//! Replay of recorded runs: summary, recovery of a file cut short, CSV export, re-driving one
//! node on its recorded inputs (open loop) and comparing its outputs bit for bit, and
//! re-simulation comparison.

use crate::graph::Graph;
use crate::log::{LogError, McapSink, Recording};
use crate::msg::{names, AnyMsg, EventMsg, MsgKind, Stamped};
use crate::runner::{BlockRun, Clock};
use crate::sim::{event_kind, Engine, Event, Summary};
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
    let s = Scenario::from_toml_str(toml, "the record's scenario", overrides)?;
    crate::models::validate(&s)?;
    Ok(s)
}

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
    /// Corrupt chunks skipped (time span, channels, what was wrong).
    pub corrupt: Vec<String>,
    /// Where the data contradicts the metadata or itself.
    pub problems: Vec<String>,
}

/// The physical events of a recording.
pub fn events_of(rec: &Recording) -> Result<Vec<Event>, LogError> {
    Ok(rec
        .decode::<EventMsg>(names::EVENTS)?
        .iter()
        .filter_map(|e| {
            Some(Event {
                kind: event_kind(e.kind)?,
                t_s: e.header.time_ns as f64 * 1e-9,
            })
        })
        .collect())
}

/// What a streaming pass over a record gives: the record's description (no payloads kept),
/// the run's metrics, its physical events, and what in the data contradicts the metadata.
pub struct Streamed {
    /// Channels, counts, metadata, attachments, corrupt chunks.
    pub rec: Recording,
    /// Metrics of the plant state, if there is any (and a scenario to measure it against).
    pub metrics: Option<Summary>,
    /// Physical events.
    pub events: Vec<Event>,
    /// Where the data contradicts the metadata or itself (ticks out of order, counts).
    pub problems: Vec<String>,
    /// Plant state samples read.
    pub states: u64,
}

/// At most this many physical events are kept from a record (a run ends at its first).
const MAX_EVENTS: usize = 10_000;

/// Reads a record once, in bounded memory whatever its length, computing the run's metrics
/// as it goes (against `scenario`, or the record's own). Every emslev reader of a whole
/// record's metrics goes through here.
pub fn stream_summary(path: &Path, scenario: Option<&Scenario>) -> Result<Streamed, ReplayError> {
    use crate::msg::{DeflectionMsg, PlantStateMsg};
    use crate::sim::{Metrics, Sample};
    let mut own: Option<Option<Scenario>> = None;
    let mut metrics: Option<Metrics> = None;
    let mut last = Sample::default();
    let mut last_tick: Option<u64> = None;
    let mut defl: (u64, DeflectionMsg) = (u64::MAX, DeflectionMsg::default());
    let mut events = Vec::new();
    let mut problems: Vec<String> = Vec::new();
    let mut states: u64 = 0;
    let mut tick_ns: Option<u64> = None;
    let mut bad_decode: Option<String> = None;
    // One pair's sway, or several pairs' by topic (`/guidance/p/state`), and the body's yaw.
    let mut sway: std::collections::BTreeMap<String, emslev_model::guidance::SwayMetrics> =
        Default::default();
    let mut yaw: Option<emslev_model::yaw::YawSummary> = None;
    let mut roll: Option<emslev_model::sim::RollSummary> = None;
    let mut rails: Option<emslev_model::sim::RailsLateral> = None;
    let rec = Recording::scan(path, &mut |c, t, data| {
        let enc = crate::codec::Encoding::from_message_encoding(&c.data.encoding);
        let Some(enc) = enc else { return };
        // The watched magnet's rail, whichever model kind recorded it.
        if let Some(kind) = crate::models::watching_rail(c.topic) {
            let m = crate::msg::MsgKind::from_schema(&c.data.schema)
                .and_then(|k| crate::codec::decode_any(enc, k, data).ok());
            if let Some(d) = m.as_ref().and_then(|m| kind.rail(m)) {
                defl = (d.header.tick, d);
            }
            return;
        }
        match c.topic {
            topic if crate::models::watching_state(topic) => {
                let Ok(m) = crate::codec::decode::<PlantStateMsg>(enc, data) else {
                    bad_decode.get_or_insert_with(|| format!("{} at t = {t} ns", c.topic));
                    return;
                };
                if tick_ns.is_none() {
                    tick_ns = c
                        .metadata
                        .get("run")
                        .and_then(|r| r.get("tick_ns"))
                        .and_then(|v| v.parse().ok());
                }
                let k = m.header.tick;
                let expect = last_tick.map_or(0, |l| l + 1);
                if k != expect && problems.len() < 20 {
                    problems.push(format!(
                        "{}: tick {k} follows tick {} (expected {expect})",
                        c.topic,
                        last_tick.map_or("none".into(), |l| l.to_string())
                    ));
                }
                if let Some(h) = tick_ns {
                    if m.header.time_ns != k.wrapping_mul(h) && problems.len() < 20 {
                        problems.push(format!(
                            "{}: tick {k} at {} ns, but the metadata's tick is {h} ns",
                            c.topic, m.header.time_ns
                        ));
                    }
                }
                last_tick = Some(k);
                states += 1;
                if metrics.is_none() {
                    let sc = match scenario {
                        Some(s) => Some(s.clone()),
                        None => own
                            .get_or_insert_with(|| {
                                c.metadata
                                    .get("scenario")
                                    .and_then(|m| m.get("toml"))
                                    .and_then(|t| {
                                        Scenario::from_toml_str(t, "the record's scenario", &[])
                                            .ok()
                                    })
                            })
                            .clone(),
                    };
                    if let Some(s) = sc {
                        metrics = Some(Metrics::new(s.magnet.target_gap_m, s.ticks()));
                    }
                }
                let ts = m.header.time_ns as f64 * 1e-9;
                if let Some(mt) = metrics.as_mut() {
                    mt.push(ts, m.gap_m, m.current_a);
                }
                last = sample_of(&m, &defl);
            }
            names::GUIDANCE_RAIL => {
                let Ok(m) = crate::codec::decode::<crate::msg::LateralRailMsg>(enc, data) else {
                    bad_decode.get_or_insert_with(|| format!("{} at t = {t} ns", c.topic));
                    return;
                };
                rails
                    .get_or_insert_with(Default::default)
                    .push(m.deflection_m, m.watch_m);
            }
            names::VEHICLE_ROLL => {
                let Ok(m) = crate::codec::decode::<crate::msg::RollStateMsg>(enc, data) else {
                    bad_decode.get_or_insert_with(|| format!("{} at t = {t} ns", c.topic));
                    return;
                };
                roll.get_or_insert_with(Default::default).push(
                    m.roll_rad,
                    m.roll_rate_rad_s,
                    m.guidance_moment_n_m,
                );
            }
            names::GUIDANCE_YAW => {
                let Ok(m) = crate::codec::decode::<crate::msg::YawStateMsg>(enc, data) else {
                    bad_decode.get_or_insert_with(|| format!("{} at t = {t} ns", c.topic));
                    return;
                };
                yaw.get_or_insert_with(Default::default).push(
                    m.yaw_rad,
                    m.yaw_rate_rad_s,
                    m.moment_n_m,
                );
            }
            topic
                if topic == names::GUIDANCE_STATE
                    || names::guidance_pair_state(topic).is_some() =>
            {
                let Ok(m) = crate::codec::decode::<crate::msg::SwayStateMsg>(enc, data) else {
                    bad_decode.get_or_insert_with(|| format!("{} at t = {t} ns", c.topic));
                    return;
                };
                let sw = sway.entry(topic.to_string()).or_insert_with(|| {
                    let gap = match scenario {
                        Some(s) => s.guidance.as_ref().map(|g| g.gap_m),
                        None => c
                            .metadata
                            .get("scenario")
                            .and_then(|m| m.get("toml"))
                            .and_then(|t| {
                                Scenario::from_toml_str(t, "the record's scenario", &[]).ok()
                            })
                            .and_then(|s| s.guidance.as_ref().map(|g| g.gap_m)),
                    };
                    emslev_model::guidance::SwayMetrics::new(gap.unwrap_or(f64::INFINITY))
                });
                sw.push(
                    m.header.time_ns,
                    m.offset_m,
                    (m.current_right_a, m.current_left_a),
                    m.passenger_acc_m_s2,
                    m.voltage_v,
                    (m.gap_right_m, m.gap_left_m),
                );
            }
            names::EVENTS => {
                if let Ok(e) = crate::codec::decode::<EventMsg>(enc, data) {
                    if let Some(kind) = event_kind(e.kind) {
                        if events.len() < MAX_EVENTS {
                            events.push(Event {
                                kind,
                                t_s: e.header.time_ns as f64 * 1e-9,
                            });
                        }
                    }
                }
            }
            _ => {}
        }
    })?;
    if let Some(b) = bad_decode {
        problems.push(format!("undecodable plant state message(s), first: {b}"));
    }
    // A file rewritten by `replay recover` around a corrupt chunk says so: its gaps and counts
    // are explained.
    if let Some(r) = rec.metadata.get("result") {
        if r.contains_key("skipped") {
            problems.retain(|p| !p.contains(" follows tick "));
        }
    }
    if let Some(r) = rec
        .metadata
        .get("result")
        .filter(|r| !r.contains_key("recovered_from"))
    {
        let n = |k: &str| r.get(k).and_then(|v| v.parse::<u64>().ok());
        let total: u64 = rec.channels.values().map(|c| c.count as u64).sum();
        if let Some(w) = n("written").filter(|w| *w != total && rec.corrupt.is_empty()) {
            problems.push(format!(
                "the recorder wrote {w} messages (result metadata), the file holds {total}"
            ));
        }
        // Ticks 0..=the last of any per-tick channel (after a stop the last tick may be
        // partial: the samples its producers sent before they stopped).
        let ticks = rec
            .channels
            .iter()
            .filter(|(topic, _)| topic.as_str() != names::EVENTS)
            .map(|(_, c)| c.count as u64)
            .max();
        if let (Some(t), Some(ticks)) = (n("ticks_written"), ticks) {
            if t != ticks && rec.corrupt.is_empty() {
                problems.push(format!(
                    "the recorder wrote {t} ticks (result metadata), the file holds {ticks}"
                ));
            }
        }
    }
    let sc = scenario.cloned().or_else(|| own.flatten());
    let summary = match (metrics, sc) {
        (Some(m), Some(s)) if states > 0 => {
            let mut sm = m.summary(
                Engine::Cosim,
                s.model.kind,
                states - 1,
                last,
                events.clone(),
                None,
            );
            let sways: Vec<_> = sway.values().filter_map(|m| m.summary()).collect();
            sm.sway = emslev_model::guidance::SwaySummary::worst(&sways);
            sm.rails_lateral = rails;
            sm.yaw = yaw;
            sm.roll = roll;
            Some(sm)
        }
        _ => None,
    };
    Ok(Streamed {
        rec,
        metrics: summary,
        events,
        problems,
        states,
    })
}

/// Summarises a recording (also one cut short by a crash), in bounded memory.
pub fn summary(path: &Path) -> Result<RecordSummary, ReplayError> {
    let st = stream_summary(path, None)?;
    st.rec.require_emslev()?;
    let rec = &st.rec;
    let channels = rec.counts();
    let last_ns = rec
        .channels
        .values()
        .filter_map(|c| c.last_log_time)
        .max()
        .unwrap_or(0);
    let sc = scenario_of(rec, &[]).ok();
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
        events: st.events.clone(),
        complete: rec
            .metadata
            .get("result")
            .and_then(|m| m.get("complete"))
            .map(|v| v == "true"),
        metrics: st.metrics,
        target_gap_m: sc.map(|s| s.magnet.target_gap_m),
        corrupt: rec.corrupt.iter().map(|c| c.to_string()).collect(),
        problems: st.problems,
    })
}

/// What `recover` wrote and skipped.
#[derive(Debug, Clone, Serialize)]
pub struct Recovered {
    /// Messages written.
    pub messages: u64,
    /// Corrupt chunks left out (time span, channels, what was wrong).
    pub skipped: Vec<String>,
    /// Attachments kept.
    pub attachments: Vec<String>,
}

/// Rewrites a (possibly truncated) recording as a valid MCAP with everything readable.
/// Returns the messages written.
///
/// Corrupt chunks are skipped (the intact ones around them are kept) and listed in the
/// output's `result` metadata (`skipped`); attachments (`scenario.toml`) are kept.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, ReplayError> {
    let rec = Recording::read_lenient(input)?;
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
    let skipped: Vec<String> = rec.corrupt.iter().map(|c| c.to_string()).collect();
    if !skipped.is_empty() {
        result.insert("complete".into(), "false".into());
        result.insert("skipped".into(), skipped.join("; "));
    }
    sink.metadata("result", result)?;
    for (name, media, data) in &rec.attachment_data {
        sink.attach(name, media, data)?;
    }
    // Messages in log-time order, channels in the graph's recording order within a tick.
    let mut all: Vec<(u64, usize, u16, &[u8])> = Vec::new();
    let graph = scenario_of(&rec, &[]).ok().and_then(|s| Graph::of(&s).ok());
    let order: BTreeMap<&str, usize> = graph
        .iter()
        .flat_map(|g| g.channels.iter().enumerate())
        .map(|(i, c)| {
            (
                c.topic.as_str(),
                if c.per_tick { i } else { usize::MAX - 1 },
            )
        })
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
    Ok(Recovered {
        messages: sink.finish()?,
        skipped,
        attachments: rec.attachment_data.iter().map(|a| a.0.clone()).collect(),
    })
}

/// Streams the plant trajectory of a record, a chunk at a time (bounded memory whatever the
/// file): `on_sample` gets each tick's sample in order (with the tick's deflection), and
/// `on_sensor` each `/plant/sensor` message. Returns the recording without payloads; whether
/// its corrupt chunks are acceptable is the caller's choice.
pub fn stream_samples(
    path: &Path,
    on_sample: &mut dyn FnMut(u64, &crate::sim::Sample),
    on_sensor: &mut dyn FnMut(&crate::msg::SensorMsg),
) -> Result<Recording, ReplayError> {
    use crate::msg::{DeflectionMsg, PlantStateMsg, SensorMsg};
    let mut defl: (u64, DeflectionMsg) = (u64::MAX, DeflectionMsg::default());
    let rec = Recording::scan(path, &mut |c, _t, data| {
        let Some(enc) = crate::codec::Encoding::from_message_encoding(&c.data.encoding) else {
            return;
        };
        match c.topic {
            names::STATE => {
                if let Ok(m) = crate::codec::decode::<PlantStateMsg>(enc, data) {
                    on_sample(m.header.tick, &sample_of(&m, &defl));
                }
            }
            names::DEFLECTION => {
                if let Ok(d) = crate::codec::decode::<DeflectionMsg>(enc, data) {
                    defl = (d.header.tick, d);
                }
            }
            names::SENSOR => {
                if let Ok(m) = crate::codec::decode::<SensorMsg>(enc, data) {
                    on_sensor(&m);
                }
            }
            _ => {}
        }
    })?;
    Ok(rec)
}

/// The trajectory sample of a plant state, with the deflection of the same tick if `defl`
/// (the last deflection read: the track's sample of a tick comes before the plant's) is it.
fn sample_of(
    m: &crate::msg::PlantStateMsg,
    defl: &(u64, crate::msg::DeflectionMsg),
) -> crate::sim::Sample {
    let none = crate::msg::DeflectionMsg::default();
    crate::log::sample_of(
        m,
        if defl.0 == m.header.tick {
            &defl.1
        } else {
            &none
        },
    )
}

/// Keeps at most `2 · cap` of a stream of samples, evenly spaced in ticks: every
/// `stride`-th tick, the stride doubling (and every other kept sample dropped) whenever the
/// buffer is full — a plot of any record length in bounded memory.
#[derive(Debug, Clone)]
pub struct Decimator<T> {
    stride: u64,
    cap: usize,
    /// The kept (tick, sample)s, in order.
    pub kept: Vec<(u64, T)>,
}

impl<T> Decimator<T> {
    /// Keeps between `cap` and `2 · cap` samples of a long stream (all of a short one).
    pub fn new(cap: usize) -> Self {
        Self {
            stride: 1,
            cap: cap.max(1),
            kept: Vec::new(),
        }
    }

    /// Offers the sample of tick `k`.
    pub fn push(&mut self, k: u64, v: T) {
        if !k.is_multiple_of(self.stride) {
            return;
        }
        self.kept.push((k, v));
        if self.kept.len() >= 2 * self.cap {
            let s = self.stride * 2;
            self.kept.retain(|(k, _)| k.is_multiple_of(s));
            self.stride = s;
        }
    }
}

/// What `replay export` wrote.
#[derive(Debug, Clone, Serialize)]
pub struct Exported {
    /// Rows written (one per tick).
    pub rows: usize,
    /// The columns' layout: `plant` (t, z, ż, w, ẇ, i, u, gap, force of the thesis's models)
    /// or `channels` (every per-tick channel's fields by tick: the guideway model's magnets,
    /// vehicle and watched span).
    pub layout: &'static str,
    /// The record was cut short: the CSV holds what could be read.
    pub recovered: bool,
}

/// `replay export`: the record as CSV, one row per tick, streamed a chunk at a time. A record
/// of the thesis's models gives the plant trajectory (t, z, ż, w, ẇ, i, u, gap, force); any
/// other (the guideway model) every per-tick channel's fields, `TOPIC.FIELD` columns (each
/// magnet's state and rail, the vehicle, the watched span, the controllers). The CSV is
/// written beside its name and renamed when the record read through; a corrupt record, or
/// ticks that go backwards (chunks out of order: `replay recover` rewrites them in order), is
/// refused and nothing is written; a record cut short is exported as far as it reads, and
/// said so ([`Exported::recovered`]).
pub fn export_csv(path: &Path, out: &Path) -> Result<Exported, ReplayError> {
    // The record is an input before the CSV is opened: the CSV may not replace it.
    emslev_sys::read::declare_input(path);
    let mut w = emslev_sys::Output::create(out, "--csv").map_err(LogError::from)?;
    let io = |source| LogError::Io {
        path: out.display().to_string(),
        source,
    };
    let seen = std::cell::Cell::new(0u32);
    let mut plant = false;
    Recording::scan_until(
        path,
        &mut |c, _, _| {
            seen.set(seen.get() + 1);
            plant |= c.topic == names::STATE;
        },
        &|| seen.get() >= 200,
    )?;
    let mut rows = 0usize;
    let mut err: Option<std::io::Error> = None;
    let mut backwards: Option<(u64, u64)> = None;
    let rec = if plant {
        let mut t = crate::table::Table::new(&mut w, &crate::table::SAMPLE_COLUMNS).map_err(io)?;
        let mut last: Option<u64> = None;
        let rec = stream_samples(
            path,
            &mut |k, s| {
                if last.is_some_and(|l| k <= l) && backwards.is_none() {
                    backwards = last.map(|l| (k, l));
                }
                last = Some(k);
                if err.is_none() && backwards.is_none() {
                    match t.row(crate::table::sample_row(s)) {
                        Ok(()) => rows += 1,
                        Err(e) => err = Some(e),
                    }
                }
            },
            &mut |_| {},
        )?;
        if let Err(e) = t.into_inner() {
            err.get_or_insert(e);
        }
        rec
    } else {
        let mut t = WideRows::new(&mut w);
        let rec = Recording::scan(path, &mut |c, _, data| {
            if err.is_some() || backwards.is_some() {
                return;
            }
            let (Some(kind), Some(enc)) = (
                MsgKind::from_schema(&c.data.schema),
                crate::codec::Encoding::from_message_encoding(&c.data.encoding),
            ) else {
                return;
            };
            if kind == MsgKind::EventMsg {
                return;
            }
            let Ok(m) = crate::codec::decode_any(enc, kind, data) else {
                return;
            };
            match t.push(c.topic, &m) {
                Ok(Ok(())) => {}
                Ok(Err(b)) => backwards = Some(b),
                Err(e) => err = Some(e),
            }
        })?;
        if err.is_none() && backwards.is_none() {
            if let Err(e) = t.finish() {
                err = Some(e);
            }
        }
        rows = t.rows;
        rec
    };
    if let Some(e) = err {
        return Err(io(e).into());
    }
    let rec = rec.trusted()?;
    if let Some((k, l)) = backwards {
        return Err(ReplayError::Missing(format!(
            "{}: tick {k} follows tick {l}: the record's chunks are not in time order (nothing written; `emslev replay recover` rewrites it in order)",
            rec.path
        )));
    }
    if rows == 0 {
        return Err(ReplayError::Missing(format!(
            "{}: no per-tick samples to export",
            rec.path
        )));
    }
    w.finish().map_err(LogError::from)?;
    Ok(Exported {
        rows,
        layout: if plant { "plant" } else { "channels" },
        recovered: rec.recovered,
    })
}

/// The rows of a `channels` export: the samples of one tick gathered, written when the next
/// tick begins; the columns are the channels of the first tick, in the order they came.
struct WideRows<W: std::io::Write> {
    /// (topic, kind) per column group.
    columns: Vec<(String, MsgKind)>,
    /// The writer until the header is known, then the table.
    out: Option<W>,
    table: Option<crate::table::Table<W>>,
    tick: Option<u64>,
    /// The current tick's values per column group.
    row: Vec<Option<AnyMsg>>,
    rows: usize,
    fields: Vec<String>,
}

impl<W: std::io::Write> WideRows<W> {
    fn new(w: W) -> Self {
        Self {
            columns: Vec::new(),
            out: Some(w),
            table: None,
            tick: None,
            row: Vec::new(),
            rows: 0,
            fields: Vec::new(),
        }
    }

    /// Adds a sample; `Ok(Err((tick, previous)))` when its tick goes backwards.
    fn push(&mut self, topic: &str, m: &AnyMsg) -> std::io::Result<Result<(), (u64, u64)>> {
        let k = m.header().tick;
        if let Some(t) = self.tick {
            if k < t {
                return Ok(Err((k, t)));
            }
            if k > t {
                self.flush()?;
            }
        }
        self.tick = Some(k);
        let slot = match self.columns.iter().position(|(c, _)| c == topic) {
            Some(i) => i,
            None if self.table.is_none() => {
                self.columns.push((topic.to_string(), m.kind()));
                self.row.push(None);
                self.columns.len() - 1
            }
            // A channel that began after the first tick: not a per-tick channel.
            None => return Ok(Ok(())),
        };
        self.row[slot] = Some(*m);
        Ok(Ok(()))
    }

    /// Writes the gathered tick (the header first, once).
    fn flush(&mut self) -> std::io::Result<()> {
        let Some(k) = self.tick else {
            return Ok(());
        };
        if self.table.is_none() {
            let mut h = vec!["tick".to_string(), "t_s".to_string()];
            for (topic, kind) in &self.columns {
                for f in kind.fields() {
                    h.push(format!("{topic}.{}", f.name));
                }
            }
            let Some(w) = self.out.take() else {
                return Ok(());
            };
            self.table = Some(crate::table::Table::new(w, &h)?);
        }
        self.fields.clear();
        self.fields.push(k.to_string());
        // t_s, from the first sample of the tick (set below).
        self.fields.push(String::new());
        let mut t_ns = None;
        for ((_, kind), v) in self.columns.iter().zip(&self.row) {
            match v {
                Some(m) => {
                    t_ns.get_or_insert(m.header().time_ns);
                    for x in m.values() {
                        self.fields.push(match x {
                            crate::msg::Value::F64(x) => format!("{x}"),
                            crate::msg::Value::U64(x) => format!("{x}"),
                        });
                    }
                }
                None => self
                    .fields
                    .extend(std::iter::repeat_n(String::new(), kind.fields().len())),
            }
        }
        if let Some(t) = t_ns {
            self.fields[1] = format!("{}", t as f64 * 1e-9);
        }
        if let Some(t) = self.table.as_mut() {
            t.row(&self.fields)?;
        }
        self.rows += 1;
        for v in &mut self.row {
            *v = None;
        }
        Ok(())
    }

    /// The last tick written, everything flushed.
    fn finish(&mut self) -> std::io::Result<()> {
        self.flush()?;
        match self.table.take() {
            Some(t) => t.into_inner().map(|_| ()),
            None => Ok(()),
        }
    }
}

/// Result of `replay drive`.
#[derive(Debug, Clone, Serialize)]
pub struct DriveReport {
    /// Block instance re-run.
    pub node: String,
    /// Its block type.
    pub kind: String,
    /// Ticks driven.
    pub samples: usize,
    /// Every output equals the recorded one bit for bit.
    pub identical: bool,
    /// Output samples that differ (or are missing on one side).
    pub differing_samples: usize,
    /// First tick whose output differs.
    pub first_divergent_tick: Option<u64>,
    /// Largest difference of the main output (the first field of its first per-tick output:
    /// gap [m], voltage [V] or deflection [m]).
    pub max_abs_difference: f64,
    /// The re-run main output (tick, value) — for plots and exports.
    #[serde(skip)]
    pub outputs: Vec<(u64, f64)>,
}

fn bits(m: &AnyMsg) -> Vec<u8> {
    let mut b = Vec::with_capacity(80);
    crate::codec::encode_any(crate::codec::Encoding::Cdr, m, &mut b);
    b
}

fn main_value(m: &AnyMsg) -> f64 {
    struct First<'a>(&'a AnyMsg);
    impl crate::msg::KindVisitor for First<'_> {
        type Out = f64;
        fn visit<M: crate::msg::Message>(self) -> f64 {
            match M::from_any(self.0).map(|m| m.value(0)) {
                Some(crate::msg::Value::F64(x)) => x,
                Some(crate::msg::Value::U64(x)) => x as f64,
                None => f64::NAN,
            }
        }
    }
    m.kind().visit(First(m))
}

/// Runs one block instance open loop on its recorded inputs (with the record's scenario plus
/// overrides, latency included) — the same [`BlockRun`] the other runners use — and compares
/// every output with the recorded one. `node` is an instance name or a block type with one
/// instance (`plant`, `controller`, `track`).
pub fn drive(path: &Path, node: &str, overrides: &[String]) -> Result<DriveReport, ReplayError> {
    let rec = Recording::read(path)?;
    let s = scenario_of(&rec, overrides)?;
    let g = Graph::of(&s).map_err(|e| ReplayError::Missing(e.to_string()))?;
    let b = g
        .block(node)
        .or_else(|| crate::node::pick_instance(&g, node, None).ok())
        .ok_or_else(|| {
            ReplayError::Missing(format!(
                "no node `{node}` in the record's graph (it has: {})",
                g.blocks
                    .iter()
                    .map(|b| b.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?;
    let spec = g.blocks[b].clone();
    let decode = |topic: &str, kind| -> Result<Vec<AnyMsg>, ReplayError> {
        let c = rec
            .channels
            .get(topic)
            .ok_or_else(|| ReplayError::Missing(format!("{}: no {topic} channel", rec.path)))?;
        let enc = crate::codec::Encoding::from_message_encoding(&c.encoding).ok_or_else(|| {
            ReplayError::Missing(format!("{topic}: unknown encoding {}", c.encoding))
        })?;
        c.messages
            .iter()
            .map(|(_, d)| {
                crate::codec::decode_any(enc, kind, d).map_err(|source| {
                    ReplayError::Log(LogError::Codec {
                        path: rec.path.clone(),
                        source,
                    })
                })
            })
            .collect()
    };
    let inputs: Vec<Vec<AnyMsg>> = spec
        .inputs
        .iter()
        .map(|p| decode(&p.topic, p.kind))
        .collect::<Result<_, _>>()?;
    let recorded: Vec<Vec<AnyMsg>> = spec
        .outputs
        .iter()
        .map(|p| decode(&p.topic, p.kind))
        .collect::<Result<_, _>>()?;
    let block = crate::models::block(&spec, &s)
        .ok_or_else(|| ReplayError::Missing(format!("no block type `{}`", spec.kind)))?;
    let mut run = BlockRun::new(block, Clock::of(&s));
    let main_port = spec.outputs.iter().position(|p| p.per_tick).unwrap_or(0);
    let mut produced: Vec<Vec<AnyMsg>> = vec![Vec::new(); spec.outputs.len()];
    let ticks = recorded
        .iter()
        .zip(&spec.outputs)
        .filter(|(_, p)| p.per_tick)
        .map(|(r, _)| r.len())
        .max()
        .unwrap_or(0);
    let mut n = 0;
    for k in 0..ticks as u64 {
        let mut short = false;
        for j in 0..run.output_inputs().len() {
            let i = run.output_inputs()[j];
            match inputs[i].get(k as usize) {
                Some(m) => run.feed(i, m),
                None => short = true,
            }
        }
        if short {
            break;
        }
        for (port, m) in run.output(k) {
            produced[port].push(*m);
        }
        for j in 0..run.advance_inputs().len() {
            let i = run.advance_inputs()[j];
            match inputs[i].get(k as usize) {
                Some(m) => run.feed(i, m),
                None => short = true,
            }
        }
        n += 1;
        if short {
            break;
        }
        for (port, m) in run.hold(k) {
            produced[port].push(*m);
        }
        if run.is_last() {
            break;
        }
        run.advance(k);
    }
    let mut differing = 0;
    let mut first: Option<u64> = None;
    let mut max_diff: f64 = 0.0;
    for (port, (mine, theirs)) in produced.iter().zip(&recorded).enumerate() {
        for (a, b) in mine.iter().zip(theirs) {
            if bits(a) != bits(b) {
                differing += 1;
                let t = a.header().tick;
                first = Some(first.map_or(t, |f| f.min(t)));
            }
            if port == main_port {
                max_diff = max_diff.max((main_value(a) - main_value(b)).abs());
            }
        }
        if mine.len() != theirs.len() {
            differing += mine.len().abs_diff(theirs.len());
            let t = mine.len().min(theirs.len()) as u64;
            first = Some(first.map_or(t, |f| f.min(t)));
        }
    }
    let outputs = produced
        .get(main_port)
        .map(|v| v.iter().map(|m| (m.header().tick, main_value(m))).collect())
        .unwrap_or_default();
    Ok(DriveReport {
        node: spec.name.clone(),
        kind: spec.kind.clone(),
        samples: n,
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
