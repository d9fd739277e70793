//! Fuzz every decoder of the Azure Kinect USB protocol (and the factory-calibration reader):
//! any byte sequence must give a value or an error, never a panic, hang or huge allocation.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    skelfuse_usb::fuzz_all_decoders(bytes);
});
