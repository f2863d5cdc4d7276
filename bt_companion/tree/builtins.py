"""The composites and decorators a tree file may use, with their declared parameters.

Most are py_trees' own classes. Two are ours, for a reason:
- ``Timeout``: py_trees' Timeout reads ``time.monotonic()``; ours reads the run clock, so
  a timeout means the same in sim time, ROS time and a manual test clock.
- ``Guard``: py_trees' EternalGuard takes a Python callable, which YAML cannot name. Ours
  takes a *condition node* (any skill) ticked before every tick of the child; when it
  fails the child is stopped and the guard fails, which is the EternalGuard semantics.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import py_trees
from py_trees import common, composites, decorators
from py_trees.behaviour import Behaviour

from bt_companion.tree.skill import Param


class ClockTimeout(decorators.Decorator):
    """Fail the child (and stop it) when it has been RUNNING longer than ``duration`` on the run clock."""

    def __init__(self, name: str, child: Behaviour, duration: float) -> None:
        super().__init__(name=name, child=child)
        self.duration = duration
        self._clock: Any = None
        self._start = 0.0

    def setup(self, **kwargs: Any) -> None:
        context = kwargs.get("context")
        if context is None:
            raise RuntimeError(f"{self.name}: setup() needs context=Context(...)")
        self._clock = context.clock

    def initialise(self) -> None:
        self._start = self._clock.now()
        self.feedback_message = ""

    def update(self) -> common.Status:
        elapsed = self._clock.now() - self._start
        if self.decorated.status == common.Status.RUNNING and elapsed > self.duration:
            self.feedback_message = f"timed out after {elapsed:.2f} s > {self.duration:.2f} s"
            return common.Status.FAILURE
        return self.decorated.status


class Guard(Behaviour):
    """Tick ``condition`` before every tick of ``child``; stop the child and fail when it fails.

    Its two children are kept as ordinary children so that display, setup and shutdown
    visit both, as with any composite.
    """

    def __init__(self, name: str, condition: Behaviour, child: Behaviour) -> None:
        super().__init__(name=name)
        self.condition = condition
        self.child = child
        for node in (condition, child):
            node.parent = self
            self.children.append(node)

    def tick(self):
        self.logger.debug(f"{self.__class__.__name__}.tick()")
        if self.status != common.Status.RUNNING:
            self.initialise()
        for node in self.condition.tick():
            yield node
        if self.condition.status != common.Status.SUCCESS:
            if self.child.status == common.Status.RUNNING:
                self.child.stop(common.Status.INVALID)
            self.feedback_message = f"guard '{self.condition.name}' is {self.condition.status.value}"
            self.stop(common.Status.FAILURE)
            yield self
            return
        for node in self.child.tick():
            yield node
        new_status = self.child.status
        if new_status != common.Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        yield self

    def update(self) -> common.Status:
        """Never called: ``tick`` above decides the status (Behaviour declares update abstract)."""
        return self.status

    def stop(self, new_status: common.Status = common.Status.INVALID) -> None:
        for node in (self.child, self.condition):
            stoppable = node.status == common.Status.RUNNING or new_status == common.Status.INVALID
            if stoppable and node.status != common.Status.INVALID:
                node.stop(common.Status.INVALID)
        super().stop(new_status)

    def tip(self) -> Behaviour | None:
        return self.child.tip() if self.child.status != common.Status.INVALID else super().tip()


@dataclass(frozen=True)
class NodeKind:
    """A built-in node type: its arity, its parameters and how to make it."""

    type_id: str
    arity: str  # "children" (composite), "child" (decorator), "guard"
    params: dict[str, Param]
    summary: str
    make: Callable[..., Behaviour]


_PARALLEL_POLICIES = ("SuccessOnAll", "SuccessOnOne")


def _make_parallel(name: str, children: list[Behaviour], policy: str, synchronise: bool) -> Behaviour:
    chosen: common.ParallelPolicy.Base
    if policy == "SuccessOnAll":
        chosen = common.ParallelPolicy.SuccessOnAll(synchronise=synchronise)
    else:
        chosen = common.ParallelPolicy.SuccessOnOne()
    return composites.Parallel(name=name, policy=chosen, children=children)


def _simple_decorator(cls: type[decorators.Decorator], summary: str) -> NodeKind:
    return NodeKind(cls.__name__, "child", {}, summary, lambda name, child: cls(name=name, child=child))


_MEMORY = Param(bool, default=False,
                description="resume at the running child (true) or re-tick from the first each tick (false)")

BUILTINS: dict[str, NodeKind] = {
    "Sequence": NodeKind(
        "Sequence", "children", {"memory": _MEMORY}, "run children in order until one fails",
        lambda name, children, memory: composites.Sequence(name=name, memory=memory, children=children),
    ),
    "Selector": NodeKind(
        "Selector", "children", {"memory": _MEMORY}, "try children in order until one succeeds (fallback)",
        lambda name, children, memory: composites.Selector(name=name, memory=memory, children=children),
    ),
    "Parallel": NodeKind(
        "Parallel", "children",
        {
            "policy": Param(str, default="SuccessOnAll", choices=_PARALLEL_POLICIES,
                            description="when the parallel succeeds"),
            "synchronise": Param(bool, default=True,
                                 description="SuccessOnAll: do not re-tick children that already succeeded"),
        },
        "tick all children every tick",
        _make_parallel,
    ),
    "Timeout": NodeKind(
        "Timeout", "child",
        {"duration": Param(float, minimum=0.0, description="seconds on the run clock before FAILURE")},
        "fail the child when it runs longer than duration (run clock)",
        lambda name, child, duration: ClockTimeout(name=name, child=child, duration=duration),
    ),
    "Retry": NodeKind(
        "Retry", "child",
        {"num_failures": Param(int, minimum=1, description="failures tolerated before failing")},
        "re-run a failing child up to num_failures times",
        lambda name, child, num_failures: decorators.Retry(name=name, child=child, num_failures=num_failures),
    ),
    "Repeat": NodeKind(
        "Repeat", "child",
        {"num_success": Param(int, minimum=-1, description="successes needed; -1 repeats forever")},
        "re-run a succeeding child num_success times",
        lambda name, child, num_success: decorators.Repeat(name=name, child=child, num_success=num_success),
    ),
    "OneShot": NodeKind(
        "OneShot", "child",
        {"on": Param(str, default="completion", choices=("completion", "success"),
                     description="latch after any completion or only after success")},
        "run the child until it completes once, then return that status forever",
        lambda name, child, on: decorators.OneShot(
            name=name, child=child,
            policy=(common.OneShotPolicy.ON_COMPLETION if on == "completion"
                    else common.OneShotPolicy.ON_SUCCESSFUL_COMPLETION),
        ),
    ),
    "Guard": NodeKind(
        "Guard", "guard", {},
        "tick the condition before every tick of the child; stop the child when it fails (EternalGuard)",
        lambda name, condition, child: Guard(name=name, condition=condition, child=child),
    ),
    "Inverter": _simple_decorator(decorators.Inverter, "swap SUCCESS and FAILURE"),
    "RunningIsSuccess": _simple_decorator(decorators.RunningIsSuccess, "report RUNNING as SUCCESS"),
    "RunningIsFailure": _simple_decorator(decorators.RunningIsFailure, "report RUNNING as FAILURE"),
    "FailureIsSuccess": _simple_decorator(decorators.FailureIsSuccess, "report FAILURE as SUCCESS"),
    "FailureIsRunning": _simple_decorator(decorators.FailureIsRunning, "report FAILURE as RUNNING"),
    "SuccessIsFailure": _simple_decorator(decorators.SuccessIsFailure, "report SUCCESS as FAILURE"),
    "SuccessIsRunning": _simple_decorator(decorators.SuccessIsRunning, "report SUCCESS as RUNNING"),
}

SUBTREE = "SubTree"
RESERVED = frozenset([*BUILTINS, SUBTREE])

__all__ = ["BUILTINS", "RESERVED", "SUBTREE", "ClockTimeout", "Guard", "NodeKind", "py_trees"]
