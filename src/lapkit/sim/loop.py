"""The closed loop: plant at 500 Hz, low-level layer at 100 Hz, UKF at 62.5 Hz, NMPC at 20 Hz.

Timing (docs/simulator.md §2). The NMPC is called at ``t_k`` with the measurement of ``t_k``;
:meth:`lapkit.nmpc.Nmpc.plan` integrates it ``t_lookahead`` (50 ms) ahead and plans from there.
The new plan is **activated at ``t_k + t_lookahead``** — the time the paper budgets for the
solve — and until then the low-level layer keeps following the previous plan (which covers
that stretch: it is 120 m long). The real solve time is measured and recorded but does not
stall simulated time; solves longer than the budget are counted (``overruns``).

Low level (100 Hz): the actuator targets of the active plan at the current ``s``
(states linear in ``s``, rates piecewise constant — the same rule as ``Nmpc.command``), with
the plan's rates used to lead the actuator lags (``target + T_lag · rate``); the gear from the
powertrain's logic (with a 0.3 s minimum between shifts) and the drive torque clipped to what
the engine gives in that gear.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from lapkit.model import IX, NX, STATE_NAMES
from lapkit.model.wheel_speed import rear_wheel_speed
from lapkit.plans import PlansInForce
from lapkit.sim.friction import FrictionProfile, constant
from lapkit.sim.plant import NPP, PP, PX, CompiledStep, Plant, PlantSettings
from lapkit.ukf.settings import UKF_INPUT_NAMES
from lapkit.vehicle.powertrain import PowertrainModel

STATUS_CODES = {"Solve_Succeeded": 0, "Solved_To_Acceptable_Level": 1,
                "Maximum_Iterations_Exceeded": 2, "Infeasible_Problem_Detected": 3,
                "Restoration_Failed": 4}


@dataclass(frozen=True)
class NoiseSettings:
    """Sensor noise (1 σ), seeded. OxTS RT3000-like figures."""

    position_m: float = 0.02
    velocity_mps: float = 0.02
    speed_mps: float = 0.05  #: on the UKF's V
    yaw_rate_radps: float = 0.005
    sideslip_rad: float = 0.002
    angle_rad: float = 0.001
    accel_mps2: float = 0.05
    wheel_speed_radps: float = 0.05
    steer_rad: float = 0.0005


#: UKF process-noise spectral densities of (r, V, β, μ_f, μ_r) and initial friction variance
#: tuned on plant logs (``lapkit.ukf.tune``, L-BFGS-B, 1000 m of Thunderhill West with the
#: initial guesses 1.15, 0.7 and nominal; docs/simulator.md §2). The filter trusts the lateral
#: dynamics more and the speed dynamics less than the defaults tuned on the 11-state model.
PLANT_TUNED_UKF_PSD: tuple[float, float, float, float, float] = (8.4e-4, 2.0e-2, 5.6e-7,
                                                                 1.5e-6, 2.4e-6)
#: The tuning put the initial friction variance at its bound (0.1, fast convergence from the
#: dataset's 0.7 / 1.15 guesses); online that lets the first seconds of a flying start throw
#: the front estimate to 1.3, so the simulator keeps the default 0.01 (docs/simulator.md §2).
PLANT_TUNED_UKF_VARIANCE = None


@dataclass(frozen=True)
class SimSettings:
    """One closed-loop run."""

    laps: float = 2.0
    controller: str = "adaptive"  #: "adaptive" (UKF feeds the NMPC) or "fixed"
    mu_init: float | None = None  #: initial friction guess of UKF and NMPC (None: nominal)
    mu_limit: float = 0.95
    solver: str = "ipopt-warm"
    seed: int = 0
    nmpc_rate_hz: float = 20.0
    ukf_rate_hz: float = 62.5
    lowlevel_rate_hz: float = 100.0
    log_rate_hz: float = 100.0
    plant_dt_s: float = 0.002
    max_time_s: float | None = None  #: stop after this much simulated time
    distance_m: float | None = None  #: stop after this distance (overrides laps)
    s0_m: float = 0.0
    shift_min_interval_s: float = 0.3
    lead_actuator_lags: bool = True
    #: The one rear wheel speed of the controller's model, from the two measured ones:
    #: "load-weighted" (by the estimated wheel loads, :func:`rear_wheel_speed`) or "mean".
    rear_wheel_speed: str = "load-weighted"
    #: UKF torque inputs: the actual axle torques after ABS / traction control (what the
    #: torque and brake-pressure sensors report; True) or the actuator states (False).
    ukf_actual_torques: bool = True
    #: UKF noise: process-noise PSDs and initial friction variance (None: ``UkfSettings``'s
    #: defaults, tuned on the 11-state model).
    ukf_process_noise_psd: tuple[float, ...] | None = PLANT_TUNED_UKF_PSD
    ukf_initial_friction_variance: float | None = PLANT_TUNED_UKF_VARIANCE
    noise: NoiseSettings = field(default_factory=NoiseSettings)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class SimResult:
    """Everything recorded: 100 Hz samples, one row per solve, per UKF step, and metadata."""

    samples: dict[str, np.ndarray]
    solves: dict[str, np.ndarray]
    ukf: dict[str, np.ndarray]
    meta: dict


class Rates:
    """Integer tick counts of each layer on the plant's step."""

    def __init__(self, s: SimSettings) -> None:
        def ticks(rate):
            n = round(1.0 / (rate * s.plant_dt_s))
            if abs(n * rate * s.plant_dt_s - 1.0) > 1e-6:
                raise ValueError(f"rate {rate} Hz is not a multiple of the plant step")
            return n
        self.nmpc, self.ukf = ticks(s.nmpc_rate_hz), ticks(s.ukf_rate_hz)
        self.low, self.log = ticks(s.lowlevel_rate_hz), ticks(s.log_rate_hz)


class LowLevel:
    """Gear logic, engine envelope, actuator targets (100 Hz)."""

    def __init__(self, vehicle, plant_settings: PlantSettings, settings: SimSettings) -> None:
        self.v = vehicle
        self.pt = PowertrainModel(vehicle.powertrain)
        self.lags = np.array([plant_settings.steer_lag_s, plant_settings.drive_lag_s,
                              plant_settings.brake_lag_s, plant_settings.brake_lag_s])
        self.lead = settings.lead_actuator_lags
        self.min_shift = settings.shift_min_interval_s
        self.gear = 1
        self.last_shift_t = -1e9

    def command(self, x_target: np.ndarray, u_target: np.ndarray, omega_rear: float,
                t: float) -> dict:
        want = int(self.pt.select_gear(max(omega_rear, 0.1))[0])
        if want != self.gear and t - self.last_shift_t >= self.min_shift:
            self.gear, self.last_shift_t = want, t
        return actuator_command(self.v, self.pt, x_target, u_target, gear=self.gear,
                                omega_rear=omega_rear, lags_s=self.lags if self.lead else None)


def actuator_command(vehicle, powertrain: PowertrainModel, x_target: np.ndarray,
                     u_target: np.ndarray, *, gear: int, omega_rear: float,
                     lags_s: np.ndarray | None) -> dict:
    """The low level's actuator commands from a plan's targets at the current s: the plan's
    actuator states (δ, τ, τ_brake,f, τ_brake,r), led by ``lags_s · rate`` when ``lags_s`` is
    given, clipped to the steering range, the engine envelope in ``gear`` and brakes ≤ 0."""
    act = np.asarray(x_target, float)[7:11].copy()
    if lags_s is not None:
        act = act + lags_s * np.asarray(u_target, float)
    by_gear = powertrain.drive_torque_by_gear_nm(max(omega_rear, 0.1))[0]
    tau_max = float(by_gear[gear - 1])
    steer = float(np.clip(act[0], -vehicle.steering.max_angle_rad,
                          vehicle.steering.max_angle_rad))
    drive = float(np.clip(act[1], 0.0, tau_max))
    bf = float(np.clip(act[2], -vehicle.brakes.max_torque_front_nm, 0.0))
    br = float(np.clip(act[3], -vehicle.brakes.max_torque_rear_nm, 0.0))
    ratio = powertrain.overall_ratios[gear - 1]
    eff = vehicle.powertrain.driveline_efficiency
    return {"steer_cmd_rad": steer, "drive_torque_cmd_nm": drive,
            "brake_torque_front_cmd_nm": bf, "brake_torque_rear_cmd_nm": br,
            "gear": gear, "engine_torque_cmd_nm": drive / (ratio * eff),
            "engine_speed_radps": max(omega_rear, 0.0) * ratio}


class Road:
    """Dense tables of the track (np.interp is far cheaper than a spline call per step)."""

    FIELDS = ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm")

    def __init__(self, track, reference=None, step_m: float = 0.25) -> None:
        self.track = track
        self.L = track.length_m
        self.s = np.linspace(0.0, self.L, int(self.L / step_m) + 1)
        self.tab = np.column_stack(track.at(self.s, *self.FIELDS))
        self.ay = (reference.at(self.s, "ay_mps2")[:, 0] if reference is not None
                   else np.zeros_like(self.s))

    def at(self, s: float) -> tuple[float, float, float, float, float]:
        sw = s % self.L
        vals = [float(np.interp(sw, self.s, self.tab[:, j])) for j in range(4)]
        return (*vals, float(np.interp(sw, self.s, self.ay)))


def model_state(xp: np.ndarray) -> np.ndarray:
    """The controller's 11 states from the plant state (truth)."""
    vx, vy = xp[PX["vx_mps"]], xp[PX["vy_mps"]]
    beta = math.atan2(vy, vx)
    x = np.zeros(NX)
    x[IX["yaw_rate_radps"]] = xp[PX["yaw_rate_radps"]]
    x[IX["speed_mps"]] = math.hypot(vx, vy)
    x[IX["sideslip_rad"]] = beta
    x[IX["rear_wheel_speed_radps"]] = 0.5 * (xp[PX["omega_rl_radps"]] + xp[PX["omega_rr_radps"]])
    x[IX["e_m"]] = xp[PX["e_m"]]
    x[IX["dphi_rad"]] = xp[PX["dpsi_rad"]] + beta
    x[IX["dfz_n"]] = xp[PX["dfz_n"]]
    for name in STATE_NAMES[7:]:
        x[IX[name]] = xp[PX[name]]
    return x


def record_sample(samples: dict[str, list], t: float, cmd: dict, xp: np.ndarray,
                  p: np.ndarray, **extra: float) -> None:
    """Append one logged sample to ``samples`` (column → values): the time, gear and
    engine command of ``cmd``, then ``extra`` columns, then the plant state ``xp`` and its
    inputs ``p`` by their ``PX``/``PP`` names."""
    row = {"t_s": t, "gear": cmd["gear"], "engine_torque_cmd_nm": cmd["engine_torque_cmd_nm"],
           "engine_speed_radps": cmd["engine_speed_radps"], **extra}
    row.update({name: float(xp[i]) for name, i in PX.items()})
    row.update({name: float(p[i]) for name, i in PP.items()})
    for key, value in row.items():
        samples.setdefault(key, []).append(value)


def simulate_closed_loop(vehicle, track, reference, settings: SimSettings | None = None, *,
                         friction: FrictionProfile | None = None,
                         plant_settings: PlantSettings | None = None,
                         progress: Callable[[dict], None] | None = None,
                         nmpc=None) -> SimResult:
    """Drive ``settings.laps`` laps (or ``distance_m``) of ``track`` with the NMPC (+ UKF)."""
    from lapkit.nmpc import Nmpc, NmpcSettings
    from lapkit.ukf import FrictionUKF, UkfSettings

    st = settings or SimSettings()
    if st.controller not in ("adaptive", "fixed"):
        raise ValueError("controller must be 'adaptive' or 'fixed'")
    if st.rear_wheel_speed not in ("load-weighted", "mean"):
        raise ValueError("rear_wheel_speed must be 'load-weighted' or 'mean'")
    ps = plant_settings or PlantSettings(dt_s=st.plant_dt_s)
    friction = friction or constant(vehicle.tyres.mu_front, vehicle.tyres.mu_rear, "nominal")
    plant = Plant(vehicle, ps)
    step = CompiledStep(plant)
    axle_torques = plant.f_axle_torques
    rates = Rates(st)
    road = Road(track, reference)
    low = LowLevel(vehicle, ps, st)
    ctl = nmpc or Nmpc(vehicle, track, reference, NmpcSettings(mu_limit=st.mu_limit),
                       config=st.solver)
    rng = np.random.default_rng(st.seed)
    nz = st.noise
    dt = st.plant_dt_s
    L = track.length_m

    # initial state: the reference at s0 (a flying start)
    xr = reference.states_at([st.s0_m])[0]
    xp = np.zeros(len(PX))
    V0, b0 = xr[IX["speed_mps"]], xr[IX["sideslip_rad"]]
    xp[PX["vx_mps"]], xp[PX["vy_mps"]] = V0 * math.cos(b0), V0 * math.sin(b0)
    xp[PX["yaw_rate_radps"]] = xr[IX["yaw_rate_radps"]]
    xp[PX["s_m"]] = st.s0_m
    xp[PX["e_m"]] = xr[IX["e_m"]]
    xp[PX["dpsi_rad"]] = xr[IX["dphi_rad"]] - b0
    for w in ("fl", "fr", "rl", "rr"):
        xp[PX[f"omega_{w}_radps"]] = V0 * math.cos(b0) / vehicle.tyres.radius_m
    xp[PX["dfz_n"]] = xr[IX["dfz_n"]]
    for name in STATE_NAMES[7:]:
        xp[PX[name]] = xr[IX[name]]

    mu_f0 = vehicle.tyres.mu_front if st.mu_init is None else st.mu_init
    mu_r0 = vehicle.tyres.mu_rear if st.mu_init is None else st.mu_init
    ukf_kw = {}
    if st.ukf_process_noise_psd is not None:
        ukf_kw["process_noise_psd"] = tuple(st.ukf_process_noise_psd)
    if st.ukf_initial_friction_variance is not None:
        ukf_kw["initial_friction_variance"] = float(st.ukf_initial_friction_variance)
    ukf = FrictionUKF(vehicle, UkfSettings(**ukf_kw))
    ukf.reset(xp[PX["yaw_rate_radps"]], V0, b0, mu_f0, mu_r0, dfz_n=float(xr[IX["dfz_n"]]))
    mu_ctl = [mu_f0, mu_r0]

    end_s = st.s0_m + (st.distance_m if st.distance_m is not None else st.laps * L)
    max_ticks = (int(st.max_time_s / dt) if st.max_time_s is not None
                 else int(10 * (end_s - st.s0_m) / 5.0 / dt))
    plan = PlansInForce(reference)  # the activated plans (newest first)
    pending: list[tuple[float, object]] = []
    cmd = None
    samples: dict[str, list] = {}
    solves: dict[str, list] = {k: [] for k in (
        "t_s", "s_m", "status", "status_code", "success", "iterations", "solve_time_s",
        "objective", "s0_m", "mu_front_used", "mu_rear_used", "plan_speed_mps",
        "plan_e_m", "plan_s_m")}
    ukf_rows: dict[str, list] = {k: [] for k in ("t_s", "mu_front_est", "mu_rear_est",
                                                 "mu_front_true", "mu_rear_true")}
    prev_ukf_inputs = None
    wall0 = time.perf_counter()
    budget = ctl.settings.lookahead_s
    overruns = 0
    tick = 0
    p = np.zeros(NPP)

    def measure(xp_, road_here, out_noise=True):
        x = model_state(xp_)
        if st.rear_wheel_speed == "load-weighted":
            kap_, grade_, bank_, dgrade_, _ay = road_here
            x[IX["rear_wheel_speed_radps"]] = rear_wheel_speed(
                xp_[PX["omega_rl_radps"]], xp_[PX["omega_rr_radps"]], vehicle,
                yaw_rate_radps=x[IX["yaw_rate_radps"]], speed_mps=x[IX["speed_mps"]],
                dfz_n=ukf.dfz_n, curvature_1pm=kap_, grade_rad=grade_, bank_rad=bank_,
                dgrade_1pm=dgrade_, roll_front_share=plant.roll_front)
        k = 1.0 if out_noise else 0.0
        x[IX["yaw_rate_radps"]] += k * nz.yaw_rate_radps * rng.standard_normal()
        x[IX["speed_mps"]] += k * nz.speed_mps * rng.standard_normal()
        x[IX["sideslip_rad"]] += k * nz.sideslip_rad * rng.standard_normal()
        x[IX["e_m"]] += k * nz.position_m * rng.standard_normal()
        x[IX["dphi_rad"]] += k * nz.angle_rad * rng.standard_normal()
        x[IX["rear_wheel_speed_radps"]] += k * nz.wheel_speed_radps * rng.standard_normal()
        return x

    while tick <= max_ticks:
        t = tick * dt
        s = float(xp[PX["s_m"]])
        kap, grade, bank, dgrade, ay_ff = road.at(s)
        mu_f, mu_r = friction.at(s)
        # -- NMPC (20 Hz) ---------------------------------------------------------------------
        if tick % rates.nmpc == 0:
            xm = measure(xp, (kap, grade, bank, dgrade, ay_ff))
            res = ctl.plan(xm, s, mu_ctl[0], mu_ctl[1])
            if res.solve_time_s > budget:
                overruns += 1
            pending.append((t + budget, res))
            for k_, v_ in (("t_s", t), ("s_m", s), ("status", res.status),
                           ("status_code", STATUS_CODES.get(res.status, 9)),
                           ("success", bool(res.success)), ("iterations", res.iterations),
                           ("solve_time_s", res.solve_time_s), ("objective", res.objective),
                           ("s0_m", res.s0_m), ("mu_front_used", mu_ctl[0]),
                           ("mu_rear_used", mu_ctl[1]),
                           ("plan_speed_mps", np.asarray(res.states)[:, IX["speed_mps"]]),
                           ("plan_e_m", np.asarray(res.states)[:, IX["e_m"]]),
                           ("plan_s_m", np.asarray(res.s_nodes_m))):
                solves[k_].append(v_)
        while pending and pending[0][0] <= t + 1e-9:
            done = pending.pop(0)[1]
            plan.push(done.s_nodes_m, done.states, done.inputs)
        # -- UKF (62.5 Hz) --------------------------------------------------------------------
        if tick % rates.ukf == 0:
            xm = measure(xp, (kap, grade, bank, dgrade, ay_ff))
            if st.ukf_actual_torques and cmd is not None:  # p holds this step's parameters
                torques = np.asarray(axle_torques(xp, p)).ravel()
            else:
                torques = xp[[PX["drive_torque_nm"], PX["brake_torque_front_nm"],
                              PX["brake_torque_rear_nm"]]]
            w = np.array([xm[IX["rear_wheel_speed_radps"]], xm[IX["e_m"]], xm[IX["dphi_rad"]],
                          xp[PX["steer_rad"]] + nz.steer_rad * rng.standard_normal(),
                          *torques, kap, grade, bank, dgrade, ay_ff])
            assert w.size == len(UKF_INPUT_NAMES)
            z = xm[[IX["yaw_rate_radps"], IX["speed_mps"], IX["sideslip_rad"]]]
            if prev_ukf_inputs is not None:
                ukf.step(prev_ukf_inputs, z, rates.ukf * dt, inputs_end=w)
                if st.controller == "adaptive":
                    mu_ctl = [ukf.mu_front, ukf.mu_rear]
            prev_ukf_inputs = w
            for k_, v_ in (("t_s", t), ("mu_front_est", ukf.mu_front),
                           ("mu_rear_est", ukf.mu_rear), ("mu_front_true", mu_f),
                           ("mu_rear_true", mu_r)):
                ukf_rows[k_].append(v_)
        # -- low level (100 Hz) ---------------------------------------------------------------
        if tick % rates.low == 0:
            xt, ut = plan.states_at(s)[0], plan.inputs_at(s)[0]
            omega_r = 0.5 * (xp[PX["omega_rl_radps"]] + xp[PX["omega_rr_radps"]])
            cmd = low.command(xt, ut, omega_r, t)
        p[:] = (mu_f, mu_r, kap, grade, bank, dgrade, ay_ff, cmd["steer_cmd_rad"],
                cmd["drive_torque_cmd_nm"], cmd["brake_torque_front_cmd_nm"],
                cmd["brake_torque_rear_cmd_nm"])
        # -- record (100 Hz) ------------------------------------------------------------------
        if tick % rates.log == 0:
            record_sample(samples, t, cmd, xp, p, mu_front_est=ukf.mu_front,
                          mu_rear_est=ukf.mu_rear, mu_front_ctl=mu_ctl[0],
                          mu_rear_ctl=mu_ctl[1])
            if progress is not None and tick % (rates.log * 50) == 0:
                st_times = solves["solve_time_s"]
                progress({"t_s": t, "s_m": s - st.s0_m, "end_s_m": end_s - st.s0_m,
                          "lap": int((s - st.s0_m) // L) + 1,
                          "speed_mps": math.hypot(xp[0], xp[1]),
                          "solve_mean_ms": 1e3 * float(np.mean(st_times)) if st_times else 0,
                          "solve_max_ms": 1e3 * float(np.max(st_times)) if st_times else 0,
                          "failures": ctl.failures,
                          "mu_est": (ukf.mu_front, ukf.mu_rear)})
        if s >= end_s:
            break
        xp = step(xp, p, dt)
        if not np.all(np.isfinite(xp)):
            raise RuntimeError(f"plant state became non-finite at t = {t:.3f} s")
        tick += 1

    out = {k: np.asarray(v) for k, v in samples.items()}
    out_plant = plant.output_dict(np.column_stack([out[n] for n in PX]),
                                  np.column_stack([out[n] for n in PP]))
    out.update(out_plant)
    solves_np = {k: (np.asarray(v) if k not in ("plan_speed_mps", "plan_e_m", "plan_s_m")
                     else np.vstack(v) if v else np.zeros((0, 0))) for k, v in solves.items()}
    meta = {"settings": st.to_dict(), "plant": asdict(ps), "friction": friction.describe(),
            "track": track.name, "vehicle": vehicle.name, "length_m": L,
            "wall_time_s": time.perf_counter() - wall0, "nmpc_failures": ctl.failures,
            "nmpc_calls": ctl.calls, "solve_overruns": overruns, "budget_s": budget,
            "completed": bool(s >= end_s), "end_s_m": end_s, "s0_m": st.s0_m}
    return SimResult(out, solves_np, {k: np.asarray(v) for k, v in ukf_rows.items()}, meta)
