//! `emslev replay`: summary, republish, serve (Foxglove), recover, export, drive one node,
//! re-simulate.

use crate::simulate::summary_text;
use crate::{print, run, usage};
use anyhow::Result;
use clap::Subcommand;
use emslev_sys::{InFile, OutFile};

/// `emslev replay …`
#[derive(Debug, Subcommand)]
pub enum Replay {
    /// Channels, counts, duration, scenario, latency plan, events, metrics; also for a file
    /// cut short by a crash (reports what it recovered).
    Summary {
        /// Recorded MCAP file.
        mcap: InFile,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Publish the recorded samples on iceoryx2 under a new run id at the recorded cadence
    /// (times --speed), or as fast as possible (--max), for an external process to consume.
    Republish {
        /// Recorded MCAP file.
        mcap: InFile,
        /// Run id to publish under (default: a fresh one, printed).
        #[arg(long, value_name = "ID")]
        run_id: Option<String>,
        /// Multiple of the recorded cadence.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// As fast as the subscribers take the samples (a full 8192-sample queue holds the
        /// publisher back).
        #[arg(long)]
        max: bool,
        /// Wait for this many subscribers on /plant/state before the first sample.
        #[arg(long, default_value_t = 0)]
        wait_subscribers: usize,
        /// After the last sample, wait up to this long for the subscribers to leave (samples
        /// not yet taken are lost when the publisher goes away).
        #[arg(long, value_name = "S", default_value_t = 10.0)]
        linger_s: f64,
    },
    /// Serve a record to Foxglove over its WebSocket protocol with a timeline (play, pause,
    /// speed, seek), so the app opens it from another machine without copying it
    /// (Foxglove: Open connection → Foxglove WebSocket → ws://ADDR). Starts paused: press play.
    /// Ctrl-C ends it.
    Serve {
        /// Recorded MCAP file.
        mcap: InFile,
        /// Address to listen on (a port alone: loopback; another address than loopback is
        /// printed as a warning).
        #[arg(default_value = emslev_cosim::live::DEFAULT_ADDR)]
        addr: String,
        /// Playback speed, a factor of simulated time per wall time, until the app sets one.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Keep at most this many samples per channel per second of simulated time (events
        /// all): a long record then fits in memory. Default: every message.
        #[arg(long, value_name = "HZ")]
        rate_hz: Option<f64>,
        /// Start playing as soon as a client connects (default: paused until it plays).
        #[arg(long)]
        play: bool,
        /// Start again from the beginning at the end.
        #[arg(long = "loop")]
        repeat: bool,
    },
    /// Rewrite a file cut short by a crash as a valid MCAP.
    Recover {
        /// Damaged file.
        input: InFile,
        /// New file.
        output: OutFile,
    },
    /// The plant trajectory as CSV (t, z, ż, w, ẇ, i, u, gap, force per tick).
    Export {
        /// Recorded MCAP file.
        mcap: InFile,
        /// CSV file.
        #[arg(long, value_name = "FILE")]
        csv: OutFile,
    },
    /// Run one node open loop on its recorded inputs and compare its outputs with the
    /// recorded ones (bit for bit with the recorded settings).
    Drive {
        /// Recorded MCAP file.
        mcap: InFile,
        /// The node to re-run: an instance name of the record's graph, or a type with one
        /// instance (plant, controller, track).
        #[arg(long, value_name = "NODE")]
        node: String,
        /// Override the recorded scenario (e.g. --set controller.kp=21000).
        #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
        set: Vec<String>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Re-run the whole scenario from the file's metadata (all nodes, in-process) and confirm
    /// the new run is identical, or name the first tick and channel that differ.
    Resim {
        /// Recorded MCAP file.
        mcap: InFile,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

pub(crate) fn replay(what: Replay) -> Result<i32> {
    use emslev_cosim::replay as rp;
    let read_err = |e: rp::ReplayError| match e {
        rp::ReplayError::Log(ref l) if l.is_input_error() => usage(e),
        rp::ReplayError::Config(_) | rp::ReplayError::Missing(_) => usage(e),
        other => anyhow::Error::new(other),
    };
    match what {
        Replay::Serve {
            mcap,
            addr,
            speed,
            rate_hz,
            play,
            repeat,
        } => serve(&mcap, &addr, speed, rate_hz, play, repeat),
        Replay::Summary { mcap, json } => {
            let r = rp::summary(&mcap).map_err(read_err)?;
            let v = serde_json::to_value(&r)?;
            print(json, &v, || {
                let mut t = format!(
                    "{}: {} messages, {:.6} s simulated{}\n",
                    r.path,
                    r.messages,
                    r.duration_s,
                    if r.recovered {
                        " — RECOVERED: the file was cut short; this is what could be read"
                    } else {
                        ""
                    }
                );
                for (c, n) in &r.channels {
                    t += &format!("  {c:<22} {n}\n");
                }
                for (k, v) in &r.run {
                    t += &format!("  run.{k} = {v}\n");
                }
                t += &format!(
                    "  latency: {}\n",
                    r.latency.as_deref().unwrap_or("(not recorded)")
                );
                t += &format!(
                    "  complete: {}\n",
                    r.complete
                        .map_or("unknown (no result record)".into(), |c| c.to_string())
                );
                if let Some(m) = &r.metrics {
                    t += &summary_text(m, r.target_gap_m.unwrap_or(f64::NAN));
                }
                for c in &r.corrupt {
                    t += &format!("  CORRUPT (skipped, not used): {c}\n");
                }
                for p in &r.problems {
                    t += &format!("  INCONSISTENT: {p}\n");
                }
                t
            })?;
            if !r.corrupt.is_empty() || !r.problems.is_empty() {
                errln!(
                    "error: {}: {} corrupt part(s), {} inconsistency(ies); see above",
                    r.path,
                    r.corrupt.len(),
                    r.problems.len()
                );
                return Ok(1);
            }
            Ok(0)
        }
        Replay::Republish {
            mcap,
            run_id,
            speed,
            max,
            wait_subscribers,
            linger_s,
        } => crate::republish::republish(&mcap, run_id, speed, max, wait_subscribers, linger_s),
        Replay::Recover { input, output } => {
            let r = rp::recover(&input, &output).map_err(read_err)?;
            outln!(
                "{}: {} messages rewritten as a valid MCAP (attachments kept: {})",
                output.display(),
                r.messages,
                if r.attachments.is_empty() {
                    "none".to_string()
                } else {
                    r.attachments.join(", ")
                }
            );
            for k in &r.skipped {
                errln!("skipped a corrupt part: {k}");
            }
            Ok(0)
        }
        Replay::Export { mcap, csv } => {
            let e = rp::export_csv(&mcap, &csv).map_err(read_err)?;
            outln!(
                "{}: {} rows ({} layout)",
                csv.display(),
                e.rows,
                if e.layout == "plant" {
                    "t, z, ż, w, ẇ, i, u, gap, force"
                } else {
                    "every per-tick channel's fields, TOPIC.FIELD"
                }
            );
            if e.recovered {
                errln!(
                    "warning: {}: the record is cut short (a killed recorder or a full disk): the CSV holds the {} ticks that could be read",
                    mcap.display(),
                    e.rows
                );
                return Ok(1);
            }
            Ok(0)
        }
        Replay::Drive {
            mcap,
            node,
            set,
            json,
        } => {
            let r = rp::drive(&mcap, &node, &set).map_err(read_err)?;
            print(json, &serde_json::to_value(&r)?, || {
                format!(
                    "{} ({}) driven on the recorded inputs: {} ticks, {}\n",
                    r.node,
                    r.kind,
                    r.samples,
                    if r.identical {
                        "identical to the record, bit for bit".to_string()
                    } else {
                        format!(
                            "{} differ, first at tick {}, max |difference| {:.6e}",
                            r.differing_samples,
                            r.first_divergent_tick.map_or("-".into(), |t| t.to_string()),
                            r.max_abs_difference
                        )
                    }
                )
            })?;
            Ok(0)
        }
        Replay::Resim { mcap, json } => {
            let rec = emslev_cosim::log::Recording::read(&mcap).map_err(|e| {
                if e.is_input_error() {
                    usage(e)
                } else {
                    anyhow::Error::new(e)
                }
            })?;
            let s = rp::scenario_of(&rec, &[]).map_err(read_err)?;
            // A private directory (0700, random name) for the re-run's record, removed after.
            let dir = emslev_sys::dir::PrivateDir::new("emslev-resim-")
                .map_err(|e| anyhow::anyhow!("creating a private temporary directory: {e}"))?;
            let tmp = dir.path().join("resim.mcap");
            let enc = rec
                .channels
                .values()
                .next()
                .and_then(|c| emslev_cosim::codec::Encoding::from_message_encoding(&c.encoding))
                .unwrap_or_default();
            let run_id = rec
                .metadata
                .get("run")
                .and_then(|m| m.get("run_id"))
                .cloned()
                .unwrap_or_default();
            let stop = emslev_cosim::transport::StopFlag::new();
            let format = (enc, Default::default());
            run::run_inprocess(&s, (&tmp, None), format, &run_id, true, None, &stop)?;
            let again = emslev_cosim::log::Recording::read(&tmp)?;
            drop(dir);
            let c = rp::compare(&rec, &again);
            print(json, &serde_json::to_value(&c)?, || {
                match &c.first_difference {
                    None => format!(
                        "re-simulated from the record's metadata: identical ({} messages)\n",
                        c.messages
                    ),
                    Some((ch, k)) => format!("re-simulation differs: first at tick {k} on {ch}\n"),
                }
            })?;
            Ok(if c.identical { 0 } else { 1 })
        }
    }
}

/// `emslev replay serve`.
fn serve(
    mcap: &std::path::Path,
    addr: &str,
    speed: f64,
    rate_hz: Option<f64>,
    play: bool,
    repeat: bool,
) -> Result<i32> {
    use emslev_cosim::live::{self, LiveError};
    let addr = live::parse_addr(addr).map_err(usage)?;
    if !(speed.is_finite() && speed > 0.0) {
        return Err(usage(format!("--speed {speed}: must be a positive number")));
    }
    if let Some(w) = live::exposure_warning(&addr) {
        errln!("{w}");
    }
    let stop = emslev_cosim::transport::StopFlag::on_signals()?;
    let o = live::ServeOptions {
        addr,
        rate_hz,
        speed,
        play,
        repeat,
    };
    let r = live::serve_record(
        mcap,
        &o,
        &mut |s| {
            errln!(
                "serving {} on ws://{}: {} messages on {} channels, t = {:.6} .. {:.6} s \
                 (Foxglove: Open connection → Foxglove WebSocket; Ctrl-C ends)",
                mcap.display(),
                s.addr,
                s.messages,
                s.channels,
                s.range.0 as f64 * 1e-9,
                s.range.1 as f64 * 1e-9
            );
        },
        &|| stop.is_set(),
    );
    match r {
        Ok(()) => Ok(0),
        Err(
            e @ (LiveError::Address { .. }
            | LiveError::Start { .. }
            | LiveError::Rate(_)
            | LiveError::Empty(_)
            | LiveError::Log(emslev_cosim::log::LogError::TooLarge { .. })),
        ) => Err(usage(e)),
        Err(LiveError::Log(l)) if l.is_input_error() => Err(usage(LiveError::Log(l))),
        Err(e) => Err(anyhow::Error::new(e)),
    }
}
