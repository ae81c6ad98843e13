"""Writing study results so that an interrupted run never leaves a half-written file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_text(path: Path, text: str) -> Path:
    """Write to a temporary file beside path, then rename it into place (atomic)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_figure(fig, path: Path, dpi: int = 120) -> Path:
    """Save a matplotlib figure atomically, then close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        plt.close(fig)
    return path


def markdown_table(df, floatfmt: str = ".4g") -> str:
    """A pandas DataFrame as a GitHub Markdown table, without the tabulate dependency."""
    cols = list(df.columns)

    def cell(v):
        if isinstance(v, float):
            return format(v, floatfmt)
        return str(v)

    lines = ["| " + " | ".join(map(str, cols)) + " |", "| " + " | ".join("---" for _ in cols) + " |"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def run_study(main, doc: str, name: str, workers: bool = False, interrupted: str | None = None) -> None:
    """The command line of a study: --out, --quick (and --workers); Ctrl-C exits cleanly."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog=f"python -m studies.{name}", description=doc,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="results", help="output folder (default results/)")
    ap.add_argument("--quick", action="store_true", help="a reduced run that finishes in well under a minute")
    if workers:
        ap.add_argument("--workers", type=int, help="processes (default: all cores)")
    a = ap.parse_args()
    extra = {"workers": a.workers} if workers else {}
    try:
        main(a.out, "quick" if a.quick else "full", **extra)
    except KeyboardInterrupt:
        sys.exit(f"\n{name}: interrupted; " + (interrupted or "files already written are complete, the rest "
                                                             "were not started"))
