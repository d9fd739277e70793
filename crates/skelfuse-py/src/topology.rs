//! `skelfuse.Topology`: a skeleton tree (names, parents, bones, reference bone lengths).

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use skelfuse_core::Topology;

use crate::errors::ResultExt;

/// A skeleton topology: joint names, the parent of each joint (root −1), bones in root-first order
/// and the reference bone lengths (mm) of the normalised space.
///
/// ``Topology(name, names, parents, reference_bone_lengths_mm=None)`` validates a user-given tree
/// (one root, no cycles); without reference lengths every bone is 100 mm.
#[pyclass(name = "Topology", module = "skelfuse._core", frozen, skip_from_py_object)]
#[derive(Clone)]
pub struct PyTopology {
    /// The core topology.
    pub inner: Topology,
}

/// Default reference bone length (mm) of a user-given topology without lengths.
const DEFAULT_BONE_MM: f32 = 100.0;

#[pymethods]
impl PyTopology {
    #[new]
    #[pyo3(signature = (name, names, parents, reference_bone_lengths_mm=None))]
    fn new(name: &str, names: Vec<String>, parents: Vec<i32>, reference_bone_lengths_mm: Option<Vec<f32>>) -> PyResult<Self> {
        let lengths = reference_bone_lengths_mm.unwrap_or_else(|| vec![DEFAULT_BONE_MM; names.len()]);
        Ok(Self { inner: Topology::new(name, names, parents, lengths).py()? })
    }

    /// Name, e.g. ``"k4abt_32"``.
    #[getter]
    fn name(&self) -> String {
        self.inner.name().to_string()
    }

    /// Joint names, index order.
    #[getter]
    fn names(&self) -> Vec<String> {
        self.inner.names().to_vec()
    }

    /// int32[J]: parent of each joint, −1 for the root.
    #[getter]
    fn parents<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i32>> {
        PyArray1::from_slice(py, self.inner.parents())
    }

    /// Index of the root joint.
    #[getter]
    fn root(&self) -> usize {
        self.inner.root()
    }

    /// int32[J−1, 2]: bones as (parent, child), root first.
    #[getter]
    fn bones<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i32>>> {
        let flat: Vec<i32> = self.inner.bones().iter().flat_map(|&(p, c)| [p as i32, c as i32]).collect();
        PyArray1::from_vec(py, flat).reshape([self.inner.bones().len(), 2])
    }

    /// int64[J]: each joint's left/right twin (itself on the midline), by name in any case
    /// (``HAND_LEFT`` ↔ ``HAND_RIGHT``, ``ShoulderLeft`` ↔ ``ShoulderRight``).
    #[getter]
    fn twins<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let twins: Vec<i64> = self.inner.twins().iter().map(|&t| t as i64).collect();
        PyArray1::from_vec(py, twins)
    }

    /// float32[J]: reference length (mm) of the bone ending at each joint (root 0).
    #[getter]
    fn reference_bone_lengths_mm<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, self.inner.reference_bone_lengths_mm())
    }

    /// Number of joints J.
    #[getter]
    fn num_joints(&self) -> usize {
        self.inner.num_joints()
    }

    /// Index of joint ``name``; ``KeyError`` if there is none.
    fn index(&self, name: &str) -> PyResult<usize> {
        self.inner
            .index_of(name)
            .ok_or_else(|| pyo3::exceptions::PyKeyError::new_err(format!("topology {} has no joint {name:?}", self.inner.name())))
    }

    fn __len__(&self) -> usize {
        self.inner.num_joints()
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }

    fn __hash__(&self) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        self.inner.name().hash(&mut h);
        self.inner.parents().hash(&mut h);
        h.finish()
    }

    fn __repr__(&self) -> String {
        format!("Topology({:?}, {} joints, root {})", self.inner.name(), self.inner.num_joints(), self.inner.names()[self.inner.root()])
    }
}

/// The topology argument of a function: the given one, or K4ABT 32.
pub fn topology_or_default(topology: Option<PyRef<'_, PyTopology>>) -> Topology {
    topology.map_or_else(Topology::k4abt_32, |t| t.inner.clone())
}
