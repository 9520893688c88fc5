"""Channels along the track (the paper's Figs. 6–9): the inputs, the friction estimate, the
states and lateral error against the reference with the track edges, and the time delta."""

from __future__ import annotations

import numpy as np

from lapkit.report.channels import (
    break_at_wraps,
    passes,
    time_delta_to_lap,
    time_delta_to_reference,
)
from lapkit.report.figures.style import (
    REFERENCE_STYLE,
    FigureItem,
    legend,
    new_figure,
    note,
    run_colour,
)
from lapkit.report.inputs import ReportRun

LAP_STYLES = (":", "-", "--", "-.")  #: by lap number (lap 0: before the first line)
WHEEL_STYLE = {"fl": ("C3", "-"), "fr": ("C1", "--"), "rl": ("C0", "-"), "rr": ("C2", "--")}


def _line(ax, s, v, **kw):
    ss, vv = break_at_wraps(s, v)
    ax.plot(ss, vv, **kw)


def _finish(axes, track, xlabel="s [m]"):
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_xlim(0.0, track.length_m)
    axes[-1].set_xlabel(xlabel)


def inputs_along_s(run: ReportRun) -> FigureItem:
    """Road-wheel angle, engine torque and the four brake torques (Fig. 6), logged; the
    replay's planned commands (where they take effect) dashed."""
    fig, axes = new_figure(3, 1, sharex=True)
    a_steer, a_eng, a_brk = axes[:, 0]
    tab = run.table
    s = tab["s_m"].to_numpy(float)
    title = f"Inputs: {run.label}"
    if not run.has_can:
        for ax in (a_steer, a_eng, a_brk):
            note(ax, f"{run.label} has no CAN actuator channels (an OxTS-only log): the "
                     "road-wheel angle, engine and brake torques are missing")
        return FigureItem(f"inputs-{run.label}", title, "No CAN channels in this session.",
                          fig)
    _line(a_steer, s, tab["roadwheel_angle_rad"].to_numpy(float), color="C0", lw=0.9,
          label="road-wheel angle δ (feedback)")
    _line(a_eng, s, tab["engine_torque_nm"].to_numpy(float), color="C1", lw=0.9,
          label="engine torque (feedback)")
    for w, (colour, ls) in WHEEL_STYLE.items():
        col = f"brake_torque_{w}_nm"
        if col in tab:
            _line(a_brk, s, tab[col].to_numpy(float), color=colour, ls=ls, lw=0.9,
                  label=f"brake {w.upper()}")
    if run.replays:
        rep = run.replays[0]
        sv = rep.solves[rep.solves["success"].astype(bool)]
        sc = np.mod(sv["s_cmd_m"].to_numpy(float), run.session.track.length_m)
        _line(a_steer, sc, sv["steer_cmd_rad_plan"].to_numpy(float), color="k", lw=0.7,
              ls="--", label=f"plan ({rep.label})")
        _line(a_brk, sc, sv["brake_torque_front_cmd_nm_plan"].to_numpy(float) / 2.0,
              color="k", lw=0.7, ls="--", label="plan, front per wheel")
    a_steer.set_ylabel("δ [rad]")
    a_eng.set_ylabel("engine torque [N m]")
    a_brk.set_ylabel("brake torque [N m] (≤ 0)")
    for ax in (a_steer, a_eng, a_brk):
        legend(ax, loc="upper right", fontsize=8, ncols=3)
    _finish((a_steer, a_eng, a_brk), run.session.track)
    return FigureItem(f"inputs-{run.label}", title,
                      "Logged actuator feedback from CAN along the track; dashed black: the "
                      "replayed controller's plan at the instant it takes effect.", fig)


def friction_along_s(runs: list[ReportRun]) -> FigureItem:
    """μ̂ front and rear along s (Figs. 7, 9) with ±2σ, the true μ where the log has it."""
    fig, axes = new_figure(2, 1, sharex=True)
    any_replay = False
    for ax, axle in zip(axes[:, 0], ("front", "rear"), strict=True):
        for i, run in enumerate(runs):
            c = run_colour(i)
            for rep in run.replays:
                u = rep.ukf[rep.ukf["valid"]] if "valid" in rep.ukf else rep.ukf
                if not len(u):
                    continue
                any_replay = True
                s = np.mod(u["s_m"].to_numpy(float), run.session.track.length_m)
                mu = u[f"mu_{axle}"].to_numpy(float)
                sd = np.sqrt(np.maximum(u[f"var_mu_{axle}"].to_numpy(float), 0.0))
                ss, m, lo, hi = break_at_wraps(s, mu, mu - 2 * sd, mu + 2 * sd)
                ax.fill_between(ss, lo, hi, color=c, alpha=0.15, lw=0)
                ax.plot(ss, m, color=c, lw=1.0, label=f"μ̂ {run.label} ({rep.label})")
            if run.has_true_friction:
                tab = run.table
                _line(ax, tab["s_m"].to_numpy(float), tab[f"true_mu_{axle}"].to_numpy(float),
                      color=c, lw=1.2, ls=":", label=f"true μ {run.label}")
        ax.set_ylabel(f"μ {axle}")
        legend(ax, loc="lower right", fontsize=8)
    if not any_replay:
        for ax in axes[:, 0]:
            if not ax.has_data():
                note(ax, "no replay: the friction estimate comes from lapkit replay")
    _finish(axes[:, 0], runs[0].session.track)
    return FigureItem("friction", "Friction estimate along the track",
                      "The UKF's friction estimate per axle with its ±2σ band; dotted: the "
                      "true friction where the log carries it (simulator logs).", fig)


def states_along_s(runs: list[ReportRun], reference, track) -> FigureItem:
    """Speed, yaw rate, sideslip and lateral error against the reference, with the track
    edges on the lateral error (Fig. 8)."""
    fig, axes = new_figure(4, 1, sharex=True)
    panels = (("speed_mps", "speed_mps", "V [m/s]"), ("yaw_rate_radps", "yaw_rate_radps",
                                                      "r [rad/s]"),
              ("sideslip_rad", "sideslip_rad", "β [rad]"), ("e_m", "e_m", "e [m] (+ left)"))
    for ax, (col, ref_col, label) in zip(axes[:, 0], panels, strict=True):
        for i, run in enumerate(runs):
            tab = run.table
            _line(ax, tab["s_m"].to_numpy(float), tab[col].to_numpy(float),
                  color=run_colour(i), lw=0.9, label=run.label)
        if reference is not None:
            ax.plot(reference.s_m, reference.table[ref_col], **REFERENCE_STYLE)
        ax.set_ylabel(label)
    ax_e = axes[-1, 0]
    ax_e.plot(track.s_m, track.width_left_m, color="0.4", lw=1.0, label="track edges")
    ax_e.plot(track.s_m, -track.width_right_m, color="0.4", lw=1.0)
    legend(axes[0, 0], loc="lower right", fontsize=8, ncols=4)
    legend(ax_e, loc="lower right", fontsize=8)
    _finish(axes[:, 0], track)
    return FigureItem("states", "States against the reference",
                      "Speed, yaw rate, sideslip and lateral error of every session along the "
                      "track; dashed black: the reference lap; grey: the track edges.", fig)


def time_delta_along_s(runs: list[ReportRun], reference) -> FigureItem:
    """Δt(s) of every pass against the reference, or against the best complete lap."""
    fig, axes = new_figure(1, 1)
    ax = axes[0, 0]
    base = None
    if reference is None:
        best = [(float(r.session.laps["lap_time_s"].min()), r) for r in runs
                if len(r.session.laps)]
        if best:
            _, base_run = min(best, key=lambda b: b[0])
            lap = int(base_run.session.laps.loc[base_run.session.laps["lap_time_s"].idxmin(),
                                                "lap"])
            rows = dict(passes(base_run.table))[lap]
            base = (base_run, lap, rows)
    against = "the reference" if reference is not None else (
        f"{base[0].label} lap {base[1]}" if base else None)
    if against is None:
        note(ax, "no reference and no complete lap to compare against")
    for i, run in enumerate(runs):
        tab = run.table
        for k, rows in passes(tab):
            if reference is not None:
                dt = time_delta_to_reference(tab, rows, reference)
            elif base is not None and k >= 1:
                dt = time_delta_to_lap(tab, rows, base[0].table, base[2])
            else:
                continue
            _line(ax, tab["s_m"].to_numpy(float)[rows], dt, color=run_colour(i), lw=1.0,
                  ls=LAP_STYLES[k % len(LAP_STYLES)], alpha=1.0 if k >= 1 else 0.5,
                  label=f"{run.label} lap {k}")
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_ylabel(f"Δt to {against} [s] (+ slower)" if against else "Δt [s]")
    legend(ax, loc="upper left", fontsize=8, ncols=2)
    _finish([ax], runs[0].session.track)
    return FigureItem("delta", "Time delta along the track",
                      f"Time lost (+) or gained against {against or 'nothing'} since the start "
                      "of each pass (lap 0: before the first line crossing).", fig)
