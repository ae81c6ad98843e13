"""Closed-loop control: exact-model tracking, the observer, reproducibility, ranking, the guard."""

import numpy as np
import pytest

from control.paths import Circle, Polygon, Sampled
from control.simulate import Disturbances, Gains, simulate
from dynamics.params import DESIGNS, TABLE2, Friction

EXACT = dict(estimate_scale=1.0, friction=Friction.off(), disturbances=Disturbances.off())


@pytest.mark.parametrize("controller", ["ctc", "pcwo", "pc"])
def test_exact_model_tracks_to_a_micrometre(controller):
    # SPEC's singularity-free validation case: design vp, circle orientation x 0.2.
    r = simulate(Circle(orientation_scale=0.2), controller, DESIGNS["vp"], **EXACT)
    err = np.linalg.norm(r.mu_r - r.mu, axis=1)
    assert r.completed and err[r.t >= 20].max() < 1e-6


def test_near_the_axis_the_residual_error_is_the_zero_order_holds():
    # The paper's circle on paper-W3 passes 5.2-6 mm from the base axis (t ~ 49 s), where
    # M(mu) changes fast; with the exact model the only error left is the hold's O(Ts) one:
    # halving Ts halves it (measured 0.73 mm at 1 ms, 0.36 mm at 0.5 ms).
    peaks = []
    for Ts in (1e-3, 5e-4):
        r = simulate(Circle(), "ctc", DESIGNS["paper-W3"], duration=55.0, Ts=Ts, **EXACT)
        err = np.linalg.norm(r.mu_r - r.mu, axis=1)
        peaks.append(err[r.t >= 40].max())
    assert 1.8 < peaks[0] / peaks[1] < 2.2


def test_observer_converges_to_a_constant_disturbance(compiled):
    tau_d = np.array([1.0, -0.5, 0.8, 0.01, -0.01, 0.02])
    hold = Sampled.constant([0.0, 0.0, 0.2, 0.0, 0.0, 0.0], 40.0)
    r = simulate(hold, "pc", DESIGNS["paper-W3"], constant_disturbance=tau_d, **EXACT)
    err = np.linalg.norm(r.mu_r - r.mu, axis=1)
    assert err[-1] < 1e-9
    assert np.abs(r.eta[-1] - r.eta[-5000]).max() < 1e-9  # settled over the last 5 s
    M = np.array(compiled.mass_matrix(r.mu[-1], TABLE2.vector()))
    assert np.allclose(r.eta[-1], -np.linalg.solve(M, tau_d), atol=1e-9)  # it estimates -M^-1 tau_d


def test_runs_are_reproducible():
    a = simulate(Circle(), "pc", duration=10.0, disturbances=Disturbances.off())
    b = simulate(Circle(), "pc", duration=10.0, disturbances=Disturbances.off())
    assert np.abs(a.mu - b.mu).max() <= 1e-12
    c = simulate(Circle(), "pc", duration=10.0, seed=4)
    d = simulate(Circle(), "pc", duration=10.0, seed=4)
    e = simulate(Circle(), "pc", duration=10.0, seed=5)
    assert np.array_equal(c.mu, d.mu) and not np.array_equal(c.mu, e.mu)


def test_noise_draw_order_and_statistics():
    mu, dmu, dist = Disturbances().draw(0, 20000)
    rng = np.random.default_rng(0)
    n = [rng.standard_normal((6, 20000)) for _ in range(4)]
    assert np.allclose(mu[:, 0], 1e-5 * n[0][0]) and np.allclose(dmu[:, 3], 1e-3 * n[1][3])
    # OU part: stationary sigma 0.5 N once settled (correlation time 5 s = 5000 steps).
    ou = dist[:, 0] - 0.05 * n[2][0]
    a = np.exp(-1e-3 / 5)
    assert np.allclose(ou[1:], a * ou[:-1] + 0.5 * np.sqrt(1 - a * a) * n[3][0][:-1])


@pytest.mark.parametrize("path", [Circle(), Polygon()], ids=["circle", "polygon"])
def test_pc_beats_pcwo_beats_ctc_in_deterministic_mode(path):
    k = {c: simulate(path, c, disturbances=Disturbances.off()).kappa_rms_mm for c in ("ctc", "pcwo", "pc")}
    assert k["pc"] < k["pcwo"] < k["ctc"]


def test_paper_paths_cross_the_singularity_and_are_reported():
    r = simulate(Circle(), "pc", duration=10.0, disturbances=Disturbances.off())
    assert r.completed and r.singular_crossings[0] == pytest.approx(4.4, abs=0.05)
    assert r.design_margins()["singularity"] < 0  # reported, not enforced


def test_guard_stops_an_impossible_path_with_leg_and_limit():
    # Push P out along +x: leg 1's joint (at +x on the platform) reaches the end of its stroke.
    t = np.arange(0, 10001) * 1e-3
    c = 3 * (t / 10) ** 2 - 2 * (t / 10) ** 3
    dc = (6 * t / 100 - 6 * t**2 / 1000)
    ddc = 6 / 100 - 12 * t / 1000
    mu = np.zeros((len(t), 6))
    mu[:, 0], mu[:, 2] = 0.5 * c, 0.15
    dmu, ddmu = np.zeros_like(mu), np.zeros_like(mu)
    dmu[:, 0], ddmu[:, 0] = 0.5 * dc, 0.5 * ddc
    r = simulate(Sampled(mu, dmu, ddmu), "ctc", disturbances=Disturbances.off())
    assert not r.completed
    assert r.stop.leg == 1 and "stroke end stop: d > d_max" in r.stop.limit
    assert len(r.t) == len(r.mu) and r.t[-1] < r.stop.time
    assert np.all(np.isfinite(r.mu))


def test_gains_select_the_controller():
    g = Gains()
    assert np.all(g.vector("ctc")[12:] == 0) and np.all(g.vector("pcwo")[24:] == 0)
    assert np.all(g.vector("pc")[24:] == 10) and np.all(g.vector("pc")[:12] == 0)
    with pytest.raises(ValueError, match="controller must be one of"):
        g.vector("pid")
