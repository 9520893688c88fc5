"""Build the Thunderhill Raceway West centreline from three RTK-GPS KML traces.

Inputs (``kml_dir``): ``center_rtk.kml`` (one lap, driven racing line, 76 m gap at the
start/finish), ``inside_rtk.kml`` and ``outside_rtk.kml`` (several passes hugging the two track
edges, including pit-lane and paddock driving). Output: a closed centreline in lapkit's native
CSV format (see :func:`write_native_csv`), built deterministically by ``commands/build-tracks``.

The method, every constant and the measured figures are explained in docs/thunderhill_west.md.
In short:

1. All traces are converted to ENU metres about a fixed origin (the first centre-trace point,
   rounded to 1e-6 deg); each trace is split where consecutive points are > ``JUMP_M`` apart.
2. A closed *reference line* is made from the centre trace, its start/finish gap bridged along
   the outside trace (shifted so that it meets both ends of the centre trace), pre-smoothed
   with a periodic Gaussian and resampled with a periodic interpolating spline.
3. Trace points are kept if they are within ``GATE_M`` of the reference line, within
   ``MAX_HEADING_DEG`` of its heading and part of a run of at least ``MIN_RUN_M`` (this drops
   the pit lane, the pit exit road and the paddock).
4. Edges: the lateral envelope of all kept points (max to the left, min to the right) plus
   ``MARGIN_M`` for the car's half-width; where the envelope is narrower than
   ``NOMINAL_WIDTH_M`` (traces coinciding, or nobody hugged that edge) it is widened
   symmetrically to the nominal width; then smoothed along ``s``.
5. The centreline is moved to the midline of the edges (``MIDLINE_ITERATIONS`` fixed
   iterations) and the widths are re-derived about it.
6. ``z``: each kept pass is de-quantised (control points where the 1 m altitude steps change,
   and at the middle of crests/dips), passes are averaged per station and smoothed with a
   periodic Gaussian, so the lap closes in ``z``; bank is 0 (1 m steps cannot resolve it).
"""

from __future__ import annotations

import argparse
import itertools
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d, maximum_filter1d, minimum_filter1d
from scipy.spatial import cKDTree

from lapkit.errors import LapkitError, TrackError
from lapkit.fileio import atomic_path
from lapkit.track.geodesy import geodetic_to_enu
from lapkit.track.kml import read_kml_linestrings

FloatArray = NDArray[np.float64]

NAME = "thunderhill_west"
KML_FILES = {"center": "center_rtk.kml", "inside": "inside_rtk.kml", "outside": "outside_rtk.kml"}

#: Local ENU origin: the first point of center_rtk.kml rounded to 1e-6 deg (and its altitude).
ORIGIN_LAT_DEG = 39.535623
ORIGIN_LON_DEG = -122.338478
ORIGIN_ALT_M = 88.0

#: Output point spacing (the exact spacing is length / round(length / SPACING_M)).
SPACING_M = 2.0
#: A trace is split into segments where consecutive points are further apart (GPS dropouts).
JUMP_M = 10.0
#: Trace points further than this from the reference line are not on the lap (pit lane: 12 m).
GATE_M = 10.5
#: ... nor are points whose heading differs by more than this from the reference line's.
MAX_HEADING_DEG = 30.0
#: ... nor short runs of points that pass the two tests above (pit-lane merges, crossings).
MIN_RUN_M = 100.0
#: Distance from a driven line hugging an edge to the physical edge (car half-width).
MARGIN_M = 1.0
#: Nominal total track width, used where the traces do not span the track.
NOMINAL_WIDTH_M = 10.5
NOMINAL_WIDTH_SOURCE = (
    "no published width found; 10.5 m = median total width measured from these traces where"
    " the inside and outside traces both hug an edge (spread 8.3 m + 2 x 1.0 m margin = 10.3 m;"
    " 5-95 % 9.5-10.9 m) rounded to 0.5 m; cf. Thunderhill East 3D bounds"
    " (tbalch-tri/online_3D_racing_line_planning) median 9.3 m"
)
#: Periodic Gaussian pre-smoothing of the reference line, sigma in metres of arc length.
XY_SIGMA_M = 3.0
#: Width envelope: running max/min over +- this many metres, then a Gaussian of WIDTH_SIGMA_M.
WIDTH_ENVELOPE_M = 8.0
WIDTH_SIGMA_M = 8.0
#: Periodic Gaussian smoothing of z, sigma in metres (altitudes are quantised to 1 m).
Z_SIGMA_M = 10.0
#: Number of midline iterations (fixed, so the build is deterministic).
MIDLINE_ITERATIONS = 5

SOURCE = (
    "teamsoulless/thunderhill (GitHub) track-kml/ center_rtk.kml inside_rtk.kml outside_rtk.kml,"
    " RTK GPS recorded 2016-05-28, originally data.selfracingcars.com"
)
LICENCE = "no licence file; geographic facts"
CSV_HEADER = "x_m,y_m,z_m,w_tr_right_m,w_tr_left_m,banking_rad"


@dataclass
class CentrelineData:
    """A closed centreline: one row per point, in driving direction, first point not repeated.

    ``width_left``/``width_right`` are the distances (>= 0) from the centreline to the left/right
    edge (left = positive ``e``, docs/model.md section 1); ``bank`` in rad; ENU metres about the
    origin given in ``metadata``. ``diagnostics`` holds measured figures and intermediate arrays
    for the docs and tests; it is not written to the CSV.
    """

    x: FloatArray
    y: FloatArray
    z: FloatArray
    width_left: FloatArray
    width_right: FloatArray
    bank: FloatArray
    metadata: dict[str, str]
    diagnostics: dict[str, object] = field(default_factory=dict, repr=False)

    @property
    def length_m(self) -> float:
        """Length of the closed polygon through the points."""
        return float(
            np.sum(np.hypot(np.diff(self.x, append=self.x[0]), np.diff(self.y, append=self.y[0])))
        )


# ---------------------------------------------------------------------------------------------
# Geometry helpers (closed curves sampled at uniform arc length)
# ---------------------------------------------------------------------------------------------


def _closed_arclength(P: FloatArray) -> FloatArray:
    """Cumulative arc length of a closed polygon, length N+1 (last entry = total length)."""
    d = np.hypot(*np.diff(np.vstack([P, P[:1]]), axis=0).T)
    return np.concatenate([[0.0], np.cumsum(d)])


def _resample_closed_linear(P: FloatArray, step: float) -> FloatArray:
    """Resample a closed polygon at (nearly) uniform arc length by linear interpolation."""
    s = _closed_arclength(P)
    n = round(s[-1] / step)
    t = np.arange(n) * (s[-1] / n)
    Q = np.vstack([P, P[:1]])
    return np.column_stack([np.interp(t, s, Q[:, 0]), np.interp(t, s, Q[:, 1])])


def _smooth_closed(P: FloatArray, sigma_m: float, spacing: float, s0: float = 0.0) -> FloatArray:
    """Periodic Gaussian pre-smoothing + periodic interpolating spline, uniform output spacing.

    With ``sigma_m > 0`` the curve is first resampled linearly at 0.5 m and smoothed with a
    wrap-mode Gaussian of ``sigma_m``; then a periodic cubic spline through the points
    (parameterised by their own arc length) is sampled at ``round(L/spacing)`` uniform
    stations starting at arc length ``s0`` of the smoothed curve.
    """
    if sigma_m > 0:
        fine = 0.5
        Q = _resample_closed_linear(P, fine)
        Q = gaussian_filter1d(Q, sigma_m / fine, axis=0, mode="wrap")
    else:
        # No linear resampling here: a spline through points placed on a polygon's chords
        # would concentrate the curvature at the polygon's vertices.
        Q = np.asarray(P, dtype=float)
    s = _closed_arclength(Q)
    spline = CubicSpline(s, np.vstack([Q, Q[:1]]), bc_type="periodic", axis=0)
    # One refinement: arc length of the spline itself (the chord length underestimates it).
    tt = np.linspace(0.0, s[-1], 8 * Q.shape[0] + 1)
    pts = spline(tt)
    sl = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    length = sl[-1]
    n = round(length / spacing)
    target = (s0 + np.arange(n) * (length / n)) % length
    return spline(np.interp(target, sl, tt))


def _tangents_closed(P: FloatArray) -> FloatArray:
    """Unit tangents of a closed, uniformly sampled curve (central differences)."""
    T = np.roll(P, -1, axis=0) - np.roll(P, 1, axis=0)
    return T / np.linalg.norm(T, axis=1)[:, None]


def _left_normals(T: FloatArray) -> FloatArray:
    return np.column_stack([-T[:, 1], T[:, 0]])


def project_closed(C: FloatArray, Q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Project points ``Q`` onto the closed polyline ``C``.

    Returns ``(s, e, heading)``: arc length of the foot point (in ``[0, L)``), signed lateral
    offset (positive to the left of the direction of ``C``) and the heading (rad) of the segment.
    """
    n = C.shape[0]
    s_c = _closed_arclength(C)
    tree = cKDTree(C)
    _, i = tree.query(Q)
    best_d = np.full(Q.shape[0], np.inf)
    best_s = np.zeros(Q.shape[0])
    best_e = np.zeros(Q.shape[0])
    best_h = np.zeros(Q.shape[0])
    for a in ((i - 1) % n, i):
        b = (a + 1) % n
        A, B = C[a], C[b]
        AB = B - A
        L = np.linalg.norm(AB, axis=1)
        u = AB / L[:, None]
        AQ = Q - A
        t = np.clip(np.einsum("ij,ij->i", AQ, u), 0.0, L)
        foot = A + u * t[:, None]
        d = np.linalg.norm(Q - foot, axis=1)
        better = d < best_d
        best_d = np.where(better, d, best_d)
        best_s = np.where(better, s_c[a] + t, best_s)
        best_e = np.where(better, u[:, 0] * AQ[:, 1] - u[:, 1] * AQ[:, 0], best_e)
        best_h = np.where(better, np.arctan2(u[:, 1], u[:, 0]), best_h)
    return best_s % s_c[-1], best_e, best_h


# ---------------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------------


@dataclass
class Trace:
    """One KML trace in ENU metres, split into segments at GPS dropouts."""

    name: str
    xyz: FloatArray  # (n, 3)
    segment: NDArray[np.int64]  # segment id per point

    def segments(self) -> list[NDArray[np.int64]]:
        return [np.flatnonzero(self.segment == k) for k in np.unique(self.segment)]


def load_traces(kml_dir: str | Path) -> dict[str, Trace]:
    """Read the three KML traces and convert them to ENU about the fixed origin."""
    kml_dir = Path(kml_dir)
    if not kml_dir.is_dir():
        raise TrackError("KML directory not found", source=kml_dir)
    traces: dict[str, Trace] = {}
    for key, fname in KML_FILES.items():
        xyz_parts = []
        seg_parts = []
        seg_id = 0
        for seg in read_kml_linestrings(kml_dir / fname):
            x, y, z = geodetic_to_enu(
                seg.lat_deg, seg.lon_deg, seg.alt_m, ORIGIN_LAT_DEG, ORIGIN_LON_DEG, ORIGIN_ALT_M
            )
            xyz = np.column_stack([x, y, z])
            step = np.hypot(*np.diff(xyz[:, :2], axis=0).T)
            ids = seg_id + np.concatenate([[0], np.cumsum(step > JUMP_M)])
            seg_id = int(ids[-1]) + 1
            xyz_parts.append(xyz)
            seg_parts.append(ids)
        traces[key] = Trace(key, np.vstack(xyz_parts), np.concatenate(seg_parts))
    return traces


def _trace_tangent_heading(tr: Trace) -> FloatArray:
    """Heading of each trace point from its neighbours within its segment."""
    h = np.zeros(tr.xyz.shape[0])
    for idx in tr.segments():
        P = tr.xyz[idx, :2]
        if idx.size < 2:
            continue
        T = np.gradient(P, axis=0)
        h[idx] = np.arctan2(T[:, 1], T[:, 0])
    return h


# ---------------------------------------------------------------------------------------------
# Build steps
# ---------------------------------------------------------------------------------------------


def bridge_gap(center: FloatArray, outside: Trace) -> tuple[FloatArray, dict[str, float]]:
    """Close the centre trace's start/finish gap along the outside trace.

    The outside-trace points between its nearest points to the centre trace's last and first
    points are shifted laterally by an offset blended linearly (in arc length) from the centre
    end's offset to the centre start's offset, so the bridge joins both ends and follows the
    corner instead of cutting the infield. Returns the bridge points (excluding both ends) as
    ``(m, 3)`` x, y and the outside trace's z.
    """
    end, start = center[-1], center[0]
    O = outside.xyz[:, :2]
    best: tuple[float, int, int] | None = None
    for idx in outside.segments():
        if idx.size < 3:
            continue
        d_end = np.hypot(*(O[idx] - end).T)
        j_end = int(np.argmin(d_end))
        rest = idx[j_end + 1 :]
        if rest.size < 2:
            continue
        j_start = j_end + 1 + int(np.argmin(np.hypot(*(O[rest] - start).T)))
        cost = d_end[j_end] + float(np.hypot(*(O[idx[j_start]] - start)))
        if best is None or cost < best[0]:
            best = (cost, int(idx[j_end]), int(idx[j_start]))
    if best is None or best[0] > 2 * GATE_M:
        raise TrackError(
            "cannot bridge the start/finish gap along the outside trace", source="outside_rtk.kml"
        )
    _, a, b = best
    seg = O[a : b + 1]
    T = np.gradient(seg, axis=0)
    T /= np.linalg.norm(T, axis=1)[:, None]
    N = _left_normals(T)
    off_end = float(np.dot(end - seg[0], N[0]))
    off_start = float(np.dot(start - seg[-1], N[-1]))
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(seg, axis=0).T))])
    w = s / s[-1]
    shifted = seg + ((1 - w) * off_end + w * off_start)[:, None] * N
    info = {
        "gap_chord_m": float(np.hypot(*(start - end))),
        "bridge_length_m": float(s[-1]),
        "bridge_offset_end_m": off_end,
        "bridge_offset_start_m": off_start,
        "bridge_outside_index_from": float(a),
        "bridge_outside_index_to": float(b),
    }
    z = outside.xyz[a : b + 1, 2]
    return np.column_stack([shifted, z])[1:-1], info


def select_on_lap(C: FloatArray, traces: dict[str, Trace]) -> dict[str, NDArray[np.bool_]]:
    """Mask of the trace points that belong to the lap described by the reference line ``C``."""
    masks = {}
    cos_max = np.cos(np.radians(MAX_HEADING_DEG))
    for key, tr in traces.items():
        _, e, h_ref = project_closed(C, tr.xyz[:, :2])
        h = _trace_tangent_heading(tr)
        ok = (np.abs(e) <= GATE_M) & (np.cos(h - h_ref) >= cos_max)
        keep = np.zeros_like(ok)
        for idx in tr.segments():
            okk = ok[idx]
            P = tr.xyz[idx, :2]
            step = np.concatenate([[0.0], np.hypot(*np.diff(P, axis=0).T)])
            # runs of consecutive True
            edges = np.flatnonzero(np.diff(np.concatenate([[0], okk.astype(int), [0]])))
            for r0, r1 in zip(edges[::2], edges[1::2], strict=True):
                if step[r0 + 1 : r1].sum() >= MIN_RUN_M:
                    keep[idx[r0:r1]] = True
        masks[key] = keep
    return masks


def _bin_periodic(s: FloatArray, v: FloatArray, n: int, ds: float, how: str) -> FloatArray:
    """Per-station max / min / mean of values ``v`` at arc lengths ``s``; gaps interpolated."""
    k = np.floor(s / ds + 0.5).astype(int) % n
    out = np.full(n, np.nan)
    if how == "max":
        out_ = np.full(n, -np.inf)
        np.maximum.at(out_, k, v)
        out = np.where(np.isfinite(out_), out_, np.nan)
    elif how == "min":
        out_ = np.full(n, np.inf)
        np.minimum.at(out_, k, v)
        out = np.where(np.isfinite(out_), out_, np.nan)
    else:
        sums = np.bincount(k, weights=v, minlength=n)
        cnt = np.bincount(k, minlength=n)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(cnt > 0, sums / np.maximum(cnt, 1), np.nan)
    good = np.flatnonzero(np.isfinite(out))
    if good.size == 0:
        raise TrackError("no trace points on the lap", source=NAME)
    if good.size < n:
        st = np.arange(n)
        out = np.interp(st, good, out[good], period=n)
    return out


def derive_edges(
    C: FloatArray, traces: dict[str, Trace], masks: dict[str, NDArray[np.bool_]]
) -> dict[str, FloatArray]:
    """Left/right edge offsets (signed ``e``) about the closed curve ``C``, plus raw envelopes."""
    n = C.shape[0]
    L = _closed_arclength(C)[-1]
    ds = L / n
    s_all, e_all = [], []
    per_trace: dict[str, tuple[FloatArray, FloatArray]] = {}
    for key, tr in traces.items():
        m = masks[key]
        s, e, _ = project_closed(C, tr.xyz[m, :2])
        s_all.append(s)
        e_all.append(e)
        per_trace[key] = (s, e)
    s = np.concatenate(s_all)
    e = np.concatenate(e_all)
    hi_raw = _bin_periodic(s, e, n, ds, "max")
    lo_raw = _bin_periodic(s, e, n, ds, "min")
    win = 2 * round(WIDTH_ENVELOPE_M / ds) + 1
    hi = maximum_filter1d(hi_raw, win, mode="wrap") + MARGIN_M
    lo = minimum_filter1d(lo_raw, win, mode="wrap") - MARGIN_M
    measured = hi - lo
    deficit = np.maximum(0.0, NOMINAL_WIDTH_M - measured)
    hi = gaussian_filter1d(hi + deficit / 2, WIDTH_SIGMA_M / ds, mode="wrap")
    lo = gaussian_filter1d(lo - deficit / 2, WIDTH_SIGMA_M / ds, mode="wrap")
    return {
        "left": hi,
        "right": lo,
        "envelope_hi": hi_raw,
        "envelope_lo": lo_raw,
        "measured_width": measured,
        "widened": deficit > 0,
        "per_trace": per_trace,  # type: ignore[dict-item]
    }


def _kept_runs(tr: Trace, mask: NDArray[np.bool_]) -> list[NDArray[np.int64]]:
    """Index arrays of the maximal runs of kept points within each segment of a trace."""
    runs = []
    for idx in tr.segments():
        m = mask[idx].astype(int)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], m, [0]])))
        runs.extend(idx[a:b] for a, b in zip(edges[::2], edges[1::2], strict=True))
    return runs


def elevation_profile(
    C: FloatArray, traces: dict[str, Trace], masks: dict[str, NDArray[np.bool_]]
) -> tuple[FloatArray, FloatArray]:
    """Station heights from the 1 m-quantised trace altitudes.

    Returns ``(z_binned, z_dequantised)``: the plain per-station mean of the kept points'
    heights (a staircase, for plots) and the de-quantised profile. For the latter, each kept run
    of each trace is reduced to control points: every change of the quantised altitude between
    consecutive points gives a point at their mid-arc-length with the mean of the two heights
    (the true height crosses the rounding threshold there), and every plateau entered and left
    in opposite directions (a crest or a dip) gives a point at its middle with the plateau
    height. Each run is linearly interpolated between its control points, the runs are
    averaged per station, and stations covered by no run are interpolated periodically.
    """
    n = C.shape[0]
    length = float(_closed_arclength(C)[-1])
    ds = length / n
    st = np.arange(n) * ds
    acc = np.zeros(n)
    cnt = np.zeros(n)
    s_pts, z_pts = [], []
    for key, tr in traces.items():
        for run in _kept_runs(tr, masks[key]):
            s, _, _ = project_closed(C, tr.xyz[run, :2])
            z = tr.xyz[run, 2]
            s_pts.append(s)
            z_pts.append(z)
            s = np.unwrap(s, period=length)
            q = np.round(z - z[0])  # integer steps relative to the run's first point
            jumps = np.flatnonzero(np.diff(q) != 0)
            if jumps.size < 2:
                continue
            cs = list(0.5 * (s[jumps] + s[jumps + 1]))
            cz = list(0.5 * (z[jumps] + z[jumps + 1]))
            for a, b in itertools.pairwise(jumps):
                into = q[a + 1] - q[a]
                out = q[b + 1] - q[b]
                if into * out < 0:  # crest (+, -) or dip (-, +): plateau height at its middle
                    cs.append(0.5 * (s[a + 1] + s[b]))
                    cz.append(float(np.mean(z[a + 1 : b + 1])))
            order = np.argsort(cs)
            cs_a = np.asarray(cs)[order]
            cz_a = np.asarray(cz)[order]
            t = cs_a[0] + np.mod(st - cs_a[0], length)
            cover = t <= cs_a[-1]
            acc[cover] += np.interp(t[cover], cs_a, cz_a)
            cnt[cover] += 1
    z_binned = _bin_periodic(np.concatenate(s_pts), np.concatenate(z_pts), n, ds, "mean")
    good = np.flatnonzero(cnt > 0)
    if good.size == 0:
        raise TrackError("no altitude changes on the lap", source=NAME)
    z_lin = np.interp(np.arange(n), good, acc[good] / cnt[good], period=n)
    return z_binned, z_lin


def build_thunderhill_west(kml_dir: str | Path) -> CentrelineData:
    """Build the closed Thunderhill West centreline from the three KML traces in ``kml_dir``."""
    traces = load_traces(kml_dir)
    center = traces["center"]
    if len(center.segments()) != 1:
        raise TrackError("centre trace must be one continuous lap", source=KML_FILES["center"])
    P = center.xyz[:, :2]
    bridge, bridge_info = bridge_gap(P, traces["outside"])
    ring = np.vstack([P, bridge[:, :2]])
    C = _smooth_closed(ring, XY_SIGMA_M, SPACING_M)
    ref0 = C
    masks = select_on_lap(C, traces)
    # The bridge continues the centre trace across the gap for the edge envelope (not for z),
    # so the envelope does not jump where the centre trace starts and ends.
    edge_traces = {**traces, "bridge": Trace("bridge", bridge, np.zeros(len(bridge), int))}
    edge_masks = {**masks, "bridge": np.ones(len(bridge), bool)}

    mid_history = []
    for _ in range(MIDLINE_ITERATIONS):
        ed = derive_edges(C, edge_traces, edge_masks)
        mid = 0.5 * (ed["left"] + ed["right"])
        mid_history.append(float(np.max(np.abs(mid))))
        N = _left_normals(_tangents_closed(C))
        C = _smooth_closed(C + mid[:, None] * N, 0.0, SPACING_M)

    # Start at the projection of the centre trace's first point (the start/finish line).
    s0, _, _ = project_closed(C, P[:1])
    C = _smooth_closed(C, 0.0, SPACING_M, s0=float(s0[0]))
    ed = derive_edges(C, edge_traces, edge_masks)
    n = C.shape[0]
    length = float(_closed_arclength(C)[-1])
    ds = length / n

    # Elevation: de-quantised per pass (level crossings), averaged over passes, smoothed.
    z_raw, z_lin = elevation_profile(C, traces, masks)
    z = gaussian_filter1d(z_lin, Z_SIGMA_M / ds, mode="wrap")

    width_left = ed["left"]
    width_right = -ed["right"]
    if np.any(width_left <= 0) or np.any(width_right <= 0):
        raise TrackError("derived an edge on the wrong side of the centreline", source=NAME)

    meta = {
        "name": NAME,
        "source": SOURCE,
        "licence": LICENCE,
        "closed": "true",
        "origin_lat_deg": f"{ORIGIN_LAT_DEG:.6f}",
        "origin_lon_deg": f"{ORIGIN_LON_DEG:.6f}",
        "origin_alt_m": f"{ORIGIN_ALT_M:.1f}",
        "frame": "local ENU (x east, y north, z up) about the origin, WGS-84 tangent plane",
        "direction": "as recorded in center_rtk.kml (counter-clockwise seen from above)",
        "start": "projection of the first point of center_rtk.kml",
        "length_m": f"{length:.1f}",
        "spacing_m": f"{ds:.4f}",
        "margin_m": f"{MARGIN_M:.1f}",
        "nominal_width_m": f"{NOMINAL_WIDTH_M:.1f}",
        "nominal_width_source": NOMINAL_WIDTH_SOURCE,
        "banking": "0 everywhere: 1 m-quantised KML altitudes cannot resolve bank",
        "z_note": (
            "KML altitudes (1 m steps) de-quantised at level crossings, averaged over passes,"
            f" periodic Gaussian sigma {Z_SIGMA_M:g} m"
        ),
        "built_by": "commands/build-tracks",
    }
    diagnostics: dict[str, object] = {
        **bridge_info,
        "traces": traces,
        "bridge": bridge,
        "masks": masks,
        "reference0": ref0,
        "z_raw": z_raw,
        "z_dequantised": z_lin,
        "edges": ed,
        "midline_max_shift_m": mid_history,
        "kept_points": {k: int(m.sum()) for k, m in masks.items()},
    }
    return CentrelineData(
        x=C[:, 0].copy(),
        y=C[:, 1].copy(),
        z=z,
        width_left=width_left,
        width_right=width_right,
        bank=np.zeros(n),
        metadata=meta,
        diagnostics=diagnostics,
    )


# ---------------------------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------------------------


def _fmt(v: FloatArray, digits: int) -> list[str]:
    r = np.round(np.asarray(v, dtype=float), digits) + 0.0  # + 0.0 turns -0.0 into 0.0
    return [f"{val:.{digits}f}" for val in r]


def native_csv_text(data: CentrelineData) -> str:
    """The native lapkit centreline CSV as text (``# key=value`` lines, header, rows)."""
    lines = []
    for k, v in data.metadata.items():
        if "\n" in v or "=" in k:
            raise ValueError(f"metadata {k!r} must be a single line key=value")
        lines.append(f"# {k}={v}")
    lines.append(CSV_HEADER)
    cols = [
        _fmt(data.x, 3),
        _fmt(data.y, 3),
        _fmt(data.z, 3),
        _fmt(data.width_right, 3),
        _fmt(data.width_left, 3),
        _fmt(data.bank, 6),
    ]
    lines.extend(",".join(row) for row in zip(*cols, strict=True))
    return "\n".join(lines) + "\n"


def write_native_csv(data: CentrelineData, path: str | Path, *, force: bool = False) -> Path:
    """Write ``data`` as a native lapkit centreline CSV, atomically; refuse to overwrite."""
    target = Path(path)
    with atomic_path(target, force=force) as tmp:
        tmp.write_text(native_csv_text(data), encoding="utf-8", newline="\n")
    return target


def curvature_and_grade(data: CentrelineData) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(s, kappa, theta)`` of the output points via a periodic spline (for plots and checks).

    ``kappa`` positive for left turns, ``theta`` positive downhill (``sin theta = -dz/ds``).
    """
    P = np.column_stack([data.x, data.y, data.z])
    s = _closed_arclength(P[:, :2])
    spline = CubicSpline(s, np.vstack([P, P[:1]]), bc_type="periodic", axis=0)
    d1 = spline(s[:-1], 1)
    d2 = spline(s[:-1], 2)
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.hypot(d1[:, 0], d1[:, 1]) ** 3
    theta = np.arcsin(np.clip(-d1[:, 2] / np.linalg.norm(d1, axis=1), -1, 1))
    return s[:-1], kappa, theta


def plot_build(data: CentrelineData, path: str | Path, *, force: bool = False) -> Path:
    """Overview PNG: traces, centreline and edges on the map, zooms, curvature, grade, widths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dg = data.diagnostics
    traces: dict[str, Trace] = dg["traces"]  # type: ignore[assignment]
    masks: dict[str, NDArray[np.bool_]] = dg["masks"]  # type: ignore[assignment]
    C = np.column_stack([data.x, data.y])
    N = _left_normals(_tangents_closed(C))
    left = C + data.width_left[:, None] * N
    right = C - data.width_right[:, None] * N
    colours = {"center": "0.2", "inside": "tab:blue", "outside": "tab:red", "bridge": "tab:orange"}
    s, kappa, theta = curvature_and_grade(data)

    fig = plt.figure(figsize=(16, 17))
    gs = fig.add_gridspec(4, 3, height_ratios=[3.2, 1, 1, 1])
    ax_map = fig.add_subplot(gs[0, 0])
    ax_z1 = fig.add_subplot(gs[0, 1])
    ax_z2 = fig.add_subplot(gs[0, 2])
    zooms = [
        (ax_z1, (-110, 30, -75, 65), "start/finish gap"),
        (ax_z2, (-130, 10, 320, 500), "chicane and pit-exit road"),
    ]
    for ax in (ax_map, ax_z1, ax_z2):
        for key, tr in traces.items():
            xy = tr.xyz[:, :2]
            m = masks[key]
            for idx in tr.segments():
                ax.plot(xy[idx, 0], xy[idx, 1], color=colours[key], lw=0.5, alpha=0.25)
            ax.plot(
                xy[m, 0],
                xy[m, 1],
                ".",
                color=colours[key],
                ms=1.2,
                label=f"{key} trace (kept)" if ax is ax_map else None,
            )
        br = np.asarray(dg["bridge"])
        ax.plot(
            br[:, 0],
            br[:, 1],
            "--",
            color=colours["bridge"],
            lw=1,
            label="gap bridge (shifted outside trace)" if ax is ax_map else None,
        )
        closed = np.vstack([C, C[:1]])
        ax.plot(closed[:, 0], closed[:, 1], "g-", lw=1.2, label="built centreline")
        for E in (left, right):
            E = np.vstack([E, E[:1]])
            ax.plot(E[:, 0], E[:, 1], "k-", lw=0.8, label="edges" if E is not None else None)
        ax.plot(C[0, 0], C[0, 1], "go", ms=6)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x east [m]")
        ax.set_ylabel("y north [m]")
    ax_map.annotate(
        "start, driving direction",
        C[0],
        xytext=(15, -60),
        textcoords="offset points",
        arrowprops={"arrowstyle": "->"},
    )
    handles, labels = ax_map.get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    ax_map.legend(uniq.values(), uniq.keys(), loc="lower left", fontsize=8)
    ax_map.set_title(f"Thunderhill West, {data.length_m:.0f} m (faint: dropped trace points)")
    for ax, (x0, x1, y0, y1), title in zooms:
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_title(title)

    ax_k = fig.add_subplot(gs[1, :])
    ax_k.plot(s, kappa, "g-", lw=1)
    ax_k.set_ylabel("curvature [1/m]\n(+ left)")
    ax_g = fig.add_subplot(gs[2, :], sharex=ax_k)
    ax_g.plot(s, 100 * np.tan(theta), "b-", lw=1, label="grade (+ downhill) [%]")
    ax_g.set_ylabel("grade [%]\n(+ downhill)")
    ax_zz = ax_g.twinx()
    ax_zz.plot(s, data.z, "k-", lw=1, label="z")
    zr = np.asarray(dg["z_raw"])
    ax_zz.plot(s, zr, ".", color="0.6", ms=1, label="z station mean (1 m steps)")
    ax_zz.set_ylabel("z [m]")
    ax_w = fig.add_subplot(gs[3, :], sharex=ax_k)
    ed = dg["edges"]
    for key, (ss, ee) in ed["per_trace"].items():  # type: ignore[index]
        ax_w.plot(ss, ee, ".", color=colours[key], ms=1, label=f"{key} trace offset e")
    ax_w.plot(s, data.width_left, "k-", lw=1, label="edges")
    ax_w.plot(s, -data.width_right, "k-", lw=1)
    ax_w.plot(s, data.width_left + data.width_right, "m-", lw=1, label="total width")
    ax_w.axhline(NOMINAL_WIDTH_M, color="m", ls=":", lw=0.8)
    ax_w.set_ylabel("lateral [m]\n(+ left)")
    ax_w.set_xlabel("s [m] from the start/finish line")
    ax_w.legend(loc="upper right", fontsize=7, ncol=5, markerscale=6)
    for ax in (ax_k, ax_g, ax_w):
        ax.grid(alpha=0.3)
        ax.set_xlim(0, data.length_m)
    fig.tight_layout()
    target = Path(path)
    with atomic_path(target, force=force) as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    plt.close(fig)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lapkit.track.thunderhill",
        description="Build the Thunderhill West centreline CSV from the three RTK KML traces.",
    )
    parser.add_argument("--kml-dir", required=True, type=Path)
    parser.add_argument("-o", "--output", required=True, type=Path)
    parser.add_argument("--force", action="store_true", help="overwrite the output")
    parser.add_argument("--plot", type=Path, help="also write the build overview PNG here")
    args = parser.parse_args(argv)
    try:
        data = build_thunderhill_west(args.kml_dir)
        write_native_csv(data, args.output, force=args.force)
        if args.plot is not None:
            plot_build(data, args.plot, force=args.force)
    except LapkitError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(
        f"{args.output}: {data.x.size} points, {data.length_m:.1f} m, "
        f"width {np.min(data.width_left + data.width_right):.1f}-"
        f"{np.max(data.width_left + data.width_right):.1f} m"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
