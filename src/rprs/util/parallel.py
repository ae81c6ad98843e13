"""Where many independent evaluations run: in this process, a process pool, or a Dask cluster.

Everything that fans out (batched runs, the GA's population) uses only the public
``concurrent.futures.Executor`` API, ``submit`` and ``map``. How many chunks to cut a
population into comes from ``workers_of``: an explicit number, or what the backend
says (the pool's processes, the Dask cluster's worker threads).

``open_executor(scheduler, workers)`` is the one place that turns a command-line
choice into an executor:

- ``None``: this process (workers = 1) or a process pool of ``workers``;
- ``local:N``: a Dask LocalCluster of N worker processes, started for the run and closed after;
- ``tcp://host:port``: an existing Dask scheduler, checked before any work starts.

On Dask, the compiled libraries this process has loaded travel to the workers with
their SHA-256 (a worker plugin), and a worker loads them for their sources in place of
compiling: a worker without the client's disk, or without a compiler, compiles nothing,
and every worker runs the client's binary. The fan-outs load what their tasks need in
this process first (``run_batch`` runs one control step of each kind of run,
``SizingProblem.prepare`` loads the effort model), so that there is something to ship.
"""

from __future__ import annotations

import contextlib
import os
import re
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Literal

from .runtime import quiet_worker

# What a Dask executor ships to its workers before each call: (files, install) pairs that the layer
# that compiles code registers (``ship_libraries``): ``files(exclude=names)`` lists what this process
# has loaded, as (file name, bytes, sha256, ...) items; ``install(items)`` puts them in place on a worker.
LIBRARIES: list[tuple] = []


def ship_libraries(files, install) -> None:
    """Have every Dask executor ship ``files()`` to its workers, installed there by ``install`` (see LIBRARIES)."""
    if (files, install) not in LIBRARIES:
        LIBRARIES.append((files, install))


class SchedulerError(ValueError):
    """A scheduler address that is malformed or does not answer: a bad argument, found before any work."""


# HOST is a name, an IPv4 address, or an IPv6 address in brackets (tcp://[::1]:8786, as Dask writes it).
_SCHEDULER = re.compile(r"^(local:(?P<n>[0-9]+)|tcp://(?P<host>\[[^\]\s/]+\]|[^:/\s\[\]]+):(?P<port>[0-9]{1,5}))$")


def parse_scheduler(text: str) -> tuple[Literal["local"], int] | tuple[Literal["tcp"], str]:
    """('local', N) or ('tcp', address); raises SchedulerError (a ValueError) with what to write instead."""
    m = _SCHEDULER.match(text.strip()) if isinstance(text, str) else None
    if not m:
        raise SchedulerError(
            f"--scheduler {text!r}: give tcp://HOST:PORT (a running Dask scheduler; an IPv6 HOST in "
            "brackets, tcp://[::1]:8786) or local:N (a local cluster of N worker processes)"
        )
    if m.group("n") is not None:
        n = int(m.group("n"))
        if not 1 <= n <= 256:
            raise SchedulerError(f"--scheduler local:{n}: N must be between 1 and 256 worker processes")
        return "local", n
    host = m.group("host")
    if host.startswith("["):
        import ipaddress

        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            raise SchedulerError(
                f"--scheduler {text}: {host} is not an IPv6 address; write one in brackets, as tcp://[::1]:8786"
            ) from None
    port = int(m.group("port"))
    if not 0 < port < 65536:
        raise SchedulerError(f"--scheduler {text}: port {port} is outside 1-65535")
    return "tcp", text.strip()


def workers_of(executor: Executor | None, default: int | None = None) -> int:
    """How many evaluations run at once on an executor: 1 for None, else its ``workers``.

    An executor that does not say (any other ``concurrent.futures.Executor``) gets
    ``default``, else the number of cores of this machine.
    """
    if executor is None:
        return 1
    n = getattr(executor, "workers", None)
    if isinstance(n, int) and n > 0:
        return n
    return default or os.cpu_count() or 1


class PoolExecutor(ProcessPoolExecutor):
    """A process pool that says how many workers it has (``workers``)."""

    def __init__(self, workers: int, initializer=None):
        super().__init__(workers, initializer=initializer)
        self.workers = workers


class DaskExecutor(Executor):
    """A Dask client behind the plain Executor API, shipping compiled libraries to its workers.

    ``workers`` asks the scheduler, each time it is read, how many worker threads the
    cluster has now (at least 1), so that a population is cut for the workers there are.
    Before each ``submit`` and ``map``, every library this process has loaded and not yet
    shipped travels to the workers, with its SHA-256, as a worker plugin (``dask_plugins.LibraryPlugin``):
    the scheduler keeps it and hands it to workers that join later, or that a nanny restarts.
    """

    def __init__(self, client):
        self.client = client
        self._inner = client.get_executor(pure=False)
        self._shipped: set[str] = set()
        self._workers = 1

    @property
    def workers(self) -> int:
        try:
            self._workers = max(1, sum(self.client.nthreads().values()))
        except (OSError, TimeoutError):  # the scheduler went away: the last count we had
            pass
        return self._workers

    def _ship(self) -> None:
        import hashlib

        from .dask_plugins import LibraryPlugin

        for files, install in LIBRARIES:
            items = files(exclude=self._shipped)
            if items:
                digest = hashlib.sha256("".join(sorted(it[2] for it in items)).encode()).hexdigest()[:16]
                self.client.register_plugin(LibraryPlugin(items, install), name=f"rprs-libraries-{digest}")
                self._shipped.update(it[0] for it in items)

    def submit(self, fn, /, *args, **kwargs) -> Future:
        self._ship()
        return self._inner.submit(fn, *args, **kwargs)

    def map(self, fn, *iterables, timeout=None, chunksize=1):
        # Dask's map needs sized iterables; Executor.map takes any, to the shortest (itertools.repeat too).
        columns = list(zip(*zip(*iterables))) or [() for _ in iterables]
        self._ship()
        return self._inner.map(fn, *columns, timeout=timeout)

    def shutdown(self, wait=True, *, cancel_futures=False):
        self._inner.shutdown(wait=wait and not cancel_futures)


def _connect(address: str, timeout: float):
    """A Client of the Dask scheduler at ``address``, or SchedulerError naming it, within about ``timeout`` s."""
    from dask.distributed import Client

    _probe(address, timeout)
    try:
        return Client(address, timeout=timeout)
    except (OSError, TimeoutError) as e:
        raise _unreachable(address, timeout, e) from None


def _probe(address: str, timeout: float) -> None:
    """Ask the peer at ``address`` who it is, under one hard deadline for the connect, the handshake and
    the answer; SchedulerError unless a Dask scheduler answers.

    Client's own timeout bounds the TCP connect but not every read after it: a peer that accepts and
    stays silent would hang it, and one that answers with something else (an HTTP server) makes it
    read a garbage frame length.
    """
    import asyncio

    from distributed.comm import connect

    async def ask():
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    def run():  # on a thread of its own, with its own event loop: a notebook's loop may be running here
        return asyncio.run(asyncio.wait_for(ask(), timeout))

    import struct
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(1, thread_name_prefix="rprs-probe")
    try:
        # The deadline holds even where the loop cannot cancel (a host name stuck in getaddrinfo).
        reply = pool.submit(run).result(timeout + 1)
    except (OSError, TimeoutError) as e:
        raise _unreachable(address, timeout, e) from None
    except (MemoryError, ValueError, TypeError, KeyError, EOFError, struct.error) as e:
        reply = e  # it answered, but not in Dask's protocol (an HTTP server reads as a frame of exabytes)
    finally:
        pool.shutdown(wait=False)
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        why = f" ({type(reply).__name__})" if isinstance(reply, Exception) else ""
        raise SchedulerError(
            f"--scheduler {address}: something answers there, but not a Dask scheduler{why}; "
            "start one with 'dask scheduler', or give local:N"
        )


def _unreachable(address: str, timeout: float, e: BaseException) -> SchedulerError:
    why = " ".join(str(e).split())[:160] or type(e).__name__
    return SchedulerError(
        f"--scheduler {address}: no Dask scheduler answers there within {timeout:g} s ({why}); "
        "start one with 'dask scheduler', or give local:N"
    )


# What Dask's nannies would set in the environment of the process that starts them (ours) so that
# their workers inherit it; we give it to the workers alone (see _local_cluster).
WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MALLOC_TRIM_THRESHOLD_": "65536",
}


def _local_cluster(LocalCluster, n: int, options: dict):
    """A LocalCluster of n one-thread worker processes that leaves this process's environment as it was.

    Dask's nannies write their workers' variables (BLAS threads, malloc trimming) into the
    environment of the process that starts them, which is ours. A BLAS loaded after that
    (scipy's, at the GA's first polish) would then run on one thread instead of the
    machine's, and SLSQP's last digits depend on it: a seeded optimisation would differ
    from the one without --scheduler. So the nannies get no such variables, the workers
    get them through ``env`` instead, and anything else written here is undone.
    """
    import logging

    import dask

    saved = dict(os.environ)
    env = {**WORKER_ENV, **options.pop("env", {})}
    try:
        with dask.config.set({"distributed.nanny.pre-spawn-environ": {}}):
            return LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
                env=env,
                **options,
            )
    finally:
        for k in set(os.environ) - set(saved):
            del os.environ[k]
        os.environ.update(saved)


@contextlib.contextmanager
def open_executor(
    scheduler: str | None = None,
    workers: int | None = None,
    connect_timeout: float = 5.0,
    cluster_options: dict | None = None,
):
    """Yield an executor for a command's ``--scheduler`` and ``--workers``; close what it opened.

    Parameters
    ----------
    scheduler : None, ``local:N`` or ``tcp://HOST:PORT`` (see the module docstring)
    workers : processes of a local pool when there is no scheduler; None or 1 runs in this process
    connect_timeout : s to wait for a ``tcp://`` scheduler before giving up
    cluster_options : more keyword arguments for the LocalCluster of ``local:N`` (e.g. ``env``)

    Yields
    ------
    None (run in this process), a PoolExecutor, or a DaskExecutor.

    Raises
    ------
    SchedulerError
        Before any work, when the address is malformed, Dask is not installed, or no
        scheduler answers at the address within ``connect_timeout``.
    """
    if scheduler is None:
        if not workers or workers <= 1:
            yield None
            return
        pool = PoolExecutor(workers, initializer=quiet_worker)
        try:
            yield pool
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
        return
    scheduled = parse_scheduler(scheduler)
    kind, arg = scheduled
    try:
        from dask.distributed import Client, LocalCluster

        from rprs.util.dask_plugins import QuietPlugin
    except ImportError:
        raise SchedulerError(f"--scheduler {scheduler}: needs Dask; pip install 'rprs[dask]'") from None
    import logging
    import sys

    logging.getLogger("distributed").setLevel(logging.ERROR)
    cluster = client = ex = None
    try:
        if scheduled[0] == "local":
            cluster = _local_cluster(LocalCluster, scheduled[1], dict(cluster_options or {}))
            client = Client(cluster)
        else:
            client = _connect(scheduled[1], connect_timeout)
        client.register_plugin(QuietPlugin(), name=QuietPlugin.name)
        ex = DaskExecutor(client)
        if kind == "tcp" and not client.nthreads():
            print(
                f"rprs: the Dask scheduler at {arg} has no workers yet; the work waits until one joins "
                f"(dask worker {arg})",
                file=sys.stderr,
                flush=True,
            )
        yield ex
    finally:
        if ex is not None:
            ex.shutdown(wait=False)
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


__all__ = ["SchedulerError", "open_executor", "parse_scheduler", "workers_of", "PoolExecutor", "DaskExecutor"]
