"""What every command shares: argument types, design and task flags, output, and exit codes.

Exit codes: 0 success; 1 the robot cannot do the job (an unreachable pose, an
infeasible task, a run stopped by the guard); 2 bad arguments; 3 an internal error
(one line; ``--debug`` shows the traceback); 130 interrupted (Ctrl-C or SIGTERM).
"""

from __future__ import annotations

import argparse
import math
import re
import sys

OK, CANNOT, USAGE, INTERNAL, INTERRUPTED = 0, 1, 2, 3, 130
DEG = math.pi / 180


class UsageError(Exception):
    """Bad input: exit 2 with one line that says what to change."""


class Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)  # --js is not --json: a flag is spelt out, or refused
        super().__init__(*args, **kwargs)

    def error(self, message):
        raise UsageError(f"{message} (see {self.prog} --help)")


_LITERAL = re.compile(r"``(.+?)``")


def plain(text):
    """Text as a terminal shows it: reST's ``literal`` (the docstrings' markup) as plain literal."""
    return _LITERAL.sub(r"\1", text) if isinstance(text, str) else text


def plain_help(parser: argparse.ArgumentParser) -> None:
    """Every help text of ``parser`` and of its subcommands (descriptions, epilogs, arguments) through ``plain``:
    the top-level description is the package's docstring, written for the API reference."""
    seen: set[int] = set()

    def walk(p) -> None:
        if id(p) in seen:
            return
        seen.add(id(p))
        p.description, p.epilog = plain(p.description), plain(p.epilog)
        for action in p._actions:
            action.help = plain(action.help)
            if isinstance(action, argparse._SubParsersAction):
                for choice in action._choices_actions:
                    choice.help = plain(choice.help)
                for sub in action.choices.values():
                    walk(sub)

    walk(parser)


def protect_negative_numbers(argv: list[str]) -> list[str]:
    """Let every number Python's float() reads be a value, -5e-2 included (argparse would take it for a flag).

    A leading space keeps argparse from seeing an option; float() ignores it.
    """
    out = []
    for a in argv:
        if a.startswith("-") and not a.startswith("--") and len(a) > 1:
            try:
                float(a)
            except ValueError:
                pass
            else:
                a = " " + a
        out.append(a)
    return out


def finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text.strip()!r} is not a finite number")
    return value


def positive(text: str) -> float:
    v = finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text.strip()!r} must be positive")
    return v


def non_negative(text: str) -> float:
    v = finite(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text.strip()!r} must not be negative")
    return v


def payload(text: str) -> float:
    """A point mass at P, kg, within the model's bound (rprs.dynamics.params.MAX_PAYLOAD)."""
    from rprs.dynamics.params import MAX_PAYLOAD

    v = non_negative(text)
    if v > MAX_PAYLOAD:
        raise argparse.ArgumentTypeError(f"{text.strip()!r} kg is beyond the largest payload, {MAX_PAYLOAD:g} kg")
    return v


def estimate_scale(text: str) -> float:
    """The controller's masses and inertias over the truth, within (0, MAX_ESTIMATE_SCALE]."""
    from rprs.dynamics.params import MAX_ESTIMATE_SCALE

    v = positive(text)
    if v > MAX_ESTIMATE_SCALE:
        raise argparse.ArgumentTypeError(
            f"{text.strip()!r} is beyond the largest estimate scale, {MAX_ESTIMATE_SCALE:g}"
        )
    return v


def count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text.strip()!r} is not a whole number") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text.strip()!r} must be at least 1")
    return v


def seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed {text.strip()!r} is not a whole number") from None
    if not 0 <= v <= 2**32 - 1:
        raise argparse.ArgumentTypeError(f"--seed {v} is outside [0, {2**32 - 1}]")
    return v


def scheduler(text: str) -> str:
    """--scheduler: tcp://HOST:PORT or local:N, checked when the arguments are read."""
    from rprs.util.parallel import parse_scheduler

    try:
        parse_scheduler(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix(f"--scheduler {text!r}: ")) from None
    return text.strip()


def add_scheduler(p, what: str = "evaluate") -> None:
    p.add_argument(
        "--scheduler",
        type=scheduler,
        metavar="ADDRESS",
        help=f"{what} on Dask: tcp://HOST:PORT (a running scheduler) or local:N (a local cluster of N "
        "worker processes, started for the run and closed after)",
    )


def executor(args, workers: int | None = None):
    """The executor of --scheduler / --workers (a context manager; see rprs.util.parallel.open_executor);
    ``workers`` processes when neither is given (None: this process)."""
    from rprs.util.parallel import open_executor

    given = getattr(args, "workers", None)
    scheduler = getattr(args, "scheduler", None)
    return open_executor(scheduler, given if given is not None or scheduler is not None else workers)


def fail(args, payload: dict, message: str, reasons: dict | None = None) -> int:
    """The robot cannot do the job: the JSON (with --json) and one line on stderr; exit 1."""
    if getattr(args, "json", False):
        emit(args, {"ok": False, "error": message, **payload}, "", reasons)
    say(args, message)
    return CANNOT


def usage(fn, *args, **kwargs):
    """Call fn, turning the ValueError of a bad argument into a UsageError (exit 2)."""
    try:
        return fn(*args, **kwargs)
    except ValueError as e:
        raise UsageError(str(e)) from None


# ----------------------------------------------------------------------------- robots


def add_robot(p: argparse.ArgumentParser) -> None:
    """--robot NAME, its choices the robots there are (``rprs.dynamics.robot.robots()``)."""
    from rprs.dynamics.robot import DEFAULT, robots

    found = robots()
    shown = "; ".join(f"{name}: the {r.title}" for name, r in found.items())
    p.add_argument(
        "--robot",
        choices=list(found),
        metavar="NAME",
        help=f"the robot ({shown}; default {DEFAULT}); a design file and a named design name their own, "
        "and a --robot that contradicts them is refused",
    )


def get_robot(name: str):
    """The robot of that name (``rprs.dynamics.robot.get``)."""
    from rprs.dynamics.robot import get

    return get(name)


def robot(args):
    """The Robot of the command: its design's (a design file or a named design), else --robot, else the default."""
    return design(args).robot


def default_design(rob) -> str:
    """The named design a command takes when --design is not given: the robot's ``default_design``, else its
    first named design."""
    name = rob.default_design or None
    if name is None:
        if not rob.designs:
            raise UsageError(f"the {rob.title} has no named design; give --design FILE")
        name = next(iter(rob.designs))
    return name


# ----------------------------------------------------------------------------- designs


class Design:
    """What --design (and --robot) name: the robot, and a named design or a design file (one of the two)."""

    def __init__(self, robot, name: str | None = None, file=None, given: str | None = None):
        self.robot, self.name, self.file, self.given = robot, name, file, given

    @property
    def label(self) -> str:
        """How reports name it: the design's name or the file as given."""
        if self.file is not None:
            return str(self.given)
        assert self.name is not None, "a command without --design has no design to name"
        return self.name


def variable_flags() -> dict[str, tuple]:
    """--NAME for each design variable of every robot: flag -> (the Variable, the robots that have it)."""
    from rprs.dynamics.robot import robots

    out: dict[str, tuple] = {}
    for rob in robots().values():
        for v in rob.variables:
            flag = "--" + v.name.replace("_", "-")
            out[flag] = (out[flag][0], out[flag][1] + [rob]) if flag in out else (v, [rob])
    return out


def _dest(v) -> str:
    return f"set_{v.name}"


def add_design(p: argparse.ArgumentParser) -> None:
    from rprs.dynamics.robot import robots

    g = p.add_argument_group("design (default: the robot's own, paper-W3 for the 3-RPRS)")
    named = "; ".join(f"{r.title}: {', '.join(r.designs)}" for r in robots().values() if r.designs)
    g.add_argument(
        "--design",
        metavar="NAME|FILE",
        help=f"a named design ({named}; for the 3-RPRS paper-W1, paper-W2, paper-W3 are Table 1's and vp is "
        "paper-W3 with r = 0.12 m, singularity-free on the validation paths), or a design file written by "
        "'rprs optimize --out FILE', which names its robot",
    )
    for flag, (v, owners) in variable_flags().items():
        kind = positive if v.low > 0 else non_negative
        g.add_argument(
            flag,
            dest=_dest(v),
            type=kind,
            metavar="M" if v.unit == "m" else "X",
            help=f"{v.doc or v.name}, {v.unit} ({', '.join(r.title for r in owners)}; overrides the design's)",
        )


def design(args) -> Design:
    """The Design of --design and --robot (read once per command; a design file's problems are exit 2)."""
    cached = getattr(args, "resolved_design", None)
    if cached is not None:
        return cached
    from rprs.dynamics.robot import get, robots

    asked = None if getattr(args, "robot", None) is None else get(args.robot)
    given = getattr(args, "design", None)
    if given is None:
        rob = asked or get()
        found = Design(rob, default_design(rob)) if hasattr(args, "design") else Design(rob)
    else:
        owners = [r for r in robots().values() if given in r.designs]
        if asked is not None and owners and asked not in owners:
            other = owners[0]
            raise UsageError(
                f"--design {given} is a design of the {other.title} (--robot {other.name}), not of the "
                f"{asked.title} that --robot {asked.name} asks for; the {asked.title}'s are "
                f"{', '.join(asked.designs) or 'none'}"
            )
        if owners:
            rob = asked or (get() if get() in owners else owners[0])
            if asked is None and len(owners) > 1 and get() not in owners:
                raise UsageError(
                    f"--design {given} names a design of {' and '.join(r.name for r in owners)}: add --robot"
                )
            found = Design(rob, given, given=given)
        else:
            f = _load(given, asked or get())
            if asked is not None and f.robot is not asked:
                raise UsageError(
                    f"--robot {asked.name} contradicts the design file {given}, which is a {f.robot.title} design "
                    f"(robot {f.robot.name!r}); drop --robot, or give a design of the {asked.title}"
                )
            found = Design(f.robot, None, f, given)
    args.resolved_design = found
    return found


def _load(given: str, rob):
    from rprs.dynamics.designfile import DesignFile, DesignFileError

    try:
        return DesignFile.load(given)
    except DesignFileError as e:
        if given.endswith(".json") or "/" in given:
            raise UsageError(str(e)) from None
        raise UsageError(
            f"--design {given!r}: neither a named design of the {rob.title} ({', '.join(rob.designs)}) nor a "
            f"readable design file ({e})"
        ) from None


def design_file(args):
    """The DesignFile behind --design, or None for a named design."""
    return design(args).file


def design_label(args) -> str:
    """The design as reports name it: its name or its file, with the variables --NAME changed."""
    d = design(args)
    changed = [f"{v.name} = {x:g} {v.unit}" for v, x in _changes(args, d.robot)]
    return d.label + (f" with {', '.join(changed)}" if changed else "")


def _changes(args, rob) -> list:
    """(Variable, value) of each --NAME given, each a variable of ``rob`` (else a UsageError saying whose it is)."""
    out = []
    mine = {v.name for v in rob.variables}
    for flag, (v, owners) in variable_flags().items():
        x = getattr(args, _dest(v), None)
        if x is None:
            continue
        if v.name not in mine:
            theirs = ", ".join(f"--robot {r.name}" for r in owners)
            flags = ", ".join("--" + w.name.replace("_", "-") for w in rob.variables)
            raise UsageError(
                f"{flag} is a design variable of the {' and '.join(r.title for r in owners)} ({theirs}); "
                f"this design is the {rob.title}'s, whose variables are {flags}"
            )
        out.append((next(w for w in rob.variables if w.name == v.name), x))
    return out


def geometry(args):
    """The geometry of --design with the design variables --NAME (--r, --l, --d-max; --R-b, ...) applied."""
    import dataclasses

    d = design(args)
    geom = d.robot.designs[d.name] if d.file is None else d.file.geometry
    changes = {v.name: x for v, x in _changes(args, d.robot)}
    if not changes:
        return geom
    replace = getattr(geom, "replace", None) or (lambda **kw: dataclasses.replace(geom, **kw))
    return usage(replace, **changes)


def limits(args):
    """The reach limits of the design file, else the robot's defaults (SPEC's)."""
    d = design(args)
    return d.robot.limits() if d.file is None else d.file.limits


# Units of reach limits in reports, by name; angles (rad) are shown in deg.
LIMIT_FIELD_UNITS = {"s_min": "", "buildable_gap": "m", "clearance": "m", "rho_min": "m", "stroke_reserve": "m"}


def _limit_shown(name: str, v: float) -> str:
    unit = LIMIT_FIELD_UNITS.get(name)
    if unit is None:  # the others are angles: phi_min, phi_max, ujoint_max, sjoint_max
        return f"{math.degrees(v):.6g} deg"
    return f"{v:.6g} {unit}".rstrip()


def limits_line(lim) -> str | None:
    """One line naming the reach limits that are not SPEC's defaults, each beside its default; None if all are."""
    changed = lim.changed()
    if not changed:
        return None
    default = type(lim)()
    parts = [f"{k} = {_limit_shown(k, v)} (default {_limit_shown(k, getattr(default, k))})" for k, v in changed.items()]
    return "reach limits, not the defaults: " + ", ".join(parts)


def inertia(args):
    """The inertias of --design (the robot's defaults, Table 2 for the 3-RPRS, for a named design); with
    --estimate-scale, its belief is checked too."""
    d = design(args)
    ine = d.robot.inertia() if d.file is None or d.file.inertia is None else d.file.inertia
    k = getattr(args, "estimate_scale", None)
    if k is not None:
        try:
            ine.scaled(k)
        except ValueError as e:  # a body near its bound, scaled past it
            raise UsageError(f"--estimate-scale {k:g}: {e}") from None
    return ine


def payload_kg(args) -> float:
    """The payload at P, kg: --payload where given, else the design file's inertia.payload (0 for a named design)."""
    return inertia(args).payload if args.payload is None else args.payload


PAYLOAD_HELP = "point mass at P, kg (default: the design file's inertia.payload, else 0; this flag overrides it)"


# ----------------------------------------------------------------------------- tasks


TRAJECTORY_HELP = (
    "a trajectory file (CSV, or .parquet): a header naming t and X Y Z ALPHA BETA GAMMA (s, m, deg), "
    "optionally velocities dX..dGAMMA and accelerations ddX..ddGAMMA; followed through a C2 interpolant, "
    "at rest at both ends (see docs/cli.md)"
)


def add_path(p, required: bool = False, multiple: bool = False) -> None:
    w = p.add_mutually_exclusive_group(required=required)
    w.add_argument("--trajectory", metavar="FILE", help=TRAJECTORY_HELP)
    w.add_argument(
        "--path",
        choices=["circle", "polygon"],
        action="append" if multiple else "store",
        help="SPEC's paths: the circle of eq. 33 (100 s) or the polygon of eqs. 34-37 (120 s)"
        + ("; give it twice for a design that follows both" if multiple else ""),
    )
    p.add_argument("--omega", type=positive, help="circle frequency, rad/s as in eq. 33 (default 0.1)")
    p.add_argument(
        "--orientation-scale",
        type=non_negative,
        help="multiply the circle's orientation amplitudes (default 1; SPEC uses 0.2 on vp)",
    )
    add_shift(p)


def default_shift_z(rob) -> float:
    """m in z that SPEC's paths are raised by for this robot (its ``path_shift_z``)."""
    return float(rob.path_shift_z)


def add_shift(p) -> None:
    from rprs.dynamics.robot import robots

    shown = ", ".join(f"{name} {default_shift_z(r):g} m" for name, r in robots().items())
    p.add_argument(
        "--shift-z",
        type=finite,
        metavar="M",
        help=f"raise SPEC's circle and polygon by this much in z, m (default the robot's: {shown}; SPEC "
        "section 10 sets the 6-UPS's paths 0.30 m above section 6's); trajectory files are taken as they are",
    )


def shift_z(args) -> float:
    """The z shift of --path: --shift-z, else the robot's; a --shift-z without --path is refused."""
    given = getattr(args, "shift_z", None)
    if given is None:
        return default_shift_z(robot(args))
    if not getattr(args, "path", None):
        raise UsageError(
            "--shift-z moves SPEC's circle and polygon; use it with --path (a trajectory file is taken as it is)"
        )
    return given


def circle_options(args) -> None:
    """--omega and --orientation-scale shape the circle only: reject them anywhere else."""
    paths = args.path if isinstance(args.path, list) else [args.path]
    if "circle" not in paths and (args.omega is not None or args.orientation_scale is not None):
        flag = "--omega" if args.omega is not None else "--orientation-scale"
        where = "on the polygon" if "polygon" in paths else "on a trajectory file" if trajectory_file(args) else ""
        raise UsageError(f"{flag} shapes the circle only; it has no effect {where or 'without --path circle'}")


def trajectory_file(args) -> str | None:
    """The file of --trajectory, or None."""
    return getattr(args, "trajectory", None)


def read_trajectory(path, flag: str = "--trajectory"):
    """The Trajectory of a file (rprs.dynamics.trajectory), or a UsageError naming the flag, row and column."""
    from rprs.dynamics.trajectory import read_trajectory as read

    return read_file(read, flag, path)


def read_file(read, flag: str, path):
    """``read(path)``, with what is wrong with the file (missing, unreadable, a bad row) as a UsageError naming
    ``flag``; the reader's ValueError names the file, the row and the column."""
    try:
        return read(path)
    except FileNotFoundError:
        raise UsageError(f"{flag} {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"{flag} {path}: cannot read it ({e})") from None
    except ValueError as e:
        raise UsageError(f"{flag} {e}") from None


def reference_path(args, duration=None):
    """The path a command follows: --trajectory FILE, else the --path named (with --omega, --orientation-scale)."""
    circle_options(args)
    shift_z(args)  # a --shift-z without --path is refused
    if trajectory_file(args) is not None:
        return read_trajectory(args.trajectory)
    return make_path(args.path, args, duration)


def make_path(name: str, args, duration=None):
    """SPEC's path of that name (with --omega, --orientation-scale), raised by the robot's z shift (--shift-z)."""
    from rprs.dynamics.paths import shifted
    from rprs.dynamics.trajectory import path_named as path

    omega = getattr(args, "omega", None)
    scale = getattr(args, "orientation_scale", None)
    made = usage(path, name, 0.1 if omega is None else omega, 1.0 if scale is None else scale, duration)
    return usage(shifted, made, shift_z(args))


def add_task(p, what: str) -> None:
    w = p.add_mutually_exclusive_group(required=True)
    w.add_argument(
        "--workspace",
        choices=workspace_names(),
        metavar="NAME",
        help="a named workspace of the robot ("
        + "; ".join(f"{r.title}: {', '.join(r.workspaces)}" for r in all_robots() if r.workspaces)
        + "; W1-W3 are Table 1's, S1 is SPEC section 10's box, held at its orientations)",
    )
    w.add_argument(
        "--box",
        nargs=6,
        type=finite,
        metavar=("XMIN", "XMAX", "YMIN", "YMAX", "ZMIN", "ZMAX"),
        help="a box of platform positions, m",
    )
    w.add_argument(
        "--path",
        choices=["circle", "polygon"],
        action="append",
        help=f"{what} along SPEC's circle (eq. 33) or polygon (eqs. 34-37), continuously; give it twice for both",
    )
    w.add_argument("--trajectory", metavar="FILE", help=f"{what} along " + TRAJECTORY_HELP)
    w.add_argument(
        "--poses",
        metavar="FILE",
        help="a CSV of full poses, X Y Z in m and ALPHA BETA GAMMA in deg, one row per pose, the columns "
        "named in a header row (any order); a file with a time column T is a trajectory (as --trajectory)",
    )
    p.add_argument("--omega", type=positive, help="circle frequency, rad/s as in eq. 33 (default 0.1)")
    p.add_argument(
        "--orientation-scale", type=non_negative, help="multiply the circle's orientation amplitudes (default 1)"
    )
    add_shift(p)


def all_robots() -> list:
    """Every robot of the registry (``rprs.dynamics.robot.robots()``), in its order."""
    from rprs.dynamics.robot import robots

    return list(robots().values())


def workspace_names() -> list[str]:
    """Every robot's named workspaces, for --workspace's choices (each command checks that it is its robot's)."""
    return list(dict.fromkeys(name for r in all_robots() for name in r.workspaces))


def read_poses(path):
    from rprs.dynamics.paths import read_poses as read

    return read_file(read, "--poses", path)


def box(args):
    """The Box of --box, or the robot's workspace --workspace (a UsageError naming whose it is otherwise)."""
    from rprs.dynamics.params import Box

    if args.box is not None:
        return usage(lambda: Box(*args.box))
    rob = robot(args)
    if args.workspace not in rob.workspaces:
        owners = [r for r in all_robots() if args.workspace in r.workspaces]
        whose = f" is the {owners[0].title}'s (--robot {owners[0].name})" if owners else " is not a named workspace"
        raise UsageError(
            f"--workspace {args.workspace}{whose}; the {rob.title}'s are {', '.join(rob.workspaces) or 'none'}"
        )
    return rob.workspaces[args.workspace]


def task(args, orientations=None, timed_poses: str | None = None):
    """The task of --workspace/--box (with orientations), --path (once or twice), --trajectory or --poses.

    ``timed_poses``: when given, a pose file with a time column T is refused with this message
    (a UsageError), for a command that would otherwise size it as a list of still poses.
    """
    from rprs.design.task import BoxTask, PathTask, PoseTask, UnionTask

    shift_z(args)  # a --shift-z without --path is refused
    if args.path:
        circle_options(args)
        if len(set(args.path)) != len(args.path):
            raise UsageError("--path: each path once")
        tasks = [usage(PathTask, make_path(name, args)) for name in args.path]  # too many samples: exit 2
        return tasks[0] if len(tasks) == 1 else UnionTask(tuple(tasks))
    if args.omega is not None or args.orientation_scale is not None:
        if trajectory_file(args) is not None:
            raise UsageError("--omega and --orientation-scale shape the circle; they have no effect on a trajectory")
        raise UsageError("--omega and --orientation-scale shape the circle; use them with --path circle")
    if trajectory_file(args) is not None:
        traj = read_trajectory(args.trajectory)
        try:
            return PathTask(traj)
        except ValueError as e:  # a task that needs more samples than a certificate takes
            raise UsageError(f"--trajectory {args.trajectory}: {e}") from None
    if args.poses is not None:
        poses = read_poses(args.poses)
        if poses.shape[1] == 7 and timed_poses is not None:
            raise UsageError(f"--poses {args.poses}: {timed_poses}")
        return PoseTask(poses[:, -6:], name=str(args.poses))
    held = workspace_orientations(args)
    if held is not None:
        if orientations is not None:
            raise UsageError(
                f"--workspace {args.workspace} is held at its own orientations ({held_text(args)}); give a --box "
                "to hold other ones"
            )
        orientations = held
    return BoxTask(box(args), orientations)


def workspace_orientations(args):
    """The orientations a named workspace is held at, rows of [alpha, beta, gamma] (rad), or None (level only)."""
    if getattr(args, "workspace", None) is None:
        return None
    return robot(args).workspace_orientations(args.workspace)


def held_text(args) -> str:
    held = workspace_orientations(args)
    names = ("alpha", "beta", "gamma")
    return ", ".join(f"{n} within +-{math.degrees(float(abs(held[:, k]).max())):g} deg" for k, n in enumerate(names))


# ----------------------------------------------------------------------------- output


# Whether this command has printed its JSON object (so that a late failure adds no second one).
# With --json, "object" is the command's JSON object (strict), kept until the command ends: main prints it
# then, so that a failure after the command built it (a full disk at the last write, an interrupt) still
# comes out as one, with "ok": false and the error. "said" is the last line the command wrote on stderr.
PRINTED: dict = {"json": False, "object": None, "said": None}


def emit(args, payload: dict, text: str, reasons: dict | None = None) -> None:
    """The payload as strict JSON with --json (printed by main when the command ends), else print the text."""
    if getattr(args, "json", False):
        from rprs.util.jsonout import strict

        PRINTED["object"] = strict(payload, reasons)
        PRINTED["json"] = True
    else:
        print(text)


def say(args, message: str) -> None:
    """One line on stderr, prefixed by the command."""
    line = f"rprs {args.command}: {message}"
    print(line, file=sys.stderr)
    PRINTED["said"] = line


def write_out(args, save, succeeded: bool, payload: dict, lines: list, key: str) -> int | None:
    """Write --out by ``save(path)`` under the one rule of every command, and say where it went.

    A result that succeeded goes to --out ("wrote ..." in ``lines``, the path as ``payload[key]``). One
    that did not (a design that is not certified) never replaces what is at --out: it goes beside it,
    under ``rprs.util.files.incomplete_name``, as ``payload["incomplete_" + key]``, and stderr says so.
    When the write fails (a full disk), the payload comes out with "ok": false and the error, and the
    exit code (3) is returned; else None.
    """
    from rprs.util.files import incomplete_name

    target = args.out if succeeded else incomplete_name(args.out)
    try:
        save(target)
    except OSError as e:
        error = f"could not write {target}: {e.strerror or e}"
        emit(args, {"ok": False, "error": error, **payload}, "\n".join(lines))
        say(args, error)
        return INTERNAL
    if succeeded:
        payload[key] = str(target)
        lines.append(f"wrote {target}")
    else:
        payload[key] = None
        payload[f"{key}_null_reason"] = (
            f"the run did not succeed, so it replaced no earlier result; see incomplete_{key}"
        )
        payload[f"incomplete_{key}"] = str(target)
        say(args, f"{args.out} was not replaced: what the run has is in {target}")
    return None


def fmt_deg(x) -> str:
    import numpy as np

    return " ".join(f"{math.degrees(v):9.4f}" for v in np.atleast_1d(x))


def fmt_len(x) -> str:
    import numpy as np

    return " ".join(f"{v:9.6f}" for v in np.atleast_1d(x))


def pose_si(values):
    """X Y Z in m and three angles in deg -> SI pose."""
    import numpy as np

    v = np.asarray(values, dtype=float)
    return np.r_[v[:3], v[3:] * DEG]


def check_out_dir(path) -> None:
    from rprs.util.files import check_writable_dir

    usage(check_writable_dir, path)


def check_out_file(path) -> None:
    from rprs.util.files import check_writable_file

    usage(check_writable_file, path)


def progress_printer(args, fmt):
    """A progress callback printing one line every so often (a live line on a terminal)."""
    tty = sys.stderr.isatty()
    state = {"n": 0}

    def progress(h):
        state["n"] += 1
        if getattr(args, "quiet", False) or not (tty or state["n"] % 25 == 1):
            return
        line = fmt(h)
        print(f"\r{line}   " if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)

    def done():
        if tty and not getattr(args, "quiet", False) and state["n"]:
            print(file=sys.stderr)

    return progress, done
