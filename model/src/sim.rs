//! The monolithic simulator: the whole scenario in one process, with the adaptive
//! reference integrator on the continuous closed loop (`Engine::Reference`) or with the
//! co-simulation's own fixed tick, zero-order holds and node step logic but no IPC
//! (`Engine::Tick`). The reference is what the co-simulation must converge to.

use crate::integrate::{Dopri5, IntegrateError, Tolerances};
use crate::model::{Model, State, I, W, WD, Z, ZD};
use crate::scenario::{ModelKind, Scenario};
use serde::Serialize;

/// Which solver runs the scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Engine {
    /// Dormand–Prince 5(4) on the continuous loop, metrics on the tick grid by dense output.
    #[default]
    Reference,
    /// Fixed tick, Moore plant and track, Mealy controller, zero-order holds.
    Tick,
    /// The multi-process co-simulation (same semantics as `Tick`; summaries of recorded runs).
    Cosim,
}

/// Options beyond the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions {
    /// Solver.
    pub engine: Engine,
    /// Keep a sample every this many seconds (rounded to whole ticks); `None` keeps none.
    pub sample_s: Option<f64>,
    /// Tick engine only: the plant applies the controller output of tick k − d.
    pub actuator_delay_ticks: u64,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            engine: Engine::Reference,
            sample_s: Some(1e-3),
            actuator_delay_ticks: 0,
        }
    }
}

/// One recorded instant.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Sample {
    /// Simulated time  [s].
    pub t_s: f64,
    /// Vehicle position z  [m].
    pub z_m: f64,
    /// ż  [m/s].
    pub zdot_m_s: f64,
    /// Rail deflection w  [m].
    pub w_m: f64,
    /// ẇ  [m/s].
    pub wdot_m_s: f64,
    /// Coil current  [A].
    pub current_a: f64,
    /// Coil voltage  [V].
    pub voltage_v: f64,
    /// Air gap  [m].
    pub gap_m: f64,
    /// Magnet force  [N].
    pub force_n: f64,
}

/// What stops a simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventKind {
    /// Gap ≤ 0: the magnet touches the rail.
    RailContact,
    /// Gap beyond `sim.gap_limit_m`: the vehicle fell away.
    FellAway,
    /// The state ran away faster than the solver can follow (finite-time blow-up, e.g. the
    /// negative-current runaway without the force switch) or became non-finite.
    Diverged,
    /// A guidance magnet touched its rail (`[guidance]`: a lateral gap ≤ 0).
    GuideContact,
}

/// A physical event.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Event {
    /// Kind.
    pub kind: EventKind,
    /// Simulated time  [s].
    pub t_s: f64,
}

/// Why a simulation failed (physical events are not failures).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The reference integrator failed.
    #[error(transparent)]
    Integrate(#[from] IntegrateError),
    /// The engine could not be set up (the co-simulation's graph, or an engine this crate
    /// does not have).
    #[error("{0}")]
    Setup(String),
    /// A block ended the run because it failed (an FMU call refused): the block's account.
    #[error("{0}")]
    Block(String),
}

/// Summary of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Engine used.
    pub engine: Engine,
    /// Model kind.
    pub model: &'static str,
    /// Ticks simulated.
    pub ticks: u64,
    /// Final state.
    #[serde(rename = "final")]
    pub last: Sample,
    /// max |δ − δ₀|  [m].
    pub max_gap_deviation_m: f64,
    /// Smallest gap  [m].
    pub min_gap_m: f64,
    /// Largest gap  [m].
    pub max_gap_m: f64,
    /// Time after which |δ − δ₀| stays within the band (`None`: still outside at the end)  [s].
    pub settling_time_s: Option<f64>,
    /// The settling band: 2 % of max |δ − δ₀|  [m].
    pub settle_band_m: f64,
    /// Largest current  [A].
    pub peak_current_a: f64,
    /// Smallest current  [A].
    pub min_current_a: f64,
    /// Physical events (the run stops at the first).
    pub events: Vec<Event>,
    /// Reference engine: accepted and rejected steps.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solver_steps: Option<(u64, u64)>,
    /// The body's sway (`[guidance]`, in the engines that run it: tick and co-simulation).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sway: Option<crate::guidance::SwaySummary>,
    /// The spans' lateral bending under the pair (`guideway.lateral_modes`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rails_lateral: Option<RailsLateral>,
    /// The body's yaw between several guidance pairs (`guidance.pairs_at_m`; `sway` is then
    /// the worst pair's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub yaw: Option<crate::yaw::YawSummary>,
    /// The guideway body's roll (`vehicle.magnets_lateral_m`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub roll: Option<RollSummary>,
}

/// The body's roll over a run (`vehicle.magnets_lateral_m`), from the plant's `/vehicle/roll`
/// samples, one a tick.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RollSummary {
    /// The largest |φ| [rad].
    pub peak_roll_rad: f64,
    /// The largest |φ̇| [rad/s].
    pub peak_roll_rate_rad_s: f64,
    /// φ at the last sample [rad].
    pub end_roll_rad: f64,
    /// The largest |h_g ΣF_y|, the guidance forces' roll moment [N·m].
    pub peak_guidance_moment_n_m: f64,
}

impl RollSummary {
    /// One sample: φ, φ̇ and the guidance's roll moment.
    pub fn push(&mut self, roll_rad: f64, roll_rate_rad_s: f64, guidance_moment_n_m: f64) {
        self.peak_roll_rad = self.peak_roll_rad.max(roll_rad.abs());
        self.peak_roll_rate_rad_s = self.peak_roll_rate_rad_s.max(roll_rate_rad_s.abs());
        self.peak_guidance_moment_n_m =
            self.peak_guidance_moment_n_m.max(guidance_moment_n_m.abs());
        self.end_roll_rad = roll_rad;
    }
}

/// The rails' lateral deflection over a run (`guideway.lateral_modes`), from the track's
/// `/guidance/rail` samples, one a tick.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RailsLateral {
    /// The largest |w̄|, the deflection the guidance pair saw (share-weighted under the
    /// stations)  [m].
    pub max_deflection_m: f64,
    /// The largest |w| at the watched span's middle  [m].
    pub max_watch_m: f64,
}

impl RailsLateral {
    /// Adds one tick's sample.
    pub fn push(&mut self, deflection_m: f64, watch_m: f64) {
        self.max_deflection_m = self.max_deflection_m.max(deflection_m.abs());
        self.max_watch_m = self.max_watch_m.max(watch_m.abs());
    }
}

/// Result of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct SimResult {
    /// Recorded samples.
    pub samples: Vec<Sample>,
    /// Summary.
    pub summary: Summary,
}

/// Running metrics on the tick grid, with bounded memory for the settling time: the maximum
/// deviation is kept per block of ticks (at most ~100 000 blocks).
pub struct Metrics {
    target: f64,
    max_dev: f64,
    min_gap: f64,
    max_gap: f64,
    peak_i: f64,
    min_i: f64,
    block_len: u64,
    in_block: u64,
    block_max: f64,
    blocks: Vec<(f64, f64)>,
}

impl Metrics {
    /// For a target gap and the number of ticks to come.
    pub fn new(target: f64, ticks: u64) -> Self {
        Self {
            target,
            max_dev: 0.0,
            min_gap: f64::INFINITY,
            max_gap: f64::NEG_INFINITY,
            peak_i: f64::NEG_INFINITY,
            min_i: f64::INFINITY,
            block_len: (ticks / 100_000).max(1),
            in_block: 0,
            block_max: 0.0,
            blocks: Vec::new(),
        }
    }

    /// Adds the sample of one tick.
    pub fn push(&mut self, t: f64, gap: f64, i: f64) {
        let dev = (gap - self.target).abs();
        self.max_dev = self.max_dev.max(dev);
        self.min_gap = self.min_gap.min(gap);
        self.max_gap = self.max_gap.max(gap);
        self.peak_i = self.peak_i.max(i);
        self.min_i = self.min_i.min(i);
        self.block_max = self.block_max.max(dev);
        self.in_block += 1;
        if self.in_block == self.block_len {
            self.blocks.push((t, self.block_max));
            self.in_block = 0;
            self.block_max = 0.0;
        }
    }

    /// The summary of a finished run.
    pub fn summary(
        mut self,
        engine: Engine,
        kind: ModelKind,
        ticks: u64,
        last: Sample,
        events: Vec<Event>,
        solver_steps: Option<(u64, u64)>,
    ) -> Summary {
        let (settling_time_s, settle_band_m) = self.settling(last.t_s);
        Summary {
            engine,
            model: kind.name(),
            ticks,
            last,
            max_gap_deviation_m: self.max_dev,
            min_gap_m: self.min_gap,
            max_gap_m: self.max_gap,
            settling_time_s,
            settle_band_m,
            peak_current_a: self.peak_i,
            min_current_a: self.min_i,
            events,
            solver_steps,
            sway: None,
            rails_lateral: None,
            yaw: None,
            roll: None,
        }
    }

    /// (settling time, band).
    fn settling(&mut self, t_end: f64) -> (Option<f64>, f64) {
        if self.in_block > 0 {
            self.blocks.push((t_end, self.block_max));
            self.in_block = 0;
        }
        let band = 0.02 * self.max_dev;
        if self.max_dev == 0.0 {
            return (Some(0.0), 0.0);
        }
        match self.blocks.iter().rposition(|&(_, m)| m > band) {
            None => (Some(0.0), band),
            Some(k) if k + 1 == self.blocks.len() => (None, band),
            Some(k) => (Some(self.blocks[k].0), band),
        }
    }
}

fn sample_of(model: &Model, t: f64, x: &State) -> Sample {
    let (gap, _) = model.gap(x);
    Sample {
        t_s: t,
        z_m: x[Z],
        zdot_m_s: x[ZD],
        w_m: x[W],
        wdot_m_s: x[WD],
        current_a: x[I],
        voltage_v: model.voltage(x),
        gap_m: gap,
        force_n: model.force(x),
    }
}

fn classify(gap: f64, limit: f64) -> Option<EventKind> {
    if gap <= 0.0 {
        Some(EventKind::RailContact)
    } else if gap >= limit {
        Some(EventKind::FellAway)
    } else {
        None
    }
}

/// Runs a scenario with the reference engine (the tick engine is the co-simulation's, in
/// `emslev-cosim`, whose `sim::simulate` runs every engine). `progress` is called now and then
/// with the simulated time reached.
pub fn simulate(
    s: &Scenario,
    opts: &SimOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<SimResult, SimError> {
    match opts.engine {
        Engine::Reference => simulate_reference(s, opts, progress),
        Engine::Tick | Engine::Cosim => Err(SimError::Setup(
            "the tick engine is in emslev-cosim (emslev_cosim::sim::simulate)".into(),
        )),
    }
}

/// Every how many ticks of `tick_s` a sample is kept.
pub fn sample_every(tick_s: f64, opts: &SimOptions) -> Option<u64> {
    opts.sample_s.map(|d| ((d / tick_s).round() as u64).max(1))
}

/// Absolute tolerances from the physical scales of each state.
pub fn reference_tolerances(model: &Model, rtol: f64) -> Tolerances<6> {
    let p = &model.params;
    let d0 = p.target_gap_m;
    let w_ref = (2.0 * p.gravity_m_s2 / d0).sqrt();
    let atol =
        State::from_column_slice(&[d0, d0 * w_ref, d0, d0 * w_ref, p.eq_current_a(), d0]) * rtol;
    Tolerances {
        rtol,
        atol,
        h_max: 1e-3,
    }
}

fn simulate_reference(
    s: &Scenario,
    opts: &SimOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<SimResult, SimError> {
    if s.controller.period_ticks > 1 {
        return Err(SimError::Setup(format!(
            "controller.period_ticks = {}: the reference engine integrates a continuous controller; a digital controller runs in the tick engine (--engine tick) and the co-simulation",
            s.controller.period_ticks
        )));
    }
    let model = Model::from_scenario(s);
    let x0 = model.initial_state(&s.initial);
    let ticks = s.ticks();
    let h_ns = s.tick_ns();
    let t_of = |k: u64| (k * h_ns) as f64 * 1e-9;
    let t_end = t_of(ticks);
    let limit = s.gap_limit_m();
    let every = sample_every(s.sim.tick_s, opts);
    let mut metrics = Metrics::new(model.params.target_gap_m, ticks);
    let mut samples = Vec::new();
    let mut events = Vec::new();
    let m2 = model.clone();
    let mut solver = Dopri5::new(
        move |t, x: &State, dx: &mut State| m2.rhs(t, x, dx),
        0.0,
        x0,
        reference_tolerances(&model, s.sim.rtol),
    );
    let mut k: u64 = 0;
    let mut last = sample_of(&model, 0.0, &x0);
    let mut prev_t: f64 = 0.0;
    'outer: while k <= ticks {
        let dense = match solver.step(t_end) {
            Ok(d) => d,
            Err(IntegrateError::StepUnderflow { t } | IntegrateError::NonFinite { t }) => {
                // The model's one finite-time singularity is the gap closing (the force goes
                // as 1/δ²): a step that cannot be taken with the gap closing below its target
                // is the magnet reaching the rail, not a divergence.
                let (gap, rate) = model.gap(&solver.x);
                let kind = if gap.is_finite() && gap < model.params.target_gap_m && rate < 0.0 {
                    EventKind::RailContact
                } else {
                    EventKind::Diverged
                };
                events.push(Event { kind, t_s: t });
                break 'outer;
            }
        };
        // A gap that reached 0 inside the step, between two ticks: rail contact there (the
        // step after it would blow up, and the next tick would see whatever that left).
        let (g1, _) = model.gap(&dense.eval(dense.t1()));
        if g1 <= 0.0 {
            let g = |tt: f64| model.gap(&dense.eval(tt)).0;
            let (mut lo, mut hi) = (dense.t0, dense.t1());
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if g(mid) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            // The ticks before the contact are samples like any other.
            while k <= ticks && t_of(k) < hi {
                let t = t_of(k);
                let x = if k == 0 { x0 } else { dense.eval(t) };
                let smp = sample_of(&model, t, &x);
                metrics.push(t, smp.gap_m, smp.current_a);
                if every.is_some_and(|e| k.is_multiple_of(e)) {
                    samples.push(smp);
                }
                last = smp;
                k += 1;
            }
            events.push(Event {
                kind: EventKind::RailContact,
                t_s: hi,
            });
            break 'outer;
        }
        while k <= ticks && t_of(k) <= dense.t1() {
            let t = t_of(k);
            let x = if k == 0 { x0 } else { dense.eval(t) };
            let smp = sample_of(&model, t, &x);
            if let Some(kind) = classify(smp.gap_m, limit) {
                // Locate the crossing inside (prev_t, t] on the dense output.
                let g = |tt: f64| model.gap(&dense.eval(tt)).0;
                let f = |gap: f64| {
                    if kind == EventKind::RailContact {
                        gap
                    } else {
                        gap - limit
                    }
                };
                let (mut lo, mut hi) = (prev_t.max(dense.t0), t);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if (f(g(mid)) > 0.0) == (kind == EventKind::RailContact) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                events.push(Event { kind, t_s: hi });
                metrics.push(t, smp.gap_m, smp.current_a);
                last = smp;
                k += 1;
                break 'outer;
            }
            metrics.push(t, smp.gap_m, smp.current_a);
            if every.is_some_and(|e| k.is_multiple_of(e)) {
                samples.push(smp);
            }
            last = smp;
            prev_t = t;
            k += 1;
        }
        progress(dense.t1());
    }
    if every.is_some() && samples.last() != Some(&last) {
        samples.push(last);
    }
    let steps = Some((solver.accepted, solver.rejected));
    Ok(SimResult {
        samples,
        summary: metrics.summary(
            Engine::Reference,
            s.model.kind,
            k.saturating_sub(1),
            last,
            events,
            steps,
        ),
    })
}

/// The summary of a recorded trajectory (one sample per tick) of a `kind` model whose
/// target gap is `target_gap_m`, as `simulate` prints it.
pub fn summarize(
    samples: &[Sample],
    engine: Engine,
    kind: ModelKind,
    target_gap_m: f64,
    events: Vec<Event>,
) -> Summary {
    let mut metrics = Metrics::new(target_gap_m, samples.len() as u64);
    for smp in samples {
        metrics.push(smp.t_s, smp.gap_m, smp.current_a);
    }
    let last = samples.last().copied().unwrap_or_default();
    metrics.summary(
        engine,
        kind,
        samples.len().saturating_sub(1) as u64,
        last,
        events,
        None,
    )
}
