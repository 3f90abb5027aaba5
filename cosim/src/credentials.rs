//! Credentials of placed runs (Zenoh's `usrpwd` authentication): a launcher's for the agents,
//! a run's for its node-to-node links, an agent's users file. Below both the agent and the
//! Zenoh transport, which read them.

use std::path::Path;

/// A user name and password (Zenoh's `usrpwd` authentication).
#[derive(Clone, PartialEq, Eq)]
pub struct Credentials {
    /// User name.
    pub user: String,
    pub(crate) password: String,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Credentials {{ user: {:?}, password: … }}", self.user)
    }
}

impl Credentials {
    /// The password.
    pub fn password(&self) -> &str {
        &self.password
    }

    /// A fresh random credential (16 bytes from the kernel's generator, hex), for one run's
    /// links.
    pub fn random(user: &str) -> Result<Self, String> {
        use std::io::Read as _;
        let mut b = [0u8; 16];
        std::fs::File::open("/dev/urandom")
            .and_then(|mut f| f.read_exact(&mut b))
            .map_err(|e| format!("/dev/urandom: {e}"))?;
        let hex: String = b.iter().map(|x| format!("{x:02x}")).collect();
        Self::new(user, &hex)
    }

    /// Writes `user:password` to a new private file (0600).
    pub fn write_private(&self, path: &Path) -> Result<(), String> {
        use std::io::Write as _;
        use std::os::unix::fs::OpenOptionsExt;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        writeln!(f, "{}:{}", self.user, self.password)
            .map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Credentials from their parts (tests, a key store).
    pub fn new(user: &str, password: &str) -> Result<Self, String> {
        check_pair(user, password)?;
        Ok(Self {
            user: user.into(),
            password: password.into(),
        })
    }
}

fn check_pair(user: &str, password: &str) -> Result<(), String> {
    let ok = |s: &str| {
        !s.is_empty()
            && s.len() <= 256
            && s.chars()
                .all(|c| c.is_ascii_graphic() && c != ':' && c != '"' && c != '\\')
    };
    if !ok(user) {
        return Err(
            "the user name must be 1 to 256 printable characters, no `:`, `\"` or `\\`, no space"
                .into(),
        );
    }
    if !ok(password) {
        return Err(
            "the password must be 1 to 256 printable characters, no `:`, `\"` or `\\`, no space"
                .into(),
        );
    }
    Ok(())
}

/// Lines `user:password` of a secret file (blank lines skipped), read as ssh reads a key
/// (`emslev_sys::read::read_private`): the file itself (not a link), this user's, private.
fn read_pairs(path: &Path, kind: emslev_sys::Kind) -> Result<Vec<Credentials>, String> {
    let text = emslev_sys::read::read_private(path, kind)
        .map_err(|e| format!("{}: {}", e.path, e.reason))?;
    let mut v = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let (u, p) = line
            .split_once(':')
            .ok_or_else(|| format!("{}:{}: expected `user:password`", path.display(), i + 1))?;
        let c = Credentials::new(u, p).map_err(|e| format!("{}:{}: {e}", path.display(), i + 1))?;
        v.push(c);
    }
    if v.is_empty() {
        return Err(format!("{}: no `user:password` line", path.display()));
    }
    Ok(v)
}

/// Reads a launcher's credentials: one line `user:password`, in a file only its owner reads.
pub fn read_credentials(path: &Path) -> Result<Credentials, String> {
    let mut v = read_pairs(path, emslev_sys::Kind::CREDENTIALS)?;
    if v.len() > 1 {
        return Err(format!(
            "{}: {} lines; a credentials file holds one `user:password`",
            path.display(),
            v.len()
        ));
    }
    Ok(v.remove(0))
}

/// Checks an agent's users file (lines `user:password`, private); returns the user names.
pub fn check_users_file(path: &Path) -> Result<Vec<String>, String> {
    let v = read_pairs(path, emslev_sys::Kind::USERS)?;
    let mut names: Vec<String> = v.into_iter().map(|c| c.user).collect();
    let n = names.len();
    names.sort();
    names.dedup();
    if names.len() != n {
        return Err(format!("{}: a user is listed twice", path.display()));
    }
    Ok(names)
}
