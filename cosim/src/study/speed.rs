//! The guideway vehicle at each speed: amplification, gap deviation, ride comfort (Sperling).

use super::*;

/// One speed of `emslev study speed`: what the vehicle and the guideway do at that speed.
#[derive(Debug, Clone, Serialize)]
pub struct SpeedRow {
    /// Speed  [km/h].
    pub speed_kmh: f64,
    /// Speed  [m/s].
    pub speed_m_s: f64,
    /// Largest mid-span deflection of the watched span during the run  [m].
    pub max_deflection_m: f64,
    /// Largest static mid-span deflection of that span under the vehicle's static loads at any
    /// place  [m].
    pub static_deflection_m: f64,
    /// Dynamic amplification factor: max dynamic / max static mid-span deflection.
    pub amplification: f64,
    /// Per magnet: largest |gap − target|  [m].
    pub max_gap_deviation_m: Vec<f64>,
    /// Per magnet: peak current  [A].
    pub peak_current_a: Vec<f64>,
    /// Per magnet: peak |u| of the voltage applied  [V].
    pub peak_voltage_v: Vec<f64>,
    /// Per magnet: the share of the ticks at which the voltage stood at its limit
    /// ([`voltage_bound`]; 0 without one).
    pub at_limit_share: Vec<f64>,
    /// Car body vertical acceleration at its centre of mass, rms  [m/s²].
    pub acc_rms_m_s2: f64,
    /// …and its largest magnitude  [m/s²].
    pub acc_peak_m_s2: f64,
    /// Sperling's ride index W_z of the vertical acceleration.
    pub sperling_wz: f64,
    /// A vehicle as built: the secondary suspension's largest |stroke| of any support  [m].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_stroke_m: Option<f64>,
    /// The run's physical event (rail contact, falling away, divergence) and its time  [s].
    /// Every peak, rms, share and the ride index of a run with an event are of the motion
    /// while it was still held: up to the last tick at which every gap was within
    /// [`HELD_BAND`] of the target ([`Self::out_of_band_s`] on). What follows is the event: a
    /// magnet pulled in (the 1/δ² law without iron saturation gives it kilo-g and the current
    /// that drives it) or falling off, and the tick that crossed the rail.
    pub event: Option<(String, f64)>,
    /// With an event: the time of the first tick of its approach (some gap out of
    /// [`HELD_BAND`] from then until the event)  [s].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub out_of_band_s: Option<f64>,
    /// Simulated time  [s].
    pub duration_s: f64,
}

/// The gaps of a vehicle still held, as multiples of the target gap: a run with an event
/// reports its peaks up to the last tick at which every gap was within δ₀/2 … 2δ₀.
pub const HELD_BAND: (f64, f64) = (0.5, 2.0);

/// What [`speed_point`] accumulates over the ticks (kept as of the last tick every gap was
/// held, for a run that ends in an event).
#[derive(Clone, Default)]
struct Peaks {
    dev: Vec<f64>,
    peak_i: Vec<f64>,
    peak_u: Vec<f64>,
    at_limit: Vec<u64>,
    ticks: u64,
    stroke: Option<f64>,
    max_w: f64,
    acc2: f64,
    acc_peak: f64,
    acc_n: u64,
    bucket: f64,
    filled: u64,
    acc_ms: usize,
    t_end: f64,
}

pub use emslev_model::ride::{sperling_wy, sperling_wz};

/// The bound on the coil voltage: the chopper's supply `actuator.supply_v` or the
/// controller's own limit `controller.voltage_limit_v`, the lower of the two.
pub fn voltage_bound(s: &Scenario) -> Option<f64> {
    match (s.actuator.supply_v, s.controller.voltage_limit_v) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Runs a guideway scenario at one speed in the tick engine and measures it.
pub fn speed_point(s: &Scenario, speed_m_s: f64) -> Result<SpeedRow, StudyError> {
    use crate::msg::{
        names, EventMsg, ModuleStateMsg, PlantStateMsg, Stamped, TrackWatchMsg, VehicleStateMsg,
    };
    let mut s = s.clone();
    s.vehicle.speed_m_s = speed_m_s;
    s.validate()
        .map_err(|e| StudyError::Setup(format!("at {:.1} km/h: {e}", speed_m_s * 3.6)))?;
    let mut eng = crate::models::engine(&s, 0).map_err(|e| StudyError::Setup(e.to_string()))?;
    let g = eng.graph().clone();
    let n = s.vehicle.magnets_m.len();
    let states: Vec<usize> = (1..=n)
        .filter_map(|j| g.channel(&names::magnet(j, "state")))
        .collect();
    let watch = g.channel(names::TRACK_WATCH);
    let body = g.channel(names::VEHICLE_STATE);
    let modules: Vec<usize> = (1..=s.vehicle.modules.as_ref().map_or(0, |m| m.centres_m.len()))
        .filter_map(|m| g.channel(&names::module(m)))
        .collect();
    let ev = g.channel(names::EVENTS);
    let target = s.magnet.target_gap_m;
    let levitated = s.vehicle.kind == crate::scenario::VehicleKind::Levitated;
    let mut p = Peaks {
        dev: vec![0.0; n],
        peak_i: vec![0.0; n],
        peak_u: vec![0.0; n],
        at_limit: vec![0; n],
        stroke: (!modules.is_empty()).then_some(0.0),
        ..Peaks::default()
    };
    // As of the last tick at which every gap was held, and the time of the tick after it.
    let mut held = p.clone();
    let mut out_of_band: Option<f64> = None;
    let limit = voltage_bound(&s);
    let band = (HELD_BAND.0 * target, HELD_BAND.1 * target);
    // Vertical acceleration averaged over 1 ms for the ride index.
    let per = ((1e-3 / s.sim.tick_s).round() as u64).max(1);
    let mut acc_ms: Vec<f64> = Vec::new();
    let mut event = None;
    while let Some(v) = eng.tick() {
        // A physical event ends the run at this tick, and its samples are the step that
        // crossed the rail or blew up: they are the event, not peaks of the motion.
        for e in ev.into_iter().flat_map(|c| v.channel(c)) {
            if let Some(k) = e
                .get::<EventMsg>()
                .and_then(|e| crate::sim::event_kind(e.kind))
            {
                event.get_or_insert((format!("{k:?}"), e.header().time_ns as f64 * 1e-9));
            }
        }
        if event.is_some() {
            break;
        }
        p.ticks += 1;
        let mut in_band = true;
        for (j, &c) in states.iter().enumerate() {
            if let Some(m) = v.first(c).and_then(|m| m.get::<PlantStateMsg>()) {
                if levitated {
                    p.dev[j] = p.dev[j].max((m.gap_m - target).abs());
                    in_band &= (band.0..=band.1).contains(&m.gap_m);
                }
                p.peak_i[j] = p.peak_i[j].max(m.current_a);
                let u = m.voltage_v.abs();
                p.peak_u[j] = p.peak_u[j].max(u);
                // The controller clamps to exactly ±limit.
                if limit.is_some_and(|l| u >= l) {
                    p.at_limit[j] += 1;
                }
                if in_band {
                    continue;
                }
                out_of_band.get_or_insert(m.header.time_ns as f64 * 1e-9);
            }
        }
        for &c in &modules {
            if let (Some(m), Some(st)) = (
                v.first(c).and_then(|m| m.get::<ModuleStateMsg>()),
                p.stroke.as_mut(),
            ) {
                *st = st.max(m.stroke_m.abs());
            }
        }
        if let Some(m) = watch
            .and_then(|c| v.first(c))
            .and_then(|m| m.get::<TrackWatchMsg>())
        {
            p.max_w = p.max_w.max(m.deflection_m);
        }
        if let Some(m) = body
            .and_then(|c| v.first(c))
            .and_then(|m| m.get::<VehicleStateMsg>())
        {
            let a = m.heave_acc_m_s2;
            if a.is_finite() {
                p.acc2 += a * a;
                p.acc_peak = p.acc_peak.max(a.abs());
                p.acc_n += 1;
                p.bucket += a;
                p.filled += 1;
                if p.filled == per {
                    acc_ms.push(p.bucket / per as f64);
                    p.bucket = 0.0;
                    p.filled = 0;
                }
            }
            p.t_end = m.header.time_ns as f64 * 1e-9;
        }
        p.acc_ms = acc_ms.len();
        if in_band {
            // Back in the band: what left it was not the event's approach.
            out_of_band = None;
            held.clone_from(&p);
        }
        if v.last {
            break;
        }
    }
    // A run that ends in an event: its peaks are those of the motion while held.
    let run_end = p.t_end;
    let out_of_band_s = if event.is_some() {
        p = held;
        acc_ms.truncate(p.acc_ms);
        out_of_band
    } else {
        None
    };
    let Peaks {
        dev,
        peak_i,
        peak_u,
        at_limit,
        ticks,
        stroke,
        max_w,
        acc2,
        acc_peak,
        acc_n,
        ..
    } = p;
    let stat = static_midspan_max(&s);
    Ok(SpeedRow {
        speed_kmh: speed_m_s * 3.6,
        speed_m_s,
        max_deflection_m: max_w,
        static_deflection_m: stat,
        // Not measured when the vehicle never loaded the watched span.
        amplification: if stat > 0.0 && max_w > 0.0 {
            max_w / stat
        } else {
            f64::NAN
        },
        max_gap_deviation_m: dev,
        peak_current_a: peak_i,
        peak_voltage_v: peak_u,
        at_limit_share: at_limit
            .iter()
            .map(|&c| {
                if ticks > 0 {
                    c as f64 / ticks as f64
                } else {
                    0.0
                }
            })
            .collect(),
        acc_rms_m_s2: if acc_n > 0 {
            (acc2 / acc_n as f64).sqrt()
        } else {
            0.0
        },
        acc_peak_m_s2: acc_peak,
        sperling_wz: sperling_wz(&acc_ms, per as f64 * s.sim.tick_s),
        max_stroke_m: stroke,
        event,
        out_of_band_s,
        duration_s: run_end,
    })
}

/// The static deflection at a place under loads (x, F)  [m].
type StaticAt = dyn FnMut(&[(f64, f64)]) -> f64;

/// The largest static mid-span deflection of the watched span under the vehicle's static
/// loads, over every place of the vehicle (its centre moved in steps of 1/400 span: over the
/// watched beam for modal spans; within a span either side of the watched mid-span for an
/// endless line, in the static line of its window)  [m].
pub fn static_midspan_max(s: &Scenario) -> f64 {
    let v = crate::vehicle::Vehicle::of(s);
    let span = s.guideway.span_m;
    let w = s
        .guideway
        .watch_span
        .unwrap_or(s.guideway.spans.div_ceil(2).max(1));
    let mid = (w as f64 - 0.5) * span;
    let (lo, hi) = (
        v.offsets_m.iter().copied().fold(f64::INFINITY, f64::min),
        v.offsets_m
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max),
    );
    // The static deflection at the mid-span under loads (x, F), and the places to try.
    let (mut at_mid, from, to): (Box<StaticAt>, f64, f64) = match s.guideway.line() {
        Some((line, window)) => {
            let Ok(mut t) =
                emslev_model::guideway::line::LineTrack::new(line, window, s.sim.tick_s, mid)
            else {
                return 0.0;
            };
            (
                Box::new(move |loads| match t.settle(loads) {
                    Ok(()) => t.deflection(mid).0,
                    Err(_) => 0.0,
                }),
                mid - hi - span,
                mid - lo + span,
            )
        }
        None => {
            let modes = crate::vehicle::TrackModes::of(s);
            let beam = modes.beam_m;
            let b0 = ((mid / beam).floor()) * beam;
            (
                Box::new(move |loads| modes.static_deflection(loads, mid)),
                b0 - hi,
                b0 + beam - lo,
            )
        }
    };
    let steps = 400 * ((to - from) / span).ceil() as usize;
    let mut best = 0.0f64;
    let mut loads = Vec::with_capacity(v.magnets());
    for i in 0..=steps {
        let c = from + (to - from) * i as f64 / steps as f64;
        loads.clear();
        loads.extend(v.offsets_m.iter().zip(&v.loads_n).map(|(a, f)| (c + a, *f)));
        best = best.max(at_mid(&loads));
    }
    best
}

/// The critical speeds of the scenario's guideway for a moving load  [m/s], and what they
/// are: modal spans 2f₁L/i (i = 1 … 4), the periodic line's lowest band that has any (the
/// load line touching it, fastest four), the bed's (4kEI/m'²)^¼.
pub fn critical_speeds_of(s: &Scenario) -> (&'static str, Vec<f64>) {
    use crate::scenario::GuidewayLayout;
    match s.guideway.layout {
        GuidewayLayout::Periodic => {
            let line = s.guideway.periodic_line();
            let top = line.omega(11.5);
            let all = line.critical_speeds(top, 3);
            // The lowest band that has any (sorted band by band, fastest first).
            let band = all.first().map(|c| c.band);
            let v: Vec<f64> = all
                .iter()
                .filter(|c| Some(c.band) == band)
                .map(|c| c.speed_m_s)
                .take(4)
                .collect();
            (
                "the periodic line's lowest band that has any (analyze periodic)",
                v,
            )
        }
        GuidewayLayout::Bed => (
            "the bed's (4kEI/m'²)^¼",
            s.guideway
                .bed()
                .map(|b| vec![b.critical_speed_m_s()])
                .unwrap_or_default(),
        ),
        _ => {
            let f1 = crate::vehicle::TrackModes::of(s).omega_rad_s[0] / std::f64::consts::TAU;
            (
                "2f₁L/i",
                crate::guideway::critical_speeds(f1, s.guideway.span_m, 4),
            )
        }
    }
}

/// A lightly damped mode of the standing vehicle–guideway loop that the span-passing
/// excitation meets: a vehicle at speed v crossing spans of length L is forced at v/L and its
/// harmonics n·v/L, so the mode of damped frequency f resonates near v = f·L/n.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Resonance {
    /// Damped frequency of the mode  [Hz].
    pub frequency_hz: f64,
    /// Its damping ratio ζ = −Re λ / |λ|.
    pub damping_ratio: f64,
    /// Harmonic n of the span-passing frequency.
    pub harmonic: u32,
    /// The speed at which n·v/L is the mode's frequency  [km/h].
    pub speed_kmh: f64,
}

/// Damping ratio below which `study speed` names a standing-loop mode as a resonance.
pub const LIGHT_DAMPING: f64 = 0.02;

/// The resonances of a guideway scenario's standing loop (as `analyze standing` builds it)
/// with the span-passing frequency: every oscillating mode with ζ < `max_damping`, for the
/// harmonics 1…`harmonics`, at speeds within `speeds_kmh` (inclusive), sorted by speed.
pub fn passing_resonances(
    s: &Scenario,
    max_damping: f64,
    harmonics: u32,
    speeds_kmh: (f64, f64),
) -> Result<Vec<Resonance>, StudyError> {
    // The standing loop is modal; an endless line has none to name.
    if s.guideway.layout.is_line() {
        return Ok(Vec::new());
    }
    let eig = crate::vehicle::StandingLoop::of(s)
        .and_then(|lp| lp.eigenvalues())
        .map_err(|e| StudyError::Setup(format!("the standing loop: {e}")))?;
    let span = s.guideway.span_m;
    let mut out = Vec::new();
    for l in eig.iter().filter(|l| l.im > 0.0) {
        let zeta = -l.re / l.norm();
        if zeta.is_nan() || zeta >= max_damping {
            continue;
        }
        let f = l.im / (2.0 * std::f64::consts::PI);
        for n in 1..=harmonics {
            let v = f * span / f64::from(n) * 3.6;
            if (speeds_kmh.0..=speeds_kmh.1).contains(&v) {
                out.push(Resonance {
                    frequency_hz: f,
                    damping_ratio: zeta,
                    harmonic: n,
                    speed_kmh: v,
                });
            }
        }
    }
    out.sort_by(|a, b| a.speed_kmh.total_cmp(&b.speed_kmh));
    Ok(out)
}
