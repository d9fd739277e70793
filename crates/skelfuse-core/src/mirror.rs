//! Fix mirrored views (DESIGN §4 step 2): a body tracker that sees a person from behind often
//! takes the back for the front — it labels their left side as the right one, and turns the whole
//! body to match: face, toes and bent knees point to the camera instead of away. This step finds
//! such views and swaps the labels back; with [`MirrorConfig::whole_body`] it also reflects the view
//! through its own coronal plane (the plane through its root across the hips and shoulders and up
//! the spine, whose normal is the view's facing below), which turns face and feet back, and judges
//! the views' agreement on the view so un-mirrored. Off by default: neither real rig we have shows a
//! mirror of either kind, and on the simulator's whole-body mirrors it still misjudges a ring whose
//! two back views mirror at once before a facing history exists, and frames of a turn.
//!
//! Per frame, on the views already mapped into the world, every assignment of "swapped / not
//! swapped" to the K views gets a cost in millimetres, and the cheapest one wins:
//! - **the other views**: for each pair of views, the mean distance between their left/right
//!   joints under the assignment (a mirrored view disagrees with a correct one by the width of the
//!   body, tens of centimetres, where noise is a few centimetres);
//! - **the torso's facing**: the facing direction from a view's labels (`up × (right − left)` of
//!   hips and shoulders) flips when its labels do. A tracker that reports the person facing *away*
//!   from its camera saw the back and did not mirror it, so un-mirroring such a view costs
//!   [`MirrorConfig::facing_away_penalty_mm`];
//! - **the previous frames**: a person turns smoothly, so a facing that points against the previous
//!   frame's fused facing costs up to [`MirrorConfig::facing_flip_mm`] (this is what catches a rig
//!   whose every camera sees the back), and changing a view's decision costs
//!   [`MirrorConfig::hysteresis_mm`] (tracker swaps last for many frames);
//! - **the evidence against that history**: the previous facing is only as good as the frames it
//!   came from. A first frame whose two side views are both mirrored is best explained by a person
//!   facing *away* from the front camera, and a history anchored on that kept a whole session
//!   mirrored: staying wrong costs one frame's penalties, turning back costs the flip of every view
//!   at once. So each frame also weighs its own evidence alone (no history terms): by how much it
//!   prefers the best assignment of the opposite facing to the one decided, beyond one view's
//!   [`MirrorConfig::facing_away_penalty_mm`], is added to a *regret* that decays by
//!   [`MirrorConfig::regret_decay`] per frame, and the next frame's assignments of the opposite
//!   facing cost that much less. One view's labels against the history (a tracker that keeps a view
//!   mirrored while the person turns towards it) or one swap fewer count nothing; several views'
//!   labels against it, frame after frame, add up until the facing turns back.
//! - every swap costs [`MirrorConfig::swap_cost_mm`], so an undecidable view is left as it came.
//! - the history starts from the first frame that tells which way the person faces: a frame where
//!   the two facings tie (a front view and a mirrored back view, nothing else: either may be the
//!   mirrored one) is decided but starts none.
//!
//! Up to [`MAX_EXHAUSTIVE_VIEWS`] views every assignment is tried; beyond that, greedy single-view
//! flips from the previous decision, without the regret. Topologies without left/right joint names are left alone.

use crate::lanes::{point, rows_mut, LANES};
use crate::topology::Topology;

/// Views up to which every swap assignment (2^K) is tried.
pub const MAX_EXHAUSTIVE_VIEWS: usize = 10;

/// Costs (mm) of the swap decision; see the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MirrorConfig {
    /// Cost of swapping any view: a view is swapped only when that buys more agreement than this.
    pub swap_cost_mm: f32,
    /// Cost of swapping a view whose labels say the person faces away from its camera (such a
    /// view saw the back and labelled it correctly).
    pub facing_away_penalty_mm: f32,
    /// A view "faces away" when cos(angle between its labelled facing and the direction to its
    /// camera) is below this (−0.3 ≈ 107°).
    pub facing_away_cos: f32,
    /// Cost of a view facing exactly against the previous frame's fused facing (scaled by
    /// `(1 − cos) / 2`).
    pub facing_flip_mm: f32,
    /// Cost of changing a view's decision from the previous frame.
    pub hysteresis_mm: f32,
    /// Share of the regret (the frames' own evidence against the facing history, mm) kept from one
    /// frame to the next.
    pub regret_decay: f32,
    /// Fewest left/right joints two views must share for their agreement to count.
    pub min_shared_joints: usize,
    /// Undo a whole-body mirror (relabel, then reflect through the view's coronal plane) rather
    /// than a label swap alone, for a tracker that turns face and feet too when it takes the back
    /// for the front (off by default: see the module docs).
    pub whole_body: bool,
}

impl Default for MirrorConfig {
    fn default() -> Self {
        Self {
            swap_cost_mm: 20.0,
            facing_away_penalty_mm: 150.0,
            facing_away_cos: -0.3,
            facing_flip_mm: 120.0,
            hysteresis_mm: 10.0,
            regret_decay: 0.8,
            min_shared_joints: 3,
            whole_body: false,
        }
    }
}

/// Left/right structure of a topology, found from its joint names.
#[derive(Debug, Clone, PartialEq)]
struct Sides {
    /// For each joint, its left/right twin (itself on the midline).
    twin: Vec<usize>,
    /// `(joint, twin)` for each joint that has a twin.
    paired_twins: Vec<(usize, usize)>,
    /// (left hip, right hip, left shoulder, right shoulder).
    torso: Option<[usize; 4]>,
    /// Joint whose direction from the root is "up" along the spine.
    neck: Option<usize>,
}

impl Sides {
    fn of(topology: &Topology) -> Option<Self> {
        let upper: Vec<String> = topology.names().iter().map(|n| n.to_uppercase()).collect();
        let twin = topology.twins().to_vec();
        let paired_twins: Vec<(usize, usize)> = (0..twin.len()).filter(|&i| twin[i] != i).map(|i| (i, twin[i])).collect();
        if paired_twins.is_empty() {
            return None;
        }
        let side = |part: &str, side: &str| upper.iter().position(|n| n.contains(part) && n.contains(side));
        let torso = match (side("HIP", "LEFT"), side("HIP", "RIGHT"), side("SHOULDER", "LEFT"), side("SHOULDER", "RIGHT")) {
            (Some(a), Some(b), Some(c), Some(d)) => Some([a, b, c, d]),
            _ => None,
        };
        let neck = upper.iter().position(|n| n.contains("NECK"));
        Some(Self { twin, paired_twins, torso, neck })
    }
}

/// What the evidence steps need to know of the rig and topology: the left/right structure, the
/// root joint, K views of J joints, and the fewest left/right joints a view pair must share.
#[derive(Debug, Clone, Copy)]
struct Layout<'a> {
    sides: &'a Sides,
    root: usize,
    views: usize,
    joints: usize,
    min_shared: usize,
    /// Whether a view's mirrored alternative is reflected through its coronal plane too
    /// ([`MirrorConfig::whole_body`]).
    whole_body: bool,
}

/// The per-frame mirrored-view fixer of one rig; keeps the previous frame's decisions and facing.
#[derive(Debug, Clone)]
pub struct MirrorFixer {
    sides: Option<Sides>,
    config: MirrorConfig,
    root: usize,
    joints: usize,
    swapped: Vec<bool>,
    facing: Option<[f32; 3]>,
    /// The frames' own evidence against `facing` (mm); see the module docs.
    regret_mm: f32,
    /// Whether a frame's own evidence has backed `facing` since the last reset.
    facing_confirmed: bool,
    scratch: Scratch,
}

/// Per-frame buffers, kept between frames so the fix allocates nothing.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// `[K*J]` rows: 1 where the joint is above NONE and finite in that view (per lane), else 0.
    seen: Vec<f32>,
    /// The same for a tile of [`LANES`] frames.
    seen_lanes: Vec<[f32; LANES]>,
    /// `[K*J*3]` rows: each view as it would be un-mirrored ([`unmirrored_into`]), one frame or a tile.
    unmirrored: Vec<f32>,
    unmirrored_lanes: Vec<[f32; LANES]>,
    /// One frame's evidence, or a tile's (one per lane).
    evidence: Vec<Evidence>,
    unary: Vec<[f32; 2]>,
    /// `[K]`: whether each view's labels face away from its camera ([`faces_away`]).
    away: Vec<bool>,
    /// `[K]`: each view's labelled facing · the previous fused facing (0 without either; empty
    /// once the facing history is backed).
    along: Vec<f32>,
    /// `[K]`: the unary costs without the previous frames' terms.
    frame_unary: Vec<[f32; 2]>,
    /// `[2^K]`: the cost of every swap assignment ([`exhaustive_costs`]).
    costs: Vec<f32>,
    decision: Vec<bool>,
    points: Vec<[f32; 3]>,
    levels: Vec<u8>,
}

/// What the views of one frame say about mirroring before the previous frames are consulted
/// (it depends on that frame alone, so a tile's frames get theirs at once).
#[derive(Debug, Clone, Default)]
struct Evidence {
    /// Per view: the facing from its labels ([`facing_lanes`]), None where the torso is not seen.
    facings: Vec<Option<[f32; 3]>>,
    /// Per view: its root point (world mm).
    roots: Vec<[f32; 3]>,
    /// `[K*K]`: per view pair a < b, their agreement as labelled and mirrored ([`pairwise_lanes`]).
    pair: Vec<Option<[f32; 2]>>,
}

impl MirrorFixer {
    /// A fixer for `cameras` views of `topology`.
    pub fn new(topology: &Topology, cameras: usize, config: MirrorConfig) -> Self {
        let j = topology.num_joints();
        Self {
            sides: Sides::of(topology),
            config,
            root: topology.root(),
            joints: j,
            swapped: vec![false; cameras],
            facing: None,
            regret_mm: 0.0,
            facing_confirmed: false,
            scratch: Scratch::default(),
        }
    }

    /// The decisions of the last frame: `true` where that view was swapped back.
    pub fn swapped(&self) -> &[bool] {
        &self.swapped
    }

    /// Forget the previous frames (a new person, a new recording).
    pub fn reset(&mut self) {
        self.swapped.iter_mut().for_each(|s| *s = false);
        self.facing = None;
        self.regret_mm = 0.0;
        self.facing_confirmed = false;
    }

    /// Detect and swap back mirrored views of one frame in place: `world` `[K*J*3]` world mm,
    /// `confidence` `[K*J]`, `camera_centres_mm` `[K]` (each camera's position in the world).
    pub fn fix(&mut self, world: &mut [f32], confidence: &mut [u8], camera_centres_mm: &[[f32; 3]]) {
        let Some(sides) = self.sides.as_ref() else { return };
        let layout = self.layout(sides);
        let sc = &mut self.scratch;
        let (world, levels) = (rows_mut(world), confidence.as_chunks_mut::<1>().0);
        sc.seen.resize(layout.views * layout.joints, 0.0);
        sc.unmirrored.resize(layout.views * layout.joints * 3, 0.0);
        sc.evidence.resize_with(1, Evidence::default);
        evidence(layout, world, levels, rows_mut(&mut sc.seen), rows_mut(&mut sc.unmirrored), 1, &mut sc.evidence);
        self.decide_and_swap(world, levels, 0, camera_centres_mm);
    }

    /// [`Self::fix`] for the first `frames` (≤ [`LANES`]) frames of a tile, in order: `world`
    /// `[K*J*3]` rows and `levels` `[K*J]` rows ([`crate::lanes`]). The evidence of all
    /// frames is gathered at once, frames as vector lanes; the decisions, which depend on the previous
    /// frame's, follow frame by frame. Bit for bit as [`Self::fix`] on each frame in turn.
    pub fn fix_tile(&mut self, world: &mut [[f32; LANES]], levels: &mut [[u8; LANES]], frames: usize, camera_centres_mm: &[[f32; 3]]) {
        let Some(sides) = self.sides.as_ref() else { return };
        let layout = self.layout(sides);
        let sc = &mut self.scratch;
        sc.seen_lanes.resize(layout.views * layout.joints, [0.0; LANES]);
        sc.unmirrored_lanes.resize(layout.views * layout.joints * 3, [0.0; LANES]);
        sc.evidence.resize_with(LANES, Evidence::default);
        evidence_of_tile(layout, world, levels, &mut sc.seen_lanes, &mut sc.unmirrored_lanes, frames, &mut sc.evidence);
        for lane in 0..frames {
            self.decide_and_swap(world, levels, lane, camera_centres_mm);
        }
    }

    fn layout<'a>(&self, sides: &'a Sides) -> Layout<'a> {
        Layout { sides, root: self.root, views: self.swapped.len(), joints: self.joints, min_shared: self.config.min_shared_joints, whole_body: self.config.whole_body }
    }

    /// Decide one frame (lane `lane` of `world` `[K*J*3]` rows and `levels` `[K*J]` rows) from its
    /// evidence and the previous frame, swap back the views decided mirrored, and remember the decision.
    fn decide_and_swap<const N: usize>(&mut self, world: &mut [[f32; N]], levels: &mut [[u8; N]], lane: usize, camera_centres_mm: &[[f32; 3]]) {
        let Some(sides) = self.sides.as_ref() else { return };
        let (k, j) = (self.swapped.len(), self.joints);
        let sc = &mut self.scratch;
        let ev = &sc.evidence[lane];
        let c = &self.config;
        sc.away.clear();
        sc.away.extend(ev.facings.iter().zip(&ev.roots).zip(camera_centres_mm).map(|((&f, &root), &camera)| faces_away(c, f, root, camera)));
        let views = || self.swapped.iter().zip(&ev.facings).zip(&sc.away);
        sc.unary.clear();
        sc.unary.extend(views().map(|((&was, &facing), &away)| unary_costs(c, was, self.facing.map(|f| (f, c.facing_flip_mm)), facing, away)));
        // Until a frame backs the facing history, weigh each frame's own evidence against it (once
        // backed, the regret stays 0 and none of this runs).
        let weigh = self.facing.is_some() && !self.facing_confirmed;
        let mut anchors = true;
        if k <= MAX_EXHAUSTIVE_VIEWS {
            // How far each view's labels point along the previous facing: an assignment's fused facing
            // turns against it where the sum, with the swapped views' signs flipped, is negative.
            sc.along.clear();
            if weigh {
                let prev = self.facing.unwrap_or_default();
                sc.along.extend(ev.facings.iter().map(|f| f.map_or(0.0, |f| dot(f, prev))));
            }
            let turned = |bits: usize| turns_against(&sc.along, bits);
            exhaustive_costs(k, &sc.unary, &ev.pair, &mut sc.costs);
            if self.regret_mm > 0.0 {
                sc.costs.iter_mut().enumerate().filter(|&(bits, _)| turned(bits)).for_each(|(_, cost)| *cost -= self.regret_mm);
            }
            let decided = argmin(&sc.costs);
            if weigh {
                // This frame's own evidence: the same costs without the history's terms; by how much
                // it prefers the best assignment of the other facing to the one decided.
                sc.frame_unary.clear();
                sc.frame_unary.extend(views().map(|((&was, &facing), &away)| unary_costs(c, was, None, facing, away)));
                exhaustive_costs(k, &sc.frame_unary, &ev.pair, &mut sc.costs);
                let preference = preference_against(&sc.costs, decided, turned);
                (self.regret_mm, self.facing_confirmed) = next_regret(c, self.regret_mm, preference, turned(decided));
            } else {
                self.regret_mm = 0.0;
            }
            sc.decision.clear();
            sc.decision.extend((0..k).map(|v| decided & (1 << v) != 0));
            if self.facing.is_none() {
                // Whether this frame's own evidence tells the facing, to start the history from:
                // without a history the costs are that evidence plus the hysteresis, one
                // `hysteresis_mm` per view whose decision an assignment changes.
                let was = self.swapped.iter().enumerate().fold(0usize, |bits, (v, &s)| bits | (usize::from(s) << v));
                for (bits, cost) in sc.costs.iter_mut().enumerate() {
                    *cost -= c.hysteresis_mm * (bits ^ was).count_ones() as f32;
                }
                anchors = decides_facing(c, &ev.facings, &sc.decision, &sc.costs, decided, &mut sc.along);
            }
        } else {
            sc.decision.clear();
            sc.decision.extend(greedy(&self.swapped, &sc.unary, &ev.pair));
        }
        for v in 0..k {
            if sc.decision[v] {
                // The coronal plane: through the view's root, its facing the normal (None where the
                // torso is not seen: the labels alone are swapped).
                let coronal = if c.whole_body { ev.facings[v].map(|normal| (ev.roots[v], normal)) } else { None };
                swap_view(sides, j * v..j * (v + 1), lane, coronal, world, levels, &mut sc.points, &mut sc.levels);
            }
        }
        if let Some(f) = fused_facing(&ev.facings, &sc.decision).filter(|_| anchors) {
            self.facing = Some(f);
        }
        self.swapped.copy_from_slice(&sc.decision);
    }
}

/// A frame's or a tile's evidence ([`Evidence`]) for its first `lanes` lanes: the seen masks
/// ([`seen_into`], into `seen`), the facings and roots ([`evidence_into`]), each view un-mirrored
/// ([`unmirrored_into`], into `unmirrored`) and the view pairs ([`pairwise_lanes`]). `world`
/// `[K*J*3]` rows, `levels` `[K*J]` rows.
#[inline(always)]
fn evidence<const N: usize>(
    layout: Layout<'_>,
    world: &[[f32; N]],
    levels: &[[u8; N]],
    seen: &mut [[f32; N]],
    unmirrored: &mut [[f32; N]],
    lanes: usize,
    out: &mut [Evidence],
) {
    seen_into(world, levels, seen);
    evidence_into(layout, world, seen, lanes, out);
    let unmirrored = layout.whole_body.then(|| unmirrored_into(layout, world, lanes, out, unmirrored));
    pairwise_lanes(layout, world, unmirrored, seen, lanes, out);
}

/// Each view as the whole-body fix ([`Layout::whole_body`]) would un-mirror it, per lane: joint i
/// takes its twin's point, reflected through the view's coronal plane (through its root, normal its
/// facing) where the facing is known (and in the first `lanes` lanes). `world` `[K*J*3]` rows →
/// `out` `[K*J*3]` rows, returned. The same arithmetic as [`swap_view`]'s. (Labels alone need no
/// copy: the view pairs read the twin's point in place.)
#[inline(always)]
fn unmirrored_into<'u, const N: usize>(layout: Layout<'_>, world: &[[f32; N]], lanes: usize, evidence: &[Evidence], out: &'u mut [[f32; N]]) -> &'u [[f32; N]] {
    let Layout { sides, views: k, joints: j, .. } = layout;
    let (p, _) = world.as_chunks::<3>();
    let (u, _) = out.as_chunks_mut::<3>();
    for v in 0..k {
        for (i, &t) in sides.twin.iter().enumerate() {
            u[v * j + i] = p[v * j + t];
        }
        for (l, ev) in evidence.iter().enumerate().take(lanes.min(N)) {
            let Some(normal) = ev.facings[v] else { continue };
            for row in &mut u[v * j..(v + 1) * j] {
                let q = reflected([row[0][l], row[1][l], row[2][l]], ev.roots[v], normal);
                for a in 0..3 {
                    row[a][l] = q[a];
                }
            }
        }
    }
    out
}

/// `q` reflected through the plane through `origin` with unit `normal`.
#[inline(always)]
fn reflected(q: [f32; 3], origin: [f32; 3], normal: [f32; 3]) -> [f32; 3] {
    let d = 2.0 * dot(sub(q, origin), normal);
    [0, 1, 2].map(|a| q[a] - d * normal[a])
}

/// [`evidence`] on a tile of [`LANES`] frames, in AVX2 on that SIMD path or wider (the same arithmetic,
/// bit for bit: the lanes only add, multiply and take square roots, which are exact in every
/// instruction set; with SSE2 alone the compiler's 4-wide code measured several times slower,
/// shuffling half-filled registers).
fn evidence_of_tile(
    layout: Layout<'_>,
    world: &[[f32; LANES]],
    levels: &[[u8; LANES]],
    seen: &mut [[f32; LANES]],
    unmirrored: &mut [[f32; LANES]],
    lanes: usize,
    out: &mut [Evidence],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::path() >= crate::simd::SimdPath::Avx2 {
            // SAFETY: the process's path is one the CPU runs: AVX2 or wider.
            unsafe { evidence_of_tile_avx2(layout, world, levels, seen, unmirrored, lanes, out) };
            return;
        }
    }
    evidence(layout, world, levels, seen, unmirrored, lanes, out);
}

/// [`evidence`] built for AVX2, the view pairs in intrinsics ([`pairwise_avx2`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn evidence_of_tile_avx2(
    layout: Layout<'_>,
    world: &[[f32; LANES]],
    levels: &[[u8; LANES]],
    seen: &mut [[f32; LANES]],
    unmirrored: &mut [[f32; LANES]],
    lanes: usize,
    out: &mut [Evidence],
) {
    seen_into(world, levels, seen);
    evidence_into(layout, world, seen, lanes, out);
    let unmirrored = layout.whole_body.then(|| unmirrored_into(layout, world, lanes, out, unmirrored));
    // SAFETY: this function runs only where the CPU has AVX2.
    unsafe { pairwise_avx2(layout, world, unmirrored, seen, lanes, out) };
}

/// [`pairwise_lanes`] on a tile of [`LANES`] = 8 frames in AVX2 intrinsics, one vector per row: the
/// same sums in the same order, bit for bit (a joint not shared adds +0 through a mask, as the
/// portable code's select does).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pairwise_avx2(layout: Layout<'_>, points: &[[f32; LANES]], unmirrored: Option<&[[f32; LANES]]>, seen: &[[f32; LANES]], lanes: usize, out: &mut [Evidence]) {
    let Layout { sides, views: k, joints: j, min_shared, .. } = layout;
    use std::arch::x86_64::{
        _mm256_add_ps, _mm256_and_ps, _mm256_cmp_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_set1_ps, _mm256_setzero_ps, _mm256_sqrt_ps,
        _mm256_storeu_ps, _mm256_sub_ps, __m256, _CMP_NEQ_OQ,
    };
    const _: () = assert!(LANES == 8, "one AVX2 vector per row");
    // SAFETY (every load and store below): a row is [f32; 8], exactly one unaligned 256-bit access.
    let load = |row: &[f32; LANES]| unsafe { _mm256_loadu_ps(row.as_ptr()) };
    let distance = |x: &[[f32; LANES]; 3], y: &[[f32; LANES]; 3]| -> __m256 {
        let d: [__m256; 3] = std::array::from_fn(|axis| _mm256_sub_ps(load(&x[axis]), load(&y[axis])));
        _mm256_sqrt_ps(_mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(d[0], d[0]), _mm256_mul_ps(d[1], d[1])), _mm256_mul_ps(d[2], d[2])))
    };
    let (p, _) = points.as_chunks::<3>();
    let u = unmirrored.map(|rows| rows.as_chunks::<3>().0);
    let (zero, one) = (_mm256_setzero_ps(), _mm256_set1_ps(1.0));
    for a in 0..k {
        for b in a + 1..k {
            let (mut same, mut cross, mut shared) = (zero, zero, zero);
            for &(i, t) in &sides.paired_twins {
                let (ai, bi, bt) = (a * j + i, b * j + i, b * j + t);
                let used = _mm256_cmp_ps::<_CMP_NEQ_OQ>(_mm256_mul_ps(_mm256_mul_ps(load(&seen[ai]), load(&seen[bi])), load(&seen[bt])), zero);
                same = _mm256_add_ps(same, _mm256_and_ps(used, distance(&p[ai], &p[bi])));
                let twin = u.map_or(&p[bt], |u| &u[bi]);
                cross = _mm256_add_ps(cross, _mm256_and_ps(used, distance(&p[ai], twin)));
                shared = _mm256_add_ps(shared, _mm256_and_ps(used, one));
            }
            let mut sums = [[0.0f32; LANES]; 3];
            for (row, v) in sums.iter_mut().zip([same, cross, shared]) {
                // SAFETY: see above.
                unsafe { _mm256_storeu_ps(row.as_mut_ptr(), v) };
            }
            let [same, cross, shared] = sums;
            for (l, ev) in out.iter_mut().enumerate().take(lanes) {
                if shared[l] >= min_shared as f32 {
                    ev.pair[a * k + b] = Some([same[l] / shared[l], cross[l] / shared[l]]);
                }
            }
        }
    }
}

/// Per joint and lane, 1 where the joint is above NONE and finite, else 0: `world` `[K*J*3]` rows,
/// `levels` `[K*J]` rows → `seen` `[K*J]` rows.
#[inline(always)]
fn seen_into<const N: usize>(world: &[[f32; N]], levels: &[[u8; N]], seen: &mut [[f32; N]]) {
    let (points, _) = world.as_chunks::<3>();
    for ((s, level), [x, y, z]) in seen.iter_mut().zip(levels).zip(points) {
        for l in 0..N {
            // `fusion::is_finite3`'s test (0 · inf and NaN are NaN), in a form whose lanes vectorise.
            let finite = x[l] * 0.0 + y[l] * 0.0 + z[l] * 0.0 == 0.0;
            s[l] = if (level[l] > 0) & finite { 1.0 } else { 0.0 };
        }
    }
}

/// The evidence of the first `lanes` lanes of a tile but the view pairs' ([`pairwise_lanes`]):
/// `world` `[K*J*3]` rows, `seen` `[K*J]` rows ([`seen_into`]) → `out[lane]`.
#[inline(always)]
fn evidence_into<const N: usize>(layout: Layout<'_>, world: &[[f32; N]], seen: &[[f32; N]], lanes: usize, out: &mut [Evidence]) {
    let Layout { sides, root, views: k, joints: j, .. } = layout;
    for (lane, ev) in out.iter_mut().enumerate().take(lanes) {
        ev.facings.clear();
        ev.roots.clear();
        ev.roots.extend((0..k).map(|v| point(world, v * j + root, lane)));
        ev.pair.clear();
        ev.pair.resize(k * k, None);
    }
    for v in 0..k {
        let facings = facing_lanes(sides, root, &world[v * j * 3..(v + 1) * j * 3], &seen[v * j..(v + 1) * j]);
        for (ev, f) in out.iter_mut().zip(facings).take(lanes) {
            ev.facings.push(f);
        }
    }
}

/// Whether a view's labelled `facing` points away from its camera (at `camera_mm`, the person's
/// root at `root`): cos below [`MirrorConfig::facing_away_cos`].
fn faces_away(c: &MirrorConfig, facing: Option<[f32; 3]>, root: [f32; 3], camera_mm: [f32; 3]) -> bool {
    match (facing, unit(sub(camera_mm, root))) {
        (Some(f), Some(to_camera)) => dot(f, to_camera) < c.facing_away_cos,
        _ => false,
    }
}

/// Cost of leaving (`[0]`) or swapping (`[1]`) one view; see the module docs. `previous`: the
/// previous frame's fused facing and the cost (mm) of pointing exactly against it.
fn unary_costs(c: &MirrorConfig, was_swapped: bool, previous: Option<([f32; 3], f32)>, facing: Option<[f32; 3]>, away: bool) -> [f32; 2] {
    let hysteresis = |swap: bool| if swap != was_swapped { c.hysteresis_mm } else { 0.0 };
    let mut cost = [hysteresis(false), c.swap_cost_mm + hysteresis(true)];
    let Some(f) = facing else { return cost };
    if away {
        cost[1] += c.facing_away_penalty_mm;
    }
    if let Some((prev, flip_mm)) = previous {
        let cos = dot(f, prev);
        cost[0] += flip_mm * (1.0 - cos) / 2.0;
        cost[1] += flip_mm * (1.0 + cos) / 2.0;
    }
    cost
}

/// Relabel one view of lane `lane` left ↔ right: the joints `view` (that view's range of the `[K*J]`
/// joints) of `world` `[K*J*3]` rows and `levels` `[K*J]` rows, through two scratch buffers; then,
/// with a `coronal` plane (a point on it and its unit normal, world mm), reflect every joint through it.
#[allow(clippy::too_many_arguments)]
fn swap_view<const N: usize>(
    sides: &Sides,
    view: std::ops::Range<usize>,
    lane: usize,
    coronal: Option<([f32; 3], [f32; 3])>,
    world: &mut [[f32; N]],
    levels: &mut [[u8; N]],
    points: &mut Vec<[f32; 3]>,
    scratch_levels: &mut Vec<u8>,
) {
    let (all, _) = world.as_chunks_mut::<3>();
    let (p, c) = (&mut all[view.clone()], &mut levels[view]);
    points.clear();
    points.extend(p.iter().map(|[x, y, z]| [x[lane], y[lane], z[lane]]));
    scratch_levels.clear();
    scratch_levels.extend(c.iter().map(|row| row[lane]));
    for (joint, &t) in sides.twin.iter().enumerate() {
        let q = match coronal {
            Some((origin, normal)) => reflected(points[t], origin, normal),
            None => points[t],
        };
        for axis in 0..3 {
            p[joint][axis][lane] = q[axis];
        }
        c[joint][lane] = scratch_levels[t];
    }
}

/// The fused facing for the next frame: the mean of the views' facings after the decision.
fn fused_facing(facings: &[Option<[f32; 3]>], decision: &[bool]) -> Option<[f32; 3]> {
    let mut sum = [0.0f32; 3];
    for (f, &swap) in facings.iter().zip(decision) {
        if let Some(f) = f {
            let s = if swap { -1.0 } else { 1.0 };
            (0..3).for_each(|i| sum[i] += s * f[i]);
        }
    }
    unit(sum)
}

/// The facing direction of one view from its labels (unit, world), if hips, shoulders and the
/// spine are seen. `positions` `[J*3]`, `confidence` `[J]`.
#[cfg(test)]
fn facing(sides: &Sides, root: usize, positions: &[f32], confidence: &[u8]) -> Option<[f32; 3]> {
    use crate::lanes::rows;
    let mut seen = vec![0.0; confidence.len()];
    seen_into(rows(positions), confidence.as_chunks::<1>().0, rows_mut(&mut seen));
    facing_lanes(sides, root, rows(positions), rows(&seen))[0]
}

/// Per lane, the facing of one view from its labels: `up × (right − left)` of hips and shoulders,
/// `up` from the root to the neck (unit, world), None unless all six joints are seen. `points`
/// `[J*3]` rows, `seen` `[J]` rows.
#[inline(always)]
fn facing_lanes<const N: usize>(sides: &Sides, root: usize, points: &[[f32; N]], seen: &[[f32; N]]) -> [Option<[f32; 3]>; N] {
    let (Some([lh, rh, ls, rs]), Some(neck)) = (sides.torso, sides.neck) else { return [None; N] };
    let (p, _) = points.as_chunks::<3>();
    let (l_hip, r_hip, l_shoulder, r_shoulder, top, bottom) = (&p[lh], &p[rh], &p[ls], &p[rs], &p[neck], &p[root]);
    let right_from_left: [[f32; N]; 3] =
        std::array::from_fn(|a| std::array::from_fn(|l| (r_hip[a][l] - l_hip[a][l]) + (r_shoulder[a][l] - l_shoulder[a][l])));
    let up: [[f32; N]; 3] = std::array::from_fn(|a| std::array::from_fn(|l| top[a][l] - bottom[a][l]));
    std::array::from_fn(|l| {
        let all_seen = [lh, rh, ls, rs, neck, root].iter().all(|&i| seen[i][l] != 0.0);
        let at = |v: &[[f32; N]; 3]| [v[0][l], v[1][l], v[2][l]];
        if all_seen { unit(cross(at(&up), at(&right_from_left))) } else { None }
    })
}

/// Per view pair `(a, b)`, a < b, and lane: the mean distance of their left/right joints as
/// labelled (`[0]`) and with `b` un-mirrored (`[1]`: its twins' points, or `unmirrored`,
/// [`unmirrored_into`]), over the joints seen in `a` and, with their twins, in `b`; None where they
/// share fewer than `min_shared`. `points` and `unmirrored` `[K*J*3]` rows, `seen` `[K*J]` rows;
/// written into `out[lane].pair` `[K*K]`. Branch-free over the lanes (a joint
/// not shared adds an exact 0), so a tile's frames are summed in vector instructions, each lane in
/// the same order as one frame alone.
#[inline(always)]
fn pairwise_lanes<const N: usize>(layout: Layout<'_>, points: &[[f32; N]], unmirrored: Option<&[[f32; N]]>, seen: &[[f32; N]], lanes: usize, out: &mut [Evidence]) {
    let Layout { sides, views: k, joints: j, min_shared, .. } = layout;
    let (p, _) = points.as_chunks::<3>();
    let u = unmirrored.map(|rows| rows.as_chunks::<3>().0);
    for a in 0..k {
        for b in a + 1..k {
            let (mut same, mut cross, mut shared) = ([0.0f32; N], [0.0f32; N], [0.0f32; N]);
            for &(i, t) in &sides.paired_twins {
                // Whole rows, indexed once: the lane loop below then has no bounds checks and vectorises.
                let (pa, pb, pt) = (&p[a * j + i], &p[b * j + i], u.map_or(&p[b * j + t], |u| &u[b * j + i]));
                let (sa, sb, st) = (&seen[a * j + i], &seen[b * j + i], &seen[b * j + t]);
                let (to_same, to_twin) = (lane_distances(pa, pb), lane_distances(pa, pt));
                // Plain loops over the lanes: the form the compiler vectorises best (closures and
                // per-lane branches left it half scalar).
                for l in 0..N {
                    let used = sa[l] * sb[l] * st[l] != 0.0;
                    same[l] += if used { to_same[l] } else { 0.0 };
                    cross[l] += if used { to_twin[l] } else { 0.0 };
                    shared[l] += if used { 1.0 } else { 0.0 };
                }
            }
            for (l, ev) in out.iter_mut().enumerate().take(lanes) {
                if shared[l] >= min_shared as f32 {
                    ev.pair[a * k + b] = Some([same[l] / shared[l], cross[l] / shared[l]]);
                }
            }
        }
    }
}

/// Per lane, the distance between two points given as xyz rows.
#[inline(always)]
fn lane_distances<const N: usize>(x: &[[f32; N]; 3], y: &[[f32; N]; 3]) -> [f32; N] {
    let mut out = [0.0f32; N];
    for (l, o) in out.iter_mut().enumerate() {
        let (dx, dy, dz) = (x[0][l] - y[0][l], x[1][l] - y[1][l], x[2][l] - y[2][l]);
        *o = (dx * dx + dy * dy + dz * dz).sqrt();
    }
    out
}

fn total_cost(decision: &[bool], unary: &[[f32; 2]], pair: &[Option<[f32; 2]>]) -> f32 {
    let k = decision.len();
    let mut cost: f32 = decision.iter().zip(unary).map(|(&s, u)| u[usize::from(s)]).sum();
    for a in 0..k {
        for b in a + 1..k {
            if let Some(d) = pair[a * k + b] {
                cost += d[usize::from(decision[a] != decision[b])];
            }
        }
    }
    cost
}

/// [`total_cost`] of all 2^K assignments into `costs` `[2^K]` (bit v of the index: view v swapped),
/// the same terms summed in the same order, all assignments at once so the sums are independent and
/// vectorise instead of forming one long chain.
fn exhaustive_costs(k: usize, unary: &[[f32; 2]], pair: &[Option<[f32; 2]>], costs: &mut Vec<f32>) {
    costs.clear();
    costs.resize(1 << k, 0.0);
    for (v, u) in unary.iter().enumerate() {
        for (bits, c) in costs.iter_mut().enumerate() {
            *c += u[(bits >> v) & 1];
        }
    }
    for a in 0..k {
        for b in a + 1..k {
            if let Some(d) = pair[a * k + b] {
                for (bits, c) in costs.iter_mut().enumerate() {
                    *c += d[((bits >> a) ^ (bits >> b)) & 1];
                }
            }
        }
    }
}

/// The index of the first cheapest entry.
fn argmin(costs: &[f32]) -> usize {
    let (mut best_cost, mut best) = (f32::INFINITY, 0usize);
    for (i, &c) in costs.iter().enumerate() {
        if c < best_cost {
            (best_cost, best) = (c, i);
        }
    }
    best
}

/// By how much a frame's own evidence (`frame_costs` `[2^K]`: every assignment's cost without the
/// previous frames' terms) prefers the cheapest assignment of the other facing to `decided` (mm;
/// negative where it backs `decided`; 0 where no assignment turns the other way).
fn preference_against(frame_costs: &[f32], decided: usize, turned: impl Fn(usize) -> bool) -> f32 {
    let decided_turned = turned(decided);
    let mut against = f32::INFINITY;
    for (bits, &cost) in frame_costs.iter().enumerate() {
        if turned(bits) != decided_turned {
            against = against.min(cost);
        }
    }
    if against.is_finite() { frame_costs[decided] - against } else { 0.0 }
}

/// How many swaps' cost ([`MirrorConfig::swap_cost_mm`]) a frame must prefer a facing by to start
/// the facing history ([`decides_facing`]): less is a tie.
const ANCHOR_SWAPS: f32 = 0.5;

/// Whether a frame without a facing history may start one: whether its best assignment of the
/// other facing (`costs` `[2^K]`, every assignment's cost from the frame's own evidence, no
/// hysteresis) costs more than [`ANCHOR_SWAPS`] swaps more than `decided` (`decision` per view),
/// the facings taken from the views' labelled `facings` and the decision's fused facing; true where
/// no assignment faces the other way. A front view and a back view the tracker mirrored, nothing
/// else in the frame, tie: either may be the mirrored one, and the fixer swaps the first. A history
/// started from that coin toss kept a motion-capture clip mirrored for 4.5 s. (Also not starting
/// one from a frame one swap from the other reading — both back views of three mirrored — measured
/// worse: mid-walk starts whose first frame was right by that margin then locked mirrored.)
fn decides_facing(c: &MirrorConfig, facings: &[Option<[f32; 3]>], decision: &[bool], costs: &[f32], decided: usize, along: &mut Vec<f32>) -> bool {
    let Some(fused) = fused_facing(facings, decision) else { return true };
    along.clear();
    along.extend(facings.iter().map(|f| f.map_or(0.0, |f| dot(f, fused))));
    let turned = |bits: usize| turns_against(along, bits);
    preference_against(costs, decided, turned) < -ANCHOR_SWAPS * c.swap_cost_mm
}

/// The regret (mm) and whether the facing history is now backed, after a frame whose own evidence
/// prefers the other facing by `preference` mm and whose decision `turned` the facing or not. Only
/// evidence beyond one view's labelled facing counts: a tracker that keeps a view mirrored while the
/// person turns towards it labels that view facing away for a while.
fn next_regret(c: &MirrorConfig, regret_mm: f32, preference: f32, turned: bool) -> (f32, bool) {
    let backed = preference < -c.facing_away_penalty_mm;
    let regret = if turned || backed { 0.0 } else { (c.regret_decay * regret_mm + preference - c.facing_away_penalty_mm).max(0.0) };
    (regret, backed)
}

/// Whether the assignment `bits` (bit v: view v swapped) turns the fused facing against the
/// previous one: `along` `[K]` as in the fixer's scratch.
fn turns_against(along: &[f32], bits: usize) -> bool {
    along.iter().enumerate().map(|(v, &a)| if bits & (1 << v) != 0 { -a } else { a }).sum::<f32>() < 0.0
}

#[cfg(test)]
fn exhaustive(k: usize, unary: &[[f32; 2]], pair: &[Option<[f32; 2]>]) -> Vec<bool> {
    let mut costs = Vec::new();
    exhaustive_costs(k, unary, pair, &mut costs);
    let best = argmin(&costs);
    (0..k).map(|v| best & (1 << v) != 0).collect()
}

fn greedy(previous: &[bool], unary: &[[f32; 2]], pair: &[Option<[f32; 2]>]) -> Vec<bool> {
    let mut decision = previous.to_vec();
    let mut cost = total_cost(&decision, unary, pair);
    loop {
        let mut improved = false;
        for v in 0..decision.len() {
            decision[v] = !decision[v];
            let c = total_cost(&decision, unary, pair);
            if c < cost {
                cost = c;
                improved = true;
            } else {
                decision[v] = !decision[v];
            }
        }
        if !improved {
            return decision;
        }
    }
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn norm(a: [f32; 3]) -> f32 {
    dot(a, a).sqrt()
}
fn unit(a: [f32; 3]) -> Option<[f32; 3]> {
    let n = norm(a);
    (n > 1e-6 && n.is_finite()).then(|| [a[0] / n, a[1] / n, a[2] / n])
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    /// A person at the origin of the world (y down) facing -z: camera frame conventions.
    fn person(t: &Topology) -> Vec<f32> {
        let mut p = vec![0.0f32; t.num_joints() * 3];
        for (i, name) in t.names().iter().enumerate() {
            let side = if name.contains("LEFT") { 1.0 } else if name.contains("RIGHT") { -1.0 } else { 0.0 };
            // Facing -z: the person's left is +x, as a camera in front of them sees it.
            let (spread, height) = match name.as_str() {
                n if n.starts_with("HIP") => (100.0, 0.0),
                n if n.starts_with("KNEE") => (110.0, 450.0),
                n if n.starts_with("ANKLE") | n.starts_with("FOOT") => (120.0, 850.0),
                n if n.starts_with("SHOULDER") | n.starts_with("CLAVICLE") => (180.0, -450.0),
                n if n.starts_with("ELBOW") => (260.0, -200.0),
                n if n.starts_with("WRIST") | n.starts_with("HAND") | n.starts_with("THUMB") => (300.0, 20.0),
                n if n.starts_with("NECK") => (0.0, -520.0),
                n if n.starts_with("HEAD") | n.starts_with("NOSE") | n.starts_with("EYE") | n.starts_with("EAR") => (40.0, -650.0),
                n if n.starts_with("SPINE") => (0.0, -250.0),
                _ => (0.0, 0.0),
            };
            p[3 * i] = side * spread;
            p[3 * i + 1] = height;
            p[3 * i + 2] = if name.starts_with("FOOT") { -100.0 } else { 0.0 };
        }
        p
    }

    /// `p` with its left/right labels swapped, nothing moved (a tracker mirroring labels only).
    fn mirrored(t: &Topology, p: &[f32]) -> Vec<f32> {
        let sides = Sides::of(t).unwrap();
        let mut out = p.to_vec();
        for (i, &tw) in sides.twin.iter().enumerate() {
            out[3 * i..3 * i + 3].copy_from_slice(&p[3 * tw..3 * tw + 3]);
        }
        out
    }

    /// What a tracker that takes the back of `p` (a [`person`], facing -z, coronal plane z = 0)
    /// for the front reports when it turns the whole body: labels swapped and the body reflected
    /// through that plane.
    fn whole_body_mirrored(t: &Topology, p: &[f32]) -> Vec<f32> {
        let mut out = mirrored(t, p);
        for z in out.iter_mut().skip(2).step_by(3) {
            *z = -*z;
        }
        out
    }

    fn rig(views: &[Vec<f32>]) -> (Vec<f32>, Vec<u8>) {
        let world: Vec<f32> = views.iter().flatten().copied().collect();
        let conf = vec![2u8; world.len() / 3];
        (world, conf)
    }

    #[test]
    fn facing_of_a_person_facing_minus_z() {
        let t = Topology::k4abt_32();
        let s = Sides::of(&t).unwrap();
        let p = person(&t);
        let f = facing(&s, t.root(), &p, &[2; 32]).unwrap();
        assert!(f[2] < -0.99, "{f:?}");
        let m = facing(&s, t.root(), &mirrored(&t, &p), &[2; 32]).unwrap();
        assert!(m[2] > 0.99, "mirroring flips the facing: {m:?}");
    }

    #[test]
    fn the_odd_view_out_is_swapped_back() {
        let t = Topology::k4abt_32();
        let p = person(&t);
        let (mut world, mut conf) = rig(&[p.clone(), p.clone(), whole_body_mirrored(&t, &p)]);
        let cams = [[0.0, -500.0, -2500.0], [2000.0, -500.0, -1500.0], [0.0, -500.0, 2500.0]];
        let mut fixer = MirrorFixer::new(&t, 3, MirrorConfig { whole_body: true, ..MirrorConfig::default() });
        fixer.fix(&mut world, &mut conf, &cams);
        assert_eq!(fixer.swapped(), &[false, false, true]);
        assert!(world[64 * 3..].iter().zip(&p).all(|(a, b)| (a - b).abs() < 1e-4), "feet turned back too");
        // A tracker that swaps the labels only: the default fix, labels alone, restores it.
        let (mut world, mut conf) = rig(&[p.clone(), p.clone(), mirrored(&t, &p)]);
        let mut fixer = MirrorFixer::new(&t, 3, MirrorConfig::default());
        fixer.fix(&mut world, &mut conf, &cams);
        assert_eq!(fixer.swapped(), &[false, false, true]);
        assert!(world[64 * 3..].iter().zip(&p).all(|(a, b)| (a - b).abs() < 1e-6));
    }

    #[test]
    fn consistent_views_are_left_alone_and_confidence_moves_with_the_labels() {
        let t = Topology::k4abt_32();
        let p = person(&t);
        let (mut world, mut conf) = rig(&[p.clone(), p.clone()]);
        let cams = [[0.0, -500.0, -2500.0], [0.0, -500.0, 2500.0]];
        let mut fixer = MirrorFixer::new(&t, 2, MirrorConfig::default());
        let before = world.clone();
        fixer.fix(&mut world, &mut conf, &cams);
        assert_eq!(fixer.swapped(), &[false, false]);
        assert_eq!(world, before);
        // Now view 1 comes mirrored with its left hand LOW: after the fix the LOW is on the right hand.
        let hl = t.index_of("HAND_LEFT").unwrap();
        let hr = t.index_of("HAND_RIGHT").unwrap();
        let (mut world, mut conf) = rig(&[p.clone(), mirrored(&t, &p)]);
        conf[32 + hl] = 1;
        fixer.fix(&mut world, &mut conf, &cams);
        assert_eq!(fixer.swapped(), &[false, true]);
        assert_eq!((conf[32 + hl], conf[32 + hr]), (2, 1));
    }

    #[test]
    fn previous_frames_catch_a_rig_that_only_sees_the_back() {
        let t = Topology::k4abt_32();
        let p = person(&t); // faces -z, away from the camera behind them: labelled right
        let cams = [[0.0, -500.0, 2500.0]];
        let mut fixer = MirrorFixer::new(&t, 1, MirrorConfig::default());
        let (mut world, mut conf) = rig(std::slice::from_ref(&p));
        fixer.fix(&mut world, &mut conf, &cams);
        assert_eq!(fixer.swapped(), &[false]);
        // The tracker suddenly reports the person facing it (left for right): a swap, not a 180° jump.
        let (mut world, mut conf) = rig(&[mirrored(&t, &p)]);
        fixer.fix(&mut world, &mut conf, &cams);
        assert_eq!(fixer.swapped(), &[true]);
        fixer.reset();
        let (mut world, mut conf) = rig(&[mirrored(&t, &p)]);
        fixer.fix(&mut world, &mut conf, &cams);
        assert_eq!(fixer.swapped(), &[false], "without history there is nothing to compare with");
    }

    /// Camera 0 in front of [`person`] (who faces -z), cameras 1 and 2 120° round, behind them.
    const FRONT_AND_TWO_BEHIND: [[f32; 3]; 3] = [[0.0, -500.0, -2500.0], [2165.0, -500.0, 1250.0], [-2165.0, -500.0, 1250.0]];

    /// A fresh fixer on [`FRONT_AND_TWO_BEHIND`] over `frames` frames, each frame's three views
    /// chosen by `views(frame, person, mirrored person)`, all MEDIUM until `levels(frame, [K*J])`
    /// changes them: the swap decision of every frame.
    fn decisions_front_and_two_behind(
        frames: usize,
        views: impl Fn(usize, &[f32], &[f32]) -> [Vec<f32>; 3],
        levels: impl Fn(usize, &mut [u8]),
    ) -> Vec<Vec<bool>> {
        let t = Topology::k4abt_32();
        let p = person(&t);
        let m = mirrored(&t, &p);
        let mut fixer = MirrorFixer::new(&t, 3, MirrorConfig::default());
        (0..frames)
            .map(|f| {
                let (mut world, mut conf) = rig(&views(f, &p, &m));
                levels(f, &mut conf);
                fixer.fix(&mut world, &mut conf, &FRONT_AND_TWO_BEHIND);
                fixer.swapped().to_vec()
            })
            .collect()
    }

    #[test]
    fn a_first_frame_that_cannot_tell_front_from_back_starts_no_history() {
        // Frame 0: camera 0 sees the person's front as it is; camera 2, behind them, sees the back
        // mirrored, its hips not seen (no facing of its own); camera 1 has no body yet. Either view
        // may be the mirrored one, so the fixer swaps one (the first) but must not take the facing
        // that implies as history: from frame 1, camera 1 sees the person as camera 0 does, and the
        // back view is the one swapped back from then on.
        let t = Topology::k4abt_32();
        let hips = [t.index_of("HIP_LEFT").unwrap(), t.index_of("HIP_RIGHT").unwrap()];
        let decisions = decisions_front_and_two_behind(
            6,
            |_, p, m| [p.to_vec(), p.to_vec(), m.to_vec()],
            |f, conf| {
                hips.iter().for_each(|&h| conf[64 + h] = 0);
                if f == 0 {
                    conf[32..64].iter_mut().for_each(|c| *c = 0);
                }
            },
        );
        for (f, d) in decisions.iter().enumerate().skip(1) {
            assert_eq!(d, &[false, false, true], "frame {f}");
        }
    }

    #[test]
    fn a_start_with_both_side_views_mirrored_is_undone_once_they_say_otherwise() {
        // The person faces camera 0 (-z), cameras 1 and 2 stand behind them. For the first frames
        // the trackers of 1 and 2 mirror the back they see, which one frame alone explains best as
        // a person facing away from camera 0, with camera 0 mirrored. Then 2, and later 1,
        // report the back as it is (labelled facing away): that history has to give way, and stay
        // given. (Each frame alone then costs the wrong reading a penalty or two, and the turn back
        // the flip of all three views at once: without the regret it stayed wrong for good.)
        let decisions = decisions_front_and_two_behind(
            40,
            |f, p, m| match f {
                0..4 => [p.to_vec(), m.to_vec(), m.to_vec()],
                4..9 => [p.to_vec(), m.to_vec(), p.to_vec()],
                _ => [p.to_vec(), p.to_vec(), p.to_vec()],
            },
            |_, _| {},
        );
        assert_eq!(decisions[0], [true, false, false], "one frame alone: the likelier reading");
        let first_right = decisions.iter().skip(9).position(|d| d == &[false, false, false]).expect("never undone") + 9;
        assert!(first_right <= 14, "undone only at frame {first_right}");
        assert!(decisions[first_right..].iter().all(|d| d == &[false, false, false]));
    }

    #[test]
    fn a_backed_facing_history_outlasts_a_few_contradicting_frames() {
        // Once a frame's own evidence has backed the facing, frames whose trackers all mirror and
        // two of them label the person facing away (a swap kept while the person turns) do not
        // turn the fused facing round.
        let decisions = decisions_front_and_two_behind(30, |f, p, m| [0, 1, 2].map(|_| if f < 20 { p.to_vec() } else { m.to_vec() }), |_, _| {});
        for (f, d) in decisions.iter().enumerate().skip(20) {
            assert_eq!(d, &[true, true, true], "frame {f}");
        }
    }

    #[test]
    fn a_view_labelled_facing_away_from_its_camera_is_trusted() {
        let t = Topology::k4abt_32();
        let p = person(&t); // faces -z
        // Camera 0 behind the person (+z side) sees the back, labels right; camera 1 is mirrored.
        let cams = [[0.0, -500.0, 2500.0], [0.0, -500.0, 2600.0]];
        let (mut world, mut conf) = rig(&[p.clone(), mirrored(&t, &p)]);
        let mut fixer = MirrorFixer::new(&t, 2, MirrorConfig::default());
        fixer.fix(&mut world, &mut conf, &cams);
        assert_eq!(fixer.swapped(), &[false, true]);
    }

    #[test]
    fn a_tile_is_fixed_bit_for_bit_as_its_frames_one_by_one() {
        use crate::lanes::{put, LANES};
        let t = Topology::k4abt_32();
        let p = person(&t);
        let m = mirrored(&t, &p);
        let cams = [[0.0, -500.0, -2500.0], [2000.0, -500.0, -1500.0], [0.0, -500.0, 2500.0]];
        // Eleven frames (a full tile and part of one): views that come mirrored now and then, noise,
        // NONE joints holding NaN, a view without its torso.
        let frames: Vec<(Vec<f32>, Vec<u8>)> = (0..11)
            .map(|f| {
                let mut world = Vec::new();
                for v in 0..3 {
                    let base = if (f + v) % 4 == 3 { &m } else { &p };
                    world.extend(base.iter().enumerate().map(|(i, x)| x + ((i * 31 + f * 7 + v * 13) % 17) as f32 - 8.0));
                }
                let mut conf = vec![2u8; 96];
                conf[(f * 5) % 96] = 0;
                world[3 * ((f * 5) % 96)] = f32::NAN;
                if f == 6 {
                    for i in [1, 4, 5, 11, 12, 18, 22] {
                        conf[32 + i] = 0;
                    }
                }
                (world, conf)
            })
            .collect();
        let mut one = MirrorFixer::new(&t, 3, MirrorConfig::default());
        let mut want = Vec::new();
        for (world, conf) in &frames {
            let (mut w, mut c) = (world.clone(), conf.clone());
            one.fix(&mut w, &mut c, &cams);
            want.push((w, c, one.swapped().to_vec()));
        }
        assert!(want.iter().any(|(_, _, s)| s.contains(&true)), "the frames must exercise a swap");
        let mut tiled = MirrorFixer::new(&t, 3, MirrorConfig::default());
        for first in (0..frames.len()).step_by(LANES) {
            let count = (frames.len() - first).min(LANES);
            let mut tile = vec![[0.0f32; LANES]; 288];
            let mut levels = vec![[0u8; LANES]; 96];
            for lane in 0..count {
                put(&frames[first + lane].0, lane, &mut tile);
                for (row, &c) in levels.iter_mut().zip(&frames[first + lane].1) {
                    row[lane] = c;
                }
            }
            tiled.fix_tile(&mut tile, &mut levels, count, &cams);
            for lane in 0..count {
                let (w, c, _) = &want[first + lane];
                let got: Vec<u32> = crate::lanes::points(&tile, lane).flatten().map(f32::to_bits).collect();
                assert_eq!(got, w.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), "frame {}", first + lane);
                assert_eq!(levels.iter().map(|row| row[lane]).collect::<Vec<_>>(), *c, "frame {}", first + lane);
            }
            assert_eq!(tiled.swapped(), &want[first + count - 1].2[..]);
        }
    }

    /// The pairwise costs as the module docs define them, one joint at a time, with branches.
    /// The view pairs' costs by their definition; `coronal` per view: its plane (root, facing)
    /// where the mirrored alternative is reflected through it too.
    fn pairwise_reference(sides: &Sides, k: usize, j: usize, points: &[[f32; 3]], seen: &[bool], min_shared: usize, coronal: &[Option<([f32; 3], [f32; 3])>]) -> Vec<Option<[f32; 2]>> {
        let mut out = vec![None; k * k];
        for a in 0..k {
            for b in a + 1..k {
                let (mut same, mut cross, mut n) = (0.0f32, 0.0f32, 0usize);
                for &(i, t) in &sides.paired_twins {
                    if seen[a * j + i] && seen[b * j + i] && seen[b * j + t] {
                        same += norm(sub(points[a * j + i], points[b * j + i]));
                        let twin = coronal[b].map_or(points[b * j + t], |(origin, normal)| reflected(points[b * j + t], origin, normal));
                        cross += norm(sub(points[a * j + i], twin));
                        n += 1;
                    }
                }
                if n >= min_shared {
                    out[a * k + b] = Some([same / n as f32, cross / n as f32]);
                }
            }
        }
        out
    }

    proptest::proptest! {
        #[test]
        fn pairwise_costs_are_their_definition_one_frame_and_a_tile(
            coords in proptest::collection::vec(-2000.0f32..2000.0, LANES * 4 * 32 * 3),
            levels in proptest::collection::vec(0u8..=3, LANES * 4 * 32),
            k in 1usize..=4,
            whole_body in proptest::bool::ANY,
        ) {
            use crate::lanes::put;
            let t = Topology::k4abt_32();
            let sides = Sides::of(&t).unwrap();
            let n = k * 32;
            // Frame f: its points (NaN where NONE, as the tracker may send) and levels.
            let frame = |f: usize| -> (Vec<f32>, Vec<u8>) {
                let c = levels[f * 128..f * 128 + n].to_vec();
                let p = (0..n * 3).map(|i| if c[i / 3] == 0 { f32::NAN } else { coords[f * 384 + i] }).collect();
                (p, c)
            };
            let mut tile = vec![[0.0f32; LANES]; n * 3];
            let mut tile_levels = vec![[0u8; LANES]; n];
            for f in 0..LANES {
                let (p, c) = frame(f);
                put(&p, f, &mut tile);
                for (row, &l) in tile_levels.iter_mut().zip(&c) { row[f] = l; }
            }
            let mut seen_tile = vec![[0.0f32; LANES]; n];
            let mut unmirrored_tile = vec![[0.0f32; LANES]; n * 3];
            let mut tile_evidence = vec![Evidence::default(); LANES];
            let layout = Layout { sides: &sides, root: t.root(), views: k, joints: 32, min_shared: 3, whole_body };
            evidence_of_tile(layout, &tile, &tile_levels, &mut seen_tile, &mut unmirrored_tile, LANES, &mut tile_evidence);
            // The portable tile code (what a CPU without AVX2 runs) gives the same.
            let mut portable = vec![Evidence::default(); LANES];
            evidence(layout, &tile, &tile_levels, &mut seen_tile, &mut unmirrored_tile, LANES, &mut portable);
            for (f, in_tile) in tile_evidence.iter().enumerate() {
                let (mut p, mut c) = frame(f);
                let (points, _) = p.as_chunks::<3>();
                let seen: Vec<bool> = c.iter().zip(points).map(|(&l, q)| l > 0 && q.iter().all(|v| v.is_finite())).collect();
                let mut seen_rows = vec![0.0f32; n];
                let mut unmirrored_rows = vec![0.0f32; n * 3];
                let mut one = vec![Evidence::default()];
                let (world, frame_levels) = (rows_mut(&mut p), c.as_chunks_mut::<1>().0);
                evidence(layout, world, frame_levels, rows_mut(&mut seen_rows), rows_mut(&mut unmirrored_rows), 1, &mut one);
                let coronal: Vec<_> = (0..k).map(|v| one[0].facings[v].filter(|_| whole_body).map(|f| (one[0].roots[v], f))).collect();
                let (points, _) = p.as_chunks::<3>();
                let want = pairwise_reference(&sides, k, 32, points, &seen, 3, &coronal);
                let bits = |v: &[Option<[f32; 2]>]| v.iter().map(|o| o.map(|c| c.map(f32::to_bits))).collect::<Vec<_>>();
                proptest::prop_assert_eq!(bits(&one[0].pair), bits(&want), "frame {}", f);
                proptest::prop_assert_eq!(bits(&in_tile.pair), bits(&want), "tile lane {}", f);
                proptest::prop_assert_eq!(bits(&portable[f].pair), bits(&want), "portable tile lane {}", f);
                proptest::prop_assert_eq!(&portable[f].facings, &in_tile.facings);
                proptest::prop_assert_eq!(&one[0].facings, &in_tile.facings);
            }
        }
    }

    proptest::proptest! {
        #[test]
        fn exhaustive_picks_the_cheapest_total_cost(
            k in 1usize..=6,
            unary in proptest::collection::vec((0.0f32..200.0, 0.0f32..200.0), 6),
            pair in proptest::collection::vec(proptest::option::weighted(0.8, (0.0f32..400.0, 0.0f32..400.0)), 36),
        ) {
            let unary: Vec<[f32; 2]> = unary[..k].iter().map(|&(a, b)| [a, b]).collect();
            let pair: Vec<Option<[f32; 2]>> = pair[..k * k].iter().map(|p| p.map(|(a, b)| [a, b])).collect();
            let got = exhaustive(k, &unary, &pair);
            let (mut best, mut best_cost) = (Vec::new(), f32::INFINITY);
            for bits in 0..1usize << k {
                let d: Vec<bool> = (0..k).map(|v| bits & (1 << v) != 0).collect();
                let c = total_cost(&d, &unary, &pair);
                if c < best_cost {
                    (best, best_cost) = (d, c);
                }
            }
            proptest::prop_assert_eq!(got, best);
        }
    }

    #[test]
    fn greedy_and_exhaustive_agree_on_a_clear_case() {
        let unary = vec![[0.0, 20.0]; 4];
        let mut pair = vec![None; 16];
        for a in 0..4 {
            for b in a + 1..4 {
                let odd = (a == 3) != (b == 3);
                pair[a * 4 + b] = Some(if odd { [300.0, 20.0] } else { [20.0, 300.0] });
            }
        }
        let e = exhaustive(4, &unary, &pair);
        assert_eq!(e, vec![false, false, false, true]);
        assert_eq!(greedy(&[false; 4], &unary, &pair), e);
    }

    #[test]
    fn topologies_without_sides_are_untouched() {
        let t = Topology::new("line", vec!["A".into(), "B".into()], vec![-1, 0], vec![0.0, 100.0]).unwrap();
        let mut fixer = MirrorFixer::new(&t, 2, MirrorConfig::default());
        let mut world = vec![0.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 0.0, 0.0, -100.0, 0.0];
        let before = world.clone();
        fixer.fix(&mut world, &mut [2, 2, 2, 2], &[[0.0; 3], [0.0; 3]]);
        assert_eq!(world, before);
    }
}
