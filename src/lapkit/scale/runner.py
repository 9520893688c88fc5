"""``run_tasks``: submit independent tasks to Dask, gather their outcomes as they finish."""

from __future__ import annotations

import contextlib
import queue
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from lapkit.scale.cluster import ClusterSettings, open_client
from lapkit.scale.store import ResultStore
from lapkit.scale.tasks import Task, TaskOutcome, TaskStatus, execute, one_line

#: how often the client looks for finished tasks and progress events, s
POLL_S = 0.05


@dataclass(frozen=True)
class RunProgress:
    """Passed to ``progress`` after each task: counts so far and the task that just ended."""

    done: int  #: tasks finished (given or failed), resumed ones included
    failed: int
    total: int
    resumed: int  #: tasks skipped because the store had them
    outcome: TaskOutcome | None  #: None for the first call (before any task ran)
    elapsed_s: float


@dataclass
class RunResult:
    """What :func:`run_tasks` did: one outcome per task in the tasks' order (a resumed task's
    value is its stored rows, a DataFrame), how many workers, the wall time from the first
    submission to the last outcome (s) and the time to start or reach the cluster (s)."""

    outcomes: dict[str, TaskOutcome]
    resumed: list[str] = field(default_factory=list)
    workers: int = 0
    wall_s: float = 0.0
    startup_s: float = 0.0

    @property
    def failed(self) -> list[TaskOutcome]:
        return [o for o in self.outcomes.values() if not o.ok]

    def values(self) -> list:
        """The tasks' values in order (None for a failed task)."""
        return [o.value if o.ok else None for o in self.outcomes.values()]


def _gather(future, key: str) -> TaskOutcome:
    """The outcome of a finished future; a future that errored (its worker died too often:
    KilledWorker, or it could not be unpickled) is a failed outcome."""
    if future.status == "finished":
        try:
            return future.result()
        except Exception as err:  # the result could not be brought back
            return TaskOutcome(key, TaskStatus.FAILED, error=one_line(err))
    if future.status == "error":
        return TaskOutcome(key, TaskStatus.FAILED, error=one_line(future.exception()))
    return TaskOutcome(key, TaskStatus.FAILED, error=f"task {future.status}")


def run_tasks(tasks: Sequence[Task], *, workers: int | None = None,
              scheduler: str | None = None, store: ResultStore | None = None,
              progress: Callable[[RunProgress], None] | None = None,
              on_event: Callable[[dict], None] | None = None,
              cluster: ClusterSettings | None = None, client=None) -> RunResult:
    """Run ``tasks`` on Dask and return their outcomes (a failed task is recorded, the rest go
    on; nothing here raises for a task's error).

    ``workers``/``scheduler``: a local cluster of that many processes (default the core
    count) or an existing cluster (``tcp://HOST:8786`` or a scheduler file); ``cluster``
    gives all the settings at once; ``client``: a :class:`distributed.Client` already open
    (from :func:`~lapkit.scale.cluster.open_client`; left open). ``store``: every outcome
    is written to it as it arrives, and tasks whose key it already has are skipped (resume).
    ``progress`` is called in this thread once before the first task and after every task;
    ``on_event`` with the ``{"key": ..., **payload}`` of each ``progress(payload)`` call of a
    task with ``reports_progress`` (throttled to 4 a second per task).
    """
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ValueError(f"duplicate task key {dup!r}")
    settings = cluster or ClusterSettings(workers=workers, scheduler=scheduler)
    done_before = store.done_keys() if store is not None else set()
    resumed = [k for k in keys if k in done_before]
    todo = [t for t in tasks if t.key not in done_before]
    outcomes: dict[str, TaskOutcome] = {}
    for k in resumed:
        rows = store.read(k)
        outcomes[k] = TaskOutcome(k, TaskStatus.OK, value=rows,
                                  wall_s=float(rows["task_wall_s"].iloc[0]),
                                  worker=str(rows["task_worker"].iloc[0]))
    t_start = time.perf_counter()
    n_failed = 0

    def tell(outcome: TaskOutcome | None, elapsed: float) -> None:
        if progress is not None:
            progress(RunProgress(done=len(outcomes), failed=n_failed, total=len(tasks),
                                 resumed=len(resumed), outcome=outcome, elapsed_s=elapsed))

    if not todo:
        tell(None, 0.0)
        return RunResult(_ordered(outcomes, keys), resumed)
    events: queue.SimpleQueue = queue.SimpleQueue()
    topic = f"lapkit-progress-{uuid.uuid4().hex[:12]}"
    reach = contextlib.nullcontext(client) if client is not None else open_client(settings)
    with reach as client:
        startup = time.perf_counter() - t_start
        n_workers = len(client.nthreads())
        if on_event is not None:
            client.subscribe_topic(topic, lambda ev: events.put(ev[1]))
        t0 = time.perf_counter()
        tell(None, 0.0)
        run_id = uuid.uuid4().hex[:8]
        pending = {client.submit(execute, t.key, t.fn, t.kwargs,
                                 topic if on_event is not None else None, t.reports_progress,
                                 key=f"lapkit-{run_id}-{i}", pure=False): t.key
                   for i, t in enumerate(todo)}
        try:
            while pending:
                finished = [f for f in pending if f.done()]
                for f in finished:
                    key = pending.pop(f)
                    outcome = _gather(f, key)
                    f.release()
                    if store is not None:
                        store.write(outcome)
                    outcomes[key] = outcome
                    n_failed += not outcome.ok
                    tell(outcome, time.perf_counter() - t0)
                while on_event is not None:
                    try:
                        on_event(events.get_nowait())
                    except queue.Empty:
                        break
                if not finished:
                    time.sleep(POLL_S)
        finally:
            for f in pending:  # interrupted: what finished is stored, the rest is dropped
                f.cancel()
            if on_event is not None:
                client.unsubscribe_topic(topic)
        wall = time.perf_counter() - t0
    return RunResult(_ordered(outcomes, keys), resumed, n_workers, wall, startup)


def _ordered(outcomes: dict[str, TaskOutcome], keys: list[str]) -> dict[str, TaskOutcome]:
    return {k: outcomes[k] for k in keys if k in outcomes}
