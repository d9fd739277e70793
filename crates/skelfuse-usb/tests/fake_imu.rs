//! The IMU stream against the fake colour MCU (start/stop order, bounded queue, bad packets,
//! unplugging) and the gravity estimate, including one built on a real factory calibration.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::time::{Duration, Instant};

use common::*;
use skelfuse_usb::protocol::color_command;
use skelfuse_usb::{
    estimate_gravity, AccelerometerCalibration, DeviceError, ImuSample, ImuStreamConfig, SyncJacks,
};

fn wait_for_packets(stream: &skelfuse_usb::ImuStream, packets: u64) {
    let deadline = Instant::now() + Duration::from_secs(5);
    while stream.stats().packets + stream.stats().bad_packets < packets && Instant::now() < deadline
    {
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// A calibration whose accelerometer is ideal and aligned with the depth frame.
fn identity_calibration() -> String {
    let mut mixing = vec![0.0; 36];
    for i in 0..3 {
        mixing[(i * 3 + i) * 4] = 1.0;
    }
    serde_json::json!({"CalibrationInformation": {"InertialSensors": [{
        "SensorType": "CALIBRATION_InertialSensorType_Accelerometer",
        "BiasTemperatureModel": vec![0.0; 12],
        "MixingMatrixTemperatureModel": mixing,
        "SecondOrderScaling": vec![0.0; 9],
        "Rt": {"Rotation": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "Translation": [0.0, 0.0, 0.0]}
    }]}})
    .to_string()
}

fn quiet() -> SyncJacks {
    SyncJacks::default()
}

#[test]
fn stream_starts_delivers_and_stops_in_libk4a_order() {
    let fake = FakeCamera::new("{}", quiet());
    let camera = fake.open(fast_config()).unwrap();
    for i in 0..10 {
        fake.color
            .push_stream_packet(imu_packet(i * 432, 8, [0, 0, -4096], 2560));
    }
    let stream = camera.start_imu().unwrap();
    assert!(fake.color.is_streaming());
    let samples = stream.collect_for(Duration::from_secs(5), 80).unwrap();
    assert_eq!(samples.len(), 80);
    assert!(samples
        .windows(2)
        .all(|w| w[0].accel_timestamp_us < w[1].accel_timestamp_us));
    assert!((samples[0].temperature_c - 25.0).abs() < 1e-6);
    let stats = stream.stop().unwrap();
    assert_eq!(
        (
            stats.packets,
            stats.samples,
            stats.dropped_samples,
            stats.bad_packets
        ),
        (10, 80, 0, 0)
    );
    assert!(!fake.color.is_streaming());
    let codes: Vec<u32> = fake.color.commands().iter().map(|c| c.command).collect();
    assert_eq!(
        codes,
        [
            color_command::IMU_STREAM_START,
            color_command::IMU_STREAM_STOP
        ]
    );
    // The stream endpoint is 0x82 and each transfer is one packet.
    assert!(fake
        .color
        .log()
        .iter()
        .filter(|t| t.endpoint == 0x82)
        .all(|t| t.bytes.len() == 252));
}

#[test]
fn a_full_queue_drops_the_oldest_samples_and_counts_them() {
    let fake = FakeCamera::new("{}", quiet());
    let config = skelfuse_usb::DeviceConfig {
        imu: ImuStreamConfig {
            queue_capacity: 16,
            read_timeout: Duration::from_millis(5),
        },
        ..fast_config()
    };
    let camera = fake.open(config).unwrap();
    for i in 0..10 {
        fake.color
            .push_stream_packet(imu_packet(i * 432, 8, [0, 0, -4096], 0));
    }
    let stream = camera.start_imu().unwrap();
    wait_for_packets(&stream, 10);
    let kept = stream.drain();
    assert_eq!(kept.len(), 16);
    let last_pts: u64 = 9 * 432 + 1 + 7 * 54;
    assert_eq!(kept.last().unwrap().accel_timestamp_us, last_pts * 100 / 9);
    let stats = stream.stop().unwrap();
    assert_eq!((stats.samples, stats.dropped_samples), (80, 64));
}

#[test]
fn malformed_packets_are_counted_and_skipped() {
    let fake = FakeCamera::new("{}", quiet());
    let camera = fake.open(fast_config()).unwrap();
    fake.color.push_stream_packet(vec![1, 2, 3]);
    fake.color
        .push_stream_packet(imu_packet(0, 4, [1, 2, 3], 0));
    let stream = camera.start_imu().unwrap();
    wait_for_packets(&stream, 2);
    assert_eq!(stream.drain().len(), 4);
    let stats = stream.stop().unwrap();
    assert_eq!((stats.packets, stats.bad_packets), (1, 1));
}

#[test]
fn unplugging_ends_the_stream_with_an_error() {
    let fake = FakeCamera::new("{}", quiet());
    let camera = fake.open(fast_config()).unwrap();
    let stream = camera.start_imu().unwrap();
    fake.color.unplug();
    let err = stream.recv_timeout(Duration::from_secs(5)).unwrap_err();
    assert!(
        matches!(
            err,
            DeviceError::Transport {
                source: skelfuse_usb::TransportError::NoDevice,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(
        stream.stop().is_err(),
        "IMU_STREAM_STOP cannot reach an unplugged camera"
    );
}

#[test]
fn dropping_a_stream_stops_it() {
    let fake = FakeCamera::new("{}", quiet());
    let camera = fake.open(fast_config()).unwrap();
    drop(camera.start_imu().unwrap());
    assert!(!fake.color.is_streaming());
}

#[test]
fn a_refused_start_is_an_error_and_starts_no_thread() {
    let fake = FakeCamera::new("{}", quiet());
    let camera = fake.open(fast_config()).unwrap();
    fake.color.inject(skelfuse_usb::FakeFault::Status(0x102));
    let err = camera.start_imu().err().unwrap();
    assert!(err.to_string().contains("0x80000003"), "{err}");
    assert!(!fake.color.is_streaming());
}

/// Unit gravity in the depth frame for a camera pitched up by `pitch` and rolled right-side-down by `roll`.
fn gravity_for(pitch_up_deg: f64, roll_deg: f64) -> [f64; 3] {
    let (p, r) = (pitch_up_deg.to_radians(), roll_deg.to_radians());
    [r.sin() * p.cos(), r.cos() * p.cos(), -p.sin()]
}

/// Raw accelerometer counts that the calibration turns into the specific force of `gravity_in_depth`.
fn raw_counts_for(
    calibration: &AccelerometerCalibration,
    gravity_in_depth: [f64; 3],
    temperature_c: f64,
) -> [i16; 3] {
    let r = calibration.imu_from_depth_rotation;
    let up_imu: [f64; 3] = core::array::from_fn(|i| {
        -(0..3).map(|k| r[i][k] * gravity_in_depth[k]).sum::<f64>() * 9.81
    });
    let cubic = |c: &[f64; 4]| {
        c[0] + temperature_c * (c[1] + temperature_c * (c[2] + temperature_c * c[3]))
    };
    let m: [[f64; 3]; 3] =
        core::array::from_fn(|i| core::array::from_fn(|j| cubic(&calibration.mixing_model[i][j])));
    let rhs: [f64; 3] = core::array::from_fn(|i| up_imu[i] - cubic(&calibration.bias_model[i]));
    // Cramer's rule for M·a = rhs (the test calibrations have no second-order term).
    let det = |a: [[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(m);
    let lsb_m_s2 = f64::from(ACCEL_UG_PER_LSB) * 9.81 / 1e6;
    core::array::from_fn(|col| {
        let mut mc = m;
        for row in 0..3 {
            mc[row][col] = rhs[row];
        }
        (det(mc) / d / lsb_m_s2).round() as i16
    })
}

fn check_estimate(calibration_text: &str, pitch: f64, roll: f64) {
    let calibration = AccelerometerCalibration::from_json(calibration_text).unwrap();
    let temperature_c = 30.0;
    let raw = raw_counts_for(&calibration, gravity_for(pitch, roll), temperature_c);
    let fake = FakeCamera::new(calibration_text, quiet());
    let camera = fake.open(fast_config()).unwrap();
    for i in 0..20 {
        fake.color.push_stream_packet(imu_packet(
            i * 432,
            8,
            raw,
            ((temperature_c - 15.0) * 256.0) as i16,
        ));
    }
    let estimate = camera.estimate_gravity(Duration::from_millis(200)).unwrap();
    assert_eq!(estimate.sample_count, 160);
    assert!(
        (estimate.pitch_up_deg - pitch).abs() < 0.05,
        "pitch {} vs {pitch}",
        estimate.pitch_up_deg
    );
    assert!(
        (estimate.roll_right_down_deg - roll).abs() < 0.05,
        "roll {} vs {roll}",
        estimate.roll_right_down_deg
    );
    let expected_tilt = gravity_for(pitch, roll)[1].acos().to_degrees();
    assert!((estimate.tilt_deg - expected_tilt).abs() < 0.05);
    assert!(
        (estimate.magnitude_m_s2 - 9.81).abs() < 0.01,
        "{}",
        estimate.magnitude_m_s2
    );
    assert!(estimate.is_still);
    assert!(!fake.color.is_streaming());
}

#[test]
fn gravity_and_tilt_from_an_ideal_accelerometer() {
    check_estimate(&identity_calibration(), 10.0, -5.0);
    check_estimate(&identity_calibration(), -30.0, 12.0);
}

#[test]
fn gravity_and_tilt_through_a_real_factory_calibration() {
    let Some(text) = real_calibration() else {
        return;
    };
    // The real accelerometer sits rotated ~90° and 6° off the depth camera, with a 0.43 m/s² bias.
    check_estimate(&text, 17.0, 3.0);
}

#[test]
fn real_accelerometer_extrinsics_are_read_in_millimetres() {
    let Some(text) = real_calibration() else {
        return;
    };
    let c = AccelerometerCalibration::from_json(&text).unwrap();
    let t = c.imu_from_depth_translation_mm;
    assert!(
        (t[0] + 50.983).abs() < 1e-3 && (t[1] - 3.472).abs() < 1e-3 && (t[2] - 1.328).abs() < 1e-3,
        "{t:?}"
    );
    // R is a rotation: its rows are orthonormal.
    let r = c.imu_from_depth_rotation;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
            assert!((dot - f64::from(u8::from(i == j))).abs() < 1e-5);
        }
    }
    // An upright camera's gravity (+y of depth) is +Z of the IMU frame (Z down), per KINECT.md §5.6.
    let down_imu: [f64; 3] = core::array::from_fn(|i| r[i][1]);
    assert!(down_imu[2] > 0.99, "{down_imu:?}");
}

#[test]
fn moving_camera_is_not_still_and_too_few_samples_are_an_error() {
    let calibration = AccelerometerCalibration::from_json(&identity_calibration()).unwrap();
    let shaky: Vec<ImuSample> = (0..200)
        .map(|i| ImuSample {
            accel_m_s2: [0.0, if i % 2 == 0 { -9.0 } else { -10.6 }, 0.0],
            temperature_c: 25.0,
            ..ImuSample::default()
        })
        .collect();
    let estimate = estimate_gravity(&shaky, &calibration).unwrap();
    assert!(!estimate.is_still);
    assert!(
        estimate.tilt_deg < 1e-9,
        "gravity along +y: {:?}",
        estimate.gravity_in_depth
    );
    let err = estimate_gravity(&shaky[..10], &calibration).unwrap_err();
    assert!(err.to_string().contains("at least 50"), "{err}");
    let zero = vec![ImuSample::default(); 100];
    assert!(estimate_gravity(&zero, &calibration).is_err());
}

#[test]
fn calibration_errors_name_the_field() {
    assert!(AccelerometerCalibration::from_json("{")
        .unwrap_err()
        .contains("not valid JSON"));
    assert!(AccelerometerCalibration::from_json("{}")
        .unwrap_err()
        .contains("InertialSensors"));
    let mut doc: serde_json::Value = serde_json::from_str(&identity_calibration()).unwrap();
    doc["CalibrationInformation"]["InertialSensors"][0]["Rt"]["Rotation"] =
        serde_json::json!([1, 0, 0]);
    let err = AccelerometerCalibration::from_json(&doc.to_string()).unwrap_err();
    assert!(
        err.contains("/Rt/Rotation: expected 9 numbers, got 3"),
        "{err}"
    );
}

/// The one IMU sample of the real recording `pyk4a/recording.mkv`: k4arecorder stores each sample as
/// {acc_timestamp_ns u64, acc xyz f32, gyro_timestamp_ns u64, gyro xyz f32}; its first timestamp is
/// the file's K4A_START_OFFSET_NS, 336 277 000 (MANIFEST.md).
fn recorded_accel_sample() -> Option<[f32; 3]> {
    let path = shared_data(&["azure_kinect_calibration", "pyk4a", "recording.mkv"])?;
    let bytes = std::fs::read(path).ok()?;
    let stamp = 336_277_000u64.to_le_bytes();
    let at = bytes.windows(8).position(|w| w == stamp)? + 8;
    let f = |i: usize| f32::from_le_bytes(bytes[at + 4 * i..at + 4 * i + 4].try_into().unwrap());
    Some([f(0), f(1), f(2)])
}

#[test]
fn a_real_recorded_accelerometer_sample_gives_an_upright_camera() {
    let (Some(text), Some(accel)) = (real_calibration(), recorded_accel_sample()) else {
        return;
    };
    // The recorded sample is already corrected by libk4a: keep the real extrinsics, drop the intrinsics.
    let mut calibration = AccelerometerCalibration::from_json(&text).unwrap();
    calibration.bias_model = [[0.0; 4]; 3];
    calibration.second_order_scaling = [[0.0; 3]; 3];
    calibration.mixing_model = core::array::from_fn(|r| {
        core::array::from_fn(|c| [f64::from(u8::from(r == c)), 0.0, 0.0, 0.0])
    });
    let samples = vec![
        ImuSample {
            accel_m_s2: accel,
            temperature_c: 30.0,
            ..ImuSample::default()
        };
        50
    ];
    let g = estimate_gravity(&samples, &calibration).unwrap();
    // Reference: NumPy, g = -(Rᵀ·a)/|a| with R from the JSON: (-0.02181, 0.98208, -0.18721).
    let reference = [-0.021_807, 0.982_079, -0.187_205];
    for (got, want) in g.gravity_in_depth.iter().zip(reference) {
        assert!(
            (got - want).abs() < 1e-5,
            "{:?} vs {reference:?}",
            g.gravity_in_depth
        );
    }
    assert!(
        g.gravity_in_depth[1] > 0.95,
        "the camera stood upright (+y of the depth frame is down)"
    );
    assert!(
        (g.pitch_up_deg - 10.7897).abs() < 1e-3 && (g.roll_right_down_deg + 1.2720).abs() < 1e-3,
        "{g:?}"
    );
    assert!((g.magnitude_m_s2 - 9.8711).abs() < 1e-3);
}

#[test]
fn only_one_stream_per_camera_at_a_time() {
    let fake = FakeCamera::new("{}", quiet());
    let camera = fake.open(fast_config()).unwrap();
    let first = camera.start_imu().unwrap();
    let err = camera.start_imu().err().unwrap();
    assert!(err.to_string().contains("already running"), "{err}");
    first.stop().unwrap();
    let again = camera.start_imu().unwrap();
    drop(again);
    let starts = fake
        .color
        .commands()
        .iter()
        .filter(|c| c.command == color_command::IMU_STREAM_START)
        .count();
    assert_eq!(starts, 2, "the refused start sent nothing");
}
