#!/usr/bin/env python3
"""Benchmark of the reference OCP: wall time, iterations and lap time per track and step.

    bench/reference.py                  # table: every shipped test track, ds 3 m and 1.5 m
    bench/reference.py --quick          # Thunderhill West only, ds 3 m and 6 m
    bench/reference.py --json           # one JSON object for machines

Every solve bypasses the cache. Ratios are quoted against Thunderhill West at ds 3 m of the
same run (the machine is shared: compare within a run, not across runs).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

TRACKS = ("thunderhill_west", "zandvoort", "mount_panorama")
TARGET_S = 30.0  # issue: Thunderhill West at ds 3 m in under 30 s on 2 cores


def run(tracks, steps) -> list[dict]:
    from lapkit.reference import ReferenceSettings, ReferenceSolveError, solve_min_time
    from lapkit.track import load_track
    from lapkit.vehicle import load_preset

    vehicle = load_preset("lc500")
    rows = []
    for name in tracks:
        track = load_track(name)
        for ds in steps:
            start = time.perf_counter()
            try:
                out = solve_min_time(track, vehicle, ReferenceSettings(ds_m=ds))
                row = {"track": name, "ds_m": ds, "nodes": len(out.s_m),
                       "status": out.status, "iterations": out.iterations,
                       "lap_time_s": out.lap_time_s}
            except ReferenceSolveError as err:
                row = {"track": name, "ds_m": ds, "nodes": None, "status": err.status,
                       "iterations": None, "lap_time_s": None}
            row["wall_time_s"] = time.perf_counter() - start
            rows.append(row)
            print(f"  {name} ds={ds}: {row['wall_time_s']:.1f} s", file=sys.stderr)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true", help="Thunderhill West only")
    args = parser.parse_args(argv)
    tracks = TRACKS[:1] if args.quick else TRACKS
    steps = (3.0, 6.0) if args.quick else (3.0, 1.5)
    rows = run(tracks, steps)
    base = next((r["wall_time_s"] for r in rows
                 if r["track"] == "thunderhill_west" and r["ds_m"] == 3.0), None)
    for r in rows:
        r["wall_ratio_to_thw_ds3"] = None if base is None else r["wall_time_s"] / base
    if args.json:
        print(json.dumps({"benchmark": "reference", "target_thw_ds3_s": TARGET_S,
                          "rows": rows}, indent=2))
        return 0
    header = (f"{'track':<18} {'ds [m]':>6} {'nodes':>6} {'iter':>5} {'lap [s]':>9} "
              f"{'wall [s]':>9} {'ratio':>6}  status")
    print(header)
    print("-" * len(header))
    for r in rows:
        lap = "—" if r["lap_time_s"] is None else f"{r['lap_time_s']:.3f}"
        print(f"{r['track']:<18} {r['ds_m']:>6.1f} {r['nodes'] or '—':>6} "
              f"{r['iterations'] or '—':>5} {lap:>9} {r['wall_time_s']:>9.1f} "
              f"{r['wall_ratio_to_thw_ds3'] or 0:>6.2f}  {r['status']}")
    if base is not None:
        print(f"\nThunderhill West, ds 3 m: {base:.1f} s (target < {TARGET_S:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
