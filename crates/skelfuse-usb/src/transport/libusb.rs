//! The real transport: a claimed interface of a libusb device handle (rusb, vendored libusb).

use std::time::Duration;

use rusb::{Context, DeviceHandle};

use super::{McuEndpoints, Transport};
use crate::error::TransportError;

/// The configuration libk4a selects before claiming (KINECT.md §5.3 step 4).
const REQUIRED_CONFIGURATION: u8 = 1;

/// Map a libusb error of an operation on `endpoint` to a [`TransportError`].
pub(crate) fn libusb_error(
    e: rusb::Error,
    endpoint: u8,
    timeout: Duration,
    buffer_len: usize,
) -> TransportError {
    match e {
        rusb::Error::Timeout => TransportError::Timeout { endpoint, timeout },
        rusb::Error::Access => TransportError::Access,
        rusb::Error::NoDevice | rusb::Error::NotFound => TransportError::NoDevice,
        rusb::Error::Busy => TransportError::Busy,
        rusb::Error::Pipe => TransportError::Pipe { endpoint },
        rusb::Error::Overflow => TransportError::Overflow {
            endpoint,
            buffer_len,
        },
        other => TransportError::Other(other.to_string()),
    }
}

/// An MCU interface opened and claimed the way libk4a does; released when dropped.
pub struct RusbTransport {
    handle: DeviceHandle<Context>,
    interface: u8,
}

impl RusbTransport {
    /// Select configuration 1 if needed, detach a kernel driver if one is bound, claim the
    /// interface of `endpoints`.
    pub fn claim(
        handle: DeviceHandle<Context>,
        endpoints: McuEndpoints,
    ) -> Result<Self, TransportError> {
        let iface = endpoints.interface;
        let err = |e| libusb_error(e, 0, Duration::ZERO, 0);
        if handle.active_configuration().map_err(err)? != REQUIRED_CONFIGURATION {
            handle
                .set_active_configuration(REQUIRED_CONFIGURATION)
                .map_err(err)?;
        }
        // Kernel-driver queries are not supported on every platform: only act on a clear "yes".
        if rusb::supports_detach_kernel_driver()
            && handle.kernel_driver_active(iface).unwrap_or(false)
        {
            handle.detach_kernel_driver(iface).map_err(err)?;
        }
        handle.claim_interface(iface).map_err(err)?;
        Ok(RusbTransport {
            handle,
            interface: iface,
        })
    }
}

impl Drop for RusbTransport {
    fn drop(&mut self) {
        // Nothing useful can be done if the device is already gone.
        let _ = self.handle.release_interface(self.interface);
    }
}

impl Transport for RusbTransport {
    fn write_bulk(
        &self,
        endpoint: u8,
        data: &[u8],
        timeout: Duration,
    ) -> Result<usize, TransportError> {
        self.handle
            .write_bulk(endpoint, data, timeout)
            .map_err(|e| libusb_error(e, endpoint, timeout, data.len()))
    }

    fn read_bulk(
        &self,
        endpoint: u8,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<usize, TransportError> {
        let len = buf.len();
        self.handle
            .read_bulk(endpoint, buf, timeout)
            .map_err(|e| libusb_error(e, endpoint, timeout, len))
    }
}
