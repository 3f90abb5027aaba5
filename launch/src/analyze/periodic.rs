//! `emslev analyze periodic`: the guideway as an infinite line on periodic supports, and the
//! summary of it that `analyze guideway` prints.

use super::*;
use emslev_cosim::guideway::periodic::{Band, Critical, PeriodicLine, Support};
use std::f64::consts::TAU;

/// βL above which the transfer matrix's traces lose their digits (cosh βL ≈ 5e12).
const MAX_BETA_L: f64 = 30.0;
/// The default top of the scan: the rigid line's third band ends at βL = 10.9956.
const DEFAULT_BETA_L: f64 = 11.5;
/// Rows of the dispersion CSV.
const CSV_ROWS: usize = 2000;
/// Harmonics of v/L set against the bands.
const PASSING_HARMONICS: usize = 3;

/// The bands and critical speeds of the scenario's periodic line up to `max_rad_s`.
pub(super) struct PeriodicSummary {
    pub line: PeriodicLine,
    pub bands: Vec<Band>,
    pub critical: Vec<Critical>,
}

impl PeriodicSummary {
    pub fn of(s: &Scenario, max_rad_s: Option<f64>, harmonics: usize) -> Self {
        let line = s.guideway.periodic_line();
        let max = max_rad_s.unwrap_or_else(|| line.omega(DEFAULT_BETA_L));
        Self {
            bands: line.bands(max),
            critical: line.critical_speeds(max, harmonics),
            line,
        }
    }

    pub fn supports(&self) -> String {
        match self.line.support {
            Support::Rigid => "rigid point supports".to_string(),
            Support::Pillar {
                stiffness_n_m,
                damping_n_s_m,
            } => format!("pillars of {stiffness_n_m:.4e} N/m, {damping_n_s_m:.4e} N·s/m"),
        }
    }

    /// The least attenuation per span at a band's centre (pillar damping) [neper].
    fn attenuation(&self, b: &Band) -> f64 {
        self.line
            .propagation(0.5 * (b.lo_rad_s + b.hi_rad_s))
            .iter()
            .map(|m| m.im)
            .fold(f64::INFINITY, f64::min)
    }

    pub fn json(&self) -> Value {
        json!({
            "span_m": self.line.span_m,
            "support": self.line.support,
            "bands": self.bands.iter().map(|b| json!({
                "lo_hz": b.lo_hz(),
                "hi_hz": b.hi_hz(),
                "attenuation_np_per_span": self.attenuation(b),
            })).collect::<Vec<_>>(),
            "critical_speeds": self.critical,
        })
    }

    /// The bands and the `speeds` fastest critical speeds as text.
    pub fn text(&self, speeds: usize) -> String {
        let mut t = format!(
            "periodic line (spans {} m on {}): pass bands",
            self.line.span_m,
            self.supports()
        );
        for (i, b) in self.bands.iter().enumerate() {
            t += &format!("  {}: {:.3}–{:.3} Hz", i + 1, b.lo_hz(), b.hi_hz());
        }
        t += "\n  critical speeds of a moving load over the first band (load line ω = v(2πn ± μ)/L tangent to it; analyze periodic lists all):";
        for c in self.critical.iter().filter(|c| c.band == 0).take(speeds) {
            t += &format!(
                "  {:.1} m/s ({:.0} km/h, n = {}{})",
                c.speed_m_s,
                c.speed_m_s * 3.6,
                c.harmonic,
                if c.sign > 0 { "+" } else { "−" }
            );
        }
        if self.critical.is_empty() {
            t += "  none below the scan's top";
        }
        t + "\n"
    }
}

/// `emslev analyze periodic`.
pub(super) fn periodic(
    s: &Scenario,
    json_mode: bool,
    max_hz: Option<f64>,
    harmonics: usize,
    speeds: GridRange,
    csv: Option<OutFile>,
) -> Result<()> {
    let line = s.guideway.periodic_line();
    let top = line.omega(MAX_BETA_L);
    if let Some(f) = max_hz {
        if !(f.is_finite() && f > 0.0) {
            return Err(usage(format!("--max-hz {f}: must be positive")));
        }
        if f * TAU > top {
            return Err(usage(format!(
                "--max-hz {f}: above βL = {MAX_BETA_L} ({:.1} Hz for these spans) the transfer matrix loses its digits",
                top / TAU
            )));
        }
    }
    if harmonics > 20 {
        return Err(usage(format!("--harmonics {harmonics}: at most 20")));
    }
    let v: Vec<f64> = (0..speeds.n).map(|i| speeds.at(i) / 3.6).collect();
    if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
        return Err(usage(format!(
            "--speed-kmh: every speed must be positive (got {} km/h)",
            x * 3.6
        )));
    }
    if v.len() > 10_000 {
        return Err(usage("--speed-kmh: at most 10000 speeds"));
    }
    let sum = PeriodicSummary::of(s, max_hz.map(|f| f * TAU), harmonics);
    let max = max_hz.map_or_else(|| line.omega(DEFAULT_BETA_L), |f| f * TAU);
    if let Some(w) = create_out(csv.as_ref(), "--csv")? {
        let mut t = Table::new(
            w,
            &[
                "frequency_hz",
                "mu1_over_pi",
                "attenuation1_np",
                "mu2_over_pi",
                "attenuation2_np",
            ],
        )?;
        for i in 1..=CSV_ROWS {
            let om = max * i as f64 / CSV_ROWS as f64;
            let p = line.propagation(om);
            let at = |j: usize| {
                p.get(j).map_or((f64::NAN, f64::NAN), |m| {
                    (m.re / std::f64::consts::PI, m.im)
                })
            };
            let ((m1, a1), (m2, a2)) = (at(0), at(1));
            t.row([om / TAU, m1, a1, m2, a2])?;
        }
        t.into_inner()?.finish().map_err(file_err)?;
    }
    // Per speed: v/L and its harmonics against the bands.
    let passing: Vec<(f64, Vec<Option<usize>>)> = v
        .iter()
        .map(|&x| {
            let fp = x / line.span_m;
            let bands = (1..=PASSING_HARMONICS)
                .map(|j| PeriodicLine::band_of(&sum.bands, TAU * fp * j as f64))
                .collect();
            (fp, bands)
        })
        .collect();
    let fastest = sum.critical.iter().map(|c| c.speed_m_s).reduce(f64::max);
    let value = json!({
        "line": sum.json(),
        "bending_stiffness_n_m2": line.ei,
        "mass_per_m_kg": line.mass_per_m,
        "max_hz": max / TAU,
        "speeds": v.iter().zip(&passing).map(|(x, (fp, b))| json!({
            "speed_m_s": x,
            "support_passing_hz": fp,
            "harmonic_bands": b.iter().map(|b| b.map(|b| b + 1)).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    });
    print(json_mode, &value, || {
        let mut t = format!(
            "infinite line on periodic supports: EI {:.5e} N·m², m' {:.2} kg/m, every {} m on {}\n",
            line.ei,
            line.mass_per_m,
            line.span_m,
            sum.supports()
        );
        t += &format!(
            "pass bands below {:.1} Hz (waves travel; between them they die out span by span):\n",
            max / TAU
        );
        for (i, b) in sum.bands.iter().enumerate() {
            t += &format!(
                "  band {}: {:>9.3} – {:>9.3} Hz{}\n",
                i + 1,
                b.lo_hz(),
                b.hi_hz(),
                match line.support {
                    Support::Pillar { damping_n_s_m, .. } if damping_n_s_m > 0.0 => format!(
                        "  (least attenuation at its centre {:.4} Np per span)",
                        sum.attenuation(b)
                    ),
                    _ => String::new(),
                }
            );
        }
        t += &format!(
            "critical speeds of a moving load (the load line ω = v(2πn ± μ)/L tangent to a band, n ≤ {harmonics}):\n"
        );
        for c in &sum.critical {
            t += &format!(
                "  {:>9.2} m/s ({:>6.0} km/h)  band {}, branch 2π·{} {} μ, wave at {:.3} Hz, μ = {:.4}π\n",
                c.speed_m_s,
                c.speed_m_s * 3.6,
                c.band + 1,
                c.harmonic,
                if c.sign > 0 { "+" } else { "−" },
                c.frequency_hz,
                c.mu / std::f64::consts::PI
            );
        }
        if sum.critical.is_empty() {
            t += "  none below the scan's top (raise --max-hz)\n";
        }
        t += "support-passing frequency v/L and its harmonics (band it lies in, or stop):\n  speed km/h     v/L Hz";
        for j in 1..=PASSING_HARMONICS {
            t += &format!("  {j}·v/L");
        }
        t += "\n";
        for (x, (fp, b)) in v.iter().zip(&passing) {
            t += &format!("  {:>10.1} {:>10.3}", x * 3.6, fp);
            for b in b {
                t += &match b {
                    Some(b) => format!("  band {}", b + 1),
                    None => "   stop ".to_string(),
                };
            }
            if fastest.is_some_and(|f| *x > f) {
                t += "  (above every critical speed listed)";
            }
            t += "\n";
        }
        t
    })
}
