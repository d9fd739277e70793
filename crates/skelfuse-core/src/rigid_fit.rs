//! The rotation that best fits one set of points to another (least squares), fast enough for every
//! frame.
//!
//! Horn's unit-quaternion method (J. Opt. Soc. Am. A 4, 1987): with `S = Σ from_i to_iᵀ`, the rotation
//! minimising `Σ |R from_i − to_i|²` is the eigenvector of the largest eigenvalue of a symmetric 4×4
//! matrix `N` built from `S`. That eigenvalue is found by Newton's method on the characteristic
//! polynomial from an upper bound, and the eigenvector as a row of the adjugate of `N − λI`
//! (Theobald's QCP, Acta Cryst. A 61, 2005). It is never a reflection, and it needs no iterative
//! SVD: 0.12 µs for a hand's three joints where nalgebra's SVD (the Kabsch reference of the tests)
//! took 0.4–0.5 (criterion, `rigid fit of a hand's 3 joints`).

use nalgebra::{Matrix3, Vector3};

/// Newton steps on the characteristic polynomial at most (from the bound it takes a few).
const NEWTON_STEPS: usize = 30;

/// The rotation `R` minimising `Σ |R from_i − to_i|²` over the pairs `(from_i, to_i)`, or None when
/// no single rotation does (fewer than two independent directions, a non-finite point, or `from`
/// and `to` of different lengths).
pub fn best_rotation(from: &[Vector3<f32>], to: &[Vector3<f32>]) -> Option<Matrix3<f32>> {
    if from.len() != to.len() {
        return None;
    }
    let mut s = [[0.0f64; 3]; 3];
    let mut bound = 0.0f64;
    for (f, t) in from.iter().zip(to) {
        for a in 0..3 {
            for b in 0..3 {
                s[a][b] += f64::from(f[a]) * f64::from(t[b]);
            }
        }
        bound += 0.5 * f64::from(f.norm_squared() + t.norm_squared());
    }
    if !(bound.is_finite() && bound > 0.0) {
        return None;
    }
    let n = horn_matrix(&s);
    let lambda = largest_eigenvalue(&n, &s, bound);
    let q = eigenvector(&n, lambda, bound)?;
    Some(rotation_of(q))
}

/// Horn's symmetric, traceless 4×4 matrix of `s` (`s[a][b] = Σ from_a to_b`).
fn horn_matrix(s: &[[f64; 3]; 3]) -> [[f64; 4]; 4] {
    let [[xx, xy, xz], [yx, yy, yz], [zx, zy, zz]] = *s;
    [
        [xx + yy + zz, yz - zy, zx - xz, xy - yx],
        [yz - zy, xx - yy - zz, xy + yx, zx + xz],
        [zx - xz, xy + yx, -xx + yy - zz, yz + zy],
        [xy - yx, zx + xz, yz + zy, -xx - yy + zz],
    ]
}

/// The largest root of `det(N − λI) = λ⁴ + c2 λ² + c1 λ + c0` (`c2 = −2 |S|²`, `c1 = −8 det S`,
/// `c0 = det N`), by Newton's method from `bound` (≥ every eigenvalue: it decreases monotonically).
fn largest_eigenvalue(n: &[[f64; 4]; 4], s: &[[f64; 3]; 3], bound: f64) -> f64 {
    let c2 = -2.0 * s.iter().flatten().map(|v| v * v).sum::<f64>();
    let c1 = -8.0 * det3(s);
    let c0 = det4(n);
    let mut lambda = bound;
    for _ in 0..NEWTON_STEPS {
        let l2 = lambda * lambda;
        let p = (l2 + c2) * l2 + c1 * lambda + c0;
        let dp = 4.0 * l2 * lambda + 2.0 * c2 * lambda + c1;
        if dp.abs() <= f64::MIN_POSITIVE {
            break;
        }
        let step = p / dp;
        lambda -= step;
        if step.abs() <= 1e-12 * bound {
            break;
        }
    }
    lambda
}

/// The unit eigenvector of `n` for `lambda`: the row of `adj(N − λI)` (∝ q qᵀ where λ is simple)
/// through its largest diagonal entry; None where λ is not simple (the rotation is not fixed).
fn eigenvector(n: &[[f64; 4]; 4], lambda: f64, bound: f64) -> Option<[f64; 4]> {
    let mut b = *n;
    (0..4).for_each(|i| b[i][i] -= lambda);
    let rows = [0, 1, 2, 3].map(|i| adjugate_row(&b, i));
    let (i, largest) = (0..4).map(|i| (i, rows[i][i].abs())).fold((0, 0.0), |best, d| if d.1 > best.1 { d } else { best });
    // The fold never keeps a NaN: `largest` is a number.
    if largest <= 1e-10 * bound * bound * bound {
        return None;
    }
    let norm = rows[i].iter().map(|v| v * v).sum::<f64>().sqrt();
    Some(rows[i].map(|v| v / norm))
}

/// The rotation matrix of the unit quaternion (w, x, y, z).
fn rotation_of([w, x, y, z]: [f64; 4]) -> Matrix3<f32> {
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
    .map(|v| v as f32)
}

/// The indices of 0..4 other than the one indexed.
const OTHERS: [[usize; 3]; 4] = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]];

/// Row `i` of the adjugate of the symmetric `m` (its column `i` too): the cofactors
/// `(−1)^(i+j) det(m without row i and column j)`, from the 2×2 minors of the last two other rows.
fn adjugate_row(m: &[[f64; 4]; 4], i: usize) -> [f64; 4] {
    let [r0, r1, r2] = OTHERS[i].map(|r| m[r]);
    let minor = |a: usize, c: usize| r1[a] * r2[c] - r1[c] * r2[a];
    let (m01, m02, m03, m12, m13, m23) = (minor(0, 1), minor(0, 2), minor(0, 3), minor(1, 2), minor(1, 3), minor(2, 3));
    let without = [
        r0[1] * m23 - r0[2] * m13 + r0[3] * m12,
        r0[0] * m23 - r0[2] * m03 + r0[3] * m02,
        r0[0] * m13 - r0[1] * m03 + r0[3] * m01,
        r0[0] * m12 - r0[1] * m02 + r0[2] * m01,
    ];
    let sign = if i.is_multiple_of(2) { 1.0 } else { -1.0 };
    [sign * without[0], -sign * without[1], sign * without[2], -sign * without[3]]
}

fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// The determinant, expanded along the first row.
fn det4(m: &[[f64; 4]; 4]) -> f64 {
    adjugate_row(m, 0).iter().zip(&m[0]).map(|(c, v)| c * v).sum()
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The reference: Kabsch from nalgebra's SVD of `Σ to_i from_iᵀ`, its last axis turned where the
    /// best orthogonal matrix would be a reflection.
    fn kabsch(from: &[Vector3<f32>], to: &[Vector3<f32>]) -> Matrix3<f32> {
        let a: Matrix3<f64> = from.iter().zip(to).map(|(f, t)| t.cast::<f64>() * f.cast::<f64>().transpose()).sum();
        let svd = a.svd(true, true);
        let (u, v_t) = (svd.u.unwrap(), svd.v_t.unwrap());
        let sign = (u * v_t).determinant().signum();
        (u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, sign)) * v_t).cast::<f32>()
    }

    fn rotation(axis: [f32; 3], angle: f32) -> Matrix3<f32> {
        *nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(Vector3::from(axis)), angle).matrix()
    }

    fn points(flat: &[f32]) -> Vec<Vector3<f32>> {
        flat.chunks(3).map(|c| Vector3::new(c[0], c[1], c[2])).collect()
    }

    proptest! {
        #[test]
        fn recovers_a_rotation_and_agrees_with_kabsch_on_noisy_points(
            axis in prop::array::uniform3(-1.0f32..1.0),
            angle in -3.1f32..3.1,
            shape in prop::array::uniform9(-200.0f32..200.0),
            noise in prop::array::uniform9(-30.0f32..30.0),
        ) {
            prop_assume!(Vector3::from(axis).norm() > 0.1);
            let from = points(&shape);
            // Three offsets spanning a triangle with the origin (a hand about its wrist), not a line.
            prop_assume!((from[1] - from[0]).cross(&(from[2] - from[0])).norm() > 2000.0);
            let r = rotation(axis, angle);
            let exact: Vec<Vector3<f32>> = from.iter().map(|f| r * f).collect();
            let fitted = best_rotation(&from, &exact).unwrap();
            prop_assert!((fitted - r).abs().max() < 1e-3, "{fitted} vs {r}");
            let noisy: Vec<Vector3<f32>> = exact.iter().zip(points(&noise)).map(|(e, n)| e + n).collect();
            let (fast, reference) = (best_rotation(&from, &noisy).unwrap(), kabsch(&from, &noisy));
            // The same optimum (the rotation itself may differ where the optimum is flat).
            let (ours, theirs) = (cost_of(&fast, &from, &noisy), cost_of(&reference, &from, &noisy));
            prop_assert!(ours <= theirs * 1.0001 + 1e-2, "{ours} vs {theirs}");
            // A mirrored target: the best proper rotation, never a reflection.
            let mirrored: Vec<Vector3<f32>> = exact.iter().map(|v| Vector3::new(-v.x, v.y, v.z)).collect();
            let proper = best_rotation(&from, &mirrored).unwrap();
            prop_assert!((proper.determinant() - 1.0).abs() < 1e-3);
            prop_assert!((proper * proper.transpose() - Matrix3::identity()).abs().max() < 1e-3);
            prop_assert!(cost_of(&proper, &from, &mirrored) <= cost_of(&kabsch(&from, &mirrored), &from, &mirrored) * 1.0001 + 1e-2);
        }
    }

    fn cost_of(m: &Matrix3<f32>, from: &[Vector3<f32>], to: &[Vector3<f32>]) -> f32 {
        from.iter().zip(to).map(|(f, t)| (m * f - t).norm_squared()).sum()
    }

    #[test]
    fn an_undetermined_rotation_is_none() {
        let line = [Vector3::new(10.0, 0.0, 0.0), Vector3::new(20.0, 0.0, 0.0)];
        assert!(best_rotation(&line, &line).is_none(), "a rotation about the line is free");
        assert!(best_rotation(&[Vector3::zeros(); 3], &[Vector3::zeros(); 3]).is_none());
        let nan = [Vector3::new(f32::NAN, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0)];
        assert!(best_rotation(&nan, &nan).is_none());
        let three = [Vector3::new(10.0, 0.0, 0.0), Vector3::new(0.0, 10.0, 0.0), Vector3::new(0.0, 0.0, 10.0)];
        assert!(best_rotation(&three, &three[..2]).is_none(), "unpaired points");
        let two = [Vector3::new(10.0, 0.0, 0.0), Vector3::new(0.0, 10.0, 0.0)];
        let r = rotation([0.3, -0.2, 0.9], 1.1);
        let turned = two.map(|v| r * v);
        assert!((best_rotation(&two, &turned).unwrap() - r).abs().max() < 1e-4, "two directions fix it");
    }
}
