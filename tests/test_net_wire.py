"""The camera wire frame through the Python glue: golden bytes, round trips, every refusal, random bytes."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import skelfuse as sf
from skelfuse import _core


def make(bodies: int = 2, joints: int = 32, orientations: bool = False, seed: int = 0):
    rng = np.random.default_rng(seed)
    pos = rng.normal(0, 800, (bodies, joints, 3)).astype(np.float32)
    conf = rng.integers(0, 3, (bodies, joints)).astype(np.uint8)
    ids = np.arange(1, bodies + 1, dtype=np.uint32)
    ori = rng.normal(size=(bodies, joints, 4)).astype(np.float32) if orientations else None
    return pos, conf, ids, ori


def encode(pos, conf, ids, ori=None, camera_id=3, sequence=9, device_us=1_418_944, host_us=1_765_000_000_123_456):
    return _core.encode_wire_frame(camera_id, sequence, device_us, host_us, pos, conf, ids, ori)


def test_golden_layout_parsed_by_hand_with_struct_and_zlib():
    pos, conf, ids, _ = make(2)
    data = encode(pos, conf, ids)
    magic, version, flags, total, cam, seq, dev, host, j, b, reserved = struct.unpack_from("<4sHHIIQqqHHI", data)
    assert (magic, version, flags, total, cam, seq, dev, host, j, b, reserved) == (b"SKFW", 1, 0, len(data), 3, 9, 1_418_944, 1_765_000_000_123_456, 32, 2, 0)
    assert struct.unpack_from("<I", data, len(data) - 4)[0] == zlib.crc32(data[:-4])
    body = 4 + 32 * 12 + 32
    for k in range(2):
        at = 48 + k * body
        assert struct.unpack_from("<I", data, at)[0] == ids[k]
        np.testing.assert_array_equal(np.frombuffer(data, "<f4", 96, at + 4).reshape(32, 3), pos[k])
        np.testing.assert_array_equal(np.frombuffer(data, np.uint8, 32, at + 4 + 384), conf[k])


@pytest.mark.parametrize("bodies,joints,orientations", [(0, 32, False), (1, 32, True), (3, 25, False), (16, 32, True)])
def test_round_trip(bodies, joints, orientations):
    pos, conf, ids, ori = make(bodies, joints, orientations)
    frame = _core.decode_wire_frame(encode(pos, conf, ids, ori))
    assert (frame["camera_id"], frame["sequence"], frame["device_timestamp_us"], frame["num_joints"]) == (3, 9, 1_418_944, joints)
    np.testing.assert_array_equal(frame["positions"], pos)
    np.testing.assert_array_equal(frame["confidence"], conf)
    np.testing.assert_array_equal(frame["body_ids"], ids)
    if orientations:
        np.testing.assert_array_equal(frame["orientations"], ori)
    else:
        assert frame["orientations"] is None
    assert frame["positions"].dtype == np.float32 and frame["positions"].shape == (bodies, joints, 3)


@settings(max_examples=60, deadline=None)
@given(
    bodies=st.integers(0, 4),
    joints=st.integers(1, 40),
    camera_id=st.integers(0, 2**32 - 1),
    sequence=st.integers(0, 2**64 - 1),
    device_us=st.integers(-(2**63), 2**63 - 1),
    data=st.data(),
)
def test_round_trip_property(bodies, joints, camera_id, sequence, device_us, data):
    floats = st.floats(-1e7, 1e7, allow_nan=False, width=32)
    pos = data.draw(hnp.arrays(np.float32, (bodies, joints, 3), elements=floats))
    conf = data.draw(hnp.arrays(np.uint8, (bodies, joints), elements=st.integers(0, 3)))
    ids = data.draw(hnp.arrays(np.uint32, (bodies,)))
    frame = _core.decode_wire_frame(_core.encode_wire_frame(camera_id, sequence, device_us, 0, pos, conf, ids))
    assert frame["camera_id"] == camera_id and frame["sequence"] == sequence and frame["device_timestamp_us"] == device_us
    np.testing.assert_array_equal(frame["positions"], pos)
    np.testing.assert_array_equal(frame["confidence"], conf)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=3000))
def test_random_bytes_give_wire_error_or_frame(data):
    try:
        frame = _core.decode_wire_frame(data)
    except sf.WireError:
        return
    assert np.isfinite(frame["positions"]).all()


def tamper(data: bytes, offset: int, new: bytes, reseal: bool = True) -> bytes:
    b = bytearray(data)
    b[offset : offset + len(new)] = new
    if reseal:
        b[-4:] = struct.pack("<I", zlib.crc32(bytes(b[:-4])))
    return bytes(b)


@pytest.mark.parametrize(
    "offset,new,message",
    [
        (0, b"XKFW", "bad magic"),
        (4, struct.pack("<H", 2), "version 2 is not supported"),
        (6, struct.pack("<H", 0x10), "unknown flag bits"),
        (42, struct.pack("<H", 3), "need"),
        (44, struct.pack("<I", 5), "reserved"),
        (48 + 4 + 7 * 4, struct.pack("<f", float("nan")), "body 0 joint 2: position is not finite"),
        (48 + 4 + 384 + 5, bytes([7]), "body 0 joint 5: confidence 7"),
    ],
)
def test_refusals_name_the_problem(offset, new, message):
    pos, conf, ids, _ = make(2)
    with pytest.raises(sf.WireError, match=message):
        _core.decode_wire_frame(tamper(encode(pos, conf, ids), offset, new))


def test_checksum_truncation_and_size_bounds():
    pos, conf, ids, _ = make(1)
    data = encode(pos, conf, ids)
    with pytest.raises(sf.WireError, match="checksum"):
        _core.decode_wire_frame(tamper(data, 60, b"\x01", reseal=False))
    with pytest.raises(sf.WireError, match="length field says"):
        _core.decode_wire_frame(data[:-1])
    with pytest.raises(sf.WireError, match="shorter than"):
        _core.decode_wire_frame(data[:10])
    with pytest.raises(sf.WireError, match="largest valid frame"):
        _core.decode_wire_frame(b"\0" * (_core.WIRE_MAX_FRAME_BYTES + 1))


def test_encoder_refuses_nan_bad_levels_and_shapes():
    pos, conf, ids, _ = make(1)
    bad = pos.copy()
    bad[0, 4, 1] = np.inf
    with pytest.raises(sf.WireError, match="joint 4: position is not finite"):
        encode(bad, conf, ids)
    with pytest.raises(sf.WireError, match="confidence 9"):
        encode(pos, np.full_like(conf, 9), ids)
    with pytest.raises(sf.ShapeError, match=r"confidence: expected shape \(1, 32\)"):
        encode(pos, conf[:, :31], ids)
    with pytest.raises(sf.ShapeError, match="dtype float32"):
        encode(pos.astype(np.float64), conf, ids)
    with pytest.raises(sf.WireError, match="17 bodies"):
        p, c, i, _ = make(17)
        encode(p, c, i)
