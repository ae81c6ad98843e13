"""Write docs/tutorial.ipynb from docs/tutorial.py (jupytext, percent format), executed.

    python docs/make_tutorial.py            # regenerate and execute; prints the time it took
    python docs/make_tutorial.py --no-write # execute only (bench.docs times it so)

The .py is the source you edit; the .ipynb is generated from it, with its outputs, and
committed, so that the documentation site shows the figures (tests/test_docs.py checks
that both hold the same cells, and executes the notebook). Needs the docs extra:
``pip install -e ".[docs]"``. On a machine whose compile cache is cold, the toolkit says
once per library that it compiles it, and where it caches it; those lines say nothing
about the tutorial and name this machine's folders, so the written notebook leaves them
out.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

DOCS = Path(__file__).resolve().parent
SOURCE = DOCS / "tutorial.py"
NOTEBOOK = DOCS / "tutorial.ipynb"
TIMEOUT = 600  # s a cell, far beyond what any cell takes: a hang fails, a slow machine does not


def from_source(source: Path = SOURCE):
    """The notebook of the jupytext source, without outputs."""
    import jupytext

    return jupytext.read(source, fmt="py:percent")


def execute(nb, cwd: Path = DOCS):
    """Run every cell in a fresh kernel of this Python, in ``cwd``; raises on the first failing cell."""
    from nbclient import NotebookClient

    NotebookClient(
        nb, timeout=TIMEOUT, kernel_name="python3", record_timing=False, resources={"metadata": {"path": str(cwd)}}
    ).execute()
    return nb


def _without_compile_messages(nb):
    for cell in nb.cells:
        kept = []
        for o in cell.get("outputs", []):
            if o.get("output_type") == "stream" and o.get("name") == "stderr":
                o["text"] = "".join(
                    ln for ln in o["text"].splitlines(keepends=True) if not ln.startswith("rprs: compiling ")
                )
                if not o["text"]:
                    continue
            kept.append(o)
        if cell.cell_type == "code":
            cell.outputs = kept
    return nb


def write(nb, path: Path = NOTEBOOK) -> None:
    import nbformat

    nb = _without_compile_messages(nb)

    tmp = path.with_suffix(".ipynb.tmp")
    nbformat.write(nb, tmp)
    tmp.replace(path)


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-write", action="store_true", help="execute it and print the time, but write nothing")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    nb = execute(from_source())
    if args.no_write:
        print(f"executed {SOURCE.name} in {time.perf_counter() - t0:.1f} s; wrote nothing")
        return 0
    write(nb)
    print(
        f"wrote {NOTEBOOK.relative_to(Path.cwd()) if NOTEBOOK.is_relative_to(Path.cwd()) else NOTEBOOK} "
        f"(executed in {time.perf_counter() - t0:.1f} s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
