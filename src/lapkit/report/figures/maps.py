"""Track maps coloured by a channel (the paper's Fig. 5, left): total acceleration, speed,
the friction estimate and the controller's solve time."""

from __future__ import annotations

import numpy as np

from lapkit.report.channels import at_times, combined_accel_g
from lapkit.report.figures.style import FigureItem, draw_edges, new_figure, note
from lapkit.report.inputs import ReportRun


def _coloured(ax, fig, x, y, c, label, cmap, track, vmin=None, vmax=None):
    draw_edges(ax, track)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(c)
    pts = ax.scatter(x[ok], y[ok], c=c[ok], s=3, cmap=cmap, vmin=vmin, vmax=vmax,
                     rasterized=True, zorder=2, linewidths=0)
    fig.colorbar(pts, ax=ax, location="bottom", shrink=0.9, label=label)
    return pts


def track_maps(run: ReportRun, track) -> FigureItem:
    """Four maps of one session: combined acceleration [g], speed [m/s], μ̂ front and the
    whole plan call's time [ms] (the last two from its first replay)."""
    tab = run.table
    x, y = tab["x_m"].to_numpy(float), tab["y_m"].to_numpy(float)
    fig, axes = new_figure(1, 4)
    a_acc, a_speed, a_mu, a_solve = axes[0]
    _coloured(a_acc, fig, x, y, combined_accel_g(tab), "combined acceleration [g]",
              "viridis", track)
    a_acc.set_title("total acceleration (filtered)")
    _coloured(a_speed, fig, x, y, tab["speed_mps"].to_numpy(float), "speed [m/s]", "plasma",
              track)
    a_speed.set_title("speed")
    replay = run.replays[0] if run.replays else None
    if replay is not None and len(replay.ukf):
        t = tab["t_s"].to_numpy(float)
        ukf = replay.ukf[replay.ukf["valid"]] if "valid" in replay.ukf else replay.ukf
        mu = at_times(t, ukf["t_s"].to_numpy(float), ukf["mu_front"].to_numpy(float))
        _coloured(a_mu, fig, x, y, mu, "μ̂ front", "cividis", track)
        a_mu.set_title("friction estimate μ̂, front")
    else:
        draw_edges(a_mu, track)
        note(a_mu, "no replay with a UKF estimate")
    if replay is not None and len(replay.solves):
        sv = replay.solves[~replay.solves["skipped"].astype(bool)]
        t = tab["t_s"].to_numpy(float)
        sx = at_times(sv["t_s"].to_numpy(float), t, x)
        sy = at_times(sv["t_s"].to_numpy(float), t, y)
        _coloured(a_solve, fig, sx, sy, sv["plan_wall_ms"].to_numpy(float),
                  "plan call [ms]", "magma_r", track, vmin=0.0,
                  vmax=max(50.0, float(np.nanpercentile(sv["plan_wall_ms"], 99))))
        a_solve.set_title(f"solve time ({replay.label})")
    else:
        draw_edges(a_solve, track)
        note(a_solve, "no replay")
    return FigureItem(f"map-{run.label}", f"Track maps: {run.label}",
                      "The driven line coloured by the filtered total acceleration, speed, the "
                      "UKF's front friction estimate and the controller's solve time; grey: "
                      "the track edges, black bar: the start/finish line.", fig)
