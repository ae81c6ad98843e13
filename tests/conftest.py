"""Shared fixtures. The tests import the installed toolkit (rprs.*), never the source folders.

The compiled libraries are built once per session (and cached on disk, so a second
session loads them).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rprs.dynamics.params import DESIGNS, TABLE2, Friction

W3 = DESIGNS["paper-W3"]
VP = DESIGNS["vp"]
ROOT = Path(__file__).resolve().parent.parent  # the repository, where the studies run from


@pytest.fixture(scope="session")
def compiled():
    """The default (leg-space) model of paper-W3, from the compiled library (built once per session)."""
    from rprs.dynamics import model

    return model(W3, compiled=True)


@pytest.fixture(scope="session")
def vm_models():
    """Every formulation on CasADi's virtual machine: cheap to build, exact same graphs."""
    from rprs.dynamics import model

    return {f: model(W3, f, compiled=False) for f in ("leg-space", "newton-euler", "lagrange")}


@pytest.fixture(scope="session")
def p():
    return TABLE2.vector()


@pytest.fixture(scope="session")
def fr_off():
    return Friction.off().vector()


def random_reachable_poses(geom, n, seed, tilt=0.35, s_min=0.05):
    """n reachable working-mode poses of geom drawn from a seeded generator (rejection sampling)."""
    from rprs.dynamics import kinematics as kin

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(200 * n):
        mu = np.r_[rng.uniform(-0.04, 0.04, 2), rng.uniform(0.1, 0.3), rng.uniform(-tilt, tilt, 3)]
        if kin.check_pose(mu, geom).reachable:
            out.append(mu)
            if len(out) == n:
                return np.array(out)
    raise AssertionError(f"fewer than {n} reachable poses in {200 * n} draws")


def rprs(*args, env=None, timeout=600, cwd=None):
    """Run the installed command line as a user would: (returncode, stdout, stderr)."""
    full_env = {**os.environ, **(env or {})}
    r = subprocess.run(
        [sys.executable, "-m", "rprs.cli", *map(str, args)],
        capture_output=True,
        text=True,
        env=full_env,
        timeout=timeout,
        cwd=cwd,
    )
    return r


def strict_json(text):
    """Parse JSON as strict parsers do: NaN and Infinity are errors."""

    def reject(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=reject)


def study(name, *args, env=None, timeout=900):
    """Run a study as the README says (python -m studies.NAME from the repository)."""
    return subprocess.run(
        [sys.executable, "-m", f"studies.{name}", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, **(env or {})},
        timeout=timeout,
    )


def errors(r) -> list[str]:
    """The lines of stderr that report the outcome: not the once-only warnings, not compile notices."""
    return [x for x in r.stderr.splitlines() if x.strip() and ": warning:" not in x and "compiling" not in x]


def push_out_path(amplitude: float = 0.5):
    """A 10 s path that pushes P out along +x from (0, 0, 0.15) m: leg 1's joint (at +x on the platform) runs
    out of stroke, and the guard stops a run near 5 s (amplitude 0.5 m)."""
    from rprs.control import Sampled

    t = np.arange(0, 10001) * 1e-3
    c = 3 * (t / 10) ** 2 - 2 * (t / 10) ** 3
    dc = 6 * t / 100 - 6 * t**2 / 1000
    ddc = 6 / 100 - 12 * t / 1000
    mu = np.zeros((len(t), 6))
    mu[:, 0], mu[:, 2] = amplitude * c, 0.15
    dmu, ddmu = np.zeros_like(mu), np.zeros_like(mu)
    dmu[:, 0], ddmu[:, 0] = amplitude * dc, amplitude * ddc
    return Sampled(mu, dmu, ddmu)
