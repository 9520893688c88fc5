"""``lapkit sweep`` on a local cluster of two worker processes against the serial run; a worker
killed mid-run; a rerun that resumes."""

from __future__ import annotations

import math
import os
import signal

import numpy as np
import pandas as pd
import pytest

from lapkit.scale import ClusterSettings, ResultStore, open_client, parts_dir_for, run_tasks
from lapkit.scale.grid import load_grid
from lapkit.scale.sweep import METRICS, prepare, run_point
from tests._cli import run_main

pytestmark = pytest.mark.slow

GRID = """
track = "thunderhill_west"
solver = "rti-hpipm"
distance_m = 80.0

[grid]
seed = [0, 1]
controller = ["adaptive", "fixed"]
"""
#: wall-clock figures: not expected to repeat
TIMING = {"solve_median_ms", "solve_p95_ms", "solve_max_ms", "solve_over_budget_pct"}


@pytest.fixture(scope="module")
def grid_file(tmp_path_factory, thw_reference):
    """The sweep file; thw_reference puts the reference in the session's private cache
    (LAPKIT_CACHE_DIR, which the workers inherit), so the sweep loads it."""
    path = tmp_path_factory.mktemp("sweep") / "grid.toml"
    path.write_text(GRID)
    return path


@pytest.fixture(scope="module")
def serial(grid_file):
    """Every point run in this process, one after the other."""
    tasks = prepare(load_grid(grid_file))
    return pd.DataFrame([run_point(**t.kwargs) for t in tasks])


def assert_same_rows(table: pd.DataFrame, serial: pd.DataFrame) -> None:
    assert len(table) == len(serial) == 4
    assert (table["task_status"] == "ok").all()
    assert list(table["point"]) == list(serial["point"]) == [0, 1, 2, 3]
    assert list(table["seed"]) == list(serial["seed"])
    assert list(table["controller"]) == list(serial["controller"])
    for name in METRICS:
        a, b = table[name].to_numpy(), serial[name].to_numpy()
        if name in TIMING:
            assert np.all(np.isfinite(a.astype(float)))
        elif a.dtype.kind in "fc" or b.dtype.kind in "fc":
            # the RTI's arithmetic is the same in both; a different BLAS threading of the test
            # process may change the last digits (measured: none)
            np.testing.assert_allclose(a.astype(float), b.astype(float), rtol=1e-9, atol=1e-12,
                                       err_msg=name)
        else:
            assert list(a) == list(b), name


def test_two_workers_give_the_serial_run(grid_file, serial, tmp_path):
    out = tmp_path / "sweep.parquet"
    code, err = run_main("sweep", grid_file, "-o", out, "--workers", 2)
    assert code == 0, err
    table = pd.read_parquet(out)
    assert_same_rows(table, serial)
    assert table["task_worker"].nunique() == 2
    assert not parts_dir_for(out).exists()  # all done: the parts are gone
    # the points are as asked and the numbers are of those runs
    # the last 100 Hz sample is up to 10 ms (0.25 m at 25 m/s) short of the end
    assert serial["driven_m"].between(79.5, 80.5).all()
    assert serial["completed"].all()
    fixed = serial[serial["controller"] == "fixed"]
    assert (fixed["mu_front_est_final"] != fixed["mu_front_true_final"]).all()  # UKF still ran
    # again: nothing to run, the table untouched
    before = out.stat().st_mtime_ns
    code, err = run_main("sweep", grid_file, "-o", out)
    assert code == 0 and out.stat().st_mtime_ns == before


def test_a_killed_worker_does_not_lose_a_point_and_a_rerun_resumes(grid_file, serial,
                                                                  tmp_path):
    tasks = prepare(load_grid(grid_file))
    out = tmp_path / "sweep.parquet"
    store = ResultStore(parts_dir_for(out))
    killed = []
    with open_client(ClusterSettings(workers=2)) as client:
        def kill_one(event: dict) -> None:
            if not killed:  # a task is running: kill one of the two worker processes
                pid = sorted(client.run(os.getpid).values())[0]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        run = run_tasks(tasks, client=client, store=store, on_event=kill_one)
    assert killed and not run.failed and len(run.outcomes) == 4
    pids = {int(o.worker.rsplit(":", 1)[1]) for o in run.outcomes.values()}
    assert killed[0] not in pids  # every point was finished by a live worker
    table = store.table([t.key for t in tasks])
    assert_same_rows(table, serial)
    # lose one stored point: the command runs only that one and keeps the others as stored
    lost = tasks[2].key
    next(p for p in store.folder.iterdir() if p.name.startswith(lost)).unlink()
    code, err = run_main("sweep", grid_file, "-o", out, "--workers", 1)
    assert code == 0, err
    again = pd.read_parquet(out)
    assert_same_rows(again, serial)
    kept = again["task_key"] != lost
    pd.testing.assert_frame_equal(again[kept].reset_index(drop=True),
                                  table[table["task_key"] != lost].reset_index(drop=True),
                                  check_dtype=False)
    assert not math.isclose(again.loc[~kept, "task_wall_s"].iloc[0],
                            table.loc[table["task_key"] == lost, "task_wall_s"].iloc[0])
