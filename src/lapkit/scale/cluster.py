"""Where tasks run: a local cluster of worker processes, or an existing Dask cluster.

``scheduler`` is either a scheduler address (``tcp://HOST:8786``, also ``tls://``, ``ws://``,
``inproc://``) or the path of a scheduler file (``dask scheduler --scheduler-file F``). None
starts a :class:`distributed.LocalCluster` of ``workers`` processes (default: the core count),
one thread each, with BLAS/OpenMP single-threaded and this process's ``LAPKIT_CACHE_DIR``
(so every worker finds the same compiled libraries and references).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from lapkit.errors import InputError

#: single-threaded BLAS/OpenMP in every local worker (one process per core)
SINGLE_THREAD_ENV = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                      "MKL_NUM_THREADS")}
#: the schemes a scheduler address may start with
SCHEMES = ("tcp://", "tls://", "ws://", "wss://", "inproc://", "ucx://")


@dataclass(frozen=True)
class ClusterSettings:
    """How to reach (or start) the workers."""

    workers: int | None = None  #: local worker processes (None: the core count)
    scheduler: str | None = None  #: address or scheduler file of an existing cluster
    connect_timeout_s: float = 5.0  #: give up on an unreachable scheduler after this
    #: local workers: memory limit per worker ("auto": the machine's memory / workers)
    memory_limit: str = "auto"

    def __post_init__(self) -> None:
        if self.workers is not None and (not isinstance(self.workers, int)
                                         or self.workers < 1):
            raise InputError(f"must be a positive integer, got {self.workers!r}",
                             source="workers")
        if not self.connect_timeout_s > 0:
            raise InputError(f"must be > 0, got {self.connect_timeout_s}",
                             source="connect_timeout_s")


def default_workers() -> int:
    """The core count this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def worker_env() -> dict[str, str]:
    """The environment every local worker gets on top of this process's."""
    env = dict(SINGLE_THREAD_ENV)
    cache = os.environ.get("LAPKIT_CACHE_DIR")
    if cache:
        env["LAPKIT_CACHE_DIR"] = cache
    return env


def scheduler_address(scheduler: str) -> str:
    """The address of ``scheduler``: itself if it has a scheme, else read from the scheduler
    file it names. A missing or unreadable file is an :class:`InputError`."""
    if scheduler.startswith(SCHEMES):
        return scheduler
    path = Path(scheduler).expanduser()
    if not path.is_file():
        raise InputError("neither a scheduler address (tcp://HOST:8786) nor a scheduler file",
                         source=scheduler)
    try:
        address = json.loads(path.read_text())["address"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise InputError(f"not a Dask scheduler file ({type(err).__name__})",
                         source=scheduler) from None
    if not isinstance(address, str) or not address.startswith(SCHEMES):
        raise InputError(f"scheduler file gives no address ({address!r})", source=scheduler)
    return address


def _quiet_dask() -> None:
    """Dask's own logging to warnings and above (a lost worker is reported by lapkit)."""
    for name in ("distributed", "distributed.nanny", "distributed.scheduler",
                 "distributed.worker", "distributed.core", "distributed.comm"):
        logging.getLogger(name).setLevel(logging.ERROR)


def _probe(address: str, settings: ClusterSettings) -> None:
    """Ask the scheduler who it is, within ``connect_timeout_s``: a refused ``tcp://``
    connection is an :class:`InputError` at once, a host that does not answer or does not
    speak Dask one after the timeout (Dask's own client retries a refused connection until its
    timeout, and waits without limit on a peer that accepts and stays silent)."""
    import asyncio
    from concurrent.futures import ThreadPoolExecutor
    from urllib.parse import urlsplit

    from distributed.comm import connect

    timeout = settings.connect_timeout_s

    def fail(err: BaseException) -> InputError:
        why = getattr(err, "strerror", None) or str(err) or "no answer"
        within = "" if isinstance(err, ConnectionRefusedError) else f" within {timeout:g} s"
        return InputError(f"cannot reach the Dask scheduler{within} "
                          f"({type(err).__name__}: {why})", source=settings.scheduler)

    if address.startswith("tcp://"):
        try:
            parts = urlsplit(address)
            host, port = parts.hostname, parts.port or 8786
        except ValueError:
            raise InputError("not a valid scheduler address",
                             source=settings.scheduler) from None
        try:
            socket.create_connection((host, port), timeout=timeout).close()
        except OSError as err:
            raise fail(err) from None

    async def identity() -> dict:
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            await comm.close()

    with ThreadPoolExecutor(1) as pool:  # its own event loop, whatever the caller runs
        try:
            reply = pool.submit(asyncio.run, asyncio.wait_for(identity(), timeout)).result()
        except Exception as err:  # refused, timed out, closed, or not Dask's protocol
            raise fail(err) from None
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise InputError(f"not a Dask scheduler (it says {str(reply)[:80]!r})",
                         source=settings.scheduler)


@contextlib.contextmanager
def open_client(settings: ClusterSettings) -> Iterator:
    """A :class:`distributed.Client` on the cluster ``settings`` names, closed (and a local
    cluster shut down) on exit. An unreachable scheduler is one :class:`InputError` after
    ``connect_timeout_s``."""
    from distributed import Client, LocalCluster

    _quiet_dask()
    if settings.scheduler is not None:
        address = scheduler_address(settings.scheduler)
        _probe(address, settings)
        try:
            client = Client(address, timeout=f"{settings.connect_timeout_s}s",
                            set_as_default=False)
        except (OSError, TimeoutError) as err:
            raise InputError(f"cannot reach the Dask scheduler within "
                             f"{settings.connect_timeout_s:g} s ({type(err).__name__})",
                             source=settings.scheduler) from None
        try:
            yield client
        finally:
            client.close()
        return
    import dask

    n = settings.workers or default_workers()
    # worker processes that may start processes of their own (the simulator's forked NMPC,
    # lapkit.sim.worker): Dask's workers are daemonic by default, and a daemonic process may
    # not have children. Read whenever a nanny (re)starts its worker, so held for the cluster's
    # lifetime.
    with contextlib.ExitStack() as stack:
        stack.enter_context(dask.config.set({"distributed.worker.daemon": False}))
        # no dashboard, and the scheduler's HTTP server on a free port (its default, 8787,
        # may be another cluster's on this machine)
        cluster = stack.enter_context(LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
            memory_limit=settings.memory_limit, env=worker_env(), silence_logs=logging.ERROR,
            scheduler_kwargs={"dashboard": False, "dashboard_address": ":0"}))
        client = stack.enter_context(Client(cluster, set_as_default=False))
        yield client
