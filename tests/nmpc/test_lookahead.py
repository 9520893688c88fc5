"""The lookahead as one CasADi function (lapkit.nmpc.lookahead) against Heun's method written
out here in numpy: the numeric model, the plans looked up by hand, the road sampled as the
controller samples it (the splines' values on the 0.25 m grid, linear in between)."""

from __future__ import annotations

import numpy as np
import pytest

from lapkit.model import IX, NU, NX, NumericModel, default_parameters
from lapkit.nmpc import Nmpc, SolverConfig
from lapkit.nmpc.lookahead import MEASURED

MU = (1.004, 1.03)
DT_S, SUBSTEPS = 0.05 / 5, 5


@pytest.fixture(scope="module")
def setup(thw_reference):
    track, vehicle, _, reference = thw_reference
    return track, vehicle, reference


def _plan(reference, s0, rng, steps=(3.0,) * 5 + (7.0,) * 15):
    """A plan (nodes, states, inputs) off the reference by a random, smooth amount."""
    s = s0 + np.concatenate([[0.0], np.cumsum(steps)])
    x = reference.states_at(s)
    x[:, IX["steer_rad"]] += 0.01 * rng.standard_normal()
    x[:, IX["drive_torque_nm"]] += 150.0 * rng.standard_normal(len(s))
    x[:, IX["rear_wheel_speed_radps"]] += 0.5 * rng.standard_normal(len(s))
    u = reference.inputs_at(s[:-1]) + rng.standard_normal((len(s) - 1, NU)) * [
        0.05, 2000.0, 1000.0, 1000.0]
    return s, x, u


def _heun(track, vehicle, reference, plans, x_measured, s_m):
    """Paper III-B-1: Heun on r, V, β, e, Δφ; the rest from the newest plan covering s (its
    states linear, its inputs piecewise constant), else the reference."""
    numeric = NumericModel(vehicle)
    step = track.length_m / np.ceil(track.length_m / 0.25)

    def road(s):
        lo = np.floor(s / step) * step
        f = (s - lo) / step
        k, g, b, d = ((1.0 - f) * v[0] + f * v[1] for v in track.at(
            [lo, lo + step], "curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm"))
        return default_parameters(vehicle, mu_front=MU[0], mu_rear=MU[1], curvature_1pm=k,
                                  grade_rad=g, bank_rad=b, dgrade_1pm=d,
                                  ay_ff_mps2=reference.at([s], "ay_mps2")[0, 0])

    def plan_at(s):
        for plan_s, plan_x, plan_u in plans:  # newest first
            if plan_s[0] <= s <= plan_s[-1]:
                x = np.array([np.interp(s, plan_s, plan_x[:, j]) for j in range(NX)])
                i = min(max(int(np.searchsorted(plan_s, s, side="right")) - 1, 0),
                        len(plan_u) - 1)
                return x, plan_u[i]
        return reference.states_at([s])[0], reference.inputs_at([s])[0]

    def sdot(x, p):
        return x[IX["speed_mps"]] * np.cos(x[IX["dphi_rad"]]) / (1.0 - p[2] * x[IX["e_m"]])

    meas = list(MEASURED)
    x = plan_at(s_m)[0]
    x[meas] = x_measured[meas]
    s = s_m
    for _ in range(SUBSTEPS):
        p1 = road(s)
        u = plan_at(s)[1]
        k1 = numeric.time_derivative(x, u, p1)[0]
        s1 = sdot(x, p1)
        s_pred = s + DT_S * s1
        x_pred = plan_at(s_pred)[0]
        x_pred[meas] = x[meas] + DT_S * k1[meas]
        p2 = road(s_pred)
        k2 = numeric.time_derivative(x_pred, u, p2)[0]
        x_new = plan_at(s_pred)[0]
        x_new[meas] = x[meas] + 0.5 * DT_S * (k1 + k2)[meas]
        s = s + 0.5 * DT_S * (s1 + sdot(x_pred, p2))
        x = x_new
    return x, s


@pytest.mark.parametrize("case", ["two plans", "reference only", "across the line"])
def test_lookahead_function_equals_numpy_heun(setup, case):
    track, vehicle, reference = setup
    ctl = Nmpc(vehicle, track, reference, config=SolverConfig(name="t"))
    rng = np.random.default_rng(11)
    L = track.length_m
    if case == "two plans":
        # the newest plan starts 1.5 m ahead: the window hands over from one to the other
        s_m = 880.0
        ctl._plans.appendleft(_plan(reference, s_m - 1.8, rng))
        ctl._plans.appendleft(_plan(reference, s_m + 1.5, rng))
    elif case == "across the line":
        s_m = L - 1.0
    else:
        s_m = 1500.0
    x = reference.states_at([s_m])[0]
    x[IX["e_m"]] += 0.6
    x[IX["yaw_rate_radps"]] += 0.03
    x[IX["sideslip_rad"]] -= 0.01
    x_la, s_la = ctl.lookahead(x, s_m, *MU)
    assert ctl.lookahead_fallbacks == 0  # the CasADi function, not the numpy fallback
    x_ref, s_ref = _heun(track, vehicle, reference, list(ctl._plans), x, s_m)
    scale = ctl.problem.scale[:NX]
    assert s_la == pytest.approx(s_ref, abs=1e-9)
    np.testing.assert_array_less(np.abs(x_la - x_ref) / scale, 1e-9)
    # the lookahead moved the measured states (the comparison is not of two copies of x)
    assert abs(s_la - s_m) > 1.0 and abs(x_la[IX["e_m"]] - x[IX["e_m"]]) > 1e-3


def test_a_window_the_function_cannot_take_is_integrated_in_numpy(setup):
    """At 170 m/s the 50 ms window (8.5 m) is longer than the 8 m of road rows the function
    takes (a car cannot be that fast; a corrupt measurement can)."""
    track, vehicle, reference = setup
    ctl = Nmpc(vehicle, track, reference, config=SolverConfig(name="t"))
    s_m = 1500.0
    x = reference.states_at([s_m])[0]
    x[IX["speed_mps"]] = 170.0
    x_la, s_la = ctl.lookahead(x, s_m, *MU)
    assert ctl.lookahead_fallbacks == 1
    x_ref, s_ref = _heun(track, vehicle, reference, [], x, s_m)
    assert s_la == pytest.approx(s_ref, abs=1e-9)
    np.testing.assert_array_less(np.abs(x_la - x_ref) / ctl.problem.scale[:NX], 1e-9)
