//! Array functions of the pipeline's steps: `transform_points`, `normalize`, `denormalize`,
//! `estimate_bone_lengths`.

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use skelfuse_core::normalize::{denormalize_into, estimate_bone_lengths as estimate, normalize_into};
use skelfuse_core::RigidTransform;

use crate::arrays::{contiguous, expect_suffix, readonly};
use crate::errors::{error, Kind};
use crate::topology::{topology_or_default, PyTopology};

/// A rigid transform from a float64[4,4] array (RigError if it is not rigid).
pub fn rigid_from_array(m: &PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<RigidTransform> {
    if m.shape() != [4, 4] {
        return Err(error(Kind::Shape, format!("{what}: expected shape (4, 4), got {:?}", m.shape())));
    }
    rigid_from_view(m.as_array(), what)
}

/// A rigid transform from a 4x4 view (any strides); RigError naming `what` if it is not rigid.
pub fn rigid_from_view(m: numpy::ndarray::ArrayView2<'_, f64>, what: &str) -> PyResult<RigidTransform> {
    let mut flat = [0.0f64; 16];
    for (f, v) in flat.iter_mut().zip(m.iter()) {
        *f = *v;
    }
    RigidTransform::from_row_major(&flat).map_err(|e| error(Kind::Rig, format!("{what}: {e}")))
}

fn new_array<'py>(py: Python<'py>, data: Vec<f32>, shape: &[usize]) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    PyArray1::from_vec(py, data).reshape(shape.to_vec())
}

/// Map points by a rigid transform: ``world_from_camera`` float64[4,4] (mm), ``points``
/// float32[..., 3] → float32[..., 3] (computed in float64).
#[pyfunction]
pub fn transform_points<'py>(
    py: Python<'py>,
    world_from_camera: PyReadonlyArray2<'py, f64>,
    points: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let tf = rigid_from_array(&world_from_camera, "world_from_camera")?;
    let points = readonly::<f32>(points, "points", "float32")?;
    let shape = points.shape().to_vec();
    expect_suffix("points", &shape, &[3], None, "(..., 3)")?;
    let mut out = contiguous(&points).into_owned();
    py.detach(|| tf.apply_in_place(&mut out));
    new_array(py, out, &shape)
}

/// Paper Eq. 2–3: ``positions`` float32[..., J, 3] mm, ``bone_lengths`` float32[J] (entry j = length
/// of the bone parents[j] → j; the root entry is ignored) → float32[..., J, 3] with every bone's
/// direction kept, its length set, and the root at the origin.
#[pyfunction]
#[pyo3(signature = (positions, bone_lengths, topology=None))]
pub fn normalize<'py>(
    py: Python<'py>,
    positions: &Bound<'py, PyAny>,
    bone_lengths: &Bound<'py, PyAny>,
    topology: Option<PyRef<'py, PyTopology>>,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let t = topology_or_default(topology);
    let j = t.num_joints();
    let positions = readonly::<f32>(positions, "positions", "float32")?;
    let shape = positions.shape().to_vec();
    expect_suffix("positions", &shape, &[j, 3], None, &format!("(..., {j}, 3) for topology {}", t.name()))?;
    let lengths = bone_lengths_arg(bone_lengths, j, &t)?;
    let input = contiguous(&positions);
    let mut out = vec![0.0f32; input.len()];
    py.detach(|| {
        for (src, dst) in input.chunks_exact(j * 3).zip(out.chunks_exact_mut(j * 3)) {
            normalize_into(&t, src, &lengths, dst);
        }
    });
    new_array(py, out, &shape)
}

/// The inverse of :func:`normalize`: a skeleton with the bone directions of ``normalized``
/// float32[..., J, 3], the lengths ``bone_lengths`` float32[J] (mm) and its root at ``root``
/// float32[..., 3] (world mm) → float32[..., J, 3].
#[pyfunction]
#[pyo3(signature = (normalized, bone_lengths, root, topology=None))]
pub fn denormalize<'py>(
    py: Python<'py>,
    normalized: &Bound<'py, PyAny>,
    bone_lengths: &Bound<'py, PyAny>,
    root: &Bound<'py, PyAny>,
    topology: Option<PyRef<'py, PyTopology>>,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let t = topology_or_default(topology);
    let j = t.num_joints();
    let normalized = readonly::<f32>(normalized, "normalized", "float32")?;
    let shape = normalized.shape().to_vec();
    expect_suffix("normalized", &shape, &[j, 3], None, &format!("(..., {j}, 3) for topology {}", t.name()))?;
    let lengths = bone_lengths_arg(bone_lengths, j, &t)?;
    let root = readonly::<f32>(root, "root", "float32")?;
    let lead = &shape[..shape.len() - 2];
    let mut want = lead.to_vec();
    want.push(3);
    if root.shape() != want.as_slice() {
        return Err(error(Kind::Shape, format!("root: expected shape {want:?} (one root per skeleton), got {:?}", root.shape())));
    }
    let input = contiguous(&normalized);
    let roots = contiguous(&root);
    let mut out = vec![0.0f32; input.len()];
    py.detach(|| {
        for ((src, dst), r) in input.chunks_exact(j * 3).zip(out.chunks_exact_mut(j * 3)).zip(roots.chunks_exact(3)) {
            denormalize_into(&t, src, &lengths, [r[0], r[1], r[2]], dst);
        }
    });
    new_array(py, out, &shape)
}

/// A person's bone lengths from many frames: ``positions`` float32[..., J, 3] mm, ``confidence``
/// uint8[..., J] → float32[J], the median length of each bone over the frames where both of its
/// joints are MEDIUM or better. Bones never observed get the topology's reference length; the root
/// entry is 0.
#[pyfunction]
#[pyo3(signature = (positions, confidence, topology=None))]
pub fn estimate_bone_lengths<'py>(
    py: Python<'py>,
    positions: &Bound<'py, PyAny>,
    confidence: &Bound<'py, PyAny>,
    topology: Option<PyRef<'py, PyTopology>>,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let t = topology_or_default(topology);
    let j = t.num_joints();
    let positions = readonly::<f32>(positions, "positions", "float32")?;
    let confidence = readonly::<u8>(confidence, "confidence", "uint8")?;
    let shape = positions.shape().to_vec();
    expect_suffix("positions", &shape, &[j, 3], None, &format!("(..., {j}, 3)"))?;
    if confidence.shape() != &shape[..shape.len() - 1] {
        return Err(error(
            Kind::Shape,
            format!("confidence: expected shape {:?} (positions without the xyz axis), got {:?}", &shape[..shape.len() - 1], confidence.shape()),
        ));
    }
    let (p, c) = (contiguous(&positions), contiguous(&confidence));
    let est = py.detach(|| estimate(&t, &p, &c));
    let reference = t.reference_bone_lengths_mm();
    let out: Vec<f32> = est.iter().enumerate().map(|(i, e)| e.unwrap_or(reference[i])).collect();
    Ok(PyArray1::from_vec(py, out))
}

/// float32[J] bone lengths, finite and ≥ 0 on every bone.
pub fn bone_lengths_arg(obj: &Bound<'_, PyAny>, j: usize, t: &skelfuse_core::Topology) -> PyResult<Vec<f32>> {
    let a = readonly::<f32>(obj, "bone_lengths", "float32")?;
    if a.shape() != [j] {
        return Err(error(Kind::Shape, format!("bone_lengths: expected shape ({j},) for topology {}, got {:?}", t.name(), a.shape())));
    }
    let v = contiguous(&a).into_owned();
    for &(_, c) in t.bones() {
        if !(v[c].is_finite() && v[c] >= 0.0) {
            return Err(error(Kind::Value, format!("bone_lengths[{c}] ({}): expected a finite length >= 0 mm, got {}", t.names()[c], v[c])));
        }
    }
    Ok(v)
}

