"""Track file readers (format picked from the header) and the native lapkit CSV writer.

Formats (docs/model.md section 2.5):

``tumftm``
    TUMFTM racetrack-database: header ``# x_m,y_m,w_tr_right_m,w_tr_left_m``; flat, closed.
``centreline``
    ``x_m,y_m[,z_m],w_tr_right_m,w_tr_left_m[,banking_rad]`` with optional ``# key=value``
    metadata lines before the header. This is the native lapkit format (with ``z_m``) and the
    TUMRT LVMS file (without). ``banking_rad`` already follows lapkit's convention (negative
    for a left-hand corner banked into the turn), so it is used as is.
``bounds3d``
    ``left_bound_x,left_bound_y,left_bound_z,right_bound_x,...`` in any column order (TUMRT
    3-D tracks). Left/right boundaries need not be row-aligned; trailing all-NaN rows of one
    boundary (padding when the other one has more points) are ignored.
"""

from __future__ import annotations

import io
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lapkit.errors import TrackError
from lapkit.fileio import atomic_path
from lapkit.track.track import Track

FORMATS = ("tumftm", "centreline", "bounds3d", "kml")
#: Other accepted spellings of ``fmt``.
FORMAT_ALIASES = {
    "native": "centreline",
    "lapkit": "centreline",
    "banking": "centreline",
    "centerline": "centreline",
    "bounds": "bounds3d",
    "3d": "bounds3d",
}

_CENTRE_REQUIRED = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
_BOUND_COLS = tuple(f"{side}_bound_{c}" for side in ("left", "right") for c in ("x", "y", "z"))
_META_RE = re.compile(r"^#\s*([A-Za-z_][A-Za-z0-9_.-]*)\s*=\s*(.*?)\s*$")

#: Build options that may be given as ``# key=value`` metadata in a centreline file.
_BUILD_KEYS = {
    "ds_m": "ds",
    "smooth_m": "smooth_m",
    "smooth_z_m": "smooth_z_m",
    "smooth_width_m": "smooth_width_m",
    "smooth_bank_m": "smooth_bank_m",
}


def snake_name(stem: str) -> str:
    """``BrandsHatch`` -> ``brands_hatch``; ``IMS`` -> ``ims``; ``my track`` -> ``my_track``."""
    s = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", stem.strip())
    s = re.sub(r"[^A-Za-z0-9]+", "_", s).strip("_")
    return s.lower()


def _parse_value(v: str) -> Any:
    low = v.lower()
    if low in ("true", "yes"):
        return True
    if low in ("false", "no"):
        return False
    try:
        f = float(v)
    except ValueError:
        return v
    return int(f) if re.fullmatch(r"[+-]?\d+", v) else f


def read_header(path: Path) -> tuple[dict[str, Any], list[str], int]:
    """``(metadata, column names, number of lines before the data)`` of a CSV track file."""
    meta: dict[str, Any] = {}
    try:
        with path.open("r", encoding="utf-8-sig") as fh:
            for lineno, raw in enumerate(fh):
                line = raw.strip()
                if not line:
                    continue
                m = _META_RE.match(line)
                if m:
                    meta[m.group(1)] = _parse_value(m.group(2))
                    continue
                if line.startswith("#"):
                    body = line.lstrip("#").strip()
                    if "," not in body:
                        continue  # a free comment
                    line = body
                cols = [c.strip() for c in line.split(",")]
                return meta, cols, lineno + 1
    except FileNotFoundError:
        raise TrackError("no such track file", source=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrackError(f"cannot read track file ({exc})", source=path) from None
    raise TrackError("no header line found (empty file?)", source=path)


def detect_format(path: Path, cols: list[str]) -> str:
    if path.suffix.lower() in (".kml", ".kmz"):
        return "kml"
    cset = set(cols)
    if any(c in cset for c in _BOUND_COLS):
        return "bounds3d"  # missing boundary columns are reported by the reader
    if "x_m" in cset or "y_m" in cset:
        if cset == set(_CENTRE_REQUIRED) and len(cols) == 4:
            return "tumftm"
        return "centreline"
    raise TrackError(
        "unknown track format: header has columns "
        f"[{', '.join(cols)}]; expected {','.join(_CENTRE_REQUIRED)}[,z_m][,banking_rad] "
        f"or {','.join(_BOUND_COLS)}",
        source=path,
    )


def _read_table(path: Path, cols: list[str], skip: int, required: tuple[str, ...]) -> pd.DataFrame:
    missing = [c for c in required if c not in cols]
    if missing:
        raise TrackError(
            f"missing column(s) {', '.join(missing)}; found [{', '.join(cols)}]", source=path
        )
    if len(set(cols)) != len(cols):
        raise TrackError(f"duplicated column names in [{', '.join(cols)}]", source=path)
    try:
        text = path.read_text(encoding="utf-8-sig")
        body = "\n".join(
            ln for ln in text.splitlines()[skip:] if ln.strip() and not ln.lstrip().startswith("#")
        )
        df = pd.read_csv(io.StringIO(body), header=None, names=cols, dtype=float)
    except ValueError as exc:
        raise TrackError(f"non-numeric value in the data ({exc})", source=path) from None
    except pd.errors.ParserError as exc:
        raise TrackError(f"malformed CSV ({exc})", source=path) from None
    except pd.errors.EmptyDataError:
        raise TrackError("no data rows", source=path) from None
    return df


def _check_finite(df: pd.DataFrame, cols: tuple[str, ...] | list[str], path: Path, skip: int):
    for c in cols:
        bad = np.flatnonzero(~np.isfinite(df[c].to_numpy()))
        if len(bad):
            raise TrackError(
                f"column {c} has a missing/NaN value at data row {int(bad[0]) + 1}", source=path
            )


def _build_kwargs(meta: dict[str, Any], path: Path, overrides: dict[str, Any]) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    for key, arg in _BUILD_KEYS.items():
        if key in meta:
            try:
                v = float(meta[key])
            except (TypeError, ValueError):
                raise TrackError(
                    f"metadata {key}={meta[key]!r} is not a number", source=path
                ) from None
            if not math.isfinite(v) or v < 0:
                raise TrackError(f"metadata {key}={meta[key]!r} must be >= 0", source=path)
            kw[arg] = v
    if kw.get("ds", 1.0) <= 0:
        raise TrackError("metadata ds_m must be > 0", source=path)
    kw.update({k: v for k, v in overrides.items() if v is not None})
    return kw


def _closed(meta: dict[str, Any], path: Path) -> bool:
    v = meta.get("closed", True)
    if isinstance(v, bool):
        return v
    raise TrackError(f"metadata closed={v!r} must be true or false", source=path)


def _base_meta(path: Path, meta: dict[str, Any], fmt: str) -> dict[str, Any]:
    out = dict(meta)
    out.setdefault("source", str(path))
    out["file"] = str(path)
    out["format"] = fmt
    return out


def load_centreline_csv(path: Path, name: str | None = None, **build: Any) -> Track:
    """TUMFTM / LVMS / native lapkit centreline CSV."""
    meta, cols, skip = read_header(path)
    df = _read_table(path, cols, skip, _CENTRE_REQUIRED)
    used = [c for c in (*_CENTRE_REQUIRED, "z_m", "banking_rad") if c in cols]
    _check_finite(df, used, path, skip)
    fmt = "tumftm" if len(cols) == 4 and set(cols) == set(_CENTRE_REQUIRED) else "centreline"
    name = name or str(meta.get("name") or snake_name(path.stem))
    closed = _closed(meta, path)
    if len(df) < (4 if closed else 2):
        raise TrackError(f"too few points ({len(df)}) for a track", source=path)
    kw = _build_kwargs(meta, path, build)
    return Track.from_centreline(
        name,
        df["x_m"].to_numpy(),
        df["y_m"].to_numpy(),
        df["w_tr_left_m"].to_numpy(),
        df["w_tr_right_m"].to_numpy(),
        z=df["z_m"].to_numpy() if "z_m" in df else None,
        bank=df["banking_rad"].to_numpy() if "banking_rad" in df else None,
        closed=closed,
        metadata=_base_meta(path, meta, fmt),
        source=path,
        **kw,
    )


def _bound_points(df: pd.DataFrame, side: str, path: Path) -> np.ndarray:
    cols = [f"{side}_bound_{c}" for c in ("x", "y", "z")]
    arr = df[cols].to_numpy(dtype=float)
    finite = np.all(np.isfinite(arr), axis=1)
    if not finite.all():
        # only trailing all-NaN rows (padding of the shorter boundary) are allowed
        first_bad = int(np.flatnonzero(~finite)[0])
        if np.any(np.isfinite(arr[first_bad:])):
            raise TrackError(
                f"{side} boundary has a missing/NaN value at data row {first_bad + 1}",
                source=path,
            )
        arr = arr[:first_bad]
    return arr


def load_bounds_csv(path: Path, name: str | None = None, **build: Any) -> Track:
    """3-D left/right boundary CSV (TUMRT format)."""
    meta, cols, skip = read_header(path)
    df = _read_table(path, cols, skip, _BOUND_COLS)
    L = _bound_points(df, "left", path)
    R = _bound_points(df, "right", path)
    closed = _closed(meta, path)
    for side, arr in (("left", L), ("right", R)):
        if len(arr) < 4:
            raise TrackError(f"too few {side} boundary points ({len(arr)})", source=path)
    name = name or str(meta.get("name") or snake_name(path.stem))
    kw = _build_kwargs(meta, path, build)
    return Track.from_bounds(
        name, L, R, closed=closed, metadata=_base_meta(path, meta, "bounds3d"), source=path, **kw
    )


def load_track_file(
    path: str | Path, name: str | None = None, fmt: str | None = None, **build: Any
) -> Track:
    """Load any supported track file; the format comes from the header unless ``fmt`` is set.

    Extra keyword arguments (``ds``, ``smooth_m``, ``smooth_z_m`` ...) are passed to the
    builder and override ``# key=value`` metadata.
    """
    p = Path(path).expanduser()
    if fmt is not None:
        fmt = FORMAT_ALIASES.get(fmt.lower(), fmt.lower())
        if fmt not in FORMATS:
            known = ", ".join((*FORMATS, *FORMAT_ALIASES))
            raise TrackError(f"unknown track format {fmt!r}; use one of {known}", source=p)
    if not p.is_file():
        raise TrackError("no such track file", source=p)
    if fmt == "kml" or (fmt is None and p.suffix.lower() in (".kml", ".kmz")):
        return _load_kml(p, name, **build)
    _, cols, _ = read_header(p)
    detected = detect_format(p, cols)
    fmt = fmt or detected
    if fmt in ("tumftm", "centreline"):
        return load_centreline_csv(p, name, **build)
    if fmt == "bounds3d":
        return load_bounds_csv(p, name, **build)
    return _load_kml(p, name, **build)


def _load_kml(path: Path, name: str | None, **build: Any) -> Track:
    try:
        from lapkit.track import kml as kml_mod
    except ImportError:  # pragma: no cover - the KML module ships with lapkit
        raise TrackError("KML support is not installed", source=path) from None
    loader = getattr(kml_mod, "load_kml_track", None)
    if loader is None:
        raise TrackError(
            "KML tracks are built by lapkit.track.thunderhill; import a KML centre line "
            "is not supported yet",
            source=path,
        )
    return loader(path, name=name, **build)


def write_native_csv(track: Track, path: str | Path, *, force: bool = False) -> Path:
    """Write ``track`` in the native lapkit format (atomic). Returns the path."""
    target = Path(path).expanduser()
    meta: dict[str, Any] = {k: v for k, v in track.metadata.items() if k not in ("file", "format")}
    meta["name"] = track.name
    meta["closed"] = "true" if track.closed else "false"
    meta["ds_m"] = repr(float(track.ds_m))
    # the grid is already smooth: rebuild it as is
    for key in ("smooth_m", "smooth_z_m", "smooth_width_m", "smooth_bank_m"):
        meta[key] = 0
    lines = ["# lapkit track (native format): centreline on a uniform arc-length grid"]
    for k, v in meta.items():
        sval = str(v).replace("\n", " ").strip()
        if isinstance(v, bool):
            sval = "true" if v else "false"
        lines.append(f"# {k}={sval}")
    lines.append("x_m,y_m,z_m,w_tr_right_m,w_tr_left_m,banking_rad")
    arr = np.column_stack(
        [track.x_m, track.y_m, track.z_m, track.width_right_m, track.width_left_m, track.bank_rad]
    )
    buf = io.StringIO()
    np.savetxt(buf, arr, delimiter=",", fmt="%.9f")
    with atomic_path(target, force=force) as tmp:
        tmp.write_text("\n".join(lines) + "\n" + buf.getvalue(), encoding="utf-8")
    return target
