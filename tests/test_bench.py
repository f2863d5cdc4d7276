"""`bt-companion bench`: the paper's table from episode results, and the command end to end."""

from __future__ import annotations

import csv
import math

import cv2
import numpy as np

from bt_companion.cli import main
from bt_companion.sim.bench import (
    PAPER_ROWS,
    aggregate,
    label_counts,
    labels_table,
    markdown_table,
    paper_layout,
    side_by_side,
)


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


def test_paper_layout_puts_the_papers_row_under_ours():
    stats = aggregate([_r("companion", "s3_member_leaves", True, False, 1.5),
                       _r("esfm", "s3_member_leaves", False, False, 3.0),
                       _r("follow_nearest", "s3_member_leaves", False, False, 7.0)])
    text = paper_layout(stats, ["companion", "esfm", "follow_nearest"], ["s3_member_leaves", "mine"])
    lines = text.splitlines()
    table_1 = lines.index("### Table I: comparison with the baselines")
    table_2 = lines.index("### Table II: ablations")
    esfm = lines.index("| esfm | 0 / 0 / 3.00 ± 0.00 | - |", table_1)
    assert lines[esfm + 1] == "| *paper: ESFM* | *10 / 0 / 2.97 ± 0.27* | *-* |"  # Table I, S3
    ours = lines.index("| companion | 100 / 0 / 1.50 ± 0.00 | - |", table_2)  # the companion heads Table II too
    assert lines[ours + 1] == "| *paper: Proposed* | *90 / 0 / 1.07 ± 0.09* | *-* |"
    assert table_1 < esfm < table_2
    other = lines.index("### Other methods")
    assert "| follow_nearest | 0 / 0 / 7.00 ± 0.00 | - |" in lines[other:]
    assert "follow_nearest" not in "\n".join(lines[:other])


def test_paper_rows_hold_the_papers_tables():
    assert set(PAPER_ROWS) == {"mppi_follow", "esfm", "pp", "companion", "companion_no_group_detection",
                               "companion_fixed_cell", "companion_no_space"}
    assert all(len(row.cells) == 5 for row in PAPER_ROWS.values())
    assert PAPER_ROWS["companion"].cells[4] == (95, 5, 0.87, 0.11)  # Proposed, S5
    assert PAPER_ROWS["companion_no_space"].cells[0] == (10, 60, 2.09, 0.13)  # w/o interactive space, S1


def test_failure_labels_are_counted_per_cell_from_csv_text_or_lists():
    results = [{**_r("pp", "s3", False, False, 2.0), "failure_labels": "followed_leaver;lagged"},
               {**_r("pp", "s3", False, False, 2.0), "failure_labels": ["lagged"]},
               {**_r("pp", "s3", True, False, 1.0), "failure_labels": ""},
               {**_r("companion", "s3", True, False, 1.0), "failure_labels": [], "newcomers_excluded": "0"},
               {**_r("esfm", "s4", True, False, 1.0), "failure_labels": "", "newcomers_excluded": "1"}]
    counts = label_counts(results)
    assert counts[("pp", "s3")] == {"followed_leaver": 1, "lagged": 2}
    assert counts[("esfm", "s4")] == {"newcomer_as_obstacle": 1} and not counts[("companion", "s3")]
    table = labels_table(counts, aggregate(results), ["pp", "companion", "esfm"], ["s3"])
    assert "| pp | followed_leaver 1/3, lagged 2/3 |" in table
    assert "| companion | none |" in table and "| esfm | - |" in table


def test_side_by_side_tiles_each_method_with_its_caption(tmp_path):
    plots = []
    for k, colour in enumerate([(255, 0, 0), (0, 0, 255), (0, 255, 0)]):
        img = np.zeros((100, 200, 3), np.uint8)
        img[:] = colour
        path = tmp_path / f"{k}.png"
        cv2.imwrite(str(path), img)
        plots.append((f"method{k}", path))
    side_by_side(tmp_path / "all.png", plots, columns=2, width_px=400)
    out = cv2.imread(str(tmp_path / "all.png"))
    assert out.shape == (2 * (34 + 200), 800, 3)  # 2 columns x 2 rows, each tile scaled to 400 px wide
    assert tuple(out[34 + 100, 200]) == (255, 0, 0) and tuple(out[34 + 100, 600]) == (0, 0, 255)
    assert tuple(out[234 + 34 + 100, 200]) == (0, 255, 0) and tuple(out[234 + 34 + 100, 600]) == (255, 255, 255)


def test_bench_command_writes_csv_tables_and_plots(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--trees", "follow_nearest", "--scenarios", "s1_baseline", "--seeds", "1",
                 "--perception", "oracle", "-o", str(out)]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 1 and rows[0]["method"] == "follow_nearest" and rows[0]["scenario"] == "s1_baseline"
    md = (out / "results.md").read_text()
    assert "| follow_nearest |" in md and "### Failure labels" in md and "methods_s1_baseline.png" in md
    assert cv2.imread(str(out / "success.png")) is not None
    assert cv2.imread(str(out / "methods_s1_baseline.png")) is not None  # seed 0 was recorded for the picture
    assert (out / "episodes" / "follow_nearest_s1_baseline_seed0" / "video.mp4").exists()
    assert "| method | s1_baseline |" in capsys.readouterr().out


def test_bench_refuses_bad_input_before_running(tmp_path, capsys):
    assert main(["bench", "--scenarios", "s9_nothing", "--seeds", "1", "-o", str(tmp_path)]) == 2
    assert "s9_nothing" in capsys.readouterr().err
    assert main(["bench", "--seeds", "0", "-o", str(tmp_path)]) == 2


def test_bench_resumes_from_its_results_csv(tmp_path, capsys):
    out = tmp_path / "bench"
    base = ["bench", "--trees", "follow_nearest", "--scenarios", "s1_baseline", "--perception", "oracle",
            "-o", str(out)]
    assert main([*base, "--seeds", "1"]) == 0
    first = list(csv.DictReader((out / "results.csv").open()))
    capsys.readouterr()
    assert main([*base, "--seeds", "2"]) == 0  # seed 0 is in results.csv: only seed 1 runs
    err = capsys.readouterr().err
    assert "1 of 2 episodes already there" in err and "[1/1] follow_nearest s1_baseline seed 1" in err
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert sorted(r["seed"] for r in rows) == ["0", "1"]
    assert rows[0] == first[0]  # the earlier row kept as it was


def test_bench_refuses_a_damaged_results_csv(tmp_path, capsys):
    out = tmp_path / "bench"
    out.mkdir()
    (out / "results.csv").write_text("method,scenario,seed,perception,faults_file\nfollow_nearest,s1,x,oracle,\n")
    assert main(["bench", "--trees", "follow_nearest", "--scenarios", "s1_baseline", "--seeds", "1",
                 "--perception", "oracle", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "results.csv:2: damaged row" in err and "Traceback" not in err
    (out / "results.csv").write_text("a,b\n1,2\n")
    assert main(["bench", "--trees", "follow_nearest", "--scenarios", "s1_baseline", "--seeds", "1",
                 "--perception", "oracle", "-o", str(out)]) == 2
    assert "not a bench results.csv" in capsys.readouterr().err


def test_bench_without_the_gate_is_a_run_of_its_own(tmp_path, capsys):
    out = tmp_path / "bench"
    base = ["bench", "--trees", "follow_nearest", "--scenarios", "s1_baseline", "--seeds", "1",
            "--perception", "oracle", "-o", str(out)]
    assert main(base) == 0
    assert main([*base, "--no-gate"]) == 0  # not resumed from the gated row: a different episode
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert sorted(r["gate"] for r in rows) == ["False", "True"]
    assert "WITHOUT the command gate" in (out / "results.md").read_text()
    assert (out / "episodes" / "follow_nearest_s1_baseline_seed0_nogate" / "plot.png").exists()
