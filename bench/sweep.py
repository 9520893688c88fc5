#!/usr/bin/env python3
"""Sweep points on Dask: tasks per minute with 1 and 2 local workers, and the scheduler's
overhead per task, in the same run.

    bench/sweep.py                        # 6 points of 300 m, rti-hpipm; 1 and 2 workers
    bench/sweep.py --points 4 --distance 150 --workers 1,2
    bench/sweep.py --json                 # one JSON object

Each point is one ``lapkit sweep`` task (:func:`lapkit.scale.sweep.run_point`: the NMPC built
from the compiled libraries, ``distance`` metres of Thunderhill West in closed loop, its
metrics), seeds 0..N-1. Rows, in this order on the same tasks: ``serial`` (the tasks called in
this process, no Dask), then a fresh local cluster of each worker count. The clock of a Dask
row runs from the first submission to the last result; the cluster's start is timed apart.
Overhead per task = (wall × workers − Σ task wall on the workers) / tasks: the time a worker
spent not running a task (scheduling, transfers, the idle tail of the last tasks), given as a
fraction of the median task; ``busy`` = Σ task wall / (wall × workers), the share of the time the
workers ran a task. ``load`` is the machine's 1-minute load average at the row's start and end
(other processes slow each task, not the scheduling: read ``busy`` for the layer and ``task med
s`` for the machine). ``noop`` rows: 200 empty tasks on one worker, the bare round trip.
Compiled libraries are built (or loaded) once before any clock starts, and every worker imports
the task's modules (its warm-up, ``warm s``, once per worker process) before its row's clock.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):  # as lapkit's command line
    os.environ.setdefault(_var, "1")

NOOP_TASKS = 200
TARGET_OVERHEAD = 0.05  #: the issue's ≤ 5 % of a task's time


def import_task_modules() -> None:
    """What a sweep task imports (once per worker process; its warm-up, timed apart)."""
    import lapkit.nmpc
    import lapkit.reference
    import lapkit.scale.sweep
    import lapkit.sim.loop
    import lapkit.track  # noqa: F401


def noop() -> dict:
    """An empty task (the scheduler's round trip alone)."""
    return {}


def grid_text(points: int, distance_m: float) -> str:
    return (f'track = "thunderhill_west"\nsolver = "rti-hpipm"\ndistance_m = {distance_m}\n'
            f"[grid]\nseed = {list(range(points))}\n")


def warm_up(tasks) -> None:
    """Build or load the compiled libraries (NMPC, plant) before any clock starts."""
    from lapkit.nmpc import Nmpc, NmpcSettings
    from lapkit.sim.plant import CompiledStep, Plant

    kw = tasks[0].kwargs
    Nmpc(kw["vehicle"], kw["track"], kw["reference"], NmpcSettings(mu_limit=0.95),
         config="rti-hpipm")
    CompiledStep(Plant(kw["vehicle"]))


def serial_row(tasks) -> dict:
    from lapkit.scale.tasks import execute

    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    outcomes = [execute(t.key, t.fn, t.kwargs, reports_progress=t.reports_progress)
                for t in tasks]
    wall = time.perf_counter() - t0
    assert all(o.ok for o in outcomes), [o.error for o in outcomes if not o.ok]
    task_s = [o.wall_s for o in outcomes]
    return {"row": "serial", "workers": 1, "tasks": len(tasks), "startup_s": 0.0,
            "warm_up_s": 0.0, "wall_s": wall, "tasks_per_min": 60 * len(tasks) / wall,
            "task_median_s": statistics.median(task_s), "task_sum_s": sum(task_s),
            "overhead_per_task_s": (wall - sum(task_s)) / len(tasks),
            "busy_fraction": sum(task_s) / wall, "load_1min": (load0, os.getloadavg()[0]),
            "peak_rss_mib": max(o.peak_rss_mib for o in outcomes)}


def dask_row(name: str, tasks, workers: int) -> dict:
    from lapkit.scale import ClusterSettings, open_client, run_tasks

    t0 = time.perf_counter()
    with open_client(ClusterSettings(workers=workers)) as client:
        startup = time.perf_counter() - t0
        t1 = time.perf_counter()
        client.run(import_task_modules)  # every worker, before the clock
        warm = time.perf_counter() - t1
        load0 = os.getloadavg()[0]
        run = run_tasks(tasks, client=client)
        load1 = os.getloadavg()[0]
    assert not run.failed, [o.error for o in run.failed]
    task_s = [o.wall_s for o in run.outcomes.values()]
    idle = (run.wall_s * workers - sum(task_s)) / len(tasks)
    return {"row": name, "workers": workers, "tasks": len(tasks), "startup_s": startup,
            "warm_up_s": warm, "wall_s": run.wall_s, "tasks_per_min": 60 * len(tasks) / run.wall_s,
            "task_median_s": statistics.median(task_s), "task_sum_s": sum(task_s),
            "overhead_per_task_s": idle,
            "busy_fraction": sum(task_s) / (run.wall_s * workers), "load_1min": (load0, load1),
            "peak_rss_mib": max(o.peak_rss_mib for o in run.outcomes.values())}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=6, help="points (tasks) per row")
    parser.add_argument("--distance", type=float, default=300.0, help="metres per point")
    parser.add_argument("--workers", default="1,2", help="worker counts, e.g. 1,2")
    parser.add_argument("--no-serial", action="store_true", help="skip the in-process row")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = parser.parse_args(argv)

    import tomllib

    from lapkit.scale import Task
    from lapkit.scale.grid import parse_grid
    from lapkit.scale.sweep import prepare

    grid = parse_grid(tomllib.loads(grid_text(args.points, args.distance)), "bench")
    tasks = prepare(grid)
    warm_up(tasks)
    rows = []
    if not args.no_serial:
        rows.append(serial_row(tasks))
        print(f"  done serial: {rows[-1]['wall_s']:.1f} s", file=sys.stderr)
    for w in (int(x) for x in args.workers.split(",")):
        rows.append(dask_row(f"dask {w}w", tasks, w))
        print(f"  done {w} workers: {rows[-1]['wall_s']:.1f} s", file=sys.stderr)
    noops = [Task(f"noop-{k}", noop) for k in range(NOOP_TASKS)]
    rows.append(dask_row("noop 1w", noops, 1))
    base = next(r for r in rows if r["row"].startswith("dask"))
    for r in rows:
        r["speedup_vs_1w"] = r["tasks_per_min"] / base["tasks_per_min"]
        r["overhead_fraction"] = (r["overhead_per_task_s"] / r["task_median_s"]
                                  if r["row"] != "noop 1w" and r["task_median_s"] > 0
                                  else None)
    dask1 = base
    serial = rows[0] if rows[0]["row"] == "serial" else None
    summary = {
        "overhead_1w_fraction": dask1["overhead_fraction"],
        "overhead_1w_vs_serial_fraction": None if serial is None else
        (dask1["wall_s"] - serial["wall_s"]) / dask1["tasks"] / dask1["task_median_s"],
        "noop_round_trip_ms": 1e3 * rows[-1]["wall_s"] / NOOP_TASKS,
        "target_overhead_fraction": TARGET_OVERHEAD,
    }
    summary["meets_target"] = dask1["overhead_fraction"] <= TARGET_OVERHEAD
    if args.json:
        print(json.dumps({"bench": "sweep", "points": args.points, "distance_m": args.distance,
                          "cores": os.cpu_count(), "rows": rows, "summary": summary},
                         indent=1))
        return 0
    head = (f"{'row':<10}{'wkr':>4}{'tasks':>6}{'start s':>8}{'warm s':>7}{'wall s':>8}"
            f"{'tasks/min':>10}{'× 1w':>8}"
            f"{'task med s':>11}{'overhead/task':>14}{'of task':>8}{'busy':>6}{'peak MiB':>9}"
            f"{'load':>10}")
    print(head)
    for r in rows:
        frac = "" if r["overhead_fraction"] is None else f"{100 * r['overhead_fraction']:.1f} %"
        over = (f"{1e3 * r['overhead_per_task_s']:.1f} ms" if r["row"] == "noop 1w"
                else f"{r['overhead_per_task_s']:.2f} s")
        print(f"{r['row']:<10}{r['workers']:>4}{r['tasks']:>6}{r['startup_s']:>8.1f}"
              f"{r['warm_up_s']:>7.1f}{r['wall_s']:>8.1f}{r['tasks_per_min']:>10.2f}"
              f"{r['speedup_vs_1w']:>8.2f}"
              f"{r['task_median_s']:>11.2f}{over:>14}{frac:>8}{r['busy_fraction']:>6.2f}"
              f"{r['peak_rss_mib']:>9.0f}{r['load_1min'][0]:>5.1f}→{r['load_1min'][1]:<4.1f}")
    vs = summary["overhead_1w_vs_serial_fraction"]
    print(f"scheduler overhead per task on 1 worker: {100 * summary['overhead_1w_fraction']:.2f} %"
          f" of a task (target ≤ 5 %: {'met' if summary['meets_target'] else 'MISSED'})"
          + ("" if vs is None else f"; 1-worker wall against serial: {100 * vs:+.2f} % a task")
          + f"; empty-task round trip {summary['noop_round_trip_ms']:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
