//! Skeleton topologies as data: joint names, the parent of each joint, and the bones in root-first order.
//!
//! A topology is a tree with exactly one root (parent `-1`). Bones are listed so that a bone's parent
//! joint is always placed before its child, which lets the normalisation walk the tree in one pass.

use thiserror::Error;

/// Errors of topology validation.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TopologyError {
    /// The names and parents lists differ in length.
    #[error("topology {name:?}: {names} joint names but {parents} parents")]
    LengthMismatch {
        /// Topology name.
        name: String,
        /// Number of names.
        names: usize,
        /// Number of parents.
        parents: usize,
    },
    /// A topology needs at least one joint.
    #[error("topology {0:?}: needs at least one joint")]
    Empty(String),
    /// Not exactly one root.
    #[error("topology {name:?}: expected exactly one root (parent -1), found {roots}")]
    RootCount {
        /// Topology name.
        name: String,
        /// How many joints have parent -1.
        roots: usize,
    },
    /// A parent index outside `0..J`.
    #[error("topology {name:?}: joint {joint} has parent {parent}, expected -1 or 0..{joints}")]
    ParentOutOfRange {
        /// Topology name.
        name: String,
        /// Joint index.
        joint: usize,
        /// Its parent value.
        parent: i64,
        /// Number of joints.
        joints: usize,
    },
    /// Following parents from this joint never reaches the root.
    #[error("topology {name:?}: joint {joint} ({joint_name}) is on a cycle: its parents never reach the root")]
    Cycle {
        /// Topology name.
        name: String,
        /// A joint on the cycle.
        joint: usize,
        /// Its name.
        joint_name: String,
    },
    /// Two joints share a name.
    #[error("topology {name:?}: joint name {joint_name:?} appears twice")]
    DuplicateName {
        /// Topology name.
        name: String,
        /// The repeated name.
        joint_name: String,
    },
    /// Reference bone lengths of the wrong count or value.
    #[error("topology {name:?}: expected {expected} finite, positive reference bone lengths, got {got}")]
    BadReferenceLengths {
        /// Topology name.
        name: String,
        /// Expected count.
        expected: usize,
        /// What came (count or description).
        got: String,
    },
}

/// A validated skeleton tree.
#[derive(Debug, Clone, PartialEq)]
pub struct Topology {
    name: String,
    names: Vec<String>,
    parents: Vec<i32>,
    root: usize,
    /// (parent, child) pairs, root first: every parent appears as a child of an earlier bone or is the root.
    bones: Vec<(usize, usize)>,
    /// Entry `j` is the reference length (mm) of the bone `parents[j] -> j`; the root entry is 0.
    reference_bone_lengths_mm: Vec<f32>,
    /// Entry `j` is joint j's left/right twin ([`Topology::twins`]).
    twins: Vec<usize>,
}

/// The left/right twin of every joint by name ([`Topology::twins`]).
fn twins_of(names: &[String]) -> Vec<usize> {
    let upper: Vec<String> = names.iter().map(|n| n.to_uppercase()).collect();
    (0..upper.len())
        .map(|i| {
            let n = &upper[i];
            let other = if n.contains("LEFT") {
                n.replace("LEFT", "RIGHT")
            } else if n.contains("RIGHT") {
                n.replace("RIGHT", "LEFT")
            } else {
                return i;
            };
            upper.iter().position(|m| *m == other).unwrap_or(i)
        })
        .collect()
}

impl Topology {
    /// Validate and build a topology. `reference_bone_lengths_mm` has one entry per joint (the bone
    /// ending at that joint; the root's entry is ignored and stored as 0).
    pub fn new(
        name: &str,
        names: Vec<String>,
        parents: Vec<i32>,
        reference_bone_lengths_mm: Vec<f32>,
    ) -> Result<Self, TopologyError> {
        let n = names.len();
        if n != parents.len() {
            return Err(TopologyError::LengthMismatch { name: name.into(), names: n, parents: parents.len() });
        }
        if n == 0 {
            return Err(TopologyError::Empty(name.into()));
        }
        for (i, a) in names.iter().enumerate() {
            if names[..i].contains(a) {
                return Err(TopologyError::DuplicateName { name: name.into(), joint_name: a.clone() });
            }
        }
        let roots: Vec<usize> = (0..n).filter(|&j| parents[j] == -1).collect();
        if roots.len() != 1 {
            return Err(TopologyError::RootCount { name: name.into(), roots: roots.len() });
        }
        for (j, &p) in parents.iter().enumerate() {
            if p != -1 && (p < 0 || p as usize >= n) {
                return Err(TopologyError::ParentOutOfRange { name: name.into(), joint: j, parent: p.into(), joints: n });
            }
        }
        let root = roots[0];
        let depth = depths(&parents, root).map_err(|j| TopologyError::Cycle {
            name: name.into(),
            joint: j,
            joint_name: names[j].clone(),
        })?;
        let mut order: Vec<usize> = (0..n).filter(|&j| j != root).collect();
        // Stable sort by depth keeps the joint order among equal depths: deterministic bone lists.
        order.sort_by_key(|&j| depth[j]);
        let bones = order.iter().map(|&c| (parents[c] as usize, c)).collect();
        if reference_bone_lengths_mm.len() != n
            || reference_bone_lengths_mm
                .iter()
                .enumerate()
                .any(|(j, &l)| j != root && !(l.is_finite() && l > 0.0))
        {
            return Err(TopologyError::BadReferenceLengths {
                name: name.into(),
                expected: n,
                got: format!("{} values {:?}", reference_bone_lengths_mm.len(), reference_bone_lengths_mm),
            });
        }
        let mut lengths = reference_bone_lengths_mm;
        lengths[root] = 0.0;
        let twins = twins_of(&names);
        Ok(Self { name: name.into(), names, parents, root, bones, reference_bone_lengths_mm: lengths, twins })
    }

    /// Entry `j`: joint j's left/right twin — the joint whose name has LEFT for RIGHT or the other
    /// way round (any case: `HAND_LEFT` ↔ `HAND_RIGHT`, `ShoulderLeft` ↔ `ShoulderRight`) — or j
    /// itself on the midline. The one table every mirror, swap check and association uses.
    pub fn twins(&self) -> &[usize] {
        &self.twins
    }

    /// The topology's name, e.g. `"k4abt_32"`.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Joint names in index order.
    pub fn names(&self) -> &[String] {
        &self.names
    }
    /// Parent of each joint (`-1` for the root).
    pub fn parents(&self) -> &[i32] {
        &self.parents
    }
    /// Number of joints J.
    pub fn num_joints(&self) -> usize {
        self.names.len()
    }
    /// Index of the root joint.
    pub fn root(&self) -> usize {
        self.root
    }
    /// Bones as (parent, child), root first (J − 1 of them).
    pub fn bones(&self) -> &[(usize, usize)] {
        &self.bones
    }
    /// Reference bone lengths in mm, entry `j` for the bone ending at `j` (root entry 0).
    pub fn reference_bone_lengths_mm(&self) -> &[f32] {
        &self.reference_bone_lengths_mm
    }
    /// Index of the joint called `name`, if any.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// The Azure Kinect Body Tracking SDK's 32-joint model (KINECT.md §1.1), root PELVIS.
    pub fn k4abt_32() -> Self {
        Self::builtin("k4abt_32", K4ABT_NAMES, &K4ABT_PARENTS, &K4ABT_REFERENCE_MM)
    }

    /// Kinect for Windows v2's 25-joint model (KINECT.md §2.1, NTU RGB+D), root SpineBase.
    pub fn kinect_v2_25() -> Self {
        Self::builtin("kinect_v2_25", KINECT_V2_NAMES, &KINECT_V2_PARENTS, &KINECT_V2_REFERENCE_MM)
    }

    fn builtin(name: &str, names: &[&str], parents: &[i32], lengths: &[f32]) -> Self {
        let built = Self::new(
            name,
            names.iter().map(|s| s.to_string()).collect(),
            parents.to_vec(),
            lengths.to_vec(),
        );
        match built {
            Ok(t) => t,
            // The built-in tables are constants checked by the unit tests below.
            #[allow(clippy::panic)]
            Err(e) => panic!("built-in topology {name} is invalid: {e}"),
        }
    }
}

/// Depth of every joint below `root`, or the index of a joint whose parent chain never reaches it.
fn depths(parents: &[i32], root: usize) -> Result<Vec<usize>, usize> {
    let n = parents.len();
    let mut depth = vec![usize::MAX; n];
    depth[root] = 0;
    for start in 0..n {
        let mut chain = Vec::new();
        let mut j = start;
        while depth[j] == usize::MAX {
            if chain.len() > n {
                return Err(start);
            }
            chain.push(j);
            let p = parents[j];
            if p < 0 {
                return Err(start);
            }
            j = p as usize;
        }
        let mut d = depth[j];
        for &c in chain.iter().rev() {
            d += 1;
            depth[c] = d;
        }
    }
    Ok(depth)
}

/// K4ABT joint names, `k4abt_joint_id_t` order (the enum's spelling SPINE_NAVEL).
pub const K4ABT_NAMES: &[&str] = &[
    "PELVIS", "SPINE_NAVEL", "SPINE_CHEST", "NECK", "CLAVICLE_LEFT", "SHOULDER_LEFT", "ELBOW_LEFT",
    "WRIST_LEFT", "HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT", "CLAVICLE_RIGHT", "SHOULDER_RIGHT",
    "ELBOW_RIGHT", "WRIST_RIGHT", "HAND_RIGHT", "HANDTIP_RIGHT", "THUMB_RIGHT", "HIP_LEFT", "KNEE_LEFT",
    "ANKLE_LEFT", "FOOT_LEFT", "HIP_RIGHT", "KNEE_RIGHT", "ANKLE_RIGHT", "FOOT_RIGHT", "HEAD", "NOSE",
    "EYE_LEFT", "EAR_LEFT", "EYE_RIGHT", "EAR_RIGHT",
];

/// K4ABT parents (DOCS body-joints.md table; KINECT.md §1.1).
pub const K4ABT_PARENTS: [i32; 32] =
    [-1, 0, 1, 2, 2, 4, 5, 6, 7, 8, 7, 2, 11, 12, 13, 14, 15, 14, 0, 18, 19, 20, 0, 22, 23, 24, 3, 26, 26, 26, 26, 26];

/// Reference bone lengths (mm), entry j = bone `parents[j] -> j`: the medians of the real dual Azure
/// Kinect recording (`shared/data/azure_kinect_dual_bodytracking_csv`, sets 01-03, both cameras, bones
/// whose two joints are MEDIUM), rounded to 1 mm. They only fix the scale of the normalised space
/// (paper Eq. 2); the user's own lengths are estimated online.
pub const K4ABT_REFERENCE_MM: [f32; 32] = [
    0.0, 193.0, 154.0, 234.0, 199.0, 154.0, 298.0, 250.0, 104.0, 117.0, 155.0, 199.0, 142.0, 304.0, 254.0, 112.0,
    115.0, 142.0, 98.0, 432.0, 413.0, 202.0, 89.0, 432.0, 418.0, 186.0, 88.0, 173.0, 156.0, 113.0, 158.0, 114.0,
];

/// Kinect v2 joint names (`JointType` order).
pub const KINECT_V2_NAMES: &[&str] = &[
    "SpineBase", "SpineMid", "Neck", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
    "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HipLeft", "KneeLeft", "AnkleLeft", "FootLeft",
    "HipRight", "KneeRight", "AnkleRight", "FootRight", "SpineShoulder", "HandTipLeft", "ThumbLeft",
    "HandTipRight", "ThumbRight",
];

/// Kinect v2 parents (NTU show_skeleton.m, 0-based; KINECT.md §2.1).
pub const KINECT_V2_PARENTS: [i32; 25] =
    [-1, 0, 20, 2, 20, 4, 5, 6, 20, 8, 9, 10, 0, 12, 13, 14, 0, 16, 17, 18, 1, 7, 7, 11, 11];

/// Kinect v2 reference bone lengths (mm), entry j = bone `parents[j] -> j`: typical adult values
/// (anthropometric tables), since no 25-joint recording with confidences ships with the project.
pub const KINECT_V2_REFERENCE_MM: [f32; 25] = [
    0.0, 300.0, 80.0, 130.0, 170.0, 270.0, 250.0, 80.0, 170.0, 270.0, 250.0, 80.0, 80.0, 400.0, 390.0, 120.0,
    80.0, 400.0, 390.0, 120.0, 220.0, 80.0, 60.0, 80.0, 60.0,
];

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn builtins_are_valid_trees() {
        let k = Topology::k4abt_32();
        assert_eq!(k.num_joints(), 32);
        assert_eq!(k.root(), 0);
        assert_eq!(k.bones().len(), 31);
        assert_eq!(k.names()[1], "SPINE_NAVEL");
        let v2 = Topology::kinect_v2_25();
        assert_eq!(v2.num_joints(), 25);
        assert_eq!(v2.bones().len(), 24);
        assert_eq!(v2.index_of("SpineShoulder"), Some(20));
    }

    #[test]
    fn bones_are_root_first() {
        for t in [Topology::k4abt_32(), Topology::kinect_v2_25()] {
            let mut placed = vec![false; t.num_joints()];
            placed[t.root()] = true;
            for &(p, c) in t.bones() {
                assert!(placed[p], "{}: parent {p} of {c} not placed yet", t.name());
                placed[c] = true;
            }
            assert!(placed.iter().all(|&x| x));
        }
    }

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("j{i}")).collect()
    }

    #[test]
    fn rejects_two_roots_cycles_and_bad_parents() {
        let l = vec![1.0; 3];
        assert!(matches!(Topology::new("t", names(3), vec![-1, -1, 0], l.clone()), Err(TopologyError::RootCount { roots: 2, .. })));
        assert!(matches!(Topology::new("t", names(3), vec![-1, 2, 1], l.clone()), Err(TopologyError::Cycle { .. })));
        assert!(matches!(Topology::new("t", names(3), vec![-1, 0, 7], l.clone()), Err(TopologyError::ParentOutOfRange { .. })));
        assert!(matches!(Topology::new("t", names(2), vec![-1, 0, 0], l.clone()), Err(TopologyError::LengthMismatch { .. })));
        assert!(matches!(Topology::new("t", names(3), vec![-1, 0, 0], vec![1.0, -1.0, 1.0]), Err(TopologyError::BadReferenceLengths { .. })));
        let dup = vec!["a".to_string(), "a".to_string()];
        assert!(matches!(Topology::new("t", dup, vec![-1, 0], vec![0.0, 1.0]), Err(TopologyError::DuplicateName { .. })));
        assert!(matches!(Topology::new("t", vec![], vec![], vec![]), Err(TopologyError::Empty(_))));
    }
}
