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
    """A step of net tyre force: the pitch mode's mean delay, measured on the response, is
    1/k (k = 3.01 1/s in the LC 500's file: 0.3322 s), and the best first-order fit of its
    response recovers k within 10 %."""
    plant = Plant(lc500)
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
    # any unit-gain linear lag delays its input by its mean delay ∫(u − y) dt / Δy (the first
    # moment of its impulse response; 1/k for d' = −k (d − u)): measured over the 3 s, once
    # the load transfer has settled
    assert dfz[-1] == pytest.approx(target[-1], rel=1e-3) and dfz[-1] < -2000.0
    mean_delay = np.trapezoid(target - dfz, dx=dt) / (dfz[-1] - dfz[0])
    assert mean_delay == pytest.approx(1 / 3.01, rel=1e-3)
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


def _smooth_floor(z):  # the plant's smooth max(z, 0) under each wheel load
    return 0.5 * (z + math.sqrt(z * z + 100.0**2))


def _fiala_closed_form(tan_a, kappa, c, mu_fz):
    """Hand-written coupled Fiala (docs/model.md §3): ``(F_y, F_x)`` of one tyre or axle."""
    sigma = math.hypot(tan_a, kappa)
    x = c * sigma / (3.0 * mu_fz)
    f = mu_fz * (3 * x - 3 * x * x + x**3) if x < 1 else mu_fz
    return -f * tan_a / sigma, f * kappa / sigma


@pytest.mark.parametrize("proportional", [True, False])
def test_axle_pair_equals_single_track_fiala(lc500, proportional):
    """Pure sideslip on a banked road (no yaw rate: all four wheels see the same slip angle,
    the bank moves load across each axle). With ``C_i = C_axle F_z,i / F_z,axle`` the two
    wheels of an axle sum exactly to the single-track Fiala of the axle load — at the
    closed-form point x = 1/2 (|F| = 7/8 μF_z) in pure slip at the front, and in combined
    slip (κ = 0.05) at the rear. With C_axle/2 per wheel the lightly loaded wheel saturates
    first and the axle falls short of the single-track force."""
    plant = Plant(lc500, PlantSettings(load_proportional_stiffness=proportional))
    c, t, g = lc500.chassis, lc500.tyres, lc500.gravity_mps2
    m, h, L = c.mass_kg, c.cg_height_m, c.wheelbase_m
    a, b = c.cg_to_front_axle_m, c.cg_to_rear_axle_m
    bank, mu_f, mu_r, vx, kappa_r = -0.35, 1.0, 1.05, 25.0, 0.05
    # wheel loads by hand: static split of m g cos ψ, lateral transfer of ΣF_y = −F_gy
    fy_sum = -(-m * g * math.sin(bank))
    d_f = b / L * h * fy_sum / c.track_width_front_m
    d_r = a / L * h * fy_sum / c.track_width_rear_m
    fzf, fzr = m * g * math.cos(bank) * b / L, m * g * math.cos(bank) * a / L
    fz = (_smooth_floor(fzf / 2 - d_f), _smooth_floor(fzf / 2 + d_f),
          _smooth_floor(fzr / 2 - d_r), _smooth_floor(fzr / 2 + d_r))
    assert max(fz[0], fz[1]) / min(fz[0], fz[1]) > 1.4  # a real transfer (20° bank)
    fz_front, fz_rear = fz[0] + fz[1], fz[2] + fz[3]
    tan_a = 1.5 * mu_f * fz_front / t.cornering_stiffness_front_npr  # x = 1/2 at the front
    x = plant.initial_state(vx)
    x[PX["vy_mps"]] = vx * tan_a
    for w in ("rl", "rr"):
        x[PX[f"omega_{w}_radps"]] = vx * (1 + kappa_r) / t.radius_m
    y = plant.output_dict(x, plant.parameters(mu_front=mu_f, mu_rear=mu_r, bank_rad=bank))
    assert [y[f"fz_{w}_n"][0] for w in ("fl", "fr", "rl", "rr")] == pytest.approx(fz, rel=1e-9)
    fy_front = y["fy_fl_n"][0] + y["fy_fr_n"][0]
    fy_rear, fx_rear = y["fy_rl_n"][0] + y["fy_rr_n"][0], y["fx_rl_n"][0] + y["fx_rr_n"][0]
    fy_r_st, fx_r_st = _fiala_closed_form(tan_a, kappa_r, t.cornering_stiffness_rear_npr,
                                          mu_r * fz_rear)
    if proportional:
        assert fy_front == pytest.approx(-7 / 8 * mu_f * fz_front, rel=1e-6)
        assert fy_rear == pytest.approx(fy_r_st, rel=1e-6)
        assert fx_rear == pytest.approx(fx_r_st, rel=1e-6)
    else:
        assert abs(fy_front) < 0.99 * 7 / 8 * mu_f * fz_front
        assert math.hypot(fy_rear, fx_rear) < 0.99 * math.hypot(fy_r_st, fx_r_st)


def test_load_weighted_rear_wheel_speed_gives_the_axle_force(lc500):
    """Linear range on a 20° bank (no yaw, no sideslip): the plant's rear axle force is
    ``C_r κ_w`` with κ_w from the load-weighted rear wheel speed, not from the plain mean."""
    from lapkit.model.wheel_speed import rear_wheel_speed

    plant = Plant(lc500)
    t = lc500.tyres
    bank, vx = -0.35, 25.0
    kappa_rl, kappa_rr = 0.0, 2e-4  # x = Cσ/(3μF_z) < 0.003: linear to 0.3 %
    x = plant.initial_state(vx)
    x[PX["omega_rl_radps"]] = vx * (1 + kappa_rl) / t.radius_m
    x[PX["omega_rr_radps"]] = vx * (1 + kappa_rr) / t.radius_m
    y = plant.output_dict(x, plant.parameters(mu_front=1.0, mu_rear=1.0, bank_rad=bank))
    fx_rear = y["fx_rl_n"][0] + y["fx_rr_n"][0]
    omega = rear_wheel_speed(x[PX["omega_rl_radps"]], x[PX["omega_rr_radps"]], lc500,
                             yaw_rate_radps=0.0, speed_mps=vx, dfz_n=0.0, bank_rad=bank)
    kappa_w = (omega * t.radius_m - vx) / vx
    assert fx_rear == pytest.approx(t.cornering_stiffness_rear_npr * kappa_w, rel=5e-3)
    kappa_mean = 0.5 * (kappa_rl + kappa_rr)
    assert abs(t.cornering_stiffness_rear_npr * kappa_mean / fx_rear - 1) > 0.1
    # the weight is the plant's load share of the right rear wheel
    share = y["fz_rr_n"][0] / (y["fz_rl_n"][0] + y["fz_rr_n"][0])
    assert kappa_w / kappa_rr == pytest.approx(share, rel=1e-3)
