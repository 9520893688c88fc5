"""The converged Gauss–Newton/convexified SQP and the real-time iteration (lapkit.nmpc.rti):
the same optimum as a tight IPOPT solve of the same NLP, first-order optimality checked on the
NLP itself, and the RTI in closed loop against the converged controller."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from lapkit.model import IX
from lapkit.nmpc import Nmpc, SolverConfig
from lapkit.nmpc.closed_loop import run_closed_loop
from lapkit.nmpc.problem import fill_parameters

MU = (1.004, 1.03)
SQP = SolverConfig(name="sqp-test", method="sqp", max_iter=60, tol=1e-6)
TIGHT = SolverConfig(name="tight-test", tol=1e-10, max_iter=500)


@pytest.fixture(scope="module")
def setup(thw_reference):
    track, vehicle, _, reference = thw_reference
    return track, vehicle, reference


@pytest.fixture(scope="module")
def sqp(setup):
    track, vehicle, reference = setup
    return Nmpc(vehicle, track, reference, config=SQP)


@pytest.mark.parametrize("s0", [420.0, 1500.0])
def test_sqp_reaches_the_tight_ipopt_optimum(setup, sqp, s0):
    """Cold start from the reference: the globalised SQP converges to the point IPOPT finds
    at 1e-10 on the identical NLP (peer solver, independent algorithm)."""
    track, vehicle, reference = setup
    x0 = reference.states_at([s0])[0]
    ipopt = Nmpc(vehicle, track, reference, config=TIGHT)
    a = ipopt.solve_from(x0, s0, *MU)
    sqp.backend._lam = None  # cold: no multipliers from an earlier test
    sqp._plans.clear()
    sqp.plan_x = None
    b = sqp.solve_from(x0, s0, *MU)
    assert a.success and b.success, (a.status, b.status)
    assert b.iterations < 30
    assert b.objective == pytest.approx(a.objective, rel=2e-6)
    np.testing.assert_allclose(b.states[:, IX["speed_mps"]], a.states[:, IX["speed_mps"]],
                               atol=2e-3)
    np.testing.assert_allclose(b.states[:, IX["e_m"]], a.states[:, IX["e_m"]], atol=2e-3)


def _kkt_residual(problem, w, P):
    """Least-squares multipliers of the active set of the *full* NLP (problem.nlp, with the
    SDIRK2 stage states) at ``w``; returns the stationarity residual relative to ‖∇f‖, the
    largest wrong-signed multiplier and the largest constraint violation."""
    nlp = problem.nlp
    x, p = nlp["x"], nlp["p"]
    fg = ca.Function("fg", [x, p], [ca.gradient(nlp["f"], x), nlp["g"], ca.jacobian(nlp["g"], x)])
    grad, g, jac = (np.asarray(a) for a in fg(w, P))
    grad, g = grad.ravel(), g.ravel()
    jac = np.asarray(ca.DM(jac).full())
    lbg, ubg, lbw, ubw = nlp["lbg"], nlp["ubg"], nlp["lbw"], nlp["ubw"]
    tol = 1e-6
    viol = max(np.max(np.maximum(lbg - g, 0) + np.maximum(g - ubg, 0)),
               np.max(np.maximum(lbw - w, 0) + np.maximum(w - ubw, 0)))
    eq = lbg == ubg
    up_g = ~eq & (g > ubg - tol)
    lo_g = ~eq & (g < lbg + tol)
    up_w, lo_w = w > ubw - tol, w < lbw + tol
    rows = [jac[eq], jac[up_g], jac[lo_g], np.eye(len(w))[up_w], np.eye(len(w))[lo_w]]
    sign = np.concatenate([np.zeros(eq.sum()), np.ones(up_g.sum()), -np.ones(lo_g.sum()),
                           np.ones(up_w.sum()), -np.ones(lo_w.sum())])
    M = np.vstack(rows)
    lam, *_ = np.linalg.lstsq(M.T, -grad, rcond=None)
    stationarity = np.max(np.abs(grad + M.T @ lam)) / max(np.max(np.abs(grad)), 1.0)
    wrong_sign = float(np.max(np.maximum(-sign * lam, 0.0)[sign != 0], initial=0.0))
    return stationarity, wrong_sign, viol, float(np.max(np.abs(lam)))


def test_sqp_solution_is_a_kkt_point_of_the_full_nlp(setup, sqp):
    """First-order optimality on the NLP of problem.py (not the condensed one the SQP
    works on): with the active set read off the solution, least-squares multipliers make
    the Lagrangian gradient vanish with the right signs, and the point is feasible."""
    _, _, reference = setup
    s0 = 950.0
    x0 = reference.states_at([s0])[0]
    sqp.backend._lam = None
    r = sqp.solve_from(x0, s0, *MU)
    assert r.success, r.status
    prob = sqp.problem
    w = sqp._w
    u_prev = (w * prob.scale)[prob.layout.u_prev(0)]
    P = fill_parameters(prob, x0=x0, u_prev=u_prev, s0=s0, mu_front=MU[0], mu_rear=MU[1],
                        road=sqp.road, margin_m=sqp.margin_m)
    stationarity, wrong_sign, viol, lam_max = _kkt_residual(prob, w, P)
    assert viol < 1e-7
    assert stationarity < 1e-4  # a tight IPOPT solution scores 3e-5 here
    # least-squares multipliers of a degenerate active set are not unique: a loose sign check
    assert wrong_sign < 1e-2 * max(lam_max, 1.0)
    # and the check can fail: a perturbed point is not stationary
    w_off = w.copy()
    w_off[prob.layout.u(4)] += 0.05
    assert _kkt_residual(prob, w_off, P)[0] > 5e-4


RTI = SolverConfig(name="rti-test", method="rti", max_iter=60, tol=1e-6)
RTI_SPLIT = SolverConfig(name="rti-split-test", method="rti", max_iter=60, tol=1e-6,
                         split=True)


def _drive(setup, config, s0, distance):
    track, vehicle, reference = setup
    ctl = Nmpc(vehicle, track, reference, config=config)
    rec = run_closed_loop(ctl, reference.states_at([s0])[0], s0, distance, mu_front=MU[0],
                          mu_rear=MU[1])
    return ctl, rec


def _on_track(track, rec):
    states = rec.arrays()["states"]
    wl, wr = track.at(np.asarray(rec.s_m), "width_left_m", "width_right_m")
    e = states[:, IX["e_m"]]
    return bool(np.all(e < wl) and np.all(e > -wr))


@pytest.mark.slow  # moved from the default run (its 5-minute budget)
def test_rti_closed_loop_matches_the_converged_controller_over_a_short_section(setup):
    """Model as plant, 60 m from s = 1000 m: the real-time iteration (one SQP step per call
    after a converged first call) stays on the asphalt, mostly takes single steps, and
    drives the section within 1 % of the time of the same controller solved to
    convergence each call."""
    track = setup[0]
    s0, distance = 1000.0, 60.0
    rti, rec_rti = _drive(setup, RTI, s0, distance)
    sqp, rec_sqp = _drive(setup, SQP, s0, distance)
    assert rec_rti.s_m[-1] - s0 >= distance and rec_sqp.s_m[-1] - s0 >= distance
    assert _on_track(track, rec_rti) and _on_track(track, rec_sqp)
    assert rti.failures == 0 and sqp.failures == 0
    iterations = np.array([r.iterations for r in rec_rti.results])
    assert iterations[0] > 1  # the converged first call
    assert np.median(iterations[1:]) == 1
    assert rec_rti.t_s[-1] == pytest.approx(rec_sqp.t_s[-1], rel=1e-2)
    # the same (model) physics: compare with the distance over the elapsed time
    t_sqp = rec_sqp.t_s[-1] * distance / (rec_sqp.s_m[-1] - s0)
    t_rti = rec_rti.t_s[-1] * distance / (rec_rti.s_m[-1] - s0)
    assert t_rti == pytest.approx(t_sqp, rel=1e-2)


def test_split_rti_feedback_is_the_rti_step_when_the_prediction_is_exact(setup):
    """Preparation at the predicted next state, then feedback with that very state: the
    same QP as the one-phase RTI step linearised inside the call, so the same plan."""
    track, vehicle, reference = setup
    split = Nmpc(vehicle, track, reference, config=RTI_SPLIT)
    plain = Nmpc(vehicle, track, reference, config=RTI)
    s0, s1 = 1000.0, 1002.0
    x0 = reference.states_at([s0])[0]
    for ctl in (split, plain):  # the same history: a converged call, then a normal one
        assert ctl.solve_from(x0, s0, *MU).success
        assert ctl.solve_from(split._plan_states(np.array([s1]))[0], s1, *MU).success
    s2 = 2 * s1 - s0  # the split controller's prediction: the last advance again
    x2 = split._plan_states(np.array([s2]))[0]
    a = split.solve_from(x2, s2, *MU)
    b = plain.solve_from(x2, s2, *MU)
    assert a.success and b.success and b.iterations == 1
    assert split.backend.profile.feedbacks == 1  # answered by the feedback phase alone
    assert a.preparation_time_s > 0.0 and b.preparation_time_s == 0.0
    scale = split.problem.scale[:11]
    assert np.max(np.abs(a.states - b.states) / scale) < 1e-9
    assert np.max(np.abs(a.inputs - b.inputs) / split.problem.scale[11:15]) < 1e-9
    assert a.objective == pytest.approx(b.objective, rel=1e-9)


@pytest.mark.slow  # moved from the default run (its 5-minute budget)
def test_split_rti_closed_loop_answers_from_the_feedback_phase(setup):
    """The split RTI in closed loop over the section of the test above: on the asphalt, no
    failures, most calls answered by the QP alone, and the time of the one-phase RTI."""
    track = setup[0]
    s0, distance = 1000.0, 60.0
    split, rec_split = _drive(setup, RTI_SPLIT, s0, distance)
    _, rec_plain = _drive(setup, RTI, s0, distance)
    assert _on_track(track, rec_split) and split.failures == 0
    assert split.backend.profile.feedbacks >= 0.7 * len(rec_split.results)
    t_split = rec_split.t_s[-1] * distance / (rec_split.s_m[-1] - s0)
    t_plain = rec_plain.t_s[-1] * distance / (rec_plain.s_m[-1] - s0)
    assert t_split == pytest.approx(t_plain, rel=2e-3)


def test_a_non_finite_linearisation_is_a_failed_solve_not_an_exception(setup):
    """A stage derivative that overflows (here: made NaN) ends the call with a status; the
    controller keeps its plan and counts the failure."""
    track, vehicle, reference = setup
    ctl = Nmpc(vehicle, track, reference, config=SQP)
    s0 = 1000.0
    assert ctl.solve_from(reference.states_at([s0])[0], s0, *MU).success
    plan_before = ctl.plan_x.copy()
    regular, terminal = ctl.backend._lin

    def poisoned(*args):
        out = list(regular(*args))
        out[6] = out[6] * np.nan  # the Hessian blocks
        return tuple(out)

    ctl.backend._lin = (poisoned, terminal)
    result = ctl.solve_from(reference.states_at([s0 + 2.0])[0], s0 + 2.0, *MU)
    assert not result.success and result.status == "NaN_Detected"
    assert ctl.failures == 1
    np.testing.assert_array_equal(result.states, plan_before)
