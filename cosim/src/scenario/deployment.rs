//! Where the blocks of a run execute, not what they compute: `[processes]` (which block
//! instances share a process) and `[placement]` (which host runs which node process, over
//! which endpoints).

use super::ConfigError;
use serde::{Deserialize, Serialize};

/// `[processes]`: which block instances of a co-simulation share one process (every other
/// instance runs in its own). A process runs its blocks in the schedule's order in one thread;
/// the recorded bytes are the same however the blocks are grouped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessesSection {
    /// Groups of instance names of one block type (`[["controller/1", "controller/2"]]`;
    /// `"controller/*"` names every instance of the type).
    pub groups: Vec<Vec<String>>,
}

/// `[placement]`: which host runs which node process. Empty (the default): every node on the
/// host of `emslev run`. Links between two nodes of one host stay on iceoryx2; a link between
/// hosts goes over Zenoh, each end's node speaking Zenoh for that port.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlacementSection {
    /// Name of the host `emslev run` runs on, with the recorder and every node not placed.
    pub launcher: String,
    /// Node processes placed by name (an instance such as `controller` or `controller/2`, or
    /// a `[processes]` group's name `controller/1+controller/2`).
    pub nodes: std::collections::BTreeMap<String, NodePlacement>,
    /// Hosts by name: where each host's `emslev agent` listens (a host without one has its
    /// nodes started by hand: `emslev run` prints their command lines).
    pub hosts: std::collections::BTreeMap<String, HostPlacement>,
}

/// One host of a placed run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostPlacement {
    /// The Zenoh endpoint `emslev agent --listen` listens on there, `tcp/ADDRESS:PORT`:
    /// `emslev run` asks it to start the nodes placed on the host.
    pub agent: String,
}

/// Where one node process runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodePlacement {
    /// Host name (any name; nodes with the same name share a host and iceoryx2).
    pub host: String,
    /// The Zenoh endpoint this node listens on, `tcp/ADDRESS:PORT` (the nodes of other hosts
    /// connect to it).
    pub endpoint: String,
    /// The endpoint the other hosts connect to when it is not `endpoint` (a relay, a NAT or a
    /// tunnel in between); by default `endpoint`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub connect: Option<String>,
}

impl NodePlacement {
    /// The endpoint the nodes of other hosts connect to.
    pub fn reach(&self) -> &str {
        self.connect.as_deref().unwrap_or(&self.endpoint)
    }
}

/// The launcher's host name when `[placement]` does not name it.
pub const DEFAULT_LAUNCHER_HOST: &str = "local";

impl Default for PlacementSection {
    fn default() -> Self {
        Self {
            launcher: DEFAULT_LAUNCHER_HOST.into(),
            nodes: Default::default(),
            hosts: Default::default(),
        }
    }
}

impl PlacementSection {
    /// Whether the section is the default one (nothing placed; not written out).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Whether some node runs on another host than the launcher's.
    pub fn is_distributed(&self) -> bool {
        self.nodes.values().any(|n| n.host != self.launcher)
    }

    /// The host of a node process named `name` (or of one of its instances).
    pub fn host_of<'a>(&'a self, names: &[&str]) -> &'a str {
        names
            .iter()
            .find_map(|n| self.nodes.get(*n))
            .map_or(self.launcher.as_str(), |p| p.host.as_str())
    }

    /// Checks host names and endpoints.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let host_ok = |h: &str| {
            !h.is_empty()
                && h.len() <= 64
                && h.chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        };
        if !host_ok(&self.launcher) {
            return Err(ConfigError::Invalid {
                key: "placement.launcher".into(),
                value: format!("{:?}", self.launcher),
                reason: "a host name is 1 to 64 letters, digits, `-`, `_` or `.`".into(),
            });
        }
        let mut seen = std::collections::BTreeMap::new();
        for (name, n) in &self.nodes {
            if !host_ok(&n.host) {
                return Err(ConfigError::Invalid {
                    key: format!("placement.nodes.{name}.host"),
                    value: format!("{:?}", n.host),
                    reason: "a host name is 1 to 64 letters, digits, `-`, `_` or `.`".into(),
                });
            }
            check_endpoint(&n.endpoint).map_err(|reason| ConfigError::Invalid {
                key: format!("placement.nodes.{name}.endpoint"),
                value: format!("{:?}", n.endpoint),
                reason,
            })?;
            if let Some(other) = seen.insert(n.endpoint.clone(), name.clone()) {
                return Err(ConfigError::Invalid {
                    key: format!("placement.nodes.{name}.endpoint"),
                    value: format!("{:?}", n.endpoint),
                    reason: format!("{other} listens there already: every node has its own"),
                });
            }
            if let Some(c) = &n.connect {
                check_endpoint(c).map_err(|reason| ConfigError::Invalid {
                    key: format!("placement.nodes.{name}.connect"),
                    value: format!("{c:?}"),
                    reason,
                })?;
            }
        }
        for (host, h) in &self.hosts {
            let key = format!("placement.hosts.{host}.agent");
            if !host_ok(host) {
                return Err(ConfigError::Invalid {
                    key,
                    value: format!("{host:?}"),
                    reason: "a host name is 1 to 64 letters, digits, `-`, `_` or `.`".into(),
                });
            }
            let invalid = |reason: String| ConfigError::Invalid {
                key: key.clone(),
                value: format!("{:?}", h.agent),
                reason,
            };
            check_endpoint(&h.agent).map_err(&invalid)?;
            if *host == self.launcher {
                return Err(invalid(format!(
                    "{host} is the launcher's host: emslev run starts its nodes itself"
                )));
            }
            if !self.nodes.values().any(|n| n.host == *host) {
                return Err(invalid(format!("no node is placed on host {host}")));
            }
            if let Some(other) = seen.get(&h.agent) {
                return Err(invalid(format!(
                    "{other} listens there: the agent needs an endpoint of its own"
                )));
            }
        }
        Ok(())
    }
}

/// Checks a Zenoh TCP endpoint `tcp/HOST:PORT` (an IPv4 or IPv6 address or a host name).
pub fn check_endpoint(e: &str) -> Result<(), String> {
    let Some(rest) = e.strip_prefix("tcp/") else {
        return Err("must be tcp/ADDRESS:PORT (Zenoh over TCP)".into());
    };
    let Some((host, port)) = rest.rsplit_once(':') else {
        return Err("must be tcp/ADDRESS:PORT (no port given)".into());
    };
    match port.parse::<u16>() {
        Ok(p) if p > 0 => {}
        _ => return Err(format!("port `{port}` must be 1 to 65535")),
    }
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let ok = host.parse::<std::net::IpAddr>().is_ok()
        || (!host.is_empty()
            && host
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '.')));
    if ok {
        Ok(())
    } else {
        Err(format!("`{host}` is no address or host name"))
    }
}
