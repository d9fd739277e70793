//! Every command against the scripted fake firmware: the bytes on the wire, the decoded answers,
//! and the failure paths (bad status, wrong transaction id, short response, timeout, unplug).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::*;
use skelfuse_usb::protocol::SyncConfig;
use skelfuse_usb::protocol::{
    color_command, depth_command, CommandPacket, SyncConfigTicks, WiredSyncMode,
};
use skelfuse_usb::{DeviceError, FakeFault, ProtocolError, SyncJacks, TransportError};

fn jacks(sync_in_connected: bool, sync_out_connected: bool) -> SyncJacks {
    SyncJacks {
        sync_in_connected,
        sync_out_connected,
    }
}

#[test]
fn open_polls_versions_then_reads_the_serial_with_the_documented_bytes() {
    let fake = FakeCamera::new("{}", jacks(false, false));
    let camera = fake.open(fast_config()).unwrap();
    assert_eq!(camera.serial(), SERIAL);
    assert_eq!(camera.firmware(), versions());
    assert_eq!(camera.firmware().rgb.to_string(), "1.6.110");

    let log = fake.depth.log();
    assert_eq!(log.len(), 6, "{log:?}");
    // Transaction 0: COMPONENT_VERSION_GET with an 18-byte read buffer.
    assert_eq!(log[0].endpoint, 0x02);
    assert_eq!(
        log[0].bytes,
        [0x09, 0x20, 0x02, 0x06, 0, 0, 0, 0, 18, 0, 0, 0, 0x01, 0x02, 0, 0, 0, 0, 0, 0]
    );
    assert_eq!((log[1].endpoint, log[1].bytes.len()), (0x81, 18));
    assert_eq!(
        log[2].bytes,
        [0x00, 0xE0, 0x6F, 0x0A, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    );
    // Transaction 1: READ_PRODUCT_SN with libk4a's 255-byte buffer.
    assert_eq!(
        log[3].bytes,
        [0x09, 0x20, 0x02, 0x06, 1, 0, 0, 0, 255, 0, 0, 0, 0x15, 0x01, 0, 0, 0, 0, 0, 0]
    );
    assert_eq!(log[4].bytes, b"000583592412\0");
    assert_eq!(&log[5].bytes[4..8], &[1, 0, 0, 0]);
}

#[test]
fn transaction_ids_count_up_per_handle() {
    let fake = FakeCamera::new("{}", jacks(true, false));
    let camera = fake.open(fast_config()).unwrap();
    for _ in 0..3 {
        camera.sync_jacks().unwrap();
    }
    let depth_ids: Vec<u32> = fake
        .depth
        .commands()
        .iter()
        .map(|c| c.transaction_id)
        .collect();
    let color_ids: Vec<u32> = fake
        .color
        .commands()
        .iter()
        .map(|c| c.transaction_id)
        .collect();
    assert_eq!(depth_ids, [0, 1]);
    assert_eq!(color_ids, [0, 1, 2]);
}

#[test]
fn sync_jack_states_are_read_from_the_colour_mcu() {
    for (sync_in, sync_out) in [(false, false), (true, false), (false, true), (true, true)] {
        let fake = FakeCamera::new("{}", jacks(sync_in, sync_out));
        let got = fake.open(fast_config()).unwrap().sync_jacks().unwrap();
        assert_eq!(got, jacks(sync_in, sync_out));
        let command: &CommandPacket = &fake.color.commands()[0];
        assert_eq!(
            (command.command, command.payload_size),
            (color_command::GET_JACK_STATE, 1)
        );
        assert_eq!(fake.color.log()[0].endpoint, 0x04);
        assert_eq!(fake.color.log()[1].endpoint, 0x83);
    }
}

#[test]
fn real_factory_calibration_comes_back_verbatim() {
    let Some(text) = real_calibration() else {
        return;
    };
    let fake = FakeCamera::new(&text, jacks(false, false));
    let got = fake
        .open(fast_config())
        .unwrap()
        .calibration_json()
        .unwrap();
    assert_eq!(got, text.trim());
    let reads: Vec<u32> = fake
        .depth
        .commands()
        .iter()
        .filter(|c| c.command == depth_command::READ_CALIBRATION_DATA)
        .map(|c| c.payload_size)
        .collect();
    assert_eq!(reads, [10 * 1024], "7.8 KB fits the first 10 KiB buffer");
}

#[test]
fn calibration_buffer_grows_by_5_kib_until_the_text_fits() {
    // 16 KiB of JSON fills the 10 and 15 KiB buffers; the 20 KiB one has room to spare.
    let text = format!("{{\"pad\": \"{}\"}}", "x".repeat(16 * 1024));
    let fake = FakeCamera::new(&text, jacks(false, false));
    let got = fake
        .open(fast_config())
        .unwrap()
        .calibration_json()
        .unwrap();
    assert_eq!(got, text);
    let reads: Vec<u32> = fake
        .depth
        .commands()
        .iter()
        .filter(|c| c.command == depth_command::READ_CALIBRATION_DATA)
        .map(|c| c.payload_size)
        .collect();
    assert_eq!(reads, [10_240, 15_360, 20_480]);
}

#[test]
fn calibration_that_never_fits_is_an_error() {
    let text = format!("{{\"pad\": \"{}\"}}", "x".repeat(64 * 1024));
    let fake = FakeCamera::new(&text, jacks(false, false));
    let err = fake
        .open(fast_config())
        .unwrap()
        .calibration_json()
        .unwrap_err();
    assert!(err.to_string().contains("after 10 tries"), "{err}");
}

#[test]
fn sync_config_goes_out_as_13_packed_bytes() {
    let fake = FakeCamera::new("{}", jacks(true, true));
    let camera = fake.open(fast_config()).unwrap();
    let config = SyncConfig {
        mode: WiredSyncMode::Subordinate,
        subordinate_delay_off_master_us: 160,
        depth_delay_off_color_us: 80,
        privacy_led: false,
    };
    camera.color_mcu().set_sync_config(&config).unwrap();
    let sent = &fake.color.commands()[0];
    assert_eq!(
        (sent.command, sent.payload_size),
        (color_command::SET_SYS_CFG, 0)
    );
    let ticks = SyncConfigTicks::decode(&sent.data).unwrap();
    assert_eq!(ticks.mode, WiredSyncMode::Subordinate);
    assert_eq!(
        (
            ticks.subordinate_delay_off_master_ticks,
            ticks.depth_delay_off_color_ticks
        ),
        (14, 7)
    );
}

#[test]
fn firmware_status_is_reported_with_its_name() {
    let fake = FakeCamera::new("{}", jacks(false, false));
    let camera = fake.open(fast_config()).unwrap();
    fake.color.inject(FakeFault::Status(0x102));
    let err = camera.sync_jacks().unwrap_err();
    assert!(
        matches!(
            err,
            DeviceError::Protocol {
                source: ProtocolError::FirmwareStatus { status: 0x102, .. },
                ..
            }
        ),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("WRONG_DEVICE_STATE") && text.contains("0x80000006") && text.contains(SERIAL),
        "{text}"
    );
    // The channel recovers: the next command works.
    assert_eq!(camera.sync_jacks().unwrap(), jacks(false, false));
}

#[test]
fn a_response_for_another_transaction_is_rejected() {
    let fake = FakeCamera::new("{}", jacks(false, false));
    let camera = fake.open(fast_config()).unwrap();
    fake.color.inject(FakeFault::WrongTransactionId);
    let err = camera.sync_jacks().unwrap_err();
    assert!(
        matches!(
            err,
            DeviceError::Protocol {
                source: ProtocolError::TransactionId {
                    expected: 0,
                    got: 1,
                    ..
                },
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn a_short_response_is_rejected() {
    let fake = FakeCamera::new("{}", jacks(false, false));
    let camera = fake.open(fast_config()).unwrap();
    fake.color.inject(FakeFault::ShortResponse);
    let err = camera.sync_jacks().unwrap_err();
    assert!(
        matches!(
            err,
            DeviceError::Protocol {
                source: ProtocolError::Length { got: 15, .. },
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn a_status_timeout_is_a_transport_error() {
    let fake = FakeCamera::new("{}", jacks(false, false));
    let camera = fake.open(fast_config()).unwrap();
    fake.depth.inject(FakeFault::Timeout);
    let err = camera.depth_mcu().serial_number().unwrap_err();
    assert!(
        matches!(
            err,
            DeviceError::Transport {
                source: TransportError::Timeout { endpoint: 0x81, .. },
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("reading the status"), "{err}");
}

#[test]
fn open_waits_until_the_firmware_stops_being_busy() {
    let fake = FakeCamera::new("{}", jacks(false, false));
    fake.depth.inject(FakeFault::Status(0x07));
    fake.depth.inject(FakeFault::Status(0x07));
    let camera = fake.open(fast_config()).unwrap();
    assert_eq!(camera.serial(), SERIAL);
    let codes: Vec<u32> = fake.depth.commands().iter().map(|c| c.command).collect();
    assert_eq!(codes, [0x201, 0x201, 0x201, 0x115]);
}

#[test]
fn open_gives_up_after_the_configured_tries() {
    let fake = FakeCamera::new("{}", jacks(false, false));
    for _ in 0..5 {
        fake.depth.inject(FakeFault::Status(0x07));
    }
    let err = fake.open(fast_config()).err().unwrap();
    assert!(err.to_string().contains("COMMAND_BUSY"), "{err}");
    assert_eq!(fake.depth.commands().len(), 5);
}

#[test]
fn an_unplugged_camera_fails_at_once_without_retries() {
    let fake = FakeCamera::new("{}", jacks(false, false));
    fake.depth.inject(FakeFault::Unplug);
    let err = fake
        .open(skelfuse_usb::DeviceConfig {
            ready_poll_interval: std::time::Duration::from_secs(5),
            ..fast_config()
        })
        .err()
        .unwrap();
    assert!(
        matches!(
            err,
            DeviceError::Transport {
                source: TransportError::NoDevice,
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn unknown_commands_get_not_implemented() {
    let fake = FakeCamera::new("{}", jacks(false, false));
    let camera = fake.open(fast_config()).unwrap();
    fake.depth
        .set_read_reply(depth_command::COMPONENT_VERSION_GET, vec![1, 2, 3]);
    let err = camera.depth_mcu().firmware_versions().unwrap_err();
    assert!(
        err.to_string().contains("expected 18 bytes, got 3"),
        "{err}"
    );
    let empty = skelfuse_usb::FakeTransport::empty(skelfuse_usb::FakeMcu::Depth);
    let mcu = skelfuse_usb::DepthMcu::new(std::sync::Arc::new(empty), fast_config(), "depth MCU");
    let err = mcu.serial_number().unwrap_err();
    assert!(err.to_string().contains("NOT_IMPLEMENTED"), "{err}");
}
