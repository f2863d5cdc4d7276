"""Scenario files (docs/ARCHITECTURE.md, "Formats and contracts": Scenario YAML format): load, validate, jitter.

Why a hand-written validator on ``yaml.compose`` nodes rather than ``yaml.safe_load`` plus a
schema library: every error must name the file, the line and the field
(``s3.yaml:12: people[2].path[1].speed_mps: expected a number, got 'fast'``), and unknown
keys must be errors (a typo such as ``speeed_mps`` silently ignored would quietly change an
experiment). Composed nodes keep their source marks, so each check can point at its line.

Documented extensions of the contract (all optional, defaults in brackets):
``world.wall_height_m`` [2.0]; ``robot.max_speed_mps`` [1.5], ``robot.max_accel_mps2`` [1.5],
``robot.max_yaw_rate_rps`` [2.0], ``robot.odom_noise`` [0.0, fraction of speed];
``box.height_m`` / ``cylinder.height_m`` [1.2].

Bodies (contract, "Added"): a person may set ``height_m`` (the top of the head, 0.8-2.4 m)
[1.73] and ``radius_m`` (the shoulder half-width, 0.08-0.4 m) [in proportion to the height:
0.225 m at 1.73 m]; ``randomize.body_height_m: [lo, hi]`` draws a height per person and seed
(uniform, 0.8 <= lo < hi <= 2.4) for everyone who sets none [none: 1.73 m]; and
``randomize.lidar_dropout: FRACTION`` in [0, 1) drops each LiDAR return with that probability
[0]. The heights are drawn from a random stream of their own (``jitter``'s ``body_rng``), so
adding ``body_height_m`` leaves every other per-seed draw (positions, speeds, delays) as it
was, and a scenario without it draws nothing new. ``jitter`` writes every person's resolved
height and radius into the scenario it returns (sim/bodies.py shapes the body from them).

What a scenario may say is bounded, so that nonsense is an error here and never a strange run:
a file of at most 100 kB (``yamlsrc.MAX_YAML_BYTES``) and 100 levels of nesting, no YAML aliases
of collections; every number finite and within +-1e6; coordinates within +-``MAX_COORD_M``
(1000 m) and each world axis at most ``MAX_EXTENT_M`` (500 m) long; ``duration_s`` at most
``MAX_DURATION_S`` (3600 s); walking speeds (a person's and a waypoint's) at most
``MAX_WALK_MPS`` (3 m/s); at least one person in the ``companion`` group at t=0 (there is
nobody to accompany otherwise, and every metric would be vacuous); and the robot's start at
least ``MIN_START_GAP_M`` (0.6 m) from every person's start.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from bt_companion.errors import UserError
from bt_companion.sim.bodies import MAX_HEIGHT_M, MAX_RADIUS_M, MIN_HEIGHT_M, MIN_RADIUS_M, resolve_size
from bt_companion.yamlsrc import YamlSourceError, compose_yaml, construct_scalar, read_yaml_text

FORMAT = "bt_companion.scenario/1"
COMPANION = "companion"
#: Limits of what a scenario may say (the module docstring says why).
MAX_NUMBER = 1e6
MAX_COORD_M = 1000.0
MAX_EXTENT_M = 500.0
MAX_DURATION_S = 3600.0
MAX_WALK_MPS = 3.0
MIN_START_GAP_M = 0.6


@dataclass(frozen=True)
class Waypoint:
    """One path item: walk to (x, y) at ``speed_mps`` (None: the person's speed), then stand ``wait_s``."""

    x: float
    y: float
    speed_mps: float | None = None
    wait_s: float = 0.0


@dataclass(frozen=True)
class PersonSpec:
    """A person as the scenario describes them; ``group`` is the ground-truth group label at t=0."""

    id: int
    start: tuple[float, float]
    speed_mps: float
    path: tuple[Waypoint, ...]
    group: str | None = None
    appears_s: float = 0.0
    vanishes_s: float | None = None
    start_delay_s: float = 0.0
    height_m: float | None = None  # None: the default body (or a per-seed draw); jitter resolves it
    radius_m: float | None = None  # the shoulder half-width; None: in proportion to the height


@dataclass(frozen=True)
class Event:
    """A ground-truth membership change: ``person`` leaves or joins ``group`` at ``t_s``."""

    t_s: float
    person: int
    kind: str  # "leaves" | "joins"
    group: str


@dataclass(frozen=True)
class BoxObstacle:
    """An upright box: centre, footprint size (x, y) before yaw, yaw (rad), height."""

    center: tuple[float, float]
    size: tuple[float, float]
    yaw: float = 0.0
    height_m: float = 1.2


@dataclass(frozen=True)
class CylinderObstacle:
    """An upright cylinder (a pillar, a bollard)."""

    center: tuple[float, float]
    radius: float
    height_m: float = 1.2


Obstacle = BoxObstacle | CylinderObstacle


@dataclass(frozen=True)
class Randomize:
    """Per-seed jitter: positions uniform in +-position_m, speeds x(1 +- speed_frac), delays in [0, start_delay_s];
    body heights uniform in ``body_height_m`` (None: not drawn); ``lidar_dropout``: the share of LiDAR returns lost."""

    position_m: float = 0.0
    speed_frac: float = 0.0
    start_delay_s: float = 0.0
    body_height_m: tuple[float, float] | None = None
    lidar_dropout: float = 0.0


@dataclass(frozen=True)
class RobotSpec:
    """Robot start pose and base limits."""

    start: tuple[float, float, float]
    max_speed_mps: float = 1.5
    max_accel_mps2: float = 1.5
    max_yaw_rate_rps: float = 2.0
    odom_noise: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; ``source`` is the file it came from (for messages and results)."""

    name: str
    description: str
    duration_s: float
    bounds: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max
    robot: RobotSpec
    people: tuple[PersonSpec, ...]
    events: tuple[Event, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    randomize: Randomize = Randomize()
    wall_height_m: float = 2.0
    source: str = ""

    def person(self, pid: int) -> PersonSpec:
        for p in self.people:
            if p.id == pid:
                return p
        raise KeyError(pid)


# --------------------------------------------------------------------------- node reading


class _Reader:
    """Reads composed YAML nodes with the file name at hand, so every error can say where."""

    def __init__(self, filename: str) -> None:
        self.filename = filename

    def _value(self, node: yaml.Node) -> object:
        """A scalar node's value; a tag that cannot be constructed is an error naming its line."""
        try:
            return construct_scalar(node, self.filename)
        except YamlSourceError as exc:
            raise UserError(str(exc)) from None

    def error(self, node: yaml.Node | None, field: str, msg: str) -> UserError:
        line = f":{node.start_mark.line + 1}" if node is not None else ""
        where = f" {field}:" if field else ""
        return UserError(f"{self.filename}{line}:{where} {msg}")

    def mapping(
        self, node: yaml.Node, field: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()
    ) -> dict[str, yaml.Node]:
        if not isinstance(node, yaml.MappingNode):
            raise self.error(node, field, f"expected a mapping, got {self._describe(node)}")
        out: dict[str, yaml.Node] = {}
        for knode, vnode in node.value:
            key = self._value(knode) if isinstance(knode, yaml.ScalarNode) else None
            if not isinstance(key, str):
                if not isinstance(knode, yaml.ScalarNode):
                    raise self.error(knode, field, f"keys must be strings, got {self._describe(knode)}")
                raise self.error(knode, field, f"keys must be strings, got {key!r}")
            if key not in allowed:
                close = difflib.get_close_matches(key, allowed, n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else f" (allowed: {', '.join(allowed)})"
                raise self.error(knode, field, f"unknown key '{key}'{hint}")
            if key in out:
                raise self.error(knode, field, f"duplicate key '{key}'")
            out[key] = vnode
        for key in required:
            if key not in out:
                raise self.error(node, field, f"missing required key '{key}'")
        return out

    def sequence(self, node: yaml.Node, field: str) -> list[yaml.Node]:
        if not isinstance(node, yaml.SequenceNode):
            raise self.error(node, field, f"expected a list, got {self._describe(node)}")
        return list(node.value)

    def scalar(self, node: yaml.Node, field: str) -> object:
        if not isinstance(node, yaml.ScalarNode):
            raise self.error(node, field, f"expected a single value, got {self._describe(node)}")
        return self._value(node)

    def number(
        self, node: yaml.Node, field: str, *, min_value: float | None = None, positive: bool = False
    ) -> float:
        value = self.scalar(node, field)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.error(node, field, f"expected a number, got {value!r}")
        if abs(value) > MAX_NUMBER:
            raise self.error(node, field, f"{value:g} is out of range (at most {MAX_NUMBER:g} in size)")
        if positive and value <= 0:
            raise self.error(node, field, f"must be > 0, got {value!r}")
        if min_value is not None and value < min_value:
            raise self.error(node, field, f"must be >= {min_value:g}, got {value!r}")
        return float(value)

    def integer(self, node: yaml.Node, field: str) -> int:
        value = self.scalar(node, field)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(node, field, f"expected an integer, got {value!r}")
        return value

    def string(self, node: yaml.Node, field: str) -> str:
        value = self.scalar(node, field)
        if not isinstance(value, str) or not value:
            raise self.error(node, field, f"expected a non-empty string, got {value!r}")
        return value

    def vector(self, node: yaml.Node, field: str, n: int) -> tuple[float, ...]:
        items = self.sequence(node, field)
        if len(items) != n:
            raise self.error(node, field, f"expected a list of {n} numbers, got {len(items)} items")
        return tuple(self.number(item, f"{field}[{i}]") for i, item in enumerate(items))

    def _describe(self, node: yaml.Node) -> str:
        if isinstance(node, yaml.MappingNode):
            return "a mapping"
        if isinstance(node, yaml.SequenceNode):
            return "a list"
        return repr(self._value(node))


# --------------------------------------------------------------------------- parsing

_TOP = ("format", "name", "description", "duration_s", "world", "robot", "people", "events", "obstacles",
        "randomize")
_PERSON = ("id", "start", "speed_mps", "path", "group", "appears_s", "vanishes_s", "height_m", "radius_m")
_WAYPOINT = ("to", "speed_mps", "wait_s")
_ROBOT = ("start", "max_speed_mps", "max_accel_mps2", "max_yaw_rate_rps", "odom_noise")


def parse_scenario(text: str, filename: str) -> Scenario:
    """Parse and validate scenario text; ``filename`` is used in error messages only."""
    rd = _Reader(filename)
    try:
        root = compose_yaml(text, filename)  # bounded: size, nesting, aliases; one-line errors
    except YamlSourceError as exc:
        raise UserError(str(exc)) from None
    if root is None:
        raise UserError(f"{filename}: empty scenario file")
    top = rd.mapping(root, "", _TOP, required=("format", "name", "duration_s", "world", "robot", "people"))

    fmt = rd.string(top["format"], "format")
    if fmt != FORMAT:
        raise rd.error(top["format"], "format", f"expected '{FORMAT}', got '{fmt}'")
    name = rd.string(top["name"], "name")
    description = rd.string(top["description"], "description") if "description" in top else ""
    duration = rd.number(top["duration_s"], "duration_s", positive=True)
    if duration > MAX_DURATION_S:
        raise rd.error(top["duration_s"], "duration_s", f"{duration:g} s is longer than {MAX_DURATION_S:g} s")

    world = rd.mapping(top["world"], "world", ("bounds_m", "wall_height_m"), required=("bounds_m",))
    bnode = world["bounds_m"]
    b = rd.mapping(bnode, "world.bounds_m", ("x", "y"), required=("x", "y"))
    x0, x1 = rd.vector(b["x"], "world.bounds_m.x", 2)
    y0, y1 = rd.vector(b["y"], "world.bounds_m.y", 2)
    if x1 - x0 < 2.0 or y1 - y0 < 2.0:
        raise rd.error(bnode, "world.bounds_m", "each range must be [min, max] with max - min >= 2 m")
    for axis, lo, hi in (("x", x0, x1), ("y", y0, y1)):
        if max(abs(lo), abs(hi)) > MAX_COORD_M or hi - lo > MAX_EXTENT_M:
            raise rd.error(b[axis], f"world.bounds_m.{axis}", f"[{lo:g}, {hi:g}] must lie within +-{MAX_COORD_M:g} m "
                           f"and be at most {MAX_EXTENT_M:g} m long")
    bounds = (x0, x1, y0, y1)
    wall_h = rd.number(world["wall_height_m"], "world.wall_height_m", positive=True) if "wall_height_m" in world \
        else 2.0

    def inside(node: yaml.Node, field: str, xy: tuple[float, ...], margin: float = 0.25) -> None:
        if not (x0 + margin <= xy[0] <= x1 - margin and y0 + margin <= xy[1] <= y1 - margin):
            raise rd.error(node, field, f"point ({xy[0]:g}, {xy[1]:g}) is not inside world.bounds_m "
                           f"(x {x0:g}..{x1:g}, y {y0:g}..{y1:g}) with {margin:g} m to spare")

    obstacles = _parse_obstacles(rd, top.get("obstacles"), inside)

    def walkable(node: yaml.Node, field: str, xy: tuple[float, ...], margin: float = 0.25) -> None:
        inside(node, field, xy, margin)
        k = _obstacle_at(xy, obstacles, margin)
        if k is not None:
            raise rd.error(node, field, f"point ({xy[0]:g}, {xy[1]:g}) is inside (or within {margin:g} m of) "
                           f"obstacles[{k}]")

    robot = _parse_robot(rd, top["robot"], walkable)
    people = _parse_people(rd, top["people"], walkable, duration)
    if not any(p.group == COMPANION for p in people):
        raise rd.error(top["people"], "people", f"nobody is in the '{COMPANION}' group: the robot has no one to "
                       f"accompany (give at least one person 'group: {COMPANION}')")
    for i, p in enumerate(people):
        gap = math.hypot(robot.start[0] - p.start[0], robot.start[1] - p.start[1])
        if gap < MIN_START_GAP_M:
            raise rd.error(top["robot"], "robot.start", f"({robot.start[0]:g}, {robot.start[1]:g}) is {gap:.2f} m from "
                           f"the start of people[{i}] (id {p.id}); the robot must start at least "
                           f"{MIN_START_GAP_M:g} m from every person")
    ids = {p.id for p in people}
    events = _parse_events(rd, top.get("events"), ids, duration)
    randomize = _parse_randomize(rd, top.get("randomize"))
    return Scenario(name=name, description=description, duration_s=duration, bounds=bounds, robot=robot,
                    people=people, events=events, obstacles=obstacles, randomize=randomize,
                    wall_height_m=wall_h, source=filename)


def _obstacle_at(xy: tuple[float, ...], obstacles: tuple[Obstacle, ...], margin: float) -> int | None:
    """Index of the obstacle that covers xy (grown by margin), or None."""
    for k, ob in enumerate(obstacles):
        dx, dy = xy[0] - ob.center[0], xy[1] - ob.center[1]
        if isinstance(ob, BoxObstacle):
            c, s = math.cos(ob.yaw), math.sin(ob.yaw)
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            if abs(lx) <= 0.5 * ob.size[0] + margin and abs(ly) <= 0.5 * ob.size[1] + margin:
                return k
        elif math.hypot(dx, dy) <= ob.radius + margin:
            return k
    return None


def _parse_robot(rd: _Reader, node: yaml.Node, inside) -> RobotSpec:
    m = rd.mapping(node, "robot", _ROBOT, required=("start",))
    start = rd.vector(m["start"], "robot.start", 3)
    inside(m["start"], "robot.start", start, margin=0.4)
    kw: dict[str, float] = {}
    for key in ("max_speed_mps", "max_accel_mps2", "max_yaw_rate_rps"):
        if key in m:
            kw[key] = rd.number(m[key], f"robot.{key}", positive=True)
    if "odom_noise" in m:
        kw["odom_noise"] = rd.number(m["odom_noise"], "robot.odom_noise", min_value=0.0)
    return RobotSpec(start=(start[0], start[1], start[2]), **kw)


def _parse_people(rd: _Reader, node: yaml.Node, inside, duration: float) -> tuple[PersonSpec, ...]:
    items = rd.sequence(node, "people")
    if not items:
        raise rd.error(node, "people", "at least one person is needed")
    out: list[PersonSpec] = []
    seen: dict[int, int] = {}
    for i, pnode in enumerate(items):
        f = f"people[{i}]"
        m = rd.mapping(pnode, f, _PERSON, required=("id", "start", "speed_mps", "path"))
        pid = rd.integer(m["id"], f"{f}.id")
        if pid in seen:
            raise rd.error(m["id"], f"{f}.id", f"duplicate person id {pid} (also people[{seen[pid]}])")
        seen[pid] = i
        start = rd.vector(m["start"], f"{f}.start", 2)
        inside(m["start"], f"{f}.start", start)
        speed = rd.number(m["speed_mps"], f"{f}.speed_mps", positive=True)
        if speed > MAX_WALK_MPS:
            raise rd.error(m["speed_mps"], f"{f}.speed_mps",
                           f"{speed:g} m/s is not a walking speed (max {MAX_WALK_MPS:g})")
        path: list[Waypoint] = []
        for j, wnode in enumerate(rd.sequence(m["path"], f"{f}.path")):
            wf = f"{f}.path[{j}]"
            if isinstance(wnode, yaml.SequenceNode):
                xy = rd.vector(wnode, wf, 2)
                wp = Waypoint(xy[0], xy[1])
                inside(wnode, wf, xy)
            else:
                wm = rd.mapping(wnode, wf, _WAYPOINT, required=("to",))
                xy = rd.vector(wm["to"], f"{wf}.to", 2)
                inside(wm["to"], f"{wf}.to", xy)
                wspeed = rd.number(wm["speed_mps"], f"{wf}.speed_mps", positive=True) if "speed_mps" in wm \
                    else None
                if wspeed is not None and wspeed > MAX_WALK_MPS:
                    raise rd.error(wm["speed_mps"], f"{wf}.speed_mps",
                                   f"{wspeed:g} m/s is not a walking speed (max {MAX_WALK_MPS:g})")
                wait = rd.number(wm["wait_s"], f"{wf}.wait_s", min_value=0.0) if "wait_s" in wm else 0.0
                wp = Waypoint(xy[0], xy[1], wspeed, wait)
            path.append(wp)
        group = rd.string(m["group"], f"{f}.group") if "group" in m else None
        appears = rd.number(m["appears_s"], f"{f}.appears_s", min_value=0.0) if "appears_s" in m else 0.0
        vanishes = rd.number(m["vanishes_s"], f"{f}.vanishes_s", positive=True) if "vanishes_s" in m else None
        if vanishes is not None and vanishes <= appears:
            raise rd.error(m["vanishes_s"], f"{f}.vanishes_s", f"must be after appears_s ({appears:g})")
        if appears >= duration:
            raise rd.error(m["appears_s"], f"{f}.appears_s", f"must be before duration_s ({duration:g})")
        height = _ranged(rd, m["height_m"], f"{f}.height_m", MIN_HEIGHT_M, MAX_HEIGHT_M, "a body height") \
            if "height_m" in m else None
        radius = _ranged(rd, m["radius_m"], f"{f}.radius_m", MIN_RADIUS_M, MAX_RADIUS_M, "a shoulder half-width") \
            if "radius_m" in m else None
        out.append(PersonSpec(pid, (start[0], start[1]), speed, tuple(path), group, appears, vanishes,
                              height_m=height, radius_m=radius))
    return tuple(out)


def _parse_events(rd: _Reader, node: yaml.Node | None, ids: set[int], duration: float) -> tuple[Event, ...]:
    if node is None:
        return ()
    out: list[Event] = []
    for i, enode in enumerate(rd.sequence(node, "events")):
        f = f"events[{i}]"
        m = rd.mapping(enode, f, ("t_s", "person", "leaves", "joins"), required=("t_s", "person"))
        t = rd.number(m["t_s"], f"{f}.t_s", min_value=0.0)
        if t > duration:
            raise rd.error(m["t_s"], f"{f}.t_s", f"{t:g} s is after duration_s ({duration:g})")
        pid = rd.integer(m["person"], f"{f}.person")
        if pid not in ids:
            raise rd.error(m["person"], f"{f}.person", f"no person with id {pid} (ids: {sorted(ids)})")
        kinds = [k for k in ("leaves", "joins") if k in m]
        if len(kinds) != 1:
            raise rd.error(enode, f, "needs exactly one of 'leaves: GROUP' or 'joins: GROUP'")
        group = rd.string(m[kinds[0]], f"{f}.{kinds[0]}")
        out.append(Event(t, pid, kinds[0], group))
    return tuple(sorted(out, key=lambda e: e.t_s))


def _parse_obstacles(rd: _Reader, node: yaml.Node | None, inside) -> tuple[Obstacle, ...]:
    if node is None:
        return ()
    out: list[Obstacle] = []
    for i, onode in enumerate(rd.sequence(node, "obstacles")):
        f = f"obstacles[{i}]"
        m = rd.mapping(onode, f, ("box", "cylinder"))
        if len(m) != 1:
            raise rd.error(onode, f, "needs exactly one of 'box' or 'cylinder'")
        if "box" in m:
            b = rd.mapping(m["box"], f"{f}.box", ("center", "size", "yaw", "height_m"), required=("center", "size"))
            c = rd.vector(b["center"], f"{f}.box.center", 2)
            inside(b["center"], f"{f}.box.center", c, margin=0.0)
            s = rd.vector(b["size"], f"{f}.box.size", 2)
            if min(s) <= 0:
                raise rd.error(b["size"], f"{f}.box.size", "sizes must be > 0")
            yaw = rd.number(b["yaw"], f"{f}.box.yaw") if "yaw" in b else 0.0
            h = rd.number(b["height_m"], f"{f}.box.height_m", positive=True) if "height_m" in b else 1.2
            out.append(BoxObstacle((c[0], c[1]), (s[0], s[1]), yaw, h))
        else:
            cy = rd.mapping(m["cylinder"], f"{f}.cylinder", ("center", "radius", "height_m"),
                            required=("center", "radius"))
            c = rd.vector(cy["center"], f"{f}.cylinder.center", 2)
            inside(cy["center"], f"{f}.cylinder.center", c, margin=0.0)
            r = rd.number(cy["radius"], f"{f}.cylinder.radius", positive=True)
            h = rd.number(cy["height_m"], f"{f}.cylinder.height_m", positive=True) if "height_m" in cy else 1.2
            out.append(CylinderObstacle((c[0], c[1]), r, h))
    return tuple(out)


def _ranged(rd: _Reader, node: yaml.Node, field: str, lo: float, hi: float, what: str) -> float:
    """A number in [lo, hi] (metres), else an error naming the field and the value."""
    value = rd.number(node, field)
    if not lo <= value <= hi:
        raise rd.error(node, field, f"{value:g} m is not {what} (allowed: {lo:g} to {hi:g} m)")
    return value


def _parse_randomize(rd: _Reader, node: yaml.Node | None) -> Randomize:
    if node is None:
        return Randomize()
    m = rd.mapping(node, "randomize", ("position_m", "speed_frac", "start_delay_s", "body_height_m", "lidar_dropout"))
    kw = {k: rd.number(v, f"randomize.{k}", min_value=0.0) for k, v in m.items()
          if k in ("position_m", "speed_frac", "start_delay_s")}
    if kw.get("speed_frac", 0.0) >= 0.5:
        raise rd.error(m["speed_frac"], "randomize.speed_frac", "must be < 0.5")
    heights = None
    if "body_height_m" in m:
        f = "randomize.body_height_m"
        items = rd.sequence(m["body_height_m"], f)
        if len(items) != 2:
            raise rd.error(m["body_height_m"], f, f"expected [lo, hi] (2 numbers), got {len(items)} items")
        lo, hi = (_ranged(rd, item, f"{f}[{i}]", MIN_HEIGHT_M, MAX_HEIGHT_M, "a body height")
                  for i, item in enumerate(items))
        if lo >= hi:
            raise rd.error(m["body_height_m"], f, f"[{lo:g}, {hi:g}]: lo must be < hi")
        heights = (lo, hi)
    dropout = 0.0
    if "lidar_dropout" in m:
        dropout = rd.number(m["lidar_dropout"], "randomize.lidar_dropout")
        if not 0.0 <= dropout < 1.0:
            raise rd.error(m["lidar_dropout"], "randomize.lidar_dropout", f"must be in [0, 1), got {dropout:g}")
    return Randomize(**kw, body_height_m=heights, lidar_dropout=dropout)


# --------------------------------------------------------------------------- files and names


def scenario_names() -> list[str]:
    """Names of the scenarios installed with the package (sim/scenarios/*.yaml)."""
    root = resources.files("bt_companion.sim.scenarios")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def resolve_scenario(name_or_path: str) -> Path:
    """A path as given if it names a file, else the installed scenario of that name."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    if p.suffix in (".yaml", ".yml") or "/" in name_or_path:
        raise UserError(f"scenario file not found: {name_or_path}")
    candidate = resources.files("bt_companion.sim.scenarios") / f"{name_or_path}.yaml"
    if candidate.is_file():
        return Path(str(candidate))
    names = scenario_names()
    close = difflib.get_close_matches(name_or_path, names, n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    raise UserError(f"unknown scenario '{name_or_path}'{hint}; known: {', '.join(names)}")


def load_scenario(name_or_path: str) -> Scenario:
    """Load and validate a scenario by name (sim/scenarios/) or by path."""
    path = resolve_scenario(name_or_path)
    text = read_yaml_text(path)
    return parse_scenario(text, str(path))


# --------------------------------------------------------------------------- per-seed jitter


def jitter(scenario: Scenario, rng: np.random.Generator, body_rng: np.random.Generator | None = None) -> Scenario:
    """The scenario as one seed plays it: starts and waypoints moved, speeds and start times varied, bodies sized.

    The start and each waypoint get independent offsets so paths differ in shape from seed to
    seed, not just in position; group members keep their nominal formation to within
    ``position_m``. Jittered points are clamped inside the walls. With ``body_height_m``, one
    height is drawn per person (in the scenario's order, also for people who set their own,
    so that each person's draw does not depend on the others' keys) from ``body_rng``
    (default: a child of ``rng``'s seed, which does not move ``rng``); every person's height
    and radius come back resolved (module docstring).
    """
    rz = scenario.randomize
    x0, x1, y0, y1 = scenario.bounds

    def move(x: float, y: float) -> tuple[float, float]:
        if rz.position_m <= 0:
            return x, y
        dx, dy = rng.uniform(-rz.position_m, rz.position_m, size=2)
        return float(np.clip(x + dx, x0 + 0.3, x1 - 0.3)), float(np.clip(y + dy, y0 + 0.3, y1 - 0.3))

    people = []
    for p in scenario.people:
        start = move(*p.start)
        path = tuple(replace(w, x=xy[0], y=xy[1]) for w in p.path for xy in [move(w.x, w.y)])
        factor = 1.0 + (rng.uniform(-rz.speed_frac, rz.speed_frac) if rz.speed_frac > 0 else 0.0)
        path = tuple(replace(w, speed_mps=None if w.speed_mps is None else w.speed_mps * factor) for w in path)
        delay = float(rng.uniform(0.0, rz.start_delay_s)) if rz.start_delay_s > 0 else 0.0
        people.append(replace(p, start=start, path=path, speed_mps=p.speed_mps * factor, start_delay_s=delay))
    drawn: list[float | None] = [None] * len(people)
    if rz.body_height_m is not None:
        brng = body_rng if body_rng is not None else rng.spawn(1)[0]
        drawn = [float(v) for v in brng.uniform(rz.body_height_m[0], rz.body_height_m[1], size=len(people))]
    sized = []
    for p, h_drawn in zip(people, drawn, strict=True):
        h, r = resolve_size(p.height_m if p.height_m is not None else h_drawn, p.radius_m)
        sized.append(replace(p, height_m=h, radius_m=r))
    return replace(scenario, people=tuple(sized))
