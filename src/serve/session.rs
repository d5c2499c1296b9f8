//! One connection's state machine: `hello` opens a controller, occupant or fit session; every
//! later frame is answered by exactly one reply line (fit jobs add event lines of their own).
//! Nothing here touches the socket: frames come in as bytes, replies go out as JSON values.

use super::jobs::{FitQueue, Sink};
use super::protocol::{parse_body, Advance, Cancel, DefaultModel, DemandPosture, Hello, Mode, ProtoError, Step, Submit, PROTOCOL_VERSION};
use super::stepper::{controller_from_any, model_hash_any, occupant_from_any, Accel, StepOptions, SteppingController, SteppingOccupant, Timing};
use super::stepper_combined::{coordinate_names, rate_names, torque_names};
use crate::error::Error;
use crate::modelfile::{AnyModel, CombinedFile, ModelFile};
use crate::signal::Plane;
use crate::sim::NO_FINITE_MOTION;
use serde_json::{json, Map, Value};
use std::path::Path;
use std::sync::Arc;

/// Limits reported in `ready`.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Largest frame, bytes.
    pub max_frame_bytes: usize,
    /// Idle timeout, s.
    pub idle_timeout_s: f64,
}

enum State {
    New,
    /// `plane`: the planar model's, `None` for a combined model (both accelerations needed).
    Controller {
        ctrl: Box<dyn SteppingController>,
        plane: Option<Plane>,
    },
    Occupant {
        occ: Box<dyn SteppingOccupant>,
        plane: Option<Plane>,
    },
    Fit {
        template: Option<Box<ModelFile>>,
    },
}

/// A session: the state of one connection.
pub struct Session {
    id: u64,
    state: State,
    limits: Limits,
    queue: Arc<FitQueue>,
    sink: Sink,
}

/// The name under which a model from `hello` appears in messages.
const MODEL_SOURCE: &str = "hello.model";

fn model_error(e: Error) -> ProtoError {
    match e {
        Error::Input(d) => {
            let first = d.first().and_then(|d| d.field.clone());
            let msg = d.iter().map(|d| if let Some(f) = &d.field { format!("{f}: {}", d.message) } else { d.message.clone() }).collect::<Vec<_>>().join("; ");
            let mut pe = ProtoError::new("bad_model", msg);
            pe.field = Some(first.map(|f| format!("model.{f}")).unwrap_or_else(|| "model".into()));
            pe
        }
        other => ProtoError::new("bad_model", other.to_string()).field("model"),
    }
}

fn timing_json(v: &mut Value, t: Timing) {
    v["onset_s"] = json!(t.onset_s);
    v["tp_s"] = json!(t.tp_s);
    if let Some(l) = t.tp_lateral_s {
        v["tp_lateral_s"] = json!(l);
    }
}

/// The plane's acceleration must be given, the other one is optional; a combined model (`plane`
/// `None`) needs both.
fn accel(plane: Option<Plane>, x: Option<f64>, y: Option<f64>) -> Result<Accel, ProtoError> {
    let needed: &[(Option<f64>, &str)] = match plane {
        Some(Plane::Sagittal) => &[(x, "accel_x_mps2")],
        Some(Plane::Lateral) => &[(y, "accel_y_mps2")],
        None => &[(x, "accel_x_mps2"), (y, "accel_y_mps2")],
    };
    for &(need, name) in needed {
        if need.is_none() {
            let what = match plane {
                Some(p) => format!("missing; a {} model needs {name} (m/s^2)", p.as_str()),
                None => format!("missing; a combined model needs both accel_x_mps2 and accel_y_mps2 (m/s^2), here {name}"),
            };
            return Err(ProtoError::new("bad_field", what).field(name));
        }
    }
    for (v, n) in [(x, "accel_x_mps2"), (y, "accel_y_mps2")] {
        if let Some(v) = v {
            if !v.is_finite() {
                return Err(ProtoError::new("bad_field", "expected a finite number in m/s^2").field(n));
            }
        }
    }
    Ok(Accel { x_mps2: x.unwrap_or(0.0), y_mps2: y.unwrap_or(0.0) })
}

impl Session {
    /// A new session (before `hello`); fit events go to `sink`.
    pub fn new(id: u64, limits: Limits, queue: Arc<FitQueue>, sink: Sink) -> Self {
        Session { id, state: State::New, limits, queue, sink }
    }

    /// Answer one frame: the reply (`None` when it was sent already, as `queued` is), and
    /// whether the connection is to be closed after it.
    pub fn handle(&mut self, line: &[u8]) -> (Option<Value>, bool) {
        let v: Value = match serde_json::from_slice(line) {
            Ok(v) => v,
            Err(e) => {
                return (
                    Some(ProtoError::new("bad_json", format!("{e}; expected one JSON object per line (column {} of the frame)", e.column())).reply(None)),
                    false,
                )
            }
        };
        let Value::Object(obj) = v else {
            return (Some(ProtoError::new("bad_json", "expected a JSON object with a \"type\" field").reply(None)), false);
        };
        let id = obj.get("id").cloned();
        let kind = match obj.get("type") {
            Some(Value::String(s)) => s.clone(),
            _ => return (Some(ProtoError::new("bad_field", "missing or not a string; expected the message type").field("type").reply(id.as_ref())), false),
        };
        let res = self.dispatch(&kind, obj, id.as_ref());
        let close = kind == "close" && res.is_ok();
        let mut reply = match res {
            Ok(Value::Null) => return (None, close),
            Ok(v) => v,
            Err(e) => e.reply(id.as_ref()),
        };
        if let (Some(id), Some(o)) = (id, reply.as_object_mut()) {
            o.insert("id".into(), id);
        }
        (Some(reply), close)
    }

    fn dispatch(&mut self, kind: &str, obj: Map<String, Value>, id: Option<&Value>) -> Result<Value, ProtoError> {
        match (kind, &mut self.state) {
            ("ping", _) => Ok(json!({"type": "pong"})),
            ("close", _) => Ok(json!({"type": "closed"})),
            ("hello", State::New) => self.hello(parse_body(obj)?),
            ("hello", _) => Err(ProtoError::new("bad_state", "the session is already open; one hello per connection").field("type")),
            (_, State::New) if ["step", "advance", "submit", "cancel"].contains(&kind) => {
                Err(ProtoError::new("bad_state", format!("`{kind}` before `hello`; open the session first")).field("type"))
            }
            ("step", State::Controller { ctrl, plane }) => {
                let s: Step = parse_body(obj)?;
                let a = accel(*plane, s.accel_x_mps2, s.accel_y_mps2)?;
                let out = ctrl.step_on(s.t_s, a, &s.angles_rad, &s.rates_radps, s.side).map_err(|e| step_error(e, "t_s"))?;
                let mut v =
                    json!({"type": "torques", "t_s": s.t_s, "joint_torques_nm": out.joint_torques_nm, "gains": if out.high_gains { "high" } else { "low" }});
                timing_json(&mut v, out.timing);
                Ok(v)
            }
            ("advance", State::Occupant { occ, plane }) => {
                let s: Advance = parse_body(obj)?;
                let a = accel(*plane, s.accel_x_mps2, s.accel_y_mps2)?;
                let out = occ.advance_to(s.t_s, a).map_err(|e| step_error(e, "t_s"))?;
                let mut v = json!({
                    "type": "state",
                    "t_s": s.t_s,
                    "angles_rad": out.angles_rad,
                    "rates_radps": out.rates_radps,
                    "relative_deg": out.relative_deg,
                    "belt_force_kN": out.belt_force_kn,
                });
                timing_json(&mut v, out.timing);
                Ok(v)
            }
            ("submit", State::Fit { template }) => {
                let s: Submit = parse_body(obj)?;
                self.queue.submit(self.id, s, template.as_deref().cloned(), self.sink.clone(), id)?;
                Ok(Value::Null)
            }
            ("cancel", State::Fit { .. }) => {
                let c: Cancel = parse_body(obj)?;
                let state = self.queue.cancel(self.id, c.job)?;
                Ok(json!({"type": "cancelling", "job": c.job, "was": state}))
            }
            ("step" | "advance" | "submit" | "cancel", st) => {
                let mode = match st {
                    State::Controller { .. } => "controller",
                    State::Occupant { .. } => "occupant",
                    State::Fit { .. } => "fit",
                    State::New => "none",
                };
                let expected = match st {
                    State::Controller { .. } => "step",
                    State::Occupant { .. } => "advance",
                    _ => "submit or cancel",
                };
                Err(ProtoError::new("bad_state", format!("`{kind}` is not a message of a {mode} session; expected {expected}")).field("type"))
            }
            (other, _) => {
                Err(ProtoError::new("bad_field", format!("unknown message type `{other}`; expected hello, step, advance, submit, cancel, ping or close"))
                    .field("type"))
            }
        }
    }

    fn hello(&mut self, h: Hello) -> Result<Value, ProtoError> {
        if h.version != PROTOCOL_VERSION {
            return Err(ProtoError::new("version", format!("protocol version {}; this server speaks version {PROTOCOL_VERSION}", h.version)).field("version"));
        }
        let model = match (&h.model, h.default_model) {
            (Some(_), Some(_)) => return Err(ProtoError::new("bad_field", "give either model or default_model, not both").field("default_model")),
            (Some(m), None) => Some(AnyModel::from_json_str(&m.to_string(), Path::new(MODEL_SOURCE)).map_err(model_error)?),
            (None, Some(DefaultModel::Sagittal)) => Some(AnyModel::Planar(ModelFile::default_for(Plane::Sagittal))),
            (None, Some(DefaultModel::Lateral)) => Some(AnyModel::Planar(ModelFile::default_for(Plane::Lateral))),
            (None, Some(DefaultModel::Combined)) => Some(AnyModel::Combined(CombinedFile::default_model())),
            (None, None) => None,
        };
        if let Some(o) = h.onset_s {
            if !o.is_finite() {
                return Err(ProtoError::new("bad_field", "expected a finite onset time in s").field("onset_s"));
            }
        }
        let opts = StepOptions {
            onset_s: h.onset_s,
            demand_from_first_step: h.demand_posture == Some(DemandPosture::FirstStep),
            max_step_s: h.max_step_s,
            max_switches: h.max_switches,
        };
        let mut v = json!({
            "type": "ready",
            "version": PROTOCOL_VERSION,
            "server": format!("occufit {}", env!("CARGO_PKG_VERSION")),
            "session": self.id,
            "mode": h.mode.as_str(),
            "limits": {"max_frame_bytes": self.limits.max_frame_bytes, "idle_timeout_s": self.limits.idle_timeout_s},
        });
        if let Some(m) = &model {
            v["model_hash"] = json!(model_hash_any(m));
            match m {
                AnyModel::Planar(m) => {
                    v["plane"] = json!(m.plane.as_str());
                    v["segments"] = json!(m.segments.iter().map(|s| s.name.clone()).collect::<Vec<_>>());
                    v["reaction_time_s"] = json!(m.controller.reaction_time_s);
                }
                AnyModel::Combined(m) => {
                    v["plane"] = json!("combined");
                    v["segments"] = json!(m.names());
                    v["reaction_time_s"] = json!(m.controller.reaction_time_s);
                    v["coordinates"] = json!(coordinate_names(m));
                    v["rates"] = json!(rate_names(m));
                    if h.mode == Mode::Controller {
                        v["joint_torques"] = json!(torque_names(m));
                    }
                }
            }
        }
        match h.mode {
            Mode::Controller | Mode::Occupant => {
                let Some(m) = model else {
                    return Err(ProtoError::new("bad_field", "missing; a controller or occupant session needs a model file (or default_model)").field("model"));
                };
                let plane = match &m {
                    AnyModel::Planar(p) => Some(p.plane),
                    AnyModel::Combined(_) => None,
                };
                if h.mode == Mode::Controller {
                    let ctrl = controller_from_any(&m, &opts).map_err(component_error)?;
                    timing_json(&mut v, ctrl.timing());
                    self.state = State::Controller { ctrl, plane };
                } else {
                    let occ = occupant_from_any(&m, &opts).map_err(component_error)?;
                    timing_json(&mut v, occ.timing());
                    v["columns"] = json!(occ.columns());
                    self.state = State::Occupant { occ, plane };
                }
            }
            Mode::Fit => {
                let template = match model {
                    None => None,
                    Some(AnyModel::Planar(m)) => Some(Box::new(m)),
                    Some(AnyModel::Combined(_)) => {
                        return Err(ProtoError::new(
                            "bad_model",
                            "a fit session's template is a planar model file; combined (2.5D) templates are not supported in fit mode (use `occufit fit`)",
                        )
                        .field("model.plane"))
                    }
                };
                self.state = State::Fit { template };
            }
        }
        Ok(v)
    }

    /// The connection ended: cancel this session's fit jobs.
    pub fn end(&mut self) {
        self.queue.cancel_session(self.id);
    }
}

/// A stepping component could not be built: a bad option, or a model block it does not implement.
fn component_error(e: Error) -> ProtoError {
    let msg = e.to_string();
    if msg.starts_with("max_step_s") {
        ProtoError::new("bad_field", msg).field("max_step_s")
    } else if msg.starts_with("onset") {
        ProtoError::new("bad_field", msg).field("onset_s")
    } else {
        ProtoError::new("bad_model", msg).field("model")
    }
}

fn step_error(e: Error, field: &str) -> ProtoError {
    let msg = e.to_string();
    if msg.starts_with(NO_FINITE_MOTION) {
        // Not a field's fault: the occupant gave up (or diverged) at this time.
        return ProtoError::new("simulation_failed", msg);
    }
    let f = if msg.contains("angles") || msg.contains("rates") {
        "angles_rad"
    } else if msg.contains("acceleration") {
        "accel_x_mps2"
    } else {
        field
    };
    ProtoError::new(if msg.contains("time") { "bad_time" } else { "bad_field" }, msg).field(f)
}
