"""The points of a sweep: a TOML file read and checked whole before anything runs.

::

    # every point: these keys (any SimSettings field, and track, vehicle, plant, mu_profile,
    # reference_mu_limit, label)
    track = "thunderhill_west"
    solver = "rti-hpipm"
    distance_m = 300.0

    [grid]                  # the cartesian product of these lists ...
    mu_limit = [0.9, 0.95]
    seed = [0, 1, 2]

    [[points]]              # ... for each of these points (default: one empty point)
    controller = "fixed"
    mu_init = 0.85

A point is the top-level keys, then the point's, then one combination of the grid's (a key in
both a point and the grid is refused). Every mistake — an unknown key, a value of the wrong
type or out of range, an unknown solver, a grid that is not lists — is one
:class:`~lapkit.errors.ParameterError` naming the file and the key (``points[1].mu_init``,
``grid.seed``); tracks, vehicles and friction profiles are loaded by :mod:`lapkit.scale.sweep`
before the first simulation.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import itertools
import json
import math
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lapkit.errors import InputError, ParameterError


class Controller(enum.Enum):
    """Whether the UKF's friction estimate feeds the NMPC."""

    ADAPTIVE = "adaptive"
    FIXED = "fixed"


class RearWheelSpeed(enum.Enum):
    """How the model's one rear wheel speed is made from the two measured ones."""

    LOAD_WEIGHTED = "load-weighted"
    MEAN = "mean"


#: the keys of a point besides SimSettings' fields: where, which cars, the true friction
#: (``nominal``, ``drop`` or a profile TOML) and a free label
EXTRA_KEYS: dict[str, tuple[type, Any]] = {
    "track": (str, "thunderhill_west"), "vehicle": (str, "lc500"), "plant": (str, ""),
    "mu_profile": (str, "nominal"), "label": (str, ""),
    #: the μ_lim of the reference lap (default: the point's ``mu_limit``, as ``lapkit
    #: simulate --reference-mu-limit``): one reference for a sweep over ``mu_limit``
    "reference_mu_limit": (float, None),
}
#: a sweep point calls its NMPC in line unless the point says ``nmpc_process = true``: the
#: sweep's parallelism is across points, one worker process per core (a forked NMPC per point
#: would run two processes per core; the runs are the same either way, lapkit.sim.worker)
SWEEP_NMPC_PROCESS = False
#: SimSettings fields a sweep does not vary (nested settings)
EXCLUDED_FIELDS = ("noise",)
#: closed ranges of numeric settings (the ranges of ``lapkit simulate``'s options)
RANGES: dict[str, tuple[float, float]] = {
    "laps": (0.01, 50.0), "distance_m": (1.0, 1e6), "max_time_s": (0.01, 1e5),
    "mu_init": (0.3, 1.6), "mu_init_front": (0.3, 1.6), "mu_init_rear": (0.3, 1.6),
    "mu_limit": (0.1, 1.0), "static_brake_ratio": (0.05, 20.0), "seed": (0, 2**32 - 1),
    "s0_m": (0.0, 1e6), "shift_min_interval_s": (0.0, 10.0),
    "ukf_initial_friction_variance": (1e-8, 1.0), "reference_mu_limit": (0.1, 1.0),
}
#: settings whose value is one of a set of names
CHOICES: dict[str, type[enum.Enum]] = {"controller": Controller,
                                       "rear_wheel_speed": RearWheelSpeed}


def sim_fields() -> dict[str, Any]:
    """The SimSettings fields a point may set, with their resolved types."""
    from lapkit.sim.loop import SimSettings

    hints = typing.get_type_hints(SimSettings)
    return {f.name: hints[f.name] for f in dataclasses.fields(SimSettings)
            if f.name not in EXCLUDED_FIELDS}


def known_keys() -> list[str]:
    return sorted([*sim_fields(), *EXTRA_KEYS])


@dataclass(frozen=True)
class SweepPoint:
    """One point: its position in the file's order, the values it sets (TOML types) and
    the key that names it (a hash of those values and of the files they name)."""

    index: int
    values: dict[str, Any]
    key: str

    def get(self, name: str) -> Any:
        """The value of ``name`` at this point (an extra key's default when not set)."""
        if name in self.values:
            return self.values[name]
        return EXTRA_KEYS[name][1] if name in EXTRA_KEYS else None

    def sim_settings(self):
        """The point's :class:`lapkit.sim.loop.SimSettings`."""
        from lapkit.sim.loop import SimSettings

        kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in self.values.items()
              if k not in EXTRA_KEYS}
        if "nmpc_process" in sim_fields():
            kw.setdefault("nmpc_process", SWEEP_NMPC_PROCESS)
        return SimSettings(**kw)


@dataclass(frozen=True)
class SweepGrid:
    """A checked sweep file: its points in order."""

    source: str
    points: list[SweepPoint]

    @property
    def keys(self) -> list[str]:
        return [p.key for p in self.points]


def _allowed(hint) -> tuple[set[type], bool]:
    """The TOML value types a field's annotation takes, and whether it is a tuple."""
    args = typing.get_args(hint) if isinstance(hint, types.UnionType) or \
        typing.get_origin(hint) is typing.Union else (hint,)
    kinds: set[type] = set()
    is_tuple = False
    for a in args:
        if a is type(None):
            continue
        if typing.get_origin(a) is tuple:
            is_tuple = True
        elif a in (int, float, str, bool):
            kinds.add(a)
    return kinds, is_tuple


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def check_value(name: str, value: Any, where: str) -> Any:
    """``value`` of key ``name`` checked (type, range, choices); ``where`` names it in the
    error (``grid.seed``). Returns it (an int given for a float field as a float)."""
    fields = sim_fields()
    if name in EXTRA_KEYS and EXTRA_KEYS[name][0] is float:
        if not _number(value) or not math.isfinite(value):
            raise ParameterError(f"must be a number, got {value!r}", source=where)
        lo, hi = RANGES[name]
        if not lo <= value <= hi:
            raise ParameterError(f"must be in [{lo:g}, {hi:g}], got {value}", source=where)
        return float(value)
    if name in EXTRA_KEYS:
        if not isinstance(value, str) or (name != "label" and not value):
            raise ParameterError(f"must be a non-empty string, got {value!r}", source=where)
        return value
    if name not in fields:
        raise ParameterError(f"unknown key (known: {', '.join(known_keys())})", source=where)
    kinds, is_tuple = _allowed(fields[name])
    if is_tuple:
        if not isinstance(value, list) or not value or not all(_number(x) for x in value):
            raise ParameterError(f"must be a list of numbers, got {value!r}", source=where)
        if not all(math.isfinite(x) and x > 0 for x in value):
            raise ParameterError(f"must be positive numbers, got {value!r}", source=where)
        return [float(x) for x in value]
    if bool in kinds:
        if not isinstance(value, bool):
            raise ParameterError(f"must be true or false, got {value!r}", source=where)
        return value
    if str in kinds:
        if not isinstance(value, str):
            raise ParameterError(f"must be a string, got {value!r}", source=where)
        if name in CHOICES:
            names = [c.value for c in CHOICES[name]]
            if value not in names:
                raise ParameterError(f"must be one of {', '.join(names)}, got {value!r}",
                                     source=where)
        if name == "solver":
            from lapkit.nmpc import PRESETS

            if value not in PRESETS:
                raise ParameterError(f"unknown solver configuration {value!r} (known: "
                                     f"{', '.join(PRESETS)})", source=where)
        return value
    if int in kinds and float not in kinds:
        if not isinstance(value, int) or isinstance(value, bool):
            raise ParameterError(f"must be an integer, got {value!r}", source=where)
    elif not _number(value):
        raise ParameterError(f"must be a number, got {value!r}", source=where)
    if not math.isfinite(value):
        raise ParameterError(f"must be finite, got {value}", source=where)
    lo, hi = RANGES.get(name, (-math.inf, math.inf))
    if not lo <= value <= hi:
        raise ParameterError(f"must be in [{lo:g}, {hi:g}], got {value}", source=where)
    return float(value) if float in kinds else value


def _file_digest(spec: str) -> str | None:
    """SHA-256 of the file a value names (a vehicle, plant, profile or track file), if any."""
    path = Path(spec)
    if spec.endswith((".toml", ".csv", ".json")) or path.is_file():
        try:
            return hashlib.sha256(path.read_bytes()).hexdigest()
        except OSError:
            return None
    return None


def point_key(values: dict[str, Any]) -> str:
    """A point's name: 12 hex digits of a hash of its values and of the files they name
    (so that a rerun resumes only points whose inputs are the same)."""
    files = {k: _file_digest(v) for k, v in values.items()
             if k in ("track", "vehicle", "plant", "mu_profile") and isinstance(v, str)}
    text = json.dumps({"values": values, "files": files}, sort_keys=True)
    return "p" + hashlib.sha256(text.encode()).hexdigest()[:12]


def parse_grid(data: dict, source: str) -> SweepGrid:
    """The points of a parsed sweep file (see the module's docstring)."""
    base = {k: v for k, v in data.items() if k not in ("grid", "points")}
    grid = data.get("grid", {})
    points = data.get("points", [{}])
    if not isinstance(grid, dict):
        raise ParameterError("must be a table of lists ([grid])", source=f"{source}: grid")
    if not isinstance(points, list) or not points or \
            not all(isinstance(p, dict) for p in points):
        raise ParameterError("must be a list of tables ([[points]])",
                             source=f"{source}: points")
    checked_base = {k: check_value(k, v, f"{source}: {k}") for k, v in base.items()}
    axes = {}
    for k, values in grid.items():
        where = f"{source}: grid.{k}"
        if not isinstance(values, list) or not values:
            raise ParameterError("must be a non-empty list of values", source=where)
        axes[k] = [check_value(k, v, where) for v in values]
    out: list[SweepPoint] = []
    seen: dict[str, int] = {}
    for j, point in enumerate(points):
        own = {k: check_value(k, v, f"{source}: points[{j}].{k}") for k, v in point.items()}
        both = sorted(set(own) & set(axes))
        if both:
            raise ParameterError("is set both by the point and by [grid]",
                                 source=f"{source}: points[{j}].{both[0]}")
        for combo in itertools.product(*axes.values()):
            values = {**checked_base, **own, **dict(zip(axes, combo, strict=True))}
            where = f"{source}: points[{j}]" if not axes else \
                f"{source}: points[{j}] × grid {dict(zip(axes, combo, strict=True))}"
            point_obj = SweepPoint(len(out), values, point_key(values))
            try:
                point_obj.sim_settings()  # SimSettings' own checks (e.g. plan latency)
            except ParameterError as err:
                raise ParameterError(f"{err.source}: {err.detail}", source=where) from None
            if point_obj.key in seen:
                raise ParameterError(f"is the same as point {seen[point_obj.key]}",
                                     source=f"{where} (point {len(out)})")
            seen[point_obj.key] = len(out)
            out.append(point_obj)
    return SweepGrid(source, out)


def load_grid(path: str | Path) -> SweepGrid:
    """Read and check a sweep file (one-line :class:`ParameterError`/:class:`InputError`)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such sweep file", source=path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise InputError(f"not valid TOML ({' '.join(str(err).split())})", source=path) \
            from None
    return parse_grid(data, str(path))
