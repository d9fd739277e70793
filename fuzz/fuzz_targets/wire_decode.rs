//! Fuzz the wire-frame decoder: any byte string must decode or give an error, never panic or hang;
//! whatever decodes must re-encode to exactly the same bytes (the format has one encoding per frame).
#![no_main]

use libfuzzer_sys::fuzz_target;
use skelfuse_core::wire;

fuzz_target!(|bytes: &[u8]| {
    if let Ok(frame) = wire::decode(bytes) {
        let again = wire::encode(&frame);
        assert_eq!(again.as_deref(), Ok(bytes), "decode/encode is not the identity");
    }
});
