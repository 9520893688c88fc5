"""Gauss–Newton SQP on the NMPC problem with HPIPM, the stage structure given explicitly.

Each iteration linearises the same NLP as the IPOPT configurations (no change to the
problem) and solves one QP with HPIPM's Riccati-based interior point (`casadi.conic("hpipm")`
with ``N, nx, nu, ng`` per stage):

    min ½ Δwᵀ H Δw + ∇Jᵀ Δw   s.t.  linearised g within its bounds, bounds on w + Δw

with the convexified (Gauss–Newton) Hessian ``H = 2 J_rᵀ J_r + εI`` of the least-squares part
of the cost (the time term contributes its gradient only, the constraints' curvature is
dropped). A fixed point of these iterations is a KKT point of the NLP, so iterating to
convergence ("sqp-gn") solves the same problem; one iteration per call is the real-time
iteration ("rti", Diehl et al.), which relies on the warm start from the previous call.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from lapkit.nmpc.problem import NmpcProblem
from lapkit.nmpc.settings import SolverConfig

#: Hessian regularisation in the scaled variables.
HESSIAN_EPS = 1e-6


class GaussNewtonSqp:
    """Backend with the same ``solve`` signature as the IPOPT one."""

    def __init__(self, problem: NmpcProblem, config: SolverConfig) -> None:
        nlp = problem.nlp
        lay = problem.layout
        w, P = nlp["x"], nlp["p"]
        Jr = ca.jacobian(nlp["residuals"], w)
        H = 2.0 * ca.mtimes(Jr.T, Jr) + HESSIAN_EPS * ca.SX.eye(w.numel())
        grad = ca.gradient(nlp["f"], w)
        # HPIPM wants the gap-closing rows as F(x_k, u_k) - x_{k+1} (coefficient -I); the NLP
        # has them as x_{k+1} - F. They are equalities with zero bounds: flip their sign.
        sign = np.ones(nlp["g"].numel())
        row = 0
        for ng in lay.ng_per_stage[:-1]:
            sign[row:row + lay.nx_per_stage[0]] = -1.0
            row += lay.nx_per_stage[0] + ng
        gs = nlp["g"] * ca.DM(sign)
        A = ca.jacobian(gs, w)
        lin_opts = {}
        if config.compiled:
            lin_opts = {"jit": True, "compiler": "shell",
                        "jit_options": {"flags": ["-O2"], "verbose": False}}
        self.linearise = ca.Function("nmpc_gn", [w, P], [H, grad, A, gs, nlp["f"]],
                                     lin_opts)
        qp_opts = {"N": lay.n, "nx": lay.nx_per_stage, "nu": lay.nu_per_stage,
                   "ng": lay.ng_per_stage, "print_time": False, "error_on_fail": False,
                   "hpipm": {"iter_max": 100}}
        self.qp = ca.conic("nmpc_qp", "hpipm", {"h": H.sparsity(), "a": A.sparsity()},
                           qp_opts)
        self.lbg, self.ubg, self.lbw, self.ubw = nlp["lbg"], nlp["ubg"], nlp["lbw"], nlp["ubw"]
        self.max_iter = 1 if config.method == "rti" else config.max_iter
        self.tol = config.tol
        self.rti = config.method == "rti"

    def solve(self, w0, P, lam_x0=None, lam_g0=None):
        w = np.array(w0, dtype=float)
        start = time.perf_counter()
        status, iterations, f = "Maximum_Iterations_Exceeded", 0, np.nan
        lam_x, lam_g = np.zeros_like(w), np.zeros(len(self.lbg))
        for iterations in range(1, self.max_iter + 1):  # noqa: B007 - reported below
            H, grad, A, g, f = self.linearise(w, P)
            g = np.asarray(g).ravel()
            sol = self.qp(h=H, g=grad, a=A, lba=self.lbg - g, uba=self.ubg - g,
                          lbx=self.lbw - w, ubx=self.ubw - w)
            if not self.qp.stats().get("success", False):
                status = "QP_Failed:" + str(self.qp.stats().get("return_status"))
                break
            dw = np.asarray(sol["x"]).ravel()
            lam_x, lam_g = np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_a"]).ravel()
            w = w + dw
            if self.rti:
                status = "Solve_Succeeded"  # one step by design
                break
            if np.max(np.abs(dw)) < self.tol:
                status = "Solve_Succeeded"
                break
        elapsed = time.perf_counter() - start
        f = float(self.linearise(w, P)[4]) if status == "Solve_Succeeded" else float(f)
        if not np.all(np.isfinite(w)):
            status = "NaN_Detected"
        return w, f, lam_x, lam_g, status, iterations, elapsed
