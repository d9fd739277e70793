//! The byte pipe under the device logic: a [`Transport`] moves bulk transfers to and from one USB
//! device's endpoints. [`RusbTransport`] is the real one (libusb through rusb); [`FakeTransport`]
//! is a scripted stand-in that answers like the firmware documented in KINECT.md §5, so every
//! command can be tested without a camera.

mod fake;
mod libusb;

pub use fake::{FakeFault, FakeMcu, FakeTransport, Transfer};
pub(crate) use libusb::libusb_error;
pub use libusb::RusbTransport;

use std::time::Duration;

use crate::error::TransportError;

/// Bulk transfers on one open USB device. Shared between the command caller and the IMU reader
/// thread, hence `Send + Sync` and `&self` methods (libusb allows concurrent transfers).
pub trait Transport: Send + Sync {
    /// Send `data` on an OUT endpoint; returns the bytes sent.
    fn write_bulk(
        &self,
        endpoint: u8,
        data: &[u8],
        timeout: Duration,
    ) -> Result<usize, TransportError>;
    /// Receive into `buf` from an IN endpoint; returns the bytes received.
    fn read_bulk(
        &self,
        endpoint: u8,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<usize, TransportError>;
}

/// Interface and endpoint addresses of one MCU (KINECT.md §5.3). Bit 0x80 set = device→host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct McuEndpoints {
    /// Interface number to claim.
    pub interface: u8,
    /// Command packets and write data, host→device.
    pub command_out: u8,
    /// Read data and responses, device→host.
    pub command_in: u8,
    /// Streamed data (raw depth frames or IMU packets), device→host.
    pub stream_in: u8,
}

/// The depth MCU (PID 0x097C).
pub const DEPTH_MCU_ENDPOINTS: McuEndpoints = McuEndpoints {
    interface: 0,
    command_out: 0x02,
    command_in: 0x81,
    stream_in: 0x83,
};
/// The colour MCU / IMU (PID 0x097D).
pub const COLOR_MCU_ENDPOINTS: McuEndpoints = McuEndpoints {
    interface: 2,
    command_out: 0x04,
    command_in: 0x83,
    stream_in: 0x82,
};
