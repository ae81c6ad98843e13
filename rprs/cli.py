"""The ``rprs`` command line: kinematics, reach, dynamics of the 3-RPRS manipulator.

Angles and rates on the command line are in degrees (deg/s); lengths in m.
``--json`` prints one JSON object in SI units (m, rad). Exit codes: 0 success,
1 an unreachable pose or an infeasible workspace, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from dynamics import kinematics as kin
from dynamics.params import DESIGNS, WORKSPACES, Box, Geometry, Inertia, design, workspace

DEG = math.pi / 180


class UsageError(Exception):
    """Bad input: exit 2 with one line that says what to change."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def _add_design(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("design (default paper-W3)")
    g.add_argument("--design", default="paper-W3", choices=list(DESIGNS),
                   help="named design: Table 1's three, or vp (paper-W3 with r = 0.12 m, singularity-free "
                        "on the validation paths)")
    g.add_argument("--r", type=_finite, help="platform radius, m (overrides the named design's)")
    g.add_argument("--l", type=_finite, help="link length, m")
    g.add_argument("--d-max", type=_finite, help="stroke of the prismatic joints, m")


def _geometry(args) -> Geometry:
    geom = design(args.design)
    changes = {k: v for k, v in (("r", args.r), ("l", args.l), ("d_max", args.d_max)) if v is not None}
    try:
        return geom.replace(**changes) if changes else geom
    except ValueError as e:
        raise UsageError(str(e)) from None


def _pose(values) -> np.ndarray:
    """X Y Z in m and three angles in deg -> SI pose."""
    v = np.asarray(values, dtype=float)
    return np.r_[v[:3], v[3:] * DEG]


def _emit(args, payload: dict, text: str) -> None:
    if args.json:
        print(json.dumps(payload))
    else:
        print(text)


def _margins_json(m: dict) -> dict:
    return {k: np.asarray(v).tolist() for k, v in m.items()}


def _deg(x) -> str:
    return " ".join(f"{math.degrees(v):9.4f}" for v in np.atleast_1d(x))


def _len(x) -> str:
    return " ".join(f"{v:9.6f}" for v in np.atleast_1d(x))


# ----------------------------------------------------------------------------- commands


def cmd_ik(args) -> int:
    geom = _geometry(args)
    mu = _pose(args.pose)
    report = kin.check_pose(mu, geom)
    payload = {"q": report.q.tolist(), "reachable": report.reachable, "margins": _margins_json(report.margins),
               "s": report.s, "violations": [str(v) for v in report.violations]}
    text = "\n".join([
        f"theta (deg): {_deg(report.q[:3])}",
        f"d (m):       {_len(report.q[3:])}",
        f"elevation phi (deg): {_deg(report.phi)}",
        f"axis distance rho (m): {_len(report.rho)}",
        f"singularity measure s = {report.s:.4f} (limit 0.05)",
        "reachable" if report.reachable else "UNREACHABLE",
    ])
    _emit(args, payload, text)
    if not report.reachable:
        print(f"rprs ik: {kin.ReachError(report.violations)}", file=sys.stderr)
        return 1
    return 0


def cmd_fk(args) -> int:
    geom = _geometry(args)
    q = np.r_[np.asarray(args.joints[:3]) * DEG, args.joints[3:]]
    start = None if args.start is None else _pose(args.start)
    try:
        solutions = kin.fk_all(q, geom) if args.all else [kin.fk(q, geom, start=start, mode=args.mode)]
    except kin.FKError as e:
        print(f"rprs fk: {e}", file=sys.stderr)
        return 1
    if args.all and not solutions:
        print("rprs fk: no pose has these joints (the legs cannot close the platform)", file=sys.stderr)
        return 1
    lines = []
    for s in solutions:
        mode = s.mode
        lines.append(f"pose: P = ({_len(s.pose[:3])}) m, angles = ({_deg(s.pose[3:])}) deg")
        lines.append(f"  mode: lean {mode.lean}, elevation {mode.elevation}, det J sign {mode.det_sign:+d}, "
                     f"{'working side' if mode.working_side else 'beyond the forward singularity'}, "
                     f"{'upright' if mode.upright else 'flipped'}{' (working mode)' if mode.working else ''}")
    if args.all:
        payload = {"solutions": [{"pose": s.pose.tolist(), "mode": s.mode.as_dict()} for s in solutions]}
    else:
        payload = {"pose": solutions[0].pose.tolist(), "mode": solutions[0].mode.as_dict(),
                   "residual": solutions[0].residual}
    _emit(args, payload, "\n".join(lines))
    return 0


def _box(args) -> Box:
    if args.box is not None:
        try:
            return Box(*args.box)
        except ValueError as e:
            raise UsageError(str(e)) from None
    return workspace(args.workspace)


def cmd_reach(args) -> int:
    from design.workspace import check_box

    geom = _geometry(args)
    box = _box(args)
    angles = np.asarray(args.orientation) * DEG
    report = check_box(geom, box, angles[None, :])
    units = {"elevation": "rad", "clearance": "m", "stroke": "m", "singularity": ""}
    lines = [f"feasible: {str(report.feasible).lower()}"]
    for name, w in report.worst.items():
        shown = f"{math.degrees(w.margin):.4g} deg" if name == "elevation" else f"{w.margin:.4g} {units[name]}"
        leg = f" leg {w.leg}" if w.leg else ""
        flag = "  BROKEN" if w.margin < 0 else ""
        lines.append(f"  {name:12s} worst margin {shown:>14s} at P = ({_len(w.pose[:3])}) m{leg}{flag}")
    if not report.feasible:
        lines.append(f"broken limits: {', '.join(report.broken)}")
    payload = {"feasible": report.feasible, "broken": report.broken,
               "worst": {k: w.as_dict() for k, w in report.worst.items()}}
    _emit(args, payload, "\n".join(lines))
    return 0 if report.feasible else 1


def cmd_model(args) -> int:
    from dynamics.model import model

    geom = _geometry(args)
    mu = _pose(args.pose)
    dmu = np.r_[np.asarray(args.velocity[:3]), np.asarray(args.velocity[3:]) * DEG]
    if args.payload < 0:
        raise UsageError(f"--payload must be non-negative, got {args.payload}")
    try:
        kin.require_reachable(mu, geom)
    except kin.ReachError as e:
        print(f"rprs model: {e}", file=sys.stderr)
        return 1
    m = model(geom, args.formulation, compiled=args.compiled)
    p = m.p(Inertia().with_payload(args.payload))
    out = {
        "q": np.asarray(m.ik(mu)).ravel(),
        "J": np.asarray(m.jacobian(mu)),
        "M": np.asarray(m.mass_matrix(mu, p)),
        "g": np.asarray(m.gravity(mu, p)).ravel(),
        "C": np.asarray(m.coriolis(mu, dmu, p)),
        "C_mudot": np.asarray(m.coriolis_dmu(mu, dmu, p)).ravel(),
    }
    out["rho_static"] = np.asarray(m.joint_efforts(mu, out["g"])).ravel()
    payload = {k: v.tolist() for k, v in out.items()}
    with np.printoptions(precision=6, suppress=True, linewidth=120):
        text = "\n".join(f"{k}:\n{v}" for k, v in out.items())
    _emit(args, payload, text)
    return 0


def _orientation_set(args) -> np.ndarray | None:
    """Orientations (rad) from --orientations FILE or --tilt/--yaw; None means zero only."""
    if args.orientations is not None:
        try:
            rows = np.atleast_2d(np.loadtxt(args.orientations, delimiter=None if not str(args.orientations)
                                            .endswith(".csv") else ",", ndmin=2))
        except (OSError, ValueError) as e:
            raise UsageError(f"--orientations: cannot read {args.orientations}: {e}") from None
        if rows.shape[1] != 3 or not np.all(np.isfinite(rows)):
            raise UsageError("--orientations: the file needs rows of three finite angles ALPHA BETA GAMMA in deg")
        return rows * DEG
    if args.tilt is None and args.yaw is None:
        return None
    tilt, yaw = (args.tilt or 0.0) * DEG, (args.yaw or 0.0) * DEG
    if tilt < 0 or yaw < 0:
        raise UsageError("--tilt and --yaw are magnitudes in deg; give them non-negative")
    # Every yaw of -yaw, 0, +yaw with no tilt and with the tilt about eight horizontal directions.
    dirs = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    tilts = [(0.0, 0.0)] + ([(tilt * np.cos(a), tilt * np.sin(a)) for a in dirs] if tilt > 0 else [])
    yaws = sorted({-yaw, 0.0, yaw})
    return np.array([(a, b, c) for a in yaws for b, c in tilts])


def cmd_optimize(args) -> int:
    from design.optimize import optimize

    box = _box(args)
    orientations = _orientation_set(args)
    if args.pop < 4 or args.generations < 1 or args.workers < 1:
        raise UsageError("--pop needs at least 4, --generations and --workers at least 1")

    tty = sys.stderr.isatty()

    def progress(h):
        if args.quiet or not (tty or h["generation"] % 25 == 1):
            return
        share = "" if np.isnan(h["feasible_share"]) else f", feasible {100 * h['feasible_share']:3.0f} %"
        line = (f"  generation {h['generation']:4d}: best r + l + d_max = {h['best_objective']:.5f} m, "
                f"violation {h['best_violation']:.3g}{share}")
        print(f"\r{line}   " if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)

    try:
        res = optimize(box, orientations, seed=args.seed, pop=args.pop, generations=args.generations,
                       workers=args.workers, method=args.method, d_max_bound=args.d_max_bound, progress=progress)
    except KeyboardInterrupt:
        print("\nrprs optimize: interrupted; nothing was written", file=sys.stderr)
        return 130
    finally:
        if tty and not args.quiet:
            print(file=sys.stderr)
    keys = ("r", "l", "d_max", "objective", "certified", "evaluations", "seconds")
    d = res.as_dict()
    payload = {k: d[k] for k in keys} | {"feasible": res.feasible, "message": res.message, "method": res.method,
                                         "generations": res.generations, "binding": res.binding}
    lines = [f"r = {res.x[0]:.5f} m, l = {res.x[1]:.5f} m, d_max = {res.x[2]:.5f} m",
             f"objective r + l + d_max = {res.objective:.5f} m",
             f"certified: {str(res.certified).lower()} ({res.message})",
             f"{res.evaluations} evaluations, {res.generations} generations, {res.seconds:.1f} s ({res.method})"]
    _emit(args, payload, "\n".join(lines))
    if not res.feasible:
        print(f"rprs optimize: {res.message}", file=sys.stderr)
        return 1
    return 0


def cmd_simulate(args) -> int:
    from control.paths import path as make_path
    from control.simulate import Disturbances, simulate

    geom = _geometry(args)
    if args.estimate_scale <= 0 or args.payload < 0 or (args.duration is not None and args.duration <= 0):
        raise UsageError("--estimate-scale and --duration must be positive, --payload non-negative")
    if args.omega <= 0 or args.orientation_scale < 0:
        raise UsageError("--omega must be positive (rad/s) and --orientation-scale non-negative")
    path = make_path(args.path, args.omega, args.orientation_scale)
    dist = Disturbances.off() if args.no_noise else Disturbances()
    run = simulate
    if args.plant == "mujoco":
        from control.mujoco_plant import simulate_mujoco as run
    try:
        res = run(path, args.controller, geom, duration=args.duration, estimate_scale=args.estimate_scale,
                  payload=args.payload, disturbances=dist, seed=args.seed)
    except KeyboardInterrupt:
        print("rprs simulate: interrupted; nothing was written", file=sys.stderr)
        return 130
    summary = res.summary()
    if args.plant == "mujoco":
        summary["max_constraint_violation_m"] = res.info["max_constraint_violation_m"]
    if args.out:
        from pathlib import Path

        out = Path(args.out) / f"{res.path}_{res.controller}.csv"
        res.to_csv(out)
        summary["csv"] = str(out)
    crossings = ", ".join(f"{t:.2f}" for t in res.singular_crossings) or "none"
    peak = " ".join(f"{v:.3g}" for v in res.peak_rho)
    lines = [f"{res.controller.upper()} on the {res.path}: kappa_rms = {res.kappa_rms_mm:.4f} mm, "
             f"phi_rms = {res.phi_rms_deg:.4f} deg",
             f"{res.steps} steps in {res.seconds:.2f} s; " + ("completed" if res.completed else str(res.stop)),
             f"forward-singularity crossings at t = {crossings} s",
             f"peak |rho| per joint (N m x3, N x3): {peak}"]
    if args.out:
        lines.append(f"wrote {summary['csv']}")
    _emit(args, summary, "\n".join(lines))
    return 0


# ----------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rprs", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("ik", help="inverse kinematics of a pose, with the margin to every reach limit",
                       description="Joints q = [th1 th2 th3 d1 d2 d3] of a pose, and its reach margins. "
                                   "Exits 1 when the pose breaks a limit.")
    p.add_argument("--pose", nargs=6, type=_finite, required=True, metavar=("X", "Y", "Z", "ALPHA", "BETA", "GAMMA"),
                   help="position in m, angles of eq. 2 (R = Rz(alpha) Ry(beta) Rx(gamma)) in deg")
    _add_design(p)
    p.set_defaults(run=cmd_ik)

    p = sub.add_parser("fk", help="forward kinematics: the pose for given joints, and its assembly mode",
                       description="Pose with IK(pose) = q. By default the working mode: links leaning inward "
                                   "and above their revolute joints, platform upright, on the home side of the "
                                   "forward singularity.")
    p.add_argument("--joints", nargs=6, type=_finite, required=True, metavar=("TH1", "TH2", "TH3", "D1", "D2", "D3"),
                   help="arm angles in deg, strokes in m")
    p.add_argument("--start", nargs=6, type=_finite, metavar=("X", "Y", "Z", "A", "B", "C"),
                   help="return the admissible solution nearest this pose (m, deg)")
    p.add_argument("--mode", choices=["working", "any"], default="working", help="which assembly modes to admit")
    p.add_argument("--all", action="store_true", help="list every assembly mode")
    _add_design(p)
    p.set_defaults(run=cmd_fk)

    p = sub.add_parser("reach", help="certify that a box workspace meets every reach limit",
                       description="Exact elevation, clearance and stroke check over the box, and a dense, "
                                   "refined scan for the forward-singularity margin. Exits 0 when feasible, "
                                   "1 when not.")
    w = p.add_mutually_exclusive_group(required=True)
    w.add_argument("--workspace", choices=list(WORKSPACES), help="Table 1's workspaces")
    w.add_argument("--box", nargs=6, type=_finite, metavar=("XMIN", "XMAX", "YMIN", "YMAX", "ZMIN", "ZMAX"),
                   help="a box of platform positions, m")
    p.add_argument("--orientation", nargs=3, type=_finite, default=[0.0, 0.0, 0.0], metavar=("A", "B", "C"),
                   help="constant orientation over the box, deg (default 0 0 0)")
    _add_design(p)
    p.set_defaults(run=cmd_reach)

    p = sub.add_parser("model", help="the dynamics at a state: q, J, M, g, C, C mu_dot and static joint efforts",
                       description="Evaluates the task-space model M(mu) mu_ddot + C(mu, mu_dot) mu_dot + g(mu) = tau "
                                   "at one state. rho_static = J^-T g holds the pose still.")
    p.add_argument("--pose", nargs=6, type=_finite, required=True, metavar=("X", "Y", "Z", "A", "B", "C"),
                   help="m and deg")
    p.add_argument("--velocity", nargs=6, type=_finite, default=[0.0] * 6,
                   metavar=("VX", "VY", "VZ", "WA", "WB", "WC"), help="m/s and deg/s (default zero)")
    p.add_argument("--payload", type=_finite, default=0.0, help="point mass at P, kg (default 0)")
    p.add_argument("--formulation", choices=["leg-space", "newton-euler", "lagrange"], default="leg-space",
                   help="which formulation to evaluate (all three agree to 1e-9)")
    p.add_argument("--compiled", action="store_true",
                   help="use the compiled C library (compiled once and cached) instead of CasADi's VM")
    _add_design(p)
    p.set_defaults(run=cmd_model)

    p = sub.add_parser("optimize", help="size r, l and d_max for a box workspace (GA, certified)",
                       description="Minimise r + l + d_max so that every pose of the workspace meets every reach "
                                   "limit. A DEAP genetic algorithm (or scipy's differential evolution) scans the "
                                   "box; the answer is certified by the exact box check. Exits 1 when no design "
                                   "is feasible, saying which limit or bound binds.")
    w = p.add_mutually_exclusive_group(required=True)
    w.add_argument("--workspace", choices=list(WORKSPACES), help="Table 1's workspaces")
    w.add_argument("--box", nargs=6, type=_finite, metavar=("XMIN", "XMAX", "YMIN", "YMAX", "ZMIN", "ZMAX"),
                   help="a box of platform positions, m")
    o = p.add_mutually_exclusive_group()
    o.add_argument("--orientations", metavar="FILE", help="rows of ALPHA BETA GAMMA (deg) held over the box")
    o.add_argument("--tilt", type=_finite, help="also hold tilts of this many deg about 8 horizontal axes")
    p.add_argument("--yaw", type=_finite, help="also hold yaws of +- this many deg")
    p.add_argument("--seed", type=int, default=1, help="seed of every random draw (default 1)")
    p.add_argument("--pop", type=int, default=50, help="population (default 50)")
    p.add_argument("--generations", type=int, default=300, help="generation cap (default 300 = 100 x 3 variables)")
    p.add_argument("--workers", type=int, default=1, help="processes evaluating the population (default 1)")
    p.add_argument("--method", choices=["ga", "de"], default="ga",
                   help="ga: DEAP genetic algorithm; de: scipy differential evolution (the baseline)")
    p.add_argument("--d-max-bound", type=_finite, default=1.0, help="upper bound on d_max, m (eq. 32: 1)")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    p.set_defaults(run=cmd_optimize)

    p = sub.add_parser("simulate", help="run a controller on a path in closed loop (compiled, 1 ms steps)",
                       description="CTC, PCWO or PC on the task-space plant with RK4 at Ts = 1 ms, SPEC's noise "
                                   "and external disturbance (seeded), friction, and a 0.9 model estimate. Prints "
                                   "the RMS errors of eqs. 39-40, the forward-singularity crossings and the peak "
                                   "joint efforts.")
    p.add_argument("--path", choices=["circle", "polygon"], required=True)
    p.add_argument("--controller", choices=["ctc", "pcwo", "pc"], required=True)
    p.add_argument("--omega", type=_finite, default=0.1, help="circle frequency, rad/s as in eq. 33 (default 0.1)")
    p.add_argument("--orientation-scale", type=_finite, default=1.0,
                   help="multiply the circle's orientation amplitudes (SPEC uses 0.2 on vp)")
    p.add_argument("--duration", type=_finite, help="s (default: the path's own, 100 or 120)")
    p.add_argument("--estimate-scale", type=_finite, default=0.9, help="controller's masses and inertias x this")
    p.add_argument("--payload", type=_finite, default=0.0, help="kg at P, carried by the true plant only")
    p.add_argument("--no-noise", action="store_true",
                   help="deterministic mode: noise and external disturbance off (friction stays)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    p.add_argument("--out", help="folder for the time series CSV")
    p.add_argument("--plant", choices=["casadi", "mujoco"], default="casadi",
                   help="casadi: the task-space model (default); mujoco: the same robot as a closed chain in "
                        "MuJoCo, driven through its joints (stops at a forward singularity)")
    _add_design(p)
    p.set_defaults(run=cmd_simulate)

    for p in sub.choices.values():
        p.add_argument("--json", action="store_true", help="print one JSON object, SI units (m, rad)")
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (UsageError, ValueError) as e:
        print(f"rprs {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
