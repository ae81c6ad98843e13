"""rprs optimize: size r, l and d_max for a workspace, a path, a trajectory or a list of poses."""

from __future__ import annotations

import argparse

from . import _common as c

PATH_RESERVE = 0.01  # m: about the worst tracking error of CTC on SPEC's paths, on a certified design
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
        help="size r, l and d_max for a workspace, a path, a trajectory file or poses (GA, certified)",
        description="Minimise r + l + d_max so that every pose of the task meets every reach "
        "limit, the singularity margin included. A DEAP genetic algorithm (or scipy's "
        "differential evolution) scans a growing set of poses; the answer is "
        "certified over the whole task (exactly over a box, densely and refined "
        "along a path). With --objectives, NSGA-II gives a certified Pareto front. "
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
        help="generations (default 300 = 100 x 3 variables for the GA, 120 for NSGA-II); a certification "
        "round that finds poses broken between the scanned ones adds a stall's worth",
    )
    p.add_argument(
        "--method",
        choices=["ga", "de"],
        default="ga",
        help="ga: DEAP genetic algorithm; de: scipy differential evolution (the baseline)",
    )
    p.add_argument("--r-bound", type=c.positive, default=0.4, help="upper bound on r, m (eq. 32: 0.4)")
    p.add_argument("--l-bound", type=c.positive, default=0.8, help="upper bound on l, m (eq. 32: 0.8)")
    p.add_argument("--d-max-bound", type=c.positive, default=1.0, help="upper bound on d_max, m (eq. 32: 1)")
    p.add_argument(
        "--stroke-reserve",
        type=c.non_negative,
        metavar="M",
        help="travel kept free at each end of the stroke for the controller's tracking error, m "
        f"(default {PATH_RESERVE:g} for a path or a trajectory, which a controller will follow; 0, SPEC's "
        "limit, for a workspace or an untimed pose list)",
    )
    p.add_argument("--workers", type=c.count, help="processes evaluating the population (default: this process)")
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
        args.generations = 120 if args.objectives else 300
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


def run(args) -> int:
    import numpy as np

    from rprs.design.sizing import EQ32
    from rprs.design.task import BoxTask, PoseTask

    _check(args)
    orientations = _orientation_set(args)
    task = c.task(args, orientations, timed_poses=TIMED_POSES)
    torque_or_force = {"torque", "force"} & {n.strip() for n in (args.objectives or "").split(",")}
    if isinstance(task, PoseTask) and (args.max_torque or args.max_force or torque_or_force):
        raise c.UsageError(
            "--max-torque, --max-force and the torque and force objectives need a task in time (--path or "
            "--trajectory FILE): a pose file without a time column T is sized at its poses, with no motion "
            "between them"
        )
    bounds = EQ32.copy()
    bounds[:, 1] = [args.r_bound, args.l_bound, args.d_max_bound]
    if np.any(bounds[:, 1] <= bounds[:, 0]):
        raise c.UsageError(
            f"each upper bound must exceed eq. 32's lower one (r > {EQ32[0, 0]:g} m, l > {EQ32[1, 0]:g} m)"
        )
    from rprs.design.sizing import _check_bounds
    from rprs.dynamics.params import ReachLimits

    c.usage(_check_bounds, bounds)
    timed = not isinstance(task, (BoxTask, PoseTask))  # a path or a trajectory: a controller will follow it
    reserve = args.stroke_reserve if args.stroke_reserve is not None else (PATH_RESERVE if timed else 0.0)
    args.limits = c.usage(ReachLimits, stroke_reserve=reserve)
    if args.objectives or args.max_torque or args.max_force:
        from .pareto import run as run_pareto

        return run_pareto(args, task, bounds)
    if args.out is not None:
        c.check_out_file(args.out)
    return _single(args, task, bounds)


def _progress(args):
    def fmt(h):
        share = "" if h.get("feasible_share") is None else f", feasible {100 * h['feasible_share']:3.0f} %"
        return (
            f"  generation {h['generation']:4d}: best r + l + d_max = {h['best_objective']:.5f} m, "
            f"violation {h['best_violation']:.3g}{share}"
        )

    return c.progress_printer(args, fmt)


def _single(args, task, bounds) -> int:
    from rprs.design.sizing import MAY_FIND, max_orientation_scale, optimize

    from .kinematics import report_lines

    progress, done = _progress(args)
    opts = dict(
        seed=args.seed,
        pop=args.pop,
        generations=args.generations,
        method=args.method,
        bounds=bounds,
        limits=args.limits,
    )
    with c.executor(args) as ex:
        try:
            res = optimize(task, executor=ex, progress=progress, **opts)
        finally:
            done()
        scale, at_scale = None, None
        if not res.feasible and _is_circle(task):
            if not args.quiet:
                c.say(
                    args,
                    "the search found no design that follows this circle; bisecting its orientation scale "
                    "for the largest one at which it finds a certified design ...",
                )
            make = _circle_at(task)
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
    payload["task"] = _describe(args, task)
    if not res.feasible and _is_circle(task):
        payload["max_orientation_scale"] = scale
        payload["max_orientation_scale_design"] = None if scale is None else _scale_design(at_scale)
        if scale is None:
            payload["max_orientation_scale_null_reason"] = "the search found no design even at orientation scale 0"
            payload["max_orientation_scale_design_null_reason"] = payload["max_orientation_scale_null_reason"]
    lines = [
        f"r = {res.x[0]:.5f} m, l = {res.x[1]:.5f} m, d_max = {res.x[2]:.5f} m",
        f"objective r + l + d_max = {res.objective:.5f} m",
        f"certified: {str(res.certified).lower()} ({res.message})",
        f"{res.evaluations} evaluations, {res.generations} generations, {res.seconds:.1f} s ({res.method})",
    ]
    if res.report is not None:
        lines += report_lines(res.report)
    if "max_orientation_scale" in payload:
        k = payload["max_orientation_scale"]
        at = payload.get("max_orientation_scale_design")
        lines.append(
            "the search found no design at any orientation scale, 0 included"
            if k is None or at is None
            else f"largest orientation scale at which the search found a certified design: {k:.3f} "
            f"(--orientation-scale {k:.3f}); certified there: r = {at['r']:.5f} m, l = {at['l']:.5f} m, "
            f"d_max = {at['d_max']:.5f} m"
        )
    if args.out is not None and res.geometry is not None:  # an uncertified design goes beside --out
        if (failed := c.write_out(args, res.save, res.certified, payload, lines, "design_file")) is not None:
            return failed
    c.emit(args, payload, "\n".join(lines))
    if not res.certified:
        c.say(args, res.message if not res.feasible else f"{res.message}: the design is not certified")
        return c.CANNOT
    return c.OK


def _scale_design(res) -> dict:
    """The design the orientation-scale bisection certified at its answer, with its certificate there."""
    return {
        "r": float(res.x[0]),
        "l": float(res.x[1]),
        "d_max": float(res.x[2]),
        "objective": float(res.objective),
        "certificate": res.report.as_dict(),
    }


def _is_circle(task) -> bool:
    return getattr(getattr(task, "path", None), "name", None) == "circle"


def _circle_at(task):
    from rprs.design.task import PathTask
    from rprs.dynamics.paths import Circle

    p = task.path

    def make(k):
        return PathTask(Circle(p.omega, k, p.duration), task.sample_period)

    return make


def _describe(args, task) -> dict:
    from rprs.design.task import PoseTask

    if isinstance(task, PoseTask):
        return {"kind": "poses", "file": args.poses, "poses": len(task.poses)}
    return task.describe()
