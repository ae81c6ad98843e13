"""rprs ik, fk and reach: poses, joints and the reach of workspaces and tasks."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from . import _common as c

if TYPE_CHECKING:
    from rprs.dynamics.fk_track import FKTrack


def add(sub) -> None:
    p = sub.add_parser(
        "ik",
        help="inverse kinematics of a pose, with the margin to every reach limit",
        description="Joints q of a pose (the 3-RPRS's [th1 th2 th3 d1 d2 d3], the 6-UPS's leg lengths "
        "[L1 ... L6]), and its reach margins. Exits 1 when the pose breaks a limit.",
    )
    p.add_argument(
        "--pose",
        nargs=6,
        type=c.finite,
        required=True,
        metavar=("X", "Y", "Z", "ALPHA", "BETA", "GAMMA"),
        help="position in m, angles of eq. 2 (R = Rz(alpha) Ry(beta) Rx(gamma)) in deg",
    )
    c.add_design(p)
    p.set_defaults(run=ik)

    p = sub.add_parser(
        "fk",
        help="forward kinematics: the pose for given joints, and its assembly mode",
        description="Pose with IK(pose) = q. For the 3-RPRS by default the working mode: links leaning "
        "inward and above their revolute joints, platform upright, on the home side of the "
        "forward singularity (--mode, --all). For a robot without closed-form modes (the 6-UPS) "
        "Newton's method from --start (default the home pose). --joints-file follows a whole joint log.",
    )
    j = p.add_mutually_exclusive_group(required=True)
    j.add_argument(
        "--joints",
        nargs=6,
        type=c.finite,
        metavar=("Q1", "Q2", "Q3", "Q4", "Q5", "Q6"),
        help="the joints in the robot's order, revolute ones in deg, prismatic ones in m ("
        + "; ".join(f"{r.title}: {_joints_text(r)}" for r in c.all_robots())
        + ")",
    )
    j.add_argument(
        "--joints-file",
        metavar="FILE.csv",
        help="a joint log: the six joints (deg, m) as columns named in a header row (any order), one row per "
        "sample (" + "; ".join(f"{r.title}: {' '.join(joint_columns(r))}" for r in c.all_robots()) + "); followed "
        "sample by sample",
    )
    p.add_argument(
        "--start",
        nargs=6,
        type=c.finite,
        metavar=("X", "Y", "Z", "A", "B", "C"),
        help="return the admissible solution nearest this pose (m, deg)",
    )
    p.add_argument(
        "--mode",
        choices=["working", "any"],
        help="3-RPRS: which assembly modes to admit (default working; with --joints-file: where the log starts "
        "or resumes after a failed sample; the log is then followed through any mode change, and each is reported)",
    )
    p.add_argument("--all", action="store_true", help="3-RPRS: list every assembly mode")
    p.add_argument(
        "--out",
        metavar="POSES.csv",
        help="with --joints-file: write the poses here, X Y Z (m) ALPHA BETA GAMMA (deg), one row per "
        "sample; a log with a failed sample leaves POSES.csv as it was and writes POSES.incomplete.csv, "
        "empty where FK failed",
    )
    c.add_design(p)
    p.set_defaults(run=fk)

    p = sub.add_parser(
        "reach",
        help="certify that a workspace, a path or a pose list meets every reach limit",
        description="A box: the limits the robot has in closed form exactly (the 3-RPRS's elevation, "
        "clearance and stroke), and every other one (the 3-RPRS's forward-singularity margin, every "
        "limit of the 6-UPS) by a dense scan refined at its local minima. A path: dense samples "
        "(10 ms), every local minimum of every margin refined, and every crossing of the "
        "forward singularity. Exits 0 when feasible, 1 when not.",
    )
    c.add_task(p, "certify")
    p.add_argument(
        "--orientation",
        nargs=3,
        type=c.finite,
        metavar=("A", "B", "C"),
        help="constant orientation over the box, deg (default 0 0 0)",
    )
    c.add_design(p)
    p.set_defaults(run=reach)


# Per-leg quantities of a robot's pose report that ik prints, when the report has them: (attribute, label, unit).
PER_LEG = (
    ("phi", "elevation phi", "deg"),
    ("rho", "axis distance rho", "m"),
    ("ujoint", "universal-joint angle to e_z", "deg"),
    ("sjoint", "spherical-joint angle to R e_z", "deg"),
)


def _joints_text(rob) -> str:
    groups = joint_groups(rob)
    return ", ".join(f"{' '.join(rob.joints[i].name for i in idx)} ({unit})" for _, unit, idx in groups)


def joint_groups(rob) -> list[tuple[str, str, list[int]]]:
    """The joints in runs of one kind: (label, unit shown, indices), e.g. ("theta", "deg", [0, 1, 2])."""
    out: list[tuple[str, str, list[int]]] = []
    for i, j in enumerate(rob.joints):
        unit = "deg" if j.kind == "revolute" else j.unit
        label = j.name.rstrip("0123456789") or j.name
        if out and out[-1][0] == label and out[-1][1] == unit:
            out[-1][2].append(i)
        else:
            out.append((label, unit, [i]))
    return out


def joint_lines(rob, q) -> list[str]:
    """q as text, one line per run of joints of one kind (revolute in deg, prismatic in m)."""
    groups = joint_groups(rob)
    heads = [f"{label} ({unit}):" for label, unit, _ in groups]
    width = max(len(h) for h in heads)
    return [
        f"{h.ljust(width)} {(c.fmt_deg if unit == 'deg' else c.fmt_len)(q[idx])}"
        for h, (_, unit, idx) in zip(heads, groups)
    ]


def joints_si(rob, values):
    """Joints as given on the command line (revolute in deg, prismatic in m) -> SI."""
    import numpy as np

    return np.array([v * c.DEG if j.kind == "revolute" else v for v, j in zip(values, rob.joints)], dtype=float)


def joint_columns(rob) -> tuple[str, ...]:
    """The joint-log columns: each joint's column in capitals (the 3-RPRS's TH1..D3, as they were)."""
    return tuple(j.column.upper() for j in rob.joints)


def ik(args) -> int:
    from rprs.dynamics.pose import ReachError

    rob = c.robot(args)
    geom, lim = c.geometry(args), c.limits(args)
    mu = c.pose_si(args.pose)
    report = rob.check_pose(mu, geom, lim)
    payload = {
        "robot": rob.name,
        "joints": [j.name for j in rob.joints],
        "q": report.q.tolist(),
        "reachable": report.reachable,
        "defined": report.defined.tolist(),
        "margins": {k: v.tolist() for k, v in report.margins.items()},
        "s": report.s,
        "violations": [v.as_dict() for v in report.violations],
    }
    undefined = [i + 1 for i, ok in enumerate(report.defined) if not ok]
    said = [str(v) for v in report.violations if v.leg in undefined]
    why = (
        f"the IK is undefined at leg {', '.join(map(str, undefined))}" + (f": {'; '.join(said)}" if said else "")
        if undefined
        else "no finite value exists"
    )
    s_text = f"{report.s:.4f}" if math.isfinite(report.s) else "undefined"
    per_leg = [
        f"{label} ({unit}): {(c.fmt_deg if unit == 'deg' else c.fmt_len)(getattr(report, name))}"
        for name, label, unit in PER_LEG
        if hasattr(report, name)
    ]
    text = "\n".join(
        joint_lines(rob, report.q)
        + per_leg
        + [
            f"singularity measure s = {s_text} (limit {lim.s_min:g})",
            "reachable" if report.reachable else "UNREACHABLE",
        ]
    )
    c.emit(args, payload, text, reasons={"s": why, "margins": why})
    if not report.reachable:
        c.say(args, str(ReachError(report.violations)))
        return c.CANNOT
    return c.OK


def _has_modes(rob) -> bool:
    """Whether the robot's FK has closed-form assembly modes (the 3-RPRS's ``forward_kinematics``): --mode, --all
    and the mode-following joint log; other robots' FK is Newton's method from a start pose (``robot.fk``)."""
    return rob.fk_modes


def fk(args) -> int:
    rob = c.robot(args)
    geom = c.geometry(args)
    if not _has_modes(rob) and (args.all or args.mode is not None):
        flag = "--all" if args.all else "--mode"
        raise c.UsageError(
            f"{flag} chooses among the 3-RPRS's assembly modes; the {rob.title}'s FK is Newton's method from "
            "--start (default its home pose)"
        )
    mode = args.mode or "working"
    if args.joints_file is not None:
        return _fk_track(args, rob, geom, mode)
    if args.out is not None:
        raise c.UsageError("--out goes with --joints-file")
    q = joints_si(rob, args.joints)
    start = None if args.start is None else c.pose_si(args.start)
    if not _has_modes(rob):
        return _fk_newton(args, rob, geom, q, start)
    from rprs.dynamics import forward_kinematics as fkin

    if args.all and (args.start is not None or args.mode is not None):
        raise c.UsageError("--all lists every mode; --start and --mode choose one and have no effect with it")
    try:
        solutions = fkin.fk_all(q, geom) if args.all else [fkin.fk(q, geom, start=start, mode=mode)]
    except fkin.FKError as e:
        return c.fail(args, {"joints": q.tolist()}, str(e))
    if not solutions:
        return c.fail(
            args,
            {"joints": q.tolist(), "solutions": []},
            "no pose has these joints (the legs cannot close the platform)",
        )
    lines = []
    for s in solutions:
        m = s.mode
        lines.append(f"pose: P = ({c.fmt_len(s.pose[:3])}) m, angles = ({c.fmt_deg(s.pose[3:])}) deg")
        lines.append(
            f"  mode: lean {m.lean}, elevation {m.elevation}, det J sign {m.det_sign:+d}, "
            f"{'working side' if m.working_side else 'beyond the forward singularity'}, "
            f"{'upright' if m.upright else 'flipped'}{' (working mode)' if m.working else ''}"
        )
    payload: dict[str, Any]
    if args.all:
        payload = {
            "solutions": [
                {"pose": s.pose.tolist(), "mode": s.mode.as_dict(), "residual": s.residual} for s in solutions
            ]
        }
    else:
        payload = {
            "pose": solutions[0].pose.tolist(),
            "mode": solutions[0].mode.as_dict(),
            "residual": solutions[0].residual,
        }
    c.emit(args, payload, "\n".join(lines))
    return c.OK


def _fk_newton(args, rob, geom, q, start) -> int:
    """One pose by the robot's own FK (Newton from ``start``, default its home pose): exit 1 when it finds none."""
    import numpy as np

    try:
        sol = rob.fk(q, geom, start=start)
    except ValueError as e:  # the robot's FKError: lengths outside travel, a singular J, no convergence
        return c.fail(args, {"joints": q.tolist()}, str(e))
    mu = np.asarray(sol.mu, dtype=float)
    payload = {"robot": rob.name, "pose": mu.tolist(), "residual": float(sol.residual)}
    for key in ("iterations", "s"):
        if hasattr(sol, key):
            payload[key] = getattr(sol, key)
    lines = [f"pose: P = ({c.fmt_len(mu[:3])}) m, angles = ({c.fmt_deg(mu[3:])}) deg"]
    lines.append(
        f"  residual max |IK(pose) - q| = {payload['residual']:.3g}"
        + (f", {payload['iterations']} Newton steps" if "iterations" in payload else "")
        + (f", s = {payload['s']:.4f}" if "s" in payload else "")
    )
    c.emit(args, payload, "\n".join(lines))
    return c.OK


class _NewtonTrack:
    """A joint log followed by the robot's own FK, each sample from the last pose found (the first from --start)."""

    def __init__(self, rob, geom, Q, start):
        import numpy as np

        self.poses = np.full((len(Q), 6), np.nan)
        self.failed: list[int] = []
        prev = start
        for k, q in enumerate(Q):
            try:
                sol = rob.fk(q, geom, start=prev)
            except ValueError:
                self.failed.append(k)
                continue
            self.poses[k] = prev = np.asarray(sol.mu, dtype=float)
        self.s = np.full(len(Q), np.nan)
        ok = np.isfinite(self.poses).all(axis=1)
        if ok.any():
            self.s[ok] = rob.singularity_measure(self.poses[ok], geom)


def _fk_track(args, rob, geom, mode) -> int:
    import numpy as np

    from rprs.dynamics.paths import read_table

    if args.all:
        raise c.UsageError("--all goes with --joints; a joint log is followed in one mode")
    if args.out is not None:
        c.check_out_file(args.out)
    columns = joint_columns(rob)
    table = c.read_file(lambda f: read_table(f, columns), "--joints-file", args.joints_file)
    Q = np.array([joints_si(rob, row) for row in table]).reshape(-1, 6)
    start = None if args.start is None else c.pose_si(args.start)
    payload: dict[str, Any]
    track: FKTrack | _NewtonTrack
    if _has_modes(rob):
        from rprs.dynamics import forward_kinematics as fkin

        track = fkin.fk_track(Q, geom, start=start, mode=mode)
        payload = {  # arrays as they are: only --json turns them into lists (rprs.util.jsonout, in one step)
            "poses": track.poses,
            "mode_changes": track.mode_changes,
            "failed": track.failed,
            "samples": len(Q),
            "s": track.s,
            "modes": [{"sample": k, "mode": m.as_dict()} for k, m in track.modes],
            "full_searches": track.full_searches,
        }
        changes = track.mode_changes
    else:
        track = _NewtonTrack(rob, geom, Q, start)
        payload = {"robot": rob.name, "poses": track.poses, "failed": track.failed, "samples": len(Q), "s": track.s}
        changes = None
    written = None
    if args.out is not None:
        from rprs.dynamics.paths import POSE_COLUMNS, write_table
        from rprs.util.files import incomplete_name

        # A failed sample has no pose (NaN): its fields are empty. A run with one never replaces a result.
        written = incomplete_name(args.out) if track.failed else args.out
        rows = np.c_[track.poses[:, :3], np.degrees(track.poses[:, 3:])]
        rows[~np.isfinite(rows).all(axis=1)] = np.nan
        write_table(written, POSE_COLUMNS, rows)
        payload["csv"] = str(written)
    text = [
        f"{len(Q)} samples: {len(Q) - len(track.failed)} solved, {len(track.failed)} failed"
        + ("" if changes is None else f", {len(changes)} assembly-mode changes")
    ]
    if changes:
        text.append(
            f"mode changes at samples {', '.join(map(str, changes[:20]))}" + (" ..." if len(changes) > 20 else "")
        )
    if track.failed:
        text.append(
            f"failed at samples {', '.join(map(str, track.failed[:20]))}" + (" ..." if len(track.failed) > 20 else "")
        )
    if written is not None:
        text.append(f"wrote {written}")
    if changes is None:
        why = (
            "no pose at the failed samples: joints outside their travel, or Newton's method found none from the "
            "last pose"
        )
    else:
        why = (
            "no pose at the failed samples: joints outside the strokes, legs that cannot close the platform, or "
            "no pose in the asked mode where the log starts or resumes"
        )
    c.emit(args, payload, "\n".join(text), reasons={"poses": why, "s": why})
    if not track.failed:
        return c.OK
    shown = ", ".join(map(str, track.failed[:20])) + (" ..." if len(track.failed) > 20 else "")
    if written is not None:
        import os

        kept = f"; {args.out} {'was left as it was' if os.path.lexists(args.out) else 'was not written'}"
        kept += f", the poses found are in {written}"
    else:
        kept = ""
    if changes is None:
        causes = "joints outside their travel, or no convergence of Newton's method from the last pose found"
    else:
        causes = "joints outside the strokes or legs that cannot close the platform" + (
            ", or no working-mode pose where the log starts or resumes (--mode any admits every mode)"
            if mode == "working"
            else ""
        )
    c.say(
        args, f"no pose at {len(track.failed)} of {len(Q)} samples, {shown} (0 is the first data row): {causes}{kept}"
    )
    return c.CANNOT


# A dimensionless margin (s - s_min) below this says only how near the search came to a pole of s, where
# det J grows without bound and s changes sign through infinity: its value, and the pose where the search
# stopped, change with rounding and the library versions. The text shows the bound; --json keeps both.
POLE_MARGIN = -1000.0


def report_lines(report, robot) -> list[str]:
    """The worst margin per limit, where it occurs, and the crossings: the text of reach and optimize."""
    units = robot.limit_units
    lines = [f"feasible: {str(report.feasible).lower()}"]
    for name, w in report.worst.items():
        unit = units.get(name, "")
        pole = not unit and w.margin < POLE_MARGIN
        if not math.isfinite(w.margin):
            shown = "undefined"
        elif pole:
            shown = f"< {POLE_MARGIN:g}"
        elif unit == "rad":
            shown = f"{math.degrees(w.margin):.4g} deg"
        else:
            shown = f"{w.margin:.4g} {unit}"
        legs = getattr(w, "legs", None)
        leg = f" legs {legs[0]} and {legs[1]}" if legs else (f" leg {w.leg}" if w.leg else "")
        when = f" t = {w.time:8.3f} s" if w.time is not None else ""
        flag = "  BROKEN" if w.margin < 0 else ""
        turned = any(abs(a) > 1e-12 for a in w.pose[3:])  # the orientation, where the pose is not level
        angles = f" angles ({c.fmt_deg(w.pose[3:])}) deg" if turned else ""
        how = getattr(report, "method", {}).get(name)  # "exact" (closed form) or "sampled" (scan, refined)
        how = f" ({how})" if how else ""
        where = (
            " near a pole of s, where det J is unbounded (--json has the pose found)"
            if pole
            else f" at{when} P = ({c.fmt_len(w.pose[:3])}) m{angles}"
        )
        lines.append(f"  {name:12s} worst margin {shown:>14s}{where}{leg}{flag}{how}")
    if report.crossings:
        shown = ", ".join(f"{t:.3f}" for t in report.crossings[:12]) + (" ..." if len(report.crossings) > 12 else "")
        lines.append(f"  forward-singularity crossings: {len(report.crossings)}, at t = {shown} s")
    if not report.feasible:
        broken = report.broken + (
            ["singularity (crossed)"] if report.crossings and "singularity" not in report.broken else []
        )
        lines.append(f"broken limits: {', '.join(broken)}")
    return lines


def reach(args) -> int:
    import numpy as np

    from rprs.design.task import PoseTask

    geom, lim = c.geometry(args), c.limits(args)
    if args.orientation is not None and (args.path or args.poses or args.trajectory):
        raise c.UsageError("--orientation holds over a box; a path or a pose file carries its own orientations")
    orient = None if args.orientation is None else (np.asarray(args.orientation) * c.DEG)[None, :]
    task = c.task(args, orient)
    report = task.certify(geom, lim)
    untimed = isinstance(task, PoseTask)  # the poses themselves are the file's, not worth repeating
    payload = report.as_dict() | {"task": {"kind": "poses", "file": args.poses} if untimed else task.describe()}
    # The limits judged by, in SI, and which of them are not SPEC's (a design file may set them).
    payload |= {"limits": lim.as_dict(), "limits_not_default": list(lim.changed())}
    line = c.limits_line(lim)
    c.emit(
        args,
        payload,
        "\n".join(report_lines(report, c.robot(args)) + ([line] if line else [])),
        reasons={"worst": "the IK is undefined there (the link cannot reach or a joint is on the axis)"},
    )
    return c.OK if report.feasible else c.CANNOT
