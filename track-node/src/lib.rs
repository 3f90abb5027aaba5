//! The track node: the rail's first bending mode as an SDOF beam. Its step logic is
//! `emslev_core::model::TrackStep`; this crate wires it to a transport.
pub use emslev_core::model::TrackStep;
