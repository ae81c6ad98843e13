"""The Dask worker plugins of ``rprs.util.parallel`` (imported only where Dask is installed and used).

Dask accepts only plugins that inherit from its own ``WorkerPlugin``, so they live here,
apart from ``rprs.util.parallel``, which must import without Dask. A plugin registered with
the scheduler runs on every worker there is and on every worker that joins later, a
worker that the nanny restarts after a crash included.
"""

from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin

from .runtime import quiet_worker


class QuietPlugin(WorkerPlugin):
    """Silence, on a worker, the warnings a command silences in its own process (the platform inertia)."""

    idempotent = True
    name = "rprs-quiet"

    def setup(self, worker=None):
        quiet_worker()


class LibraryPlugin(WorkerPlugin):
    """Install compiled libraries (file name, bytes, sha256, source key) in a worker's cache.

    The worker then loads these libraries for their sources instead of compiling its own
    (``install``, e.g. ``rprs.dynamics.codegen.install_library_files``). A library whose bytes do not match
    its SHA-256 is refused, and the worker's setup fails with a ValueError saying which.
    """

    idempotent = True

    def __init__(self, items, install):
        self.items = [tuple(it) for it in items]
        self.install = install  # a module-level function: it travels by name, imported on the worker

    def setup(self, worker=None):
        self.install(self.items)


__all__ = ["QuietPlugin", "LibraryPlugin"]
