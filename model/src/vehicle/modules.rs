//! A vehicle as built: magnet modules (bogies) under a passenger cabin on a secondary
//! suspension (docs/GUIDEWAY-MODEL.md, "A vehicle as built").
//!
//! Vertical axis down, pitch nose down positive, as for the one-body vehicle. The cabin heaves
//! and pitches (z_c, θ_c at its centre of mass); module m heaves and pitches (z_m, θ_m at its
//! centre c_m; no pitch for a module of one magnet). Magnet j of module m sits at a'_j from the
//! module's centre: z_j = z_m + a'_j θ_m. Support s of module m sits at s from the module's
//! centre and at p_s = c_m + s along the cabin; its spring and damper carry
//!
//! F_s = F_s0 + k (z_c + p_s θ_c − z_m − s θ_m) + c (ż_c + p_s θ̇_c − ż_m − s θ̇_m)
//!
//! (F_s0 the cabin's static weight on it; cabin positions are measured so that every
//! support is at its static length at the static start). Then
//!
//! m_c z̈_c = m_c g − Σ_s F_s,            J_c θ̈_c = −Σ_s p_s F_s,
//! m_m z̈_m = m_m g + Σ_{s∈m} F_s − Σ_{j∈m} F_j,   J_m θ̈_m = Σ_{s∈m} s F_s − Σ_{j∈m} a'_j F_j.
//!
//! The body states are [z_c, ż_c, θ_c, θ̇_c, then per module z_m, ż_m, θ_m, θ̇_m]; the one-body
//! vehicle's are its first four.

use super::Vehicle;
use crate::body::ModuleLayout;

/// The modules of a vehicle as built and its secondary suspension.
#[derive(Debug, Clone, PartialEq)]
pub struct Modules {
    /// Where magnets and supports sit, and the static loads.
    pub layout: ModuleLayout,
    /// Mass of each module  [kg].
    pub mass_kg: f64,
    /// Pitch inertia per module  [kg·m²] (0: the module does not pitch).
    pub pitch_inertia_kg_m2: Vec<f64>,
    /// Secondary spring per support  [N/m].
    pub stiffness_n_m: f64,
    /// Secondary damper per support  [N·s/m].
    pub damping_n_s_m: f64,
}

/// States of one rigid body (heave, its rate, pitch, its rate).
const BODY: usize = 4;

impl Modules {
    /// Number of modules.
    pub fn count(&self) -> usize {
        self.layout.centres_m.len()
    }

    /// Index of module m's first state.
    #[inline]
    fn at(m: usize) -> usize {
        BODY * (1 + m)
    }

    /// Force of support `s` at the state x (compression positive: up on the cabin, down on
    /// the module)  [N].
    #[inline]
    fn support_force(&self, x: &[f64], s: usize) -> f64 {
        let (m, local, place) = self.layout.supports[s];
        let b = Self::at(m);
        let stretch = x[0] + place * x[2] - x[b] - local * x[b + 2];
        let rate = x[1] + place * x[3] - x[b + 1] - local * x[b + 3];
        self.layout.support_loads_n[s] + self.stiffness_n_m * stretch + self.damping_n_s_m * rate
    }
}

impl Modules {
    /// Module m at the body state x: heave, its rate, pitch, its rate, the stroke of largest
    /// magnitude among its supports (compression from the static length) and their total
    /// force.
    pub fn state(&self, x: &[f64], m: usize) -> [f64; 6] {
        let b = Self::at(m);
        let (mut stroke, mut force) = (0.0f64, 0.0);
        for (s, &(module, local, place)) in self.layout.supports.iter().enumerate() {
            if module != m {
                continue;
            }
            let stretch = x[0] + place * x[2] - x[b] - local * x[b + 2];
            if stretch.abs() > stroke.abs() {
                stroke = stretch;
            }
            force += self.support_force(x, s);
        }
        [x[b], x[b + 1], x[b + 2], x[b + 3], stroke, force]
    }
}

impl Vehicle {
    /// Number of body states: 4 for one body (6 when it rolls), 4 more per module.
    pub fn body_states(&self) -> usize {
        BODY * (1 + self.modules.as_ref().map_or(0, Modules::count)) + 2 * usize::from(self.rolls())
    }

    /// Magnet j's position z_j and velocity ż_j at the body state x  [m, m/s].
    #[inline]
    pub fn magnet_motion(&self, x: &[f64], j: usize) -> (f64, f64) {
        match &self.modules {
            None => {
                let a = self.offsets_m[j];
                match self.lateral_m.get(j) {
                    Some(&b) => (
                        x[0] + a * x[2] + b * x[super::ROLL],
                        x[1] + a * x[3] + b * x[super::ROLL + 1],
                    ),
                    None => (x[0] + a * x[2], x[1] + a * x[3]),
                }
            }
            Some(m) => {
                let b = Modules::at(m.layout.of_magnet[j]);
                let a = m.layout.local_m[j];
                (x[b] + a * x[b + 2], x[b + 1] + a * x[b + 3])
            }
        }
    }

    /// The body states' derivatives `dx[..body_states()]` at x under the magnet forces
    /// `forces` (up on the vehicle, down on the rail)  [N].
    pub fn body_rhs(&self, x: &[f64], forces: &[f64], dx: &mut [f64]) {
        let Some(m) = &self.modules else {
            let (mut total, mut moment) = (0.0, 0.0);
            for (f, a) in forces.iter().zip(&self.offsets_m) {
                total += f;
                moment += a * f;
            }
            if self.rolls() {
                dx[super::ROLL] = x[super::ROLL + 1];
                dx[super::ROLL + 1] = self.roll_acc(forces, 0.0);
            }
            dx[0] = x[1];
            dx[1] = self.gravity_m_s2 - total / self.mass_kg;
            if self.pitch_inertia_kg_m2 > 0.0 {
                dx[2] = x[3];
                dx[3] = -moment / self.pitch_inertia_kg_m2;
            } else {
                dx[2] = 0.0;
                dx[3] = 0.0;
            }
            return;
        };
        dx[..self.body_states()].fill(0.0);
        let (mut total, mut moment) = (0.0, 0.0);
        for s in 0..m.layout.supports.len() {
            let (module, local, place) = m.layout.supports[s];
            let f = m.support_force(x, s);
            total += f;
            moment += place * f;
            let b = Modules::at(module);
            dx[b + 1] += f / m.mass_kg;
            if m.pitch_inertia_kg_m2[module] > 0.0 {
                dx[b + 3] += local * f / m.pitch_inertia_kg_m2[module];
            }
        }
        dx[0] = x[1];
        dx[1] = self.gravity_m_s2 - total / self.mass_kg;
        if self.pitch_inertia_kg_m2 > 0.0 {
            dx[2] = x[3];
            dx[3] = -moment / self.pitch_inertia_kg_m2;
        }
        for (j, f) in forces.iter().enumerate() {
            let module = m.layout.of_magnet[j];
            let b = Modules::at(module);
            dx[b + 1] -= f / m.mass_kg;
            if m.pitch_inertia_kg_m2[module] > 0.0 {
                dx[b + 3] -= m.layout.local_m[j] * f / m.pitch_inertia_kg_m2[module];
            }
        }
        for module in 0..m.count() {
            let b = Modules::at(module);
            dx[b] = x[b + 1];
            dx[b + 1] += self.gravity_m_s2;
            if m.pitch_inertia_kg_m2[module] > 0.0 {
                dx[b + 2] = x[b + 3];
            }
        }
    }

    /// The cabin's (or the one body's) heave and pitch accelerations at the body state x
    /// under the magnet forces `forces`.
    pub fn cabin_acc(&self, x: &[f64], forces: &[f64]) -> (f64, f64) {
        let mut dx = [0.0; BODY * (1 + crate::scenario::MAX_MAGNETS)];
        self.body_rhs(x, forces, &mut dx);
        (dx[1], dx[3])
    }

    /// The body state (at rest) that best puts magnet j at `target[j]`: each module fitted to
    /// its magnets, the cabin to its supports (least squares in heave and pitch).
    pub fn fit_body(&self, target: &[f64]) -> Vec<f64> {
        let mut x = vec![0.0; self.body_states()];
        let Some(m) = &self.modules else {
            let (z, th, phi) = super::fit_heave_pitch_roll(
                &self.offsets_m,
                &self.lateral_m,
                target,
                self.pitch_inertia_kg_m2 > 0.0,
            );
            x[0] = z;
            x[2] = th;
            if self.rolls() {
                x[super::ROLL] = phi;
            }
            return x;
        };
        for module in 0..m.count() {
            let js: Vec<usize> = (0..self.magnets())
                .filter(|&j| m.layout.of_magnet[j] == module)
                .collect();
            let a: Vec<f64> = js.iter().map(|&j| m.layout.local_m[j]).collect();
            let t: Vec<f64> = js.iter().map(|&j| target[j]).collect();
            let (z, th) = super::fit_heave_pitch(&a, &t, m.pitch_inertia_kg_m2[module] > 0.0);
            let b = Modules::at(module);
            x[b] = z;
            x[b + 2] = th;
        }
        let places: Vec<f64> = m.layout.supports.iter().map(|s| s.2).collect();
        let points: Vec<f64> = m
            .layout
            .supports
            .iter()
            .map(|&(module, local, _)| {
                let b = Modules::at(module);
                x[b] + local * x[b + 2]
            })
            .collect();
        let (z, th) = super::fit_heave_pitch(&places, &points, self.pitch_inertia_kg_m2 > 0.0);
        x[0] = z;
        x[2] = th;
        x
    }

    /// Body states that do not move (a pitch without inertia): left out of the linear
    /// analysis.
    pub fn pinned(&self) -> Vec<usize> {
        let mut v = Vec::new();
        if self.pitch_inertia_kg_m2 <= 0.0 {
            v.extend([2, 3]);
        }
        if let Some(m) = &self.modules {
            for (module, &j) in m.pitch_inertia_kg_m2.iter().enumerate() {
                if j <= 0.0 {
                    let b = Modules::at(module);
                    v.extend([b + 2, b + 3]);
                }
            }
        }
        v
    }

    /// Names of the body states.
    pub fn body_state_names(&self) -> Vec<String> {
        let mut v: Vec<String> = ["z", "zdot", "theta", "thetadot"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        if self.rolls() {
            v.extend(["phi".to_string(), "phidot".to_string()]);
        }
        if let Some(m) = &self.modules {
            for module in 1..=m.count() {
                for s in ["z", "zdot", "theta", "thetadot"] {
                    v.push(format!("{s}_m{module}"));
                }
            }
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{ModulesSection, VehicleSection};

    fn built(centres: &[f64], magnets: &[f64], supports: &[f64]) -> Vehicle {
        let v = VehicleSection {
            mass_kg: 20_000.0,
            magnets_m: magnets.to_vec(),
            modules: Some(ModulesSection {
                centres_m: centres.to_vec(),
                supports_m: supports.to_vec(),
                ..ModulesSection::default()
            }),
            ..VehicleSection::default()
        };
        Vehicle::new(&v, 9.81, 30.0)
    }

    /// At the static start with every magnet carrying its static share, nothing accelerates:
    /// the layout's loads balance every body, whatever the supports and magnets.
    #[test]
    fn the_static_loads_balance_every_body() {
        for (c, a, s) in [
            (vec![-5.0, 5.0], vec![-6.0, -4.0, 4.0, 6.0], vec![0.0]),
            (
                vec![-6.0, 1.0, 7.0],
                vec![-7.0, -5.0, 0.5, 1.5, 6.0, 9.0],
                vec![-0.4, 0.6],
            ),
            (vec![-3.0, 4.0], vec![-3.0, 4.0], vec![0.0]),
        ] {
            let v = built(&c, &a, &s);
            let target: Vec<f64> = a.iter().map(|x| 0.01 + 1e-4 * x).collect();
            let x = v.fit_body(&target);
            let mut dx = vec![1.0; v.body_states()];
            v.body_rhs(&x, &v.loads_n, &mut dx);
            for (i, d) in dx.iter().enumerate() {
                let scale = if i % 2 == 1 { 1e-9 } else { 1e-15 };
                assert!(d.abs() < scale, "{c:?} {a:?} {s:?}: dx[{i}] = {d}");
            }
            // Every magnet sits on its target (two magnets a module fit exactly).
            for (j, t) in target.iter().enumerate() {
                let (z, _) = v.magnet_motion(&x, j);
                assert!((z - t).abs() < 1e-12, "{j}: {z} vs {t}");
            }
            let total: f64 = v.loads_n.iter().sum();
            let m = v.modules.as_ref().unwrap();
            let weight = 9.81 * (v.mass_kg + m.mass_kg * c.len() as f64);
            assert!((total - weight).abs() < 1e-6 * weight);
        }
    }

    /// The one-body vehicle's derivatives from `body_rhs` are the force balance written out.
    #[test]
    fn one_body_is_the_rigid_vehicle() {
        let v = Vehicle::new(&VehicleSection::default(), 9.81, 30.0);
        assert_eq!(v.body_states(), 4);
        let x = [0.01, 0.2, 1e-3, -0.05];
        let f = [4e4, 3.5e4, 3.9e4, 4.2e4];
        let mut dx = [0.0; 4];
        v.body_rhs(&x, &f, &mut dx);
        let total: f64 = f.iter().sum();
        let moment: f64 = f.iter().zip(&v.offsets_m).map(|(f, a)| f * a).sum();
        assert_eq!(dx[0], 0.2);
        assert!((dx[1] - (9.81 - total / v.mass_kg)).abs() < 1e-12);
        assert!((dx[3] + moment / v.pitch_inertia_kg_m2).abs() < 1e-12);
    }

    /// One module of mass `m1` at the cabin's centre, on one support of spring `k2` and
    /// damper `c2`.
    fn one_module(m1: f64, k2: f64, c2: f64) -> ModulesSection {
        ModulesSection {
            centres_m: vec![0.0],
            mass_kg: m1,
            supports_m: vec![0.0],
            stiffness_n_m: k2,
            damping_n_s_m: c2,
            pitch_inertia_kg_m2: None,
        }
    }

    /// The two-mass transmissibility: a cabin (m₂) on a secondary spring and damper (k₂, c₂)
    /// on a module (m₁) that rides the rail on a primary one (k₁, c₁, the sprung-mass
    /// station). Driven by a rail r = A sin ωt, the cabin's steady amplitude is |Z₂/R| A with
    /// Z₂/R = (k₁ + iωc₁)(k₂ + iωc₂) / D,
    /// D = (k₁ + k₂ − m₁ω² + iω(c₁ + c₂))(k₂ − m₂ω² + iωc₂) − (k₂ + iωc₂)²
    /// (the 2×2 frequency response solved by hand), below, between and above both resonances.
    #[test]
    fn the_cabin_follows_the_two_mass_transmissibility() {
        use crate::scenario::{InitialSection, VehicleKind};
        use nalgebra::Complex;
        let (m2, m1, k1, c1, k2, c2) = (18_000.0, 3_000.0, 2.5e6, 3.0e4, 3.0e5, 2.5e4);
        let v = VehicleSection {
            kind: VehicleKind::SprungMass,
            mass_kg: m2,
            magnets_m: vec![0.0],
            suspension_stiffness_n_m: k1,
            suspension_damping_n_s_m: c1,
            modules: Some(one_module(m1, k2, c2)),
            ..VehicleSection::default()
        };
        let veh = Vehicle::new(&v, 9.81, 30.0);
        assert_eq!(veh.body_states(), 8);
        assert_eq!(veh.pinned(), vec![2, 3, 6, 7]);
        let magnet = crate::Scenario::from_toml_str("", "t", &[])
            .unwrap()
            .params();
        let amp = 1e-3;
        for f_hz in [0.3, 0.65, 1.5, 4.0, 8.0] {
            let w = 2.0 * std::f64::consts::PI * f_hz;
            let mut step = super::super::VehicleStep::new(
                veh.clone(),
                &magnet,
                &InitialSection::default(),
                false,
                1,
                &[0.0],
            );
            let h = 2e-4;
            let periods = (40.0 * f_hz).ceil();
            let settle = 30.0;
            let total = settle + periods / f_hz;
            let n = (total / h).round() as u64;
            let start = ((settle / h).round()) as u64;
            let (mut s, mut c, mut count) = (0.0, 0.0, 0.0);
            let z0 = step.state[0];
            for k in 0..n {
                let t = k as f64 * h;
                if k >= start {
                    let z = step.state[0] - z0;
                    s += z * (w * t).sin();
                    c += z * (w * t).cos();
                    count += 1.0;
                }
                // The rail held over the tick at its mid-point value (the sampled hold's
                // half-tick lag taken out of the comparison).
                let tm = t + 0.5 * h;
                let rail = [super::super::RailSample {
                    position_m: amp * (w * tm).sin(),
                    rate_m_s: amp * w * (w * tm).cos(),
                }];
                step.advance(&[], &rail, h);
            }
            let got = 2.0 * (s * s + c * c).sqrt() / count / amp;
            let i = Complex::new(0.0, w);
            let d = (k1 + k2 - m1 * w * w + i * (c1 + c2)) * (k2 - m2 * w * w + i * c2)
                - (k2 + i * c2) * (k2 + i * c2);
            let want = ((k1 + i * c1) * (k2 + i * c2) / d).norm();
            assert!(
                (got - want).abs() < 5e-3 * want,
                "{f_hz} Hz: simulated {got:.5}, closed form {want:.5}"
            );
        }
    }

    /// A levitated cabin on one module with one magnet over a rigid rail: the standing loop's
    /// eigenvalues are those of the five-state Jacobian written out by hand (magnet force
    /// K i²/δ², coil di/dt = δ/(2K)(u − R i) − i δ̇/δ, PD on the gap), for a parameter set none
    /// of the bundled scenarios has.
    #[test]
    fn a_levitated_cabin_on_a_module_has_the_hand_written_spectrum() {
        use crate::control::Pid;
        use nalgebra::DMatrix;
        let (m2, m1, k2, c2) = (9_000.0, 2_500.0, 1.5e5, 1.2e4);
        let s = crate::Scenario::from_toml_str(
            "",
            "t",
            &[
                "model.kind=guideway".into(),
                "magnet.turns=650".into(),
                "magnet.resistance_ohm=4.2".into(),
            ],
        )
        .unwrap();
        let v = VehicleSection {
            mass_kg: m2,
            magnets_m: vec![0.0],
            entry_m: Some(-500.0),
            modules: Some(one_module(m1, k2, c2)),
            ..VehicleSection::default()
        };
        let veh = Vehicle::new(&v, s.sim.gravity_m_s2, 30.0);
        let magnet = s.params();
        let (kp, kd) = (2.2e4, 3.1e4);
        // PD alone, with skyhook damping, with skyhook and acceleration feedback.
        for (kv, ka) in [(0.0, 0.0), (9.0e3, 0.0), (4.0e3, 25.0)] {
            let pid = Pid {
                kp,
                kd,
                ..crate::control::Pid::from_scenario(&s)
            };
            let lp = super::super::StandingLoop::new(
                veh.clone(),
                super::super::TrackModes::new(&s.guideway),
                &magnet,
                pid,
                false,
                &crate::irregularity::Profile::sine(0.0, 20.0),
            )
            .with_inertial(crate::control::Inertial { kv, ka });
            let got = lp.eigenvalues().unwrap();
            // By hand, states [z_c, ż_c, z_m, ż_m, i], δ = z_m.
            let g = s.sim.gravity_m_s2;
            let kk = magnet.magnet_constant();
            let d0 = magnet.target_gap_m;
            let w = (m1 + m2) * g;
            let i0 = d0 * (w / kk).sqrt();
            let (fd, fi) = (-2.0 * w / d0, 2.0 * w / i0);
            let r = magnet.resistance_ohm;
            let mut a = DMatrix::<f64>::zeros(5, 5);
            a[(0, 1)] = 1.0;
            a[(1, 0)] = -k2 / m2;
            a[(1, 1)] = -c2 / m2;
            a[(1, 2)] = k2 / m2;
            a[(1, 3)] = c2 / m2;
            a[(2, 3)] = 1.0;
            a[(3, 0)] = k2 / m1;
            a[(3, 1)] = c2 / m1;
            a[(3, 2)] = -k2 / m1 - fd / m1;
            a[(3, 3)] = -c2 / m1;
            a[(3, 4)] = -fi / m1;
            // di/dt = δ/(2K)(u0 + kp(δ−δ0) + kd δ̇ − R i) − i δ̇/δ, at u0 = R i0.
            a[(4, 2)] = d0 / (2.0 * kk) * kp;
            a[(4, 3)] = d0 / (2.0 * kk) * kd - i0 / d0;
            a[(4, 4)] = -d0 / (2.0 * kk) * r;
            // u += K_v ż_m + K_a z̈_m, z̈_m being row 3.
            a[(4, 3)] += d0 / (2.0 * kk) * kv;
            for col in 0..5 {
                a[(4, col)] += d0 / (2.0 * kk) * ka * a[(3, col)];
            }
            let want = crate::linalg::eigenvalues(&a);
            assert_eq!(got.len(), 5, "{got:?}");
            for e in &want {
                let near = got
                    .iter()
                    .map(|x| (x - e).norm() / e.norm().max(1.0))
                    .fold(f64::INFINITY, f64::min);
                assert!(near < 1e-5, "K_v {kv}, K_a {ka}: {e} not among {got:?}");
            }
        }
    }
}
