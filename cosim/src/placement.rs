//! Where the processes of a run are: the scenario's `[placement]` applied to its graph. Every
//! party of a run (each node process, the recorder, the launcher) has a host; a topic's
//! producers and consumers are known from the graph, the start handshake and the progress
//! reports, so each party knows, port by port, whether the other end is on its own host
//! (iceoryx2), on another (Zenoh), or both.

use crate::graph::Graph;
use crate::msg::RECORDER_NODE;
use crate::Scenario;
use std::collections::BTreeMap;

/// Name of the launcher's party (it only reads `/progress`).
pub const LAUNCHER: &str = "launch";

/// One process of a run as placement sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Party {
    /// Process name (`plant`, `controller/1+controller/2`, `recorder`, `launch`).
    pub name: String,
    /// Host name.
    pub host: String,
    /// The Zenoh endpoint it listens on (placed nodes).
    pub endpoint: Option<String>,
    /// The endpoint the other hosts connect to (`endpoint` unless `connect` names a relay).
    pub reach: Option<String>,
    /// Progress code (graph index of its first block, or [`RECORDER_NODE`]).
    pub code: u64,
}

/// The producers and consumers of one topic, as party indices.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Route {
    /// Parties that publish.
    pub producers: Vec<usize>,
    /// Parties that subscribe.
    pub consumers: Vec<usize>,
}

/// A run's placement: its parties and every topic's route.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// Graph processes first (in the graph's order), then the recorder (when there is one),
    /// then the launcher.
    pub parties: Vec<Party>,
    /// Routes by topic name.
    pub routes: BTreeMap<String, Route>,
    /// The launcher's host.
    pub launcher_host: String,
    /// The recorder's party.
    pub recorder: Option<usize>,
    /// The launcher's party.
    pub launcher: usize,
}

impl Layout {
    /// The layout of a scenario's run. Fails when `[placement]` names no process of the graph,
    /// splits a `[processes]` group, or places the recorder.
    pub fn of(s: &Scenario, g: &Graph, recorder: bool) -> Result<Self, String> {
        let pl = &s.placement;
        for name in pl.nodes.keys() {
            if name == "recorder" || name == LAUNCHER {
                return Err(format!(
                    "placement.nodes.{name}: the recorder and the launcher run on the launcher's host ({}); place node processes only",
                    pl.launcher
                ));
            }
            let known = g
                .processes
                .iter()
                .any(|p| p.name == *name || p.members.iter().any(|&b| g.blocks[b].name == *name));
            if !known {
                return Err(format!(
                    "placement.nodes.{name}: no node process of that name in this scenario's graph (it has: {})",
                    g.processes
                        .iter()
                        .map(|p| p.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
        }
        let mut parties = Vec::new();
        for p in &g.processes {
            let mut names: Vec<&str> = std::iter::once(p.name.as_str())
                .chain(p.members.iter().map(|&b| g.blocks[b].name.as_str()))
                .collect();
            names.dedup();
            let entries: Vec<(&str, &crate::scenario::NodePlacement)> = names
                .iter()
                .filter_map(|n| pl.nodes.get(*n).map(|e| (*n, e)))
                .collect();
            if let [(a, _), (b, _), ..] = entries[..] {
                return Err(format!(
                    "placement.nodes names both {a} and {b}, which run in one process ({}): place the process once",
                    p.name
                ));
            }
            parties.push(Party {
                name: p.name.clone(),
                host: entries
                    .first()
                    .map_or(pl.launcher.clone(), |(_, e)| e.host.clone()),
                endpoint: entries.first().map(|(_, e)| e.endpoint.clone()),
                reach: entries.first().map(|(_, e)| e.reach().to_string()),
                code: p.code(),
            });
        }
        let n_proc = parties.len();
        if recorder {
            parties.push(Party {
                name: "recorder".into(),
                host: pl.launcher.clone(),
                endpoint: None,
                reach: None,
                code: RECORDER_NODE,
            });
        }
        let launcher = parties.len();
        parties.push(Party {
            name: LAUNCHER.into(),
            host: pl.launcher.clone(),
            endpoint: None,
            reach: None,
            code: u64::MAX,
        });
        let process_of_block = |b: usize| {
            g.processes
                .iter()
                .position(|p| p.members.contains(&b))
                .unwrap_or(0)
        };
        let mut routes: BTreeMap<String, Route> = BTreeMap::new();
        for c in &g.channels {
            let r = routes.entry(c.topic.clone()).or_default();
            r.producers.push(process_of_block(c.producer.0));
            for (b, spec) in g.blocks.iter().enumerate() {
                if spec.inputs.iter().any(|i| i.topic == c.topic) {
                    let p = process_of_block(b);
                    if !r.consumers.contains(&p) {
                        r.consumers.push(p);
                    }
                }
            }
            if recorder {
                r.consumers.push(n_proc);
            }
        }
        // The start handshake: every peer publishes its `/hello/<name>`, every other reads it.
        let peers: Vec<usize> = (0..launcher).collect();
        for &p in &peers {
            routes.insert(
                crate::handshake::hello_topic_name(&parties[p].name),
                Route {
                    producers: vec![p],
                    consumers: peers.iter().copied().filter(|&q| q != p).collect(),
                },
            );
        }
        // Progress: every peer reports; the recorder and the launcher read every report, a
        // node reads the recorder's (its credits and acknowledgement), see `sides`.
        routes.insert(
            crate::msg::names::PROGRESS.to_string(),
            Route {
                producers: peers.clone(),
                consumers: (0..parties.len()).collect(),
            },
        );
        Ok(Self {
            parties,
            routes,
            launcher_host: pl.launcher.clone(),
            recorder: recorder.then_some(n_proc),
            launcher,
        })
    }

    /// The party of a process (or `recorder`, or [`LAUNCHER`]).
    pub fn party(&self, name: &str) -> Option<usize> {
        self.parties.iter().position(|p| p.name == name)
    }

    /// Whether some party runs on another host than the launcher's.
    pub fn is_distributed(&self) -> bool {
        self.parties.iter().any(|p| p.host != self.launcher_host)
    }

    /// The hosts, launcher's first, each once.
    pub fn hosts(&self) -> Vec<&str> {
        let mut out = vec![self.launcher_host.as_str()];
        for p in &self.parties {
            if !out.contains(&p.host.as_str()) {
                out.push(&p.host);
            }
        }
        out
    }

    /// How party `me` reaches the other end of `topic` as a publisher (`publish`) or a
    /// subscriber: (on this host, on another host). A topic the layout does not know is
    /// local only.
    pub fn sides(&self, me: usize, topic: &str, publish: bool) -> (bool, bool) {
        let Some(r) = self.routes.get(topic) else {
            return (true, false);
        };
        let progress: Vec<usize>;
        let others = if topic == crate::msg::names::PROGRESS {
            let readers_of_all = Some(me) == self.recorder || me == self.launcher;
            progress = match (publish, readers_of_all) {
                (true, true) => r.consumers.clone(),
                (true, false) => self.recorder.into_iter().chain([self.launcher]).collect(),
                (false, true) => r.producers.clone(),
                (false, false) => self.recorder.into_iter().collect(),
            };
            &progress
        } else if publish {
            &r.consumers
        } else {
            &r.producers
        };
        let host = &self.parties[me].host;
        let local = others
            .iter()
            .any(|&q| q != me && self.parties[q].host == *host);
        let remote = others.iter().any(|&q| self.parties[q].host != *host);
        if !local && !remote {
            (true, false)
        } else {
            (local, remote)
        }
    }

    /// Whether party `me` has any port to another host (it then opens a Zenoh session).
    pub fn speaks_zenoh(&self, me: usize) -> bool {
        self.routes
            .iter()
            .any(|(t, _)| self.sides(me, t, true).1 || self.sides(me, t, false).1)
    }

    /// The Zenoh endpoints of party `me`: it listens on its own (placed nodes) and connects
    /// to those of the parties on other hosts it exchanges samples with — a placed node only
    /// to placed nodes listed before it, so two listening nodes connect once.
    pub fn endpoints(&self, me: usize) -> (Vec<String>, Vec<String>) {
        let mine = &self.parties[me];
        let listen: Vec<String> = mine.endpoint.iter().cloned().collect();
        let mut connect = Vec::new();
        for (q, p) in self.parties.iter().enumerate() {
            let Some(e) = &p.reach else { continue };
            if q == me || p.host == mine.host {
                continue;
            }
            if mine.endpoint.is_some() && q > me {
                continue;
            }
            if !connect.contains(e) {
                connect.push(e.clone());
            }
        }
        (listen, connect)
    }

    /// Which host and party produce `topic` besides party `me`'s host (for error texts).
    pub fn remote_producers(&self, me: usize, topic: &str) -> String {
        let host = &self.parties[me].host;
        self.routes
            .get(topic)
            .map(|r| {
                r.producers
                    .iter()
                    .filter(|&&q| self.parties[q].host != *host)
                    .map(|&q| format!("{} on host {}", self.parties[q].name, self.parties[q].host))
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn placed(extra: &str) -> (Scenario, Graph) {
        let s = Scenario::from_toml_str(
            &format!("[model]\nkind = \"coupled\"\n[placement]\nlauncher = \"lab\"\n{extra}"),
            "test",
            &[],
        )
        .unwrap();
        let g = Graph::of(&s).unwrap();
        (s, g)
    }

    #[test]
    fn the_controller_away_reaches_the_plant_and_the_recorder_over_zenoh_only() {
        let (s, g) = placed(
            "[placement.nodes.controller]\nhost = \"bench\"\nendpoint = \"tcp/10.0.0.2:7447\"\n",
        );
        let l = Layout::of(&s, &g, true).unwrap();
        assert!(l.is_distributed());
        assert_eq!(l.hosts(), vec!["lab", "bench"]);
        let c = l.party("controller").unwrap();
        let p = l.party("plant").unwrap();
        let t = l.party("track").unwrap();
        let r = l.party("recorder").unwrap();
        // The controller's voltage: read by the plant and the recorder, both on the lab.
        assert_eq!(l.sides(c, "/controller/voltage", true), (false, true));
        assert_eq!(l.sides(p, "/controller/voltage", false), (false, true));
        // The plant's sensor: the controller (away) and the recorder (here) read it.
        assert_eq!(l.sides(p, "/plant/sensor", true), (true, true));
        assert_eq!(l.sides(r, "/plant/sensor", false), (true, false));
        // Plant and track exchange on the lab only.
        assert_eq!(l.sides(t, "/plant/force", false), (true, false));
        // The track reads the controller's start handshake only.
        assert_eq!(l.sides(t, "/hello/controller", false), (false, true));
        assert_eq!(l.sides(t, "/progress", false), (true, false));
        assert_eq!(l.sides(t, "/progress", true), (true, false));
        assert!(l.speaks_zenoh(p) && l.speaks_zenoh(r) && l.speaks_zenoh(c));
        // Progress: the controller reports to the launcher and reads the recorder's credits.
        assert_eq!(l.sides(c, "/progress", true), (false, true));
        assert_eq!(l.sides(c, "/progress", false), (false, true));
        assert_eq!(l.sides(l.launcher, "/progress", false), (true, true));
        assert_eq!(l.sides(r, "/progress", true), (true, true));
        // The endpoints: the controller listens, the others connect to it.
        assert_eq!(l.endpoints(c), (vec!["tcp/10.0.0.2:7447".into()], vec![]));
        assert_eq!(l.endpoints(p), (vec![], vec!["tcp/10.0.0.2:7447".into()]));
    }

    #[test]
    fn placement_errors_name_the_key() {
        let (s, g) =
            placed("[placement.nodes.recorder]\nhost = \"b\"\nendpoint = \"tcp/1.2.3.4:1\"\n");
        assert!(Layout::of(&s, &g, true).unwrap_err().contains("recorder"));
        let (s, g) =
            placed("[placement.nodes.pilot]\nhost = \"b\"\nendpoint = \"tcp/1.2.3.4:1\"\n");
        let e = Layout::of(&s, &g, true).unwrap_err();
        assert!(e.contains("pilot") && e.contains("plant"), "{e}");
        let e = Scenario::from_toml_str(
            "[placement.nodes.controller]\nhost = \"b\"\nendpoint = \"udp/1.2.3.4:1\"\n",
            "t",
            &[],
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("placement.nodes.controller.endpoint"), "{e}");
        let e = Scenario::from_toml_str(
            "[placement.nodes.controller]\nhost = \"b c\"\nendpoint = \"tcp/1.2.3.4:1\"\n",
            "t",
            &[],
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("placement.nodes.controller.host"), "{e}");
    }

    #[test]
    fn agents_and_relays_are_checked_and_relays_are_dialled() {
        let node =
            "[placement.nodes.controller]\nhost = \"bench\"\nendpoint = \"tcp/10.0.0.2:7447\"\n";
        let err = |extra: &str| {
            Scenario::from_toml_str(
                &format!("[placement]\nlauncher = \"lab\"\n{node}{extra}"),
                "t",
                &[],
            )
            .unwrap_err()
            .to_string()
        };
        for (extra, want) in [
            (
                "[placement.hosts.bench]\nagent = \"tcp/10.0.0.2\"\n",
                "no port",
            ),
            (
                "[placement.hosts.lab]\nagent = \"tcp/10.0.0.1:7000\"\n",
                "launcher's host",
            ),
            (
                "[placement.hosts.far]\nagent = \"tcp/10.0.0.3:7000\"\n",
                "no node is placed on host far",
            ),
            (
                "[placement.hosts.bench]\nagent = \"tcp/10.0.0.2:7447\"\n",
                "endpoint of its own",
            ),
        ] {
            let e = err(extra);
            assert!(
                e.contains("placement.hosts.") && e.contains(want),
                "{want}: {e}"
            );
        }
        // A relay in between: the lab's nodes dial `connect`, the controller listens on its
        // own endpoint.
        let (s, g) = placed(
            "[placement.nodes.controller]\nhost = \"bench\"\nendpoint = \"tcp/10.0.0.2:7447\"\nconnect = \"tcp/10.0.0.1:9447\"\n[placement.hosts.bench]\nagent = \"tcp/10.0.0.2:7446\"\n",
        );
        let l = Layout::of(&s, &g, true).unwrap();
        let (c, p) = (l.party("controller").unwrap(), l.party("plant").unwrap());
        assert_eq!(l.endpoints(c), (vec!["tcp/10.0.0.2:7447".into()], vec![]));
        assert_eq!(l.endpoints(p), (vec![], vec!["tcp/10.0.0.1:9447".into()]));
        // Written out and read back the same.
        let back = Scenario::from_toml_str(&s.to_toml(), "t", &[]).unwrap();
        assert_eq!(back.placement, s.placement);
    }

    #[test]
    fn nothing_placed_is_all_local() {
        let s = Scenario::default();
        let g = Graph::of(&s).unwrap();
        let l = Layout::of(&s, &g, true).unwrap();
        assert!(!l.is_distributed());
        for i in 0..l.parties.len() {
            assert!(!l.speaks_zenoh(i));
        }
    }
}
