"""The NMPC in closed loop with the model itself as the plant (benchmarks and tests).

The plant integrates the 11-state model in time (L-stable SDIRK2, ``lapkit.model.integrate``)
at ``dt``; the controller is called every ``1/rate_hz``; between calls the low-level layer
applies the latest plan at the current ``s``: the actuator states follow the plan's
positions and the rates its inputs. This is the plant-equals-model loop of the benchmark
(the higher-fidelity plant is ``lapkit.sim``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from lapkit.model import IP, IX
from lapkit.model.integrate import TimeStepper
from lapkit.nmpc.controller import Nmpc, PlanResult

ACTUATORS = ("steer_rad", "drive_torque_nm", "brake_torque_front_nm", "brake_torque_rear_nm")
RATES = ("steer_rate_radps", "drive_torque_rate_nmps", "brake_torque_rate_front_nmps",
         "brake_torque_rate_rear_nmps")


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


def run_closed_loop(ctl: Nmpc, x_start: np.ndarray, s_start: float, distance_m: float, *,
                    mu_front: float, mu_rear: float, rate_hz: float = 20.0,
                    dt_s: float = 0.01, progress: Callable[[float], None] | None = None
                    ) -> LoopRecord:
    """Drive ``distance_m`` from ``(x_start, s_start)``; returns the :class:`LoopRecord`."""
    stepper = TimeStepper(ctl.problem.model)
    record = LoopRecord()
    x = np.array(x_start, dtype=float)
    s, t = float(s_start), 0.0
    every = max(1, round(1.0 / (rate_hz * dt_s)))
    step = 0
    while s - s_start < distance_m:
        if step % every == 0:
            record.measured_x.append(x.copy())
            record.measured_s.append(s)
            x0, s0 = ctl.lookahead(x, s, mu_front, mu_rear)
            record.solve_x0.append(x0)
            record.solve_s0.append(s0)
            record.results.append(ctl.solve_from(x0, s0, mu_front, mu_rear))
            if progress is not None:
                progress(s - s_start)
        command = ctl.command(s)
        for name in ACTUATORS:
            x[IX[name]] = command[name]
        u = np.array([command[name] for name in RATES])
        p = ctl.road.model_parameters([s], mu_front=mu_front, mu_rear=mu_rear,
                                      tau_bb_on=float(ctl.settings.tau_bb),
                                      load_transfer_on=float(ctl.settings.load_transfer))[0]
        sdot = x[IX["speed_mps"]] * math.cos(x[IX["dphi_rad"]]) / (
            1.0 - p[IP["curvature_1pm"]] * x[IX["e_m"]])
        x = stepper.step(x, u, p, dt_s)
        s += sdot * dt_s  # first order in s is enough at 10 ms
        t += dt_s
        step += 1
        record.t_s.append(t)
        record.s_m.append(s)
        record.states.append(x.copy())
        if not np.all(np.isfinite(x)) or x[IX["speed_mps"]] < 1.0:
            break
    return record
