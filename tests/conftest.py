"""Shared fixtures: the compiled model is built once per test session (and cached on disk)."""

import numpy as np
import pytest

from dynamics.model import model
from dynamics.params import DESIGNS, TABLE2, Friction

W3 = DESIGNS["paper-W3"]


@pytest.fixture(scope="session")
def compiled():
    """The default (leg-space) model of paper-W3, compiled to C once per session."""
    return model(W3, compiled=True)


@pytest.fixture(scope="session")
def vm_models():
    """Every formulation on CasADi's virtual machine: cheap to build, exact same graphs."""
    return {f: model(W3, f, compiled=False) for f in ("leg-space", "newton-euler", "lagrange")}


@pytest.fixture(scope="session")
def p():
    return TABLE2.vector()


@pytest.fixture(scope="session")
def fr_off():
    return Friction.off().vector()


def random_reachable_poses(geom, n, seed, tilt=0.35, s_min=0.05):
    """n reachable working-mode poses of geom drawn from a seeded generator."""
    from dynamics import kinematics as kin

    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        mu = np.r_[rng.uniform(-0.04, 0.04, 2), rng.uniform(0.1, 0.3), rng.uniform(-tilt, tilt, 3)]
        if kin.check_pose(mu, geom).reachable:
            out.append(mu)
    return np.array(out)
