"""One look for every report figure: an A4-landscape canvas (the PDF's page), a colour per
session, the reference in black, and the track's edges."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

A4_LANDSCAPE_IN = (11.69, 8.27)  #: A4 landscape in inches: the PDF page and the HTML figure
REFERENCE_STYLE = {"color": "black", "lw": 1.0, "ls": "--", "label": "reference"}


@dataclass
class FigureItem:
    """A report figure: ``key`` (stable id), ``title`` (the PDF page title and the HTML
    heading), ``caption`` (what it shows) and the matplotlib figure."""

    key: str
    title: str
    caption: str
    figure: object


def new_figure(nrows: int = 1, ncols: int = 1, **subplot_kw):
    """A constrained-layout A4-landscape figure and its axes array (always 2-D)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=A4_LANDSCAPE_IN, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **subplot_kw)
    return fig, axes


def run_colour(i: int) -> str:
    """The i-th session's colour (matplotlib's default cycle, skipping black)."""
    return f"C{i % 10}"


def draw_edges(ax, track, *, lw: float = 0.7) -> None:
    """Both track edges and the start/finish line on a map axis (x east, y north, m)."""
    s = np.append(track.s_m, track.s_m[0]) if track.closed else track.s_m
    wl = np.append(track.width_left_m, track.width_left_m[0]) if track.closed \
        else track.width_left_m
    wr = np.append(track.width_right_m, track.width_right_m[0]) if track.closed \
        else track.width_right_m
    for e in (wl, -wr):
        x, y = track.to_xy(s, e)
        ax.plot(x, y, color="0.55", lw=lw, zorder=1)
    lx, ly = track.to_xy(np.zeros(2), np.array([track.width_left_m[0], -track.width_right_m[0]]))
    ax.plot(lx, ly, color="black", lw=2.5, zorder=3)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def note(ax, text: str) -> None:
    """Say in an empty panel why it is empty."""
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=11,
            color="0.3", wrap=True)
    ax.set_xticks([])
    ax.set_yticks([])


def legend(ax, **kw) -> None:
    """A legend when the axis has labelled artists (none, silently, otherwise)."""
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        ax.legend(**kw)
