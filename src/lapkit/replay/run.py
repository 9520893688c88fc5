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
from lapkit.model import INPUT_NAMES, IX, NU, STATE_NAMES
from lapkit.replay.adapter import LoggedSignals
from lapkit.stepping import COMMAND_NAMES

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
    #: parallel replay: each segment starts this much earlier; those solves are discarded, s
    warmup_s: float = 3.0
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


# -- the loop -------------------------------------------------------------------------------------
def build_stack(nmpc, vehicle, road, settings: ReplaySettings, *, with_ukf: bool):
    """The controller side of a replay: the NMPC, the UKF (the simulator's tuning unless
    given; it also runs under ``--no-ukf``, for the record, but then does not feed the NMPC)
    and the simulator's low level."""
    from lapkit.sim.loop import PLANT_TUNED_UKF_PSD, LowLevel, SimSettings
    from lapkit.sim.plant import PlantSettings
    from lapkit.stepping import ControlStack
    from lapkit.ukf import FrictionUKF, UkfSettings

    mu0 = (vehicle.tyres.mu_front, vehicle.tyres.mu_rear) if settings.mu_init is None \
        else (settings.mu_init, settings.mu_init)
    ukf = None
    if with_ukf:
        psd = settings.ukf_process_noise_psd or PLANT_TUNED_UKF_PSD
        ukf = FrictionUKF(vehicle, UkfSettings(process_noise_psd=tuple(psd)))
    low = LowLevel(vehicle, PlantSettings(),
                   SimSettings(lead_actuator_lags=settings.lead_actuator_lags))
    return ControlStack(nmpc, low, road, ukf=ukf, adaptive=settings.ukf, mu_init=mu0,
                        ukf_dt_s=1.0 / settings.ukf_rate_hz)


def replay_loop(signals: LoggedSignals, nmpc, vehicle, road,
                settings: ReplaySettings, instants: np.ndarray, *, with_ukf: bool,
                progress: Callable[[dict], None] | None = None):
    """The stepping loop (:func:`lapkit.stepping.run_loop`) over the log from ``t = 0`` to the
    last instant (+ the lookahead, so the last plan takes effect), planning at ``instants``;
    returns the :class:`~lapkit.stepping.ControlStack` with what it did."""
    from lapkit.replay.source import LogSource
    from lapkit.stepping import LoopRates, run_loop

    stack = build_stack(nmpc, vehicle, road, settings, with_ukf=with_ukf)
    t_end = float(signals.t_s[instants[-1]]) + nmpc.settings.lookahead_s
    source = LogSource(signals, vehicle, road, instants=instants, t_end_s=t_end,
                       rate_hz=settings.rate_hz, ukf_rate_hz=settings.ukf_rate_hz)
    rates = LoopRates(dt_s=0.002, nmpc_hz=settings.rate_hz, ukf_hz=settings.ukf_rate_hz,
                      lowlevel_hz=100.0)
    t_first = float(signals.t_s[instants[0]])
    wall0 = time.perf_counter()
    total = len(instants)

    def report(t: float) -> None:
        progress({"done": len(stack.solves), "total": total, "t_s": t,
                  "log_s": max(t - t_first, 0.0), "wall_s": time.perf_counter() - wall0})

    run_loop(source, stack, rates, max_ticks=int(t_end / rates.dt_s) + 1,
             progress=report if progress is not None else None)
    return stack


def logged_at_commands(solves: pd.DataFrame, signals: LoggedSignals) -> pd.DataFrame:
    """What the car logged when each plan took effect (``t_cmd_s``): its commands and the
    actuator feedback, beside the plan's (NaN where no plan took effect)."""
    t = solves["t_cmd_s"].to_numpy(dtype=float) if "t_cmd_s" in solves \
        else np.full(len(solves), np.nan)
    ok = np.isfinite(t)
    rows = signals.rows_at(t[ok])
    cols = {}
    for name in COMMAND_NAMES:
        cols[f"{name}_log"] = _pick(signals.commands[name], rows, ok)
    for name in FEEDBACK_NAMES:
        cols[f"{name}_fb"] = _pick(signals.feedback[name], rows, ok)
    return pd.DataFrame(cols, index=solves.index)


def _pick(values: np.ndarray, rows: np.ndarray, ok: np.ndarray) -> np.ndarray:
    out = np.full(ok.size, np.nan)
    out[ok] = values[rows]
    return out


# -- prediction error -----------------------------------------------------------------------------
def plan_matrix(arrays) -> np.ndarray:
    """A plan ``(s_nodes, states, inputs)`` as one ``(N+1, 1 + NX + NU)`` array (inputs NaN
    on the last node)."""
    s_nodes, states, inputs = arrays
    return np.column_stack([s_nodes, states, np.vstack([inputs, np.full((1, NU), np.nan)])])


def prediction_errors(solves: pd.DataFrame, plans: list[np.ndarray | None],
                      signals: LoggedSignals, distances_m) -> pd.DataFrame:
    """Plan minus what the car did at ``s0 + d`` for each distance ``d`` (NaN where the plan
    does not reach or the log does not go that far). The log is read at the first time it
    reaches that arc length (the running maximum of ``s``)."""
    from lapkit.plans import interp_rows

    s_log = np.fmax.accumulate(np.where(np.isfinite(signals.s_m), signals.s_m, -np.inf))
    ok = np.isfinite(s_log) & np.r_[True, np.diff(s_log) > 0]
    s_ok = s_log[ok]
    d = np.asarray(distances_m, dtype=float)
    cols = [1 + IX[state] for state in PREDICTED.values()]
    # the plan's states at s0 + d, one interpolation per plan (NaN where it does not reach)
    predicted = np.full((len(plans), d.size, len(cols)), np.nan)
    targets = np.full((len(plans), d.size), np.nan)
    for k, plan in enumerate(plans):
        if plan is None:
            continue
        target = plan[0, 0] + d
        reach = target <= plan[-1, 0] + 1e-9
        predicted[k, reach] = interp_rows(plan[:, 0], plan[:, cols], target[reach])
        targets[k] = target
    targets[~(targets <= s_ok[-1])] = np.nan  # beyond the log's end
    out = {}
    for j, (short, state) in enumerate(PREDICTED.items()):
        logged = np.interp(targets, s_ok, getattr(signals, state)[ok])
        for i, dist in enumerate(d):
            out[f"pred_err_{short}_{dist:g}m_{UNITS[short]}"] = predicted[:, i, j] - logged[:, i]
    return pd.DataFrame(out, index=solves.index)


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
