//! The IMU stream packet read from the colour MCU's EP 0x82 (KINECT.md §5.6): 28 bytes of
//! metadata, then the gyro samples, then the accelerometer samples (gyro first, although it is
//! second in the metadata), each 14 bytes. Conversion to SI units follows libk4a's `imu.c`.

use super::{length_error, us_from_ticks, LeReader};
use crate::error::ProtocolError;

/// Bytes of the metadata block at the start of a packet.
pub const IMU_METADATA_LEN: usize = 28;
/// Bytes of one sample: pts u64, then x, y, z as i16.
pub const IMU_SAMPLE_LEN: usize = 14;
/// Most samples of one sensor in a packet (`IMU_MAX_*_COUNT_IN_PAYLOAD`).
pub const IMU_MAX_SAMPLES_PER_SENSOR: usize = 8;
/// Largest packet: 28 + 8·14 + 8·14 (`IMU_MAX_PAYLOAD_SIZE`).
pub const IMU_MAX_PACKET_LEN: usize =
    IMU_METADATA_LEN + 2 * IMU_MAX_SAMPLES_PER_SENSOR * IMU_SAMPLE_LEN;
/// Standard gravity as libk4a converts it, m/s² per g.
pub const LIBK4A_GRAVITY_M_S2: f32 = 9.81;
/// π exactly as libk4a spells it in the gyro conversion (3.141592f, not f32::consts::PI), so that
/// our rad/s match libk4a's to the last bit.
#[allow(clippy::approx_constant)]
const LIBK4A_PI: f32 = 3.141592;

/// One raw sample: a 90 kHz timestamp and three signed counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RawImuSample {
    /// Device timestamp, 90 kHz ticks.
    pub pts: u64,
    /// Raw x, y, z counts in the IMU frame (X back, Y left, Z down).
    pub xyz: [i16; 3],
}

/// The per-sensor part of the metadata.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ImuSensorHeader {
    /// Scale: µdps per LSB (gyro) or µg per LSB (accelerometer).
    pub sensitivity: u16,
    /// Sample period, µs.
    pub sample_rate_us: u32,
}

/// One decoded IMU stream packet.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ImuPacket {
    /// Temperature reporting period, µs.
    pub temperature_reporting_rate_us: u32,
    /// Temperature sensitivity field ("milli °C").
    pub temperature_sensitivity: u16,
    /// Raw temperature; °C = raw / 256 + 15.
    pub temperature_raw: i16,
    /// Gyro scale and rate.
    pub gyro: ImuSensorHeader,
    /// Accelerometer scale and rate.
    pub accel: ImuSensorHeader,
    /// Gyro samples, oldest first.
    pub gyro_samples: Vec<RawImuSample>,
    /// Accelerometer samples, oldest first.
    pub accel_samples: Vec<RawImuSample>,
}

/// One paired, converted sample as libk4a hands it out.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    /// IMU temperature, °C.
    pub temperature_c: f32,
    /// Accelerometer timestamp, µs of the device clock.
    pub accel_timestamp_us: u64,
    /// Specific force in the IMU frame, m/s² (at rest it points up, away from gravity).
    pub accel_m_s2: [f32; 3],
    /// Gyro timestamp, µs of the device clock.
    pub gyro_timestamp_us: u64,
    /// Angular rate in the IMU frame, rad/s.
    pub gyro_rad_s: [f32; 3],
}

fn read_samples(r: &mut LeReader<'_>, count: usize) -> Option<Vec<RawImuSample>> {
    (0..count)
        .map(|_| {
            Some(RawImuSample {
                pts: r.u64()?,
                xyz: [r.i16()?, r.i16()?, r.i16()?],
            })
        })
        .collect()
}

fn checked_count(what: &'static str, count: u32) -> Result<usize, ProtocolError> {
    match usize::try_from(count) {
        Ok(n) if n <= IMU_MAX_SAMPLES_PER_SENSOR => Ok(n),
        _ => Err(ProtocolError::Value {
            what,
            detail: format!("expected at most {IMU_MAX_SAMPLES_PER_SENSOR} samples, got {count}"),
        }),
    }
}

impl ImuPacket {
    /// Parse one bulk transfer. Trailing bytes after the announced samples are ignored (a transfer
    /// may be padded); too few bytes, or more than 8 samples of a sensor, are errors.
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        if bytes.len() < IMU_METADATA_LEN {
            return Err(length_error(
                "IMU packet",
                format!("at least {IMU_METADATA_LEN}"),
                bytes.len(),
            ));
        }
        let mut r = LeReader::new(bytes);
        let meta = (|| {
            Some((
                r.u32()?,
                r.u16()?,
                r.i16()?,
                r.u16()?,
                r.u32()?,
                r.u32()?,
                r.u16()?,
                r.u32()?,
                r.u32()?,
            ))
        })();
        let Some((t_rate, t_sens, t_raw, g_sens, g_rate, g_count, a_sens, a_rate, a_count)) = meta
        else {
            return Err(length_error(
                "IMU packet",
                format!("at least {IMU_METADATA_LEN}"),
                bytes.len(),
            ));
        };
        let g_count = checked_count("IMU packet gyro.sample_count", g_count)?;
        let a_count = checked_count("IMU packet accel.sample_count", a_count)?;
        let needed = IMU_METADATA_LEN + (g_count + a_count) * IMU_SAMPLE_LEN;
        let samples = (|| {
            Some((
                read_samples(&mut r, g_count)?,
                read_samples(&mut r, a_count)?,
            ))
        })();
        let Some((gyro_samples, accel_samples)) = samples else {
            return Err(length_error(
                "IMU packet",
                format!("{needed} for {g_count} gyro + {a_count} accel samples"),
                bytes.len(),
            ));
        };
        Ok(ImuPacket {
            temperature_reporting_rate_us: t_rate,
            temperature_sensitivity: t_sens,
            temperature_raw: t_raw,
            gyro: ImuSensorHeader {
                sensitivity: g_sens,
                sample_rate_us: g_rate,
            },
            accel: ImuSensorHeader {
                sensitivity: a_sens,
                sample_rate_us: a_rate,
            },
            gyro_samples,
            accel_samples,
        })
    }

    /// The bytes a device sends (sample counts taken from the vectors, each at most 8).
    pub fn encode(&self) -> Result<Vec<u8>, ProtocolError> {
        let g_count = self.gyro_samples.len();
        let a_count = self.accel_samples.len();
        checked_count(
            "IMU packet gyro samples",
            u32::try_from(g_count).unwrap_or(u32::MAX),
        )?;
        checked_count(
            "IMU packet accel samples",
            u32::try_from(a_count).unwrap_or(u32::MAX),
        )?;
        let mut out = Vec::with_capacity(IMU_METADATA_LEN + (g_count + a_count) * IMU_SAMPLE_LEN);
        out.extend_from_slice(&self.temperature_reporting_rate_us.to_le_bytes());
        out.extend_from_slice(&self.temperature_sensitivity.to_le_bytes());
        out.extend_from_slice(&self.temperature_raw.to_le_bytes());
        for (header, count) in [(self.gyro, g_count), (self.accel, a_count)] {
            out.extend_from_slice(&header.sensitivity.to_le_bytes());
            out.extend_from_slice(&header.sample_rate_us.to_le_bytes());
            out.extend_from_slice(&(count as u32).to_le_bytes());
        }
        for s in self.gyro_samples.iter().chain(&self.accel_samples) {
            out.extend_from_slice(&s.pts.to_le_bytes());
            for v in s.xyz {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        Ok(out)
    }

    /// IMU temperature, °C (raw / 256 + 15).
    pub fn temperature_c(&self) -> f32 {
        f32::from(self.temperature_raw) / 256.0 + 15.0
    }

    /// Angular rate of one raw gyro sample, rad/s (raw × µdps/LSB × π/180 / 10⁶).
    pub fn gyro_rad_s(&self, raw: [i16; 3]) -> [f32; 3] {
        let scale = f32::from(self.gyro.sensitivity) * LIBK4A_PI / 180.0 / 1_000_000.0;
        raw.map(|v| f32::from(v) * scale)
    }

    /// Specific force of one raw accelerometer sample, m/s² (raw × µg/LSB × 9.81 / 10⁶).
    pub fn accel_m_s2(&self, raw: [i16; 3]) -> [f32; 3] {
        let scale = f32::from(self.accel.sensitivity) * LIBK4A_GRAVITY_M_S2 / 1_000_000.0;
        raw.map(|v| f32::from(v) * scale)
    }

    /// Paired, converted samples: `gyro[i]` with `accel[i]` for `i < min(counts)`, as libk4a pairs them.
    pub fn samples(&self) -> Vec<ImuSample> {
        let temperature_c = self.temperature_c();
        self.gyro_samples
            .iter()
            .zip(&self.accel_samples)
            .map(|(g, a)| ImuSample {
                temperature_c,
                accel_timestamp_us: us_from_ticks(a.pts),
                accel_m_s2: self.accel_m_s2(a.xyz),
                gyro_timestamp_us: us_from_ticks(g.pts),
                gyro_rad_s: self.gyro_rad_s(g.xyz),
            })
            .collect()
    }
}
