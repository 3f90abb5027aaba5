//! The guideway model's plant and track blocks (`model.kind = "guideway"`): the vehicle with n
//! magnets and the modal guideway under it, each magnet on its own topics (`/magnet/j/…`).
//! Their step logic is `emslev_model::vehicle`; these blocks move it through ports.
//!
//! Both are Moore blocks, like the thesis's plant and track: the track publishes the rail
//! under every magnet at t_k from its state at t_k and advances holding the magnets' forces
//! and places of tick k; the plant publishes every magnet's gap and force from its state at
//! t_k and the rail samples, then its state sample once the voltages of tick k are in, and
//! advances holding voltages and rail samples.

use crate::block::{input, Block, Flow, Inputs, Outbox};
use crate::graph::BlockSpec;
use crate::msg::{
    names, EventKindCode, ForceMsg, Header, LateralForceMsg, LateralRailMsg, ModuleStateMsg,
    PlantStateMsg, RailMsg, RollStateMsg, SensorMsg, TrackWatchMsg, VehicleStateMsg, VoltageMsg,
};
use crate::scenario::{Scenario, VehicleKind};
use emslev_model::irregularity::PathSampler;
use emslev_model::lateral_spans::SpanLoad;
use emslev_model::vehicle::{
    GuidewayTrack, MagnetSample, RailSample, Track, Vehicle, VehicleStep, ROLL,
};

fn out_port(spec: &BlockSpec, topic: &str) -> usize {
    spec.outputs
        .iter()
        .position(|p| p.topic == topic)
        .unwrap_or(usize::MAX)
}

fn in_port(spec: &BlockSpec, topic: &str) -> usize {
    spec.inputs
        .iter()
        .position(|p| p.topic == topic)
        .unwrap_or(usize::MAX)
}

/// The rail under every magnet at t = 0 (the track's static start plus the irregularity),
/// as the plant needs it to place the body before tick 0.
fn rail_at_start(s: &Scenario) -> Vec<f64> {
    let v = Vehicle::of(s);
    let mut t = Track::from_scenario(s);
    let profile = s.irregularity.profile(s.guideway.span_m);
    (0..v.magnets())
        .map(|j| {
            let x = v.x(j, 0.0);
            t.deflection(0, x).0 + profile.at(x)
        })
        .collect()
}

/// The spans' lateral bending under the guidance pair (`guideway.lateral_modes`): the
/// rails carry the reaction of the pair's lateral forces at every magnet station and the pair
/// sees the share-weighted mean of their deflection ([`SpanLoad`]).
pub struct LateralSpans {
    track: GuidewayTrack,
    rail: usize,
    force: usize,
    load: SpanLoad,
    loads: Vec<(f64, f64)>,
}

impl LateralSpans {
    fn new(spec: &BlockSpec, s: &Scenario, vehicle: &Vehicle) -> Option<Self> {
        let modes = emslev_model::vehicle::TrackModes::lateral(&s.guideway)?;
        Some(Self {
            track: GuidewayTrack::loaded(modes, &[], s.sim.tick_s).expecting(vehicle.magnets() + 1),
            rail: spec.output_index("lateral_rail")?,
            force: spec.input_index("lateral_force")?,
            load: SpanLoad::of(s)?,
            loads: Vec::with_capacity(vehicle.magnets()),
        })
    }

    /// The lateral modes' state (for tests).
    pub fn track(&self) -> &GuidewayTrack {
        &self.track
    }
}

/// The track of the guideway model.
pub struct GuidewayBlock {
    spec: BlockSpec,
    rail: Vec<usize>,
    watch: usize,
    force: Vec<usize>,
    track: Track,
    vehicle: Vehicle,
    paths: Vec<PathSampler>,
    /// Watched span (1-based) and its middle's place  [m].
    watched: (u64, f64),
    tick_ns: u64,
    /// Places of tick k, held for the advance.
    places: Vec<f64>,
    loads: Vec<(f64, f64)>,
    lateral: Option<Box<LateralSpans>>,
}

impl GuidewayBlock {
    /// The track of a guideway scenario for the graph's spec of it.
    pub fn new(spec: &BlockSpec, s: &Scenario) -> Self {
        let vehicle = Vehicle::of(s);
        let n = vehicle.magnets();
        let profile = s.irregularity.profile(s.guideway.span_m);
        let paths = (0..n)
            .map(|j| PathSampler::new(&profile, vehicle.x(j, 0.0), vehicle.speed_m_s, s.sim.tick_s))
            .collect();
        let spans = s.guideway.spans;
        let w = s.guideway.watch_span.unwrap_or(spans.div_ceil(2).max(1));
        Self {
            rail: (1..=n)
                .map(|j| out_port(spec, &names::magnet(j, "rail")))
                .collect(),
            watch: out_port(spec, names::TRACK_WATCH),
            force: (1..=n)
                .map(|j| in_port(spec, &names::magnet(j, "force")))
                .collect(),
            spec: spec.clone(),
            track: Track::from_scenario(s),
            paths,
            watched: (w as u64, (w as f64 - 0.5) * s.guideway.span_m),
            tick_ns: s.tick_ns(),
            places: vec![0.0; n],
            loads: Vec::with_capacity(n),
            lateral: LateralSpans::new(spec, s, &vehicle).map(Box::new),
            vehicle,
        }
    }

    /// The track's state (for tests and benchmarks).
    pub fn track(&self) -> &Track {
        &self.track
    }

    /// The spans' lateral bending (`None` without `guideway.lateral_modes`).
    pub fn lateral(&self) -> Option<&LateralSpans> {
        self.lateral.as_deref()
    }
}

impl Block for GuidewayBlock {
    fn spec(&self) -> &BlockSpec {
        &self.spec
    }

    fn output(&mut self, k: u64, _inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
        let t = (k * self.tick_ns) as f64 * 1e-9;
        let v = self.vehicle.speed_m_s;
        for j in 0..self.rail.len() {
            let x = self.vehicle.x(j, t);
            self.places[j] = x;
            let (w, wt, wx) = self.track.deflection(k, x);
            let (p, dp) = self.paths[j].at(k);
            out.put(
                self.rail[j],
                RailMsg {
                    header: Header::default(),
                    x_m: x,
                    deflection_m: w,
                    irregularity_m: p,
                    rate_m_s: wt + v * (wx + dp),
                },
            );
        }
        let (w, wt, _) = self.track.deflection(k, self.watched.1);
        out.put(
            self.watch,
            TrackWatchMsg {
                header: Header::default(),
                span: self.watched.0,
                deflection_m: w,
                deflection_rate_m_s: wt,
            },
        );
        if let Some(lat) = &mut self.lateral {
            let (mut w, mut rate) = (0.0, 0.0);
            for (j, &x) in self.places.iter().enumerate() {
                let (wj, wt, wx) = lat.track.deflection(k, x);
                w += lat.load.shares[j] * wj;
                rate += lat.load.shares[j] * (wt + v * wx);
            }
            let (watch_m, _, _) = lat.track.deflection(k, self.watched.1);
            out.put(
                lat.rail,
                LateralRailMsg {
                    header: Header::default(),
                    x_m: self.vehicle.entry_m + v * t,
                    deflection_m: w,
                    rate_m_s: rate,
                    watch_m,
                },
            );
        }
        Flow::Continue
    }

    fn advance(&mut self, k: u64, inputs: &Inputs<'_>) {
        self.loads.clear();
        for j in 0..self.force.len() {
            let f: ForceMsg = input(inputs, self.force[j]);
            self.loads.push((self.places[j], f.force_n));
        }
        self.track.advance(k, &self.loads);
        if let Some(lat) = &mut self.lateral {
            let f: LateralForceMsg = input(inputs, lat.force);
            // The rails feel the opposite of what their magnets do to the body.
            lat.load.on_rails(
                &self.places,
                f.guidance_force_n + f.levitation_force_n,
                &mut lat.loads,
            );
            lat.track.advance(k, &lat.loads);
        }
    }
}

/// The vehicle (plant) of the guideway model.
pub struct VehicleBlock {
    spec: BlockSpec,
    rail: Vec<usize>,
    voltage: Vec<usize>,
    sensor: Vec<usize>,
    force: Vec<usize>,
    state: Vec<usize>,
    events: usize,
    vehicle_out: usize,
    /// Per module of a vehicle as built: its `/vehicle/module/m/state` port.
    module_out: Vec<usize>,
    step: VehicleStep,
    last_tick: u64,
    tick_s: f64,
    tick_ns: u64,
    gap_limit_m: f64,
    levitated: bool,
    held_rail: Vec<RailSample>,
    held_u: Vec<f64>,
    y: Vec<MagnetSample>,
    forces: Vec<f64>,
    acc: (f64, f64),
    sway: Option<Box<super::super::guidance::Sway>>,
    /// A rolling body (`vehicle.magnets_lateral_m`): its `/vehicle/roll` port.
    roll_out: Option<usize>,
    /// The guidance magnets' height above the centre of mass h_g and the number of pairs the
    /// one pair's force stands for (`vehicle.mass_kg / guidance.mass_kg`; 1 for several pairs,
    /// which carry the whole body) (`guidance.roll_height_m`).
    roll_height: Option<(f64, f64)>,
}

impl VehicleBlock {
    /// The vehicle of a guideway scenario for the graph's spec of it.
    pub fn new(spec: &BlockSpec, s: &Scenario) -> Self {
        let step = VehicleStep::from_scenario(s, &rail_at_start(s));
        let n = step.vehicle.magnets();
        let levitated = step.vehicle.kind == VehicleKind::Levitated;
        let outs = |what: &str| -> Vec<usize> {
            (1..=n)
                .map(|j| out_port(spec, &names::magnet(j, what)))
                .collect()
        };
        Self {
            rail: (1..=n)
                .map(|j| in_port(spec, &names::magnet(j, "rail")))
                .collect(),
            voltage: (1..=n)
                .map(|j| in_port(spec, &names::magnet(j, "voltage")))
                .collect(),
            sensor: outs("sensor"),
            force: outs("force"),
            state: outs("state"),
            events: out_port(spec, names::EVENTS),
            vehicle_out: out_port(spec, names::VEHICLE_STATE),
            module_out: (1..=s.vehicle.modules.as_ref().map_or(0, |m| m.centres_m.len()))
                .map(|m| out_port(spec, &names::module(m)))
                .collect(),
            spec: spec.clone(),
            last_tick: s.ticks(),
            tick_s: s.sim.tick_s,
            tick_ns: s.tick_ns(),
            gap_limit_m: s.gap_limit_m(),
            levitated,
            held_rail: vec![RailSample::default(); n],
            held_u: vec![0.0; n],
            y: vec![MagnetSample::default(); n],
            forces: vec![0.0; n],
            acc: (0.0, 0.0),
            sway: super::super::guidance::Sway::new(spec, s).map(Box::new),
            roll_out: spec.output_index("roll"),
            roll_height: s.guidance.as_ref().and_then(|g| {
                let h = g.roll_height_m?;
                let share = if g.pairs_at_m.is_some() {
                    1.0
                } else {
                    s.vehicle.mass_kg / g.mass_kg.unwrap_or(s.vehicle.mass_kg)
                };
                Some((h, share))
            }),
            step,
        }
    }

    /// The plant's state (for tests).
    pub fn step(&self) -> &VehicleStep {
        &self.step
    }
}

impl Block for VehicleBlock {
    fn spec(&self) -> &BlockSpec {
        &self.spec
    }

    fn output(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
        // A magnet that struck the rail inside the last tick: that is the event, whatever
        // the blown-up step left (a gap past the limit, a non-finite one).
        let mut event =
            (self.levitated && self.step.touched_rail).then_some((EventKindCode::RailContact, 0.0));
        for j in 0..self.rail.len() {
            let r: RailMsg = input(inputs, self.rail[j]);
            let rail = RailSample {
                position_m: r.deflection_m + r.irregularity_m,
                rate_m_s: r.rate_m_s,
            };
            self.held_rail[j] = rail;
            let y = self.step.magnet(j, &rail);
            self.y[j] = y;
            self.forces[j] = y.force_n;
            let finite =
                y.gap_m.is_finite() && y.current_a.is_finite() && y.velocity_m_s.is_finite();
            if !finite {
                event = event.or(Some((EventKindCode::Diverged, y.gap_m)));
            } else if self.levitated && y.gap_m <= 0.0 {
                event = event.or(Some((EventKindCode::RailContact, y.gap_m)));
            } else if self.levitated && y.gap_m >= self.gap_limit_m {
                event = event.or(Some((EventKindCode::FellAway, y.gap_m)));
            }
            if self.levitated {
                out.put(
                    self.sensor[j],
                    SensorMsg {
                        header: Header::default(),
                        gap_m: y.gap_m,
                        gap_rate_m_s: y.gap_rate_m_s,
                        current_a: y.current_a,
                        position_m: y.position_m,
                        velocity_m_s: y.velocity_m_s,
                    },
                );
            }
            out.put(
                self.force[j],
                ForceMsg {
                    header: Header::default(),
                    force_n: y.force_n,
                },
            );
        }
        self.acc = self.step.accelerations(&self.forces);
        if let Some(sway) = &mut self.sway {
            sway.couple(
                k,
                &mut self.step.magnets,
                self.y.iter().map(|m| (m.force_n, m.gap_m)),
            );
            if let Some((h, _)) = self.roll_height {
                let x = &self.step.state;
                sway.roll(h * x[ROLL], h * x[ROLL + 1]);
            }
            // The body's heave ends the run first; its sway then (a guidance magnet at its rail).
            let lateral = sway.output(k, inputs, out);
            event = event.or(lateral);
            if let Some((h, share)) = self.roll_height {
                // The guidance forces of t_k roll the body over the tick.
                self.step.roll_moment_n_m = h * share * sway.force_n();
            }
        }
        let event = event
            .or((k == self.last_tick)
                .then_some((EventKindCode::RunCompleted, self.last_tick as f64)));
        crate::block::run_events(out, self.events, k, self.last_tick, event)
    }

    fn hold(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) {
        if let Some(sway) = &mut self.sway {
            sway.hold(k, inputs, out);
        }
        for j in 0..self.state.len() {
            let u = if self.levitated {
                let v: VoltageMsg = input(inputs, self.voltage[j]);
                v.voltage_v
            } else {
                0.0
            };
            self.held_u[j] = u;
            let y = self.y[j];
            out.put(
                self.state[j],
                PlantStateMsg {
                    header: Header::default(),
                    position_m: y.position_m,
                    velocity_m_s: y.velocity_m_s,
                    current_a: y.current_a,
                    gap_m: y.gap_m,
                    force_n: y.force_n,
                    voltage_v: u,
                },
            );
        }
        let x = &self.step.state;
        let t = (k * self.tick_ns) as f64 * 1e-9;
        out.put(
            self.vehicle_out,
            VehicleStateMsg {
                header: Header::default(),
                x_m: self.step.vehicle.entry_m + self.step.vehicle.speed_m_s * t,
                heave_m: x[0],
                heave_rate_m_s: x[1],
                pitch_rad: x[2],
                pitch_rate_rad_s: x[3],
                heave_acc_m_s2: self.acc.0,
                pitch_acc_rad_s2: self.acc.1,
            },
        );
        if let Some(port) = self.roll_out {
            let v = &self.step.vehicle;
            let moment = self.step.roll_moment_n_m;
            let magnets: f64 = -self
                .forces
                .iter()
                .zip(&v.lateral_m)
                .map(|(f, b)| b * f)
                .sum::<f64>();
            out.put(
                port,
                RollStateMsg {
                    header: Header::default(),
                    roll_rad: x[ROLL],
                    roll_rate_rad_s: x[ROLL + 1],
                    roll_acc_rad_s2: v.roll_acc(&self.forces, moment),
                    magnets_moment_n_m: magnets,
                    guidance_moment_n_m: moment,
                },
            );
        }
        if let Some(m) = &self.step.vehicle.modules {
            for (i, &port) in self.module_out.iter().enumerate() {
                let [z, zd, th, thd, stroke, force] = m.state(x, i);
                out.put(
                    port,
                    ModuleStateMsg {
                        header: Header::default(),
                        heave_m: z,
                        heave_rate_m_s: zd,
                        pitch_rad: th,
                        pitch_rate_rad_s: thd,
                        stroke_m: stroke,
                        support_force_n: force,
                    },
                );
            }
        }
    }

    fn advance(&mut self, k: u64, _inputs: &Inputs<'_>) {
        self.step
            .advance(&self.held_u, &self.held_rail, self.tick_s);
        if let Some(sway) = &mut self.sway {
            sway.advance(k);
        }
    }
}
