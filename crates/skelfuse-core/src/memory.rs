//! Memory across frames: where no view observes a joint, each view's own recent geometry completes it.
//!
//! A real tracker's guess (LOW) at a joint it cannot see is poor — on the real dual recordings a
//! median 77–262 mm from where the other camera sees it — and where no view reports a joint at all
//! the fusers have nothing. What a view showed of the joint a moment ago is a better guess, and it
//! is best kept *per view and relative to the body*: the views disagree with each other by tens of
//! millimetres on the same joint (calibration, each tracker's own skeleton fit), so a memory of the
//! fused skeleton averages that disagreement into every remembered joint, while each view's own
//! bones stay consistent with that view.
//!
//! Per view and joint the stage keeps the joint's last observed offset from its parent (both ends
//! MEDIUM or better in that view; world orientation, mm) and how many frames ago that was. Each
//! frame, after the views are in the world (and mirrored views swapped back), it
//! 1. updates the offsets of every bone a view observes now;
//! 2. completes every view, root first: a joint the view observes keeps its value; any other joint
//!    whose parent has a place is put at the parent plus the inverse-variance mean of the bone's
//!    estimates — the view's own memory (`σ = min(fresh + growth·age, max)`, times
//!    [`MemoryConfig::guessing_view_factor`] when the view reports the joint LOW now: on both real
//!    rigs a view's last MEDIUM frames before it falls back to LOW disagree with the other view
//!    ≈ 1.45× as much as usual and move ≈ 1.2–1.3× as jerkily, so what it last showed is suspect),
//!    the bone as another view observes it now (`other_view_sigma_mm`) and the bone as each LOW
//!    guess has it (`guess_sigma_mm`); the variances add down the chain;
//! 3. for every joint **no view observes** (all NONE or LOW), offers the inverse-variance mean of the
//!    views' completions (the `fill` of [`ViewMemory::step`]) and its σ. A hand-made fusion puts it
//!    into its world skeleton before bridging and normalising (the real trackers' guesses are so poor
//!    that even an old memory is better: 0.39× trusting LOW, against 0.56× using only the sure
//!    places), and puts the sure places (σ < [`MemoryConfig::keep_sigma_mm`]) back after the hand
//!    prior and the rebuild; a network correcting a world fusion gets them in that fusion the same
//!    way (its offset, [`crate::offset::OutputOffset::world_fuser`]), and every network's rebuilt
//!    skeleton gets the sure ones, and every place of a joint no view reported. A filled joint
//!    reports at least LOW.
//!
//! Joints some view observes are not touched. It adds no lag: only past frames are used. Age counts
//! calls, one per camera frame; [`ViewMemory::reset`] forgets everything (a person left). The
//! defaults were chosen on the masked-joint completion of one real rig (`bjarne_trial`) and measured
//! on the other (`arne_flywheel`, held out): docs/learning.md, "Memory across frames".

use crate::normalize::OBSERVED_LEVEL;
use crate::topology::Topology;

/// The memory's settings (σ: how far an estimate of a bone typically is from the truth, mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemoryConfig {
    /// σ of a view's just-remembered bone.
    pub fresh_sigma_mm: f32,
    /// How much that σ grows per frame the view has not observed the bone.
    pub sigma_growth_mm_per_frame: f32,
    /// The most that σ grows to.
    pub max_sigma_mm: f32,
    /// The factor on a view's memory σ where that view reports the joint LOW now (≥ 1).
    pub guessing_view_factor: f32,
    /// σ of the bone as another view observes it now.
    pub other_view_sigma_mm: f32,
    /// σ of the bone as a LOW guess has it.
    pub guess_sigma_mm: f32,
    /// Frames after which a view's memory of a bone is not used.
    pub max_age_frames: u32,
    /// A place the memory is surer of than this σ (mm) is kept after the body-model stages of a
    /// hand-made fusion (bridging, the hand prior, the rebuild at the user's bone lengths), whose
    /// own places are typically 30–40 mm off (docs/learning.md); a less sure one is left to them.
    pub keep_sigma_mm: f32,
}

impl Default for MemoryConfig {
    fn default() -> Self {
        Self {
            fresh_sigma_mm: 15.0,
            sigma_growth_mm_per_frame: 3.0,
            max_sigma_mm: 70.0,
            guessing_view_factor: 10.0,
            other_view_sigma_mm: 20.0,
            guess_sigma_mm: 200.0,
            max_age_frames: 150,
            keep_sigma_mm: 40.0,
        }
    }
}

impl MemoryConfig {
    /// `Err(what was expected)` for settings the stage cannot use.
    pub fn check(&self) -> Result<(), String> {
        let positive = |v: f32| v.is_finite() && v > 0.0;
        for (name, v) in [
            ("fresh_sigma_mm", self.fresh_sigma_mm),
            ("max_sigma_mm", self.max_sigma_mm),
            ("other_view_sigma_mm", self.other_view_sigma_mm),
            ("guess_sigma_mm", self.guess_sigma_mm),
            ("keep_sigma_mm", self.keep_sigma_mm),
        ] {
            if !positive(v) {
                return Err(format!("{name} finite and > 0, got {v}"));
            }
        }
        if !(self.sigma_growth_mm_per_frame.is_finite() && self.sigma_growth_mm_per_frame >= 0.0) {
            return Err(format!("sigma_growth_mm_per_frame finite and >= 0, got {}", self.sigma_growth_mm_per_frame));
        }
        if !(self.guessing_view_factor.is_finite() && self.guessing_view_factor >= 1.0) {
            return Err(format!("guessing_view_factor finite and >= 1, got {}", self.guessing_view_factor));
        }
        Ok(())
    }
}

/// The level a joint filled from memory reports (LOW: a guess).
pub const FILLED_LEVEL: f32 = crate::levels::LOW as f32;

/// Age of a bone never observed since the last reset.
const NEVER: u32 = u32::MAX;

/// One person's memory of every view's bones; see the module docs.
#[derive(Debug, Clone)]
pub struct ViewMemory {
    config: MemoryConfig,
    cameras: usize,
    /// The topology's bones (parent, child), root first: every parent is placed before its children.
    tree: Vec<(usize, usize)>,
    root: usize,
    /// `[K*J]`: per view and joint, the last observed offset from the parent (world mm) and frames since.
    offset_mm: Vec<[f32; 3]>,
    age_frames: Vec<u32>,
    /// `[K*J]` this frame's completed views (world mm) and their variances (mm², ∞: no place).
    completed_mm: Vec<[f32; 3]>,
    variance_mm2: Vec<f32>,
    /// `[J]` σ (mm) of the last frame's fill (∞: none).
    fill_sigma_mm: Vec<f32>,
    /// `[J]` this frame's joints whose completion is needed (no view observes them, or one below).
    needed: Vec<bool>,
}

impl ViewMemory {
    /// An empty memory for `cameras` views of `topology`'s joints (settings checked by the caller:
    /// [`MemoryConfig::check`]).
    pub fn new(topology: &Topology, cameras: usize, config: MemoryConfig) -> Self {
        let kj = cameras * topology.num_joints();
        Self {
            config,
            cameras,
            tree: topology.bones().to_vec(),
            root: topology.root(),
            offset_mm: vec![[0.0; 3]; kj],
            age_frames: vec![NEVER; kj],
            completed_mm: vec![[0.0; 3]; kj],
            variance_mm2: vec![f32::INFINITY; kj],
            fill_sigma_mm: vec![f32::INFINITY; topology.num_joints()],
            needed: vec![false; topology.num_joints()],
        }
    }

    /// The settings.
    pub fn config(&self) -> &MemoryConfig {
        &self.config
    }

    /// Forget every bone (a new person).
    pub fn reset(&mut self) {
        self.age_frames.fill(NEVER);
    }

    /// `[J]`: the σ (mm) of each place of the last [`Self::step`]'s fill (∞ where it has none).
    pub fn fill_sigma_mm(&self) -> &[f32] {
        &self.fill_sigma_mm
    }

    /// `[K*J]`: frames since each view last observed each joint's bone (`None`: not since the last reset).
    pub fn ages_frames(&self) -> impl Iterator<Item = Option<u32>> + '_ {
        self.age_frames.iter().map(|&a| (a != NEVER).then_some(a))
    }

    /// One frame of `K` views, `point(k, joint)` world mm and `level(k, joint)` (after the
    /// mirrored-view fix): update the memory and write into `fill` (`[J*3]` world mm) the memory's
    /// place for every joint no view observes, NaN elsewhere (observed, or no place known). Frames
    /// in time order, one call each.
    pub fn step(&mut self, point: impl Fn(usize, usize) -> [f32; 3], level: impl Fn(usize, usize) -> u8, fill: &mut [f32]) {
        let j = fill.len() / 3;
        let observed = |k: usize, joint: usize| level(k, joint) >= OBSERVED_LEVEL;
        let guessed = |k: usize, joint: usize| (1..OBSERVED_LEVEL).contains(&level(k, joint));
        for k in 0..self.cameras {
            for &(parent, joint) in &self.tree {
                let i = k * j + joint;
                if observed(k, joint) && observed(k, parent) {
                    let (c, p) = (point(k, joint), point(k, parent));
                    self.offset_mm[i] = [c[0] - p[0], c[1] - p[1], c[2] - p[2]];
                    self.age_frames[i] = 0;
                } else if self.age_frames[i] != NEVER {
                    self.age_frames[i] = (self.age_frames[i] + 1).min(NEVER - 1);
                }
            }
        }
        self.fill_sigma_mm.resize(j, f32::INFINITY);
        // The joints no view observes, and the joints above them: the only completions needed.
        self.needed.resize(j, false);
        for (joint, needed) in self.needed.iter_mut().enumerate() {
            *needed = !(0..self.cameras).any(|k| observed(k, joint));
        }
        if !self.needed.contains(&true) {
            // Every joint is observed by some view (the common case): nothing to place.
            fill.fill(f32::NAN);
            self.fill_sigma_mm.fill(f32::INFINITY);
            return;
        }
        for &(parent, joint) in self.tree.iter().rev() {
            self.needed[parent] |= self.needed[joint];
        }
        let cfg = self.config;
        let (w_other, w_guess) = (1.0 / (cfg.other_view_sigma_mm * cfg.other_view_sigma_mm), 1.0 / (cfg.guess_sigma_mm * cfg.guess_sigma_mm));
        for k in 0..self.cameras {
            let root = k * j + self.root;
            (self.completed_mm[root], self.variance_mm2[root]) = if observed(k, self.root) {
                (point(k, self.root), 0.0)
            } else if guessed(k, self.root) {
                (point(k, self.root), 1.0 / w_guess)
            } else {
                ([0.0; 3], f32::INFINITY)
            };
            for &(parent, joint) in &self.tree {
                let (i, ip) = (k * j + joint, k * j + parent);
                if !self.needed[joint] {
                    self.variance_mm2[i] = f32::INFINITY;
                    continue;
                }
                if observed(k, joint) {
                    (self.completed_mm[i], self.variance_mm2[i]) = (point(k, joint), 0.0);
                    continue;
                }
                let mut sum = [0.0f32; 3];
                let mut weight = 0.0f32;
                let mut add = |offset: [f32; 3], w: f32| {
                    for a in 0..3 {
                        sum[a] += w * offset[a];
                    }
                    weight += w;
                };
                if self.age_frames[i] <= cfg.max_age_frames {
                    let fresh = (cfg.fresh_sigma_mm + cfg.sigma_growth_mm_per_frame * self.age_frames[i] as f32).min(cfg.max_sigma_mm);
                    let sigma = if guessed(k, joint) { fresh * cfg.guessing_view_factor } else { fresh };
                    add(self.offset_mm[i], 1.0 / (sigma * sigma));
                }
                for o in 0..self.cameras {
                    let bone = || {
                        let (c, p) = (point(o, joint), point(o, parent));
                        [c[0] - p[0], c[1] - p[1], c[2] - p[2]]
                    };
                    if o != k && observed(o, joint) && observed(o, parent) {
                        add(bone(), w_other);
                    } else if guessed(o, joint) && level(o, parent) > 0 {
                        add(bone(), w_guess);
                    }
                }
                let parent_place = self.completed_mm[ip];
                let parent_variance = self.variance_mm2[ip];
                (self.completed_mm[i], self.variance_mm2[i]) = if parent_variance.is_finite() && weight > 0.0 {
                    ([0, 1, 2].map(|a| parent_place[a] + sum[a] / weight), parent_variance + 1.0 / weight)
                } else if guessed(k, joint) {
                    (point(k, joint), 1.0 / w_guess)
                } else {
                    ([0.0; 3], f32::INFINITY)
                };
            }
        }
        for (joint, out) in fill.chunks_exact_mut(3).enumerate() {
            out.fill(f32::NAN);
            self.fill_sigma_mm[joint] = f32::INFINITY;
            if (0..self.cameras).any(|k| observed(k, joint)) {
                continue;
            }
            let mut sum = [0.0f32; 3];
            let mut weight = 0.0f32;
            for k in 0..self.cameras {
                let v = self.variance_mm2[k * j + joint];
                if v.is_finite() {
                    let w = 1.0 / v.max(f32::MIN_POSITIVE);
                    let p = self.completed_mm[k * j + joint];
                    for a in 0..3 {
                        sum[a] += w * p[a];
                    }
                    weight += w;
                }
            }
            if weight > 0.0 && weight.is_finite() {
                for a in 0..3 {
                    out[a] = sum[a] / weight;
                }
                self.fill_sigma_mm[joint] = (1.0 / weight).sqrt();
            }
        }
    }
}

/// Put the memory's places (`fill` `[J*3]` world mm, NaN: none) into a fused skeleton (`positions`
/// `[J*3]` world mm, `levels` `[J]`): a filled joint reports at least [`FILLED_LEVEL`].
pub fn apply_fill(fill: &[f32], positions: &mut [f32], levels: &mut [f32]) {
    apply_fill_where(fill, positions, levels, |_, _| true);
}

/// [`apply_fill`] where the place is surer than `keep_sigma_mm` (`sigma_mm` `[J]`, the fill's σ:
/// [`ViewMemory::fill_sigma_mm`]), or where the fused skeleton has nothing (level 0): after the
/// body-model stages (bridging, the hand prior, the network), which place a long-lost joint better
/// than an old memory in simulation (see [`MemoryConfig::keep_sigma_mm`]).
pub fn apply_sure_fill(fill: &[f32], sigma_mm: &[f32], keep_sigma_mm: f32, positions: &mut [f32], levels: &mut [f32]) {
    apply_fill_where(fill, positions, levels, |joint, level| level <= 0.0 || sigma_mm[joint] < keep_sigma_mm);
}

/// [`apply_fill`] for every lane of a tile ([`crate::lanes`]): `fill` `[J*3]` rows (NaN: none) into
/// the fused `positions` `[J*3]` rows and `levels` `[J]` rows.
pub fn apply_fill_lanes<const N: usize>(fill: &[[f32; N]], positions: &mut [[f32; N]], levels: &mut [[f32; N]]) {
    let (fill, _) = fill.as_chunks::<3>();
    let (positions, _) = positions.as_chunks_mut::<3>();
    for ((f, p), level) in fill.iter().zip(positions).zip(levels) {
        for l in 0..N {
            if f.iter().all(|axis| axis[l].is_finite()) {
                for a in 0..3 {
                    p[a][l] = f[a][l];
                }
                level[l] = level[l].max(FILLED_LEVEL);
            }
        }
    }
}

fn apply_fill_where(fill: &[f32], positions: &mut [f32], levels: &mut [f32], take: impl Fn(usize, f32) -> bool) {
    for (joint, ((f, p), level)) in fill.chunks_exact(3).zip(positions.chunks_exact_mut(3)).zip(levels.iter_mut()).enumerate() {
        if f.iter().all(|v| v.is_finite()) && take(joint, *level) {
            p.copy_from_slice(f);
            *level = level.max(FILLED_LEVEL);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    /// A chain root → a → b → c along +x, bones of 100 mm.
    fn chain() -> Topology {
        Topology::new("chain", vec!["root".into(), "a".into(), "b".into(), "c".into()], vec![-1, 0, 1, 2], vec![0.0, 100.0, 100.0, 100.0]).unwrap()
    }

    /// One view's chain, bone a → b along `b_dir` (100 mm), the other bones along +x, root at `root`.
    fn view(root: [f32; 3], b_dir: [f32; 3]) -> Vec<[f32; 3]> {
        let a = [root[0] + 100.0, root[1], root[2]];
        let b = [a[0] + 100.0 * b_dir[0], a[1] + 100.0 * b_dir[1], a[2] + 100.0 * b_dir[2]];
        vec![root, a, b, [b[0] + 100.0, b[1], b[2]]]
    }

    struct Frame {
        views: Vec<Vec<[f32; 3]>>,
        levels: Vec<Vec<u8>>,
    }

    fn step(m: &mut ViewMemory, f: &Frame) -> Vec<f32> {
        let mut fill = vec![0.0; 12];
        m.step(|k, j| f.views[k][j], |k, j| f.levels[k][j], &mut fill);
        fill
    }

    fn dist(a: &[f32], b: [f32; 3]) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }

    #[test]
    fn observed_joints_get_no_fill() {
        let mut m = ViewMemory::new(&chain(), 2, MemoryConfig::default());
        let f = Frame { views: vec![view([0.0; 3], [0.0, 1.0, 0.0]); 2], levels: vec![vec![2, 2, 2, 2], vec![1, 0, 2, 1]] };
        assert!(step(&mut m, &f).iter().all(|v| v.is_nan()));
    }

    #[test]
    fn a_lost_joint_is_completed_from_each_views_own_bones() {
        let mut m = ViewMemory::new(&chain(), 2, MemoryConfig::default());
        // Two views that disagree: view 1 sits 30 mm higher and bends b the other way.
        let (v0, v1) = (view([0.0; 3], [0.0, 1.0, 0.0]), view([0.0, 30.0, 0.0], [0.0, 0.0, 1.0]));
        step(&mut m, &Frame { views: vec![v0.clone(), v1.clone()], levels: vec![vec![2; 4], vec![2; 4]] });
        // View 0 loses b and c (NONE); view 1 no longer sees c either: nobody observes c.
        let f = Frame { views: vec![v0.clone(), v1.clone()], levels: vec![vec![2, 2, 0, 0], vec![2, 2, 2, 0]] };
        let fill = step(&mut m, &f);
        assert!(fill[6..9].iter().all(|v| v.is_nan()), "b is observed by view 1");
        // c: each view completes it from its own chain (view 0 from its memory of b, pulled towards
        // the b view 1 observes now; view 1 from b observed): between the two views' own places,
        // nearer view 1's, whose chain is observed up to c's parent.
        let (to0, to1, apart) = (dist(&fill[9..12], v0[3]), dist(&fill[9..12], v1[3]), dist(&v0[3], v1[3]));
        assert!(to1 < to0 && to0 < apart && to1 + to0 < apart * 1.2, "{fill:?}: {to0} {to1} {apart}");
        assert_eq!(m.ages_frames().collect::<Vec<_>>()[3], Some(1));
    }

    #[test]
    fn a_view_that_guesses_the_joint_counts_less_than_one_that_lost_it() {
        let mut m = ViewMemory::new(&chain(), 2, MemoryConfig::default());
        let (v0, v1) = (view([0.0; 3], [0.0, 1.0, 0.0]), view([0.0; 3], [0.0, 0.0, 1.0]));
        step(&mut m, &Frame { views: vec![v0.clone(), v1.clone()], levels: vec![vec![2; 4], vec![2; 4]] });
        // View 0 drops b to NONE (out of range), view 1 reports it LOW (its own guess, kept where it was).
        let fill = step(&mut m, &Frame { views: vec![v0.clone(), v1.clone()], levels: vec![vec![2, 2, 0, 2], vec![2, 2, 1, 2]] });
        assert!(dist(&fill[6..9], v0[2]) < dist(&fill[6..9], v1[2]) / 10.0, "{fill:?}");
    }

    #[test]
    fn the_memory_ages_and_an_old_memory_is_not_used() {
        let config = MemoryConfig::default();
        let mut m = ViewMemory::new(&chain(), 1, config);
        let remembered = view([0.0; 3], [0.0, 1.0, 0.0]);
        step(&mut m, &Frame { views: vec![remembered.clone()], levels: vec![vec![2; 4]] });
        // From now on b is guessed (LOW) along +x every frame.
        let guess = view([0.0; 3], [1.0, 0.0, 0.0]);
        let mut previous = 0.0;
        for age in 1..=config.max_age_frames + 1 {
            let fill = step(&mut m, &Frame { views: vec![guess.clone()], levels: vec![vec![2, 2, 1, 2]] });
            let off_guess = dist(&fill[6..9], guess[2]);
            if age == 1 {
                assert!(dist(&fill[6..9], remembered[2]) < off_guess, "a fresh memory outweighs a LOW guess: {fill:?}");
            } else if age <= config.max_age_frames {
                assert!(off_guess <= previous, "age {age}: {off_guess} after {previous}");
            } else {
                assert!(off_guess < 1e-3, "older than max_age_frames: the guess alone, {off_guess}");
            }
            previous = off_guess;
        }
        // With nothing at all, no fill.
        let fill = step(&mut m, &Frame { views: vec![guess.clone()], levels: vec![vec![2, 2, 0, 0]] });
        assert!(fill[6..].iter().all(|v| v.is_nan()), "{fill:?}");
    }

    #[test]
    fn reset_forgets_and_the_fill_is_applied_at_level_low() {
        let mut m = ViewMemory::new(&chain(), 1, MemoryConfig::default());
        let v = view([0.0; 3], [0.0, 1.0, 0.0]);
        step(&mut m, &Frame { views: vec![v.clone()], levels: vec![vec![2; 4]] });
        let lost = Frame { views: vec![v.clone()], levels: vec![vec![2, 2, 0, 2]] };
        let fill = step(&mut m, &lost);
        let mut positions = vec![f32::NAN; 12];
        let mut levels = vec![2.0, 2.0, 0.0, 2.0];
        apply_fill(&fill, &mut positions, &mut levels);
        assert!(dist(&positions[6..9], v[2]) < 1e-3 && levels == vec![2.0, 2.0, 1.0, 2.0], "{positions:?} {levels:?}");
        assert!(positions[..6].iter().all(|p| p.is_nan()), "observed joints are not touched");
        m.reset();
        assert!(step(&mut m, &lost).iter().all(|v| v.is_nan()), "nothing remembered after reset");
    }

    #[test]
    fn settings_are_checked() {
        assert!(MemoryConfig::default().check().is_ok());
        for bad in [
            MemoryConfig { fresh_sigma_mm: 0.0, ..MemoryConfig::default() },
            MemoryConfig { guess_sigma_mm: f32::NAN, ..MemoryConfig::default() },
            MemoryConfig { sigma_growth_mm_per_frame: -1.0, ..MemoryConfig::default() },
            MemoryConfig { guessing_view_factor: 0.5, ..MemoryConfig::default() },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
    }
}
