//! The FMI 2.0 and 3.0 C functions emslev calls, declared from the standard's headers
//! (`fmi2FunctionTypes.h`, `fmi3FunctionTypes.h`: the co-simulation subset) and loaded from the
//! FMU's shared library with libloading.
//!
//! Why not the `fmi` crate (rust-fmi 0.8), the starting point: its `fmi-sys` generates
//! these bindings with bindgen in its build script, which needs libclang at build time — not on
//! a fresh machine, where emslev's first command must build with only a Rust toolchain (and the
//! C compiler every machine here has). The functions are few and their C types plain, so they
//! are written out here once; everything else of emslev's FMI support is safe Rust.
//!
//! Every `unsafe` block of the import is in this file; the export's are in `export.rs`.

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::path::Path;
use std::sync::atomic::{AtomicPtr, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

/// What a crash inside an FMU's library says before the process dies: the note of the
/// instance whose call is under way (its bytes and length), and the tick. Set around every call
/// into an FMU ([`Raw::note_call`]); read only by [`on_crash`].
static NOTE: AtomicPtr<u8> = AtomicPtr::new(std::ptr::null_mut());
static NOTE_LEN: AtomicUsize = AtomicUsize::new(0);
static NOTE_TICK: AtomicU64 = AtomicU64::new(0);
/// The handlers that were there before (the standard library's), put back by [`on_crash`].
static PREVIOUS: OnceLock<[nix::sys::signal::SigAction; 2]> = OnceLock::new();

/// SIGSEGV / SIGBUS during a call into an FMU: writes the instance's note and the tick to
/// stderr, puts the previous handlers back and returns, so the fault happens again and ends the
/// process as it would have (signal 11 or 7). Only async-signal-safe calls: write, sigaction.
extern "C" fn on_crash(sig: c_int) {
    let p = NOTE.load(Ordering::Acquire);
    let n = NOTE_LEN.load(Ordering::Acquire);
    if !p.is_null() {
        let mut digits = [0u8; 24];
        let mut i = digits.len();
        let mut t = NOTE_TICK.load(Ordering::Relaxed);
        loop {
            i -= 1;
            digits[i] = b'0' + (t % 10) as u8;
            t /= 10;
            if t == 0 {
                break;
            }
        }
        let sig_text: &[u8] = if sig == nix::libc::SIGBUS {
            b" (SIGBUS) at tick "
        } else {
            b" (SIGSEGV) at tick "
        };
        // SAFETY: `p`/`n` are a leaked note that is never freed (see `Raw::instantiate`), and
        // the other buffers are locals; write(2) is async-signal-safe.
        unsafe {
            nix::libc::write(2, p as *const c_void, n);
            nix::libc::write(2, sig_text.as_ptr() as *const c_void, sig_text.len());
            nix::libc::write(2, digits[i..].as_ptr() as *const c_void, digits.len() - i);
            nix::libc::write(2, b"\n".as_ptr() as *const c_void, 1);
        }
    }
    if let Some([segv, bus]) = PREVIOUS.get() {
        use nix::sys::signal::{sigaction, Signal};
        // SAFETY: putting back the handlers that were installed before ours (async-signal-safe).
        unsafe {
            let _ = sigaction(Signal::SIGSEGV, segv);
            let _ = sigaction(Signal::SIGBUS, bus);
        }
    }
}

/// Installs [`on_crash`] for SIGSEGV and SIGBUS, once per process.
fn install_crash_note() {
    use nix::sys::signal::{sigaction, SaFlags, SigAction, SigHandler, SigSet, Signal};
    PREVIOUS.get_or_init(|| {
        let ours = SigAction::new(
            SigHandler::Handler(on_crash),
            SaFlags::SA_ONSTACK | SaFlags::SA_NODEFER,
            SigSet::empty(),
        );
        // SAFETY: `on_crash` only calls async-signal-safe functions and reads atomics.
        let old = unsafe {
            [
                sigaction(Signal::SIGSEGV, &ours),
                sigaction(Signal::SIGBUS, &ours),
            ]
        };
        let keep = |r: nix::Result<SigAction>| {
            r.unwrap_or_else(|_| {
                SigAction::new(SigHandler::SigDfl, SaFlags::empty(), SigSet::empty())
            })
        };
        let [a, b] = old;
        [keep(a), keep(b)]
    });
}

/// What an FMU logged (its messages go into the instance's log; the last few are kept for the
/// error of a failed call).
#[derive(Debug, Default)]
pub struct Log {
    /// (status, category, message), newest last.
    pub lines: Mutex<Vec<(i32, String, String)>>,
}

impl Log {
    const KEEP: usize = 32;

    fn push(&self, status: i32, category: String, message: String) {
        if let Ok(mut v) = self.lines.lock() {
            if v.len() == Self::KEEP {
                v.remove(0);
            }
            v.push((status, category, message));
        }
    }
}

fn text(p: *const c_char) -> String {
    if p.is_null() {
        return String::new();
    }
    // SAFETY: the FMU passes a NUL-terminated string valid for the call (FMI 2.0 §2.1.5,
    // FMI 3.0 §2.3.1); it is copied before the callback returns.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

/// Called by the C shim (c/logger.c) with an FMI 2.0 message formatted, and by
/// [`fmi3_log`] directly.
#[unsafe(no_mangle)]
extern "C" fn emslev_fmu_log(
    env: *mut c_void,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
) {
    if env.is_null() {
        return;
    }
    // SAFETY: `env` is the `Log` an `Instance` passed at instantiation, boxed and alive until
    // after the FMU instance is freed (the instance's drop frees the FMU first).
    let log = unsafe { &*(env as *const Log) };
    log.push(status, text(category), text(message));
}

extern "C" fn fmi3_log(
    env: *mut c_void,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
) {
    emslev_fmu_log(env, status, category, message);
}

unsafe extern "C" {
    /// The FMI 2.0 logger (c/logger.c), variadic on the C side.
    fn emslev_fmi2_logger(
        env: *mut c_void,
        instance: *const c_char,
        status: c_int,
        category: *const c_char,
        message: *const c_char,
        ...
    );
    fn calloc(n: usize, size: usize) -> *mut c_void;
    fn free(p: *mut c_void);
}

extern "C" fn fmi2_calloc(n: usize, size: usize) -> *mut c_void {
    // SAFETY: libc's calloc, as FMI 2.0's allocateMemory callback asks.
    unsafe { calloc(n, size) }
}

extern "C" fn fmi2_free(p: *mut c_void) {
    // SAFETY: `p` was returned by `fmi2_calloc` (or is null), as FMI 2.0 requires.
    unsafe { free(p) }
}

/// `fmi2CallbackFunctions`.
#[repr(C)]
struct Fmi2Callbacks {
    logger:
        unsafe extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char, ...),
    allocate: extern "C" fn(usize, usize) -> *mut c_void,
    free: extern "C" fn(*mut c_void),
    step_finished: Option<extern "C" fn(*mut c_void, c_int)>,
    env: *mut c_void,
}

type Status = c_int;
type Vr = u32;

/// The FMI 2.0 co-simulation functions used.
struct Fmi2Fns {
    instantiate: unsafe extern "C" fn(
        *const c_char,
        c_int,
        *const c_char,
        *const c_char,
        *const Fmi2Callbacks,
        c_int,
        c_int,
    ) -> *mut c_void,
    free_instance: unsafe extern "C" fn(*mut c_void),
    setup_experiment: unsafe extern "C" fn(*mut c_void, c_int, f64, f64, c_int, f64) -> Status,
    enter_init: unsafe extern "C" fn(*mut c_void) -> Status,
    exit_init: unsafe extern "C" fn(*mut c_void) -> Status,
    terminate: unsafe extern "C" fn(*mut c_void) -> Status,
    get_real: unsafe extern "C" fn(*mut c_void, *const Vr, usize, *mut f64) -> Status,
    set_real: unsafe extern "C" fn(*mut c_void, *const Vr, usize, *const f64) -> Status,
    set_integer: unsafe extern "C" fn(*mut c_void, *const Vr, usize, *const c_int) -> Status,
    set_boolean: unsafe extern "C" fn(*mut c_void, *const Vr, usize, *const c_int) -> Status,
    do_step: unsafe extern "C" fn(*mut c_void, f64, f64, c_int) -> Status,
    get_boolean_status: unsafe extern "C" fn(*mut c_void, c_int, *mut c_int) -> Status,
}

type Get3<T> = unsafe extern "C" fn(*mut c_void, *const Vr, usize, *mut T, usize) -> Status;
type Set3<T> = unsafe extern "C" fn(*mut c_void, *const Vr, usize, *const T, usize) -> Status;

/// The FMI 3.0 co-simulation functions used.
struct Fmi3Fns {
    instantiate: unsafe extern "C" fn(
        *const c_char,
        *const c_char,
        *const c_char,
        bool,
        bool,
        bool,
        bool,
        *const Vr,
        usize,
        *mut c_void,
        extern "C" fn(*mut c_void, c_int, *const c_char, *const c_char),
        *const c_void,
    ) -> *mut c_void,
    free_instance: unsafe extern "C" fn(*mut c_void),
    enter_config: unsafe extern "C" fn(*mut c_void) -> Status,
    exit_config: unsafe extern "C" fn(*mut c_void) -> Status,
    enter_init: unsafe extern "C" fn(*mut c_void, bool, f64, f64, bool, f64) -> Status,
    exit_init: unsafe extern "C" fn(*mut c_void) -> Status,
    terminate: unsafe extern "C" fn(*mut c_void) -> Status,
    get_f64: Get3<f64>,
    get_f32: Get3<f32>,
    set_f64: Set3<f64>,
    set_f32: Set3<f32>,
    set_i8: Set3<i8>,
    set_i16: Set3<i16>,
    set_i32: Set3<i32>,
    set_i64: Set3<i64>,
    set_u8: Set3<u8>,
    set_u16: Set3<u16>,
    set_u32: Set3<u32>,
    set_u64: Set3<u64>,
    set_bool: Set3<bool>,
    #[allow(clippy::type_complexity)]
    do_step: unsafe extern "C" fn(
        *mut c_void,
        f64,
        f64,
        bool,
        *mut bool,
        *mut bool,
        *mut bool,
        *mut f64,
    ) -> Status,
}

enum Fns {
    V2(Fmi2Fns),
    V3(Fmi3Fns),
}

/// A loaded FMU library and one instance of it.
pub struct Raw {
    fns: Fns,
    ptr: *mut c_void,
    /// What a crash during one of its calls says ([`on_crash`]); leaked, never freed (a handler
    /// may read it at any time).
    note: &'static [u8],
    /// The FMI 2.0 callbacks (the FMU may keep the pointer for the instance's life).
    _callbacks: Option<Box<Fmi2Callbacks>>,
    /// Where the FMU logs; outlives `ptr`.
    log: Box<Log>,
    // Last: unloaded after the instance is freed.
    _lib: libloading::Library,
}

/// A value FMI reports a call with: OK 0, Warning 1, Discard 2, Error 3, Fatal 4 (FMI 2.0 adds
/// Pending 5).
pub fn status_name(s: Status) -> &'static str {
    match s {
        0 => "OK",
        1 => "Warning",
        2 => "Discard",
        3 => "Error",
        4 => "Fatal",
        5 => "Pending",
        _ => "an unknown status",
    }
}

macro_rules! sym {
    ($lib:expr, $name:literal) => {{
        // SAFETY: the symbol is the FMI function of that name, whose C type the field it is
        // stored in declares (from the standard's headers); the library stays loaded as long as
        // the pointer is kept (`Raw::_lib`).
        let s = unsafe { $lib.get(concat!($name, "\0").as_bytes()) }
            .map_err(|e| format!("{} is not in the library: {e}", $name))?;
        *s
    }};
}

fn cstring(s: &str) -> Result<CString, String> {
    CString::new(s).map_err(|_| format!("`{s}` contains a NUL byte"))
}

impl Raw {
    /// Loads `lib` and instantiates it for co-simulation. FMI 2.0: `token` is the GUID and
    /// `resources` the resources directory (passed as a file URI); FMI 3.0: the instantiation
    /// token and the directory's path.
    pub fn instantiate(
        v3: bool,
        lib: &Path,
        name: &str,
        token: &str,
        resources: &Path,
        note: &str,
    ) -> Result<Self, String> {
        install_crash_note();
        let note: &'static [u8] =
            Box::leak(format!("error: {note}").into_bytes().into_boxed_slice());
        // (Loading and instantiating count as tick 0; the caller turns the note off.)
        NOTE_TICK.store(0, Ordering::Relaxed);
        Self::note_on(note);
        // SAFETY: loading runs the library's initialisers; it is an FMU's binary, which the user
        // chose to run (as every FMI importer does).
        let lib = unsafe { libloading::Library::new(lib) }.map_err(|e| e.to_string())?;
        let log = Box::new(Log::default());
        let env = &*log as *const Log as *mut c_void;
        let cname = cstring(name)?;
        let ctoken = cstring(token)?;
        if v3 {
            let fns = Fmi3Fns {
                instantiate: sym!(lib, "fmi3InstantiateCoSimulation"),
                free_instance: sym!(lib, "fmi3FreeInstance"),
                enter_config: sym!(lib, "fmi3EnterConfigurationMode"),
                exit_config: sym!(lib, "fmi3ExitConfigurationMode"),
                enter_init: sym!(lib, "fmi3EnterInitializationMode"),
                exit_init: sym!(lib, "fmi3ExitInitializationMode"),
                terminate: sym!(lib, "fmi3Terminate"),
                get_f64: sym!(lib, "fmi3GetFloat64"),
                get_f32: sym!(lib, "fmi3GetFloat32"),
                set_f64: sym!(lib, "fmi3SetFloat64"),
                set_f32: sym!(lib, "fmi3SetFloat32"),
                set_i8: sym!(lib, "fmi3SetInt8"),
                set_i16: sym!(lib, "fmi3SetInt16"),
                set_i32: sym!(lib, "fmi3SetInt32"),
                set_i64: sym!(lib, "fmi3SetInt64"),
                set_u8: sym!(lib, "fmi3SetUInt8"),
                set_u16: sym!(lib, "fmi3SetUInt16"),
                set_u32: sym!(lib, "fmi3SetUInt32"),
                set_u64: sym!(lib, "fmi3SetUInt64"),
                set_bool: sym!(lib, "fmi3SetBoolean"),
                do_step: sym!(lib, "fmi3DoStep"),
            };
            let mut dir = resources.to_string_lossy().into_owned();
            if !dir.ends_with('/') {
                dir.push('/');
            }
            let cdir = cstring(&dir)?;
            // SAFETY: every pointer is valid for the call (the strings live to its end, no
            // intermediate variables: a null array of length 0), the log callback's environment
            // is `log`, which outlives the instance, and no intermediate-update callback is given
            // (early return is not allowed).
            let ptr = unsafe {
                (fns.instantiate)(
                    cname.as_ptr(),
                    ctoken.as_ptr(),
                    cdir.as_ptr(),
                    false,
                    false,
                    false,
                    false,
                    std::ptr::null(),
                    0,
                    env,
                    fmi3_log,
                    std::ptr::null(),
                )
            };
            if ptr.is_null() {
                return Err(Self::failed_instantiation(&log));
            }
            Ok(Self {
                fns: Fns::V3(fns),
                ptr,
                note,
                _callbacks: None,
                log,
                _lib: lib,
            })
        } else {
            let fns = Fmi2Fns {
                instantiate: sym!(lib, "fmi2Instantiate"),
                free_instance: sym!(lib, "fmi2FreeInstance"),
                setup_experiment: sym!(lib, "fmi2SetupExperiment"),
                enter_init: sym!(lib, "fmi2EnterInitializationMode"),
                exit_init: sym!(lib, "fmi2ExitInitializationMode"),
                terminate: sym!(lib, "fmi2Terminate"),
                get_real: sym!(lib, "fmi2GetReal"),
                set_real: sym!(lib, "fmi2SetReal"),
                set_integer: sym!(lib, "fmi2SetInteger"),
                set_boolean: sym!(lib, "fmi2SetBoolean"),
                do_step: sym!(lib, "fmi2DoStep"),
                get_boolean_status: sym!(lib, "fmi2GetBooleanStatus"),
            };
            let callbacks = Box::new(Fmi2Callbacks {
                logger: emslev_fmi2_logger,
                allocate: fmi2_calloc,
                free: fmi2_free,
                step_finished: None,
                env,
            });
            let uri = cstring(&format!("file://{}", resources.display()))?;
            // SAFETY: the strings live to the end of the call; `callbacks` is boxed and kept in
            // the returned value until after the instance is freed (FMI 2.0 lets the FMU keep
            // the pointer); fmi2CoSimulation is 1.
            let ptr = unsafe {
                (fns.instantiate)(
                    cname.as_ptr(),
                    1,
                    ctoken.as_ptr(),
                    uri.as_ptr(),
                    &*callbacks,
                    0,
                    0,
                )
            };
            if ptr.is_null() {
                return Err(Self::failed_instantiation(&log));
            }
            Ok(Self {
                fns: Fns::V2(fns),
                ptr,
                note,
                _callbacks: Some(callbacks),
                log,
                _lib: lib,
            })
        }
    }

    fn note_on(note: &'static [u8]) {
        NOTE_LEN.store(note.len(), Ordering::Release);
        NOTE.store(note.as_ptr() as *mut u8, Ordering::Release);
    }

    /// No call into an FMU is under way.
    pub fn note_off() {
        NOTE.store(std::ptr::null_mut(), Ordering::Release);
    }

    /// The tick the next calls belong to (named if the FMU crashes in one of them), and this
    /// instance as the one whose call is under way.
    pub fn note_call(&self, tick: u64) {
        NOTE_TICK.store(tick, Ordering::Relaxed);
        Self::note_on(self.note);
    }

    fn failed_instantiation(log: &Log) -> String {
        let last = log
            .lines
            .lock()
            .ok()
            .and_then(|v| v.last().map(|l| l.2.clone()));
        match last {
            Some(m) => format!("the FMU returned no instance: {m}"),
            None => "the FMU returned no instance".into(),
        }
    }

    /// The FMU's newest log message, if any.
    pub fn last_message(&self) -> Option<String> {
        self.log.lines.lock().ok()?.last().map(|l| l.2.clone())
    }

    /// FMI 3.0 `fmi3EnterConfigurationMode` / `fmi3ExitConfigurationMode`.
    pub fn configuration(&mut self, enter: bool) -> Status {
        match &self.fns {
            // SAFETY: `ptr` is this library's live instance (here and in every call below).
            Fns::V3(f) => unsafe {
                if enter {
                    (f.enter_config)(self.ptr)
                } else {
                    (f.exit_config)(self.ptr)
                }
            },
            Fns::V2(_) => 0,
        }
    }

    /// Sets `x` (converted to the variable's C type `ty`, by name) on `vr`.
    pub fn set(&mut self, vr: Vr, ty: &str, x: &[f64]) -> Status {
        let vrs = [vr];
        let p = self.ptr;
        macro_rules! conv3 {
            ($f:expr, $t:ty) => {{
                let n: Vec<$t> = x.iter().map(|&a| a as $t).collect();
                // SAFETY: one value reference, `n.len()` values of the function's type.
                unsafe { ($f)(p, vrs.as_ptr(), 1, n.as_ptr(), n.len()) }
            }};
        }
        match &self.fns {
            Fns::V2(f) => match ty {
                // SAFETY: FMI 2.0 passes one value per value reference: a scalar.
                "Real" => unsafe { (f.set_real)(p, vrs.as_ptr(), 1, x.as_ptr()) },
                "Integer" => {
                    let n: [c_int; 1] = [x.first().map_or(0, |&a| a as c_int)];
                    // SAFETY: as above.
                    unsafe { (f.set_integer)(p, vrs.as_ptr(), 1, n.as_ptr()) }
                }
                _ => {
                    let n: [c_int; 1] = [c_int::from(x.first().is_some_and(|&a| a != 0.0))];
                    // SAFETY: as above.
                    unsafe { (f.set_boolean)(p, vrs.as_ptr(), 1, n.as_ptr()) }
                }
            },
            Fns::V3(f) => match ty {
                "Float64" => {
                    // SAFETY: one value reference, `x.len()` values (its elements).
                    unsafe { (f.set_f64)(p, vrs.as_ptr(), 1, x.as_ptr(), x.len()) }
                }
                "Float32" => conv3!(f.set_f32, f32),
                "Int8" => conv3!(f.set_i8, i8),
                "Int16" => conv3!(f.set_i16, i16),
                "Int32" => conv3!(f.set_i32, i32),
                "Int64" => conv3!(f.set_i64, i64),
                "UInt8" => conv3!(f.set_u8, u8),
                "UInt16" => conv3!(f.set_u16, u16),
                "UInt32" => conv3!(f.set_u32, u32),
                "UInt64" => conv3!(f.set_u64, u64),
                _ => {
                    let n: Vec<bool> = x.iter().map(|&a| a != 0.0).collect();
                    // SAFETY: as above.
                    unsafe { (f.set_bool)(p, vrs.as_ptr(), 1, n.as_ptr(), n.len()) }
                }
            },
        }
    }

    /// Sets scalar Float64 (FMI 2.0: Real) variables `vrs` to `x` (one value each), in one call.
    pub fn set_f64s(&mut self, vrs: &[Vr], x: &[f64]) -> Status {
        let (p, n) = (self.ptr, vrs.len().min(x.len()));
        match &self.fns {
            // SAFETY: `n` value references and `n` values (FMI 2.0 variables are scalars).
            Fns::V2(f) => unsafe { (f.set_real)(p, vrs.as_ptr(), n, x.as_ptr()) },
            // SAFETY: `n` scalar value references, `n` values.
            Fns::V3(f) => unsafe { (f.set_f64)(p, vrs.as_ptr(), n, x.as_ptr(), n) },
        }
    }

    /// Reads scalar Float64 (FMI 2.0: Real) variables `vrs` into `out`, in one call.
    pub fn get_f64s(&mut self, vrs: &[Vr], out: &mut [f64]) -> Status {
        let (p, n) = (self.ptr, vrs.len().min(out.len()));
        match &self.fns {
            // SAFETY: `n` value references and room for `n` values.
            Fns::V2(f) => unsafe { (f.get_real)(p, vrs.as_ptr(), n, out.as_mut_ptr()) },
            // SAFETY: `n` scalar value references, room for `n` values.
            Fns::V3(f) => unsafe { (f.get_f64)(p, vrs.as_ptr(), n, out.as_mut_ptr(), n) },
        }
    }

    /// Reads the floating-point variable `vr` (Float32 when `f32`) into `out` (its elements).
    pub fn get(&mut self, vr: Vr, f32: bool, out: &mut [f64]) -> Status {
        let vrs = [vr];
        let p = self.ptr;
        match &self.fns {
            // SAFETY: one value reference, one value (FMI 2.0 has no arrays).
            Fns::V2(f) => unsafe { (f.get_real)(p, vrs.as_ptr(), 1, out.as_mut_ptr()) },
            Fns::V3(f) if f32 => {
                let mut n = vec![0f32; out.len()];
                // SAFETY: one value reference, `n.len()` values.
                let s = unsafe { (f.get_f32)(p, vrs.as_ptr(), 1, n.as_mut_ptr(), n.len()) };
                for (o, a) in out.iter_mut().zip(n) {
                    *o = f64::from(a);
                }
                s
            }
            // SAFETY: one value reference, `out.len()` values.
            Fns::V3(f) => unsafe { (f.get_f64)(p, vrs.as_ptr(), 1, out.as_mut_ptr(), out.len()) },
        }
    }

    /// Enters initialisation mode for [start, stop] (FMI 2.0: after `fmi2SetupExperiment`).
    pub fn enter_initialization(&mut self, start: f64, stop: f64) -> (&'static str, Status) {
        match &self.fns {
            // SAFETY: a live instance; plain values.
            Fns::V2(f) => unsafe {
                let s = (f.setup_experiment)(self.ptr, 0, 0.0, start, 1, stop);
                if s > 1 {
                    return ("fmi2SetupExperiment", s);
                }
                ("fmi2EnterInitializationMode", (f.enter_init)(self.ptr))
            },
            // SAFETY: a live instance; plain values.
            Fns::V3(f) => ("fmi3EnterInitializationMode", unsafe {
                (f.enter_init)(self.ptr, false, 0.0, start, true, stop)
            }),
        }
    }

    /// Leaves initialisation mode.
    pub fn exit_initialization(&mut self) -> Status {
        match &self.fns {
            // SAFETY: a live instance.
            Fns::V2(f) => unsafe { (f.exit_init)(self.ptr) },
            // SAFETY: a live instance.
            Fns::V3(f) => unsafe { (f.exit_init)(self.ptr) },
        }
    }

    /// One `doStep` over [t, t + h]: (status, the FMU asks to terminate).
    pub fn do_step(&mut self, t: f64, h: f64) -> (Status, bool) {
        match &self.fns {
            Fns::V2(f) => {
                // SAFETY: a live instance; plain values.
                let s = unsafe { (f.do_step)(self.ptr, t, h, 1) };
                let mut term: c_int = 0;
                if s == 2 {
                    // fmi2Discard: asks whether the slave wants to end (fmi2Terminated = 3).
                    // SAFETY: a live instance; `term` is written.
                    unsafe { (f.get_boolean_status)(self.ptr, 3, &mut term) };
                }
                (s, term != 0)
            }
            Fns::V3(f) => {
                let (mut event, mut term, mut early, mut last) = (false, false, false, t);
                // SAFETY: a live instance; the four out-pointers are to locals.
                let s = unsafe {
                    (f.do_step)(
                        self.ptr, t, h, true, &mut event, &mut term, &mut early, &mut last,
                    )
                };
                (s, term)
            }
        }
    }

    /// `fmi2Terminate` / `fmi3Terminate`.
    pub fn terminate(&mut self) -> Status {
        match &self.fns {
            // SAFETY: a live instance.
            Fns::V2(f) => unsafe { (f.terminate)(self.ptr) },
            // SAFETY: a live instance.
            Fns::V3(f) => unsafe { (f.terminate)(self.ptr) },
        }
    }
}

impl Drop for Raw {
    fn drop(&mut self) {
        match &self.fns {
            // SAFETY: the instance is live and freed once, before the library is unloaded and
            // before the callbacks and log it points to are dropped (fields drop after this).
            Fns::V2(f) => unsafe { (f.free_instance)(self.ptr) },
            // SAFETY: as above.
            Fns::V3(f) => unsafe { (f.free_instance)(self.ptr) },
        }
    }
}

// SAFETY: `Raw` is an FMU instance pointer with the functions of its library, used by one
// thread at a time (every call takes `&mut self`); FMI 2.0 and 3.0 let an instance be called
// from another thread as long as calls do not overlap, which moving it to the thread that runs
// its block is. The log is behind a mutex.
unsafe impl Send for Raw {}
