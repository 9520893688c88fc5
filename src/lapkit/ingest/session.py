"""The session table: every log of a session on one time base, in SI, projected on the track.

``ingest(paths, track=...)`` reads the logs, takes navigation from NCOM (or the OxTS driver
topics), decodes CAN with a DBC, resamples everything onto a uniform grid (default 100 Hz) from
the first navigation sample, derives local position, body velocities, sideslip and filtered
accelerations, projects on the track and splits laps. See ``docs/logs.md`` for the schema.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.signal import butter, sosfiltfilt

from lapkit import __version__
from lapkit.errors import InputError, OutputExistsError
from lapkit.fileio import atomic_path, jsonable
from lapkit.ingest import laps as lapmod
from lapkit.ingest.channels import (
    Series,
    clean_times,
    enu_to_body,
    gap_limit,
    nav_from_driver,
    nav_from_ncom,
    resample,
)
from lapkit.ingest.mapping import WHEELS, load_mapping
from lapkit.logs.dbc import BatchDecoder, load_dbc
from lapkit.logs.readers import RawLog, read_log

#: Column -> (unit, kind). kind: continuous (interpolated), discrete (previous value), angle
#: (interpolated unwrapped), derived (computed after resampling).
SCHEMA: dict[str, tuple[str, str]] = {
    "t_s": ("s", "time"), "unix_time_s": ("s", "time"),
    "lat_rad": ("rad", "continuous"), "lon_rad": ("rad", "continuous"),
    "alt_m": ("m", "continuous"),
    "x_m": ("m", "derived"), "y_m": ("m", "derived"), "z_m": ("m", "derived"),
    "ve_mps": ("m/s", "continuous"), "vn_mps": ("m/s", "continuous"),
    "vu_mps": ("m/s", "continuous"), "speed_mps": ("m/s", "derived"),
    "vx_mps": ("m/s", "derived"), "vy_mps": ("m/s", "derived"), "vz_mps": ("m/s", "derived"),
    "sideslip_rad": ("rad", "derived"), "course_rad": ("rad", "derived"),
    "roll_rad": ("rad", "angle"), "pitch_rad": ("rad", "angle"),
    "heading_rad": ("rad", "angle"),
    "roll_rate_radps": ("rad/s", "continuous"), "pitch_rate_radps": ("rad/s", "continuous"),
    "yaw_rate_radps": ("rad/s", "continuous"),
    "ax_mps2": ("m/s^2", "continuous"), "ay_mps2": ("m/s^2", "continuous"),
    "az_mps2": ("m/s^2", "continuous"),
    "ax_filt_mps2": ("m/s^2", "derived"), "ay_filt_mps2": ("m/s^2", "derived"),
    "az_filt_mps2": ("m/s^2", "derived"),
    "nav_status": ("", "discrete"), "num_sats": ("", "discrete"),
    "pos_acc_m": ("m", "discrete"), "vel_acc_mps": ("m/s", "discrete"),
    "heading_acc_rad": ("rad", "discrete"),
    "nav_valid": ("bool", "derived"), "gnss_gap": ("bool", "derived"),
    "roadwheel_angle_rad": ("rad", "continuous"), "engine_torque_nm": ("N.m", "continuous"),
    "drive_torque_nm": ("N.m", "continuous"), "engine_speed_radps": ("rad/s", "continuous"),
    **{f"brake_torque_{w}_nm": ("N.m", "continuous") for w in WHEELS},
    **{f"wheel_speed_{w}_radps": ("rad/s", "continuous") for w in WHEELS},
    "gear": ("", "discrete"),
    "roadwheel_angle_cmd_rad": ("rad", "continuous"),
    "engine_torque_cmd_nm": ("N.m", "continuous"), "drive_torque_cmd_nm": ("N.m", "continuous"),
    **{f"brake_torque_{w}_cmd_nm": ("N.m", "continuous") for w in WHEELS},
    "true_mu_front": ("1", "truth"), "true_mu_rear": ("1", "truth"),
    "s_m": ("m", "derived"), "e_m": ("m", "derived"), "dphi_rad": ("rad", "derived"),
    "s_unwrapped_m": ("m", "derived"), "lap": ("", "derived"),
    "lap_distance_m": ("m", "derived"),
}

MIN_SPEED_FOR_SLIP_MPS = 1.0
TRACK_MARGIN_M = 5.0


@dataclass
class Session:
    """A session table (``table``), its laps (``laps``) and metadata (``meta``)."""

    table: pd.DataFrame
    laps: pd.DataFrame
    meta: dict[str, Any]
    track: Any = field(repr=False)

    def partial_times(self, turn_from: str | float, turn_to: str | float) -> pd.DataFrame:
        """Time between two turns (names of the track's list, or arc lengths in m) for every
        pass, e.g. ``session.partial_times("T2", "T9")``."""
        if getattr(self.track, "flat", False):
            raise InputError("a flat-plane session has no track: no turns to time between")
        a = lapmod.resolve_turn(self.track.name, turn_from)
        b = lapmod.resolve_turn(self.track.name, turn_to)
        return lapmod.partial_times(self.table["t_s"].to_numpy(),
                                    self.table["s_unwrapped_m"].to_numpy(),
                                    self.track.length_m, a, b)

    @classmethod
    def load(cls, path: str | Path, *, track: str | Any | None = None) -> Session:
        """Read a session written by :meth:`write` (the table and its JSON sidecar).

        The track is the one the session was projected on (its name, or the file it was read
        from, as recorded in the sidecar) unless ``track`` (a name, path or Track) is given;
        a session ingested on no track gets its :class:`lapkit.track.flat.FlatPlane`.
        """
        from lapkit.track import load_track

        target = Path(path)
        if not target.is_file():
            raise InputError("no such session file", source=target)
        sidecar = target.with_suffix(".json")
        if not sidecar.is_file():
            raise InputError(f"no sidecar {sidecar.name} beside it (write sessions with "
                             "lapkit ingest)", source=target)
        try:
            table = pd.read_parquet(target)
        except Exception as exc:  # pyarrow raises several types for a file that is not Parquet
            raise InputError(f"not a Parquet table ({type(exc).__name__}: {exc})",
                             source=target) from None
        try:
            meta = json.loads(sidecar.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"unreadable sidecar ({exc})", source=sidecar) from None
        missing = [c for c in ("t_s", "s_m", "e_m", "dphi_rad", "lap") if c not in table]
        if missing or "track" not in meta:
            what = ", ".join(missing) if missing else "the sidecar's 'track'"
            raise InputError(f"not a lapkit session table (missing {what})", source=target)
        from lapkit.track.flat import FLAT_NAME, FlatPlane, is_flat

        laps = pd.DataFrame(meta.get("laps", []))
        if meta["track"] == FLAT_NAME:
            if track is not None and not is_flat(track):
                raise InputError("a flat-plane session (ingested on no track) has no s to "
                                 "put on a track: ingest the log again with --track NAME",
                                 source=target)
            o = meta.get("origin") or {}
            plane = FlatPlane(tuple(float(o.get(k, math.nan)) for k in (
                "origin_lat_deg", "origin_lon_deg", "origin_alt_m")))
            return cls(table=table, laps=laps, meta=meta, track=plane)
        if track is None:
            track = meta.get("track_source") or meta["track"]
        elif isinstance(track, str) and is_flat(track):
            raise InputError(f"session was projected on track {meta['track']!r}, not on a "
                             "flat plane", source=target)
        trk = load_track(track) if isinstance(track, str | Path) else track
        if abs(trk.length_m - float(meta.get("track_length_m", trk.length_m))) > 1e-3:
            raise InputError(f"session was projected on a track of length "
                             f"{meta['track_length_m']:.1f} m, {trk.name!r} is "
                             f"{trk.length_m:.1f} m", source=target)
        return cls(table=table, laps=laps, meta=meta, track=trk)

    def write(self, path: str | Path, *, force: bool = False) -> tuple[Path, Path]:
        """Parquet table at ``path`` (``.parquet``) + JSON sidecar beside it (``.json``), both
        atomic."""
        target = Path(path)
        sidecar = sidecar_path(target)
        for p in (target, sidecar):
            if p.exists() and not force:
                raise OutputExistsError(f"{p}: exists; pass --force to overwrite")
        with atomic_path(target, force=force) as tmp:
            self.table.to_parquet(tmp, engine="pyarrow", index=False)
        with atomic_path(sidecar, force=force) as tmp:
            tmp.write_text(json.dumps(jsonable(self.meta), indent=2))
        return target, sidecar


def sidecar_path(table: str | Path) -> Path:
    """The JSON sidecar of the session table ``table``, which must end in ``.parquet`` (so
    that the two can never be the same file)."""
    target = Path(table)
    if target.suffix.lower() != ".parquet":
        raise InputError(f"a session table must end in .parquet (its JSON sidecar is written "
                         f"beside it as {target.stem}.json)", source=target)
    return target.with_suffix(".json")


def _track_source(track: Any, trk: Any) -> str:
    """What :meth:`Session.load` loads the track from: a file's absolute path, else a name."""
    if isinstance(track, str | Path) and Path(track).is_file():
        return str(Path(track).resolve())
    return trk.name


def _filter(values: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """4th-order Butterworth low-pass applied forward and backward, per finite stretch."""
    out = np.full(values.shape, np.nan)
    if cutoff_hz <= 0 or cutoff_hz >= rate_hz / 2:
        raise InputError(f"cut-off {cutoff_hz} Hz must lie in (0, {rate_hz / 2}) Hz "
                         "(the Nyquist frequency)", source="--cutoff-hz")
    sos = butter(4, cutoff_hz, btype="low", fs=rate_hz, output="sos")
    ok = np.isfinite(values)
    edges = np.diff(np.concatenate([[0], ok.astype(int), [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    pad = 3 * (2 * len(sos) + 1)
    for a, b in zip(starts, ends, strict=True):
        if b - a > pad:
            out[a:b] = sosfiltfilt(sos, values[a:b])
    return out


def _can_series(logs: list[RawLog], mapping: dict[str, Any], db, meta: dict[str, Any]
                ) -> dict[str, Series]:
    t_l, id_l, dlc_l, data_l, err_l, rtr_l, ext_l = [], [], [], [], [], [], []
    spans: list[dict[str, Any]] = []
    backwards = 0
    topics = mapping["can"]["topics"]
    for log in logs:
        for name in topics:
            td = log.topics.get(name)
            if td is None or "id" not in td.columns:
                continue
            c = td.columns
            if "header.stamp.sec" in c:
                t = c["header.stamp.sec"].astype(float) + c["header.stamp.nanosec"] * 1e-9
            else:
                t = td.log_time_ns * 1e-9
            backwards += int(np.count_nonzero(np.diff(t) < 0))
            if t.size:
                spans.append({"source": f"{log.path}" + (f" {name}" if name != "can" else ""),
                              "frames": int(t.size), "from_unix_s": float(np.min(t)),
                              "to_unix_s": float(np.max(t))})
            t_l.append(t)
            id_l.append(c["id"].astype(np.int64))
            dlc_l.append(c["dlc"].astype(np.int64))
            data_l.append(c["data"].reshape(-1, 8))
            err_l.append(c.get("is_error", np.zeros(t.size, bool)).astype(bool))
            rtr_l.append(c.get("is_rtr", np.zeros(t.size, bool)).astype(bool))
            ext_l.append(c.get("is_extended", c["id"] > 0x7FF).astype(bool))
    if not t_l:
        meta["can"] = {"frames": 0}
        return {}
    decoded, stats = BatchDecoder(db).decode(np.concatenate(t_l), np.concatenate(id_l),
                                             np.concatenate(dlc_l), np.concatenate(data_l),
                                             is_error=np.concatenate(err_l),
                                             is_remote=np.concatenate(rtr_l),
                                             is_extended=np.concatenate(ext_l))
    known = sum(1 for m in db.messages if m.name in decoded)
    meta["can"] = {**stats.as_dict(), "time_backwards_steps": backwards,
                   "messages_decoded": sorted(decoded),
                   "dbc_messages_seen": known, "sources": spans}
    out: dict[str, Series] = {}
    discrete = set(mapping["can"].get("discrete", []))
    scale, offset = mapping["can"].get("scale", {}), mapping["can"].get("offset", {})
    for channel, ref in mapping["can"]["signals"].items():
        msg, _, sig = str(ref).partition(".")
        cols = decoded.get(msg)
        if cols is None or sig not in cols:
            continue
        v = cols[sig] * float(scale.get(channel, 1.0)) + float(offset.get(channel, 0.0))
        out[channel] = Series(cols["t_s"], v, "discrete" if channel in discrete else "continuous")
    return out


#: the simulator's truth topic and its friction fields → session columns (docs/ingest.md)
TRUTH_TOPIC = "/lapkit/truth"
TRUTH_FRICTION = {"mu_front": "true_mu_front", "mu_rear": "true_mu_rear"}


def _true_friction(logs: list[RawLog], grid: np.ndarray, max_gap_s: float
                   ) -> dict[str, np.ndarray]:
    """The true road friction per axle where a log carries it (a simulator log's truth
    topic), resampled to the session's grid; nothing for a real car's log."""
    out: dict[str, np.ndarray] = {}
    for lg in logs:
        topic = lg.topics.get(TRUTH_TOPIC)
        if topic is None or not topic.json_rows:
            continue
        t = topic.log_time_ns.astype(float) * 1e-9
        for field_name, column in TRUTH_FRICTION.items():
            v = np.array([row.get(field_name, np.nan) for row in topic.json_rows], float)
            if np.isfinite(v).any():
                out[column] = resample(Series(t, v), grid, max(max_gap_s, 0.2))
    return out


#: mapping key under [nav] -> the message type the OxTS driver publishes there
_NAV_TYPES = {"nav_sat_fix": "sensor_msgs/msg/NavSatFix", "imu": "sensor_msgs/msg/Imu",
              "velocity": "geometry_msgs/msg/TwistStamped", "odometry": "nav_msgs/msg/Odometry"}


def _mapping_hint(logs: list[RawLog], mp: dict[str, Any]) -> str:
    """The [nav] mapping lines that would read the navigation topics the logs hold under other
    names than the mapping's (e.g. a ROS 1 driver's /fix), or ''."""
    found: dict[str, list[str]] = {}
    for lg in logs:
        for t in lg.topics.values():
            found.setdefault(t.msgtype, []).append(t.name)
    lines = []
    for key, msgtype in _NAV_TYPES.items():
        names = found.get(msgtype, [])
        want = "/" + str(mp["nav"].get(key, "")).lstrip("/")
        if names and not any("/" + n.lstrip("/") == want for n in names):
            lines.append(f'{key} = "{sorted(names)[0]}"')
    if not lines:
        return ""
    return ("; to read them, a --mapping file with [nav] " + ", ".join(lines)
            + " (one key a line)")


def _topic_summary(logs: list[RawLog]) -> str:
    names = sorted({f"{t.name} ({t.msgtype}, {t.count})" for lg in logs
                    for t in lg.topics.values()})
    return "; ".join(names) or "none"


def ingest(
    paths: Sequence[str | Path],
    *,
    track: str | Any | None = None,
    dbc: str | Path | None = None,
    mapping: str | Path | dict[str, Any] | None = None,
    rate_hz: float = 100.0,
    cutoff_hz: float = 9.0,
    progress: Callable[[int, int], None] | None = None,
) -> Session:
    """Read ``paths`` (any mix of supported logs) into one :class:`Session`.

    ``track`` is a track name, file or :class:`lapkit.track.Track`; ``"flat"`` or None: the
    log is on no track (a calibration pad), positions go on a local plane at the first valid
    fix (:class:`lapkit.track.flat.FlatPlane`) and there is no s, e, Δφ or lap (NaN).
    """
    from lapkit.track import load_track
    from lapkit.track.flat import FLAT_NAME, is_flat
    from lapkit.track.geodesy import enu_to_geodetic, geodetic_to_enu

    if not paths:
        raise InputError("no log given")
    if rate_hz <= 0:
        raise InputError(f"rate must be > 0 Hz, got {rate_hz}", source="--rate")
    flat = is_flat(track)
    trk = None if flat else load_track(track) if isinstance(track, str | Path) else track
    mp = mapping if isinstance(mapping, dict) else load_mapping(mapping)
    db = load_dbc(dbc)
    logs = [read_log(p, progress) for p in paths]
    meta: dict[str, Any] = {
        "lapkit_version": __version__,
        **({"track": FLAT_NAME, "track_length_m": None, "track_source": FLAT_NAME} if flat
           else {"track": trk.name, "track_length_m": trk.length_m,
                 "track_source": _track_source(track, trk)}),
        "rate_hz": rate_hz, "cutoff_hz": cutoff_hz,
        "filter": "4th-order Butterworth low-pass, forward-backward (scipy sosfiltfilt)",
        "dbc": str(dbc) if dbc is not None else "lapkit_lc500 (shipped)",
        "sources": [{"path": str(lg.path), "format": lg.format, "bytes": lg.size_bytes,
                     "sha256": lg.sha256, "messages": lg.message_count,
                     "topics": {t.name: {"type": t.msgtype, "count": t.count}
                                for t in lg.topics.values()},
                     "lost": lg.lost, "stats": lg.stats} for lg in logs],
        "warnings": [w for lg in logs for w in lg.warnings],
    }
    sess = mp["session"]
    max_gap, max_hold = float(sess["max_gap_s"]), float(sess["max_hold_s"])

    # ---- navigation
    nav = None
    if mp["nav"]["source"] in ("auto", "ncom"):
        nav = nav_from_ncom(logs, list(mp["nav"]["ncom_topics"]))
    if nav is None and mp["nav"]["source"] in ("auto", "driver"):
        nav = nav_from_driver(logs, mp["nav"])
    if nav is None:
        names = ", ".join(f'{k} = "{mp["nav"][k]}"' for k in _NAV_TYPES if k in mp["nav"])
        raise InputError("no navigation data: no NCOM packets and no OxTS driver topics "
                         f"(NavSatFix/Odometry; lapkit reads [nav] {names}); topics found: "
                         f"{_topic_summary(logs)}{_mapping_hint(logs, mp)}",
                         source=", ".join(str(p) for p in paths))
    nav_series, nav_meta = nav
    meta["nav"] = nav_meta
    pos_key = "lat_rad" if "lat_rad" in nav_series else "x_m"
    if pos_key not in nav_series:
        raise InputError("no positions: navigation topics without NavSatFix or Odometry pose; "
                         f"topics found: {_topic_summary(logs)}",
                         source=", ".join(str(p) for p in paths))
    pos = nav_series[pos_key]
    # a topic published slower than 1 / max_gap_s (NavSatFix at 5 Hz) is not a dropout at
    # every sample: each series' gap limit is at least 1.5 of its median interval
    gap_of = {name: gap_limit(s.t, max_gap) for name, s in nav_series.items()}
    order, rep = clean_times(pos.t, gap_of[pos_key])
    time_meta = {"nav_backwards_steps": rep.backwards, "nav_duplicate_stamps": rep.duplicates,
                 "nav_gap_limit_s": gap_of[pos_key],
                 "nav_gaps": [{"from_s": a, "to_s": b, "length_s": b - a} for a, b in rep.gaps]}
    for name, s in list(nav_series.items()):
        o, _ = clean_times(s.t, max_gap)
        nav_series[name] = Series(s.t[o], s.v[o], s.kind)
    t_nav = pos.t[order]
    t_nav = t_nav[np.isfinite(t_nav)]
    if t_nav.size < 2:
        raise InputError("fewer than two navigation samples", source=str(paths[0]))
    t0 = float(t_nav[0])
    grid = t0 + np.arange(0.0, t_nav[-1] - t0 + 0.5 / rate_hz, 1.0 / rate_hz)
    cols: dict[str, np.ndarray] = {"t_s": grid - t0, "unix_time_s": grid}
    for name, s in nav_series.items():
        cols[name] = resample(s, grid, max(max_hold, gap_of[name]) if s.kind == "discrete"
                              else gap_of[name])

    # ---- CAN
    can_series = _can_series(logs, mp, db, meta)
    for name, s in can_series.items():
        o, r = clean_times(s.t, max_hold)
        if r.backwards:
            time_meta.setdefault("can_backwards_steps", {})[name] = r.backwards
        cols[name] = resample(Series(s.t[o], s.v[o], s.kind), grid, max_hold)
    meta["time"] = time_meta

    # ---- JSON topics (controller internals, truth): passed through in the sidecar summary
    meta["json_topics"] = {t.name: t.count for lg in logs for t in lg.topics.values()
                           if t.json_rows is not None and t.name in mp["json_topics"]}
    cols.update(_true_friction(logs, grid, max_gap))

    # ---- derived
    if flat:
        trk = _flat_plane(cols, pos_key, grid, meta, where=", ".join(str(p) for p in paths))
        origin = trk.origin
    else:
        md_ = trk.metadata
        if "origin_lat_deg" not in md_:
            raise InputError("track has no geodetic origin; cannot place GNSS positions on "
                             "it", source=trk.name)
        origin = (md_["origin_lat_deg"], md_["origin_lon_deg"], md_.get("origin_alt_m", 0.0))
    if pos_key == "x_m" and flat:  # odometry in an unknown map frame: moved to the first fix
        sx, sy, sz = trk.shift_m
        x, y = cols["x_m"] - sx, cols["y_m"] - sy
        z = cols["z_m"] - sz if "z_m" in cols else np.zeros(grid.shape)
        nan = np.full(grid.shape, np.nan)
        cols.update(lat_rad=nan, lon_rad=nan.copy(), alt_m=nan.copy())
    elif pos_key == "x_m":  # odometry positions in the track's ENU frame -> lat/lon/alt
        x, y = cols["x_m"], cols["y_m"]
        z = cols.get("z_m", np.zeros(grid.shape))
        lat, lon, alt = enu_to_geodetic(x, y, z, *origin)
        cols.update(lat_rad=np.radians(lat), lon_rad=np.radians(lon), alt_m=alt)
    else:
        x, y, z = geodetic_to_enu(np.degrees(cols["lat_rad"]), np.degrees(cols["lon_rad"]),
                                  cols.get("alt_m", np.zeros(grid.shape)), *origin)
    cols.update(x_m=x, y_m=y, z_m=z)
    ve, vn, vu = (cols.get(k, np.full(grid.shape, np.nan)) for k in ("ve_mps", "vn_mps", "vu_mps"))
    cols["speed_mps"] = np.sqrt(ve**2 + vn**2 + vu**2)
    roll = cols.get("roll_rad", np.zeros(grid.shape))
    pitch = cols.get("pitch_rad", np.zeros(grid.shape))
    yaw = cols.get("heading_rad", np.full(grid.shape, np.nan))
    vx, vy, vz = enu_to_body(roll, pitch, yaw, ve, vn, vu)
    cols.update(vx_mps=vx, vy_mps=vy, vz_mps=vz)
    slip = np.arctan2(vy, vx)
    cols["sideslip_rad"] = np.where(cols["speed_mps"] > MIN_SPEED_FOR_SLIP_MPS, slip, np.nan)
    cols["course_rad"] = np.arctan2(vn, ve)
    for axis in ("ax", "ay", "az"):
        if f"{axis}_mps2" in cols:
            cols[f"{axis}_filt_mps2"] = _filter(cols[f"{axis}_mps2"], rate_hz, cutoff_hz)
    # ---- required channels
    unknowable = ("lat_rad", "lon_rad", "alt_m") if flat and pos_key == "x_m" else ()
    missing = [c for c in sess["required"] if c not in unknowable
               and (c not in cols or not np.any(np.isfinite(cols[c])))]
    apart = _time_overlap(meta.get("can", {}).get("sources", []), grid, meta["warnings"])
    if apart is not None:
        if missing or len(meta["can"]["sources"]) == 1:
            raise InputError(apart, source=", ".join(str(p) for p in paths))
        meta["warnings"].append(apart)
    if missing:
        decoded = ", ".join(meta.get("can", {}).get("messages_decoded", [])) or "none"
        raise InputError(f"required channels missing: {', '.join(missing)}; topics found: "
                         f"{_topic_summary(logs)}; CAN messages decoded: {decoded}"
                         f"{_mapping_hint(logs, mp)}", source=", ".join(str(p) for p in paths))

    # dropouts: grid points inside a navigation gap longer than max_gap
    gap = np.zeros(grid.shape, dtype=bool)
    for a, b in rep.gaps:
        gap |= (grid > a) & (grid < b)
    gap |= ~np.isfinite(cols["lat_rad"] if not (flat and pos_key == "x_m") else x)
    cols["gnss_gap"] = gap
    status = cols.get("nav_status", np.full(grid.shape, 4.0))
    cols["nav_valid"] = ~gap & (status == 4)
    meta["gnss_dropouts"] = _runs(grid - t0, gap)

    if flat:
        return _flat_session(cols, grid, t0, meta, trk)

    # ---- track
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(cols["course_rad"])
    s = np.full(grid.shape, np.nan)
    e = np.full(grid.shape, np.nan)
    dphi = np.full(grid.shape, np.nan)
    if ok.sum() == 0:
        raise InputError("no valid position to project on the track", source=str(paths[0]))
    s_ok, e_ok, d_ok = trk.project(x[ok], y[ok], cols["course_rad"][ok], sequential=True)
    s[ok], e[ok], dphi[ok] = s_ok, e_ok, d_ok
    wl = trk.interp("width_left_m", s_ok) + TRACK_MARGIN_M
    wr = trk.interp("width_right_m", s_ok) + TRACK_MARGIN_M
    on = (e_ok <= wl) & (e_ok >= -wr)
    where = ", ".join(str(p) for p in paths)
    if not on.any():
        raise InputError(f"the log never comes within {TRACK_MARGIN_M:g} m of the edges of "
                         f"track {trk.name!r} (closest approach to the centreline "
                         f"{np.min(np.abs(e_ok)):.0f} m); wrong --track?", source=where)
    meta["on_track_fraction"] = float(on.mean())
    meta.update(_on_track_distance(x, y, ok, on, e_ok))
    frac, off_m = meta["on_track_distance_fraction"], meta["off_track_distance_m"]
    what = (f"{100 * (1 - frac):.1f} % of the {meta['distance_driven_m']:.0f} m driven "
            f"({off_m:.0f} m) is more than {TRACK_MARGIN_M:g} m outside the edges of track "
            f"{trk.name!r} (up to {meta['max_abs_e_m']:.0f} m from its centreline)")
    if frac < float(sess["min_on_track_fraction"]):
        raise InputError(f"{what}: the log is not on this track (less than "
                         f"{100 * float(sess['min_on_track_fraction']):g} % on it; wrong "
                         "--track, or positions in another frame? To accept it: "
                         "[session] min_on_track_fraction = 0 in a --mapping file)",
                         source=where)
    if 1 - frac > float(sess["max_off_track_fraction"]):
        meta["warnings"].append(f"{where}: {what}")
    cols.update(s_m=s, e_m=e, dphi_rad=dphi)
    s_unw = lapmod.unwrap_s(s, trk.length_m)
    lap, dist = lapmod.lap_columns(s_unw, trk.length_m)
    cols.update(s_unwrapped_m=s_unw, lap=lap, lap_distance_m=dist)
    turns, sectors = lapmod.track_turns(trk.name)
    laps = lapmod.lap_table(cols["t_s"], s_unw, trk.length_m, sectors)
    meta["turns_m"] = turns
    meta["sectors_m"] = sectors
    meta["laps"] = laps.to_dict(orient="records")

    return _session(cols, laps, grid, t0, meta, trk)


def _session(cols: dict[str, np.ndarray], laps: pd.DataFrame, grid: np.ndarray, t0: float,
             meta: dict[str, Any], trk: Any) -> Session:
    """The table of ``cols`` in the schema's order, its column record, rows and span."""
    order_cols = [c for c in SCHEMA if c in cols] + [c for c in cols if c not in SCHEMA]
    table = pd.DataFrame({c: cols[c] for c in order_cols})
    table["lap"] = table["lap"].astype("Int64")
    table["gear"] = table["gear"].astype("Int64") if "gear" in table else table.get("gear")
    meta["columns"] = {c: {"unit": SCHEMA.get(c, ("", "?"))[0],
                           "kind": SCHEMA.get(c, ("", "continuous"))[1]} for c in table}
    meta["rows"] = len(table)
    meta["duration_s"] = float(grid[-1] - t0)
    meta["t0_unix_s"] = t0
    return Session(table=table, laps=laps, meta=meta, track=trk)


#: the columns a session on a flat plane has as NaN (there is no centreline)
TRACK_COLUMNS = ("s_m", "e_m", "dphi_rad", "s_unwrapped_m", "lap", "lap_distance_m")


def _flat_plane(cols: dict[str, np.ndarray], pos_key: str, grid: np.ndarray,
                meta: dict[str, Any], *, where: str):
    """The flat plane of a session on no track: ENU about its first valid fix (finite
    position, nav status 4), recorded in the sidecar (``frame``, ``origin``)."""
    from lapkit.track.flat import FlatPlane

    keys = ("lat_rad", "lon_rad") if pos_key == "lat_rad" else ("x_m", "y_m")
    good = np.isfinite(cols[keys[0]]) & np.isfinite(cols[keys[1]])
    if "nav_status" in cols:
        good &= cols["nav_status"] == 4
    if not good.any():
        raise InputError("no valid position (finite, nav status 4) to place the local plane "
                         "at", source=where)
    i = int(np.argmax(good))
    alt = cols.get("alt_m" if pos_key == "lat_rad" else "z_m", np.zeros(grid.shape))[i]
    alt = float(alt) if np.isfinite(alt) else 0.0
    if pos_key == "lat_rad":
        plane = FlatPlane((float(np.degrees(cols["lat_rad"][i])),
                           float(np.degrees(cols["lon_rad"][i])), alt))
        frame, origin = plane.frame, dict(plane.metadata)
    else:  # the OxTS driver's map frame, whose geodetic origin the log does not give
        plane = FlatPlane((math.nan, math.nan, math.nan),
                          shift_m=(float(cols["x_m"][i]), float(cols["y_m"][i]), alt))
        frame = ("local plane at the first fix: the Odometry pose's map frame moved to the "
                 f"first valid position ({plane.shift_m[0]:.3f}, {plane.shift_m[1]:.3f}, "
                 f"{alt:.3f} m in it); no geodetic origin, lat/lon NaN")
        origin = None
    meta.update(frame=frame, origin=origin, origin_t_s=float(grid[i] - grid[0]))
    return plane


def _flat_session(cols: dict[str, np.ndarray], grid: np.ndarray, t0: float,
                  meta: dict[str, Any], plane: Any) -> Session:
    """A session on a flat plane: no s, e, Δφ, laps or turns (NaN columns, empty lists)."""
    nan = np.full(grid.shape, np.nan)
    cols.update({c: nan.copy() for c in TRACK_COLUMNS})
    laps = lapmod.lap_table(cols["t_s"], nan, 1.0, [])
    meta.update(turns_m={}, sectors_m=[], laps=[])
    return _session(cols, laps, grid, t0, meta, plane)


#: a CAN source leaving more than this much of the navigation's time span uncovered (s) is a
#: warning (a logger started a moment late is not)
MAX_CAN_UNCOVERED_S = 1.0


def _time_overlap(spans: list[dict[str, Any]], grid: np.ndarray, warnings: list[str]
                  ) -> str | None:
    """Each CAN source's time span against the navigation's (``grid``), written into the
    spans; a warning for a source that covers part of it (with the offset of its start and
    end); the message for the first source that does not overlap it at all, else None."""
    nav_a, nav_b = float(grid[0]), float(grid[-1])
    span = max(nav_b - nav_a, 1e-9)
    apart = None
    for sp in spans:
        a, b = sp["from_unix_s"], sp["to_unix_s"]
        overlap = max(0.0, min(b, nav_b) - max(a, nav_a))
        sp.update(overlap_s=overlap, nav_cover_fraction=overlap / span,
                  start_offset_s=a - nav_a, end_offset_s=b - nav_b)
        da, db_ = a - nav_a, b - nav_b
        shift = (f"; its clock looks {da:+.2f} s off (both ends shifted alike"
                 f"{_offset_cause(da)})"
                 if abs(da - db_) < max(0.5, 0.02 * span) and abs(da) > 0.1 else "")
        where = (f"CAN {da:+.2f} s from the navigation's start, {db_:+.2f} s from its end, "
                 f"navigation {nav_a:.3f}–{nav_b:.3f} UNIX s")
        if overlap <= 0.0 and apart is None:
            apart = (f"CAN log {sp['source']} does not overlap the navigation in time ({where})"
                     f"{shift}; give the logs of one session (or fix the logger's clock)")
        elif span - overlap > MAX_CAN_UNCOVERED_S:
            warnings.append(f"{sp['source']}: CAN frames cover {100 * overlap / span:.1f} % of "
                            f"the navigation's {span:.1f} s ({where}){shift}; CAN columns "
                            "are NaN outside it")
    return apart


def _offset_cause(offset_s: float) -> str:
    """A likely reason for a clock offset: GPS − UTC leap seconds, or whole hours (a time
    zone)."""
    from lapkit.logs.ncom import GPS_LEAP_S

    if abs(abs(offset_s) - GPS_LEAP_S) < 0.5:
        return f"; {GPS_LEAP_S} s is GPS − UTC: one clock in GPS time, the other in UTC?"
    hours = round(offset_s / 3600)
    if hours and abs(offset_s - 3600 * hours) < 60:
        return f"; {hours:+d} h: a logger on local time?"
    return ""


def _on_track_distance(x: np.ndarray, y: np.ndarray, ok: np.ndarray, on: np.ndarray,
                       e_ok: np.ndarray) -> dict[str, float]:
    """How much of the distance driven (steps between consecutive valid grid points) ends
    within the track's edges + margin: time standing in the paddock does not count."""
    idx = np.nonzero(ok)[0]
    step = np.hypot(np.diff(x[idx]), np.diff(y[idx]))
    step[np.diff(idx) != 1] = 0.0  # not across navigation gaps
    total = float(step.sum())
    on_m = float(step[on[1:]].sum())
    return {"distance_driven_m": total, "off_track_distance_m": total - on_m,
            "on_track_distance_fraction": on_m / total if total > 0 else float(on.mean()),
            "max_abs_e_m": float(np.max(np.abs(e_ok)))}


def _runs(t: np.ndarray, flag: np.ndarray) -> list[dict[str, float]]:
    edges = np.diff(np.concatenate([[0], flag.astype(int), [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return [{"from_s": float(t[a]), "to_s": float(t[b - 1]), "samples": int(b - a)}
            for a, b in zip(starts, ends, strict=True)]
