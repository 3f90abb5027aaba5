//! The coil's supply: a chopper (a switched bridge on a DC link) as the averaged converter of
//! docs/ACTUATOR-MODEL.md. Its switching period (tens of µs) is below the tick, so over a tick
//! it applies the mean voltage the controller commands, within what the DC link and the bridge
//! can give: |u| ≤ U_s (saturation); a half bridge (the usual EMS chopper, one switch and one
//! diode per leg) drives the current one way only, so at i ≤ 0 it cannot apply a negative
//! voltage; and a current limit I_max caps u at what holds the current there, R·I_max.

use crate::scenario::Bridge;

/// The chopper of one coil.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chopper {
    /// DC-link voltage U_s: |u| ≤ U_s  [V] (`None`: an ideal supply).
    pub supply_v: Option<f64>,
    /// Current limit I_max  [A] (`None`: none).
    pub current_limit_a: Option<f64>,
    /// Which bridge.
    pub bridge: Bridge,
    /// Coil resistance R  [Ω] (what holds a current: R·i).
    pub resistance_ohm: f64,
}

/// What the chopper applied at one tick, and what bound it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Applied {
    /// Mean voltage over the tick  [V].
    pub voltage_v: f64,
    /// The supply bounded it (|command| beyond U_s).
    pub saturated: bool,
    /// The current limit bounded it.
    pub current_limited: bool,
    /// The half bridge refused a negative voltage at i ≤ 0.
    pub blocked: bool,
}

impl Chopper {
    /// The voltage applied for `command_v` with the coil at current `current_a` (the tick's
    /// measurement).
    pub fn apply(&self, command_v: f64, current_a: f64) -> Applied {
        let mut a = Applied {
            voltage_v: command_v,
            ..Applied::default()
        };
        if let Some(l) = self.current_limit_a {
            let hold = self.resistance_ohm * l;
            if current_a >= l && a.voltage_v > hold {
                a.voltage_v = hold;
                a.current_limited = true;
            } else if self.bridge == Bridge::Full && current_a <= -l && a.voltage_v < -hold {
                a.voltage_v = -hold;
                a.current_limited = true;
            }
        }
        if let Some(u) = self.supply_v {
            if a.voltage_v.abs() > u {
                a.voltage_v = u.copysign(a.voltage_v);
                a.saturated = true;
            }
        }
        if self.bridge == Bridge::Half && current_a <= 0.0 && a.voltage_v < 0.0 {
            a.voltage_v = 0.0;
            a.blocked = true;
        }
        a
    }
}

/// The inner current loop of the EMS cascade: the coil voltage that makes the current follow
/// the gap controller's command, u = R i* + K_p (i* − i) + K_i I, with I_{k+1} = I_k + h (i* − i)
/// (the rectangle rule, like the gap controller's integral). The R i* term holds the commanded
/// current at a steady gap; K_p sets the loop's bandwidth, ≈ K_p/L(δ) rad/s with
/// L(δ) = 2C/δ the coil's inductance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentLoop {
    /// K_p  [V/A].
    pub kp_v_per_a: f64,
    /// K_i  [V/(A·s)].
    pub ki_v_per_a_s: f64,
    /// Coil resistance R  [Ω].
    pub resistance_ohm: f64,
    /// Tick h  [s].
    pub tick_s: f64,
    /// ∫(i* − i) dt so far  [A·s].
    pub integral: f64,
}

impl CurrentLoop {
    /// The voltage for command `command_a` with the coil at `current_a`; advances the
    /// integral over the tick.
    pub fn step(&mut self, command_a: f64, current_a: f64) -> f64 {
        let e = command_a - current_a;
        let u = self.resistance_ohm * command_a
            + self.kp_v_per_a * e
            + self.ki_v_per_a_s * self.integral;
        self.integral += self.tick_s * e;
        u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chopper(bridge: Bridge) -> Chopper {
        Chopper {
            supply_v: Some(600.0),
            current_limit_a: Some(40.0),
            bridge,
            resistance_ohm: 2.5,
        }
    }

    #[test]
    fn the_current_loop_holds_a_current_with_r_i_and_corrects_errors() {
        let mut l = CurrentLoop {
            kp_v_per_a: 100.0,
            ki_v_per_a_s: 1000.0,
            resistance_ohm: 2.0,
            tick_s: 1e-3,
            integral: 0.0,
        };
        assert_eq!(l.step(10.0, 10.0), 20.0);
        assert_eq!(l.integral, 0.0);
        // 1 A short: R i* + K_p·1, then the integral adds K_i·h·1 a tick.
        assert_eq!(l.step(10.0, 9.0), 120.0);
        assert_eq!(l.step(10.0, 9.0), 121.0);
    }

    #[test]
    fn within_its_limits_the_chopper_applies_the_command() {
        let c = chopper(Bridge::Full);
        assert_eq!(c.apply(123.5, 20.0).voltage_v, 123.5);
        assert_eq!(c.apply(-599.0, 20.0).voltage_v, -599.0);
        let ideal = Chopper {
            supply_v: None,
            current_limit_a: None,
            ..c
        };
        assert_eq!(
            ideal.apply(1e6, 1e4),
            Applied {
                voltage_v: 1e6,
                ..Applied::default()
            }
        );
    }

    #[test]
    fn the_supply_saturates_both_ways() {
        let c = chopper(Bridge::Full);
        let a = c.apply(900.0, 20.0);
        assert_eq!((a.voltage_v, a.saturated), (600.0, true));
        let a = c.apply(-900.0, 20.0);
        assert_eq!((a.voltage_v, a.saturated), (-600.0, true));
    }

    #[test]
    fn at_the_current_limit_it_only_holds_the_current() {
        let c = chopper(Bridge::Full);
        let a = c.apply(500.0, 40.0);
        assert_eq!((a.voltage_v, a.current_limited), (100.0, true));
        // Lowering the current stays allowed.
        assert_eq!(c.apply(-300.0, 41.0).voltage_v, -300.0);
        let a = c.apply(-500.0, -40.0);
        assert_eq!((a.voltage_v, a.current_limited), (-100.0, true));
    }

    #[test]
    fn a_half_bridge_drives_the_current_one_way() {
        let c = chopper(Bridge::Half);
        assert_eq!(c.apply(-300.0, 5.0).voltage_v, -300.0);
        let a = c.apply(-300.0, 0.0);
        assert_eq!((a.voltage_v, a.blocked), (0.0, true));
        assert_eq!(c.apply(200.0, -1.0).voltage_v, 200.0);
        // No negative current limit on a half bridge: it cannot drive one.
        assert_eq!(c.apply(-900.0, -50.0).voltage_v, 0.0);
    }
}
