"""Closed-loop control: the pinned Table 4 runs, exact-model tracking, the observer, noise, the guard."""

import math
from typing import Any

import numpy as np
import pandas as pd
import pytest

from conftest import VP, W3, push_out_path
from rprs.control import Circle, Disturbances, Gains, Polygon, Sampled, simulate
from rprs.control.disturbances import Noise
from rprs.dynamics import kinematics as kin
from rprs.dynamics.params import TABLE2, Friction

EXACT: dict[str, Any] = dict(estimate_scale=1.0, friction=Friction.off(), disturbances=Disturbances.off())

# SPEC's deterministic mode on paper-W3 (noise and disturbance off, estimate 0.9, friction on):
# kappa_rms (mm) and phi_rms (deg) of the first version, which regenerated Table 4, to 6 figures.
PINNED = {
    ("circle", "ctc"): (6.45246, 0.387945),
    ("circle", "pcwo"): (1.07741, 0.266015),
    ("circle", "pc"): (0.773859, 0.157034),
    ("polygon", "ctc"): (6.92243, 0.153505),
    ("polygon", "pcwo"): (1.16252, 0.126310),
    ("polygon", "pc"): (0.820020, 0.0812376),
}
# The same runs of the first version to full precision: a change of the model, the loop or the
# numbers around them (the geometry became an input, s and rho moved into the loop) must not move
# them by more than 1e-9 relative.
FIRST_VERSION = {
    ("circle", "ctc"): (6.452459056712067, 0.3879450662140348),
    ("circle", "pcwo"): (1.0774081478496134, 0.2660152963291206),
    ("circle", "pc"): (0.7738590154229462, 0.1570337106562995),
    ("polygon", "ctc"): (6.9224305091690175, 0.15350477108298746),
    ("polygon", "pcwo"): (1.1625184138661802, 0.12630985935594566),
    ("polygon", "pc"): (0.820020398159897, 0.08123760464843414),
}
CROSSINGS = {"circle": 7, "polygon": 8}  # SPEC section 6


@pytest.fixture(scope="module")
def deterministic():
    return {
        (p.name, c): simulate(p, c, W3, disturbances=Disturbances.off())
        for p in (Circle(), Polygon())
        for c in ("ctc", "pcwo", "pc")
    }


@pytest.mark.parametrize("case", list(PINNED), ids=lambda c: f"{c[0]}-{c[1]}")
def test_the_deterministic_runs_are_pinned(deterministic, case):
    r = deterministic[case]
    kappa, phi = PINNED[case]
    assert r.completed and r.steps == (100_000 if case[0] == "circle" else 120_000)
    assert float(f"{r.kappa_rms_mm:.6g}") == kappa and float(f"{r.phi_rms_deg:.6g}") == phi
    assert len(r.singular_crossings) == CROSSINGS[case[0]]
    kappa0, phi0 = FIRST_VERSION[case]
    assert r.kappa_rms_mm == pytest.approx(kappa0, rel=1e-9) and r.phi_rms_deg == pytest.approx(phi0, rel=1e-9)


def test_pc_beats_pcwo_beats_ctc(deterministic):
    for path in ("circle", "polygon"):
        k = {c: deterministic[(path, c)].kappa_rms_mm for c in ("ctc", "pcwo", "pc")}
        assert k["pc"] < k["pcwo"] < k["ctc"]


def test_the_circle_crosses_first_at_4_4_s_and_the_efforts_peak_there(deterministic):
    r = deterministic[("circle", "pc")]
    assert r.singular_crossings[0] == pytest.approx(4.4, abs=0.05)
    k = int(np.argmax(np.abs(r.rho[:, 3:]).max(axis=1)))
    assert min(abs(r.t[k] - t) for t in r.singular_crossings) < 0.01  # the peak effort sits on a crossing
    assert r.peak_rho.max() > 1e4 and r.design_margins()["singularity"] < 0  # reported, not enforced


@pytest.mark.parametrize("controller", ["ctc", "pcwo", "pc"])
def test_exact_model_tracks_to_a_micrometre(controller):
    # SPEC's singularity-free validation case: design vp, circle orientation x 0.2.
    r = simulate(Circle(orientation_scale=0.2), controller, VP, **EXACT)
    assert r.t is not None  # kept in memory
    assert r.completed and r.position_error[r.t >= 20].max() < 1e-6


def test_near_the_axis_the_residual_error_is_the_zero_order_holds():
    # The paper's circle on paper-W3 passes 5.2-6 mm from the base axis (t ~ 49 s), where
    # M(mu) changes fast; with the exact model the only error left is the hold's O(Ts) one:
    # halving Ts halves it (measured 0.73 mm at 1 ms, 0.36 mm at 0.5 ms).
    peaks = []
    for Ts in (1e-3, 5e-4):
        r = simulate(Circle(), "ctc", W3, duration=55.0, Ts=Ts, **EXACT)
        assert r.t is not None  # kept in memory
        peaks.append(r.position_error[r.t >= 40].max())
    assert 1.8 < peaks[0] / peaks[1] < 2.2


def test_observer_converges_to_a_constant_disturbance(compiled):
    tau_d = np.array([1.0, -0.5, 0.8, 0.01, -0.01, 0.02])
    hold = Sampled.constant([0.0, 0.0, 0.2, 0.0, 0.0, 0.0], 40.0)
    r = simulate(hold, "pc", W3, constant_disturbance=tau_d, **EXACT)
    assert r.eta is not None and r.mu is not None  # kept in memory
    assert r.position_error[-1] < 1e-9
    assert np.abs(r.eta[-1] - r.eta[-5000]).max() < 1e-9  # settled over the last 5 s
    M = np.array(compiled.mass_matrix(r.mu[-1], TABLE2.vector()))
    assert np.allclose(r.eta[-1], -np.linalg.solve(M, tau_d), atol=1e-9)  # it estimates -M^-1 tau_d


def test_a_seed_is_the_same_run_and_another_seed_is_not():
    c = simulate(Circle(), "pc", duration=10.0, seed=4)
    d = simulate(Circle(), "pc", duration=10.0, seed=4)
    e = simulate(Circle(), "pc", duration=10.0, seed=5)
    assert c.mu is not None and d.mu is not None and e.mu is not None  # kept in memory
    assert np.array_equal(c.mu, d.mu) and not np.array_equal(c.mu, e.mu)


def test_the_noise_follows_specs_draw_order_sigmas_and_ou_recursion():
    n = 200_000
    mu, dmu, dist = Disturbances().draw(0, n)
    rng = np.random.default_rng(0)
    draws = [rng.standard_normal((6, n)) for _ in range(4)]
    assert np.array_equal(mu, (np.array([1e-5] * 3 + [1e-4] * 3)[:, None] * draws[0]).T)
    assert np.array_equal(dmu, (np.array([1e-4] * 3 + [1e-3] * 3)[:, None] * draws[1]).T)
    ou = dist - (np.array([0.05] * 3 + [0.0005] * 3)[:, None] * draws[2]).T
    a = math.exp(-1e-3 / 5)
    assert np.allclose(
        ou[1:],
        a * ou[:-1] + (np.array([0.5] * 3 + [0.005] * 3) * math.sqrt(1 - a * a) * draws[3].T)[:-1],
        rtol=0,
        atol=1e-15,
    )
    assert np.all(ou[0] == 0)
    # The spread the SPEC asks for: sample sigmas of the white parts within 1 %, the OU's within 15 %
    # (200 s holds about 20 correlation times of 5 s, after the first 50 s of settling).
    assert mu.std(axis=0) == pytest.approx([1e-5] * 3 + [1e-4] * 3, rel=0.01)
    assert dmu.std(axis=0) == pytest.approx([1e-4] * 3 + [1e-3] * 3, rel=0.01)
    assert ou[50_000:].std(axis=0) == pytest.approx([0.5] * 3 + [0.005] * 3, rel=0.15)


def test_a_streamed_noise_is_the_same_noise(monkeypatch):
    from rprs.control import disturbances as dmod

    n = 5_500
    whole = Noise(Disturbances(), 3, n, 1000).chunk(0, n)
    monkeypatch.setattr(dmod, "IN_MEMORY_NUMBERS", 10)  # force the streaming path
    src = Noise(Disturbances(), 3, n, 1000)
    parts = [src.chunk(a, min(a + 1000, n)) for a in range(0, n, 1000)]
    for i in range(3):
        assert np.array_equal(np.concatenate([p[i] for p in parts]), whole[i])


def test_a_run_streamed_to_a_file_has_the_same_numbers(tmp_path):
    mem = simulate(Circle(), "pc", duration=3.5, seed=2)
    f = tmp_path / "run.csv"
    streamed = simulate(Circle(), "pc", duration=3.5, seed=2, out=f)
    assert mem.mu is not None  # kept in memory
    assert streamed.mu is None and streamed.csv == str(f)
    assert streamed.summary() | {"seconds": 0, "csv": None} == mem.summary() | {"seconds": 0, "csv": None}
    df = pd.read_csv(f)
    assert len(df) == mem.steps and np.allclose(
        df[["x", "y", "z", "alpha", "beta", "gamma"]].to_numpy(), mem.mu, rtol=1e-15, atol=0
    )


def test_to_pandas_and_to_csv(tmp_path):
    r = simulate(Polygon(), "pc", VP, duration=1.0, disturbances=Disturbances.off())
    assert r.mu is not None and r.rho is not None and r.s is not None  # kept in memory
    df = r.to_pandas()
    assert len(df) == r.steps == 1000 and list(df.columns[:3]) == ["t", "x_ref", "x"]
    assert np.array_equal(df["x"].to_numpy(), r.mu[:, 0]) and np.array_equal(df["rho_d2"].to_numpy(), r.rho[:, 4])
    assert np.array_equal(df["s"].to_numpy(), r.s)
    f = tmp_path / "sub" / "r.csv"
    r.to_csv(f)
    back = pd.read_csv(f)
    assert np.allclose(back.to_numpy(), df.to_numpy(), rtol=1e-15, atol=0)
    assert not list(f.parent.glob(".*"))  # no temporary left


def test_guard_stops_an_impossible_path_with_leg_and_limit():
    r = simulate(push_out_path(0.5), "ctc", disturbances=Disturbances.off())
    assert not r.completed
    assert r.stop is not None and r.t is not None and r.mu is not None  # stopped; kept in memory
    assert r.stop.leg == 1 and "stroke end stop: d > d_max" in r.stop.limit
    assert len(r.t) == len(r.mu) == r.steps and r.t[-1] < r.stop.time
    assert np.all(np.isfinite(r.mu))
    assert r.summary()["stop"]["leg"] == 1


def test_a_start_outside_the_design_is_a_reach_error():
    start = np.array([0.0, 0.0, 0.6, 0, 0, 0])  # the links cannot reach
    with pytest.raises(kin.ReachError, match="start pose.*link reach"):
        simulate(Sampled.constant(start, 1.0), "pc", W3)


def test_durations_are_bounded():
    with pytest.raises(ValueError, match="at least one control period"):
        simulate(Circle(), "pc", duration=1e-4)
    with pytest.raises(ValueError, match="stream it to disk"):
        simulate(Circle(), "pc", duration=1e9)


def test_a_run_of_one_sample_has_no_rms():
    r = simulate(Circle(), "pc", duration=1e-3)
    assert r.steps == 1 and r.kappa_rms_mm is None
    assert "first sample" in r.summary()["kappa_rms_mm_null_reason"]


def test_gains_select_the_controller():
    g = Gains()
    assert np.all(g.vector("ctc")[12:] == 0) and np.all(g.vector("pcwo")[24:] == 0)
    assert np.all(g.vector("pc")[24:] == 10) and np.all(g.vector("pc")[:12] == 0)
    with pytest.raises(ValueError, match="controller must be one of"):
        g.vector("pid")
    with pytest.raises(ValueError, match="non-negative"):
        Gains(K=-1)


# ----------------------------------------------------------------------------- rho, the stop rule, the plants


def test_rho_is_the_laws_command_at_the_measured_pose():
    # Every disturbance on: rho = J(mu_m)^-T tau_c with mu_m = mu + the measurement noise the run drew.
    from rprs.dynamics.equations import library_of

    r = simulate(Circle(), "pc", W3, duration=0.2, seed=7)
    assert r.mu is not None and r.tau is not None and r.rho is not None  # kept in memory
    n_mu, _, _ = Disturbances().draw(7, r.steps)
    je = library_of(W3, compiled=False).functions["joint_efforts"]
    at = {
        "measured": np.array([np.asarray(je(m, t, W3.vector())).ravel() for m, t in zip(r.mu + n_mu, r.tau)]),
        "true": np.array([np.asarray(je(m, t, W3.vector())).ravel() for m, t in zip(r.mu, r.tau)]),
    }
    scale = np.abs(r.rho).max(axis=0)
    assert np.all(np.abs(r.rho - at["measured"]).max(axis=0) <= 1e-12 * scale)
    assert np.any(np.abs(r.rho - at["true"]).max(axis=0) > 1e-9 * scale)  # the pose matters: it is the measured one


def test_the_stop_rule_is_the_same_in_numpy_and_in_casadi():
    import casadi as ca

    from rprs.control import stop

    s = np.array([0.5, 0.2, -0.1, np.nan, 0.3, 0.3, 0.3])
    rho = np.zeros((7, 6))
    rho[4, 2], rho[5, 5], rho[6, 0] = 2e5, np.nan, -1e5  # beyond, not finite, at the limit (not beyond)
    want = [False, False, True, False, True, True, False]
    assert stop.stops(s, 0.5, rho, 1e5).tolist() == want
    sym = [ca.SX.sym("s"), ca.SX.sym("s0"), ca.SX.sym("rho", 6), ca.SX.sym("limit")]
    s_sym, s0_sym, rho_sym, limit_sym = sym
    f = ca.Function("rule", sym, [stop.stops(s_sym, s0_sym, rho_sym, limit_sym, stop.casadi_rule())])
    assert [bool(f(s[k], 0.5, rho[k], 1e5)) for k in range(7)] == want
    assert not stop.stops(np.array([-0.1]), 0.0, np.zeros((1, 6)), 1e5)[0]  # s0 not known yet: no crossing


def test_the_guard_names_the_joint_and_leg_of_an_effort_beyond_the_limit():
    from rprs.control.harness import guard

    mu = np.tile([0.0, 0.0, 0.15, 0.0, 0.0, 0.0], (4, 1))
    s = np.array([0.8, 0.8, 0.7, -0.2])
    rho = np.zeros((4, 6))
    rho[2, 4] = -3e5  # d2
    k, leg, cause, value = guard(mu, W3, s, s[0], rho, 1e5)
    assert (k, leg, value) == (2, 2, 3e5) and "|rho_d2| above 100000" in cause
    rho[2, 4] = 0.0
    k, leg, cause, _ = guard(mu, W3, s, s[0], rho, 1e5)
    assert (k, leg) == (3, 0) and "forward singularity crossed" in cause
    assert guard(mu, W3) is None  # a task-space plant: no stop rule, and every pose is physical


def test_a_plant_is_found_by_name_or_given_as_a_factory():
    from rprs.control.plants import PLANT_TYPES, CasadiPlant, Plant

    with pytest.raises(ValueError, match="plant must be one of casadi, mujoco, got 'gazebo'"):
        simulate(Circle(), "pc", duration=0.01, plant="gazebo")
    seen = []

    class Counted(CasadiPlant):
        name = "counted"

        def advance(self, ref, noise, dist):
            seen.append(len(ref))
            return super().advance(ref, noise, dist)

    assert isinstance(Counted(W3, TABLE2, Friction(), _law()), Plant)
    base = simulate(Circle(), "pc", duration=2.5, seed=1)
    mine = simulate(Circle(), "pc", duration=2.5, seed=1, plant=Counted)
    assert seen == [1000, 1000, 500] and mine.plant == "counted"
    assert mine.mu is not None and base.mu is not None and np.array_equal(mine.mu, base.mu)
    assert set(PLANT_TYPES) == {"casadi", "mujoco"}


def _law():
    from rprs.control.plants import LawInputs

    return LawInputs(W3.vector(), TABLE2.scaled(0.9).vector(), Gains().vector("pc"))


def test_a_run_on_the_task_space_plant_never_imports_mujoco():
    import subprocess
    import sys

    probe = (
        "import sys, warnings; warnings.simplefilter('ignore')\n"
        "from rprs.control import Circle, simulate\n"
        "r = simulate(Circle(), 'pc', duration=0.01)\n"
        "print(r.completed, 'mujoco' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["True", "False"]
