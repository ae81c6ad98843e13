"""Beyond one machine: the executor contract, Dask clusters, shipped libraries, lost workers, bad addresses.

The tests that need a cluster start a LocalCluster of 2 worker processes and skip, saying
why, where ``distributed`` is not installed (``pip install ".[dask,test]"``).
"""

import csv
import json
import os
import signal
import socket
import threading
import time
from concurrent.futures import Executor, Future
from typing import Any

import numpy as np
import pytest

from conftest import errors, rprs, strict_json, study
from rprs.control import Circle, Disturbances, Polygon, RunSpec, run_batch
from rprs.design import PathTask, optimize
from rprs.design.objectives import EffortTerms
from rprs.design.sizing import EQ32, SizingProblem, evaluate_population
from rprs.dynamics.params import workspace
from rprs.util.parallel import PoolExecutor, open_executor, workers_of

NO_DASK = "distributed is not installed: pip install '.[dask,test]' to run the Dask tests"


def needs_dask():
    pytest.importorskip("distributed", reason=NO_DASK)


class SubmitOnly(Executor):
    """The least an Executor can be: submit, run at once; map is the base class's, built on submit."""

    def __init__(self):
        self.calls = 0

    def submit(self, fn, /, *args, **kwargs):
        self.calls += 1
        f: Future = Future()
        f.set_result(fn(*args, **kwargs))
        return f


def _without_clock(summary):
    return {k: v for k, v in summary.items() if k != "seconds"}


def _same_runs(a, b):
    assert [o.spec for o in a] == [o.spec for o in b]
    for x, y in zip(a, b):
        assert _without_clock(x.summary) == _without_clock(y.summary)
        assert np.array_equal(x.mu, y.mu) and np.array_equal(x.position_error, y.position_error)


def _ga_key(res):
    d = res.as_dict()
    d.pop("seconds")
    return d, [h["best_objective"] for h in res.history]


def _effort_problem():
    task = PathTask(Polygon())
    return SizingProblem(task.seed_poses(), extra=EffortTerms(task, ("torque", "force", "margin")))


def _population(n, seed):
    rng = np.random.default_rng(seed)
    return EQ32[:, 0] + (EQ32[:, 1] - EQ32[:, 0]) * rng.random((n, 3))


SWEEP = [RunSpec("pc", duration=2.0, seed=s) for s in (0, 1)] + [
    RunSpec("ctc", duration=2.0, payload=1.5, disturbances=Disturbances.off()),
    RunSpec("pcwo", Polygon(), duration=2.0, seed=3),
]
GA: dict[str, Any] = {"seed": 3, "pop": 24, "generations": 12}


# ----------------------------------------------------------------------------- the contract, without Dask


def test_an_executor_with_only_submit_cuts_the_population_and_changes_no_bit():
    problem = _effort_problem()
    X = _population(23, 0)
    whole = problem.evaluate(X)
    for chunks in (2, 3, 7, 11):  # uneven cuts, down to two designs a chunk
        ex = SubmitOnly()
        F, G = evaluate_population(problem, X, ex, chunks=chunks)
        assert ex.calls == chunks
        assert np.array_equal(F, whole[0]) and np.array_equal(G, whole[1])
    assert workers_of(SubmitOnly(), default=5) == 5 and workers_of(None) == 1  # no answer: the default
    serial = optimize(workspace("W1"), **GA)
    bare = optimize(workspace("W1"), executor=SubmitOnly(), chunks=5, **GA)
    assert _ga_key(bare) == _ga_key(serial)


SHIPPED_RUN = """
import json, pickle, sys
from rprs.control import RunSpec
from rprs.control.batch import run_one
from rprs.dynamics import codegen
codegen.install_library_files(pickle.load(open(sys.argv[1], "rb")))
out = run_one(RunSpec("pc", duration=2.0, seed=4))
print(json.dumps({"kappa": out.summary["kappa_rms_mm"], "compiles": codegen.COMPILES["count"],
                  "compiler": codegen.compiler(), "cache": str(codegen.cache_dir()),
                  "loaded": {n: d for n, _, d, _ in codegen.library_files()}}))
"""


def test_a_process_without_a_compiler_runs_the_shipped_libraries(tmp_path):
    """What a Dask worker gets, without Dask: the client's library bytes, its own cache, no compiler."""
    import pickle
    import subprocess
    import sys

    from rprs.control.batch import prepare, run_one
    from rprs.dynamics import codegen

    spec = RunSpec("pc", duration=2.0, seed=4)
    prepare([spec])
    here = run_one(spec).summary["kappa_rms_mm"]
    items = codegen.library_files()
    (tmp_path / "items.pkl").write_bytes(pickle.dumps(items))
    env = {**os.environ, "RPRS_CACHE_DIR": str(tmp_path / "cache"), "PATH": str(tmp_path / "no-bin")}
    r = subprocess.run(
        [sys.executable, "-c", SHIPPED_RUN, str(tmp_path / "items.pkl")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    there = json.loads(r.stdout)
    assert there["compiler"] is None and there["compiles"] == 0 and there["cache"] == str(tmp_path / "cache")
    assert there["loaded"] and all(
        there["loaded"][name] == digest for name, _, digest, _ in items if name in there["loaded"]
    )
    assert "virtual machine" not in r.stderr and there["kappa"] == here  # compiled, and the same bits


def test_a_malformed_scheduler_exits_2_before_any_work(tmp_path):
    r = rprs("optimize", "--workspace", "W1", "--scheduler", "tcp://nowhere")
    assert r.returncode == 2 and "tcp://HOST:PORT" in r.stderr and len(errors(r)) == 1, r.stderr
    for name in ("sensitivity", "design_map"):
        r = study(name, "--quick", "--out", tmp_path / name, "--scheduler", "local:0")
        assert r.returncode == 2 and "local:0" in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert not (tmp_path / name).exists() or not any((tmp_path / name).iterdir())


# ----------------------------------------------------------------------------- on a LocalCluster


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_exits_2_naming_it(tmp_path):
    needs_dask()
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    r = rprs("optimize", "--workspace", "W1", "--scheduler", address, "--json", timeout=60)
    assert r.returncode == 2 and address in r.stderr and len(errors(r)) == 1, r.stderr
    assert set(strict_json(r.stdout)) == {"ok", "exit", "error"}  # the error alone: the GA never started
    r = study("sensitivity", "--quick", "--out", tmp_path, "--scheduler", address, timeout=60)
    assert r.returncode == 2 and address in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "sensitivity.csv").exists()


@pytest.mark.parametrize("peer", ["silent", "http"])
def test_a_peer_that_is_no_scheduler_exits_2_within_seconds(peer):
    # One peer accepts and never answers; the other answers as an HTTP server would. Neither may hang
    # the command or end it with an internal error (Client's timeout bounds neither read).
    needs_dask()
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
    stop = threading.Event()

    def serve():
        server.settimeout(0.2)
        conns = []
        while not stop.is_set():
            try:
                c, _ = server.accept()
            except TimeoutError:
                continue
            conns.append(c)
            if peer == "http":
                c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 4)
        for c in conns:
            c.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        started = time.monotonic()
        r = rprs("optimize", "--workspace", "W1", "--scheduler", address, "--json", timeout=60)
        assert time.monotonic() - started < 30
    finally:
        stop.set()
        thread.join()
        server.close()
    assert r.returncode == 2 and address in r.stderr and len(errors(r)) == 1, r.stderr
    assert strict_json(r.stdout)["exit"] == 2
    says = "not a Dask scheduler" if peer == "http" else "no Dask scheduler answers there"
    assert says in r.stderr, r.stderr


def _worker_state():
    """What a worker has: its cache, the libraries it loaded (with their SHA-256), its compiles, its compiler."""
    from rprs.dynamics import codegen

    return {
        "cache": str(codegen.cache_dir()),
        "files": sorted(p.name for p in codegen.cache_dir().glob("*.so")),
        "loaded": {name: digest for name, _, digest, _ in codegen.library_files()},
        "compiles": codegen.COMPILES["count"],
        "compiler": codegen.compiler(),
    }


def test_a_local_cluster_without_the_clients_disk_gives_the_pools_numbers(tmp_path):
    """Sweep and GA on 2 worker processes with their own cache and no compiler: bitwise the pool's and serial."""
    needs_dask()
    from rprs.dynamics import codegen

    other = tmp_path / "worker-cache"
    serial_runs = run_batch(SWEEP, workers=1, progress=False)
    serial_ga = optimize(workspace("W1"), **GA)
    problem, X = _effort_problem(), _population(20, 1)
    whole = problem.evaluate(X)
    with PoolExecutor(2) as pool:
        pool_runs = run_batch(SWEEP, executor=pool, progress=False)
        pool_ga = optimize(workspace("W1"), executor=pool, **GA)
    environ = dict(os.environ)
    # PATH without a compiler: a worker can run compiled code only from the libraries the client ships.
    opts = {"env": {"RPRS_CACHE_DIR": str(other), "PATH": str(tmp_path / "no-bin")}}
    with open_executor("local:2", cluster_options=opts) as ex:
        assert dict(os.environ) == environ  # the nannies left this process's environment alone
        assert ex.workers == 2  # the chunk count the backend answers: its worker threads
        dask_runs = run_batch(SWEEP, executor=ex, progress=False)
        dask_ga = optimize(workspace("W1"), executor=ex, **GA)
        F, G = evaluate_population(problem, X, ex, chunks=3)  # the effort model runs on the workers too
        states = list(ex.client.run(_worker_state).values())
    _same_runs(pool_runs, serial_runs)
    _same_runs(dask_runs, serial_runs)
    assert _ga_key(pool_ga) == _ga_key(serial_ga) == _ga_key(dask_ga)
    assert np.array_equal(F, whole[0]) and np.array_equal(G, whole[1])
    ours = {name: digest for name, _, digest, _ in codegen.library_files()}
    for s in states:
        assert s["cache"] == str(other) and s["compiler"] is None and s["compiles"] == 0, s
        assert s["loaded"] and all(ours[name] == digest for name, digest in s["loaded"].items())  # our binaries
        assert set(s["loaded"]) <= set(s["files"])  # installed into the worker's own cache
    needed = {name.split("_")[1] for s in states for name in s["loaded"]}
    assert {"closed", "model"} <= needed  # the closed loop, the effort model (the disturbance needs none)


def test_a_worker_killed_mid_sweep_costs_only_its_own_tasks(tmp_path):
    needs_dask()
    specs = [RunSpec("pc", duration=30.0, seed=s) for s in range(8)]
    serial = run_batch(specs, workers=1, progress=False)
    killed: dict[str, Any] = {}
    with open_executor("local:2") as ex:

        def kill_a_busy_worker(i, outcome):
            if killed:
                return
            busy = {w: list(keys) for w, keys in ex.client.processing().items() if keys}
            assert busy, "no worker is running a task at the first result"
            victim = sorted(busy)[0]
            pid = ex.client.run(os.getpid)[victim]
            killed.update(pid=pid, keys=busy[victim])
            os.kill(pid, signal.SIGKILL)

        seen = []

        def on_result(i, o):
            seen.append(i)
            kill_a_busy_worker(i, o)

        out = run_batch(specs, executor=ex, progress=False, on_result=on_result)
        ex.client.wait_for_workers(2, timeout=60)
        pids = set(ex.client.run(os.getpid).values())
        # The scheduler's story of the tasks the dead worker held (running, and queued behind): how often each
        # was sent to a worker. One of them may have finished in the moment before the kill; not all of them.
        sent = [sum(1 for e in ex.client.story(key) if len(e) > 2 and e[2] == "processing") for key in killed["keys"]]
    assert killed and killed["pid"] not in pids  # that process is gone, and its nanny started another
    assert max(sent) >= 2, sent  # sent again after the death
    assert sorted(seen) == list(range(len(specs)))  # every run arrived, once
    _same_runs(out, serial)


def _wait_for_port(port: int, proc, seconds: float = 60.0) -> None:
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"nothing listens on port {port} after {seconds:g} s")


def test_a_study_on_a_scheduler_and_workers_started_as_the_docs_say(tmp_path):
    """dask scheduler, dask worker ADDRESS --nworkers 2 (own cache, no compiler), then --scheduler ADDRESS."""
    needs_dask()
    import subprocess
    import sys

    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    worker_env = {**os.environ, "RPRS_CACHE_DIR": str(tmp_path / "worker-cache"), "PATH": str(tmp_path / "no-bin")}
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
            )
        )
        _wait_for_port(port, procs[0])
        procs.append(
            subprocess.Popen(
                [*dask, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
                env=worker_env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
            )
        )
        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=120)
        remote = study("table4", "--quick", "--out", tmp_path / "remote", "--scheduler", address, timeout=300)
        assert remote.returncode == 0, remote.stderr[-2000:]
    finally:
        for proc in reversed(procs):
            proc.terminate()
        logs = [proc.communicate(timeout=60)[1] for proc in procs]
    local = study("table4", "--quick", "--out", tmp_path / "local", timeout=300)
    assert local.returncode == 0, local.stderr[-2000:]
    rows = [_read_exact(tmp_path / where / "table4.csv").drop(columns="seconds") for where in ("local", "remote")]
    assert len(rows[0]) == 12 and rows[0].equals(rows[1])
    shipped = sorted(f.name for f in (tmp_path / "worker-cache").glob("*.so"))
    assert [n.split("_")[1] for n in shipped] == ["closed"], shipped  # the client's, into the worker's cache
    assert "compiling" not in logs[1] and "virtual machine" not in logs[1], logs[1][-2000:]


def test_optimize_on_a_local_cluster_gives_the_design_of_one_process():
    needs_dask()
    args = ("optimize", "--workspace", "W1", "--seed", "1", "--json", "--quiet")
    plain = rprs(*args, timeout=300)
    dask = rprs(*args, "--scheduler", "local:2", timeout=300)
    assert plain.returncode == dask.returncode == 0, dask.stderr[-2000:]
    a, b = json.loads(plain.stdout), json.loads(dask.stdout)
    assert a.pop("seconds") >= 0 and b.pop("seconds") >= 0
    assert a == b and a["certified"]  # every digit of the design and its certificate


def _read_exact(path):
    """A CSV as a DataFrame, each number parsed by float() (exact for the shortest repr that pandas writes)."""
    import pandas as pd

    def value(text):
        if text in ("True", "False"):
            return text == "True"
        try:
            return float(text)
        except ValueError:
            return text

    with open(path, newline="") as f:
        return pd.DataFrame([{k: value(v) for k, v in row.items()} for row in csv.DictReader(f)])


@pytest.mark.slow
def test_the_design_map_on_a_local_cluster(tmp_path):
    """The quick map on 2 workers: its regions are its certificates, and its rows are the serial numbers."""
    needs_dask()
    from rprs.dynamics.robot import get as get_robot

    PATH_RESERVE = get_robot("rprs").path_reserve
    from rprs.control.batch import run_one
    from rprs.design.sizing import least_d_max
    from rprs.dynamics.params import Geometry, ReachLimits

    path, limits = Circle(orientation_scale=0.2), ReachLimits(stroke_reserve=PATH_RESERVE)  # the study's (its md)
    r = study("design_map", "--quick", "--out", tmp_path, "--scheduler", "local:2", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert {f.name for f in tmp_path.iterdir()} == {"design_map.csv", "design_map.md", "design_map.png"}
    df = _read_exact(tmp_path / "design_map.csv")
    assert len(df) == 25 and df.completed.all()
    cert, sing = df[df.region == "certified"], df[df.region == "singular"]
    assert len(cert) and len(sing)
    assert (cert.min_s >= limits.s_min).all() and (cert.crossings == 0).all() and (sing.crossings > 0).all()
    assert sing.peak_torque_Nm.min() > 10 * cert.peak_torque_Nm.max()  # the efforts blow up at a crossing
    assert (np.diff(df.sort_values(["r_m", "l_m"]).d_max_m.to_numpy().reshape(5, 5), axis=1) > 0).all()  # l up
    md = (tmp_path / "design_map.md").read_text()
    assert f"Of 25 designs, {len(cert)} are certified" in md
    # Two designs recomputed here, serially: the same bits as the cluster's.
    task = PathTask(path)
    for row in (cert.iloc[0], sing.iloc[-1]):
        geom, report = least_d_max(task, row.r_m, row.l_m, limits)
        region = "certified" if report.feasible else "singular" if report.crossings else "neither"
        assert geom.d_max == row.d_max_m and region == row.region
        shorter = task.certify(Geometry(geom.r, geom.l, geom.d_max - 1e-9), limits)
        assert "stroke" in shorter.broken and "stroke" not in report.broken  # the least d_max the path needs
        torque, force, _ = EffortTerms(task).exact([geom.r, geom.l, geom.d_max])
        assert torque[0] == row.peak_torque_Nm and force[0] == row.peak_force_N
        run = run_one(RunSpec("pc", path, geom, disturbances=Disturbances.off(), duration=20.0))
        assert run.summary["kappa_rms_mm"] == row.kappa_rms_mm
