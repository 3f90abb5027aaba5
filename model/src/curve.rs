//! The line's horizontal alignment (docs/LATERAL-MODEL.md, "Through a curve"): straight track,
//! an entry transition (a clothoid: curvature rising linearly with distance, the cant with it),
//! a circular arc of radius R at full cant, an exit transition back to straight.
//!
//! Position s along the line [m]; the curve starts at `entry_m`. Curvature κ(s) [1/m] and
//! cant θ(s) [rad] are piecewise linear; the unbalanced lateral force on a body of mass m at
//! speed v is m (v² κ cos θ − g sin θ), outward.

/// A horizontal curve with clothoid transitions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Curve {
    /// Where the entry transition starts [m].
    pub entry_m: f64,
    /// The whole curve's length, both transitions and the arc [m].
    pub length_m: f64,
    /// Each transition's length [m] (0: curvature and cant step at the arc's ends).
    pub transition_m: f64,
    /// The arc's radius R [m].
    pub radius_m: f64,
    /// The arc's cant θ [rad].
    pub cant_rad: f64,
}

impl Curve {
    /// What is wrong with the geometry, by key ("curve.KEY"), if anything.
    pub fn check(&self) -> Result<(), (&'static str, f64, &'static str)> {
        let finite = [
            ("curve.entry_m", self.entry_m),
            ("curve.length_m", self.length_m),
            ("curve.transition_m", self.transition_m),
            ("curve.radius_m", self.radius_m),
            ("curve.cant_rad", self.cant_rad),
        ];
        for (k, v) in finite {
            if !v.is_finite() {
                return Err((k, v, "must be a finite number"));
            }
        }
        if self.radius_m <= 0.0 {
            return Err((
                "curve.radius_m",
                self.radius_m,
                "a curve's radius must be greater than zero",
            ));
        }
        if self.length_m <= 0.0 {
            return Err(("curve.length_m", self.length_m, "must be greater than zero"));
        }
        if self.entry_m < 0.0 {
            return Err((
                "curve.entry_m",
                self.entry_m,
                "the curve starts on the line (0 or more)",
            ));
        }
        if self.transition_m < 0.0 {
            return Err((
                "curve.transition_m",
                self.transition_m,
                "must not be negative",
            ));
        }
        if 2.0 * self.transition_m > self.length_m {
            return Err((
                "curve.transition_m",
                self.transition_m,
                "the two transitions are longer than the curve (curve.length_m includes both)",
            ));
        }
        if self.cant_rad.abs() >= std::f64::consts::FRAC_PI_4 {
            return Err(("curve.cant_rad", self.cant_rad, "a cant is below π/4 (45°)"));
        }
        Ok(())
    }

    /// The share of the arc's curvature (and cant) at position s: 0 on straight track, rising
    /// linearly over the entry transition to 1 on the arc, falling over the exit transition.
    pub fn share(&self, s: f64) -> f64 {
        let x = s - self.entry_m;
        let (l, t) = (self.length_m, self.transition_m);
        if x <= 0.0 || x >= l {
            0.0
        } else if x < t {
            x / t
        } else if x > l - t {
            (l - x) / t
        } else {
            1.0
        }
    }

    /// Curvature κ(s) [1/m].
    pub fn curvature(&self, s: f64) -> f64 {
        self.share(s) / self.radius_m
    }

    /// Cant θ(s) [rad].
    pub fn cant(&self, s: f64) -> f64 {
        self.share(s) * self.cant_rad
    }

    /// The unbalanced lateral acceleration of the track at s for speed v:
    /// v² κ cos θ − g sin θ [m/s²] (what a body held to the track feels, outward).
    pub fn track_acc(&self, s: f64, speed_m_s: f64, g: f64) -> f64 {
        let th = self.cant(s);
        speed_m_s * speed_m_s * self.curvature(s) * th.cos() - g * th.sin()
    }

    /// The versine: how far the line at s + x lies from its tangent at s, toward the curve's
    /// inside, ∫₀ˣ (x − u) κ(s + u) du [m] (small angles; x < 0 behind s), and its rate along
    /// the line at fixed x, ∂/∂s = ∫₀ˣ κ'(s + u)(x − u) du = θ(s + x) − θ(s) − x κ(s) [1/m·m]:
    /// multiply by v for a body moving at v. Exact for the piecewise-linear κ (its ramps'
    /// integrals in closed form, each taken locally so that nothing large cancels).
    pub fn versine(&self, s: f64, x: f64) -> (f64, f64) {
        let (e, l, t) = (self.entry_m, self.length_m, self.transition_m);
        // κ R as a sum of ramps c (z − k)₊ (or steps c H(z − k) without transitions); for
        // each, with a = s − k: ∫₀ˣ (x − u) f(a + u) du and ∫₀ˣ f'(a + u)(x − u) du.
        let ramp = |a: f64| -> (f64, f64) {
            let b = a + x;
            if a >= 0.0 && b >= 0.0 {
                (a * x * x / 2.0 + x * x * x / 6.0, x * x / 2.0)
            } else if a <= 0.0 && b <= 0.0 {
                (0.0, 0.0)
            } else {
                let p = |z: f64| z.max(0.0);
                let g2 = |z: f64| p(z).powi(3) / 6.0;
                let g1 = |z: f64| p(z).powi(2) / 2.0;
                (g2(b) - g2(a) - x * g1(a), g1(b) - g1(a) - x * p(a))
            }
        };
        let step = |a: f64| -> (f64, f64) {
            let b = a + x;
            if a >= 0.0 && b >= 0.0 {
                (x * x / 2.0, 0.0)
            } else if a <= 0.0 && b <= 0.0 {
                (0.0, 0.0)
            } else {
                let p = |z: f64| z.max(0.0);
                let h1 = |z: f64| if z > 0.0 { 1.0 } else { 0.0 };
                (
                    p(b).powi(2) / 2.0 - p(a).powi(2) / 2.0 - x * p(a),
                    p(b) - p(a) - x * h1(a),
                )
            }
        };
        let terms: Vec<(f64, f64)> = if t > 0.0 {
            vec![
                (e, 1.0 / t),
                (e + t, -1.0 / t),
                (e + l - t, -1.0 / t),
                (e + l, 1.0 / t),
            ]
        } else {
            vec![(e, 1.0), (e + l, -1.0)]
        };
        let (mut d, mut r) = (0.0, 0.0);
        for (k, c) in terms {
            let (a, b) = if t > 0.0 { ramp(s - k) } else { step(s - k) };
            d += c * a;
            r += c * b;
        }
        (d / self.radius_m, r / self.radius_m)
    }

    /// dκ/ds at s [1/m²] (0 on the arc and the straights; a step has none: its jump is in
    /// [`Self::versine`]).
    pub fn curvature_slope(&self, s: f64) -> f64 {
        let x = s - self.entry_m;
        let (l, t) = (self.length_m, self.transition_m);
        if t <= 0.0 || x <= 0.0 || x >= l {
            0.0
        } else if x < t {
            1.0 / (t * self.radius_m)
        } else if x > l - t {
            -1.0 / (t * self.radius_m)
        } else {
            0.0
        }
    }

    /// Where the line of the run ends: the curve and as much straight track after it as before.
    pub fn end_m(&self) -> f64 {
        2.0 * self.entry_m + self.length_m
    }
}
