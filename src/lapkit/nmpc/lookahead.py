"""The lookahead of paper III-B-1 as one CasADi function.

The measured r, V, β, e, Δφ are integrated ``t_lookahead`` (50 ms) forward with the model by
Heun's method in ``LOOKAHEAD_SUBSTEPS`` sub-steps; the inputs, the actuator states, dF_z and the
stiff ω_r come from the plan in force at the current ``s``, and the road (curvature, grade,
bank, grade rate, the reference's a_y) from :class:`lapkit.road.RoadSampler`. Over the short
window of ``s`` the car can reach in 50 ms these are handed to the function exactly:

* the track as rows of the road sampler's uniform table (``step_m`` apart), interpolated
  linearly in the function as the sampler does;
* the plan's unmeasured states and inputs and the reference's a_y as *pieces*: they are linear
  between breakpoints (the plans' nodes, which include the plans' ends where one plan hands
  over to the next, and the reference's nodes) and may jump there (the piecewise-constant
  inputs, the hand-over), so on ``[edge_i, edge_{i+1})`` a column is
  ``value_i + (s − anchor_i) slope_i``.

The function depends on the vehicle only (no settings, no track), and is compiled and cached
like the solvers' (``lapkit.codegen``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from lapkit.model import IX, NX, PARAM_NAMES

#: States taken from the measurement (the rest come from the current plan), paper III-B-1.
MEASURED = tuple(IX[k] for k in ("yaw_rate_radps", "speed_mps", "sideslip_rad", "e_m",
                                 "dphi_rad"))
UNMEASURED = tuple(j for j in range(NX) if j not in MEASURED)
LOOKAHEAD_SUBSTEPS = 5
#: the track columns (table rows), then a_y of the reference (a piece column)
TRACK_COLUMNS = ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm")
#: pieces the function takes (a 5 m window holds ~8 breakpoints: two or three plans' nodes
#: every 3 m and the reference's); a window needing more is integrated in numpy
INTERVALS = 16
#: track table rows the function takes: 8 m of the 0.25 m table (the window at 90 m/s)
ROAD_ROWS = 32
FAR = 1e12  #: the first piece starts at −FAR, padding pieces sit at +FAR
PAD_M = 0.1  #: the pieces are sampled on the window ± this


def piece_columns(nu: int) -> int:
    """Columns of the pieces: the unmeasured states, the inputs, the reference's a_y."""
    return len(UNMEASURED) + nu + 1


def build_lookahead(model, nu: int, intervals: int = INTERVALS,
                    road_rows: int = ROAD_ROWS) -> ca.Function:
    """``(x, s, edges, anchor, value, slope, road_s0, road_step, road, pg, dt) → (x_end,
    s_end, s_max)``: Heun's method over ``LOOKAHEAD_SUBSTEPS`` steps of ``dt`` on the measured
    states of ``x`` (the plan's state at ``s`` with the measured ones put in); ``road``: track
    table rows (``TRACK_COLUMNS``) at ``road_s0 + i road_step``; ``pg = [μ_f, μ_r, τ_bb on,
    load transfer on]``; ``s_max`` the furthest ``s`` looked up (the caller checks it is
    inside the window it handed over)."""
    C = piece_columns(nu)
    x0, s0, dt = ca.SX.sym("x", NX), ca.SX.sym("s"), ca.SX.sym("dt")
    edges, anchor = ca.SX.sym("edges", intervals + 1), ca.SX.sym("anchor", intervals)
    value, slope = ca.SX.sym("value", intervals, C), ca.SX.sym("slope", intervals, C)
    road_s0, road_step = ca.SX.sym("road_s0"), ca.SX.sym("road_step")
    road = ca.SX.sym("road", road_rows, len(TRACK_COLUMNS))
    pg = ca.SX.sym("pg", 4)
    nm = len(UNMEASURED)
    rows = ca.DM(np.arange(road_rows))

    def pieces_at(s):
        inside = (s >= edges[:-1]) * (s < edges[1:])  # one piece is 1
        return (ca.mtimes(inside.T, value) + ca.mtimes((inside * (s - anchor)).T, slope)).T

    def params(s, ay):
        t = (s - road_s0) / road_step
        hat = ca.fmax(0.0, 1.0 - ca.fabs(t - rows))  # linear interpolation weights
        track = ca.mtimes(hat.T, road).T
        named = {"mu_front": pg[0], "mu_rear": pg[1], "tau_bb_on": pg[2],
                 "load_transfer_on": pg[3], "ay_ff_mps2": ay}
        named.update({name: track[j] for j, name in enumerate(TRACK_COLUMNS)})
        return ca.vertcat(*[named[name] for name in PARAM_NAMES])

    def with_plan(x, cols):
        parts = [x[j] for j in range(NX)]
        for i, j in enumerate(UNMEASURED):
            parts[j] = cols[i]
        return ca.vertcat(*parts)

    meas = list(MEASURED)
    x, s, s_max = x0, s0, s0
    for _ in range(LOOKAHEAD_SUBSTEPS):
        c1 = pieces_at(s)
        u, p1 = c1[nm:nm + nu], params(s, c1[nm + nu])
        k1, sdot1 = model.time_derivative(x, u, p1), model.progress_rate(x, p1)
        s_pred = s + dt * sdot1
        c2 = pieces_at(s_pred)
        x_pred = with_plan(x, c2[:nm])
        x_pred[meas] = x[meas] + dt * k1[meas]
        p2 = params(s_pred, c2[nm + nu])
        k2, sdot2 = model.time_derivative(x_pred, u, p2), model.progress_rate(x_pred, p2)
        x_new = with_plan(x, c2[:nm])
        x_new[meas] = x[meas] + 0.5 * dt * (k1[meas] + k2[meas])
        s = s + 0.5 * dt * (sdot1 + sdot2)
        s_max = ca.fmax(s_max, ca.fmax(s_pred, s))
        x = x_new
    names = ["x", "s", "edges", "anchor", "value", "slope", "road_s0", "road_step", "road",
             "pg", "dt"]
    return ca.Function("lapkit_lookahead", [x0, s0, edges, anchor, value, slope, road_s0,
                                            road_step, road, pg, dt],
                       [x, s, s_max], names, ["x_end", "s_end", "s_max"])


def breakpoints(lo: float, hi: float, *, road, plans) -> np.ndarray:
    """Sorted ``s`` in ``(lo − PAD_M, hi + PAD_M)`` (the span :func:`pieces` samples) where
    a piece column may kink or jump: the reference's nodes and the plans' nodes."""
    lo, hi = lo - PAD_M, hi + PAD_M
    parts = [plan_s for plan_s, _, _ in plans]
    if road.reference_result is not None:
        L, grid = road._ref_L, road._ref_s
        for lap in range(int(np.floor(lo / L)), int(np.floor(hi / L)) + 1):
            parts.append(grid + lap * L)
    if not parts:
        return np.empty(0)
    b = np.unique(np.concatenate(parts))
    return b[(b > lo) & (b < hi)]


def sample_points(edges: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Two points inside every piece ``[edge_i, edge_{i+1})`` (clipped to
    ``[lo − PAD_M, hi + PAD_M]``): at a quarter and three quarters of it."""
    left = np.maximum(edges[:-1], lo - PAD_M)
    right = np.minimum(edges[1:], hi + PAD_M)
    return left + 0.25 * (right - left), left + 0.75 * (right - left)


def pack(edges: np.ndarray, a: np.ndarray, c: np.ndarray, va: np.ndarray, vc: np.ndarray,
         intervals: int = INTERVALS):
    """``(edges, anchor, value, slope)`` padded to ``intervals`` pieces from the columns'
    values ``va``, ``vc`` (n, C) at the :func:`sample_points` ``a``, ``c`` of each piece
    (the columns are linear on every piece, so two points give it exactly)."""
    k = len(edges) - 1
    C = va.shape[1]
    e = np.full(intervals + 1, FAR)
    e[:k + 1] = edges
    anchor, value, slope = np.zeros(intervals), np.zeros((intervals, C)), np.zeros((intervals, C))
    anchor[:k] = a
    value[:k] = va
    slope[:k] = (vc - va) / (c - a)[:, None]
    return e, anchor, value, slope


def road_window(road, lo: float, rows: int = ROAD_ROWS):
    """``(road_s0, road_step, rows)`` of the track table from just below ``lo``."""
    first = int(np.floor((lo - PAD_M) / road.step_m))
    return first * road.step_m, road.step_m, road.grid_rows(first, rows, *TRACK_COLUMNS)
