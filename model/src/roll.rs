//! The rolling guideway body and its guidance pair as one linear system
//! (`vehicle.magnets_lateral_m` with `guidance.roll_height_m`; docs/GUIDEWAY-MODEL.md, "Roll").
//!
//! The vertical loop is the standing vehicle's ([`StandingLoop`], on a rigid rail: heave,
//! pitch, roll, every magnet's coil and controller); the lateral one is one guidance pair's
//! sway ([`GuidancePair`], its PD/PID on its offset). They meet through the guidance magnets'
//! height h_g above the centre of mass: the pair sees its rails at e = y + h_g φ (the roll moves
//! it sideways), and its force F_y rolls the body by h_g · n_p · F_y, n_p the number of pairs the
//! one pair stands for (the body's mass over the pair's). With h_g = 0 the two loops are apart.

use crate::analysis::eigenvalues;
use crate::coupled::CoupledSpectrum;
use crate::guidance::{control_voltage, GuidanceGains, GuidancePair, LateralState, INT_Y, Y, YD};
use crate::vehicle::{StandingLoop, ROLL};
use nalgebra::{DMatrix, DVector};

/// The rolling body's vertical loop and its guidance pair, coupled by the pair's height.
#[derive(Debug, Clone)]
pub struct RollSway {
    /// The standing vehicle on a rigid rail (its body rolls).
    pub standing: StandingLoop,
    /// The guidance pair (its mass the share it guides).
    pub pair: GuidancePair,
    /// Its controller's gains.
    pub gains: GuidanceGains,
    /// The guidance magnets' height above the centre of mass h_g [m].
    pub height_m: f64,
    /// The pairs the one pair stands for, n_p = M / m_pair [-].
    pub pairs: f64,
    /// A constant lateral force on the pair's share (a steady curve's) [N].
    pub f_ext: f64,
}

impl RollSway {
    /// The states of the vertical loop that move (pinned ones left out).
    fn vertical_active(&self) -> Vec<usize> {
        let pinned = self.standing.pinned();
        (0..self.standing.dim())
            .filter(|i| !pinned.contains(i))
            .collect()
    }

    /// The lateral states that move (the integral only under K_i).
    fn lateral_active(&self) -> Vec<usize> {
        let mut v = vec![0, 1, 2, 3];
        if self.gains.ki != 0.0 {
            v.push(INT_Y);
        }
        v
    }

    fn split(&self, x: &DVector<f64>, base: &[f64]) -> (Vec<f64>, LateralState) {
        let mut v = base.to_vec();
        let va = self.vertical_active();
        for (k, &j) in va.iter().enumerate() {
            v[j] = x[k];
        }
        let mut l = LateralState::zeros();
        for (k, &j) in self.lateral_active().iter().enumerate() {
            l[j] = x[va.len() + k];
        }
        (v, l)
    }

    /// ẋ at x (the vertical loop's moving states, then the lateral ones), the pinned vertical
    /// states as in `base`.
    fn rhs(&self, x: &DVector<f64>, base: &[f64]) -> DVector<f64> {
        let (v, l) = self.split(x, base);
        let h = self.height_m;
        // The pair's offset from its rails as the rolled body carries it.
        let mut e = l;
        e[Y] += h * v[ROLL];
        e[YD] += h * v[ROLL + 1];
        let du = control_voltage(&e, self.gains);
        let mut dl = self.pair.rhs(&e, du, self.f_ext);
        dl[Y] = l[YD];
        let f = self
            .pair
            .force_n(e[Y], e[crate::guidance::IR], e[crate::guidance::IL]);
        let mut dv = vec![0.0; v.len()];
        self.standing
            .rhs_with_roll_moment(&v, h * self.pairs * f, &mut dv);
        let va = self.vertical_active();
        let la = self.lateral_active();
        DVector::from_iterator(
            va.len() + la.len(),
            va.iter().map(|&j| dv[j]).chain(la.iter().map(|&j| dl[j])),
        )
    }

    fn scales(&self) -> Vec<f64> {
        let s = self.standing.scales();
        let mut v: Vec<f64> = self.vertical_active().iter().map(|&j| s[j]).collect();
        let g = self.pair.gap_m;
        let i = self.pair.bias_current_a.max(1.0);
        for j in self.lateral_active() {
            v.push(match j {
                Y => g / 10.0,
                YD => g,
                INT_Y => g / 10.0,
                _ => i,
            });
        }
        v
    }

    fn jacobian(&self, x: &DVector<f64>, base: &[f64]) -> DMatrix<f64> {
        let n = x.len();
        let sc = self.scales();
        let mut a = DMatrix::zeros(n, n);
        for j in 0..n {
            let h = 1e-6 * sc[j];
            let (mut p, mut q) = (x.clone(), x.clone());
            p[j] += h;
            q[j] -= h;
            let d = (self.rhs(&p, base) - self.rhs(&q, base)) / (2.0 * h);
            a.set_column(j, &d);
        }
        a
    }

    /// The coupled fixed point (the standing vehicle's and the pair's steady state under
    /// f_ext to start, then Newton on both), as (the vertical loop's full state, the pair's);
    /// an error naming what failed.
    pub fn equilibrium(&self) -> Result<(Vec<f64>, LateralState), String> {
        let base = self.standing.equilibrium()?;
        let l0 = self
            .pair
            .steady_state(self.gains, self.f_ext)
            .ok_or("the guidance pair has no steady state under the curve's force")?;
        let va = self.vertical_active();
        let la = self.lateral_active();
        let mut x = DVector::from_iterator(
            va.len() + la.len(),
            va.iter().map(|&j| base[j]).chain(la.iter().map(|&j| l0[j])),
        );
        let sc = self.scales();
        for _ in 0..60 {
            let f = self.rhs(&x, &base);
            let a = self.jacobian(&x, &base);
            let dx = a
                .lu()
                .solve(&(-&f))
                .ok_or("the coupled loop's Jacobian is singular")?;
            x += &dx;
            if dx.iter().zip(&sc).all(|(d, s)| (d / s).abs() < 1e-10) {
                return Ok(self.split(&x, &base));
            }
        }
        Err("Newton did not converge on the coupled fixed point".into())
    }

    /// The spectrum at the coupled fixed point: coupled, and each loop alone (the other's
    /// states held), with the coupling's size.
    pub fn spectrum(&self) -> Result<CoupledSpectrum, String> {
        let (v, l) = self.equilibrium()?;
        let va = self.vertical_active();
        let la = self.lateral_active();
        let x = DVector::from_iterator(
            va.len() + la.len(),
            va.iter().map(|&j| v[j]).chain(la.iter().map(|&j| l[j])),
        );
        let a = self.jacobian(&x, &v);
        let nh = va.len();
        let n = a.nrows();
        let hh = a.view((0, 0), (nh, nh)).clone_owned();
        let ll = a.view((nh, nh), (n - nh, n - nh)).clone_owned();
        let hl = a.view((0, nh), (nh, n - nh)).clone_owned();
        let lh = a.view((nh, 0), (n - nh, nh)).clone_owned();
        let (mh, ml) = (
            hh.amax().max(f64::MIN_POSITIVE),
            ll.amax().max(f64::MIN_POSITIVE),
        );
        let coupling = (hl.amax().max(lh.amax())) / (mh * ml).sqrt();
        Ok(CoupledSpectrum {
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
