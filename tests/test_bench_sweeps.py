"""`bt-companion bench` sweeps, execution modes (serial, pool, Ray), crashes recorded and resume with sweeps."""

from __future__ import annotations

import builtins
import csv
import os
import time
from pathlib import Path

import cv2
import pytest

from bt_companion.cli import main
from bt_companion.errors import UserError
from bt_companion.sim import bench
from bt_companion.sim.bench import (
    CSV_FIELDS,
    CsvAppender,
    crash_result,
    csv_fields,
    episode_key,
    parse_sweeps,
    plot_sweep,
    read_csv,
    run_jobs,
    sweep_columns,
    sweep_table,
    write_csv,
)

#: Metrics that measure the machine (wall-clock), not the episode, and the paths that name where it ran.
#: ``reasoner_latency_s`` is wall-clock too for a reasoner without a latency model (the geometric one
#: of these episodes: its compute time); with a latency model it is sim time, and compared.
#: ``tick_overruns`` counts ticks slower than the period, on the wall clock.
NOT_COMPARED = {"tick_ms_p50", "tick_ms_p95", "real_time_factor", "reasoner_latency_s", "tick_overruns", "tree_file",
                "decisions", "record_dir"}


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


# --------------------------------------------------------------------------- parsing


def test_sweep_flags_are_typed_and_their_product_is_every_combination():
    sweep = parse_sweeps(["group_size=3,5", "reasoner=offline,gpt-4.1", "accuracy=0.5,1", "latency=0,1.5"])
    assert sweep.values == {"group_size": (3, 5), "reasoner": ("offline", "gpt-4.1"), "accuracy": (0.5, 1.0),
                            "latency": (0.0, 1.5)}
    combos = sweep.combinations()
    assert len(combos) == 16 and len({tuple(c.items()) for c in combos}) == 16
    assert combos[0] == {"group_size": 3, "reasoner": "offline", "accuracy": 0.5, "latency": 0.0}
    assert combos[-1] == {"group_size": 5, "reasoner": "gpt-4.1", "accuracy": 1.0, "latency": 1.5}
    assert parse_sweeps([]).combinations() == [{}]


@pytest.mark.parametrize(("spec", "message"), [
    ("group_size=3,4", "--sweep group_size=3,4: group_size=4: no scenario group_size_4; sizes: 3, 5, 7, 9, 12"),
    ("accuracy=1.5", "--sweep accuracy=1.5: accuracy=1.5: must be an accuracy in 0..1"),
    ("accuracy=nan", "must be an accuracy in 0..1"),
    ("latency=-1", "--sweep latency=-1: latency=-1: must be seconds in 0..3600"),
    ("latency=fast", "must be seconds"),
    ("group_size=3,,5", "--sweep group_size=3,,5: an empty value"),
    ("group_size=3,3", "group_size=3: given twice"),
    ("groupsize=3", "--sweep: unknown sweep key 'groupsize' (did you mean 'group_size'?)"),
    ("group_size", "--sweep group_size: give KEY=V1,V2,..."),
    ("nothere.yaml", "--sweep nothere.yaml: no such file"),
])
def test_bad_sweep_flags_are_one_line_errors(spec, message):
    with pytest.raises(UserError) as err:
        parse_sweeps([spec])
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_key_given_twice_is_an_error():
    with pytest.raises(UserError, match="sweep key 'latency' given twice"):
        parse_sweeps(["latency=1", "latency=2"])


def test_sweep_file(tmp_path):
    good = _write(tmp_path / "s.yaml", "format: bt_companion.sweep/1\nsweep:\n  group_size: [3, 12]\n"
                                       "  reasoner: [paper-group-size]\n  accuracy: 0.8\n")
    sweep = parse_sweeps([str(good), "latency=2"])  # a file and a flag together
    assert sweep.values == {"group_size": (3, 12), "reasoner": ("paper-group-size",), "accuracy": (0.8,),
                            "latency": (2.0,)}
    assert sweep.origins["group_size"] == f"{good}:3"
    cases = {
        "format: bt_companion.sweep/2\nsweep: {latency: [1]}\n": "{p}:1: format: bt_companion.sweep/2: must be",
        "sweep: {latency: [1]}\n": "{p}:1: format: missing: must be bt_companion.sweep/1",
        "format: bt_companion.sweep/1\nsweep: {latency: [1]}\nseeds: 3\n": "{p}:3: seeds: unknown field",
        "format: bt_companion.sweep/1\nsweep:\n  colour: [red]\n": "{p}:3: unknown sweep key 'colour'",
        "format: bt_companion.sweep/1\nsweep:\n  group_size:\n    - 3\n    - 4\n": "{p}:5: group_size=4: no scenario",
        "format: bt_companion.sweep/1\nsweep: [1, 2]\n": "{p}:2: sweep: must be a mapping",
        "format: bt_companion.sweep/1\nsweep:\n  latency: [{a: 1}]\n": "{p}:3: sweep: latency: values must be",
        "format: bt_companion.sweep/1\nsweep:\n  latency: [1, true]\n": "latency=True: must be seconds",
        "- a\n": "{p}: a sweep file must be a mapping",
        "format: [\n": "{p}:",
    }
    for i, (text, message) in enumerate(cases.items()):
        path = _write(tmp_path / f"bad{i}.yaml", text)
        with pytest.raises(UserError) as err:
            parse_sweeps([str(path)])
        assert message.format(p=path) in str(err.value), (text, str(err.value))
        assert "\n" not in str(err.value)


# --------------------------------------------------------------------------- what the keys do to a job


def _job(config=None):
    return {"scenario": "s1_baseline", "tree": "companion", "seed": 0, "config": config or {}}


def _vlm(job):
    return job["config"]["reasoners"]["vlm"]


def test_keys_turn_a_job_into_another_in_a_fixed_order():
    config = {"reasoners": {"vlm": {"backend": "openai", "model": "m", "latency": {"paper": "gpt-4.1"},
                                    "deadline_s": 4.0},
                            "mine": {"backend": "geometric", "period_s": 0.5}}}
    sweep = parse_sweeps(["accuracy=0.7", "reasoner=gpt-4.1,mine,offline", "group_size=5", "latency=1.5"])
    jobs = [sweep.apply(_job(config), c) for c in sweep.combinations()]
    assert all(j["scenario"] == "group_size_5" for j in jobs)
    # the reasoner first, then its accuracy (a preset kept), then the latency: whatever order they were given in
    assert _vlm(jobs[0]) == {"backend": "simulated", "preset": "gpt-4.1", "accuracy": 0.7, "latency": 1.5}
    # a profile of --config becomes vlm; accuracy makes it the simulated VLM, keeping how the worker treats it
    assert _vlm(jobs[1]) == {"backend": "simulated", "period_s": 0.5, "accuracy": 0.7, "latency": 1.5}
    assert _vlm(jobs[2]) == {"backend": "simulated", "accuracy": 0.7, "latency": 1.5}
    assert config["reasoners"]["vlm"]["backend"] == "openai"  # the run config itself is never changed
    only = parse_sweeps(["accuracy=0.9"]).apply(_job(config), {"accuracy": 0.9})
    assert _vlm(only) == {"backend": "simulated", "latency": {"paper": "gpt-4.1"}, "deadline_s": 4.0, "accuracy": 0.9}
    assert _vlm(parse_sweeps(["latency=2"]).apply(_job(), {"latency": 2.0})) == {"backend": "geometric", "latency": 2.0}
    mine = parse_sweeps(["reasoner=mine"]).apply(_job(config), {"reasoner": "mine"})
    assert _vlm(mine) == config["reasoners"]["mine"]


def test_an_unknown_reasoner_is_an_error_naming_what_there_is():
    sweep = parse_sweeps(["reasoner=gpt-5"])
    with pytest.raises(UserError) as err:
        sweep.apply(_job({"reasoners": {"mine": {"backend": "geometric"}}}), {"reasoner": "gpt-5"})
    text = str(err.value)
    assert text.startswith("--sweep: reasoner=gpt-5: not a reasoner: --config's profiles mine, offline, or a "
                           "simulated VLM preset (gemini-2.5-flash, ")


# --------------------------------------------------------------------------- results.csv


def test_sweep_values_are_columns_and_part_of_the_resume_key(tmp_path):
    fields = csv_fields(["sweep_group_size", "sweep_reasoner"])
    assert fields[:6] == ("method", "scenario", "seed", "perception", "sweep_group_size", "sweep_reasoner")
    assert fields[-1] == "error" and set(CSV_FIELDS) <= set(fields)
    row = {"method": "companion", "scenario": "group_size_5", "seed": 1, "perception": "oracle", "gate": True,
           "success": True, "collision": False, **sweep_columns({"group_size": 5, "reasoner": "gpt-4.1"})}
    plain = {k: v for k, v in row.items() if not k.startswith("sweep_")}
    path = tmp_path / "results.csv"
    write_csv(path, [row, plain], fields)
    back = read_csv(path)
    assert back[0]["sweep_group_size"] == "5" and back[1]["sweep_group_size"] == ""
    assert episode_key(back[0]) == episode_key(row) and episode_key(back[1]) == episode_key(plain)
    assert episode_key(row) != episode_key(plain)
    assert episode_key({**row, "sweep_group_size": 7}) != episode_key(row)


def test_appending_under_a_new_header_rewrites_the_old_rows_first(tmp_path):
    path = tmp_path / "results.csv"
    old = ("method", "scenario", "seed", "perception", "success")
    write_csv(path, [{"method": "pp", "scenario": "s1", "seed": 0, "perception": "oracle", "success": True}], old)
    appender = CsvAppender(path, csv_fields(["sweep_latency"]))
    appender.add({"method": "pp", "scenario": "s1", "seed": 1, "perception": "oracle", "sweep_latency": 1.5,
                  "error": "ValueError: x"})
    appender.close()
    rows = list(csv.DictReader(path.open()))
    assert [(r["seed"], r["sweep_latency"], r["success"], r["error"]) for r in rows] == [
        ("0", "", "True", ""), ("1", "1.5", "", "ValueError: x")]


def test_a_crash_is_a_failure_with_the_error_in_one_line():
    exc = RuntimeError("the\nreasoner   broke " + "x" * 1000)
    row = crash_result({"scenario": "s1_baseline", "tree": "pp", "seed": 3, "perception": "lidar"}, exc)
    assert row["success"] is False and row["collision"] is False and row["seed"] == 3
    assert row["error"].startswith("RuntimeError: the reasoner broke x") and "\n" not in row["error"]
    assert len(row["error"]) <= bench.MAX_ERROR_CHARS and row["scenario"] == "s1_baseline"


# --------------------------------------------------------------------------- tables and figure


def _rows():
    out = []
    for size, ok in ((3, [True, True]), (5, [True, False]), (7, [False, False])):
        for seed, success in enumerate(ok):
            for method in ("companion", "pp"):
                out.append({"method": method, "scenario": f"group_size_{size}", "seed": seed,
                            "success": success if method == "companion" else "False", "collision": "False",
                            "comfortable_distance_m": 1.0, "sweep_group_size": str(size)})
    return out


def test_one_key_sweep_table():
    table = sweep_table(_rows(), ["companion", "pp"], "group_size", (3, 5, 7, 9))
    assert "| method | group_size=3 | group_size=5 | group_size=7 | group_size=9 |" in table
    assert "| companion | 100 / 0 | 50 / 0 | 0 / 0 | - |" in table
    assert "| pp | 0 / 0 | 0 / 0 | 0 / 0 | - |" in table


@pytest.mark.parametrize("matplotlib", [True, False])
def test_sweep_figure_is_drawn_with_or_without_matplotlib(tmp_path, monkeypatch, matplotlib):
    if not matplotlib:
        real_import = builtins.__import__

        def no_matplotlib(name, *args, **kwargs):
            if name.startswith("matplotlib"):
                raise ImportError(name)
            return real_import(name, *args, **kwargs)

        monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    sweep = parse_sweeps(["group_size=3,5,7"])
    plot_sweep(tmp_path / "sweep.png", _rows(), ["companion", "pp"], sweep)
    img = cv2.imread(str(tmp_path / "sweep.png"))
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 400
    names = parse_sweeps(["reasoner=offline,gpt-4.1", "group_size=3,5"])  # names on x, a line a (method, size)
    rows = [{**r, "sweep_reasoner": "offline"} for r in _rows()]
    plot_sweep(tmp_path / "names.png", rows, ["companion"], names)
    assert cv2.imread(str(tmp_path / "names.png")) is not None


# --------------------------------------------------------------------------- the command: bad input


def test_bench_refuses_bad_sweeps_before_running(tmp_path, capsys):
    base = ["bench", "--trees", "follow_nearest", "--seeds", "1", "--perception", "oracle", "-o", str(tmp_path)]
    assert main([*base, "--scenarios", "s1_baseline", "--sweep", "group_size=3"]) == 2
    assert "--scenarios cannot be given with --sweep group_size" in capsys.readouterr().err
    assert main([*base, "--sweep", "group_size=4"]) == 2
    assert "sizes: 3, 5, 7, 9, 12" in capsys.readouterr().err
    assert main([*base, "--sweep", "reasoner=nobody"]) == 2
    err = capsys.readouterr().err
    assert "reasoner=nobody: not a reasoner" in err and "Traceback" not in err
    assert main([*base, "--sweep", "reasoner=offline", "--workers", "0"]) == 2
    assert not (tmp_path / "results.csv").exists()  # nothing ran


def test_bench_without_ray_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a))
    assert main(["bench", "--trees", "follow_nearest", "--scenarios", "s1_baseline", "--seeds", "1",
                 "--ray", "auto", "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "error: --ray needs Ray, which is not installed: pip install 'bt-companion[cluster]'"


# --------------------------------------------------------------------------- the command: episodes


@pytest.fixture
def short_episodes(monkeypatch):
    """Episodes of 3 s in this process (``--workers 1`` calls the runner's run_episode here)."""
    from bt_companion.sim import runner

    real = runner.run_episode

    def short(*args, **kwargs):
        kwargs["duration_s"] = 3.0
        return real(*args, **kwargs)

    monkeypatch.setattr(runner, "run_episode", short)
    return real


@pytest.mark.slow
def test_bench_sweep_end_to_end_and_resume(tmp_path, capsys, short_episodes):
    out = tmp_path / "bench"
    config = _write(tmp_path / "run.yaml", "reasoners:\n  mine: {backend: geometric, period_s: 0.5}\n")
    base = ["bench", "--trees", "follow_nearest", "--seeds", "1", "--perception", "oracle", "--workers", "1",
            "--config", str(config), "--sweep", "reasoner=offline,mine", "-o", str(out)]
    assert main([*base, "--sweep", "group_size=3,5"]) == 0
    captured = capsys.readouterr()
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert sorted((r["sweep_group_size"], r["sweep_reasoner"], r["scenario"]) for r in rows) == [
        ("3", "mine", "group_size_3"), ("3", "offline", "group_size_3"),
        ("5", "mine", "group_size_5"), ("5", "offline", "group_size_5")]
    assert all(r["error"] == "" and r["method"] == "follow_nearest" for r in rows)
    md = (out / "results.md").read_text()
    for heading in ("## reasoner=offline, group_size=3", "## reasoner=mine, group_size=5"):  # keys as given
        assert heading in md
    assert "| method | group_size_5 |" in md and "sweep.png" in md
    assert cv2.imread(str(out / "sweep.png")) is not None
    assert "## reasoner=offline, group_size=3" in captured.out and "[4/4]" in captured.err
    assert "ep/min, ETA" in captured.err and "0 crashed" in captured.err
    assert "ep/min" not in captured.out  # stdout: the tables only

    assert main([*base, "--sweep", "group_size=3,5,7"]) == 0  # the 4 earlier episodes are not run again
    err = capsys.readouterr().err
    assert "4 of 6 episodes already there" in err and "[2/2]" in err and "[3/" not in err
    rows2 = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows2) == 6 and rows2[:4] == rows

    # one key: the compact method x value table
    assert main(["bench", "--trees", "follow_nearest", "--seeds", "1", "--perception", "oracle", "--workers", "1",
                 "--sweep", "group_size=3,5", "-o", str(tmp_path / "one")]) == 0
    md = (tmp_path / "one" / "results.md").read_text()
    assert "### SR % / CR % against group_size" in md and "| follow_nearest | 100 / 0 | 100 / 0 |" in md


@pytest.mark.slow
def test_bench_records_a_crash_and_goes_on(tmp_path, capsys, monkeypatch, short_episodes):
    from bt_companion.sim import runner

    def crash_on_seed_1(*args, **kwargs):
        if kwargs.get("seed") == 1:
            raise ZeroDivisionError("division by zero\nin the controller")
        return short_episodes(*args, **{**kwargs, "duration_s": 3.0})

    monkeypatch.setattr(runner, "run_episode", crash_on_seed_1)
    out = tmp_path / "bench"
    args = ["bench", "--trees", "follow_nearest", "--scenarios", "s1_baseline", "--seeds", "3", "--perception",
            "oracle", "--workers", "1", "-o", str(out)]
    assert main(args) == 0
    captured = capsys.readouterr()
    rows = {r["seed"]: r for r in csv.DictReader((out / "results.csv").open())}
    assert set(rows) == {"0", "1", "2"}
    assert rows["1"]["success"] == "False" and rows["1"]["collision"] == "False"
    assert rows["1"]["error"] == "ZeroDivisionError: division by zero in the controller"
    assert rows["1"]["method"] == "follow_nearest" and rows["1"]["scenario"] == "s1_baseline"
    assert rows["0"]["error"] == "" and rows["2"]["error"] == ""
    assert "1 crashed" in captured.err and "CRASHED ZeroDivisionError" in captured.err
    assert "1 episode(s) crashed" in (out / "results.md").read_text()
    assert "| follow_nearest | 67 / 0 /" in captured.out  # the crash counts as a failure

    monkeypatch.setattr(runner, "run_episode", short_episodes)  # the bug fixed: the crashed episode runs again
    assert main(args) == 0
    assert "2 of 3 episodes already there (1 that crashed run again)" in capsys.readouterr().err
    rows = {r["seed"]: r for r in csv.DictReader((out / "results.csv").open())}
    assert len(rows) == 3 and rows["1"]["error"] == ""


def _short_jobs():
    return [{"scenario": s, "tree": t, "seed": seed, "perception": "oracle", "duration_s": 3.0}
            for s, t, seed in (("s1_baseline", "follow_nearest", 0), ("s3_member_leaves", "companion", 1),
                               ("s2_obstacles", "pp", 2), ("s4_member_joins", "companion", 0))]


@pytest.mark.slow
def test_pool_records_a_crash_in_a_worker_and_stops_on_bad_input():
    jobs = [_short_jobs()[0], {"scenario": "s1_baseline", "tree": "follow_nearest", "seed": 4, "not_an_option": 1}]
    seen = []
    results = run_jobs(jobs, 2, lambda i, r: seen.append(i))
    assert sorted(seen) == [0, 1] and results[0]["success"] in (True, False) and "error" not in results[0]
    assert results[1]["error"].startswith("TypeError: ") and "not_an_option" in results[1]["error"]
    assert results[1]["success"] is False and results[1]["seed"] == 4
    with pytest.raises(UserError, match="s9_nothing"):
        run_jobs([{**_short_jobs()[0], "scenario": "s9_nothing"}, _short_jobs()[0]], 2)


def _ray_processes() -> set[int]:
    """Processes of this user whose command line is a Ray one (raylet, gcs_server, ray:: workers)."""
    found = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue
        if b"raylet" in cmd or b"gcs_server" in cmd or cmd.startswith(b"ray::") or b"ray/_private/workers" in cmd:
            found.add(int(entry.name))
    return found


@pytest.mark.slow
def test_ray_gives_the_local_pools_results_and_leaves_no_process():
    pytest.importorskip("ray")
    import ray

    jobs = _short_jobs()
    before = _ray_processes()
    assert not ray.is_initialized()
    try:
        seen: list[int] = []
        # the bench's own code: "local" starts a Ray of --workers CPUs here and shuts it down after
        on_ray = run_jobs([*jobs, {**jobs[0], "not_an_option": 1}], 2, lambda i, r: seen.append(i),
                          ray_address="local")
    finally:
        if ray.is_initialized():
            ray.shutdown()
    assert not ray.is_initialized()
    assert sorted(seen) == [0, 1, 2, 3, 4]
    assert on_ray[4]["error"].startswith("TypeError: ") and on_ray[4]["success"] is False  # a crash, as in the pool
    on_pool = run_jobs(jobs, 2)
    for ray_result, pool_result in zip(on_ray, on_pool, strict=False):
        assert ray_result.keys() == pool_result.keys()
        for key in ray_result.keys() - NOT_COMPARED:
            assert ray_result[key] == pool_result[key], key
    deadline = time.monotonic() + 20.0
    while _ray_processes() - before and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not _ray_processes() - before, "Ray left processes running"
    assert os.environ.get("RAY_ADDRESS") is None
