"""The consistent warm start of the interior-point presets (lapkit.nmpc.stage_newton): its
stage states and end node against an independent SDIRK2 solve (scipy's fsolve on the numeric
model), and fewer IPOPT iterations than the plain shifted warm start on the same states."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import fsolve

from lapkit.model import NumericModel, default_parameters
from lapkit.nmpc import Nmpc, SolverConfig
from lapkit.nmpc.closed_loop import run_closed_loop
from lapkit.nmpc.problem import fill_parameters, node_positions
from lapkit.nmpc.stage_newton import StageNewton
from lapkit.ocp.transcription import GAMMA

MU = (1.004, 1.03)


@pytest.fixture(scope="module")
def setup(thw_reference):
    track, vehicle, _, reference = thw_reference
    return track, vehicle, reference


def _shifted_warm_start(ctl, track, reference, s0, advance):
    """The warm start of the call after a converged one at ``s0``, ``advance`` metres on."""
    first = ctl.solve_from(reference.states_at([s0])[0], s0, *MU)
    assert first.success
    s1 = s0 + advance
    x1 = ctl._plan_states(np.array([s1]))[0]
    u1 = ctl._plan_inputs(np.array([s1]))[0]
    P = fill_parameters(ctl.problem, x0=x1, u_prev=u1, s0=s1, mu_front=MU[0],
                        mu_rear=MU[1], road=ctl.road, margin_m=ctl.margin_m)
    return s1, ctl.warm_start(s1, x1, u1), P


def _sdirk2_step(numeric, vehicle, track, reference, s, h, x, u):
    """(ξ, ζ) of one SDIRK2 step by fsolve on the numeric model, independently of CasADi's
    Newton: ξ = x + γh f(ξ), ζ = x + (1 − γ) h (ξ − x)/(γh) + γh f(ζ)."""
    def params(at):
        # the road as the controller samples it (lapkit.road): the splines' values on a
        # 0.25 m grid, linear in between (the splines themselves differ by up to 2e-5 1/m
        # in curvature, which moves the stage states by ~1e-6 of their scale)
        step = track.length_m / np.ceil(track.length_m / 0.25)
        lo = np.floor(at / step) * step
        frac = (at - lo) / step
        kappa, grade, bank, dgrade = (
            (1.0 - frac) * a[0] + frac * a[1]
            for a in track.at([lo, lo + step], "curvature_1pm", "grade_rad", "bank_rad",
                              "dgrade_1pm"))
        return default_parameters(vehicle, mu_front=MU[0], mu_rear=MU[1],
                                  curvature_1pm=kappa, grade_rad=grade, bank_rad=bank,
                                  dgrade_1pm=dgrade,
                                  ay_ff_mps2=reference.at([at], "ay_mps2")[0, 0])

    p_stage, p_end = params(s + GAMMA * h), params(s + h)

    def f(z, p):
        return numeric.spatial_derivative(z, u, p)[0]

    xi = fsolve(lambda z: z - x - GAMMA * h * f(z, p_stage), x, xtol=1e-13)
    k1 = (xi - x) / (GAMMA * h)
    ze = fsolve(lambda z: z - x - (1.0 - GAMMA) * h * k1 - GAMMA * h * f(z, p_end), x,
                xtol=1e-13)
    return xi, ze


def test_stage_states_and_end_node_match_an_independent_sdirk2_solve(setup):
    track, vehicle, reference = setup
    ctl = Nmpc(vehicle, track, reference, config="paper")
    s1, w0, P = _shifted_warm_start(ctl, track, reference, 900.0, 2.2)
    prob, lay = ctl.problem, ctl.problem.layout
    w = StageNewton(prob).consistent_warm_start(w0, P)
    scale, numeric = prob.scale, NumericModel(vehicle)
    nodes = node_positions(s1, prob.steps)
    sx = scale[lay.x(0)]
    for k in (0, 7, lay.n - 1):
        x, u = w[lay.x(k)] * scale[lay.x(k)], w[lay.u(k)] * scale[lay.u(k)]
        xi, ze = _sdirk2_step(numeric, vehicle, track, reference, nodes[k], prob.steps[k], x,
                              u)
        assert np.max(np.abs(w[lay.xi(k)] * scale[lay.xi(k)] - xi) / sx) < 1e-7, k
    # the end node is the last stage's end state (inside the NLP's state bounds, as every
    # starting point is), which the shifted start does not have (it takes X_N from the
    # reference)
    xn = lay.x(lay.n)
    ze = np.clip(ze, prob.nlp["lbw"][xn] * scale[xn], prob.nlp["ubw"][xn] * scale[xn])
    x_end = w[xn] * scale[xn]
    assert np.max(np.abs(x_end - ze) / sx) < 1e-7
    assert np.max(np.abs(w0[lay.x(lay.n)] * scale[lay.x(lay.n)] - ze) / sx) > 1e-3
    # nodes and inputs are the shifted start's
    for k in range(lay.n):
        np.testing.assert_array_equal(w[lay.x(k)], w0[lay.x(k)])
        np.testing.assert_array_equal(w[lay.u(k)], w0[lay.u(k)])


@pytest.mark.slow  # moved from the default run (its 5-minute budget)
def test_consistent_warm_start_needs_fewer_ipopt_iterations(setup):
    """The same receding-horizon states (a short closed loop through a braking zone) solved
    by the compact IPOPT preset with and without it: fewer iterations in all, the same
    optima."""
    track, vehicle, reference = setup
    base = SolverConfig(name="compact", compact=True, warm_start_dual=True,
                        ipopt_options={"warm_start_init_point": "yes", "mu_init": 1e-3,
                                       "warm_start_bound_push": 1e-6,
                                       "warm_start_mult_bound_push": 1e-6,
                                       "mu_strategy": "adaptive", "mu_max": 1e-3})
    recorder = Nmpc(vehicle, track, reference, config=base)
    s0 = 880.0
    record = run_closed_loop(recorder, reference.states_at([s0])[0], s0, 40.0,
                             mu_front=MU[0], mu_rear=MU[1])
    states = list(zip(record.solve_x0, record.solve_s0, strict=True))
    assert len(states) >= 15
    plain = Nmpc(vehicle, track, reference, config=base)
    consistent = Nmpc(vehicle, track, reference,
                      config=dataclasses.replace(base, consistent_warm_start=True))
    its = {"plain": [], "consistent": []}
    for x0, s in states:
        a = plain.solve_from(x0, s, *MU)
        b = consistent.solve_from(x0, s, *MU)
        assert a.success and b.success
        assert b.objective == pytest.approx(a.objective, rel=1e-4)
        its["plain"].append(a.iterations)
        its["consistent"].append(b.iterations)
    # the first call has no shifted plan (both start from the reference)
    assert sum(its["consistent"][1:]) < 0.8 * sum(its["plain"][1:]), its
