"""rprs retime: the fastest timing of a path that the motors allow (time-optimal path parameterisation)."""

from __future__ import annotations

import argparse
from typing import Any

from . import _common as c

MAX_GRID = 100_000  # as rprs.design.retime.MAX_GRID (not imported here: the parser loads no numpy)
FIGURE_FORMATS = ("png", "pdf", "svg", "eps", "ps")  # --plot's suffix names the format


def _grid(text: str) -> int:
    """--grid: a whole number; its range (10 to MAX_GRID) is judged in ``run``, naming the flag."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text.strip()!r} is not a whole number") from None


def add(sub) -> None:
    p = sub.add_parser(
        "retime",
        help="the fastest timing of a path within the joint effort (and speed) bounds, as a trajectory file",
        description="Time-optimal path parameterisation (toppra's TOPP-RA) with the robot's own inverse "
        "dynamics as second-order constraints: along the path mu(s), rho = J^-T (M mu' sdd + (M mu'' + "
        "C(mu, mu') mu') sd^2 + g) of the nominal plant (no friction) within +-max torque (revolute joints) "
        "and +-max force (prismatic joints), for the kinds of joint the robot has, and |q_dot| within the joint "
        "speed bounds if given; at rest at both ends. Writes the retimed motion as a trajectory file (--out) "
        "that every command reads with --trajectory, and a figure of the bounds used along it. Exits 1 when "
        "the design cannot reach the path or no timing meets the bounds (gravity alone exceeds one).",
    )
    w = p.add_mutually_exclusive_group(required=True)
    w.add_argument("--trajectory", metavar="FILE", help=c.TRAJECTORY_HELP + "; its timing is the one compared with")
    w.add_argument(
        "--poses",
        metavar="FILE",
        help="an untimed CSV of poses in the order to visit them (X Y Z m, ALPHA BETA GAMMA deg), joined by a "
        "C2 spline, at rest at the first and the last",
    )
    w.add_argument("--path", choices=["circle", "polygon"], help="SPEC's circle (eq. 33) or polygon (eqs. 34-37)")
    p.add_argument("--omega", type=c.positive, help="circle frequency, rad/s (default 0.1); the circle's shape only")
    p.add_argument("--orientation-scale", type=c.non_negative, help="circle orientation amplitudes x this")
    c.add_shift(p)
    p.add_argument(
        "--max-torque",
        type=c.positive,
        metavar="NM",
        help="bound on |rho| of the revolute joints, N m (required for a robot that has them, the 3-RPRS; "
        "refused for one that has none, the 6-UPS)",
    )
    p.add_argument(
        "--max-force",
        type=c.positive,
        metavar="N",
        help="bound on |rho| of the prismatic joints, N (required for a robot that has them)",
    )
    p.add_argument(
        "--max-joint-speed",
        nargs="+",
        type=c.positive,
        metavar="SPEED",
        help="bounds on |q_dot|, one for each kind of joint the robot has: revolute joints in rad/s, then "
        "prismatic joints in m/s (the 3-RPRS: RAD_S M_S; the 6-UPS: M_S); default none",
    )
    p.add_argument(
        "--grid",
        type=_grid,
        default=1000,
        metavar="N",
        help=f"toppra's grid points along the path (default 1000, 10 to {MAX_GRID}), refined where the samples "
        "between them go over a bound",
    )
    p.add_argument("--payload", type=c.payload, help=c.PAYLOAD_HELP)
    p.add_argument(
        "--out", metavar="FILE", help="the retimed trajectory file (CSV, or .parquet); its figure goes beside it (.png)"
    )
    p.add_argument(
        "--plot",
        metavar="FILE",
        help="the figure of the active bound along the path, in the format its suffix names: "
        + ", ".join(f".{f}" for f in FIGURE_FORMATS),
    )
    c.add_design(p)
    p.set_defaults(run=run)


def _path(args):
    """The GeometricPath of --trajectory, --poses or --path, or a UsageError naming the flag."""
    from rprs.design.retime import GeometricPath

    if args.path is None and (args.omega is not None or args.orientation_scale is not None):
        flag = "--omega" if args.omega is not None else "--orientation-scale"
        raise c.UsageError(f"{flag} shapes the circle only; use it with --path circle")
    c.shift_z(args)  # a --shift-z without --path is refused
    if args.poses is not None:
        table = c.read_poses(args.poses)
        if table.shape[1] == 7:
            raise c.UsageError(
                f"--poses {args.poses}: the file has a time column T; give it as --trajectory {args.poses} "
                "(its timing is then the one compared with), or drop the column"
            )
        try:
            return GeometricPath.of_poses(table, name=str(args.poses))
        except ValueError as e:
            raise c.UsageError(f"--poses {args.poses}: {e}") from None
    if args.trajectory is not None:
        source, flag = c.read_trajectory(args.trajectory), f"--trajectory {args.trajectory}"
    else:
        c.circle_options(args)
        source, flag = c.make_path(args.path, args), f"--path {args.path}"
    try:
        return GeometricPath.of_path(source)
    except ValueError as e:
        raise c.UsageError(f"{flag}: {e}") from None


def _speeds(given, rob) -> dict:
    """--max-joint-speed as ActuatorLimits' speed fields: one value for each kind of joint the robot has, in
    the order of ``design.retime.KINDS`` (revolute, prismatic); {} when not given. A UsageError when the
    count does not match."""
    from rprs.design.retime import KINDS

    if given is None:
        return {}
    kinds = [k for k in KINDS if k in rob.kinds]
    if len(given) != len(kinds):
        wanted = " ".join(f"{KINDS[k][3]} ({k})" for k in kinds)
        raise c.UsageError(
            f"--max-joint-speed takes {len(kinds)} value(s) for the {rob.title}, one for each kind of joint it "
            f"has: {wanted}; got {len(given)}"
        )
    return {KINDS[k][1]: v for k, v in zip(kinds, given)}


def _figure_path(args):
    """Where the figure goes: --plot, else beside --out (.png), else nowhere."""
    from pathlib import Path

    if args.plot is not None:
        return Path(args.plot)
    if args.out is None:
        return None
    return Path(args.out).with_suffix(".png")


def run(args) -> int:
    from pathlib import Path

    from rprs.design.retime import ACTIVE, KINDS, RTOL, ActuatorLimits, Infeasible, retime
    from rprs.dynamics.pose import ReachError
    from rprs.dynamics.trajectory import MIN_SPAN

    rob = c.robot(args)
    for kind, (field, _, _, _, flag) in KINDS.items():  # --max-torque (revolute), --max-force (prismatic)
        value = getattr(args, field)
        if kind in rob.kinds and value is None:
            raise c.UsageError(f"the following arguments are required: {flag} (the {rob.title}'s {kind} joints)")
        if kind not in rob.kinds and value is not None:
            raise c.UsageError(f"{flag} bounds {kind} joints; the {rob.title} has none")
    if not 10 <= args.grid <= MAX_GRID:
        raise c.UsageError(f"--grid {args.grid}: toppra's grid takes 10 to {MAX_GRID} points")
    speed = _speeds(args.max_joint_speed, rob)
    limits = c.usage(ActuatorLimits, args.max_torque, args.max_force, **speed)
    c.usage(limits.of, rob)
    for flag, name in (("--out", args.out), ("--plot", args.plot)):
        if name is not None and not name.strip():
            raise c.UsageError(f"{flag} is empty; give a file name")
    plot = _figure_path(args)
    if args.out is not None:
        c.check_out_file(args.out)
        if Path(args.out).suffix.lower() in (".parquet", ".pq"):
            from rprs.dynamics.trajectory import require_pyarrow

            c.usage(require_pyarrow, f"--out {args.out}")
        if plot is not None and plot.resolve() == Path(args.out).resolve():
            raise c.UsageError(
                f"--out {args.out} and --plot {args.plot} are the same file: the trajectory and its figure "
                "need two names"
            )
    if plot is not None:
        c.check_out_file(plot)
        if plot.suffix.lower().lstrip(".") not in FIGURE_FORMATS:
            shown = ", ".join(f".{f}" for f in FIGURE_FORMATS)
            raise c.UsageError(f"--plot {plot}: the suffix names the figure's format; give one of {shown}")
    path = _path(args)
    geom, kg = c.geometry(args), c.payload_kg(args)
    shown = f"the {args.path}" if args.path is not None else (args.trajectory or args.poses)
    what = f"{shown} on design {c.design_label(args)}"
    try:
        res = retime(path, geom, limits, inertia=c.inertia(args), payload=kg, reach=c.limits(args), grid=args.grid)
    except ReachError as e:
        out = {"feasible": False, "violations": [v.as_dict() for v in e.violations], "reason": "unreachable"}
        return c.fail(args, out, f"the design cannot reach {what}: {e}")
    except Infeasible as e:
        out = {"feasible": False, "reason": "no timing meets the bounds", **e.as_dict(), "limits": limits.as_dict()}
        return c.fail(args, out, f"no timing of {what} meets the bounds: {e}")
    meets = bool(res.utilisation().max() <= 1 + 1e-9)
    if res.duration < MIN_SPAN:
        out = {"feasible": True, "duration_s": res.duration, "reason": "too short to follow"}
        return c.fail(
            args,
            out,
            f"the fastest timing of {what} takes {res.duration * 1e3:.3g} ms, under two control periods "
            f"({MIN_SPAN * 1e3:g} ms): no controller can follow it; give a longer path or lower bounds",
        )
    payload: dict[str, Any] = res.as_dict() | {
        "design": c.design_label(args),
        "payload_kg": kg,
        "meets_bounds": meets,
        "tolerance": RTOL,
    }
    lines = _report(res, what, ACTIVE, RTOL)
    reach = None  # the reach certificate of the trajectory as written, read back
    if args.out is not None:
        code, reach = _write_checked(args, res, geom, meets, payload, lines)
        if code is not None:
            return code
    fits = reach is None or reach.feasible
    if plot is not None:
        code = _write_figure(args, res, plot, meets and fits, payload, lines)
        if code is not None:
            return code
    if reach is not None and not reach.feasible:
        broken = ", ".join(f"{n} (worst margin {reach.worst[n].margin:.3g})" for n in reach.broken)
        if reach.crossings:
            broken = ", ".join(x for x in (broken, f"{len(reach.crossings)} singularity crossing(s)") if x)
        payload |= {"feasible": False, "reason": "the written trajectory leaves the reach limits"}
        payload["reach"] = reach.as_dict()
        message = (
            f"the retimed trajectory, read back from its {len(res.samples)} samples, breaks the reach limits of "
            f"design {c.design_label(args)} between them: {broken}; the path itself has too little margin"
        )
        why = "the IK is undefined there (the link cannot reach or a joint is on the axis)"
        return c.fail(args, payload, message, reasons={"worst": why})
    if not meets:
        worst = max(payload["peak_over_bound"].items(), key=lambda kv: kv[1])
        message = (
            f"the timing goes over {worst[0]}'s bound by {100 * (worst[1] - 1):.3g} % between toppra's grid "
            f"points, more than {100 * RTOL:g} %; give a finer --grid"
        )
        return c.fail(args, payload, message)
    c.emit(args, payload, "\n".join(lines))
    return c.OK


def _write_checked(args, res, geom, meets: bool, payload: dict, lines: list):
    """Write --out, read it back and certify it with the reach limits: (exit code or None, its Report).

    What is written goes to --out only if it meets the bounds and the trajectory read back from it (the
    interpolant through the samples) meets every reach limit; else under ``incomplete_name(--out)``.
    """
    from rprs.design.task import PathTask
    from rprs.dynamics.trajectory import read_trajectory, write_trajectory
    from rprs.util.files import staged_result

    sm = res.samples
    report = None
    try:
        with staged_result(args.out) as st:
            write_trajectory(st.tmp, sm.t, sm.mu, sm.dmu, sm.ddmu)
            report = PathTask(read_trajectory(st.tmp)).certify(geom, c.limits(args))
            st.complete = meets and report.feasible
    except OSError as e:
        error = f"could not write {args.out}: {e.strerror or e}"
        c.emit(args, {"ok": False, "error": error, **payload}, "\n".join(lines))
        c.say(args, error)
        return c.INTERNAL, report
    if st.complete:
        payload["out"] = str(st.path)
        lines.append(f"wrote {st.path}")
    else:
        payload["out"] = None
        payload["out_null_reason"] = "the run did not succeed, so it replaced no earlier result; see incomplete_out"
        payload["incomplete_out"] = str(st.path)
        c.say(args, f"{args.out} was not replaced: what the run has is in {st.path}")
    return None, report


def _write_figure(args, res, plot, meets: bool, payload: dict, lines: list) -> int | None:
    """The figure at ``plot`` (beside it under the incomplete name when the timing is not a result)."""
    import matplotlib

    matplotlib.use("Agg")  # the command line draws into a file, never onto a screen
    import matplotlib.pyplot as plt

    from rprs.util.files import incomplete_name, staged

    target = plot if meets else incomplete_name(plot)
    fig = res.plot()
    try:
        with staged(target) as tmp:
            fig.savefig(tmp, dpi=120, format=plot.suffix.lower().lstrip("."))
    except OSError as e:
        error = f"could not write {target}: {e.strerror or e}"
        c.emit(args, {"ok": False, "error": error, **payload}, "\n".join(lines))
        c.say(args, error)
        return c.INTERNAL
    finally:
        plt.close(fig)
    payload["plot" if meets else "incomplete_plot"] = str(target)
    lines.append(f"wrote {target} (the bounds used along the path)")
    return None


def _report(res, what: str, active: float, rtol: float) -> list[str]:
    T0 = res.original_duration
    head = f"retimed {what}: {res.duration:.6g} s"
    if T0 is not None:
        head += f" against {T0:.6g} s of motion in the original timing ({T0 / res.duration:.3g}x faster)"
    lines = [
        head,
        f"toppra grid {len(res.grid)} points, {len(res.samples)} samples at 1 ms; at rest at both ends",
    ]
    if res.path.holds:
        lines.append(
            f"the path stands still {len(res.path.holds)} time(s) between ({res.path.hold_time:.6g} s of the original "
            "timing): no motion, so the fastest timing comes to rest there and leaves at once"
        )
    lines += [
        f"  {'bound':10s} {'limit':>12s} {'peak retimed':>14s} {'of limit':>9s} {'peak original':>14s} {'active':>8s}",
    ]
    jb = res.bounds
    names, bounds, units = jb.names(), jb.bounds(), jb.units()
    peaks = list(res.peak_rho) + (list(res.peak_qdot) if jb.speed is not None else [])
    orig = list(res.original_peak) if res.original_peak is not None else [None] * 6
    orig += [None] * (len(names) - len(orig))
    share = res.active_share()
    for n, b, unit, pk, o in zip(names, bounds, units, peaks, orig):
        shown_o = "-" if o is None else f"{o:.6g}"
        lines.append(
            f"  {n:10s} {b:8.6g} {unit:5s} {pk:14.6g} {100 * pk / b:8.2f}% {shown_o:>14s} {100 * share.get(n, 0):7.1f}%"
        )
    if not share:
        lines.append(
            "no bound is active: the path is too short for the motors to matter; the timing is only held to "
            "toppra's own scale (a whole path takes 20 ms at least)"
        )
    lines.append(
        f"active: the share of the retimed time a bound is used to {100 * active:g} % or more; every 1 ms "
        f"sample meets the bounds (toppra's grid is solved {100 * rtol:g} % within them)"
    )
    return lines
