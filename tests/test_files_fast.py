"""Fast files (issue 22): the tables the toolkit writes read back bit for bit, with the columns they had.

Every CSV writer goes through ``rprs.dynamics.numtext.format_rows`` (via ``paths.write_table``
or, streamed, chunk by chunk); what it writes must read back (``paths.read_table``, pandas,
Python's ``float``) to the very doubles written. How fast it is lives in ``bench/cli.py``.
"""

import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from conftest import VP, rprs, strict_json
from rprs.dynamics.numtext import format_rows
from rprs.dynamics.paths import Circle, read_table, write_table
from rprs.util.jsonout import strict

POSE_HEADER = "X,Y,Z,ALPHA,BETA,GAMMA"

# Where a decimal of 17 digits has the least room: powers of two (the gap below is half the gap
# above) and of ten, their neighbours, the subnormals and the largest doubles.
_p2 = np.ldexp(1.0, np.arange(-1074, 1024))
_p10 = 10.0 ** np.arange(-300, 301)
HARD = np.r_[_p2, np.nextafter(_p2, 0), np.nextafter(_p2, np.inf), _p10, np.nextafter(_p10, 0), 5e-324, 2.2e-308]
HARD = np.r_[HARD, -HARD, 0.0, -0.0, np.finfo(float).max]
HARD = HARD[np.isfinite(HARD)]
finite = st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.sampled_from(HARD.tolist()))
tables = st.tuples(st.integers(1, 25), st.integers(1, 7)).flatmap(
    lambda shape: hnp.arrays(np.float64, shape, elements=finite)
)


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


@settings(max_examples=300, deadline=None)
@given(tables)
def test_every_finite_double_written_reads_back_bit_for_bit(data):
    columns = [f"C{j}" for j in range(data.shape[1])]
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "table.csv"
        write_table(f, columns, data)
        lines = f.read_text().splitlines()
        back = read_table(f, columns)
    assert lines[0] == ",".join(columns) and len(lines) == len(data) + 1
    assert np.array_equal(bits(back), bits(data))  # pandas, as every command reads
    by_python = np.array([[float(cell) for cell in line.split(",")] for line in lines[1:]])
    assert np.array_equal(bits(by_python), bits(data))  # and strtod, as any other program does


def test_a_long_table_is_written_block_by_block_in_order(tmp_path):
    # Three blocks of ROWS_PER_BLOCK rows or fewer (formatted two at a time): every row in its place.
    from rprs.dynamics import paths

    rng = np.random.default_rng(7)
    n = 2 * paths.ROWS_PER_BLOCK + 1001
    data = rng.integers(0, 2**63 - 1, (n, 6), dtype=np.int64).view(np.float64)  # every exponent
    data[~np.isfinite(data)] = 1.5
    data[:, 0] = np.arange(n)  # each row says where it belongs
    write_table(tmp_path / "long.csv", [f"C{j}" for j in range(6)], data)
    assert np.array_equal(bits(read_table(tmp_path / "long.csv", [f"C{j}" for j in range(6)])), bits(data))


@settings(max_examples=200, deadline=None)
@given(st.tuples(st.integers(1, 20), st.integers(1, 6)).flatmap(lambda s: hnp.arrays(np.float64, s)))
def test_a_nan_is_an_empty_cell_and_an_infinity_is_named(data):
    lines = format_rows(data).split("\n")
    assert lines[-1] == "" and len(lines) == len(data) + 1  # one line a row, each ending in a newline
    for row, line in zip(data, lines[:-1]):
        cells = line.split(",")
        assert len(cells) == data.shape[1]
        for x, cell in zip(row.tolist(), cells):
            if math.isnan(x):
                assert cell == ""
            elif math.isinf(x):
                assert cell == ("inf" if x > 0 else "-inf")
            else:
                assert bits(float(cell)) == bits(x)


def _joint_log(tmp_path, seconds=0.3):
    """A log of the vp circle's joints (deg, m), as a user's tool writes it (repr of every number)."""
    from rprs.dynamics.kinematics import ik

    mu = Circle(orientation_scale=0.2)(np.arange(0.0, seconds, 1e-3))[0]
    Q = ik(mu, VP).q
    rows = np.c_[np.degrees(Q[:, :3]), Q[:, 3:]]
    f = tmp_path / "joints.csv"
    f.write_text("TH1,TH2,TH3,D1,D2,D3\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows.tolist()))
    return f


def _expected_rows(joints_file):
    """What fk --joints-file --out must write: fk_track's poses of the file's joints, in m and deg."""
    from rprs.dynamics.forward_kinematics import fk_track

    table = read_table(joints_file, ("TH1", "TH2", "TH3", "D1", "D2", "D3"))
    track = fk_track(np.c_[table[:, :3] * (math.pi / 180), table[:, 3:]], VP)
    return np.c_[track.poses[:, :3], np.degrees(track.poses[:, 3:])], track


def test_fk_out_keeps_its_header_and_writes_the_poses_bit_for_bit(tmp_path):
    joints = _joint_log(tmp_path)
    out = tmp_path / "poses.csv"
    r = rprs("fk", "--joints-file", joints, "--design", "vp", "--out", out)
    assert r.returncode == 0, r.stderr
    expected, _ = _expected_rows(joints)
    lines = out.read_text().splitlines()
    assert lines[0] == POSE_HEADER and len(lines) == len(expected) + 1
    assert all(line.count(",") == 5 for line in lines)
    assert np.array_equal(bits(read_table(out, POSE_HEADER.split(","))), bits(expected))


def test_fk_out_with_failed_rows_keeps_the_earlier_result_and_leaves_those_rows_empty(tmp_path):
    joints = _joint_log(tmp_path)
    out = tmp_path / "poses.csv"
    assert rprs("fk", "--joints-file", joints, "--design", "vp", "--out", out).returncode == 0
    earlier = out.read_bytes()
    lines = joints.read_text().splitlines()
    for k in (7, 150):  # data rows 7 and 150: a stroke beyond d_max, so no pose
        cells = lines[k + 1].split(",")
        lines[k + 1] = ",".join(cells[:3] + ["2.0"] + cells[4:])
    joints.write_text("\n".join(lines) + "\n")
    r = rprs("fk", "--joints-file", joints, "--design", "vp", "--out", out, "--json")
    assert r.returncode == 1, r.stderr
    partial = tmp_path / "poses.incomplete.csv"
    assert out.read_bytes() == earlier and strict_json(r.stdout)["csv"] == str(partial)
    written = partial.read_text().splitlines()
    assert written[0] == POSE_HEADER and written[8] == ",,,,," and written[151] == ",,,,,"
    expected, track = _expected_rows(joints)
    assert track.failed == [7, 150]
    back = pd.read_csv(partial).to_numpy()
    assert np.isnan(back[[7, 150]]).all()
    ok = np.setdiff1d(np.arange(len(expected)), [7, 150])
    assert np.array_equal(bits(back[ok]), bits(expected[ok]))


@settings(max_examples=200, deadline=None)
@given(
    st.one_of(
        hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=3, max_side=5)),
        hnp.arrays(np.int64, hnp.array_shapes(max_dims=2, max_side=5)),
        hnp.arrays(np.bool_, hnp.array_shapes(max_dims=2, max_side=5)),
    )
)
def test_strict_json_of_an_array_is_that_of_its_numbers_one_by_one(a):
    # --json takes a joint log's poses as one array; the answer must be that of the list of numbers
    whole = strict({"a": a, "b": [a]}, {"a": "because"})
    one_by_one = strict({"a": a.tolist(), "b": [a.tolist()]}, {"a": "because"})
    assert whole == one_by_one
    assert all(type(x) is type(y) for x, y in zip(np.ravel(whole["a"]), np.ravel(one_by_one["a"])))


def test_a_streamed_run_and_a_run_held_in_memory_write_the_same_bytes(tmp_path):
    from rprs.control import Disturbances, simulate
    from rprs.control.results import table_columns

    kw: dict[str, Any] = {"duration": 0.3, "seed": 2, "disturbances": Disturbances()}
    held = simulate(Circle(), "pc", **kw)
    held.to_csv(tmp_path / "held.csv")
    simulate(Circle(), "pc", out=tmp_path / "streamed.csv", **kw)
    assert (tmp_path / "held.csv").read_bytes() == (tmp_path / "streamed.csv").read_bytes()
    cols = table_columns(held.t, held.mu_r, held.mu, held.tau, held.eta, held.rho, held.s)
    back = pd.read_csv(tmp_path / "held.csv")
    assert list(back.columns) == list(cols)
    assert np.array_equal(bits(back.to_numpy()), bits(np.column_stack(list(cols.values()))))
