//! The guideway model (`guideway`): a vehicle at speed with n magnets over the modal guideway
//! — the track, the vehicle (plant) and one controller per magnet, each magnet on its own
//! topics (`/magnet/j/…`).

pub mod blocks;

use super::chopper::ChopperBlock;
use super::controller::ControllerBlock;
use super::current::CurrentBlock;
use super::guidance::{self, GuidanceBlock};
use crate::block::Block;
use crate::graph::{BlockSpec, Graph, GraphError, Stage};
use crate::msg::{names, AnyMsg, DeflectionMsg, MsgKind};
use crate::runner::{Clock, Engine, TickEngine};
use crate::scenario::Scenario;

/// The guideway model kind.
pub struct Guideway;

impl super::Kind for Guideway {
    fn names(&self) -> Vec<&'static str> {
        vec!["guideway"]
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

    fn watch(&self) -> super::Watch {
        super::Watch {
            state: names::MAGNET1_STATE,
            rail: Some(names::MAGNET1_RAIL),
        }
    }

    /// The rail under magnet 1 as the deflection a summary reads: its deflection plus the
    /// irregularity (what the gap is measured from).
    fn rail(&self, m: &AnyMsg) -> Option<DeflectionMsg> {
        match m {
            AnyMsg::RailMsg(r) => Some(DeflectionMsg {
                header: r.header,
                deflection_m: r.deflection_m + r.irregularity_m,
                deflection_rate_m_s: r.rate_m_s,
            }),
            _ => None,
        }
    }
}

crate::block_enum! {
    /// A block of the guideway model.
    pub enum GuidewayKindBlock {
        Vehicle(blocks::VehicleBlock),
        Track(blocks::GuidewayBlock),
        Controller(ControllerBlock),
        Chopper(ChopperBlock),
        Current(CurrentBlock),
        Guidance(GuidanceBlock),
    }
}

/// The block for a spec of the guideway model's graph.
pub fn block(spec: &BlockSpec, s: &Scenario) -> Option<GuidewayKindBlock> {
    Some(match spec.kind.as_str() {
        "plant" => blocks::VehicleBlock::new(spec, s).into(),
        "track" => blocks::GuidewayBlock::new(spec, s).into(),
        "controller" => ControllerBlock::for_magnet(spec, s)?.into(),
        "chopper" => ChopperBlock::new(spec, s).into(),
        "current" => CurrentBlock::new(spec, s)?.into(),
        "guidance" => GuidanceBlock::new(spec, s)?.into(),
        _ => return None,
    })
}

/// The graph of the guideway model: the track, the vehicle (plant) with n magnets, and,
/// for a levitated vehicle, one controller instance per magnet (`controller/j`), every
/// magnet on its own topics (`/magnet/j/…`). With a chopper (`[actuator]` not ideal)
/// controller j commands `/magnet/j/command` and `chopper/j` puts what the coil gets on
/// `/magnet/j/voltage`. The named `[latency]` keys apply to every
/// magnet's link of that kind (magnet 1 with the run's draws, the others with their own
/// seeds); `[[latency.link]]` entries name one link.
pub fn graph(s: &Scenario) -> Result<Graph, GraphError> {
    use crate::latency::Link;
    use MsgKind as K;
    let n = s.vehicle.magnets_m.len();
    let levitated = s.vehicle.kind == crate::scenario::VehicleKind::Levitated;
    let mut track = BlockSpec::new("track", "track");
    for j in 1..=n {
        track = track.output(
            "rail",
            &names::magnet(j, "rail"),
            K::RailMsg,
            Stage::Output,
            true,
        );
    }
    track = track.output(
        "watch",
        names::TRACK_WATCH,
        K::TrackWatchMsg,
        Stage::Output,
        true,
    );
    for j in 1..=n {
        track = track.input(
            "force",
            &names::magnet(j, "force"),
            K::ForceMsg,
            Stage::Advance,
        );
    }
    let mut plant = BlockSpec::new("plant", "plant");
    for j in 1..=n {
        plant = plant.input("rail", &names::magnet(j, "rail"), K::RailMsg, Stage::Output);
    }
    for j in 1..=n {
        if levitated {
            plant = plant.output(
                "sensor",
                &names::magnet(j, "sensor"),
                K::SensorMsg,
                Stage::Output,
                true,
            );
        }
        plant = plant.output(
            "force",
            &names::magnet(j, "force"),
            K::ForceMsg,
            Stage::Output,
            true,
        );
    }
    plant = plant.output("events", names::EVENTS, K::EventMsg, Stage::Output, false);
    if levitated {
        for j in 1..=n {
            plant = plant.input(
                "voltage",
                &names::magnet(j, "voltage"),
                K::VoltageMsg,
                Stage::Advance,
            );
        }
    }
    for j in 1..=n {
        plant = plant.output(
            "state",
            &names::magnet(j, "state"),
            K::PlantStateMsg,
            Stage::Advance,
            true,
        );
    }
    plant = plant.output(
        "vehicle",
        names::VEHICLE_STATE,
        K::VehicleStateMsg,
        Stage::Advance,
        true,
    );
    if s.vehicle.rolls() {
        plant = plant.output(
            "roll",
            names::VEHICLE_ROLL,
            K::RollStateMsg,
            Stage::Advance,
            true,
        );
    }
    if let Some(m) = &s.vehicle.modules {
        for i in 1..=m.centres_m.len() {
            plant = plant.output(
                "module",
                &names::module(i),
                K::ModuleStateMsg,
                Stage::Advance,
                true,
            );
        }
    }
    if s.guidance.is_some() {
        plant = guidance::ports(plant, s);
    }
    if s.guidance.is_some() && s.guideway.lateral_modes > 0 {
        // The spans' lateral bending: the rails under the pair from the track, the lateral
        // forces on the body back to it (both Moore, like the magnets' rail and force).
        track = track
            .output(
                "lateral_rail",
                names::GUIDANCE_RAIL,
                K::LateralRailMsg,
                Stage::Output,
                true,
            )
            .input(
                "lateral_force",
                names::GUIDANCE_FORCE,
                K::LateralForceMsg,
                Stage::Advance,
            );
        plant = plant
            .input(
                "lateral_rail",
                names::GUIDANCE_RAIL,
                K::LateralRailMsg,
                Stage::Output,
            )
            .output(
                "lateral_force",
                names::GUIDANCE_FORCE,
                K::LateralForceMsg,
                Stage::Output,
                true,
            );
    }
    let mut blocks = vec![track, plant];
    if s.guidance.is_some() {
        blocks.extend(guidance::controller_specs(s));
    }
    if levitated {
        // Controller j → [current/j] → [chopper/j] → coil j: each stage on its own topic, the
        // last one's on /magnet/j/voltage.
        let chopper = s.actuator.has_chopper();
        let current = s.controller.output == crate::scenario::ControllerOutput::Current;
        let to_coil = |j: usize, from_chopper: bool| {
            names::magnet(
                j,
                if chopper && !from_chopper {
                    "command"
                } else {
                    "voltage"
                },
            )
        };
        // State feedback: every controller's observer reads every magnet's sensor (its own
        // first; each controller runs the same observer, so each magnet's controller stays a
        // block, a process, a link of its own).
        let lqr = s.controller.law == crate::scenario::ControllerLaw::Lqr;
        if lqr {
            crate::vehicle::StateFeedback::of(s).map_err(|reason| GraphError::Model {
                key: "controller.lqr",
                reason,
            })?;
        }
        for j in 1..=n {
            let mut c = BlockSpec::new("controller", &format!("controller/{j}")).input(
                "sensor",
                &names::magnet(j, "sensor"),
                K::SensorMsg,
                Stage::Output,
            );
            if lqr {
                for o in (1..=n).filter(|&o| o != j) {
                    c = c.input(
                        "sensors",
                        &names::magnet(o, "sensor"),
                        K::SensorMsg,
                        Stage::Output,
                    );
                }
            }
            let c = c.every(s.controller.period_ticks);
            blocks.push(if current {
                c.output(
                    "current",
                    &names::magnet(j, "current_command"),
                    K::CurrentCommandMsg,
                    Stage::Output,
                    true,
                )
            } else {
                c.output(
                    "voltage",
                    &to_coil(j, false),
                    K::VoltageMsg,
                    Stage::Output,
                    true,
                )
            });
        }
        // A stage between controller and coil: its command and the coil's current in, a
        // voltage out.
        let stage = |kind: &str, j: usize, command: &str, ck: MsgKind, out: String| {
            BlockSpec::new(kind, &format!("{kind}/{j}"))
                .input("command", &names::magnet(j, command), ck, Stage::Output)
                .input(
                    "sensor",
                    &names::magnet(j, "sensor"),
                    K::SensorMsg,
                    Stage::Output,
                )
                .output("voltage", &out, K::VoltageMsg, Stage::Output, true)
        };
        if current {
            blocks.extend((1..=n).map(|j| {
                stage(
                    "current",
                    j,
                    "current_command",
                    K::CurrentCommandMsg,
                    to_coil(j, false),
                )
            }));
        }
        if chopper {
            blocks.extend(
                (1..=n).map(|j| stage("chopper", j, "command", K::VoltageMsg, to_coil(j, true))),
            );
        }
    }
    let mut g = Graph::new(blocks)?;
    let plan = crate::latency::LatencyPlan::of(s);
    for j in 1..=n {
        for l in Link::ALL {
            let (block, topic) = match l {
                Link::Sensor => (format!("controller/{j}"), names::magnet(j, "sensor")),
                Link::Actuator => ("plant".to_string(), names::magnet(j, "voltage")),
                Link::Force => ("track".to_string(), names::magnet(j, "force")),
                Link::Deflection => ("plant".to_string(), names::magnet(j, "rail")),
            };
            if let Some(p) = g.port_mut(&block, &topic) {
                let mut link = plan.link(l);
                if j > 1 {
                    link.seed = crate::latency::splitmix(link.seed ^ j as u64);
                }
                p.link = link;
            }
        }
    }
    g.link_entries(s)?;
    g.group_processes(s)?;
    Ok(g)
}
