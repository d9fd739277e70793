//! Azure Kinect and Orbbec Femto cameras over USB, without Microsoft's closed libraries: find the
//! cameras, read serial numbers, firmware versions, the factory calibration JSON and the sync-jack
//! state, stream the IMU and estimate gravity (camera tilt) from it.
//!
//! What this crate cannot do: depth and IR images need Microsoft's closed-source depth engine,
//! and skeletons need the Body Tracking SDK; capture nodes use those through the SDK. Orbbec
//! Femto cameras are identified on the bus but driven through Orbbec's SDK.
//!
//! # Layers
//! - [`protocol`]: pure byte encoding/decoding of KINECT.md §5 (fuzzed; never panics).
//! - [`transport`]: the [`Transport`] trait over bulk endpoints; [`RusbTransport`] (libusb, vendored,
//!   so no system package is needed) and [`FakeTransport`], a scripted fake firmware for tests.
//! - [`command`]: the three-phase command transaction with its transaction ids.
//! - [`device`]: one camera's depth and colour MCUs; [`imu`]: the IMU stream and gravity;
//!   [`discovery`]: enumeration and pairing; [`calibration`]: the accelerometer part of the JSON.
//!
//! # Conventions
//! Little-endian on the wire. Device timestamps are µs (from 90 kHz ticks). The depth camera
//! frame is +x right, +y down, +z forward; the IMU frame is X back, Y left, Z down. Lengths are
//! millimetres except where the factory JSON stores metres (converted on read).

#![deny(missing_docs)]

pub mod calibration;
pub mod command;
pub mod device;
pub mod discovery;
pub mod error;
pub mod imu;
pub mod protocol;
pub mod transport;

pub use calibration::AccelerometerCalibration;
pub use device::{Camera, ColorMcu, DepthMcu, DeviceConfig};
pub use discovery::{list_cameras, CameraKind, CameraListing};
pub use error::{DeviceError, ProtocolError, TransportError, UDEV_HINT};
pub use imu::{estimate_gravity, GravityEstimate, ImuStats, ImuStream, ImuStreamConfig};
pub use protocol::{FirmwareVersions, ImuSample, SyncJacks};
pub use transport::{FakeFault, FakeMcu, FakeTransport, RusbTransport, Transport};

/// Run every decoder of [`protocol`] (and the calibration reader) on `bytes`, discarding the
/// results: the body of the fuzz target and of the "random bytes never panic" test.
#[doc(hidden)]
pub fn fuzz_all_decoders(bytes: &[u8]) {
    let _ = protocol::CommandPacket::decode(bytes);
    let _ = protocol::Response::decode(bytes);
    let _ = protocol::FirmwareVersions::decode(bytes);
    let _ = protocol::decode_serial(bytes);
    let _ = protocol::decode_calibration_text(bytes);
    let _ = protocol::SyncJacks::decode(bytes);
    let _ = protocol::SyncConfigTicks::decode(bytes);
    let _ = protocol::container_id_from_bos(bytes);
    if let Ok(packet) = protocol::ImuPacket::decode(bytes) {
        let _ = packet.samples();
        let _ = packet.encode();
    }
    if let Ok(text) = std::str::from_utf8(bytes) {
        let _ = AccelerometerCalibration::from_json(text);
    }
}
