"""The NMPC in closed loop with the model itself as the plant (benchmarks and tests).

The stepping loop of ``lapkit simulate`` and ``lapkit replay`` (:mod:`lapkit.stepping`) with
the 11-state model as its source (:class:`ModelSource`): integrated in time (L-stable SDIRK2,
``lapkit.model.integrate``) at ``dt``, measured exactly, no UKF (the friction is given). The
controller is called every ``1/rate_hz`` and its plan takes effect after the lookahead, as in
the simulator; the low level applies the plans in force at the current ``s`` exactly: the
actuator states follow the plan's positions and the rates its inputs (the higher-fidelity
plant, with actuator lags and an engine, is ``lapkit.sim``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from lapkit.model import IP, IX
from lapkit.model.integrate import TimeStepper
from lapkit.nmpc.controller import Nmpc, PlanResult
from lapkit.stepping import COMMAND_NAMES, ControlStack, LoopRates, run_loop

ACTUATORS = ("steer_rad", "drive_torque_nm", "brake_torque_front_nm", "brake_torque_rear_nm")


@dataclass
class LoopRecord:
    """What a closed-loop run saw: the plant at every step, the controller at every call."""

    t_s: list[float] = field(default_factory=list)
    s_m: list[float] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)
    solve_x0: list[np.ndarray] = field(default_factory=list)  #: lookahead states solved from
    solve_s0: list[float] = field(default_factory=list)
    #: the measured state and s at every call (what Nmpc.plan is given)
    measured_x: list[np.ndarray] = field(default_factory=list)
    measured_s: list[float] = field(default_factory=list)
    results: list[PlanResult] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"t_s": np.asarray(self.t_s), "s_m": np.asarray(self.s_m),
                "states": np.vstack(self.states)}


class ExactLowLevel:
    """The model's actuators as the plan has them: positions and rates at the current s."""

    def command(self, x_target, u_target, omega_rear, t, gear=None) -> dict:
        out = {name: float(x_target[IX[a]]) for name, a in zip(COMMAND_NAMES, ACTUATORS,
                                                                strict=True)}
        out["rates"] = np.asarray(u_target, dtype=float)
        return out


class ModelSource:
    """The 11-state model as the stepping loop's plant, measured exactly."""

    drives = True

    def __init__(self, ctl: Nmpc, x_start, s_start: float, distance_m: float, *,
                 mu_front: float, mu_rear: float, dt_s: float,
                 record: LoopRecord, progress: Callable[[float], None] | None) -> None:
        self.ctl, self.dt_s, self.record, self.progress = ctl, dt_s, record, progress
        self.stepper = TimeStepper(ctl.problem.model)
        self.x = np.array(x_start, dtype=float)
        self.s, self.s_start, self.distance_m = float(s_start), float(s_start), distance_m
        self.mu = (mu_front, mu_rear)
        self.command: dict | None = None

    def s_m(self, t_s: float | None = None) -> float:
        return self.s

    def ukf_start(self):
        return None

    def plan_wanted(self, t_s: float) -> bool:
        return True

    def nmpc_state(self, t_s: float, dfz_n: float):
        self.record.measured_x.append(self.x.copy())
        self.record.measured_s.append(self.s)
        if self.progress is not None:
            self.progress(self.s - self.s_start)
        return self.x.copy(), ""

    def ukf_signals(self, t_s: float, dfz_n: float):
        return None

    def low_level_inputs(self, t_s: float):
        return 0.0, None

    def apply(self, t_s: float, command: dict) -> None:
        self.command = command

    def advance(self, t_s: float, stack) -> bool:
        if self.s - self.s_start >= self.distance_m:
            return False
        x, cmd, ctl = self.x, self.command, self.ctl
        for name, actuator in zip(COMMAND_NAMES, ACTUATORS, strict=True):
            x[IX[actuator]] = cmd[name]
        p = ctl.road.model_parameters([self.s], mu_front=self.mu[0], mu_rear=self.mu[1],
                                      tau_bb_on=float(ctl.settings.tau_bb),
                                      load_transfer_on=float(ctl.settings.load_transfer))[0]
        sdot = x[IX["speed_mps"]] * math.cos(x[IX["dphi_rad"]]) / (
            1.0 - p[IP["curvature_1pm"]] * x[IX["e_m"]])
        self.x = self.stepper.step(x, cmd["rates"], p, self.dt_s)
        self.s += sdot * self.dt_s  # first order in s is enough at 10 ms
        self.record.t_s.append(t_s + self.dt_s)
        self.record.s_m.append(self.s)
        self.record.states.append(self.x.copy())
        return bool(np.all(np.isfinite(self.x)) and self.x[IX["speed_mps"]] >= 1.0)


def run_closed_loop(ctl: Nmpc, x_start: np.ndarray, s_start: float, distance_m: float, *,
                    mu_front: float, mu_rear: float, rate_hz: float = 20.0,
                    dt_s: float = 0.01, progress: Callable[[float], None] | None = None
                    ) -> LoopRecord:
    """Drive ``distance_m`` from ``(x_start, s_start)``; returns the :class:`LoopRecord`."""
    record = LoopRecord()
    source = ModelSource(ctl, x_start, s_start, distance_m, mu_front=mu_front,
                         mu_rear=mu_rear, dt_s=dt_s, record=record, progress=progress)
    stack = ControlStack(ctl, ExactLowLevel(), ctl.road, mu_init=(mu_front, mu_rear),
                         ukf_dt_s=dt_s)
    rates = LoopRates(dt_s=dt_s, nmpc_hz=rate_hz, lowlevel_hz=1.0 / dt_s)
    # a generous cap: 10 times the time at 5 m/s
    run_loop(source, stack, rates, max_ticks=int(10 * distance_m / 5.0 / dt_s))
    record.solve_x0 = [x0 for x0, _ in stack.lookahead_states]
    record.solve_s0 = [s0 for _, s0 in stack.lookahead_states]
    record.results = stack.results
    return record
