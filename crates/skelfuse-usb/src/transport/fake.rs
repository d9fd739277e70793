//! `FakeTransport`: a scripted, in-memory stand-in for one Azure Kinect MCU, for tests only in
//! spirit (it is public so the Python tests and examples can use it too). It parses every command
//! packet it receives and answers with the three documented phases (KINECT.md §5.4): read data,
//! then the 16-byte response echoing the transaction id. Replies per command are configured up
//! front; faults (timeouts, wrong ids, bad status, unplugging) can be injected for the next
//! command; every transfer is logged so tests can check the exact bytes on the wire.

use std::collections::{HashMap, VecDeque};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

use super::{McuEndpoints, Transport, COLOR_MCU_ENDPOINTS, DEPTH_MCU_ENDPOINTS};
use crate::error::TransportError;
use crate::protocol::{
    color_command, depth_command, CommandPacket, FirmwareVersions, Response, SyncJacks,
};

/// Longest the fake's stream endpoint blocks when it has nothing to deliver, so that a reader
/// thread polling it stays cheap without making tests wait.
const IDLE_STREAM_WAIT: Duration = Duration::from_millis(2);
/// Firmware status the fake returns for a command it was not given (`NOT_IMPLEMENTED`).
const STATUS_NOT_IMPLEMENTED: u32 = 0x08;

/// Which MCU the fake stands in for (decides its endpoints).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FakeMcu {
    /// Depth MCU, PID 0x097C.
    Depth,
    /// Colour MCU / IMU, PID 0x097D.
    Color,
}

/// A fault to apply to the next command the fake receives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FakeFault {
    /// The status phase times out.
    Timeout,
    /// The response carries transaction id + 1.
    WrongTransactionId,
    /// The response is 15 bytes long.
    ShortResponse,
    /// The response carries this non-zero firmware status.
    Status(u32),
    /// The device disappears: this and every later transfer fails with NoDevice.
    Unplug,
}

/// One logged transfer: the endpoint and the bytes sent (OUT) or delivered (IN).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Transfer {
    /// Endpoint address (0x80 set = device→host).
    pub endpoint: u8,
    /// Bytes on the wire.
    pub bytes: Vec<u8>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Reply {
    /// A read command: these bytes are its data phase.
    Data(Vec<u8>),
    /// A command without a data phase that the firmware accepts.
    Ack,
}

#[derive(Debug)]
enum Pending {
    Idle,
    ReadData {
        data: Vec<u8>,
        capacity: usize,
        response: Response,
    },
    WriteData {
        remaining: usize,
        response: Response,
    },
    Response(Response),
}

#[derive(Debug)]
struct FakeState {
    replies: HashMap<u32, Reply>,
    faults: VecDeque<FakeFault>,
    active_fault: Option<FakeFault>,
    pending: Pending,
    log: Vec<Transfer>,
    stream: VecDeque<Vec<u8>>,
    streaming: bool,
    unplugged: bool,
}

/// A scripted fake Azure Kinect MCU (see the module docs).
#[derive(Debug)]
pub struct FakeTransport {
    endpoints: McuEndpoints,
    state: Mutex<FakeState>,
}

impl FakeTransport {
    /// A fake that knows no command yet (each answers NOT_IMPLEMENTED until set).
    pub fn empty(mcu: FakeMcu) -> Self {
        let endpoints = match mcu {
            FakeMcu::Depth => DEPTH_MCU_ENDPOINTS,
            FakeMcu::Color => COLOR_MCU_ENDPOINTS,
        };
        let state = FakeState {
            replies: HashMap::new(),
            faults: VecDeque::new(),
            active_fault: None,
            pending: Pending::Idle,
            log: Vec::new(),
            stream: VecDeque::new(),
            streaming: false,
            unplugged: false,
        };
        FakeTransport {
            endpoints,
            state: Mutex::new(state),
        }
    }

    /// A depth MCU that answers the serial number, firmware versions and calibration reads.
    pub fn depth_mcu(serial: &str, versions: FirmwareVersions, calibration_json: &str) -> Self {
        let fake = FakeTransport::empty(FakeMcu::Depth);
        let mut serial_bytes = serial.as_bytes().to_vec();
        serial_bytes.push(0);
        fake.set_read_reply(depth_command::READ_PRODUCT_SN, serial_bytes);
        fake.set_read_reply(
            depth_command::COMPONENT_VERSION_GET,
            versions.encode().to_vec(),
        );
        fake.set_read_reply(
            depth_command::READ_CALIBRATION_DATA,
            calibration_json.as_bytes().to_vec(),
        );
        fake.set_ack(depth_command::RESET);
        fake
    }

    /// A colour MCU with this sync-jack state that accepts SET_SYS_CFG and the IMU commands.
    pub fn color_mcu(jacks: SyncJacks) -> Self {
        let fake = FakeTransport::empty(FakeMcu::Color);
        fake.set_read_reply(color_command::GET_JACK_STATE, vec![jacks.encode()]);
        for command in [
            color_command::SET_SYS_CFG,
            color_command::IMU_STREAM_START,
            color_command::IMU_STREAM_STOP,
            color_command::RESET,
        ] {
            fake.set_ack(command);
        }
        fake
    }

    fn state(&self) -> MutexGuard<'_, FakeState> {
        // A test thread that panicked while holding the lock leaves a usable state behind.
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Answer `command` with `data` as its read data phase.
    pub fn set_read_reply(&self, command: u32, data: Vec<u8>) {
        self.state().replies.insert(command, Reply::Data(data));
    }

    /// Accept `command` with no data phase.
    pub fn set_ack(&self, command: u32) {
        self.state().replies.insert(command, Reply::Ack);
    }

    /// Apply `fault` to the next command not yet faulted (faults queue up in order).
    pub fn inject(&self, fault: FakeFault) {
        self.state().faults.push_back(fault);
    }

    /// Queue one packet for the stream endpoint (delivered while the stream is started).
    pub fn push_stream_packet(&self, bytes: Vec<u8>) {
        self.state().stream.push_back(bytes);
    }

    /// Every transfer so far, in order.
    pub fn log(&self) -> Vec<Transfer> {
        self.state().log.clone()
    }

    /// The command packets received so far, decoded.
    pub fn commands(&self) -> Vec<CommandPacket> {
        let out = self.endpoints.command_out;
        self.state()
            .log
            .iter()
            .filter(|t| t.endpoint == out)
            .filter_map(|t| CommandPacket::decode(&t.bytes).ok())
            .collect()
    }

    /// True between IMU_STREAM_START and IMU_STREAM_STOP.
    pub fn is_streaming(&self) -> bool {
        self.state().streaming
    }

    /// Unplug the fake now: every later transfer fails with NoDevice.
    pub fn unplug(&self) {
        self.state().unplugged = true;
    }

    /// Stream packets not yet delivered.
    pub fn stream_backlog(&self) -> usize {
        self.state().stream.len()
    }
}

impl FakeState {
    fn accept_command(&mut self, packet: CommandPacket) {
        let fault = self.faults.pop_front();
        self.active_fault = fault;
        let mut response = Response {
            transaction_id: packet.transaction_id,
            status: 0,
        };
        match (self.replies.get(&packet.command), fault) {
            (_, Some(FakeFault::Status(status))) => response.status = status,
            (None, _) => response.status = STATUS_NOT_IMPLEMENTED,
            _ => {}
        }
        if fault == Some(FakeFault::WrongTransactionId) {
            response.transaction_id = response.transaction_id.wrapping_add(1);
        }
        if response.status == 0 {
            match packet.command {
                color_command::IMU_STREAM_START => self.streaming = true,
                color_command::IMU_STREAM_STOP => self.streaming = false,
                _ => {}
            }
        }
        let capacity = usize::try_from(packet.payload_size).unwrap_or(usize::MAX);
        // A failed or unknown read still gets an (empty) data phase before its status, so the
        // host's three-phase sequence stays in step [inference: real firmware not observed].
        self.pending = match self.replies.get(&packet.command) {
            Some(Reply::Ack) if capacity > 0 => Pending::WriteData {
                remaining: capacity,
                response,
            },
            Some(Reply::Data(data)) if capacity > 0 && response.status == 0 => Pending::ReadData {
                data: data.clone(),
                capacity,
                response,
            },
            _ if capacity > 0 => Pending::ReadData {
                data: Vec::new(),
                capacity,
                response,
            },
            _ => Pending::Response(response),
        };
    }

    fn response_bytes(
        &mut self,
        response: Response,
        endpoint: u8,
    ) -> Result<Vec<u8>, TransportError> {
        match self.active_fault.take() {
            Some(FakeFault::Timeout) => Err(TransportError::Timeout {
                endpoint,
                timeout: Duration::from_millis(2000),
            }),
            Some(FakeFault::ShortResponse) => Ok(response.encode()[..15].to_vec()),
            _ => Ok(response.encode().to_vec()),
        }
    }
}

fn deliver(buf: &mut [u8], bytes: &[u8]) -> usize {
    let n = bytes.len().min(buf.len());
    buf[..n].copy_from_slice(&bytes[..n]);
    n
}

impl Transport for FakeTransport {
    fn write_bulk(
        &self,
        endpoint: u8,
        data: &[u8],
        timeout: Duration,
    ) -> Result<usize, TransportError> {
        let mut state = self.state();
        if state.unplugged || state.faults.front() == Some(&FakeFault::Unplug) {
            state.unplugged = true;
            return Err(TransportError::NoDevice);
        }
        if endpoint != self.endpoints.command_out {
            return Err(TransportError::Pipe { endpoint });
        }
        state.log.push(Transfer {
            endpoint,
            bytes: data.to_vec(),
        });
        match std::mem::replace(&mut state.pending, Pending::Idle) {
            Pending::WriteData {
                remaining,
                response,
            } => {
                let left = remaining.saturating_sub(data.len());
                state.pending = if left == 0 {
                    Pending::Response(response)
                } else {
                    Pending::WriteData {
                        remaining: left,
                        response,
                    }
                };
                Ok(data.len())
            }
            Pending::Idle => match CommandPacket::decode(data) {
                Ok(packet) => {
                    state.accept_command(packet);
                    Ok(data.len())
                }
                // Real firmware stalls the endpoint on a packet it cannot parse.
                Err(_) => Err(TransportError::Pipe { endpoint }),
            },
            other => {
                // A new command while the previous transaction is unfinished: the device is out of step.
                state.pending = other;
                Err(TransportError::Timeout { endpoint, timeout })
            }
        }
    }

    fn read_bulk(
        &self,
        endpoint: u8,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<usize, TransportError> {
        let mut state = self.state();
        if state.unplugged {
            return Err(TransportError::NoDevice);
        }
        if endpoint == self.endpoints.stream_in && endpoint != self.endpoints.command_in {
            let packet = if state.streaming {
                state.stream.pop_front()
            } else {
                None
            };
            return match packet {
                Some(bytes) => {
                    let n = deliver(buf, &bytes);
                    state.log.push(Transfer {
                        endpoint,
                        bytes: bytes[..n].to_vec(),
                    });
                    Ok(n)
                }
                None => {
                    drop(state);
                    std::thread::sleep(timeout.min(IDLE_STREAM_WAIT));
                    Err(TransportError::Timeout { endpoint, timeout })
                }
            };
        }
        if endpoint != self.endpoints.command_in {
            return Err(TransportError::Pipe { endpoint });
        }
        let bytes = match std::mem::replace(&mut state.pending, Pending::Idle) {
            Pending::ReadData {
                data,
                capacity,
                response,
            } => {
                state.pending = Pending::Response(response);
                data[..data.len().min(capacity)].to_vec()
            }
            Pending::Response(response) => state.response_bytes(response, endpoint)?,
            other => {
                state.pending = other;
                return Err(TransportError::Timeout { endpoint, timeout });
            }
        };
        let n = deliver(buf, &bytes);
        if n < bytes.len() {
            return Err(TransportError::Overflow {
                endpoint,
                buffer_len: buf.len(),
            });
        }
        state.log.push(Transfer { endpoint, bytes });
        Ok(n)
    }
}
