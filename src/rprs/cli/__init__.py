"""The ``rprs`` command line: kinematics, reach, dynamics, sizing, simulation and export of the 3-RPRS.

Angles and rates on the command line are in degrees (deg/s); lengths in m.
``--json`` prints one strict JSON object in SI units (m, rad): a value that does not
exist is null, with a ``<key>_null_reason`` beside it. Exit codes: 0 success, 1 the
robot cannot do the job (an unreachable pose, an infeasible task, a run stopped by the
guard), 2 bad arguments, 3 an internal error (--debug shows the traceback), 130
interrupted.
"""

from __future__ import annotations

import sys

from rprs.runtime import install_interrupt_handlers, interrupted, is_interrupt, one_line_warnings

from . import _common as c

COMMANDS = ("ik", "fk", "reach", "model", "effort", "optimize", "simulate", "export", "export-controller")


def build_parser():
    import argparse

    from rprs import __version__

    from . import controller, dynamics, export, kinematics, optimize, simulate

    parser = c.Parser(prog="rprs", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"rprs {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=c.Parser, metavar="COMMAND")
    for module in (kinematics, dynamics, optimize, simulate, export, controller):
        module.add(sub)
    for p in sub.choices.values():
        p.add_argument("--json", action="store_true", help="print one strict JSON object, SI units (m, rad)")
        p.add_argument("--debug", action="store_true", help="on an internal error, print the whole traceback")
    return parser


def main(argv=None) -> int:
    install_interrupt_handlers()
    one_line_warnings()
    argv = sys.argv[1:] if argv is None else list(argv)
    name = f"rprs {_command(argv)}".strip()
    c.PRINTED["json"] = False
    try:
        parser = build_parser()
        args = parser.parse_args(c.protect_negative_numbers(argv))
        code = args.run(args)
        if interrupted():
            raise KeyboardInterrupt
        return code
    except BrokenPipeError:  # the reader went away (| head): leave quietly, as any Unix tool does
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13
    except (KeyboardInterrupt, Exception) as e:  # noqa: BLE001 - the one place that decides the exit code
        from rprs.parallel import SchedulerError

        if is_interrupt(e):
            return _failed(argv, c.INTERRUPTED, f"\n{name}: interrupted; nothing half-written was left")
        if isinstance(e, (c.UsageError, SchedulerError)):
            return _failed(argv, c.USAGE, f"{name}: error: {e}")
        text = str(e).splitlines()[0] if str(e) else ""
        message = f"{name}: internal error: {type(e).__name__}: {text}"
        if "--debug" in argv:
            import traceback

            traceback.print_exc()
            return _failed(argv, c.INTERNAL, message, said=True)
        return _failed(argv, c.INTERNAL, f"{message} (run again with --debug for the traceback)")


def _failed(argv, code: int, line: str, said: bool = False) -> int:
    """Exit code with its one line on stderr (unless ``said``: the traceback stands for it); with --json
    also {"ok": false, "exit", "error"} on stdout, unless the command printed its own object already."""
    if not said:
        print(line, file=sys.stderr)
    if "--json" in argv and not c.PRINTED["json"]:
        import json

        print(json.dumps({"ok": False, "exit": code, "error": line.strip()}))
    return code


def _command(argv) -> str:
    return next((a for a in argv if a in COMMANDS), "")


if __name__ == "__main__":
    sys.exit(main())
