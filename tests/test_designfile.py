"""Design files read as what they say or refused by field; their inertias give models that MuJoCo loads.

Each case was a fault: limits that certified singular poses, a repeated key read silently, a file's
payload ignored, exit 3 on a huge integer or deep nesting, exported models that MuJoCo could not open,
a read-only file replaced, and an overflow reported as a singular J.
"""

import json
import math
import os
import pwd
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

from conftest import W3, errors, rprs, strict_json
from rprs.dynamics.designfile import DesignFile, DesignFileError
from rprs.dynamics.params import DESIGNS, MAX_PAYLOAD, Inertia, ReachLimits

W1 = DESIGNS["paper-W1"]
POSES = "X,Y,Z,ALPHA,BETA,GAMMA\n0,0,0.3,0,0,0\n0.02,0,0.3,0,0,5\n"


def design(tmp_path, name="d.json", geometry=W3, limits=None, inertia=None) -> Path:
    """A design file of ``geometry`` whose limits and inertia sections are the dicts given."""
    d = DesignFile(geometry).as_dict()
    if limits is not None:
        d["limits"] = limits
    if inertia is not None:
        d["inertia"] = inertia
    f = tmp_path / name
    f.write_text(json.dumps(d))
    return f


# ----------------------------------------------------------------------------- limits


@pytest.mark.parametrize(
    "field, value",
    [
        ("s_min", -1e12),
        ("s_min", 0.0),  # s = 0 is the forward singularity itself
        ("s_min", 1.0),  # s = 1 at home: the home pose would be refused
        ("rho_min", 0.0),  # theta is undefined on the axis
        ("rho_min", -0.01),
        ("rho_min", 11.0),
        ("phi_min", 0.0),  # a horizontal link
        ("phi_min", -0.2),
        ("phi_max", math.pi / 2),  # a vertical link
        ("phi_max", 0.05),  # below phi_min
        ("stroke_reserve", -0.001),
    ],
)
def test_limits_outside_their_physical_range_are_refused_naming_the_field(tmp_path, field, value):
    f = design(tmp_path, limits={field: value})
    with pytest.raises(DesignFileError, match=rf"'limits\.{field}'"):
        DesignFile.load(f)


def test_reach_refuses_limits_that_would_call_paper_w1_feasible(tmp_path):
    f = design(tmp_path, geometry=W1, limits={"s_min": -1e12, "rho_min": 0})
    r = rprs("reach", "--workspace", "W1", "--design", f, "--json")
    assert r.returncode == 2 and len(errors(r)) == 1 and "'limits." in r.stderr and str(f) in r.stderr
    assert strict_json(r.stdout)["ok"] is False


SMALL_BOX = ("--box", "-0.01", "0.01", "-0.01", "0.01", "0.18", "0.19")


def test_reach_says_which_limits_are_not_the_defaults(tmp_path):
    # A small box: what is said of the limits does not depend on the task.
    f = design(tmp_path, geometry=W1, limits={"s_min": 0.1, "phi_max": math.radians(70)})
    r = rprs("reach", *SMALL_BOX, "--design", f, "--json")
    out = strict_json(r.stdout)
    assert sorted(out["limits_not_default"]) == ["phi_max", "s_min"]
    assert out["limits"]["s_min"] == 0.1 and out["limits"]["rho_min"] == ReachLimits().rho_min
    text = rprs("reach", *SMALL_BOX, "--design", f).stdout
    assert "s_min = 0.1 (default 0.05)" in text and "phi_max = 70 deg (default 75 deg)" in text
    plain = rprs("reach", *SMALL_BOX, "--json")  # the defaults: nothing to say
    assert strict_json(plain.stdout)["limits_not_default"] == []
    assert "not the defaults" not in rprs("reach", *SMALL_BOX).stdout


# ----------------------------------------------------------------------------- silent misreads and crashes


def test_a_repeated_key_is_refused_naming_it(tmp_path):
    f = tmp_path / "dup.json"
    text = json.dumps(DesignFile(W1).as_dict()).replace('"r": 0.098', '"r": 0.098, "r": 0.2')
    f.write_text(text)
    assert json.loads(text)["geometry"]["r"] == 0.2  # what a plain reader would have used
    with pytest.raises(DesignFileError, match="'r' is given twice"):
        DesignFile.load(f)
    r = rprs("reach", "--workspace", "W1", "--design", f)
    assert r.returncode == 2 and len(errors(r)) == 1 and "'r' is given twice" in r.stderr


@pytest.mark.parametrize(
    "where",
    ["geometry.r", "geometry.psi", "limits.s_min", "inertia.m_a", "deep"],
)
def test_a_huge_integer_or_deep_nesting_exits_2_naming_the_file(tmp_path, where):
    d = DesignFile(W3).as_dict()
    huge = "1" + "0" * 400
    if where == "geometry.r":
        text = json.dumps(d).replace('"r": 0.064', f'"r": {huge}')
    elif where == "geometry.psi":
        text = json.dumps(d).replace('"psi": [0.0', f'"psi": [{huge}')
    elif where == "limits.s_min":
        text = json.dumps(d).replace('"s_min": 0.05', f'"s_min": {huge}')
    elif where == "inertia.m_a":
        text = json.dumps(d).replace('"inertia": null', f'"inertia": {{"m_a": {huge}}}')
    else:
        text = json.dumps(d).replace('"provenance": {}', '"provenance": ' + "[" * 100_000 + "]" * 100_000)
    assert text != json.dumps(d)
    f = tmp_path / "bad.json"
    f.write_text(text)
    r = rprs("ik", "--pose", "0", "0", "0.3", "0", "0", "0", "--design", f)
    assert r.returncode == 2 and len(errors(r)) == 1 and str(f) in r.stderr, r.stderr
    assert ("nested too deeply" if where == "deep" else f"'{where}'") in r.stderr


# ----------------------------------------------------------------------------- inertias and payload


@pytest.mark.parametrize(
    "field, value",
    [
        ("m_a", 0.0),
        ("m_p", -1.0),
        ("I_l", 0.0),
        ("I_px", 0.0),
        ("m_p", 1e308),
        ("I_b", 1e308),
        ("payload", MAX_PAYLOAD * 1.001),
        ("payload", -0.5),
    ],
)
def test_inertias_without_physical_meaning_are_refused_naming_the_field(tmp_path, field, value):
    f = design(tmp_path, inertia={field: value})
    with pytest.raises(DesignFileError, match=rf"'inertia\.{field}'"):
        DesignFile.load(f)


def test_effort_and_model_use_the_design_files_payload_unless_the_flag_says_otherwise(tmp_path):
    poses = tmp_path / "poses.csv"
    poses.write_text(POSES)
    f = design(tmp_path, inertia={"payload": 5.0})

    def peak(*args):
        r = rprs("effort", "--poses", poses, "--json", *args)
        assert r.returncode == 0, r.stderr
        return np.array(strict_json(r.stdout)["peak_rho"])

    named = peak("--design", "paper-W3", "--payload", "5")
    assert np.array_equal(peak("--design", f), named)  # the file's 5 kg
    assert not np.allclose(named, peak("--design", "paper-W3"))  # which changes the efforts
    assert np.array_equal(peak("--design", f, "--payload", "0"), peak("--design", "paper-W3"))  # the flag wins

    def gravity(*args):
        r = rprs("model", "--pose", "0", "0", "0.3", "0", "0", "0", "--json", *args)
        return np.array(strict_json(r.stdout)["g"])

    # 5 kg at P weighs 5 g along z, and nothing else
    assert gravity("--design", f) - gravity() == pytest.approx([0, 0, 5 * 9.81, 0, 0, 0], abs=1e-9)


def test_a_payload_beyond_the_largest_is_refused_as_the_flag_refuses_it(tmp_path):
    f = design(tmp_path, inertia={"payload": 1e6})
    r = rprs("effort", "--path", "polygon", "--design", f)
    assert r.returncode == 2 and len(errors(r)) == 1 and "'inertia.payload'" in r.stderr
    assert f"{MAX_PAYLOAD:g}" in r.stderr
    assert rprs("effort", "--path", "polygon", "--payload", "1e6").returncode == 2


def test_an_effort_that_overflows_is_named_as_such_not_as_a_singular_j(tmp_path, monkeypatch, capsys):
    from rprs.cli import main
    from rprs.dynamics import effort

    poses = tmp_path / "poses.csv"
    poses.write_text(POSES)
    real = effort.efforts

    def overflowing(*args, **kwargs):
        res = real(*args, **kwargs)
        res.peak[0, 0], res.rms[0, 0] = np.inf, np.nan  # what 1e308 inertias gave
        return res

    monkeypatch.setattr(effort, "efforts", overflowing)
    assert main(["effort", "--poses", str(poses), "--json"]) == 0
    out = strict_json(capsys.readouterr().out)
    assert out["peak_rho"][0] is None and out["rms_rho"][0] is None
    for key in ("peak_rho", "rms_rho", "peak_torque_Nm"):
        assert "overflow" in out[f"{key}_null_reason"] and "singular at" not in out[f"{key}_null_reason"]


# ----------------------------------------------------------------------------- MuJoCo


def test_export_refuses_inertias_mujoco_cannot_load_and_writes_nothing(tmp_path):
    out = tmp_path / "robot.xml"
    zero = design(tmp_path, "zero.json", inertia={"m_a": 0.0, "I_a": 0.0})
    r = rprs("export", "--design", zero, "--out", out)
    assert r.returncode == 2 and "'inertia.m_a'" in r.stderr and not out.exists()
    # Positive, so the design file takes it, but below MuJoCo's smallest mass: MuJoCo is asked first.
    tiny = design(tmp_path, "tiny.json", inertia={"m_a": 1e-20})
    out.write_text("an earlier export\n")
    r = rprs("export", "--design", tiny, "--out", out)
    assert r.returncode == 2 and len(errors(r)) == 1 and "MuJoCo cannot load" in r.stderr and "arm0" in r.stderr
    assert out.read_text() == "an earlier export\n"


def test_the_mujoco_plant_refuses_bodies_mujoco_cannot_take():
    from rprs.control.mujoco_plant import ModelError, load

    with pytest.raises(ModelError, match="arm0"):
        load(W3, Inertia(m_a=1e-20))
    with pytest.raises(ModelError, match="platform"):  # written after compilation, so checked by us
        load(W3, Inertia(I_px=1e-20))


@pytest.mark.parametrize("inertia, says", [({"m_a": 0.0}, "'inertia.m_a'"), ({"I_l": 1e-20}, "MuJoCo cannot load")])
def test_simulate_on_mujoco_refuses_bad_bodies_with_exit_2(tmp_path, inertia, says):
    f = design(tmp_path, geometry=DESIGNS["vp"], inertia=inertia)
    r = rprs(
        "simulate", "--design", f, "--path", "polygon", "--controller", "pc", "--plant", "mujoco",
        "--duration", "0.01", "--no-noise",
    )  # fmt: skip
    assert r.returncode == 2 and len(errors(r)) == 1 and says in r.stderr, r.stderr


# ----------------------------------------------------------------------------- read-only targets


def test_export_refuses_a_read_only_file_even_as_root(tmp_path):
    out = tmp_path / "robot.xml"
    out.write_text("keep me\n")
    out.chmod(0o444)
    r = rprs("export", "--out", out)
    assert r.returncode == 2 and len(errors(r)) == 1 and "is read-only" in r.stderr
    assert out.read_text() == "keep me\n" and (out.stat().st_mode & 0o777) == 0o444
    out.chmod(0o644)  # writable: replaced, as cp would
    assert rprs("export", "--out", out).returncode == 0 and "<mujoco" in out.read_text()


OTHER = "rprs-designfile-test"


@pytest.fixture
def other_user():
    """Another user (created when running as root, as CI does); skipped otherwise."""
    if os.geteuid() != 0:
        pytest.skip("needs root to create another user and to run as it")
    try:
        return pwd.getpwnam(OTHER)
    except KeyError:
        subprocess.run(["useradd", "--no-create-home", "--shell", "/usr/sbin/nologin", OTHER], check=True)
        return pwd.getpwnam(OTHER)


def test_a_file_another_user_owns_is_read_only_to_us_though_its_folder_is_writable(other_user):
    from rprs.util.files import check_writable_file

    with tempfile.TemporaryDirectory() as d:
        os.chmod(d, 0o777)  # the rename would succeed: only the file's mode says no
        out = Path(d) / "robot.xml"
        out.write_text("root's\n")
        out.chmod(0o644)
        pid = os.fork()
        if pid == 0:  # the child, as the other user
            code = 1
            try:
                os.setgid(other_user.pw_gid)
                os.setuid(other_user.pw_uid)
                check_writable_file(out)
            except ValueError as e:
                code = 0 if "is read-only" in str(e) else 2
            finally:
                os._exit(code)
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 0
        assert check_writable_file(out) == out  # root may replace it: a write bit is set


# ----------------------------------------------------------------------------- robots: format 2, and format 1 read


def _ups():
    from rprs.dynamics.robot import get

    return get("ups")


def test_a_file_names_its_robot_and_every_robot_round_trips_exactly(tmp_path):
    from rprs.dynamics.designfile import FORMAT

    ups = _ups()
    cases = [
        (W3, Inertia(m_p=2.5), ReachLimits(s_min=0.1)),
        (ups.designs["spec-check"].replace(R_p=0.125), ups.inertia(payload=1.5), ups.limits(clearance=0.04)),
    ]
    for geom, inertia, limits in cases:
        f = tmp_path / f"{geom.robot_name}.json"
        DesignFile(geom, limits, inertia, {"kind": "poses", "name": "x", "poses": [[0, 0, 0.3, 0, 0, 0]]}).save(f)
        d = json.loads(f.read_text())
        assert d["format"] == FORMAT == "rprs-design/2" and d["robot"] == geom.robot_name
        # The sections are the robot's own dataclass fields, in their order.
        assert list(d["geometry"]) == [fl.name for fl in dataclasses_fields(type(geom))]
        assert list(d["inertia"]) == list(type(inertia).FIELDS)
        back = DesignFile.load(f)
        assert back.geometry == geom and back.limits == limits and back.inertia == inertia
        assert back.robot.name == geom.robot_name
        again = tmp_path / "again.json"
        back.save(again)
        assert again.read_text() == f.read_text()


def dataclasses_fields(cls):
    import dataclasses

    return dataclasses.fields(cls)


def test_a_format_1_file_is_read_as_the_3_rprs_design_it_was(tmp_path):
    v1 = {
        "format": "rprs-design/1",
        "geometry": {"r": 0.1, "l": 0.5, "d_max": 0.8, "delta": 0.02, "psi": [0.0, 2.0, 4.0], "R": None},
        "limits": {"s_min": 0.1},
        "inertia": {"m_p": 2.0},
        "certified_for": {"kind": "path", "path": "polygon", "duration": 120.0},
        "certificate": None,
        "provenance": {"toolkit": "rprs 0.9"},
    }
    f = tmp_path / "v1.json"
    f.write_text(json.dumps(v1))
    back = DesignFile.load(f)
    assert back.robot.name == "rprs"
    assert back.geometry == W3.replace(r=0.1, l=0.5, d_max=0.8, delta=0.02, psi=(0.0, 2.0, 4.0))
    assert back.limits == ReachLimits(s_min=0.1) and back.inertia == Inertia(m_p=2.0)
    assert back.certified_for == v1["certified_for"]
    # Written again, it is a format-2 file naming its robot, and reads back the same.
    back.save(tmp_path / "v2.json")
    d = json.loads((tmp_path / "v2.json").read_text())
    assert d["format"] == "rprs-design/2" and d["robot"] == "rprs"
    assert DesignFile.load(tmp_path / "v2.json") == back
    # Format 1 knew no robot: a "robot" key there is not read as one.
    f.write_text(json.dumps(v1 | {"robot": "ups"}))
    with pytest.raises(DesignFileError, match="unknown field.*'robot'"):
        DesignFile.load(f)


UPS_GEOMETRY = {"R_b": 0.25, "R_p": 0.15, "L_min": 0.3, "stroke": 0.2}


@pytest.mark.parametrize(
    "text, field",
    [
        (json.dumps({"format": "rprs-design/2", "geometry": UPS_GEOMETRY}), "'robot' is missing"),
        (json.dumps({"format": "rprs-design/2", "robot": "hexapod", "geometry": UPS_GEOMETRY}), "'robot' is 'hexapod'"),
        (json.dumps({"format": "rprs-design/2", "robot": 6, "geometry": UPS_GEOMETRY}), "'robot' is 6"),
        # Another robot's fields are unknown fields of this robot's sections, named as such.
        (json.dumps({"format": "rprs-design/2", "robot": "rprs", "geometry": UPS_GEOMETRY}), "'geometry.L_min'"),
        (
            json.dumps({"format": "rprs-design/2", "robot": "ups", "geometry": {"r": 0.1, "l": 0.5, "d_max": 0.8}}),
            "'geometry.d_max'",
        ),
        (
            json.dumps({"format": "rprs-design/2", "robot": "ups", "geometry": {**UPS_GEOMETRY, "strok": 0.1}}),
            "'geometry.strok'",
        ),
        (
            json.dumps(
                {"format": "rprs-design/2", "robot": "ups", "geometry": {"R_b": 0.25, "R_p": 0.15, "L_min": 0.3}}
            ),
            "'geometry.stroke' is missing",
        ),
        (
            json.dumps({"format": "rprs-design/2", "robot": "ups", "geometry": {**UPS_GEOMETRY, "R_p": "wide"}}),
            "'geometry.R_p' must be a finite number",
        ),
        (
            json.dumps({"format": "rprs-design/2", "robot": "ups", "geometry": {**UPS_GEOMETRY, "stroke": -0.1}}),
            "'geometry.stroke'",
        ),
        (
            '{"format": "rprs-design/2", "robot": "ups", "geometry": {"R_b": 0.25, "R_p": 0.15, "L_min": Infinity, '
            '"stroke": 0.2}}',
            "not valid JSON",
        ),
        (
            '{"format": "rprs-design/2", "robot": "ups", "geometry": {"R_b": 0.25, "R_b": 0.3, "R_p": 0.15, '
            '"L_min": 0.3, "stroke": 0.2}}',
            "'R_b' is given twice",
        ),
        (
            json.dumps(
                {"format": "rprs-design/2", "robot": "ups", "geometry": UPS_GEOMETRY, "limits": {"clearance": 0.0}}
            ),
            "'limits.clearance'",
        ),
        (
            json.dumps(
                {"format": "rprs-design/2", "robot": "ups", "geometry": UPS_GEOMETRY, "limits": {"phi_min": 0.1}}
            ),
            "'limits.phi_min'",  # a 3-RPRS limit
        ),
        (
            json.dumps({"format": "rprs-design/2", "robot": "ups", "geometry": UPS_GEOMETRY, "inertia": {"m_c": 0.0}}),
            "'inertia.m_c'",
        ),
        (
            json.dumps({"format": "rprs-design/2", "robot": "ups", "geometry": UPS_GEOMETRY, "inertia": {"m_a": 1.0}}),
            "'inertia.m_a'",  # a 3-RPRS body
        ),
    ],
)
def test_every_bad_format_2_file_names_its_field(tmp_path, text, field):
    f = tmp_path / "bad.json"
    f.write_text(text)
    with pytest.raises(DesignFileError, match=field.replace("(", r"\(")):
        DesignFile.load(f)


def test_a_format_2_file_of_the_6_ups_with_defaults_left_out_takes_the_robots_defaults(tmp_path):
    ups = _ups()
    f = tmp_path / "ups.json"
    f.write_text(json.dumps({"format": "rprs-design/2", "robot": "ups", "geometry": UPS_GEOMETRY}))
    back = DesignFile.load(f)
    assert back.geometry == ups.designs["spec-check"]
    assert back.limits == ups.limits() and back.inertia is None


def test_a_design_file_refuses_limits_or_inertias_of_another_robot():
    ups = _ups()
    with pytest.raises(ValueError, match="not the 6-UPS"):
        DesignFile(ups.designs["spec-check"], ReachLimits())
    with pytest.raises(ValueError, match="not the 3-RPRS"):
        DesignFile(W3, None, ups.inertia())
