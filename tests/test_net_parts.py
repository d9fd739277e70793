"""The live system's pieces on their own: clock estimation, One-Euro, assignment, association, auth, fused frames."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import skelfuse as sf
from skelfuse import _core as sf_core
from skelfuse.net import auth
from skelfuse.net.assignment import gated_assignment, linear_sum_assignment
from skelfuse.net.association import Observation, PersonTracker, body_sizes, distance_matrix_mm, mirror_permutation
from skelfuse.net.clock import ClockEstimator
from skelfuse.net.published import FusedMessage, decode_fused, encode_fused
from skelfuse.one_euro import OneEuroConfig, OneEuroFilter

PERIOD_US = 33_333


# ----------------------------------------------------------------------------- clock
def feed(est: ClockEstimator, device_us: np.ndarray, arrival_us: np.ndarray) -> None:
    for d, a in zip(device_us.tolist(), arrival_us.tolist()):
        est.update(int(d), int(a))


def delays_us(n: int, seed: int) -> np.ndarray:
    """LAN-like one-way delays: 300 µs floor, exponential jitter, a few 30 ms stalls."""
    rng = np.random.default_rng(seed)
    d = 300 + rng.exponential(700, n)
    d[rng.random(n) < 0.02] += 30_000
    return d


@pytest.mark.parametrize("offset_us,drift_ppm", [(0, 0.0), (5_000_000, 0.0), (-123_456, 400.0), (42_000, -250.0)])
def test_clock_recovers_offset_and_drift(offset_us, drift_ppm):
    n = 900  # 30 s at 30 fps
    true_us = np.arange(n) * PERIOD_US + 10**12
    device_us = true_us - offset_us - drift_ppm * 1e-6 * (true_us - true_us[0])
    est = ClockEstimator()
    feed(est, device_us.astype(np.int64), (true_us + delays_us(n, 1)).astype(np.int64))
    # The estimate maps device time to the server time of an undelayed arrival: within 1 ms of truth + floor.
    mapped = np.array([est.to_server_us(int(d)) for d in device_us[-60:]])
    assert np.abs(mapped - (true_us[-60:] + 300)).max() < 1_000
    assert abs(est.drift_ppm - drift_ppm) < 30
    assert est.to_device_us(est.to_server_us(int(device_us[-1]))) == pytest.approx(device_us[-1], abs=2)


def test_clock_follows_a_jump_and_ignores_a_stall():
    n = 600
    true_us = np.arange(n) * PERIOD_US + 10**12
    device_us = true_us.copy()
    device_us[300:] += 2_000_000  # the device clock steps 2 s forward
    arrival = true_us + 500
    arrival[100:103] += 200_000  # a 0.2 s network stall of three frames: not a jump
    est = ClockEstimator()
    feed(est, device_us[:200], arrival[:200])
    assert est.jumps == 0
    feed(est, device_us[200:], arrival[200:])
    assert est.jumps == 1
    assert abs(est.to_server_us(int(device_us[-1])) - arrival[-1]) < 1_000


# ----------------------------------------------------------------------------- filter
def test_one_euro_lag_on_a_ramp_matches_the_stated_formula():
    cfg = OneEuroConfig()
    speed_mm_s, fps = 500.0, 120.0
    f = OneEuroFilter(cfg)
    t = np.arange(600) / fps
    out = np.array([f(np.array([speed_mm_s * ti]), ti)[0] for ti in t])
    lag_s = (speed_mm_s * t[-1] - out[-1]) / speed_mm_s
    # Discrete first-order low-pass: lag = tau + half a frame at most; the formula states tau.
    assert cfg.lag_s(speed_mm_s) <= lag_s <= cfg.lag_s(speed_mm_s) + 1.0 / fps
    assert f.last_lag_s == pytest.approx(cfg.lag_s(speed_mm_s), rel=0.05)


def test_one_euro_reduces_jitter_at_rest_and_restarts_after_a_gap():
    rng = np.random.default_rng(0)
    f = OneEuroFilter()
    noisy = 1000 + rng.normal(0, 5, (300, 32, 3))
    out = np.array([f(x, i / 30) for i, x in enumerate(noisy)])
    assert out[50:].std(axis=0).mean() < 0.5 * noisy[50:].std(axis=0).mean()  # 5 mm in, ~2 mm out (filters.py)
    jumped = np.full((32, 3), 3000.0)
    np.testing.assert_array_equal(f(jumped, 300 / 30 + 1.0), jumped.astype(np.float32))  # 1 s gap: restart


def test_one_euro_passes_nan_joints_and_restarts_them():
    f = OneEuroFilter()
    x = np.ones((2, 3))
    f(x, 0.0)
    y = x.copy()
    y[1] = np.nan
    assert np.isnan(f(y, 1 / 30)[1]).all()
    np.testing.assert_array_equal(f(np.full((2, 3), 7.0), 2 / 30)[1], [7, 7, 7])


class NumpyOneEuro:
    """Reference: the NumPy One-Euro the live server ran before the Rust one (same semantics)."""

    def __init__(self, c: OneEuroConfig) -> None:
        self.c, self.state = c, None

    def __call__(self, x: np.ndarray, t_s: float) -> np.ndarray:
        alpha = lambda fc, dt: 1.0 / (1.0 + 1.0 / (2 * np.pi * fc) / dt)  # noqa: E731
        x = np.asarray(x, np.float64)
        if self.state is None or not (0.0 < t_s - self.state[3] <= self.c.max_gap_s):
            self.state = (x.copy(), x.copy(), np.zeros_like(x), t_s)
            return x
        filtered, raw, speed, last = self.state
        dt = t_s - last
        fresh = ~np.isfinite(raw)
        with np.errstate(invalid="ignore"):
            new_speed = speed + alpha(self.c.derivative_cutoff_hz, dt) * (np.where(fresh, 0.0, (x - raw) / dt) - speed)
            cutoff = self.c.min_cutoff_hz + self.c.beta_per_mm_s * np.abs(new_speed)
            out = filtered + alpha(cutoff, dt) * (x - filtered)
        out = np.where(fresh | ~np.isfinite(out), x, out)
        self.state = (out, x, np.where(np.isfinite(new_speed), new_speed, 0.0), t_s)
        return out


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.5, 5.0), st.floats(0.0, 0.05))
def test_one_euro_equals_the_numpy_reference(seed, min_cutoff, beta):
    """Golden: the Rust filter (per sample and per sequence) against NumPy, with NaN joints and gaps."""
    rng = np.random.default_rng(seed)
    config = OneEuroConfig(min_cutoff_hz=min_cutoff, beta_per_mm_s=beta)
    x = np.cumsum(rng.normal(0, 20, (90, 4, 3)), axis=0).astype(np.float32)
    x[rng.random((90, 4)) < 0.1] = np.nan
    t = np.cumsum(np.where(rng.random(90) < 0.05, 0.8, 1 / 30))  # a few gaps longer than max_gap_s
    ref, ours = NumpyOneEuro(config), OneEuroFilter(config)
    want = np.array([ref(xi, ti) for xi, ti in zip(x, t)])
    got = np.array([ours(xi, ti) for xi, ti in zip(x, t)])
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-3)
    whole = sf_core.OneEuroFilter(min_cutoff_hz=min_cutoff, beta_per_mm_s=beta).filter_sequence(x, t.tolist())
    np.testing.assert_array_equal(whole, got)


def test_one_euro_refuses_bad_parameters_and_shapes():
    with pytest.raises(sf.InputValueError, match="min_cutoff_hz"):
        OneEuroFilter(OneEuroConfig(min_cutoff_hz=0.0))
    with pytest.raises(sf.ShapeError, match="timestamps"):
        sf_core.OneEuroFilter().filter_sequence(np.zeros((3, 2), np.float32), [0.0, 1.0])
    with pytest.raises(sf.InputValueError, match="finite"):
        OneEuroFilter()(np.zeros(3), float("nan"))


# ----------------------------------------------------------------------------- assignment
@settings(max_examples=80, deadline=None)
@given(hnp.arrays(np.float64, st.tuples(st.integers(1, 6), st.integers(1, 6)), elements=st.floats(0, 1000)))
def test_assignment_matches_scipy(cost):
    scipy_opt = pytest.importorskip("scipy.optimize")
    rows, cols = linear_sum_assignment(cost)
    r2, c2 = scipy_opt.linear_sum_assignment(cost)
    assert len(rows) == min(cost.shape) and len(set(cols.tolist())) == len(cols)
    assert cost[rows, cols].sum() == pytest.approx(cost[r2, c2].sum())


def test_gated_assignment_never_pairs_beyond_the_gate():
    cost = np.array([[10.0, 900.0], [800.0, 950.0]])
    rows, cols = gated_assignment(cost, 400.0)
    assert rows.tolist() == [0] and cols.tolist() == [0]
    with pytest.raises(sf.InputValueError, match="finite"):
        linear_sum_assignment(np.array([[np.nan]]))


# ----------------------------------------------------------------------------- association
@pytest.fixture(scope="module")
def scene():
    from skelfuse.net.sources import SimScene

    return SimScene("paper3", people=2, seconds=6)


def observations(scene, n: int, people: set[int] | None = None) -> list[Observation]:
    out = []
    for k in range(scene.rig.num_cameras):
        frame = scene.camera_frame(k, n)
        if frame is None:
            continue
        _, ids, pos, conf = frame
        world = sf.transform_points(scene.rig.world_from_camera[k], pos)
        out += [Observation(k, b, world[b], conf[b]) for b in range(len(ids)) if people is None or ids[b] in people]
    return out


def run_tracker(tracker, scene, frames, people=None):
    """Feed frames; return {person id: set of true person indices it was matched to}."""
    seen: dict[int, set[int]] = {}
    for n in frames:
        obs = observations(scene, n, people)
        truth = scene.truth_in_world(n)
        for a in tracker.associate(n / 30, obs):
            views = [o for o in obs if a.views.get(o.camera) == o.body]
            skeleton = np.mean([o.joints_in_world for o in views], axis=0)
            tracker.observe_fused(a.person_id, n / 30, skeleton)
            nearest = int(np.argmin([np.linalg.norm(skeleton - t, axis=-1).mean() for t in truth]))
            seen.setdefault(a.person_id, set()).add(nearest)
            assert len(a.views) == len(set(a.views))  # one body per camera and person
    return seen


def test_two_people_keep_their_ids(scene):
    tracker = PersonTracker(sf.K4ABT_32)
    seen = run_tracker(tracker, scene, range(1000, 1150))
    assert seen == {1: {0}, 2: {1}}


def test_a_person_leaving_and_coming_back_gets_the_same_id(scene):
    tracker = PersonTracker(sf.K4ABT_32)
    run_tracker(tracker, scene, range(1000, 1060))
    run_tracker(tracker, scene, range(1060, 1120), people={1})  # person 2 leaves for 2 s
    assert 2 in tracker.lost
    seen = run_tracker(tracker, scene, range(1120, 1180))
    assert seen == {1: {0}, 2: {1}} and tracker.reidentified == 1


def test_distance_is_mirror_invariant_and_size_scales():
    names = list(sf.K4ABT_32.names)
    mirror = mirror_permutation(sf.K4ABT_32)
    assert names[mirror[names.index("HAND_LEFT")]] == "HAND_RIGHT" and mirror[0] == 0
    rng = np.random.default_rng(0)
    skel = rng.normal(0, 300, (1, 32, 3))
    conf = np.full((1, 32), 2, np.uint8)
    assert distance_matrix_mm(skel[:, mirror], conf, skel, mirror)[0, 0] == pytest.approx(0.0)
    assert distance_matrix_mm(skel + [0, 0, 100], conf, skel)[0, 0] == pytest.approx(100.0)
    bones = np.asarray(sf.K4ABT_32.bones)
    reference = np.asarray(sf.K4ABT_32.reference_bone_lengths_mm, np.float64)
    s1, s2 = body_sizes(np.concatenate([skel, 1.1 * skel]), np.concatenate([conf, conf]), bones, reference)
    assert s2 / s1 == pytest.approx(1.1)


# ----------------------------------------------------------------------------- auth, published frames
def test_loopback_rules_and_tokens(monkeypatch):
    assert auth.is_loopback("tcp://127.0.0.1:5555") and auth.is_loopback("tcp://localhost:1") and auth.is_loopback("tcp://[::1]:9")
    assert not auth.is_loopback("tcp://0.0.0.0:5555") and not auth.is_loopback("tcp://10.1.2.3:5555")
    with pytest.raises(sf.InputValueError, match="not a loopback address"):
        auth.check_bind_allowed("tcp://0.0.0.0:5555", None)
    auth.check_bind_allowed("tcp://0.0.0.0:5555", b"x" * 16)
    with pytest.raises(sf.InputValueError, match="at least 16"):
        auth.resolve_token("short")
    monkeypatch.setenv(auth.TOKEN_ENV, "0123456789abcdef")
    token = auth.resolve_token(None)
    tag = auth.tag(token, b"frame")
    assert auth.verify(token, b"frame", tag) and not auth.verify(token, b"frame!", tag) and not auth.verify(b"y" * 16, b"frame", tag)


def test_fused_frame_round_trip_and_errors():
    rng = np.random.default_rng(0)
    msg = FusedMessage(123, 7, rng.normal(size=(32, 3)).astype(np.float32), rng.random(32).astype(np.float32), 3, 2_000, 1_000)
    back = decode_fused(encode_fused(msg))
    assert (back.timestamp_us, back.person_id, back.num_cameras, back.latency_ms) == (123, 7, 3, 1.0)
    np.testing.assert_array_equal(back.positions, msg.positions)
    data = encode_fused(msg)
    with pytest.raises(sf.WireError, match="expected 552"):
        decode_fused(data[:-1])
    with pytest.raises(sf.WireError, match="bad magic"):
        decode_fused(b"XXXX" + data[4:])
    with pytest.raises(sf.WireError, match="version 9"):
        decode_fused(data[:4] + b"\x09\x00" + data[6:])
