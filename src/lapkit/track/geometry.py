"""Geometry helpers for building tracks: cleaning, resampling, smoothing, curvature, grade.

Everything here works on plain numpy arrays; :class:`lapkit.track.Track` glues it together.
See docs/model.md section 2 for the reasoning (why an interpolating spline through
Gaussian-pre-smoothed points, and not a FITPACK smoothing spline).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d

FloatArray = NDArray[np.float64]

#: Gauss-Legendre nodes/weights on [0, 1] for the arc-length quadrature of each spline piece.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W


def wrap_angle(a: FloatArray | float) -> FloatArray:
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


def clean_indices(xy: FloatArray, *, closed: bool, min_step: float) -> NDArray[np.intp]:
    """Indices of the points to keep from a raw polyline.

    Drops exact repeats of an earlier point, then every point closer than ``min_step``
    (horizontal distance) to the previously kept one (this removes duplicated rows and
    sub-centimetre GPS jitter that would otherwise make the polyline double back), and for a
    closed lap drops the tail that runs back over the start
    (the first point, or a point that is the first one repeated).
    """
    # exact repeats of an earlier point (duplicated rows, a trace going back over itself)
    _, first = np.unique(xy, axis=0, return_index=True)
    order = np.sort(first)
    keep = [int(order[0])]
    last = xy[order[0]]
    for i in order[1:]:
        p = xy[i]
        if (p[0] - last[0]) ** 2 + (p[1] - last[1]) ** 2 >= min_step * min_step:
            keep.append(int(i))
            last = p
    idx = np.asarray(keep, dtype=np.intp)
    if closed and len(idx) > 3:
        idx = idx[: _closing_cut(xy[idx], min_step)]
    return idx


def _closing_cut(xy: FloatArray, min_step: float) -> int:
    """Number of leading points forming one lap (the tail passing over the start is cut)."""
    n = len(xy)
    p0 = xy[0]
    step = np.hypot(*np.diff(xy, axis=0).T)
    tol = max(2.0, 3.0 * float(np.median(step)))
    t0 = xy[min(1, n - 1)] - p0
    cum = np.concatenate([[0.0], np.cumsum(step)])
    half = int(np.searchsorted(cum, 0.5 * cum[-1]))
    a = xy[half:-1]
    b = xy[half + 1 :]
    d = b - a
    L2 = np.maximum(np.sum(d * d, axis=1), 1e-300)
    t = np.sum((p0 - a) * d, axis=1) / L2
    foot = a + t[:, None] * d
    dist = np.hypot(*(p0 - foot).T)
    ok = (t >= 0.0) & (t <= 1.0 + 1e-9) & (dist < tol) & (d @ t0 > 0.0)
    # the last point repeating the first is also a closure
    if np.hypot(*(xy[-1] - p0)) < min_step:
        return n - 1
    if not np.any(ok):
        return n
    j = int(np.flatnonzero(ok)[0])
    # keep points up to and including segment start a[j] (index half + j)
    return half + j + 1


def chord_param(xy: FloatArray, closed: bool) -> tuple[FloatArray, float]:
    """Cumulative chord length at each point and the total (including the closing chord)."""
    step = np.hypot(*np.diff(xy, axis=0).T)
    t = np.concatenate([[0.0], np.cumsum(step)])
    total = t[-1] + (float(np.hypot(*(xy[0] - xy[-1]))) if closed else 0.0)
    return t, float(total)


def resample_linear(xy: FloatArray, closed: bool, step: float) -> tuple[FloatArray, float]:
    """Piecewise-linear resampling at (almost) uniform chord spacing; returns (points, length)."""
    t, total = chord_param(xy, closed)
    if closed:
        tt = np.concatenate([t, [total]])
        pts = np.vstack([xy, xy[:1]])
        n = max(round(total / step), 8)
        tn = np.linspace(0.0, total, n, endpoint=False)
    else:
        tt, pts = t, xy
        n = max(round(total / step), 3)
        tn = np.linspace(0.0, total, n + 1)
    out = np.column_stack([np.interp(tn, tt, pts[:, k]) for k in range(xy.shape[1])])
    return out, total


def smooth(
    values: FloatArray, sigma_samples: float, closed: bool, *, twice: bool = False
) -> FloatArray:
    """Gaussian filter along the first axis: periodic (``wrap``) for a lap; for an open track
    the ends are padded by point reflection (linear trends are preserved).

    ``twice=True`` applies Tukey's "twicing", ``2 G v - G G v``: a sharper low-pass whose
    response to a slowly varying signal is ``1 - (1 - g)^2`` instead of ``g``. On a circle of
    radius R a plain Gaussian of sigma ``σ`` shrinks the radius by ``1 - exp(-σ²/2R²)``
    (0.8 % at R = 15 m, σ = 2 m); twicing makes that error squared (~1e-4 %).
    """
    v = np.asarray(values, dtype=float)
    if sigma_samples <= 0.0 or len(v) < 2:
        return np.array(v, copy=True)
    if closed:

        def filt(a: FloatArray) -> FloatArray:
            return gaussian_filter1d(a, sigma_samples, axis=0, mode="wrap", truncate=4.0)
    else:
        # Open ends: pad by point reflection (2 v[0] - v[k]) so that straight lines and
        # constant slopes run through the ends unchanged (plain 'nearest' padding would
        # flatten a ramp near the ends), then 'nearest' beyond the padding.
        pad = min(int(4.0 * sigma_samples) + 1, len(v) - 1)

        def filt(a: FloatArray) -> FloatArray:
            head = 2.0 * a[:1] - a[pad:0:-1]
            tail = 2.0 * a[-1:] - a[-2 : -pad - 2 : -1]
            ap = np.concatenate([head, a, tail], axis=0)
            out = gaussian_filter1d(ap, sigma_samples, axis=0, mode="nearest", truncate=4.0)
            return out[pad : pad + len(a)]

    g = filt(v)
    if not twice:
        return g
    return g + filt(v - g)


def resample_spline(xy: FloatArray, closed: bool, step: float) -> FloatArray:
    """Resample at (almost) uniform chord spacing along an interpolating cubic spline through
    the points, parameterised by chord length (smooth across uneven gaps, unlike linear)."""
    t, total = chord_param(xy, closed)
    cs = spline(t, xy, closed, total)
    return cs(uniform_grid(total, step, closed, min_open_intervals=3))


def uniform_grid(total: float, step: float, closed: bool, *,
                 min_open_intervals: int = 2) -> FloatArray:
    """Points ``0 … total`` at (almost) ``step`` spacing: a closed lap without the repeat at
    ``total`` (at least 8 points), an open line with both ends."""
    if closed:
        return np.linspace(0.0, total, max(round(total / step), 8), endpoint=False)
    return np.linspace(0.0, total, max(round(total / step), min_open_intervals) + 1)


def spline(s: FloatArray, values: FloatArray, closed: bool, period: float) -> CubicSpline:
    """Interpolating cubic spline: periodic through ``s`` in [0, period) or not-a-knot if open."""
    if closed:
        ss = np.concatenate([s, [period]])
        vv = np.concatenate([values, values[:1]], axis=0)
        return CubicSpline(ss, vv, bc_type="periodic")
    return CubicSpline(s, values, bc_type="not-a-knot")


def spline_arclength(
    cs: CubicSpline, t_knots: FloatArray, refine: int = 8
) -> tuple[FloatArray, FloatArray]:
    """Fine parameter samples and the spline's arc length at them (Gauss-Legendre per piece).

    Returns ``(t_fine, s_fine)`` with ``refine`` sub-intervals per knot interval.
    """
    sub = np.linspace(0.0, 1.0, refine + 1)[:-1]
    h = np.diff(t_knots)
    t_fine = (t_knots[:-1, None] + h[:, None] * sub[None, :]).ravel()
    t_fine = np.concatenate([t_fine, t_knots[-1:]])
    a = t_fine[:-1]
    b = t_fine[1:]
    q = a[:, None] + (b - a)[:, None] * _GL_X[None, :]
    d = cs(q.ravel(), 1).reshape((*q.shape, -1))
    speed = np.sqrt(np.sum(d * d, axis=-1))
    seg = (b - a) * (speed @ _GL_W)
    return t_fine, np.concatenate([[0.0], np.cumsum(seg)])


def arclength_resample(
    xy: FloatArray, closed: bool, ds: float, iterations: int = 3
) -> tuple[FloatArray, float]:
    """Points uniformly spaced in the true arc length of an interpolating spline through ``xy``.

    Each iteration fits a spline parameterised by the current knots' chord length, measures its
    arc length by quadrature, and resamples at uniform arc length; after two or three
    iterations the knots are uniform in arc length of the spline through them and the
    parameter equals arc length to ~1e-6 relative.

    Returns ``(points, length)``; for a closed lap the points exclude the repeat at ``length``.
    """
    pts = np.asarray(xy, dtype=float)
    length = 0.0
    for _ in range(iterations):
        t, total = chord_param(pts, closed)
        if closed:
            cs = spline(t, pts, True, total)
            knots = np.concatenate([t, [total]])
        else:
            cs = spline(t, pts, False, total)
            knots = t
        t_fine, s_fine = spline_arclength(cs, knots)
        length = float(s_fine[-1])
        s_new = uniform_grid(length, ds, closed)
        t_new = np.interp(s_new, s_fine, t_fine)
        pts = cs(t_new)
    return pts, length


def curvature_heading(cx: CubicSpline, s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Curvature (x'y''-y'x'')/(x'^2+y'^2)^1.5 and unwrapped heading of a 2-D spline at ``s``."""
    d1 = cx(s, 1)
    d2 = cx(s, 2)
    num = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    den = np.power(d1[:, 0] ** 2 + d1[:, 1] ** 2, 1.5)
    heading = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
    return num / den, heading


def grade_from_z(
    s: FloatArray, z: FloatArray, closed: bool, length: float
) -> tuple[FloatArray, FloatArray]:
    """Grade ``theta`` (positive downhill) and ``dtheta/ds`` from elevation on the s grid.

    ``s`` is the horizontal arc length, so the road pitch is ``theta = -atan(dz/ds)``, i.e.
    ``sin(theta) = -dz/dl`` with ``l`` the distance along the (inclined) road.
    """
    cz = spline(s, z, closed, length)
    dz = cz(s, 1)
    ddz = cz(s, 2)
    theta = -np.arctan(dz)
    dtheta = -ddz / (1.0 + dz * dz)
    return theta, dtheta


def interp_on_grid(
    s_src: FloatArray, v_src: FloatArray, s_dst: FloatArray, closed: bool, length: float
) -> FloatArray:
    """Linear interpolation of scattered samples ``v_src(s_src)`` onto ``s_dst`` (periodic)."""
    order = np.argsort(s_src, kind="stable")
    ss = np.asarray(s_src, dtype=float)[order]
    vv = np.asarray(v_src, dtype=float)[order]
    if closed:
        return np.interp(s_dst, ss, vv, period=length)
    return np.interp(s_dst, ss, vv)
