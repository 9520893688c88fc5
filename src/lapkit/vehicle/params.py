"""Typed vehicle parameters, loaded from and written to TOML.

Every field is in SI units (the unit is in the field name). A vehicle file has one TOML table
per dataclass below (``[chassis]``, ``[tyres]``, ...). A file may start with
``base = "lc500"`` to inherit every value it does not set from a preset — or ``base =
"other.toml"``, another vehicle file (relative to this file's folder; it may have its own
``base``) — without ``base`` it must set every key. Unknown keys, missing keys, wrong types
and out-of-range values raise :class:`~lapkit.errors.ParameterError` naming the file and the
key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, get_type_hints

import tomli_w

from lapkit.errors import ParameterError
from lapkit.fileio import atomic_path

PRESET_DIR = Path(__file__).with_name("presets")

# Range checks: name -> (low, high, inclusive-low). Anything not listed must be finite.
_POSITIVE = (0.0, math.inf, False)
_NONNEG = (0.0, math.inf, True)


def _param(default: Any = dataclasses.MISSING, *, bounds: tuple = _POSITIVE, doc: str = ""):
    """A dataclass field carrying its valid range and a docstring."""
    return field(default=default, metadata={"bounds": bounds, "doc": doc})


@dataclass(frozen=True)
class Chassis:
    """Rigid-body and geometry data of the car."""

    mass_kg: float = _param(doc="total mass as tested, kg")
    cg_to_front_axle_m: float = _param(doc="a: CG to front axle, m")
    cg_to_rear_axle_m: float = _param(doc="b: CG to rear axle, m")
    cg_height_m: float = _param(doc="h_cg: CG height above ground, m")
    track_width_front_m: float = _param(doc="front track width (tread), m")
    track_width_rear_m: float = _param(doc="rear track width (tread), m")
    yaw_inertia_kgm2: float = _param(doc="I_z, kg m^2")
    body_width_m: float = _param(doc="overall body width (track-bound margin is half), m")

    @property
    def wheelbase_m(self) -> float:
        """L = a + b, m."""
        return self.cg_to_front_axle_m + self.cg_to_rear_axle_m


@dataclass(frozen=True)
class Tyres:
    """Isotropic coupled-slip Fiala tyres, lumped per axle (paper section II-B)."""

    cornering_stiffness_front_npr: float = _param(doc="C_f, axle, N/rad (slip in tan space)")
    cornering_stiffness_rear_npr: float = _param(doc="C_r, axle, N/rad (slip in tan space)")
    mu_front: float = _param(bounds=(0.05, 3.0, True), doc="nominal front friction, -")
    mu_rear: float = _param(bounds=(0.05, 3.0, True), doc="nominal rear friction, -")
    radius_m: float = _param(doc="loaded tyre radius r_w, m")
    rear_axle_inertia_kgm2: float = _param(doc="I_w, lumped rear axle spin inertia, kg m^2")


@dataclass(frozen=True)
class LoadTransfer:
    """First-order longitudinal load transfer (paper Eq. wt_model)."""

    k_1ps: float = _param(doc="k: inverse time constant of dF_z, 1/s (paper: 3.01)")


@dataclass(frozen=True)
class Powertrain:
    """Engine, gearbox and driveline. The model's drive torque is at the rear axle."""

    engine_speed_rpm: tuple[float, ...] = _param(doc="full-load curve speeds, rpm, increasing")
    engine_torque_nm: tuple[float, ...] = _param(doc="full-load engine torque at those speeds, N m")
    max_power_w: float = _param(doc="rated engine power, W (caps the curve)")
    idle_speed_rpm: float = _param(doc="idle speed, rpm")
    redline_rpm: float = _param(doc="maximum engine speed, rpm")
    engine_drag_torque_nm: float = _param(bounds=_NONNEG, doc="closed-throttle drag, N m")
    gear_ratios: tuple[float, ...] = _param(doc="gearbox ratios, 1st first")
    final_drive_ratio: float = _param(doc="differential ratio")
    driveline_efficiency: float = _param(bounds=(0.0, 1.0, False), doc="gearbox+diff, -")
    drive_torque_rate_max_nmps: float = _param(doc="|dτ/dt| limit at the rear axle, N m/s")


@dataclass(frozen=True)
class Brakes:
    """Per-axle brake torque limits; brake torques are <= 0 (paper convention)."""

    max_torque_front_nm: float = _param(doc="largest front axle brake torque magnitude, N m")
    max_torque_rear_nm: float = _param(doc="largest rear axle brake torque magnitude, N m")
    max_rate_nmps: float = _param(doc="|dτ_brake/dt| limit per axle, N m/s")


@dataclass(frozen=True)
class Steering:
    """Roadwheel angle limits (not handwheel)."""

    max_angle_rad: float = _param(doc="|δ| limit, rad")
    max_rate_radps: float = _param(doc="|δ̇| limit, rad/s")
    max_accel_radps2: float = _param(doc="|δ̈| limit, rad/s^2")


@dataclass(frozen=True)
class Resistance:
    """Aerodynamic drag and rolling resistance (set both to 0 for the paper's model)."""

    drag_area_m2: float = _param(bounds=_NONNEG, doc="C_d A, m^2")
    air_density_kgpm3: float = _param(doc="air density, kg/m^3")
    rolling_resistance: float = _param(bounds=_NONNEG, doc="rolling resistance coefficient, -")


@dataclass(frozen=True)
class VehicleParams:
    """Everything the model needs to know about one car."""

    name: str
    chassis: Chassis
    tyres: Tyres
    load_transfer: LoadTransfer
    powertrain: Powertrain
    brakes: Brakes
    steering: Steering
    resistance: Resistance
    description: str = ""
    gravity_mps2: float = 9.81

    def replace(self, **sections: Any) -> VehicleParams:
        """Copy with some sections (or ``section__key=value`` entries) replaced."""
        updates: dict[str, Any] = {}
        for key, value in sections.items():
            if "__" in key:
                section, name = key.split("__", 1)
                base = updates.get(section, getattr(self, section))
                updates[section] = dataclasses.replace(base, **{name: value})
            else:
                updates[key] = value
        return dataclasses.replace(self, **updates)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (TOML/JSON-ready; tuples become lists)."""
        out: dict[str, Any] = {"name": self.name, "description": self.description,
                               "gravity_mps2": self.gravity_mps2}
        for name in _SECTIONS:
            section = getattr(self, name)
            out[name] = {f.name: (list(v) if isinstance(v := getattr(section, f.name), tuple)
                                  else v) for f in fields(section)}
        out["chassis"]["wheelbase_m"] = self.chassis.wheelbase_m
        return out


_SECTIONS: dict[str, type] = {
    "chassis": Chassis,
    "tyres": Tyres,
    "load_transfer": LoadTransfer,
    "powertrain": Powertrain,
    "brakes": Brakes,
    "steering": Steering,
    "resistance": Resistance,
}
_TOP_LEVEL = {"name": str, "description": str, "gravity_mps2": float}
_DERIVED = {("chassis", "wheelbase_m")}


def _check_value(source: str, key: str, value: Any, hint: Any, bounds: tuple) -> Any:
    """Coerce and range-check one value; raise ParameterError naming ``key``."""
    if hint in (float, "float"):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f"'{key}' must be a number, got {value!r}", source)
        value = float(value)
        values = (value,)
    elif hint in (tuple[float, ...], "tuple[float, ...]"):
        if not isinstance(value, list | tuple) or not value:
            raise ParameterError(f"'{key}' must be a non-empty list of numbers", source)
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in value):
            raise ParameterError(f"'{key}' must contain only numbers, got {value!r}", source)
        value = tuple(float(v) for v in value)
        values = value
    else:
        if not isinstance(value, str):
            raise ParameterError(f"'{key}' must be a string, got {value!r}", source)
        return value
    low, high, inclusive = bounds
    for v in values:
        ok = math.isfinite(v) and v <= high and (v >= low if inclusive else v > low)
        if not ok:
            side = ">=" if inclusive else ">"
            raise ParameterError(f"'{key}' = {v!r} is out of range (must be {side} {low}"
                                 f" and <= {high})", source)
    return value


def _build_section(source: str, name: str, cls: type, table: Any, base: Any | None) -> Any:
    if not isinstance(table, dict):
        raise ParameterError(f"'{name}' must be a table", source)
    hints = get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    for key in table:
        if key not in known and (name, key) not in _DERIVED:
            raise ParameterError(f"unknown key '{name}.{key}' (known: {', '.join(sorted(known))})",
                                 source)
    values: dict[str, Any] = {}
    for f in fields(cls):
        key = f"{name}.{f.name}"
        if f.name in table:
            values[f.name] = _check_value(source, key, table[f.name], hints[f.name],
                                          f.metadata["bounds"])
        elif base is not None:
            values[f.name] = getattr(base, f.name)
        else:
            raise ParameterError(f"missing key '{key}'", source)
    return cls(**values)


def _validate_consistency(source: str, p: VehicleParams) -> None:
    pt = p.powertrain
    if len(pt.engine_speed_rpm) != len(pt.engine_torque_nm):
        raise ParameterError("'powertrain.engine_speed_rpm' and 'powertrain.engine_torque_nm' "
                             "must have the same length", source)
    if any(b <= a for a, b in zip(pt.engine_speed_rpm, pt.engine_speed_rpm[1:], strict=False)):
        raise ParameterError("'powertrain.engine_speed_rpm' must be strictly increasing", source)
    if not pt.idle_speed_rpm < pt.redline_rpm:
        raise ParameterError("'powertrain.idle_speed_rpm' must be below 'redline_rpm'", source)
    if pt.engine_speed_rpm[-1] < pt.redline_rpm:
        raise ParameterError("'powertrain.engine_speed_rpm' must reach 'redline_rpm'", source)
    if any(b >= a for a, b in zip(pt.gear_ratios, pt.gear_ratios[1:], strict=False)):
        raise ParameterError("'powertrain.gear_ratios' must decrease from 1st gear", source)
    c = p.chassis
    if c.cg_height_m > min(c.track_width_front_m, c.track_width_rear_m):
        raise ParameterError("'chassis.cg_height_m' exceeds the track width", source)


def vehicle_from_dict(data: dict[str, Any], source: str = "<dict>", *,
                      folder: Path | None = None,
                      _chain: tuple[Path, ...] = ()) -> VehicleParams:
    """Build and validate :class:`VehicleParams` from a nested dict (a parsed TOML file);
    ``folder``: where a ``base`` that names a file is looked for (default: the working
    directory)."""
    data = dict(data)
    base: VehicleParams | None = None
    if "base" in data:
        base_name = data.pop("base")
        if not isinstance(base_name, str):
            raise ParameterError("'base' must be a preset name or a vehicle file", source)
        if base_name.lower().endswith(".toml"):
            base_path = ((folder or Path.cwd()) / base_name).resolve()
            if base_path in _chain:
                raise ParameterError(f"'base' = {base_name!r} refers back to itself", source)
            try:
                base = load_vehicle(base_path, _chain=_chain)
            except ParameterError as err:
                raise ParameterError(f"base {base_name!r}: {err}", source) from None
        else:
            base = load_preset(base_name)
    allowed = set(_SECTIONS) | set(_TOP_LEVEL)
    for key in data:
        if key not in allowed:
            raise ParameterError(f"unknown key '{key}' (known: {', '.join(sorted(allowed))})",
                                 source)
    sections = {}
    for name, cls in _SECTIONS.items():
        if name in data:
            sections[name] = _build_section(source, name, cls, data[name],
                                            None if base is None else getattr(base, name))
        elif base is not None:
            sections[name] = getattr(base, name)
        else:
            raise ParameterError(f"missing table '[{name}]'", source)
    top: dict[str, Any] = {}
    for key, kind in _TOP_LEVEL.items():
        if key in data:
            top[key] = _check_value(source, key, data[key], kind, _POSITIVE)
        elif base is not None:
            top[key] = getattr(base, key)
        elif key == "name":
            raise ParameterError("missing key 'name'", source)
    params = VehicleParams(**top, **sections)
    _validate_consistency(source, params)
    return params


def load_vehicle(path: str | Path, *, _chain: tuple[Path, ...] = ()) -> VehicleParams:
    """Load a vehicle TOML file (see module docstring)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParameterError("no such file", path) from None
    except (OSError, UnicodeDecodeError) as err:
        raise ParameterError(f"cannot read ({err.__class__.__name__})", path) from err
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ParameterError(f"not valid TOML ({err})", path) from err
    return vehicle_from_dict(data, str(path), folder=path.parent,
                             _chain=(*_chain, path.resolve()))


def list_presets() -> list[str]:
    """Names of the shipped vehicle presets."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load_preset(name: str) -> VehicleParams:
    """Load a shipped preset by name (e.g. ``lc500``)."""
    path = PRESET_DIR / f"{name}.toml"
    if not path.is_file():
        raise ParameterError(f"unknown vehicle preset '{name}' (available: "
                             f"{', '.join(list_presets())})")
    return load_vehicle(path)


def resolve_vehicle(spec: str | Path | None) -> VehicleParams:
    """A preset name, a path to a TOML file, or None for the default ``lc500``."""
    if spec is None:
        return load_preset("lc500")
    text = str(spec)
    if text.endswith(".toml") or Path(text).exists():
        return load_vehicle(text)
    return load_preset(text)


def save_vehicle(params: VehicleParams, path: str | Path, *, force: bool = False) -> None:
    """Write a complete vehicle TOML file (atomically; refuses to overwrite without force)."""
    data = params.to_dict()
    data["chassis"].pop("wheelbase_m")
    with atomic_path(path, force=force) as tmp:
        tmp.write_text(tomli_w.dumps(data), encoding="utf-8")
