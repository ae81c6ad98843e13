"""Batched runs: the same numbers as single runs; the payload sweep behaves as physics says."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from control.batch import RunSpec, run_batch, run_one
from control.paths import Circle
from control.simulate import Disturbances, simulate


def test_batched_runs_equal_single_runs():
    specs = [RunSpec("pc", duration=5.0, seed=s) for s in (0, 1)] + [RunSpec("ctc", duration=5.0, payload=1.0)]
    batched = run_batch(specs, workers=2, progress=False)
    for spec, out in zip(specs, batched):
        single = simulate(Circle(), spec.controller, duration=5.0, seed=spec.seed, payload=spec.payload)
        assert abs(out.summary["kappa_rms_mm"] - single.kappa_rms_mm) <= 1e-12 * single.kappa_rms_mm
        assert np.abs(out.position_error - single.position_error[::100]).max() <= 1e-12


def test_any_executor_is_accepted_and_results_keep_their_order():
    specs = [RunSpec("pc", duration=2.0, seed=s) for s in (3, 4, 5)]
    with ThreadPoolExecutor(2) as ex:
        out = run_batch(specs, executor=ex, progress=False)
    assert [o.spec.seed for o in out] == [3, 4, 5]
    again = run_one(specs[0]).summary
    assert {k: v for k, v in out[0].summary.items() if k != "seconds"} == {
        k: v for k, v in again.items() if k != "seconds"}  # the same numbers; only the clock differs


def test_payload_hurts_ctc_monotonically_and_pc_less():
    payloads = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]
    off = Disturbances.off()
    runs = run_batch([RunSpec(c, payload=m, disturbances=off, duration=30.0) for c in ("ctc", "pc") for m in payloads],
                     workers=2, progress=False)
    k = {c: [o.summary["kappa_rms_mm"] for o in runs if o.spec.controller == c] for c in ("ctc", "pc")}
    assert all(b > a for a, b in zip(k["ctc"], k["ctc"][1:]))  # CTC's gravity error grows with payload
    assert k["pc"][-1] - k["pc"][0] < k["ctc"][-1] - k["ctc"][0]
