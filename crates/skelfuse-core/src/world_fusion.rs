//! A hand-made fusion in the world, then normalised: how the `mean`, `confidence` and `robust`
//! fusers and a residual network's `world_level_mean_v1` offset fuse the views (DESIGN §4 step 4).
//!
//! The K world views (after the mirrored-view fix) are fused joint by joint with a
//! [`HandFuser`], and the fused skeleton is then normalised once on the kinematic tree (paper
//! Eq. 2–3) with the reference bone lengths.
//!
//! Why this order rather than normalising every view first and fusing the normalised views: the
//! normalisation turns the noise of a bone's two ends into noise of its direction, which for a
//! short bone with noisy ends (wrist → hand → hand tip, head → nose) is large and no longer
//! averages out; and a joint's normalised position carries the direction errors of every bone
//! above it in that view. Averaging the points first and taking the directions of the averaged
//! skeleton measured 4–23 % lower world MPJPE for the `confidence` fuser on simulated motions and
//! real motion capture (docs/learning.md).
//!
//! A joint that no view reports (every view NONE) still needs a place, or the normalisation would
//! lose everything below it: it takes the plain mean of its (predicted) positions in the views that
//! track a body (some joint above NONE), and keeps the fused confidence 0, so it is reported as
//! unseen. Only when no view tracks a body is it NaN.

use crate::fusion::{is_finite3, HandFuser};
use crate::normalize::normalize_into;
use crate::topology::Topology;

/// Fuse one frame's K world views with `fuser` and normalise the result.
///
/// `view_point(v, j)` gives view v's joint j: its world point (mm) and its level. `reference_mm`
/// `[J]` are the bone lengths of the normalised space. Writes `fused_world` `[J*3]` (world mm, the
/// fused skeleton before normalising), `out_normalized` `[J*3]` (root at the origin) and
/// `out_confidence` `[J]` (the fuser's fused level; 0 where no view reported the joint).
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn fuse_and_normalize(
    fuser: &HandFuser,
    topology: &Topology,
    reference_mm: &[f32],
    cameras: usize,
    view_point: impl Fn(usize, usize) -> ([f32; 3], u8),
    fused_world: &mut [f32],
    out_normalized: &mut [f32],
    out_confidence: &mut [f32],
) {
    let joints = topology.num_joints();
    let mut unreported = false;
    for j in 0..joints {
        let (p, level) = fuser.fuse_joint_views((0..cameras).map(|v| view_point(v, j)));
        fused_world[3 * j..3 * j + 3].copy_from_slice(&p);
        out_confidence[j] = level;
        unreported |= level == 0.0;
    }
    if unreported {
        place_unreported(cameras, joints, &view_point, fused_world, out_confidence);
    }
    normalize_into(topology, fused_world, reference_mm, out_normalized);
}

/// Joints with fused level 0: the plain mean of their finite points in the views that track a body.
fn place_unreported(cameras: usize, joints: usize, view_point: &impl Fn(usize, usize) -> ([f32; 3], u8), fused_world: &mut [f32], confidence: &[f32]) {
    let tracked: Vec<bool> = (0..cameras).map(|v| (0..joints).any(|j| view_point(v, j).1 > 0)).collect();
    for j in (0..joints).filter(|&j| confidence[j] == 0.0) {
        let (mut sum, mut count) = ([0.0f32; 3], 0.0f32);
        for v in (0..cameras).filter(|&v| tracked[v]) {
            let (p, _) = view_point(v, j);
            if is_finite3(p) {
                sum = [sum[0] + p[0], sum[1] + p[1], sum[2] + p[2]];
                count += 1.0;
            }
        }
        let place = if count > 0.0 { [sum[0] / count, sum[1] / count, sum[2] / count] } else { [f32::NAN; 3] };
        fused_world[3 * j..3 * j + 3].copy_from_slice(&place);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::fusion::ConfidenceWeights;

    /// A chain root → a → b along x with reference lengths 10 and 5.
    fn chain() -> Topology {
        Topology::new("chain", vec!["root".into(), "a".into(), "b".into()], vec![-1, 0, 1], vec![0.0, 10.0, 5.0]).unwrap()
    }

    fn run(points: &[[f32; 3]], levels: &[u8], cameras: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let t = chain();
        let (mut world, mut normalized, mut confidence) = (vec![0.0; 9], vec![0.0; 9], vec![0.0; 3]);
        let fuser = HandFuser::Confidence(ConfidenceWeights { per_level: [0.0, 0.05, 1.0, 1.0] });
        fuse_and_normalize(&fuser, &t, t.reference_bone_lengths_mm(), cameras, |v, j| (points[v * 3 + j], levels[v * 3 + j]), &mut world, &mut normalized, &mut confidence);
        (world, normalized, confidence)
    }

    #[test]
    fn averages_the_points_then_takes_the_directions() {
        // Two views of b, off the x axis on opposite sides: each view alone points a → b 45° away
        // from x, their average lies on it.
        let points = [[100.0, 0.0, 0.0], [120.0, 0.0, 0.0], [130.0, 10.0, 0.0], [100.0, 0.0, 0.0], [120.0, 0.0, 0.0], [130.0, -10.0, 0.0]];
        let (world, normalized, confidence) = run(&points, &[2; 6], 2);
        assert_eq!(&world[6..], &[130.0, 0.0, 0.0]);
        assert_eq!(normalized, vec![0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 15.0, 0.0, 0.0]);
        assert_eq!(confidence, vec![2.0; 3]);
    }

    #[test]
    fn an_unreported_joint_keeps_its_place_and_level_zero() {
        // Joint a is NONE in both views: placed at the mean of its predictions, so b below it keeps
        // its direction; a view without a body (all NONE, zeros) takes no part.
        let points = [[0.0; 3], [12.0, 0.0, 0.0], [12.0, 5.0, 0.0], [0.0; 3], [8.0, 0.0, 0.0], [8.0, 5.0, 0.0], [0.0; 3], [0.0; 3], [0.0; 3]];
        let levels = [2, 0, 2, 2, 0, 2, 0, 0, 0];
        let (world, normalized, confidence) = run(&points, &levels, 3);
        assert_eq!(&world[3..6], &[10.0, 0.0, 0.0]);
        assert_eq!(normalized, vec![0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 10.0, 5.0, 0.0]);
        assert_eq!(confidence, vec![2.0, 0.0, 2.0]);
        // No view tracks a body: NaN everywhere, level 0.
        let (world, normalized, confidence) = run(&[[0.0; 3]; 3], &[0; 3], 1);
        assert!(world.iter().chain(&normalized[3..]).all(|v| v.is_nan()));
        assert_eq!(confidence, vec![0.0; 3]);
    }
}
