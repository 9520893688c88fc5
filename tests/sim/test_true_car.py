"""The simulator lies about the car: ``plant_vehicle`` / ``lapkit simulate --plant``.

The plant (the true car) gets its load-transfer rate k, cornering stiffness and friction from
its own vehicle while the controller's model keeps the LC 500's; each test measures the
difference in what the run logged with hand-written code."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from lapkit.reference.build import vehicle_hash
from lapkit.sim.friction import load_profile
from lapkit.sim.manoeuvre import ManoeuvreSettings, simulate_manoeuvre
from lapkit.sim.record import to_rundata
from lapkit.track import load_track
from lapkit.vehicle import load_vehicle
from tests._cli import run_main

BRAKE_ON_S, BRAKE_OFF_S = 9.0, 11.0  # the first brake step of the steps manoeuvre


def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time ``y`` reaches ``level`` (linear between samples)."""
    i = int(np.flatnonzero(y >= level)[0])
    return float(np.interp(level, y[i - 1:i + 1], t[i - 1:i + 1]))


@pytest.fixture(scope="module")
def k_runs(lc500):
    """The steps manoeuvre up to the end of its first brake step on plants with k = 2.2 and
    4.5 1/s (the model: the LC 500, k = 3.01)."""
    settings = ManoeuvreSettings(kind="steps", duration_s=BRAKE_OFF_S + 0.05, compiled=False)
    return {k: simulate_manoeuvre(lc500, settings,
                                  plant_vehicle=lc500.replace(load_transfer__k_1ps=k))
            for k in (2.2, 4.5)}


@pytest.mark.slow  # moved from the default run (its 5-minute budget)
def test_load_transfer_rate_reaches_the_plant(k_runs, lc500):
    """A brake step (1500 / 1000 N m) on each plant. From the truth topic (20 Hz): the mean
    delay ∫(h/L F_x − dF_z) dt / ΔdF_z of the load transfer behind its target is 1/k (any
    linear lag with unit gain; the plant's second-order mode has mean delay 1/k). From the
    100 Hz plant outputs: the time to 63 % of the step's load transfer is that of the first-
    order lag d' = k (h/L F_x − d) run by hand on the same F_x, and k does not change the
    steady transfer."""
    c = lc500.chassis
    track = load_track("thunderhill_west")
    h_over_l = c.cg_height_m / c.wheelbase_m
    steady, t63 = {}, {}
    for k, result in k_runs.items():
        assert result.plant_vehicle.load_transfer.k_1ps == k
        truth = to_rundata(result, track, lc500, flat=True).truth
        t = truth["t_s"]
        on, off = np.searchsorted(t, BRAKE_ON_S), np.searchsorted(t, BRAKE_OFF_S)
        assert t[on] == pytest.approx(BRAKE_ON_S) and t[off] == pytest.approx(BRAKE_OFF_S)
        sl = slice(on, off + 1)
        d = truth["dfz_n"][sl]
        target = h_over_l * c.mass_kg * truth["ax_tyre_mps2"][sl]  # h/L F_x,tyres
        step = d[-1] - d[0]
        assert step < -1000.0  # load to the front
        mean_delay = np.trapezoid(target - d, t[sl]) / step
        assert mean_delay == pytest.approx(1.0 / k, rel=0.05)
        # 100 Hz: measured 63 % time against the hand-rolled first-order lag
        smp = result.samples
        ts = smp["t_s"]
        i0, i1 = np.searchsorted(ts, BRAKE_ON_S), np.searchsorted(ts, BRAKE_OFF_S)
        f = h_over_l * smp["fx_net_n"][i0:i1 + 1]
        dfz = smp["dfz_n"][i0:i1 + 1]
        lag = np.empty_like(dfz)
        lag[0] = dfz[0]
        a = math.exp(-k * 0.01)
        for i in range(1, lag.size):  # exact discretisation, input held over each 10 ms
            lag[i] = a * lag[i - 1] + (1.0 - a) * f[i - 1]
        level = 1.0 - math.exp(-1.0)
        t63[k] = _crossing(ts[i0:i1 + 1], (dfz - dfz[0]) / (dfz[-1] - dfz[0]), level) \
            - BRAKE_ON_S
        t63_first_order = _crossing(ts[i0:i1 + 1], (lag - lag[0]) / (lag[-1] - lag[0]),
                                    level) - BRAKE_ON_S
        assert t63[k] == pytest.approx(t63_first_order, rel=0.06)
        steady[k] = dfz[-1]
    assert t63[2.2] / t63[4.5] > 1.6  # 0.48 s against 0.27 s
    assert steady[2.2] == pytest.approx(steady[4.5], rel=0.02)


@pytest.mark.slow  # moved from the default run (its 5-minute budget)
def test_cornering_stiffness_reaches_the_plant(lc500):
    """A slow steer ramp at 22 m/s on plants with the front axle's cornering stiffness ×1.2
    and the rear's ×0.8 and the other way round. The Fiala tyre's utilisation fixes
    C tan α / (μ F_z), so at the same axle lateral force (and load) the axle's slip angle
    scales with 1/C: tan α ratios 1/1.2 and 1/0.8 against the nominal plant."""
    t = lc500.tyres
    settings = ManoeuvreSettings(kind="ramp-steer", ramp_s=3.0, duration_s=6.0)
    nominal = simulate_manoeuvre(lc500, settings)
    factors = {"stiff front": (1.2, 0.8), "stiff rear": (0.8, 1.2)}
    runs = {name: simulate_manoeuvre(
        lc500, ManoeuvreSettings(kind="ramp-steer", ramp_s=3.0, duration_s=6.0,
                                 compiled=False),
        plant_vehicle=lc500.replace(
            tyres__cornering_stiffness_front_npr=t.cornering_stiffness_front_npr * ff,
            tyres__cornering_stiffness_rear_npr=t.cornering_stiffness_rear_npr * fr))
        for name, (ff, fr) in factors.items()}

    def tan_alpha_at(result, axle: str, force_n: float) -> float:
        s = result.samples
        left, right = ("fl", "fr") if axle == "front" else ("rl", "rr")
        ramp = s["t_s"] > 3.0  # the ramp to the left: force and slip grow together
        fy = (s[f"fy_{left}_n"] + s[f"fy_{right}_n"])[ramp]
        tan_a = -0.5 * (np.tan(s[f"slip_angle_{left}_rad"])
                        + np.tan(s[f"slip_angle_{right}_rad"]))[ramp]
        assert fy.max() > force_n and np.all(np.diff(fy) > -50.0)
        return float(np.interp(force_n, fy, tan_a))

    for force in (2000.0, 5000.0):  # utilisation ≈ 0.2 and 0.5
        for name, (ff, fr) in factors.items():
            for axle, factor in (("front", ff), ("rear", fr)):
                ratio = tan_alpha_at(runs[name], axle, force) / tan_alpha_at(nominal, axle,
                                                                            force)
                assert ratio == pytest.approx(1.0 / factor, rel=0.01), (name, axle, force)


@pytest.fixture(scope="module")
def wet(lc500):
    return lc500.replace(tyres__mu_front=0.9, tyres__mu_rear=0.9, name="lc500-wet")


@pytest.mark.slow  # moved from the default run (its 5-minute budget)
def test_plant_friction_is_the_truth_the_model_keeps_its_own(thw_reference, wet):
    """12 m closed loop on a plant with friction 0.9: the plant drives on 0.9 (samples, the
    truth topic, the UKF's truth column) while the NMPC and the UKF start from the model's
    1.004 / 1.03; the run's metadata names both cars."""
    from lapkit.sim.loop import SimSettings, simulate_closed_loop
    from lapkit.sim.record import summarise

    track, vehicle, _, reference = thw_reference
    result = simulate_closed_loop(vehicle, track, reference,
                                  SimSettings(distance_m=12.0, seed=3, solver="ipopt-warm"),
                                  plant_vehicle=wet)
    s = result.samples
    assert np.all(s["mu_front"] == 0.9) and np.all(s["mu_rear"] == 0.9)
    assert np.all(result.ukf["mu_front_true"] == 0.9)
    truth = to_rundata(result, track, vehicle, seed=3).truth
    assert np.all(truth["mu_front"] == 0.9) and np.all(truth["mu_rear"] == 0.9)
    assert summarise(result, track, vehicle)["mu_true_mean"] == 0.9
    # the controller's belief: the LC 500's nominal friction at the start
    assert (s["mu_front_ctl"][0], s["mu_rear_ctl"][0]) == (1.004, 1.03)
    assert (result.solves["mu_front_used"][0], result.solves["mu_rear_used"][0]) == (1.004, 1.03)
    assert (result.ukf["mu_front_est"][0], result.ukf["mu_rear_est"][0]) == (1.004, 1.03)
    v = result.meta["vehicles"]
    assert v["model"] == {"name": "lc500", "sha256": vehicle_hash(vehicle)}
    assert v["plant"] == {"name": "lc500-wet", "sha256": vehicle_hash(wet)}
    assert not v["plant_is_model"]
    assert v["plant_differs"] == {"tyres.mu_front": {"model": 1.004, "plant": 0.9},
                                  "tyres.mu_rear": {"model": 1.03, "plant": 0.9}}


def test_friction_profiles_scale_the_plant_friction(wet, tmp_path):
    """nominal = the plant's μ; drop = it × 0.93 on 900–1700 m; a scale table multiplies it;
    a mu table is absolute."""
    nominal = load_profile("nominal", wet, 4800.0)
    assert nominal.at(100.0) == (0.9, 0.9)
    drop = load_profile("drop", wet, 4800.0)
    assert drop.at(100.0) == (0.9, 0.9)
    assert drop.at(1300.0) == pytest.approx((0.9 * 0.93, 0.9 * 0.93), abs=1e-15)
    table = tmp_path / "wet_patch.toml"
    table.write_text("s_m = [0, 100, 200]\nscale_front = [1.0, 0.5, 1.0]\n"
                     "scale_rear = [1.0, 1.0, 1.0]\n")
    assert load_profile(str(table), wet, 300.0).at(100.0) == pytest.approx((0.45, 0.9))
    table.write_text("s_m = [0, 100]\nmu = [0.8, 0.7]\n")
    assert load_profile(str(table), wet, 300.0).at(50.0) == pytest.approx((0.75, 0.75))


@pytest.mark.parametrize("content, expected", [
    ("s_m = [0, 100]\nmu = [1.0, 0.9]\nscale = [1.0, 0.9]\n", "not both"),
    ("s_m = [0, 100]\nmu_frnt = [1.0, 0.9]\nmu = [1.0, 0.9]\n", "unknown key(s) mu_frnt"),
    ("s_m = [0, 100]\nscale = [1.0, 0.0]\n", "scale factors must be > 0"),
    ("s_m = [0, 100]\nscale = [1.0, 4.0]\n", "(0.05, 3]"),
    ("s_m = [0, 100]\n", "needs s_m and mu or scale"),
])
def test_bad_friction_table_is_one_line(tmp_path, wet, content, expected):
    from lapkit.errors import InputError

    table = tmp_path / "bad_profile.toml"
    table.write_text(content)
    with pytest.raises(InputError) as err:
        load_profile(str(table), wet, 300.0)
    assert expected in str(err.value) and "\n" not in str(err.value)


PLANT_TOML = """base = "lc500"
name = "lc500-wet"

[tyres]
mu_front = 0.9
mu_rear = 0.9
"""


def test_cli_plant_end_to_end(tmp_path, lc500):
    """``lapkit simulate --manoeuvre steps --duration 2 --plant wet.toml``: the log's truth
    topic drives on 0.9, the summary JSON names both cars with their sha256."""
    plant_file = tmp_path / "wet.toml"
    plant_file.write_text(PLANT_TOML)
    out = tmp_path / "cal.mcap"
    code, err = run_main("simulate", "--manoeuvre", "steps", "--duration", "2",
                         "--plant", plant_file, "-o", out)
    assert code == 0, err
    summary = json.loads(out.with_name("cal.mcap.summary.json").read_text())
    assert summary["vehicle"] == {"name": "lc500", "sha256": vehicle_hash(lc500),
                                  "source": "lc500"}
    plant = summary["plant"]
    assert plant["name"] == "lc500-wet" and plant["source"] == str(plant_file)
    assert plant["sha256"] == vehicle_hash(load_vehicle(plant_file))
    assert plant["sha256"] != vehicle_hash(lc500) and not plant["is_model"]
    assert set(plant["differs"]) == {"tyres.mu_front", "tyres.mu_rear"}
    assert summary["friction_profile"] == "nominal (μ 0.900)"
    rows = []
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])  # ROS 2 std_msgs/String
        for _, _ch, _msg, ros in reader.iter_decoded_messages(topics=["/lapkit/truth"]):
            rows.append(json.loads(ros.data))
    assert len(rows) == 41  # 2 s at 20 Hz, both ends
    assert {r["mu_front"] for r in rows} == {0.9} and {r["mu_rear"] for r in rows} == {0.9}
    assert rows[-1]["t_s"] == pytest.approx(2.0)


@pytest.mark.parametrize("content, expected", [
    ('base = "lc500"\n[tyres]\nmu_frnt = 0.9\n', "unknown key 'tyres.mu_frnt'"),
    ('base = "lc500"\n[load_transfer]\nk_1ps = -1.0\n', "'load_transfer.k_1ps' = -1.0"),
    (None, "unknown vehicle preset 'no_such_car'"),
])
def test_cli_bad_plant_is_one_line_exit_2(tmp_path, content, expected):
    if content is None:
        spec = "no_such_car"
    else:
        spec = tmp_path / "bad.toml"
        spec.write_text(content)
    out = tmp_path / "x.mcap"
    code, err = run_main("simulate", "--manoeuvre", "steps", "--duration", "1",
                         "--plant", spec, "-o", out)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --plant: ") and expected in lines[0]
    assert not out.exists()
