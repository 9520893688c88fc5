"""The simulator's NMPC in a second process, overlapped with the plant.

A plan measured at ``t_k`` takes effect at ``t_k + plan_latency_s`` (docs/simulator.md §2);
until then the plant, the UKF and the low level do not need it. So the loop hands the NMPC call
to a forked child process and steps the plant meanwhile, collecting the plan when it is due
(:class:`lapkit.stepping.ControlStack`). The child is a copy of the controller made at the
fork and is called in the same order with the same arguments, so the plans — and the whole
run — are the same as with the controller called in line (tested, bit for bit); only the
wall time changes. It hides at most the loop's own work of a control period (≈ 4 ms of the
≈ 20 ms a period costs on one core), and on the shared 2-core machine it measured 1.10×
slower than in line (the child's calls slower, 7.5 → 11.8 ms median; bench/simulate.py), so
it is off by default (``SimSettings.nmpc_process``): for machines with cores to spare.

Only where ``fork`` exists (Linux, macOS); elsewhere :func:`available` is False and the loop
calls the controller in line.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import time

from lapkit.errors import LapkitError

#: seconds the parent waits for the child to exit before terminating it
JOIN_TIMEOUT_S = 5.0


class NmpcProcessError(LapkitError):
    """The NMPC's process failed or died."""


def available() -> bool:
    """Whether the platform can fork a worker."""
    return "fork" in mp.get_all_start_methods()


def _serve(nmpc, conn) -> None:
    """The child: one reply per request, in order, until ``None``."""
    while True:
        try:
            msg = conn.recv()
        except (EOFError, KeyboardInterrupt):
            break
        if msg is None:
            break
        x, s, mu_front, mu_rear = msg
        try:
            w0, c0 = time.perf_counter(), time.process_time()
            x0, s0 = nmpc.lookahead(x, s, mu_front, mu_rear)
            res = nmpc.solve_from(x0, s0, mu_front, mu_rear)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            conn.send(("ok", x0, s0, res, wall, cpu, int(nmpc.failures), int(nmpc.calls)))
        except Exception as err:  # sent back, raised in the parent
            conn.send(("error", f"{type(err).__name__}: {err}"))
    conn.close()


class NmpcProcess:
    """``nmpc`` (an :class:`lapkit.nmpc.Nmpc`, or anything with its ``settings``,
    ``lookahead``, ``solve_from``, ``failures`` and ``calls``) served by a forked child:
    :meth:`submit` a call, :meth:`result` its outcome (in order). The parent's ``nmpc`` is not
    advanced by the calls; its ``failures`` and ``calls`` are kept up to date."""

    def __init__(self, nmpc) -> None:
        if not available():
            raise NmpcProcessError("this platform cannot fork a worker process")
        ctx = mp.get_context("fork")
        self.nmpc = nmpc
        self.settings = nmpc.settings
        self._conn, child = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(target=_serve, args=(nmpc, child), daemon=True,
                                 name="lapkit-nmpc")
        self._proc.start()
        child.close()
        self.in_flight = 0

    def submit(self, x_measured, s_m: float, mu_front: float, mu_rear: float) -> None:
        self._conn.send((x_measured, float(s_m), float(mu_front), float(mu_rear)))
        self.in_flight += 1

    def result(self):
        """The next call's ``(x0, s0, PlanResult, wall_s, cpu_s)`` (waits for it)."""
        try:
            msg = self._conn.recv()
        except EOFError:
            raise NmpcProcessError(f"the NMPC's process died (exit code "
                                   f"{self._proc.exitcode})") from None
        self.in_flight -= 1
        if msg[0] == "error":
            raise NmpcProcessError(f"in the NMPC's process: {msg[1]}")
        _, x0, s0, res, wall, cpu, failures, calls = msg
        self.nmpc.failures, self.nmpc.calls = failures, calls
        return x0, s0, res, wall, cpu

    def close(self) -> None:
        """Stop the child (idempotent)."""
        if self._proc is None:
            return
        with contextlib.suppress(BrokenPipeError, OSError):
            self._conn.send(None)
        self._proc.join(JOIN_TIMEOUT_S)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(JOIN_TIMEOUT_S)
        self._conn.close()
        self._proc = None

    def __enter__(self) -> NmpcProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
