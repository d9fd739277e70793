//! The wire frame: one camera frame (every tracked body) as capture nodes send it to the server.
//!
//! Little-endian, versioned, length- and CRC-32-protected (layout in `docs/wire-format.md`). The
//! decoder is strict and total: any byte string either decodes into a [`WireFrame`] whose every value
//! is valid (finite positions and orientations, confidence levels 0..=3, sizes within
//! [`MAX_BODIES`] × [`MAX_JOINTS`]) or is refused with a [`WireError`] saying what was wrong. It never
//! panics and never allocates more than the bounded frame size, whatever the input claims.
//!
//! Arrays are flat and row-major: `positions_mm` is `[B, J, 3]` f32 millimetres in the camera's depth
//! frame, `orientations_wxyz` `[B, J, 4]` f32 unit quaternions (optional, per frame), `confidence`
//! `[B, J]` u8 SDK levels, `body_ids` `[B]`.

use thiserror::Error;

/// The first four bytes of every frame.
pub const MAGIC: [u8; 4] = *b"SKFW";
/// The version this code writes and the only one it reads.
pub const VERSION: u16 = 1;
/// Bytes before the first body.
pub const HEADER_BYTES: usize = 48;
/// Bytes of the trailing checksum.
pub const CHECKSUM_BYTES: usize = 4;
/// Most bodies in one frame. The Body Tracking SDK tracks at most 6 by default; 16 leaves room for
/// crowded scenes while keeping a frame under 500 KiB.
pub const MAX_BODIES: usize = 16;
/// Most joints per body (K4ABT has 32, Kinect v2 25); larger claims are corrupt input.
pub const MAX_JOINTS: usize = 128;
/// Highest confidence level (K4ABT_JOINT_CONFIDENCE_HIGH).
pub const MAX_CONFIDENCE: u8 = 3;
/// Flag bit: every body carries J orientations.
pub const FLAG_ORIENTATIONS: u16 = 1;
const KNOWN_FLAGS: u16 = FLAG_ORIENTATIONS;

/// Largest valid frame in bytes (all bounds at their maximum, with orientations).
pub const MAX_FRAME_BYTES: usize =
    HEADER_BYTES + MAX_BODIES * body_bytes(MAX_JOINTS, true) + CHECKSUM_BYTES;

/// Bytes of one body with `joints` joints.
pub const fn body_bytes(joints: usize, orientations: bool) -> usize {
    4 + joints * 12 + if orientations { joints * 16 } else { 0 } + joints
}

/// Why a byte string is not a valid wire frame (or why a frame cannot be encoded).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum WireError {
    /// Fewer bytes than a header and checksum.
    #[error("wire frame: {got} bytes, shorter than the {min} bytes of an empty frame")]
    TooShort {
        /// Smallest frame.
        min: usize,
        /// Bytes received.
        got: usize,
    },
    /// More bytes than the largest valid frame.
    #[error("wire frame: {got} bytes, more than the largest valid frame ({max} bytes)")]
    TooLong {
        /// Largest frame.
        max: usize,
        /// Bytes received.
        got: usize,
    },
    /// The first four bytes are not `SKFW`.
    #[error("wire frame: bad magic {got:02x?}, expected {MAGIC:02x?} (\"SKFW\")")]
    BadMagic {
        /// The first four bytes.
        got: [u8; 4],
    },
    /// A version this code does not read.
    #[error("wire frame: version {got} is not supported (this skelfuse reads version {VERSION})")]
    UnsupportedVersion {
        /// Version in the frame.
        got: u16,
    },
    /// Flag bits this version does not define.
    #[error("wire frame: unknown flag bits {got:#06x} (known: {KNOWN_FLAGS:#06x})")]
    UnknownFlags {
        /// The flags field.
        got: u16,
    },
    /// The reserved header field is not zero.
    #[error("wire frame: reserved header field is {got}, expected 0")]
    Reserved {
        /// The reserved field.
        got: u32,
    },
    /// The length field does not match the bytes received.
    #[error("wire frame: length field says {claimed} bytes, received {got}")]
    LengthMismatch {
        /// Length in the header.
        claimed: usize,
        /// Bytes received.
        got: usize,
    },
    /// The body count and joint count do not add up to the frame's length.
    #[error("wire frame: {bodies} bodies × {joints} joints (orientations: {orientations}) need {expected} bytes, frame has {got}")]
    SizeMismatch {
        /// Bodies in the header.
        bodies: usize,
        /// Joints in the header.
        joints: usize,
        /// Whether orientations are present.
        orientations: bool,
        /// Bytes those counts need.
        expected: usize,
        /// Bytes of the frame.
        got: usize,
    },
    /// The CRC-32 does not match the content.
    #[error("wire frame: checksum {got:#010x} does not match the content's {computed:#010x} (corrupted in transit)")]
    Checksum {
        /// Checksum in the frame.
        got: u32,
        /// Checksum of the content.
        computed: u32,
    },
    /// More bodies than [`MAX_BODIES`].
    #[error("wire frame: {got} bodies, at most {MAX_BODIES}")]
    TooManyBodies {
        /// Body count.
        got: usize,
    },
    /// Zero joints, or more than [`MAX_JOINTS`].
    #[error("wire frame: {got} joints, expected 1..={MAX_JOINTS}")]
    BadJointCount {
        /// Joint count.
        got: usize,
    },
    /// A NaN or infinite value.
    #[error("wire frame: body {body} joint {joint}: {field} is not finite ({value})")]
    NotFinite {
        /// `position` or `orientation`.
        field: &'static str,
        /// Body index in the frame.
        body: usize,
        /// Joint index.
        joint: usize,
        /// The value.
        value: f32,
    },
    /// A confidence level above [`MAX_CONFIDENCE`].
    #[error("wire frame: body {body} joint {joint}: confidence {got}, expected 0..={MAX_CONFIDENCE}")]
    BadConfidence {
        /// Body index in the frame.
        body: usize,
        /// Joint index.
        joint: usize,
        /// The level.
        got: u8,
    },
    /// Encode only: an array of the wrong length.
    #[error("wire frame: {field} has {got} values, expected {expected} for {bodies} bodies × {joints} joints")]
    ArrayLength {
        /// Which array.
        field: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
        /// Bodies.
        bodies: usize,
        /// Joints.
        joints: usize,
    },
}

/// One camera frame: header fields plus every body, as flat row-major arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct WireFrame {
    /// Camera id (the rig's id, not an index).
    pub camera_id: u32,
    /// Per-node frame counter, +1 per frame sent (gaps = frames lost before the server).
    pub sequence: u64,
    /// Device timestamp (µs, the camera's clock; shared by a wired-sync rig).
    pub device_timestamp_us: i64,
    /// Capture host's clock at send time (µs since the Unix epoch): for clock-offset estimation.
    pub host_timestamp_us: i64,
    /// Joints per body J.
    pub num_joints: usize,
    /// Tracker body id per body, `[B]`.
    pub body_ids: Vec<u32>,
    /// `[B, J, 3]` mm in the camera's depth frame.
    pub positions_mm: Vec<f32>,
    /// `[B, J, 4]` quaternions w, x, y, z, or `None`.
    pub orientations_wxyz: Option<Vec<f32>>,
    /// `[B, J]` SDK confidence levels.
    pub confidence: Vec<u8>,
}

impl WireFrame {
    /// Number of bodies B.
    pub fn num_bodies(&self) -> usize {
        self.body_ids.len()
    }

    /// Check every bound and value; the same rules the decoder applies.
    pub fn validate(&self) -> Result<(), WireError> {
        let (b, j) = (self.num_bodies(), self.num_joints);
        check_counts(b, j)?;
        let length = |field, expected, got| {
            if expected == got {
                Ok(())
            } else {
                Err(WireError::ArrayLength { field, expected, got, bodies: b, joints: j })
            }
        };
        length("positions_mm", b * j * 3, self.positions_mm.len())?;
        length("confidence", b * j, self.confidence.len())?;
        if let Some(o) = &self.orientations_wxyz {
            length("orientations_wxyz", b * j * 4, o.len())?;
        }
        check_finite("position", &self.positions_mm, j, 3)?;
        if let Some(o) = &self.orientations_wxyz {
            check_finite("orientation", o, j, 4)?;
        }
        check_confidence(&self.confidence, j)
    }

    /// Encoded size in bytes (valid frames only).
    pub fn encoded_len(&self) -> usize {
        HEADER_BYTES
            + self.num_bodies() * body_bytes(self.num_joints, self.orientations_wxyz.is_some())
            + CHECKSUM_BYTES
    }
}

fn check_counts(bodies: usize, joints: usize) -> Result<(), WireError> {
    if bodies > MAX_BODIES {
        return Err(WireError::TooManyBodies { got: bodies });
    }
    if joints == 0 || joints > MAX_JOINTS {
        return Err(WireError::BadJointCount { got: joints });
    }
    Ok(())
}

fn check_finite(field: &'static str, values: &[f32], joints: usize, width: usize) -> Result<(), WireError> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => {
            let row = i / width;
            Err(WireError::NotFinite { field, body: row / joints, joint: row % joints, value: values[i] })
        }
    }
}

fn check_confidence(levels: &[u8], joints: usize) -> Result<(), WireError> {
    match levels.iter().position(|&c| c > MAX_CONFIDENCE) {
        None => Ok(()),
        Some(i) => Err(WireError::BadConfidence { body: i / joints, joint: i % joints, got: levels[i] }),
    }
}

/// Encode a frame (validated first: an invalid frame is never put on the wire).
pub fn encode(frame: &WireFrame) -> Result<Vec<u8>, WireError> {
    frame.validate()?;
    let total = frame.encoded_len();
    let flags = if frame.orientations_wxyz.is_some() { FLAG_ORIENTATIONS } else { 0 };
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&flags.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&frame.camera_id.to_le_bytes());
    out.extend_from_slice(&frame.sequence.to_le_bytes());
    out.extend_from_slice(&frame.device_timestamp_us.to_le_bytes());
    out.extend_from_slice(&frame.host_timestamp_us.to_le_bytes());
    out.extend_from_slice(&(frame.num_joints as u16).to_le_bytes());
    out.extend_from_slice(&(frame.num_bodies() as u16).to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    let j = frame.num_joints;
    for (b, body_id) in frame.body_ids.iter().enumerate() {
        out.extend_from_slice(&body_id.to_le_bytes());
        put_f32s(&mut out, &frame.positions_mm[b * j * 3..(b + 1) * j * 3]);
        if let Some(o) = &frame.orientations_wxyz {
            put_f32s(&mut out, &o[b * j * 4..(b + 1) * j * 4]);
        }
        out.extend_from_slice(&frame.confidence[b * j..(b + 1) * j]);
    }
    let crc = crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(out)
}

fn put_f32s(out: &mut Vec<u8>, values: &[f32]) {
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Decode and validate one frame. Every check happens before any allocation sized by the input.
pub fn decode(bytes: &[u8]) -> Result<WireFrame, WireError> {
    let header = check_envelope(bytes)?;
    let mut reader = Reader { bytes, at: HEADER_BYTES };
    let (b, j) = (header.bodies, header.joints);
    let mut frame = WireFrame {
        camera_id: header.camera_id,
        sequence: header.sequence,
        device_timestamp_us: header.device_timestamp_us,
        host_timestamp_us: header.host_timestamp_us,
        num_joints: j,
        body_ids: Vec::with_capacity(b),
        positions_mm: Vec::with_capacity(b * j * 3),
        orientations_wxyz: header.orientations.then(|| Vec::with_capacity(b * j * 4)),
        confidence: Vec::with_capacity(b * j),
    };
    for _ in 0..b {
        frame.body_ids.push(reader.u32());
        reader.f32s(j * 3, &mut frame.positions_mm);
        if let Some(o) = frame.orientations_wxyz.as_mut() {
            reader.f32s(j * 4, o);
        }
        frame.confidence.extend_from_slice(reader.take(j));
    }
    frame.validate()?;
    Ok(frame)
}

struct Header {
    camera_id: u32,
    sequence: u64,
    device_timestamp_us: i64,
    host_timestamp_us: i64,
    joints: usize,
    bodies: usize,
    orientations: bool,
}

/// Magic, version, flags, lengths, counts and checksum: everything but the values.
fn check_envelope(bytes: &[u8]) -> Result<Header, WireError> {
    let min = HEADER_BYTES + CHECKSUM_BYTES;
    if bytes.len() < min {
        return Err(WireError::TooShort { min, got: bytes.len() });
    }
    if bytes.len() > MAX_FRAME_BYTES {
        return Err(WireError::TooLong { max: MAX_FRAME_BYTES, got: bytes.len() });
    }
    let mut r = Reader { bytes, at: 0 };
    let magic = [r.u8(), r.u8(), r.u8(), r.u8()];
    if magic != MAGIC {
        return Err(WireError::BadMagic { got: magic });
    }
    let version = r.u16();
    if version != VERSION {
        return Err(WireError::UnsupportedVersion { got: version });
    }
    let flags = r.u16();
    if flags & !KNOWN_FLAGS != 0 {
        return Err(WireError::UnknownFlags { got: flags });
    }
    let claimed = r.u32() as usize;
    if claimed != bytes.len() {
        return Err(WireError::LengthMismatch { claimed, got: bytes.len() });
    }
    let camera_id = r.u32();
    let sequence = r.u64();
    let device_timestamp_us = r.i64();
    let host_timestamp_us = r.i64();
    let joints = usize::from(r.u16());
    let bodies = usize::from(r.u16());
    let reserved = r.u32();
    if reserved != 0 {
        return Err(WireError::Reserved { got: reserved });
    }
    check_counts(bodies, joints)?;
    let orientations = flags & FLAG_ORIENTATIONS != 0;
    let expected = HEADER_BYTES + bodies * body_bytes(joints, orientations) + CHECKSUM_BYTES;
    if expected != bytes.len() {
        return Err(WireError::SizeMismatch { bodies, joints, orientations, expected, got: bytes.len() });
    }
    let content = bytes.len() - CHECKSUM_BYTES;
    let got = Reader { bytes, at: content }.u32();
    let computed = crc32(&bytes[..content]);
    if got != computed {
        return Err(WireError::Checksum { got, computed });
    }
    Ok(Header { camera_id, sequence, device_timestamp_us, host_timestamp_us, joints, bodies, orientations })
}

/// Sequential little-endian reads. Callers check the total length first ([`check_envelope`]), so
/// reads are in range; an out-of-range read still cannot panic (it yields zeros).
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> &'a [u8] {
        let end = self.at.saturating_add(n);
        let slice = self.bytes.get(self.at..end).unwrap_or(&[]);
        self.at = end;
        slice
    }

    fn array<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let slice = self.take(N);
        if slice.len() == N {
            out.copy_from_slice(slice);
        }
        out
    }

    fn u8(&mut self) -> u8 {
        self.array::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.array())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.array())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.array())
    }
    fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.array())
    }
    fn f32s(&mut self, n: usize, out: &mut Vec<f32>) {
        for chunk in self.take(n * 4).chunks_exact(4) {
            out.push(f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]));
        }
    }
}

/// The CRC-32 table of the IEEE 802.3 polynomial (reflected 0xEDB88320), built at compile time.
const CRC_TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
};

/// CRC-32 (IEEE, as zlib's `crc32` and Python's `zlib.crc32`).
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c = CRC_TABLE[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
    }
    c ^ 0xFFFF_FFFF
}

#[cfg(test)]
#[path = "wire_tests.rs"]
mod tests;
