//! Python glue for `skelfuse_core::association`: distances between bodies and skeletons, body
//! sizes, grouping across cameras, and the gated assignment. No algorithm here: convert, validate,
//! map errors.
//!
//! Positions and costs are accepted as float32 or float64 and copied once into float64 (the
//! computation's precision). The work is microseconds for a tick's few bodies, so the GIL is kept:
//! releasing it would cost more than the work and let another thread in mid-tick.

use numpy::{PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use skelfuse_core::association::{self, AssociationError, Bodies, Pair};

use crate::arrays::{contiguous, describe, readonly};
use crate::errors::{error, Kind};

/// Wrong lengths are shape errors; indices and values that are not allowed are value errors.
fn association_error(err: &AssociationError) -> PyErr {
    let kind = match err {
        AssociationError::Length { .. } | AssociationError::NoJoints => Kind::Shape,
        AssociationError::JointIndex { .. } | AssociationError::NotAPermutation { .. } | AssociationError::NotFinite { .. } => Kind::Value,
    };
    error(kind, err.to_string())
}

/// A float32 or float64 array as float64 values (copied) and its shape.
fn f64_values(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Vec<f64>, Vec<usize>)> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f32>>() {
        let a = a.readonly();
        return Ok((contiguous(&a).iter().map(|&x| f64::from(x)).collect(), a.shape().to_vec()));
    }
    let a = readonly::<f64>(obj, what, "float64")?;
    Ok((contiguous(&a).into_owned(), a.shape().to_vec()))
}

/// Non-negative int64 indices (joint indices of a mirror or bones), with the array's shape.
fn indices(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Vec<usize>, Vec<usize>)> {
    let a = readonly::<i64>(obj, what, "int64")?;
    let values = contiguous(&a)
        .iter()
        .enumerate()
        .map(|(i, &v)| usize::try_from(v).map_err(|_| error(Kind::Value, format!("{what}: entry {i} is {v}, expected an index >= 0"))))
        .collect::<PyResult<Vec<usize>>>()?;
    Ok((values, a.shape().to_vec()))
}

/// The bodies of a tick: `joints_in_world` (N, J, 3) and `confidence` (N, J), checked together.
struct BodiesArg {
    joints_in_world: Vec<f64>,
    confidence: Vec<u8>,
    num_joints: usize,
}

impl BodiesArg {
    fn new(joints_in_world: &Bound<'_, PyAny>, confidence: &Bound<'_, PyAny>) -> PyResult<Self> {
        let (joints, shape) = f64_values(joints_in_world, "joints_in_world")?;
        if shape.len() != 3 || shape[2] != 3 {
            return Err(error(Kind::Shape, format!("joints_in_world: expected shape (N, J, 3), got {}", describe(&shape))));
        }
        let levels = readonly::<u8>(confidence, "confidence", "uint8")?;
        if levels.shape() != &shape[..2] {
            return Err(error(
                Kind::Shape,
                format!("confidence: expected shape {} (joints_in_world without the xyz axis), got {}", describe(&shape[..2]), describe(levels.shape())),
            ));
        }
        Ok(Self { joints_in_world: joints, confidence: contiguous(&levels).into_owned(), num_joints: shape[1] })
    }

    fn bodies(&self) -> PyResult<Bodies<'_>> {
        Bodies::new(&self.joints_in_world, &self.confidence, self.num_joints).map_err(|e| association_error(&e))
    }
}

fn mirror_arg(mirror: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<usize>>> {
    mirror.map(|m| indices(m, "mirror").map(|(v, _)| v)).transpose()
}

/// A 2-D cost matrix as float64 values with its (rows, cols).
fn cost_arg(cost: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, usize, usize)> {
    let (values, shape) = f64_values(cost, "cost")?;
    match shape[..] {
        [rows, cols] => Ok((values, rows, cols)),
        _ => Err(error(Kind::Shape, format!("cost: expected a 2-D matrix, got shape {}", describe(&shape)))),
    }
}

/// `(rows int64[P], cols int64[P])` of a matching.
type PairsArrays<'py> = (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<i64>>);

fn pairs_arrays<'py>(py: Python<'py>, pairs: &[Pair]) -> PairsArrays<'py> {
    let rows: Vec<i64> = pairs.iter().map(|&(r, _)| r as i64).collect();
    let cols: Vec<i64> = pairs.iter().map(|&(_, c)| c as i64).collect();
    (PyArray1::from_vec(py, rows), PyArray1::from_vec(py, cols))
}

/// ``joints_in_world`` float32/64[N, J, 3] mm, ``confidence`` uint8[N, J], ``skeletons_in_world``
/// float32/64[P, J, 3] mm (finite), ``mirror`` int64[J] or None → float64[N, P]: the mean distance
/// (mm) of each body's observed joints (≥ LOW; all when none is) to each skeleton; with ``mirror``
/// the smaller of the body's and its left/right mirror image's.
#[pyfunction]
#[pyo3(signature = (joints_in_world, confidence, skeletons_in_world, mirror=None))]
pub fn distance_matrix_mm<'py>(
    py: Python<'py>,
    joints_in_world: &Bound<'py, PyAny>,
    confidence: &Bound<'py, PyAny>,
    skeletons_in_world: &Bound<'py, PyAny>,
    mirror: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let bodies = BodiesArg::new(joints_in_world, confidence)?;
    let (skeletons, shape) = f64_values(skeletons_in_world, "skeletons_in_world")?;
    if shape.len() != 3 || shape[1..] != [bodies.num_joints, 3] {
        return Err(error(Kind::Shape, format!("skeletons_in_world: expected shape (P, {}, 3) like the bodies, got {}", bodies.num_joints, describe(&shape))));
    }
    let mirror = mirror_arg(mirror)?;
    let view = bodies.bodies()?;
    let out = association::distance_matrix_mm(&view, &skeletons, mirror.as_deref()).map_err(|e| association_error(&e))?;
    PyArray1::from_vec(py, out).reshape([view.len(), shape[0]])
}

/// ``joints_in_world`` float32/64[N, J, 3] mm, ``confidence`` uint8[N, J], ``bones`` int64[B, 2]
/// (parent, child), ``reference_mm`` float64[J] (entry j: the bone ending at j) → float64[N]: the
/// median ratio of each body's measured (both ends ≥ MEDIUM) long (reference ≥ 80 mm) bones to the
/// reference; NaN with fewer than 4.
#[pyfunction]
pub fn body_sizes<'py>(
    py: Python<'py>,
    joints_in_world: &Bound<'py, PyAny>,
    confidence: &Bound<'py, PyAny>,
    bones: &Bound<'py, PyAny>,
    reference_mm: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let bodies = BodiesArg::new(joints_in_world, confidence)?;
    let (ends, shape) = indices(bones, "bones")?;
    if shape.len() != 2 || shape[1] != 2 {
        return Err(error(Kind::Shape, format!("bones: expected shape (B, 2), got {}", describe(&shape))));
    }
    let pairs: Vec<Pair> = ends.chunks_exact(2).map(|b| (b[0], b[1])).collect();
    let reference = readonly::<f64>(reference_mm, "reference_mm", "float64")?;
    let out = association::body_sizes(&bodies.bodies()?, &pairs, &contiguous(&reference)).map_err(|e| association_error(&e))?;
    Ok(PyArray1::from_vec(py, out))
}

/// ``joints_in_world`` float32/64[N, J, 3] mm, ``confidence`` uint8[N, J], ``camera`` int64[N],
/// ``mirror`` int64[J] or None, ``gate_mm`` → int64[N]: the group (new person) of each body;
/// cameras in increasing order, each camera's bodies optimally assigned to the groups so far
/// (distance to each group's first body ≤ ``gate_mm``), the rest starting new groups, numbered in
/// the order they were started.
#[pyfunction]
#[pyo3(signature = (joints_in_world, confidence, camera, mirror, gate_mm))]
pub fn group_bodies<'py>(
    py: Python<'py>,
    joints_in_world: &Bound<'py, PyAny>,
    confidence: &Bound<'py, PyAny>,
    camera: &Bound<'py, PyAny>,
    mirror: Option<&Bound<'py, PyAny>>,
    gate_mm: f64,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let bodies = BodiesArg::new(joints_in_world, confidence)?;
    let camera = readonly::<i64>(camera, "camera", "int64")?;
    let mirror = mirror_arg(mirror)?;
    let groups = association::group_bodies(&bodies.bodies()?, &contiguous(&camera), mirror.as_deref(), gate_mm).map_err(|e| association_error(&e))?;
    Ok(PyArray1::from_vec(py, groups.into_iter().map(|g| g as i64).collect()))
}

/// ``cost`` float[N, M] (finite) → ``(rows int64[P], cols int64[P])``: a minimum-cost matching of
/// min(N, M) pairs, sorted by row (as ``scipy.optimize.linear_sum_assignment``).
#[pyfunction]
pub fn linear_sum_assignment<'py>(py: Python<'py>, cost: &Bound<'py, PyAny>) -> PyResult<PairsArrays<'py>> {
    let (values, rows, cols) = cost_arg(cost)?;
    let pairs = association::linear_sum_assignment(&values, rows, cols).map_err(|e| association_error(&e))?;
    Ok(pairs_arrays(py, &pairs))
}

/// ``cost`` float[N, M], ``gate`` → ``(rows int64[P], cols int64[P])``: the cheapest of the
/// matchings with the most pairs of cost ≤ ``gate`` (non-finite entries are never paired).
#[pyfunction]
pub fn gated_assignment<'py>(py: Python<'py>, cost: &Bound<'py, PyAny>, gate: f64) -> PyResult<PairsArrays<'py>> {
    let (values, rows, cols) = cost_arg(cost)?;
    let pairs = association::gated_assignment(&values, rows, cols, gate).map_err(|e| association_error(&e))?;
    Ok(pairs_arrays(py, &pairs))
}

/// ``cost`` float[N, M], ``group`` int64[N], ``gate`` → int64[N]: one :func:`gated_assignment` per
/// group of rows (e.g. the bodies of one camera); the column of each row, −1 where unmatched.
#[pyfunction]
pub fn gated_assignment_per_group<'py>(py: Python<'py>, cost: &Bound<'py, PyAny>, group: &Bound<'py, PyAny>, gate: f64) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let (values, rows, cols) = cost_arg(cost)?;
    let group = readonly::<i64>(group, "group", "int64")?;
    let col_of_row = association::gated_assignment_per_group(&values, rows, cols, &contiguous(&group), gate).map_err(|e| association_error(&e))?;
    Ok(PyArray1::from_vec(py, col_of_row.into_iter().map(|c| c.map_or(-1, |c| c as i64)).collect()))
}

/// Register the association functions on the `skelfuse._core` module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(distance_matrix_mm, m)?)?;
    m.add_function(wrap_pyfunction!(body_sizes, m)?)?;
    m.add_function(wrap_pyfunction!(group_bodies, m)?)?;
    m.add_function(wrap_pyfunction!(linear_sum_assignment, m)?)?;
    m.add_function(wrap_pyfunction!(gated_assignment, m)?)?;
    m.add_function(wrap_pyfunction!(gated_assignment_per_group, m)?)?;
    Ok(())
}
