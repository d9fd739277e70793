//! Python glue for `skelfuse_core::wire`: encode a camera frame from numpy arrays, decode one into
//! numpy arrays. Validation is the core's; errors become `skelfuse.WireError` (shapes: `ShapeError`).

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use skelfuse_core::wire::{self, WireFrame};

use crate::arrays::{contiguous, describe, readonly};
use crate::errors::{error, Kind};

fn shaped<'py, T: numpy::Element>(py: Python<'py>, data: Vec<T>, shape: &[usize]) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    PyArray1::from_vec(py, data).reshape(shape.to_vec())
}

fn expect_shape(what: &str, got: &[usize], expected: &[usize]) -> PyResult<()> {
    if got == expected {
        Ok(())
    } else {
        Err(error(Kind::Shape, format!("{what}: expected shape {}, got {}", describe(expected), describe(got))))
    }
}

/// encode_wire_frame(camera_id, sequence, device_timestamp_us, host_timestamp_us, positions, confidence, body_ids, orientations=None) -> bytes
///
/// One camera frame with B bodies of J joints: ``positions`` float32[B,J,3] mm in the camera's depth
/// frame (finite), ``confidence`` uint8[B,J] (0..3), ``body_ids`` uint32[B], ``orientations``
/// float32[B,J,4] wxyz or None. Raises ``WireError`` for values the decoder would refuse.
#[pyfunction]
#[pyo3(signature = (camera_id, sequence, device_timestamp_us, host_timestamp_us, positions, confidence, body_ids, orientations=None))]
#[allow(clippy::too_many_arguments)]
fn encode_wire_frame<'py>(
    py: Python<'py>,
    camera_id: u32,
    sequence: u64,
    device_timestamp_us: i64,
    host_timestamp_us: i64,
    positions: &Bound<'py, PyAny>,
    confidence: &Bound<'py, PyAny>,
    body_ids: &Bound<'py, PyAny>,
    orientations: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyBytes>> {
    let positions = readonly::<f32>(positions, "positions", "float32")?;
    let shape = positions.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 {
        return Err(error(Kind::Shape, format!("positions: expected shape (B, J, 3), got {}", describe(&shape))));
    }
    let (b, j) = (shape[0], shape[1]);
    let confidence = readonly::<u8>(confidence, "confidence", "uint8")?;
    expect_shape("confidence", confidence.shape(), &[b, j])?;
    let body_ids = readonly::<u32>(body_ids, "body_ids", "uint32")?;
    expect_shape("body_ids", body_ids.shape(), &[b])?;
    let orientations_wxyz = match orientations {
        None => None,
        Some(o) => {
            let o = readonly::<f32>(o, "orientations", "float32")?;
            expect_shape("orientations", o.shape(), &[b, j, 4])?;
            Some(contiguous(&o).into_owned())
        }
    };
    let frame = WireFrame {
        camera_id,
        sequence,
        device_timestamp_us,
        host_timestamp_us,
        num_joints: j,
        body_ids: contiguous(&body_ids).into_owned(),
        positions_mm: contiguous(&positions).into_owned(),
        orientations_wxyz,
        confidence: contiguous(&confidence).into_owned(),
    };
    let bytes = wire::encode(&frame).map_err(|e| error(Kind::Wire, e.to_string()))?;
    Ok(PyBytes::new(py, &bytes))
}

/// decode_wire_frame(data: bytes) -> dict
///
/// Decode and validate one frame. Returns ``camera_id``, ``sequence``, ``device_timestamp_us``,
/// ``host_timestamp_us``, ``body_ids`` uint32[B], ``positions`` float32[B,J,3] mm, ``confidence``
/// uint8[B,J], ``orientations`` float32[B,J,4] or None. Malformed input raises ``WireError``.
#[pyfunction]
fn decode_wire_frame<'py>(py: Python<'py>, data: &[u8]) -> PyResult<Bound<'py, PyDict>> {
    let frame = wire::decode(data).map_err(|e| error(Kind::Wire, e.to_string()))?;
    let (b, j) = (frame.num_bodies(), frame.num_joints);
    let d = PyDict::new(py);
    d.set_item("camera_id", frame.camera_id)?;
    d.set_item("sequence", frame.sequence)?;
    d.set_item("device_timestamp_us", frame.device_timestamp_us)?;
    d.set_item("host_timestamp_us", frame.host_timestamp_us)?;
    d.set_item("num_joints", j)?;
    d.set_item("body_ids", shaped(py, frame.body_ids, &[b])?)?;
    d.set_item("positions", shaped(py, frame.positions_mm, &[b, j, 3])?)?;
    d.set_item("confidence", shaped(py, frame.confidence, &[b, j])?)?;
    match frame.orientations_wxyz {
        Some(o) => d.set_item("orientations", shaped(py, o, &[b, j, 4])?)?,
        None => d.set_item("orientations", py.None())?,
    }
    Ok(d)
}

/// Register the wire functions and constants on the `skelfuse._core` module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(encode_wire_frame, m)?)?;
    m.add_function(wrap_pyfunction!(decode_wire_frame, m)?)?;
    m.add("WIRE_VERSION", wire::VERSION)?;
    m.add("WIRE_MAX_BODIES", wire::MAX_BODIES)?;
    m.add("WIRE_MAX_JOINTS", wire::MAX_JOINTS)?;
    m.add("WIRE_MAX_FRAME_BYTES", wire::MAX_FRAME_BYTES)?;
    Ok(())
}
