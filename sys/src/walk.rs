//! A checked walk down a path, one component at a time on open directory descriptors (the
//! `*at()` calls): every directory entered and every symbolic link followed must belong to
//! this user or to root, as ssh insists for the files it trusts. A link planted by another
//! user is never followed and a directory another user owns is never written in, whatever
//! the kernel's `protected_symlinks` setting; the directory reached is held open, so renaming
//! a component afterwards changes nothing for the file written in it.

use rustix::fs::{self as rfs, AtFlags, FileType, Mode, OFlags, Stat};
use std::collections::VecDeque;
use std::ffi::{OsStr, OsString};
use std::os::fd::{AsFd, OwnedFd};
use std::os::unix::ffi::OsStrExt;
use std::path::{Component, Path, PathBuf};
use std::sync::Arc;

/// Most symbolic links one walk follows (the kernel's own limit, `ELOOP`).
pub const MAX_LINKS: usize = 40;

/// The effective user id of this process.
pub fn me() -> u32 {
    rustix::process::geteuid().as_raw()
}

/// Whether a directory or link owned by `uid` may be entered or followed: this user's or root's.
pub fn trusted(uid: u32) -> bool {
    uid == me() || uid == 0
}

/// An open directory reached by a checked walk, and the path it was reached by.
#[derive(Debug, Clone)]
pub struct Dir {
    /// The directory (`O_PATH`), shared with the clean-up registry.
    pub fd: Arc<OwnedFd>,
    /// The directory's path with every link resolved (for messages and lock files).
    pub path: PathBuf,
}

/// Where a checked walk ended: the final name in its directory and what is there.
#[derive(Debug)]
pub struct Resolved {
    /// The directory holding `name`.
    pub dir: Dir,
    /// The final name (not `.` or `..`).
    pub name: OsString,
    /// What is at `name` (not following a link), `None` when nothing is.
    pub stat: Option<Stat>,
    /// `name` is a link on procfs (`/proc/self/fd/1`, what `/dev/stdout` points to): its target
    /// is a kernel object, opened through the kernel, not a path.
    pub magic: bool,
}

impl Resolved {
    /// The resolved path of the final name.
    pub fn path(&self) -> PathBuf {
        self.dir.path.join(&self.name)
    }
}

/// Why a walk stopped.
#[derive(Debug, thiserror::Error)]
pub enum WalkError {
    /// A directory or link of another user on the way.
    #[error("{path} is a {what} of uid {uid} (another user): not {verb} (ssh's rule: only this user's or root's)", verb = if *.what == "symbolic link" { "followed" } else { "entered" })]
    Foreign {
        /// "directory" or "symbolic link".
        what: &'static str,
        /// The component's path.
        path: PathBuf,
        /// Its owner.
        uid: u32,
    },
    /// More than [`MAX_LINKS`] links, or a loop.
    #[error("{0}: too many levels of symbolic links (a loop?)")]
    Loop(PathBuf),
    /// A component that should be a directory is something else.
    #[error("{0} is not a directory")]
    NotDir(PathBuf),
    /// A component that should be there is not, or could not be opened.
    #[error("{path}: {source}")]
    Io {
        /// The component's path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

enum Step {
    Root,
    Parent,
    Name(OsString),
}

fn steps(p: &Path) -> VecDeque<Step> {
    p.components()
        .filter_map(|c| match c {
            Component::RootDir => Some(Step::Root),
            Component::ParentDir => Some(Step::Parent),
            Component::Normal(n) => Some(Step::Name(n.to_os_string())),
            Component::CurDir | Component::Prefix(_) => None,
        })
        .collect()
}

fn io(path: &Path, e: rustix::io::Errno) -> WalkError {
    WalkError::Io {
        path: path.to_path_buf(),
        source: e.into(),
    }
}

fn open_dir_at<Fd: AsFd>(at: Fd, name: &OsStr, shown: &Path) -> Result<OwnedFd, WalkError> {
    rfs::openat(
        at,
        name,
        OFlags::PATH | OFlags::DIRECTORY | OFlags::NOFOLLOW | OFlags::CLOEXEC,
        Mode::empty(),
    )
    .map_err(|e| io(shown, e))
}

fn start(absolute: bool) -> Result<(OwnedFd, PathBuf), WalkError> {
    if absolute {
        let fd = open_dir_at(rfs::CWD, OsStr::new("/"), Path::new("/"))?;
        return Ok((fd, PathBuf::from("/")));
    }
    let cwd = std::env::current_dir().map_err(|source| WalkError::Io {
        path: PathBuf::from("."),
        source,
    })?;
    let fd = open_dir_at(rfs::CWD, OsStr::new("."), &cwd)?;
    Ok((fd, cwd))
}

/// Whether the directory is on procfs (its links are the kernel's, not paths).
fn on_procfs(fd: &OwnedFd) -> bool {
    const PROC_SUPER_MAGIC: i64 = 0x9fa0;
    rfs::fstatfs(fd).is_ok_and(|s| s.f_type == PROC_SUPER_MAGIC)
}

/// Walks `path` down to its last component, following links (this user's or root's) on the
/// way and at the end, and entering only this user's or root's directories. The directory
/// that holds the last component must be this user's or root's too. Nothing is created.
pub fn resolve(path: &Path) -> Result<Resolved, WalkError> {
    let mut queue = steps(path);
    let (mut cur, mut shown) = start(path.is_absolute())?;
    let mut links = 0usize;
    while let Some(step) = queue.pop_front() {
        match step {
            Step::Root => {
                (cur, shown) = start(true)?;
            }
            Step::Parent => {
                let up = shown
                    .parent()
                    .map(Path::to_path_buf)
                    .unwrap_or(shown.clone());
                let fd = open_dir_at(&cur, OsStr::new(".."), &up)?;
                let st = rfs::fstat(&fd).map_err(|e| io(&up, e))?;
                if !trusted(st.st_uid) {
                    return Err(WalkError::Foreign {
                        what: "directory",
                        path: up,
                        uid: st.st_uid,
                    });
                }
                (cur, shown) = (fd, up);
            }
            Step::Name(n) => {
                let here = shown.join(&n);
                let st = match rfs::statat(&cur, &n, AtFlags::SYMLINK_NOFOLLOW) {
                    Ok(st) => st,
                    Err(rustix::io::Errno::NOENT) if queue.is_empty() => {
                        return finish(cur, shown, Some(n), None, false);
                    }
                    Err(e) => return Err(io(&here, e)),
                };
                let ft = FileType::from_raw_mode(st.st_mode);
                if ft == FileType::Symlink {
                    if !trusted(st.st_uid) {
                        return Err(WalkError::Foreign {
                            what: "symbolic link",
                            path: here,
                            uid: st.st_uid,
                        });
                    }
                    links += 1;
                    if links > MAX_LINKS {
                        return Err(WalkError::Loop(here));
                    }
                    if queue.is_empty() && on_procfs(&cur) {
                        return finish(cur, shown, Some(n), Some(st), true);
                    }
                    let target = rfs::readlinkat(&cur, &n, Vec::new()).map_err(|e| io(&here, e))?;
                    let target = PathBuf::from(OsStr::from_bytes(target.as_bytes()));
                    // A link to "." leaves the walk in the directory it is in.
                    let mut front = steps(&target);
                    while let Some(s) = front.pop_back() {
                        queue.push_front(s);
                    }
                    continue;
                }
                if queue.is_empty() {
                    return finish(cur, shown, Some(n), Some(st), false);
                }
                if ft != FileType::Directory {
                    return Err(WalkError::NotDir(here));
                }
                if !trusted(st.st_uid) {
                    return Err(WalkError::Foreign {
                        what: "directory",
                        path: here,
                        uid: st.st_uid,
                    });
                }
                let fd = open_dir_at(&cur, &n, &here)?;
                let again = rfs::fstat(&fd).map_err(|e| io(&here, e))?;
                if (again.st_dev, again.st_ino) != (st.st_dev, st.st_ino) {
                    return Err(io(&here, rustix::io::Errno::AGAIN));
                }
                (cur, shown) = (fd, here);
            }
        }
    }
    // The path ended on a directory (`.`, `..`, `/`, `dir/`): no final name.
    finish(cur, shown, None, None, false)
}

fn finish(
    cur: OwnedFd,
    shown: PathBuf,
    name: Option<OsString>,
    stat: Option<Stat>,
    magic: bool,
) -> Result<Resolved, WalkError> {
    let st = rfs::fstat(&cur).map_err(|e| io(&shown, e))?;
    if !trusted(st.st_uid) {
        return Err(WalkError::Foreign {
            what: "directory",
            path: shown,
            uid: st.st_uid,
        });
    }
    let name = name.unwrap_or_default();
    Ok(Resolved {
        dir: Dir {
            fd: Arc::new(cur),
            path: shown,
        },
        name,
        stat,
        magic,
    })
}

/// Walks to a directory (every step checked as by [`resolve`]) and opens it.
pub fn open_dir(path: &Path) -> Result<Dir, WalkError> {
    let r = resolve(path)?;
    if r.name.is_empty() {
        return Ok(r.dir);
    }
    let here = r.path();
    match r.stat.as_ref().map(|s| FileType::from_raw_mode(s.st_mode)) {
        Some(FileType::Directory) => {}
        Some(_) => return Err(WalkError::NotDir(here)),
        None => {
            return Err(WalkError::Io {
                path: here,
                source: std::io::Error::from(std::io::ErrorKind::NotFound),
            })
        }
    }
    let st = r.stat.as_ref().map_or(0, |s| s.st_uid);
    if !trusted(st) {
        return Err(WalkError::Foreign {
            what: "directory",
            path: here,
            uid: st,
        });
    }
    let fd = open_dir_at(&*r.dir.fd, &r.name, &here)?;
    Ok(Dir {
        fd: Arc::new(fd),
        path: here,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn links_are_followed_and_the_resolved_path_is_real() {
        let d = tempfile::tempdir().unwrap();
        let real = std::fs::canonicalize(d.path()).unwrap();
        std::fs::create_dir(real.join("a")).unwrap();
        std::os::unix::fs::symlink("a", real.join("l")).unwrap();
        std::os::unix::fs::symlink(real.join("l/f"), real.join("abs")).unwrap();
        let r = resolve(&real.join("l/f")).unwrap();
        assert_eq!(r.path(), real.join("a/f"));
        assert!(r.stat.is_none());
        let r = resolve(&real.join("abs")).unwrap();
        assert_eq!(r.path(), real.join("a/f"));
        let r = resolve(&real.join("a/../l/./f")).unwrap();
        assert_eq!(r.path(), real.join("a/f"));
    }

    #[test]
    fn loops_and_missing_directories_are_named() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path();
        std::os::unix::fs::symlink("y", p.join("x")).unwrap();
        std::os::unix::fs::symlink("x", p.join("y")).unwrap();
        assert!(matches!(resolve(&p.join("x")), Err(WalkError::Loop(_))));
        let e = resolve(&p.join("no/such/f")).unwrap_err();
        assert!(e.to_string().contains("no"), "{e}");
        std::fs::write(p.join("file"), "").unwrap();
        assert!(matches!(
            resolve(&p.join("file/f")),
            Err(WalkError::NotDir(_))
        ));
    }

    #[test]
    fn dev_stdout_ends_on_a_procfs_link() {
        let r = resolve(Path::new("/dev/stdout")).unwrap();
        assert!(r.magic, "{r:?}");
    }
}
