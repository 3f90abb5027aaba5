//! The standing vehicle's closed loop over the flexible guideway as one linear system: its
//! states, Jacobian and spectrum (`emslev analyze standing`).

use super::*;
use crate::control::Pid;

/// The standing vehicle's closed loop over the flexible guideway as one continuous-time
/// system, for linear analysis: body (z, ż, θ, θ̇), every magnet's current, every
/// controller's integral (when K_i ≠ 0), and the modes of every beam a magnet stands on.
/// Each controller is the continuous PD/PID of MODEL.md on its own gap (no delay, no hold).
#[derive(Debug, Clone)]
pub struct StandingLoop {
    vehicle: Vehicle,
    magnets: Vec<Params>,
    pids: Vec<crate::control::Pid>,
    force_switch: bool,
    target_gap_m: f64,
    modes: TrackModes,
    /// Per magnet: its beam's slot among `beams` and φ_n at its place (none off the track).
    at: Vec<Option<(usize, Vec<f64>)>>,
    /// The beams under the magnets.
    beams: Vec<usize>,
    /// Irregularity under each magnet (it stands still: a constant offset).
    offset: Vec<f64>,
    integral: bool,
    inertial: crate::control::Inertial,
}

/// Names of the standing loop's states, in order.
pub fn standing_state_names(n: usize, integral: bool, beams: usize, modes: usize) -> Vec<String> {
    let mut v: Vec<String> = ["z", "zdot", "theta", "thetadot"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    v.extend((1..=n).map(|j| format!("i{j}")));
    if integral {
        v.extend((1..=n).map(|j| format!("int_e{j}")));
    }
    for b in 0..beams {
        for m in 1..=modes {
            v.push(format!("q{}_{m}", b + 1));
            v.push(format!("qdot{}_{m}", b + 1));
        }
    }
    v
}

impl StandingLoop {
    /// The loop of vehicle `vehicle` standing at its `entry_m` place (its speed set to 0; build
    /// it standing, since its default entry place depends on the speed) over
    /// `modes`, each magnet like `magnet` with its share of the weight under the law `pid`
    /// (its u₀ made each magnet's equilibrium voltage), over the irregularity `profile`.
    pub fn new(
        mut vehicle: Vehicle,
        modes: TrackModes,
        magnet: &Params,
        pid: Pid,
        force_switch: bool,
        profile: &Profile,
    ) -> Self {
        vehicle.speed_m_s = 0.0;
        let n = vehicle.magnets();
        let magnets: Vec<Params> = (0..n).map(|j| vehicle.magnet_params(magnet, j)).collect();
        let pids = magnets
            .iter()
            .map(|p| Pid {
                u0: p.eq_voltage_v(),
                ..pid
            })
            .collect();
        let mut beams: Vec<usize> = Vec::new();
        let mut at = Vec::new();
        let (mut phi, mut dphi) = (vec![0.0; modes.modes()], vec![0.0; modes.modes()]);
        for j in 0..n {
            at.push(modes.locate(vehicle.x(j, 0.0)).map(|(b, xi)| {
                modes.eval(xi, &mut phi, &mut dphi);
                let slot = beams.iter().position(|&x| x == b).unwrap_or_else(|| {
                    beams.push(b);
                    beams.len() - 1
                });
                (slot, phi.clone())
            }));
        }
        Self {
            offset: (0..n).map(|j| profile.at(vehicle.x(j, 0.0))).collect(),
            integral: pid.ki != 0.0,
            inertial: crate::control::Inertial::default(),
            vehicle,
            magnets,
            pids,
            force_switch,
            target_gap_m: magnet.target_gap_m,
            modes,
            at,
            beams,
        }
    }

    /// The same loop with every controller's inertial feedback (K_v ż_j + K_a z̈_j, the
    /// magnet's absolute motion, exact here: z̈_j from the body's equations).
    pub fn with_inertial(mut self, inertial: crate::control::Inertial) -> Self {
        self.inertial = inertial;
        self
    }

    /// Index of the first current (after the body states).
    fn currents(&self) -> usize {
        self.vehicle.body_states()
    }

    /// Number of states.
    pub fn dim(&self) -> usize {
        let n = self.vehicle.magnets();
        self.currents()
            + n * (1 + usize::from(self.integral))
            + 2 * self.beams.len() * self.modes.modes()
    }

    /// Names of the states.
    pub fn state_names(&self) -> Vec<String> {
        let mut v = self.vehicle.body_state_names();
        v.extend(
            standing_state_names(
                self.vehicle.magnets(),
                self.integral,
                self.beams.len(),
                self.modes.modes(),
            )
            .into_iter()
            .skip(4),
        );
        v
    }

    fn mode_index(&self, slot: usize, m: usize) -> usize {
        let n = self.vehicle.magnets();
        self.currents() + n * (1 + usize::from(self.integral)) + 2 * (slot * self.modes.modes() + m)
    }

    /// ẋ = f(x).
    pub fn rhs(&self, x: &[f64], dx: &mut [f64]) {
        let v = &self.vehicle;
        let n = v.magnets();
        let nm = self.modes.modes();
        dx.fill(0.0);
        let c = self.currents();
        let mut forces = vec![0.0; n];
        let mut gaps = vec![(0.0, 0.0); n];
        for j in 0..n {
            let (mut r, mut rd) = (self.offset[j], 0.0);
            if let Some((slot, phi)) = &self.at[j] {
                for (m, p) in phi.iter().enumerate() {
                    let k = self.mode_index(*slot, m);
                    r += p * x[k];
                    rd += p * x[k + 1];
                }
            }
            let (zj, zdj) = v.magnet_motion(x, j);
            let gap = zj - r;
            let gap_rate = zdj - rd;
            forces[j] = self.magnets[j].force_n(gap, x[c + j], self.force_switch);
            gaps[j] = (gap, gap_rate);
        }
        // The body first: the magnets' accelerations z̈_j feed the inertial law.
        v.body_rhs(x, &forces, dx);
        for j in 0..n {
            let (gap, gap_rate) = gaps[j];
            let i = x[c + j];
            let e = gap - self.target_gap_m;
            let integ = if self.integral { x[c + n + j] } else { 0.0 };
            let extra = if self.inertial.is_none() {
                0.0
            } else {
                let (_, zdj) = v.magnet_motion(x, j);
                let (_, zddj) = v.magnet_motion(dx, j);
                self.inertial.voltage(zdj, zddj)
            };
            let out = self.pids[j].output_plus(e, gap_rate, integ, extra);
            dx[c + j] = crate::model::coil_di_dt(&self.magnets[j], gap, gap_rate, i, out.voltage_v);
            if self.integral {
                dx[c + n + j] = self.pids[j].integrand(e, &out);
            }
        }
        for slot in 0..self.beams.len() {
            for m in 0..nm {
                let k = self.mode_index(slot, m);
                let w = self.modes.omega_rad_s[m];
                let mut p = 0.0;
                for (f, at) in forces.iter().zip(&self.at) {
                    if let Some((s, phi)) = at {
                        if *s == slot {
                            p += f * phi[m];
                        }
                    }
                }
                dx[k] = x[k + 1];
                dx[k + 1] = p / self.modes.modal_mass_kg[m]
                    - 2.0 * self.modes.damping_ratio * w * x[k + 1]
                    - w * w * x[k];
            }
        }
    }

    /// Typical size of each state (finite-difference steps, Newton's convergence test).
    fn scales(&self) -> Vec<f64> {
        let n = self.vehicle.magnets();
        let d0 = self.target_gap_m;
        let w_ref = (2.0 * self.vehicle.gravity_m_s2 / d0).sqrt();
        let mut s: Vec<f64> = (0..self.currents() / 4)
            .flat_map(|_| [d0, d0 * w_ref, d0 / 10.0, d0 * w_ref / 10.0])
            .collect();
        s.extend(self.magnets.iter().map(|p| p.eq_current_a().max(1.0)));
        if self.integral {
            s.extend(std::iter::repeat_n(d0 * 0.1, n));
        }
        for _ in 0..self.beams.len() {
            for &w in &self.modes.omega_rad_s {
                s.push(d0 * 0.1);
                s.push(d0 * 0.1 * w);
            }
        }
        s
    }

    /// ∂f/∂x by central differences at x.
    pub fn jacobian(&self, x: &[f64]) -> nalgebra::DMatrix<f64> {
        let d = self.dim();
        let scales = self.scales();
        let mut j = nalgebra::DMatrix::<f64>::zeros(d, d);
        let (mut fp, mut fm) = (vec![0.0; d], vec![0.0; d]);
        let mut xp = x.to_vec();
        for c in 0..d {
            let h = 1e-6 * scales[c];
            xp[c] = x[c] + h;
            self.rhs(&xp, &mut fp);
            xp[c] = x[c] - h;
            self.rhs(&xp, &mut fm);
            xp[c] = x[c];
            for r in 0..d {
                j[(r, c)] = (fp[r] - fm[r]) / (2.0 * h);
            }
        }
        j
    }

    /// The closed loop's fixed point near the static start (Newton on f(x) = 0 with the
    /// finite-difference Jacobian; the integrals fixed at 0 when there is no integral action,
    /// the pitch at 0 without pitch).
    pub fn equilibrium(&self) -> Result<Vec<f64>, String> {
        let d = self.dim();
        let n = self.vehicle.magnets();
        let nm = self.modes.modes();
        // Start: the static deflection under the static shares, the body fitted, i₀,j.
        let mut x = vec![0.0; d];
        for slot in 0..self.beams.len() {
            for m in 0..nm {
                let mut q = 0.0;
                for j in 0..n {
                    if let Some((s, phi)) = &self.at[j] {
                        if *s == slot {
                            q += self.vehicle.loads_n[j] * phi[m];
                        }
                    }
                }
                let w = self.modes.omega_rad_s[m];
                x[self.mode_index(slot, m)] = q / (self.modes.modal_mass_kg[m] * w * w);
            }
        }
        let rails: Vec<f64> = (0..n)
            .map(|j| {
                self.offset[j]
                    + self.at[j].as_ref().map_or(0.0, |(slot, phi)| {
                        phi.iter()
                            .enumerate()
                            .map(|(m, p)| p * x[self.mode_index(*slot, m)])
                            .sum()
                    })
            })
            .collect();
        let target: Vec<f64> = rails.iter().map(|r| r + self.target_gap_m).collect();
        let body = self.vehicle.fit_body(&target);
        x[..body.len()].copy_from_slice(&body);
        let c = self.currents();
        for (j, p) in self.magnets.iter().enumerate() {
            x[c + j] = p.eq_current_a();
        }
        // Pinned states (no pitch: θ, θ̇) have a zero row and column; keep them out.
        let pinned = self.vehicle.pinned();
        let free: Vec<usize> = (0..d).filter(|i| !pinned.contains(i)).collect();
        let scales = self.scales();
        let mut f = vec![0.0; d];
        for _ in 0..50 {
            self.rhs(&x, &mut f);
            let res = free
                .iter()
                .map(|&i| (f[i] * 1e-3 / scales[i]).abs())
                .fold(0.0, f64::max);
            let jac = self.jacobian(&x);
            let a = jac.select_rows(&free).select_columns(&free);
            let b = nalgebra::DVector::from_iterator(free.len(), free.iter().map(|&i| -f[i]));
            let step = a
                .lu()
                .solve(&b)
                .ok_or("the loop's Jacobian is singular at the static start")?;
            let mut size = 0.0f64;
            for (k, &i) in free.iter().enumerate() {
                x[i] += step[k];
                size = size.max((step[k] / scales[i]).abs());
            }
            if size < 1e-13 && res < 1e-9 {
                return Ok(x);
            }
        }
        self.rhs(&x, &mut f);
        let res = free
            .iter()
            .map(|&i| (f[i] / scales[i]).abs())
            .fold(0.0, f64::max);
        if res < 1e-6 {
            Ok(x)
        } else {
            Err(format!(
                "no fixed point found near the static start (residual {res:.3e})"
            ))
        }
    }

    /// Eigenvalues of the loop linearised at its fixed point, sorted by real part (the
    /// pinned pitch states left out when there is no pitch).
    pub fn eigenvalues(&self) -> Result<Vec<nalgebra::Complex<f64>>, String> {
        let x = self.equilibrium()?;
        let jac = self.jacobian(&x);
        let pinned = self.vehicle.pinned();
        let free: Vec<usize> = (0..self.dim()).filter(|i| !pinned.contains(i)).collect();
        let a = jac.select_rows(&free).select_columns(&free);
        Ok(crate::linalg::eigenvalues(&a))
    }
}
