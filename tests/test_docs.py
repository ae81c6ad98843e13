"""The documentation: the tutorial runs and says what the code does, and the site builds in strict mode.

The tutorial's source is docs/tutorial.py (jupytext, percent format); docs/tutorial.ipynb is
generated from it, executed, by ``python docs/make_tutorial.py``. Here the notebook is
generated again from the source and executed in a fresh kernel; the numbers its cells
print are checked against what can be derived or is known (SPEC's check values, the
certified W1 optimum, MuJoCo against the CasADi plant), and so are those of the committed
notebook, which the site shows; its outputs must also be those of the fresh run, cell by cell,
but for wall times and memory addresses (else: ``python docs/make_tutorial.py``). These tests
need the docs extra (pip install -e ".[docs]"); without it they are skipped with a message.
"""

from __future__ import annotations

import base64
import copy
import html
import importlib
import os
import re
import runpy
import subprocess
import sys

import pytest
from test_doc_examples import without_wall_times

from conftest import ROOT

NEEDS = "the docs extra is not installed (pip install -e '.[docs]')"
DOCS = ROOT / "docs"

# SPEC section 9: q at mu = (0.05, 0, 0.2, 0, 0, 0) on paper-W3.
Q_CHECK = (0.0, 1.256781943, -1.256781943, 0.587493400, 0.531768609, 0.531768609)
W1_SIZE = 0.95641  # m, r + l + d_max of the certified W1 optimum (rprs optimize --workspace W1)


def _tools():
    pytest.importorskip("jupytext", reason=NEEDS)
    pytest.importorskip("nbclient", reason=NEEDS)
    pytest.importorskip("ipykernel", reason=NEEDS)
    return pytest.importorskip("nbformat", reason=NEEDS)


@pytest.fixture(scope="module")
def make():
    _tools()
    return runpy.run_path(str(DOCS / "make_tutorial.py"))


@pytest.fixture(scope="module")
def committed():
    nbformat = _tools()
    return nbformat.read(DOCS / "tutorial.ipynb", as_version=4)


@pytest.fixture(scope="module")
def executed(make):
    """The notebook generated from docs/tutorial.py and run top to bottom (raises on a failing cell)."""
    return make["execute"](copy.deepcopy(make["from_source"]()))


def cells(nb):
    return [(c.cell_type, c.source) for c in nb.cells]


def stdout(nb) -> str:
    return "".join(
        o.get("text", "")
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.output_type == "stream" and o.get("name") == "stdout"
    )


def figures(nb) -> int:
    return sum(
        "image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
    )


def number(text: str, pattern: str) -> float:
    m = re.search(pattern, text)
    assert m, f"the tutorial no longer prints a line matching {pattern!r}"
    return float(m.group(1))


def check_numbers(nb) -> None:
    """What the tutorial's cells state, against what it must be."""
    out = stdout(nb)
    assert not [o for c in nb.cells for o in c.get("outputs", []) if o.output_type == "error"]

    # IK: SPEC's check value, printed to 9 decimals.
    m = re.search(r"q = \[([^\]]*)\]", out)
    assert m, "the tutorial no longer prints q"
    q = [float(v) for v in m.group(1).split()]
    assert q == pytest.approx(Q_CHECK, abs=2e-9)
    assert "s at home = 1.000" in out
    assert "ReachError: unreachable pose: platform: forward singularity limit broken" in out

    # Sizing for the box: the paper's designs break the limits; the certified optimum.
    assert "paper-W1 on W1: broken limits ['clearance', 'singularity']" in out
    assert number(out, r"W1 size r \+ l \+ d_max = ([0-9.]+) m") == pytest.approx(W1_SIZE, rel=5e-4)
    assert "W1 design certified: True" in out
    assert number(out, r"r / \(0\.1 \* sqrt 2\) = ([0-9.]+)") > 1  # r > a sqrt 2: the singular circle is outside

    # Sizing for the polygon: paper-W3 crosses the singularity 8 times (SPEC section 6); the design none.
    m = re.search(r"crossings at t \(s\): \[([^\]]*)\]", out)
    assert m and len(m.group(1).split()) == 8
    assert "polygon design certified: True; crossings []" in out
    r_poly = number(out, r"polygon design: r = ([0-9.]+) m")
    assert r_poly > 0.05 * 2**0.5  # the polygon's corners are at |P_xy| = 0.05 sqrt 2
    assert number(out, r"polygon size r \+ l \+ d_max = ([0-9.]+) m") < W1_SIZE
    assert number(out, r"smallest s along the polygon: ([0-9.]+)") == pytest.approx(0.05, abs=1e-4)

    # Efforts: finite and modest on the design, orders of magnitude larger where paper-W3 crosses.
    torque = re.findall(r"peak torque\s+([0-9.e+-]+) N m", out)
    assert len(torque) == 2
    assert 0 < float(torque[0]) < 100 and float(torque[1]) > 1e3 * float(torque[0])

    # The closed loop, and MuJoCo within 1 % of the CasADi plant.
    assert "casadi plant: completed True, crossings []" in out
    assert "mujoco plant: completed True, crossings []" in out
    k_casadi = number(out, r"casadi plant: kappa_rms = ([0-9.]+) mm")
    k_mujoco = number(out, r"mujoco plant: kappa_rms = ([0-9.]+) mm")
    assert 0 < k_casadi < 1
    assert k_mujoco == pytest.approx(k_casadi, rel=0.01)
    assert number(out, r"mujoco plant: kappa_rms = [0-9.]+ mm, phi_rms = ([0-9.]+) deg") == pytest.approx(
        number(out, r"casadi plant: kappa_rms = [0-9.]+ mm, phi_rms = ([0-9.]+) deg"), rel=0.01
    )
    assert number(out, r"largest position difference between the plants: ([0-9.]+) um") < 10
    assert number(out, r"largest constraint violation in MuJoCo: ([0-9.]+) um") < 1

    # A law of the reader's own: on both plants within 1 %, and its exported C in the loop the same law.
    k_smc = number(out, r"sliding mode, casadi plant: completed True, kappa_rms = ([0-9.]+) mm")
    assert number(out, r"sliding mode, mujoco plant: completed True, kappa_rms = ([0-9.]+) mm") == pytest.approx(
        k_smc, rel=0.01
    )
    assert k_smc < k_casadi  # its stiffer loop tracks the polygon closer than PC
    assert re.search(
        r"the exported C law in the loop: kappa_rms = [0-9.]+ mm \(relative difference below 1e-12: True\)", out
    )

    assert figures(nb) == 3  # the s map, the closed loop, both plants


ADDRESS = re.compile(r"\b0x[0-9a-fA-F]+\b")  # a memory address (<... object at 0x7f...>)


def shown(nb) -> list[list[tuple[str, str]]]:
    """What each code cell shows, as the site renders it: its streams (consecutive chunks of one stream joined:
    how a kernel cuts them is timing), error names and messages, and each display's text and MIME types, with
    an image's pixel size in place of its bytes (those change with matplotlib's version, not with what it
    plots). Wall times (as the docs' examples normalise them) and memory addresses are made alike."""

    def alike(text: str) -> str:
        return ADDRESS.sub("0x<address>", without_wall_times(text))

    def png_size(data: str) -> str:
        head = base64.b64decode("".join(data.split())[:32])  # PNG's IHDR chunk: width and height at bytes 16-24
        return f"image/png {int.from_bytes(head[16:20], 'big')}x{int.from_bytes(head[20:24], 'big')}"

    out = []
    for c in nb.cells:
        if c.cell_type != "code":
            continue
        items: list[tuple[str, str]] = []
        for o in c.get("outputs", []):
            if o.output_type == "stream":
                if items and items[-1][0] == o.name:
                    items[-1] = (o.name, items[-1][1] + o.text)
                else:
                    items.append((o.name, o.text))
            elif o.output_type == "error":
                items.append(("error", f"{o.ename}: {o.evalue}"))
            else:
                data = o.get("data", {})
                kinds = ", ".join(png_size(v) if k == "image/png" else k for k, v in sorted(data.items()))
                items.append((o.output_type, f"{data.get('text/plain', '')} [{kinds}]"))
        out.append([(name, alike(text)) for name, text in items])
    return out


def test_committed_outputs_are_those_of_a_fresh_run(make, executed, committed, tmp_path):
    """The site shows the committed notebook's outputs: they must be what running the tutorial prints now."""
    nbformat = _tools()
    fresh = tmp_path / "tutorial.ipynb"
    make["write"](copy.deepcopy(executed), fresh)  # what python docs/make_tutorial.py would commit
    now, then = shown(nbformat.read(fresh, as_version=4)), shown(committed)
    assert len(now) == len(then), "docs/tutorial.ipynb has other cells than docs/tutorial.py"
    for k, (a, b) in enumerate(zip(then, now)):
        assert a == b, (
            f"code cell {k + 1} of docs/tutorial.ipynb shows\n{a}\nbut a fresh run of docs/tutorial.py shows\n{b}\n"
            "regenerate it: python docs/make_tutorial.py"
        )


def test_a_changed_output_is_a_difference(committed):
    """The comparison above can fail: one printed digit changed is a difference; a wall time or an address is not."""

    def edited(edit):
        nb = copy.deepcopy(committed)
        out = next(o for c in nb.cells if c.cell_type == "code" for o in c.outputs if "W1 size" in o.get("text", ""))
        out["text"] = edit(out["text"])
        return shown(nb)

    assert edited(lambda t: t.replace("= 0.95641 m", "= 0.95642 m")) != shown(committed)
    assert edited(lambda t: t + "done in 1.5 s, <Figure at 0x7f00aa>\n") == edited(
        lambda t: t + "done in 2.75 s, <Figure at 0x7f11bb>\n"
    )


def test_notebook_is_generated_from_its_source(make, committed):
    assert cells(committed) == cells(make["from_source"]()), (
        "docs/tutorial.ipynb is not the notebook of docs/tutorial.py: run python docs/make_tutorial.py"
    )


def test_tutorial_runs_and_states_what_the_code_does(executed):
    check_numbers(executed)


def test_committed_tutorial_shows_the_same_numbers(committed):
    # The site renders the committed outputs: they must be those of the code as it is.
    check_numbers(committed)


def test_docs_build_strict(tmp_path):
    pytest.importorskip("mkdocs", reason=NEEDS)
    pytest.importorskip("material", reason=NEEDS)
    pytest.importorskip("mkdocstrings_handlers.python", reason=NEEDS)
    site = tmp_path / "site"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--config-file",
            str(ROOT / "mkdocs.yml"),
            "--site-dir",
            str(site),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert r.returncode == 0, f"mkdocs build --strict failed:\n{r.stdout}\n{r.stderr}"

    # Every public name of each package has its entry in the reference.
    lazy = {"Library", "Model", "library", "model"}  # rprs.dynamics imports them on first use
    for package in ("dynamics", "design", "control"):
        page = (site / package / "index.html").read_text(encoding="utf-8")
        for name in importlib.import_module(f"rprs.{package}").__all__:
            where = (
                f"rprs.dynamics.equations.{name}"
                if package == "dynamics" and name in lazy
                else f"rprs.{package}.{name}"
            )
            assert f'id="{where}"' in page, f"{where} is missing from the {package} page"

    # Undocumented properties are API too; a dataclass's fields are in its signature, not repeated.
    control = (site / "control" / "index.html").read_text(encoding="utf-8")
    assert 'id="rprs.control.SimulationResult.kappa_rms_mm"' in control
    assert 'id="rprs.control.SimulationResult.mu_r"' not in control and "mu_r</span>" in control

    # The command-line page holds the usage of every command, generated from the parser.
    from rprs.cli import COMMANDS

    cli = html.unescape((site / "cli" / "index.html").read_text(encoding="utf-8"))
    for command in COMMANDS:
        assert f"usage: rprs {command} " in cli, f"the usage of rprs {command} is missing from the CLI page"

    tutorial = (site / "tutorial" / "index.html").read_text(encoding="utf-8")
    assert tutorial.count('src="data:image/png;base64,') == 3
    assert "W1 size r + l + d_max = 0.9564" in tutorial
    assert "Sizing for a task" in (site / "changelog" / "index.html").read_text(encoding="utf-8")


def test_prose_fields_become_descriptions():
    """The reference's griffe extension: description-on-the-name-line fields go to Description, types stay."""
    pytest.importorskip("griffe", reason=NEEDS)
    rewrite = runpy.run_path(str(DOCS / "hooks" / "griffe_prose_fields.py"))["rewrite"]
    doc = "\n".join(
        [
            "Summary.",
            "",
            "Parameters",
            "----------",
            "mu : poses, shape (..., 6) (m, rad)",
            "r : float",
            "    Platform radius, m.",
            "R : float or None",
            "    Radius, m.",
            "inertia, payload : the nominal plant",
            "    (Table 2, no payload)",
            "",
            "Returns",
            "-------",
            "dict of per-leg arrays (..., 3): ``clearance`` (m),",
            "and ``singularity``.",
        ]
    )
    types = {"inertia": "Inertia", "payload": "float"}.get
    assert rewrite(doc, types).split("\n") == [
        "Summary.",
        "",
        "Parameters",
        "----------",
        "mu",
        "    poses, shape (..., 6) (m, rad)",
        "r : float",
        "    Platform radius, m.",
        "R : float or None",
        "    Radius, m.",
        "inertia",
        "    the nominal plant",
        "    (Table 2, no payload)",
        "payload",
        "    the nominal plant",
        "    (Table 2, no payload)",
        "",
        "Returns",
        "-------",
        ":",
        "    dict of per-leg arrays (..., 3): ``clearance`` (m),",
        "    and ``singularity``.",
    ]
    assert rewrite(rewrite(doc, types), types) == rewrite(doc, types)  # griffe may load a package twice
