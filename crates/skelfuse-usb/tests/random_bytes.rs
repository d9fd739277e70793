//! A bounded, dependency-free fuzz run that `cargo test` always does: random byte strings and
//! mutations (bit flips, truncations, extensions, overwritten length fields) of valid packets go
//! through every decoder, which must return without panicking. `SKELFUSE_FUZZ_ITERATIONS` sets
//! the count (default 20 000, well under a second); `fuzz/run.sh` raises it when cargo-fuzz is
//! not installed.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use skelfuse_usb::protocol::{
    CommandPacket, FirmwareVersions, ImuPacket, ImuSensorHeader, RawImuSample, Response,
    SyncConfig, WiredSyncMode,
};

/// xorshift64*: deterministic, so a failure reproduces from its iteration number.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn seeds() -> Vec<Vec<u8>> {
    let imu = ImuPacket {
        temperature_reporting_rate_us: 19_230,
        temperature_sensitivity: 1000,
        temperature_raw: 2560,
        gyro: ImuSensorHeader {
            sensitivity: 35_000,
            sample_rate_us: 600,
        },
        accel: ImuSensorHeader {
            sensitivity: 244,
            sample_rate_us: 600,
        },
        gyro_samples: vec![
            RawImuSample {
                pts: 1,
                xyz: [1, 2, 3]
            };
            8
        ],
        accel_samples: vec![
            RawImuSample {
                pts: 2,
                xyz: [0, 0, -4096]
            };
            8
        ],
    };
    let mut bos = vec![5, 0x0F, 25, 0, 1, 20, 0x10, 0x04, 0];
    bos.extend_from_slice(&[0xAB; 16]);
    let sync = SyncConfig {
        mode: WiredSyncMode::Master,
        subordinate_delay_off_master_us: 0,
        depth_delay_off_color_us: -80,
        privacy_led: true,
    };
    vec![
        CommandPacket { transaction_id: 3, payload_size: 255, command: 0x115, data: vec![2, 0, 0, 0] }.encode().unwrap(),
        Response { transaction_id: 3, status: 0 }.encode().to_vec(),
        FirmwareVersions::default().encode().to_vec(),
        imu.encode().unwrap(),
        bos,
        sync.encode().unwrap().to_vec(),
        b"000583592412\0".to_vec(),
        br#"{"CalibrationInformation":{"InertialSensors":[{"SensorType":"CALIBRATION_InertialSensorType_Accelerometer","Rt":{"Rotation":[1,0,0,0,1,0,0,0,1]}}]}}"#.to_vec(),
    ]
}

fn mutate(rng: &mut Rng, seed: &[u8]) -> Vec<u8> {
    let mut bytes = seed.to_vec();
    for _ in 0..=rng.below(4) {
        match rng.below(5) {
            0 if !bytes.is_empty() => {
                let i = rng.below(bytes.len());
                bytes[i] ^= 1 << rng.below(8);
            }
            1 => bytes.truncate(rng.below(bytes.len() + 1)),
            2 => bytes.extend((0..rng.below(64)).map(|_| rng.next() as u8)),
            3 if bytes.len() >= 4 => {
                // Overwrite a 32-bit field (counts, lengths, types) with an extreme value.
                let i = rng.below(bytes.len() - 3);
                let v = [0u32, 1, 8, 9, 0xFF, u32::MAX, 0x0A6F_E000][rng.below(7)];
                bytes[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
            _ => {}
        }
    }
    bytes
}

#[test]
fn random_and_mutated_bytes_never_panic() {
    let iterations: usize = std::env::var("SKELFUSE_FUZZ_ITERATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    let seeds = seeds();
    for seed in &seeds {
        skelfuse_usb::fuzz_all_decoders(seed);
    }
    let mut rng = Rng(0x5EED_F00D_1234_5678);
    for i in 0..iterations {
        let bytes = if i % 4 == 0 {
            (0..rng.below(300)).map(|_| rng.next() as u8).collect()
        } else {
            let seed = &seeds[rng.below(seeds.len())];
            mutate(&mut rng, seed)
        };
        skelfuse_usb::fuzz_all_decoders(&bytes);
    }
    println!("{iterations} inputs decoded without a panic");
}
