"""The :class:`Track`: a centreline on a uniform arc-length grid with its road geometry.

Sign conventions are those of docs/model.md section 1 (ENU; ``kappa`` and ``e`` positive to
the left; grade positive downhill; bank positive when the right edge is lower). How a track is
built is described in docs/model.md section 2.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from lapkit.errors import TrackError
from lapkit.track import geometry as geo
from lapkit.track.projection import CentrelineProjector

FloatArray = NDArray[np.float64]

#: The per-point arrays of a track, in the order of :meth:`Track.to_dataframe`.
FIELDS: tuple[str, ...] = (
    "x_m",
    "y_m",
    "z_m",
    "heading_rad",
    "curvature_1pm",
    "grade_rad",
    "dgrade_1pm",
    "bank_rad",
    "width_left_m",
    "width_right_m",
)

_ALIASES = {f.rsplit("_", 1)[0]: f for f in FIELDS} | {
    "kappa": "curvature_1pm",
    "heading": "heading_rad",
    "theta": "grade_rad",
    "psi": "bank_rad",
    "w_left": "width_left_m",
    "w_right": "width_right_m",
    "width_left": "width_left_m",
    "width_right": "width_right_m",
}

#: Default smoothing lengths (Gaussian sigma, metres along the track).
SMOOTH_Z_M = 20.0
SMOOTH_WIDTH_M = 5.0
SMOOTH_BANK_M = 5.0


def _field_name(name: str) -> str:
    if name in FIELDS:
        return name
    if name in _ALIASES:
        return _ALIASES[name]
    raise KeyError(f"unknown track field {name!r}; known: {', '.join(FIELDS)}")


def _readonly(a: ArrayLike) -> FloatArray:
    arr = np.array(a, dtype=float, copy=True)
    arr.flags.writeable = False
    return arr


def _as_1d(name: str, values: ArrayLike | None, n: int, source: str, default: float = 0.0):
    if values is None:
        return np.full(n, default)
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise TrackError(f"{name} has {arr.size} values, expected {n}", source=source)
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise TrackError(f"{name} has a NaN/inf value (point {bad})", source=source)
    return arr


@dataclass(frozen=True, eq=False)
class Track:
    """A race track on a uniform arc-length grid ``s_m`` (``s_m[0] = 0`` at start/finish).

    For a closed lap the grid excludes ``s = length_m`` (it is periodic) and every lookup wraps
    ``s`` modulo the length. All arrays are read-only.
    """

    name: str
    s_m: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    z_m: FloatArray
    heading_rad: FloatArray
    curvature_1pm: FloatArray
    grade_rad: FloatArray
    dgrade_1pm: FloatArray
    bank_rad: FloatArray
    width_left_m: FloatArray
    width_right_m: FloatArray
    closed: bool
    length_m: float
    metadata: Mapping[str, Any] = field(default_factory=dict)
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_grid(
        cls,
        name: str,
        x: ArrayLike,
        y: ArrayLike,
        *,
        length: float,
        closed: bool,
        z: ArrayLike | None = None,
        bank: ArrayLike | None = None,
        width_left: ArrayLike | float = 0.0,
        width_right: ArrayLike | float = 0.0,
        metadata: Mapping[str, Any] | None = None,
    ) -> Track:
        """Assemble a track from values already on a uniform grid (heading, curvature, grade
        are derived here from splines through the grid). ``x, y`` must be uniformly spaced in
        arc length (as :func:`geometry.arclength_resample` returns)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        n = len(x)
        s = np.linspace(0.0, length, n, endpoint=False) if closed else np.linspace(0.0, length, n)
        z_arr = _as_1d("z_m", z, n, name)
        bank_arr = _as_1d("bank_rad", bank, n, name)
        wl = _as_1d("width_left_m", width_left, n, name)
        wr = _as_1d("width_right_m", width_right, n, name)
        cxy = geo.spline(s, np.column_stack([x, y]), closed, length)
        kappa, heading = geo.curvature_heading(cxy, s)
        theta, dtheta = geo.grade_from_z(s, z_arr, closed, length)
        track = cls(
            name=name,
            s_m=_readonly(s),
            x_m=_readonly(x),
            y_m=_readonly(y),
            z_m=_readonly(z_arr),
            heading_rad=_readonly(heading),
            curvature_1pm=_readonly(kappa),
            grade_rad=_readonly(theta),
            dgrade_1pm=_readonly(dtheta),
            bank_rad=_readonly(bank_arr),
            width_left_m=_readonly(np.maximum(wl, 0.0)),
            width_right_m=_readonly(np.maximum(wr, 0.0)),
            closed=bool(closed),
            length_m=float(length),
            metadata=dict(metadata or {}),
        )
        track._cache["xy"] = cxy
        return track

    @classmethod
    def from_centreline(
        cls,
        name: str,
        x: ArrayLike,
        y: ArrayLike,
        width_left: ArrayLike | float,
        width_right: ArrayLike | float,
        *,
        z: ArrayLike | None = None,
        bank: ArrayLike | None = None,
        closed: bool = True,
        ds: float = 1.0,
        smooth_m: float | None = None,
        smooth_z_m: float = SMOOTH_Z_M,
        smooth_width_m: float = SMOOTH_WIDTH_M,
        smooth_bank_m: float = SMOOTH_BANK_M,
        min_step_m: float | None = None,
        metadata: Mapping[str, Any] | None = None,
        source: str | Path | None = None,
    ) -> Track:
        """Build a track from raw centreline points (noisy, unevenly spaced, duplicates OK).

        ``smooth_m`` is the Gaussian sigma (metres) applied to x, y after a first uniform
        resampling; ``None`` picks ``max(3 m, 0.6 x median raw spacing)`` (enough to remove the
        chord kinks of 5 m-spaced data), ``0`` disables smoothing. ``smooth_z_m``,
        ``smooth_width_m``, ``smooth_bank_m`` are the sigmas for elevation, widths and bank.
        Raw points closer than ``min_step_m`` (default ``0.2 ds``) to the previous kept one are
        dropped, and for a closed lap a tail running back over the start is cut.
        """
        src = str(source) if source is not None else name
        if ds <= 0.0 or not math.isfinite(ds):
            raise TrackError(f"grid step ds must be positive, got {ds}", source=src)
        x = np.asarray(x, dtype=float).ravel()
        n = len(x)
        y = _as_1d("y_m", y, n, src)
        x = _as_1d("x_m", x, n, src)
        wl = _as_1d("width_left_m", width_left, n, src)
        wr = _as_1d("width_right_m", width_right, n, src)
        z_arr = _as_1d("z_m", z, n, src)
        b_arr = _as_1d("bank_rad", bank, n, src)
        if np.any(wl < 0) or np.any(wr < 0):
            raise TrackError("track widths must be >= 0", source=src)
        min_pts = 4 if closed else 2
        if n < min_pts:
            raise TrackError(f"needs at least {min_pts} centreline points, got {n}", source=src)
        xy = np.column_stack([x, y])
        min_step = 0.2 * ds if min_step_m is None else float(min_step_m)
        keep = geo.clean_indices(xy, closed=closed, min_step=max(min_step, 1e-9))
        if len(keep) < min_pts:
            raise TrackError(
                f"only {len(keep)} distinct centreline points after removing duplicates "
                f"(need {min_pts})",
                source=src,
            )
        xy = xy[keep]
        wl, wr, z_arr, b_arr = wl[keep], wr[keep], z_arr[keep], b_arr[keep]
        raw_step = np.hypot(*np.diff(xy, axis=0).T)
        if smooth_m is None:
            smooth_m = max(3.0, 0.6 * float(np.median(raw_step)))

        # 1. uniform (chord) resampling, 2. periodic Gaussian pre-smoothing,
        # 3. interpolating spline resampled uniformly in its true arc length.
        if smooth_m > 0:
            step0 = min(ds, 0.5 * smooth_m)
            pts = geo.resample_spline(xy, closed, step0)
            pts = geo.smooth(pts, smooth_m / step0, closed, twice=True)
        else:
            pts = xy
        grid, length = geo.arclength_resample(pts, closed, ds)
        if length <= 0.0 or len(grid) < min_pts:
            raise TrackError("centreline has zero length", source=src)

        # Scalars: attach raw values to their s on the new centreline, then smooth.
        base = cls.from_grid(name, grid[:, 0], grid[:, 1], length=length, closed=closed)
        s_raw, _, _ = base.project(xy[:, 0], xy[:, 1])
        s_grid = base.s_m
        step = length / (len(grid) if closed else len(grid) - 1)

        def to_grid(values: FloatArray, sigma_m: float) -> FloatArray:
            if np.all(values == values[0]):
                return np.full(len(s_grid), values[0])
            v = geo.interp_on_grid(s_raw, values, s_grid, closed, length)
            return geo.smooth(v, sigma_m / step, closed)

        meta = dict(metadata or {})
        meta.setdefault("smooth_m", float(smooth_m))
        return cls.from_grid(
            name,
            grid[:, 0],
            grid[:, 1],
            length=length,
            closed=closed,
            z=to_grid(z_arr, smooth_z_m),
            bank=to_grid(b_arr, smooth_bank_m),
            width_left=to_grid(wl, smooth_width_m),
            width_right=to_grid(wr, smooth_width_m),
            metadata=meta,
        )

    @classmethod
    def from_bounds(
        cls,
        name: str,
        left: ArrayLike,
        right: ArrayLike,
        *,
        closed: bool = True,
        ds: float = 1.0,
        smooth_m: float | None = None,
        smooth_z_m: float = SMOOTH_Z_M,
        smooth_width_m: float = SMOOTH_WIDTH_M,
        smooth_bank_m: float = SMOOTH_BANK_M,
        iterations: int = 2,
        metadata: Mapping[str, Any] | None = None,
        source: str | Path | None = None,
    ) -> Track:
        """Build a track from left/right boundary polylines, ``(N, 2)`` or ``(N, 3)`` (x, y, z).

        The two boundaries need not be sampled row by row together. The centreline starts as
        the midpoints of row pairs (if the rows pair up) or of nearest-neighbour pairs, and is
        then moved, ``iterations`` times, to the middle of the two boundaries measured along
        its own normals. Widths are the perpendicular distances to each boundary; ``z`` is the
        mean boundary height; the bank is ``sin(psi) = (z_left - z_right) / |p_left - p_right|``
        (right edge lower gives ``psi > 0``).
        """
        from scipy.spatial import cKDTree

        src = str(source) if source is not None else name
        L = _bound_array("left", left, src)
        R = _bound_array("right", right, src)
        min_step = 0.2 * ds
        kl = geo.clean_indices(L[:, :2], closed=closed, min_step=min_step)
        kr = geo.clean_indices(R[:, :2], closed=closed, min_step=min_step)
        if min(len(kl), len(kr)) < 4:
            raise TrackError("boundaries have fewer than 4 distinct points", source=src)
        paired = len(L) == len(R)
        if paired:
            wpair = np.hypot(*(L[:, :2] - R[:, :2]).T)
            paired = bool(np.max(wpair) < 3.0 * np.median(wpair) + 1.0)
        if paired:
            k = geo.clean_indices(0.5 * (L[:, :2] + R[:, :2]), closed=closed, min_step=min_step)
            mid = 0.5 * (L[k, :2] + R[k, :2])
        else:
            L2, R2 = L[kl], R[kr]
            _, j = cKDTree(R2[:, :2]).query(L2[:, :2])
            mid = 0.5 * (L2[:, :2] + R2[j, :2])
        L, R = L[kl], R[kr]
        centre = cls.from_centreline(
            name,
            mid[:, 0],
            mid[:, 1],
            0.0,
            0.0,
            closed=closed,
            ds=ds,
            smooth_m=smooth_m,
            source=src,
        )
        step = centre.length_m / (len(centre.s_m) if closed else len(centre.s_m) - 1)
        for it in range(iterations + 1):
            sl, el, _ = centre.project(L[:, 0], L[:, 1], sequential=True)
            sr, er, _ = centre.project(R[:, 0], R[:, 1], sequential=True)
            s_grid = centre.s_m
            length = centre.length_m
            e_l = geo.smooth(
                geo.interp_on_grid(sl, el, s_grid, closed, length), smooth_width_m / step, closed
            )
            e_r = geo.smooth(
                geo.interp_on_grid(sr, er, s_grid, closed, length), smooth_width_m / step, closed
            )
            if it == iterations:
                break
            off = 0.5 * (e_l + e_r)
            cx, cy = centre.to_xy(s_grid, off)
            centre = cls.from_centreline(
                name, cx, cy, 0.0, 0.0, closed=closed, ds=ds, smooth_m=1.0, source=src
            )
        w_left = np.maximum(e_l, 0.0)
        w_right = np.maximum(-e_r, 0.0)
        if np.any(e_l <= 0.0) or np.any(e_r >= 0.0):
            raise TrackError(
                "left/right boundaries cross the derived centreline (swapped left/right "
                "columns, or boundaries that do not follow each other)",
                source=src,
            )
        z_l = geo.interp_on_grid(sl, L[:, 2], s_grid, closed, length)
        z_r = geo.interp_on_grid(sr, R[:, 2], s_grid, closed, length)
        z_l = geo.smooth(z_l, smooth_bank_m / step, closed)
        z_r = geo.smooth(z_r, smooth_bank_m / step, closed)
        dz = z_l - z_r
        bank = np.arcsin(np.clip(dz / np.hypot(w_left + w_right, dz), -1.0, 1.0))
        z = geo.smooth(0.5 * (z_l + z_r), smooth_z_m / step, closed)
        meta = dict(metadata or {})
        meta.setdefault("smooth_m", centre.metadata.get("smooth_m"))
        return cls.from_grid(
            name,
            centre.x_m,
            centre.y_m,
            length=centre.length_m,
            closed=closed,
            z=z,
            bank=bank,
            width_left=w_left,
            width_right=w_right,
            metadata=meta,
        )

    # ------------------------------------------------------------------ basic properties
    @property
    def ds_m(self) -> float:
        """Grid step (uniform)."""
        n = len(self.s_m)
        return self.length_m / (n if self.closed else n - 1)

    @property
    def n_points(self) -> int:
        return len(self.s_m)

    @property
    def source(self) -> str | None:
        v = self.metadata.get("source")
        return None if v is None else str(v)

    def __repr__(self) -> str:
        return (
            f"Track({self.name!r}, length_m={self.length_m:.1f}, closed={self.closed}, "
            f"n_points={self.n_points})"
        )

    def _repr_pretty_(self, p: Any, cycle: bool) -> None:  # IPython / hypothesis printers
        p.text(repr(self))

    # ------------------------------------------------------------------ interpolation
    def _xy_spline(self) -> CubicSpline:
        cs = self._cache.get("xy")
        if cs is None:
            cs = geo.spline(
                self.s_m, np.column_stack([self.x_m, self.y_m]), self.closed, self.length_m
            )
            self._cache["xy"] = cs
        return cs

    def _turn(self) -> float:
        """Heading gained over one lap (2 pi x winding number) for a closed track."""
        if not self.closed:
            return 0.0
        total = float(self.heading_rad[-1] - self.heading_rad[0]) + float(
            geo.wrap_angle(self.heading_rad[0] - self.heading_rad[-1])
        )
        return 2.0 * math.pi * round(total / (2.0 * math.pi))

    def _spline(self, name: str) -> CubicSpline:
        key = f"f:{name}"
        cs = self._cache.get(key)
        if cs is None:
            values = np.asarray(getattr(self, name), dtype=float)
            if name == "heading_rad":
                values = values - self._turn() * self.s_m / self.length_m
            cs = geo.spline(self.s_m, values, self.closed, self.length_m)
            self._cache[key] = cs
        return cs

    def wrap_s(self, s: ArrayLike) -> FloatArray:
        """``s`` modulo the lap length (closed) or clipped to ``[0, length]`` (open)."""
        s = np.asarray(s, dtype=float)
        if self.closed:
            w = np.mod(s, self.length_m)
            return np.where(w >= self.length_m, 0.0, w)  # mod(-1e-17, L) rounds to L
        return np.clip(s, 0.0, self.length_m)

    def interp(self, field_name: str, s: ArrayLike) -> FloatArray:
        """Value of one field at arc length(s) ``s`` (vectorised; periodic for a closed lap).

        ``heading_rad`` stays unwrapped: it keeps increasing by the lap's total turn each lap.
        """
        name = _field_name(field_name)
        s_in = np.asarray(s, dtype=float)
        sw = self.wrap_s(s_in)
        out = self._spline(name)(sw)
        if name == "heading_rad" and self.closed:
            out = out + self._turn() * s_in / self.length_m
        return out

    def at(self, s: ArrayLike, *fields: str) -> FloatArray | tuple[FloatArray, ...]:
        """``at(s, 'curvature_1pm', 'grade_rad')`` -> tuple of arrays (one array if one field)."""
        if not fields:
            fields = FIELDS
        out = tuple(self.interp(f, s) for f in fields)
        return out[0] if len(out) == 1 else out

    def casadi_interpolant(self, field_name: str, method: str = "bspline"):
        """A ``casadi.Function`` ``f(s)`` of one scalar (periodic for a closed lap).

        Built on the grid padded by one period on each side, so the spline is smooth across
        the start/finish line; the argument is wrapped with ``s - L floor(s / L)``. For
        ``heading_rad`` the lap's turn is added back so the result stays unwrapped.
        """
        import casadi as ca

        name = _field_name(field_name)
        key = f"ca:{name}:{method}"
        fn = self._cache.get(key)
        if fn is not None:
            return fn
        values = np.asarray(getattr(self, name), dtype=float)
        L = self.length_m
        s_sym = ca.MX.sym("s")
        if self.closed:
            turn = self._turn() if name == "heading_rad" else 0.0
            base = values - turn * self.s_m / L if turn else values
            grid = np.concatenate([self.s_m - L, self.s_m, self.s_m + L, [2.0 * L]])
            vals = np.concatenate([base, base, base, base[:1]])
            interp = ca.interpolant(f"{self.name}_{name}_grid", method, [grid], vals)
            sw = s_sym - L * ca.floor(s_sym / L)
            expr = interp(sw)
            if turn:
                expr = expr + turn * s_sym / L
        else:
            interp = ca.interpolant(f"{self.name}_{name}_grid", method, [self.s_m], values)
            expr = interp(ca.fmin(ca.fmax(s_sym, 0.0), L))
        fn = ca.Function(f"{self.name}_{name}", [s_sym], [expr], ["s"], [name])
        self._cache[key] = fn
        return fn

    # ------------------------------------------------------------------ geometry
    def normal(self, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Unit normal to the left of the centreline at ``s``."""
        d = self._xy_spline()(self.wrap_s(s), 1)
        speed = np.hypot(d[..., 0], d[..., 1])
        return -d[..., 1] / speed, d[..., 0] / speed

    def to_xy(self, s: ArrayLike, e: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray]:
        """Position of the point at lateral offset ``e`` (positive left) from ``c(s)``."""
        sw = self.wrap_s(s)
        c = self._xy_spline()(sw)
        nx, ny = self.normal(sw)
        e = np.asarray(e, dtype=float)
        return c[..., 0] + e * nx, c[..., 1] + e * ny

    def _projector(self) -> CentrelineProjector:
        pr = self._cache.get("projector")
        if pr is None:
            pr = CentrelineProjector(self._xy_spline(), self.length_m, self.closed, self.ds_m)
            self._cache["projector"] = pr
        return pr

    def project(
        self,
        x: ArrayLike,
        y: ArrayLike,
        heading_rad: ArrayLike | None = None,
        *,
        sequential: bool = False,
        max_jump_m: float = 25.0,
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """Project positions onto the centreline: ``(s, e, dphi)``.

        ``s`` in ``[0, length)`` for a closed lap (a point just before the line gets
        ``s ~ length``), ``e`` positive left, ``dphi = heading - phi_ref(s)`` wrapped to
        (-pi, pi] (``None`` without ``heading_rad``). With ``sequential=True`` the samples are
        a time series: a sample whose nearest point jumps more than ``max_jump_m`` along the
        track from the previous sample is re-projected near the previous ``s`` instead (keeps
        ``s`` continuous past hairpins and parallel straights; lap crossings are fine).
        """
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        shape = np.broadcast(x, y).shape
        p = np.column_stack([np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel()])
        if not np.all(np.isfinite(p)):
            raise TrackError("project(): positions contain NaN/inf", source=self.name)
        s, e = self._projector().project(p, sequential=sequential, max_jump_m=max_jump_m)
        s = s.reshape(shape)
        e = e.reshape(shape)
        if heading_rad is None:
            return s, e, None
        dphi = geo.wrap_angle(np.asarray(heading_rad, dtype=float) - self.interp("heading_rad", s))
        return s, e, dphi

    # ------------------------------------------------------------------ reporting / IO
    def summary(self) -> dict[str, Any]:
        """Key numbers, SI units."""
        kmax = float(np.max(np.abs(self.curvature_1pm)))
        width = self.width_left_m + self.width_right_m
        return {
            "name": self.name,
            "length_m": float(self.length_m),
            "closed": self.closed,
            "ds_m": float(self.ds_m),
            "n_points": self.n_points,
            "min_radius_m": math.inf if kmax == 0 else 1.0 / kmax,
            "max_curvature_1pm": kmax,
            "elevation_min_m": float(np.min(self.z_m)),
            "elevation_max_m": float(np.max(self.z_m)),
            "elevation_range_m": float(np.ptp(self.z_m)),
            "max_grade_rad": float(np.max(np.abs(self.grade_rad))),
            "max_abs_bank_rad": float(np.max(np.abs(self.bank_rad))),
            "width_min_m": float(np.min(width)),
            "width_max_m": float(np.max(width)),
            "mean_width_m": float(np.mean(width)),
            "source": self.source,
        }

    def to_dataframe(self):
        """A pandas DataFrame with ``s_m`` and one column per array."""
        import pandas as pd

        data = {"s_m": np.array(self.s_m)}
        for f in FIELDS:
            data[f] = np.array(getattr(self, f))
        return pd.DataFrame(data)

    def save_csv(self, path: str | Path, *, force: bool = False) -> Path:
        """Write the native lapkit CSV (``# key=value`` metadata, then the grid centreline).

        The file records ``smooth_*=0`` so that loading it rebuilds the same track.
        """
        from lapkit.track.loaders import write_native_csv

        return write_native_csv(self, path, force=force)


def _bound_array(side: str, values: ArrayLike, source: str) -> FloatArray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 2 or arr.shape[1] not in (2, 3):
        raise TrackError(f"{side} boundary must be an (N, 2) or (N, 3) array", source=source)
    if arr.shape[1] == 2:
        arr = np.column_stack([arr, np.zeros(len(arr))])
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0])
        raise TrackError(f"{side} boundary has a NaN/inf value (row {bad})", source=source)
    return arr
