//! Run locks: `/dev/shm/emslev_<run id>.lock`, held by an exclusive `flock` on an open
//! descriptor for the life of the process that holds the run id — the kernel lets go when the
//! process goes, however it goes. The holder removes the file while it still holds the lock; a
//! process that takes a lock checks afterwards that the name still leads to the file it locked
//! (a finishing holder may have removed it in between) and tries again if not, so two
//! processes never both hold one run id. The lock file names the record its run writes: no
//! other run, and no output of any command, may write that file while the lock is held.
//!
//! Nothing here follows a symbolic link, opens anything but a regular file of this user's, or
//! blocks on a FIFO planted under a lock's name.

use rustix::fs::{self as rfs, AtFlags, FileType, FlockOperation, Mode, OFlags};
use std::ffi::{OsStr, OsString};
use std::io::{Read, Write};
use std::os::fd::OwnedFd;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The directory of the run locks (beside iceoryx2's shared memory of the runs).
pub const LOCK_DIR: &str = "/dev/shm";

/// The lock file's name for a run id.
pub fn lock_name(run_id: &str) -> String {
    format!("emslev_{run_id}.lock")
}

/// Why a run lock cannot be taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another live process holds it.
    #[error("run id {run_id} is in use by another run (lock {} held)", path.display())]
    InUse {
        /// The run id.
        run_id: String,
        /// The lock file.
        path: PathBuf,
    },
    /// Something other than this user's lock file is at the lock's name.
    #[error("run id {run_id}: {} {reason}: choose another --run-id", path.display())]
    NotOurs {
        /// The run id.
        run_id: String,
        /// The lock file.
        path: PathBuf,
        /// What is there instead.
        reason: String,
    },
    /// The lock's record is another live run's.
    #[error("--out {}: run {other} is writing it", record.display())]
    RecordInUse {
        /// The record as given.
        record: PathBuf,
        /// The run writing it.
        other: String,
    },
    /// The lock file cannot be made or locked.
    #[error("locking {}: {source}", path.display())]
    Io {
        /// The lock file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

/// (device, inode) of the lock files this process holds: its own record is not "in use", and
/// a signal that ends the process removes them ([`remove_held`]).
static HELD: Mutex<Vec<(u64, u64)>> = Mutex::new(Vec::new());

/// Removes the lock files this process holds (a fatal signal: the kernel lets the locks go,
/// the files would stay). Only a name that still leads to the locked file is removed.
pub fn remove_held() {
    let Ok(held) = HELD.try_lock() else {
        return;
    };
    let Ok(rd) = std::fs::read_dir(LOCK_DIR) else {
        return;
    };
    let Ok(dir) = lock_dir() else {
        return;
    };
    for e in rd.flatten() {
        let name = e.file_name();
        if let Ok(st) = rfs::statat(&dir, &name, AtFlags::SYMLINK_NOFOLLOW) {
            if held.contains(&(st.st_dev, st.st_ino)) {
                let _ = rfs::unlinkat(&dir, &name, AtFlags::empty());
            }
        }
    }
}

/// A held run lock; the file is removed (while still locked) when it is let go.
#[derive(Debug)]
pub struct RunLock {
    file: std::fs::File,
    dir: OwnedFd,
    name: OsString,
    id: (u64, u64),
    path: PathBuf,
}

fn lock_dir() -> std::io::Result<OwnedFd> {
    rfs::open(
        LOCK_DIR,
        OFlags::PATH | OFlags::DIRECTORY | OFlags::CLOEXEC,
        Mode::empty(),
    )
    .map_err(Into::into)
}

impl RunLock {
    /// Takes the run id's lock, writing the record's resolved path into it when there is one.
    pub fn acquire(run_id: &str, record: Option<&Path>) -> Result<Self, LockError> {
        let name = OsString::from(lock_name(run_id));
        let path = Path::new(LOCK_DIR).join(&name);
        let io = |source: std::io::Error| LockError::Io {
            path: path.clone(),
            source,
        };
        let dir = lock_dir().map_err(io)?;
        for _ in 0..16 {
            let fd = match rfs::openat(
                &dir,
                &name,
                OFlags::RDWR
                    | OFlags::CREATE
                    | OFlags::NOFOLLOW
                    | OFlags::NONBLOCK
                    | OFlags::CLOEXEC,
                Mode::from_raw_mode(0o600),
            ) {
                Ok(fd) => fd,
                Err(rustix::io::Errno::LOOP) => {
                    return Err(LockError::NotOurs {
                        run_id: run_id.into(),
                        path,
                        reason: "is a symbolic link".into(),
                    })
                }
                Err(rustix::io::Errno::ACCESS | rustix::io::Errno::PERM) => {
                    return Err(LockError::NotOurs {
                        run_id: run_id.into(),
                        reason: owner_text(&dir, &name),
                        path,
                    })
                }
                Err(e) => return Err(io(e.into())),
            };
            let st = rfs::fstat(&fd).map_err(|e| io(e.into()))?;
            if FileType::from_raw_mode(st.st_mode) != FileType::RegularFile {
                return Err(LockError::NotOurs {
                    run_id: run_id.into(),
                    path,
                    reason: format!("is {}, not a lock file", crate::type_name(st.st_mode)),
                });
            }
            if st.st_uid != crate::walk::me() {
                return Err(LockError::NotOurs {
                    run_id: run_id.into(),
                    path,
                    reason: format!("belongs to uid {}", st.st_uid),
                });
            }
            // A scan of live runs ([`writer_of`]) holds a shared lock for microseconds: a
            // lock still held after 20 ms of tries is a live run's.
            let mut tries = 0;
            loop {
                match rfs::flock(&fd, FlockOperation::NonBlockingLockExclusive) {
                    Ok(()) => break,
                    Err(rustix::io::Errno::WOULDBLOCK) if tries < 20 => {
                        tries += 1;
                        std::thread::sleep(std::time::Duration::from_millis(1));
                    }
                    Err(rustix::io::Errno::WOULDBLOCK) => {
                        return Err(LockError::InUse {
                            run_id: run_id.into(),
                            path,
                        })
                    }
                    Err(e) => return Err(io(e.into())),
                }
            }
            // The name must still lead to the file locked: a finishing holder removes its
            // file while it holds the lock, and this open may have come just before.
            match rfs::statat(&dir, &name, AtFlags::SYMLINK_NOFOLLOW) {
                Ok(now) if (now.st_dev, now.st_ino) == (st.st_dev, st.st_ino) => {}
                _ => continue,
            }
            let id = (st.st_dev, st.st_ino);
            if let Ok(mut h) = HELD.lock() {
                h.push(id);
            }
            // Held from here: every way out (a refusal below, a signal) removes the file.
            let lock = Self {
                file: std::fs::File::from(fd),
                dir,
                name,
                id,
                path,
            };
            let _ = lock.file.set_len(0);
            if let Some(r) = record {
                let target = resolved(r);
                let _ = (&lock.file).write_all(target.as_os_str().as_bytes());
                if let Some(other) = writer_except(&target, Some(id)) {
                    return Err(LockError::RecordInUse {
                        record: r.to_path_buf(),
                        other,
                    });
                }
            }
            return Ok(lock);
        }
        Err(io(std::io::Error::other(
            "the lock file kept being replaced while it was taken",
        )))
    }

    /// The lock file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

fn owner_text(dir: &OwnedFd, name: &OsStr) -> String {
    match rfs::statat(dir, name, AtFlags::SYMLINK_NOFOLLOW) {
        Ok(st) => format!("belongs to uid {}", st.st_uid),
        Err(_) => "cannot be opened".into(),
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Removed while still held, and only if the name is still this file.
        if let Ok(now) = rfs::statat(&self.dir, &self.name, AtFlags::SYMLINK_NOFOLLOW) {
            if (now.st_dev, now.st_ino) == self.id {
                let _ = rfs::unlinkat(&self.dir, &self.name, AtFlags::empty());
            }
        }
        if let Ok(mut h) = HELD.lock() {
            h.retain(|x| *x != self.id);
        }
        let _ = &self.file;
    }
}

/// Removes a run id's lock file if no live process holds it (the last node of a run whose
/// launcher was killed). Returns whether a file was removed.
pub fn remove_if_stale(run_id: &str) -> bool {
    let path = Path::new(LOCK_DIR).join(lock_name(run_id));
    if std::fs::symlink_metadata(&path).is_err() {
        return false;
    }
    RunLock::acquire(run_id, None).is_ok()
}

/// The path a record will have: its directory resolved, its name kept (how two runs are
/// compared for writing the same file).
pub fn resolved(out: &Path) -> PathBuf {
    match crate::walk::resolve(out) {
        Ok(r) if !r.name.is_empty() => r.path(),
        _ => out.to_path_buf(),
    }
}

/// The run id of a live run (other than this process's) whose lock names `record` (a resolved
/// path) as the record it writes.
pub fn writer_of(record: &Path) -> Option<String> {
    writer_except(record, None)
}

fn writer_except(record: &Path, own: Option<(u64, u64)>) -> Option<String> {
    let dir = lock_dir().ok()?;
    let held: Vec<(u64, u64)> = HELD.lock().map(|h| h.clone()).unwrap_or_default();
    let rd = std::fs::read_dir(LOCK_DIR).ok()?;
    for e in rd.flatten() {
        let name = e.file_name();
        let n = name.as_bytes();
        if !(n.starts_with(b"emslev_") && n.ends_with(b".lock")) {
            continue;
        }
        let Ok(fd) = rfs::openat(
            &dir,
            &name,
            OFlags::RDONLY | OFlags::NOFOLLOW | OFlags::NONBLOCK | OFlags::CLOEXEC,
            Mode::empty(),
        ) else {
            continue;
        };
        let Ok(st) = rfs::fstat(&fd) else { continue };
        let id = (st.st_dev, st.st_ino);
        if FileType::from_raw_mode(st.st_mode) != FileType::RegularFile
            || Some(id) == own
            || held.contains(&id)
            || st.st_size > 4096
        {
            continue;
        }
        // Held = live: a lock that can be taken is a finished run's leftover.
        let live = matches!(
            rfs::flock(&fd, FlockOperation::NonBlockingLockShared),
            Err(rustix::io::Errno::WOULDBLOCK)
        );
        if !live {
            continue;
        }
        let mut text = Vec::new();
        let _ = std::fs::File::from(fd).take(4096).read_to_end(&mut text);
        if text == record.as_os_str().as_bytes() {
            let s = String::from_utf8_lossy(&n[7..n.len() - 5]).into_owned();
            return Some(s);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lock_is_exclusive_names_its_record_and_goes_with_its_holder() {
        let id = format!("locktest{}", std::process::id());
        let d = tempfile::tempdir().unwrap();
        let rec = d.path().join("r.mcap");
        let l = RunLock::acquire(&id, Some(&rec)).unwrap();
        assert!(l.path().exists());
        assert!(matches!(
            RunLock::acquire(&id, None),
            Err(LockError::InUse { .. })
        ));
        // Our own lock does not count as another run writing the record.
        assert_eq!(writer_of(&resolved(&rec)), None);
        // Another run id writing the same record is refused, and leaves no lock file behind.
        let id2 = format!("locktest{}b", std::process::id());
        HELD.lock().unwrap().retain(|x| *x != l.id);
        let e = RunLock::acquire(&id2, Some(&rec)).unwrap_err();
        HELD.lock().unwrap().push(l.id);
        assert!(matches!(e, LockError::RecordInUse { .. }), "{e}");
        assert!(!Path::new(LOCK_DIR).join(lock_name(&id2)).exists());
        let p = l.path().to_path_buf();
        drop(l);
        assert!(!p.exists());
        // A FIFO under the lock's name is refused at once, not waited on.
        rfs::mknodat(rfs::CWD, &p, FileType::Fifo, Mode::from_raw_mode(0o600), 0).unwrap();
        let e = RunLock::acquire(&id, None).unwrap_err();
        let _ = std::fs::remove_file(&p);
        assert!(e.to_string().contains("FIFO"), "{e}");
        std::os::unix::fs::symlink("/", &p).unwrap();
        let e = RunLock::acquire(&id, None).unwrap_err();
        let _ = std::fs::remove_file(&p);
        assert!(e.to_string().contains("symbolic link"), "{e}");
    }
}
