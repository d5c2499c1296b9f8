//! The wire form of docs/protocol.md: line-delimited JSON (one object per line, UTF-8, `\n`
//! terminated, at most `max_frame_bytes` per line), the request messages, and the error reply.

use super::component::Side;
use serde::de::DeserializeOwned;
use serde::Deserialize;
use serde_json::{json, Value};
use std::io::{BufRead, ErrorKind};

/// Protocol version spoken by this server; a `hello` must carry it.
pub const PROTOCOL_VERSION: u32 = 1;

/// Default largest frame (one line without its `\n`), bytes: 8 MiB, room for an inline dataset.
pub const DEFAULT_MAX_FRAME_BYTES: usize = 8 << 20;

/// A session's mode, chosen in `hello`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The client sends the body's state, occufit answers joint torques.
    Controller,
    /// The client sends the vehicle acceleration, occufit answers the occupant's state.
    Occupant,
    /// Fit jobs.
    Fit,
}

impl Mode {
    /// The mode's name on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Controller => "controller",
            Mode::Occupant => "occupant",
            Mode::Fit => "fit",
        }
    }
}

/// `hello`: opens a session.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hello {
    /// Must equal [`PROTOCOL_VERSION`].
    pub version: u32,
    /// The session's mode.
    pub mode: Mode,
    /// A model file, as a JSON object (controller and occupant modes; optional in fit mode, where
    /// it is the template).
    #[serde(default)]
    pub model: Option<Value>,
    /// Instead of `model`: the built-in default model of this plane, or the 2.5D one.
    #[serde(default)]
    pub default_model: Option<DefaultModel>,
    /// Overrides the model's `controller.onset_s`, s.
    #[serde(default)]
    pub onset_s: Option<f64>,
    /// Controller mode: `"model"` (default) or `"first_step"`: where the demand posture comes from.
    #[serde(default)]
    pub demand_posture: Option<DemandPosture>,
    /// Occupant mode: the largest integration step, s (default 0.01, as `occufit simulate`).
    #[serde(default)]
    pub max_step_s: Option<f64>,
    /// Occupant mode: give up after this many contact or belt switches (default 10,000, as
    /// `occufit simulate`).
    #[serde(default)]
    pub max_switches: Option<u32>,
}

/// A built-in model `hello` can ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DefaultModel {
    /// `occufit model --default --plane sagittal`.
    Sagittal,
    /// `occufit model --default --plane lateral`.
    Lateral,
    /// `occufit model --default --plane combined`: the two-segment 2.5D model.
    Combined,
}

/// Where the controller's demand posture comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DemandPosture {
    /// The model's initial angles.
    Model,
    /// The angles of the session's first step.
    FirstStep,
}

/// `step` (controller mode).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// Time, s.
    pub t_s: f64,
    /// Vehicle longitudinal acceleration, m/s^2 (ISO 8855: braking negative).
    #[serde(default)]
    pub accel_x_mps2: Option<f64>,
    /// Vehicle lateral acceleration, m/s^2 (to the left positive).
    #[serde(default)]
    pub accel_y_mps2: Option<f64>,
    /// Absolute segment angles from the vehicle vertical, rad, base first.
    pub angles_rad: Vec<f64>,
    /// Segment angular rates, rad/s, base first.
    pub rates_radps: Vec<f64>,
    /// `"right"` (default): the law at `t_s`; `"left"`: its limit from before `t_s` (at `tp_s`
    /// the low gains), for the stage at the end of a client's integration step.
    #[serde(default)]
    pub side: Side,
}

/// `advance` (occupant mode).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Advance {
    /// Time, s.
    pub t_s: f64,
    /// Vehicle longitudinal acceleration at `t_s`, m/s^2.
    #[serde(default)]
    pub accel_x_mps2: Option<f64>,
    /// Vehicle lateral acceleration at `t_s`, m/s^2.
    #[serde(default)]
    pub accel_y_mps2: Option<f64>,
}

/// `submit` (fit mode).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Submit {
    /// The dataset: `{"folder": "rel/path"}` under the server's `--data-root`, or
    /// `{"inline": {"name": .., "dataset_json": {..}, "files": {"T1.csv": "csv text", ..}}}`.
    pub dataset: DatasetRef,
    /// Fit settings, as the options of `occufit fit`.
    #[serde(default)]
    pub settings: FitRequestSettings,
}

/// Where a fit job's dataset is.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum DatasetRef {
    /// A folder relative to the server's data root.
    Folder(String),
    /// The dataset itself.
    Inline(InlineDataset),
}

/// An inline dataset.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InlineDataset {
    /// The dataset's folder name (recorded as `dataset` in every fit file), default `inline`.
    #[serde(default)]
    pub name: Option<String>,
    /// The content of `dataset.json`, as an object.
    pub dataset_json: Value,
    /// Trial files: file name (no folders) to CSV text.
    pub files: std::collections::BTreeMap<String, String>,
}

/// The options of `occufit fit`, by their long names.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitRequestSettings {
    /// `--window-s`.
    pub window_s: Option<f64>,
    /// `--seed` (default 0).
    pub seed: Option<u64>,
    /// `--trials`.
    pub trials: Option<Vec<String>>,
    /// `--particles`.
    pub particles: Option<usize>,
    /// `--iterations`.
    pub iterations: Option<u64>,
    /// `--polish-starts`.
    pub polish_starts: Option<usize>,
    /// `--polish-iterations`.
    pub polish_iterations: Option<u64>,
}

/// `cancel` (fit mode).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cancel {
    /// The job id from `queued`.
    pub job: u64,
}

/// A protocol error: a code, the offending field (JSON path) when there is one, a message.
#[derive(Debug, Clone, PartialEq)]
pub struct ProtoError {
    /// Machine-readable code (docs/protocol.md, "Errors").
    pub code: &'static str,
    /// The field, e.g. `angles_rad[1]` or `model.segments[0].mass_kg`.
    pub field: Option<String>,
    /// What was wrong and what was expected.
    pub message: String,
}

impl ProtoError {
    /// An error without a field.
    pub fn new(code: &'static str, message: impl Into<String>) -> Self {
        ProtoError { code, field: None, message: message.into() }
    }
    /// With the offending field.
    pub fn field(mut self, f: impl Into<String>) -> Self {
        self.field = Some(f.into());
        self
    }
    /// The error reply line (without `\n`), echoing the request's `id`.
    pub fn reply(&self, id: Option<&Value>) -> Value {
        let mut v = json!({"type": "error", "code": self.code, "message": self.message});
        if let Some(f) = &self.field {
            v["field"] = json!(f);
        }
        if let Some(id) = id {
            v["id"] = id.clone();
        }
        v
    }
}

/// Deserialize a message body (the object without `type` and `id`) into `T`, naming the field
/// that was wrong.
pub fn parse_body<T: DeserializeOwned>(mut obj: serde_json::Map<String, Value>) -> Result<T, ProtoError> {
    obj.remove("type");
    obj.remove("id");
    serde_path_to_error::deserialize(Value::Object(obj)).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner().to_string();
        // serde names unknown and missing fields in its message; the path covers the rest.
        let field = if path == "." || path.is_empty() { field_in_message(&inner) } else { Some(path) };
        let mut err = ProtoError::new("bad_field", inner);
        err.field = field;
        err
    })
}

fn field_in_message(msg: &str) -> Option<String> {
    let start = msg.find('`')? + 1;
    let end = msg[start..].find('`')? + start;
    Some(msg[start..end].to_string())
}

/// One frame of input.
#[derive(Debug, PartialEq)]
pub enum Frame {
    /// A complete line (without `\n` or a trailing `\r`).
    Line(Vec<u8>),
    /// A line went past the limit; it is being skipped up to its `\n` (reported once).
    TooLarge,
    /// The read timed out (no complete line yet); call again.
    Timeout,
    /// The peer closed the connection (or it failed).
    Closed,
}

/// Reads `\n`-terminated frames of at most `max` bytes from a buffered reader with a read
/// timeout, without ever holding more than `max` bytes of one frame.
pub struct FrameReader<R: BufRead> {
    inner: R,
    max: usize,
    line: Vec<u8>,
    skipping: bool,
}

impl<R: BufRead> FrameReader<R> {
    /// A reader with a frame limit of `max` bytes.
    pub fn new(inner: R, max: usize) -> Self {
        FrameReader { inner, max, line: Vec::new(), skipping: false }
    }

    /// The next frame.
    pub fn next_frame(&mut self) -> Frame {
        loop {
            let buf = match self.inner.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => return Frame::Timeout,
                Err(_) => return Frame::Closed,
            };
            if buf.is_empty() {
                return Frame::Closed;
            }
            match buf.iter().position(|&b| b == b'\n') {
                Some(pos) => {
                    let skipping = self.skipping;
                    let fits = self.line.len() + pos <= self.max;
                    if !skipping && fits {
                        self.line.extend_from_slice(&buf[..pos]);
                    }
                    self.inner.consume(pos + 1);
                    self.skipping = false;
                    if skipping {
                        continue; // the end of a frame already reported as too large
                    }
                    if !fits {
                        self.line.clear();
                        return Frame::TooLarge;
                    }
                    let mut line = std::mem::take(&mut self.line);
                    if line.last() == Some(&b'\r') {
                        line.pop();
                    }
                    return Frame::Line(line);
                }
                None => {
                    let n = buf.len();
                    if self.skipping {
                        self.inner.consume(n);
                        continue;
                    }
                    if self.line.len() + n > self.max {
                        self.inner.consume(n);
                        self.line.clear();
                        self.skipping = true;
                        return Frame::TooLarge;
                    }
                    self.line.extend_from_slice(buf);
                    self.inner.consume(n);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_and_limits() {
        let data = b"{\"a\":1}\r\nxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx\n{}\n".to_vec();
        let mut r = FrameReader::new(std::io::BufReader::with_capacity(4, &data[..]), 10);
        assert_eq!(r.next_frame(), Frame::Line(b"{\"a\":1}".to_vec()));
        assert_eq!(r.next_frame(), Frame::TooLarge);
        assert_eq!(r.next_frame(), Frame::Line(b"{}".to_vec()));
        assert_eq!(r.next_frame(), Frame::Closed);
    }

    #[test]
    fn field_names_in_errors() {
        let v: Value = serde_json::from_str(r#"{"type":"step","t_s":0,"angles_rad":[0,"x"],"rates_radps":[0,0]}"#).unwrap();
        let e = parse_body::<Step>(v.as_object().unwrap().clone()).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("angles_rad[1]"));
        let v: Value = serde_json::from_str(r#"{"type":"step","t_s":0,"angles_rad":[0,0]}"#).unwrap();
        let e = parse_body::<Step>(v.as_object().unwrap().clone()).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("rates_radps"));
    }
}
