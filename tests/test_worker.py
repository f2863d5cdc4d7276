"""QuestionChannel: one request in flight, deadlines, newest scene wins, freshness, latency models."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import pytest

from bt_companion.reasoning.profiles import LatencyModel
from bt_companion.reasoning.worker import MAX_ABANDONED_RUNNING, QuestionChannel
from bt_companion.tree.clock import ManualClock


@dataclass(frozen=True)
class Ans:
    """The fields of a GroupAnswer/CellAnswer the channel looks at."""

    value: object
    t: float
    latency_s: float = 0.0
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


class Blocking:
    """A reasoner that takes up to ``max_s`` wall seconds, or until the test releases it."""

    def __init__(self, max_s: float = 3.0) -> None:
        self.max_s = max_s
        self.release = threading.Event()
        self.calls: list[object] = []

    def __call__(self, scene_t: float, tag: object) -> Ans:
        self.calls.append(tag)
        self.release.wait(self.max_s)
        return Ans(tag, scene_t)


def _wait_until(pred, timeout: float = 3.0) -> None:
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            raise AssertionError("condition not reached")
        time.sleep(0.005)


def test_slow_reasoner_never_blocks_and_a_missed_deadline_frees_the_channel():
    """A call that hangs past its deadline is abandoned and the next question is asked at once
    (a hung server is retried, not waited for), up to MAX_ABANDONED_RUNNING calls left behind."""
    clock = ManualClock()
    slow = Blocking(max_s=5.0)
    ch = QuestionChannel(slow, clock, name="group", deadline_s=1.0, max_age_s=5.0)
    worst = 0.0
    try:
        for k in range(40):  # 4 s of ticks at 10 Hz on the manual clock, a new scene every second
            t0 = time.perf_counter()
            if k % 10 == 0:
                ch.submit(clock.now(), f"scene@{clock.now():.1f}")
            ch.poll()
            worst = max(worst, time.perf_counter() - t0)
            clock.advance(0.1)
        # The reasoner is far from done in wall time; every tick returned at once.
        assert worst < 0.1, f"a tick took {worst * 1000:.1f} ms while the reasoner was busy"
        assert ch.last_error.startswith("deadline")
        # each second's scene was asked as soon as the one before it missed its deadline, until
        # MAX_ABANDONED_RUNNING hung calls were left running; then the channel waits
        assert slow.calls == [f"scene@{i}.0" for i in range(MAX_ABANDONED_RUNNING + 1)]
        assert ch.stats.deadline_missed == MAX_ABANDONED_RUNNING + 1
        assert ch.busy and ch.has_pending
    finally:
        slow.release.set()
    # the hung calls return: their answers are dropped, and the newest pending scene is asked
    _wait_until(lambda: ch.poll() is not None or len(slow.calls) == MAX_ABANDONED_RUNNING + 2)
    assert slow.calls[-1] == "scene@3.0"
    assert ch.latest is None or ch.latest.answer.value == "scene@3.0"
    ch.close()


def test_newest_scene_wins_and_answers_are_time_stamped():
    clock = ManualClock(5.0)
    worker = Blocking()
    ch = QuestionChannel(worker, clock, name="cell", deadline_s=10.0, max_age_s=2.0)
    assert ch.submit(5.0, "a") is True
    assert ch.submit(5.0, "b") is False
    assert ch.submit(5.0, "c") is False
    assert ch.stats.superseded == 1
    worker.release.set()
    _wait_until(lambda: ch.poll() is not None)
    assert ch.latest.answer.value == "a" and ch.latest.submitted_t == 5.0
    _wait_until(lambda: len(worker.calls) == 2 and ch.poll() is not None)
    assert worker.calls == ["a", "c"]
    assert ch.latest.answer.value == "c"
    assert ch.fresh(7.0) is not None and ch.fresh(7.01) is None  # age = now - scene time
    ch.close()


def test_latency_model_releases_in_sim_time_inline():
    clock = ManualClock()
    calls = []

    def fast(scene_t, tag):
        calls.append(tag)
        return Ans(tag, scene_t, latency_s=0.001)

    ch = QuestionChannel(fast, clock, name="g", deadline_s=5.0, max_age_s=5.0,
                         latency=LatencyModel(dist="fixed", mean_s=1.2), inline=True)
    ch.submit(0.0, "x")
    assert calls == ["x"]  # computed at once, on this thread
    clock.set(1.1)
    assert ch.poll() is None and ch.fresh() is None
    clock.set(1.2)
    got = ch.poll()
    assert got is not None and got.answer.value == "x"
    assert got.answer.latency_s == pytest.approx(1.2)  # the modelled latency, in sim time
    assert ch.stats.latency_s == [pytest.approx(1.2)]


def test_modelled_latency_beyond_deadline_is_a_miss():
    clock = ManualClock()
    ch = QuestionChannel(lambda t: Ans("late", t), clock, name="g", deadline_s=1.0, max_age_s=5.0,
                         latency=LatencyModel(dist="fixed", mean_s=2.0), inline=True)
    ch.submit(0.0)
    for _ in range(25):
        clock.advance(0.1)
        ch.poll()
    assert ch.stats.deadline_missed == 1 and ch.latest is None and not ch.busy


def test_failing_and_rejected_answers_are_never_used():
    clock = ManualClock()
    results = iter([Ans("good", 0.0), Ans(None, 1.0, error="not_json: ..."), RuntimeError("boom")])

    def flaky(scene_t):
        r = next(results)
        if isinstance(r, Exception):
            raise r
        return r

    ch = QuestionChannel(flaky, clock, name="g", deadline_s=1.0, max_age_s=3.0, inline=True)
    ch.submit(0.0)
    ch.poll()
    assert ch.latest.answer.value == "good"
    clock.set(1.0)
    ch.submit(1.0)
    ch.poll()
    assert ch.last_error.startswith("not_json") and ch.stats.delivered_error == 1
    assert ch.latest.answer.value == "good"  # the error did not replace the last good answer
    clock.set(2.0)
    ch.submit(2.0)
    ch.poll()
    assert ch.stats.crashed == 1 and ch.last_error.startswith("crashed")
    assert ch.fresh(3.0) is not None and ch.fresh(3.5) is None  # the good one ages out


def test_lognormal_latency_has_the_requested_mean():
    import numpy as np

    model = LatencyModel.from_config({"paper": "gemini-2.5-flash-lite"}, "test")
    rng = np.random.default_rng(0)
    samples = np.array([model.sample(rng) for _ in range(4000)])
    assert samples.mean() == pytest.approx(1.12, rel=0.03)
    assert samples.std() == pytest.approx(0.28, rel=0.1)
    assert samples.min() > 0
