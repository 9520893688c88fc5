"""Time-domain integration of the model for simulation: one SDIRK2 step per call.

The same L-stable two-stage SDIRK as the optimisers' transcription (lapkit.ocp.transcription),
here in time, with each implicit stage solved by a fixed number of Newton iterations
(unrolled symbolically, so one CasADi call per step). The rear wheel-speed mode is stiff
(time constant 2–5 ms), which rules out explicit methods at control-rate steps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import cached_property

import casadi as ca
import numpy as np

from lapkit.model.dynamics import NP, NU, NX, VehicleModel
from lapkit.ocp.transcription import GAMMA

NEWTON_ITERATIONS = 4


def sdirk2_step(derivative: Callable[[ca.SX], ca.SX], x: ca.SX, dt, params: Sequence[ca.SX],
                newton_iterations: int = NEWTON_ITERATIONS) -> ca.SX:
    """One L-stable two-stage SDIRK2 step (Alexander, γ = 1 − 1/√2) of ``ẋ = derivative(x)``
    from ``x`` over ``dt``, symbolically: each stage ``z = base + γ dt f(z)`` solved by
    ``newton_iterations`` Newton steps unrolled (``params``: the other symbols ``derivative``
    depends on, inputs of the Jacobian function). The model's and the plant's steps both."""
    z = ca.SX.sym("z", x.numel())
    fz = derivative(z)
    jac = ca.Function("sdirk2_jacobian", [z, *params], [ca.jacobian(fz, z), fz])
    eye = ca.DM.eye(x.numel())

    def stage(base, guess):
        for _ in range(newton_iterations):
            J, fv = jac(guess, *params)
            guess = guess - ca.solve(eye - GAMMA * dt * J, guess - base - GAMMA * dt * fv)
        return guess

    xi = stage(x, x)
    k1 = (xi - x) / (GAMMA * dt)
    return stage(x + (1.0 - GAMMA) * dt * k1, xi)


class TimeStepper:
    """``step(x, u, p, dt) -> x_next`` with the model of one vehicle."""

    def __init__(self, model: VehicleModel) -> None:
        self.model = model

    @cached_property
    def function(self) -> ca.Function:
        x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("p", NP)
        dt = ca.SX.sym("dt")
        x1 = sdirk2_step(lambda z: self.model.time_derivative(z, u, p), x, dt, [u, p])
        return ca.Function("sdirk2_step", [x, u, p, dt], [x1], ["x", "u", "p", "dt"], ["x1"])

    def step(self, x: np.ndarray, u: np.ndarray, p, dt: float) -> np.ndarray:
        """One step of ``dt`` seconds from state ``x`` with inputs ``u`` held."""
        return np.asarray(self.function(x, u, p, dt)).ravel()
