"""rprs export: a design as a file for other tools (MuJoCo's MJCF)."""

from __future__ import annotations

from . import _common as c


def add(sub) -> None:
    p = sub.add_parser(
        "export",
        help="write a design as an MJCF model that MuJoCo's own tools open",
        description="The MuJoCo model that the co-simulation uses, as a file: the spherical joints "
        "are closed (the tree is laid out at the home pose), and Table 2's inertias are "
        "used where MuJoCo accepts them; a comment in the file says what was changed "
        "and why. Open it with: python -m mujoco.viewer --mjcf robot.xml",
    )
    p.add_argument("--format", choices=["mjcf"], default="mjcf", help="the file format (default mjcf)")
    p.add_argument("--out", required=True, metavar="FILE", help="where to write it, e.g. robot.xml")
    c.add_design(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from rprs.control.mujoco_plant import compile_mjcf, export_mjcf
    from rprs.util.files import write_text

    geom = c.geometry(args)
    c.check_out_file(args.out)
    text = export_mjcf(geom, c.inertia(args))
    c.usage(compile_mjcf, text)  # a file MuJoCo cannot open is not written (the design's inertias are at fault)
    write_text(args.out, text)
    c.emit(args, {"out": str(args.out), "format": args.format, "bytes": len(text.encode())}, f"wrote {args.out}")
    return c.OK
