//! The record's file: checked before any node starts, written under a private temporary name
//! beside it and renamed into place when complete, so a run that did not finish its record,
//! a concurrent run, or a file deleted under it can never pass for a finished record.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// Why an `--out` path is refused.
#[derive(Debug, thiserror::Error)]
#[error("--out {path}: {reason}")]
pub struct OutError {
    /// The path as given.
    pub path: String,
    /// What is wrong with it.
    pub reason: String,
}

/// The directory a file path is in (`.` for a bare name).
pub fn parent_of(out: &Path) -> PathBuf {
    match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// The absolute path `out` names (its directory resolved, the name kept): how two runs are
/// compared for writing the same record.
pub fn resolved(out: &Path) -> Option<PathBuf> {
    let dir = std::fs::canonicalize(parent_of(out)).ok()?;
    Some(dir.join(out.file_name()?))
}

/// Checks a record path before anything starts: a file name in an existing, writable
/// directory; not a directory, device or pipe (e.g. `/dev/full`); not one of `not_these`
/// (the scenario file).
pub fn check(out: &Path, not_these: &[&Path]) -> Result<(), OutError> {
    let err = |reason: String| OutError {
        path: out.display().to_string(),
        reason,
    };
    if out.file_name().is_none() {
        return Err(err("names no file".into()));
    }
    let dir = parent_of(out);
    match std::fs::metadata(&dir) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => return Err(err(format!("{} is not a directory", dir.display()))),
        Err(e) => return Err(err(format!("directory {}: {e}", dir.display()))),
    }
    if nix::unistd::access(
        &dir,
        nix::unistd::AccessFlags::W_OK | nix::unistd::AccessFlags::X_OK,
    )
    .is_err()
    {
        return Err(err(format!("directory {} is not writable", dir.display())));
    }
    if let Ok(m) = std::fs::metadata(out) {
        if m.is_dir() {
            return Err(err("is a directory".into()));
        }
        if !m.is_file() {
            return Err(err(
                "is not a regular file (a device or a pipe); a record is written to a file and renamed into place".into(),
            ));
        }
        for other in not_these {
            if let Ok(o) = std::fs::metadata(other) {
                if o.dev() == m.dev() && o.ino() == m.ino() {
                    return Err(err(format!(
                        "is the scenario file {}; it would be overwritten",
                        other.display()
                    )));
                }
            }
        }
    }
    Ok(())
}

/// A private temporary file beside `out` (`.NAME.XXXXXX.part`, mode 0600, created
/// exclusively: nothing prepared at a predictable path is followed), kept until
/// [`commit`] renames it into place.
pub fn create_part(out: &Path) -> std::io::Result<PathBuf> {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "record".into());
    let f = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".part")
        .tempfile_in(parent_of(out))?;
    let (_, p) = f.keep().map_err(|e| e.error)?;
    Ok(p)
}

/// Opens a part file for writing without following a symlink.
pub fn open_part(part: &Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .write(true)
        .truncate(true)
        .custom_flags(nix::libc::O_NOFOLLOW)
        .open(part)
}

/// Moves a finished (or, after a crash, partial) part into place as `out` (mode 0644).
pub fn commit(part: &Path, out: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(part, std::fs::Permissions::from_mode(0o644))?;
    std::fs::rename(part, out)
}

/// After the writer is gone: a part it left (killed, a write error) holds what reached the
/// disk — kept under the record's name (it reads to its last chunk), or removed when empty.
/// `Ok(false)`: there was no part (the record was finished and renamed).
pub fn settle_part(part: &Path, out: &Path) -> std::io::Result<bool> {
    let Ok(m) = std::fs::metadata(part) else {
        return Ok(false);
    };
    if m.len() == 0 {
        std::fs::remove_file(part)?;
    } else {
        commit(part, out)?;
    }
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_that_cannot_hold_a_record_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let ok = d.path().join("r.mcap");
        assert!(check(&ok, &[]).is_ok());
        assert!(check(d.path(), &[])
            .unwrap_err()
            .reason
            .contains("directory"));
        let missing = d.path().join("no/such/r.mcap");
        assert!(check(&missing, &[]).unwrap_err().reason.contains("no/such"));
        let e = check(Path::new("/dev/full"), &[]).unwrap_err();
        assert!(e.reason.contains("not a regular file"), "{e}");
        let sc = d.path().join("s.toml");
        std::fs::write(&sc, "").unwrap();
        assert!(check(&sc, &[&sc]).unwrap_err().reason.contains("scenario"));
        // The part: private, beside the target, renamed into place.
        let p = create_part(&ok).unwrap();
        assert_eq!(p.parent(), ok.parent());
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(
            std::fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            0o600
        );
        std::fs::write(&p, b"x").unwrap();
        commit(&p, &ok).unwrap();
        assert!(!p.exists() && ok.exists());
    }
}
