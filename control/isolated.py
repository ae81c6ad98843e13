"""A simulation with an exported law run in a child process: a law that crashes ends in ``LawCrashed``."""

from __future__ import annotations

import os
from typing import Any

from .exported import ExportedLaw
from .laws import ControlLaw


class LawCrashed(RuntimeError):
    """The child process that ran an external law ended without a result: the law crashed (a signal)."""


def simulate_isolated(path, controller: str | ControlLaw, geom, *, law: ExportedLaw, **kwargs):
    """``harness.simulate(path, controller, geom, law=law, **kwargs)`` in a child process, for C that may crash.

    The child is a fork of this process, so it runs the same code on the same state, and the
    numbers are those of the same call made here. Its result (or the exception it raised) comes
    back here, and so do the law's ``status_counts``, last step and state.

    Raises
    ------
    LawCrashed
        When the child dies of a signal (a fault in the law's C: SIGSEGV, SIGBUS, SIGFPE, ...) or
        ends without a result.
    Whatever ``harness.simulate`` raises in the child (ReachError, ValueError, KeyboardInterrupt).
    """
    from .harness import simulate

    def run():
        res = simulate(path, controller, geom, law=law, **kwargs)
        return res, law.status_counts, law.last_status, law.last_rho, law.state

    where = f"the exported {controller} law of {law.folder or law.library}"
    res, counts, law.last_status, law.last_rho, state = _in_child(run, where)
    law._state[:] = state
    law.status_counts.clear()
    law.status_counts.update(counts)
    return res


def _in_child(fn, where: str):
    """``fn()`` in a forked child: its value, or its exception raised here; LawCrashed if it dies."""
    import pickle
    import signal
    import sys

    if not hasattr(os, "fork"):  # no fork (Windows): in this process, unprotected
        return fn()
    sys.stdout.flush()
    sys.stderr.flush()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into the caller's frames, whatever happens
        code = 70
        try:
            os.close(r)
            code = _child(fn, w)
        finally:
            os._exit(code)
    os.close(w)
    try:
        with os.fdopen(r, "rb") as f:
            data = f.read()
        _, status = os.waitpid(pid, 0)
    except BaseException:  # interrupted here: stop the child as this process was stopped, then reap it
        _stop(pid)
        raise
    if os.WIFSIGNALED(status):
        name = signal.Signals(os.WTERMSIG(status)).name
        raise LawCrashed(f"the controller library crashed ({name}) running {where}; the run was stopped, no result")
    if not data:
        raise LawCrashed(f"the process running {where} ended (exit {os.waitstatus_to_exitcode(status)}) with no result")
    kind, *payload = pickle.loads(data)
    if kind == "ok":
        return payload[0]
    cls, args, attrs = payload
    e = cls.__new__(cls)  # as raised in the child, without calling an __init__ that wants other arguments
    e.args = args
    e.__dict__.update(attrs)
    raise e


def _child(fn, w: int) -> int:
    """Run ``fn`` and send its value, or its exception, through the pipe ``w``; the exit code."""
    import faulthandler
    import pickle
    import signal
    import sys

    faulthandler.disable()  # a crash is reported by the parent, in one line, not as a dump of this child
    failed: BaseException | None = None
    out: tuple[Any, ...]
    try:
        out = ("ok", fn())
    except BaseException as e:  # noqa: BLE001 - every outcome goes back to the parent, which raises it
        failed, out = e, ("raise", type(e), e.args, dict(vars(e)))
    try:
        data = pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)
        pickle.loads(data)  # an exception whose parts do not come back is sent as its text
    except Exception as err:  # noqa: BLE001
        what = "its result" if failed is None else f"{type(failed).__name__}{failed.args}"
        data = pickle.dumps(("raise", RuntimeError, (f"the child process could not send {what} ({err})",), {}))
    for sig in (signal.SIGINT, signal.SIGTERM):  # the work is done: a late interrupt just ends the child
        signal.signal(sig, signal.SIG_DFL)
    try:
        with os.fdopen(w, "wb") as f:
            f.write(data)
    except OSError:  # the parent went away (interrupted)
        return 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
    return 0


def _stop(pid: int) -> None:
    """End the child ``pid``: SIGTERM (it cleans up, as this process does), then SIGKILL if it lingers."""
    import signal
    import time

    try:
        os.kill(pid, signal.SIGTERM)
        for _ in range(200):  # up to about 2 s
            if os.waitpid(pid, os.WNOHANG)[0]:
                return
            time.sleep(0.01)
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ChildProcessError, ProcessLookupError):
        pass


__all__ = [
    "LawCrashed",
    "simulate_isolated",
]
