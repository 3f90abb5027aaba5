//! The start handshake of a run's node processes: before tick 0 every node process sends every
//! other its resolved scenario, one [`HelloMsg`] per value, on its own topic `/hello/<node>`,
//! and compares what it receives with its own. Nodes started by hand with different scenarios
//! (another `sim.tick_s` on the controller) would otherwise run in lockstep on different
//! models and leave a record that ends at two times; with the handshake every one of them
//! stops before tick 0 naming the keys that differ and the node that differs.
//!
//! Values travel exactly (f64 bits, integers), texts as their CRC-32, keys as the CRC-32 of
//! their dotted name, so a node built from another version with other keys is named as well.
//! An external process that takes a node's place (`--external controller`, the Python
//! controller) does not take part. The thread runners need none of this: their blocks share
//! one scenario by construction.

use crate::msg::{Header, HelloMsg, Topic, RECORDER_NODE};
use crate::transport::{
    await_subscribers, recv_wait, Publish, Receive, StopFlag, Transport, TransportError,
};
use std::time::Duration;

/// One value of a resolved scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Dotted key (`sim.tick_s`, `latency.links[0].from`).
    pub key: String,
    /// What the wire carries.
    pub value: u64,
    /// 0 float, 1 integer, 2 boolean, 3 text.
    pub kind: u64,
    /// The value as written in a scenario file (for the error text).
    pub shown: String,
}

/// Why the handshake failed.
#[derive(Debug, thiserror::Error)]
pub enum HandshakeError {
    /// The scenario cannot be flattened (not expected for a scenario that loaded).
    #[error("the resolved scenario cannot be written out: {0}")]
    Serialize(String),
    /// Another node's resolved scenario differs from this one's.
    #[error("the {peer} node runs another scenario: {}{} (start every node of a run with the same --scenario and --set)", .differences.join("; "), if *.more > 0 { format!("; and {} more", .more) } else { String::new() })]
    Differs {
        /// The other node.
        peer: String,
        /// The first few differences, in words.
        differences: Vec<String>,
        /// How many more.
        more: usize,
    },
    /// A node of the run did not turn up.
    #[error("start barrier: no {missing} node after {after:?} (start every node of the run with the same --run-id; a process that is not an emslev node takes a node's place with --external NAME)")]
    Missing {
        /// The nodes that did not turn up.
        missing: String,
        /// How long we waited.
        after: Duration,
    },
    /// Transport.
    #[error("start handshake: {0}")]
    Transport(#[from] TransportError),
}

impl HandshakeError {
    /// Whether the handshake was cut short by a stop.
    pub fn is_stop(&self) -> bool {
        matches!(self, HandshakeError::Transport(TransportError::Stopped))
    }
}

/// The resolved scenario as sorted dotted keys with their values.
pub fn entries(s: &crate::Scenario) -> Result<Vec<Entry>, HandshakeError> {
    let v = toml::Value::try_from(s).map_err(|e| HandshakeError::Serialize(e.to_string()))?;
    let mut out = Vec::new();
    flatten("", &v, &mut out);
    out.sort_by(|a, b| a.key.cmp(&b.key));
    Ok(out)
}

fn flatten(prefix: &str, v: &toml::Value, out: &mut Vec<Entry>) {
    let mut push = |value: u64, kind: u64, shown: String| {
        out.push(Entry {
            key: prefix.to_string(),
            value,
            kind,
            shown,
        })
    };
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, v, out);
            }
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                flatten(&format!("{prefix}[{i}]"), v, out);
            }
        }
        toml::Value::Float(x) => push(x.to_bits(), 0, crate::scenario::short_number(*x)),
        toml::Value::Integer(i) => push(*i as u64, 1, i.to_string()),
        toml::Value::Boolean(b) => push(u64::from(*b), 2, b.to_string()),
        toml::Value::String(t) => push(
            u64::from(crc32fast::hash(t.as_bytes())),
            3,
            format!("{t:?}"),
        ),
        toml::Value::Datetime(d) => {
            let t = d.to_string();
            push(u64::from(crc32fast::hash(t.as_bytes())), 3, t)
        }
    }
}

fn key_crc(key: &str) -> u64 {
    u64::from(crc32fast::hash(key.as_bytes()))
}

/// The value another node sent, in words where it can be shown exactly.
fn shown(value: u64, kind: u64) -> String {
    match kind {
        0 => crate::scenario::short_number(f64::from_bits(value)),
        1 => (value as i64).to_string(),
        2 => (value != 0).to_string(),
        _ => "another text".to_string(),
    }
}

/// One node process of the handshake: its name and its code (graph index or
/// [`RECORDER_NODE`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Peer {
    /// Instance name (`plant`, `recorder`).
    pub name: String,
    /// Code in [`HelloMsg::node`].
    pub code: u64,
}

/// The node processes of a run: every block of the graph, the recorder when there is one,
/// less those an external process replaces (named by block name or type).
pub fn peers(g: &crate::graph::Graph, recorder: bool, external: &[String]) -> Vec<Peer> {
    // One peer per process (a process of several blocks shakes hands once).
    let mut out: Vec<Peer> = g
        .processes
        .iter()
        .filter(|p| {
            !p.members.iter().any(|&b| {
                let b = &g.blocks[b];
                external.iter().any(|x| *x == b.name || *x == b.kind)
            })
        })
        .map(|p| Peer {
            name: p.name.clone(),
            code: p.code(),
        })
        .collect();
    if recorder && !external.iter().any(|x| x == "recorder") {
        out.push(Peer {
            name: "recorder".into(),
            code: RECORDER_NODE,
        });
    }
    out
}

/// Longest stay of a node whose handshake failed, for its peers to read its entries.
const LINGER: Duration = Duration::from_secs(5);

fn hello_topic(node: &str) -> Topic<HelloMsg> {
    Topic::new(hello_topic_name(node))
}

/// The start handshake's topic of process `node`: `/hello/<node>`, or, for a name too long for
/// an iceoryx2 service name (a `[processes]` group of many blocks joins their names with
/// `+`), `/hello/<first block>~<hash of the name>` — the same in every process.
pub fn hello_topic_name(node: &str) -> String {
    format!("/hello/{}", bounded_name(node))
}

/// `name` if it has at most 64 bytes, else its first block's name (cut to 40 bytes) and a
/// 64-bit FNV-1a hash of the whole name: stable across processes, unique in practice.
pub fn bounded_name(name: &str) -> String {
    if name.len() <= 64 {
        return name.to_string();
    }
    let first = name.split('+').next().unwrap_or(name);
    let mut cut = first.len().min(40);
    while !first.is_char_boundary(cut) {
        cut -= 1;
    }
    let h = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    format!("{}~{h:016x}", &first[..cut])
}

/// The ports of a finished handshake: kept for the node's life, so that a peer still reading
/// this node's entries is never left without them.
pub struct Handshake<T: Transport> {
    _publisher: T::Pub<HelloMsg>,
    _subscribers: Vec<T::Sub<HelloMsg>>,
}

/// Runs the handshake of node `me` (one of `peers`) with the others: sends its entries,
/// receives theirs, and fails naming the first node whose scenario differs.
pub fn run<T: Transport>(
    t: &T,
    s: &crate::Scenario,
    peers: &[Peer],
    me: &Peer,
    timeout: Duration,
) -> Result<Handshake<T>, HandshakeError> {
    let mine = entries(s)?;
    if mine.len() > crate::transport::iox::HELLO_DEPTH {
        return Err(HandshakeError::Serialize(format!(
            "the scenario has {} values; the start handshake takes at most {}",
            mine.len(),
            crate::transport::iox::HELLO_DEPTH
        )));
    }
    let stop: &StopFlag = t.stop();
    let mut publisher = t.publisher(&hello_topic(&me.name))?;
    let others: Vec<&Peer> = peers.iter().filter(|p| *p != me).collect();
    let mut subscribers = Vec::new();
    for p in &others {
        subscribers.push(t.subscriber(&hello_topic(&p.name))?);
    }
    match await_subscribers(&publisher, others.len(), stop, timeout) {
        Ok(()) => {}
        Err(TransportError::Backend { .. }) => {
            let missing: Vec<&str> = others
                .iter()
                .zip(&subscribers)
                .filter(|(_, s)| s.publishers() == 0)
                .map(|(p, _)| p.name.as_str())
                .collect();
            return Err(HandshakeError::Missing {
                missing: if missing.is_empty() {
                    "other".to_string()
                } else {
                    missing.join(", ")
                },
                after: timeout,
            });
        }
        Err(e) => return Err(e.into()),
    }
    let n = mine.len() as u64;
    for (i, e) in mine.iter().enumerate() {
        publisher.send(&HelloMsg {
            header: Header {
                tick: i as u64,
                time_ns: 0,
                flags: 0,
            },
            node: me.code,
            entries: n,
            key_crc: key_crc(&e.key),
            value: e.value,
            value_kind: e.kind,
        })?;
    }
    // Every peer's entries are read even after a difference, so that every node of the run
    // names it, not only the first to look.
    let mut first_difference = None;
    for (p, sub) in others.iter().zip(subscribers.iter_mut()) {
        let theirs = receive(sub, t, stop, timeout)?;
        if let Err(e) = compare(&mine, &theirs, &p.name) {
            first_difference.get_or_insert(e);
        }
    }
    if let Some(e) = first_difference {
        // The others may still be reading this node's entries: stay until they have left
        // (they leave once they have read everyone's), a few seconds at most.
        drop(subscribers);
        let mut clock = crate::pacing::Stopwatch::start();
        while publisher.subscribers() > 0 && clock.elapsed_s() < LINGER.as_secs_f64() {
            std::thread::sleep(Duration::from_millis(2));
        }
        return Err(e);
    }
    Ok(Handshake {
        _publisher: publisher,
        _subscribers: subscribers,
    })
}

/// Every entry one peer sends (the first tells how many).
fn receive<T: Transport>(
    sub: &mut T::Sub<HelloMsg>,
    t: &T,
    stop: &StopFlag,
    timeout: Duration,
) -> Result<Vec<HelloMsg>, HandshakeError> {
    let mut got: Vec<HelloMsg> = Vec::new();
    loop {
        let m = recv_wait(sub, t.strategy(), stop, timeout, got.len() as u64)?;
        if m.header.tick != got.len() as u64 {
            return Err(TransportError::WrongTick {
                topic: sub.topic().to_string(),
                expected: got.len() as u64,
                got: m.header.tick,
            }
            .into());
        }
        let n = m.entries;
        got.push(m);
        if got.len() as u64 >= n {
            return Ok(got);
        }
    }
}

/// Compares this node's entries with a peer's; the differences in words, at most four.
fn compare(mine: &[Entry], theirs: &[HelloMsg], peer: &str) -> Result<(), HandshakeError> {
    let mut differences = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for e in mine {
        let k = key_crc(&e.key);
        seen.insert(k);
        match theirs.iter().find(|m| m.key_crc == k) {
            None => differences.push(format!("{} = {} here, not set there", e.key, e.shown)),
            Some(m) if m.value != e.value || m.value_kind != e.kind => {
                let there = if m.value_kind == e.kind && e.kind == 3 {
                    "another text".to_string()
                } else {
                    shown(m.value, m.value_kind)
                };
                differences.push(format!("{} = {} here, {} there", e.key, e.shown, there));
            }
            Some(_) => {}
        }
    }
    let unknown = theirs.iter().filter(|m| !seen.contains(&m.key_crc)).count();
    if unknown > 0 {
        differences.push(format!(
            "{unknown} key(s) there that this node does not have (another emslev version?)"
        ));
    }
    if differences.is_empty() {
        return Ok(());
    }
    let more = differences.len().saturating_sub(4);
    differences.truncate(4);
    Err(HandshakeError::Differs {
        peer: peer.to_string(),
        differences,
        more,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hellos(s: &crate::Scenario) -> Vec<HelloMsg> {
        entries(s)
            .unwrap()
            .iter()
            .enumerate()
            .map(|(i, e)| HelloMsg {
                header: Header {
                    tick: i as u64,
                    ..Header::default()
                },
                node: 0,
                entries: 0,
                key_crc: key_crc(&e.key),
                value: e.value,
                value_kind: e.kind,
            })
            .collect()
    }

    #[test]
    fn the_same_scenario_agrees_and_one_changed_value_is_named_with_both_values() {
        let a = crate::Scenario::default();
        let mine = entries(&a).unwrap();
        assert!(mine.iter().any(|e| e.key == "sim.tick_s"), "{mine:?}");
        compare(&mine, &hellos(&a), "controller").unwrap();
        let mut b = a.clone();
        b.sim.tick_s *= 2.0;
        let e = compare(&mine, &hellos(&b), "controller")
            .unwrap_err()
            .to_string();
        let want = format!(
            "sim.tick_s = {} here, {} there",
            crate::scenario::short_number(a.sim.tick_s),
            crate::scenario::short_number(b.sim.tick_s)
        );
        assert!(e.contains(&want) && e.contains("controller"), "{e}");
        assert!(!e.contains('\n'), "{e}");
    }

    #[test]
    fn many_differences_are_counted_not_listed() {
        let a = crate::Scenario::default();
        let mut b = a.clone();
        b.sim.tick_s *= 2.0;
        b.controller.kp += 1.0;
        b.controller.kd += 1.0;
        b.vehicle.mass_kg += 1.0;
        b.magnet.turns += 1.0;
        b.magnet.resistance_ohm += 0.5;
        let e = compare(&entries(&a).unwrap(), &hellos(&b), "plant")
            .unwrap_err()
            .to_string();
        assert!(e.contains("and 2 more"), "{e}");
    }
}
