"""Sampling that follows the task (SPEC section 7): the certificate's samples follow the pose's change, so
its crossings are those of a dense scan at any speed; and the efforts take both one-sided limits where the
polygon's acceleration jumps, never the zero that no instant of its motion has."""

import math

import numpy as np
import pytest

from conftest import VP
from rprs.design.task import PathTask, sample_times
from rprs.dynamics import kinematics as kin
from rprs.dynamics.effort import TaskSamples, efforts
from rprs.dynamics.equations import model
from rprs.dynamics.params import TABLE2
from rprs.dynamics.paths import Circle, Polygon


def _dense_crossings(path, h=5e-6):
    """The sign changes of s every h seconds of the path, s from kinematics' singularity measure."""
    t = np.linspace(0.0, path.duration, int(round(path.duration / h)) + 1)
    s = np.concatenate([kin.singularity_measure(path(t[a : a + 50_000])[0], VP) for a in range(0, len(t), 50_000)])
    k = np.flatnonzero(np.sign(s[1:]) * np.sign(s[:-1]) < 0)
    return t[k], h


@pytest.mark.parametrize("omega, duration", [(100.0, 2.0), (1000.0, 0.2)])
def test_the_crossings_at_high_omega_are_those_of_a_dense_scan(omega, duration):
    path = Circle(omega=omega, duration=duration)
    dense, h = _dense_crossings(path)
    assert len(dense) > 40  # about four a turn of the circle: the test has something to count
    got = np.array(PathTask(path).certify(VP).crossings)
    assert len(got) == len(dense)
    assert np.all(np.abs(got - dense) <= h)  # each one where the dense scan sees it


@pytest.mark.parametrize(
    "path",
    [Circle(), Circle(omega=3.0), Circle(omega=100.0, duration=1.0), Circle(omega=1000.0, duration=0.1), Polygon()],
    ids=["circle-0.1", "circle-3", "circle-100", "circle-1000", "polygon"],
)
def test_no_two_samples_are_more_than_10_ms_1_mm_or_half_a_degree_apart(path):
    t = sample_times(path)
    mu = path(t)[0]
    assert t[0] == 0.0 and t[-1] == path.duration and np.all(np.diff(t) > 0)
    assert np.diff(t).max() <= 0.01 * (1 + 1e-12)
    assert np.linalg.norm(np.diff(mu[:, :3], axis=0), axis=1).max() <= 1e-3
    assert np.linalg.norm(np.diff(mu[:, 3:], axis=0), axis=1).max() <= math.radians(0.5)
    # The circle's pose moves 1 mm in 0.05 w sqrt(1 + sin^2 wt) and 0.5 deg in |amp| w |cos wt|: where
    # 10 ms is denser (the paper's slow paths), it is the grid, exactly, so their certificates stay as they were.
    if path.name == "polygon" or path.omega < 0.5:
        assert np.array_equal(t, np.linspace(0.0, path.duration, int(round(path.duration / 0.01)) + 1))
    else:
        fewest = path.duration * path.omega * 0.05 / 1e-3  # the position's arc length over 1 mm
        assert len(t) > fewest


def test_a_task_that_would_need_too_many_samples_is_refused_before_it_is_sampled():
    # At 1 rad/s the circle's orientation turns up to 52.5 deg/s: 0.5 deg asks more than its 10 001 samples at 10 ms.
    with pytest.raises(ValueError, match=r"circle \(100 s\) needs at least 11,\d{3} samples .* than the 10,001 a"):
        sample_times(Circle(omega=1.0), cap=10_001)
    assert len(sample_times(Circle(omega=0.1), cap=10_001)) == 10_001  # exactly the cap: taken


# ----------------------------------------------------------------------------- efforts at knots

A2, A3 = 4.8e-4, 1.28e-5  # eqs. 34-37 (with the 4.8e-4 correction): c(tau) = A2 tau^2 - A3 tau^3 over 25 s
# (start, axis, +1 rising or -1 falling) of each blend: y up, x and z up, y down, x and z down.
BLENDS = [(0.0, 1, 1), (25.0, 0, 1), (25.0, 2, 1), (50.0, 1, -1), (75.0, 0, -1), (75.0, 2, -1)]


def _polygon_acceleration(t, side=0):
    """mu_ddot of the polygon from its formula, c''(tau) = 2 A2 - 6 A3 tau on each blend: at a blend's
    end, side -1 is the limit from before it and +1 from after it; no side, the inside of blends only."""
    out = np.zeros((len(t), 6))
    for t0, axis, sign in BLENDS:
        tau = t - t0
        inside = (tau > 0) & (tau < 25) | (side > 0) & (tau == 0) | (side < 0) & (tau == 25)
        out[inside, axis] += sign * (2 * A2 - 6 * A3 * tau[inside])
    return out


KNOTS = np.array([0.0, 25.0, 50.0, 75.0, 100.0])


def test_every_sample_of_the_polygon_has_an_acceleration_of_its_motion():
    s = TaskSamples.from_path(Polygon())
    at_knot = np.isin(s.t, KNOTS)
    assert np.allclose(s.ddmu[~at_knot], _polygon_acceleration(s.t[~at_knot]), rtol=0, atol=1e-15)
    for k in KNOTS:
        rows = s.ddmu[s.t == k]
        sides = [side for side in (-1, 1) if (side < 0 and k > 0) or (side > 0 and k < 120)]
        want = np.concatenate([_polygon_acceleration(np.array([k]), side) for side in sides])
        assert rows.shape == want.shape and np.allclose(rows, want, rtol=0, atol=1e-15), k
        if 0 < k < 100:  # both sides move, neither is still: the knot's zero was no instant's
            assert np.all(np.abs(rows[:, :3]).max(axis=1) > 9e-4)


def _rho_by_hand(geom, mu, ddmu):
    """rho = J^-T (M mu_ddot + g) at rest (the polygon is at rest at every knot), from Newton-Euler's M and g."""
    m = model(geom, "newton-euler", compiled=False)
    p = TABLE2.vector()
    M = np.array(m.mass_matrix(mu, p))
    g = np.array(m.gravity(mu, p)).ravel()
    return np.linalg.solve(kin.jacobian(mu, geom).T, M @ ddmu + g)


def test_the_polygons_peaks_on_vp_take_both_sides_of_each_knot():
    path = Polygon()
    got = efforts(TaskSamples.from_path(path), VP)
    t = np.arange(120_001) * 1e-3
    between = t[~np.isin(t, KNOTS)]
    assert np.all(path(KNOTS)[1] == 0)  # at rest at every knot (c'(0) = c'(25 s) = 0): no C term there
    peaks = efforts(TaskSamples(between, *path(between)), VP).peak[0]
    for k in KNOTS:
        for side in (-1, 1):
            if (side < 0 and k == 0) or (side > 0 and k == 120):
                continue
            mu = path(np.array([k]))[0][0]
            peaks = np.maximum(peaks, np.abs(_rho_by_hand(VP, mu, _polygon_acceleration(np.array([k]), side)[0])))
    assert np.allclose(got.peak[0], peaks, rtol=1e-10, atol=0)
    # The zero acceleration at the knots overstated the third rotary joint's peak, at t = 25 s, by 0.15 %.
    assert np.all(path(KNOTS)[2] == 0)  # what path(t) gives at a knot, as the samples took it before
    zero_at_knots = efforts(TaskSamples(t, *path(t)), VP)
    assert zero_at_knots.peak[0, 2] == pytest.approx(1.0015 * got.peak[0, 2], rel=2e-4)
    assert zero_at_knots.peak_time[0, 2] == 25.0 and got.peak_time[0, 2] != 25.0
