//! Python glue for `skelfuse_core::rotations` and `skelfuse_core::quaternion`: the per-person
//! rotation solver as a class, matrices → hemisphere-continuous quaternions as functions. No
//! algorithm here: convert, validate, release the GIL, map errors.

use nalgebra::{Matrix3, Vector3};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use skelfuse_core::quaternion;
use skelfuse_core::rotations::{Orientations, RotationModel, RotationSolver, Segment, TwistReference, TwistVector};

use crate::arrays::{contiguous, describe, expect_suffix, readonly};
use crate::errors::{error, Kind, ResultExt};

/// Below this many matrices a quaternion conversion keeps the GIL (the work is shorter than a
/// thread switch).
const DETACH_FROM_MATRICES: usize = 256;

/// One segment as Python gives it: `None` or `(from, to, rest direction (unit, world))`.
type SegmentSpec = Option<(usize, usize, [f64; 3])>;
/// One twist reference: `(joint, "diff" | "cross", joint indices (2 or 4), rest direction (unit, world))`.
type ReferenceSpec = (usize, String, Vec<usize>, [f64; 3]);

fn reference(spec: ReferenceSpec) -> PyResult<TwistReference> {
    let (joint, kind, idx, rest) = spec;
    let vector = match (kind.as_str(), idx.as_slice()) {
        ("diff", &[head, tail]) => TwistVector::Difference { head, tail },
        ("cross", &[a, b, c, d]) => TwistVector::BendNormal([a, b, c, d]),
        _ => {
            return Err(error(
                Kind::Value,
                format!("RotationSolver: a reference of joint {joint} must be ('diff', 2 joints) or ('cross', 4 joints), got ({kind:?}, {} joints)", idx.len()),
            ))
        }
    };
    Ok(TwistReference { joint, vector, rest_in_world: Vector3::from(rest) })
}

/// Read `obj` as float64 of shape `expected` (no leading axes) into row-major values.
fn float64_exactly(obj: &Bound<'_, PyAny>, what: &str, expected: &[usize]) -> PyResult<Vec<f64>> {
    let a: PyReadonlyArrayDyn<'_, f64> = readonly(obj, what, "float64")?;
    expect_suffix(what, a.shape(), expected, Some(0), &describe(expected))?;
    Ok(contiguous(&a).into_owned())
}

/// Rest-relative joint rotations of one person, frame by frame (state between frames); see
/// ``skelfuse.export.rotations.RotationSolver``, which builds the body model.
#[pyclass(name = "RotationSolver", module = "skelfuse._core")]
pub struct PyRotationSolver {
    inner: RotationSolver,
}

impl PyRotationSolver {
    /// Orientations and mask of `frames` frames (0: one frame without a frame axis), both or neither.
    fn orientation_inputs(
        &self,
        orientations: Option<&Bound<'_, PyAny>>,
        has_orientation: Option<&Bound<'_, PyAny>>,
        frames: Option<usize>,
    ) -> PyResult<Option<(Vec<f64>, Vec<bool>)>> {
        let j = self.inner.num_joints();
        let (o, m) = match (orientations, has_orientation) {
            (None, None) => return Ok(None),
            (Some(o), Some(m)) => (o, m),
            _ => return Err(error(Kind::Value, "RotationSolver: give orientations and has_orientation together (or neither)")),
        };
        let lead = frames.map_or(0, |_| 1);
        let prefix = frames.map_or(String::new(), |t| format!("T={t}, "));
        let o: PyReadonlyArrayDyn<'_, f64> = readonly(o, "orientations", "float64")?;
        expect_suffix("orientations", o.shape(), &[j, 3, 3], Some(lead), &format!("({prefix}{j}, 3, 3)"))?;
        let m: PyReadonlyArrayDyn<'_, bool> = readonly(m, "has_orientation", "bool")?;
        expect_suffix("has_orientation", m.shape(), &[j], Some(lead), &format!("({prefix}{j})"))?;
        if let Some(t) = frames {
            if o.shape()[0] != t || m.shape()[0] != t {
                return Err(error(
                    Kind::Shape,
                    format!("orientations {} and has_orientation {} must have T={t} frames like the positions", describe(o.shape()), describe(m.shape())),
                ));
            }
        }
        Ok(Some((contiguous(&o).into_owned(), contiguous(&m).into_owned())))
    }
}

#[pymethods]
impl PyRotationSolver {
    /// A solver for the body model: ``parents`` (root -1), ``segments`` (per joint None or
    /// (from, to, rest direction)), ``references`` ((joint, "diff"|"cross", joints, rest direction)),
    /// the world's ``up`` and the rest pose's ``back`` (unit 3-vectors), ``k4abt_rest`` float64[J,3,3]
    /// each joint's K4ABT axes in the rest pose (or None: orientations are then ignored). All
    /// directions in world axes.
    #[new]
    #[pyo3(signature = (parents, segments, references, up, back, k4abt_rest=None))]
    fn new(
        parents: Vec<i64>,
        segments: Vec<SegmentSpec>,
        references: Vec<ReferenceSpec>,
        up: [f64; 3],
        back: [f64; 3],
        k4abt_rest: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let j = parents.len();
        let parents = parents
            .iter()
            .map(|&p| if p < 0 { Ok(None) } else { usize::try_from(p).map(Some) })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| error(Kind::Value, format!("RotationSolver: parents: {e}")))?;
        let segments = segments
            .into_iter()
            .map(|s| s.map(|(from, to, rest)| Segment { from, to, rest_direction_in_world: Vector3::from(rest) }))
            .collect();
        let references = references.into_iter().map(reference).collect::<PyResult<Vec<_>>>()?;
        let k4abt_rest_in_world = match k4abt_rest {
            None => None,
            Some(obj) => Some(float64_exactly(obj, "k4abt_rest", &[j, 3, 3])?.chunks_exact(9).map(Matrix3::from_row_slice).collect()),
        };
        let model = RotationModel {
            parents,
            segments,
            references,
            k4abt_rest_in_world,
            up_in_world: Vector3::from(up),
            back_in_world: Vector3::from(back),
        };
        Ok(Self { inner: RotationSolver::new(model).py()? })
    }

    /// One frame: ``positions`` float64[J,3] world mm (finite), optionally ``orientations``
    /// float64[J,3,3] (fused K4ABT frames, world) with ``has_orientation`` bool[J] →
    /// float64[J,3,3] rest-relative rotations. Keeps the GIL (a frame takes microseconds).
    #[pyo3(signature = (positions, orientations=None, has_orientation=None))]
    fn solve_frame<'py>(
        &mut self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
        orientations: Option<&Bound<'py, PyAny>>,
        has_orientation: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let j = self.inner.num_joints();
        let p: PyReadonlyArrayDyn<'_, f64> = readonly(positions, "positions", "float64")?;
        expect_suffix("positions", p.shape(), &[j, 3], Some(0), &format!("({j}, 3)"))?;
        let given = self.orientation_inputs(orientations, has_orientation, None)?;
        let given = given.as_ref().map(|(o, m)| Orientations { rotations_in_world: o, present: m });
        let mut out = vec![0.0f64; 9 * j];
        self.inner.solve_frame(&contiguous(&p), given, &mut out).py()?;
        PyArray1::from_vec(py, out).reshape(vec![j, 3, 3])
    }

    /// T frames in order (the state carries over): ``positions`` float64[T,J,3], optionally
    /// ``orientations`` float64[T,J,3,3] with ``has_orientation`` bool[T,J] → float64[T,J,3,3].
    /// Every frame is checked before any is solved. Releases the GIL.
    #[pyo3(signature = (positions, orientations=None, has_orientation=None))]
    fn solve_sequence<'py>(
        &mut self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
        orientations: Option<&Bound<'py, PyAny>>,
        has_orientation: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let j = self.inner.num_joints();
        let p: PyReadonlyArrayDyn<'_, f64> = readonly(positions, "positions", "float64")?;
        expect_suffix("positions", p.shape(), &[j, 3], Some(1), &format!("(T, {j}, 3)"))?;
        let t = p.shape()[0];
        let given = self.orientation_inputs(orientations, has_orientation, Some(t))?;
        let pp = contiguous(&p);
        let mut out = vec![0.0f64; t * 9 * j];
        let inner = &mut self.inner;
        py.detach(|| {
            let given = given.as_ref().map(|(o, m)| Orientations { rotations_in_world: o, present: m });
            inner.solve_sequence(&pp, given, &mut out)
        })
        .py()?;
        PyArray1::from_vec(py, out).reshape(vec![t, j, 3, 3])
    }

    /// Forget the previous frame (its rotations and twists): the next frame starts afresh.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// Number of joints J.
    #[getter]
    fn num_joints(&self) -> usize {
        self.inner.num_joints()
    }
}

/// Unit quaternions (w, x, y, z) float64[..., 4] of rotation matrices float64[..., 3, 3]: ``w ≥ 0``,
/// or, with ``previous`` float64[..., 4], each in the hemisphere of its previous quaternion.
#[pyfunction]
#[pyo3(signature = (matrices, previous=None))]
fn quaternions_from_matrices<'py>(
    py: Python<'py>,
    matrices: &Bound<'py, PyAny>,
    previous: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let m: PyReadonlyArrayDyn<'_, f64> = readonly(matrices, "matrices", "float64")?;
    expect_suffix("matrices", m.shape(), &[3, 3], None, "(..., 3, 3)")?;
    let lead = &m.shape()[..m.ndim() - 2];
    let mut shape = lead.to_vec();
    shape.push(4);
    let previous = match previous {
        None => None,
        Some(obj) => {
            let p: PyReadonlyArrayDyn<'_, f64> = readonly(obj, "previous", "float64")?;
            if p.shape() != shape.as_slice() {
                return Err(error(Kind::Shape, format!("previous: expected shape {} like the matrices, got {}", describe(&shape), describe(p.shape()))));
            }
            Some(contiguous(&p).into_owned())
        }
    };
    let mm = contiguous(&m);
    let n = mm.len() / 9;
    let mut out = vec![0.0f64; 4 * n];
    let work = |out: &mut [f64]| quaternion::from_matrices(&mm, previous.as_deref(), out);
    if n >= DETACH_FROM_MATRICES {
        py.detach(|| work(&mut out));
    } else {
        work(&mut out);
    }
    PyArray1::from_vec(py, out).reshape(shape)
}

/// Quaternions float64[T, ..., 4] with each frame's flipped into the hemisphere of the previous
/// frame's (the first frame as given): no sign flip between frames.
#[pyfunction]
fn continuous_quaternions<'py>(py: Python<'py>, quaternions: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let q: PyReadonlyArrayDyn<'_, f64> = readonly(quaternions, "quaternions", "float64")?;
    if q.ndim() < 2 || q.shape()[q.ndim() - 1] != 4 {
        return Err(error(Kind::Shape, format!("quaternions: expected shape (T, ..., 4), got {}", describe(q.shape()))));
    }
    let shape = q.shape().to_vec();
    let per_frame = shape[1..shape.len() - 1].iter().product::<usize>();
    let mut out = contiguous(&q).into_owned();
    quaternion::make_continuous(&mut out, per_frame);
    PyArray1::from_vec(py, out).reshape(shape)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRotationSolver>()?;
    m.add_function(wrap_pyfunction!(quaternions_from_matrices, m)?)?;
    m.add_function(wrap_pyfunction!(continuous_quaternions, m)?)?;
    Ok(())
}
