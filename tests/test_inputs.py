"""Input files and efforts: one CSV reader (a header required, no column twice, a byte-order mark read), every
pose of a task judged, memory bounded however long the task, messages that say what was found, and no numpy
warning reaching the user."""

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import VP, errors, rprs, strict_json
from rprs.dynamics.effort import CHUNK, TS, Efforts, TaskSamples, efforts, pose_chunks
from rprs.dynamics.paths import read_poses, read_table

HEADER = "X,Y,Z,ALPHA,BETA,GAMMA"
ROWS = "0,0,0.2,0,0,0\n0.01,0,0.22,0,5,0\n"


def _csv(folder, name, text):
    f = folder / name
    f.write_bytes(text.encode("utf-8"))
    return f


# ----------------------------------------------------------------------------- the one reader


@pytest.mark.parametrize(
    "body",
    [
        "0,0,0.2,0,0,0\n0.01,0,0.22,0,5,0\n",
        # A T column in front: read by position, every value would shift by one column.
        "0,0,0,0.2,0,0,0\n1,0.01,0,0.22,0,5,0\n",
    ],
)
@pytest.mark.parametrize("command", ["reach", "effort"])
def test_a_file_without_a_header_is_refused_naming_the_file_and_the_columns(tmp_path, body, command):
    f = _csv(tmp_path, "poses.csv", body)
    r = rprs(command, "--poses", f, "--design", "vp")
    assert r.returncode == 2 and len(errors(r)) == 1, r.stderr
    assert str(f) in r.stderr and "not a header" in r.stderr and HEADER in r.stderr


def test_a_column_named_twice_is_refused_naming_it(tmp_path):
    f = _csv(tmp_path, "twice.csv", f"{HEADER},y\n0,0,0.2,0,0,0,0.3\n")  # names are case-insensitive
    with pytest.raises(ValueError, match="column Y 2 times"):
        read_poses(f)
    r = rprs("reach", "--poses", f)
    assert r.returncode == 2 and len(errors(r)) == 1 and "column Y 2 times" in r.stderr


def test_a_byte_order_mark_is_read_as_the_file_without_it(tmp_path):
    plain = _csv(tmp_path, "plain.csv", f"{HEADER}\n{ROWS}")
    marked = _csv(tmp_path, "marked.csv", f"\ufeff{HEADER}\n{ROWS}")
    assert marked.read_bytes().startswith(b"\xef\xbb\xbf")
    assert np.array_equal(read_poses(marked), read_poses(plain))
    a, b = (rprs("reach", "--poses", f, "--design", "vp", "--json") for f in (plain, marked))
    assert a.returncode == b.returncode == 0, b.stderr
    assert strict_json(a.stdout)["worst"] == strict_json(b.stdout)["worst"]


@pytest.mark.parametrize(
    "body, message",
    [
        ("0,0,0.2,0,0,0\n0,abc,0.2,0,0,0\n", "row 3, column Y: 'abc' is not a number"),
        ("0,0,nan,0,0,0\n", "row 2, column Z: 'nan' is not finite"),
        ("0,0,0.2,0,0,\n", "row 2, column GAMMA: the cell is empty"),
        ("0,0,0.2,0,0,0\n0,0,0.2,0,0,0,9\n", "row 3 has 7 fields, the header 6"),
        # The row is the line of the file, blank lines counted.
        ("0,0,0.2,0,0,0\n\n0,0,inf,0,0,0\n", "row 4, column Z: 'inf' is not finite"),
        ("", "a header but no rows"),
    ],
)
def test_a_bad_cell_is_named_by_its_row_and_column(tmp_path, body, message):
    f = _csv(tmp_path, "bad.csv", f"{HEADER}\n{body}")
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        read_poses(f)


def test_a_bad_pose_file_exits_2_with_one_line_naming_the_flag(tmp_path):
    f = _csv(tmp_path, "bad.csv", f"{HEADER}\n0,abc,0.2,0,0,0\n")
    r = rprs("effort", "--poses", f)
    assert r.returncode == 2 and errors(r) == [
        f"rprs effort: error: --poses {f}: row 2, column Y: 'abc' is not a number"
    ]


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=2, max_size=40),
    st.sampled_from(["{!r}", "{:.6e}", " {!r} ", "{:.17g}"]),
)
def test_every_number_is_read_as_python_reads_it(tmp_path_factory, values, form):
    texts = [form.format(v) for v in values]
    rows = [f"{b},{a}" for a, b in zip(texts[::2], texts[1::2])]  # B first: the columns come in any order
    f = _csv(tmp_path_factory.mktemp("exact"), "t.csv", "b,A\n" + "\n".join(rows) + "\n")
    got = read_table(f, ("A", "B"))
    want = np.array([[float(a), float(b)] for a, b in zip(texts[::2], texts[1::2])])
    assert np.array_equal(got, want)


def test_a_joint_log_is_read_by_the_same_reader(tmp_path):
    headerless = _csv(tmp_path, "j.csv", "0,120,-120,0.5,0.5,0.5\n")
    r = rprs("fk", "--joints-file", headerless)
    assert r.returncode == 2 and "not a header" in r.stderr and "TH1,TH2,TH3,D1,D2,D3" in r.stderr
    marked = _csv(tmp_path, "m.csv", "\ufeffTH1,TH2,TH3,D1,D2,D3\n0,120,-120,0.5,0.5,0.5\n")
    assert read_table(marked, ("TH1", "TH2", "TH3", "D1", "D2", "D3")).tolist() == [[0, 120, -120, 0.5, 0.5, 0.5]]


def test_an_orientation_file_with_a_byte_order_mark_is_read(tmp_path):
    f = tmp_path / "orient.txt"
    f.write_bytes(b"\xef\xbb\xbf0 0 0\n0 3 0\n")
    r = rprs("optimize", "--workspace", "W1", "--orientations", f, "--pop", "8", "--generations", "2", "--json")
    assert r.returncode in (0, 1), r.stderr  # an answer, not "cannot read it"
    assert len(strict_json(r.stdout)["task"]["orientations_rad"]) == 2


# ----------------------------------------------------------------------------- every pose judged


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(1e-6, 0.01), min_size=1, max_size=30), st.integers(0, 2**32 - 1))
def test_every_pose_of_a_timed_file_is_a_sample_whatever_its_times(gaps, seed):
    # The last gap makes the span at least two control periods, which a trajectory needs.
    T = np.r_[0.0, np.cumsum(gaps), sum(gaps) + 2 * TS] + 3.0
    poses = np.random.default_rng(seed).uniform(-0.1, 0.1, (len(T), 6))
    s = TaskSamples.from_poses(np.c_[T, poses])
    assert np.all(np.diff(s.t) > 0)
    own = T - T[0]  # path time runs from the first pose
    k = np.searchsorted(s.t, own)
    assert np.array_equal(s.t[k], own)  # each pose's own time is a sample
    assert np.allclose(s.mu[k], poses, rtol=0, atol=1e-12)  # and there the interpolant is the pose


def test_effort_judges_every_pose_of_a_timed_file_however_close_its_times(tmp_path):
    # Half a millisecond apart: resampled at 1 ms, the second pose, out of reach, was dropped.
    rows = "0,0,0,0.2,0,0,0\n0.0005,5,5,5,0,0,0\n0.003,0,0,0.2,0,0,0\n"
    f = _csv(tmp_path, "fast.csv", "T,X,Y,Z,ALPHA,BETA,GAMMA\n" + rows)
    r = rprs("effort", "--poses", f, "--json")
    assert r.returncode == 1
    out = strict_json(r.stdout)
    assert out["feasible"] is False and out["first_unreachable_time"] == 0.0005
    assert out["first_unreachable_pose"][:3] == [5, 5, 5]
    assert "t = 0.0005 s" in errors(r)[0] and "P = (5, 5, 5) m" in errors(r)[0]
    assert rprs("reach", "--poses", f).returncode == 1  # reach says the same of the same file


def test_effort_on_a_timed_file_shorter_than_two_control_periods_is_refused(tmp_path):
    # It was judged by one sample, and called feasible for a second pose at (5, 5, 5) m.
    f = _csv(tmp_path, "short.csv", "T,X,Y,Z,ALPHA,BETA,GAMMA\n0,0,0,0.2,0,0,0\n0.0005,5,5,5,0,0,0\n")
    r = rprs("effort", "--poses", f, "--design", "vp", "--json")
    assert r.returncode == 2 and len(errors(r)) == 1
    assert "column t" in errors(r)[0] and "two control periods" in errors(r)[0]


def test_effort_on_a_short_timed_file_is_timed(tmp_path):
    f = _csv(tmp_path, "short.csv", "T,X,Y,Z,ALPHA,BETA,GAMMA\n0,0,0,0.2,0,0,0\n0.0025,0.00001,0,0.2,0,0,0\n")
    r = rprs("effort", "--poses", f, "--design", "vp", "--json")
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    assert out["samples"] == 4 and out["sample_period_s"] == TS  # 0, 1, 2 ms and the pose at 2.5 ms
    assert None not in out["peak_time"] and "peak_time_null_reason" not in out


def test_effort_names_the_unreachable_pose_of_an_untimed_file(tmp_path):
    f = _csv(tmp_path, "still.csv", f"{HEADER}\n0,0,0.2,0,0,0\n5,5,5,0,0,0\n")
    r = rprs("effort", "--poses", f, "--json")
    assert r.returncode == 1
    out = strict_json(r.stdout)
    assert out["first_unreachable_pose_number"] == 2 and "first_unreachable_time" not in out
    assert "its pose 2 (P = (5, 5, 5) m" in errors(r)[0]
    untimed = strict_json(rprs("effort", "--poses", _csv(tmp_path, "ok.csv", f"{HEADER}\n{ROWS}"), "--json").stdout)
    assert "no T column" in untimed["peak_time_null_reason"]


# ----------------------------------------------------------------------------- long tasks


def test_effort_on_a_file_past_the_bound_exits_2_stating_it(tmp_path):
    f = _csv(tmp_path, "long.csv", "T,X,Y,Z,ALPHA,BETA,GAMMA\n0,0,0,0.2,0,0,0\n1e8,0.01,0,0.2,0,0,0\n")
    r = rprs("effort", "--poses", f)
    assert r.returncode == 2 and len(errors(r)) == 1  # not a MemoryError (exit 3) or a machine out of memory
    assert str(f) in r.stderr and "1e+11 samples" in r.stderr and "at most 1e+10 samples" in r.stderr


def test_effort_holds_a_bounded_piece_of_a_long_task_at_once(tmp_path):
    # 100 s is 100 001 samples: more than CHUNK, so a bounded evaluation takes them in pieces.
    f = _csv(
        tmp_path, "long.csv", "T,X,Y,Z,ALPHA,BETA,GAMMA\n0,0,0,0.2,0,0,0\n50,0.01,0,0.2,0,0,0\n100,0,0,0.2,0,0,0\n"
    )
    spy = (
        "import sys, rprs.dynamics.effort as e\n"
        "real, seen = e.efforts, []\n"
        "e.efforts = lambda s, *a, **k: seen.append(len(s)) or real(s, *a, **k)\n"
        "from rprs.cli import main\n"
        f"code = main(['effort', '--poses', {str(f)!r}, '--design', 'vp', '--json'])\n"
        "print(max(seen), sum(seen), file=sys.stderr)\n"
        "sys.exit(code)\n"
    )
    r = subprocess.run([sys.executable, "-c", spy], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    biggest, total = map(int, r.stderr.split()[-2:])
    assert total == strict_json(r.stdout)["samples"] == 100_001
    assert biggest <= CHUNK + 3  # a piece, and the poses' own times within it


def test_efforts_taken_piece_by_piece_are_those_of_one_call():
    table = np.c_[
        [0.0, 0.4, 1.0, 1.7], [0, 0.01, 0.02, 0], [0, 0, 0.01, 0.01], [0.2, 0.21, 0.2, 0.19], np.zeros((4, 3))
    ]
    whole = efforts(TaskSamples.from_poses(table), VP)
    pieces = list(pose_chunks(table, chunk=300))
    assert len(pieces) == 6
    merged = Efforts.merge([efforts(p, VP) for p in pieces], [len(p) for p in pieces])
    assert np.array_equal(merged.peak, whole.peak) and np.array_equal(merged.peak_time, whole.peak_time)
    assert np.allclose(merged.rms, whole.rms, rtol=1e-13, atol=0)


# ----------------------------------------------------------------------------- optimize


def test_optimize_with_effort_bounds_on_a_pose_file_exits_2(tmp_path):
    f = _csv(tmp_path, "still.csv", f"{HEADER}\n0,0,0.2,0,0,0\n0.01,0,0.2,0,0,0\n")
    for flags in (("--max-torque", "5"), ("--objectives", "size,force")):
        r = rprs("optimize", "--poses", f, *flags, "--quiet")
        assert r.returncode == 2 and len(errors(r)) == 1 and "need a task in time" in r.stderr, r.stderr


def test_an_effort_bound_out_of_reach_is_what_binds_and_is_named():
    r = rprs("optimize", "--path", "polygon", "--max-torque", "1e-300", "--pop", "8", "--generations", "3", "--json")
    assert r.returncode == 1
    out = strict_json(r.stdout)
    assert out["binding"] == ["max_torque"]  # not the reach limits, which alone admit a design
    assert "The reach limits alone are met" in out["message"] and "loosen the bound" in out["message"]
    assert "may find one" not in out["message"]
    assert "warning" not in r.stderr  # the overflowing ratio of peak to bound is expected, and handled


def test_a_circle_that_the_bisection_bounds_does_not_ask_for_a_larger_budget():
    r = rprs("optimize", "--path", "circle", "--pop", "8", "--generations", "3", "--json")
    assert r.returncode == 1
    out = strict_json(r.stdout)
    assert out["max_orientation_scale"] < 1 and "bisecting the orientation scale" in out["message"]
    assert "larger budget" not in out["message"]
    assert "no design follows" not in r.stderr  # the search claims only what it found
    assert set(out["binding"]) <= set(out["message"].split(": ", 1)[1].split(" could")[0].split(", "))


@pytest.mark.parametrize("flag, value, bound", [("--tilt", "1e300", "90"), ("--yaw", "181", "180")])
def test_tilt_and_yaw_beyond_their_range_exit_2(flag, value, bound):
    r = rprs("optimize", "--workspace", "W1", flag, value)
    assert r.returncode == 2 and len(errors(r)) == 1 and f"beyond {bound} deg" in r.stderr


# ----------------------------------------------------------------------------- numpy warnings


@pytest.mark.parametrize(
    "args",
    [("ik", "--pose", "0", "0", "0.2", "0", "0", "0"), ("reach", "--workspace", "W1"), ("effort", "--path", "polygon")],
)
def test_a_vanishing_platform_radius_gives_an_answer_and_no_warning(args):
    r = rprs(*args, "--r", "1e-300")
    assert r.returncode == 1
    assert "warning" not in r.stderr and "RuntimeWarning" not in r.stderr
    assert "clearance" in r.stdout + r.stderr or "singularity" in r.stdout + r.stderr
