"""A task (key + top-level function + keyword arguments) and what became of it.

:func:`execute` is what a worker runs: the function under a clock, its exception caught and
recorded (type and message, one line) so that one failing task never stops the others.
"""

from __future__ import annotations

import enum
import os
import resource
import socket
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

#: the keyword a progress-reporting task function receives (``Task.reports_progress``)
PROGRESS_KWARG = "progress"
#: at most this many progress events per task and second reach the client
PROGRESS_INTERVAL_S = 0.25


class TaskStatus(enum.Enum):
    """How a task ended."""

    OK = "ok"
    FAILED = "failed"  #: the function raised, or its worker died too often (Dask's KilledWorker)


@dataclass(frozen=True)
class Task:
    """One independent unit of work: ``fn(**kwargs)`` on some worker.

    ``key`` names the task uniquely within a run (it is the resume key of a
    :class:`~lapkit.scale.store.ResultStore`); ``fn`` must be a module-level function (workers
    import it by name) and ``kwargs`` and the return value picklable. With a store the return
    value must be a ``dict`` (one row) or a ``pandas.DataFrame``. ``reports_progress``: ``fn``
    takes ``progress=callable(dict)`` (always given) and its calls reach
    ``run_tasks(on_event=...)`` when the caller listens.
    """

    key: str
    fn: Callable[..., Any]
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    reports_progress: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.key, str) or not self.key:
            raise ValueError(f"a task key must be a non-empty string, got {self.key!r}")
        if getattr(self.fn, "__qualname__", "").count("<locals>") or \
                getattr(self.fn, "__name__", "") == "<lambda>":
            raise ValueError(f"task {self.key}: fn must be a module-level function")


@dataclass
class TaskOutcome:
    """What a task gave: its value (``status`` OK) or its error (one line, FAILED), the wall
    time it ran on its worker, which worker (host:pid) and that process's peak resident memory
    so far (MiB; the high-water mark of every task it ran)."""

    key: str
    status: TaskStatus
    value: Any = None
    error: str | None = None
    wall_s: float = float("nan")
    worker: str = ""
    peak_rss_mib: float = float("nan")

    @property
    def ok(self) -> bool:
        return self.status is TaskStatus.OK


def one_line(err: BaseException) -> str:
    """``Type: message`` on one line (the first 500 characters)."""
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text}"[:500]


def peak_rss_mib() -> float:
    """This process's peak resident set size, MiB (Linux reports KiB, macOS bytes)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024


def _throttled(send: Callable[[dict], None]) -> Callable[[dict], None]:
    last = [-1e9]

    def report(payload: dict) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_INTERVAL_S:
            last[0] = now
            send(payload)

    return report


def _ignore(payload: dict) -> None:
    """The progress callback of a task whose caller does not listen."""


def execute(key: str, fn: Callable[..., Any], kwargs: Mapping[str, Any],
            topic: str | None = None, reports_progress: bool = False) -> TaskOutcome:
    """Run one task here (on a worker, or in-process) and never raise: the outcome carries
    the value or the error. A ``reports_progress`` task gets a ``progress`` callback: with
    ``topic`` it publishes ``{"key": key, **payload}`` as a Dask event on that topic (from a
    worker), else it does nothing."""
    kw = dict(kwargs)
    if reports_progress and topic is not None:
        from distributed import get_worker

        worker = get_worker()
        kw[PROGRESS_KWARG] = _throttled(
            lambda payload: worker.log_event(topic, {"key": key, **payload}))
    elif reports_progress:
        kw[PROGRESS_KWARG] = _ignore
    where = f"{socket.gethostname()}:{os.getpid()}"
    t0 = time.perf_counter()
    try:
        value = fn(**kw)
    except Exception as err:  # recorded, the others go on
        return TaskOutcome(key, TaskStatus.FAILED, error=one_line(err),
                           wall_s=time.perf_counter() - t0, worker=where,
                           peak_rss_mib=peak_rss_mib())
    return TaskOutcome(key, TaskStatus.OK, value=value, wall_s=time.perf_counter() - t0,
                       worker=where, peak_rss_mib=peak_rss_mib())
