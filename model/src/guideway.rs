//! The guideway as an Euler–Bernoulli beam (docs/GUIDEWAY-MODEL.md): the section from the
//! tube's geometry (thesis §3.1, eqs. 3.1–3.3), the bending modes of a simply supported span
//! and of a continuous beam over k equal spans (computed, not tabulated), and the speeds at
//! which a moving load excites them.
//!
//! Conventions: x along the track from a beam's first support, deflection w positive
//! downward, modes normalised so that the modal mass is m'·(beam length)/2 for every mode (the
//! simply supported span's sin(nπx/L) has exactly that).

pub mod bed;
pub mod line;
pub mod periodic;
pub mod timoshenko;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// The tube and its two rails (thesis Fig. 3.6), all of one steel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TubeGeometry {
    /// Inner radius r  [m].
    pub inner_radius_m: f64,
    /// Wall thickness t  [m].
    pub wall_m: f64,
    /// Rail width b  [m].
    pub rail_width_m: f64,
    /// Rail height h  [m].
    pub rail_height_m: f64,
    /// Distance d of each rail's centroid from the tube's axis  [m] (not stated in the thesis;
    /// see [`rail_offset_for_inertia`]).
    pub rail_offset_m: f64,
    /// Young's modulus E  [Pa].
    pub youngs_modulus_pa: f64,
    /// Density ρ  [kg/m³].
    pub density_kg_m3: f64,
}

/// The section's properties.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Section {
    /// Tube wall area π((r+t)² − r²)  [m²].
    pub tube_area_m2: f64,
    /// Both rails' area 2bh  [m²].
    pub rail_area_m2: f64,
    /// Tube second moment π((r+t)⁴ − r⁴)/4  [m⁴].
    pub tube_inertia_m4: f64,
    /// Both rails' second moment 2(bh³/12 + bh d²)  [m⁴].
    pub rail_inertia_m4: f64,
    /// Total second moment I  [m⁴].
    pub inertia_m4: f64,
    /// Bending stiffness EI  [N·m²].
    pub bending_stiffness_n_m2: f64,
    /// Mass per metre m' = ρ(A_tube + A_rails)  [kg/m].
    pub mass_per_m_kg: f64,
}

impl TubeGeometry {
    /// The thesis's tube: t 0.018 m, r 1.75 m, rails 0.25 × 0.1 m, S355 (E 210 GPa, ρ 7800
    /// kg/m³), d = 0.866 m (the offset that gives the thesis's k_eq = 1.2892·10⁸ N/m).
    pub fn thesis() -> Self {
        Self {
            inner_radius_m: 1.75,
            wall_m: 0.018,
            rail_width_m: 0.25,
            rail_height_m: 0.1,
            rail_offset_m: 0.866,
            youngs_modulus_pa: 210e9,
            density_kg_m3: 7800.0,
        }
    }

    /// The section (thesis eqs. 3.1 and 3.2 per metre).
    pub fn section(&self) -> Section {
        let (r, t) = (self.inner_radius_m, self.wall_m);
        let (b, h, d) = (self.rail_width_m, self.rail_height_m, self.rail_offset_m);
        let pi = std::f64::consts::PI;
        let tube_area = pi * ((r + t).powi(2) - r * r);
        let rail_area = 2.0 * b * h;
        let tube_i = pi * ((r + t).powi(4) - r.powi(4)) / 4.0;
        let rail_i = 2.0 * (b * h.powi(3) / 12.0 + b * h * d * d);
        let i = tube_i + rail_i;
        Section {
            tube_area_m2: tube_area,
            rail_area_m2: rail_area,
            tube_inertia_m4: tube_i,
            rail_inertia_m4: rail_i,
            inertia_m4: i,
            bending_stiffness_n_m2: self.youngs_modulus_pa * i,
            mass_per_m_kg: self.density_kg_m3 * (tube_area + rail_area),
        }
    }
}

/// The rail offset d that makes the section's second moment equal to `inertia_m4` (the
/// thesis states I_eq but not d): `None` if the tube alone is already stiffer.
pub fn rail_offset_for_inertia(g: &TubeGeometry, inertia_m4: f64) -> Option<f64> {
    let s = TubeGeometry {
        rail_offset_m: 0.0,
        ..*g
    }
    .section();
    let bh = g.rail_width_m * g.rail_height_m;
    let d2 = (inertia_m4 - s.tube_inertia_m4 - s.rail_inertia_m4) / (2.0 * bh);
    (d2 >= 0.0).then(|| d2.sqrt())
}

/// The section's second moment about its vertical axis I_z (lateral bending) with each rail's
/// centroid `rail_lateral_offset_m` to the side of the axis: π((r+t)⁴ − r⁴)/4 +
/// 2(h b³/12 + b h e²)  [m⁴] (the tube is round: its I_z is its I_y).
pub fn lateral_inertia_m4(g: &TubeGeometry, rail_lateral_offset_m: f64) -> f64 {
    let s = g.section();
    let (b, h, e) = (g.rail_width_m, g.rail_height_m, rail_lateral_offset_m);
    s.tube_inertia_m4 + 2.0 * (h * b.powi(3) / 12.0 + b * h * e * e)
}

/// Circular frequency of bending mode n (1, 2, …) of a simply supported span:
/// ω_n = (nπ/L)² √(EI/m')  [rad/s].
pub fn simply_supported_omega(n: usize, span_m: f64, ei: f64, mass_per_m: f64) -> f64 {
    let beta = n as f64 * std::f64::consts::PI / span_m;
    beta * beta * (ei / mass_per_m).sqrt()
}

/// A bending mode of a continuous beam over `spans` equal spans of length L, pinned at every
/// support: per span, φ(ξ) = a sin βξ + b cos βξ + c e^{−βξ} + d e^{−β(L−ξ)} (ξ from the
/// span's left support; the decaying exponentials span the same space as sinh and cosh and
/// keep the equations well conditioned at high β).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BeamMode {
    /// Wavenumber β  [1/m]; βL is the tabulated frequency parameter.
    pub beta_per_m: f64,
    /// Circular frequency ω = β² √(EI/m')  [rad/s].
    pub omega_rad_s: f64,
    /// Span length L  [m].
    pub span_m: f64,
    /// Per span [a, b, c, d], scaled so that ∫ φ² dx over the beam = (beam length)/2.
    pub coefficients: Vec<[f64; 4]>,
}

impl BeamMode {
    /// Frequency  [Hz].
    pub fn frequency_hz(&self) -> f64 {
        self.omega_rad_s / (2.0 * std::f64::consts::PI)
    }

    /// βL.
    pub fn beta_l(&self) -> f64 {
        self.beta_per_m * self.span_m
    }

    /// Number of spans of the beam.
    pub fn spans(&self) -> usize {
        self.coefficients.len()
    }

    /// The mode shape at x (0 ≤ x ≤ spans·L; 0 outside).
    pub fn shape(&self, x: f64) -> f64 {
        self.derivative(x, 0)
    }

    /// The `order`-th derivative (0, 1, 2) of the shape at x.
    pub fn derivative(&self, x: f64, order: u32) -> f64 {
        let l = self.span_m;
        let total = l * self.spans() as f64;
        if !(0.0..=total).contains(&x) {
            return 0.0;
        }
        let i = ((x / l).floor() as usize).min(self.spans() - 1);
        let xi = x - i as f64 * l;
        let [a, b, c, d] = self.coefficients[i];
        let bt = self.beta_per_m;
        let (s, co) = (bt * xi).sin_cos();
        let e1 = (-bt * xi).exp();
        let e2 = (-bt * (l - xi)).exp();
        let v = match order {
            0 => a * s + b * co + c * e1 + d * e2,
            1 => a * co - b * s - c * e1 + d * e2,
            _ => -a * s - b * co + c * e1 + d * e2,
        };
        v * bt.powi(order as i32)
    }
}

/// The 4k × 4k matrix of the support and continuity conditions at βL = `bl` (rows of
/// derivatives divided by β, β²).
fn conditions(spans: usize, bl: f64) -> DMatrix<f64> {
    let (s, c) = bl.sin_cos();
    let e = (-bl).exp();
    // Values, slopes/β, moments/β² at ξ = 0 and ξ = L, as rows over [a, b, c, d].
    let w0 = [0.0, 1.0, 1.0, e];
    let wl = [s, c, e, 1.0];
    let d0 = [1.0, 0.0, -1.0, e];
    let dl = [c, -s, -e, 1.0];
    let m0 = [0.0, -1.0, 1.0, e];
    let ml = [-s, -c, e, 1.0];
    pinned_spans(spans, [w0, d0, m0], [wl, dl, ml])
}

/// The 4k × 4k conditions of k spans pinned at every support, from each span's rows over its
/// four coefficients of [deflection, rotation, moment] at ξ = 0 (`start`) and ξ = L (`end`):
/// no deflection at any support, no moment at the beam's ends, rotation and moment continuous
/// over the inner supports.
pub(crate) fn pinned_spans(spans: usize, start: [[f64; 4]; 3], end: [[f64; 4]; 3]) -> DMatrix<f64> {
    let ([w0, d0, m0], [wl, dl, ml]) = (start, end);
    let n = 4 * spans;
    let mut m = DMatrix::<f64>::zeros(n, n);
    let mut row = 0;
    let put = |m: &mut DMatrix<f64>, row: usize, span: usize, v: [f64; 4], sign: f64| {
        for (j, x) in v.iter().enumerate() {
            m[(row, 4 * span + j)] += sign * x;
        }
    };
    for i in 0..spans {
        put(&mut m, row, i, w0, 1.0);
        put(&mut m, row + 1, i, wl, 1.0);
        row += 2;
    }
    put(&mut m, row, 0, m0, 1.0);
    put(&mut m, row + 1, spans - 1, ml, 1.0);
    row += 2;
    for i in 0..spans - 1 {
        put(&mut m, row, i, dl, 1.0);
        put(&mut m, row, i + 1, d0, -1.0);
        put(&mut m, row + 1, i, ml, 1.0);
        put(&mut m, row + 1, i + 1, m0, -1.0);
        row += 2;
    }
    m
}

fn det(spans: usize, bl: f64) -> f64 {
    conditions(spans, bl).determinant()
}

/// Largest number of spans of one continuous beam.
pub const MAX_SPANS_PER_BEAM: usize = 12;
/// Largest number of modes asked for.
pub const MAX_MODES: usize = 200;

/// The lowest `count` bending modes of a continuous beam over `spans` (1 ..=
/// [`MAX_SPANS_PER_BEAM`]) equal spans of length `span_m`: the roots βL of the conditions'
/// determinant, found by a scan in steps of 0.002 and bisection, with each mode's shape from
/// the null vector of the conditions and normalised to ∫φ² = (beam length)/2. For one span
/// they are sin(nπx/L).
pub fn continuous_modes(
    spans: usize,
    span_m: f64,
    ei: f64,
    mass_per_m: f64,
    count: usize,
) -> Vec<BeamMode> {
    let spans = spans.clamp(1, MAX_SPANS_PER_BEAM);
    let count = count.min(MAX_MODES);
    // A beam of k spans has k roots in every band (nπ, (n+1)π]: the count-th lies below this.
    let end = std::f64::consts::PI * (count as f64 / spans as f64 + 2.0);
    let roots = scan_roots(|x| det(spans, x), 0.5, end, None, count);
    roots
        .into_iter()
        .map(|bl| mode_at(spans, span_m, ei, mass_per_m, bl))
        .collect()
}

/// Roots of `f`, at most `count`, by a scan from `start` in steps of 0.002 while below `end`
/// (every step's far end kept below `hard_end` when given) and 80 bisections of each sign
/// change.
pub(crate) fn scan_roots(
    f: impl Fn(f64) -> f64,
    start: f64,
    end: f64,
    hard_end: Option<f64>,
    count: usize,
) -> Vec<f64> {
    let step = 0.002;
    let mut roots = Vec::new();
    let mut x0 = start;
    let mut f0 = f(x0);
    while roots.len() < count && x0 < end {
        let x1 = match hard_end {
            Some(h) => (x0 + step).min(h),
            None => x0 + step,
        };
        if x1 <= x0 {
            break;
        }
        let f1 = f(x1);
        if f0 == 0.0 {
            roots.push(x0);
        } else if f0.signum() != f1.signum() && f1 != 0.0 {
            let (mut a, mut b, mut fa) = (x0, x1, f0);
            for _ in 0..80 {
                let m = 0.5 * (a + b);
                let fm = f(m);
                if fm == 0.0 {
                    a = m;
                    b = m;
                    break;
                }
                if fm.signum() == fa.signum() {
                    a = m;
                    fa = fm;
                } else {
                    b = m;
                }
            }
            roots.push(0.5 * (a + b));
        }
        x0 = x1;
        f0 = f1;
    }
    roots
}

fn mode_at(spans: usize, span_m: f64, ei: f64, mass_per_m: f64, bl: f64) -> BeamMode {
    let m = conditions(spans, bl);
    let svd = m.svd(false, true);
    let vt = svd
        .v_t
        .unwrap_or_else(|| DMatrix::identity(4 * spans, 4 * spans));
    let (imin, _) =
        svd.singular_values
            .iter()
            .enumerate()
            .fold(
                (0, f64::INFINITY),
                |(bi, bv), (i, v)| {
                    if *v < bv {
                        (i, *v)
                    } else {
                        (bi, bv)
                    }
                },
            );
    let coefficients: Vec<[f64; 4]> = (0..spans)
        .map(|i| {
            [
                vt[(imin, 4 * i)],
                vt[(imin, 4 * i + 1)],
                vt[(imin, 4 * i + 2)],
                vt[(imin, 4 * i + 3)],
            ]
        })
        .collect();
    let beta = bl / span_m;
    let mut mode = BeamMode {
        beta_per_m: beta,
        omega_rad_s: beta * beta * (ei / mass_per_m).sqrt(),
        span_m,
        coefficients,
    };
    // Normalise: ∫φ² = (beam length)/2, the largest deflection positive.
    let total = span_m * spans as f64;
    let n = 400 * spans * (1 + bl.ceil() as usize);
    let h = total / n as f64;
    let (sq, _, peak) = simpson_squares(n, h, |x| (mode.shape(x), 0.0));
    let scale = (total / 2.0 / sq).sqrt() * peak.signum();
    for c in &mut mode.coefficients {
        for v in c.iter_mut() {
            *v *= scale;
        }
    }
    mode
}

/// Simpson's rule over `n` (even) steps of `h` from 0 for ∫a² and ∫b² of `f(x) = (a, b)`, and
/// the a of largest magnitude met (the shape's sign convention).
pub(crate) fn simpson_squares(n: usize, h: f64, f: impl Fn(f64) -> (f64, f64)) -> (f64, f64, f64) {
    let (mut a2, mut b2, mut peak) = (0.0, 0.0, 0.0f64);
    for j in 0..=n {
        let (a, b) = f(j as f64 * h);
        let w = if j == 0 || j == n {
            1.0
        } else if j % 2 == 1 {
            4.0
        } else {
            2.0
        };
        a2 += w * a * a;
        b2 += w * b * b;
        if a.abs() > peak.abs() {
            peak = a;
        }
    }
    (a2 * (h / 3.0), b2 * (h / 3.0), peak)
}

/// Speeds at which a single moving load resonates with the first mode: v_i = 2 f₁ L / i
/// (Frýba's α = v/(2 f₁ L) = 1/i)  [m/s].
pub fn critical_speeds(f1_hz: f64, span_m: f64, count: usize) -> Vec<f64> {
    (1..=count)
        .map(|i| 2.0 * f1_hz * span_m / i as f64)
        .collect()
}

/// One damped modal oscillator q̈ + 2ζω q̇ + ω² q = p, stepped exactly over a step of
/// length h with p held (the zero-order hold of every emslev coupling).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModalStep {
    omega: f64,
    // e(h) = a11 e0 + a12 ė0, ė(h) = a21 e0 + a22 ė0, for the deviation e = q − p/ω².
    a11: f64,
    a12: f64,
    a21: f64,
    a22: f64,
}

impl ModalStep {
    /// The exact step of an underdamped mode (0 ≤ ζ < 1).
    pub fn new(omega: f64, zeta: f64, h: f64) -> Self {
        let sigma = zeta * omega;
        let wd = omega * (1.0 - zeta * zeta).sqrt();
        let (s, c) = (wd * h).sin_cos();
        let e = (-sigma * h).exp();
        Self {
            omega,
            a11: e * (c + sigma / wd * s),
            a12: e * s / wd,
            a21: -e * omega * omega / wd * s,
            a22: e * (c - sigma / wd * s),
        }
    }

    /// Advances (q, q̇) over one step with the modal load p (force / modal mass) held.
    pub fn advance(&self, q: &mut f64, qd: &mut f64, p: f64) {
        let qs = p / (self.omega * self.omega);
        let e0 = *q - qs;
        let e1 = self.a11 * e0 + self.a12 * *qd;
        *qd = self.a21 * e0 + self.a22 * *qd;
        *q = e1 + qs;
    }
}

/// What a constant force crossing a beam does at one point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MovingForce {
    /// Speed  [m/s].
    pub speed_m_s: f64,
    /// Frýba's speed parameter α = v / (2 f₁ L).
    pub alpha: f64,
    /// Largest deflection at the observed point while the force is on the beam or after  [m].
    pub max_deflection_m: f64,
    /// Static deflection there with the force standing at the observed point (same modes)
    /// [m].
    pub static_deflection_m: f64,
    /// Dynamic amplification max / static.
    pub amplification: f64,
    /// Amplitude of the free vibration left at the observed point once the force has left
    /// (largest |w| over the next period of the first mode)  [m].
    pub residual_m: f64,
}

/// A mode a moving force can be stepped on: Euler–Bernoulli ([`BeamMode`]) or Timoshenko
/// ([`timoshenko::TimoshenkoMode`]).
pub trait CrossingMode {
    /// Circular frequency  [rad/s].
    fn omega(&self) -> f64;
    /// Deflection shape at x along the beam.
    fn deflection(&self, x: f64) -> f64;
    /// Span length  [m].
    fn span(&self) -> f64;
    /// Spans of the beam.
    fn span_count(&self) -> usize;
    /// Modal mass, given the beam's m'·(length)/2  [kg].
    fn modal_mass(&self, euler_mass_kg: f64) -> f64;
}

impl CrossingMode for BeamMode {
    fn omega(&self) -> f64 {
        self.omega_rad_s
    }
    fn deflection(&self, x: f64) -> f64 {
        self.shape(x)
    }
    fn span(&self) -> f64 {
        self.span_m
    }
    fn span_count(&self) -> usize {
        self.spans()
    }
    fn modal_mass(&self, euler_mass_kg: f64) -> f64 {
        euler_mass_kg
    }
}

impl CrossingMode for timoshenko::TimoshenkoMode {
    fn omega(&self) -> f64 {
        self.omega_rad_s
    }
    fn deflection(&self, x: f64) -> f64 {
        self.shape(x)
    }
    fn span(&self) -> f64 {
        self.span_m
    }
    fn span_count(&self) -> usize {
        self.spans()
    }
    fn modal_mass(&self, _: f64) -> f64 {
        self.modal_mass_kg
    }
}

/// A constant downward force `force_n` crossing `modes` (all of one beam of `beam_length_m`,
/// mass per metre `mass_per_m`) at `speed`, entering at x = 0; the deflection at `x_obs`.
/// Each mode is stepped exactly with the force's modal share held over a step of `h` (the
/// force's position taken at the step's start).
pub fn moving_force<M: CrossingMode>(
    modes: &[M],
    mass_per_m: f64,
    zeta: f64,
    force_n: f64,
    speed: f64,
    x_obs: f64,
    h: f64,
) -> MovingForce {
    let length = modes
        .first()
        .map_or(0.0, |m| m.span() * m.span_count() as f64);
    let euler_mass = mass_per_m * length / 2.0;
    let masses: Vec<f64> = modes.iter().map(|m| m.modal_mass(euler_mass)).collect();
    let steps: Vec<ModalStep> = modes
        .iter()
        .map(|m| ModalStep::new(m.omega(), zeta, h))
        .collect();
    let at_obs: Vec<f64> = modes.iter().map(|m| m.deflection(x_obs)).collect();
    let mut q = vec![0.0; modes.len()];
    let mut qd = vec![0.0; modes.len()];
    let crossing = (length / speed / h).ceil() as usize;
    let period = modes.first().map_or(0, |m| {
        (2.0 * std::f64::consts::PI / m.omega() / h).ceil() as usize
    });
    let (mut max_w, mut residual) = (0.0f64, 0.0f64);
    for k in 0..crossing + period {
        let x = k as f64 * h * speed;
        for (j, m) in modes.iter().enumerate() {
            let p = if x <= length {
                force_n * m.deflection(x) / masses[j]
            } else {
                0.0
            };
            steps[j].advance(&mut q[j], &mut qd[j], p);
        }
        let w: f64 = q.iter().zip(&at_obs).map(|(q, f)| q * f).sum();
        max_w = max_w.max(w);
        if k >= crossing {
            residual = residual.max(w.abs());
        }
    }
    let static_w: f64 = modes
        .iter()
        .zip(&at_obs)
        .zip(&masses)
        .map(|((m, f), mm)| force_n * f * f / (mm * m.omega() * m.omega()))
        .sum();
    let f1 = modes
        .first()
        .map_or(1.0, |m| m.omega() / (2.0 * std::f64::consts::PI));
    let span = modes.first().map_or(1.0, |m| m.span());
    MovingForce {
        speed_m_s: speed,
        alpha: speed / (2.0 * f1 * span),
        max_deflection_m: max_w,
        static_deflection_m: static_w,
        amplification: max_w / static_w,
        residual_m: residual,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn the_thesis_tube_gives_its_mass_per_metre_and_stiffness() {
        let g = TubeGeometry::thesis();
        let s = g.section();
        // Thesis eq. 3.1: M_eq = 1941.7 kg for l = 1 m.
        assert!((s.mass_per_m_kg - 1941.7).abs() < 0.05, "{s:?}");
        // Eq. 3.3: k_eq = 48 E I / L³ = 1.2892e8 N/m with L = 30 m.
        let k = 48.0 * s.bending_stiffness_n_m2 / 30f64.powi(3);
        assert!((k / 1.2892e8 - 1.0).abs() < 2e-4, "{k}");
        // Eq. 3.2 states I_eq = 0.35 m⁴: that needs d = 0.9185 m.
        let d = rail_offset_for_inertia(&g, 0.35).unwrap();
        assert!((d - 0.9185).abs() < 1e-3, "{d}");
    }

    #[test]
    fn one_span_modes_are_the_simply_supported_ones() {
        let modes = continuous_modes(1, 30.0, 7.25e10, 1941.7, 4);
        for (n, m) in modes.iter().enumerate() {
            let want = (n + 1) as f64 * PI;
            assert!((m.beta_l() - want).abs() < 1e-9, "{} vs {want}", m.beta_l());
            let w = simply_supported_omega(n + 1, 30.0, 7.25e10, 1941.7);
            assert!((m.omega_rad_s / w - 1.0).abs() < 1e-9);
            // sin(nπx/L), unit amplitude with this normalisation.
            let x = 30.0 * 0.3;
            let s = ((n + 1) as f64 * PI * x / 30.0).sin();
            assert!(
                (m.shape(x).abs() - s.abs()).abs() < 1e-6,
                "{} {s}",
                m.shape(x)
            );
        }
    }

    /// Two equal spans: the antisymmetric modes are the single span's (βL = nπ), the
    /// symmetric ones those of a span clamped at the middle support, tan βL = tanh βL —
    /// solved here independently by bisection.
    #[test]
    fn two_spans_match_the_clamped_pinned_roots() {
        let modes = continuous_modes(2, 30.0, 7.25e10, 1941.7, 6);
        let clamped_pinned = |lo: f64, hi: f64| {
            let f = |x: f64| x.tan() - x.tanh();
            let (mut a, mut b) = (lo, hi);
            for _ in 0..100 {
                let m = 0.5 * (a + b);
                if f(a).signum() == f(m).signum() {
                    a = m
                } else {
                    b = m
                }
            }
            0.5 * (a + b)
        };
        let want = [
            PI,
            clamped_pinned(PI + 0.1, 1.5 * PI - 1e-9),
            2.0 * PI,
            clamped_pinned(2.0 * PI + 0.1, 2.5 * PI - 1e-9),
            3.0 * PI,
            clamped_pinned(3.0 * PI + 0.1, 3.5 * PI - 1e-9),
        ];
        for (m, w) in modes.iter().zip(want) {
            assert!((m.beta_l() - w).abs() < 1e-8, "{} vs {w}", m.beta_l());
        }
        assert!((want[1] - 3.9266).abs() < 1e-4);
    }

    /// Three equal spans (Blevins, Formulas for Natural Frequency and Mode Shape, table of
    /// continuous beams on equal spans: λ = 3.142, 3.556, 4.297, 6.283, 6.707, 7.430), every
    /// mode orthogonal to the others, and each frequency equal to its shape's Rayleigh
    /// quotient EI∫φ''²/(m'∫φ²) computed by quadrature.
    #[test]
    fn three_spans_match_blevins_and_their_rayleigh_quotients() {
        let (ei, mp, l) = (7.25e10, 1941.7, 30.0);
        let modes = continuous_modes(3, l, ei, mp, 6);
        // As printed in the table (3 digits), so not the constants π and 2π.
        #[allow(clippy::approx_constant)]
        let blevins = [3.142, 3.556, 4.297, 6.283, 6.707, 7.430];
        for (m, b) in modes.iter().zip(blevins) {
            assert!((m.beta_l() - b).abs() < 1.5e-3, "{} vs {b}", m.beta_l());
        }
        let total = 3.0 * l;
        let n = 30_000;
        let h = total / n as f64;
        let integral = |f: &dyn Fn(f64) -> f64| -> f64 {
            (0..n).map(|j| f((j as f64 + 0.5) * h)).sum::<f64>() * h
        };
        for (i, a) in modes.iter().enumerate() {
            let num = integral(&|x| a.derivative(x, 2).powi(2));
            let den = integral(&|x| a.shape(x).powi(2));
            assert!((den / (total / 2.0) - 1.0).abs() < 1e-6, "{den}");
            let rayleigh = (ei * num / (mp * den)).sqrt();
            assert!(
                (rayleigh / a.omega_rad_s - 1.0).abs() < 1e-5,
                "{rayleigh} vs {}",
                a.omega_rad_s
            );
            // Zero deflection at every support, zero moment at the ends.
            for s in 0..=3 {
                assert!(a.shape(s as f64 * l - 1e-12 * (s as f64).signum()).abs() < 1e-7);
            }
            for b in modes.iter().skip(i + 1) {
                let o = integral(&|x| a.shape(x) * b.shape(x));
                assert!(o.abs() < 1e-5 * total, "modes {i}: {o}");
            }
        }
    }

    /// Frýba's closed-form response of an undamped simply supported beam to a constant force
    /// F moving at v (L. Frýba, Vibration of Solids and Structures under Moving Loads, ch. 1):
    /// w(x,t) = (2FL³/(π⁴EI)) Σ 1/(n²(n²−α²)) [sin(nΩt) − (α/n) sin(ω_n t)] sin(nπx/L),
    /// Ω = πv/L — summed here and compared with the exactly stepped modes.
    #[test]
    fn a_moving_force_matches_frybas_series() {
        let (ei, mp, l) = (7.25e10, 1941.7, 30.0);
        let n = 6;
        let modes = continuous_modes(1, l, ei, mp, n);
        let w1 = modes[0].omega_rad_s;
        let f = 1.0e5;
        for alpha in [0.05, 0.2, 0.5, 0.8, 1.2] {
            let v = alpha * w1 * l / PI;
            let r = moving_force(&modes, mp, 0.0, f, v, l / 2.0, 1e-5);
            assert!((r.alpha - alpha).abs() < 1e-9);
            let big_omega = PI * v / l;
            let mut max = 0.0f64;
            let t_end = l / v;
            let samples = 20_000;
            for i in 0..=samples {
                let t = t_end * i as f64 / samples as f64;
                let w: f64 = (1..=n)
                    .map(|k| {
                        let k = k as f64;
                        let wn = k * k * w1;
                        (1.0 / (k * k * (k * k - alpha * alpha)))
                            * ((k * big_omega * t).sin() - alpha / k * (wn * t).sin())
                            * (k * PI / 2.0).sin()
                    })
                    .sum::<f64>()
                    * 2.0
                    * f
                    * l.powi(3)
                    / (PI.powi(4) * ei);
                max = max.max(w);
            }
            // The series' maximum while the force is on the beam; after it leaves the
            // stepped response may still grow (α > 0.5), so compare with the on-beam part.
            let on_beam = moving_force_on_beam_max(&modes, mp, f, v, l);
            assert!(
                (on_beam / max - 1.0).abs() < 2e-3,
                "α {alpha}: stepped {on_beam} vs series {max}"
            );
            assert!(r.max_deflection_m >= on_beam * (1.0 - 1e-12));
            // The static deflection of the same six modes is within 0.2 % of FL³/48EI.
            let exact = f * l.powi(3) / (48.0 * ei);
            assert!((r.static_deflection_m / exact - 1.0).abs() < 2e-3);
        }
        // Slowly, the force is quasi-static.
        let slow = moving_force(&modes, mp, 0.0, f, 0.01 * w1 * l / PI, l / 2.0, 1e-4);
        assert!(
            (slow.amplification - 1.0).abs() < 0.02,
            "{}",
            slow.amplification
        );
    }

    fn moving_force_on_beam_max(modes: &[BeamMode], mp: f64, f: f64, v: f64, l: f64) -> f64 {
        let h = 1e-5;
        let steps: Vec<ModalStep> = modes
            .iter()
            .map(|m| ModalStep::new(m.omega_rad_s, 0.0, h))
            .collect();
        let (mut q, mut qd) = (vec![0.0; modes.len()], vec![0.0; modes.len()]);
        let mut max = 0.0f64;
        let mut k = 0;
        while (k as f64) * h * v <= l {
            let x = k as f64 * h * v;
            for (j, m) in modes.iter().enumerate() {
                steps[j].advance(&mut q[j], &mut qd[j], f * m.shape(x) / (mp * l / 2.0));
            }
            let w: f64 = q.iter().zip(modes).map(|(q, m)| q * m.shape(l / 2.0)).sum();
            max = max.max(w);
            k += 1;
        }
        max
    }

    /// The first mode keeps no free vibration after the force has left at α = 1/3 and 1/5
    /// (its residual amplitude ∝ |cos(π/(2α))|), and plenty at α = 1/4.
    #[test]
    fn no_residual_vibration_at_the_cancellation_speeds() {
        let (ei, mp, l) = (7.25e10, 1941.7, 30.0);
        let modes = continuous_modes(1, l, ei, mp, 1);
        let w1 = modes[0].omega_rad_s;
        let res = |alpha: f64| {
            let v = alpha * w1 * l / PI;
            moving_force(&modes, mp, 0.0, 1e5, v, l / 2.0, 2e-6).residual_m
        };
        let (r3, r4, r5) = (res(1.0 / 3.0), res(0.25), res(0.2));
        assert!(r3 < 2e-3 * r4 && r5 < 2e-3 * r4, "{r3} {r4} {r5}");
    }

    /// The exact modal step against a fine RK4 integration of the same oscillator.
    #[test]
    fn the_modal_step_is_exact() {
        let (w, z, h) = (67.0, 0.02, 1e-3);
        let s = ModalStep::new(w, z, h);
        let (mut q, mut qd) = (0.0, 0.3);
        let (mut y0, mut y1) = (0.0f64, 0.3f64);
        let p = 50.0;
        let f = |a: f64, b: f64| (b, p - 2.0 * z * w * b - w * w * a);
        for _ in 0..1000 {
            s.advance(&mut q, &mut qd, p);
            let hh = h / 100.0;
            for _ in 0..100 {
                let k1 = f(y0, y1);
                let k2 = f(y0 + hh / 2.0 * k1.0, y1 + hh / 2.0 * k1.1);
                let k3 = f(y0 + hh / 2.0 * k2.0, y1 + hh / 2.0 * k2.1);
                let k4 = f(y0 + hh * k3.0, y1 + hh * k3.1);
                y0 += hh / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
                y1 += hh / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
            }
        }
        assert!((q - y0).abs() < 1e-9 * (1.0 + y0.abs()), "{q} {y0}");
        assert!((qd - y1).abs() < 1e-7 * (1.0 + y1.abs()), "{qd} {y1}");
    }
}
