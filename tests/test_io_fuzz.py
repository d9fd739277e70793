"""Robustness: random bytes, random truncations and random byte flips never raise anything but
RecordingError (or, for a cut-off session, a TruncatedSessionWarning) — from every reader."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.errors import RecordingError
from skelfuse.io import (
    Recording,
    SessionWriter,
    TruncatedSessionWarning,
    read_bvh,
    read_k4abt_csv,
    read_ntu_skeleton,
    read_offline_json,
    read_session,
    write_k4abt_csv,
    write_offline_json,
)

J = len(sf.K4ABT_32.names)
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _sample_recording():
    rng = np.random.default_rng(5)
    return Recording(
        timestamps_us=np.array([0, 0, 33_333]),
        body_ids=np.array([1, 2, 1]),
        positions=rng.normal(0, 500, (3, J, 3)).astype(np.float32),
        confidence=rng.integers(0, 3, (3, J)).astype(np.uint8),
        orientations=rng.normal(0, 1, (3, J, 4)).astype(np.float32),
    )


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    rec = _sample_recording()
    with SessionWriter(d / "s.mcap", metadata={"k": "v"}) as w:
        w.write_recording(3, rec)
        w.write_fused(0, rec.positions[0], np.ones(J))
    write_k4abt_csv(rec, d / "positions_3d.csv")
    write_offline_json(rec, d / "o.json")
    (d / "t.bvh").write_text(
        "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        " End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0 0 0 0\n1 2 3 4 5 6\n"
    )
    joint = " ".join(["0.1"] * 11) + " 2"
    (d / "n.skeleton").write_text("1\n1\n" + "5 0 0 0 0 0 0 0 0 2\n25\n" + "\n".join([joint] * 25) + "\n")
    return d


READERS = {
    "s.mcap": read_session,
    "positions_3d.csv": lambda p: read_k4abt_csv(p, orientations=False),
    "o.json": read_offline_json,
    "t.bvh": read_bvh,
    "n.skeleton": read_ntu_skeleton,
}


def _only_recording_errors(reader, path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedSessionWarning)
        try:
            reader(path)
        except RecordingError:
            pass


@pytest.mark.parametrize("name", sorted(READERS))
def test_samples_are_valid(samples, name):
    READERS[name](samples / name)


@pytest.mark.parametrize("name", sorted(READERS))
@FUZZ
@given(data=st.data())
def test_random_truncation_and_flips(samples, name, data, tmp_path_factory):
    original = (samples / name).read_bytes()
    cut = data.draw(st.integers(0, len(original)), label="cut")
    mutated = bytearray(original[:cut])
    for _ in range(data.draw(st.integers(0, 4), label="flips")):
        if mutated:
            i = data.draw(st.integers(0, len(mutated) - 1))
            mutated[i] = data.draw(st.integers(0, 255))
    path = tmp_path_factory.mktemp("case") / name
    path.write_bytes(bytes(mutated))
    _only_recording_errors(READERS[name], path)


@pytest.mark.parametrize("name", sorted(READERS))
@FUZZ
@given(blob=st.binary(max_size=2000))
def test_random_bytes(name, blob, tmp_path_factory):
    path = tmp_path_factory.mktemp("rand") / name
    path.write_bytes((b"\x89MCAP0\r\n" if name.endswith(".mcap") else b"") + blob)
    _only_recording_errors(READERS[name], path)
