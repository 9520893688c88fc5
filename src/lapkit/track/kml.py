"""Read KML ``LineString`` traces into numpy arrays.

Only the geometry is read: every ``<LineString><coordinates>`` element of the file becomes one
segment, in document order, as arrays of longitude, latitude (degrees) and altitude (m; 0 when a
tuple has only lon,lat). No ``Track`` object is involved, so the track builders and tests can use
it directly.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lapkit.errors import TrackError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class KmlSegment:
    """One KML ``LineString``: ``name`` is the enclosing Placemark's name (or "")."""

    lon_deg: FloatArray
    lat_deg: FloatArray
    alt_m: FloatArray
    name: str = ""

    def __len__(self) -> int:
        return int(self.lon_deg.size)


def _local(tag: str) -> str:
    """Tag name without the XML namespace."""
    return tag.rsplit("}", 1)[-1]


def _parse_coordinates(text: str, path: Path, index: int) -> tuple[FloatArray, ...]:
    rows: list[tuple[float, float, float]] = []
    for k, tup in enumerate(text.split()):
        parts = tup.split(",")
        if len(parts) not in (2, 3):
            raise TrackError(
                f"LineString {index}: coordinate tuple {k} {tup!r} is not lon,lat[,alt]",
                source=path,
            )
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise TrackError(
                f"LineString {index}: coordinate tuple {k} {tup!r} is not numeric", source=path
            ) from None
        if len(vals) == 2:
            vals.append(0.0)
        lon, lat, alt = vals
        if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0 and np.isfinite(alt)):
            raise TrackError(
                f"LineString {index}: coordinate tuple {k} {tup!r} is out of range", source=path
            )
        rows.append((lon, lat, alt))
    if not rows:
        raise TrackError(f"LineString {index} has no coordinates", source=path)
    arr = np.asarray(rows, dtype=float)
    return arr[:, 0].copy(), arr[:, 1].copy(), arr[:, 2].copy()


def read_kml_linestrings(path: str | Path) -> list[KmlSegment]:
    """Every ``LineString`` of a KML file as a :class:`KmlSegment`, in document order.

    Raises :class:`~lapkit.errors.TrackError` (naming the file) when the file is missing, not
    XML, has no ``LineString`` or has malformed coordinates.
    """
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except FileNotFoundError:
        raise TrackError("no such KML file", source=p) from None
    except (ET.ParseError, OSError, UnicodeDecodeError) as exc:
        raise TrackError(f"not a readable KML/XML file ({exc})", source=p) from None

    segments: list[KmlSegment] = []

    def walk(elem: ET.Element, name: str) -> None:
        tag = _local(elem.tag)
        if tag == "Placemark":
            for child in elem:
                if _local(child.tag) == "name" and child.text:
                    name = child.text.strip()
                    break
        if tag == "LineString":
            coords = [c for c in elem if _local(c.tag) == "coordinates"]
            if not coords or not (coords[0].text or "").strip():
                raise TrackError(f"LineString {len(segments)} has no coordinates", source=p)
            lon, lat, alt = _parse_coordinates(coords[0].text or "", p, len(segments))
            segments.append(KmlSegment(lon, lat, alt, name))
            return
        for child in elem:
            walk(child, name)

    walk(root, "")
    if not segments:
        raise TrackError("contains no LineString coordinates", source=p)
    return segments


def read_kml_arrays(path: str | Path) -> list[tuple[FloatArray, FloatArray, FloatArray]]:
    """Like :func:`read_kml_linestrings` but as plain ``(lon_deg, lat_deg, alt_m)`` tuples."""
    return [(s.lon_deg, s.lat_deg, s.alt_m) for s in read_kml_linestrings(path)]


#: Total width given to a track imported from a single KML centre line, m.
DEFAULT_KML_WIDTH_M = 10.0


def load_kml_track(path: str | Path, name: str | None = None, *,
                   width_m: float = DEFAULT_KML_WIDTH_M, closed: bool | None = None,
                   **build):
    """A :class:`~lapkit.track.Track` from the longest ``LineString`` of a KML file.

    The line is taken as the centreline (lon, lat, alt → local ENU about its first point) with
    a constant total width ``width_m`` (a KML trace carries none). ``closed`` defaults to
    whether the ends are within 100 m of each other; the gap is closed by the periodic spline.
    Tracks with edge traces (like Thunderhill West) need their own builder.
    """
    from lapkit.track.geodesy import geodetic_to_enu
    from lapkit.track.track import Track

    p = Path(path)
    if not width_m > 0:
        raise TrackError(f"width must be > 0 m, got {width_m}", source=p)
    segment = max(read_kml_linestrings(p), key=len)
    if len(segment) < 10:
        raise TrackError(f"longest LineString has only {len(segment)} points (need >= 10)",
                         source=p)
    lat0, lon0, alt0 = (float(segment.lat_deg[0]), float(segment.lon_deg[0]),
                        float(segment.alt_m[0]))
    x, y, z = geodetic_to_enu(segment.lat_deg, segment.lon_deg, segment.alt_m, lat0, lon0, alt0)
    if closed is None:
        closed = bool(np.hypot(x[-1] - x[0], y[-1] - y[0]) < 100.0)
    half = np.full(len(x), 0.5 * width_m)
    metadata = {"source": str(p), "origin_lat_deg": lat0, "origin_lon_deg": lon0,
                "origin_alt_m": alt0,
                "width_note": f"constant {width_m:g} m (KML centre line has no widths)"}
    return Track.from_centreline(name or p.stem, x, y, half, half, z=z, closed=closed,
                                 metadata=metadata, source=str(p), **build)
