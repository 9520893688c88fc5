"""The closed loop: plant at 500 Hz, low-level layer at 100 Hz, UKF at 62.5 Hz, NMPC at 20 Hz.

Timing (docs/simulator.md §2). The NMPC is called at ``t_k`` with the measurement of ``t_k``;
:meth:`lapkit.nmpc.Nmpc.plan` integrates it ``t_lookahead`` ahead and plans from there. The new
plan is **activated at ``t_k + plan_latency_s``** (``SimSettings.plan_latency_s``, default one
control period: 50 ms at 20 Hz, the time the paper budgets for the solve; the NMPC's lookahead
is set to the same time, so a plan starts where the car is when it takes effect), and until
then the low-level layer keeps following the previous plan (which covers that stretch: it is
120 m long). The latency is fixed and deterministic: the real solve time is measured and
recorded but does not stall simulated time or delay the plan; solves longer than the latency
are counted (``overruns``).

Two vehicles: the **model** (``vehicle``: what the NMPC, the low level and the UKF believe)
and the **plant** (``plant_vehicle``, default the same: the true car the four-wheel plant
simulates, with its own load-transfer ``k``, tyres and friction).

Low level (100 Hz): the actuator targets of the active plan at the current ``s``
(states linear in ``s``, rates piecewise constant — the same rule as ``Nmpc.command``), with
the plan's rates used to lead the actuator lags (``target + T_lag · rate``); the gear from the
powertrain's logic (with a 0.3 s minimum between shifts) and the drive torque clipped to what
the engine gives in that gear.
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from lapkit.errors import ParameterError
from lapkit.model import IX, NX, STATE_NAMES
from lapkit.model.wheel_speed import rear_wheel_speed
from lapkit.nmpc.buffered import BufferedFunction
from lapkit.road import RoadSampler
from lapkit.sim.friction import FrictionProfile, constant
from lapkit.sim.plant import NPP, PP, PX, CompiledStep, Plant, PlantSettings, describe_vehicles
from lapkit.sim.worker import NmpcProcess
from lapkit.sim.worker import available as worker_available
from lapkit.stepping import ControlStack, LoopRates, run_loop
from lapkit.ukf.settings import UKF_INPUT_NAMES
from lapkit.vehicle.params import VehicleParams
from lapkit.vehicle.powertrain import PowertrainModel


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
    #: per-axle initial guesses (override ``mu_init``; the paper starts at 1.003 / 1.04)
    mu_init_front: float | None = None
    mu_init_rear: float | None = None
    #: the controller's model switches (the paper's comparisons, NmpcSettings): the yaw moment
    #: of the brake split τ_bb, the dynamic load transfer, and a static brake ratio τ_f/τ_r
    #: (imposed with load transfer off)
    tau_bb: bool = True
    load_transfer: bool = True
    static_brake_ratio: float | None = None
    mu_limit: float = 0.95
    #: the NMPC's solver configuration (lapkit.nmpc.PRESETS): the real-time iteration, whose
    #: closed-loop lap is 1.0007× the converged controller's (docs/nmpc.md)
    solver: str = "rti-hpipm"
    seed: int = 0
    nmpc_rate_hz: float = 20.0
    #: a plan takes effect this long after its measurement (fixed, deterministic; the NMPC's
    #: lookahead is set to it). None: one control period, ``1 / nmpc_rate_hz`` (50 ms)
    plan_latency_s: float | None = None
    #: run the NMPC in a forked second process while the plant steps to the plan's activation
    #: (lapkit.sim.worker; the same run bit for bit). Off by default: on the shared 2-core
    #: machine it measured 1.10× slower than in line (300 m, 5 repeats, bench/simulate.py),
    #: the child's calls slower (7.5 → 11.8 ms median) for the 4 ms a period it hides. Ignored
    #: where the platform cannot fork.
    nmpc_process: bool = False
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

    def __post_init__(self) -> None:
        if self.controller not in ("adaptive", "fixed"):
            raise ParameterError(f"must be 'adaptive' or 'fixed', got {self.controller!r}",
                                 source="controller")
        if self.rear_wheel_speed not in ("load-weighted", "mean"):
            raise ParameterError("must be 'load-weighted' or 'mean', got "
                                 f"{self.rear_wheel_speed!r}", source="rear_wheel_speed")
        if not 0 < self.mu_limit <= 1:
            raise ParameterError(f"must be in (0, 1], got {self.mu_limit}", source="mu_limit")
        positive = {"laps": self.laps, "plant_dt_s": self.plant_dt_s,
                    "nmpc_rate_hz": self.nmpc_rate_hz, "ukf_rate_hz": self.ukf_rate_hz,
                    "lowlevel_rate_hz": self.lowlevel_rate_hz, "log_rate_hz": self.log_rate_hz,
                    "mu_init": self.mu_init, "mu_init_front": self.mu_init_front,
                    "mu_init_rear": self.mu_init_rear,
                    "static_brake_ratio": self.static_brake_ratio, "max_time_s": self.max_time_s,
                    "distance_m": self.distance_m}
        for name, value in positive.items():
            if value is not None and not value > 0:  # NaN too
                raise ParameterError(f"must be > 0, got {value}", source=name)
        latency = self.plan_latency_s
        if latency is not None:
            steps = round(latency / self.plant_dt_s) if math.isfinite(latency) else -1
            if not latency >= 0 or abs(steps * self.plant_dt_s - latency) > 1e-9:
                raise ParameterError(f"must be >= 0 s and a whole number of {self.plant_dt_s} s "
                                     f"plant steps, got {latency}", source="plan_latency_s")

    @property
    def latency_s(self) -> float:
        """The plan latency in force: ``plan_latency_s``, else one control period."""
        return (1.0 / self.nmpc_rate_hz if self.plan_latency_s is None
                else float(self.plan_latency_s))

    def to_dict(self) -> dict:
        return asdict(self)


def initial_friction(vehicle, settings: SimSettings) -> tuple[float, float]:
    """The UKF's and the NMPC's first friction per axle: ``mu_init_front/rear``, else
    ``mu_init``, else the vehicle's."""
    common = settings.mu_init
    front = settings.mu_init_front if settings.mu_init_front is not None else common
    rear = settings.mu_init_rear if settings.mu_init_rear is not None else common
    return (vehicle.tyres.mu_front if front is None else front,
            vehicle.tyres.mu_rear if rear is None else rear)


@dataclass
class SimResult:
    """Everything recorded: 100 Hz samples, one row per solve, per UKF step, and metadata.
    ``plant_vehicle``: the true car the plant simulated (None: the model vehicle);
    ``meta["vehicles"]`` names both (:func:`lapkit.sim.plant.describe_vehicles`)."""

    samples: dict[str, np.ndarray]
    solves: dict[str, np.ndarray]
    ukf: dict[str, np.ndarray]
    meta: dict
    plant_vehicle: VehicleParams | None = None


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
                t: float, gear: int | None = None) -> dict:
        """Commands at time ``t``; the gear from the shift logic, or ``gear`` when the car's
        is known (a log)."""
        # the engine's torque in every gear at this wheel speed, once for both uses
        by_gear = self.pt.drive_torque_by_gear_nm(max(omega_rear, 0.1))[0]
        if gear is not None:
            self.gear = gear
        else:
            want = int(np.argmax(by_gear)) + 1  # PowertrainModel.select_gear's rule
            if want != self.gear and t - self.last_shift_t >= self.min_shift:
                self.gear, self.last_shift_t = want, t
        return actuator_command(self.v, self.pt, x_target, u_target, gear=self.gear,
                                omega_rear=omega_rear, lags_s=self.lags if self.lead else None,
                                by_gear=by_gear)


def actuator_command(vehicle, powertrain: PowertrainModel, x_target: np.ndarray,
                     u_target: np.ndarray, *, gear: int, omega_rear: float,
                     lags_s: np.ndarray | None, by_gear: np.ndarray | None = None) -> dict:
    """The low level's actuator commands from a plan's targets at the current s: the plan's
    actuator states (δ, τ, τ_brake,f, τ_brake,r), led by ``lags_s · rate`` when ``lags_s`` is
    given, clipped to the steering range, the engine envelope in ``gear`` and brakes ≤ 0.
    ``by_gear``: the drive torque in every gear at ``omega_rear`` if known already."""
    act = np.asarray(x_target, float)[7:11].copy()
    if lags_s is not None:
        act = act + lags_s * np.asarray(u_target, float)
    if by_gear is None:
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


class ScalarRoad:
    """:meth:`lapkit.road.RoadSampler.road` at one ``s``, in plain Python floats: the same
    tables (the sampler's track grid, the reference's own grid, periodic) and the same
    arithmetic, so the same values to the last bit, ≈ 10× cheaper than the array call the
    plant loop would make 500 times a simulated second."""

    NAMES = (*RoadSampler.FIELDS, "ay_ff_mps2")

    def __init__(self, sampler: RoadSampler) -> None:
        self.sampler = sampler
        n = len(sampler._s)
        self._rows = [tuple(map(float, row)) for row in sampler.grid_rows(0, n)]
        self._n_max = n - 2
        self._L, self._step, self._closed = sampler.length_m, sampler.step_m, sampler.closed
        ref = sampler.reference_result
        self._ref = ref is not None
        if self._ref:
            values = ref.table["ay_mps2"].to_numpy(dtype=float)
            self._ref_L = float(ref.length_m)
            self._ref_s = [float(v) for v in np.append(ref.s_m, self._ref_L)]
            self._ay = [float(v) for v in np.append(values, values[0])]

    def __call__(self, s: float) -> tuple[float, ...]:
        """The values of :attr:`NAMES` at ``s``."""
        L = self._L
        sw = s % L if self._closed else min(max(s, 0.0), L)
        t = sw / self._step
        i = min(int(t), self._n_max)
        f = t - i
        lo, hi = self._rows[i], self._rows[i + 1]
        out = [a + f * (b - a) for a, b in zip(lo, hi, strict=True)]
        ay = 0.0
        if self._ref:
            L = self._ref_L
            sw = s - math.floor(s / L) * L
            grid = self._ref_s
            j = min(max(bisect.bisect_right(grid, sw) - 1, 0), len(grid) - 2)
            g0 = grid[j]
            f = (sw - g0) / (grid[j + 1] - g0)
            a = self._ay[j]
            ay = a + f * (self._ay[j + 1] - a)
        out.append(ay)
        return tuple(out)


#: positions in the plant's parameter vector: friction, road (in ScalarRoad's order), commands
_P_ROAD = [PP[name] for name in ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm")]
_ROAD_IN_P = [ScalarRoad.NAMES.index(name) for name in ("curvature_1pm", "grade_rad",
                                                         "bank_rad", "dgrade_1pm")]
_P_CMD = [(PP[name], name) for name in ("steer_cmd_rad", "drive_torque_cmd_nm",
                                        "brake_torque_front_cmd_nm",
                                        "brake_torque_rear_cmd_nm")]


class PlantSource:
    """The four-wheel plant as the stepping loop's source (:mod:`lapkit.stepping`): truth
    plus seeded sensor noise in, the low level's commands applied through the actuator lags,
    one 100 Hz sample recorded per log tick. ``vehicle`` is the model (what the measurement
    processing believes), ``plant_vehicle`` the true car (default: the model)."""

    drives = True

    def __init__(self, vehicle, track, reference, st: SimSettings, ps: PlantSettings,
                 friction: FrictionProfile, plant_vehicle=None) -> None:
        self.vehicle, self.st, self.friction = vehicle, st, friction
        self.plant_vehicle = vehicle if plant_vehicle is None else plant_vehicle
        self.plant = Plant(self.plant_vehicle, ps)
        #: the front share of the lateral load transfer the wheel-speed processing assumes:
        #: the plant's setting if given, else the model's b/L (the plant's default)
        c = vehicle.chassis
        self.roll_front_model = (ps.roll_front_share if ps.roll_front_share is not None
                                 else c.cg_to_rear_axle_m / c.wheelbase_m)
        self._step = CompiledStep(self.plant)
        self._axle_torques = BufferedFunction(self.plant.f_axle_torques)
        self.road = RoadSampler(track, reference)
        self._road_at = ScalarRoad(self.road)
        self._constant_mu = (friction.s_m.size == 1)
        self.rng = np.random.default_rng(st.seed)
        self.L = track.length_m
        self.end_s = st.s0_m + (st.distance_m if st.distance_m is not None
                                else st.laps * self.L)
        self.log_every = round(1.0 / (st.log_rate_hz * st.plant_dt_s))
        self.xp = self._flying_start(reference)
        self.p = np.zeros(NPP)
        self.command: dict | None = None
        #: the 100 Hz samples: per row the loop's scalars (``_ROW_NAMES``), the plant state
        #: and its inputs (columns made at the end, :meth:`sample_columns`)
        self._rows: list[tuple] = []
        self._row_x: list[np.ndarray] = []
        self._row_p: list[np.ndarray] = []
        self.ukf_truth: dict[str, list] = {"mu_front_true": [], "mu_rear_true": []}
        self.tick = 0
        self._here_s = math.nan
        self._here: dict[str, float] = {}
        self._here_values: tuple[float, ...] = ()
        #: wall seconds of the plant steps and the recording (bench/simulate.py), or None
        self.timing: dict[str, float] | None = None

    _ROW_NAMES = ("t_s", "gear", "engine_torque_cmd_nm", "engine_speed_radps", "mu_front_est",
                  "mu_rear_est", "mu_front_ctl", "mu_rear_ctl")

    @property
    def samples(self) -> dict[str, np.ndarray]:
        """The recorded 100 Hz samples as columns: the loop's scalars, then the plant state
        and its inputs by their ``PX``/``PP`` names (:func:`record_sample`'s layout)."""
        out: dict[str, np.ndarray] = {}
        if not self._rows:
            return out
        for j, name in enumerate(self._ROW_NAMES):
            out[name] = np.asarray([row[j] for row in self._rows])
        X, P = np.vstack(self._row_x), np.vstack(self._row_p)
        out.update({name: X[:, i].copy() for name, i in PX.items()})
        out.update({name: P[:, i].copy() for name, i in PP.items()})
        return out

    def _flying_start(self, reference) -> np.ndarray:
        """The reference's state at ``s0`` as the plant's."""
        st, vehicle = self.st, self.plant_vehicle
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
        self._dfz0 = float(xr[IX["dfz_n"]])
        return xp

    def _road_values(self) -> tuple[float, ...]:
        """:class:`ScalarRoad`'s values at the car's s, sampled once per tick."""
        s = float(self.xp[PX["s_m"]])
        if s != self._here_s:
            self._here_values = self._road_at(s)
            self._here = None
            self._here_s = s
        return self._here_values

    def road_here(self) -> dict[str, float]:
        """The road (and feed-forward a_y) at the car's s, sampled once per tick."""
        values = self._road_values()
        if self._here is None:
            self._here = dict(zip(ScalarRoad.NAMES, values, strict=True))
        return self._here

    def _friction_here(self) -> tuple[float, float]:
        f = self.friction
        if self._constant_mu:
            return float(f.mu_front[0]), float(f.mu_rear[0])
        return f.at(float(self.xp[PX["s_m"]]))

    # -- the Source protocol -------------------------------------------------------------------
    def s_m(self, t_s: float | None = None) -> float:
        return float(self.xp[PX["s_m"]])

    def ukf_start(self):
        xp = self.xp
        return (float(xp[PX["yaw_rate_radps"]]), math.hypot(xp[PX["vx_mps"]], xp[PX["vy_mps"]]),
                math.atan2(xp[PX["vy_mps"]], xp[PX["vx_mps"]]), self._dfz0)

    def plan_wanted(self, t_s: float) -> bool:
        return True

    def _measure(self, dfz_n: float) -> np.ndarray:
        """The controller's 11 states from the plant, with the sensors' noise."""
        xp, nz, rng = self.xp, self.st.noise, self.rng
        x = model_state(xp)
        if self.st.rear_wheel_speed == "load-weighted":
            road = self.road_here()
            x[IX["rear_wheel_speed_radps"]] = rear_wheel_speed(
                xp[PX["omega_rl_radps"]], xp[PX["omega_rr_radps"]], self.vehicle,
                yaw_rate_radps=x[IX["yaw_rate_radps"]], speed_mps=x[IX["speed_mps"]],
                dfz_n=dfz_n, curvature_1pm=road["curvature_1pm"], grade_rad=road["grade_rad"],
                bank_rad=road["bank_rad"], dgrade_1pm=road["dgrade_1pm"],
                roll_front_share=self.roll_front_model)
        for name, sigma in (("yaw_rate_radps", nz.yaw_rate_radps), ("speed_mps", nz.speed_mps),
                            ("sideslip_rad", nz.sideslip_rad), ("e_m", nz.position_m),
                            ("dphi_rad", nz.angle_rad),
                            ("rear_wheel_speed_radps", nz.wheel_speed_radps)):
            x[IX[name]] += sigma * rng.standard_normal()
        return x

    def nmpc_state(self, t_s: float, dfz_n: float):
        return self._measure(dfz_n), ""

    def ukf_signals(self, t_s: float, dfz_n: float):
        xm = self._measure(dfz_n)
        xp = self.xp
        if self.st.ukf_actual_torques and self.command is not None:
            torques = self._axle_torques(xp, self.p)[0]
        else:
            torques = xp[[PX["drive_torque_nm"], PX["brake_torque_front_nm"],
                          PX["brake_torque_rear_nm"]]]
        road = self.road_here()
        values = {"rear_wheel_speed_radps": xm[IX["rear_wheel_speed_radps"]],
                  "e_m": xm[IX["e_m"]], "dphi_rad": xm[IX["dphi_rad"]],
                  "steer_rad": xp[PX["steer_rad"]]
                  + self.st.noise.steer_rad * self.rng.standard_normal(),
                  "drive_torque_nm": torques[0], "brake_torque_front_nm": torques[1],
                  "brake_torque_rear_nm": torques[2], **road}
        w = np.array([values[name] for name in UKF_INPUT_NAMES])
        z = xm[[IX["yaw_rate_radps"], IX["speed_mps"], IX["sideslip_rad"]]]
        mu_f, mu_r = self._friction_here()
        self.ukf_truth["mu_front_true"].append(mu_f)
        self.ukf_truth["mu_rear_true"].append(mu_r)
        return w, z

    def low_level_inputs(self, t_s: float):
        return 0.5 * (self.xp[PX["omega_rl_radps"]] + self.xp[PX["omega_rr_radps"]]), None

    def apply(self, t_s: float, command: dict) -> None:
        self.command = command
        p = self.p
        for i, name in _P_CMD:
            p[i] = command[name]

    def advance(self, t_s: float, stack) -> bool:
        timing = self.timing
        xp, cmd, p = self.xp, self.command, self.p
        road = self._road_values()
        p[0], p[1] = self._friction_here()  # PP: mu_front, mu_rear first
        for i, j in zip(_P_ROAD, _ROAD_IN_P, strict=True):
            p[i] = road[j]
        p[PP["ay_ff_mps2"]] = road[-1]
        if self.tick % self.log_every == 0:
            t0 = time.perf_counter() if timing is not None else 0.0
            ukf = stack.ukf
            self._rows.append((t_s, cmd["gear"], cmd["engine_torque_cmd_nm"],
                               cmd["engine_speed_radps"], ukf.mu_front, ukf.mu_rear,
                               stack.mu_ctl[0], stack.mu_ctl[1]))
            self._row_x.append(xp.copy())
            self._row_p.append(p.copy())
            if timing is not None:
                timing["record"] += time.perf_counter() - t0
        if xp[3] >= self.end_s:  # PX["s_m"]
            return False
        t0 = time.perf_counter() if timing is not None else 0.0
        self.xp = xp = self._step(xp, p, self.st.plant_dt_s)
        if not math.isfinite(xp.sum()):
            raise RuntimeError(f"plant state became non-finite at t = {t_s:.3f} s")
        if timing is not None:
            timing["plant_step"] += time.perf_counter() - t0
        self.tick += 1
        return True


def simulate_closed_loop(vehicle, track, reference, settings: SimSettings | None = None, *,
                         friction: FrictionProfile | None = None,
                         plant_settings: PlantSettings | None = None,
                         progress: Callable[[dict], None] | None = None,
                         nmpc=None, plant_vehicle: VehicleParams | None = None,
                         timing: dict[str, float] | None = None) -> SimResult:
    """Drive ``settings.laps`` laps (or ``distance_m``) of ``track`` with the NMPC (+ UKF):
    the stepping loop (:func:`lapkit.stepping.run_loop`) with the plant as its source.

    ``vehicle`` is the model the NMPC, the low level and the UKF believe (``reference`` was
    computed for it); ``plant_vehicle`` the true car the plant simulates (None: the same).
    ``friction`` (default: the plant's nominal μ_f, μ_r) is the plant's true friction.
    ``timing``: wall seconds added per part (``nmpc``, ``ukf``, ``low_level``, ``plant_step``,
    ``record``, ``source``; bench/simulate.py)."""
    from lapkit.nmpc import Nmpc, NmpcSettings
    from lapkit.ukf import FrictionUKF, UkfSettings

    st = settings or SimSettings()  # checked when made (SimSettings.__post_init__)
    ps = plant_settings or PlantSettings(dt_s=st.plant_dt_s)
    truth = vehicle if plant_vehicle is None else plant_vehicle
    friction = friction or constant(truth.tyres.mu_front, truth.tyres.mu_rear, "nominal")
    source = PlantSource(vehicle, track, reference, st, ps, friction, plant_vehicle=truth)
    ctl = nmpc or Nmpc(vehicle, track, reference, NmpcSettings(
        mu_limit=st.mu_limit, tau_bb=st.tau_bb, load_transfer=st.load_transfer,
        static_brake_ratio=st.static_brake_ratio, lookahead_s=st.latency_s),
                       config=st.solver)
    ukf_kw = {}
    if st.ukf_process_noise_psd is not None:
        ukf_kw["process_noise_psd"] = tuple(st.ukf_process_noise_psd)
    if st.ukf_initial_friction_variance is not None:
        ukf_kw["initial_friction_variance"] = float(st.ukf_initial_friction_variance)
    mu0 = initial_friction(vehicle, st)
    rates = LoopRates(dt_s=st.plant_dt_s, nmpc_hz=st.nmpc_rate_hz, ukf_hz=st.ukf_rate_hz,
                      lowlevel_hz=st.lowlevel_rate_hz)
    worker = NmpcProcess(ctl) if st.nmpc_process and worker_available() else None
    stack = ControlStack(worker or ctl, LowLevel(vehicle, ps, st), source.road,
                         ukf=FrictionUKF(vehicle, UkfSettings(**ukf_kw)),
                         adaptive=st.controller == "adaptive", mu_init=mu0,
                         ukf_dt_s=rates.every(st.ukf_rate_hz) * st.plant_dt_s,
                         plan_latency_s=st.latency_s)
    dt = st.plant_dt_s
    max_ticks = (int(st.max_time_s / dt) if st.max_time_s is not None
                 else int(10 * (source.end_s - st.s0_m) / 5.0 / dt))
    L = track.length_m

    def report(t: float) -> None:
        times = [r["solve_time_s"] for r in stack.solves]
        xp = source.xp
        s = source.s_m()
        progress({"t_s": t, "s_m": s - st.s0_m, "end_s_m": source.end_s - st.s0_m,
                  "lap": int((s - st.s0_m) // L) + 1,
                  "speed_mps": math.hypot(xp[PX["vx_mps"]], xp[PX["vy_mps"]]),
                  "solve_mean_ms": 1e3 * float(np.mean(times)) if times else 0,
                  "solve_max_ms": 1e3 * float(np.max(times)) if times else 0,
                  "failures": ctl.failures,
                  "mu_est": (stack.ukf.mu_front, stack.ukf.mu_rear)})

    wall0 = time.perf_counter()
    if timing is not None:
        source.timing = timing
        timing.setdefault("plant_step", 0.0)
        timing.setdefault("record", 0.0)
    try:
        run_loop(source, stack, rates, max_ticks=max_ticks,
                 progress=report if progress is not None else None, timing=timing)
    finally:
        if worker is not None:
            worker.close()
    out = {k: np.asarray(v) for k, v in source.samples.items()}
    out.update(source.plant.output_dict(np.column_stack([out[n] for n in PX]),
                                        np.column_stack([out[n] for n in PP])))
    meta = {"settings": st.to_dict(), "plant": asdict(ps), "friction": friction.describe(),
            "track": track.name, "vehicle": vehicle.name, "plant_vehicle": truth.name,
            "vehicles": describe_vehicles(vehicle, truth), "length_m": L,
            "wall_time_s": time.perf_counter() - wall0, "nmpc_failures": ctl.failures,
            "nmpc_calls": ctl.calls, "solve_overruns": stack.overruns,
            "budget_s": stack.budget_s, "plan_latency_s": stack.budget_s,
            "nmpc_process": worker is not None,
            "completed": bool(source.s_m() >= source.end_s),
            "end_s_m": source.end_s, "s0_m": st.s0_m}
    ukf = {k: np.asarray(v) for k, v in stack.ukf_rows.items() if k != "valid"}
    ukf.update({k: np.asarray(v) for k, v in source.ukf_truth.items()})
    return SimResult(out, solve_columns(stack), ukf, meta, plant_vehicle=truth)


def solve_columns(stack: ControlStack) -> dict[str, np.ndarray]:
    """The stack's solve rows as columns; the plans' s, V and e as (n, N+1) arrays (the plan
    in use after each call; the simulator skips no instant)."""
    rows = stack.solves
    keys = [k for k in rows[0] if not k.endswith(("_plan", "_cmd_s", "_cmd_m"))] if rows else []
    out = {k: np.asarray([r[k] for r in rows]) for k in keys}
    #: when each solve's plan took effect (NaN: after the run ended, or skipped)
    out["t_active_s"] = np.asarray(stack.activation_times, dtype=float)
    if rows:
        out["plan_s_m"] = np.vstack([r.s_nodes_m for r in stack.results])
        out["plan_speed_mps"] = np.vstack([r.states[:, IX["speed_mps"]] for r in stack.results])
        out["plan_e_m"] = np.vstack([r.states[:, IX["e_m"]] for r in stack.results])
    else:
        out["plan_s_m"] = out["plan_speed_mps"] = out["plan_e_m"] = np.zeros((0, 0))
    return out
