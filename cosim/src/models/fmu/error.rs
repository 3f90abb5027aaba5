//! What is wrong with an FMU, or with a call into it: the errors of the archive's check, of
//! its model description and of the instance calls (emslev-fmu).

/// What is wrong with an FMU, or a call into it that failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FmuError {
    /// The file cannot be read.
    #[error("cannot read it: {0}")]
    Read(String),
    /// Not a zip archive.
    #[error("not a zip archive ({0})")]
    NotZip(String),
    /// No `modelDescription.xml` at the archive's root.
    #[error("no modelDescription.xml in the archive")]
    NoDescription,
    /// `modelDescription.xml` is not well-formed XML.
    #[error("modelDescription.xml is not valid XML: {0}")]
    Xml(String),
    /// The model description does not say what emslev needs.
    #[error("modelDescription.xml: {0}")]
    Description(String),
    /// An FMI version other than 2.0 and 3.0.
    #[error("FMI version {0}: emslev runs FMI 2.0 and 3.0")]
    Version(String),
    /// A model-exchange-only (or scheduled-execution-only) FMU.
    #[error("no co-simulation interface (<CoSimulation>): emslev runs co-simulation FMUs only")]
    NoCoSimulation,
    /// No binary for this platform.
    #[error("no binary for this platform: {0} is not in the archive")]
    NoBinary(String),
    /// Unpacking or loading failed.
    #[error("{0}")]
    Load(String),
    /// An FMI call returned Discard, Error or Fatal (or the instance could not be made).
    #[error("{call} returned {status}")]
    Call {
        /// The FMI function.
        call: &'static str,
        /// Its status.
        status: String,
    },
}
