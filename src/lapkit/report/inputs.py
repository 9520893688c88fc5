"""What a report is made of: sessions, the replays made from them, a reference, a calibration.

A replay names the session it was made from by the sha256 of that session's source logs
(``replay.json`` → ``session.sources``) and its track; :func:`load_runs` pairs each replay with
the session that has the same sources and refuses one that matches none (one line, exit 2).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from lapkit.errors import InputError
from lapkit.replay.output import output_paths


@dataclass
class ReplayOutputs:
    """The files of one ``lapkit replay``: per solve, the UKF's estimates and the run's
    numbers (the plans are not needed by a report)."""

    path: Path
    solves: pd.DataFrame
    ukf: pd.DataFrame
    meta: dict[str, Any]

    @property
    def label(self) -> str:
        return f"{self.meta.get('settings', {}).get('config', '?')}"

    @classmethod
    def load(cls, path: str | Path) -> ReplayOutputs:
        """Read ``replay.parquet`` with its ``.ukf.parquet`` and ``.json`` beside it."""
        paths = output_paths(path)
        target = paths["solves"]
        if not target.is_file():
            raise InputError("no such replay file", source=target)
        for key in ("ukf", "meta"):
            if not paths[key].is_file():
                raise InputError(f"no {paths[key].name} beside it (write replays with "
                                 "lapkit replay)", source=target)
        try:
            solves = pd.read_parquet(target)
            ukf = pd.read_parquet(paths["ukf"])
        except Exception as exc:  # pyarrow raises several types for a file that is not Parquet
            raise InputError(f"not a Parquet table ({type(exc).__name__})",
                             source=target) from None
        try:
            meta = json.loads(paths["meta"].read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"unreadable sidecar ({exc})", source=paths["meta"]) from None
        missing = [c for c in ("t_s", "s_m", "plan_wall_ms", "iterations", "success")
                   if c not in solves]
        if missing or "session" not in meta or "overall" not in meta:
            what = ", ".join(missing) if missing else "the sidecar's session and overall"
            raise InputError(f"not a lapkit replay (missing {what})", source=target)
        return cls(path=target, solves=solves, ukf=ukf, meta=meta)


@dataclass
class ReportRun:
    """One session of the report, with the replays made from it (possibly none)."""

    label: str
    path: Path
    session: Any  # lapkit.ingest.Session
    replays: list[ReplayOutputs] = field(default_factory=list)

    @property
    def table(self) -> pd.DataFrame:
        return self.session.table

    @property
    def has_can(self) -> bool:
        cols = ("roadwheel_angle_rad", "engine_torque_nm", "brake_torque_fl_nm")
        return any(c in self.table and self.table[c].notna().any() for c in cols)

    @property
    def has_true_friction(self) -> bool:
        return "true_mu_front" in self.table and self.table["true_mu_front"].notna().any()


def source_hashes(session_meta: dict[str, Any]) -> tuple[str, ...]:
    """The session's identity: the sha256 of its source logs, sorted."""
    return tuple(sorted(s["sha256"] for s in session_meta.get("sources", [])))


def _labels(paths: list[Path]) -> list[str]:
    """Short, unique labels: the file stems, with the parent folder where stems repeat."""
    stems = [p.stem for p in paths]
    return [f"{p.parent.name}/{p.stem}" if stems.count(p.stem) > 1 else p.stem for p in paths]


def load_runs(session_paths: list[Path], replay_paths: list[Path] | None = None
              ) -> list[ReportRun]:
    """Load the sessions and attach each replay to the session it was made from."""
    from lapkit.ingest.session import Session

    if not session_paths:
        raise InputError("no session given")
    runs = []
    for label, path in zip(_labels(list(session_paths)), session_paths, strict=True):
        runs.append(ReportRun(label=label, path=Path(path), session=Session.load(path)))
    tracks = {r.session.meta["track"] for r in runs}
    if len(tracks) > 1:
        raise InputError(f"sessions are on different tracks ({', '.join(sorted(tracks))}); "
                         "a report compares runs on one track", source=runs[1].path)
    by_sources = {source_hashes(r.session.meta): r for r in runs}
    for path in replay_paths or []:
        replay = ReplayOutputs.load(path)
        track = replay.meta.get("track")
        if track is not None and track not in tracks:
            raise InputError(f"replay of a session on {track!r}, the sessions are on "
                             f"{next(iter(tracks))!r}", source=replay.path)
        key = tuple(sorted(replay.meta["session"].get("sources", [])))
        if key not in by_sources:
            raise InputError("replay made from another session (its source logs match none "
                             "of the sessions given)", source=replay.path)
        by_sources[key].replays.append(replay)
    return runs


def load_reference(path: Path | None, track_name: str):
    """The reference lap, checked to be of the sessions' track (or None)."""
    from lapkit.reference import Reference

    if path is None:
        return None
    ref = Reference.load(path)
    track = ref.metadata.get("track")
    if track is not None and track != track_name:
        raise InputError(f"reference of {track!r}, the sessions are on {track_name!r}",
                         source=path)
    return ref
