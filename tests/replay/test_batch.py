"""``lapkit replay A B … -o FOLDER``: several sessions at once, one task each, against the
serial replay of each; the refusals before any work."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest

from lapkit.ingest.session import Session
from lapkit.replay import ReplaySettings, replay_session
from tests._cli import run_main

WINDOW = ("--from-s", "250", "--to-s", "330")


def test_several_sessions_need_a_folder_and_distinct_names(tmp_path):
    a = tmp_path / "a" / "lap.parquet"
    b = tmp_path / "b" / "lap.parquet"
    code, err = run_main("replay", a, tmp_path / "c.parquet", "--reference",
                         tmp_path / "ref.parquet", "-o", tmp_path / "out.parquet")
    assert code == 2 and err.count("\n") == 1 and "the output is a folder" in err
    code, err = run_main("replay", a, b, "--reference", tmp_path / "ref.parquet", "-o",
                         tmp_path / "out")
    assert code == 2 and err.count("\n") == 1 and "two sessions named 'lap'" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_two_sessions_on_two_workers_give_each_serial_replay(sample_session_path,
                                                              thw_reference, tmp_path):
    _, vehicle, _, reference = thw_reference
    ref_path = tmp_path / "ref.parquet"
    reference.save(ref_path)
    first = tmp_path / "first.parquet"
    second = tmp_path / "second.parquet"
    for copy in (first, second):
        shutil.copy(sample_session_path, copy)
        shutil.copy(sample_session_path.with_suffix(".json"), copy.with_suffix(".json"))
    out = tmp_path / "replays"
    code, err = run_main("replay", first, second, "--reference", ref_path, *WINDOW,
                         "--workers", "2", "-o", out)
    assert code == 0, err
    serial = replay_session(Session.load(first), reference, vehicle,
                            ReplaySettings(from_s_m=250.0, to_s_m=330.0))
    for name in ("first", "second"):
        got = pd.read_parquet(out / f"{name}.replay.parquet")
        assert len(got) == len(serial.solves) > 30
        np.testing.assert_array_equal(got["t_s"], serial.solves["t_s"])
        assert (got["status"] == serial.solves["status"]).all()
        np.testing.assert_allclose(got["mu_front_used"], serial.solves["mu_front_used"],
                                   rtol=1e-12)
        for part in ("plans.parquet", "ukf.parquet", "json"):
            assert (out / f"{name}.replay.{part}").is_file()
    # a rerun skips what is written; --force redoes it
    stamp = (out / "first.replay.parquet").stat().st_mtime_ns
    code, err = run_main("replay", first, second, "--reference", ref_path, *WINDOW,
                         "--workers", "2", "-o", out)
    assert code == 0, err
    assert (out / "first.replay.parquet").stat().st_mtime_ns == stamp
