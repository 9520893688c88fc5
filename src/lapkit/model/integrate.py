"""Time-domain integration of the model for simulation: one SDIRK2 step per call.

The same L-stable two-stage SDIRK as the optimisers' transcription (lapkit.ocp.transcription),
here in time, with each implicit stage solved by a fixed number of Newton iterations
(unrolled symbolically, so one CasADi call per step). The rear wheel-speed mode is stiff
(time constant 2–5 ms), which rules out explicit methods at control-rate steps.
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from lapkit.model.dynamics import NP, NU, NX, VehicleModel
from lapkit.ocp.transcription import GAMMA

NEWTON_ITERATIONS = 4


class TimeStepper:
    """``step(x, u, p, dt) -> x_next`` with the model of one vehicle."""

    def __init__(self, model: VehicleModel) -> None:
        self.model = model

    @cached_property
    def function(self) -> ca.Function:
        x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("p", NP)
        dt = ca.SX.sym("dt")
        z = ca.SX.sym("z", NX)
        f = self.model.time_derivative(z, u, p)
        jac = ca.Function("sdirk2_jacobian", [z, u, p], [ca.jacobian(f, z), f])
        eye = ca.DM.eye(NX)

        def solve_stage(base, guess):
            # z = base + γ dt f(z)
            for _ in range(NEWTON_ITERATIONS):
                J, fz = jac(guess, u, p)
                residual = guess - base - GAMMA * dt * fz
                guess = guess - ca.solve(eye - GAMMA * dt * J, residual)
            return guess

        xi = solve_stage(x, x)
        k1 = (xi - x) / (GAMMA * dt)
        x1 = solve_stage(x + (1.0 - GAMMA) * dt * k1, xi)
        return ca.Function("sdirk2_step", [x, u, p, dt], [x1], ["x", "u", "p", "dt"], ["x1"])

    def step(self, x: np.ndarray, u: np.ndarray, p, dt: float) -> np.ndarray:
        """One step of ``dt`` seconds from state ``x`` with inputs ``u`` held."""
        return np.asarray(self.function(x, u, p, dt)).ravel()
