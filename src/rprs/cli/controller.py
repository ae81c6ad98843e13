"""rprs export-controller: a control law (CTC, PCWO, PC or a user's own) as standalone C for the robot.

With the proof that it is the same law: a recorded run of the compiled law, which the example replays."""

from __future__ import annotations

from typing import TYPE_CHECKING

from . import _common as c
from .laws import add_controller, control_law, law_name

if TYPE_CHECKING:
    from pathlib import Path


def add(sub) -> None:
    p = sub.add_parser(
        "export-controller",
        help="write a controller as dependency-free C (CasADi-generated)",
        description="The exact control law of the simulations (SPEC section 4), with the design, the "
        "model estimate, the gains and Ts baked in, as C99 that needs only libm: "
        "rprs_<controller>.c and .h (the one call, rprs_<controller>_step, documented in "
        "the header), a Makefile, example.c and reference.csv (a recorded closed loop of "
        "the built-in law, which the example replays and compares with), and a manifest "
        "rprs_<controller>.json. 'rprs simulate --controller-lib DIR' runs it in place "
        "of the built-in law.",
    )
    add_controller(p, default="pc")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="folder to write into: new, empty or an earlier export, which is replaced whole when the new one "
        "is complete (checked before anything is generated); default: beside a design file, its name and the "
        "controller's (d.json -> d-pc/), else the design's name and the controller's in the working folder",
    )
    p.add_argument(
        "--estimate-scale",
        type=c.estimate_scale,
        default=0.9,
        help="the controller's masses and inertias are the design's times this (default 0.9)",
    )
    p.add_argument(
        "--gains",
        nargs="+",
        type=c.non_negative,
        metavar="G",
        help="pc: K LAM GAMMA; pcwo: K LAM (default Table 3's: 10 1/s, 2 1/s, 10 1/s^2)",
    )
    p.add_argument("--kp", type=c.non_negative, help="ctc: K_P, 1/s^2 (default 100)")
    p.add_argument("--kd", type=c.non_negative, help="ctc: K_D, 1/s (default 20)")
    p.add_argument(
        "--ts",
        type=c.positive,
        default=1e-3,
        help="control period, s (default 0.001, the simulations' own; 'rprs simulate --controller-lib' "
        "runs at 0.001 only)",
    )
    w = p.add_mutually_exclusive_group()
    w.add_argument(
        "--path",
        choices=["circle", "polygon"],
        help="the path of the recorded reference run (default polygon)",
    )
    w.add_argument("--trajectory", metavar="FILE", help="record the reference run along " + c.TRAJECTORY_HELP)
    c.add_shift(p)
    p.add_argument(
        "--steps",
        type=c.count,
        default=2000,
        help="steps of the recorded reference run, at most 120000 (default 2000)",
    )
    c.add_design(p)
    p.set_defaults(run=run)


def gains(args, law):
    """The Gains of --gains / --kp --kd for the chosen controller; gains of another controller are refused.

    A user's ControlLaw takes --param instead (None here: the law carries its values)."""
    from rprs.control.laws import Gains

    if not isinstance(law, str):
        if args.gains is not None or args.kp is not None or args.kd is not None:
            raise c.UsageError(
                f"--gains, --kp and --kd are the paper's laws' gains; {law.name} takes --param NAME=VALUE"
            )
        return None
    if args.controller == "ctc":
        if args.gains is not None:
            raise c.UsageError("--gains K LAM GAMMA are the gains of pcwo and pc; CTC takes --kp KP --kd KD")
        changes = {k: v for k, v in (("KP", args.kp), ("KD", args.kd)) if v is not None}
        return c.usage(Gains, **changes)
    if args.kp is not None or args.kd is not None:
        flag = "--kp" if args.kp is not None else "--kd"
        raise c.UsageError(
            f"{flag} is a gain of ctc; {args.controller} takes --gains "
            + ("K LAM GAMMA" if args.controller == "pc" else "K LAM")
        )
    if args.gains is None:
        return Gains()
    want = 3 if args.controller == "pc" else 2
    if len(args.gains) != want:
        hint = "K LAM GAMMA" if want == 3 else "K LAM (PCWO has no observer, so no GAMMA)"
        raise c.UsageError(f"--gains takes {want} values for {args.controller}: {hint}; got {len(args.gains)}")
    names = ("K", "Lam", "Gamma")[:want]
    return c.usage(Gains, **dict(zip(names, args.gains)))


def _reference(args):
    """The recorded run's path: SPEC's circle or polygon (default), raised by the robot's z shift (--shift-z),
    or a trajectory file, read now (exit 2 if bad)."""
    if args.trajectory is None:
        args.path = args.path or "polygon"
        return c.make_path(args.path, args)
    c.shift_z(args)  # a --shift-z with a trajectory file is refused
    c.read_trajectory(args.trajectory)  # read now, so that a bad file is exit 2 before anything is generated
    return str(args.trajectory)  # the export reads it by the name the user gave, which its manifest records


def _first_missing(path: Path) -> Path | None:
    """The outermost folder of ``path`` that does not exist yet (the one a check would create), or None."""
    first = None
    while not path.exists() and path != path.parent:
        first, path = path, path.parent
    return first


def _remove_created(out: Path, first: Path | None) -> None:
    """Remove the empty folders from ``out`` up to ``first``: those the check of --out created for an
    export that then failed (a failed first export leaves no folder)."""
    if first is None:
        return
    p = out
    while True:
        try:
            p.rmdir()
        except OSError:  # not empty, or not ours to remove: leave it
            return
        if p == first or p == p.parent:
            return
        p = p.parent


def run(args) -> int:
    from pathlib import Path

    from rprs.control.export import check_export_dir, check_steps, export_controller
    from rprs.control.recording import RecordError
    from rprs.dynamics.pose import ReachError

    law = control_law(args)
    name = law_name(law)
    g = gains(args, law)
    if not 1e-6 <= args.ts <= 0.1:
        raise c.UsageError(f"--ts {args.ts:g} s: the control period must be within [1e-6, 0.1] s")
    c.usage(check_steps, args.steps)
    geom = c.geometry(args)
    if args.out is None:
        given = getattr(args, "design", None)
        where = Path(given) if given is not None and Path(given).suffix == ".json" else None
        stem = where.with_suffix("") if where is not None else Path(str(given or c.default_design(c.robot(args))))
        args.out = str(stem.parent / f"{stem.name}-{name}")
    out = Path(args.out)
    first = _first_missing(out)
    design = c.design_label(args)
    reference = _reference(args)
    try:
        c.check_out_dir(args.out)  # before anything is generated
        c.usage(check_export_dir, args.out)
        done = export_controller(
            args.out,
            law,
            geom,
            estimate_scale=args.estimate_scale,
            inertia=c.inertia(args),
            gains=g,
            Ts=args.ts,
            design=design,
            path=reference,
            steps=args.steps,
        )
    except ReachError as e:
        _remove_created(out, first)
        return c.fail(
            args,
            {"violations": [v.as_dict() for v in e.violations]},
            f"cannot record the reference run: {e}",
            reasons={"violations": "the IK is undefined there"},
        )
    except RecordError as e:
        _remove_created(out, first)
        return c.fail(args, {}, f"cannot record the reference run: {e}; try --path circle or fewer --steps")
    except BaseException:
        _remove_created(out, first)
        raise
    m = done.manifest
    f = m["flops"]
    payload = {
        "out": str(done.out),
        "files": done.files,
        "controller": m["controller"],
        "design": m["design"],
        "gains": m["gains"],
        "estimate_scale": m["estimate_scale"],
        "Ts": m["Ts"],
        "flops": f,
        "sz_w": m["sizes"]["sz_w"],
        "n_state": m["sizes"]["n_state"],
        "rprs_version": m["rprs_version"],
        "casadi_version": m["casadi_version"],
    }
    gains_text = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in m["gains"].items())
    text = "\n".join(
        [
            f"wrote the {name.upper()} law of design {m['design']} to {done.out}: {', '.join(done.files)}",
            f"{gains_text}; estimate scale {m['estimate_scale']:g}; Ts = {m['Ts']:g} s; {f['total']} floating-point "
            f"operations a step ({f['div']} divisions, {f['sqrt']} square roots, {f['libm']} calls of libm)",
            f"build and run: make -C {done.out} && (cd {done.out} && ./example -q)",
        ]
    )
    c.emit(args, payload, text)
    return c.OK
