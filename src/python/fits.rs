//! `occufit.Fit` (one fitted trial in one plane) and `occufit.FitResults` (a dataset's fits):
//! the numbers of the fit files as attributes, `to_json()` the fit file itself.

use super::{arr, json_value, to_py};
use crate::fit::TrialFit;
use crate::population::defaults::Rating;
use pyo3::exceptions::{PyIndexError, PyKeyError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};

/// One fitted trial in one plane: the fit file's numbers as attributes. `to_json()` is the fit
/// file `occufit fit` writes, byte for byte.
#[pyclass(module = "occufit", frozen)]
pub struct Fit {
    pub(super) inner: TrialFit,
    ds: Arc<crate::data::Dataset>,
    ratings: OnceLock<BTreeMap<String, Rating>>,
}

impl Fit {
    /// A fit of a trial of `ds`.
    pub fn new(inner: TrialFit, ds: Arc<crate::data::Dataset>) -> Fit {
        Fit { inner, ds, ratings: OnceLock::new() }
    }
    /// `<trial>` for a single-plane maneuver, `<trial>.<plane>` for a combined one (as the file).
    fn key(&self) -> String {
        if self.ds.maneuver.planes().len() > 1 {
            format!("{}.{}", self.inner.record.trial_id, self.inner.record.plane.as_str())
        } else {
            self.inner.record.trial_id.clone()
        }
    }
    fn ratings_map(&self, py: Python<'_>) -> PyResult<&BTreeMap<String, Rating>> {
        if let Some(r) = self.ratings.get() {
            return Ok(r);
        }
        let (ds, f) = (&self.ds, &self.inner);
        let r = py.detach(|| crate::report::html::trial_report(ds, f, None)).map_err(|e| to_py(py, e))?;
        Ok(self.ratings.get_or_init(|| r.iso18571))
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
        self.inner.record.trial_id.clone()
    }
    /// Plane of the fit (`sagittal`: pitch, `lateral`: roll).
    #[getter]
    fn plane(&self) -> &'static str {
        self.inner.record.plane.as_str()
    }
    /// The fit file (written by the fit, or reused when up to date).
    #[getter]
    fn file(&self) -> String {
        self.inner.file.display().to_string()
    }
    /// True when an up-to-date fit file was reused instead of fitting.
    #[getter]
    fn reused(&self) -> bool {
        self.inner.reused
    }
    /// Cost at the optimum (the fit file's `cost`; 0 is a perfect fit).
    #[getter]
    fn cost(&self) -> f64 {
        self.inner.record.cost
    }
    /// Onset used, s on the trial's time base.
    #[getter]
    fn onset_s(&self) -> f64 {
        self.inner.record.onset_s
    }
    /// Fit window after onset, s.
    #[getter]
    fn window_s(&self) -> f64 {
        self.inner.record.window_s
    }
    /// Fitted reaction time Tr, s.
    #[getter]
    fn reaction_time_s(&self) -> f64 {
        self.inner.model.controller.reaction_time_s
    }
    /// Fitted value of every parameter, by name (`torso.kp_low`, ..., `reaction_time_s`).
    #[getter]
    fn parameters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for p in &self.inner.record.parameters {
            d.set_item(&p.name, p.value)?;
        }
        Ok(d)
    }
    /// 95 % interval `(lower_95, upper_95)` of every parameter, by name.
    #[getter]
    fn intervals<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for p in &self.inner.record.parameters {
            d.set_item(&p.name, (p.lower_95, p.upper_95))?;
        }
        Ok(d)
    }
    /// Identifiability of every parameter, by name: `identified`, `at_bound`,
    /// `rel_half_width_95`, `se_natural` (the fit file's entries; rule in `identified_rule`).
    #[getter]
    fn identifiability<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for p in &self.inner.record.parameters {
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
        self.inner.record.identified_rule.clone()
    }
    /// Goodness of fit per channel: the fit file's `channels` entries by channel name.
    #[getter]
    fn channels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for c in &self.inner.record.channels {
            d.set_item(&c.name, json_value(py, &serde_json::to_value(c).unwrap_or_default())?)?;
        }
        Ok(d)
    }
    /// Parameter correlation matrix (rows and columns in the order of `parameters`).
    #[getter]
    fn correlation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let rows: Vec<Bound<'py, numpy::PyArray1<f64>>> = self.inner.record.correlation.iter().map(|r| arr(py, r.clone())).collect();
        let np = py.import("numpy")?;
        if rows.is_empty() {
            return np.call_method1("zeros", ((0, 0),));
        }
        np.call_method1("vstack", (rows,))
    }
    /// AIC and BIC of the fit's residuals (`{"aic", "bic", ...}`), or None.
    #[getter]
    fn information<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_value(py, &serde_json::to_value(&self.inner.record.information).unwrap_or_default())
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
        json_value(py, &serde_json::to_value(&self.inner.model).unwrap_or_default())
    }
    /// The fit file's `fit` block as a dict (every number of the fit).
    #[getter]
    fn record<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_value(py, &serde_json::to_value(&self.inner.record).unwrap_or_default())
    }
    /// The fit file as `occufit fit` writes it (pretty JSON, trailing newline).
    fn to_json(&self) -> PyResult<String> {
        let mut s = serde_json::to_string_pretty(&self.inner.model).map_err(|e| super::OccufitError::new_err(e.to_string()))?;
        s.push('\n');
        Ok(s)
    }
    fn __repr__(&self) -> String {
        format!("<occufit.Fit {} ({}): cost {:.4}, Tr {:.3} s>", self.inner.record.trial_id, self.plane(), self.inner.record.cost, self.reaction_time_s())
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
    pub fn new(py: Python<'_>, fits: Vec<TrialFit>, ds: Arc<crate::data::Dataset>, out_dir: &std::path::Path) -> PyResult<FitResults> {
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
        let fits: Vec<TrialFit> = self.fits.iter().map(|f| f.get().inner.clone()).collect();
        crate::fit::summary_csv(&fits)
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
            for p in &f.inner.record.parameters {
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
