"""Property tests of the server's admission path (issue #22): valid wire frames with any i64
timestamps and any finite float32 positions are admitted or refused with a counted reason, never
an exception; what is admitted is what the pipeline can compute with."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from skelfuse import _core
from skelfuse.io._values import MAX_COORDINATE_MM
from skelfuse.net import door

I64 = st.one_of(st.sampled_from([-(2**63), 2**63 - 1, -(2**53), 2**53, 2**53 - 1, 0]), st.integers(-(2**63), 2**63 - 1))
F32 = st.one_of(
    st.sampled_from([float(np.float32(v)) for v in (0.0, 1e6, 1e6 + 64, -1e10, 3.3e38, -3.3e38)]),
    st.floats(width=32, allow_nan=False, allow_infinity=False),
)


@settings(max_examples=300, deadline=None)
@given(
    device=I64,
    host=I64,
    bodies=st.integers(0, 3),
    data=st.data(),
)
def test_any_valid_frame_is_admitted_or_refused_with_a_reason(device, host, bodies, data):
    j = 32
    positions = data.draw(hnp.arrays(np.float32, (bodies, j, 3), elements=F32))
    confidence = data.draw(hnp.arrays(np.uint8, (bodies, j), elements=st.integers(0, 2)))
    wire = _core.encode_wire_frame(7, data.draw(st.integers(0, 2**32 - 1)), device, host, positions, confidence, np.arange(bodies, dtype=np.uint32))
    frame = _core.decode_wire_frame(wire)
    refusal = door.timestamp_refusal(frame) or door.position_refusal(frame)
    in_time = all(-door.TIMESTAMP_LIMIT_US < t < door.TIMESTAMP_LIMIT_US for t in (device, host))
    tracked = confidence > 0
    in_room = bool(np.all(np.abs(positions[tracked]) <= MAX_COORDINATE_MM))
    if refusal is None:
        assert in_time and in_room
        # What the pipeline does with an admitted frame: float64 time exact, ns fits an i64.
        assert float(device) == device and -(2**63) <= device * 1000 < 2**63
    else:
        reason, message = refusal
        assert reason in (door.DEVICE_TIMESTAMP_OUT_OF_RANGE, door.HOST_TIMESTAMP_OUT_OF_RANGE, door.POSITION_OUT_OF_RANGE)
        assert "camera 7" in message and "expected" in message
        assert not (in_time and in_room)
