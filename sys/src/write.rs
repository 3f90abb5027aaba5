//! Writing an output, one way for every command and binary:
//!
//! - a **regular file, or nothing yet** at the name: written to a private part file beside it
//!   (`.NAME.XXXXXXXXXXXX.part`, 0600, created exclusively) and renamed over the name when
//!   complete ([`Output::finish`]); until then the name holds what it held, and a part that is
//!   never finished is removed (on drop, and on a fatal signal). A replaced file keeps its mode;
//!   a new one gets 0666 less the umask. A file of another user is not replaced.
//! - a **character device or a FIFO** (`/dev/null`, `/dev/stdout`, a pipe): written directly,
//!   never replaced by a file; a FIFO nobody reads is refused instead of waited on. A block
//!   device or a socket is refused. A record ([`Output::create_record`]) must be a regular file.
//! - never a **directory**, never an **input of this process** ([`crate::read`]), never a
//!   **live run's record** ([`crate::lock::writer_of`]);
//! - the path is walked by [`crate::walk::resolve`]: no link of another user is followed and no
//!   directory of another user is written in; a link of this user's (or root's) is followed
//!   and its target replaced, the link itself kept.

use crate::walk::{self, Resolved, WalkError};
use crate::FileError;
use rustix::fs::{self as rfs, AtFlags, FileType, Mode, OFlags};
use std::ffi::{OsStr, OsString};
use std::io::Write;
use std::os::fd::OwnedFd;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Part files not yet renamed into place: removed when a signal ends the process.
static PARTS: Mutex<Vec<(u64, Arc<OwnedFd>, OsString)>> = Mutex::new(Vec::new());
static NEXT: AtomicU64 = AtomicU64::new(1);

fn register(dir: &Arc<OwnedFd>, part: &OsStr) -> u64 {
    let key = NEXT.fetch_add(1, Ordering::Relaxed);
    if let Ok(mut v) = PARTS.lock() {
        v.push((key, dir.clone(), part.to_os_string()));
    }
    key
}

fn unregister(key: u64) {
    if let Ok(mut v) = PARTS.lock() {
        v.retain(|(k, _, _)| *k != key);
    }
}

/// Removes every part file of this process not yet renamed into place (a fatal signal).
pub fn remove_all_parts() {
    // try_lock: a signal that arrives while the list is being changed must not deadlock.
    if let Ok(v) = PARTS.try_lock() {
        for (_, dir, part) in v.iter() {
            let _ = rfs::unlinkat(&**dir, part, AtFlags::empty());
        }
    }
}

/// A file being written (see the module's rules). Write to it, then [`Output::finish`].
#[derive(Debug)]
pub struct Output {
    what: String,
    given: PathBuf,
    sink: Option<Sink>,
}

#[derive(Debug)]
enum Sink {
    Replace {
        pending: Pending,
        w: std::io::BufWriter<std::fs::File>,
    },
    Direct {
        w: std::io::BufWriter<std::fs::File>,
        /// The reader of a pipe went away: what follows is dropped, as on a closed stdout.
        gone: bool,
    },
    /// A file appended to in place (a resumable sweep's CSV: its rows are its progress).
    Append {
        w: std::io::BufWriter<std::fs::File>,
    },
}

/// A part file waiting to be renamed into place; removed on drop unless committed or settled.
#[derive(Debug)]
pub struct Pending {
    what: String,
    given: PathBuf,
    dir: Arc<OwnedFd>,
    dir_path: PathBuf,
    name: OsString,
    part: OsString,
    /// The mode of the file it replaces (kept), or `None`: 0666 less the umask.
    mode: Option<u32>,
    key: u64,
    armed: bool,
}

fn walk_refusal(what: &str, path: &Path, e: WalkError) -> FileError {
    FileError::refused(what, path, e.to_string())
}

impl Output {
    /// Opens `path` for writing a text or image output (CSV, PNG, Markdown): devices and pipes
    /// are written directly. `what` names the option in messages (`--csv`).
    pub fn create(path: &Path, what: &str) -> Result<Self, FileError> {
        open(path, what, false, 0)
    }

    /// Opens `path` for a record (MCAP): a regular file, written beside and renamed; the writer
    /// seeks back, so a device or a pipe is refused. Returns the part's open file and its
    /// pending rename.
    pub fn create_record(path: &Path, what: &str) -> Result<(std::fs::File, Pending), FileError> {
        match open(path, what, true, 0)?.sink.take() {
            Some(Sink::Replace { pending, w }) => {
                let f = w
                    .into_inner()
                    .map_err(|e| FileError::failed(what, path, e.error()))?;
                Ok((f, pending))
            }
            _ => Err(FileError::refused(what, path, "is not a regular file")),
        }
    }

    /// Whether this output goes straight to a device or a pipe (nothing is renamed).
    pub fn is_direct(&self) -> bool {
        matches!(self.sink, Some(Sink::Direct { .. }))
    }

    /// Flushes the output; a file is synced, given its mode and renamed into place.
    pub fn finish(mut self) -> Result<(), FileError> {
        match self.sink.take() {
            Some(Sink::Replace { pending, w }) => {
                let f = w
                    .into_inner()
                    .map_err(|e| FileError::failed(&self.what, &self.given, e.error()))?;
                pending.commit(&f)
            }
            Some(Sink::Direct { mut w, gone }) => match w.flush() {
                Err(e) if !gone && e.kind() != std::io::ErrorKind::BrokenPipe => {
                    Err(FileError::failed(&self.what, &self.given, &e))
                }
                _ => Ok(()),
            },
            Some(Sink::Append { w }) => {
                let f = w
                    .into_inner()
                    .map_err(|e| FileError::failed(&self.what, &self.given, e.error()))?;
                f.sync_all()
                    .map_err(|e| FileError::failed(&self.what, &self.given, &e))
            }
            None => Ok(()),
        }
    }

    /// Opens `path` to append to it in place (a resumable sweep's CSV, whose rows are its
    /// progress), checked like [`Output::create`]: a regular file of this user's (its text
    /// returned, at most `kind`'s cap, so the caller can check it before writing a byte), or
    /// nothing yet (made, 0666 less the umask; `Some("")`), or a device or a pipe (written
    /// directly; `None`: nothing to resume).
    pub fn append(
        path: &Path,
        what: &str,
        kind: crate::Kind,
    ) -> Result<(Self, Option<String>), FileError> {
        let o = open(path, what, false, 0)?;
        let Output {
            what: w,
            given,
            mut sink,
        } = o;
        match sink.take() {
            Some(Sink::Replace { pending, w: part }) => {
                // The checks passed: the name is (or becomes) a regular file. The part is not
                // used; the file itself is appended to.
                drop(part);
                let existed = pending.mode.is_some();
                let flags = OFlags::RDWR | OFlags::APPEND | OFlags::NOFOLLOW | OFlags::CLOEXEC;
                let fd = if existed {
                    rfs::openat(&*pending.dir, &pending.name, flags, Mode::empty())
                } else {
                    rfs::openat(
                        &*pending.dir,
                        &pending.name,
                        flags | OFlags::CREATE | OFlags::EXCL,
                        Mode::from_raw_mode(0o666),
                    )
                }
                .map_err(|e| FileError::refused(&w, &given, crate::io_text(&e.into())))?;
                drop(pending);
                let mut f = std::fs::File::from(fd);
                let mut text = Vec::new();
                use std::io::Read as _;
                (&mut f)
                    .take(kind.cap.saturating_add(1))
                    .read_to_end(&mut text)
                    .map_err(|e| FileError::failed(&w, &given, &e))?;
                if text.len() as u64 > kind.cap {
                    return Err(FileError::refused(
                        &w,
                        &given,
                        format!("is over {} bytes: not the CSV of a sweep", kind.cap),
                    ));
                }
                let text = String::from_utf8(text).map_err(|_| {
                    FileError::refused(&w, &given, "is not UTF-8 text: not the CSV of a sweep")
                })?;
                Ok((
                    Output {
                        what: w,
                        given,
                        sink: Some(Sink::Append {
                            w: std::io::BufWriter::new(f),
                        }),
                    },
                    Some(text),
                ))
            }
            other => Ok((
                Output {
                    what: w,
                    given,
                    sink: other,
                },
                None,
            )),
        }
    }

    /// Cuts an appended file to `len` bytes (a last row cut short by a crash).
    pub fn truncate(&mut self, len: u64) -> Result<(), FileError> {
        if let Some(Sink::Append { w }) = &mut self.sink {
            w.flush()
                .and_then(|()| w.get_ref().set_len(len))
                .map_err(|e| FileError::failed(&self.what, &self.given, &e))?;
        }
        Ok(())
    }

    /// The path as given.
    pub fn path(&self) -> &Path {
        &self.given
    }
}

impl Write for Output {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match &mut self.sink {
            Some(Sink::Replace { w, .. } | Sink::Append { w }) => w.write(buf),
            Some(Sink::Direct { w, gone }) => {
                if *gone {
                    return Ok(buf.len());
                }
                match w.write(buf) {
                    Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                        *gone = true;
                        Ok(buf.len())
                    }
                    r => r,
                }
            }
            None => Err(std::io::Error::other("output already finished")),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.sink {
            Some(Sink::Replace { w, .. } | Sink::Append { w }) => w.flush(),
            Some(Sink::Direct { w, gone }) => match w.flush() {
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                    *gone = true;
                    Ok(())
                }
                r if *gone => r.or(Ok(())),
                r => r,
            },
            None => Ok(()),
        }
    }
}

fn open(path: &Path, what: &str, record: bool, depth: u32) -> Result<Output, FileError> {
    let refuse = |r: String| FileError::refused(what, path, r);
    let bytes = path.as_os_str().as_bytes();
    if bytes.is_empty() {
        return Err(refuse("names no file".into()));
    }
    if bytes.ends_with(b"/") || path.file_name().is_none() {
        return Err(refuse("names a directory, not a file".into()));
    }
    let r = walk::resolve(path).map_err(|e| walk_refusal(what, path, e))?;
    if r.name.is_empty() {
        return Err(refuse("is a directory".into()));
    }
    let real = r.path();
    if let Some(run) = crate::lock::writer_of(&real) {
        return Err(refuse(format!(
            "is the record run {run} is writing: choose another file"
        )));
    }
    let Some(st) = r.stat else {
        return replace(r, None, what, path);
    };
    let kind = crate::type_name(st.st_mode);
    match FileType::from_raw_mode(st.st_mode) {
        FileType::Directory => Err(refuse("is a directory".into())),
        FileType::RegularFile => {
            if let Some(input) = crate::read::input_at(st.st_dev, st.st_ino) {
                let named = if input == path {
                    String::new()
                } else {
                    format!(" ({})", input.display())
                };
                return Err(refuse(format!(
                    "is an input of this command{named}: writing it would destroy it; choose another file"
                )));
            }
            if st.st_uid != walk::me() {
                return Err(refuse(format!(
                    "belongs to uid {} (another user): not replaced; choose another file",
                    st.st_uid
                )));
            }
            replace(r, Some(st.st_mode & 0o7777), what, path)
        }
        FileType::CharacterDevice | FileType::Fifo if record => Err(refuse(format!(
            "is {kind}: a record is written to a regular file (its writer seeks back) and renamed into place"
        ))),
        FileType::CharacterDevice | FileType::Fifo => {
            let fd = rfs::openat(
                &*r.dir.fd,
                &r.name,
                OFlags::WRONLY | OFlags::NONBLOCK | OFlags::NOCTTY | OFlags::NOFOLLOW | OFlags::CLOEXEC,
                Mode::empty(),
            )
            .map_err(|e| open_refusal(what, path, e))?;
            direct(fd, what, path)
        }
        FileType::Symlink if r.magic => through_kernel(&r, what, path, record, depth),
        FileType::BlockDevice => Err(refuse(
            "is a block device: never written (a disk is not an output)".into(),
        )),
        _ => Err(refuse(format!("is {kind}: cannot be written"))),
    }
}

fn open_refusal(what: &str, path: &Path, e: rustix::io::Errno) -> FileError {
    if e == rustix::io::Errno::NXIO {
        FileError::refused(
            what,
            path,
            "is a FIFO that no process reads: start its reader first",
        )
    } else {
        FileError::refused(what, path, crate::io_text(&e.into()))
    }
}

fn direct(fd: OwnedFd, what: &str, path: &Path) -> Result<Output, FileError> {
    // Opened non-blocking (a FIFO without a reader is refused, not waited on); written blocking.
    let fl = rfs::fcntl_getfl(&fd).map_err(|e| FileError::failed(what, path, &e.into()))?;
    rfs::fcntl_setfl(&fd, fl - OFlags::NONBLOCK)
        .map_err(|e| FileError::failed(what, path, &e.into()))?;
    Ok(Output {
        what: what.to_string(),
        given: path.to_path_buf(),
        sink: Some(Sink::Direct {
            w: std::io::BufWriter::new(std::fs::File::from(fd)),
            gone: false,
        }),
    })
}

/// A procfs link (`/dev/stdout` → `/proc/self/fd/1`): opened through the kernel; a pipe or a
/// terminal is written directly, a regular file is written as its real path.
fn through_kernel(
    r: &Resolved,
    what: &str,
    path: &Path,
    record: bool,
    depth: u32,
) -> Result<Output, FileError> {
    let refuse = |s: String| FileError::refused(what, path, s);
    let fd = rfs::openat(
        &*r.dir.fd,
        &r.name,
        OFlags::WRONLY | OFlags::NONBLOCK | OFlags::NOCTTY | OFlags::CLOEXEC,
        Mode::empty(),
    )
    .map_err(|e| open_refusal(what, path, e))?;
    let st = rfs::fstat(&fd).map_err(|e| refuse(crate::io_text(&e.into())))?;
    match FileType::from_raw_mode(st.st_mode) {
        FileType::RegularFile => {
            let real = rfs::readlinkat(
                rfs::CWD,
                format!("/proc/self/fd/{}", fd_number(&fd)),
                Vec::new(),
            )
            .map_err(|e| refuse(crate::io_text(&e.into())))?;
            let real = PathBuf::from(OsStr::from_bytes(real.as_bytes()));
            if depth > 3
                || !real.is_absolute()
                || real.as_os_str().as_bytes().ends_with(b" (deleted)")
            {
                return Err(refuse(format!(
                    "leads to {}, which cannot be replaced by name",
                    real.display()
                )));
            }
            drop(fd);
            open(&real, what, record, depth + 1).map(|mut o| {
                o.given = path.to_path_buf();
                o
            })
        }
        FileType::CharacterDevice | FileType::Fifo if !record => direct(fd, what, path),
        _ => Err(refuse(format!(
            "leads to {}{}",
            crate::type_name(st.st_mode),
            if record {
                ": a record is written to a regular file"
            } else {
                ": cannot be written"
            }
        ))),
    }
}

fn fd_number(fd: &OwnedFd) -> i32 {
    use std::os::fd::AsRawFd;
    fd.as_raw_fd()
}

fn random_tag() -> u64 {
    let mut b = [0u8; 8];
    if rustix::rand::getrandom(&mut b, rustix::rand::GetRandomFlags::empty()).is_err() {
        // No entropy: a counter and the pid still make a name nobody else holds (O_EXCL).
        return u64::from(std::process::id()) << 20 | NEXT.fetch_add(1, Ordering::Relaxed);
    }
    u64::from_le_bytes(b) & 0xffff_ffff_ffff
}

/// The part file's name beside `name` (cut to keep within the 255-byte name limit).
fn part_name(name: &OsStr) -> OsString {
    let b = name.as_bytes();
    let keep = &b[..b.len().min(200)];
    let mut s = OsString::from(".");
    s.push(OsStr::from_bytes(keep));
    s.push(format!(".{:012x}.part", random_tag()));
    s
}

fn replace(r: Resolved, mode: Option<u32>, what: &str, path: &Path) -> Result<Output, FileError> {
    for _ in 0..16 {
        let part = part_name(&r.name);
        match rfs::openat(
            &*r.dir.fd,
            &part,
            OFlags::WRONLY | OFlags::CREATE | OFlags::EXCL | OFlags::NOFOLLOW | OFlags::CLOEXEC,
            Mode::from_raw_mode(0o600),
        ) {
            Ok(fd) => {
                let key = register(&r.dir.fd, &part);
                let pending = Pending {
                    what: what.to_string(),
                    given: path.to_path_buf(),
                    dir: r.dir.fd.clone(),
                    dir_path: r.dir.path.clone(),
                    name: r.name.clone(),
                    part,
                    mode,
                    key,
                    armed: true,
                };
                return Ok(Output {
                    what: what.to_string(),
                    given: path.to_path_buf(),
                    sink: Some(Sink::Replace {
                        pending,
                        w: std::io::BufWriter::new(std::fs::File::from(fd)),
                    }),
                });
            }
            Err(rustix::io::Errno::EXIST) => continue,
            Err(e) => {
                return Err(FileError::refused(
                    what,
                    path,
                    format!(
                        "cannot create a file in {}: {}",
                        r.dir.path.display(),
                        crate::io_text(&e.into())
                    ),
                ))
            }
        }
    }
    Err(FileError::refused(
        what,
        path,
        format!(
            "cannot create a file in {}: every name tried exists",
            r.dir.path.display()
        ),
    ))
}

impl Pending {
    /// The part file's path (handed to the process that writes it).
    pub fn part_path(&self) -> PathBuf {
        self.dir_path.join(&self.part)
    }

    /// The resolved path the part becomes.
    pub fn target(&self) -> PathBuf {
        self.dir_path.join(&self.name)
    }

    fn mode(&self) -> u32 {
        self.mode.unwrap_or(0o666 & !crate::umask::umask())
    }

    fn failed(&self, e: std::io::Error) -> FileError {
        FileError::failed(&self.what, &self.given, &e)
    }

    /// Syncs the written part (on disk before it gets its name: a crash never leaves an empty
    /// file under the name), gives it its mode and renames it into place.
    pub fn commit(mut self, f: &std::fs::File) -> Result<(), FileError> {
        f.sync_all().map_err(|e| self.failed(e))?;
        rfs::fchmod(f, Mode::from_raw_mode(self.mode())).map_err(|e| self.failed(e.into()))?;
        rfs::renameat(&*self.dir, &self.part, &*self.dir, &self.name)
            .map_err(|e| self.failed(e.into()))?;
        self.disarm();
        Ok(())
    }

    /// After the writer is gone (killed, or a write error): what reached the disk is kept
    /// under the name (a record reads to its last chunk), an empty part removed. `Ok(false)`:
    /// there was no part (the writer renamed it).
    pub fn settle(mut self) -> Result<bool, FileError> {
        let st = match rfs::statat(&*self.dir, &self.part, AtFlags::SYMLINK_NOFOLLOW) {
            Ok(st) => st,
            Err(rustix::io::Errno::NOENT) => {
                self.disarm();
                return Ok(false);
            }
            Err(e) => return Err(self.failed(e.into())),
        };
        if st.st_size == 0 || FileType::from_raw_mode(st.st_mode) != FileType::RegularFile {
            let _ = rfs::unlinkat(&*self.dir, &self.part, AtFlags::empty());
        } else {
            rfs::chmodat(
                &*self.dir,
                &self.part,
                Mode::from_raw_mode(self.mode()),
                AtFlags::empty(),
            )
            .map_err(|e| self.failed(e.into()))?;
            rfs::renameat(&*self.dir, &self.part, &*self.dir, &self.name)
                .map_err(|e| self.failed(e.into()))?;
        }
        self.disarm();
        Ok(true)
    }

    /// Opens a part another process made for `out` (`emslev run` makes the recorder's): it
    /// must sit in `out`'s directory, be a regular file of this user's with one link.
    pub fn adopt(out: &Path, part: &Path, what: &str) -> Result<(std::fs::File, Self), FileError> {
        let refuse = |s: String| FileError::refused(what, out, s);
        let r = walk::resolve(out).map_err(|e| walk_refusal(what, out, e))?;
        let pr = walk::resolve(part).map_err(|e| walk_refusal("--part", part, e))?;
        let same_dir = |a: &OwnedFd, b: &OwnedFd| match (rfs::fstat(a), rfs::fstat(b)) {
            (Ok(x), Ok(y)) => (x.st_dev, x.st_ino) == (y.st_dev, y.st_ino),
            _ => false,
        };
        if r.name.is_empty() || pr.name.is_empty() || !same_dir(&r.dir.fd, &pr.dir.fd) {
            return Err(refuse(format!(
                "--part {} is not a file beside it",
                part.display()
            )));
        }
        if let Some(st) = &r.stat {
            if let Some(input) = crate::read::input_at(st.st_dev, st.st_ino) {
                return Err(refuse(format!(
                    "is an input of this command ({}): writing it would destroy it; choose another file",
                    input.display()
                )));
            }
            if FileType::from_raw_mode(st.st_mode) != FileType::RegularFile {
                return Err(refuse(format!(
                    "is {}: a record is written to a regular file",
                    crate::type_name(st.st_mode)
                )));
            }
        }
        let fd = rfs::openat(
            &*r.dir.fd,
            &pr.name,
            OFlags::WRONLY | OFlags::TRUNC | OFlags::NOFOLLOW | OFlags::NONBLOCK | OFlags::CLOEXEC,
            Mode::empty(),
        )
        .map_err(|e| {
            refuse(format!(
                "--part {}: {}",
                part.display(),
                crate::io_text(&e.into())
            ))
        })?;
        let st = rfs::fstat(&fd).map_err(|e| refuse(crate::io_text(&e.into())))?;
        if FileType::from_raw_mode(st.st_mode) != FileType::RegularFile
            || st.st_uid != walk::me()
            || st.st_nlink != 1
        {
            return Err(refuse(format!(
                "--part {}: not a private file of this user's",
                part.display()
            )));
        }
        let mode = r
            .stat
            .filter(|s| FileType::from_raw_mode(s.st_mode) == FileType::RegularFile)
            .map(|s| s.st_mode & 0o7777);
        let key = register(&r.dir.fd, &pr.name);
        Ok((
            std::fs::File::from(fd),
            Self {
                what: what.to_string(),
                given: out.to_path_buf(),
                dir: r.dir.fd.clone(),
                dir_path: r.dir.path.clone(),
                name: r.name,
                part: pr.name,
                mode,
                key,
                armed: true,
            },
        ))
    }

    /// Leaves the part where it is when this handle goes (another process settles it).
    pub fn release(mut self) {
        self.disarm();
    }

    fn disarm(&mut self) {
        self.armed = false;
        unregister(self.key);
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        if self.armed {
            let _ = rfs::unlinkat(&*self.dir, &self.part, AtFlags::empty());
            unregister(self.key);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn an_appended_file_is_read_back_first_and_a_device_is_not() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("sweep.csv");
        let (mut o, t) = Output::append(&p, "--csv", crate::Kind::SWEEP_CSV).unwrap();
        assert_eq!(t.as_deref(), Some(""));
        writeln!(o, "h").unwrap();
        writeln!(o, "1,cut").unwrap();
        o.finish().unwrap();
        let (mut o, t) = Output::append(&p, "--csv", crate::Kind::SWEEP_CSV).unwrap();
        assert_eq!(t.as_deref(), Some("h\n1,cut\n"));
        o.truncate(2).unwrap();
        writeln!(o, "2").unwrap();
        o.finish().unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "h\n2\n");
        assert_eq!(entries(d.path()), vec!["sweep.csv"]);
        let (o, t) =
            Output::append(Path::new("/dev/null"), "--csv", crate::Kind::SWEEP_CSV).unwrap();
        assert!(t.is_none() && o.is_direct());
    }

    fn entries(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_file_is_written_beside_and_renamed_and_an_unfinished_one_leaves_nothing() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("out.csv");
        std::fs::write(&p, "old\n").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o640)).unwrap();
        let mut o = Output::create(&p, "--csv").unwrap();
        writeln!(o, "new").unwrap();
        o.flush().unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old\n");
        assert_eq!(entries(d.path()).len(), 2);
        o.finish().unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new\n");
        assert_eq!(
            std::fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            0o640
        );
        assert_eq!(entries(d.path()), vec!["out.csv"]);
        let mut o = Output::create(&p, "--csv").unwrap();
        writeln!(o, "lost").unwrap();
        drop(o);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new\n");
        assert_eq!(entries(d.path()), vec!["out.csv"]);
    }

    #[test]
    fn devices_are_written_directly_and_never_replaced() {
        let mut o = Output::create(Path::new("/dev/null"), "--csv").unwrap();
        assert!(o.is_direct());
        writeln!(o, "x").unwrap();
        o.finish().unwrap();
        let m = std::fs::symlink_metadata("/dev/null").unwrap();
        use std::os::unix::fs::FileTypeExt;
        assert!(m.file_type().is_char_device());
        let e = Output::create_record(Path::new("/dev/null"), "--out").unwrap_err();
        assert!(e.reason.contains("regular file"), "{e}");
        let e = Output::create(Path::new("/"), "--csv").unwrap_err();
        assert!(e.reason.contains("directory"), "{e}");
    }

    #[test]
    fn a_fifo_nobody_reads_is_refused_and_one_that_is_read_is_written() {
        let d = tempfile::tempdir().unwrap();
        let fifo = d.path().join("f");
        rfs::mknodat(
            rfs::CWD,
            &fifo,
            FileType::Fifo,
            Mode::from_raw_mode(0o600),
            0,
        )
        .unwrap();
        let e = Output::create(&fifo, "--csv").unwrap_err();
        assert!(e.reason.contains("no process reads"), "{e}");
        let f2 = fifo.clone();
        let reader = std::thread::spawn(move || std::fs::read_to_string(f2).unwrap());
        let mut o = loop {
            match Output::create(&fifo, "--csv") {
                Ok(o) => break o,
                Err(_) => std::thread::sleep(std::time::Duration::from_millis(5)),
            }
        };
        writeln!(o, "through").unwrap();
        o.finish().unwrap();
        assert_eq!(reader.join().unwrap(), "through\n");
        use std::os::unix::fs::FileTypeExt;
        assert!(std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo());
    }

    #[test]
    fn an_input_is_never_an_output_and_a_link_keeps_its_place() {
        let d = tempfile::tempdir().unwrap();
        let inp = d.path().join("in.toml");
        std::fs::write(&inp, "x = 1\n").unwrap();
        crate::read::read_text(&inp, crate::Kind::SCENARIO).unwrap();
        let e = Output::create(&d.path().join("./in.toml"), "--csv").unwrap_err();
        assert!(e.reason.contains("input of this command"), "{e}");
        let l = d.path().join("link");
        std::os::unix::fs::symlink("in.toml", &l).unwrap();
        assert!(Output::create(&l, "--csv").is_err());
        let t = d.path().join("target.csv");
        let l2 = d.path().join("latest.csv");
        std::os::unix::fs::symlink("target.csv", &l2).unwrap();
        let mut o = Output::create(&l2, "--csv").unwrap();
        writeln!(o, "via link").unwrap();
        o.finish().unwrap();
        assert_eq!(std::fs::read_to_string(&t).unwrap(), "via link\n");
        assert!(std::fs::symlink_metadata(&l2)
            .unwrap()
            .file_type()
            .is_symlink());
    }

    #[test]
    fn a_record_part_is_settled_when_its_writer_is_gone() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("r.mcap");
        let (mut f, pending) = Output::create_record(&p, "--out").unwrap();
        let part = pending.part_path();
        assert!(part.exists());
        f.write_all(b"partial").unwrap();
        drop(f);
        assert!(pending.settle().unwrap());
        assert_eq!(std::fs::read(&p).unwrap(), b"partial");
        let (_f, pending) = Output::create_record(&p, "--out").unwrap();
        let part = pending.part_path();
        let (mut f2, adopted) = Pending::adopt(&p, &part, "--out").unwrap();
        f2.write_all(b"whole").unwrap();
        adopted.commit(&f2).unwrap();
        assert!(!pending.settle().unwrap());
        assert_eq!(std::fs::read(&p).unwrap(), b"whole");
        assert_eq!(entries(d.path()), vec!["r.mcap"]);
    }
}
