"""Results on disk as tasks finish: one Parquet part per task, the whole table at the end.

A :class:`ResultStore` is a folder (``OUTPUT.parquet.parts/`` for an output ``OUTPUT.parquet``)
holding ``<key>.ok.parquet`` for a task that gave its value and ``<key>.err.parquet`` for one
that failed (its error in ``task_error``). Each part is written to a temporary file and renamed,
so a crash or a Ctrl-C leaves whole parts only; a rerun skips the keys that have an ``ok`` part
and runs the failed and missing ones again. :meth:`ResultStore.write_table` gathers the parts
of a run's keys, in the run's order, into one Parquet file (temporary file + rename).

A task's value becomes rows: a ``dict`` of scalars one row, a ``pandas.DataFrame`` its rows;
the store adds the ``task_*`` columns (:data:`TASK_COLUMNS`) in front.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path
from urllib.parse import quote, unquote

import pandas as pd

from lapkit.fileio import atomic_path
from lapkit.scale.tasks import TaskOutcome, TaskStatus

#: the columns the store adds to every row: which task, how it ended, its error (None when
#: it gave its value), its wall time on the worker (s), the worker (host:pid) and that
#: worker's peak resident memory (MiB)
TASK_COLUMNS = ("task_key", "task_status", "task_error", "task_wall_s", "task_worker",
                "task_peak_rss_mib")
_OK, _ERR = ".ok.parquet", ".err.parquet"


def parts_dir_for(output: str | Path) -> Path:
    """The store folder of an output table: ``OUTPUT.parts`` beside it."""
    output = Path(output)
    return output.with_name(output.name + ".parts")


def outcome_frame(outcome: TaskOutcome) -> pd.DataFrame:
    """The rows of one outcome: the value's rows (none for a failure) with the task columns."""
    value = outcome.value if outcome.ok else None
    if value is None:
        frame = pd.DataFrame(index=[0])
    elif isinstance(value, pd.DataFrame):
        frame = value.reset_index(drop=True).copy()
    elif isinstance(value, dict):
        frame = pd.DataFrame([value])
    else:
        raise TypeError(f"task {outcome.key}: a stored task must return a dict or a DataFrame, "
                        f"got {type(value).__name__}")
    clash = [c for c in TASK_COLUMNS if c in frame.columns]
    if clash:
        raise TypeError(f"task {outcome.key}: result columns {clash} are reserved")
    task = {"task_key": outcome.key, "task_status": outcome.status.value,
            "task_error": outcome.error, "task_wall_s": outcome.wall_s,
            "task_worker": outcome.worker, "task_peak_rss_mib": outcome.peak_rss_mib}
    for j, (name, v) in enumerate(task.items()):
        frame.insert(j, name, [v] * len(frame))
    if frame.empty:  # a DataFrame value without rows still marks the task as done
        frame = pd.DataFrame({name: [v] for name, v in task.items()})
    return frame


class ResultStore:
    """One Parquet part per finished task in ``folder`` (created on first write)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)

    def _path(self, key: str, suffix: str) -> Path:
        return self.folder / (quote(key, safe="") + suffix)

    def keys(self, status: TaskStatus = TaskStatus.OK) -> set[str]:
        """The keys that have a part of ``status``."""
        suffix = _OK if status is TaskStatus.OK else _ERR
        if not self.folder.is_dir():
            return set()
        return {unquote(p.name[: -len(suffix)]) for p in self.folder.iterdir()
                if p.name.endswith(suffix) and not p.name.startswith(".")}

    def done_keys(self) -> set[str]:
        """Keys whose task gave its value (a rerun skips them)."""
        return self.keys(TaskStatus.OK)

    def write(self, outcome: TaskOutcome) -> Path:
        """Store one outcome (temporary file + rename); an ``ok`` part replaces a failed one."""
        frame = outcome_frame(outcome)
        self.folder.mkdir(parents=True, exist_ok=True)
        target = self._path(outcome.key, _OK if outcome.ok else _ERR)
        fd, tmp = tempfile.mkstemp(prefix=".part-", suffix=".parquet", dir=self.folder)
        os.close(fd)
        try:
            frame.to_parquet(tmp, index=False)
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        if outcome.ok:
            self._path(outcome.key, _ERR).unlink(missing_ok=True)
        return target

    def read(self, key: str) -> pd.DataFrame | None:
        """The stored rows of ``key`` (its ok part, else its failed part), or None."""
        for suffix in (_OK, _ERR):
            path = self._path(key, suffix)
            if path.is_file():
                return pd.read_parquet(path)
        return None

    def table(self, keys: Iterable[str]) -> pd.DataFrame:
        """The rows of ``keys`` in that order (keys without a part are left out)."""
        frames = [f for f in (self.read(k) for k in keys) if f is not None]
        columns = list(TASK_COLUMNS)
        for f in frames:
            columns += [c for c in f.columns if c not in columns]
        if not frames:
            return pd.DataFrame(columns=columns)
        # all-NA columns are dropped before and restored after the concatenation (pandas
        # would otherwise guess their dtype from them)
        out = pd.concat([f.dropna(axis=1, how="all") for f in frames], ignore_index=True,
                        sort=False)
        return out.reindex(columns=columns)

    def write_table(self, keys: Iterable[str], path: str | Path, *,
                    force: bool = False) -> pd.DataFrame:
        """Gather the parts of ``keys`` into the Parquet file ``path`` (temp + rename)."""
        frame = self.table(keys)
        with atomic_path(path, force=force) as tmp:
            frame.to_parquet(tmp, index=False)
        return frame

    def clear(self) -> None:
        """Remove every part (a fresh start, ``--force``)."""
        if self.folder.is_dir():
            shutil.rmtree(self.folder)
