#!/usr/bin/env python3
"""`lapkit simulate`'s closed loop end to end: wall time, real-time factor and where the time
goes, per NMPC configuration, in the same run.

    bench/simulate.py                 # one Thunderhill West lap with rti-hpipm, and 300 m with
                                      # rti-hpipm and ipopt-warm (the ratio)
    bench/simulate.py --quick         # the 300 m rows only
    bench/simulate.py --rows rti-hpipm:lap,rti-hpipm:lap:process,ipopt-warm:150
    bench/simulate.py --repeat 3      # every row three times, interleaved: medians
    bench/simulate.py --json          # one JSON object

Each row is what `lapkit simulate` does (LC 500, adaptive with the UKF, μ_lim 0.95, nominal
friction, seed 0, from s = 0 with the flying start): the closed loop
(``simulate_closed_loop``), the log (``to_rundata``) and the MCAP written (``write_log``) with
the summary JSON, each timed. ``process``: the NMPC in a second process that overlaps it
with the plant (``SimSettings(nmpc_process=True)``, lapkit.sim.worker) instead of in line.
The controller is built once per row before the clock starts (``build`` column: loading the
compiled libraries; a first run compiles them, never timed); the reference is the cached lap
at μ_lim 0.95. The loop's parts are timed inside it
(``lapkit.stepping.run_loop(timing=...)``): the NMPC plan (lookahead + solve + preparation),
the UKF (its signals and step), the low level, the plant steps and the 100 Hz recording; the
rest is the loop itself. Target (issue 17): one lap with the default controller at ≥ 2× real
time (≤ 45 s for the ≈ 90 s lap) on 2 cores. Wall times on a shared machine: compare ratios
within a run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):  # as lapkit's command line
    os.environ.setdefault(_var, "1")

DEFAULT_ROWS = "rti-hpipm:lap,rti-hpipm:300,rti-hpipm:300:process,ipopt-warm:300"
QUICK_ROWS = "rti-hpipm:300,rti-hpipm:300:process,ipopt-warm:300"
TARGET_REAL_TIME_FACTOR = 2.0  # issue 17: ≥ 2× real time, one lap, the default controller
PARTS = ("plant_s", "record_s", "ukf_s", "nmpc_s", "low_level_s", "loop_other_s",
         "to_rundata_s", "write_s")


def setup():
    from lapkit.reference import ReferenceSettings, compute_reference
    from lapkit.track import load_track
    from lapkit.vehicle import load_preset

    track, vehicle = load_track("thunderhill_west"), load_preset("lc500")
    reference, _ = compute_reference(track, vehicle, ReferenceSettings(mu_limit=0.95))
    return track, vehicle, reference


def run_row(config: str, distance: str, track, vehicle, reference, folder: Path,
            process: bool = False) -> dict:
    from lapkit.logs import write_log
    from lapkit.nmpc import Nmpc, NmpcSettings
    from lapkit.sim.loop import SimSettings, simulate_closed_loop
    from lapkit.sim.record import summarise, to_rundata

    lap = distance == "lap"
    settings = SimSettings(laps=1.0, distance_m=None if lap else float(distance),
                           controller="adaptive", mu_limit=0.95, solver=config, seed=0,
                           nmpc_process=process)
    t0 = time.perf_counter()
    nmpc = Nmpc(vehicle, track, reference,
                NmpcSettings(mu_limit=settings.mu_limit, lookahead_s=settings.latency_s),
                config=config)
    build = time.perf_counter() - t0
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    result = simulate_closed_loop(vehicle, track, reference, settings, nmpc=nmpc,
                                  timing=timing)
    t1 = time.perf_counter()
    run = to_rundata(result, track, vehicle, seed=settings.seed)
    t2 = time.perf_counter()
    out = folder / f"{config}-{distance}{'-process' if process else ''}.mcap"
    write_log(out, run, force=True)
    summary = summarise(result, track, vehicle)
    out.with_name(out.name + ".summary.json").write_text(json.dumps(summary, default=str))
    t3 = time.perf_counter()
    loop = t1 - t0
    sim_s = float(result.samples["t_s"][-1])
    parts = {"plant_s": timing["plant_step"], "record_s": timing["record"],
             "ukf_s": timing["ukf"], "nmpc_s": timing["nmpc"],
             "low_level_s": timing["low_level"], "to_rundata_s": t2 - t1, "write_s": t3 - t2}
    parts["loop_other_s"] = loop - sum(timing[k] for k in ("plant_step", "record", "ukf",
                                                           "nmpc", "low_level"))
    wall = t3 - t0
    plan = result.solves["plan_wall_s"]
    return {"config": config + (" process" if process else ""),
            "nmpc_process": bool(result.meta["nmpc_process"]),
            "distance": "one lap" if lap else f"{float(distance):.0f} m",
            "distance_m": summary["distance_m"], "sim_s": sim_s, "build_s": build,
            "loop_s": loop, "wall_s": wall, "real_time_factor": sim_s / wall,
            "real_time_factor_with_build": sim_s / (wall + build), **parts,
            "plan_median_ms": 1e3 * float(_median(plan)),
            "plan_p95_ms": 1e3 * float(_percentile(plan, 95)),
            "solves": int(plan.size), "failures": int(result.meta["nmpc_failures"]),
            "lap_times_s": summary["lap_times_s"], "mcap_bytes": out.stat().st_size,
            "ticks": round(sim_s / settings.plant_dt_s)}


def _median_row(runs: list[dict]) -> dict:
    """The row of several repeats: the median of every timing, the rest of the first; the
    repeats' wall times kept."""
    import numpy as np

    row = dict(runs[0])
    for key, value in runs[0].items():
        if key.endswith(("_s", "_ms")) and isinstance(value, float) and key != "sim_s":
            row[key] = float(np.median([r[key] for r in runs]))
    row["real_time_factor"] = row["sim_s"] / row["wall_s"]
    row["real_time_factor_with_build"] = row["sim_s"] / (row["wall_s"] + row["build_s"])
    row["repeats"] = len(runs)
    row["wall_s_each"] = [r["wall_s"] for r in runs]
    return row


def _median(a):
    import numpy as np

    return np.median(a)


def _percentile(a, q):
    import numpy as np

    return np.percentile(a, q)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default=None,
                        help=f"config:distance,... (lap or metres; default {DEFAULT_ROWS})")
    parser.add_argument("--quick", action="store_true", help=f"rows {QUICK_ROWS}")
    parser.add_argument("--repeat", type=int, default=1,
                        help="run the rows this many times, interleaved; medians reported")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = parser.parse_args(argv)
    spec = args.rows or (QUICK_ROWS if args.quick else DEFAULT_ROWS)
    rows = [tuple(r.split(":")) for r in spec.split(",") if r]
    track, vehicle, reference = setup()
    runs: list[list[dict]] = [[] for _ in rows]
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(max(args.repeat, 1)):
            for i, (config, distance, *mode) in enumerate(rows):
                runs[i].append(run_row(config, distance, track, vehicle, reference, Path(tmp),
                                       process=mode == ["process"]))
                r = runs[i][-1]
                print(f"  done {r['config']} {r['distance']}: {r['wall_s']:.1f} s wall, "
                      f"{r['real_time_factor']:.2f}x real time, load "
                      f"{os.getloadavg()[0]:.1f}", file=sys.stderr)
    results = [_median_row(rs) for rs in runs]
    base = results[0]["real_time_factor"]
    for r in results:
        r["rtf_ratio_to_first"] = r["real_time_factor"] / base
        same = [o for o in results if o["distance"] == r["distance"]]
        r["rtf_ratio_to_first_same_distance"] = r["real_time_factor"] / same[0]["real_time_factor"]
        r["meets_target"] = (r["real_time_factor"] >= TARGET_REAL_TIME_FACTOR
                             if r["distance"] == "one lap" and r["config"] == "rti-hpipm"
                             else None)
    if args.json:
        print(json.dumps({"bench": "simulate", "track": "thunderhill_west", "rows": results,
                          "target_real_time_factor": TARGET_REAL_TIME_FACTOR}, indent=1))
        return 0
    head = (f"{'config':<18}{'distance':>9}{'sim s':>7}{'wall s':>8}{'x real':>7}{'ratio':>7}"
            f"{'build':>6} | {'plant':>6}{'record':>7}{'ukf':>6}{'nmpc':>7}{'low':>6}"
            f"{'loop':>6}{'rundata':>8}{'write':>6} | {'plan med':>9}{'p95':>6}{'fail':>5}"
            f"{'target':>8}")
    print(head)
    print("-" * len(head))
    for r in results:
        target = "" if r["meets_target"] is None else ("met" if r["meets_target"] else "MISSED")
        print(f"{r['config']:<18}{r['distance']:>9}{r['sim_s']:>7.1f}{r['wall_s']:>8.1f}"
              f"{r['real_time_factor']:>7.2f}{r['rtf_ratio_to_first_same_distance']:>7.3f}"
              f"{r['build_s']:>6.1f} | {r['plant_s']:>6.1f}{r['record_s']:>7.2f}"
              f"{r['ukf_s']:>6.1f}{r['nmpc_s']:>7.1f}{r['low_level_s']:>6.1f}"
              f"{r['loop_other_s']:>6.1f}{r['to_rundata_s']:>8.2f}{r['write_s']:>6.2f} | "
              f"{r['plan_median_ms']:>7.1f}ms{r['plan_p95_ms']:>6.1f}{r['failures']:>5d}"
              f"{target:>8}")
    print("\nwall = loop + to_rundata + write (MCAP + summary JSON), seconds; x real = "
          "simulated / wall; ratio = x real over the first row of the same distance; build = "
          "the controller's construction (cached libraries), not in wall; the parts in "
          "seconds; plan = the whole NMPC call (lookahead, solve, preparation)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
