//! The BP network's forward pass (paper Eq. 4–6): sigmoid hidden layers, a linear output layer, f32.
//!
//! One frame runs through a hand-written matrix–vector kernel over the transposed weights (each input
//! adds `x_i · W[:, i]` to a block of outputs held in registers: no horizontal sums), selected at run
//! time by the process's SIMD path ([`crate::simd`]): AVX-512, AVX2+FMA, or portable code. Batches run through faer's matrix products (on x86-64 their
//! kernels called with the path's instruction set). Both use
//! the same sigmoid ([`crate::sigmoid`]), so they agree with each other and with a NumPy reference
//! to well under 1e-5.

use crate::sigmoid::{sigmoid_in_place, sigmoid_with_bias_in_place};
use crate::simd::SimdPath;

/// Batches up to this size run through the one-frame kernel row by row (faster than a matrix
/// product for so few rows on this network's sizes).
const SMALL_BATCH: usize = 4;

/// One dense layer: `y = W x + b`, `W` row-major `[outputs, inputs]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    /// Row-major weights `[outputs * inputs]`.
    pub weight: Vec<f32>,
    /// Bias `[outputs]`.
    pub bias: Vec<f32>,
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
}

/// A multi-layer perceptron: every layer but the last is followed by the sigmoid (Eq. 5), the last is
/// linear (Eq. 6).
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Dense>,
    /// Per layer, the weights transposed: `[inputs, outputs]` row-major, for the one-frame kernel.
    transposed: Vec<CacheAligned>,
    kernel: MatVecKernel,
    /// The SIMD path of `kernel` and of the batch products.
    path: SimdPath,
}

/// f32 values starting on a cache-line (64-byte) boundary, so that with rows of a multiple of 16
/// values no 64-byte vector load of the one-frame kernel straddles two lines (the allocator's
/// blocks start 16 bytes into a line).
#[derive(Debug, Clone)]
struct CacheAligned {
    storage: Vec<f32>,
    start: usize,
    len: usize,
}

/// f32 values per cache line.
const LINE_VALUES: usize = 16;

impl CacheAligned {
    fn zeros(len: usize) -> Self {
        let storage = vec![0.0f32; len + LINE_VALUES];
        let misalignment = (storage.as_ptr() as usize / std::mem::size_of::<f32>()) % LINE_VALUES;
        let start = (LINE_VALUES - misalignment) % LINE_VALUES;
        Self { storage, start, len }
    }
    fn as_slice(&self) -> &[f32] {
        &self.storage[self.start..self.start + self.len]
    }
    fn as_mut_slice(&mut self) -> &mut [f32] {
        &mut self.storage[self.start..self.start + self.len]
    }
}

/// `y = W x + b` for one frame, given the layer and its transposed weights.
type MatVecKernel = fn(&Dense, &[f32], &[f32], &mut [f32]);

impl PartialEq for Mlp {
    fn eq(&self, other: &Self) -> bool {
        self.layers == other.layers
    }
}

impl Mlp {
    /// Build from layers whose widths chain (`layers[i].outputs == layers[i+1].inputs`); the caller
    /// (the model loader) has checked the shapes.
    pub fn new(layers: Vec<Dense>) -> Self {
        let transposed = layers
            .iter()
            .map(|l| {
                let mut t = CacheAligned::zeros(l.weight.len());
                let values = t.as_mut_slice();
                for o in 0..l.outputs {
                    for i in 0..l.inputs {
                        values[i * l.outputs + o] = l.weight[o * l.inputs + i];
                    }
                }
                t
            })
            .collect();
        let path = crate::simd::path();
        Self { layers, transposed, kernel: select_kernel(path), path }
    }

    /// The layers, input first.
    pub fn layers(&self) -> &[Dense] {
        &self.layers
    }

    /// Input width n.
    pub fn inputs(&self) -> usize {
        self.layers.first().map_or(0, |l| l.inputs)
    }

    /// Output width m.
    pub fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs)
    }

    /// Widest layer, the scratch size one frame needs.
    pub fn widest(&self) -> usize {
        self.layers.iter().map(|l| l.outputs.max(l.inputs)).max().unwrap_or(0)
    }

    /// Multiply–adds of one forward pass.
    pub fn multiply_adds(&self) -> usize {
        self.layers.iter().map(|l| l.inputs * l.outputs).sum()
    }

    /// One frame: `input` `[n]` → `output` `[m]`, using `scratch` (two buffers of at least [`Mlp::widest`]).
    pub fn forward(&self, input: &[f32], output: &mut [f32], scratch: &mut [Vec<f32>; 2]) {
        let widest = self.widest();
        for s in scratch.iter_mut() {
            if s.len() < widest {
                s.resize(widest, 0.0);
            }
        }
        let [a, b] = scratch;
        a[..input.len()].copy_from_slice(input);
        let (mut cur, mut next) = (a, b);
        let last = self.layers.len().saturating_sub(1);
        for (i, (layer, wt)) in self.layers.iter().zip(&self.transposed).enumerate() {
            (self.kernel)(layer, wt.as_slice(), &cur[..layer.inputs], &mut next[..layer.outputs]);
            if i < last {
                sigmoid_in_place(&mut next[..layer.outputs]);
            }
            std::mem::swap(&mut cur, &mut next);
        }
        let m = self.outputs();
        output[..m].copy_from_slice(&cur[..m]);
    }

    /// Many frames: `input` row-major `[B, n]` → `output` `[B, m]`, with two scratch buffers that grow
    /// to `B * widest`.
    pub fn forward_batch(&self, input: &[f32], batch: usize, output: &mut [f32], scratch: &mut [Vec<f32>; 2]) {
        // A matrix product does not pay for so few rows: run the one-frame kernel per row. On x86
        // the portable path has no matrix product of its own (faer's are AVX2 or AVX-512).
        if batch <= SMALL_BATCH || (cfg!(target_arch = "x86_64") && self.path == SimdPath::Portable) {
            let (n, m) = (self.inputs(), self.outputs());
            for b in 0..batch {
                self.forward(&input[b * n..(b + 1) * n], &mut output[b * m..(b + 1) * m], scratch);
            }
            return;
        }
        let need = batch * self.widest();
        for s in scratch.iter_mut() {
            if s.len() < need {
                s.resize(need, 0.0);
            }
        }
        let [a, b] = scratch;
        let (mut cur, mut next) = (a, b);
        let last = self.layers.len().saturating_sub(1);
        for (i, layer) in self.layers.iter().enumerate() {
            // The first layer reads the input and the last writes the output in place: no copies.
            let x_data: &[f32] = if i == 0 { &input[..batch * layer.inputs] } else { &cur[..batch * layer.inputs] };
            let out: &mut [f32] = if i == last { &mut output[..batch * layer.outputs] } else { &mut next[..batch * layer.outputs] };
            product(self.path, x_data, layer, batch, out);
            clear_upper_vector_state();
            if i < last {
                sigmoid_with_bias_in_place(&mut next[..batch * layer.outputs], &layer.bias);
                std::mem::swap(&mut cur, &mut next);
            } else {
                add_bias_in_place(&mut output[..batch * layer.outputs], &layer.bias);
            }
        }
    }
}

/// `y` `[batch, outputs]` = `x` `[batch, inputs]` · Wᵀ (no bias), single-threaded. On x86-64 the
/// kernels faer runs for such products (private-gemm-x86's), with the instruction set of `path`
/// rather than the widest the CPU has, so that every path can be run and tested on any CPU; elsewhere
/// faer's own choice. `path` is AVX2 or wider on x86-64 (the caller runs the portable path row by row).
fn product(path: SimdPath, x: &[f32], layer: &Dense, batch: usize, y: &mut [f32]) {
    let (n, m) = (layer.inputs, layer.outputs);
    debug_assert!(x.len() >= batch * n && y.len() >= batch * m && layer.weight.len() == n * m);
    #[cfg(target_arch = "x86_64")]
    {
        let instructions = if path >= SimdPath::Avx512 { private_gemm_x86::InstrSet::Avx512 } else { private_gemm_x86::InstrSet::Avx256 };
        let alpha = 1.0f32;
        // SAFETY: the path is one the CPU runs (AVX2+FMA at least, AVX-512F for Avx512); every
        // pointer covers its matrix with the strides given: y is batch × m row-major (strides m, 1),
        // x is batch × n row-major (n, 1), and Wᵀ is n × m read from W's row-major [m, n] (1, n).
        unsafe {
            private_gemm_x86::gemm(
                private_gemm_x86::DType::F32,
                private_gemm_x86::IType::U64,
                instructions,
                batch,
                m,
                n,
                y.as_mut_ptr().cast(),
                m as isize,
                1,
                std::ptr::null(),
                std::ptr::null(),
                private_gemm_x86::DstKind::Full,
                private_gemm_x86::Accum::Replace,
                x.as_ptr().cast(),
                n as isize,
                1,
                false,
                std::ptr::null(),
                0,
                layer.weight.as_ptr().cast(),
                1,
                n as isize,
                false,
                (&raw const alpha).cast(),
                1,
            );
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        use faer::linalg::matmul::matmul;
        use faer::{Accum, MatMut, MatRef, Par};
        let _ = path;
        let x = MatRef::from_row_major_slice(&x[..batch * n], batch, n);
        let w = MatRef::from_row_major_slice(&layer.weight, m, n);
        let y = MatMut::from_row_major_slice_mut(&mut y[..batch * m], batch, m);
        matmul(y, Accum::Replace, x, w.transpose(), 1.0f32, Par::Seq);
    }
}

/// faer's AVX-512 kernels can return with the upper halves of the vector registers dirty; the
/// scalar (SSE) code that follows then runs 2-4x slower until they are cleared (measured: tree
/// normalisation after a batch went from 0.3 to 1.3 us per frame). `vzeroupper` clears them.
#[inline]
fn clear_upper_vector_state() {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU reported AVX just above.
            unsafe { zero_upper() };
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn zero_upper() {
    std::arch::x86_64::_mm256_zeroupper();
}

/// The one-frame kernel of `path`, or of the widest narrower path the CPU runs.
fn select_kernel(path: SimdPath) -> MatVecKernel {
    match path.within_cpu() {
        #[cfg(target_arch = "x86_64")]
        SimdPath::Avx512 => matvec_avx512_entry,
        #[cfg(target_arch = "x86_64")]
        SimdPath::Avx2 => matvec_avx2_entry,
        _ => matvec_portable,
    }
}

#[cfg(target_arch = "x86_64")]
fn matvec_avx512_entry(layer: &Dense, wt: &[f32], x: &[f32], y: &mut [f32]) {
    // SAFETY: chosen by `select_kernel` only after the CPU reported AVX-512F.
    unsafe { matvec_avx512(layer, wt, x, y) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn matvec_avx512(layer: &Dense, wt: &[f32], x: &[f32], y: &mut [f32]) {
    let (n, m) = (layer.inputs, layer.outputs);
    if wt.len() != n * m || x.len() < n || y.len() < m || layer.bias.len() != m {
        // Inconsistent sizes never come from `Mlp` (the loader checks them); stay safe anyway.
        return matvec_portable(layer, wt, x, y);
    }
    let mut base = 0;
    // SAFETY (all blocks): sizes checked above; each block reads wt[i*m + base .. + 16*N] for
    // i < n and writes y[base .. base + 16*N], all within bounds since base + 16*N <= m.
    while base + 128 <= m {
        unsafe { avx512_block::<8>(wt, &layer.bias, x, y, n, m, base) };
        base += 128;
    }
    // The rest of the whole 16-lane groups in one pass over the rows (a 96-wide layer is one
    // 6-register block, not a 64-wide one and two 16-wide ones, each re-reading every row).
    let groups = (m - base) / 16;
    unsafe {
        match groups {
            7 => avx512_block::<7>(wt, &layer.bias, x, y, n, m, base),
            6 => avx512_block::<6>(wt, &layer.bias, x, y, n, m, base),
            5 => avx512_block::<5>(wt, &layer.bias, x, y, n, m, base),
            4 => avx512_block::<4>(wt, &layer.bias, x, y, n, m, base),
            3 => avx512_block::<3>(wt, &layer.bias, x, y, n, m, base),
            2 => avx512_block::<2>(wt, &layer.bias, x, y, n, m, base),
            1 => avx512_block::<1>(wt, &layer.bias, x, y, n, m, base),
            _ => {}
        }
    }
    base += 16 * groups;
    for o in base..m {
        let mut acc = layer.bias[o];
        for (i, xi) in x[..n].iter().enumerate() {
            acc += wt[i * m + o] * xi;
        }
        y[o] = acc;
    }
}

/// `y[base..base+16N] = b + Σ_i x_i · Wᵀ[i, base..base+16N]` with N zmm accumulators in registers.
///
/// # Safety
/// The CPU has AVX-512F; `wt` is `[n, m]`, `x` has `n` values, `y` and `bias` `m`, and
/// `base + 16 * N <= m`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn avx512_block<const N: usize>(wt: &[f32], bias: &[f32], x: &[f32], y: &mut [f32], n: usize, m: usize, base: usize) {
    use std::arch::x86_64::{__m512, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_set1_ps, _mm512_storeu_ps};
    let mut acc: [__m512; N] = [_mm512_set1_ps(0.0); N];
    // SAFETY: the caller guarantees the bounds documented above.
    unsafe {
        for (a, acc) in acc.iter_mut().enumerate() {
            *acc = _mm512_loadu_ps(bias.as_ptr().add(base + 16 * a));
        }
        let w = wt.as_ptr();
        for i in 0..n {
            let xi = _mm512_set1_ps(*x.get_unchecked(i));
            let row = w.add(i * m + base);
            for (a, acc) in acc.iter_mut().enumerate() {
                *acc = _mm512_fmadd_ps(_mm512_loadu_ps(row.add(16 * a)), xi, *acc);
            }
        }
        for (a, acc) in acc.iter().enumerate() {
            _mm512_storeu_ps(y.as_mut_ptr().add(base + 16 * a), *acc);
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn matvec_avx2_entry(layer: &Dense, wt: &[f32], x: &[f32], y: &mut [f32]) {
    // SAFETY: chosen by `select_kernel` only after the CPU reported AVX2 and FMA.
    unsafe { matvec_avx2(layer, wt, x, y) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn matvec_avx2(layer: &Dense, wt: &[f32], x: &[f32], y: &mut [f32]) {
    // 64 outputs = 8 ymm accumulators, leaving registers for the weights.
    matvec_transposed::<true, 64>(layer, wt, x, y);
}

fn matvec_portable(layer: &Dense, wt: &[f32], x: &[f32], y: &mut [f32]) {
    matvec_transposed::<false, 32>(layer, wt, x, y);
}

/// Lanes of the narrowest output block (one zmm / two ymm).
const MIN_BLOCK: usize = 16;

#[inline(always)]
fn matvec_transposed<const FMA: bool, const BLOCK: usize>(layer: &Dense, wt: &[f32], x: &[f32], y: &mut [f32]) {
    let outputs = layer.outputs;
    let mut base = 0;
    while base + BLOCK <= outputs {
        output_block::<FMA, BLOCK>(wt, &layer.bias, outputs, base, x, y);
        base += BLOCK;
    }
    while base + MIN_BLOCK <= outputs {
        output_block::<FMA, MIN_BLOCK>(wt, &layer.bias, outputs, base, x, y);
        base += MIN_BLOCK;
    }
    for o in base..outputs {
        let mut acc = layer.bias[o];
        for (i, xi) in x.iter().enumerate() {
            acc += wt[i * outputs + o] * xi;
        }
        y[o] = acc;
    }
}

/// `y[base..base+W] = b + Σ_i x_i · Wᵀ[i, base..base+W]`, the W sums held in registers.
#[inline(always)]
fn output_block<const FMA: bool, const W: usize>(wt: &[f32], bias: &[f32], outputs: usize, base: usize, x: &[f32], y: &mut [f32]) {
    let mut acc = [0.0f32; W];
    acc.copy_from_slice(&bias[base..base + W]);
    for (i, &xi) in x.iter().enumerate() {
        let row = &wt[i * outputs + base..i * outputs + base + W];
        for l in 0..W {
            acc[l] = if FMA { row[l].mul_add(xi, acc[l]) } else { acc[l] + row[l] * xi };
        }
    }
    y[base..base + W].copy_from_slice(&acc);
}

/// `values[i] += bias[i % bias.len()]`, row by row: the output layer's bias in the batch path.
fn add_bias_in_place(values: &mut [f32], bias: &[f32]) {
    for row in values.chunks_exact_mut(bias.len().max(1)) {
        for (v, &b) in row.iter_mut().zip(bias) {
            *v += b;
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn layer(inputs: usize, outputs: usize, seed: u32) -> Dense {
        let mut s = seed;
        let mut next = || {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        Dense { weight: (0..inputs * outputs).map(|_| next()).collect(), bias: (0..outputs).map(|_| next()).collect(), inputs, outputs }
    }

    fn reference(mlp: &Mlp, x: &[f32]) -> Vec<f64> {
        let mut cur: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
        for (i, l) in mlp.layers().iter().enumerate() {
            let mut next = vec![0.0f64; l.outputs];
            for (o, n) in next.iter_mut().enumerate() {
                let mut s = f64::from(l.bias[o]);
                for (w, v) in l.weight[o * l.inputs..(o + 1) * l.inputs].iter().zip(&cur) {
                    s += f64::from(*w) * v;
                }
                *n = if i + 1 < mlp.layers().len() { 1.0 / (1.0 + (-s).exp()) } else { s };
            }
            cur = next;
        }
        cur
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn single_and_batch_match_f64_reference(seed in 0u32..1000, batch in 1usize..9, n in 1usize..70) {
            let mlp = Mlp::new(vec![layer(n, 33, seed), layer(33, 17, seed + 1), layer(17, 5, seed + 2)]);
            let mut s = seed;
            let x: Vec<f32> = (0..batch * n).map(|_| { s = s.wrapping_mul(747_796_405).wrapping_add(1); (s % 2000) as f32 / 500.0 - 2.0 }).collect();
            let mut scratch = [Vec::new(), Vec::new()];
            let mut out_batch = vec![0.0; batch * 5];
            mlp.forward_batch(&x, batch, &mut out_batch, &mut scratch);
            for b in 0..batch {
                let r = reference(&mlp, &x[b * n..(b + 1) * n]);
                let mut one = vec![0.0; 5];
                mlp.forward(&x[b * n..(b + 1) * n], &mut one, &mut scratch);
                for o in 0..5 {
                    prop_assert!((f64::from(one[o]) - r[o]).abs() <= 1e-5 * (1.0 + r[o].abs()), "single {o}: {} vs {}", one[o], r[o]);
                    prop_assert!((f64::from(out_batch[b * 5 + o]) - r[o]).abs() <= 1e-5 * (1.0 + r[o].abs()));
                }
            }
        }
    }

    #[test]
    fn every_kernel_matches_the_portable_one() {
        let l = layer(150, 200, 9);
        let x: Vec<f32> = (0..150).map(|i| (i as f32 * 0.37).sin()).collect();
        let mlp = Mlp::new(vec![l.clone()]);
        let wt = mlp.transposed[0].as_slice();
        let mut want = vec![0.0; 200];
        matvec_portable(&l, wt, &x, &mut want);
        for path in crate::simd::supported() {
            let k = select_kernel(path);
            let mut got = vec![0.0; 200];
            k(&l, wt, &x, &mut got);
            for o in 0..200 {
                assert!((got[o] - want[o]).abs() < 1e-4, "{path} {o}: {} vs {}", got[o], want[o]);
            }
        }
    }

    #[test]
    fn counts() {
        let mlp = Mlp::new(vec![layer(384, 128, 1), layer(128, 128, 2), layer(128, 128, 3), layer(128, 96, 4)]);
        assert_eq!(mlp.multiply_adds(), 384 * 128 + 2 * 128 * 128 + 128 * 96);
        assert_eq!((mlp.inputs(), mlp.outputs(), mlp.widest()), (384, 96, 384));
    }
}
