"""Nothing lost (issue 21): --out never replaces what is not a regular file, an interrupt stops the run
and replaces nothing, a run that does not succeed leaves its result beside the earlier one, a front
folder is written whole, the JSON says ok: false on every failure, --help/--version speak JSON, and
IPv6 scheduler addresses work."""

import os
import signal
import socket
import stat
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, errors, push_out_path, rprs, strict_json
from rprs.util import files, runtime
from rprs.util.files import RefusedTarget, incomplete_name, staged, staged_dir

POSE = ["--pose", "0.05", "0", "0.2", "0", "0", "0"]


def _no_temporaries(folder: Path) -> bool:
    return not [p for p in folder.iterdir() if p.name.startswith(".")]


# ----------------------------------------------------------------------------- targets that are no file


def _special(kind: str, where: Path) -> Path:
    p = where / kind
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "link-to-stdout":
        os.symlink("/proc/self/fd/1", p)
    elif kind == "link-to-file":
        (where / "real").write_text("real\n")
        os.symlink(where / "real", p)
    elif kind == "device":
        if os.getuid() != 0:
            pytest.skip("only root can make a device node")
        os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a private /dev/null
    return p


KINDS = ["fifo", "link-to-stdout", "link-to-file", "device"]


@pytest.mark.parametrize("kind", KINDS)
def test_a_target_that_is_no_regular_file_is_refused_and_left_alone(tmp_path, kind):
    p = _special(kind, tmp_path)
    before = os.lstat(p)
    for check in (files.check_writable_file, files.check_writable_dir):
        with pytest.raises(RefusedTarget, match="not a regular file or folder"):
            check(p)
    with pytest.raises(RefusedTarget):
        files.write_text(p, "new\n")
    r = rprs("export", "--out", p)
    assert r.returncode == 2 and len(errors(r)) == 1 and "not a regular file" in r.stderr, r.stderr
    after = os.lstat(p)
    assert (after.st_mode, after.st_ino) == (before.st_mode, before.st_ino)  # the very same node
    assert _no_temporaries(tmp_path)


def test_out_dev_null_never_replaces_dev_null():
    if os.getuid() != 0:
        pytest.skip("only root can replace /dev/null; as another user the rename fails anyway")
    before = os.stat("/dev/null")
    for args in (("export", "--out", "/dev/null"), ("optimize", "--workspace", "W1", "--out", "/dev/null")):
        r = rprs(*args, "--json")
        assert r.returncode == 2 and "character device" in r.stderr, r.stderr
        assert strict_json(r.stdout)["ok"] is False
        after = os.stat("/dev/null")
        assert stat.S_ISCHR(after.st_mode) and after.st_rdev == before.st_rdev and after.st_ino == before.st_ino


def test_a_symlink_planted_during_the_write_is_not_replaced(tmp_path):
    target = tmp_path / "out.csv"
    with pytest.raises(RefusedTarget, match="symbolic link"):
        with staged(target) as tmp:
            tmp.write_text("result\n")
            os.symlink("/proc/self/fd/1", target)  # planted while the run was going
    assert target.is_symlink() and os.readlink(target) == "/proc/self/fd/1"
    assert _no_temporaries(tmp_path)
    (tmp_path / "real").mkdir()
    link = tmp_path / "folder"
    os.symlink(tmp_path / "real", link)
    with pytest.raises(RefusedTarget):
        with staged_dir(link) as tmp:
            (tmp / "a").write_text("a")
    assert link.is_symlink() and _no_temporaries(tmp_path)


# ----------------------------------------------------------------------------- interrupts


@pytest.fixture
def handlers(monkeypatch):
    """rprs's SIGINT/SIGTERM handlers in this process, undone after the test."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(runtime, "_interrupted", False)
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)
    runtime.install_interrupt_handlers()
    yield
    for s, h in saved.items():
        signal.signal(s, h)


class _Late:
    """An object whose destructor gets the SIGTERM: Python swallows the KeyboardInterrupt raised there."""

    def __del__(self):
        os.kill(os.getpid(), signal.SIGTERM)


def _swallowed_sigterm():
    x = _Late()
    del x


@pytest.mark.parametrize("streamed", [True, False])
def test_a_swallowed_interrupt_stops_the_run_at_the_next_chunk_and_replaces_nothing(tmp_path, handlers, streamed):
    from rprs.control import Circle, simulate

    out = tmp_path / "run.csv"
    out.write_text("earlier result\n")
    done = []

    def progress(k, n):
        done.append(k)
        if len(done) == 1:
            _swallowed_sigterm()
            assert runtime.interrupted()  # the signal came, and nothing raised here

    with pytest.raises(KeyboardInterrupt):
        simulate(Circle(), "pc", duration=5.0, out=out if streamed else None, progress=progress)
    assert done == [1000]  # not one chunk more
    assert out.read_text() == "earlier result\n" and _no_temporaries(tmp_path)
    # Whatever comes after the interrupt replaces nothing either.
    with pytest.raises(KeyboardInterrupt):
        files.write_text(out, "late\n")
    with pytest.raises(KeyboardInterrupt):
        with staged_dir(tmp_path / "folder") as tmp:
            (tmp / "a").write_text("a")
    assert out.read_text() == "earlier result\n" and not (tmp_path / "folder").exists()
    files.write_text(incomplete_name(out), "what it has\n")  # beside it, under its incomplete name, it may
    assert incomplete_name(out).read_text() == "what it has\n"


def test_sigterm_at_any_moment_of_simulate_exits_130_and_keeps_the_earlier_csv(tmp_path):
    earlier = "t,x\n0,1\n"
    (tmp_path / "polygon_pc.csv").write_text(earlier)
    for delay in (0.25, 0.4, 0.55, 0.7, 0.85, 1.0):
        p = subprocess.Popen(
            [sys.executable, "-m", "rprs.cli", "simulate", "--path", "polygon", "--controller", "pc"]
            + ["--out", str(tmp_path)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        time.sleep(delay)
        p.send_signal(signal.SIGTERM)
        try:  # the whole run takes over 20 s on this machine; an interrupt stops it within about a second
            out, err = p.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
            raise AssertionError(f"SIGTERM at {delay} s: still running 15 s later") from None
        assert p.returncode == 130, (delay, err)
        assert "Traceback" not in err, err
        assert (tmp_path / "polygon_pc.csv").read_text() == earlier, delay
        assert {f.name for f in tmp_path.iterdir()} <= {"polygon_pc.csv", "polygon_pc.incomplete.csv"}


# ----------------------------------------------------------------------------- a run that does not succeed


@pytest.mark.parametrize("streamed", [True, False])
def test_a_guard_stopped_run_leaves_the_earlier_csv_and_its_rows_beside_it(tmp_path, streamed):
    import pandas as pd

    from rprs.control import Disturbances, simulate

    out = tmp_path / "run.csv"
    out.write_text("earlier result\n")
    r = simulate(push_out_path(), "ctc", disturbances=Disturbances.off(), out=out if streamed else None)
    assert not r.completed
    if not streamed:
        r.csv = str(r.to_csv(out))
    part = incomplete_name(out)
    assert r.csv == str(part) == str(tmp_path / "run.incomplete.csv")
    assert out.read_text() == "earlier result\n"
    assert len(pd.read_csv(part)) == r.steps > 0
    s = r.summary()
    assert s["csv"] is None and s["incomplete_csv"] == str(part) and "replaced no earlier" in s["csv_null_reason"]
    assert _no_temporaries(tmp_path)


def test_a_guard_stopped_simulate_says_where_its_rows_went(tmp_path):
    earlier = "t,x\n" + "".join(f"{i},0\n" for i in range(100))
    (tmp_path / "circle_pc.csv").write_text(earlier)
    r = rprs(
        *("simulate", "--path", "circle", "--controller", "pc", "--plant", "mujoco", "--no-noise"),
        *("--duration", "6", "--out", tmp_path, "--json"),
        cwd=tmp_path,  # MuJoCo may leave its log file in the working folder
    )
    assert r.returncode == 1, r.stderr
    out = strict_json(r.stdout)
    part = tmp_path / "circle_pc.incomplete.csv"
    assert out["ok"] is False and out["exit"] == 1 and "forward singularity" in out["error"]
    assert out["csv"] is None and out["incomplete_csv"] == str(part)
    assert (tmp_path / "circle_pc.csv").read_text() == earlier
    assert len(part.read_text().splitlines()) == out["steps"] + 1
    assert "was not replaced" in r.stderr and str(part) in r.stderr


def test_optimize_leaves_an_uncertified_design_beside_out(tmp_path, monkeypatch, capsys):
    from rprs.cli import main
    from rprs.design import sizing

    real = sizing.optimize
    monkeypatch.setattr(sizing, "optimize", lambda *a, **k: replace(real(*a, **k), certified=False))
    out = tmp_path / "design.json"
    out.write_text('{"earlier": true}\n')
    args = ["optimize", "--workspace", "W1", "--pop", "8", "--generations", "10", "--quiet", "--out", str(out)]
    code = main([*args, "--json"])
    got = strict_json(capsys.readouterr().out)
    part = tmp_path / "design.incomplete.json"
    assert code == 1 and got["ok"] is False and got["error"]
    assert got["design_file"] is None and got["incomplete_design_file"] == str(part)
    assert out.read_text() == '{"earlier": true}\n'
    from rprs.dynamics.designfile import DesignFile

    assert DesignFile.load(part).geometry.r == pytest.approx(got["r"])


def test_a_failure_after_the_json_was_made_still_says_ok_false(tmp_path, monkeypatch, capsys):
    from rprs.cli import main
    from rprs.design.sizing import SizingResult

    def full_disk(self, path, inertia=None):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(SizingResult, "save", full_disk)
    out = tmp_path / "design.json"
    code = main(["optimize", "--workspace", "W1", "--pop", "8", "--generations", "10", "--quiet", "--out", str(out)])
    assert code == 3
    code = main(
        ["optimize", "--workspace", "W1", "--pop", "8", "--generations", "10", "--quiet", "--out", str(out), "--json"]
    )
    got = strict_json(capsys.readouterr().out.splitlines()[-1])
    assert code == 3 and got["ok"] is False and got["exit"] == 3 and "No space left" in got["error"]
    assert got["certified"] is True and "design_file" not in got  # the numbers stay, but not as a success
    assert not out.exists()


def test_an_exception_after_the_command_made_its_json_turns_it_into_a_failure(monkeypatch, capsys):
    from rprs.cli import _common, main

    real = _common.emit

    def emit_then_fail(*a, **k):
        real(*a, **k)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(_common, "emit", emit_then_fail)
    code = main(["ik", *POSE, "--json"])
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert code == 3 and len(lines) == 1  # one object, not a success and then an error
    got = strict_json(lines[0])
    assert got["ok"] is False and got["exit"] == 3 and "No space left" in got["error"] and "q" in got


# ----------------------------------------------------------------------------- fronts


def _front(n: int):
    from rprs.design.pareto import FrontPoint, ParetoResult

    front = [
        FrontPoint(np.array([0.2 + 0.01 * i, 0.5, 0.6]), {"size": 1.3 + 0.01 * i, "margin": 0.1 - 0.01 * i}, True)
        for i in range(n)
    ]
    return ParetoResult(("size", "margin"), front, 0.5, np.array([2.0, 0.0]), 10, 0.1, 1, [], "ok", 1)


def test_a_front_folder_is_written_whole_with_no_stale_files(tmp_path, monkeypatch):
    from rprs.design import pareto
    from rprs.dynamics.designfile import DesignFile

    folder = tmp_path / "front"
    _front(3).save(folder)
    assert {p.name for p in folder.iterdir()} == {"front.csv", "front.png", *(f"design_0{i}.json" for i in range(3))}
    written = _front(1).save(folder)
    assert {p.name for p in folder.iterdir()} == {"front.csv", "front.png", "design_00.json"}
    assert sorted(written) == sorted(folder.iterdir()) and _no_temporaries(tmp_path)
    # A write that fails leaves the earlier front as it was.
    before = {p.name: p.read_bytes() for p in folder.iterdir()}

    def full_disk(self, path):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(DesignFile, "save", full_disk)
    with pytest.raises(OSError):
        _front(2).save(folder)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before and _no_temporaries(tmp_path)
    # A folder of other files is never swept away with a front.
    (folder / "notes.txt").write_text("mine")
    monkeypatch.undo()
    with pytest.raises(ValueError, match="notes.txt"):
        _front(1).save(folder)
    assert (folder / "notes.txt").read_text() == "mine"
    with pytest.raises(ValueError, match="current folder"):
        monkeypatch.chdir(folder)
        pareto.check_front_folder(".")


# ----------------------------------------------------------------------------- studies


def test_a_study_that_does_not_end_well_replaces_no_earlier_result(tmp_path):
    script = (
        "import sys\n"
        "from studies._io import run_study, write_text\n"
        "mode = sys.argv.pop()\n"
        "def main(out, budget):\n"
        "    write_text(out + '/table.csv', 'new,partial\\n')\n"
        "    if mode == 'fail':\n"
        "        raise RuntimeError('broke half-way')\n"
        "run_study(main, 'test', 'probe')\n"
    )
    (tmp_path / "table.csv").write_text("earlier,result\n")
    r = subprocess.run(
        [sys.executable, "-c", script, "--out", str(tmp_path), "fail"], cwd=ROOT, capture_output=True, text=True
    )
    assert r.returncode == 3 and "table.incomplete.csv" in r.stderr, r.stderr
    assert (tmp_path / "table.csv").read_text() == "earlier,result\n"
    assert (tmp_path / "table.incomplete.csv").read_text() == "new,partial\n"
    r = subprocess.run(
        [sys.executable, "-c", script, "--out", str(tmp_path), "ok"], cwd=ROOT, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "table.csv").read_text() == "new,partial\n" and not (tmp_path / "table.incomplete.csv").exists()


# ----------------------------------------------------------------------------- --help, --version, IPv6


def test_help_and_version_with_json_print_one_json_object():
    from importlib.metadata import version

    r = rprs("--version", "--json")
    assert r.returncode == 0 and strict_json(r.stdout) == {"ok": True, "version": version("rprs")}
    for args in (("--help", "--json"), ("simulate", "--help", "--json")):
        r = rprs(*args)
        got = strict_json(r.stdout)
        assert r.returncode == 0 and got["ok"] is True and got["help"].startswith("usage: rprs"), args
    assert "--controller" in got["help"]


def test_an_ipv6_scheduler_address_is_taken():
    from rprs.util.parallel import SchedulerError, parse_scheduler

    assert parse_scheduler("tcp://[::1]:8786") == ("tcp", "tcp://[::1]:8786")
    assert parse_scheduler(" tcp://[fe80::1%eth0]:8786 ") == ("tcp", "tcp://[fe80::1%eth0]:8786")
    for bad in ("tcp://::1:8786", "tcp://[::1]", "tcp://[not-an-address]:8786", "tcp://[::1]:99999"):
        with pytest.raises(SchedulerError):
            parse_scheduler(bad)


def test_the_probe_reaches_an_ipv6_peer():
    pytest.importorskip("distributed", reason="needs Dask (pip install 'rprs[dask]')")
    if not socket.has_ipv6:
        pytest.skip("this machine has no IPv6")
    server = socket.socket(socket.AF_INET6)
    try:
        server.bind(("::1", 0))
    except OSError as e:
        pytest.skip(f"no IPv6 loopback here ({e})")
    server.listen(4)
    address = f"tcp://[::1]:{server.getsockname()[1]}"
    stop = threading.Event()

    def serve():  # an HTTP server: it answers, but not in Dask's protocol
        server.settimeout(0.2)
        conns = []
        while not stop.is_set():
            try:
                c, _ = server.accept()
            except TimeoutError:
                continue
            conns.append(c)
            c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 4)
        for c in conns:
            c.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        r = rprs("optimize", "--workspace", "W1", "--scheduler", address, "--json", timeout=60)
    finally:
        stop.set()
        thread.join()
        server.close()
    # It got past the address and asked the peer: the refusal is about the peer, not the address.
    assert r.returncode == 2 and "not a Dask scheduler" in r.stderr and address in r.stderr, r.stderr
    assert strict_json(r.stdout)["exit"] == 2
