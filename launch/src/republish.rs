//! `emslev replay republish`: a record's samples published again on iceoryx2.

use crate::run::{fresh_run_id, lock_run_id, now, MAX_HANG_TIMEOUT_S};
use crate::usage;
use anyhow::{anyhow, Result};
use emslev_cosim::codec::Encoding;
use emslev_cosim::log::Recording;
use emslev_cosim::transport::iox::{validate_run_id, Iceoryx2};
use emslev_cosim::transport::{StopFlag, WaitStrategy};
use std::time::Duration;

/// `emslev replay republish`: publishes the recorded samples on iceoryx2 under a (new) run id,
/// at the recorded cadence times `speed`, or as fast as possible with `max`.
pub fn republish(
    mcap: &std::path::Path,
    run_id: Option<String>,
    speed: f64,
    max: bool,
    wait_subscribers: usize,
    linger_s: f64,
) -> Result<i32> {
    use emslev_cosim::msg::{names, MsgKind, Stamped};
    use emslev_cosim::transport::{any_publisher, await_subscribers, AnyPub};
    let rec = Recording::read(mcap).map_err(usage)?;
    if !(speed.is_finite() && (1e-6..=1e9).contains(&speed)) {
        return Err(usage(format!("--speed = {speed:?}: from 1e-6 to 1e9")));
    }
    if !(linger_s.is_finite() && (0.0..=MAX_HANG_TIMEOUT_S).contains(&linger_s)) {
        return Err(usage(format!(
            "--linger-s = {linger_s:?}: from 0 to {MAX_HANG_TIMEOUT_S} s"
        )));
    }
    // iceoryx2 services are made with room for this many subscribers: more never attach.
    let cap = emslev_cosim::transport::iox::MAX_SUBSCRIBERS;
    if wait_subscribers > cap {
        return Err(usage(format!(
            "--wait-subscribers {wait_subscribers}: at most {cap} subscribers can attach to a topic of a run"
        )));
    }
    let run_id = run_id.unwrap_or_else(fresh_run_id);
    validate_run_id(&run_id).map_err(usage)?;
    let _lock = lock_run_id(&run_id, None)?;
    // Every recorded channel, typed by its schema; messages in log-time order, channels in
    // file order within a tick.
    let mut topics: Vec<(String, MsgKind)> = Vec::new();
    let mut all: Vec<(u64, usize, emslev_cosim::msg::AnyMsg)> = Vec::new();
    for (topic, c) in &rec.channels {
        let kind = MsgKind::from_schema(&c.schema).ok_or_else(|| {
            usage(format!(
                "{}: channel {topic} has schema `{}`, not an emslev message",
                mcap.display(),
                c.schema
            ))
        })?;
        let enc = Encoding::from_message_encoding(&c.encoding)
            .ok_or_else(|| usage(format!("{topic}: unknown encoding {}", c.encoding)))?;
        let i = topics.len();
        topics.push((topic.clone(), kind));
        for (_, d) in &c.messages {
            let m = emslev_cosim::codec::decode_any(enc, kind, d).map_err(|e| anyhow!("{e}"))?;
            all.push((m.header().time_ns, i, m));
        }
    }
    all.sort_by_key(|m| (m.0, m.1));
    let stop = StopFlag::on_signals()?;
    let bus = Iceoryx2::new(&run_id, "republish", stop.clone(), WaitStrategy::Sleep)
        .map_err(|x| anyhow!("{x}"))?;
    let err = |x: emslev_cosim::transport::TransportError| anyhow!("{x}");
    let mut pubs: Vec<AnyPub> = Vec::new();
    for (topic, kind) in &topics {
        pubs.push(any_publisher(&bus, topic, *kind).map_err(err)?);
    }
    errln!(
        "[republish] {} messages from {} on run id {run_id} ({})",
        all.len(),
        mcap.display(),
        if max {
            "as fast as the subscribers take them".to_string()
        } else {
            format!("{speed}× recorded cadence")
        }
    );
    if wait_subscribers > 0 {
        let watch = topics
            .iter()
            .position(|(t, _)| t == names::STATE)
            .unwrap_or(0);
        errln!(
            "[republish] waiting for {wait_subscribers} subscriber(s) on {}",
            topics.get(watch).map_or("", |t| t.0.as_str())
        );
        if let Some(p) = pubs.get(watch) {
            await_subscribers(
                p.as_ref(),
                wait_subscribers,
                &stop,
                Duration::from_secs(600),
            )
            .map_err(err)?;
        }
    }
    let start = now();
    let mut sent = 0usize;
    for (t, i, m) in &all {
        if stop.is_set() {
            break;
        }
        if !max {
            let due = start + Duration::from_secs_f64(*t as f64 * 1e-9 / speed);
            let n = now();
            if due > n {
                std::thread::sleep(due - n);
            }
        }
        match pubs[*i].send(m) {
            Ok(()) => sent += 1,
            // A send blocked on a full queue is released by Ctrl-C.
            Err(emslev_cosim::transport::TransportError::Stopped) => break,
            Err(x) => return Err(err(x)),
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    // iceoryx2 drops the samples a subscriber has not taken when their publisher goes away:
    // stay until every subscriber has left (it has taken the FINAL sample), or `linger_s`.
    let subscribed = || pubs.iter().map(|p| p.subscribers()).sum::<usize>();
    if subscribed() > 0 && !stop.is_set() {
        errln!(
            "[republish] all sent; waiting up to {linger_s} s for the subscribers to take the last samples and leave (--linger-s)"
        );
        let t0 = now();
        while subscribed() > 0 && !stop.is_set() && t0.elapsed().as_secs_f64() < linger_s {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let interrupted = sent < all.len();
    outln!(
        "republished {sent} of {} messages in {elapsed:.3} s on run id {run_id}{}",
        all.len(),
        if interrupted { " (interrupted)" } else { "" }
    );
    drop(pubs);
    drop(bus);
    let _ = crate::clean::clean(&run_id);
    Ok(if interrupted { 130 } else { 0 })
}
