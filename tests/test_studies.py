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
