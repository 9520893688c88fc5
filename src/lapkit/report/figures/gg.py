"""The GG diagram (the paper's Fig. 5, right): filtered longitudinal against lateral
acceleration of every session, with 0.6 / 0.8 / 1.0 g circles and the friction envelope
μ̂·μ_lim the controller planned with; the reference lap's GG beside it."""

from __future__ import annotations

import numpy as np

from lapkit.report.channels import G_MPS2
from lapkit.report.figures.style import FigureItem, legend, new_figure, note, run_colour
from lapkit.report.inputs import ReportRun

CIRCLES_G = (0.6, 0.8, 1.0)


def _circles(ax, extra: list[tuple[float, str, str]]) -> None:
    th = np.linspace(0.0, 2.0 * np.pi, 361)
    for r in CIRCLES_G:
        ax.plot(r * np.cos(th), r * np.sin(th), color="0.7", lw=0.8, zorder=1)
        ax.annotate(f"{r:.1f} g", (r * np.cos(np.pi / 4), r * np.sin(np.pi / 4)), fontsize=8,
                    color="0.45")
    for r, colour, label in extra:
        ax.plot(r * np.cos(th), r * np.sin(th), color=colour, lw=1.3, ls=":", label=label)
    ax.axhline(0.0, color="0.85", lw=0.6)
    ax.axvline(0.0, color="0.85", lw=0.6)
    ax.set_aspect("equal")
    ax.set_xlim(-1.35, 1.35)
    ax.set_ylim(-1.35, 1.35)
    ax.set_xlabel("lateral a_y [g] (+ left)")
    ax.set_ylabel("longitudinal a_x [g] (+ forward)")
    ax.grid(alpha=0.2)


def envelope_g(run: ReportRun) -> float | None:
    """The friction envelope of a session's first replay, g: μ_lim times the median over the
    run of the smaller axle estimate min(μ̂_f, μ̂_r)."""
    for rep in run.replays:
        ukf = rep.ukf[rep.ukf["valid"]] if "valid" in rep.ukf else rep.ukf
        if len(ukf):
            mu = np.minimum(ukf["mu_front"].to_numpy(float), ukf["mu_rear"].to_numpy(float))
            return float(rep.meta["settings"]["mu_limit"] * np.nanmedian(mu))
    return None


def gg_diagram(runs: list[ReportRun], reference) -> FigureItem:
    fig, axes = new_figure(1, 2)
    ax, ax_ref = axes[0]
    extra = []
    for i, run in enumerate(runs):
        tab = run.table
        ay = tab["ay_filt_mps2"].to_numpy(float) / G_MPS2
        ax_ = tab["ax_filt_mps2"].to_numpy(float) / G_MPS2
        ok = np.isfinite(ay) & np.isfinite(ax_)
        ax.scatter(ay[ok], ax_[ok], s=2, color=run_colour(i), alpha=0.35, linewidths=0,
                   rasterized=True, label=run.label, zorder=2)
        env = envelope_g(run)
        if env is not None:
            extra.append((env, run_colour(i), f"μ̂·μ_lim {run.label}: {env:.2f} g"))
    _circles(ax, extra)
    ax.set_title("sessions (9 Hz filtered)")
    legend(ax, loc="lower right", fontsize=8, markerscale=4)
    if reference is None:
        note(ax_ref, "no reference given")
    else:
        t = reference.table
        env = min(reference.metadata["mu_front"], reference.metadata["mu_rear"]) \
            * reference.metadata["mu_limit"]
        ax_ref.scatter(t["ay_mps2"] / G_MPS2, t["ax_mps2"] / G_MPS2, s=4, color="black",
                       linewidths=0, rasterized=True, zorder=2, label="reference nodes")
        _circles(ax_ref, [(env, "black", f"μ·μ_lim: {env:.2f} g")])
        ax_ref.set_title(f"reference lap ({reference.lap_time_s:.2f} s)")
        legend(ax_ref, loc="lower right", fontsize=8)
    return FigureItem("gg", "GG diagram",
                      "Longitudinal against lateral acceleration. Grey circles: 0.6, 0.8 and "
                      "1.0 g; dotted: the friction envelope μ̂·μ_lim the controller planned "
                      "with (median estimate of the replay) and, right, the reference's.", fig)
