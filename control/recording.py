"""The closed-loop run of the built-in law that an export carries (``reference.csv``), and the path it follows."""

from __future__ import annotations

import numpy as np

from .laws import TS

REFERENCE_STEPS = 2000  # steps of the recorded run an export carries, by default


class RecordError(ValueError):
    """The reference run cannot be recorded on this design: the robot cannot follow the path's start."""


def reference_path(path="polygon", shift_z: float = 0.0):
    """The path a reference run follows: a ReferencePath as it is, or SPEC's path of that name (or a
    trajectory file) raised by ``shift_z`` m in z (SPEC section 10 runs the 6-UPS 0.30 m higher)."""
    from rprs.dynamics.paths import shifted
    from rprs.dynamics.trajectory import path_named as make_path

    if not isinstance(path, str):
        return shifted(path, shift_z)
    return shifted(make_path(path), shift_z)


def recorded_run(
    controller,
    geom,
    *,
    estimate_scale: float = 0.9,
    inertia=None,
    gains=None,
    Ts: float = TS,
    path="polygon",
    steps: int = REFERENCE_STEPS,
    seed: int = 0,
    shift_z: float = 0.0,
) -> dict:
    """A closed-loop run of a law compiled into the loop, as the law saw it: its measurements, reference and output.

    ``controller`` is a ``ControlLaw`` or the name of one of the paper's; ``gains`` its parameters.

    SPEC's disturbances are on (seed ``seed``), so the measurements carry noise. ``path`` is a
    path's name or a ReferencePath, raised by ``shift_z`` m (``reference_path``); ``inertia`` the
    design's true bodies (default its robot's own). Returns arrays with the steps first: mu_meas,
    dmu_meas (6), ref (18 = mu_r, dmu_r, ddmu_r), tau, eta (6), and mu, dmu (the true state).
    """
    from .disturbances import Disturbances
    from .harness import simulate

    the_path = reference_path(path, shift_z)
    dist = Disturbances()
    # The fused loop of the default period is compiled and cached for every simulation; another
    # period would compile a loop for 2000 steps, which the virtual machine runs in seconds.
    res = simulate(
        the_path,
        controller,
        geom,
        duration=steps * Ts,
        estimate_scale=estimate_scale,
        inertia=inertia,
        gains=gains,
        Ts=Ts,
        disturbances=dist,
        seed=seed,
        compiled=Ts == TS,
    )
    assert res.t is not None  # held in memory: the run was not streamed to a file
    n = len(res.t)
    if not res.completed or n != steps:
        raise RecordError(f"the recorded run of the {the_path.name} stopped after {n} of {steps} steps: {res.stop}")
    n_mu, n_dmu, _ = dist.draw(seed, n, Ts)  # the measurement noise the run drew (a seed is the same run)
    mu_r, dmu_r, ddmu_r = the_path(res.t)
    return {
        "mu_meas": res.mu + n_mu,
        "dmu_meas": res.dmu + n_dmu,
        "ref": np.concatenate([mu_r, dmu_r, ddmu_r], 1),
        "tau": res.tau,
        "eta": res.eta,
        "mu": res.mu,
        "dmu": res.dmu,
    }


def reference_csv(rec: dict) -> str:
    cols = [f"{k}{i}" for k, n in (("mu_meas", 6), ("dmu_meas", 6), ("ref", 18), ("tau", 6)) for i in range(n)]
    data = np.concatenate([rec["mu_meas"], rec["dmu_meas"], rec["ref"], rec["tau"]], axis=1)
    # 17 significant digits: every double reads back (strtod) to exactly the number written.
    lines = [",".join(cols)] + [",".join(f"{v:.17g}" for v in row) for row in data]
    return "\n".join(lines) + "\n"


__all__ = [
    "REFERENCE_STEPS",
    "RecordError",
    "reference_path",
    "recorded_run",
    "reference_csv",
]
