"""Parallel replay against the serial run; untidy inputs; the command line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from lapkit.ingest.session import Session
from lapkit.replay import ReplaySettings, replay_session
from lapkit.replay.output import output_paths
from lapkit.replay.session_replay import split_segments
from tests._cli import run_main

#: T1's braking zone and entry on the sample log (its first lap starts at the line)
WINDOW = {"from_s_m": 250.0, "to_s_m": 400.0}


@pytest.fixture(scope="module")
def files(sample_session_path, thw_reference, tmp_path_factory):
    _, _, _, reference = thw_reference
    ref_path = tmp_path_factory.mktemp("ref") / "ref.parquet"
    reference.save(ref_path)
    return sample_session_path, ref_path


def test_segments_cover_every_instant_once_after_their_warm_up():
    t = np.arange(0, 10.0, 0.05)
    instants = np.arange(20, 180)
    segs = split_segments(instants, t, 3, warmup_s=1.0)
    kept = np.concatenate([seg[warm:] for seg, warm in segs])
    np.testing.assert_array_equal(kept, instants)
    assert segs[0][1] == 0
    for seg, warm in segs[1:]:
        assert warm == 20  # 1 s at 20 Hz
        assert t[seg[warm]] - t[seg[0]] == pytest.approx(1.0)


@pytest.mark.slow
def test_two_workers_give_the_serial_run(files, thw_reference):
    session_path, ref_path = files
    _, vehicle, _, reference = thw_reference
    session = Session.load(session_path)
    st = ReplaySettings(config="ipopt-warm", mu_init=0.85, warmup_s=1.5, **WINDOW)
    serial = replay_session(session, reference, vehicle, st)
    parallel = replay_session(session, reference, vehicle, st, session_path=session_path,
                              reference_path=ref_path, vehicle_spec="lc500", workers=2)
    a, b = serial.solves, parallel.solves
    assert len(a) == len(b) > 60
    np.testing.assert_array_equal(a["t_s"], b["t_s"])
    assert (a["status"] == b["status"]).all()
    # the UKF ran from the session's start in both: the same friction at every instant
    np.testing.assert_allclose(a["mu_front_used"], b["mu_front_used"], rtol=1e-12)
    # plans: equal within the solver's tolerance. IPOPT stops at tol 1e-6 on the scaled KKT
    # residual; from two warm starts its solutions differ most where the cost is flattest,
    # the horizon's end (measured: 2.9e-3 m/s, 1.6e-4 relative, at the last nodes)
    pa, pb = serial.plans, parallel.plans
    assert len(pa) == len(pb)
    np.testing.assert_allclose(pa["speed_mps"], pb["speed_mps"], rtol=5e-4)
    np.testing.assert_allclose(pa["e_m"], pb["e_m"], atol=1e-2)
    np.testing.assert_allclose(a["steer_cmd_rad_plan"], b["steer_cmd_rad_plan"], atol=2e-4)
    assert a["brake_torque_front_cmd_nm_plan"].min() < -1000.0  # T1's braking is in it


def test_a_session_without_can_replays_from_the_oxts_channels(files, thw_reference):
    session_path, _ = files
    _, vehicle, _, reference = thw_reference
    s = Session.load(session_path)
    nav_only = s.table.drop(columns=[c for c in s.table if c.startswith(
        ("roadwheel", "drive_torque", "engine_", "brake_torque", "wheel_speed", "gear"))])
    with pytest.warns(UserWarning, match="no CAN actuator channels") as caught:
        out = replay_session(Session(nav_only, s.laps, s.meta, s.track), reference, vehicle,
                             ReplaySettings(config="ipopt-warm", from_s_m=300.0,
                                            to_s_m=330.0))
    assert len(caught) == 1
    assert out.solves["success"].mean() > 0.9
    assert out.solves["steer_cmd_rad_log"].isna().all()
    assert (out.solves["mu_front_used"] == vehicle.tyres.mu_front).all()
    assert out.ukf.empty


def test_invalid_states_are_recorded_with_their_reason(files, thw_reference):
    session_path, _ = files
    _, vehicle, _, reference = thw_reference
    s = Session.load(session_path)
    tab = s.table.copy()
    gap = (tab["s_unwrapped_m"] > tab["s_unwrapped_m"].iat[0] + 310) & (
        tab["s_unwrapped_m"] < tab["s_unwrapped_m"].iat[0] + 325)
    tab.loc[gap, "gnss_gap"] = True
    out = replay_session(Session(tab, s.laps, s.meta, s.track), reference, vehicle,
                         ReplaySettings(config="ipopt-warm", from_s_m=300.0, to_s_m=340.0))
    skipped = out.solves[out.solves["skipped"]]
    assert len(skipped) >= 5 and (skipped["status"] == "skipped_gnss_gap").all()
    assert out.meta["overall"]["skipped"] == len(skipped)
    assert out.meta["overall"]["failures"] == 0  # skipped instants are not failures
    assert (~out.ukf["valid"]).sum() >= 5  # the UKF stopped across the gap
    assert out.solves["success"].sum() == len(out.solves) - len(skipped)


def _lapkit(*args):
    return subprocess.run([sys.executable, "-m", "lapkit", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def test_cli_writes_four_files_and_refuses_bad_input(files, tmp_path):
    session_path, ref_path = files
    out = tmp_path / "r.parquet"
    run = _lapkit("replay", session_path, "--reference", ref_path, "--config", "ipopt-warm",
                  "--from-s", 300, "--to-s", 320, "-o", out)
    assert run.returncode == 0, run.stderr
    for name in ("r.parquet", "r.plans.parquet", "r.ukf.parquet", "r.json"):
        assert (tmp_path / name).is_file(), name
    meta = json.loads((tmp_path / "r.json").read_text())
    solves = pd.read_parquet(out)
    assert meta["overall"]["solves"] == len(solves)
    assert meta["overall"]["iterations_mean"] == pytest.approx(solves["iterations"].mean())
    plans = pd.read_parquet(tmp_path / "r.plans.parquet")
    assert plans.groupby("solve").size().eq(21).all()  # 20 intervals, 21 nodes
    # again without --force: one line, exit 2, the files untouched
    before = out.stat().st_mtime_ns
    code, err = run_main("replay", session_path, "--reference", ref_path, "-o", out)
    assert code == 2 and err.count("\n") == 1
    assert "exists" in err and out.stat().st_mtime_ns == before
    code, err = run_main("replay", session_path, "--reference", ref_path, "-o", tmp_path / "r.json")
    assert code == 2 and "must end in .parquet" in err
    # a replay named after its session keeps the session's sidecar, and never overwrites it
    named = session_path.with_name(f"{session_path.stem}.replay.parquet")
    assert output_paths(named)["meta"].name == f"{session_path.stem}.replay.json"
    code, err = run_main("replay", session_path, "--reference", ref_path, "-o", session_path,
                         "--force")
    assert code == 2 and "would overwrite an input" in err
    code, err = run_main("replay", tmp_path / "nope.parquet", "--reference", ref_path, "-o",
                      tmp_path / "x.parquet")
    assert code == 2 and "no such session file" in err
    code, err = run_main("replay", session_path, "--reference", ref_path, "--lap", 7, "-o",
                      tmp_path / "x.parquet")
    assert code == 2 and "no lap 7" in err


def test_cli_refuses_a_reference_of_another_track(files, tmp_path):
    session_path, ref_path = files
    other = tmp_path / "other.parquet"
    ref = pd.read_parquet(ref_path)
    ref.to_parquet(other)
    meta = json.loads(ref_path.with_suffix(".json").read_text())
    meta["track"] = "monza"
    other.with_suffix(".json").write_text(json.dumps(meta))
    code, err = run_main("replay", session_path, "--reference", other, "-o",
                      tmp_path / "x.parquet")
    assert code == 2
    assert "the reference is of track 'monza', the session of 'thunderhill_west'" in err
