"""One figure that shows whether a track is fit for an optimiser.

Left: the map with both edges, the centreline coloured by curvature and the start/finish
line. Right, against s: curvature, grade and bank, elevation, widths. Spikes in curvature or
grade (GPS noise, seams) are visible at a glance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lapkit.errors import InputError
from lapkit.fileio import atomic_path

SUPPORTED_SUFFIXES = {".png", ".pdf", ".svg"}


def track_figure(track):
    """Build the matplotlib figure for ``track`` (a :class:`lapkit.track.Track`)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    s = track.s_m
    fig = plt.figure(figsize=(14, 8), layout="constrained")
    grid = fig.add_gridspec(4, 2, width_ratios=[1.15, 1])
    ax_map = fig.add_subplot(grid[:, 0])
    left = track.to_xy(s, track.width_left_m)
    right = track.to_xy(s, -track.width_right_m)
    close = (lambda a: np.append(a, a[0])) if track.closed else (lambda a: a)
    ax_map.plot(close(left[0]), close(left[1]), color="0.35", lw=0.8, label="left edge")
    ax_map.plot(close(right[0]), close(right[1]), color="0.65", lw=0.8, label="right edge")
    points = np.column_stack([close(track.x_m), close(track.y_m)])
    segments = np.stack([points[:-1], points[1:]], axis=1)
    kappa = track.curvature_1pm
    limit = max(np.percentile(np.abs(kappa), 99), 1e-4)
    lines = LineCollection(segments, cmap="coolwarm", linewidths=2.0)
    lines.set_array(kappa[: len(segments)])
    lines.set_clim(-limit, limit)
    ax_map.add_collection(lines)
    fig.colorbar(lines, ax=ax_map, shrink=0.6, label="curvature κ [1/m] (+ left)")
    line_x, line_y = track.to_xy(np.zeros(2), np.array([track.width_left_m[0],
                                                        -track.width_right_m[0]]))
    ax_map.plot(line_x, line_y, "k-", lw=3, label="start/finish")
    ahead_x, ahead_y = track.to_xy(np.array([min(60.0, 0.05 * track.length_m)]), np.zeros(1))
    ax_map.annotate("", xy=(float(ahead_x[0]), float(ahead_y[0])),
                    xytext=(float(track.x_m[0]), float(track.y_m[0])),
                    arrowprops={"arrowstyle": "->", "lw": 1.5}, annotation_clip=False)
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("x east [m]")
    ax_map.set_ylabel("y north [m]")
    ax_map.set_title(f"{track.name}: {track.length_m:.0f} m")
    ax_map.legend(loc="best", fontsize=8)

    ax_k = fig.add_subplot(grid[0, 1])
    ax_k.plot(s, kappa, lw=0.9)
    ax_k.set_ylabel("κ [1/m]")
    ax_g = fig.add_subplot(grid[1, 1], sharex=ax_k)
    ax_g.plot(s, np.degrees(track.grade_rad), lw=0.9, label="grade θ (+ downhill)")
    ax_g.plot(s, np.degrees(track.bank_rad), lw=0.9, label="bank ψ (+ right low)")
    ax_g.set_ylabel("[deg]")
    ax_g.legend(fontsize=8, loc="best")
    ax_z = fig.add_subplot(grid[2, 1], sharex=ax_k)
    ax_z.plot(s, track.z_m, lw=0.9)
    ax_z.set_ylabel("z [m]")
    ax_w = fig.add_subplot(grid[3, 1], sharex=ax_k)
    ax_w.plot(s, track.width_left_m, lw=0.9, label="left")
    ax_w.plot(s, track.width_right_m, lw=0.9, label="right")
    ax_w.set_ylabel("width [m]")
    ax_w.set_xlabel("s [m]")
    ax_w.legend(fontsize=8, loc="best")
    for ax in (ax_k, ax_g, ax_z, ax_w):
        ax.grid(alpha=0.3)
    return fig


def save_track_figure(track, path: str | Path, *, force: bool = False) -> Path:
    """Write :func:`track_figure` to ``path`` atomically (refuses to overwrite unless force)."""
    import matplotlib.pyplot as plt

    path = Path(path)
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise InputError(f"unsupported image type '{path.suffix}' (use "
                         f"{', '.join(sorted(SUPPORTED_SUFFIXES))})", path)
    fig = track_figure(track)
    try:
        with atomic_path(path, force=force) as tmp:
            fig.savefig(tmp, dpi=130, format=path.suffix.lstrip(".").lower())
    finally:
        plt.close(fig)
    return path
