"""`cobl reproduce --quick` end to end with the shipped checkpoints (needs the ETH/UCY data)."""

import json

import pytest

from cobl.cli import main
from cobl.eval.reproduce import MULTI_AGENT_PLANNERS, SINGLE_AGENT_PLANNERS, table1_markdown


def test_table1_layout_puts_ours_beside_the_paper():
    agg = {"collision_rate": 12.5, "invalid_rate": 2.5, "goal_error": {"mean": 0.25, "std": 0.1},
           "smoothness": {"mean": 0.5, "std": 0.2}}
    text = table1_markdown({"cobl": agg}, {"cobl": agg, "human": agg})
    rows = text.strip().splitlines()
    assert rows[0].startswith("| Method | Single: Collision (%) | Single: Invalid (%) | Single: Goal error (m) |")
    assert rows[2] == ("| CoBL | 12.5 (0) | 2.5 | 0.25 ± 0.10 (0.20 ± 0.10) | 0.50 ± 0.20 (0.45 ± 0.16) "
                       "| 12.5 (0.5) | 2.5 | 0.25 ± 0.10 (0.41 ± 0.20) | 0.50 ± 0.20 (0.65 ± 0.31) |")
    assert rows[3].startswith("| Human | – (–) | – | – (–) | – (–) | 12.5 (74.5) | 2.5 |")


@pytest.mark.data
@pytest.mark.slow
def test_reproduce_quick_end_to_end(data_dir, tmp_path):
    out = tmp_path / "reproduce"
    assert main(["reproduce", "--quick", "--data-dir", str(data_dir), "--out", str(out), "--no-progress"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["quick"] is True
    assert set(results["suites"]) == {"single-agent", "ucy", "human", "knowledge/full", "knowledge/4s", "knowledge/2s", "knowledge/init"}
    not_run = set(results["not_run"])
    assert not_run <= {"cobl-minus", "diffuser"}  # checkpoints that may not be shipped yet
    assert set(results["suites"]["single-agent"]["planners"]) == set(SINGLE_AGENT_PLANNERS) - not_run
    assert set(results["suites"]["ucy"]["planners"]) == set(MULTI_AGENT_PLANNERS) - not_run
    assert results["suites"]["ucy"]["planners"]["cobl"]["episodes"] == 16  # 8 goals x 2
    assert results["suites"]["human"]["planners"]["human"]["episodes"] == 200
    table1 = (out / "table1.md").read_text()
    for name in ("CoBL", "CoB", "dCoBL", "DCoL", "CBF-QP", "VO", "Human"):
        assert f"| {name} |" in table1
    for name in not_run:
        assert f"Not run: {name}: no shipped checkpoint" in table1
    assert "FourSecTraj" in (out / "table2.md").read_text()
    assert (out / "fig3.png").stat().st_size > 0 and (out / "fig4.png").stat().st_size > 0
