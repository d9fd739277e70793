//! The IMU stream of the colour MCU: IMU_STREAM_START, then a reader thread that reads EP 0x82,
//! decodes packets and keeps the newest samples in a bounded queue (the oldest are dropped and
//! counted when the consumer falls behind), then stop: the thread ends, then IMU_STREAM_STOP, the
//! order libk4a uses. Also the gravity (camera tilt) estimate from accelerometer samples.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::calibration::AccelerometerCalibration;
use crate::command::CommandChannel;
use crate::error::{DeviceError, TransportError};
use crate::protocol::{color_command, ImuPacket, ImuSample, IMU_MAX_PACKET_LEN};

/// Settings of an IMU stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuStreamConfig {
    /// Samples kept before the oldest are dropped. 2048 ≈ 1.2 s at the IMU's 1666 Hz, so a
    /// consumer that polls a few times a second loses nothing.
    pub queue_capacity: usize,
    /// Timeout of each bulk read on EP 0x82. Short (100 ms) so that stop() returns promptly; a
    /// timeout just means "no packet yet" (packets come at about 208 Hz).
    pub read_timeout: Duration,
}

impl Default for ImuStreamConfig {
    fn default() -> Self {
        ImuStreamConfig {
            queue_capacity: 2048,
            read_timeout: Duration::from_millis(100),
        }
    }
}

/// Counters of one stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ImuStats {
    /// Packets decoded.
    pub packets: u64,
    /// Samples queued (including those later dropped).
    pub samples: u64,
    /// Samples dropped because the queue was full.
    pub dropped_samples: u64,
    /// Transfers that did not decode as IMU packets (skipped).
    pub bad_packets: u64,
}

#[derive(Default)]
struct QueueState {
    samples: VecDeque<ImuSample>,
    stats: ImuStats,
    /// Set when the reader stopped because of a transfer error.
    failure: Option<TransportError>,
    finished: bool,
}

struct Shared {
    state: Mutex<QueueState>,
    ready: Condvar,
    stop: AtomicBool,
    capacity: usize,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, QueueState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn push_packet(&self, packet: &ImuPacket) {
        let mut state = self.lock();
        state.stats.packets += 1;
        for sample in packet.samples() {
            if state.samples.len() >= self.capacity {
                state.samples.pop_front();
                state.stats.dropped_samples += 1;
            }
            state.samples.push_back(sample);
            state.stats.samples += 1;
        }
        drop(state);
        self.ready.notify_all();
    }

    fn finish(&self, failure: Option<TransportError>) {
        let mut state = self.lock();
        state.finished = true;
        state.failure = failure;
        drop(state);
        self.ready.notify_all();
    }
}

fn reader_loop(channel: &CommandChannel, shared: &Shared, read_timeout: Duration) {
    let transport = channel.transport();
    let endpoint = channel.endpoints().stream_in;
    let mut buf = vec![0u8; IMU_MAX_PACKET_LEN];
    while !shared.stop.load(Ordering::Acquire) {
        match transport.read_bulk(endpoint, &mut buf, read_timeout) {
            Ok(n) => match ImuPacket::decode(&buf[..n]) {
                Ok(packet) => shared.push_packet(&packet),
                Err(_) => shared.lock().stats.bad_packets += 1,
            },
            Err(TransportError::Timeout { .. }) => {}
            Err(e) => return shared.finish(Some(e)),
        }
    }
    shared.finish(None);
}

/// Marks one colour MCU's IMU as streaming while alive: two reader threads on one endpoint
/// would split the packets between them.
struct StreamSlot(Arc<AtomicBool>);

impl StreamSlot {
    fn claim(flag: &Arc<AtomicBool>) -> Option<Self> {
        let claimed = flag.compare_exchange(false, true, Ordering::AcqRel, Ordering::Acquire);
        claimed.ok().map(|_| StreamSlot(Arc::clone(flag)))
    }
}

impl Drop for StreamSlot {
    fn drop(&mut self) {
        self.0.store(false, Ordering::Release);
    }
}

/// A running IMU stream; stopped by [`ImuStream::stop`] or when dropped.
pub struct ImuStream {
    channel: Arc<CommandChannel>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    /// Released after the stream has stopped (fields drop after `Drop::drop`).
    _slot: Option<StreamSlot>,
}

impl ImuStream {
    /// Send IMU_STREAM_START on `channel` (a colour MCU) and start the reader thread. The caller
    /// makes sure no other stream reads this MCU ([`crate::ColorMcu::start_imu`] does).
    pub fn start(
        channel: Arc<CommandChannel>,
        config: ImuStreamConfig,
    ) -> Result<Self, DeviceError> {
        Self::start_with_slot(channel, config, None)
    }

    /// Like [`ImuStream::start`], refusing to start while `active` marks another stream running.
    pub(crate) fn start_exclusive(
        channel: Arc<CommandChannel>,
        config: ImuStreamConfig,
        active: &Arc<AtomicBool>,
    ) -> Result<Self, DeviceError> {
        let slot = StreamSlot::claim(active).ok_or_else(|| {
            DeviceError::Imu(format!(
                "{}: an IMU stream is already running: stop it first",
                channel.name()
            ))
        })?;
        Self::start_with_slot(channel, config, Some(slot))
    }

    fn start_with_slot(
        channel: Arc<CommandChannel>,
        config: ImuStreamConfig,
        slot: Option<StreamSlot>,
    ) -> Result<Self, DeviceError> {
        channel.execute(color_command::IMU_STREAM_START, &[])?;
        let shared = Arc::new(Shared {
            state: Mutex::new(QueueState::default()),
            ready: Condvar::new(),
            stop: AtomicBool::new(false),
            capacity: config.queue_capacity.max(1),
        });
        let (thread_channel, thread_shared) = (Arc::clone(&channel), Arc::clone(&shared));
        let spawned = std::thread::Builder::new()
            .name("skelfuse-imu".into())
            .spawn(move || reader_loop(&thread_channel, &thread_shared, config.read_timeout));
        match spawned {
            Ok(thread) => Ok(ImuStream {
                channel,
                shared,
                thread: Some(thread),
                _slot: slot,
            }),
            Err(e) => {
                // Leave the device as it was; the spawn error is the one worth reporting.
                let _ = channel.execute(color_command::IMU_STREAM_STOP, &[]);
                Err(DeviceError::Imu(format!(
                    "could not start the reader thread: {e}"
                )))
            }
        }
    }

    /// The next sample, waiting up to `timeout`; `Ok(None)` if none came in time. An error when
    /// the reader stopped on a transfer error (unplugged camera) and no sample is left.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<ImuSample>, DeviceError> {
        let deadline = Instant::now() + timeout;
        let mut state = self.shared.lock();
        loop {
            if let Some(sample) = state.samples.pop_front() {
                return Ok(Some(sample));
            }
            if state.finished {
                return match &state.failure {
                    Some(e) => Err(DeviceError::transport(
                        format!("{}: IMU stream", self.channel.name()),
                        e.clone(),
                    )),
                    None => Ok(None),
                };
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            state = self
                .shared
                .ready
                .wait_timeout(state, deadline - now)
                .map(|(s, _)| s)
                .unwrap_or_else(|p| p.into_inner().0);
        }
    }

    /// Every queued sample, oldest first.
    pub fn drain(&self) -> Vec<ImuSample> {
        self.shared.lock().samples.drain(..).collect()
    }

    /// The counters so far.
    pub fn stats(&self) -> ImuStats {
        self.shared.lock().stats
    }

    /// Collect samples for `duration` (or until `max_samples`), then return them.
    pub fn collect_for(
        &self,
        duration: Duration,
        max_samples: usize,
    ) -> Result<Vec<ImuSample>, DeviceError> {
        let deadline = Instant::now() + duration;
        let mut out = Vec::new();
        while out.len() < max_samples {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            match self.recv_timeout(left)? {
                Some(sample) => out.push(sample),
                None => break,
            }
        }
        Ok(out)
    }

    fn shutdown(&mut self) -> Result<(), DeviceError> {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(thread) = self.thread.take() {
            thread
                .join()
                .map_err(|_| DeviceError::Imu("the reader thread panicked".into()))?;
            self.channel.execute(color_command::IMU_STREAM_STOP, &[])?;
        }
        Ok(())
    }

    /// Stop the reader, then send IMU_STREAM_STOP; returns the final counters.
    pub fn stop(mut self) -> Result<ImuStats, DeviceError> {
        self.shutdown()?;
        Ok(self.stats())
    }
}

impl Drop for ImuStream {
    fn drop(&mut self) {
        // Errors cannot be returned from drop; stop() reports them for callers who care.
        let _ = self.shutdown();
    }
}

/// Fewest accelerometer samples for a gravity estimate (≈ 30 ms of data).
pub const MIN_GRAVITY_SAMPLES: usize = 50;
/// Largest standard deviation of the accelerometer magnitude, m/s², for the camera to count as
/// still. The LSM6DSM's noise is about 0.01 m/s² per sample (factory `Noise`); a hand-held or
/// vibrating camera is far above 0.15.
pub const STILL_MAGNITUDE_STD_M_S2: f64 = 0.15;

/// Gravity seen by a resting camera, and the tilt it implies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GravityEstimate {
    /// Unit vector of gravity (pointing down) in the depth camera frame (+x right, +y down, +z forward).
    pub gravity_in_depth: [f64; 3],
    /// Unit vector of gravity in the IMU frame (X back, Y left, Z down).
    pub gravity_in_imu: [f64; 3],
    /// Mean magnitude of the corrected specific force, m/s² (≈ 9.8 at rest).
    pub magnitude_m_s2: f64,
    /// Standard deviation of the magnitude over the samples, m/s².
    pub magnitude_std_m_s2: f64,
    /// Samples averaged.
    pub sample_count: usize,
    /// Mean IMU temperature, °C.
    pub temperature_c: f64,
    /// Angle between the depth camera's +y axis and gravity, degrees (0 = level and upright).
    pub tilt_deg: f64,
    /// Optical axis above the horizon, degrees (positive = looking up).
    pub pitch_up_deg: f64,
    /// Roll about the optical axis, degrees (positive = right side (+x) down).
    pub roll_right_down_deg: f64,
    /// True when the magnitude's spread is below [`STILL_MAGNITUDE_STD_M_S2`].
    pub is_still: bool,
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Estimate gravity from accelerometer samples of a resting camera. At rest the accelerometer
/// measures the specific force, which points up; gravity is its opposite. Each sample gets the
/// factory intrinsic correction at its temperature, then the mean is rotated into the depth frame.
pub fn estimate_gravity(
    samples: &[ImuSample],
    calibration: &AccelerometerCalibration,
) -> Result<GravityEstimate, DeviceError> {
    if samples.len() < MIN_GRAVITY_SAMPLES {
        return Err(DeviceError::Imu(format!(
            "need at least {MIN_GRAVITY_SAMPLES} accelerometer samples to estimate gravity, got {}",
            samples.len()
        )));
    }
    let corrected: Vec<[f64; 3]> = samples
        .iter()
        .map(|s| calibration.corrected(s.accel_m_s2.map(f64::from), f64::from(s.temperature_c)))
        .collect();
    let n = corrected.len() as f64;
    let mean: [f64; 3] = core::array::from_fn(|i| corrected.iter().map(|v| v[i]).sum::<f64>() / n);
    let magnitudes: Vec<f64> = corrected.iter().map(|&v| norm(v)).collect();
    let magnitude = magnitudes.iter().sum::<f64>() / n;
    let spread = (magnitudes
        .iter()
        .map(|m| (m - magnitude).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let mean_norm = norm(mean);
    if !mean_norm.is_finite() || mean_norm < 1.0 {
        return Err(DeviceError::Imu(format!(
            "mean accelerometer reading is {mean_norm:.3} m/s², not gravity: is the camera in free fall or the IMU broken?"
        )));
    }
    let gravity_in_imu = mean.map(|v| -v / mean_norm);
    let g = calibration.depth_from_imu_direction(gravity_in_imu);
    let g_norm = norm(g);
    let g = g.map(|v| v / g_norm);
    Ok(GravityEstimate {
        gravity_in_depth: g,
        gravity_in_imu,
        magnitude_m_s2: magnitude,
        magnitude_std_m_s2: spread,
        sample_count: samples.len(),
        temperature_c: samples
            .iter()
            .map(|s| f64::from(s.temperature_c))
            .sum::<f64>()
            / n,
        tilt_deg: g[1].clamp(-1.0, 1.0).acos().to_degrees(),
        pitch_up_deg: (-g[2]).clamp(-1.0, 1.0).asin().to_degrees(),
        roll_right_down_deg: g[0].atan2(g[1]).to_degrees(),
        is_still: spread < STILL_MAGNITUDE_STD_M_S2,
    })
}
