#!/usr/bin/env python3
"""``lapkit report`` speed and size: the two-lap sample session with one replay (issue 14's
target: ≤ 20 s for HTML and PDF), against HTML only and against both sample sessions with
their replays, in the same run.

    bench/report.py                 # the files commands/demo wrote to out/demo/
    bench/report.py --repeat 5      # medians of five (default three)
    bench/report.py --json          # one JSON object

Each row loads the inputs, builds every figure and table and writes the report(s) to a
temporary folder; wall times are medians (a shared machine: compare the ratios).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "out" / "demo"
TARGET_S = 20.0


def inputs(folder: Path) -> dict[str, Path]:
    files = {"two_laps": folder / "thw_adaptive_2laps.parquet",
             "two_laps_replay": folder / "thw_adaptive_2laps.replay.parquet",
             "muinit": folder / "thw_adaptive_muinit085.parquet",
             "muinit_replay": folder / "thw_adaptive_muinit085.replay.parquet",
             "reference": folder / "reference.parquet"}
    missing = [p.name for p in files.values() if not p.is_file()]
    if missing:
        sys.exit(f"bench/report.py: {folder} lacks {', '.join(missing)}; run commands/demo")
    return files


def run_row(sessions, replays, reference, pdf: bool, out: Path) -> dict:
    from lapkit.report import build_report, load_reference, load_runs, write_report

    start = time.perf_counter()
    runs = load_runs(sessions, replays)
    ref = load_reference(reference, runs[0].session.meta["track"])
    loaded = time.perf_counter()
    report = build_report(runs, ref, reference_path=reference)
    built = time.perf_counter()
    paths = write_report(report, out, pdf=pdf, force=True)
    done = time.perf_counter()
    report.close()
    return {"wall_s": done - start, "load_s": loaded - start, "figures_s": built - loaded,
            "write_s": done - built,
            "bytes": sum(p.stat().st_size for p in paths.values())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=Path, default=DEMO, help="folder of commands/demo's files")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    f = inputs(args.inputs)
    rows = {"2 laps + replay, HTML": ([f["two_laps"]], [f["two_laps_replay"]], False),
            "2 laps + replay, HTML + PDF": ([f["two_laps"]], [f["two_laps_replay"]], True),
            "both sessions + replays, HTML + PDF": ([f["two_laps"], f["muinit"]],
                                                    [f["two_laps_replay"],
                                                     f["muinit_replay"]], True)}
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (sessions, replays, pdf) in rows.items():
            runs = [run_row(sessions, replays, f["reference"], pdf, Path(tmp) / "r.html")
                    for _ in range(args.repeat)]
            results[name] = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    base = results["2 laps + replay, HTML"]["wall_s"]
    target_row = results["2 laps + replay, HTML + PDF"]
    summary = {"rows": results, "repeat": args.repeat, "target_s": TARGET_S,
               "target_met": target_row["wall_s"] <= TARGET_S,
               "ratios_to_html_only": {k: v["wall_s"] / base for k, v in results.items()}}
    if args.json:
        print(json.dumps(summary, indent=1))
        return
    print(f"lapkit report, medians of {args.repeat} (target: 2 laps + replay with PDF "
          f"≤ {TARGET_S:.0f} s)")
    print(f"{'row':40s} {'wall s':>7s} {'load':>6s} {'figures':>8s} {'write':>6s} "
          f"{'MB':>5s} {'× HTML':>7s}")
    for name, r in results.items():
        print(f"{name:40s} {r['wall_s']:7.2f} {r['load_s']:6.2f} {r['figures_s']:8.2f} "
              f"{r['write_s']:6.2f} {r['bytes'] / 1e6:5.2f} "
              f"{summary['ratios_to_html_only'][name]:7.2f}")
    print(f"target {'met' if summary['target_met'] else 'NOT met'}: "
          f"{target_row['wall_s']:.1f} s")


if __name__ == "__main__":
    main()
