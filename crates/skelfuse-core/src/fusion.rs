//! The hand-made fusers (DESIGN §4 step 4): `mean`, `confidence` and `robust`.
//!
//! Each maps K views of J joints (`[K*J*3]` points in one common frame, `[K*J]` confidence levels)
//! to one skeleton (`[J*3]`) and a per-joint fused confidence (`[J]`). A view's joint takes part only
//! when its level is above NONE and its point is finite. The fused confidence is the highest level
//! among the views that carried the joint (for `robust`, among the views it kept as inliers), 0 with
//! NaN coordinates where no view saw the joint at all.

/// Number of K4ABT confidence levels (NONE, LOW, MEDIUM, HIGH).
pub const LEVELS: usize = 4;

/// Per-level weights of the `confidence` and `robust` fusers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfidenceWeights {
    /// Weight of NONE, LOW, MEDIUM, HIGH. NONE is always treated as 0, whatever is set here.
    /// Default 0, 0.25, 0.6, 1: the weights of the best open-source peer (PEERS.md §2.2), so our
    /// `confidence` baseline is theirs.
    pub per_level: [f32; LEVELS],
}

impl Default for ConfidenceWeights {
    fn default() -> Self {
        Self { per_level: [0.0, 0.25, 0.6, 1.0] }
    }
}

impl ConfidenceWeights {
    #[inline]
    fn of(&self, level: u8) -> f32 {
        if level == 0 {
            0.0
        } else {
            self.per_level[usize::from(level.min(3))]
        }
    }
}

/// Settings of the `robust` fuser.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustConfig {
    /// Base weights per confidence level.
    pub weights: ConfidenceWeights,
    /// Views further than this (mm) from the per-joint consensus are down-weighted by
    /// `(inlier_distance_mm / d)²`. 50 mm: the p90 disagreement of two MEDIUM views on the real
    /// dual recording (one view's distance from the consensus is smaller still), so true
    /// observations stay inliers and swapped or predicted (LOW) joints, typically further off, lose
    /// most of their weight. Chosen on simulated sessions apart from the test groups (24 sessions
    /// of 15 s: 35 and 50 mm within 0.1 %, 100 mm 4 % worse, 25 mm 1 % worse; docs/learning.md).
    pub inlier_distance_mm: f32,
    /// Weiszfeld iterations of the weighted geometric median used as the consensus. 4 converges to
    /// well under a millimetre for K ≤ 8 views.
    pub iterations: usize,
}

impl Default for RobustConfig {
    fn default() -> Self {
        Self { weights: ConfidenceWeights::default(), inlier_distance_mm: 50.0, iterations: 4 }
    }
}

/// Distances below this (mm) are clamped in the Weiszfeld step to avoid dividing by zero.
const WEISZFELD_EPS_MM: f32 = 1e-3;

/// A hand-made fuser.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HandFuser {
    /// Plain average of the valid views (what the paper trains towards).
    Mean,
    /// Average weighted by confidence level.
    Confidence(ConfidenceWeights),
    /// Per-joint consensus (weighted geometric median), far views down-weighted; a joint that no view
    /// observes (only LOW guesses) is their weighted mean.
    Robust(RobustConfig),
}

#[inline]
fn point(points: &[f32], idx: usize) -> [f32; 3] {
    [points[3 * idx], points[3 * idx + 1], points[3 * idx + 2]]
}

/// All three coordinates are finite, tested without branches: `x · 0` is 0 for a finite x and NaN
/// for NaN or ±inf, so the sum is 0 exactly when every coordinate is finite. (A short-circuit test
/// per coordinate was a third of the mirrored-view fix's time.)
#[inline]
pub(crate) fn is_finite3(p: [f32; 3]) -> bool {
    (p[0] * 0.0 + p[1] * 0.0 + p[2] * 0.0) == 0.0
}

#[inline]
fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

impl HandFuser {
    /// Base weight of a view's joint at `level`, before any consensus (0 for NONE).
    #[inline]
    pub fn base_weight(&self, level: u8) -> f32 {
        match self {
            HandFuser::Mean => f32::from(u8::from(level > 0)),
            HandFuser::Confidence(w) => w.of(level),
            HandFuser::Robust(r) => r.weights.of(level),
        }
    }

    /// Fuse every joint: `points` `[K*J*3]`, `confidence` `[K*J]` → `out_points` `[J*3]`, `out_confidence` `[J]`.
    pub fn fuse(&self, k: usize, j: usize, points: &[f32], confidence: &[u8], out_points: &mut [f32], out_confidence: &mut [f32]) {
        for joint in 0..j {
            let (p, c) = self.fuse_joint(k, j, joint, points, confidence);
            out_points[3 * joint..3 * joint + 3].copy_from_slice(&p);
            out_confidence[joint] = c;
        }
    }

    /// Fuse one joint of K views laid out as in [`HandFuser::fuse`]; returns (point, fused confidence).
    pub fn fuse_joint(&self, k: usize, j: usize, joint: usize, points: &[f32], confidence: &[u8]) -> ([f32; 3], f32) {
        self.fuse_joint_views((0..k).map(|v| (point(points, v * j + joint), confidence[v * j + joint])))
    }

    /// Fuse one joint from its views' (point, level) pairs, wherever they are stored; views that are
    /// NONE or not finite take no part, as in [`HandFuser::fuse`].
    #[inline]
    pub fn fuse_joint_views(&self, views: impl IntoIterator<Item = ([f32; 3], u8)>) -> ([f32; 3], f32) {
        let HandFuser::Robust(cfg) = self else {
            return self.mean_of_views(views);
        };
        let (mut stack, mut n, mut heap) = ([View::default(); STACK_VIEWS], 0, Vec::new());
        for (p, level) in views {
            let weight = self.base_weight(level);
            if weight > 0.0 && is_finite3(p) {
                let view = View { point: p, level, weight };
                if n < STACK_VIEWS {
                    stack[n] = view;
                    n += 1;
                } else {
                    if heap.is_empty() {
                        heap.extend_from_slice(&stack);
                    }
                    heap.push(view);
                }
            }
        }
        robust_views(if heap.is_empty() { &stack[..n] } else { &heap }, cfg)
    }

    /// `mean` and `confidence` on one joint's views as they come: [`weighted_mean`]'s sums in the
    /// same order, without first listing the views (which `robust` needs and these do not). Written
    /// out rather than feeding [`weighted_mean`] an iterator of views: that measured 2.5× slower.
    #[inline]
    fn mean_of_views(&self, views: impl IntoIterator<Item = ([f32; 3], u8)>) -> ([f32; 3], f32) {
        let (mut acc, mut total, mut level) = ([0.0f32; 3], 0.0f32, 0u8);
        for (p, l) in views {
            let w = self.base_weight(l);
            if w > 0.0 && is_finite3(p) {
                for (a, v) in acc.iter_mut().zip(p) {
                    *a += w * v;
                }
                total += w;
                level = level.max(l);
            }
        }
        if total > 0.0 { ([acc[0] / total, acc[1] / total, acc[2] / total], f32::from(level)) } else { ([f32::NAN; 3], 0.0) }
    }
}

/// The lowest level a view must report for `robust` to test it against the others: below it (LOW)
/// a joint is the tracker's guess, not an observation.
pub(crate) const OBSERVED: u8 = crate::levels::OBSERVED;

/// `robust` on the valid views of one joint, starting from their weighted mean; a joint that only
/// guesses report (no view at [`OBSERVED`] or above) is that weighted mean.
///
/// Why the guesses are not tested for inliers: guesses of a hidden joint disagree by more than the
/// inlier distance as a rule (the real tracker's LOW joints are ~60 mm off), so the test would keep
/// one of them and drop the others for no evidence against them, where their mean averages
/// independent errors. On 24 simulated sessions kept apart from the test groups, the mean of the
/// guesses measured 8 % lower error on those joints than the robust consensus and 2 % lower overall
/// (docs/learning.md).
fn robust_views(views: &[View], cfg: &RobustConfig) -> ([f32; 3], f32) {
    match weighted_mean(views, |v| v.weight) {
        Some((mean, level)) if is_the_mean(level, views.iter().map(|v| distance(v.point, mean)).fold(0.0, f32::max), cfg) => (mean, f32::from(level)),
        Some((mean, _)) => robust_joint(views, mean, cfg),
        None => ([f32::NAN; 3], 0.0),
    }
}

/// Share of the inlier distance within which every view of a joint must lie from the views' mean
/// for `robust` to be that mean without iterating ([`is_the_mean`]).
const SETTLED_SHARE: f32 = 0.45;

/// Whether `robust` on a joint's views is their weighted mean, so the Weiszfeld steps can be skipped
/// with the same result bit for bit, from the highest level among them and how far (mm) the
/// farthest lies from that mean: where only guesses report it (below [`OBSERVED`]; see
/// [`robust_views`]), or where the views are *settled*. Every view within r of the mean keeps every
/// iterate (a weighted mean of the views) within r of it too, so every view within 2r of the final
/// consensus; with 2r under the inlier distance no view is down-weighted and the fused point is the
/// weighted mean again, summed in the same order. The margin (0.45 instead of 0.5) covers the
/// iterates' rounding.
#[inline]
pub(crate) fn is_the_mean(highest_level: u8, farthest_mm: f32, cfg: &RobustConfig) -> bool {
    highest_level < OBSERVED || farthest_mm <= SETTLED_SHARE * cfg.inlier_distance_mm
}

/// Views of one joint held on the stack (more cameras than this use the heap).
const STACK_VIEWS: usize = 16;

/// One view's valid observation of a joint.
#[derive(Debug, Clone, Copy, Default)]
struct View {
    point: [f32; 3],
    level: u8,
    weight: f32,
}

/// Σ wᵢ·pᵢ / Σ wᵢ with `weight(view)` giving wᵢ; also the highest level among views with wᵢ > 0.
/// `None` when no view has weight.
#[inline]
fn weighted_mean(views: &[View], weight: impl Fn(&View) -> f32) -> Option<([f32; 3], u8)> {
    let mut acc = [0.0f32; 3];
    let mut total = 0.0f32;
    let mut level = 0u8;
    for v in views {
        let w = weight(v);
        if w > 0.0 {
            for (a, p) in acc.iter_mut().zip(v.point) {
                *a += w * p;
            }
            total += w;
            level = level.max(v.level);
        }
    }
    (total > 0.0).then(|| ([acc[0] / total, acc[1] / total, acc[2] / total], level))
}

fn robust_joint(views: &[View], start: [f32; 3], cfg: &RobustConfig) -> ([f32; 3], f32) {
    // Weighted geometric median by Weiszfeld iterations: the consensus a minority of views cannot drag.
    let mut consensus = start;
    for _ in 0..cfg.iterations {
        match weighted_mean(views, |v| v.weight / distance(v.point, consensus).max(WEISZFELD_EPS_MM)) {
            Some((next, _)) => consensus = next,
            None => break,
        }
    }
    let tau = cfg.inlier_distance_mm;
    let down_weight = |v: &View| {
        let d = distance(v.point, consensus);
        if d <= tau { v.weight } else { v.weight * (tau / d) * (tau / d) }
    };
    let fused = weighted_mean(views, down_weight).map_or(consensus, |(p, _)| p);
    let inlier_level = views.iter().filter(|v| distance(v.point, consensus) <= tau).map(|v| v.level).max();
    let level = inlier_level.or_else(|| views.iter().map(|v| v.level).max()).unwrap_or(0);
    (fused, f32::from(level))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const ALL: [HandFuser; 3] = [
        HandFuser::Mean,
        HandFuser::Confidence(ConfidenceWeights { per_level: [0.0, 0.25, 0.6, 1.0] }),
        HandFuser::Robust(RobustConfig {
            weights: ConfidenceWeights { per_level: [0.0, 0.25, 0.6, 1.0] },
            inlier_distance_mm: 100.0,
            iterations: 4,
        }),
    ];

    proptest! {
        #[test]
        fn identical_views_give_the_view(p in prop::collection::vec(-2000.0f32..2000.0, 3 * 5),
                                         c in prop::collection::vec(1u8..=2, 5), k in 1usize..5) {
            let points: Vec<f32> = (0..k).flat_map(|_| p.iter().copied()).collect();
            let conf: Vec<u8> = (0..k).flat_map(|_| c.iter().copied()).collect();
            for f in ALL {
                let mut out = vec![0.0; 15];
                let mut oc = vec![0.0; 5];
                f.fuse(k, 5, &points, &conf, &mut out, &mut oc);
                for i in 0..15 { prop_assert!((out[i] - p[i]).abs() < 1e-2, "{f:?} {i}: {} vs {}", out[i], p[i]); }
            }
        }

        /// Skipping the Weiszfeld steps where the views are settled gives the full computation's
        /// bits: far coordinates, tight and loose clusters, any inlier distance.
        #[test]
        fn settled_views_skip_the_steps_without_changing_a_bit(
            centre in prop::collection::vec(-8000.0f32..8000.0, 3),
            offsets in prop::collection::vec(-1.0f32..1.0, 3 * 6),
            levels in prop::collection::vec(1u8..=3, 6), k in 1usize..6,
            spread in 0.01f32..0.6, tau in 0.5f32..300.0,
        ) {
            let cfg = RobustConfig { inlier_distance_mm: tau, ..RobustConfig::default() };
            let views: Vec<View> = (0..k)
                .map(|i| {
                    let point = [0, 1, 2].map(|a| centre[a] + offsets[3 * i + a] * spread * tau / 3f32.sqrt());
                    View { point, level: levels[i].max(2), weight: HandFuser::Robust(cfg).base_weight(levels[i].max(2)) }
                })
                .collect();
            let (mean, _) = weighted_mean(&views, |v| v.weight).unwrap();
            let full = robust_joint(&views, mean, &cfg);
            let ours = robust_views(&views, &cfg);
            prop_assert_eq!(ours.0.map(f32::to_bits), full.0.map(f32::to_bits));
            prop_assert_eq!(ours.1, full.1);
        }

        #[test]
        fn camera_order_does_not_matter(points in prop::collection::vec(-2000.0f32..2000.0, 4 * 6 * 3),
                                        conf in prop::collection::vec(0u8..=2, 4 * 6),
                                        perm in Just([2usize, 0, 3, 1])) {
            let mut p2 = points.clone();
            let mut c2 = conf.clone();
            for (dst, &src) in perm.iter().enumerate() {
                p2[dst * 18..(dst + 1) * 18].copy_from_slice(&points[src * 18..(src + 1) * 18]);
                c2[dst * 6..(dst + 1) * 6].copy_from_slice(&conf[src * 6..(src + 1) * 6]);
            }
            for f in ALL {
                let (mut a, mut b) = (vec![0.0; 18], vec![0.0; 18]);
                let (mut ca, mut cb) = (vec![0.0; 6], vec![0.0; 6]);
                f.fuse(4, 6, &points, &conf, &mut a, &mut ca);
                f.fuse(4, 6, &p2, &c2, &mut b, &mut cb);
                for i in 0..18 {
                    prop_assert!(a[i].is_nan() == b[i].is_nan());
                    if a[i].is_finite() { prop_assert!((a[i] - b[i]).abs() < 0.05, "{f:?}: {} vs {}", a[i], b[i]); }
                }
                prop_assert_eq!(ca, cb);
            }
        }
    }

    #[test]
    fn none_never_contributes_and_all_none_is_nan() {
        let points = [0.0, 0.0, 0.0, 1000.0, 1000.0, 1000.0];
        for f in ALL {
            let (p, c) = f.fuse_joint(2, 1, 0, &points, &[2, 0]);
            assert_eq!((p, c), ([0.0; 3], 2.0), "{f:?}");
            let (p, c) = f.fuse_joint(2, 1, 0, &points, &[0, 0]);
            assert!(p[0].is_nan() && c == 0.0);
        }
    }

    #[test]
    fn robust_averages_guesses_and_tests_observations() {
        // Three LOW guesses 100–300 mm apart: none is evidence against the others, so their mean.
        let points = [0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 400.0, 0.0, 0.0];
        let robust = ALL[2];
        let (r, level) = robust.fuse_joint(3, 1, 0, &points, &[1, 1, 1]);
        assert_eq!((r, level), ([500.0 / 3.0, 0.0, 0.0], 1.0));
        // One of them observed (MEDIUM): the far guess loses its weight, the level is the observation's.
        let (r, level) = robust.fuse_joint(3, 1, 0, &points, &[2, 1, 1]);
        assert!(r[0] < 100.0, "{r:?}");
        assert_eq!(level, 2.0);
    }

    #[test]
    fn confidence_weights_and_robust_rejection() {
        // Two MEDIUM views agree, one LOW view is 400 mm off.
        let points = [0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 400.0, 0.0, 0.0];
        let conf = [2, 2, 1];
        let (m, _) = HandFuser::Mean.fuse_joint(3, 1, 0, &points, &conf);
        assert!((m[0] - 136.666).abs() < 0.01);
        let (c, _) = ALL[1].fuse_joint(3, 1, 0, &points, &conf);
        assert!((c[0] - (0.6 * 10.0 + 0.25 * 400.0) / 1.45).abs() < 0.01);
        let (r, level) = ALL[2].fuse_joint(3, 1, 0, &points, &conf);
        // The outlier keeps (100/390)² of its weight: the result stays near the two agreeing views.
        assert!(r[0] < 15.0, "robust kept the outlier: {r:?}");
        assert_eq!(level, 2.0);
        // NaN with a level above NONE is skipped by the fuser (validation upstream refuses it).
        let (p, _) = HandFuser::Mean.fuse_joint(2, 1, 0, &[f32::NAN, 0.0, 0.0, 5.0, 5.0, 5.0], &[2, 2]);
        assert_eq!(p, [5.0; 3]);
    }
}
