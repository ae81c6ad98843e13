"""Result objects that tabulate and draw themselves: their tables hold the numbers in the units they
state, and their figures draw those numbers, every axis labelled with its unit."""

import re

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from conftest import ROOT, W3, push_out_path
from rprs.control import Circle, Disturbances, RunSpec, run_batch, simulate
from rprs.control.batch import RunList
from rprs.control.results import RunStats, SimulationResult
from rprs.design import PoseTask, optimize
from rprs.design.pareto import ParetoResult, pareto
from rprs.design.search import DesignResult, SizingResult
from rprs.dynamics.params import Box

matplotlib.use("Agg")  # the tests draw off-screen; the library never chooses a backend
OFF = Disturbances.off()
UNIT = re.compile(r"\(([^()]+)\)")  # "t (s)": a unit in parentheses


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


def units_of(fig) -> list[tuple[str, str]]:
    """(x unit, y unit) of every axes of a figure; an assertion names an axes without one."""
    out = []
    for ax in fig.axes:
        x, y = UNIT.search(ax.get_xlabel()), UNIT.search(ax.get_ylabel())
        assert x and y, f"an axes is labelled {ax.get_xlabel()!r}, {ax.get_ylabel()!r}: no unit in parentheses"
        out.append((x.group(1), y.group(1)))
    return out


def axes_by_ylabel(fig, text):
    (ax,) = [a for a in fig.axes if text in a.get_ylabel()]
    return ax


# ----------------------------------------------------------------------------- one run


@pytest.fixture(scope="module")
def run():
    return simulate(Circle(), "pc", W3, duration=0.2, disturbances=OFF)


def test_a_runs_table_is_its_csv_with_every_columns_unit(run, tmp_path):
    df = run.to_pandas()
    written = pd.read_csv(run.to_csv(tmp_path / "run.csv"))
    assert list(df.columns) == list(written.columns)
    assert np.allclose(df.to_numpy(), written.to_numpy(), rtol=1e-12, atol=0)
    units = df.attrs["units"]
    assert list(units) == list(df.columns) and units == run.units
    # The numbers are in the units stated: the reference pose is the circle's own (m, rad) at each t (s).
    mu_r = Circle()(df.t.to_numpy())[0]
    assert units["t"] == "s" and units["x_ref"] == "m" and units["alpha_ref"] == "rad"
    assert np.allclose(df[["x_ref", "y_ref", "z_ref", "alpha_ref", "beta_ref", "gamma_ref"]], mu_r, atol=1e-12)
    # rho is J(mu)^-T tau (the measured pose is the true one with the noise off): N m on the revolute joints.
    J = run.robot.jacobian(run.mu, run.geometry)
    tau = df[[f"tau_{n}" for n in ("x", "y", "z", "alpha", "beta", "gamma")]].to_numpy()
    rho = np.linalg.solve(np.transpose(J, (0, 2, 1)), tau[..., None])[..., 0]
    columns = [c for c in df.columns if c.startswith("rho_")]
    assert np.allclose(df[columns].to_numpy(), rho, rtol=1e-9, atol=1e-9)
    assert [units[c] for c in columns] == ["N m" if j.kind == "revolute" else "N" for j in run.robot.joints]
    assert [units[f"tau_{n}"] for n in ("x", "alpha")] == ["N", "N m"] and units["s"] == "1"


def test_a_runs_figure_draws_its_numbers_in_the_units_it_names(run):
    fig = run.plot()
    assert isinstance(fig, matplotlib.figure.Figure)
    pairs = units_of(fig)
    assert ("mm", "mm") in pairs and ("s", "mm") in pairs and ("s", "deg") in pairs
    assert {y for x, y in pairs if x == "s"} >= {j.effort_unit for j in run.robot.joints}
    (err,) = axes_by_ylabel(fig, "p_r - p").get_lines()
    assert np.allclose(err.get_ydata(), 1e3 * run.position_error)  # m drawn in mm
    (ori,) = axes_by_ylabel(fig, "o_r - o").get_lines()
    assert np.allclose(ori.get_ydata(), np.degrees(run.orientation_error))
    revolute = [i for i, j in enumerate(run.robot.joints) if j.kind == "revolute"]
    drawn = np.array([line.get_ydata() for line in axes_by_ylabel(fig, "(N m)").get_lines()])
    assert np.allclose(drawn, run.rho[:, revolute].T)
    # A second run drawn over the first: the same axes, one more line on each error axes.
    run.plot("errors", fig=fig, label="again")
    assert len(fig.axes) == len(pairs) and len(axes_by_ylabel(fig, "p_r - p").get_lines()) == 2


def test_crossings_and_a_guard_stop_are_marked_where_they_happened():
    crossing = simulate(Circle(), "pc", W3, duration=5.0, disturbances=OFF)
    stopped = simulate(push_out_path(), "pc", W3, disturbances=OFF)
    assert crossing.singular_crossings and stopped.stop is not None
    for r, times in ((crossing, crossing.singular_crossings), (stopped, [stopped.stop.time])):
        fig = r.plot(("errors", "efforts"))
        units_of(fig)
        for ax in fig.axes:
            vertical = [line.get_xdata()[0] for line in ax.get_lines() if len(set(line.get_xdata())) == 1]
            assert set(times) <= set(vertical)


def test_a_streamed_run_has_nothing_to_draw(tmp_path):
    r = SimulationResult(RunStats(W3), "pc", "circle", csv=str(tmp_path / "run.csv"))
    for call in (r.plot, r.to_pandas):
        with pytest.raises(ValueError, match="streamed to"):
            call()
    with pytest.raises(ValueError, match="unknown panel"):
        simulate(Circle(), "pc", W3, duration=0.01, disturbances=OFF).plot("speed")


# ----------------------------------------------------------------------------- a batch


@pytest.fixture(scope="module")
def batch():
    specs = [
        RunSpec(c, payload=m, disturbances=OFF, duration=0.3, labels=(("sweep", "payload"), ("value", m)))
        for c, m in (("pc", 0.0), ("ctc", 0.0), ("ctc", 2.0))
    ]
    return run_batch(specs, workers=1, progress=False)


def test_a_batch_is_a_run_list_of_one_row_a_run(batch):
    assert isinstance(batch, RunList) and [o.spec.controller for o in batch] == ["pc", "ctc", "ctc"]
    df = batch.to_pandas()
    assert df.to_dict("records") == [o.row() for o in batch]
    units = df.attrs["units"]
    assert set(units) <= set(df.columns) and "value" not in units  # a label's unit is not known
    assert units["kappa_rms_mm"] == "mm" and units["payload"] == "kg" and units["r"] == "m"
    assert RunList(batch, {"value": "kg"}).to_pandas().attrs["units"]["value"] == "kg"
    assert [o.spec.payload for o in batch.where(controller="ctc")] == [0.0, 2.0]


def test_a_batch_plots_a_metric_against_the_swept_value(batch):
    runs = RunList(batch, {"value": "kg"})
    fig = runs.plot(x="value", y="kappa_rms_mm", by="controller")
    assert units_of(fig) == [("kg", "mm")]
    df = runs.to_pandas()
    (ax,) = fig.axes
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(lines) == {"pc", "ctc"}
    ctc = df[df.controller == "ctc"].sort_values("value")
    assert list(lines["ctc"].get_xdata()) == list(ctc.value)
    assert np.allclose(lines["ctc"].get_ydata(), ctc.kappa_rms_mm)
    assert lines["ctc"].get_ydata()[1] > lines["ctc"].get_ydata()[0]  # a payload CTC does not know of hurts it
    with pytest.raises(ValueError, match="no column"):
        runs.plot(x="speed")


def test_a_batched_run_draws_its_thinned_errors(batch):
    o = batch[0]
    fig = o.plot()
    assert units_of(fig) == [("s", "mm"), ("s", "deg")]
    (err,) = axes_by_ylabel(fig, "p_r - p").get_lines()
    assert np.allclose(err.get_xdata(), o.t) and np.allclose(err.get_ydata(), 1e3 * o.position_error)


# ----------------------------------------------------------------------------- sizing, one objective and several


@pytest.fixture(scope="module")
def single():
    return optimize(Box(0, 0, 0, 0, 0.05, 0.25), seed=3)  # test_sizing's hand-derived case


@pytest.fixture(scope="module")
def front():
    pose = np.array([0.05, 0.0, 0.2, 0.0, 0.0, 0.0])
    return pareto(PoseTask(pose[None, :]), ("size", "margin"), seed=2, pop=32, generations=60)  # test_pareto's


def test_both_sizings_have_one_shape(single, front):
    assert isinstance(single, SizingResult) and isinstance(front, ParetoResult)
    for res in (single, front):
        assert isinstance(res, DesignResult) and res.feasible and res.certified
        assert res.front and all(p.objectives.keys() == set(res.objectives) for p in res.front)
    (point,) = single.front
    assert np.array_equal(point.x, single.x) and point.objectives == {"size": single.objective}
    shared = {"r_m", "l_m", "d_max_m", "size_m", "certified"}
    assert shared <= set(single.to_pandas().columns) and shared <= set(front.to_pandas().columns)


def test_a_single_objective_table_is_its_design_and_certificate(single):
    df = single.to_pandas()
    assert len(df) == 1
    row, units = df.iloc[0], df.attrs["units"]
    assert list(units) == list(df.columns)
    assert np.allclose(row[["r_m", "l_m", "d_max_m"]].astype(float), single.x)
    assert row.size_m == pytest.approx(row.r_m + row.l_m + row.d_max_m, rel=1e-12)  # the size is their sum
    worst = single.report.worst
    assert row.elevation_margin_rad == worst["elevation"].margin and units["elevation_margin_rad"] == "rad"
    assert row.clearance_margin_m == worst["clearance"].margin and units["clearance_margin_m"] == "m"
    assert row.singularity_margin == worst["singularity"].margin and units["singularity_margin"] == "1"
    assert bool(row.certified) and bool(row.feasible)


def test_a_single_objective_figure_shows_the_history_and_the_margins(single):
    fig = single.plot()
    pairs = units_of(fig)
    assert pairs[0] == ("count", "m") and {y for _, y in pairs[1:]} == {"deg", "mm", "1"}
    history = fig.axes[0].get_lines()[0]
    feasible = [h["best_objective"] for h in single.history if h["best_violation"] == 0]
    assert np.allclose(history.get_ydata()[~np.isnan(history.get_ydata())], feasible)
    assert min(feasible) >= single.objective - 1e-9  # the certified design is no worse than the GA's best
    elevation = axes_by_ylabel(fig, "(deg)")
    (bar,) = elevation.patches
    assert bar.get_height() == pytest.approx(np.degrees(single.report.worst["elevation"].margin), abs=1e-12)


def test_a_fronts_table_is_front_csv(front, tmp_path):
    df = front.to_pandas()
    written = pd.read_csv(front.save(tmp_path / "front")[0])
    assert list(df.columns) == list(written.columns) and len(df) == len(front.front)
    pd.testing.assert_frame_equal(df, written, check_dtype=False)
    assert np.allclose(df.size_m, df.r_m + df.l_m + df.d_max_m, rtol=1e-12)
    assert df.attrs["units"]["size_m"] == "m" and df.attrs["units"]["margin_s"] == "1"


def test_a_fronts_figure_draws_the_front(front):
    fig = front.plot(marks=[("a mark", {"size": 0.5, "margin": 0.5})])
    assert units_of(fig) == [("m", "1")]  # margin: the least s, a pure number
    dots = fig.axes[0].get_lines()[0]
    assert np.allclose(dots.get_xdata(), [p.objectives["size"] for p in front.front])
    assert np.allclose(dots.get_ydata(), [p.objectives["margin"] for p in front.front])
    assert "a mark" in fig.axes[0].get_legend_handles_labels()[1]


# ----------------------------------------------------------------------------- the library never picks a backend


def test_the_library_never_switches_the_backend():
    library = [ROOT / d for d in ("control", "design", "dynamics", "src/rprs/util")]
    hits = [
        f"{path.relative_to(ROOT)}:{i}"
        for folder in library
        for path in folder.rglob("*.py")
        for i, line in enumerate(path.read_text().splitlines(), 1)
        if "matplotlib.use(" in line
    ]
    assert not hits, hits
