//! The scenario read into the physics' own parameter structs: the one place of the physics
//! that reads a [`Scenario`]. Every model type is built from its parameters (a [`Params`], a
//! [`Pid`], a section of the scenario, a tick); the adapters here say which keys of a scenario
//! those are, so a front door parses the scenario once and hands the physics what it needs.

use crate::actuator::{Chopper, CurrentLoop};
use crate::control::{ControllerStep, ErrorSignal, Inertial, Pid};
use crate::guidance::{GuidanceGains, GuidancePair};
use crate::model::{Model, PlantStep, TrackStep};
use crate::scenario::{ControllerLaw, LqrTrack, ModelKind, Scenario};
use crate::vehicle::{
    GuidewayTrack, Linearisation, ObserverNoise, StandingLoop, StateFeedback, Track, TrackModes,
    Vehicle, VehicleStep,
};

impl Pid {
    /// The law of a scenario's `[controller]`, biased at its magnet's equilibrium voltage.
    pub fn from_scenario(s: &Scenario) -> Self {
        Self {
            kp: s.controller.kp,
            kd: s.controller.kd,
            ki: s.controller.ki,
            u0: s.params().eq_voltage_v(),
            limit: s.controller.voltage_limit_v,
        }
    }
}

impl ErrorSignal {
    /// The error definition of a scenario (its feedback, the set points of its kind).
    pub fn from_scenario(s: &Scenario) -> Self {
        let p = s.params();
        let w = if s.model.kind == ModelKind::Coupled {
            p.eq_deflection_m()
        } else {
            0.0
        };
        Self {
            feedback: s.controller.feedback,
            target_gap_m: p.target_gap_m,
            target_position_m: p.target_gap_m + w,
        }
    }
}

impl ControllerStep {
    /// The controller of a scenario, at rest.
    pub fn from_scenario(s: &Scenario) -> Self {
        Self::new(
            Pid::from_scenario(s),
            ErrorSignal::from_scenario(s),
            s.sim.tick_s,
            s.controller.period_ticks,
        )
        .with_inertial(Inertial::from_scenario(s))
    }
}

impl Inertial {
    /// The inertial feedback of a scenario's controllers.
    pub fn from_scenario(s: &Scenario) -> Self {
        Self {
            kv: s.controller.kv,
            ka: s.controller.ka,
        }
    }
}

impl Model {
    /// The model of a scenario.
    pub fn from_scenario(s: &Scenario) -> Self {
        let params = s.params();
        Self {
            params,
            kind: s.model.kind,
            force_switch: s.model.force_switch,
            pid: Pid::from_scenario(s),
            signal: ErrorSignal::from_scenario(s),
            fixed_current_a: s.initial.current_a.unwrap_or(params.eq_current_a()),
        }
    }
}

impl PlantStep {
    /// The plant node's logic at a scenario's initial state.
    pub fn from_scenario(s: &Scenario) -> Self {
        let m = Model::from_scenario(s);
        Self::new(&m, &m.initial_state(&s.initial), s.sim.substeps)
    }
}

impl TrackStep {
    /// The track node's logic at a scenario's initial state.
    pub fn from_scenario(s: &Scenario) -> Self {
        let m = Model::from_scenario(s);
        Self::new(&m, &m.initial_state(&s.initial), s.sim.substeps)
    }
}

impl Vehicle {
    /// The vehicle of a scenario.
    pub fn of(s: &Scenario) -> Self {
        Self::new(&s.vehicle, s.sim.gravity_m_s2, s.guideway.span_m)
    }
}

impl TrackModes {
    /// The guideway of a scenario.
    pub fn of(s: &Scenario) -> Self {
        Self::new(&s.guideway)
    }
}

impl Track {
    /// The track of a scenario (modal spans or an endless line's window) at rest under its
    /// vehicle's static loads at t = 0.
    pub fn from_scenario(s: &Scenario) -> Self {
        Self::new(&s.guideway, &Vehicle::of(s), s.sim.tick_s)
    }
}

impl GuidewayTrack {
    /// The track of a scenario at rest under its vehicle's static loads at t = 0.
    pub fn from_scenario(s: &Scenario) -> Self {
        Self::new(TrackModes::of(s), &Vehicle::of(s), s.sim.tick_s)
    }
}

impl VehicleStep {
    /// The plant of a guideway scenario at its initial state over the rail positions `rail`
    /// under the magnets at t = 0.
    pub fn from_scenario(s: &Scenario, rail: &[f64]) -> Self {
        Self::new(
            Vehicle::of(s),
            &s.params(),
            &s.initial,
            s.model.force_switch,
            s.sim.substeps,
            rail,
        )
    }
}

/// The standing loop is built on modal spans: an endless line (`guideway.layout = "periodic"`
/// or `"bed"`) has none.
fn modal_spans(s: &Scenario) -> Result<(), String> {
    if s.guideway.layout.is_line() {
        return Err(
            "the standing loop is linearised over modal spans; guideway.layout = \"periodic\" or \"bed\" is an endless line of finite elements (run it with simulate, run or study speed)"
                .into(),
        );
    }
    Ok(())
}

impl StandingLoop {
    /// The loop of a guideway scenario with the vehicle standing at its `entry_m` place, under
    /// its controllers' law (the state feedback's with `controller.law = "lqr"`).
    pub fn of(s: &Scenario) -> Result<Self, String> {
        modal_spans(s)?;
        let lp = Self::of_laws(s);
        Ok(match StateFeedback::of(s)? {
            Some(f) => lp.with_state_feedback(f),
            None => lp,
        })
    }

    /// The loop under the scenario's PD/PID laws (also the state feedback's design model: its
    /// voltages held, the laws play no part).
    fn of_laws(s: &Scenario) -> Self {
        let mut standing = s.vehicle.clone();
        standing.speed_m_s = 0.0;
        Self::new(
            Vehicle::new(&standing, s.sim.gravity_m_s2, s.guideway.span_m),
            TrackModes::of(s),
            &s.params(),
            Pid::from_scenario(s),
            s.model.force_switch,
            &s.irregularity.profile(s.guideway.span_m),
        )
        .with_inertial(Inertial::from_scenario(s))
    }
}

impl StateFeedback {
    /// The state feedback's design model for a guideway scenario: its standing loop, on a rigid
    /// rail or over the beams under it (`controller.lqr.track`), linearised.
    pub fn design_model_of(s: &Scenario, track: LqrTrack) -> Result<Linearisation, String> {
        modal_spans(s)?;
        Self::design_model(&StandingLoop::of_laws(s), track == LqrTrack::Rigid)
    }

    /// The state feedback of a scenario with `controller.law = "lqr"` (`None` for PD/PID):
    /// its gains over its design model, checked against the model's states, and the observer.
    pub fn of(s: &Scenario) -> Result<Option<Self>, String> {
        if s.controller.law != ControllerLaw::Lqr {
            return Ok(None);
        }
        let l = s
            .controller
            .lqr
            .as_ref()
            .ok_or("controller.law = \"lqr\" needs [controller.lqr]")?;
        let lin = Self::design_model_of(s, l.track)?;
        if l.states != lin.names {
            return Err(format!(
                "controller.lqr.states: the gains are over [{}], the design model's states are [{}] (the vehicle or track changed since the design?): run `emslev design lqr` again",
                l.states.join(", "),
                lin.names.join(", ")
            ));
        }
        let k = nalgebra::DMatrix::from_fn(l.gains.len(), l.states.len(), |r, c| l.gains[r][c]);
        let noise = ObserverNoise {
            gap_m: l.gap_sigma_m,
            gap_rate_m_s: l.gap_rate_sigma_m_s,
            current_a: l.current_sigma_a,
            force_share: l.force_sigma_share,
            voltage_share: l.voltage_sigma_share,
        };
        let v = Vehicle::of(s);
        Self::new(&lin, k, &noise, &v.loads_n, s.controller.voltage_limit_v).map(Some)
    }
}

impl Chopper {
    /// The chopper of a scenario's coils (`[actuator]`; every coil alike).
    pub fn from_scenario(s: &Scenario) -> Self {
        Self {
            supply_v: s.actuator.supply_v,
            current_limit_a: s.actuator.current_limit_a,
            bridge: s.actuator.bridge,
            resistance_ohm: s.magnet.resistance_ohm,
        }
    }
}

impl CurrentLoop {
    /// The current loop of a scenario's coils (`[actuator]` current gains), at rest; `None`
    /// without one.
    pub fn from_scenario(s: &Scenario) -> Option<Self> {
        Some(Self {
            kp_v_per_a: s.actuator.current_kp_v_per_a?,
            ki_v_per_a_s: s.actuator.current_ki_v_per_a_s,
            resistance_ohm: s.magnet.resistance_ohm,
            tick_s: s.sim.tick_s,
            integral: 0.0,
        })
    }
}

impl GuidancePair {
    /// The guidance pair of `[guidance]` and its gains (`None` without the section).
    pub fn of(s: &Scenario) -> Option<(Self, GuidanceGains)> {
        let g = s.guidance.as_ref()?;
        Some((
            Self {
                turns: g.turns,
                pole_area_m2: g.pole_area_m2,
                resistance_ohm: g.resistance_ohm,
                gap_m: g.gap_m,
                bias_current_a: g.bias_current_a,
                // Several pairs along the body share its mass equally (`pairs_at_m`).
                mass_kg: g.mass_kg.unwrap_or(s.vehicle.mass_kg)
                    / g.pairs_at_m.as_ref().map_or(1.0, |p| p.len() as f64),
                supply_v: g.supply_v,
            },
            GuidanceGains {
                kp: g.kp,
                kd: g.kd,
                ki: g.ki,
            },
        ))
    }
}

impl crate::yaw::PairsBody {
    /// The pairs of `guidance.pairs_at_m` holding the body in sway and yaw (`None` without
    /// them: one pair, sway only). Each pair's share of the mass is M/n; the yaw inertia is
    /// `guidance.yaw_inertia_kg_m2`, by default Σ (M/n) x_p².
    pub fn of(s: &Scenario) -> Option<Self> {
        let g = s.guidance.as_ref()?;
        let places = g.pairs_at_m.clone()?;
        let (pair, _) = GuidancePair::of(s)?;
        let mass = pair.mass_kg * places.len() as f64;
        let inertia = g
            .yaw_inertia_kg_m2
            .unwrap_or_else(|| places.iter().map(|x| pair.mass_kg * x * x).sum());
        // The levitation magnets' pull (guidance.lev_pole_width_m): each at its place along the
        // vehicle (the thesis's one magnet at its centre), carrying its static share at the
        // target gap to start (a plant then gives each tick's lift and gap).
        let levitation = g.lev_pole_width_m.map(|w| {
            let (places, lifts) = if s.model.kind == ModelKind::Guideway {
                let v = Vehicle::of(s);
                (v.offsets_m.clone(), v.loads_n.clone())
            } else {
                (vec![0.0], vec![whole_mass_kg(s) * s.sim.gravity_m_s2])
            };
            crate::yaw::LevPull {
                pole_width_m: w,
                share: mass / whole_mass_kg(s),
                rails: vec![(0.0, 0.0); places.len()],
                magnets: lifts.iter().map(|&f| (f, s.magnet.target_gap_m)).collect(),
                places_m: places,
            }
        });
        Some(Self {
            pair,
            places_m: places,
            mass_kg: mass,
            inertia_kg_m2: inertia,
            levitation,
        })
    }
}

impl crate::alignment::Alignment {
    /// The rails' alignment of `[alignment]` as the guidance magnets see it: averaged over
    /// `guidance.magnet_length_m` when set (`None`: straight rails).
    pub fn profile_of(s: &Scenario) -> Option<crate::irregularity::Profile> {
        let p = s.alignment.as_ref()?.profile()?;
        Some(match s.guidance.as_ref().and_then(|g| g.magnet_length_m) {
            Some(l) => p.averaged(l),
            None => p,
        })
    }
}

impl crate::lateral_spans::SpanLoad {
    /// How the guidance pair loads the spans' lateral modes and sees them
    /// (`guideway.lateral_modes` on the guideway model with `[guidance]`; `None` otherwise).
    pub fn of(s: &Scenario) -> Option<Self> {
        if s.guideway.lateral_modes == 0 || s.model.kind != ModelKind::Guideway {
            return None;
        }
        let (pair, _) = GuidancePair::of(s)?;
        let v = Vehicle::of(s);
        Some(Self::new(&v.loads_n, whole_mass_kg(s), pair.mass_kg))
    }
}

/// The vehicle's whole mass: the body's, or a cabin's and its magnet modules' when built so
/// (`[vehicle.modules]`) — what its levitation magnets carry between them  [kg].
fn whole_mass_kg(s: &Scenario) -> f64 {
    s.vehicle.mass_kg
        + s.vehicle
            .modules
            .as_ref()
            .map_or(0.0, |m| m.mass_kg * m.centres_m.len() as f64)
}

impl crate::guidance::SwayStep {
    /// The body's sway under `[guidance]` along the scenario's line (`[curve]`, `[gust]`, at
    /// `vehicle.speed_m_s`), at the design point (`None` without `[guidance]`).
    /// With `guidance.lev_pole_width_m`, the levitation magnets pull the pair's share of the
    /// body (its mass over the vehicle's whole mass, modules included) back toward their
    /// rails, starting from the whole weight carried at the target gap (a plant then gives
    /// them each tick's lift and gap).
    pub fn of(s: &Scenario) -> Option<Self> {
        let (pair, _) = GuidancePair::of(s)?;
        let mut step = Self::new(
            pair,
            crate::guidance::LateralLoad {
                curve: s.curve.as_ref().map(|c| c.curve()),
                gust: s.gust.as_ref().map(|g| g.gust()),
                switch: s.switch.as_ref().map(|w| w.switch()),
                speed_m_s: s.vehicle.speed_m_s,
                gravity: s.sim.gravity_m_s2,
            },
        );
        step.alignment = crate::alignment::Alignment::profile_of(s)
            .and_then(|p| crate::alignment::Alignment::new(&p, s.vehicle.speed_m_s, s.sim.tick_s));
        step.levitation =
            s.guidance
                .as_ref()?
                .lev_pole_width_m
                .map(|w| crate::offset_magnet::Levitation {
                    pole_width_m: w,
                    share: pair.mass_kg / whole_mass_kg(s),
                    magnets: vec![(whole_mass_kg(s) * s.sim.gravity_m_s2, s.magnet.target_gap_m)],
                });
        Some(step)
    }
}

impl crate::roll::RollSway {
    /// The rolling body's vertical loop (standing, on a rigid rail) and its one guidance pair
    /// under a constant lateral force `f_ext` on the pair's share (`None` unless the body rolls,
    /// `vehicle.magnets_lateral_m`, with one pair of `[guidance]`; several pairs are not
    /// built here). An error if the standing loop cannot be built.
    pub fn of(s: &Scenario, f_ext: f64) -> Option<Result<Self, String>> {
        if !s.vehicle.rolls() {
            return None;
        }
        let g = s.guidance.as_ref()?;
        if g.pairs_at_m.is_some() {
            return None;
        }
        let (pair, gains) = GuidancePair::of(s)?;
        Some(StandingLoop::of(s).map(|standing| Self {
            standing: standing.on_rigid_rail(),
            pair,
            gains,
            height_m: g.roll_height_m.unwrap_or(0.0),
            pairs: s.vehicle.mass_kg / pair.mass_kg,
            f_ext,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{I, Z, ZD};
    use crate::params::{Params, MU0};

    /// A magnet none of the scenarios has: 4.2 t, 600 turns, 0.18 m², 12 mm, 6.3 Ω.
    fn other_magnet() -> Params {
        Params {
            mass_kg: 4200.0,
            gravity_m_s2: 9.80665,
            resistance_ohm: 6.3,
            turns: 600.0,
            pole_area_m2: 0.18,
            target_gap_m: 0.012,
            beam_mass_kg: 900.0,
            beam_stiffness_n_per_m: 5.0e7,
            beam_damping_ratio: 0.02,
        }
    }

    /// The plant built from parameters alone (no scenario) holds the equilibrium that the
    /// force balance m g = μ₀N²A i²/(4δ²) gives, computed here from the numbers.
    #[test]
    fn plant_from_parameters_holds_its_force_balance() {
        let p = other_magnet();
        let i0 = p.target_gap_m
            * (p.mass_kg * p.gravity_m_s2 * 4.0 / (MU0 * 600.0 * 600.0 * 0.18)).sqrt();
        let model = Model {
            params: p,
            kind: ModelKind::Rigid,
            force_switch: false,
            pid: Pid {
                kp: 0.0,
                kd: 0.0,
                ki: 0.0,
                u0: p.resistance_ohm * i0,
                limit: None,
            },
            signal: ErrorSignal {
                feedback: crate::scenario::Feedback::Gap,
                target_gap_m: p.target_gap_m,
                target_position_m: p.target_gap_m,
            },
            fixed_current_a: i0,
        };
        let x = model.equilibrium();
        assert!((x[I] - i0).abs() < 1e-9 * i0);
        let mut plant = PlantStep::new(&model, &x, 4);
        for _ in 0..100 {
            plant.advance(p.resistance_ohm * i0, 0.0, 0.0, 1e-4);
        }
        // An unstable fixed point: rounding grows as e^{λt}, λ = √(2g/δ₀) ≈ 40 /s, so after
        // 10 ms it stays within a few ε of the start.
        assert!(
            (plant.state[0] - x[Z]).abs() < 1e-12,
            "{}",
            plant.state[0] - x[Z]
        );
        assert!(plant.state[1].abs() < 1e-10, "{}", plant.state[1]);
        assert!((plant.state[2] - i0).abs() < 1e-9 * i0);
        assert_eq!(x[ZD], 0.0);
    }

    /// The adapters only say which keys are which parameters: a scenario's plant, track and
    /// controller are the ones built from the parameters it names, bit for bit.
    #[test]
    fn scenario_adapters_map_keys_to_parameters() {
        let set: Vec<String> = [
            "model.kind=coupled",
            "vehicle.mass_kg=4200",
            "magnet.turns=600",
            "magnet.pole_area_m2=0.18",
            "magnet.target_gap_m=0.012",
            "magnet.resistance_ohm=6.3",
            "controller.kp=30000",
            "controller.kd=900",
            "controller.period_ticks=3",
            "initial.gap_m=0.0125",
            "sim.substeps=7",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let s = Scenario::from_toml_str("", "t", &set).unwrap();
        let m = Model::from_scenario(&s);
        assert_eq!(m.params.mass_kg, 4200.0);
        assert_eq!(m.params.turns, 600.0);
        assert_eq!(m.pid.kp, 30000.0);
        assert_eq!(m.pid.u0, 6.3 * m.params.eq_current_a());
        let x0 = m.initial_state(&s.initial);
        assert_eq!(x0[Z] - x0[crate::model::W], 0.0125);
        let a = PlantStep::from_scenario(&s);
        let b = PlantStep::new(&m, &x0, 7);
        assert_eq!(a.state, b.state);
        assert_eq!(a.substeps, 7);
        let c = ControllerStep::from_scenario(&s);
        assert_eq!(c.period_ticks, 3);
        assert_eq!(c.pid, m.pid);
        let t = TrackStep::from_scenario(&s);
        assert_eq!(t.state, TrackStep::new(&m, &x0, 7).state);
    }
}
