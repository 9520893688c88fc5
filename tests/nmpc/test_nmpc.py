"""The online NMPC: convergence, a peer solver on the same problem, failure as data,
the lookahead against an independent integrator, and a short closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from lapkit.model import IX, NumericModel, default_parameters
from lapkit.model.integrate import TimeStepper
from lapkit.nmpc import Nmpc, NmpcSettings, SolverConfig
from lapkit.nmpc.closed_loop import run_closed_loop

MU = (1.004, 1.03)


@pytest.fixture(scope="module")
def setup(thw_reference):
    track, vehicle, _, reference = thw_reference
    return track, vehicle, reference


def test_converges_from_the_reference_and_respects_the_limits(setup):
    track, vehicle, reference = setup
    ctl = Nmpc(vehicle, track, reference, config="paper")
    s0 = 900.0  # approach to a hard braking zone
    result = ctl.solve_from(reference.states_at([s0])[0], s0, *MU)
    assert result.success, result.status
    assert result.iterations <= 50
    assert result.s_nodes_m[-1] - result.s_nodes_m[0] == pytest.approx(120.0)
    # the plan's friction use: recompute it from the model at the plan's nodes
    numeric = NumericModel(vehicle)
    kappa, grade, bank, dgrade = track.at(result.s_nodes_m, "curvature_1pm", "grade_rad",
                                          "bank_rad", "dgrade_1pm")
    ay = reference.at(result.s_nodes_m, "ay_mps2")[:, 0]
    p = np.array([default_parameters(vehicle, curvature_1pm=k, grade_rad=g, bank_rad=b,
                                     dgrade_1pm=d, ay_ff_mps2=a)
                  for k, g, b, d, a in zip(kappa, grade, bank, dgrade, ay, strict=True)])
    out = numeric.output_dict(result.states, p)
    assert out["utilisation_front"][1:].max() < 0.95 + 0.02
    assert out["utilisation_rear"][1:].max() < 0.95 + 0.02
    wl, wr = track.at(result.s_nodes_m, "width_left_m", "width_right_m")
    e = result.states[:, IX["e_m"]]
    assert np.all(e < wl) and np.all(e > -wr)
    assert np.all(result.states[:, IX["brake_torque_front_nm"]] <= 1e-6)


def test_fatrop_and_ipopt_agree_on_the_same_problem(setup):
    """Two independent interior-point solvers on the identical NLP: same optimum."""
    track, vehicle, reference = setup
    s0 = 420.0
    x0 = reference.states_at([s0])[0]
    ipopt = Nmpc(vehicle, track, reference, config=SolverConfig(name="t", tol=1e-9,
                                                                max_iter=300))
    fatrop = Nmpc(vehicle, track, reference, config=SolverConfig(
        name="f", method="fatrop", tol=1e-9, max_iter=300))
    a = ipopt.solve_from(x0, s0, *MU)
    b = fatrop.solve_from(x0, s0, *MU)
    assert a.success and b.success
    assert b.objective == pytest.approx(a.objective, rel=1e-6)
    np.testing.assert_allclose(b.states[:, IX["speed_mps"]], a.states[:, IX["speed_mps"]],
                               atol=1e-3)


def test_compact_nlp_has_the_optimum_of_the_stage_wise_one(setup):
    """The identity rows substituted out (NmpcProblem.compact): IPOPT reaches the same
    optimum, and the expanded solution satisfies every row of the stage-wise NLP."""
    import casadi as ca

    track, vehicle, reference = setup
    s0 = 900.0
    x0 = reference.states_at([s0])[0]
    full = Nmpc(vehicle, track, reference, config=SolverConfig(name="t", tol=1e-9,
                                                               max_iter=300))
    compact = Nmpc(vehicle, track, reference, config=SolverConfig(
        name="c", tol=1e-9, max_iter=300, compact=True))
    prob = full.problem
    assert len(prob.compact.keep) < 0.7 * prob.layout.n_w
    a = full.solve_from(x0, s0, *MU)
    b = compact.solve_from(x0, s0, *MU)
    assert a.success and b.success
    assert b.objective == pytest.approx(a.objective, rel=1e-7)
    # the states agree to 1e-5 of their typical magnitudes
    assert np.max(np.abs(b.states - a.states) / prob.scale[:11]) < 1e-5
    # the compact solution, expanded, in the full NLP's own constraint function
    nlp = prob.nlp
    g = ca.Function("g", [nlp["x"], nlp["p"]], [nlp["g"]])
    P = compact.last_parameters
    gw = np.asarray(g(compact._w, P)).ravel()
    assert np.all(gw >= nlp["lbg"] - 1e-7) and np.all(gw <= nlp["ubg"] + 1e-7)
    lay = prob.layout
    w = compact._w * prob.scale
    for k in range(lay.n):
        np.testing.assert_array_equal(w[lay.zeta(k)], w[lay.x(k + 1)])
        np.testing.assert_array_equal(w[lay.u_prev(k + 1)], w[lay.u(k)])
    np.testing.assert_allclose(w[lay.x(0)], x0, rtol=1e-12)


def test_a_failed_solve_is_data_and_keeps_the_previous_plan(setup):
    track, vehicle, reference = setup
    ctl = Nmpc(vehicle, track, reference, config=SolverConfig(name="capped", max_iter=2))
    s0 = 900.0
    first = ctl.solve_from(reference.states_at([s0])[0], s0, *MU)
    assert not first.success and first.status == "Maximum_Iterations_Exceeded"
    assert ctl.failures == 1
    assert np.isnan(first.objective)
    # no plan yet: the command falls back to the reference at the current s
    cmd = ctl.command(s0 + 1.0)
    assert cmd["steer_rad"] == pytest.approx(reference.at([s0 + 1.0], "steer_rad")[0, 0])


def test_lookahead_matches_an_independent_integration(setup):
    """Plant = model, constant inputs: the 50 ms lookahead of the measured states equals the
    model integrated by the stiff-safe time stepper (actuators from the plan = reference)."""
    track, vehicle, reference = setup
    ctl = Nmpc(vehicle, track, reference, config="paper")
    s0 = 1500.0
    x = reference.states_at([s0])[0]
    x[IX["e_m"]] += 0.5
    x[IX["yaw_rate_radps"]] += 0.02
    x_la, s_la = ctl.lookahead(x, s0, *MU)
    stepper = TimeStepper(ctl.problem.model)
    kappa, grade, bank, dgrade = (a[0] for a in track.at([s0], "curvature_1pm", "grade_rad",
                                                           "bank_rad", "dgrade_1pm"))
    p = default_parameters(vehicle, curvature_1pm=kappa, grade_rad=grade, bank_rad=bank,
                           dgrade_1pm=dgrade, ay_ff_mps2=reference.at([s0], "ay_mps2")[0, 0])
    u = reference.inputs_at([s0])[0]
    y = x.copy()
    for _ in range(50):
        y = stepper.step(y, u, p, 0.001)
    speed = x[IX["speed_mps"]]
    assert s_la == pytest.approx(s0 + speed * 0.05, rel=2e-2)
    for name, tol in (("speed_mps", 0.05), ("e_m", 0.02), ("yaw_rate_radps", 0.01),
                      ("sideslip_rad", 0.005)):
        assert x_la[IX[name]] == pytest.approx(y[IX[name]], abs=tol), name


@pytest.mark.slow  # moved from the default run (its 5-minute budget)
def test_short_closed_loop_stays_on_track_and_near_reference_time(setup):
    track, vehicle, reference = setup
    ctl = Nmpc(vehicle, track, reference, NmpcSettings(), config="ipopt-warm")
    s0, distance = 1000.0, 150.0
    rec = run_closed_loop(ctl, reference.states_at([s0])[0], s0, distance, mu_front=MU[0],
                          mu_rear=MU[1])
    states = rec.arrays()["states"]
    wl, wr = track.at(np.asarray(rec.s_m), "width_left_m", "width_right_m")
    e = states[:, IX["e_m"]]
    assert np.all(e < wl) and np.all(e > -wr)  # on the asphalt
    # and within the NMPC's own soft bound (half the body width + 0.2 m) to 5 cm
    m = ctl.margin_m
    assert np.all(e < wl - m + 0.05) and np.all(e > -(wr - m) - 0.05)
    t_ref = reference.at([s0 + distance], "t_s")[0, 0] - reference.at([s0], "t_s")[0, 0]
    # the reference keeps 0.2 m more from the edges (the tracking buffer, docs/reference.md),
    # so the NMPC may be a little faster; without the buffer this segment took 16 % longer
    assert 0.97 * t_ref < rec.t_s[-1] < 1.02 * t_ref
    assert ctl.failures <= len(rec.results) // 10


def test_rti_step_is_stationary_at_the_ipopt_optimum(setup):
    """The condensed Gauss-Newton QP (IFT sensitivities of the SDIRK2 stages, HPIPM) of the
    same NLP: at IPOPT's tightly converged solution one step must not move (KKT point)."""
    from lapkit.nmpc.problem import fill_parameters
    from lapkit.nmpc.rti import RealTimeIteration

    track, vehicle, reference = setup
    ctl = Nmpc(vehicle, track, reference, config=SolverConfig(name="t", tol=1e-10,
                                                              max_iter=300))
    s0 = 950.0
    x0 = reference.states_at([s0])[0]
    result = ctl.solve_from(x0, s0, *MU)
    assert result.success
    prob = ctl.problem
    w = ctl._w.copy()
    u_prev = (w * prob.scale)[prob.layout.u_prev(0)]
    P = fill_parameters(prob, x0=x0, u_prev=u_prev, s0=s0, mu_front=MU[0], mu_rear=MU[1],
                        road=ctl.road, margin_m=ctl.margin_m)
    rti = RealTimeIteration(prob, SolverConfig(name="rti", method="rti", max_iter=1))
    w_next, f, *_ = rti.solve(w, P)
    moved = np.abs(w_next - w)
    lay = prob.layout
    for k in range(lay.n + 1):
        assert moved[lay.X(k)].max() < 1e-5, k
    assert f == pytest.approx(result.objective, rel=1e-6)
    # and away from the optimum the step does move (the test can fail)
    w_off = w.copy()
    w_off[lay.u(3)] += 0.2
    assert np.abs(rti.solve(w_off, P)[0] - w_off).max() > 1e-2
