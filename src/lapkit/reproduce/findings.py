"""Each experiment's findings (:class:`~lapkit.reproduce.metrics.Finding`) from its runs.

The paper's numbers are quoted from its Sec. VI; where it gives a claim without a number the
paper column is empty and the note says what it claimed.
"""

from __future__ import annotations

import numpy as np

from lapkit.reproduce import metrics as mx
from lapkit.reproduce.metrics import Finding
from lapkit.reproduce.runs import RunFrames
from lapkit.reproduce.specs import (
    E1_RUNS,
    E4_DROP_FACTORS,
    E5_STARTS,
    ExperimentId,
    Placement,
    e4_tag,
)

#: the paper's numbers (Sec. VI)
PAPER = {
    "E1": {"dynamic": 0.82, "static-1": 0.74, "static-3": 0.77, "static-5": 0.70,
           "ratio_start": 1.4, "ratio_static_optimum": 1.13, "ratio_max": 2.0},
    "E3": {"adaptive": 26.9, "fixed": 26.1},
    "E4": {"mean_e": (0.43, 1.4), "peak_e": (0.77, 3.26), "violations_pct": (0.8, 1.8),
           "partial_s": (77.6, 79.1)},
    "E6": {"solve_mean_ms": 31.3, "solve_std_ms": 6.7, "iterations_mean": 15.7,
           "iterations_std": 3.1},
}


def e1(runs: dict[str, RunFrames], place: Placement, vehicle) -> list[Finding]:
    """Peak braking deceleration of each balance through the turn-3 zone; the dynamic
    balance's brake ratio at the start of braking and its largest."""
    z, p = place.turn3, PAPER["E1"]
    names, statics = E1_RUNS, E1_RUNS[1:]
    zones = {n: mx.in_window(runs[f"E1-{n}"].samples, z.entry_m - 50.0, z.apex_m)
             for n in names}
    out = []
    peaks = {}
    for name in names:
        peaks[name] = mx.peak_deceleration_g(zones[name])
        label = "dynamic balance" if name == "dynamic" else f"static ratio {name[7:]}"
        out.append(Finding("E1", f"peak deceleration, {label}", p[name], peaks[name], "g"))
    best_static = max(statics, key=peaks.get)
    paper_best = max(statics, key=p.get)
    out.append(Finding("E1", "dynamic − best static, peak deceleration",
                       p["dynamic"] - p[paper_best], peaks["dynamic"] - peaks[best_static], "g",
                       comparison=True,
                       note=f"best static: paper {paper_best[7:]}, lapkit {best_static[7:]}"))
    trail = {n: mx.trail_braking_g(zones[n]) for n in names}
    best_trail = max(statics, key=trail.get)
    out.append(Finding("E1", "peak combined g while trail braking, dynamic − best static", 1.0,
                       trail["dynamic"] - trail[best_trail], "g", comparison=True,
                       sign_only=True,
                       note="paper: a larger GG trace in the trail-braking section for the "
                            f"dynamic balance; trail braking: |a_y| > {mx.TRAIL_AY_G} g and "
                            f"a_x < −{mx.TRAIL_AX_G} g; lapkit's best static: {best_trail[7:]}"))
    for name in names:
        out.append(Finding("E1", f"largest rear utilisation while braking, {name}", 0.9,
                           mx.peak_utilisation(zones[name], "rear"),
                           note="paper: the imposed limit μ_lim = 0.9" if name == "dynamic"
                           else ""))
    times = {n: mx.elapsed_s(mx.in_window(runs[f"E1-{n}"].samples, z.entry_m - 50.0,
                                          z.apex_m + 50.0))
             for n in names}
    quickest = min(statics, key=times.get)
    out.append(Finding("E1", "time through the zone, dynamic − quickest static", -1.0,
                       times["dynamic"] - times[quickest], "s", comparison=True,
                       sign_only=True,
                       note=f"paper: the dynamic balance carries more speed through the turn; "
                            f"lapkit's quickest static: {quickest[7:]}"))
    dyn = zones["dynamic"]
    start, high = mx.brake_ratio_onset(dyn), mx.brake_ratio_high(dyn)
    c, t = vehicle.chassis, vehicle.tyres
    optimum = c.cg_to_rear_axle_m * t.mu_front / (c.cg_to_front_axle_m * t.mu_rear)
    out += [Finding("E1", "brake ratio τ_f/τ_r as braking begins (0.3 s)",
                    p["ratio_start"], start),
            Finding("E1", "brake ratio, static optimum μ_f F_zf / μ_r F_zr",
                    p["ratio_static_optimum"], optimum,
                    note="the LC 500 preset's weight split is derived from the paper's 1.13"),
            Finding("E1", "brake ratio while braking, p95", p["ratio_max"], high),
            Finding("E1", "brake ratio as braking begins − static optimum",
                    p["ratio_start"] - p["ratio_static_optimum"], start - optimum,
                    comparison=True)]
    return out


def e2(runs: dict[str, RunFrames], place: Placement) -> list[Finding]:
    """Bound excess through the turn-3 zone with and without τ_bb."""
    z = place.turn3
    out = []
    excess = {}
    for key, label in (("E2-tau-bb", "modelled"), ("E2-no-tau-bb", "not modelled")):
        r = runs[key]
        zone = mx.in_window(r.samples, z.entry_m - 50.0, z.apex_m + 150.0)
        ex = mx.bound_excess_m(zone, r.summary["nmpc_margin_m"])
        excess[key] = float(ex.max())
        beyond = np.flatnonzero(ex > 0)
        where = (f"first at s = {zone['s_m'].to_numpy()[beyond[0]] - z.entry_m:.0f} m from "
                 "the zone's start" if beyond.size else "never beyond")
        out.append(Finding("E2", f"largest excess beyond the lateral bound, τ_bb {label}",
                           None, excess[key], "m",
                           note=("paper: " + ("stays within the bounds" if key == "E2-tau-bb"
                                              else "exceeds the bounds at s = 105 m"))
                           + f"; lapkit: {where}"))
        out.append(Finding("E2", f"peak |e − e_ref|, τ_bb {label}", None,
                           float(np.abs(mx.lateral_error_m(zone)).max()), "m"))
    out.append(Finding("E2", "excess without τ_bb − with τ_bb", 1.0,
                       excess["E2-no-tau-bb"] - excess["E2-tau-bb"], "m", comparison=True,
                       sign_only=True,
                       note="paper: positive (only the run without τ_bb leaves the bounds)"))
    return out


def e3(runs: dict[str, RunFrames]) -> list[Finding]:
    """Mean speed and total g of adaptive and fixed friction from μ 0.85."""
    p = PAPER["E3"]
    v = {k: float(mx.speed(runs[f"E3-{k}"].samples).mean()) for k in ("adaptive", "fixed")}
    g = {k: float(mx.total_g(runs[f"E3-{k}"].samples).mean()) for k in ("adaptive", "fixed")}
    return [Finding("E3", "mean speed, adaptive", p["adaptive"], v["adaptive"], "m/s"),
            Finding("E3", "mean speed, fixed", p["fixed"], v["fixed"], "m/s"),
            Finding("E3", "mean speed, adaptive − fixed", p["adaptive"] - p["fixed"],
                    v["adaptive"] - v["fixed"], "m/s", comparison=True),
            Finding("E3", "mean total acceleration, adaptive − fixed", 1.0,
                    g["adaptive"] - g["fixed"], "g", comparison=True, sign_only=True,
                    note="paper: higher for adaptive (its figure, no number)")]


def e4(runs: dict[str, RunFrames], place: Placement) -> list[Finding]:
    """Lateral error through the hairpin, bound violations and the run's time, on a
    friction drop the fixed controller does not know of (each drop factor)."""
    out = []
    for factor in E4_DROP_FACTORS:
        out += _e4_drop(runs, place, factor)
    return out


def _e4_drop(runs: dict[str, RunFrames], place: Placement, factor: float) -> list[Finding]:
    z, p = place.turn7, PAPER["E4"]
    tag = e4_tag(factor)
    vals: dict[str, dict[str, float]] = {}
    for k in ("adaptive", "fixed"):
        r = runs[f"E4-{k}{tag}"]
        turn = mx.in_window(r.samples, z.entry_m, z.apex_m + 100.0)
        err = np.abs(mx.lateral_error_m(turn))
        ex = mx.bound_excess_m(r.samples, r.summary["nmpc_margin_m"])
        vals[k] = {"mean_e": float(err.mean()), "peak_e": float(err.max()),
                   "violations_pct": 100.0 * float(np.mean(ex > 0)),
                   "partial_s": mx.elapsed_s(r.samples)}
    out = []
    drop = f", drop {factor:g}"
    names = {"mean_e": ("mean |lateral error| through the hairpin", "m"),
             "peak_e": ("peak |lateral error| through the hairpin", "m"),
             "violations_pct": ("samples beyond the lateral bound", "%"),
             "partial_s": ("partial lap time", "s")}
    for key, (text, unit) in names.items():
        pa, pf = p[key]
        out.append(Finding("E4", f"{text}, adaptive{drop}", pa, vals["adaptive"][key], unit,
                           note="paper: turn 2 → turn 9" if key == "partial_s" else ""))
        out.append(Finding("E4", f"{text}, fixed{drop}", pf, vals["fixed"][key], unit))
        out.append(Finding("E4", f"{text}, adaptive − fixed{drop}", pa - pf,
                           vals["adaptive"][key] - vals["fixed"][key], unit, comparison=True))
    return out


def e5(runs: dict[str, RunFrames]) -> list[Finding]:
    """Where the UKF ends from each start, against the truth, and from where along the lap
    the six runs agree."""
    keys = [k for k in runs if k.startswith("E5-")]
    out = []
    below = 0
    finals = {}
    for axle in ("front", "rear"):
        grid, traces, truth = None, [], []
        for key in keys:
            r = runs[key]
            u = r.ukf
            t = u["t_s"].to_numpy()
            s = np.interp(t, r.samples["t_s"], r.samples["s_m"])
            mu = u[f"mu_{axle}_est"].to_numpy()
            grid = s if grid is None else grid
            traces.append(np.interp(grid, s, mu))
            truth.append(float(u[f"mu_{axle}_true"].to_numpy()[-1]))
            finals.setdefault(key, {})[axle] = float(mu[t >= t[-1] - 10.0].mean())
        f = np.asarray([finals[k][axle] for k in keys])
        agree_m = mx.agreement_distance_m(grid, np.vstack(traces), mx.AGREEMENT_MU)
        a = axle[0]
        out += [Finding("E5", f"final μ̂_{a} (last 10 s), spread over the {len(f)} runs "
                        f"({len(E5_STARTS)} starts × 2)", None, float(f.max() - f.min()),
                        note="paper: converges near similar values from every start"),
                Finding("E5", f"final μ̂_{a}, mean − the true μ_{a}", None,
                        float(f.mean() - np.mean(truth)),
                        note=f"true {np.mean(truth):.3f}"),
                Finding("E5", f"distance after which all runs' μ̂_{a} stay within "
                        f"{mx.AGREEMENT_MU}", None, agree_m, "m",
                        note="from the lap's start; the low start sees the least excitation")]
    below = sum(finals[k]["front"] < finals[k]["rear"] for k in keys)
    out.append(Finding("E5", "runs ending with μ̂_f < μ̂_r", None, float(below),
                       note=f"of {len(keys)}; paper: front below rear in all six"))
    return out


def e6(stats: dict[str, dict[str, float]]) -> list[Finding]:
    """The paper's solve-time and iteration statistics beside lapkit's configurations."""
    p = PAPER["E6"]
    out = []
    for name, s in stats.items():
        paper = name == "paper"
        out += [Finding("E6", f"solve time mean, {name}", p["solve_mean_ms"], s["solve_mean_ms"],
                        "ms", note="paper: the car's computer" if paper else ""),
                Finding("E6", f"solve time std, {name}", p["solve_std_ms"], s["solve_std_ms"],
                        "ms"),
                Finding("E6", f"iterations mean, {name}", p["iterations_mean"],
                        s["iterations_mean"]),
                Finding("E6", f"iterations std, {name}", p["iterations_std"],
                        s["iterations_std"])]
    return out


def findings(experiment: ExperimentId, runs: dict[str, RunFrames], place: Placement,
             vehicle, e6_stats=None) -> list[Finding]:
    E = ExperimentId
    if experiment is E.E1:
        return e1(runs, place, vehicle)
    if experiment is E.E2:
        return e2(runs, place)
    if experiment is E.E3:
        return e3(runs)
    if experiment is E.E4:
        return e4(runs, place)
    if experiment is E.E5:
        return e5(runs)
    return e6(e6_stats or {})
