//! Rotation matrices ↔ unit quaternions (w, x, y, z), kept in one hemisphere over time.
//!
//! Quaternions are Hamilton, scalar first (the K4ABT order). `q` and `−q` are the same rotation:
//! [`from_matrix`] returns the one with `w ≥ 0`, [`continuous_with`] the one nearer a previous
//! quaternion, so a sequence never flips sign between frames (what players and filters need).
//! Matrices are row-major `[9]` f64 slices (numpy's layout of `[3, 3]`).

use nalgebra::{Matrix3, Vector4};

/// The unit quaternion (w, x, y, z), `w ≥ 0`, of a rotation matrix (Shepperd's method: the
/// largest of w, x, y, z is computed from the diagonal, the others from it, so no branch divides
/// by a small number). The result is normalised, so a slightly non-orthonormal matrix is fine.
pub fn from_matrix(r: &Matrix3<f64>) -> [f64; 4] {
    let t = r[(0, 0)] + r[(1, 1)] + r[(2, 2)];
    let q = if t > 0.0 {
        let s = 2.0 * (t + 1.0).sqrt();
        Vector4::new(0.25 * s, (r[(2, 1)] - r[(1, 2)]) / s, (r[(0, 2)] - r[(2, 0)]) / s, (r[(1, 0)] - r[(0, 1)]) / s)
    } else if r[(0, 0)] > r[(1, 1)] && r[(0, 0)] > r[(2, 2)] {
        let s = 2.0 * (1.0 + r[(0, 0)] - r[(1, 1)] - r[(2, 2)]).sqrt();
        Vector4::new((r[(2, 1)] - r[(1, 2)]) / s, 0.25 * s, (r[(0, 1)] + r[(1, 0)]) / s, (r[(0, 2)] + r[(2, 0)]) / s)
    } else if r[(1, 1)] > r[(2, 2)] {
        let s = 2.0 * (1.0 + r[(1, 1)] - r[(0, 0)] - r[(2, 2)]).sqrt();
        Vector4::new((r[(0, 2)] - r[(2, 0)]) / s, (r[(0, 1)] + r[(1, 0)]) / s, 0.25 * s, (r[(1, 2)] + r[(2, 1)]) / s)
    } else {
        let s = 2.0 * (1.0 + r[(2, 2)] - r[(0, 0)] - r[(1, 1)]).sqrt();
        Vector4::new((r[(1, 0)] - r[(0, 1)]) / s, (r[(0, 2)] + r[(2, 0)]) / s, (r[(1, 2)] + r[(2, 1)]) / s, 0.25 * s)
    };
    let q = q / q.norm();
    let q = if q[0] >= 0.0 { q } else { -q };
    [q[0], q[1], q[2], q[3]]
}

/// `q` or `−q`, whichever lies in the hemisphere of `previous` (`q · previous ≥ 0`).
pub fn continuous_with(previous: &[f64; 4], q: [f64; 4]) -> [f64; 4] {
    let dot: f64 = previous.iter().zip(&q).map(|(a, b)| a * b).sum();
    if dot < 0.0 {
        q.map(|v| -v)
    } else {
        q
    }
}

/// Quaternions `[n, 4]` of row-major matrices `[n, 9]` into `out`; with `previous` `[n, 4]`, each
/// one in the hemisphere of its previous quaternion (else `w ≥ 0`). Lengths: `out.len() / 4`
/// matrices are read; the caller checks that the slices agree.
pub fn from_matrices(matrices: &[f64], previous: Option<&[f64]>, out: &mut [f64]) {
    for (i, (m, q)) in matrices.chunks_exact(9).zip(out.chunks_exact_mut(4)).enumerate() {
        let mut value = from_matrix(&Matrix3::from_row_slice(m));
        if let Some(p) = previous.and_then(|p| p.get(4 * i..4 * i + 4)) {
            value = continuous_with(&[p[0], p[1], p[2], p[3]], value);
        }
        q.copy_from_slice(&value);
    }
}

/// Flip, in place, each frame's quaternions `[T, n, 4]` into the hemisphere of the previous
/// frame's (`n` quaternions per frame); the first frame is left as it is.
pub fn make_continuous(quaternions: &mut [f64], per_frame: usize) {
    let step = 4 * per_frame;
    if step == 0 {
        return;
    }
    for t in 1..quaternions.len() / step {
        let (before, after) = quaternions.split_at_mut(t * step);
        let previous = &before[(t - 1) * step..];
        for (p, q) in previous.chunks_exact(4).zip(after[..step].chunks_exact_mut(4)) {
            let value = continuous_with(&[p[0], p[1], p[2], p[3]], [q[0], q[1], q[2], q[3]]);
            q.copy_from_slice(&value);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, UnitQuaternion, Vector3};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn matrix_round_trip_is_the_rotation(w in -1.0f64..1.0, x in -1.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0) {
            let n = (w * w + x * x + y * y + z * z).sqrt();
            prop_assume!(n > 0.1);
            let truth = nalgebra::Quaternion::new(w / n, x / n, y / n, z / n);
            let m = UnitQuaternion::from_quaternion(truth).to_rotation_matrix().into_inner();
            let q = from_matrix(&m);
            let sign = if truth.w >= 0.0 { 1.0 } else { -1.0 };
            prop_assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
            prop_assert!(q[0] >= 0.0);
            for (a, b) in q.iter().zip([truth.w, truth.i, truth.j, truth.k]) {
                // Near w = 0 both signs are the rotation; compare up to sign there.
                prop_assert!((a - sign * b).abs() < 1e-9 || (truth.w.abs() < 1e-9 && (a + sign * b).abs() < 1e-9));
            }
        }

        #[test]
        fn a_slow_rotation_never_flips_sign(axis in prop::array::uniform3(-1.0f64..1.0), step in 0.01f64..0.3) {
            prop_assume!(Vector3::from(axis).norm() > 0.1);
            let axis = nalgebra::Unit::new_normalize(Vector3::from(axis));
            let frames = 80;
            let mut qs: Vec<f64> = (0..frames)
                .flat_map(|t| from_matrix(Rotation3::from_axis_angle(&axis, step * t as f64).matrix()))
                .collect();
            make_continuous(&mut qs, 1);
            for t in 1..frames {
                let dot: f64 = (0..4).map(|i| qs[4 * t + i] * qs[4 * (t - 1) + i]).sum();
                prop_assert!(dot > 0.0, "frame {t}: dot {dot}");
            }
        }
    }

    #[test]
    fn from_matrices_follows_the_previous_hemisphere() {
        let m = Rotation3::from_axis_angle(&Vector3::x_axis(), 1.0).into_inner();
        let rows: Vec<f64> = (0..3).flat_map(|i| (0..3).map(move |k| m[(i, k)])).collect();
        let mut out = [0.0; 4];
        from_matrices(&rows, None, &mut out);
        assert!(out[0] > 0.0);
        let previous = out.map(|v| -v);
        let mut again = [0.0; 4];
        from_matrices(&rows, Some(&previous), &mut again);
        assert!(again.iter().zip(&previous).all(|(a, b)| (a - b).abs() < 1e-15), "{again:?} vs {previous:?}");
    }
}
