"""rprs optimize with dynamics in the loop: effort bounds (one objective) or NSGA-II fronts (--objectives)."""

from __future__ import annotations

import os

from . import _common as c


def run(args, task, bounds) -> int:
    from rprs.design.objectives import EffortTerms, parse_objectives
    from rprs.dynamics.params import Friction

    if args.method != "ga":
        raise c.UsageError("--objectives, --max-torque and --max-force run with the GA (--method ga)")
    friction = Friction() if args.friction else None
    if not args.objectives:
        if args.out is not None:
            c.check_out_file(args.out)
        terms = c.usage(
            EffortTerms,
            task,
            (),
            args.max_torque,
            args.max_force,
            payload=args.payload,
            friction=friction,
            limits=args.limits,
            robot=c.robot(args).name,
        )  # a torque bound on a robot without a revolute joint: exit 2
        return _bounded(args, task, bounds, terms)
    names = c.usage(parse_objectives, args.objectives)
    # What the robot cannot give (a torque of a robot without a revolute joint) is a bad argument: exit 2.
    c.usage(
        EffortTerms,
        task,
        tuple(n for n in names if n != "size"),
        args.max_torque,
        args.max_force,
        limits=args.limits,
        robot=c.robot(args).name,
    )
    if args.out is not None:
        from rprs.design.pareto import check_front_folder

        c.check_out_dir(args.out)
        c.usage(check_front_folder, args.out)  # replaced whole at the end: refuse a folder of other files now
    return _front(args, task, bounds, names, friction)


def _bounded(args, task, bounds, terms) -> int:
    """One objective (size) with the peak efforts bounded: the GA, certified, efforts on every sample."""
    from rprs.design.sizing import optimize

    from .kinematics import report_lines
    from .sizing import describe, progress_of, robot_kw, size_text, variables_text

    rob = c.robot(args)
    progress, done = progress_of(args)
    with c.executor(args) as ex:
        try:
            res = optimize(
                task,
                seed=args.seed,
                pop=args.pop,
                generations=args.generations,
                bounds=bounds,
                limits=args.limits,
                executor=ex,
                progress=progress,
                efforts=terms,
                **robot_kw(rob),
            )
        finally:
            done()
    payload = res.as_dict()
    payload["task"] = describe(args, task)
    lines = [
        variables_text(rob, res.x),
        f"objective {size_text(rob)} = {res.objective:.5f} m",
        f"certified: {str(res.certified).lower()} ({res.message})",
    ]
    e = res.efforts or {}
    if "peak_torque_Nm" in e:
        payload["peak_torque_Nm"], payload["peak_force_N"] = e["peak_torque_Nm"], e["peak_force_N"]
        active = f"; active bounds: {', '.join(e['active'])}" if e["active"] else ""
        lines.append(
            f"peak efforts along the task: {e['peak_torque_Nm']:.4g} N m, {e['peak_force_N']:.4g} N "
            f"(every sample){active}"
        )
    if res.report is not None:
        lines += report_lines(res.report, rob)
    if args.out is not None and res.geometry is not None:  # an uncertified design goes beside --out
        if (failed := c.write_out(args, res.save, res.certified, payload, lines, "design_file")) is not None:
            return failed
    c.emit(args, payload, "\n".join(lines))
    if not res.certified:
        c.say(args, res.message)
        return c.CANNOT
    return c.OK


def _front(args, task, bounds, names, friction) -> int:
    from rprs.design.pareto import pareto

    from .sizing import robot_kw

    tty_progress, done = c.progress_printer(
        args, lambda h: f"  generation {h['generation']:4d}: {h['feasible']} feasible in the population"
    )
    # A front on every core unless told otherwise: the same front, bit for bit, as in one process.
    with c.executor(args, workers=os.cpu_count()) as ex:
        try:
            res = pareto(
                task,
                names,
                seed=args.seed,
                pop=args.pop,
                generations=args.generations,
                max_torque=args.max_torque,
                max_force=args.max_force,
                bounds=bounds,
                limits=args.limits,
                payload=args.payload,
                friction=friction,
                executor=ex,
                progress=tty_progress,
                **robot_kw(c.robot(args)),
            )
        finally:
            done()
    payload = res.as_dict()
    lines = [
        f"NSGA-II over {', '.join(names)}: {len(res.front)} certified designs "
        f"({res.generations} generations, {res.evaluations} evaluations, {res.seconds:.1f} s)"
    ]
    header = (
        "  "
        + "  ".join(f"{v:>9s}" for v in (f"{w.name} ({w.unit})" for w in c.robot(args).variables))
        + "  "
        + "  ".join(f"{n:>12s}" for n in names)
    )
    lines.append(header)
    for p in res.front:
        lines.append(
            "  " + "  ".join(f"{v:9.5f}" for v in p.x) + "  " + "  ".join(f"{p.objectives[n]:12.6g}" for n in names)
        )
    ref = payload["hypervolume_reference"]
    lines.append(
        f"hypervolume {res.hypervolume:.6g} against the reference point "
        + ", ".join(f"{n} = {ref[n]:.6g}" for n in names)
    )
    if res.front and args.out is not None:
        written = res.save(args.out)
        payload["files"] = [str(p) for p in written]
        lines.append(f"wrote {len(written)} files into {args.out}")
    c.emit(args, payload, "\n".join(lines))
    if not res.front:
        c.say(args, res.message)
        return c.CANNOT
    return c.OK
