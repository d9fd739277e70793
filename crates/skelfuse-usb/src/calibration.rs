//! The parts of the factory calibration JSON (KINECT.md §6) that the USB layer needs itself: the
//! accelerometer's intrinsic temperature model and its extrinsics to the depth camera, used to
//! turn raw accelerometer readings into gravity in the depth frame. The full calibration (lenses,
//! colour extrinsics) is parsed by the Python calibration code from the same text.

use serde_json::Value;

/// `SensorType` of the accelerometer entry in `InertialSensors`.
const ACCELEROMETER_TYPE: &str = "CALIBRATION_InertialSensorType_Accelerometer";

/// The accelerometer calibration: `a_cal = M(T)·a + b(T) + S·(a∘a)` in the IMU frame, then
/// `x_imu = R·x_depth + t` (R, t from `Rt`; t in metres in the JSON, millimetres here).
#[derive(Debug, Clone, PartialEq)]
pub struct AccelerometerCalibration {
    /// Bias cubic coefficients per axis, `bias[axis][k]` for T^k, m/s².
    pub bias_model: [[f64; 4]; 3],
    /// Mixing matrix cubic coefficients, `mixing[row][col][k]`.
    pub mixing_model: [[[f64; 4]; 3]; 3],
    /// Second-order scaling matrix S (row-major).
    pub second_order_scaling: [[f64; 3]; 3],
    /// Rotation depth→IMU (row-major): x_imu = R·x_depth + t.
    pub imu_from_depth_rotation: [[f64; 3]; 3],
    /// Translation depth→IMU, millimetres.
    pub imu_from_depth_translation_mm: [f64; 3],
}

fn numbers<const N: usize>(entry: &Value, key: &str) -> Result<[f64; N], String> {
    let list = entry
        .pointer(key)
        .and_then(Value::as_array)
        .ok_or_else(|| format!("{key} is missing or not a list"))?;
    if list.len() != N {
        return Err(format!("{key}: expected {N} numbers, got {}", list.len()));
    }
    let mut out = [0.0; N];
    for (i, (slot, v)) in out.iter_mut().zip(list).enumerate() {
        *slot = v
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{key}[{i}] is not a finite number: {v}"))?;
    }
    Ok(out)
}

fn rows3(flat: &[f64; 9]) -> [[f64; 3]; 3] {
    [
        [flat[0], flat[1], flat[2]],
        [flat[3], flat[4], flat[5]],
        [flat[6], flat[7], flat[8]],
    ]
}

fn cubic(c: &[f64; 4], t: f64) -> f64 {
    c[0] + t * (c[1] + t * (c[2] + t * c[3]))
}

impl AccelerometerCalibration {
    /// Read the accelerometer entry from the factory calibration text; the error names the field.
    pub fn from_json(text: &str) -> Result<Self, String> {
        let doc: Value = serde_json::from_str(text.trim_start_matches('\u{feff}'))
            .map_err(|e| format!("not valid JSON: {e}"))?;
        let sensors = doc
            .pointer("/CalibrationInformation/InertialSensors")
            .and_then(Value::as_array)
            .ok_or("CalibrationInformation.InertialSensors is missing or not a list")?;
        let entry = sensors
            .iter()
            .find(|s| s.get("SensorType").and_then(Value::as_str) == Some(ACCELEROMETER_TYPE))
            .ok_or_else(|| {
                format!("no InertialSensors entry with SensorType {ACCELEROMETER_TYPE}")
            })?;
        let bias: [f64; 12] = numbers(entry, "/BiasTemperatureModel")?;
        let mixing: [f64; 36] = numbers(entry, "/MixingMatrixTemperatureModel")?;
        let scaling: [f64; 9] = numbers(entry, "/SecondOrderScaling")?;
        let rotation: [f64; 9] = numbers(entry, "/Rt/Rotation")?;
        let translation_m: [f64; 3] = numbers(entry, "/Rt/Translation")?;
        let bias_model = core::array::from_fn(|axis| core::array::from_fn(|k| bias[axis * 4 + k]));
        let mixing_model = core::array::from_fn(|r| {
            core::array::from_fn(|c| core::array::from_fn(|k| mixing[(r * 3 + c) * 4 + k]))
        });
        Ok(AccelerometerCalibration {
            bias_model,
            mixing_model,
            second_order_scaling: rows3(&scaling),
            imu_from_depth_rotation: rows3(&rotation),
            imu_from_depth_translation_mm: translation_m.map(|m| m * 1000.0),
        })
    }

    /// Apply the intrinsic model at `temperature_c` to one raw reading (IMU frame, m/s²).
    pub fn corrected(&self, accel_m_s2: [f64; 3], temperature_c: f64) -> [f64; 3] {
        let a = accel_m_s2;
        core::array::from_fn(|r| {
            let mixed: f64 = (0..3)
                .map(|c| cubic(&self.mixing_model[r][c], temperature_c) * a[c])
                .sum();
            let second: f64 = (0..3)
                .map(|c| self.second_order_scaling[r][c] * a[c] * a[c])
                .sum();
            mixed + cubic(&self.bias_model[r], temperature_c) + second
        })
    }

    /// Rotate a direction from the IMU frame into the depth camera frame (Rᵀ·v).
    pub fn depth_from_imu_direction(&self, v_imu: [f64; 3]) -> [f64; 3] {
        let r = &self.imu_from_depth_rotation;
        core::array::from_fn(|i| (0..3).map(|k| r[k][i] * v_imu[k]).sum())
    }
}
