//! Helpers shared by the fake-device tests: fake cameras, real calibration text, IMU packets.
#![allow(
    dead_code,
    missing_docs,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic
)]

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use skelfuse_usb::protocol::{ComponentVersion, ImuPacket, ImuSensorHeader, RawImuSample};
use skelfuse_usb::{
    Camera, DeviceConfig, FakeTransport, FirmwareVersions, ImuStreamConfig, SyncJacks,
};

pub const SERIAL: &str = "000583592412";

/// Versions of a retail firmware (1.6.110 / 1.6.80 / 1.6.14, sensor config 6109.7).
pub fn versions() -> FirmwareVersions {
    FirmwareVersions {
        rgb: ComponentVersion {
            major: 1,
            minor: 6,
            build: 110,
        },
        depth: ComponentVersion {
            major: 1,
            minor: 6,
            build: 80,
        },
        audio: ComponentVersion {
            major: 1,
            minor: 6,
            build: 14,
        },
        depth_sensor_cfg_major: 6109,
        depth_sensor_cfg_minor: 7,
        build_config: 0,
        signature_type: 0,
    }
}

/// Fast timeouts so that failing paths do not slow the suite down.
pub fn fast_config() -> DeviceConfig {
    DeviceConfig {
        command_timeout: Duration::from_millis(50),
        ready_poll_tries: 5,
        ready_poll_interval: Duration::from_millis(1),
        imu: ImuStreamConfig {
            queue_capacity: 4096,
            read_timeout: Duration::from_millis(5),
        },
        ..DeviceConfig::default()
    }
}

/// `shared/data` beside the repository (or `SKELFUSE_SHARED_DATA`).
pub fn shared_data(parts: &[&str]) -> Option<PathBuf> {
    let base = std::env::var_os("SKELFUSE_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    let path = parts.iter().fold(base, |p, part| p.join(part));
    if path.exists() {
        Some(path)
    } else {
        eprintln!("skipping: real data not found at {}", path.display());
        None
    }
}

/// The real factory calibration of device 001514394512 (pyk4a's test asset).
pub fn real_calibration() -> Option<String> {
    let path = shared_data(&["azure_kinect_calibration", "pyk4a", "calibration.json"])?;
    std::fs::read_to_string(path).ok()
}

pub struct FakeCamera {
    pub depth: Arc<FakeTransport>,
    pub color: Arc<FakeTransport>,
}

impl FakeCamera {
    pub fn new(calibration_json: &str, jacks: SyncJacks) -> Self {
        FakeCamera {
            depth: Arc::new(FakeTransport::depth_mcu(
                SERIAL,
                versions(),
                calibration_json,
            )),
            color: Arc::new(FakeTransport::color_mcu(jacks)),
        }
    }

    pub fn open(&self, config: DeviceConfig) -> Result<Camera, skelfuse_usb::DeviceError> {
        Camera::from_transports(self.depth.clone(), self.color.clone(), config)
    }
}

/// LSM6DSM scales as the firmware reports them: 244 µg/LSB (±8 g), 70 mdps/LSB would overflow a
/// u16 in µdps, so ±1000 dps at 35 000 µdps/LSB.
pub const ACCEL_UG_PER_LSB: u16 = 244;
pub const GYRO_UDPS_PER_LSB: u16 = 35_000;

/// One IMU packet with `n` identical accelerometer samples `accel_raw` (and zero rotation).
pub fn imu_packet(first_pts: u64, n: usize, accel_raw: [i16; 3], temperature_raw: i16) -> Vec<u8> {
    let samples = |offset: u64, xyz| {
        (0..n as u64)
            .map(|i| RawImuSample {
                pts: first_pts + offset + i * 54,
                xyz,
            })
            .collect()
    };
    ImuPacket {
        temperature_reporting_rate_us: 19_230,
        temperature_sensitivity: 1000,
        temperature_raw,
        gyro: ImuSensorHeader {
            sensitivity: GYRO_UDPS_PER_LSB,
            sample_rate_us: 600,
        },
        accel: ImuSensorHeader {
            sensitivity: ACCEL_UG_PER_LSB,
            sample_rate_us: 600,
        },
        gyro_samples: samples(0, [0, 0, 0]),
        accel_samples: samples(1, accel_raw),
    }
    .encode()
    .expect("at most 8 samples")
}
