"""Vehicle parameter files: round trip, validation messages, preset consistency."""

from __future__ import annotations

import numpy as np
import pytest

from lapkit.errors import OutputExistsError, ParameterError
from lapkit.vehicle import PowertrainModel, load_preset, load_vehicle, save_vehicle


def test_round_trip_through_toml(tmp_path, lc500):
    path = tmp_path / "car.toml"
    save_vehicle(lc500, path)
    assert load_vehicle(path) == lc500
    with pytest.raises(OutputExistsError):
        save_vehicle(lc500, path)
    save_vehicle(lc500, path, force=True)


def test_base_preset_with_overrides(tmp_path, lc500):
    path = tmp_path / "wet.toml"
    path.write_text('base = "lc500"\nname = "lc500_wet"\n[tyres]\nmu_front = 0.7\n')
    wet = load_vehicle(path)
    assert wet.tyres.mu_front == 0.7
    assert wet.tyres.mu_rear == lc500.tyres.mu_rear
    assert wet.chassis == lc500.chassis


def test_base_may_be_another_vehicle_file(tmp_path, lc500, monkeypatch):
    """A chain file → file → preset: each level's value wins over its base's; the base path
    is relative to the file that names it, not to the working directory."""
    (tmp_path / "cars").mkdir()
    (tmp_path / "cars" / "wet.toml").write_text(
        'base = "lc500"\nname = "wet"\n[tyres]\nmu_front = 0.7\nmu_rear = 0.75\n')
    (tmp_path / "cars" / "wet_soft.toml").write_text(
        'base = "wet.toml"\nname = "wet_soft"\n[tyres]\nmu_rear = 0.72\n')
    monkeypatch.chdir(tmp_path)
    car = load_vehicle(tmp_path / "cars" / "wet_soft.toml")
    assert (car.name, car.tyres.mu_front, car.tyres.mu_rear) == ("wet_soft", 0.7, 0.72)
    assert car.tyres.radius_m == lc500.tyres.radius_m and car.chassis == lc500.chassis
    loop = tmp_path / "cars" / "loop.toml"
    loop.write_text('base = "loop.toml"\n')
    with pytest.raises(ParameterError, match="refers back to itself"):
        load_vehicle(loop)
    (tmp_path / "cars" / "dangling.toml").write_text('base = "absent.toml"\n')
    with pytest.raises(ParameterError, match=r"base 'absent\.toml': .*no such file"):
        load_vehicle(tmp_path / "cars" / "dangling.toml")


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('base = "lc500"\n[tyres]\nmu_frnt = 1.0\n', "unknown key 'tyres.mu_frnt'"),
        ('base = "lc500"\n[chassis]\nmass_kg = -5\n', "'chassis.mass_kg' = -5.0 is out of range"),
        ('base = "lc500"\n[chassis]\nmass_kg = "heavy"\n', "'chassis.mass_kg' must be a number"),
        ('name = "x"\n[chassis]\nmass_kg = 1000\n', "missing key 'chassis.cg_to_front_axle_m'"),
        ('base = "lc500"\n[powertrain]\ngear_ratios = [1.0, 2.0]\n', "must decrease"),
        ('base = "nope"\n', "unknown vehicle preset 'nope'"),
        ("mass = [\n", "not valid TOML"),
    ],
)
def test_bad_files_name_the_file_and_key(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ParameterError) as info:
        load_vehicle(path)
    message = str(info.value)
    assert needle in message
    assert "\n" not in message


def test_missing_file(tmp_path):
    with pytest.raises(ParameterError, match="no such file"):
        load_vehicle(tmp_path / "absent.toml")


def test_lc500_static_brake_ratio_matches_paper(lc500):
    """Static optimal brake ratio = (F_zf mu_f) / (F_zr mu_r) = 1.13 (paper section VI-B)."""
    c, t = lc500.chassis, lc500.tyres
    ratio = (c.cg_to_rear_axle_m * t.mu_front) / (c.cg_to_front_axle_m * t.mu_rear)
    assert ratio == pytest.approx(1.13, abs=0.005)
    assert c.wheelbase_m == pytest.approx(2.870)
    assert lc500.load_transfer.k_1ps == 3.01
    assert (t.mu_front, t.mu_rear) == (1.004, 1.03)


def test_powertrain_envelope_against_hand_calculation(lc500):
    pt = PowertrainModel(lc500.powertrain)
    p = lc500.powertrain
    # 3rd gear at 4,800 rpm (peak torque 540 N m): wheel speed and drive torque by hand
    overall = 2.349 * 2.937
    omega = 4800.0 / overall * 2 * np.pi / 60
    by_gear = pt.drive_torque_by_gear_nm(np.array([omega]))[0]
    assert by_gear[2] == pytest.approx(540.0 * overall * 0.90, rel=1e-9)
    # at high speed the power cap rules: tau * omega <= eta * P
    fast = np.array([60.0 / lc500.tyres.radius_m])
    assert pt.max_drive_torque_nm(fast)[0] * fast[0] <= p.max_power_w * 0.90 * (1 + 1e-9)
    # gear rises with speed, never skips downwards
    gears = pt.select_gear(np.linspace(1, 400, 500))
    assert gears[0] == 1
    assert np.all(np.diff(gears) >= 0)
    # the smooth optimiser limit: never above the envelope, equal to it away from shifts
    smooth = pt.max_drive_torque_function
    speeds = np.linspace(5, 200, 400)  # up to 71 m/s, above the LC 500 top speed
    env = pt.max_drive_torque_nm(speeds)
    approx = np.array([float(smooth(w)) for w in speeds])
    shifts = speeds[1:][np.diff(pt.select_gear(speeds)) != 0]
    far = np.min(np.abs(speeds[:, None] - shifts[None, :]), axis=1) > 2.0
    assert np.all(approx[far] <= env[far] * 1.01)
    np.testing.assert_allclose(approx[far], env[far], rtol=0.01)


def test_preset_loads_by_name():
    assert load_preset("lc500").name == "lc500"
