//! The process: what every binary's `main` does first ([`init`]), the umask, and signals.
//!
//! Signals SIGINT, SIGTERM and SIGHUP end a command in one of two ways, the same in every
//! binary:
//! - by default the part files of unfinished outputs are removed ([`crate::write`]) and the
//!   process exits with 128 + the signal number (130 for Ctrl-C): no `.part` file stays, no
//!   output is left half-written under its name;
//! - a command that stops in order (a run, a node, a live server) calls [`orderly_stop`] with
//!   its stop flag: from then on the signals set the flag and the command finishes what it
//!   must (a record renamed into place) and chooses its exit status.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, Once};

static FLAGS: Mutex<Vec<Arc<AtomicBool>>> = Mutex::new(Vec::new());
static HANDLER: Once = Once::new();

/// The first thing every binary's `main` does:
/// - a closed standard stream (0, 1 or 2: `cmd >&-`) is reopened on `/dev/null`, so that no file
///   the process opens later takes its number and receives its output;
/// - the umask is read (a replaced output keeps its mode, a new one gets 0666 less the umask);
/// - signals get their default handling (module docs).
pub fn init() {
    reopen_closed_std_streams();
    let _ = crate::umask::umask();
    install();
}

fn reopen_closed_std_streams() {
    // The lowest free descriptor is taken by an open: a /dev/null that lands on 0, 1 or 2
    // fills a closed standard stream and is kept open for the process's life.
    for _ in 0..3 {
        let Ok(f) = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open("/dev/null")
        else {
            return;
        };
        let fd: std::os::fd::OwnedFd = f.into();
        use std::os::fd::AsRawFd;
        if fd.as_raw_fd() > 2 {
            return;
        }
        std::mem::forget(fd);
    }
}

fn install() {
    HANDLER.call_once(|| {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
        let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
            return;
        };
        let _ = std::thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                for sig in signals.forever() {
                    let flags = FLAGS.lock().map(|f| f.clone()).unwrap_or_default();
                    if flags.is_empty() {
                        crate::write::remove_all_parts();
                        crate::dir::remove_all_dirs();
                        crate::lock::remove_held();
                        std::process::exit(128 + sig);
                    }
                    for f in flags {
                        f.store(true, Ordering::SeqCst);
                    }
                }
            });
    });
}

/// From now on SIGINT, SIGTERM and SIGHUP set `flag` instead of ending the process: the
/// command stops in order.
pub fn orderly_stop(flag: Arc<AtomicBool>) {
    install();
    // Set in the handler itself too, before the interrupted call returns: a wait that a
    // signal cuts short (EINTR) then sees the stop, not an error.
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    for sig in [SIGINT, SIGTERM, SIGHUP] {
        let _ = signal_hook::flag::register(sig, flag.clone());
    }
    if let Ok(mut f) = FLAGS.lock() {
        f.push(flag);
    }
}
