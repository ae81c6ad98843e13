"""Dynamics in the design loop: efforts against an independent inverse dynamics, effort bounds,
NSGA-II fronts that are certified, nondominated, reproducible and on a front derived by hand."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from conftest import VP, rprs, strict_json
from rprs.design import PathTask, PoseTask, optimize
from rprs.design.objectives import EffortTerms, parse_objectives
from rprs.design.pareto import nondominated, pareto
from rprs.dynamics import kinematics as kin
from rprs.dynamics.effort import TaskSamples, efforts
from rprs.dynamics.equations import model
from rprs.dynamics.params import TABLE2, Geometry, GeometryBatch, ReachLimits
from rprs.dynamics.paths import Circle, Polygon


def _energy_inverse_dynamics(geom, path, t, h=1e-4, e=1e-6):
    """tau = d/dt(dT/dmu_dot) - dT/dmu + dV/dmu, every derivative a central difference of the energies."""
    m = model(geom, compiled=False)
    p = TABLE2.vector()

    def T(mu, dmu):
        return float(m.energy(mu, dmu, p)[0])

    def V(mu):
        return float(m.energy(mu, np.zeros(6), p)[1])

    def dT_ddmu(tt):
        mu, dmu, _ = (x[0] for x in path(np.array([tt])))
        return np.array([(T(mu, dmu + e * u) - T(mu, dmu - e * u)) / (2 * e) for u in np.eye(6)])

    mu, dmu, _ = (x[0] for x in path(np.array([t])))
    ddt = (dT_ddmu(t + h) - dT_ddmu(t - h)) / (2 * h)
    dT_dmu = np.array([(T(mu + e * u, dmu) - T(mu - e * u, dmu)) / (2 * e) for u in np.eye(6)])
    dV_dmu = np.array([(V(mu + e * u) - V(mu - e * u)) / (2 * e) for u in np.eye(6)])
    tau = ddt - dT_dmu + dV_dmu
    return np.linalg.solve(kin.jacobian(mu, geom).T, tau)


@pytest.mark.parametrize("path", [Circle(omega=1.0, orientation_scale=0.2), Polygon()], ids=["circle", "polygon"])
def test_efforts_equal_an_inverse_dynamics_from_the_energies(path):
    times = np.array([3.3, 12.7, 30.1]) if path.name == "circle" else np.array([12.5, 37.5, 62.5])
    mu, dmu, ddmu = path(times)
    kept = efforts(TaskSamples(times, mu, dmu, ddmu), VP, keep=True).series
    assert kept is not None  # keep=True keeps rho
    got = kept[0]
    for k, t in enumerate(times):
        want = _energy_inverse_dynamics(VP, path, t)
        assert np.allclose(got[k], want, rtol=1e-6, atol=1e-6 * np.abs(want).max())


def test_a_constant_pose_needs_exactly_the_weight_through_the_joints():
    mu = np.array([0.02, -0.01, 0.15, 0.1, -0.05, 0.2])
    s = TaskSamples(np.zeros(3), np.tile(mu, (3, 1)), np.zeros((3, 6)), np.zeros((3, 6)))
    kept = efforts(s, VP, keep=True).series
    assert kept is not None  # keep=True keeps rho
    rho = kept[0]
    m = model(VP, compiled=False)
    e = 1e-6
    dV = np.array(
        [
            (
                float(m.energy(mu + e * u, np.zeros(6), TABLE2.vector())[1])
                - float(m.energy(mu - e * u, np.zeros(6), TABLE2.vector())[1])
            )
            / (2 * e)
            for u in np.eye(6)
        ]
    )
    want = np.linalg.solve(kin.jacobian(mu, VP).T, dV)  # rho = J^-T g, g from the potential alone
    assert np.allclose(rho, want, rtol=1e-7, atol=1e-9) and np.allclose(rho[1:], rho[:1])


def test_many_designs_at_once_equal_one_at_a_time():
    from rprs.dynamics.params import GeometryBatch

    s = TaskSamples.from_path(Polygon(duration=3.0))
    X = np.array([[0.08, 0.16, 0.31], [0.1, 0.2, 0.4], [0.12, 0.514, 0.884]])
    batch = efforts(s, GeometryBatch.from_x(X))
    for i, x in enumerate(X):
        one = efforts(s, Geometry(*x))
        assert np.array_equal(batch.peak[i], one.peak[0]) and np.array_equal(batch.rms[i], one.rms[0])


def test_an_effort_bound_is_met_on_every_sample():
    free = optimize(PathTask(SHORT), seed=1)
    terms = EffortTerms(PathTask(SHORT), (), max_torque=2.0)
    torque_free = terms.exact(free.x)[0][0]
    assert torque_free > 2.0  # the bound binds
    res = optimize(PathTask(SHORT), seed=1, efforts=terms)
    assert res.certified
    torque, _, _ = terms.exact(res.x)
    assert torque[0] <= 2.0 and res.objective > free.objective
    # The result, and the design file it writes, say which bound it meets and that the bound is active.
    assert res.efforts is not None and res.efforts["active"] == ["max_torque"]
    assert res.efforts["peak_torque_Nm"] == torque[0] and "max_force_N" not in res.efforts
    assert res.design_file().certified_for["efforts"] == terms.describe(res.x)  # recomputed, every sample


SHORT = Polygon(duration=30.0)  # the polygon's first 30 s: its first edge and a turn, in a quarter of the time


@pytest.fixture(scope="module")
def front():
    return pareto(PathTask(SHORT), ("size", "torque"), seed=3, pop=16, generations=25)


def test_a_front_is_certified_nondominated_and_reproducible(front):
    assert len(front.front) >= 5 and all(p.certified for p in front.front)
    F = np.array([[p.objectives["size"], p.objectives["torque"]] for p in front.front])
    assert len(nondominated(F)) == len(F)
    from rprs.util.parallel import PoolExecutor

    with PoolExecutor(2) as pool:  # the population, certificates, polishes and exact fronts over a pool: the same front
        again = pareto(PathTask(SHORT), ("size", "torque"), seed=3, pop=16, generations=25, executor=pool)
    assert [p.as_dict() for p in again.front] == [p.as_dict() for p in front.front]
    assert again.evaluations == front.evaluations  # the polishes' evaluations in the workers are counted too
    for p in front.front:  # the reported torque is the exact peak over every 1 ms sample
        assert p.objectives["torque"] == pytest.approx(
            efforts(TaskSamples.from_path(SHORT), p.geometry).peak_torque[0], rel=1e-12
        )
        assert PathTask(SHORT).certify(p.geometry).feasible


def test_the_smallest_design_of_the_front_is_the_single_objective_optimum(front):
    single = optimize(PathTask(SHORT), seed=1)
    smallest = min(p.objectives["size"] for p in front.front)
    assert smallest == pytest.approx(single.objective, rel=5e-3)
    assert smallest >= single.objective - 1e-9


def test_a_front_on_the_circle_where_every_design_peaks_at_its_own_time():
    # On the circle a design's effort peak is smooth in time and moves with the design, so a new design's peak
    # always falls between the active samples. Asking the active set to see every peak exactly grew it each
    # round until the rounds ran out, and no front came back (PEAK_RTOL); the figures are exact all the same.
    path = Circle(orientation_scale=0.2, duration=30.0)
    res = pareto(PathTask(path), ("size", "torque"), seed=3, pop=16, generations=25)
    assert len(res.front) >= 5 and all(p.certified for p in res.front)
    exact = efforts(TaskSamples.from_path(path), GeometryBatch.from_x(np.array([p.x for p in res.front])))
    assert np.allclose([p.objectives["torque"] for p in res.front], exact.peak_torque, rtol=1e-12)


@pytest.mark.slow
def test_the_polygons_front_from_the_command_line():
    r = rprs("optimize", "--path", "polygon", "--objectives", "size,torque", "--json", "--quiet", timeout=3600)
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    single = optimize(PathTask(Polygon()), seed=1, limits=ReachLimits(stroke_reserve=0.01))  # the CLI's default
    assert all(p["certified"] for p in out["front"])
    assert min(p["objectives"]["size"] for p in out["front"]) == pytest.approx(single.objective, rel=5e-3)


def test_nsga2_finds_a_front_derived_by_hand():
    # One pose, P = (a, 0, z) at zero tilt. Every joint sits at height z, so elevation asks l >= z / sin 75
    # and nothing else asks more of l; the stroke asks d_max >= max_i rho_i(r) + sqrt(l^2 - z^2). Inside the
    # bounds the front of (size, margin) is the curve r -> (r + l* + d*(r), s(r)) with l = l*, d_max = d*(r).
    # At r's upper bound the front goes on: there size can still buy margin through l and d_max (s is
    # normalised at the design's own home pose), so each point there holds the largest s of its size over
    # the feasible segment l + d_max = size - r_max, found here by a bounded scalar search.
    a, z = 0.05, 0.2
    pose = np.array([a, 0.0, z, 0.0, 0.0, 0.0])
    res = pareto(PoseTask(pose[None, :]), ("size", "margin"), seed=2, pop=32, generations=60)
    assert len(res.front) >= 5
    l_star = z / math.sin(math.radians(75))
    assert res.bounds is not None  # the default filled in
    r_max = res.bounds[0, 1]
    interior = 0
    for p in res.front:
        r, l, d_max = p.x
        geom = Geometry(r, l, d_max)
        rho_max = kin.ik(pose, geom).rho.max()
        assert p.objectives["margin"] == pytest.approx(kin.singularity_measure(pose, geom), rel=1e-9)
        if r < r_max * (1 - 1e-6):
            interior += 1
            assert l == pytest.approx(l_star, rel=1e-3)
            assert d_max == pytest.approx(rho_max + math.sqrt(l * l - z * z), rel=1e-3)
            continue
        rest = p.objectives["size"] - r  # l + d_max, split between them for the most margin
        l_hi = brentq(lambda x, rest, rho: x + math.sqrt(x * x - z * z) + rho - rest, l_star, rest, (rest, rho_max))
        best = minimize_scalar(
            lambda x, r, rest: -kin.singularity_measure(pose, Geometry(r, x, rest - x)),
            args=(r, rest),
            bounds=(l_star, l_hi),
            method="bounded",
            options={"xatol": 1e-10},
        )
        assert p.objectives["margin"] == pytest.approx(-best.fun, rel=1e-4)
    assert interior >= 4
    sizes = [p.objectives["size"] for p in res.front]
    margins = [p.objectives["margin"] for p in res.front]
    assert sizes == sorted(sizes) and margins == sorted(margins)  # bigger buys margin, along the curve


def test_objectives_are_checked():
    assert parse_objectives("size, torque") == ("size", "torque")
    for bad in ("size", "size,size", "size,speed", "size,torque,force,margin"):
        with pytest.raises(ValueError):
            parse_objectives(bad)


def test_a_ga_over_designs_compiles_nothing_once_cached():
    from rprs.dynamics import codegen

    terms = EffortTerms(PathTask(Polygon(duration=5.0)), (), max_torque=50.0)
    optimize(PathTask(Polygon(duration=5.0)), seed=1, efforts=terms, generations=20)  # builds the library once
    before = codegen.COMPILES["count"]
    optimize(PathTask(Polygon(duration=5.0)), seed=2, efforts=terms, generations=20)
    assert codegen.COMPILES["count"] == before


def test_the_command_line_front(tmp_path):
    r = rprs(
        "optimize",
        "--path",
        "polygon",
        "--objectives",
        "size,force",
        "--max-torque",
        "5",
        "--payload",
        "0.5",
        "--pop",
        "12",
        "--generations",
        "8",
        "--json",
        "--quiet",
        "--out",
        tmp_path,
    )
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    assert out["front"] and all(p["certified"] for p in out["front"]) and out["hypervolume"] > 0
    assert set(out["front"][0]["objectives"]) == {"size", "force"}
    names = {f.name for f in tmp_path.iterdir()}
    assert {"front.csv", "front.png", "design_00.json"} <= names
    # Each design file says what its efforts assumed: the bound and the payload given.
    efforts = strict_json((tmp_path / "design_00.json").read_text())["certified_for"]["efforts"]
    assert efforts["max_torque_Nm"] == 5.0 and efforts["payload_kg"] == 0.5 and out["efforts"] == efforts
    r = rprs("optimize", "--workspace", "W1", "--objectives", "size,torque")
    assert r.returncode == 2 and "--path, --trajectory or --poses" in r.stderr
