"""Shared fixtures: where the real recordings of ``../shared/data`` are, and small helpers.

Real data is read in place (never copied into the repository). ``SKELFUSE_SHARED_DATA`` overrides
the location; a test whose file is missing skips with a message naming the path.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


def shared_data_dir() -> Path:
    env = os.environ.get("SKELFUSE_SHARED_DATA")
    if env:
        return Path(env)
    return REPO_ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data():
    """Return a function ``path(*parts)`` that resolves a file under shared/data or skips."""

    def resolve(*parts: str) -> Path:
        p = shared_data_dir().joinpath(*parts)
        if not p.exists():
            pytest.skip(f"real data not found: {p}")
        return p

    return resolve
