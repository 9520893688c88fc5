"""Shared fixtures."""

from __future__ import annotations

import pytest

from lapkit.logs import write_all
from lapkit.logs.synthetic import make_run
from lapkit.reference import ReferenceSettings, compute_reference
from lapkit.track import load_track
from lapkit.vehicle import load_preset


@pytest.fixture(scope="session")
def lc500():
    """The shipped LC 500 preset."""
    return load_preset("lc500")


@pytest.fixture(scope="session")
def lc500_no_resistance(lc500):
    """LC 500 without drag and rolling resistance: the paper's model exactly."""
    return lc500.replace(resistance__drag_area_m2=0.0, resistance__rolling_resistance=0.0)


@pytest.fixture(scope="session")
def ref_cache(tmp_path_factory):
    """A private cache directory shared by the session (also handed to CLI subprocesses)."""
    return tmp_path_factory.mktemp("lapkit-cache")


@pytest.fixture(scope="session")
def thw_reference(ref_cache):
    import os

    os.environ["LAPKIT_CACHE_DIR"] = str(ref_cache)
    track = load_track("thunderhill_west")
    vehicle = load_preset("lc500")
    settings = ReferenceSettings(ds_m=3.0, mu_limit=0.95)
    reference, cached = compute_reference(track, vehicle, settings)
    assert not cached
    return track, vehicle, settings, reference


# -- a synthetic run written in every format (tests/logs and tests/ingest), once per session --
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
