"""``bt-companion eval-groups``: the contract's flags, outputs and errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from eth_data import DATA

from bt_companion.cli import main


def write_sequence(tmp_path: Path) -> tuple[Path, Path]:
    """Persons 1 and 2 walk together; 3 walks alone the other way; 4 crosses. Step 10, 2.5 Hz."""
    rows = []
    for k in range(30):
        f, t = 10 * k, 0.4 * k
        rows.append((f, 1, 1.2 * t, 0.0, 1.2, 0.0))
        rows.append((f, 2, 1.2 * t, 0.75, 1.2, 0.0))
        rows.append((f, 3, 20.0 - 1.1 * t, 3.0, -1.1, 0.0))
        if k >= 10:
            rows.append((f, 4, 10.0, -8.0 + 1.0 * (t - 4.0), 0.0, 1.0))
    obs = tmp_path / "obsmat.txt"
    obs.write_text("".join(f"{f:.7e} {i:.7e} {x:.7e} 0 {y:.7e} {vx:.7e} 0 {vy:.7e}\n"
                           for f, i, x, y, vx, vy in rows))
    groups = tmp_path / "groups.txt"
    groups.write_text(" 1 2\n 3\n")
    return obs, groups


def test_json_and_predictions(tmp_path, capsys):
    obs, groups = write_sequence(tmp_path)
    pred = tmp_path / "out" / "pred.csv"
    rc = main(["eval-groups", "--obsmat", str(obs), "--groups", str(groups), "--window-s", "3.2",
               "--stride-s", "1.6", "--predictions-out", str(pred), "--json"])
    assert rc == 0
    r = json.loads(capsys.readouterr().out)
    assert set(r) >= {"gmitre", "exact", "singletons", "windows", "people", "window_s", "stride_s"}
    assert r["gmitre"]["f1"] == pytest.approx(1.0)
    assert r["exact"]["f1"] == pytest.approx(1.0)
    assert r["singletons"]["f1"] < 0.9
    with pred.open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["window_start_frame", "window_end_frame", "ped_id", "group"]
    first = [r_ for r_ in rows if r_["window_start_frame"] == "0"]
    labels = {int(r_["ped_id"]): r_["group"] for r_ in first}
    assert labels[1] == labels[2] != labels[3]
    assert first[0]["window_end_frame"] == "70"  # 8 annotations of step 10
    per_window = {}
    for r_ in rows:
        per_window.setdefault(r_["window_start_frame"], []).append(int(r_["ped_id"]))
    assert all(len(v) == len(set(v)) for v in per_window.values())  # one row per person per window


def test_table_output(tmp_path, capsys):
    obs, groups = write_sequence(tmp_path)
    assert main(["eval-groups", "--obsmat", str(obs), "--groups", str(groups)]) == 0
    out = capsys.readouterr().out
    assert "G-MITRE partition" in out and "G-MITRE threshold" in out and "G-MITRE singletons" in out
    assert "exact-group partition" in out


def test_method_picks_what_is_scored_and_the_baselines_stay_beside_it(tmp_path, capsys):
    obs, groups = write_sequence(tmp_path)
    scores = {}
    for method in ("partition", "threshold", "singletons"):
        assert main(["eval-groups", "--obsmat", str(obs), "--groups", str(groups), "--method", method,
                     "--json"]) == 0
        r = json.loads(capsys.readouterr().out)
        assert r["method"] == method and set(r) >= {"threshold", "singletons"}
        scores[method] = r
    # persons 1 and 2 walk abreast at one velocity: both detectors find them; everyone alone does not
    assert scores["threshold"]["gmitre"]["f1"] == pytest.approx(1.0)
    floor = scores["partition"]["singletons"]["f1"]
    assert scores["singletons"]["gmitre"]["f1"] == pytest.approx(floor) and floor < 0.9
    assert scores["partition"]["threshold"] == scores["threshold"]["threshold"]
    assert scores["partition"]["params"] is not None and scores["threshold"]["params"] is None
    with pytest.raises(SystemExit) as exc:  # argparse: one usage line naming the choices, exit 2
        main(["eval-groups", "--obsmat", str(obs), "--groups", str(groups), "--method", "magic"])
    assert exc.value.code == 2 and "invalid choice: 'magic'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--window-s", "0"], "--window-s must be a number of seconds"),
        (["--stride-s", "nan"], "--stride-s must be a number of seconds"),
    ],
)
def test_bad_flags_exit_2(tmp_path, capsys, argv, match):
    obs, groups = write_sequence(tmp_path)
    assert main(["eval-groups", "--obsmat", str(obs), "--groups", str(groups), *argv]) == 2
    assert match in capsys.readouterr().err


def test_bad_file_exit_2_names_file_and_line(tmp_path, capsys):
    obs, groups = write_sequence(tmp_path)
    groups.write_text("1 2\n1 77\n")
    assert main(["eval-groups", "--obsmat", str(obs), "--groups", str(groups)]) == 2
    err = capsys.readouterr().err
    assert "groups.txt:2" in err and "77" in err and "Traceback" not in err


@pytest.mark.slow
@pytest.mark.skipif(not (DATA / "seq_hotel" / "obsmat.txt").exists(), reason="ETH data not present")
def test_real_hotel_beats_the_singletons_floor(capsys):
    d = DATA / "seq_hotel"
    assert main(["eval-groups", "--obsmat", str(d / "obsmat.txt"), "--groups", str(d / "groups.txt"),
                 "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["windows"] > 300 and r["people"] == 390
    assert r["singletons"]["f1"] == pytest.approx(0.80, abs=0.02)
    assert r["gmitre"]["f1"] > r["singletons"]["f1"] + 0.1
    assert np.isfinite(r["exact"]["f1"])


@pytest.mark.slow
@pytest.mark.skipif(not (DATA / "seq_eth" / "obsmat.txt").exists(), reason="ETH data not present")
@pytest.mark.parametrize(("sequence", "target"), [("seq_eth", 0.88), ("seq_hotel", 0.93)])
def test_real_sequences_meet_the_gmitre_targets_with_one_parameter_set(sequence, target, capsys):
    # in-sample: the defaults were chosen on these sequences (the cross-sequence figures are
    # benchmarks/fit_grouping.py's); a guard against regressions, not a measure of transfer
    d = DATA / sequence
    assert main(["eval-groups", "--obsmat", str(d / "obsmat.txt"), "--groups", str(d / "groups.txt"),
                 "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["gmitre"]["f1"] >= target, r["gmitre"]


@pytest.mark.parametrize(
    ("obs_text", "groups_text", "flags", "expected"),
    [
        (None, "1 2\nnan 3\n", [], "groups.txt:2: IDs must be integers"),
        (None, "1 2\n", ["--window-s", "1e308"], "--window-s must be a number of seconds in (0, 3600]"),
        ("1e300 1 0 0 0 0 0 0\n", "1 2\n", [], "obsmat.txt:1: frame and id must be integers"),
    ],
)
def test_hostile_numbers_are_one_line_errors(tmp_path, capsys, obs_text, groups_text, flags, expected):
    obs, groups = write_sequence(tmp_path)
    if obs_text is not None:
        obs.write_text(obs_text)
    groups.write_text(groups_text)
    assert main(["eval-groups", "--obsmat", str(obs), "--groups", str(groups), *flags]) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1
