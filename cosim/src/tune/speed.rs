//! Tuning at speed (`emslev tune SCENARIO --speeds …`, issue 27 item 4): any scenario values
//! of a guideway scenario (controller gains, suspension, …) chosen so that the vehicle holds
//! every constraint over a set of speeds and irregularity seeds at once — a robust design —
//! each point judged by the speed study's runs ([`crate::study::speed_point`]) and by the
//! standing loop's stability. COBYLA, as the standing tuner, in coordinates scaled to [0, 1]
//! over each value's range (logarithmic for a positive range). An evaluation journal makes a
//! run resumable: the optimiser is deterministic, so a restarted run replays what the journal
//! holds without running it again and goes on from there.

use crate::study::{speed_point, voltage_bound, StudyError};
use crate::Scenario;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::Write;

/// A scenario value the tuner varies, within [lo, hi].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Param {
    /// The key, `section.key` (what `--set` takes).
    pub key: String,
    /// Lowest value.
    pub lo: f64,
    /// Highest value.
    pub hi: f64,
}

impl Param {
    /// Parses `section.key=LO:HI`.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (key, range) = s
            .split_once('=')
            .ok_or_else(|| format!("`{s}`: expected section.key=LO:HI"))?;
        let (lo, hi) = range
            .split_once(':')
            .ok_or_else(|| format!("`{s}`: expected section.key=LO:HI"))?;
        let num = |x: &str| {
            x.trim()
                .parse::<f64>()
                .map_err(|e| format!("`{s}`: `{x}`: {e}"))
        };
        let (lo, hi) = (num(lo)?, num(hi)?);
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(format!("`{s}`: LO < HI, both finite"));
        }
        let key = key.trim().to_string();
        if key.split('.').count() < 2 || key.split('.').any(str::is_empty) {
            return Err(format!(
                "`{s}`: the key is section.key (or section.table.key)"
            ));
        }
        Ok(Self { key, lo, hi })
    }

    fn log(&self) -> bool {
        self.lo > 0.0
    }

    /// The value at coordinate x ∈ [0, 1].
    pub fn at(&self, x: f64) -> f64 {
        let x = x.clamp(0.0, 1.0);
        if self.log() {
            (self.lo.ln() + x * (self.hi.ln() - self.lo.ln())).exp()
        } else {
            self.lo + x * (self.hi - self.lo)
        }
    }

    /// The coordinate of value v (clamped into the range).
    pub fn coordinate(&self, v: f64) -> f64 {
        let x = if self.log() {
            (v.max(self.lo).ln() - self.lo.ln()) / (self.hi.ln() - self.lo.ln())
        } else {
            (v - self.lo) / (self.hi - self.lo)
        };
        x.clamp(0.0, 1.0)
    }
}

/// What the tuner at speed minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SpeedObjective {
    /// The largest Sperling W_z over the runs.
    RideIndex,
    /// The largest gap deviation of any magnet over the runs  [m].
    GapDeviation,
    /// The largest |u| of any coil over the runs  [V].
    PeakVoltage,
    /// The largest current of any coil over the runs  [A].
    PeakCurrent,
}

impl SpeedObjective {
    /// Parses `ride-index`, `gap`, `peak-voltage` or `peak-current`.
    pub fn parse(s: &str) -> Result<Self, String> {
        Ok(match s {
            "ride-index" | "wz" => Self::RideIndex,
            "gap" => Self::GapDeviation,
            "peak-voltage" => Self::PeakVoltage,
            "peak-current" => Self::PeakCurrent,
            _ => {
                return Err(format!(
                    "`{s}`: expected ride-index, gap, peak-voltage or peak-current"
                ))
            }
        })
    }
}

/// The problem.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpeedSpec {
    /// The values varied.
    pub params: Vec<Param>,
    /// Speeds every point runs at  [m/s].
    pub speeds_m_s: Vec<f64>,
    /// Irregularity seeds every point runs with.
    pub seeds: Vec<u64>,
    /// Objective.
    pub objective: SpeedObjective,
    /// Gap band: every magnet's |gap − target| at most this  [m].
    pub max_gap_deviation_m: f64,
    /// |u| at most this  [V] (default: the scenario's supply or controller limit).
    pub max_voltage_v: Option<f64>,
    /// Current at most this  [A] (default: the scenario's current limit).
    pub max_current_a: Option<f64>,
    /// W_z at most this.
    pub max_ride_index: Option<f64>,
    /// The standing loop's delay margin on the controllers' outputs at least this  [s].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_delay_margin_s: Option<f64>,
    /// A vehicle as built: the secondary suspension's |stroke| at most this  [m].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_stroke_m: Option<f64>,
    /// Evaluations per start.
    pub max_evals: usize,
    /// Starts (the scenario's values first).
    pub starts: usize,
}

/// One run of a point: a speed and a seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedRun {
    /// Speed  [km/h].
    pub speed_kmh: f64,
    /// Irregularity seed.
    pub seed: u64,
    /// Largest gap deviation of any magnet  [m].
    pub gap_deviation_m: f64,
    /// Peak |u|  [V].
    pub peak_voltage_v: f64,
    /// Peak current  [A].
    pub peak_current_a: f64,
    /// Sperling W_z.
    pub ride_index: f64,
    /// Largest share of ticks at the voltage bound.
    pub at_limit_share: f64,
    /// The physical event, if any (kind, time  [s]).
    pub event: Option<(String, f64)>,
    /// A vehicle as built: the secondary suspension's largest |stroke|  [m].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stroke_m: Option<f64>,
}

/// One point, evaluated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedEvaluation {
    /// The coordinates (bit patterns: the journal's key).
    pub x_bits: Vec<u64>,
    /// The values, in the order of the spec's params.
    pub values: Vec<f64>,
    /// Every run.
    pub runs: Vec<SpeedRun>,
    /// The standing loop's spectral abscissa  [1/s] (`None`: no fixed point).
    pub abscissa_per_s: Option<f64>,
    /// The standing loop's delay margin on the controllers' outputs  [s] (computed when the
    /// spec bounds it; `None` also when no delay destabilises it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_margin_s: Option<f64>,
    /// Objective value (infinite when a run lost the vehicle; `null` in JSON).
    #[serde(with = "infinite_as_null")]
    pub objective: f64,
    /// The constraints missed, named with by how much.
    pub violations: Vec<String>,
    /// Each constraint's margin (≥ 0 met), in the order: held, stable, gap, voltage,
    /// current, ride index (and the delay margin, when bounded).
    pub margins: Vec<f64>,
}

impl SpeedEvaluation {
    /// Every constraint met.
    pub fn feasible(&self) -> bool {
        self.violations.is_empty()
    }

    /// How far from feasible: the sum of the missed margins.
    pub fn shortfall(&self) -> f64 {
        self.margins.iter().map(|m| (-m).max(0.0)).sum()
    }
}

/// The scenario at a point: the base with each param set (validated as `--set` would).
pub fn scenario_at(
    base: &Scenario,
    params: &[Param],
    values: &[f64],
) -> Result<Scenario, crate::ConfigError> {
    let sets: Vec<String> = params
        .iter()
        .zip(values)
        .map(|(p, v)| format!("{}={v:?}", p.key))
        .collect();
    Scenario::from_toml_str(&base.to_toml(), "(the tuned point)", &sets)
}

/// Evaluates a point: every (speed, seed) run in parallel, and the standing loop.
pub fn evaluate(
    base: &Scenario,
    spec: &SpeedSpec,
    x: &[f64],
) -> Result<SpeedEvaluation, StudyError> {
    let values: Vec<f64> = spec.params.iter().zip(x).map(|(p, &x)| p.at(x)).collect();
    let s = match scenario_at(base, &spec.params, &values) {
        Ok(s) => s,
        // A point the scenario refuses (a supply below a heavier magnet's u₀, …) is no
        // design: infeasible, with the reason.
        Err(why) => {
            return Ok(SpeedEvaluation {
                x_bits: x.iter().map(|v| v.to_bits()).collect(),
                values,
                runs: Vec::new(),
                abscissa_per_s: None,
                delay_margin_s: None,
                objective: f64::INFINITY,
                violations: vec![format!("a valid scenario: {why}")],
                margins: vec![
                    -1.0;
                    6 + usize::from(spec.min_delay_margin_s.is_some())
                        + usize::from(spec.max_stroke_m.is_some())
                ],
            })
        }
    };
    let pairs: Vec<(f64, u64)> = spec
        .speeds_m_s
        .iter()
        .flat_map(|&v| spec.seeds.iter().map(move |&k| (v, k)))
        .collect();
    let runs: Vec<SpeedRun> = pairs
        .par_iter()
        .map(|&(v, seed)| -> Result<SpeedRun, StudyError> {
            let mut t = s.clone();
            t.irregularity.seed = seed;
            let r = speed_point(&t, v)?;
            let max = |x: &[f64]| x.iter().copied().fold(0.0f64, f64::max);
            Ok(SpeedRun {
                speed_kmh: v * 3.6,
                seed,
                gap_deviation_m: max(&r.max_gap_deviation_m),
                peak_voltage_v: max(&r.peak_voltage_v),
                peak_current_a: max(&r.peak_current_a),
                ride_index: r.sperling_wz,
                at_limit_share: max(&r.at_limit_share),
                event: r.event,
                stroke_m: r.max_stroke_m,
            })
        })
        .collect::<Result<_, _>>()?;
    let abscissa = crate::vehicle::StandingLoop::of(&s)
        .and_then(|lp| lp.eigenvalues())
        .ok()
        .map(|e| e.iter().map(|l| l.re).fold(f64::NEG_INFINITY, f64::max));
    let worst = |f: fn(&SpeedRun) -> f64| runs.iter().map(f).fold(0.0f64, f64::max);
    let (gap, volt, cur, wz) = (
        worst(|r| r.gap_deviation_m),
        worst(|r| r.peak_voltage_v),
        worst(|r| r.peak_current_a),
        worst(|r| r.ride_index),
    );
    let lost = runs.iter().find(|r| r.event.is_some());
    let mut violations = Vec::new();
    let mut margins = Vec::new();
    margins.push(if lost.is_some() { -1.0 } else { 1.0 });
    if let Some(r) = lost {
        let (e, t) = r.event.clone().unwrap_or_default();
        violations.push(format!(
            "held: {e} at {t:.3} s at {:.0} km/h, seed {}",
            r.speed_kmh, r.seed
        ));
    }
    let stable = abscissa.map_or(-1.0, |a| if a < 0.0 { 1.0 } else { -1.0 });
    margins.push(stable);
    if stable < 0.0 {
        violations.push(format!(
            "standing loop stable: spectral abscissa {}",
            abscissa.map_or("(no fixed point)".into(), |a| format!("{a:.4} 1/s"))
        ));
    }
    // `at`: the value stands at its bound (a chopper's supply, which it cannot exceed): that
    // is a violation too.
    let mut bound =
        |name: &str, value: f64, limit: Option<f64>, at: bool, unit: &str, scale: f64| {
            let Some(l) = limit else {
                margins.push(1.0);
                return;
            };
            margins.push(if at { -1e-4 } else { 1.0 - value / l });
            if value > l {
                violations.push(format!(
                    "{name}: {:.4} {unit} > {:.4} {unit}",
                    value * scale,
                    l * scale
                ));
            } else if at {
                violations.push(format!(
                    "{name}: at the supply's {:.4} {unit} (saturated)",
                    l * scale
                ));
            }
        };
    bound(
        "gap band",
        gap,
        Some(spec.max_gap_deviation_m),
        false,
        "mm",
        1e3,
    );
    let vmax = spec.max_voltage_v.or_else(|| voltage_bound(&s));
    let at_bound = voltage_bound(&s).is_some_and(|l| volt >= l);
    bound("peak |u|", volt, vmax, at_bound, "V", 1.0);
    bound(
        "peak current",
        cur,
        spec.max_current_a.or(s.actuator.current_limit_a),
        false,
        "A",
        1.0,
    );
    bound("W_z", wz, spec.max_ride_index, false, "", 1.0);
    if spec.max_stroke_m.is_some() {
        let stroke = runs
            .iter()
            .filter_map(|r| r.stroke_m)
            .fold(0.0f64, f64::max);
        bound("stroke", stroke, spec.max_stroke_m, false, "mm", 1e3);
    }
    // The delay margin, bounded from below: no margin (unstable standing, or no crossing
    // found) counts as missed only when the loop is unstable.
    let delay_margin_s = match spec.min_delay_margin_s {
        None => None,
        Some(min) => {
            let m = if stable > 0.0 {
                crate::vehicle::StandingLoop::of(&s)
                    .and_then(|lp| lp.delay_margin())
                    .ok()
                    .flatten()
                    .map(|c| c.delay_s)
            } else {
                None
            };
            match (stable > 0.0, m) {
                (true, None) => margins.push(1.0),
                (true, Some(d)) => {
                    margins.push(d / min - 1.0);
                    if d < min {
                        violations.push(format!(
                            "delay margin: {:.3} µs < {:.3} µs",
                            d * 1e6,
                            min * 1e6
                        ));
                    }
                }
                (false, _) => {
                    margins.push(-1.0);
                    violations.push("delay margin: the standing loop is unstable".into());
                }
            }
            m
        }
    };
    let objective = if lost.is_some() {
        f64::INFINITY
    } else {
        match spec.objective {
            SpeedObjective::RideIndex => wz,
            SpeedObjective::GapDeviation => gap,
            SpeedObjective::PeakVoltage => volt,
            SpeedObjective::PeakCurrent => cur,
        }
    };
    Ok(SpeedEvaluation {
        x_bits: x.iter().map(|v| v.to_bits()).collect(),
        values,
        runs,
        abscissa_per_s: abscissa,
        delay_margin_s,
        objective,
        violations,
        margins,
    })
}

/// Where evaluations are kept across runs: one JSON line each after a header line naming the
/// problem, appended and flushed as it is made (a run cut short loses at most the evaluation
/// under way; a last line cut short is dropped on reading).
pub struct Journal {
    sink: Option<Box<dyn Write>>,
    seen: Vec<SpeedEvaluation>,
    /// Evaluations read back from an earlier run.
    pub resumed: usize,
}

impl Journal {
    /// No journal: evaluations are kept in memory only.
    pub fn none() -> Self {
        Self {
            sink: None,
            seen: Vec::new(),
            resumed: 0,
        }
    }

    /// The header line of a problem's journal: what defines the problem (values and ranges,
    /// speeds, seeds, objective, constraints), not how long it is searched (a run may resume
    /// with more evaluations or starts).
    pub fn header(spec: &SpeedSpec) -> String {
        let mut v = serde_json::to_value(spec).unwrap_or_default();
        if let Some(m) = v.as_object_mut() {
            m.remove("max_evals");
            m.remove("starts");
        }
        v.to_string()
    }

    /// A journal of `spec` appended to `sink`, whose earlier text is `existing` (what the file
    /// held, without a last line cut short). The header is written when it is new; another
    /// problem's journal is refused.
    pub fn resume(
        existing: &str,
        mut sink: Box<dyn Write>,
        spec: &SpeedSpec,
    ) -> Result<Self, String> {
        let header = Self::header(spec);
        let mut lines = existing.lines();
        let mut seen = Vec::new();
        match lines.next() {
            None => {
                writeln!(sink, "{header}").map_err(|e| e.to_string())?;
                sink.flush().map_err(|e| e.to_string())?;
            }
            Some(h) if h == header => {
                for (n, l) in lines.enumerate() {
                    let e = serde_json::from_str::<SpeedEvaluation>(l)
                        .map_err(|e| format!("line {}: {e}", n + 2))?;
                    seen.push(e);
                }
            }
            Some(_) => {
                return Err(
                    "it is the journal of another problem (other values, ranges, speeds, seeds, objective or constraints): give a new --journal".into(),
                )
            }
        }
        Ok(Self {
            resumed: seen.len(),
            sink: Some(sink),
            seen,
        })
    }

    /// Takes in the evaluations of another journal of the same problem (`text`, a shard's):
    /// kept and copied to this journal's file, those already here skipped; returns how many
    /// were new. Another problem's journal is refused.
    pub fn absorb(&mut self, text: &str, spec: &SpeedSpec) -> Result<usize, String> {
        let mut lines = text.lines();
        match lines.next() {
            None => return Ok(0),
            Some(h) if h == Self::header(spec) => {}
            Some(_) => {
                return Err(
                    "it is the journal of another problem (other values, ranges, speeds, seeds, objective or constraints)".into(),
                )
            }
        }
        let mut new = 0;
        for (n, l) in lines.enumerate() {
            let e = serde_json::from_str::<SpeedEvaluation>(l)
                .map_err(|e| format!("line {}: {e}", n + 2))?;
            if self.seen.iter().any(|s| s.x_bits == e.x_bits) {
                continue;
            }
            self.put(&e)?;
            new += 1;
        }
        self.resumed += new;
        Ok(new)
    }

    fn get(&self, x: &[f64]) -> Option<SpeedEvaluation> {
        let bits: Vec<u64> = x.iter().map(|v| v.to_bits()).collect();
        self.seen.iter().find(|e| e.x_bits == bits).cloned()
    }

    fn put(&mut self, e: &SpeedEvaluation) -> Result<(), String> {
        if let Some(f) = &mut self.sink {
            let line = serde_json::to_string(e).map_err(|e| e.to_string())?;
            writeln!(f, "{line}")
                .and_then(|()| f.flush())
                .map_err(|e| format!("the journal: {e}"))?;
        }
        self.seen.push(e.clone());
        Ok(())
    }
}

/// The result.
#[derive(Debug, Clone, Serialize)]
pub struct SpeedTuneResult {
    /// The scenario's own values, evaluated.
    pub scenario: SpeedEvaluation,
    /// The best feasible point (`None`: none found).
    pub best: Option<SpeedEvaluation>,
    /// Without a feasible point: the one nearest to feasible, and what binds there.
    pub nearest: Option<SpeedEvaluation>,
    /// Evaluations made (journal replays not counted).
    pub evaluations: usize,
    /// Evaluations replayed from the journal.
    pub replayed: usize,
}

/// Runs COBYLA from the scenario's values (and `spec.starts − 1` more points of the box), or,
/// with `shard` = (i, n), only from the starts k ≡ i (mod n) (every start's path depends only
/// on its own evaluations, so a run over every start with the shards' journals replays them).
/// `progress(made, replayed)` after each evaluation.
pub fn tune(
    base: &Scenario,
    spec: &SpeedSpec,
    journal: &mut Journal,
    shard: (usize, usize),
    progress: &dyn Fn(usize, usize),
) -> Result<SpeedTuneResult, StudyError> {
    let d = spec.params.len();
    let x0: Vec<f64> = spec
        .params
        .iter()
        .map(|p| p.coordinate(value_of(base, &p.key).unwrap_or(0.5 * (p.lo + p.hi))))
        .collect();
    let journal = std::cell::RefCell::new(journal);
    // Evaluations made and replayed, counted once per point however often the optimiser's
    // objective and constraints ask for it.
    let counts = std::cell::Cell::new((0usize, 0usize));
    let touched = std::cell::RefCell::new(std::collections::HashSet::<Vec<u64>>::new());
    let failure: std::cell::RefCell<Option<StudyError>> = std::cell::RefCell::new(None);
    let eval = |x: &[f64]| -> Option<SpeedEvaluation> {
        if failure.borrow().is_some() {
            return None;
        }
        let first = touched
            .borrow_mut()
            .insert(x.iter().map(|v| v.to_bits()).collect());
        if let Some(e) = journal.borrow().get(x) {
            if first {
                let (m, r) = counts.get();
                counts.set((m, r + 1));
                progress(m, r + 1);
            }
            return Some(e);
        }
        match evaluate(base, spec, x) {
            Ok(e) => {
                if let Err(msg) = journal.borrow_mut().put(&e) {
                    *failure.borrow_mut() = Some(StudyError::Setup(msg));
                    return None;
                }
                let (m, r) = counts.get();
                counts.set((m + 1, r));
                progress(m + 1, r);
                Some(e)
            }
            Err(err) => {
                *failure.borrow_mut() = Some(err);
                None
            }
        }
    };
    let scenario = eval(&x0).ok_or_else(|| {
        failure
            .borrow_mut()
            .take()
            .unwrap_or_else(|| StudyError::Setup("the scenario's point".into()))
    })?;
    let mut starts = vec![x0.clone()];
    for k in 1..spec.starts {
        // Deterministic spread over the box: alternate corners of the middle half.
        starts.push(
            (0..d)
                .map(|i| if (k >> (i % 8)) & 1 == 1 { 0.75 } else { 0.25 })
                .collect(),
        );
    }
    let bounds = vec![(0.0, 1.0); d];
    let (si, sn) = (shard.0, shard.1.max(1));
    for (_, xs) in starts.into_iter().enumerate().filter(|(k, _)| k % sn == si) {
        let cached = |x: &[f64]| eval(x);
        let f = |x: &[f64], _: &mut ()| {
            cached(x).map_or(1e9, |e| {
                if e.objective.is_finite() {
                    e.objective
                } else {
                    1e6
                }
            })
        };
        let margin =
            |i: usize| move |x: &[f64], _: &mut ()| cached(x).map_or(-1.0, |e| e.margins[i]);
        let (c0, c1, c2, c3, c4, c5) = (
            margin(0),
            margin(1),
            margin(2),
            margin(3),
            margin(4),
            margin(5),
        );
        let cons: Vec<&dyn cobyla::Func<()>> = vec![&c0, &c1, &c2, &c3, &c4, &c5];
        let _ = cobyla::minimize(
            f,
            &xs,
            &bounds,
            &cons,
            (),
            spec.max_evals,
            cobyla::RhoBeg::All(0.15),
            Some(cobyla::StopTols {
                xtol_rel: 1e-3,
                ..cobyla::StopTols::default()
            }),
        );
        if let Some(e) = failure.borrow_mut().take() {
            return Err(e);
        }
    }
    let journal = journal.into_inner();
    let seen = &journal.seen;
    let best = seen
        .iter()
        .filter(|e| e.feasible())
        .min_by(|a, b| a.objective.total_cmp(&b.objective))
        .cloned();
    let nearest = if best.is_none() {
        seen.iter()
            .min_by(|a, b| a.shortfall().total_cmp(&b.shortfall()))
            .cloned()
    } else {
        None
    };
    let (made, replayed) = counts.get();
    Ok(SpeedTuneResult {
        scenario,
        best,
        nearest,
        evaluations: made,
        replayed,
    })
}

/// A numeric value of a scenario by its `section.key` (through its TOML form).
pub fn value_of(s: &Scenario, key: &str) -> Option<f64> {
    let t: toml::Table = s.to_toml().parse().ok()?;
    let mut parts = key.split('.');
    let mut v = t.get(parts.next()?)?;
    for p in parts {
        v = v.get(p)?;
    }
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// An objective that is infinite (the vehicle lost) as JSON `null`, and back.
mod infinite_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
}
