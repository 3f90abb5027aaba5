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

    /// Where the line of the run ends: the curve and as much straight track after it as before.
    pub fn end_m(&self) -> f64 {
        2.0 * self.entry_m + self.length_m
    }
}
