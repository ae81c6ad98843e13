"""Input robustness of trajectory files: bounded cells, plain numbers, quotes, Parquet dtypes, wide headers."""

import time

import numpy as np
import pytest

from rprs.design.task import MAX_PATH_SAMPLES
from rprs.dynamics.trajectory import read_trajectory

HEADER = "t,X,Y,Z,ALPHA,BETA,GAMMA"
ROWS = ["0,0,0,0.2,0,0,0", "0.5,0,0,0.2,0,0,0", "1,0,0,0.2,0,0,0"]


def _csv(tmp_path, rows, header=HEADER, name="x.csv"):
    f = tmp_path / name
    f.write_text(header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return f


@pytest.mark.parametrize(
    "row, message",
    [
        ("0.5,1e300,0,0.2,0,0,0", "row 3, column X: 1e+300 m is outside the physical range"),
        ("0.5,0,0,0.2,0,2e4,0", "row 3, column BETA: 20000 deg is outside"),
        ("0.5,1_0,0,0.2,0,0,0", "row 3, column X: '1_0' is not a number"),
        ("0.5,\uff11,0,0.2,0,0,0", "row 3, column X: '\uff11' is not a number"),
        ("0.5,0,-inf,0.2,0,0,0", "row 3, column Y: '-inf' is not finite"),
        ("0.5," + "1" * 5000 + ",0,0.2,0,0,0", "... (5,000 characters) is not finite"),
        ('0.5,"0,0,0.2,0,0,0', "row 3, column X: a quote opens there and is never closed"),
    ],
)
def test_bad_cells_are_named_by_line_and_column(tmp_path, row, message):
    f = _csv(tmp_path, [ROWS[0], row, ROWS[2]])
    with pytest.raises(ValueError) as e:
        read_trajectory(f)
    assert message in str(e.value) and str(f) in str(e.value)
    assert len(str(e.value)) < 300


def test_a_huge_velocity_is_refused_before_any_arithmetic(tmp_path):
    header = HEADER + ",dX,dY,dZ,dALPHA,dBETA,dGAMMA"
    rows = [r + ",0,0,0,0,0,0" for r in ROWS]
    rows[1] = ROWS[1] + ",1e300,0,0,0,0,0"
    with pytest.raises(ValueError, match=r"row 3, column dX: 1e\+300 m/s is outside"):
        read_trajectory(_csv(tmp_path, rows, header))


def test_the_cli_exits_2_with_one_line_and_no_warning(tmp_path):
    from conftest import rprs

    f = _csv(tmp_path, [ROWS[0], "0.5,1e300,0,0.2,0,0,0", ROWS[2]])
    r = rprs("reach", "--trajectory", f)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "warning" not in r.stderr


def test_a_wide_header_is_read_in_linear_time(tmp_path):
    extra = ",".join(f"c{k}" for k in range(20_000))
    rows = [r + "," + ",".join("0" * 1 for _ in range(20_000)) for r in ROWS]
    f = _csv(tmp_path, rows, HEADER + "," + extra)
    start = time.perf_counter()
    assert read_trajectory(f).samples == 3
    assert time.perf_counter() - start < 10


def test_the_sample_cap_is_five_million():
    assert MAX_PATH_SAMPLES == 5_000_000


@pytest.fixture
def parquet(tmp_path):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")

    def write(**override):
        cols = {c: pa.array(np.zeros(3)) for c in ("t", "X", "Y", "Z", "ALPHA", "BETA", "GAMMA")}
        cols["t"] = pa.array([0.0, 0.5, 1.0])
        cols.update(override)
        f = tmp_path / "x.parquet"
        pq.write_table(pa.table(cols), f)
        return f

    return pa, write


def test_parquet_non_numeric_columns_and_nulls_are_refused(parquet):
    pa, write = parquet
    with pytest.raises(ValueError, match="column X holds bool entries"):
        read_trajectory(write(X=pa.array([True, False, True])))
    with pytest.raises(ValueError, match=r"column t holds timestamp"):
        read_trajectory(write(t=pa.array([0, 500_000, 1_000_000], pa.timestamp("us"))))
    with pytest.raises(ValueError, match="data row 2, column Y: the cell is empty"):
        read_trajectory(write(Y=pa.array([0.0, None, 0.0])))
    assert read_trajectory(write(X=pa.array([0, 0, 0], pa.int32()))).samples == 3
