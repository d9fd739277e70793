//! Rigid transforms between frames: `world_from_camera` maps a point in a camera's depth frame into
//! the world (`p_world = R p_camera + t`, millimetres; paper §II-A).
//!
//! Stored in f64 (calibration precision); applied to f32 joint arrays.

use nalgebra::{Matrix3, Matrix4, Vector3};
use thiserror::Error;

/// Largest allowed `max |RᵀR − I|` (element-wise) for the rotation block of a 4×4 to be accepted.
/// 1e-4 admits matrices written with 6 significant digits (JSON, YAML from OpenCV) and rejects
/// anything with a scale, shear or reflection that would distort a skeleton by ≥ 0.1 mm per metre.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-4;

/// Why a matrix is not a rigid transform.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TransformError {
    /// NaN or inf entries.
    #[error("transform contains NaN or inf")]
    NotFinite,
    /// The last row is not [0, 0, 0, 1].
    #[error("transform's last row must be [0, 0, 0, 1], got {0:?}")]
    BadLastRow([f64; 4]),
    /// The rotation block is not orthonormal within [`ORTHONORMAL_TOLERANCE`].
    #[error("rotation block is not orthonormal: max |R^T R - I| = {deviation:.3e}, tolerance {ORTHONORMAL_TOLERANCE:e}")]
    NotOrthonormal {
        /// Measured deviation.
        deviation: f64,
    },
    /// det R < 0.
    #[error("rotation block is a reflection (det = {0:.4})")]
    Reflection(f64),
}

/// A rotation + translation (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidTransform {
    /// Rotation, orthonormal with det +1.
    pub rotation: Matrix3<f64>,
    /// Translation in millimetres.
    pub translation_mm: Vector3<f64>,
}

impl Default for RigidTransform {
    fn default() -> Self {
        Self::identity()
    }
}

impl RigidTransform {
    /// The identity transform.
    pub fn identity() -> Self {
        Self { rotation: Matrix3::identity(), translation_mm: Vector3::zeros() }
    }

    /// Build from a row-major 4×4 (as numpy lays it out), refusing non-rigid matrices.
    pub fn from_row_major(m: &[f64; 16]) -> Result<Self, TransformError> {
        Self::from_matrix4(&Matrix4::from_row_slice(m))
    }

    /// Build from a 4×4 homogeneous matrix, refusing non-rigid matrices.
    pub fn from_matrix4(m: &Matrix4<f64>) -> Result<Self, TransformError> {
        if m.iter().any(|v| !v.is_finite()) {
            return Err(TransformError::NotFinite);
        }
        let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
        if last[0].abs() > 1e-9 || last[1].abs() > 1e-9 || last[2].abs() > 1e-9 || (last[3] - 1.0).abs() > 1e-9 {
            return Err(TransformError::BadLastRow(last));
        }
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let deviation = (r.transpose() * r - Matrix3::identity()).abs().max();
        if deviation > ORTHONORMAL_TOLERANCE {
            return Err(TransformError::NotOrthonormal { deviation });
        }
        let det = r.determinant();
        if det < 0.0 {
            return Err(TransformError::Reflection(det));
        }
        Ok(Self { rotation: r, translation_mm: m.fixed_view::<3, 1>(0, 3).into_owned() })
    }

    /// The 4×4 homogeneous matrix.
    pub fn to_matrix4(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation_mm);
        m
    }

    /// The inverse transform (`camera_from_world` from `world_from_camera`).
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        Self { rotation: rt, translation_mm: -(rt * self.translation_mm) }
    }

    /// `self ∘ other`: first `other`, then `self` (`a_from_c = a_from_b.compose(&b_from_c)`).
    pub fn compose(&self, other: &Self) -> Self {
        Self {
            rotation: self.rotation * other.rotation,
            translation_mm: self.rotation * other.translation_mm + self.translation_mm,
        }
    }

    /// The transform in f32, for the per-frame path.
    pub fn to_f32(&self) -> RigidTransformF32 {
        let mut r = [[0.0f32; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = self.rotation[(i, j)] as f32;
            }
        }
        let t = [self.translation_mm.x as f32, self.translation_mm.y as f32, self.translation_mm.z as f32];
        RigidTransformF32 { rotation: r, translation_mm: t }
    }

    /// Apply to a flat xyz array in place (`points.len()` a multiple of 3). Computed in f64.
    pub fn apply_in_place(&self, points: &mut [f32]) {
        let r = &self.rotation;
        let t = &self.translation_mm;
        for p in points.chunks_exact_mut(3) {
            let v = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let w = r * v + t;
            p[0] = w.x as f32;
            p[1] = w.y as f32;
            p[2] = w.z as f32;
        }
    }
}

/// A rigid transform in f32, row-major, for the per-frame hot path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidTransformF32 {
    /// Rotation rows.
    pub rotation: [[f32; 3]; 3],
    /// Translation, mm.
    pub translation_mm: [f32; 3],
}

impl RigidTransformF32 {
    /// Map one point.
    #[inline]
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        let r = &self.rotation;
        let t = &self.translation_mm;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }

    /// Map flat xyz `input` into `output` (same length, a multiple of 3).
    #[inline]
    pub fn apply_slice(&self, input: &[f32], output: &mut [f32]) {
        for (i, o) in input.chunks_exact(3).zip(output.chunks_exact_mut(3)) {
            let w = self.apply([i[0], i[1], i[2]]);
            o.copy_from_slice(&w);
        }
    }
}

/// Map the views of up to N frames into a tile ([`crate::lanes`]): `frames` is `[lanes * V*3]`
/// camera-frame xyz, frame after frame, where V = `world_from_camera.len()` × joints and view k of
/// a frame is its k-th `V/K` points; `world` gets `[V*3]` rows, view k of every frame through
/// `world_from_camera[k]` ([`RigidTransformF32::apply`]). Lanes from `lanes` on hold no frame: their
/// values are unspecified.
pub fn views_into_tile<const N: usize>(world_from_camera: &[RigidTransformF32], frames: &[f32], lanes: usize, world: &mut [[f32; N]]) {
    let v3 = world.len();
    let per_view = v3 / world_from_camera.len().max(1);
    for lane in 0..lanes.min(N) {
        let frame = &frames[lane * v3..(lane + 1) * v3];
        for (tf, (camera, rows)) in world_from_camera.iter().zip(frame.chunks_exact(per_view).zip(world.chunks_exact_mut(per_view))) {
            let (points, _) = camera.as_chunks::<3>();
            let (rows, _) = rows.as_chunks_mut::<3>();
            for (row, &q) in rows.iter_mut().zip(points) {
                let w = tf.apply(q);
                (0..3).for_each(|axis| row[axis][lane] = w[axis]);
            }
        }
    }
}

/// [`views_into_tile`] for 8-lane tiles in AVX2: each point of the eight frames is loaded whole,
/// transposed in registers into x, y and z rows, and mapped 8 lanes at once (the same arithmetic,
/// bit for bit).
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub unsafe fn views_into_tile_avx2(world_from_camera: &[RigidTransformF32], frames: &[f32], lanes: usize, world: &mut [[f32; 8]]) {
    use std::arch::x86_64::*;
    let v3 = world.len();
    let lanes = lanes.min(8);
    let per_view = v3 / world_from_camera.len().max(1);
    assert!(per_view * world_from_camera.len() == v3 && v3.is_multiple_of(3) && frames.len() >= lanes * v3, "tile of {v3} rows: {} values for {lanes} frames", frames.len());
    // x, y, z of a point; the fourth lane is never read from memory.
    let xyz = _mm_setr_epi32(-1, -1, -1, 0);
    for (tf, (view, rows)) in world_from_camera.iter().zip(world.chunks_exact_mut(per_view).enumerate().map(|(k, r)| (k * per_view, r))) {
        let r = tf.rotation.map(|row| row.map(|v| _mm256_set1_ps(v)));
        let t = tf.translation_mm.map(|v| _mm256_set1_ps(v));
        for (p, row) in rows.chunks_exact_mut(3).enumerate() {
            let at = view + 3 * p;
            // SAFETY: lane < lanes, so at + 3 <= v3 and each masked load reads frames[lane*v3 + at..+3].
            let point = |lane: usize| if lane < lanes { unsafe { _mm_maskload_ps(frames.as_ptr().add(lane * v3 + at), xyz) } } else { _mm_setzero_ps() };
            // Lanes l and l+4 share a register; then a 4 x 4 transpose in each half.
            let pair = |l: usize| _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(point(l)), point(l + 4));
            let (a0, a1, a2, a3) = (pair(0), pair(1), pair(2), pair(3));
            let (t0, t1) = (_mm256_unpacklo_ps(a0, a1), _mm256_unpackhi_ps(a0, a1));
            let (t2, t3) = (_mm256_unpacklo_ps(a2, a3), _mm256_unpackhi_ps(a2, a3));
            let q = [_mm256_shuffle_ps::<0x44>(t0, t2), _mm256_shuffle_ps::<0xEE>(t0, t2), _mm256_shuffle_ps::<0x44>(t1, t3)];
            for axis in 0..3 {
                let ra = &r[axis];
                let w = _mm256_add_ps(_mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(ra[0], q[0]), _mm256_mul_ps(ra[1], q[1])), _mm256_mul_ps(ra[2], q[2])), t[axis]);
                // SAFETY: a row is 8 f32.
                unsafe { _mm256_storeu_ps(row[axis].as_mut_ptr(), w) };
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Unit};
    use proptest::prelude::*;

    fn transform(axis: [f64; 3], angle: f64, t: [f64; 3]) -> RigidTransform {
        let axis = Unit::new_normalize(Vector3::from(axis));
        RigidTransform { rotation: *Rotation3::from_axis_angle(&axis, angle).matrix(), translation_mm: Vector3::from(t) }
    }

    proptest! {
        #[test]
        fn inverse_undoes_transform(ax in prop::array::uniform3(-1.0f64..1.0), angle in -3.1f64..3.1,
                                    t in prop::array::uniform3(-5000.0f64..5000.0),
                                    p in prop::array::uniform3(-3000.0f32..3000.0)) {
            prop_assume!(ax.iter().map(|v| v * v).sum::<f64>() > 1e-3);
            let a = transform(ax, angle, t);
            let mut q = p;
            a.apply_in_place(&mut q);
            a.inverse().apply_in_place(&mut q);
            for i in 0..3 { prop_assert!((q[i] - p[i]).abs() < 1e-2, "{q:?} vs {p:?}"); }
            let id = a.compose(&a.inverse());
            prop_assert!((id.rotation - Matrix3::identity()).abs().max() < 1e-12);
            prop_assert!(id.translation_mm.norm() < 1e-9);
        }

        #[test]
        fn matrix_round_trip_and_f32_agree(ax in prop::array::uniform3(-1.0f64..1.0), angle in -3.1f64..3.1,
                                           t in prop::array::uniform3(-5000.0f64..5000.0)) {
            prop_assume!(ax.iter().map(|v| v * v).sum::<f64>() > 1e-3);
            let a = transform(ax, angle, t);
            let b = RigidTransform::from_matrix4(&a.to_matrix4()).unwrap();
            prop_assert!((a.rotation - b.rotation).abs().max() < 1e-12);
            let mut p64 = [100.0f32, -200.0, 1500.0];
            a.apply_in_place(&mut p64);
            let p32 = a.to_f32().apply([100.0, -200.0, 1500.0]);
            for i in 0..3 { prop_assert!((p64[i] - p32[i]).abs() < 0.05); }
        }
    }

    #[test]
    fn refuses_non_rigid() {
        let mut m = Matrix4::identity();
        m[(0, 0)] = 1.01;
        assert!(matches!(RigidTransform::from_matrix4(&m), Err(TransformError::NotOrthonormal { .. })));
        let mut m = Matrix4::identity();
        m[(0, 0)] = -1.0;
        assert!(matches!(RigidTransform::from_matrix4(&m), Err(TransformError::Reflection(_))));
        let mut m = Matrix4::identity();
        m[(3, 1)] = 0.5;
        assert!(matches!(RigidTransform::from_matrix4(&m), Err(TransformError::BadLastRow(_))));
        let mut m = Matrix4::identity();
        m[(1, 3)] = f64::NAN;
        assert_eq!(RigidTransform::from_matrix4(&m), Err(TransformError::NotFinite));
        // Six significant digits, as in a YAML file, are accepted.
        let a = transform([0.3, 0.2, 0.9], 0.7, [1.0, 2.0, 3.0]).to_matrix4().map(|v| (v * 1e6).round() / 1e6);
        assert!(RigidTransform::from_matrix4(&a).is_ok());
    }

    /// Every frame's views in the tile are its views mapped one by one, in both builds.
    #[test]
    fn views_into_tile_is_apply_per_point() {
        let tfs = [transform([0.3, 0.2, 0.9], 0.7, [10.0, -2.0, 3.5]).to_f32(), transform([-0.5, 1.0, 0.1], 2.4, [-900.0, 40.0, 2500.0]).to_f32()];
        let (joints, v3) = (5, 2 * 5 * 3);
        for lanes in [1, 5, 8] {
            let frames: Vec<f32> = (0..lanes * v3).map(|i| (i as f32 * 0.61).sin() * 1000.0 + if i % 17 == 3 { f32::NAN } else { 0.0 }).collect();
            let mut tile = vec![[0.0f32; 8]; v3];
            views_into_tile(&tfs, &frames, lanes, &mut tile);
            for lane in 0..lanes {
                for (k, tf) in tfs.iter().enumerate() {
                    let mut want = vec![0.0; joints * 3];
                    let view = &frames[lane * v3 + k * joints * 3..lane * v3 + (k + 1) * joints * 3];
                    tf.apply_slice(view, &mut want);
                    for (i, w) in want.iter().enumerate() {
                        assert_eq!(tile[k * joints * 3 + i][lane].to_bits(), w.to_bits(), "lane {lane}, view {k}, value {i}");
                    }
                }
            }
            #[cfg(target_arch = "x86_64")]
            {
                if crate::simd::SimdPath::Avx2.runs_here() {
                    let mut fast = vec![[0.0f32; 8]; v3];
                    // SAFETY: the CPU reported AVX2 (and FMA) just above.
                    unsafe { views_into_tile_avx2(&tfs, &frames, lanes, &mut fast) };
                    for (a, b) in fast.iter().zip(&tile) {
                        assert_eq!(a[..lanes].iter().map(|v| v.to_bits()).collect::<Vec<_>>(), b[..lanes].iter().map(|v| v.to_bits()).collect::<Vec<_>>());
                    }
                }
            }
        }
    }
}
