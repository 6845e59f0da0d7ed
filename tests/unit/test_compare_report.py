"""processes/tools/compare_report.py: the tables' cells and the HTML."""

from zenav.processes.tools.compare import stats
from zenav.processes.tools.compare_report import cell, md_to_html


def test_stats_and_cells_show_mean_and_spread_over_seeds():
    s = stats([1.0, 3.0, None])
    assert s["mean"] == 2.0 and s["std"] == 1.0 and s["values"] == [1.0, 3.0, None]
    assert cell(s, ".2f") == "2.00 ± 1.00"
    assert cell(stats([0.5]), ".2f") == "0.50"
    assert cell(stats([None]), ".2f") == "n/a"


def test_html_has_the_tables_and_embeds_the_pictures(tmp_path):
    (tmp_path / "a.png").write_bytes(b"\x89PNG fake")
    page = md_to_html(["# T", "", "| a | b |", "|---|---|", "| 1 | 2 |", "", "![cap](a.png)"], tmp_path)
    assert "<h1>T</h1>" in page and "<th>a</th>" in page and "<td>2</td>" in page
    assert "data:image/png;base64,iVBORyBmYWtl" in page
