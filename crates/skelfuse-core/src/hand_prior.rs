//! A kinematic prior for the hands, learned online for the person in front of the cameras.
//!
//! The hand joints (everything below a wrist: the K4ABT hand, hand tip and thumb) are the tracker's
//! noisiest (2–2.6× the median joint noise on the real dual recording) and the ones most often
//! hidden: some view reports them LOW or NONE in 94–98 % of simulated frames. But a hand moves with
//! its forearm — the wrist's bend changes slowly (the real dual recording: ~50° from the forearm,
//! the frame-to-frame spread no larger than its noise; real motion capture: 18 ± 5°).
//!
//! So, per arm, in a frame attached to the forearm (x from the elbow to the wrist, z normal to the
//! plane of the upper arm and forearm, y = z × x), each hand joint's offset from the wrist is
//! averaged over the frames where at least two views see that joint MEDIUM (a plain mean over the
//! first [`HandPriorConfig::time_constant_frames`] of them, an exponential average with that time
//! constant after). In every frame after the first such, the fused joint
//! is pulled towards the wrist plus that offset: by [`HandPriorConfig::weight_seen`] where two views
//! see it, by [`HandPriorConfig::weight_unseen`] where fewer do. While the elbow is nearly straight
//! the plane, and so the frame, is undefined: the prior neither learns nor corrects.
//!
//! Then the hand is fitted as one rigid body. The tracker's hand, hand tip and thumb hold their
//! shape: on the real dual recording the distances between them that are not bones (wrist → tip,
//! hand → thumb, tip → thumb) vary by a median 2–13 mm — less than the simulated tracker, which moves
//! each joint alone, makes them vary (6–28 mm). So the hand's shape — each hand joint's
//! offset from the wrist — is averaged over the frames where two views see every hand joint MEDIUM
//! (turned into the shape's own frame by the rotation that fits it best, the same time constant),
//! and in every frame the rotation about the wrist that best fits the shape to the fused hand joints
//! (least squares, [`crate::rigid_fit`]) is found; each hand joint moves
//! [`HandPriorConfig::shape_weight`] of the way to where that rotation puts it. Each joint's own
//! noise thus averages with its neighbours', and a hand whose wrist bends fast is followed, where the
//! forearm's average lags.
//!
//! It works on the fused *normalised* skeleton (the rebuild afterwards keeps the directions and
//! applies the user's bone lengths), one frame at a time in order, the same for every fuser.
//! Measured on the simulator's held-out motions the forearm pull took `confidence`'s error on joints
//! occluded in a view from 44.5 to 32.0 mm, and on real motion capture (wrists that bend) the hands'
//! from 44.7 to 41.1 mm; the rigid hand takes `robust`'s from 19.9 to 18.7 mm (docs/learning.md).

use nalgebra::Vector3;

use crate::normalize::OBSERVED_LEVEL;
use crate::rigid_fit::best_rotation;
use crate::topology::Topology;

/// Settings of the hand prior.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandPriorConfig {
    /// Frames over which the offsets are averaged (exponential time constant): 30 at 30 fps, one second.
    pub time_constant_frames: f32,
    /// How far a joint that two views see MEDIUM is pulled to the prior (0 = not at all, 1 = onto it).
    pub weight_seen: f32,
    /// The same for a joint fewer views see MEDIUM.
    pub weight_unseen: f32,
    /// The sine of the elbow angle below which the arm counts as straight (no forearm frame).
    pub min_bend_sin: f32,
    /// How far each hand joint is moved to the learned rigid hand fitted to the frame (0 = not fitted).
    pub shape_weight: f32,
}

impl Default for HandPriorConfig {
    /// Measured (docs/learning.md): time constants of 15, 30 and 90 frames within 0.2 mm of each other;
    /// 0.5 / 0.8 better than 0.3 / 0.6 on every test group. The rigid hand's 0.85: on 16 validation
    /// sessions (`robust`, occluded joints) 0.85 and 1 were equal, 0.7 0.5 % and 0.5 2 % worse; real
    /// fingers curl, so the joints are not moved onto the shape all the way.
    fn default() -> Self {
        Self { time_constant_frames: 30.0, weight_seen: 0.5, weight_unseen: 0.8, min_bend_sin: 0.3, shape_weight: 0.85 }
    }
}

impl HandPriorConfig {
    /// Why these settings cannot be used, if they cannot.
    pub fn check(&self) -> Result<(), String> {
        let share = |v: f32| (0.0..=1.0).contains(&v);
        if !(self.time_constant_frames.is_finite() && self.time_constant_frames >= 1.0) {
            return Err(format!("a time constant of at least 1 frame, got {}", self.time_constant_frames));
        }
        if !(share(self.weight_seen) && share(self.weight_unseen) && share(self.min_bend_sin) && share(self.shape_weight)) {
            return Err(format!("weights and a bend sine in [0, 1], got {self:?}"));
        }
        Ok(())
    }
}

/// How many frames an average has learned from. Its rate is a plain mean's, 1/n, until n reaches the
/// time constant, and the exponential average's after: the first frames weigh no more than the later
/// ones (at 1/τ from the start, the first frame alone would hold the average for a while).
#[derive(Debug, Clone, Copy, Default)]
struct Learned(f32);

impl Learned {
    /// Whether the average has learned from any frame.
    fn any(self) -> bool {
        self.0 > 0.0
    }

    /// Count one more frame (up to the time constant, where the rate stays); its weight in the average.
    fn next_rate(&mut self, time_constant_frames: f32) -> f32 {
        self.0 = (self.0 + 1.0).min(time_constant_frames);
        1.0 / self.0
    }
}

/// A hand joint and its offset from the wrist in the forearm frame, averaged over the frames learned.
#[derive(Debug, Clone)]
struct HandJoint {
    joint: usize,
    offset: [f32; 3],
    learned: Learned,
}

/// One arm: the joints of its forearm frame and the hand joints below its wrist.
#[derive(Debug, Clone)]
struct Arm {
    shoulder: usize,
    elbow: usize,
    wrist: usize,
    hand: Vec<HandJoint>,
    /// The hand's shape: each hand joint's offset from the wrist (in `hand`'s order), in the frame of
    /// the first frame it was learned from.
    shape: Vec<Vector3<f32>>,
    shape_learned: Learned,
    /// This frame's offsets of the hand joints from the wrist (scratch, `hand`'s order).
    offsets: Vec<Vector3<f32>>,
}

/// The per-person hand prior of one fuser; see the module docs.
#[derive(Debug, Clone)]
pub struct HandPrior {
    arms: Vec<Arm>,
    config: HandPriorConfig,
}

/// Views that must see a joint MEDIUM or better for it to count as well seen: the frames the prior
/// learns from, and the joints it pulls by [`HandPriorConfig::weight_seen`] only.
pub const WELL_SEEN_VIEWS: usize = 2;

/// Whether a joint is well seen, from its levels in the K views (after the mirrored-view fix).
pub fn well_seen(levels: impl Iterator<Item = u8>) -> bool {
    levels.filter(|&level| level >= OBSERVED_LEVEL).count() >= WELL_SEEN_VIEWS
}

impl HandPrior {
    /// The prior for `topology`: one arm per side whose shoulder, elbow and wrist are named (any
    /// case, `_` ignored: `SHOULDER_LEFT`, `ShoulderLeft`); none for a topology without them.
    pub fn new(topology: &Topology, config: HandPriorConfig) -> Self {
        let key = |n: &str| n.to_uppercase().replace('_', "");
        let names: Vec<String> = topology.names().iter().map(|n| key(n)).collect();
        let find = |part: &str, side: &str| names.iter().position(|n| *n == format!("{part}{side}"));
        let parents = topology.parents();
        let below = |ancestor: usize, j: usize| {
            let mut p = parents[j];
            while p >= 0 {
                if p as usize == ancestor {
                    return true;
                }
                p = parents[p as usize];
            }
            false
        };
        let arms = ["LEFT", "RIGHT"]
            .iter()
            .filter_map(|side| {
                let (shoulder, elbow, wrist) = (find("SHOULDER", side)?, find("ELBOW", side)?, find("WRIST", side)?);
                let hand: Vec<HandJoint> = (0..names.len()).filter(|&j| below(wrist, j)).map(|joint| HandJoint { joint, offset: [0.0; 3], learned: Learned::default() }).collect();
                let (shape, offsets) = (vec![Vector3::zeros(); hand.len()], vec![Vector3::zeros(); hand.len()]);
                (!hand.is_empty()).then_some(Arm { shoulder, elbow, wrist, hand, shape, shape_learned: Learned::default(), offsets })
            })
            .collect();
        Self { arms, config }
    }

    /// The hand joints it acts on, arm by arm: the only joints whose `well_seen` [`Self::apply`] asks.
    pub fn joints(&self) -> impl Iterator<Item = usize> + '_ {
        self.arms.iter().flat_map(|arm| arm.hand.iter().map(|h| h.joint))
    }

    /// Forget what was learned (a new person, a new recording).
    pub fn reset(&mut self) {
        for arm in &mut self.arms {
            arm.hand.iter_mut().for_each(|h| h.learned = Learned::default());
            arm.shape_learned = Learned::default();
        }
    }

    /// Apply the prior to one fused normalised skeleton `normalized` `[J*3]` (mm) and learn from it;
    /// `well_seen(j)`: whether joint j is [`well_seen`] in this frame.
    pub fn apply(&mut self, normalized: &mut [f32], well_seen: impl Fn(usize) -> bool) {
        let c = self.config;
        for arm in &mut self.arms {
            arm.pull_to_forearm(normalized, &well_seen, &c);
            if c.shape_weight > 0.0 {
                arm.fit_rigid_hand(normalized, &well_seen, &c);
            }
        }
    }
}

impl Arm {
    /// Pull each hand joint towards the wrist plus its learned offset in the forearm frame, and
    /// learn the offsets of the well seen joints; nothing while the arm is straight.
    fn pull_to_forearm(&mut self, normalized: &mut [f32], well_seen: &impl Fn(usize) -> bool, c: &HandPriorConfig) {
        let Some([x, y, z]) = forearm_frame(at(self.shoulder, normalized), at(self.elbow, normalized), at(self.wrist, normalized), c.min_bend_sin) else {
            return;
        };
        let wrist = at(self.wrist, normalized);
        for HandJoint { joint: j, offset: o, learned } in &mut self.hand {
            let p = at(*j, normalized);
            let d = [p[0] - wrist[0], p[1] - wrist[1], p[2] - wrist[2]];
            let local = [dot(x, d), dot(y, d), dot(z, d)];
            if !local.iter().all(|v| v.is_finite()) {
                continue;
            }
            let seen = well_seen(*j);
            if learned.any() {
                let weight = if seen { c.weight_seen } else { c.weight_unseen };
                for a in 0..3 {
                    let prior = wrist[a] + o[0] * x[a] + o[1] * y[a] + o[2] * z[a];
                    normalized[3 * *j + a] = p[a] + weight * (prior - p[a]);
                }
            }
            if seen {
                let rate = learned.next_rate(c.time_constant_frames);
                (0..3).for_each(|a| o[a] += rate * (local[a] - o[a]));
            }
        }
    }

    /// Fit the learned hand shape to this frame's hand joints (a rotation about the wrist) and move
    /// each joint [`HandPriorConfig::shape_weight`] of the way to it; learn the shape from a frame
    /// where every hand joint is well seen. Needs two hand joints (a rotation is not fixed by one)
    /// and every one finite.
    fn fit_rigid_hand(&mut self, normalized: &mut [f32], well_seen: &impl Fn(usize) -> bool, c: &HandPriorConfig) {
        if self.hand.len() < 2 {
            return;
        }
        let wrist = Vector3::from(at(self.wrist, normalized));
        for (d, h) in self.offsets.iter_mut().zip(&self.hand) {
            *d = Vector3::from(at(h.joint, normalized)) - wrist;
        }
        if !self.offsets.iter().all(|d| d.iter().all(|v| v.is_finite())) {
            return;
        }
        let all_seen = self.hand.iter().all(|h| well_seen(h.joint));
        if !self.shape_learned.any() {
            if all_seen {
                self.shape.copy_from_slice(&self.offsets);
                self.shape_learned.next_rate(c.time_constant_frames);
            }
            return;
        }
        let Some(r) = best_rotation(&self.shape, &self.offsets) else {
            return;
        };
        for ((d, h), s) in self.offsets.iter().zip(&self.hand).zip(&self.shape) {
            let p = wrist + d + c.shape_weight * (r * s - d);
            normalized[3 * h.joint..3 * h.joint + 3].copy_from_slice(p.as_slice());
        }
        if all_seen {
            let rate = self.shape_learned.next_rate(c.time_constant_frames);
            for (s, d) in self.shape.iter_mut().zip(&self.offsets) {
                *s += rate * (r.transpose() * d - *s);
            }
        }
    }
}

#[inline]
fn at(j: usize, p: &[f32]) -> [f32; 3] {
    [p[3 * j], p[3 * j + 1], p[3 * j + 2]]
}

/// The forearm's orthonormal frame (x elbow → wrist, z normal to the arm's plane, y = z × x), or
/// None when the arm is straighter than `min_bend_sin` or a point is not finite.
fn forearm_frame(shoulder: [f32; 3], elbow: [f32; 3], wrist: [f32; 3], min_bend_sin: f32) -> Option<[[f32; 3]; 3]> {
    let forearm = [wrist[0] - elbow[0], wrist[1] - elbow[1], wrist[2] - elbow[2]];
    let upper = [shoulder[0] - elbow[0], shoulder[1] - elbow[1], shoulder[2] - elbow[2]];
    let (lf, lu) = (dot(forearm, forearm).sqrt(), dot(upper, upper).sqrt());
    if lf.is_nan() || lu.is_nan() || lf <= 1e-6 || lu <= 1e-6 {
        return None;
    }
    let x = forearm.map(|v| v / lf);
    let n = cross(x, upper);
    let ln = dot(n, n).sqrt();
    // |x × upper| = |upper| sin(elbow angle).
    if ln.is_nan() || ln <= min_bend_sin * lu {
        return None;
    }
    let z = n.map(|v| v / ln);
    Some([x, cross(z, x), z])
}

#[inline]
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// A bent arm (shoulder, elbow, wrist) turning frame by frame, the left hand rigid with the
    /// forearm; returns the true normalised skeleton of frame `t`.
    fn arm_at(t: &Topology, frame: usize) -> Vec<f32> {
        arm_with_wrist_bend(t, frame, 0.0)
    }

    /// The same arm with the hand bent `bend_rad` further about the wrist (the hand itself rigid).
    fn arm_with_wrist_bend(t: &Topology, frame: usize, bend_rad: f32) -> Vec<f32> {
        let mut p = vec![0.0f32; t.num_joints() * 3];
        let angle = frame as f32 * 0.05;
        let (c, s) = (angle.cos(), angle.sin());
        let (cb, sb) = (bend_rad.cos(), bend_rad.sin());
        let put = |p: &mut Vec<f32>, name: &str, v: [f32; 3]| {
            let j = t.index_of(name).unwrap();
            p[3 * j..3 * j + 3].copy_from_slice(&[c * v[0] - s * v[2], v[1], s * v[0] + c * v[2]]);
        };
        let wrist = [0.0, 0.0, 250.0];
        let hand = |o: [f32; 3]| [wrist[0] + o[0], wrist[1] + cb * o[1] - sb * o[2], wrist[2] + sb * o[1] + cb * o[2]];
        put(&mut p, "SHOULDER_LEFT", [0.0, -300.0, 0.0]);
        put(&mut p, "ELBOW_LEFT", [0.0, 0.0, 0.0]);
        put(&mut p, "WRIST_LEFT", wrist);
        put(&mut p, "HAND_LEFT", hand([0.0, 40.0, 90.0]));
        put(&mut p, "HANDTIP_LEFT", hand([0.0, 80.0, 190.0]));
        put(&mut p, "THUMB_LEFT", hand([40.0, 20.0, 70.0]));
        p
    }

    const LEFT_HAND: [&str; 3] = ["HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT"];

    /// `truth` with a deterministic, zero-mean jitter of ±30 mm on the left hand's joints.
    fn noisy_hand(t: &Topology, truth: &[f32], frame: usize) -> Vec<f32> {
        let mut fused = truth.to_vec();
        for j in LEFT_HAND.map(|n| t.index_of(n).unwrap()) {
            for a in 0..3 {
                fused[3 * j + a] += 30.0 * ((frame * 7 + j * 3 + a) as f32 * 1.7).sin();
            }
        }
        fused
    }

    /// Distance of joint `j` from the truth (mm).
    fn joint_error(p: &[f32], truth: &[f32], j: usize) -> f32 {
        ((0..3).map(|a| (p[3 * j + a] - truth[3 * j + a]).powi(2)).sum::<f32>()).sqrt()
    }

    /// Summed distance of the left hand's joints from the truth (mm).
    fn hand_error(t: &Topology, p: &[f32], truth: &[f32]) -> f32 {
        LEFT_HAND.iter().map(|n| joint_error(p, truth, t.index_of(n).unwrap())).sum()
    }

    #[test]
    fn an_average_is_a_plain_mean_until_the_time_constant() {
        let mut learned = Learned::default();
        assert!(!learned.any());
        let (values, mut mean) = ([4.0f32, 8.0, 0.0, 12.0], 0.0);
        for v in values {
            mean += learned.next_rate(30.0) * (v - mean);
        }
        assert!(learned.any());
        assert!((mean - 6.0).abs() < 1e-6, "{mean}");
        (0..100).for_each(|_| {
            learned.next_rate(30.0);
        });
        assert_eq!(learned.next_rate(30.0), 1.0 / 30.0);
    }

    #[test]
    fn finds_the_hands_of_both_topologies() {
        let k4 = HandPrior::new(&Topology::k4abt_32(), HandPriorConfig::default());
        assert_eq!(k4.arms.len(), 2);
        assert_eq!(k4.arms[0].hand.len(), 3, "hand, hand tip, thumb");
        let v2 = HandPrior::new(&Topology::kinect_v2_25(), HandPriorConfig::default());
        assert_eq!(v2.arms.iter().map(|a| a.hand.len()).collect::<Vec<_>>(), vec![3, 3]);
    }

    #[test]
    fn a_rigid_hand_is_pulled_back_from_its_noise() {
        let t = Topology::k4abt_32();
        let mut prior = HandPrior::new(&t, HandPriorConfig::default());
        let tip = t.index_of("HANDTIP_LEFT").unwrap();
        let (mut before, mut after) = (0.0, 0.0);
        for frame in 0..300 {
            let truth = arm_at(&t, frame);
            let mut fused = noisy_hand(&t, &truth, frame);
            let noisy = fused.clone();
            // Seen by two views except every fourth frame.
            prior.apply(&mut fused, |_| frame % 4 != 0);
            if frame >= 60 {
                before += joint_error(&noisy, &truth, tip);
                after += joint_error(&fused, &truth, tip);
            }
        }
        assert!(after < 0.7 * before, "prior {after} vs noisy {before}");
        // Reset: nothing learned, so the next frame passes unchanged.
        prior.reset();
        let mut fused = arm_at(&t, 5);
        fused[3 * tip] += 50.0;
        let want = fused.clone();
        prior.apply(&mut fused, |_| true);
        assert_eq!(fused, want);
    }

    #[test]
    fn a_hand_whose_wrist_bends_fast_is_followed_by_its_rigid_shape() {
        // The wrist flicks ±34° every second; the forearm's one-second average lags it, the rigid
        // hand fitted to each frame does not.
        let t = Topology::k4abt_32();
        let run = |config: HandPriorConfig| {
            let mut prior = HandPrior::new(&t, config);
            let (mut noisy_sum, mut fused_sum) = (0.0, 0.0);
            for frame in 0..300 {
                let truth = arm_with_wrist_bend(&t, frame, 0.6 * (frame as f32 * 0.2).sin());
                let mut fused = noisy_hand(&t, &truth, frame);
                let noisy = fused.clone();
                prior.apply(&mut fused, |_| frame % 4 != 0);
                if frame >= 60 {
                    noisy_sum += hand_error(&t, &noisy, &truth);
                    fused_sum += hand_error(&t, &fused, &truth);
                }
            }
            (noisy_sum, fused_sum)
        };
        let (noisy, with_shape) = run(HandPriorConfig::default());
        let (_, forearm_only) = run(HandPriorConfig { shape_weight: 0.0, ..Default::default() });
        let (_, shape_only) = run(HandPriorConfig { weight_seen: 0.0, weight_unseen: 0.0, ..Default::default() });
        // Measured: 0.77, 0.87 and 0.80 of the noisy hand's error.
        assert!(shape_only < 0.8 * noisy, "rigid hand alone {shape_only} vs noisy {noisy}");
        assert!(shape_only < 0.9 * forearm_only, "rigid hand alone {shape_only} vs forearm only {forearm_only}");
        assert!(with_shape < 0.95 * forearm_only, "both {with_shape} vs forearm only {forearm_only}");
    }

    #[test]
    fn a_straight_arm_gets_the_rigid_hand_only_and_nan_is_left_alone() {
        let t = Topology::k4abt_32();
        let learned = |config: HandPriorConfig| {
            let mut prior = HandPrior::new(&t, config);
            for frame in 0..40 {
                prior.apply(&mut arm_at(&t, frame), |_| true);
            }
            prior
        };
        let mut straight = arm_at(&t, 40);
        let (shoulder, wrist) = (t.index_of("SHOULDER_LEFT").unwrap(), t.index_of("WRIST_LEFT").unwrap());
        // The shoulder on the line of the forearm (the elbow is at the origin): no forearm frame.
        for a in 0..3 {
            straight[3 * shoulder + a] = -1.2 * straight[3 * wrist + a];
        }
        let truth = straight.clone();
        let tip = t.index_of("HANDTIP_LEFT").unwrap();
        straight[3 * tip] += 50.0;
        let want = straight.clone();
        let mut forearm_only = straight.clone();
        learned(HandPriorConfig { shape_weight: 0.0, ..Default::default() }).apply(&mut forearm_only, |_| true);
        assert_eq!(forearm_only, want, "no forearm frame, no pull");
        learned(HandPriorConfig::default()).apply(&mut straight, |_| true);
        let moved_back = joint_error(&straight, &truth, tip);
        assert!(moved_back < 0.6 * 50.0, "the shape takes the tip back: {moved_back} of 50 mm");
        let mut lost = arm_at(&t, 41);
        lost[3 * wrist] = f32::NAN;
        let want: Vec<u32> = lost.iter().map(|v| v.to_bits()).collect();
        learned(HandPriorConfig::default()).apply(&mut lost, |_| true);
        assert_eq!(lost.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), want);
        assert!(HandPriorConfig { weight_seen: 1.5, ..Default::default() }.check().is_err());
        assert!(HandPriorConfig { shape_weight: -0.1, ..Default::default() }.check().is_err());
        assert!(HandPriorConfig { time_constant_frames: 0.0, ..Default::default() }.check().is_err());
        assert!(HandPriorConfig::default().check().is_ok());
    }
}
