//! Fuzz the wire-frame decoder: any byte string must decode or give an error, never panic or hang;
//! whatever decodes must re-encode to exactly the same bytes (the format has one encoding per frame).
//!
//! Each input is tried as is and "re-sealed" (its last four bytes replaced by the CRC-32 of the rest),
//! so that mutations reach the checks behind the checksum instead of all dying at it.
#![no_main]

use libfuzzer_sys::fuzz_target;
use skelfuse_core::wire;

fn check(bytes: &[u8]) {
    if let Ok(frame) = wire::decode(bytes) {
        let again = wire::encode(&frame);
        assert_eq!(again.as_deref(), Ok(bytes), "decode/encode is not the identity");
    }
}

fuzz_target!(|bytes: &[u8]| {
    check(bytes);
    if bytes.len() >= wire::CHECKSUM_BYTES {
        let mut sealed = bytes.to_vec();
        let content = sealed.len() - wire::CHECKSUM_BYTES;
        let crc = wire::crc32(&sealed[..content]);
        sealed[content..].copy_from_slice(&crc.to_le_bytes());
        check(&sealed);
    }
});
