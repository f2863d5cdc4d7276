"""Every parser fuzzed (issue 10, part 4): a short run of ``benchmarks/fuzz_parsers.py`` in the suite.

For each target (trees, scenarios, run configs, eval-groups files, VLM answers) Hypothesis
drives the same mutators as the long run (``benchmarks/fuzz_parsers.py --inputs 10000``) from
the shipped files and valid examples: each input must be accepted or refused with the
project's one-line error naming the place, never raise anything else, and finish within
``BUDGET_S`` of CPU time (a SIGPROF watchdog: a parser stuck in a Python loop fails the test
instead of hanging the suite; CPU time, not wall time, so that a loaded machine, where the
suite shares two cores with other work, does not turn a slow input into a "hang"; a
wall-clock backstop of ``BACKSTOP`` budgets catches an input that blocks without computing).
Every fourth input also goes through the CLI, which must exit 2 with
one ``error:`` line. A failure Hypothesis finds is fixed in the parser and pinned as a case
in ``tests/test_fuzz_regressions.py``.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

import fuzz_parsers as fz

BUDGET_S = 2.0
BACKSTOP = 10  # wall-clock limit, in budgets
#: Inputs per target: the suite's share (the whole file runs in about 15 s on a shared core).
EXAMPLES = {"tree": 100, "scenario": 100, "run_config": 100, "eval_groups": 100, "vlm_answer": 300,
            "faults": 100, "ros_messages": 200}

_targets: dict[str, fz.Target] = {}


def target(name: str, folder: Path) -> fz.Target:
    """The target, warmed up: its seeds loaded once outside the watchdog (the first tree load
    imports torch for TrackWithMPPICBF, which takes seconds and is not the parser's time)."""
    if name not in _targets:
        t = fz.TARGET_FACTORIES[name]()
        for sample in t.seeds:
            fz.check(t, sample, folder)
        if t.cli is not None:  # the CLI's first run imports every command module: not the parser's time
            fz.check(t, t.seeds[0], folder, with_cli=True)
        _targets[name] = t
    return _targets[name]


class _Hang(Exception):
    pass


def _alarm(signum, frame):
    clock = "CPU" if signum == signal.SIGPROF else "wall-clock"
    raise _Hang(f"no result within {BUDGET_S if signum == signal.SIGPROF else BUDGET_S * BACKSTOP} s of {clock} time")


def check_within_budget(t: fz.Target, sample: fz.Sample, folder: Path, with_cli: bool) -> fz.Result:
    budget = BUDGET_S * (2 if with_cli else 1)
    old_prof, old_alarm = signal.signal(signal.SIGPROF, _alarm), signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_PROF, budget)
    signal.setitimer(signal.ITIMER_REAL, budget * BACKSTOP)
    try:
        return fz.check(t, sample, folder, with_cli=with_cli)
    except _Hang as exc:
        return fz.Result("hang", BUDGET_S, str(exc))
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGPROF, old_prof)
        signal.signal(signal.SIGALRM, old_alarm)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.mark.parametrize("name", list(fz.TARGET_FACTORIES))
def test_seeds_are_accepted(name, folder):
    """The mutations start from valid inputs; a seed that is refused would test nothing."""
    t = target(name, folder)
    assert len(t.seeds) >= 1
    for sample in t.seeds:
        result = check_within_budget(t, sample, folder, with_cli=True)
        assert result.outcome == "accepted", result.detail


def _fuzz(name: str):
    @settings(max_examples=EXAMPLES[name], suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                    HealthCheck.too_slow])
    @given(rng=st.randoms(use_true_random=False), cli=st.integers(0, 3))
    def test(folder, rng, cli):
        t = target(name, folder)
        sample = fz.make_input(t, rng)
        result = check_within_budget(t, sample, folder, with_cli=cli == 0)
        assert result.outcome in ("accepted", "rejected"), f"{result.outcome}: {result.signature} {result.detail}"

    test.__name__ = f"test_fuzz_{name}"
    return test


test_fuzz_tree = _fuzz("tree")
test_fuzz_scenario = _fuzz("scenario")
test_fuzz_run_config = _fuzz("run_config")
test_fuzz_eval_groups = _fuzz("eval_groups")
test_fuzz_vlm_answer = _fuzz("vlm_answer")
test_fuzz_faults = _fuzz("faults")
test_fuzz_ros_messages = _fuzz("ros_messages")
