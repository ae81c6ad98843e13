"""The rprs command line, run as a user would."""

import json
import subprocess
import sys

import pytest


def rprs(*args):
    return subprocess.run([sys.executable, "-m", "rprs.cli", *args], capture_output=True, text=True)


def test_ik_json_prints_q():
    r = rprs("ik", "--pose", "0.05", "0", "0.2", "0", "0", "0", "--design", "paper-W3", "--json")
    assert r.returncode == 0
    out = json.loads(r.stdout)
    assert out["reachable"] and len(out["q"]) == 6
    assert out["q"][3] == pytest.approx(0.5874934, abs=1e-7)


def test_ik_unreachable_exits_1_with_one_line():
    r = rprs("ik", "--pose", "-0.0625", "0", "0.2", "0", "0", "0")
    assert r.returncode == 1
    assert len(r.stderr.strip().splitlines()) == 1 and "leg 1" in r.stderr and "axis clearance" in r.stderr


def test_reach_w3_names_every_broken_limit():
    r = rprs("reach", "--workspace", "W3", "--design", "paper-W3", "--json")
    assert r.returncode == 1
    out = json.loads(r.stdout)
    assert out["feasible"] is False and out["broken"] == ["clearance", "singularity"]


def test_fk_round_trip_in_degrees():
    r = rprs("fk", "--joints", "0", "72.00823", "-72.00823", "0.5874934", "0.5317686", "0.5317686", "--json")
    assert r.returncode == 0
    out = json.loads(r.stdout)
    assert out["mode"]["working"] and out["pose"][0] == pytest.approx(0.05, abs=1e-6)


@pytest.mark.parametrize("args, says", [
    (("ik", "--pose", "0", "0", "nan", "0", "0", "0"), "not a finite number"),
    (("ik", "--pose", "0", "0", "0.2", "0", "0", "0", "--l", "-0.5"), "l must be a positive"),
    (("reach", "--box", "0.1", "-0.1", "0", "0.1", "0.05", "0.2"), "swap them"),
    (("ik", "--pose", "0", "0"), "expected 6 arguments"),
    (("model", "--pose", "0", "0", "0.2", "0", "0", "0", "--payload", "-1"), "payload must be non-negative"),
])
def test_bad_input_exits_2_with_what_to_change(args, says):
    r = rprs(*args)
    assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_every_command_has_help():
    for cmd in ("ik", "fk", "reach", "model"):
        r = rprs(cmd, "--help")
        assert r.returncode == 0 and "--json" in r.stdout


def test_model_json_keys_and_static_efforts():
    r = rprs("model", "--pose", "0.05", "0", "0.2", "0", "0", "0", "--json")
    assert r.returncode == 0
    out = json.loads(r.stdout)
    assert set(out) == {"q", "J", "M", "g", "C", "C_mudot", "rho_static"}
    assert out["g"][2] == pytest.approx(19.1295, abs=1e-9)
    r = rprs("model", "--pose", "0.064", "0", "0.2", "0", "0", "0")
    assert r.returncode == 1 and "forward singularity" in r.stderr
