"""Generate C for CasADi Functions, compile it once, and cache the library on disk.

The cache key is a hash of the generated source, the compiler command and the
CasADi version, so a second process (or a second test session) reuses the
library without recompiling. Set ``RPRS_CACHE_DIR`` to move the cache, and
``RPRS_NO_COMPILE=1`` to use CasADi's virtual machine throughout.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca

CFLAGS = ["-O2", "-fPIC", "-shared"]
_warned = False
_loaded: dict[str, list[ca.Function]] = {}

# Compile times of this process, name -> (seconds, from cache), for the benchmarks.
COMPILE_LOG: dict[str, tuple[float, bool]] = {}


def cache_dir() -> Path:
    """Where compiled libraries live: $RPRS_CACHE_DIR, else the user cache directory."""
    env = os.environ.get("RPRS_CACHE_DIR")
    base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "rprs"
    base.mkdir(parents=True, exist_ok=True)
    return base


def compiler() -> str | None:
    """The C compiler to use ($CC, else cc, gcc or clang), or None when there is none."""
    if os.environ.get("RPRS_NO_COMPILE"):
        return None
    for name in filter(None, (os.environ.get("CC"), "cc", "gcc", "clang")):
        path = shutil.which(name)
        if path:
            return path
    return None


def _fallback(functions, reason):
    global _warned
    if not _warned:
        _warned = True
        warnings.warn(f"rprs: {reason}; using CasADi's virtual machine (slower)", stacklevel=3)
    return list(functions)


def compile_library(functions: list[ca.Function], name: str) -> list[ca.Function]:
    """Compile Functions into one shared library (cached) and return them loaded as externals.

    Falls back to the given (virtual-machine) Functions, with a one-line warning, when
    no compiler is found or compilation fails.
    """
    cc = compiler()
    if cc is None:
        return _fallback(functions, "no C compiler found" if not os.environ.get("RPRS_NO_COMPILE")
                         else "RPRS_NO_COMPILE is set")
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for f in functions:
            gen.add(f)
        gen.generate(tmp + os.sep)
        source = Path(tmp, f"{name}.c").read_bytes()
    key = hashlib.sha256(source + " ".join([cc, *CFLAGS, ca.__version__]).encode()).hexdigest()[:16]
    if key in _loaded:
        return _loaded[key]
    lib = cache_dir() / f"{name}_{key}.so"
    cached = lib.exists()
    if not cached:
        print(f"rprs: compiling {name} ({len(source) // 1024} kB of C) once; later runs load it from {lib.parent}",
              file=sys.stderr, flush=True)
        with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
            src = Path(tmp, f"{name}.c")
            src.write_bytes(source)
            out = Path(tmp, lib.name)
            proc = subprocess.run([cc, *CFLAGS, str(src), "-o", str(out), "-lm"], capture_output=True, text=True)
            if proc.returncode != 0:
                return _fallback(functions, f"compiling {name} failed ({proc.stderr.strip()[:200]})")
            os.replace(out, lib)  # atomic: a half-written library is never seen
    loaded = [ca.external(f.name(), str(lib)) for f in functions]
    COMPILE_LOG[name] = (time.perf_counter() - start, cached)
    _loaded[key] = loaded
    return loaded
