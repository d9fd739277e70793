//! The plausibility gate: a joint no depth camera could have tracked does not move the fusion.
//!
//! The Azure Kinect's longest depth mode (NFOV 2×2 binned) reaches 5.46 m, the Orbbec Femto's the
//! same; a body tracker fits its skeleton to that depth, so a joint it reports much farther from the
//! camera is not a measurement but garbage (a corrupt frame, a
//! hostile sender: one camera reporting every joint at 1e10 mm moved `robust` by 24.8 m). Such a
//! joint is treated as NONE (not reported) from the first step of the pipeline on — for the bone
//! lengths, the fusion, the memory and the network alike — whatever level it came with.

/// Farthest a tracked joint may be from its camera (mm): about twice the longest depth mode's
/// range, so a limb at the edge of the range, or a LOW guess beyond it, still counts.
pub const MAX_JOINT_DISTANCE_MM: f32 = 12_000.0;

/// Whether a joint at `p` (camera frame, mm) is one a depth camera could have tracked: within
/// [`MAX_JOINT_DISTANCE_MM`] of it. (Not whether it is in front of the camera: a rig given in the
/// wrong convention, or a test's, is not garbage to be dropped.)
pub fn plausible(p: [f32; 3]) -> bool {
    p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= MAX_JOINT_DISTANCE_MM * MAX_JOINT_DISTANCE_MM
}

/// `gated` `[N]`: `confidence` `[N]` with NONE wherever the joint (`positions` `[N*3]`, camera
/// frame mm) is not [`plausible`]; the number of joints set to NONE that had a level.
pub fn gate_into(positions: &[f32], confidence: &[u8], gated: &mut [u8]) -> usize {
    let mut dropped = 0;
    for ((g, &c), p) in gated.iter_mut().zip(confidence).zip(positions.chunks_exact(3)) {
        let keep = c == 0 || plausible([p[0], p[1], p[2]]);
        dropped += usize::from(!keep);
        *g = if keep { c } else { 0 };
    }
    dropped
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn joints_beyond_the_range_become_none() {
        let positions = [0.0, 0.0, 2500.0, 1e10, 0.0, 1e10, 9000.0, 9000.0, 0.0, 0.0, 0.0, 11_000.0, f32::NAN, 0.0, 0.0, 100.0, 200.0, -50.0];
        let confidence = [2, 2, 1, 2, 0, 2];
        let mut gated = [9; 6];
        assert_eq!(gate_into(&positions, &confidence, &mut gated), 2);
        assert_eq!(gated, [2, 0, 0, 2, 0, 2], "a NONE joint (NaN allowed) stays NONE and is not counted");
    }
}
