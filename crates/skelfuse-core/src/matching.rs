//! Frame matching across cameras: group the frames K cameras produced at the same instant into ticks.
//!
//! Every camera delivers frames stamped with its device clock (µs). After subtracting a per-camera
//! offset (the subordinate delay of a wired-sync rig, or an estimated clock offset), frames of the same
//! instant lie within a small tolerance of each other; dropped frames and cameras that start late or
//! stop early simply leave holes. A **tick** is a set of at most one frame per camera whose corrected
//! timestamps all lie in `[anchor, anchor + tolerance]`, where the anchor is the earliest frame not yet
//! used. Cameras with no frame in that window are missing from the tick (the fuser sees NONE there).
//!
//! The same core serves the live server and offline files: [`StreamingMatcher`] is fed frames one by
//! one (any interleaving across cameras, each camera in time order) and emits a tick as soon as every
//! camera has either delivered a frame in the window or moved past it, or when a latency deadline
//! passed; [`match_batch`] feeds whole recordings through it and returns indices. Without deadlines
//! and queue overflows the ticks do not depend on the order frames of different cameras arrive in.
//!
//! Times are `i64` microseconds. Corrected time of a frame = `timestamp_us - (offset_us[k] -
//! offset_us[reference])`, i.e. offsets are "how late camera k's clock reads the same instant", and
//! tick times are expressed on the reference camera's clock.

use std::collections::VecDeque;

use thiserror::Error;

/// Errors of the frame matcher.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum MatchError {
    /// A matcher needs at least one camera.
    #[error("frame matching needs at least one camera")]
    NoCameras,
    /// `offsets_us` has not one entry per camera.
    #[error("offsets_us: expected {expected} entries (one per camera), got {got}")]
    OffsetsLength {
        /// Number of cameras.
        expected: usize,
        /// Number of offsets given.
        got: usize,
    },
    /// The tolerance must be `>= 0`.
    #[error("tolerance_us must be >= 0, got {0}")]
    NegativeTolerance(i64),
    /// The deadline must be `>= tolerance_us`.
    #[error("deadline_us ({deadline_us}) must be >= tolerance_us ({tolerance_us})")]
    DeadlineTooShort {
        /// The deadline asked for.
        deadline_us: i64,
        /// The tolerance.
        tolerance_us: i64,
    },
    /// The reference camera index is not a camera.
    #[error("reference camera {reference} is out of range: there are {cameras} cameras")]
    ReferenceOutOfRange {
        /// The index given.
        reference: usize,
        /// Number of cameras.
        cameras: usize,
    },
    /// `min_cameras` larger than the number of cameras would drop every tick.
    #[error("min_cameras must be in 1..={cameras}, got {min_cameras}")]
    MinCameras {
        /// The value given.
        min_cameras: usize,
        /// Number of cameras.
        cameras: usize,
    },
    /// A frame from a camera index that does not exist.
    #[error("camera {camera} is out of range: there are {cameras} cameras")]
    CameraOutOfRange {
        /// The index given.
        camera: usize,
        /// Number of cameras.
        cameras: usize,
    },
    /// A camera's timestamps must strictly increase.
    #[error("camera {camera}: frame {index} has timestamp {timestamp_us} us, not after the previous frame's {previous_us} us")]
    NotIncreasing {
        /// Camera index.
        camera: usize,
        /// Index of the frame in that camera's stream (count of frames pushed before it).
        index: u64,
        /// Timestamp of the previous frame of that camera.
        previous_us: i64,
        /// The offending timestamp.
        timestamp_us: i64,
    },
}

/// How frames are matched. Times are microseconds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MatchConfig {
    /// Largest spread of corrected timestamps within one tick. Default 2000 µs: wired-sync Azure
    /// Kinects put master and subordinate frames within ~1 ms (real set 01: median 967 µs, all
    /// within 2 ms), and it stays far below half the 33 333 µs frame period, so pairing is unambiguous.
    pub tolerance_us: i64,
    /// Per-camera clock offset (how late camera k's clock reads the same instant); empty = all 0.
    pub offsets_us: Vec<i64>,
    /// Camera whose clock tick times are expressed on.
    pub reference: usize,
    /// Streaming only: emit a tick with the cameras that arrived once data `deadline_us` newer than
    /// its anchor has been seen (or the caller's clock passed it). Default 50 000 µs: one and a half
    /// frame periods at 30 fps, so one late network packet does not split a tick.
    pub deadline_us: i64,
    /// Ticks with fewer cameras than this are dropped and counted. Default 1 (keep every frame).
    pub min_cameras: usize,
    /// Streaming only: frames waiting per camera before the oldest is dropped. Default 256 (8.5 s
    /// at 30 fps): bounds memory when a camera stalls.
    pub max_pending: usize,
}

impl Default for MatchConfig {
    fn default() -> Self {
        Self {
            tolerance_us: 2_000,
            offsets_us: Vec::new(),
            reference: 0,
            deadline_us: 50_000,
            min_cameras: 1,
            max_pending: 256,
        }
    }
}

/// Counters kept by the matcher, per camera where it says so.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct MatchCounts {
    /// Frames accepted per camera.
    pub frames: Vec<u64>,
    /// Frames per camera that ended up in a tick together with at least one other camera.
    pub matched: Vec<u64>,
    /// Frames per camera that ended up alone in their tick.
    pub unmatched: Vec<u64>,
    /// Frames per camera dropped because their tick had fewer than `min_cameras` cameras.
    pub dropped: Vec<u64>,
    /// Frames per camera dropped because that camera's queue was full (streaming).
    pub overflowed: Vec<u64>,
    /// Frames per camera refused because their timestamp did not increase.
    pub rejected: Vec<u64>,
    /// Ticks emitted.
    pub ticks: u64,
    /// Emitted ticks that had every camera.
    pub complete_ticks: u64,
    /// Ticks dropped for having fewer than `min_cameras` cameras.
    pub dropped_ticks: u64,
    /// Ticks emitted because the deadline passed while some camera was still undecided.
    pub deadline_ticks: u64,
}

impl MatchCounts {
    fn new(cameras: usize) -> Self {
        let zeros = vec![0; cameras];
        Self {
            frames: zeros.clone(),
            matched: zeros.clone(),
            unmatched: zeros.clone(),
            dropped: zeros.clone(),
            overflowed: zeros.clone(),
            rejected: zeros,
            ..Self::default()
        }
    }
}

/// One camera's frame in a tick.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Arrived<T> {
    /// The frame's own device timestamp (not corrected).
    pub timestamp_us: i64,
    /// What the caller attached to the frame (an index, a decoded skeleton, ...).
    pub item: T,
}

/// Frames of the same instant, one slot per camera.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tick<T> {
    /// Tick time on the reference camera's clock: the reference frame's timestamp when it is
    /// present, otherwise the anchor (earliest corrected timestamp of the tick).
    pub time_us: i64,
    /// `frames[k]` is camera k's frame, or `None` when it has none in this tick.
    pub frames: Vec<Option<Arrived<T>>>,
}

impl<T> Tick<T> {
    /// Number of cameras present.
    pub fn num_present(&self) -> usize {
        self.frames.iter().filter(|f| f.is_some()).count()
    }
}

struct Pending<T> {
    corrected_us: i64,
    timestamp_us: i64,
    item: T,
}

/// Incremental matcher: push frames as they arrive, pop ticks when they are decided.
pub struct StreamingMatcher<T> {
    config: MatchConfig,
    /// Offset relative to the reference camera, per camera.
    relative_offsets_us: Vec<i64>,
    queues: Vec<VecDeque<Pending<T>>>,
    /// Last accepted raw timestamp and corrected timestamp, per camera.
    last_us: Vec<Option<(i64, i64)>>,
    /// Newest corrected timestamp seen on any camera (the data clock for deadlines).
    newest_corrected_us: Option<i64>,
    counts: MatchCounts,
}

impl<T> StreamingMatcher<T> {
    /// A matcher for `cameras` cameras; the configuration is validated here.
    pub fn new(cameras: usize, config: MatchConfig) -> Result<Self, MatchError> {
        validate(cameras, &config)?;
        let offsets: Vec<i64> =
            if config.offsets_us.is_empty() { vec![0; cameras] } else { config.offsets_us.clone() };
        let reference_offset = offsets[config.reference];
        Ok(Self {
            relative_offsets_us: offsets.iter().map(|o| o.saturating_sub(reference_offset)).collect(),
            queues: (0..cameras).map(|_| VecDeque::new()).collect(),
            last_us: vec![None; cameras],
            newest_corrected_us: None,
            counts: MatchCounts::new(cameras),
            config,
        })
    }

    /// Number of cameras.
    pub fn num_cameras(&self) -> usize {
        self.queues.len()
    }

    /// The counters so far.
    pub fn counts(&self) -> &MatchCounts {
        &self.counts
    }

    /// Frames waiting to be put into a tick.
    pub fn num_pending(&self) -> usize {
        self.queues.iter().map(VecDeque::len).sum()
    }

    /// Add camera `camera`'s frame stamped `timestamp_us` (its own device clock).
    ///
    /// A timestamp not after that camera's previous one is refused (and counted in `rejected`). A
    /// full queue drops its oldest frame (counted in `overflowed`).
    pub fn push(&mut self, camera: usize, timestamp_us: i64, item: T) -> Result<(), MatchError> {
        let cameras = self.num_cameras();
        if camera >= cameras {
            return Err(MatchError::CameraOutOfRange { camera, cameras });
        }
        if let Some((previous_us, _)) = self.last_us[camera] {
            if timestamp_us <= previous_us {
                self.counts.rejected[camera] += 1;
                return Err(MatchError::NotIncreasing {
                    camera,
                    index: self.counts.frames[camera] + self.counts.rejected[camera] - 1,
                    previous_us,
                    timestamp_us,
                });
            }
        }
        let corrected_us = timestamp_us.saturating_sub(self.relative_offsets_us[camera]);
        if self.queues[camera].len() >= self.config.max_pending {
            self.queues[camera].pop_front();
            self.counts.overflowed[camera] += 1;
        }
        self.queues[camera].push_back(Pending { corrected_us, timestamp_us, item });
        self.last_us[camera] = Some((timestamp_us, corrected_us));
        self.counts.frames[camera] += 1;
        self.newest_corrected_us = Some(self.newest_corrected_us.map_or(corrected_us, |n| n.max(corrected_us)));
        Ok(())
    }

    /// The next tick that is decided by the data seen so far (every camera delivered or moved past
    /// the window, or data `deadline_us` newer than the anchor arrived), or `None`.
    pub fn pop_tick(&mut self) -> Option<Tick<T>> {
        self.next_tick(Decide::Data)
    }

    /// Like [`pop_tick`](Self::pop_tick), and also emit when `now_us` (on the reference clock) is
    /// `deadline_us` past the anchor: for a server whose cameras may all stall at once.
    pub fn pop_tick_at(&mut self, now_us: i64) -> Option<Tick<T>> {
        self.next_tick(Decide::Clock(now_us))
    }

    /// The next tick regardless of cameras still to come: use at the end of the input.
    pub fn flush(&mut self) -> Option<Tick<T>> {
        self.next_tick(Decide::Force)
    }

    fn next_tick(&mut self, decide: Decide) -> Option<Tick<T>> {
        loop {
            let anchor_us = self.queues.iter().filter_map(|q| q.front().map(|p| p.corrected_us)).min()?;
            let window_end_us = anchor_us.saturating_add(self.config.tolerance_us);
            let decided = (0..self.num_cameras()).all(|k| self.camera_decided(k, window_end_us));
            if !decided {
                let deadline_us = anchor_us.saturating_add(self.config.deadline_us);
                let passed = match decide {
                    Decide::Force => true,
                    Decide::Data => self.newest_corrected_us.is_some_and(|n| n >= deadline_us),
                    Decide::Clock(now_us) => {
                        now_us >= deadline_us || self.newest_corrected_us.is_some_and(|n| n >= deadline_us)
                    }
                };
                if !passed {
                    return None;
                }
            }
            let tick = self.take_window(anchor_us, window_end_us);
            let present = tick.num_present();
            if present < self.config.min_cameras {
                self.count_frames(&tick, |c| &mut c.dropped);
                self.counts.dropped_ticks += 1;
                continue;
            }
            if present >= 2 {
                self.count_frames(&tick, |c| &mut c.matched);
            } else {
                self.count_frames(&tick, |c| &mut c.unmatched);
            }
            self.counts.ticks += 1;
            if present == self.num_cameras() {
                self.counts.complete_ticks += 1;
            } else if !decided && !matches!(decide, Decide::Force) {
                self.counts.deadline_ticks += 1;
            }
            return Some(tick);
        }
    }

    /// True when camera `k` certainly has nothing more to add to a window ending at `window_end_us`:
    /// it has a frame in the window, or its newest frame is already past the window.
    fn camera_decided(&self, k: usize, window_end_us: i64) -> bool {
        if self.queues[k].front().is_some() {
            return true; // its front is >= anchor: either in the window or past it
        }
        self.last_us[k].is_some_and(|(_, corrected_us)| corrected_us > window_end_us)
    }

    fn take_window(&mut self, anchor_us: i64, window_end_us: i64) -> Tick<T> {
        let mut frames = Vec::with_capacity(self.num_cameras());
        for queue in &mut self.queues {
            let in_window = queue.front().is_some_and(|p| p.corrected_us <= window_end_us);
            frames.push(if in_window { queue.pop_front() } else { None });
        }
        let reference = self.config.reference;
        let time_us = frames[reference].as_ref().map_or(anchor_us, |p| p.corrected_us);
        let frames = frames
            .into_iter()
            .map(|p| p.map(|p| Arrived { timestamp_us: p.timestamp_us, item: p.item }))
            .collect();
        Tick { time_us, frames }
    }

    fn count_frames(&mut self, tick: &Tick<T>, counter: fn(&mut MatchCounts) -> &mut Vec<u64>) {
        for (k, frame) in tick.frames.iter().enumerate() {
            if frame.is_some() {
                counter(&mut self.counts)[k] += 1;
            }
        }
    }
}

#[derive(Clone, Copy)]
enum Decide {
    Data,
    Clock(i64),
    Force,
}

fn validate(cameras: usize, config: &MatchConfig) -> Result<(), MatchError> {
    if cameras == 0 {
        return Err(MatchError::NoCameras);
    }
    if !config.offsets_us.is_empty() && config.offsets_us.len() != cameras {
        return Err(MatchError::OffsetsLength { expected: cameras, got: config.offsets_us.len() });
    }
    if config.tolerance_us < 0 {
        return Err(MatchError::NegativeTolerance(config.tolerance_us));
    }
    if config.deadline_us < config.tolerance_us {
        return Err(MatchError::DeadlineTooShort {
            deadline_us: config.deadline_us,
            tolerance_us: config.tolerance_us,
        });
    }
    if config.reference >= cameras {
        return Err(MatchError::ReferenceOutOfRange { reference: config.reference, cameras });
    }
    if config.min_cameras == 0 || config.min_cameras > cameras {
        return Err(MatchError::MinCameras { min_cameras: config.min_cameras, cameras });
    }
    Ok(())
}

/// The result of matching whole recordings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BatchMatch {
    /// Number of cameras K.
    pub num_cameras: usize,
    /// Tick times on the reference clock, `[T]`.
    pub tick_times_us: Vec<i64>,
    /// Row-major `[T, K]`: index of camera k's frame in tick t, or -1 when missing.
    pub frame_indices: Vec<i64>,
    /// The counters.
    pub counts: MatchCounts,
}

impl BatchMatch {
    /// Number of ticks T.
    pub fn num_ticks(&self) -> usize {
        self.tick_times_us.len()
    }
}

/// Match K whole recordings: `timestamps_us[k]` are camera k's frame timestamps, strictly
/// increasing. Frames are fed to a [`StreamingMatcher`] in corrected-time order, so queues stay
/// short and `max_pending` / `deadline_us` never act; the result is what the live server would
/// produce with every frame on time.
pub fn match_batch(timestamps_us: &[&[i64]], config: &MatchConfig) -> Result<BatchMatch, MatchError> {
    let cameras = timestamps_us.len();
    let mut config = config.clone();
    config.max_pending = usize::MAX;
    config.deadline_us = i64::MAX;
    let mut matcher = StreamingMatcher::new(cameras, config)?;
    for (camera, stream) in timestamps_us.iter().enumerate() {
        if let Some(i) = stream.windows(2).position(|w| w[1] <= w[0]) {
            return Err(MatchError::NotIncreasing {
                camera,
                index: (i + 1) as u64,
                previous_us: stream[i],
                timestamp_us: stream[i + 1],
            });
        }
    }
    let offsets = matcher.relative_offsets_us.clone();
    let mut next = vec![0usize; cameras];
    let mut out = BatchMatch {
        num_cameras: cameras,
        tick_times_us: Vec::new(),
        frame_indices: Vec::new(),
        counts: MatchCounts::default(),
    };
    loop {
        // The camera whose next frame is earliest in corrected time.
        let earliest = (0..cameras)
            .filter(|&k| next[k] < timestamps_us[k].len())
            .min_by_key(|&k| timestamps_us[k][next[k]].saturating_sub(offsets[k]));
        let Some(k) = earliest else { break };
        matcher.push(k, timestamps_us[k][next[k]], next[k] as i64)?;
        next[k] += 1;
        while let Some(tick) = matcher.pop_tick() {
            collect(&mut out, tick);
        }
    }
    while let Some(tick) = matcher.flush() {
        collect(&mut out, tick);
    }
    out.counts = matcher.counts().clone();
    Ok(out)
}

fn collect(out: &mut BatchMatch, tick: Tick<i64>) {
    out.tick_times_us.push(tick.time_us);
    out.frame_indices.extend(tick.frames.iter().map(|f| f.as_ref().map_or(-1, |a| a.item)));
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cfg(tolerance_us: i64) -> MatchConfig {
        MatchConfig { tolerance_us, ..MatchConfig::default() }
    }

    fn rows(m: &BatchMatch) -> Vec<Vec<i64>> {
        m.frame_indices.chunks(m.num_cameras).map(<[i64]>::to_vec).collect()
    }

    #[test]
    fn pairs_synchronous_streams_and_keeps_extra_frames() {
        let master = [0, 33_333, 66_667, 100_000];
        let sub = [-60_000, -26_700, 1_000, 34_300, 67_600, 101_000, 134_000];
        let m = match_batch(&[&master, &sub], &cfg(2_000)).unwrap();
        assert_eq!(
            rows(&m),
            vec![vec![-1, 0], vec![-1, 1], vec![0, 2], vec![1, 3], vec![2, 4], vec![3, 5], vec![-1, 6]]
        );
        assert_eq!(m.tick_times_us[2], 0, "tick time is the reference (master) frame's time");
        assert_eq!(m.tick_times_us[0], -60_000, "without the reference, the anchor");
        assert_eq!(m.counts.matched, vec![4, 4]);
        assert_eq!(m.counts.unmatched, vec![0, 3]);
        assert_eq!(m.counts.complete_ticks, 4);
    }

    #[test]
    fn dropped_frame_leaves_a_hole() {
        let a = [0, 33_333, 66_666, 100_000];
        let b = [500, 66_900, 100_400]; // b dropped its second frame
        let m = match_batch(&[&a, &b], &cfg(2_000)).unwrap();
        assert_eq!(rows(&m), vec![vec![0, 0], vec![1, -1], vec![2, 1], vec![3, 2]]);
    }

    #[test]
    fn offsets_align_a_delayed_camera() {
        let a = [0, 33_333, 66_666];
        let b = [10_160, 43_493, 76_826]; // 10.16 ms later clock
        let unaligned = match_batch(&[&a, &b], &cfg(2_000)).unwrap();
        assert_eq!(unaligned.num_ticks(), 6);
        let config = MatchConfig { offsets_us: vec![0, 10_160], ..cfg(2_000) };
        let aligned = match_batch(&[&a, &b], &config).unwrap();
        assert_eq!(rows(&aligned), vec![vec![0, 0], vec![1, 1], vec![2, 2]]);
        let on_b = MatchConfig { reference: 1, ..config };
        assert_eq!(match_batch(&[&a, &b], &on_b).unwrap().tick_times_us, vec![10_160, 43_493, 76_826]);
    }

    #[test]
    fn min_cameras_drops_and_counts_lonely_frames() {
        let a = [0, 33_333, 66_666];
        let b = [100, 66_700];
        let config = MatchConfig { min_cameras: 2, ..cfg(2_000) };
        let m = match_batch(&[&a, &b], &config).unwrap();
        assert_eq!(rows(&m), vec![vec![0, 0], vec![2, 1]]);
        assert_eq!(m.counts.dropped, vec![1, 0]);
        assert_eq!(m.counts.dropped_ticks, 1);
    }

    #[test]
    fn refuses_bad_config_and_unsorted_input() {
        let a = [0, 10];
        assert_eq!(match_batch(&[], &cfg(1)).unwrap_err(), MatchError::NoCameras);
        assert!(matches!(match_batch(&[&a], &cfg(-1)), Err(MatchError::NegativeTolerance(-1))));
        let bad = MatchConfig { offsets_us: vec![0, 0], ..cfg(1) };
        assert!(matches!(match_batch(&[&a], &bad), Err(MatchError::OffsetsLength { .. })));
        let bad = MatchConfig { reference: 1, ..cfg(1) };
        assert!(matches!(match_batch(&[&a], &bad), Err(MatchError::ReferenceOutOfRange { .. })));
        let bad = MatchConfig { min_cameras: 2, ..cfg(1) };
        assert!(matches!(match_batch(&[&a], &bad), Err(MatchError::MinCameras { .. })));
        let unsorted = [0, 20, 20];
        let err = match_batch(&[&a, &unsorted], &cfg(1)).unwrap_err();
        assert_eq!(err, MatchError::NotIncreasing { camera: 1, index: 2, previous_us: 20, timestamp_us: 20 });
        assert!(err.to_string().contains("camera 1: frame 2"));
    }

    #[test]
    fn streaming_waits_for_all_cameras_then_emits() {
        let mut m = StreamingMatcher::new(2, cfg(2_000)).unwrap();
        m.push(0, 0, "a0").unwrap();
        assert!(m.pop_tick().is_none(), "camera 1 may still deliver");
        m.push(1, 800, "b0").unwrap();
        let tick = m.pop_tick().unwrap();
        assert_eq!(tick.num_present(), 2);
        assert_eq!(tick.frames[1].as_ref().unwrap().item, "b0");
        assert!(m.pop_tick().is_none());
    }

    #[test]
    fn streaming_deadline_fuses_without_a_stalled_camera() {
        let config = MatchConfig { deadline_us: 50_000, ..cfg(2_000) };
        let mut m = StreamingMatcher::new(2, config).unwrap();
        m.push(1, 0, 0).unwrap();
        m.push(0, 100, 0).unwrap();
        assert_eq!(m.pop_tick().unwrap().num_present(), 2);
        // camera 1 stalls; camera 0 goes on
        m.push(0, 33_433, 1).unwrap();
        assert!(m.pop_tick().is_none());
        m.push(0, 66_766, 2).unwrap();
        assert!(m.pop_tick().is_none(), "66.7 ms is not yet 50 ms past 33.4 ms");
        m.push(0, 100_100, 3).unwrap();
        let tick = m.pop_tick().unwrap();
        assert_eq!((tick.time_us, tick.num_present()), (33_433, 1));
        assert_eq!(m.counts().deadline_ticks, 1);
        // a clock can force it too, even with no new data
        let tick = m.pop_tick_at(66_766 + 50_000).unwrap();
        assert_eq!(tick.time_us, 66_766);
        assert!(m.pop_tick_at(66_766 + 50_000).is_none());
    }

    #[test]
    fn streaming_bounds_its_queues_and_rejects_old_frames() {
        let config = MatchConfig { max_pending: 3, ..cfg(2_000) };
        let mut m = StreamingMatcher::new(2, config).unwrap();
        for i in 0..5 {
            m.push(0, i * 33_333, i).unwrap();
        }
        assert_eq!(m.num_pending(), 3);
        assert_eq!(m.counts().overflowed, vec![2, 0]);
        let err = m.push(0, 0, 99).unwrap_err();
        assert!(matches!(err, MatchError::NotIncreasing { camera: 0, index: 5, .. }));
        assert_eq!(m.counts().rejected, vec![1, 0]);
        assert!(matches!(m.push(2, 0, 0), Err(MatchError::CameraOutOfRange { camera: 2, cameras: 2 })));
    }

    /// Streams of K cameras with a common period, jitter, per-camera offsets and dropped frames.
    /// Timestamps a hostile sender may put on the wire: anything, the extremes more often.
    fn extreme_i64() -> impl Strategy<Value = i64> {
        prop_oneof![Just(i64::MIN), Just(i64::MAX), Just(i64::MIN + 1), Just(i64::MAX - 1), Just(0i64), -100_000i64..100_000, any::<i64>()]
    }

    fn streams() -> impl Strategy<Value = Vec<Vec<i64>>> {
        (1usize..4, 1usize..40).prop_flat_map(|(k, n)| {
            proptest::collection::vec(
                (-50_000i64..50_000, proptest::collection::vec((any::<bool>(), -900i64..900), n)),
                k,
            )
            .prop_map(|cams| {
                cams.into_iter()
                    .map(|(start, frames)| {
                        frames
                            .into_iter()
                            .enumerate()
                            .filter(|(_, (keep, _))| *keep)
                            .map(|(i, (_, jitter))| start + i as i64 * 33_333 + jitter)
                            .collect()
                    })
                    .collect()
            })
        })
    }

    proptest! {
        #[test]
        fn every_frame_lands_in_exactly_one_tick(ts in streams(), tol in 0i64..3_000) {
            let refs: Vec<&[i64]> = ts.iter().map(Vec::as_slice).collect();
            let m = match_batch(&refs, &cfg(tol)).unwrap();
            let k = ts.len();
            for cam in 0..k {
                let used: Vec<i64> = rows(&m).iter().map(|r| r[cam]).filter(|&i| i >= 0).collect();
                let expected: Vec<i64> = (0..ts[cam].len() as i64).collect();
                prop_assert_eq!(used, expected, "camera {} frames in order, each once", cam);
            }
            for r in rows(&m) {
                let t: Vec<i64> = r.iter().enumerate().filter(|(_, &i)| i >= 0).map(|(c, &i)| ts[c][i as usize]).collect();
                prop_assert!(!t.is_empty());
                prop_assert!(t.iter().max().unwrap() - t.iter().min().unwrap() <= tol);
            }
            prop_assert!(m.tick_times_us.windows(2).all(|w| w[0] <= w[1]));
            let total: u64 = m.counts.frames.iter().sum();
            prop_assert_eq!(total as usize, ts.iter().map(Vec::len).sum::<usize>());
        }

        #[test]
        fn streaming_order_does_not_change_ticks(ts in streams(), seed in any::<u64>()) {
            let refs: Vec<&[i64]> = ts.iter().map(Vec::as_slice).collect();
            let config = MatchConfig { deadline_us: i64::MAX, max_pending: usize::MAX, ..cfg(2_000) };
            let batch = match_batch(&refs, &config).unwrap();
            // Interleave cameras pseudo-randomly, each camera in its own order.
            let mut m = StreamingMatcher::new(ts.len(), config).unwrap();
            let mut next = vec![0usize; ts.len()];
            let mut state = seed | 1;
            let mut got: Vec<i64> = Vec::new();
            let mut times = Vec::new();
            let mut push_tick = |t: Tick<i64>, got: &mut Vec<i64>| {
                times.push(t.time_us);
                got.extend(t.frames.iter().map(|f| f.as_ref().map_or(-1, |a| a.item)));
            };
            loop {
                let open: Vec<usize> = (0..ts.len()).filter(|&c| next[c] < ts[c].len()).collect();
                if open.is_empty() { break; }
                state ^= state << 13; state ^= state >> 7; state ^= state << 17;
                let c = open[(state % open.len() as u64) as usize];
                m.push(c, ts[c][next[c]], next[c] as i64).unwrap();
                next[c] += 1;
                while let Some(t) = m.pop_tick() { push_tick(t, &mut got); }
            }
            while let Some(t) = m.flush() { push_tick(t, &mut got); }
            prop_assert_eq!(got, batch.frame_indices);
            prop_assert_eq!(times, batch.tick_times_us);
        }

        /// The live server's admission path with extreme values (issue #22): any i64 timestamps —
        /// ±2^63, jumps both ways — any offsets, tolerance and deadline, and any reference clock:
        /// the matcher never panics (no overflow), every accepted frame comes out at most once (exactly
        /// once after a flush), and a frame not after its camera's previous one is refused, counted.
        #[test]
        fn extreme_timestamps_never_panic_and_lose_or_repeat_no_frame(
            events in proptest::collection::vec((0usize..3, extreme_i64(), prop_oneof![Just(None), extreme_i64().prop_map(Some)]), 0..80),
            offsets in proptest::collection::vec(extreme_i64(), 3),
            tol in prop_oneof![Just(0i64), 0i64..5_000, Just(i64::MAX / 2), Just(i64::MAX)],
            extra in prop_oneof![Just(0i64), 0i64..100_000, Just(i64::MAX)],
            max_pending in 1usize..6,
        ) {
            let config = MatchConfig { tolerance_us: tol, offsets_us: offsets, deadline_us: tol.saturating_add(extra), max_pending, min_cameras: 1, ..MatchConfig::default() };
            let mut m = StreamingMatcher::new(3, config).unwrap();
            let (mut accepted, mut refused, mut out) = (0u64, 0u64, Vec::new());
            for (i, (camera, t, now)) in events.iter().enumerate() {
                match m.push(*camera, *t, i) {
                    Ok(()) => accepted += 1,
                    Err(MatchError::NotIncreasing { .. }) => refused += 1,
                    Err(e) => prop_assert!(false, "unexpected error {e}"),
                }
                if let Some(now_us) = now {
                    while let Some(tick) = m.pop_tick_at(*now_us) {
                        out.extend(tick.frames.into_iter().flatten().map(|f| f.item));
                    }
                }
            }
            while let Some(tick) = m.flush() {
                out.extend(tick.frames.into_iter().flatten().map(|f| f.item));
            }
            let overflowed: u64 = m.counts().overflowed.iter().sum();
            let rejected: u64 = m.counts().rejected.iter().sum();
            prop_assert_eq!(rejected, refused);
            let mut unique = out.clone();
            unique.sort_unstable();
            unique.dedup();
            prop_assert_eq!(unique.len(), out.len(), "a frame came out twice");
            prop_assert_eq!(out.len() as u64 + overflowed, accepted, "every accepted frame is out or counted as overflowed");
        }

        #[test]
        fn identical_clocks_give_complete_ticks(n in 1usize..50, k in 1usize..5) {
            let t: Vec<i64> = (0..n as i64).map(|i| i * 33_333).collect();
            let refs: Vec<&[i64]> = (0..k).map(|_| t.as_slice()).collect();
            let m = match_batch(&refs, &cfg(0)).unwrap();
            prop_assert_eq!(m.num_ticks(), n);
            prop_assert_eq!(m.counts.complete_ticks as usize, n);
        }
    }
}
