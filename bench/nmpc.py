#!/usr/bin/env python3
"""Benchmark of the NMPC solver configurations on one receding-horizon sequence.

    bench/nmpc.py                 # a full Thunderhill West lap (≈ 1,800 solves per config)
    bench/nmpc.py --quick         # the first 300 m
    bench/nmpc.py --json          # one JSON object for machines
    bench/nmpc.py --configs paper,fatrop-c

1. A closed loop with the model as the plant (``lapkit.nmpc.closed_loop``), driven by the
   "ipopt-warm" configuration along the reference, records the lookahead state of every call.
2. Every configuration is built first — compiled configurations generate and compile their C
   code here (or load it from ``$LAPKIT_CACHE_DIR``) — and solves one untimed call on a
   throw-away controller, so neither compilation nor first-call allocation is timed.
3. Every configuration then solves that same sequence of initial states in order, each with
   its own warm-start chain. The configurations take turns state by state (interleaved), so
   that a change of machine load hits all rows alike; ``--sequential`` runs them one after
   the other instead.
4. A tightly converged IPOPT solve ("tight", tol 1e-9, compiled when a compiler is there: the
   same optimum, faster) of every state gives the objective the others are compared with:
   ``gap = (J − J_tight) / |J_tight|`` over the converged solves.

Times are wall-clock times of the solver call (``PlanResult.solve_time_s``; for the split
RTI, ``rti-hpipm``, its feedback phase); the ``cpu`` column is the process CPU time of the
whole ``solve_from`` call (warm start, parameter filling and the split RTI's preparation for
the next call included), less sensitive to other jobs on the machine. The ``plan`` columns
are the whole ``Nmpc.plan`` call, what a controller (or a replay) pays per step: the
lookahead from the recorded *measured* state (timed; its result is set aside so that every
row solves the same recorded initial states) plus the whole ``solve_from`` call, wall and CPU,
median / p95 / p99. BLAS and OpenMP run single-threaded (``OPENBLAS_NUM_THREADS=1``,
``OMP_NUM_THREADS=1`` unless set).

Ratios are against the first row, the paper's configuration (IPOPT + MUMPS, no compilation,
warm start from the previous primal solution, 50 iterations), in the same run: median of
``paper`` / median of the row (and the same for p99).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
import warnings

# single-threaded BLAS/OpenMP unless told otherwise, before numpy and CasADi load them: on a
# shared 2-core machine OpenBLAS's worker threads make MUMPS's small factorisations ~1.5×
# slower (measured); the same setting holds for every row
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

DEFAULT_CONFIGS = ("paper", "ipopt-warm", "ipopt-warm-c", "ipopt-adaptive-c", "ipopt-compact-c",
                   "ipopt-consistent-c", "fatrop", "fatrop-c", "sqp-gn-hpipm", "rti-hpipm",
                   "rti-hpipm-nosplit")
QUICK_M = 300.0
S_START_M = 50.0


def record_sequence(distance_m: float, s_start: float):
    from lapkit.model import IX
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
    margin = ctl.margin_m
    wl, wr = track.at(np.asarray(record.s_m), "width_left_m", "width_right_m")
    e = states[:, IX["e_m"]]
    outside = np.mean((e > wl - margin + 0.05) | (e < -(wr - margin) - 0.05))
    loop = {"distance_m": distance_m, "time_s": record.t_s[-1], "solves": len(record.results),
            "failures": ctl.failures, "fraction_outside_bounds": float(outside),
            "reference_time_s": float(reference.at([s_start + distance_m], "t_s")[0, 0]
                                      - reference.at([s_start], "t_s")[0, 0])}
    return (track, vehicle, reference, mu,
            list(zip(record.solve_x0, record.solve_s0, record.measured_x, record.measured_s,
                     strict=True)), loop)


def resolve(name: str):
    """A preset by name; ``tight`` is compiled when a compiler is available."""
    from lapkit.codegen import find_compiler
    from lapkit.nmpc.settings import PRESETS

    config = PRESETS[name]
    if name == "tight" and find_compiler() is not None:
        config = dataclasses.replace(config, compiled=True)
    return config


def build(name, track, vehicle, reference, mu, sequence):
    """The controller of one configuration, compiled and warmed up (nothing here is timed)."""
    from lapkit.nmpc import Nmpc

    config = resolve(name)
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warm = Nmpc(vehicle, track, reference, config=config)  # compiles (or loads) here
    setup_s = time.perf_counter() - start
    for w in caught:
        print(f"  warning: {w.message}", file=sys.stderr)
    x0, s0, xm, sm = sequence[0]
    warm.lookahead(xm, sm, mu[0], mu[1])  # first-call allocations, untimed
    warm.solve_from(x0, s0, mu[0], mu[1])
    ctl = Nmpc(vehicle, track, reference, config=config)  # a fresh warm-start chain
    compiled = bool(getattr(ctl.backend, "compiled", config.compiled))
    return ctl, {"setup_s": setup_s, "compiled": compiled}


def run(controllers: dict, mu, sequence, interleaved: bool = True) -> dict:
    raw = {name: {"times": [], "cpu": [], "iterations": [], "statuses": [], "objectives": [],
                  "preparation": [], "plan": [], "plan_cpu": [], "lookahead": [],
                  "functions": {}} for name in controllers}

    def one(name, x0, s0, x_measured, s_measured):
        ctl = controllers[name]
        # the plan call is the lookahead and solve_from (Nmpc.plan); the lookahead's own
        # result is set aside so that every row solves the recorded initial state
        wall, cpu_la = time.perf_counter(), time.process_time()
        ctl.lookahead(x_measured, s_measured, mu[0], mu[1])
        lookahead_s, cpu_la = time.perf_counter() - wall, time.process_time() - cpu_la
        wall, cpu = time.perf_counter(), time.process_time()
        r = ctl.solve_from(x0, s0, mu[0], mu[1])
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        out = raw[name]
        out["plan"].append(lookahead_s + wall)
        out["plan_cpu"].append(cpu_la + cpu)
        out["lookahead"].append(lookahead_s)
        out["times"].append(r.solve_time_s)
        out["preparation"].append(r.preparation_time_s)  # split RTI: after the call
        out["cpu"].append(cpu)
        out["iterations"].append(r.iterations)
        out["statuses"].append(r.status)
        out["objectives"].append(r.objective if r.success else np.nan)
        solver = getattr(ctl.backend, "solver", None)  # an nlpsol: time in its functions
        if solver is not None:
            stats = solver.stats()
            for key, value in stats.items():
                if key.startswith("t_wall_nlp_"):
                    fn = key[len("t_wall_"):]
                    acc = out["functions"].setdefault(fn, [0.0, 0])
                    acc[0] += value
                    acc[1] += stats.get(f"n_call_{fn}", 0)

    if interleaved:
        for i, state in enumerate(sequence):
            for name in controllers:
                one(name, *state)
            if (i + 1) % 100 == 0:
                print(f"  {i + 1}/{len(sequence)} states", file=sys.stderr)
    else:
        for name in controllers:
            for state in sequence:
                one(name, *state)
            print(f"  {name} done", file=sys.stderr)
    for name, out in raw.items():
        for key in ("times", "cpu", "iterations", "objectives", "preparation", "plan",
                    "plan_cpu", "lookahead"):
            out[key] = np.asarray(out[key], dtype=float)
        out["failures"] = controllers[name].failures
    return raw


def summarise(name, raw, tight, base, info):
    t = raw["times"] * 1e3
    gap = (raw["objectives"] - tight) / np.abs(tight)
    gap = np.abs(gap[np.isfinite(gap)])
    iterations = max(float(np.sum(raw["iterations"])), 1.0)
    functions = {fn: {"ms_per_iteration": 1e3 * total / iterations,
                      "calls_per_iteration": calls / iterations}
                 for fn, (total, calls) in sorted(raw["functions"].items())}
    row = {
        "config": name, "compiled": info["compiled"], "setup_s": info["setup_s"],
        "median_ms": float(np.median(t)), "p90_ms": float(np.percentile(t, 90)),
        "p99_ms": float(np.percentile(t, 99)), "max_ms": float(np.max(t)),
        "mean_ms": float(np.mean(t)), "std_ms": float(np.std(t)),
        # split RTI: the call is the feedback phase; this adds the preparation run after it
        "median_with_preparation_ms": float(np.median(t + raw["preparation"] * 1e3)),
        "cpu_median_ms": float(np.median(raw["cpu"]) * 1e3),
        # the whole Nmpc.plan call: lookahead + solve_from (preparation included)
        "plan_median_ms": float(np.median(raw["plan"]) * 1e3),
        "plan_p95_ms": float(np.percentile(raw["plan"], 95) * 1e3),
        "plan_p99_ms": float(np.percentile(raw["plan"], 99) * 1e3),
        "plan_cpu_median_ms": float(np.median(raw["plan_cpu"]) * 1e3),
        "plan_cpu_p95_ms": float(np.percentile(raw["plan_cpu"], 95) * 1e3),
        "plan_cpu_p99_ms": float(np.percentile(raw["plan_cpu"], 99) * 1e3),
        "lookahead_median_ms": float(np.median(raw["lookahead"]) * 1e3),
        "median_iterations": float(np.median(raw["iterations"])),
        "failures": int(raw["failures"]), "solves": len(t),
        "median_objective_gap": float(np.median(gap)) if len(gap) else None,
        "p99_objective_gap": float(np.percentile(gap, 99)) if len(gap) else None,
        "max_objective_gap": float(np.max(gap)) if len(gap) else None,
        "ms_per_iteration": float(np.sum(t) / iterations),
    }
    if functions:  # interior point: function evaluations against the solver's own algebra
        row["functions_ms_per_iteration"] = sum(f["ms_per_iteration"]
                                                for f in functions.values())
        row["functions"] = functions
    if base is None:
        row["speedup_median"] = row["speedup_p99"] = row["speedup_cpu"] = 1.0
        row["speedup_plan"] = 1.0
    else:
        row["speedup_median"] = base["median_ms"] / row["median_ms"]
        row["speedup_cpu"] = base["cpu_median_ms"] / row["cpu_median_ms"]
        row["speedup_p99"] = base["p99_ms"] / row["p99_ms"]
        row["speedup_plan"] = base["plan_median_ms"] / row["plan_median_ms"]
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--quick", action="store_true", help=f"first {QUICK_M:.0f} m only")
    parser.add_argument("--distance", type=float, help="metres from s = 50 m (default: a lap)")
    parser.add_argument("--configs", default=",".join(DEFAULT_CONFIGS))
    parser.add_argument("--sequential", action="store_true",
                        help="one configuration after the other (default: interleaved)")
    args = parser.parse_args(argv)
    configs = [c for c in args.configs.split(",") if c]
    if configs[0] != "paper":
        configs = ["paper", *[c for c in configs if c != "paper"]]
    start = time.perf_counter()
    from lapkit.track import load_track

    lap = load_track("thunderhill_west").length_m
    distance = args.distance or (QUICK_M if args.quick else lap - S_START_M - 10.0)
    track, vehicle, reference, mu, sequence, loop = record_sequence(distance, S_START_M)
    print(f"  recorded {len(sequence)} initial states over {distance:.0f} m", file=sys.stderr)
    controllers, infos = {}, {}
    for name in [*configs, "tight"]:
        controllers[name], infos[name] = build(name, track, vehicle, reference, mu, sequence)
        print(f"  built {name} ({infos[name]['setup_s']:.1f} s, "
              f"{'compiled' if infos[name]['compiled'] else 'interpreted'})", file=sys.stderr)
    tight_ctl = {"tight": controllers.pop("tight")}
    raw = run(controllers, mu, sequence, interleaved=not args.sequential)
    tight = run(tight_ctl, mu, sequence)["tight"]["objectives"]
    rows, base = [], None
    for name in configs:
        row = summarise(name, raw[name], tight, base, infos[name])
        base = base or row
        rows.append(row)
    out = {"benchmark": "nmpc", "track": "thunderhill_west", "s_start_m": S_START_M,
           "distance_m": distance, "interleaved": not args.sequential, "closed_loop": loop,
           "tight_failures": int(np.sum(~np.isfinite(tight))), "rows": rows,
           "wall_time_s": time.perf_counter() - start}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(format_table(rows))
    print()
    for r in rows:
        if "functions" in r:
            parts = ", ".join(f"{fn[4:]} {f['ms_per_iteration']:.2f}"
                              for fn, f in r["functions"].items()
                              if f["ms_per_iteration"] >= 0.005)
            print(f"{r['config']:<18} {r['ms_per_iteration']:.2f} ms/iteration, of which "
                  f"functions {r['functions_ms_per_iteration']:.2f} ({parts})")
    print(f"\n{len(sequence)} solves per configuration over {distance:.0f} m; objective gap to "
          f"the tight IPOPT solve (tol 1e-9; {out['tight_failures']} not converged)")
    print(f"closed loop (model plant, ipopt-warm): {loop['time_s']:.2f} s over "
          f"{loop['distance_m']:.0f} m (reference {loop['reference_time_s']:.2f} s), "
          f"{loop['failures']} failed solves, {100 * loop['fraction_outside_bounds']:.1f} % "
          f"of samples outside the bounds")
    return 0


def format_table(rows) -> str:
    header = (f"{'config':<18} {'median':>8} {'p90':>8} {'p99':>8} {'max':>8} {'iter':>5} "
              f"{'fail':>5} {'gap med':>8} {'gap p99':>8} {'×median':>8} {'×p99':>6} {'cpu':>7} "
              f"{'×cpu':>6} {'plan':>7} {'p95':>7} {'p99':>7} {'plan cpu':>8} {'×plan':>6}")
    lines = [header, "-" * len(header)]
    for r in rows:
        def gap(v):
            return "—" if v is None else f"{v:.0e}"

        lines.append(
            f"{r['config']:<18} {r['median_ms']:>6.1f}ms {r['p90_ms']:>6.1f}ms "
            f"{r['p99_ms']:>6.1f}ms {r['max_ms']:>6.1f}ms {r['median_iterations']:>5.0f} "
            f"{r['failures']:>5d} {gap(r['median_objective_gap']):>8} "
            f"{gap(r['p99_objective_gap']):>8} {r['speedup_median']:>7.2f}x "
            f"{r['speedup_p99']:>5.2f}x {r['cpu_median_ms']:>5.1f}ms {r['speedup_cpu']:>5.2f}x "
            f"{r['plan_median_ms']:>5.1f}ms {r['plan_p95_ms']:>5.1f}ms "
            f"{r['plan_p99_ms']:>5.1f}ms {r['plan_cpu_median_ms']:>6.1f}ms "
            f"{r['speedup_plan']:>5.2f}x")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
