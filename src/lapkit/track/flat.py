"""A flat plane: what a session driven on no track is projected on (``lapkit ingest`` with
``--track flat``, or no ``--track``).

The frame is a local ENU tangent plane about the session's first valid fix (``origin``:
latitude and longitude in degrees, altitude in metres): no centreline, so no ``s``, ``e``,
``Δφ`` or laps; zero curvature, grade, bank and grade rate everywhere, unbounded width. The
attributes are those consumers of ``session.track`` read (``name``, ``length_m``,
``closed``, ``metadata``, ``interp``, ``at``), with ``flat = True`` to tell it from a
:class:`lapkit.track.Track`; ``road_sampler()`` is the :class:`lapkit.road.RoadSampler` of a
flat road.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

#: the name a flat plane goes by (``--track flat``, the sidecar's ``track``)
FLAT_NAME = "flat"
#: the width of a flat plane on either side of any line, m (it has no edges)
FLAT_WIDTH_M = math.inf
#: the track fields of a flat plane that are not zero
_NONZERO = {"width_left_m": FLAT_WIDTH_M, "width_right_m": FLAT_WIDTH_M}


@dataclass(frozen=True)
class FlatPlane:
    """A local plane about ``origin`` (lat deg, lon deg, alt m): no track to drive."""

    origin: tuple[float, float, float]
    #: where the first fix was in the frame the log's positions came in (an Odometry pose's
    #: map frame without a geodetic origin), m; zero for GNSS positions
    shift_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = FLAT_NAME
    flat: bool = True
    closed: bool = False
    #: no lap: ``np.mod(s, length_m)`` leaves a finite ``s`` as it is
    length_m: float = math.inf

    @property
    def metadata(self) -> dict[str, Any]:
        lat, lon, alt = self.origin
        return {"origin_lat_deg": lat, "origin_lon_deg": lon, "origin_alt_m": alt}

    @property
    def frame(self) -> str:
        """The frame of the session's x, y, z, in words (written into the sidecar)."""
        lat, lon, alt = self.origin
        return (f"local plane at the first fix ({lat:.9f}, {lon:.9f}, {alt:.3f} m): ENU "
                "tangent plane, x east, y north, z up")

    def interp(self, field_name: str, s: ArrayLike) -> np.ndarray:
        """The road at ``s``: zero (curvature, grade, bank, grade rate, heading, x, y, z),
        infinite widths."""
        from lapkit.track.track import _field_name

        name = _field_name(field_name)
        return np.full(np.shape(np.asarray(s, dtype=float)), _NONZERO.get(name, 0.0))

    def at(self, s: ArrayLike, *fields: str):
        """As :meth:`lapkit.track.Track.at`."""
        from lapkit.track.track import FIELDS

        out = tuple(self.interp(f, s) for f in (fields or FIELDS))
        return out[0] if len(out) == 1 else out

    def project(self, *_args, **_kwargs):
        raise TypeError("a flat plane has no centreline to project on")

    def road_sampler(self):
        """The road sampler of a flat road (zero curvature, grade, bank; no reference)."""
        return _flat_sampler_class()(self)


@cache
def _flat_sampler_class():
    """The flat road's sampler class (made on first use: ``lapkit.road`` imports the model,
    which a track need not load)."""
    from lapkit.road import RoadSampler

    class _FlatRoadSampler(RoadSampler):
        """:class:`lapkit.road.RoadSampler` on a flat plane: every ``s`` is the same road
        (zero curvature, grade, bank, grade rate, infinite widths), no reference; the
        parameter vector is the base class's."""

        def __init__(self, plane: FlatPlane) -> None:  # no tables: the road is constant
            self.track, self.reference_result = plane, None
            self.length_m, self.closed, self.step_m = plane.length_m, False, math.inf
            self._col = {name: j for j, name in enumerate(self.FIELDS)}
            self._row = np.array([_NONZERO.get(name, 0.0) for name in self.FIELDS])

        def track_at(self, s, *fields: str) -> np.ndarray:
            n = np.atleast_1d(np.asarray(s, dtype=float)).size
            cols = [self._col[name] for name in (fields or self.FIELDS)]
            return np.tile(self._row[cols], (n, 1))

        def grid_rows(self, first: int, count: int, *fields: str) -> np.ndarray:
            return self.track_at(np.zeros(count), *fields)

    return _FlatRoadSampler


def is_flat(track: Any) -> bool:
    """Whether ``track`` (a name, a Track, a FlatPlane or None) means a flat plane."""
    if track is None:
        return True
    if isinstance(track, str):
        return track.strip().lower() == FLAT_NAME
    return bool(getattr(track, "flat", False))
