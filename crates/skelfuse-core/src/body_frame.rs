//! The body-centred frame of a geometry-free network: its input turned into the body's own
//! orientation, so the same model serves a rig whose world frame (and cameras) it never saw.
//!
//! The network's input views are normalised ([`crate::features`]): root at the origin, every bone at
//! its reference length, **world** orientation. The world is the rig's (its first camera's depth
//! frame, or the floor the calibration found), so a network trained on one rig sees the people of
//! another turned by tens of degrees, and learns the rig: on the shared real rigs (87° apart) a
//! world-frame network was 150–300 mm off the body. A model whose `input_frame` is
//! [`BODY_FRAME`] instead sees every frame turned into the body's frame:
//!
//! - **z** (up the spine): towards the level-weighted mean, over the views, of the midline joints
//!   (those that are their own twin, [`Topology::twins`], the root excepted: for `k4abt_32` the
//!   spine, neck, head and nose), relative to the root;
//! - **x** (the body's left): the level-weighted mean over the views of `left − right` for the
//!   left/right pairs whose parents are midline joints or the root (`k4abt_32`: hips, clavicles,
//!   eyes, ears), made orthogonal to z;
//! - **y** = z × x (towards the back).
//!
//! Each joint's weight is its level in the input (`c`, 0 where the view does not have it); a pair's
//! the lower of its two. Where the frame is undefined (no midline joint or no pair in any view, or
//! the two axes parallel) the rotation is the identity. The network's output (the normalised
//! skeleton or its correction, in the body frame) is turned back into the world before the offset
//! is added; the offsets ([`crate::offset`]) are computed in the world as before (they turn with
//! their input, so this is the same). The rotation costs ~0.2 µs per frame for 2 cameras.

use crate::features::VALUES_PER_JOINT;
use crate::topology::Topology;

/// The model file's `input_frame` for a network fed in the body frame (geometry-free).
pub const BODY_FRAME: &str = "body_v1";
/// The model file's `input_frame` for a network fed in the world's orientation (the default).
pub const WORLD_FRAME: &str = "world";

/// Which joints span a topology's body frame (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BodyFrameJoints {
    /// The midline joints whose mean direction from the root is up.
    pub up: Vec<usize>,
    /// The left joint of each pair (entry i pairs with `right[i]`).
    pub left: Vec<usize>,
    /// The right joint of each pair.
    pub right: Vec<usize>,
}

impl BodyFrameJoints {
    /// The body frame's joints of `topology`; `Err(what is missing)` for a topology with no midline
    /// joint besides the root or no left/right pair hanging from the midline.
    pub fn of(topology: &Topology) -> Result<Self, String> {
        let (twins, parents, names) = (topology.twins(), topology.parents(), topology.names());
        let midline = |j: usize| twins[j] == j;
        let up: Vec<usize> = (0..topology.num_joints()).filter(|&j| midline(j) && j != topology.root()).collect();
        let (mut left, mut right) = (Vec::new(), Vec::new());
        for (j, &twin) in twins.iter().enumerate() {
            let from_midline = |k: usize| parents[k] >= 0 && midline(parents[k] as usize);
            if twin != j && names[j].to_ascii_lowercase().contains("left") && from_midline(j) && from_midline(twin) {
                left.push(j);
                right.push(twin);
            }
        }
        if up.is_empty() || left.is_empty() {
            return Err(format!(
                "topology {} has {} midline joint(s) besides the root and {} left/right pair(s) hanging from the midline; a body frame needs at least one of each (names with LEFT/RIGHT mark the pairs)",
                topology.name(),
                up.len(),
                left.len()
            ));
        }
        Ok(Self { up, left, right })
    }

    /// `Err(what was expected)` unless every index is below `joints` and there are as many left as
    /// right joints, at least one each, and at least one up joint.
    pub fn check(&self, joints: usize) -> Result<(), String> {
        let all = self.up.iter().chain(&self.left).chain(&self.right);
        if self.up.is_empty() || self.left.is_empty() || self.left.len() != self.right.len() || all.clone().any(|&j| j >= joints) {
            return Err(format!(
                "at least one up joint and as many left as right joints (at least one), every index < {joints}; got up {:?}, left {:?}, right {:?}",
                self.up, self.left, self.right
            ));
        }
        Ok(())
    }

    /// The rotation `body_from_world` (row-major 3×3; its rows are the body's x, y, z axes in the
    /// world) of one frame's input `[K*J*4]` ([`crate::features`] layout) for `joints` joints.
    pub fn body_from_world(&self, input: &[f32], joints: usize) -> [f32; 9] {
        let view_width = joints * VALUES_PER_JOINT;
        let (mut up, mut lateral) = ([0.0f32; 3], [0.0f32; 3]);
        for view in input.chunks_exact(view_width) {
            let value = |j: usize| &view[j * VALUES_PER_JOINT..(j + 1) * VALUES_PER_JOINT];
            for &j in &self.up {
                let v = value(j);
                for a in 0..3 {
                    up[a] += v[3] * v[a];
                }
            }
            for (&l, &r) in self.left.iter().zip(&self.right) {
                let (vl, vr) = (value(l), value(r));
                let w = vl[3].min(vr[3]);
                for a in 0..3 {
                    lateral[a] += w * (vl[a] - vr[a]);
                }
            }
        }
        let z = match unit(up) {
            Some(z) => z,
            None => return IDENTITY,
        };
        let along = dot(lateral, z);
        let x = match unit([0, 1, 2].map(|a| lateral[a] - along * z[a])) {
            Some(x) => x,
            None => return IDENTITY,
        };
        let y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]];
        [x[0], x[1], x[2], y[0], y[1], y[2], z[0], z[1], z[2]]
    }
}

/// The identity rotation, row-major.
pub const IDENTITY: [f32; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

/// Turn every `[x, y, z, c]` of an input `[K*J*4]` by `rotation` (row-major 3×3) into `out`; `c` is copied.
pub fn rotate_input(rotation: &[f32; 9], input: &[f32], out: &mut [f32]) {
    let (values, _) = input.as_chunks::<VALUES_PER_JOINT>();
    let (outs, _) = out.as_chunks_mut::<VALUES_PER_JOINT>();
    for (o, v) in outs.iter_mut().zip(values) {
        let p = apply(rotation, [v[0], v[1], v[2]]);
        *o = [p[0], p[1], p[2], v[3]];
    }
}

/// Turn every point of `points` `[.. * 3]` by the transpose of `rotation` (body → world for a
/// `body_from_world`), in place.
pub fn rotate_points_back(rotation: &[f32; 9], points: &mut [f32]) {
    let r = rotation;
    let transposed = [r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]];
    let (points, _) = points.as_chunks_mut::<3>();
    for p in points {
        *p = apply(&transposed, *p);
    }
}

fn apply(r: &[f32; 9], p: [f32; 3]) -> [f32; 3] {
    [r[0] * p[0] + r[1] * p[1] + r[2] * p[2], r[3] * p[0] + r[4] * p[1] + r[5] * p[2], r[6] * p[0] + r[7] * p[1] + r[8] * p[2]]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `v / |v|`, or None for a (nearly) zero or non-finite vector.
fn unit(v: [f32; 3]) -> Option<[f32; 3]> {
    let n = dot(v, v).sqrt();
    (n.is_finite() && n > 1e-3).then(|| v.map(|c| c / n))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use crate::features::write_input;
    use crate::normalize::normalize_into;

    /// A standing k4abt_32 skeleton in normalised space (the reference pose of the topology's
    /// lengths: every bone along its parent's direction is not a body; use a made-up upright one).
    fn upright(t: &Topology) -> Vec<f32> {
        let names = t.names();
        let mut world = vec![0.0f32; t.num_joints() * 3];
        for (j, name) in names.iter().enumerate() {
            let n = name.to_ascii_lowercase();
            let side = if n.contains("left") { 1.0 } else if n.contains("right") { -1.0 } else { 0.0 };
            let height = if n.contains("hip") || n.contains("knee") || n.contains("ankle") || n.contains("foot") {
                -100.0 * (1 + ["hip", "knee", "ankle", "foot"].iter().position(|k| n.contains(k)).unwrap()) as f32
            } else {
                50.0 * (j as f32 + 1.0)
            };
            world[3 * j..3 * j + 3].copy_from_slice(&[side * (150.0 + 10.0 * j as f32), height, 5.0 * j as f32]);
        }
        let mut out = vec![0.0; world.len()];
        normalize_into(t, &world, t.reference_bone_lengths_mm(), &mut out);
        out
    }

    fn input_of(t: &Topology, views: &[Vec<f32>]) -> Vec<f32> {
        let normalized: Vec<f32> = views.concat();
        let levels = vec![2u8; views.len() * t.num_joints()];
        let mut input = vec![0.0; normalized.len() / 3 * 4];
        write_input(&normalized, &levels, &mut input);
        input
    }

    fn turn(r: &[f32; 9], points: &[f32]) -> Vec<f32> {
        points.chunks_exact(3).flat_map(|p| apply(r, [p[0], p[1], p[2]])).collect()
    }

    fn rotation_about(axis: [f32; 3], angle: f32) -> [f32; 9] {
        let [x, y, z] = unit(axis).unwrap();
        let (s, c) = angle.sin_cos();
        let t = 1.0 - c;
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y, t * x * y + s * z, t * y * y + c, t * y * z - s * x, t * x * z - s * y, t * y * z + s * x, t * z * z + c]
    }

    #[test]
    fn both_kinect_topologies_have_a_body_frame() {
        for t in [Topology::k4abt_32(), Topology::kinect_v2_25()] {
            let f = BodyFrameJoints::of(&t).unwrap();
            f.check(t.num_joints()).unwrap();
            let names: Vec<&str> = f.left.iter().map(|&j| t.names()[j].as_str()).collect();
            assert!(names.iter().any(|n| n.to_ascii_lowercase().contains("hip")), "{names:?}");
            assert!(f.up.iter().all(|&j| t.twins()[j] == j && j != t.root()));
        }
    }

    #[test]
    fn the_body_frame_turns_with_the_body() {
        // body_from_world(R · views) · R = body_from_world(views): the turned input is the same
        // whatever way the world is turned.
        let t = Topology::k4abt_32();
        let f = BodyFrameJoints::of(&t).unwrap();
        let a = upright(&t);
        let b: Vec<f32> = a.iter().enumerate().map(|(i, v)| v + (i % 7) as f32 - 3.0).collect();
        let base = input_of(&t, &[a.clone(), b.clone()]);
        let r0 = f.body_from_world(&base, t.num_joints());
        let mut in_body = vec![0.0; base.len()];
        rotate_input(&r0, &base, &mut in_body);
        for (axis, angle) in [([0.0, 1.0, 0.0], 1.5), ([1.0, 2.0, -0.5], 2.7), ([0.3, -1.0, 4.0], -0.9)] {
            let r = rotation_about(axis, angle);
            let turned = input_of(&t, &[turn(&r, &a), turn(&r, &b)]);
            let rt = f.body_from_world(&turned, t.num_joints());
            let mut turned_in_body = vec![0.0; base.len()];
            rotate_input(&rt, &turned, &mut turned_in_body);
            for (x, y) in in_body.iter().zip(&turned_in_body) {
                assert!((x - y).abs() < 1e-2, "{x} vs {y}");
            }
        }
        // Orthonormal, and back is the inverse.
        let mut p = a.clone();
        let mut q = turn(&r0, &p);
        rotate_points_back(&r0, &mut q);
        for (x, y) in p.iter_mut().zip(&q) {
            assert!((*x - y).abs() < 1e-2);
        }
    }

    #[test]
    fn no_body_is_the_identity() {
        let t = Topology::k4abt_32();
        let f = BodyFrameJoints::of(&t).unwrap();
        let empty = vec![0.0; 2 * t.num_joints() * 4];
        assert_eq!(f.body_from_world(&empty, t.num_joints()), IDENTITY);
        let bad = BodyFrameJoints { up: vec![], left: vec![1], right: vec![2] };
        assert!(bad.check(32).is_err());
        assert!(BodyFrameJoints { up: vec![3], left: vec![40], right: vec![2] }.check(32).is_err());
    }
}
