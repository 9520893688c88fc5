"""Ingest speed: MB/s and messages/s of `lapkit.ingest` end to end (read, decode, align,
filter, project, write Parquet) beside a bare `mcap` reader iteration over the same file.

    .venv/bin/python bench/ingest.py [--duration 300] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

from lapkit.ingest import ingest
from lapkit.logs import write_mcap
from lapkit.logs.synthetic import make_run
from lapkit.track import load_track


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=300.0, help="sample run length, s")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args()
    track = load_track("thunderhill_west")
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "sample.mcap"
        write_mcap(path, make_run(track, duration_s=args.duration, seed=0).run)
        size = path.stat().st_size
        t = time.perf_counter()
        with open(path, "rb") as f:
            n = sum(1 for _ in make_reader(f).iter_messages())
        bare = time.perf_counter() - t
        t = time.perf_counter()
        s = ingest([path], track=track)
        s.write(Path(d) / "s.parquet")
        full = time.perf_counter() - t
    res = {"file_mb": size / 1e6, "messages": n, "rows": len(s.table),
           "bare_s": bare, "bare_mb_per_s": size / 1e6 / bare, "bare_msgs_per_s": n / bare,
           "ingest_s": full, "ingest_mb_per_s": size / 1e6 / full,
           "ingest_msgs_per_s": n / full, "ratio": bare / full}
    if args.json:
        print(json.dumps(res))
        return
    print(f"sample MCAP: {res['file_mb']:.1f} MB, {n} messages, {args.duration:g} s of run")
    print(f"{'':24}{'s':>8}{'MB/s':>10}{'msg/s':>12}")
    print(f"{'bare mcap iteration':24}{bare:8.2f}{res['bare_mb_per_s']:10.1f}"
          f"{res['bare_msgs_per_s']:12.0f}")
    print(f"{'lapkit ingest (e2e)':24}{full:8.2f}{res['ingest_mb_per_s']:10.1f}"
          f"{res['ingest_msgs_per_s']:12.0f}")
    print(f"ratio ingest/bare: {100 * res['ratio']:.0f} % (target >= 50 %)")


if __name__ == "__main__":
    main()
