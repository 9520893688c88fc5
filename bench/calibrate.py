#!/usr/bin/env python3
"""``lapkit calibrate`` speed on the two-lap sample session (186 s, 18,600 rows at 100 Hz):
k alone, the tyres alone and both, in the same run (issue 15's target: k and tyres ≤ 30 s on
2 cores).

    bench/calibrate.py               # medians of three
    bench/calibrate.py --repeat 1
    bench/calibrate.py --json        # one JSON object
    bench/calibrate.py --with-ukf    # adds k + tyres + ukf, run once (≈ 3 min; target ≤ 5 min)

The session is ingested once, untimed; each row is a whole ``calibrate`` call (signals,
fits, no writing).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "thw_adaptive_2laps.mcap"
TARGET_S = 30.0


def main() -> None:
    from lapkit.calibrate import Part, calibrate
    from lapkit.ingest import ingest
    from lapkit.vehicle import load_preset

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--with-ukf", action="store_true")
    args = ap.parse_args()
    session = ingest([LOG], track="thunderhill_west")
    vehicle = load_preset("lc500")
    rows = {"k": {Part.K}, "tyres": {Part.TYRES}, "k + tyres": {Part.K, Part.TYRES}}
    if args.with_ukf:
        rows["k + tyres + ukf"] = set(Part)
    results = {}
    for name, parts in rows.items():
        times, fits = [], None
        for _ in range(1 if Part.UKF in parts else args.repeat):
            start = time.perf_counter()
            res = calibrate([("two_laps", session)], vehicle, base="lc500", parts=parts)
            times.append(time.perf_counter() - start)
            fits = {f.key: f.value for f in res.fits if not f.key.startswith("ukf.")}
        results[name] = {"wall_s": statistics.median(times), "fits": fits}
    base = results["k"]["wall_s"]
    both = results["k + tyres"]["wall_s"]
    summary = {"rows": results, "repeat": args.repeat, "target_s": TARGET_S,
               "target_met": both <= TARGET_S,
               "ratios_to_k": {k: v["wall_s"] / base for k, v in results.items()}}
    if args.json:
        print(json.dumps(summary, indent=1))
        return
    print(f"lapkit calibrate on the two-lap sample session, medians of {args.repeat}")
    print(f"{'row':12s} {'wall s':>8s} {'× k':>6s}  fitted")
    for name, r in results.items():
        fitted = ", ".join(f"{k.split('.')[-1]} {v:.4g}" for k, v in r["fits"].items()
                           if v is not None)
        print(f"{name:12s} {r['wall_s']:8.2f} {summary['ratios_to_k'][name]:6.2f}  {fitted}")
    print(f"target (k + tyres ≤ {TARGET_S:.0f} s) {'met' if summary['target_met'] else 'NOT met'}"
          f": {both:.1f} s")


if __name__ == "__main__":
    main()
