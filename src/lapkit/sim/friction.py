"""True road friction along the track: constant, a lower-friction stretch, or a TOML table."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lapkit.errors import InputError

#: The paper's Fig. 9 experiment: friction 1.0 everywhere except a stretch at 0.93.
DROP_HIGH, DROP_LOW, DROP_START_M, DROP_END_M, DROP_RAMP_M = 1.0, 0.93, 900.0, 1700.0, 20.0


@dataclass(frozen=True)
class FrictionProfile:
    """``μ_f(s), μ_r(s)`` by periodic linear interpolation of a table over one lap."""

    name: str
    s_m: np.ndarray
    mu_front: np.ndarray
    mu_rear: np.ndarray
    length_m: float | None = None  #: wrap s modulo this (None: clamp at the table's ends)

    def at(self, s: float) -> tuple[float, float]:
        if self.s_m.size == 1:
            return float(self.mu_front[0]), float(self.mu_rear[0])
        sw = s % self.length_m if self.length_m else s
        return (float(np.interp(sw, self.s_m, self.mu_front)),
                float(np.interp(sw, self.s_m, self.mu_rear)))

    def describe(self) -> str:
        lo = min(self.mu_front.min(), self.mu_rear.min())
        hi = max(self.mu_front.max(), self.mu_rear.max())
        return f"{self.name} (μ {lo:.3f}–{hi:.3f})" if lo != hi else f"{self.name} (μ {lo:.3f})"


def constant(mu_front: float, mu_rear: float, name: str = "constant") -> FrictionProfile:
    return FrictionProfile(name, np.array([0.0]), np.array([float(mu_front)]),
                           np.array([float(mu_rear)]))


def drop(length_m: float, *, high: float = DROP_HIGH, low: float = DROP_LOW,
         start_m: float = DROP_START_M, end_m: float = DROP_END_M,
         ramp_m: float = DROP_RAMP_M) -> FrictionProfile:
    """``high`` on both axles, ``low`` on ``[start, end]`` of every lap (linear ramps)."""
    s = np.array([0.0, start_m, start_m + ramp_m, end_m - ramp_m, end_m, length_m])
    mu = np.array([high, high, low, low, high, high])
    return FrictionProfile("drop", s, mu, mu.copy(), length_m)


def load_profile(spec: str, vehicle, length_m: float) -> FrictionProfile:
    """``nominal`` (the vehicle's μ_f, μ_r), ``drop``, or a TOML file::

        s_m = [0, 800, 820, 1500, 1520]     # arc length, m (periodic over the lap)
        mu_front = [1.0, 1.0, 0.9, 0.9, 1.0]
        mu_rear  = [1.0, 1.0, 0.9, 0.9, 1.0]  # or one list ``mu = [...]`` for both axles
    """
    if spec == "nominal":
        return constant(vehicle.tyres.mu_front, vehicle.tyres.mu_rear, "nominal")
    if spec == "drop":
        return drop(length_m)
    path = Path(spec)
    if not path.is_file():
        raise InputError("friction profile: expected 'nominal', 'drop' or a TOML file", path)
    try:
        data = tomllib.loads(path.read_text())
        s = np.asarray(data["s_m"], dtype=float)
        mu_f = np.asarray(data.get("mu_front", data.get("mu")), dtype=float)
        mu_r = np.asarray(data.get("mu_rear", data.get("mu")), dtype=float)
    except (KeyError, ValueError, TypeError, tomllib.TOMLDecodeError) as err:
        raise InputError(f"friction profile: needs s_m and mu (or mu_front/mu_rear) ({err})",
                         path) from None
    if not (s.shape == mu_f.shape == mu_r.shape) or s.size < 1 or np.any(np.diff(s) < 0):
        raise InputError("friction profile: s_m, mu_front, mu_rear must be equally long and "
                         "s_m increasing", path)
    if np.any(mu_f <= 0.05) or np.any(mu_r <= 0.05) or np.any(mu_f > 3) or np.any(mu_r > 3):
        raise InputError("friction profile: μ must be in (0.05, 3]", path)
    return FrictionProfile(path.stem, s, mu_f, mu_r, length_m)
