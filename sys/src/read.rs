//! Reading an input: a regular file where a file is meant (a device, a FIFO, a socket or a
//! directory is refused before a byte is read, so `/dev/zero` or a pipe never fills memory),
//! at most the cap of its kind, and noted as an input of this process: no output of the same
//! process may then replace it ([`crate::write`]).

use crate::FileError;
use std::io::Read as _;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// What a file is read as, and the most of it that is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kind {
    /// The name in messages (`scenario`, `shard`).
    pub name: &'static str,
    /// The largest accepted file [bytes].
    pub cap: u64,
}

impl Kind {
    /// A scenario TOML file: a few kB; 4 MiB leaves room for long `[[latency.link]]` lists.
    pub const SCENARIO: Self = Self {
        name: "scenario",
        cap: 4 << 20,
    };
    /// A shard of a sweep (CSV): a sweep holds at most 10⁷ points of well under 200 bytes.
    pub const SHARD: Self = Self {
        name: "shard",
        cap: 2 << 30,
    };
    /// A sweep's own CSV read back to resume it (the same bound as a shard).
    pub const SWEEP_CSV: Self = Self {
        name: "--csv",
        cap: 2 << 30,
    };
    /// `tune --journal`: one JSON line per evaluation (a few kB each, thousands at most).
    pub const JOURNAL: Self = Self {
        name: "--journal",
        cap: 1 << 30,
    };
    /// An agent's users file (`user:password` lines).
    pub const USERS: Self = Self {
        name: "users file",
        cap: 1 << 20,
    };
    /// A credentials file (one `user:password` line).
    pub const CREDENTIALS: Self = Self {
        name: "credentials",
        cap: 64 << 10,
    };
    /// A file attached to a record (`recorder --attach`).
    pub const ATTACHMENT: Self = Self {
        name: "--attach",
        cap: 4 << 20,
    };
    /// An FMU archive (unpacked whole into a private directory).
    pub const FMU: Self = Self {
        name: "fmu",
        cap: 1 << 30,
    };
    /// An MCAP record: streamed a chunk at a time, so only the file system bounds it.
    pub const RECORD: Self = Self {
        name: "record",
        cap: u64::MAX,
    };
}

/// (device, inode, path) of every input this process opened.
static INPUTS: Mutex<Vec<(u64, u64, PathBuf)>> = Mutex::new(Vec::new());

fn note(dev: u64, ino: u64, path: &Path) {
    if let Ok(mut v) = INPUTS.lock() {
        if !v
            .iter()
            .any(|(d, i, p)| (*d, *i) == (dev, ino) && p == path)
        {
            v.push((dev, ino, path.to_path_buf()));
        }
    }
}

/// Notes a file this process hands to others to read (a node's scenario), so that no output of
/// this process replaces it. A path that does not exist is ignored.
pub fn declare_input(path: &Path) {
    if let Ok(m) = std::fs::metadata(path) {
        note(m.dev(), m.ino(), path);
    }
}

/// The input with this device and inode, if this process read one that is still there (an
/// inode number of a removed input may be reused by a new file).
pub(crate) fn input_at(dev: u64, ino: u64) -> Option<PathBuf> {
    INPUTS.lock().ok().and_then(|v| {
        v.iter()
            .find(|(d, i, p)| {
                (*d, *i) == (dev, ino)
                    && std::fs::metadata(p).is_ok_and(|m| (m.dev(), m.ino()) == (dev, ino))
            })
            .map(|(_, _, p)| p.clone())
    })
}

/// Opens an input: a regular file within the kind's cap, noted as an input. `O_NONBLOCK` on
/// the open, so a FIFO is refused instead of waited on.
pub fn open(path: &Path, kind: Kind) -> Result<std::fs::File, FileError> {
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(
            rustix::fs::OFlags::NONBLOCK.bits() as i32 | rustix::fs::OFlags::NOCTTY.bits() as i32,
        )
        .open(path)
        .map_err(|e| FileError::refused(kind.name, path, crate::io_text(&e)))?;
    let m = f
        .metadata()
        .map_err(|e| FileError::refused(kind.name, path, crate::io_text(&e)))?;
    if !m.is_file() {
        return Err(FileError::refused(
            kind.name,
            path,
            format!(
                "is {}, not a regular file: give a file",
                crate::type_name(m.mode())
            ),
        ));
    }
    if m.len() > kind.cap {
        return Err(too_large(kind, path, m.len()));
    }
    note(m.dev(), m.ino(), path);
    Ok(f)
}

fn too_large(kind: Kind, path: &Path, len: u64) -> FileError {
    FileError::refused(
        kind.name,
        path,
        format!(
            "is {len} bytes; a {} is at most {} bytes (is it the right file?)",
            kind.name, kind.cap
        ),
    )
}

/// Reads an input whole: [`open`], then at most the cap (a file that grows while it is read
/// is refused, not read on for ever).
pub fn read_bytes(path: &Path, kind: Kind) -> Result<Vec<u8>, FileError> {
    let f = open(path, kind)?;
    let mut v = Vec::new();
    f.take(kind.cap.saturating_add(1))
        .read_to_end(&mut v)
        .map_err(|e| FileError::failed(kind.name, path, &e))?;
    if v.len() as u64 > kind.cap {
        return Err(too_large(kind, path, v.len() as u64));
    }
    Ok(v)
}

/// Reads a UTF-8 text input whole ([`read_bytes`]).
pub fn read_text(path: &Path, kind: Kind) -> Result<String, FileError> {
    String::from_utf8(read_bytes(path, kind)?).map_err(|e| {
        FileError::refused(
            kind.name,
            path,
            format!(
                "is not UTF-8 text (byte {} is not): is it the right file?",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// Reads a secret (credentials, an agent's users file) as ssh reads a key: not through a
/// symbolic link, a regular file of this user's, readable and writable by nobody else.
pub fn read_private(path: &Path, kind: Kind) -> Result<String, FileError> {
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(
            (rustix::fs::OFlags::NOFOLLOW
                | rustix::fs::OFlags::NONBLOCK
                | rustix::fs::OFlags::NOCTTY)
                .bits() as i32,
        )
        .open(path)
        .map_err(|e| {
            if e.raw_os_error() == Some(rustix::io::Errno::LOOP.raw_os_error()) {
                FileError::refused(
                    kind.name,
                    path,
                    "is a symbolic link: a secret is read from the file itself, not through a link",
                )
            } else {
                FileError::refused(kind.name, path, crate::io_text(&e))
            }
        })?;
    let m = f
        .metadata()
        .map_err(|e| FileError::refused(kind.name, path, crate::io_text(&e)))?;
    if !m.is_file() {
        return Err(FileError::refused(
            kind.name,
            path,
            format!("is {}, not a regular file", crate::type_name(m.mode())),
        ));
    }
    let me = crate::walk::me();
    if m.uid() != me {
        return Err(FileError::refused(
            kind.name,
            path,
            format!(
                "belongs to uid {}, not to this user (uid {me}): a secret must be this user's own file",
                m.uid()
            ),
        ));
    }
    if m.mode() & 0o077 != 0 {
        return Err(FileError::refused(
            kind.name,
            path,
            format!(
                "readable by others (mode {:o}); make it private: chmod 600 {}",
                m.mode() & 0o777,
                path.display()
            ),
        ));
    }
    if m.len() > kind.cap {
        return Err(too_large(kind, path, m.len()));
    }
    note(m.dev(), m.ino(), path);
    let mut v = Vec::new();
    f.take(kind.cap.saturating_add(1))
        .read_to_end(&mut v)
        .map_err(|e| FileError::failed(kind.name, path, &e))?;
    if v.len() as u64 > kind.cap {
        return Err(too_large(kind, path, v.len() as u64));
    }
    String::from_utf8(v).map_err(|_| FileError::refused(kind.name, path, "is not UTF-8 text"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_fifos_and_directories_are_refused_before_a_byte_is_read() {
        for p in ["/dev/zero", "/dev/urandom", "/dev/null", "/"] {
            let e = read_text(Path::new(p), Kind::SCENARIO).unwrap_err();
            assert!(e.refused && e.reason.contains("not a regular file"), "{e}");
        }
        let d = tempfile::tempdir().unwrap();
        let fifo = d.path().join("fifo");
        rustix::fs::mknodat(
            rustix::fs::CWD,
            &fifo,
            rustix::fs::FileType::Fifo,
            rustix::fs::Mode::from_raw_mode(0o600),
            0,
        )
        .unwrap();
        let e = read_text(&fifo, Kind::SCENARIO).unwrap_err();
        assert!(e.reason.contains("FIFO"), "{e}");
    }

    #[test]
    fn a_file_over_its_cap_is_refused_and_an_input_is_noted() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("big");
        std::fs::write(&p, vec![b'a'; 100]).unwrap();
        let k = Kind {
            name: "thing",
            cap: 99,
        };
        let e = read_text(&p, k).unwrap_err();
        assert!(
            e.reason.contains("100 bytes") && e.reason.contains("at most 99"),
            "{e}"
        );
        let k = Kind {
            name: "thing",
            cap: 100,
        };
        assert_eq!(read_text(&p, k).unwrap().len(), 100);
        let m = std::fs::metadata(&p).unwrap();
        assert_eq!(input_at(m.dev(), m.ino()), Some(p));
    }

    #[test]
    fn a_secret_must_be_private_and_not_a_link() {
        use std::os::unix::fs::PermissionsExt;
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("s");
        std::fs::write(&p, "a:b\n").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = read_private(&p, Kind::CREDENTIALS).unwrap_err();
        assert!(e.reason.contains("chmod 600"), "{e}");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(read_private(&p, Kind::CREDENTIALS).unwrap(), "a:b\n");
        let l = d.path().join("l");
        std::os::unix::fs::symlink(&p, &l).unwrap();
        let e = read_private(&l, Kind::CREDENTIALS).unwrap_err();
        assert!(e.reason.contains("symbolic link"), "{e}");
    }
}
