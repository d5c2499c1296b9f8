//! The Python module `occufit` (cargo feature `python`; `pip install .` builds it with maturin,
//! pyproject.toml). Bindings only: every function calls the library functions the matching CLI
//! command calls (`crate::cli`), with numpy arrays and dicts in place of files; the Python
//! reference is docs/python.md, the type stubs occufit.pyi.
//!
//! Errors become exceptions with the CLI's messages: located input problems `DataError`
//! (`problems` lists them), everything else `OccufitError`; Ctrl-C `KeyboardInterrupt`. Long
//! work runs without the GIL on a worker thread ([`run`]).

// The pyo3 macros expand to unsafe FFI glue; no hand-written unsafe code here.
#![allow(unsafe_code)]

mod data;
mod fits;
mod run;

use crate::cli;
use crate::error::Error;
use crate::modelfile::{AnyModel, CombinedFile, ModelFile};
use crate::signal::{Plane, Pulse};
use numpy::PyArray1;
use pyo3::exceptions::{PyException, PyKeyboardInterrupt, PyUserWarning, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use run::Progress;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pyo3::create_exception!(
    occufit,
    OccufitError,
    PyException,
    "An occufit error: a request that cannot be carried out, or a file that cannot be read or written (the CLI's message)."
);
pyo3::create_exception!(
    occufit,
    DataError,
    OccufitError,
    "Bad input (dataset, CSV or model file): the message lists every located problem as `file:line:column: field `x`: message`, one a line; `problems` holds them as dicts (file, line, column, field, message, text)."
);
pyo3::create_exception!(occufit, OccufitWarning, PyUserWarning, "A warning of the library (the CLI prints it as `occufit: warning: ...`).");

/// The Python exception of a library error.
pub fn to_py(py: Python<'_>, e: Error) -> PyErr {
    match e {
        Error::Input(ds) => {
            let err = DataError::new_err(Error::Input(ds.clone()).to_string());
            let problems: Vec<Bound<'_, PyDict>> = ds
                .iter()
                .map(|d| {
                    let x = PyDict::new(py);
                    let _ = x.set_item("file", d.file.display().to_string());
                    let _ = x.set_item("line", d.line);
                    let _ = x.set_item("column", d.column);
                    let _ = x.set_item("field", d.field.clone());
                    let _ = x.set_item("message", d.message.clone());
                    let _ = x.set_item("text", d.to_string());
                    x
                })
                .collect();
            let _ = err.value(py).setattr("problems", problems);
            err
        }
        Error::Cancelled => PyKeyboardInterrupt::new_err("interrupted"),
        other => OccufitError::new_err(other.to_string()),
    }
}

fn warn(py: Python<'_>, message: &str) -> PyResult<()> {
    py.import("warnings")?.call_method1("warn", (message, py.get_type::<OccufitWarning>()))?;
    Ok(())
}

fn arr(py: Python<'_>, v: Vec<f64>) -> Bound<'_, PyArray1<f64>> {
    PyArray1::from_vec(py, v)
}

/// A JSON value as Python objects (through the json module: floats round-trip exactly).
fn json_value<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    json_text(py, &v.to_string())
}

fn json_text<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

/// A 1-D float64 copy of an array-like.
fn floats(arg: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let py = arg.py();
    let a = py
        .import("numpy")?
        .call_method1("asarray", (arg, "float64"))
        .map_err(|e| PyValueError::new_err(format!("{name}: expected an array of numbers ({e})")))?;
    let ndim: usize = a.getattr("ndim")?.extract()?;
    if ndim != 1 {
        return Err(PyValueError::new_err(format!("{name}: expected a 1-D array of numbers, found {ndim}-D")));
    }
    let r: numpy::PyReadonlyArray1<'_, f64> = a.extract()?;
    Ok(r.as_array().to_vec())
}

fn plane_arg(p: &str) -> PyResult<Plane> {
    match p {
        "sagittal" => Ok(Plane::Sagittal),
        "lateral" => Ok(Plane::Lateral),
        other => Err(PyValueError::new_err(format!("plane `{other}`; expected sagittal or lateral"))),
    }
}

fn choice<T: clap::ValueEnum>(s: &str, what: &str) -> PyResult<T> {
    T::from_str(s, true).map_err(|_| {
        let names: Vec<String> = T::value_variants().iter().filter_map(|v| v.to_possible_value().map(|p| p.get_name().to_string())).collect();
        PyValueError::new_err(format!("{what} `{s}`; expected one of {}", names.join(", ")))
    })
}

fn path_opt(arg: Option<&Bound<'_, PyAny>>) -> PyResult<Option<PathBuf>> {
    match arg {
        Some(a) if !a.is_none() => Ok(Some(a.extract::<PathBuf>()?)),
        _ => Ok(None),
    }
}

/// The label of a model given as a dict in messages.
const MODEL_DICT: &str = "<model dict>";

/// A model argument: None (the built-in sagittal model), a dict, a `Fit` (its fitted model),
/// or a path. Returns the model and, for a dict or path, the name messages give it.
fn model_arg(py: Python<'_>, arg: Option<&Bound<'_, PyAny>>) -> PyResult<(AnyModel, Option<PathBuf>)> {
    let Some(a) = arg.filter(|a| !a.is_none()) else { return Ok((AnyModel::Planar(cli::simulate::load_model(None).map_err(|e| to_py(py, e))?), None)) };
    if let Ok(f) = a.cast::<fits::Fit>() {
        return Ok((f.get().inner.model(), None));
    }
    if a.is_instance_of::<PyDict>() {
        let text: String = py.import("json")?.call_method1("dumps", (a,))?.extract()?;
        let m = AnyModel::from_json_str(&text, Path::new(MODEL_DICT)).map_err(|e| to_py(py, e))?;
        return Ok((m, Some(PathBuf::from(MODEL_DICT))));
    }
    let p: PathBuf =
        a.extract().map_err(|_| pyo3::exceptions::PyTypeError::new_err("model: expected None, a dict, an occufit.Fit or a path to a model file"))?;
    let m = py.detach(|| AnyModel::load(&p)).map_err(|e| to_py(py, e))?;
    Ok((m, Some(p)))
}

/// A dataset argument: an `occufit.Dataset` or a folder (read here).
fn dataset_arg(py: Python<'_>, arg: &Bound<'_, PyAny>) -> PyResult<Arc<crate::data::Dataset>> {
    if let Ok(d) = arg.cast::<data::Dataset>() {
        return Ok(d.get().inner.clone());
    }
    let p: PathBuf = arg.extract().map_err(|_| pyo3::exceptions::PyTypeError::new_err("dataset: expected an occufit.Dataset or a dataset folder"))?;
    Ok(Arc::new(py.detach(|| crate::data::load_dataset(&p)).map_err(|e| to_py(py, e))?))
}

/// CSV text (header, then numbers) as a dict of numpy arrays by column.
fn csv_columns<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyDict>> {
    let mut lines = text.lines();
    let names: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    for line in lines.filter(|l| !l.is_empty()) {
        for (c, cell) in cols.iter_mut().zip(line.split(',')) {
            c.push(cell.parse::<f64>().unwrap_or(f64::NAN));
        }
    }
    let d = PyDict::new(py);
    for (n, c) in names.iter().zip(cols) {
        d.set_item(*n, arr(py, c))?;
    }
    Ok(d)
}

/// Simulate a model under a vehicle acceleration pulse, as `occufit simulate` does.
///
/// model: None (the built-in sagittal model), a model dict (as `default_model()` or a fit
/// file), an `occufit.Fit`, or a path to a model file; planar or combined (2.5D). time_s: the
/// pulse's sample times, s, strictly increasing; accel_x_mps2 / accel_y_mps2: the vehicle
/// acceleration, m/s^2 (ISO 8855: braking negative, left positive), the one of a planar model's
/// plane is needed, both for a combined model.
///
/// Returns a dict of numpy arrays with the CLI's columns: `time_s` and each segment's relative
/// angle in deg (`torso_pitch_deg`, `head_pitch_deg`; `_roll_deg` laterally; both per segment
/// for a combined model; `belt_force_kN` with a belt), at the pulse's sample times. The values are those `occufit simulate` writes
/// (6 decimals), bit for bit; `full_precision=True` gives the solver's doubles instead.
/// Raises DataError (bad model) or OccufitError.
#[pyfunction]
#[pyo3(signature = (model, time_s, accel_x_mps2=None, accel_y_mps2=None, *, full_precision=false))]
fn simulate<'py>(
    py: Python<'py>,
    model: Option<&Bound<'py, PyAny>>,
    time_s: &Bound<'py, PyAny>,
    accel_x_mps2: Option<&Bound<'py, PyAny>>,
    accel_y_mps2: Option<&Bound<'py, PyAny>>,
    full_precision: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (model, _) = model_arg(py, model)?;
    let t = floats(time_s, "time_s")?;
    let accel = |given: Option<&Bound<'py, PyAny>>, name: &str, why: &str| -> PyResult<Vec<f64>> {
        match given.filter(|a| !a.is_none()) {
            Some(a) => floats(a, name),
            None => Err(OccufitError::new_err(format!("{name} is needed: the model is {why} (the pulse CSV's `{name}` column)"))),
        }
    };
    let trace = match model {
        AnyModel::Planar(model) => {
            // As `data::read_pulse` reads a pulse CSV's `_mps2` column: a_h = a_x, or -a_y (lateral).
            let (name, given, sign) = match model.plane {
                Plane::Sagittal => ("accel_x_mps2", accel_x_mps2, 1.0),
                Plane::Lateral => ("accel_y_mps2", accel_y_mps2, -1.0),
            };
            let a_h: Vec<f64> = accel(given, name, &format!("a {} model", model.plane.as_str()))?.into_iter().map(|a| sign * 1.0 * a).collect();
            py.detach(|| {
                let pulse = Pulse::new(t, a_h)?;
                crate::sim::simulate(&model, &pulse, &pulse.time_s, &crate::sim::SimOptions::default())
            })
        }
        AnyModel::Combined(model) => {
            let why = "a combined (2.5D) model, driven by both accelerations";
            let (ax, ay) = (accel(accel_x_mps2, "accel_x_mps2", why)?, accel(accel_y_mps2, "accel_y_mps2", why)?);
            py.detach(|| {
                let loads = crate::signal::Loads::new(t, ax, ay)?;
                crate::sim::combined::simulate(&model, &loads, &loads.x.time_s, &crate::sim::SimOptions::default())
            })
        }
    }
    .map_err(|e| to_py(py, e))?;
    if !full_precision {
        return csv_columns(py, &trace.to_csv());
    }
    let d = PyDict::new(py);
    d.set_item("time_s", arr(py, trace.time_s.clone()))?;
    for (c, v) in trace.columns.iter().zip(&trace.angles_deg) {
        d.set_item(c, arr(py, v.clone()))?;
    }
    if let Some(b) = &trace.belt_force_kn {
        d.set_item("belt_force_kN", arr(py, b.clone()))?;
    }
    Ok(d)
}

/// Read and validate a dataset folder (dataset.json and one CSV per trial) as every CLI command
/// does. Raises DataError listing every located problem of every file
/// (`file:line:column: field `x`: message`, one a line; also in `.problems`).
#[pyfunction]
fn load_dataset(py: Python<'_>, path: PathBuf) -> PyResult<data::Dataset> {
    let ds = py.detach(|| crate::data::load_dataset(&path)).map_err(|e| to_py(py, e))?;
    Ok(data::Dataset { inner: Arc::new(ds) })
}

/// Check a dataset folder: the report `occufit check --json` prints (dataset, per-trial
/// summaries, errors, warnings). Raises DataError when the dataset has errors, with every
/// located problem, as `occufit check` fails; its `.report` holds the report.
#[pyfunction]
fn check<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let report = py.detach(|| crate::data::check_dataset(&path));
    let v = json_text(py, &cli::check::json_text(&report))?;
    if report.errors.is_empty() {
        return Ok(v);
    }
    let err = to_py(py, Error::Input(report.errors.clone()));
    err.value(py).setattr("report", v)?;
    Err(err)
}

fn search_flags(
    seed: u64,
    window_s: Option<f64>,
    particles: Option<usize>,
    iterations: Option<u64>,
    polish: (Option<usize>, Option<u64>),
    scale: bool,
) -> cli::flags::SearchFlags {
    cli::flags::SearchFlags {
        window_s,
        seed,
        particles,
        iterations,
        polish_starts: polish.0,
        polish_iterations: polish.1,
        scale_by_subject: scale,
        fit_belt_force: false,
    }
}

fn run_flags(threads: Option<usize>, force: bool) -> cli::flags::RunFlags {
    cli::flags::RunFlags { threads, force, shard: None, merge: false, quiet: false }
}

fn trials_arg(arg: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<String>>> {
    match arg {
        Some(a) if !a.is_none() => match a.extract::<String>() {
            Ok(s) => Ok(Some(s.split(',').map(|x| x.trim().to_string()).collect())),
            Err(_) => Ok(Some(a.extract::<Vec<String>>()?)),
        },
        _ => Ok(None),
    }
}

/// Fit each trial's controller gains and reaction time, as `occufit fit` does with the same
/// flags: the same numbers bit for bit, for any thread count. Writes every fit file atomically
/// to `out` (default: fits/<dataset folder name>/, as the CLI) and then summary.csv; up-to-date
/// fit files are reused unless force=True.
///
/// A combined (braking and steering) dataset is fitted as the CLI fits it: each trial as one
/// problem with the 2.5D model (the default combined model, or a combined template), one `Fit`
/// per trial with plane `combined`; planes_apart=True (or a planar template) fits the two planes
/// apart with planar models instead, one `Fit` per trial and plane.
///
/// dataset_or_path: an occufit.Dataset or a folder. model: a template (dict, path or Fit; see
/// simulate). trials: ids to fit (list or comma-separated). seed: the search's seed. threads:
/// worker threads (default all cores). progress: None shows the CLI's progress on stderr (a bar
/// on a terminal), False nothing, or a callable(done, total, message) called on this thread.
/// The other keywords are the CLI's search flags.
///
/// Runs without the GIL. Ctrl-C raises KeyboardInterrupt within a second: no further trial is
/// started or written, no summary.csv; the files already written are complete. Library
/// warnings are OccufitWarning. Raises DataError / OccufitError with the CLI's messages.
#[pyfunction]
#[pyo3(signature = (dataset_or_path, model=None, trials=None, seed=0, threads=None, progress=None, *, out=None, force=false, window_s=None,
    particles=None, iterations=None, polish_starts=None, polish_iterations=None, scale_by_subject=false, warm_from=None, planes_apart=false))]
#[allow(clippy::too_many_arguments)]
fn fit(
    py: Python<'_>,
    dataset_or_path: &Bound<'_, PyAny>,
    model: Option<&Bound<'_, PyAny>>,
    trials: Option<&Bound<'_, PyAny>>,
    seed: u64,
    threads: Option<usize>,
    progress: Option<&Bound<'_, PyAny>>,
    out: Option<&Bound<'_, PyAny>>,
    force: bool,
    window_s: Option<f64>,
    particles: Option<usize>,
    iterations: Option<u64>,
    polish_starts: Option<usize>,
    polish_iterations: Option<u64>,
    scale_by_subject: bool,
    warm_from: Option<&Bound<'_, PyAny>>,
    planes_apart: bool,
) -> PyResult<fits::FitResults> {
    let progress = Progress::from_arg(progress)?;
    let ds = dataset_arg(py, dataset_or_path)?;
    let template = match model {
        Some(m) if !m.is_none() => Some(model_arg(py, Some(m))?),
        _ => None,
    };
    let args = cli::fit::Args {
        dataset: ds.dir.clone(),
        model: template.as_ref().and_then(|t| t.1.clone()).or_else(|| template.as_ref().map(|_| PathBuf::from(MODEL_DICT))),
        out: path_opt(out)?,
        trials: trials_arg(trials)?,
        warm_from: path_opt(warm_from)?,
        planes_apart,
        search: search_flags(seed, window_s, particles, iterations, (polish_starts, polish_iterations), scale_by_subject),
        run: run_flags(threads, force),
    };
    let work_ds = ds.clone();
    let (fits, out_dir) = run::run(py, &progress, move |obs| cli::fit::fit_any(&work_ds, &args, template.map(|t| t.0), obs))?;
    let fits = match fits {
        cli::fit::Fits::Planar(f) => f.into_iter().map(fits::AnyFit::Planar).collect(),
        cli::fit::Fits::Combined(f) => f.into_iter().map(fits::AnyFit::Combined).collect(),
    };
    fits::FitResults::new(py, fits, ds, &out_dir)
}

/// Fit candidate model structures (the forward selection over the built-in mechanisms, or `models`: template paths, simplest
/// first) to every trial and let the data choose, as `occufit compare`; writes its folder
/// (default fits/<dataset>/compare/) and returns compare.json as a dict. A combined series is
/// compared as the CLI compares it: planes-apart, the 2.5D kernels and the forward selection
/// over the 2.5D mechanisms (no `models`). Progress, Ctrl-C and errors as in fit().
#[pyfunction]
#[pyo3(signature = (dataset_or_path, models=None, seed=0, threads=None, progress=None, *, out=None, force=false, window_s=None,
    particles=None, iterations=None, polish_starts=None, polish_iterations=None, scale_by_subject=false))]
#[allow(clippy::too_many_arguments)]
fn compare<'py>(
    py: Python<'py>,
    dataset_or_path: &Bound<'py, PyAny>,
    models: Option<Vec<PathBuf>>,
    seed: u64,
    threads: Option<usize>,
    progress: Option<&Bound<'py, PyAny>>,
    out: Option<&Bound<'py, PyAny>>,
    force: bool,
    window_s: Option<f64>,
    particles: Option<usize>,
    iterations: Option<u64>,
    polish_starts: Option<usize>,
    polish_iterations: Option<u64>,
    scale_by_subject: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let progress = Progress::from_arg(progress)?;
    let ds = dataset_arg(py, dataset_or_path)?;
    let args = cli::compare::Args {
        dataset: ds.dir.clone(),
        candidates: cli::compare::CandidateSet::Forward,
        models,
        out: path_opt(out)?,
        search: search_flags(seed, window_s, particles, iterations, (polish_starts, polish_iterations), scale_by_subject),
        run: run_flags(threads, force),
    };
    let opts = cli::compare::options(&args).map_err(|e| to_py(py, e))?;
    if ds.maneuver == crate::data::Maneuver::Combined {
        let c = run::run(py, &progress, move |obs| match cli::compare::run_combined(&ds, &args, &opts, obs)? {
            crate::compare::combined::Outcome25::Done(c) => Ok(c),
            crate::compare::combined::Outcome25::Waiting { stage, .. } => {
                Err(crate::error::Error::Invalid(format!("the comparison waits for the fits of {stage}")))
            }
        })?;
        return json_value(py, &serde_json::to_value(&c).unwrap_or_default());
    }
    let f = run::run(py, &progress, move |obs| match crate::compare::run_compare(&ds, &opts, obs)? {
        crate::compare::Outcome::Done(f) => Ok(f),
        crate::compare::Outcome::Waiting { step, .. } => Err(crate::error::Error::Invalid(format!("the comparison waits for the fits of step {step}"))),
    })?;
    json_value(py, &serde_json::to_value(&f).unwrap_or_default())
}

/// Corridors of every angle channel on the onset-aligned time base, as `occufit corridor`:
/// method "pointwise" gives a dict of numpy arrays with the CLI's CSV columns, "arc-length" the
/// CLI's JSON as a dict.
#[pyfunction]
#[pyo3(signature = (dataset_or_path, window_s=None, from_s=0.0, method="pointwise", progress=None))]
fn corridor<'py>(
    py: Python<'py>,
    dataset_or_path: &Bound<'py, PyAny>,
    window_s: Option<f64>,
    from_s: f64,
    method: &str,
    progress: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let progress = Progress::from_arg(progress)?;
    let dir = dataset_arg(py, dataset_or_path)?.dir.clone();
    let method: cli::corridor::Method = choice(method, "method")?;
    let args = cli::corridor::Args { dataset: dir, out: None, window_s, from_s, method, quiet: false };
    let text = run::run(py, &progress, move |obs| cli::corridor::corridors_text(&args, obs))?;
    match method {
        cli::corridor::Method::Pointwise => Ok(csv_columns(py, &text)?.into_any()),
        cli::corridor::Method::ArcLength => json_text(py, &text),
    }
}

/// Classify the trials as slack, average and tense: `occufit types --json` as a dict (one
/// object per plane for a combined maneuver). fits: a fit folder whose onsets and windows to use
/// (default fits/<dataset>/ when it exists); bounds: "extremes" or "quantile".
#[pyfunction]
#[pyo3(signature = (dataset_or_path, fits=None, window_s=None, bounds="extremes"))]
fn types<'py>(
    py: Python<'py>,
    dataset_or_path: &Bound<'py, PyAny>,
    fits: Option<&Bound<'py, PyAny>>,
    window_s: Option<f64>,
    bounds: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let dir = dataset_arg(py, dataset_or_path)?.dir.clone();
    let args = cli::types::Args { dataset: dir, fits: path_opt(fits)?, compare: None, json: true, bounds: choice(bounds, "bounds")?, window_s };
    let (_, json) = run::run(py, &Progress::Silent, move |obs| cli::types::classify(&args, obs))?;
    json_text(py, &json)
}

/// Default gain sets per occupant type, as `occufit defaults` (fitting the trials first when
/// the fit folder holds none); writes the defaults file (default <fits>/defaults.json) and
/// returns it as a dict.
#[pyfunction]
#[pyo3(signature = (dataset_or_path, fits=None, out=None, bounds="extremes", window_s=None, seed=0, compare=None, model=None, progress=None))]
#[allow(clippy::too_many_arguments)]
fn defaults<'py>(
    py: Python<'py>,
    dataset_or_path: &Bound<'py, PyAny>,
    fits: Option<&Bound<'py, PyAny>>,
    out: Option<&Bound<'py, PyAny>>,
    bounds: &str,
    window_s: Option<f64>,
    seed: u64,
    compare: Option<&Bound<'py, PyAny>>,
    model: Option<&Bound<'py, PyAny>>,
    progress: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let progress = Progress::from_arg(progress)?;
    let dir = dataset_arg(py, dataset_or_path)?.dir.clone();
    let args = cli::defaults::Args {
        dataset: dir,
        fits: path_opt(fits)?,
        out: path_opt(out)?,
        bounds: choice(bounds, "bounds")?,
        window_s,
        seed,
        compare: path_opt(compare)?,
        model: path_opt(model)?,
        quiet: false,
    };
    let (f, _) = run::run(py, &progress, move |obs| cli::defaults::make(&args, obs))?;
    json_value(py, &serde_json::to_value(&f).unwrap_or_default())
}

/// Write the self-contained HTML report and report.json beside it, as `occufit report`;
/// returns {"html": path, "json": path, "data": the numbers of report.json}.
#[pyfunction]
#[pyo3(signature = (dataset_or_path, fits=None, defaults=None, out=None, bounds="extremes", compare=None, progress=None))]
#[allow(clippy::too_many_arguments)]
fn report<'py>(
    py: Python<'py>,
    dataset_or_path: &Bound<'py, PyAny>,
    fits: Option<&Bound<'py, PyAny>>,
    defaults: Option<&Bound<'py, PyAny>>,
    out: Option<&Bound<'py, PyAny>>,
    bounds: &str,
    compare: Option<&Bound<'py, PyAny>>,
    progress: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let progress = Progress::from_arg(progress)?;
    let dir = dataset_arg(py, dataset_or_path)?.dir.clone();
    let args = cli::report::Args {
        dataset: dir,
        fits: path_opt(fits)?,
        defaults: path_opt(defaults)?,
        out: path_opt(out)?,
        bounds: choice(bounds, "bounds")?,
        compare: path_opt(compare)?,
        quiet: false,
    };
    let (data, html, json) = run::run(py, &progress, move |obs| cli::report::write(&args, obs))?;
    let d = PyDict::new(py);
    d.set_item("html", html.display().to_string())?;
    d.set_item("json", json.display().to_string())?;
    d.set_item("data", json_value(py, &serde_json::to_value(&data).unwrap_or_default())?)?;
    Ok(d.into_any())
}

fn curve_arg(arg: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<f64>, Vec<f64>)> {
    let (t, v): (Bound<'_, PyAny>, Bound<'_, PyAny>) =
        arg.extract().map_err(|_| pyo3::exceptions::PyTypeError::new_err(format!("{name}: expected a pair (time_s, values) of arrays")))?;
    Ok((floats(&t, &format!("{name} time_s"))?, floats(&v, &format!("{name} values"))?))
}

/// ISO/TS 18571 objective rating of the comparison curve against the reference curve, each a
/// pair (time_s, values) of arrays: `occufit rate --json` as a dict {"corridor", "phase",
/// "magnitude", "slope", "overall", "grade"}. Raises OccufitError when they cannot be rated.
#[pyfunction]
fn rate<'py>(py: Python<'py>, reference: &Bound<'py, PyAny>, comparison: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let (rt, rv) = curve_arg(reference, "reference")?;
    let (ct, cv) = curve_arg(comparison, "comparison")?;
    let text =
        py.detach(|| cli::rate::rate_named((&rt, &rv), (&ct, &cv), ("reference", "comparison")).and_then(|r| cli::rate::json(&r))).map_err(|e| to_py(py, e))?;
    json_text(py, &text)
}

/// Write an FMI 2.0 co-simulation FMU of the model's controller (kind "controller") or the
/// whole occupant ("occupant"), as `occufit fmu`. The FMU carries occufit's plain shared
/// library: `library`, else $OCCUFIT_FMU_LIBRARY, else liboccufit.so beside the running
/// program (build it with `cargo build --release`: target/release/liboccufit.so).
#[pyfunction]
#[pyo3(signature = (model, kind, path, library=None))]
fn fmu(py: Python<'_>, model: Option<&Bound<'_, PyAny>>, kind: &str, path: PathBuf, library: Option<PathBuf>) -> PyResult<String> {
    let (model, _) = model_arg(py, model)?;
    let kind: crate::fmu::Kind = choice(kind, "kind")?;
    py.detach(|| match &library {
        Some(lib) => crate::fmu::build_fmu(&model, kind, lib).and_then(|b| crate::io::write_atomic(&path, &b)),
        None => crate::fmu::write_fmu(&model, kind, &path),
    })
    .map_err(|e| to_py(py, e))?;
    Ok(path.display().to_string())
}

/// The built-in model file as a dict (`occufit model --default --plane P`; example=True: with
/// every extension block, `occufit model --example`), to change and hand to simulate or fit.
/// plane: sagittal, lateral or combined (the 2.5D model of both planes).
#[pyfunction]
#[pyo3(signature = (plane="sagittal", example=false))]
fn default_model<'py>(py: Python<'py>, plane: &str, example: bool) -> PyResult<Bound<'py, PyAny>> {
    let v = if plane == "combined" {
        let m = if example { CombinedFile::example_model() } else { CombinedFile::default_model() };
        serde_json::to_value(m)
    } else {
        let plane = plane_arg(plane).map_err(|_| PyValueError::new_err(format!("plane `{plane}`; expected sagittal, lateral or combined")))?;
        serde_json::to_value(if example { crate::modelfile::blocks::example_model(plane) } else { ModelFile::default_for(plane) })
    };
    json_value(py, &v.map_err(|e| OccufitError::new_err(e.to_string()))?)
}

/// The module `occufit`.
#[pymodule(name = "occufit")]
fn occufit_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    // Before any parallel work: the stack nested fits need (`workers`).
    crate::workers::init_global();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("OccufitError", py.get_type::<OccufitError>())?;
    m.add("DataError", py.get_type::<DataError>())?;
    m.add("OccufitWarning", py.get_type::<OccufitWarning>())?;
    m.add_class::<data::Dataset>()?;
    m.add_class::<data::Trial>()?;
    m.add_class::<fits::Fit>()?;
    m.add_class::<fits::FitResults>()?;
    for f in [
        wrap_pyfunction!(simulate, m)?,
        wrap_pyfunction!(load_dataset, m)?,
        wrap_pyfunction!(check, m)?,
        wrap_pyfunction!(fit, m)?,
        wrap_pyfunction!(compare, m)?,
        wrap_pyfunction!(corridor, m)?,
        wrap_pyfunction!(types, m)?,
        wrap_pyfunction!(defaults, m)?,
        wrap_pyfunction!(rate, m)?,
        wrap_pyfunction!(report, m)?,
        wrap_pyfunction!(fmu, m)?,
        wrap_pyfunction!(default_model, m)?,
    ] {
        m.add_function(f)?;
    }
    Ok(())
}
