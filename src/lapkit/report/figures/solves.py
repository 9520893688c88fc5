"""Solve-time statistics of the replays: histogram and CDF of the whole plan call with the
20 Hz budget, and the iteration counts (the paper's V-A: 31.3 ± 6.7 ms, 15.7 ± 3.1)."""

from __future__ import annotations

import numpy as np

from lapkit.replay.stats import PAPER
from lapkit.report.figures.style import FigureItem, legend, new_figure, run_colour
from lapkit.report.inputs import ReportRun
from lapkit.report.tables import BUDGET_MS


def solve_times(runs: list[ReportRun]) -> FigureItem | None:
    entries = [(i, run, rep) for i, run in enumerate(runs) for rep in run.replays]
    if not entries:
        return None
    fig, axes = new_figure(1, 3)
    a_hist, a_cdf, a_it = axes[0]
    top = max(float(np.nanpercentile(rep.solves["plan_wall_ms"], 99.5))
              for _, _, rep in entries)
    bins = np.linspace(0.0, max(top, BUDGET_MS * 1.1), 60)
    for n, (i, run, rep) in enumerate(entries):
        sv = rep.solves[~rep.solves["skipped"].astype(bool)]
        ms = np.sort(sv["plan_wall_ms"].to_numpy(float))
        colour = run_colour(i) if len(entries) == len(runs) else run_colour(n)
        label = f"{run.label} · {rep.label}"
        a_hist.hist(np.minimum(ms, bins[-1]), bins=bins, color=colour, alpha=0.5, label=label)
        a_cdf.step(ms, np.arange(1, ms.size + 1) / ms.size, where="post", color=colour,
                   label=label)
        it = sv["iterations"].to_numpy(float)
        a_it.hist(it, bins=np.arange(-0.5, np.nanmax(it) + 1.5), color=colour, alpha=0.5,
                  label=label)
    for ax in (a_hist, a_cdf):
        ax.axvline(BUDGET_MS, color="red", lw=1.0, label=f"{BUDGET_MS:.0f} ms budget")
        ax.axvline(PAPER["solve_mean_ms"], color="0.3", lw=1.0, ls=":",
                   label=f"paper mean {PAPER['solve_mean_ms']} ms")
        ax.set_xlabel("plan call [ms]")
        ax.grid(alpha=0.3)
    a_it.axvline(PAPER["iterations_mean"], color="0.3", lw=1.0, ls=":",
                 label=f"paper mean {PAPER['iterations_mean']}")
    a_hist.set_ylabel("solves")
    a_cdf.set_ylabel("share of solves ≤ x")
    a_cdf.set_ylim(0.0, 1.01)
    a_it.set_xlabel("iterations")
    a_it.set_ylabel("solves")
    a_it.grid(alpha=0.3)
    for ax in (a_hist, a_cdf, a_it):
        legend(ax, fontsize=7, loc="best")
    a_hist.set_title("solve time (clipped at the right edge)")
    a_cdf.set_title("cumulative distribution")
    a_it.set_title("iterations per solve")
    return FigureItem("solves", "Controller solve times",
                      "Wall time of the whole controller call per instant (skipped instants "
                      "left out), its cumulative distribution with the 50 ms control period, "
                      "and the solver iterations; dotted: the paper's means.", fig)
