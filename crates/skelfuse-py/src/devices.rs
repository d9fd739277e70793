//! Glue for `skelfuse-usb`: list cameras, read a factory calibration, estimate gravity from the
//! IMU. USB work runs with the GIL released; every `skelfuse_usb::DeviceError` becomes a
//! `skelfuse.errors.DeviceError` here. Results are plain dicts, turned into dataclasses by
//! `skelfuse/devices.py`.

use std::sync::Arc;
use std::time::Duration;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use skelfuse_usb::discovery::{listings_from, UsbDeviceRecord, UsbRole};
use skelfuse_usb::{Camera, CameraKind, CameraListing, DeviceConfig, DeviceError, FakeTransport, FirmwareVersions, SyncJacks};

use crate::errors::{error, IntoPyErr, Kind, ResultExt};

/// Longest IMU collection accepted, seconds (the queue and the estimate are sized for this).
const MAX_IMU_SECONDS: f64 = 5.0;

impl IntoPyErr for DeviceError {
    fn into_py_err(self) -> PyErr {
        error(Kind::Device, self.to_string())
    }
}

fn firmware_dict<'py>(py: Python<'py>, v: &FirmwareVersions) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("rgb", v.rgb.to_string())?;
    d.set_item("depth", v.depth.to_string())?;
    d.set_item("audio", v.audio.to_string())?;
    d.set_item("depth_sensor_cfg", format!("{}.{}", v.depth_sensor_cfg_major, v.depth_sensor_cfg_minor))?;
    d.set_item("build", v.build_config_name())?;
    d.set_item("signature", v.signature_name())?;
    Ok(d)
}

fn listing_dict<'py>(py: Python<'py>, l: &CameraListing) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let kind = match l.kind {
        CameraKind::AzureKinect => "azure_kinect",
        CameraKind::OrbbecFemto => "orbbec_femto",
    };
    d.set_item("kind", kind)?;
    d.set_item("model", &l.model)?;
    d.set_item("serial", &l.serial)?;
    d.set_item("firmware", l.firmware.as_ref().map(|v| firmware_dict(py, v)).transpose()?)?;
    d.set_item("sync_in_connected", l.sync_jacks.map(|j| j.sync_in_connected))?;
    d.set_item("sync_out_connected", l.sync_jacks.map(|j| j.sync_out_connected))?;
    d.set_item("location", &l.location)?;
    d.set_item("note", &l.note)?;
    Ok(d)
}

/// `(cameras, note)`: one dict per camera; `note` says why USB could not be searched, else None.
#[pyfunction]
fn list_usb_cameras(py: Python<'_>) -> PyResult<(Vec<Bound<'_, PyDict>>, Option<String>)> {
    let found = py.detach(|| skelfuse_usb::list_cameras(DeviceConfig::default()));
    match found {
        Ok(listings) => Ok((listings.iter().map(|l| listing_dict(py, l)).collect::<PyResult<_>>()?, None)),
        Err(DeviceError::UsbUnavailable(why)) => Ok((Vec::new(), Some(why))),
        Err(e) => Err(e.into_py_err()),
    }
}

/// `(serial, text)`: the factory calibration JSON of the Azure Kinect `serial` (or the only one).
#[pyfunction]
#[pyo3(signature = (serial=None))]
fn read_factory_calibration(py: Python<'_>, serial: Option<String>) -> PyResult<(String, String)> {
    py.detach(|| {
        let camera = Camera::open(serial.as_deref(), DeviceConfig::default())?;
        Ok::<_, DeviceError>((camera.serial().to_string(), camera.calibration_json()?))
    })
    .py()
}

/// Gravity and tilt of the Azure Kinect `serial` from `duration_s` seconds of accelerometer data.
#[pyfunction]
#[pyo3(signature = (serial=None, duration_s=1.0))]
fn read_imu_gravity(py: Python<'_>, serial: Option<String>, duration_s: f64) -> PyResult<Bound<'_, PyDict>> {
    if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= MAX_IMU_SECONDS) {
        return Err(error(Kind::Value, format!("duration_s must be in (0, {MAX_IMU_SECONDS}] seconds, got {duration_s}")));
    }
    let (serial, g) = py
        .detach(|| {
            let camera = Camera::open(serial.as_deref(), DeviceConfig::default())?;
            let g = camera.estimate_gravity(Duration::from_secs_f64(duration_s))?;
            Ok::<_, DeviceError>((camera.serial().to_string(), g))
        })
        .py()?;
    let d = PyDict::new(py);
    d.set_item("serial", serial)?;
    d.set_item("gravity_in_depth", g.gravity_in_depth.to_vec())?;
    d.set_item("gravity_in_imu", g.gravity_in_imu.to_vec())?;
    d.set_item("magnitude_m_s2", g.magnitude_m_s2)?;
    d.set_item("magnitude_std_m_s2", g.magnitude_std_m_s2)?;
    d.set_item("sample_count", g.sample_count)?;
    d.set_item("temperature_c", g.temperature_c)?;
    d.set_item("tilt_deg", g.tilt_deg)?;
    d.set_item("pitch_up_deg", g.pitch_up_deg)?;
    d.set_item("roll_right_down_deg", g.roll_right_down_deg)?;
    d.set_item("is_still", g.is_still)?;
    Ok(d)
}

/// The listing of one fake Azure Kinect (scripted firmware, no USB) with this serial and jack
/// state: exercises the same open/read/convert path as a real camera, for tests and demos.
#[pyfunction]
#[pyo3(signature = (serial, sync_in_connected, sync_out_connected))]
fn fake_device_listing(py: Python<'_>, serial: String, sync_in_connected: bool, sync_out_connected: bool) -> PyResult<Bound<'_, PyDict>> {
    let record = |index, role| UsbDeviceRecord {
        index,
        role,
        location: "fake".into(),
        usb_serial: None,
        container_id: Some([7; 16]),
        open_error: None,
    };
    let records = [record(0, UsbRole::KinectDepth), record(1, UsbRole::KinectColor)];
    let jacks = SyncJacks { sync_in_connected, sync_out_connected };
    let listings = listings_from(&records, |_| {
        let depth = Arc::new(FakeTransport::depth_mcu(&serial, FirmwareVersions::default(), "{}"));
        Camera::from_transports(depth, Arc::new(FakeTransport::color_mcu(jacks)), DeviceConfig::default())
    });
    match listings.first() {
        Some(l) => listing_dict(py, l),
        None => Err(error(Kind::Device, "the fake camera produced no listing")),
    }
}

/// Add the device functions to `skelfuse._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(list_usb_cameras, m)?)?;
    m.add_function(wrap_pyfunction!(read_factory_calibration, m)?)?;
    m.add_function(wrap_pyfunction!(read_imu_gravity, m)?)?;
    m.add_function(wrap_pyfunction!(fake_device_listing, m)?)?;
    Ok(())
}
