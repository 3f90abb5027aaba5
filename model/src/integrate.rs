//! Integrators: fixed-step classical RK4 (the nodes' stepper) and the adaptive Dormand–Prince
//! 5(4) pair with its 4th-order dense output (the reference engine).
//!
//! Both work on nalgebra `SVector`s with a right-hand side `f(t, x, dx)` (diffsol style).

use nalgebra::SVector;

/// One classical RK4 step of size `h` from (t, x).
pub fn rk4_step<const D: usize, F>(f: &F, t: f64, x: &SVector<f64, D>, h: f64) -> SVector<f64, D>
where
    F: Fn(f64, &SVector<f64, D>, &mut SVector<f64, D>),
{
    let mut k1 = SVector::<f64, D>::zeros();
    let mut k2 = k1;
    let mut k3 = k1;
    let mut k4 = k1;
    f(t, x, &mut k1);
    f(t + 0.5 * h, &(x + k1 * (0.5 * h)), &mut k2);
    f(t + 0.5 * h, &(x + k2 * (0.5 * h)), &mut k3);
    f(t + h, &(x + k3 * h), &mut k4);
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

/// Settings of the adaptive integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances<const D: usize> {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance per component.
    pub atol: SVector<f64, D>,
    /// Largest step  [s].
    pub h_max: f64,
}

/// Why the adaptive integrator stopped early.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IntegrateError {
    /// The step size fell below what floating point can resolve.
    #[error("step size underflow at t = {t} s")]
    StepUnderflow {
        /// Time reached.
        t: f64,
    },
    /// The state became NaN or infinite.
    #[error("non-finite state at t = {t} s")]
    NonFinite {
        /// Time reached.
        t: f64,
    },
}

// Dormand–Prince 5(4) coefficients (Hairer, Nørsett & Wanner, Solving ODEs I, Table 5.2).
const C2: f64 = 1.0 / 5.0;
const C3: f64 = 3.0 / 10.0;
const C4: f64 = 4.0 / 5.0;
const C5: f64 = 8.0 / 9.0;
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
const A71: f64 = 35.0 / 384.0;
const A73: f64 = 500.0 / 1113.0;
const A74: f64 = 125.0 / 192.0;
const A75: f64 = -2187.0 / 6784.0;
const A76: f64 = 11.0 / 84.0;
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;
const D1: f64 = -12715105075.0 / 11282082432.0;
const D3: f64 = 87487479700.0 / 32700410799.0;
const D4: f64 = -10690763975.0 / 1880347072.0;
const D5: f64 = 701980252875.0 / 199316789632.0;
const D6: f64 = -1453857185.0 / 822651844.0;
const D7: f64 = 69997945.0 / 29380423.0;

/// The last accepted step and its continuous extension.
#[derive(Debug, Clone, Copy)]
pub struct DenseStep<const D: usize> {
    /// Start of the step.
    pub t0: f64,
    /// Step size.
    pub h: f64,
    r: [SVector<f64, D>; 5],
}

impl<const D: usize> DenseStep<D> {
    /// x(t) for t in [t0, t0 + h], 4th-order accurate.
    pub fn eval(&self, t: f64) -> SVector<f64, D> {
        let th = (t - self.t0) / self.h;
        let th1 = 1.0 - th;
        let [r1, r2, r3, r4, r5] = &self.r;
        r1 + (r2 + (r3 + (r4 + r5 * th1) * th) * th1) * th
    }

    /// End of the step.
    pub fn t1(&self) -> f64 {
        self.t0 + self.h
    }
}

/// Adaptive Dormand–Prince 5(4) stepper with dense output.
#[derive(Debug, Clone)]
pub struct Dopri5<const D: usize, F> {
    f: F,
    tol: Tolerances<D>,
    /// Current time.
    pub t: f64,
    /// Current state.
    pub x: SVector<f64, D>,
    k1: SVector<f64, D>,
    h: f64,
    /// Accepted steps so far.
    pub accepted: u64,
    /// Rejected steps so far.
    pub rejected: u64,
}

impl<const D: usize, F> Dopri5<D, F>
where
    F: Fn(f64, &SVector<f64, D>, &mut SVector<f64, D>),
{
    /// A stepper at (t0, x0).
    pub fn new(f: F, t0: f64, x0: SVector<f64, D>, tol: Tolerances<D>) -> Self {
        let mut k1 = SVector::<f64, D>::zeros();
        f(t0, &x0, &mut k1);
        // Initial step from the scale of the derivative (Hairer's starting heuristic, simplified).
        let sc = tol.atol + x0.abs() * tol.rtol;
        let d0 = x0.component_div(&sc).norm() / (D as f64).sqrt();
        let d1 = k1.component_div(&sc).norm() / (D as f64).sqrt();
        let h0 = if d0 < 1e-5 || d1 < 1e-5 {
            1e-6
        } else {
            0.01 * d0 / d1
        };
        Self {
            f,
            tol,
            t: t0,
            x: x0,
            k1,
            h: h0.min(tol.h_max),
            accepted: 0,
            rejected: 0,
        }
    }

    /// Takes one accepted step, not beyond `t_end`, and returns its dense output.
    pub fn step(&mut self, t_end: f64) -> Result<DenseStep<D>, IntegrateError> {
        let f = &self.f;
        let mut k2 = SVector::<f64, D>::zeros();
        let mut k3 = k2;
        let mut k4 = k2;
        let mut k5 = k2;
        let mut k6 = k2;
        let mut k7 = k2;
        loop {
            let mut h = self.h.min(self.tol.h_max);
            let last = self.t + h >= t_end;
            if last {
                h = t_end - self.t;
            }
            if h <= 1e-15 * self.t.abs().max(1.0) {
                return Err(IntegrateError::StepUnderflow { t: self.t });
            }
            let (t, x, k1) = (self.t, self.x, self.k1);
            f(t + C2 * h, &(x + k1 * (A21 * h)), &mut k2);
            f(t + C3 * h, &(x + (k1 * A31 + k2 * A32) * h), &mut k3);
            f(
                t + C4 * h,
                &(x + (k1 * A41 + k2 * A42 + k3 * A43) * h),
                &mut k4,
            );
            f(
                t + C5 * h,
                &(x + (k1 * A51 + k2 * A52 + k3 * A53 + k4 * A54) * h),
                &mut k5,
            );
            f(
                t + h,
                &(x + (k1 * A61 + k2 * A62 + k3 * A63 + k4 * A64 + k5 * A65) * h),
                &mut k6,
            );
            let x1 = x + (k1 * A71 + k3 * A73 + k4 * A74 + k5 * A75 + k6 * A76) * h;
            f(t + h, &x1, &mut k7);
            let err_v = (k1 * E1 + k3 * E3 + k4 * E4 + k5 * E5 + k6 * E6 + k7 * E7) * h;
            let sc = self.tol.atol + x.abs().sup(&x1.abs()) * self.tol.rtol;
            let err = (err_v.component_div(&sc).norm_squared() / D as f64).sqrt();
            if !err.is_finite() || !x1.iter().all(|v| v.is_finite()) {
                if !x.iter().all(|v| v.is_finite()) {
                    return Err(IntegrateError::NonFinite { t });
                }
                self.h = h * 0.1;
                self.rejected += 1;
                continue;
            }
            let fac = (0.9 * err.powf(-0.2)).clamp(0.2, 5.0);
            if err <= 1.0 {
                let ydiff = x1 - x;
                let bspl = k1 * h - ydiff;
                let r = [
                    x,
                    ydiff,
                    bspl,
                    ydiff - k7 * h - bspl,
                    (k1 * D1 + k3 * D3 + k4 * D4 + k5 * D5 + k6 * D6 + k7 * D7) * h,
                ];
                let dense = DenseStep { t0: t, h, r };
                self.t = if last { t_end } else { t + h };
                self.x = x1;
                self.k1 = k7;
                if !last || fac < 1.0 {
                    self.h = h * fac;
                }
                self.accepted += 1;
                return Ok(dense);
            }
            self.h = h * fac.min(1.0);
            self.rejected += 1;
        }
    }

    /// Integrates to `t_end` and returns the state there.
    pub fn advance_to(&mut self, t_end: f64) -> Result<SVector<f64, D>, IntegrateError> {
        while self.t < t_end {
            self.step(t_end)?;
        }
        Ok(self.x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn oscillator(_t: f64, x: &Vector2<f64>, dx: &mut Vector2<f64>) {
        dx[0] = x[1];
        dx[1] = -x[0];
    }

    #[test]
    fn rk4_is_fourth_order_on_the_harmonic_oscillator() {
        let exact = Vector2::new(1.0f64.cos(), -(1.0f64.sin()));
        let err = |n: usize| {
            let h = 1.0 / n as f64;
            let mut x = Vector2::new(1.0, 0.0);
            for k in 0..n {
                x = rk4_step(&oscillator, k as f64 * h, &x, h);
            }
            (x - exact).norm()
        };
        let ratio = err(20) / err(40);
        assert!((ratio - 16.0).abs() < 1.0, "ratio {ratio}");
    }

    #[test]
    fn dopri5_meets_tolerance_and_dense_output_interpolates() {
        let tol = Tolerances {
            rtol: 1e-10,
            atol: Vector2::repeat(1e-12),
            h_max: 1.0,
        };
        let mut s = Dopri5::new(oscillator, 0.0, Vector2::new(1.0, 0.0), tol);
        let mut worst: f64 = 0.0;
        while s.t < 10.0 {
            let d = s.step(10.0).unwrap();
            for j in 1..4 {
                let t = d.t0 + d.h * j as f64 / 4.0;
                worst = worst.max((d.eval(t)[0] - t.cos()).abs());
            }
        }
        assert!((s.x[0] - 10f64.cos()).abs() < 1e-8, "{}", s.x[0]);
        assert!(worst < 1e-7, "dense output error {worst}");
        assert_eq!(s.t, 10.0);
    }
}
