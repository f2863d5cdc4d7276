"""The node's parameters: declared with descriptors, the params file equal to them, two applied live.

Without ROS: the declaration table against ``config/companion.yaml``, the checks the
parameter callback runs, ``Runtime.set_rate`` on a manual clock, and ``ReasonerSwitch``
swapping the service under a skill's question. Over DDS (slow): the installed node started
with the params file under ``use_sim_time`` and ``stamped_cmd``, the test driving /clock.
The tree is a lone Stop, so every tick puts one stamped command on the wire, stamped with
the node's ROS time: the stamps are the tick schedule, in sim time, whatever the machine's
load. The test reads the descriptors over the parameter services, sets ``rate_hz`` and sees
the stamps' spacing follow, and sees bad values refused with their reason.
"""

from __future__ import annotations

import ast
import itertools
import statistics
import time
from pathlib import Path

import pytest
import yaml

from bt_companion.clock import ManualClock
from bt_companion.errors import ConfigError, UserError
from bt_companion.ros import node_params
from bt_companion.ros.node_params import PARAMS, LiveParameters, ReasonerSwitch, check_rate, unknown_overrides

REPO = Path(__file__).resolve().parents[1]


# -- without ROS -------------------------------------------------------------------------
def test_params_file_lists_every_parameter_with_its_default():
    data = yaml.safe_load((REPO / "config" / "companion.yaml").read_text())
    values = data[node_params.NODE_NAME]["ros__parameters"]
    assert list(values) == [p.name for p in PARAMS]
    for p in PARAMS:
        assert values[p.name] == p.default and type(values[p.name]) is type(p.default), p.name


def test_every_parameter_says_what_it_is_and_only_rate_and_reasoner_are_live():
    for p in PARAMS:
        assert p.description and p.type_name in ("bool", "double", "string")
        if p.minimum is not None:
            assert p.maximum is not None and p.minimum < p.maximum <= 100.0 and p.minimum <= p.default <= p.maximum
    assert {p.name for p in PARAMS if not p.read_only} == {"rate_hz", "reasoner"}
    assert node_params.BY_NAME["rate_hz"].range_text() == "1 .. 100"


def test_launch_file_is_standard_and_names_the_installed_params_file_and_executable():
    """`launch` is not on PyPI here: compile the file and read what it launches."""
    path = REPO / "launch" / "companion.launch.py"
    source = path.read_text()
    tree = ast.parse(compile(source, str(path), "exec", flags=ast.PyCF_ONLY_AST))
    funcs = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in funcs
    calls = {(c.func.id if isinstance(c.func, ast.Name) else getattr(c.func, "attr", "")): c
             for c in ast.walk(tree) if isinstance(c, ast.Call)}
    node = {k.arg: k.value for k in calls["Node"].keywords}
    assert ast.literal_eval(node["package"]) == "bt_companion"
    assert ast.literal_eval(node["executable"]) == "companion"
    assert ast.literal_eval(node["name"]) == node_params.NODE_NAME  # the params file's section
    share = calls["join"]
    assert [ast.literal_eval(a) for a in share.args[1:]] == ["config", "companion.yaml"]
    assert ast.literal_eval(calls["get_package_share_directory"].args[0]) == "bt_companion"
    declared = [ast.literal_eval(c.args[0]) for c in ast.walk(tree)
                if isinstance(c, ast.Call) and getattr(c.func, "id", "") == "DeclareLaunchArgument"]
    assert declared == ["use_sim_time", "params_file"]
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
    assert {"LaunchDescription", "DeclareLaunchArgument", "LaunchConfiguration", "Node", "ParameterValue"} <= imported


def test_a_rate_slower_than_the_command_timeout_is_refused_with_the_reason():
    assert check_rate(10.0, 0.5) == ""
    assert check_rate(2.5, 0.5) == ""
    assert "not within the safety command_timeout_s (0.5 s)" in check_rate(2.0, 0.5)
    assert "use more than 2 Hz" in check_rate(1.5, 0.5)
    assert "out of range 1 .. 100" in check_rate(250.0, 0.5)
    assert "must be a number" in check_rate(float("nan"), 0.5)


def test_live_parameters_refuse_bad_values_together_and_keep_accepted_ones_for_the_tick_thread():
    live = LiveParameters(command_timeout_s=0.5, check_reasoner=lambda n: "" if n in ("a", "") else f"no '{n}'")
    assert live.check({"rate_hz": 4.0, "reasoner": "a", "use_sim_time": True}) == ""
    reason = live.check({"rate_hz": 1.2, "reasoner": "zz"})
    assert "rate_hz 1.2" in reason and "no 'zz'" in reason
    live.request({"rate_hz": 4.0, "use_sim_time": True})
    live.request({"reasoner": "a"})
    assert live.take() == {"rate_hz": 4.0, "reasoner": "a"}
    assert live.take() == {}


def test_unknown_overrides_are_named_with_a_guess():
    assert unknown_overrides(["rate_hz", "use_sim_time", "tree"]) == []
    assert unknown_overrides(["rat_hz"]) == ["'rat_hz' is not a parameter of companion (did you mean 'rate_hz'?); "
                                             "ignored"]


def test_runtime_set_rate_changes_the_tick_schedule_from_the_next_tick():
    from py_trees.behaviours import Success

    from bt_companion.tree import Context, Runtime

    clock = ManualClock(0.0)
    runtime = Runtime(tree=Success(name="ok"), context=Context(io=None, clock=clock), rate_hz=10.0)
    times: list[float] = []

    def hook(rt: Runtime) -> None:
        times.append(round(clock.now(), 6))
        if len(times) == 5:
            rt.set_rate(4.0)

    runtime.post_tick.append(hook)
    runtime.run(max_ticks=9)
    assert times == [0.0, 0.1, 0.2, 0.3, 0.4, 0.65, 0.9, 1.15, 1.4]
    with pytest.raises(ConfigError, match="rate_hz must be a positive number, got 0"):
        runtime.set_rate(0)


def test_reasoner_switch_hands_a_skill_the_new_profile_and_closes_the_old():
    from bt_companion.tree import Context

    config = {"reasoners": {"a": {"backend": "geometric"}, "b": {"backend": "geometric", "period_s": 7.0}}}
    context = Context(io=None, clock=ManualClock(0.0))
    aliased, _ = node_params.resolve_vlm(config, "a", "run.yaml")
    switch = ReasonerSwitch(context, aliased, "a")
    assert not switch.built  # nothing made until a skill asks
    first = switch.current
    assert switch.default_period_s == first.default_period_s != 7.0  # a skill's calls reach the service in force
    closed: list[str] = []
    close = first.close
    first.close = lambda: (closed.append("a"), close())
    switch.switch("b", node_params.resolve_vlm(config, "b", "run.yaml")[0])
    assert closed == ["a"] and switch.current is not first
    assert switch.default_period_s == 7.0 and switch.profile_name == "b"
    assert switch.channels["group"] is switch.current.channels["group"]
    with pytest.raises(UserError, match=r"reasoner 'c' is not a profile of run\.yaml; profiles: a, b"):
        node_params.resolve_vlm(config, "c", "run.yaml")


# -- over DDS ------------------------------------------------------------------------------
STOP_TREE = """
format: bt_companion/1
main: Main
trees:
  Main:
    root: {type: Stop, params: {reason: parameter test}}
"""

RUN_CONFIG = """
reasoners:
  a: {backend: geometric}
  b: {backend: geometric}
"""


@pytest.mark.slow
def test_node_parameters_over_dds(write_yaml, tmp_path):
    pytest.importorskip("rclpy")
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
    from rclpy.qos import ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from test_ros_node import PHASE_TIMEOUT_S, FakeRobot, domain_id, start_node, status_of, stop_node

    tree = write_yaml("stop.yaml", STOP_TREE)
    config = write_yaml("run.yaml", RUN_CONFIG)
    domain = domain_id(7)
    proc = start_node(domain, f"tree:={tree}", f"config:={config}", "reasoner:=a", "use_sim_time:=true",
                      "stamped_cmd:=true", "cmd_frame_id:=base_footprint", "rat_hz:=5.0",
                      f"decisions:={tmp_path / 'd.jsonl'}", params_file=REPO / "config" / "companion.yaml")
    robot = FakeRobot(domain, stamped=True)
    node = robot.node
    clock_pub = node.create_publisher(Clock, "/clock", 10)
    sim_t = [1.0]

    def publish_clock() -> None:
        """Sim time on, 5 ms a turn, but never more than 0.6 s past the node's last tick (it must keep up)."""
        if not robot.stamps or sim_t[0] < robot.stamps[-1] + 0.6:
            sim_t[0] += 0.005
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = int(sim_t[0]), int(round((sim_t[0] % 1) * 1e9)) % 1_000_000_000
        clock_pub.publish(msg)

    def call(srv_type, name, request):
        client = node.create_client(srv_type, f"/companion/{name}")
        robot.play(proc, with_cloud=False, until=client.service_is_ready, what=f"service {name}", tick=publish_clock)
        future = client.call_async(request)
        robot.play(proc, with_cloud=False, until=future.done, what=f"{name} answered", tick=publish_clock)
        node.destroy_client(client)
        return future.result()

    def set_param(name, value):
        msg = ParameterMsg(name=name)
        if isinstance(value, float):
            msg.value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
        else:
            msg.value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        return call(SetParameters, "set_parameters", SetParameters.Request(parameters=[msg])).results[0]

    def spacing(n: int) -> float:
        """The median spacing of the next ``n`` ticks' stamps (the first two after now left out)."""
        start = len(robot.stamps)
        robot.play(proc, with_cloud=False, until=lambda: len(robot.stamps) >= start + n + 2,
                   what=f"{n + 2} stamped commands", tick=publish_clock)
        stamps = robot.stamps[start + 2:]
        return statistics.median(b - a for a, b in itertools.pairwise(stamps))

    try:
        assert spacing(10) == pytest.approx(0.1, abs=0.02)  # rate_hz 10 from the params file
        assert all(t.linear.x == 0.0 for t in robot.twists) and set(robot.frame_ids) == {"base_footprint"}

        described = call(DescribeParameters, "describe_parameters",
                         DescribeParameters.Request(names=[p.name for p in PARAMS])).descriptors
        types = {"bool": ParameterType.PARAMETER_BOOL, "double": ParameterType.PARAMETER_DOUBLE,
                 "string": ParameterType.PARAMETER_STRING}
        for p, d in zip(PARAMS, described, strict=True):
            assert (d.name, d.type, d.description, d.read_only) == (p.name, types[p.type_name], p.description,
                                                                    p.read_only)
            ranges = [(r.from_value, r.to_value) for r in d.floating_point_range]
            assert ranges == ([] if p.minimum is None else [(p.minimum, p.maximum)]), p.name

        # odometry: best effort, which takes reliable and best-effort publishers alike
        subs = [i for i in node.get_subscriptions_info_by_topic("odom") if i.node_name == "companion"]
        assert subs and subs[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT

        # live: rate_hz 4 -> ticks 0.25 s apart (sim time)
        assert set_param("rate_hz", 4.0).successful
        assert spacing(6) == pytest.approx(0.25, abs=0.02)

        # refused, with the reason; the value in force stays
        result = set_param("rate_hz", 1.5)
        assert not result.successful and "command_timeout_s" in result.reason, result.reason
        result = set_param("rate_hz", 500.0)
        assert not result.successful and "out of range" in result.reason, result.reason
        result = set_param("tree", "companion")
        assert not result.successful and "read-only" in result.reason, result.reason
        result = set_param("reasoner", "nope")
        assert not result.successful and "reasoner 'nope' is not a profile of" in result.reason, result.reason
        got = call(GetParameters, "get_parameters", GetParameters.Request(names=["rate_hz", "reasoner"])).values
        assert (got[0].double_value, got[1].string_value) == (4.0, "a")
        assert spacing(4) == pytest.approx(0.25, abs=0.02)

        # the reasoner profile, live: the diagnostics name the one in force
        assert set_param("reasoner", "b").successful
        robot.play(proc, with_cloud=False, what="diagnostics naming reasoner b", tick=publish_clock,
                   until=lambda: bool(robot.diags) and status_of(robot.diags[-1])[2].get("reasoner") == "b")
        _level, _message, values = status_of(robot.diags[-1])
        assert values["rate_hz"] == "4"
        assert robot.stamps[-1] > 1.0 and robot.stamps[-1] <= sim_t[0] + 1e-6  # sim time, not the wall's

        deadline = time.monotonic() + PHASE_TIMEOUT_S
        proc.send_signal(2)
        while proc.poll() is None and time.monotonic() < deadline:
            publish_clock()
            robot.executor.spin_once(timeout_sec=0.005)
    finally:
        robot.close()
        _out, err = stop_node(proc)
    assert proc.returncode == 0, err
    assert "'rat_hz' is not a parameter of companion (did you mean 'rate_hz'?); ignored" in err
    assert "rate_hz: 10 -> 4 Hz" in err and "the trees' 'vlm' now runs profile 'b'" in err
