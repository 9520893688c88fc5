"""SQP and real-time iteration on the condensed NMPC, HPIPM on the stages.

The NLP of :mod:`lapkit.nmpc.problem` (paper section III) keeps the SDIRK2 stage state ξ and
end state ζ as variables with equality path constraints; an OCP-structured QP solver wants
only states and controls. Each SQP iteration therefore *condenses* the integrator:

1. Newton on each stage's SDIRK2 equations (the transcription's residuals) gives
   ``ξ*(x_k, u_k)``, ``ζ*(x_k, u_k)`` — ``x_{k+1} = ζ*`` is the exact-integration prediction
   of multiple shooting;
2. one more Newton step with the Newton matrices frozen, ``ξ̂ = ξ* − M₁⁻¹ r₁(ξ*; x, u)``
   (``M₁ = I − γh ∂f/∂ξ`` evaluated and inverted numerically), has the value ξ* and by the
   implicit function theorem exactly the sensitivities ``∂ξ/∂(x, u)``; the same for ζ̂;
3. the cost (paper III-A: residuals² and the time term ``w_t Σ ds/ṡ``) and the path
   constraints are evaluated on ``ξ̂, ζ̂`` and linearised in the reduced variables
   ``z = [X_k, u_k, σ_k]`` only — per stage, one SX function mapped over the stages.

The QP Hessian is the exact reduced Hessian of the Lagrangian ``J + λᵀg + μᵀr`` (μ of the
SDIRK2 equations from stationarity in ξ, ζ; λ the previous QP's multipliers), each stage block
eigenvalue-clipped at ``HESSIAN_EPS`` (``HESSIAN_MODE = "gauss-newton"``: ``2JᵀJ + εI``). With
the linearised dynamics (``F − x_{k+1}``, the ``−I`` form HPIPM expects) and path
constraints it goes to ``casadi.conic("hpipm")`` with ``N, nx, nu, ng`` given explicitly.

* ``method="sqp"`` iterates to a KKT point of the NLP, globalised by a backtracking line search
  on the ℓ1 merit ``J + ν‖c‖₁`` (ν above the QP's largest multiplier); a failed QP is retried
  with a larger Levenberg term.
* ``method="rti"`` takes one step per call from the shifted previous solution (in full when
  small, else under the line search and iterated on); the first call and every call after a
  failure are solved to convergence instead.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from lapkit.model import IX, NU, NX
from lapkit.nmpc.buffered import BufferedFunction
from lapkit.nmpc.problem import NS, NmpcProblem
from lapkit.nmpc.settings import SolverConfig
from lapkit.nmpc.stage_newton import (
    NEWTON_ACCEPT,
    NEWTON_MAX_CALLS,
    NEWTON_TOL,
    StageNewton,
)
from lapkit.ocp.transcription import GAMMA, sdirk2_residuals

#: previous inputs in the QP's stage state: the steering and drive-torque rates, the only
#: ones a stage uses (the δ̈, τ̈ costs and the δ̈ bound). The NLP's stage state carries all
#: four; the previous brake rates are used by nothing, and two fewer states make HPIPM's
#: Riccati recursion and the stage functions ~25 % cheaper.
N_PREV = 2
NXQ = NX + N_PREV  #: the QP's stage state
HESSIAN_EPS = 1e-4  #: Levenberg term on the scaled variables
HESSIAN_EPS_RETRY = (1e-2, 1.0)  #: larger Levenberg terms for a QP that failed
X0_BOX = 1e-9
#: largest violation of the linearised constraints (scaled) of an unconverged HPIPM step
#: that is still taken
QP_ACCEPT_VIOLATION = 1e-6
ARMIJO = 1e-4
BACKTRACK = 0.5
MIN_STEP = 1e-3
#: converged when the predicted decrease |∇Jᵀd| is below ``tol · 1e-2 · |J|`` and the
#: constraints are satisfied to ``CONSTRAINT_TOL`` (scaled)
CONSTRAINT_TOL = 1e-7
#: RTI: a step larger than this (scaled, ∞-norm) or a damped one is followed by more
#: iterations in the same call (up to ``max_iter``)
RTI_STEP = 0.5
#: split RTI: the largest feedback step (scaled, ∞-norm) taken as it is; a larger one gets a
#: fresh linearisation and the line search. Full lap, model plant (session 3): 0.5 → lap
#: 91.51 s, p90 15.6 ms; 2.0 → 91.62 s (converged SQP 91.55 s), 93 % of the calls answered by
#: the feedback, p90 6.5 ms; no limit → 91.90 s and 4 failures instead of 1
FEEDBACK_STEP = 2.0
#: "exact" (reduced Hessian of the Lagrangian, blocks eigenvalue-clipped) or "gauss-newton"
HESSIAN_MODE = "exact"


@dataclass
class Profile:
    """Wall time spent per part of the solves since construction (seconds), and counts."""

    newton_s: float = 0.0
    linearise_s: float = 0.0
    qp_s: float = 0.0
    merit_s: float = 0.0
    prepare_s: float = 0.0  #: the RTI's preparation phase (linearise_s counts it too)
    total_s: float = 0.0
    calls: int = 0
    iterations: int = 0
    qp_calls: int = 0
    qp_retries: int = 0
    backtracks: int = 0
    full_solves: int = 0
    rollouts: int = 0
    feedbacks: int = 0  #: calls answered by the feedback phase alone
    qp_iterations: list = field(default_factory=list)

    def as_dict(self) -> dict:
        parts = self.newton_s + self.linearise_s + self.qp_s + self.merit_s
        return {"newton_s": self.newton_s, "linearise_s": self.linearise_s, "qp_s": self.qp_s,
                # the preparation phase runs outside the timed calls (its Newton and
                # linearisation are in newton_s and linearise_s)
                "merit_s": self.merit_s, "other_s": self.total_s + self.prepare_s - parts,
                "total_s": self.total_s, "calls": self.calls, "iterations": self.iterations,
                "qp_calls": self.qp_calls, "qp_retries": self.qp_retries,
                "backtracks": self.backtracks, "full_solves": self.full_solves,
                "rollouts": self.rollouts, "feedbacks": self.feedbacks,
                "prepare_s": self.prepare_s,
                "median_qp_iterations": float(np.median(self.qp_iterations))
                if self.qp_iterations else None}


class RealTimeIteration:
    """Backend with the ``solve`` signature of the interior-point backends."""

    def __init__(self, problem: NmpcProblem, config: SolverConfig) -> None:
        self.problem = problem
        self.config = config
        self.rti = config.method == "rti"
        self.max_iter = config.max_iter
        self.tol = config.tol
        self.qp_accepted_unconverged = 0
        self.profile = Profile()
        self.hessian_mode = HESSIAN_MODE
        self._needs_full = True  # RTI: converge the first call and after any failure
        #: Nmpc retries a failed solve once from the reference (controller.Nmpc.solve_from)
        self.retry_from_reference = True
        self._lam: np.ndarray | None = None  # multipliers of the last converged solve
        #: RTI: split into preparation and feedback phases (Nmpc drives them)
        self.split = self.rti and config.split
        self._prepared: dict | None = None
        self._build()

    # -- symbolic construction -----------------------------------------------------------------
    def _build(self) -> None:
        prob, lay = self.problem, self.problem.layout
        n = lay.n
        self.nv = [NU + NS] * (n - 1) + [NU + 2 * NS]
        self.block_sizes = [NXQ + self.nv[k] for k in range(n)] + [NXQ]
        offsets, pos = [], 0
        for b in self.block_sizes:
            offsets.append(pos)
            pos += b
        self.offsets, self.nred = offsets, pos
        self.scale_X = np.concatenate([prob_scale(prob, "x"), prob_scale(prob, "u")[:N_PREV]])
        self.stage_newton = StageNewton(prob, compiled=self.config.compiled)
        self.newton = self.stage_newton.newton
        regular, terminal = self._build_stage(False), self._build_stage(True)
        self.ng = [regular["ng"]] * (n - 1) + [terminal["ng"]]
        lin_r, lin_t = regular["lin"].map(n - 1), terminal["lin"]
        ev_r, ev_t = regular["eval"].map(n - 1), terminal["eval"]
        if self.config.compiled:
            from lapkit.codegen import CFLAGS, compiled_function

            # -O2 -march=native: the stage linearisation runs 1.9× faster than at -O1
            # (0.57 against 1.08 ms, measured) for ~10 s more compile time, once
            lin_r = compiled_function(lin_r, "lapkit_rti_stage", flags=CFLAGS)
            lin_t = compiled_function(lin_t, "lapkit_rti_stage_terminal", flags=CFLAGS)
            ev_r = compiled_function(ev_r, "lapkit_rti_eval", flags=CFLAGS)
            ev_t = compiled_function(ev_t, "lapkit_rti_eval_terminal", flags=CFLAGS)
        # called on numpy memory (lapkit.nmpc.buffered): no DM conversion per argument
        self._lin = (BufferedFunction(lin_r), BufferedFunction(lin_t))
        self._ev = (BufferedFunction(ev_r), BufferedFunction(ev_t))
        # bounds of G (per stage: dynamics, then path) and the sparsity of A and H
        lbg, ubg = [], []
        for k in range(n):
            lb, ub = np.r_[np.full(8, -np.inf), -1.0], np.r_[np.zeros(8), 1.0]
            if k == 0:  # node 0 is the given lookahead state: its hard rows are free
                lb[6:8], ub[6:8] = -np.inf, np.inf
            if k == n - 1:
                lb, ub = np.r_[lb, np.full(8, -np.inf)], np.r_[ub, np.zeros(8)]
            lbg += [np.zeros(NXQ), lb]
            ubg += [np.zeros(NXQ), ub]
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        rows, cols, row0 = [], [], 0
        self._g_rows = []
        for k in range(n):
            o, b, ng = offsets[k], self.block_sizes[k], self.ng[k]
            r_dyn = row0 + np.arange(NXQ)
            r_path = row0 + NXQ + np.arange(ng)
            self._g_rows.append((r_dyn, r_path))
            # dF (row-major), −I on X_{k+1}, dpath (row-major): the order of _a_values
            rows += [np.repeat(r_dyn, b), r_dyn, np.repeat(r_path, b)]
            cols += [np.tile(o + np.arange(b), NXQ), offsets[k + 1] + np.arange(NXQ),
                     np.tile(o + np.arange(b), ng)]
            row0 += NXQ + ng
        self.n_g = row0
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        self.a_sparsity, mapping = ca.Sparsity.triplet(self.n_g, self.nred, rows.tolist(),
                                                       cols.tolist(), False)
        # A's nonzeros from the stage Jacobians: the triplet order (per stage: dF row-major,
        # −I, dpath row-major) permuted to the sparsity's order
        self._a_map = np.asarray(mapping, dtype=np.intp)
        self._a_rows, self._a_cols = (np.asarray(v, dtype=np.intp)
                                      for v in self.a_sparsity.get_triplet())
        self.h_sparsity = ca.diagcat(*[ca.Sparsity.dense(b, b) for b in self.block_sizes])
        nx_list = [NXQ] * (n + 1)
        nu_list = [*self.nv, 0]
        qp_dims = {"N": n, "nx": nx_list, "nu": nu_list, "ng": [*self.ng, 0],
                   # the variables are scaled to O(1): a ±1e3 box is inactive and conditions
                   # HPIPM's interior point far better than ±1e8
                   "inf": 1e3, "print_time": False, "error_on_fail": False}
        self.qp = ca.conic("rti_qp", "hpipm", {"h": self.h_sparsity, "a": self.a_sparsity},
                           {**qp_dims, "hpipm": {"iter_max": 60, "mode": "speed",
                                                 "res_g_max": 1e-9, "res_b_max": 1e-9,
                                                 "res_d_max": 1e-8, "res_m_max": 1e-8}})
        #: the RTI's single step: a QP solved to 1e-6 (scaled) is as good a step (10 instead
        #: of 13 HPIPM iterations, measured). HPIPM's "speed_abs" mode would save one more
        #: but made the RTI take twice the SQP steps and backtracks
        self.qp_rti = ca.conic("rti_qp_fast", "hpipm",
                               {"h": self.h_sparsity, "a": self.a_sparsity},
                               {**qp_dims, "hpipm": {"iter_max": 60, "mode": "speed",
                                                     "res_g_max": 1e-6, "res_b_max": 1e-6,
                                                     "res_d_max": 1e-6, "res_m_max": 1e-6}})
        h_rows, h_cols = (np.asarray(v) for v in self.h_sparsity.get_triplet())
        self._h_diag = np.flatnonzero(h_rows == h_cols)  #: the diagonal among H's nonzeros
        self._qp_buf = {False: BufferedFunction(self.qp, fresh_memory=True),
                        True: BufferedFunction(self.qp_rti, fresh_memory=True)}
        self._qp_in = {name: i for i, name in enumerate(self.qp.name_in())}
        self._qp_out = {name: i for i, name in enumerate(self.qp.name_out())}
        self._h_last = (HESSIAN_EPS * np.eye(NXQ)).ravel()
        self._build_maps()

    def _build_stage(self, terminal: bool) -> dict:
        """The linearisation of one stage in its own variables ``v_k = [X_k, V_k]``.

        Inputs ``(v, ξ, ζ, M₁⁻¹, M₂⁻¹, λ_dyn, λ_path, P_global, p_node, p_stage, p_next,
        h)``; outputs the scaled dynamics prediction ``F = [ζ̂, u]/scale`` and its Jacobian,
        the path rows and their Jacobian, the stage cost and its gradient, the exact reduced
        Hessian of the stage Lagrangian and the Gauss–Newton Hessian of its least squares.
        """
        from lapkit.nmpc.problem import GLOBAL_P, NODE_P, STAGE_P

        prob = self.problem
        model, veh = prob.model, prob.vehicle
        nvk = NU + (2 if terminal else 1) * NS
        b = NXQ + nvk
        v = ca.SX.sym("v", b)
        xi, ze = ca.SX.sym("xi", NX), ca.SX.sym("ze", NX)
        mi1, mi2 = ca.SX.sym("mi1", NX, NX), ca.SX.sym("mi2", NX, NX)
        Pg = ca.SX.sym("Pg", GLOBAL_P)  # the global block: node_terms/_model_p index only it
        w8 = prob.weights(Pg)  # the settings are parameters (one build serves them all)
        pk, pst, pn = ca.SX.sym("pk", NODE_P), ca.SX.sym("pst", STAGE_P), ca.SX.sym("pn", NODE_P)
        h = ca.SX.sym("h")
        su, ss = ca.DM(prob_scale(prob, "u")), ca.DM(prob_scale(prob, "sigma"))
        Xs = v[:NXQ] * ca.DM(self.scale_X)
        xk, uprev = Xs[:NX], Xs[NX:]
        uk = v[NXQ:NXQ + NU] * su
        sig = v[NXQ + NU:NXQ + NU + NS] * ss
        ps, pe = prob._model_p(Pg, pst[0:4], pst[4]), prob._model_p(Pg, pn[0:4], pn[4])
        fs = model.spatial_derivative

        def sdirk(xi_k, ze_k):
            res = sdirk2_residuals(fs, xk, xi_k, ze_k, uk, ps, pe, h)
            return res[:NX], res[NX:]

        def terms(xi_k, ze_k):
            path, res, mp_node = prob.node_terms(xk, sig, pk, Pg, w8)
            accel = (uk[:N_PREV] - uprev) * model.progress_rate(xk, mp_node) / h
            sh = ca.sqrt(h)
            residuals = [sh * res, sh * w8["sqrt_steer_accel"] * accel[0],
                         sh * w8["sqrt_drive_torque_accel"] * accel[1],
                         sh * w8["sqrt_brake_rate"] * (uk[2] - pst[5]),
                         sh * w8["sqrt_brake_rate"] * (uk[3] - pst[6])]
            time_term = w8["time"] * h * ((1.0 - GAMMA) / model.progress_rate(xi_k, ps)
                                          + GAMMA / model.progress_rate(ze_k, pe))
            rows = [path, accel[0] / veh.steering.max_accel_radps2]
            if terminal:
                sig_n = v[NXQ + NU + NS:NXQ + NU + 2 * NS] * ss
                path_n, res_n, mp_n = prob.node_terms(ze_k, sig_n, pn, Pg, w8)
                xdot = model.time_derivative(ze_k, uk, mp_n)
                residuals += [sh * res_n,
                              sh * w8["sqrt_terminal_sideslip"] * (
                                  xdot[IX["sideslip_rad"]]
                                  + w8["k_sideslip_1ps"] * ze_k[IX["sideslip_rad"]]),
                              sh * w8["sqrt_terminal_error"] * (
                                  xdot[IX["e_m"]] + w8["k_error_1ps"] * ze_k[IX["e_m"]])]
                rows.append(path_n)
            R = ca.vertcat(*residuals)
            F = ca.vertcat(ze_k, uk[:N_PREV]) / ca.DM(self.scale_X)
            return R, ca.sumsqr(R) + time_term, F, ca.vertcat(*rows)

        # condensed: one Newton step with frozen matrices has ξ*'s value and sensitivities
        r1, _ = sdirk(xi, ze)
        xi_hat = xi - ca.mtimes(mi1, r1)
        _, r2 = sdirk(xi_hat, ze)
        ze_hat = ze - ca.mtimes(mi2, r2)
        R, J, F, path = terms(xi_hat, ze_hat)
        ng = path.shape[0]
        lam_f, lam_p = ca.SX.sym("lam_f", NXQ), ca.SX.sym("lam_p", ng)
        # exact reduced Hessian: L = J + λᵀ[F; path] + μᵀ r in (v, ξ, ζ) with μ from
        # stationarity in (ξ, ζ): [M₁ 0; −cI M₂]ᵀ μ = −∇_{ξζ}(J + λᵀg), c = (1−γ)/γ, and
        # H = Sᵀ ∇²L S, S = [I; ∂(ξ̂, ζ̂)/∂v]
        _, Jf, Ff, pathf = terms(xi, ze)
        lag = Jf + ca.dot(lam_f, Ff) + ca.dot(lam_p, pathf)
        g_xi, g_ze = ca.gradient(lag, xi), ca.gradient(lag, ze)
        mu2 = -ca.mtimes(mi2.T, g_ze)
        mu1 = ca.mtimes(mi1.T, (1.0 - GAMMA) / GAMMA * mu2 - g_xi)
        mu_sym = ca.SX.sym("mu", 2 * NX)
        r1f, r2f = sdirk(xi, ze)
        W = ca.hessian(lag + ca.dot(mu_sym, ca.vertcat(r1f, r2f)), ca.vertcat(v, xi, ze))[0]
        W = ca.substitute(W, mu_sym, ca.vertcat(mu1, mu2))
        S = ca.vertcat(ca.SX.eye(b), ca.jacobian(ca.vertcat(xi_hat, ze_hat), v))
        H = ca.mtimes([S.T, W, S])
        Jr = ca.jacobian(R, v)
        Hgn = 2.0 * ca.mtimes(Jr.T, Jr)
        grad = 2.0 * ca.mtimes(Jr.T, R) + ca.gradient(J - ca.sumsqr(R), v)
        ins = [v, xi, ze, mi1, mi2, lam_f, lam_p, Pg, pk, pst, pn, h]
        if self.hessian_mode == "gauss-newton":
            H = Hgn + HESSIAN_EPS * ca.DM.eye(b)
        suffix = ("_terminal" if terminal else "") + ("_gn" if self.hessian_mode != "exact"
                                                      else "")
        lin = ca.Function("rti_stage" + suffix, ins,
                          [F, ca.densify(ca.jacobian(F, v)), path,
                           ca.densify(ca.jacobian(path, v)), J, grad, ca.densify(H)])
        ev = ca.Function("rti_eval" + ("_terminal" if terminal else ""),
                         [v, xi, ze, Pg, pk, pst, pn, h], [Jf, Ff, pathf])
        return {"lin": lin, "eval": ev, "ng": ng}

    def _build_maps(self) -> None:
        """Index maps between the NLP's ``w`` (scaled) and the reduced variables."""
        lay = self.problem.layout
        n = lay.n
        idx_w = np.empty(self.nred, dtype=int)
        for k in range(n + 1):
            o = self.offsets[k]
            idx_w[o:o + NX] = np.arange(lay.x(k).start, lay.x(k).stop)
            idx_w[o + NX:o + NXQ] = lay.u_prev(k).start + np.arange(N_PREV)
            if k < n:
                o2 = o + NXQ
                idx_w[o2:o2 + NU] = np.arange(lay.u(k).start, lay.u(k).stop)
                idx_w[o2 + NU:o2 + NU + NS] = np.arange(lay.sigma(k).start, lay.sigma(k).stop)
                if k == n - 1:
                    idx_w[o2 + NU + NS:o2 + NU + 2 * NS] = np.arange(lay.sigma(n).start,
                                                                     lay.sigma(n).stop)
        self.idx_w = idx_w
        nlp = self.problem.nlp
        self.lbd, self.ubd = nlp["lbw"][idx_w].copy(), nlp["ubw"][idx_w].copy()
        self._x_idx = np.concatenate([np.arange(self.offsets[k], self.offsets[k] + NX)
                                      for k in range(n)])
        self._u_idx = np.concatenate([np.arange(self.offsets[k] + NXQ,
                                                self.offsets[k] + NXQ + NU) for k in range(n)])
        from lapkit.nmpc.problem import GLOBAL_P

        def columns(block) -> np.ndarray:  # (block size, n) positions in P
            return np.column_stack([np.arange(block(k).start, block(k).stop)
                                    for k in range(n)])

        #: positions in P of every stage's global, node, stage and next-node blocks
        self._p_index = (np.tile(np.arange(GLOBAL_P)[:, None], (1, n)), columns(lay.node_p),
                         columns(lay.stage_p), columns(lambda k: lay.node_p(k + 1)))
        #: positions in w (scaled) of every stage's ξ_k, ζ_k, (NX, n)
        self._xi_w, self._ze_w = (self.stage_newton.w_index[p] for p in ("xi", "zeta"))
        #: u_{k−1}'s brake rates (not in the QP) and the u_{k−1} they follow, k = 1 … n
        self._brake_prev = (
            np.concatenate([np.arange(lay.u_prev(k).start + N_PREV, lay.u_prev(k).stop)
                            for k in range(1, n + 1)]),
            np.concatenate([np.arange(lay.u(k - 1).start + N_PREV, lay.u(k - 1).stop)
                            for k in range(1, n + 1)]))
        self._x_scale_n = np.tile(self.scale_X[:NX], n)
        self._u_scale_n = np.tile(prob_scale(self.problem, "u"), n)
        #: the dynamics and path rows of every stage in G (λ of the QP)
        self._lam_f_idx = np.column_stack([r[0] for r in self._g_rows])
        self._lam_p_idx = np.column_stack([self._g_rows[k][1] for k in range(n - 1)])
        self._g_order = np.concatenate([np.concatenate(r) for r in self._g_rows])
        self._xnext_idx = np.concatenate([np.arange(self.offsets[k + 1],
                                                    self.offsets[k + 1] + NXQ)
                                          for k in range(n)]).reshape(n, NXQ)

    def _stage_params(self, P):
        """Per-stage parameter blocks: for the Newton map (model parameters at the stage and
        end points) and for the stage functions (global, node, stage, next-node blocks)."""
        P = np.asarray(P, dtype=float)
        ps, pe, hs = self.stage_newton.parameters(P)
        ig, ik, ist, inx = self._p_index
        return {"newton": (ps, pe, hs), "stage": (P[ig], P[ik], P[ist], P[inx], hs)}

    def _stage_vars(self, z):
        n, b = self.problem.layout.n, self.block_sizes[0]
        o = self.offsets[n - 1]
        return (z[:o].reshape(n - 1, b).T, z[o:o + self.block_sizes[n - 1]])

    def _assemble_g(self, z, F, path_r, path_t):
        """``G`` per stage: ``[F_k − X_{k+1}, path_k]`` (scaled); ``F`` (NXQ, n), the path
        rows of the regular stages (ng, n − 1) and of the terminal one."""
        G = np.empty(self.n_g)
        G[self._lam_f_idx] = F - z[self._xnext_idx].T
        G[self._lam_p_idx] = path_r
        G[self._g_rows[-1][1]] = path_t
        return G

    def _linearise(self, z, xi, ze, mi1, mi2, lam, stage_p):
        """QP data at ``z``: gradient, the nonzeros of the constraint Jacobian ``A``, ``G``,
        cost, the nonzeros of the Hessian (``None`` where any of them is not finite)."""
        n = self.problem.layout.n
        pg, pk, pst, pn, hs = stage_p["stage"]
        vr, vt = self._stage_vars(z)
        lam_f = lam[self._lam_f_idx]
        lam_p_r = lam[self._lam_p_idx]
        lam_p_t = lam[self._g_rows[n - 1][1]]
        m = n - 1
        cut = m * NX
        out_r = self._lin[0](vr, xi[:, :m], ze[:, :m], mi1[:, :cut], mi2[:, :cut],
                             lam_f[:, :m], lam_p_r, pg[:, :m], pk[:, :m], pst[:, :m],
                             pn[:, :m], hs[:, :m])
        out_t = self._lin[1](vt, xi[:, m], ze[:, m], mi1[:, cut:], mi2[:, cut:], lam_f[:, m],
                             lam_p_t, pg[:, m], pk[:, m], pst[:, m], pn[:, m], hs[0, m])
        # the outputs are column-major nonzeros (lapkit.nmpc.buffered)
        Fr, dFr, pr, dpr, Jr, gr, Hr = out_r
        Ft, dFt, pt, dpt, Jt, gt, Ht = out_t
        br, bt = self.block_sizes[0], self.block_sizes[n - 1]
        ngr, ngt = self.ng[0], self.ng[n - 1]
        f = float(np.sum(Jr) + np.sum(Jt))
        grad = np.concatenate([gr, gt, np.zeros(NXQ)])  # (b, m) column-major = stage order
        F = np.column_stack([Fr.reshape(NXQ, m, order="F"), Ft])
        G = self._assemble_g(z, F, pr.reshape(ngr, m, order="F"), pt)
        if not (np.all(np.isfinite(Hr)) and np.all(np.isfinite(Ht)) and np.isfinite(f)
                and np.all(np.isfinite(grad)) and np.all(np.isfinite(G))):
            return None  # a derivative overflowed at this point: the caller reports it
        # A: per stage dF row-major, −I, dpath row-major (the triplet order), permuted
        dF_k = _blocks(dFr, NXQ, m, br).reshape(m, -1)
        dp_k = _blocks(dpr, ngr, m, br).reshape(m, -1)
        minus = np.full((m, NXQ), -1.0)
        vals = np.concatenate([np.concatenate([dF_k, minus, dp_k], axis=1).ravel(),
                               dFt.reshape(NXQ, bt, order="F").ravel(), minus[0],
                               dpt.reshape(ngt, bt, order="F").ravel()])
        A = vals[self._a_map]
        Hr = _blocks(Hr, br, m, br)
        Ht = Ht.reshape(bt, bt, order="F")
        if self.hessian_mode == "gauss-newton":
            Br, Bt = Hr, Ht
        else:
            Br = _clip(Hr)
            Bt = _clip(Ht[None])[0]
        H = np.concatenate([Br.transpose(0, 2, 1).ravel(), Bt.T.ravel(), self._h_last])
        return grad, A, G, f, H

    def _evaluate(self, z, xi, ze, stage_p):
        """Cost and ``G`` at ``z`` with the converged stage states (the merit function)."""
        n = self.problem.layout.n
        m = n - 1
        pg, pk, pst, pn, hs = stage_p["stage"]
        vr, vt = self._stage_vars(z)
        Jr, Fr, pr = self._ev[0](vr, xi[:, :m], ze[:, :m], pg[:, :m], pk[:, :m], pst[:, :m],
                                 pn[:, :m], hs[:, :m])
        Jt, Ft, pt = self._ev[1](vt, xi[:, m], ze[:, m], pg[:, m], pk[:, m], pst[:, m],
                                 pn[:, m], hs[0, m])
        F = np.column_stack([Fr.reshape(NXQ, m, order="F"), Ft])
        G = self._assemble_g(z, F, pr.reshape(self.ng[0], m, order="F"), pt)
        return float(np.sum(Jr) + np.sum(Jt)), G

    def _newton(self, z, xi, ze, stage_p, inverses: bool = True, tol: float = NEWTON_TOL):
        """Converged SDIRK2 stage and end states at ``z`` and the inverse Newton matrices
        (``None`` without ``inverses``)."""
        t0 = time.perf_counter()
        lay = self.problem.layout
        n = lay.n
        xs = (z[self._x_idx] * self._x_scale_n).reshape(n, NX).T
        us = (z[self._u_idx] * self._u_scale_n).reshape(n, NU).T
        xi, ze, m1, m2, res = self.stage_newton.solve(xs, us, xi, ze, *stage_p, tol=tol)
        self.last_newton_residuals = res
        res = float(np.max(res)) if np.all(np.isfinite(res)) else np.inf
        if not inverses:
            self.profile.newton_s += time.perf_counter() - t0
            return xi, ze, None, None, res
        m1 = m1.reshape(NX, n, NX).transpose(1, 0, 2)
        m2 = m2.reshape(NX, n, NX).transpose(1, 0, 2)
        with np.errstate(all="ignore"):
            try:
                mi1 = np.linalg.inv(m1).transpose(1, 0, 2).reshape(NX, n * NX)
                mi2 = np.linalg.inv(m2).transpose(1, 0, 2).reshape(NX, n * NX)
            except np.linalg.LinAlgError:
                mi1 = mi2 = np.full((NX, n * NX), np.nan)
        self.profile.newton_s += time.perf_counter() - t0
        return xi, ze, mi1, mi2, res

    def _rollout(self, z, xi, ze, stage_p):
        """From the first stage whose Newton failed: zero rates, each stage state and the
        next node from one SDIRK2 step (Newton from ``x_k``) of the previous node."""
        res = getattr(self, "last_newton_residuals", None)
        n = self.problem.layout.n
        bad = np.flatnonzero(~(np.asarray(res) < NEWTON_ACCEPT)) if res is not None else []
        if len(bad) == 0:
            return z, xi, ze
        z, xi, ze = z.copy(), xi.copy(), ze.copy()
        ps, pe, hs = stage_p["newton"]
        sx = self.scale_X[:NX]
        for k in range(int(bad[0]), n):
            o = self.offsets[k]
            z[o + NXQ:o + NXQ + NU] = 0.0
            xk = z[o:o + NX] * sx
            a, b_ = xk, xk
            for _ in range(NEWTON_MAX_CALLS):
                a, b_, _, _, r = self.newton(xk, np.zeros(NU), a, b_, ps[:, k], pe[:, k],
                                             hs[0, k])
                if float(r) < NEWTON_TOL:
                    break
            xi[:, k], ze[:, k] = np.asarray(a).ravel(), np.asarray(b_).ravel()
            o1 = self.offsets[k + 1]
            z[o1:o1 + NX] = ze[:, k] / sx
            z[o1 + NX:o1 + NXQ] = 0.0
        return np.clip(z, self.lbd, self.ubd), xi, ze

    def _violation_of(self, G) -> float:
        """ℓ1 norm of the constraint violation (scaled rows)."""
        with np.errstate(invalid="ignore"):
            return float(np.sum(np.maximum(self.lbg - G, 0.0) + np.maximum(G - self.ubg, 0.0)))

    def _merit_point(self, z, xi, ze, stage_p, evaluate: bool = True,
                     inverses: bool = True, tol: float = NEWTON_TOL):
        """Converged stage states at ``z`` and, with ``evaluate``, the cost and ``G`` there
        (``None`` where the SDIRK2 equations cannot be solved or a value is not finite)."""
        xi, ze, mi1, mi2, res = self._newton(z, xi, ze, stage_p["newton"], inverses, tol)
        t0 = time.perf_counter()
        if not res < NEWTON_ACCEPT:
            return None
        if not evaluate:  # the linearisation that follows computes them anyway
            return xi, ze, mi1, mi2, np.nan, None
        f, G = self._evaluate(z, xi, ze, stage_p)
        self.profile.merit_s += time.perf_counter() - t0
        if not (np.isfinite(f) and np.all(np.isfinite(G))):
            return None
        return xi, ze, mi1, mi2, f, G

    def _qp(self, H, grad, A, lba, uba, lbx, ubx, fast: bool = False):
        """HPIPM on the QP (``fast``: the RTI's looser solver; ``H``, ``A``: nonzeros); a
        failure is retried with a larger Levenberg term. Returns ``(dz, lam_a, iterations)``
        or ``None``."""
        t0 = time.perf_counter()
        out = None
        buf = self._qp_buf[fast]
        ix, ox = self._qp_in, self._qp_out
        for name, value in (("g", grad), ("a", A), ("lba", lba), ("uba", uba), ("lbx", lbx),
                            ("ubx", ubx)):
            buf.set(ix[name], value)
        for eps in (0.0, *HESSIAN_EPS_RETRY):
            h = H
            if eps != 0.0:
                h = H.copy()
                h[self._h_diag] += eps
            buf.set(ix["h"], h)
            res = buf.evaluate()
            stats = buf.stats()
            self.profile.qp_calls += 1
            dz = res[ox["x"]].copy()
            it = int(stats.get("iter_count", 0) or 0)
            self.profile.qp_iterations.append(it)
            ok = bool(stats.get("success", False)) and np.all(np.isfinite(dz))
            if not ok and np.all(np.isfinite(dz)):
                # HPIPM stops on MAX_ITER/MIN_STEP close to the solution more often than
                # not: accept its step when it satisfies the linearised constraints
                ok = self._qp_violation(A, dz, lba, uba, lbx, ubx) < QP_ACCEPT_VIOLATION
                if ok:
                    self.qp_accepted_unconverged += 1
            if ok:
                out = dz, res[ox["lam_a"]].copy(), it
                break
            self.profile.qp_retries += 1
        self.profile.qp_s += time.perf_counter() - t0
        return out

    def _qp_violation(self, A, dz, lba, uba, lbx, ubx) -> float:
        ad = np.bincount(self._a_rows, weights=A * dz[self._a_cols], minlength=self.n_g)
        with np.errstate(invalid="ignore"):
            return float(max(np.max(np.maximum(lba - ad, 0) + np.maximum(ad - uba, 0)),
                             np.max(np.maximum(lbx - dz, 0) + np.maximum(dz - ubx, 0))))

    # -- one call ---------------------------------------------------------------------------
    def solve(self, w0, P, lam_x0=None, lam_g0=None):
        """``(w, f, lam_x, lam_g, status, iterations, elapsed)`` like the NLP backends (the
        multipliers are not returned: the SQP keeps its own)."""
        start = time.perf_counter()
        prof = self.profile
        prof.calls += 1
        full = not self.rti or self._needs_full
        if self.rti and full:
            prof.full_solves += 1
        w, f, status, iterations = self._sqp(np.array(w0, dtype=float), P, self.max_iter,
                                             rti=self.rti and not full)
        if self.rti:
            self._needs_full = status != "Solve_Succeeded"
        elapsed = time.perf_counter() - start
        prof.total_s += elapsed
        return w, f, None, None, status, iterations, elapsed

    def _start(self, w, P, inverses: bool = True, tol: float = NEWTON_TOL):
        """The reduced variables of ``w`` with ``X_0`` on the parameters' initial state, the
        converged stage states and the variable bounds: ``(z, xi, ze, mi1, mi2, stage_p,
        lbd, ubd)``, or a failure status when the SDIRK2 equations cannot be solved."""
        prob = self.problem
        n = prob.layout.n
        scale = prob.scale
        z = w[self.idx_w]
        lbd, ubd, x0_scaled = self._bounds_with_x0(P)
        z[:NXQ] = x0_scaled
        xi, ze = w[self._xi_w] * scale[self._xi_w], w[self._ze_w] * scale[self._ze_w]
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(xi)) and np.all(np.isfinite(ze))):
            return "NaN_Detected"
        stage_p = self._stage_params(P)
        point = self._merit_point(z, xi, ze, stage_p, evaluate=False, inverses=inverses,
                                  tol=tol)
        if point is None:
            # the SDIRK2 equations of some stage have no solution near the warm start (a
            # shifted plan's tail can be far off): roll the horizon out from the first such
            # stage with the rates held at zero, then try again
            z, xi, ze = self._rollout(z, xi, ze, stage_p)
            point = self._merit_point(z, xi, ze, stage_p, evaluate=False,
                                      inverses=inverses, tol=tol)
            self.profile.rollouts += 1
        if point is None:
            return "NaN_Detected"
        xi, ze, mi1, mi2, _, _ = point
        # X_N enters only the last dynamics row: put it on the integrated end state (a
        # shifted warm start has the reference there)
        oN, oL = self.offsets[n], self.offsets[n - 1]
        z[oN:oN + NX] = ze[:, n - 1] / self.scale_X[:NX]
        z[oN + NX:oN + NXQ] = z[oL + NXQ:oL + NXQ + N_PREV] * \
            prob_scale(prob, "u")[:N_PREV] / self.scale_X[NX:]
        return z, xi, ze, mi1, mi2, stage_p, lbd, ubd

    def _x0_scaled(self, P) -> np.ndarray:
        """``X_0`` of the QP (scaled): the initial state and the previous rates of ``P``."""
        return np.concatenate([P[:NX], P[NX:NX + N_PREV]]) / self.scale_X

    def _bounds_with_x0(self, P):
        """The variable bounds with ``X_0`` fixed by the parameters (the NLP's equality, here
        a box), and ``X_0`` itself (scaled): ``(lbd, ubd, x0_scaled)``."""
        lbd, ubd = self.lbd.copy(), self.ubd.copy()
        x0_scaled = self._x0_scaled(P)
        # an interior point cannot sit on lb = ub: a ±1e-9 (scaled) box keeps HPIPM's
        # complementarity well conditioned and fixes X_0 to far below the NLP tolerance
        lbd[:NXQ], ubd[:NXQ] = x0_scaled - X0_BOX, x0_scaled + X0_BOX
        return lbd, ubd, x0_scaled

    def _to_w(self, w, z, xi, ze, P):
        """The NLP's ``w`` (scaled) of the reduced variables and the stage states; the
        previous brake rates, not in the QP, follow ``u_{k−1}`` (and ``P`` at node 0)."""
        lay, scale = self.problem.layout, self.problem.scale
        w = w.copy()
        w[self.idx_w] = z
        w[self._xi_w] = xi / scale[self._xi_w]
        w[self._ze_w] = ze / scale[self._ze_w]
        first = lay.u_prev(0).start + N_PREV
        w[first:lay.u_prev(0).stop] = P[NX + N_PREV:NX + NU] / scale[first:lay.u_prev(0).stop]
        dst, src = self._brake_prev
        w[dst] = w[src]
        return w

    # -- the real-time iteration's two phases (Diehl et al.'s preparation and feedback) ---------
    def prepare(self, w0, P) -> float:
        """Preparation phase: everything of the next RTI step that does not need the next
        measurement — the stage Newton and the linearisation at the predicted warm start
        ``w0`` with the parameters ``P`` of the predicted next call. Returns the seconds it
        took; :meth:`feedback` then only solves the QP."""
        t0 = time.perf_counter()
        self._prepared = None
        start = self._start(np.array(w0, dtype=float), P)
        lin = None
        if not isinstance(start, str):
            z, xi, ze, mi1, mi2, stage_p, _, _ = start
            lam = self._lam if self._lam is not None else np.zeros(len(self.lbg))
            t1 = time.perf_counter()
            lin = self._linearise(z, xi, ze, mi1, mi2, lam, stage_p)
            self.profile.linearise_s += time.perf_counter() - t1
        if lin is not None:
            grad, A, G, _, H = lin
            self._prepared = {"w": np.array(w0, dtype=float), "z": z, "xi": xi, "ze": ze,
                              "grad": grad, "A": A, "G": G, "H": H}
        elapsed = time.perf_counter() - t0
        self.profile.prepare_s += elapsed
        return elapsed

    def feedback(self, P):
        """Feedback phase: the prepared QP with ``X_0`` moved to the measured initial state
        of ``P`` (initial-value embedding), its full step taken. Returns the backend tuple of
        :meth:`solve` (its objective NaN: see :meth:`objective_at`), or ``None`` when nothing
        is prepared, the QP fails or the step is too large for a single step (the caller then
        solves as usual)."""
        start = time.perf_counter()
        prep, self._prepared = self._prepared, None
        if prep is None or self._needs_full:
            return None
        n = self.problem.layout.n
        z = prep["z"]
        lbd, ubd, x0_scaled = self._bounds_with_x0(P)
        G = prep["G"]
        qp = self._qp(prep["H"], prep["grad"], prep["A"], self.lbg - G, self.ubg - G, lbd - z,
                      ubd - z, fast=True)
        if qp is None:
            return None
        dz, lam_qp, _ = qp
        if float(np.max(np.abs(dz[:self.offsets[n]]))) >= FEEDBACK_STEP:
            return None
        z = z + dz
        z[:NXQ] = x0_scaled
        self._lam = lam_qp
        w = self._to_w(prep["w"], z, prep["xi"], prep["ze"], P)
        elapsed = time.perf_counter() - start
        prof = self.profile
        prof.calls += 1
        prof.iterations += 1
        prof.feedbacks += 1
        prof.total_s += elapsed
        # the objective is left to the caller, after the timed phase (objective_at)
        return w, np.nan, None, None, "Solve_Succeeded", 1, elapsed

    def objective_at(self, w, P) -> float:
        """The NLP's objective at ``w`` (scaled) with its stage states re-solved to the
        accepted residual (1e-8 of the state scale: the objective to ~1e-8 relative; its time
        counts as preparation: the split RTI calls it after the feedback)."""
        t0 = time.perf_counter()
        start = self._start(np.array(w, dtype=float), P, inverses=False, tol=NEWTON_ACCEPT)
        f = float("nan")
        if not isinstance(start, str):
            z, xi, ze, _, _, stage_p, _, _ = start
            z[:] = np.asarray(w, dtype=float)[self.idx_w]  # _start moved X_N; keep w's
            f = self._evaluate(z, xi, ze, stage_p)[0]
        self.profile.prepare_s += time.perf_counter() - t0
        return f

    def _sqp(self, w, P, max_iter, rti=False):
        lay = self.problem.layout
        n = lay.n
        start = self._start(w, P)
        if isinstance(start, str):
            return w, np.nan, start, 0
        z, xi, ze, mi1, mi2, stage_p, lbd, ubd = start
        x0_scaled = self._x0_scaled(P)
        status, iterations, nu, f = "Maximum_Iterations_Exceeded", 0, 0.0, np.nan
        lam = self._lam if self._lam is not None else np.zeros(len(self.lbg))
        for iterations in range(1, max_iter + 1):  # noqa: B007 - reported below
            t0 = time.perf_counter()
            lin = self._linearise(z, xi, ze, mi1, mi2, lam, stage_p)
            self.profile.linearise_s += time.perf_counter() - t0
            self.profile.iterations += 1
            if lin is None:
                status = "NaN_Detected"
                break
            grad, A, G, f, H = lin
            G = np.asarray(G).ravel()
            f = float(f)
            qp = self._qp(H, grad, A, self.lbg - G, self.ubg - G, lbd - z, ubd - z, fast=rti)
            if qp is None:
                status = "QP_failed"
                break
            dz, lam_qp, _ = qp
            grad = np.asarray(grad).ravel()
            # ℓ1 merit, penalty above the multipliers (with a margin; never decreased)
            nu = max(nu, 1.5 * float(np.max(np.abs(lam_qp))) + 1e-3)
            viol = self._violation_of(G)
            phi0 = f + nu * viol
            slope = float(grad @ dz) - nu * viol
            alpha, accepted = 1.0, None
            # RTI: a small step is taken in full (the classical RTI step); the merit decides
            # only for large ones
            full_step = rti and float(np.max(np.abs(dz[:self.offsets[n]]))) < RTI_STEP
            while alpha >= MIN_STEP:
                trial = self._merit_point(z + alpha * dz, xi, ze, stage_p)
                if trial is not None:
                    phi = trial[4] + nu * self._violation_of(trial[5])
                    if full_step or phi <= phi0 + ARMIJO * alpha * min(slope, 0.0):
                        accepted = trial
                        break
                alpha *= BACKTRACK
                self.profile.backtracks += 1
            if accepted is None:
                status = "Line_Search_Failed"
                break
            z = z + alpha * dz
            lam = lam + alpha * (lam_qp - lam)
            xi, ze, mi1, mi2, f, G = accepted
            if rti and float(np.max(np.abs(dz[:self.offsets[n]]))) < RTI_STEP and alpha == 1.0:
                # RTI: one step per call while the steps stay small; a large or damped step
                # means the shifted guess is far from the new optimum: iterate on
                status = "Solve_Succeeded"
                break
            if (abs(float(grad @ dz)) < 1e-2 * self.tol * max(abs(f), 1.0)
                    and self._violation_of(G) < CONSTRAINT_TOL and alpha == 1.0):
                status = "Solve_Succeeded"
                break
        self._lam = lam if status == "Solve_Succeeded" else None
        if status == "Solve_Succeeded":
            # X_0 exactly on the lookahead state (the QP's box leaves it ±1e-9 free; the stage
            # states are not re-solved for that: the residuals stay ~1e-9, scaled)
            z = z.copy()
            z[:NXQ] = x0_scaled
        w = self._to_w(w, z, xi, ze, P)
        if not np.all(np.isfinite(w)):
            status = "NaN_Detected"
        return w, float(f), status, iterations


def _blocks(flat: np.ndarray, rows: int, m: int, cols: int) -> np.ndarray:
    """(m, rows, cols) blocks of the column-major nonzeros of a mapped output [B_0 … B_m−1]
    (rows × m·cols)."""
    return flat.reshape(rows, m * cols, order="F").reshape(rows, m, cols).transpose(1, 0, 2)


def _clip(blocks: np.ndarray) -> np.ndarray:
    """Symmetric blocks ``(m, b, b)`` with their eigenvalues clipped at ``HESSIAN_EPS``."""
    ev, vec = np.linalg.eigh(0.5 * (blocks + blocks.transpose(0, 2, 1)))
    return (vec * np.maximum(ev, HESSIAN_EPS)[:, None, :]) @ vec.transpose(0, 2, 1)


def prob_scale(problem: NmpcProblem, part: str) -> np.ndarray:
    """The NLP's scale of a state (``x``), input (``u``) or slack (``sigma``) block."""
    lay = problem.layout
    sl = {"x": lay.x(0), "u": lay.u(0), "sigma": lay.sigma(0)}[part]
    return problem.scale[sl]
