"""The compile cache: reuse across processes, bad libraries, unsafe folders, the XDG rule, the fallback."""

import os
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

SCRIPT = """
import numpy as np
from rprs.dynamics import model, DESIGNS, TABLE2
m = model(DESIGNS["paper-W3"])
print(m.compiled, float(np.trace(np.array(m.mass_matrix([0.05, 0, 0.2, 0, 0, 0], TABLE2.vector())))))
"""

TINY = """
import casadi as ca
from rprs.dynamics import codegen
x = ca.SX.sym("x")
f = codegen.compile_library([ca.Function("rprs_tiny", [x], [2 * x + 1])], "rprs_tiny")[0]
print(type(f).__name__, float(f(3.0)), codegen.COMPILES["count"], codegen.cache_dir())
"""


def run(script=SCRIPT, **env):
    return subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore", **env},
    )


def tiny(cache, **env):
    r = run(TINY, RPRS_CACHE_DIR=str(cache), **env)
    assert r.returncode == 0, r.stderr
    kind, value, compiles, where = r.stdout.split()
    assert float(value) == 7.0
    return int(compiles), Path(where), r.stderr


def test_second_process_reuses_the_cache(compiled):
    # The session fixture compiled (or loaded) the library; a new process must not compile again.
    r = run()
    assert r.returncode == 0, r.stderr
    assert "compiling" not in r.stderr
    flag, trace = r.stdout.split()
    assert flag == "True" and abs(float(trace) - 1312.811811) < 1e-6


def test_no_compiler_falls_back_to_the_vm_with_one_line():
    for value in ("1", "yes"):
        r = run(RPRS_NO_COMPILE=value)
        assert r.returncode == 0, r.stderr
        flag, trace = r.stdout.split()
        assert flag == "False" and abs(float(trace) - 1312.811811) < 1e-6
        assert len(r.stderr.strip().splitlines()) == 1 and "virtual machine" in r.stderr


def test_rprs_no_compile_0_means_compile(tmp_path):
    compiles, _, _ = tiny(tmp_path, RPRS_NO_COMPILE="0")
    assert compiles == 1


@pytest.mark.parametrize("damage", ["garbage", "truncated", "foreign", "hash", "writable", "symlink"])
def test_a_bad_library_is_moved_aside_and_compiled_again(tmp_path, damage):
    assert tiny(tmp_path)[0] == 1
    lib = next(tmp_path.glob("rprs_tiny_*.so"))
    good = lib.read_bytes()
    if damage == "garbage":
        lib.write_bytes(b"\x00garbage" * 100)
    elif damage == "truncated":
        lib.write_bytes(good[: len(good) // 3])
    elif damage == "foreign":  # another architecture's ELF: e_machine set to AArch64 (or x86-64 on ARM)
        data = bytearray(good)
        data[18:20] = (183 if data[18] != 183 else 62).to_bytes(2, "little")
        lib.write_bytes(bytes(data))
    elif damage == "writable":  # good bytes, but anyone could have changed them
        os.chmod(lib, 0o777)
    elif damage == "symlink":  # good bytes, through a link that can point anywhere
        elsewhere = tmp_path.parent / f"{tmp_path.name}-elsewhere.so"
        elsewhere.write_bytes(good)
        lib.unlink()
        lib.symlink_to(elsewhere)
    if damage != "hash":  # a library whose sidecar hash matches, yet will not load
        import hashlib

        (lib.parent / (lib.name + ".sha256")).write_text(hashlib.sha256(lib.read_bytes()).hexdigest() + "\n")
    else:  # the bytes are fine but do not match the recorded hash
        (lib.parent / (lib.name + ".sha256")).write_text("0" * 64 + "\n")
    compiles, _, err = tiny(tmp_path)
    assert compiles == 1, err  # compiled once again
    lines = [x for x in err.splitlines() if x.strip()]
    assert sum("moved aside" in x for x in lines) == 1 and "Traceback" not in err
    assert list(tmp_path.glob("rprs_tiny_*.so.bad-*"))  # kept for a post-mortem, out of the way
    assert tiny(tmp_path)[0] == 0  # and the next process loads the new one


def test_an_uncreatable_cache_falls_back_to_a_private_one(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    compiles, where, err = tiny(blocker / "cache")
    assert compiles == 1 and where != blocker / "cache" and "rprs-cache-" in where.name
    assert len([x for x in err.splitlines() if "cannot create" in x]) == 1


def test_a_world_writable_cache_is_refused(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o777)
    compiles, where, err = tiny(shared)
    assert where != shared and "writable by others (mode 777)" in err
    assert not list(shared.glob("*.so"))


def test_the_cache_folder_is_private(tmp_path):
    cache = tmp_path / "new" / "cache"
    tiny(cache)
    assert stat.S_IMODE(cache.stat().st_mode) == 0o700


@pytest.mark.parametrize("xdg", ["", "relative/path"])
def test_an_empty_or_relative_xdg_cache_home_means_home_cache(tmp_path, xdg):
    env = {k: v for k, v in os.environ.items() if k != "RPRS_CACHE_DIR"}
    env.update(HOME=str(tmp_path / "home"), XDG_CACHE_HOME=xdg, PYTHONWARNINGS="ignore")
    r = subprocess.run([sys.executable, "-c", TINY], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert Path(r.stdout.split()[-1]) == tmp_path / "home" / ".cache" / "rprs"
    assert not (tmp_path / "rprs").exists() and not (tmp_path / "relative").exists()


def test_the_key_names_the_machine_and_the_compiler(tmp_path):
    # A shared home across architectures: a library built for another machine has another name.
    tiny(tmp_path)
    script = TINY.replace(
        "from rprs.dynamics import codegen",
        "import platform\nplatform.machine = lambda: 'aarch64-elsewhere'\nfrom rprs.dynamics import codegen",
    )
    compiles, _, _ = tiny_script(tmp_path, script)
    assert compiles == 1 and len(list(tmp_path.glob("rprs_tiny_*.so"))) == 2


def tiny_script(cache, script):
    r = run(script, RPRS_CACHE_DIR=str(cache))
    assert r.returncode == 0, r.stderr
    _, _, compiles, where = r.stdout.split()
    return int(compiles), Path(where), r.stderr


def test_two_processes_compile_into_one_empty_cache(tmp_path):
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", TINY],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "RPRS_CACHE_DIR": str(tmp_path)},
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert len(list(tmp_path.glob("rprs_tiny_*.so"))) == 1
    assert tiny(tmp_path)[0] == 0


def test_shipped_libraries_are_checked_and_installed(tmp_path):
    import hashlib

    from rprs.dynamics import codegen

    data = b"\x7fELF not really"
    with pytest.raises(ValueError, match="does not match its SHA-256"):
        codegen.install_library_files([("x.so", data, "0" * 64)])
    os.environ["RPRS_CACHE_DIR"] = str(tmp_path)
    try:
        (lib,) = codegen.install_library_files([("x.so", data, hashlib.sha256(data).hexdigest())])
    finally:
        del os.environ["RPRS_CACHE_DIR"]
    assert lib.read_bytes() == data and lib.parent == tmp_path


# What another user can do to the cache, and what is left behind.

LOADED = """
import casadi as ca
from rprs.dynamics import codegen
x = ca.SX.sym("x")
f, lib = codegen.shared_library([ca.Function("rprs_tiny", [x], [2 * x + 1])], "rprs_tiny")
print(float(f[0](3.0)), codegen.COMPILES["count"], lib)
"""

SWAP = (
    """
import os
from pathlib import Path
import casadi as ca
cache, evil = Path(os.environ["RPRS_CACHE_DIR"]), Path(os.environ["EVIL"]).read_bytes()
real = ca.external
def external(name, path):  # another user swapping the library in after the checks, before the load
    for lib in cache.glob("rprs_tiny_*.so"):
        lib.write_bytes(evil)
    return real(name, path)
ca.external = external
"""
    + LOADED
)

NOEXEC = (
    """
import os, tempfile
real = os.statvfs
class NoExec:  # the temporary folder as a hardened system mounts it
    def __init__(self, st):
        self.f_flag = st.f_flag | os.ST_NOEXEC
def statvfs(path):
    st = real(path)
    return NoExec(st) if os.path.realpath(path) == os.path.realpath(tempfile.gettempdir()) else st
os.statvfs = statvfs
"""
    + LOADED
)


def as_user(user: tuple[int, int], script: str) -> str:
    """``script`` run as another user: root imports the toolkit first (its interpreter may sit where
    that user cannot read), then drops to the user before anything touches the cache."""
    drop = "import casadi\nfrom rprs.dynamics import codegen\nimport os\n"
    uid, gid = user
    return drop + f"os.setgroups([]); os.setgid({gid}); os.setuid({uid})\n" + script


@pytest.fixture(scope="module")
def other_user():
    """(uid, gid) of a user created for these tests; skipped unless root can create one."""
    if os.getuid() != 0:
        pytest.skip("needs root, to create another user with useradd")
    import pwd
    import shutil

    if shutil.which("useradd") is None:
        pytest.skip("no useradd on this system")
    name = f"rprs-t{os.getpid()}"
    made = subprocess.run(
        ["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", name],
        capture_output=True,
        text=True,
    )
    if made.returncode != 0:
        pytest.skip(f"useradd {name} failed: {made.stderr.strip()}")
    try:
        user = pwd.getpwnam(name)
        yield user.pw_uid, user.pw_gid
    finally:
        subprocess.run(["userdel", name], capture_output=True)


@pytest.fixture
def user_dir(other_user):
    """A folder of the other user's, in a place that user can reach (pytest's tmp_path is root's, 0700)."""
    import shutil
    import tempfile

    path = Path(tempfile.mkdtemp(prefix="rprs-test-user-"))
    os.chown(path, *other_user)
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.mark.parametrize("mode, private", [(0o777, True), (0o1777, False)])
def test_a_parent_writable_by_others_without_the_sticky_bit_is_refused(tmp_path, mode, private):
    # Another user could swap our own, private, cache folder out of a parent like that.
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, mode)
    cache = shared / "cache"
    compiles, where, err = tiny(cache)
    assert compiles == 1 and (where != cache) == private, err
    if private:
        assert "rprs-cache-" in where.name and "no sticky bit" in err and not list(cache.glob("*.so"))
        assert len([x for x in err.splitlines() if "private temporary cache" in x]) == 1
    else:
        assert list(cache.glob("rprs_tiny_*.so")) and "private" not in err


def test_what_is_loaded_is_the_checked_copy(tmp_path):
    evil_cache, cache = tmp_path / "evil", tmp_path / "cache"
    assert tiny_script(evil_cache, TINY.replace("2 * x + 1", "100 * x"))[0] == 1
    (evil,) = evil_cache.glob("rprs_tiny_*.so")
    assert tiny(cache)[0] == 1
    (lib,) = cache.glob("rprs_tiny_*.so")
    good = lib.read_bytes()
    r = run(SWAP, RPRS_CACHE_DIR=str(cache), EVIL=str(evil))
    assert r.returncode == 0, r.stderr
    value, compiles, loaded = r.stdout.split()
    assert float(value) == 7.0 and compiles == "0"  # the checked bytes ran, not those swapped in
    assert lib.read_bytes() == evil.read_bytes() != good  # (the swap did happen)
    assert Path(loaded).name == lib.name and Path(loaded).parent.parent.name.startswith("rprs-cache-")


def test_a_noexec_temporary_folder_puts_the_private_copies_in_the_cache(tmp_path):
    if not hasattr(os, "ST_NOEXEC"):
        pytest.skip("no ST_NOEXEC on this system")
    r = run(NOEXEC, RPRS_CACHE_DIR=str(tmp_path))
    assert r.returncode == 0, r.stderr
    value, compiles, loaded = r.stdout.split()
    assert float(value) == 7.0 and compiles == "1" and "virtual machine" not in r.stderr
    assert Path(loaded).parent.parent.parent == tmp_path and Path(loaded).parent.parent.name.startswith("rprs-cache-")
    assert not list(tmp_path.glob("rprs-cache-*"))  # removed at exit


def test_the_key_names_the_user(tmp_path, other_user, user_dir):
    # Another user's cache never holds a library under our name, so ours is never theirs.
    assert tiny(tmp_path / "ours")[0] == 1
    theirs = user_dir / "cache"
    r = run(as_user(other_user, TINY), RPRS_CACHE_DIR=str(theirs))
    assert r.returncode == 0 and r.stdout.split()[2] == "1", r.stderr
    (ours,), (their,) = (tmp_path / "ours").glob("rprs_tiny_*.so"), theirs.glob("rprs_tiny_*.so")
    assert ours.name != their.name and their.stat().st_uid == other_user[0]


def test_a_library_of_another_user_is_refused(tmp_path, other_user):
    assert tiny(tmp_path)[0] == 1
    (lib,) = tmp_path.glob("rprs_tiny_*.so")
    os.chown(lib, *other_user)  # the bytes and the hash are still right
    compiles, _, err = tiny(tmp_path)
    assert compiles == 1 and "belongs to another user (uid" in err and "moved aside" in err, err
    assert lib.stat().st_uid == 0 and list(tmp_path.glob("rprs_tiny_*.so.bad-*"))


def test_a_read_only_cache_falls_back_to_a_private_one(other_user, user_dir):
    # As root, chmod 500 stops nobody: the user the folder belongs to runs the compile.
    cache = user_dir / "cache"
    cache.mkdir(mode=0o500)
    os.chown(cache, *other_user)
    r = run(as_user(other_user, TINY), RPRS_CACHE_DIR=str(cache))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    kind, value, compiles, _ = r.stdout.split()
    assert kind == "Function" and float(value) == 7.0 and compiles == "1" and not list(cache.iterdir())
    said = [x for x in r.stderr.splitlines() if "private temporary cache" in x]
    assert len(said) == 1 and "cannot write into" in said[0] and "Permission denied" in said[0]


def test_a_cache_in_proc_self_falls_back_with_one_line():
    r = run(TINY, RPRS_CACHE_DIR="/proc/self")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert float(r.stdout.split()[1]) == 7.0
    assert len([x for x in r.stderr.splitlines() if "private temporary cache" in x]) == 1, r.stderr


def test_private_caches_are_removed_at_exit_and_stale_ones_pruned(tmp_path):
    temp = tmp_path / "tmp"
    temp.mkdir()
    gone = subprocess.Popen(["true"])
    gone.wait()
    # Left by killed processes, 2 h ago (pruned) and just now; 2 days old but its process runs; an
    # earlier version's, without a process id in its name, 2 days old (pruned).
    stale, fresh, running, legacy = (
        temp / f"rprs-cache-{n}" for n in (f"{gone.pid}-a", f"{gone.pid}-b", f"{os.getpid()}-c", "d")
    )
    for folder, age in ((stale, 7200), (fresh, 0), (running, 2 * 86400), (legacy, 2 * 86400)):
        folder.mkdir(mode=0o700)
        (folder / "rprs_x.so").write_bytes(b"old")
        os.utime(folder, (0, time.time() - age))
    shared = tmp_path / "shared"
    shared.mkdir(mode=0o777)
    os.chmod(shared, 0o777)  # refused: the private cache is used
    compiles, where, _ = tiny(shared, TMPDIR=str(temp))
    assert where.parent == temp and "rprs-cache-" in where.name and compiles == 1
    assert not where.exists()  # removed when the process exited
    assert not stale.exists() and not legacy.exists() and fresh.exists() and running.exists()
    compiles, where, _ = tiny(tmp_path / "cache", TMPDIR=str(temp))  # a good cache: its private copies go too
    assert where == tmp_path / "cache" and set(temp.iterdir()) == {fresh, running}


def test_leftovers_of_killed_processes_are_pruned(tmp_path):
    assert tiny(tmp_path)[0] == 1
    old = [tmp_path / "rprs_tiny_0.so.bad-20200101-000000-1", tmp_path / "tmpk1ll3d", tmp_path / ".rprs_x.so.1-ab.tmp"]
    old[0].write_bytes(b"x")
    old[1].mkdir()
    (old[1] / "rprs_tiny.c").write_text("int x;")
    old[2].write_bytes(b"x")
    for path in old:
        os.utime(path, (0, time.time() - 2 * 3600))
    recent = tmp_path / "rprs_tiny_1.so.bad-20990101-000000-1"
    recent.write_bytes(b"x")  # perhaps another process's, being looked at
    assert tiny(tmp_path)[0] == 0
    assert not any(p.exists() for p in old) and recent.exists() and list(tmp_path.glob("rprs_tiny_*.so"))


FAKE_CC = """#!/bin/sh
if [ "$1" = "--version" ]; then echo "fake-cc 1.0"; exit 0; fi
sleep 300 &
echo $! > {pidfile}.part && mv {pidfile}.part {pidfile}
wait
"""


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_an_interrupted_compile_leaves_no_compiler_running(tmp_path):
    import signal

    if not Path("/proc/self/stat").exists():
        pytest.skip("needs /proc to see the compiler's processes")
    pidfile, cc = tmp_path / "cc1.pid", tmp_path / "fake-cc"
    cc.write_text(FAKE_CC.format(pidfile=pidfile))
    cc.chmod(0o755)
    script = "from rprs.util.runtime import install_interrupt_handlers\ninstall_interrupt_handlers()\n" + TINY
    env = {**os.environ, "CC": str(cc), "RPRS_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    pid = None
    try:
        for _ in range(1200):  # the compiler's child (cc1's stand-in) has started
            if pidfile.exists():
                pid = int(pidfile.read_text())
                break
            time.sleep(0.05)
        assert pid is not None and _running(pid), "the fake compiler never started"
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=60)
        assert proc.returncode != 0
        for _ in range(200):  # SIGKILL is prompt; only reaping the orphan may take a moment
            if not _running(pid):
                break
            time.sleep(0.05)
        assert not _running(pid), "the compiler's child outlived the interrupt"
    finally:
        proc.kill()
        if pid is not None and _running(pid):
            os.kill(pid, signal.SIGKILL)


SPY = """
import signal, sys
class Spy:
    def find_spec(self, name, path=None, target=None):
        if name == "rprs.cli._common":
            print(signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL, "importlib.metadata" in sys.modules)
sys.meta_path.insert(0, Spy())
import rprs.cli
"""


def test_the_command_line_takes_sigterm_before_its_heavy_imports():
    # A SIGTERM in the first tenths of a second must exit 130, not 143: the handlers come first.
    r = run(SPY)
    assert r.returncode == 0 and r.stdout.split() == ["True", "False"], r.stdout + r.stderr
