"""lapkit's one execution layer: independent tasks on Dask's distributed scheduler.

Every batch command (``lapkit replay --workers``, ``lapkit sweep``, ``lapkit reproduce``)
builds a list of :class:`Task` and hands it to :func:`run_tasks`::

    from lapkit.scale import ResultStore, Task, run_tasks

    def one_point(*, mu_limit: float, seed: int) -> dict:       # module level, picklable
        ...
        return {"mu_limit": mu_limit, "lap_time_s": ...}         # a dict (one row) or a DataFrame

    tasks = [Task(f"mu{m}-seed{s}", one_point, {"mu_limit": m, "seed": s})
             for m in (0.9, 0.95) for s in range(4)]
    run = run_tasks(tasks, workers=2)                            # a LocalCluster of 2 processes
    run = run_tasks(tasks, scheduler="tcp://HOST:8786")          # an existing cluster
    run = run_tasks(tasks, scheduler="scheduler.json")           # ... by its scheduler file
    run.outcomes["mu0.9-seed0"].value, run.failed                # per task: value or error

    store = ResultStore("study.parquet.parts")                   # written as tasks finish
    run = run_tasks(tasks, workers=2, store=store)               # a rerun skips what is stored
    store.write_table([t.key for t in tasks], "study.parquet")   # the table, temp + rename

- Where: ``workers=N`` starts a :class:`distributed.LocalCluster` of N worker *processes*
  (default: the core count), one thread each, BLAS/OpenMP single-threaded, this process's
  ``LAPKIT_CACHE_DIR``; ``scheduler=`` connects to a running cluster instead (unreachable:
  one-line :class:`lapkit.errors.InputError` after 5 s). :class:`ClusterSettings` holds both.
- A task's exception is caught on its worker and recorded (:class:`TaskOutcome`, status
  FAILED, ``Type: message``); the others go on. A worker that dies (killed, out of memory)
  has its tasks rerun elsewhere by Dask; a task that kills three workers is FAILED
  (``KilledWorker``).
- ``store=``: one Parquet part per task as it finishes, temporary file + rename; failed
  tasks are stored with their error and run again on the next call, given ones are skipped.
- ``progress=callable(RunProgress)``: called after every task (done/failed/total). A task
  built with ``reports_progress=True`` receives ``progress=callable(dict)``; its calls arrive
  at ``run_tasks(on_event=...)`` as ``{"key": ..., **payload}`` (4 a second at most).

Modules: :mod:`~lapkit.scale.tasks` (Task, outcome, the worker-side wrapper),
:mod:`~lapkit.scale.cluster` (local or remote cluster), :mod:`~lapkit.scale.store`
(Parquet parts, resume), :mod:`~lapkit.scale.runner` (:func:`run_tasks`),
:mod:`~lapkit.scale.grid` and :mod:`~lapkit.scale.sweep` (``lapkit sweep``). docs/scale.md
has the cluster recipes and the measured cost of a task.
"""

from lapkit.scale.cluster import ClusterSettings, default_workers, open_client
from lapkit.scale.runner import RunProgress, RunResult, run_tasks
from lapkit.scale.store import TASK_COLUMNS, ResultStore, parts_dir_for
from lapkit.scale.tasks import Task, TaskOutcome, TaskStatus

__all__ = ["TASK_COLUMNS", "ClusterSettings", "ResultStore", "RunProgress", "RunResult", "Task",
           "TaskOutcome", "TaskStatus", "default_workers", "open_client", "parts_dir_for",
           "run_tasks"]
