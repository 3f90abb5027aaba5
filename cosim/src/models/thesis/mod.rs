//! The thesis's models (`rigid-fixed-current`, `rigid`, `coupled`): one magnet under a rigid
//! rail or the SDOF beam — the plant, the controller and, coupled, the track.

pub mod blocks;

use super::controller::ControllerBlock;
use super::guidance::{self, GuidanceBlock};
use crate::block::Block;
use crate::graph::{BlockSpec, Graph, GraphError, Stage};
use crate::msg::{names, AnyMsg, DeflectionMsg, MsgKind};
use crate::runner::{Clock, Engine, TickEngine};
use crate::scenario::{ModelKind, Scenario};

/// The thesis's model kinds.
pub struct Thesis;

impl super::Kind for Thesis {
    fn names(&self) -> Vec<&'static str> {
        vec!["rigid-fixed-current", "rigid", "coupled"]
    }

    fn graph(&self, s: &Scenario) -> Result<Graph, GraphError> {
        graph(s)
    }

    fn block(&self, spec: &BlockSpec, s: &Scenario) -> Option<Box<dyn Block>> {
        Some(Box::new(block(spec, s)?))
    }

    fn engine(&self, g: Graph, s: &Scenario) -> Result<Box<dyn Engine>, GraphError> {
        let blocks = super::blocks_of(&g, |spec| block(spec, s))?;
        Ok(Box::new(TickEngine::new(g, blocks, Clock::of(s))))
    }

    fn reads(&self, spec: &BlockSpec) -> Option<&'static [&'static str]> {
        Some(match spec.kind.as_str() {
            "plant" => &[
                "model",
                "vehicle",
                "magnet",
                "track",
                "initial",
                "sim",
                "irregularity",
                "actuator",
                "guidance",
                "curve",
                "gust",
            ],
            "track" => &["model", "vehicle", "magnet", "track", "initial", "sim"],
            "controller" => &[
                "model",
                "vehicle",
                "magnet",
                "controller",
                "initial",
                "sim",
                "actuator",
            ],
            "guidance" => &["vehicle", "guidance", "sim"],
            _ => return None,
        })
    }

    fn watch(&self) -> super::Watch {
        super::Watch {
            state: names::STATE,
            rail: Some(names::DEFLECTION),
        }
    }

    fn rail(&self, m: &AnyMsg) -> Option<DeflectionMsg> {
        match m {
            AnyMsg::DeflectionMsg(d) => Some(*d),
            _ => None,
        }
    }
}

crate::block_enum! {
    /// A block of the thesis's models.
    pub enum ThesisBlock {
        Plant(blocks::PlantBlock),
        Track(blocks::TrackBlock),
        Controller(ControllerBlock),
        Guidance(GuidanceBlock),
    }
}

/// The block for a spec of the thesis's graph.
pub fn block(spec: &BlockSpec, s: &Scenario) -> Option<ThesisBlock> {
    Some(match spec.kind.as_str() {
        "plant" => blocks::PlantBlock::new(spec, s).into(),
        "track" => blocks::TrackBlock::new(spec, s).into(),
        "controller" => ControllerBlock::new(spec, s).into(),
        "guidance" => GuidanceBlock::new(spec, s)?.into(),
        _ => return None,
    })
}

/// The graph of a scenario of the thesis's models: its one magnet — plant and controller, and
/// the track for the coupled model — with the scenario's latency on its links.
pub fn graph(s: &Scenario) -> Result<Graph, GraphError> {
    use MsgKind as K;
    let coupled = s.model.kind == ModelKind::Coupled;
    let mut blocks = Vec::new();
    if coupled {
        blocks.push(
            BlockSpec::new("track", "track")
                .output(
                    "deflection",
                    names::DEFLECTION,
                    K::DeflectionMsg,
                    Stage::Output,
                    true,
                )
                .input("force", names::FORCE, K::ForceMsg, Stage::Advance),
        );
    }
    let mut plant = BlockSpec::new("plant", "plant");
    if coupled {
        plant = plant.input(
            "deflection",
            names::DEFLECTION,
            K::DeflectionMsg,
            Stage::Output,
        );
    }
    plant = plant.output("sensor", names::SENSOR, K::SensorMsg, Stage::Output, true);
    if coupled {
        plant = plant.output("force", names::FORCE, K::ForceMsg, Stage::Output, true);
    }
    plant = plant
        .output("events", names::EVENTS, K::EventMsg, Stage::Output, false)
        .input("voltage", names::VOLTAGE, K::VoltageMsg, Stage::Advance)
        .output(
            "state",
            names::STATE,
            K::PlantStateMsg,
            Stage::Advance,
            true,
        );
    if s.guidance.is_some() {
        plant = guidance::ports(plant, s);
    }
    blocks.push(plant);
    blocks.push(
        BlockSpec::new("controller", "controller")
            .input("sensor", names::SENSOR, K::SensorMsg, Stage::Output)
            .every(s.controller.period_ticks)
            .output(
                "voltage",
                names::VOLTAGE,
                K::VoltageMsg,
                Stage::Output,
                true,
            ),
    );
    if s.guidance.is_some() {
        blocks.extend(guidance::controller_specs(s));
    }
    let mut g = Graph::new(blocks)?;
    let plan = crate::latency::LatencyPlan::of(s);
    for l in crate::latency::Link::ALL {
        let (block, topic) = l.endpoint();
        if let Some(p) = g.port_mut(block, topic) {
            p.link = plan.link(l);
        }
    }
    g.link_entries(s)?;
    g.group_processes(s)?;
    Ok(g)
}
