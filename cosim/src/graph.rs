//! The co-simulation graph as data: block instances, their ports, the links between them,
//! the latency on each link, and the per-tick schedule derived from what each block declares.
//!
//! A block declares, per input port, whether its outputs of tick k read it
//! ([`Stage::Output`]: Moore blocks read nothing there, a Mealy block reads its measurement) or
//! only its advance over [t_k, t_{k+1}] does ([`Stage::Advance`]); and per output port whether
//! it is produced with the outputs of tick k or after the advance inputs arrived (a record-only
//! sample such as the plant state with the applied voltage). That is MODEL.md's tick semantics,
//! stated once: every runner ([`crate::runner`]) calls the same blocks in the order
//! [`Graph::order`] gives.

use crate::latency::LinkPlan;
use crate::msg::MsgKind;
use crate::scenario::Scenario;
use std::collections::BTreeMap;

/// When a port is read or written within tick k.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Input: the block's outputs of tick k depend on it. Output: produced with them.
    Output,
    /// Input: only the advance over [t_k, t_{k+1}] uses it (held constant). Output: produced
    /// once those inputs arrived, before the advance.
    Advance,
}

/// An input port of a block instance.
#[derive(Debug, Clone, PartialEq)]
pub struct InPort {
    /// Port name within the block type (`voltage`).
    pub name: &'static str,
    /// Topic it subscribes to.
    pub topic: String,
    /// Message type.
    pub kind: MsgKind,
    /// Which phase of the tick reads it.
    pub stage: Stage,
    /// Latency on the link into this port.
    pub link: LinkPlan,
    /// The block reads this input only at ticks k ≡ 0 (mod `every`) — a digital controller's
    /// sampling instants — and its outputs between them do not depend on it (1: every tick).
    /// A runner then needs the input only at those ticks, so the block may run up to
    /// `every` − 1 ticks ahead of its producer: the lookahead a controller period gives the
    /// links out of the controller. The end of the producer is noticed at a sampling tick too.
    pub every: u64,
}

/// An output port of a block instance.
#[derive(Debug, Clone, PartialEq)]
pub struct OutPort {
    /// Port name within the block type (`sensor`).
    pub name: &'static str,
    /// Topic it publishes.
    pub topic: String,
    /// Message type.
    pub kind: MsgKind,
    /// Which phase of the tick produces it.
    pub stage: Stage,
    /// One sample every tick (lockstep data) or now and then (events).
    pub per_tick: bool,
}

/// A block instance: its type, name and ports.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockSpec {
    /// Block type (`plant`, `track`, `controller`, or a type a test defines).
    pub kind: String,
    /// Instance name, unique in the graph (`plant`, `controller/2`); also the node's name.
    pub name: String,
    /// Inputs, in the order the block reads them.
    pub inputs: Vec<InPort>,
    /// Outputs, in the order the block writes them.
    pub outputs: Vec<OutPort>,
}

impl BlockSpec {
    /// A block with no ports yet.
    pub fn new(kind: &str, name: &str) -> Self {
        Self {
            kind: kind.to_string(),
            name: name.to_string(),
            inputs: Vec::new(),
            outputs: Vec::new(),
        }
    }

    /// Adds an input.
    pub fn input(mut self, name: &'static str, topic: &str, kind: MsgKind, stage: Stage) -> Self {
        self.inputs.push(InPort {
            name,
            topic: topic.to_string(),
            kind,
            stage,
            link: LinkPlan::default(),
            every: 1,
        });
        self
    }

    /// The last input added is read only every `n` ticks ([`InPort::every`]).
    pub fn every(mut self, n: u64) -> Self {
        if let Some(p) = self.inputs.last_mut() {
            p.every = n.max(1);
        }
        self
    }

    /// Adds an output.
    pub fn output(
        mut self,
        name: &'static str,
        topic: &str,
        kind: MsgKind,
        stage: Stage,
        per_tick: bool,
    ) -> Self {
        self.outputs.push(OutPort {
            name,
            topic: topic.to_string(),
            kind,
            stage,
            per_tick,
        });
        self
    }

    /// Index of the input port `name`.
    pub fn input_index(&self, name: &str) -> Option<usize> {
        self.inputs.iter().position(|p| p.name == name)
    }

    /// Index of the output port `name`.
    pub fn output_index(&self, name: &str) -> Option<usize> {
        self.outputs.iter().position(|p| p.name == name)
    }
}

/// One recorded channel: an output port of a block.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// Topic (MCAP channel name).
    pub topic: String,
    /// Message type.
    pub kind: MsgKind,
    /// One sample per tick.
    pub per_tick: bool,
    /// Producing block (index in [`Graph::blocks`]) and its output port.
    pub producer: (usize, usize),
}

/// A graph that cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// No model kind runs the scenario's `model.kind`.
    #[error("no model kind runs model.kind = `{0}`")]
    NoKind(String),
    /// Two blocks with one name.
    #[error("two blocks are named `{0}`")]
    DuplicateBlock(String),
    /// Two outputs on one topic.
    #[error("topic {topic} is published by both {a} and {b}")]
    DuplicateTopic {
        /// Topic.
        topic: String,
        /// First producer.
        a: String,
        /// Second producer.
        b: String,
    },
    /// An input nobody publishes.
    #[error("{block}.{port} subscribes to {topic}, which no block publishes")]
    Unconnected {
        /// Block.
        block: String,
        /// Port.
        port: &'static str,
        /// Topic.
        topic: String,
    },
    /// Input and output disagree on the message type.
    #[error("{block}.{port} expects {want:?} on {topic}, which carries {got:?}")]
    TypeMismatch {
        /// Block.
        block: String,
        /// Port.
        port: &'static str,
        /// Topic.
        topic: String,
        /// Input's type.
        want: MsgKind,
        /// Output's type.
        got: MsgKind,
    },
    /// The same-tick dependencies form a cycle (an algebraic loop).
    #[error("the outputs of tick k depend on each other around {0}: an algebraic loop")]
    AlgebraicLoop(String),
    /// A block type no runner here can build.
    #[error("no block type `{0}`")]
    UnknownBlock(String),
    /// An input reading a channel that has no sample every tick.
    #[error("{block}.{port} reads {topic}, which has no sample every tick")]
    NotPerTick {
        /// Block.
        block: String,
        /// Port.
        port: &'static str,
        /// Topic.
        topic: String,
    },
    /// `[processes]` cannot be followed.
    #[error("{0}")]
    BadProcess(String),
    /// A block's model cannot be built from the scenario.
    #[error("{key}: {reason}")]
    Model {
        /// The scenario key.
        key: &'static str,
        /// Why.
        reason: String,
    },
    /// A `[blocks."NAME"]` FMU entry that cannot run.
    #[error("{key}: {reason}")]
    Fmu {
        /// The scenario key (`blocks.controller.inputs.u`).
        key: String,
        /// Why.
        reason: String,
    },
    /// A latency entry names no link of the graph.
    #[error("latency: no link into {block} on {topic}")]
    NoSuchLink {
        /// Consumer.
        block: String,
        /// Topic.
        topic: String,
    },
}

/// The co-simulation graph: blocks, channels, and the schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    /// Block instances.
    pub blocks: Vec<BlockSpec>,
    /// Every output port, in recording order (schedule order, ports in declared order).
    pub channels: Vec<Channel>,
    /// Block indices in the order their outputs of a tick are computed (producers first).
    pub order: Vec<usize>,
    /// For every block and input port: the channel it reads.
    pub sources: Vec<Vec<usize>>,
    /// The co-simulation's processes: each a group of blocks of one type run in one thread
    /// (every block alone unless the scenario's `[processes]` groups it).
    pub processes: Vec<Process>,
}

/// One process of a co-simulation: its name and its blocks, in schedule order.
#[derive(Debug, Clone, PartialEq)]
pub struct Process {
    /// Its name: the block's name, or the members' joined with `+` (`controller/1+controller/2`).
    pub name: String,
    /// Block indices, in schedule order.
    pub members: Vec<usize>,
}

impl Process {
    /// The progress code the process reports under besides its members' (its first member).
    pub fn code(&self) -> u64 {
        self.members.first().copied().unwrap_or(0) as u64
    }
}

impl Graph {
    /// Checks and schedules a set of blocks.
    pub fn new(blocks: Vec<BlockSpec>) -> Result<Self, GraphError> {
        let mut names = BTreeMap::new();
        let mut producers: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
        for (b, spec) in blocks.iter().enumerate() {
            if names.insert(spec.name.as_str(), b).is_some() {
                return Err(GraphError::DuplicateBlock(spec.name.clone()));
            }
            for (o, port) in spec.outputs.iter().enumerate() {
                if let Some(&(pb, _)) = producers.get(port.topic.as_str()) {
                    return Err(GraphError::DuplicateTopic {
                        topic: port.topic.clone(),
                        a: blocks[pb].name.clone(),
                        b: spec.name.clone(),
                    });
                }
                producers.insert(port.topic.as_str(), (b, o));
            }
        }
        // Same-tick dependencies: b's Output-stage inputs come from producers' Output-stage
        // outputs of the same tick; Advance-stage reads wait for anything of tick k.
        let mut deps: Vec<Vec<usize>> = vec![Vec::new(); blocks.len()];
        for (b, spec) in blocks.iter().enumerate() {
            for port in &spec.inputs {
                let Some(&(pb, po)) = producers.get(port.topic.as_str()) else {
                    return Err(GraphError::Unconnected {
                        block: spec.name.clone(),
                        port: port.name,
                        topic: port.topic.clone(),
                    });
                };
                let out = &blocks[pb].outputs[po];
                if out.kind != port.kind {
                    return Err(GraphError::TypeMismatch {
                        block: spec.name.clone(),
                        port: port.name,
                        topic: port.topic.clone(),
                        want: port.kind,
                        got: out.kind,
                    });
                }
                if !out.per_tick {
                    return Err(GraphError::NotPerTick {
                        block: spec.name.clone(),
                        port: port.name,
                        topic: port.topic.clone(),
                    });
                }
                if port.stage == Stage::Output {
                    if out.stage == Stage::Advance {
                        // Produced only after the producer's advance inputs: a same-tick read
                        // of it would need the whole tick first.
                        return Err(GraphError::AlgebraicLoop(format!(
                            "{}.{} reading {} (produced after the advance inputs)",
                            spec.name, port.name, port.topic
                        )));
                    }
                    deps[b].push(pb);
                }
            }
        }
        // Kahn's algorithm, lowest index first among the ready blocks (a stable order).
        let mut indeg: Vec<usize> = deps.iter().map(|d| d.len()).collect();
        let mut order = Vec::with_capacity(blocks.len());
        let mut done = vec![false; blocks.len()];
        while order.len() < blocks.len() {
            let Some(next) = (0..blocks.len()).find(|&b| !done[b] && indeg[b] == 0) else {
                let stuck = (0..blocks.len()).find(|&b| !done[b]).unwrap_or(0);
                return Err(GraphError::AlgebraicLoop(blocks[stuck].name.clone()));
            };
            done[next] = true;
            order.push(next);
            for (b, d) in deps.iter().enumerate() {
                indeg[b] -= d.iter().filter(|&&p| p == next).count();
            }
        }
        // An advance-stage read of a sample produced in the hold phase needs its producer's hold
        // first: in schedule order.
        let pos = |b: usize| order.iter().position(|&x| x == b).unwrap_or(0);
        for (b, spec) in blocks.iter().enumerate() {
            for port in &spec.inputs {
                let (pb, po) = producers[port.topic.as_str()];
                if port.stage == Stage::Advance
                    && blocks[pb].outputs[po].stage == Stage::Advance
                    && pos(pb) >= pos(b)
                {
                    return Err(GraphError::AlgebraicLoop(format!(
                        "{}.{} reading {} (held by {} after it)",
                        spec.name, port.name, port.topic, blocks[pb].name
                    )));
                }
            }
        }
        let mut channels = Vec::new();
        let mut channel_of: BTreeMap<String, usize> = BTreeMap::new();
        for &b in &order {
            for (o, port) in blocks[b].outputs.iter().enumerate() {
                channel_of.insert(port.topic.clone(), channels.len());
                channels.push(Channel {
                    topic: port.topic.clone(),
                    kind: port.kind,
                    per_tick: port.per_tick,
                    producer: (b, o),
                });
            }
        }
        let sources = blocks
            .iter()
            .map(|spec| {
                spec.inputs
                    .iter()
                    .map(|p| channel_of[p.topic.as_str()])
                    .collect()
            })
            .collect();
        let processes = order
            .iter()
            .map(|&b| Process {
                name: blocks[b].name.clone(),
                members: vec![b],
            })
            .collect();
        Ok(Self {
            blocks,
            channels,
            order,
            sources,
            processes,
        })
    }

    /// Groups blocks into processes as the scenario's `[processes]` says.
    pub fn group_processes(&mut self, s: &Scenario) -> Result<(), GraphError> {
        let mut owner: Vec<Option<usize>> = vec![None; self.blocks.len()];
        let mut groups: Vec<Vec<usize>> = Vec::new();
        for (gi, names) in s.processes.groups.iter().enumerate() {
            let mut members = Vec::new();
            for n in names {
                let found: Vec<usize> = match n.strip_suffix("/*") {
                    Some(kind) => self.instances_of(kind).collect(),
                    None => self.block(n).into_iter().collect(),
                };
                if found.is_empty() {
                    return Err(GraphError::BadProcess(format!(
                        "processes.groups names `{n}`, which is no block of this scenario's graph (it has: {})",
                        self.blocks.iter().map(|b| b.name.as_str()).collect::<Vec<_>>().join(", ")
                    )));
                }
                for b in found {
                    if let Some(o) = owner[b] {
                        if o != gi {
                            return Err(GraphError::BadProcess(format!(
                                "processes.groups puts `{}` in two groups",
                                self.blocks[b].name
                            )));
                        }
                        continue;
                    }
                    owner[b] = Some(gi);
                    members.push(b);
                }
            }
            if let Some(&first) = members.first() {
                if let Some(&other) = members
                    .iter()
                    .find(|&&b| self.blocks[b].kind != self.blocks[first].kind)
                {
                    return Err(GraphError::BadProcess(format!(
                        "processes.groups puts a {} and a {} in one process: a process runs blocks of one type",
                        self.blocks[first].kind, self.blocks[other].kind
                    )));
                }
            }
            groups.push(members);
        }
        let pos = |b: usize| self.order.iter().position(|&x| x == b).unwrap_or(0);
        let mut procs = Vec::new();
        let mut placed = vec![false; groups.len()];
        for &b in &self.order {
            match owner[b] {
                None => procs.push(Process {
                    name: self.blocks[b].name.clone(),
                    members: vec![b],
                }),
                Some(gi) if !placed[gi] => {
                    placed[gi] = true;
                    let mut m = groups[gi].clone();
                    m.sort_by_key(|&x| pos(x));
                    procs.push(Process {
                        name: m
                            .iter()
                            .map(|&x| self.blocks[x].name.as_str())
                            .collect::<Vec<_>>()
                            .join("+"),
                        members: m,
                    });
                }
                Some(_) => {}
            }
        }
        self.processes = procs;
        Ok(())
    }

    /// The process that runs block `b`.
    pub fn process_of(&self, b: usize) -> Option<&Process> {
        self.processes.iter().find(|p| p.members.contains(&b))
    }

    /// Puts the scenario's `[[latency.link]]` entries on their links.
    pub fn link_entries(&mut self, s: &Scenario) -> Result<(), GraphError> {
        let g = self;
        for (i, e) in s.latency.links.iter().enumerate() {
            let link = crate::latency::LinkPlan::of_entry(e, s.sim.tick_s, s.sim.seed, i);
            match g.port_mut(&e.to, &e.topic) {
                Some(p) => p.link = link,
                None => {
                    return Err(GraphError::NoSuchLink {
                        block: e.to.clone(),
                        topic: e.topic.clone(),
                    })
                }
            }
        }
        Ok(())
    }

    /// The input port of `block` on `topic`.
    pub fn port_mut(&mut self, block: &str, topic: &str) -> Option<&mut InPort> {
        self.blocks
            .iter_mut()
            .find(|b| b.name == block)?
            .inputs
            .iter_mut()
            .find(|p| p.topic == topic)
    }

    /// Index of the block named `name`.
    pub fn block(&self, name: &str) -> Option<usize> {
        self.blocks.iter().position(|b| b.name == name)
    }

    /// Indices of the blocks of a type.
    pub fn instances_of<'a>(&'a self, kind: &'a str) -> impl Iterator<Item = usize> + 'a {
        self.blocks
            .iter()
            .enumerate()
            .filter(move |(_, b)| b.kind == kind)
            .map(|(i, _)| i)
    }

    /// How many blocks subscribe to a topic (the recorder not counted).
    pub fn consumers(&self, topic: &str) -> usize {
        self.blocks
            .iter()
            .flat_map(|b| &b.inputs)
            .filter(|p| p.topic == topic)
            .count()
    }

    /// The channel of a topic.
    pub fn channel(&self, topic: &str) -> Option<usize> {
        self.channels.iter().position(|c| c.topic == topic)
    }

    /// The injected fixed delay around the control loop: the links into every controller and
    /// back into the plant on the controllers' outputs, for one controller  [ticks].
    pub fn loop_delay_ticks(&self) -> u64 {
        let Some(c) = self.instances_of("controller").next() else {
            return 0;
        };
        let ctrl = &self.blocks[c];
        let into: u64 = ctrl
            .inputs
            .iter()
            .map(|p| p.link.delay_ticks)
            .max()
            .unwrap_or(0);
        let back: u64 = ctrl
            .outputs
            .iter()
            .flat_map(|o| {
                self.links()
                    .filter(move |(_, p)| p.topic == o.topic)
                    .map(|(_, p)| p.link.delay_ticks)
            })
            .max()
            .unwrap_or(0);
        into + back
    }

    /// A one-line description of the latency on the links, with the loop delay.
    pub fn describe_latency(&self, tick_s: f64) -> String {
        let parts: Vec<String> = self
            .links()
            .filter(|(_, p)| !p.link.is_identity())
            .map(|(b, p)| {
                let name = crate::latency::Link::ALL
                    .iter()
                    .find(|l| l.endpoint() == (b.name.as_str(), p.topic.as_str()))
                    .map_or_else(|| format!("{}<{}", b.name, p.topic), |l| l.name().into());
                p.link.describe(&name)
            })
            .collect();
        let injected = if parts.is_empty() {
            "none injected".to_string()
        } else {
            parts.join("; ")
        };
        let d = self.loop_delay_ticks();
        format!(
            "{injected}; loop delay {:.3} µs = {d} injected ticks + h/2 ({:.3} µs)",
            (d as f64 + 0.5) * tick_s * 1e6,
            0.5 * tick_s * 1e6
        )
    }

    /// Every link with its plan: (consumer block, input port).
    pub fn links(&self) -> impl Iterator<Item = (&BlockSpec, &InPort)> {
        self.blocks
            .iter()
            .flat_map(|b| b.inputs.iter().map(move |p| (b, p)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(kind: &str) -> Scenario {
        Scenario::from_toml_str("", "t", &[format!("model.kind={kind}")]).unwrap()
    }

    #[test]
    fn the_coupled_graph_schedules_track_plant_controller() {
        let g = Graph::of(&scenario("coupled")).unwrap();
        let names: Vec<&str> = g.order.iter().map(|&b| g.blocks[b].name.as_str()).collect();
        assert_eq!(names, ["track", "plant", "controller"]);
        let topics: Vec<&str> = g.channels.iter().map(|c| c.topic.as_str()).collect();
        assert_eq!(
            topics,
            [
                "/track/deflection",
                "/plant/sensor",
                "/plant/force",
                "/events",
                "/plant/state",
                "/controller/voltage"
            ]
        );
        assert_eq!(g.consumers("/plant/sensor"), 1);
        assert_eq!(g.consumers("/plant/state"), 0);
        let rigid = Graph::of(&scenario("rigid")).unwrap();
        assert_eq!(rigid.blocks.len(), 2);
        assert!(rigid.channel("/track/deflection").is_none());
    }

    #[test]
    fn latency_keys_land_on_their_links() {
        let s = Scenario::from_toml_str(
            "[latency]\nsensor_ticks = 3\nforce_ticks = 2\n",
            "t",
            &["model.kind=coupled".to_string()],
        )
        .unwrap();
        let mut g = Graph::of(&s).unwrap();
        assert_eq!(
            g.port_mut("controller", "/plant/sensor")
                .unwrap()
                .link
                .delay_ticks,
            3
        );
        assert_eq!(
            g.port_mut("track", "/plant/force")
                .unwrap()
                .link
                .delay_ticks,
            2
        );
        assert_eq!(
            g.port_mut("plant", "/controller/voltage")
                .unwrap()
                .link
                .delay_ticks,
            0
        );
    }

    #[test]
    fn latency_attaches_to_any_link_by_consumer_and_topic() {
        let entry = "[[latency.link]]\nto = \"plant\"\ntopic = \"/track/deflection\"\ndelay_ticks = 4\njitter_ticks = 1\n";
        let s = Scenario::from_toml_str(entry, "t", &["model.kind=coupled".to_string()]).unwrap();
        let mut g = Graph::of(&s).unwrap();
        let l = g.port_mut("plant", "/track/deflection").unwrap().link;
        assert_eq!((l.delay_ticks, l.jitter_ticks), (4, 1));
        assert!(g
            .describe_latency(1e-5)
            .contains("deflection 4 ticks + 0..1 jitter"));
        // The same delay by entry and by the named key gives the same run.
        let by_key = Scenario::from_toml_str(
            "[latency]\nsensor_ticks = 6\n",
            "t",
            &["sim.duration_s=0.02".to_string()],
        )
        .unwrap();
        let by_entry = Scenario::from_toml_str(
            "[[latency.link]]\nto = \"controller\"\ntopic = \"/plant/sensor\"\ndelay_ticks = 6\n",
            "t",
            &["sim.duration_s=0.02".to_string()],
        )
        .unwrap();
        let run = |s: &Scenario| {
            crate::sim::simulate(
                s,
                &crate::sim::SimOptions {
                    engine: crate::sim::Engine::Tick,
                    ..Default::default()
                },
                &mut |_| {},
            )
            .unwrap()
            .samples
        };
        assert_eq!(run(&by_key), run(&by_entry));
        assert_eq!(Graph::of(&by_entry).unwrap().loop_delay_ticks(), 6);
        // A link that does not exist is refused when the scenario loads.
        let s = Scenario::from_toml_str(
            "[[latency.link]]\nto = \"track\"\ntopic = \"/plant/force\"\ndelay_ticks = 1\n",
            "t",
            &[],
        )
        .unwrap();
        let e = crate::models::validate(&s).unwrap_err().to_string();
        assert!(e.contains("no link into track on /plant/force"), "{e}");
        let e = Scenario::from_toml_str("[latency]\nsensor_s = 1e30\n", "t", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("latency.sensor_s = 1e30: is 1.000e35 ticks"),
            "{e}"
        );
    }

    #[test]
    fn bad_graphs_are_refused_by_name() {
        use MsgKind as K;
        let a = BlockSpec::new("x", "a")
            .input("i", "/b", K::ForceMsg, Stage::Output)
            .output("o", "/a", K::ForceMsg, Stage::Output, true);
        let b = BlockSpec::new("x", "b")
            .input("i", "/a", K::ForceMsg, Stage::Output)
            .output("o", "/b", K::ForceMsg, Stage::Output, true);
        assert!(matches!(
            Graph::new(vec![a.clone(), b.clone()]),
            Err(GraphError::AlgebraicLoop(_))
        ));
        // Breaking the loop with an advance-stage read makes it schedulable.
        let mut b2 = b.clone();
        b2.inputs[0].stage = Stage::Advance;
        let g = Graph::new(vec![a.clone(), b2]).unwrap();
        assert_eq!(g.order, vec![1, 0]);
        let c = BlockSpec::new("x", "c").input("i", "/nowhere", K::ForceMsg, Stage::Output);
        assert!(matches!(
            Graph::new(vec![c]),
            Err(GraphError::Unconnected { .. })
        ));
        let source = BlockSpec::new("x", "s").output("o", "/a", K::ForceMsg, Stage::Output, true);
        let d = BlockSpec::new("x", "d").input("i", "/a", K::SensorMsg, Stage::Advance);
        assert!(matches!(
            Graph::new(vec![source.clone(), d]),
            Err(GraphError::TypeMismatch { .. })
        ));
        let events = BlockSpec::new("x", "e").output("o", "/e", K::EventMsg, Stage::Output, false);
        let reader = BlockSpec::new("x", "r").input("i", "/e", K::EventMsg, Stage::Advance);
        assert!(matches!(
            Graph::new(vec![events, reader]),
            Err(GraphError::NotPerTick { .. })
        ));
        assert!(matches!(
            Graph::new(vec![a.clone(), a]),
            Err(GraphError::DuplicateBlock(_))
        ));
    }
}
