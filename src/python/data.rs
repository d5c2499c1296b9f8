//! `occufit.Dataset` and `occufit.Trial`: a loaded, validated dataset and its trials, the
//! recorded channels as numpy arrays (missing samples NaN).

use super::{arr, json_value};
use numpy::PyArray1;
use pyo3::exceptions::{PyIndexError, PyKeyError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Arc;

/// A dataset folder read and validated by `occufit.load_dataset` (the same reader as every
/// CLI command). Index it by trial id or position; iterate over its trials.
#[pyclass(module = "occufit", frozen)]
pub struct Dataset {
    pub(super) inner: Arc<crate::data::Dataset>,
}

/// One recorded trial of a dataset: sample times, vehicle accelerations, relative angles.
#[pyclass(module = "occufit", frozen)]
pub struct Trial {
    ds: Arc<crate::data::Dataset>,
    index: usize,
}

impl Trial {
    fn t(&self) -> &crate::data::Trial {
        &self.ds.trials[self.index]
    }
}

fn missing_nan(v: &[Option<f64>]) -> Vec<f64> {
    v.iter().map(|x| x.unwrap_or(f64::NAN)).collect()
}

#[pymethods]
impl Dataset {
    /// The dataset folder.
    #[getter]
    fn dir(&self) -> String {
        self.inner.dir.display().to_string()
    }
    /// `name` from dataset.json.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }
    /// The maneuver (`braking`, `lane_change`, `combined`, `sled_frontal`, `sled_lateral`).
    #[getter]
    fn maneuver(&self) -> &'static str {
        self.inner.maneuver.as_str()
    }
    /// The planes a fit uses (`sagittal`, `lateral`).
    #[getter]
    fn planes(&self) -> Vec<&'static str> {
        self.inner.maneuver.planes().iter().map(|p| p.as_str()).collect()
    }
    /// Default fit window after onset, s.
    #[getter]
    fn default_window_s(&self) -> f64 {
        self.inner.maneuver.default_window_s()
    }
    /// The trial ids, in the order of dataset.json.
    #[getter]
    fn trial_ids(&self) -> Vec<String> {
        self.inner.trials.iter().map(|t| t.id.clone()).collect()
    }
    /// The trials, in the order of dataset.json.
    #[getter]
    fn trials(&self) -> Vec<Trial> {
        (0..self.inner.trials.len()).map(|index| Trial { ds: self.inner.clone(), index }).collect()
    }
    /// The reader's warnings (`file:line:column: message`).
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.inner.warnings.iter().map(|d| d.to_string()).collect()
    }
    fn __len__(&self) -> usize {
        self.inner.trials.len()
    }
    fn __getitem__(&self, key: &Bound<'_, PyAny>) -> PyResult<Trial> {
        let n = self.inner.trials.len();
        if let Ok(i) = key.extract::<isize>() {
            let j = if i < 0 { i + n as isize } else { i };
            return if (0..n as isize).contains(&j) {
                Ok(Trial { ds: self.inner.clone(), index: j as usize })
            } else {
                Err(PyIndexError::new_err(format!("trial index {i} out of range ({n} trials)")))
            };
        }
        let id: String = key.extract()?;
        match self.inner.trials.iter().position(|t| t.id == id) {
            Some(index) => Ok(Trial { ds: self.inner.clone(), index }),
            None => Err(PyKeyError::new_err(format!("no trial `{id}`; expected one of {}", self.trial_ids().join(", ")))),
        }
    }
    fn __iter__(slf: PyRef<'_, Self>) -> PyResult<Py<PyAny>> {
        let py = slf.py();
        let list = pyo3::types::PyList::new(py, slf.trials())?;
        Ok(list.call_method0("__iter__")?.unbind())
    }
    fn __repr__(&self) -> String {
        format!("<occufit.Dataset {:?}: {}, {} trials>", self.inner.name, self.inner.maneuver.as_str(), self.inner.trials.len())
    }
}

#[pymethods]
impl Trial {
    /// Trial id from dataset.json.
    #[getter]
    fn id(&self) -> String {
        self.t().id.clone()
    }
    /// The trial's CSV file.
    #[getter]
    fn file(&self) -> String {
        self.t().file.display().to_string()
    }
    /// Subject metadata (`id`, `sex`, `mass_kg`, `height_cm`, `age_y`; absent ones None).
    #[getter]
    fn subject<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_value(py, &serde_json::to_value(&self.t().subject).unwrap_or_default())
    }
    /// `onset_s` from dataset.json, or None.
    #[getter]
    fn onset_given_s(&self) -> Option<f64> {
        self.t().onset_given_s
    }
    /// Sample times, s.
    #[getter]
    fn time_s<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arr(py, self.t().time_s.clone())
    }
    /// Vehicle longitudinal acceleration, m/s^2 (braking negative), or None.
    #[getter]
    fn accel_x_mps2<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.t().accel_x_mps2.clone().map(|v| arr(py, v))
    }
    /// Vehicle lateral acceleration, m/s^2 (positive to the left), or None.
    #[getter]
    fn accel_y_mps2<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.t().accel_y_mps2.clone().map(|v| arr(py, v))
    }
    /// Relative angle channels by column name (`torso_pitch_deg`, ...), deg; missing samples NaN.
    #[getter]
    fn angles<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for c in &self.t().angles {
            d.set_item(&c.name, arr(py, missing_nan(&c.values_deg)))?;
        }
        Ok(d)
    }
    /// Shoulder belt force, kN (missing samples NaN), or None.
    #[getter]
    #[pyo3(name = "belt_force_kN")]
    fn belt_force_kn<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.t().belt_force_kn.as_ref().map(|v| arr(py, missing_nan(v)))
    }
    /// Every channel by its CSV column name (`time_s`, `accel_x_mps2`, angles, `belt_force_kN`).
    fn columns<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("time_s", self.time_s(py))?;
        if let Some(a) = self.accel_x_mps2(py) {
            d.set_item("accel_x_mps2", a)?;
        }
        if let Some(a) = self.accel_y_mps2(py) {
            d.set_item("accel_y_mps2", a)?;
        }
        for (k, v) in self.angles(py)?.iter() {
            d.set_item(k, v)?;
        }
        if let Some(b) = self.belt_force_kn(py) {
            d.set_item("belt_force_kN", b)?;
        }
        Ok(d)
    }
    /// The onset the fit uses in `plane` (default: the dataset's first plane) as
    /// `(onset_s, "given" | "detected")`, or None when none is given or detected.
    #[pyo3(signature = (plane=None))]
    fn onset(&self, plane: Option<&str>) -> PyResult<Option<(f64, &'static str)>> {
        let plane = match plane {
            None => self.ds.maneuver.planes()[0],
            Some(p) => super::plane_arg(p)?,
        };
        Ok(self.t().onset_s(plane).map(|(t, s)| (t, if s == crate::data::OnsetSource::Given { "given" } else { "detected" })))
    }
    fn __repr__(&self) -> String {
        format!("<occufit.Trial {} ({} samples)>", self.t().id, self.t().time_s.len())
    }
}
