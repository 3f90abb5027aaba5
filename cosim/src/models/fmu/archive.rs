//! An FMU archive read and checked without unpacking it: a zip, its `modelDescription.xml`
//! (parsed: [`super::description`]), the FMI version, the co-simulation interface and the
//! binary for this platform. What loads and calls the binary is `emslev-fmu`.

use super::description::{Description, Version};
pub use super::error::FmuError;
use std::io::Read;
use std::path::Path;

/// The binary's place in an FMU archive for this platform.
pub fn binary_path(version: Version, model_identifier: &str) -> String {
    let folder = match version {
        Version::Fmi2 => "linux64",
        Version::Fmi3 => "x86_64-linux",
    };
    format!("binaries/{folder}/{model_identifier}.so")
}

/// Opens an FMU file and checks it: a zip with a valid model description of an FMI 2.0 or 3.0
/// co-simulation FMU and a binary for this platform. The archive (to unpack) and the
/// description.
pub fn read(path: &Path) -> Result<(zip::ZipArchive<std::fs::File>, Description), FmuError> {
    let file = emslev_sys::read::open(path, emslev_sys::read::Kind::FMU)
        .map_err(|e| FmuError::Read(e.to_string()))?;
    let mut zip = zip::ZipArchive::new(file).map_err(|e| FmuError::NotZip(e.to_string()))?;
    let xml = {
        let mut f = zip
            .by_name("modelDescription.xml")
            .map_err(|_| FmuError::NoDescription)?;
        let mut s = String::new();
        f.read_to_string(&mut s)
            .map_err(|e| FmuError::Xml(format!("not UTF-8 text ({e})")))?;
        s
    };
    let description = Description::parse(&xml)?;
    let bin = binary_path(
        description.version,
        &description.co_simulation.model_identifier,
    );
    if zip.by_name(&bin).is_err() {
        return Err(FmuError::NoBinary(bin));
    }
    Ok((zip, description))
}

/// Checks an FMU file as [`read`] does and returns its model description.
pub fn inspect(path: &Path) -> Result<Description, FmuError> {
    Ok(read(path)?.1)
}
