"""The one stepping loop of ``lapkit simulate`` and ``lapkit replay``: state in, UKF step, NMPC
plan, low level, record — fed by a source (the plant, or a log).

Clock: integer ticks of ``dt_s`` (the plant's 2 ms); the NMPC runs every ``1/nmpc_hz`` (20 Hz),
the UKF every ``1/ukf_hz`` (62.5 Hz, paper IV), the low level every ``1/lowlevel_hz`` (100 Hz).
Within a tick the order is: NMPC (from the measurement of this tick), activation of the plans
whose lookahead has elapsed, UKF, low level, then the source records and moves on. So the
NMPC at an instant uses the friction the UKF estimated *before* it, and a plan takes effect a
fixed ``plan_latency_s`` after its measurement (default ``t_lookahead``, 50 ms: the time the
paper budgets for the solve, III-B-1; the simulator's default is one control period, the same
50 ms at 20 Hz). The latency is deterministic: the real solve time is measured and recorded but
neither stalls the clock nor delays the plan (solves longer than the latency are counted).

A source (:class:`Source`) gives the measured state and the UKF's signals and takes the
commands: :class:`lapkit.sim.loop.PlantSource` steps the four-wheel plant with them,
:class:`lapkit.replay.source.LogSource` reads a session table and ignores them (open loop).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from lapkit.plans import PlansInForce

STATUS_CODES = {"Solve_Succeeded": 0, "Solved_To_Acceptable_Level": 1,
                "Maximum_Iterations_Exceeded": 2, "Infeasible_Problem_Detected": 3,
                "Restoration_Failed": 4}
#: Commands of the low level recorded for each plan when it takes effect.
COMMAND_NAMES = ("steer_cmd_rad", "drive_torque_cmd_nm", "brake_torque_front_cmd_nm",
                 "brake_torque_rear_cmd_nm")


@dataclass(frozen=True)
class LoopRates:
    """The layers' rates as tick counts of the base step ``dt_s``."""

    dt_s: float = 0.002
    nmpc_hz: float = 20.0
    ukf_hz: float = 62.5
    lowlevel_hz: float = 100.0

    def every(self, rate_hz: float) -> int:
        n = round(1.0 / (rate_hz * self.dt_s))
        if n < 1 or abs(n * rate_hz * self.dt_s - 1.0) > 1e-6:
            raise ValueError(f"rate {rate_hz} Hz is not a multiple of the {self.dt_s} s step")
        return n


class Source(Protocol):
    """Where the loop's measurements come from and where its commands go."""

    #: True when the commands move the car (the plant): the low level runs at every tick of
    #: its rate; False (a log): only when a new plan takes effect, to record its command.
    drives: bool

    def s_m(self, t_s: float) -> float:
        """The car's arc length at ``t_s`` (now), m (continuous across laps)."""

    def ukf_start(self) -> tuple[float, float, float, float] | None:
        """``(r, V, β, dF_z)`` to start the UKF from, or None: from its first measurement."""

    def plan_wanted(self, t_s: float) -> bool:
        """Whether the NMPC plans at this NMPC instant."""

    def nmpc_state(self, t_s: float, dfz_n: float) -> tuple[np.ndarray, str]:
        """The measured state (NX) at ``t_s`` and ``""``, or anything and why no solve may
        start from it."""

    def ukf_signals(self, t_s: float, dfz_n: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The UKF's inputs (NW) and measurement (r, V, β) at ``t_s``; None in a gap."""

    def low_level_inputs(self, t_s: float) -> tuple[float, int | None]:
        """Rear wheel speed (rad/s) for the gear logic, and the gear if the source knows it."""

    def apply(self, t_s: float, command: dict) -> None:
        """The low level's commands (held until the next)."""

    def advance(self, t_s: float, stack: ControlStack) -> bool:
        """Record this tick and step to the next; False when the run is over."""


class ControlStack:
    """The controller side: the NMPC, the UKF, the plans in force and the low level, and what
    they did (one row per NMPC instant, one per UKF step)."""

    def __init__(self, nmpc, low_level, road, *, ukf=None, adaptive: bool = True,
                 mu_init: tuple[float, float], ukf_dt_s: float,
                 plan_latency_s: float | None = None) -> None:
        self.nmpc, self.low, self.ukf = nmpc, low_level, ukf
        self.adaptive = adaptive and ukf is not None
        self.mu_ctl = [float(mu_init[0]), float(mu_init[1])]
        self.mu_init = tuple(self.mu_ctl)
        self.ukf_dt_s = ukf_dt_s
        #: the plans that have taken effect (the reference from ``road``, a RoadSampler)
        self.plans = PlansInForce(road)
        self.pending: list[tuple[float, int, object]] = []
        self.awaiting: int | None = None  #: solve whose plan took effect, command not yet
        #: a plan takes effect this long after its measurement (None: the NMPC's lookahead)
        self.budget_s = float(nmpc.settings.lookahead_s if plan_latency_s is None
                              else plan_latency_s)
        self.overruns = 0
        #: per row: the time its plan took effect (NaN: not yet, or no plan)
        self.activation_times: list[float] = []
        self.solves: list[dict] = []
        self.ukf_rows: dict[str, list] = {k: [] for k in ("t_s", "valid", "mu_front_est",
                                                         "mu_rear_est", "dfz_n")}
        self.ukf_variances: list[np.ndarray] = []
        #: per row: the lookahead state and s the NMPC solved from, and its PlanResult (None
        #: when skipped)
        self.lookahead_states: list[tuple[np.ndarray, float] | None] = []
        self.results: list = []
        self._ukf_prev: np.ndarray | None = None
        self._ukf_started = False
        #: calls handed to an NMPC that runs elsewhere, not yet collected: (t, s, μ_f, μ_r)
        self._in_flight: list[tuple[float, float, float, float]] = []

    # -- the NMPC -----------------------------------------------------------------------------
    def plan(self, t_s: float, x_measured: np.ndarray, s_m: float) -> None:
        """One NMPC call, timed (wall and CPU of the whole call); the plan takes effect after
        the latency. With an NMPC that runs elsewhere (``submit``/``result``,
        :class:`lapkit.sim.worker.NmpcProcess`) the call is handed over and its row made
        when the plan is collected: at its activation, or at :meth:`finish`."""
        mu_f, mu_r = self.mu_ctl
        if hasattr(self.nmpc, "submit"):
            self.nmpc.submit(x_measured, s_m, mu_f, mu_r)
            self._in_flight.append((t_s, s_m, mu_f, mu_r))
            return
        w0, c0 = time.perf_counter(), time.process_time()
        # Nmpc.plan, in its two steps so that the lookahead state is kept
        x0, s0 = self.nmpc.lookahead(x_measured, s_m, mu_f, mu_r)
        res = self.nmpc.solve_from(x0, s0, mu_f, mu_r)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        self._record(t_s, s_m, mu_f, mu_r, x0, s0, res, wall, cpu)

    def _collect(self) -> None:
        """The oldest call handed over: its outcome recorded (waits for it)."""
        t_s, s_m, mu_f, mu_r = self._in_flight.pop(0)
        x0, s0, res, wall, cpu = self.nmpc.result()
        self._record(t_s, s_m, mu_f, mu_r, x0, s0, res, wall, cpu)

    def finish(self) -> None:
        """Every call handed over recorded (the end of a run)."""
        while self._in_flight:
            self._collect()

    def _record(self, t_s, s_m, mu_f, mu_r, x0, s0, res, wall, cpu) -> None:
        self.lookahead_states.append((x0, s0))
        self.results.append(res)
        if res.solve_time_s > self.budget_s:
            self.overruns += 1
        index = len(self.solves)
        self.pending.append((t_s + self.budget_s, index, res))
        self.activation_times.append(math.nan)
        self.solves.append({
            "t_s": t_s, "s_m": s_m, "status": res.status,
            "status_code": STATUS_CODES.get(res.status, 9), "success": bool(res.success),
            "skipped": False, "iterations": int(res.iterations),
            "solve_time_s": res.solve_time_s, "plan_wall_s": wall, "plan_cpu_s": cpu,
            "preparation_s": res.preparation_time_s, "objective": float(res.objective),
            "s0_m": float(res.s0_m), "mu_front_used": mu_f, "mu_rear_used": mu_r})

    @property
    def plan_arrays(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
        """Per row: ``(s_nodes, states, inputs)`` of the plan in use after the call (a failed
        call keeps the previous one); None when skipped."""
        return [None if r is None else (r.s_nodes_m, r.states, r.inputs) for r in self.results]

    def skip(self, t_s: float, s_m: float, reason: str) -> None:
        """An NMPC instant without a solve (no valid state to start from)."""
        self.finish()  # the rows stay in the order of the instants
        nan = math.nan
        self.solves.append({
            "t_s": t_s, "s_m": s_m, "status": f"skipped_{reason}", "status_code": 10,
            "success": False, "skipped": True, "iterations": 0, "solve_time_s": nan,
            "plan_wall_s": nan, "plan_cpu_s": nan, "preparation_s": nan, "objective": nan,
            "s0_m": nan, "mu_front_used": self.mu_ctl[0], "mu_rear_used": self.mu_ctl[1]})
        self.lookahead_states.append(None)
        self.results.append(None)
        self.activation_times.append(math.nan)

    def activate(self, t_s: float) -> None:
        """Plans whose latency has elapsed take effect."""
        while self._in_flight and self._in_flight[0][0] + self.budget_s <= t_s + 1e-9:
            self._collect()
        while self.pending and self.pending[0][0] <= t_s + 1e-9:
            _, index, res = self.pending.pop(0)
            self.plans.push(res.s_nodes_m, res.states, res.inputs)
            self.activation_times[index] = t_s
            self.awaiting = index

    # -- the UKF ------------------------------------------------------------------------------
    def ukf_step(self, t_s: float, signals, start) -> None:
        """One UKF step on ``signals`` = (inputs, measurement) (None: a gap — the filter stops
        and restarts from the next valid measurement with its last estimate)."""
        ukf = self.ukf
        if signals is None:
            self._ukf_prev = None
        else:
            w, z = signals
            if self._ukf_prev is None:
                if not self._ukf_started and start is not None:
                    r, v, beta, dfz = start
                    ukf.reset(r, v, beta, *self.mu_init, dfz_n=dfz)
                elif not self._ukf_started:
                    ukf.reset(*z, *self.mu_init, dfz_n=ukf.dfz_n)
                else:
                    ukf.reset(*z, ukf.mu_front, ukf.mu_rear, dfz_n=ukf.dfz_n)
                self._ukf_started = True
            else:
                ukf.step(self._ukf_prev, z, self.ukf_dt_s, inputs_end=w)
                if self.adaptive:
                    self.mu_ctl = [ukf.mu_front, ukf.mu_rear]
            self._ukf_prev = w
        rows = self.ukf_rows
        rows["t_s"].append(t_s)
        rows["valid"].append(signals is not None)
        rows["mu_front_est"].append(ukf.mu_front)
        rows["mu_rear_est"].append(ukf.mu_rear)
        rows["dfz_n"].append(ukf.dfz_n)
        self.ukf_variances.append(np.diag(ukf.P).copy())

    @property
    def dfz_n(self) -> float:
        """The UKF's load-transfer estimate (0 without a UKF), N."""
        return self.ukf.dfz_n if self.ukf is not None else 0.0

    # -- the low level ------------------------------------------------------------------------
    def _targets(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """The states and inputs of the plans in force at one ``s``: what
        ``PlansInForce.states_at`` and ``inputs_at`` give (the newest plan covering ``s``, else
        the reference; states linear, inputs held), with the same arithmetic for a scalar."""
        for plan_s, plan_x, plan_u in self.plans.plans:
            if plan_s[0] <= s <= plan_s[-1]:
                j = int(np.searchsorted(plan_s, s, side="right")) - 1
                i = min(max(j, 0), len(plan_s) - 2)
                g0 = plan_s[i]
                f = min(max((s - g0) / (plan_s[i + 1] - g0), 0.0), 1.0)
                lo = plan_x[i]
                return lo + f * (plan_x[i + 1] - lo), plan_u[min(max(j, 0), len(plan_u) - 1)]
        ref = self.plans.reference
        return ref.states_at(np.array([s]))[0], ref.inputs_at(np.array([s]))[0]

    def low_level(self, t_s: float, s_m: float, omega_rear: float, gear: int | None) -> dict:
        """The actuator commands from the plans in force at ``s_m``; the first command of a
        plan that just took effect is recorded with its solve."""
        xt, ut = self._targets(float(s_m))
        cmd = self.low.command(xt, ut, omega_rear, t_s, gear=gear)
        if self.awaiting is not None:
            row = self.solves[self.awaiting]
            row["t_cmd_s"], row["s_cmd_m"] = t_s, s_m
            for name in COMMAND_NAMES:
                row[f"{name}_plan"] = cmd[name]
            self.awaiting = None
        return cmd


def run_loop(source: Source, stack: ControlStack, rates: LoopRates, *, max_ticks: int,
             progress: Callable[[float], None] | None = None,
             progress_every_s: float = 0.5, timing: dict[str, float] | None = None) -> int:
    """Run until the source is done (or ``max_ticks``); returns the ticks run. ``timing``:
    wall seconds added per part of the loop (``nmpc``, ``ukf``, ``low_level``, ``source``:
    the source's own record-and-step)."""
    has_ukf = stack.ukf is not None
    n_nmpc, n_low = rates.every(rates.nmpc_hz), rates.every(rates.lowlevel_hz)
    n_ukf = rates.every(rates.ukf_hz) if has_ukf else 0
    n_progress = max(1, round(progress_every_s / rates.dt_s))
    start = source.ukf_start() if has_ukf else None
    timed = timing is not None
    if timed:
        for key in ("nmpc", "ukf", "low_level", "source"):
            timing.setdefault(key, 0.0)
    clock = time.perf_counter
    tick = 0
    while tick <= max_ticks:
        t = tick * rates.dt_s
        if tick % n_nmpc == 0 and source.plan_wanted(t):
            t0 = clock() if timed else 0.0
            x, reason = source.nmpc_state(t, stack.dfz_n)
            if reason:
                stack.skip(t, source.s_m(t), reason)
            else:
                stack.plan(t, x, source.s_m(t))
            if timed:
                timing["nmpc"] += clock() - t0
        if timed:  # activation may wait for a plan computed elsewhere: the NMPC's time
            t0 = clock()
            stack.activate(t)
            timing["nmpc"] += clock() - t0
        else:
            stack.activate(t)
        if has_ukf and tick % n_ukf == 0:
            t0 = clock() if timed else 0.0
            stack.ukf_step(t, source.ukf_signals(t, stack.dfz_n), start)
            if timed:
                timing["ukf"] += clock() - t0
        if tick % n_low == 0 and (source.drives or stack.awaiting is not None):
            t0 = clock() if timed else 0.0
            omega, gear = source.low_level_inputs(t)
            source.apply(t, stack.low_level(t, source.s_m(t), omega, gear))
            if timed:
                timing["low_level"] += clock() - t0
        if progress is not None and tick % n_progress == 0:
            progress(t)
        t0 = clock() if timed else 0.0
        going = source.advance(t, stack)
        if timed:
            timing["source"] += clock() - t0
        if not going:
            break
        tick += 1
    stack.finish()
    return tick
