//! Command-line argument types for paths: every path a command takes says what it is for, so
//! the file it names is opened the one way of its kind, and a test can enumerate every output
//! of every command from the CLI definition itself (an argument typed [`OutFile`] or
//! [`OutDir`] is an output; a plain `PathBuf` is refused by that test).

use crate::{FileError, Output, Pending};
use std::ffi::OsStr;
use std::path::{Path, PathBuf};

macro_rules! path_arg {
    ($(#[$m:meta])* $name:ident) => {
        $(#[$m])*
        #[derive(Debug, Clone, PartialEq, Eq)]
        pub struct $name(pub PathBuf);

        impl std::str::FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                if s.is_empty() {
                    return Err("an empty path names no file".into());
                }
                Ok(Self(PathBuf::from(s)))
            }
        }

        impl std::ops::Deref for $name {
            type Target = Path;
            fn deref(&self) -> &Path {
                &self.0
            }
        }

        impl AsRef<Path> for $name {
            fn as_ref(&self) -> &Path {
                &self.0
            }
        }

        impl AsRef<OsStr> for $name {
            fn as_ref(&self) -> &OsStr {
                self.0.as_os_str()
            }
        }

        impl From<PathBuf> for $name {
            fn from(p: PathBuf) -> Self {
                Self(p)
            }
        }
    };
}

path_arg!(
    /// A file a command reads (a scenario, a record, a shard, credentials): read through
    /// [`crate::read`] (a regular file within its kind's cap, noted as an input).
    InFile
);
path_arg!(
    /// A file a command writes (`--csv`, `--png`, `--out`): opened with [`OutFile::create`]
    /// before the work starts, so a path that cannot be written is refused at once (exit 2).
    OutFile
);
path_arg!(
    /// A directory a command writes several files into (`reproduce thesis --out DIR`): made
    /// private, or refused when another user owns it ([`crate::dir::output_dir`]).
    OutDir
);

impl OutFile {
    /// Opens the output ([`Output::create`]); `what` names the option in messages.
    pub fn create(&self, what: &str) -> Result<Output, FileError> {
        Output::create(&self.0, what)
    }

    /// Opens a record output ([`Output::create_record`]).
    pub fn create_record(&self, what: &str) -> Result<(std::fs::File, Pending), FileError> {
        Output::create_record(&self.0, what)
    }
}

impl OutDir {
    /// Opens (or makes, 0700) the directory; returns its resolved path.
    pub fn open(&self, what: &str) -> Result<PathBuf, FileError> {
        crate::dir::output_dir(&self.0, what)
    }
}
