//! Pure byte encoding and decoding of the Azure Kinect USB protocol (KINECT.md §5): command
//! packets, responses, firmware status codes, the firmware version block, the serial number, the
//! sync-jack byte, the sync configuration, the BOS container id and (in [`imu`]) the IMU stream
//! packet. No I/O happens here, so every function is testable and fuzzable; a short or malformed
//! input is a [`ProtocolError`], never a panic. All fields are little-endian.

pub mod imu;
pub mod sync;

pub use imu::{ImuPacket, ImuSample, ImuSensorHeader, RawImuSample, IMU_MAX_PACKET_LEN};
pub use sync::{ticks_from_us, SyncConfig, SyncConfigTicks, SyncJacks, WiredSyncMode};

use crate::error::ProtocolError;

/// `packet_type` of every command packet (`USB_CMD_PACKET_TYPE`).
pub const COMMAND_PACKET_TYPE: u32 = 0x0602_2009;
/// `packet_type` of every response (`USB_CMD_PACKET_TYPE_RESPONSE`).
pub const RESPONSE_PACKET_TYPE: u32 = 0x0A6F_E000;
/// Bytes of the command header before the command data.
pub const COMMAND_HEADER_LEN: usize = 20;
/// Most command-data bytes a packet carries (`USB_MAX_TX_DATA`).
pub const MAX_COMMAND_DATA_LEN: usize = 128;
/// Bytes of a response packet.
pub const RESPONSE_LEN: usize = 16;
/// Bytes of the packed `depthmcu_firmware_versions_t`.
pub const FIRMWARE_VERSIONS_LEN: usize = 18;
/// Bytes of the packed `synchronization_config_t`.
pub const SYNC_CONFIG_LEN: usize = 13;
/// Device-timestamp ticks per second (the 90 kHz PTS clock).
pub const PTS_TICKS_PER_SECOND: u64 = 90_000;

/// Command codes of the depth MCU (PID 0x097C), SDK src/depth_mcu/depthcommands.h.
pub mod depth_command {
    /// Reset the depth MCU.
    pub const RESET: u32 = 0x0000_0000;
    /// Start the depth sensor.
    pub const DEPTH_START: u32 = 0x0000_0009;
    /// Stop the depth sensor.
    pub const DEPTH_STOP: u32 = 0x0000_000A;
    /// Read an NV tag (tag 2 = IR sensor calibration blob for the depth engine).
    pub const NV_DATA_GET: u32 = 0x0000_0022;
    /// Set the depth sensor mode.
    pub const DEPTH_MODE_SET: u32 = 0x0000_00E1;
    /// Start the raw depth stream.
    pub const DEPTH_STREAM_START: u32 = 0x0000_00F1;
    /// Stop the raw depth stream.
    pub const DEPTH_STREAM_STOP: u32 = 0x0000_00F2;
    /// Set the frame rate (literally 5, 15 or 30).
    pub const DEPTH_FPS_SET: u32 = 0x0000_0103;
    /// Read the factory calibration JSON text.
    pub const READ_CALIBRATION_DATA: u32 = 0x0000_0111;
    /// Read the product serial number (ASCII).
    pub const READ_PRODUCT_SN: u32 = 0x0000_0115;
    /// Read the 18-byte firmware version block; also the readiness poll.
    pub const COMPONENT_VERSION_GET: u32 = 0x0000_0201;
}

/// Command codes of the colour MCU / IMU (PID 0x097D), SDK src/color_mcu/colorcommands.h.
pub mod color_command {
    /// Reset the colour MCU.
    pub const RESET: u32 = 0x8000_0000;
    /// Write the 13-byte synchronisation configuration.
    pub const SET_SYS_CFG: u32 = 0x8000_0001;
    /// Start the IMU stream (then read EP 0x82).
    pub const IMU_STREAM_START: u32 = 0x8000_0003;
    /// Stop the IMU stream (after the bulk reads stop).
    pub const IMU_STREAM_STOP: u32 = 0x8000_0004;
    /// Read the one-byte sync-jack state.
    pub const GET_JACK_STATE: u32 = 0x8000_0006;
}

/// The documented name of a firmware status code (SDK `device_command_response_t`).
pub fn status_name(status: u32) -> &'static str {
    match status {
        0x00 => "SUCCESS",
        0x01 => "ERROR",
        0x03 => "INVALID_PARAMETER",
        0x07 => "COMMAND_BUSY",
        0x08 => "NOT_IMPLEMENTED",
        0x09 => "OUT_OF_MEMORY",
        0x0D => "PARAM_BAD_TAG",
        0x12 => "INVALID_PAYLOAD_SIZE",
        0x63 => "FAILED",
        0x101 => "WRONG_COMMAND_STATE",
        0x102 => "WRONG_DEVICE_STATE",
        0x480..=0x487 => "ADC error",
        _ => "unknown",
    }
}

/// Little-endian field reader over a byte slice; every read is bounds-checked.
pub(crate) struct LeReader<'a> {
    bytes: &'a [u8],
    offset: usize,
}

impl<'a> LeReader<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        LeReader { bytes, offset: 0 }
    }

    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let end = self.offset.checked_add(N)?;
        let chunk: [u8; N] = self.bytes.get(self.offset..end)?.try_into().ok()?;
        self.offset = end;
        Some(chunk)
    }

    pub(crate) fn u8(&mut self) -> Option<u8> {
        self.take::<1>().map(|b| b[0])
    }
    pub(crate) fn u16(&mut self) -> Option<u16> {
        self.take::<2>().map(u16::from_le_bytes)
    }
    pub(crate) fn i16(&mut self) -> Option<i16> {
        self.take::<2>().map(i16::from_le_bytes)
    }
    pub(crate) fn u32(&mut self) -> Option<u32> {
        self.take::<4>().map(u32::from_le_bytes)
    }
    pub(crate) fn i32(&mut self) -> Option<i32> {
        self.take::<4>().map(i32::from_le_bytes)
    }
    pub(crate) fn u64(&mut self) -> Option<u64> {
        self.take::<8>().map(u64::from_le_bytes)
    }
}

fn length_error(what: &'static str, expected: impl ToString, got: usize) -> ProtocolError {
    ProtocolError::Length {
        what,
        expected: expected.to_string(),
        got,
    }
}

/// A command packet: the 20-byte header plus up to 128 bytes of command parameters.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CommandPacket {
    /// Per-handle counter, echoed by the response.
    pub transaction_id: u32,
    /// Size of the data phase: the read buffer size, the bytes to write, or 0.
    pub payload_size: u32,
    /// Command code ([`depth_command`], [`color_command`]).
    pub command: u32,
    /// Command parameters (at most [`MAX_COMMAND_DATA_LEN`] bytes).
    pub data: Vec<u8>,
}

impl CommandPacket {
    /// The bytes sent on the command OUT endpoint: header then data.
    pub fn encode(&self) -> Result<Vec<u8>, ProtocolError> {
        if self.data.len() > MAX_COMMAND_DATA_LEN {
            return Err(length_error(
                "command data",
                format!("at most {MAX_COMMAND_DATA_LEN}"),
                self.data.len(),
            ));
        }
        let mut bytes = Vec::with_capacity(COMMAND_HEADER_LEN + self.data.len());
        for field in [
            COMMAND_PACKET_TYPE,
            self.transaction_id,
            self.payload_size,
            self.command,
            0,
        ] {
            bytes.extend_from_slice(&field.to_le_bytes());
        }
        bytes.extend_from_slice(&self.data);
        Ok(bytes)
    }

    /// Parse a command packet (what a device, or the fake one, receives).
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        let max = COMMAND_HEADER_LEN + MAX_COMMAND_DATA_LEN;
        if bytes.len() < COMMAND_HEADER_LEN || bytes.len() > max {
            return Err(length_error(
                "command packet",
                format!("{COMMAND_HEADER_LEN}..={max}"),
                bytes.len(),
            ));
        }
        let mut r = LeReader::new(bytes);
        let header = [r.u32(), r.u32(), r.u32(), r.u32(), r.u32()];
        let [Some(packet_type), Some(transaction_id), Some(payload_size), Some(command), Some(reserved)] =
            header
        else {
            return Err(length_error(
                "command packet",
                COMMAND_HEADER_LEN,
                bytes.len(),
            ));
        };
        if packet_type != COMMAND_PACKET_TYPE {
            return Err(ProtocolError::PacketType {
                what: "command packet",
                expected: COMMAND_PACKET_TYPE,
                got: packet_type,
            });
        }
        if reserved != 0 {
            return Err(ProtocolError::Value {
                what: "command packet reserved field",
                detail: format!("expected 0, got 0x{reserved:08X}"),
            });
        }
        let data = bytes.get(COMMAND_HEADER_LEN..).unwrap_or_default().to_vec();
        Ok(CommandPacket {
            transaction_id,
            payload_size,
            command,
            data,
        })
    }
}

/// The 16-byte status packet that ends every transaction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Response {
    /// Must echo the request's id.
    pub transaction_id: u32,
    /// 0 = success; see [`status_name`].
    pub status: u32,
}

impl Response {
    /// The 16 bytes a device sends.
    pub fn encode(&self) -> [u8; RESPONSE_LEN] {
        let mut bytes = [0u8; RESPONSE_LEN];
        let fields = [RESPONSE_PACKET_TYPE, self.transaction_id, self.status, 0];
        for (chunk, field) in bytes.chunks_exact_mut(4).zip(fields) {
            chunk.copy_from_slice(&field.to_le_bytes());
        }
        bytes
    }

    /// Parse a response; rejects any length but 16 and a wrong packet type.
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        if bytes.len() != RESPONSE_LEN {
            return Err(length_error("response packet", RESPONSE_LEN, bytes.len()));
        }
        let mut r = LeReader::new(bytes);
        let (Some(packet_type), Some(transaction_id), Some(status)) = (r.u32(), r.u32(), r.u32())
        else {
            return Err(length_error("response packet", RESPONSE_LEN, bytes.len()));
        };
        if packet_type != RESPONSE_PACKET_TYPE {
            return Err(ProtocolError::PacketType {
                what: "response packet",
                expected: RESPONSE_PACKET_TYPE,
                got: packet_type,
            });
        }
        Ok(Response {
            transaction_id,
            status,
        })
    }

    /// Accept the response to `request` exactly as libk4a does: length 16, right type, the same
    /// transaction id, then a zero status.
    pub fn check(bytes: &[u8], request: &CommandPacket) -> Result<(), ProtocolError> {
        let response = Response::decode(bytes)?;
        if response.transaction_id != request.transaction_id {
            return Err(ProtocolError::TransactionId {
                command: request.command,
                expected: request.transaction_id,
                got: response.transaction_id,
            });
        }
        if response.status != 0 {
            return Err(ProtocolError::FirmwareStatus {
                command: request.command,
                status: response.status,
                name: status_name(response.status),
            });
        }
        Ok(())
    }
}

/// Version of one firmware component: major.minor.build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ComponentVersion {
    /// Major number.
    pub major: u8,
    /// Minor number.
    pub minor: u8,
    /// Build number.
    pub build: u16,
}

impl std::fmt::Display for ComponentVersion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}.{}", self.major, self.minor, self.build)
    }
}

/// The firmware version block (`depthmcu_firmware_versions_t`, 18 bytes packed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FirmwareVersions {
    /// Colour camera / colour MCU firmware.
    pub rgb: ComponentVersion,
    /// Depth MCU firmware.
    pub depth: ComponentVersion,
    /// Microphone array firmware.
    pub audio: ComponentVersion,
    /// Depth sensor configuration major version.
    pub depth_sensor_cfg_major: u16,
    /// Depth sensor configuration minor version.
    pub depth_sensor_cfg_minor: u16,
    /// 0 release, 1 debug.
    pub build_config: u8,
    /// 0 Microsoft-signed, 1 test-signed, 2 unsigned.
    pub signature_type: u8,
}

impl FirmwareVersions {
    /// Parse the 18-byte block returned by COMPONENT_VERSION_GET.
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        if bytes.len() != FIRMWARE_VERSIONS_LEN {
            return Err(length_error(
                "firmware version block",
                FIRMWARE_VERSIONS_LEN,
                bytes.len(),
            ));
        }
        fn component(r: &mut LeReader<'_>) -> Option<ComponentVersion> {
            Some(ComponentVersion {
                major: r.u8()?,
                minor: r.u8()?,
                build: r.u16()?,
            })
        }
        let mut r = LeReader::new(bytes);
        // Struct fields are evaluated in the order written, which is the byte order.
        let parsed = (|| {
            Some(FirmwareVersions {
                rgb: component(&mut r)?,
                depth: component(&mut r)?,
                audio: component(&mut r)?,
                depth_sensor_cfg_major: r.u16()?,
                depth_sensor_cfg_minor: r.u16()?,
                build_config: r.u8()?,
                signature_type: r.u8()?,
            })
        })();
        parsed.ok_or_else(|| {
            length_error("firmware version block", FIRMWARE_VERSIONS_LEN, bytes.len())
        })
    }

    /// The 18 bytes a device sends.
    pub fn encode(&self) -> [u8; FIRMWARE_VERSIONS_LEN] {
        let mut bytes = Vec::with_capacity(FIRMWARE_VERSIONS_LEN);
        for c in [self.rgb, self.depth, self.audio] {
            bytes.push(c.major);
            bytes.push(c.minor);
            bytes.extend_from_slice(&c.build.to_le_bytes());
        }
        bytes.extend_from_slice(&self.depth_sensor_cfg_major.to_le_bytes());
        bytes.extend_from_slice(&self.depth_sensor_cfg_minor.to_le_bytes());
        bytes.push(self.build_config);
        bytes.push(self.signature_type);
        let mut out = [0u8; FIRMWARE_VERSIONS_LEN];
        out.copy_from_slice(&bytes);
        out
    }

    /// "release" or "debug" (or the raw number).
    pub fn build_config_name(&self) -> String {
        match self.build_config {
            0 => "release".into(),
            1 => "debug".into(),
            other => format!("unknown({other})"),
        }
    }

    /// "Microsoft", "test" or "unsigned" (or the raw number).
    pub fn signature_name(&self) -> String {
        match self.signature_type {
            0 => "Microsoft".into(),
            1 => "test".into(),
            2 => "unsigned".into(),
            other => format!("unknown({other})"),
        }
    }
}

/// Decode the ASCII serial number of READ_PRODUCT_SN: it ends at the first NUL; any
/// non-printable or high-bit character before it is an error (as in libk4a).
pub fn decode_serial(bytes: &[u8]) -> Result<String, ProtocolError> {
    let text = bytes.split(|&b| b == 0).next().unwrap_or_default();
    if let Some((i, &b)) = text
        .iter()
        .enumerate()
        .find(|(_, &b)| !(0x20..0x7F).contains(&b))
    {
        return Err(ProtocolError::Value {
            what: "serial number",
            detail: format!("byte {i} is 0x{b:02X}, not a printable ASCII character"),
        });
    }
    if text.is_empty() {
        return Err(ProtocolError::Value {
            what: "serial number",
            detail: "empty".into(),
        });
    }
    Ok(text.iter().map(|&b| char::from(b)).collect())
}

/// Decode the factory calibration text of READ_CALIBRATION_DATA: it ends at the first NUL (or at
/// the end of the bytes read) and must be UTF-8 JSON text (leading BOM and whitespace allowed).
pub fn decode_calibration_text(bytes: &[u8]) -> Result<String, ProtocolError> {
    let text = bytes.split(|&b| b == 0).next().unwrap_or_default();
    let text = std::str::from_utf8(text).map_err(|e| ProtocolError::Value {
        what: "factory calibration",
        detail: format!("not UTF-8 text: {e}"),
    })?;
    let body = text.trim_start_matches('\u{feff}').trim();
    if !body.starts_with('{') {
        let head: String = body.chars().take(20).collect();
        return Err(ProtocolError::Value {
            what: "factory calibration",
            detail: format!("expected a JSON object starting with '{{', got {head:?}"),
        });
    }
    Ok(body.to_string())
}

/// 90 kHz ticks to microseconds (ticks·100/9, truncated), as libk4a converts timestamps.
pub fn us_from_ticks(ticks: u64) -> u64 {
    // u128 so that ticks·100 cannot overflow for any u64 timestamp.
    (u128::from(ticks) * 100 / 9) as u64
}

/// USB descriptor type of the BOS descriptor.
pub const BOS_DESCRIPTOR_TYPE: u8 = 0x0F;
/// USB descriptor type of a device capability inside the BOS.
pub const DEVICE_CAPABILITY_DESCRIPTOR_TYPE: u8 = 0x10;
/// Device capability type of the container id (`LIBUSB_BT_CONTAINER_ID`).
pub const CONTAINER_ID_CAPABILITY: u8 = 0x04;

/// Find the 16-byte Container ID in a raw BOS descriptor (header, then device capabilities).
/// `Ok(None)` when the BOS has no container-id capability.
pub fn container_id_from_bos(bos: &[u8]) -> Result<Option<[u8; 16]>, ProtocolError> {
    let mut r = LeReader::new(bos);
    let (Some(header_len), Some(kind), Some(total_len), Some(_num_caps)) =
        (r.u8(), r.u8(), r.u16(), r.u8())
    else {
        return Err(length_error("BOS descriptor", "at least 5", bos.len()));
    };
    if kind != BOS_DESCRIPTOR_TYPE {
        return Err(ProtocolError::PacketType {
            what: "BOS descriptor",
            expected: u32::from(BOS_DESCRIPTOR_TYPE),
            got: u32::from(kind),
        });
    }
    let end = usize::from(total_len).min(bos.len());
    let mut offset = usize::from(header_len.max(5));
    while offset + 3 <= end {
        let cap_len = usize::from(bos[offset]);
        if cap_len < 3 || offset + cap_len > end {
            return Err(ProtocolError::Value {
                what: "BOS device capability",
                detail: format!(
                    "length {cap_len} at offset {offset} runs past the descriptor's {end} bytes"
                ),
            });
        }
        let cap = &bos[offset..offset + cap_len];
        if cap[1] == DEVICE_CAPABILITY_DESCRIPTOR_TYPE && cap[2] == CONTAINER_ID_CAPABILITY {
            // bLength, bDescriptorType, bDevCapabilityType, bReserved, ContainerID[16].
            let id: Option<[u8; 16]> = cap.get(4..20).and_then(|s| s.try_into().ok());
            return match id {
                Some(id) => Ok(Some(id)),
                None => Err(length_error("container id capability", 20, cap_len)),
            };
        }
        offset += cap_len;
    }
    Ok(None)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests;
