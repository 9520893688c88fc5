"""What each experiment measures, beside the paper's number.

A :class:`Finding` is one line of the reproduction table: the quantity, the paper's value,
lapkit's, and for a comparison (a difference between two controllers) whether the two agree
in sign. Channel functions take the stored 100 Hz samples (:mod:`lapkit.reproduce.runs`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

G_MPS2 = 9.81
#: a brake torque below this (N m, ≤ 0) counts as braking for the brake ratio
BRAKING_NM = -100.0
#: E5: the runs agree when all their estimates are within this of each other
AGREEMENT_MU = 0.03
#: trail braking: cornering above TRAIL_AY_G while decelerating beyond TRAIL_AX_G, g (E1)
TRAIL_AY_G, TRAIL_AX_G = 0.3, 0.2


@dataclass(frozen=True)
class Finding:
    """One row of the reproduction table. ``comparison``: the values are differences
    between two runs, so ``same_sign`` is meaningful."""

    experiment: str
    quantity: str
    paper: float | None
    lapkit: float | None
    unit: str = ""
    comparison: bool = False
    note: str = ""
    #: the paper states only the difference's sign (``paper`` is ±1, shown as a sign)
    sign_only: bool = False

    @property
    def same_sign(self) -> bool | None:
        if not self.comparison or self.paper is None or self.lapkit is None:
            return None
        if not (math.isfinite(self.paper) and math.isfinite(self.lapkit)):
            return None
        return bool(np.sign(self.paper) == np.sign(self.lapkit))

    @property
    def ratio(self) -> float | None:
        if self.sign_only or self.paper in (None, 0) or self.lapkit is None:
            return None
        if not math.isfinite(self.lapkit):
            return None
        return self.lapkit / self.paper


# -- channels -------------------------------------------------------------------------------
def in_window(samples: pd.DataFrame, s_from: float, s_to: float) -> pd.DataFrame:
    """The samples with ``s_from ≤ s ≤ s_to`` (s unwrapped along the run)."""
    s = samples["s_m"].to_numpy()
    return samples[(s >= s_from) & (s <= s_to)]


def smoothed(values: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over ``n`` samples (edges: shorter windows)."""
    if n <= 1 or values.size == 0:
        return values
    kernel = np.ones(n)
    return np.convolve(values, kernel, "same") / np.convolve(np.ones_like(values), kernel, "same")


def peak_deceleration_g(samples: pd.DataFrame, *, window_s: float = 0.1) -> float:
    """Largest longitudinal deceleration (the INS's a_x, averaged over ``window_s``), g."""
    t = samples["t_s"].to_numpy()
    n = max(1, round(window_s / np.median(np.diff(t)))) if t.size > 1 else 1
    return float(-smoothed(samples["ax_mps2"].to_numpy(), n).min() / G_MPS2)


def brake_ratio(samples: pd.DataFrame) -> np.ndarray:
    """τ_f/τ_r where both axles brake (NaN elsewhere)."""
    bf = samples["brake_torque_front_nm"].to_numpy()
    br = samples["brake_torque_rear_nm"].to_numpy()
    out = np.full(bf.shape, np.nan)
    both = (bf < BRAKING_NM) & (br < BRAKING_NM)
    out[both] = bf[both] / br[both]
    return out


def brake_ratio_onset(samples: pd.DataFrame, *, fraction: float = 0.25,
                      duration_s: float = 0.3) -> float:
    """Median τ_f/τ_r over ``duration_s`` from when the front brake first exceeds
    ``fraction`` of its peak (light pre-braking before the zone is left out)."""
    bf = samples["brake_torque_front_nm"].to_numpy()
    if bf.size == 0 or bf.min() > BRAKING_NM:
        return math.nan
    t = samples["t_s"].to_numpy()
    i0 = int(np.argmax(bf < fraction * bf.min()))
    ratio = brake_ratio(samples)
    sel = (t >= t[i0]) & (t < t[i0] + duration_s) & np.isfinite(ratio)
    return float(np.median(ratio[sel])) if sel.any() else math.nan


def brake_ratio_high(samples: pd.DataFrame, q: float = 95.0) -> float:
    """The ``q``-th percentile of τ_f/τ_r while both axles brake."""
    ratio = brake_ratio(samples)
    ratio = ratio[np.isfinite(ratio)]
    return float(np.percentile(ratio, q)) if ratio.size else math.nan


def trail_braking_g(samples: pd.DataFrame) -> float:
    """The largest combined acceleration (g) while braking in a turn (``TRAIL_*``)."""
    ax = samples["ax_mps2"].to_numpy() / G_MPS2
    ay = samples["ay_mps2"].to_numpy() / G_MPS2
    sel = (np.abs(ay) > TRAIL_AY_G) & (ax < -TRAIL_AX_G)
    return float(np.hypot(ax[sel], ay[sel]).max()) if sel.any() else math.nan


def peak_utilisation(samples: pd.DataFrame, axle: str) -> float:
    """The largest friction utilisation of an axle (the plant's, 1 = saturated)."""
    return float(samples[f"utilisation_{axle}"].max())


def bound_excess_m(samples: pd.DataFrame, margin_m: float) -> np.ndarray:
    """How far the car's centre is beyond the NMPC's lateral bound (track edge less
    ``margin_m``), m; ≤ 0 inside."""
    e = samples["e_m"].to_numpy()
    left = e - (samples["width_left_m"].to_numpy() - margin_m)
    right = -(samples["width_right_m"].to_numpy() - margin_m) - e
    return np.maximum(left, right)


def speed(samples: pd.DataFrame) -> np.ndarray:
    return np.hypot(samples["vx_mps"].to_numpy(), samples["vy_mps"].to_numpy())


def total_g(samples: pd.DataFrame) -> np.ndarray:
    return np.hypot(samples["ax_mps2"].to_numpy(), samples["ay_mps2"].to_numpy()) / G_MPS2


def lateral_error_m(samples: pd.DataFrame) -> np.ndarray:
    """Distance from the reference path, m (the paper's lateral error)."""
    return samples["e_m"].to_numpy() - samples["e_ref_m"].to_numpy()


def elapsed_s(samples: pd.DataFrame) -> float:
    t = samples["t_s"].to_numpy()
    return float(t[-1] - t[0]) if t.size else math.nan


def agreement_distance_m(s_m: np.ndarray, traces: np.ndarray, tol: float) -> float:
    """The first ``s`` after which the spread (max − min) of ``traces`` (one row per run,
    sampled on ``s_m``) stays within ``tol`` (NaN: never)."""
    spread = traces.max(axis=0) - traces.min(axis=0)
    off = np.flatnonzero(spread > tol)
    if off.size == 0:
        return float(s_m[0])
    if off[-1] + 1 >= s_m.size:
        return math.nan
    return float(s_m[off[-1] + 1])
