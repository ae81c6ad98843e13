"""Generate C for CasADi Functions, compile it once, and cache the library on disk.

The cache key is a hash of the generated source, the compiler command and its
version, the machine architecture, the CasADi version and the user id, so a second
process (or a second test session, or a worker) reuses the library without
recompiling, a home folder shared between x86 and ARM never loads the wrong binary,
and another user's cache never holds a library under our name.

The cache is ``$RPRS_CACHE_DIR``, else the user cache folder (``$XDG_CACHE_HOME/rprs``
when that is an absolute path, else ``~/.cache/rprs``; platformdirs' choice on other
systems). It is created 0700. It is opened once, component by component, each on its
parent's descriptor (O_NOFOLLOW), and refused, with a one-line notice, for a private
temporary cache when the folder is not the user's own or others can write to it, when
any folder above it is writable by others without the sticky bit or belongs to another
user (root excepted), or when, below a sticky folder, the next one is neither ours nor
root's. A library and the SHA-256 beside it are read through that descriptor, and must
be regular files of the user's that others cannot write; the bytes whose hash was
checked are copied into this process's private folder (0700, removed at exit; in the
temporary folder, or in the cache where that is mounted noexec), and that copy is what
is loaded. A library that fails any check, or does not load (truncated, garbage, another
architecture), is moved aside and compiled again, once; if that fails too, the Functions
run on CasADi's virtual machine. A cache that cannot be written (a read-only folder, a
full disk) sends the new library to the private cache. Every such event says so in one
line on stderr. ``RPRS_NO_COMPILE=1`` (any value but empty, 0, false or no) uses the
virtual machine throughout. The compiler runs in its own process group, killed whole
when the wait is interrupted. Leftovers of killed processes (``.bad-*`` files and
``tmp*`` folders in the cache, private folders of ours whose process is gone, all older
than an hour) are removed when a process first needs them.

A library can also arrive from another process with its bytes and SHA-256
(``install_library_files``: a Dask worker gets the client's libraries so). It is then
registered under a key of the generated source alone (no compiler in it), and this
process loads that very library for that source, before compiling anything: a worker
without the client's disk, or without a compiler, or with another compiler version,
runs the client's binary, and so gives the client's numbers.

``shared_library`` builds the same kind of library with more C in it (hand-written
sources that call the generated Functions, extra compiler and linker arguments, both
part of the key) and hands back its file as well (the private copy it loaded), for a
caller that loads it with ctypes and chooses its own fallback (the MuJoCo co-simulation
loop).
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
import platform
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from rprs.util import parallel
from rprs.util.files import Untrusted, open_trusted_dir, read_trusted
from rprs.util.runtime import memo, say_once

CFLAGS = ["-O2", "-fPIC", "-shared"]
LEFTOVER_AGE = 3600.0  # s: a .bad-* file or tmp* folder in the cache this old is a killed process's
PRIVATE_AGE = 86400.0  # s: a private cache of ours this old, of a version that did not name its process, is removed
_loaded: dict[str, list[ca.Function]] = {}  # key -> loaded Functions, this process
# key -> (file name in the cache, the private copy loaded, source key), this process (to ship to workers)
_files: dict[str, tuple[str, Path, str]] = {}
_shipped: dict[str, tuple[str, Path]] = {}  # source key -> (file name, private copy) from another process
_origins: dict[Path, tuple[Path, str]] = {}  # private copy -> (cache folder, file name) whose bytes it holds
_private: dict[int, Path | str] = {}  # pid -> this process's private folder, or why it has none
_pruned: set[str] = set()  # cache folders this process has cleared of leftovers

# Compile times of this process, name -> (seconds, from cache), for the benchmarks.
COMPILE_LOG: dict[str, tuple[float, bool]] = {}
# How many times this process ran the C compiler (a GA over designs must not add to it).
COMPILES = {"count": 0}


_Refused = Untrusted  # a folder or file the cache must not trust, or a private folder that cannot be had


@dataclass(frozen=True)
class _Cache:
    """A cache folder opened for this call: its path (for messages), its descriptor, whether it is the private one."""

    path: Path
    fd: int
    private: bool


def notice(key, message: str) -> None:
    """One line on stderr, once per process and key: what the cache did and why."""
    say_once(("codegen", key), message)


def _no_compile() -> bool:
    return os.environ.get("RPRS_NO_COMPILE", "").strip().lower() not in ("", "0", "false", "no")


def _user() -> str:
    return str(os.getuid()) if hasattr(os, "getuid") else os.environ.get("USERNAME", "")


def _default_dir() -> Path:
    if sys.platform not in ("darwin", "win32"):  # the XDG rule: unset, empty or relative means ~/.cache
        xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
        base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache"
        return base / "rprs"
    import platformdirs

    return Path(platformdirs.user_cache_dir("rprs", appauthor=False))


def _configured() -> Path:
    env = os.environ.get("RPRS_CACHE_DIR", "").strip()
    return Path(env) if env else _default_dir()


def _open_dir(path: Path, create: bool = False) -> int:
    """A descriptor of the cache folder ``path``, checked up from the root (``rprs.util.files.open_trusted_dir``)."""
    return open_trusted_dir(path, create=create, what="the cache")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's: alive
        return True
    return True


def _prune_private(root: str) -> None:
    """Remove private caches of ours in ``root`` that a killed process left: ``rprs-cache-PID-*`` older than
    LEFTOVER_AGE whose process is gone, and ``rprs-cache-*`` without a process id older than PRIVATE_AGE."""
    now = time.time()
    try:
        names = [n for n in os.listdir(root) if n.startswith("rprs-cache-")]
    except OSError:
        return
    for name in names:
        path = os.path.join(root, name)
        pid = name.split("-")[2]
        try:
            st = os.lstat(path)
        except OSError:
            continue
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
            continue
        age = now - st.st_mtime
        if pid.isdigit():
            stale = age > LEFTOVER_AGE and not _alive(int(pid))
        else:  # an earlier version's, which did not name its process
            stale = age > PRIVATE_AGE
        if stale:
            shutil.rmtree(path, ignore_errors=True)


def _remove_private(path: Path, pid: int) -> None:
    if os.getpid() == pid:  # not from a forked child: the folder is its parent's
        shutil.rmtree(path, ignore_errors=True)


def _private_dir() -> Path:
    """This process's private folder (0700, removed at exit): its builds, the copies it loads, its fallback cache.

    Raises ``_Refused`` when the temporary folder cannot hold one safely.
    """
    pid = os.getpid()
    got = _private.get(pid)
    if got is None:
        got = _private[pid] = _make_private(pid)
    if isinstance(got, str):
        raise _Refused(got)
    return got


def _noexec(folder: str) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & getattr(os, "ST_NOEXEC", 0))
    except OSError:
        return False


def _make_private(pid: int) -> Path | str:
    """A new private folder in the temporary folder, or in the cache where that is mounted noexec (no
    library could load from it); or why there can be none."""
    where = tempfile.gettempdir()
    if _noexec(where):
        try:
            os.close(_open_dir(_configured(), create=True))  # a folder only we can write, as a private one is
        except (_Refused, OSError) as e:
            return f"{where} does not allow executables (noexec), nor can the cache stand in ({e}); set TMPDIR"
        where = str(_configured())
    _prune_private(where)
    try:
        path = Path(tempfile.mkdtemp(prefix=f"rprs-cache-{pid}-", dir=where))
    except OSError as e:
        return f"no private temporary folder can be made in {where} ({e.strerror or e})"
    atexit.register(_remove_private, path, pid)
    if "multiprocessing" in sys.modules:  # a pool's worker ends in os._exit, after these finalizers
        from multiprocessing import util

        util.Finalize(None, _remove_private, args=(path, pid), exitpriority=0)
    try:
        os.close(_open_dir(path))
    except (_Refused, OSError) as e:
        shutil.rmtree(path, ignore_errors=True)
        return f"no safe private temporary folder ({e})"
    return path


def _prune(cache: _Cache) -> None:
    """Remove what killed processes left in the cache (``.bad-*`` files, ``tmp*`` folders, ``.*.tmp`` files), once."""
    if str(cache.path) in _pruned:
        return
    _pruned.add(str(cache.path))
    now = time.time()
    try:
        with os.scandir(cache.fd) as it:
            entries = list(it)
    except OSError:
        return
    for e in entries:
        name = e.name
        if ".bad-" not in name and not name.startswith("tmp") and not (name.startswith(".") and name.endswith(".tmp")):
            continue
        with contextlib.suppress(OSError):
            st = e.stat(follow_symlinks=False)
            if now - st.st_mtime < LEFTOVER_AGE:
                continue
            if stat.S_ISDIR(st.st_mode):
                shutil.rmtree(name, dir_fd=cache.fd)
            else:
                os.unlink(name, dir_fd=cache.fd)


def _open_cache() -> _Cache:
    """The cache, opened and checked; else the private one, with a one-line notice. ``_Refused`` when neither."""
    base = _configured()
    try:
        cache = _Cache(base, _open_dir(base, create=True), False)
    except _Refused as e:
        why = str(e)
    except OSError as e:
        why = f"cannot create {base} ({e.strerror or e})"
    else:
        _prune(cache)
        return cache
    private = _private_dir()
    notice(("cache", str(base)), f"{why}; compiled code goes to a private temporary cache, {private}")
    return _open_private()


def _open_private() -> _Cache:
    private = _private_dir()
    try:
        return _Cache(private, _open_dir(private), True)
    except OSError as e:
        raise _Refused(f"the private cache {private} cannot be opened ({e.strerror or e})") from None


@contextlib.contextmanager
def _opened(open_cache=_open_cache):
    cache = open_cache()
    try:
        yield cache
    finally:
        os.close(cache.fd)


def cache_dir() -> Path:
    """Where compiled libraries live (see the module docstring); never raises."""
    try:
        with _opened() as cache:
            return cache.path
    except _Refused:
        return _configured()


def compiler() -> str | None:
    """The C compiler to use ($CC, else cc, gcc or clang), or None when there is none or RPRS_NO_COMPILE is set."""
    if _no_compile():
        return None
    for name in filter(None, (os.environ.get("CC"), "cc", "gcc", "clang")):
        path = shutil.which(name)
        if path:
            return path
    return None


@memo
def compiler_version(cc: str) -> str:
    """The first line of ``cc --version``, once per process."""
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.splitlines()[0] if out else "unknown"


def _fallback(functions, key, reason):
    notice(("vm", key), f"{reason}; using CasADi's virtual machine (slower)")
    return list(functions)


def _read_own(fd: int, name: str, limit: int | None = None) -> bytes:
    """The bytes of ``name`` in the cache folder ``fd``: a regular file of ours that others cannot write."""
    return read_trusted(fd, name, limit)


def _read_entry(cache: _Cache, name: str) -> bytes | str | None:
    """The checked bytes of the library ``name`` in the cache; None when it is not there; why not, when it is bad."""
    try:
        data = _read_own(cache.fd, name)
    except FileNotFoundError:
        return None
    except _Refused as e:
        return e.reason
    except OSError as e:
        return f"cannot be read ({e.strerror or e})"
    try:
        recorded = _read_own(cache.fd, name + ".sha256", limit=4096).decode("ascii").strip()
    except (_Refused, OSError, UnicodeDecodeError):
        recorded = None
    if recorded != hashlib.sha256(data).hexdigest():
        return "does not match its recorded hash"
    return _elf_problem(data) or data


def _put(fd: int, name: str, data: bytes, mode: int) -> None:
    """Write ``name`` in the folder ``fd`` whole or not at all: a temporary file beside it, then a rename."""
    tmp = f".{name}.{os.getpid()}-{os.urandom(4).hex()}.tmp"
    f = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, mode, dir_fd=fd)
    try:
        with os.fdopen(f, "wb") as out:
            out.write(data)
        os.replace(tmp, name, src_dir_fd=fd, dst_dir_fd=fd)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp, dir_fd=fd)
        raise


def _keep(cache: _Cache, name: str, data: bytes) -> Path | None:
    """Store a library in the cache, its hash first; where the cache cannot be written, in the private one.

    Returns the folder that holds it, or None when neither could (this process still has its copy).
    """
    side = (hashlib.sha256(data).hexdigest() + "\n").encode()
    try:
        _put(cache.fd, name + ".sha256", side, 0o644)  # the hash is in place before the library is
        _put(cache.fd, name, data, 0o755)
        return cache.path
    except OSError as e:
        if cache.private:
            return None
        why = e.strerror or str(e)
    try:
        with _opened(_open_private) as private:
            notice(
                ("write", str(cache.path)),
                f"cannot write into {cache.path} ({why}); compiled code goes to a private temporary cache, "
                f"{private.path}",
            )
            return _keep(private, name, data)
    except _Refused:
        return None


def _move_aside_at(cache: _Cache, name: str) -> None:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for n in (name, name + ".sha256"):
        try:
            os.replace(n, f"{n}.bad-{stamp}-{os.getpid()}", src_dir_fd=cache.fd, dst_dir_fd=cache.fd)
        except FileNotFoundError:
            pass
        except OSError:
            with contextlib.suppress(OSError):
                os.unlink(n, dir_fd=cache.fd)


def move_aside(lib: Path) -> None:
    """Move a library of the cache aside (a file that ``c_library`` or ``shared_library`` gave), so the next
    call compiles it again; nothing happens where the cache cannot be written."""
    folder, name = _origins.get(Path(lib), (Path(lib).parent, Path(lib).name))
    try:
        fd = _open_dir(folder)
    except (_Refused, OSError):
        return
    try:
        _move_aside_at(_Cache(folder, fd, False), name)
    finally:
        os.close(fd)


def _private_copy(data: bytes, name: str, origin: Path | None = None) -> Path:
    """Checked library bytes, copied into this process's private folder to be loaded from there.

    What is loaded is then exactly what was checked, whatever happens to the cache meanwhile.
    The copy lives until the process exits (ctypes may load it later). Raises ``_Refused`` or OSError.
    """
    folder = _private_dir() / hashlib.sha256(data).hexdigest()[:16]
    copy = folder / name
    if origin is not None:
        _origins[copy] = (origin, name)
    with contextlib.suppress(OSError):
        if copy.read_bytes() == data:
            return copy
    folder.mkdir(mode=0o700, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as out:
            out.write(data)
        os.replace(tmp, copy)  # a new file: a copy already loaded stays as it was mapped
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return copy


def _kill_group(proc: subprocess.Popen) -> None:
    with contextlib.suppress(OSError):
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and what it started (cc1, as, ld)
    with contextlib.suppress(OSError):
        proc.kill()
    proc.wait()


def _compile(
    cc: str, source: bytes, cache: _Cache, lib: str, name: str, sources=(), flags=(), headers=None, base_flags=CFLAGS
) -> bytes | str:
    """Compile in this process's private folder; the library's bytes, or an error text.

    ``sources`` are more (file name, C) pairs compiled in, ``headers`` files written beside
    them (by name) for them to include, ``flags`` more arguments after the sources. The
    compiler runs in its own process group, killed whole if the wait is interrupted.
    """
    size = len(source) + sum(len(text) for _, text in sources)
    later = "for this run only (a private cache)" if cache.private else f"once; later runs load it from {cache.path}"
    print(f"rprs: compiling {name} ({size // 1024} kB of C) {later}", file=sys.stderr, flush=True)
    COMPILES["count"] += 1
    try:
        with tempfile.TemporaryDirectory(dir=_private_dir()) as tmp:
            for fname, data in (headers or {}).items():
                Path(tmp, fname).write_bytes(data)
            src = Path(tmp, f"{name}.c")
            src.write_bytes(source)
            extra = [Path(tmp, file) for file, _ in sources]
            for path, (_, text) in zip(extra, sources):
                path.write_bytes(text)
            out = Path(tmp, lib)
            # Flags (libraries among them) after the sources: a linker with --as-needed drops a
            # shared library named before the objects that use it.
            command = [cc, *base_flags, str(src), *map(str, extra), "-o", str(out), *flags, "-lm"]
            proc = subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
                start_new_session=True,
            )
            try:
                _, err = proc.communicate()
            except BaseException:  # an interrupt (SIGTERM, Ctrl-C): no compiler left running
                _kill_group(proc)
                raise
            if proc.returncode != 0:
                said = " ".join(err.split())[:200] or f"{cc} exited {proc.returncode} and said nothing"
                return f"compiling {name} failed ({said})"
            return out.read_bytes()
    except _Refused as e:
        return f"compiling {name} failed ({e})"
    except OSError as e:
        return f"compiling {name} failed ({e.strerror or e})"


def _elf_problem(data: bytes) -> str | None:
    """Why ELF library bytes would crash or fail dlopen (truncated, another machine), or None.

    dlopen of a truncated library can kill the process (SIGBUS), so the header and the
    extent of every loadable segment are checked first. Only 64-bit little-endian ELF,
    the build's own kind, is examined; anything else is left to dlopen.
    """
    try:
        with open(sys.executable, "rb") as f:
            own = f.read(20)
    except OSError:
        return None
    if own[:4] != b"\x7fELF" or own[4] != 2 or own[5] != 1:
        return None
    if data[:4] != b"\x7fELF":
        return "is not an ELF library"
    if data[4] != 2 or data[5] != 1 or len(data) < 64 or data[18:20] != own[18:20]:
        return "was built for another machine"

    def u(off, n):
        return int.from_bytes(data[off : off + n], "little")

    phoff, shoff, phentsize, phnum, shentsize, shnum = u(32, 8), u(40, 8), u(54, 2), u(56, 2), u(58, 2), u(60, 2)
    if phoff + phnum * phentsize > len(data) or shoff + shnum * shentsize > len(data):
        return "is truncated"
    for k in range(phnum):
        off = phoff + k * phentsize
        if u(off, 4) == 1 and u(off + 8, 8) + u(off + 32, 8) > len(data):  # PT_LOAD beyond the end
            return "is truncated"
    return None


def _load(copy: Path, functions) -> list[ca.Function] | None:
    try:
        return [ca.external(f.name(), str(copy)) for f in functions]
    except RuntimeError:
        return None


def compile_library(functions: list[ca.Function], name: str) -> list[ca.Function]:
    """Compile Functions into one shared library (cached) and return them loaded as externals.

    Falls back to the given (virtual-machine) Functions, with a one-line message, when no
    compiler is found, compilation fails, no cache or private folder can hold the library,
    or a library cannot be loaded even after one fresh compile.
    """
    built = shared_library(functions, name)
    if isinstance(built, str):
        return _fallback(functions, name, built)
    return built[0]


def shared_library(functions: list[ca.Function], name: str, sources=(), flags=()):
    """The library of compile_library, with more C in it: (loaded Functions, library file), or why not.

    Parameters
    ----------
    functions : the CasADi Functions to generate C for
    name : the library's name (its file is ``{name}_{key}.so`` in the cache)
    sources : (file name, C source bytes) pairs, compiled into the same library, e.g. a loop
        that calls the generated Functions through their C API
    flags : more compiler arguments, after the sources (include folders, libraries to link, an rpath)

    Returns
    -------
    (list of casadi.Function, pathlib.Path), or a one-line reason (str) when there is no
    compiler, the compile fails, no folder can hold the library, or the library does not
    load even after one fresh compile. The path is the private copy that was loaded (it
    lives until the process exits), so ctypes gets the same, checked, library. The caller
    chooses its own fallback; nothing is printed for it here. The sources and flags enter
    the cache key, and the library gets the same hash and ELF checks.
    """
    if _no_compile():
        return "RPRS_NO_COMPILE is set"
    cc = compiler()
    if cc is None and not _shipped:
        return "no C compiler found"
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for f in functions:
            gen.add(f)
        gen.generate(tmp + os.sep)
        source = Path(tmp, f"{name}.c").read_bytes()
    sources, flags = [(str(file), bytes(text)) for file, text in sources], [str(x) for x in flags]
    # More C and flags enter the key; without them it is the key compile_library always had.
    extra = b"".join(b"\0" + file.encode() + b"\0" + text for file, text in sources)
    extra += b"".join(b"\0" + flag.encode() for flag in flags)
    portable = source_key(source + extra)
    shipped = _from_shipped(portable, functions, name, start)
    if shipped is not None:
        return shipped
    if cc is None:
        return "no C compiler found"
    # casadi's stub omits __version__, which casadi sets at import.
    ident = " ".join([cc, compiler_version(cc), *CFLAGS, ca.__version__, platform.machine(), sys.platform])  # type: ignore[attr-defined]
    key = hashlib.sha256(source + ident.encode() + extra + f"\0uid={_user()}".encode()).hexdigest()[:16]
    if key in _loaded:
        return _loaded[key], _files[key][1]
    lib = f"{name}_{key}.so"
    try:
        with _opened() as cache:
            built = _from_cache(cache, lib, functions)
            cached = built is not None
            if built is None:
                data = _compile(cc, source, cache, lib, name, sources, flags)
                if isinstance(data, str):
                    return data
                why = _elf_problem(data)
                if why is not None:
                    return f"the freshly compiled {lib} {why}"
                copy = _private_copy(data, lib, _keep(cache, lib, data))
                loaded = _load(copy, functions)
                if loaded is None:
                    return f"the freshly compiled {lib} does not load"
                built = loaded, copy
    except _Refused as e:
        return f"no folder can hold {lib} ({e})"
    except OSError as e:
        return f"no folder can hold {lib} ({e.strerror or e})"
    return _register(key, name, lib, built[1], portable, built[0], start, cached)


def _from_cache(cache: _Cache, lib: str, functions) -> tuple[list[ca.Function], Path] | None:
    """(loaded Functions, private copy) of the library ``lib`` in the cache, or None: not there, or bad
    (then moved aside, with a notice)."""
    got = _read_entry(cache, lib)
    if isinstance(got, bytes):
        copy = _private_copy(got, lib, cache.path)
        loaded = _load(copy, functions)
        if loaded is not None:
            return loaded, copy
        got = "does not load"
    if got is not None:
        _discard(cache, lib, got)
    return None


def _discard(cache: _Cache, lib: str, why: str) -> None:
    notice(("bad", str(cache.path / lib)), f"{lib} in the cache {why}; moved aside, compiling it again")
    _move_aside_at(cache, lib)


def _register(key: str, name: str, lib: str, copy: Path, portable: str, loaded, start: float, cached: bool):
    """Keep a loaded library for this process (and for shipping to workers); log its time."""
    COMPILE_LOG[name] = (time.perf_counter() - start, cached)
    _loaded[key] = loaded
    _files[key] = (lib, copy, portable)
    return loaded, copy


def source_key(generated: bytes) -> str:
    """The key of a library by what it computes: its generated C (and extra C and flags), CasADi, the machine.

    Unlike the cache key, no compiler enters it, so that a process without the client's
    compiler still finds the client's library for the same source.
    """
    ident = " ".join([ca.__version__, platform.machine(), sys.platform])  # type: ignore[attr-defined]  # not in casadi's stub
    return hashlib.sha256(generated + b"\0" + ident.encode()).hexdigest()[:16]


def _from_shipped(portable: str, functions, name: str, start: float):
    """(loaded Functions, file) of the library shipped for this source, or None (none shipped, or it fails)."""
    if portable not in _shipped:
        return None
    lib, copy = _shipped[portable]
    key = f"shipped-{portable}"
    if key in _loaded:
        return _loaded[key], copy
    loaded = _load(copy, functions)
    if loaded is None:
        notice(("shipped", lib), f"the shipped library {lib} does not load here; building this process's own")
        del _shipped[portable]
        return None
    return _register(key, name, lib, copy, portable, loaded, start, True)


def c_library(source: bytes, name: str, extra: dict[str, bytes] | None = None, flags: list[str] = CFLAGS) -> Path:
    """Compile hand-made C (not CasADi Functions) into a shared library in the cache, once; the file to load.

    ``source`` is the C file (compiled as ``name.c``), ``extra`` the files it includes, by name.
    The cache key covers all of them, the flags, the compiler and the user, as for
    ``compile_library``. A cached library that fails its checks (hash, owner, mode, ELF) is
    moved aside and compiled again. The path returned is this process's private copy of the
    checked bytes (it lives until the process exits); ``move_aside`` takes it.

    Raises
    ------
    RuntimeError
        When there is no C compiler (or RPRS_NO_COMPILE is set), the compiler fails, or no
        folder can hold the library: such C has no virtual machine to fall back on.
    """
    cc = compiler()
    if cc is None:
        raise RuntimeError(
            f"cannot build {name}: "
            + (
                "RPRS_NO_COMPILE is set"
                if _no_compile()
                else "no C compiler found (set CC, or install cc, gcc or clang)"
            )
        )
    extra = dict(sorted((extra or {}).items()))
    ident = " ".join([cc, compiler_version(cc), *flags, platform.machine(), sys.platform, f"uid={_user()}"])
    digest = hashlib.sha256(source + ident.encode())
    for fname, text in extra.items():
        digest.update(fname.encode() + b"\0" + text)
    lib = f"{name}_{digest.hexdigest()[:16]}.so"
    try:
        with _opened() as cache:
            got = _read_entry(cache, lib)
            if isinstance(got, bytes):
                return _private_copy(got, lib, cache.path)
            if isinstance(got, str):
                _discard(cache, lib, got)
            data = _compile(cc, source, cache, lib, name, headers=extra, base_flags=flags)
            if isinstance(data, str):
                raise RuntimeError(data)
            why = _elf_problem(data)
            if why is not None:
                raise RuntimeError(f"the freshly compiled {lib} {why}")
            return _private_copy(data, lib, _keep(cache, lib, data))
    except _Refused as e:
        raise RuntimeError(f"cannot build {name}: no folder can hold {lib} ({e})") from None
    except OSError as e:
        raise RuntimeError(f"cannot build {name}: no folder can hold {lib} ({e.strerror or e})") from None


def forget_loaded() -> None:
    """Forget the libraries this process has loaded (so the next call finds them on disk again)."""
    _loaded.clear()


def library_files(exclude=()) -> list[tuple[str, bytes, str, str]]:
    """(file name, bytes, sha256, source key) of every library this process has loaded, to ship to workers.

    The bytes are those of the private copy that was loaded. Libraries whose file name is in
    ``exclude`` (already shipped) are left out unread.
    """
    out, seen = [], set(exclude)
    for lib, copy, portable in _files.values():
        if lib in seen:
            continue
        seen.add(lib)
        data = copy.read_bytes()
        out.append((lib, data, hashlib.sha256(data).hexdigest(), portable))
    return out


def install_library_files(items) -> list[Path]:
    """Put shipped libraries into this process's cache, after checking each one's SHA-256.

    ``items`` are (file name, bytes, sha256) or (file name, bytes, sha256, source key), as
    ``library_files`` gives them. With a source key, this process then loads that library
    (from its private copy) for that source instead of compiling its own (see the module
    docstring). Returns where each library was stored (its private copy where no cache
    could be written).

    Raises
    ------
    ValueError
        When a library's bytes do not match its SHA-256, or its name is not a plain ``*.so``
        file name; nothing of that library is written.
    """
    done = []
    try:
        with _opened() as cache:
            for item in items:
                name, data, digest = item[:3]
                if hashlib.sha256(data).hexdigest() != digest:
                    raise ValueError(f"shipped library {name!r} does not match its SHA-256; refused")
                if "/" in name or "\0" in name or name.startswith(".") or not name.endswith(".so"):
                    raise ValueError(f"shipped library {name!r} is not a plain *.so file name; refused")
                where = cache.path if _read_entry(cache, name) == data else _keep(cache, name, data)
                copy = _private_copy(data, name, where)
                if len(item) > 3 and item[3]:
                    why = _elf_problem(data)
                    if why is None:
                        _shipped[str(item[3])] = (name, copy)
                    else:
                        notice(("shipped", name), f"the shipped library {name} {why}; building this process's own")
                done.append(copy if where is None else where / name)
    except (_Refused, OSError) as e:
        notice(("install", str(e)), f"shipped libraries cannot be installed ({e}); building this process's own")
    return done


# Every Dask executor ships the libraries this process has loaded to its workers.
parallel.ship_libraries(library_files, install_library_files)

__all__ = [
    "compile_library",
    "shared_library",
    "c_library",
    "cache_dir",
    "compiler",
    "COMPILE_LOG",
    "COMPILES",
    "library_files",
    "install_library_files",
    "forget_loaded",
    "move_aside",
    "source_key",
]
