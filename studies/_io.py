"""What every study shares: atomic files, Markdown tables, and its command line.

A study run from its command line (``run_study``) never replaces an earlier result unless
it succeeds: while it runs, each file it writes (``write_text``, ``save_figure``) goes
beside its name, under ``rprs.util.files.incomplete_name`` (``sensitivity.incomplete.csv``),
and only a study that ends well renames them onto their names. One that fails or is
interrupted leaves them there, says so, and leaves the earlier results as they were.
Called as a function (``main(out_dir, budget)``), a study writes its files directly.
"""

from __future__ import annotations

from pathlib import Path

from rprs.util import runtime
from rprs.util.files import atomic_write, incomplete_name, put_in_place

__all__ = ["write_text", "save_figure", "markdown_table", "run_study", "fmt", "pyplot", "headless"]

# While run_study runs a study: each file it wrote -> where it is until the study ends well.
_pending: dict[Path, Path] | None = None


def _write(path, write) -> Path:
    """``atomic_write(path, write)``, under the incomplete name while run_study runs (see the module)."""
    path = Path(path)
    if _pending is None:
        return atomic_write(path, write)
    if runtime.interrupted():  # swallowed somewhere in the study: stop at its next file, not at its end
        raise KeyboardInterrupt("interrupted")
    _pending[path] = atomic_write(incomplete_name(path), write)
    return path


def write_text(path, text: str) -> Path:
    """Write text atomically (under the incomplete name until a study run by run_study succeeds)."""
    return _write(path, lambda tmp: tmp.write_text(text))


def save_figure(fig, path: Path, dpi: int = 120) -> Path:
    """Save a matplotlib figure atomically (as ``write_text``), then close it."""
    import matplotlib.pyplot as plt

    try:
        return _write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format=Path(path).suffix[1:]))
    finally:
        plt.close(fig)


def pyplot():
    """matplotlib's pyplot (on the headless Agg backend when the study runs from its command line)."""
    import matplotlib.pyplot as plt

    return plt


def headless() -> None:
    """Draw off-screen, on matplotlib's Agg backend: a study's command line writes its figures to files."""
    import matplotlib

    matplotlib.use("Agg")


def fmt(v, spec: str = ".4g") -> str:
    """A number for a table or a sentence; None and NaN as n/a."""
    import math

    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return format(v, spec) if isinstance(v, float) else str(v)


def markdown_table(df, floatfmt: str = ".4g") -> str:
    """A pandas DataFrame as a GitHub Markdown table, without the tabulate dependency."""
    cols = list(df.columns)
    lines = ["| " + " | ".join(map(str, cols)) + " |", "| " + " | ".join("---" for _ in cols) + " |"]
    lines += ["| " + " | ".join(fmt(v, floatfmt) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def max_rel(a, b) -> float:
    """The largest |a / b - 1| over two columns."""
    return float((a / b - 1).abs().max())


def run_study(
    main,
    doc: str,
    name: str,
    workers: bool = False,
    scheduler: bool = False,
    interrupted: str | None = None,
    extra=None,
) -> None:
    """The command line of a study: --out, --quick (and --workers, --scheduler); Ctrl-C and SIGTERM exit 130.

    ``extra(parser)`` may add the study's own options; they are passed to main by name.
    """
    import argparse
    import sys

    from rprs.util.runtime import EXIT_INTERRUPTED, is_interrupt
    from rprs.util.runtime import interrupted as was_interrupted

    ap = argparse.ArgumentParser(
        prog=f"python -m studies.{name}", description=doc, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", help="output folder (default results/, or results/quick/ with --quick)")
    ap.add_argument(
        "--quick",
        action="store_true",
        help="a reduced run that finishes in about a minute or less (into results/quick/ unless --out is given)",
    )
    if workers:
        ap.add_argument("--workers", type=int, help="processes (default: all cores)")
    if scheduler:
        ap.add_argument(
            "--scheduler",
            metavar="ADDRESS",
            help="run on Dask: tcp://HOST:PORT or local:N (N worker processes for this run)",
        )
    ap.add_argument("--debug", action="store_true", help="on an internal error, print the whole traceback")
    if extra:
        extra(ap)
    a = vars(ap.parse_args())
    out, quick, debug = a.pop("out"), a.pop("quick"), a.pop("debug")
    if out is None:  # a quick run never replaces the full results
        out = "results/quick" if quick else "results"
    if a.get("workers") is not None and a["workers"] < 1:
        ap.error("--workers needs at least 1")
    if a.get("scheduler") and a.get("workers") is not None:
        ap.error("give --workers (a local process pool) or --scheduler (Dask), not both")
    if a.get("scheduler"):
        from rprs.util.parallel import parse_scheduler

        try:
            parse_scheduler(a["scheduler"])
        except ValueError as e:
            ap.error(str(e))
    from rprs.util.files import check_writable_dir

    try:
        check_writable_dir(out)
    except ValueError as e:
        ap.error(f"--out: {e}")
    from rprs.util.parallel import SchedulerError

    global _pending
    stopped = False
    _pending = {}
    headless()
    try:
        main(out, "quick" if quick else "full", **a)
        if not was_interrupted():
            for final, part in _pending.items():  # the study ended well: its files take their names
                put_in_place(part, final)
    except (KeyboardInterrupt, Exception) as e:  # noqa: BLE001 - one line for a bug, the traceback with --debug
        stopped = is_interrupt(e)
        if not stopped:
            if isinstance(e, SchedulerError):  # an address that does not answer is a bad argument: exit 2
                print(f"{ap.prog}: error: {e}", file=sys.stderr)
                sys.exit(2)
            if debug:
                raise
            print(
                f"{name}: internal error: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''} "
                f"(run again with --debug for the traceback){_left(True)}",
                file=sys.stderr,
            )
            sys.exit(3)
    if stopped or was_interrupted():
        left = _left(False)
        said = left or (interrupted or "files already written are complete, the rest were not started")
        print(f"\n{name}: interrupted; {said}", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)


def _left(clause: bool) -> str:
    """What a study that did not succeed left behind, under incomplete names ("" when nothing)."""
    parts = [str(p) for p in (_pending or {}).values() if p.exists()]
    if not parts:
        return ""
    text = f"what it had is in {', '.join(parts)}; earlier results were left as they were"
    return f"; {text}" if clause else text
