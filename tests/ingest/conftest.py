"""A synthetic run written in every format, once per test session."""

from __future__ import annotations

import pytest

from lapkit.logs import write_all
from lapkit.logs.synthetic import make_run
from lapkit.track import load_track


@pytest.fixture(scope="session")
def track():
    return load_track("thunderhill_west")


@pytest.fixture(scope="session")
def synthetic(track):
    """80 s from 150 m before the line: one complete lap plus a bit."""
    return make_run(track, duration_s=80.0, s0_m=track.length_m - 150.0, seed=3)


@pytest.fixture(scope="session")
def written(synthetic, tmp_path_factory):
    return write_all(tmp_path_factory.mktemp("logs") / "run", synthetic.run)
