//! The network's input and output layout, `views_normalized_xyzc_v1`.
//!
//! **Input** (n = K·J·4 values, f32), camera-major then joint-major: for camera k (rig order) and
//! joint j, the four values `[x, y, z, c]` at offset `4·(k·J + j)`, where
//! - `x, y, z` (mm) is joint j of camera k's skeleton after the transform into the world and the
//!   kinematic-tree normalisation with the model's reference bone lengths (paper Eq. 2–3): world
//!   orientation, root at the origin;
//! - `c` is the joint's confidence level as a number (0 NONE, 1 LOW, 2 MEDIUM, 3 HIGH);
//! - a joint that is NONE, or whose normalised position is not finite (a NONE joint above it in the
//!   tree), is written as `[0, 0, 0, 0]`.
//!
//! **Output** (m = J·3 values): the fused skeleton in the same normalised space, `[x, y, z]` of joint
//! j at offset `3·j` (mm, root at the origin). It is then rebuilt with the user's bone lengths at the
//! fused root position.
//!
//! The model file stores `input_mean`/`input_std` and `output_mean`/`output_std`: the network sees
//! `(input − input_mean) / input_std` and its raw output `o` means `o · output_std + output_mean`.
//! The loader folds both into the first and last layers, so they cost nothing per frame.

use crate::fusion::is_finite3;

/// Name of this layout in the model file's metadata.
pub const LAYOUT: &str = "views_normalized_xyzc_v1";

/// Values per (camera, joint) in the input.
pub const VALUES_PER_JOINT: usize = 4;

/// Input width for K cameras and J joints.
pub fn input_width(cameras: usize, joints: usize) -> usize {
    cameras * joints * VALUES_PER_JOINT
}

/// Output width for J joints.
pub fn output_width(joints: usize) -> usize {
    joints * 3
}

/// Write the input of one frame: `normalized` `[K*J*3]` (per-view normalised skeletons), `confidence`
/// `[K*J]` → `out` `[K*J*4]`.
pub fn write_input(normalized: &[f32], confidence: &[u8], out: &mut [f32]) {
    let (points, _) = normalized.as_chunks::<3>();
    write_input_points(points.iter().copied(), confidence.iter().copied(), out);
}

/// [`write_input`] from the normalised points `[K*J]` and their levels `[K*J]` one by one, wherever
/// they are stored (e.g. a lane of a [`crate::lanes`] tile).
#[inline]
pub fn write_input_points(points: impl IntoIterator<Item = [f32; 3]>, levels: impl IntoIterator<Item = u8>, out: &mut [f32]) {
    let (values, _) = out.as_chunks_mut::<VALUES_PER_JOINT>();
    for ((o, p), c) in values.iter_mut().zip(points).zip(levels) {
        // A select, not a branch per joint.
        *o = if (c > 0) & is_finite3(p) { [p[0], p[1], p[2], f32::from(c)] } else { [0.0; VALUES_PER_JOINT] };
    }
}

/// Per joint, the highest level among the views where it is valid, read off one frame's input:
/// `input` `[K*J*4]` (as [`write_input`] wrote it, `c` = 0 where invalid) → `out` `[J]`, 0 where no
/// view carried the joint. Reading the written `c` saves a second pass over the positions.
pub fn highest_levels(input: &[f32], joints: usize, out: &mut [f32]) {
    let out = &mut out[..joints];
    out.fill(0.0);
    for view in input.chunks_exact(joints * VALUES_PER_JOINT) {
        for (o, value) in out.iter_mut().zip(view.chunks_exact(VALUES_PER_JOINT)) {
            *o = o.max(value[3]);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn layout_zeroes_none_and_nan() {
        let p = [1.0, 2.0, 3.0, f32::NAN, 0.0, 0.0, 4.0, 5.0, 6.0];
        let mut out = [9.0; 12];
        write_input(&p, &[2, 1, 0], &mut out);
        assert_eq!(out, [1.0, 2.0, 3.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        // Two views of one joint each: the valid view's level; none valid gives 0.
        let mut levels = [9.0; 3];
        highest_levels(&out, 1, &mut levels[..1]);
        assert_eq!(levels[0], 2.0);
        highest_levels(&out, 3, &mut levels);
        assert_eq!(levels, [2.0, 0.0, 0.0]);
        assert_eq!(input_width(3, 32), 384);
        assert_eq!(output_width(32), 96);
    }
}
