//! Memory across frames: where a joint is lost, its bone keeps the direction the views last showed.
//!
//! A real tracker's guess (LOW) at a joint it cannot see is poor — on the real dual recordings a
//! median 77–262 mm from where the other camera sees it — and where no view reports a joint at all
//! the fusers have nothing. What the views showed of the joint a moment ago is a better guess: per
//! joint, the direction of its bone (from its parent, world orientation) the last time the fused
//! skeleton had it observed (MEDIUM or better), and how many frames ago that was.
//!
//! The stage runs on the fused skeleton normalised on the kinematic tree (`[J*3]`, root at the
//! origin, each bone at its reference length) with the fused levels (`[J]`), after the fusion and
//! before the hand prior and the rebuild, for every method. Root first, each joint that is observed
//! now updates its memory; each joint that is not, and whose memory is younger than
//! [`MemoryConfig::max_age_frames`], gets the bone direction
//!
//! `normalise(w_memory · remembered + w_guess · guessed)`, with `w = 1 / σ²`,
//! `σ_memory = fresh_sigma_rad + sigma_growth_rad_per_frame · age` and `σ_guess = guess_sigma_rad`,
//!
//! i.e. the two estimates weighted by how far each is from the truth as the memory ages (a joint
//! no view reports has no guess: the memory alone). The joints below it move with it (their own
//! bones are kept), and a joint filled from memory alone reports LOW (a guess) instead of NONE.
//! Age counts calls, one per camera frame. [`JointMemory::reset`] forgets everything (a person left).

use crate::topology::Topology;

/// The memory's settings. The defaults were fitted on the real dual recordings of one rig
/// (`bjarne_trial`) and hold on the other (docs/learning.md, "Memory across frames").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemoryConfig {
    /// How far (radians) a just-remembered bone direction is from the truth.
    pub fresh_sigma_rad: f32,
    /// How much (radians) that grows per frame the joint stays lost.
    pub sigma_growth_rad_per_frame: f32,
    /// How far (radians) the fused guess of a lost joint's bone is from the truth (a LOW guess).
    pub guess_sigma_rad: f32,
    /// Frames after which a memory is not used (the joint is left to the guesses, or to NaN).
    pub max_age_frames: u32,
}

impl Default for MemoryConfig {
    fn default() -> Self {
        Self { fresh_sigma_rad: 0.05, sigma_growth_rad_per_frame: 0.01, guess_sigma_rad: 0.6, max_age_frames: 150 }
    }
}

impl MemoryConfig {
    /// `Err(what was expected)` for settings the stage cannot use.
    pub fn check(&self) -> Result<(), String> {
        let positive = |v: f32| v.is_finite() && v > 0.0;
        if !positive(self.fresh_sigma_rad) || !positive(self.guess_sigma_rad) {
            return Err(format!(
                "fresh_sigma_rad and guess_sigma_rad finite and > 0, got {} and {}",
                self.fresh_sigma_rad, self.guess_sigma_rad
            ));
        }
        if !(self.sigma_growth_rad_per_frame.is_finite() && self.sigma_growth_rad_per_frame >= 0.0) {
            return Err(format!("sigma_growth_rad_per_frame finite and >= 0, got {}", self.sigma_growth_rad_per_frame));
        }
        Ok(())
    }
}

/// The fused level from which a joint counts as observed (MEDIUM, the bone-length estimate's), and
/// the level a joint filled from memory alone reports (LOW).
const OBSERVED: f32 = crate::normalize::OBSERVED_LEVEL as f32;
const GUESSED: f32 = 1.0;

/// One person's memory of every joint's bone direction; see the module docs.
#[derive(Debug, Clone)]
pub struct JointMemory {
    config: MemoryConfig,
    /// The topology's bones (parent, child), root first: every parent is placed before its children.
    tree: Vec<(usize, usize)>,
    /// Per joint: the last observed bone (its direction is what is remembered; world orientation,
    /// normalised space) and frames since.
    direction: Vec<[f32; 3]>,
    age_frames: Vec<u32>,
    /// `[J*3]` this frame's bone vectors (scratch).
    bones: Vec<f32>,
}

/// Age of a joint never observed since the last reset.
const NEVER: u32 = u32::MAX;

impl JointMemory {
    /// An empty memory for `topology`'s joints (settings checked by the caller: [`MemoryConfig::check`]).
    pub fn new(topology: &Topology, config: MemoryConfig) -> Self {
        let j = topology.num_joints();
        Self { config, tree: topology.bones().to_vec(), direction: vec![[0.0; 3]; j], age_frames: vec![NEVER; j], bones: vec![0.0; j * 3] }
    }

    /// The settings.
    pub fn config(&self) -> &MemoryConfig {
        &self.config
    }

    /// Forget every joint (a new person).
    pub fn reset(&mut self) {
        self.age_frames.fill(NEVER);
    }

    /// Frames since each joint was last observed (`None`: not since the last reset).
    pub fn ages_frames(&self) -> impl Iterator<Item = Option<u32>> + '_ {
        self.age_frames.iter().map(|&a| (a != NEVER).then_some(a))
    }

    /// One frame: update the memory from the observed joints of `normalized` (`[J*3]`, the fused
    /// skeleton on the tree, bones at `reference_mm` `[J]`) and fill in the lost ones, in place;
    /// `levels` `[J]` are the fused levels (a joint filled from memory alone is raised from NONE to
    /// LOW). Inputs of other sizes are left as they are.
    pub fn apply(&mut self, normalized: &mut [f32], levels: &mut [f32], reference_mm: &[f32]) {
        let j = self.age_frames.len();
        if normalized.len() != j * 3 || levels.len() != j || reference_mm.len() != j {
            return;
        }
        // This frame's bones, before any joint moves.
        for &(parent, joint) in &self.tree {
            for a in 0..3 {
                self.bones[3 * joint + a] = normalized[3 * joint + a] - normalized[3 * parent + a];
            }
        }
        let cfg = self.config;
        let mut moved = false;
        for &(_, joint) in &self.tree {
            let bone = [self.bones[3 * joint], self.bones[3 * joint + 1], self.bones[3 * joint + 2]];
            let age = &mut self.age_frames[joint];
            if *age != NEVER {
                *age = (*age + 1).min(NEVER - 1);
            }
            // An observed joint's bone is kept as it is (its length is the reference length): the
            // direction is taken from it only when it is used, which is rare.
            if levels[joint] >= OBSERVED && bone.iter().all(|v| v.is_finite()) && bone != [0.0; 3] {
                self.direction[joint] = bone;
                *age = 0;
                continue;
            }
            if *age == NEVER || *age > cfg.max_age_frames {
                continue;
            }
            let sigma = cfg.fresh_sigma_rad + cfg.sigma_growth_rad_per_frame * *age as f32;
            let remembered = self.direction[joint];
            let w_memory = 1.0 / (sigma * sigma * norm(remembered));
            // A joint no view reports (NONE) has no guess, whatever the fusion left there.
            let length = norm(bone);
            let w_guess = if levels[joint] > 0.0 && length.is_finite() && length > 0.0 { 1.0 / (cfg.guess_sigma_rad * cfg.guess_sigma_rad * length) } else { 0.0 };
            let blend = [0, 1, 2].map(|a| w_memory * remembered[a] + if w_guess > 0.0 { w_guess * bone[a] } else { 0.0 });
            let n = norm(blend);
            if !(n.is_finite() && n > 0.0) {
                continue;
            }
            let l = reference_mm[joint];
            for (b, v) in self.bones[3 * joint..3 * joint + 3].iter_mut().zip(blend) {
                *b = v / n * l;
            }
            levels[joint] = levels[joint].max(GUESSED);
            moved = true;
        }
        if moved {
            for &(parent, joint) in &self.tree {
                // A joint whose bone is not known (no place this frame, none remembered) stays where
                // it is, and so do the joints below it.
                let bone = &self.bones[3 * joint..3 * joint + 3];
                if bone.iter().all(|v| v.is_finite()) {
                    for a in 0..3 {
                        normalized[3 * joint + a] = normalized[3 * parent + a] + bone[a];
                    }
                }
            }
        }
    }
}

fn norm(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    /// A chain root → a → b → c along +x, bones of 100 mm.
    fn chain() -> Topology {
        Topology::new("chain", vec!["root".into(), "a".into(), "b".into(), "c".into()], vec![-1, 0, 1, 2], vec![0.0, 100.0, 100.0, 100.0]).unwrap()
    }

    /// The chain's normalised skeleton with bone b (a → b) pointing along `b_direction`.
    fn skeleton(b_direction: [f32; 3]) -> Vec<f32> {
        let n = norm(b_direction);
        let b = b_direction.map(|v| 100.0 * v / n);
        vec![0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 100.0 + b[0], b[1], b[2], 200.0 + b[0], b[1], b[2]]
    }

    fn angle_deg(u: [f32; 3], v: [f32; 3]) -> f32 {
        let dot = (u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) / (norm(u) * norm(v));
        dot.clamp(-1.0, 1.0).acos().to_degrees()
    }

    fn bone(n: &[f32], joint: usize, parent: usize) -> [f32; 3] {
        [0, 1, 2].map(|a| n[3 * joint + a] - n[3 * parent + a])
    }

    const REFERENCE: [f32; 4] = [0.0, 100.0, 100.0, 100.0];

    #[test]
    fn observed_joints_are_left_bit_for_bit() {
        let mut m = JointMemory::new(&chain(), MemoryConfig::default());
        for dir in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, -0.4, 0.2]] {
            let mut n = skeleton(dir);
            let want = n.clone();
            let mut levels = vec![2.0; 4];
            m.apply(&mut n, &mut levels, &REFERENCE);
            assert_eq!(n, want);
            assert_eq!(levels, vec![2.0; 4]);
        }
    }

    #[test]
    fn a_lost_joint_keeps_its_remembered_bone_and_its_children_follow() {
        let mut m = JointMemory::new(&chain(), MemoryConfig::default());
        let mut n = skeleton([0.0, 1.0, 0.0]);
        m.apply(&mut n, &mut [2.0; 4], &REFERENCE);
        // b is lost: no view reports it (NONE), and the fusion left it somewhere else.
        let mut n = skeleton([1.0, 0.0, 0.0]);
        let mut levels = [2.0, 2.0, 0.0, 2.0];
        m.apply(&mut n, &mut levels, &REFERENCE);
        assert!(angle_deg(bone(&n, 2, 1), [0.0, 1.0, 0.0]) < 1e-3, "{n:?}");
        assert!((norm(bone(&n, 2, 1)) - 100.0).abs() < 1e-3);
        assert_eq!(levels[2], 1.0, "filled from memory alone: a guess");
        // c keeps its own bone (+x) from b's new place.
        assert_eq!(bone(&n, 3, 2), [100.0, 0.0, 0.0]);
        assert_eq!(m.ages_frames().collect::<Vec<_>>(), vec![None, Some(0), Some(1), Some(0)]);
    }

    #[test]
    fn a_guess_gains_weight_as_the_memory_ages_and_an_old_memory_is_not_used() {
        let config = MemoryConfig::default();
        let mut m = JointMemory::new(&chain(), config);
        m.apply(&mut skeleton([0.0, 1.0, 0.0]), &mut [2.0; 4], &REFERENCE);
        let mut previous = 0.0;
        for age in 1..=config.max_age_frames + 1 {
            // Guessed (LOW) along +x every frame; remembered along +y.
            let mut n = skeleton([1.0, 0.0, 0.0]);
            let mut levels = [2.0, 2.0, 1.0, 2.0];
            m.apply(&mut n, &mut levels, &REFERENCE);
            let towards_memory = angle_deg(bone(&n, 2, 1), [1.0, 0.0, 0.0]);
            if age == 1 {
                assert!(towards_memory > 85.0, "a fresh memory outweighs a LOW guess: {towards_memory}°");
            } else if age <= config.max_age_frames {
                assert!(towards_memory < previous, "age {age}: {towards_memory}° after {previous}°");
            } else {
                assert_eq!(towards_memory, 0.0, "older than max_age_frames: the guess alone");
            }
            previous = towards_memory;
            assert_eq!(levels[2], 1.0);
        }
        // Past max_age a joint no view reports stays NONE, where the fusion left it.
        let mut n = skeleton([1.0, 0.0, 0.0]);
        let want = n.clone();
        let mut levels = [2.0, 2.0, 0.0, 2.0];
        m.apply(&mut n, &mut levels, &REFERENCE);
        assert_eq!((n, levels[2]), (want, 0.0));
    }

    #[test]
    fn reset_forgets_and_bad_input_is_left_alone() {
        let mut m = JointMemory::new(&chain(), MemoryConfig::default());
        m.apply(&mut skeleton([0.0, 1.0, 0.0]), &mut [2.0; 4], &REFERENCE);
        m.reset();
        let mut n = skeleton([1.0, 0.0, 0.0]);
        let want = n.clone();
        let mut levels = [2.0, 2.0, 0.0, 2.0];
        m.apply(&mut n, &mut levels, &REFERENCE);
        assert_eq!((n, levels[2]), (want, 0.0), "nothing remembered after reset");
        assert!(m.ages_frames().all(|a| a.is_none() || a == Some(0)));
        // NaN where the fusion had no place for a joint: it and its children stay as they were.
        let mut n = skeleton([1.0, 0.0, 0.0]);
        n[6..9].fill(f32::NAN);
        let want = n.clone();
        m.reset();
        m.apply(&mut n, &mut [2.0, 2.0, 0.0, 0.0], &REFERENCE);
        assert_eq!(format!("{n:?}"), format!("{want:?}"));
        // Wrong sizes: untouched.
        let mut short = vec![1.0; 9];
        m.apply(&mut short, &mut [2.0; 3], &REFERENCE[..3]);
        assert_eq!(short, vec![1.0; 9]);
    }

    #[test]
    fn settings_are_checked() {
        assert!(MemoryConfig::default().check().is_ok());
        for bad in [
            MemoryConfig { fresh_sigma_rad: 0.0, ..MemoryConfig::default() },
            MemoryConfig { guess_sigma_rad: f32::NAN, ..MemoryConfig::default() },
            MemoryConfig { sigma_growth_rad_per_frame: -1.0, ..MemoryConfig::default() },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
    }
}
