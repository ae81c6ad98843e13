"""rprs simulate: one closed-loop run of CTC, PCWO or PC on a path or a trajectory file."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from . import _common as c


def add(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="run a controller on a path or a trajectory in closed loop (compiled, 1 ms steps)",
        description="CTC, PCWO or PC on the task-space plant (or MuJoCo's closed chain) with RK4 "
        "at Ts = 1 ms, SPEC's noise and external disturbance (seeded), friction, and "
        "a 0.9 model estimate. Prints the RMS errors of eqs. 39-40, the "
        "forward-singularity crossings and the peak joint efforts. Exits 1 when the "
        "guard stops the run (the JSON still comes, with completed: false).",
    )
    c.add_path(p, required=True)
    p.add_argument("--controller", choices=["ctc", "pcwo", "pc"], required=True)
    p.add_argument(
        "--duration",
        type=c.positive,
        help="s (default: the path's own, 100 or 120, or the trajectory's; past its end the reference holds still)",
    )
    p.add_argument(
        "--estimate-scale", type=c.estimate_scale, default=0.9, help="controller's masses and inertias x this (0, 10]"
    )
    p.add_argument("--payload", type=c.payload, help=c.PAYLOAD_HELP + "; carried by the true plant only")
    p.add_argument(
        "--no-noise",
        action="store_true",
        help="deterministic mode: noise and external disturbance off (friction stays)",
    )
    p.add_argument("--seed", type=c.seed, default=0, help="seed of every random draw (default 0)")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="folder for the time series CSV (checked before the run; a run too long for memory streams to it)",
    )
    p.add_argument(
        "--plant",
        choices=["casadi", "mujoco"],
        default="casadi",
        help="casadi: the task-space model (default); mujoco: the same robot as a closed chain in "
        "MuJoCo, driven through its joints (stops at a forward singularity)",
    )
    p.add_argument(
        "--controller-lib",
        metavar="DIR",
        help="run the law exported by 'rprs export-controller' (built from DIR, which must be yours and "
        "writable by you only) in place of the built-in one, in a child process: a law that crashes exits 3",
    )
    c.add_design(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from pathlib import Path

    from rprs.control.disturbances import Disturbances
    from rprs.control.harness import BYTES_PER_STEP, memory_budget, simulate
    from rprs.control.mujoco_plant import ModelError
    from rprs.dynamics import kinematics as kin

    geom = c.geometry(args)
    path = c.reference_path(args)
    duration = path.duration if args.duration is None else args.duration
    if duration < 1e-3:
        raise c.UsageError(f"--duration {duration:g} s is shorter than one control period (0.001 s)")
    if duration / 1e-3 > 1e10:
        raise c.UsageError(
            f"--duration {duration:g} s is {duration / 1e-3:.3g} steps; the toolkit runs at most "
            "1e10 (about 115 days of simulated time)"
        )
    n = round(duration / 1e-3)
    stream = n * BYTES_PER_STEP > memory_budget()
    out = None
    if args.out is not None:
        c.check_out_dir(args.out)
        out = Path(args.out) / f"{path.name}_{args.controller}.csv"
    elif stream:
        raise c.UsageError(
            f"a run of {duration:g} s needs {n * BYTES_PER_STEP / 2**30:.1f} GiB in memory, more than "
            f"half of what is available ({memory_budget() / 2**30:.1f} GiB): give --out DIR to "
            "stream it to disk"
        )
    lib = None
    run_sim: Callable[..., Any] = simulate
    crashed: tuple[type[BaseException], ...] = ()
    if args.controller_lib is not None:
        from rprs.control.export import LawCrashed, load_law, simulate_isolated

        if args.plant != "casadi":
            raise c.UsageError("--controller-lib runs on the task-space plant only (--plant casadi)")
        # The estimate is baked into the library: refuse one that differs from --estimate-scale.
        p_hat = c.inertia(args).scaled(args.estimate_scale).vector()
        lib = c.usage(load_law, args.controller_lib, args.controller, geom, p_hat=p_hat)
        # Its C runs in a child process: a law that crashes ends in one line and exit 3, not in a signal.
        run_sim, crashed = simulate_isolated, (LawCrashed,)
    dist = Disturbances.off() if args.no_noise else Disturbances()
    kwargs = dict(
        duration=args.duration,
        estimate_scale=args.estimate_scale,
        payload=c.payload_kg(args),
        disturbances=dist,
        seed=args.seed,
        plant=args.plant,
        inertia=c.inertia(args),
        limits=c.limits(args),
        out=out if stream else None,
    )
    if lib is not None:
        kwargs["law"] = lib
    try:
        res = run_sim(path, args.controller, geom, **kwargs)
    except ModelError as e:  # bodies that MuJoCo refuses: the design file is at fault
        raise c.UsageError(str(e)) from None
    except kin.ReachError as e:
        return c.fail(
            args,
            {"completed": False, "violations": [v.as_dict() for v in e.violations]},
            str(e),
            reasons={"violations": "the IK is undefined there"},
        )
    except crashed as e:
        if getattr(args, "json", False):
            c.emit(args, {"ok": False, "exit": c.INTERNAL, "completed": False, "error": str(e)}, "")
        c.say(args, str(e))
        return c.INTERNAL
    summary = res.summary()
    status = c.OK if res.completed else c.CANNOT
    lib_note = None
    if lib is not None:
        from rprs.control.laws import Gains

        # The library's gains are its own (simulate has no gain flags): say so when they are not Table 3's.
        theirs = lib.manifest["gains"]
        if theirs != {k: getattr(Gains(), k) for k in theirs}:
            lib_note = (
                f"the exported law's gains ({', '.join(f'{k} = {v:g}' for k, v in theirs.items())}) are not "
                "Table 3's, which the built-in law uses: this run is not the built-in run"
            )
        summary["controller_lib"] = {
            "dir": str(args.controller_lib),
            "library": str(lib.library),
            "gains": theirs,
            "estimate_scale": lib.manifest["estimate_scale"],
            "Ts": lib.Ts,
            "status_counts": dict(lib.status_counts),
        }
        if lib_note:
            summary["controller_lib"]["note"] = lib_note
    if out is not None and not stream:
        try:
            res.csv = str(res.to_csv(out))  # beside out, under its incomplete name, if the run stopped
            summary.update(res.csv_fields())
        except OSError as e:
            summary["csv_error"] = f"could not write {out}: {e.strerror or e}"
            status = c.INTERNAL
    crossings = ", ".join(f"{t:.2f}" for t in res.singular_crossings) or "none"
    peak = " ".join(f"{v:.3g}" for v in res.peak_rho)
    k, f = res.kappa_rms_mm, res.phi_rms_deg
    lines = [
        f"{res.controller.upper()} on the {res.path} ({res.plant}): "
        + ("kappa_rms = n/a" if k is None else f"kappa_rms = {k:.4f} mm, phi_rms = {f:.4f} deg"),
        f"{res.steps} steps in {res.seconds:.2f} s; " + ("completed" if res.completed else str(res.stop)),
        f"forward-singularity crossings at t = {crossings} s",
        f"peak |rho| per joint (N m x3, N x3): {peak}",
    ]
    if "max_constraint_violation_m" in summary:
        lines.append(f"largest constraint violation of the closed chain: {summary['max_constraint_violation_m']:.3g} m")
    if lib is not None:
        counts = ", ".join(f"{n} {k}" for k, n in sorted(lib.status_counts.items()))
        lines.append(f"control law: the exported C of {args.controller_lib} ({counts} steps)")
    if lib_note:
        lines.append(f"note: {lib_note}")
    if summary.get("csv"):
        lines.append(f"wrote {summary['csv']}")
    c.emit(args, summary, "\n".join(lines), reasons={"peak_rho": "J is singular where the effort peaks"})
    if "incomplete_csv" in summary:
        c.say(args, f"the run did not complete, so {out} was not replaced; its rows are in {summary['incomplete_csv']}")
    if not res.completed:
        c.say(args, str(res.stop))
    if "csv_error" in summary:
        c.say(args, summary["csv_error"])
    return status
