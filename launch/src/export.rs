//! `emslev export fmu`: a block of a scenario's graph as an FMI 3.0 or 2.0 co-simulation FMU
//! (docs/FMI.md, "Export"). The archive holds the model description written from the block's
//! ports and the scenario keys it reads (`emslev_cosim::models::fmu::export`), the resolved
//! scenario and the block's name in `resources/`, and emslev-fmu's shared library as its
//! binary: the block's own code, stepped tick by tick.

use crate::{create_out, usage, ScenarioArgs};
use anyhow::{Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use emslev_cosim::models::fmu::archive::binary_path;
use emslev_cosim::models::fmu::description::Version;
use emslev_cosim::models::fmu::export::{Interface, Role, BLOCK_FILE, SCENARIO_FILE};
use emslev_cosim::Scenario;
use emslev_sys::{InFile, OutFile};
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// `emslev export …`
#[derive(Debug, Subcommand)]
pub enum Export {
    /// A block of the scenario's graph (`plant`, `track`, `controller`, `controller/3`,
    /// `vehicle` …) as a co-simulation FMU: its ports as inputs and outputs (`TOPIC.FIELD`,
    /// SI units), the scenario keys it reads as parameters (start: the scenario's values), its
    /// own code stepping tick by tick over each communication step (a whole number of ticks).
    Fmu(FmuArgs),
}

/// The FMI version of an exported FMU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FmiVersion {
    /// FMI 3.0.
    #[value(name = "3")]
    V3,
    /// FMI 2.0.
    #[value(name = "2")]
    V2,
}

/// `export fmu` options.
#[derive(Debug, Args)]
pub struct FmuArgs {
    /// Scenario.
    #[command(flatten)]
    pub s: ScenarioArgs,
    /// The block (instance name in the scenario's graph).
    #[arg(long, value_name = "NAME")]
    pub block: String,
    /// The FMU to write (`.fmu`).
    #[arg(long, value_name = "FILE.fmu")]
    pub out: OutFile,
    /// FMI version.
    #[arg(long, value_enum, default_value = "3")]
    pub fmi: FmiVersion,
    /// The shared library to put in the FMU (default: `libemslev_fmu.so` beside this program,
    /// built by `cargo build --release`).
    #[arg(long, value_name = "FILE.so")]
    pub library: Option<InFile>,
}

/// Runs `emslev export`.
pub fn export(e: Export) -> Result<()> {
    match e {
        Export::Fmu(a) => fmu(&a),
    }
}

/// The FMU's model identifier: `emslev_` and the block's name, letters, digits and `_` only.
fn model_identifier(block: &str) -> String {
    let mut id = String::from("emslev_");
    id.extend(
        block
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }),
    );
    id
}

/// The shared library beside this program.
fn library_beside() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("where this program is")?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    // (`cargo build` puts it beside the binaries; `cargo test` leaves it in deps/.)
    let up = dir.parent().unwrap_or(dir);
    for d in [
        dir.to_path_buf(),
        dir.join("deps"),
        up.to_path_buf(),
        up.join("deps"),
    ] {
        let p = d.join("libemslev_fmu.so");
        if p.is_file() {
            return Ok(p);
        }
    }
    Err(usage(format!(
        "the FMU's binary libemslev_fmu.so is not beside {} (build it: cargo build --release \
         -p emslev-fmu), or give --library",
        exe.display()
    )))
}

fn fmu(a: &FmuArgs) -> Result<()> {
    let s = a.s.load().map_err(usage)?;
    // The FMU reads the scenario back from this text: its interface is made from it, as the
    // FMU will make it.
    let text = s.to_toml();
    let s = Scenario::from_toml_str(&text, "(resolved)", &[]).map_err(usage)?;
    let iface =
        Interface::of(&s, &a.block).map_err(|e| usage(format!("--block {}: {e}", a.block)))?;
    let lib_path = match &a.library {
        Some(p) => p.to_path_buf(),
        None => library_beside()?,
    };
    let lib = emslev_sys::read::read_bytes(&lib_path, emslev_sys::read::Kind::FMU)
        .map_err(|e| usage(format!("--library {}: {e}", lib_path.display())))?;
    let version = match a.fmi {
        FmiVersion::V3 => Version::Fmi3,
        FmiVersion::V2 => Version::Fmi2,
    };
    let id = model_identifier(&a.block);
    let token = iface.token(&text);
    let xml = iface.model_description(version, &id, &token);
    let mut out = create_out(Some(&a.out), "--out")?.context("--out")?;
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut z = zip::ZipWriter::new(&mut buf);
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated)
            .unix_permissions(0o644);
        let files: [(String, &[u8]); 4] = [
            ("modelDescription.xml".into(), xml.as_bytes()),
            (binary_path(version, &id), &lib),
            (format!("resources/{SCENARIO_FILE}"), text.as_bytes()),
            (format!("resources/{BLOCK_FILE}"), iface.block.as_bytes()),
        ];
        for (name, bytes) in files {
            z.start_file(name.as_str(), opts)?;
            z.write_all(bytes)?;
        }
        z.finish()?;
    }
    out.write_all(buf.get_ref())?;
    out.finish().map_err(crate::file_err)?;
    let count = |f: fn(&Role) -> bool| iface.vars.iter().filter(|v| f(&v.role)).count();
    emslev_sys::outln!(
        "wrote {} (FMI {}, {}): block {} ({}), {} inputs, {} outputs, {} parameters, tick {} s",
        a.out.display(),
        version.name(),
        id,
        iface.block,
        iface.kind,
        count(|r| matches!(r, Role::Input { .. })),
        count(|r| matches!(r, Role::Output { .. })),
        count(|r| matches!(r, Role::Parameter { .. })),
        iface.tick_s
    );
    Ok(())
}
