#!/usr/bin/env python3
"""Closed-loop lap of the NMPC configurations (model as plant): lap time and solve times.

    bench/nmpc_closed_loop.py                   # a full Thunderhill West lap per config
    bench/nmpc_closed_loop.py --quick           # 400 m from s = 50 m
    bench/nmpc_closed_loop.py --json            # one JSON object for machines
    bench/nmpc_closed_loop.py --configs sqp-gn-hpipm,rti-hpipm

Every configuration drives the same distance from the same initial state (the reference at
the start) with ``lapkit.nmpc.closed_loop.run_closed_loop``: the controller at 20 Hz, the
plant (the 11-state model, SDIRK2 in time) at 10 ms. The first configuration is the
converged one the others are compared with (issue #4: the real-time iteration's lap within
0.5 % of the converged controller's). Solve times are wall-clock on a shared machine:
compare within a run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

DEFAULT_CONFIGS = ("sqp-gn-hpipm", "rti-hpipm", "rti-hpipm-nosplit")
RTI_TARGET_RATIO = 1.005  # issue #4: within 0.5 % of the converged controller's lap time


def setup():
    from lapkit.reference import compute_reference
    from lapkit.track import load_track
    from lapkit.vehicle import load_preset

    track, vehicle = load_track("thunderhill_west"), load_preset("lc500")
    reference, _ = compute_reference(track, vehicle)
    return track, vehicle, reference


def run_config(name, track, vehicle, reference, s_start, distance_m):
    from lapkit.model import IX
    from lapkit.nmpc import Nmpc
    from lapkit.nmpc.closed_loop import run_closed_loop

    ctl = Nmpc(vehicle, track, reference, config=name)
    mu = (vehicle.tyres.mu_front, vehicle.tyres.mu_rear)
    start = time.perf_counter()
    record = run_closed_loop(ctl, reference.states_at([s_start])[0], s_start, distance_m,
                             mu_front=mu[0], mu_rear=mu[1])
    wall = time.perf_counter() - start
    states = record.arrays()["states"]
    s = np.asarray(record.s_m)
    wl, wr = track.at(s, "width_left_m", "width_right_m")
    e = states[:, IX["e_m"]]
    # outside the asphalt, and more than 5 cm beyond the (soft) bounds of the NMPC
    outside_track = np.mean((e > wl) | (e < -wr))
    margin = ctl.margin_m
    outside_bounds = np.mean((e > wl - margin + 0.05) | (e < -(wr - margin) - 0.05))
    t = np.array([r.solve_time_s for r in record.results]) * 1e3
    # split RTI: solve_time_s is the feedback phase; the preparation runs after the call
    total = t + np.array([r.preparation_time_s for r in record.results]) * 1e3
    iters = np.array([r.iterations for r in record.results])
    finished = s[-1] - s_start >= distance_m
    row = {"config": name, "finished": bool(finished),
           "distance_m": float(s[-1] - s_start), "lap_time_s": float(record.t_s[-1]),
           "reference_time_s": float(reference.at([s_start + distance_m], "t_s")[0, 0]
                                     - reference.at([s_start], "t_s")[0, 0]),
           "solves": len(t), "failures": int(ctl.failures),
           "median_ms": float(np.median(t)), "p90_ms": float(np.percentile(t, 90)),
           "p99_ms": float(np.percentile(t, 99)), "max_ms": float(np.max(t)),
           "median_with_preparation_ms": float(np.median(total)),
           "median_iterations": float(np.median(iters)),
           "fraction_outside_track": float(outside_track),
           "fraction_outside_bounds": float(outside_bounds), "wall_time_s": wall}
    profile = getattr(ctl.backend, "profile", None)
    if profile is not None:
        row["profile"] = profile.as_dict()
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--quick", action="store_true", help="400 m only")
    parser.add_argument("--configs", default=",".join(DEFAULT_CONFIGS),
                        help="comma-separated presets; the first is the converged baseline")
    args = parser.parse_args(argv)
    configs = [c for c in args.configs.split(",") if c]
    start = time.perf_counter()
    track, vehicle, reference = setup()
    s_start = 50.0
    distance = 400.0 if args.quick else float(track.length_m)
    rows = []
    for name in configs:
        row = run_config(name, track, vehicle, reference, s_start, distance)
        rows.append(row)
        print(f"  {name}: {row['lap_time_s']:.3f} s, median {row['median_ms']:.1f} ms",
              file=sys.stderr)
    base = rows[0]["lap_time_s"] if rows and rows[0]["finished"] else None
    for row in rows:
        row["ratio_to_converged"] = (row["lap_time_s"] / base
                                     if base is not None and row["finished"] else None)
    out = {"benchmark": "nmpc_closed_loop", "track": "thunderhill_west", "s_start_m": s_start,
           "distance_m": distance, "baseline": configs[0], "rows": rows,
           "rti_target_ratio": RTI_TARGET_RATIO, "wall_time_s": time.perf_counter() - start}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    header = (f"{'config':<18} {'time':>8} {'ratio':>7} {'median':>8} {'p90':>8} {'p99':>8} "
              f"{'max':>8} {'+prep':>8} {'iter':>5} {'fail':>5} {'off trk':>8} {'off bnd':>8}")
    print(header)
    print("-" * len(header))
    for r in rows:
        ratio = "—" if r["ratio_to_converged"] is None else f"{r['ratio_to_converged']:.4f}"
        lap = f"{r['lap_time_s']:.3f}s" + ("" if r["finished"] else "*")
        print(f"{r['config']:<18} {lap:>8} {ratio:>7} {r['median_ms']:>6.1f}ms "
              f"{r['p90_ms']:>6.1f}ms {r['p99_ms']:>6.1f}ms {r['max_ms']:>6.1f}ms "
              f"{r['median_with_preparation_ms']:>6.1f}ms {r['median_iterations']:>5.0f} "
              f"{r['failures']:>5d} "
              f"{100 * r['fraction_outside_track']:>7.2f}% "
              f"{100 * r['fraction_outside_bounds']:>7.2f}%")
    for r in rows:
        prof = r.get("profile")
        if prof and prof["calls"]:
            per = {k[:-2]: 1e3 * prof[k] / prof["calls"] for k in
                   ("newton_s", "linearise_s", "qp_s", "merit_s", "other_s")}
            print(f"{r['config']}: per call " + ", ".join(f"{k} {v:.1f} ms" for k, v in
                                                        per.items())
                  + f"; {prof['iterations'] / prof['calls']:.2f} SQP iterations, "
                  f"{prof['backtracks']} backtracks, {prof['full_solves']} full solves, "
                  f"{prof['feedbacks']} of {r['solves']} calls answered by the feedback phase")
    print(f"\n{distance:.0f} m from s = {s_start:.0f} m (reference "
          f"{rows[0]['reference_time_s']:.3f} s); ratio against {configs[0]}; "
          f"* = stopped early; off trk = samples off the asphalt, off bnd = > 5 cm beyond the "
          f"NMPC's soft bounds; median etc. = the call (split RTI: its feedback phase), +prep = "
          f"median of the call plus the preparation run after it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
