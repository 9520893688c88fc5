"""True road friction along the track: constant, a lower-friction stretch, or a TOML table.

The profiles are built on the **plant's** friction (the true car of ``lapkit simulate
--plant``; without it, the ``--vehicle``): ``nominal`` is its ``μ_f, μ_r``, ``drop`` and the
``scale`` tables multiply them; only a table's ``mu`` keys give absolute values.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lapkit.errors import InputError

#: After the paper's Fig. 8 (the UKF's estimate on its hot lap, Sec. VI; Fig. 9 shows the
#: slower speed it caused): the front estimate "drops as low as 0.93 compared to the
#: reference trajectory value of 1.004" over s ≈ 2500–3300 m, an 800 m stretch in the middle
#: of the 2-mile circuit. Here: an 800 m stretch in the middle of the short circuit at 0.93 ×
#: the plant's friction on both axles (:func:`load_profile` applies the factor), 1.0 elsewhere.
DROP_HIGH, DROP_LOW, DROP_START_M, DROP_END_M, DROP_RAMP_M = 1.0, 0.93, 900.0, 1700.0, 20.0
DROP_FACTOR = DROP_LOW / DROP_HIGH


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


def drop(length_m: float, mu_front: float = DROP_HIGH, mu_rear: float = DROP_HIGH, *,
         factor: float = DROP_FACTOR, start_m: float = DROP_START_M, end_m: float = DROP_END_M,
         ramp_m: float = DROP_RAMP_M) -> FrictionProfile:
    """``μ_f, μ_r`` (default 1.0), times ``factor`` (0.93) on ``[start, end]`` of every lap
    (linear ramps)."""
    s = np.array([0.0, start_m, start_m + ramp_m, end_m - ramp_m, end_m, length_m])
    shape = np.array([1.0, 1.0, factor, factor, 1.0, 1.0])
    return FrictionProfile("drop", s, mu_front * shape, mu_rear * shape, length_m)


def load_profile(spec: str, vehicle, length_m: float) -> FrictionProfile:
    """The true friction of ``vehicle`` — the **plant's** (the true car, not the model the
    controller believes): ``nominal`` (its μ_f, μ_r), ``drop`` (them, × 0.93 on 900–1700 m),
    or a TOML file, either factors of its friction::

        s_m = [0, 800, 820, 1500, 1520]     # arc length, m (periodic over the lap)
        scale_front = [1.0, 1.0, 0.9, 0.9, 1.0]
        scale_rear  = [1.0, 1.0, 0.9, 0.9, 1.0]  # or one list ``scale = [...]`` for both

    or absolute friction (``mu_front``/``mu_rear`` or ``mu``; the vehicle's is then unused).
    """
    t = vehicle.tyres
    if spec == "nominal":
        return constant(t.mu_front, t.mu_rear, "nominal")
    if spec == "drop":
        return drop(length_m, t.mu_front, t.mu_rear)
    path = Path(spec)
    if not path.is_file():
        raise InputError("friction profile: expected 'nominal', 'drop' or a TOML file", path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise InputError(f"friction profile: not valid TOML ({err})", path) from None
    absolute = {"mu", "mu_front", "mu_rear"} & set(data)
    relative = {"scale", "scale_front", "scale_rear"} & set(data)
    if absolute and relative:
        raise InputError("friction profile: give either mu (absolute) or scale (factors of "
                         "the vehicle's friction) keys, not both", path)
    unknown = set(data) - {"s_m", "mu", "mu_front", "mu_rear", "scale", "scale_front",
                           "scale_rear"}
    if unknown:
        raise InputError(f"friction profile: unknown key(s) {', '.join(sorted(unknown))}",
                         path)
    key = "scale" if relative else "mu"
    raw = (data.get("s_m"), data.get(f"{key}_front", data.get(key)),
           data.get(f"{key}_rear", data.get(key)))
    try:
        if any(v is None for v in raw):
            raise ValueError("missing")
        s, mu_f, mu_r = (np.atleast_1d(np.asarray(v, dtype=float)) for v in raw)
        if s.ndim != 1 or mu_f.ndim != 1 or mu_r.ndim != 1:
            raise ValueError("not a list")
    except (ValueError, TypeError):
        raise InputError("friction profile: needs s_m and mu or scale (or their _front/_rear) "
                         "as lists of numbers", path) from None
    if relative:
        if np.any(mu_f <= 0) or np.any(mu_r <= 0):
            raise InputError("friction profile: scale factors must be > 0", path)
        mu_f, mu_r = mu_f * t.mu_front, mu_r * t.mu_rear
    if not (s.shape == mu_f.shape == mu_r.shape) or s.size < 1 or np.any(np.diff(s) < 0):
        raise InputError("friction profile: s_m, mu_front, mu_rear must be equally long and "
                         "s_m increasing", path)
    if np.any(mu_f <= 0.05) or np.any(mu_r <= 0.05) or np.any(mu_f > 3) or np.any(mu_r > 3):
        raise InputError("friction profile: μ must be in (0.05, 3]", path)
    return FrictionProfile(path.stem, s, mu_f, mu_r, length_m)
