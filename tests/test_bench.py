"""`bt-companion bench`: the paper's table from episode results, and the command end to end."""

from __future__ import annotations

import csv
import math

import cv2

from bt_companion.cli import main
from bt_companion.sim.bench import aggregate, markdown_table


def _r(method, scenario, success, collision, cd):
    return {"method": method, "scenario": scenario, "seed": 0, "success": success, "collision": collision,
            "comfortable_distance_m": cd}


def test_aggregate_and_table_in_the_papers_layout():
    results = [_r("A", "s1", True, False, 1.0), _r("A", "s1", False, True, 2.0), _r("A", "s1", True, False, 3.0),
               _r("A", "s1", "true", "false", None), _r("B", "s1", False, False, 1.5)]
    stats = aggregate(results)
    a = stats[("A", "s1")]
    assert a.episodes == 4 and a.success_pct == 75.0 and a.collision_pct == 25.0
    assert a.cd_mean_m == 2.0 and math.isclose(a.cd_std_m, math.sqrt(2 / 3))
    table = markdown_table(stats, ["A", "B"], ["s1", "s2"])
    assert "| A | 75 / 25 / 2.00 ± 0.82 | - |" in table
    assert "| B | 0 / 0 / 1.50 ± 0.00 | - |" in table


def test_bench_command_writes_csv_table_and_plot(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--trees", "follow_nearest", "--scenarios", "s1_baseline", "--seeds", "1",
                 "-o", str(out)]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 1 and rows[0]["method"] == "FollowNearest" and rows[0]["scenario"] == "s1_baseline"
    assert "| FollowNearest |" in (out / "results.md").read_text()
    assert cv2.imread(str(out / "success.png")) is not None
    assert "| method | s1_baseline |" in capsys.readouterr().out


def test_bench_refuses_bad_input_before_running(tmp_path, capsys):
    assert main(["bench", "--scenarios", "s9_nothing", "--seeds", "1", "-o", str(tmp_path)]) == 2
    assert "s9_nothing" in capsys.readouterr().err
    assert main(["bench", "--seeds", "0", "-o", str(tmp_path)]) == 2
