//! The process's umask, read without changing it.

use std::sync::OnceLock;

/// The process's umask (read once from /proc/self/status, which does not change it; 022 if
/// that cannot be read).
pub fn umask() -> u32 {
    static U: OnceLock<u32> = OnceLock::new();
    *U.get_or_init(|| {
        std::fs::read_to_string("/proc/self/status")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find_map(|l| l.strip_prefix("Umask:"))
                    .and_then(|v| u32::from_str_radix(v.trim(), 8).ok())
            })
            .unwrap_or(0o022)
    })
}
