"""Shipped and user tracks by name.

Shipped tracks live in ``lapkit/track/data`` (sources in ``data/README.md``); user tracks are
native lapkit CSV files in ``$LAPKIT_TRACK_DIR`` (default ``~/.local/share/lapkit/tracks``),
where ``lapkit track import`` saves them.
"""

from __future__ import annotations

import os
import re
import threading
from pathlib import Path
from typing import Any, NamedTuple

from lapkit.errors import OutputExistsError, TrackError
from lapkit.track.loaders import load_track_file, snake_name
from lapkit.track.track import Track

DATA_DIR = Path(__file__).resolve().parent / "data"

_TUMFTM = "TUMFTM/racetrack-database (LGPL-3.0)"
_TUMRT = "TUMRT/online_3D_racing_line_planning (LGPL-3.0)"
_TH_EAST = "tbalch-tri/online_3D_racing_line_planning (LGPL-3.0)"


class TrackInfo(NamedTuple):
    """One row of :func:`list_tracks`."""

    name: str
    description: str
    kind: str  # "flat", "3d", "banked" or "user"
    source: str


_SPECIAL: dict[str, tuple[str, str, str, str]] = {
    # name: (relative path, description, kind, source)
    "thunderhill_west": (
        "thunderhill_west.csv",
        "Thunderhill Raceway West, Willows CA (seed paper's track), from RTK-GPS KML traces",
        "3d",
        "teamsoulless/thunderhill track-kml (data.selfracingcars.com)",
    ),
    "mount_panorama": (
        "3d/mount_panorama_bounds_3d.csv",
        "Mount Panorama, Bathurst: 3-D boundaries, ~175 m of climb",
        "3d",
        _TUMRT,
    ),
    "thunderhill_east": (
        "3d/thunderhill_east_bounds_3d.csv",
        "Thunderhill Raceway East: 3-D boundaries",
        "3d",
        _TH_EAST,
    ),
    "lvms": (
        "3d/LVMS_2d_centerline_banking.csv",
        "Las Vegas Motor Speedway oval: centreline, widths and banking (-6 to -20 deg)",
        "banked",
        _TUMRT,
    ),
}

_NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_-]*$")


def user_track_dir() -> Path:
    """Directory of user tracks: ``$LAPKIT_TRACK_DIR`` or ``~/.local/share/lapkit/tracks``."""
    env = os.environ.get("LAPKIT_TRACK_DIR")
    if env:
        return Path(env).expanduser()
    return Path.home() / ".local" / "share" / "lapkit" / "tracks"


def _shipped() -> dict[str, tuple[Path, TrackInfo]]:
    out: dict[str, tuple[Path, TrackInfo]] = {}
    for name, (rel, desc, kind, src) in _SPECIAL.items():
        p = DATA_DIR / rel
        if p.is_file():
            out[name] = (p, TrackInfo(name, desc, kind, src))
    rdb = DATA_DIR / "racetrack_database"
    for p in sorted(rdb.glob("*.csv")):
        name = snake_name(p.stem)
        if name not in out:
            out[name] = (
                p,
                TrackInfo(name, f"{p.stem} (F1/DTM/IndyCar circuit, flat, 2-D)", "flat", _TUMFTM),
            )
    return out


def _user() -> dict[str, tuple[Path, TrackInfo]]:
    d = user_track_dir()
    out: dict[str, tuple[Path, TrackInfo]] = {}
    if d.is_dir():
        for p in sorted(d.glob("*.csv")):
            out[p.stem] = (p, TrackInfo(p.stem, f"user track ({p})", "user", str(p)))
    return out


def list_tracks(*, include_user: bool = True) -> list[TrackInfo]:
    """Shipped tracks (thunderhill_west first when present), then user tracks."""
    shipped = _shipped()
    rows = [info for _, info in shipped.values()]
    if include_user:
        rows += [info for name, (_, info) in _user().items() if name not in shipped]
    return rows


def track_names() -> list[str]:
    return [t.name for t in list_tracks()]


def track_path(name: str) -> Path:
    """File of a shipped or user track name (shipped names win)."""
    shipped = _shipped()
    if name in shipped:
        return shipped[name][0]
    user = _user()
    if name in user:
        return user[name][0]
    raise TrackError(f"unknown track {name!r}; available: {', '.join(track_names())}", source=name)


_cache: dict[tuple[str, float], Track] = {}
_lock = threading.Lock()


def _looks_like_path(s: str) -> bool:
    return os.sep in s or "/" in s or s.lower().endswith((".csv", ".kml", ".kmz"))


def load_track(name_or_path: str | os.PathLike[str], **build: Any) -> Track:
    """A shipped track name, a user track name, or a path to a track file -> :class:`Track`.

    Results are cached by (file, modification time) unless build options are given.
    """
    key = os.fspath(name_or_path)
    p = Path(key).expanduser()
    if _looks_like_path(key) or (p.is_file() and key not in track_names()):
        path, name = p, None
        if not p.is_file():
            raise TrackError("no such track file", source=p)
    else:
        path, name = track_path(key), key
    if build:
        return load_track_file(path, name=name, **build)
    try:
        mtime = path.stat().st_mtime
    except OSError as exc:
        raise TrackError(f"cannot read track file ({exc})", source=path) from None
    ck = (f"{name}|{path.resolve()}", mtime)
    with _lock:
        hit = _cache.get(ck)
    if hit is not None:
        return hit
    track = load_track_file(path, name=name)
    with _lock:
        _cache[ck] = track
    return track


def clear_cache() -> None:
    with _lock:
        _cache.clear()


def import_track(
    path: str | Path, fmt: str | None = None, name: str | None = None, **build: Any
) -> Track:
    """Load a track from any supported file (for ``lapkit track import``); not saved yet."""
    p = Path(path).expanduser()
    return load_track_file(p, name=snake_name(name) if name else None, fmt=fmt, **build)


def save_user_track(track: Track, force: bool = False) -> Path:
    """Save ``track`` to the user track directory as ``<name>.csv`` (native format).

    Refuses to overwrite an existing user track unless ``force`` (:class:`OutputExistsError`)
    and refuses names of shipped tracks or names that are not ``[a-z0-9_-]``.
    """
    name = track.name
    if not _NAME_RE.match(name):
        raise TrackError(
            "track name must be lower-case letters, digits, '_' or '-' (e.g. my_track)",
            source=name,
        )
    if name in _shipped():
        raise TrackError("is a shipped track name; choose another name", source=name)
    target = user_track_dir() / f"{name}.csv"
    if target.exists() and not force:
        raise OutputExistsError(f"{target}: user track {name!r} exists; pass --force to overwrite")
    track.save_csv(target, force=force)
    clear_cache()
    return target
