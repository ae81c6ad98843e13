"""Files written whole or not at all: a temporary file beside the target, then a rename.

An interrupted write (Ctrl-C, SIGTERM, a full disk) leaves the old file, or none, and
no temporary file behind. The new file gets the permissions any ordinary write would
give it (0666 less the user's umask), not the 0600 of a temporary file.

Nothing is written over a path that is not a regular file or a folder (a device such as
``/dev/null``, a FIFO, a symbolic link): it is refused before the run and again just before
the rename. After an interrupt, nothing replaces anything (``put_in_place``).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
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


class RefusedTarget(ValueError):
    """An output path that is there and is not a regular file or a folder: nothing is written over it."""


_KINDS = (
    (stat.S_ISLNK, "a symbolic link"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)


def refuse_special(path) -> None:
    """Raise RefusedTarget unless ``path`` is absent, a regular file or a folder (looked at with lstat).

    A write replaces its target by a rename, which would put a regular file in place of a device
    (``/dev/null``), a FIFO or a symbolic link (``/proc/self/fd/1``) instead of writing through it.
    """
    try:
        mode = os.lstat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    raise RefusedTarget(f"{path} is {kind}, not a regular file or folder; refusing to replace it (give another path)")


def put_in_place(src, path) -> Path:
    """Rename ``src`` onto ``path``: the last step of every write of this module.

    Refuses (RefusedTarget) a ``path`` that became a symbolic link, a device or a FIFO during the run,
    looked at just before the rename, and raises KeyboardInterrupt after an interrupt (even one
    swallowed somewhere, see ``rprs.util.runtime``): an interrupted run never replaces an earlier result.
    It may still leave what it has under an incomplete name (``incomplete_name``).
    """
    _refuse_after_interrupt(path)
    refuse_special(path)
    os.replace(src, path)
    return Path(path)


def _refuse_after_interrupt(path) -> None:
    """KeyboardInterrupt after an interrupt (even one swallowed somewhere): what was written is no result, and
    replaces nothing, unless ``path`` is named as incomplete."""
    from rprs.util.runtime import interrupted

    if interrupted() and not is_incomplete_name(path):
        raise KeyboardInterrupt("interrupted: the result is not complete")


@dataclass
class Staged:
    """The temporary file of ``staged_result``, and where it goes: ``path``, or ``incomplete_name(path)``
    when the block sets ``complete = False``."""

    target: Path
    tmp: Path
    complete: bool = True

    @property
    def path(self) -> Path:
        return self.target if self.complete else incomplete_name(self.target)


@contextlib.contextmanager
def staged_result(path) -> Iterator[Staged]:
    """As ``staged``, for a result that may turn out not to be one (a run stopped by the guard).

    The block writes ``s.tmp`` and, when what it wrote is not a whole result, sets ``s.complete = False``:
    the file then goes beside ``path``, under ``incomplete_name(path)``, and ``path`` stays as it was.
    ``s.path`` says where it went.
    """
    path = Path(path)
    refuse_special(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:  # an interrupt in the block, or while renaming, leaves nothing behind
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp" + path.suffix)
        tmp = Path(name)
        os.close(fd)
        s = Staged(path, tmp)
        yield s
        os.chmod(tmp, 0o666 & ~_umask())
        put_in_place(tmp, s.path)
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def staged(path) -> Iterator[Path]:
    """A temporary path beside ``path``: renamed onto it when the block ends, removed if it raises.

    The parent folder is created if needed. An existing ``path`` that is not a regular file (a device,
    a FIFO, a symbolic link) is refused (RefusedTarget), before the block and again just before the
    rename; after an interrupt nothing is renamed (see ``put_in_place``).
    """
    with staged_result(path) as s:
        yield s.tmp


def incomplete_name(path) -> Path:
    """Where a command that did not succeed leaves what it has: ``out.csv`` -> ``out.incomplete.csv``.

    The one rule for every command: a run that fails, is interrupted or is stopped by the guard never
    replaces an existing result; it writes what it has under this name beside it, and says so.
    """
    path = Path(path)
    suffix = "".join(path.suffixes[-1:]) if path.suffix and not path.is_dir() else ""
    return path.with_name(f"{path.name.removesuffix(suffix)}.incomplete{suffix}")


def is_incomplete_name(path) -> bool:
    """Whether ``path`` is named as ``incomplete_name`` names what a run that did not succeed has."""
    return ".incomplete" in Path(path).suffixes[-2:]


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where the OS cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    return renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


@contextlib.contextmanager
def staged_dir(path) -> Iterator[Path]:
    """A temporary folder beside ``path``, put in its place whole when the block ends, removed if it raises.

    An earlier folder at ``path`` stays as it was until the new one is complete (a block that raises
    leaves it untouched, and leaves no empty folder where there was none); then the two are swapped in
    one step where the OS allows, and the old one is removed. The parent folder is created if needed.
    """
    path = Path(path)
    refuse_special(path)  # a symbolic link would be swapped away, not written through
    if path.exists() and not path.is_dir():
        raise ValueError(f"{path} exists and is not a folder")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:
        tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
        yield tmp
        os.chmod(tmp, 0o777 & ~_umask())
        _refuse_after_interrupt(path)
        refuse_special(path)
        if not path.exists():
            os.rename(tmp, path)
        elif _exchange(tmp, path):
            shutil.rmtree(tmp, ignore_errors=True)  # tmp now holds the old folder
        else:
            old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".old"))
            os.rename(path, old / "x")
            os.rename(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        tmp = None
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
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
    refuse_special(p)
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
    refuse_special(p)  # a device, a FIFO or a symbolic link would be replaced by a regular file
    if p.is_dir():
        raise ValueError(f"{p} is a folder; give a file name")
    refuse_read_only(p)
    check_writable_dir(p.parent if str(p.parent) else ".")
    return p


# ----------------------------------------------------------------------------- trusted reads

_POSIX = all(hasattr(os, n) for n in ("O_DIRECTORY", "O_NOFOLLOW", "getuid")) and os.open in os.supports_dir_fd
_DIR = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
_FILE = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
_OTHERS_WRITE = stat.S_IWGRP | stat.S_IWOTH


class Untrusted(ValueError):
    """A folder or file another user could have written (or swapped): nothing in it is built, loaded or run.

    ``str(e)`` names the path; ``e.reason`` is the same without it ("is a symbolic link").
    """

    def __init__(self, message: str, reason: str | None = None):
        super().__init__(message)
        self.reason = reason or message


def _writable_by(mode: int) -> str:
    return f"is writable by {'others' if mode & stat.S_IWOTH else 'its group'} (mode {stat.S_IMODE(mode):o})"


def _owners(root_ok: bool) -> tuple[int, ...]:
    return (os.getuid(), 0) if root_ok else (os.getuid(),)


def open_trusted_dir(path, create: bool = False, what: str = "it", root_ok: bool = False) -> int:
    """A descriptor of the folder ``path``, reached one component at a time, each checked on its descriptor.

    What is then read through the descriptor (``read_trusted``) is what no other user could have
    put there or swapped in between the check and the read. Raises ``Untrusted`` (saying why, ``what``
    naming the folder in messages about those above it) for a folder above that others can write to
    without the sticky bit or that belongs to another user (root excepted: so below a sticky folder,
    whose other entries anyone may have made, the next one too), and a last folder that is not ours
    (nor root's, with ``root_ok``) or that others can write to; OSError when a component is missing
    (and not ``create``), not a folder, or a symbolic link swapped in after ``realpath``. Missing
    folders are created 0700 when ``create``.
    """
    if not _POSIX:
        raise Untrusted("trusted reads need a POSIX system (descriptor-relative opens)")
    uid = os.getuid()
    real = Path(os.path.realpath(path))
    here = Path(real.anchor)
    fd = os.open(here, _DIR)
    try:
        st = os.fstat(fd)
        for part in real.parts[1:]:
            mode = stat.S_IMODE(st.st_mode)
            if st.st_uid not in (uid, 0):
                raise Untrusted(f"{here}, above {what}, belongs to another user")
            if mode & _OTHERS_WRITE and not mode & stat.S_ISVTX:
                raise Untrusted(f"{here}, above {what}, is writable by other users (mode {mode:o}, no sticky bit)")
            try:
                child = os.open(part, _DIR, dir_fd=fd)
            except FileNotFoundError:
                if not create:
                    raise
                with contextlib.suppress(FileExistsError):
                    os.mkdir(part, 0o700, dir_fd=fd)
                child = os.open(part, _DIR, dir_fd=fd)
            os.close(fd)
            fd, here = child, here / part
            st = os.fstat(fd)  # below a sticky folder too, the next one must be ours or root's: checked next
        if st.st_uid not in _owners(root_ok):
            raise Untrusted(f"{here} belongs to another user (uid {st.st_uid})", "belongs to another user")
        if st.st_mode & _OTHERS_WRITE:
            why = _writable_by(st.st_mode)
            raise Untrusted(f"{here} {why}", why)
        return fd
    except BaseException:
        os.close(fd)
        raise


def read_trusted(dir_fd: int, name: str, limit: int | None = None, root_ok: bool = False) -> bytes:
    """The bytes of the file ``name`` in the folder ``dir_fd`` (see ``open_trusted_dir``), read through the
    descriptor that was checked: a regular file, no symbolic link, ours (or root's, with ``root_ok``),
    that others cannot write, of at most ``limit`` bytes.

    Raises FileNotFoundError when there is none, ``Untrusted`` when it fails a check, OSError otherwise.
    """
    try:
        f = os.open(name, _FILE, dir_fd=dir_fd)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise Untrusted(f"{name} is a symbolic link", "is a symbolic link") from None
        raise
    try:
        st = os.fstat(f)
        why = None
        if not stat.S_ISREG(st.st_mode):
            why = "is not a regular file"
        elif st.st_uid not in _owners(root_ok):
            why = f"belongs to another user (uid {st.st_uid})"
        elif st.st_mode & _OTHERS_WRITE:
            why = _writable_by(st.st_mode)
        elif limit is not None and st.st_size > limit:
            why = "is too large"
        if why is not None:
            raise Untrusted(f"{name} {why}", why)
        chunks = []
        while chunk := os.read(f, 1 << 20):
            chunks.append(chunk)
        return b"".join(chunks)
    finally:
        os.close(f)


def refuse_read_only(path) -> None:
    """Raise ValueError if ``path`` is a regular file that is read-only to this user: as ``cp``, never replace it.

    A rename would replace it whatever its mode. Root passes ``os.access`` for every file, so the mode
    bits are read too: a file with no write bit at all is read-only to everyone, root included.
    """
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        return
    if stat.S_ISREG(st.st_mode) and (not st.st_mode & 0o222 or not os.access(path, os.W_OK)):
        raise ValueError(f"{path} is read-only; make it writable (chmod u+w) to replace it, or give another path")
