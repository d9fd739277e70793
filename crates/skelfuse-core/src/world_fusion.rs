//! A hand-made fusion in the world, then normalised: how the `mean`, `confidence` and `robust`
//! fusers and a residual network's world offsets (`world_level_mean_v1`, `world_robust_v1`) fuse
//! the views (DESIGN §4 step 4).
//!
//! The K world views (after the mirrored-view fix) are fused joint by joint with a
//! [`HandFuser`], and the fused skeleton is then normalised once on the kinematic tree (paper
//! Eq. 2–3) with the reference bone lengths.
//!
//! Why this order rather than normalising every view first and fusing the normalised views: the
//! normalisation turns the noise of a bone's two ends into noise of its direction, which for a
//! short bone with noisy ends (wrist → hand → hand tip, head → nose) is large and no longer
//! averages out; and a joint's normalised position carries the direction errors of every bone
//! above it in that view. Averaging the points first and taking the directions of the averaged
//! skeleton measured 3–23 % lower world MPJPE for the `confidence` fuser on simulated motions and
//! real motion capture (docs/learning.md).
//!
//! DESIGN §4 lists the normalisation (its step 3) before the fusion (step 4): the hand-made fusers
//! take the two in the other order, the network's input is still every view normalised (the paper's),
//! and the fused skeleton is normalised either way before it is rebuilt (step 5).
//!
//! A joint that no view reports (every view NONE) still needs a place, or the normalisation would
//! lose everything below it: it takes the plain mean of its (predicted) positions in the views that
//! track a body (some joint above NONE), and keeps the fused confidence 0, so it is reported as
//! unseen. Only when no view tracks a body is it NaN.
//!
//! A joint that only guesses report (fused level below MEDIUM) between an observed parent and an
//! observed child — a wrist hidden behind the other forearm, its elbow and hand in view, when the
//! arms are crossed — is *bridged* ([`bridge_guesses`]): moved to the point at the user's bone
//! lengths from both that is nearest the guess. The normalisation keeps bone directions and the
//! rebuild applies the user's lengths, so without it the observed child would hang from the guess,
//! its bone pointing from the guess towards it, and land one bone length from the guess instead of
//! where the cameras saw it.

use crate::fusion::{is_finite3, is_the_mean, HandFuser, RobustConfig, OBSERVED};
use crate::lanes;
use crate::normalize::{normalize_into, normalize_lanes_into};
use crate::topology::Topology;

/// A tile of world views to fuse ([`crate::lanes`]; one frame is the one-lane tile,
/// [`WorldTile::frame`]) and what the fused skeleton is bridged and normalised with.
#[derive(Debug, Clone, Copy)]
pub struct WorldTile<'a, const N: usize> {
    /// The kinematic tree.
    pub topology: &'a Topology,
    /// `[J]` the bone lengths of the normalised space (mm).
    pub reference_mm: &'a [f32],
    /// `[J]` rows: each frame's user's bone lengths (mm; what the rebuild applies, and the bridged
    /// joints' lengths, [`bridge_guesses`]).
    pub bone_lengths_mm: &'a [[f32; N]],
    /// K.
    pub cameras: usize,
    /// `[K*J*3]` rows: the views in the world (mm), after the mirrored-view fix.
    pub world: &'a [[f32; N]],
    /// `[K*J]` rows: their levels.
    pub levels: &'a [[u8; N]],
}

impl<'a> WorldTile<'a, 1> {
    /// One frame's flat views (`world` `[K*J*3]`, `levels` `[K*J]`, `bone_lengths_mm` `[J]`) as a
    /// one-lane tile.
    pub fn frame(topology: &'a Topology, reference_mm: &'a [f32], bone_lengths_mm: &'a [f32], cameras: usize, world: &'a [f32], levels: &'a [u8]) -> Self {
        Self { topology, reference_mm, bone_lengths_mm: lanes::rows(bone_lengths_mm), cameras, world: lanes::rows(world), levels: levels.as_chunks::<1>().0 }
    }
}

/// Where a tile's fusion goes.
#[derive(Debug)]
pub struct FusedTile<'a, const N: usize> {
    /// `[J*3]` rows: the fused skeleton before normalising (world mm).
    pub world: &'a mut [[f32; N]],
    /// `[J]` rows: the fuser's fused level per joint (0 where no view reported it).
    pub levels: &'a mut [[f32; N]],
    /// `[J*3]` rows: the fused skeleton normalised (mm, root at the origin).
    pub normalized: &'a mut [[f32; N]],
}

impl<'a> FusedTile<'a, 1> {
    /// One frame's flat outputs (`world` `[J*3]`, `levels` `[J]`, `normalized` `[J*3]`) as a
    /// one-lane tile.
    pub fn frame(world: &'a mut [f32], levels: &'a mut [f32], normalized: &'a mut [f32]) -> Self {
        Self { world: lanes::rows_mut(world), levels: lanes::rows_mut(levels), normalized: lanes::rows_mut(normalized) }
    }
}

/// Fuse one frame's K world views with `fuser` joint by joint, place the unreported joints, put in
/// the memory's places (`fill` `[J*3]` world mm, NaN: none; [`crate::memory`]), bridge the guessed
/// ones and normalise the result: without a fill, the reference the tile versions below give the
/// bits of.
pub fn fuse_and_normalize(fuser: &HandFuser, tile: &WorldTile<'_, 1>, fill: Option<&[f32]>, out: FusedTile<'_, 1>) {
    let WorldTile { topology, reference_mm, bone_lengths_mm, cameras, world, levels } = *tile;
    let FusedTile { world: fused_world, levels: fused_levels, normalized } = out;
    let joints = topology.num_joints();
    for j in 0..joints {
        let views = (0..cameras).map(|v| (lanes::point(world, v * joints + j, 0), levels[v * joints + j][0]));
        let (p, level) = fuser.fuse_joint_views(views);
        for a in 0..3 {
            fused_world[3 * j + a][0] = p[a];
        }
        fused_levels[j][0] = level;
    }
    place_unreported(cameras, joints, world, levels, fused_world, fused_levels);
    if let Some(fill) = fill {
        crate::memory::apply_fill(fill, fused_world.as_flattened_mut(), fused_levels.as_flattened_mut());
    }
    bridge_guesses(topology, bone_lengths_mm, fused_world, fused_levels);
    normalize_into(topology, fused_world.as_flattened(), reference_mm, normalized.as_flattened_mut());
}

/// [`fuse_and_normalize`] with the level mean (`HandFuser::Confidence` with `level_weights`) for
/// every lane of a tile of frames ([`crate::lanes`]). Each lane
/// gets exactly that fuser's arithmetic (views in camera order; a view counts where its level is
/// above NONE and its point finite), so one frame as a one-lane tile and 8 frames at once give the
/// same bits as [`fuse_and_normalize`].
#[inline(always)]
pub fn level_mean_and_normalize_lanes<const N: usize>(level_weights: &[f32; 4], tile: &WorldTile<'_, N>, fill: Option<&[[f32; N]]>, out: FusedTile<'_, N>) {
    let WorldTile { topology, reference_mm, bone_lengths_mm, cameras, world, levels } = *tile;
    let FusedTile { world: fused_world, levels: fused_levels, normalized: out_normalized } = out;
    let joints = topology.num_joints();
    for j in 0..joints {
        let (acc, total, best) = weighted_sums_lanes(level_weights, cameras, joints, j, world, levels);
        for l in 0..N {
            let seen = total[l] > 0.0;
            for a in 0..3 {
                fused_world[3 * j + a][l] = if seen { acc[a][l] / total[l] } else { f32::NAN };
            }
            fused_levels[j][l] = if seen { f32::from(best[l]) } else { 0.0 };
        }
    }
    place_unreported(cameras, joints, world, levels, fused_world, fused_levels);
    if let Some(fill) = fill {
        crate::memory::apply_fill_lanes(fill, fused_world, fused_levels);
    }
    bridge_guesses(topology, bone_lengths_mm, fused_world, fused_levels);
    normalize_lanes_into(topology, fused_world, reference_mm, out_normalized);
}

/// [`fuse_and_normalize`] with any hand-made `fuser` for every lane of a tile of frames: `mean` and `confidence` through
/// [`level_mean_and_normalize_lanes`] (`mean` is the level mean with every level above NONE
/// weighted 1), `robust` through [`robust_and_normalize_lanes`]. Either way a lane gets the bits
/// [`fuse_and_normalize`] gives its frame.
#[inline(always)]
pub fn fuse_and_normalize_lanes<const N: usize>(fuser: &HandFuser, tile: &WorldTile<'_, N>, fill: Option<&[[f32; N]]>, out: FusedTile<'_, N>) {
    match fuser {
        HandFuser::Mean => level_mean_and_normalize_lanes(&[0.0, 1.0, 1.0, 1.0], tile, fill, out),
        HandFuser::Confidence(weights) => level_mean_and_normalize_lanes(&weights.per_level, tile, fill, out),
        HandFuser::Robust(config) => robust_and_normalize_lanes(config, tile, fill, out),
    }
}

/// [`fuse_and_normalize`] with `robust` for every lane of a tile of frames. Per joint, the views'
/// weighted mean and how far the farthest view lies from it are computed for every lane at once
/// (branch-free, a view that does not count leaves the sums as they were); where that settles the
/// joint (only guesses, or every view well inside the inlier distance: `fusion::is_the_mean`, the
/// scalar fuser's own test) the mean is the result,
/// and the other lanes run the scalar fuser. So a lane gets the bits of `HandFuser::Robust` on its
/// frame, and the common case costs one pass over the views instead of six. (Running the Weiszfeld
/// steps branch-free on every lane measured slower: a tile's joints are rarely unsettled in all
/// eight frames, and then the vector work is wasted on the lanes that needed none.)
#[inline(always)]
pub fn robust_and_normalize_lanes<const N: usize>(config: &RobustConfig, tile: &WorldTile<'_, N>, fill: Option<&[[f32; N]]>, out: FusedTile<'_, N>) {
    let WorldTile { topology, reference_mm, bone_lengths_mm, cameras, world, levels } = *tile;
    let FusedTile { world: fused_world, levels: fused_levels, normalized: out_normalized } = out;
    let joints = topology.num_joints();
    let (points, _) = world.as_chunks::<3>();
    let per_level = &config.weights.per_level;
    let fuser = HandFuser::Robust(*config);
    for j in 0..joints {
        // The weighted mean of the views that count (NaN where none does), their highest level.
        let (acc, total, best) = weighted_sums_lanes(per_level, cameras, joints, j, world, levels);
        let mean = [0, 1, 2].map(|a| std::array::from_fn::<f32, N, _>(|l| if total[l] > 0.0 { acc[a][l] / total[l] } else { f32::NAN }));
        // How far the farthest view that counts lies from the mean.
        let mut farthest = [0.0f32; N];
        for v in 0..cameras {
            let ([x, y, z], level) = (&points[v * joints + j], &levels[v * joints + j]);
            for l in 0..N {
                let (dx, dy, dz) = (x[l] - mean[0][l], y[l] - mean[1][l], z[l] - mean[2][l]);
                let d = (dx * dx + dy * dy + dz * dz).sqrt();
                let counts = counted_weight(per_level, level[l], x[l], y[l], z[l]) > 0.0;
                farthest[l] = if counts { farthest[l].max(d) } else { farthest[l] };
            }
        }
        for l in 0..N {
            let (p, level) = if total[l] <= 0.0 {
                ([f32::NAN; 3], 0.0)
            } else if is_the_mean(best[l], farthest[l], config) {
                ([mean[0][l], mean[1][l], mean[2][l]], f32::from(best[l]))
            } else {
                fuser.fuse_joint_views((0..cameras).map(|v| (lanes::point(world, v * joints + j, l), levels[v * joints + j][l])))
            };
            for a in 0..3 {
                fused_world[3 * j + a][l] = p[a];
            }
            fused_levels[j][l] = level;
        }
    }
    place_unreported(cameras, joints, world, levels, fused_world, fused_levels);
    if let Some(fill) = fill {
        crate::memory::apply_fill_lanes(fill, fused_world, fused_levels);
    }
    bridge_guesses(topology, bone_lengths_mm, fused_world, fused_levels);
    normalize_lanes_into(topology, fused_world, reference_mm, out_normalized);
}

/// A view's weight for one joint in one lane: its level's in `level_weights` (NONE, LOW, MEDIUM,
/// HIGH), 0 where it does not count — NONE whatever its weight says (as `ConfidenceWeights`), or a
/// point that is not finite. Branch-free (comparisons, not a table lookup), so the lanes run as one
/// vector.
#[inline(always)]
fn counted_weight(level_weights: &[f32; 4], level: u8, x: f32, y: f32, z: f32) -> f32 {
    let w = if level >= 3 { level_weights[3] } else if level == 2 { level_weights[2] } else if level == 1 { level_weights[1] } else { 0.0 };
    if (w > 0.0) & ((x * 0.0 + y * 0.0 + z * 0.0) == 0.0) { w } else { 0.0 }
}

/// Joint `j`'s weighted sums over the views, every lane at once: per axis Σ w·p, Σ w and the highest
/// level that counted, with [`counted_weight`] and the views in camera order. A view that does not
/// count leaves the sums as they were (a select, not a multiply by 0, which NaN would survive).
#[inline(always)]
fn weighted_sums_lanes<const N: usize>(
    level_weights: &[f32; 4],
    cameras: usize,
    joints: usize,
    j: usize,
    world: &[[f32; N]],
    levels: &[[u8; N]],
) -> ([[f32; N]; 3], [f32; N], [u8; N]) {
    let (points, _) = world.as_chunks::<3>();
    let (mut acc, mut total, mut best) = ([[0.0f32; N]; 3], [0.0f32; N], [0u8; N]);
    for v in 0..cameras {
        let ([x, y, z], level) = (&points[v * joints + j], &levels[v * joints + j]);
        for l in 0..N {
            let w = counted_weight(level_weights, level[l], x[l], y[l], z[l]);
            let counts = w > 0.0;
            let (ax, ay, az) = (acc[0][l] + w * x[l], acc[1][l] + w * y[l], acc[2][l] + w * z[l]);
            acc[0][l] = if counts { ax } else { acc[0][l] };
            acc[1][l] = if counts { ay } else { acc[1][l] };
            acc[2][l] = if counts { az } else { acc[2][l] };
            total[l] = if counts { total[l] + w } else { total[l] };
            best[l] = if counts { best[l].max(level[l]) } else { best[l] };
        }
    }
    (acc, total, best)
}

/// Bridge the joints that only guesses report between an observed parent and an observed child,
/// lane by lane (see the module docs): where the rebuild would leave the child more than
/// [`BRIDGE_MISS_MM`] from where it was seen, such a joint moves to the point at the user's bone
/// lengths `bone_lengths_mm` (`[J]` rows) from its parent and from its first observed child that is
/// nearest where it was guessed ([`bridge_point`]). Its level stays a guess's.
pub fn bridge_guesses<const N: usize>(topology: &Topology, bone_lengths_mm: &[[f32; N]], fused_world: &mut [[f32; N]], fused_levels: &[[f32; N]]) {
    let (parents, observed) = (topology.parents(), f32::from(OBSERVED));
    for (j, &parent) in parents.iter().enumerate() {
        let Ok(parent) = usize::try_from(parent) else { continue };
        for l in 0..N {
            if fused_levels[j][l] >= observed || fused_levels[parent][l] < observed {
                continue;
            }
            let Some(child) = (0..parents.len()).find(|&c| parents[c] == j as i32 && fused_levels[c][l] >= observed) else { continue };
            let (to_parent, to_child) = (bone_lengths_mm[j][l], bone_lengths_mm[child][l]);
            let (p, c, guess) = (lanes::point(fused_world, parent, l), lanes::point(fused_world, child, l), lanes::point(fused_world, j, l));
            if rebuilt_miss(p, c, guess, to_parent, to_child) <= BRIDGE_MISS_MM {
                continue;
            }
            let placed = bridge_point(p, c, guess, to_parent, to_child);
            for a in 0..3 {
                fused_world[3 * j + a][l] = placed[a];
            }
        }
    }
}

/// How far (mm) a guessed joint may leave its observed child from where the cameras saw it before
/// it is bridged: about twice a MEDIUM joint's noise, so a guess that agrees with the observations
/// is kept. Where a limb is bent the circle of bridge points is wide and only the guess's side picks
/// a point on it; for knees hidden behind the other leg that measured worse than the tracker's own
/// guess (docs/learning.md).
pub const BRIDGE_MISS_MM: f32 = 30.0;

/// How far the rebuild would put `child` from where it is when its parent joint stays at `guess`:
/// the joint `a` mm from `parent` towards the guess, then the child `b` mm from it towards `child`.
fn rebuilt_miss(parent: [f32; 3], child: [f32; 3], guess: [f32; 3], a: f32, b: f32) -> f32 {
    let length = |v: [f32; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let (to_guess, to_child) = ([0, 1, 2].map(|i| guess[i] - parent[i]), [0, 1, 2].map(|i| child[i] - guess[i]));
    let (lg, lc) = (length(to_guess), length(to_child));
    if !(lg > 1e-3 && lc > 1e-3) {
        return f32::INFINITY;
    }
    let rebuilt = [0, 1, 2].map(|i| parent[i] + a * to_guess[i] / lg + b * to_child[i] / lc);
    length([0, 1, 2].map(|i| rebuilt[i] - child[i]))
}

/// The point `a` mm from `parent` and `b` mm from `child` nearest `guess`: on the circle where the
/// two spheres meet, the guess's side of the line between them. Where they do not meet (the two
/// joints further apart than `a + b`, or one sphere inside the other) the point `a` mm from
/// `parent` on the line through both that comes nearest `b` mm from `child`. A guess on the line
/// gives the circle's centre; lengths or points that give no line keep the guess.
pub fn bridge_point(parent: [f32; 3], child: [f32; 3], guess: [f32; 3], a: f32, b: f32) -> [f32; 3] {
    let sub = |p: [f32; 3], q: [f32; 3]| [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
    let dot = |p: [f32; 3], q: [f32; 3]| p[0] * q[0] + p[1] * q[1] + p[2] * q[2];
    let axis = sub(child, parent);
    let d = dot(axis, axis).sqrt();
    if !(d > 1e-3 && a > 0.0 && b > 0.0 && d.is_finite() && is_finite3(guess)) {
        return guess;
    }
    let u = axis.map(|v| v / d);
    // Distance along the axis of the circle's centre, clamped to the parent's sphere.
    let along = ((d * d + a * a - b * b) / (2.0 * d)).clamp(-a, a);
    let radius = (a * a - along * along).max(0.0).sqrt();
    let centre = [0, 1, 2].map(|i| parent[i] + along * u[i]);
    let off = sub(guess, centre);
    let across = dot(off, u);
    let side = [0, 1, 2].map(|i| off[i] - across * u[i]);
    let norm = dot(side, side).sqrt();
    if norm > 1e-6 {
        [0, 1, 2].map(|i| centre[i] + radius * side[i] / norm)
    } else {
        centre
    }
}

/// Joints with fused level 0, lane by lane: the plain mean of their finite points in the views that
/// track a body (some joint above NONE in that lane).
fn place_unreported<const N: usize>(cameras: usize, joints: usize, world: &[[f32; N]], levels: &[[u8; N]], fused_world: &mut [[f32; N]], fused_levels: &[[f32; N]]) {
    for l in 0..N {
        if (0..joints).all(|j| fused_levels[j][l] > 0.0) {
            continue;
        }
        let tracked: Vec<bool> = (0..cameras).map(|v| (0..joints).any(|j| levels[v * joints + j][l] > 0)).collect();
        for j in (0..joints).filter(|&j| fused_levels[j][l] == 0.0) {
            let (mut sum, mut count) = ([0.0f32; 3], 0.0f32);
            for v in (0..cameras).filter(|&v| tracked[v]) {
                let p = lanes::point(world, v * joints + j, l);
                if is_finite3(p) {
                    sum = [sum[0] + p[0], sum[1] + p[1], sum[2] + p[2]];
                    count += 1.0;
                }
            }
            let place = if count > 0.0 { [sum[0] / count, sum[1] / count, sum[2] / count] } else { [f32::NAN; 3] };
            for a in 0..3 {
                fused_world[3 * j + a][l] = place[a];
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::fusion::ConfidenceWeights;

    /// A chain root → a → b with reference lengths 10 and 5.
    fn chain() -> Topology {
        Topology::new("chain", vec!["root".into(), "a".into(), "b".into()], vec![-1, 0, 1], vec![0.0, 10.0, 5.0]).unwrap()
    }

    fn run(points: &[[f32; 3]], levels: &[u8], cameras: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let t = chain();
        let world: Vec<f32> = points.iter().flatten().copied().collect();
        let (mut fused, mut normalized, mut confidence) = (vec![0.0; 9], vec![0.0; 9], vec![0.0; 3]);
        let weights = [0.0, 0.05, 1.0, 1.0];
        let fuser = HandFuser::Confidence(ConfidenceWeights { per_level: weights });
        let r = t.reference_bone_lengths_mm();
        fuse_and_normalize(&fuser, &WorldTile::frame(&t, r, r, cameras, &world, levels), None, FusedTile::frame(&mut fused, &mut confidence, &mut normalized));
        // The lanes' level mean, one frame as a one-lane tile, gives the same bits.
        let (mut f1, mut c1, mut n1) = (vec![[0.0]; 9], vec![[0.0]; 3], vec![[0.0]; 9]);
        let (levels1, _) = levels.as_chunks::<1>();
        let lengths = lanes::rows(t.reference_bone_lengths_mm());
        let tile = WorldTile { topology: &t, reference_mm: r, bone_lengths_mm: lengths, cameras, world: lanes::rows(&world), levels: levels1 };
        level_mean_and_normalize_lanes(&weights, &tile, None, FusedTile { world: &mut f1, levels: &mut c1, normalized: &mut n1 });
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&n1.concat()), bits(&normalized));
        assert_eq!(bits(&c1.concat()), bits(&confidence));
        (fused, normalized, confidence)
    }

    #[test]
    fn averages_the_points_then_takes_the_directions() {
        // Two views of b, off the x axis on opposite sides: each view alone points a → b 45° away
        // from x, their average lies on it.
        let points = [[100.0, 0.0, 0.0], [120.0, 0.0, 0.0], [130.0, 10.0, 0.0], [100.0, 0.0, 0.0], [120.0, 0.0, 0.0], [130.0, -10.0, 0.0]];
        let (world, normalized, confidence) = run(&points, &[2; 6], 2);
        assert_eq!(&world[6..], &[130.0, 0.0, 0.0]);
        assert_eq!(normalized, vec![0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 15.0, 0.0, 0.0]);
        assert_eq!(confidence, vec![2.0; 3]);
    }

    #[test]
    fn a_bridge_point_is_at_both_lengths_on_the_guess_side() {
        let dist = |p: [f32; 3], q: [f32; 3]| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        let (parent, child) = ([0.0, 0.0, 0.0], [300.0, 0.0, 0.0]);
        let placed = bridge_point(parent, child, [100.0, -400.0, 0.0], 250.0, 100.0);
        assert!((dist(placed, parent) - 250.0).abs() < 1e-3 && (dist(placed, child) - 100.0).abs() < 1e-3, "{placed:?}");
        assert!(placed[1] < 0.0 && placed[2].abs() < 1e-3, "not on the guess's side: {placed:?}");
        // Too far apart for the bones: on the line, `a` from the parent.
        assert_eq!(bridge_point(parent, [500.0, 0.0, 0.0], [9.0, 9.0, 9.0], 250.0, 100.0), [250.0, 0.0, 0.0]);
        // A guess on the line: the circle's centre; no direction: the guess.
        let on_line = bridge_point(parent, child, [50.0, 0.0, 0.0], 250.0, 100.0);
        assert!((on_line[0] - (300.0f32.powi(2) + 250.0f32.powi(2) - 100.0f32.powi(2)) / 600.0).abs() < 1e-3);
        assert_eq!(bridge_point(parent, parent, [7.0, 8.0, 9.0], 250.0, 100.0), [7.0, 8.0, 9.0]);
    }

    #[test]
    fn a_guess_between_observed_joints_is_bridged() {
        // An arm: shoulder → wrist (250 mm) → hand (80 mm); the wrist only guessed (LOW), 400 mm
        // off the line, the shoulder and the hand observed.
        let t = Topology::new("arm", vec!["shoulder".into(), "wrist".into(), "hand".into()], vec![-1, 0, 1], vec![0.0, 250.0, 80.0]).unwrap();
        let fuse = |guess: [f32; 3], levels: [u8; 3]| {
            let world: Vec<f32> = [[0.0, 0.0, 0.0], guess, [300.0, 0.0, 0.0]].iter().flatten().copied().collect();
            let (mut fused, mut normalized, mut confidence) = (vec![0.0; 9], vec![0.0; 9], vec![0.0; 3]);
            let fuser = HandFuser::Confidence(ConfidenceWeights::default());
            let r = t.reference_bone_lengths_mm();
            fuse_and_normalize(&fuser, &WorldTile::frame(&t, r, r, 1, &world, &levels), None, FusedTile::frame(&mut fused, &mut confidence, &mut normalized));
            (fused, normalized, confidence)
        };
        let (fused, normalized, confidence) = fuse([300.0, 400.0, 0.0], [2, 1, 2]);
        // The wrist at 250 from the shoulder and 80 from the hand, on the guess's side (+y); rebuilt,
        // the hand lands where it was seen.
        let w = [fused[3], fused[4], fused[5]];
        assert!(((w[0] * w[0] + w[1] * w[1]).sqrt() - 250.0).abs() < 1e-2 && w[1] > 0.0, "{w:?}");
        assert!((normalized[6] - 300.0).abs() < 1e-2 && normalized[7].abs() < 1e-2, "hand rebuilt at {:?}", &normalized[6..]);
        assert_eq!(confidence, vec![2.0, 1.0, 2.0]);
        // A guess that already leaves the hand within BRIDGE_MISS_MM of where it was seen is kept;
        // so is one whose parent is only guessed too.
        let plausible = [230.0, 60.0, 0.0];
        assert!(rebuilt_miss([0.0; 3], [300.0, 0.0, 0.0], plausible, 250.0, 80.0) < BRIDGE_MISS_MM);
        assert_eq!(&fuse(plausible, [2, 1, 2]).0[3..6], &plausible);
        assert_eq!(&fuse([300.0, 400.0, 0.0], [1, 1, 2]).0[3..6], &[300.0, 400.0, 0.0]);
    }

    #[test]
    fn an_unreported_joint_keeps_its_place_and_level_zero() {
        // Joint a is NONE in both views: placed at the mean of its predictions, so b below it keeps
        // its direction; a view without a body (all NONE, zeros) takes no part.
        let points = [[0.0; 3], [12.0, 0.0, 0.0], [12.0, 5.0, 0.0], [0.0; 3], [8.0, 0.0, 0.0], [8.0, 5.0, 0.0], [0.0; 3], [0.0; 3], [0.0; 3]];
        let levels = [2, 0, 2, 2, 0, 2, 0, 0, 0];
        let (world, normalized, confidence) = run(&points, &levels, 3);
        assert_eq!(&world[3..6], &[10.0, 0.0, 0.0]);
        assert_eq!(normalized, vec![0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 10.0, 5.0, 0.0]);
        assert_eq!(confidence, vec![2.0, 0.0, 2.0]);
        // No view tracks a body: NaN everywhere, level 0.
        let (world, normalized, confidence) = run(&[[0.0; 3]; 3], &[0; 3], 1);
        assert!(world.iter().chain(&normalized[3..]).all(|v| v.is_nan()));
        assert_eq!(confidence, vec![0.0; 3]);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod robust_lane_props {
    use super::*;
    use crate::fusion::{ConfidenceWeights, RobustConfig};
    use proptest::prelude::*;

    proptest! {
        /// `robust` in lanes is the scalar fuser, bit for bit, on views that agree up to noise with
        /// some far off, any levels and settings.
        #[test]
        fn robust_lanes_are_the_scalar_fuser(
            truth in prop::collection::vec(-1500.0f32..1500.0, 3 * 3),
            noise in prop::collection::vec(-30.0f32..30.0, 4 * 3 * 3),
            far in prop::collection::vec(prop::bool::weighted(0.3), 4 * 3),
            levels in prop::collection::vec(0u8..=3, 4 * 3),
            low in 0.0f32..1.0, inlier in 5.0f32..200.0, iterations in 1usize..8,
        ) {
            let t = Topology::new("chain", vec!["root".into(), "a".into(), "b".into()], vec![-1, 0, 1], vec![0.0, 100.0, 50.0]).unwrap();
            let (k, j) = (4, 3);
            let world: Vec<f32> = (0..k * j * 3).map(|i| truth[i % 9] + noise[i] + if far[i / 3] { 400.0 } else { 0.0 }).collect();
            let config = RobustConfig { weights: ConfidenceWeights { per_level: [0.0, low, 0.6, 1.0] }, inlier_distance_mm: inlier, iterations };
            let (mut f1, mut n1, mut c1) = (vec![0.0; j * 3], vec![0.0; j * 3], vec![0.0; j]);
            let (r, fuser) = (t.reference_bone_lengths_mm(), HandFuser::Robust(config));
            fuse_and_normalize(&fuser, &WorldTile::frame(&t, r, r, k, &world, &levels), None, FusedTile::frame(&mut f1, &mut c1, &mut n1));
            let (mut f2, mut c2, mut n2) = (vec![0.0; j * 3], vec![0.0; j], vec![0.0; j * 3]);
            let (levels1, _) = levels.as_chunks::<1>();
            let tile = WorldTile { topology: &t, reference_mm: r, bone_lengths_mm: lanes::rows(r), cameras: k, world: lanes::rows(&world), levels: levels1 };
            robust_and_normalize_lanes(&config, &tile, None, FusedTile::frame(&mut f2, &mut c2, &mut n2));
            let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits(&f2), bits(&f1));
            prop_assert_eq!(bits(&c2), bits(&c1));
            prop_assert_eq!(bits(&n2), bits(&n1));
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod lane_tests {
    use super::*;
    use crate::fusion::ConfidenceWeights;
    use crate::lanes::LANES;

    /// Eight frames at once give each frame's bits from the scalar fusion, with NONE, LOW, NaN and
    /// an unreported joint in some lanes.
    #[test]
    fn a_tile_is_its_frames_one_by_one() {
        let t = Topology::k4abt_32();
        let (k, j) = (3, 32);
        let weights = [0.0, 0.05, 1.0, 1.0];
        let confidence = HandFuser::Confidence(ConfidenceWeights { per_level: weights });
        let frames: Vec<(Vec<f32>, Vec<u8>)> = (0..LANES)
            .map(|f| {
                let mut world: Vec<f32> = (0..k * j * 3).map(|i| ((i * 7 + f * 13) as f32 * 0.37).sin() * 400.0).collect();
                let mut levels: Vec<u8> = (0..k * j).map(|i| ((i + f) % 4) as u8).collect();
                world[3 * (f + 2)] = f32::NAN;
                levels[f + 2] = 2;
                for v in 0..k {
                    levels[v * j + 5 + f] = 0; // joint 5 + f unreported in every view
                }
                (world, levels)
            })
            .collect();
        let (mut world_tile, mut level_tile) = (vec![[0.0f32; LANES]; k * j * 3], vec![[0u8; LANES]; k * j]);
        for (lane, (w, l)) in frames.iter().enumerate() {
            lanes::put(w, lane, &mut world_tile);
            for (row, &v) in level_tile.iter_mut().zip(l) {
                row[lane] = v;
            }
        }
        for fuser in [confidence, HandFuser::Robust(RobustConfig::default()), HandFuser::Mean] {
            let (mut fused, mut levels, mut normalized) = (vec![[0.0; LANES]; j * 3], vec![[0.0; LANES]; j], vec![[0.0; LANES]; j * 3]);
            let lengths: Vec<[f32; LANES]> = t.reference_bone_lengths_mm().iter().enumerate().map(|(b, &r)| std::array::from_fn(|lane| r * (1.0 + 0.01 * (b + lane) as f32))).collect();
            let tile = WorldTile { topology: &t, reference_mm: t.reference_bone_lengths_mm(), bone_lengths_mm: &lengths, cameras: k, world: &world_tile, levels: &level_tile };
            fuse_and_normalize_lanes(&fuser, &tile, None, FusedTile { world: &mut fused, levels: &mut levels, normalized: &mut normalized });
            for (lane, (w, l)) in frames.iter().enumerate() {
                let (mut f1, mut n1, mut c1) = (vec![0.0; j * 3], vec![0.0; j * 3], vec![0.0; j]);
                let frame_lengths: Vec<f32> = lengths.iter().map(|r| r[lane]).collect();
                let frame = WorldTile::frame(&t, t.reference_bone_lengths_mm(), &frame_lengths, k, w, l);
                fuse_and_normalize(&fuser, &frame, None, FusedTile::frame(&mut f1, &mut c1, &mut n1));
                let lane_of = |tile: &[[f32; LANES]]| tile.iter().map(|r| r[lane].to_bits()).collect::<Vec<_>>();
                assert_eq!(lane_of(&normalized), n1.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), "{fuser:?}, lane {lane}");
                assert_eq!(lane_of(&levels), c1.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), "{fuser:?}, lane {lane}");
                assert_eq!(c1[5 + lane], 0.0);
                assert!(n1.iter().all(|v| v.is_finite()));
            }
        }
    }
}
