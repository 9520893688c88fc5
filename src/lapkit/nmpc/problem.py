"""The NMPC optimal control problem (paper section III), built once as a parametric NLP.

Stage-wise, in the form structure-exploiting solvers need (``x_{k+1} = F(x_k, u_k)``):

* stage state ``X_k = [x_k (11 model states), u_{k−1} (the previous rate input)]``; carrying
  ``u_{k−1}`` lets the input-acceleration cost and the δ̈ bound stay inside one stage;
* stage controls ``U_k = [u_k (4 rates), ξ_k (SDIRK2 stage state), ζ_k (SDIRK2 end state),
  σ_k (4 slacks: track bound, sideslip, front and rear friction)]``, plus on the last stage
  the 4 slacks of the terminal node;
* dynamics ``X_{k+1} = [ζ_k, u_k]`` and the SDIRK2 residuals of ``(x_k, ξ_k, ζ_k, u_k)`` as
  equality path constraints.

The parameter vector ``P`` carries everything that changes between calls — the lookahead state,
the previous input, the estimated frictions, the track and the reference along the horizon —
so the problem is built (and compiled) once.

Cost (paper III-A), each running term weighted by its step ``ds_i``:
``J_e`` (slack² of track bound / sideslip), ``J_t = w_e e² + w_t ds/ṡ``, ``J_α = w_α α_f²``,
``J_x`` (speed and brake torques to the reference), ``J_F`` (slack² of the friction-circle
excess ``(F_x²+F_y²)/(μF_z)² − μ_lim²``), ``J_ü`` (``δ̈², τ̈²`` from input differences),
``J_u`` (brake rates to the reference) and the terminal ``J_sN`` on ``β̇ + k_β β`` and
``ė + k_e e``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cached_property

import casadi as ca
import numpy as np

from lapkit.model import IX, NU, NX, OUTPUT_NAMES, VehicleModel
from lapkit.nmpc.settings import NmpcSettings, NmpcWeights
from lapkit.ocp.transcription import GAMMA, sdirk2_residuals
from lapkit.road import RoadSampler
from lapkit.vehicle import PowertrainModel, VehicleParams

NS = 5  #: slacks per node: track bound, sideslip, front/rear friction, engine envelope
ROAD = ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm")
#: per-node parameter block: road (4), a_y,ff, e_min, e_max, V_ref, τ_bf,ref, τ_br,ref
NODE_P = 10
#: per-stage parameter block: road at s + γh (4), a_y,ff, τ̇_bf,ref, τ̇_br,ref
STAGE_P = 7
#: the settings a study varies (NmpcSettings.mu_limit, max_sideslip_rad and every
#: NmpcWeights field), a block of P: the compiled functions do not depend on them, so one
#: build serves every setting (the horizon's steps stay structural)
WEIGHT_NAMES = tuple(f.name for f in fields(NmpcWeights))
SETTING_NAMES = ("mu_limit", "max_sideslip_rad", *WEIGHT_NAMES)
#: where the settings block starts in P
SETTINGS_P = NX + NU + 6
#: global block: x0 (NX), u_prev (NU), μ_f, μ_r, τ_bb on, load transfer on, ratio on,
#: ratio r, then the settings (SETTING_NAMES)
GLOBAL_P = SETTINGS_P + len(SETTING_NAMES)


NXA = NX + NU  #: stage state: model state and previous input
NUA = NU + NX + NX + NS  #: stage controls: rates, SDIRK2 stage and end states, slacks


@dataclass(frozen=True)
class Layout:
    """Index bookkeeping of ``w`` (stage-wise) and ``P``."""

    n: int

    def stage_start(self, k: int) -> int:
        return k * (NXA + NUA)

    @property
    def n_w(self) -> int:
        return self.n * (NXA + NUA) + NS + NXA

    def X(self, k: int) -> slice:
        start = self.stage_start(k) + (NS if k == self.n else 0)
        return slice(start, start + NXA)

    def x(self, k: int) -> slice:
        start = self.X(k).start
        return slice(start, start + NX)

    def u_prev(self, k: int) -> slice:
        start = self.X(k).start + NX
        return slice(start, start + NU)

    def u(self, k: int) -> slice:
        start = self.stage_start(k) + NXA
        return slice(start, start + NU)

    def xi(self, k: int) -> slice:
        start = self.stage_start(k) + NXA + NU
        return slice(start, start + NX)

    def zeta(self, k: int) -> slice:
        start = self.stage_start(k) + NXA + NU + NX
        return slice(start, start + NX)

    def sigma(self, k: int) -> slice:
        """Slacks of node ``k`` (node ``n``'s sit at the end of the last stage's controls)."""
        start = self.stage_start(k) + NXA + NU + 2 * NX if k < self.n else \
            self.stage_start(self.n - 1) + NXA + NUA
        return slice(start, start + NS)

    @property
    def nx_per_stage(self) -> list[int]:
        return [NXA] * (self.n + 1)

    @property
    def nu_per_stage(self) -> list[int]:
        return [NUA] * (self.n - 1) + [NUA + NS, 0]

    @property
    def ng_per_stage(self) -> list[int]:
        """Path constraints per stage (dynamics rows excluded), in the order of ``g``."""
        inner = 2 * NX + 8 + 1
        return [NXA + inner] + [inner] * (self.n - 2) + [inner + 8, 0]

    @property
    def n_p(self) -> int:
        return GLOBAL_P + (self.n + 1) * NODE_P + self.n * STAGE_P

    def node_p(self, k: int) -> slice:
        start = GLOBAL_P + k * NODE_P
        return slice(start, start + NODE_P)

    def stage_p(self, k: int) -> slice:
        start = GLOBAL_P + (self.n + 1) * NODE_P + k * STAGE_P
        return slice(start, start + STAGE_P)


@dataclass(frozen=True)
class CompactNlp:
    """:attr:`NmpcProblem.compact`: the NLP on ``w_c`` and the maps to and from ``w``."""

    nlp: dict  #: {"x", "p", "f", "g", "lbw", "ubw", "lbg", "ubg"} in ``w_c`` (scaled)
    keep: np.ndarray  #: w_c = w[keep]
    source: np.ndarray  #: w = [w_c, X_0 / scale][source]
    x0_scale: np.ndarray

    def expand(self, w_c: np.ndarray, P: np.ndarray) -> np.ndarray:
        """The full (scaled) ``w`` of a compact one."""
        return np.concatenate([w_c, P[:NXA] / self.x0_scale])[self.source]


class NmpcProblem:
    """Symbolic NLP of the NMPC for one vehicle and settings (SX; small enough to expand)."""

    def __init__(self, vehicle: VehicleParams, settings: NmpcSettings) -> None:
        self.vehicle = vehicle
        self.settings = settings
        self.model = VehicleModel(vehicle)
        self.steps = np.asarray(settings.steps_m, dtype=float)
        self.layout = Layout(len(self.steps))
        self.powertrain = PowertrainModel(vehicle.powertrain)

    # -- helpers ------------------------------------------------------------------------------
    @staticmethod
    def setting(P, name: str):
        """One entry of the settings block of ``P`` (symbolic or numeric), by name."""
        return P[SETTINGS_P + SETTING_NAMES.index(name)]

    @staticmethod
    def weights(P) -> dict:
        """The cost weights (``NmpcWeights`` field names) and their square roots (``sqrt_*``:
        the least-squares residuals carry them) from the settings block of ``P``."""
        w = {name: NmpcProblem.setting(P, name) for name in WEIGHT_NAMES}
        w.update({f"sqrt_{name}": ca.sqrt(value) for name, value in w.items()})
        return w

    def _model_p(self, P, road, ay):
        """The model's parameter vector from the global block and a road/a_y block."""
        g0 = NX + NU
        mu_f, mu_r, bb_on, lt_on = P[g0], P[g0 + 1], P[g0 + 2], P[g0 + 3]
        return ca.vertcat(mu_f, mu_r, road[0], road[1], road[2], road[3], ay, bb_on, lt_on)

    def node_terms(self, xk, sig, pk, P, w8=None):
        """Path constraints (``<= 0``), least-squares cost residuals and the model parameters
        at one node: state ``xk``, slacks ``sig``, node parameter block ``pk`` (``w8``: the
        :meth:`weights` of ``P``, when already built)."""
        w8 = self.weights(P) if w8 is None else w8
        g0 = NX + NU
        ratio_on, ratio = P[g0 + 4], P[g0 + 5]
        mp = self._model_p(P, pk[0:4], pk[4])
        y = self.model.outputs(xk, mp)
        out = {name: y[i] for i, name in enumerate(OUTPUT_NAMES)}
        e, beta = xk[IX["e_m"]], xk[IX["sideslip_rad"]]
        util_f = (out["fx_front_n"] ** 2 + out["fy_front_n"] ** 2) / (
            mp[0] * out["fz_front_n"]) ** 2
        util_r = (out["fx_rear_n"] ** 2 + out["fy_rear_n"] ** 2) / (
            mp[1] * out["fz_rear_n"]) ** 2
        tau_max = self.powertrain.max_drive_torque_function
        lim2 = self.setting(P, "mu_limit") ** 2
        beta_max = self.setting(P, "max_sideslip_rad")
        path = ca.vertcat(
            e - pk[6] - sig[0],  # <= 0: left bound (soft)
            pk[5] - e - sig[0],  # <= 0: right bound (soft)
            beta - beta_max - sig[1],
            -beta_max - beta - sig[1],
            util_f - lim2 - sig[2],
            util_r - lim2 - sig[3],
            # engine envelope, softened: its gear-shift steps make a hard linearisation
            # infeasible for SQP-type solvers; the weight makes any use negligible
            (xk[IX["drive_torque_nm"]] - tau_max(xk[IX["rear_wheel_speed_radps"]])) / 3000.0
            - sig[4],
            (xk[IX["brake_torque_front_nm"]] - xk[IX["brake_torque_rear_nm"]]) / 3000.0,
        )
        # least-squares residuals: the node cost is their sum of squares (Gauss-Newton needs
        # them one by one); √w from the settings block
        residual = ca.vertcat(
            w8["sqrt_track_bound"] * sig[0], w8["sqrt_sideslip_bound"] * sig[1],
            w8["sqrt_friction"] * sig[2], w8["sqrt_friction"] * sig[3],
            w8["sqrt_engine_envelope"] * sig[4],
            w8["sqrt_lateral_error"] * e,
            w8["sqrt_slip_angle_front"] * out["slip_angle_front_rad"],
            w8["sqrt_speed"] * (xk[IX["speed_mps"]] - pk[7]),
            w8["sqrt_brake_torque"] * (xk[IX["brake_torque_front_nm"]] - pk[8]),
            w8["sqrt_brake_torque"] * (xk[IX["brake_torque_rear_nm"]] - pk[9]),
            ratio_on * w8["sqrt_static_brake_ratio"] * (  # ratio_on is 0 or 1
                xk[IX["brake_torque_front_nm"]] - ratio * xk[IX["brake_torque_rear_nm"]]),
        )
        return path, residual, mp

    @cached_property
    def nlp(self) -> dict:
        """``{"x", "p", "f", "g"}`` (in scaled variables) plus bounds ``lbg, ubg, lbw, ubw``."""
        lay, v = self.layout, self.vehicle
        n = lay.n
        w_scaled = ca.SX.sym("w", lay.n_w)
        w = w_scaled * ca.DM(self.scale)  # the solvers see O(1) variables
        P = ca.SX.sym("P", lay.n_p)
        w8 = self.weights(P)
        model = self.model

        def node_terms(xk, sig, pk):
            return self.node_terms(xk, sig, pk, P, w8)

        path_lb, path_ub = np.full(8, -np.inf), np.zeros(8)
        # Row order per stage (what fatrop's block structure expects): the dynamics of the
        # stage state, then the stage's path constraints; X_0 = [x_lookahead, u_prev] is a
        # path equality of stage 0.
        g_parts, lbg, ubg = [], [], []
        residuals, time_terms = [], []
        identity_rows = []  # rows that only restate X_{k+1} = [ζ_k, u_k] and X_0 = P
        for k in range(n):
            h = float(self.steps[k])
            xk, u_before = w[lay.x(k)], w[lay.u_prev(k)]
            uk, xik, zk = w[lay.u(k)], w[lay.xi(k)], w[lay.zeta(k)]
            pk, pst, pn = P[lay.node_p(k)], P[lay.stage_p(k)], P[lay.node_p(k + 1)]
            path, node_cost, mp_node = node_terms(xk, w[lay.sigma(k)], pk)
            mp_stage = self._model_p(P, pst[0:4], pst[4])
            mp_end = self._model_p(P, pn[0:4], pn[4])
            res = sdirk2_residuals(model.spatial_derivative, xk, xik, zk, uk, mp_stage, mp_end,
                                   h)
            dt = h * ((1.0 - GAMMA) / model.progress_rate(xik, mp_stage)
                      + GAMMA / model.progress_rate(zk, mp_end))
            accel = (uk - u_before) * model.progress_rate(xk, mp_node) / h
            sh = np.sqrt(h)
            residuals += [sh * node_cost,
                          sh * w8["sqrt_steer_accel"] * accel[0],
                          sh * w8["sqrt_drive_torque_accel"] * accel[1],
                          sh * w8["sqrt_brake_rate"] * (uk[2] - pst[5]),
                          sh * w8["sqrt_brake_rate"] * (uk[3] - pst[6])]
            time_terms.append(w8["time"] * dt)
            stage_g = [(w[lay.X(k + 1)] - ca.vertcat(zk, uk)) / _STAGE_STATE_SCALE]
            stage_lb, stage_ub = [np.zeros(NXA)], [np.zeros(NXA)]
            if k == 0:
                stage_g.append(w[lay.X(0)] - P[:NXA])
                stage_lb.append(np.zeros(NXA))
                stage_ub.append(np.zeros(NXA))
            stage_g += [res / np.concatenate([_STATE_SCALE, _STATE_SCALE]), path,
                        accel[0] / v.steering.max_accel_radps2]
            # node 0 is the given lookahead state: its hard path rows (engine envelope, brake
            # order) are not the optimiser's to satisfy, and interpolating the plan between
            # nodes can put it a hair outside them
            node_lb, node_ub = path_lb.copy(), path_ub.copy()
            if k == 0:
                node_lb[6:], node_ub[6:] = -np.inf, np.inf
            stage_lb += [np.zeros(2 * NX), node_lb, [-1.0]]
            stage_ub += [np.zeros(2 * NX), node_ub, [1.0]]
            if k == n - 1:
                # the terminal node, evaluated on ζ_{N-1} (= x_N) with its own slacks
                path_n, node_cost_n, mp_n = node_terms(zk, w[lay.sigma(n)], pn)
                xdot = model.time_derivative(zk, uk, mp_n)
                residuals += [
                    sh * node_cost_n,
                    sh * w8["sqrt_terminal_sideslip"] * (
                        xdot[IX["sideslip_rad"]]
                        + w8["k_sideslip_1ps"] * zk[IX["sideslip_rad"]]),
                    sh * w8["sqrt_terminal_error"] * (
                        xdot[IX["e_m"]] + w8["k_error_1ps"] * zk[IX["e_m"]])]
                stage_g.append(path_n)
                stage_lb.append(path_lb)
                stage_ub.append(path_ub)
            row0 = sum(int(part.shape[0]) for part in g_parts)
            identity_rows += range(row0, row0 + (2 if k == 0 else 1) * NXA)
            g_parts += stage_g
            lbg += stage_lb
            ubg += stage_ub
        lbw, ubw = self._variable_bounds()
        g = ca.vertcat(*g_parts)
        R = ca.vertcat(*residuals)
        T = ca.sum1(ca.vertcat(*time_terms))
        J = ca.sumsqr(R) + T
        return {"x": w_scaled, "p": P, "f": J, "g": g, "residuals": R, "time": T,
                "identity_rows": np.asarray(identity_rows, dtype=int),
                "lbg": np.concatenate([np.atleast_1d(a) for a in lbg]),
                "ubg": np.concatenate([np.atleast_1d(a) for a in ubg]),
                "lbw": lbw / self.scale, "ubw": ubw / self.scale}

    @cached_property
    def compact(self) -> CompactNlp:
        """The same NLP with its identity rows eliminated (for IPOPT).

        SDIRK2 with γ = 1 − 1/√2 is stiffly accurate: its end state ζ_k *is* x_{k+1}, and
        the stage state carries u_{k−1}, which is u_{k−1} of the previous stage; X_0 is the
        parameter. The stage-wise form keeps them as variables tied by equality rows because
        structure-exploiting solvers need ``X_{k+1} = F(X_k, U_k)``; a general sparse
        interior point does not, and each such pair of a variable and a row only enlarges
        its KKT system (a third of it). Substituting them out gives the same problem with
        ``w_c`` = [x_k (k ≥ 1), u_k, ξ_k, σ_k].
        """
        nlp, lay = self.nlp, self.layout
        n = lay.n
        # every entry of the full w (scaled) as an entry of [w_c, X_0 / scale]
        source = np.full(lay.n_w, -1)
        fixed = np.zeros(lay.n_w, dtype=bool)
        fixed[lay.X(0)] = True
        for k in range(1, n + 1):
            fixed[lay.u_prev(k)] = True
        for k in range(n):
            fixed[lay.zeta(k)] = True
        keep = np.flatnonzero(~fixed)
        source[keep] = np.arange(len(keep))
        n_c = len(keep)
        source[lay.X(0)] = n_c + np.arange(NXA)
        for k in range(n):
            source[lay.zeta(k)] = source[lay.x(k + 1)]
            source[lay.u_prev(k + 1)] = source[lay.u(k)]
        # (the scales of ζ_k and x_{k+1}, u_{k-1} and u_k agree, so the scaled values do)
        w_c = ca.SX.sym("w_c", n_c)
        P = nlp["p"]
        x0_scaled = P[:NXA] / ca.DM(self.scale[lay.X(0)])
        w_full = ca.vertcat(w_c, x0_scaled)[source.tolist()]
        rows = np.setdiff1d(np.arange(nlp["g"].shape[0]), nlp["identity_rows"])
        f, g = ca.substitute([nlp["f"], nlp["g"][rows.tolist()]], [nlp["x"]], [w_full])
        return CompactNlp(nlp={"x": w_c, "p": P, "f": f, "g": g, "lbw": nlp["lbw"][keep],
                               "ubw": nlp["ubw"][keep], "lbg": nlp["lbg"][rows],
                               "ubg": nlp["ubg"][rows]},
                          keep=keep, source=source, x0_scale=self.scale[lay.X(0)])

    @cached_property
    def scale(self) -> np.ndarray:
        """Typical magnitude of every entry of ``w`` (the NLP works on ``w / scale``)."""
        lay = self.layout
        out = np.ones(lay.n_w)
        for k in range(lay.n + 1):
            out[lay.x(k)] = _STATE_SCALE
            out[lay.u_prev(k)] = _INPUT_SCALE
            out[lay.sigma(k)] = _SLACK_SCALE
            if k < lay.n:
                out[lay.u(k)] = _INPUT_SCALE
                out[lay.xi(k)] = _STATE_SCALE
                out[lay.zeta(k)] = _STATE_SCALE
        return out

    def _variable_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        v, lay = self.vehicle, self.layout
        lb_x = np.full(NX, -np.inf)
        ub_x = np.full(NX, np.inf)
        for name, lo, hi in (
            ("speed_mps", 1.0, 120.0),
            ("rear_wheel_speed_radps", 0.0, self.powertrain.top_wheel_speed_radps()),
            ("steer_rad", -v.steering.max_angle_rad, v.steering.max_angle_rad),
            ("drive_torque_nm", 0.0, np.inf),
            ("brake_torque_front_nm", -v.brakes.max_torque_front_nm, 0.0),
            ("brake_torque_rear_nm", -v.brakes.max_torque_rear_nm, 0.0),
        ):
            lb_x[IX[name]], ub_x[IX[name]] = lo, hi
        lim_u = np.array([v.steering.max_rate_radps, v.powertrain.drive_torque_rate_max_nmps,
                          v.brakes.max_rate_nmps, v.brakes.max_rate_nmps])
        lbw = np.full(lay.n_w, -np.inf)
        ubw = np.full(lay.n_w, np.inf)
        for k in range(lay.n + 1):
            if k > 0:  # X_0 is fixed by an equality; its bounds could make it infeasible
                lbw[lay.x(k)], ubw[lay.x(k)] = lb_x, ub_x
            lbw[lay.sigma(k)] = 0.0
            if k < lay.n:
                lbw[lay.u(k)], ubw[lay.u(k)] = -lim_u, lim_u
                lbw[lay.xi(k)], ubw[lay.xi(k)] = lb_x, ub_x
                lbw[lay.zeta(k)], ubw[lay.zeta(k)] = lb_x, ub_x
        return lbw, ubw

    def objective_function(self) -> ca.Function:
        """``(w / scale, P) -> J`` for comparing solutions."""
        nlp = self.nlp
        return ca.Function("nmpc_objective", [nlp["x"], nlp["p"]], [nlp["f"]])


_STATE_SCALE = np.array([1.0, 30.0, 0.1, 100.0, 5.0, 0.2, 3000.0, 0.2, 3000.0, 3000.0, 3000.0])
_INPUT_SCALE = np.array([0.5, 20000.0, 40000.0, 40000.0])
_SLACK_SCALE = np.array([0.1, 0.01, 0.01, 0.01, 0.01])
_STAGE_STATE_SCALE = np.concatenate([_STATE_SCALE, _INPUT_SCALE])


def node_positions(s0: float, steps: np.ndarray) -> np.ndarray:
    """Arc lengths of the horizon's nodes starting at ``s0``."""
    return s0 + np.concatenate([[0.0], np.cumsum(steps)])


#: the reference in P: a_y, V, τ_bf, τ_br at the nodes; a_y, τ̇_bf, τ̇_br at the stages
_REFERENCE_COLUMNS = ("ay_mps2", "speed_mps", "brake_torque_front_nm", "brake_torque_rear_nm",
                      "brake_torque_rate_front_nmps", "brake_torque_rate_rear_nmps")


def settings_vector(settings: NmpcSettings) -> np.ndarray:
    """The settings block of ``P`` (``SETTING_NAMES``) of ``settings``."""
    values = {"mu_limit": settings.mu_limit, "max_sideslip_rad": settings.max_sideslip_rad,
              **{name: getattr(settings.weights, name) for name in WEIGHT_NAMES}}
    return np.array([float(values[name]) for name in SETTING_NAMES])


def fill_parameters(problem: NmpcProblem, *, x0: np.ndarray, u_prev: np.ndarray, s0: float,
                    mu_front: float, mu_rear: float, road: RoadSampler,
                    margin_m: float) -> np.ndarray:
    """The numeric parameter vector for a solve starting at arc length ``s0``; the track and
    the reference along the horizon from ``road`` (:class:`lapkit.road.RoadSampler`)."""
    lay, st = problem.layout, problem.settings
    P = np.zeros(lay.n_p)
    P[:NX], P[NX:NX + NU] = x0, u_prev
    g0 = NX + NU
    ratio = st.static_brake_ratio
    P[g0:g0 + 6] = [mu_front, mu_rear, float(st.tau_bb), float(st.load_transfer),
                    0.0 if ratio is None else 1.0, 0.0 if ratio is None else ratio]
    P[SETTINGS_P:GLOBAL_P] = settings_vector(st)
    s_nodes = node_positions(s0, problem.steps)
    s_stage = s_nodes[:-1] + GAMMA * problem.steps
    s_all = np.concatenate([s_nodes, s_stage])
    track = road.track_at(s_all, *ROAD, "width_left_m", "width_right_m")
    n1 = lay.n + 1
    ref = road.reference(s_all, *_REFERENCE_COLUMNS)
    ref_n, ref_s = ref[:n1, :4], ref[n1:, [0, 4, 5]]
    wl, wr = track[:n1, 4], track[:n1, 5]
    node = np.column_stack([track[:n1, :4], ref_n[:, 0], -(wr - margin_m), wl - margin_m,
                            ref_n[:, 1:]])
    stage = np.column_stack([track[n1:, :4], ref_s])
    # the node blocks, then the stage blocks, each contiguous (Layout.node_p, stage_p)
    p0, q0 = lay.node_p(0).start, lay.stage_p(0).start
    P[p0:p0 + n1 * NODE_P] = node.ravel()
    P[q0:q0 + lay.n * STAGE_P] = stage.ravel()
    return P
