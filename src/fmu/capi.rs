//! The FMI 2.0 co-simulation C API, exported by the crate's cdylib (`liboccufit.so`, packed into
//! every FMU as `binaries/linux64/<modelIdentifier>.so`).
//!
//! Why `unsafe` is allowed here and nowhere else: an FMI importer calls these functions through
//! C pointers (the instance handle, arrays of value references and values, C strings), which Rust
//! can only read and write in `unsafe` blocks, and the functions must be `#[no_mangle]` to be
//! found by name. Every function checks its pointers for null, trusts the array lengths the FMI
//! standard makes the caller responsible for, and catches panics so none unwinds into C. All the
//! work happens in safe code ([`Instance`]).
#![allow(unsafe_code)]

use super::{variables, Causality, FmuInfo, Kind};
use crate::modelfile::AnyModel;
use crate::serve::stepper::{controller_from_any, occupant_from_any, Accel, Side, StepOptions, SteppingController, SteppingOccupant};
use std::ffi::{c_char, c_int, c_uint, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

type Fmi2Status = c_int;
const OK: Fmi2Status = 0;
const WARNING: Fmi2Status = 1;
const DISCARD: Fmi2Status = 2;
const ERROR: Fmi2Status = 3;
const FATAL: Fmi2Status = 4;

type Logger = Option<unsafe extern "C" fn(*mut c_void, *const c_char, Fmi2Status, *const c_char, *const c_char, ...)>;

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub struct CallbackFunctions {
    logger: Logger,
    allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    step_finished: Option<unsafe extern "C" fn(*mut c_void, Fmi2Status)>,
    component_environment: *mut c_void,
}

enum Component {
    Controller(Box<dyn SteppingController>),
    Occupant(Box<dyn SteppingOccupant>),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Instantiated,
    Initialization,
    Stepping,
    Terminated,
    Failed,
}

/// One FMU instance: the safe side of the API.
pub struct Instance {
    name: CString,
    logger: Logger,
    env: *mut c_void,
    model: AnyModel,
    kind: Kind,
    n_inputs: usize,
    values: Vec<f64>,
    input_derivatives: Vec<f64>,
    component: Option<Component>,
    phase: Phase,
    start_s: f64,
    time_s: f64,
    /// Controller: outputs are stale since an input changed.
    dirty: bool,
    /// Occupant: the input at the current time changed after the last advance.
    input_changed: bool,
    /// Occupant: the accelerations the last advance used at the current time (a provisional,
    /// extrapolated value until the importer's own is known).
    advanced_with: [f64; 2],
    /// Whether the importer has set input derivatives (then they, not extrapolation, make the
    /// input over a step).
    derivatives_set: bool,
    /// Occupant: the accelerations at the previous communication point, for extrapolation.
    previous_input: Option<(f64, [f64; 2])>,
}

impl Instance {
    fn log(&self, status: Fmi2Status, msg: &str) {
        if let Some(l) = self.logger {
            let m = CString::new(msg.replace('%', "%%").replace('\0', " ")).unwrap_or_default();
            let cat = c"occufit";
            // SAFETY: the logger is the importer's callback, called with valid C strings.
            unsafe { l(self.env, self.name.as_ptr(), status, cat.as_ptr(), m.as_ptr()) };
        }
    }

    fn fail(&mut self, msg: &str) -> Fmi2Status {
        self.log(ERROR, msg);
        ERROR
    }

    fn new(name: &str, guid: &str, resources: &str, logger: Logger, env: *mut c_void) -> Result<Instance, String> {
        let dir = resource_dir(resources)?;
        let info_path = dir.join("occufit.json");
        let info: FmuInfo = serde_json::from_str(&std::fs::read_to_string(&info_path).map_err(|e| format!("{}: {e}", info_path.display()))?)
            .map_err(|e| format!("{}: {e}", info_path.display()))?;
        if info.guid != guid {
            return Err(format!("GUID {guid} does not match this FMU's {}", info.guid));
        }
        let model = AnyModel::load(&dir.join("model.json")).map_err(|e| e.to_string())?;
        let vars = variables(&model, info.kind).map_err(|e| e.to_string())?;
        let n_inputs = vars.iter().filter(|v| v.causality == Causality::Input).count();
        Ok(Instance {
            name: CString::new(name).unwrap_or_default(),
            logger,
            env,
            model,
            kind: info.kind,
            n_inputs,
            values: vec![0.0; vars.len()],
            input_derivatives: vec![0.0; n_inputs],
            component: None,
            phase: Phase::Instantiated,
            start_s: 0.0,
            time_s: 0.0,
            dirty: true,
            input_changed: false,
            advanced_with: [0.0; 2],
            derivatives_set: false,
            previous_input: None,
        })
    }

    fn accel(&self) -> Accel {
        Accel { x_mps2: self.values[0], y_mps2: self.values[1] }
    }

    fn start(&mut self) -> Result<(), String> {
        let comp = match self.kind {
            Kind::Controller => Component::Controller(controller_from_any(&self.model, &StepOptions::default()).map_err(|e| e.to_string())?),
            Kind::Occupant => Component::Occupant(occupant_from_any(&self.model, &StepOptions::default()).map_err(|e| e.to_string())?),
        };
        self.component = Some(comp);
        self.time_s = self.start_s;
        self.dirty = true;
        self.input_changed = false;
        self.previous_input = None;
        if self.kind == Kind::Occupant {
            let a = self.accel();
            self.advance(self.start_s, a)?;
        }
        Ok(())
    }

    fn advance(&mut self, t: f64, a: Accel) -> Result<(), String> {
        let Some(Component::Occupant(occ)) = &mut self.component else { return Err("not an occupant".into()) };
        let s = occ.advance_to(t, a).map_err(|e| e.to_string())?;
        self.advanced_with = [a.x_mps2, a.y_mps2];
        let n = self.n_inputs;
        for (k, v) in s.relative_deg.iter().enumerate() {
            self.values[n + k] = *v;
        }
        if let Some(b) = s.belt_force_kn {
            self.values[n + s.relative_deg.len()] = b;
        }
        Ok(())
    }

    /// Controller outputs for the inputs at the current time (a repeated evaluation at the same
    /// time re-evaluates from the last committed state).
    fn refresh(&mut self) -> Result<(), String> {
        if !self.dirty || self.kind != Kind::Controller {
            return Ok(());
        }
        // The coordinates per vector: one per segment, two (theta, psi) in a combined model.
        let n = match &self.model {
            AnyModel::Planar(m) => m.segments.len(),
            AnyModel::Combined(m) => 2 * m.segments.len(),
        };
        let a = self.accel();
        let (angles, rates) = (self.values[2..2 + n].to_vec(), self.values[2 + n..2 + 2 * n].to_vec());
        // The input after the rates, `left_limit` (variables()).
        let side = if self.values[2 + 2 * n] != 0.0 { Side::Left } else { Side::Right };
        let t = self.time_s;
        let Some(Component::Controller(c)) = &mut self.component else { return Ok(()) };
        let out = c.step_on(t, a, &angles, &rates, side).map_err(|e| e.to_string())?;
        self.values[self.n_inputs..].copy_from_slice(&out.joint_torques_nm);
        self.dirty = false;
        Ok(())
    }

    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String> {
        if self.phase != Phase::Stepping {
            return Err("fmi2DoStep outside step mode (call fmi2ExitInitializationMode first)".into());
        }
        if !(h > 0.0 && h.is_finite()) {
            return Err(format!("communication step {h} s; expected a positive step"));
        }
        if (t - self.time_s).abs() > 1e-9 * t.abs().max(1.0) {
            return Err(format!("doStep at {t} s, but the FMU is at {} s", self.time_s));
        }
        match self.kind {
            Kind::Controller => {
                self.refresh()?;
                self.dirty = true;
            }
            Kind::Occupant => {
                // The input at the current time, as set now: the last interval ends with it (a
                // re-evaluation of the last advance when it changed).
                // (Compared by value: an importer need not set an input that did not change,
                // while the last advance may have used an extrapolated one.)
                let changed = self.input_changed || self.advanced_with != [self.values[0], self.values[1]];
                if changed && self.time_s > self.start_s {
                    let a = self.accel();
                    self.advance(self.time_s, a)?;
                }
                // Linear over the step: with derivatives set, a(t) + der * h; else extrapolated
                // from the previous communication point (held at the first step). Either is a
                // provisional end value: the importer's input at t + h replaces it.
                let now = [self.values[0], self.values[1]];
                let slope = match self.previous_input {
                    _ if self.derivatives_set => [self.input_derivatives[0], self.input_derivatives[1]],
                    Some((tp, ap)) if t > tp => [(now[0] - ap[0]) / (t - tp), (now[1] - ap[1]) / (t - tp)],
                    _ => [0.0, 0.0],
                };
                let a = Accel { x_mps2: now[0] + slope[0] * h, y_mps2: now[1] + slope[1] * h };
                self.advance(t + h, a)?;
                self.previous_input = Some((t, now));
                self.input_changed = false;
            }
        }
        self.time_s = t + h;
        Ok(())
    }
}

/// The folder of a `file:` URI (or a plain path), percent-decoded.
fn resource_dir(uri: &str) -> Result<PathBuf, String> {
    let rest = uri.strip_prefix("file://localhost").or_else(|| uri.strip_prefix("file://")).or_else(|| uri.strip_prefix("file:")).unwrap_or(uri);
    let bytes = rest.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            if let Ok(b) = u8::from_str_radix(&rest[i + 1..i + 3], 16) {
                out.push(b);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    let p = PathBuf::from(String::from_utf8(out).map_err(|_| format!("resource location {uri} is not UTF-8"))?);
    if p.is_dir() {
        Ok(p)
    } else {
        Err(format!("resource location {uri}: not a folder"))
    }
}

fn guard<F: FnOnce() -> Fmi2Status>(f: F) -> Fmi2Status {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or(FATAL)
}

/// The instance behind a handle.
///
/// # Safety
/// `c` must be null or a handle returned by [`fmi2Instantiate`] and not yet freed.
unsafe fn inst<'a>(c: *mut c_void) -> Option<&'a mut Instance> {
    (c as *mut Instance).as_mut()
}

/// # Safety
/// `p` must be null or a NUL-terminated C string.
unsafe fn string<'a>(p: *const c_char) -> &'a str {
    if p.is_null() {
        ""
    } else {
        CStr::from_ptr(p).to_str().unwrap_or("")
    }
}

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

/// `fmi2Instantiate`: reads `resources/occufit.json` and `resources/model.json`.
///
/// # Safety
/// Pointers as the FMI 2.0 standard defines them.
#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const CallbackFunctions,
    _visible: c_int,
    _logging_on: c_int,
) -> *mut c_void {
    let (logger, env) = match functions.as_ref() {
        Some(f) => (f.logger, f.component_environment),
        None => (None, std::ptr::null_mut()),
    };
    let name = string(instance_name).to_string();
    let guid = string(guid).to_string();
    let res = string(resource_location).to_string();
    let r = catch_unwind(move || {
        if fmu_type != 1 {
            return Err("this FMU supports co-simulation only".to_string());
        }
        Instance::new(&name, &guid, &res, logger, env)
    });
    match r {
        Ok(Ok(i)) => Box::into_raw(Box::new(i)) as *mut c_void,
        Ok(Err(msg)) => {
            if let Some(l) = logger {
                let m = CString::new(format!("fmi2Instantiate: {msg}").replace('%', "%%")).unwrap_or_default();
                l(env, instance_name, ERROR, c"occufit".as_ptr(), m.as_ptr());
            }
            std::ptr::null_mut()
        }
        Err(_) => std::ptr::null_mut(),
    }
}

/// `fmi2FreeInstance`.
///
/// # Safety
/// `c` from [`fmi2Instantiate`], freed once.
#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: *mut c_void) {
    if !c.is_null() {
        let _ = catch_unwind(|| drop(Box::from_raw(c as *mut Instance)));
    }
}

/// `fmi2SetDebugLogging` (errors are always logged; nothing else is).
///
/// # Safety
/// As the standard.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(c: *mut c_void, _on: c_int, _n: usize, _cats: *const *const c_char) -> Fmi2Status {
    if inst(c).is_some() {
        OK
    } else {
        ERROR
    }
}

/// `fmi2SetupExperiment`: the start time.
///
/// # Safety
/// As the standard.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(c: *mut c_void, _tol_defined: c_int, _tol: f64, start: f64, _stop_defined: c_int, _stop: f64) -> Fmi2Status {
    let Some(i) = inst(c) else { return ERROR };
    guard(|| {
        if !start.is_finite() {
            return i.fail("fmi2SetupExperiment: the start time is not finite");
        }
        i.start_s = start;
        i.time_s = start;
        OK
    })
}

/// `fmi2EnterInitializationMode`.
///
/// # Safety
/// As the standard.
#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: *mut c_void) -> Fmi2Status {
    let Some(i) = inst(c) else { return ERROR };
    i.phase = Phase::Initialization;
    OK
}

/// `fmi2ExitInitializationMode`: the component starts at rest at the start time.
///
/// # Safety
/// As the standard.
#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: *mut c_void) -> Fmi2Status {
    let Some(i) = inst(c) else { return ERROR };
    guard(|| match i.start() {
        Ok(()) => {
            i.phase = Phase::Stepping;
            OK
        }
        Err(m) => {
            i.phase = Phase::Failed;
            i.fail(&format!("fmi2ExitInitializationMode: {m}"))
        }
    })
}

/// `fmi2Terminate`.
///
/// # Safety
/// As the standard.
#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: *mut c_void) -> Fmi2Status {
    let Some(i) = inst(c) else { return ERROR };
    i.phase = Phase::Terminated;
    OK
}

/// `fmi2Reset`: back to the instantiated state (inputs to 0).
///
/// # Safety
/// As the standard.
#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: *mut c_void) -> Fmi2Status {
    let Some(i) = inst(c) else { return ERROR };
    i.component = None;
    i.phase = Phase::Instantiated;
    i.values.iter_mut().for_each(|v| *v = 0.0);
    i.input_derivatives.iter_mut().for_each(|v| *v = 0.0);
    i.derivatives_set = false;
    i.previous_input = None;
    i.time_s = i.start_s;
    OK
}

/// `fmi2GetReal`.
///
/// # Safety
/// `vr` and `value` point to `n` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(c: *mut c_void, vr: *const c_uint, n: usize, value: *mut f64) -> Fmi2Status {
    let Some(i) = inst(c) else { return ERROR };
    if n == 0 {
        return OK;
    }
    if vr.is_null() || value.is_null() {
        return i.fail("fmi2GetReal: null array");
    }
    let vrs = std::slice::from_raw_parts(vr, n);
    let out = std::slice::from_raw_parts_mut(value, n);
    guard(|| {
        if i.phase == Phase::Stepping {
            if let Err(m) = i.refresh() {
                return i.fail(&format!("fmi2GetReal: {m}"));
            }
        }
        for (o, &r) in out.iter_mut().zip(vrs) {
            match i.values.get(r as usize) {
                Some(v) => *o = *v,
                None => return i.fail(&format!("fmi2GetReal: no variable with value reference {r}")),
            }
        }
        OK
    })
}

/// `fmi2SetReal`: inputs only.
///
/// # Safety
/// `vr` and `value` point to `n` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(c: *mut c_void, vr: *const c_uint, n: usize, value: *const f64) -> Fmi2Status {
    let Some(i) = inst(c) else { return ERROR };
    if n == 0 {
        return OK;
    }
    if vr.is_null() || value.is_null() {
        return i.fail("fmi2SetReal: null array");
    }
    let vrs = std::slice::from_raw_parts(vr, n);
    let vals = std::slice::from_raw_parts(value, n);
    guard(|| {
        for (&r, &v) in vrs.iter().zip(vals) {
            let r = r as usize;
            if r >= i.n_inputs {
                return i.fail(&format!("fmi2SetReal: value reference {r} is not an input"));
            }
            if !v.is_finite() {
                return i.fail(&format!("fmi2SetReal: value reference {r}: {v} is not finite"));
            }
            if i.values[r] != v {
                i.values[r] = v;
                i.dirty = true;
                if r < 2 {
                    i.input_changed = true;
                }
            }
        }
        OK
    })
}

/// `fmi2SetRealInputDerivatives`: first derivatives of the accelerations make them linear over
/// the next step (occupant); higher orders are refused.
///
/// # Safety
/// Arrays of `n` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(c: *mut c_void, vr: *const c_uint, n: usize, order: *const c_int, value: *const f64) -> Fmi2Status {
    let Some(i) = inst(c) else { return ERROR };
    if n == 0 {
        return OK;
    }
    if vr.is_null() || value.is_null() || order.is_null() {
        return i.fail("fmi2SetRealInputDerivatives: null array");
    }
    let vrs = std::slice::from_raw_parts(vr, n);
    let ords = std::slice::from_raw_parts(order, n);
    let vals = std::slice::from_raw_parts(value, n);
    guard(|| {
        for ((&r, &o), &v) in vrs.iter().zip(ords).zip(vals) {
            let r = r as usize;
            if r >= i.n_inputs || o != 1 || !v.is_finite() {
                return i.fail(&format!("fmi2SetRealInputDerivatives: value reference {r}, order {o}: only first derivatives of inputs are supported"));
            }
            i.input_derivatives[r] = v;
        }
        i.derivatives_set = true;
        OK
    })
}

/// `fmi2GetRealOutputDerivatives`: not provided (`maxOutputDerivativeOrder = 0`).
///
/// # Safety
/// As the standard.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(c: *mut c_void, _vr: *const c_uint, _n: usize, _o: *const c_int, _v: *mut f64) -> Fmi2Status {
    let Some(i) = inst(c) else { return ERROR };
    i.fail("fmi2GetRealOutputDerivatives: not provided by this FMU")
}

/// `fmi2DoStep`.
///
/// # Safety
/// As the standard.
#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(c: *mut c_void, t: f64, h: f64, _no_prior: c_int) -> Fmi2Status {
    let Some(i) = inst(c) else { return ERROR };
    guard(|| match i.do_step(t, h) {
        Ok(()) => OK,
        Err(m) => {
            i.log(ERROR, &format!("fmi2DoStep: {m}"));
            ERROR
        }
    })
}

/// `fmi2CancelStep`: steps are synchronous; nothing to cancel.
///
/// # Safety
/// As the standard.
#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: *mut c_void) -> Fmi2Status {
    if inst(c).is_some() {
        WARNING
    } else {
        ERROR
    }
}

macro_rules! unsupported {
    ($name:ident ( $($arg:ident : $ty:ty),* )) => {
        #[doc = concat!("`", stringify!($name), "`: not supported by this FMU (only Real variables, no FMU state).")]
        ///
        /// # Safety
        /// As the standard.
        #[no_mangle]
        pub unsafe extern "C" fn $name(c: *mut c_void, $($arg: $ty),*) -> Fmi2Status {
            $(let _ = $arg;)*
            match inst(c) {
                Some(i) => i.fail(concat!(stringify!($name), ": not supported by this FMU")),
                None => ERROR,
            }
        }
    };
}

unsupported!(fmi2GetInteger(vr: *const c_uint, n: usize, v: *mut c_int));
unsupported!(fmi2GetBoolean(vr: *const c_uint, n: usize, v: *mut c_int));
unsupported!(fmi2GetString(vr: *const c_uint, n: usize, v: *mut *const c_char));
unsupported!(fmi2SetInteger(vr: *const c_uint, n: usize, v: *const c_int));
unsupported!(fmi2SetBoolean(vr: *const c_uint, n: usize, v: *const c_int));
unsupported!(fmi2SetString(vr: *const c_uint, n: usize, v: *const *const c_char));
unsupported!(fmi2GetFMUstate(s: *mut *mut c_void));
unsupported!(fmi2SetFMUstate(s: *mut c_void));
unsupported!(fmi2FreeFMUstate(s: *mut *mut c_void));
unsupported!(fmi2SerializedFMUstateSize(s: *mut c_void, size: *mut usize));
unsupported!(fmi2SerializeFMUstate(s: *mut c_void, bytes: *mut c_char, size: usize));
unsupported!(fmi2DeSerializeFMUstate(bytes: *const c_char, size: usize, s: *mut *mut c_void));
unsupported!(fmi2GetDirectionalDerivative(a: *const c_uint, na: usize, b: *const c_uint, nb: usize, dv: *const f64, df: *mut f64));
unsupported!(fmi2GetRealStatus(kind: c_int, v: *mut f64));
unsupported!(fmi2GetIntegerStatus(kind: c_int, v: *mut c_int));
unsupported!(fmi2GetBooleanStatus(kind: c_int, v: *mut c_int));
unsupported!(fmi2GetStringStatus(kind: c_int, v: *mut *const c_char));

/// `fmi2GetStatus`: steps are synchronous, so there is never a pending status.
///
/// # Safety
/// As the standard.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(c: *mut c_void, _kind: c_int, value: *mut c_int) -> Fmi2Status {
    let Some(_) = inst(c) else { return ERROR };
    if !value.is_null() {
        *value = OK;
    }
    DISCARD
}

#[cfg(test)]
mod tests {
    #[test]
    fn resource_uris() {
        let d = std::env::temp_dir();
        let s = d.to_str().unwrap();
        assert_eq!(super::resource_dir(&format!("file://{s}")).unwrap(), d);
        assert_eq!(super::resource_dir(&format!("file:{s}/")).unwrap(), d.join(""));
        assert!(super::resource_dir("file:///no/such/dir%20x").is_err());
    }
}
