//! Pairing of depth and colour USB devices into cameras, Femto identification and the listing
//! notes, on synthetic discovery records with fake cameras behind them.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::*;
use skelfuse_usb::discovery::{
    classify, listings_from, pair_kinect_devices, KinectUnit, UsbDeviceRecord, UsbRole,
};
use skelfuse_usb::{Camera, CameraKind, DeviceError, FakeTransport, SyncJacks, TransportError};
use std::sync::Arc;

fn record(
    index: usize,
    role: UsbRole,
    container: Option<u8>,
    serial: Option<&str>,
) -> UsbDeviceRecord {
    UsbDeviceRecord {
        index,
        role,
        location: format!("bus 2, port {index}"),
        usb_serial: serial.map(str::to_string),
        container_id: container.map(|c| [c; 16]),
        open_error: None,
    }
}

#[test]
fn usb_ids_are_classified() {
    assert_eq!(classify(0x045E, 0x097C), Some(UsbRole::KinectDepth));
    assert_eq!(classify(0x045E, 0x097D), Some(UsbRole::KinectColor));
    assert_eq!(classify(0x045E, 0x097A), None, "the hub is not a camera");
    assert_eq!(
        classify(0x045E, 0x097E),
        None,
        "the microphone array is not a camera"
    );
    assert_eq!(
        classify(0x2BC5, 0x066B),
        Some(UsbRole::Femto("Orbbec Femto Bolt"))
    );
    assert_eq!(
        classify(0x2BC5, 0x0669),
        Some(UsbRole::Femto("Orbbec Femto Mega"))
    );
    assert_eq!(
        classify(0x2BC5, 0x06C0),
        Some(UsbRole::Femto("Orbbec Femto Mega I"))
    );
    assert_eq!(classify(0x2BC5, 0x0001), None);
}

#[test]
fn devices_pair_by_container_id_then_by_serial() {
    let records = [
        record(0, UsbRole::KinectColor, Some(2), Some("B")),
        record(1, UsbRole::KinectDepth, Some(1), Some("A")),
        record(2, UsbRole::KinectDepth, Some(2), Some("B")),
        record(3, UsbRole::KinectColor, Some(1), Some("A")),
        record(4, UsbRole::KinectDepth, None, Some("C")),
        record(5, UsbRole::KinectColor, None, Some("C")),
        record(6, UsbRole::KinectDepth, Some(9), None),
    ];
    let units = pair_kinect_devices(&records);
    let pairs: Vec<(Option<usize>, Option<usize>)> = units
        .iter()
        .map(|u| {
            (
                u.depth.as_ref().map(|r| r.index),
                u.color.as_ref().map(|r| r.index),
            )
        })
        .collect();
    assert_eq!(
        pairs,
        [
            (Some(1), Some(3)),
            (Some(2), Some(0)),
            (Some(4), Some(5)),
            (Some(6), None)
        ]
    );
    // A container id beats an equal serial: same serial, different containers are two cameras.
    let conflicting = [
        record(0, UsbRole::KinectDepth, Some(1), Some("X")),
        record(1, UsbRole::KinectColor, Some(2), Some("X")),
    ];
    assert_eq!(pair_kinect_devices(&conflicting).len(), 2);
}

fn open_fakes(unit: &KinectUnit) -> Result<Camera, DeviceError> {
    // The container id's first byte picks the jack state, so each camera is told apart.
    let tag = unit
        .depth
        .as_ref()
        .and_then(|r| r.container_id)
        .map_or(0, |c| c[0]);
    let jacks = SyncJacks {
        sync_in_connected: tag & 1 != 0,
        sync_out_connected: tag & 2 != 0,
    };
    let serial = format!("00000{tag}");
    let depth = Arc::new(FakeTransport::depth_mcu(&serial, versions(), "{}"));
    Camera::from_transports(
        depth,
        Arc::new(FakeTransport::color_mcu(jacks)),
        fast_config(),
    )
}

#[test]
fn listings_read_serial_firmware_and_jacks_of_each_camera() {
    let records = [
        record(0, UsbRole::KinectDepth, Some(2), None),
        record(1, UsbRole::KinectColor, Some(2), None),
        record(2, UsbRole::KinectDepth, Some(1), None),
        record(3, UsbRole::KinectColor, Some(1), None),
        record(
            4,
            UsbRole::Femto("Orbbec Femto Bolt"),
            None,
            Some("CL8F5420094"),
        ),
    ];
    let listings = listings_from(&records, open_fakes);
    assert_eq!(listings.len(), 3);
    let master = &listings[0];
    assert_eq!(
        (master.kind, master.serial.as_deref()),
        (CameraKind::AzureKinect, Some("000002"))
    );
    assert_eq!(
        master.sync_jacks,
        Some(SyncJacks {
            sync_in_connected: false,
            sync_out_connected: true
        })
    );
    assert_eq!(master.firmware, Some(versions()));
    assert_eq!(master.location, "bus 2, port 0; bus 2, port 1");
    assert_eq!(master.note, None);
    assert_eq!(
        listings[1].sync_jacks,
        Some(SyncJacks {
            sync_in_connected: true,
            sync_out_connected: false
        })
    );
    let femto = &listings[2];
    assert_eq!(
        (femto.kind, femto.model.as_str(), femto.serial.as_deref()),
        (
            CameraKind::OrbbecFemto,
            "Orbbec Femto Bolt",
            Some("CL8F5420094")
        )
    );
    assert!(femto.note.as_deref().unwrap().contains("Orbbec's SDK"));
    assert_eq!((femto.firmware, femto.sync_jacks), (None, None));
}

#[test]
fn permission_errors_explain_the_udev_rule() {
    let mut depth = record(0, UsbRole::KinectDepth, None, None);
    depth.open_error = Some(TransportError::Access);
    let color = record(1, UsbRole::KinectColor, None, Some("000583592412"));
    let listings = listings_from(&[depth.clone(), color], |_| {
        panic!("must not open an inaccessible camera")
    });
    // Without a container id the unreadable depth device cannot be paired: two partial cameras.
    let notes: Vec<&str> = listings.iter().filter_map(|l| l.note.as_deref()).collect();
    assert!(
        notes
            .iter()
            .any(|n| n.contains("99-k4a.rules") && n.contains("plugdev")),
        "{notes:?}"
    );

    let mut depth = record(0, UsbRole::KinectDepth, Some(1), None);
    depth.open_error = Some(TransportError::Access);
    let color = record(1, UsbRole::KinectColor, Some(1), Some("000583592412"));
    let listings = listings_from(&[depth, color], |_| {
        panic!("must not open an inaccessible camera")
    });
    assert_eq!(listings.len(), 1);
    assert_eq!(
        listings[0].serial.as_deref(),
        Some("000583592412"),
        "the colour MCU's iSerialNumber is the serial"
    );
    assert!(listings[0]
        .note
        .as_deref()
        .unwrap()
        .contains("/etc/udev/rules.d/"));
}

#[test]
fn half_visible_cameras_and_busy_ones_get_a_note() {
    let listings = listings_from(
        &[record(0, UsbRole::KinectDepth, Some(1), None)],
        open_fakes,
    );
    assert!(listings[0]
        .note
        .as_deref()
        .unwrap()
        .contains("colour/IMU device (045e:097d) is missing"));
    let listings = listings_from(
        &[record(0, UsbRole::KinectColor, Some(1), None)],
        open_fakes,
    );
    assert!(listings[0]
        .note
        .as_deref()
        .unwrap()
        .contains("depth device (045e:097c) is missing"));
    let busy = |_: &KinectUnit| -> Result<Camera, DeviceError> {
        Err(DeviceError::transport(
            "claiming the depth MCU interface",
            TransportError::Busy,
        ))
    };
    let records = [
        record(0, UsbRole::KinectDepth, Some(1), None),
        record(1, UsbRole::KinectColor, Some(1), None),
    ];
    let listings = listings_from(&records, busy);
    assert!(
        listings[0]
            .note
            .as_deref()
            .unwrap()
            .contains("another application"),
        "{:?}",
        listings[0].note
    );
}

#[test]
fn listing_with_no_usb_or_no_camera_does_not_fail() {
    // On a machine without cameras (or without usbfs, as in a container) the listing is empty or
    // an UsbUnavailable error, never a panic.
    match skelfuse_usb::list_cameras(fast_config()) {
        Ok(listings) => assert!(listings.iter().all(|l| !l.model.is_empty())),
        Err(DeviceError::UsbUnavailable(why)) => assert!(!why.is_empty()),
        Err(other) => panic!("unexpected error {other:?}"),
    }
}
