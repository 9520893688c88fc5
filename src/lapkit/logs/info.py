"""``lapkit info``: what a log holds, like ``ros2 bag info``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lapkit.logs.dbc import load_dbc
from lapkit.logs.readers import Progress, read_log


def log_info(path: str | Path, *, dbc: str | Path | None = None,
             progress: Progress | None = None) -> dict[str, Any]:
    """Duration, per-topic type/count/rate, CAN ids seen (data frames) and how many the DBC
    knows; error frames and remote (RTR) frames counted apart."""
    log = read_log(path, progress)
    db = load_dbc(dbc)
    known = {(m.frame_id, bool(m.is_extended_frame)): m.name for m in db.messages}
    topics = []
    t_all = []
    can_ids: dict[int, int] = {}
    remote: dict[int, int] = {}
    error_frames = 0
    for t in sorted(log.topics.values(), key=lambda x: x.name):
        tn = t.log_time_ns[t.log_time_ns > 0]
        dur = (tn.max() - tn.min()) * 1e-9 if tn.size > 1 else 0.0
        t_all.append(tn)
        topics.append({"topic": t.name, "type": t.msgtype, "count": t.count,
                       "rate_hz": (t.count - 1) / dur if dur > 0 else None})
        if "id" in t.columns:
            c_ = t.columns
            err = c_.get("is_error", np.zeros(t.count, bool)).astype(bool)
            rtr = c_.get("is_rtr", np.zeros(t.count, bool)).astype(bool) & ~err
            error_frames += int(err.sum())
            ext = c_.get("is_extended", c_["id"] > 0x7FF).astype(np.int64)
            key = c_["id"].astype(np.int64) | (ext << 32)  # (id, extended) as one number
            for target, sel in ((can_ids, ~err & ~rtr), (remote, rtr)):
                ids, counts = np.unique(key[sel], return_counts=True)
                for i, c in zip(ids.tolist(), counts.tolist(), strict=True):
                    target[i] = target.get(i, 0) + c
    t_cat = np.concatenate(t_all) if t_all else np.zeros(0)
    start = float(t_cat.min() * 1e-9) if t_cat.size else None
    end = float(t_cat.max() * 1e-9) if t_cat.size else None
    return {
        "path": str(log.path), "format": log.format, "bytes": log.size_bytes,
        "sha256": log.sha256, "messages": log.message_count,
        "start_unix_s": start, "end_unix_s": end,
        "duration_s": (end - start) if start is not None else None,
        "topics": topics,
        "can_ids": [{"id": _id(k), "extended": bool(k >> 32), "count": c,
                     "dbc_message": known.get((k & 0xFFFFFFFF, bool(k >> 32)))}
                    for k, c in sorted(can_ids.items())],
        "can_ids_known": sum(1 for k in can_ids if (k & 0xFFFFFFFF, bool(k >> 32)) in known),
        "can_ids_seen": len(can_ids),
        "can_error_frames": error_frames,
        "can_remote_frames": [{"id": _id(k), "count": c} for k, c in sorted(remote.items())],
        "dbc": str(dbc) if dbc else "lapkit_lc500 (shipped)",
        "lost": log.lost, "warnings": log.warnings, "stats": log.stats,
    }


def _id(key: int) -> str:
    """``0x123`` for a standard id, ``0x18ebff00x`` for an extended one (Vector's style)."""
    return hex(key & 0xFFFFFFFF) + ("x" if key >> 32 else "")
