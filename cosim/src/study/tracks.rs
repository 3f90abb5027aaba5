//! `study tracks`: the same vehicle at the same speeds over each track model of the thesis's
//! §10.2 list (docs/GUIDEWAY-MODEL.md, "Which track model"): the thesis's SDOF beam as one mode
//! per span, simply supported and continuous Euler–Bernoulli spans, continuous Timoshenko
//! spans, the endless line on periodic supports, and (with a bed given) the line on its bed.

use super::StudyError;
use crate::scenario::{GuidewayLayout, GuidewayTheory, Scenario};

/// One track model of the comparison: its name and the scenario that runs it.
#[derive(Debug, Clone)]
pub struct TrackModel {
    /// Short name (the table's and the CSV's).
    pub name: &'static str,
    /// What it is.
    pub what: String,
    /// The scenario over it.
    pub scenario: Scenario,
}

/// The track models of the comparison for a guideway scenario: its section, span, vehicle,
/// controllers and rail, each over another track (the scenario's own layout and theory are
/// replaced; its `modes` per span kept).
pub fn track_models(s: &Scenario) -> Result<Vec<TrackModel>, StudyError> {
    let g = &s.guideway;
    let (ei, mp) = g.beam();
    let l = g.span_m;
    let base = |layout: GuidewayLayout, theory: GuidewayTheory| {
        let mut t = s.clone();
        t.guideway.layout = layout;
        t.guideway.theory = theory;
        t.guideway.mode_mass_kg = None;
        t.guideway.mode_stiffness_n_m = None;
        t.guideway.element_m = None;
        t.guideway.window_m = None;
        t.guideway.spans_per_beam = g.spans_per_beam.max(2);
        t
    };
    let mut out = Vec::new();
    // The thesis's SDOF beam (§3.1, eq. 3.1): one mode per span of stiffness 48EI/L³ and mass
    // m' × 1 m.
    let mut sdof = base(
        GuidewayLayout::SimplySupported,
        GuidewayTheory::EulerBernoulli,
    );
    sdof.guideway.modes = 1;
    sdof.guideway.mode_mass_kg = Some(mp);
    sdof.guideway.mode_stiffness_n_m = Some(48.0 * ei / l.powi(3));
    out.push(TrackModel {
        name: "sdof",
        what: format!(
            "the thesis's SDOF beam: one mode per span, 48EI/L³ = {:.4e} N/m on m'·1 m = {mp:.1} kg ({:.2} Hz)",
            48.0 * ei / l.powi(3),
            (48.0 * ei / l.powi(3) / mp).sqrt() / std::f64::consts::TAU
        ),
        scenario: sdof,
    });
    out.push(TrackModel {
        name: "simple-eb",
        what: format!(
            "simply supported Euler–Bernoulli spans, {} modes each",
            g.modes
        ),
        scenario: base(
            GuidewayLayout::SimplySupported,
            GuidewayTheory::EulerBernoulli,
        ),
    });
    let k = g.spans_per_beam.max(2);
    out.push(TrackModel {
        name: "continuous-eb",
        what: format!(
            "continuous Euler–Bernoulli beams of {k} spans, {} modes per span",
            g.modes
        ),
        scenario: base(GuidewayLayout::Continuous, GuidewayTheory::EulerBernoulli),
    });
    let tim = base(GuidewayLayout::Continuous, GuidewayTheory::Timoshenko);
    if tim.guideway.shear().is_some() {
        out.push(TrackModel {
            name: "continuous-timoshenko",
            what: format!(
                "continuous Timoshenko beams of {k} spans, {} modes per span",
                g.modes
            ),
            scenario: tim,
        });
    }
    let line = base(GuidewayLayout::Periodic, GuidewayTheory::EulerBernoulli);
    out.push(TrackModel {
        name: "periodic-line",
        what: match g.pillar_stiffness_n_m {
            None => "the endless line on rigid supports (moving window)".to_string(),
            Some(k) => format!("the endless line on pillars of {k:.3e} N/m (moving window)"),
        },
        scenario: line,
    });
    if g.bed_stiffness_n_m2.is_some() {
        out.push(TrackModel {
            name: "bed-line",
            what: "the endless line on the Kelvin bed (moving window)".to_string(),
            scenario: base(GuidewayLayout::Bed, GuidewayTheory::EulerBernoulli),
        });
    }
    for m in &out {
        m.scenario
            .validate()
            .map_err(|e| StudyError::Setup(format!("the {} track: {e}", m.name)))?;
    }
    Ok(out)
}
