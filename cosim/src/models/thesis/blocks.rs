//! The thesis's plant (vehicle + magnet) and track (the SDOF beam) blocks.

use crate::block::{input, run_events, Block, Flow, Inputs, Outbox};
use crate::graph::BlockSpec;
use crate::model::{PlantStep, SensorSample, TrackStep};
use crate::msg::{
    DeflectionMsg, EventKindCode, ForceMsg, Header, PlantStateMsg, SensorMsg, VoltageMsg,
};
use crate::scenario::{ModelKind, Scenario};

/// Port indices the plant looks up once.
#[derive(Debug, Clone, Copy)]
struct PlantPorts {
    deflection: Option<usize>,
    voltage: usize,
    sensor: usize,
    force: Option<usize>,
    events: usize,
    state: usize,
}

/// The plant (vehicle + magnet), a Moore block: y_k and F_k from the state at t_k and the
/// deflection w_k under the magnet; the state sample of tick k once u_k is known; then RK4
/// over the tick holding u_k and w_k. Ends the run at rail contact, falling away, a
/// non-finite state ([`EventKindCode::Diverged`]) or the last tick.
pub struct PlantBlock {
    spec: BlockSpec,
    ports: PlantPorts,
    step: PlantStep,
    last_tick: u64,
    tick_s: f64,
    gap_limit_m: f64,
    fixed_current: bool,
    u0: f64,
    held: (f64, f64, f64),
    y: SensorSample,
    sway: Option<Box<super::super::guidance::Sway>>,
}

impl PlantBlock {
    /// The plant of a scenario for the graph's spec of it.
    pub fn new(spec: &BlockSpec, s: &Scenario) -> Self {
        let idx = |n: &str| spec.output_index(n).unwrap_or(usize::MAX);
        Self {
            ports: PlantPorts {
                deflection: spec.input_index("deflection"),
                voltage: spec.input_index("voltage").unwrap_or(usize::MAX),
                sensor: idx("sensor"),
                force: spec.output_index("force"),
                events: idx("events"),
                state: idx("state"),
            },
            spec: spec.clone(),
            step: PlantStep::from_scenario(s),
            last_tick: s.ticks(),
            tick_s: s.sim.tick_s,
            gap_limit_m: s.gap_limit_m(),
            fixed_current: s.model.kind == ModelKind::RigidFixedCurrent,
            u0: s.params().eq_voltage_v(),
            held: (0.0, 0.0, 0.0),
            y: SensorSample::default(),
            sway: super::super::guidance::Sway::new(spec, s).map(Box::new),
        }
    }
}

impl Block for PlantBlock {
    fn spec(&self) -> &BlockSpec {
        &self.spec
    }

    fn output(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
        let (w, wd) = match self.ports.deflection {
            Some(i) => {
                let d: DeflectionMsg = input(inputs, i);
                (d.deflection_m, d.deflection_rate_m_s)
            }
            None => (0.0, 0.0),
        };
        let y = self.step.output(w, wd);
        self.y = y;
        self.held = (self.u0, w, wd);
        // A magnet that struck the rail inside the last tick: that is the event, whatever the
        // blown-up step left (a gap past the limit, a non-finite one).
        let event = if self.step.touched_rail || y.gap_m <= 0.0 {
            Some(EventKindCode::RailContact)
        } else if !(y.gap_m.is_finite() && y.current_a.is_finite() && y.velocity_m_s.is_finite()) {
            Some(EventKindCode::Diverged)
        } else if y.gap_m >= self.gap_limit_m {
            Some(EventKindCode::FellAway)
        } else if k == self.last_tick {
            Some(EventKindCode::RunCompleted)
        } else {
            None
        };
        out.put(
            self.ports.sensor,
            SensorMsg {
                header: Header::default(),
                gap_m: y.gap_m,
                gap_rate_m_s: y.gap_rate_m_s,
                current_a: y.current_a,
                position_m: y.position_m,
                velocity_m_s: y.velocity_m_s,
            },
        );
        if let Some(f) = self.ports.force {
            out.put(
                f,
                ForceMsg {
                    header: Header::default(),
                    force_n: y.force_n,
                },
            );
        }
        let mut event = event.map(|e| {
            let value = if e == EventKindCode::RunCompleted {
                self.last_tick as f64
            } else {
                y.gap_m
            };
            (e, value)
        });
        if let Some(sway) = &mut self.sway {
            sway.couple(
                k,
                std::slice::from_mut(&mut self.step.params),
                std::iter::once((y.force_n, y.gap_m)),
            );
            // The body's heave ends the run first; its sway then (a guidance magnet at its rail).
            let lateral = sway.output(k, inputs, out);
            if event.is_none_or(|(e, _)| e == EventKindCode::RunCompleted) {
                event = lateral.or(event);
            }
        }
        run_events(out, self.ports.events, k, self.last_tick, event)
    }

    fn hold(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) {
        if let Some(sway) = &mut self.sway {
            sway.hold(k, inputs, out);
        }
        let v: VoltageMsg = input(inputs, self.ports.voltage);
        let applied = if self.fixed_current {
            self.u0
        } else {
            v.voltage_v
        };
        self.held.0 = applied;
        let y = self.y;
        out.put(
            self.ports.state,
            PlantStateMsg {
                header: Header::default(),
                position_m: y.position_m,
                velocity_m_s: y.velocity_m_s,
                current_a: y.current_a,
                gap_m: y.gap_m,
                force_n: y.force_n,
                voltage_v: applied,
            },
        );
    }

    fn advance(&mut self, k: u64, _inputs: &Inputs<'_>) {
        let (u, w, wd) = self.held;
        self.step.advance(u, w, wd, self.tick_s);
        if let Some(sway) = &mut self.sway {
            sway.advance(k);
        }
    }
}

/// The track: the first beam mode as an SDOF oscillator, a Moore block that publishes w_k,
/// ẇ_k and advances holding the magnet force F_k.
pub struct TrackBlock {
    spec: BlockSpec,
    deflection: usize,
    force: usize,
    step: TrackStep,
    tick_s: f64,
}

impl TrackBlock {
    /// The beam of a scenario for the graph's spec of it.
    pub fn new(spec: &BlockSpec, s: &Scenario) -> Self {
        Self {
            deflection: spec.output_index("deflection").unwrap_or(usize::MAX),
            force: spec.input_index("force").unwrap_or(usize::MAX),
            spec: spec.clone(),
            step: TrackStep::from_scenario(s),
            tick_s: s.sim.tick_s,
        }
    }
}

impl Block for TrackBlock {
    fn spec(&self) -> &BlockSpec {
        &self.spec
    }

    fn output(&mut self, _k: u64, _inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
        let (w, wd) = self.step.output();
        out.put(
            self.deflection,
            DeflectionMsg {
                header: Header::default(),
                deflection_m: w,
                deflection_rate_m_s: wd,
            },
        );
        Flow::Continue
    }

    fn advance(&mut self, _k: u64, inputs: &Inputs<'_>) {
        let f: ForceMsg = input(inputs, self.force);
        self.step.advance(f.force_n, self.tick_s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::Graph;
    use crate::models::controller::ControllerBlock;
    use crate::msg::Stamped;
    use crate::msg::{AnyMsg, EventMsg};

    /// A non-finite state is a `Diverged` event that ends the run, in the block itself, so
    /// every runner reports it the same way.
    #[test]
    fn a_non_finite_plant_state_is_a_diverged_event() {
        let s = Scenario::from_toml_str("", "t", &["model.kind=coupled".into()]).unwrap();
        let g = Graph::of(&s).unwrap();
        let spec = &g.blocks[g.block("plant").unwrap()];
        let mut plant = PlantBlock::new(spec, &s);
        let mut inputs: Vec<AnyMsg> = spec
            .inputs
            .iter()
            .map(|p| AnyMsg::default_of(p.kind))
            .collect();
        let d = spec.input_index("deflection").unwrap();
        inputs[d] = DeflectionMsg {
            deflection_m: f64::NAN,
            ..Default::default()
        }
        .into();
        let (flow, out) = crate::block::output_of(&mut plant, 5, &inputs);
        assert_eq!(flow, Flow::Last);
        let ev: Vec<EventMsg> = out.iter().filter_map(|(_, m)| m.get()).collect();
        assert_eq!(ev.len(), 1);
        assert_eq!(ev[0].kind, EventKindCode::Diverged as u64);
        assert!(ev[0].header().is_final());
        // And a finite state goes on.
        inputs[d] = DeflectionMsg::default().into();
        assert_eq!(
            crate::block::output_of(&mut plant, 5, &inputs).0,
            Flow::Continue
        );
    }

    /// A digital controller (period 5) needs its sensor only at sampling ticks when it runs
    /// ahead, every tick in the plain lockstep; either way its output and its end are the
    /// same: a FINAL sensor sample between samples ends it at the next sampling tick.
    #[test]
    fn a_sampled_input_is_needed_and_its_end_noticed_at_sampling_ticks_only() {
        use crate::runner::{BlockRun, Clock};
        let s = Scenario::from_toml_str("", "t", &["controller.period_ticks=5".into()]).unwrap();
        let g = Graph::of(&s).unwrap();
        let spec = &g.blocks[g.block("controller").unwrap()];
        assert_eq!(spec.inputs[0].every, 5);
        let sensor = |k: u64, fin: bool| -> AnyMsg {
            SensorMsg {
                header: crate::msg::Header::new(k, 10_000, fin),
                gap_m: 0.015 + k as f64 * 1e-5,
                ..Default::default()
            }
            .into()
        };
        let run = |ahead: bool| {
            let b: Box<dyn Block> = Box::new(ControllerBlock::new(spec, &s));
            let r = BlockRun::new(b, Clock::of(&s));
            if ahead {
                r
            } else {
                r.without_lookahead()
            }
        };
        let (mut a, mut p) = (run(true), run(false));
        let mut outs = [Vec::new(), Vec::new()];
        let mut needed = [Vec::new(), Vec::new()];
        for k in 0..12u64 {
            for (j, r) in [&mut a, &mut p].into_iter().enumerate() {
                if r.is_last() {
                    continue;
                }
                while let Some(t) = r.need(0, k) {
                    needed[j].push((k, t));
                    // The plant's last sample is tick 7.
                    r.feed(0, &sensor(t, t == 7));
                }
                let o: Vec<VoltageMsg> = r.output(k).filter_map(|(_, m)| m.get()).collect();
                outs[j].extend(o);
            }
        }
        // Ahead: samples 0, then 1..=5 at tick 5, 6..=7 at tick 10 (FINAL 7 ends the need).
        assert_eq!(
            needed[0],
            vec![
                (0, 0),
                (5, 1),
                (5, 2),
                (5, 3),
                (5, 4),
                (5, 5),
                (10, 6),
                (10, 7)
            ]
        );
        // The lockstep takes one a tick.
        assert_eq!(needed[1].len(), 8);
        assert!(needed[1].iter().all(|(k, t)| k == t));
        // Both end at tick 10 (the first sampling tick after the FINAL sample), bit for bit.
        assert_eq!(outs[0].len(), 11);
        assert!(outs[0].last().unwrap().header.is_final());
        let bits = |v: &[VoltageMsg]| -> Vec<(u64, u64, u64)> {
            v.iter()
                .map(|m| (m.header.tick, m.header.flags, m.voltage_v.to_bits()))
                .collect()
        };
        assert_eq!(bits(&outs[0]), bits(&outs[1]));
        // Held between samples.
        assert_eq!(outs[0][1].voltage_v, outs[0][4].voltage_v);
        assert_ne!(outs[0][4].voltage_v, outs[0][5].voltage_v);
    }
}
