"""Real-time iteration: one Gauss–Newton SQP step per call, HPIPM on the stage structure.

The NLP of :mod:`lapkit.nmpc.problem` keeps the SDIRK2 stage state ξ and end state ζ as
variables with equality path constraints; an OCP-structured QP solver wants only states and
controls. Each RTI step therefore *condenses* the integrator:

1. Newton on each stage's SDIRK2 equations gives ``ξ*(x_k, u_k)``, ``ζ*(x_k, u_k)``
   (three iterations from the previous values; ``x_{k+1} = ζ*`` is the exact-integration
   prediction of multiple shooting);
2. one more Newton step written symbolically, ``ξ̂ = ξ* − M₁⁻¹ r₁(ξ*; x, u)`` (ξ* held fixed),
   has the value ξ* and, by the implicit function theorem, exactly the sensitivities
   ``∂ξ/∂(x, u)``; the same for ζ̂;
3. the cost residuals, the time term and the path constraints are evaluated on ``ξ̂, ζ̂`` and
   linearised in the reduced variables ``[X_k, u_k, σ_k]`` only.

The QP ``min ½ dᵀ(2JᵀJ + εI)d + gᵀd`` with the linearised dynamics (``F − x_{k+1}``, the
``−I`` form HPIPM expects) and path constraints is solved by ``casadi.conic("hpipm")`` with
``N, nx, nu, ng`` given explicitly. Iterating these steps to a fixed point ("sqp") is a
Gauss–Newton SQP that converges to a KKT point of the same NLP; one step per call is the RTI.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from lapkit.model import IX, NU, NX
from lapkit.nmpc.problem import NS, NXA, NmpcProblem
from lapkit.nmpc.settings import SolverConfig
from lapkit.ocp.transcription import GAMMA, sdirk2_residuals

NEWTON_ITERATIONS = 3
HESSIAN_EPS = 1e-3
X0_BOX = 1e-7
#: largest violation of the linearised constraints (scaled) of an unconverged HPIPM step
#: that is still taken
QP_ACCEPT_VIOLATION = 1e-5


class RealTimeIteration:
    """Backend with the ``solve`` signature of the interior-point backends."""

    def __init__(self, problem: NmpcProblem, config: SolverConfig) -> None:
        self.problem = problem
        self.config = config
        self.max_iter = 1 if config.method == "rti" else config.max_iter
        self.tol = config.tol
        self.qp_accepted_unconverged = 0
        self._build()

    # -- symbolic construction -----------------------------------------------------------------
    def _build(self) -> None:
        prob, lay = self.problem, self.problem.layout
        n, model, st, v = lay.n, prob.model, prob.settings, prob.vehicle
        w8 = st.weights
        self.nv = [NU + NS] * (n - 1) + [NU + 2 * NS]
        nred = n * NXA + sum(self.nv) + NXA
        d = ca.SX.sym("z", nred)  # reduced variables, scaled like the NLP
        P = ca.SX.sym("P", lay.n_p)
        XI = ca.SX.sym("xi", NX, n)
        ZE = ca.SX.sym("zeta", NX, n)
        scale_x = np.concatenate([prob_scale(prob, "x"), prob_scale(prob, "u")])
        su, ss = prob_scale(prob, "u"), prob_scale(prob, "sigma")

        offsets, pos = [], 0
        for k in range(n + 1):
            offsets.append(pos)
            pos += NXA + (self.nv[k] if k < n else 0)
        self.offsets = offsets

        def X(k):
            o = offsets[k]
            return d[o:o + NXA] * ca.DM(scale_x)

        def V(k):
            o = offsets[k] + NXA
            return d[o:o + self.nv[k]]


        def mparams(road, ay):
            return prob._model_p(P, road, ay)

        def node(xk, sig, pk):
            return prob.node_terms(xk, sig, pk, P)

        eye = ca.DM.eye(NX)
        newton_x, newton_u, newton_xi, newton_ze = (ca.SX.sym(nm, NX) for nm in "abcd")
        newton_uu = ca.SX.sym("uu", NU)
        newton_ps, newton_pe = ca.SX.sym("ps", 9), ca.SX.sym("pe", 9)
        newton_h = ca.SX.sym("h")
        fs = model.spatial_derivative
        zz, uu_, pp_ = ca.SX.sym("zz", NX), ca.SX.sym("uu_", NU), ca.SX.sym("pp_", 9)
        jac_fs = ca.Function("rti_jac_f", [zz, uu_, pp_],
                             [ca.jacobian(fs(zz, uu_, pp_), zz)])

        def stage_residuals(xk, uk, xi, ze, ps, pe, h):
            # the transcription's own residuals, split into stage and end rows
            res = sdirk2_residuals(fs, xk, xi, ze, uk, ps, pe, h)
            return res[:NX], res[NX:]

        # Newton iterations (values only) on each stage
        xi_it, ze_it = newton_xi, newton_ze
        for _ in range(NEWTON_ITERATIONS):
            r1, _ = stage_residuals(newton_x, newton_uu, xi_it, ze_it, newton_ps, newton_pe,
                                    newton_h)
            M1 = eye - GAMMA * newton_h * jac_fs(xi_it, newton_uu, newton_ps)
            xi_it = xi_it - ca.solve(M1, r1)
        for _ in range(NEWTON_ITERATIONS):
            _, r2 = stage_residuals(newton_x, newton_uu, xi_it, ze_it, newton_ps, newton_pe,
                                    newton_h)
            M2 = eye - GAMMA * newton_h * jac_fs(ze_it, newton_uu, newton_pe)
            ze_it = ze_it - ca.solve(M2, r2)
        del newton_u
        self.newton = ca.Function("rti_newton", [newton_x, newton_uu, newton_xi, newton_ze,
                                                 newton_ps, newton_pe, newton_h],
                                  [xi_it, ze_it])

        # the symbolic linearisation on the reduced variables
        residuals, time_terms, dyn_rows, path_rows, path_lb, path_ub = [], [], [], [], [], []
        newton_args = []
        for k in range(n):
            h = float(prob.steps[k])
            Xk = X(k)
            xk, uprev = Xk[:NX], Xk[NX:]
            vk = V(k)
            uk = vk[:NU] * ca.DM(su)
            sig = vk[NU:NU + NS] * ca.DM(ss)
            pk, pst, pn = P[lay.node_p(k)], P[lay.stage_p(k)], P[lay.node_p(k + 1)]
            ps, pe = mparams(pst[0:4], pst[4]), mparams(pn[0:4], pn[4])
            xi0, ze0 = XI[:, k], ZE[:, k]
            newton_args.append((xk, uk, ps, pe, h))
            r1, _ = stage_residuals(xk, uk, xi0, ze0, ps, pe, h)
            M1 = eye - GAMMA * h * jac_fs(xi0, uk, ps)
            xi_hat = xi0 - ca.solve(M1, r1)
            _, r2 = stage_residuals(xk, uk, xi_hat, ze0, ps, pe, h)
            M2 = eye - GAMMA * h * jac_fs(ze0, uk, pe)
            ze_hat = ze0 - ca.solve(M2, r2)
            path, res, mp_node = node(xk, sig, pk)
            accel = (uk - uprev) * model.progress_rate(xk, mp_node) / h
            residuals += [np.sqrt(h) * res, np.sqrt(h * w8.steer_accel) * accel[0],
                          np.sqrt(h * w8.drive_torque_accel) * accel[1],
                          np.sqrt(h * w8.brake_rate) * (uk[2] - pst[5]),
                          np.sqrt(h * w8.brake_rate) * (uk[3] - pst[6])]
            time_terms.append(w8.time * h * ((1.0 - GAMMA) / model.progress_rate(xi_hat, ps)
                                             + GAMMA / model.progress_rate(ze_hat, pe)))
            lb, ub = np.full(8, -np.inf), np.zeros(8)
            if k == 0:
                lb[6:], ub[6:] = -np.inf, np.inf
            rows = [path, accel[0] / v.steering.max_accel_radps2]
            lbs, ubs = [lb, [-1.0]], [ub, [1.0]]
            if k == n - 1:
                sig_n = vk[NU + NS:NU + 2 * NS] * ca.DM(ss)
                path_n, res_n, mp_n = node(ze_hat, sig_n, pn)
                xdot = model.time_derivative(ze_hat, uk, mp_n)
                residuals += [np.sqrt(h) * res_n,
                              np.sqrt(h * w8.terminal_sideslip) * (
                                  xdot[IX["sideslip_rad"]]
                                  + w8.k_sideslip_1ps * ze_hat[IX["sideslip_rad"]]),
                              np.sqrt(h * w8.terminal_error) * (
                                  xdot[IX["e_m"]] + w8.k_error_1ps * ze_hat[IX["e_m"]])]
                rows.append(path_n)
                lbs.append(np.full(8, -np.inf))
                ubs.append(np.zeros(8))
            # F(z_k) - X_{k+1} in scaled units: the -I form on X_{k+1}
            dyn_rows.append((ca.vertcat(ze_hat, uk) - X(k + 1)) / ca.DM(scale_x))
            path_rows.append(ca.vertcat(*rows))
            path_lb.append(np.concatenate([np.atleast_1d(a) for a in lbs]))
            path_ub.append(np.concatenate([np.atleast_1d(a) for a in ubs]))
        R = ca.vertcat(*residuals)
        T = ca.sum1(ca.vertcat(*time_terms))
        g_rows = []
        for k in range(n):  # per stage: dynamics, then path (the block order HPIPM reads)
            g_rows += [dyn_rows[k], path_rows[k]]
        G = ca.vertcat(*g_rows)
        lbg, ubg = [], []
        for k in range(n):
            lbg += [np.zeros(NXA), path_lb[k]]
            ubg += [np.zeros(NXA), path_ub[k]]
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        Jr = ca.jacobian(R, d)
        H = 2.0 * ca.mtimes(Jr.T, Jr) + HESSIAN_EPS * ca.SX.eye(nred)
        grad = 2.0 * ca.mtimes(Jr.T, R) + ca.gradient(T, d)
        A = ca.jacobian(G, d)
        J = ca.sumsqr(R) + T
        opts = {}
        if self.config.compiled:
            opts = {"jit": True, "compiler": "shell",
                    "jit_options": {"flags": ["-O2"], "verbose": False}}
        self.linearise = ca.Function("rti_linearise", [d, XI, ZE, P], [H, grad, A, G, J],
                                     opts)
        nx_list = [NXA] * (n + 1)
        nu_list = [*self.nv, 0]
        ng_list = [len(path_lb[k]) for k in range(n)] + [0]
        self.qp = ca.conic("rti_qp", "hpipm", {"h": H.sparsity(), "a": A.sparsity()},
                           {"N": n, "nx": nx_list, "nu": nu_list, "ng": ng_list,
                            # the variables are scaled to O(1): a ±1e3 box is inactive and
                            # conditions HPIPM's interior point far better than ±1e8
                            "inf": 1e3, "print_time": False, "error_on_fail": False,
                            "hpipm": {"iter_max": 60, "mode": "speed", "res_g_max": 1e-6,
                                      "res_b_max": 1e-8,
                                      "res_d_max": 1e-8, "res_m_max": 1e-7}})
        self.nred = nred
        self._build_maps()

    def _build_maps(self) -> None:
        """Index maps between the NLP's ``w`` (scaled) and the reduced variables."""
        lay = self.problem.layout
        n = lay.n
        idx_w = np.empty(self.nred, dtype=int)
        for k in range(n + 1):
            o = self.offsets[k]
            idx_w[o:o + NXA] = np.arange(lay.X(k).start, lay.X(k).stop)
            if k < n:
                o2 = o + NXA
                idx_w[o2:o2 + NU] = np.arange(lay.u(k).start, lay.u(k).stop)
                idx_w[o2 + NU:o2 + NU + NS] = np.arange(lay.sigma(k).start, lay.sigma(k).stop)
                if k == n - 1:
                    idx_w[o2 + NU + NS:o2 + NU + 2 * NS] = np.arange(lay.sigma(n).start,
                                                                     lay.sigma(n).stop)
        self.idx_w = idx_w
        nlp = self.problem.nlp
        self.lbd, self.ubd = nlp["lbw"][idx_w].copy(), nlp["ubw"][idx_w].copy()

    # -- one call ---------------------------------------------------------------------------
    def solve(self, w0, P, lam_x0=None, lam_g0=None):
        prob, lay = self.problem, self.problem.layout
        n = lay.n
        w = np.array(w0, dtype=float)
        start = time.perf_counter()
        scale = prob.scale
        z = w[self.idx_w]
        # X_0 is fixed by the parameters (the NLP's equality, here a box)
        lbd, ubd = self.lbd.copy(), self.ubd.copy()
        x0_scaled = P[:NXA] / np.concatenate([prob_scale(prob, "x"), prob_scale(prob, "u")])
        # an interior point cannot sit on lb = ub: a 1e-7 (scaled) box keeps HPIPM's
        # complementarity well conditioned and fixes X_0 to far below the NLP tolerance
        lbd[:NXA], ubd[:NXA] = x0_scaled - X0_BOX, x0_scaled + X0_BOX
        z[:NXA] = x0_scaled
        xi = np.column_stack([w[lay.xi(k)] * scale[lay.xi(k)] for k in range(n)])
        ze = np.column_stack([w[lay.zeta(k)] * scale[lay.zeta(k)] for k in range(n)])
        status, iterations = "Maximum_Iterations_Exceeded", 0
        f = np.nan
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(xi)) and np.all(np.isfinite(ze))):
            return w, f, None, None, "NaN_Detected", 0, time.perf_counter() - start
        for iterations in range(1, self.max_iter + 1):  # noqa: B007 - reported below
            xi, ze = self._newton(z, xi, ze, P)
            if not (np.all(np.isfinite(xi)) and np.all(np.isfinite(ze))):
                status = "NaN_Detected"
                break
            H, grad, A, G, f = self.linearise(z, xi, ze, P)
            G = np.asarray(G).ravel()
            sol = self.qp(h=H, g=grad, a=A, lba=self.lbg - G, uba=self.ubg - G,
                          lbx=lbd - z, ubx=ubd - z)
            stats = self.qp.stats()
            dz = np.asarray(sol["x"]).ravel()
            if not stats.get("success", False):
                # HPIPM stops on MAX_ITER/MIN_STEP close to the solution more often than not:
                # accept its step when it satisfies the linearised constraints
                viol = self._violation(A, dz, self.lbg - G, self.ubg - G, lbd - z, ubd - z)
                if not (np.isfinite(viol) and viol < QP_ACCEPT_VIOLATION):
                    status = f"QP_failed_{stats.get('return_status')}"
                    break
                self.qp_accepted_unconverged += 1
            z = z + dz
            if self.max_iter == 1 or np.max(np.abs(dz)) < self.tol:
                status = "Solve_Succeeded"
                break
        if status == "Solve_Succeeded":
            xi, ze = self._newton(z, xi, ze, P)
        elapsed = time.perf_counter() - start
        w[self.idx_w] = z
        for k in range(n):
            w[lay.xi(k)] = xi[:, k] / scale[lay.xi(k)]
            w[lay.zeta(k)] = ze[:, k] / scale[lay.zeta(k)]
        if status == "Solve_Succeeded":
            f = float(prob.objective_function()(w, P))
        if not np.all(np.isfinite(w)):
            status = "NaN_Detected"
        return w, float(f), None, None, status, iterations, elapsed

    @staticmethod
    def _violation(A, dz, lba, uba, lbx, ubx) -> float:
        ad = np.asarray(ca.mtimes(A, ca.DM(dz))).ravel()
        return float(max(np.max(np.maximum(lba - ad, 0) + np.maximum(ad - uba, 0)),
                         np.max(np.maximum(lbx - dz, 0) + np.maximum(dz - ubx, 0))))

    def _newton(self, z, xi, ze, P):
        prob, lay = self.problem, self.problem.layout
        sx = prob_scale(prob, "x")
        su = prob_scale(prob, "u")
        g0 = NX + NU
        xs, us, ps, pe, hs = [], [], [], [], []
        for k in range(lay.n):
            o = self.offsets[k]
            xs.append(z[o:o + NX] * sx)
            us.append(z[o + NXA:o + NXA + NU] * su)
            pst, pn = P[lay.stage_p(k)], P[lay.node_p(k + 1)]
            ps.append([P[g0], P[g0 + 1], *pst[0:4], pst[4], P[g0 + 2], P[g0 + 3]])
            pe.append([P[g0], P[g0 + 1], *pn[0:4], pn[4], P[g0 + 2], P[g0 + 3]])
            hs.append(prob.steps[k])
        if not hasattr(self, "_newton_map"):
            self._newton_map = self.newton.map(lay.n)
        xi_new, ze_new = self._newton_map(np.array(xs).T, np.array(us).T, xi, ze,
                                          np.array(ps).T, np.array(pe).T, np.array(hs)[None, :])
        return np.asarray(xi_new), np.asarray(ze_new)


def prob_scale(problem: NmpcProblem, part: str) -> np.ndarray:
    """The NLP's scale of a state (``x``), input (``u``) or slack (``sigma``) block."""
    lay = problem.layout
    sl = {"x": lay.x(0), "u": lay.u(0), "sigma": lay.sigma(0)}[part]
    return problem.scale[sl]
