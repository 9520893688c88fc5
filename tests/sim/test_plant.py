"""The plant against closed forms: lateral split, coasting on a grade, pitch time constant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lapkit.model import brakes
from lapkit.sim.plant import PX, CompiledStep, Plant, PlantSettings


@pytest.fixture(scope="module")
def plant(lc500):
    return Plant(lc500)


def test_steady_cornering_load_split_matches_closed_form(plant, lc500):
    c, g = lc500.chassis, lc500.gravity_mps2
    x = plant.initial_state(25.0, curvature_1pm=1 / 80.0)  # left turn, a_y = 7.8 m/s²
    p = plant.parameters(mu_front=1.0, mu_rear=1.0)
    y = plant.output_dict(x, p)
    ay = x[PX["yaw_rate_radps"]] * x[PX["vx_mps"]]
    m, h, L = c.mass_kg, c.cg_height_m, c.wheelbase_m
    fzf, fzr = m * g * c.cg_to_rear_axle_m / L, m * g * c.cg_to_front_axle_m / L
    # ΔF_z,axle = (static axle share) m a_y h / t_axle, to the right (outside) wheels
    d_f = c.cg_to_rear_axle_m / L * m * ay * h / c.track_width_front_m
    d_r = c.cg_to_front_axle_m / L * m * ay * h / c.track_width_rear_m
    def smooth(z):  # the plant's smooth floor under each wheel load (+100²/(4 F_z) N)
        return 0.5 * (z + math.sqrt(z * z + 100.0**2))

    assert y["fz_fr_n"][0] == pytest.approx(smooth(fzf / 2 + d_f), rel=1e-9)
    assert y["fz_fl_n"][0] == pytest.approx(smooth(fzf / 2 - d_f), rel=1e-9)
    assert y["fz_rr_n"][0] == pytest.approx(smooth(fzr / 2 + d_r), rel=1e-9)
    assert y["fz_rl_n"][0] == pytest.approx(smooth(fzr / 2 - d_r), rel=1e-9)
    # the chassis layer's brake split is then exactly the wheel-load share on each axle
    share_f = float(brakes.lateral_split_fraction(ay, h, c.track_width_front_m, g))
    assert y["fz_fr_n"][0] / (y["fz_fl_n"][0] + y["fz_fr_n"][0]) == pytest.approx(share_f,
                                                                                   rel=1e-3)


def test_coasting_on_a_grade(lc500_no_resistance):
    """No tyre torque, no resistance: v̇ = g sin θ and no load transfer from gravity."""
    plant = Plant(lc500_no_resistance)
    step = CompiledStep(plant, compiled=False)
    theta = math.radians(3.0)  # descending
    x = plant.initial_state(20.0)
    p = plant.parameters(mu_front=1.0, mu_rear=1.0, grade_rad=theta)
    for _ in range(1000):  # 2 s
        x = step(x, p, 0.002)
    g = lc500_no_resistance.gravity_mps2
    # the wheels' spin-up takes a little of it: m_eff = m + Σ I_w / r²
    iw = 2 * 1.2 + lc500_no_resistance.tyres.rear_axle_inertia_kgm2
    m = lc500_no_resistance.chassis.mass_kg
    m_eff = m + iw / lc500_no_resistance.tyres.radius_m ** 2
    expected = 20.0 + 2.0 * g * math.sin(theta) * m / m_eff
    assert x[PX["vx_mps"]] == pytest.approx(expected, abs=2e-3)
    assert abs(x[PX["dfz_n"]]) < 15.0  # only the wheels' small spin-up force
    assert abs(x[PX["vy_mps"]]) < 1e-9 and abs(x[PX["yaw_rate_radps"]]) < 1e-9


def test_pitch_mode_first_order_equivalent_near_k(lc500):
    """A step of net tyre force: the second-order pitch mode's mean delay is 1/k, and the
    best first-order fit of its response recovers k ≈ 3.01 1/s within 10 %."""
    plant = Plant(lc500)
    assert 2 * plant.zeta / plant.wn == pytest.approx(1 / lc500.load_transfer.k_1ps)
    step = CompiledStep(plant, compiled=False)
    x = plant.initial_state(30.0)
    p = plant.parameters(mu_front=1.0, mu_rear=1.0, brake_torque_front_cmd_nm=-3000.0,
                         brake_torque_rear_cmd_nm=-2000.0)
    dt, n = 0.002, 1500
    dfz, target = np.empty(n), np.empty(n)
    for i in range(n):
        y = plant.output_dict(x, p)
        target[i] = lc500.chassis.cg_height_m / lc500.chassis.wheelbase_m * y["fx_net_n"][0]
        dfz[i] = x[PX["dfz_n"]]
        x = step(x, p, dt)
    # fit d' = -k (d - target) over k (the target includes the brakes' lag and rate limit)
    best = None
    for k in np.linspace(1.5, 6.0, 451):
        d = np.zeros(n)
        for i in range(1, n):
            d[i] = d[i - 1] + dt * (-k) * (d[i - 1] - target[i - 1])
        err = float(np.sum((d - dfz) ** 2))
        if best is None or err < best[1]:
            best = (k, err)
    assert best[0] == pytest.approx(3.01, rel=0.10)


def test_sdirk_step_converges(lc500):
    """2 ms steps against 0.25 ms steps over 1 s of hard braking in a corner (stiff wheels)."""
    plant = Plant(lc500, PlantSettings())
    step = CompiledStep(plant, compiled=False)
    x0 = plant.initial_state(30.0, curvature_1pm=1 / 120.0)
    p = plant.parameters(mu_front=1.0, mu_rear=1.0, steer_cmd_rad=0.03,
                         brake_torque_front_cmd_nm=-4000.0, brake_torque_rear_cmd_nm=-2500.0,
                         ay_ff_mps2=7.5)
    xa, xb = x0.copy(), x0.copy()
    for _ in range(500):
        xa = step(xa, p, 0.002)
    for _ in range(4000):
        xb = step(xb, p, 0.00025)
    assert abs(xa[PX["vx_mps"]] - xb[PX["vx_mps"]]) < 5e-3
    assert abs(xa[PX["yaw_rate_radps"]] - xb[PX["yaw_rate_radps"]]) < 2e-3
    assert abs(xa[PX["omega_fl_radps"]] - xb[PX["omega_fl_radps"]]) < 0.2
