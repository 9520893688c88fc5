"""The execution layer on a real local cluster: values, failures, resume, progress, errors."""

from __future__ import annotations

import json
import socket
import time

import pandas as pd
import pytest

from lapkit.errors import InputError
from lapkit.scale import (
    TASK_COLUMNS,
    ClusterSettings,
    ResultStore,
    Task,
    TaskOutcome,
    TaskStatus,
    open_client,
    run_tasks,
)
from lapkit.scale.cluster import scheduler_address
from tests.scale import _tasks


@pytest.fixture(scope="module")
def client():
    """One local cluster of two worker processes for this module."""
    with open_client(ClusterSettings(workers=2)) as c:
        yield c


def test_values_come_back_in_order_from_both_workers(client):
    xs = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    run = run_tasks([Task(f"x{x}", _tasks.square, {"x": x, "sleep_s": 0.15}) for x in xs],
                    client=client)
    assert run.workers == 2 and not run.failed
    assert [v["x2"] for v in run.values()] == [x * x for x in xs]
    assert len({o.worker for o in run.outcomes.values()}) == 2  # 6 × 0.15 s: both took some
    assert all(o.wall_s >= 0.15 and o.peak_rss_mib > 10 for o in run.outcomes.values())


def test_an_existing_cluster_by_address_and_by_scheduler_file(client, tmp_path):
    address = client.scheduler.address
    file = tmp_path / "scheduler.json"
    file.write_text(json.dumps({"address": address, "type": "Scheduler"}))
    for scheduler in (address, str(file)):
        run = run_tasks([Task("a", _tasks.square, {"x": 3.0})], scheduler=scheduler)
        assert run.workers == 2 and run.outcomes["a"].value == {"x": 3.0, "x2": 9.0}


def test_a_task_may_start_a_process_of_its_own(client):
    out = run_tasks([Task("fork", _tasks.with_child)], client=client).outcomes["fork"]
    assert out.ok, out.error  # Dask's default daemonic workers refuse children
    assert out.value["exitcode"] == 0 and out.value["child_pid"] != out.value["pid"]


def test_a_failure_is_recorded_the_rest_go_on_and_a_rerun_retries_it(client, tmp_path):
    store = ResultStore(tmp_path / "out.parquet.parts")
    tasks = [Task(f"x{x}", _tasks.fail_on, {"x": x, "bad": 2.0}) for x in (1.0, 2.0, 3.0)]
    run = run_tasks(tasks, client=client, store=store)
    bad = run.outcomes["x2.0"]
    assert bad.status is TaskStatus.FAILED and bad.error == "ValueError: x = 2.0 is bad"
    assert [o.ok for o in run.outcomes.values()] == [True, False, True]
    assert store.done_keys() == {"x1.0", "x3.0"} and store.keys(TaskStatus.FAILED) == {"x2.0"}
    table = store.write_table([t.key for t in tasks], tmp_path / "out.parquet")
    assert list(table.columns[:len(TASK_COLUMNS)]) == list(TASK_COLUMNS)
    assert list(table["task_status"]) == ["ok", "failed", "ok"]
    assert table.loc[1, "task_error"] == bad.error and pd.isna(table.loc[1, "x2"])
    # the rerun: only the failed key runs (now without the fault), the others are read back
    fixed = [Task(t.key, _tasks.fail_on, {"x": t.kwargs["x"], "bad": -1.0}) for t in tasks]
    again = run_tasks(fixed, client=client, store=store)
    assert again.resumed == ["x1.0", "x3.0"] and not again.failed
    assert store.keys(TaskStatus.FAILED) == set()
    final = store.table([t.key for t in tasks])
    assert list(final["x2"]) == [1.0, 4.0, 9.0]


def test_a_rerun_runs_only_what_the_store_lacks(client, tmp_path):
    log = tmp_path / "calls.txt"
    store = ResultStore(tmp_path / "parts")
    first = [Task(f"k{x}", _tasks.count_calls, {"x": x, "log": str(log)}) for x in range(3)]
    run_tasks(first, client=client, store=store)
    more = [Task(f"k{x}", _tasks.count_calls, {"x": x, "log": str(log)}) for x in range(5)]
    progress = []
    run = run_tasks(more, client=client, store=store, progress=progress.append)
    assert sorted(log.read_text().split()) == ["0", "1", "2", "3", "4"]  # each ran once
    assert run.resumed == ["k0", "k1", "k2"]
    assert [p.done for p in progress] == [3, 4, 5] and progress[-1].total == 5
    assert list(store.table([t.key for t in more])["x"]) == [0, 1, 2, 3, 4]
    # nothing left: no cluster needed, nothing runs
    assert run_tasks(more, scheduler="tcp://127.0.0.1:9", store=store).resumed == \
        [t.key for t in more]


def test_tasks_report_progress_to_the_client(client):
    events = []
    run = run_tasks([Task("a", _tasks.steps, {"n": 2}, reports_progress=True)], client=client,
                    on_event=events.append)
    assert run.outcomes["a"].value["n"] == 2
    time.sleep(0.3)  # events travel through the scheduler; the last may trail the result
    assert events and {e["key"] for e in events} == {"a"}
    assert [e["done"] for e in events] == sorted(e["done"] for e in events)
    # nobody listening: the task still gets its callback
    quiet = run_tasks([Task("b", _tasks.steps, {"n": 1}, reports_progress=True)],
                      client=client)
    assert quiet.outcomes["b"].ok, quiet.outcomes["b"].error


def test_store_parts_are_whole_and_reserved_columns_refused(tmp_path):
    store = ResultStore(tmp_path / "p")
    frame = pd.DataFrame({"a": [1, 2]})
    store.write(TaskOutcome("weird/key with space", TaskStatus.OK, value=frame, wall_s=1.0))
    assert store.done_keys() == {"weird/key with space"}
    assert not [p for p in (tmp_path / "p").iterdir() if p.name.startswith(".")]
    assert list(store.read("weird/key with space")["a"]) == [1, 2]
    with pytest.raises(TypeError, match="reserved"):
        store.write(TaskOutcome("k", TaskStatus.OK, value={"task_key": 1}))
    with pytest.raises(ValueError, match="module-level"):
        Task("k", lambda: None)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow  # 5 s (the refused connection, at once, is in the default run)
def test_a_scheduler_that_never_answers_is_one_line_within_10_s():
    with socket.socket() as silent:  # accepts TCP connections, never speaks Dask
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        t0 = time.perf_counter()
        with pytest.raises(InputError, match="cannot reach the Dask scheduler within 5 s") \
                as err:
            run_tasks([Task("a", _tasks.square, {"x": 1.0})], scheduler=address)
        assert time.perf_counter() - t0 < 10.0
    assert "\n" not in str(err.value) and address in str(err.value)


def test_a_refused_scheduler_is_one_line_at_once():
    address = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="cannot reach the Dask scheduler") as err:
        run_tasks([Task("a", _tasks.square, {"x": 1.0})], scheduler=address)
    assert time.perf_counter() - t0 < 2.0
    assert "\n" not in str(err.value) and str(err.value).startswith(address)


def test_scheduler_files(tmp_path):
    f = tmp_path / "scheduler.json"
    f.write_text(json.dumps({"address": "tcp://10.1.2.3:8786", "type": "Scheduler"}))
    assert scheduler_address(str(f)) == "tcp://10.1.2.3:8786"
    with pytest.raises(InputError, match="neither a scheduler address"):
        scheduler_address(str(tmp_path / "missing.json"))
    f.write_text("{}")
    with pytest.raises(InputError, match="not a Dask scheduler file"):
        scheduler_address(str(f))
