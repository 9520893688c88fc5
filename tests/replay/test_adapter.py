"""Session.load and the adapter from session columns to the UKF's and NMPC's inputs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from lapkit.errors import InputError
from lapkit.ingest.session import Session
from lapkit.model import IX
from lapkit.model.wheel_speed import rear_wheel_speed
from lapkit.replay.adapter import signals_from_session


def test_load_reads_what_pyarrow_reads(sample_session_path):
    session = Session.load(sample_session_path)
    peer = pq.read_table(sample_session_path).to_pandas()
    assert list(session.table.columns) == list(peer.columns)
    np.testing.assert_array_equal(session.table["s_m"].to_numpy(), peer["s_m"].to_numpy())
    assert session.track.name == "thunderhill_west"
    assert session.meta["rows"] == len(peer)


def test_load_errors_name_the_file(tmp_path, sample_session_path):
    with pytest.raises(InputError, match="no such session file"):
        Session.load(tmp_path / "missing.parquet")
    lone = tmp_path / "lone.parquet"
    lone.write_bytes(sample_session_path.read_bytes())
    with pytest.raises(InputError, match=r"lone\.parquet: no sidecar lone\.json"):
        Session.load(lone)
    other = tmp_path / "other.parquet"
    pd.DataFrame({"a": [1.0]}).to_parquet(other)
    other.with_suffix(".json").write_text('{"track": "thunderhill_west"}')
    with pytest.raises(InputError, match="not a lapkit session table"):
        Session.load(other)
    junk = tmp_path / "junk.parquet"
    junk.write_text("not parquet")
    junk.with_suffix(".json").write_text("{}")
    with pytest.raises(InputError, match="not a Parquet table"):
        Session.load(junk)


def test_signals_are_the_models_quantities(sample_session_path):
    session = Session.load(sample_session_path)
    sig = signals_from_session(session)
    tab = pq.read_table(sample_session_path).to_pandas()
    # planar speed: |v|² − v_z² (the table's speed is three-dimensional)
    planar = np.sqrt(tab["speed_mps"] ** 2 - tab["vz_mps"] ** 2).to_numpy()
    np.testing.assert_allclose(sig.speed_mps, planar, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(sig.feedback["brake_torque_front_nm"],
                               tab["brake_torque_fl_nm"] + tab["brake_torque_fr_nm"])
    np.testing.assert_allclose(sig.commands["brake_torque_rear_cmd_nm"],
                               tab["brake_torque_rl_cmd_nm"] + tab["brake_torque_rr_cmd_nm"])
    assert sig.has_can
    x = sig.measured_state(500)
    assert x[IX["speed_mps"]] == pytest.approx(planar[500], rel=1e-12)
    assert x[IX["e_m"]] == tab["e_m"].iat[500]
    assert x[IX["drive_torque_nm"]] == 0.0  # the lookahead takes it from the plan
    assert sig.valid.mean() > 0.95  # a simulator log on the track


def test_invalid_rows_carry_their_reason(sample_session_path):
    session = Session.load(sample_session_path)
    tab = session.table.copy()
    tab.loc[100, "yaw_rate_radps"] = np.nan
    tab.loc[200, "gnss_gap"] = True
    tab.loc[300, "e_m"] = 40.0
    tab.loc[400, ["vx_mps", "vy_mps"]] = [2.0, 0.0]
    tab.loc[500, "nav_valid"] = False
    sig = signals_from_session(Session(tab, session.laps, session.meta, session.track))
    assert [sig.reason[i] for i in (100, 200, 300, 400, 500, 600)] == [
        "non_finite", "gnss_gap", "off_track", "too_slow", "nav_invalid", ""]


def test_ukf_inputs_weight_the_rear_wheels_by_load(sample_session_path, lc500):
    from lapkit.road import RoadSampler
    from lapkit.track import load_track

    session = Session.load(sample_session_path)
    sig = signals_from_session(session)
    i = int(np.argmax(np.abs(sig.yaw_rate_radps * sig.speed_mps)))  # hardest cornering
    feed = sig.ukf_feed(sig.t_s[[i]], RoadSampler(load_track("thunderhill_west")))
    w = feed.inputs(0, lc500, dfz_n=0.0)
    rl, rr = sig.omega_rl_radps[i], sig.omega_rr_radps[i]
    assert min(rl, rr) - 1e-9 <= w[0] <= max(rl, rr) + 1e-9
    # the outer wheel carries more load: the weight leans to it (left turn → right wheel)
    outer = rr if sig.yaw_rate_radps[i] > 0 else rl
    assert abs(w[0] - outer) < abs(w[0] - 0.5 * (rl + rr))
    assert w[4] == sig.feedback["drive_torque_nm"][i]
    np.testing.assert_allclose(feed.measurement(0), [sig.yaw_rate_radps[i], sig.speed_mps[i],
                                                     sig.sideslip_rad[i]])


def test_rear_wheel_speed_is_elementwise(lc500):
    rng = np.random.default_rng(4)
    rl, rr = 80 + rng.random(20), 80 + rng.random(20)
    r, v = rng.normal(0, 0.5, 20), 20 + 10 * rng.random(20)
    arr = rear_wheel_speed(rl, rr, lc500, yaw_rate_radps=r, speed_mps=v, dfz_n=500.0,
                           bank_rad=0.05)
    one = [rear_wheel_speed(rl[k], rr[k], lc500, yaw_rate_radps=r[k], speed_mps=v[k],
                            dfz_n=500.0, bank_rad=0.05) for k in range(20)]
    np.testing.assert_allclose(arr, one, rtol=1e-14)
