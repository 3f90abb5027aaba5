//! Studies built on co-simulation runs and the linear analysis, one file each: the Hopf point
//! and its cycle, the critical delay, sweeps, the basin of attraction, the vehicle–track
//! interaction, the speed study.

mod basin;
mod delay;
mod hopf;
mod interaction;
mod speed;
mod sweep;
mod switch;
mod tracks;

pub use basin::*;
pub use delay::*;
pub use hopf::*;
pub use interaction::*;
pub use speed::*;
pub use sweep::*;
pub use switch::*;
pub use tracks::*;

use crate::analysis::{hopf_points, spectral_abscissa, AnalysisError, Gains, Linear};
use crate::model::Model;
use crate::sim::{simulate, Engine, Event, SimError, SimOptions};
use crate::Scenario;
use serde::Serialize;

/// Why a study failed.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The analysis refused.
    #[error(transparent)]
    Analysis(#[from] AnalysisError),
    /// The simulation failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A study's scenario or graph cannot run.
    #[error("{0}")]
    Setup(String),
    /// No complex pair crosses on this K_d line.
    #[error("no Hopf point at K_d = {kd}: {reason}")]
    NoHopf {
        /// K_d.
        kd: f64,
        /// Why.
        reason: String,
    },
}
