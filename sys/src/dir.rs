//! Directories emslev makes: private scratch directories, and the directories of outputs a
//! command writes several files into (`reproduce thesis --out DIR`).

use crate::walk::{self, WalkError};
use crate::FileError;
use rustix::fs::{self as rfs, FileType, Mode};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

/// Scratch directories of this process: removed when a signal ends it.
static DIRS: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// Removes every scratch directory of this process (a fatal signal).
pub fn remove_all_dirs() {
    if let Ok(v) = DIRS.try_lock() {
        for d in v.iter() {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

/// A private scratch directory under the temporary directory: a random name made exclusively,
/// mode exactly 0700 whatever the umask (nobody else can enter it, so nothing in it can be
/// swapped), removed with everything in it when dropped or when a signal ends the process.
#[derive(Debug)]
pub struct PrivateDir(tempfile::TempDir);

impl Drop for PrivateDir {
    fn drop(&mut self) {
        if let Ok(mut v) = DIRS.lock() {
            v.retain(|d| d != self.0.path());
        }
    }
}

impl PrivateDir {
    /// Makes one named `PREFIX` + random characters.
    pub fn new(prefix: &str) -> std::io::Result<Self> {
        let d = tempfile::Builder::new()
            .prefix(prefix)
            .permissions(std::fs::Permissions::from_mode(0o700))
            .tempdir()?;
        // The umask can only have taken bits away (0700 & !umask); give the owner all three.
        std::fs::set_permissions(d.path(), std::fs::Permissions::from_mode(0o700))?;
        let m = std::fs::symlink_metadata(d.path())?;
        use std::os::unix::fs::MetadataExt;
        if !m.is_dir() || m.mode() & 0o7777 != 0o700 || m.uid() != walk::me() {
            return Err(std::io::Error::other(format!(
                "{}: not a private directory after it was made (mode {:o})",
                d.path().display(),
                m.mode() & 0o7777
            )));
        }
        if let Ok(mut v) = DIRS.lock() {
            v.push(d.path().to_path_buf());
        }
        Ok(Self(d))
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        self.0.path()
    }

    /// Writes a new private file (0600, created exclusively, never through a link) in it.
    pub fn write_file(&self, name: &str, bytes: &[u8]) -> std::io::Result<PathBuf> {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let p = self.0.path().join(name);
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(rustix::fs::OFlags::NOFOLLOW.bits() as i32)
            .open(&p)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        Ok(p)
    }
}

/// Opens the directory of a command's outputs, making it (0700) when it is not there: an
/// existing one must be a directory of this user's (reached as [`walk::resolve`] allows). The
/// files in it are written with [`crate::Output`].
pub fn output_dir(path: &Path, what: &str) -> Result<PathBuf, FileError> {
    let refuse = |r: String| FileError::refused(what, path, r);
    let r = walk::resolve(path).map_err(|e| refuse(e.to_string()))?;
    let me = walk::me();
    if r.name.is_empty() {
        let st = rfs::fstat(&*r.dir.fd).map_err(|e| refuse(crate::io_text(&e.into())))?;
        if st.st_uid != me {
            return Err(refuse(format!(
                "belongs to uid {}, not to this user: outputs go in a directory of yours",
                st.st_uid
            )));
        }
        return Ok(r.dir.path);
    }
    let made = r.stat.is_none();
    match r.stat {
        None => {
            rfs::mkdirat(&*r.dir.fd, &r.name, Mode::from_raw_mode(0o700))
                .map_err(|e| refuse(format!("cannot be made: {}", crate::io_text(&e.into()))))?;
        }
        Some(st) if FileType::from_raw_mode(st.st_mode) == FileType::Directory => {
            if st.st_uid != me {
                return Err(refuse(format!(
                    "belongs to uid {}, not to this user: outputs go in a directory of yours",
                    st.st_uid
                )));
            }
        }
        Some(st) => {
            return Err(refuse(format!(
                "is {}, not a directory",
                crate::type_name(st.st_mode)
            )))
        }
    }
    if made {
        // Exactly 0700 whatever the umask (a umask of 0277 would leave 0500, which its owner
        // cannot write into); opened without following a link.
        let private = || -> rustix::io::Result<()> {
            let fd = rfs::openat(
                &*r.dir.fd,
                &r.name,
                rfs::OFlags::DIRECTORY
                    | rfs::OFlags::NOFOLLOW
                    | rfs::OFlags::RDONLY
                    | rfs::OFlags::CLOEXEC,
                Mode::empty(),
            )?;
            rfs::fchmod(&fd, Mode::from_raw_mode(0o700))
        };
        private().map_err(|e| {
            refuse(format!(
                "cannot be made private: {}",
                crate::io_text(&e.into())
            ))
        })?;
    }
    let d = walk::open_dir(&r.path()).map_err(|e: WalkError| refuse(e.to_string()))?;
    Ok(d.path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::MetadataExt;

    #[test]
    fn a_scratch_directory_is_0700_whatever_the_umask() {
        let old = rustix::process::umask(Mode::from_raw_mode(0o000));
        let d = PrivateDir::new("emslev-test-").unwrap();
        rustix::process::umask(Mode::from_raw_mode(0o277));
        let d2 = PrivateDir::new("emslev-test-").unwrap();
        rustix::process::umask(old);
        for p in [d.path(), d2.path()] {
            assert_eq!(std::fs::metadata(p).unwrap().mode() & 0o7777, 0o700);
        }
        let f = d.write_file("s.toml", b"x").unwrap();
        assert_eq!(std::fs::metadata(&f).unwrap().mode() & 0o777, 0o600);
        assert!(d.write_file("s.toml", b"y").is_err());
    }

    #[test]
    fn an_output_directory_is_made_private_and_a_file_is_refused() {
        let t = tempfile::tempdir().unwrap();
        let p = t.path().join("report");
        let made = output_dir(&p, "--out").unwrap();
        assert_eq!(std::fs::metadata(&made).unwrap().mode() & 0o7777, 0o700);
        assert_eq!(output_dir(&p, "--out").unwrap(), made);
        let f = t.path().join("file");
        std::fs::write(&f, "").unwrap();
        assert!(output_dir(&f, "--out")
            .unwrap_err()
            .reason
            .contains("not a directory"));
    }
}
