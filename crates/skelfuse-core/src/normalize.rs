//! Kinematic-tree normalisation (paper Eq. 2–3) and its inverse, plus bone-length estimation.
//!
//! Normalisation walks the bones from the root: each bone keeps its direction and takes a given
//! length, then the root is moved to the origin. Denormalisation rebuilds a skeleton with given
//! bone lengths at a given root position. Both work on one skeleton, a flat `[J*3]` slice in mm;
//! NaN in an input joint propagates to that joint and everything below it in the tree.

use crate::topology::Topology;

/// Bones shorter than this (mm) have no direction: the child is placed on its parent.
pub const DEGENERATE_BONE_MM: f32 = 1e-6;

/// Confidence level from which a joint counts as observed (K4ABT MEDIUM).
pub const OBSERVED_LEVEL: u8 = crate::levels::OBSERVED;

/// Walk the bones root first, placing each child at `parent + length * direction(source)`.
/// One division per bone (`length / |d|`); a bone shorter than [`DEGENERATE_BONE_MM`] puts the child
/// on its parent, and NaN in `source` propagates.
#[inline]
fn rebuild(topology: &Topology, source: &[f32], bone_lengths_mm: &[f32], root_mm: [f32; 3], out: &mut [f32]) {
    // Whole points ([f32; 3]) per index: one bounds check per access instead of three.
    let (src, _) = source.as_chunks::<3>();
    let (dst, _) = out.as_chunks_mut::<3>();
    dst[topology.root()] = root_mm;
    for &(p, c) in topology.bones() {
        let (a, b) = (src[c], src[p]);
        let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        // NaN stays on the scaling path, so it propagates to the child.
        let scale = if n > DEGENERATE_BONE_MM || n.is_nan() { bone_lengths_mm[c] / n } else { 0.0 };
        let base = dst[p];
        dst[c] = [base[0] + scale * d[0], base[1] + scale * d[1], base[2] + scale * d[2]];
    }
}

/// [`rebuild`] for every lane of a tile at once ([`crate::lanes`]): `source` and `out` are `[S*J*3]`
/// rows (S skeletons, then joints, then xyz), every skeleton's root goes to `root_mm`. Each lane gets
/// exactly [`rebuild`]'s arithmetic; only the order of the work differs (each bone for every lane at
/// once, in vector instructions). Kept beside [`rebuild`] rather than instead of it: as a one-lane
/// tile this code measured 20 % slower than the scalar walk, which `fuse()` on one frame uses.
#[inline(always)]
fn rebuild_lanes<const N: usize>(topology: &Topology, source: &[[f32; N]], bone_lengths_mm: &[f32], root_mm: [[f32; N]; 3], out: &mut [[f32; N]]) {
    let j3 = topology.num_joints() * 3;
    if j3 == 0 {
        return;
    }
    for (src, dst) in source.chunks_exact(j3).zip(out.chunks_exact_mut(j3)) {
        // Whole points ([row; 3]) per index: one bounds check per access instead of three.
        let (src, _) = src.as_chunks::<3>();
        let (dst, _) = dst.as_chunks_mut::<3>();
        dst[topology.root()] = root_mm;
        for &(p, c) in topology.bones() {
            let (a, b) = (&src[c], &src[p]);
            let d: [[f32; N]; 3] = std::array::from_fn(|axis| std::array::from_fn(|l| a[axis][l] - b[axis][l]));
            let length = bone_lengths_mm[c];
            let scale: [f32; N] = std::array::from_fn(|l| {
                let n = (d[0][l] * d[0][l] + d[1][l] * d[1][l] + d[2][l] * d[2][l]).sqrt();
                // NaN stays on the scaling path, so it propagates to the child; `|`, not `||`: a
                // select per lane, not a branch.
                if (n > DEGENERATE_BONE_MM) | n.is_nan() { length / n } else { 0.0 }
            });
            let base = dst[p];
            dst[c] = std::array::from_fn(|axis| std::array::from_fn(|l| base[axis][l] + scale[l] * d[axis][l]));
        }
    }
}

/// Paper Eq. 2–3 for one skeleton: `positions` and `out` are `[J*3]` mm, `bone_lengths_mm` is `[J]`
/// (entry j = length of the bone `parents[j] → j`; the root entry is ignored). The root lands at the origin.
pub fn normalize_into(topology: &Topology, positions: &[f32], bone_lengths_mm: &[f32], out: &mut [f32]) {
    rebuild(topology, positions, bone_lengths_mm, [0.0; 3], out);
}

/// [`normalize_into`] for S skeletons in each lane of a tile ([`crate::lanes`]): `positions` and
/// `out` are `[S*J*3]` rows, `bone_lengths_mm` `[J]`. Bit for bit as one skeleton at a time.
#[inline(always)]
pub fn normalize_lanes_into<const N: usize>(topology: &Topology, positions: &[[f32; N]], bone_lengths_mm: &[f32], out: &mut [[f32; N]]) {
    rebuild_lanes(topology, positions, bone_lengths_mm, [[0.0; N]; 3], out);
}

/// The inverse step: a skeleton with the directions of `normalized` (`[J*3]`), the bone lengths
/// `bone_lengths_mm` (`[J]`) and its root at `root_mm`, written to `out` (`[J*3]` mm).
pub fn denormalize_into(topology: &Topology, normalized: &[f32], bone_lengths_mm: &[f32], root_mm: [f32; 3], out: &mut [f32]) {
    rebuild(topology, normalized, bone_lengths_mm, root_mm, out);
}

/// Length (mm) of the bone ending at `child` in one skeleton.
#[inline]
pub fn bone_length(positions: &[f32], parent: usize, child: usize) -> f32 {
    let (points, _) = positions.as_chunks::<3>();
    length_between(points[child], points[parent])
}

/// `|child − parent|` in mm.
#[inline]
fn length_between(child: [f32; 3], parent: [f32; 3]) -> f32 {
    let d = [child[0] - parent[0], child[1] - parent[1], child[2] - parent[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Median bone lengths over many skeletons, counting a bone in a skeleton only where both of its
/// joints are observed (confidence ≥ MEDIUM) and finite.
///
/// `positions` is `[T*J*3]` mm, `confidence` `[T*J]`. Entry j of the result is the median length
/// of the bone ending at j, or `None` where no skeleton observed it (and for the root).
pub fn estimate_bone_lengths(topology: &Topology, positions: &[f32], confidence: &[u8]) -> Vec<Option<f32>> {
    let j = topology.num_joints();
    let frames = confidence.len() / j;
    let mut out = vec![None; j];
    let mut samples = Vec::with_capacity(frames);
    for &(p, c) in topology.bones() {
        samples.clear();
        for t in 0..frames {
            let conf = &confidence[t * j..(t + 1) * j];
            if conf[p] >= OBSERVED_LEVEL && conf[c] >= OBSERVED_LEVEL {
                let l = bone_length(&positions[t * j * 3..(t + 1) * j * 3], p, c);
                if l.is_finite() {
                    samples.push(l);
                }
            }
        }
        out[c] = median(&mut samples);
    }
    out
}

/// Median of `values` (reordered in place), `None` when empty. Even counts give the mean of the two middles.
pub fn median(values: &mut [f32]) -> Option<f32> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let (_, &mut hi, _) = values.select_nth_unstable_by(n / 2, f32::total_cmp);
    if n % 2 == 1 {
        return Some(hi);
    }
    let lo = values[..n / 2].iter().copied().fold(f32::NEG_INFINITY, f32::max);
    Some(0.5 * (lo + hi))
}

/// Settings of the running bone-length estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneLengthConfig {
    /// Histogram bin width (mm). The estimate is the mean of the observations in the median's bin,
    /// so it is within one bin of the exact median (and exact when the observations agree); 1 mm is
    /// well below the tracker's noise (≈ 10 mm).
    pub bin_mm: f32,
    /// Longest bone the histogram resolves (mm); longer observations count in the top bin. 1024 mm
    /// is over twice the longest human bone (the femur, ≈ 500 mm).
    pub max_mm: f32,
    /// Once every bone has this many observations its median has settled (the median of 512
    /// samples moves by well under a bin per new sample), and only one frame in `settled_stride`
    /// is observed: it saves most of the estimate's per-frame cost.
    pub settle_after: u64,
    /// See `settle_after`; 16 still adds about 2 observations per second per view at 30 fps (a
    /// settled median of ≥ 512 samples barely moves for them), and makes the estimate's share of the
    /// per-frame cost small: an observation is a square root and a histogram step per bone and view.
    pub settled_stride: u64,
}

impl Default for BoneLengthConfig {
    fn default() -> Self {
        Self { bin_mm: 1.0, max_mm: 1024.0, settle_after: 512, settled_stride: 16 }
    }
}

/// The running median of each bone's observed length since the last reset: the user's own bone
/// lengths (DESIGN §4 step 5). Each bone keeps a histogram and a pointer to its median bin, so an
/// observation costs O(1) and the estimate settles instead of wandering as frames go by.
#[derive(Debug, Clone)]
pub struct BoneLengthEstimator {
    config: BoneLengthConfig,
    bins: usize,
    /// Per joint (bone ending at it).
    medians: Vec<RunningMedian>,
    current_mm: Vec<f32>,
    /// Frames offered to `observe`, and whether every bone has settled.
    frames: u64,
    settled: bool,
    /// `[B*K]` mm: this frame's observed lengths ([`observed_lengths_into`]), kept between frames.
    observed_mm: Vec<f32>,
}

#[derive(Debug, Clone, Default)]
struct RunningMedian {
    histogram: Vec<u32>,
    /// Sum of the observations in each bin (mm).
    sums: Vec<f64>,
    count: u64,
    /// Index of the bin holding the lower median, and how many samples lie in bins below it.
    bin: usize,
    below: u64,
}

impl RunningMedian {
    fn push(&mut self, b: usize, value_mm: f32) {
        if self.histogram.is_empty() {
            return;
        }
        // The counters in locals and the bins as slices: written through `self`, every store to a
        // bin made the compiler reload the counters from memory (it could not rule out aliasing),
        // a chain of store-to-load round trips per sample that was most of the estimate's cost.
        let (histogram, sums) = (&mut self.histogram[..], &mut self.sums[..]);
        let (mut bin, mut below) = (if self.count == 0 { b } else { self.bin }, self.below);
        histogram[b] += 1;
        sums[b] += f64::from(value_mm);
        let count = self.count + 1;
        below += u64::from(b < bin);
        // Move the pointer until `below <= rank < below + histogram[bin]` holds again. A sample
        // moves it by at most one bin unless it crosses empty bins: that step is a select (which side
        // of the median a noisy sample lands on is a coin toss, a mispredicted branch), the loops
        // only finish the rare longer moves.
        let rank = (count - 1) / 2;
        let down = rank < below;
        let stepped = bin - usize::from(down);
        below -= if down { u64::from(histogram[stepped]) } else { 0 };
        bin = stepped;
        while rank < below {
            bin -= 1;
            below -= u64::from(histogram[bin]);
        }
        let here = u64::from(histogram[bin]);
        let up = rank >= below + here;
        below += if up { here } else { 0 };
        bin += usize::from(up);
        while rank >= below + u64::from(histogram[bin]) {
            below += u64::from(histogram[bin]);
            bin += 1;
        }
        (self.count, self.bin, self.below) = (count, bin, below);
    }

    /// The median in mm: the mean of the observations in the median's bin.
    fn value_mm(&self) -> f32 {
        (self.sums[self.bin] / f64::from(self.histogram[self.bin])) as f32
    }
}

impl BoneLengthEstimator {
    /// Start from `initial_mm` (`[J]`, used until a bone is observed).
    pub fn new(initial_mm: &[f32], config: BoneLengthConfig) -> Self {
        let bin_mm = if config.bin_mm.is_finite() && config.bin_mm > 0.0 { config.bin_mm } else { BoneLengthConfig::default().bin_mm };
        let max_mm = if config.max_mm.is_finite() && config.max_mm > bin_mm { config.max_mm } else { BoneLengthConfig::default().max_mm };
        let bins = (max_mm / bin_mm).ceil() as usize;
        Self {
            config: BoneLengthConfig { bin_mm, max_mm, settle_after: config.settle_after, settled_stride: config.settled_stride.max(1) },
            bins,
            medians: vec![RunningMedian::default(); initial_mm.len()],
            current_mm: initial_mm.to_vec(),
            frames: 0,
            settled: false,
            observed_mm: Vec::new(),
        }
    }

    /// The current estimate, `[J]` mm (root entry as given initially).
    pub fn lengths_mm(&self) -> &[f32] {
        &self.current_mm
    }

    /// Feed the observed bones of K views of one frame: `positions` `[K*J*3]` (any frame: lengths are
    /// frame-independent), `confidence` `[K*J]`.
    pub fn observe(&mut self, topology: &Topology, positions: &[f32], confidence: &[u8]) {
        self.frames += 1;
        if self.settled && !self.frames.is_multiple_of(self.config.settled_stride) {
            return;
        }
        observed_lengths_into(topology, positions, confidence, &mut self.observed_mm);
        let views = confidence.len() / topology.num_joints().max(1);
        let (bin_mm, bins) = (self.config.bin_mm, self.bins);
        for (&(_, c), lengths) in topology.bones().iter().zip(self.observed_mm.chunks_exact(views.max(1))) {
            let m = &mut self.medians[c];
            let mut added = false;
            for &l in lengths {
                if l.is_finite() && l > DEGENERATE_BONE_MM {
                    if m.histogram.is_empty() {
                        m.histogram = vec![0; bins];
                        m.sums = vec![0.0; bins];
                    }
                    m.push(((l / bin_mm) as usize).min(bins - 1), l);
                    added = true;
                }
            }
            if added {
                self.current_mm[c] = m.value_mm();
            }
        }
        if !self.settled && self.frames.is_multiple_of(64) {
            let after = self.config.settle_after;
            self.settled = topology.bones().iter().all(|&(_, c)| self.medians[c].count >= after);
        }
    }
}

/// Every bone's length in every view of one frame, bone-major (`out` `[B*K]` mm, B bones in
/// [`Topology::bones`] order), NaN where either end is below [`OBSERVED_LEVEL`]: `positions`
/// `[K*J*3]` mm, `confidence` `[K*J]`.
///
/// Computed for the whole frame before any histogram is touched: the square roots then no longer
/// sit between a histogram update and the next sample's (often mispredicted) median-pointer
/// branch, which was most of the estimate's cost.
fn observed_lengths_into(topology: &Topology, positions: &[f32], confidence: &[u8], out: &mut Vec<f32>) {
    let j = topology.num_joints();
    // Each view's levels and whole points, sliced once per frame rather than once per bone.
    let (points, _) = positions.as_chunks::<3>();
    out.clear();
    for &(p, c) in topology.bones() {
        for (conf, view) in confidence.chunks_exact(j).zip(points.chunks_exact(j)) {
            let observed = conf[p] >= OBSERVED_LEVEL && conf[c] >= OBSERVED_LEVEL;
            let l = length_between(view[c], view[p]);
            out.push(if observed { l } else { f32::NAN });
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn skeleton_strategy(j: usize) -> impl Strategy<Value = Vec<f32>> {
        prop::collection::vec(-1500.0f32..1500.0, j * 3)
    }

    proptest! {
        #[test]
        fn normalisation_keeps_directions_and_sets_lengths(p in skeleton_strategy(32),
                                                           lengths in prop::collection::vec(20.0f32..500.0, 32)) {
            let t = Topology::k4abt_32();
            let mut n = vec![0.0; 96];
            normalize_into(&t, &p, &lengths, &mut n);
            prop_assert_eq!(&n[0..3], &[0.0, 0.0, 0.0]);
            for &(a, b) in t.bones() {
                let src = bone_length(&p, a, b);
                prop_assume!(src > 1.0);
                let l = bone_length(&n, a, b);
                prop_assert!((l - lengths[b]).abs() < 1e-3 * lengths[b], "bone {a}->{b}: {l} vs {}", lengths[b]);
                // Same direction: the cosine between source and normalised bone is 1.
                let mut dot = 0.0;
                for i in 0..3 { dot += (p[3*b+i] - p[3*a+i]) * (n[3*b+i] - n[3*a+i]); }
                prop_assert!((dot / (src * l) - 1.0).abs() < 1e-4);
            }
        }

        #[test]
        fn denormalize_with_own_lengths_reconstructs(p in skeleton_strategy(25)) {
            let t = Topology::kinect_v2_25();
            let mut own = vec![0.0; 25];
            for &(a, b) in t.bones() { own[b] = bone_length(&p, a, b); prop_assume!(own[b] > 1.0); }
            let mut n = vec![0.0; 75];
            normalize_into(&t, &p, t.reference_bone_lengths_mm(), &mut n);
            let mut back = vec![0.0; 75];
            denormalize_into(&t, &n, &own, [p[0], p[1], p[2]], &mut back);
            for i in 0..75 { prop_assert!((back[i] - p[i]).abs() < 0.05, "{i}: {} vs {}", back[i], p[i]); }
        }
    }

    #[test]
    fn frames_as_lanes_normalise_bit_for_bit_as_one_at_a_time() {
        use crate::lanes::{put, LANES};
        // Two views per frame, LANES frames; NaN, a degenerate bone and a zero bone in some frames.
        let t = Topology::k4abt_32();
        let (j3, views) = (96, 2);
        let frames: Vec<Vec<f32>> = (0..LANES)
            .map(|f| {
                let mut p: Vec<f32> = (0..views * j3).map(|i| ((i * 37 + f * 101) % 997) as f32 * 1.37 - 600.0).collect();
                match f {
                    1 => p[3 * 19] = f32::NAN,
                    2 => p.copy_within(3 * 5..3 * 6, 3 * 6), // ELBOW_LEFT on SHOULDER_LEFT: zero bone
                    3 => p[3 * 7 + 1] = p[3 * 6 + 1] + 1e-7, // WRIST_LEFT next to ELBOW_LEFT
                    _ => {}
                }
                p
            })
            .collect();
        let mut tile = vec![[0.0; LANES]; views * j3];
        for (lane, p) in frames.iter().enumerate() {
            put(p, lane, &mut tile);
        }
        let mut out = vec![[0.0; LANES]; views * j3];
        normalize_lanes_into(&t, &tile, t.reference_bone_lengths_mm(), &mut out);
        for (lane, p) in frames.iter().enumerate() {
            let mut want = vec![0.0; views * j3];
            for v in 0..views {
                normalize_into(&t, &p[v * j3..(v + 1) * j3], t.reference_bone_lengths_mm(), &mut want[v * j3..(v + 1) * j3]);
            }
            let got: Vec<f32> = crate::lanes::points(&out, lane).flatten().collect();
            let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(&want), "frame {lane}");
        }
    }

    #[test]
    fn nan_propagates_down_the_tree_only() {
        let t = Topology::k4abt_32();
        let mut p: Vec<f32> = (0..96).map(|i| (i as f32) * 10.0 + (i % 7) as f32).collect();
        p[3 * 19] = f32::NAN; // KNEE_LEFT
        let mut n = vec![0.0; 96];
        normalize_into(&t, &p, t.reference_bone_lengths_mm(), &mut n);
        for j in [19, 20, 21] { assert!(n[3 * j].is_nan()); }
        for j in [18, 22, 23, 26] { assert!(n[3 * j].is_finite()); }
    }

    #[test]
    fn median_and_estimate() {
        assert_eq!(median(&mut []), None);
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
        let t = Topology::kinect_v2_25();
        let mut p = vec![0.0f32; 3 * 75];
        let mut c = vec![2u8; 75];
        for f in 0..3 { p[f * 75 + 3 + 1] = 100.0 * (f as f32 + 1.0); } // SpineMid y = 100, 200, 300
        c[25 + 1] = 1; // frame 1 SpineMid only LOW: not counted
        let est = estimate_bone_lengths(&t, &p, &c);
        assert_eq!(est[1], Some(200.0));
        assert_eq!(est[0], None);
    }

    #[test]
    fn running_estimate_follows_the_median() {
        let t = Topology::kinect_v2_25();
        let mut e = BoneLengthEstimator::new(t.reference_bone_lengths_mm(), BoneLengthConfig::default());
        assert_eq!(e.lengths_mm()[1], 300.0);
        let mut p = vec![0.0f32; 75];
        let c = vec![2u8; 25];
        for (i, y) in [250.0, 251.0, 900.0, 249.0, 250.0, 252.0, 248.0, 250.0].iter().enumerate() {
            p[4] = *y;
            e.observe(&t, &p, &c);
            if i == 0 { assert_eq!(e.lengths_mm()[1], 250.0); }
        }
        assert!((e.lengths_mm()[1] - 250.0).abs() <= 1.0, "{}", e.lengths_mm()[1]);
    }

    proptest! {
        #[test]
        fn running_median_matches_exact_median(samples in prop::collection::vec(1.0f32..1000.0, 1..200)) {
            let t = Topology::new("pair", vec!["a".into(), "b".into()], vec![-1, 0], vec![0.0, 100.0]).unwrap();
            let mut e = BoneLengthEstimator::new(t.reference_bone_lengths_mm(), BoneLengthConfig::default());
            let mut seen = Vec::new();
            for &l in &samples {
                e.observe(&t, &[0.0, 0.0, 0.0, l, 0.0, 0.0], &[2, 2]);
                seen.push(l);
                let mut sorted = seen.clone();
                sorted.sort_by(f32::total_cmp);
                let lower = sorted[(sorted.len() - 1) / 2];
                // Within one bin of the exact lower median.
                prop_assert!((e.lengths_mm()[1] - lower).abs() <= 1.0 + 1e-3, "{} vs {lower}", e.lengths_mm()[1]);
            }
        }
    }
}
