//! A levitation magnet laterally offset under its rail (docs/LATERAL-MODEL.md, "The
//! levitation magnet offset under its rail"): the coupling of heave and sway through the
//! levitation magnets. A U-magnet whose pole faces (width w) sit under rail heads of the same
//! width, offset sideways by y at gap s, loses lift and pulls back toward the rail.
//!
//! The model is the magnetic circuit's permeance by flux paths (H. C. Roters, *Electromagnetic
//! Devices*, Wiley 1941, ch. V: the permeance of a region estimated from its probable flux
//! paths, straight lines and circular arcs). Per unit of pole length, relative to the aligned
//! pole (w/s):
//!
//! - the overlap, a straight path of length s over a width w − |y|: (w − |y|)/s;
//! - the fringing from the pole's overhanging strip (width |y|) to the rail head's side face:
//!   a strip at distance x beyond the rail's edge reaches it by a straight part s and a
//!   quarter circle, path length s + πx/2, ∫₀^|y| dx/(s + πx/2) = (2/π) ln(1 + π|y|/(2s)).
//!
//! The permeance factor is p(s, y) = 1 − |y|/w + (2s/(πw)) ln(1 + π|y|/(2s)) (p(s, 0) = 1), the
//! inductance L = 2C p/s (MODEL.md's L = 2C/s aligned), and the forces follow from the
//! co-energy W' = ½ L i²:
//!
//! - lift F_z = −∂W'/∂s = (C i²/s²)·q, q = p − s ∂p/∂s = 1 − (|y|/w)·a/(1 + a), a = π|y|/(2s);
//! - lateral F_y = ∂W'/∂y = −(C i²/s²)·(π y/(2w))/(1 + a): a restoring force, linear at small
//!   offsets with stiffness F_z0 π/(2w), saturating at F_z0 s/w for |y| ≫ s (the overlap
//!   term's constant pull, the model without fringing).
//!
//! What is left out: the fringing present when aligned (a constant of the pole, absorbed in
//! the thesis's pole area), the iron's reluctance, the flux in the rail head's far side, and
//! in the coil circuit the change of inductance with y (p − 1 = −π y²/(4sw) + …) and its
//! back-EMF (∝ y ẏ): second order in y.

use std::f64::consts::PI;

/// The permeance factor p(s, y) of a pole of width `pole_width_m` offset by `offset_m` at gap
/// `gap_m`, relative to the aligned pole [-].
pub fn permeance_factor(gap_m: f64, offset_m: f64, pole_width_m: f64) -> f64 {
    let y = offset_m.abs();
    1.0 - y / pole_width_m + 2.0 * gap_m / (PI * pole_width_m) * (PI * y / (2.0 * gap_m)).ln_1p()
}

/// The lift of the offset magnet relative to the aligned one's at the same gap and current,
/// q = 1 − (|y|/w)·a/(1 + a), a = π|y|/(2s) [-] (exactly 1 at y = 0).
pub fn lift_factor(gap_m: f64, offset_m: f64, pole_width_m: f64) -> f64 {
    let y = offset_m.abs();
    let a = PI * y / (2.0 * gap_m);
    1.0 - y / pole_width_m * a / (1.0 + a)
}

/// The lateral force of the offset magnet per unit of its aligned lift C i²/s²,
/// −(π y/(2w))/(1 + π|y|/(2s)) [-]: toward the rail (negative for y > 0).
pub fn lateral_factor(gap_m: f64, offset_m: f64, pole_width_m: f64) -> f64 {
    let a = PI * offset_m.abs() / (2.0 * gap_m);
    -(PI * offset_m / (2.0 * pole_width_m)) / (1.0 + a)
}

/// The levitation magnets under one guidance pair's share of the body: their lateral pull back
/// toward the rails when the body sways, from their lift and gap at the start of each tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Levitation {
    /// The levitation magnets' pole width w (the rail heads' width) [m].
    pub pole_width_m: f64,
    /// The guidance pair's share of the levitation magnets: its mass over the body's [-].
    pub share: f64,
    /// Per levitation magnet: the aligned lift C i²/s² [N] and the gap s [m] now.
    pub magnets: Vec<(f64, f64)>,
}

impl Levitation {
    /// The lateral force on the pair's share of the body at offset y [N] (toward the right
    /// rail; the rails sit at y = 0).
    pub fn lateral_force_n(&self, offset_m: f64) -> f64 {
        let f: f64 = self
            .magnets
            .iter()
            .map(|&(lift, gap)| lift * lateral_factor(gap, offset_m, self.pole_width_m))
            .sum();
        self.share * f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pole none of the scenarios has: 37 mm wide at a 9 mm gap.
    const W: f64 = 0.037;
    const S: f64 = 0.009;

    /// The closed-form fringing term against a quadrature of the flux paths themselves
    /// (∫₀^|y| dx/(s + πx/2), Simpson with 2000 panels).
    #[test]
    fn the_permeance_is_the_overlap_plus_the_quarter_circle_paths() {
        for y in [0.0005, 0.003, 0.011, -0.02] {
            let n = 2000;
            let h = f64::abs(y) / n as f64;
            let f = |x: f64| 1.0 / (S + PI * x / 2.0);
            let mut sum = f(0.0) + f(f64::abs(y));
            for k in 1..n {
                sum += if k % 2 == 1 { 4.0 } else { 2.0 } * f(k as f64 * h);
            }
            let fringe = sum * h / 3.0;
            // Per unit length, relative to the aligned pole's w/s.
            let p = ((W - f64::abs(y)) / S + fringe) * S / W;
            approx::assert_relative_eq!(permeance_factor(S, y, W), p, max_relative = 1e-10);
        }
    }

    /// Lift and lateral force are the co-energy's derivatives (central differences of
    /// W' = ½ (2C p(s, y)/s) i², with C i² = 1).
    #[test]
    fn the_forces_are_the_co_energys_derivatives() {
        let w = |s: f64, y: f64| permeance_factor(s, y, W) / s;
        for y in [0.0007, -0.004, 0.015] {
            let (hs, hy) = (1e-7, 1e-7);
            let lift = -(w(S + hs, y) - w(S - hs, y)) / (2.0 * hs);
            let lat = (w(S, y + hy) - w(S, y - hy)) / (2.0 * hy);
            // Aligned lift C i²/s² = 1/s².
            approx::assert_relative_eq!(lift * S * S, lift_factor(S, y, W), max_relative = 1e-6);
            approx::assert_relative_eq!(lat * S * S, lateral_factor(S, y, W), max_relative = 1e-6);
        }
    }

    #[test]
    fn aligned_the_magnet_is_the_thesis_magnet_and_offset_it_saturates() {
        assert_eq!(lift_factor(S, 0.0, W), 1.0);
        assert_eq!(permeance_factor(S, 0.0, W), 1.0);
        assert_eq!(lateral_factor(S, 0.0, W), 0.0);
        // Small offsets: stiffness π/(2w) per unit lift, lift lost ∝ y² (π y²/(2 s w)).
        let y = 1e-6;
        approx::assert_relative_eq!(
            -lateral_factor(S, y, W) / y,
            PI / (2.0 * W),
            max_relative = 1e-3
        );
        approx::assert_relative_eq!(
            1.0 - lift_factor(S, y, W),
            PI * y * y / (2.0 * S * W),
            max_relative = 1e-3
        );
        // Far offsets: the overlap's constant pull s/w (no fringing left to count).
        approx::assert_relative_eq!(lateral_factor(S, 1.0, W), -S / W, max_relative = 0.02);
        assert!(lateral_factor(S, -0.002, W) > 0.0);
    }

    #[test]
    fn the_share_scales_the_sum_of_the_magnets_pulls() {
        let l = Levitation {
            pole_width_m: W,
            share: 0.25,
            magnets: vec![(1000.0, S), (3000.0, 2.0 * S)],
        };
        let y = 0.002;
        let want =
            0.25 * (1000.0 * lateral_factor(S, y, W) + 3000.0 * lateral_factor(2.0 * S, y, W));
        approx::assert_relative_eq!(l.lateral_force_n(y), want, max_relative = 1e-15);
    }
}
