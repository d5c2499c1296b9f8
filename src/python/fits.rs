//! `occufit.Fit` (one fitted trial in one plane, or a combined trial's 2.5D fit of both planes
//! at once) and `occufit.FitResults` (a dataset's fits): the numbers of the fit files as
//! attributes, `to_json()` the fit file itself.

use super::{arr, json_value, to_py};
use crate::fit::combined::CombinedFit;
use crate::fit::TrialFit;
use crate::population::defaults::Rating;
use pyo3::exceptions::{PyIndexError, PyKeyError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};

/// A fit of either kind.
#[derive(Debug, Clone)]
pub enum AnyFit {
    /// One trial in one plane.
    Planar(TrialFit),
    /// A combined trial, both planes as one problem (the 2.5D model).
    Combined(CombinedFit),
}

/// `$e` with `$r` the fit's record (the same fields in both kinds).
macro_rules! with_record {
    ($fit:expr, $r:ident => $e:expr) => {
        match $fit {
            AnyFit::Planar(f) => {
                let $r = &f.record;
                $e
            }
            AnyFit::Combined(f) => {
                let $r = &f.record;
                $e
            }
        }
    };
}

impl AnyFit {
    /// The fitted model file as JSON.
    pub fn model_json(&self) -> serde_json::Value {
        match self {
            AnyFit::Planar(f) => serde_json::to_value(&f.model),
            AnyFit::Combined(f) => serde_json::to_value(&f.model),
        }
        .unwrap_or_default()
    }
    /// The fitted model file.
    pub fn model(&self) -> crate::modelfile::AnyModel {
        match self {
            AnyFit::Planar(f) => crate::modelfile::AnyModel::Planar(f.model.clone()),
            AnyFit::Combined(f) => crate::modelfile::AnyModel::Combined(f.model.clone()),
        }
    }
    fn file(&self) -> &std::path::Path {
        match self {
            AnyFit::Planar(f) => &f.file,
            AnyFit::Combined(f) => &f.file,
        }
    }
    fn reused(&self) -> bool {
        match self {
            AnyFit::Planar(f) => f.reused,
            AnyFit::Combined(f) => f.reused,
        }
    }
}

/// One fitted trial in one plane, or a combined trial's 2.5D fit (plane `combined`): the fit
/// file's numbers as attributes. `to_json()` is the fit file `occufit fit` writes, byte for byte.
#[pyclass(module = "occufit", frozen)]
pub struct Fit {
    pub(super) inner: AnyFit,
    ds: Arc<crate::data::Dataset>,
    ratings: OnceLock<BTreeMap<String, Rating>>,
}

impl Fit {
    /// A fit of a trial of `ds`.
    pub fn new(inner: AnyFit, ds: Arc<crate::data::Dataset>) -> Fit {
        Fit { inner, ds, ratings: OnceLock::new() }
    }
    /// `<trial>` for a single-plane maneuver and a 2.5D fit, `<trial>.<plane>` for a planar fit
    /// of a combined one (as the file).
    fn key(&self) -> String {
        match &self.inner {
            AnyFit::Planar(f) if self.ds.maneuver.planes().len() > 1 => format!("{}.{}", f.record.trial_id, f.record.plane.as_str()),
            f => with_record!(f, r => r.trial_id.clone()),
        }
    }
    fn ratings_map(&self, py: Python<'_>) -> PyResult<&BTreeMap<String, Rating>> {
        if let Some(r) = self.ratings.get() {
            return Ok(r);
        }
        let ds = &self.ds;
        let r = py
            .detach(|| match &self.inner {
                AnyFit::Planar(f) => crate::report::html::trial_report(ds, f, None).map(|r| r.iso18571),
                AnyFit::Combined(f) => crate::report::combined::combined_trial_report(ds, f, None).map(|r| r.iso18571),
            })
            .map_err(|e| to_py(py, e))?;
        Ok(self.ratings.get_or_init(|| r))
    }
}

fn rating_dict<'py>(py: Python<'py>, r: &Rating) -> PyResult<Bound<'py, PyAny>> {
    json_value(py, &serde_json::to_value(r).unwrap_or_default())
}

#[pymethods]
impl Fit {
    /// Trial id.
    #[getter]
    fn trial_id(&self) -> String {
        with_record!(&self.inner, r => r.trial_id.clone())
    }
    /// Plane of the fit (`sagittal`: pitch, `lateral`: roll; `combined`: the 2.5D fit of both).
    #[getter]
    fn plane(&self) -> &'static str {
        match &self.inner {
            AnyFit::Planar(f) => f.record.plane.as_str(),
            AnyFit::Combined(_) => "combined",
        }
    }
    /// The fit file (written by the fit, or reused when up to date).
    #[getter]
    fn file(&self) -> String {
        self.inner.file().display().to_string()
    }
    /// True when an up-to-date fit file was reused instead of fitting.
    #[getter]
    fn reused(&self) -> bool {
        self.inner.reused()
    }
    /// Cost at the optimum (the fit file's `cost`; 0 is a perfect fit).
    #[getter]
    fn cost(&self) -> f64 {
        with_record!(&self.inner, r => r.cost)
    }
    /// Onset used, s on the trial's time base.
    #[getter]
    fn onset_s(&self) -> f64 {
        with_record!(&self.inner, r => r.onset_s)
    }
    /// Fit window after onset, s.
    #[getter]
    fn window_s(&self) -> f64 {
        with_record!(&self.inner, r => r.window_s)
    }
    /// Fitted reaction time Tr, s (a 2.5D fit with a `Tr` per plane: `{"sagittal": ..,
    /// "lateral": ..}`).
    #[getter]
    fn reaction_time_s<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        match &self.inner {
            AnyFit::Planar(f) => Ok(f.model.controller.reaction_time_s.into_pyobject(py)?.into_any()),
            AnyFit::Combined(f) => json_value(py, &serde_json::to_value(f.model.controller.reaction_time_s).unwrap_or_default()),
        }
    }
    /// Fitted value of every parameter, by name (`torso.kp_low`, ..., `reaction_time_s`).
    #[getter]
    fn parameters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for p in with_record!(&self.inner, r => &r.parameters) {
            d.set_item(&p.name, p.value)?;
        }
        Ok(d)
    }
    /// 95 % interval `(lower_95, upper_95)` of every parameter, by name.
    #[getter]
    fn intervals<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for p in with_record!(&self.inner, r => &r.parameters) {
            d.set_item(&p.name, (p.lower_95, p.upper_95))?;
        }
        Ok(d)
    }
    /// Identifiability of every parameter, by name: `identified`, `at_bound`,
    /// `rel_half_width_95`, `se_natural` (the fit file's entries; rule in `identified_rule`).
    #[getter]
    fn identifiability<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for p in with_record!(&self.inner, r => &r.parameters) {
            let e = PyDict::new(py);
            e.set_item("identified", p.identified)?;
            e.set_item("at_bound", p.at_bound)?;
            e.set_item("rel_half_width_95", p.rel_half_width_95)?;
            e.set_item("se_natural", p.se_natural)?;
            d.set_item(&p.name, e)?;
        }
        Ok(d)
    }
    /// The rule for `identified`, in words.
    #[getter]
    fn identified_rule(&self) -> String {
        with_record!(&self.inner, r => r.identified_rule.clone())
    }
    /// Goodness of fit per channel: the fit file's `channels` entries by channel name.
    #[getter]
    fn channels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for c in with_record!(&self.inner, r => &r.channels) {
            d.set_item(&c.name, json_value(py, &serde_json::to_value(c).unwrap_or_default())?)?;
        }
        Ok(d)
    }
    /// Parameter correlation matrix (rows and columns in the order of `parameters`).
    #[getter]
    fn correlation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let rows: Vec<Bound<'py, numpy::PyArray1<f64>>> = with_record!(&self.inner, r => &r.correlation).iter().map(|r| arr(py, r.clone())).collect();
        let np = py.import("numpy")?;
        if rows.is_empty() {
            return np.call_method1("zeros", ((0, 0),));
        }
        np.call_method1("vstack", (rows,))
    }
    /// AIC and BIC of the fit's residuals (`{"aic", "bic", ...}`), or None.
    #[getter]
    fn information<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_value(py, &with_record!(&self.inner, r => serde_json::to_value(&r.information)).unwrap_or_default())
    }
    /// ISO/TS 18571 rating of the fitted against the measured trace per channel over the fit
    /// window, missing samples left out (as `occufit report` rates every fit): by channel,
    /// `{"corridor", "phase", "magnitude", "slope", "overall", "grade"}`. Computed on first use.
    #[getter]
    fn ratings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (c, r) in self.ratings_map(py)? {
            d.set_item(c, rating_dict(py, r)?)?;
        }
        Ok(d)
    }
    /// The fitted model file as a dict (the template with the fitted gains, Tr, onset and the
    /// `fit` block): hand it to `occufit.simulate` or `occufit.fmu`.
    #[getter]
    fn model<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_value(py, &self.inner.model_json())
    }
    /// The fit file's `fit` block as a dict (every number of the fit).
    #[getter]
    fn record<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_value(py, &with_record!(&self.inner, r => serde_json::to_value(r)).unwrap_or_default())
    }
    /// The fit file as `occufit fit` writes it (pretty JSON, trailing newline).
    fn to_json(&self) -> PyResult<String> {
        let mut s = match &self.inner {
            AnyFit::Planar(f) => serde_json::to_string_pretty(&f.model),
            AnyFit::Combined(f) => serde_json::to_string_pretty(&f.model),
        }
        .map_err(|e| super::OccufitError::new_err(e.to_string()))?;
        s.push('\n');
        Ok(s)
    }
    fn __repr__(&self) -> String {
        let tr = match &self.inner {
            AnyFit::Planar(f) => format!("{:.3} s", f.model.controller.reaction_time_s),
            AnyFit::Combined(f) => match f.model.controller.reaction_time_s.per_plane() {
                [a, b] if a == b => format!("{a:.3} s"),
                [a, b] => format!("{a:.3} s sagittal, {b:.3} s lateral"),
            },
        };
        format!("<occufit.Fit {} ({}): cost {:.4}, Tr {tr}>", self.trial_id(), self.plane(), self.cost())
    }
}

/// The fits of a dataset, in the order of dataset.json (and plane): index by position or by
/// key (the trial id; `<trial>.<plane>` for a combined maneuver), iterate over the `Fit`s.
#[pyclass(module = "occufit", frozen)]
pub struct FitResults {
    fits: Vec<Py<Fit>>,
    out_dir: String,
}

impl FitResults {
    /// The results of `fits` of `ds`, written to `out_dir`.
    pub fn new(py: Python<'_>, fits: Vec<AnyFit>, ds: Arc<crate::data::Dataset>, out_dir: &std::path::Path) -> PyResult<FitResults> {
        let fits = fits.into_iter().map(|f| Py::new(py, Fit::new(f, ds.clone()))).collect::<PyResult<_>>()?;
        Ok(FitResults { fits, out_dir: out_dir.display().to_string() })
    }
    fn by_key<'py, F>(&self, py: Python<'py>, f: F) -> PyResult<Bound<'py, PyDict>>
    where
        F: Fn(&Fit) -> PyResult<Bound<'py, PyAny>>,
    {
        let d = PyDict::new(py);
        for fit in &self.fits {
            let fit = fit.get();
            d.set_item(fit.key(), f(fit)?)?;
        }
        Ok(d)
    }
}

#[pymethods]
impl FitResults {
    /// The `Fit`s, in order.
    #[getter]
    fn fits<'py>(&self, py: Python<'py>) -> Vec<Py<Fit>> {
        self.fits.iter().map(|f| f.clone_ref(py)).collect()
    }
    /// The folder of the fit files and summary.csv.
    #[getter]
    fn out_dir(&self) -> String {
        self.out_dir.clone()
    }
    /// The keys (trial ids; `<trial>.<plane>` for a combined maneuver), in order.
    fn keys(&self) -> Vec<String> {
        self.fits.iter().map(|f| f.get().key()).collect()
    }
    /// Cost of every fit, by key.
    #[getter]
    fn costs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.by_key(py, |f| Ok(f.cost().into_pyobject(py)?.into_any()))
    }
    /// `Fit.parameters` of every fit, by key.
    #[getter]
    fn parameters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.by_key(py, |f| Ok(f.parameters(py)?.into_any()))
    }
    /// `Fit.intervals` of every fit, by key.
    #[getter]
    fn intervals<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.by_key(py, |f| Ok(f.intervals(py)?.into_any()))
    }
    /// `Fit.identifiability` of every fit, by key.
    #[getter]
    fn identifiability<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.by_key(py, |f| Ok(f.identifiability(py)?.into_any()))
    }
    /// `Fit.ratings` of every fit, by key (computed on first use).
    #[getter]
    fn ratings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.by_key(py, |f| Ok(f.ratings(py)?.into_any()))
    }
    /// summary.csv as `occufit fit` writes it.
    fn summary_csv(&self) -> String {
        let planar: Vec<TrialFit> = self.fits.iter().filter_map(|f| if let AnyFit::Planar(p) = &f.get().inner { Some(p.clone()) } else { None }).collect();
        if planar.len() == self.fits.len() {
            return crate::fit::summary_csv(&planar);
        }
        crate::fit::summary_rows(self.fits.iter().filter_map(|f| if let AnyFit::Combined(c) = &f.get().inner { Some((&c.record, "combined")) } else { None }))
    }
    /// One row per fit (key, trial, plane, cost, every parameter) as a pandas DataFrame
    /// (needs pandas).
    fn to_frame<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let pd = py.import("pandas")?;
        let rows = PyList::empty(py);
        for fit in &self.fits {
            let f = fit.get();
            let row = PyDict::new(py);
            row.set_item("key", f.key())?;
            row.set_item("trial_id", f.trial_id())?;
            row.set_item("plane", f.plane())?;
            row.set_item("cost", f.cost())?;
            for p in with_record!(&f.inner, r => &r.parameters) {
                row.set_item(&p.name, p.value)?;
            }
            rows.append(row)?;
        }
        pd.call_method1("DataFrame", (rows,))?.call_method1("set_index", ("key",))
    }
    fn __len__(&self) -> usize {
        self.fits.len()
    }
    fn __getitem__(&self, py: Python<'_>, key: &Bound<'_, PyAny>) -> PyResult<Py<Fit>> {
        let n = self.fits.len();
        if let Ok(i) = key.extract::<isize>() {
            let j = if i < 0 { i + n as isize } else { i };
            return if (0..n as isize).contains(&j) {
                Ok(self.fits[j as usize].clone_ref(py))
            } else {
                Err(PyIndexError::new_err(format!("fit index {i} out of range ({n} fits)")))
            };
        }
        let k: String = key.extract()?;
        self.fits
            .iter()
            .find(|f| f.get().key() == k)
            .map(|f| f.clone_ref(py))
            .ok_or_else(|| PyKeyError::new_err(format!("no fit `{k}`; expected one of {}", self.keys().join(", "))))
    }
    fn __iter__(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        Ok(PyList::new(py, self.fits(py))?.call_method0("__iter__")?.unbind())
    }
    fn __repr__(&self) -> String {
        format!("<occufit.FitResults: {} fits in {}>", self.fits.len(), self.out_dir)
    }
}
