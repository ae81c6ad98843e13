"""The command line's control laws: the paper's by name, or a user's ``ControlLaw`` from their own Python file."""

from __future__ import annotations

from pathlib import Path

from . import _common as c

PAPER = ("ctc", "pcwo", "pc")
HELP = (
    "the control law: ctc, pcwo or pc (the paper's), or FILE.py:NAME, the rprs.control.ControlLaw called NAME "
    "in your own Python file FILE.py (it must be yours and writable by nobody else: it is run)"
)


def add_controller(p, **kwargs) -> None:
    """--controller (the paper's laws by name, or FILE.py:NAME) and --param NAME=VALUE for the law's parameters."""
    p.add_argument("--controller", metavar="LAW", help=HELP, **kwargs)
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=V[,V...]",
        help="a parameter of a ControlLaw from FILE.py:NAME: one value (it fills the parameter) or one per entry; "
        "repeatable (default: the law's own)",
    )


def is_file_law(spec) -> bool:
    return isinstance(spec, str) and ":" in spec and spec.rsplit(":", 1)[0].endswith(".py")


def control_law(args, exported=None):
    """The law of ``--controller``: a paper's name as it is, or the ControlLaw loaded from FILE.py:NAME (exit 2 if bad).

    ``exported`` is the folder of --controller-lib, if any: the name of any law exported into it is then taken too.

    The file is read through a descriptor that was checked (the user's own, writable by nobody else; not a
    symbolic link), and those bytes are run: code that another user could change is never run.
    """
    spec = args.controller
    if not is_file_law(spec):
        if spec not in PAPER and not (exported is not None and spec in _exported_laws(exported)):
            raise c.UsageError(
                f"--controller {spec}: give ctc, pcwo, pc or FILE.py:NAME (a ControlLaw of your own file)"
            )
        if args.param:
            raise c.UsageError(
                "--param sets a parameter of a ControlLaw from FILE.py:NAME; the paper's laws take their own gain flags"
            )
        return spec
    import os

    from rprs.control.laws import ControlLaw
    from rprs.util.files import Untrusted, open_trusted_dir, read_trusted

    file, _, name = spec.rpartition(":")
    path = Path(file)
    try:
        fd = open_trusted_dir(path.parent if str(path.parent) else Path("."), what=str(path.parent))
        try:
            source = read_trusted(fd, path.name)
        finally:
            os.close(fd)
    except Untrusted as e:
        raise c.UsageError(f"--controller {spec}: {path} {e.reason}: only your own law files are run") from None
    except FileNotFoundError:
        raise c.UsageError(f"--controller {spec}: no such file {path}") from None
    except OSError as e:
        raise c.UsageError(f"--controller {spec}: cannot read {path}: {e.strerror or e}") from None
    namespace: dict = {"__name__": f"rprs_user_law_{path.stem}", "__file__": str(path)}
    try:
        exec(compile(source, str(path), "exec"), namespace)  # noqa: S102 - the user's own file, checked above
    except Exception as e:  # noqa: BLE001 - the user's code: its error, in one line
        raise c.UsageError(f"--controller {spec}: running {path} raised {type(e).__name__}: {e}") from None
    law = namespace.get(name)
    if not isinstance(law, ControlLaw):
        found = sorted(k for k, v in namespace.items() if isinstance(v, ControlLaw))
        raise c.UsageError(
            f"--controller {spec}: {path} defines no ControlLaw {name!r}"
            + (f" (it defines {', '.join(found)})" if found else "")
        )
    if args.param:
        values = {}
        for item in args.param:
            key, eq, text = item.partition("=")
            try:
                values[key.strip()] = [float(v) for v in text.split(",")] if eq else None
            except ValueError:
                values[key.strip()] = None
            if values[key.strip()] is None:
                raise c.UsageError(f"--param {item}: give NAME=VALUE or NAME=V1,V2,...")
        law = c.usage(law.with_defaults, **values)
    return law


def _exported_laws(folder) -> list[str]:
    from rprs.control.export import exported_laws

    return exported_laws(folder)


def law_name(law) -> str:
    """The name of a law as ``control_law`` gives it (a paper's name, or a ControlLaw's own)."""
    return law if isinstance(law, str) else law.name


__all__ = ["PAPER", "add_controller", "control_law", "is_file_law", "law_name"]
