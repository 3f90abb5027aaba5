//! The recorder node: subscribes to every topic and writes MCAP. The CSV writer of the
//! monolithic simulator (`emslev_core::sim::write_csv`) is its in-process counterpart.
pub use emslev_core::sim::{write_csv, Sample};
