#!/usr/bin/env python3
"""Benchmark of the NMPC solver configurations on one receding-horizon sequence.

    bench/nmpc.py                 # a full Thunderhill West lap (≈ 1,800 solves per config)
    bench/nmpc.py --quick         # the first 300 m
    bench/nmpc.py --json          # one JSON object for machines
    bench/nmpc.py --configs paper,fatrop

1. A closed loop with the model as the plant (``lapkit.nmpc.closed_loop``), driven by the
   "ipopt-warm" configuration along the reference, records the lookahead state of every call.
2. Every configuration then solves that same sequence of initial states in order, each with
   its own warm-start chain, and a tightly converged IPOPT solve ("tight") of each gives the
   objective the others are compared with.
Ratios are against the first row, the paper's configuration (IPOPT + MUMPS, no compilation,
warm start from the previous primal solution, 50 iterations), in the same run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

DEFAULT_CONFIGS = ("paper", "ipopt-warm", "fatrop", "rti-hpipm")


def record_sequence(distance_m: float, s_start: float):
    from lapkit.nmpc import Nmpc
    from lapkit.nmpc.closed_loop import run_closed_loop
    from lapkit.reference import compute_reference
    from lapkit.track import load_track
    from lapkit.vehicle import load_preset

    track, vehicle = load_track("thunderhill_west"), load_preset("lc500")
    reference, _ = compute_reference(track, vehicle)
    ctl = Nmpc(vehicle, track, reference, config="ipopt-warm")
    mu = (vehicle.tyres.mu_front, vehicle.tyres.mu_rear)
    record = run_closed_loop(ctl, reference.states_at([s_start])[0], s_start, distance_m,
                             mu_front=mu[0], mu_rear=mu[1])
    states = record.arrays()["states"]
    from lapkit.model import IX

    margin = ctl.margin_m
    wl, wr = track.at(np.asarray(record.s_m), "width_left_m", "width_right_m")
    e = states[:, IX["e_m"]]
    outside = np.mean((e > wl - margin + 0.05) | (e < -(wr - margin) - 0.05))
    loop = {"distance_m": distance_m, "time_s": record.t_s[-1], "solves": len(record.results),
            "failures": ctl.failures, "fraction_outside_bounds": float(outside),
            "reference_time_s": float(reference.at([s_start + distance_m], "t_s")[0, 0]
                                      - reference.at([s_start], "t_s")[0, 0])}
    return (track, vehicle, reference, mu, list(zip(record.solve_x0, record.solve_s0,
                                                    strict=True)), loop)


def run_config(name, track, vehicle, reference, mu, sequence):
    from lapkit.nmpc import Nmpc

    ctl = Nmpc(vehicle, track, reference, config=name)
    times, iters, statuses, objectives = [], [], [], []
    for x0, s0 in sequence:
        r = ctl.solve_from(x0, s0, mu[0], mu[1])
        times.append(r.solve_time_s)
        iters.append(r.iterations)
        statuses.append(r.status)
        objectives.append(r.objective)
    return {"times": np.array(times), "iterations": np.array(iters), "statuses": statuses,
            "objectives": np.array(objectives), "failures": ctl.failures}


def summarise(name, raw, tight, base_median):
    t = raw["times"] * 1e3
    gap = (raw["objectives"] - tight) / np.abs(tight)
    gap = gap[np.isfinite(gap)]
    return {
        "config": name,
        "median_ms": float(np.median(t)), "p90_ms": float(np.percentile(t, 90)),
        "p99_ms": float(np.percentile(t, 99)), "max_ms": float(np.max(t)),
        "median_iterations": float(np.median(raw["iterations"])),
        "failures": int(raw["failures"]), "solves": len(t),
        "median_objective_gap": float(np.median(np.abs(gap))) if len(gap) else None,
        "max_objective_gap": float(np.max(np.abs(gap))) if len(gap) else None,
        "speedup_vs_paper": None if base_median is None else base_median / float(np.median(t)),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--quick", action="store_true", help="first 300 m only")
    parser.add_argument("--configs", default=",".join(DEFAULT_CONFIGS))
    args = parser.parse_args(argv)
    configs = [c for c in args.configs.split(",") if c]
    if configs[0] != "paper":
        configs.insert(0, "paper")
    start = time.perf_counter()
    distance = 300.0 if args.quick else 2600.0
    track, vehicle, reference, mu, sequence, loop = record_sequence(distance, 50.0)
    print(f"  recorded {len(sequence)} initial states over {distance:.0f} m", file=sys.stderr)
    tight = run_config("tight", track, vehicle, reference, mu, sequence)["objectives"]
    rows, base = [], None
    for name in configs:
        raw = run_config(name, track, vehicle, reference, mu, sequence)
        row = summarise(name, raw, tight, base)
        if name == "paper":
            base = row["median_ms"]
            row["speedup_vs_paper"] = 1.0
        rows.append(row)
        print(f"  {name}: median {row['median_ms']:.1f} ms", file=sys.stderr)
    out = {"benchmark": "nmpc", "track": "thunderhill_west", "closed_loop": loop,
           "rows": rows, "wall_time_s": time.perf_counter() - start}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    header = (f"{'config':<14} {'median':>8} {'p90':>8} {'p99':>8} {'max':>8} {'iter':>5} "
              f"{'fail':>5} {'gap med':>9} {'speedup':>8}")
    print(header)
    print("-" * len(header))
    for r in rows:
        gap = "—" if r["median_objective_gap"] is None else f"{r['median_objective_gap']:.1e}"
        print(f"{r['config']:<14} {r['median_ms']:>7.1f}ms {r['p90_ms']:>7.1f}ms "
              f"{r['p99_ms']:>7.1f}ms {r['max_ms']:>7.1f}ms {r['median_iterations']:>5.0f} "
              f"{r['failures']:>5d} {gap:>9} {r['speedup_vs_paper']:>7.2f}x")
    print(f"\nclosed loop (model plant, ipopt-warm): {loop['time_s']:.2f} s over "
          f"{loop['distance_m']:.0f} m (reference {loop['reference_time_s']:.2f} s), "
          f"{loop['failures']} failed solves, {100 * loop['fraction_outside_bounds']:.1f} % "
          f"of samples outside the bounds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
