"""Benchmark of the MuJoCo co-simulation: microseconds a control period.

    python -m bench.mujoco [--path polygon] [--design vp] [--duration 20] [--repeats 3]

Times ``simulate(..., plant="mujoco")`` with its loop in C (mujoco_loop.c) and with the
Python loop, and, as the baseline, bare ``mj_step`` calls on the same generated model
along the same trajectory, all in this run: the Python run's joint efforts are replayed
with the plant's friction, once from Python (one ``mujoco.mj_step`` call a period, only the
calls timed), and once in C through ``mujoco.rollout`` (the efforts and the friction as
open-loop controls). Ratios are against the C baseline; the target is a C loop within
2x of it. Every figure is the best of ``--repeats``.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from bench import record, verdict

TARGET = 2.0  # the C loop's time a period over bare mj_step's


def replay(geom, mu0, rho, friction, Ts):
    """The run's joint efforts and the plant's friction, applied in a Python loop around mj_step.

    Returns the seconds spent in mj_step alone, the controls (n, nu + nv) for mujoco.rollout,
    the final qpos, and the platform's position before each step (n, 3), m.
    """
    import mujoco

    from rprs.control import mujoco_plant as mp

    model, data = mp.load(geom, timestep=Ts)
    mp.set_pose(model, data, geom, mu0)
    from rprs.dynamics.robots.rprs import ROBOT

    act = [model.jnt_dofadr[model.joint(j.name).id] for j in ROBOT.joints]
    body = model.body("platform").id
    b = np.r_[[friction.b_rot] * 3, [friction.b_pris] * 3]
    fc = np.r_[[friction.fc_rot] * 3, [friction.fc_pris] * 3]
    n = len(rho)
    controls, P = np.empty((n, model.nu + model.nv)), np.empty((n, 3))
    clock = time.perf_counter
    spent = 0.0
    for k in range(n):
        P[k] = data.xpos[body]
        qd = data.qvel[act]
        data.ctrl[:] = rho[k]
        data.qfrc_applied[act] = -(b * qd + fc * np.tanh(qd / friction.v_s))
        controls[k, : model.nu], controls[k, model.nu :] = data.ctrl, data.qfrc_applied
        t = clock()
        mujoco.mj_step(model, data)
        spent += clock() - t
    return spent, controls, data.qpos.copy(), P


def rollout(geom, mu0, controls, Ts):
    """The same controls through mujoco.rollout (mj_step in MuJoCo's own C loop): (seconds, final qpos)."""
    import mujoco
    from mujoco import rollout as mr

    from rprs.control import mujoco_plant as mp

    model, data = mp.load(geom, timestep=Ts)
    mp.set_pose(model, data, geom, mu0)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state0, spec)
    kind = mujoco.mjtState.mjSTATE_CTRL.value | mujoco.mjtState.mjSTATE_QFRC_APPLIED.value
    t = time.perf_counter()
    state, _ = mr.rollout(
        model, data, state0, controls[None], control_spec=kind, initial_warmstart=data.qacc_warmstart.copy()
    )
    seconds = time.perf_counter() - t
    return seconds, state[0, -1, 1 : 1 + model.nq]  # FULLPHYSICS starts with time, then qpos


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--path",
        default="polygon",
        choices=("polygon", "circle"),
        help="the validation path (default polygon; the circle with its orientation scaled by 0.2)",
    )
    ap.add_argument("--design", default="vp", help="design name (default vp: singularity-free on both paths)")
    ap.add_argument("--controller", default="pc", choices=("ctc", "pcwo", "pc"), help="control law (default pc)")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds a run (default 20)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each kind; the best counts (default 3)")
    args = ap.parse_args(argv)
    if not (args.duration > 0 and args.repeats >= 1):
        ap.error("--duration must be positive and --repeats at least 1")
    warnings.filterwarnings("ignore", message="platform inertia")
    warnings.filterwarnings("ignore", message="MuJoCo model. platform inertia")
    import mujoco

    from rprs.control import Disturbances, path, simulate
    from rprs.dynamics.params import DESIGNS, Friction

    geom = DESIGNS[args.design]
    P = path(args.path, 0.1, 1.0 if args.path == "polygon" else 0.2)
    kw = dict(plant="mujoco", disturbances=Disturbances.off(), duration=args.duration)
    for loop in ("c", "python"):  # warm: build or load the libraries
        simulate(
            P,
            args.controller,
            geom,
            duration=0.01,
            mujoco_loop=loop,
            **{k: v for k, v in kw.items() if k != "duration"},
        )
    mu0 = P(np.zeros(1))[0][0]
    best = dict.fromkeys(("c", "python", "py_step", "c_step"), np.inf)
    runs = {}
    # Round-robin, best of the repeats: the machine is shared, and a slow spell then costs every
    # kind alike instead of the one that happened to run in it.
    for _ in range(args.repeats):
        for loop in ("c", "python"):
            r = simulate(P, args.controller, geom, mujoco_loop=loop, **kw)
            runs[loop] = r
            best[loop] = min(best[loop], r.seconds / r.steps)
        if not (runs["c"].completed and runs["python"].completed):
            raise SystemExit(f"the run stopped early ({runs['c'].stop}); choose a singularity-free case")
        # The Python run is replayed: its friction uses numpy's tanh, as the replay does, so the
        # replay follows it bit for bit. The C loop's libm tanh differs in the last bit now and
        # then; harmless in closed loop, but open loop (efforts replayed) it grows into a
        # different trajectory within a second or two.
        r = runs["python"]
        Ts = r.info["Ts"]
        spent, controls, q_py, P_replay = replay(geom, mu0, r.rho, Friction(), Ts)
        best["py_step"] = min(best["py_step"], spent / r.steps)
        spent, q_c = rollout(geom, mu0, controls, Ts)
        best["c_step"] = min(best["c_step"], spent / r.steps)
    py_step, c_step = best["py_step"], best["c_step"]
    assert r.mu is not None  # kept in memory: the run is not streamed
    same = np.abs(P_replay - r.mu[:, :3]).max()  # 0 when the baseline stepped through the run's states
    kappa_c, kappa_py = runs["c"].kappa_rms_mm, runs["python"].kappa_rms_mm
    assert kappa_c is not None and kappa_py is not None  # completed runs of many samples
    agree = abs(kappa_c / kappa_py - 1)
    print(
        f"MuJoCo {mujoco.__version__} co-simulation, {args.controller.upper()} on the {args.path}, design "
        f"{args.design}, {r.steps} control periods of {Ts * 1e3:g} ms ({args.duration:g} s simulated), best of "
        f"{args.repeats}; ratios against bare mj_step in C, measured in this run"
    )
    base = c_step
    rows = [
        ("simulate, C loop", best["c"], "the whole harness: references, guard, metrics"),
        ("simulate, Python loop", best["python"], "the loop this replaces"),
        ("bare mj_step from Python", py_step, "one mujoco.mj_step call a period, only the calls timed"),
        ("bare mj_step in C", c_step, "mujoco.rollout of the same efforts and friction: the baseline"),
    ]
    for name, sec, what in rows:
        print(f"  {name:26s} {sec * 1e6:7.2f} us a period  {sec / base:5.2f}x the baseline  ({what})")
    ratio = best["c"] / base
    record(
        f"a MuJoCo control period, C loop, {args.controller.upper()} on the {args.path}",
        f"{best['c'] * 1e6:.1f} us ({ratio:.2f}x)",
        baseline=f"bare mj_step in C: {base * 1e6:.1f} us; the Python loop {best['python'] * 1e6:.1f} us",
        target=f"<= {TARGET:g}x",
        met=ratio <= TARGET,
    )
    print(
        f"  C loop / bare mj_step = {ratio:.2f}x against the target of {TARGET:g}x: "
        f"{verdict(ratio <= TARGET)}; {best['python'] / best['c']:.2f}x faster than the "
        f"Python loop"
    )
    print(
        f"  checks: kappa_rms C loop {runs['c'].kappa_rms_mm:.12g} mm, Python loop "
        f"{runs['python'].kappa_rms_mm:.12g} mm (relative difference {agree:.1e}); the replay follows the Python "
        f"run to {same:.1e} m, and rollout ends {np.abs(q_c - q_py).max():.1e} from the replay in qpos"
    )


if __name__ == "__main__":
    main()
