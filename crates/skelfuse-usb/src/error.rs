//! The error types of skelfuse-usb: one for pure byte decoding ([`ProtocolError`]), one for the
//! transport under it ([`TransportError`]) and one for talking to a camera ([`DeviceError`]).
//! Every message names the thing, what was expected and what came.

use std::time::Duration;

/// Where to find the udev rule that lets a normal user open the camera (KINECT.md §5.1).
pub const UDEV_HINT: &str =
    "on Linux, copy the Azure Kinect SDK's scripts/99-k4a.rules to /etc/udev/rules.d/ \
(it gives MODE \"0666\", GROUP \"plugdev\" to 045e:097a, 097b, 097c, 097d and 097e), run \
'sudo udevadm control --reload-rules && sudo udevadm trigger', then unplug and replug the camera; \
for Orbbec Femto cameras install Orbbec's 99-obsensor-libusb.rules (vendor 2bc5) the same way";

/// A byte sequence that does not follow the documented layout.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// Fewer (or more) bytes than the layout needs.
    #[error("{what}: expected {expected} bytes, got {got}")]
    Length {
        /// Which packet or block.
        what: &'static str,
        /// The length (or minimum length) the layout needs.
        expected: String,
        /// The length that came.
        got: usize,
    },
    /// The packet_type / descriptor type field is not the documented constant.
    #[error("{what}: expected type 0x{expected:08X}, got 0x{got:08X}")]
    PacketType {
        /// Which packet.
        what: &'static str,
        /// The documented constant.
        expected: u32,
        /// The value that came.
        got: u32,
    },
    /// The response does not echo the request's transaction id.
    #[error("response to command 0x{command:08X}: expected transaction id {expected}, got {got}")]
    TransactionId {
        /// The command code of the request.
        command: u32,
        /// The id the request carried.
        expected: u32,
        /// The id the response carried.
        got: u32,
    },
    /// The firmware answered with a non-zero status.
    #[error("command 0x{command:08X} failed: firmware status 0x{status:X} ({name})")]
    FirmwareStatus {
        /// The command code.
        command: u32,
        /// The status code of the response.
        status: u32,
        /// The status's documented name, or "unknown".
        name: &'static str,
    },
    /// A field holds a value the layout does not allow.
    #[error("{what}: {detail}")]
    Value {
        /// Which field.
        what: &'static str,
        /// What was wrong, with the value.
        detail: String,
    },
}

/// A failure of one USB transfer (or of the USB stack itself).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransportError {
    /// The transfer did not complete within its timeout.
    #[error("USB transfer on endpoint 0x{endpoint:02X} timed out after {timeout:?}")]
    Timeout {
        /// The endpoint address.
        endpoint: u8,
        /// The timeout that passed.
        timeout: Duration,
    },
    /// The operating system refused access to the device.
    #[error("permission denied opening the USB device; {UDEV_HINT}")]
    Access,
    /// The device was unplugged or reset.
    #[error("the USB device is gone (unplugged or reset)")]
    NoDevice,
    /// Another program (or driver) holds the interface.
    #[error("the USB device is busy: is it being used by another application (k4aviewer, a capture process)?")]
    Busy,
    /// The device stalled the endpoint.
    #[error("endpoint 0x{endpoint:02X} stalled (USB pipe error)")]
    Pipe {
        /// The endpoint address.
        endpoint: u8,
    },
    /// The device sent more bytes than the buffer holds.
    #[error("endpoint 0x{endpoint:02X} sent more data than the {buffer_len}-byte buffer holds")]
    Overflow {
        /// The endpoint address.
        endpoint: u8,
        /// The buffer size.
        buffer_len: usize,
    },
    /// Any other libusb error.
    #[error("USB error: {0}")]
    Other(String),
}

/// A failure to find, open or talk to a camera.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DeviceError {
    /// A USB transfer failed.
    #[error("{context}: {source}")]
    Transport {
        /// What was being done ("reading the serial number of 000583592412").
        context: String,
        /// The transfer error.
        source: TransportError,
    },
    /// The camera answered with bytes that break the documented layout.
    #[error("{context}: {source}")]
    Protocol {
        /// What was being done.
        context: String,
        /// The decoding error.
        source: ProtocolError,
    },
    /// No camera matches the request.
    #[error("{0}")]
    NotFound(String),
    /// The device is of a kind this crate does not drive (Orbbec Femto: use Orbbec's SDK).
    #[error("{0}")]
    Unsupported(String),
    /// The factory calibration is not the documented JSON.
    #[error("factory calibration of {serial}: {detail}")]
    Calibration {
        /// The camera's serial number.
        serial: String,
        /// What was wrong.
        detail: String,
    },
    /// The USB stack could not be initialised (no usbfs in a container, for example).
    #[error("USB is not available on this machine: {0}")]
    UsbUnavailable(String),
    /// The IMU stream is not running, or stopped with an error.
    #[error("IMU stream: {0}")]
    Imu(String),
}

impl DeviceError {
    /// Wrap a transport error with what was being done.
    pub fn transport(context: impl Into<String>, source: TransportError) -> Self {
        DeviceError::Transport {
            context: context.into(),
            source,
        }
    }

    /// Wrap a protocol error with what was being done.
    pub fn protocol(context: impl Into<String>, source: ProtocolError) -> Self {
        DeviceError::Protocol {
            context: context.into(),
            source,
        }
    }

    /// True when the cause is the operating system refusing access (the udev rule is missing).
    pub fn is_permission(&self) -> bool {
        matches!(
            self,
            DeviceError::Transport {
                source: TransportError::Access,
                ..
            }
        )
    }
}
