"""Batched runs: a process pool and a bare Executor give the numbers of single runs; physics of a sweep."""

from concurrent.futures import Executor, Future

import numpy as np

from rprs.control import Circle, Disturbances, RunSpec, run_batch, simulate


class SubmitOnly(Executor):
    """The smallest executor there is: submit, run at once, nothing else (no map, no private fields)."""

    def submit(self, fn, /, *args, **kwargs):
        f: Future = Future()
        f.set_result(fn(*args, **kwargs))
        return f


def _without_clock(summary):
    return {k: v for k, v in summary.items() if k != "seconds"}


def test_a_process_pool_and_a_submit_only_executor_give_the_single_runs():
    specs = [RunSpec("pc", duration=3.0, seed=s) for s in (0, 1)] + [RunSpec("ctc", duration=3.0, payload=1.0)]
    singles = [simulate(Circle(), s.controller, duration=3.0, seed=s.seed, payload=s.payload) for s in specs]
    pooled = run_batch(specs, workers=2, progress=False)
    bare = run_batch(specs, executor=SubmitOnly(), progress=False)
    for single, a, b in zip(singles, pooled, bare):
        assert _without_clock(a.summary) == _without_clock(b.summary) == _without_clock(single.summary())
        assert np.array_equal(a.position_error, single.position_error[::100])
    assert [o.spec.seed for o in pooled] == [0, 1, 0]  # results keep the order of the specs


def test_every_finished_run_is_handed_over_at_once():
    seen = []
    specs = [RunSpec("pc", duration=1.0, seed=s) for s in range(3)]
    run_batch(specs, executor=SubmitOnly(), progress=False, on_result=lambda i, o: seen.append(i))
    assert sorted(seen) == [0, 1, 2]


def test_payload_hurts_ctc_monotonically_and_pc_less():
    payloads = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]
    off = Disturbances.off()
    runs = run_batch(
        [RunSpec(c, payload=m, disturbances=off, duration=30.0) for c in ("ctc", "pc") for m in payloads],
        workers=2,
        progress=False,
    )
    k = {c: [o.summary["kappa_rms_mm"] for o in runs if o.spec.controller == c] for c in ("ctc", "pc")}
    assert all(b > a for a, b in zip(k["ctc"], k["ctc"][1:]))  # CTC's gravity error grows with payload
    assert k["pc"][-1] - k["pc"][0] < k["ctc"][-1] - k["ctc"][0]


def test_mujoco_runs_batch_like_any_other():
    from conftest import VP
    from rprs.control import Polygon

    spec = RunSpec("pc", Polygon(), VP, plant="mujoco", disturbances=Disturbances.off(), duration=2.0)
    (out,) = run_batch([spec], executor=SubmitOnly(), progress=False)
    direct = simulate(Polygon(), "pc", VP, plant="mujoco", disturbances=Disturbances.off(), duration=2.0)
    assert out.summary["plant"] == "mujoco" and _without_clock(out.summary) == _without_clock(direct.summary())


def test_a_6ups_run_batches_with_its_own_design_variables_and_joint_kinds():
    from rprs.dynamics.paths import Polygon, shifted
    from rprs.dynamics.robot import get

    ups = get("ups")
    geom = ups.designs["spec-check"]
    P = shifted(Polygon(), 0.30)
    assert ups.check_pose(P(np.zeros(1))[0][0], geom).reachable
    spec = RunSpec("pc", P, geom, disturbances=Disturbances.off(), duration=0.5)
    (out,) = run_batch([spec], executor=SubmitOnly(), progress=False)
    direct = simulate(P, "pc", geom, disturbances=Disturbances.off(), duration=0.5)
    assert _without_clock(out.summary) == _without_clock(direct.summary())
    row = out.row()
    assert (row["R_b"], row["R_p"], row["L_min"], row["stroke"]) == (0.25, 0.15, 0.30, 0.20)
    assert "r" not in row and row["peak_rho_rotary_Nm"] is None  # no revolute joint
    assert row["peak_rho_prismatic_N"] == max(direct.peak_rho) > 0
