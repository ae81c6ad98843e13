"""Generate C for CasADi Functions, compile it once, and cache the library on disk.

The cache key is a hash of the generated source, the compiler command and its
version, the machine architecture and the CasADi version, so a second process (or a
second test session, or a worker) reuses the library without recompiling, and a home
folder shared between x86 and ARM never loads the wrong binary.

The cache is ``$RPRS_CACHE_DIR``, else the user cache folder (``$XDG_CACHE_HOME/rprs``
when that is an absolute path, else ``~/.cache/rprs``; platformdirs' choice on other
systems). It is created 0700. A folder that other users can write to, or that is not
the user's own, is refused, with a one-line warning, for a private temporary cache.
Beside each library lies its SHA-256; a library whose bytes do not match it, or that
fails to load (truncated, garbage, another architecture), is moved aside and compiled
again, once; if that fails too, the Functions run on CasADi's virtual machine. Every
such event says so in one line on stderr. ``RPRS_NO_COMPILE=1`` (any value but
empty, 0, false or no) uses the virtual machine throughout.

A library can also arrive from another process with its bytes and SHA-256
(``install_library_files``: a Dask worker gets the client's libraries so). It is then
registered under a key of the generated source alone (no compiler in it), and this
process loads that very library for that source, before compiling anything: a worker
without the client's disk, or without a compiler, or with another compiler version,
runs the client's binary, and so gives the client's numbers.

``shared_library`` builds the same kind of library with more C in it (hand-written
sources that call the generated Functions, extra compiler and linker arguments, both
part of the key) and hands back its file as well, for a caller that loads it with
ctypes and chooses its own fallback (the MuJoCo co-simulation loop).
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import stat
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca

from rprs.runtime import memo, say_once

CFLAGS = ["-O2", "-fPIC", "-shared"]
_loaded: dict[str, list[ca.Function]] = {}  # key -> loaded Functions, this process
_files: dict[str, tuple[Path, str]] = {}  # key -> (library file, source key), this process (to ship to workers)
_shipped: dict[str, Path] = {}  # source key -> a library installed from another process (install_library_files)
_private: Path | None = None

# Compile times of this process, name -> (seconds, from cache), for the benchmarks.
COMPILE_LOG: dict[str, tuple[float, bool]] = {}
# How many times this process ran the C compiler (a GA over designs must not add to it).
COMPILES = {"count": 0}


def notice(key, message: str) -> None:
    """One line on stderr, once per process and key: what the cache did and why."""
    say_once(("codegen", key), message)


def _no_compile() -> bool:
    return os.environ.get("RPRS_NO_COMPILE", "").strip().lower() not in ("", "0", "false", "no")


def _default_dir() -> Path:
    if sys.platform not in ("darwin", "win32"):  # the XDG rule: unset, empty or relative means ~/.cache
        xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
        base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache"
        return base / "rprs"
    import platformdirs

    return Path(platformdirs.user_cache_dir("rprs", appauthor=False))


def _private_dir() -> Path:
    global _private
    if _private is None:
        _private = Path(tempfile.mkdtemp(prefix="rprs-cache-"))
    return _private


def _safe(path: Path) -> str | None:
    """Why a cache folder cannot be trusted, or None when it can."""
    st = path.stat()
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"{path} belongs to another user"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"{path} is writable by other users (mode {stat.S_IMODE(st.st_mode):o})"
    return None


def cache_dir() -> Path:
    """Where compiled libraries live (see the module docstring); never raises."""
    env = os.environ.get("RPRS_CACHE_DIR", "").strip()
    base = Path(env) if env else _default_dir()
    try:
        base.mkdir(mode=0o700, parents=True, exist_ok=True)
        why = _safe(base)
    except OSError as e:
        why = f"cannot create {base} ({e.strerror or e})"
    if why is not None:
        private = _private_dir()
        notice(("cache", str(base)), f"{why}; compiled code goes to a private temporary cache, {private}")
        return private
    return base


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


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _sidecar(lib: Path) -> Path:
    return lib.with_name(lib.name + ".sha256")


def _move_aside(lib: Path) -> None:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for p in (lib, _sidecar(lib)):
        if p.exists():
            try:
                os.replace(p, p.with_name(f"{p.name}.bad-{stamp}-{os.getpid()}"))
            except OSError:
                p.unlink(missing_ok=True)


def _compile(
    cc: str, source: bytes, lib: Path, name: str, sources=(), flags=(), headers=None, base_flags=CFLAGS
) -> str | None:
    """Compile into lib atomically, hash sidecar first; return an error text, or None.

    ``sources`` are more (file name, C) pairs compiled in, ``headers`` files written beside
    them (by name) for them to include, ``flags`` more arguments after the sources.
    """
    size = len(source) + sum(len(text) for _, text in sources)
    print(
        f"rprs: compiling {name} ({size // 1024} kB of C) once; later runs load it from {lib.parent}",
        file=sys.stderr,
        flush=True,
    )
    COMPILES["count"] += 1
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        for fname, data in (headers or {}).items():
            Path(tmp, fname).write_bytes(data)
        src = Path(tmp, f"{name}.c")
        src.write_bytes(source)
        extra = [Path(tmp, file) for file, _ in sources]
        for path, (_, text) in zip(extra, sources):
            path.write_bytes(text)
        out = Path(tmp, lib.name)
        # Flags (libraries among them) after the sources: a linker with --as-needed drops a
        # shared library named before the objects that use it.
        proc = subprocess.run(
            [cc, *base_flags, str(src), *map(str, extra), "-o", str(out), *flags, "-lm"], capture_output=True, text=True
        )
        if proc.returncode != 0:
            said = " ".join(proc.stderr.split())[:200] or f"{cc} exited {proc.returncode} and said nothing"
            return f"compiling {name} failed ({said})"
        side = Path(tmp, lib.name + ".sha256")
        side.write_text(_sha256(out) + "\n")
        os.replace(side, _sidecar(lib))  # the hash is in place before the library is
        os.replace(out, lib)  # atomic: a half-written library is never seen
    return None


def _verified(lib: Path) -> bool:
    try:
        return _sidecar(lib).read_text().strip() == _sha256(lib)
    except OSError:
        return False


def _elf_problem(lib: Path) -> str | None:
    """Why an ELF library would crash or fail dlopen (truncated, another machine), or None.

    dlopen of a truncated library can kill the process (SIGBUS), so the header and the
    extent of every loadable segment are checked first. Only 64-bit little-endian ELF,
    the build's own kind, is examined; anything else is left to dlopen.
    """
    try:
        with open(sys.executable, "rb") as f:
            own = f.read(20)
        data = lib.read_bytes()
    except OSError as e:
        return f"cannot be read ({e.strerror or e})"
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


def _load(lib: Path, functions) -> list[ca.Function] | None:
    if _elf_problem(lib) is not None:
        return None
    try:
        return [ca.external(f.name(), str(lib)) for f in functions]
    except RuntimeError:
        return None


def compile_library(functions: list[ca.Function], name: str) -> list[ca.Function]:
    """Compile Functions into one shared library (cached) and return them loaded as externals.

    Falls back to the given (virtual-machine) Functions, with a one-line message, when no
    compiler is found, compilation fails, or a library cannot be loaded even after one
    fresh compile.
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
    compiler, the compile fails, or the library does not load even after one fresh compile.
    The caller chooses its own fallback; nothing is printed for it here. The sources and
    flags enter the cache key, and the library gets the same hash and ELF checks.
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
    key = hashlib.sha256(source + ident.encode() + extra).hexdigest()[:16]
    if key in _loaded:
        return _loaded[key], _files[key][0]
    lib = cache_dir() / f"{name}_{key}.so"
    cached = lib.exists()
    loaded = None
    if cached and _verified(lib):
        loaded = _load(lib, functions)
    if cached and loaded is None:
        why = "does not match its recorded hash" if not _verified(lib) else (_elf_problem(lib) or "does not load")
        notice(("bad", str(lib)), f"{lib.name} in the cache {why}; moved aside, compiling it again")
        _move_aside(lib)
        cached = False
    if loaded is None:
        error = _compile(cc, source, lib, name, sources, flags)
        if error is not None:
            return error
        loaded = _load(lib, functions)
        if loaded is None:
            return f"the freshly compiled {lib.name} does not load"
    return _register(key, name, lib, portable, loaded, start, cached)


def _register(key: str, name: str, lib: Path, portable: str, loaded, start: float, cached: bool):
    """Keep a loaded library for this process (and for shipping to workers); log its time."""
    COMPILE_LOG[name] = (time.perf_counter() - start, cached)
    _loaded[key] = loaded
    _files[key] = (lib, portable)
    return loaded, lib


def source_key(generated: bytes) -> str:
    """The key of a library by what it computes: its generated C (and extra C and flags), CasADi, the machine.

    Unlike the cache key, no compiler enters it, so that a process without the client's
    compiler still finds the client's library for the same source.
    """
    ident = " ".join([ca.__version__, platform.machine(), sys.platform])  # type: ignore[attr-defined]  # not in casadi's stub
    return hashlib.sha256(generated + b"\0" + ident.encode()).hexdigest()[:16]


def _from_shipped(portable: str, functions, name: str, start: float):
    """(loaded Functions, file) of the library shipped for this source, or None (none shipped, or it fails)."""
    lib = _shipped.get(portable)
    if lib is None:
        return None
    key = f"shipped-{portable}"
    if key in _loaded:
        return _loaded[key], lib
    loaded = _load(lib, functions) if _verified(lib) else None
    if loaded is None:
        notice(("shipped", str(lib)), f"the shipped library {lib.name} does not load here; building this process's own")
        del _shipped[portable]
        return None
    return _register(key, name, lib, portable, loaded, start, True)


def c_library(source: bytes, name: str, extra: dict[str, bytes] | None = None, flags: list[str] = CFLAGS) -> Path:
    """Compile hand-made C (not CasADi Functions) into a shared library in the cache, once; return its path.

    ``source`` is the C file (compiled as ``name.c``), ``extra`` the files it includes, by name.
    The cache key covers all of them, the flags and the compiler, as for ``compile_library``. A
    cached library whose bytes do not match its recorded hash, or that is not a loadable ELF
    file, is moved aside and compiled again.

    Raises
    ------
    RuntimeError
        When there is no C compiler (or RPRS_NO_COMPILE is set), or the compiler fails: such C
        has no virtual machine to fall back on.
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
    ident = " ".join([cc, compiler_version(cc), *flags, platform.machine(), sys.platform])
    digest = hashlib.sha256(source + ident.encode())
    for fname, data in extra.items():
        digest.update(fname.encode() + b"\0" + data)
    lib = cache_dir() / f"{name}_{digest.hexdigest()[:16]}.so"
    if lib.exists() and _verified(lib) and _elf_problem(lib) is None:
        return lib
    if lib.exists():
        notice(
            ("bad", str(lib)),
            f"{lib.name} in the cache does not match its recorded hash or is not a "
            "loadable library; moved aside, compiling it again",
        )
        _move_aside(lib)
    error = _compile(cc, source, lib, name, headers=extra, base_flags=flags)
    if error is not None:
        raise RuntimeError(error)
    return lib


def forget_loaded() -> None:
    """Forget the libraries this process has loaded (so the next call finds them on disk again)."""
    _loaded.clear()


def library_files(exclude=()) -> list[tuple[str, bytes, str, str]]:
    """(file name, bytes, sha256, source key) of every library this process has loaded, to ship to workers.

    Libraries whose file name is in ``exclude`` (already shipped) are left out unread.
    """
    out, seen = [], set(exclude)
    for lib, portable in _files.values():
        if lib.name in seen:
            continue
        seen.add(lib.name)
        data = lib.read_bytes()
        out.append((lib.name, data, hashlib.sha256(data).hexdigest(), portable))
    return out


def install_library_files(items) -> list[Path]:
    """Put shipped libraries into this process's cache, after checking each one's SHA-256.

    ``items`` are (file name, bytes, sha256) or (file name, bytes, sha256, source key), as
    ``library_files`` gives them. With a source key, this process then loads that library
    for that source instead of compiling its own (see the module docstring).

    Raises
    ------
    ValueError
        When a library's bytes do not match its SHA-256, or its name is not a plain ``*.so``
        file name; nothing of that library is written.
    """
    from rprs.files import write_bytes, write_text

    base = cache_dir()
    done = []
    for item in items:
        name, data, digest = item[:3]
        if hashlib.sha256(data).hexdigest() != digest or "/" in name or not name.endswith(".so"):
            raise ValueError(f"shipped library {name!r} does not match its SHA-256; refused")
        lib = base / name
        if not (lib.exists() and _verified(lib) and _sha256(lib) == digest):
            write_text(_sidecar(lib), digest + "\n")
            write_bytes(lib, data)
        if len(item) > 3 and item[3]:
            _shipped[str(item[3])] = lib
        done.append(lib)
    return done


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
    "source_key",
]
