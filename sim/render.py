"""Top-down drawings of an episode with OpenCV: the static map, people, the robot, trajectories.

One drawing module serves both the summary plot (like the paper's motion figure: people
coloured by group, time markers, the robot's path) and the video frames, so that they look
alike. Colours are BGR. Companion members get shades of blue/teal/violet, people outside the
companion group (passers-by, a member after leaving) orange/brown, and the robot red.

The video also shows what the robot *believes* (:class:`Beliefs`, :func:`draw_beliefs`), in
colours no true thing uses, so a viewer can tell a wrong belief from the truth at a glance:
the LiDAR returns as small olive dots, each track as a black ring with its ``#id`` and a 1 s
velocity arrow, the believed companion group as a green hull around its members' tracks
(the true group is the people's blue palette), the interaction-space grid as tiles (pale
green free, pale red unsafe, grey with a cross blocked: behind an obstacle), the chosen
cell outlined in magenta and the MPPI predicted path as a magenta line. Beliefs are handed
in the world frame (the recorder maps them from odom), so they lie over the truth exactly
when the robot is right.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from bt_companion.sim.bodies import DEFAULT_RADIUS_M, TORSO_RADIUS
from bt_companion.sim.scenario import BoxObstacle, Scenario
from bt_companion.sim.world import ROBOT_LENGTH_M, ROBOT_WIDTH_M, box_corners

COMPANION_COLOURS = [(200, 90, 20), (150, 150, 0), (170, 40, 130), (220, 150, 60), (90, 120, 0), (210, 60, 180)]
OTHER_COLOURS = [(0, 130, 240), (30, 90, 170), (60, 160, 230), (20, 60, 120)]
ROBOT_COLOUR = (30, 30, 220)
OBSTACLE_COLOUR = (150, 150, 150)
GRID_COLOUR = (235, 235, 235)
# what the robot believes (see the module doc); none of these is a colour of a true thing
POINT_COLOUR = (0, 120, 130)  # olive: no person, wall or belief is
TRACK_COLOUR = (20, 20, 20)
BELIEVED_COLOUR = (0, 160, 0)
FREE_CELL_COLOUR = (190, 238, 190)
UNSAFE_CELL_COLOUR = (185, 185, 250)
BLOCKED_CELL_COLOUR = (200, 200, 200)
BLOCKED_MARK_COLOUR = (110, 110, 110)
PATH_COLOUR = (220, 0, 220)
CELL_FILL = 0.8  # a tile covers this fraction of the spacing, so neighbouring cells stay apart
HULL_MARGIN_M = 0.6  # the believed group's hull runs this far outside its members' tracks
TRACK_RING_M = 0.4


@dataclass(frozen=True)
class SpaceLayer:
    """The interaction space in the world frame, ready to draw: one tile per cell.

    ``centres`` is (M, N, 2); ``unsafe`` and ``blocked`` (M, N) as in ``space.InteractionSpace``
    (blocked cells are unsafe too); ``yaw`` is the grid frame's yaw in the world, so tiles turn
    with a heading-frame grid; ``chosen`` the chosen cell's centre, if any.
    """

    centres: np.ndarray
    yaw: float
    delta_m: float
    unsafe: np.ndarray
    blocked: np.ndarray
    chosen: tuple[float, float] | None = None


@dataclass(frozen=True)
class Beliefs:
    """What the robot believes at one instant, in the world frame; a None layer is not drawn.

    ``points`` (N, 2) the LiDAR returns; ``tracks`` (K, 5) rows of id, x, y, vx, vy; ``group``
    (G, 2) the positions of the believed members' tracks; ``space`` the interaction space;
    ``path`` (T, 2) the MPPI predicted path; ``goal`` the goal the controller tracks.
    """

    points: np.ndarray | None = None
    tracks: np.ndarray | None = None
    group: np.ndarray | None = None
    space: SpaceLayer | None = None
    path: np.ndarray | None = None
    goal: tuple[float, float] | None = None

    def layers(self) -> frozenset[str]:
        """The names of the layers present (the legend shows only those)."""
        return frozenset(name for name in ("points", "tracks", "group", "space", "path", "goal")
                         if getattr(self, name) is not None)


class TopDown:
    """Maps world metres to image pixels for one scenario's bounds at ``px_per_m``."""

    def __init__(self, scenario: Scenario, px_per_m: float, margin_m: float = 0.6, header_px: int = 0) -> None:
        self.scenario = scenario
        self.s = px_per_m
        x0, x1, y0, y1 = scenario.bounds
        self.x0, self.y1 = x0 - margin_m, y1 + margin_m
        w = int(math.ceil((x1 - x0 + 2 * margin_m) * px_per_m))
        h = int(math.ceil((y1 - y0 + 2 * margin_m) * px_per_m))
        self.w, self.h = w + (w % 2), h + (h % 2) + header_px + (header_px % 2)
        self.header = header_px + (header_px % 2)

    def px(self, xy: ArrayLike) -> np.ndarray:
        """(N, 2) metres -> (N, 2) int pixel coordinates (x right, y down; world y up)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        u = (xy[:, 0] - self.x0) * self.s
        v = (self.y1 - xy[:, 1]) * self.s + self.header
        return np.round(np.stack([u, v], axis=1)).astype(np.int32)

    def background(self, grid_m: float = 5.0) -> np.ndarray:
        """White canvas with a metre grid, the walls and the obstacles."""
        img = np.full((self.h, self.w, 3), 255, dtype=np.uint8)
        x0, x1, y0, y1 = self.scenario.bounds
        for gx in np.arange(math.ceil(x0 / grid_m) * grid_m, x1 + 1e-9, grid_m):
            a, b = self.px([[gx, y0], [gx, y1]])
            cv2.line(img, tuple(a), tuple(b), GRID_COLOUR, 1)
            cv2.putText(img, f"{gx:g}", (int(a[0]) + 2, int(a[1]) - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                        (170, 170, 170), 1, cv2.LINE_AA)
        for gy in np.arange(math.ceil(y0 / grid_m) * grid_m, y1 + 1e-9, grid_m):
            a, b = self.px([[x0, gy], [x1, gy]])
            cv2.line(img, tuple(a), tuple(b), GRID_COLOUR, 1)
        corners = self.px([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        cv2.polylines(img, [corners], True, (60, 60, 60), 2)
        for ob in self.scenario.obstacles:
            if isinstance(ob, BoxObstacle):
                cv2.fillPoly(img, [self.px(box_corners(ob))], OBSTACLE_COLOUR)
            else:
                c = self.px([ob.center])[0]
                cv2.circle(img, tuple(c), max(1, int(round(ob.radius * self.s))), OBSTACLE_COLOUR, -1, cv2.LINE_AA)
        return img

    def robot(self, img: np.ndarray, x: float, y: float, yaw: float, colour=ROBOT_COLOUR, thickness: int = 2) -> None:
        c, s = math.cos(yaw), math.sin(yaw)
        hx, hy = 0.5 * ROBOT_LENGTH_M, 0.5 * ROBOT_WIDTH_M
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        pts = local @ np.array([[c, -s], [s, c]]).T + (x, y)
        cv2.polylines(img, [self.px(pts)], True, colour, thickness, cv2.LINE_AA)
        tip = self.px([[x, y], [x + c * hx * 1.3, y + s * hx * 1.3]])
        cv2.line(img, tuple(tip[0]), tuple(tip[1]), colour, thickness, cv2.LINE_AA)

    def person(self, img: np.ndarray, x: float, y: float, yaw: float, colour, label: str | None = None,
               radius_m: float = DEFAULT_RADIUS_M) -> None:
        """A person from above at their size: an ellipse as wide as their shoulders (``radius_m``, the
        shoulder half-width) and as deep as their torso, with a tick for their heading."""
        c = self.px([[x, y]])[0]
        axes = (max(1, int(TORSO_RADIUS * radius_m * self.s)), max(1, int(radius_m * self.s)))
        cv2.ellipse(img, tuple(c), axes, -math.degrees(yaw), 0, 360, colour, -1, cv2.LINE_AA)
        nose = self.px([[x + 0.25 * math.cos(yaw), y + 0.25 * math.sin(yaw)]])[0]
        cv2.line(img, tuple(c), tuple(nose), (40, 40, 40), 1, cv2.LINE_AA)
        if label:
            cv2.putText(img, label, (int(c[0]) + axes[1] + 2, int(c[1]) - axes[1]), cv2.FONT_HERSHEY_SIMPLEX,
                        0.4, (20, 20, 20), 1, cv2.LINE_AA)

    def polyline(self, img: np.ndarray, xy: np.ndarray, colour, thickness: int = 2) -> None:
        if len(xy) >= 2:
            cv2.polylines(img, [self.px(xy)], False, colour, thickness, cv2.LINE_AA)


def _rotated_squares(centres: np.ndarray, yaw: float, half: float) -> np.ndarray:
    """(C, 4, 2) corners of squares of half-side ``half`` turned by ``yaw`` about each of (C, 2) centres."""
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[half, half], [-half, half], [-half, -half], [half, -half]])
    return centres.reshape(-1, 1, 2) + (local @ np.array([[c, -s], [s, c]]).T)[None, :, :]


def draw_points(td: TopDown, img: np.ndarray, xy: np.ndarray, colour=POINT_COLOUR, size: int = 1) -> None:
    """``size`` x ``size`` px dots by array indexing: thousands of points a frame, where a cv2.circle
    each costs ms. One pixel by default: the returns off a person fall on the person's ellipse,
    and bigger dots would hide the true colour under them."""
    if len(xy) == 0:
        return
    uv = td.px(xy)
    h, w = img.shape[:2]
    keep = (uv[:, 0] >= 0) & (uv[:, 0] <= w - size) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - size)
    u, v = uv[keep, 0], uv[keep, 1]
    for du in range(size):
        for dv in range(size):
            img[v + dv, u + du] = colour


def draw_space(td: TopDown, img: np.ndarray, layer: SpaceLayer) -> None:
    """Tiles: pale green free, pale red unsafe, grey crossed blocked; the chosen cell outlined."""
    quads = td.px(_rotated_squares(layer.centres, layer.yaw, 0.5 * CELL_FILL * layer.delta_m).reshape(-1, 2))
    quads = quads.reshape(-1, 4, 2)
    unsafe = np.asarray(layer.unsafe, dtype=bool).reshape(-1)
    blocked = np.asarray(layer.blocked, dtype=bool).reshape(-1)
    for mask, colour in ((~unsafe, FREE_CELL_COLOUR), (unsafe & ~blocked, UNSAFE_CELL_COLOUR),
                         (blocked, BLOCKED_CELL_COLOUR)):
        if mask.any():
            cv2.fillPoly(img, list(quads[mask]), colour)  # one call per kind: a grid is hundreds of cells
    if blocked.any():
        crosses = [q[[0, 2]] for q in quads[blocked]] + [q[[1, 3]] for q in quads[blocked]]
        cv2.polylines(img, crosses, False, BLOCKED_MARK_COLOUR, 1)
    if layer.chosen is not None:
        quad = td.px(_rotated_squares(np.asarray(layer.chosen, dtype=float), layer.yaw,
                                      0.5 * layer.delta_m).reshape(-1, 2))
        cv2.polylines(img, [quad], True, PATH_COLOUR, 3, cv2.LINE_AA)


def draw_tracks(td: TopDown, img: np.ndarray, tracks: np.ndarray) -> None:
    """A black ring per track, its velocity 1 s ahead as an arrow, ``#id`` below left (the true
    person's ID is above right, so the two stay apart when people walk side by side)."""
    r = max(2, int(round(TRACK_RING_M * td.s)))
    for tid, x, y, vx, vy in np.asarray(tracks, dtype=float).reshape(-1, 5):
        c, tip = td.px([[x, y], [x + vx, y + vy]])
        cv2.circle(img, (int(c[0]), int(c[1])), r, TRACK_COLOUR, 1, cv2.LINE_AA)
        if math.hypot(vx, vy) > 0.1:
            cv2.arrowedLine(img, (int(c[0]), int(c[1])), (int(tip[0]), int(tip[1])), TRACK_COLOUR, 1,
                            cv2.LINE_AA, tipLength=0.25)
        label = f"#{int(tid)}"
        w = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)[0][0]
        cv2.putText(img, label, (int(c[0]) - r - w + 4, int(c[1]) + r + 6), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4, TRACK_COLOUR, 1, cv2.LINE_AA)


def draw_group(td: TopDown, img: np.ndarray, members_xy: np.ndarray) -> None:
    """The believed group: the convex hull of discs of HULL_MARGIN_M around its members' tracks."""
    xy = np.asarray(members_xy, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        return
    a = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
    ring = HULL_MARGIN_M * np.stack([np.cos(a), np.sin(a)], axis=1)
    hull = cv2.convexHull(td.px((xy[:, None, :] + ring[None, :, :]).reshape(-1, 2)))
    cv2.polylines(img, [hull], True, BELIEVED_COLOUR, 2, cv2.LINE_AA)


def draw_path(td: TopDown, img: np.ndarray, path: np.ndarray) -> None:
    """The MPPI predicted path: a thick line with a dot where the plan ends."""
    xy = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        return
    td.polyline(img, xy, PATH_COLOUR, 3)
    end = td.px(xy[-1:])[0]
    cv2.circle(img, (int(end[0]), int(end[1])), 4, PATH_COLOUR, -1, cv2.LINE_AA)


def draw_goal(td: TopDown, img: np.ndarray, goal: tuple[float, float]) -> None:
    """A cross where the controller is sent (the chosen cell's centre, or a tree's own goal)."""
    c = td.px([goal])[0]
    cv2.drawMarker(img, (int(c[0]), int(c[1])), PATH_COLOUR, cv2.MARKER_CROSS, 12, 2)


def draw_beliefs_under(td: TopDown, img: np.ndarray, b: Beliefs) -> None:
    """The layer that belongs under the true people: the grid (tiles would hide them)."""
    if b.space is not None:
        draw_space(td, img, b.space)


def draw_beliefs_over(td: TopDown, img: np.ndarray, b: Beliefs) -> None:
    """The layers over the true people: the LiDAR returns (most of them lie on people), tracks,
    the believed group, the plan, the goal."""
    if b.points is not None:
        draw_points(td, img, b.points)
    if b.tracks is not None:
        draw_tracks(td, img, b.tracks)
    if b.group is not None:
        draw_group(td, img, b.group)
    if b.path is not None:
        draw_path(td, img, b.path)
    if b.goal is not None:
        draw_goal(td, img, b.goal)


def draw_beliefs(td: TopDown, img: np.ndarray, b: Beliefs) -> None:
    """Every belief layer present, in order (for a picture with no true people to put between)."""
    draw_beliefs_under(td, img, b)
    draw_beliefs_over(td, img, b)


# legend: (layers it is shown for, kind of swatch, colour, label); () always shown; kind "" a heading
LEGEND: tuple[tuple[tuple[str, ...], str, tuple[int, int, int], str], ...] = (
    ((), "", (90, 90, 90), "truth:"),
    ((), "disc", COMPANION_COLOURS[0], "companion"),
    ((), "disc", OTHER_COLOURS[0], "other person"),
    ((), "box", ROBOT_COLOUR, "robot"),
    ((), "", (90, 90, 90), "  belief:"),
    (("points",), "dots", POINT_COLOUR, "LiDAR"),
    (("tracks",), "ring", TRACK_COLOUR, "track #id"),
    (("group",), "hull", BELIEVED_COLOUR, "group"),
    (("space",), "tile", FREE_CELL_COLOUR, "free cell"),
    (("space",), "tile", UNSAFE_CELL_COLOUR, "unsafe"),
    (("space",), "blocked", BLOCKED_CELL_COLOUR, "blocked"),
    (("space", "goal"), "chosen", PATH_COLOUR, "chosen/goal"),
    (("path",), "line", PATH_COLOUR, "MPPI path"),
)
LEGEND_ROW_PX = 22
SWATCH_PX = 20


def _swatch(img: np.ndarray, kind: str, colour: tuple[int, int, int], x: int, mid: int) -> None:
    if kind == "disc":
        cv2.ellipse(img, (x + 7, mid), (4, 7), 0, 0, 360, colour, -1, cv2.LINE_AA)
    elif kind == "box":
        cv2.rectangle(img, (x + 2, mid - 5), (x + 12, mid + 5), colour, 2)
    elif kind == "dots":
        for du, dv in ((1, -5), (7, -2), (3, 2), (10, 4), (12, -6), (6, 6)):
            img[mid + dv:mid + dv + 3, x + du:x + du + 3] = colour
    elif kind == "ring":
        cv2.circle(img, (x + 7, mid), 6, colour, 1, cv2.LINE_AA)
    elif kind == "hull":
        cv2.ellipse(img, (x + 7, mid), (7, 5), 0, 0, 360, colour, 2, cv2.LINE_AA)
    elif kind in ("tile", "blocked"):
        cv2.rectangle(img, (x + 1, mid - 6), (x + 13, mid + 6), colour, -1)
        if kind == "blocked":
            cv2.line(img, (x + 1, mid - 6), (x + 13, mid + 6), BLOCKED_MARK_COLOUR, 1)
            cv2.line(img, (x + 1, mid + 6), (x + 13, mid - 6), BLOCKED_MARK_COLOUR, 1)
    elif kind == "chosen":
        cv2.rectangle(img, (x + 1, mid - 6), (x + 13, mid + 6), colour, 2)
        cv2.drawMarker(img, (x + 7, mid), colour, cv2.MARKER_CROSS, 7, 1)
    else:  # line
        cv2.line(img, (x, mid), (x + 14, mid), colour, 3, cv2.LINE_AA)


def legend_strip(width: int, layers: frozenset[str]) -> np.ndarray:
    """The legend of the true things and of the belief layers in ``layers`` as a BGR strip
    ``width`` wide, wrapped onto more rows of LEGEND_ROW_PX when one is not enough."""
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.4
    items = [(kind, colour, label) for shown_for, kind, colour, label in LEGEND
             if not shown_for or layers.intersection(shown_for)]
    if not layers:
        items = items[:4]  # a tree that shows no belief: no "belief:" heading
    placed: list[tuple[int, int, str, tuple[int, int, int], str]] = []
    x, row = 8, 0
    for kind, colour, label in items:
        w = (SWATCH_PX if kind else 0) + cv2.getTextSize(label, font, scale, 1)[0][0] + 14
        if x + w > width and x > 8:
            x, row = 8, row + 1
        placed.append((x, row, kind, colour, label))
        x += w
    img = np.full((LEGEND_ROW_PX * (row + 1), width, 3), 255, dtype=np.uint8)
    for x, r, kind, colour, label in placed:
        mid = r * LEGEND_ROW_PX + LEGEND_ROW_PX // 2
        if kind:
            _swatch(img, kind, colour, x, mid)
            x += SWATCH_PX
        cv2.putText(img, label, (x, mid + 4), font, scale, (40, 40, 40) if kind else colour, 1, cv2.LINE_AA)
    return img


def person_colour(slot: int, companion: bool) -> tuple[int, int, int]:
    """A stable colour per person: the companion palette while in the group, the other palette outside."""
    palette = COMPANION_COLOURS if companion else OTHER_COLOURS
    return palette[slot % len(palette)]


def put_lines(img: np.ndarray, lines: list[tuple[str, tuple[int, int, int]]], x: int, y: int,
              scale: float = 0.45) -> None:
    """Text lines with a white backing box, for titles and legends."""
    if not lines:
        return
    sizes = [cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0] for t, _ in lines]
    lh = max(s[1] for s in sizes) + 6
    w = max(s[0] for s in sizes) + 10
    cv2.rectangle(img, (x - 4, y - lh + 2), (x + w, y + lh * (len(lines) - 1) + 6), (255, 255, 255), -1)
    cv2.rectangle(img, (x - 4, y - lh + 2), (x + w, y + lh * (len(lines) - 1) + 6), (200, 200, 200), 1)
    for i, (text, colour) in enumerate(lines):
        cv2.putText(img, text, (x, y + i * lh), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
