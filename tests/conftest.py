"""Shared fixtures."""

from __future__ import annotations

from pathlib import Path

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


# -- a short closed-loop simulator run (tests/sim and tests/replay), once per session ----------
@pytest.fixture(scope="session")
def short_sim_run(thw_reference):
    """200 m of Thunderhill West with the simulator's defaults but the converged NMPC
    ``ipopt-warm`` (the default is the RTI; tests/replay replay this log with ipopt-warm and
    compare the commands), UKF."""
    from lapkit.sim.loop import SimSettings, simulate_closed_loop

    track, vehicle, _, reference = thw_reference
    result = simulate_closed_loop(vehicle, track, reference,
                                  SimSettings(distance_m=200.0, seed=3, solver="ipopt-warm"))
    return track, vehicle, result


@pytest.fixture(scope="session")
def short_sim_logs(short_sim_run, tmp_path_factory):
    """That run written in every format: ``(RunData, {format: path})``."""
    from lapkit.sim.record import to_rundata

    track, vehicle, result = short_sim_run
    run = to_rundata(result, track, vehicle, seed=3)
    return run, write_all(tmp_path_factory.mktemp("sim") / "short", run)


@pytest.fixture(scope="session")
def short_sim_replay(short_sim_logs, thw_reference, tmp_path_factory):
    """That log's MCAP ingested and replayed with the simulator's own controller
    (``ipopt-warm``, μ_lim 0.95), both written: ``(session, session_path, result,
    replay_path)`` (tests/replay and tests/report)."""
    from lapkit.ingest import ingest
    from lapkit.replay import ReplaySettings, replay_session, write_replay

    track, vehicle, _, reference = thw_reference
    _, paths = short_sim_logs
    folder = tmp_path_factory.mktemp("short-replay")
    session = ingest([paths["mcap"]], track=track)
    session_path = folder / "short_sim.parquet"
    session.write(session_path)
    result = replay_session(session, reference, vehicle,
                            ReplaySettings(config="ipopt-warm", mu_limit=0.95))
    replay_path = folder / "short_sim.replay.parquet"
    write_replay(result, replay_path)
    return session, session_path, result, replay_path


# -- the shipped 800 m simulator log as a session (tests/replay, tests/calibrate) ------------
SAMPLE_800M = Path(__file__).resolve().parents[1] / "sample_logs" / "thw_adaptive_muinit085.mcap"


@pytest.fixture(scope="session")
def sample_session_path(tmp_path_factory):
    from lapkit.ingest import ingest

    path = tmp_path_factory.mktemp("replay") / "muinit085.parquet"
    ingest([SAMPLE_800M], track="thunderhill_west").write(path)
    return path


@pytest.fixture
def cli():
    """``cli(*args) -> (exit code, stdout, stderr)``: lapkit's console entry point in this
    process (tests/logs, tests/ingest)."""
    from tests._cli import run_main_output

    return run_main_output


# -- parallel runs (pytest-xdist, commands/test): the tests that share the expensive session
# fixtures (the Thunderhill reference solve, the simulator run and its replay: ≈ 90 s of
# setup) run on one worker, so that no other worker builds them again
def pytest_collection_modifyitems(config, items):
    for item in items:
        if "thw_reference" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("thw_reference"))
