//! Tests of the wire frame: known bytes, every refusal, proptest round trips and random bytes.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use proptest::prelude::*;

use super::*;

fn frame(bodies: usize, joints: usize, orientations: bool) -> WireFrame {
    let n = bodies * joints;
    WireFrame {
        camera_id: 7,
        sequence: 42,
        device_timestamp_us: 1_418_944,
        host_timestamp_us: 1_765_000_000_000_000,
        num_joints: joints,
        body_ids: (0..bodies as u32).map(|b| b + 1).collect(),
        positions_mm: (0..n * 3).map(|i| i as f32 * 0.5 - 100.0).collect(),
        orientations_wxyz: orientations.then(|| (0..n * 4).map(|i| if i % 4 == 0 { 1.0 } else { 0.0 }).collect()),
        confidence: (0..n).map(|i| (i % 4) as u8).collect(),
    }
}

/// Re-seal a tampered frame with a correct checksum, so the check after the checksum is reached.
fn reseal(bytes: &mut [u8]) {
    let content = bytes.len() - CHECKSUM_BYTES;
    let crc = crc32(&bytes[..content]);
    bytes[content..].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn crc32_matches_the_ieee_check_value() {
    // The standard check value of CRC-32/ISO-HDLC (zlib.crc32(b"123456789")).
    assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    assert_eq!(crc32(b""), 0);
}

#[test]
fn header_layout_is_as_documented() {
    let f = frame(2, 32, false);
    let bytes = encode(&f).unwrap();
    assert_eq!(bytes.len(), 48 + 2 * (4 + 32 * 13) + 4);
    assert_eq!(&bytes[0..4], b"SKFW");
    assert_eq!(u16::from_le_bytes([bytes[4], bytes[5]]), 1);
    assert_eq!(u16::from_le_bytes([bytes[6], bytes[7]]), 0);
    assert_eq!(u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize, bytes.len());
    assert_eq!(u32::from_le_bytes(bytes[12..16].try_into().unwrap()), 7);
    assert_eq!(u64::from_le_bytes(bytes[16..24].try_into().unwrap()), 42);
    assert_eq!(i64::from_le_bytes(bytes[24..32].try_into().unwrap()), 1_418_944);
    assert_eq!(u16::from_le_bytes([bytes[40], bytes[41]]), 32);
    assert_eq!(u16::from_le_bytes([bytes[42], bytes[43]]), 2);
    assert_eq!(u32::from_le_bytes(bytes[48..52].try_into().unwrap()), 1); // first body id
    assert_eq!(f32::from_le_bytes(bytes[52..56].try_into().unwrap()), -100.0);
}

#[test]
fn round_trip_with_and_without_orientations_and_empty() {
    for f in [frame(0, 32, false), frame(1, 32, true), frame(3, 25, false), frame(MAX_BODIES, MAX_JOINTS, true)] {
        let bytes = encode(&f).unwrap();
        assert_eq!(bytes.len(), f.encoded_len());
        assert!(bytes.len() <= MAX_FRAME_BYTES);
        assert_eq!(decode(&bytes).unwrap(), f);
    }
}

#[test]
fn refuses_each_kind_of_bad_frame() {
    let good = encode(&frame(1, 32, false)).unwrap();
    assert!(matches!(decode(&good[..20]), Err(WireError::TooShort { .. })));
    assert!(matches!(decode(&vec![0u8; MAX_FRAME_BYTES + 1]), Err(WireError::TooLong { .. })));

    let mut b = good.clone();
    b[0] = b'X';
    assert!(matches!(decode(&b), Err(WireError::BadMagic { .. })));

    let mut b = good.clone();
    b[4] = 2;
    assert_eq!(decode(&b), Err(WireError::UnsupportedVersion { got: 2 }));

    let mut b = good.clone();
    b[6] = 0x80;
    assert!(matches!(decode(&b), Err(WireError::UnknownFlags { .. })));

    let mut b = good.clone();
    b.push(0);
    assert!(matches!(decode(&b), Err(WireError::LengthMismatch { .. })));

    let mut b = good.clone();
    b[42] = 2; // claims two bodies
    assert!(matches!(decode(&b), Err(WireError::SizeMismatch { bodies: 2, .. })));

    let mut b = good.clone();
    b[44] = 1;
    assert!(matches!(decode(&b), Err(WireError::Reserved { got: 1 })));

    let mut b = good.clone();
    b[60] ^= 0x01; // one flipped bit in a position
    assert!(matches!(decode(&b), Err(WireError::Checksum { .. })));
}

#[test]
fn refuses_non_finite_values_and_bad_levels_even_with_a_valid_checksum() {
    let good = encode(&frame(2, 32, true)).unwrap();
    let body1 = HEADER_BYTES + body_bytes(32, true);
    // Body 1, joint 3, y = NaN.
    let mut b = good.clone();
    let at = body1 + 4 + (3 * 3 + 1) * 4;
    b[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    reseal(&mut b);
    match decode(&b) {
        Err(WireError::NotFinite { field: "position", body: 1, joint: 3, .. }) => {}
        other => panic!("expected NotFinite at body 1 joint 3, got {other:?}"),
    }
    // Body 0, joint 5, orientation x = +inf.
    let mut b = good.clone();
    let at = HEADER_BYTES + 4 + 32 * 12 + (5 * 4 + 1) * 4;
    b[at..at + 4].copy_from_slice(&f32::INFINITY.to_le_bytes());
    reseal(&mut b);
    assert!(matches!(decode(&b), Err(WireError::NotFinite { field: "orientation", body: 0, joint: 5, .. })));
    // Body 1, joint 31, confidence 9.
    let mut b = good.clone();
    let at = body1 + body_bytes(32, true) - 1;
    b[at] = 9;
    reseal(&mut b);
    assert_eq!(decode(&b), Err(WireError::BadConfidence { body: 1, joint: 31, got: 9 }));
}

#[test]
fn encoder_refuses_what_the_decoder_would() {
    let mut f = frame(1, 32, false);
    f.positions_mm[4] = f32::NAN;
    assert!(matches!(encode(&f), Err(WireError::NotFinite { .. })));
    let mut f = frame(1, 32, false);
    f.confidence.pop();
    assert!(matches!(encode(&f), Err(WireError::ArrayLength { field: "confidence", .. })));
    assert!(matches!(encode(&frame(MAX_BODIES + 1, 4, false)), Err(WireError::TooManyBodies { .. })));
    assert!(matches!(encode(&frame(1, 0, false)), Err(WireError::BadJointCount { got: 0 })));
    assert!(matches!(encode(&frame(1, MAX_JOINTS + 1, false)), Err(WireError::BadJointCount { .. })));
}

fn arb_frame() -> impl Strategy<Value = WireFrame> {
    (0usize..=4, 1usize..=40, any::<bool>()).prop_flat_map(|(b, j, with_orientations)| {
        let n = b * j;
        (
            any::<u32>(),
            any::<u64>(),
            any::<i64>(),
            any::<i64>(),
            prop::collection::vec(any::<u32>(), b),
            prop::collection::vec(-1.0e6f32..1.0e6, n * 3),
            prop::collection::vec(-1.0f32..1.0, if with_orientations { n * 4 } else { 0 }),
            prop::collection::vec(0u8..=MAX_CONFIDENCE, n),
        )
            .prop_map(move |(camera_id, sequence, device, host, body_ids, positions_mm, o, confidence)| WireFrame {
                camera_id,
                sequence,
                device_timestamp_us: device,
                host_timestamp_us: host,
                num_joints: j,
                body_ids,
                positions_mm,
                orientations_wxyz: with_orientations.then_some(o),
                confidence,
            })
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn decode_inverts_encode(f in arb_frame()) {
        let bytes = encode(&f).unwrap();
        prop_assert_eq!(bytes.len(), f.encoded_len());
        prop_assert_eq!(decode(&bytes).unwrap(), f);
    }

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let _ = decode(&bytes);
    }

    #[test]
    fn corrupted_valid_frames_never_panic_and_a_flipped_bit_is_caught(
        f in arb_frame(), at in any::<prop::sample::Index>(), bit in 0u8..8, truncate in any::<prop::sample::Index>(),
    ) {
        let bytes = encode(&f).unwrap();
        let mut flipped = bytes.clone();
        let i = at.index(flipped.len());
        flipped[i] ^= 1 << bit;
        // CRC-32 detects every single-bit error; other checks may fire first.
        prop_assert!(decode(&flipped).is_err());
        let cut = truncate.index(bytes.len());
        prop_assert!(decode(&bytes[..cut]).is_err());
    }
}
