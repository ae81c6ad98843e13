"""Files written whole or not at all: a temporary file beside the target, then a rename.

An interrupted write (Ctrl-C, SIGTERM, a full disk) leaves the old file, or none, and
no temporary file behind. The new file gets the permissions any ordinary write would
give it (0666 less the user's umask), not the 0600 of a temporary file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path


def _umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


@contextlib.contextmanager
def staged(path) -> Iterator[Path]:
    """A temporary path beside ``path``: renamed onto it when the block ends, removed if it raises.

    The parent folder is created if needed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:  # an interrupt in the block, or while renaming, leaves nothing behind
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp" + path.suffix)
        tmp = Path(name)
        os.close(fd)
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise


def atomic_write(path, write: Callable[[Path], object]) -> Path:
    """Create ``path`` by calling ``write(tmp)`` on a temporary path beside it, then renaming.

    ``write`` may open ``tmp`` by name (matplotlib, pandas) or as a file (see ``staged``).
    """
    with staged(path) as tmp:
        write(tmp)
    return Path(path)


def write_text(path, text: str) -> Path:
    """Write text atomically (see ``atomic_write``)."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def write_bytes(path, data: bytes) -> Path:
    """Write bytes atomically (see ``atomic_write``)."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def check_writable_dir(path) -> Path:
    """Raise ValueError, naming the path, unless ``path`` is (or can become) a writable folder.

    Called before a long run, so that a bad ``--out`` fails at once instead of after it.
    """
    text = str(path)
    if not text.strip():
        raise ValueError("the output folder is an empty string; give a folder name")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{p} exists and is not a folder")
    probe = p
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"cannot write into {p}: {probe} is not a writable folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(dir=p, prefix=".rprs-probe.")
        os.close(fd)
        os.unlink(name)
    except OSError as e:
        raise ValueError(f"cannot write into {p}: {e.strerror or e}") from None
    return p


def check_writable_file(path) -> Path:
    """As ``check_writable_dir``, for a file to be written at the end of a run."""
    p = Path(path)
    if not str(path).strip():
        raise ValueError("the output file name is an empty string")
    if p.is_dir():
        raise ValueError(f"{p} is a folder; give a file name")
    check_writable_dir(p.parent if str(p.parent) else ".")
    return p
