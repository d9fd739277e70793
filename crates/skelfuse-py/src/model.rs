//! `skelfuse.FusionModel`: the BP network and its safetensors file.

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use skelfuse_core::mlp::Dense;
use skelfuse_core::body_frame::{self, BodyFrameJoints};
use skelfuse_core::model::{ForwardScratch, ModelParts};
use skelfuse_core::fusion::RobustConfig;
use skelfuse_core::offset::{self, OutputOffset};
use skelfuse_core::{features, FusionModel};

use crate::arrays::{contiguous, readonly};
use crate::errors::{error, Kind, ResultExt};
use crate::topology::{topology_or_default, PyTopology};

/// A trained fusion network (paper Eq. 4–6: sigmoid hidden layers, linear output) with the metadata
/// that ties it to a rig and topology.
///
/// Load with ``FusionModel.load(path)``; the trainer builds one with ``FusionModel.from_arrays``.
#[pyclass(name = "FusionModel", module = "skelfuse._core", frozen, skip_from_py_object)]
#[derive(Clone)]
pub struct PyFusionModel {
    /// The core model.
    pub inner: FusionModel,
    /// `forward`'s layer buffers, kept between calls (fresh ones for a 1024-frame batch are 3 MB of
    /// page faults and zeroing per call).
    scratch: Scratch,
}

/// Layer buffers behind a lock (the model is shared between threads); a copy of the model starts
/// with its own.
#[derive(Default)]
struct Scratch(std::sync::Mutex<ForwardScratch>);

impl Clone for Scratch {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl PyFusionModel {
    fn wrap(inner: FusionModel) -> Self {
        Self { inner, scratch: Scratch::default() }
    }
}

/// `trained_rigs[i]`: float64[K, 4, 4] world_from_camera matrices → row-major 4×4s.
fn rig_matrices(obj: &Bound<'_, PyAny>, i: usize) -> PyResult<Vec<[f64; 16]>> {
    let a: numpy::PyReadonlyArray3<'_, f64> =
        obj.extract().map_err(|_| error(Kind::Shape, format!("trained_rigs[{i}]: expected a float64 array of shape (K, 4, 4)")))?;
    if a.shape()[1..] != [4, 4] {
        return Err(error(Kind::Shape, format!("trained_rigs[{i}]: expected shape (K, 4, 4), got {:?}", a.shape())));
    }
    let a = a.as_array();
    Ok((0..a.shape()[0]).map(|k| std::array::from_fn(|e| a[[k, e / 4, e % 4]])).collect())
}

fn f32_vec(obj: &Bound<'_, PyAny>, what: &str, len: Option<usize>) -> PyResult<Vec<f32>> {
    let a: PyReadonlyArrayDyn<'_, f32> = readonly(obj, what, "float32")?;
    if a.ndim() != 1 || len.is_some_and(|l| a.shape()[0] != l) {
        let want = len.map_or("a 1-D array".to_string(), |l| format!("shape ({l},)"));
        return Err(error(Kind::Shape, format!("{what}: expected {want}, got shape {:?}", a.shape())));
    }
    Ok(contiguous(&a).into_owned())
}

/// The offset named ``name`` (one of ``offset::NAMES``) with its settings: level weights for every
/// residual offset; for the robust ones (``"views_robust_v1"``, ``"world_robust_v1"``) an inlier
/// distance (mm) and iterations, by default the ``robust`` fuser's (50 mm, 4).
pub(crate) fn output_offset_of(name: &str, level_weights: Option<Vec<f32>>, inlier_distance_mm: Option<f32>, iterations: Option<usize>) -> PyResult<OutputOffset> {
    let robust = match name {
        offset::VIEWS_ROBUST | offset::WORLD_ROBUST => {
            let defaults = RobustConfig::default();
            Some((inlier_distance_mm.unwrap_or(defaults.inlier_distance_mm), iterations.unwrap_or(defaults.iterations)))
        }
        _ if inlier_distance_mm.is_some() || iterations.is_some() => {
            return Err(error(
                Kind::Value,
                format!("offset_inlier_distance_mm, offset_iterations: only {:?} and {:?} offsets take them, got {name:?}", offset::VIEWS_ROBUST, offset::WORLD_ROBUST),
            ))
        }
        _ => None,
    };
    OutputOffset::from_settings(name, level_weights.as_deref(), robust).map_err(|e| error(Kind::Value, format!("output_offset {name:?}: expected {e}")))
}

/// float32[B, 3, 3]: the body frame's ``body_from_world`` of each row of features float32[B, n]
/// (the ``views_normalized_xyzc_v1`` layout of ``topology``'s joints, default ``k4abt_32``): the
/// rotation a geometry-free model (``input_frame="body_v1"``) turns that frame's views by before its
/// network, and its output back by after. Rows: the body's left, back and up axes in the world; the
/// identity where no body frame is defined (``skelfuse_core::body_frame``). A trainer turns its
/// targets by it.
#[pyfunction]
#[pyo3(signature = (features, topology=None))]
pub fn body_from_world<'py>(py: Python<'py>, features: &Bound<'py, PyAny>, topology: Option<PyRef<'_, PyTopology>>) -> PyResult<Bound<'py, numpy::PyArray3<f32>>> {
    let t = topology_or_default(topology);
    let frame = BodyFrameJoints::of(&t).map_err(|e| error(Kind::Value, e))?;
    let x: PyReadonlyArrayDyn<'_, f32> = readonly(features, "features", "float32")?;
    let per_view = features::input_width(1, t.num_joints());
    if x.ndim() != 2 || x.shape()[1] == 0 || !x.shape()[1].is_multiple_of(per_view) {
        return Err(error(Kind::Shape, format!("features: expected shape (B, K*{per_view}) for {} joints of {}, got {:?}", t.num_joints(), t.name(), x.shape())));
    }
    let (b, n) = (x.shape()[0], x.shape()[1]);
    let input = contiguous(&x);
    let joints = t.num_joints();
    let rotations: Vec<f32> = py.detach(|| input.chunks_exact(n).flat_map(|row| frame.body_from_world(row, joints)).collect());
    PyArray1::from_vec(py, rotations).reshape([b, 3, 3])
}

/// What a residual model adds its output to, for each row of features: float32[B, n] (the
/// ``views_normalized_xyzc_v1`` layout of K cameras × ``joints``) → float32[B, joints*3] (mm,
/// normalised space; 0 for a joint no view reports). ``output_offset``: ``"views_level_mean_v1"``
/// (the confidence-level mean of the views) or ``"views_robust_v1"`` (the ``robust`` fuser on them,
/// with ``inlier_distance_mm``, default 50, and ``iterations``, default 4). The world offsets are
/// ``world_offset``'s.
#[pyfunction]
#[pyo3(signature = (features, joints, output_offset, level_weights, inlier_distance_mm=None, iterations=None))]
pub fn views_offset<'py>(
    py: Python<'py>,
    features: &Bound<'py, PyAny>,
    joints: usize,
    output_offset: &str,
    level_weights: Vec<f32>,
    inlier_distance_mm: Option<f32>,
    iterations: Option<usize>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let offset = output_offset_of(output_offset, Some(level_weights), inlier_distance_mm, iterations)?;
    if offset == OutputOffset::None {
        return Err(error(Kind::Value, "output_offset: expected a residual offset, got 'none'".to_string()));
    }
    if offset.world_fuser().is_some() {
        return Err(error(
            Kind::Value,
            format!("output_offset: {output_offset:?} is fused from the world views, which features do not carry; use world_offset(rig, positions, confidence, ...)"),
        ));
    }
    let x: PyReadonlyArrayDyn<'_, f32> = readonly(features, "features", "float32")?;
    let per_camera = joints * features::VALUES_PER_JOINT;
    if x.ndim() != 2 || joints == 0 || x.shape()[1] == 0 || x.shape()[1] % per_camera != 0 {
        return Err(error(Kind::Shape, format!("features: expected shape (B, K*{joints}*4), got {:?}", x.shape())));
    }
    let b = x.shape()[0];
    let input = contiguous(&x);
    let mut out = vec![0.0f32; b * joints * 3];
    py.detach(|| offset.add_to(&input, b, joints, &mut out));
    PyArray1::from_vec(py, out).reshape([b, joints * 3])
}

/// ``views_offset(features, joints, "views_level_mean_v1", level_weights)``.
#[pyfunction]
#[pyo3(signature = (features, level_weights, joints))]
pub fn views_level_mean<'py>(py: Python<'py>, features: &Bound<'py, PyAny>, level_weights: Vec<f32>, joints: usize) -> PyResult<Bound<'py, PyArray2<f32>>> {
    views_offset(py, features, joints, offset::VIEWS_LEVEL_MEAN, level_weights, None, None)
}

#[pymethods]
impl PyFusionModel {
    /// Read a model file; ``ModelError`` naming the file if it is missing, corrupt or of another version.
    #[staticmethod]
    fn load(py: Python<'_>, path: std::path::PathBuf) -> PyResult<Self> {
        let bytes = std::fs::read(&path).map_err(|e| error(Kind::Model, format!("{}: cannot read model file: {e}", path.display())))?;
        let inner = py
            .detach(|| FusionModel::from_bytes(&bytes))
            .map_err(|e| error(Kind::Model, format!("{}: {e}", path.display())))?;
        Ok(Self::wrap(inner))
    }

    /// Write the model file (safetensors), atomically.
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        let bytes = self.inner.to_bytes().py()?;
        let tmp = path.with_extension("safetensors.tmp");
        std::fs::write(&tmp, bytes)
            .and_then(|_| std::fs::rename(&tmp, &path))
            .map_err(|e| error(Kind::Model, format!("{}: cannot write model file: {e}", path.display())))
    }

    /// Build a model from arrays: ``weights`` list of float32[out_i, in_i] (input layer first),
    /// ``biases`` list of float32[out_i], standardisation vectors float32[n] / float32[m], the
    /// normalised space's bone lengths float32[J] (default: the topology's reference), the rig's
    /// ``camera_ids`` (order matters), ``training`` (free JSON text) and what the network's output is
    /// added to: ``output_offset="none"`` (the paper's network), ``"views_level_mean_v1"``,
    /// ``"world_level_mean_v1"``, ``"views_robust_v1"`` or ``"world_robust_v1"`` with
    /// ``offset_level_weights`` (4 weights, NONE's 0) and, for the robust ones,
    /// ``offset_inlier_distance_mm`` (default 50) and ``offset_iterations`` (default 4): a residual
    /// network, see ``views_offset`` and ``world_offset``. ``max_correction_mm`` (residual models only): the most
    /// the network may move a joint from the offset (a longer correction is shortened to it).
    /// ``trained_rigs`` (a list of float64[K, 4, 4] world_from_camera): the rigs it was trained on,
    /// written to the file; a :class:`Fuser` then refuses a rig none of them is (a camera turned
    /// more than 10° or moved more than 300 mm from every one), with a ``ModelError`` — unless
    /// ``input_frame="body_v1"``: the network is fed in the body's frame (``skelfuse_core::body_frame``,
    /// its joints found from the topology) and the model is geometry-free, taken by any rig of as
    /// many cameras (any ids, any poses). ``"world"`` (the default): the world's orientation.
    #[staticmethod]
    #[pyo3(signature = (weights, biases, *, input_mean, input_std, output_mean, output_std, camera_ids,
                        topology=None, reference_bone_lengths_mm=None, training="{}", output_offset="none",
                        offset_level_weights=None, offset_inlier_distance_mm=None, offset_iterations=None,
                        max_correction_mm=None, trained_rigs=None, input_frame="world"))]
    #[allow(clippy::too_many_arguments)]
    fn from_arrays(
        weights: Vec<Bound<'_, PyAny>>,
        biases: Vec<Bound<'_, PyAny>>,
        input_mean: &Bound<'_, PyAny>,
        input_std: &Bound<'_, PyAny>,
        output_mean: &Bound<'_, PyAny>,
        output_std: &Bound<'_, PyAny>,
        camera_ids: Vec<u32>,
        topology: Option<PyRef<'_, PyTopology>>,
        reference_bone_lengths_mm: Option<&Bound<'_, PyAny>>,
        training: &str,
        output_offset: &str,
        offset_level_weights: Option<Vec<f32>>,
        offset_inlier_distance_mm: Option<f32>,
        offset_iterations: Option<usize>,
        max_correction_mm: Option<f32>,
        trained_rigs: Option<Vec<Bound<'_, PyAny>>>,
        input_frame: &str,
    ) -> PyResult<Self> {
        let output_offset = output_offset_of(output_offset, offset_level_weights, offset_inlier_distance_mm, offset_iterations)?;
        let t = topology_or_default(topology);
        let body_frame = match input_frame {
            body_frame::WORLD_FRAME => None,
            body_frame::BODY_FRAME => Some(BodyFrameJoints::of(&t).map_err(|e| error(Kind::Value, e))?),
            other => return Err(error(Kind::Value, format!("input_frame: expected {:?} or {:?}, got {other:?}", body_frame::WORLD_FRAME, body_frame::BODY_FRAME))),
        };
        if weights.len() != biases.len() || weights.is_empty() {
            return Err(error(Kind::Shape, format!("expected as many biases as weights (at least one), got {} and {}", weights.len(), biases.len())));
        }
        let mut layers = Vec::new();
        for (i, (w, b)) in weights.iter().zip(&biases).enumerate() {
            let wa: PyReadonlyArrayDyn<'_, f32> = readonly(w, &format!("weights[{i}]"), "float32")?;
            if wa.ndim() != 2 {
                return Err(error(Kind::Shape, format!("weights[{i}]: expected shape (out, in), got {:?}", wa.shape())));
            }
            let (outputs, inputs) = (wa.shape()[0], wa.shape()[1]);
            let bias = f32_vec(b, &format!("biases[{i}]"), Some(outputs))?;
            layers.push(Dense { weight: contiguous(&wa).into_owned(), bias, inputs, outputs });
        }
        let reference = match reference_bone_lengths_mm {
            Some(r) => f32_vec(r, "reference_bone_lengths_mm", Some(t.num_joints()))?,
            None => t.reference_bone_lengths_mm().to_vec(),
        };
        let parts = ModelParts {
            layers,
            input_mean: f32_vec(input_mean, "input_mean", None)?,
            input_std: f32_vec(input_std, "input_std", None)?,
            output_mean: f32_vec(output_mean, "output_mean", None)?,
            output_std: f32_vec(output_std, "output_std", None)?,
            reference_bone_lengths_mm: reference,
            topology: t.name().to_string(),
            joints: t.num_joints(),
            camera_ids,
            training: training.to_string(),
            output_offset,
            max_correction_mm,
            trained_rigs: trained_rigs.unwrap_or_default().iter().enumerate().map(|(i, r)| rig_matrices(r, i)).collect::<PyResult<_>>()?,
            body_frame,
        };
        Ok(Self::wrap(FusionModel::from_parts(parts).py()?))
    }

    /// ``"body_v1"`` for a network fed in the body's frame (geometry-free: any rig of its number of
    /// cameras), ``"world"`` for one fed in the world's orientation (bound to its training rigs).
    #[getter]
    fn input_frame(&self) -> &'static str {
        if self.inner.geometry_free() { body_frame::BODY_FRAME } else { body_frame::WORLD_FRAME }
    }

    /// Whether any rig of its number of cameras and its topology may use it (``input_frame`` ``"body_v1"``).
    #[getter]
    fn geometry_free(&self) -> bool {
        self.inner.geometry_free()
    }

    /// How many different rigs it was trained on (its training rigs grouped by "the same rig":
    /// within the tolerance a :class:`Fuser` checks; sets of one rig calibrated apart count once).
    #[getter]
    fn distinct_trained_rigs(&self) -> usize {
        self.inner.distinct_trained_rigs()
    }

    /// The rigs it was trained on: a list of float64[K, 4, 4] world_from_camera (empty when the file
    /// recorded none); a :class:`Fuser` refuses a rig none of them is.
    #[getter]
    fn trained_rigs<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, numpy::PyArray3<f64>>>> {
        self.inner
            .parts()
            .trained_rigs
            .iter()
            .map(|rig| {
                let flat: Vec<f64> = rig.iter().flatten().copied().collect();
                PyArray1::from_vec(py, flat).reshape([rig.len(), 4, 4])
            })
            .collect()
    }

    /// Run the model on features: float32[B, n] (the ``views_normalized_xyzc_v1`` layout, not
    /// standardised) → float32[B, m], the fused normalised skeletons (mm) flattened (a residual
    /// model's output offset included). A model with a world offset (``world_level_mean_v1``,
    /// ``world_robust_v1``) needs it given: ``offset`` float32[B, m], from ``world_offset`` on the
    /// same frames.
    #[pyo3(signature = (features, offset=None))]
    fn forward<'py>(&self, py: Python<'py>, features: &Bound<'py, PyAny>, offset: Option<&Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let x: PyReadonlyArrayDyn<'_, f32> = readonly(features, "features", "float32")?;
        let (n, m) = (self.inner.network().inputs(), self.inner.network().outputs());
        if x.ndim() != 2 || x.shape()[1] != n {
            return Err(error(Kind::Shape, format!("features: expected shape (B, {n}), got {:?}", x.shape())));
        }
        let b = x.shape()[0];
        let world_offset = match (offset, self.inner.output_offset().world_fuser()) {
            (Some(o), Some(_)) => {
                let o: PyReadonlyArrayDyn<'_, f32> = readonly(o, "offset", "float32")?;
                if o.shape() != [b, m] {
                    return Err(error(Kind::Shape, format!("offset: expected shape ({b}, {m}), got {:?}", o.shape())));
                }
                Some(contiguous(&o).into_owned())
            }
            (None, Some(_)) => {
                return Err(error(
                    Kind::Value,
                    format!("offset: this model corrects {:?}, fused from the world views; pass offset=world_offset(...) of the same frames", self.inner.output_offset().name()),
                ))
            }
            (Some(_), None) => return Err(error(Kind::Value, format!("offset: this model's offset is {:?}, read from the features; pass none", self.inner.output_offset().name()))),
            (None, None) => None,
        };
        let input = contiguous(&x);
        let mut out = vec![0.0f32; b * m];
        let world_offset = world_offset.as_deref();
        py.detach(|| match self.scratch.0.try_lock() {
            Ok(mut scratch) if b <= crate::fuser::KEPT_BUFFER_FRAMES => self.inner.forward_batch_with(&input, b, world_offset, &mut out, &mut scratch),
            // A long batch, or another thread is in `forward` (or one panicked in it): buffers of
            // this call's own.
            _ => self.inner.forward_batch_with(&input, b, world_offset, &mut out, &mut ForwardScratch::default()),
        });
        PyArray1::from_vec(py, out).reshape([b, m])
    }

    /// A residual model's offset alone: the same model with every correction zero (its network's
    /// output layer zeroed), i.e. the hand-made fusion it corrects through the same pipeline; None
    /// for a direct model. Compared with the model, it shows what the network learned.
    fn offset_only(&self) -> Option<Self> {
        self.inner.offset_only().map(Self::wrap)
    }

    /// Camera ids of the rig the model was trained for (rig order).
    #[getter]
    fn camera_ids(&self) -> Vec<u32> {
        self.inner.parts().camera_ids.clone()
    }
    /// Topology name.
    #[getter]
    fn topology(&self) -> String {
        self.inner.parts().topology.clone()
    }
    /// Widths of the hidden layers.
    #[getter]
    fn hidden(&self) -> Vec<usize> {
        let l = &self.inner.parts().layers;
        l[..l.len() - 1].iter().map(|d| d.outputs).collect()
    }
    /// Input width n.
    #[getter]
    fn num_inputs(&self) -> usize {
        self.inner.network().inputs()
    }
    /// Output width m.
    #[getter]
    fn num_outputs(&self) -> usize {
        self.inner.network().outputs()
    }
    /// Multiply-adds of one forward pass.
    #[getter]
    fn multiply_adds(&self) -> usize {
        self.inner.network().multiply_adds()
    }
    /// The feature layout name.
    #[getter]
    fn feature_layout(&self) -> &'static str {
        features::LAYOUT
    }
    /// What the network's output is added to: ``"none"`` (the paper's network outputs the skeleton),
    /// ``"views_level_mean_v1"``, ``"world_level_mean_v1"``, ``"views_robust_v1"`` or
    /// ``"world_robust_v1"`` (a residual network).
    #[getter]
    fn output_offset(&self) -> &'static str {
        self.inner.output_offset().name()
    }
    /// The residual offset's weight per confidence level (NONE, LOW, MEDIUM, HIGH), or None.
    #[getter]
    fn offset_level_weights(&self) -> Option<Vec<f32>> {
        self.inner.output_offset().settings().0.map(|w| w.to_vec())
    }
    /// The most (mm, normalised space) a residual network may move a joint from its offset, or None.
    #[getter]
    fn max_correction_mm(&self) -> Option<f32> {
        self.inner.parts().max_correction_mm
    }
    /// A robust offset's inlier distance (mm), or None.
    #[getter]
    fn offset_inlier_distance_mm(&self) -> Option<f32> {
        self.inner.output_offset().settings().1.map(|(d, _)| d)
    }
    /// A robust offset's Weiszfeld iterations, or None.
    #[getter]
    fn offset_iterations(&self) -> Option<usize> {
        self.inner.output_offset().settings().1.map(|(_, n)| n)
    }
    /// Free JSON text describing the training.
    #[getter]
    fn training(&self) -> String {
        self.inner.parts().training.clone()
    }
    /// List of float32[out, in] weights as stored (standardisation not folded).
    fn weights<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyArray2<f32>>>> {
        self.inner.parts().layers.iter().map(|l| PyArray1::from_slice(py, &l.weight).reshape([l.outputs, l.inputs])).collect()
    }
    /// List of float32[out] biases as stored.
    fn biases<'py>(&self, py: Python<'py>) -> Vec<Bound<'py, PyArray1<f32>>> {
        self.inner.parts().layers.iter().map(|l| PyArray1::from_slice(py, &l.bias)).collect()
    }
    /// The standardisation vectors: (input_mean, input_std, output_mean, output_std).
    #[allow(clippy::type_complexity)]
    fn standardisation<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>) {
        let p = self.inner.parts();
        (
            PyArray1::from_slice(py, &p.input_mean),
            PyArray1::from_slice(py, &p.input_std),
            PyArray1::from_slice(py, &p.output_mean),
            PyArray1::from_slice(py, &p.output_std),
        )
    }
    /// float32[J]: bone lengths (mm) of the model's normalised space.
    #[getter]
    fn reference_bone_lengths_mm<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, &self.inner.parts().reference_bone_lengths_mm)
    }

    fn __repr__(&self) -> String {
        let p = self.inner.parts();
        format!(
            "FusionModel({} -> {:?} -> {}, topology={}, cameras={:?}, output_offset={})",
            self.inner.network().inputs(),
            self.hidden(),
            self.inner.network().outputs(),
            p.topology,
            p.camera_ids,
            self.inner.output_offset().name()
        )
    }
}
