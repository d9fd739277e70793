"""Every SIMD path this CPU runs gives the same fusion: each path in its own process
(``SKELFUSE_SIMD`` is read once per process), the results compared with each other; a path the CPU
lacks, or a name that is none, is refused when ``skelfuse`` is imported, with a message that says
what this CPU runs."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import skelfuse as sf

pytestmark = pytest.mark.kernels

SUPPORTED = sf.cpu_features()["supported"]

# One simulated session through the paper's network (random weights, 384->128->128->128->96; direct
# and residual over the world `robust` offset) and through `robust`, one frame at a time and as one batch.
SCRIPT = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import skelfuse as sf

    session = sf.sim.simulate("paper3", ["walk", "reach"], seconds=4, seed=7)
    rng = np.random.default_rng(11)
    sizes = [3 * 32 * 4, 128, 128, 128, 96]
    weights = [(rng.normal(size=(b, a)) / np.sqrt(a)).astype(np.float32) for a, b in zip(sizes[:-1], sizes[1:])]
    biases = [rng.normal(scale=0.1, size=b).astype(np.float32) for b in sizes[1:]]
    std = dict(input_mean=np.zeros(sizes[0], np.float32), input_std=np.full(sizes[0], 100, np.float32),
               output_mean=np.zeros(96, np.float32), output_std=np.full(96, 2, np.float32))
    offset = sf.training.TrainConfig(offset="world_robust").offset_settings_or_default()
    model = sf.FusionModel.from_arrays(weights, biases, camera_ids=session.rig.camera_ids, max_correction_mm=5.0,
                                       output_offset=offset["output_offset"], offset_level_weights=offset["level_weights"],
                                       offset_inlier_distance_mm=offset["inlier_distance_mm"],
                                       offset_iterations=offset["iterations"], **std)
    direct = sf.FusionModel.from_arrays(weights, biases, camera_ids=session.rig.camera_ids, **std)
    out = {"features": sf.cpu_features()}
    for name, method in [("robust", "robust"), ("mlp", model), ("direct", direct)]:
        fuser = sf.Fuser(session.rig, method)
        out[name + "_batch"] = fuser.fuse_batch(session.positions, session.confidence)
        fuser = sf.Fuser(session.rig, method)
        out[name + "_frames"] = np.stack([fuser.fuse(p, c).positions for p, c in zip(session.positions[:40], session.confidence[:40])])
    out["forward"] = direct.forward(sf.Fuser(session.rig, direct).features(session.positions[:64], session.confidence[:64]))
    np.savez(sys.argv[1], **{k: v for k, v in out.items() if k != "features"})
    print(json.dumps(out["features"]))
    """
)


def run_on(path: str | None, *args: str, code: str = SCRIPT) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("SKELFUSE_SIMD", None)
    if path is not None:
        env["SKELFUSE_SIMD"] = path
    return subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = {}
    for path in SUPPORTED:
        file = tmp_path_factory.mktemp("simd") / f"{path}.npz"
        done = run_on(path, str(file))
        assert done.returncode == 0, done.stderr
        assert f'"path": "{path}"' in done.stdout, done.stdout
        out[path] = dict(np.load(file))
    return out


def test_every_path_fuses_alike(results):
    """The paths are different arithmetic (vector widths, fused multiply-adds, the sigmoid's 2^n):
    the network's output agrees to its documented 1e-5 relative and every fused joint within 0.05 mm
    (measured: `robust` bit for bit, the network's skeletons within 0.3 µm)."""
    base = results["portable"]
    for path, got in results.items():
        np.testing.assert_allclose(got["forward"], base["forward"], rtol=1e-5, atol=1e-4, err_msg=path)
        for key in base:
            if key == "forward":
                continue
            a, b = got[key], base[key]
            np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f"{path} {key}")
            diff = np.abs(a - b)[~np.isnan(a)]
            assert np.median(diff) < 1e-3 and diff.max() < 0.05, f"{path} {key}: median {np.median(diff)} max {diff.max()} mm"


def test_each_path_fuses_frames_as_it_fuses_batches(results):
    """Within one path, fuse() frame by frame and fuse_batch agree (the batch's tiles and matrix
    products are that path's too)."""
    for path, got in results.items():
        for name in ["robust", "mlp", "direct"]:
            frames, batch = got[name + "_frames"], got[name + "_batch"][:40]
            np.testing.assert_allclose(frames, batch, atol=2e-3, err_msg=f"{path} {name}")


def test_cpu_features_names_the_path_that_runs():
    cpu = sf.cpu_features()
    assert cpu["path"] in cpu["supported"] and cpu["best"] == cpu["supported"][-1]
    assert cpu["supported"][0] == "portable" and cpu["error"] is None
    requested = os.environ.get("SKELFUSE_SIMD")
    assert cpu["path"] == (requested or cpu["best"])
    done = subprocess.run([sys.executable, "-m", "skelfuse.cli", "info", "--cpu"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert cpu["cpu"] in done.stdout and f"running    {cpu['path']}" in done.stdout


def test_a_path_that_cannot_run_here_is_refused_at_import():
    done = run_on("sse9", code="import skelfuse")
    assert done.returncode != 0
    assert 'SKELFUSE_SIMD="sse9" is not a SIMD path: expected one of portable, avx2, avx512' in done.stderr
    assert "Traceback" in done.stderr and "InputValueError" in done.stderr
    for path in {"portable", "avx2", "avx512"} - set(SUPPORTED):
        done = run_on(path, code="import skelfuse")
        assert done.returncode != 0
        assert f"SKELFUSE_SIMD={path} asks for instructions this CPU does not have; it runs {', '.join(SUPPORTED)}" in done.stderr
