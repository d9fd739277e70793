//! Finding cameras on the USB bus: Azure Kinect depth (045E:097C) and colour/IMU (045E:097D)
//! devices, paired into one camera by their BOS Container ID (or, failing that, by their USB
//! serial string), and Orbbec Femto devices (VID 2BC5), which are only identified: they are driven
//! through Orbbec's SDK, not this protocol (KINECT.md §5.2, §5.3, §9).

use std::time::Duration;

use rusb::{Context, DeviceHandle, UsbContext};

use crate::device::{Camera, DeviceConfig};
use crate::error::{DeviceError, TransportError, UDEV_HINT};
use crate::protocol::{container_id_from_bos, FirmwareVersions, SyncJacks, BOS_DESCRIPTOR_TYPE};
use crate::transport::{libusb_error, RusbTransport, COLOR_MCU_ENDPOINTS, DEPTH_MCU_ENDPOINTS};

/// Microsoft's USB vendor id.
pub const MICROSOFT_VID: u16 = 0x045E;
/// Azure Kinect depth camera / depth MCU.
pub const K4A_DEPTH_PID: u16 = 0x097C;
/// Azure Kinect colour camera + colour MCU / IMU.
pub const K4A_COLOR_PID: u16 = 0x097D;
/// Orbbec's USB vendor id.
pub const ORBBEC_VID: u16 = 0x2BC5;
/// Orbbec Femto product ids and names (OrbbecSDK-K4A-Wrapper, OrbbecSDK udev rules).
pub const FEMTO_MODELS: [(u16, &str); 6] = [
    (0x066B, "Orbbec Femto Bolt"),
    (0x0669, "Orbbec Femto Mega"),
    (0x06C0, "Orbbec Femto Mega I"),
    (0x0635, "Orbbec Femto"),
    (0x0638, "Orbbec Femto W"),
    (0x0668, "Orbbec Femto Live"),
];
/// What a listing says about Femto cameras.
pub const FEMTO_NOTE: &str =
    "Orbbec Femto cameras are driven through Orbbec's SDK (OrbbecSDK or its K4A wrapper), \
not the Azure Kinect USB protocol: only the USB identity is read here";
/// Timeout of descriptor reads during discovery.
const DESCRIPTOR_TIMEOUT: Duration = Duration::from_millis(1000);
/// Bytes of the BOS header that carry its total length.
const BOS_HEADER_LEN: usize = 5;

/// What a USB device is to us.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UsbRole {
    /// Azure Kinect depth MCU (0x097C).
    KinectDepth,
    /// Azure Kinect colour / IMU MCU (0x097D).
    KinectColor,
    /// An Orbbec Femto camera, with its model name.
    Femto(&'static str),
}

/// Classify a USB device by vendor and product id; `None` for anything else (hubs included).
pub fn classify(vendor_id: u16, product_id: u16) -> Option<UsbRole> {
    match (vendor_id, product_id) {
        (MICROSOFT_VID, K4A_DEPTH_PID) => Some(UsbRole::KinectDepth),
        (MICROSOFT_VID, K4A_COLOR_PID) => Some(UsbRole::KinectColor),
        (ORBBEC_VID, pid) => FEMTO_MODELS
            .iter()
            .find(|(p, _)| *p == pid)
            .map(|(_, name)| UsbRole::Femto(name)),
        _ => None,
    }
}

/// One USB device of interest as seen during discovery.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UsbDeviceRecord {
    /// Position in the scan (to find its handle again).
    pub index: usize,
    /// What it is.
    pub role: UsbRole,
    /// "bus 2, port 1.4".
    pub location: String,
    /// The iSerialNumber string, when readable.
    pub usb_serial: Option<String>,
    /// The BOS Container ID, when readable.
    pub container_id: Option<[u8; 16]>,
    /// Why the device could not be opened, if it could not.
    pub open_error: Option<TransportError>,
}

/// The USB devices of one Azure Kinect; either may be missing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KinectUnit {
    /// The depth MCU device.
    pub depth: Option<UsbDeviceRecord>,
    /// The colour / IMU device.
    pub color: Option<UsbDeviceRecord>,
}

impl KinectUnit {
    /// The serial the USB descriptors give (the colour MCU's iSerialNumber is the camera serial).
    pub fn usb_serial(&self) -> Option<String> {
        let from = |r: &Option<UsbDeviceRecord>| r.as_ref().and_then(|r| r.usb_serial.clone());
        from(&self.color).or_else(|| from(&self.depth))
    }
}

fn same_unit(depth: &UsbDeviceRecord, color: &UsbDeviceRecord) -> bool {
    match (depth.container_id, color.container_id) {
        (Some(a), Some(b)) => a == b,
        _ => depth.usb_serial.is_some() && depth.usb_serial == color.usb_serial,
    }
}

/// Pair depth and colour devices into cameras: by Container ID as libk4a does, by USB serial when
/// a container id is unreadable. Unmatched devices become units with one side missing.
pub fn pair_kinect_devices(records: &[UsbDeviceRecord]) -> Vec<KinectUnit> {
    let mut colors: Vec<UsbDeviceRecord> = records
        .iter()
        .filter(|r| r.role == UsbRole::KinectColor)
        .cloned()
        .collect();
    let mut units = Vec::new();
    for depth in records.iter().filter(|r| r.role == UsbRole::KinectDepth) {
        let color = colors
            .iter()
            .position(|c| same_unit(depth, c))
            .map(|i| colors.remove(i));
        units.push(KinectUnit {
            depth: Some(depth.clone()),
            color,
        });
    }
    units.extend(colors.into_iter().map(|c| KinectUnit {
        depth: None,
        color: Some(c),
    }));
    units
}

/// Which family a listed camera belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraKind {
    /// Microsoft Azure Kinect DK.
    AzureKinect,
    /// Orbbec Femto Bolt / Mega / ….
    OrbbecFemto,
}

/// One camera as `skelfuse devices` shows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraListing {
    /// Family.
    pub kind: CameraKind,
    /// Model name ("Azure Kinect DK", "Orbbec Femto Bolt").
    pub model: String,
    /// Serial number, when known.
    pub serial: Option<String>,
    /// Firmware versions (Azure Kinect, when the camera could be opened).
    pub firmware: Option<FirmwareVersions>,
    /// Sync-jack state (Azure Kinect, when the camera could be opened).
    pub sync_jacks: Option<SyncJacks>,
    /// USB location(s).
    pub location: String,
    /// Why something is missing, or what to do.
    pub note: Option<String>,
}

fn open_error_note(e: &TransportError) -> String {
    match e {
        TransportError::Access => format!("permission denied: {UDEV_HINT}"),
        TransportError::Busy => {
            "in use by another program (k4aviewer, a capture process): close it first".into()
        }
        other => format!("could not be opened: {other}"),
    }
}

fn kinect_listing(
    unit: &KinectUnit,
    open_unit: &mut dyn FnMut(&KinectUnit) -> Result<Camera, DeviceError>,
) -> CameraListing {
    let locations: Vec<String> = [&unit.depth, &unit.color]
        .iter()
        .filter_map(|r| r.as_ref().map(|r| r.location.clone()))
        .collect();
    let mut listing = CameraListing {
        kind: CameraKind::AzureKinect,
        model: "Azure Kinect DK".into(),
        serial: unit.usb_serial(),
        firmware: None,
        sync_jacks: None,
        location: locations.join("; "),
        note: None,
    };
    let open_error = [&unit.depth, &unit.color]
        .iter()
        .find_map(|r| r.as_ref().and_then(|r| r.open_error.clone()));
    listing.note = match (&unit.depth, &unit.color, open_error) {
        (_, _, Some(e)) => Some(open_error_note(&e)),
        (Some(_), None, _) => Some("only the depth USB device (045e:097c) is visible; the colour/IMU device (045e:097d) is missing: replug the camera and check its power supply".into()),
        (None, Some(_), _) => Some("only the colour/IMU USB device (045e:097d) is visible; the depth device (045e:097c) is missing: replug the camera and check its power supply".into()),
        (Some(_), Some(_), None) => match open_unit(unit) {
            Ok(camera) => {
                listing.serial = Some(camera.serial().to_string());
                listing.firmware = Some(camera.firmware());
                match camera.sync_jacks() {
                    Ok(jacks) => {
                        listing.sync_jacks = Some(jacks);
                        None
                    }
                    Err(e) => Some(format!("sync jacks unreadable: {e}")),
                }
            }
            Err(e) if e.is_permission() => Some(format!("permission denied: {UDEV_HINT}")),
            Err(e) => Some(e.to_string()),
        },
        (None, None, None) => None,
    };
    listing
}

/// Turn discovered devices into camera listings, opening each complete Azure Kinect with
/// `open_unit` to read its serial, firmware and sync jacks.
pub fn listings_from(
    records: &[UsbDeviceRecord],
    mut open_unit: impl FnMut(&KinectUnit) -> Result<Camera, DeviceError>,
) -> Vec<CameraListing> {
    let mut listings: Vec<CameraListing> = pair_kinect_devices(records)
        .iter()
        .map(|unit| kinect_listing(unit, &mut open_unit))
        .collect();
    for record in records {
        if let UsbRole::Femto(model) = record.role {
            let note = match &record.open_error {
                Some(e) => format!("{FEMTO_NOTE}; {}", open_error_note(e)),
                None => FEMTO_NOTE.to_string(),
            };
            listings.push(CameraListing {
                kind: CameraKind::OrbbecFemto,
                model: model.to_string(),
                serial: record.usb_serial.clone(),
                firmware: None,
                sync_jacks: None,
                location: record.location.clone(),
                note: Some(note),
            });
        }
    }
    listings
}

/// A discovered device with its open handle (when it could be opened).
struct ScannedDevice {
    record: UsbDeviceRecord,
    handle: Option<DeviceHandle<Context>>,
}

fn read_bos(handle: &DeviceHandle<Context>) -> Option<Vec<u8>> {
    // GET_DESCRIPTOR(BOS): first the header for the total length, then the whole descriptor.
    let (request_type, request, value) = (0x80, 0x06, u16::from(BOS_DESCRIPTOR_TYPE) << 8);
    let mut header = [0u8; BOS_HEADER_LEN];
    let n = handle
        .read_control(
            request_type,
            request,
            value,
            0,
            &mut header,
            DESCRIPTOR_TIMEOUT,
        )
        .ok()?;
    let total = usize::from(u16::from_le_bytes([*header.get(2)?, *header.get(3)?]));
    if n < 4 || total < BOS_HEADER_LEN {
        return None;
    }
    let mut bos = vec![0u8; total];
    let n = handle
        .read_control(
            request_type,
            request,
            value,
            0,
            &mut bos,
            DESCRIPTOR_TIMEOUT,
        )
        .ok()?;
    bos.truncate(n);
    Some(bos)
}

fn usb_unavailable_reason(e: rusb::Error) -> String {
    let hint = if cfg!(target_os = "linux") && !std::path::Path::new("/dev/bus/usb").exists() {
        " (/dev/bus/usb does not exist: no USB devices are visible, e.g. inside a container)"
    } else {
        ""
    };
    format!("libusb could not start: {e}{hint}")
}

fn scan_usb() -> Result<Vec<ScannedDevice>, DeviceError> {
    let devices = Context::new()
        .and_then(|context| context.devices())
        .map_err(|e| DeviceError::UsbUnavailable(usb_unavailable_reason(e)))?;
    let mut scanned = Vec::new();
    for device in devices.iter() {
        let Ok(descriptor) = device.device_descriptor() else {
            continue;
        };
        let Some(role) = classify(descriptor.vendor_id(), descriptor.product_id()) else {
            continue;
        };
        let ports = device.port_numbers().unwrap_or_default();
        let ports: Vec<String> = ports.iter().map(u8::to_string).collect();
        let location = format!("bus {}, port {}", device.bus_number(), ports.join("."));
        let mut record = UsbDeviceRecord {
            index: scanned.len(),
            role,
            location,
            usb_serial: None,
            container_id: None,
            open_error: None,
        };
        let handle = match device.open() {
            Ok(handle) => {
                record.usb_serial = handle
                    .read_serial_number_string_ascii(&descriptor)
                    .ok()
                    .map(|s| s.trim().to_string())
                    .filter(|s| !s.is_empty());
                record.container_id =
                    read_bos(&handle).and_then(|bos| container_id_from_bos(&bos).ok().flatten());
                Some(handle)
            }
            Err(e) => {
                record.open_error = Some(libusb_error(e, 0, Duration::ZERO, 0));
                None
            }
        };
        scanned.push(ScannedDevice { record, handle });
    }
    Ok(scanned)
}

fn open_scanned_unit(
    scanned: &mut [ScannedDevice],
    unit: &KinectUnit,
    config: DeviceConfig,
) -> Result<Camera, DeviceError> {
    let mut claim = |record: &Option<UsbDeviceRecord>,
                     endpoints,
                     what: &str|
     -> Result<RusbTransport, DeviceError> {
        let record = record
            .as_ref()
            .ok_or_else(|| DeviceError::NotFound(format!("the {what} USB device is missing")))?;
        let handle = scanned
            .get_mut(record.index)
            .and_then(|s| s.handle.take())
            .ok_or_else(|| {
                DeviceError::NotFound(format!(
                    "the {what} USB device at {} is not open",
                    record.location
                ))
            })?;
        RusbTransport::claim(handle, endpoints).map_err(|e| {
            DeviceError::transport(
                format!("claiming the {what} interface at {}", record.location),
                e,
            )
        })
    };
    let depth = claim(&unit.depth, DEPTH_MCU_ENDPOINTS, "depth MCU")?;
    let color = claim(&unit.color, COLOR_MCU_ENDPOINTS, "colour MCU")?;
    Camera::from_transports(
        std::sync::Arc::new(depth),
        std::sync::Arc::new(color),
        config,
    )
}

/// Every Azure Kinect and Orbbec Femto camera on this machine. Azure Kinects that can be opened
/// get their serial, firmware and sync-jack state; the others get a note saying why not.
pub fn list_cameras(config: DeviceConfig) -> Result<Vec<CameraListing>, DeviceError> {
    let mut scanned = scan_usb()?;
    let records: Vec<UsbDeviceRecord> = scanned.iter().map(|s| s.record.clone()).collect();
    Ok(listings_from(&records, |unit| {
        open_scanned_unit(&mut scanned, unit, config)
    }))
}

/// Open the Azure Kinect with this serial (or the only one when `serial` is `None`).
pub(crate) fn open_camera(
    serial: Option<&str>,
    config: DeviceConfig,
) -> Result<Camera, DeviceError> {
    let mut scanned = scan_usb()?;
    let records: Vec<UsbDeviceRecord> = scanned.iter().map(|s| s.record.clone()).collect();
    let units: Vec<KinectUnit> = pair_kinect_devices(&records)
        .into_iter()
        .filter(|u| u.depth.is_some() && u.color.is_some())
        .collect();
    if units.is_empty() {
        let femto = records.iter().any(|r| matches!(r.role, UsbRole::Femto(_)));
        let why = if femto {
            format!("; a Femto camera is present: {FEMTO_NOTE}")
        } else {
            String::new()
        };
        return Err(DeviceError::NotFound(format!(
            "no Azure Kinect camera found{why}"
        )));
    }
    if serial.is_none() && units.len() > 1 {
        let serials: Vec<String> = units
            .iter()
            .map(|u| u.usb_serial().unwrap_or_else(|| "?".into()))
            .collect();
        return Err(DeviceError::NotFound(format!(
            "{} Azure Kinect cameras found ({}): name one by its serial",
            units.len(),
            serials.join(", ")
        )));
    }
    let mut errors = Vec::new();
    // Units whose USB serial already matches go first; the depth MCU's serial decides.
    let mut ordered: Vec<&KinectUnit> = units.iter().collect();
    ordered.sort_by_key(|u| serial.is_some() && u.usb_serial().as_deref() != serial);
    for unit in ordered {
        match open_scanned_unit(&mut scanned, unit, config) {
            Ok(camera) if serial.is_none_or(|s| camera.serial() == s) => return Ok(camera),
            Ok(_) => {}
            Err(e) if e.is_permission() => return Err(e),
            Err(e) => errors.push(e.to_string()),
        }
    }
    let wanted = serial.unwrap_or("?");
    let tail = if errors.is_empty() {
        String::new()
    } else {
        format!(" (errors: {})", errors.join("; "))
    };
    Err(DeviceError::NotFound(format!(
        "no Azure Kinect with serial {wanted} found{tail}"
    )))
}
