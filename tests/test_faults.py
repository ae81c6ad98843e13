"""Interrupts, signals and files: exit 130, nothing half-written, the user's umask."""

import os
import signal
import stat
import subprocess
import sys
import time

from conftest import ROOT
from rprs.util.files import atomic_write, check_writable_dir, write_text


def _umask():
    old = os.umask(0)
    os.umask(old)
    return old


def test_files_get_the_users_umask_not_0600(tmp_path):
    old = os.umask(0o027)
    try:
        f = write_text(tmp_path / "a.txt", "x")
        assert stat.S_IMODE(f.stat().st_mode) == 0o640
    finally:
        os.umask(old)
    f = write_text(tmp_path / "b.txt", "x")
    assert stat.S_IMODE(f.stat().st_mode) == 0o666 & ~_umask()


def test_a_failed_write_leaves_no_temporary(tmp_path):
    def boom(tmp):
        tmp.write_text("half")
        raise KeyboardInterrupt

    try:
        atomic_write(tmp_path / "c.txt", boom)
    except KeyboardInterrupt:
        pass
    assert list(tmp_path.iterdir()) == []


def test_an_unwritable_output_is_found_before_the_work(tmp_path):
    import pytest

    f = tmp_path / "f"
    f.write_text("")
    for bad, says in (("", "empty"), (f, "not a folder"), ("/proc/rprs-test", "cannot write")):
        with pytest.raises(ValueError, match=says):
            check_writable_dir(bad)


def _start_study(tmp_path, *args):
    return subprocess.Popen(
        [sys.executable, "-m", "studies.sensitivity", "--quick", "--workers", "1", "--out", str(tmp_path), *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for(path, timeout=120):
    end = time.time() + timeout
    while time.time() < end:
        if path.exists():
            return True
        time.sleep(0.05)
    return False


def test_sigterm_stops_a_study_with_130_and_no_half_written_file(tmp_path):
    p = _start_study(tmp_path)
    # Until the study ends well, its rows are under the incomplete name: an earlier sensitivity.csv stays.
    assert _wait_for(tmp_path / "sensitivity.incomplete.csv"), "the study never wrote its first row"
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err and "sensitivity.incomplete.csv" in err
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]  # no temporary left behind
    assert not (tmp_path / "sensitivity.csv").exists()
    rows = (tmp_path / "sensitivity.incomplete.csv").read_text().splitlines()
    assert len(rows) >= 2 and all(r.count(",") == rows[0].count(",") for r in rows)  # whole rows only


def test_sigint_during_the_imports_exits_130_in_one_line():
    # Importing the studies package first arms the handlers; the sleep stands for a slow import after it.
    p = subprocess.Popen(
        [sys.executable, "-c", "import studies, time; time.sleep(60); import studies.table1"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(2)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "Traceback" not in err and err.strip().splitlines() == ["-c: interrupted"]


def test_a_study_interrupted_by_sigint_exits_130(tmp_path):
    p = _start_study(tmp_path)
    assert _wait_for(tmp_path / "sensitivity.incomplete.csv"), "the study never wrote its first row"
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "Traceback" not in err, err


def test_the_command_line_exits_130_on_sigterm(tmp_path):
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rprs.cli",
            "simulate",
            "--path",
            "circle",
            "--controller",
            "pc",
            "--duration",
            "2000",  # tens of seconds: still running when the signal comes, however fast the machine
            "--out",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(3)
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_an_interrupt_swallowed_in_a_destructor_still_ends_the_study_with_130(tmp_path):
    # The signal lands inside __del__, where Python swallows the KeyboardInterrupt; the study must
    # still end with 130, and print no "Exception ignored" traceback.
    script = (
        "import os, signal, gc\n"
        "from studies._io import run_study\n"
        "class Late:\n"
        "    def __del__(self):\n"
        "        os.kill(os.getpid(), signal.SIGINT)\n"
        "def main(out, budget):\n"
        "    x = Late()\n"
        "    del x\n"
        "    gc.collect()\n"
        "    print('finished the work')\n"
        "run_study(main, 'test', 'probe')\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", script, "--out", str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 130, r.stderr
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr and "interrupted" in r.stderr


def test_a_cache_folder_of_another_user_is_refused(tmp_path):
    other = tmp_path / "theirs"
    other.mkdir(mode=0o700)
    if os.getuid() != 0:
        import pytest

        pytest.skip("only root can give a folder to another user here")
    os.chown(other, 65534, 65534)
    script = "from rprs.dynamics import codegen; print(codegen.cache_dir())"
    r = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env={**os.environ, "RPRS_CACHE_DIR": str(other)}
    )
    assert r.returncode == 0 and r.stdout.strip() != str(other) and "belongs to another user" in r.stderr
