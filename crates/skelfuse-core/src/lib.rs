//! skelfuse-core: per-frame multi-view skeleton fusion.
//!
//! Implements the per-frame pipeline of "A Multi-view Skeleton Data Fusion Method Based on BP Neural
//! Network" (Li, Su, Xu, 2023), extended: transform each camera's skeleton into the world, fuse the
//! views and normalise on the kinematic tree (paper Eq. 2–3; the hand-made fusers fuse the world views
//! and normalise the result, the BP network of Eq. 4–6 takes every view normalised), and rebuild the
//! fused skeleton with the user's own bone lengths at the fused root.
//!
//! # Conventions
//!
//! - **Units**: millimetres for positions and translations; times are named with their unit (`_us`).
//! - **Frames**: a camera frame is the Azure Kinect *depth camera* frame (+x right, +y down, +z forward).
//!   Transforms are named `<to>_from_<from>`: `world_from_camera` maps a point in the camera frame into
//!   the world. Points are named by their frame (`joint_in_world`).
//! - **Arrays** are flat, row-major slices with their shape in the docs: joint positions `[.., J, 3]`
//!   f32, confidence `[.., J]` u8 with the SDK's levels (0 NONE, 1 LOW, 2 MEDIUM, 3 HIGH), batch axes
//!   first (`[T, K, J, 3]` = frames × cameras × joints × xyz). A missing camera is a row of NONE.
//! - **Topologies are data** ([`topology::Topology`]); nothing outside that module knows J = 32.
//! - **Precision**: f32 per frame and in the network; f64 for transforms and solves.
//!
//! # The model file and its feature layout
//!
//! See [`model`] for the safetensors layout (tensors, metadata keys) and [`features`] for the exact
//! input and output layout of the network (`views_normalized_xyzc_v1`).

#![deny(missing_docs)]

pub mod association;
pub mod body_frame;
pub mod delimited;
pub mod features;
pub mod fuser;
pub mod fusion;
pub mod hand_prior;
pub mod lanes;
pub mod levels;
pub mod matching;
pub mod memory;
pub mod mirror;
pub mod mlp;
pub mod model;
pub mod normalize;
pub mod offset;
pub mod one_euro;
pub mod plausibility;
pub mod quaternion;
pub mod rigid_fit;
pub mod rotations;
pub mod sigmoid;
pub mod simd;
pub mod topology;
pub mod transform;
pub mod wire;
pub mod world_fusion;

pub use fuser::{FuseError, FusedFrame, Fuser, Method};
pub use fusion::{ConfidenceWeights, HandFuser, RobustConfig};
pub use model::{FusionModel, ModelError};
pub use rotations::{RotationError, RotationModel, RotationSolver};
pub use topology::{Topology, TopologyError};
pub use transform::{RigidTransform, TransformError};
