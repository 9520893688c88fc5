"""Projection of positions onto a centreline: (x, y) -> (s, e).

Algorithm (docs/model.md section 2.4): a KD-tree over a dense copy of the centreline
(spacing ``ds/4``) gives the nearest dense point; the foot of the perpendicular is first found
on the two adjacent chords, then polished by two safeguarded Newton steps on the centreline's
cubic spline, so ``(s, e)`` is exact for the same spline :meth:`Track.to_xy` uses.
``e`` is the signed distance, positive to the left of the driving direction.

In ``sequential`` mode (time series) a sample whose nearest-point ``s`` jumps by more than
``max_jump_m`` from the previous sample's is re-searched in a window around the previous
``s``; the first sample takes the global nearest point.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

FloatArray = NDArray[np.float64]


class CentrelineProjector:
    """Nearest-point queries on the planar centreline spline ``c(s) = (x(s), y(s))``."""

    def __init__(self, cxy: CubicSpline, length: float, closed: bool, ds: float) -> None:
        self.cxy = cxy
        self.length = float(length)
        self.closed = closed
        n = max(int(np.ceil(self.length / (0.25 * ds))), 16)
        if closed:
            self.s_dense = np.linspace(0.0, self.length, n, endpoint=False)
        else:
            self.s_dense = np.linspace(0.0, self.length, n + 1)
        self.h = self.length / n
        self.p_dense = cxy(self.s_dense)
        self.n_dense = len(self.s_dense)
        self.tree = cKDTree(self.p_dense)

    # ------------------------------------------------------------------ helpers
    def wrap(self, s: FloatArray) -> FloatArray:
        if self.closed:
            w = np.mod(s, self.length)
            return np.where(w >= self.length, 0.0, w)  # mod(-1e-17, L) rounds to L
        return np.clip(s, 0.0, self.length)

    def _chord_foot(self, p: FloatArray, idx: NDArray[np.intp]) -> FloatArray:
        """Arc length of the foot of the perpendicular on the chords either side of ``idx``."""
        n = self.n_dense
        if self.closed:
            ia, ib = (idx - 1) % n, (idx + 1) % n
        else:
            ia, ib = np.maximum(idx - 1, 0), np.minimum(idx + 1, n - 1)
        P = self.p_dense
        best_s = self.s_dense[idx].copy()
        best_d = np.sum((p - P[idx]) ** 2, axis=1)
        for j, sign in ((ia, -1.0), (ib, 1.0)):
            d = P[j] - P[idx]
            L2 = np.maximum(np.sum(d * d, axis=1), 1e-300)
            t = np.clip(np.sum((p - P[idx]) * d, axis=1) / L2, 0.0, 1.0)
            foot = P[idx] + t[:, None] * d
            dist = np.sum((p - foot) ** 2, axis=1)
            better = (dist < best_d) & (j != idx)
            best_d = np.where(better, dist, best_d)
            best_s = np.where(better, self.s_dense[idx] + sign * t * self.h, best_s)
        return best_s

    def _newton(self, p: FloatArray, s: FloatArray, iterations: int = 2) -> FloatArray:
        for _ in range(iterations):
            ss = self.wrap(s)
            c = self.cxy(ss)
            d1 = self.cxy(ss, 1)
            d2 = self.cxy(ss, 2)
            r = p - c
            f = np.sum(r * d1, axis=1)
            fp = np.sum(d1 * d1, axis=1) - np.sum(r * d2, axis=1)
            step = np.where(fp > 1e-9, f / np.where(fp > 1e-9, fp, 1.0), 0.0)
            s = s + np.clip(step, -2.0 * self.h, 2.0 * self.h)
        return self.wrap(s)

    def _finish(self, p: FloatArray, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        c = self.cxy(s)
        d1 = self.cxy(s, 1)
        r = p - c
        speed = np.maximum(np.hypot(d1[:, 0], d1[:, 1]), 1e-300)
        e = (d1[:, 0] * r[:, 1] - d1[:, 1] * r[:, 0]) / speed
        return s, e

    def refine(self, p: FloatArray, idx: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
        s0 = self._chord_foot(p, idx)
        return self._finish(p, self._newton(p, s0))

    # ------------------------------------------------------------------ public
    def nearest_index(self, p: FloatArray) -> NDArray[np.intp]:
        _, idx = self.tree.query(p, k=1)
        return np.asarray(idx, dtype=np.intp)

    def project(
        self, p: FloatArray, *, sequential: bool = False, max_jump_m: float = 25.0
    ) -> tuple[FloatArray, FloatArray]:
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        if len(p) == 0:
            return np.empty(0), np.empty(0)
        idx = self.nearest_index(p)
        if sequential and len(p) > 1:
            idx = self._sequential_indices(p, idx, max_jump_m)
        return self.refine(p, idx)

    def _idx_diff(self, a: NDArray[np.intp], b: NDArray[np.intp]) -> NDArray[np.intp]:
        d = a - b
        if self.closed:
            n = self.n_dense
            d = (d + n // 2) % n - n // 2
        return d

    def _sequential_indices(
        self, p: FloatArray, idx_g: NDArray[np.intp], max_jump_m: float
    ) -> NDArray[np.intp]:
        n = self.n_dense
        w = max(int(np.ceil(max_jump_m / self.h)), 2)
        jump_pos = np.flatnonzero(np.abs(self._idx_diff(idx_g[1:], idx_g[:-1])) > w) + 1
        if len(jump_pos) == 0:
            return idx_g
        out = idx_g.copy()
        P = self.p_dense
        offsets = np.arange(-w, w + 1)
        npts = len(p)
        resume = 0
        for j in jump_pos:
            if j < resume:
                continue
            k = int(j)
            while k < npts:
                centre = int(out[k - 1])
                win = centre + offsets
                win = win % n if self.closed else win[(win >= 0) & (win < n)]
                d2 = np.sum((P[win] - p[k]) ** 2, axis=1)
                m = int(np.argmin(d2))
                if m == 0 or m == len(win) - 1:
                    # no local minimum inside the window: a genuine jump (gap in the log)
                    break
                cand = int(win[m])
                if abs(int(self._idx_diff(np.array([cand]), idx_g[k : k + 1])[0])) <= 2:
                    break  # back on the globally nearest section
                out[k] = cand
                k += 1
            resume = k + 1
        return out
