"""rprs ik, fk and reach: poses, joints and the reach of workspaces and tasks."""

from __future__ import annotations

import math
from typing import Any

from . import _common as c


def add(sub) -> None:
    p = sub.add_parser(
        "ik",
        help="inverse kinematics of a pose, with the margin to every reach limit",
        description="Joints q = [th1 th2 th3 d1 d2 d3] of a pose, and its reach margins. "
        "Exits 1 when the pose breaks a limit.",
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
        description="Pose with IK(pose) = q. By default the working mode: links leaning inward "
        "and above their revolute joints, platform upright, on the home side of the "
        "forward singularity. --joints-file follows a whole joint log.",
    )
    j = p.add_mutually_exclusive_group(required=True)
    j.add_argument(
        "--joints",
        nargs=6,
        type=c.finite,
        metavar=("TH1", "TH2", "TH3", "D1", "D2", "D3"),
        help="arm angles in deg, strokes in m",
    )
    j.add_argument(
        "--joints-file",
        metavar="FILE.csv",
        help="a joint log: six columns TH1 TH2 TH3 D1 D2 D3 (deg, m) named in a header row (any order), "
        "one row per sample; followed sample by sample",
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
        default="working",
        help="which assembly modes to admit (with --joints-file: where the log starts or resumes after "
        "a failed sample; the log is then followed through any mode change, and each is reported)",
    )
    p.add_argument("--all", action="store_true", help="list every assembly mode")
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
        description="A box: exact elevation, clearance and stroke over it, and a dense, refined "
        "scan for the forward-singularity margin. A path: dense samples (10 ms), "
        "every local minimum of every margin refined, and every crossing of the "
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


def ik(args) -> int:
    from rprs.dynamics import kinematics as kin

    geom, lim = c.geometry(args), c.limits(args)
    mu = c.pose_si(args.pose)
    report = kin.check_pose(mu, geom, lim)
    payload = {
        "q": report.q.tolist(),
        "reachable": report.reachable,
        "defined": report.defined.tolist(),
        "margins": {k: v.tolist() for k, v in report.margins.items()},
        "s": report.s,
        "violations": [v.as_dict() for v in report.violations],
    }
    undefined = [f"leg {i + 1}" for i, ok in enumerate(report.defined) if not ok]
    why = (
        f"undefined at {', '.join(undefined)}: the link cannot reach or the joint is on the axis"
        if undefined
        else "no finite value exists"
    )
    s_text = f"{report.s:.4f}" if math.isfinite(report.s) else "undefined"
    text = "\n".join(
        [
            f"theta (deg): {c.fmt_deg(report.q[:3])}",
            f"d (m):       {c.fmt_len(report.q[3:])}",
            f"elevation phi (deg): {c.fmt_deg(report.phi)}",
            f"axis distance rho (m): {c.fmt_len(report.rho)}",
            f"singularity measure s = {s_text} (limit {lim.s_min:g})",
            "reachable" if report.reachable else "UNREACHABLE",
        ]
    )
    c.emit(args, payload, text, reasons={"s": why, "margins": why})
    if not report.reachable:
        c.say(args, str(kin.ReachError(report.violations)))
        return c.CANNOT
    return c.OK


def fk(args) -> int:
    import numpy as np

    from rprs.dynamics import forward_kinematics as fkin

    geom = c.geometry(args)
    if args.joints_file is not None:
        return _fk_track(args, geom)
    if args.out is not None:
        raise c.UsageError("--out goes with --joints-file")
    q = np.r_[np.asarray(args.joints[:3]) * c.DEG, args.joints[3:]]
    start = None if args.start is None else c.pose_si(args.start)
    if args.all and (args.start is not None or args.mode != "working"):
        raise c.UsageError("--all lists every mode; --start and --mode choose one and have no effect with it")
    try:
        solutions = fkin.fk_all(q, geom) if args.all else [fkin.fk(q, geom, start=start, mode=args.mode)]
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
        mode = s.mode
        lines.append(f"pose: P = ({c.fmt_len(s.pose[:3])}) m, angles = ({c.fmt_deg(s.pose[3:])}) deg")
        lines.append(
            f"  mode: lean {mode.lean}, elevation {mode.elevation}, det J sign {mode.det_sign:+d}, "
            f"{'working side' if mode.working_side else 'beyond the forward singularity'}, "
            f"{'upright' if mode.upright else 'flipped'}{' (working mode)' if mode.working else ''}"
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


def _fk_track(args, geom) -> int:
    import numpy as np

    from rprs.dynamics import forward_kinematics as fkin
    from rprs.dynamics.paths import read_table

    if args.all:
        raise c.UsageError("--all goes with --joints; a joint log is followed in one mode")
    if args.out is not None:
        c.check_out_file(args.out)
    table = c.read_file(
        lambda f: read_table(f, ("TH1", "TH2", "TH3", "D1", "D2", "D3")), "--joints-file", args.joints_file
    )
    Q = np.c_[table[:, :3] * c.DEG, table[:, 3:]]
    start = None if args.start is None else c.pose_si(args.start)
    track = fkin.fk_track(Q, geom, start=start, mode=args.mode)
    payload = {  # arrays as they are: only --json turns them into lists (rprs.jsonout, in one step)
        "poses": track.poses,
        "mode_changes": track.mode_changes,
        "failed": track.failed,
        "samples": len(Q),
        "s": track.s,
        "modes": [{"sample": k, "mode": m.as_dict()} for k, m in track.modes],
        "full_searches": track.full_searches,
    }
    written = None
    if args.out is not None:
        from rprs.dynamics.paths import POSE_COLUMNS, write_table
        from rprs.files import incomplete_name

        # A failed sample has no pose (NaN): its fields are empty. A run with one never replaces a result.
        written = incomplete_name(args.out) if track.failed else args.out
        rows = np.c_[track.poses[:, :3], np.degrees(track.poses[:, 3:])]
        rows[~np.isfinite(rows).all(axis=1)] = np.nan
        write_table(written, POSE_COLUMNS, rows)
        payload["csv"] = str(written)
    text = [
        f"{len(Q)} samples: {len(Q) - len(track.failed)} solved, {len(track.failed)} failed, "
        f"{len(track.mode_changes)} assembly-mode changes"
    ]
    if track.mode_changes:
        text.append(
            f"mode changes at samples {', '.join(map(str, track.mode_changes[:20]))}"
            + (" ..." if len(track.mode_changes) > 20 else "")
        )
    if track.failed:
        text.append(
            f"failed at samples {', '.join(map(str, track.failed[:20]))}" + (" ..." if len(track.failed) > 20 else "")
        )
    if written is not None:
        text.append(f"wrote {written}")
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
    causes = "joints outside the strokes or legs that cannot close the platform" + (
        ", or no working-mode pose where the log starts or resumes (--mode any admits every mode)"
        if args.mode == "working"
        else ""
    )
    c.say(
        args, f"no pose at {len(track.failed)} of {len(Q)} samples, {shown} (0 is the first data row): {causes}{kept}"
    )
    return c.CANNOT


def report_lines(report, units=None) -> list[str]:
    """The worst margin per limit, where it occurs, and the crossings: the text of reach and optimize."""
    units = units or {"elevation": "rad", "clearance": "m", "stroke": "m", "singularity": ""}
    lines = [f"feasible: {str(report.feasible).lower()}"]
    for name, w in report.worst.items():
        if not math.isfinite(w.margin):
            shown = "undefined"
        elif name == "elevation":
            shown = f"{math.degrees(w.margin):.4g} deg"
        else:
            shown = f"{w.margin:.4g} {units[name]}"
        leg = f" leg {w.leg}" if w.leg else ""
        when = f" t = {w.time:8.3f} s" if w.time is not None else ""
        flag = "  BROKEN" if w.margin < 0 else ""
        lines.append(f"  {name:12s} worst margin {shown:>14s} at{when} P = ({c.fmt_len(w.pose[:3])}) m{leg}{flag}")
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
        "\n".join(report_lines(report) + ([line] if line else [])),
        reasons={"worst": "the IK is undefined there (the link cannot reach or a joint is on the axis)"},
    )
    return c.OK if report.feasible else c.CANNOT
