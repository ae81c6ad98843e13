"""rprs optimize: size a robot's design variables (the 3-RPRS's r, l, d_max; the 6-UPS's R_b, R_p, L_min, stroke)."""

from __future__ import annotations

import argparse

from . import _common as c
from .sizing import circle_at, describe, is_circle, progress_of, robot_kw, size_text, variables_text

# A pose file with times is a trajectory: sized as still poses, its design would keep no stroke reserve and
# ignore the motion between the poses, so optimize refuses to guess and asks which was meant.
TIMED_POSES = (
    "the file has a time column T, so it is a trajectory: size it with --trajectory FILE (followed in time, "
    "with the stroke reserve and the efforts along it), or remove the T column to size for its poses held still"
)
MAX_TILT, MAX_YAW = 90.0, 180.0  # deg: the range in which --tilt and --yaw mean something


def _angle(limit: float, why: str):
    """An argument type: an angle in deg within [0, limit]."""

    def read(text: str) -> float:
        v = c.non_negative(text)
        if v > limit:
            raise argparse.ArgumentTypeError(f"{text.strip()!r} deg is beyond {limit:g} deg: {why}")
        return v

    return read


def add(sub) -> None:
    p = sub.add_parser(
        "optimize",
        help="size a design for a workspace, a path, a trajectory file or poses (GA, certified)",
        description="Minimise the size of a design, the sum of its variables (the 3-RPRS's r + l + d_max, "
        "the 6-UPS's R_b + R_p + L_min + stroke), so that every pose of the task meets every reach "
        "limit, the singularity margin included. A DEAP genetic algorithm (or scipy's "
        "differential evolution) scans a growing set of poses; the answer is "
        "certified over the whole task (over a box exactly where the robot has closed forms, else "
        "by a dense scan refined at every local minimum; densely and refined along a path). With "
        "--objectives, NSGA-II gives a certified Pareto front. "
        "Exits 1 when no design is feasible, saying which limit or bound binds (and, "
        "for the circle, the largest orientation scale that admits a design).",
    )
    c.add_task(p, "size for every pose")
    o = p.add_mutually_exclusive_group()
    o.add_argument("--orientations", metavar="FILE", help="rows of ALPHA BETA GAMMA (deg) held over the box")
    o.add_argument(
        "--tilt",
        type=_angle(MAX_TILT, "a tilt past the horizontal turns the platform over"),
        help=f"also hold tilts of this many deg about 8 horizontal axes, at most {MAX_TILT:g}",
    )
    o.add_argument(
        "--orientation",
        nargs=3,
        type=c.finite,
        metavar=("A", "B", "C"),
        help="hold this one orientation over the box, deg",
    )
    p.add_argument(
        "--yaw",
        type=_angle(MAX_YAW, "yaws of +- 180 deg already cover every heading"),
        help=f"also hold yaws of +- this many deg (with --tilt or alone), at most {MAX_YAW:g}",
    )
    p.add_argument("--seed", type=c.seed, default=1, help="seed of every random draw, in [0, 2^32 - 1] (default 1)")
    p.add_argument("--pop", type=int, default=50, help="population (default 50)")
    p.add_argument(
        "--generations",
        type=int,
        help="generations (default 100 x the variables the GA searches, 300 for the 3-RPRS; 120 for NSGA-II); "
        "a certification round that finds poses broken between the scanned ones adds a stall's worth",
    )
    p.add_argument(
        "--method",
        choices=["ga", "de"],
        default="ga",
        help="ga: DEAP genetic algorithm; de: scipy differential evolution (the baseline)",
    )
    for flag, (v, owners) in c.variable_flags().items():
        defaults = ", ".join(f"{r.title} {w.high:g}" for r in owners for w in r.variables if w.name == v.name)
        p.add_argument(
            f"{flag}-bound",
            dest=f"bound_{v.name}",
            type=c.positive,
            metavar=v.unit.upper() if v.unit else "X",
            help=f"upper bound on {v.name}, {v.unit} (default {defaults}"
            + "".join(f"; {r.title}: {r.bounds_source}" for r in owners if r.bounds_source)
            + ")",
        )
    p.add_argument(
        "--stroke-reserve",
        type=c.non_negative,
        metavar="M",
        help="travel kept free at each end of the stroke for the controller's tracking error, m "
        "(default for a path or a trajectory, which a controller will follow: "
        + ", ".join(f"{r.title} {r.path_reserve:g}" for r in c.all_robots())
        + "; 0, SPEC's "
        "limit, for a workspace or an untimed pose list)",
    )
    p.add_argument(
        "--workers",
        type=c.count,
        help="processes evaluating the population (default: this process; with --objectives, every core)",
    )
    c.add_scheduler(p, "evaluate the population")
    p.add_argument(
        "--out",
        metavar="FILE|DIR",
        help="write the design file (JSON) here; with --objectives, a "
        "folder for front.csv, front.png and a design file a point",
    )
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    e = p.add_argument_group(
        "dynamics in the design loop (with --path or --trajectory; --objectives with margin also --poses)"
    )
    e.add_argument(
        "--objectives",
        metavar="LIST",
        help="two or three of size, torque, force, margin (comma-separated): run NSGA-II for a front",
    )
    e.add_argument("--max-torque", type=c.positive, metavar="NM", help="bound on the peak rotary effort, N m")
    e.add_argument("--max-force", type=c.positive, metavar="N", help="bound on the peak prismatic effort, N")
    e.add_argument("--payload", type=c.payload, default=0.0, help="payload for the efforts, kg (default 0)")
    e.add_argument("--friction", action="store_true", help="joint friction in the efforts (default off)")
    p.set_defaults(run=run)


def _orientation_set(args):
    """Orientations (rad) from --orientations FILE, --orientation, or --tilt/--yaw; None means zero only."""
    import warnings

    import numpy as np

    if args.orientations is not None:
        if args.yaw is not None:
            raise c.UsageError("--yaw has no effect with --orientations FILE; put the yaws in the file")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                rows = np.loadtxt(
                    args.orientations,
                    delimiter="," if str(args.orientations).endswith(".csv") else None,
                    ndmin=2,
                    encoding="utf-8-sig",  # a byte-order mark, as some editors write, is not a number
                )
        except (OSError, ValueError) as e:
            raise c.UsageError(
                f"--orientations {args.orientations}: cannot read it ({str(e).splitlines()[0]})"
            ) from None
        if rows.size == 0:
            raise c.UsageError(f"--orientations {args.orientations}: the file has no rows")
        if rows.shape[1] != 3 or not np.all(np.isfinite(rows)):
            raise c.UsageError("--orientations: the file needs rows of three finite angles ALPHA BETA GAMMA in deg")
        return rows * c.DEG
    if args.orientation is not None:
        if args.yaw is not None:
            raise c.UsageError("--yaw has no effect with --orientation; give the yaw as its first angle")
        return (np.asarray(args.orientation) * c.DEG)[None, :]
    if args.tilt is None and args.yaw is None:
        return None
    tilt, yaw = (args.tilt or 0.0) * c.DEG, (args.yaw or 0.0) * c.DEG
    # Every yaw of -yaw, 0, +yaw with no tilt and with the tilt about eight horizontal directions.
    dirs = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    tilts = [(0.0, 0.0)] + ([(tilt * np.cos(a), tilt * np.sin(a)) for a in dirs] if tilt > 0 else [])
    yaws = sorted({-yaw, 0.0, yaw})
    return np.array([(a, b, g) for a in yaws for b, g in tilts])


def _check(args):
    if args.generations is None:
        # 100 generations a variable the GA searches (the 3-RPRS's r, l, d_max: 300, as ever).
        args.generations = 120 if args.objectives else 100 * len(c.robot(args).variables)
    if args.pop < 4 or args.generations < 1:
        raise c.UsageError("--pop needs at least 4 and --generations at least 1")
    if args.pop > 100_000 or args.generations > 100_000:
        raise c.UsageError("--pop and --generations are capped at 100000")
    if args.method == "de" and (args.workers or args.scheduler):
        raise c.UsageError(
            "--workers and --scheduler spread the GA's population; DE evaluates its own "
            "population in one vectorised call, so they have no effect with --method de"
        )
    if args.workers and args.scheduler:
        raise c.UsageError("give --workers (a local process pool) or --scheduler (Dask), not both")
    box_only = args.orientations is not None or args.tilt is not None or args.yaw is not None or args.orientation
    if box_only and (args.path or args.poses or args.trajectory):
        raise c.UsageError(
            "--orientation(s), --tilt and --yaw hold over a box; a path or a pose file carries its own orientations"
        )
    dyn = args.objectives or args.max_torque or args.max_force or args.payload or args.friction
    if dyn and not (args.path or args.poses or args.trajectory):
        raise c.UsageError(
            "--objectives, --max-torque, --max-force, --payload and --friction need a task, not a box: --path, "
            "--trajectory or --poses (efforts need one in time: --path or --trajectory)"
        )
    if (args.payload or args.friction) and not (args.objectives or args.max_torque or args.max_force):
        raise c.UsageError(
            "--payload and --friction shape the efforts; use them with --objectives, --max-torque or --max-force"
        )


def bounds(args, rob):
    """(low, high) per design variable of the robot: its own, the highs replaced by --NAME-bound where given."""
    from rprs.design.sizing import default_bounds

    b = default_bounds(rob)
    mine = [v.name for v in rob.variables]
    for flag, (v, owners) in c.variable_flags().items():
        hi = getattr(args, f"bound_{v.name}", None)
        if hi is None:
            continue
        if v.name not in mine:
            flags = ", ".join("--" + n.replace("_", "-") + "-bound" for n in mine)
            raise c.UsageError(
                f"{flag}-bound bounds a variable of the {' and '.join(r.title for r in owners)}; the {rob.title}'s "
                f"bounds are {flags}"
            )
        b[mine.index(v.name), 1] = hi
    if (b[:, 1] <= b[:, 0]).any():
        lows = ", ".join(f"{v.name} > {v.low:g} {v.unit}".rstrip() for v in rob.variables if v.low > 0)
        source = f", {rob.bounds_source}" if rob.bounds_source else ""
        raise c.UsageError(f"each upper bound must exceed the lower one ({lows}{source})")
    return b


def run(args) -> int:
    from rprs.design.task import BoxTask, PoseTask

    _check(args)
    rob = c.robot(args)
    orientations = _orientation_set(args)
    task = c.task(args, orientations, timed_poses=TIMED_POSES)
    torque_or_force = {"torque", "force"} & {n.strip() for n in (args.objectives or "").split(",")}
    if isinstance(task, PoseTask) and (args.max_torque or args.max_force or torque_or_force):
        raise c.UsageError(
            "--max-torque, --max-force and the torque and force objectives need a task in time (--path or "
            "--trajectory FILE): a pose file without a time column T is sized at its poses, with no motion "
            "between them"
        )
    from rprs.design.sizing import check_bounds

    args.bounds = b = bounds(args, rob)
    c.usage(check_bounds, b, rob.name)
    timed = not isinstance(task, (BoxTask, PoseTask))  # a path or a trajectory: a controller will follow it
    reserve = args.stroke_reserve if args.stroke_reserve is not None else (rob.path_reserve if timed else 0.0)
    args.limits = c.usage(rob.limits, stroke_reserve=reserve)
    if args.objectives or args.max_torque or args.max_force:
        from .pareto import run as run_pareto

        return run_pareto(args, task, b)
    if args.out is not None:
        c.check_out_file(args.out)
    return _single(args, task, b)


def _single(args, task, bounds) -> int:
    from rprs.design.sizing import MAY_FIND, max_orientation_scale, optimize

    from .kinematics import report_lines

    rob = c.robot(args)
    progress, done = progress_of(args)
    opts = dict(
        seed=args.seed,
        pop=args.pop,
        generations=args.generations,
        method=args.method,
        bounds=bounds,
        limits=args.limits,
        **robot_kw(rob),
    )
    with c.executor(args) as ex:
        try:
            res = optimize(task, executor=ex, progress=progress, **opts)
        finally:
            done()
        scale, at_scale = None, None
        if not res.feasible and is_circle(task):
            if not args.quiet:
                c.say(
                    args,
                    "the search found no design that follows this circle; bisecting its orientation scale "
                    "for the largest one at which it finds a certified design ...",
                )
            make = circle_at(task, c.shift_z(args))
            steps: list[dict] = []
            scale, at_scale = max_orientation_scale(
                make, executor=ex, hi=task.path.orientation_scale, progress=steps.append, **opts
            )
            res.max_orientation_scale = scale
            # What the bisection found replaces the guess about the budget.
            if scale is None:
                found = "; bisecting the orientation scale, the search finds no design at any scale, 0 included"
            elif scale >= task.path.orientation_scale:  # the bisection's own search at this scale found one
                found = f"; a second search at this scale certified a design, so one exists: {MAY_FIND.lower()}"
            else:  # the bisection's upper end: the least scale above the answer it searched and found nothing at
                upper = min(
                    h["orientation_scale"] for h in steps if not h["certified"] and h["orientation_scale"] > scale
                )
                found = (
                    f"; bisecting the orientation scale to 0.001, the search certifies a design at {scale:.3f} "
                    f"and none at {upper:g}"
                )
            res.message = res.message.replace(f". {MAY_FIND}", "") + found
    payload = res.as_dict()
    payload["task"] = describe(args, task)
    if not res.feasible and is_circle(task):
        payload["max_orientation_scale"] = scale
        payload["max_orientation_scale_design"] = None if scale is None else _scale_design(rob, at_scale)
        if scale is None:
            payload["max_orientation_scale_null_reason"] = "the search found no design even at orientation scale 0"
            payload["max_orientation_scale_design_null_reason"] = payload["max_orientation_scale_null_reason"]
    lines = [
        variables_text(rob, res.x),
        f"objective {size_text(rob)} = {res.objective:.5f} m",
        f"certified: {str(res.certified).lower()} ({res.message})",
        f"{res.evaluations} evaluations, {res.generations} generations, {res.seconds:.1f} s ({res.method})",
    ]
    if res.report is not None:
        lines += report_lines(res.report, rob)
    if "max_orientation_scale" in payload:
        k = payload["max_orientation_scale"]
        at = payload.get("max_orientation_scale_design")
        lines.append(
            "the search found no design at any orientation scale, 0 included"
            if k is None or at is None
            else f"largest orientation scale at which the search found a certified design: {k:.3f} "
            f"(--orientation-scale {k:.3f}); certified there: "
            + variables_text(rob, [at[v.name] for v in rob.variables])
        )
    if args.out is not None and res.geometry is not None:  # an uncertified design goes beside --out
        if (failed := c.write_out(args, res.save, res.certified, payload, lines, "design_file")) is not None:
            return failed
    c.emit(args, payload, "\n".join(lines))
    if not res.certified:
        c.say(args, res.message if not res.feasible else f"{res.message}: the design is not certified")
        return c.CANNOT
    return c.OK


def _scale_design(rob, res) -> dict:
    """The design the orientation-scale bisection certified at its answer, with its certificate there."""
    return {
        **{v.name: float(x) for v, x in zip(rob.variables, res.x)},
        "objective": float(res.objective),
        "certificate": res.report.as_dict(),
    }
