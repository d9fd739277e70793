//! Protocol tests: golden bytes written by hand from the layouts of KINECT.md §5, round trips,
//! and random bytes that must never panic.

use super::*;
use proptest::prelude::*;

#[test]
fn serial_read_command_matches_the_documented_header() {
    let packet = CommandPacket {
        transaction_id: 0,
        payload_size: 255,
        command: depth_command::READ_PRODUCT_SN,
        data: vec![],
    };
    let expected: Vec<u8> = vec![
        0x09, 0x20, 0x02, 0x06, // packet_type 0x06022009
        0x00, 0x00, 0x00, 0x00, // transaction id 0
        0xFF, 0x00, 0x00, 0x00, // payload_size 255 (the read buffer)
        0x15, 0x01, 0x00, 0x00, // command 0x115
        0x00, 0x00, 0x00, 0x00, // reserved
    ];
    assert_eq!(packet.encode().unwrap(), expected);
    assert_eq!(CommandPacket::decode(&expected).unwrap(), packet);
}

#[test]
fn command_data_follows_the_header_and_is_bounded() {
    let packet = CommandPacket {
        transaction_id: 7,
        payload_size: 0,
        command: depth_command::NV_DATA_GET,
        data: 2u32.to_le_bytes().to_vec(),
    };
    let bytes = packet.encode().unwrap();
    assert_eq!(bytes.len(), 24);
    assert_eq!(&bytes[20..], &[2, 0, 0, 0]);
    let too_long = CommandPacket {
        data: vec![0; 129],
        ..packet.clone()
    };
    assert!(matches!(
        too_long.encode(),
        Err(ProtocolError::Length { .. })
    ));
    let mut bad_type = bytes.clone();
    bad_type[0] = 0;
    assert!(matches!(
        CommandPacket::decode(&bad_type),
        Err(ProtocolError::PacketType { .. })
    ));
    let mut bad_reserved = bytes;
    bad_reserved[16] = 1;
    assert!(matches!(
        CommandPacket::decode(&bad_reserved),
        Err(ProtocolError::Value { .. })
    ));
    assert!(CommandPacket::decode(&[0; 19]).is_err());
}

#[test]
fn response_is_checked_like_libk4a() {
    let request = CommandPacket {
        transaction_id: 5,
        payload_size: 1,
        command: color_command::GET_JACK_STATE,
        data: vec![],
    };
    let ok = [0x00, 0xE0, 0x6F, 0x0A, 5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
    assert_eq!(
        Response::decode(&ok).unwrap(),
        Response {
            transaction_id: 5,
            status: 0
        }
    );
    assert_eq!(
        Response {
            transaction_id: 5,
            status: 0
        }
        .encode(),
        ok
    );
    Response::check(&ok, &request).unwrap();

    assert!(matches!(
        Response::check(&ok[..15], &request),
        Err(ProtocolError::Length { got: 15, .. })
    ));
    let mut long = ok.to_vec();
    long.push(0);
    assert!(matches!(
        Response::check(&long, &request),
        Err(ProtocolError::Length { got: 17, .. })
    ));
    let mut wrong_id = ok;
    wrong_id[4] = 6;
    assert!(matches!(
        Response::check(&wrong_id, &request),
        Err(ProtocolError::TransactionId {
            expected: 5,
            got: 6,
            ..
        })
    ));
    let mut wrong_type = ok;
    wrong_type[3] = 0x0B;
    assert!(matches!(
        Response::check(&wrong_type, &request),
        Err(ProtocolError::PacketType { .. })
    ));
    let mut busy = ok;
    busy[8] = 0x07;
    let err = Response::check(&busy, &request).unwrap_err();
    assert!(matches!(
        err,
        ProtocolError::FirmwareStatus {
            status: 7,
            name: "COMMAND_BUSY",
            ..
        }
    ));
    assert!(err.to_string().contains("0x80000006"), "{err}");
}

#[test]
fn status_names_follow_the_table() {
    assert_eq!(status_name(0), "SUCCESS");
    assert_eq!(status_name(0x12), "INVALID_PAYLOAD_SIZE");
    assert_eq!(status_name(0x102), "WRONG_DEVICE_STATE");
    assert_eq!(status_name(0x483), "ADC error");
    assert_eq!(status_name(0x2), "unknown");
}

#[test]
fn firmware_versions_decode_the_packed_block() {
    let bytes = [
        1, 6, 110, 0, // rgb 1.6.110
        1, 6, 0x50, 0x00, // depth 1.6.80
        1, 6, 14, 0, // audio 1.6.14
        0x8E, 0x13, 27, 0, // depth sensor cfg 5006.27
        0, 0, // release, Microsoft-signed
    ];
    let v = FirmwareVersions::decode(&bytes).unwrap();
    assert_eq!(v.rgb.to_string(), "1.6.110");
    assert_eq!(v.depth.to_string(), "1.6.80");
    assert_eq!(v.audio.to_string(), "1.6.14");
    assert_eq!(
        (v.depth_sensor_cfg_major, v.depth_sensor_cfg_minor),
        (5006, 27)
    );
    assert_eq!(
        (v.build_config_name().as_str(), v.signature_name().as_str()),
        ("release", "Microsoft")
    );
    assert_eq!(v.encode(), bytes);
    assert!(FirmwareVersions::decode(&bytes[..17]).is_err());
    assert!(FirmwareVersions::decode(&[0; 19]).is_err());
}

#[test]
fn serial_stops_at_nul_and_rejects_non_printable() {
    assert_eq!(
        decode_serial(b"000583592412\0\0\xFFjunk").unwrap(),
        "000583592412"
    );
    assert_eq!(decode_serial(b"001514394512").unwrap(), "001514394512");
    assert!(decode_serial(b"0005\x8035").is_err());
    assert!(decode_serial(b"0005\n35").is_err());
    assert!(decode_serial(b"\0abc").is_err());
    assert!(decode_serial(b"").is_err());
}

#[test]
fn calibration_text_is_json_up_to_nul() {
    assert_eq!(
        decode_calibration_text(b"{\"a\":1}\0\0").unwrap(),
        "{\"a\":1}"
    );
    assert_eq!(
        decode_calibration_text("\u{feff} {}\n".as_bytes()).unwrap(),
        "{}"
    );
    assert!(decode_calibration_text(b"\xFF\xFE{").is_err());
    assert!(decode_calibration_text(b"not json").is_err());
    assert!(decode_calibration_text(b"").is_err());
}

#[test]
fn jack_state_bits() {
    let cases = [
        (0u8, false, false),
        (1, true, false),
        (2, false, true),
        (3, true, true),
        (0xFC, false, false),
    ];
    for (byte, sync_in, sync_out) in cases {
        let jacks = SyncJacks::decode(&[byte]).unwrap();
        assert_eq!(
            (jacks.sync_in_connected, jacks.sync_out_connected),
            (sync_in, sync_out),
            "byte {byte:#x}"
        );
    }
    assert_eq!(
        SyncJacks {
            sync_in_connected: true,
            sync_out_connected: true
        }
        .encode(),
        3
    );
    assert!(SyncJacks::decode(&[]).is_err());
    assert!(SyncJacks::decode(&[1, 0]).is_err());
}

#[test]
fn sync_config_quantises_delays_to_90khz_ticks() {
    // green_screen's subordinate: +160 µs sub delay (14.4 -> 14 ticks), master depth -80 µs (-7.2 -> -7).
    let config = SyncConfig {
        mode: WiredSyncMode::Master,
        subordinate_delay_off_master_us: 160,
        depth_delay_off_color_us: -80,
        privacy_led: true,
    };
    let bytes = config.encode().unwrap();
    assert_eq!(bytes, [1, 0, 0, 0, 14, 0, 0, 0, 0xF9, 0xFF, 0xFF, 0xFF, 1]);
    let ticks = SyncConfigTicks::decode(&bytes).unwrap();
    assert_eq!(ticks.mode, WiredSyncMode::Master);
    assert_eq!(
        (
            ticks.subordinate_delay_off_master_ticks,
            ticks.depth_delay_off_color_ticks
        ),
        (14, -7)
    );
    assert!(ticks.privacy_led);
    let mut bad_mode = bytes;
    bad_mode[0] = 3;
    assert!(SyncConfigTicks::decode(&bad_mode).is_err());
    assert!(SyncConfigTicks::decode(&bytes[..12]).is_err());
}

#[test]
fn timestamps_convert_from_90khz() {
    assert_eq!(us_from_ticks(90_000), 1_000_000);
    assert_eq!(us_from_ticks(1), 11);
    assert_eq!(
        us_from_ticks(u64::MAX),
        (u128::from(u64::MAX) * 100 / 9) as u64
    );
    assert_eq!(ticks_from_us(80), 7);
}

fn imu_bytes(gyro: &[(u64, [i16; 3])], accel: &[(u64, [i16; 3])]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&19_230u32.to_le_bytes()); // temperature reporting rate, µs
    b.extend_from_slice(&1000u16.to_le_bytes()); // temperature sensitivity
    b.extend_from_slice(&(10i16 * 256).to_le_bytes()); // raw temperature -> 25 °C
    b.extend_from_slice(&35_000u16.to_le_bytes()); // gyro µdps/LSB
    b.extend_from_slice(&600u32.to_le_bytes()); // gyro period µs
    b.extend_from_slice(&(gyro.len() as u32).to_le_bytes());
    b.extend_from_slice(&244u16.to_le_bytes()); // accel µg/LSB
    b.extend_from_slice(&600u32.to_le_bytes());
    b.extend_from_slice(&(accel.len() as u32).to_le_bytes());
    for (pts, xyz) in gyro.iter().chain(accel) {
        b.extend_from_slice(&pts.to_le_bytes());
        for v in xyz {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    b
}

#[test]
fn imu_packet_gyro_comes_before_accel() {
    let bytes = imu_bytes(&[(90_000, [100, -100, 0])], &[(90_009, [0, 0, -4096])]);
    assert_eq!(bytes.len(), 28 + 2 * 14);
    let packet = ImuPacket::decode(&bytes).unwrap();
    assert_eq!(
        packet.gyro_samples,
        vec![RawImuSample {
            pts: 90_000,
            xyz: [100, -100, 0]
        }]
    );
    assert_eq!(
        packet.accel_samples,
        vec![RawImuSample {
            pts: 90_009,
            xyz: [0, 0, -4096]
        }]
    );
    assert_eq!(packet.encode().unwrap(), bytes);
    let samples = packet.samples();
    assert_eq!(samples.len(), 1);
    let s = samples[0];
    assert!((s.temperature_c - 25.0).abs() < 1e-6);
    assert_eq!(
        (s.gyro_timestamp_us, s.accel_timestamp_us),
        (1_000_000, 1_000_100)
    );
    // -4096 × 244 µg × 9.81 / 1e6 = -9.8044 m/s².
    assert!(
        (s.accel_m_s2[2] + 9.804_4).abs() < 1e-3,
        "{:?}",
        s.accel_m_s2
    );
    // 100 × 35000 µdps = 3.5 dps = 0.061087 rad/s.
    assert!(
        (s.gyro_rad_s[0] - 0.061_087).abs() < 1e-5,
        "{:?}",
        s.gyro_rad_s
    );
}

#[test]
fn full_imu_packet_is_252_bytes_and_pairs_to_the_shorter_count() {
    let eight: Vec<(u64, [i16; 3])> = (0..8).map(|i| (i * 54, [i as i16; 3])).collect();
    let bytes = imu_bytes(&eight, &eight[..7]);
    let packet = ImuPacket::decode(&bytes).unwrap();
    assert_eq!(packet.samples().len(), 7);
    let full = imu_bytes(&eight, &eight);
    assert_eq!(full.len(), IMU_MAX_PACKET_LEN);
    let mut padded = full.clone();
    padded.extend_from_slice(&[0xAA; 4]);
    assert_eq!(
        ImuPacket::decode(&padded).unwrap(),
        ImuPacket::decode(&full).unwrap()
    );
}

#[test]
fn malformed_imu_packets_are_errors() {
    assert!(ImuPacket::decode(&[0; 27]).is_err());
    let mut nine = imu_bytes(&[], &[]);
    nine[14..18].copy_from_slice(&9u32.to_le_bytes());
    assert!(matches!(
        ImuPacket::decode(&nine),
        Err(ProtocolError::Value { .. })
    ));
    let truncated = imu_bytes(&[(1, [1, 2, 3])], &[(1, [1, 2, 3])]);
    let err = ImuPacket::decode(&truncated[..truncated.len() - 1]).unwrap_err();
    assert!(err.to_string().contains("56 for 1 gyro + 1 accel"), "{err}");
}

fn bos_with(caps: &[Vec<u8>]) -> Vec<u8> {
    let total: usize = 5 + caps.iter().map(Vec::len).sum::<usize>();
    let mut b = vec![
        5,
        BOS_DESCRIPTOR_TYPE,
        total as u8,
        (total >> 8) as u8,
        caps.len() as u8,
    ];
    for c in caps {
        b.extend_from_slice(c);
    }
    b
}

#[test]
fn container_id_is_found_among_capabilities() {
    let usb2_ext = vec![7, 0x10, 0x02, 0x06, 0, 0, 0];
    let mut container = vec![20, 0x10, 0x04, 0x00];
    let id: [u8; 16] = core::array::from_fn(|i| 0xA0 + i as u8);
    container.extend_from_slice(&id);
    assert_eq!(
        container_id_from_bos(&bos_with(&[usb2_ext.clone(), container])).unwrap(),
        Some(id)
    );
    assert_eq!(
        container_id_from_bos(&bos_with(std::slice::from_ref(&usb2_ext))).unwrap(),
        None
    );
    let mut bad = bos_with(std::slice::from_ref(&usb2_ext));
    bad[5] = 40; // capability longer than the descriptor
    assert!(container_id_from_bos(&bad).is_err());
    let short_container = vec![10, 0x10, 0x04, 0, 1, 2, 3, 4, 5, 6];
    assert!(container_id_from_bos(&bos_with(&[short_container])).is_err());
    assert!(container_id_from_bos(&[5, 0x01, 5, 0, 0]).is_err());
    assert!(container_id_from_bos(&[5, 0x0F]).is_err());
}

fn raw_sample() -> impl Strategy<Value = RawImuSample> {
    (any::<u64>(), any::<[i16; 3]>()).prop_map(|(pts, xyz)| RawImuSample { pts, xyz })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn command_packets_round_trip(id in any::<u32>(), size in any::<u32>(), cmd in any::<u32>(),
                                  data in proptest::collection::vec(any::<u8>(), 0..=128)) {
        let packet = CommandPacket { transaction_id: id, payload_size: size, command: cmd, data };
        let bytes = packet.encode().unwrap();
        prop_assert_eq!(bytes.len(), 20 + packet.data.len());
        prop_assert_eq!(CommandPacket::decode(&bytes).unwrap(), packet);
    }

    #[test]
    fn responses_round_trip(id in any::<u32>(), status in any::<u32>()) {
        let r = Response { transaction_id: id, status };
        prop_assert_eq!(Response::decode(&r.encode()).unwrap(), r);
    }

    #[test]
    fn firmware_versions_round_trip(bytes in any::<[u8; 18]>()) {
        prop_assert_eq!(FirmwareVersions::decode(&bytes).unwrap().encode(), bytes);
    }

    #[test]
    fn imu_packets_round_trip(t in any::<(u32, u16, i16)>(), g in any::<(u16, u32)>(), a in any::<(u16, u32)>(),
                              gyro in proptest::collection::vec(raw_sample(), 0..=8),
                              accel in proptest::collection::vec(raw_sample(), 0..=8)) {
        let packet = ImuPacket {
            temperature_reporting_rate_us: t.0, temperature_sensitivity: t.1, temperature_raw: t.2,
            gyro: ImuSensorHeader { sensitivity: g.0, sample_rate_us: g.1 },
            accel: ImuSensorHeader { sensitivity: a.0, sample_rate_us: a.1 },
            gyro_samples: gyro, accel_samples: accel,
        };
        let bytes = packet.encode().unwrap();
        prop_assert!(bytes.len() <= IMU_MAX_PACKET_LEN);
        prop_assert_eq!(ImuPacket::decode(&bytes).unwrap(), packet);
    }

    #[test]
    fn sync_config_ticks_match_integer_conversion(sub in 0u32..=66_666, depth in -66_666i32..=66_666, led in any::<bool>()) {
        let c = SyncConfig { mode: WiredSyncMode::Subordinate, subordinate_delay_off_master_us: sub,
                             depth_delay_off_color_us: depth, privacy_led: led };
        let t = SyncConfigTicks::decode(&c.encode().unwrap()).unwrap();
        prop_assert_eq!(i64::from(t.subordinate_delay_off_master_ticks), i64::from(sub) * 9 / 100);
        prop_assert_eq!(i64::from(t.depth_delay_off_color_ticks), i64::from(depth) * 9 / 100);
        prop_assert_eq!(t.privacy_led, led);
    }

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        crate::fuzz_all_decoders(&bytes);
    }
}
