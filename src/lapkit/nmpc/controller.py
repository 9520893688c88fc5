"""The receding-horizon controller: lookahead, warm start, solve, keep-or-shift the plan.

``Nmpc.plan(x_measured, s_m, mu_front, mu_rear)`` is called at every controller update;
``Nmpc.command(s_m)`` gives the actuator targets interpolated from the latest plan at the
current ``s`` (paper III-C), at any low-level rate. Failure is data: a solve that hits the
iteration cap, is infeasible or returns NaN is reported in its :class:`PlanResult`, the
previous plan is kept (it is defined in ``s``, so it shifts by itself) and the gap counted.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from lapkit.codegen import compile_dependencies, warn_uncompiled
from lapkit.errors import LapkitError
from lapkit.model import INPUT_NAMES, IP, IX, NU, NX, STATE_NAMES, NumericModel
from lapkit.nmpc.buffered import BufferedFunction
from lapkit.nmpc.lookahead import (
    FAR,
    INTERVALS,
    LOOKAHEAD_SUBSTEPS,
    MEASURED,
    ROAD_ROWS,
    UNMEASURED,
    breakpoints,
    build_lookahead,
    pack,
    road_window,
    sample_points,
)
from lapkit.nmpc.problem import NmpcProblem, fill_parameters, node_positions
from lapkit.nmpc.settings import NmpcSettings, SolverConfig, solver_config
from lapkit.nmpc.stage_newton import StageNewton
from lapkit.plans import PlansInForce
from lapkit.road import RoadSampler

SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}
#: split RTI: the next call's s0 is predicted as this call's plus the last advance; a call
#: further than this from the prediction is linearised afresh
SPLIT_S_TOLERANCE_M = 0.25
MAX_PREDICTED_ADVANCE_M = 10.0


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one NMPC call."""

    status: str
    success: bool
    iterations: int
    solve_time_s: float
    objective: float
    s0_m: float
    s_nodes_m: np.ndarray
    states: np.ndarray  # (N+1, NX) of the plan in use after this call
    inputs: np.ndarray  # (N, NU)
    #: split RTI: the preparation phase run after this call for the next one (seconds);
    #: ``solve_time_s`` is then the feedback phase alone
    preparation_time_s: float = 0.0


class _InteriorPointBackend:
    """IPOPT or fatrop on the expanded SX NLP; optionally from compiled, disk-cached C code.

    ``compiled=True`` generates the C code of the NLP's functions (objective, constraints,
    gradient, Jacobian, Lagrangian Hessian), compiles it once into
    ``$LAPKIT_CACHE_DIR/codegen`` (keyed by a hash of the generated code and the flags)
    and loads the solver from the library; without a C compiler the uncompiled solver is used
    with a one-line :class:`lapkit.codegen.CompileWarning` (``self.compiled`` tells which).
    """

    def __init__(self, problem: NmpcProblem, config: SolverConfig) -> None:
        if config.compact and config.method != "ipopt":
            raise LapkitError(f"solver configuration {config.name!r}: 'compact' is for "
                              "IPOPT only (fatrop needs the stage-wise form)")
        self.compact = problem.compact if config.compact else None
        nlp = problem.nlp if self.compact is None else self.compact.nlp
        opts = self.options(problem, config)
        problem_dict = {k: nlp[k] for k in ("x", "p", "f", "g")}
        solver = ca.nlpsol("lapkit_nmpc", config.method, problem_dict, opts)
        self.compiled = False
        if config.compiled:
            try:
                so = compile_dependencies(
                    solver, f"lapkit_nmpc_{config.method}" + ("_compact" if config.compact else ""))
            except LapkitError as err:  # no compiler, or the compile failed
                warn_uncompiled(f"solver configuration {config.name!r}", err)
            else:
                # the library's functions are final ("expand" would wrap them in SX)
                opts = {k: v for k, v in opts.items() if k != "expand"}
                solver = ca.nlpsol("lapkit_nmpc", config.method, str(so), opts)
                self.compiled = True
        self.solver = solver
        self.lbg, self.ubg, self.lbw, self.ubw = nlp["lbg"], nlp["ubg"], nlp["lbw"], nlp["ubw"]
        self.warm_dual = config.warm_start_dual
        self.stage_newton = StageNewton(problem, compiled=self.compiled) \
            if config.consistent_warm_start else None

    @staticmethod
    def options(problem: NmpcProblem, config: SolverConfig) -> dict:
        lay = problem.layout
        if config.method == "fatrop":
            return {"print_time": False, "expand": True, "structure_detection": "manual",
                    "N": lay.n, "nx": lay.nx_per_stage, "nu": lay.nu_per_stage,
                    "ng": lay.ng_per_stage,
                    "fatrop": {"print_level": 0, "max_iter": config.max_iter, "tol": config.tol,
                               **config.ipopt_options}}
        return {"print_time": False,
                "ipopt": {"print_level": 0, "sb": "yes", "max_iter": config.max_iter,
                          "tol": config.tol, "linear_solver": "mumps", **config.ipopt_options}}

    def solve(self, w0, P, lam_x0=None, lam_g0=None):
        """Solve from ``w0`` (full layout, scaled); the multipliers are the solver's own
        (compact: of the compact NLP) and only meant to be handed back on the next call."""
        start = time.perf_counter()
        if self.stage_newton is not None:
            w0 = self.stage_newton.consistent_warm_start(w0, P)
        if self.compact is not None:
            w0 = w0[self.compact.keep]
        args = {"x0": w0, "p": P, "lbx": self.lbw, "ubx": self.ubw, "lbg": self.lbg,
                "ubg": self.ubg}
        if self.warm_dual and lam_x0 is not None:
            args["lam_x0"], args["lam_g0"] = lam_x0, lam_g0
        sol = self.solver(**args)
        elapsed = time.perf_counter() - start
        stats = self.solver.stats()
        status = str(stats.get("return_status"))
        if status == "0" or (stats.get("success") and status not in SUCCESS):
            status = "Solve_Succeeded"  # fatrop reports a numeric flag
        elif status == "1":
            status = "Maximum_Iterations_Exceeded"
        w = np.asarray(sol["x"]).ravel()
        if self.compact is not None:
            w = self.compact.expand(w, np.asarray(P, dtype=float))
        return (w, float(sol["f"]),
                np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel(),
                status, int(stats.get("iter_count", -1)), elapsed)


class Nmpc:
    """The paper's adaptive NMPC for one car on one track with one reference."""

    def __init__(self, vehicle, track, reference, settings: NmpcSettings | None = None,
                 config: SolverConfig | str = "paper") -> None:
        self.config = solver_config(config)  # first: a bad name costs nothing
        self.vehicle, self.track, self.reference = vehicle, track, reference
        self.settings = settings or NmpcSettings()
        #: the track and the reference as dense tables (lapkit.road): every lookup goes here
        self.road = RoadSampler(track, reference)
        self.problem = NmpcProblem(vehicle, self.settings)
        if self.config.method in ("sqp", "rti"):
            from lapkit.nmpc.rti import RealTimeIteration

            self.backend = RealTimeIteration(self.problem, self.config)
        else:
            self.backend = _InteriorPointBackend(self.problem, self.config)
        self.numeric = NumericModel(vehicle)
        self._lookahead_fn = BufferedFunction(self._build_lookahead())
        self.lookahead_fallbacks = 0  #: lookaheads integrated in numpy (window too short)
        self.margin_m = self.settings.margin_m(vehicle)
        lay = self.problem.layout

        def rows(part, count):  # (count, width) positions in w of part(k), k < count
            return np.vstack([np.arange(part(k).start, part(k).stop) for k in range(count)])

        #: positions in w of x_k, u_{k−1} (k ≤ n) and u_k, ξ_k, ζ_k (k < n): the warm start
        self._w_index = (rows(lay.x, lay.n + 1), rows(lay.u_prev, lay.n + 1),
                         rows(lay.u, lay.n), rows(lay.xi, lay.n), rows(lay.zeta, lay.n))
        self._lbw, self._ubw = self.problem.nlp["lbw"], self.problem.nlp["ubw"]
        self.plan_s: np.ndarray | None = None
        self.plan_x: np.ndarray | None = None
        self.plan_u: np.ndarray | None = None
        #: the plans in force, newest first (the previous one covers the lookahead gap)
        self.plans_in_force = PlansInForce(self.road)
        self._plans = self.plans_in_force.plans
        self._w: np.ndarray | None = None
        self._lam: tuple[np.ndarray, np.ndarray] | None = None
        self.failures = 0
        self.calls = 0
        self.last_parameters: np.ndarray | None = None
        self._last_s0: float | None = None  #: s0 of the previous call
        self._prepared_s0: float | None = None  #: split RTI: s0 the backend is prepared for
        self._prepared_p: np.ndarray | None = None  #: and the parameters it is prepared with

    # -- the plan as a function of s (lapkit.plans) -------------------------------------------
    def _plan_states(self, s: np.ndarray, plans=None) -> np.ndarray:
        """States of the plans in force at ``s`` (``plans=()``: the reference's)."""
        return self.plans_in_force.states_at(s, use_plans=plans is None)

    def _plan_inputs(self, s: np.ndarray, plans=None) -> np.ndarray:
        """Inputs of the plans in force at ``s`` (``plans=()``: the reference's)."""
        return self.plans_in_force.inputs_at(s, use_plans=plans is None)

    def command(self, s_m: float) -> dict[str, float]:
        """Actuator targets at the current ``s`` from the latest plan (or the reference)."""
        x = self._plan_states(np.array([s_m]))[0]
        u = self._plan_inputs(np.array([s_m]))[0]
        out = {name: float(x[IX[name]]) for name in STATE_NAMES[7:]}
        out.update({name: float(u[i]) for i, name in enumerate(INPUT_NAMES)})
        return out

    # -- lookahead (paper III-B-1) -------------------------------------------------------------
    def _build_lookahead(self) -> ca.Function:
        fn = build_lookahead(self.problem.model, NU)
        if self.config.compiled:
            from lapkit.codegen import CFLAGS, compiled_function

            try:
                return compiled_function(fn, "lapkit_nmpc_lookahead", flags=CFLAGS,
                                         fallback=False)
            except LapkitError as err:  # the SX function; one warning per configuration
                if getattr(self.backend, "compiled", False):
                    warn_uncompiled(f"solver configuration {self.config.name!r}: the "
                                    "lookahead", err)
        return fn

    def lookahead(self, x_measured: np.ndarray, s_m: float, mu_front: float,
                  mu_rear: float) -> tuple[np.ndarray, float]:
        """Integrate the measured r, V, β, e, Δφ forward by ``t_lookahead`` with the model and
        the plan's inputs; δ, τ, brakes, dF_z and ω_r come from the plan at the new ``s``.
        One CasADi call (lapkit.nmpc.lookahead) on the plan and the road over the window the
        car can reach; a window the function cannot take (more pieces, or the car faster than
        it allows) is integrated in numpy (:meth:`lookahead_numpy`, the same steps)."""
        x_measured = np.asarray(x_measured, dtype=float)
        s = float(s_m)
        speed = abs(float(x_measured[IX["speed_mps"]]))
        hi = s + self.settings.lookahead_s * (1.5 * speed + 2.0) + 0.5
        if np.isfinite(hi):
            road_s0, road_step, road = road_window(self.road, s)
            hi = min(hi, road_s0 + (ROAD_ROWS - 1) * road_step)
            b = breakpoints(s, hi, road=self.road, plans=self._plans)
            if len(b) < INTERVALS:
                edges = np.concatenate([[-FAR], b, [FAR]])
                a, c = sample_points(edges, s, hi)
                k = len(a)
                pts = np.concatenate([a, c, [s]])
                X = self._plan_states(pts)
                # the pieces' columns: the plan's unmeasured states and inputs, a_y
                cols = np.column_stack([X[:-1, list(UNMEASURED)], self._plan_inputs(pts[:-1]),
                                        self.road.ay_ff(pts[:-1])])
                e, anchor, value, slope = pack(edges, a, c, cols[:k], cols[k:])
                x = X[-1]
                x[list(MEASURED)] = x_measured[list(MEASURED)]
                pg = [mu_front, mu_rear, float(self.settings.tau_bb),
                      float(self.settings.load_transfer)]
                dt = self.settings.lookahead_s / LOOKAHEAD_SUBSTEPS
                x_end, s_end, s_max = self._lookahead_fn(x, s, e, anchor, value, slope,
                                                         road_s0, road_step, road, pg, dt)
                if s_max[0] < hi:
                    return x_end, float(s_end[0])
        self.lookahead_fallbacks += 1
        return self.lookahead_numpy(x_measured, s_m, mu_front, mu_rear)

    def lookahead_numpy(self, x_measured: np.ndarray, s_m: float, mu_front: float,
                        mu_rear: float) -> tuple[np.ndarray, float]:
        """:meth:`lookahead` step by step in numpy (Heun, ``LOOKAHEAD_SUBSTEPS``)."""
        x = self._plan_states(np.array([s_m]))[0]
        x[list(MEASURED)] = np.asarray(x_measured)[list(MEASURED)]
        s = float(s_m)
        dt = self.settings.lookahead_s / LOOKAHEAD_SUBSTEPS
        for _ in range(LOOKAHEAD_SUBSTEPS):
            # RK2 (Heun) on the measured states; the stiff ω_r is a plan input here
            p1 = self._model_params(s, mu_front, mu_rear)
            u = self._plan_inputs(np.array([s]))[0]
            k1 = self.numeric.time_derivative(x, u, p1)[0]
            sdot1 = self._sdot(x, p1)
            x_pred = x.copy()
            x_pred[list(MEASURED)] += dt * k1[list(MEASURED)]
            s_pred = s + dt * sdot1
            plan_next = self._plan_states(np.array([s_pred]))[0]
            for j in range(NX):
                if j not in MEASURED:
                    x_pred[j] = plan_next[j]
            p2 = self._model_params(s_pred, mu_front, mu_rear)
            k2 = self.numeric.time_derivative(x_pred, u, p2)[0]
            sdot2 = self._sdot(x_pred, p2)
            x_new = plan_next.copy()
            x_new[list(MEASURED)] = x[list(MEASURED)] + 0.5 * dt * (k1 + k2)[list(MEASURED)]
            s = s + 0.5 * dt * (sdot1 + sdot2)
            x = x_new
        return x, s

    def _model_params(self, s, mu_front, mu_rear):
        return self.road.model_parameters(
            [s], mu_front=mu_front, mu_rear=mu_rear, tau_bb_on=float(self.settings.tau_bb),
            load_transfer_on=float(self.settings.load_transfer))[0]

    @staticmethod
    def _sdot(x, p):
        return x[IX["speed_mps"]] * math.cos(x[IX["dphi_rad"]]) / (
            1.0 - p[IP["curvature_1pm"]] * x[IX["e_m"]])

    # -- one NMPC call --------------------------------------------------------------------------
    def warm_start(self, s0: float, x0: np.ndarray, u_prev: np.ndarray, *,
                   from_reference: bool = False) -> np.ndarray:
        """Previous solution shifted to the new nodes (else, or ``from_reference``, the
        reference)."""
        prob, (ix, iu_prev, iu, ixi, ize) = self.problem, self._w_index
        plans = () if from_reference else None
        s_nodes = node_positions(s0, prob.steps)
        s_stage = s_nodes[:-1] + 0.5 * prob.steps
        X = self._plan_states(np.concatenate([s_nodes, s_stage]), plans)
        X, XI = X[:len(s_nodes)], X[len(s_nodes):]
        X[0] = x0
        U = self._plan_inputs(s_nodes[:-1], plans)
        w = np.zeros(prob.layout.n_w)
        w[ix] = X
        w[iu_prev] = np.vstack([u_prev, U])
        w[iu] = U
        w[ixi] = XI
        w[ize] = X[1:]
        return np.clip(w / prob.scale, self._lbw, self._ubw)

    def plan(self, x_measured: np.ndarray, s_m: float, mu_front: float,
             mu_rear: float, *, u_prev: np.ndarray | None = None) -> PlanResult:
        """Solve from the lookahead of the measured state at ``s_m``; update the plan."""
        x0, s0 = self.lookahead(x_measured, s_m, mu_front, mu_rear)
        return self.solve_from(x0, s0, mu_front, mu_rear, u_prev=u_prev)

    def solve_from(self, x0: np.ndarray, s0: float, mu_front: float, mu_rear: float, *,
                   u_prev: np.ndarray | None = None) -> PlanResult:
        """Solve the NMPC from a given initial state ``x0`` at ``s0`` (no lookahead)."""
        self.calls += 1
        if u_prev is None:
            u_prev = self._plan_inputs(np.array([s0]))[0]
        split = getattr(self.backend, "split", False)
        s_measured, out, P = s0, None, None
        if split and self._prepared_s0 is not None and \
                abs(self._prepared_s0 - s0) <= SPLIT_S_TOLERANCE_M:
            # real-time iteration, feedback phase: the QP prepared at the predicted s0 with
            # the measured state (the plan's nodes stay the prepared ones, ≤ 0.25 m off).
            # The plan is the prepared problem's: its nodes, track and μ̂ (one call old), with
            # the measured initial state and previous input
            P_fb = np.concatenate([x0, u_prev, self._prepared_p[NX + NU:]])
            out = self.backend.feedback(P_fb)
            if out is not None:
                s0, P = self._prepared_s0, P_fb
        self._prepared_s0 = self._prepared_p = None
        if P is None:
            P = fill_parameters(self.problem, x0=x0, u_prev=u_prev, s0=s0,
                                mu_front=mu_front, mu_rear=mu_rear, road=self.road,
                                margin_m=self.margin_m)
        self.last_parameters = P  #: the NLP's parameter vector of the latest call
        if out is None:
            w0 = self.warm_start(s0, x0, u_prev)
            lam_x, lam_g = self._lam if self._lam is not None else (None, None)
            out = self.backend.solve(w0, P, lam_x, lam_g)
        w, f, lam_x, lam_g, status, iters, elapsed = out
        if (status not in SUCCESS and self._plans
                and getattr(self.backend, "retry_from_reference", False)):
            # the SQP backends cannot start from a shifted plan whose integration fails: once
            # more from the reference (the plans stay in force for the commands)
            w0 = self.warm_start(s0, x0, u_prev, from_reference=True)
            w, f, lam_x, lam_g, status, iters2, elapsed2 = self.backend.solve(w0, P)
            iters, elapsed = iters + iters2, elapsed + elapsed2
        w = w * self.problem.scale
        ok = status in SUCCESS and bool(np.all(np.isfinite(w)))
        s_nodes = node_positions(s0, self.problem.steps)
        if ok:
            self._w, self._lam = w / self.problem.scale, (lam_x, lam_g)
            self.plan_s = s_nodes
            self.plan_x, self.plan_u = w[self._w_index[0]], w[self._w_index[2]]
            self._plans.appendleft((self.plan_s, self.plan_x, self.plan_u))
        else:
            self.failures += 1
            self._lam = None
        prep_s = 0.0
        if split and ok:
            f, prep_s = self._prepare_next(w / self.problem.scale, P, s_measured, mu_front,
                                           mu_rear)
        self._last_s0 = s_measured
        if self.plan_x is None:
            plan_s, plan_x = s_nodes, self.road.reference(s_nodes, *STATE_NAMES)
            plan_u = self.road.reference(s_nodes[:-1], *INPUT_NAMES)
        else:
            plan_s, plan_x, plan_u = self.plan_s, self.plan_x, self.plan_u
        return PlanResult(status, ok, iters, elapsed, f if ok else math.nan, s0, plan_s,
                          plan_x, plan_u, prep_s)

    def _prepare_next(self, w_scaled, P, s0, mu_front, mu_rear) -> tuple[float, float]:
        """Split RTI, after a successful call: the NLP's objective of the new plan, and the
        preparation phase for the next call at this call's ``s0`` (as given, not the
        prepared one) advanced by the last advance, from the new plan. Returns
        ``(objective, seconds)``."""
        start = time.perf_counter()
        f = self.backend.objective_at(w_scaled, P)
        advance = s0 - self._last_s0 if self._last_s0 is not None else math.nan
        if 0.0 < advance < MAX_PREDICTED_ADVANCE_M:
            s_next = s0 + advance
            x_next = self._plan_states(np.array([s_next]))[0]
            u_next = self._plan_inputs(np.array([s_next]))[0]
            P_next = fill_parameters(self.problem, x0=x_next, u_prev=u_next, s0=s_next,
                                     mu_front=mu_front, mu_rear=mu_rear, road=self.road,
                                     margin_m=self.margin_m)
            self.backend.prepare(self.warm_start(s_next, x_next, u_next), P_next)
            self._prepared_s0, self._prepared_p = s_next, P_next
        return f, time.perf_counter() - start
