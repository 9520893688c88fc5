"""From raw topics to time series in lapkit conventions, and resampling onto one time base.

Navigation comes from NCOM packets (preferred; GPS time) or from the OxTS driver topics
(header stamps). NCOM frames are converted: velocity NED -> ENU, body FRD -> FLU
(``y``, ``z`` negated), heading from north clockwise -> yaw from east counter-clockwise
(``ψ = π/2 − heading``), pitch nose-up -> right-handed about the left axis (negated).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lapkit.logs import ncom
from lapkit.logs.readers import RawLog

FloatArray = NDArray[np.float64]


@dataclass
class Series:
    """One channel's samples: UNIX seconds and values; ``kind`` continuous/discrete/angle."""

    t: FloatArray
    v: FloatArray
    kind: str = "continuous"


@dataclass
class TimeReport:
    """What cleaning a stream's timestamps found."""

    backwards: int = 0
    duplicates: int = 0
    gaps: list[tuple[float, float]] = field(default_factory=list)


def clean_times(t: FloatArray, max_gap_s: float) -> tuple[NDArray[np.intp], TimeReport]:
    """Order samples by time (stable), drop repeated stamps; count steps back and gaps."""
    rep = TimeReport(backwards=int(np.count_nonzero(np.diff(t) < 0)))
    order = np.argsort(t, kind="stable")
    ts = t[order]
    keep = np.concatenate([[True], np.diff(ts) > 0])
    rep.duplicates = int(np.count_nonzero(~keep))
    order = order[keep]
    ts = t[order]
    d = np.diff(ts)
    for i in np.nonzero(d > max_gap_s)[0].tolist():
        rep.gaps.append((float(ts[i]), float(ts[i + 1])))
    return order, rep


def gap_limit(t: FloatArray, max_gap_s: float) -> float:
    """The longest interval of a stream that is not a dropout: ``max_gap_s``, or 1.5 times
    the stream's median sample interval when it is published more slowly than that."""
    d = np.diff(t[np.isfinite(t)])
    d = d[d > 0]
    return float(max(max_gap_s, 1.5 * np.median(d))) if d.size else float(max_gap_s)


def resample(s: Series, grid: FloatArray, max_gap_s: float) -> FloatArray:
    """Continuous: linear interpolation, NaN across gaps longer than ``max_gap_s`` and outside
    the data; angles unwrapped first and wrapped to (−π, π] after. Discrete: the previous
    value, NaN when older than ``max_gap_s``."""
    ok = np.isfinite(s.v) & np.isfinite(s.t)
    t, v = s.t[ok], s.v[ok]
    out = np.full(grid.shape, np.nan)
    if t.size == 0:
        return out
    if s.kind == "discrete":
        j = np.searchsorted(t, grid, side="right") - 1
        jc = np.clip(j, 0, t.size - 1)
        good = (j >= 0) & (grid - t[jc] <= max_gap_s)
        out[good] = v[jc[good]]
        return out
    if s.kind == "angle":
        v = np.unwrap(v)
    if t.size == 1:
        out[np.abs(grid - t[0]) < 1e-9] = v[0]
        return out
    out = np.interp(grid, t, v, left=np.nan, right=np.nan)
    j = np.clip(np.searchsorted(t, grid, side="left"), 1, t.size - 1)
    gap = (t[j] - t[j - 1]) > max_gap_s
    exact = (t[j] == grid) | (t[j - 1] == grid)
    out[gap & ~exact] = np.nan
    if s.kind == "angle":
        out = np.mod(out + np.pi, 2 * np.pi) - np.pi
    return out


def euler_from_quaternion(x, y, z, w) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Quaternion (x, y, z, w) -> ZYX Euler (roll, pitch, yaw)."""
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def body_to_enu(roll, pitch, yaw, vx, vy, vz) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rotate a body (x fwd, y left, z up) vector to ENU with R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    e = cy * cp * vx + (cy * sp * sr - sy * cr) * vy + (cy * sp * cr + sy * sr) * vz
    n = sy * cp * vx + (sy * sp * sr + cy * cr) * vy + (sy * sp * cr - cy * sr) * vz
    u = -sp * vx + cp * sr * vy + cp * cr * vz
    return e, n, u


def enu_to_body(roll, pitch, yaw, ve, vn, vu) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Inverse of :func:`body_to_enu` (R transposed)."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    x = cy * cp * ve + sy * cp * vn - sp * vu
    y = (cy * sp * sr - sy * cr) * ve + (sy * sp * sr + cy * cr) * vn + cp * sr * vu
    z = (cy * sp * cr + sy * sr) * ve + (sy * sp * cr - cy * sr) * vn + cp * cr * vu
    return x, y, z


def _stamp_s(cols: dict[str, NDArray], fallback_ns: NDArray[np.int64]) -> FloatArray:
    if "header.stamp.sec" in cols:
        t = cols["header.stamp.sec"].astype(float) + cols["header.stamp.nanosec"] * 1e-9
        if np.all(t > 0):
            return t
    return fallback_ns.astype(float) * 1e-9


def nav_from_ncom(logs: list[RawLog], topics: list[str]
                  ) -> tuple[dict[str, Series], dict[str, object]] | None:
    """NCOM packets from every log (raw files and ``Ncom`` topics), or ``None`` if there are
    none. Packets are revalidated (checksums) and decoded; time = GPS time -> UNIX."""
    blobs, fallback = [], []
    for log in logs:
        for name in topics:
            td = log.topics.get(name)
            if td is not None and "raw_packet" in td.columns:
                blobs.append(np.ascontiguousarray(td.columns["raw_packet"], np.uint8))
                fallback.append(_stamp_s(td.columns, td.log_time_ns))
    if not blobs:
        return None
    packets, stats = ncom.find_packets(np.concatenate([b.ravel() for b in blobs]))
    c = ncom.decode_packets(packets, stats)
    t = ncom.gps_to_unix_s(c["gps_time_s"])
    if not np.all(np.isfinite(t)):  # no status channel 0: fall back to receive stamps
        fb = np.concatenate(fallback)
        t = fb[: t.size] if fb.size == t.size else np.where(np.isfinite(t), t, np.nan)
    out = {
        "lat_rad": Series(t, c["lat_rad"]), "lon_rad": Series(t, c["lon_rad"]),
        "alt_m": Series(t, c["alt_m"]),
        "ve_mps": Series(t, c["vel_e"]), "vn_mps": Series(t, c["vel_n"]),
        "vu_mps": Series(t, -c["vel_d"]),
        "heading_rad": Series(t, np.pi / 2 - c["heading"], "angle"),
        "pitch_rad": Series(t, -c["pitch"], "angle"), "roll_rad": Series(t, c["roll"], "angle"),
        "ax_mps2": Series(t, c["acc_x"]), "ay_mps2": Series(t, -c["acc_y"]),
        "az_mps2": Series(t, -c["acc_z"]),
        "roll_rate_radps": Series(t, c["rate_x"]), "pitch_rate_radps": Series(t, -c["rate_y"]),
        "yaw_rate_radps": Series(t, -c["rate_z"]),
        "nav_status": Series(t, c["nav_status"], "discrete"),
        "num_sats": Series(t, c["num_sats"], "discrete"),
        "pos_acc_m": Series(t, np.hypot(c["pos_acc_n"], c["pos_acc_e"]), "discrete"),
        "vel_acc_mps": Series(t, np.hypot(c["vel_acc_n"], c["vel_acc_e"]), "discrete"),
        "heading_acc_rad": Series(t, c["heading_acc"], "discrete"),
    }
    return out, {"source": "ncom", **stats.as_dict()}


def nav_from_driver(logs: list[RawLog], nav: dict[str, object]
                    ) -> tuple[dict[str, Series], dict[str, object]] | None:
    """The OxTS driver topics (Imu, NavSatFix, TwistStamped or Odometry).

    Positions come from NavSatFix, else from the Odometry pose, read as ENU metres in the
    track's local frame (``x_m, y_m, z_m``; the OxTS driver's ``map`` frame); attitude from
    the Imu, else from the Odometry orientation; ENU velocity = the body twist (TwistStamped,
    else Odometry) rotated by that attitude."""

    def find(key: str):
        name = str(nav.get(key, ""))
        for log in logs:
            for cand in (name, name.lstrip("/"), "/" + name.lstrip("/")):
                td = log.topics.get(cand)
                if td is not None and td.columns:
                    return td
        return None

    imu, fix, vel, odom = find("imu"), find("nav_sat_fix"), find("velocity"), find("odometry")
    if fix is None and odom is None:
        return None
    out: dict[str, Series] = {}
    used = []
    if fix is not None:
        c = fix.columns
        t = _stamp_s(c, fix.log_time_ns)
        bad = c["status.status"] < 0
        lat = np.where(bad, np.nan, np.radians(c["latitude"]))
        lon = np.where(bad, np.nan, np.radians(c["longitude"]))
        out.update(lat_rad=Series(t, lat), lon_rad=Series(t, lon),
                   alt_m=Series(t, np.where(bad, np.nan, c["altitude"])),
                   nav_status=Series(t, np.where(bad, 0.0, float(ncom.NAV_LOCKED)), "discrete"),
                   pos_acc_m=Series(t, np.sqrt(c["position_covariance"][:, 0]
                                               + c["position_covariance"][:, 4]), "discrete"))
        used.append(fix.name)
    elif odom is not None:  # no fix: positions from the odometry pose (the track's ENU frame)
        c = odom.columns
        t = _stamp_s(c, odom.log_time_ns)
        out.update(x_m=Series(t, c["pose.pose.position.x"]),
                   y_m=Series(t, c["pose.pose.position.y"]),
                   z_m=Series(t, c["pose.pose.position.z"]))
        used.append(odom.name)
    att = imu if imu is not None else (odom if fix is None else None)
    if att is not None:
        c = att.columns
        t = _stamp_s(c, att.log_time_ns)
        q = "orientation." if att is imu else "pose.pose.orientation."
        roll, pitch, yaw = euler_from_quaternion(c[q + "x"], c[q + "y"], c[q + "z"], c[q + "w"])
        out.update(roll_rad=Series(t, roll, "angle"), pitch_rad=Series(t, pitch, "angle"),
                   heading_rad=Series(t, yaw, "angle"))
        if att is imu:
            out.update(roll_rate_radps=Series(t, c["angular_velocity.x"]),
                       pitch_rate_radps=Series(t, c["angular_velocity.y"]),
                       yaw_rate_radps=Series(t, c["angular_velocity.z"]),
                       ax_mps2=Series(t, c["linear_acceleration.x"]),
                       ay_mps2=Series(t, c["linear_acceleration.y"]),
                       az_mps2=Series(t, c["linear_acceleration.z"]))
            used.append(imu.name)
        else:  # body rates from the odometry twist
            out.update(roll_rate_radps=Series(t, c["twist.twist.angular.x"]),
                       pitch_rate_radps=Series(t, c["twist.twist.angular.y"]),
                       yaw_rate_radps=Series(t, c["twist.twist.angular.z"]))
        src = vel if vel is not None else odom
        if src is not None:
            c2 = src.columns
            pre = "twist." if src is vel else "twist.twist."
            t2 = _stamp_s(c2, src.log_time_ns)
            r_ = np.interp(t2, t, np.unwrap(roll))
            p_ = np.interp(t2, t, np.unwrap(pitch))
            y_ = np.interp(t2, t, np.unwrap(yaw))
            e, n, u = body_to_enu(r_, p_, y_, c2[pre + "linear.x"], c2[pre + "linear.y"],
                                  c2[pre + "linear.z"])
            out.update(ve_mps=Series(t2, e), vn_mps=Series(t2, n), vu_mps=Series(t2, u))
            used.append(src.name)
    positions = ("NavSatFix" if fix is not None else
                 f"odometry pose ({odom.name}, taken as the track's local ENU frame)")
    return out, {"source": "driver", "topics": list(dict.fromkeys(used)),
                 "positions": positions}
