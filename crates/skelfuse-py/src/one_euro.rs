//! Python glue for `skelfuse_core::one_euro`: the One-Euro filter as a class, one sample or a whole
//! sequence per call. No algorithm here: convert, validate, map errors.

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use skelfuse_core::one_euro::{OneEuroConfig, OneEuroFilter};

use crate::arrays::{contiguous, describe, readonly};
use crate::errors::{error, Kind};

/// The One-Euro filter over samples of any shape (e.g. float32[J,3] mm); see ``skelfuse.one_euro``.
#[pyclass(name = "OneEuroFilter", module = "skelfuse._core")]
pub struct PyOneEuroFilter {
    inner: OneEuroFilter,
}

fn finite_time(t_s: f64, what: &str) -> PyResult<f64> {
    if t_s.is_finite() {
        Ok(t_s)
    } else {
        Err(error(Kind::Value, format!("{what}: expected a finite time in seconds, got {t_s}")))
    }
}

#[pymethods]
impl PyOneEuroFilter {
    /// A filter: cutoff at rest (Hz), its rise per mm/s of speed, the speed's own cutoff (Hz), and
    /// the longest gap (s) before the filter restarts.
    #[new]
    #[pyo3(signature = (min_cutoff_hz=1.7, beta_per_mm_s=0.02, derivative_cutoff_hz=1.0, max_gap_s=0.5))]
    fn new(min_cutoff_hz: f64, beta_per_mm_s: f64, derivative_cutoff_hz: f64, max_gap_s: f64) -> PyResult<Self> {
        let config = OneEuroConfig { min_cutoff_hz, beta_per_mm_s, derivative_cutoff_hz, max_gap_s };
        let inner = OneEuroFilter::new(config).map_err(|e| error(Kind::Value, format!("One-Euro filter: {e}")))?;
        Ok(Self { inner })
    }

    /// Filter one sample (float32, any shape) taken at ``t_s`` seconds → float32, the same shape.
    fn __call__<'py>(&mut self, py: Python<'py>, sample: &Bound<'py, PyAny>, t_s: f64) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let t_s = finite_time(t_s, "t_s")?;
        let x: PyReadonlyArrayDyn<'_, f32> = readonly(sample, "sample", "float32")?;
        let shape = x.shape().to_vec();
        let mut out = vec![0.0f32; x.len()];
        self.inner.filter(&contiguous(&x), t_s, &mut out);
        PyArray1::from_vec(py, out).reshape(shape)
    }

    /// Filter a sequence: ``samples`` float32[T, ...] taken at ``timestamps_s`` float64[T] → float32[T, ...]
    /// (the filter's state carries on from earlier calls).
    fn filter_sequence<'py>(&mut self, py: Python<'py>, samples: &Bound<'py, PyAny>, timestamps_s: Vec<f64>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let x: PyReadonlyArrayDyn<'_, f32> = readonly(samples, "samples", "float32")?;
        let shape = x.shape().to_vec();
        if shape.is_empty() || shape[0] != timestamps_s.len() {
            return Err(error(
                Kind::Shape,
                format!("samples: expected shape (T={}, ...) to match the timestamps, got {}", timestamps_s.len(), describe(&shape)),
            ));
        }
        for t in &timestamps_s {
            finite_time(*t, "timestamps_s")?;
        }
        let data = contiguous(&x);
        let mut out = vec![0.0f32; data.len()];
        let step = shape[1..].iter().product::<usize>();
        if step > 0 {
            for ((sample, o), &t_s) in data.chunks_exact(step).zip(out.chunks_exact_mut(step)).zip(&timestamps_s) {
                self.inner.filter(sample, t_s, o);
            }
        }
        PyArray1::from_vec(py, out).reshape(shape)
    }

    /// Forget the state: the next sample passes through unchanged.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// Lag (s) of the slowest-filtered coordinate of the last sample (0 after a restart).
    #[getter]
    fn last_lag_s(&self) -> f64 {
        self.inner.last_lag_s()
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyOneEuroFilter>()
}
