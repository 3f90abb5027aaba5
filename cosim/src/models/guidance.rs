//! Lateral guidance in the co-simulation (`[guidance]`, docs/LATERAL-MODEL.md): the body's
//! sway between the guidance pair, a part of every model kind's plant (one body, heave and
//! sway), and the guidance controller, its own block (`guidance`, a process of its own) on
//! the differential voltage Δu. A kind with `[guidance]` adds [`ports`] to its plant's spec
//! and [`controller_specs`] to its graph; without the section its graph and records are
//! unchanged.
//!
//! The loop steps as [`emslev_model::guidance::GuidancePair::through_curve`] does: the plant
//! publishes y_k, ẏ_k and the currents at t_k (`/guidance/sensor`, stage Output), the
//! controller answers Δu_k (`/guidance/voltage`, read in the plant's Advance stage), the plant
//! records its sway with Δu_k (`/guidance/state`) and advances RK4 over the tick holding Δu_k
//! and the external force of t_k. A lateral gap at or below 0 ends the run with a
//! `guide-contact` event on the plant's `/events`.

use crate::block::{input, Block, Flow, Inputs, Outbox};
use crate::control::{ControllerStep, ErrorSignal, Measurement, Pid};
use crate::graph::{BlockSpec, Stage};
use crate::guidance::{SwaySample, SwayStep};
use crate::msg::{
    names, EventKindCode, GuidanceSensorMsg, Header, LateralForceMsg, LateralRailMsg, MsgKind,
    SwayStateMsg, VoltageMsg, YawStateMsg,
};
use crate::scenario::Scenario;
use crate::Feedback;
use emslev_model::yaw::{YawSample, YawStep};

/// The plant's spec with the sway's ports: `lateral` (its sensor out), `guidance` (the
/// controller's Δu in) and `sway` (its state out); with several pairs (`guidance.pairs_at_m`)
/// one of each per pair on `/guidance/p/…`, and `yaw` (the body's, `/guidance/yaw`).
pub fn ports(plant: BlockSpec, s: &Scenario) -> BlockSpec {
    let Some(n) = pairs(s) else {
        return plant
            .output(
                "lateral",
                names::GUIDANCE_SENSOR,
                MsgKind::GuidanceSensorMsg,
                Stage::Output,
                true,
            )
            .input(
                "guidance",
                names::GUIDANCE_VOLTAGE,
                MsgKind::VoltageMsg,
                Stage::Advance,
            )
            .output(
                "sway",
                names::GUIDANCE_STATE,
                MsgKind::SwayStateMsg,
                Stage::Advance,
                true,
            );
    };
    let mut plant = plant;
    for p in 1..=n {
        plant = plant
            .output(
                "lateral",
                &names::guidance(p, "sensor"),
                MsgKind::GuidanceSensorMsg,
                Stage::Output,
                true,
            )
            .input(
                "guidance",
                &names::guidance(p, "voltage"),
                MsgKind::VoltageMsg,
                Stage::Advance,
            )
            .output(
                "sway",
                &names::guidance(p, "state"),
                MsgKind::SwayStateMsg,
                Stage::Advance,
                true,
            );
    }
    plant.output(
        "yaw",
        names::GUIDANCE_YAW,
        MsgKind::YawStateMsg,
        Stage::Advance,
        true,
    )
}

/// The number of guidance pairs along the body when there are several.
fn pairs(s: &Scenario) -> Option<usize> {
    s.guidance.as_ref()?.pairs_at_m.as_ref().map(|p| p.len())
}

/// The guidance controllers' specs: one (`guidance`) for one pair, `guidance/p` for pair p of
/// several; each takes its pair's lateral sensor in, sampled every `guidance.period_ticks`, and
/// puts its Δu out.
pub fn controller_specs(s: &Scenario) -> Vec<BlockSpec> {
    let period = s.guidance.as_ref().map_or(1, |g| g.period_ticks);
    let one = |name: &str, sensor: &str, voltage: &str| {
        BlockSpec::new("guidance", name)
            .input("sensor", sensor, MsgKind::GuidanceSensorMsg, Stage::Output)
            .every(period)
            .output("voltage", voltage, MsgKind::VoltageMsg, Stage::Output, true)
    };
    match pairs(s) {
        None => vec![one(
            "guidance",
            names::GUIDANCE_SENSOR,
            names::GUIDANCE_VOLTAGE,
        )],
        Some(n) => (1..=n)
            .map(|p| {
                one(
                    &format!("guidance/{p}"),
                    &names::guidance(p, "sensor"),
                    &names::guidance(p, "voltage"),
                )
            })
            .collect(),
    }
}

/// A pair's lateral sensor sample (its offset from its rails, the rate, the two currents).
fn sensor_msg(y: &SwaySample) -> GuidanceSensorMsg {
    GuidanceSensorMsg {
        header: Header::default(),
        offset_m: y.offset_m,
        offset_rate_m_s: y.offset_rate_m_s,
        current_right_a: y.current_right_a,
        current_left_a: y.current_left_a,
    }
}

/// A pair's state sample with the passenger's acceleration at its place and the Δu it holds.
fn state_msg(y: &SwaySample, passenger_acc_m_s2: f64, voltage_v: f64) -> SwayStateMsg {
    SwayStateMsg {
        header: Header::default(),
        offset_m: y.offset_m,
        offset_rate_m_s: y.offset_rate_m_s,
        current_right_a: y.current_right_a,
        current_left_a: y.current_left_a,
        force_n: y.force_n,
        external_force_n: y.external_force_n,
        track_acc_m_s2: y.track_acc_m_s2,
        passenger_acc_m_s2,
        voltage_v,
        levitation_force_n: y.levitation_force_n,
        gap_right_m: y.gap_right_m,
        gap_left_m: y.gap_left_m,
    }
}

/// The body's sway inside a plant block: one pair's ([`OnePair`]) or several pairs' with the
/// body's yaw ([`Pairs`]).
pub enum Sway {
    /// One pair: the sway.
    One(OnePair),
    /// Several pairs: sway and yaw.
    Pairs(Pairs),
}

impl Sway {
    /// The sway of a scenario with `[guidance]` for the plant's spec (`None` without the
    /// section, or a spec without the ports).
    pub fn new(spec: &BlockSpec, s: &Scenario) -> Option<Self> {
        if pairs(s).is_some() {
            Pairs::new(spec, s).map(Sway::Pairs)
        } else {
            OnePair::new(spec, s).map(Sway::One)
        }
    }

    /// Tick k's Output stage: the lateral sensor samples of the state at t_k, and the event if
    /// a guidance magnet touched its rail in the last tick (or the state is not finite).
    pub fn output(
        &mut self,
        k: u64,
        inputs: &Inputs<'_>,
        out: &mut Outbox<'_>,
    ) -> Option<(EventKindCode, f64)> {
        match self {
            Sway::One(w) => w.output(k, inputs, out),
            Sway::Pairs(w) => w.output(k, out),
        }
    }

    /// Tick k's Advance stage before the step: every Δu_k read and held, the state samples.
    pub fn hold(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) {
        match self {
            Sway::One(w) => w.hold(k, inputs, out),
            Sway::Pairs(w) => w.hold(k, inputs, out),
        }
    }

    /// The coupling of heave and sway through the plant's levitation magnets at tick k
    /// ([`OnePair::couple`], [`Pairs::couple`]).
    pub fn couple(
        &mut self,
        k: u64,
        magnets: &mut [emslev_model::params::Params],
        lifts: impl Iterator<Item = (f64, f64)>,
    ) {
        match self {
            Sway::One(w) => w.couple(magnets, lifts),
            Sway::Pairs(w) => w.couple(k, magnets, lifts),
        }
    }

    /// RK4 over [t_k, t_{k+1}] holding the Δu_k.
    pub fn advance(&mut self, k: u64) {
        match self {
            Sway::One(w) => w.advance(k),
            Sway::Pairs(w) => w.advance(k),
        }
    }

    /// Before tick k's [`Self::output`]: the body's roll has moved the guidance magnets
    /// sideways by h_g φ_k toward the right (rate h_g φ̇_k); every pair sees its rails shifted
    /// by the opposite, held over the tick (`guidance.roll_height_m`).
    pub fn roll(&mut self, shift_m: f64, rate_m_s: f64) {
        match self {
            Sway::One(w) => w.roll_shift = (shift_m, rate_m_s),
            Sway::Pairs(w) => w.step.roll_shift = (shift_m, rate_m_s),
        }
    }

    /// The pairs' lateral force on the body at t_k (after [`Self::output`]), toward the right
    /// rail [N].
    pub fn force_n(&self) -> f64 {
        match self {
            Sway::One(w) => w.y.force_n,
            Sway::Pairs(w) => w.y.pairs.iter().map(|q| q.force_n).sum(),
        }
    }
}

/// Several pairs along the body (`guidance.pairs_at_m`): each pair's sensor, Δu and state on
/// its own topics, the body's yaw on `/guidance/yaw`.
pub struct Pairs {
    sensor: Vec<usize>,
    voltage: Vec<usize>,
    state: Vec<usize>,
    yaw: usize,
    step: YawStep,
    tick_s: f64,
    y: YawSample,
    du: Vec<f64>,
    base_area: Vec<f64>,
    ratio: Vec<f64>,
}

impl Pairs {
    fn new(spec: &BlockSpec, s: &Scenario) -> Option<Self> {
        let body = emslev_model::yaw::PairsBody::of(s)?;
        let n = body.places_m.len();
        let out = |what: &str| -> Option<Vec<usize>> {
            (1..=n)
                .map(|p| {
                    let t = names::guidance(p, what);
                    spec.outputs.iter().position(|o| o.topic == t)
                })
                .collect()
        };
        let voltage = (1..=n)
            .map(|p| {
                let t = names::guidance(p, "voltage");
                spec.inputs.iter().position(|o| o.topic == t)
            })
            .collect::<Option<Vec<usize>>>()?;
        let one = SwayStep::of(s)?;
        let mut step = YawStep::new(body, one.load);
        step.gust_lever_m = s.gust.as_ref().map_or(0.0, |g| g.lever_m);
        step.alignment = emslev_model::alignment::Alignment::profile_of(s);
        Some(Self {
            sensor: out("sensor")?,
            voltage,
            state: out("state")?,
            yaw: spec.output_index("yaw")?,
            step,
            tick_s: s.sim.tick_s,
            y: YawSample::default(),
            du: vec![0.0; n],
            base_area: Vec::new(),
            ratio: Vec::new(),
        })
    }

    fn t(&self, k: u64) -> f64 {
        k as f64 * self.tick_s
    }

    fn output(&mut self, k: u64, out: &mut Outbox<'_>) -> Option<(EventKindCode, f64)> {
        let y = self.step.output(self.t(k));
        for (p, q) in y.pairs.iter().enumerate() {
            out.put(self.sensor[p], sensor_msg(q));
        }
        let worst = y
            .pairs
            .iter()
            .map(|q| q.offset_m)
            .max_by(|a, b| a.abs().total_cmp(&b.abs()))
            .unwrap_or(0.0);
        self.y = y;
        if self.step.touched {
            Some((EventKindCode::GuideContact, worst))
        } else if !self.step.x.iter().all(|v| v.is_finite()) {
            Some((EventKindCode::Diverged, worst))
        } else {
            None
        }
    }

    fn hold(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) {
        for (p, &port) in self.voltage.iter().enumerate() {
            let v: VoltageMsg = input(inputs, port);
            self.du[p] = v.voltage_v;
        }
        let acc = self.step.passenger_acc(self.t(k));
        let mut moment = 0.0;
        for (p, q) in self.y.pairs.iter().enumerate() {
            moment += self.step.body.places_m[p] * q.force_n;
            out.put(self.state[p], state_msg(q, acc[p], self.du[p]));
        }
        let x = &self.step.x;
        out.put(
            self.yaw,
            YawStateMsg {
                header: Header::default(),
                offset_m: x[emslev_model::yaw::BY],
                offset_rate_m_s: x[emslev_model::yaw::BYD],
                yaw_rad: x[emslev_model::yaw::PSI],
                yaw_rate_rad_s: x[emslev_model::yaw::PSID],
                moment_n_m: moment,
            },
        );
    }

    fn advance(&mut self, k: u64) {
        self.step.advance(&self.du, self.t(k), self.tick_s);
    }

    /// Tick k's Output stage, before [`Self::output`], with `guidance.lev_pole_width_m`: as
    /// [`OnePair::couple`] with each levitation magnet at its own offset from its rail,
    /// e_j = y + x_j ψ − ρ_j (its lift over the tick its aligned lift times q(s_k, e_j), the
    /// body's step holding every magnet's aligned lift and gap of t_k). Without the key
    /// nothing is touched.
    pub fn couple(
        &mut self,
        k: u64,
        magnets: &mut [emslev_model::params::Params],
        lifts: impl Iterator<Item = (f64, f64)>,
    ) {
        if self.step.body.levitation.is_none() {
            return;
        }
        if self.base_area.len() != magnets.len() {
            self.base_area = magnets.iter().map(|m| m.pole_area_m2).collect();
            self.ratio = vec![1.0; magnets.len()];
        }
        let t = self.t(k);
        self.step.hold_lev_rails(t);
        let x = self.step.x.clone();
        let Some(l) = self.step.body.levitation.as_mut() else {
            return;
        };
        l.magnets.clear();
        for (j, (lift, gap)) in lifts.enumerate().take(magnets.len()) {
            l.magnets.push((lift / self.ratio[j], gap));
            let e = l.offset_m(&x, j);
            let q = emslev_model::offset_magnet::lift_factor(gap, e, l.pole_width_m);
            magnets[j].pole_area_m2 = self.base_area[j] * q;
            self.ratio[j] = q;
        }
    }

    /// The body's state (for tests).
    pub fn step(&self) -> &YawStep {
        &self.step
    }
}

/// One pair's sway inside a plant block: its three ports and the step.
pub struct OnePair {
    sensor: usize,
    voltage: usize,
    state: usize,
    /// The rails' lateral bending (`guideway.lateral_modes`): the track's rail in, the
    /// lateral forces out.
    lateral: Option<(usize, usize)>,
    step: SwayStep,
    tick_s: f64,
    y: SwaySample,
    du: f64,
    base_area: Vec<f64>,
    ratio: Vec<f64>,
    /// The body's roll at the guidance magnets, h_g φ and h_g φ̇ ([`Sway::roll`]).
    roll_shift: (f64, f64),
}

impl OnePair {
    /// The sway of a scenario with `[guidance]` for the plant's spec (`None` without the
    /// section, or a spec without the ports).
    pub fn new(spec: &BlockSpec, s: &Scenario) -> Option<Self> {
        Some(Self {
            sensor: spec.output_index("lateral")?,
            voltage: spec.input_index("guidance")?,
            state: spec.output_index("sway")?,
            lateral: spec
                .input_index("lateral_rail")
                .zip(spec.output_index("lateral_force")),
            step: SwayStep::of(s)?,
            tick_s: s.sim.tick_s,
            y: SwaySample::default(),
            du: 0.0,
            base_area: Vec::new(),
            ratio: Vec::new(),
            roll_shift: (0.0, 0.0),
        })
    }

    fn t(&self, k: u64) -> f64 {
        k as f64 * self.tick_s
    }

    /// Tick k's Output stage: the lateral sensor sample of the state at t_k, and the event if
    /// a guidance magnet touched its rail in the last tick (or the state is not finite).
    pub fn output(
        &mut self,
        k: u64,
        inputs: &Inputs<'_>,
        out: &mut Outbox<'_>,
    ) -> Option<(EventKindCode, f64)> {
        // The rails as the magnets see them: bent by w (the spans' lateral bending), shifted
        // by −h_g φ (the body's roll).
        let (w, wd) = match self.lateral {
            Some((rail, _)) => {
                let r: LateralRailMsg = input(inputs, rail);
                (r.deflection_m, r.rate_m_s)
            }
            None => (0.0, 0.0),
        };
        self.step.rail = (w - self.roll_shift.0, wd - self.roll_shift.1);
        let y = self.step.output(self.t(k));
        self.y = y;
        if let Some((_, force)) = self.lateral {
            out.put(
                force,
                LateralForceMsg {
                    header: Header::default(),
                    guidance_force_n: y.force_n,
                    levitation_force_n: y.levitation_force_n,
                },
            );
        }
        out.put(self.sensor, sensor_msg(&y));
        // A magnet that struck its rail inside the last tick: that is the event, whatever the
        // blown-up step left.
        if self.step.touched {
            Some((EventKindCode::GuideContact, y.offset_m))
        } else if !self.step.x.iter().all(|v| v.is_finite()) {
            Some((EventKindCode::Diverged, y.offset_m))
        } else {
            None
        }
    }

    /// Tick k's Advance stage before the step: Δu_k read and held, the sway's state sample.
    pub fn hold(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) {
        let v: VoltageMsg = input(inputs, self.voltage);
        self.du = v.voltage_v;
        let acc = self.step.passenger_acc(self.du, self.t(k));
        out.put(self.state, state_msg(&self.y, acc, self.du));
    }

    /// Tick k's Output stage, after the plant's own outputs and before [`Self::output`], with
    /// `guidance.lev_pole_width_m`: the
    /// coupling of heave and sway through the plant's levitation magnets (`magnets`, with
    /// their lift and gap at t_k in `lifts`). Each magnet's lift over the tick is its aligned
    /// lift times q(s_k, y_k) (its pole area scaled by q, so its constant C and inductance
    /// 2C/s with it), and the sway's step holds their aligned lifts and gaps of t_k. Without
    /// the key nothing is touched.
    pub fn couple(
        &mut self,
        magnets: &mut [emslev_model::params::Params],
        lifts: impl Iterator<Item = (f64, f64)>,
    ) {
        let Some(l) = self.step.levitation.as_mut() else {
            return;
        };
        if self.base_area.len() != magnets.len() {
            self.base_area = magnets.iter().map(|m| m.pole_area_m2).collect();
            self.ratio = vec![1.0; magnets.len()];
        }
        let y = self.step.x[emslev_model::guidance::Y];
        l.magnets.clear();
        for (j, (lift, gap)) in lifts.enumerate().take(magnets.len()) {
            // The lift at t_k came from the area of the last tick's q.
            l.magnets.push((lift / self.ratio[j], gap));
            let q = emslev_model::offset_magnet::lift_factor(gap, y, l.pole_width_m);
            magnets[j].pole_area_m2 = self.base_area[j] * q;
            self.ratio[j] = q;
        }
    }

    /// RK4 over [t_k, t_{k+1}] holding Δu_k, the external force of t_k and the levitation
    /// magnets of t_k ([`Self::couple`]).
    pub fn advance(&mut self, k: u64) {
        self.step.advance(self.du, self.t(k), self.tick_s);
    }
}

/// The guidance controller, a Mealy block Δu_k = K_p y_k + K_d ẏ_k + K_i ∫y (PD/PID on the
/// offset toward the right rail, target 0), sampled every `guidance.period_ticks` and held
/// in between ([`ControllerStep`], the levitation controller's step with u₀ = 0, no limit).
pub struct GuidanceBlock {
    spec: BlockSpec,
    sensor: usize,
    voltage: usize,
    step: ControllerStep,
}

impl GuidanceBlock {
    /// The guidance controller of a scenario for the graph's spec of it (`None` without
    /// `[guidance]`).
    pub fn new(spec: &BlockSpec, s: &Scenario) -> Option<Self> {
        let g = s.guidance.as_ref()?;
        Some(Self {
            sensor: spec.input_index("sensor")?,
            voltage: spec.output_index("voltage")?,
            spec: spec.clone(),
            step: ControllerStep::new(
                Pid {
                    kp: g.kp,
                    kd: g.kd,
                    ki: g.ki,
                    u0: 0.0,
                    limit: None,
                },
                ErrorSignal {
                    feedback: Feedback::Gap,
                    target_gap_m: 0.0,
                    target_position_m: 0.0,
                },
                s.sim.tick_s,
                g.period_ticks,
            ),
        })
    }
}

impl Block for GuidanceBlock {
    fn spec(&self) -> &BlockSpec {
        &self.spec
    }

    fn output(&mut self, k: u64, inputs: &Inputs<'_>, out: &mut Outbox<'_>) -> Flow {
        let y: GuidanceSensorMsg = input(inputs, self.sensor);
        let u = self.step.step(
            k,
            &Measurement {
                gap_m: y.offset_m,
                gap_rate_m_s: y.offset_rate_m_s,
                position_m: y.offset_m,
                velocity_m_s: y.offset_rate_m_s,
            },
        );
        out.put(self.voltage, super::controller::voltage_msg(&u));
        Flow::Continue
    }

    fn advance(&mut self, _k: u64, _inputs: &Inputs<'_>) {}
}
