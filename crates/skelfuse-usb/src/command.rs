//! One MCU's command channel: the three-phase transaction of KINECT.md §5.4 (command packet, data
//! phase, 16-byte status) over a [`Transport`], under a per-handle lock that also owns the
//! transaction counter, exactly as libk4a's `usb_cmd_io` does.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::error::{DeviceError, ProtocolError};
use crate::protocol::{CommandPacket, Response, RESPONSE_LEN};
use crate::transport::{McuEndpoints, Transport};

/// The data phase of one transaction.
enum DataPhase<'a> {
    None,
    Read(usize),
    Write(&'a [u8]),
}

/// Commands to one MCU. Cheap to share: the transport is reference-counted.
pub struct CommandChannel {
    transport: Arc<dyn Transport>,
    endpoints: McuEndpoints,
    timeout: Duration,
    /// The next transaction id; holding the guard serialises whole transactions.
    next_transaction_id: Mutex<u32>,
    name: String,
}

impl CommandChannel {
    /// A channel named `name` (used in error messages, e.g. "depth MCU of 000583592412").
    pub fn new(
        transport: Arc<dyn Transport>,
        endpoints: McuEndpoints,
        timeout: Duration,
        name: impl Into<String>,
    ) -> Self {
        CommandChannel {
            transport,
            endpoints,
            timeout,
            next_transaction_id: Mutex::new(0),
            name: name.into(),
        }
    }

    /// The transport under the channel (the IMU reader shares it).
    pub fn transport(&self) -> Arc<dyn Transport> {
        Arc::clone(&self.transport)
    }

    /// The endpoints of the MCU.
    pub fn endpoints(&self) -> McuEndpoints {
        self.endpoints
    }

    /// The channel's name for messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Send a command with no data phase.
    pub fn execute(&self, command: u32, cmd_data: &[u8]) -> Result<(), DeviceError> {
        self.transact(command, cmd_data, DataPhase::None)
            .map(|_| ())
    }

    /// Send a read command; returns the bytes of the data phase (at most `buffer_len`).
    pub fn read(
        &self,
        command: u32,
        cmd_data: &[u8],
        buffer_len: usize,
    ) -> Result<Vec<u8>, DeviceError> {
        self.transact(command, cmd_data, DataPhase::Read(buffer_len))
    }

    /// Send a write command followed by `data` as its data phase.
    pub fn write(&self, command: u32, cmd_data: &[u8], data: &[u8]) -> Result<(), DeviceError> {
        self.transact(command, cmd_data, DataPhase::Write(data))
            .map(|_| ())
    }

    fn transact(
        &self,
        command: u32,
        cmd_data: &[u8],
        phase: DataPhase<'_>,
    ) -> Result<Vec<u8>, DeviceError> {
        let context = format!("{}: command 0x{command:08X}", self.name);
        let payload_size = match phase {
            DataPhase::None => 0,
            DataPhase::Read(n) => n,
            DataPhase::Write(data) => data.len(),
        };
        let payload_size = u32::try_from(payload_size).map_err(|_| {
            let detail = format!("{payload_size} bytes do not fit the u32 payload_size field");
            DeviceError::protocol(
                &context,
                ProtocolError::Value {
                    what: "data phase",
                    detail,
                },
            )
        })?;
        let mut next_id = self
            .next_transaction_id
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        let request = CommandPacket {
            transaction_id: *next_id,
            payload_size,
            command,
            data: cmd_data.to_vec(),
        };
        *next_id = next_id.wrapping_add(1);
        let packet = request
            .encode()
            .map_err(|e| DeviceError::protocol(&context, e))?;
        let (out, inp, timeout) = (
            self.endpoints.command_out,
            self.endpoints.command_in,
            self.timeout,
        );
        let io = |what: &str, e| DeviceError::transport(format!("{context} ({what})"), e);
        self.transport
            .write_bulk(out, &packet, timeout)
            .map_err(|e| io("sending the command", e))?;
        let data = match phase {
            DataPhase::None => Vec::new(),
            DataPhase::Write(data) => {
                self.transport
                    .write_bulk(out, data, timeout)
                    .map_err(|e| io("sending the data", e))?;
                Vec::new()
            }
            DataPhase::Read(capacity) => {
                let mut buf = vec![0u8; capacity];
                let n = self
                    .transport
                    .read_bulk(inp, &mut buf, timeout)
                    .map_err(|e| io("reading the data", e))?;
                buf.truncate(n);
                buf
            }
        };
        // One byte more than a response, so that an over-long status packet is seen as such.
        let mut status = [0u8; RESPONSE_LEN + 1];
        let n = self
            .transport
            .read_bulk(inp, &mut status, timeout)
            .map_err(|e| io("reading the status", e))?;
        Response::check(&status[..n], &request).map_err(|e| DeviceError::protocol(&context, e))?;
        Ok(data)
    }
}
