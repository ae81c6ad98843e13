"""The ``rprs`` command line: kinematics, reach, dynamics, sizing, simulation and export of parallel robots.

Every command takes --robot NAME (the 3-RPRS, rprs, by default; its --help lists the robots
there are); a design file and a named design name their own robot.

Angles and rates on the command line are in degrees (deg/s); lengths in m.
``--json`` prints one strict JSON object in SI units (m, rad): a value that does not
exist is null, with a ``<key>_null_reason`` beside it. Exit codes: 0 success, 1 the
robot cannot do the job (an unreachable pose, an infeasible task, a run stopped by the
guard), 2 bad arguments, 3 an internal error (--debug shows the traceback), 130
interrupted.
"""

from __future__ import annotations

import sys

from rprs.util.runtime import (
    exit_on_interrupt_hook,
    install_interrupt_handlers,
    interrupted,
    is_interrupt,
    one_line_warnings,
)

# The first thing the command does (the console script imports this module, then calls main): a
# SIGTERM or Ctrl-C during the imports below, or anywhere before main's own handling, exits 130.
install_interrupt_handlers()
exit_on_interrupt_hook()

from . import _common as c  # noqa: E402

COMMANDS = ("ik", "fk", "reach", "model", "effort", "optimize", "simulate", "export", "export-controller", "retime")
# Other spellings a command answers to (shown in its help): alias -> the command.
ALIASES = {"optimise": "optimize"}


def build_parser():
    import argparse

    from rprs import __version__

    from . import controller, dynamics, export, kinematics, optimize, retime, simulate

    parser = c.Parser(prog="rprs", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"rprs {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=c.Parser, metavar="COMMAND")
    for module in (kinematics, dynamics, optimize, simulate, export, controller, retime):
        module.add(_RobotFirst(sub))
    for p in {id(p): p for p in sub.choices.values()}.values():  # an alias is the same parser again
        p.add_argument("--json", action="store_true", help="print one strict JSON object, SI units (m, rad)")
        p.add_argument("--debug", action="store_true", help="on an internal error, print the whole traceback")
    c.plain_help(parser)
    return parser


class _RobotFirst:
    """The subcommands' ``add_parser``, each command given --robot first (it decides what the others mean)."""

    def __init__(self, sub):
        self.sub = sub

    def add_parser(self, name, **kwargs):
        aliases = [a for a, command in ALIASES.items() if command == name]
        p = self.sub.add_parser(name, aliases=aliases, **kwargs)
        c.add_robot(p)
        return p


def main(argv=None) -> int:
    install_interrupt_handlers()  # again: a caller may have imported this module in another thread
    one_line_warnings()
    argv = sys.argv[1:] if argv is None else list(argv)
    name = f"rprs {_command(argv)}".strip()
    c.PRINTED["json"] = False
    try:
        parser = build_parser()
        args = _parse(parser, argv)
        if args is None:  # --help or --version with --json: the object is ready
            return _finish(argv, c.OK)
        args.command = ALIASES.get(args.command, args.command)  # messages name the command, however spelt
        code = args.run(args)
        if interrupted():
            raise KeyboardInterrupt
        return _finish(argv, code)
    except BrokenPipeError:  # the reader went away (| head): leave quietly, as any Unix tool does
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13
    except (KeyboardInterrupt, Exception) as e:  # noqa: BLE001 - the one place that decides the exit code
        from rprs.util.files import RefusedTarget
        from rprs.util.parallel import SchedulerError

        if is_interrupt(e):
            # CPython remembers a KeyboardInterrupt that passed through exec() of a string anywhere (its
            # "unhandled" flag, set even when the interrupt is then caught), and `python -m` then ends
            # by SIGINT, whatever code main returns. A string exec that ends normally clears the flag,
            # so that the exit code is ours: 130.
            exec("pass")  # noqa: S102 - a constant: nothing is run but the reset
            return _failed(argv, c.INTERRUPTED, f"\n{name}: interrupted; nothing half-written was left")
        if isinstance(e, (c.UsageError, SchedulerError, RefusedTarget)):
            return _failed(argv, c.USAGE, f"{name}: error: {e}")
        text = str(e).splitlines()[0] if str(e) else ""
        message = f"{name}: internal error: {type(e).__name__}: {text}"
        if "--debug" in argv:
            import traceback

            traceback.print_exc()
            return _failed(argv, c.INTERNAL, message, said=True)
        return _failed(argv, c.INTERNAL, f"{message} (run again with --debug for the traceback)")


def _parse(parser, argv):
    """The parsed arguments; None after --help or --version with --json, whose text then goes into one
    JSON object ({"ok": true, "help": ...} or {"ok": true, "version": ...}) in place of plain text."""
    c.PRINTED.update(json=False, object=None, said=None)
    if "--json" not in argv:
        return parser.parse_args(c.protect_negative_numbers(argv))
    import contextlib
    import io

    text = io.StringIO()
    try:
        with contextlib.redirect_stdout(text):
            return parser.parse_args(c.protect_negative_numbers(argv))
    except SystemExit as e:
        if e.code not in (0, None):
            raise
    from rprs import __version__

    said = text.getvalue()
    c.PRINTED["object"] = (
        {"ok": True, "version": __version__} if said.strip() == f"rprs {__version__}" else {"ok": True, "help": said}
    )
    return None


def _finish(argv, code: int, error: str | None = None) -> int:
    """With --json, print the command's JSON object, kept until now (see _common.PRINTED); return the code.

    A command that does not succeed prints an object that says so: "ok": false, "exit" and "error"
    (``error``, else the object's own, else the command's last line on stderr), whatever it held before.
    """
    obj, c.PRINTED["object"] = c.PRINTED["object"], None
    if obj is None and (code == c.OK or "--json" not in argv):
        return code
    if code != c.OK:
        error = error or (obj or {}).get("error") or c.PRINTED["said"] or f"exit {code}"
        rest = {k: v for k, v in (obj or {}).items() if k not in ("ok", "exit", "error")}
        obj = {"ok": False, "exit": code, "error": error, **rest}
    import json

    print(json.dumps(obj, allow_nan=False))
    return code


def _failed(argv, code: int, line: str, said: bool = False) -> int:
    """Exit code with its one line on stderr (unless ``said``: the traceback stands for it); with --json
    also the JSON on stdout: the command's object, if it made one, with "ok": false, "exit" and this
    "error", else {"ok": false, "exit", "error"} alone."""
    if not said:
        print(line, file=sys.stderr)
    return _finish(argv, code, line.strip())


def _command(argv) -> str:
    return next((ALIASES.get(a, a) for a in argv if a in COMMANDS or a in ALIASES), "")


if __name__ == "__main__":
    sys.exit(main())
