//! The hidden layers' activation, the sigmoid `1 / (1 + e^-x)` (paper Eq. 5), in place over f32
//! values: an AVX-512 kernel, or a form the compiler vectorises for AVX2+FMA or the baseline (no
//! libm calls), e^x by Cephes' range reduction and polynomial; which one runs is the process's
//! SIMD path ([`crate::simd`]).
//!
//! The same on every path: relative error at most 3e-7 + |x|·1.2e-7 where the result is a normal
//! float; exactly 0 below −88.72 (where e^−x overflows) and at −inf, exactly 1 from x ≈ 17 up and
//! at +inf, NaN stays NaN; between −88.72 and −87.3 the result is a denormal within 4e-39 of the
//! true value (denormals are neither flushed nor made).

use crate::simd::SimdPath;

/// `1 / (1 + e^-x)` element-wise, on the process's SIMD path.
pub fn sigmoid_in_place(values: &mut [f32]) {
    sigmoid::<false>(values, &[]);
}

/// `sigmoid(v + bias[i])` for each value v in column i of the row-major rows `values`
/// (`[rows * bias.len()]`): the batch path adds the bias here, in the pass the sigmoid makes anyway,
/// instead of copying it into every row before the matrix product.
pub fn sigmoid_with_bias_in_place(values: &mut [f32], bias: &[f32]) {
    sigmoid::<true>(values, bias);
}

/// Both of the above: the sigmoid of `v + bias[i % bias.len()]`, or of `v` when not `BIAS`, on the
/// process's SIMD path ([`crate::simd::path`]).
fn sigmoid<const BIAS: bool>(values: &mut [f32], bias: &[f32]) {
    sigmoid_on::<BIAS>(crate::simd::path(), values, bias);
}

/// [`sigmoid`] on a given path: the AVX-512 kernel, or the portable form compiled for AVX2 with FMA
/// (the compiler vectorises it 8 wide) or for the baseline. A path the CPU lacks runs the widest
/// narrower one it has, so any path may be asked for (the tests compare them all).
pub(crate) fn sigmoid_on<const BIAS: bool>(path: SimdPath, values: &mut [f32], bias: &[f32]) {
    match path.within_cpu() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `within_cpu` returns only paths the CPU runs: AVX-512F here.
        SimdPath::Avx512 => unsafe { sigmoid_avx512::<BIAS>(values, bias) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above: AVX2 and FMA.
        SimdPath::Avx2 => unsafe { sigmoid_avx2::<BIAS>(values, bias) },
        _ => sigmoid_portable::<false, BIAS>(values, bias),
    }
}

/// Where the sigmoid is exactly 0: below this, e^-x overflows f32 (ln of f32::MAX is 88.72), so
/// 1 / (1 + e^-x) is below the smallest denormal's half on every path.
const ZERO_BELOW: f32 = -88.72;

/// [`sigmoid`] without intrinsics, e^x by [`exp_with`]: one loop over the values, or over each row's
/// values beside the bias. The clamp inside [`exp_with`] stops at e^88, so inputs below
/// [`ZERO_BELOW`] are set to 0 here, as the AVX-512 kernel's 2^n overflow makes them.
#[inline(always)]
fn sigmoid_portable<const FMA: bool, const BIAS: bool>(values: &mut [f32], bias: &[f32]) {
    #[inline(always)]
    fn one<const FMA: bool>(x: f32) -> f32 {
        let s = 1.0 / (1.0 + exp_with::<FMA>(-x));
        if x < ZERO_BELOW { 0.0 } else { s }
    }
    if !BIAS {
        for v in values.iter_mut() {
            *v = one::<FMA>(*v);
        }
        return;
    }
    for row in values.chunks_mut(bias.len().max(1)) {
        for (v, &b) in row.iter_mut().zip(bias) {
            *v = one::<FMA>(*v + b);
        }
    }
}

/// [`sigmoid_portable`] compiled for AVX2 with FMA: its loops vectorise 8 wide, and `mul_add` is one
/// instruction (not a libm call).
///
/// # Safety
/// The CPU has AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sigmoid_avx2<const BIAS: bool>(values: &mut [f32], bias: &[f32]) {
    sigmoid_portable::<true, BIAS>(values, bias);
}

/// e^x for f32 by Cephes' range reduction and degree-6 polynomial (relative error < 2e-7 on
/// [-87, 88]); inputs are clamped to that range, so the sigmoid saturates cleanly to 0 and 1.
#[inline(always)]
pub fn exp_approx(x: f32) -> f32 {
    exp_with::<false>(x)
}

/// [`exp_approx`], its polynomial and range reduction in fused multiply–adds when `FMA` (a third
/// fewer instructions, and no less accurate; only where the CPU has them, or `mul_add` is a libm call).
#[inline(always)]
pub fn exp_with<const FMA: bool>(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    // a * b + c, fused or not.
    let madd = |a: f32, b: f32, c: f32| if FMA { a.mul_add(b, c) } else { a * b + c };
    let x = x.clamp(-87.0, 88.0);
    let n = madd(x, LOG2E, 0.5).floor();
    let r = if FMA { n.mul_add(-C2, n.mul_add(-C1, x)) } else { x - n * C1 - n * C2 };
    let mut p = 1.987_569_1e-4f32;
    p = madd(p, r, 1.398_199_9e-3);
    p = madd(p, r, 8.333_452e-3);
    p = madd(p, r, 4.166_579_6e-2);
    p = madd(p, r, 0.166_666_65);
    p = madd(p, r, 0.5);
    let e = if FMA { (p * r).mul_add(r, r + 1.0) } else { p * r * r + r + 1.0 };
    // 2^n from the exponent bits; n is in [-126, 127] after the clamp. `n + 127` is read off the
    // mantissa of `n + 127 + 2^23` (exact for integers below 2^24) rather than by `as i32`, whose
    // saturating conversion the compiler does lane by lane (it made the sigmoid 10x slower).
    const MANTISSA_ONE: f32 = 8_388_608.0; // 2^23: its float has the integer in the low mantissa bits
    let biased = (n + (127.0 + MANTISSA_ONE)).to_bits().wrapping_sub(MANTISSA_ONE.to_bits());
    let scale = f32::from_bits(biased << 23);
    e * scale
}

/// The sigmoid of `v + bias[i % bias.len()]` (of `v` when not `BIAS`) in place, 16 values per
/// instruction, each row's tail under a mask.
///
/// e^-x is computed as 2^t with t = -x·log2 e, split into n = round(t) and f = t − n in
/// [−½, ½]: 2^f by Cephes' degree-6 polynomial, 2^n by `vscalefps` (one instruction instead of the
/// exponent-bit arithmetic the portable code needs, which also saturates: 0 below the range, +inf
/// above it, so the sigmoid reaches 1 and 0 without special cases). Relative error at most
/// 3e-7 + |x|·1.2e-7, from the rounding of t: about what the rounding of x itself makes of the
/// sigmoid where it is small (|x|·6e-8). NaN stays NaN.
///
/// # Safety
/// The CPU has AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn sigmoid_avx512<const BIAS: bool>(values: &mut [f32], bias: &[f32]) {
    use std::arch::x86_64::*;
    // 2^f on [-1/2, 1/2], highest power first (Cephes exp2f; its fitted linear term is not ln 2).
    #[allow(clippy::approx_constant)]
    const EXP2: [f32; 7] = [1.535_336_2e-4, 1.339_887_4e-3, 9.618_437e-3, 5.550_332_5e-2, 0.240_226_48, 0.693_147_2, 1.0];
    let width = if BIAS { bias.len() } else { values.len() };
    if width == 0 {
        return;
    }
    let neg_log2e = _mm512_set1_ps(-std::f32::consts::LOG2_E);
    // Beyond ±150 the result is saturated anyway; the clamp keeps t = ±inf from giving inf − inf.
    let (lowest, highest) = (_mm512_set1_ps(-150.0), _mm512_set1_ps(150.0));
    let one = _mm512_set1_ps(1.0);
    let sigmoid = |x: __m512| {
        // min/max return their second operand when either is NaN: t comes second, so NaN stays.
        let t = _mm512_max_ps(lowest, _mm512_min_ps(highest, _mm512_mul_ps(x, neg_log2e)));
        let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(t);
        let f = _mm512_sub_ps(t, n);
        let p = EXP2[1..].iter().fold(_mm512_set1_ps(EXP2[0]), |p, &c| _mm512_fmadd_ps(p, f, _mm512_set1_ps(c)));
        _mm512_div_ps(one, _mm512_add_ps(one, _mm512_scalef_ps(p, n)))
    };
    for row in values.chunks_mut(width) {
        let mut i = 0;
        while i < row.len() {
            let lanes = (row.len() - i).min(16);
            let mask: __mmask16 = if lanes == 16 { 0xffff } else { (1u16 << lanes) - 1 };
            // SAFETY: the mask keeps every load and store within row[i..i + lanes] and bias[i..i + lanes]
            // (a row is at most `width` = bias.len() long when BIAS).
            unsafe {
                let at = row.as_mut_ptr().add(i);
                let mut x = _mm512_maskz_loadu_ps(mask, at);
                if BIAS {
                    x = _mm512_add_ps(x, _mm512_maskz_loadu_ps(mask, bias.as_ptr().add(i)));
                }
                _mm512_mask_storeu_ps(at, mask, sigmoid(x));
            }
            i += lanes;
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_accurate() {
        for fused in [false, true] {
            let mut worst = 0.0f64;
            let mut x = -87.0f32;
            while x < 88.0 {
                let e = if fused { exp_with::<true>(x) } else { exp_approx(x) };
                let rel = ((f64::from(e) - f64::from(x).exp()) / f64::from(x).exp()).abs();
                worst = worst.max(rel);
                x += 0.0137;
            }
            assert!(worst < 3e-7, "fused {fused}: worst relative error {worst}");
        }
        assert!(exp_approx(-1000.0) > 0.0);
        assert!(exp_approx(1000.0).is_finite());
    }


    /// Whether `got` is within the documented error of the sigmoid of `x`: 3e-7 relative plus the
    /// effect of x's own rounding (half an ulp, ≈ |x|·6e-8 relative where the sigmoid is small).
    fn close_to_sigmoid(got: f32, x: f32) -> bool {
        let want = 1.0 / (1.0 + (-f64::from(x)).exp());
        ((f64::from(got) - want) / want).abs() <= 3e-7 + 1.2e-7 * f64::from(x.abs())
    }

    /// Inputs over the whole useful range and beyond, in rows of `width` (tails of every length).
    fn sweep(width: usize) -> (Vec<f32>, Vec<f32>) {
        let values: Vec<f32> = (0..width * 37).map(|i| (i as f32 * 0.731).sin() * 40.0 - 0.3 * (i % 7) as f32).collect();
        let bias: Vec<f32> = (0..width).map(|i| (i as f32 * 0.37).cos() * 3.0).collect();
        (values, bias)
    }

    /// The documented edges, on every path this CPU runs (the process's own path included).
    #[test]
    fn every_path_saturates_and_keeps_nan() {
        for path in crate::simd::supported() {
            let mut v = vec![-1000.0f32, 1000.0, f32::NEG_INFINITY, f32::INFINITY, f32::NAN, -88.0, 88.0, 0.0, -88.8, -90.0, 17.0];
            sigmoid_on::<false>(path, &mut v, &[]);
            assert_eq!(&v[..4], &[0.0, 1.0, 0.0, 1.0], "{path}");
            assert!(v[4].is_nan(), "{path}");
            assert!(v[5] > 0.0 && (f64::from(v[5]) - (-88.0f64).exp()).abs() < 4e-39 && v[6] == 1.0 && v[7] == 0.5, "{path}: {v:?}");
            assert_eq!(&v[8..], &[0.0, 0.0, 1.0], "{path}");
        }
        let mut v = vec![-1000.0f32, 1000.0, f32::NAN];
        sigmoid_in_place(&mut v);
        assert_eq!(&v[..2], &[0.0, 1.0]);
        assert!(v[2].is_nan());
    }

    /// Every path is accurate in rows of every tail length, with and without a bias; the AVX-512
    /// kernel and the portable code are different arithmetic for one function.
    #[test]
    fn every_path_is_accurate() {
        for path in crate::simd::supported() {
            for width in [1, 5, 15, 16, 17, 33, 128] {
                let (values, bias) = sweep(width);
                let mut plain = values.clone();
                sigmoid_on::<false>(path, &mut plain, &[]);
                let mut biased = values.clone();
                sigmoid_on::<true>(path, &mut biased, &bias);
                for (i, &v) in values.iter().enumerate() {
                    assert!(close_to_sigmoid(plain[i], v), "{path} width {width}: sigmoid({v}) = {}", plain[i]);
                    assert!(close_to_sigmoid(biased[i], v + bias[i % width]), "{path} width {width}: sigmoid({v} + bias) = {}", biased[i]);
                }
            }
        }
        // The portable loops with FMA (what AVX2 runs) and without, whatever the CPU.
        for fma in [false, true] {
            let (values, bias) = sweep(40);
            let mut v = values.clone();
            if fma { sigmoid_portable::<true, true>(&mut v, &bias) } else { sigmoid_portable::<false, true>(&mut v, &bias) }
            for (i, (&g, &x)) in v.iter().zip(&values).enumerate() {
                assert!(close_to_sigmoid(g, x + bias[i % 40]), "portable, fma {fma}: sigmoid({}) = {g}", x + bias[i % 40]);
            }
        }
    }
}
