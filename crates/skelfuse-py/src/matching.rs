//! Python glue for `skelfuse_core::matching`: batch frame matching over numpy timestamp arrays and
//! the streaming matcher as a class. No algorithm here: convert, validate, release the GIL, map errors.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use skelfuse_core::matching::{match_batch, MatchConfig, MatchCounts, MatchError, StreamingMatcher, Tick};

use crate::errors::{error, Kind};

/// `(tick_times_us int64[T], frame_indices int64[T, K], counts dict)`.
type BatchResult<'py> = (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray2<i64>>, Bound<'py, PyDict>);

/// A bad configuration is a value error; a bad stream (timestamps out of order) is a recording error.
fn match_error(err: &MatchError) -> PyErr {
    let kind = match err {
        MatchError::NotIncreasing { .. } => Kind::Recording,
        MatchError::NoCameras
        | MatchError::OffsetsLength { .. }
        | MatchError::NegativeTolerance(_)
        | MatchError::DeadlineTooShort { .. }
        | MatchError::ReferenceOutOfRange { .. }
        | MatchError::MinCameras { .. }
        | MatchError::CameraOutOfRange { .. } => Kind::Value,
    };
    error(kind, err.to_string())
}

fn config(
    tolerance_us: i64,
    offsets_us: Option<Vec<i64>>,
    reference: usize,
    min_cameras: usize,
    deadline_us: Option<i64>,
    max_pending: Option<usize>,
) -> MatchConfig {
    let default = MatchConfig::default();
    MatchConfig {
        tolerance_us,
        offsets_us: offsets_us.unwrap_or_default(),
        reference,
        min_cameras,
        deadline_us: deadline_us.unwrap_or(default.deadline_us),
        max_pending: max_pending.unwrap_or(default.max_pending),
    }
}

fn counts_dict<'py>(py: Python<'py>, counts: &MatchCounts) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("frames", counts.frames.clone())?;
    d.set_item("matched", counts.matched.clone())?;
    d.set_item("unmatched", counts.unmatched.clone())?;
    d.set_item("dropped", counts.dropped.clone())?;
    d.set_item("overflowed", counts.overflowed.clone())?;
    d.set_item("rejected", counts.rejected.clone())?;
    d.set_item("ticks", counts.ticks)?;
    d.set_item("complete_ticks", counts.complete_ticks)?;
    d.set_item("dropped_ticks", counts.dropped_ticks)?;
    d.set_item("deadline_ticks", counts.deadline_ticks)?;
    Ok(d)
}

/// match_timestamps(timestamps_us, tolerance_us=2000, offsets_us=None, reference=0, min_cameras=1)
///
/// Group the frames of K cameras into ticks. `timestamps_us` is a list of K int64[N_k] arrays
/// (strictly increasing device timestamps). Returns `(tick_times_us int64[T], frame_indices
/// int64[T, K] with -1 where a camera is missing, counts dict)`. Copies the timestamps once.
#[pyfunction]
#[pyo3(signature = (timestamps_us, tolerance_us=2000, offsets_us=None, reference=0, min_cameras=1))]
fn match_timestamps<'py>(
    py: Python<'py>,
    timestamps_us: Vec<PyReadonlyArray1<'py, i64>>,
    tolerance_us: i64,
    offsets_us: Option<Vec<i64>>,
    reference: usize,
    min_cameras: usize,
) -> PyResult<BatchResult<'py>> {
    let streams: Vec<Vec<i64>> = timestamps_us.iter().map(|a| a.as_array().to_vec()).collect();
    let cfg = config(tolerance_us, offsets_us, reference, min_cameras, None, None);
    let result = py.detach(move || {
        let refs: Vec<&[i64]> = streams.iter().map(Vec::as_slice).collect();
        match_batch(&refs, &cfg)
    });
    let matched = result.map_err(|e| match_error(&e))?;
    let shape = (matched.num_ticks(), matched.num_cameras);
    let indices = Array2::from_shape_vec(shape, matched.frame_indices)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
    Ok((
        matched.tick_times_us.into_pyarray(py),
        indices.into_pyarray(py),
        counts_dict(py, &matched.counts)?,
    ))
}

/// StreamingMatcher(num_cameras, tolerance_us=2000, offsets_us=None, reference=0, min_cameras=1,
/// deadline_us=50000, max_pending=256)
///
/// Feed frames one by one with `push(camera, timestamp_us, item)`; `pop_tick(now_us=None)` returns
/// the next decided tick as `(time_us, [None | (timestamp_us, item)] * K)` or None; `flush()` ends
/// the input. `item` is any Python object (e.g. the decoded frame). See `skelfuse_core::matching`.
#[pyclass(name = "StreamingMatcher", module = "skelfuse._core")]
struct PyStreamingMatcher {
    inner: StreamingMatcher<Py<PyAny>>,
}

#[pymethods]
impl PyStreamingMatcher {
    #[new]
    #[pyo3(signature = (num_cameras, tolerance_us=2000, offsets_us=None, reference=0, min_cameras=1, deadline_us=None, max_pending=None))]
    fn new(
        num_cameras: usize,
        tolerance_us: i64,
        offsets_us: Option<Vec<i64>>,
        reference: usize,
        min_cameras: usize,
        deadline_us: Option<i64>,
        max_pending: Option<usize>,
    ) -> PyResult<Self> {
        let cfg = config(tolerance_us, offsets_us, reference, min_cameras, deadline_us, max_pending);
        let inner = StreamingMatcher::new(num_cameras, cfg).map_err(|e| match_error(&e))?;
        Ok(Self { inner })
    }

    /// Add a frame of camera index `camera` (0..K) stamped `timestamp_us` on its device clock.
    fn push(&mut self, camera: usize, timestamp_us: i64, item: Py<PyAny>) -> PyResult<()> {
        self.inner.push(camera, timestamp_us, item).map_err(|e| match_error(&e))
    }

    /// The next decided tick, or None. With `now_us` (reference clock), also emit past the deadline.
    #[pyo3(signature = (now_us=None))]
    fn pop_tick<'py>(&mut self, py: Python<'py>, now_us: Option<i64>) -> PyResult<Option<Bound<'py, PyTuple>>> {
        let tick = match now_us {
            Some(now) => self.inner.pop_tick_at(now),
            None => self.inner.pop_tick(),
        };
        tick.map(|t| tick_tuple(py, t)).transpose()
    }

    /// The next tick regardless of cameras still to come (end of input), or None when empty.
    fn flush<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyTuple>>> {
        self.inner.flush().map(|t| tick_tuple(py, t)).transpose()
    }

    /// Frames waiting for their tick.
    #[getter]
    fn num_pending(&self) -> usize {
        self.inner.num_pending()
    }

    /// The counters (frames, matched, unmatched, dropped, overflowed, rejected per camera; ticks...).
    #[getter]
    fn counts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        counts_dict(py, self.inner.counts())
    }
}

fn tick_tuple<'py>(py: Python<'py>, tick: Tick<Py<PyAny>>) -> PyResult<Bound<'py, PyTuple>> {
    let frames = PyList::empty(py);
    for frame in tick.frames {
        match frame {
            Some(arrived) => frames.append((arrived.timestamp_us, arrived.item))?,
            None => frames.append(py.None())?,
        }
    }
    PyTuple::new(py, [tick.time_us.into_pyobject(py)?.into_any(), frames.into_any()])
}

/// Register the matching functions and classes on the `skelfuse._core` module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(match_timestamps, m)?)?;
    m.add_class::<PyStreamingMatcher>()?;
    Ok(())
}
