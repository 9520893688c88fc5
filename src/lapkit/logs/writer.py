"""Write a run the way the test car records it: MCAP (ROS 2 CDR), ROS 1 bag, ROS 2 bag folder
(sqlite3 or mcap storage), raw ``.ncom``, and CAN log files (candump ``.log``, ``.asc``, ``.blf``).

The simulator fills a :class:`RunData` (lapkit conventions: ENU, body x forward / y left /
z up, brake torques <= 0) and calls :func:`write_log` (one file, format by suffix) or
:func:`write_all`. Topics follow the OxTS ROS 2 driver (see :data:`TOPICS`); CAN frames are
encoded with cantools from ``lapkit_lc500.dbc``; NCOM packets by :mod:`lapkit.logs.ncom`.

Message bytes: each ROS message layout is serialized by :func:`lapkit.logs.cdr.encode_columns`
(one prototype, N copies filled by numpy); the controller internals and the simulation truth
are ``std_msgs/msg/String`` messages, each carrying one JSON row (serialized by rosbags). The
MCAP container is written by ``mcap``'s writer with the ``ros2msg`` schemas rosbags generates
(every channel CDR, so the file opens in rosbags, ``ros2 bag`` and Foxglove), the bags by
rosbags' writers. Tests decode every format with ``mcap_ros2``, rosbags and python-can,
independently of this module.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lapkit.errors import OutputExistsError
from lapkit.fileio import atomic_path
from lapkit.logs import cdr, ncom
from lapkit.logs import msgdefs as md
from lapkit.logs.dbc import load_dbc
from lapkit.logs.errors import LogError

FloatArray = NDArray[np.float64]

#: Topic -> message type written by lapkit (the OxTS ROS 2 driver's names under ``/ins``).
TOPICS: dict[str, str] = {
    "/ins/imu": md.IMU,
    "/ins/nav_sat_fix": md.NAVSATFIX,
    "/ins/velocity": md.TWIST_STAMPED,
    "/ins/odometry": md.ODOMETRY,
    "/ins/ncom": md.NCOM,
    "/can/rx": md.CAN_FRAME,
    "/lapkit/controller": md.STRING,
    "/lapkit/truth": md.STRING,
}
#: Topics whose ``std_msgs/msg/String`` messages each carry one JSON row (older lapkit MCAP
#: files have them as JSON channels, ``message_encoding`` ``json``; the readers take both).
JSON_TOPICS = ("/lapkit/controller", "/lapkit/truth")
#: Publish rates of the OxTS ROS 2 driver's default configuration (``oxts_ins/config/
#: default.yaml``: ``ncom_rate`` 100, ``pub_nav_sat_fix_rate`` 5, ``pub_velocity_rate`` 10,
#: ``pub_odometry_rate`` 10, IMU at every NCOM packet). Topics not named here are written at
#: the run's sample rate. Pass as ``RunData.topic_rates_hz``.
OXTS_DRIVER_RATES_HZ: dict[str, float] = {"/ins/nav_sat_fix": 5.0, "/ins/velocity": 10.0,
                                          "/ins/odometry": 10.0}
#: Significant digits of the floats in the JSON topics (float32-like: 1 mm in 5 km, 0.1 µs
#: of solve time); ``t_s`` keeps full precision.
JSON_SIGNIFICANT_DIGITS = 7
INS_FRAME = "oxts_link"
ODOM_FRAME = "map"
CAN_FRAME_ID = "can0"
#: ids not in the DBC written at 1 Hz, as on a real bus (OBD request, a body-ECU frame).
FOREIGN_IDS = (0x7DF, 0x3A0)
#: (message, every n-th 100 Hz sample, time offset s) of the lapkit DBC.
CAN_SCHEDULE = (
    ("LAPKIT_STEER_CMD", 1, 0.0010),
    ("LAPKIT_TORQUE_CMD", 1, 0.0012),
    ("LAPKIT_BRAKE_CMD", 1, 0.0014),
    ("LAPKIT_STEER_FB", 1, 0.0030),
    ("LAPKIT_WHEEL_SPEEDS", 2, 0.0040),
    ("LAPKIT_POWERTRAIN_FB", 2, 0.0042),
    ("LAPKIT_BRAKE_FB", 2, 0.0044),
)


def _arr(values: ArrayLike, n: int, cols: int | None = None) -> FloatArray:
    a = np.asarray(values, dtype=float)
    shape = (n,) if cols is None else (n, cols)
    try:
        return np.broadcast_to(a, shape).astype(float)
    except ValueError:
        raise LogError(f"array of shape {a.shape} where {shape} was expected") from None


@dataclass
class RunData:
    """One run's measured signals at a common rate (100 Hz), lapkit conventions, SI units.

    ``t_s`` seconds from the run start; ``start_unix_s`` the wall-clock time of ``t_s = 0``.
    Vectors are ``(N, 3)`` (ENU or body x fwd / y left / z up), wheel quantities ``(N, 4)``
    in the order FL, FR, RL, RR. ``accel_body_mps2`` is the vehicle's acceleration without
    gravity. ``yaw_rad`` is measured from east counter-clockwise; ``roll_rad``/``pitch_rad``
    are right-handed about body x / y (pitch positive nose down). ``commands`` may hold
    ``roadwheel_angle_cmd_rad``, ``engine_torque_cmd_nm``, ``drive_torque_cmd_nm``,
    ``brake_torque_cmd_nm`` (N, 4); missing commands repeat the measured values.
    ``internals`` / ``truth``: dicts of arrays, one row per sample of their own ``t_s`` key
    (default: the run's ``t_s``), written as ``std_msgs/msg/String`` messages on
    ``/lapkit/controller`` / ``/lapkit/truth``, one JSON row per message (floats to
    :data:`JSON_SIGNIFICANT_DIGITS`). ``topic_rates_hz``: publish rate of an OxTS topic, Hz
    (every ``round(sample rate / rate)``-th sample, e.g. :data:`OXTS_DRIVER_RATES_HZ`); the
    others, and NCOM always, at the sample rate.
    """

    t_s: FloatArray
    lat_deg: FloatArray
    lon_deg: FloatArray
    alt_m: FloatArray
    vel_enu_mps: FloatArray
    vel_body_mps: FloatArray
    accel_body_mps2: FloatArray
    rate_body_radps: FloatArray
    roll_rad: FloatArray
    pitch_rad: FloatArray
    yaw_rad: FloatArray
    wheel_speed_radps: FloatArray
    roadwheel_angle_rad: FloatArray
    engine_torque_nm: FloatArray
    drive_torque_nm: FloatArray
    brake_torque_nm: FloatArray
    gear: NDArray[np.int64]
    x_m: FloatArray | None = None
    y_m: FloatArray | None = None
    z_m: FloatArray | None = None
    engine_speed_radps: FloatArray | None = None
    pos_acc_m: float = 0.02
    vel_acc_mps: float = 0.02
    ang_acc_rad: float = 0.001
    nav_status: ArrayLike = ncom.NAV_LOCKED
    start_unix_s: float = 1_700_000_000.0
    commands: Mapping[str, ArrayLike] = field(default_factory=dict)
    internals: Mapping[str, ArrayLike] = field(default_factory=dict)
    truth: Mapping[str, ArrayLike] = field(default_factory=dict)
    topic_rates_hz: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=float)
        n = self.t_s.size
        for name in ("lat_deg", "lon_deg", "alt_m", "roll_rad", "pitch_rad", "yaw_rad",
                     "roadwheel_angle_rad", "engine_torque_nm", "drive_torque_nm"):
            setattr(self, name, _arr(getattr(self, name), n))
        for name in ("vel_enu_mps", "vel_body_mps", "accel_body_mps2", "rate_body_radps"):
            setattr(self, name, _arr(getattr(self, name), n, 3))
        self.wheel_speed_radps = _arr(self.wheel_speed_radps, n, 4)
        self.brake_torque_nm = _arr(self.brake_torque_nm, n, 4)
        self.gear = np.broadcast_to(np.asarray(self.gear, dtype=np.int64), (n,)).copy()
        if np.any(self.brake_torque_nm > 0):
            raise LogError("brake torques must be <= 0 (lapkit convention)")
        for topic, rate in self.topic_rates_hz.items():
            if topic not in TOPICS or topic == "/ins/ncom" or not rate > 0:
                raise LogError(f"topic_rates_hz: {topic!r} at {rate!r} Hz (OxTS topics other "
                               "than /ins/ncom, rate > 0)")

    def topic_indices(self, topic: str) -> NDArray[np.int64]:
        """Sample indices at which ``topic`` is published (see ``topic_rates_hz``)."""
        rate = self.topic_rates_hz.get(topic)
        if rate is None or self.n < 2:
            return np.arange(self.n)
        sample_hz = 1.0 / float(np.median(np.diff(self.t_s)))
        return np.arange(0, self.n, max(1, round(sample_hz / rate)))

    @classmethod
    def from_enu(cls, track, x_m: ArrayLike, y_m: ArrayLike, z_m: ArrayLike, **kwargs: Any
                 ) -> RunData:
        """Positions in the track's local ENU frame -> lat/lon/alt about its origin."""
        from lapkit.track.geodesy import enu_to_geodetic

        md_ = track.metadata
        try:
            origin = (md_["origin_lat_deg"], md_["origin_lon_deg"], md_.get("origin_alt_m", 0.0))
        except KeyError:
            raise LogError("track has no geodetic origin (origin_lat_deg/origin_lon_deg)",
                           source=track.name) from None
        lat, lon, alt = enu_to_geodetic(x_m, y_m, z_m, *origin)
        return cls(lat_deg=lat, lon_deg=lon, alt_m=alt, x_m=np.asarray(x_m, float),
                   y_m=np.asarray(y_m, float), z_m=np.asarray(z_m, float), **kwargs)

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    @property
    def unix_ns(self) -> NDArray[np.int64]:
        return np.round((self.start_unix_s + self.t_s) * 1e9).astype(np.int64)


def quaternion_from_euler(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike
                          ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """ZYX (yaw, pitch, roll) Euler angles -> quaternion (x, y, z, w)."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


# ----------------------------------------------------------------------------- messages
def ncom_packets(run: RunData) -> NDArray[np.uint8]:
    """The run's NCOM packets (N, 72), NCOM frames (FRD body, NED, heading from north)."""
    a, w, v = run.accel_body_mps2, run.rate_body_radps, run.vel_enu_mps
    heading = np.mod(np.pi / 2 - run.yaw_rad + np.pi, 2 * np.pi) - np.pi
    return ncom.encode_packets(
        ncom.unix_to_gps_s(run.start_unix_s + run.t_s),
        accel_mps2=np.column_stack([a[:, 0], -a[:, 1], -a[:, 2]]),
        rate_radps=np.column_stack([w[:, 0], -w[:, 1], -w[:, 2]]),
        lat_rad=np.radians(run.lat_deg), lon_rad=np.radians(run.lon_deg), alt_m=run.alt_m,
        vel_ned_mps=np.column_stack([v[:, 1], v[:, 0], -v[:, 2]]),
        hpr_rad=np.column_stack([heading, -run.pitch_rad, run.roll_rad]),
        nav_status=run.nav_status,
        pos_acc_ned_m=np.full((run.n, 3), run.pos_acc_m),
        vel_acc_ned_mps=np.full((run.n, 3), run.vel_acc_mps),
        hpr_acc_rad=np.full((run.n, 3), run.ang_acc_rad),
    )


def _stamp(t_ns: NDArray[np.int64]) -> dict[str, NDArray[np.int64]]:
    return {"header.stamp.sec": t_ns // 1_000_000_000,
            "header.stamp.nanosec": t_ns % 1_000_000_000}


def _enu_xyz(run: RunData) -> tuple[FloatArray, FloatArray, FloatArray]:
    if run.x_m is not None and run.y_m is not None:
        z = run.z_m if run.z_m is not None else np.zeros(run.n)
        return run.x_m, run.y_m, z
    from lapkit.track.geodesy import geodetic_to_enu

    return geodetic_to_enu(run.lat_deg, run.lon_deg, run.alt_m, run.lat_deg[0], run.lon_deg[0],
                           run.alt_m[0])


def oxts_columns(run: RunData) -> dict[str, tuple[dict[str, Any], tuple[str, ...]]]:
    """Per OxTS topic: (field columns, string fields) for :func:`cdr.encode_columns`."""
    st = _stamp(run.unix_ns)
    qx, qy, qz, qw = quaternion_from_euler(run.roll_rad, run.pitch_rad, run.yaw_rad)
    w, a, vb = run.rate_body_radps, run.accel_body_mps2, run.vel_body_mps
    var = lambda s: np.tile(np.diag([s * s] * 3).ravel(), (run.n, 1))  # noqa: E731
    imu = {**st, "orientation.x": qx, "orientation.y": qy, "orientation.z": qz,
           "orientation.w": qw, "orientation_covariance": var(run.ang_acc_rad),
           "angular_velocity.x": w[:, 0], "angular_velocity.y": w[:, 1],
           "angular_velocity.z": w[:, 2], "linear_acceleration.x": a[:, 0],
           "linear_acceleration.y": a[:, 1], "linear_acceleration.z": a[:, 2]}
    locked = np.broadcast_to(np.asarray(run.nav_status), (run.n,)) == ncom.NAV_LOCKED
    fix = {**st, "status.status": np.where(locked, 0, -1), "status.service": 1,
           "latitude": run.lat_deg, "longitude": run.lon_deg, "altitude": run.alt_m,
           "position_covariance": var(run.pos_acc_m), "position_covariance_type": 2}
    vel = {**st, "twist.linear.x": vb[:, 0], "twist.linear.y": vb[:, 1],
           "twist.linear.z": vb[:, 2], "twist.angular.x": w[:, 0], "twist.angular.y": w[:, 1],
           "twist.angular.z": w[:, 2]}
    x, y, z = _enu_xyz(run)
    odom = {**st, "pose.pose.position.x": x, "pose.pose.position.y": y,
            "pose.pose.position.z": z, "pose.pose.orientation.x": qx,
            "pose.pose.orientation.y": qy, "pose.pose.orientation.z": qz,
            "pose.pose.orientation.w": qw, "twist.twist.linear.x": vb[:, 0],
            "twist.twist.linear.y": vb[:, 1], "twist.twist.linear.z": vb[:, 2],
            "twist.twist.angular.x": w[:, 0], "twist.twist.angular.y": w[:, 1],
            "twist.twist.angular.z": w[:, 2]}
    return {"/ins/imu": (imu, (INS_FRAME,)), "/ins/nav_sat_fix": (fix, (INS_FRAME,)),
            "/ins/velocity": (vel, (INS_FRAME,)),
            "/ins/odometry": (odom, (ODOM_FRAME, INS_FRAME)),
            "/ins/ncom": ({**st, "raw_packet": ncom_packets(run)}, (INS_FRAME,))}


@dataclass
class CanFrames:
    """CAN traffic: receive times (UNIX ns), ids, dlc, data (N, 8), sorted by time."""

    t_ns: NDArray[np.int64]
    frame_id: NDArray[np.int64]
    dlc: NDArray[np.int64]
    data: NDArray[np.uint8]


def _signal_values(run: RunData) -> dict[str, FloatArray]:
    cmd = run.commands
    dt = np.gradient(run.t_s) if run.n > 1 else np.ones(1)
    delta = run.roadwheel_angle_rad
    delta_cmd = _arr(cmd.get("roadwheel_angle_cmd_rad", delta), run.n)
    brake_cmd = _arr(cmd.get("brake_torque_cmd_nm", run.brake_torque_nm), run.n, 4)
    v = {
        "ROADWHEEL_ANGLE_CMD": delta_cmd, "ROADWHEEL_RATE_CMD": np.gradient(delta_cmd) / dt,
        "ENGINE_TORQUE_CMD": _arr(cmd.get("engine_torque_cmd_nm", run.engine_torque_nm), run.n),
        "DRIVE_TORQUE_CMD": _arr(cmd.get("drive_torque_cmd_nm", run.drive_torque_nm), run.n),
        "ROADWHEEL_ANGLE": delta, "ROADWHEEL_RATE": np.gradient(delta) / dt,
        "ENGINE_TORQUE": run.engine_torque_nm, "DRIVE_TORQUE": run.drive_torque_nm,
        "ENGINE_SPEED": (run.engine_speed_radps if run.engine_speed_radps is not None
                         else np.zeros(run.n)),
        "GEAR": run.gear.astype(float),
        "STEER_CMD_ENABLE": np.ones(run.n), "TORQUE_CMD_ENABLE": np.ones(run.n),
    }
    for k, wheel in enumerate(("FL", "FR", "RL", "RR")):
        v[f"WHEEL_SPEED_{wheel}"] = run.wheel_speed_radps[:, k]
        v[f"BRAKE_TORQUE_{wheel}"] = run.brake_torque_nm[:, k]
        v[f"BRAKE_TORQUE_{wheel}_CMD"] = brake_cmd[:, k]
    return v


def can_frames(run: RunData, dbc=None, *, foreign_ids: tuple[int, ...] = FOREIGN_IDS,
               seed: int = 0) -> CanFrames:
    """Encode the run's CAN traffic with cantools (values clipped to each signal's range)."""
    db = dbc if dbc is not None else load_dbc()
    values = _signal_values(run)
    t_ns = run.unix_ns
    ts, ids, dlcs, datas = [], [], [], []
    for name, every, offset_s in CAN_SCHEDULE:
        msg = db.get_message_by_name(name)
        idx = np.arange(0, run.n, every)
        cols = {}
        for sig in msg.signals:
            if sig.name.endswith("COUNTER"):
                cols[sig.name] = (np.arange(idx.size) % 16).astype(float)
                continue
            vals = values.get(sig.name, np.zeros(run.n))[idx]
            lo = sig.minimum if sig.minimum is not None else -np.inf
            hi = sig.maximum if sig.maximum is not None else np.inf
            cols[sig.name] = np.clip(np.nan_to_num(vals), lo, hi)
        names = list(cols)
        mat = np.column_stack([cols[k] for k in names])
        payload = np.zeros((idx.size, 8), dtype=np.uint8)
        for i, row in enumerate(mat.tolist()):
            b = msg.encode(dict(zip(names, row, strict=True)), scaling=True, strict=False)
            payload[i, : len(b)] = np.frombuffer(b, np.uint8)
        ts.append(t_ns[idx] + round(offset_s * 1e9))
        ids.append(np.full(idx.size, msg.frame_id))
        dlcs.append(np.full(idx.size, msg.length))
        datas.append(payload)
    rng = np.random.default_rng(seed)
    period = max(1, round(1.0 / max(np.median(np.diff(run.t_s)) if run.n > 1 else 1.0, 1e-9)))
    for k, fid in enumerate(foreign_ids):
        idx = np.arange(k * 7 % max(run.n, 1), run.n, period)
        ts.append(t_ns[idx] + 5_000_000)
        ids.append(np.full(idx.size, fid))
        dlcs.append(np.full(idx.size, 8))
        datas.append(rng.integers(0, 256, (idx.size, 8), dtype=np.uint8))
    t = np.concatenate(ts)
    order = np.argsort(t, kind="stable")
    return CanFrames(t[order], np.concatenate(ids)[order], np.concatenate(dlcs)[order],
                     np.concatenate(datas)[order])


def _significant(value: Any, digits: int) -> Any:
    """Floats (also inside lists) rounded to ``digits`` significant digits; others as given."""
    if isinstance(value, float):
        return float(f"{value:.{digits}g}") if np.isfinite(value) else value
    if isinstance(value, list):
        return [_significant(v, digits) for v in value]
    return value


def _json_rows(table: Mapping[str, ArrayLike], default_t: FloatArray, start_unix_s: float,
               digits: int = JSON_SIGNIFICANT_DIGITS) -> tuple[NDArray[np.int64], list[bytes]]:
    if not table:
        return np.zeros(0, np.int64), []
    t = np.asarray(table.get("t_s", default_t), dtype=float)
    cols = {k: np.asarray(v) for k, v in table.items() if k != "t_s"}
    rows = []
    for i in range(t.size):
        row: dict[str, Any] = {"t_s": float(t[i])}
        for k, v in cols.items():
            x = v[i]
            row[k] = _significant(x.tolist() if isinstance(x, np.ndarray) else x.item(),
                                  digits)
        rows.append(json.dumps(row, separators=(",", ":")).encode())
    return np.round((start_unix_s + t) * 1e9).astype(np.int64), rows


@dataclass
class _Stream:
    topic: str
    msgtype: str
    t_ns: NDArray[np.int64]
    raws: list[bytes]


def _streams(run: RunData, *, ros1: bool, dbc=None) -> list[_Stream]:
    out = []
    for topic, (cols, strings) in oxts_columns(run).items():
        idx = run.topic_indices(topic)
        if idx.size != run.n:  # published at a lower rate: every k-th sample
            cols = {k: (v[idx] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == run.n
                        else v) for k, v in cols.items()}
        raws = cdr.encode_columns(TOPICS[topic], idx.size, cols, strings=strings, ros1=ros1)
        out.append(_Stream(topic, TOPICS[topic], run.unix_ns[idx], raws))
    can = can_frames(run, dbc)
    cols = {**_stamp(can.t_ns), "id": can.frame_id, "dlc": can.dlc, "data": can.data}
    out.append(_Stream("/can/rx", md.CAN_FRAME, can.t_ns,
                       cdr.encode_columns(md.CAN_FRAME, can.t_ns.size, cols,
                                          strings=(CAN_FRAME_ID,), ros1=ros1)))
    for topic, table in zip(JSON_TOPICS, (run.internals, run.truth), strict=True):
        t_ns, rows = _json_rows(table, run.t_s, run.start_unix_s)
        if rows:
            out.append(_Stream(topic, md.STRING, t_ns, string_msgs(rows, ros1=ros1)))
    return out


def _merged(streams: list[_Stream]) -> tuple[NDArray[np.int64], NDArray[np.int64],
                                              NDArray[np.int64]]:
    t = np.concatenate([s.t_ns for s in streams])
    which = np.concatenate([np.full(s.t_ns.size, k) for k, s in enumerate(streams)])
    index = np.concatenate([np.arange(s.t_ns.size) for s in streams])
    order = np.argsort(t, kind="stable")
    return t[order], which[order], index[order]


# ----------------------------------------------------------------------------- containers
def write_mcap(path: str | Path, run: RunData, *, force: bool = False, dbc=None,
               chunk_size: int = 1 << 20, compression: str = "zstd") -> Path:
    """MCAP, ROS 2 profile: a CDR channel with a ``ros2msg`` schema per topic (the controller
    internals and the simulation truth as ``std_msgs/msg/String`` carrying JSON rows); one
    schema per message type."""
    from mcap.writer import CompressionType, Writer

    streams = _streams(run, ros1=False, dbc=dbc)
    target = Path(path)
    with atomic_path(target, force=force) as tmp, open(tmp, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType[compression.upper()])
        w.start(profile="ros2", library="lapkit")
        channels = []
        schema_ids: dict[str, int] = {}
        for s in streams:
            if s.msgtype not in schema_ids:
                schema_ids[s.msgtype] = w.register_schema(
                    name=s.msgtype, encoding="ros2msg", data=md.msgdef_ros2(s.msgtype).encode())
            channels.append(w.register_channel(s.topic, "cdr", schema_ids[s.msgtype]))
        t, which, index = _merged(streams)
        for tn, k, i in zip(t.tolist(), which.tolist(), index.tolist(), strict=True):
            w.add_message(channels[k], log_time=tn, data=streams[k].raws[i], publish_time=tn)
        w.finish()
    return target


def string_msgs(rows: list[bytes], *, ros1: bool = False) -> list[bytes]:
    """Text rows (UTF-8 bytes) -> serialized ``std_msgs/msg/String`` messages (CDR, or ROS 1)."""
    ts = md.typestore_ros1() if ros1 else md.typestore_ros2()
    cls = ts.types[md.STRING]
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    return [bytes(ser(cls(data=r.decode()), md.STRING)) for r in rows]


def write_rosbag1(path: str | Path, run: RunData, *, force: bool = False, dbc=None) -> Path:
    """ROS 1 ``.bag`` (rosbags writer); the JSON-row topics as ``std_msgs/String``."""
    from rosbags.rosbag1 import Writer

    streams = _streams(run, ros1=True, dbc=dbc)
    ts = md.typestore_ros1()
    target = Path(path)
    with atomic_path(target, force=force) as tmp:
        tmp.unlink()
        with Writer(tmp) as w:
            _write_bag_messages(w, streams, ts)
    return target


def _write_bag_messages(writer, streams, typestore) -> None:
    """Add a connection per stream and write all messages in time order through a rosbags
    ROS 1 or ROS 2 writer."""
    conns = [writer.add_connection(s.topic, s.msgtype, typestore=typestore) for s in streams]
    t, which, index = _merged(streams)
    for tn, k, i in zip(t.tolist(), which.tolist(), index.tolist(), strict=True):
        writer.write(conns[k], tn, streams[k].raws[i])


def _rename_bag_files(folder: Path, name: str) -> None:
    """rosbags names the storage file after the (temporary) folder: give it the final name
    and point ``metadata.yaml`` at it."""
    meta = folder / "metadata.yaml"
    text = meta.read_text(encoding="utf-8")
    for child in folder.iterdir():
        if child.name.startswith(folder.name):
            new = name + child.name[len(folder.name):]
            child.rename(folder / new)
            text = text.replace(child.name, new)
    meta.write_text(text, encoding="utf-8")


def write_rosbag2(path: str | Path, run: RunData, *, storage: str = "sqlite3",
                  force: bool = False, dbc=None) -> Path:
    """ROS 2 bag folder (rosbags writer, bag version 9) with ``sqlite3`` or ``mcap`` storage."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}.get(storage)
    if plugin is None:
        raise LogError(f"unknown ROS 2 bag storage {storage!r} (sqlite3 or mcap)")
    streams = _streams(run, ros1=False, dbc=dbc)
    ts = md.typestore_ros2()
    target = Path(path)
    if target.exists() and not force:
        raise OutputExistsError(f"{target}: exists; pass --force to overwrite")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    tmp.rmdir()
    try:
        with Writer(tmp, version=9, storage_plugin=plugin) as w:
            _write_bag_messages(w, streams, ts)
        _rename_bag_files(tmp, target.name)
        if target.exists():
            shutil.rmtree(target) if target.is_dir() else target.unlink()
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return target


def write_ncom(path: str | Path, run: RunData, *, force: bool = False) -> Path:
    """Raw NCOM byte stream (72-byte packets back to back, as OxTS ``.ncom`` files)."""
    target = Path(path)
    with atomic_path(target, force=force) as tmp:
        tmp.write_bytes(ncom_packets(run).tobytes())
    return target


def write_can_log(path: str | Path, run: RunData, *, force: bool = False, dbc=None,
                  channel: str = CAN_FRAME_ID) -> Path:
    """CAN log via python-can's writer for the suffix: candump ``.log``, ``.asc``, ``.blf``."""
    import can

    target = Path(path)
    suffix = target.suffix.lower()
    writers = {".log": can.CanutilsLogWriter, ".asc": can.ASCWriter, ".blf": can.BLFWriter}
    if suffix not in writers:
        raise LogError(f"unknown CAN log suffix {suffix!r} (.log, .asc, .blf)", source=target)
    frames = can_frames(run, dbc)
    with atomic_path(target, force=force) as tmp:
        tmp_s = tmp.with_suffix(suffix) if tmp.suffix.lower() != suffix else tmp
        kwargs = {"channel": channel} if suffix == ".log" else {}
        writer = writers[suffix](str(tmp_s), **kwargs)
        try:
            for tn, fid, dlc, data in zip(frames.t_ns.tolist(), frames.frame_id.tolist(),
                                          frames.dlc.tolist(), frames.data, strict=True):
                writer.on_message_received(can.Message(
                    timestamp=tn * 1e-9, arbitration_id=fid, is_extended_id=fid > 0x7FF,
                    dlc=dlc, data=bytes(data[:dlc]), channel=channel))
        finally:
            writer.stop()
        if suffix == ".asc":
            _pad_asc_milliseconds(tmp_s)
        if tmp_s != tmp:
            os.replace(tmp_s, tmp)
    return target


def _pad_asc_milliseconds(path: Path) -> None:
    """python-can's ASCWriter writes the header times' milliseconds unpadded (1 ms as ``.1``),
    which its reader (and CANoe) take as 100 ms: every frame of a run starting 1–99 ms past a
    second would be read back shifted. Pad them to three digits."""
    import re

    text = path.read_text()
    fixed = re.sub(r"^((?:date|Begin Triggerblock) .*?\d\d:\d\d:\d\d)\.(\d{1,2})(?=\D)",
                   lambda m: f"{m[1]}.{int(m[2]):03d}", text, count=2, flags=re.MULTILINE)
    if fixed != text:
        path.write_text(fixed)


def write_log(path: str | Path, run: RunData, *, force: bool = False, **kwargs: Any) -> Path:
    """Write ``run`` in the format its path names: ``.mcap``, ``.bag``, ``.ncom``,
    ``.log``/``.asc``/``.blf``, or a folder name ending ``_ros2`` (sqlite3) / ``_ros2mcap``."""
    p = Path(path)
    s = p.suffix.lower()
    if s == ".mcap":
        return write_mcap(p, run, force=force, **kwargs)
    if s == ".bag":
        return write_rosbag1(p, run, force=force, **kwargs)
    if s == ".ncom":
        return write_ncom(p, run, force=force)
    if s in (".log", ".asc", ".blf"):
        return write_can_log(p, run, force=force, **kwargs)
    if p.name.endswith("_ros2mcap"):
        return write_rosbag2(p, run, storage="mcap", force=force, **kwargs)
    if p.name.endswith("_ros2") or s == "":
        return write_rosbag2(p, run, storage="sqlite3", force=force, **kwargs)
    raise LogError(f"no log writer for {p.name!r}", source=p)


def write_all(stem: str | Path, run: RunData, *, force: bool = False) -> dict[str, Path]:
    """Every format: ``STEM.mcap``, ``STEM.bag``, ``STEM_ros2/``, ``STEM_ros2mcap/``,
    ``STEM.ncom`` and ``STEM.log`` (candump)."""
    stem = Path(stem)
    out = {}
    for key, name in (("mcap", f"{stem.name}.mcap"), ("bag", f"{stem.name}.bag"),
                      ("ros2_sqlite3", f"{stem.name}_ros2"),
                      ("ros2_mcap", f"{stem.name}_ros2mcap"), ("ncom", f"{stem.name}.ncom"),
                      ("candump", f"{stem.name}.log")):
        out[key] = write_log(stem.parent / name, run, force=force)
    return out
