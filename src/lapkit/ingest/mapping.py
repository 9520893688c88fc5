"""Which topic / CAN signal feeds which session channel: the mapping file (TOML).

The defaults (:data:`DEFAULT_MAPPING`) cover the OxTS ROS 2 driver topics and lapkit's writer
(``lapkit_lc500.dbc``). A mapping file overrides any key; an example for a stock Toyota bus::

    [can.signals]
    wheel_speed_fl_radps = "WHEEL_SPEEDS.WHEEL_SPEED_FL"
    roadwheel_angle_rad = "STEER_ANGLE_SENSOR.STEER_ANGLE"

    [can.scale]                  # multiply the DBC's physical value (unit conversion)
    wheel_speed_fl_radps = 0.7937   # km/h -> rad/s for a 0.35 m wheel: 1 / 3.6 / 0.35
    roadwheel_angle_rad = 0.001208  # handwheel deg -> roadwheel rad, steering ratio 14.45

    [session]
    required = ["x_m", "y_m", "speed_mps", "yaw_rate_radps"]
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

from lapkit.errors import ParameterError

WHEELS = ("fl", "fr", "rl", "rr")

DEFAULT_MAPPING: dict[str, Any] = {
    "nav": {
        # "auto": NCOM packets when any were recorded, else the driver topics
        "source": "auto",
        "ncom_topics": ["/ins/ncom", "ins/ncom", "ncom"],
        "imu": "/ins/imu",
        "nav_sat_fix": "/ins/nav_sat_fix",
        "velocity": "/ins/velocity",
        "odometry": "/ins/odometry",
    },
    "can": {
        "topics": ["/can/rx", "can/rx", "can"],
        "signals": {
            "roadwheel_angle_rad": "LAPKIT_STEER_FB.ROADWHEEL_ANGLE",
            "engine_torque_nm": "LAPKIT_POWERTRAIN_FB.ENGINE_TORQUE",
            "drive_torque_nm": "LAPKIT_POWERTRAIN_FB.DRIVE_TORQUE",
            "engine_speed_radps": "LAPKIT_POWERTRAIN_FB.ENGINE_SPEED",
            "gear": "LAPKIT_POWERTRAIN_FB.GEAR",
            "roadwheel_angle_cmd_rad": "LAPKIT_STEER_CMD.ROADWHEEL_ANGLE_CMD",
            "engine_torque_cmd_nm": "LAPKIT_TORQUE_CMD.ENGINE_TORQUE_CMD",
            "drive_torque_cmd_nm": "LAPKIT_TORQUE_CMD.DRIVE_TORQUE_CMD",
            **{f"brake_torque_{w}_nm": f"LAPKIT_BRAKE_FB.BRAKE_TORQUE_{w.upper()}"
               for w in WHEELS},
            **{f"brake_torque_{w}_cmd_nm": f"LAPKIT_BRAKE_CMD.BRAKE_TORQUE_{w.upper()}_CMD"
               for w in WHEELS},
            **{f"wheel_speed_{w}_radps": f"LAPKIT_WHEEL_SPEEDS.WHEEL_SPEED_{w.upper()}"
               for w in WHEELS},
        },
        "scale": {},
        "offset": {},
        "discrete": ["gear"],
    },
    "json_topics": ["/lapkit/controller", "/lapkit/truth"],
    "session": {
        "required": [
            "lat_rad", "lon_rad", "speed_mps", "yaw_rate_radps", "ax_mps2", "ay_mps2",
            "heading_rad", "roadwheel_angle_rad", "engine_torque_nm", "gear",
            *[f"brake_torque_{w}_nm" for w in WHEELS],
            *[f"wheel_speed_{w}_radps" for w in WHEELS],
        ],
        # a nav sample gap longer than this is a dropout: flagged and not interpolated over
        "max_gap_s": 0.1,
        # CAN channels older than this many seconds are NaN (not held forever)
        "max_hold_s": 0.5,
        # share of the distance driven more than 5 m outside the track's edges above which
        # ingest warns, and share within them below which it fails (a log of another track;
        # 0 accepts anything that comes near the track once, e.g. a skid-pad session)
        "max_off_track_fraction": 0.1,
        "min_on_track_fraction": 0.5,
    },
}


def _merge(base: dict[str, Any], over: dict[str, Any], where: str, source: str) -> None:
    for key, value in over.items():
        if key not in base and where in ("", "nav", "session", "can"):
            raise ParameterError(f"unknown mapping key {where + '.' if where else ''}{key}",
                                 source=source)
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _merge(base[key], value, f"{where}.{key}" if where else key, source)
        else:
            base[key] = value


def load_mapping(path: str | Path | None = None) -> dict[str, Any]:
    """The default mapping, overridden by the TOML file at ``path`` if given."""
    mapping = copy.deepcopy(DEFAULT_MAPPING)
    if path is None:
        return mapping
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ParameterError("mapping file not found", source=p) from None
    except tomllib.TOMLDecodeError as err:
        raise ParameterError(f"invalid TOML: {err}", source=p) from err
    _merge(mapping, data, "", str(p))
    return mapping
