"""Calibration manoeuvres: what the logs contain."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from lapkit.sim.manoeuvre import ManoeuvreSettings, simulate_manoeuvre
from lapkit.sim.record import to_rundata
from lapkit.track import load_track


@pytest.fixture(scope="module")
def steps(lc500):
    return simulate_manoeuvre(lc500, ManoeuvreSettings(kind="steps"))


def test_steps_accelerate_brake_and_shift(steps, lc500):
    s = steps.samples
    g = lc500.gravity_mps2
    assert s["ax_mps2"].max() > 0.45 * g  # full throttle in low gears
    assert s["ax_mps2"].min() < -0.9 * g  # the largest brake step reaches the limit (ABS)
    assert np.max(np.abs(s["ay_mps2"])) < 1e-6 and np.max(np.abs(s["e_m"])) < 1e-6
    assert s["gear"].max() >= 4 and s["gear"].min() == 1
    # load transfer follows the net force with the pitch mode: rearward when driving
    drive = s["phase"] == "drive"
    assert np.median(s["dfz_n"][drive]) > 1000.0
    assert np.min(s["dfz_n"]) < -3000.0


def test_ramp_steer_reaches_the_limit_at_constant_speed(lc500):
    r = simulate_manoeuvre(lc500, ManoeuvreSettings(kind="ramp-steer", ramp_s=8.0))
    s = r.samples
    V = np.hypot(s["vx_mps"], s["vy_mps"])
    assert np.all(np.abs(V[100:] - 22.0) < 0.6)
    assert s["ay_mps2"].max() > 0.75 * lc500.gravity_mps2
    assert s["ay_mps2"].min() < -0.75 * lc500.gravity_mps2


def test_manoeuvre_log_has_pitch_and_truth(steps, lc500, tmp_path):
    from lapkit.logs import write_log

    track = load_track("thunderhill_west")
    run = to_rundata(steps, track, lc500, flat=True)
    assert np.all(run.brake_torque_nm <= 0)
    # pitch (nose down positive) follows the load transfer: nose up when driving
    drive = steps.samples["phase"] == "drive"
    assert np.median(run.pitch_rad[drive]) < -0.005
    path = write_log(tmp_path / "steps.mcap", run)
    truth = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])  # ROS 2 std_msgs/String
        for _, _ch, _msg, ros in reader.iter_decoded_messages(topics=["/lapkit/truth"]):
            truth += 1
            row = json.loads(ros.data)
    assert truth == pytest.approx(run.n / 5, abs=1)
    assert {"dfz_n", "fz_fl_n", "mu_front", "speed_mps"} <= set(row)


def test_default_plant_is_the_vehicle_numbers_unchanged(steps, lc500):
    """Without ``plant_vehicle`` the plant is the vehicle: the same car in the metadata and
    the numbers of the steps manoeuvre recorded before the plant could differ from the model
    (dF_z in the first brake step and in the largest, the speed and distance at the end)."""
    from lapkit.reference.build import vehicle_hash

    v = steps.meta["vehicles"]
    assert v["plant_is_model"] and v["plant_differs"] == {}
    assert v["plant"] == v["model"] == {"name": "lc500", "sha256": vehicle_hash(lc500)}
    assert steps.plant_vehicle is lc500
    s = steps.samples
    i, j = np.searchsorted(s["t_s"], 10.0), np.searchsorted(s["t_s"], 30.0)
    assert (s["t_s"][i], s["t_s"][j]) == (10.0, 30.0)
    assert s["dfz_n"][i] == pytest.approx(-1147.6736938179997, rel=1e-9)
    assert s["dfz_n"][j] == pytest.approx(-3149.0222231739235, rel=1e-9)
    assert s["vx_mps"][-1] == pytest.approx(17.68653423886164, rel=1e-9)
    assert s["s_m"][-1] == pytest.approx(1206.0152378396363, rel=1e-9)
