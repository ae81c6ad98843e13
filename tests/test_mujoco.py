"""MuJoCo as an independent check of the model: the same closed chain, projected to task space."""

import numpy as np
import pytest

from conftest import random_reachable_poses
from control import mujoco_plant as mp
from dynamics.model import model
from dynamics.params import DESIGNS, TABLE2


@pytest.mark.parametrize("name", ["paper-W3", "vp"])
def test_mujoco_mass_matrix_and_gravity_equal_ours(name):
    geom = DESIGNS[name]
    m, d = mp.load(geom)
    ours = model(geom, compiled=False)
    p = TABLE2.vector()
    for mu in random_reachable_poses(geom, 15, seed=3, tilt=0.4):
        M_mj, g_mj = mp.task_space_terms(m, d, geom, mu)  # Phi^T M_q Phi and Phi^T g_q
        assert np.abs(d.efc_pos).max() < 1e-12  # the chain is closed at start
        M, g = np.array(ours.mass_matrix(mu, p)), np.array(ours.gravity(mu, p)).ravel()
        assert np.linalg.norm(M_mj - M) <= 1e-8 * np.linalg.norm(M)
        assert np.linalg.norm(g_mj - g) <= 1e-8 * np.linalg.norm(g)


def test_the_tiny_axial_link_inertia_does_not_change_the_result():
    geom = DESIGNS["paper-W3"]
    mu = np.array([0.02, -0.01, 0.15, 0.17, -0.09, 0.05])
    Ms = [mp.task_space_terms(*mp.load(geom, axial=a), geom, mu)[0] for a in (1e-9, 1e-7)]
    ours = np.array(model(geom, compiled=False).mass_matrix(mu, TABLE2.vector()))
    # Its effect is linear in the axial inertia: at 1e-9 kg m^2 it is 100x below that at 1e-7.
    e9, e7 = np.linalg.norm(Ms[0] - ours), np.linalg.norm(Ms[1] - ours)
    assert e9 < 1e-10 * np.linalg.norm(ours) and e7 / e9 > 50
