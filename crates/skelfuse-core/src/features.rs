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
//! A geometry-free model (`input_frame` `body_v1`) turns each frame's `x, y, z` (and its output)
//! into the body's frame inside the model ([`crate::body_frame`]); the layout is the same.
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

/// [`write_input`] and [`highest_levels`] for every frame of a tile ([`crate::lanes`]):
/// `normalized` `[K*J*3]` rows and `levels` `[K*J]` rows of `lanes` frames → `inputs`
/// `[lanes * n]` (frame after frame) and `highest` `[lanes * J]`. The same values, bit for bit, as
/// frame by frame.
pub fn write_tile_inputs<const N: usize>(normalized: &[[f32; N]], levels: &[[u8; N]], lanes: usize, joints: usize, inputs: &mut [f32], highest: &mut [f32]) {
    let n = levels.len() * VALUES_PER_JOINT;
    for lane in 0..lanes.min(N) {
        let input = &mut inputs[lane * n..(lane + 1) * n];
        write_input_points(crate::lanes::points(normalized, lane), levels.iter().map(|row| row[lane]), input);
        highest_levels(input, joints, &mut highest[lane * joints..(lane + 1) * joints]);
    }
}

/// [`write_tile_inputs`] for 8-lane tiles in AVX2: per joint view, the tile's x, y, z and level rows
/// are masked where the joint is invalid and transposed in registers into the eight frames'
/// `[x, y, z, c]`, instead of picked lane by lane; the highest levels are kept as lanes too, in
/// `best` (`[J]` rows, scratch).
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub unsafe fn write_tile_inputs_avx2(normalized: &[[f32; 8]], levels: &[[u8; 8]], lanes: usize, joints: usize, inputs: &mut [f32], highest: &mut [f32], best: &mut Vec<[f32; 8]>) {
    use std::arch::x86_64::*;
    let points = levels.len();
    let n = points * VALUES_PER_JOINT;
    let lanes = lanes.min(8);
    assert!(normalized.len() == points * 3 && joints > 0 && points.is_multiple_of(joints), "tile rows: {} coordinates for {points} points of {joints} joints", normalized.len());
    assert!(inputs.len() >= lanes * n && highest.len() >= lanes * joints, "tile outputs too short");
    let zero = _mm256_setzero_ps();
    best.clear();
    best.resize(joints, [0.0; 8]);
    for (i, (xyz, level)) in normalized.chunks_exact(3).zip(levels).enumerate() {
        // SAFETY: the rows are 8 f32 (32 bytes) and 8 bytes; every store below is at
        // inputs[lane * n + 4 * i .. + 4] with lane < lanes and i < points, within the asserted length.
        unsafe {
            let [x, y, z] = [0, 1, 2].map(|a| _mm256_loadu_ps(xyz[a].as_ptr()));
            let c = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_loadl_epi64(level.as_ptr().cast())));
            // is_finite3 (x·0 + y·0 + z·0 == 0) and level > 0, per lane.
            let finite = _mm256_cmp_ps::<_CMP_EQ_OQ>(
                _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(x, zero), _mm256_mul_ps(y, zero)), _mm256_mul_ps(z, zero)),
                zero,
            );
            let valid = _mm256_and_ps(finite, _mm256_cmp_ps::<_CMP_GT_OQ>(c, zero));
            let [x, y, z, c] = [x, y, z, c].map(|v| _mm256_and_ps(v, valid));
            let b = best[i % joints].as_mut_ptr();
            _mm256_storeu_ps(b, _mm256_max_ps(_mm256_loadu_ps(b), c));
            // 4 x 8 → 8 x 4: lanes 0-3 in the low halves, 4-7 in the high ones.
            let (xy_lo, xy_hi) = (_mm256_unpacklo_ps(x, y), _mm256_unpackhi_ps(x, y));
            let (zc_lo, zc_hi) = (_mm256_unpacklo_ps(z, c), _mm256_unpackhi_ps(z, c));
            let quads = [
                _mm256_shuffle_ps::<0x44>(xy_lo, zc_lo),
                _mm256_shuffle_ps::<0xEE>(xy_lo, zc_lo),
                _mm256_shuffle_ps::<0x44>(xy_hi, zc_hi),
                _mm256_shuffle_ps::<0xEE>(xy_hi, zc_hi),
            ];
            let out = inputs.as_mut_ptr().add(VALUES_PER_JOINT * i);
            for lane in 0..lanes {
                let q = quads[lane % 4];
                let half = if lane < 4 { _mm256_castps256_ps128(q) } else { _mm256_extractf128_ps::<1>(q) };
                _mm_storeu_ps(out.add(lane * n), half);
            }
        }
    }
    for (joint, b) in best.iter().enumerate() {
        for (lane, &v) in b[..lanes].iter().enumerate() {
            highest[lane * joints + joint] = v;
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

    /// A tile of 3 views x 5 joints with NaN, infinity, NONE and every level, `lanes` frames used.
    fn tile(lanes: usize) -> (Vec<[f32; 8]>, Vec<[u8; 8]>) {
        let points = 15;
        let mut normalized = vec![[0.0f32; 8]; points * 3];
        let mut levels = vec![[0u8; 8]; points];
        for i in 0..points {
            for lane in 0..lanes {
                levels[i][lane] = ((i * 7 + lane * 3) % 4) as u8;
                for a in 0..3 {
                    normalized[3 * i + a][lane] = match (i + lane + a) % 11 {
                        0 => f32::NAN,
                        5 if a == 1 => f32::INFINITY,
                        v => v as f32 * 13.5 - 60.0,
                    };
                }
            }
        }
        (normalized, levels)
    }

    #[test]
    fn tile_inputs_are_the_frames_inputs() {
        let (joints, n) = (5, 15 * VALUES_PER_JOINT);
        for lanes in [1, 3, 8] {
            let (normalized, levels) = tile(lanes);
            let mut inputs = vec![9.0; 8 * n];
            let mut highest = vec![9.0; 8 * joints];
            write_tile_inputs(&normalized, &levels, lanes, joints, &mut inputs, &mut highest);
            for lane in 0..lanes {
                let frame: Vec<f32> = crate::lanes::points(&normalized, lane).flatten().collect();
                let conf: Vec<u8> = levels.iter().map(|row| row[lane]).collect();
                let mut want = vec![0.0; n];
                write_input(&frame, &conf, &mut want);
                let mut want_highest = vec![0.0; joints];
                highest_levels(&want, joints, &mut want_highest);
                assert_eq!(&inputs[lane * n..(lane + 1) * n], &want[..], "lane {lane} of {lanes}");
                assert_eq!(&highest[lane * joints..(lane + 1) * joints], &want_highest[..]);
            }
            assert!(inputs[lanes * n..].iter().all(|&v| v == 9.0), "frames past the tile are untouched");
            #[cfg(target_arch = "x86_64")]
            {
                if crate::simd::SimdPath::Avx2.runs_here() {
                    let mut fast = vec![9.0; 8 * n];
                    let mut fast_highest = vec![9.0; 8 * joints];
                    // SAFETY: the CPU reported AVX2 (and FMA) just above.
                    unsafe { write_tile_inputs_avx2(&normalized, &levels, lanes, joints, &mut fast, &mut fast_highest, &mut Vec::new()) };
                    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&fast), bits(&inputs), "AVX2, {lanes} lanes");
                    assert_eq!(bits(&fast_highest), bits(&highest));
                }
            }
        }
    }
}
