//! How emslev meets the operating system, in one place for every command and binary:
//!
//! - [`read`]: every file read as an input — a regular file (never a device, a FIFO or a
//!   directory where a file is meant), at most a size cap per kind, noted as an input so that
//!   no output of the same process can replace it;
//! - [`write`]: every file written — beside its name and renamed into place when complete
//!   (never a half-written file under the name), devices and pipes written directly (never
//!   replaced by a file), no link of another user followed and no directory of another user
//!   entered ([`walk`]), never over an input of the same process or a live run's record;
//! - [`dir`]: private scratch directories (0700 whatever the umask) and output directories
//!   (made private, or refused when another user owns them);
//! - [`lock`]: run locks held by `flock` on an open descriptor (the kernel lets go when the
//!   process goes) and the scan of live runs, which never follows a link or opens a FIFO;
//! - [`proc`]: the start of every `main` (closed standard streams reopened on `/dev/null`),
//!   output that never panics on a closed stdout or stderr ([`outln!`], [`errln!`]), and
//!   signals: an orderly stop where a command asks for one, otherwise the temporary files
//!   removed and exit 128 + the signal number (130 for Ctrl-C).
//!
//! docs/RELIABILITY.md lists what each guarantees and the tests that try it.

pub mod arg;
pub mod dir;
pub mod lock;
pub mod proc;
pub mod read;
pub mod umask;
pub mod walk;
pub mod write;

pub use arg::{InFile, OutDir, OutFile};
pub use read::Kind;
pub use write::{Output, Pending};

/// A file that cannot be read or written as asked, in one line: `WHAT PATH: REASON`.
#[derive(Debug, thiserror::Error)]
#[error("{what} {path}: {reason}")]
pub struct FileError {
    /// The option or the kind of file (`--csv`, `scenario`, `shard`).
    pub what: String,
    /// The path as given.
    pub path: String,
    /// What is wrong.
    pub reason: String,
    /// The user must choose another path or fix the file (exit 2); `false`: the read or the
    /// write itself failed (a full disk, an I/O error: exit 1).
    pub refused: bool,
}

impl FileError {
    pub(crate) fn refused(what: &str, path: &std::path::Path, reason: impl Into<String>) -> Self {
        Self {
            what: what.to_string(),
            path: path.display().to_string(),
            reason: reason.into(),
            refused: true,
        }
    }

    pub(crate) fn failed(what: &str, path: &std::path::Path, e: &std::io::Error) -> Self {
        Self {
            what: what.to_string(),
            path: path.display().to_string(),
            reason: io_text(e),
            refused: false,
        }
    }
}

/// An I/O error in words, a full disk named as such.
pub fn io_text(e: &std::io::Error) -> String {
    match e.raw_os_error() {
        Some(28) => format!("{e} (ENOSPC: the disk is full)"),
        Some(122) => format!("{e} (EDQUOT: the disk quota is exceeded)"),
        _ => e.to_string(),
    }
}

/// What a file of this type is called in a message.
pub(crate) fn type_name(mode: u32) -> &'static str {
    use rustix::fs::FileType;
    match FileType::from_raw_mode(mode) {
        FileType::RegularFile => "a regular file",
        FileType::Directory => "a directory",
        FileType::Symlink => "a symbolic link",
        FileType::Fifo => "a FIFO (named pipe)",
        FileType::Socket => "a socket",
        FileType::CharacterDevice => "a character device",
        FileType::BlockDevice => "a block device",
        FileType::Unknown => "of an unknown type",
    }
}

/// `println!` that never panics: on a closed stdout the text is lost, not the work.
#[macro_export]
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

/// `print!` that never panics on a closed stdout.
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stdout(), $($t)*);
    }};
}

/// `eprintln!` that never panics on a closed stderr.
#[macro_export]
macro_rules! errln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

/// `eprint!` that never panics on a closed stderr.
#[macro_export]
macro_rules! err {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stderr(), $($t)*);
    }};
}
