"""Process-wide behaviour in one place: interrupts, warnings said once, and memoised builders.

- ``install_interrupt_handlers`` makes SIGTERM behave like Ctrl-C (a KeyboardInterrupt,
  so every atomic write cleans up) and remembers that it happened, so that an interrupt
  swallowed somewhere (in a destructor, during garbage collection) still ends the run
  with exit code 130.
- ``warn_once`` says a warning once per process and key.
- ``memo`` is ``functools.cache``: every compiled or built-once object of the toolkit
  (models, closed loops, controllers) is created through it, so there is one mechanism
  and ``clear_memos`` resets them all.
"""

from __future__ import annotations

import functools
import signal
import sys
import warnings

EXIT_INTERRUPTED = 130

_interrupted = False
_warned: set = set()
_memos: list = []


def _on_signal(signum, frame):
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt(signal.Signals(signum).name)


def quiet_worker() -> None:
    """Silence, in a worker process, the once-a-process warnings that the commands silence (the platform inertia)."""
    warnings.filterwarnings("ignore", message="platform inertia")


def install_interrupt_handlers() -> None:
    """SIGINT and SIGTERM raise KeyboardInterrupt and are remembered (main thread only).

    An interrupt that lands in a destructor is swallowed by Python ("Exception ignored
    in ..."); it is remembered all the same, and not printed as a traceback.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, _on_signal)
        except ValueError:  # not the main thread: leave the defaults
            return
    previous = sys.unraisablehook

    def unraisable(info):
        if info.exc_type is not None and issubclass(info.exc_type, KeyboardInterrupt):
            return
        previous(info)

    sys.unraisablehook = unraisable


def interrupted() -> bool:
    """Whether SIGINT or SIGTERM arrived since the handlers were installed."""
    return _interrupted


def is_interrupt(e: BaseException) -> bool:
    """Whether ``e`` ends the run as an interrupt: a KeyboardInterrupt, or any exception after one (an
    interrupt that lands inside a C extension, CasADi's DM.__array__, comes out as a SystemError)."""
    return isinstance(e, KeyboardInterrupt) or _interrupted


def exit_on_interrupt_hook() -> None:
    """Make an interrupt that escapes everything (even module imports) print one line and exit 130."""
    previous = sys.excepthook

    def hook(kind, value, tb):
        if issubclass(kind, KeyboardInterrupt):
            import os

            print(f"\n{sys.argv[0]}: interrupted", file=sys.stderr)
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(EXIT_INTERRUPTED)
        previous(kind, value, tb)

    sys.excepthook = hook


def one_line_warnings(prog: str = "rprs") -> None:
    """Show warnings as one line each ("prog: warning: ..."), without the source line Python adds."""

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{prog}: warning: {message}", file=file or sys.stderr)

    warnings.showwarning = show


def _first_time(key) -> bool:
    """True the first time ``key`` is seen in this process (``clear_memos`` forgets them)."""
    if key in _warned:
        return False
    _warned.add(key)
    return True


def warn_once(key, message: str, category=UserWarning, stacklevel: int = 3) -> None:
    """Warn with ``message`` the first time ``key`` is seen in this process."""
    if _first_time(key):
        warnings.warn(message, category, stacklevel=stacklevel)


def say_once(key, message: str) -> None:
    """One line on stderr ("rprs: message") the first time ``key`` is seen in this process: what the
    toolkit did in the user's place (a cache moved aside, a slower fallback), not a warning to act on."""
    if _first_time(key):
        print(f"rprs: {message}", file=sys.stderr, flush=True)


def memo(fn):
    """Build once per process and argument tuple (``functools.cache``), resettable by ``clear_memos``."""
    cached = functools.cache(fn)
    _memos.append(cached)
    return cached


def clear_memos() -> None:
    """Forget every memoised build (tests that change the cache directory use it)."""
    for m in _memos:
        m.cache_clear()
    _warned.clear()
