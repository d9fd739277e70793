//! `skelfuse.Fuser` and `skelfuse.FusedFrame`: the per-frame pipeline from Python.

use std::sync::{Mutex, MutexGuard, TryLockError};

use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray3, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use skelfuse_core::hand_prior::HandPriorConfig;
use skelfuse_core::memory::MemoryConfig;
use skelfuse_core::mirror::MirrorConfig;
use skelfuse_core::normalize::BoneLengthConfig;
use skelfuse_core::{features, ConfidenceWeights, FusedFrame, Fuser, HandFuser, Method, RigidTransform, RobustConfig, Topology};

use crate::arrays::{contiguous, readonly};
use crate::errors::{error, Kind, ResultExt};
use skelfuse_core::offset;
use crate::model::PyFusionModel;
use crate::topology::{topology_or_default, PyTopology};

/// One fused skeleton: ``positions`` float32[J,3] world mm (NaN where no camera saw the joint),
/// ``confidence`` float32[J] (highest level among the views that carried it), ``normalized``
/// float32[J,3] (the fused skeleton in the normalised space, root at the origin; made into a new
/// array on each access, since few callers need it).
#[pyclass(name = "FusedFrame", module = "skelfuse._core", frozen)]
pub struct PyFusedFrame {
    #[pyo3(get)]
    positions: Py<PyArray2<f32>>,
    #[pyo3(get)]
    confidence: Py<PyArray1<f32>>,
    normalized: Vec<f32>,
}

/// A new float32[rows, 3] array holding a copy of `data` (one numpy allocation and a memcpy: cheaper,
/// for a skeleton, than handing numpy a Rust `Vec` behind a container object).
fn points_array<'py>(py: Python<'py>, data: &[f32]) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let view = numpy::ndarray::ArrayView2::from_shape((data.len() / 3, 3), data).map_err(|e| error(Kind::Shape, e.to_string()))?;
    Ok(numpy::ToPyArray::to_pyarray(&view, py))
}

#[pymethods]
impl PyFusedFrame {
    /// float32[J,3]: the fused skeleton in the normalised space (mm, root at the origin).
    #[getter]
    fn normalized<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        points_array(py, &self.normalized)
    }

    fn __repr__(&self) -> String {
        "FusedFrame(positions=float32[J,3] world mm, confidence=float32[J], normalized=float32[J,3])".into()
    }
}

/// Fuses the skeletons of the K cameras of a rig into one, frame by frame.
///
/// ``Fuser(rig, method="confidence", *, topology=K4ABT_32, weights=(0, 0.25, 0.6, 1),
/// inlier_distance_mm=50.0, iterations=4, fix_mirrored=True, hand_prior=True, memory=True)``: ``rig`` is a :class:`skelfuse.Rig` (or anything with
/// ``world_from_camera`` float64[K,4,4] and ``camera_ids``); ``method`` is ``"mean"``,
/// ``"confidence"``, ``"robust"`` or a :class:`FusionModel` made for this rig. ``weights`` are the
/// per-level weights (NONE, LOW, MEDIUM, HIGH) of ``confidence`` and ``robust``;
/// ``inlier_distance_mm`` and ``iterations`` (Weiszfeld steps) are ``robust``'s. The user's bone
/// lengths are the running median of each bone over the frames where both its joints are MEDIUM,
/// since construction or the last :meth:`reset`. ``fix_mirrored`` swaps back views whose left and
/// right are mirrored (the tracker seen from behind) before fusing; ``"whole_body"`` also turns
/// such a view's face and feet back (for a tracker that turns the whole body; ``skelfuse_core::mirror``). A joint that only guesses report
/// between an observed parent and child (a wrist behind the other forearm) is bridged between them
/// (``skelfuse_core::world_fusion``). ``hand_prior`` (True, False or a dict of its settings:
/// ``time_constant_frames``, ``weight_seen``, ``weight_unseen``, ``min_bend_sin``, ``shape_weight``)
/// pulls the fused hand joints towards where the forearm puts them and fits them as one rigid hand,
/// from what it learned of this person's hands in the frames so far (``skelfuse_core::hand_prior``;
/// forgotten on :meth:`reset`). ``memory`` (True, False or a dict of its settings:
/// ``fresh_sigma_mm``, ``sigma_growth_mm_per_frame``, ``max_sigma_mm``, ``guessing_view_factor``,
/// ``other_view_sigma_mm``, ``guess_sigma_mm``, ``max_age_frames``, ``keep_sigma_mm``) puts a joint that no view observes
/// now (NONE, or only guessed LOW) where each view's own recent bones put it, blended with the other
/// views' bones and the guesses by how far each is typically from the truth, and reports it LOW
/// (``skelfuse_core::memory``; frames are counted per call, so feed one person's frames in time
/// order; forgotten on :meth:`reset`).
#[pyclass(name = "Fuser", module = "skelfuse._core", frozen)]
pub struct PyFuser {
    /// Behind a lock: a `Fuser` keeps per-person state frame to frame, so calls from several
    /// threads take turns (each waits with the GIL released) instead of failing.
    state: Mutex<FuserState>,
}

/// What a [`PyFuser`] holds.
struct FuserState {
    inner: Fuser,
    frame: FusedFrame,
    /// `fuse_batch`'s per-joint confidence and normalised skeleton when the caller does not want them.
    unrequested: (Vec<f32>, Vec<f32>),
}

/// Batches up to this many frames reuse buffers kept between calls (`fuse_batch`'s unrequested
/// outputs, `FusionModel.forward`'s layers); longer ones get their own, so that one long offline
/// batch does not leave hundreds of MB behind.
pub const KEPT_BUFFER_FRAMES: usize = 4096;

/// Read `rig.world_from_camera` and `rig.camera_ids`.
pub fn rig_arg(rig: &Bound<'_, PyAny>) -> PyResult<(Vec<u32>, Vec<RigidTransform>)> {
    let w = rig.getattr("world_from_camera").map_err(|_| error(Kind::Rig, "rig: expected a skelfuse.Rig (an object with world_from_camera and camera_ids)"))?;
    let w: PyReadonlyArray3<'_, f64> = w
        .extract()
        .map_err(|_| error(Kind::Rig, "rig.world_from_camera: expected a float64 array of shape (K, 4, 4)"))?;
    let shape = w.shape().to_vec();
    if shape[1..] != [4, 4] || shape[0] == 0 {
        return Err(error(Kind::Rig, format!("rig.world_from_camera: expected shape (K, 4, 4) with K >= 1, got {shape:?}")));
    }
    let ids: Vec<u32> = rig
        .getattr("camera_ids")
        .and_then(|i| i.extract())
        .map_err(|_| error(Kind::Rig, "rig.camera_ids: expected a list of K integers in 0..2^32"))?;
    if ids.len() != shape[0] {
        return Err(error(Kind::Rig, format!("rig: {} camera ids for {} transforms", ids.len(), shape[0])));
    }
    let a = w.as_array();
    let mut transforms = Vec::with_capacity(shape[0]);
    for k in 0..shape[0] {
        let m = a.slice(numpy::ndarray::s![k, .., ..]);
        transforms.push(crate::geometry::rigid_from_view(m, &format!("rig.world_from_camera[{k}]"))?);
    }
    Ok((ids, transforms))
}

fn method_arg(method: &Bound<'_, PyAny>, weights: Option<[f32; 4]>, inlier_distance_mm: f32, iterations: usize) -> PyResult<Method> {
    if let Ok(model) = method.cast::<PyFusionModel>() {
        return Ok(Method::Mlp(Box::new(model.get().inner.clone())));
    }
    let name: String = method
        .extract()
        .map_err(|_| error(Kind::Value, "method: expected \"mean\", \"confidence\", \"robust\" or a FusionModel"))?;
    let w = ConfidenceWeights { per_level: weights.unwrap_or(ConfidenceWeights::default().per_level) };
    if w.per_level.iter().any(|v| !v.is_finite() || *v < 0.0) {
        return Err(error(Kind::Value, format!("weights: expected 4 finite values >= 0 (NONE, LOW, MEDIUM, HIGH), got {:?}", w.per_level)));
    }
    if !(inlier_distance_mm.is_finite() && inlier_distance_mm > 0.0) {
        return Err(error(Kind::Value, format!("inlier_distance_mm: expected a distance > 0 mm, got {inlier_distance_mm}")));
    }
    if !(1..=offset::MAX_ROBUST_ITERATIONS).contains(&iterations) {
        return Err(error(Kind::Value, format!("iterations: expected 1 to {}, got {iterations}", offset::MAX_ROBUST_ITERATIONS)));
    }
    match name.as_str() {
        "mean" => Ok(Method::Hand(HandFuser::Mean)),
        "confidence" => Ok(Method::Hand(HandFuser::Confidence(w))),
        "robust" => Ok(Method::Hand(HandFuser::Robust(RobustConfig { weights: w, inlier_distance_mm, iterations }))),
        other => Err(error(Kind::Value, format!("method: expected \"mean\", \"confidence\", \"robust\" or a FusionModel, got {other:?}"))),
    }
}

/// A stage's settings argument `name`: ``True`` (`default`), ``False`` (off) or a dict of some of
/// `keys` (numbers; the ones left out keep their defaults), each given to `set` (which may refuse a
/// value, saying what it expected), then `check`ed.
fn settings_arg<C: Clone>(
    name: &str,
    arg: &Bound<'_, PyAny>,
    keys: &[&str],
    default: C,
    mut set: impl FnMut(&mut C, &str, f64) -> Result<(), String>,
    check: impl Fn(&C) -> Result<(), String>,
) -> PyResult<Option<C>> {
    if let Ok(on) = arg.extract::<bool>() {
        return Ok(on.then_some(default));
    }
    let expected = || format!("{name}: expected True, False or a dict with some of {keys:?}");
    let settings = arg.cast::<pyo3::types::PyDict>().map_err(|_| error(Kind::Value, format!("{}, got {}", expected(), arg.repr().map_or_else(|_| "?".into(), |r| r.to_string()))))?;
    let mut config = default;
    for (key, value) in settings.iter() {
        let key: String = key.extract().map_err(|_| error(Kind::Value, expected()))?;
        if !keys.contains(&key.as_str()) {
            return Err(error(Kind::Value, format!("{}, got key {key:?}", expected())));
        }
        let value: f64 = value.extract().map_err(|_| error(Kind::Value, format!("{name}[{key:?}]: expected a number")))?;
        set(&mut config, &key, value).map_err(|e| error(Kind::Value, format!("{name}: expected {e}, got {value}")))?;
    }
    check(&config).map_err(|e| error(Kind::Value, format!("{name}: expected {e}")))?;
    Ok(Some(config))
}

/// The ``hand_prior`` argument: ``True`` (the default settings), ``False`` (off) or a dict of
/// settings (``time_constant_frames``, ``weight_seen``, ``weight_unseen``, ``min_bend_sin``,
/// ``shape_weight``; the ones left out keep their defaults).
fn hand_prior_arg(arg: &Bound<'_, PyAny>) -> PyResult<Option<HandPriorConfig>> {
    const KEYS: [&str; 5] = ["time_constant_frames", "weight_seen", "weight_unseen", "min_bend_sin", "shape_weight"];
    let set = |c: &mut HandPriorConfig, key: &str, v: f64| {
        let v = v as f32;
        match key {
            "time_constant_frames" => c.time_constant_frames = v,
            "weight_seen" => c.weight_seen = v,
            "weight_unseen" => c.weight_unseen = v,
            "min_bend_sin" => c.min_bend_sin = v,
            _ => c.shape_weight = v,
        }
        Ok(())
    };
    settings_arg("hand_prior", arg, &KEYS, HandPriorConfig::default(), set, |c| c.check())
}

/// The ``fix_mirrored`` argument: ``True`` or None (swap the labels back), ``False`` (off) or
/// ``"whole_body"`` (also reflect the view through its coronal plane: ``MirrorConfig::whole_body``).
fn mirror_arg(arg: Option<&Bound<'_, PyAny>>) -> PyResult<Option<MirrorConfig>> {
    let Some(arg) = arg.filter(|a| !a.is_none()) else { return Ok(Some(MirrorConfig::default())) };
    if let Ok(on) = arg.extract::<bool>() {
        return Ok(on.then(MirrorConfig::default));
    }
    match arg.extract::<String>().as_deref() {
        Ok("labels") => Ok(Some(MirrorConfig::default())),
        Ok("whole_body") => Ok(Some(MirrorConfig { whole_body: true, ..MirrorConfig::default() })),
        _ => Err(error(Kind::Value, format!("fix_mirrored: expected True, False, \"labels\" or \"whole_body\", got {}", arg.repr().map_or_else(|_| "?".into(), |r| r.to_string())))),
    }
}

/// The ``memory`` argument: ``True`` (the default settings), ``False`` (off) or a dict of settings
/// (the [`MemoryConfig`] fields by name; the ones left out keep their defaults).
fn memory_arg(arg: &Bound<'_, PyAny>) -> PyResult<Option<MemoryConfig>> {
    const KEYS: [&str; 8] = [
        "fresh_sigma_mm",
        "sigma_growth_mm_per_frame",
        "max_sigma_mm",
        "guessing_view_factor",
        "other_view_sigma_mm",
        "guess_sigma_mm",
        "max_age_frames",
        "keep_sigma_mm",
    ];
    let set = |c: &mut MemoryConfig, key: &str, v: f64| {
        match key {
            "fresh_sigma_mm" => c.fresh_sigma_mm = v as f32,
            "sigma_growth_mm_per_frame" => c.sigma_growth_mm_per_frame = v as f32,
            "max_sigma_mm" => c.max_sigma_mm = v as f32,
            "guessing_view_factor" => c.guessing_view_factor = v as f32,
            "other_view_sigma_mm" => c.other_view_sigma_mm = v as f32,
            "guess_sigma_mm" => c.guess_sigma_mm = v as f32,
            "keep_sigma_mm" => c.keep_sigma_mm = v as f32,
            _ if v.fract() == 0.0 && (0.0..=f64::from(u32::MAX - 1)).contains(&v) => c.max_age_frames = v as u32,
            _ => return Err("max_age_frames a whole number of frames >= 0".to_string()),
        }
        Ok(())
    };
    settings_arg("memory", arg, &KEYS, MemoryConfig::default(), set, |c| c.check())
}

impl PyFuser {
    fn wrap(inner: Fuser) -> Self {
        let j = inner.topology().num_joints();
        Self { state: Mutex::new(FuserState { inner, frame: FusedFrame::new(j), unrequested: (Vec::new(), Vec::new()) }) }
    }

    /// The fuser's state, waiting with the GIL released while another thread has it (a thread that
    /// panicked inside leaves it as it was: still usable).
    fn lock(&self, py: Python<'_>) -> MutexGuard<'_, FuserState> {
        loop {
            match self.state.try_lock() {
                Ok(state) => return state,
                Err(TryLockError::Poisoned(p)) => return p.into_inner(),
                Err(TryLockError::WouldBlock) => py.detach(|| drop(self.state.lock())),
            }
        }
    }
}

impl FuserState {
    fn dims(&self) -> (usize, usize) {
        (self.inner.camera_ids().len(), self.inner.topology().num_joints())
    }

    /// Borrow positions [lead.., K, J, 3] f32 and confidence [lead.., K, J] u8, checking both shapes.
    fn inputs<'py>(
        &self,
        positions: &Bound<'py, PyAny>,
        confidence: &Bound<'py, PyAny>,
        lead: usize,
    ) -> PyResult<(PyReadonlyArrayDyn<'py, f32>, PyReadonlyArrayDyn<'py, u8>, usize)> {
        let (k, j) = self.dims();
        let p = readonly::<f32>(positions, "positions", "float32")?;
        let c = readonly::<u8>(confidence, "confidence", "uint8")?;
        let (ps, cs) = (p.shape(), c.shape());
        let ok = ps.len() == 3 + lead && ps[lead..] == [k, j, 3];
        if !ok {
            // (Formatted here only: a String per call costs more than the rest of the checks.)
            let (axes, values) = if lead == 1 { ("(T, K, J, 3)", format!("(T, {k}, {j}, 3)")) } else { ("(K, J, 3)", format!("({k}, {j}, 3)")) };
            let topology = self.inner.topology().name();
            return Err(error(
                Kind::Shape,
                format!("positions: expected shape {axes} = {values} for a {k}-camera rig and topology {topology}, got {ps:?}{}", other_topology_hint(ps, lead, j)),
            ));
        }
        let frames = if lead == 1 { ps[0] } else { 1 };
        let want_c = &ps[..ps.len() - 1];
        if cs != want_c {
            return Err(error(Kind::Shape, format!("confidence: expected shape {want_c:?} to match positions, got {cs:?}")));
        }
        Ok((p, c, frames))
    }
}

/// Where the positions' joint axis fits a built-in topology other than the fuser's, how to ask for it.
fn other_topology_hint(shape: &[usize], lead: usize, joints: usize) -> String {
    let given = (shape.len() == 3 + lead).then(|| shape[lead + 1]).filter(|&g| g != joints);
    [("K4ABT_32", Topology::k4abt_32()), ("KINECT_V2_25", Topology::kinect_v2_25())]
        .into_iter()
        .find(|(_, t)| Some(t.num_joints()) == given)
        .map_or_else(String::new, |(name, _)| format!(" (for {name} joints pass topology=skelfuse.{name})"))
}

#[pymethods]
impl PyFuser {
    #[new]
    #[pyo3(signature = (rig, method=None, *, topology=None, weights=None, inlier_distance_mm=50.0, iterations=4, fix_mirrored=None, hand_prior=None, memory=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        rig: &Bound<'_, PyAny>,
        method: Option<&Bound<'_, PyAny>>,
        topology: Option<PyRef<'_, PyTopology>>,
        weights: Option<[f32; 4]>,
        inlier_distance_mm: f32,
        iterations: usize,
        fix_mirrored: Option<&Bound<'_, PyAny>>,
        hand_prior: Option<&Bound<'_, PyAny>>,
        memory: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (ids, transforms) = rig_arg(rig)?;
        let method = match method {
            Some(m) => method_arg(m, weights, inlier_distance_mm, iterations)?,
            None => Method::Hand(HandFuser::Confidence(ConfidenceWeights { per_level: weights.unwrap_or(ConfidenceWeights::default().per_level) })),
        };
        let topology: Topology = topology_or_default(topology);
        let mut inner = Fuser::new(topology, ids, &transforms, method, BoneLengthConfig::default()).py()?;
        match mirror_arg(fix_mirrored)? {
            Some(config) if config == MirrorConfig::default() => {}
            other => inner.set_mirror_fix(other),
        }
        let prior = hand_prior.map_or(Ok(Some(HandPriorConfig::default())), hand_prior_arg)?;
        if prior != Some(HandPriorConfig::default()) {
            inner.set_hand_prior(prior).py()?;
        }
        let remembered = memory.map_or(Ok(Some(MemoryConfig::default())), memory_arg)?;
        if remembered != Some(MemoryConfig::default()) {
            inner.set_memory(remembered).py()?;
        }
        Ok(Self::wrap(inner))
    }

    /// Fuse one frame: ``positions`` float32[K,J,3] (each camera's depth frame, mm), ``confidence``
    /// uint8[K,J] (0 NONE … 3 HIGH; NaN positions are allowed only where NONE) → :class:`FusedFrame`.
    fn fuse<'py>(&self, py: Python<'py>, positions: &Bound<'py, PyAny>, confidence: &Bound<'py, PyAny>) -> PyResult<PyFusedFrame> {
        let mut guard = self.lock(py);
        let s = &mut *guard;
        let (p, c, _) = s.inputs(positions, confidence, 0)?;
        let (pp, cc) = (contiguous(&p), contiguous(&c));
        s.inner.fuse(&pp, &cc, &mut s.frame).py()?;
        Ok(PyFusedFrame {
            positions: points_array(py, &s.frame.positions)?.unbind(),
            confidence: PyArray1::from_slice(py, &s.frame.confidence).unbind(),
            normalized: s.frame.normalized.clone(),
        })
    }

    /// Fuse T frames in order: ``positions`` float32[T,K,J,3], ``confidence`` uint8[T,K,J] →
    /// float32[T,J,3] world mm; with ``with_confidence=True`` a tuple (positions, confidence float32[T,J],
    /// normalized float32[T,J,3]). Releases the GIL.
    #[pyo3(signature = (positions, confidence, *, with_confidence=false))]
    fn fuse_batch<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
        confidence: &Bound<'py, PyAny>,
        with_confidence: bool,
    ) -> PyResult<Py<PyAny>> {
        self.lock(py).fuse_batch(py, positions, confidence, with_confidence)
    }

    /// The network's input for T frames, float32[T, n] (layout ``views_normalized_xyzc_v1``), from the
    /// same code as live fusion. Does not change the bone-length estimate.
    fn features<'py>(&self, py: Python<'py>, positions: &Bound<'py, PyAny>, confidence: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        self.lock(py).features(py, positions, confidence)
    }

    /// list[bool]: per camera, whether its view was swapped back (left/right) in the last frame.
    #[getter]
    fn mirrored_views(&self, py: Python<'_>) -> Vec<bool> {
        self.lock(py).inner.mirrored_views()
    }

    /// Forget the user's bone lengths and the mirrored-view history (a new person).
    fn reset(&self, py: Python<'_>) {
        self.lock(py).inner.reset();
    }

    /// float32[J]: the current estimate of the user's bone lengths (mm).
    #[getter]
    fn bone_lengths_mm<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, self.lock(py).inner.bone_lengths_mm())
    }
    /// float32[J]: bone lengths of the normalised space (mm).
    #[getter]
    fn reference_bone_lengths_mm<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, self.lock(py).inner.reference_bone_lengths_mm())
    }
    /// ``"mean"``, ``"confidence"``, ``"robust"`` or ``"mlp"``.
    #[getter]
    fn method(&self, py: Python<'_>) -> &'static str {
        self.lock(py).inner.method().name()
    }
    /// Camera ids in rig order.
    #[getter]
    fn camera_ids(&self, py: Python<'_>) -> Vec<u32> {
        self.lock(py).inner.camera_ids().to_vec()
    }
    /// The topology.
    #[getter]
    fn topology(&self, py: Python<'_>) -> PyTopology {
        PyTopology { inner: self.lock(py).inner.topology().clone() }
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let s = self.lock(py);
        format!("Fuser(method={:?}, cameras={:?}, topology={})", s.inner.method().name(), s.inner.camera_ids(), s.inner.topology().name())
    }
}

impl FuserState {
    /// [`PyFuser::fuse_batch`] with the lock held.
    fn fuse_batch<'py>(&mut self, py: Python<'py>, positions: &Bound<'py, PyAny>, confidence: &Bound<'py, PyAny>, with_confidence: bool) -> PyResult<Py<PyAny>> {
        let (p, c, t) = self.inputs(positions, confidence, 1)?;
        let (pp, cc) = (contiguous(&p), contiguous(&c));
        let j = self.dims().1;
        let mut op = vec![0.0f32; t * j * 3];
        // The confidence and normalised skeleton go to the caller, or (unless the batch is long)
        // to buffers kept for the next call.
        let keep = !with_confidence && t <= KEPT_BUFFER_FRAMES;
        let (mut oc, mut on) = if keep { std::mem::take(&mut self.unrequested) } else { (Vec::new(), Vec::new()) };
        oc.resize(t * j, 0.0);
        on.resize(t * j * 3, 0.0);
        let inner = &mut self.inner;
        let fused = py.detach(|| inner.fuse_batch(t, &pp, &cc, &mut op, &mut oc[..t * j], &mut on[..t * j * 3]));
        if keep {
            self.unrequested = (std::mem::take(&mut oc), std::mem::take(&mut on));
        }
        fused.py()?;
        let positions: Bound<'py, PyArray3<f32>> = PyArray1::from_vec(py, op).reshape([t, j, 3])?;
        if !with_confidence {
            return Ok(positions.into_any().unbind());
        }
        let conf = PyArray1::from_vec(py, oc).reshape([t, j])?;
        let norm = PyArray1::from_vec(py, on).reshape([t, j, 3])?;
        Ok((positions, conf, norm).into_pyobject(py)?.into_any().unbind())
    }

    /// [`PyFuser::features`] with the lock held.
    fn features<'py>(&mut self, py: Python<'py>, positions: &Bound<'py, PyAny>, confidence: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (p, c, t) = self.inputs(positions, confidence, 1)?;
        let (pp, cc) = (contiguous(&p), contiguous(&c));
        let (k, j) = self.dims();
        let n = features::input_width(k, j);
        let mut out = vec![0.0f32; t * n];
        let inner = &mut self.inner;
        py.detach(|| inner.features(t, &pp, &cc, &mut out)).py()?;
        PyArray1::from_vec(py, out).reshape([t, n])
    }
}

/// The network's input for a matched sequence, float32[T, n]: ``rig``, ``positions``
/// float32[T,K,J,3], ``confidence`` uint8[T,K,J], the normalised space's bone lengths float32[J]
/// (default: the topology's reference).
#[pyfunction]
#[pyo3(signature = (rig, positions, confidence, reference_bone_lengths_mm=None, topology=None))]
pub fn mlp_features<'py>(
    py: Python<'py>,
    rig: &Bound<'py, PyAny>,
    positions: &Bound<'py, PyAny>,
    confidence: &Bound<'py, PyAny>,
    reference_bone_lengths_mm: Option<&Bound<'py, PyAny>>,
    topology: Option<PyRef<'py, PyTopology>>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    sequence_fuser(rig, HandFuser::Mean, reference_bone_lengths_mm, topology)?.features(py, positions, confidence)
}

/// A world offset of a residual model for a matched sequence, float32[T, J*3] (mm, normalised
/// space): ``output_offset`` ``"world_level_mean_v1"`` (per joint the mean of the world views
/// weighted by ``level_weights``, NONE, LOW, MEDIUM, HIGH) or ``"world_robust_v1"`` (the ``robust``
/// fuser with those weights, ``inlier_distance_mm``, default 50, and ``iterations``, default 4), on
/// the world views after the mirrored-view fix, normalised with the bone lengths float32[J]
/// (default: the topology's reference). The same code as live fusion, frames in order.
#[pyfunction]
#[pyo3(signature = (rig, positions, confidence, output_offset, level_weights, inlier_distance_mm=None, iterations=None, reference_bone_lengths_mm=None, topology=None))]
#[allow(clippy::too_many_arguments)]
pub fn world_offset<'py>(
    py: Python<'py>,
    rig: &Bound<'py, PyAny>,
    positions: &Bound<'py, PyAny>,
    confidence: &Bound<'py, PyAny>,
    output_offset: &str,
    level_weights: Vec<f32>,
    inlier_distance_mm: Option<f32>,
    iterations: Option<usize>,
    reference_bone_lengths_mm: Option<&Bound<'py, PyAny>>,
    topology: Option<PyRef<'py, PyTopology>>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let offset = crate::model::output_offset_of(output_offset, Some(level_weights), inlier_distance_mm, iterations)?;
    let fuser = offset.world_fuser().ok_or_else(|| {
        error(Kind::Value, format!("output_offset: expected {:?} or {:?}, got {output_offset:?} (read from the features: views_offset)", offset::WORLD_LEVEL_MEAN, offset::WORLD_ROBUST))
    })?;
    let mut f = sequence_fuser(rig, fuser, reference_bone_lengths_mm, topology)?;
    let (p, c, t) = f.inputs(positions, confidence, 1)?;
    let (pp, cc) = (contiguous(&p), contiguous(&c));
    let j3 = f.dims().1 * 3;
    let (mut op, mut oc, mut on) = (vec![0.0f32; t * j3], vec![0.0f32; t * j3 / 3], vec![0.0f32; t * j3]);
    let inner = &mut f.inner;
    py.detach(|| inner.fuse_batch(t, &pp, &cc, &mut op, &mut oc, &mut on)).py()?;
    PyArray1::from_vec(py, on).reshape([t, j3])
}

/// A fresh fuser for a sequence with `fuser`, its normalised space's bone lengths optionally given.
fn sequence_fuser<'py>(
    rig: &Bound<'py, PyAny>,
    fuser: HandFuser,
    reference_bone_lengths_mm: Option<&Bound<'py, PyAny>>,
    topology: Option<PyRef<'py, PyTopology>>,
) -> PyResult<FuserState> {
    let (ids, transforms) = rig_arg(rig)?;
    let mut t = topology_or_default(topology);
    if let Some(r) = reference_bone_lengths_mm {
        let lengths = crate::geometry::bone_lengths_arg(r, t.num_joints(), &t)?;
        let fixed: Vec<f32> = lengths.iter().enumerate().map(|(i, &l)| if i == t.root() { 0.0 } else { l }).collect();
        t = Topology::new(t.name(), t.names().to_vec(), t.parents().to_vec(), fixed).py()?;
    }
    let mut inner = Fuser::new(t, ids, &transforms, Method::Hand(fuser), BoneLengthConfig::default()).py()?;
    // A model's offset and input are the fusion's own, before the hand prior (which acts on the model's output).
    inner.set_hand_prior(None).py()?;
    inner.set_memory(None).py()?;
    let j = inner.topology().num_joints();
    Ok(FuserState { inner, frame: FusedFrame::new(j), unrequested: (Vec::new(), Vec::new()) })
}
