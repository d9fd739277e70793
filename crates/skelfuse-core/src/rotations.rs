//! Joint rotations from fused joint positions, frame by frame, continuous over time.
//!
//! Positions alone cannot drive an avatar: it needs each bone's rotation, including the twist about
//! the bone. [`RotationSolver`] walks the kinematic tree root first and, per joint `j` with a
//! segment (the bone its rotation follows), finds
//!
//! 1. **swing**: the smallest rotation taking the segment's rest direction, as carried by the
//!    parent's rotation, onto the segment's current direction `a`;
//! 2. **twist** about `a`: the weighted circular mean of the angles that bring each
//!    [`TwistReference`]'s rest vector (carried by the swing) onto its current vector, each weighted
//!    by its conditioning (its component perpendicular to the bone relative to its length, ramped
//!    from [`CONDITIONING_LOW`] to [`CONDITIONING_HIGH`]); a fused K4ABT orientation counts with
//!    [`ORIENTATION_WEIGHT`] when its bone axis agrees with `a` within
//!    [`ORIENTATION_AGREEMENT_DEG`]; whatever weight is missing up to 1 comes from the **previous
//!    frame's rotation** of the joint, so a straight arm or a lost joint keeps its last twist.
//!
//! Joints without a segment (leaves) or with a zero-length one turn with their parent, keeping the
//! previous frame's local rotation. Rotations are **rest-relative** (`G[j]` maps the rest pose onto
//! the current pose, world frame): `G[j] · rest_direction[j] = a` for each joint's own segment.
//!
//! The body model (rest directions, segments, twist references, K4ABT axes) is data: the caller
//! builds a [`RotationModel`] once (the Python package derives it from `skelfuse.export.humanoid`).
//! Arrays are flat row-major f64 slices: positions `[J, 3]` world mm, rotation matrices `[J, 3, 3]`
//! (numpy's layout), batches with the frame axis first.

use nalgebra::{Matrix3, Vector3};
use thiserror::Error;

/// A twist reference with a conditioning below this counts for nothing (≈ 6° off the bone).
pub const CONDITIONING_LOW: f64 = 0.10;
/// A twist reference with a conditioning above this counts fully (0.35 ≈ 20° of elbow/knee bend).
pub const CONDITIONING_HIGH: f64 = 0.35;
/// Weight of a fused K4ABT orientation's twist relative to a fully conditioned position reference.
pub const ORIENTATION_WEIGHT: f64 = 1.0;
/// An orientation is used only if its bone axis is within this angle (deg) of the fused bone: a
/// tracker seen from behind reports mirrored orientations.
pub const ORIENTATION_AGREEMENT_DEG: f64 = 45.0;
/// Below this sine the two directions of a swing are parallel (or opposite).
pub const PARALLEL_SINE: f64 = 1e-9;
/// A segment shorter than this (mm) has no direction: the joint turns with its parent.
pub const MIN_SEGMENT_MM: f64 = 1e-6;
/// Vectors shorter than this (after projection on the plane perpendicular to the bone) give no angle.
const MIN_PERPENDICULAR: f64 = 1e-9;
/// The previous frame's rotation gives its own twist only when its zero-twist vector is at least
/// this far off the new bone (else the stored twist angle is used).
const MIN_PREVIOUS_CONDITIONING: f64 = 1e-3;
/// A segment whose rest direction is within acos(0.7) ≈ 46° of up measures its twist against the
/// back direction instead of up.
const VERTICAL_COS: f64 = 0.7;

/// Why a model or a frame was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RotationError {
    /// A slice of the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    Shape {
        /// Which input.
        what: &'static str,
        /// Values expected.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// Positions that are not finite.
    #[error("positions must be finite (fill missing joints first: fill_missing); joint {joint} is {value:?}{frame}")]
    NotFinite {
        /// The first bad joint.
        joint: usize,
        /// Its position (mm).
        value: [f64; 3],
        /// `""`, or `" in frame T"` for a sequence.
        frame: String,
    },
    /// A model that cannot be used (indices out of range, not a tree, non-unit directions).
    #[error("rotation model: {0}")]
    Model(String),
}

/// The vector of joint positions a twist reference measures (mm, world).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TwistVector {
    /// `p[head] − p[tail]`; conditioning relative to its own length.
    Difference {
        /// Joint the vector points to.
        head: usize,
        /// Joint the vector starts from.
        tail: usize,
    },
    /// The bend-plane normal `(p[b] − p[a]) × (p[d] − p[c])` of `[a, b, c, d]`; conditioning
    /// relative to `|p[b] − p[a]| · |p[d] − p[c]|` (the sine of the bend).
    BendNormal([usize; 4]),
}

/// One reference for the twist of `joint`: what it measures and the direction (unit, world) that
/// vector has in the rest pose.
#[derive(Debug, Clone, PartialEq)]
pub struct TwistReference {
    /// The joint whose twist it fixes.
    pub joint: usize,
    /// The measured vector.
    pub vector: TwistVector,
    /// Its direction in the rest pose (unit, world).
    pub rest_in_world: Vector3<f64>,
}

/// The bone a joint's rotation follows: from joint `from` to joint `to`, with its rest direction.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Start joint (usually the joint itself).
    pub from: usize,
    /// End joint (usually its first child).
    pub to: usize,
    /// Direction `from → to` in the rest pose (unit, world).
    pub rest_direction_in_world: Vector3<f64>,
}

/// The body model of a solver, in world axes. `J` = `parents.len()`.
#[derive(Debug, Clone, PartialEq)]
pub struct RotationModel {
    /// `[J]`: each joint's parent (`None` for the root).
    pub parents: Vec<Option<usize>>,
    /// `[J]`: each joint's segment, `None` for leaves.
    pub segments: Vec<Option<Segment>>,
    /// Twist references, any order; a joint's are used in the order given.
    pub references: Vec<TwistReference>,
    /// `[J]` each joint's K4ABT axes (columns x, y, z) in the rest pose, world; `None` when the
    /// topology has no K4ABT orientations (then orientations given to the solver are ignored).
    pub k4abt_rest_in_world: Option<Vec<Matrix3<f64>>>,
    /// The world's up (unit).
    pub up_in_world: Vector3<f64>,
    /// The rest pose's back direction (unit, horizontal): the twist zero of vertical segments.
    pub back_in_world: Vector3<f64>,
}

/// Fused K4ABT orientations of one frame: `rotations_in_world` `[J, 3, 3]` row-major (each joint's
/// axes as columns, world) and `present` `[J]` (which joints have one).
#[derive(Debug, Clone, Copy)]
pub struct Orientations<'a> {
    /// `[J, 3, 3]` row-major world rotation matrices (read only where `present`).
    pub rotations_in_world: &'a [f64],
    /// `[J]`: the joints that have an orientation.
    pub present: &'a [bool],
}

/// Per-joint set-up the frame loop reads.
#[derive(Debug, Clone)]
struct Joint {
    parent: Option<usize>,
    segment: Option<Segment>,
    references: Vec<(TwistVector, Vector3<f64>)>,
    /// Unit, perpendicular to the rest direction: the vector whose turn about the bone is the twist
    /// compared with orientations and the previous frame. Zero for joints without a segment.
    twist_zero_in_world: Vector3<f64>,
    /// Transposed K4ABT rest axes (observed rest-relative rotation = orientation · this).
    k4abt_rest_transposed: Option<Matrix3<f64>>,
}

/// Rest-relative joint rotations, frame by frame, with the state that keeps them continuous. One
/// solver per person; [`RotationSolver::reset`] when the track is lost.
#[derive(Debug, Clone)]
pub struct RotationSolver {
    joints: Vec<Joint>,
    /// Root first: every joint after its parent.
    order: Vec<usize>,
    current: Vec<Matrix3<f64>>,
    previous: Vec<Matrix3<f64>>,
    has_previous: bool,
    previous_twist_rad: Vec<f64>,
}

fn model_error(message: String) -> RotationError {
    RotationError::Model(message)
}

fn check_unit(what: &str, v: &Vector3<f64>) -> Result<(), RotationError> {
    if v.iter().all(|c| c.is_finite()) && (v.norm() - 1.0).abs() < 1e-6 {
        Ok(())
    } else {
        Err(model_error(format!("{what} must be a unit vector, got {:?}", [v.x, v.y, v.z])))
    }
}

/// Joints root first (breadth first, children in index order); an error if some joint cannot be
/// reached from a root (a cycle).
fn root_first(parents: &[Option<usize>]) -> Result<Vec<usize>, RotationError> {
    let mut order: Vec<usize> = (0..parents.len()).filter(|&j| parents[j].is_none()).collect();
    let mut next = 0;
    while next < order.len() {
        let j = order[next];
        order.extend((0..parents.len()).filter(|&c| parents[c] == Some(j)));
        next += 1;
    }
    if order.len() != parents.len() {
        return Err(model_error("parents do not form one tree".into()));
    }
    Ok(order)
}

impl RotationSolver {
    /// A solver for `model`, checked: indices in range, one tree, unit directions.
    pub fn new(model: RotationModel) -> Result<Self, RotationError> {
        let n = model.parents.len();
        let in_range = |what: &str, j: usize| {
            if j < n {
                Ok(())
            } else {
                Err(model_error(format!("{what}: joint {j} out of range (J = {n})")))
            }
        };
        for p in model.parents.iter().flatten() {
            in_range("parents", *p)?;
        }
        let order = root_first(&model.parents)?;
        if model.segments.len() != n {
            return Err(model_error(format!("segments: expected {n}, got {}", model.segments.len())));
        }
        check_unit("up", &model.up_in_world)?;
        check_unit("back", &model.back_in_world)?;
        if model.up_in_world.dot(&model.back_in_world).abs() > 1e-6 {
            return Err(model_error("back must be perpendicular to up".into()));
        }
        let k4abt = match &model.k4abt_rest_in_world {
            Some(axes) if axes.len() != n => {
                return Err(model_error(format!("k4abt_rest: expected {n} matrices, got {}", axes.len())))
            }
            other => other.as_ref(),
        };
        let mut joints = Vec::with_capacity(n);
        for (j, (parent, segment)) in model.parents.iter().zip(&model.segments).enumerate() {
            let mut twist_zero = Vector3::zeros();
            if let Some(s) = segment {
                in_range("segments", s.from)?;
                in_range("segments", s.to)?;
                check_unit(&format!("rest direction of joint {j}"), &s.rest_direction_in_world)?;
                let d = s.rest_direction_in_world;
                let helper = if d.dot(&model.up_in_world).abs() > VERTICAL_COS { model.back_in_world } else { model.up_in_world };
                let v = helper - helper.dot(&d) * d;
                twist_zero = v / v.norm();
            }
            joints.push(Joint {
                parent: *parent,
                segment: segment.clone(),
                references: Vec::new(),
                twist_zero_in_world: twist_zero,
                k4abt_rest_transposed: k4abt.map(|axes| axes[j].transpose()),
            });
        }
        for r in &model.references {
            in_range("references", r.joint)?;
            match r.vector {
                TwistVector::Difference { head, tail } => {
                    in_range("references", head)?;
                    in_range("references", tail)?;
                }
                TwistVector::BendNormal(idx) => {
                    for i in idx {
                        in_range("references", i)?;
                    }
                }
            }
            check_unit(&format!("rest vector of a reference of joint {}", r.joint), &r.rest_in_world)?;
            joints[r.joint].references.push((r.vector, r.rest_in_world));
        }
        Ok(Self {
            joints,
            order,
            current: vec![Matrix3::identity(); n],
            previous: vec![Matrix3::identity(); n],
            has_previous: false,
            previous_twist_rad: vec![0.0; n],
        })
    }

    /// Number of joints J.
    pub fn num_joints(&self) -> usize {
        self.joints.len()
    }

    /// Forget the previous frame (its rotations and twists).
    pub fn reset(&mut self) {
        self.has_previous = false;
        self.previous_twist_rad.iter_mut().for_each(|t| *t = 0.0);
    }

    /// Solve one frame: `positions_mm` `[J, 3]` world mm (finite), optional fused orientations,
    /// into `rotations_out` `[J, 3, 3]` row-major rest-relative rotations (world).
    pub fn solve_frame(
        &mut self,
        positions_mm: &[f64],
        orientations: Option<Orientations<'_>>,
        rotations_out: &mut [f64],
    ) -> Result<(), RotationError> {
        self.check(1, positions_mm, orientations, rotations_out, false)?;
        self.solve_into(positions_mm, orientations, rotations_out);
        Ok(())
    }

    /// Solve `T` frames in order (the state carries over): `positions_mm` `[T, J, 3]`, optional
    /// orientations `[T, J, 3, 3]` with `present` `[T, J]`, into `rotations_out` `[T, J, 3, 3]`.
    /// Every frame is checked before any is solved, so a refused sequence leaves the state alone.
    pub fn solve_sequence(
        &mut self,
        positions_mm: &[f64],
        orientations: Option<Orientations<'_>>,
        rotations_out: &mut [f64],
    ) -> Result<(), RotationError> {
        let n = self.joints.len();
        let frames = if n == 0 { 0 } else { positions_mm.len() / (3 * n) };
        self.check(frames, positions_mm, orientations, rotations_out, true)?;
        for t in 0..frames {
            let frame_orientations = orientations.map(|o| Orientations {
                rotations_in_world: &o.rotations_in_world[9 * n * t..9 * n * (t + 1)],
                present: &o.present[n * t..n * (t + 1)],
            });
            let out = &mut rotations_out[9 * n * t..9 * n * (t + 1)];
            self.solve_into(&positions_mm[3 * n * t..3 * n * (t + 1)], frame_orientations, out);
        }
        Ok(())
    }

    /// The lengths of `frames` frames' inputs and output, and finite positions (errors name the
    /// frame when `sequence`).
    fn check(
        &self,
        frames: usize,
        positions_mm: &[f64],
        orientations: Option<Orientations<'_>>,
        rotations_out: &[f64],
        sequence: bool,
    ) -> Result<(), RotationError> {
        let n = self.joints.len();
        check_len("positions_mm", positions_mm.len(), 3 * n * frames)?;
        check_len("rotations_out", rotations_out.len(), 9 * n * frames)?;
        if let Some(o) = orientations {
            check_len("orientations", o.rotations_in_world.len(), 9 * n * frames)?;
            check_len("has_orientation", o.present.len(), n * frames)?;
        }
        for (t, frame) in positions_mm.chunks_exact(3 * n.max(1)).enumerate() {
            check_finite(frame, &if sequence { format!(" in frame {t}") } else { String::new() })?;
        }
        Ok(())
    }

    /// One checked frame: solve it and write `self.previous` into `rotations_out` `[J, 3, 3]`.
    fn solve_into(&mut self, positions_mm: &[f64], orientations: Option<Orientations<'_>>, rotations_out: &mut [f64]) {
        self.solve(positions_mm, orientations);
        for (m, out) in self.previous.iter().zip(rotations_out.chunks_exact_mut(9)) {
            for r in 0..3 {
                for c in 0..3 {
                    out[3 * r + c] = m[(r, c)];
                }
            }
        }
    }

    /// The frame loop; leaves the result in `self.previous`.
    fn solve(&mut self, p: &[f64], orientations: Option<Orientations<'_>>) {
        let at = |j: usize| Vector3::new(p[3 * j], p[3 * j + 1], p[3 * j + 2]);
        for &j in &self.order {
            let joint = &self.joints[j];
            let base = joint.parent.map_or_else(Matrix3::identity, |k| self.current[k]);
            let bone = joint.segment.as_ref().map(|s| (s, at(s.to) - at(s.from)));
            let Some((segment, bone)) = bone.filter(|(_, b)| b.norm() >= MIN_SEGMENT_MM) else {
                // A leaf (or a zero-length segment) turns with its parent, keeping its last local rotation.
                self.current[j] = match joint.parent {
                    Some(k) if self.has_previous => base * (self.previous[k].transpose() * self.previous[j]),
                    _ => base,
                };
                continue;
            };
            let a = bone / bone.norm();
            let swung = minimal_rotation(&(base * segment.rest_direction_in_world), &a) * base;
            let twist = self.twist(j, p, &a, &swung, orientations);
            self.current[j] = axis_angle(&a, twist) * swung;
            self.previous_twist_rad[j] = twist;
        }
        std::mem::swap(&mut self.current, &mut self.previous);
        self.has_previous = true;
    }

    /// Twist angle (rad) about the unit bone `a` of joint `j` after the swing `swung`.
    fn twist(&self, j: usize, p: &[f64], a: &Vector3<f64>, swung: &Matrix3<f64>, orientations: Option<Orientations<'_>>) -> f64 {
        let at = |j: usize| Vector3::new(p[3 * j], p[3 * j + 1], p[3 * j + 2]);
        let joint = &self.joints[j];
        let (mut sin_sum, mut cos_sum, mut weight_sum) = (0.0, 0.0, 0.0);
        for (vector, rest) in &joint.references {
            let (v, scale) = match *vector {
                TwistVector::Difference { head, tail } => {
                    let v = at(head) - at(tail);
                    (v, v.norm())
                }
                TwistVector::BendNormal([i0, i1, i2, i3]) => {
                    let (u1, u2) = (at(i1) - at(i0), at(i3) - at(i2));
                    (u1.cross(&u2), u1.norm() * u2.norm())
                }
            };
            let (angle, conditioning) = angle_about(a, &(swung * rest), &v, scale);
            let weight = ((conditioning - CONDITIONING_LOW) / (CONDITIONING_HIGH - CONDITIONING_LOW)).clamp(0.0, 1.0);
            sin_sum += weight * angle.sin();
            cos_sum += weight * angle.cos();
            weight_sum += weight;
        }
        if let (Some(o), Some(rest_t)) = (orientations, joint.k4abt_rest_transposed) {
            if o.present[j] {
                let observed = Matrix3::from_row_slice(&o.rotations_in_world[9 * j..9 * j + 9]) * rest_t;
                let rest_direction = joint.segment.as_ref().map_or_else(Vector3::zeros, |s| s.rest_direction_in_world);
                let agreement = (observed * rest_direction).dot(a).clamp(-1.0, 1.0).acos().to_degrees();
                if agreement < ORIENTATION_AGREEMENT_DEG {
                    let zero = joint.twist_zero_in_world;
                    let (angle, _) = angle_about(a, &(swung * zero), &(observed * zero), 1.0);
                    sin_sum += ORIENTATION_WEIGHT * angle.sin();
                    cos_sum += ORIENTATION_WEIGHT * angle.cos();
                    weight_sum += ORIENTATION_WEIGHT;
                }
            }
        }
        let previous_weight = if self.has_previous { (1.0 - weight_sum).max(0.0) } else { 0.0 };
        if previous_weight > 0.0 {
            // The previous twist is relative to the previous swing; re-express it for this one.
            let zero = joint.twist_zero_in_world;
            let (angle, conditioning) = angle_about(a, &(swung * zero), &(self.previous[j] * zero), 1.0);
            let previous = if conditioning > MIN_PREVIOUS_CONDITIONING { angle } else { self.previous_twist_rad[j] };
            sin_sum += previous_weight * previous.sin();
            cos_sum += previous_weight * previous.cos();
        }
        if sin_sum != 0.0 || cos_sum != 0.0 {
            sin_sum.atan2(cos_sum)
        } else {
            0.0
        }
    }
}

fn check_len(what: &'static str, got: usize, expected: usize) -> Result<(), RotationError> {
    if got == expected {
        Ok(())
    } else {
        Err(RotationError::Shape { what, expected, got })
    }
}

fn check_finite(positions_mm: &[f64], frame: &str) -> Result<(), RotationError> {
    match positions_mm.chunks_exact(3).position(|v| !v.iter().all(|c| c.is_finite())) {
        None => Ok(()),
        Some(joint) => {
            let v = &positions_mm[3 * joint..3 * joint + 3];
            Err(RotationError::NotFinite { joint, value: [v[0], v[1], v[2]], frame: frame.to_string() })
        }
    }
}

/// Signed angle (rad) about the unit `axis` from `start` to `target` (both projected on the plane
/// perpendicular to it), and the conditioning `|target⊥| / scale`; `(0, 0)` when either projection
/// vanishes or `scale ≤ 0`.
fn angle_about(axis: &Vector3<f64>, start: &Vector3<f64>, target: &Vector3<f64>, scale: f64) -> (f64, f64) {
    let s = start - start.dot(axis) * axis;
    let t = target - target.dot(axis) * axis;
    let nt = t.norm();
    if scale <= 0.0 || nt < MIN_PERPENDICULAR || s.norm() < MIN_PERPENDICULAR {
        return (0.0, 0.0);
    }
    (s.cross(&t).dot(axis).atan2(s.dot(&t)), nt / scale)
}

/// Rotation by `angle_rad` about the unit `axis` (right-handed, Rodrigues).
pub fn axis_angle(axis: &Vector3<f64>, angle_rad: f64) -> Matrix3<f64> {
    let k = axis.cross_matrix();
    Matrix3::identity() + angle_rad.sin() * k + (1.0 - angle_rad.cos()) * (k * k)
}

/// The smallest rotation taking unit `from` onto unit `to` (a swing); opposite vectors turn by 180°
/// about an axis perpendicular to `from`.
pub fn minimal_rotation(from: &Vector3<f64>, to: &Vector3<f64>) -> Matrix3<f64> {
    let axis = from.cross(to);
    let (s, c) = (axis.norm(), from.dot(to));
    if s < PARALLEL_SINE {
        if c > 0.0 {
            return Matrix3::identity();
        }
        let helper = if from.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let perpendicular = from.cross(&helper);
        return axis_angle(&(perpendicular / perpendicular.norm()), std::f64::consts::PI);
    }
    axis_angle(&(axis / s), s.atan2(c))
}

#[cfg(test)]
#[path = "rotations_tests.rs"]
mod tests;
