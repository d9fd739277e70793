"""Shared fixtures: where the real recordings of ``../shared/data`` are, small helpers, and the
hypothesis profile.

Real data is read in place (never copied into the repository). ``SKELFUSE_SHARED_DATA`` overrides
the location; a test whose file is missing skips with a message naming the path.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# `make test` is repeatable: hypothesis draws the same examples on every run and machine, so a red
# CI run is a real failure, not a rare draw, and no example is timed out on a busy machine.
# HYPOTHESIS_PROFILE=explore draws new examples each run (hypothesis' own default) to hunt for bugs.
settings.register_profile("repeatable", derandomize=True, deadline=None, database=None)
settings.register_profile("explore", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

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
