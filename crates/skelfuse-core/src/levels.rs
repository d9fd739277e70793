//! The body tracker's per-joint confidence levels (KINECT.md §1.2; DESIGN §3): one home for their
//! values and for what the pipeline takes each to mean. Python reads them from `skelfuse._core`.

/// Not reported (K4ABT: out of range). Its position may be anything, NaN included.
pub const NONE: u8 = 0;
/// Occluded: the tracker's prediction, not an observation.
pub const LOW: u8 = 1;
/// Observed.
pub const MEDIUM: u8 = 2;
/// The highest level (K4ABT reserves it; SDK 1.x never reports it).
pub const HIGH: u8 = 3;
/// From this level on a joint counts as observed (a bone with both ends observed is measured).
pub const OBSERVED: u8 = MEDIUM;
