"""Replay statistics against hand calculations."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lapkit.replay.stats import longest_gap_m, solve_statistics, turn_labels


def _solves(times_ms, iterations, success, s_m, skipped=None):
    n = len(times_ms)
    return pd.DataFrame({"plan_wall_ms": times_ms, "plan_cpu_ms": times_ms,
                         "backend_ms": np.asarray(times_ms) / 2, "iterations": iterations,
                         "success": success, "s_m": s_m,
                         "skipped": skipped if skipped is not None else [False] * n,
                         "status": ["Solve_Succeeded" if ok else "Maximum_Iterations_Exceeded"
                                    for ok in success]})


def test_mean_std_percentiles_and_failures_by_hand():
    df = _solves([10.0, 20.0, 30.0, 40.0], [10, 12, 14, 16], [True, False, False, True],
                 [0.0, 1.0, 2.5, 4.0])
    out = solve_statistics(df)
    assert out["solve_ms_mean"] == 25.0
    assert out["solve_ms_std"] == pytest.approx(math.sqrt((225 + 25 + 25 + 225) / 4))
    assert out["solve_ms_median"] == 25.0
    assert out["solve_ms_p95"] == pytest.approx(40.0 - 0.05 * 3 * 10.0)  # linear, rank 2.85
    assert out["backend_ms_max"] == 20.0
    assert out["iterations_mean"] == 13.0 and out["iterations_std"] == pytest.approx(
        math.sqrt(5.0))
    assert out["failures"] == 2 and out["failure_share"] == 0.5
    assert out["longest_gap_m"] == 4.0  # the two successes at 0 m and 4 m
    assert out["statuses"] == {"Solve_Succeeded": 2, "Maximum_Iterations_Exceeded": 2}


def test_skipped_instants_are_neither_solves_nor_failures():
    df = _solves([10.0, math.nan, 30.0], [5, 0, 7], [True, False, True], [0.0, 1.0, 2.0],
                 skipped=[False, True, False])
    out = solve_statistics(df)
    assert (out["instants"], out["solves"], out["skipped"], out["failures"]) == (3, 2, 1, 0)
    assert out["solve_ms_mean"] == 20.0 and out["longest_gap_m"] == 0.0


def test_failing_at_the_ends_counts_to_the_run_edges():
    assert longest_gap_m(np.array([0.0, 3.0, 10.0, 30.0]),
                         np.array([False, True, True, False])) == 20.0
    assert longest_gap_m(np.array([5.0, 9.0]), np.array([False, False])) == 4.0


@given(st.lists(st.floats(0, 100), min_size=2, max_size=30).map(sorted),
       st.lists(st.booleans(), min_size=30, max_size=30))
def test_gap_is_at_least_every_distance_between_successes(s, flags):
    s = np.array(s)
    ok = np.array(flags[:len(s)])
    gap = longest_gap_m(s, ok)
    assert 0.0 <= gap <= s[-1] - s[0] + 1e-12
    if ok.all():
        assert gap == 0.0
    else:
        good = s[ok]
        if good.size >= 2:
            assert gap >= np.max(np.diff(good)) - 1e-12


def test_turn_labels_take_the_last_turn_before_and_wrap():
    turns = {"T1": 300.0, "T2": 500.0, "T3": 900.0}
    labels = turn_labels(np.array([0.0, 299.0, 300.0, 650.0, 2000.0]), turns)
    assert list(labels) == ["T3", "T3", "T1", "T2", "T3"]
