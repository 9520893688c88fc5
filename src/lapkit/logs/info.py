"""``lapkit info``: what a log holds, like ``ros2 bag info``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lapkit.logs.dbc import load_dbc
from lapkit.logs.readers import Progress, read_log


def log_info(path: str | Path, *, dbc: str | Path | None = None,
             progress: Progress | None = None) -> dict[str, Any]:
    """Duration, per-topic type/count/rate, CAN ids seen and how many the DBC knows."""
    log = read_log(path, progress)
    db = load_dbc(dbc)
    known = {m.frame_id: m.name for m in db.messages}
    topics = []
    t_all = []
    can_ids: dict[int, int] = {}
    for t in sorted(log.topics.values(), key=lambda x: x.name):
        tn = t.log_time_ns[t.log_time_ns > 0]
        dur = (tn.max() - tn.min()) * 1e-9 if tn.size > 1 else 0.0
        t_all.append(tn)
        topics.append({"topic": t.name, "type": t.msgtype, "count": t.count,
                       "rate_hz": (t.count - 1) / dur if dur > 0 else None})
        if "id" in t.columns:
            ids, counts = np.unique(t.columns["id"], return_counts=True)
            for i, c in zip(ids.tolist(), counts.tolist(), strict=True):
                can_ids[i] = can_ids.get(i, 0) + c
    t_cat = np.concatenate(t_all) if t_all else np.zeros(0)
    start = float(t_cat.min() * 1e-9) if t_cat.size else None
    end = float(t_cat.max() * 1e-9) if t_cat.size else None
    return {
        "path": str(log.path), "format": log.format, "bytes": log.size_bytes,
        "sha256": log.sha256, "messages": log.message_count,
        "start_unix_s": start, "end_unix_s": end,
        "duration_s": (end - start) if start is not None else None,
        "topics": topics,
        "can_ids": [{"id": hex(i), "count": c, "dbc_message": known.get(i)}
                    for i, c in sorted(can_ids.items())],
        "can_ids_known": sum(1 for i in can_ids if i in known),
        "can_ids_seen": len(can_ids),
        "dbc": str(dbc) if dbc else "lapkit_lc500 (shipped)",
        "lost": log.lost, "warnings": log.warnings, "stats": log.stats,
    }
