"""Newton on every stage's SDIRK2 equations at once: the stage state ξ_k and end state ζ_k
of one step from ``x_k`` under ``u_k`` (the transcription of ``lapkit.ocp.transcription``).

Two users: the SQP/RTI backend condenses ξ and ζ out of its QP with it
(:mod:`lapkit.nmpc.rti`), and the interior-point backends make a shifted warm start
consistent with it (:meth:`StageNewton.consistent_warm_start`). One SX function per stage — Newton
iterations on the stage equation, then on the end equation, values only — mapped over the
horizon and compiled when asked (cached on disk by hash, :mod:`lapkit.codegen`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from lapkit.model import NU, NX
from lapkit.nmpc.buffered import BufferedFunction
from lapkit.nmpc.problem import NmpcProblem
from lapkit.ocp.transcription import GAMMA, sdirk2_residuals

NEWTON_ITERATIONS = 3  #: per compiled call; repeated while the residual is too large
NEWTON_TOL = 1e-10  #: largest SDIRK2 residual (state units / state scale) accepted
NEWTON_MAX_CALLS = 6
NEWTON_ACCEPT = 1e-8  #: a stage whose SDIRK2 equations cannot be solved this well failed


def build_newton(problem: NmpcProblem) -> ca.Function:
    """``(x, u, ξ₀, ζ₀, p_stage, p_end, h) → (ξ, ζ, M₁, M₂, ‖r‖∞)``: ``NEWTON_ITERATIONS``
    Newton steps on one stage's SDIRK2 equations from ``(ξ₀, ζ₀)``, the Newton matrices
    ``M = I − γh ∂f/∂x`` at the final iterates, and the largest residual scaled by the
    state scale. ``p_stage``, ``p_end``: the model's parameter vectors at ``s + γh`` and
    ``s + h``."""
    fs = problem.model.spatial_derivative
    zz, uu_, pp_ = ca.SX.sym("zz", NX), ca.SX.sym("uu_", NU), ca.SX.sym("pp_", 9)
    jac_fs = ca.Function("rti_jac_f", [zz, uu_, pp_], [ca.jacobian(fs(zz, uu_, pp_), zz)])
    eye = ca.DM.eye(NX)
    nx_, nu_ = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    nxi, nze = ca.SX.sym("xi", NX), ca.SX.sym("ze", NX)
    nps, npe, nh = ca.SX.sym("ps", 9), ca.SX.sym("pe", 9), ca.SX.sym("h")

    def split(xi, ze):
        res = sdirk2_residuals(fs, nx_, xi, ze, nu_, nps, npe, nh)
        return res[:NX], res[NX:]

    xi_it, ze_it = nxi, nze
    for _ in range(NEWTON_ITERATIONS):
        r1, _ = split(xi_it, ze_it)
        xi_it = xi_it - ca.solve(eye - GAMMA * nh * jac_fs(xi_it, nu_, nps), r1)
    for _ in range(NEWTON_ITERATIONS):
        _, r2 = split(xi_it, ze_it)
        ze_it = ze_it - ca.solve(eye - GAMMA * nh * jac_fs(ze_it, nu_, npe), r2)
    r1, r2 = split(xi_it, ze_it)
    sx = ca.DM(problem.scale[problem.layout.x(0)])
    res_inf = ca.norm_inf(ca.vertcat(r1 / sx, r2 / sx))
    return ca.Function("rti_newton", [nx_, nu_, nxi, nze, nps, npe, nh],
                       [xi_it, ze_it, eye - GAMMA * nh * jac_fs(xi_it, nu_, nps),
                        eye - GAMMA * nh * jac_fs(ze_it, nu_, npe), res_inf])


class StageNewton:
    """The mapped Newton of :func:`build_newton` over the horizon's stages."""

    def __init__(self, problem: NmpcProblem, compiled: bool = False) -> None:
        self.problem = problem
        self.newton = build_newton(problem)  #: one stage (the RTI's roll-out uses it)
        newton_map = self.newton.map(problem.layout.n)
        if compiled:  # (without a compiler: the SX map, with a one-line warning)
            from lapkit.codegen import CFLAGS, compiled_function

            newton_map = compiled_function(newton_map, "lapkit_rti_newton", flags=CFLAGS)
        self.newton_map = newton_map
        self._newton_buf = BufferedFunction(newton_map)
        self.last_residuals: np.ndarray | None = None
        lay = problem.layout
        #: (NX or NU, n) positions in w of every stage's x_k, u_k, ξ_k, ζ_k
        self.w_index = {part: np.column_stack([np.arange(getattr(lay, part)(k).start,
                                                         getattr(lay, part)(k).stop)
                                               for k in range(lay.n)])
                        for part in ("x", "u", "xi", "zeta")}
        # (9, n) positions in P of every stage's model parameters at s + γh and s + h:
        # μ_f, μ_r, the road (4) and a_y of the stage or next node block, the two switches
        g0 = NX + NU

        def model_p(block) -> np.ndarray:
            return np.array([g0, g0 + 1, *range(block.start, block.start + 5), g0 + 2, g0 + 3])

        self._p_stage = np.column_stack([model_p(lay.stage_p(k)) for k in range(lay.n)])
        self._p_end = np.column_stack([model_p(lay.node_p(k + 1)) for k in range(lay.n)])
        self._steps = np.asarray(problem.steps, dtype=float)[None, :]

    def parameters(self, P: np.ndarray):
        """The model parameter vectors of every stage at ``s + γh`` and ``s + h`` (9, n) and
        the steps (1, n), from the NLP's parameter vector ``P``."""
        P = np.asarray(P, dtype=float)
        return P[self._p_stage], P[self._p_end], self._steps

    def solve(self, xs, us, xi, ze, ps, pe, hs, tol: float = NEWTON_TOL):
        """Stage and end states of every stage (columns) from the guesses ``xi, ze``, to a
        scaled residual below ``tol``; stages not converged after two calls restart from
        ``x_k`` (an implicit step's natural guess). Returns ``(ξ, ζ, M₁, M₂, residuals)``:
        the Newton matrices stacked ``(NX, n·NX)`` and the scaled residual of every stage
        (``last_residuals`` too)."""
        n = xs.shape[1]
        res = np.full(n, np.inf)
        buf = self._newton_buf
        for i, a in enumerate((xs, us, None, None, ps, pe, hs)):
            if a is not None:
                buf.set(i, a)
        for attempt in range(NEWTON_MAX_CALLS):
            if attempt == 2:
                bad = ~(res < tol)
                xi, ze = xi.copy(), ze.copy()
                xi[:, bad], ze[:, bad] = xs[:, bad], xs[:, bad]
            buf.set(2, xi)
            buf.set(3, ze)
            out = buf.evaluate()
            xi, ze = out[0].reshape(NX, n, order="F"), out[1].reshape(NX, n, order="F")
            res = out[4].copy()
            if np.all(res < tol):
                break
        m1, m2 = out[2].reshape(NX, n * NX, order="F"), out[3].reshape(NX, n * NX, order="F")
        xi, ze, m1, m2 = xi.copy(), ze.copy(), m1.copy(), m2.copy()
        self.last_residuals = res
        return xi, ze, m1, m2, res


    def consistent_warm_start(self, w: np.ndarray, P: np.ndarray) -> np.ndarray:
        """A shifted warm start ``w`` (scaled, stage-wise layout) made consistent with its
        own nodes and inputs: every stage state ξ_k solved from ``(x_k, u_k)`` (the shift
        interpolates it) and the end node ``X_N`` put on the last stage's integrated end
        state (the shift has the reference there, which is off the plan's line by up to the
        whole lateral offset: 0.7 of the NLP's scaled residual on a typical call). Stages
        whose equations Newton cannot solve keep their values."""
        problem = self.problem
        lay, scale = problem.layout, problem.scale
        n = lay.n
        w = np.array(w, dtype=float)
        ix, iu, ixi, ize = (self.w_index[p] for p in ("x", "u", "xi", "zeta"))
        xs, us, xi0, ze0 = (w[i] * scale[i] for i in (ix, iu, ixi, ize))
        if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(us))):
            return w
        xi, ze, _, _, res = self.solve(xs, us, xi0, ze0, *self.parameters(P),
                                       tol=NEWTON_ACCEPT)
        ok = res < NEWTON_ACCEPT
        w[ixi[:, ok]] = xi[:, ok] / scale[ixi[:, ok]]
        if ok[n - 1]:
            w[ize[:, n - 1]] = ze[:, n - 1] / scale[ize[:, n - 1]]
            w[lay.x(n)] = ze[:, n - 1] / scale[lay.x(n)]
        return np.clip(w, problem.nlp["lbw"], problem.nlp["ubw"])
