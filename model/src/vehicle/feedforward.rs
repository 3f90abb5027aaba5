//! Feed-forward of the guideway's known static deflection line (`controller.feedforward =
//! "static-deflection"`): the voltage that lets magnet j follow the rail as the vehicle's own
//! weight bends it, computed ahead from the track's modes, so that the gap law only has to
//! correct what is not known (the dynamic part, the irregularity).
//!
//! Under the vehicle at X(t) = x₀ + v t the rail under magnet j sits at the static deflection
//! r_j(t) = w_s(x_j(t); loads at x_k(t)) (the quasi-static line, exact for v ≪ the critical
//! speed). Holding the gap at δ₀ while the magnet follows it needs z̈_j = r̈_j, so the force
//! F_j = m_j (g − r̈_j) (m_j its share of the weight), the current i_j = i₀ √(1 − r̈_j/g)
//! (F = C i²/δ₀²) and, the gap constant (no back-EMF), the voltage u = R i + L₀ di/dt with
//! L₀ = 2C/δ₀: the exact inverse of the magnet's model along the line — a flatness-based
//! feed-forward (Fliess, Lévine, Martin & Rouchon, Int. J. Control 61(6), 1995; for a levitated
//! magnet e.g. Rudolph & Delaleau, Proc. IEEE CCA 1998). The feed-forward part is u − u₀;
//! r̈ and r⃛ are central differences over a tenth of a span ([`stencil_m`]), which low-pass the
//! line.

use super::{TrackModes, Vehicle};
use crate::control::VoltageSchedule;
use crate::params::Params;

/// Spacing of the table along the track  [m].
const GRID_M: f64 = 0.05;
/// The finite differences' step along the track for r̈ and r⃛ over spans of `span_m`: a tenth
/// of the span. The differences are then also the line's low-pass: the kinks of the line
/// (where a magnet crosses a support or enters the track) would ask for a jerk the coil cannot
/// give, in voltage spikes of hundreds of volts; a tenth of a span passes the span-passing
/// harmonic v/L with 2 % (r̈) and 6 % (r⃛) less than exact and stops what is shorter than the
/// stencil. (Tried on cruise-700 at 700 km/h: a 0.25 m stencil drove the coils to the 800 V
/// supply; 3 m halved the cabin's rms acceleration with 56 V peaks.)
pub fn stencil_m(span_m: f64) -> f64 {
    span_m / 10.0
}

/// Magnet j's feed-forward voltage u_ff(t) along its static deflection line.
pub struct DeflectionFeedForward;

impl DeflectionFeedForward {
    /// The feed-forward of magnet j (`magnet` its parameters, its share of the weight in its
    /// mass) of `vehicle` over `modes`, for t in [0, `duration_s`]; `None` standing still.
    pub fn schedule(
        vehicle: &Vehicle,
        modes: &TrackModes,
        magnet: &Params,
        j: usize,
        duration_s: f64,
    ) -> Option<VoltageSchedule> {
        let v = vehicle.speed_m_s;
        if v == 0.0 {
            return None;
        }
        let dt = GRID_M / v.abs();
        let step = ((stencil_m(modes.span_m) / GRID_M).round() as i64).max(1);
        let n = (duration_s / dt).ceil() as i64 + 1;
        // r on the grid, with `2·step` points either side for the stencils.
        let r = |i: i64| -> f64 {
            let t = i as f64 * dt;
            let loads: Vec<(f64, f64)> = (0..vehicle.magnets())
                .map(|k| (vehicle.x(k, t), vehicle.loads_n[k]))
                .collect();
            modes.static_deflection(&loads, vehicle.x(j, t))
        };
        let rs: Vec<f64> = (-2 * step..n + 2 * step).map(r).collect();
        let at = |i: i64| rs[(i + 2 * step) as usize];
        let h = step as f64 * dt;
        let g = magnet.gravity_m_s2;
        let i0 = magnet.eq_current_a();
        let l0 = 2.0 * magnet.magnet_constant() / magnet.target_gap_m;
        let table = (0..n)
            .map(|i| {
                let (m2, m1, p1, p2) = (
                    at(i - 2 * step),
                    at(i - step),
                    at(i + step),
                    at(i + 2 * step),
                );
                let acc = (p1 - 2.0 * at(i) + m1) / (h * h);
                let jerk = (p2 - 2.0 * p1 + 2.0 * m1 - m2) / (2.0 * h * h * h);
                ff_voltage(magnet.resistance_ohm, l0, i0, g, acc, jerk)
            })
            .collect();
        Some(VoltageSchedule::new(dt, table))
    }
}

/// u − u₀ that holds the gap at δ₀ while the magnet accelerates at `acc` with jerk `jerk`
/// (downward positive): R (i − i₀) + L₀ di/dt, i = i₀ √(1 − acc/g) (the force cannot pull
/// below zero: i ≥ 0).
pub fn ff_voltage(r_ohm: f64, l0_h: f64, i0: f64, g: f64, acc: f64, jerk: f64) -> f64 {
    let share = (1.0 - acc / g).max(1e-6);
    let i = i0 * share.sqrt();
    let di = -i0 * jerk / (2.0 * g * share.sqrt());
    r_ohm * (i - i0) + l0_h * di
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    /// One magnet crossing one simply supported span, one mode: the static deflection under
    /// it is r(t) = F/(Mω²)·sin²(πvt/L) = F/(2Mω²)(1 − cos Ωt), Ω = 2πv/L, so r̈ and r⃛ are
    /// closed forms; through central differences of step h they come out scaled by the
    /// stencils' transfer functions 2(1 − cos Ωh)/(Ωh)² and (2 sin Ωh − sin 2Ωh)/(Ωh)³. The
    /// tabulated feed-forward is the magnet's inverse on them.
    #[test]
    fn one_load_on_one_mode_is_the_closed_form() {
        let sets: Vec<String> = [
            "model.kind=guideway",
            "guideway.layout=\"simply-supported\"",
            "guideway.spans=3",
            "guideway.span_m=24",
            "guideway.modes=1",
            "vehicle.mass_kg=9000",
            "vehicle.magnets_m=[0.0]",
            "vehicle.speed_m_s=90",
            "vehicle.entry_m=0.0",
            "magnet.turns=420",
            "magnet.resistance_ohm=0.7",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let s = Scenario::from_toml_str("", "t", &sets).unwrap();
        let v = Vehicle::of(&s);
        let modes = TrackModes::of(&s);
        let p = v.magnet_params(&s.params(), 0);
        let ff = DeflectionFeedForward::schedule(&v, &modes, &p, 0, 0.5).unwrap();
        let (l, speed) = (24.0, 90.0);
        let a = v.loads_n[0] / (modes.modal_mass_kg[0] * modes.omega_rad_s[0].powi(2));
        // sin²(kt) = (1 − cos 2kt)/2, k = πv/L.
        let k = std::f64::consts::PI * speed / l;
        let x = 2.0 * k * stencil_m(l) / speed;
        let f2 = 2.0 * (1.0 - x.cos()) / (x * x);
        let f3 = (2.0 * x.sin() - (2.0 * x).sin()) / (x * x * x);
        let l0 = 2.0 * p.magnet_constant() / p.target_gap_m;
        let mut worst = 0.0f64;
        let mut scale = 0.0f64;
        // Over the first span (the magnet on beam 1 only), clear of its ends by a stencil.
        for i in 1..100 {
            let t = 0.06 + 0.0015 * i as f64;
            let acc = f2 * a * 2.0 * k * k * (2.0 * k * t).cos();
            let jerk = -f3 * a * 4.0 * k * k * k * (2.0 * k * t).sin();
            let want = ff_voltage(
                p.resistance_ohm,
                l0,
                p.eq_current_a(),
                p.gravity_m_s2,
                acc,
                jerk,
            );
            worst = worst.max((ff.voltage(t) - want).abs());
            scale = scale.max(want.abs());
        }
        assert!(scale > 1.0, "the case moves the rail: {scale} V");
        assert!(worst < 2e-3 * scale, "{worst} V of {scale} V");
    }

    /// The inverse is the model's: a magnet fed u₀ + u_ff(t) by the coil equation, with its
    /// gap held, carries the force m (g − r̈) its acceleration needs.
    #[test]
    fn the_voltage_is_the_coils_inverse() {
        let p = Params {
            mass_kg: 5000.0,
            gravity_m_s2: 9.81,
            resistance_ohm: 1.3,
            turns: 300.0,
            pole_area_m2: 0.11,
            target_gap_m: 0.012,
            beam_mass_kg: 1.0,
            beam_stiffness_n_per_m: 1.0,
            beam_damping_ratio: 0.0,
        };
        let (g, i0) = (p.gravity_m_s2, p.eq_current_a());
        let l0 = 2.0 * p.magnet_constant() / p.target_gap_m;
        // r̈(t) = A sin(ωt): integrate di/dt = (u − R i)/L₀ with u = u₀ + u_ff.
        let (amp, w, h) = (2.0f64, 30.0f64, 1e-6);
        let mut i = i0 * (1.0f64).sqrt();
        let mut t = 0.0f64;
        for _ in 0..200_000 {
            let u = p.eq_voltage_v()
                + ff_voltage(
                    p.resistance_ohm,
                    l0,
                    i0,
                    g,
                    amp * (w * t).sin(),
                    amp * w * (w * t).cos(),
                );
            i += h * (u - p.resistance_ohm * i) / l0;
            t += h;
        }
        let force = p.force_n(p.target_gap_m, i, false);
        let want = p.mass_kg * (g - amp * (w * t).sin());
        assert!((force - want).abs() < 1e-4 * want, "{force} N vs {want} N");
    }
}
