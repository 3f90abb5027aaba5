//! A vehicle at speed with n magnets over the modal guideway (`model.kind = "guideway"`;
//! docs/GUIDEWAY-MODEL.md has the equations and conventions).
//!
//! Vertical axis positive downward (MODEL.md). The car body heaves (z, at its centre of mass)
//! and pitches (θ, nose down positive); magnet j sits at a_j along the body (forward positive),
//! so its position below the design line is z_j = z + a_j θ and its place on the track
//! x_j(t) = x₀ + v t + a_j. Its gap is δ_j = z_j − r_j with the rail position under it
//! r_j = w(x_j) + p(x_j) (deflection plus irregularity). The magnets' attractions F_j act up
//! on the body and down on the rail:
//!
//! m z̈ = m g − Σ F_j,   J θ̈ = −Σ a_j F_j,
//! q̈_n + 2ζω_n q̇_n + ω_n² q_n = Σ_j F_j φ_n(ξ_j) / M_n   (per beam, per mode).
//!
//! Deflection is measured from the beam's line under its own weight (the rail is laid on the
//! loaded beam), so the beam's weight does not appear; the thesis's SDOF beam includes it, a
//! constant offset M_eq g / k_eq of w (and z) that leaves gap, current and force unchanged.
//!
//! The three step machines here ([`GuidewayTrack`], [`VehicleStep`]) are the guideway model's
//! track and plant nodes, driven one tick at a time with every coupling held over the tick.

mod feedforward;
mod lqr;
mod modules;
mod standing;
mod track;

pub use feedforward::*;
pub use lqr::*;
pub use modules::*;
pub use standing::*;
pub use track::*;

use crate::guideway::timoshenko::{self, Shear, TimoshenkoMode};
use crate::guideway::{continuous_modes, BeamMode, ModalStep};
use crate::irregularity::Profile;
use crate::params::Params;
use crate::scenario::{
    GuidewayLayout, GuidewaySection, InitialSection, VehicleKind, VehicleSection,
};

pub use crate::body::static_shares;

/// The vehicle of a guideway scenario: body, magnet stations and motion.
#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    /// What travels.
    pub kind: VehicleKind,
    /// Body mass m  [kg].
    pub mass_kg: f64,
    /// Pitch inertia J  [kg·m²]; 0 when every magnet sits at the centre of mass (no pitch).
    pub pitch_inertia_kg_m2: f64,
    /// Magnet positions a_j along the body, forward positive  [m].
    pub offsets_m: Vec<f64>,
    /// Static share of the weight per magnet  [N].
    pub loads_n: Vec<f64>,
    /// Speed v  [m/s].
    pub speed_m_s: f64,
    /// Centre of mass at t = 0  [m].
    pub entry_m: f64,
    /// Gravity  [m/s²].
    pub gravity_m_s2: f64,
    /// Sprung mass: stiffness per station  [N/m].
    pub suspension_stiffness_n_m: f64,
    /// Sprung mass: damping per station  [N·s/m].
    pub suspension_damping_n_s_m: f64,
    /// A vehicle as built: its magnet modules and secondary suspension (`mass_kg` and
    /// `pitch_inertia_kg_m2` are then the cabin's).
    pub modules: Option<Modules>,
    /// Magnet positions b_j across the body, toward the right rail positive [m]; empty when
    /// the body does not roll.
    pub lateral_m: Vec<f64>,
    /// Roll inertia I_x [kg·m²]; 0 when the body does not roll.
    pub roll_inertia_kg_m2: f64,
}

impl Vehicle {
    /// The vehicle that `[vehicle]` describes, under gravity `gravity_m_s2`, over spans of
    /// `span_m` (its default entry place depends on the span).
    pub fn new(v: &VehicleSection, gravity_m_s2: f64, span_m: f64) -> Self {
        let a = v.magnets_m.clone();
        let n = a.len() as f64;
        let weight = v.mass_kg * gravity_m_s2;
        let j_default = v.mass_kg * a.iter().map(|x| x * x).sum::<f64>() / n;
        let pitch = if a.iter().all(|&x| x == 0.0) {
            0.0
        } else {
            v.pitch_inertia_kg_m2.unwrap_or(j_default)
        };
        let entry = crate::body::entry_m(v.entry_m, v.speed_m_s, &a, span_m);
        let modules = v.modules.as_ref().and_then(|m| {
            let layout = crate::body::module_layout(
                &a,
                &m.centres_m,
                &m.supports_m,
                weight,
                m.mass_kg * gravity_m_s2,
            )
            .ok()?;
            let pitch = (0..m.centres_m.len())
                .map(|module| {
                    let local: Vec<f64> = (0..a.len())
                        .filter(|&j| layout.of_magnet[j] == module)
                        .map(|j| layout.local_m[j])
                        .collect();
                    if local.len() < 2 || local.iter().all(|&x| x == local[0]) {
                        0.0
                    } else {
                        m.pitch_inertia_kg_m2.unwrap_or(
                            m.mass_kg * local.iter().map(|x| x * x).sum::<f64>()
                                / local.len() as f64,
                        )
                    }
                })
                .collect();
            Some(Modules {
                layout,
                mass_kg: m.mass_kg,
                pitch_inertia_kg_m2: pitch,
                stiffness_n_m: m.stiffness_n_m,
                damping_n_s_m: m.damping_n_s_m,
            })
        });
        let (pitch, loads) = match &modules {
            None => (pitch, static_shares(&a, weight)),
            Some(m) => {
                let places: Vec<f64> = m.layout.supports.iter().map(|s| s.2).collect();
                let default =
                    v.mass_kg * places.iter().map(|x| x * x).sum::<f64>() / places.len() as f64;
                let cabin = if places.iter().all(|&x| x == places[0]) {
                    0.0
                } else {
                    v.pitch_inertia_kg_m2.unwrap_or(default)
                };
                (cabin, m.layout.magnet_loads_n.clone())
            }
        };
        let (lateral, roll) = if v.rolls() {
            let b = v.magnets_lateral_m.clone().unwrap_or_default();
            let default = v.mass_kg * b.iter().map(|x| x * x).sum::<f64>() / n;
            (b, v.roll_inertia_kg_m2.unwrap_or(default))
        } else {
            (Vec::new(), 0.0)
        };
        Self {
            lateral_m: lateral,
            roll_inertia_kg_m2: roll,
            kind: v.kind,
            mass_kg: v.mass_kg,
            pitch_inertia_kg_m2: pitch,
            loads_n: loads,
            offsets_m: a,
            speed_m_s: v.speed_m_s,
            entry_m: entry,
            gravity_m_s2,
            suspension_stiffness_n_m: v.suspension_stiffness_n_m,
            suspension_damping_n_s_m: v.suspension_damping_n_s_m,
            modules,
        }
    }

    /// Number of magnets n.
    pub fn magnets(&self) -> usize {
        self.offsets_m.len()
    }

    /// The body rolls (its magnets stand left and right of its centre).
    #[inline]
    pub fn rolls(&self) -> bool {
        self.roll_inertia_kg_m2 > 0.0
    }

    /// Roll acceleration φ̈ of the body under the magnet forces `forces` and the external roll
    /// moment `moment_n_m` (0 when it does not roll)  [rad/s²].
    pub fn roll_acc(&self, forces: &[f64], moment_n_m: f64) -> f64 {
        if !self.rolls() || self.kind == VehicleKind::MovingForce {
            return 0.0;
        }
        let m: f64 = forces.iter().zip(&self.lateral_m).map(|(f, b)| b * f).sum();
        (moment_n_m - m) / self.roll_inertia_kg_m2
    }

    /// Magnet j's place on the track at time t  [m].
    #[inline]
    pub fn x(&self, j: usize, t: f64) -> f64 {
        self.entry_m + self.speed_m_s * t + self.offsets_m[j]
    }

    /// When the last magnet passes the end of a track of `length_m`  [s] (`None` standing
    /// still).
    pub fn leaves_at_s(&self, length_m: f64) -> Option<f64> {
        crate::body::leaves_at_s(&self.offsets_m, self.entry_m, self.speed_m_s, length_m)
    }

    /// The thesis magnet of station j: `magnet` (the scenario's) carrying its share of the
    /// weight (its `mass_kg` is the share's mass, so its equilibrium current and voltage
    /// follow).
    pub fn magnet_params(&self, magnet: &Params, j: usize) -> Params {
        Params {
            mass_kg: self.loads_n[j] / self.gravity_m_s2,
            ..*magnet
        }
    }
}

/// Mode shapes of one beam of the guideway.
#[derive(Debug, Clone, PartialEq)]
enum Shapes {
    /// sin(nπξ/L), n = `numbers[i]` for mode i (1…N for Euler–Bernoulli spans; a
    /// Timoshenko span's second spectrum repeats numbers).
    Sine { span_m: f64, numbers: Vec<usize> },
    /// Continuous beam modes.
    Continuous(Vec<BeamMode>),
    /// Continuous Timoshenko beam modes.
    Timoshenko(Vec<TimoshenkoMode>),
}

/// The modes of the guideway's beams (every beam alike): frequencies, modal masses, shapes.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackModes {
    /// Circular frequency per mode  [rad/s].
    pub omega_rad_s: Vec<f64>,
    /// Modal mass per mode  [kg].
    pub modal_mass_kg: Vec<f64>,
    /// Modal damping ratio.
    pub damping_ratio: f64,
    /// Span length  [m].
    pub span_m: f64,
    /// Beam length (spans per beam × span)  [m].
    pub beam_m: f64,
    /// Number of beams.
    pub beams: usize,
    shapes: Shapes,
}

impl TrackModes {
    /// The guideway that `[guideway]` describes.
    pub fn new(g: &GuidewaySection) -> Self {
        let (ei, mpm) = g.beam();
        let mut t = Self::of_beam(g, ei, mpm, g.shear(), g.modes, g.damping_ratio);
        if let (Some(m1), Some(k1)) = (g.mode_mass_kg, g.mode_stiffness_n_m) {
            t.modal_mass_kg[0] = m1;
            t.omega_rad_s[0] = (k1 / m1).sqrt();
        }
        t
    }

    /// The spans' lateral bending (`guideway.lateral_modes` modes of the lateral EI, same
    /// supports and layout as the vertical; w positive toward the right rail). `None` with
    /// `lateral_modes = 0`.
    pub fn lateral(g: &GuidewaySection) -> Option<Self> {
        if g.lateral_modes == 0 {
            return None;
        }
        let (ei, mpm) = g.lateral_beam();
        Some(Self::of_beam(
            g,
            ei,
            mpm,
            g.lateral_shear(),
            g.lateral_modes,
            g.lateral_damping(),
        ))
    }

    fn of_beam(
        g: &GuidewaySection,
        ei: f64,
        mpm: f64,
        shear: Option<Shear>,
        modes: usize,
        zeta: f64,
    ) -> Self {
        let k = g.spans_per_beam();
        let beam_m = g.span_m * k as f64;
        let euler_mass = |n: usize| vec![mpm * beam_m / 2.0; n];
        let (omega, modal_mass, shapes) = match (g.layout, shear) {
            (
                GuidewayLayout::SimplySupported | GuidewayLayout::Periodic | GuidewayLayout::Bed,
                None,
            ) => (
                (1..=modes)
                    .map(|n| crate::guideway::simply_supported_omega(n, g.span_m, ei, mpm))
                    .collect::<Vec<_>>(),
                euler_mass(modes),
                Shapes::Sine {
                    span_m: g.span_m,
                    numbers: (1..=modes).collect(),
                },
            ),
            (
                GuidewayLayout::SimplySupported | GuidewayLayout::Periodic | GuidewayLayout::Bed,
                Some(sh),
            ) => {
                let m = timoshenko::simply_supported_modes(g.span_m, ei, mpm, &sh, modes);
                (
                    m.iter().map(|m| m.omega_rad_s).collect(),
                    m.iter().map(|m| m.modal_mass_kg).collect(),
                    Shapes::Sine {
                        span_m: g.span_m,
                        numbers: m.iter().map(|m| m.number).collect(),
                    },
                )
            }
            (GuidewayLayout::Continuous, None) => {
                let modes = continuous_modes(k, g.span_m, ei, mpm, modes);
                (
                    modes.iter().map(|m| m.omega_rad_s).collect(),
                    euler_mass(modes.len()),
                    Shapes::Continuous(modes),
                )
            }
            (GuidewayLayout::Continuous, Some(sh)) => {
                let modes = timoshenko::continuous_modes(k, g.span_m, ei, mpm, &sh, modes);
                (
                    modes.iter().map(|m| m.omega_rad_s).collect(),
                    modes.iter().map(|m| m.modal_mass_kg).collect(),
                    Shapes::Timoshenko(modes),
                )
            }
        };
        Self {
            modal_mass_kg: modal_mass,
            omega_rad_s: omega,
            damping_ratio: zeta,
            span_m: g.span_m,
            beam_m,
            beams: g.spans / k,
            shapes,
        }
    }

    /// Number of modes per beam.
    pub fn modes(&self) -> usize {
        self.omega_rad_s.len()
    }

    /// Track length  [m].
    pub fn length_m(&self) -> f64 {
        self.beam_m * self.beams as f64
    }

    /// The beam under track position x and the position ξ along it; `None` off the track.
    #[inline]
    pub fn locate(&self, x: f64) -> Option<(usize, f64)> {
        if !(0.0..=self.length_m()).contains(&x) {
            return None;
        }
        let b = ((x / self.beam_m).floor() as usize).min(self.beams - 1);
        Some((b, x - b as f64 * self.beam_m))
    }

    /// φ_n(ξ) and φ_n'(ξ) of every mode at ξ along a beam.
    #[inline]
    pub fn eval(&self, xi: f64, phi: &mut [f64], dphi: &mut [f64]) {
        match &self.shapes {
            Shapes::Sine { span_m, numbers } => {
                for (num, (p, d)) in numbers.iter().zip(phi.iter_mut().zip(dphi.iter_mut())) {
                    let kn = *num as f64 * std::f64::consts::PI / span_m;
                    let (s, c) = (kn * xi).sin_cos();
                    *p = s;
                    *d = kn * c;
                }
            }
            Shapes::Continuous(modes) => {
                for (m, (p, d)) in modes.iter().zip(phi.iter_mut().zip(dphi.iter_mut())) {
                    *p = m.derivative(xi, 0);
                    *d = m.derivative(xi, 1);
                }
            }
            Shapes::Timoshenko(modes) => {
                for (m, (p, d)) in modes.iter().zip(phi.iter_mut().zip(dphi.iter_mut())) {
                    let [w, dw, _, _] = m.at(xi);
                    *p = w;
                    *d = dw;
                }
            }
        }
    }

    /// Static deflection at track position `x_obs` under forces `(x, F)` standing still
    /// (the same modes)  [m].
    pub fn static_deflection(&self, loads: &[(f64, f64)], x_obs: f64) -> f64 {
        let n = self.modes();
        let (mut phi, mut dphi) = (vec![0.0; n], vec![0.0; n]);
        let Some((bo, xo)) = self.locate(x_obs) else {
            return 0.0;
        };
        self.eval(xo, &mut phi, &mut dphi);
        let at_obs = phi.clone();
        let mut w = 0.0;
        for &(x, f) in loads {
            let Some((b, xi)) = self.locate(x) else {
                continue;
            };
            if b != bo {
                continue;
            }
            self.eval(xi, &mut phi, &mut dphi);
            for m in 0..n {
                w += f * phi[m] * at_obs[m]
                    / (self.modal_mass_kg[m] * self.omega_rad_s[m] * self.omega_rad_s[m]);
            }
        }
        w
    }
}

/// The guideway's track node logic: every beam's modal state, advanced only where needed.
///
/// A beam that no magnet loads vibrates freely: its state is brought forward exactly (the
/// closed-form free damped vibration over any number of ticks) only when a magnet reaches it
/// or it is read, so a long track costs what its loaded beams cost.
#[derive(Debug, Clone)]
pub struct GuidewayTrack {
    /// The modes.
    pub modes: TrackModes,
    /// Modal displacements, beam-major  [m].
    q: Vec<f64>,
    /// Modal velocities  [m/s].
    qd: Vec<f64>,
    /// The tick each beam's state is at.
    at: Vec<u64>,
    /// Whether a beam has moved at all (a beam at rest needs no catching up).
    moved: Vec<bool>,
    /// The exact one-tick step of every mode.
    step: Vec<ModalStep>,
    h: f64,
    phi: Vec<f64>,
    dphi: Vec<f64>,
    load: Vec<f64>,
    loaded: Vec<usize>,
    /// The shapes at the last few places read or loaded (a tick reads the rail under each
    /// magnet, then loads the same places): [`ShapeCache`].
    cache: ShapeCache,
}

/// φ_n and φ_n' at the last `cap` places evaluated, keyed by the place's bits (a pure function
/// of the place, so never stale): the output and the advance of a tick evaluate the modes at
/// the same places, and a standing vehicle or the watched mid-span at the same place every tick.
#[derive(Debug, Clone)]
struct ShapeCache {
    keys: Vec<u64>,
    beam: Vec<usize>,
    phi: Vec<f64>,
    dphi: Vec<f64>,
    next: usize,
}

impl ShapeCache {
    fn new(cap: usize) -> Self {
        Self {
            keys: Vec::with_capacity(cap),
            beam: Vec::with_capacity(cap),
            phi: Vec::new(),
            dphi: Vec::new(),
            next: 0,
        }
    }

    /// The slot of place x (its beam there), evaluating the modes on a miss; `None` off the
    /// track.
    #[inline]
    fn slot(&mut self, modes: &TrackModes, x: f64) -> Option<(usize, usize)> {
        let key = x.to_bits();
        if let Some(i) = self.keys.iter().position(|&k| k == key) {
            return Some((i, self.beam[i]));
        }
        let (b, xi) = modes.locate(x)?;
        let n = modes.modes();
        let cap = self.keys.capacity().max(1);
        let i = if self.keys.len() < cap {
            self.keys.push(key);
            self.beam.push(b);
            self.phi.resize(self.keys.len() * n, 0.0);
            self.dphi.resize(self.keys.len() * n, 0.0);
            self.keys.len() - 1
        } else {
            let i = self.next;
            self.next = (self.next + 1) % cap;
            self.keys[i] = key;
            self.beam[i] = b;
            i
        };
        modes.eval(
            xi,
            &mut self.phi[i * n..(i + 1) * n],
            &mut self.dphi[i * n..(i + 1) * n],
        );
        Some((i, b))
    }
}

impl GuidewayTrack {
    /// The track of `modes` at rest in the static deflection under `v`'s static loads at
    /// t = 0 (magnets off the track load nothing), stepped exactly over ticks of `tick_s`.
    pub fn new(modes: TrackModes, v: &Vehicle, tick_s: f64) -> Self {
        let loads: Vec<(f64, f64)> = v
            .loads_n
            .iter()
            .enumerate()
            .map(|(j, &f)| (v.x(j, 0.0), f))
            .collect();
        Self::loaded(modes, &loads, tick_s)
    }

    /// The track of `modes` at rest in the static deflection under the forces `(x, F)` at
    /// t = 0 (none: straight), stepped exactly over ticks of `tick_s`.
    pub fn loaded(modes: TrackModes, loads: &[(f64, f64)], tick_s: f64) -> Self {
        let n = modes.modes();
        let beams = modes.beams;
        let h = tick_s;
        let step = (0..n)
            .map(|m| ModalStep::new(modes.omega_rad_s[m], modes.damping_ratio, h))
            .collect();
        let mut t = Self {
            q: vec![0.0; beams * n],
            qd: vec![0.0; beams * n],
            at: vec![0; beams],
            moved: vec![false; beams],
            step,
            h,
            phi: vec![0.0; n],
            dphi: vec![0.0; n],
            load: vec![0.0; beams.min(loads.len() + 1) * n],
            loaded: Vec::with_capacity(loads.len() + 1),
            // The magnets' places and the watched mid-span, with room to spare.
            cache: ShapeCache::new(2 * loads.len() + 4),
            modes,
        };
        for &(x, f) in loads {
            if let Some((b, xi)) = t.modes.locate(x) {
                t.modes.eval(xi, &mut t.phi, &mut t.dphi);
                for m in 0..n {
                    let w2 = t.modes.omega_rad_s[m] * t.modes.omega_rad_s[m];
                    t.q[b * n + m] += f * t.phi[m] / (t.modes.modal_mass_kg[m] * w2);
                }
                t.moved[b] = true;
            }
        }
        t
    }

    /// Room in the shape cache for `places` places read and loaded each tick (the magnets'
    /// and the watched mid-span; more only costs their evaluation every time).
    pub fn expecting(mut self, places: usize) -> Self {
        self.cache = ShapeCache::new(2 * places + 4);
        self
    }

    /// Brings beam b's state to tick k (free vibration since it was last loaded).
    fn catch_up(&mut self, b: usize, k: u64) {
        let from = self.at[b];
        if from >= k {
            return;
        }
        self.at[b] = k;
        if !self.moved[b] {
            return;
        }
        let n = self.modes.modes();
        let ticks = k - from;
        for m in 0..n {
            let i = b * n + m;
            if ticks == 1 {
                self.step[m].advance(&mut self.q[i], &mut self.qd[i], 0.0);
            } else {
                let st = ModalStep::new(
                    self.modes.omega_rad_s[m],
                    self.modes.damping_ratio,
                    ticks as f64 * self.h,
                );
                st.advance(&mut self.q[i], &mut self.qd[i], 0.0);
            }
        }
    }

    /// At tick k: (w, ∂w/∂t, ∂w/∂x) at track position x (zeros off the track).
    pub fn deflection(&mut self, k: u64, x: f64) -> (f64, f64, f64) {
        let Some((c, b)) = self.cache.slot(&self.modes, x) else {
            return (0.0, 0.0, 0.0);
        };
        self.catch_up(b, k);
        let n = self.modes.modes();
        let phi = &self.cache.phi[c * n..(c + 1) * n];
        let dphi = &self.cache.dphi[c * n..(c + 1) * n];
        let (mut w, mut wt, mut wx) = (0.0, 0.0, 0.0);
        for m in 0..n {
            let i = b * n + m;
            w += phi[m] * self.q[i];
            wt += phi[m] * self.qd[i];
            wx += dphi[m] * self.q[i];
        }
        (w, wt, wx)
    }

    /// Advances over [t_k, t_{k+1}] holding the forces `(x, F)` (F > 0 down on the rail) at
    /// their places of tick k. Beams that no force loads stay where they are (caught up when
    /// next needed).
    pub fn advance(&mut self, k: u64, loads: &[(f64, f64)]) {
        let n = self.modes.modes();
        self.loaded.clear();
        for &(x, f) in loads {
            let Some((c, b)) = self.cache.slot(&self.modes, x) else {
                continue;
            };
            let slot = match self.loaded.iter().position(|&l| l == b) {
                Some(s) => s,
                None => {
                    self.loaded.push(b);
                    let s = self.loaded.len() - 1;
                    if self.load.len() < (s + 1) * n {
                        self.load.resize((s + 1) * n, 0.0);
                    }
                    self.load[s * n..(s + 1) * n].fill(0.0);
                    s
                }
            };
            let phi = &self.cache.phi[c * n..(c + 1) * n];
            let load = &mut self.load[slot * n..(slot + 1) * n];
            for ((l, p), mm) in load.iter_mut().zip(phi).zip(&self.modes.modal_mass_kg) {
                *l += f * p / mm;
            }
        }
        for s in 0..self.loaded.len() {
            let b = self.loaded[s];
            self.catch_up(b, k);
            self.moved[b] = true;
            for m in 0..n {
                let i = b * n + m;
                self.step[m].advance(&mut self.q[i], &mut self.qd[i], self.load[s * n + m]);
            }
            self.at[b] = k + 1;
        }
    }

    /// How many beams have been touched so far (loaded or read; the rest never cost a thing).
    pub fn beams_touched(&self) -> usize {
        self.moved.iter().filter(|&&m| m).count()
    }
}

/// What the plant reads of the rail under magnet j at tick k.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RailSample {
    /// Rail position r = w + p under the magnet  [m].
    pub position_m: f64,
    /// Its rate along the magnet's path, ∂w/∂t + v ∂w/∂x + v p'  [m/s].
    pub rate_m_s: f64,
}

/// What magnet (or station) j does at tick k.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MagnetSample {
    /// Gap δ_j = z_j − r_j (for a sprung mass: the spring's compression from its static
    /// length)  [m].
    pub gap_m: f64,
    /// δ̇_j  [m/s].
    pub gap_rate_m_s: f64,
    /// Coil current  [A] (0 without a magnet).
    pub current_a: f64,
    /// z_j  [m].
    pub position_m: f64,
    /// ż_j  [m/s].
    pub velocity_m_s: f64,
    /// Force on the rail, downward  [N].
    pub force_n: f64,
}

/// The plant node's logic of the guideway model: the body (levitated or sprung) or the moving
/// forces. Moore: its outputs of tick k come from its state at t_k and the rail under each
/// magnet; it advances over the tick holding the voltages and the rail samples (RK4 with
/// `sim.substeps` steps).
#[derive(Debug, Clone)]
pub struct VehicleStep {
    /// The vehicle.
    pub vehicle: Vehicle,
    /// Each magnet's parameters (its share of the weight as its mass).
    pub magnets: Vec<Params>,
    /// Force switch on.
    pub force_switch: bool,
    /// RK4 steps per tick.
    pub substeps: u32,
    /// The body states ([`Vehicle::body_states`]: [z, ż, θ, θ̇] of the one body, or of the
    /// cabin then of each module), then i_1 … i_n when levitated (sprung: z from its static
    /// position).
    pub state: Vec<f64>,
    /// A levitated magnet's gap reached 0 inside a tick (at an RK4 stage or substep): it
    /// struck the rail there, even if the step then blew up (the force ~1/δ² explodes) to a
    /// gap past the limit or a non-finite one.
    pub touched_rail: bool,
    /// The external roll moment on the body, held over the tick (the guidance forces' h_g ΣF_y,
    /// `guidance.roll_height_m`)  [N·m].
    pub roll_moment_n_m: f64,
    k: [Vec<f64>; 4],
    tmp: Vec<f64>,
}

/// Index of the first current in [`VehicleStep::state`] of a one-body vehicle that does not
/// roll (in general [`Vehicle::body_states`]).
pub const CURRENTS: usize = 4;

/// Index of the roll φ in the body states of a rolling body (φ̇ after it).
pub const ROLL: usize = 4;

impl VehicleStep {
    /// The plant of vehicle `v` carried by magnets like `magnet` (each with its share of the
    /// weight), at the `[initial]` state `init` over the rail positions `rail` under the
    /// magnets at t = 0 (what the track publishes at tick 0).
    pub fn new(
        v: Vehicle,
        magnet: &Params,
        init: &InitialSection,
        force_switch: bool,
        substeps: u32,
        rail: &[f64],
    ) -> Self {
        let n = v.magnets();
        let magnets: Vec<Params> = (0..n).map(|j| v.magnet_params(magnet, j)).collect();
        let gap0 = init.gap_m.unwrap_or(magnet.target_gap_m);
        let levitated = v.kind == VehicleKind::Levitated;
        // The body's place that puts every magnet nearest its target (least squares in z, θ).
        let target: Vec<f64> = rail
            .iter()
            .map(|r| r + if levitated { gap0 } else { 0.0 })
            .collect();
        let mut state = v.fit_body(&target);
        let rate = init.gap_rate_m_s.unwrap_or(0.0);
        // The heave rate of every body (its roll is at rest).
        let bodies = 4 * (1 + v.modules.as_ref().map_or(0, Modules::count));
        for b in (0..bodies).step_by(4) {
            state[b + 1] = rate;
        }
        if levitated {
            state.extend(
                magnets
                    .iter()
                    .map(|p| init.current_a.unwrap_or(p.eq_current_a())),
            );
        }
        let len = state.len();
        Self {
            vehicle: v,
            magnets,
            force_switch,
            substeps,
            state,
            touched_rail: false,
            roll_moment_n_m: 0.0,
            k: std::array::from_fn(|_| vec![0.0; len]),
            tmp: vec![0.0; len],
        }
    }

    /// Magnet j at tick k over the rail sample under it.
    pub fn magnet(&self, j: usize, rail: &RailSample) -> MagnetSample {
        magnet_of(
            &self.vehicle,
            &self.magnets,
            self.force_switch,
            &self.state,
            j,
            rail,
        )
    }

    /// Heave and pitch accelerations at tick k (z̈, θ̈) of the body (of the cabin, on
    /// modules) from the forces of every magnet.
    pub fn accelerations(&self, forces: &[f64]) -> (f64, f64) {
        if self.vehicle.modules.is_some() {
            return self.vehicle.cabin_acc(&self.state, forces);
        }
        body_acc(&self.vehicle, forces)
    }

    /// Advances one tick of `h` seconds holding the voltages `u` and the rail samples.
    pub fn advance(&mut self, u: &[f64], rail: &[RailSample], h: f64) {
        let n = self.substeps.max(1);
        let dt = h / f64::from(n);
        let (v, mags, sw) = (&self.vehicle, &self.magnets, self.force_switch);
        let moment = self.roll_moment_n_m;
        let least = std::cell::Cell::new(f64::INFINITY);
        let f = |x: &[f64], dx: &mut [f64]| {
            let g = rhs(v, mags, sw, x, u, rail, moment, dx);
            if g < least.get() {
                least.set(g);
            }
        };
        for _ in 0..n {
            rk4(&f, &mut self.state, dt, &mut self.k, &mut self.tmp);
        }
        if self.vehicle.kind == VehicleKind::Levitated {
            let end = (0..self.vehicle.magnets())
                .map(|j| magnet_of(v, mags, sw, &self.state, j, &rail[j]).gap_m)
                .fold(f64::INFINITY, f64::min);
            self.touched_rail |= least.get() <= 0.0 || end <= 0.0;
        }
    }
}

/// (z, θ, φ) that best put z + a_j θ + b_j φ on `target_j` (θ = 0 without pitch; φ = 0
/// without `b`): least squares, the normal equations solved by Cholesky.
fn fit_heave_pitch_roll(a: &[f64], b: &[f64], target: &[f64], pitch: bool) -> (f64, f64, f64) {
    if b.is_empty() {
        let (z, th) = fit_heave_pitch(a, target, pitch);
        return (z, th, 0.0);
    }
    let cols: Vec<Vec<f64>> = if pitch {
        vec![vec![1.0; a.len()], a.to_vec(), b.to_vec()]
    } else {
        vec![vec![1.0; a.len()], b.to_vec()]
    };
    let k = cols.len();
    let n = nalgebra::DMatrix::from_fn(k, k, |r, c| {
        cols[r].iter().zip(&cols[c]).map(|(p, q)| p * q).sum()
    });
    let rhs = nalgebra::DVector::from_fn(k, |r, _| {
        cols[r].iter().zip(target).map(|(p, q)| p * q).sum()
    });
    let sol = n
        .cholesky()
        .map(|c| c.solve(&rhs))
        .unwrap_or_else(|| nalgebra::DVector::zeros(k));
    if pitch {
        (sol[0], sol[1], sol[2])
    } else {
        (sol[0], 0.0, sol[1])
    }
}

/// (z, θ) that best put z + a_j θ on `target_j` (θ = 0 without pitch).
fn fit_heave_pitch(a: &[f64], target: &[f64], pitch: bool) -> (f64, f64) {
    let n = a.len() as f64;
    let mean_t = target.iter().sum::<f64>() / n;
    if !pitch {
        return (mean_t, 0.0);
    }
    let mean_a = a.iter().sum::<f64>() / n;
    let (mut sat, mut saa) = (0.0, 0.0);
    for (ai, ti) in a.iter().zip(target) {
        sat += (ai - mean_a) * (ti - mean_t);
        saa += (ai - mean_a) * (ai - mean_a);
    }
    let theta = sat / saa;
    (mean_t - mean_a * theta, theta)
}

#[inline]
fn magnet_of(
    v: &Vehicle,
    mags: &[Params],
    sw: bool,
    x: &[f64],
    j: usize,
    rail: &RailSample,
) -> MagnetSample {
    let (zj, zdj) = v.magnet_motion(x, j);
    let gap = zj - rail.position_m;
    let gap_rate = zdj - rail.rate_m_s;
    match v.kind {
        VehicleKind::Levitated => {
            let i = x[v.body_states() + j];
            MagnetSample {
                gap_m: gap,
                gap_rate_m_s: gap_rate,
                current_a: i,
                position_m: zj,
                velocity_m_s: zdj,
                force_n: mags[j].force_n(gap, i, sw),
            }
        }
        VehicleKind::SprungMass => MagnetSample {
            gap_m: gap,
            gap_rate_m_s: gap_rate,
            current_a: 0.0,
            position_m: zj,
            velocity_m_s: zdj,
            force_n: v.loads_n[j]
                + v.suspension_stiffness_n_m * gap
                + v.suspension_damping_n_s_m * gap_rate,
        },
        VehicleKind::MovingForce => MagnetSample {
            force_n: v.loads_n[j],
            ..MagnetSample::default()
        },
    }
}

#[inline]
fn body_acc(v: &Vehicle, forces: &[f64]) -> (f64, f64) {
    if v.kind == VehicleKind::MovingForce {
        return (0.0, 0.0);
    }
    let total: f64 = forces.iter().sum();
    let zdd = v.gravity_m_s2 - total / v.mass_kg;
    let tdd = if v.pitch_inertia_kg_m2 > 0.0 {
        -forces
            .iter()
            .zip(&v.offsets_m)
            .map(|(f, a)| a * f)
            .sum::<f64>()
            / v.pitch_inertia_kg_m2
    } else {
        0.0
    };
    (zdd, tdd)
}

/// ẋ of the plant with voltages and rail samples held.
/// The body's and the coils' derivatives; returns the least magnet gap at `x` (∞ unless
/// levitated).
#[allow(clippy::too_many_arguments)]
fn rhs(
    v: &Vehicle,
    mags: &[Params],
    sw: bool,
    x: &[f64],
    u: &[f64],
    rail: &[RailSample],
    roll_moment_n_m: f64,
    dx: &mut [f64],
) -> f64 {
    dx.fill(0.0);
    if v.kind == VehicleKind::MovingForce {
        return f64::INFINITY;
    }
    if v.modules.is_some() {
        return built_rhs(v, mags, sw, x, u, rail, dx);
    }
    let (mut total, mut moment, mut roll) = (0.0, 0.0, 0.0);
    let mut least = f64::INFINITY;
    let currents = v.body_states();
    for j in 0..v.magnets() {
        let m = magnet_of(v, mags, sw, x, j, &rail[j]);
        if v.kind == VehicleKind::Levitated {
            least = least.min(m.gap_m);
        }
        total += m.force_n;
        moment += v.offsets_m[j] * m.force_n;
        if let Some(b) = v.lateral_m.get(j) {
            roll += b * m.force_n;
        }
        if v.kind == VehicleKind::Levitated {
            dx[currents + j] = crate::model::coil_di_dt(
                &mags[j],
                m.gap_m,
                m.gap_rate_m_s,
                m.current_a,
                u.get(j).copied().unwrap_or(0.0),
            );
        }
    }
    dx[0] = x[1];
    dx[1] = v.gravity_m_s2 - total / v.mass_kg;
    if v.pitch_inertia_kg_m2 > 0.0 {
        dx[2] = x[3];
        dx[3] = -moment / v.pitch_inertia_kg_m2;
    }
    if v.rolls() {
        dx[ROLL] = x[ROLL + 1];
        dx[ROLL + 1] = (roll_moment_n_m - roll) / v.roll_inertia_kg_m2;
    }
    least
}

/// [`rhs`] of a vehicle as built: magnets on modules, the cabin on its supports.
fn built_rhs(
    v: &Vehicle,
    mags: &[Params],
    sw: bool,
    x: &[f64],
    u: &[f64],
    rail: &[RailSample],
    dx: &mut [f64],
) -> f64 {
    let mut forces = [0.0; crate::scenario::MAX_MAGNETS];
    let mut least = f64::INFINITY;
    let currents = v.body_states();
    let n = v.magnets();
    for j in 0..n {
        let m = magnet_of(v, mags, sw, x, j, &rail[j]);
        forces[j] = m.force_n;
        if v.kind == VehicleKind::Levitated {
            least = least.min(m.gap_m);
            dx[currents + j] = crate::model::coil_di_dt(
                &mags[j],
                m.gap_m,
                m.gap_rate_m_s,
                m.current_a,
                u.get(j).copied().unwrap_or(0.0),
            );
        }
    }
    v.body_rhs(x, &forces[..n], dx);
    least
}

/// One classical RK4 step of a state vector in place (scratch buffers kept by the caller).
fn rk4<F: Fn(&[f64], &mut [f64])>(
    f: &F,
    x: &mut [f64],
    h: f64,
    k: &mut [Vec<f64>; 4],
    tmp: &mut [f64],
) {
    let n = x.len();
    f(x, &mut k[0]);
    for i in 0..n {
        tmp[i] = x[i] + 0.5 * h * k[0][i];
    }
    f(tmp, &mut k[1]);
    for i in 0..n {
        tmp[i] = x[i] + 0.5 * h * k[1][i];
    }
    f(tmp, &mut k[2]);
    for i in 0..n {
        tmp[i] = x[i] + h * k[2][i];
    }
    f(tmp, &mut k[3]);
    for i in 0..n {
        x[i] += h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
    }
}

/// The rail under magnet j at tick k: deflection from the track plus the irregularity.
pub fn rail_sample(w: (f64, f64, f64), profile: &Profile, x: f64, speed: f64) -> RailSample {
    let (w, wt, wx) = w;
    RailSample {
        position_m: w + profile.at(x),
        rate_m_s: wt + speed * wx + speed * profile.slope(x),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;

    fn scenario(o: &[&str]) -> Scenario {
        let mut v = vec!["model.kind=guideway".to_string()];
        v.extend(o.iter().map(|s| s.to_string()));
        Scenario::from_toml_str("", "t", &v).unwrap()
    }

    #[test]
    fn shares_carry_the_weight_without_a_moment() {
        for a in [
            vec![0.0],
            vec![-7.5, -2.5, 2.5, 7.5],
            vec![-3.0, 1.0, 9.0],
            vec![-1.0, 10.0],
        ] {
            let s = static_shares(&a, 1000.0);
            let sum: f64 = s.iter().sum();
            let m: f64 = s.iter().zip(&a).map(|(s, a)| s * a).sum();
            assert!(
                (sum - 1000.0).abs() < 1e-9 && m.abs() < 1e-9,
                "{a:?}: {s:?}"
            );
        }
        // Two magnets: the lever rule.
        let s = static_shares(&[-1.0, 3.0], 400.0);
        assert!((s[0] - 300.0).abs() < 1e-9 && (s[1] - 100.0).abs() < 1e-9);
    }

    /// The track's static start is a fixed point: with the static loads held, the modal state
    /// does not move, on a simply supported and on a continuous layout.
    #[test]
    fn the_static_start_is_at_rest_under_the_static_loads() {
        for layout in ["simply-supported", "continuous"] {
            let s = scenario(&[
                "vehicle.magnets_m=[-7.5, -2.5, 2.5, 7.5]",
                "vehicle.mass_kg=61200",
                "guideway.spans=4",
                &format!("guideway.layout={layout}"),
                "vehicle.entry_m=35",
            ]);
            let v = Vehicle::of(&s);
            let mut t = GuidewayTrack::from_scenario(&s);
            let loads: Vec<(f64, f64)> = (0..4).map(|j| (v.x(j, 0.0), v.loads_n[j])).collect();
            let w0: Vec<f64> = loads.iter().map(|l| t.deflection(0, l.0).0).collect();
            for k in 0..2000 {
                t.advance(k, &loads);
            }
            for (j, l) in loads.iter().enumerate() {
                let (w, wt, _) = t.deflection(2000, l.0);
                assert!((w - w0[j]).abs() < 1e-15 + 1e-9 * w0[j].abs(), "{layout}");
                assert!(wt.abs() < 1e-12, "{layout}: {wt}");
            }
            // The static deflection agrees with the independent sum over modes.
            let direct = t.modes.static_deflection(&loads, loads[1].0);
            assert!((direct - w0[1]).abs() < 1e-12 * direct.abs().max(1e-9));
        }
    }

    /// The coupled thesis scenario with `extra`, and the guideway scenario of one magnet on
    /// one mode with its SDOF beam's modal mass, stiffness and damping.
    fn coupled_and_one_mode(extra: &[&str]) -> (Scenario, Scenario) {
        let mut c: Vec<String> = extra.iter().map(|x| x.to_string()).collect();
        c.push("model.kind=coupled".into());
        let coupled = Scenario::from_toml_str("", "t", &c).unwrap();
        let mut g: Vec<String> = extra.iter().map(|x| x.to_string()).collect();
        g.extend([
            "model.kind=guideway".to_string(),
            "vehicle.magnets_m=[0]".into(),
            "guideway.modes=1".into(),
            format!("guideway.mode_mass_kg={}", coupled.track.mass_kg),
            format!(
                "guideway.mode_stiffness_n_m={}",
                coupled.track.stiffness_n_per_m
            ),
            format!("guideway.damping_ratio={}", coupled.track.damping_ratio),
        ]);
        let s = Scenario::from_toml_str("", "t", &g).unwrap();
        (coupled, s)
    }

    /// The standing loop of one magnet on one mode with the SDOF's modal mass and stiffness
    /// has the coupled model's eigenvalues (its analytic Jacobian, an independent
    /// computation), with PD and with PID, for the thesis values and others.
    #[test]
    fn one_magnet_standing_on_one_mode_has_the_coupled_eigenvalues() {
        for extra in [
            vec!["controller.kp=40000", "controller.kd=56000"],
            vec![
                "controller.kp=30000",
                "controller.kd=20000",
                "controller.ki=3000",
                "vehicle.mass_kg=9000",
                "track.mass_kg=3000",
                "track.stiffness_n_per_m=6e7",
                "track.damping_ratio=0.03",
            ],
        ] {
            let (coupled, s) = coupled_and_one_mode(&extra);
            let m = crate::model::Model::from_scenario(&coupled);
            let jac = m.jacobian(&m.equilibrium());
            let act = m.active();
            let a = nalgebra::DMatrix::from_fn(act.len(), act.len(), |r, k| jac[(act[r], act[k])]);
            let want = crate::linalg::eigenvalues(&a);
            let got = StandingLoop::of(&s).unwrap().eigenvalues().unwrap();
            assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
            for w in &want {
                let near = got
                    .iter()
                    .map(|x| (x - w).norm() / w.norm().max(1.0))
                    .fold(f64::INFINITY, f64::min);
                assert!(near < 1e-5, "{w} not among {got:?}");
            }
        }
    }

    /// The delay margin of the standing loop (a frequency sweep of the multi-input loop
    /// G(jω) = K (jωI − A₀)⁻¹ B) for one magnet on one mode with the SDOF's modal mass and
    /// stiffness is the coupled model's exact margin on the controller output (the roots of
    /// |p(jω)|² = |n(jω)|² of its quasi-polynomial, an independent method), with PD and PID.
    #[test]
    fn one_magnet_on_one_mode_has_the_coupled_delay_margin() {
        for extra in [
            vec!["controller.kp=40000", "controller.kd=56000"],
            vec![
                "controller.kp=30000",
                "controller.kd=42000",
                "controller.ki=3000",
                "vehicle.mass_kg=9000",
                "track.mass_kg=3000",
                "track.stiffness_n_per_m=6e7",
                "track.damping_ratio=0.03",
            ],
        ] {
            let (coupled, s) = coupled_and_one_mode(&extra);
            let m = crate::model::Model::from_scenario(&coupled);
            let lin = crate::analysis::Linear::of(&m);
            let g = crate::analysis::Gains {
                kp: coupled.controller.kp,
                kd: coupled.controller.kd,
                ki: coupled.controller.ki,
            };
            let want = crate::delay::DelayedLoop::new(&lin, g, crate::delay::Placement::Output)
                .unwrap()
                .margin()
                .unwrap();
            let got = StandingLoop::of(&s)
                .unwrap()
                .delay_margin()
                .unwrap()
                .unwrap();
            let tau = want.delay_margin_s.unwrap();
            assert!(
                (got.delay_s - tau).abs() < 1e-4 * tau,
                "{extra:?}: {} s vs the coupled model's {tau} s",
                got.delay_s
            );
            let w = want.crossover_rad_s.unwrap();
            assert!((got.crossover_rad_s - w).abs() < 1e-4 * w);
        }
    }

    /// A beam left alone for many ticks and caught up in one exact step is where a beam
    /// stepped tick by tick is.
    #[test]
    fn a_lazy_beam_catches_up_exactly() {
        let s = scenario(&[
            "guideway.spans=3",
            "vehicle.speed_m_s=0",
            "vehicle.entry_m=15",
        ]);
        let v = Vehicle::of(&s);
        let mut lazy = GuidewayTrack::from_scenario(&s);
        let mut eager = GuidewayTrack::from_scenario(&s);
        // Excite the first beam for a while, then let both vibrate freely.
        let load = [(v.x(0, 0.0), 3.0 * v.loads_n[0])];
        for k in 0..300 {
            lazy.advance(k, &load);
            eager.advance(k, &load);
        }
        for k in 300..5000 {
            eager.deflection(k, 15.0);
            eager.advance(k, &[]);
        }
        let a = lazy.deflection(5000, 12.0);
        let b = eager.deflection(5000, 12.0);
        assert!(
            (a.0 - b.0).abs() < 1e-12 * b.0.abs().max(1e-6),
            "{a:?} {b:?}"
        );
        assert!(
            (a.1 - b.1).abs() < 1e-9 * b.1.abs().max(1e-6),
            "{a:?} {b:?}"
        );
        assert_eq!(lazy.beams_touched(), 1);
    }
}
