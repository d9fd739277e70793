//! The output offset of a fusion model: a fixed fusion of the network's own input that its output
//! is added to.
//!
//! A *direct* model (the paper's, [`OutputOffset::None`]) outputs the fused normalised skeleton. A
//! *residual* model outputs a correction to a hand-made fusion of the views' normalised positions,
//! read from the input itself (the [`crate::features`] layout):
//!
//! - [`OutputOffset::ViewsLevelMean`]: per joint, the mean of the views weighted by their confidence
//!   level, a pass over K·J values: `output[3j + a] = network(input)[3j + a] + Σ_k w[c_kj] · x_kja /
//!   Σ_k w[c_kj]`, where `x_kj` and `c_kj` are the input's `[x, y, z]` and `c` of camera k, joint j;
//! - [`OutputOffset::ViewsRobust`]: per joint, the `robust` fuser's result ([`crate::fusion`]: the
//!   weighted geometric median of the views, views beyond the inlier distance down-weighted) on the
//!   normalised views.
//!
//! A joint no view reports gets `+ 0`.
//!
//! Two offsets are not read off the input: [`OutputOffset::WorldLevelMean`] and
//! [`OutputOffset::WorldRobust`], the same level mean and `robust` fusion taken over the views'
//! *world* points and normalised afterwards ([`crate::world_fusion`]), which measured better than
//! fusing the normalised views (docs/learning.md). Only the fuser has the world views, so it computes
//! these offsets ([`OutputOffset::world_fuser`]) and hands them to
//! [`crate::model::FusionModel::forward_with`]; [`OutputOffset::add_to`] adds nothing for them.
//!
//! Why: a network that outputs the skeleton outright learns a pose prior as much as a fusion rule
//! and is far off on motions it was not trained on; a network that corrects a fusion of the views
//! starts from that fusion and stays near it where its training says nothing (docs/learning.md).

use crate::features::VALUES_PER_JOINT;
use crate::fusion::{ConfidenceWeights, HandFuser, RobustConfig};

/// Most Weiszfeld iterations a robust offset may ask for (the `robust` fuser's default is 4).
pub const MAX_ROBUST_ITERATIONS: usize = 100;

/// Name of a direct model's offset in the model file's `output_offset` metadata.
pub const NONE: &str = "none";
/// Name of the confidence-level mean of the views.
pub const VIEWS_LEVEL_MEAN: &str = "views_level_mean_v1";
/// Name of the `robust` fusion of the views.
pub const VIEWS_ROBUST: &str = "views_robust_v1";
/// Name of the confidence-level mean of the world views, normalised after fusing.
pub const WORLD_LEVEL_MEAN: &str = "world_level_mean_v1";
/// Name of the `robust` fusion of the world views, normalised after fusing.
pub const WORLD_ROBUST: &str = "world_robust_v1";
/// Every offset name a model file may carry.
pub const NAMES: [&str; 5] = [NONE, VIEWS_LEVEL_MEAN, VIEWS_ROBUST, WORLD_LEVEL_MEAN, WORLD_ROBUST];

/// What a model's network output is added to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OutputOffset {
    /// Nothing: the network outputs the skeleton (the paper's network).
    None,
    /// The per-joint mean of the views weighted by `level_weights[c]` for confidence level c
    /// (NONE, LOW, MEDIUM, HIGH); `level_weights[0]` is 0.
    ViewsLevelMean {
        /// Weight per confidence level, all finite and ≥ 0, NONE's 0, some > 0.
        level_weights: [f32; 4],
    },
    /// The `robust` fuser ([`crate::fusion::HandFuser::Robust`]) of the normalised views.
    ViewsRobust {
        /// Its level weights, inlier distance (mm, normalised space) and iterations.
        config: RobustConfig,
    },
    /// The per-joint mean of the *world* views weighted by `level_weights[c]`, normalised after
    /// fusing ([`crate::world_fusion`]); computed by the fuser, not from the input.
    WorldLevelMean {
        /// Weight per confidence level, as for [`OutputOffset::ViewsLevelMean`].
        level_weights: [f32; 4],
    },
    /// The `robust` fuser on the *world* views, normalised after fusing ([`crate::world_fusion`]);
    /// computed by the fuser, not from the input.
    WorldRobust {
        /// Its level weights, inlier distance (mm, world) and iterations.
        config: RobustConfig,
    },
}

impl OutputOffset {
    /// The name stored in the model file.
    pub fn name(&self) -> &'static str {
        match self {
            OutputOffset::None => NONE,
            OutputOffset::ViewsLevelMean { .. } => VIEWS_LEVEL_MEAN,
            OutputOffset::ViewsRobust { .. } => VIEWS_ROBUST,
            OutputOffset::WorldLevelMean { .. } => WORLD_LEVEL_MEAN,
            OutputOffset::WorldRobust { .. } => WORLD_ROBUST,
        }
    }

    /// The offset called `name` with its settings, checked: level weights for every residual
    /// offset ([`Self::check_level_weights`]); for the robust ones also an inlier distance that is
    /// finite and > 0 and 1 to [`MAX_ROBUST_ITERATIONS`] iterations (`robust`, None for the others).
    /// The error says what was expected.
    pub fn from_settings(name: &str, level_weights: Option<&[f32]>, robust: Option<(f32, usize)>) -> Result<OutputOffset, String> {
        let is_robust = matches!(name, VIEWS_ROBUST | WORLD_ROBUST);
        if !NAMES.contains(&name) {
            return Err(format!("an output offset of {NAMES:?}, got {name:?} (a newer skelfuse may know more)"));
        }
        if name == NONE {
            return match (level_weights, robust) {
                (None, None) => Ok(OutputOffset::None),
                _ => Err(format!("no settings for {NONE:?} (only a residual offset takes them)")),
            };
        }
        if robust.is_some() != is_robust {
            return Err(if is_robust {
                format!("an inlier distance and iterations for {name:?}")
            } else {
                format!("no inlier distance or iterations for {name:?} (only {VIEWS_ROBUST:?} and {WORLD_ROBUST:?} take them)")
            });
        }
        let level_weights = Self::check_level_weights(level_weights.ok_or_else(|| format!("4 level weights (NONE, LOW, MEDIUM, HIGH) for {name:?}"))?)?;
        let config = |(inlier_distance_mm, iterations): (f32, usize)| -> Result<RobustConfig, String> {
            if !(inlier_distance_mm.is_finite() && inlier_distance_mm > 0.0) {
                return Err(format!("an inlier distance > 0 mm, got {inlier_distance_mm}"));
            }
            if !(1..=MAX_ROBUST_ITERATIONS).contains(&iterations) {
                return Err(format!("1 to {MAX_ROBUST_ITERATIONS} iterations, got {iterations}"));
            }
            Ok(RobustConfig { weights: ConfidenceWeights { per_level: level_weights }, inlier_distance_mm, iterations })
        };
        match (name, robust) {
            (VIEWS_LEVEL_MEAN, None) => Ok(OutputOffset::ViewsLevelMean { level_weights }),
            (WORLD_LEVEL_MEAN, None) => Ok(OutputOffset::WorldLevelMean { level_weights }),
            (VIEWS_ROBUST, Some(r)) => Ok(OutputOffset::ViewsRobust { config: config(r)? }),
            (WORLD_ROBUST, Some(r)) => Ok(OutputOffset::WorldRobust { config: config(r)? }),
            (other, r) => Err(format!("settings that fit {other:?}, got inlier distance and iterations {r:?}")),
        }
    }

    /// This offset's settings, as [`Self::from_settings`] takes them.
    pub fn settings(&self) -> (Option<[f32; 4]>, Option<(f32, usize)>) {
        match self {
            OutputOffset::None => (None, None),
            OutputOffset::ViewsLevelMean { level_weights } | OutputOffset::WorldLevelMean { level_weights } => (Some(*level_weights), None),
            OutputOffset::ViewsRobust { config } | OutputOffset::WorldRobust { config } => {
                (Some(config.weights.per_level), Some((config.inlier_distance_mm, config.iterations)))
            }
        }
    }

    /// For an offset the fuser computes from the world views, the hand-made fusion it is
    /// ([`crate::world_fusion`]); None for the offsets read off the input.
    pub fn world_fuser(&self) -> Option<HandFuser> {
        match self {
            OutputOffset::WorldLevelMean { level_weights } => Some(HandFuser::Confidence(ConfidenceWeights { per_level: *level_weights })),
            OutputOffset::WorldRobust { config } => Some(HandFuser::Robust(*config)),
            _ => None,
        }
    }

    /// Why these level weights cannot be used, if they cannot.
    pub fn check_level_weights(level_weights: &[f32]) -> Result<[f32; 4], String> {
        let w: [f32; 4] = level_weights.try_into().map_err(|_| format!("4 weights (NONE, LOW, MEDIUM, HIGH), got {}", level_weights.len()))?;
        if w.iter().any(|v| !v.is_finite() || *v < 0.0) || w[0] != 0.0 || w.iter().all(|v| *v == 0.0) {
            return Err(format!("finite weights >= 0 with NONE's 0 and some > 0, got {w:?}"));
        }
        Ok(w)
    }

    /// Add the offset of each of `frames` inputs (`input` `[frames * K*J*4]`) to its output
    /// (`output` `[frames * J*3]`); `joints` is J. Nothing for the world offsets
    /// ([`Self::world_fuser`]), which the input does not carry.
    pub fn add_to(&self, input: &[f32], frames: usize, joints: usize, output: &mut [f32]) {
        if frames == 0 || joints == 0 {
            return;
        }
        match self {
            OutputOffset::None | OutputOffset::WorldLevelMean { .. } | OutputOffset::WorldRobust { .. } => {}
            OutputOffset::ViewsLevelMean { level_weights } => add_level_mean(level_weights, input, frames, joints, output),
            OutputOffset::ViewsRobust { config } => add_robust(config, input, frames, joints, output),
        }
    }
}

/// The input's level `c` as a confidence level; anything but 0..=3 (never written) counts as NONE.
#[inline]
fn level_of(c: f32) -> u8 {
    if (0.0..=3.0).contains(&c) { c as u8 } else { 0 }
}

fn add_robust(config: &RobustConfig, input: &[f32], frames: usize, joints: usize, output: &mut [f32]) {
    let (frame_in, frame_out) = (input.len() / frames, joints * 3);
    let cameras = frame_in / (joints * VALUES_PER_JOINT);
    let fuser = HandFuser::Robust(*config);
    for (x, out) in input.chunks_exact(frame_in).zip(output.chunks_exact_mut(frame_out)) {
        for (j, o) in out.chunks_exact_mut(3).enumerate() {
            let views = (0..cameras).map(|k| {
                let v = &x[VALUES_PER_JOINT * (k * joints + j)..][..VALUES_PER_JOINT];
                ([v[0], v[1], v[2]], level_of(v[3]))
            });
            let (fused, level) = fuser.fuse_joint_views(views);
            if level > 0.0 {
                for (o, f) in o.iter_mut().zip(fused) {
                    *o += f;
                }
            }
        }
    }
}

fn add_level_mean(level_weights: &[f32; 4], input: &[f32], frames: usize, joints: usize, output: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::path() >= crate::simd::SimdPath::Avx2 {
            // SAFETY: the process's path is one the CPU runs: AVX2 or wider.
            unsafe { add_level_mean_avx2(level_weights, input, frames, joints, output) };
            return;
        }
    }
    add_level_mean_portable(level_weights, input, frames, joints, output);
}

fn add_level_mean_portable(level_weights: &[f32; 4], input: &[f32], frames: usize, joints: usize, output: &mut [f32]) {
    let (frame_in, frame_out) = (input.len() / frames, joints * 3);
    for (x, out) in input.chunks_exact(frame_in).zip(output.chunks_exact_mut(frame_out)) {
        for (j, o) in out.chunks_exact_mut(3).enumerate() {
            add_joint_level_mean(level_weights, x, joints, j, o);
        }
    }
}

/// One joint of [`add_level_mean`]: `x` is one frame's input, `o` joint j's `[x, y, z]` output.
#[inline]
fn add_joint_level_mean(level_weights: &[f32; 4], x: &[f32], joints: usize, j: usize, o: &mut [f32]) {
    let (mut sum, mut weight) = ([0.0f32; 3], 0.0f32);
    for view in x.chunks_exact(joints * VALUES_PER_JOINT) {
        let v = &view[VALUES_PER_JOINT * j..][..VALUES_PER_JOINT];
        let w = level_weights[usize::from(level_of(v[3]))];
        for (s, value) in sum.iter_mut().zip(&v[..3]) {
            *s += w * value;
        }
        weight += w;
    }
    if weight > 0.0 {
        for (o, s) in o.iter_mut().zip(sum) {
            *o += s / weight;
        }
    }
}

/// [`add_level_mean_portable`] in AVX2, two joints' `[x, y, z, c]` per register: each joint's
/// weight looked up from its level by a lane permute, the weighted sums kept in the same layout
/// (the fourth lane sums the weights) over the views in camera order, then one division per value.
/// The same operations on every value in the same order, so the same bits. An odd last joint goes
/// through the scalar code.
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn add_level_mean_avx2(level_weights: &[f32; 4], input: &[f32], frames: usize, joints: usize, output: &mut [f32]) {
    use std::arch::x86_64::*;
    let (frame_in, frame_out) = (input.len() / frames, joints * 3);
    let view_in = joints * VALUES_PER_JOINT;
    let pairs = joints / 2;
    let table = _mm256_setr_ps(level_weights[0], level_weights[1], level_weights[2], level_weights[3], 0.0, 0.0, 0.0, 0.0);
    let (zero, three) = (_mm256_setzero_ps(), _mm256_set1_ps(3.0));
    let mut sums = vec![zero; pairs];
    for (x, out) in input.chunks_exact(frame_in).zip(output.chunks_exact_mut(frame_out)) {
        sums.fill(zero);
        for view in x.chunks_exact(view_in) {
            for (p, s) in sums.iter_mut().enumerate() {
                // SAFETY: the 8 values of joints 2p and 2p + 1 < joints, within the view.
                let v = unsafe { _mm256_loadu_ps(view.as_ptr().add(8 * p)) };
                // Each joint's level in its four lanes, and its weight as `level_of` gives it: the
                // table entry of the level's whole part, 0 outside [0, 3] (NaN included).
                let c = _mm256_permute_ps::<0xFF>(v);
                let known = _mm256_and_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(c, zero), _mm256_cmp_ps::<_CMP_LE_OQ>(c, three));
                let w = _mm256_and_ps(_mm256_permutevar8x32_ps(table, _mm256_cvttps_epi32(c)), known);
                // [w·x, w·y, w·z, w] onto the sums.
                *s = _mm256_add_ps(*s, _mm256_blend_ps::<0x88>(_mm256_mul_ps(w, v), w));
            }
        }
        let (points, _) = out.as_chunks_mut::<3>();
        for (pair, s) in points.chunks_exact_mut(2).zip(&sums) {
            let (mut sum, mut mean) = ([0.0f32; 8], [0.0f32; 8]);
            // SAFETY: 8 f32 into 8-f32 arrays.
            unsafe {
                _mm256_storeu_ps(sum.as_mut_ptr(), *s);
                _mm256_storeu_ps(mean.as_mut_ptr(), _mm256_div_ps(*s, _mm256_permute_ps::<0xFF>(*s)));
            }
            for ((o, sum), mean) in pair.iter_mut().zip(sum.chunks_exact(4)).zip(mean.chunks_exact(4)) {
                if sum[3] > 0.0 {
                    o.iter_mut().zip(mean).for_each(|(o, m)| *o += m);
                }
            }
        }
        if joints % 2 == 1 {
            add_joint_level_mean(level_weights, x, joints, joints - 1, &mut out[3 * (joints - 1)..]);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn weighted_mean_of_the_views_per_joint() {
        // K = 2, J = 2: joint 0 seen MEDIUM by both, joint 1 LOW by camera 0 and NONE by camera 1.
        let input = [
            10.0, 0.0, 0.0, 2.0, /* */ 5.0, 5.0, 5.0, 1.0, // camera 0
            30.0, 0.0, 6.0, 2.0, /* */ 0.0, 0.0, 0.0, 0.0, // camera 1
        ];
        let offset = OutputOffset::ViewsLevelMean { level_weights: [0.0, 0.5, 1.0, 1.0] };
        let mut out = [1.0; 6];
        offset.add_to(&input, 1, 2, &mut out);
        assert_eq!(out, [21.0, 1.0, 4.0, 6.0, 6.0, 6.0]);
        // Nothing seen: nothing added; a direct model adds nothing at all.
        let mut out = [1.0; 6];
        offset.add_to(&[0.0; 16], 1, 2, &mut out);
        assert_eq!(out, [1.0; 6]);
        OutputOffset::None.add_to(&input, 1, 2, &mut out);
        assert_eq!(out, [1.0; 6]);
    }

    #[test]
    fn frames_are_independent() {
        let one = [1.0, 2.0, 3.0, 2.0, 7.0, 8.0, 9.0, 3.0];
        let two: Vec<f32> = one.iter().chain(&[0.0; 8]).copied().collect();
        let offset = OutputOffset::ViewsLevelMean { level_weights: [0.0, 0.05, 1.0, 1.0] };
        let mut out = vec![0.0; 6];
        offset.add_to(&two, 2, 1, &mut out);
        assert_eq!(&out[..3], &[4.0, 5.0, 6.0]);
        assert_eq!(&out[3..], &[0.0; 3]);
    }

    #[test]
    fn robust_offset_is_the_robust_fuser_on_the_views() {
        // K = 3, J = 2: joint 0 seen by all three, camera 2 far off; joint 1 seen by none.
        let input = [
            10.0, 0.0, 0.0, 2.0, /* */ 0.0, 0.0, 0.0, 0.0, // camera 0
            14.0, 2.0, 0.0, 2.0, /* */ 0.0, 0.0, 0.0, 0.0, // camera 1
            400.0, 0.0, 0.0, 1.0, /* */ 0.0, 0.0, 0.0, 0.0, // camera 2
        ];
        let offset = OutputOffset::from_settings(VIEWS_ROBUST, Some(&[0.0, 0.25, 0.6, 1.0]), Some((100.0, 4))).unwrap();
        let mut out = [1.0; 6];
        offset.add_to(&input, 1, 2, &mut out);
        let points = [10.0, 0.0, 0.0, 14.0, 2.0, 0.0, 400.0, 0.0, 0.0];
        let OutputOffset::ViewsRobust { config } = offset else { panic!("not robust") };
        let (expected, _) = HandFuser::Robust(config).fuse_joint(3, 1, 0, &points, &[2, 2, 1]);
        assert_eq!(&out[..3], &[expected[0] + 1.0, expected[1] + 1.0, expected[2] + 1.0]);
        assert!(expected[0] < 20.0, "the far LOW view dragged the consensus: {expected:?}");
        assert_eq!(&out[3..], &[1.0; 3]);
        assert_eq!(offset.name(), VIEWS_ROBUST);
    }

    /// Every offset is made from its name and settings and gives them back; settings that do not
    /// fit the offset are refused, saying what was expected.
    #[test]
    fn offsets_round_trip_through_their_settings() {
        let w = [0.0, 0.25, 0.6, 1.0];
        for name in NAMES {
            let robust = matches!(name, VIEWS_ROBUST | WORLD_ROBUST).then_some((50.0, 4));
            let weights = (name != NONE).then_some(&w[..]);
            let offset = OutputOffset::from_settings(name, weights, robust).unwrap();
            assert_eq!(offset.name(), name);
            let (back_weights, back_robust) = offset.settings();
            assert_eq!((back_weights.as_ref().map(|b| &b[..]), back_robust), (weights, robust));
            assert_eq!(offset.world_fuser().is_some(), name.starts_with("world_"), "{name}");
        }
        let err = |name, weights: Option<&[f32]>, robust| OutputOffset::from_settings(name, weights, robust).unwrap_err();
        assert!(err(WORLD_ROBUST, Some(&w), Some((0.0, 4))).contains("inlier distance"));
        assert!(err(VIEWS_ROBUST, Some(&w), Some((100.0, 0))).contains("iterations"));
        assert!(err(WORLD_ROBUST, Some(&w), None).contains("inlier distance and iterations"));
        assert!(err(WORLD_LEVEL_MEAN, Some(&w), Some((50.0, 4))).contains("no inlier distance"));
        assert!(err(VIEWS_ROBUST, Some(&[1.0, 0.25, 0.6, 1.0]), Some((100.0, 4))).contains("NONE's 0"));
        assert!(err(WORLD_LEVEL_MEAN, None, None).contains("4 level weights"));
        assert!(err(NONE, Some(&w), None).contains("only a residual"));
        assert!(err("world_magic_v9", Some(&w), None).contains("newer skelfuse"));
        let robust = OutputOffset::from_settings(WORLD_ROBUST, Some(&w), Some((50.0, 4))).unwrap();
        assert_eq!(robust.world_fuser(), Some(HandFuser::Robust(RobustConfig::default())));
    }

    /// The AVX2 level mean is the scalar one, bit for bit, for odd and even joint counts and any
    /// level value (fractions, out of range, NaN).
    #[test]
    fn level_mean_builds_agree() {
        let w = [0.0, 0.05, 1.0, 0.7];
        let levels = [0.0, 1.0, 2.0, 3.0, 0.5, 2.99, 3.01, -1.0, f32::NAN, f32::INFINITY, 1.0, 2.0, 2.0];
        for joints in [1, 2, 25, 32] {
            let (frames, cameras) = (3, 3);
            let input: Vec<f32> = (0..frames * cameras * joints * 4)
                .map(|i| if i % 4 == 3 { levels[(i / 4 * 7 + i / 13) % levels.len()] } else { (i as f32 * 0.37).sin() * 500.0 })
                .collect();
            let mut want = vec![1.5; frames * joints * 3];
            add_level_mean_portable(&w, &input, frames, joints, &mut want);
            let mut got = vec![1.5; frames * joints * 3];
            add_level_mean(&w, &input, frames, joints, &mut got);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(&want), "{joints} joints");
            assert!(want.iter().any(|&v| v != 1.5));
        }
    }

    #[test]
    fn level_weights_are_checked() {
        assert!(OutputOffset::check_level_weights(&[0.0, 0.05, 1.0, 1.0]).is_ok());
        for bad in [&[0.0, 1.0, 1.0][..], &[0.1, 1.0, 1.0, 1.0], &[0.0; 4], &[0.0, -1.0, 1.0, 1.0], &[0.0, f32::NAN, 1.0, 1.0]] {
            assert!(OutputOffset::check_level_weights(bad).is_err(), "{bad:?}");
        }
    }
}
