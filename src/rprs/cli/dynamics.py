"""rprs model and effort: the dynamics at a state, and the actuator efforts along a task."""

from __future__ import annotations

from . import _common as c


def add(sub) -> None:
    p = sub.add_parser(
        "model",
        help="the dynamics at a state: q, J, M, g, C, C mu_dot and static joint efforts",
        description="Evaluates the task-space model M(mu) mu_ddot + C(mu, mu_dot) mu_dot + g(mu) = tau "
        "at one state. rho_static = J^-T g holds the pose still.",
    )
    p.add_argument(
        "--pose", nargs=6, type=c.finite, required=True, metavar=("X", "Y", "Z", "A", "B", "C"), help="m and deg"
    )
    p.add_argument(
        "--velocity",
        nargs=6,
        type=c.finite,
        default=[0.0] * 6,
        metavar=("VX", "VY", "VZ", "WA", "WB", "WC"),
        help="m/s and deg/s (default zero)",
    )
    p.add_argument("--payload", type=c.payload, help=c.PAYLOAD_HELP)
    p.add_argument(
        "--formulation",
        choices=list(dict.fromkeys(f for r in c.all_robots() for f in r.formulations)),
        help="which formulation to evaluate (default the robot's fastest; they agree to 1e-9): "
        + "; ".join(
            f"{r.title}: {', '.join(r.formulations)} (default {r.default_formulation})" for r in c.all_robots()
        ),
    )
    p.add_argument(
        "--compiled",
        action="store_true",
        help="use the compiled C library (compiled once and cached) instead of CasADi's VM",
    )
    c.add_design(p)
    p.set_defaults(run=model)

    p = sub.add_parser(
        "effort",
        help="peak and RMS actuator efforts along a path, a trajectory file or a pose list",
        description="rho(t) = J^-T (M mu_ddot + C mu_dot + g) of the nominal plant (the robot's own "
        "inertias, Table 2's for the 3-RPRS, or the design file's, with its payload; no friction unless asked) "
        "at the control period, from the path's analytic derivatives. Prints peak_rho and rms_rho per joint "
        "in q's order (N m for a revolute joint, N for a prismatic one) and the time of each "
        "peak. Exits 1, naming the first time and limit, where the design cannot "
        "reach the task.",
    )
    w = p.add_mutually_exclusive_group(required=True)
    w.add_argument("--path", choices=["circle", "polygon"], help="SPEC's circle (eq. 33) or polygon (eqs. 34-37)")
    w.add_argument("--trajectory", metavar="FILE", help=c.TRAJECTORY_HELP)
    w.add_argument(
        "--poses",
        metavar="FILE",
        help="a CSV of poses (X Y Z m, ALPHA BETA GAMMA deg); with a T column (s) a trajectory, "
        "splined and sampled at 1 ms, else each pose held still",
    )
    p.add_argument("--omega", type=c.positive, help="circle frequency, rad/s (default 0.1)")
    p.add_argument("--orientation-scale", type=c.non_negative, help="circle orientation amplitudes x this")
    c.add_shift(p)
    p.add_argument("--payload", type=c.payload, help=c.PAYLOAD_HELP)
    p.add_argument("--friction", action="store_true", help="add SPEC's joint friction (off by default)")
    c.add_design(p)
    p.set_defaults(run=effort)


def model(args) -> int:
    import numpy as np

    from rprs.dynamics.equations import model as build
    from rprs.dynamics.pose import ReachError

    rob, geom = c.robot(args), c.geometry(args)
    if args.formulation is not None and args.formulation not in rob.formulations:
        raise c.UsageError(
            f"--formulation {args.formulation}: the {rob.title}'s formulations are {', '.join(rob.formulations)}"
        )
    mu = c.pose_si(args.pose)
    dmu = np.r_[np.asarray(args.velocity[:3]), np.asarray(args.velocity[3:]) * c.DEG]
    report = rob.check_pose(mu, geom, c.limits(args))
    if report.violations:
        e = ReachError(report.violations, mu)
        return c.fail(
            args,
            {"violations": [v.as_dict() for v in e.violations]},
            str(e),
            reasons={"violations": "the IK is undefined there"},
        )
    m = build(geom, args.formulation, compiled=args.compiled)
    bodies = c.inertia(args)
    p = m.p(bodies.with_payload(c.payload_kg(args)))
    out = {
        "q": np.asarray(m.ik(mu)).ravel(),
        "J": np.asarray(m.jacobian(mu)),
        "M": np.asarray(m.mass_matrix(mu, p)),
        "g": np.asarray(m.gravity(mu, p)).ravel(),
        "C": np.asarray(m.coriolis(mu, dmu, p)),
        "C_mudot": np.asarray(m.coriolis_dmu(mu, dmu, p)).ravel(),
    }
    out["rho_static"] = np.asarray(m.joint_efforts(mu, out["g"])).ravel()
    with np.printoptions(precision=6, suppress=True, linewidth=120):
        text = "\n".join(f"{k}:\n{v}" for k, v in out.items())
    platform = platform_inertia(rob, bodies)
    text = f"SI units (m, rad, kg, N, N m), as with --json\n{text}\nplatform inertia: {platform['note']}"
    c.emit(args, {**out, "platform_inertia": platform}, text)
    return c.OK


def platform_inertia(rob, bodies) -> dict:
    """What ``rprs model`` states about the design's platform inertia: its diagonal, whether a rigid body could
    have it, and what the toolkit does with it (Table 2's breaks the triangle inequality; docs/model.md)."""
    diag = [bodies.I_px, bodies.I_py, bodies.I_pz]
    shown = f"diag({', '.join(f'{v:g}' for v in diag)}) kg m^2"
    whose = f"the {rob.title}'s default" if bodies.is_default_platform else "the design's own"
    if bodies.is_rigid_body_platform:
        note = f"{shown} ({whose}) is a rigid body's: each principal moment is at most the sum of the other two"
    else:
        big = max(range(3), key=lambda i: diag[i] - (sum(diag) - diag[i]))
        rest = " + ".join(f"{diag[i]:g}" for i in range(3) if i != big)
        note = (
            f"{shown} ({whose}) breaks the rigid-body triangle inequality ({diag[big]:g} > {rest}): no real body "
            "has it. The Lagrangian model does not need one and keeps these values; MuJoCo's compiler rejects "
            "them, so its plant gets them written after compilation, and rprs export writes the nearest inertia "
            "MuJoCo accepts (see the model page of the docs)"
        )
    return {"diag_kg_m2": diag, "rigid_body": bodies.is_rigid_body_platform, "note": note}


def effort_names(rob) -> tuple[str, ...]:
    """The joints' columns in effort tables (the 3-RPRS's th1..d3, as they were)."""
    return tuple(j.column for j in rob.joints)


def effort(args) -> int:
    import numpy as np

    from rprs.dynamics.effort import TS, Efforts, check_pose_table, efforts, first_unreachable, path_chunks, pose_chunks
    from rprs.dynamics.params import Friction

    rob, geom, lim = c.robot(args), c.geometry(args), c.limits(args)
    if args.path is not None or args.trajectory is not None:
        reference = c.reference_path(args)
        # A piece at a time, so that memory stays bounded however long the task.
        pieces = c.usage(path_chunks, reference)
        what, timed = (f"the {args.path}" if args.path else f"the trajectory {args.trajectory}"), True
    else:
        if args.omega is not None or args.orientation_scale is not None:
            raise c.UsageError("--omega and --orientation-scale shape the circle; they have no effect with --poses")
        c.shift_z(args)  # a --shift-z without --path is refused
        try:
            table = check_pose_table(c.read_poses(args.poses))
            pieces = pose_chunks(table)
        except ValueError as e:
            raise c.UsageError(f"--poses {args.poses}: {e}") from None
        what, timed = args.poses, table.shape[1] == 7
    kg = c.payload_kg(args)
    parts: list[Efforts] = []
    counts: list[int] = []
    for piece in pieces:  # every sample of the task is checked for reach, then its efforts taken
        bad = first_unreachable(piece, geom, lim)
        if bad is not None:
            k, report = bad
            why = "; ".join(str(v) for v in report.violations)
            mu = piece.mu[k]
            xyz, abc = (", ".join(f"{v:g}" for v in part) for part in (mu[:3], mu[3:] / c.DEG))
            pose = f"P = ({xyz}) m, angles ({abc}) deg"
            out = {"feasible": False, "first_unreachable_pose": mu.tolist(), "reason": why}
            if timed:
                out["first_unreachable_time"] = float(piece.t[k])
                where = f"at t = {piece.t[k]:.6g} s ({pose})"
            else:
                out["first_unreachable_pose_number"] = sum(counts) + k + 1  # the file's poses counted from 1
                where = f"at its pose {sum(counts) + k + 1} ({pose})"
            return c.fail(args, out, f"the design cannot reach {what} {where}: {why}")
        parts.append(efforts(piece, geom, c.inertia(args), kg, Friction() if args.friction else None))
        counts.append(len(piece))
    res = Efforts.merge(parts, counts)
    n = sum(counts)
    peak, when, rms = res.peak[0], res.peak_time[0], res.rms[0]
    names = effort_names(rob)
    kinds = set(rob.kinds)
    torque = float(res.peak_torque[0]) if "revolute" in kinds else None
    force = float(res.peak_force[0]) if "prismatic" in kinds else None
    payload = {
        "robot": rob.name,
        "peak_rho": peak.tolist(),
        "peak_time": when.tolist() if timed else None,
        "rms_rho": rms.tolist(),
        "peak_torque_Nm": torque,
        "peak_force_N": force,
        "joints": list(names),
        "units": [j.effort_unit for j in rob.joints],
        "samples": n,
        "sample_period_s": TS if timed else None,
        "feasible": True,
        "payload_kg": kg,
    }
    if not timed:
        payload["peak_time_null_reason"] = payload["sample_period_s_null_reason"] = (
            "the task has no time: the file has no T column, so its poses are held still, one after another"
        )
    for key, kind in (("peak_torque_Nm", "revolute"), ("peak_force_N", "prismatic")):
        if payload[key] is None:
            payload[f"{key}_null_reason"] = f"the {rob.title} has no {kind} joint"
    lines = [
        f"efforts along {what}, {n} samples"
        + (f" (every {TS * 1e3:g} ms and at each pose's time)" if timed and args.poses is not None else "")
        + f", payload {kg:g} kg (rotary N m, prismatic N):",
        "  joint     peak |rho|     at t (s)     rms rho",
    ]
    at = [f"{w:12.3f}" if timed else f"{'-':>12s}" for w in when]
    lines += [f"  {n:5s} {p:14.6g} {w} {r:12.6g}" for n, p, w, r in zip(names, peak, at, rms)]
    peaks = [f"peak torque {torque:.6g} N m" if torque is not None else None]
    peaks.append(f"peak force {force:.6g} N" if force is not None else None)
    lines.append(", ".join(p for p in peaks if p))
    # Every sample passed the reach check (s >= s_min > 0), so J is regular: a non-finite effort is an overflow.
    overflow = "the efforts overflow a double (J is regular: every sample keeps s >= s_min)"
    if not (np.isfinite(peak).all() and np.isfinite(rms).all()):
        lines.append(f"note: {overflow}")
    reasons = dict.fromkeys(("peak_rho", "rms_rho", "peak_torque_Nm", "peak_force_N"), overflow)
    c.emit(args, payload, "\n".join(lines), reasons=reasons)
    return c.OK
