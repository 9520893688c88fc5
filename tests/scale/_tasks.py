"""Task functions the scale tests submit (module level, so that workers import them)."""

from __future__ import annotations

import os
import time


def square(*, x: float, sleep_s: float = 0.0) -> dict:
    """One row: ``x`` and ``x²`` (after ``sleep_s``)."""
    time.sleep(sleep_s)
    return {"x": x, "x2": x * x}


def fail_on(*, x: float, bad: float) -> dict:
    """Raises for ``x == bad``."""
    if x == bad:
        raise ValueError(f"x = {x} is bad")
    return {"x": x, "x2": x * x}


def count_calls(*, x: float, log: str) -> dict:
    """Appends this call to the file ``log`` (to count what a rerun runs)."""
    with open(log, "a") as fh:
        fh.write(f"{x}\n")
    return {"x": x}


def steps(*, n: int, progress=None) -> dict:
    """Reports ``done`` after each of ``n`` short steps."""
    for k in range(n):
        time.sleep(0.26)  # just over the throttle's 0.25 s: every call is sent
        progress({"done": k + 1})
    return {"n": n, "pid": os.getpid()}


def _child(conn) -> None:
    conn.send(os.getpid())
    conn.close()


def with_child() -> dict:
    """Forks a child process (as the simulator's NMPC process does) and returns its pid."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_child, args=(child,))
    proc.start()
    pid = parent.recv()
    proc.join()
    return {"child_pid": pid, "exitcode": proc.exitcode, "pid": os.getpid()}
