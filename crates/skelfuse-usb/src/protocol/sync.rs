//! The sync wiring on the wire (KINECT.md §4.4, §5.5): the one-byte jack state of GET_JACK_STATE and
//! the 13-byte packed `synchronization_config_t` of SET_SYS_CFG, whose delays travel as 90 kHz
//! ticks converted with libk4a's truncating integer arithmetic.

use super::{length_error, LeReader, SYNC_CONFIG_LEN};
use crate::error::ProtocolError;

/// The sync-jack state of GET_JACK_STATE (KINECT.md §4.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SyncJacks {
    /// A cable is plugged into Sync in (bit 0).
    pub sync_in_connected: bool,
    /// A cable is plugged into Sync out (bit 1).
    pub sync_out_connected: bool,
}

impl SyncJacks {
    /// Parse the single state byte; other bits are ignored.
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        let [state] = bytes else {
            return Err(length_error("sync jack state", 1, bytes.len()));
        };
        Ok(SyncJacks {
            sync_in_connected: state & 0b01 != 0,
            sync_out_connected: state & 0b10 != 0,
        })
    }

    /// The state byte a device sends.
    pub fn encode(&self) -> u8 {
        u8::from(self.sync_in_connected) | (u8::from(self.sync_out_connected) << 1)
    }
}

/// `k4a_wired_sync_mode_t`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WiredSyncMode {
    /// No sync cable used.
    Standalone = 0,
    /// Drives Sync out; the colour camera must run.
    Master = 1,
    /// Follows Sync in and mirrors it to Sync out.
    Subordinate = 2,
}

/// The synchronisation configuration sent with SET_SYS_CFG, in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncConfig {
    /// Wired sync role.
    pub mode: WiredSyncMode,
    /// Colour capture delay after the sync pulse on a subordinate, µs (0 otherwise).
    pub subordinate_delay_off_master_us: u32,
    /// Depth capture delay relative to colour, µs (negative = depth first).
    pub depth_delay_off_color_us: i32,
    /// Streaming LED on (= !disable_streaming_indicator).
    pub privacy_led: bool,
}

/// Microseconds to 90 kHz ticks with libk4a's truncating integer arithmetic (usec·9/100).
pub fn ticks_from_us(us: i64) -> i64 {
    us * 9 / 100
}

impl SyncConfig {
    /// The 13 packed bytes of `synchronization_config_t`, delays quantised to 90 kHz ticks.
    pub fn encode(&self) -> Result<[u8; SYNC_CONFIG_LEN], ProtocolError> {
        let sub_ticks = ticks_from_us(i64::from(self.subordinate_delay_off_master_us));
        let depth_ticks = ticks_from_us(i64::from(self.depth_delay_off_color_us));
        let sub_ticks = u32::try_from(sub_ticks).map_err(|_| ProtocolError::Value {
            what: "subordinate_delay_off_master_us",
            detail: format!(
                "{} µs does not fit the u32 tick field",
                self.subordinate_delay_off_master_us
            ),
        })?;
        let depth_ticks = i32::try_from(depth_ticks).map_err(|_| ProtocolError::Value {
            what: "depth_delay_off_color_us",
            detail: format!(
                "{} µs does not fit the i32 tick field",
                self.depth_delay_off_color_us
            ),
        })?;
        let mut out = [0u8; SYNC_CONFIG_LEN];
        out[0..4].copy_from_slice(&(self.mode as u32).to_le_bytes());
        out[4..8].copy_from_slice(&sub_ticks.to_le_bytes());
        out[8..12].copy_from_slice(&depth_ticks.to_le_bytes());
        out[12] = u8::from(self.privacy_led);
        Ok(out)
    }
}

/// Decoded `synchronization_config_t` as it travels (delays in 90 kHz ticks).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncConfigTicks {
    /// Wired sync role.
    pub mode: WiredSyncMode,
    /// Subordinate colour delay, 90 kHz ticks.
    pub subordinate_delay_off_master_ticks: u32,
    /// Depth delay relative to colour, 90 kHz ticks.
    pub depth_delay_off_color_ticks: i32,
    /// Streaming LED on.
    pub privacy_led: bool,
}

impl SyncConfigTicks {
    /// Parse the 13 packed bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        if bytes.len() != SYNC_CONFIG_LEN {
            return Err(length_error(
                "sync configuration",
                SYNC_CONFIG_LEN,
                bytes.len(),
            ));
        }
        let mut r = LeReader::new(bytes);
        let (Some(mode), Some(sub), Some(depth), Some(led)) = (r.u32(), r.u32(), r.i32(), r.u8())
        else {
            return Err(length_error(
                "sync configuration",
                SYNC_CONFIG_LEN,
                bytes.len(),
            ));
        };
        let mode = match mode {
            0 => WiredSyncMode::Standalone,
            1 => WiredSyncMode::Master,
            2 => WiredSyncMode::Subordinate,
            other => {
                return Err(ProtocolError::Value {
                    what: "sync configuration mode",
                    detail: format!(
                        "expected 0 (standalone), 1 (master) or 2 (subordinate), got {other}"
                    ),
                })
            }
        };
        Ok(SyncConfigTicks {
            mode,
            subordinate_delay_off_master_ticks: sub,
            depth_delay_off_color_ticks: depth,
            privacy_led: led != 0,
        })
    }
}
