"""Study scripts run headless and write every file they promise (quick budgets)."""

import pandas as pd


def test_table1_quick_writes_csv_markdown_and_figures(tmp_path):
    from studies import table1

    paths = table1.main(tmp_path, "quick")
    names = {p.name for p in paths}
    assert names == {"table1.csv", "table1.md", "table1_convergence.png", "table1_margins.png"}
    df = pd.read_csv(tmp_path / "table1.csv")
    paper = df[df.source == "paper"]
    assert list(paper.broken_limits) == ["clearance, singularity"] * 3  # the paper's designs, our limits
    ours = df[df.source.str.startswith("ours") & df.feasible]
    assert set(ours.workspace) == {"W1", "W2", "W3"}
    assert not list(tmp_path.glob(".*.tmp"))  # no half-written file left behind


def test_table4_and_figures_quick_write_their_files(tmp_path):
    from studies import figures, table4

    paths = table4.main(tmp_path, "quick")
    assert {p.name for p in paths} == {"table4.csv", "table4.md"}
    df = pd.read_csv(tmp_path / "table4.csv")
    assert len(df) == 12 and df.completed.all()
    assert (df.paper_kappa_rms_mm > 0).all()  # the paper's values printed beside ours
    text = (tmp_path / "table4.md").read_text()
    assert "85 %" in text and "crossings at t = 4." in text
    circle = df[df.path == "circle"]
    assert ((circle.first_crossing_s > 4.2) & (circle.first_crossing_s < 4.5)).all()  # SPEC: t ~ 4.4 s
    paths = figures.main(tmp_path, "quick")
    assert {p.name for p in paths} == {"fig5_circle.png", "fig6_polygon.png", "fig7_error_norms.png"}
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_sensitivity_quick_writes_every_file(tmp_path):
    from studies import sensitivity

    paths = sensitivity.main(tmp_path, "quick", workers=2)
    assert {p.name for p in paths} == {"sensitivity.csv", "sensitivity.md", "fig8_kappa_rms_mm.png",
                                       "fig9_phi_rms_deg.png", "fig10_position_error.png",
                                       "fig11_orientation_error.png"}
    df = pd.read_csv(tmp_path / "sensitivity.csv")
    assert set(df.controller) == {"ctc", "pcwo", "pc"} and (df.sweep == "monte_carlo").sum() == 9
    assert "Monte Carlo" in (tmp_path / "sensitivity.md").read_text()


def test_virtual_prototype_and_animation_quick_write_their_files(tmp_path):
    from studies import animation, virtual_prototype

    paths = virtual_prototype.main(tmp_path, "quick")
    assert {p.name for p in paths} == {"virtual_prototype.csv", "virtual_prototype.md"}
    df = pd.read_csv(tmp_path / "virtual_prototype.csv")
    vp = df[df.design == "vp"]
    assert vp.mujoco_completed.all() and (vp.max_constraint_violation_m < 1e-6).all()
    paper = df[df.design == "paper-W3"]
    assert (~paper.mujoco_completed).all() and paper.mujoco_stop.str.contains("forward singularity").all()
    paths = animation.main(tmp_path, "quick")
    assert {p.name for p in paths} == {"animation.gif", "animation_frame.png"}
    assert all(p.stat().st_size > 10_000 for p in paths)
