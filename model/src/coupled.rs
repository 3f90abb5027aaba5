//! Heave and sway together (docs/LATERAL-MODEL.md, "Heave and sway coupled"): the thesis's
//! levitation loop (a rigid or coupled [`Model`]) and the guidance pair's lateral loop on one
//! body, coupled through the levitation magnets offset under their rails
//! ([`crate::offset_magnet`]): the lift is the aligned magnet's times q(δ, y) (the plant scales
//! its pole area, so C and the inductance 2C/δ, by q), and the pair's share of the body feels
//! their lateral pull share · C i²/δ² · (lateral factor).
//!
//! The state is the heave's active states then the lateral loop's [y, ẏ, i_R, i_L] (and ∫y
//! with K_i ≠ 0). Linearised at the coupled equilibrium (Newton on the closed loop's ẋ = 0) by
//! central differences. On straight track the equilibrium has y = 0, where q and the lateral
//! factor have no first-order dependence on the other loop's states: the coupling blocks of
//! the Jacobian vanish and the spectrum is the two loops'. In a curve (y ≠ 0) they do not.

use crate::analysis::eigenvalues;
use crate::guidance::{control_voltage, GuidanceGains, GuidancePair, LateralState, INT_Y};
use crate::model::{Model, State};
use crate::offset_magnet::{lateral_factor, lift_factor};
use nalgebra::Complex;
use nalgebra::{DMatrix, DVector};

/// The two loops on one body.
#[derive(Debug, Clone)]
pub struct CoupledLoop {
    /// The levitation loop (its controller included).
    pub heave: Model,
    /// The guidance pair.
    pub pair: GuidancePair,
    /// Its controller's gains.
    pub gains: GuidanceGains,
    /// The levitation magnets' pole width w [m].
    pub pole_width_m: f64,
    /// The pair's share of the levitation magnets (its mass over the body's) [-].
    pub share: f64,
    /// The constant external lateral force on the pair's share (a steady curve) [N].
    pub f_ext: f64,
}

/// The linearised coupled loop at its equilibrium.
#[derive(Debug, Clone)]
pub struct CoupledSpectrum {
    /// The equilibrium: the heave's active states then the lateral ones.
    pub x: DVector<f64>,
    /// The full Jacobian of the closed loop there.
    pub a: DMatrix<f64>,
    /// How many of the states are the heave's.
    pub heave_states: usize,
    /// The coupled eigenvalues.
    pub coupled: Vec<Complex<f64>>,
    /// The eigenvalues of the heave block alone (the lateral states held).
    pub heave: Vec<Complex<f64>>,
    /// The eigenvalues of the lateral block alone (the heave states held).
    pub lateral: Vec<Complex<f64>>,
    /// The largest entry of the two coupling blocks, each scaled by its rows' and columns'
    /// diagonal blocks' largest entries [-] (0: the loops are independent).
    pub coupling: f64,
}

impl CoupledLoop {
    fn heave_active(&self) -> Vec<usize> {
        self.heave.active()
    }

    fn lateral_active(&self) -> Vec<usize> {
        let mut v = vec![0, 1, 2, 3];
        if self.gains.ki != 0.0 {
            v.push(INT_Y);
        }
        v
    }

    fn split(&self, x: &DVector<f64>) -> (State, LateralState) {
        let mut h = self.heave.equilibrium();
        let mut l = LateralState::zeros();
        let ha = self.heave_active();
        for (k, &j) in ha.iter().enumerate() {
            h[j] = x[k];
        }
        for (k, &j) in self.lateral_active().iter().enumerate() {
            l[j] = x[ha.len() + k];
        }
        (h, l)
    }

    /// ẋ of the closed coupled loop at x (the heave's active states, then the lateral ones).
    pub fn rhs(&self, x: &DVector<f64>) -> DVector<f64> {
        let (h, l) = self.split(x);
        let (gap, _) = self.heave.gap(&h);
        let y = l[crate::guidance::Y];
        let w = self.pole_width_m;
        let aligned = self
            .heave
            .params
            .force_n(gap, h[crate::model::I], self.heave.force_switch);
        let mut m = self.heave.clone();
        m.params.pole_area_m2 *= lift_factor(gap, y, w);
        let mut dh = State::zeros();
        m.rhs(0.0, &h, &mut dh);
        let f_lev = self.share * aligned * lateral_factor(gap, y, w);
        let du = control_voltage(&l, self.gains);
        let dl = self.pair.rhs(&l, du, self.f_ext + f_lev);
        let ha = self.heave_active();
        let la = self.lateral_active();
        DVector::from_iterator(
            ha.len() + la.len(),
            ha.iter().map(|&j| dh[j]).chain(la.iter().map(|&j| dl[j])),
        )
    }

    fn fd_jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
        let n = x.len();
        let mut a = DMatrix::zeros(n, n);
        for j in 0..n {
            let h = 1e-7 * x[j].abs().max(1e-3);
            let (mut p, mut q) = (x.clone(), x.clone());
            p[j] += h;
            q[j] -= h;
            let d = (self.rhs(&p) - self.rhs(&q)) / (2.0 * h);
            a.set_column(j, &d);
        }
        a
    }

    /// The coupled equilibrium from the design point (the heave's equilibrium, the pair's PD
    /// or PID steady state under f_ext), by Newton; `None` if it does not converge.
    pub fn equilibrium(&self) -> Option<DVector<f64>> {
        let ha = self.heave_active();
        let la = self.lateral_active();
        let h0 = self.heave.equilibrium();
        let l0 = self.pair.steady_state(self.gains, self.f_ext)?;
        let mut x = DVector::from_iterator(
            ha.len() + la.len(),
            ha.iter().map(|&j| h0[j]).chain(la.iter().map(|&j| l0[j])),
        );
        for _ in 0..60 {
            let f = self.rhs(&x);
            let a = self.fd_jacobian(&x);
            let dx = a.lu().solve(&(-&f))?;
            x += &dx;
            if dx
                .iter()
                .zip(x.iter())
                .all(|(d, v)| d.abs() <= 1e-13 * v.abs().max(1e-6))
            {
                return x.iter().all(|v| v.is_finite()).then_some(x);
            }
        }
        None
    }

    /// The spectrum at the coupled equilibrium, coupled and block by block.
    pub fn spectrum(&self) -> Option<CoupledSpectrum> {
        let x = self.equilibrium()?;
        let a = self.fd_jacobian(&x);
        let nh = self.heave_active().len();
        let n = a.nrows();
        let hh = a.view((0, 0), (nh, nh)).clone_owned();
        let ll = a.view((nh, nh), (n - nh, n - nh)).clone_owned();
        let hl = a.view((0, nh), (nh, n - nh)).clone_owned();
        let lh = a.view((nh, 0), (n - nh, nh)).clone_owned();
        let (mh, ml) = (
            hh.amax().max(f64::MIN_POSITIVE),
            ll.amax().max(f64::MIN_POSITIVE),
        );
        // Each coupling entry against the geometric mean of the blocks it joins.
        let coupling = (hl.amax().max(lh.amax())) / (mh * ml).sqrt();
        Some(CoupledSpectrum {
            coupled: eigenvalues(&a),
            heave: eigenvalues(&hh),
            lateral: eigenvalues(&ll),
            heave_states: nh,
            x,
            a,
            coupling,
        })
    }
}

impl CoupledLoop {
    /// The body's coupled loops of a scenario with `[guidance]` and
    /// `guidance.lev_pole_width_m` in a steady curve of lateral force `f_ext` on the pair's
    /// share (`None` without them, or for the guideway kind, whose heave is the vehicle's).
    pub fn of(s: &crate::Scenario, f_ext: f64) -> Option<Self> {
        if !matches!(
            s.model.kind,
            crate::scenario::ModelKind::Rigid | crate::scenario::ModelKind::Coupled
        ) {
            return None;
        }
        let (pair, gains) = GuidancePair::of(s)?;
        let w = s.guidance.as_ref()?.lev_pole_width_m?;
        Some(Self {
            heave: Model::from_scenario(s),
            pair,
            gains,
            pole_width_m: w,
            share: pair.mass_kg / s.vehicle.mass_kg,
            f_ext,
        })
    }
}
