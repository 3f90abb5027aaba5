//! The guideway under the vehicle as the track node steps it: modal spans
//! ([`GuidewayTrack`]) or an endless line's moving window ([`LineTrack`],
//! `guideway.layout = "periodic"` or `"bed"`). Both read the rail at a place of tick k and
//! advance over the tick holding the magnets' forces at their places of tick k.

use super::{GuidewayTrack, TrackModes, Vehicle};
use crate::guideway::line::LineTrack;
use crate::scenario::GuidewaySection;

/// The track of the guideway model.
// One per run; the modal spans, on every tick's hot path, stay unboxed.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Track {
    /// Modal spans.
    Modal(GuidewayTrack),
    /// The moving window of an endless line.
    Line(Box<LineTrack>),
}

impl Track {
    /// The track of `[guideway]` at rest in the static deflection under `v`'s static loads at
    /// t = 0, stepped over ticks of `tick_s`.
    pub fn new(g: &GuidewaySection, v: &Vehicle, tick_s: f64) -> Self {
        let Some((line, window)) = g.line() else {
            return Self::Modal(GuidewayTrack::new(TrackModes::new(g), v, tick_s));
        };
        let loads: Vec<(f64, f64)> = v
            .loads_n
            .iter()
            .enumerate()
            .map(|(j, &f)| (v.x(j, 0.0), f))
            .collect();
        // Validation built this window already: it cannot fail here.
        let mut t = LineTrack::new(line, window, tick_s, centre(&loads))
            .unwrap_or_else(|e| panic!("guideway window (validated): {e}"));
        t.settle(&loads)
            .unwrap_or_else(|e| panic!("guideway window (validated): {e}"));
        Self::Line(Box::new(t))
    }

    /// At tick k: (w, ∂w/∂t, ∂w/∂x) at track position x.
    #[inline]
    pub fn deflection(&mut self, k: u64, x: f64) -> (f64, f64, f64) {
        match self {
            Self::Modal(t) => t.deflection(k, x),
            Self::Line(t) => t.deflection(x),
        }
    }

    /// Advances over [t_k, t_{k+1}] holding the forces `(x, F)` (F > 0 down) at their places
    /// of tick k; the window first moves on to the loads' centre.
    pub fn advance(&mut self, k: u64, loads: &[(f64, f64)]) {
        match self {
            Self::Modal(t) => t.advance(k, loads),
            Self::Line(t) => {
                if !loads.is_empty() {
                    t.follow(centre(loads));
                }
                t.advance(loads);
            }
        }
    }

    /// The modal spans (`None` for a line).
    pub fn modal(&self) -> Option<&GuidewayTrack> {
        match self {
            Self::Modal(t) => Some(t),
            Self::Line(_) => None,
        }
    }

    /// The line's window (`None` for modal spans).
    pub fn line(&self) -> Option<&LineTrack> {
        match self {
            Self::Modal(_) => None,
            Self::Line(t) => Some(t),
        }
    }
}

/// The loads' mean place.
fn centre(loads: &[(f64, f64)]) -> f64 {
    loads.iter().map(|l| l.0).sum::<f64>() / loads.len().max(1) as f64
}
