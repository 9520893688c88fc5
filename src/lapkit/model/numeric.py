"""Numpy evaluation of the CasADi model, vectorised with ``Function.map``.

The simulator, the UKF and calibration call the *same* CasADi functions the optimisers use;
this module only moves arrays in and out. Rows are samples: ``x`` is ``(N, NX)`` (or ``(NX,)``),
and any argument with a single row is broadcast to all ``N``.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from lapkit.model.dynamics import (
    NP,
    NU,
    NX,
    OUTPUT_NAMES,
    STATE_NAMES,
    VehicleModel,
)
from lapkit.vehicle.params import VehicleParams


class NumericModel:
    """Array-in, array-out access to a :class:`VehicleModel`."""

    def __init__(self, vehicle: VehicleParams | VehicleModel) -> None:
        self.model = vehicle if isinstance(vehicle, VehicleModel) else VehicleModel(vehicle)

    @staticmethod
    @lru_cache(maxsize=64)
    def _mapped(fn: ca.Function, n: int) -> ca.Function:
        return fn if n == 1 else fn.map(n, "serial")

    def _call(self, fn: ca.Function, widths: tuple[int, ...], *args) -> np.ndarray:
        arrays = [np.atleast_2d(np.asarray(a, dtype=float)) for a in args]
        for arr, width, name in zip(arrays, widths, fn.name_in(), strict=True):
            if arr.shape[1] != width:
                raise ValueError(f"{fn.name()}: argument '{name}' needs {width} columns, "
                                 f"got shape {arr.shape}")
        n = max(arr.shape[0] for arr in arrays)
        for arr, name in zip(arrays, fn.name_in(), strict=True):
            if arr.shape[0] not in (1, n):
                raise ValueError(f"{fn.name()}: argument '{name}' has {arr.shape[0]} rows, "
                                 f"expected 1 or {n}")
        cols = [np.ascontiguousarray(np.broadcast_to(arr, (n, arr.shape[1])).T)
                for arr in arrays]
        out = self._mapped(fn, n)(*cols)
        return np.asarray(out).T.reshape(n, -1)

    def time_derivative(self, x, u, p) -> np.ndarray:
        """``ẋ`` for rows of ``x`` (N, NX), ``u`` (N, NU), ``p`` (N, NP) → (N, NX)."""
        return self._call(self.model.f_time, (NX, NU, NP), x, u, p)

    def spatial_derivative(self, x, u, p) -> np.ndarray:
        """``dx/ds`` → (N, NX)."""
        return self._call(self.model.f_space, (NX, NU, NP), x, u, p)

    def outputs(self, x, p) -> np.ndarray:
        """Model outputs (:data:`~lapkit.model.dynamics.OUTPUT_NAMES`) → (N, n_outputs)."""
        return self._call(self.model.f_outputs, (NX, NP), x, p)

    def output_dict(self, x, p) -> dict[str, np.ndarray]:
        """Outputs as a dict of 1-D arrays keyed by name."""
        y = self.outputs(x, p)
        return {name: y[:, i] for i, name in enumerate(OUTPUT_NAMES)}


def state_vector(**values: float) -> np.ndarray:
    """A state vector from keyword values (by :data:`STATE_NAMES`); unset entries are 0."""
    x = np.zeros(NX)
    for key, value in values.items():
        if key not in STATE_NAMES:
            raise KeyError(f"unknown state '{key}' (known: {', '.join(STATE_NAMES)})")
        x[STATE_NAMES.index(key)] = value
    return x
