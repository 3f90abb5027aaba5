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
    /// State feedback from an observer in place of the PD/PID laws (its states last).
    feedback: Option<StateFeedback>,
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
            feedback: None,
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

    /// The same loop with the controllers replaced by the state feedback `f` and its
    /// observer (continuous, its states after the others').
    pub fn with_state_feedback(mut self, f: StateFeedback) -> Self {
        self.feedback = Some(f);
        self
    }

    /// The same loop on a rigid, straight rail: no beam under any magnet, no irregularity
    /// (the state feedback's design model with `track = "rigid"`).
    pub fn on_rigid_rail(mut self) -> Self {
        self.at.iter_mut().for_each(|a| *a = None);
        self.beams.clear();
        self.offset.iter_mut().for_each(|o| *o = 0.0);
        self
    }

    /// The vehicle.
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    /// Each magnet's parameters (its share of the weight in its mass).
    pub fn magnets(&self) -> &[Params] {
        &self.magnets
    }

    /// Index of the first current (after the body states).
    fn currents(&self) -> usize {
        self.vehicle.body_states()
    }

    /// Number of states of the plant and its PD/PID controllers (before any observer's).
    fn plant_dim(&self) -> usize {
        let n = self.vehicle.magnets();
        self.currents()
            + n * (1 + usize::from(self.integral))
            + 2 * self.beams.len() * self.modes.modes()
    }

    /// Number of states.
    pub fn dim(&self) -> usize {
        self.plant_dim() + self.feedback.as_ref().map_or(0, StateFeedback::dim)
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
        if let Some(f) = &self.feedback {
            v.extend(f.names.iter().map(|n| format!("obs_{n}")));
        }
        v
    }

    fn mode_index(&self, slot: usize, m: usize) -> usize {
        let n = self.vehicle.magnets();
        self.currents() + n * (1 + usize::from(self.integral)) + 2 * (slot * self.modes.modes() + m)
    }

    /// ẋ = f(x).
    pub fn rhs(&self, x: &[f64], dx: &mut [f64]) {
        self.rhs_with(x, None, dx, None, 0.0);
    }

    /// ẋ = f(x) with an external roll moment on the body (a rolling body; the guidance forces'
    /// h_g ΣF_y)  [N·m].
    pub fn rhs_with_roll_moment(&self, x: &[f64], moment_n_m: f64, dx: &mut [f64]) {
        self.rhs_with(x, None, dx, None, moment_n_m);
    }

    /// The body states that do not move (a pitch without inertia), left out of the linear
    /// analysis.
    pub fn pinned(&self) -> Vec<usize> {
        self.vehicle.pinned()
    }

    /// ẋ with the coil voltages `held` instead of the controllers' (the open loop), the
    /// controllers' written to `laws` when asked.
    fn rhs_with(
        &self,
        x: &[f64],
        held: Option<&[f64]>,
        dx: &mut [f64],
        mut laws: Option<&mut [f64]>,
        roll_moment_n_m: f64,
    ) {
        let v = &self.vehicle;
        let n = v.magnets();
        let nm = self.modes.modes();
        dx.fill(0.0);
        let c = self.currents();
        let gaps = self.gaps(x);
        let forces: Vec<f64> = (0..n)
            .map(|j| self.magnets[j].force_n(gaps[j].0, x[c + j], self.force_switch))
            .collect();
        // The body first: the magnets' accelerations z̈_j feed the inertial law.
        v.body_rhs(x, &forces, dx);
        if roll_moment_n_m != 0.0 && v.rolls() {
            dx[super::ROLL + 1] += roll_moment_n_m / v.roll_inertia_kg_m2;
        }
        // State feedback: every command from the observer's estimate, which it then advances.
        let commands = self.feedback.as_ref().map(|f| {
            let base = self.plant_dim();
            let xh = &x[base..base + f.dim()];
            let y: Vec<f64> = (0..n)
                .flat_map(|j| [gaps[j].0, gaps[j].1, x[c + j]])
                .collect();
            let u = f.command(xh);
            f.observer_rhs(xh, &u, &y, &mut dx[base..base + f.dim()]);
            u
        });
        for j in 0..n {
            let (gap, gap_rate) = gaps[j];
            let i = x[c + j];
            let u = if let Some(u) = &commands {
                if let Some(l) = laws.as_deref_mut() {
                    l[j] = u[j];
                }
                held.map_or(u[j], |h| h[j])
            } else {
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
                if let Some(l) = laws.as_deref_mut() {
                    l[j] = out.voltage_v;
                }
                if self.integral {
                    dx[c + n + j] = self.pids[j].integrand(e, &out);
                }
                held.map_or(out.voltage_v, |h| h[j])
            };
            dx[c + j] = crate::model::coil_di_dt(&self.magnets[j], gap, gap_rate, i, u);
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

    /// Each magnet's gap and gap rate at x.
    fn gaps(&self, x: &[f64]) -> Vec<(f64, f64)> {
        (0..self.vehicle.magnets())
            .map(|j| {
                let (mut r, mut rd) = (self.offset[j], 0.0);
                if let Some((slot, phi)) = &self.at[j] {
                    for (m, p) in phi.iter().enumerate() {
                        let k = self.mode_index(*slot, m);
                        r += p * x[k];
                        rd += p * x[k + 1];
                    }
                }
                let (zj, zdj) = self.vehicle.magnet_motion(x, j);
                (zj - r, zdj - rd)
            })
            .collect()
    }

    /// What each magnet's sensor reads at x: gap, gap rate and coil current, magnet by
    /// magnet (the observer's measurements).
    pub fn measurements(&self, x: &[f64]) -> Vec<f64> {
        let c = self.currents();
        self.gaps(x)
            .iter()
            .enumerate()
            .flat_map(|(j, &(g, gd))| [g, gd, x[c + j]])
            .collect()
    }

    /// Typical size of each state (finite-difference steps, Newton's convergence test).
    pub fn scales(&self) -> Vec<f64> {
        let n = self.vehicle.magnets();
        let d0 = self.target_gap_m;
        let w_ref = (2.0 * self.vehicle.gravity_m_s2 / d0).sqrt();
        let bodies = 1 + self.vehicle.modules.as_ref().map_or(0, Modules::count);
        let mut s: Vec<f64> = (0..bodies)
            .flat_map(|_| [d0, d0 * w_ref, d0 / 10.0, d0 * w_ref / 10.0])
            .collect();
        if self.vehicle.rolls() {
            // The roll right after the one body's heave and pitch.
            s.splice(super::ROLL..super::ROLL, [d0 / 10.0, d0 * w_ref / 10.0]);
        }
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
        if let Some(f) = &self.feedback {
            s.extend(&f.scales);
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

    /// The loop linearised at its fixed point, the coil voltages as its inputs (held at their
    /// equilibrium values: the open loop A₀), over its free states (the pinned pitch left out).
    pub fn linearise(&self) -> Result<Linearisation, String> {
        use nalgebra::DMatrix;
        let x0 = self.equilibrium()?;
        let d = self.dim();
        let n = self.vehicle.magnets();
        let pinned = self.vehicle.pinned();
        let free: Vec<usize> = (0..d).filter(|i| !pinned.contains(i)).collect();
        let mut u0 = vec![0.0; n];
        let mut f = vec![0.0; d];
        self.rhs_with(&x0, None, &mut f, Some(&mut u0), 0.0);
        let scales = self.scales();
        let (mut fp, mut fm) = (vec![0.0; d], vec![0.0; d]);
        let (mut lp, mut lm) = (vec![0.0; n], vec![0.0; n]);
        let m = free.len();
        let y0 = self.measurements(&x0);
        let mut a0 = DMatrix::<f64>::zeros(m, m);
        let mut kx = DMatrix::<f64>::zeros(n, m);
        let mut c = DMatrix::<f64>::zeros(y0.len(), m);
        let mut xp = x0.clone();
        for (cc, &col) in free.iter().enumerate() {
            let h = 1e-6 * scales[col];
            xp[col] = x0[col] + h;
            self.rhs_with(&xp, Some(&u0), &mut fp, Some(&mut lp), 0.0);
            let yp = self.measurements(&xp);
            xp[col] = x0[col] - h;
            self.rhs_with(&xp, Some(&u0), &mut fm, Some(&mut lm), 0.0);
            let ym = self.measurements(&xp);
            xp[col] = x0[col];
            for (r, &row) in free.iter().enumerate() {
                a0[(r, cc)] = (fp[row] - fm[row]) / (2.0 * h);
            }
            for j in 0..n {
                kx[(j, cc)] = (lp[j] - lm[j]) / (2.0 * h);
            }
            for r in 0..y0.len() {
                c[(r, cc)] = (yp[r] - ym[r]) / (2.0 * h);
            }
        }
        let mut b = DMatrix::<f64>::zeros(m, n);
        let mut up = u0.clone();
        for j in 0..n {
            let h = 1e-6 * u0[j].abs().max(1.0);
            up[j] = u0[j] + h;
            self.rhs_with(&x0, Some(&up), &mut fp, None, 0.0);
            up[j] = u0[j] - h;
            self.rhs_with(&x0, Some(&up), &mut fm, None, 0.0);
            up[j] = u0[j];
            for (r, &row) in free.iter().enumerate() {
                b[(r, j)] = (fp[row] - fm[row]) / (2.0 * h);
            }
        }
        let names = self.state_names();
        Ok(Linearisation {
            names: free.iter().map(|&i| names[i].clone()).collect(),
            scales: free.iter().map(|&i| scales[i]).collect(),
            free,
            x0,
            u0,
            a: a0,
            b,
            kx,
            c,
            y0,
        })
    }

    /// The delay margin: the smallest dead time τ on every controller's output (the
    /// co-simulation's actuator links, all alike) at which the loop, stable without it, has a
    /// root on the imaginary axis; `None` if no crossing is found between 10⁻² and 10⁵ rad/s.
    ///
    /// Linearised at the fixed point as ẋ = A₀ x + B u(t − τ), u = K x (A₀ with the voltages
    /// held, B = ∂ẋ/∂u, K the laws' Jacobian — K_a's z̈ included), a root s = jω needs an
    /// eigenvalue λ of G(jω) = K (jωI − A₀)⁻¹ B with λ = e^{jωτ}: |λ| = 1 and τ = arg λ / ω.
    /// The crossings of each modulus |λ|₍ₖ₎ (k-th largest) through 1 on a log grid of ω,
    /// refined by bisection, give every candidate; the margin is the least.
    pub fn delay_margin(&self) -> Result<Option<DelayCrossing>, String> {
        use nalgebra::Complex;
        let lin = self.linearise()?;
        let (a0, b, kx) = (&lin.a, &lin.b, &lin.kx);
        let (m, n) = (lin.free.len(), self.vehicle.magnets());
        let a0c = a0.map(|v| Complex::new(v, 0.0));
        let bc = b.map(|v| Complex::new(v, 0.0));
        let kc = kx.map(|v| Complex::new(v, 0.0));
        // Eigenvalues of G(jω), largest modulus first.
        let g_eigs = |w: f64| -> Option<Vec<Complex<f64>>> {
            let mut mat = -a0c.clone();
            for i in 0..m {
                mat[(i, i)] += Complex::new(0.0, w);
            }
            let sol = mat.lu().solve(&bc)?;
            let g = &kc * sol;
            let mut e: Vec<Complex<f64>> = g.schur().eigenvalues()?.iter().copied().collect();
            e.sort_by(|p, q| q.norm().total_cmp(&p.norm()));
            Some(e)
        };
        let grid: Vec<f64> = (0..=3000)
            .map(|i| 10f64.powf(-2.0 + 7.0 * f64::from(i) / 3000.0))
            .collect();
        let eigs: Vec<Option<Vec<Complex<f64>>>> = grid.iter().map(|&w| g_eigs(w)).collect();
        let mut best: Option<DelayCrossing> = None;
        for k in 0..n {
            for i in 0..grid.len() - 1 {
                let (Some(a), Some(bb)) = (&eigs[i], &eigs[i + 1]) else {
                    continue;
                };
                let (fa, fb) = (a[k].norm() - 1.0, bb[k].norm() - 1.0);
                if fa.signum() == fb.signum() {
                    continue;
                }
                let (mut lo, mut hi, mut flo) = (grid[i], grid[i + 1], fa);
                for _ in 0..60 {
                    let mid = (lo * hi).sqrt();
                    let Some(e) = g_eigs(mid) else { break };
                    let fmid = e[k].norm() - 1.0;
                    if fmid.signum() == flo.signum() {
                        lo = mid;
                        flo = fmid;
                    } else {
                        hi = mid;
                    }
                }
                let w = (lo * hi).sqrt();
                let Some(e) = g_eigs(w) else { continue };
                let mut arg = e[k].arg();
                if arg < 0.0 {
                    arg += 2.0 * std::f64::consts::PI;
                }
                let tau = arg / w;
                if best.is_none_or(|b| tau < b.delay_s) {
                    best = Some(DelayCrossing {
                        delay_s: tau,
                        crossover_rad_s: w,
                    });
                }
            }
        }
        Ok(best)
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

/// Where a dead time on the controllers' outputs first puts a root on the imaginary axis.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DelayCrossing {
    /// The delay margin τ  [s].
    pub delay_s: f64,
    /// The crossing's frequency ω  [rad/s].
    pub crossover_rad_s: f64,
}

/// A loop linearised at its fixed point x₀ with the coil voltages u as inputs:
/// ẋ ≈ A (x − x₀) + B (u − u₀), the controllers' laws u ≈ u₀ + K_x (x − x₀), the sensors'
/// readings y ≈ y₀ + C (x − x₀) (gap, gap rate, current per magnet), over the free states.
#[derive(Debug, Clone)]
pub struct Linearisation {
    /// The free states' names.
    pub names: Vec<String>,
    /// The free states' indices in the loop's state.
    pub free: Vec<usize>,
    /// The fixed point (every state).
    pub x0: Vec<f64>,
    /// The coil voltages there  [V].
    pub u0: Vec<f64>,
    /// A₀ = ∂ẋ/∂x with the voltages held.
    pub a: nalgebra::DMatrix<f64>,
    /// B = ∂ẋ/∂u.
    pub b: nalgebra::DMatrix<f64>,
    /// K_x = ∂u/∂x of the loop's own controllers.
    pub kx: nalgebra::DMatrix<f64>,
    /// C = ∂y/∂x.
    pub c: nalgebra::DMatrix<f64>,
    /// The sensors' readings at the fixed point.
    pub y0: Vec<f64>,
    /// Typical size of each free state.
    pub scales: Vec<f64>,
}
