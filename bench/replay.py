#!/usr/bin/env python3
"""Replay of the two-lap sample log: wall time, real-time factor and solve statistics of each
configuration, in the same run.

    bench/replay.py                       # rti-hpipm serial, ipopt-consistent-c on 2 workers
    bench/replay.py --quick               # the first 600 m only
    bench/replay.py --rows rti-hpipm:1,ipopt-consistent-c:1,ipopt-consistent-c:2
    bench/replay.py --json                # one JSON object

The session is ``sample_logs/thw_adaptive_2laps.mcap`` ingested (186 s, ≈ 3,700 instants at
20 Hz), the reference the cached Thunderhill West lap at μ_lim 0.95. Each row is a whole
``replay_session`` (UKF from the start, NMPC at every instant, prediction errors, statistics)
after one untimed construction of the controller (so that compiled libraries are built
before the clock starts). Targets (issue 13): rti-hpipm ≤ 60 s (≥ 3x real time), the best
converged configuration on 2 workers ≤ 180 s. Wall times on a shared machine: compare ratios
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

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "thw_adaptive_2laps.mcap"
DEFAULT_ROWS = "rti-hpipm:1,ipopt-consistent-c:2"
TARGETS_S = {"rti-hpipm": 60.0, "ipopt-consistent-c": 180.0}


def prepare(tmp: Path):
    from lapkit.ingest import ingest
    from lapkit.reference import ReferenceSettings, compute_reference
    from lapkit.track import load_track
    from lapkit.vehicle import load_preset

    track, vehicle = load_track("thunderhill_west"), load_preset("lc500")
    reference, _ = compute_reference(track, vehicle, ReferenceSettings(mu_limit=0.95))
    session = ingest([LOG], track=track)
    session_path, ref_path = tmp / "session.parquet", tmp / "reference.parquet"
    session.write(session_path)
    reference.save(ref_path)
    return session, reference, vehicle, session_path, ref_path


def run_row(config: str, workers: int, session, reference, vehicle, session_path, ref_path,
            to_s: float | None) -> dict:
    from lapkit.replay import ReplaySettings, replay_session
    from lapkit.replay.session_replay import build_nmpc

    settings = ReplaySettings(config=config, to_s_m=to_s, lap=1 if to_s else None)
    nmpc = build_nmpc(vehicle, session.track, reference, settings)  # builds/loads libraries
    start = time.perf_counter()
    out = replay_session(session, reference, vehicle, settings, session_path=session_path,
                         reference_path=ref_path, vehicle_spec="lc500", workers=workers,
                         nmpc=nmpc if workers == 1 else None)
    wall = time.perf_counter() - start
    ov, ag = out.meta["overall"], out.meta["agreement"]
    return {"config": config, "workers": workers, "solves": ov["solves"],
            "log_s": out.meta["log_seconds"], "wall_s": wall,
            "real_time_factor": out.meta["log_seconds"] / wall,
            "solve_median_ms": ov["solve_ms_median"], "solve_p95_ms": ov["solve_ms_p95"],
            "solve_p99_ms": ov["solve_ms_p99"], "solve_mean_ms": ov["solve_ms_mean"],
            "solve_std_ms": ov["solve_ms_std"], "cpu_median_ms": ov["solve_cpu_ms_median"],
            "iterations_mean": ov["iterations_mean"], "iterations_std": ov["iterations_std"],
            "failures": ov["failures"], "failure_share": ov["failure_share"],
            "longest_gap_m": ov["longest_gap_m"],
            "steer_agreement_median_rad": ag["steer_cmd_rad"]["median"],
            "steer_agreement_p95_rad": ag["steer_cmd_rad"]["p95"],
            "target_s": TARGETS_S.get(config) if to_s is None else None}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default=DEFAULT_ROWS,
                        help="config:workers,... (default %(default)s)")
    parser.add_argument("--quick", action="store_true", help="first 600 m of lap 1 only")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = parser.parse_args(argv)
    rows = [(r.split(":")[0], int(r.split(":")[1]) if ":" in r else 1)
            for r in args.rows.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        session, reference, vehicle, session_path, ref_path = prepare(Path(tmp))
        results = []
        for config, workers in rows:
            results.append(run_row(config, workers, session, reference, vehicle, session_path,
                                   ref_path, 600.0 if args.quick else None))
            print(f"  done {config} x{workers}: {results[-1]['wall_s']:.1f} s",
                  file=sys.stderr)
    base = results[0]["wall_s"]
    for r in results:
        r["wall_ratio_to_first"] = r["wall_s"] / base
        r["meets_target"] = None if r["target_s"] is None else r["wall_s"] <= r["target_s"]
    if args.json:
        print(json.dumps({"bench": "replay", "log": LOG.name, "quick": args.quick,
                          "rows": results}, indent=1))
        return 0
    head = (f"{'config':<22}{'wkr':>4}{'solves':>7}{'wall s':>8}{'x real':>7}{'ratio':>7}"
            f"{'med ms':>8}{'p95':>7}{'p99':>7}{'mean±std ms':>14}{'iter':>11}{'fail %':>7}"
            f"{'gap m':>7}{'steer Δ med/p95 mrad':>22}{'target':>8}")
    print(head)
    for r in results:
        target = "" if r["target_s"] is None else ("met" if r["meets_target"] else "MISSED")
        print(f"{r['config']:<22}{r['workers']:>4}{r['solves']:>7}{r['wall_s']:>8.1f}"
              f"{r['real_time_factor']:>7.2f}{r['wall_ratio_to_first']:>7.2f}"
              f"{r['solve_median_ms']:>8.1f}{r['solve_p95_ms']:>7.1f}{r['solve_p99_ms']:>7.1f}"
              f"{r['solve_mean_ms']:>8.1f}±{r['solve_std_ms']:<5.1f}"
              f"{r['iterations_mean']:>6.1f}±{r['iterations_std']:<4.1f}"
              f"{100 * r['failure_share']:>7.2f}{r['longest_gap_m']:>7.1f}"
              f"{1e3 * r['steer_agreement_median_rad']:>11.2f}/"
              f"{1e3 * r['steer_agreement_p95_rad']:<10.2f}{target:>8}")
    print("paper (section V-A): 31.3 ± 6.7 ms, 15.7 ± 3.1 iterations")
    return 0


if __name__ == "__main__":
    sys.exit(main())
