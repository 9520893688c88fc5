"""From session columns to what the estimator and the controller take (one adapter).

A session table (``lapkit ingest``) is in the car's terms: OxTS navigation, per-wheel CAN
feedback and commands. The UKF (paper IV) wants ``(r, V, β)`` measurements and the inputs of
:data:`lapkit.ukf.settings.UKF_INPUT_NAMES`; the NMPC (paper III-B-1) wants the measured
``r, V, β, e, Δφ`` at an arc length. :class:`LoggedSignals` holds those columns, validated,
and says for every row whether (and why not) a solve can start from it.

Conventions: ``V`` is the planar speed ``hypot(v_x, v_y)`` (the model's; the table's
``speed_mps`` includes the vertical velocity), axle torques are the sums of the two wheels,
``s`` is the unwrapped arc length (continuous across laps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lapkit.errors import InputError
from lapkit.model import IX, NX
from lapkit.model.wheel_speed import rear_wheel_speed
from lapkit.ukf.settings import NW, UKF_INPUT_NAMES

#: Why a row cannot start a solve, by priority (the first that applies is recorded);
#: ``no_track``: a session on a flat plane (``lapkit ingest --track flat``) has no s.
INVALID_REASONS = ("no_track", "non_finite", "gnss_gap", "nav_invalid", "off_track",
                   "too_slow")
#: Below this speed the model's β and slip ratios are not meaningful, m/s.
MIN_SPEED_MPS = 5.0
#: A state further than this beyond the track edge is off the track, m.
OFF_TRACK_MARGIN_M = 2.0

FEEDBACK = {"steer_rad": "roadwheel_angle_rad", "drive_torque_nm": "drive_torque_nm"}
COMMANDS = {"steer_cmd_rad": "roadwheel_angle_cmd_rad",
            "drive_torque_cmd_nm": "drive_torque_cmd_nm"}


@dataclass
class LoggedSignals:
    """One session's columns in the model's terms (arrays over the session's rows)."""

    t_s: np.ndarray
    s_m: np.ndarray  #: unwrapped arc length
    lap: np.ndarray
    yaw_rate_radps: np.ndarray
    speed_mps: np.ndarray
    sideslip_rad: np.ndarray
    e_m: np.ndarray
    dphi_rad: np.ndarray
    omega_rl_radps: np.ndarray
    omega_rr_radps: np.ndarray
    gear: np.ndarray
    #: logged actuator feedback (axle sums for the brakes): steer_rad, drive_torque_nm,
    #: brake_torque_front_nm, brake_torque_rear_nm and the four wheels' brake_torque_*_nm
    feedback: dict[str, np.ndarray]
    #: logged commands (NaN where the log has none): steer_cmd_rad, drive_torque_cmd_nm,
    #: brake_torque_front_cmd_nm, brake_torque_rear_cmd_nm
    commands: dict[str, np.ndarray]
    has_can: bool
    reason: np.ndarray  #: "" where a solve may start, else one of INVALID_REASONS

    def __post_init__(self) -> None:
        self.valid = self.reason == ""  #: rows from which a solve may start

    def __len__(self) -> int:
        return self.t_s.size

    def rows_at(self, t_s) -> np.ndarray:
        """The last row at or before each ``t_s``."""
        return np.clip(np.searchsorted(self.t_s, np.asarray(t_s) + 1e-9, side="right") - 1, 0,
                       len(self) - 1)

    def row_at(self, t_s: float) -> int:
        """The last row at or before ``t_s``."""
        return int(self.rows_at(t_s))

    def measured_state(self, i: int) -> np.ndarray:
        """The model state with the measured ``r, V, β, e, Δφ`` of row ``i`` (the rest 0: the
        NMPC's lookahead takes them from its plan)."""
        x = np.zeros(NX)
        for name in ("yaw_rate_radps", "speed_mps", "sideslip_rad", "e_m", "dphi_rad"):
            x[IX[name]] = getattr(self, name)[i]
        return x

    def ukf_feed(self, times_s: np.ndarray, road) -> UkfFeed:
        """The UKF's signals at ``times_s`` (its instants), interpolated between the rows,
        with the road (a :class:`lapkit.road.RoadSampler`) at the car's ``s`` then: all but
        the load-weighted rear wheel speed, which needs the UKF's ``dF_z`` of the moment."""
        t = np.asarray(times_s, dtype=float)

        def at(values):
            return np.interp(t, self.t_s, values)

        rows = self.rows_at(t)
        valid = self.valid
        ok = valid[rows] & valid[np.minimum(rows + 1, len(self) - 1)]
        s = at(np.where(np.isfinite(self.s_m), self.s_m, 0.0))
        columns = {"yaw_rate_radps": at(self.yaw_rate_radps), "speed_mps": at(self.speed_mps),
                   "sideslip_rad": at(self.sideslip_rad), "e_m": at(self.e_m),
                   "dphi_rad": at(self.dphi_rad), "omega_rl_radps": at(self.omega_rl_radps),
                   "omega_rr_radps": at(self.omega_rr_radps),
                   **{k: at(self.feedback[k]) for k in ("steer_rad", "drive_torque_nm",
                                                        "brake_torque_front_nm",
                                                        "brake_torque_rear_nm")},
                   **road.road(s)}
        return UkfFeed(t, ok, columns)


@dataclass
class UkfFeed:
    """The UKF's signals at its instants (:meth:`LoggedSignals.ukf_feed`)."""

    t_s: np.ndarray
    valid: np.ndarray  #: both rows around the instant are valid
    columns: dict[str, np.ndarray]

    def measurement(self, k: int) -> np.ndarray:
        """``(r, V, β)`` at instant ``k``."""
        c = self.columns
        return np.array([c["yaw_rate_radps"][k], c["speed_mps"][k], c["sideslip_rad"][k]])

    def inputs(self, k: int, vehicle, *, dfz_n: float,
               roll_front_share: float | None = None) -> np.ndarray:
        """The UKF's inputs (:data:`UKF_INPUT_NAMES`) at instant ``k``: the logged feedback,
        the road at the car's ``s`` and the rear wheel speed load-weighted with ``dfz_n``."""
        c = self.columns
        values = {name: float(c[name][k]) for name in UKF_INPUT_NAMES
                  if name != "rear_wheel_speed_radps"}
        values["rear_wheel_speed_radps"] = rear_wheel_speed(
            float(c["omega_rl_radps"][k]), float(c["omega_rr_radps"][k]), vehicle,
            yaw_rate_radps=float(c["yaw_rate_radps"][k]), speed_mps=float(c["speed_mps"][k]),
            dfz_n=dfz_n, curvature_1pm=values["curvature_1pm"], grade_rad=values["grade_rad"],
            bank_rad=values["bank_rad"], dgrade_1pm=values["dgrade_1pm"],
            roll_front_share=roll_front_share)
        w = np.array([values[name] for name in UKF_INPUT_NAMES])
        assert w.size == NW
        return w


def _column(table, name: str, source: str, *, required: bool) -> np.ndarray:
    if name in table:
        return table[name].to_numpy(dtype=float, na_value=np.nan)
    if required:
        raise InputError(f"the session has no column {name!r}", source=source)
    return np.full(len(table), np.nan)


def signals_from_session(session, *, source: str = "session") -> LoggedSignals:
    """The :class:`LoggedSignals` of a :class:`lapkit.ingest.Session` (``source`` names it
    in errors).

    A session on a flat plane (no centreline) keeps ``s`` NaN and has ``e`` = ``Δφ`` = 0: the
    car on its own straight line; with the plane's zero curvature, grade and bank nothing in
    the model's outputs depends on them. Every row is then invalid for a solve
    (``no_track``): the NMPC needs a track to drive.
    """
    tab = session.table
    flat = bool(getattr(session.track, "flat", False))
    col = {name: _column(tab, name, source, required=True) for name in (
        "t_s", "s_unwrapped_m", "yaw_rate_radps", "vx_mps", "vy_mps", "sideslip_rad", "e_m",
        "dphi_rad")}
    if flat:
        col["e_m"] = np.zeros(len(tab))
        col["dphi_rad"] = np.zeros(len(tab))
    can_cols = ("roadwheel_angle_rad", "drive_torque_nm", "wheel_speed_rl_radps",
                "wheel_speed_rr_radps", *(f"brake_torque_{w}_nm" for w in ("fl", "fr", "rl",
                                                                           "rr")))
    can = {name: _column(tab, name, source, required=False) for name in can_cols}
    has_can = all(np.any(np.isfinite(v)) for v in can.values())
    feedback = {"steer_rad": can["roadwheel_angle_rad"],
                "drive_torque_nm": can["drive_torque_nm"],
                "brake_torque_front_nm": can["brake_torque_fl_nm"] + can["brake_torque_fr_nm"],
                "brake_torque_rear_nm": can["brake_torque_rl_nm"] + can["brake_torque_rr_nm"],
                **{f"brake_torque_{w}_nm": can[f"brake_torque_{w}_nm"]
                   for w in ("fl", "fr", "rl", "rr")}}
    cmd = {name: _column(tab, name, source, required=False) for name in (
        "roadwheel_angle_cmd_rad", "drive_torque_cmd_nm",
        *(f"brake_torque_{w}_cmd_nm" for w in ("fl", "fr", "rl", "rr")))}
    commands = {"steer_cmd_rad": cmd["roadwheel_angle_cmd_rad"],
                "drive_torque_cmd_nm": cmd["drive_torque_cmd_nm"],
                "brake_torque_front_cmd_nm": cmd["brake_torque_fl_cmd_nm"]
                + cmd["brake_torque_fr_cmd_nm"],
                "brake_torque_rear_cmd_nm": cmd["brake_torque_rl_cmd_nm"]
                + cmd["brake_torque_rr_cmd_nm"]}
    speed = np.hypot(col["vx_mps"], col["vy_mps"])
    n = len(tab)
    reason = np.full(n, "", dtype=object)
    trk = session.track
    s_wrapped = np.mod(col["s_unwrapped_m"], trk.length_m)
    ok_s = np.isfinite(s_wrapped)
    wl = np.full(n, np.inf)
    wr = np.full(n, np.inf)
    if ok_s.any():
        wl[ok_s] = trk.interp("width_left_m", s_wrapped[ok_s])
        wr[ok_s] = trk.interp("width_right_m", s_wrapped[ok_s])
    e = col["e_m"]
    checks = {
        "non_finite": ~np.all(np.isfinite(np.column_stack(
            [col["s_unwrapped_m"], col["yaw_rate_radps"], speed, col["sideslip_rad"], e,
             col["dphi_rad"]])), axis=1),
        "gnss_gap": tab["gnss_gap"].to_numpy(dtype=bool) if "gnss_gap" in tab
        else np.zeros(n, bool),
        "nav_invalid": ~tab["nav_valid"].to_numpy(dtype=bool) if "nav_valid" in tab
        else np.zeros(n, bool),
        "off_track": (e > wl + OFF_TRACK_MARGIN_M) | (e < -(wr + OFF_TRACK_MARGIN_M)),
        "too_slow": speed < MIN_SPEED_MPS,
        "no_track": np.full(n, flat),
    }
    for name in reversed(INVALID_REASONS):  # the first reason in the list wins
        reason[checks[name]] = name
    gear = tab["gear"].to_numpy(dtype=float, na_value=np.nan) if "gear" in tab \
        else np.full(n, np.nan)
    lap = tab["lap"].to_numpy(dtype=float, na_value=np.nan) if "lap" in tab \
        else np.zeros(n)
    return LoggedSignals(
        t_s=col["t_s"], s_m=col["s_unwrapped_m"], lap=lap,
        yaw_rate_radps=col["yaw_rate_radps"], speed_mps=speed,
        sideslip_rad=col["sideslip_rad"], e_m=e, dphi_rad=col["dphi_rad"],
        omega_rl_radps=can["wheel_speed_rl_radps"], omega_rr_radps=can["wheel_speed_rr_radps"],
        gear=gear, feedback=feedback, commands=commands, has_can=has_can,
        reason=reason.astype(str))
