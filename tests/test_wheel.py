"""The wheel `make wheel` builds installs and runs where no Rust toolchain is.

`make test` builds the wheel first (its `wheel` prerequisite) and hands its path over in
``SKELFUSE_WHEEL``. Run alone, the test takes the newest wheel of this version in ``dist/`` if it is
newer than every file in ``crates/`` and ``python/``, and skips otherwise (saying to run
``make wheel``): building a release wheel takes minutes, so the test never builds one itself.

Its tag must say abi3 and manylinux, and ``auditwheel show`` must agree. It goes into a fresh venv
whose PATH holds only the venv's ``bin``, ``/usr/bin`` and ``/bin`` (no cargo, no rustc). The venv
sees the system site-packages, so numpy, opencv & co. are not downloaded again; skelfuse itself is
installed into the venv (``--ignore-installed``) and the test checks that the skelfuse it imports
is the venv's, not the editable install of the checkout.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _version() -> str:
    cargo = (ROOT / "Cargo.toml").read_text()
    return re.search(r'^\[workspace\.package\]\s*\nversion = "([^"]+)"', cargo, re.M).group(1)


def _newest_source_mtime() -> float:
    """Of the files in crates/ and python/ that go into a wheel: not byte code, nor the editable
    install's own build of the extension."""
    return max(
        p.stat().st_mtime
        for d in ("crates", "python")
        for p in (ROOT / d).rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".so")
    )


def _wheel() -> Path:
    env = os.environ.get("SKELFUSE_WHEEL")
    if env:
        path = Path(env).resolve()
        assert path.is_file(), f"SKELFUSE_WHEEL={env} is not a file"
        return path
    wheels = sorted((ROOT / "dist").glob(f"skelfuse-{_version()}-*.whl"), key=lambda p: p.stat().st_mtime)
    if not wheels:
        pytest.skip("no wheel: SKELFUSE_WHEEL is unset and dist/ holds no skelfuse wheel of this version (run `make wheel`)")
    if wheels[-1].stat().st_mtime < _newest_source_mtime():
        pytest.skip(f"{wheels[-1].relative_to(ROOT)} is older than the sources in crates/ or python/ (run `make wheel`)")
    return wheels[-1]


@pytest.fixture(scope="module")
def wheel() -> Path:
    return _wheel()


def test_wheel_is_abi3_manylinux(wheel):
    name = wheel.name
    assert "abi3" in name, name
    assert "manylinux" in name, name
    with zipfile.ZipFile(wheel) as z:
        files = z.namelist()
        wheel_meta = z.read(next(f for f in files if f.endswith(".dist-info/WHEEL"))).decode()
    assert any(re.fullmatch(r"skelfuse/_core\.abi3\.so", f) for f in files), files
    assert "Root-Is-Purelib: false" in wheel_meta
    assert re.search(r"^Tag: cp310-abi3-manylinux", wheel_meta, re.M), wheel_meta


def test_wheel_passes_auditwheel(wheel):
    """No shared library outside the manylinux policy (libusb is vendored, statically), and glibc
    symbol versions no newer than the wheel's tag says."""
    done = subprocess.run([sys.executable, "-m", "auditwheel", "show", str(wheel)], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    out = " ".join(done.stdout.split())
    # the platform tags of the name, e.g. manylinux_2_34_x86_64, or manylinux2014_x86_64.manylinux_2_17_x86_64
    tags = wheel.name.removesuffix(".whl").split("-")[-1].split(".")
    consistent = re.search(r'consistent with the following platform tag: "([^"]+)"', out)
    assert consistent and consistent.group(1) in tags, (tags, out)
    assert "external shared libraries are required" not in out, out


RUN = """
import sys
import numpy as np
import skelfuse as sf
print("FILE", sf.__file__)
s = sf.sim.simulate("paper3", "walk", seconds=1, seed=0)
fuser = sf.Fuser(s.rig, "robust")
frame = fuser.fuse(s.positions[0], s.confidence[0])
batch = fuser.fuse_batch(s.positions, s.confidence)
print("FRAME", frame.positions.shape, frame.positions.dtype, frame.confidence.shape)
print("BATCH", batch.shape, s.positions.shape)
assert frame.positions.shape == (32, 3), frame.positions.shape
assert frame.positions.dtype == np.float32
assert frame.confidence.shape == (32,), frame.confidence.shape
assert batch.shape == (s.positions.shape[0], 32, 3), batch.shape
assert np.isfinite(frame.positions).all()
"""


def test_wheel_installs_and_runs_without_rust(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    bindir = venv / "bin"
    path = os.pathsep.join([str(bindir), "/usr/bin", "/bin"])
    for tool in ("cargo", "rustc", "maturin"):
        assert shutil.which(tool, path=path) is None, f"{tool} is on the venv's PATH {path}"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "CARGO", "RUSTUP", "VIRTUAL_ENV"))}
    env.update(PATH=path, PIP_DISABLE_PIP_VERSION_CHECK="1")
    py = str(bindir / "python")

    def run(*cmd: str) -> str:
        done = subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True)
        assert done.returncode == 0, f"{' '.join(cmd)}\n{done.stdout}\n{done.stderr}"
        return done.stdout

    t0 = time.perf_counter()
    # skelfuse into the venv even though the system site-packages hold the editable install …
    run(py, "-m", "pip", "install", "-q", "--only-binary", ":all:", "--no-deps", "--ignore-installed", str(wheel))
    t1 = time.perf_counter()
    # … then its dependencies resolved from the wheel's metadata (already there, so nothing is fetched).
    run(py, "-m", "pip", "install", "-q", "--only-binary", ":all:", str(wheel))
    t2 = time.perf_counter()
    print(f"wheel {wheel.name} ({wheel.stat().st_size / 1e6:.1f} MB): install {t1 - t0:.1f} s, dependencies checked {t2 - t1:.1f} s")

    assert "usage" in run(str(bindir / "skelfuse"), "demo", "--help").lower()
    out = run(py, "-c", RUN)
    file = Path(re.search(r"^FILE (.*)$", out, re.M).group(1)).resolve()
    assert file.is_relative_to(venv.resolve()), f"skelfuse imported from {file}, not from the venv"
    assert "FRAME (32, 3) float32 (32,)" in out, out
