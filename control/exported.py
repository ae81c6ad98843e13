"""An exported law read back: its manifest and sources checked, built and loaded with ctypes (``load_law``).

``load_law`` reads the sources through descriptors it checked (the folder and each file it reads
are the user's own, or root's, and nobody else can write them), builds those bytes with the system's
C compiler into a shared library (cached like the model's, keyed by a hash of the sources), loads it
with ctypes and returns an object with ``reset()`` and ``step(mu_m, dmu_m, ref) -> (tau_c, eta_hat)``
that ``harness.simulate(law=...)`` runs in place of the built-in law. Its sizes are the library's own
(``rprs_<c>_n_state()``); a manifest that says otherwise is refused.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import stat
import threading
from collections import Counter
from pathlib import Path

import numpy as np

from rprs.dynamics.robot import get, robot_of
from rprs.util.files import Untrusted, open_trusted_dir, read_trusted

from .laws import LAWS, NAME, TS, ControlLaw, Gains, check_period
from .plants import library_name

# /2: the library states its own sizes (rprs_<c>_n_state, rprs_<c>_sz_w); /3: any ControlLaw, whose
# disturbance estimate is read after the step (rprs_<c>_last_eta)
FORMAT = "rprs-controller/3"


STATUS = {0: "ok", 1: "bad_input", 2: "singular", 3: "not_finite"}


# The flags the shared library is built with: those the header promises, less -Werror (another
# compiler's new warning must not stop a simulation), plus what a shared library needs.
LIB_FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-fPIC", "-shared"]


def check(controller, Ts: float) -> None:
    """ValueError for a controller that is neither a ``ControlLaw`` nor a law's name, or a bad period."""
    if not isinstance(controller, ControlLaw) and not (isinstance(controller, str) and NAME.fullmatch(controller)):
        raise ValueError(
            f"controller must be one of {', '.join(LAWS)}, a ControlLaw or an exported law's name, got {controller!r}"
        )
    check_period(Ts)


def manifest_gains(law: ControlLaw, values: dict) -> dict:
    """The free parameters of a law as its manifest gives them: a number where every entry is the same, else a list."""
    return {k: float(values[k][0]) if np.all(values[k] == values[k][0]) else values[k].tolist() for k in law.free}


def design_text(geom) -> str:
    return robot_of(geom).design_text(geom)


def private_mode(path: Path) -> None:
    """Take away group and other write permission, which ``load_law`` refuses (a umask of 002 grants it)."""
    mode = stat.S_IMODE(os.stat(path).st_mode)
    if mode & (stat.S_IWGRP | stat.S_IWOTH):
        os.chmod(path, mode & ~(stat.S_IWGRP | stat.S_IWOTH))


def _untrusted(e: Untrusted, path: Path) -> ValueError:
    """The refusal of an exported law another user could have changed, with what to do about it."""
    if e.reason == str(e):  # a folder above it
        return ValueError(f"{e}: another user could swap {path} before it is built; export into a folder of your own")
    if "another user" in e.reason:
        return ValueError(
            f"{path} {e.reason}: only your own exported laws (or root's) are built and run; export it yourself"
        )
    if "writable by" in e.reason:
        return ValueError(
            f"{path} {e.reason}: its C could be changed before it is built; 'chmod go-w {path}' if it is yours"
        )
    return ValueError(f"{path} {e.reason}: export the law again")


def _read_trusted(dir_fd: int, folder: Path, name: str) -> bytes | None:
    """The bytes of ``name`` in the open folder, read through the descriptor that was checked; None if absent."""
    try:
        return read_trusted(dir_fd, name, root_ok=True)
    except FileNotFoundError:
        return None
    except Untrusted as e:
        if e.reason == "is a symbolic link":
            raise ValueError(f"{folder / name} is a symbolic link: only the export's own files are built") from None
        raise _untrusted(e, folder / name) from None
    except OSError as e:
        raise ValueError(f"cannot read {folder / name}: {e.strerror or e}") from None


def _manifest_problem(m: dict, c: str) -> str | None:
    """What is wrong with the fields of a manifest that the loader uses, or None."""

    def real(x) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

    sources = {f"rprs_{c}.c", f"rprs_{c}.h"}
    files = m.get("files")
    if not isinstance(files, dict) or set(files) != sources or not all(isinstance(v, str) for v in files.values()):
        return f"'files' must give the SHA-256 of {' and '.join(sorted(sources))}, and nothing else"
    for key in ("Ts", "estimate_scale"):
        if not real(m.get(key)):
            return f"{key!r} is not a finite number"
    gains = m.get("gains")
    want = LAWS[c].free if c in LAWS else None

    def values(v) -> bool:
        return real(v) or (isinstance(v, list) and bool(v) and all(map(real, v)))

    if (
        not isinstance(gains, dict)
        or (want is not None and set(gains) != set(want))
        or not all(map(values, gains.values()))
    ):
        return f"'gains' must give {', '.join(want) if want else 'the law parameters'} as finite numbers"
    name = m.get("robot", "rprs")  # an export from before the robots were named is the 3-RPRS's
    try:
        robot = get(name)
    except (ValueError, TypeError):
        return f"'robot' {name!r} is not a robot of this rprs"
    p_hat = m.get("p_hat")
    if not isinstance(p_hat, list) or len(p_hat) != robot.n_p or not all(map(real, p_hat)):
        return f"'p_hat' must be {robot.n_p} finite numbers (the {robot.title}'s inertia fields)"
    return None


def read_export(folder, controller: str) -> tuple[dict, dict[str, bytes]]:
    """The manifest of ``controller``'s law in ``folder`` and its sources' bytes, checked against each other.

    The folder is opened once and every file is read through a descriptor that was checked (the
    user's own or root's, writable by nobody else; no symbolic link), so the bytes returned are the
    bytes that were checked: build these, not the files again.

    Raises
    ------
    ValueError
        When the folder or a file is not to be trusted (naming it), the folder holds no export of
        that controller (naming what it holds), the manifest is not one, or a source no longer
        matches it.
    """
    from rprs.util.jsonout import loads_strict

    folder = Path(folder)
    try:
        dir_fd = open_trusted_dir(folder, what=str(folder), root_ok=True)
    except Untrusted as e:
        raise _untrusted(e, folder) from None
    except OSError:
        raise ValueError(
            f"--controller-lib {folder}: no such folder; write one with 'rprs export-controller'"
        ) from None
    try:
        path = folder / f"rprs_{controller}.json"
        text = _read_trusted(dir_fd, folder, path.name)
        if text is None:
            held = sorted(n[5:-5] for n in os.listdir(dir_fd) if n.startswith("rprs_") and n.endswith(".json"))
            what = f"the {', '.join(held)} law" if held else "no exported law"
            raise ValueError(
                f"{folder} holds {what}, not the {controller} law: export it with "
                f"'rprs export-controller --controller {controller} --out {folder}'"
            )
        try:
            m = loads_strict(text.decode())
        except ValueError as e:
            raise ValueError(f"{path} is not a readable manifest ({e})") from None
        fmt = m.get("format") if isinstance(m, dict) else None
        if isinstance(fmt, str) and fmt.startswith("rprs-controller/") and fmt != FORMAT:
            raise ValueError(f"{path} is of format {fmt}, this rprs reads {FORMAT}: export the law again")
        if fmt != FORMAT or m.get("controller") != controller:
            raise ValueError(f"{path} is not a manifest of the {controller} law ({FORMAT})")
        problem = _manifest_problem(m, controller)
        if problem:
            raise ValueError(f"{path}: {problem}; export the law again")
        sources = {}
        for name, digest in m["files"].items():
            data = _read_trusted(dir_fd, folder, name)
            if data is None or hashlib.sha256(data).hexdigest() != digest:
                raise ValueError(
                    f"{folder / name} is missing or was changed since it was exported: its constants are "
                    "no longer those of the manifest; export it again"
                )
            sources[name] = data
    finally:
        os.close(dir_fd)
    return m, sources


def read_manifest(folder, controller: str) -> dict:
    """The manifest of ``controller``'s law in ``folder``, checked against its sources (see ``read_export``)."""
    return read_export(folder, controller)[0]


def _manifest_geometry(m: dict):
    """The design a manifest was exported for (its robot's geometry), or None when it cannot be read."""
    try:
        robot = get(m.get("robot", "rprs"))
        fields = {k: tuple(v) if isinstance(v, list) else v for k, v in m["geometry"].items()}
        return robot.geometry(**fields)
    except (KeyError, TypeError, ValueError, AttributeError):
        return None


def _same_design(m: dict, geom) -> bool:
    theirs = _manifest_geometry(m)
    if theirs is None or type(theirs) is not type(geom):
        return False
    return theirs == geom and np.array_equal(theirs.vector(), geom.vector())


class ExportedLaw:
    """The exported C law, loaded from its shared library, as the harness runs an external law.

    ``step(mu_m, dmu_m, ref) -> (tau_c, eta_hat)``: eta_hat = Gamma Z before the step's update,
    as the built-in law reports it. Each step's return code is kept (``last_status``, and a count
    per code name in ``status_counts``), with its joint efforts ``last_rho``. ``sizes`` are the
    library's own (``rprs_<c>_n_state()``, ``rprs_<c>_sz_w()``), and the state is allocated from them,
    never from the manifest; ``folder`` is where it was exported (None if not known).
    """

    _locks: dict[str, threading.Lock] = {}

    def __init__(self, lib: Path, manifest: dict, folder=None):
        self.manifest = manifest
        self.controller, self.Ts = manifest["controller"], float(manifest["Ts"])
        # The paper's laws' gains as Gains; another law's as the mapping of its free parameters.
        self.gains = Gains(**manifest["gains"]) if self.controller in LAWS else dict(manifest["gains"])
        self.library = lib
        self.folder = None if folder is None else Path(folder)
        self._dll = ctypes.CDLL(str(lib))
        # dlopen gives every loader of one file the same static work array: one call at a time.
        self._lock = self._locks.setdefault(str(lib), threading.Lock())
        c = self.controller
        self.sizes = {}
        for key in ("n_state", "sz_w"):
            try:
                fn = getattr(self._dll, f"rprs_{c}_{key}")
            except AttributeError:
                raise ValueError(
                    f"{lib.name} does not state its sizes (rprs_{c}_{key}): export the law again"
                ) from None
            fn.argtypes, fn.restype = [], ctypes.c_int
            self.sizes[key] = int(fn())
        n = self.sizes["n_state"]
        paper = LAWS.get(c)
        if paper is not None and n != paper.n_state:
            raise ValueError(
                f"{lib.name} has a state of {n} doubles, not the {c} law's {paper.n_state}: export it again"
            )
        # Raw pointers, with the shapes checked in step(): ndpointer's checks would cost more than the law.
        self._step = getattr(self._dll, f"rprs_{c}_step")
        self._step.argtypes = [ctypes.c_void_p] * 6
        self._step.restype = ctypes.c_int
        try:
            self._eta = getattr(self._dll, f"rprs_{c}_last_eta")
        except AttributeError:
            raise ValueError(f"{lib.name} has no rprs_{c}_last_eta: export the law again") from None
        self._eta.argtypes = [ctypes.c_void_p]
        self._eta.restype = None
        self._state = np.zeros(max(n, 1))[:n]  # the C law writes it in place: never rebound
        self._state_ptr = self._state.ctypes.data
        self.last_status, self.last_rho = 0, np.zeros(6)
        self.status_counts: Counter = Counter()

    @property
    def state(self) -> np.ndarray:
        """A copy of the law's state [E (m s, rad s), Z (m, rad)]."""
        return self._state.copy()

    def reset(self) -> None:
        """Zero the state (E = Z = 0) and the counts, as at the start of a run."""
        self._state[:] = 0.0
        self.status_counts.clear()

    def step(self, mu_m, dmu_m, ref):
        """One control step: measured pose (m, rad), rate, reference (18) -> (tau_c (N, N m), eta_hat)."""
        mu = np.ascontiguousarray(mu_m, dtype=np.float64)
        dmu = np.ascontiguousarray(dmu_m, dtype=np.float64)
        r = np.ascontiguousarray(ref, dtype=np.float64)
        if mu.shape != (6,) or dmu.shape != (6,) or r.shape != (18,):
            raise ValueError(f"step takes mu_m (6,), dmu_m (6,) and ref (18,), got {mu.shape}, {dmu.shape}, {r.shape}")
        tau, rho, eta = np.empty(6), np.empty(6), np.empty(6)
        with self._lock:
            code = int(
                self._step(
                    mu.ctypes.data, dmu.ctypes.data, r.ctypes.data, self._state_ptr, tau.ctypes.data, rho.ctypes.data
                )
            )
            self._eta(eta.ctypes.data)
        self.last_status, self.last_rho = code, rho
        self.status_counts[STATUS.get(code, str(code))] += 1
        return tau, eta

    def stepped(self) -> SteppedLaw:
        """This law stepped from Python, a call a step (it offers no ``c_calls``): the reference that the
        loops in C are held to, and the way an exported law ran before they existed."""
        return SteppedLaw(self)

    def c_calls(self):
        """What a loop in C needs to run this law itself: the addresses of ``rprs_<c>_step`` and
        ``rprs_<c>_last_eta``, the state array they advance (in place) and the lock to hold meanwhile."""
        address = ctypes.cast(self._step, ctypes.c_void_p).value, ctypes.cast(self._eta, ctypes.c_void_p).value
        return address[0], address[1], self._state, self._lock

    def count(self, codes, last_rho=None) -> None:
        """Record the return codes of steps a loop in C ran (``c_calls``), as ``step`` records its own."""
        codes = np.asarray(codes)
        for code, n in zip(*np.unique(codes, return_counts=True)):
            self.status_counts[STATUS.get(int(code), str(int(code)))] += int(n)
        if len(codes):
            self.last_status = int(codes[-1])
            if last_rho is not None:
                self.last_rho = np.array(last_rho, dtype=float) if self.last_status == 0 else np.zeros(6)


class SteppedLaw:
    """An exported law stepped from Python (``ExportedLaw.stepped``): ``reset`` and ``step`` are the law's own."""

    def __init__(self, law: ExportedLaw):
        self.law, self.controller, self.Ts = law, law.controller, law.Ts

    def reset(self) -> None:
        self.law.reset()

    def step(self, mu_m, dmu_m, ref):
        return self.law.step(mu_m, dmu_m, ref)


def build_library(folder, controller: str) -> Path:
    """Compile the exported sources of ``folder`` into a shared library (cached by their hash); its path.

    The sources are read and checked by ``read_export``, and those bytes are what is compiled.
    """
    m, sources = read_export(folder, controller)
    return _build(sources, controller, m.get("robot", "rprs"))


def _build(sources: dict[str, bytes], controller: str, robot: str = "rprs") -> Path:
    from rprs.dynamics import codegen

    header = {f"rprs_{controller}.h": sources[f"rprs_{controller}.h"]}
    name = library_name(robot, f"{controller}_exported")
    return codegen.c_library(sources[f"rprs_{controller}.c"], name, header, LIB_FLAGS)


def load_law(folder, controller, geom, *, Ts: float = TS, p_hat=None) -> ExportedLaw:
    """The law exported into ``folder``, built and loaded, for a simulation of ``controller`` on ``geom``.

    Parameters
    ----------
    folder : what ``rprs export-controller --out`` wrote; it and the files read from it must be the
        user's own (or root's) and writable by nobody else
    controller : the law the simulation runs (its name, or a ``ControlLaw``); the folder must hold its export
    geom : the simulation's design (any robot's); the law must have been exported for it
    Ts : the simulation's control period, s; the law's must be the same
    p_hat : (robot.n_p,) the model estimate the simulation would give its controller; when given, the
        law's must be the same (the estimate scale and the design's inertia are baked in)

    Raises
    ------
    ValueError
        When the folder or a file in it is not to be trusted, the folder holds no such law, it
        was exported for another controller, design, period or estimate, or its manifest's sizes
        are not the library's (the message says which, and what to do).
    RuntimeError
        When there is no C compiler, or the sources do not compile.
    """
    check(controller, Ts)
    controller = controller.name if isinstance(controller, ControlLaw) else controller
    m, sources = read_export(folder, controller)
    robot, theirs = robot_of(geom), get(m.get("robot", "rprs"))
    if theirs is not robot:
        raise ValueError(
            f"{folder} holds the {controller} law of a {theirs.title} design ({m.get('design')}), but the "
            f"simulation runs a {robot.title}: export the law for this design"
        )
    if not _same_design(m, geom):
        raise ValueError(
            f"{folder} holds the {controller} law of design {m.get('design')} "
            f"({_design_text_of(m)}), but the simulation runs {design_text(geom)}: export it for "
            "this design, or simulate the design it was exported for"
        )
    if not math.isclose(float(m["Ts"]), Ts, rel_tol=1e-12):
        raise ValueError(
            f"{folder} holds a law built for Ts = {m['Ts']:g} s, but the simulation steps at "
            f"Ts = {Ts:g} s: export it with --ts {Ts:g}"
        )
    if p_hat is not None and not np.allclose(m["p_hat"], np.asarray(p_hat, dtype=float), rtol=1e-12, atol=0):
        raise ValueError(
            f"{folder} holds a law whose model estimate is {m['estimate_scale']:g} x the inertia of "
            f"{m.get('design')}, not this simulation's: simulate with --estimate-scale "
            f"{m['estimate_scale']:g} and the inertia it was exported with, or export it again"
        )
    lib = _build(sources, controller, robot.name)
    try:
        law = ExportedLaw(lib, m, folder)
    except OSError as e:  # a library that passed its checks yet does not load: build it once more
        from rprs.dynamics import codegen

        codegen.notice(
            ("bad", str(lib)), f"{lib.name} in the cache does not load ({e}); moved aside, compiling it again"
        )
        codegen.move_aside(lib)
        lib = _build(sources, controller, robot.name)
        try:
            law = ExportedLaw(lib, m, folder)
        except OSError as e2:
            raise RuntimeError(f"the freshly built {lib} does not load ({e2})") from None
    if m.get("sizes") != law.sizes:
        raise ValueError(
            f"{Path(folder) / f'rprs_{controller}.json'} gives the sizes {m.get('sizes')}, but the library built "
            f"from its sources has {law.sizes}: the manifest was changed since it was exported; export it again"
        )
    return law


def _design_text_of(m: dict) -> str:
    theirs = _manifest_geometry(m)
    return "an unreadable geometry" if theirs is None else design_text(theirs)


__all__ = [
    "FORMAT",
    "STATUS",
    "LIB_FLAGS",
    "manifest_gains",
    "check",
    "design_text",
    "private_mode",
    "read_export",
    "read_manifest",
    "ExportedLaw",
    "SteppedLaw",
    "build_library",
    "load_law",
]
