//! The fusion model file: safetensors with the network's tensors and metadata (DESIGN §5).
//!
//! Tensors (all f32, little-endian, as safetensors stores them):
//!
//! | name | shape | meaning |
//! |---|---|---|
//! | `layers.{i}.weight` | `[out_i, in_i]` | layer i's weights, i = 0 (input side) … L−1 (output) |
//! | `layers.{i}.bias` | `[out_i]` | layer i's bias |
//! | `input_mean`, `input_std` | `[n]` | feature standardisation (std > 0) |
//! | `output_mean`, `output_std` | `[m]` | target standardisation (std > 0) |
//! | `reference_bone_lengths_mm` | `[J]` | bone lengths of the normalised space (entry j: bone `parents[j] → j`) |
//! | `offset_level_weights` | `[4]` | only with `output_offset` = `views_level_mean_v1`, `world_level_mean_v1` or `views_robust_v1`: weight per confidence level |
//!
//! Metadata (string → string): `format` = `skelfuse-model`, `format_version` = `1`, `topology`
//! (e.g. `k4abt_32`), `joints`, `cameras`, `camera_ids` (JSON list), `feature_layout`
//! (= [`crate::features::LAYOUT`]), `hidden_activation` = `sigmoid`, `output_activation` = `linear`,
//! and optionally `training` (free JSON describing how it was trained) and `output_offset`
//! ([`crate::offset`]: `none`, the default and the paper's network; `views_level_mean_v1`, a
//! residual network whose output is added to the confidence-level mean of its input views;
//! `world_level_mean_v1`, the same mean taken over the world views and normalised after fusing
//! ([`crate::world_fusion`]); `views_robust_v1`, added to the `robust` fusion of its input views, with `offset_inlier_distance_mm`
//! and `offset_iterations` in the metadata), `input_frame` ([`crate::body_frame`]: `world`, the
//! default, or `body_v1`, a geometry-free network fed in the body's frame, with
//! `body_frame_joints` = JSON `{"up": [..], "left": [..], "right": [..]}`), and `max_correction_mm`,
//! `trained_rigs`. Hidden layers use the sigmoid (paper Eq. 5), the last layer is linear (Eq. 6).

use std::collections::HashMap;

use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;
use thiserror::Error;

use crate::body_frame::{self, BodyFrameJoints};
use crate::features;
use crate::mlp::{Dense, Mlp};
use crate::offset::{self, OutputOffset};
use crate::topology::Topology;
use crate::transform::RigidTransform;

/// Value of the `format` metadata key.
pub const FORMAT: &str = "skelfuse-model";
/// The model file version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// Errors reading, writing or matching a model.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// The bytes are not a valid safetensors file.
    #[error("not a valid safetensors file: {0}")]
    Container(String),
    /// A metadata key is missing or has a bad value.
    #[error("model metadata {key:?}: expected {expected}, got {got}")]
    Metadata {
        /// The key.
        key: String,
        /// What was expected.
        expected: String,
        /// What came.
        got: String,
    },
    /// A model written by a newer (or unknown) format version.
    #[error("model format version {got} is not supported (this skelfuse reads version {FORMAT_VERSION})")]
    Version {
        /// The file's version.
        got: String,
    },
    /// A tensor is missing, of the wrong dtype or shape, or holds non-finite values.
    #[error("model tensor {name:?}: expected {expected}, got {got}")]
    Tensor {
        /// Tensor name.
        name: String,
        /// What was expected.
        expected: String,
        /// What came.
        got: String,
    },
    /// The model does not fit the rig or topology it is used with.
    #[error("model does not fit: {0}")]
    Mismatch(String),
}

/// Everything a model file holds, before the standardisation is folded into the layers.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelParts {
    /// Layers, input side first.
    pub layers: Vec<Dense>,
    /// `[n]`.
    pub input_mean: Vec<f32>,
    /// `[n]`, all > 0.
    pub input_std: Vec<f32>,
    /// `[m]`.
    pub output_mean: Vec<f32>,
    /// `[m]`, all > 0.
    pub output_std: Vec<f32>,
    /// `[J]` mm.
    pub reference_bone_lengths_mm: Vec<f32>,
    /// Topology name (must match the fuser's).
    pub topology: String,
    /// Number of joints J.
    pub joints: usize,
    /// Camera ids of the rig it was trained for, in rig order (K of them).
    pub camera_ids: Vec<u32>,
    /// Free JSON text on how it was trained ("{}" when unknown).
    pub training: String,
    /// What the network's output is added to ([`OutputOffset::None`] for the paper's network).
    pub output_offset: OutputOffset,
    /// A residual network's trust region: the most (mm, normalised space) its correction may move a
    /// joint from the offset; a longer correction is shortened to this length, its direction kept.
    /// `None`: no limit (and always for a direct model).
    pub max_correction_mm: Option<f32>,
    /// The rigs it was trained on: per rig, each camera's `world_from_camera` (row-major 4×4, mm).
    /// Its inputs are in the world frame of such a rig, so [`FusionModel::check_rig`] refuses a rig
    /// none of them is. Empty: not recorded (files written before it was; not checked).
    pub trained_rigs: Vec<Vec<[f64; 16]>>,
    /// `Some`: the network is fed in the body's frame ([`crate::body_frame`]) and is geometry-free
    /// (any rig of this many cameras and this topology); `None`: in the world's orientation, bound
    /// to its training rigs.
    pub body_frame: Option<BodyFrameJoints>,
}

/// How far a camera may be turned (degrees) and moved (mm) from where a model's training rig had it
/// and still be that rig: well above what recalibrating the same rig changes (≤ 1°, ≤ 20 mm,
/// docs/calibration.md), well below what a network whose inputs are in the rig's world frame
/// tolerates (a view from another side, another world frame).
pub const RIG_TOLERANCE_DEG: f64 = 10.0;
/// See [`RIG_TOLERANCE_DEG`].
pub const RIG_TOLERANCE_MM: f64 = 300.0;

/// A loaded fusion model: the parts as stored, and the network with the standardisation folded in.
#[derive(Debug, Clone, PartialEq)]
pub struct FusionModel {
    parts: ModelParts,
    network: Mlp,
}

/// The buffers a model's forward pass reuses from call to call (any size: they grow as needed).
#[derive(Debug, Clone, Default)]
pub struct ForwardScratch {
    network: [Vec<f32>; 2],
    /// A body-frame model's turned input `[frames * n]` and its rotations.
    turned: Vec<f32>,
    rotations: Vec<[f32; 9]>,
}

impl FusionModel {
    /// Validate parts and build the model.
    pub fn from_parts(parts: ModelParts) -> Result<Self, ModelError> {
        validate(&parts)?;
        let network = Mlp::new(fold_standardisation(&parts));
        Ok(Self { parts, network })
    }

    /// The parts as stored in the file.
    pub fn parts(&self) -> &ModelParts {
        &self.parts
    }

    /// The network, standardisation folded in: raw features in, the network's output out (the
    /// normalised skeleton in mm for a direct model, a correction to [`Self::output_offset`] for a
    /// residual one). [`Self::forward`] is the whole model.
    pub fn network(&self) -> &Mlp {
        &self.network
    }

    /// What the network's output is added to.
    pub fn output_offset(&self) -> &OutputOffset {
        &self.parts.output_offset
    }

    /// A residual model's offset alone: this model with its network's output layer zeroed, so every
    /// correction is 0 and the model outputs the hand-made fusion it would correct, through the same
    /// pipeline (features, root, rebuild). Compared with the model, it shows what the network learned.
    /// `None` for a direct model, which has no offset.
    pub fn offset_only(&self) -> Option<FusionModel> {
        if self.parts.output_offset == OutputOffset::None {
            return None;
        }
        let mut parts = self.parts.clone();
        let last = parts.layers.last_mut()?;
        last.weight.fill(0.0);
        last.bias.fill(0.0);
        parts.output_mean.fill(0.0);
        FusionModel::from_parts(parts).ok()
    }

    /// The model on one frame: features `[n]` ([`crate::features`] layout) → fused normalised
    /// skeleton `[m]` (mm, root at the origin). For a model whose offset the fuser computes
    /// ([`OutputOffset::world_fuser`]) this is its corrections alone: use [`Self::forward_with`].
    pub fn forward(&self, input: &[f32], output: &mut [f32], scratch: &mut ForwardScratch) {
        self.forward_with(input, None, output, scratch);
    }

    /// [`Self::forward`] with the world offset `[m]` ([`crate::world_fusion`]: the fused normalised
    /// skeleton of [`OutputOffset::world_fuser`]) where the model needs one; its finite values are
    /// added after the corrections are limited. Ignored by the other offsets.
    pub fn forward_with(&self, input: &[f32], world_offset: Option<&[f32]>, output: &mut [f32], scratch: &mut ForwardScratch) {
        match &self.parts.body_frame {
            None => self.network.forward(input, output, &mut scratch.network),
            Some(body) => self.network_in_body_frame(body, input, 1, output, scratch),
        }
        self.finish(input, 1, world_offset, output);
    }

    /// The model on `frames` frames: `[frames * n]` → `[frames * m]` (see [`Self::forward`]).
    pub fn forward_batch(&self, input: &[f32], frames: usize, output: &mut [f32], scratch: &mut ForwardScratch) {
        self.forward_batch_with(input, frames, None, output, scratch);
    }

    /// [`Self::forward_batch`] with the frames' world offsets `[frames * m]` (see [`Self::forward_with`]).
    pub fn forward_batch_with(&self, input: &[f32], frames: usize, world_offset: Option<&[f32]>, output: &mut [f32], scratch: &mut ForwardScratch) {
        match &self.parts.body_frame {
            None => self.network.forward_batch(input, frames, output, &mut scratch.network),
            Some(body) => self.network_in_body_frame(body, input, frames, output, scratch),
        }
        self.finish(input, frames, world_offset, output);
    }

    /// The network of a body-frame model: each frame's input turned into its body frame, the
    /// network, its output turned back into the world.
    fn network_in_body_frame(&self, b: &BodyFrameJoints, input: &[f32], frames: usize, output: &mut [f32], scratch: &mut ForwardScratch) {
        let (n, m, j) = (self.network.inputs(), self.network.outputs(), self.parts.joints);
        let ForwardScratch { network, turned, rotations } = scratch;
        turned.resize(frames * n, 0.0);
        rotations.clear();
        for (x, t) in input[..frames * n].chunks_exact(n).zip(turned.chunks_exact_mut(n)) {
            let r = b.body_from_world(x, j);
            body_frame::rotate_input(&r, x, t);
            rotations.push(r);
        }
        self.network.forward_batch(turned, frames, output, network);
        for (r, y) in rotations.iter().zip(output[..frames * m].chunks_exact_mut(m)) {
            body_frame::rotate_points_back(r, y);
        }
    }

    /// Whether the model serves any rig of its number of cameras and its topology: its network is
    /// fed in the body frame ([`crate::body_frame`]), so neither camera ids nor their poses matter.
    pub fn geometry_free(&self) -> bool {
        self.parts.body_frame.is_some()
    }

    /// From the network's output to the model's: limit the corrections, add the offset.
    fn finish(&self, input: &[f32], frames: usize, world_offset: Option<&[f32]>, output: &mut [f32]) {
        if let Some(limit) = self.parts.max_correction_mm {
            limit_corrections(output, limit);
        }
        self.parts.output_offset.add_to(input, frames, self.parts.joints, output);
        if let (Some(offset), Some(_)) = (world_offset, self.parts.output_offset.world_fuser()) {
            for (o, &v) in output.iter_mut().zip(offset) {
                if v.is_finite() {
                    *o += v;
                }
            }
        }
    }

    /// Number of cameras K the model takes.
    pub fn cameras(&self) -> usize {
        self.parts.camera_ids.len()
    }

    /// Refuse the model unless it was made for this topology and these camera ids (rig order; a
    /// geometry-free model takes any ids, as many as it was made for).
    pub fn check_fits(&self, topology: &Topology, camera_ids: &[u32]) -> Result<(), ModelError> {
        let p = &self.parts;
        if p.topology != topology.name() || p.joints != topology.num_joints() {
            return Err(ModelError::Mismatch(format!(
                "model is for topology {} ({} joints), the fuser uses {} ({} joints)",
                p.topology,
                p.joints,
                topology.name(),
                topology.num_joints()
            )));
        }
        if p.camera_ids.len() != camera_ids.len() {
            return Err(ModelError::Mismatch(format!(
                "model was trained for a {}-camera rig {:?}, the rig has {} cameras {:?}",
                p.camera_ids.len(),
                p.camera_ids,
                camera_ids.len(),
                camera_ids
            )));
        }
        if let Some(b) = &p.body_frame {
            let want = BodyFrameJoints::of(topology).map_err(ModelError::Mismatch)?;
            if *b != want {
                return Err(ModelError::Mismatch(format!("model's body frame joints {b:?} are not topology {}'s {want:?}", topology.name())));
            }
        } else if p.camera_ids != camera_ids {
            return Err(ModelError::Mismatch(format!(
                "model was trained for cameras {:?} (in this order), the rig has {:?}",
                p.camera_ids, camera_ids
            )));
        }
        // Every bone of the normalised space has a length (the rebuild would fold a limb onto its parent).
        if let Some(&(_, joint)) = topology.bones().iter().find(|&&(_, joint)| p.reference_bone_lengths_mm[joint] <= 0.0) {
            return Err(tensor_err(
                "reference_bone_lengths_mm",
                "a length > 0 mm for every bone".into(),
                format!("{} mm for the bone to {} (joint {joint})", p.reference_bone_lengths_mm[joint], topology.names()[joint]),
            ));
        }
        Ok(())
    }

    /// How many different rigs the model was trained on: its training rigs grouped by "the same
    /// rig" (every camera within [`RIG_TOLERANCE_DEG`] and [`RIG_TOLERANCE_MM`] of the group's
    /// first), so that sets of one rig, each calibrated on its own, count once.
    pub fn distinct_trained_rigs(&self) -> usize {
        let same = |a: &Vec<[f64; 16]>, b: &Vec<[f64; 16]>| {
            a.len() == b.len()
                && a.iter().zip(b).all(|(x, y)| {
                    let (deg, mm) = pose_difference(x, &nalgebra::Matrix4::from_row_slice(y));
                    deg <= RIG_TOLERANCE_DEG && mm <= RIG_TOLERANCE_MM
                })
        };
        let mut firsts: Vec<&Vec<[f64; 16]>> = Vec::new();
        for rig in &self.parts.trained_rigs {
            if !firsts.iter().any(|f| same(f, rig)) {
                firsts.push(rig);
            }
        }
        firsts.len()
    }

    /// Refuse the model unless the rig's cameras (`world_from_camera`, rig order) are where one of
    /// its training rigs had them, within [`RIG_TOLERANCE_DEG`] and [`RIG_TOLERANCE_MM`]; a model
    /// that recorded no rig, or a geometry-free one ([`Self::geometry_free`]), is not checked.
    pub fn check_rig(&self, world_from_camera: &[RigidTransform]) -> Result<(), ModelError> {
        let rigs = &self.parts.trained_rigs;
        if rigs.is_empty() || self.geometry_free() {
            return Ok(());
        }
        // How far a camera is from its place, in tolerances (1 = at the edge of both).
        let score = |&(_, deg, mm): &(usize, f64, f64)| deg / RIG_TOLERANCE_DEG + mm / RIG_TOLERANCE_MM;
        // Per trained rig of this many cameras, the camera farthest from its place there: (camera, degrees, mm).
        let worst = |rig: &Vec<[f64; 16]>| -> Option<(usize, f64, f64)> {
            if rig.len() != world_from_camera.len() {
                return None;
            }
            rig.iter()
                .zip(world_from_camera)
                .enumerate()
                .map(|(k, (trained, now))| {
                    let (deg, mm) = pose_difference(trained, &now.to_matrix4());
                    (k, deg, mm)
                })
                .max_by(|a, b| score(a).total_cmp(&score(b)))
        };
        let diffs: Vec<(usize, f64, f64)> = rigs.iter().filter_map(worst).collect();
        if diffs.iter().any(|&(_, deg, mm)| deg <= RIG_TOLERANCE_DEG && mm <= RIG_TOLERANCE_MM) {
            return Ok(());
        }
        let nearest = diffs.iter().copied().min_by(|a, b| score(a).total_cmp(&score(b)));
        Err(ModelError::Mismatch(match nearest {
            Some((k, deg, mm)) => format!(
                "model was trained on {} rig(s) ({} calibration(s)) and this rig is none of them: camera {} (index {k}) is turned {deg:.1}° and moved {mm:.0} mm from where the nearest one had it (the same rig is within {RIG_TOLERANCE_DEG}° and {RIG_TOLERANCE_MM} mm); train a model for this rig, or fuse with \"robust\"",
                self.distinct_trained_rigs(),
                rigs.len(),
                self.parts.camera_ids.get(k).copied().unwrap_or(0),
            ),
            None => format!("model was trained on rigs of {:?} cameras, this rig has {}", rigs.iter().map(Vec::len).collect::<Vec<_>>(), world_from_camera.len()),
        }))
    }

    /// Parse a model file's bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ModelError> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| ModelError::Container(e.to_string()))?;
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| ModelError::Container(e.to_string()))?;
        let empty = HashMap::new();
        let meta = header.metadata().as_ref().unwrap_or(&empty);
        let key = |k: &str| -> Result<&String, ModelError> {
            meta.get(k).ok_or_else(|| ModelError::Metadata { key: k.into(), expected: "a value".into(), got: "nothing".into() })
        };
        if key("format")? != FORMAT {
            return Err(ModelError::Metadata { key: "format".into(), expected: FORMAT.into(), got: key("format")?.clone() });
        }
        let version = key("format_version")?;
        if version.parse::<u32>().ok() != Some(FORMAT_VERSION) {
            return Err(ModelError::Version { got: version.clone() });
        }
        expect_meta(meta, "feature_layout", features::LAYOUT)?;
        expect_meta(meta, "hidden_activation", "sigmoid")?;
        expect_meta(meta, "output_activation", "linear")?;
        let joints = parse_meta::<usize>(meta, "joints")?;
        let cameras = parse_meta::<usize>(meta, "cameras")?;
        let camera_ids: Vec<u32> = serde_json::from_str(key("camera_ids")?).map_err(|e| ModelError::Metadata {
            key: "camera_ids".into(),
            expected: "a JSON list of non-negative integers".into(),
            got: format!("{:?} ({e})", key("camera_ids").map(String::as_str).unwrap_or("")),
        })?;
        if camera_ids.len() != cameras {
            return Err(ModelError::Metadata {
                key: "camera_ids".into(),
                expected: format!("{cameras} ids (metadata \"cameras\")"),
                got: format!("{camera_ids:?}"),
            });
        }
        let output_offset = match meta.get("output_offset").map(String::as_str) {
            None | Some(offset::NONE) => OutputOffset::None,
            Some(name) if offset::NAMES.contains(&name) => {
                let (w, _) = read_tensor(&st, "offset_level_weights", 1)?;
                let robust = match name {
                    offset::VIEWS_ROBUST | offset::WORLD_ROBUST => {
                        Some((parse_meta::<f32>(meta, "offset_inlier_distance_mm")?, parse_meta::<usize>(meta, "offset_iterations")?))
                    }
                    _ => None,
                };
                OutputOffset::from_settings(name, Some(&w), robust).map_err(|expected| ModelError::Metadata {
                    key: "offset_level_weights, offset_inlier_distance_mm, offset_iterations".into(),
                    expected,
                    got: format!("{w:?}, {robust:?}"),
                })?
            }
            Some(other) => {
                return Err(ModelError::Metadata {
                    key: "output_offset".into(),
                    expected: format!("one of {:?} (a newer skelfuse may know more)", offset::NAMES),
                    got: format!("{other:?}"),
                })
            }
        };
        let max_correction_mm = match meta.get("max_correction_mm") {
            None => None,
            Some(_) => Some(parse_meta::<f32>(meta, "max_correction_mm")?),
        };
        let body_frame = match meta.get("input_frame").map(String::as_str) {
            None | Some(body_frame::WORLD_FRAME) => None,
            Some(body_frame::BODY_FRAME) => {
                let text = key("body_frame_joints")?;
                let joints: HashMap<String, Vec<usize>> = serde_json::from_str(text).map_err(|e| ModelError::Metadata {
                    key: "body_frame_joints".into(),
                    expected: "a JSON object {\"up\": [..], \"left\": [..], \"right\": [..]} of joint indices".into(),
                    got: format!("{:?} ({e})", text.chars().take(80).collect::<String>()),
                })?;
                let list = |k: &str| joints.get(k).cloned().unwrap_or_default();
                Some(BodyFrameJoints { up: list("up"), left: list("left"), right: list("right") })
            }
            Some(other) => {
                return Err(ModelError::Metadata {
                    key: "input_frame".into(),
                    expected: format!("{:?} or {:?} (a newer skelfuse may know more)", body_frame::WORLD_FRAME, body_frame::BODY_FRAME),
                    got: format!("{other:?}"),
                })
            }
        };
        let mut layers = Vec::new();
        while st.names().iter().any(|n| *n == format!("layers.{}.weight", layers.len())) {
            let i = layers.len();
            let (weight, shape) = read_tensor(&st, &format!("layers.{i}.weight"), 2)?;
            let (bias, _) = read_tensor(&st, &format!("layers.{i}.bias"), 1)?;
            layers.push(Dense { weight, bias, inputs: shape[1], outputs: shape[0] });
        }
        let parts = ModelParts {
            layers,
            input_mean: read_tensor(&st, "input_mean", 1)?.0,
            input_std: read_tensor(&st, "input_std", 1)?.0,
            output_mean: read_tensor(&st, "output_mean", 1)?.0,
            output_std: read_tensor(&st, "output_std", 1)?.0,
            reference_bone_lengths_mm: read_tensor(&st, "reference_bone_lengths_mm", 1)?.0,
            topology: key("topology")?.clone(),
            joints,
            camera_ids,
            training: meta.get("training").cloned().unwrap_or_else(|| "{}".into()),
            output_offset,
            max_correction_mm,
            trained_rigs: match meta.get("trained_rigs") {
                None => Vec::new(),
                Some(text) => serde_json::from_str::<Vec<Vec<Vec<f64>>>>(text)
                    .ok()
                    .and_then(|rigs| rigs.into_iter().map(|rig| rig.into_iter().map(|m| <[f64; 16]>::try_from(m).ok()).collect::<Option<Vec<_>>>()).collect::<Option<Vec<_>>>())
                    .ok_or_else(|| ModelError::Metadata {
                        key: "trained_rigs".into(),
                        expected: "a JSON list of rigs, each a list of 16-value row-major world_from_camera matrices".into(),
                        got: text.chars().take(80).collect(),
                    })?,
            },
            body_frame,
        };
        Self::from_parts(parts)
    }

    /// Serialise to safetensors bytes (the layout in the module docs).
    pub fn to_bytes(&self) -> Result<Vec<u8>, ModelError> {
        let p = &self.parts;
        let mut tensors: Vec<(String, Vec<u8>, Vec<usize>)> = Vec::new();
        for (i, l) in p.layers.iter().enumerate() {
            tensors.push((format!("layers.{i}.weight"), le_bytes(&l.weight), vec![l.outputs, l.inputs]));
            tensors.push((format!("layers.{i}.bias"), le_bytes(&l.bias), vec![l.outputs]));
        }
        for (name, v) in [
            ("input_mean", &p.input_mean),
            ("input_std", &p.input_std),
            ("output_mean", &p.output_mean),
            ("output_std", &p.output_std),
            ("reference_bone_lengths_mm", &p.reference_bone_lengths_mm),
        ] {
            tensors.push((name.into(), le_bytes(v), vec![v.len()]));
        }
        let (offset_level_weights, offset_robust) = p.output_offset.settings();
        if let Some(w) = offset_level_weights {
            tensors.push(("offset_level_weights".into(), le_bytes(&w), vec![w.len()]));
        }
        let views = tensors
            .iter()
            .map(|(n, b, s)| {
                TensorView::new(Dtype::F32, s.clone(), b).map(|v| (n.clone(), v)).map_err(|e| ModelError::Container(e.to_string()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let ids = serde_json::to_string(&p.camera_ids).map_err(|e| ModelError::Container(e.to_string()))?;
        let mut meta: HashMap<String, String> = [
            ("format", FORMAT.to_string()),
            ("format_version", FORMAT_VERSION.to_string()),
            ("topology", p.topology.clone()),
            ("joints", p.joints.to_string()),
            ("cameras", p.camera_ids.len().to_string()),
            ("camera_ids", ids),
            ("feature_layout", features::LAYOUT.to_string()),
            ("hidden_activation", "sigmoid".to_string()),
            ("output_activation", "linear".to_string()),
            ("training", p.training.clone()),
            ("output_offset", p.output_offset.name().to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        if let Some(limit) = p.max_correction_mm {
            meta.insert("max_correction_mm".into(), limit.to_string());
        }
        if !p.trained_rigs.is_empty() {
            meta.insert("trained_rigs".into(), serde_json::to_string(&p.trained_rigs).map_err(|e| ModelError::Container(e.to_string()))?);
        }
        if let Some(b) = &p.body_frame {
            meta.insert("input_frame".into(), body_frame::BODY_FRAME.into());
            let joints = serde_json::json!({"up": b.up, "left": b.left, "right": b.right});
            meta.insert("body_frame_joints".into(), joints.to_string());
        }
        if let Some((inlier_distance_mm, iterations)) = offset_robust {
            meta.insert("offset_inlier_distance_mm".into(), inlier_distance_mm.to_string());
            meta.insert("offset_iterations".into(), iterations.to_string());
        }
        safetensors::serialize(views, Some(meta)).map_err(|e| ModelError::Container(e.to_string()))
    }
}

/// The rotation angle (degrees) and translation distance (mm) between a row-major 4×4 pose and another.
fn pose_difference(a: &[f64; 16], b: &nalgebra::Matrix4<f64>) -> (f64, f64) {
    let ra = nalgebra::Matrix3::from_fn(|r, c| a[4 * r + c]);
    let rb = b.fixed_view::<3, 3>(0, 0).into_owned();
    let cos = (((ra.transpose() * rb).trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    let moved = ((a[3] - b[(0, 3)]).powi(2) + (a[7] - b[(1, 3)]).powi(2) + (a[11] - b[(2, 3)]).powi(2)).sqrt();
    (cos.acos().to_degrees(), moved)
}

fn le_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn expect_meta(meta: &HashMap<String, String>, key: &str, expected: &str) -> Result<(), ModelError> {
    match meta.get(key) {
        Some(v) if v == expected => Ok(()),
        other => Err(ModelError::Metadata {
            key: key.into(),
            expected: format!("{expected:?}"),
            got: other.map_or("nothing".into(), |v| format!("{v:?}")),
        }),
    }
}

fn parse_meta<T: std::str::FromStr>(meta: &HashMap<String, String>, key: &str) -> Result<T, ModelError> {
    let v = meta.get(key);
    v.and_then(|s| s.parse().ok()).ok_or_else(|| ModelError::Metadata {
        key: key.into(),
        expected: "a non-negative integer".into(),
        got: v.map_or("nothing".into(), |s| format!("{s:?}")),
    })
}

fn read_tensor(st: &SafeTensors<'_>, name: &str, rank: usize) -> Result<(Vec<f32>, Vec<usize>), ModelError> {
    let t = st.tensor(name).map_err(|_| ModelError::Tensor {
        name: name.into(),
        expected: format!("an f32 tensor of rank {rank}"),
        got: "nothing".into(),
    })?;
    if t.dtype() != Dtype::F32 || t.shape().len() != rank {
        return Err(ModelError::Tensor {
            name: name.into(),
            expected: format!("an f32 tensor of rank {rank}"),
            got: format!("{:?} of shape {:?}", t.dtype(), t.shape()),
        });
    }
    let values: Vec<f32> = t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    Ok((values, t.shape().to_vec()))
}

/// Shorten every joint's correction (`corrections` `[.. * 3]`, mm) longer than `limit_mm` to that
/// length, keeping its direction.
fn limit_corrections(corrections: &mut [f32], limit_mm: f32) {
    let (joints, _) = corrections.as_chunks_mut::<3>();
    for c in joints {
        let length = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        // A select and a multiply by 1 for the short ones (the same bits): whether a correction is
        // over the limit is a coin toss the branch mispredicted.
        let scale = if length > limit_mm { limit_mm / length } else { 1.0 };
        *c = [c[0] * scale, c[1] * scale, c[2] * scale];
    }
}

fn tensor_err(name: &str, expected: String, got: String) -> ModelError {
    ModelError::Tensor { name: name.into(), expected, got }
}

fn validate(p: &ModelParts) -> Result<(), ModelError> {
    let (k, j) = (p.camera_ids.len(), p.joints);
    if let Some(bad) = p.trained_rigs.iter().find(|rig| rig.len() != k || rig.iter().flatten().any(|v| !v.is_finite())) {
        return Err(ModelError::Metadata {
            key: "trained_rigs".into(),
            expected: format!("{k} finite world_from_camera matrices per rig (one per camera)"),
            got: format!("a rig of {} matrices", bad.len()),
        });
    }
    let (n, m) = (features::input_width(k, j), features::output_width(j));
    if let Some(b) = &p.body_frame {
        b.check(j).map_err(|expected| ModelError::Metadata { key: "body_frame_joints".into(), expected, got: "other indices".into() })?;
    }
    if let Some(limit) = p.max_correction_mm {
        if p.output_offset == OutputOffset::None || !(limit.is_finite() && limit > 0.0) {
            return Err(ModelError::Metadata {
                key: "max_correction_mm".into(),
                expected: "a limit > 0 mm, on a residual model only".into(),
                got: format!("{limit} on output offset {:?}", p.output_offset.name()),
            });
        }
    }
    let (level_weights, robust) = p.output_offset.settings();
    OutputOffset::from_settings(p.output_offset.name(), level_weights.as_ref().map(|w| &w[..]), robust)
        .map_err(|expected| tensor_err("offset_level_weights", expected, format!("{:?}", p.output_offset)))?;
    if p.layers.is_empty() {
        return Err(tensor_err("layers.0.weight", "at least one layer".into(), "none".into()));
    }
    let mut width = n;
    for (i, l) in p.layers.iter().enumerate() {
        if l.inputs != width || l.weight.len() != l.inputs * l.outputs || l.bias.len() != l.outputs || l.outputs == 0 {
            return Err(tensor_err(
                &format!("layers.{i}"),
                format!("weight [out, {width}] and bias [out] (the input is {k} cameras x {j} joints x 4 = {n})"),
                format!("weight [{}, {}] with {} values and bias of {}", l.outputs, l.inputs, l.weight.len(), l.bias.len()),
            ));
        }
        if l.weight.iter().chain(&l.bias).any(|v| !v.is_finite()) {
            return Err(tensor_err(&format!("layers.{i}"), "finite values".into(), "NaN or inf".into()));
        }
        width = l.outputs;
    }
    if width != m {
        return Err(tensor_err("output layer", format!("{m} outputs ({j} joints x 3)"), format!("{width}")));
    }
    for (name, v, len, positive) in [
        ("input_mean", &p.input_mean, n, false),
        ("input_std", &p.input_std, n, true),
        ("output_mean", &p.output_mean, m, false),
        ("output_std", &p.output_std, m, true),
        ("reference_bone_lengths_mm", &p.reference_bone_lengths_mm, j, false),
    ] {
        if v.len() != len {
            return Err(tensor_err(name, format!("{len} values"), format!("{}", v.len())));
        }
        if v.iter().any(|x| !x.is_finite() || (positive && *x <= 0.0)) {
            let want = if positive { "finite values > 0" } else { "finite values" };
            return Err(tensor_err(name, want.into(), "a NaN, inf or non-positive value".into()));
        }
    }
    Ok(())
}

/// Fold `(x − μ)/σ` into the first layer and `o·σ' + μ'` into the last (both computed in f64).
fn fold_standardisation(p: &ModelParts) -> Vec<Dense> {
    let mut layers = p.layers.clone();
    let first = &mut layers[0];
    for o in 0..first.outputs {
        let row = &mut first.weight[o * first.inputs..(o + 1) * first.inputs];
        let mut shift = 0.0f64;
        for (i, w) in row.iter_mut().enumerate() {
            let scaled = f64::from(*w) / f64::from(p.input_std[i]);
            shift += scaled * f64::from(p.input_mean[i]);
            *w = scaled as f32;
        }
        first.bias[o] = (f64::from(first.bias[o]) - shift) as f32;
    }
    let last_index = layers.len() - 1;
    let last = &mut layers[last_index];
    for o in 0..last.outputs {
        let s = f64::from(p.output_std[o]);
        for w in &mut last.weight[o * last.inputs..(o + 1) * last.inputs] {
            *w = (f64::from(*w) * s) as f32;
        }
        last.bias[o] = (f64::from(last.bias[o]) * s + f64::from(p.output_mean[o])) as f32;
    }
    layers
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    pub(crate) fn tiny_parts(k: usize, j: usize) -> ModelParts {
        let n = features::input_width(k, j);
        let m = features::output_width(j);
        let h = 7;
        let ramp = |len: usize, s: f32| (0..len).map(|i| ((i as f32) * 0.37 * s).sin() * 0.3).collect::<Vec<f32>>();
        ModelParts {
            layers: vec![
                Dense { weight: ramp(h * n, 1.0), bias: ramp(h, 2.0), inputs: n, outputs: h },
                Dense { weight: ramp(m * h, 3.0), bias: ramp(m, 4.0), inputs: h, outputs: m },
            ],
            input_mean: ramp(n, 5.0),
            input_std: vec![2.0; n],
            output_mean: ramp(m, 6.0),
            output_std: vec![50.0; m],
            reference_bone_lengths_mm: vec![100.0; j],
            topology: "kinect_v2_25".into(),
            joints: j,
            camera_ids: (0..k as u32).collect(),
            training: "{\"epochs\": 1}".into(),
            output_offset: OutputOffset::None,
            max_correction_mm: None,
            trained_rigs: Vec::new(),
            body_frame: None,
        }
    }

    /// A camera turned `deg` about y and moved `mm` along x from the identity, row-major.
    fn pose(deg: f64, mm: f64) -> [f64; 16] {
        let (c, s) = (deg.to_radians().cos(), deg.to_radians().sin());
        [c, 0.0, s, mm, 0.0, 1.0, 0.0, 0.0, -s, 0.0, c, 0.0, 0.0, 0.0, 0.0, 1.0]
    }

    fn rig(poses: &[[f64; 16]]) -> Vec<RigidTransform> {
        poses.iter().map(|m| RigidTransform::from_row_major(m).unwrap()).collect()
    }

    #[test]
    fn a_model_refuses_a_rig_none_of_its_training_rigs_is() {
        let trained = vec![pose(0.0, 0.0), pose(90.0, 2000.0)];
        let other = vec![pose(0.0, 0.0), pose(-40.0, -1400.0)];
        let model = FusionModel::from_parts(ModelParts { trained_rigs: vec![trained.clone(), other.clone()], ..tiny_parts(2, 25) }).unwrap();
        // Each training rig, and either recalibrated a little: accepted.
        for poses in [&trained, &other] {
            assert!(model.check_rig(&rig(poses)).is_ok());
        }
        assert!(model.check_rig(&rig(&[pose(2.0, 15.0), pose(91.0, 2050.0)])).is_ok());
        // A camera turned or moved too far from both: refused, naming it and by how much.
        for (poses, deg, mm) in [([pose(0.0, 0.0), pose(75.0, 2000.0)], "15.0°", "0 mm"), ([pose(0.0, 0.0), pose(90.0, 2400.0)], "0.0°", "400 mm")] {
            let e = model.check_rig(&rig(&poses)).unwrap_err().to_string();
            assert!(e.contains("trained on 2 rig(s) (2 calibration(s))") && e.contains("camera 1 (index 1)") && e.contains(deg) && e.contains(mm), "{e}");
        }
        // Sets of one rig calibrated apart (a few degrees and mm between them) count as one rig.
        let sets = vec![trained.clone(), vec![pose(1.0, 5.0), pose(89.0, 2010.0)], other.clone()];
        let counted = FusionModel::from_parts(ModelParts { trained_rigs: sets, ..tiny_parts(2, 25) }).unwrap();
        assert_eq!(counted.distinct_trained_rigs(), 2);
        // A model that recorded no rig is not checked.
        let unchecked = FusionModel::from_parts(tiny_parts(2, 25)).unwrap();
        assert!(unchecked.check_rig(&rig(&[pose(0.0, 0.0), pose(75.0, 9000.0)])).is_ok());
        // The rigs go through the file, and a rig of the wrong size is refused.
        let back = FusionModel::from_bytes(&model.to_bytes().unwrap()).unwrap();
        assert_eq!(back.parts().trained_rigs, model.parts().trained_rigs);
        assert!(FusionModel::from_parts(ModelParts { trained_rigs: vec![vec![pose(0.0, 0.0)]], ..tiny_parts(2, 25) }).is_err());
    }

    /// `tiny_parts` fed in the body frame of Kinect v2's topology.
    fn body_parts(k: usize) -> ModelParts {
        let t = Topology::kinect_v2_25();
        ModelParts { body_frame: Some(BodyFrameJoints::of(&t).unwrap()), ..tiny_parts(k, t.num_joints()) }
    }

    #[test]
    fn a_body_frame_model_is_geometry_free_and_round_trips() {
        let t = Topology::kinect_v2_25();
        let trained = vec![pose(0.0, 0.0), pose(90.0, 2000.0)];
        let model = FusionModel::from_parts(ModelParts { trained_rigs: vec![trained], ..body_parts(2) }).unwrap();
        assert!(model.geometry_free());
        // Any rig of as many cameras, any ids: taken.
        assert!(model.check_rig(&rig(&[pose(0.0, 0.0), pose(-40.0, -1400.0)])).is_ok());
        assert!(model.check_fits(&t, &[7, 3]).is_ok());
        assert!(model.check_fits(&t, &[7, 3, 4]).unwrap_err().to_string().contains("2-camera"));
        let back = FusionModel::from_bytes(&model.to_bytes().unwrap()).unwrap();
        assert_eq!(back, model);
        // A world-frame model is not.
        let world = FusionModel::from_parts(tiny_parts(2, 25)).unwrap();
        assert!(!world.geometry_free() && world.check_fits(&t, &[7, 3]).is_err());
        // Joints that are not the topology's body frame, or out of range: refused.
        let mut other = body_parts(2);
        other.body_frame.as_mut().unwrap().up.pop();
        let e = FusionModel::from_parts(other).unwrap().check_fits(&t, &[0, 1]).unwrap_err().to_string();
        assert!(e.contains("body frame joints"), "{e}");
        let mut bad = body_parts(2);
        bad.body_frame.as_mut().unwrap().left.push(99);
        assert!(FusionModel::from_parts(bad).unwrap_err().to_string().contains("body_frame_joints"));
    }

    #[test]
    fn a_body_frame_model_turns_its_input_and_output() {
        // The model's output on the views of a turned world is its output turned.
        let model = FusionModel::from_parts(body_parts(2)).unwrap();
        let t = Topology::kinect_v2_25();
        let (j, n) = (t.num_joints(), features::input_width(2, t.num_joints()));
        let x: Vec<f32> = (0..n).map(|i| if i % 4 == 3 { 2.0 } else { ((i as f32) * 0.61).sin() * 300.0 }).collect();
        let (c, s) = (0.6f32, 0.8f32);
        let turn = [c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c];
        let mut turned = vec![0.0; n];
        body_frame::rotate_input(&turn, &x, &mut turned);
        let mut scratch = ForwardScratch::default();
        let (mut a, mut b) = (vec![0.0; 3 * j], vec![0.0; 3 * j]);
        model.forward(&x, &mut a, &mut scratch);
        model.forward(&turned, &mut b, &mut scratch);
        let transposed = [turn[0], turn[3], turn[6], turn[1], turn[4], turn[7], turn[2], turn[5], turn[8]];
        body_frame::rotate_points_back(&transposed, &mut a);
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-2 * (1.0 + p.abs()), "{p} vs {q}");
        }
        // The batch path gives the same frames.
        let mut batch = vec![0.0; 6 * j];
        model.forward_batch(&[x.clone(), turned.clone()].concat(), 2, &mut batch, &mut scratch);
        for (p, q) in batch[3 * j..].iter().zip(&b) {
            assert!((p - q).abs() < 1e-3 * (1.0 + p.abs()), "{p} vs {q}");
        }
        // An unknown frame in a file is refused by name.
        let mut bytes = model.to_bytes().unwrap();
        let at = bytes.windows(9).position(|w| w == b"\"body_v1\"").unwrap();
        bytes[at + 7] = b'9';
        let e = FusionModel::from_bytes(&bytes).unwrap_err().to_string();
        assert!(e.contains("input_frame"), "{e}");
    }

    #[test]
    fn round_trip_bytes() {
        let m = FusionModel::from_parts(tiny_parts(2, 25)).unwrap();
        let bytes = m.to_bytes().unwrap();
        let back = FusionModel::from_bytes(&bytes).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn folding_matches_explicit_standardisation() {
        let parts = tiny_parts(2, 25);
        let m = FusionModel::from_parts(parts.clone()).unwrap();
        let n = features::input_width(2, 25);
        let x: Vec<f32> = (0..n).map(|i| (i as f32 * 0.1).cos() * 3.0).collect();
        let standardised: Vec<f32> = x.iter().zip(&parts.input_mean).zip(&parts.input_std).map(|((v, mu), s)| (v - mu) / s).collect();
        let raw = Mlp::new(parts.layers.clone());
        let mut scratch = [Vec::new(), Vec::new()];
        let mut o_raw = vec![0.0; 75];
        raw.forward(&standardised, &mut o_raw, &mut scratch);
        let mut o = vec![0.0; 75];
        m.network().forward(&x, &mut o, &mut scratch);
        for i in 0..75 {
            let want = o_raw[i] * parts.output_std[i] + parts.output_mean[i];
            assert!((o[i] - want).abs() < 1e-3 * (1.0 + want.abs()), "{i}: {} vs {want}", o[i]);
        }
    }

    #[test]
    fn residual_models_add_their_offset_and_round_trip() {
        let base = tiny_parts(2, 25);
        let direct = FusionModel::from_parts(base.clone()).unwrap();
        let n = features::input_width(2, 25);
        let x: Vec<f32> = (0..n).map(|i| if i % 4 == 3 { (i / 4 % 4) as f32 } else { (i as f32 * 0.3).sin() * 90.0 }).collect();
        let offsets = [
            OutputOffset::ViewsLevelMean { level_weights: [0.0, 0.05, 1.0, 1.0] },
            OutputOffset::from_settings(offset::VIEWS_ROBUST, Some(&[0.0, 0.25, 0.6, 1.0]), Some((100.0, 4))).unwrap(),
        ];
        for output_offset in offsets {
            let parts = ModelParts { output_offset, ..base.clone() };
            let residual = FusionModel::from_parts(parts.clone()).unwrap();
            let back = FusionModel::from_bytes(&residual.to_bytes().unwrap()).unwrap();
            assert_eq!(back, residual);
            let (mut a, mut b, mut offset) = (vec![0.0; 75], vec![0.0; 75], vec![0.0; 75]);
            let mut scratch = ForwardScratch::default();
            direct.forward(&x, &mut a, &mut scratch);
            residual.forward(&x, &mut b, &mut scratch);
            parts.output_offset.add_to(&x, 1, 25, &mut offset);
            assert!(offset.iter().any(|v| v.abs() > 1.0), "{output_offset:?} added nothing");
            for i in 0..75 {
                assert!((b[i] - a[i] - offset[i]).abs() < 1e-3, "{output_offset:?} {i}");
            }
            // The batch path adds it too.
            let mut batch = vec![0.0; 150];
            residual.forward_batch(&[x.clone(), x.clone()].concat(), 2, &mut batch, &mut scratch);
            assert!(batch.iter().zip(b.iter().chain(&b)).all(|(u, v)| (u - v).abs() < 1e-3));
        }
        // Bad offset settings are refused.
        let parts = ModelParts { output_offset: OutputOffset::ViewsLevelMean { level_weights: [1.0, 1.0, 1.0, 1.0] }, ..base.clone() };
        assert!(matches!(FusionModel::from_parts(parts), Err(ModelError::Tensor { .. })));
        let mut robust = OutputOffset::from_settings(offset::VIEWS_ROBUST, Some(&[0.0, 0.25, 0.6, 1.0]), Some((100.0, 4))).unwrap();
        if let OutputOffset::ViewsRobust { config } = &mut robust {
            config.inlier_distance_mm = -1.0;
        }
        assert!(FusionModel::from_parts(ModelParts { output_offset: robust, ..base }).is_err());
    }

    #[test]
    fn corrections_are_limited_in_length_not_direction() {
        let base = ModelParts { output_offset: OutputOffset::ViewsLevelMean { level_weights: [0.0, 0.05, 1.0, 1.0] }, ..tiny_parts(2, 25) };
        // The offset alone is the model with zero corrections: exactly the offset of its input.
        let model = FusionModel::from_parts(base.clone()).unwrap();
        let alone = model.offset_only().unwrap();
        let n = model.network().inputs();
        let x: Vec<f32> = (0..n).map(|i| if i % 4 == 3 { (i % 3) as f32 } else { (i as f32 * 0.7).sin() * 300.0 }).collect();
        let (mut got, mut want) = (vec![0.0; 75], vec![0.0; 75]);
        alone.forward(&x, &mut got, &mut ForwardScratch::default());
        base.output_offset.add_to(&x, 1, 25, &mut want);
        assert_eq!(got, want);
        assert!(FusionModel::from_parts(tiny_parts(2, 25)).unwrap().offset_only().is_none(), "a direct model has no offset");
        let free = FusionModel::from_parts(base.clone()).unwrap();
        let limited = FusionModel::from_parts(ModelParts { max_correction_mm: Some(5.0), ..base.clone() }).unwrap();
        assert_eq!(FusionModel::from_bytes(&limited.to_bytes().unwrap()).unwrap(), limited);
        let n = features::input_width(2, 25);
        let x: Vec<f32> = (0..n).map(|i| if i % 4 == 3 { 2.0 } else { (i as f32 * 0.3).sin() * 90.0 }).collect();
        let (mut raw, mut a, mut b, mut offset) = (vec![0.0; 75], vec![0.0; 75], vec![0.0; 75], vec![0.0; 75]);
        free.network().forward(&x, &mut raw, &mut [Vec::new(), Vec::new()]);
        let mut scratch = ForwardScratch::default();
        free.forward(&x, &mut a, &mut scratch);
        limited.forward(&x, &mut b, &mut scratch);
        base.output_offset.add_to(&x, 1, 25, &mut offset);
        for j in 0..25 {
            let (c, l) = (&raw[3 * j..3 * j + 3], [b[3 * j] - offset[3 * j], b[3 * j + 1] - offset[3 * j + 1], b[3 * j + 2] - offset[3 * j + 2]]);
            let (nc, nl) = ((c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt(), (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt());
            assert!((nl - nc.min(5.0)).abs() < 1e-3, "joint {j}: {nl} vs {nc}");
            assert!(c.iter().zip(&l).all(|(c, l)| (c * nl - l * nc).abs() < 1e-2 * nc.max(1.0)), "joint {j} turned");
        }
        assert!(a.iter().zip(&b).any(|(a, b)| (a - b).abs() > 1.0), "nothing was limited");
        // Only a residual model takes a limit, and only a positive one.
        assert!(FusionModel::from_parts(ModelParts { max_correction_mm: Some(5.0), ..tiny_parts(2, 25) }).is_err());
        assert!(FusionModel::from_parts(ModelParts { max_correction_mm: Some(0.0), ..base }).is_err());
    }

    #[test]
    fn refuses_bad_files_and_other_rigs() {
        assert!(matches!(FusionModel::from_bytes(b"not a model"), Err(ModelError::Container(_))));
        let mut p = tiny_parts(2, 25);
        p.input_std[3] = 0.0;
        assert!(matches!(FusionModel::from_parts(p), Err(ModelError::Tensor { .. })));
        let mut p = tiny_parts(2, 25);
        p.layers[1].outputs = 74;
        assert!(FusionModel::from_parts(p).is_err());
        let m = FusionModel::from_parts(tiny_parts(2, 25)).unwrap();
        let t = Topology::kinect_v2_25();
        assert!(m.check_fits(&t, &[0, 1]).is_ok());
        let e = m.check_fits(&t, &[0, 1, 2]).unwrap_err().to_string();
        assert!(e.contains("2-camera") && e.contains("3 cameras"), "{e}");
        assert!(m.check_fits(&t, &[1, 0]).is_err());
        assert!(m.check_fits(&Topology::k4abt_32(), &[0, 1]).is_err());
        // A bone of length 0 (or less) in the normalised space is refused where the model meets its topology.
        for bad in [0.0, -100.0] {
            let mut p = tiny_parts(2, 25);
            p.reference_bone_lengths_mm[4] = bad;
            let e = FusionModel::from_parts(p).unwrap().check_fits(&t, &[0, 1]).unwrap_err().to_string();
            assert!(e.contains("reference_bone_lengths_mm") && e.contains("> 0 mm") && e.contains("joint 4"), "{e}");
        }
        // A truncated file is refused, whatever the cut.
        let bytes = m.to_bytes().unwrap();
        for cut in [0, 7, 8, 50, bytes.len() / 2, bytes.len() - 1] {
            assert!(FusionModel::from_bytes(&bytes[..cut]).is_err(), "cut {cut}");
        }
    }
}
