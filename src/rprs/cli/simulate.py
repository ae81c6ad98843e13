"""rprs simulate: one closed-loop run of a control law (CTC, PCWO, PC or a user's own) on a path or a trajectory."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from . import _common as c
from .laws import add_controller, control_law, law_name


def add(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="run a controller on a path or a trajectory in closed loop (compiled, 1 ms steps)",
        description="CTC, PCWO or PC on the task-space plant (or MuJoCo's closed chain) with RK4 "
        "at Ts = 1 ms, SPEC's noise and external disturbance (seeded), friction, and "
        "a 0.9 model estimate. Prints the RMS errors of eqs. 39-40, the "
        "forward-singularity crossings and the peak joint efforts. Exits 1 when the "
        "guard stops the run (the JSON still comes, with completed: false). A design file's "
        "certified_for is compared with the task run: when they differ (or the file carries no "
        "certificate) a warning says so on stderr, and --strict makes that exit 1 before the run.",
    )
    c.add_path(p, required=True)
    add_controller(p, required=True)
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
    p.add_argument(
        "--strict",
        action="store_true",
        help="run only a design certified for this task: exit 1, before the run, when the design file's "
        "certified_for is not the task asked for, or when the design carries no certificate",
    )
    c.add_design(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from pathlib import Path

    from rprs.control.disturbances import Disturbances
    from rprs.control.harness import BYTES_PER_STEP, memory_budget, simulate
    from rprs.control.mujoco_plant import ModelError
    from rprs.dynamics.pose import ReachError

    rob = c.robot(args)
    geom = c.geometry(args)
    law = control_law(args, args.controller_lib)
    name = law_name(law)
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
        out = Path(args.out) / f"{path.name}_{name}.csv"
    elif stream:
        raise c.UsageError(
            f"a run of {duration:g} s needs {n * BYTES_PER_STEP / 2**30:.1f} GiB in memory, more than "
            f"half of what is available ({memory_budget() / 2**30:.1f} GiB): give --out DIR to "
            "stream it to disk"
        )
    check = certified_check(args, path)
    if check is not None and not check["matches"]:
        if args.strict:
            return c.fail(args, {"completed": False, "certified_for_check": check}, check["message"])
        warn(args, check["message"])
    lib = None
    run_sim: Callable[..., Any] = simulate
    crashed: tuple[type[BaseException], ...] = ()
    if args.controller_lib is not None:
        from rprs.control.exported import load_law
        from rprs.control.isolated import LawCrashed, simulate_isolated

        # The estimate is baked into the library: refuse one that differs from --estimate-scale.
        p_hat = c.inertia(args).scaled(args.estimate_scale).vector()
        lib = c.usage(load_law, args.controller_lib, name, geom, p_hat=p_hat)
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
        res = run_sim(path, law, geom, **kwargs)
    except ModelError as e:  # bodies that MuJoCo refuses: the design file is at fault
        raise c.UsageError(str(e)) from None
    except ReachError as e:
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
    if check is not None:
        summary["certified_for_check"] = check
    status = c.OK if res.completed else c.CANNOT
    lib_note = None
    if lib is not None:
        from rprs.control.laws import Gains

        # The library's gains are its own (simulate has no gain flags): say so when they are not Table 3's.
        theirs = lib.manifest["gains"]
        if name in ("ctc", "pcwo", "pc") and theirs != {k: getattr(Gains(), k) for k in theirs}:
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
    crossings = ", ".join(f"{t:.2f}" for t in res.singular_crossings)
    peak = " ".join(f"{v:.3g}" for v in res.peak_rho)
    units = _units_text(rob)
    k, f = res.kappa_rms_mm, res.phi_rms_deg
    lines = [
        f"{res.controller.upper()} on the {res.path} ({res.plant}): "
        + ("kappa_rms = n/a" if k is None else f"kappa_rms = {k:.4f} mm, phi_rms = {f:.4f} deg"),
        f"{res.steps} steps in {res.seconds:.2f} s; " + ("completed" if res.completed else str(res.stop)),
        f"forward-singularity crossings at t = {crossings} s" if crossings else "forward-singularity crossings: none",
        f"peak |rho| per joint ({units}): {peak}",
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


def _units_text(rob) -> str:
    """The joints' effort units, run by run, as "N m x3, N x3"."""
    runs: list[list] = []
    for j in rob.joints:
        if runs and runs[-1][0] == j.effort_unit:
            runs[-1][1] += 1
        else:
            runs.append([j.effort_unit, 1])
    return ", ".join(f"{unit} x{n}" for unit, n in runs)


def warn(args, message: str) -> None:
    """One warning line on stderr (not the command's error: a run that then fails says its own)."""
    import sys

    print(f"rprs {args.command}: warning: {message}", file=sys.stderr)


# Keys of a task's description that say how finely it was certified, not which task it is.
NOT_THE_TASK = ("sample_period", "efforts")


def certified_check(args, path) -> dict | None:
    """The design file's ``certified_for`` against the task this run follows, or None for a named design.

    The run's task is ``PathTask(path).describe()`` (design.task), compared key by key with the
    file's ``certified_for`` (each without ``sample_period``, how finely it was certified, and
    ``efforts``, the bounds it was sized under). A union certificate covers each of its tasks.
    Returns {"matches", "certified_for", "running", "message"}: matches is False when they
    differ, or when the file carries no certificate.
    """
    from rprs.design.task import PathTask

    f = c.design_file(args)
    running = _task_of(PathTask(path).describe())
    label = c.design(args).label
    if f is None:
        if not args.strict:
            return None  # a named design (the paper's) carries no certificate, and is run as it is
        return {
            "matches": False,
            "certified_for": None,
            "running": running,
            "message": f"the named design {label} carries no certificate; --strict runs a design file certified "
            f"for {describe_text(running)}",
        }
    if f.certified_for is None:
        return {
            "matches": False,
            "certified_for": None,
            "running": running,
            "message": f"the design file {label} carries no certificate (certified_for is null): nothing says "
            f"it reaches {describe_text(running)}",
        }
    cert = _task_of(f.certified_for)
    covered = [cert] if cert.get("kind") != "union" else [_task_of(t) for t in cert.get("tasks", [])]
    matches = running in covered
    if matches:
        message = f"the design file {label} was certified for {describe_text(cert)}, which covers this run"
    else:
        message = (
            f"the design file {label} was certified for {describe_text(cert)}, but this run follows "
            f"{describe_text(running)}: its certificate does not cover this task"
        )
    return {"matches": matches, "certified_for": f.certified_for, "running": running, "message": message}


def _task_of(d: dict) -> dict:
    """A task's description without the keys that do not name the task (NOT_THE_TASK)."""
    out = {k: v for k, v in d.items() if k not in NOT_THE_TASK}
    if "sha256" in out:  # a trajectory file is its content, wherever it is and whatever it is called
        out = {k: v for k, v in out.items() if k not in ("file", "name")}
    if out.get("kind") == "union":
        out["tasks"] = [_task_of(t) for t in out.get("tasks", [])]
    return out


def describe_text(d: dict) -> str:
    """A task's description in a few words: "the path polygon (duration 120 s, shift_z 0.3 m)", "a box ..."."""
    kind = d.get("kind")
    if kind == "union":
        return " and ".join(describe_text(t) for t in d.get("tasks", []))
    if kind == "path":
        rest = [f"{k} {v:g}{_UNITS.get(k, '')}" for k, v in d.items() if k not in ("kind", "path") and _scalar(v)]
        if isinstance(d.get("sha256"), str):
            rest.append(f"sha256 {d['sha256'][:12]}...")
        return f"the path {d.get('path')}" + (f" ({', '.join(rest)})" if rest else "")
    if kind == "box":
        b = d.get("box", {})
        bounds = " ".join(
            f"{a} [{b.get(a + 'min', '?'):g}, {b.get(a + 'max', '?'):g}]" for a in "xyz" if a + "min" in b
        )
        n = len(d.get("orientations_rad", []) or [])
        return f"the box {bounds} m at {n} orientation(s)"
    if kind == "poses":
        poses = d.get("poses")
        count = len(poses) if isinstance(poses, list) else poses
        return f"{count} poses ({d.get('name') or d.get('file') or 'a pose list'})"
    return f"a task of kind {kind!r}"


_UNITS = {"duration": " s", "omega": " rad/s", "shift_z": " m", "sample_period": " s"}


def _scalar(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)
