//! The per-tick numbers of associating bodies with people: how far each body seen by a camera is
//! from each tracked skeleton, which bodies of different cameras are one new person, and how big a
//! body is (the signature that re-identifies a person coming back).
//!
//! The tracker's bookkeeping (ids, confirmation, re-identification, ageing) lives in Python
//! (`skelfuse.net.association`); this module does the work that runs for every body every tick.
//!
//! Bodies are given as [`Bodies`]: joints `[N, J, 3]` in the world frame (mm) and SDK confidence
//! levels `[N, J]`, flat and row-major. Skeletons are `[P, J, 3]` world mm, finite. Distances and
//! sizes are computed in `f64`. A mirror permutation `[J]` gives each joint's left/right
//! counterpart (itself for centre joints).

pub mod assignment;

use thiserror::Error;

pub use assignment::{gated_assignment, gated_assignment_per_group, linear_sum_assignment, Pair};

/// Confidence level from which a joint counts as observed for distances (LOW = predicted, still
/// near the body).
pub const DISTANCE_LEVEL: u8 = crate::levels::LOW;
/// Confidence level from which a bone's length is trusted for the size (MEDIUM = seen).
pub const MEASURED_LEVEL: u8 = crate::levels::OBSERVED;
/// Bones shorter than this (mm, reference) are left out of the size: hands and face are noisy.
pub const SIZE_MIN_BONE_MM: f64 = 80.0;
/// Fewest measured long bones for a size: with fewer the median is one or two noisy bones.
pub const SIZE_MIN_BONES: usize = 4;

/// Errors of the association's inputs.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum AssociationError {
    /// An array with the wrong number of values.
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        /// Which input.
        what: &'static str,
        /// Values expected (from the other inputs' shapes).
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// Bodies without joints.
    #[error("bodies need at least one joint, got J = 0")]
    NoJoints,
    /// An index (mirror entry, bone end) that is not a joint.
    #[error("{what}[{position}] = {index}: expected a joint index below {num_joints}")]
    JointIndex {
        /// Which input.
        what: &'static str,
        /// Where in it (the bone for `bones`).
        position: usize,
        /// The index given.
        index: usize,
        /// Joints of the topology.
        num_joints: usize,
    },
    /// A mirror that maps two joints onto one (it must be a permutation of the joints).
    #[error("mirror: joint {joint} is the mirror image of both joint {first} and joint {second}; expected a permutation")]
    NotAPermutation {
        /// The joint given twice.
        joint: usize,
        /// The first joint mapped onto it.
        first: usize,
        /// The second joint mapped onto it.
        second: usize,
    },
    /// A cost that must be finite is not.
    #[error("cost[{row}, {col}] is {value}: every entry must be finite (forbid pairs with gated_assignment)")]
    NotFinite {
        /// Row of the entry.
        row: usize,
        /// Column of the entry.
        col: usize,
        /// The entry.
        value: f64,
    },
}

/// The bodies of one tick, borrowed: `joints_in_world` `[N, J, 3]` mm, `confidence` `[N, J]`.
#[derive(Debug, Clone, Copy)]
pub struct Bodies<'a> {
    joints_in_world: &'a [f64],
    confidence: &'a [u8],
    num_joints: usize,
}

impl<'a> Bodies<'a> {
    /// Check that both arrays hold the same N bodies of `num_joints` joints.
    pub fn new(joints_in_world: &'a [f64], confidence: &'a [u8], num_joints: usize) -> Result<Self, AssociationError> {
        if num_joints == 0 {
            return Err(AssociationError::NoJoints);
        }
        let n = confidence.len() / num_joints;
        if confidence.len() != n * num_joints {
            return Err(AssociationError::Length { what: "confidence", expected: n * num_joints, got: confidence.len() });
        }
        if joints_in_world.len() != n * num_joints * 3 {
            return Err(AssociationError::Length { what: "joints_in_world", expected: n * num_joints * 3, got: joints_in_world.len() });
        }
        Ok(Self { joints_in_world, confidence, num_joints })
    }

    /// Number of bodies N.
    pub fn len(&self) -> usize {
        self.confidence.len() / self.num_joints
    }

    /// Whether there are no bodies.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Joints per body J.
    pub fn num_joints(&self) -> usize {
        self.num_joints
    }

    fn joints(&self, body: usize) -> &'a [f64] {
        &self.joints_in_world[body * self.num_joints * 3..(body + 1) * self.num_joints * 3]
    }

    fn levels(&self, body: usize) -> &'a [u8] {
        &self.confidence[body * self.num_joints..(body + 1) * self.num_joints]
    }
}

/// `[N, P]` row-major: the mean distance (mm) of each body's observed joints (confidence ≥
/// [`DISTANCE_LEVEL`]; all joints when a body has none) to each skeleton `[P, J, 3]`.
///
/// With `mirror` each entry is the smaller of the body's and its left/right mirror image's
/// distance: a tracker that swaps sides (a person seen from behind) still sees the same person.
pub fn distance_matrix_mm(bodies: &Bodies<'_>, skeletons_in_world: &[f64], mirror: Option<&[usize]>) -> Result<Vec<f64>, AssociationError> {
    let j = bodies.num_joints();
    let people = skeletons_in_world.len() / (3 * j);
    if skeletons_in_world.len() != people * 3 * j {
        return Err(AssociationError::Length { what: "skeletons_in_world", expected: people * 3 * j, got: skeletons_in_world.len() });
    }
    if let Some(m) = mirror {
        check_mirror(m, j)?;
    }
    let mut out = Vec::with_capacity(bodies.len() * people);
    let mut seen = vec![false; j];
    for b in 0..bodies.len() {
        let levels = bodies.levels(b);
        let any_seen = levels.iter().any(|&c| c >= DISTANCE_LEVEL);
        for (s, &c) in seen.iter_mut().zip(levels) {
            *s = !any_seen || c >= DISTANCE_LEVEL;
        }
        let joints = bodies.joints(b);
        for skeleton in skeletons_in_world.chunks_exact(3 * j) {
            let mut d = mean_distance_mm(joints, &seen, skeleton, |i| i);
            if let Some(m) = mirror {
                d = d.min(mean_distance_mm(joints, &seen, skeleton, |i| m[i]));
            }
            out.push(d);
        }
    }
    Ok(out)
}

/// Mean over the joints i with `seen[source(i)]` of `|joints[source(i)] − skeleton[i]|`.
fn mean_distance_mm(joints: &[f64], seen: &[bool], skeleton: &[f64], source: impl Fn(usize) -> usize) -> f64 {
    let (mut sum, mut count) = (0.0f64, 0usize);
    for (i, target) in skeleton.chunks_exact(3).enumerate() {
        let s = source(i);
        if seen[s] {
            let p = &joints[3 * s..3 * s + 3];
            let (dx, dy, dz) = (p[0] - target[0], p[1] - target[1], p[2] - target[2]);
            sum += (dx * dx + dy * dy + dz * dz).sqrt();
            count += 1;
        }
    }
    sum / count as f64
}

/// `[N]`: per body, the median ratio of its measured long-bone lengths to the reference (1.0 = the
/// reference body); NaN with fewer than [`SIZE_MIN_BONES`] measured.
///
/// `bones`: (parent, child) joint pairs; `reference_mm` `[J]`: entry j is the reference length of
/// the bone ending at joint j. A bone is long when its reference is ≥ [`SIZE_MIN_BONE_MM`] and
/// measured when both its joints are ≥ [`MEASURED_LEVEL`].
pub fn body_sizes(bodies: &Bodies<'_>, bones: &[Pair], reference_mm: &[f64]) -> Result<Vec<f64>, AssociationError> {
    let j = bodies.num_joints();
    if reference_mm.len() != j {
        return Err(AssociationError::Length { what: "reference_mm", expected: j, got: reference_mm.len() });
    }
    if let Some((position, &(parent, child))) = bones.iter().enumerate().find(|(_, &(p, c))| p >= j || c >= j) {
        let index = if parent >= j { parent } else { child };
        return Err(AssociationError::JointIndex { what: "bones", position, index, num_joints: j });
    }
    let long: Vec<Pair> = bones.iter().copied().filter(|&(_, c)| reference_mm[c] >= SIZE_MIN_BONE_MM).collect();
    let mut ratios = Vec::with_capacity(long.len());
    let sizes = (0..bodies.len())
        .map(|b| {
            let (joints, levels) = (bodies.joints(b), bodies.levels(b));
            ratios.clear();
            for &(p, c) in &long {
                if levels[p] >= MEASURED_LEVEL && levels[c] >= MEASURED_LEVEL {
                    let (dx, dy, dz) = (joints[3 * c] - joints[3 * p], joints[3 * c + 1] - joints[3 * p + 1], joints[3 * c + 2] - joints[3 * p + 2]);
                    ratios.push((dx * dx + dy * dy + dz * dz).sqrt() / reference_mm[c]);
                }
            }
            median(&mut ratios, SIZE_MIN_BONES)
        })
        .collect();
    Ok(sizes)
}

/// The median of `values` (reordered), NaN with fewer than `min_count` of them.
fn median(values: &mut [f64], min_count: usize) -> f64 {
    let n = values.len();
    if n < min_count.max(1) {
        return f64::NAN;
    }
    values.sort_unstable_by(f64::total_cmp);
    (values[(n - 1) / 2] + values[n / 2]) / 2.0
}

/// Group bodies of different cameras that are one person: cameras in increasing order, each
/// camera's bodies optimally assigned ([`gated_assignment`], cost [`distance_matrix_mm`]) to the
/// groups so far (compared with each group's first body), the ones left over starting new groups.
/// Returns the group of each body `[N]`, groups numbered in the order they were started.
pub fn group_bodies(bodies: &Bodies<'_>, camera_of_body: &[i64], mirror: Option<&[usize]>, gate_mm: f64) -> Result<Vec<usize>, AssociationError> {
    let n = bodies.len();
    if camera_of_body.len() != n {
        return Err(AssociationError::Length { what: "camera_of_body", expected: n, got: camera_of_body.len() });
    }
    let j = bodies.num_joints();
    let mut cameras = camera_of_body.to_vec();
    cameras.sort_unstable();
    cameras.dedup();
    let mut group_of_body = vec![usize::MAX; n];
    let mut firsts: Vec<f64> = Vec::new(); // [G, J, 3]: the first body of each group
    let mut joints = Vec::new();
    let mut levels = Vec::new();
    for camera in cameras {
        let members: Vec<usize> = (0..n).filter(|&b| camera_of_body[b] == camera).collect();
        joints.clear();
        levels.clear();
        for &b in &members {
            joints.extend_from_slice(bodies.joints(b));
            levels.extend_from_slice(bodies.levels(b));
        }
        let groups = firsts.len() / (3 * j);
        if groups > 0 {
            let cost = distance_matrix_mm(&Bodies::new(&joints, &levels, j)?, &firsts, mirror)?;
            for (r, g) in gated_assignment(&cost, members.len(), groups, gate_mm)? {
                group_of_body[members[r]] = g;
            }
        }
        let mut next = groups;
        for &b in &members {
            if group_of_body[b] == usize::MAX {
                group_of_body[b] = next;
                firsts.extend_from_slice(bodies.joints(b));
                next += 1;
            }
        }
    }
    Ok(group_of_body)
}

/// `mirror` `[J]` must be a permutation of the joints.
fn check_mirror(mirror: &[usize], num_joints: usize) -> Result<(), AssociationError> {
    if mirror.len() != num_joints {
        return Err(AssociationError::Length { what: "mirror", expected: num_joints, got: mirror.len() });
    }
    let mut source_of = vec![usize::MAX; num_joints];
    for (position, &index) in mirror.iter().enumerate() {
        if index >= num_joints {
            return Err(AssociationError::JointIndex { what: "mirror", position, index, num_joints });
        }
        if source_of[index] != usize::MAX {
            return Err(AssociationError::NotAPermutation { joint: index, first: source_of[index], second: position });
        }
        source_of[index] = position;
    }
    Ok(())
}

#[cfg(test)]
#[path = "association/tests.rs"]
mod tests;
