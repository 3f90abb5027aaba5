//! FMI 2.0 and 3.0 co-simulation for emslev, both ways.
//!
//! **Import.** An FMU archive opened and checked ([`Fmu::open`]: emslev-cosim's
//! `models::fmu::archive` reads the zip, the model description, the version, the co-simulation
//! interface and the binary for this platform), unpacked into a private directory that is
//! removed with it, its instances ([`Instance`]: parameters, initialisation, inputs, `doStep`,
//! outputs) and [`FmuBlock`], an instance as a block of emslev's graph, which emslev-cosim builds
//! through the factory [`register`] installs.
//!
//! **Export.** This crate built as a shared library is the binary inside every FMU `emslev
//! export fmu` writes: `export.rs` exports the fmi3*/fmi2* functions and hands each call to
//! emslev-cosim's `models::fmu::export::Exported`, the block stepped by its own code.
//!
//! The calls into an FMU are the FMI C functions, declared in [`ffi`] from the standard's
//! headers and loaded with libloading (why not the `fmi` crate: [`ffi`]'s documentation). This
//! is the workspace's one crate that allows `unsafe` code: [`ffi`] (import) and `export.rs`.
#![allow(unsafe_code)]

mod block;
mod export;
pub mod ffi;

pub use block::FmuBlock;
pub use emslev_cosim::models::fmu::archive::{self, binary_path, FmuError};
pub use emslev_cosim::models::fmu::description::{
    Causality, Description, Dimension, VarType, Variability, Variable, Version,
};

use emslev_sys::dir::PrivateDir;
use std::path::{Path, PathBuf};

/// An FMU, unpacked and checked: its model description and what instantiates it.
pub struct Fmu {
    /// The model description.
    pub description: Description,
    /// The file it came from.
    pub path: PathBuf,
    /// The unpacked archive (removed when dropped).
    dir: PrivateDir,
}

impl std::fmt::Debug for Fmu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fmu")
            .field("path", &self.path)
            .field("model", &self.description.model_name)
            .finish()
    }
}

/// The name every directory an FMU is unpacked into by process `pid` starts with.
fn unpack_prefix(pid: u32) -> String {
    format!("emslev-fmu-{pid}-")
}

/// Makes this process run FMU blocks: installs the factory of [`FmuBlock`] in emslev-cosim
/// (`models::fmu::register`). Every binary that runs blocks calls it at its start.
pub fn register() {
    emslev_cosim::models::fmu::register(|spec, s| Box::new(FmuBlock::new(spec, s)));
}

/// No call into an FMU is under way (after a failed one): a crash from here on is not an FMU's.
pub fn no_call_under_way() {
    ffi::Raw::note_off();
}

/// Removes what processes that are gone unpacked and could not remove (they died of a signal
/// inside an FMU's library with no launcher to clean up: `simulate`, a node started by hand).
/// Only this user's directories named for a process that no longer exists.
fn sweep_stale() {
    use std::os::unix::fs::MetadataExt;
    let Ok(rd) = std::fs::read_dir(std::env::temp_dir()) else {
        return;
    };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = name
            .strip_prefix("emslev-fmu-")
            .and_then(|r| r.split_once('-'))
            .and_then(|(p, _)| p.parse::<i32>().ok())
        else {
            continue;
        };
        let mine = e
            .metadata()
            .is_ok_and(|m| m.is_dir() && m.uid() == nix::unistd::Uid::effective().as_raw());
        let gone = matches!(
            nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), None),
            Err(nix::errno::Errno::ESRCH)
        );
        if mine && gone && pid > 0 {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Removes what process `pid` unpacked and could not remove itself (it died of a signal — a
/// crash inside an FMU's library): its private directories in the temporary directory.
/// Returns how many were removed.
pub fn remove_unpacked_of(pid: u32) -> usize {
    let prefix = unpack_prefix(pid);
    let Ok(rd) = std::fs::read_dir(std::env::temp_dir()) else {
        return 0;
    };
    let mut n = 0;
    for e in rd.flatten() {
        let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
        if is_dir
            && e.file_name().to_string_lossy().starts_with(&prefix)
            && std::fs::remove_dir_all(e.path()).is_ok()
        {
            n += 1;
        }
    }
    n
}

impl Fmu {
    /// Opens an FMU file: checks that it is a zip with a valid model description of an FMI 2.0
    /// or 3.0 co-simulation FMU and a binary for this platform, and unpacks it into a private
    /// directory (0700) that is removed when the `Fmu` is dropped (or a signal ends the
    /// process).
    pub fn open(path: &Path) -> Result<Self, FmuError> {
        let (mut zip, description) = archive::read(path)?;
        sweep_stale();
        let dir = PrivateDir::new(&unpack_prefix(std::process::id()))
            .map_err(|e| FmuError::Load(e.to_string()))?;
        // (zip refuses entries that would land outside the directory.)
        zip.extract(dir.path())
            .map_err(|e| FmuError::Load(format!("unpacking: {e}")))?;
        Ok(Self {
            description,
            path: path.to_path_buf(),
            dir,
        })
    }

    /// Checks an FMU file as [`Self::open`] does and returns its model description, without
    /// unpacking it.
    pub fn inspect(path: &Path) -> Result<Description, FmuError> {
        archive::inspect(path)
    }

    /// Where the archive is unpacked (a private directory, removed when the `Fmu` is dropped).
    pub fn unpacked(&self) -> &Path {
        self.dir.path()
    }

    /// A new co-simulation instance named `name` (loads the shared library).
    pub fn instantiate(&self, name: &str) -> Result<Instance, FmuError> {
        let d = &self.description;
        let lib = self
            .dir
            .path()
            .join(binary_path(d.version, &d.co_simulation.model_identifier));
        let note = format!(
            "FMU block {name} ({}) crashed inside its library",
            self.path.display()
        );
        let raw = ffi::Raw::instantiate(
            d.version == Version::Fmi3,
            &lib,
            name,
            &d.token,
            &self.dir.path().join("resources"),
            &note,
        )
        .map_err(|status| FmuError::Call {
            call: match d.version {
                Version::Fmi2 => "fmi2Instantiate",
                Version::Fmi3 => "fmi3InstantiateCoSimulation",
            },
            status,
        })?;
        Ok(Instance {
            raw,
            version: d.version,
        })
    }
}

/// One co-simulation instance of an FMU (freed when dropped; keep its [`Fmu`] alive as long,
/// for its resources).
pub struct Instance {
    raw: ffi::Raw,
    version: Version,
}

/// How a `doStep` ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepEnd {
    /// The step reached the next communication point.
    Done,
    /// The FMU asks to end the simulation (FMI 3.0 `terminateSimulation`, FMI 2.0 fmi2Discard
    /// with the `fmi2Terminated` status).
    Terminate,
}

impl Instance {
    /// The FMI version.
    pub fn version(&self) -> Version {
        self.version
    }

    /// The tick the next calls belong to: a crash inside the FMU's library during them prints
    /// `error: FMU block NAME (FILE) crashed inside its library (SIGSEGV) at tick K` before the
    /// process dies.
    pub fn at_tick(&self, k: u64) {
        self.raw.note_call(k);
    }

    /// The calls of the tick are over: a crash from here on is not this FMU's.
    pub fn calls_done(&self) {
        ffi::Raw::note_off();
    }

    #[inline]
    fn check(&self, call: &'static str, s: i32) -> Result<(), FmuError> {
        if s <= 1 {
            Ok(())
        } else {
            Err(self.refused(call, s))
        }
    }

    #[cold]
    #[inline(never)]
    fn refused(&self, call: &'static str, s: i32) -> FmuError {
        let mut status = ffi::status_name(s).to_string();
        if let Some(m) = self.raw.last_message() {
            status.push_str(": ");
            status.push_str(&m);
        }
        FmuError::Call { call, status }
    }

    fn name(&self, v2: &'static str, v3: &'static str) -> &'static str {
        match self.version {
            Version::Fmi2 => v2,
            Version::Fmi3 => v3,
        }
    }

    /// Sets structural parameters (FMI 3.0 configuration mode; FMI 2.0 has none).
    pub fn configure(&mut self, values: &[(&Variable, Vec<f64>)]) -> Result<(), FmuError> {
        if values.is_empty() || self.version == Version::Fmi2 {
            return Ok(());
        }
        let s = self.raw.configuration(true);
        self.check("fmi3EnterConfigurationMode", s)?;
        for (v, x) in values {
            self.set(v, x)?;
        }
        let s = self.raw.configuration(false);
        self.check("fmi3ExitConfigurationMode", s)
    }

    /// Sets a variable's values (all its elements), converted to its type.
    pub fn set(&mut self, v: &Variable, x: &[f64]) -> Result<(), FmuError> {
        let ty = v.ty.name(self.version);
        if let VarType::Other(t) = v.ty {
            return Err(FmuError::Call {
                call: self.name("fmi2Set", "fmi3Set"),
                status: format!("a {t} variable cannot be set from a number"),
            });
        }
        let s = self.raw.set(v.vr, &ty, x);
        let call = match (self.version, v.ty) {
            (Version::Fmi2, VarType::Float64 | VarType::Float32) => "fmi2SetReal",
            (Version::Fmi2, VarType::Boolean) => "fmi2SetBoolean",
            (Version::Fmi2, _) => "fmi2SetInteger",
            (Version::Fmi3, VarType::Float64) => "fmi3SetFloat64",
            (Version::Fmi3, VarType::Boolean) => "fmi3SetBoolean",
            (Version::Fmi3, _) => "fmi3Set (integer or Float32)",
        };
        self.check(call, s)
    }

    /// Sets scalar Float64 (FMI 2.0: Real) variables by value reference, in one call.
    pub fn set_scalars(&mut self, vrs: &[u32], x: &[f64]) -> Result<(), FmuError> {
        let s = self.raw.set_f64s(vrs, x);
        self.check(self.name("fmi2SetReal", "fmi3SetFloat64"), s)
    }

    /// Reads scalar Float64 (FMI 2.0: Real) variables by value reference, in one call.
    pub fn get_scalars(&mut self, vrs: &[u32], out: &mut [f64]) -> Result<(), FmuError> {
        let s = self.raw.get_f64s(vrs, out);
        self.check(self.name("fmi2GetReal", "fmi3GetFloat64"), s)
    }

    /// Reads a floating-point variable's values (all its elements) into `out`.
    pub fn get(&mut self, v: &Variable, out: &mut [f64]) -> Result<(), FmuError> {
        let s = self.raw.get(v.vr, v.ty == VarType::Float32, out);
        self.check(self.name("fmi2GetReal", "fmi3GetFloat64"), s)
    }

    /// Enters initialisation mode for a run from `start` to `stop` [s].
    pub fn enter_initialization(&mut self, start: f64, stop: f64) -> Result<(), FmuError> {
        let (call, s) = self.raw.enter_initialization(start, stop);
        self.check(call, s)
    }

    /// Leaves initialisation mode (into step mode).
    pub fn exit_initialization(&mut self) -> Result<(), FmuError> {
        let s = self.raw.exit_initialization();
        self.check(
            self.name("fmi2ExitInitializationMode", "fmi3ExitInitializationMode"),
            s,
        )
    }

    /// One communication step over [t, t + h].
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<StepEnd, FmuError> {
        let (s, term) = self.raw.do_step(t, h);
        if term {
            return Ok(StepEnd::Terminate);
        }
        self.check(self.name("fmi2DoStep", "fmi3DoStep"), s)?;
        Ok(StepEnd::Done)
    }

    /// Ends the simulation (`fmi2Terminate` / `fmi3Terminate`); the instance is freed when
    /// dropped.
    pub fn terminate(&mut self) -> Result<(), FmuError> {
        let s = self.raw.terminate();
        self.check(self.name("fmi2Terminate", "fmi3Terminate"), s)
    }
}
