//! The FMI 3.0 and 2.0 co-simulation functions of an FMU `emslev export fmu` writes: this
//! crate built as a shared library (`libemslev_fmu.so`, the archive's binary) exports them, and
//! each hands over to [`Exported`], the block stepped by emslev-cosim's own code (safe Rust:
//! `emslev_cosim::models::fmu::export`). What is here is only the C ABI: pointers checked and
//! read, values copied, statuses and log messages.
//!
//! The functions emslev's FMUs do not support (model exchange, scheduled execution, clocks,
//! FMU states, derivatives, configuration mode, variables of other types than Float64 / Real)
//! are exported too — a master such as FMPy loads every function of the standard — and return
//! Error with a log message. Those stubs declare only the instance argument: in the x86-64
//! System V C ABI (the only platform an emslev FMU has a binary for) a callee may ignore the
//! arguments after the ones it declares; they stay the caller's.
//!
//! Every call is wrapped in `catch_unwind`: a panic inside emslev's code returns Fatal (FMI)
//! instead of unwinding into the master.

use emslev_cosim::models::fmu::export::{Exported, Stepped};
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

const OK: c_int = 0;
const ERROR: c_int = 3;
const FATAL: c_int = 4;

/// FMI 3.0's `fmi3LogMessageCallback`.
type LogMessage3 = unsafe extern "C" fn(
    env: *mut c_void,
    status: c_int,
    category: *const c_char,
    msg: *const c_char,
);

/// FMI 2.0's `fmi2CallbackLogger` (variadic: a printf-style message).
type Logger2 = unsafe extern "C" fn(
    env: *mut c_void,
    instance: *const c_char,
    status: c_int,
    category: *const c_char,
    msg: *const c_char,
    ...
);

/// FMI 2.0's `fmi2CallbackFunctions`.
#[repr(C)]
pub struct Callbacks2 {
    logger: Option<Logger2>,
    allocate: *const c_void,
    free: *const c_void,
    step_finished: *const c_void,
    env: *mut c_void,
}

/// Where an instance's log messages go.
enum Log {
    Fmi3(Option<LogMessage3>, *mut c_void),
    Fmi2(Option<Logger2>, *mut c_void),
}

/// One instance of an exported block (the `fmi3Instance` / `fmi2Component` the master holds).
struct Slave {
    inner: Exported,
    log: Log,
    name: CString,
    /// The block ended the run (FMI 2.0: `fmi2GetBooleanStatus(fmi2Terminated)`).
    ended: bool,
    /// The time of the last communication point reached [s].
    time: f64,
}

fn c_text(s: &str) -> CString {
    CString::new(s.replace('\0', " ")).unwrap_or_default()
}

/// Writes a log message through the master's callback, if it gave one.
fn log_to(log: &Log, name: &CStr, status: c_int, category: &str, msg: &str) {
    let cat = c_text(category);
    let text = c_text(msg);
    match *log {
        Log::Fmi3(Some(cb), env) => {
            // SAFETY: the master's callback with its environment pointer, as given to
            // fmi3InstantiateCoSimulation; the strings live through the call.
            unsafe { cb(env, status, cat.as_ptr(), text.as_ptr()) }
        }
        Log::Fmi2(Some(cb), env) => {
            // SAFETY: the master's logger and environment from fmi2CallbackFunctions; the
            // message is the argument of a "%s" format, never the format itself.
            unsafe {
                cb(
                    env,
                    name.as_ptr(),
                    status,
                    cat.as_ptr(),
                    c"%s".as_ptr(),
                    text.as_ptr(),
                )
            }
        }
        _ => {}
    }
}

impl Slave {
    fn log(&self, status: c_int, category: &str, msg: &str) {
        log_to(&self.log, &self.name, status, category, msg);
    }
}

/// Runs `f` on the instance behind `inst`: OK, or Error with `f`'s message logged, or Fatal if
/// it panicked.
fn with(inst: *mut c_void, call: &str, f: impl FnOnce(&mut Slave) -> Result<(), String>) -> c_int {
    if inst.is_null() {
        return ERROR;
    }
    // SAFETY: a non-null instance is a pointer `instantiate` returned (Box::into_raw) and the
    // master has not freed (FMI: it stays valid until fmi3FreeInstance / fmi2FreeInstance, and
    // calls on one instance are not concurrent).
    let s = unsafe { &mut *(inst as *mut Slave) };
    match catch_unwind(AssertUnwindSafe(|| f(s))) {
        Ok(Ok(())) => OK,
        Ok(Err(m)) => {
            s.log(ERROR, "logStatusError", &format!("{call}: {m}"));
            ERROR
        }
        Err(_) => {
            s.log(FATAL, "logStatusFatal", &format!("{call}: emslev panicked"));
            FATAL
        }
    }
}

/// A function emslev's FMUs do not support: Error, logged.
fn unsupported(inst: *mut c_void, call: &str) -> c_int {
    with(inst, call, |_| {
        Err("not supported by emslev's exported FMUs (co-simulation, Float64 variables)".into())
    })
}

/// The value references and values of a get or set (`n` each), as slices.
///
/// SAFETY (the caller's): `vr` and `values` point to `n` elements each (FMI: the arrays the
/// master passes), or `n` is 0.
unsafe fn arrays<'a, T>(
    vr: *const u32,
    n: usize,
    values: *mut T,
) -> Option<(&'a [u32], &'a mut [T])> {
    if n == 0 {
        return Some((&[], &mut []));
    }
    if vr.is_null() || values.is_null() {
        return None;
    }
    // SAFETY: as the function's contract says.
    unsafe {
        Some((
            std::slice::from_raw_parts(vr, n),
            std::slice::from_raw_parts_mut(values, n),
        ))
    }
}

fn get_f64(
    inst: *mut c_void,
    call: &str,
    vr: *const u32,
    nvr: usize,
    values: *mut f64,
    nv: usize,
) -> c_int {
    with(inst, call, |s| {
        if nv != nvr {
            return Err(format!(
                "{nvr} value references, {nv} values: every variable is a scalar"
            ));
        }
        // SAFETY: the master passes nvr references and nvr values (FMI).
        let (vr, out) = unsafe { arrays(vr, nvr, values) }.ok_or("null array")?;
        s.inner.get_many(vr, out)
    })
}

fn set_f64(
    inst: *mut c_void,
    call: &str,
    vr: *const u32,
    nvr: usize,
    values: *const f64,
    nv: usize,
) -> c_int {
    with(inst, call, |s| {
        if nv != nvr {
            return Err(format!(
                "{nvr} value references, {nv} values: every variable is a scalar"
            ));
        }
        // SAFETY: the master passes nvr references and nvr values (FMI); they are only read.
        let (vr, x) = unsafe { arrays(vr, nvr, values as *mut f64) }.ok_or("null array")?;
        s.inner.set_many(vr, x)
    })
}

/// A get or set of a type no variable has: nothing to do for no variables, else Error.
fn other_type(inst: *mut c_void, call: &str, nvr: usize) -> c_int {
    with(inst, call, |_| {
        if nvr == 0 {
            Ok(())
        } else {
            Err("every variable of an emslev FMU is a Float64 (FMI 2.0: Real)".into())
        }
    })
}

/// The text of a C string argument (None: null).
///
/// SAFETY (the caller's): `p` is null or a NUL-terminated string (FMI: every string argument).
unsafe fn text(p: *const c_char) -> Option<String> {
    if p.is_null() {
        None
    } else {
        // SAFETY: as the function's contract says.
        Some(unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }
}

/// An FMI 2.0 resource location (`file:///dir/resources/`, percent-encoded) as a path.
fn resource_dir(uri: &str) -> Result<PathBuf, String> {
    let rest = uri
        .strip_prefix("file://localhost")
        .or_else(|| uri.strip_prefix("file://"))
        .or_else(|| uri.strip_prefix("file:"))
        .ok_or_else(|| format!("resource location {uri}: not a file URI"))?;
    let b = rest.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            let hex = std::str::from_utf8(&b[i + 1..i + 3]).unwrap_or("");
            if let Ok(v) = u8::from_str_radix(hex, 16) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    use std::os::unix::ffi::OsStringExt;
    Ok(PathBuf::from(std::ffi::OsString::from_vec(out)))
}

/// A new instance from the archive's resources, or null with the reason logged.
fn instantiate(
    name: Option<String>,
    token: Option<String>,
    resources: Result<PathBuf, String>,
    log: Log,
) -> *mut c_void {
    let name = c_text(&name.unwrap_or_else(|| "emslev".into()));
    let made = catch_unwind(AssertUnwindSafe(|| {
        Exported::open(&resources?, token.as_deref())
    }));
    match made {
        Ok(Ok(inner)) => Box::into_raw(Box::new(Slave {
            inner,
            log,
            name,
            ended: false,
            time: 0.0,
        })) as *mut c_void,
        Ok(Err(why)) => {
            log_to(&log, &name, ERROR, "logStatusError", &why);
            std::ptr::null_mut()
        }
        Err(_) => {
            log_to(&log, &name, FATAL, "logStatusFatal", "emslev panicked");
            std::ptr::null_mut()
        }
    }
}

/// Ends a step: where the block is now, and whether it ended the run.
fn stepped(s: &mut Slave, t: f64, h: f64) -> Result<bool, String> {
    let r = s.inner.do_step(t, h);
    s.time = s.inner.time();
    match r? {
        Stepped::Done => Ok(false),
        Stepped::Terminate => {
            s.ended = true;
            s.log(
                OK,
                "logEvents",
                &format!("the block ended the run at t = {} s", s.time),
            );
            Ok(true)
        }
    }
}

/// Exports `NAME(instance, value references, count) -> status` for each name: a get or set of a
/// type no variable of an emslev FMU has ([`other_type`]).
macro_rules! other_type_fns {
    ($($name:ident),+ $(,)?) => {$(
        #[doc = concat!("`", stringify!($name), "`: no variable has this type.")]
        #[no_mangle]
        pub extern "C" fn $name(inst: *mut c_void, _vr: *const u32, nvr: usize) -> c_int {
            other_type(inst, stringify!($name), nvr)
        }
    )+};
}

/// Exports `NAME(instance, …) -> status` for each name: a function emslev's FMUs do not support
/// ([`unsupported`]; the arguments after the instance are the caller's, module documentation).
macro_rules! unsupported_fns {
    ($($name:ident),+ $(,)?) => {$(
        #[doc = concat!("`", stringify!($name), "`: not supported (Error).")]
        #[no_mangle]
        pub extern "C" fn $name(inst: *mut c_void) -> c_int {
            unsupported(inst, stringify!($name))
        }
    )+};
}

// ---- FMI 3.0 ----------------------------------------------------------------------------

/// `fmi3GetVersion`.
#[no_mangle]
pub extern "C" fn fmi3GetVersion() -> *const c_char {
    c"3.0".as_ptr()
}

/// `fmi3SetDebugLogging`: every message is logged whatever the categories.
#[no_mangle]
pub extern "C" fn fmi3SetDebugLogging(inst: *mut c_void) -> c_int {
    with(inst, "fmi3SetDebugLogging", |_| Ok(()))
}

/// `fmi3InstantiateCoSimulation`: the block of the archive's resources.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub extern "C" fn fmi3InstantiateCoSimulation(
    name: *const c_char,
    token: *const c_char,
    resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    _event_mode_used: bool,
    _early_return_allowed: bool,
    _required_intermediate: *const u32,
    _n_required_intermediate: usize,
    env: *mut c_void,
    log: Option<LogMessage3>,
    _intermediate_update: *const c_void,
) -> *mut c_void {
    // SAFETY: FMI: the strings are null or NUL-terminated.
    let (name, token, res) = unsafe { (text(name), text(token), text(resource_path)) };
    let res = res
        .map(PathBuf::from)
        .ok_or_else(|| "no resource path: the FMU's resources hold its scenario".to_string());
    instantiate(name, token, res, Log::Fmi3(log, env))
}

/// `fmi3InstantiateModelExchange`: none (a co-simulation FMU).
#[no_mangle]
pub extern "C" fn fmi3InstantiateModelExchange(
    name: *const c_char,
    _token: *const c_char,
    _resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    env: *mut c_void,
    log: Option<LogMessage3>,
) -> *mut c_void {
    // SAFETY: FMI: the name is null or NUL-terminated.
    let name = c_text(&unsafe { text(name) }.unwrap_or_default());
    let why = "emslev's FMUs are co-simulation FMUs (no model exchange)";
    log_to(&Log::Fmi3(log, env), &name, ERROR, "logStatusError", why);
    std::ptr::null_mut()
}

/// `fmi3InstantiateScheduledExecution`: none (a co-simulation FMU).
#[no_mangle]
pub extern "C" fn fmi3InstantiateScheduledExecution(
    name: *const c_char,
    _token: *const c_char,
    _resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    env: *mut c_void,
    log: Option<LogMessage3>,
) -> *mut c_void {
    // SAFETY: FMI: the name is null or NUL-terminated.
    let name = c_text(&unsafe { text(name) }.unwrap_or_default());
    let why = "emslev's FMUs are co-simulation FMUs (no scheduled execution)";
    log_to(&Log::Fmi3(log, env), &name, ERROR, "logStatusError", why);
    std::ptr::null_mut()
}

/// `fmi3FreeInstance`.
#[no_mangle]
pub extern "C" fn fmi3FreeInstance(inst: *mut c_void) {
    free(inst);
}

fn free(inst: *mut c_void) {
    if !inst.is_null() {
        // SAFETY: the pointer `instantiate` returned, freed once (FMI: the master calls free
        // once and no other function after it).
        let b = unsafe { Box::from_raw(inst as *mut Slave) };
        let _ = catch_unwind(AssertUnwindSafe(move || drop(b)));
    }
}

/// `fmi3EnterInitializationMode`.
#[no_mangle]
pub extern "C" fn fmi3EnterInitializationMode(
    inst: *mut c_void,
    _tolerance_defined: bool,
    _tolerance: f64,
    start: f64,
    stop_defined: bool,
    stop: f64,
) -> c_int {
    with(inst, "fmi3EnterInitializationMode", |s| {
        s.inner
            .enter_initialization(start, stop_defined.then_some(stop))
    })
}

/// `fmi3ExitInitializationMode`.
#[no_mangle]
pub extern "C" fn fmi3ExitInitializationMode(inst: *mut c_void) -> c_int {
    with(inst, "fmi3ExitInitializationMode", |s| {
        s.inner.exit_initialization()
    })
}

/// `fmi3EnterStepMode` (after event mode, which these FMUs do not have: nothing to do).
#[no_mangle]
pub extern "C" fn fmi3EnterStepMode(inst: *mut c_void) -> c_int {
    with(inst, "fmi3EnterStepMode", |_| Ok(()))
}

/// `fmi3Terminate`.
#[no_mangle]
pub extern "C" fn fmi3Terminate(inst: *mut c_void) -> c_int {
    with(inst, "fmi3Terminate", |s| {
        s.inner.terminate();
        Ok(())
    })
}

/// `fmi3Reset`: back to the instantiated state.
#[no_mangle]
pub extern "C" fn fmi3Reset(inst: *mut c_void) -> c_int {
    with(inst, "fmi3Reset", |s| {
        s.inner.reset();
        s.ended = false;
        s.time = 0.0;
        Ok(())
    })
}

/// `fmi3GetFloat64`.
#[no_mangle]
pub extern "C" fn fmi3GetFloat64(
    inst: *mut c_void,
    vr: *const u32,
    nvr: usize,
    values: *mut f64,
    nv: usize,
) -> c_int {
    get_f64(inst, "fmi3GetFloat64", vr, nvr, values, nv)
}

/// `fmi3SetFloat64`.
#[no_mangle]
pub extern "C" fn fmi3SetFloat64(
    inst: *mut c_void,
    vr: *const u32,
    nvr: usize,
    values: *const f64,
    nv: usize,
) -> c_int {
    set_f64(inst, "fmi3SetFloat64", vr, nvr, values, nv)
}

/// `fmi3DoStep`: the ticks of [t, t + h].
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub extern "C" fn fmi3DoStep(
    inst: *mut c_void,
    t: f64,
    h: f64,
    _no_set_prior: bool,
    event_handling_needed: *mut bool,
    terminate: *mut bool,
    early_return: *mut bool,
    last_successful_time: *mut f64,
) -> c_int {
    let mut end = false;
    let mut reached = t;
    let status = with(inst, "fmi3DoStep", |s| {
        end = stepped(s, t, h)?;
        reached = s.time;
        Ok(())
    });
    // SAFETY: FMI: the out-arguments are valid pointers (each written only when non-null).
    unsafe {
        if !event_handling_needed.is_null() {
            *event_handling_needed = false;
        }
        if !terminate.is_null() {
            *terminate = end;
        }
        if !early_return.is_null() {
            *early_return = false;
        }
        if !last_successful_time.is_null() {
            *last_successful_time = reached;
        }
    }
    status
}

other_type_fns!(
    fmi3GetFloat32,
    fmi3SetFloat32,
    fmi3GetInt8,
    fmi3SetInt8,
    fmi3GetUInt8,
    fmi3SetUInt8,
    fmi3GetInt16,
    fmi3SetInt16,
    fmi3GetUInt16,
    fmi3SetUInt16,
    fmi3GetInt32,
    fmi3SetInt32,
    fmi3GetUInt32,
    fmi3SetUInt32,
    fmi3GetInt64,
    fmi3SetInt64,
    fmi3GetUInt64,
    fmi3SetUInt64,
    fmi3GetBoolean,
    fmi3SetBoolean,
    fmi3GetString,
    fmi3SetString,
    fmi3GetBinary,
    fmi3SetBinary,
    fmi3GetClock,
    fmi3SetClock,
);

unsupported_fns!(
    fmi3ActivateModelPartition,
    fmi3CompletedIntegratorStep,
    fmi3DeserializeFMUState,
    fmi3EnterConfigurationMode,
    fmi3EnterContinuousTimeMode,
    fmi3EnterEventMode,
    fmi3EvaluateDiscreteStates,
    fmi3ExitConfigurationMode,
    fmi3FreeFMUState,
    fmi3GetAdjointDerivative,
    fmi3GetContinuousStateDerivatives,
    fmi3GetContinuousStates,
    fmi3GetDirectionalDerivative,
    fmi3GetEventIndicators,
    fmi3GetFMUState,
    fmi3GetIntervalDecimal,
    fmi3GetIntervalFraction,
    fmi3GetNominalsOfContinuousStates,
    fmi3GetNumberOfContinuousStates,
    fmi3GetNumberOfEventIndicators,
    fmi3GetNumberOfVariableDependencies,
    fmi3GetOutputDerivatives,
    fmi3GetShiftDecimal,
    fmi3GetShiftFraction,
    fmi3GetVariableDependencies,
    fmi3SerializeFMUState,
    fmi3SerializedFMUStateSize,
    fmi3SetContinuousStates,
    fmi3SetFMUState,
    fmi3SetIntervalDecimal,
    fmi3SetIntervalFraction,
    fmi3SetShiftDecimal,
    fmi3SetShiftFraction,
    fmi3SetTime,
    fmi3UpdateDiscreteStates,
);

// ---- FMI 2.0 ----------------------------------------------------------------------------

/// `fmi2GetTypesPlatform`.
#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

/// `fmi2GetVersion`.
#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

/// `fmi2SetDebugLogging`: every message is logged whatever the categories.
#[no_mangle]
pub extern "C" fn fmi2SetDebugLogging(inst: *mut c_void) -> c_int {
    with(inst, "fmi2SetDebugLogging", |_| Ok(()))
}

/// `fmi2Instantiate`: a co-simulation instance of the block of the archive's resources.
#[no_mangle]
pub extern "C" fn fmi2Instantiate(
    name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const Callbacks2,
    _visible: c_int,
    _logging_on: c_int,
) -> *mut c_void {
    // SAFETY: FMI: `functions` is null or points to the master's callbacks, which outlive the
    // instance; the strings are null or NUL-terminated.
    let (log, name, guid, res) = unsafe {
        let log = functions
            .as_ref()
            .map_or(Log::Fmi2(None, std::ptr::null_mut()), |f| {
                Log::Fmi2(f.logger, f.env)
            });
        (log, text(name), text(guid), text(resource_location))
    };
    if fmu_type != 1 {
        let n = c_text(name.as_deref().unwrap_or_default());
        let why = "emslev's FMUs are co-simulation FMUs (fmi2CoSimulation), not model exchange";
        log_to(&log, &n, ERROR, "logStatusError", why);
        return std::ptr::null_mut();
    }
    let res = res
        .ok_or_else(|| "no resource location: the FMU's resources hold its scenario".to_string())
        .and_then(|r| resource_dir(&r));
    instantiate(name, guid, res, log)
}

/// `fmi2FreeInstance`.
#[no_mangle]
pub extern "C" fn fmi2FreeInstance(inst: *mut c_void) {
    free(inst);
}

/// `fmi2SetupExperiment`: the start (0) and stop time.
#[no_mangle]
pub extern "C" fn fmi2SetupExperiment(
    inst: *mut c_void,
    _tolerance_defined: c_int,
    _tolerance: f64,
    start: f64,
    stop_defined: c_int,
    stop: f64,
) -> c_int {
    with(inst, "fmi2SetupExperiment", |s| {
        s.inner
            .enter_initialization(start, (stop_defined != 0).then_some(stop))
    })
}

/// `fmi2EnterInitializationMode` (the experiment was set up by fmi2SetupExperiment).
#[no_mangle]
pub extern "C" fn fmi2EnterInitializationMode(inst: *mut c_void) -> c_int {
    with(inst, "fmi2EnterInitializationMode", |_| Ok(()))
}

/// `fmi2ExitInitializationMode`.
#[no_mangle]
pub extern "C" fn fmi2ExitInitializationMode(inst: *mut c_void) -> c_int {
    with(inst, "fmi2ExitInitializationMode", |s| {
        s.inner.exit_initialization()
    })
}

/// `fmi2Terminate`.
#[no_mangle]
pub extern "C" fn fmi2Terminate(inst: *mut c_void) -> c_int {
    with(inst, "fmi2Terminate", |s| {
        s.inner.terminate();
        Ok(())
    })
}

/// `fmi2Reset`.
#[no_mangle]
pub extern "C" fn fmi2Reset(inst: *mut c_void) -> c_int {
    with(inst, "fmi2Reset", |s| {
        s.inner.reset();
        s.ended = false;
        s.time = 0.0;
        Ok(())
    })
}

/// `fmi2GetReal`.
#[no_mangle]
pub extern "C" fn fmi2GetReal(
    inst: *mut c_void,
    vr: *const u32,
    nvr: usize,
    values: *mut f64,
) -> c_int {
    get_f64(inst, "fmi2GetReal", vr, nvr, values, nvr)
}

/// `fmi2SetReal`.
#[no_mangle]
pub extern "C" fn fmi2SetReal(
    inst: *mut c_void,
    vr: *const u32,
    nvr: usize,
    values: *const f64,
) -> c_int {
    set_f64(inst, "fmi2SetReal", vr, nvr, values, nvr)
}

/// `fmi2DoStep`: the ticks of [t, t + h]; Discard when the block ended the run
/// (`fmi2GetBooleanStatus(fmi2Terminated)` then says so).
#[no_mangle]
pub extern "C" fn fmi2DoStep(inst: *mut c_void, t: f64, h: f64, _no_set_prior: c_int) -> c_int {
    let mut end = false;
    let status = with(inst, "fmi2DoStep", |s| {
        end = stepped(s, t, h)?;
        Ok(())
    });
    if status == OK && end {
        2 // fmi2Discard
    } else {
        status
    }
}

/// `fmi2GetBooleanStatus`: `fmi2Terminated` (3) — whether the block ended the run.
#[no_mangle]
pub extern "C" fn fmi2GetBooleanStatus(inst: *mut c_void, kind: c_int, value: *mut c_int) -> c_int {
    with(inst, "fmi2GetBooleanStatus", |s| {
        if kind != 3 {
            return Err(format!(
                "status kind {kind}: only fmi2Terminated is reported"
            ));
        }
        if value.is_null() {
            return Err("null value".into());
        }
        // SAFETY: FMI: `value` points to one fmi2Boolean (checked non-null).
        unsafe { *value = c_int::from(s.ended) };
        Ok(())
    })
}

/// `fmi2GetRealStatus`: `fmi2LastSuccessfulTime` (2).
#[no_mangle]
pub extern "C" fn fmi2GetRealStatus(inst: *mut c_void, kind: c_int, value: *mut f64) -> c_int {
    with(inst, "fmi2GetRealStatus", |s| {
        if kind != 2 {
            return Err(format!(
                "status kind {kind}: only fmi2LastSuccessfulTime is reported"
            ));
        }
        if value.is_null() {
            return Err("null value".into());
        }
        // SAFETY: FMI: `value` points to one fmi2Real (checked non-null).
        unsafe { *value = s.time };
        Ok(())
    })
}

other_type_fns!(
    fmi2GetInteger,
    fmi2SetInteger,
    fmi2GetBoolean,
    fmi2SetBoolean,
    fmi2GetString,
    fmi2SetString,
);

unsupported_fns!(
    fmi2CancelStep,
    fmi2CompletedIntegratorStep,
    fmi2DeSerializeFMUstate,
    fmi2EnterContinuousTimeMode,
    fmi2EnterEventMode,
    fmi2FreeFMUstate,
    fmi2GetContinuousStates,
    fmi2GetDerivatives,
    fmi2GetDirectionalDerivative,
    fmi2GetEventIndicators,
    fmi2GetFMUstate,
    fmi2GetIntegerStatus,
    fmi2GetNominalsOfContinuousStates,
    fmi2GetRealOutputDerivatives,
    fmi2GetStatus,
    fmi2GetStringStatus,
    fmi2NewDiscreteStates,
    fmi2SerializeFMUstate,
    fmi2SerializedFMUstateSize,
    fmi2SetContinuousStates,
    fmi2SetFMUstate,
    fmi2SetRealInputDerivatives,
    fmi2SetTime,
);

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::resource_dir;
    use std::path::Path;

    /// FMI 2.0's resource location is a file URI, percent-encoded (FMPy's `Path.as_uri()`,
    /// other masters' `file:/…` and `file://localhost/…`).
    #[test]
    fn a_resource_location_is_read_as_a_path() {
        let p = |u: &str| resource_dir(u).unwrap();
        assert_eq!(
            p("file:///tmp/a%20b/resources/"),
            Path::new("/tmp/a b/resources/")
        );
        assert_eq!(p("file:/tmp/x/resources"), Path::new("/tmp/x/resources"));
        assert_eq!(p("file://localhost/tmp/%C3%A9/r"), Path::new("/tmp/é/r"));
        assert_eq!(p("file:///tmp/100%/r"), Path::new("/tmp/100%/r"));
        assert!(resource_dir("/tmp/x")
            .unwrap_err()
            .contains("not a file URI"));
    }
}
