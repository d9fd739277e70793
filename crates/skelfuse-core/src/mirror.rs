//! Fix mirrored views (DESIGN §4 step 2): a body tracker that sees a person from behind often
//! labels their left side as the right one. This step finds such views and swaps their labels
//! back before fusing.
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
//! - every swap costs [`MirrorConfig::swap_cost_mm`], so an undecidable view is left as it came.
//!
//! Up to [`MAX_EXHAUSTIVE_VIEWS`] views every assignment is tried; beyond that, greedy single-view
//! flips from the previous decision. Topologies without left/right joint names are left alone.

use crate::fusion::is_finite3;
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
    /// Fewest left/right joints two views must share for their agreement to count.
    pub min_shared_joints: usize,
}

impl Default for MirrorConfig {
    fn default() -> Self {
        Self {
            swap_cost_mm: 20.0,
            facing_away_penalty_mm: 150.0,
            facing_away_cos: -0.3,
            facing_flip_mm: 120.0,
            hysteresis_mm: 10.0,
            min_shared_joints: 3,
        }
    }
}

/// Left/right structure of a topology, found from its joint names.
#[derive(Debug, Clone, PartialEq)]
struct Sides {
    /// For each joint, its left/right twin (itself on the midline).
    twin: Vec<usize>,
    /// Joints that have a twin.
    paired: Vec<usize>,
    /// (left hip, right hip, left shoulder, right shoulder).
    torso: Option<[usize; 4]>,
    /// Joint whose direction from the root is "up" along the spine.
    neck: Option<usize>,
}

impl Sides {
    fn of(topology: &Topology) -> Option<Self> {
        let upper: Vec<String> = topology.names().iter().map(|n| n.to_uppercase()).collect();
        let find = |name: &str| upper.iter().position(|n| n == name);
        let mut twin: Vec<usize> = (0..upper.len()).collect();
        for (i, n) in upper.iter().enumerate() {
            let other = if n.contains("LEFT") {
                n.replace("LEFT", "RIGHT")
            } else if n.contains("RIGHT") {
                n.replace("RIGHT", "LEFT")
            } else {
                continue;
            };
            if let Some(j) = find(&other) {
                twin[i] = j;
            }
        }
        let paired: Vec<usize> = (0..twin.len()).filter(|&i| twin[i] != i).collect();
        if paired.is_empty() {
            return None;
        }
        let side = |part: &str, side: &str| upper.iter().position(|n| n.contains(part) && n.contains(side));
        let torso = match (side("HIP", "LEFT"), side("HIP", "RIGHT"), side("SHOULDER", "LEFT"), side("SHOULDER", "RIGHT")) {
            (Some(a), Some(b), Some(c), Some(d)) => Some([a, b, c, d]),
            _ => None,
        };
        let neck = upper.iter().position(|n| n.contains("NECK"));
        Some(Self { twin, paired, torso, neck })
    }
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
    scratch: Scratch,
}

/// Per-frame buffers, kept between frames so the fix allocates nothing.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// `[K*J]`: the joint is above NONE and finite in that view.
    seen: Vec<bool>,
    facings: Vec<Option<[f32; 3]>>,
    unary: Vec<[f32; 2]>,
    pair: Vec<Option<[f32; 2]>>,
    decision: Vec<bool>,
    points: Vec<[f32; 3]>,
    levels: Vec<u8>,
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
    }

    /// Detect and swap back mirrored views of one frame in place: `world` `[K*J*3]` world mm,
    /// `confidence` `[K*J]`, `camera_centres_mm` `[K]` (each camera's position in the world).
    pub fn fix(&mut self, world: &mut [f32], confidence: &mut [u8], camera_centres_mm: &[[f32; 3]]) {
        let Some(sides) = self.sides.as_ref() else { return };
        let (k, j) = (self.swapped.len(), self.joints);
        let sc = &mut self.scratch;
        let (points, _) = world.as_chunks::<3>();
        sc.seen.clear();
        sc.seen.extend(confidence.iter().zip(points).map(|(&c, &p)| (c > 0) & is_finite3(p)));
        sc.facings.clear();
        sc.facings.extend((0..k).map(|v| facing_seen(sides, self.root, &points[v * j..(v + 1) * j], &sc.seen[v * j..(v + 1) * j])));
        sc.unary.clear();
        for v in 0..k {
            let root = points[v * j + self.root];
            sc.unary.push(unary_costs(&self.config, self.swapped[v], self.facing, sc.facings[v], root, camera_centres_mm[v]));
        }
        pairwise_into(sides, k, j, points, &sc.seen, self.config.min_shared_joints, &mut sc.pair);
        if k <= MAX_EXHAUSTIVE_VIEWS {
            exhaustive_into(k, &sc.unary, &sc.pair, &mut sc.decision);
        } else {
            sc.decision.clear();
            sc.decision.extend(greedy(&self.swapped, &sc.unary, &sc.pair));
        }
        for v in 0..k {
            if sc.decision[v] {
                swap_view(sides, j, v, world, confidence, &mut sc.points, &mut sc.levels);
            }
        }
        if let Some(f) = fused_facing(&sc.facings, &sc.decision) {
            self.facing = Some(f);
        }
        self.swapped.copy_from_slice(&sc.decision);
    }
}

/// Cost of leaving (`[0]`) or swapping (`[1]`) one view; see the module docs.
fn unary_costs(
    c: &MirrorConfig,
    was_swapped: bool,
    previous_facing: Option<[f32; 3]>,
    facing: Option<[f32; 3]>,
    root: [f32; 3],
    camera_mm: [f32; 3],
) -> [f32; 2] {
    let hysteresis = |swap: bool| if swap != was_swapped { c.hysteresis_mm } else { 0.0 };
    let mut cost = [hysteresis(false), c.swap_cost_mm + hysteresis(true)];
    let Some(f) = facing else { return cost };
    if let Some(to_camera) = unit(sub(camera_mm, root)) {
        if dot(f, to_camera) < c.facing_away_cos {
            cost[1] += c.facing_away_penalty_mm;
        }
    }
    if let Some(prev) = previous_facing {
        let cos = dot(f, prev);
        cost[0] += c.facing_flip_mm * (1.0 - cos) / 2.0;
        cost[1] += c.facing_flip_mm * (1.0 + cos) / 2.0;
    }
    cost
}

/// Relabel one view left ↔ right (positions and levels), through two scratch buffers.
fn swap_view(sides: &Sides, j: usize, view: usize, world: &mut [f32], confidence: &mut [u8], points: &mut Vec<[f32; 3]>, levels: &mut Vec<u8>) {
    let (all, _) = world.as_chunks_mut::<3>();
    let (p, c) = (&mut all[view * j..(view + 1) * j], &mut confidence[view * j..(view + 1) * j]);
    points.clear();
    points.extend_from_slice(p);
    levels.clear();
    levels.extend_from_slice(c);
    for (joint, &t) in sides.twin.iter().enumerate() {
        p[joint] = points[t];
        c[joint] = levels[t];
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
    let (points, _) = positions.as_chunks::<3>();
    let seen: Vec<bool> = confidence.iter().zip(points).map(|(&c, &p)| (c > 0) & is_finite3(p)).collect();
    facing_seen(sides, root, points, &seen)
}

/// [`facing`] on one view's points `[J]` and seen mask `[J]`.
fn facing_seen(sides: &Sides, root: usize, points: &[[f32; 3]], seen: &[bool]) -> Option<[f32; 3]> {
    let [lh, rh, ls, rs] = sides.torso?;
    let neck = sides.neck?;
    if ![lh, rh, ls, rs, neck, root].iter().all(|&i| seen[i]) {
        return None;
    }
    let right_from_left = add(sub(points[rh], points[lh]), sub(points[rs], points[ls]));
    let up = sub(points[neck], points[root]);
    unit(cross(up, right_from_left))
}

/// Per view pair `(a, b)`, a < b: mean distance of their left/right joints as labelled (`[0]`) and
/// with one of them mirrored (`[1]`); None where they share too few joints. `points` `[K*J]`,
/// `seen` `[K*J]`; written into `out` `[K*K]`.
fn pairwise_into(sides: &Sides, k: usize, j: usize, points: &[[f32; 3]], seen: &[bool], min_shared: usize, out: &mut Vec<Option<[f32; 2]>>) {
    out.clear();
    out.resize(k * k, None);
    for a in 0..k {
        let (pa, sa) = (&points[a * j..(a + 1) * j], &seen[a * j..(a + 1) * j]);
        for b in a + 1..k {
            let (pb, sb) = (&points[b * j..(b + 1) * j], &seen[b * j..(b + 1) * j]);
            let (mut same, mut cross, mut n) = (0.0f32, 0.0f32, 0usize);
            for &i in &sides.paired {
                let t = sides.twin[i];
                if sa[i] && sb[i] && sb[t] {
                    same += norm(sub(pa[i], pb[i]));
                    cross += norm(sub(pa[i], pb[t]));
                    n += 1;
                }
            }
            if n >= min_shared {
                out[a * k + b] = Some([same / n as f32, cross / n as f32]);
            }
        }
    }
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

/// The cheapest of all 2^K assignments, written into `decision` `[K]`.
fn exhaustive_into(k: usize, unary: &[[f32; 2]], pair: &[Option<[f32; 2]>], decision: &mut Vec<bool>) {
    decision.clear();
    decision.resize(k, false);
    let (mut best_cost, mut best_bits) = (f32::INFINITY, 0u32);
    for bits in 0u32..(1u32 << k) {
        decision.iter_mut().enumerate().for_each(|(v, d)| *d = bits & (1 << v) != 0);
        let c = total_cost(decision, unary, pair);
        if c < best_cost {
            (best_cost, best_bits) = (c, bits);
        }
    }
    decision.iter_mut().enumerate().for_each(|(v, d)| *d = best_bits & (1 << v) != 0);
}

#[cfg(test)]
fn exhaustive(k: usize, unary: &[[f32; 2]], pair: &[Option<[f32; 2]>]) -> Vec<bool> {
    let mut decision = Vec::new();
    exhaustive_into(k, unary, pair, &mut decision);
    decision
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
fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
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

    fn mirrored(t: &Topology, p: &[f32]) -> Vec<f32> {
        let sides = Sides::of(t).unwrap();
        let mut out = p.to_vec();
        for (i, &tw) in sides.twin.iter().enumerate() {
            out[3 * i..3 * i + 3].copy_from_slice(&p[3 * tw..3 * tw + 3]);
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
        let (mut world, mut conf) = rig(&[p.clone(), p.clone(), mirrored(&t, &p)]);
        let cams = [[0.0, -500.0, -2500.0], [2000.0, -500.0, -1500.0], [0.0, -500.0, 2500.0]];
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
