"""The full-lap minimum-time optimal control problem (paper section III, "reference").

Periodic, in the spatial domain, on the 11-state model of :mod:`lapkit.model`:

    min  Σ_k ∫ ds / ṡ  (+ small regularisation of input changes and front slip angle)
    s.t. SDIRK2 steps of dx/ds = f(x, u, p(s))                (lapkit.ocp.transcription)
         x_N = x_0                                            (closed lap)
         (F_x² + F_y²) ≤ (μ_lim μ F_z)²  on each axle          (load transfer + topology in F_z)
         −w_R + m ≤ e ≤ w_L − m  (m: half the body width + clearance)
         τ ≤ τ_max(ω_r)  (engine torque/power through the best gear)
         τ_brake,f ≤ τ_brake,r ≤ 0,  τ_brake,f ≥ −max_f,  |δ| ≤ δ_max, 0 ≤ τ
         |u| ≤ slew limits

The chassis layer's lateral brake split uses the reference's own lateral acceleration as its
feed-forward (``a_y,ff = a_y(x)``), which is what the NMPC will later be fed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import casadi as ca
import numpy as np

from lapkit.errors import LapkitError
from lapkit.model import IP, IX, NP, NU, NX, OUTPUT_NAMES, VehicleModel, default_parameters
from lapkit.ocp.transcription import GAMMA, sdirk2_residuals
from lapkit.reference.qss import qss_speed_profile
from lapkit.vehicle import PowertrainModel, VehicleParams

#: Typical magnitudes used to scale the decision variables to O(1).
STATE_SCALE = np.array([1.0, 30.0, 0.1, 100.0, 5.0, 0.2, 3000.0, 0.2, 3000.0, 3000.0, 3000.0])
INPUT_SCALE = np.array([0.5, 20000.0, 40000.0, 40000.0])
TRACK_FIELDS = ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm")
#: IPOPT's default initial barrier parameter, also the cap of the adaptive barrier (``_solve``).
IPOPT_MU_INIT = 0.1


class ReferenceSolveError(LapkitError):
    """IPOPT did not find a valid reference; carries where along s it failed."""

    def __init__(self, message: str, *, status: str, worst_s_m: float | None) -> None:
        self.status = status
        self.worst_s_m = worst_s_m
        super().__init__(message)


@dataclass(frozen=True)
class ReferenceSettings:
    """Settings of the reference OCP (units in names)."""

    ds_m: float = 3.0
    mu_limit: float = 0.95
    mu_front: float | None = None  #: None: the vehicle's nominal value
    mu_rear: float | None = None
    #: kept from the edge in addition to half the body width. 0.2 m more than the NMPC's
    #: (``NmpcSettings.edge_clearance_m``): a tracking buffer. A reference that rides the
    #: NMPC's own bound leaves no room for tracking error; the closed loop then pays every
    #: centimetre beyond it with a brake-pulse correction (16 % slower over s 1000–1150 m of
    #: Thunderhill West; 0.7 % faster than the reference with the buffer, docs/reference.md).
    edge_clearance_m: float = 0.4
    tau_bb: bool = True
    load_transfer: bool = True
    max_sideslip_rad: float = 0.25
    weight_input_change: float = 1e-4  #: on (Δu / u_scale)² per node
    weight_slip_angle_front: float = 1e-3  #: on α_f² per metre (paper: convergence aid)
    #: on (τ − τ_bf − τ_br)/3 kN m per metre: removes the degenerate "drive against the
    #: brakes" directions (same net wheel torque) that an interior point would centre in
    weight_actuation: float = 1e-5
    #: on (τ/3 kN m)(−(τ_bf + τ_br)/3 kN m) per metre: no driving against the brakes. Without
    #: it the optimiser uses the chassis layer's brake split plus drive torque as a yaw-moment
    #: actuator (0.4 s on Thunderhill West), which the paper's hierarchy does not intend.
    weight_drive_brake_overlap: float = 1e-2
    max_iter: int = 1500
    threads: int = 2  #: CasADi map parallelism for function/derivative evaluation
    ipopt_options: dict = field(default_factory=dict)  #: extra IPOPT options (overrides)
    initial_guess: str = "point_mass"  #: "point_mass" racing line, or "qss" on the centreline
    coarse_to_fine: bool = True  #: below 4.5 m, first solve at twice the step (faster)
    tol: float = 1e-6

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class SolveOutcome:
    """Raw solution of the OCP on its grid."""

    s_m: np.ndarray
    states: np.ndarray  # (N, NX)
    inputs: np.ndarray  # (N, NU), input on the interval starting at s_k
    params: np.ndarray  # (N, NP) at the nodes
    interval_time_s: np.ndarray  # (N,) time to cover each interval

    @property
    def lap_time_s(self) -> float:
        return float(np.sum(self.interval_time_s))
    status: str
    success: bool
    iterations: int
    wall_time_s: float
    initial_guess: str = "qss"


class _IterationCallback(ca.Callback):
    """Calls ``report(iteration, objective)`` after each IPOPT iteration."""

    def __init__(self, n_x: int, n_g: int, report: Callable[[int, float], None]) -> None:
        ca.Callback.__init__(self)
        self.n_x, self.n_g, self.report, self.count = n_x, n_g, report, 0
        self.construct("lapkit_progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.n_x)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.n_g)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        self.count += 1
        self.report(self.count, float(arg[1]))
        return [0]


def _track_on_grid(track, s: np.ndarray) -> np.ndarray:
    return np.column_stack(track.at(s, *TRACK_FIELDS))


def _param_matrix(vehicle: VehicleParams, settings: ReferenceSettings, track_cols: np.ndarray):
    mu_f = vehicle.tyres.mu_front if settings.mu_front is None else settings.mu_front
    mu_r = vehicle.tyres.mu_rear if settings.mu_rear is None else settings.mu_rear
    base = np.array(default_parameters(vehicle, mu_front=mu_f, mu_rear=mu_r,
                                       tau_bb_on=float(settings.tau_bb),
                                       load_transfer_on=float(settings.load_transfer)))
    p = np.tile(base, (len(track_cols), 1))
    for j, name in enumerate(TRACK_FIELDS):
        p[:, IP[name]] = track_cols[:, j]
    return p


def _with_own_ay(model: VehicleModel, x, p):
    """Parameters with ``a_y,ff`` replaced by the model's own lateral acceleration."""
    ay = model.outputs(x, p)[OUTPUT_NAMES.index("ay_mps2")]
    return ca.vertcat(p[: IP["ay_ff_mps2"]], ay, p[IP["ay_ff_mps2"] + 1:])


def _states_along_path(vehicle: VehicleParams, h: float, speed, kappa_path, ax, grade, e, dphi
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Quasi-steady states and inputs for a car following a path of curvature ``kappa_path``
    at ``speed`` with longitudinal acceleration ``ax`` (linear bicycle for δ and β, static
    load transfer, brake split at the ideal ratio)."""
    c, t = vehicle.chassis, vehicle.tyres
    m, v = c.mass_kg, speed
    x = np.zeros((len(v), NX))
    x[:, IX["speed_mps"]] = v
    x[:, IX["e_m"]] = e
    x[:, IX["dphi_rad"]] = dphi
    x[:, IX["yaw_rate_radps"]] = v * kappa_path
    x[:, IX["rear_wheel_speed_radps"]] = v / t.radius_m
    x[:, IX["steer_rad"]] = np.clip(c.wheelbase_m * kappa_path, -vehicle.steering.max_angle_rad,
                                    vehicle.steering.max_angle_rad)
    x[:, IX["sideslip_rad"]] = kappa_path * (c.cg_to_rear_axle_m - c.cg_to_front_axle_m * m
                                             * v**2 / (c.wheelbase_m
                                                       * t.cornering_stiffness_rear_npr))
    force = m * ax - m * vehicle.gravity_mps2 * np.sin(grade)
    force += 0.5 * vehicle.resistance.air_density_kgpm3 * vehicle.resistance.drag_area_m2 * v**2
    drive_max = PowertrainModel(vehicle.powertrain).max_drive_torque_nm(v / t.radius_m)
    x[:, IX["drive_torque_nm"]] = np.minimum(np.clip(force, 0.0, None) * t.radius_m,
                                             0.97 * drive_max)
    brake = np.clip(force, None, 0.0) * t.radius_m
    front_share = c.cg_to_rear_axle_m / c.wheelbase_m + c.cg_height_m / c.wheelbase_m * np.clip(
        -ax / vehicle.gravity_mps2, 0.0, 1.0)
    x[:, IX["brake_torque_front_nm"]] = np.maximum(brake * front_share,
                                                   -vehicle.brakes.max_torque_front_nm)
    x[:, IX["brake_torque_rear_nm"]] = np.maximum(brake * (1 - front_share),
                                                  -vehicle.brakes.max_torque_rear_nm)
    x[:, IX["dfz_n"]] = c.cg_height_m / c.wheelbase_m * m * ax
    # inputs: rates that move each actuator state to the next node's value
    dt = h / np.maximum(v, 1.0)
    rate_states = [IX[k] for k in ("steer_rad", "drive_torque_nm", "brake_torque_front_nm",
                                   "brake_torque_rear_nm")]
    u = (np.roll(x[:, rate_states], -1, axis=0) - x[:, rate_states]) / dt[:, None]
    limits = np.array([vehicle.steering.max_rate_radps,
                       vehicle.powertrain.drive_torque_rate_max_nmps,
                       vehicle.brakes.max_rate_nmps, vehicle.brakes.max_rate_nmps])
    return x, np.clip(u, -0.95 * limits, 0.95 * limits)


def _friction_for_guess(vehicle: VehicleParams, settings: ReferenceSettings) -> float:
    mu_f = vehicle.tyres.mu_front if settings.mu_front is None else settings.mu_front
    mu_r = vehicle.tyres.mu_rear if settings.mu_rear is None else settings.mu_rear
    return 0.5 * (mu_f + mu_r)


def initial_guess(track, vehicle: VehicleParams, settings: ReferenceSettings, s: np.ndarray,
                  track_cols: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
    """States and inputs to start IPOPT from, and which guess was used.

    ``"point_mass"`` (default): the racing line and speed of the point-mass minimum-time lap
    (:mod:`lapkit.reference.point_mass`, seconds to solve), which already uses the track
    width; ``"qss"``, or if the point-mass solve fails: the forward-backward QSS speed
    profile on the centreline.
    """
    h = s[1] - s[0]
    arrays = {name: track_cols[:, j] for j, name in enumerate(TRACK_FIELDS)}
    mu = _friction_for_guess(vehicle, settings)
    if settings.initial_guess == "point_mass":
        from lapkit.reference.point_mass import solve_point_mass_lap

        try:
            pm = solve_point_mass_lap(track, vehicle, mu_limit=settings.mu_limit, mu=mu,
                                      ds_m=h, edge_clearance_m=settings.edge_clearance_m)
        except LapkitError:
            pm = None
        if pm is not None:
            L = track.length_m
            grid = np.append(pm.s_m, L)

            def on_grid(values):
                return np.interp(s, grid, np.append(values, values[0]))

            e, dphi, v, ax = (on_grid(a) for a in (pm.e_m, pm.dphi_rad, pm.speed_mps,
                                                    pm.ax_mps2))
            kappa = arrays["curvature_1pm"]
            ddphi = (np.roll(dphi, -1) - np.roll(dphi, 1)) / (2 * h)
            kappa_path = (kappa + ddphi) * np.cos(dphi) / (1.0 - kappa * e)
            x, u = _states_along_path(vehicle, h, v, kappa_path, ax, arrays["grade_rad"], e,
                                      dphi)
            return x, u, "point_mass"
    prof = qss_speed_profile(vehicle, arrays, h, mu_limit=settings.mu_limit, mu=mu)
    zeros = np.zeros_like(prof.speed_mps)
    x, u = _states_along_path(vehicle, h, prof.speed_mps, arrays["curvature_1pm"], prof.ax_mps2,
                              arrays["grade_rad"], zeros, zeros)
    return x, u, "qss"


def solve_min_time(track, vehicle: VehicleParams, settings: ReferenceSettings, *,
                   progress: Callable[[int, float], None] | None = None) -> SolveOutcome:
    """Build and solve the periodic minimum-time OCP on a closed track.

    With ``settings.coarse_to_fine`` (default) a grid finer than 4.5 m is first solved at
    twice the step; that solution, interpolated, starts the fine solve (with a small initial
    barrier parameter), which then needs far fewer iterations. The reported iterations and
    wall time cover both solves.
    """
    if not track.closed:
        raise LapkitError(f"track '{track.name}' is not a closed lap; the reference needs one")
    if not (settings.coarse_to_fine and settings.ds_m < 4.5):
        return _solve(track, vehicle, settings, progress=progress)
    start = time.perf_counter()
    coarse_settings = replace(settings, ds_m=2.0 * settings.ds_m, coarse_to_fine=False)
    coarse = _solve(track, vehicle, coarse_settings, progress=progress)
    fine_settings = replace(settings, ipopt_options={"mu_init": 1e-3,
                                                     **settings.ipopt_options})
    offset = coarse.iterations

    def fine_progress(iteration: int, objective: float) -> None:
        if progress is not None:
            progress(offset + iteration, objective)

    fine = _solve(track, vehicle, fine_settings, progress=fine_progress, warm=coarse)
    return replace(fine, iterations=coarse.iterations + fine.iterations,
                   wall_time_s=time.perf_counter() - start,
                   initial_guess=f"{coarse.initial_guess}, then the ds {coarse_settings.ds_m:g} m "
                                 "solution")


def _solve(track, vehicle: VehicleParams, settings: ReferenceSettings, *,
           progress: Callable[[int, float], None] | None = None,
           warm: SolveOutcome | None = None) -> SolveOutcome:
    """One IPOPT solve on the grid of ``settings.ds_m`` (from ``warm`` if given)."""
    start = time.perf_counter()
    n = max(round(track.length_m / settings.ds_m), 20)
    h = track.length_m / n
    s = np.arange(n) * h
    p_node = _param_matrix(vehicle, settings, _track_on_grid(track, s))
    p_stage = _param_matrix(vehicle, settings, _track_on_grid(track, s + GAMMA * h))
    p_end = np.roll(p_node, -1, axis=0)
    widths = np.column_stack(track.at(s, "width_left_m", "width_right_m"))

    model = VehicleModel(vehicle)
    pt = PowertrainModel(vehicle.powertrain)
    tau_max = pt.max_drive_torque_function

    sx, su = ca.DM(STATE_SCALE), ca.DM(INPUT_SCALE)
    xs0, xis, xs1 = (ca.SX.sym(nm, NX) for nm in ("x0", "xi", "x1"))
    us = ca.SX.sym("u", NU)
    ps_stage, ps_end = ca.SX.sym("ps", NP), ca.SX.sym("pe", NP)

    def f(x, u, p):
        return model.spatial_derivative(x, u, _with_own_ay(model, x, p))

    x0, xi, x1, u = xs0 * sx, xis * sx, xs1 * sx, us * su
    residual = sdirk2_residuals(f, x0, xi, x1, u, ps_stage, ps_end, h) / ca.vertcat(sx, sx)
    sdot_stage = model.progress_rate(xi, ps_stage)
    sdot_end = model.progress_rate(x1, ps_end)
    time_cost = h * ((1.0 - GAMMA) / sdot_stage + GAMMA / sdot_end)
    interval = ca.Function("interval", [xs0, xis, xs1, us, ps_stage, ps_end],
                           [residual, time_cost])

    xn, pn = ca.SX.sym("xn", NX), ca.SX.sym("pn", NP)
    x_node = xn * sx
    y = model.outputs(x_node, pn)
    out = {name: y[i] for i, name in enumerate(OUTPUT_NAMES)}
    mu_f, mu_r = pn[IP["mu_front"]], pn[IP["mu_rear"]]
    lim2 = settings.mu_limit**2
    path = ca.vertcat(
        (out["fx_front_n"] ** 2 + out["fy_front_n"] ** 2) / (mu_f * out["fz_front_n"]) ** 2
        - lim2,
        (out["fx_rear_n"] ** 2 + out["fy_rear_n"] ** 2) / (mu_r * out["fz_rear_n"]) ** 2 - lim2,
        (x_node[IX["drive_torque_nm"]] - tau_max(x_node[IX["rear_wheel_speed_radps"]]))
        / STATE_SCALE[IX["drive_torque_nm"]],
        (x_node[IX["brake_torque_rear_nm"]] - x_node[IX["brake_torque_front_nm"]])
        / STATE_SCALE[IX["brake_torque_rear_nm"]],
    )
    actuation = (x_node[IX["drive_torque_nm"]] - x_node[IX["brake_torque_front_nm"]]
                 - x_node[IX["brake_torque_rear_nm"]]) / 3000.0
    overlap = (x_node[IX["drive_torque_nm"]] / 3000.0) * (
        -(x_node[IX["brake_torque_front_nm"]] + x_node[IX["brake_torque_rear_nm"]]) / 3000.0)
    slip_cost = h * (settings.weight_slip_angle_front * out["slip_angle_front_rad"] ** 2
                     + settings.weight_actuation * actuation
                     + settings.weight_drive_brake_overlap * overlap)
    node = ca.Function("node", [xn, pn], [path, slip_cost])

    X = ca.MX.sym("X", NX, n)
    XI = ca.MX.sym("XI", NX, n)
    U = ca.MX.sym("U", NU, n)
    X_next = ca.horzcat(X[:, 1:], X[:, :1])
    parallel = ("thread", 2) if settings.threads > 1 else ("serial",)
    res, tcost = interval.map(n, *parallel)(X, XI, X_next, U, p_stage.T, p_end.T)
    path_g, scost = node.map(n, *parallel)(X, p_node.T)
    du = ca.horzcat(U[:, 1:], U[:, :1]) - U
    objective = (ca.sum2(tcost) + ca.sum2(scost)
                 + settings.weight_input_change * ca.sumsqr(du))
    g = ca.vertcat(ca.vec(res), ca.vec(path_g))
    n_dyn, n_path = res.numel(), path_g.numel()
    w = ca.vertcat(ca.vec(X), ca.vec(XI), ca.vec(U))

    # bounds
    lbx_state, ubx_state = _state_bounds(vehicle, settings)
    lbx = np.tile(lbx_state, (n, 1))
    ubx = np.tile(ubx_state, (n, 1))
    margin = 0.5 * vehicle.chassis.body_width_m + settings.edge_clearance_m
    lbx[:, IX["e_m"]] = -(widths[:, 1] - margin)
    ubx[:, IX["e_m"]] = widths[:, 0] - margin
    if np.any(lbx[:, IX["e_m"]] >= ubx[:, IX["e_m"]]):
        raise LapkitError(f"track '{track.name}' is narrower than the car plus clearance "
                          f"somewhere (needs > {2 * margin:.2f} m)")
    lim_u = np.array([vehicle.steering.max_rate_radps,
                      vehicle.powertrain.drive_torque_rate_max_nmps,
                      vehicle.brakes.max_rate_nmps, vehicle.brakes.max_rate_nmps])
    lb_w = np.concatenate([(lbx / STATE_SCALE).T.ravel(order="F"),
                           (np.tile(lbx_state, (n, 1)) / STATE_SCALE).T.ravel(order="F"),
                           np.tile(-lim_u / INPUT_SCALE, n)])
    ub_w = np.concatenate([(ubx / STATE_SCALE).T.ravel(order="F"),
                           (np.tile(ubx_state, (n, 1)) / STATE_SCALE).T.ravel(order="F"),
                           np.tile(lim_u / INPUT_SCALE, n)])
    # the stage states get the same e bounds as their interval's start, slightly relaxed
    xi_e = n * NX + np.arange(n) * NX + IX["e_m"]
    lb_w[xi_e] = np.minimum(lbx[:, IX["e_m"]], np.roll(lbx[:, IX["e_m"]], -1)) / STATE_SCALE[
        IX["e_m"]]
    ub_w[xi_e] = np.maximum(ubx[:, IX["e_m"]], np.roll(ubx[:, IX["e_m"]], -1)) / STATE_SCALE[
        IX["e_m"]]
    lbg = np.concatenate([np.zeros(n_dyn), np.full(n_path, -np.inf)])
    ubg = np.concatenate([np.zeros(n_dyn), np.zeros(n_path)])
    # path rows: [util_f, util_r, tau - tau_max] <= 0 and tau_br - tau_bf >= 0
    path_rows = n_dyn + np.arange(n) * 4
    lbg[path_rows + 3] = 0.0
    ubg[path_rows + 3] = np.inf

    if warm is None:
        x_guess, u_guess, guess_kind = initial_guess(track, vehicle, settings, s,
                                                     p_node[:, [IP[k] for k in TRACK_FIELDS]])
    else:
        x_guess, u_guess = _interpolate_periodic(warm, s, track.length_m)
        guess_kind = "coarse"
    x_guess = np.clip(x_guess, lbx, ubx)
    xi_guess = np.clip(_interpolate_periodic(warm, s + GAMMA * h, track.length_m)[0]
                       if warm is not None
                       else 0.5 * (x_guess + np.roll(x_guess, -1, axis=0)), lbx, ubx)
    w0 = np.concatenate([(x_guess / STATE_SCALE).ravel(), (xi_guess / STATE_SCALE).ravel(),
                         (u_guess / INPUT_SCALE).ravel()])

    # The adaptive barrier may not rise above where it starts (mu_max = mu_init). Left free
    # (IPOPT's mu_max is 1e5), its oracle pushed mu up by orders of magnitude early on and the
    # iterate drifted far into the interior (slow laps), then took ~50 iterations to come
    # back. Thunderhill West, 0.4 m clearance: in the warm-started 3 m solve mu went from 1e-6
    # to 8e-3 at iteration 6, the objective to 118 s (73 iterations; 20 with the cap); from
    # the point-mass guess at 6 m to mu = 13 (120 iterations; 63 with the cap). At 0.3 m it
    # reached mu = 25 and led into a rear wheel spin at s = 2086 m, past the Fiala saturation
    # slip where the friction row is flat in the slip: the restoration phase stopped there
    # (Infeasible_Problem_Detected; converges in 89 with the cap). docs/reference.md.
    mu_init = settings.ipopt_options.get("mu_init", IPOPT_MU_INIT)
    opts = {
        "expand": False,
        "print_time": False,
        "ipopt": {
            "print_level": 0,
            "max_iter": settings.max_iter,
            "tol": settings.tol,
            "acceptable_tol": 1e-4,
            "acceptable_iter": 10,
            "mu_strategy": "adaptive",
            "mu_init": mu_init,
            "mu_max": mu_init,
            "linear_solver": "mumps",
            "sb": "yes",
            **settings.ipopt_options,
        },
    }
    callback = None
    if progress is not None:
        callback = _IterationCallback(w.numel(), g.numel(), progress)
        opts["iteration_callback"] = callback
    solver = ca.nlpsol("reference", "ipopt", {"x": w, "f": objective, "g": g}, opts)
    sol = solver(x0=w0, lbx=lb_w, ubx=ub_w, lbg=lbg, ubg=ubg)
    stats = solver.stats()
    wopt = np.asarray(sol["x"]).ravel()
    # IPOPT relaxes bounds by ~1e-8 (scaled); clip so that e.g. brake torques are exactly <= 0
    states = np.clip(wopt[: n * NX].reshape(n, NX) * STATE_SCALE, lbx, ubx)
    inputs = np.clip(wopt[2 * n * NX:].reshape(n, NU) * INPUT_SCALE, -lim_u, lim_u)
    interval_time = np.asarray(ca.Function("tc", [w], [tcost])(wopt)).ravel()
    status = str(stats.get("return_status", "unknown"))
    success = bool(stats.get("success", False)) or status == "Solved_To_Acceptable_Level"
    outcome = SolveOutcome(s, states, inputs, p_node, interval_time, status, success,
                           int(stats.get("iter_count", -1)), time.perf_counter() - start,
                           guess_kind)
    if not success:
        gval = np.asarray(sol["g"]).ravel()
        worst = _worst_location(gval, lbg, ubg, n_dyn, n)
        raise ReferenceSolveError(
            f"reference did not converge on '{track.name}' (IPOPT: {status}, "
            f"{outcome.iterations} iterations); worst violation at s = {s[worst]:.0f} m",
            status=status, worst_s_m=float(s[worst]))
    return outcome


def _interpolate_periodic(outcome: SolveOutcome, s: np.ndarray, length_m: float):
    """States (linear) and inputs (piecewise constant) of a solution at arc lengths ``s``."""
    grid = np.append(outcome.s_m, length_m)
    sw = np.mod(s, length_m)
    x = np.column_stack([np.interp(sw, grid, np.append(col, col[0]))
                         for col in outcome.states.T])
    idx = np.clip(np.searchsorted(outcome.s_m, sw, side="right") - 1, 0, len(outcome.s_m) - 1)
    return x, outcome.inputs[idx]


def _state_bounds(vehicle: VehicleParams, settings: ReferenceSettings):
    lb = np.full(NX, -np.inf)
    ub = np.full(NX, np.inf)
    top = PowertrainModel(vehicle.powertrain).top_wheel_speed_radps()
    for name, lo, hi in (
        ("speed_mps", 2.0, 120.0),
        ("sideslip_rad", -settings.max_sideslip_rad, settings.max_sideslip_rad),
        ("rear_wheel_speed_radps", 0.0, top),
        ("dphi_rad", -1.0, 1.0),
        ("steer_rad", -vehicle.steering.max_angle_rad, vehicle.steering.max_angle_rad),
        ("drive_torque_nm", 0.0, np.inf),
        ("brake_torque_front_nm", -vehicle.brakes.max_torque_front_nm, 0.0),
        ("brake_torque_rear_nm", -vehicle.brakes.max_torque_rear_nm, 0.0),
    ):
        lb[IX[name]], ub[IX[name]] = lo, hi
    return lb, ub


def _worst_location(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray, n_dyn: int, n: int) -> int:
    """Node index of the largest constraint violation of the last iterate."""
    violation = np.maximum(lbg - g, 0.0) + np.maximum(g - ubg, 0.0)
    dyn = violation[:n_dyn].reshape(n, 2 * NX).max(axis=1)
    path = violation[n_dyn:].reshape(n, 4).max(axis=1)
    return int(np.argmax(np.maximum(dyn, path)))
