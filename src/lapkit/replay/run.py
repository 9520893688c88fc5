"""``lapkit replay``: the adaptive NMPC and the UKF open loop against a log (paper III, IV).

At every UKF instant (62.5 Hz) the friction UKF steps on the logged signals, as the car would
have run it; at every replay instant (20 Hz, ``t = k / rate`` on the session's clock, the
simulator's instants) the NMPC plans from the logged measured state, warm-started from its
own previous plan, with the UKF's latest estimate (strictly before the instant, as online).
Open loop: the log, not the plan, moves the car.

Per solve it records the status, iterations, the whole ``Nmpc.plan`` call's wall and CPU
time, and the plan's actuator commands at the instant the plan takes effect (``t +
t_lookahead``; the low level's rule, :func:`lapkit.sim.loop.actuator_command`) beside what the
car logged then; after the run, the plan's prediction error against what the car then did at
fixed distances ahead of the plan's start.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd

from lapkit.errors import InputError
from lapkit.model import INPUT_NAMES, IX, NU, NX, STATE_NAMES
from lapkit.replay.adapter import LoggedSignals
from lapkit.ukf.settings import UKF_STATE_NAMES

#: Commands compared with the log: the plan's (``*_plan``) against the logged (``*_log``).
COMMAND_NAMES = ("steer_cmd_rad", "drive_torque_cmd_nm", "brake_torque_front_cmd_nm",
                 "brake_torque_rear_cmd_nm")
FEEDBACK_NAMES = ("steer_rad", "drive_torque_nm", "brake_torque_front_nm",
                  "brake_torque_rear_nm", "brake_torque_fl_nm", "brake_torque_fr_nm",
                  "brake_torque_rl_nm", "brake_torque_rr_nm")
#: States whose prediction error is recorded (plan − what the car did), by short name.
PREDICTED = {"r": "yaw_rate_radps", "V": "speed_mps", "beta": "sideslip_rad", "e": "e_m"}
UNITS = {"r": "radps", "V": "mps", "beta": "rad", "e": "m"}


@dataclass(frozen=True)
class ReplaySettings:
    """One replay. Friction: the UKF's estimate (``ukf=True``) started at ``mu_init`` (else
    the vehicle's), or fixed at ``mu_init`` (else the vehicle's) with ``ukf=False``."""

    config: str = "rti-hpipm"  #: NMPC solver configuration (lapkit.nmpc.PRESETS)
    rate_hz: float = 20.0  #: replay instants per second
    ukf: bool = True
    mu_init: float | None = None
    mu_limit: float = 0.95  #: fraction of the estimated friction the plan may use
    lap: int | None = None  #: replay only this lap (the session's ``lap`` column)
    #: and/or this stretch of the track's arc length, on every lap (across the line when
    #: from > to)
    from_s_m: float | None = None
    to_s_m: float | None = None
    ukf_rate_hz: float = 62.5  #: paper IV
    #: the plan's prediction error is taken this far ahead of its start, m
    prediction_distances_m: tuple[float, ...] = (10.0, 40.0, 100.0)
    #: the low level leads the actuator lags with the plan's rates (as the simulator's)
    lead_actuator_lags: bool = True
    #: UKF process-noise PSDs of (r, V, β, μ_f, μ_r); None: the simulator's tuning
    ukf_process_noise_psd: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not (self.rate_hz > 0 and self.ukf_rate_hz > 0):
            raise InputError(f"rates must be > 0 Hz (got {self.rate_hz}, {self.ukf_rate_hz})",
                             source="--rate-hz")
        if not 0 < self.mu_limit <= 1:
            raise InputError(f"must be in (0, 1], got {self.mu_limit}", source="--mu-limit")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class ReplayResult:
    """Per-solve rows, the plans (long format), the UKF's estimates and the run's numbers."""

    solves: pd.DataFrame
    plans: pd.DataFrame
    ukf: pd.DataFrame
    meta: dict = field(default_factory=dict)


# -- the window ---------------------------------------------------------------------------------
def replay_window(signals: LoggedSignals, settings: ReplaySettings, length_m: float
                  ) -> np.ndarray:
    """Rows of the session inside the asked lap and/or stretch of the track (boolean mask).
    The stretch is in the track's arc length ``[from_s_m, to_s_m]`` on every lap (across the
    line when ``from_s_m > to_s_m``)."""
    keep = np.isfinite(signals.t_s)
    if settings.lap is not None:
        keep &= signals.lap == settings.lap
        if not keep.any():
            laps = sorted({int(v) for v in signals.lap[np.isfinite(signals.lap)]})
            raise InputError(f"no lap {settings.lap} in the session (laps: "
                             f"{', '.join(map(str, laps)) or 'none'})", source="--lap")
    a, b = settings.from_s_m, settings.to_s_m
    if a is not None or b is not None:
        s = np.mod(signals.s_m, length_m)
        a = 0.0 if a is None else a
        b = length_m if b is None else b
        keep &= ((s >= a) & (s <= b)) if a <= b else ((s >= a) | (s <= b))
        if not keep.any():
            raise InputError(f"the session never drives {a:g}..{b:g} m of the track",
                             source="--from-s/--to-s")
    return keep


def replay_instants(signals: LoggedSignals, window: np.ndarray, rate_hz: float) -> np.ndarray:
    """Session rows at ``t = k / rate_hz`` inside the window (nearest row of the grid)."""
    t = signals.t_s
    t_in = t[window]
    k0, k1 = math.ceil(t_in[0] * rate_hz - 1e-6), math.floor(t_in[-1] * rate_hz + 1e-6)
    times = np.arange(k0, k1 + 1) / rate_hz
    rows = np.clip(np.searchsorted(t, times - 1e-6), 0, t.size - 1)
    rows = rows[np.abs(t[rows] - times) < 0.5 / rate_hz]
    return np.unique(rows[window[rows]])


# -- the UKF --------------------------------------------------------------------------------------
def run_ukf(signals: LoggedSignals, road, vehicle, reference, settings: ReplaySettings,
            t_from: float, t_to: float) -> pd.DataFrame:
    """The friction UKF over ``[t_from, t_to]`` at ``ukf_rate_hz`` from the logged signals.

    Inputs are the logged actuator feedback (the actual torques, as the simulator's UKF) and
    the road at the car's ``s``, held as the mean of the step's two ends. Across an invalid
    stretch the filter stops (rows flagged ``valid`` False) and restarts from the next valid
    measurement with the last estimate.
    """
    from lapkit.sim.loop import PLANT_TUNED_UKF_PSD
    from lapkit.ukf import FrictionUKF, UkfSettings

    psd = settings.ukf_process_noise_psd or PLANT_TUNED_UKF_PSD
    ukf = FrictionUKF(vehicle, UkfSettings(process_noise_psd=tuple(psd)))
    dt = 1.0 / settings.ukf_rate_hz
    k0, k1 = math.ceil(t_from / dt - 1e-6), math.floor(t_to / dt + 1e-6)
    times = np.arange(k0, k1 + 1) * dt
    rows = np.clip(np.searchsorted(signals.t_s, times + 1e-9, side="right") - 1, 0,
                   len(signals) - 1)
    valid = signals.valid
    mu = [vehicle.tyres.mu_front, vehicle.tyres.mu_rear]
    if settings.mu_init is not None:
        mu = [settings.mu_init, settings.mu_init]
    s_at = np.interp(times, signals.t_s, signals.s_m)
    out = {k: np.full(times.size, np.nan) for k in
           ("mu_front", "mu_rear", "dfz_n", *(f"var_{n}" for n in UKF_STATE_NAMES))}
    ok = np.zeros(times.size, bool)
    prev = None
    started = False
    for i, (t, row) in enumerate(zip(times, rows, strict=True)):
        if not (valid[row] and valid[min(row + 1, len(signals) - 1)]):
            prev = None
        else:
            z = signals.measurement(t)
            here = {k: float(v[0]) for k, v in road.road(s_at[i]).items()}
            if prev is None:
                dfz0 = float(reference.at([s_at[i]], "dfz_n")[0, 0]) if not started else \
                    ukf.dfz_n
                ukf.reset(*z, *mu, dfz_n=dfz0)
                started = True
                prev = signals.ukf_inputs(t, here, vehicle, dfz_n=ukf.dfz_n)
            else:
                w = signals.ukf_inputs(t, here, vehicle, dfz_n=ukf.dfz_n)
                ukf.step(prev, z, dt, inputs_end=w)
                prev = w
            mu = [ukf.mu_front, ukf.mu_rear]
            ok[i] = True
        if started:
            out["mu_front"][i], out["mu_rear"][i] = mu
            out["dfz_n"][i] = ukf.dfz_n
            for j, name in enumerate(UKF_STATE_NAMES):
                out[f"var_{name}"][i] = ukf.P[j, j]
    return pd.DataFrame({"t_s": times, "s_m": s_at, "valid": ok, **out})


def friction_used(ukf: pd.DataFrame | None, t_s: float, default: tuple[float, float]
                  ) -> tuple[float, float]:
    """The UKF's latest estimate strictly before ``t_s`` (the online order: the NMPC at an
    instant uses what the UKF knew before it), else ``default``."""
    if ukf is None or ukf.empty:
        return default
    k = int(np.searchsorted(ukf["t_s"].to_numpy(), t_s - 1e-9, side="left")) - 1
    if k < 0 or not np.isfinite(ukf["mu_front"].iat[k]):
        return default
    return float(ukf["mu_front"].iat[k]), float(ukf["mu_rear"].iat[k])


# -- the NMPC -------------------------------------------------------------------------------------
def _command_targets(nmpc, s_m: float) -> tuple[np.ndarray, np.ndarray]:
    cmd = nmpc.command(s_m)
    x = np.zeros(NX)
    for name in STATE_NAMES[7:]:
        x[IX[name]] = cmd[name]
    return x, np.array([cmd[name] for name in INPUT_NAMES])


def replay_nmpc(signals: LoggedSignals, nmpc, instants: np.ndarray, vehicle, *,
                ukf: pd.DataFrame | None, settings: ReplaySettings,
                progress: Callable[[dict], None] | None = None
                ) -> tuple[list[dict], list[np.ndarray]]:
    """The NMPC at every instant (session rows): per-solve rows and the plans (each
    ``(N+1, 1 + NX + NU)``: s, states, inputs with NaN on the last node)."""
    from lapkit.sim.loop import actuator_command
    from lapkit.sim.plant import PlantSettings
    from lapkit.vehicle.powertrain import PowertrainModel

    ps = PlantSettings()
    lags = np.array([ps.steer_lag_s, ps.drive_lag_s, ps.brake_lag_s, ps.brake_lag_s]) \
        if settings.lead_actuator_lags else None
    pt = PowertrainModel(vehicle.powertrain)
    mu_default = (vehicle.tyres.mu_front, vehicle.tyres.mu_rear)
    if settings.mu_init is not None:
        mu_default = (settings.mu_init, settings.mu_init)
    lookahead = nmpc.settings.lookahead_s
    rows, plans = [], []
    wall_start = time.perf_counter()
    for n, i in enumerate(instants):
        t = float(signals.t_s[i])
        s = float(signals.s_m[i])
        mu_f, mu_r = friction_used(ukf, t, mu_default) if settings.ukf else mu_default
        row = {"t_s": t, "s_m": s, "lap": signals.lap[i], "mu_front_used": mu_f,
               "mu_rear_used": mu_r}
        reason = signals.reason[i]
        if reason:
            row.update(status=f"skipped_{reason}", success=False, skipped=True, iterations=0,
                       plan_wall_ms=math.nan, plan_cpu_ms=math.nan, backend_ms=math.nan,
                       preparation_ms=math.nan, objective=math.nan, s0_m=math.nan)
            plan = None
        else:
            x = signals.measured_state(i)
            w0, c0 = time.perf_counter(), time.process_time()
            res = nmpc.plan(x, s, mu_f, mu_r)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            row.update(status=res.status, success=bool(res.success), skipped=False,
                       iterations=int(res.iterations), plan_wall_ms=1e3 * wall,
                       plan_cpu_ms=1e3 * cpu, backend_ms=1e3 * res.solve_time_s,
                       preparation_ms=1e3 * res.preparation_time_s,
                       objective=float(res.objective), s0_m=float(res.s0_m))
            plan = np.column_stack([res.s_nodes_m, res.states,
                                    np.vstack([res.inputs, np.full((1, NU), np.nan)])]) \
                if res.success else None
        # the plan in force when it takes effect, at the car's s then, against the log
        j = signals.row_at(t + lookahead)
        row["t_cmd_s"] = float(signals.t_s[j])
        row["s_cmd_m"] = s_cmd = float(signals.s_m[j])
        if np.isfinite(s_cmd) and nmpc.calls:
            xt, ut = _command_targets(nmpc, s_cmd)
            omega = 0.5 * (signals.omega_rl_radps[j] + signals.omega_rr_radps[j])
            if not np.isfinite(omega):
                omega = signals.speed_mps[j] / vehicle.tyres.radius_m
            gear = signals.gear[j]
            gear = int(gear) if np.isfinite(gear) and gear >= 1 else \
                int(pt.select_gear(max(omega, 0.1))[0])
            cmd = actuator_command(vehicle, pt, xt, ut, gear=gear, omega_rear=float(omega),
                                   lags_s=lags)
            for name in COMMAND_NAMES:
                row[f"{name}_plan"] = cmd[name]
        else:
            for name in COMMAND_NAMES:
                row[f"{name}_plan"] = math.nan
        for name in COMMAND_NAMES:
            row[f"{name}_log"] = float(signals.commands[name][j])
        for name in FEEDBACK_NAMES:
            row[f"{name}_fb"] = float(signals.feedback[name][j])
        rows.append(row)
        plans.append(plan)
        if progress is not None:
            elapsed = time.perf_counter() - wall_start
            progress({"done": n + 1, "total": len(instants), "t_s": t,
                      "log_s": t - float(signals.t_s[instants[0]]), "wall_s": elapsed})
    return rows, plans


# -- prediction error -----------------------------------------------------------------------------
def prediction_errors(solves: pd.DataFrame, plans: list[np.ndarray | None],
                      signals: LoggedSignals, distances_m) -> pd.DataFrame:
    """Plan minus what the car did at ``s0 + d`` for each distance ``d`` (NaN where the plan
    does not reach or the log does not go that far). The log is read at the first time it
    reaches that arc length (the running maximum of ``s``)."""
    s_log = np.fmax.accumulate(np.where(np.isfinite(signals.s_m), signals.s_m, -np.inf))
    ok = np.isfinite(s_log) & np.r_[True, np.diff(s_log) > 0]
    cols = {}
    for short, state in PREDICTED.items():
        logged = getattr(signals, state)[ok]
        for d in distances_m:
            name = f"pred_err_{short}_{d:g}m_{UNITS[short]}"
            values = np.full(len(solves), np.nan)
            for k, plan in enumerate(plans):
                if plan is None:
                    continue
                target = plan[0, 0] + d
                if target > plan[-1, 0] + 1e-9 or target > s_log[ok][-1]:
                    continue
                predicted = np.interp(target, plan[:, 0], plan[:, 1 + IX[state]])
                values[k] = predicted - np.interp(target, s_log[ok], logged)
            cols[name] = values
    return pd.DataFrame(cols, index=solves.index)


def plans_table(plans: list[np.ndarray | None], solve_index: np.ndarray) -> pd.DataFrame:
    """Long format: one row per (solve, node): s, states, inputs (NaN on the last node)."""
    blocks = [(k, p) for k, p in zip(solve_index, plans, strict=True) if p is not None]
    columns = ["s_m", *STATE_NAMES, *INPUT_NAMES]
    if not blocks:
        return pd.DataFrame(columns=["solve", "node", *columns])
    data = np.vstack([p for _, p in blocks])
    solve = np.concatenate([np.full(len(p), k) for k, p in blocks])
    node = np.concatenate([np.arange(len(p)) for _, p in blocks])
    out = pd.DataFrame(data, columns=columns)
    out.insert(0, "node", node)
    out.insert(0, "solve", solve)
    return out
