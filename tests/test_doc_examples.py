"""Every example of README.md and docs/*.md runs as a test, and prints what the docs say it prints.

**Collection.** Sybil (``sybil.parsers.markdown``) parses each document; every fenced block
in ``console``, ``bash`` or ``python`` is one example, and one test, in document order
(``test_example[README.md:51]``: the file and the line of the block's opening fence). Other
fences (``json``, plain) are not examples. An HTML comment directly above a block, with
nothing but blank lines between, changes how it runs:

    <!-- docs-test: skip: WHY -->   never run here; WHY (required) is the skip's reason
    <!-- docs-test: slow -->        marked ``slow``: left out by default, run by ``pytest -m slow``

A marker anywhere else, an unknown one and a skip without a reason fail
``test_every_block_is_collected``, which also counts the fences of each file on its own, so
that no block goes uncollected. (Sybil's own pytest plugin collects the files pytest visits,
and ``testpaths`` keeps pytest in ``tests/``; its ``skip`` directive acts when the examples run,
too late to mark a test slow. So this module takes Sybil's examples and parametrises one test
over them, reading the markers when it collects.)

**Where they run.** Each document has one working folder for the whole session, a temporary
folder holding a copy of ``docs/examples/`` and an empty ``results/``. Its examples run there in
document order, so that a command reads what an earlier one wrote, and its ``python`` blocks
share one namespace (Sybil's ``PythonEvaluator``) with matplotlib's Agg backend. A test whose
earlier examples have not run (a ``-k`` selection, ``-m slow``) runs them first, as setup. A
block that is not slow runs only the earlier blocks that are not slow either: it must not read
what a slow block writes (mark it slow too).

**Console blocks.** A line ``$ CMD`` is a command, run by ``bash -o pipefail -c CMD`` with the
installed ``rprs`` (the one beside this Python) first on ``PATH``; a line ending in ``\\``
continues on the next one. The lines after a command, up to the next ``$``, are its expected
output: each must match a whole line of what the command printed (stdout, then stderr), in
order, though not every printed line need be shown. ``...`` in an expected line stands for any
text (a number beside it still matches only as a whole number), and a line of ``...`` alone for
lines left out. **Exit codes**: a command must exit 0,
unless a shell comment on it says ``exits N`` (``$ rprs optimize --workspace W3  # exits 1:
d_max < 1 m binds``). A ``bash`` block is commands only: each line (bar comments) is one, and
must exit 0.

**Normalised**, in the expected and the printed lines alike, and nothing else, so that any
other change (a number, a word) fails:

- runs of blanks become one blank, and blanks at either end of a line go (columns are aligned
  with blanks);
- wall times: the number in ``in 1.14 s``, ``elapsed 3 s``, ``about 2 s``, ``took 5 ms`` (also
  ``ms``, ``µs``, ``us``, ``min``) and the GA's ``... generations, 1.2 s`` and
  ``... evaluations, 1.2 s``;
- paths: the working folder's (``/tmp/.../results/x`` -> ``results/x``), any other under the
  temporary folder (-> ``<tmp>``), the compile cache (-> ``<cache>``).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from sybil import Document, Example, Sybil
from sybil.example import SybilFailure
from sybil.parsers.markdown import CodeBlockParser, PythonCodeBlockParser

from conftest import ROOT

DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LANGUAGES = ("console", "bash", "python")
TIMEOUT = 1800  # s a command: far beyond the slowest (a hang fails; a slow machine does not)

MARKER = re.compile(r"<!--\s*docs-test:(?P<args>.*?)-->", re.DOTALL)
FENCE_LINE = re.compile(r"^[ \t]*(?:[-*+][ \t]+)?(`{3,}|~{3,})[ \t]*([^`\s]*)[ \t]*$")
EXITS = re.compile(r"\bexits (\d+)\b")

WALL_TIMES = (
    re.compile(r"\b(in|elapsed|about|took) \d+(?:\.\d+)? ?(s|ms|µs|us|min)\b"),
    re.compile(r"\b(generations,|evaluations,) \d+(?:\.\d+)? (s)\b"),
)


# ----------------------------------------------------------------------------- console blocks


@dataclass
class Command:
    """One ``$`` line of a console block (or one line of a bash block) and what it must print."""

    line: int  # in the document
    text: str  # as bash gets it
    exit: int
    expected: list[str] = field(default_factory=list)


def shell_comments(text: str) -> list[str]:
    """The comments of a shell command line: from an unquoted ``#`` at a word's start to the end of its line."""
    out, quote, i = [], "", 0
    while i < len(text):
        ch = text[i]
        if quote:
            if ch == "\\" and quote == '"':
                i += 1
            elif ch == quote:
                quote = ""
        elif ch == "\\":
            i += 1
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or text[i - 1].isspace()):
            end = text.find("\n", i)
            end = len(text) if end < 0 else end
            out.append(text[i + 1 : end])
            i = end
        i += 1
    return out


def expected_exit(text: str) -> int:
    codes = [int(m.group(1)) for c in shell_comments(text) for m in EXITS.finditer(c)]
    if len(codes) > 1:
        raise ValueError(f"more than one exit code in the comment of {text!r}")
    return codes[0] if codes else 0


def parse_console(source: str, first_line: int, prompt: bool = True) -> list[Command]:
    """The commands of a console block (``prompt``) or of a bash block, with their expected output lines."""
    commands: list[Command] = []
    lines = source.splitlines()
    k = 0
    while k < len(lines):
        raw, at = lines[k], first_line + k
        k += 1
        is_command = raw.startswith("$ ") or raw == "$" if prompt else raw.strip() and not raw.lstrip().startswith("#")
        if not is_command:
            if not prompt or not raw.strip():
                continue
            if not commands:
                raise ValueError(f"line {at}: output before the first command ({raw!r}); a command starts with '$ '")
            commands[-1].expected.append(raw)
            continue
        text = raw[2:] if prompt else raw
        while text.endswith("\\") and k < len(lines):
            text += "\n" + lines[k]
            k += 1
        commands.append(Command(at, text, expected_exit(text)))
    return commands


def _path_rules(cwd: Path) -> list[tuple[re.Pattern[str], str]]:
    from rprs.dynamics.codegen import cache_dir

    rules = []
    for folder in dict.fromkeys((str(cwd), str(cwd.resolve()))):
        rules.append((re.compile(re.escape(folder.rstrip("/")) + r"/?"), ""))
    for folder, name in ((str(cache_dir()), "<cache>"), (tempfile.gettempdir(), "<tmp>")):
        rules.append((re.compile(re.escape(folder.rstrip("/")) + r"(?:/[^\s'\",:;)]*)?"), name))
    return rules


def without_wall_times(text: str) -> str:
    """``text`` with the number of each wall time (module docstring) replaced by ``<time>``."""
    for pattern in WALL_TIMES:
        text = pattern.sub(r"\1 <time> \2", text)
    return text


def normalise(line: str, rules: list[tuple[re.Pattern[str], str]]) -> str:
    """A line as compared: its wall times, temporary paths and runs of blanks made alike (module docstring)."""
    for pattern, repl in rules:
        line = pattern.sub(repl, line)
    return " ".join(without_wall_times(line).split())


def pattern_of(expected: str) -> re.Pattern[str]:
    """An expected line as a pattern for a whole printed line: ``...`` is any text, the rest literal. A number
    beside a ``...`` is still the whole number: ``0.44...`` does not match 0.444, nor ``...41.5`` -41.5."""
    parts = expected.split("...")
    out = []
    for k, part in enumerate(parts):
        text = re.escape(part)
        if k > 0 and part[:1].isdigit():
            text = r"(?<![\d.\-])" + text
        if k < len(parts) - 1 and part[-1:].isdigit():
            text += r"(?!\d)"
        out.append(text)
    return re.compile(".*".join(out))


def missing_lines(expected: list[str], printed: list[str]) -> list[str]:
    """The expected lines not found, in order, among the (normalised) printed lines: the earliest match each,
    which finds an order if there is one."""
    at, missing = 0, []
    for line in expected:
        if line.strip(" .") == "":  # "..." alone: lines left out
            continue
        pattern = pattern_of(normalise(line, []))
        for k in range(at, len(printed)):
            if pattern.fullmatch(printed[k]):
                at = k + 1
                break
        else:
            missing.append(line)
    return missing


def environment() -> dict[str, str]:
    bindir = str(Path(sys.executable).parent)  # where this Python's pip put the rprs command
    return {**os.environ, "PATH": bindir + os.pathsep + os.environ.get("PATH", ""), "MPLBACKEND": "Agg"}


def run_commands(commands: list[Command], cwd: Path) -> str | None:
    """Run each command in turn in ``cwd``; None when all print and exit as expected, else what differs."""
    rules = _path_rules(cwd)
    env = environment()
    for cmd in commands:
        r = subprocess.run(
            ["bash", "-o", "pipefail", "-c", cmd.text],
            cwd=cwd,
            env=env,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
        )
        printed = [normalise(x, rules) for x in (r.stdout + r.stderr).splitlines()]
        problems = []
        if r.returncode != cmd.exit:
            problems.append(
                f"it exited {r.returncode}, not {cmd.exit}"
                + ("" if cmd.exit else " (a comment '# exits N' on the command says when it should not exit 0)")
            )
        missing = missing_lines(cmd.expected, printed)
        if missing:
            problems.append("these lines were not printed, in this order:\n" + "\n".join(f"    {x}" for x in missing))
        if problems:
            shown = "\n".join(f"    {x}" for x in printed) or "    (nothing)"
            what = "\n  ".join(problems)
            return f"line {cmd.line}: $ {cmd.text}\n  {what}\n  it printed (normalised):\n{shown}"
    return None


def _block_line(example: Example) -> int:
    return example.line + example.parsed.line_offset + 1  # the first line inside the fence


def evaluate_console(example: Example) -> str | None:
    return run_commands(parse_console(example.parsed, _block_line(example)), Path.cwd())


def evaluate_bash(example: Example) -> str | None:
    return run_commands(parse_console(example.parsed, _block_line(example), prompt=False), Path.cwd())


SYBIL = Sybil(
    parsers=[
        CodeBlockParser("console", evaluate_console),
        CodeBlockParser("bash", evaluate_bash),
        PythonCodeBlockParser(),  # Sybil's PythonEvaluator; doctest examples (>>>) too
    ]
)


# ----------------------------------------------------------------------------- markers and collection


@dataclass
class Block:
    """One example of a document, with what its marker says."""

    document: DocRun
    index: int
    example: Example
    language: str
    slow: bool = False
    skip: str | None = None

    @property
    def name(self) -> str:
        return f"{self.document.path.relative_to(ROOT)}:{self.example.line}"


@dataclass
class DocRun:
    """A document's examples and the state they share: the working folder, and which have run."""

    path: Path
    blocks: list[Block] = field(default_factory=list)
    markers: list[tuple[int, str]] = field(default_factory=list)  # (line, problem) of markers that are wrong
    workdir: Path | None = None
    ran: dict[int, str | None] = field(default_factory=dict)  # index -> None (passed) or what failed


def _marker_options(args: str) -> tuple[bool, str | None, str | None]:
    """(slow, skip reason, problem) of a marker's text after ``docs-test:``."""
    kind, _, rest = args.strip().partition(":")
    kind, rest = kind.strip(), " ".join(rest.split())
    if kind == "slow":
        return True, None, None
    if kind == "skip":
        return False, rest or None, None if rest else "a skip must say why: <!-- docs-test: skip: WHY -->"
    return False, None, f"unknown marker {args.strip()!r}: docs-test: slow, or docs-test: skip: WHY"


def parse_document(path: Path) -> DocRun:
    doc = DocRun(path)
    document: Document = SYBIL.parse(path)
    text = document.text
    by_start = {region.start: k for k, (_, region) in enumerate(document.regions)}
    for k, example in enumerate(document.examples()):
        doc.blocks.append(Block(doc, k, example, example.region.lexemes["arguments"]))
    for m in MARKER.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        following = re.compile(r"\s*").match(text, m.end())
        assert following is not None
        start = text.rfind("\n", 0, following.end()) + 1  # the fence's line: where its region starts
        index = by_start.get(start)
        if index is None:
            doc.markers.append((line, "a docs-test marker must stand directly above a console, bash or python block"))
            continue
        slow, skip, problem = _marker_options(m.group("args"))
        if problem:
            doc.markers.append((line, problem))
        block = doc.blocks[index]
        block.slow, block.skip = block.slow or slow, skip or block.skip
    return doc


def fence_counts(text: str) -> dict[str, int]:
    """The fenced blocks of a markdown text per language, counted line by line (not by Sybil)."""
    counts = dict.fromkeys(LANGUAGES, 0)
    fence = ""
    for line in text.splitlines():
        m = FENCE_LINE.match(line)
        if not m:
            continue
        if not fence:
            fence = m.group(1)
            if m.group(2) in counts:
                counts[m.group(2)] += 1
        elif m.group(1)[0] == fence[0] and len(m.group(1)) >= len(fence) and not m.group(2):
            fence = ""
    return counts


DOCS = [parse_document(path) for path in DOCUMENTS]
BLOCKS = [b for d in DOCS for b in d.blocks]


def _params() -> Iterator[object]:
    for b in BLOCKS:
        marks: list[pytest.MarkDecorator] = []
        if b.skip:
            marks.append(pytest.mark.skip(reason=b.skip))
        if b.slow:
            marks.append(pytest.mark.slow)
        yield pytest.param(b, id=b.name, marks=marks)


@pytest.fixture(scope="module")
def workdirs(tmp_path_factory):
    """Each document's working folder: a copy of docs/examples/ and an empty results/."""

    def make(doc: DocRun) -> Path:
        if doc.workdir is None:
            where = tmp_path_factory.mktemp(doc.path.stem)
            shutil.copytree(ROOT / "docs" / "examples", where / "docs" / "examples")
            (where / "results").mkdir()
            doc.workdir = where
        return doc.workdir

    yield make
    import matplotlib.pyplot as plt

    plt.close("all")


def run_example(example: Example, cwd: Path) -> str | None:
    """Evaluate one example in ``cwd``; None when it is as the docs say, else what differs."""
    import matplotlib

    matplotlib.use("Agg")
    here = Path.cwd()
    os.chdir(cwd)
    try:
        example.evaluate()  # a Python block's own exception (an assert too) propagates, with its traceback
    except SybilFailure as e:  # what a console or bash block's evaluator found
        return str(e)
    finally:
        os.chdir(here)
        import matplotlib.pyplot as plt

        plt.close("all")
    return None


@pytest.mark.parametrize("block", list(_params()))
def test_example(block: Block, workdirs) -> None:
    doc = block.document
    cwd = workdirs(doc)
    for earlier in doc.blocks[: block.index]:
        if earlier.index in doc.ran or earlier.skip or (earlier.slow and not block.slow):
            continue
        doc.ran[earlier.index] = "it raised"  # its test was not selected: run it now, once
        doc.ran[earlier.index] = failed = run_example(earlier.example, cwd)
        if failed:
            pytest.fail(f"{earlier.name}, which runs before this example, fails:\n{failed}", pytrace=False)
    doc.ran[block.index] = "it raised"
    doc.ran[block.index] = failed = run_example(block.example, cwd)
    if failed:
        pytest.fail(failed, pytrace=False)


# ----------------------------------------------------------------------------- the collector itself


@pytest.mark.parametrize("doc", DOCS, ids=[str(d.path.relative_to(ROOT)) for d in DOCS])
def test_every_block_is_collected(doc: DocRun) -> None:
    counts = fence_counts(doc.path.read_text(encoding="utf-8"))
    collected = {lang: sum(b.language == lang for b in doc.blocks) for lang in LANGUAGES}
    assert collected == counts, f"{doc.path.name}: Sybil collected {collected}, the file has {counts}"
    assert not doc.markers, "\n".join(f"{doc.path.name}:{line}: {why}" for line, why in doc.markers)
    assert all(b.skip is None or b.skip.strip() for b in doc.blocks)


def test_the_documents_have_examples() -> None:
    assert len(BLOCKS) > 30 and {b.language for b in BLOCKS} == set(LANGUAGES)


def _block(name: str, command: str) -> Block:
    return next(b for d in DOCS for b in d.blocks if b.name.startswith(name) and f"$ {command}\n" in b.example.parsed)


def run_console_text(source: str, cwd: Path) -> str | None:
    """Parse ``source`` as the body of a console block of a document of its own, and run it in ``cwd``."""
    path = cwd / "doc.md"
    path.write_text(f"```console\n{source}```\n", encoding="utf-8")
    (example,) = SYBIL.parse(path).examples()
    return run_example(example, cwd)


def test_a_changed_number_fails(tmp_path):
    """The self-test: a real block passes as written, and fails once one printed number is changed."""
    block = _block("docs/cli.md", "rprs ik --pose 0.05 0 0.2 0 0 0")
    source = block.example.parsed
    assert "singularity measure s = 0.1787 (limit 0.05)" in source
    assert run_console_text(source, tmp_path) is None

    for changed in (
        source.replace("s = 0.1787", "s = 0.1788"),  # a value
        source.replace("0.587493", "0.587494"),  # a column of q
        source.replace("$ rprs ik --pose 0.05 0 0.2 0 0 0", "$ rprs ik --pose 0.05 0 0.2 0 0 0  # exits 1"),
    ):
        assert changed != source
        failed = run_console_text(changed, tmp_path)
        assert failed and "line 2: $ rprs ik --pose 0.05 0 0.2 0 0 0" in failed


def test_normalised_are_wall_times_and_paths_only(tmp_path):
    rules = _path_rules(tmp_path)
    printed = [
        normalise(f"120000 steps in 3.51 s; wrote {tmp_path}/results/x.csv", rules),
        normalise("  singularity  worst margin    -41.52  at t =   48.015 s", rules),
        normalise("4 evaluations, 2 generations, 1.2 s (ga)", rules),
    ]
    assert printed == [
        "120000 steps in <time> s; wrote results/x.csv",
        "singularity worst margin -41.52 at t = 48.015 s",
        "4 evaluations, 2 generations, <time> s (ga)",
    ]
    assert not missing_lines(["120000 steps in 0.7 s; ...", "singularity worst margin -41.52 at ..."], printed)
    assert missing_lines(["singularity worst margin -41.5 at ..."], printed)  # a number is all of it, not a prefix
    assert missing_lines(["singularity worst margin -41.52 at t = 48.016 s"], printed)  # t is no wall time
    assert missing_lines(["singularity ...", "120000 steps in ..."], printed)  # in order
    assert missing_lines(["singularity worst margin -41.5..."], printed)  # a number beside ... is still whole
    assert missing_lines(["singularity worst margin ...41.52 at ..."], printed)
    assert parse_console("$ a  # exits 1: why\n$ b '# exits 2'\n$ c \\\n  d\nout\n", 1) == [
        Command(1, "a  # exits 1: why", 1),
        Command(2, "b '# exits 2'", 0),
        Command(3, "c \\\n  d", 0, ["out"]),
    ]


def test_markers_are_checked(tmp_path):
    """A marker that stands above no block, an unknown one and a skip without a reason are each an error."""
    path = tmp_path / "doc.md"
    path.write_text(
        "<!-- docs-test: slow -->\n\n```console\n$ true\n```\n\n"
        "<!-- docs-test: skip: the reason -->\n```bash\ntrue\n```\n\n"
        "<!-- docs-test: skip -->\n```python\npass\n```\n\n"
        "<!-- docs-test: fast -->\n```console\n$ true\n```\n\n"
        "<!-- docs-test: slow -->\nsome text\n\n```json\n{}\n```\n",
        encoding="utf-8",
    )
    doc = parse_document(path)
    assert [(b.language, b.slow, b.skip) for b in doc.blocks] == [
        ("console", True, None),
        ("bash", False, "the reason"),
        ("python", False, None),
        ("console", False, None),
    ]
    problems = dict(doc.markers)
    assert list(problems) == [12, 17, 22]
    assert "must say why" in problems[12] and "unknown marker" in problems[17] and "directly above" in problems[22]
    assert fence_counts(path.read_text(encoding="utf-8")) == {"console": 2, "bash": 1, "python": 1}


def test_a_python_block_that_raises_fails(tmp_path):
    path = tmp_path / "doc.md"
    path.write_text("```python\nx = 1\n```\n\n```python\nassert x == 2, 'x is not 2'\n```\n", encoding="utf-8")
    first, second = SYBIL.parse(path).examples()  # one namespace: the second block sees x
    assert run_example(first, tmp_path) is None
    with pytest.raises(AssertionError, match="x is not 2"):
        run_example(second, tmp_path)
