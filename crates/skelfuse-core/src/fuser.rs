//! The per-frame pipeline (DESIGN §4): transform → fuse and normalise → denormalise.
//!
//! A [`Fuser`] holds the rig (camera ids and `world_from_camera`), the topology, the method (a model
//! must fit the rig: [`FusionModel::check_fits`], [`FusionModel::check_rig`]) and the running
//! estimate of the user's bone lengths. For each frame of K views it
//! 1. checks the input (shapes, levels ≤ 3, finite positions wherever the level is above NONE),
//!    and treats a joint no depth camera could have tracked (far beyond its range) as NONE
//!    ([`crate::plausibility`]),
//! 2. feeds the observed bones (both ends MEDIUM) to the bone-length estimate,
//! 3. maps every view into the world (`p_world = R_k p_camera + t_k`) and swaps back views whose
//!    left and right are mirrored ([`crate::mirror`]; on by default, [`Fuser::set_mirror_fix`]),
//! 4. completes every view from its own recent bones where it does not observe a joint
//!    ([`crate::memory`]: per person, frames in time order; on by default, [`Fuser::set_memory`]),
//!    and fuses the views: a hand-made fuser fuses the world views, puts in the memory's places for
//!    the joints no view observes, and normalises the fused skeleton on the kinematic tree with the
//!    reference bone lengths (Eq. 2–3; [`crate::world_fusion`] says why in this order); the BP
//!    network takes every view normalised ([`crate::features`] layout), and a residual one with the
//!    `world_level_mean_v1` offset gets that offset from [`crate::world_fusion`]; then the hand
//!    joints are pulled towards where the forearm puts them and fitted as one rigid hand
//!    ([`crate::hand_prior`]: learned online per person; on by default, [`Fuser::set_hand_prior`]),
//! 5. rebuilds the fused skeleton at the fused root position (the root is fused in the world by the
//!    hand-made fuser; for the network by its world offset's fusion, else by `confidence`; training
//!    hangs its `truth` targets from the same root): a hand-made fusion with this frame's bone
//!    lengths where its world skeleton has both ends observed or placed by the memory (and the
//!    memory's surest places kept), the network with its views' observed lengths (then the memory's
//!    places for the joints no view observes), the user's estimated lengths elsewhere.

use thiserror::Error;

use crate::features;
use crate::fusion::{is_finite3, ConfidenceWeights, HandFuser};
use crate::hand_prior::{self, HandPrior, HandPriorConfig};
use crate::lanes::{self, LANES};
use crate::memory::{self, MemoryConfig, ViewMemory};
use crate::plausibility;
use crate::mirror::{MirrorConfig, MirrorFixer};
use crate::model::{FusionModel, ModelError};
use crate::normalize::{denormalize_into, normalize_into, normalize_lanes_into, BoneLengthConfig, BoneLengthEstimator, OBSERVED_LEVEL};
use crate::topology::Topology;
use crate::transform::{self, RigidTransform, RigidTransformF32};
use crate::world_fusion::{fuse_and_normalize, fuse_and_normalize_lanes, FusedTile, WorldTile};

/// Highest valid confidence level (K4ABT HIGH).
pub const MAX_LEVEL: u8 = crate::levels::HIGH;

/// Frames per network call in [`Fuser::fuse_batch`]: the buffers of the network path stay at a
/// chunk's size (1.5 MB of inputs for 3 cameras × 32 joints) however long the batch. The network
/// runs 2 % faster per frame on 1024 frames than on 256 (measured: 1.83 vs 1.86 µs).
pub const NETWORK_CHUNK: usize = 1024;

/// Errors of the per-frame pipeline.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FuseError {
    /// An input of the wrong size.
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        /// Which input.
        what: String,
        /// Expected shape.
        expected: String,
        /// Actual shape.
        got: String,
    },
    /// A value that is not allowed.
    #[error("{0}")]
    Value(String),
    /// The model does not fit.
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// How the views are fused.
#[derive(Debug, Clone)]
pub enum Method {
    /// A hand-made fuser.
    Hand(HandFuser),
    /// The BP network.
    Mlp(Box<FusionModel>),
}

impl Method {
    /// Short name: `mean`, `confidence`, `robust` or `mlp`.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Hand(HandFuser::Mean) => "mean",
            Method::Hand(HandFuser::Confidence(_)) => "confidence",
            Method::Hand(HandFuser::Robust(_)) => "robust",
            Method::Mlp(_) => "mlp",
        }
    }
}

/// One fused skeleton.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedFrame {
    /// `[J*3]` world mm; NaN where no camera saw the joint (or a joint above it in the tree).
    pub positions: Vec<f32>,
    /// `[J]`: the highest level among the views that carried the joint (0 where none did).
    pub confidence: Vec<f32>,
    /// `[J*3]` mm: the fused skeleton in the normalised space (reference bone lengths, root at 0).
    pub normalized: Vec<f32>,
}

impl FusedFrame {
    /// An empty frame for `joints` joints.
    pub fn new(joints: usize) -> Self {
        Self { positions: vec![0.0; joints * 3], confidence: vec![0.0; joints], normalized: vec![0.0; joints * 3] }
    }
}

/// The per-frame fusion pipeline for one rig; see the module docs.
#[derive(Debug, Clone)]
pub struct Fuser {
    topology: Topology,
    camera_ids: Vec<u32>,
    world_from_camera: Vec<RigidTransformF32>,
    method: Method,
    reference_mm: Vec<f32>,
    bones: BoneLengthEstimator,
    bone_config: BoneLengthConfig,
    root_fuser: HandFuser,
    world: Vec<f32>,
    /// `[K*J]`: the input levels after the plausibility gate and the mirrored-view fix (what every
    /// later step uses; the batch path's per-frame scratch before the fix).
    levels: Vec<u8>,
    mirror: Option<MirrorFixer>,
    hand_prior: Option<HandPrior>,
    memory: Option<ViewMemory>,
    /// `[J*3]` world mm: the memory's places for this frame's joints no view observes (NaN: none).
    memory_fill: Vec<f32>,
    /// `[J]` mm: this frame's bone lengths for the rebuild of a hand-made fusion (see `finish`).
    frame_lengths_mm: Vec<f32>,
    camera_centres_mm: Vec<[f32; 3]>,
    normalized: Vec<f32>,
    input: Vec<f32>,
    mlp_scratch: crate::model::ForwardScratch,
    /// `[J*3]` world mm, `[J*3]` normalised mm and `[J]` levels: a world fusion's scratch (the
    /// hand-made fusers' skeleton before normalising; a world offset and its levels).
    fused_world: Vec<f32>,
    world_offset: Vec<f32>,
    offset_levels: Vec<f32>,
    batch: BatchScratch,
}

/// Per-chunk buffers of the network path of [`Fuser::fuse_batch`], kept between calls.
#[derive(Debug, Clone, Default)]
struct BatchScratch {
    /// `[K*J*3]` rows ([`lanes`]): the world views of a tile of frames, after the mirrored-view fix.
    world: Vec<[f32; LANES]>,
    /// `[K*J]` rows: the tile's levels after the mirrored-view fix.
    levels: Vec<[u8; LANES]>,
    /// `[K*J*3]` rows: the tile's views normalised.
    normalized: Vec<[f32; LANES]>,
    /// `[T*n]` network inputs.
    inputs: Vec<f32>,
    /// `[T*3]` fused roots (world mm).
    roots: Vec<f32>,
    /// `[T*J]` the user's bone lengths at each frame.
    lengths: Vec<f32>,
    /// `[J]` rows: per joint, the tile's highest valid level (AVX2 input writer's scratch).
    best_levels: Vec<[f32; LANES]>,
    /// `[T*J*3]` a world offset per frame (models with one; else empty).
    offsets: Vec<f32>,
    /// `[T*J]` per frame and hand-prior joint, whether two views see it MEDIUM or better (after the
    /// mirror fix); other joints are not written.
    well_seen: Vec<bool>,
    /// `[J*3]`, `[J]` and `[J*3]` rows: the tile's fused world skeletons, their levels and the
    /// world offsets (models with one).
    fused_world: Vec<[f32; LANES]>,
    fused_levels: Vec<[f32; LANES]>,
    offset_tile: Vec<[f32; LANES]>,
    /// `[J]` rows: the tile's frames' user's bone lengths (models with a world offset).
    lengths_tile: Vec<[f32; LANES]>,
    /// `[T*J*3]` world mm: per frame, the memory's places for the joints no view observes (NaN: none).
    memory_fill: Vec<f32>,
    /// `[T*J]` mm: per frame, the σ of each of the memory's places (∞: none).
    memory_sigma: Vec<f32>,
    /// `[J*3]` rows: the tile's frames' memory places (models with a world offset and the memory).
    fill_tile: Vec<[f32; LANES]>,
    /// `[T*J]` mm: per frame, the rebuild's bone lengths (the views' observed ones; `lengths` elsewhere).
    rebuild_lengths: Vec<f32>,
}

impl Fuser {
    /// A fuser for a rig of `camera_ids.len()` cameras. A network method must fit the topology and
    /// the camera ids (in order).
    pub fn new(
        topology: Topology,
        camera_ids: Vec<u32>,
        world_from_camera: &[RigidTransform],
        method: Method,
        bone_config: BoneLengthConfig,
    ) -> Result<Self, FuseError> {
        if camera_ids.is_empty() || camera_ids.len() != world_from_camera.len() {
            return Err(FuseError::Shape {
                what: "rig".into(),
                expected: "at least one camera, one transform per camera id".into(),
                got: format!("{} ids and {} transforms", camera_ids.len(), world_from_camera.len()),
            });
        }
        let (reference_mm, root_fuser) = match &method {
            Method::Mlp(model) => {
                model.check_fits(&topology, &camera_ids)?;
                model.check_rig(world_from_camera)?;
                // A world offset's own fusion places the root (its skeleton hangs from it); else `confidence`.
                let root = model.output_offset().world_fuser().unwrap_or(HandFuser::Confidence(ConfidenceWeights::default()));
                (model.parts().reference_bone_lengths_mm.clone(), root)
            }
            Method::Hand(h) => (topology.reference_bone_lengths_mm().to_vec(), *h),
        };
        let (k, j) = (camera_ids.len(), topology.num_joints());
        Ok(Self {
            bones: BoneLengthEstimator::new(&reference_mm, bone_config),
            bone_config,
            world: vec![0.0; k * j * 3],
            levels: vec![0; k * j],
            mirror: Some(MirrorFixer::new(&topology, k, MirrorConfig::default())),
            hand_prior: Some(HandPrior::new(&topology, HandPriorConfig::default())),
            memory: Some(ViewMemory::new(&topology, k, MemoryConfig::default())),
            memory_fill: vec![f32::NAN; j * 3],
            frame_lengths_mm: vec![0.0; j],
            camera_centres_mm: world_from_camera.iter().map(|t| t.to_f32().translation_mm).collect(),
            normalized: vec![0.0; k * j * 3],
            input: vec![0.0; features::input_width(k, j)],
            mlp_scratch: crate::model::ForwardScratch::default(),
            fused_world: vec![0.0; j * 3],
            world_offset: vec![0.0; j * 3],
            offset_levels: vec![0.0; j],
            batch: BatchScratch::default(),
            world_from_camera: world_from_camera.iter().map(RigidTransform::to_f32).collect(),
            topology,
            camera_ids,
            method,
            reference_mm,
            root_fuser,
        })
    }

    /// The topology.
    pub fn topology(&self) -> &Topology {
        &self.topology
    }
    /// Camera ids, rig order.
    pub fn camera_ids(&self) -> &[u32] {
        &self.camera_ids
    }
    /// The method.
    pub fn method(&self) -> &Method {
        &self.method
    }
    /// The current estimate of the user's bone lengths, `[J]` mm.
    pub fn bone_lengths_mm(&self) -> &[f32] {
        self.bones.lengths_mm()
    }
    /// Bone lengths of the normalised space, `[J]` mm (the model's, or the topology's reference).
    pub fn reference_bone_lengths_mm(&self) -> &[f32] {
        &self.reference_mm
    }
    /// Forget the user's bone lengths, the mirrored-view history, the hand prior's learning and the
    /// memory of every joint (a new person steps in).
    pub fn reset(&mut self) {
        self.bones = BoneLengthEstimator::new(&self.reference_mm, self.bone_config);
        if let Some(m) = self.mirror.as_mut() {
            m.reset();
        }
        if let Some(h) = self.hand_prior.as_mut() {
            h.reset();
        }
        if let Some(m) = self.memory.as_mut() {
            m.reset();
        }
    }

    /// Turn the memory across frames on (with these settings, remembering nothing yet) or off
    /// (`None`); settings that cannot be used are refused and leave the fuser as it was.
    pub fn set_memory(&mut self, config: Option<MemoryConfig>) -> Result<(), FuseError> {
        if let Some(c) = &config {
            c.check().map_err(|expected| FuseError::Value(format!("memory: expected {expected}")))?;
        }
        self.memory = config.map(|c| ViewMemory::new(&self.topology, self.camera_ids.len(), c));
        Ok(())
    }

    /// Turn the hand prior on (with these settings, learning afresh) or off (`None`); settings that
    /// cannot be used are refused and leave the fuser as it was.
    pub fn set_hand_prior(&mut self, config: Option<HandPriorConfig>) -> Result<(), FuseError> {
        if let Some(c) = &config {
            c.check().map_err(|expected| FuseError::Value(format!("hand prior: expected {expected}")))?;
        }
        self.hand_prior = config.map(|c| HandPrior::new(&self.topology, c));
        Ok(())
    }

    /// Turn the mirrored-view fix on (with these costs) or off (`None`).
    pub fn set_mirror_fix(&mut self, config: Option<MirrorConfig>) {
        self.mirror = config.map(|c| MirrorFixer::new(&self.topology, self.camera_ids.len(), c));
    }

    /// Per view, whether the last frame's view was swapped back (all false when the fix is off).
    pub fn mirrored_views(&self) -> Vec<bool> {
        self.mirror.as_ref().map_or_else(|| vec![false; self.camera_ids.len()], |m| m.swapped().to_vec())
    }

    /// Fuse one frame: `positions` `[K*J*3]` camera-frame mm, `confidence` `[K*J]`.
    pub fn fuse(&mut self, positions: &[f32], confidence: &[u8], out: &mut FusedFrame) -> Result<(), FuseError> {
        self.check(1, positions, confidence)?;
        self.prepare(positions, confidence);
        self.memory_step();
        let j = self.topology.num_joints();
        match &self.method {
            Method::Hand(h) => {
                let h = *h;
                self.fuse_world(&h, &mut out.normalized, &mut out.confidence);
            }
            Method::Mlp(_) => {
                self.normalize_views();
                features::write_input(&self.normalized, &self.levels, &mut self.input);
                let world_offset = self.world_offset_of_frame();
                let Method::Mlp(model) = &self.method else { unreachable!("matched Mlp above") };
                model.forward_with(&self.input, world_offset.then_some(&self.world_offset[..]), &mut out.normalized, &mut self.mlp_scratch);
                features::highest_levels(&self.input, j, &mut out.confidence);
            }
        }
        self.apply_hand_prior(&mut out.normalized);
        self.finish(&out.normalized, &mut out.positions, &mut out.confidence);
        Ok(())
    }

    /// Fuse T frames: `positions` `[T*K*J*3]`, `confidence` `[T*K*J]` → `out_positions` `[T*J*3]`,
    /// `out_confidence` `[T*J]`, `out_normalized` `[T*J*3]`. Frames are taken in order (the bone-length
    /// estimate follows them). For the network, the views are prepared [`LANES`] frames at a time as
    /// vector lanes ([`crate::lanes`]; bit for bit as [`Fuser::fuse`] frame by frame), and the network
    /// runs on chunks of [`NETWORK_CHUNK`] frames.
    pub fn fuse_batch(
        &mut self,
        frames: usize,
        positions: &[f32],
        confidence: &[u8],
        out_positions: &mut [f32],
        out_confidence: &mut [f32],
        out_normalized: &mut [f32],
    ) -> Result<(), FuseError> {
        self.check(frames, positions, confidence)?;
        let (k, j) = (self.camera_ids.len(), self.topology.num_joints());
        let (kj3, kj, j3) = (k * j * 3, k * j, j * 3);
        if let Method::Hand(h) = self.method {
            for t in 0..frames {
                let (p, c) = (&positions[t * kj3..(t + 1) * kj3], &confidence[t * kj..(t + 1) * kj]);
                self.prepare(p, c);
                self.memory_step();
                let (on, oc) = (&mut out_normalized[t * j3..(t + 1) * j3], &mut out_confidence[t * j..(t + 1) * j]);
                self.fuse_world(&h, on, oc);
                self.apply_hand_prior(on);
                self.finish(on, &mut out_positions[t * j3..(t + 1) * j3], oc);
            }
            return Ok(());
        }
        // Kept between calls: fresh buffers per batch cost page faults.
        let mut batch = std::mem::take(&mut self.batch);
        // Chunks of frames: the buffers stay at a chunk's size however long the batch.
        for first in (0..frames).step_by(NETWORK_CHUNK) {
            let chunk = first..frames.min(first + NETWORK_CHUNK);
            let (c3, c1) = (chunk.start * j3..chunk.end * j3, chunk.start * j..chunk.end * j);
            let (p, c) = (&positions[chunk.start * kj3..chunk.end * kj3], &confidence[chunk.start * kj..chunk.end * kj]);
            self.prepare_network_inputs(chunk.len(), p, c, &mut batch, &mut out_confidence[c1.clone()]);
            if let Method::Mlp(model) = &self.method {
                let offsets = (!batch.offsets.is_empty()).then_some(&batch.offsets[..]);
                model.forward_batch_with(&batch.inputs, chunk.len(), offsets, &mut out_normalized[c3.clone()], &mut self.mlp_scratch);
            }
            let (normalized, positions, confidence) = (&mut out_normalized[c3.clone()], &mut out_positions[c3], &mut out_confidence[c1]);
            for t in 0..chunk.len() {
                let frame = &mut normalized[t * j3..(t + 1) * j3];
                if let Some(h) = self.hand_prior.as_mut() {
                    let seen = &batch.well_seen[t * j..(t + 1) * j];
                    h.apply(frame, |joint| seen[joint]);
                }
                let root = [batch.roots[3 * t], batch.roots[3 * t + 1], batch.roots[3 * t + 2]];
                let out = &mut positions[t * j3..(t + 1) * j3];
                denormalize_into(&self.topology, frame, &batch.rebuild_lengths[t * j..(t + 1) * j], root, out);
                mark_unseen(out, &confidence[t * j..(t + 1) * j]);
                if let Some(m) = &self.memory {
                    let (fill, sigma) = (&batch.memory_fill[t * j3..(t + 1) * j3], &batch.memory_sigma[t * j..(t + 1) * j]);
                    memory::apply_sure_fill(fill, sigma, m.config().keep_sigma_mm, out, &mut confidence[t * j..(t + 1) * j]);
                }
            }
        }
        self.batch = batch;
        Ok(())
    }

    /// Steps 2–4 and the network's input for T frames (already checked), in tiles of [`LANES`]
    /// frames as vector lanes: the steps that carry state from frame to frame (the bone lengths, the
    /// mirrored-view decisions) go frame by frame inside a tile, the rest runs on the whole tile at
    /// once; bit for bit as [`Self::prepare`] and [`features::write_input`] frame by frame. Fills
    /// `batch.inputs` `[T*n]`, `batch.roots` `[T*3]`, `batch.lengths` `[T*J]` and `out_confidence` `[T*J]`.
    fn prepare_network_inputs(&mut self, frames: usize, positions: &[f32], confidence: &[u8], batch: &mut BatchScratch, out_confidence: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        {
            if crate::simd::path() >= crate::simd::SimdPath::Avx2 {
                // SAFETY: the process's path is one the CPU runs: AVX2 or wider.
                unsafe { self.prepare_network_inputs_avx2(frames, positions, confidence, batch, out_confidence) };
                return;
            }
        }
        self.prepare_network_inputs_with::<false>(frames, positions, confidence, batch, out_confidence);
    }

    /// [`Self::prepare_network_inputs`] compiled for AVX2: the lane loops run 8 wide in one
    /// instruction instead of two, and the network's input is transposed out of the tile in
    /// registers (the same values, bit for bit).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn prepare_network_inputs_avx2(&mut self, frames: usize, positions: &[f32], confidence: &[u8], batch: &mut BatchScratch, out_confidence: &mut [f32]) {
        self.prepare_network_inputs_with::<true>(frames, positions, confidence, batch, out_confidence);
    }

    /// The work of [`Self::prepare_network_inputs`]; `AVX2` only when the CPU has it.
    #[inline(always)]
    fn prepare_network_inputs_with<const AVX2: bool>(&mut self, frames: usize, positions: &[f32], confidence: &[u8], batch: &mut BatchScratch, out_confidence: &mut [f32]) {
        let (k, j) = (self.camera_ids.len(), self.topology.num_joints());
        let (kj3, kj, n) = (k * j * 3, k * j, features::input_width(k, j));
        batch.world.resize(kj3, [0.0; LANES]);
        batch.levels.resize(kj, [0; LANES]);
        batch.normalized.resize(kj3, [0.0; LANES]);
        batch.inputs.resize(frames * n, 0.0);
        batch.roots.resize(frames * 3, 0.0);
        batch.lengths.resize(frames * j, 0.0);
        batch.well_seen.resize(frames * j, false);
        let offset_fuser = self.world_offset_fuser();
        let per_frame = if offset_fuser.is_some() { j * 3 } else { 0 };
        batch.offsets.resize(frames * per_frame, 0.0);
        batch.fused_world.resize(per_frame, [0.0; LANES]);
        batch.fused_levels.resize(per_frame / 3, [0.0; LANES]);
        batch.offset_tile.resize(per_frame, [0.0; LANES]);
        batch.lengths_tile.resize(per_frame / 3, [0.0; LANES]);
        if self.memory.is_some() {
            batch.memory_fill.resize(frames * j * 3, f32::NAN);
            batch.memory_sigma.resize(frames * j, f32::INFINITY);
        }
        batch.rebuild_lengths.resize(frames * j, 0.0);
        batch.fill_tile.resize(if self.memory.is_some() { per_frame } else { 0 }, [f32::NAN; LANES]);
        let BatchScratch { world, levels, normalized, inputs, roots, lengths, best_levels, offsets, well_seen, fused_world, fused_levels, offset_tile, lengths_tile, memory_fill, memory_sigma, fill_tile, rebuild_lengths } = batch;
        let root = self.topology.root();
        for first in (0..frames).step_by(LANES) {
            let tile = first..frames.min(first + LANES);
            for (lane, t) in tile.clone().enumerate() {
                let (p, c) = (&positions[t * kj3..(t + 1) * kj3], &confidence[t * kj..(t + 1) * kj]);
                self.gate(p, c);
                self.bones.observe(&self.topology, p, &self.levels);
                lengths[t * j..(t + 1) * j].copy_from_slice(self.bones.lengths_mm());
                for (row, &level) in levels.iter_mut().zip(&self.levels) {
                    row[lane] = level;
                }
            }
            let frames_in_tile = &positions[first * kj3..tile.end * kj3];
            #[cfg(target_arch = "x86_64")]
            if AVX2 {
                // SAFETY: AVX2 is set only by `prepare_network_inputs_avx2`, entered after the CPU reported it.
                unsafe { transform::views_into_tile_avx2(&self.world_from_camera, frames_in_tile, tile.len(), world) };
            } else {
                transform::views_into_tile(&self.world_from_camera, frames_in_tile, tile.len(), world);
            }
            #[cfg(not(target_arch = "x86_64"))]
            transform::views_into_tile(&self.world_from_camera, frames_in_tile, tile.len(), world);
            if let Some(m) = self.mirror.as_mut() {
                m.fix_tile(world, levels, tile.len(), &self.camera_centres_mm);
            }
            // (A network correcting a world fusion takes that fusion's lengths, below.)
            for (lane, t) in tile.clone().enumerate().filter(|_| offset_fuser.is_none()) {
                let (w, l) = (&*world, &*levels);
                let (point, level) = (|v: usize, joint: usize| lanes::point(w, v * j + joint, lane), |v: usize, joint: usize| l[v * j + joint][lane]);
                observed_view_lengths_into(&self.topology, k, point, level, &lengths[t * j..(t + 1) * j], &mut rebuild_lengths[t * j..(t + 1) * j]);
            }
            if let Some(m) = self.memory.as_mut() {
                for (lane, t) in tile.clone().enumerate() {
                    let (w, l) = (&*world, &*levels);
                    m.step(|v, joint| lanes::point(w, v * j + joint, lane), |v, joint| l[v * j + joint][lane], &mut memory_fill[t * j * 3..(t + 1) * j * 3]);
                    memory_sigma[t * j..(t + 1) * j].copy_from_slice(m.fill_sigma_mm());
                }
            }
            if let Some(h) = &self.hand_prior {
                for joint in h.joints() {
                    for (lane, t) in tile.clone().enumerate() {
                        well_seen[t * j + joint] = hand_prior::well_seen((0..k).map(|v| levels[v * j + joint][lane]));
                    }
                }
            }
            if let Some(f) = &offset_fuser {
                for (lane, t) in tile.clone().enumerate() {
                    lanes::put(&lengths[t * j..(t + 1) * j], lane, lengths_tile);
                    if !fill_tile.is_empty() {
                        lanes::put(&memory_fill[t * j * 3..(t + 1) * j * 3], lane, fill_tile);
                    }
                }
                let views = WorldTile { topology: &self.topology, reference_mm: &self.reference_mm, bone_lengths_mm: lengths_tile, cameras: k, world, levels };
                let fill = (!fill_tile.is_empty()).then_some(&fill_tile[..]);
                fuse_and_normalize_lanes(f, &views, fill, FusedTile { world: fused_world, levels: fused_levels, normalized: offset_tile });
                for (lane, t) in tile.clone().enumerate() {
                    for (o, row) in offsets[t * per_frame..(t + 1) * per_frame].iter_mut().zip(offset_tile.iter()) {
                        *o = row[lane];
                    }
                    // Rebuilt like a fusion in the world (see `finish`): its bones where placed.
                    let (fw, fl, fill) = (&*fused_world, &*fused_levels, self.memory.as_ref().map(|_| &memory_fill[t * j * 3..(t + 1) * j * 3]));
                    let placed = |_, joint: usize| placed_in_world_fusion(fl[joint][lane], fill, joint);
                    frame_lengths_into(&self.topology, 1, |_, joint| lanes::point(fw, joint, lane), placed, &lengths[t * j..(t + 1) * j], &mut rebuild_lengths[t * j..(t + 1) * j]);
                }
            }
            normalize_lanes_into(&self.topology, world, &self.reference_mm, normalized);
            let (tile_inputs, highest) = (&mut inputs[first * n..tile.end * n], &mut out_confidence[first * j..tile.end * j]);
            #[cfg(target_arch = "x86_64")]
            if AVX2 {
                // SAFETY: AVX2 is set only by `prepare_network_inputs_avx2`, entered after the CPU reported it.
                unsafe { features::write_tile_inputs_avx2(normalized, levels, tile.len(), j, tile_inputs, highest, best_levels) };
            } else {
                features::write_tile_inputs(normalized, levels, tile.len(), j, tile_inputs, highest);
            }
            #[cfg(not(target_arch = "x86_64"))]
            {
                let _ = (AVX2, &best_levels);
                features::write_tile_inputs(normalized, levels, tile.len(), j, tile_inputs, highest);
            }
            for (lane, t) in tile.enumerate() {
                let world_root = offset_fuser.is_some().then(|| lanes::point(fused_world, root, lane)).filter(|p| p.iter().all(|v| v.is_finite()));
                let fused_root = if let Some(world_root) = world_root {
                    world_root
                } else {
                    let root_views = (0..k).map(|v| (lanes::point(world, v * j + root, lane), levels[v * j + root][lane]));
                    self.root_fuser.fuse_joint_views(root_views).0
                };
                roots[t * 3..t * 3 + 3].copy_from_slice(&fused_root);
            }
        }
    }

    /// The network's input for T frames (`[T*n]`, the [`crate::features`] layout), computed by the same
    /// code as live fusion (frames in order, for the mirrored-view fix); the bone-length estimate and
    /// the fix's history are left as they were.
    pub fn features(&mut self, frames: usize, positions: &[f32], confidence: &[u8], out: &mut [f32]) -> Result<(), FuseError> {
        self.check(frames, positions, confidence)?;
        let (k, j) = (self.camera_ids.len(), self.topology.num_joints());
        let n = features::input_width(k, j);
        if out.len() != frames * n {
            return Err(FuseError::Shape { what: "features".into(), expected: format!("{} values", frames * n), got: out.len().to_string() });
        }
        let history = self.mirror.clone();
        for t in 0..frames {
            let p = &positions[t * k * j * 3..(t + 1) * k * j * 3];
            self.gate(p, &confidence[t * k * j..(t + 1) * k * j]);
            self.world_views(p);
            self.fix_mirrored();
            self.normalize_views();
            features::write_input(&self.normalized, &self.levels, &mut out[t * n..(t + 1) * n]);
        }
        self.mirror = history;
        Ok(())
    }

    fn check(&self, frames: usize, positions: &[f32], confidence: &[u8]) -> Result<(), FuseError> {
        let (k, j) = (self.camera_ids.len(), self.topology.num_joints());
        if positions.len() != frames * k * j * 3 || confidence.len() != frames * k * j {
            return Err(FuseError::Shape {
                what: "positions/confidence".into(),
                expected: format!("{frames} frame(s) x {k} cameras x {j} joints ({} and {} values)", frames * k * j * 3, frames * k * j),
                got: format!("{} and {} values", positions.len(), confidence.len()),
            });
        }
        // Fast path: branch-free passes that only look for a problem; the slow pass below names it.
        // Every level valid and every coordinate finite is the common case, and both are checked
        // on the flat arrays, which vectorise (the per-joint test mixes bytes and points and does not).
        let levels_fine = confidence.iter().fold(0u8, |highest, &c| highest.max(c)) <= MAX_LEVEL;
        if levels_fine && all_finite(positions) {
            return Ok(());
        }
        let (points, _) = positions.as_chunks::<3>();
        let fine = confidence
            .iter()
            .zip(points)
            .fold(true, |fine, (&c, &p)| fine & (c <= MAX_LEVEL) & ((c == 0) | is_finite3(p)));
        if fine {
            return Ok(());
        }
        for (i, (&c, p)) in confidence.iter().zip(positions.chunks_exact(3)).enumerate() {
            if c > MAX_LEVEL {
                return Err(FuseError::Value(format!("confidence {}: level {c} is above HIGH (3)", self.locate(i))));
            }
            if c > 0 && !p.iter().all(|v| v.is_finite()) {
                return Err(FuseError::Value(format!(
                    "positions {}: {p:?} is not finite but its confidence is {c} (only NONE joints may be NaN)",
                    self.locate(i)
                )));
            }
        }
        Ok(())
    }

    fn locate(&self, flat: usize) -> String {
        let (k, j) = (self.camera_ids.len(), self.topology.num_joints());
        let (t, rest) = (flat / (k * j), flat % (k * j));
        let (cam, joint) = (rest / j, rest % j);
        format!("frame {t}, camera {} (index {cam}), joint {} ({})", self.camera_ids[cam], joint, self.topology.names()[joint])
    }

    fn world_views(&mut self, positions: &[f32]) {
        let kj3 = self.topology.num_joints() * 3;
        for (k, tf) in self.world_from_camera.iter().enumerate() {
            tf.apply_slice(&positions[k * kj3..(k + 1) * kj3], &mut self.world[k * kj3..(k + 1) * kj3]);
        }
    }

    fn normalize_views(&mut self) {
        let kj3 = self.topology.num_joints() * 3;
        for k in 0..self.camera_ids.len() {
            let view = &self.world[k * kj3..(k + 1) * kj3];
            normalize_into(&self.topology, view, &self.reference_mm, &mut self.normalized[k * kj3..(k + 1) * kj3]);
        }
    }

    /// This frame's levels into `levels`, a joint no depth camera could have tracked as NONE
    /// ([`crate::plausibility`]).
    fn gate(&mut self, positions: &[f32], confidence: &[u8]) {
        plausibility::gate_into(positions, confidence, &mut self.levels);
    }

    /// Swap back mirrored views (in `world` and `levels`).
    fn fix_mirrored(&mut self) {
        if let Some(m) = self.mirror.as_mut() {
            m.fix(&mut self.world, &mut self.levels, &self.camera_centres_mm);
        }
    }

    /// Steps 2–3 for one frame (already checked): bone lengths, world views, mirrored-view fix.
    fn prepare(&mut self, positions: &[f32], confidence: &[u8]) {
        self.gate(positions, confidence);
        self.bones.observe(&self.topology, positions, &self.levels);
        self.world_views(positions);
        self.fix_mirrored();
    }

    /// The memory across frames: learn from this frame's views (after the mirrored-view fix) and
    /// find its places for the joints no view observes (`memory_fill`). A hand-made fusion puts
    /// them in its world skeleton before bridging and normalising; the network's rebuilt skeleton
    /// gets them after the rebuild.
    fn memory_step(&mut self) {
        let Some(m) = self.memory.as_mut() else { return };
        let (j, world, views) = (self.topology.num_joints(), &self.world, &self.levels);
        m.step(|k, joint| [0, 1, 2].map(|a| world[(k * j + joint) * 3 + a]), |k, joint| views[k * j + joint], &mut self.memory_fill);
    }

    /// The hand prior on this frame's fused normalised skeleton, with this frame's levels.
    fn apply_hand_prior(&mut self, normalized: &mut [f32]) {
        let (k, j) = (self.camera_ids.len(), self.topology.num_joints());
        if let Some(h) = self.hand_prior.as_mut() {
            let levels = &self.levels;
            h.apply(normalized, |joint| hand_prior::well_seen((0..k).map(|v| levels[v * j + joint])));
        }
    }

    /// A hand-made fusion of this frame's world views, normalised ([`crate::world_fusion`]).
    fn fuse_world(&mut self, fuser: &HandFuser, out_normalized: &mut [f32], out_confidence: &mut [f32]) {
        let k = self.camera_ids.len();
        let views = WorldTile::frame(&self.topology, &self.reference_mm, self.bones.lengths_mm(), k, &self.world, &self.levels);
        fuse_and_normalize(fuser, &views, self.memory.is_some().then_some(&self.memory_fill[..]), FusedTile::frame(&mut self.fused_world, out_confidence, out_normalized));
    }

    /// The hand-made fusion of the method's world offset, if it is a model with one.
    fn world_offset_fuser(&self) -> Option<HandFuser> {
        let Method::Mlp(model) = &self.method else { return None };
        model.output_offset().world_fuser()
    }

    /// For a model with a world offset, compute this frame's into `world_offset` (as a one-lane
    /// tile: the batch path's code); whether it did.
    fn world_offset_of_frame(&mut self) -> bool {
        let Some(f) = self.world_offset_fuser() else { return false };
        let views = WorldTile::frame(&self.topology, &self.reference_mm, self.bones.lengths_mm(), self.camera_ids.len(), &self.world, &self.levels);
        let fill = self.memory.is_some().then(|| lanes::rows(&self.memory_fill));
        fuse_and_normalize_lanes(&f, &views, fill, FusedTile::frame(&mut self.fused_world, &mut self.offset_levels, &mut self.world_offset));
        true
    }

    /// Step 5: rebuild at the fused root with this frame's bone lengths where they are known — for
    /// a hand-made fusion, its world skeleton's where both ends are observed or placed by the
    /// memory; for the network, the mean of the views' that observe both ends — and the user's
    /// running estimate elsewhere (the trackers' bones stretch with the pose by 10–20 mm, both views
    /// alike: on the real recordings a rebuild at constant lengths moved the hands 40–50 mm off
    /// every view).
    fn finish(&mut self, normalized: &[f32], out_positions: &mut [f32], out_confidence: &mut [f32]) {
        let (j, root) = (self.topology.num_joints(), self.topology.root());
        let from_fused_world = self.rebuilds_from_fused_world();
        if from_fused_world {
            let fill = self.memory.as_ref().map(|_| &self.memory_fill[..]);
            // The fused world skeleton's own levels: the hand-made fusion's output ones, or a
            // network's offset's (the batch path reads the same).
            let fused_levels = if matches!(self.method, Method::Hand(_)) { &*out_confidence } else { &self.offset_levels[..] };
            let placed = |_, joint: usize| placed_in_world_fusion(fused_levels[joint], fill, joint);
            let fused = &self.fused_world;
            frame_lengths_into(&self.topology, 1, |_, joint| [0, 1, 2].map(|a| fused[3 * joint + a]), placed, self.bones.lengths_mm(), &mut self.frame_lengths_mm);
        } else {
            let (world, levels) = (&self.world, &self.levels);
            let point = |k: usize, joint: usize| [0, 1, 2].map(|a| world[(k * j + joint) * 3 + a]);
            observed_view_lengths_into(&self.topology, self.camera_ids.len(), point, |k, joint| levels[k * j + joint], self.bones.lengths_mm(), &mut self.frame_lengths_mm);
        }
        let lengths = &self.frame_lengths_mm[..];
        let world_root = [0, 1, 2].map(|a| self.fused_world[3 * root + a]);
        let root_mm = if from_fused_world && world_root.iter().all(|v| v.is_finite()) {
            world_root
        } else {
            self.root_fuser.fuse_joint(self.camera_ids.len(), j, root, &self.world, &self.levels).0
        };
        denormalize_into(&self.topology, normalized, lengths, root_mm, out_positions);
        mark_unseen(out_positions, out_confidence);
        if let Some(m) = &self.memory {
            // The memory's surest places stay where it put them (for a fusion in the world its
            // other places went in before the body-model stages, and their levels are raised already).
            memory::apply_sure_fill(&self.memory_fill, m.fill_sigma_mm(), m.config().keep_sigma_mm, out_positions, out_confidence);
        }
    }

    /// Whether the output is rebuilt like a fusion in the world — at its fused world skeleton's
    /// root, with its bones' lengths where placed (a hand-made fuser, or a network correcting a
    /// world fusion, [`OutputOffset::world_fuser`]) — or at the root fuser's root with the views'
    /// observed lengths (a network on the normalised views alone).
    fn rebuilds_from_fused_world(&self) -> bool {
        matches!(self.method, Method::Hand(_)) || self.world_offset_fuser().is_some()
    }
}

/// Whether a world fusion's joint has a place its bones may be measured from: observed (its fused
/// `level`), or placed by the memory (`fill` `[J*3]` world mm, NaN where it has none).
fn placed_in_world_fusion(level: f32, fill: Option<&[f32]>, joint: usize) -> bool {
    level >= f32::from(OBSERVED_LEVEL) || fill.is_some_and(|f| f[3 * joint].is_finite())
}

/// `out` `[J]` mm: per joint, the mean length of its bone over the `views` skeletons (`point(view,
/// joint)` mm) where `placed(view, joint)` holds for both ends and the length is finite and > 0,
/// else `fallback_mm` (the root's entry: the fallback's). The rebuild's lengths of this frame.
fn frame_lengths_into(
    topology: &Topology,
    views: usize,
    point: impl Fn(usize, usize) -> [f32; 3],
    placed: impl Fn(usize, usize) -> bool,
    fallback_mm: &[f32],
    out: &mut [f32],
) {
    out.copy_from_slice(fallback_mm);
    for &(parent, joint) in topology.bones() {
        let (mut sum, mut count) = (0.0f32, 0u32);
        for v in 0..views {
            if placed(v, parent) && placed(v, joint) {
                let (c, p) = (point(v, joint), point(v, parent));
                let length = ((c[0] - p[0]).powi(2) + (c[1] - p[1]).powi(2) + (c[2] - p[2]).powi(2)).sqrt();
                if length.is_finite() && length > 0.0 {
                    sum += length;
                    count += 1;
                }
            }
        }
        if count > 0 {
            out[joint] = sum / count as f32;
        }
    }
}

/// The network's rebuild lengths of one frame: its views' bones where they observe both ends
/// ([`frame_lengths_into`]), the running estimate elsewhere.
fn observed_view_lengths_into(
    topology: &Topology,
    cameras: usize,
    point: impl Fn(usize, usize) -> [f32; 3],
    level: impl Fn(usize, usize) -> u8,
    fallback_mm: &[f32],
    out: &mut [f32],
) {
    frame_lengths_into(topology, cameras, point, |v, joint| level(v, joint) >= OBSERVED_LEVEL, fallback_mm, out);
}

/// Every value is finite (its exponent bits are not all ones), tested on the bits so the loop
/// vectorises.
fn all_finite(values: &[f32]) -> bool {
    const EXPONENT: u32 = 0x7f80_0000;
    values.iter().fold(true, |fine, v| fine & (v.to_bits() & EXPONENT != EXPONENT))
}

/// Joints no view carried get NaN (the network would otherwise invent them from nothing).
fn mark_unseen(positions: &mut [f32], confidence: &[f32]) {
    for (p, &c) in positions.chunks_exact_mut(3).zip(confidence) {
        if c <= 0.0 {
            p.fill(f32::NAN);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use crate::fusion::RobustConfig;
    use crate::model::ModelParts;
    use crate::mlp::Dense;
    use nalgebra::{Rotation3, Vector3};

    fn rig() -> Vec<RigidTransform> {
        (0..3)
            .map(|i| {
                let a = i as f64 * 2.0 * std::f64::consts::PI / 3.0;
                RigidTransform {
                    rotation: *Rotation3::from_axis_angle(&Vector3::y_axis(), a).matrix(),
                    translation_mm: Vector3::new(2000.0 * a.sin(), 0.0, 2000.0 * (1.0 - a.cos())),
                }
            })
            .collect()
    }

    /// A skeleton in the world: joints spread out along the tree so no bone is degenerate.
    fn skeleton(t: &Topology) -> Vec<f32> {
        let mut p = vec![0.0f32; t.num_joints() * 3];
        for &(a, b) in t.bones() {
            let dir = [((b * 7) % 5) as f32 - 2.0, -1.0 - (b % 3) as f32, ((b * 3) % 4) as f32 - 1.5];
            for i in 0..3 {
                p[3 * b + i] = p[3 * a + i] + 40.0 * dir[i];
            }
        }
        for v in p.chunks_exact_mut(3) {
            v[2] += 2500.0;
        }
        p
    }

    fn views_of(world: &[f32], rig: &[RigidTransform]) -> Vec<f32> {
        rig.iter()
            .flat_map(|tf| {
                let mut v = world.to_vec();
                tf.inverse().apply_in_place(&mut v);
                v
            })
            .collect()
    }

    fn methods() -> Vec<Method> {
        vec![
            Method::Hand(HandFuser::Mean),
            Method::Hand(HandFuser::Confidence(ConfidenceWeights::default())),
            Method::Hand(HandFuser::Robust(RobustConfig::default())),
        ]
    }

    #[test]
    fn consistent_views_reconstruct_the_skeleton_with_every_method() {
        let t = Topology::k4abt_32();
        let world = skeleton(&t);
        let views = views_of(&world, &rig());
        let conf = vec![2u8; 3 * 32];
        for m in methods() {
            let name = m.name();
            let mut f = Fuser::new(t.clone(), vec![0, 1, 2], &rig(), m, BoneLengthConfig::default()).unwrap();
            let mut out = FusedFrame::new(32);
            f.fuse(&views, &conf, &mut out).unwrap();
            for (i, (got, want)) in out.positions.iter().zip(&world).enumerate() {
                assert!((got - want).abs() < 0.05, "{name} {i}: {got} vs {want}");
            }
            assert!(out.confidence.iter().all(|&c| c == 2.0));
            // Batch gives the same.
            let mut bp = vec![0.0; 2 * 96];
            let mut bc = vec![0.0; 64];
            let mut bn = vec![0.0; 2 * 96];
            let two: Vec<f32> = views.iter().chain(views.iter()).copied().collect();
            let c2: Vec<u8> = conf.iter().chain(conf.iter()).copied().collect();
            f.fuse_batch(2, &two, &c2, &mut bp, &mut bc, &mut bn).unwrap();
            assert!((0..96).all(|i| (bp[96 + i] - world[i]).abs() < 0.05));
        }
    }

    /// A network that copies camera 0's normalised joints: checks the MLP path end to end.
    fn copy_camera0_model(t: &Topology) -> FusionModel {
        weighted_views_model(t, [1.0, 0.0, 0.0])
    }

    /// A network whose output is the weighted sum of the three cameras' normalised joints.
    fn weighted_views_model(t: &Topology, camera_weights: [f32; 3]) -> FusionModel {
        with_offset(t, camera_weights, crate::offset::OutputOffset::None, None)
    }

    /// [`weighted_views_model`] adding its output to `output_offset`, limited to `max_correction_mm`.
    fn with_offset(t: &Topology, camera_weights: [f32; 3], output_offset: crate::offset::OutputOffset, max_correction_mm: Option<f32>) -> FusionModel {
        let j = t.num_joints();
        let n = features::input_width(3, j);
        let m = j * 3;
        let mut w = vec![0.0f32; m * n];
        for (camera, &weight) in camera_weights.iter().enumerate() {
            for joint in 0..j {
                for a in 0..3 {
                    w[(3 * joint + a) * n + 4 * (camera * j + joint) + a] = weight;
                }
            }
        }
        FusionModel::from_parts(ModelParts {
            layers: vec![Dense { weight: w, bias: vec![0.0; m], inputs: n, outputs: m }],
            input_mean: vec![0.0; n],
            input_std: vec![1.0; n],
            output_mean: vec![0.0; m],
            output_std: vec![1.0; m],
            reference_bone_lengths_mm: t.reference_bone_lengths_mm().to_vec(),
            topology: t.name().into(),
            joints: j,
            camera_ids: vec![0, 1, 2],
            training: "{}".into(),
            output_offset,
            max_correction_mm,
            trained_rigs: Vec::new(),
            body_frame: None,
        })
        .unwrap()
    }

    /// The two world offsets: the level mean and `robust`.
    fn world_offsets() -> [crate::offset::OutputOffset; 2] {
        use crate::offset::OutputOffset;
        [OutputOffset::WorldLevelMean { level_weights: [0.0, 0.05, 1.0, 1.0] }, OutputOffset::WorldRobust { config: RobustConfig::default() }]
    }

    fn world_offset_model(t: &Topology, offset: crate::offset::OutputOffset) -> FusionModel {
        with_offset(t, [0.25, 0.25, 0.5], offset, Some(10.0))
    }

    #[test]
    fn mlp_path_single_and_batch() {
        let t = Topology::k4abt_32();
        let world = skeleton(&t);
        let views = views_of(&world, &rig());
        let conf = vec![2u8; 96];
        let model = copy_camera0_model(&t);
        let mut f = Fuser::new(t.clone(), vec![0, 1, 2], &rig(), Method::Mlp(Box::new(model.clone())), BoneLengthConfig::default()).unwrap();
        let mut out = FusedFrame::new(32);
        f.fuse(&views, &conf, &mut out).unwrap();
        assert!((0..96).all(|i| (out.positions[i] - world[i]).abs() < 0.1));
        let (mut bp, mut bc, mut bn) = (vec![0.0; 96], vec![0.0; 32], vec![0.0; 96]);
        f.fuse_batch(1, &views, &conf, &mut bp, &mut bc, &mut bn).unwrap();
        assert!((0..96).all(|i| (bp[i] - out.positions[i]).abs() < 1e-3));
        // A model for another rig is refused.
        let e = Fuser::new(t, vec![0, 1, 5], &rig(), Method::Mlp(Box::new(model)), BoneLengthConfig::default()).unwrap_err();
        assert!(e.to_string().contains("[0, 1, 2]"), "{e}");
    }

    #[test]
    fn the_batch_path_is_bit_for_bit_the_single_frame_path() {
        for t in [Topology::k4abt_32(), Topology::kinect_v2_25()] {
            // Every view counts in the output, so a swap decided differently would show.
            batch_matches_single_frames(&t, weighted_views_model(&t, [0.25, 0.25, 0.5]));
            // Residual models over the world fusions, which the fuser computes for them.
            for offset in world_offsets() {
                batch_matches_single_frames(&t, world_offset_model(&t, offset));
                batch_matches_single_frames(&t, in_body_frame(&t, world_offset_model(&t, offset)));
            }
        }
    }

    /// `model` fed in `t`'s body frame.
    fn in_body_frame(t: &Topology, model: FusionModel) -> FusionModel {
        let mut parts = model.parts().clone();
        parts.body_frame = Some(crate::body_frame::BodyFrameJoints::of(t).unwrap());
        FusionModel::from_parts(parts).unwrap()
    }

    /// `model` with every input weighing a little in every output, mixing the axes (so the frame
    /// it sees its input in matters). (Dense weights also round differently in the batch's matrix
    /// product than one frame at a time, so the bit-for-bit test keeps the sparse ones.)
    fn mixing(model: FusionModel) -> FusionModel {
        let mut parts = model.parts().clone();
        for (i, w) in parts.layers[0].weight.iter_mut().enumerate() {
            *w += 0.01 * ((i as f32) * 0.37).sin();
        }
        FusionModel::from_parts(parts).unwrap()
    }

    /// A geometry-free model on a rig whose world is turned and moved, the cameras where they were
    /// relative to the person: the same skeleton, turned and moved alike; a world-frame model with
    /// the same weights is not (and is refused on that rig once it records its training rig).
    #[test]
    fn a_geometry_free_model_serves_a_turned_rig() {
        let t = Topology::k4abt_32();
        let views = views_of(&skeleton(&t), &rig());
        let conf = vec![2u8; 96];
        let turn = RigidTransform { rotation: *Rotation3::from_euler_angles(0.4, -1.2, 0.3).matrix(), translation_mm: Vector3::new(500.0, -300.0, 1200.0) };
        let turned_rig: Vec<RigidTransform> = rig().iter().map(|c| turn.compose(c)).collect();
        let world_model = mixing(world_offset_model(&t, world_offsets()[1]));
        let body_model = in_body_frame(&t, world_model.clone());
        let fused = |model: &FusionModel, rig: &[RigidTransform]| {
            let mut f = Fuser::new(t.clone(), vec![0, 1, 2], rig, Method::Mlp(Box::new(model.clone())), BoneLengthConfig::default()).unwrap();
            let mut out = FusedFrame::new(32);
            f.fuse(&views, &conf, &mut out).unwrap();
            out.positions
        };
        let farthest = |model: &FusionModel| {
            let mut expected = fused(model, &rig());
            turn.apply_in_place(&mut expected);
            expected.iter().zip(fused(model, &turned_rig)).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max)
        };
        assert!(farthest(&body_model) < 0.05, "{}", farthest(&body_model));
        assert!(farthest(&world_model) > 1.0, "{}", farthest(&world_model));
        // Recording its training rig, the world-frame model refuses the turned one; the body-frame one takes it.
        let row_major = |c: &RigidTransform| -> [f64; 16] {
            let m = c.to_matrix4();
            std::array::from_fn(|i| m[(i / 4, i % 4)])
        };
        let trained = vec![rig().iter().map(row_major).collect::<Vec<_>>()];
        for (model, refused) in [(world_model, true), (body_model, false)] {
            let model = FusionModel::from_parts(ModelParts { trained_rigs: trained.clone(), ..model.parts().clone() }).unwrap();
            assert!(model.check_rig(&rig()).is_ok());
            let made = Fuser::new(t.clone(), vec![0, 1, 2], &turned_rig, Method::Mlp(Box::new(model)), BoneLengthConfig::default());
            assert_eq!(made.is_err(), refused);
        }
    }

    /// A world-offset model with its corrections zeroed is the hand-made fuser of its offset
    /// (`confidence` with the offset's weights, or `robust`): the same world fusion, normalised the
    /// same way, and the same root.
    #[test]
    fn a_world_offset_alone_is_the_hand_made_world_fusion() {
        let t = Topology::k4abt_32();
        let views = views_of(&skeleton(&t), &rig());
        let mut views_noisy: Vec<f32> = views.iter().enumerate().map(|(i, v)| v + 20.0 * (i as f32 * 0.71).sin()).collect();
        views_noisy[3 * 40] = f32::NAN;
        // Joint 3 of camera 1 far off: `robust` drops it, a mean would not.
        views_noisy[3 * (32 + 3)] += 300.0;
        let mut conf = vec![2u8; 96];
        (conf[40], conf[7], conf[71]) = (0, 1, 0);
        for offset in world_offsets() {
            let model = world_offset_model(&t, offset).offset_only().unwrap();
            let hand = Method::Hand(offset.world_fuser().unwrap());
            let (mut a, mut b) = (FusedFrame::new(32), FusedFrame::new(32));
            Fuser::new(t.clone(), vec![0, 1, 2], &rig(), Method::Mlp(Box::new(model)), BoneLengthConfig::default()).unwrap().fuse(&views_noisy, &conf, &mut a).unwrap();
            Fuser::new(t.clone(), vec![0, 1, 2], &rig(), hand, BoneLengthConfig::default()).unwrap().fuse(&views_noisy, &conf, &mut b).unwrap();
            let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a.normalized), bits(&b.normalized), "{offset:?}");
            assert_eq!(bits(&a.positions[..3]), bits(&b.positions[..3]), "{offset:?}: the root");
            assert!(a.normalized.iter().all(|v| v.is_finite()));
        }
    }

    /// A network chunk and 19 frames (two tiles and part of a third) of a moving skeleton; view 2
    /// comes mirrored for a stretch, some joints are NONE and NaN: `fuse_batch` must give `fuse`'s
    /// bits frame by frame.
    fn batch_matches_single_frames(t: &Topology, model: FusionModel) {
        let frames = NETWORK_CHUNK + 19;
        let (j, j3) = (t.num_joints(), t.num_joints() * 3);
        let (kj, kj3) = (3 * j, 3 * j3);
        let names: Vec<String> = t.names().iter().map(|n| n.to_uppercase()).collect();
        let twin: Vec<usize> = names
            .iter()
            .map(|n| {
                let other = if n.contains("LEFT") { n.replace("LEFT", "RIGHT") } else { n.replace("RIGHT", "LEFT") };
                names.iter().position(|m| *m == other).unwrap_or(0)
            })
            .enumerate()
            .map(|(i, tw)| if names[i].contains("LEFT") || names[i].contains("RIGHT") { tw } else { i })
            .collect();
        let base = skeleton(t);
        let (mut positions, mut confidence) = (Vec::new(), Vec::new());
        for frame in 0..frames {
            let world: Vec<f32> = base.iter().enumerate().map(|(i, v)| v + 30.0 * ((frame * 3 + i) as f32 * 0.37).sin()).collect();
            let mut views = views_of(&world, &rig());
            let mut conf = vec![2u8; kj];
            if (5..13).contains(&frame) || (NETWORK_CHUNK + 3..NETWORK_CHUNK + 9).contains(&frame) {
                let view: Vec<f32> = views[2 * j3..kj3].to_vec();
                for (joint, &tw) in twin.iter().enumerate() {
                    views[2 * j3 + 3 * joint..2 * j3 + 3 * joint + 3].copy_from_slice(&view[3 * tw..3 * tw + 3]);
                }
            }
            conf[(frame * 7 + 3) % kj] = 1;
            let hidden = (frame * 11) % kj;
            conf[hidden] = 0;
            views[3 * hidden] = f32::NAN;
            positions.extend(views);
            confidence.extend(conf);
        }
        let make = || Fuser::new(t.clone(), vec![0, 1, 2], &rig(), Method::Mlp(Box::new(model.clone())), BoneLengthConfig::default()).unwrap();
        let (mut one, mut batch) = (make(), make());
        let mut out = FusedFrame::new(j);
        let (mut want_p, mut want_c, mut want_n, mut swapped) = (Vec::new(), Vec::new(), Vec::<f32>::new(), false);
        for frame in 0..frames {
            one.fuse(&positions[frame * kj3..(frame + 1) * kj3], &confidence[frame * kj..(frame + 1) * kj], &mut out).unwrap();
            swapped |= one.mirrored_views()[2];
            want_p.extend(&out.positions);
            want_c.extend(&out.confidence);
            want_n.extend(&out.normalized);
        }
        assert!(swapped, "{}: the mirrored view must be swapped back", t.name());
        let (mut bp, mut bc, mut bn) = (vec![0.0; frames * j3], vec![0.0; frames * j], vec![0.0; frames * j3]);
        batch.fuse_batch(frames, &positions, &confidence, &mut bp, &mut bc, &mut bn).unwrap();
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        if let Some(i) = bn.iter().zip(&want_n).position(|(a, b)| a.to_bits() != b.to_bits()) {
            panic!("{}: normalised value {i} (frame {}) differs: batch {} vs one by one {}", t.name(), i / j3, bn[i], want_n[i]);
        }
        assert_eq!(bits(&bn), bits(&want_n));
        assert_eq!(bits(&bc), bits(&want_c));
        assert_eq!(bits(&bp), bits(&want_p));
        assert_eq!(batch.mirrored_views(), one.mirrored_views());
        // The portable build of the batch preparation (what a CPU without AVX2 runs) gives the same.
        let (mut dispatched, mut portable) = (make(), make());
        let (mut scratch_d, mut scratch_p) = (BatchScratch::default(), BatchScratch::default());
        let (mut conf_d, mut conf_p) = (vec![0.0; frames * j], vec![0.0; frames * j]);
        dispatched.prepare_network_inputs(frames, &positions, &confidence, &mut scratch_d, &mut conf_d);
        portable.prepare_network_inputs_with::<false>(frames, &positions, &confidence, &mut scratch_p, &mut conf_p);
        assert_eq!(bits(&scratch_d.inputs), bits(&scratch_p.inputs));
        assert_eq!(bits(&scratch_d.roots), bits(&scratch_p.roots));
        assert_eq!(bits(&conf_d), bits(&conf_p));
        assert_eq!(bits(&scratch_d.offsets), bits(&scratch_p.offsets));
    }

    #[test]
    fn hand_prior_settings_are_checked() {
        let t = Topology::k4abt_32();
        let mut f = Fuser::new(t, vec![0, 1, 2], &rig(), methods().remove(0), BoneLengthConfig::default()).unwrap();
        let bad = HandPriorConfig { weight_unseen: 2.0, ..Default::default() };
        assert!(f.set_hand_prior(Some(bad)).unwrap_err().to_string().contains("hand prior: expected"));
        assert!(f.hand_prior.is_some(), "a refused setting leaves the prior as it was");
        f.set_hand_prior(None).unwrap();
        assert!(f.hand_prior.is_none());
    }

    #[test]
    fn bad_input_is_refused_with_where() {
        let t = Topology::k4abt_32();
        let mut f = Fuser::new(t.clone(), vec![0, 1, 2], &rig(), methods().remove(0), BoneLengthConfig::default()).unwrap();
        let views = views_of(&skeleton(&t), &rig());
        let mut out = FusedFrame::new(32);
        let e = f.fuse(&views[..95], &[2; 96], &mut out).unwrap_err();
        assert!(matches!(e, FuseError::Shape { .. }));
        let mut bad = views.clone();
        bad[3 * 40] = f32::NAN; // camera 1, joint 8
        let e = f.fuse(&bad, &[2; 96], &mut out).unwrap_err().to_string();
        assert!(e.contains("camera 1") && e.contains("HAND_LEFT"), "{e}");
        let mut conf = vec![2u8; 96];
        conf[40] = 0; // NaN with NONE is allowed
        f.fuse(&bad, &conf, &mut out).unwrap();
        conf[5] = 4;
        assert!(f.fuse(&views, &conf, &mut out).unwrap_err().to_string().contains("above HIGH"));
    }

    #[test]
    fn joint_seen_by_nobody_is_nan() {
        let t = Topology::k4abt_32();
        let world = skeleton(&t);
        let views = views_of(&world, &rig());
        let mut conf = vec![2u8; 96];
        for k in 0..3 {
            conf[k * 32 + 9] = 0; // HANDTIP_LEFT, nobody
        }
        let mut f = Fuser::new(t, vec![0, 1, 2], &rig(), methods().remove(1), BoneLengthConfig::default()).unwrap();
        let mut out = FusedFrame::new(32);
        f.fuse(&views, &conf, &mut out).unwrap();
        assert!(out.positions[27].is_nan() && out.confidence[9] == 0.0);
        assert!(out.positions[24].is_finite());
    }
}
