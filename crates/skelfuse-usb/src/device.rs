//! One Azure Kinect camera: its depth MCU (serial number, firmware versions, factory calibration)
//! and its colour MCU (sync jacks, sync configuration, IMU), each behind a [`CommandChannel`].
//! [`Camera::from_transports`] runs on any [`Transport`] (the tests use the fake one);
//! [`Camera::open`] finds and opens a real camera over USB.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use crate::calibration::AccelerometerCalibration;
use crate::command::CommandChannel;
use crate::error::DeviceError;
use crate::imu::{estimate_gravity, GravityEstimate, ImuStream, ImuStreamConfig};
use crate::protocol::{
    color_command, decode_calibration_text, decode_serial, depth_command, FirmwareVersions,
    SyncConfig, SyncJacks,
};
use crate::transport::{Transport, COLOR_MCU_ENDPOINTS, DEPTH_MCU_ENDPOINTS};

/// Buffer for the serial-number read, bytes (libk4a's).
const SERIAL_BUFFER_LEN: usize = 255;
/// Buffer for the jack-state read, bytes.
const JACK_STATE_LEN: usize = 1;
/// Most samples kept for one gravity estimate (≈ 6 s at 1666 Hz).
const MAX_GRAVITY_SAMPLES: usize = 10_000;

/// Timeouts, retries and buffer sizes, with libk4a's values as defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceConfig {
    /// Timeout of every command transfer (`USB_CMD_MAX_WAIT_TIME` = 2000 ms).
    pub command_timeout: Duration,
    /// Readiness poll: COMPONENT_VERSION_GET tries after open (libk4a: 20).
    pub ready_poll_tries: u32,
    /// Pause between readiness tries (libk4a: 500 ms).
    pub ready_poll_interval: Duration,
    /// First buffer for the calibration read, bytes (libk4a: 10 KiB).
    pub calibration_initial_buffer: usize,
    /// Growth of that buffer per retry, bytes (libk4a: 5 KiB).
    pub calibration_buffer_step: usize,
    /// Calibration read tries (libk4a: 10).
    pub calibration_tries: u32,
    /// IMU stream settings.
    pub imu: ImuStreamConfig,
}

impl Default for DeviceConfig {
    fn default() -> Self {
        DeviceConfig {
            command_timeout: Duration::from_millis(2000),
            ready_poll_tries: 20,
            ready_poll_interval: Duration::from_millis(500),
            calibration_initial_buffer: 10 * 1024,
            calibration_buffer_step: 5 * 1024,
            calibration_tries: 10,
            imu: ImuStreamConfig::default(),
        }
    }
}

/// The depth MCU (PID 0x097C).
pub struct DepthMcu {
    channel: CommandChannel,
    config: DeviceConfig,
}

impl DepthMcu {
    /// Commands over `transport` (a claimed interface 0 of a 0x097C device, or a fake).
    pub fn new(
        transport: Arc<dyn Transport>,
        config: DeviceConfig,
        name: impl Into<String>,
    ) -> Self {
        DepthMcu {
            channel: CommandChannel::new(
                transport,
                DEPTH_MCU_ENDPOINTS,
                config.command_timeout,
                name,
            ),
            config,
        }
    }

    /// Read the 18-byte firmware version block.
    pub fn firmware_versions(&self) -> Result<FirmwareVersions, DeviceError> {
        let bytes = self.channel.read(
            depth_command::COMPONENT_VERSION_GET,
            &[],
            crate::protocol::FIRMWARE_VERSIONS_LEN,
        )?;
        FirmwareVersions::decode(&bytes).map_err(|e| {
            DeviceError::protocol(format!("{}: firmware versions", self.channel.name()), e)
        })
    }

    /// Poll the firmware versions until the MCU answers, as libk4a does after open.
    pub fn wait_ready(&self) -> Result<FirmwareVersions, DeviceError> {
        let tries = self.config.ready_poll_tries.max(1);
        let mut last = None;
        for attempt in 0..tries {
            match self.firmware_versions() {
                Ok(v) => return Ok(v),
                // A vanished device or refused access will not heal by waiting.
                Err(e) if is_permanent(&e) => return Err(e),
                Err(e) => last = Some(e),
            }
            if attempt + 1 < tries {
                std::thread::sleep(self.config.ready_poll_interval);
            }
        }
        Err(last.unwrap_or_else(|| DeviceError::NotFound("depth MCU did not answer".into())))
    }

    /// Read the product serial number (command 0x115).
    pub fn serial_number(&self) -> Result<String, DeviceError> {
        let bytes = self
            .channel
            .read(depth_command::READ_PRODUCT_SN, &[], SERIAL_BUFFER_LEN)?;
        decode_serial(&bytes).map_err(|e| {
            DeviceError::protocol(format!("{}: serial number", self.channel.name()), e)
        })
    }

    /// Read the factory calibration JSON text (command 0x111), growing the buffer until the text
    /// fits with room to spare (bytes read < buffer), as libk4a does.
    pub fn calibration_json(&self) -> Result<String, DeviceError> {
        let mut buffer_len = self.config.calibration_initial_buffer.max(1);
        for _ in 0..self.config.calibration_tries.max(1) {
            let bytes = self
                .channel
                .read(depth_command::READ_CALIBRATION_DATA, &[], buffer_len)?;
            if bytes.len() < buffer_len {
                return decode_calibration_text(&bytes).map_err(|e| {
                    DeviceError::protocol(
                        format!("{}: factory calibration", self.channel.name()),
                        e,
                    )
                });
            }
            buffer_len += self.config.calibration_buffer_step;
        }
        Err(DeviceError::protocol(
            format!("{}: factory calibration", self.channel.name()),
            crate::error::ProtocolError::Value {
                what: "calibration size",
                detail: format!(
                    "still filled a {buffer_len}-byte buffer after {} tries",
                    self.config.calibration_tries
                ),
            },
        ))
    }
}

fn is_permanent(e: &DeviceError) -> bool {
    use crate::error::TransportError as T;
    matches!(
        e,
        DeviceError::Transport {
            source: T::NoDevice | T::Access,
            ..
        }
    )
}

/// The colour MCU / IMU (PID 0x097D).
pub struct ColorMcu {
    channel: Arc<CommandChannel>,
    config: DeviceConfig,
    /// Set while an IMU stream of this MCU runs.
    imu_active: Arc<AtomicBool>,
}

impl ColorMcu {
    /// Commands over `transport` (a claimed interface 2 of a 0x097D device, or a fake).
    pub fn new(
        transport: Arc<dyn Transport>,
        config: DeviceConfig,
        name: impl Into<String>,
    ) -> Self {
        let channel =
            CommandChannel::new(transport, COLOR_MCU_ENDPOINTS, config.command_timeout, name);
        ColorMcu {
            channel: Arc::new(channel),
            config,
            imu_active: Arc::new(AtomicBool::new(false)),
        }
    }

    /// Which sync jacks have a cable (command 0x80000006).
    pub fn sync_jacks(&self) -> Result<SyncJacks, DeviceError> {
        let bytes = self
            .channel
            .read(color_command::GET_JACK_STATE, &[], JACK_STATE_LEN)?;
        SyncJacks::decode(&bytes)
            .map_err(|e| DeviceError::protocol(format!("{}: sync jacks", self.channel.name()), e))
    }

    /// Send the synchronisation configuration (SET_SYS_CFG); delays are quantised to 90 kHz ticks.
    pub fn set_sync_config(&self, config: &SyncConfig) -> Result<(), DeviceError> {
        let bytes = config.encode().map_err(|e| {
            DeviceError::protocol(format!("{}: sync config", self.channel.name()), e)
        })?;
        self.channel.execute(color_command::SET_SYS_CFG, &bytes)
    }

    /// Start the IMU stream on a reader thread (one at a time: a second start while one runs is
    /// an error).
    pub fn start_imu(&self) -> Result<ImuStream, DeviceError> {
        ImuStream::start_exclusive(Arc::clone(&self.channel), self.config.imu, &self.imu_active)
    }
}

/// One Azure Kinect: both MCUs, its serial number and firmware versions.
pub struct Camera {
    serial: String,
    firmware: FirmwareVersions,
    depth: DepthMcu,
    color: ColorMcu,
}

impl Camera {
    /// Wrap the two MCUs' transports: wait until the depth MCU answers, then read the serial.
    pub fn from_transports(
        depth: Arc<dyn Transport>,
        color: Arc<dyn Transport>,
        config: DeviceConfig,
    ) -> Result<Self, DeviceError> {
        let depth = DepthMcu::new(depth, config, "depth MCU");
        let firmware = depth.wait_ready()?;
        let serial = depth.serial_number()?;
        let depth = DepthMcu::new(
            depth.channel.transport(),
            config,
            format!("depth MCU of {serial}"),
        );
        let color = ColorMcu::new(color, config, format!("colour MCU of {serial}"));
        Ok(Camera {
            serial,
            firmware,
            depth,
            color,
        })
    }

    /// Find the Azure Kinect with this serial number (or the only one, if `None`) and open it.
    pub fn open(serial: Option<&str>, config: DeviceConfig) -> Result<Self, DeviceError> {
        crate::discovery::open_camera(serial, config)
    }

    /// The serial number read from the depth MCU.
    pub fn serial(&self) -> &str {
        &self.serial
    }

    /// The firmware versions read at open.
    pub fn firmware(&self) -> FirmwareVersions {
        self.firmware
    }

    /// The depth MCU.
    pub fn depth_mcu(&self) -> &DepthMcu {
        &self.depth
    }

    /// The colour MCU.
    pub fn color_mcu(&self) -> &ColorMcu {
        &self.color
    }

    /// Which sync jacks have a cable.
    pub fn sync_jacks(&self) -> Result<SyncJacks, DeviceError> {
        self.color.sync_jacks()
    }

    /// The factory calibration JSON text.
    pub fn calibration_json(&self) -> Result<String, DeviceError> {
        self.depth.calibration_json()
    }

    /// Start the IMU stream.
    pub fn start_imu(&self) -> Result<ImuStream, DeviceError> {
        self.color.start_imu()
    }

    /// Gravity in the depth frame, from `duration` of accelerometer samples and the factory IMU
    /// calibration. The camera should rest still; [`GravityEstimate::is_still`] says if it did.
    pub fn estimate_gravity(&self, duration: Duration) -> Result<GravityEstimate, DeviceError> {
        let text = self.calibration_json()?;
        let calibration = AccelerometerCalibration::from_json(&text).map_err(|detail| {
            DeviceError::Calibration {
                serial: self.serial.clone(),
                detail,
            }
        })?;
        let stream = self.start_imu()?;
        let samples = stream.collect_for(duration, MAX_GRAVITY_SAMPLES);
        let stopped = stream.stop();
        let samples = samples?;
        stopped?;
        estimate_gravity(&samples, &calibration)
    }
}
