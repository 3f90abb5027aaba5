//! Physical parameters of the EMS suspension and the constants derived from them.
//!
//! Everything the model equations need, in SI units, resolved from a [`crate::Scenario`].
//! No number of the thesis lives here except as the documented defaults of the scenario.

use std::f64::consts::PI;

/// Vacuum permeability μ₀ = 4π·10⁻⁷  [H/m].
pub const MU0: f64 = 4.0e-7 * PI;

/// The physical parameters of one magnet–vehicle–beam oscillator (MODEL.md, Table 3.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Lumped oscillator mass m  [kg] (default 15 300).
    pub mass_kg: f64,
    /// Gravity g  [m/s²] (default 9.81).
    pub gravity_m_s2: f64,
    /// Coil resistance R  [Ω] (default 9.71).
    pub resistance_ohm: f64,
    /// Coil turns N  [-] (default 800).
    pub turns: f64,
    /// Magnetised pole area A_m  [m²] (default 0.25).
    pub pole_area_m2: f64,
    /// Target air gap δ₀  [m] (default 0.015).
    pub target_gap_m: f64,
    /// Equivalent beam mass M  [kg] (default 1941.7).
    pub beam_mass_kg: f64,
    /// Equivalent beam stiffness k = 48EI/L³  [N/m] (default 1.2892·10⁸).
    pub beam_stiffness_n_per_m: f64,
    /// Beam damping ratio ξ  [-] (default 0.01).
    pub beam_damping_ratio: f64,
}

impl Params {
    /// Magnet constant C = μ₀ N² A_m / 4  [H·m].
    pub fn magnet_constant(&self) -> f64 {
        MU0 * self.turns * self.turns * self.pole_area_m2 / 4.0
    }

    /// Equilibrium current i₀ = δ₀ √(m g / C)  [A].
    pub fn eq_current_a(&self) -> f64 {
        self.target_gap_m * (self.mass_kg * self.gravity_m_s2 / self.magnet_constant()).sqrt()
    }

    /// Equilibrium voltage u₀ = R i₀  [V].
    pub fn eq_voltage_v(&self) -> f64 {
        self.resistance_ohm * self.eq_current_a()
    }

    /// Beam natural circular frequency ωₙ = √(k/M)  [rad/s].
    pub fn beam_omega_n(&self) -> f64 {
        (self.beam_stiffness_n_per_m / self.beam_mass_kg).sqrt()
    }

    /// Static beam deflection under beam and vehicle weight, w* = (M + m) g / k  [m].
    pub fn eq_deflection_m(&self) -> f64 {
        (self.beam_mass_kg + self.mass_kg) * self.gravity_m_s2 / self.beam_stiffness_n_per_m
    }

    /// Left PD stability boundary of the rigid model, K_p = R √(m g / C) = R i₀/δ₀  [V/m].
    pub fn kp_left_boundary(&self) -> f64 {
        self.resistance_ohm * (self.mass_kg * self.gravity_m_s2 / self.magnet_constant()).sqrt()
    }

    /// Electromagnetic force f = sgn(δ)·C·i_e²/δ²  [N], i_e = max(i, 0) with the switch on.
    pub fn force_n(&self, gap_m: f64, current_a: f64, force_switch: bool) -> f64 {
        let ie = effective_current(current_a, force_switch);
        gap_m.signum() * self.magnet_constant() * ie * ie / (gap_m * gap_m)
    }
}

/// Effective current of the force law: i_e = max(i, 0) with the chapter-7 switch, else i.
pub fn effective_current(current_a: f64, force_switch: bool) -> f64 {
    if force_switch {
        current_a.max(0.0)
    } else {
        current_a
    }
}

#[cfg(test)]
mod tests {
    use crate::Scenario;
    use approx::assert_relative_eq;

    #[test]
    fn thesis_defaults_give_the_computed_equilibrium_of_model_md() {
        let p = Scenario::default().params();
        // MODEL.md: "the formula with the table's values gives 251.68 V and 25.920 A".
        assert_relative_eq!(p.eq_current_a(), 25.920, epsilon = 1e-3);
        assert_relative_eq!(p.eq_voltage_v(), 251.68, epsilon = 1e-2);
        // Thesis eq. 8.2: w* = 0.0014 m, z* = 0.0164 m.
        assert_relative_eq!(p.eq_deflection_m(), 0.0013120, epsilon = 1e-6);
        // Force at the equilibrium balances the weight exactly.
        let f = p.force_n(p.target_gap_m, p.eq_current_a(), true);
        assert_relative_eq!(f, p.mass_kg * p.gravity_m_s2, max_relative = 1e-12);
    }

    #[test]
    fn force_switch_zeroes_force_for_negative_current_only() {
        let p = Scenario::default().params();
        assert_eq!(p.force_n(0.015, -3.0, true), 0.0);
        assert!(
            p.force_n(0.015, -3.0, false) > 0.0,
            "without the switch the force still attracts"
        );
        assert_eq!(p.force_n(0.015, 3.0, true), p.force_n(0.015, 3.0, false));
    }
}
