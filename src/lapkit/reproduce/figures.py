"""Each experiment's figures, laid out as the paper's (report figure items, A4 landscape)."""

from __future__ import annotations

import numpy as np

from lapkit.report.figures.style import FigureItem, legend, new_figure, run_colour
from lapkit.reproduce import metrics as mx
from lapkit.reproduce.runs import RunFrames
from lapkit.reproduce.specs import E1_RUNS, Placement, e4_tag


def _local_s(frame, origin_m: float) -> np.ndarray:
    return frame["s_m"].to_numpy() - origin_m


def e1_figures(runs: dict[str, RunFrames], place: Placement) -> list[FigureItem]:
    """The paper's Figs. 10 and 11: GG trace through turn 3, then speed, brake torques and
    brake ratio along s."""
    z = place.turn3
    keys = [f"E1-{n}" for n in E1_RUNS]
    fig, ax = new_figure(1, 1)
    for i, k in enumerate(keys):
        w = mx.in_window(runs[k].samples, z.entry_m - 50.0, z.apex_m + 100.0)
        ax[0, 0].plot(w["ay_mps2"] / mx.G_MPS2, w["ax_mps2"] / mx.G_MPS2, lw=1.2,
                      color=run_colour(i), label=runs[k].label)
    ax[0, 0].set(xlabel="lateral acceleration, g", ylabel="longitudinal acceleration, g",
                 aspect="equal")
    ax[0, 0].grid(alpha=0.3)
    legend(ax[0, 0])
    gg = FigureItem("e1-gg", "E1: GG trace through the braking zone",
                    f"{z.describe()}; μ_lim 0.9, friction known (fixed controller).", fig)
    fig, ax = new_figure(4, 1, sharex=True)
    for i, k in enumerate(keys):
        w = mx.in_window(runs[k].samples, z.entry_m - 50.0, z.apex_m + 100.0)
        s = _local_s(w, z.entry_m)
        kw = {"color": run_colour(i), "lw": 1.1, "label": runs[k].label}
        ax[0, 0].plot(s, mx.speed(w), **kw)
        ax[1, 0].plot(s, w["brake_torque_front_nm"], **kw)
        ax[2, 0].plot(s, w["brake_torque_rear_nm"], **kw)
        ax[3, 0].plot(s, mx.brake_ratio(w), **kw)
    for a, label in zip(ax[:, 0], ("V, m/s", "τ_brake,f, N m", "τ_brake,r, N m", "τ_f / τ_r"),
                        strict=True):
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax[3, 0].set_ylim(0, 6)
    ax[3, 0].set_xlabel("s from the braking zone's start, m")
    legend(ax[0, 0], fontsize=8)
    trace = FigureItem("e1-traces", "E1: speed, brake torques and brake ratio",
                       "Brake ratio where both axles brake (|τ| > 100 N m).", fig)
    return [gg, trace]


def e2_figure(runs: dict[str, RunFrames], place: Placement) -> FigureItem:
    """The paper's Fig. 12: lateral error with the bounds, speed, yaw rate and sideslip."""
    z = place.turn3
    fig, ax = new_figure(2, 2, sharex=True)
    for i, k in enumerate(("E2-tau-bb", "E2-no-tau-bb")):
        r = runs[k]
        w = mx.in_window(r.samples, z.entry_m - 50.0, z.apex_m + 150.0)
        s = _local_s(w, z.entry_m)
        kw = {"color": run_colour(i), "lw": 1.1, "label": r.label}
        ax[0, 0].plot(s, w["e_m"], **kw)
        if i == 0:
            m = r.summary["nmpc_margin_m"]
            for edge in (w["width_left_m"] - m, -(w["width_right_m"] - m)):
                ax[0, 0].plot(s, edge, color="0.4", lw=0.8, ls=":")
        ax[0, 1].plot(s, mx.speed(w), **kw)
        ax[1, 0].plot(s, w["yaw_rate_radps"], **kw)
        ax[1, 1].plot(s, np.arctan2(w["vy_mps"], w["vx_mps"]), **kw)
    for a, label in zip(ax.ravel(), ("e, m (dotted: the NMPC's bound)", "V, m/s",
                                     "yaw rate, rad/s", "sideslip β, rad"), strict=True):
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    for a in ax[1]:
        a.set_xlabel("s from the braking zone's start, m")
    legend(ax[0, 0], fontsize=8)
    return FigureItem("e2", "E2: with and without the yaw moment τ_bb", z.describe(), fig)


def e3_figure(runs: dict[str, RunFrames]) -> FigureItem:
    """The paper's Fig. 14: speed (with the reference) and total g along s."""
    fig, ax = new_figure(2, 1, sharex=True)
    for i, k in enumerate(("E3-adaptive", "E3-fixed")):
        w = runs[k].samples
        kw = {"color": run_colour(i), "lw": 1.0, "label": runs[k].label}
        ax[0, 0].plot(w["s_m"], mx.speed(w), **kw)
        ax[1, 0].plot(w["s_m"], mx.total_g(w), **kw)
    if "v_ref_mps" in w:
        ax[0, 0].plot(w["s_m"], w["v_ref_mps"], color="black", lw=0.8, label="reference")
    ax[0, 0].set_ylabel("V, m/s")
    ax[1, 0].set(ylabel="total acceleration, g", xlabel="s, m")
    for a in ax[:, 0]:
        a.grid(alpha=0.3)
    legend(ax[0, 0])
    return FigureItem("e3", "E3: adaptive against fixed friction from μ 0.85",
                      "μ_lim 0.9; both start from μ̂ 0.85/0.85, the true friction is the "
                      "plant's nominal 1.004/1.03.", fig)


def e4_figure(runs: dict[str, RunFrames], place: Placement, factor: float) -> FigureItem:
    """The paper's Fig. 15: lateral error, speed, total g and solve times through the
    hairpin, for one drop ``factor``."""
    z = place.turn7
    tag = e4_tag(factor)
    fig, ax = new_figure(4, 1, sharex=True)
    for i, k in enumerate((f"E4-adaptive{tag}", f"E4-fixed{tag}")):
        r = runs[k]
        w = mx.in_window(r.samples, z.entry_m - 150.0, z.apex_m + 150.0)
        kw = {"color": run_colour(i), "lw": 1.1, "label": r.label}
        ax[0, 0].plot(w["s_m"], mx.lateral_error_m(w), **kw)
        ax[1, 0].plot(w["s_m"], mx.speed(w), **kw)
        ax[2, 0].plot(w["s_m"], mx.total_g(w), **kw)
        sv = r.solves[(r.solves["s_m"] >= z.entry_m - 150.0)
                      & (r.solves["s_m"] <= z.apex_m + 150.0)]
        ax[3, 0].plot(sv["s_m"], 1e3 * sv["solve_time_s"], ".", ms=3, color=run_colour(i))
    for a, label in zip(ax[:, 0], ("lateral error, m", "V, m/s", "total g", "solve time, ms"),
                        strict=True):
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax[3, 0].set_xlabel("s, m")
    legend(ax[0, 0], fontsize=8)
    return FigureItem(f"e4{tag}", f"E4: adaptive against fixed friction, drop {factor:g}",
                      f"{z.describe()}; the true friction is {factor:g} × nominal from before "
                      "the braking zone to after the apex.", fig)


def e5_figure(runs: dict[str, RunFrames]) -> FigureItem:
    """The paper's Fig. 13: μ̂ along s from three starts (rows), two runs each; rear left,
    front right."""
    fig, ax = new_figure(3, 2, sharex=True, sharey=True)
    for row, start in enumerate(("nominal", "medium", "low")):
        for j, seed in enumerate((1, 2)):
            r = runs.get(f"E5-{start}-{seed}")
            if r is None:
                continue
            u = r.ukf
            s = np.interp(u["t_s"], r.samples["t_s"], r.samples["s_m"])
            for col, axle in enumerate(("rear", "front")):
                ax[row, col].plot(s, u[f"mu_{axle}_est"], color=run_colour(j + 1), lw=1.0,
                                  label=f"run {seed}")
                if j == 0:
                    ax[row, col].plot(s, u[f"mu_{axle}_true"], color="black", lw=0.8,
                                      ls="--", label="true")
        ax[row, 0].set_ylabel(f"{start}\nμ̂")
    ax[0, 0].set_title("rear")
    ax[0, 1].set_title("front")
    for a in ax[-1]:
        a.set_xlabel("s, m")
    for a in ax.ravel():
        a.grid(alpha=0.3)
    legend(ax[0, 0], fontsize=8)
    return FigureItem("e5", "E5: UKF friction estimates from three starts",
                      "Rows: nominal (1.003/1.04), medium (0.85) and low (0.7) initial "
                      "guesses; two seeded runs each.", fig)


def e6_figure(table) -> FigureItem:
    """Solve-time and iteration histograms per configuration on the same states."""
    fig, ax = new_figure(1, 2)
    for i, (name, g) in enumerate(table.groupby("config", sort=False)):
        ms = 1e3 * g["solve_time_s"].to_numpy()
        bins = np.geomspace(max(ms.min(), 0.1), ms.max() * 1.01 + 1e-9, 40)
        ax[0, 0].hist(ms, bins=bins, histtype="step", color=run_colour(i), label=str(name))
        ax[0, 1].hist(g["iterations"], bins=np.arange(0, g["iterations"].max() + 2) - 0.5,
                      histtype="step", color=run_colour(i), label=str(name))
    ax[0, 0].axvline(31.3, color="black", ls="--", lw=0.9, label="paper mean 31.3 ms")
    ax[0, 0].set(xscale="log", xlabel="solve time, ms", ylabel="calls")
    ax[0, 1].axvline(15.7, color="black", ls="--", lw=0.9, label="paper mean 15.7")
    ax[0, 1].set(xlabel="iterations", ylabel="calls")
    for a in ax[0]:
        a.grid(alpha=0.3)
        legend(a, fontsize=8)
    return FigureItem("e6", "E6: solve times and iterations on the same states",
                      "Each configuration solves the same recorded sequence with its own "
                      "warm start.", fig)
