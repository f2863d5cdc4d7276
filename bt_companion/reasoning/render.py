"""The two pictures a VLM is shown (OpenCV): who is in the group, and where to walk.

1. The group-identification picture (paper Sec. III-A): a top-down view in the robot's
   frame (the robot faces right, its left is up), 1 m grid and scale bar, the robot with
   its recent path, every person as a coloured circle with its ID, its trail over the last
   seconds (fading with age) and a velocity arrow; obstacle points as small dark dots.
2. The interaction-space picture (paper Sec. III-B): the N x M grid of candidate cells in
   the space's own frame (columns along x, rows along y, row 1 at the bottom, as in eq. 4),
   column numbers above and below, row numbers left and right, unsafe cells filled red and
   crossed, the previous cell outlined green, members with IDs, other people in grey, each
   with its trail over the last seconds (the paper's picture carries the members' and the
   robot's trajectories: where the formation came from is what "adapting to a formation
   change" is read from), the robot with its own trail, obstacle points, and an arrow for the
   group's walking direction.

Either picture may carry a ``label`` in its header (``EXAMPLE``): the one-shot example's picture
is sent beside the real one, and the model must be able to tell them apart by looking.

Both are drawn for a reader who has only the picture: every mark is explained in the
prompt's "how to read the picture" and the essentials (time, scale, frame) are written on
the image itself. A person's colour depends only on its ID, so one person looks the same
in both pictures.

The interaction-space picture needs from the space only its shape, the centre of each cell
and whether it is safe (``n_cols``, ``n_rows``, ``cell(row, col)``, ``is_safe(row, col)``):
the grid frame is recovered from the cell centres, so the picture is right for the
heading-aligned and the global frame alike.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from bt_companion.model import Cell, Group, Scene
from bt_companion.reasoning.parse import GridLike

# BGR colours.
Colour = tuple[int, int, int]
WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
GRID = (225, 225, 225)
GRID_MAJOR = (185, 185, 185)
ROBOT = (200, 90, 20)          # blue
UNSAFE_FILL = (200, 200, 255)  # light red
UNSAFE_LINE = (40, 40, 220)    # red
PREVIOUS = (40, 170, 40)       # green
OTHER = (150, 150, 150)        # grey
OBSTACLE = (60, 60, 60)
# Person colours: distinct, none close to the robot's blue, unsafe red or previous green.
PALETTE = (
    (14, 127, 255),   # orange
    (189, 103, 148),  # purple
    (75, 86, 140),    # brown
    (194, 119, 227),  # pink
    (34, 189, 188),   # olive
    (207, 190, 23),   # cyan
    (160, 30, 200),   # magenta
    (0, 200, 255),    # gold
    (128, 128, 0),    # teal
    (60, 20, 120),    # maroon
    (120, 200, 120),  # light green
    (0, 90, 180),     # dark orange
)
FONT = cv2.FONT_HERSHEY_SIMPLEX
PERSON_RADIUS_M = 0.2  # drawn a little under the ~0.45 m shoulder width, so neighbours stay apart
ROBOT_SIZE_M = 0.6      # Scout Mini footprint ~0.61 x 0.58 m
ARROW_S = 0.6           # a velocity arrow is as long as the distance walked in this time
FOOTER_PX = 64          # the interaction-space picture's legend, under the grid


def person_colours(ids: Iterable[int]) -> dict[int, tuple[int, int, int]]:
    """A colour per ID, by rank among ``ids``: distinct for up to 12 people in one scene.

    Ranking (rather than ``id % 12``) keeps IDs 2 and 14 apart; both pictures of one scene
    rank the same IDs, so a person has one colour in both.
    """
    return {i: PALETTE[k % len(PALETTE)] for k, i in enumerate(sorted(int(i) for i in ids))}


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of a BGR image (what the backends send)."""
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("OpenCV could not encode the picture as PNG")
    return buf.tobytes()


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float, colour: Colour = BLACK, thick: int = 1,
          box: bool = False, centre: bool = False) -> None:
    """Text at ``org`` (baseline-left, or centre), optionally on a white box for legibility."""
    (w, h), base = cv2.getTextSize(text, FONT, scale, thick)
    x, y = org
    if centre:
        x, y = int(x - w / 2), int(y + h / 2)
    if box:
        cv2.rectangle(img, (x - 2, y - h - 3), (x + w + 2, y + base), WHITE, -1)
        cv2.rectangle(img, (x - 2, y - h - 3), (x + w + 2, y + base), (90, 90, 90), 1)
    cv2.putText(img, text, (x, y), FONT, scale, colour, thick, cv2.LINE_AA)


def _label_width(label: str) -> int:
    """Pixels the header label takes, margins included (0 without a label)."""
    return cv2.getTextSize(label, FONT, 0.7, 2)[0][0] + 20 if label else 0


def _label(img: np.ndarray, label: str, baseline: int) -> None:
    """``label`` in bold red on a white box at the header's right edge (nothing if empty)."""
    if not label:
        return
    _text(img, label, (img.shape[1] - _label_width(label) + 10, baseline), 0.7, UNSAFE_LINE, 2, box=True)


def _fit(text: str, width: float, scale: float, thick: int = 1, smallest: float = 0.35) -> float:
    """The largest font scale up to ``scale`` at which ``text`` fits ``width`` pixels (at least ``smallest``)."""
    w = cv2.getTextSize(text, FONT, scale, thick)[0][0]
    return float(max(smallest, min(scale, scale * width / max(w, 1))))


def _trail_points(history: np.ndarray, now_xy: np.ndarray, t: float, trail_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A trail's points (the rows of ``history`` within ``trail_s`` of ``t``, then ``now_xy``)
    and the age of each point but the last, as a fraction of ``trail_s`` (0 = now, 1 = oldest)."""
    h = np.asarray(history, dtype=float).reshape(-1, 3)
    h = h[(h[:, 0] >= t - trail_s) & (h[:, 0] <= t + 1e-9)]
    pts = np.vstack([h[:, 1:3], np.asarray(now_xy, dtype=float).reshape(1, 2)])
    ages = np.clip((t - h[:, 0]) / max(trail_s, 1e-9), 0.0, 1.0)
    return pts, ages


def _draw_trail(img: np.ndarray, px: np.ndarray, ages: np.ndarray, colour: Colour, thick: int) -> None:
    """A polyline through ``px`` (pixels), each segment faded toward white by its start's age."""
    for i in range(len(px) - 1):
        age = float(ages[i]) if i < len(ages) else 0.0
        cv2.line(img, _ipt(px[i]), _ipt(px[i + 1]), _fade(colour, 0.75 * age), thick, cv2.LINE_AA)


def _fade(colour: tuple[int, int, int], k: float) -> tuple[int, int, int]:
    """``colour`` blended toward white by ``k`` (0 = colour, 1 = white)."""
    return tuple(int(c + (255 - c) * k) for c in colour)  # type: ignore[return-value]


@dataclass(frozen=True)
class _View:
    """Metres in some 2D frame -> pixels: ``origin`` (frame metres) at ``centre_px``, y up."""

    origin: np.ndarray
    scale: float  # px per metre
    centre_px: tuple[float, float]

    def px(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        d = p - self.origin
        return np.column_stack([self.centre_px[0] + d[:, 0] * self.scale, self.centre_px[1] - d[:, 1] * self.scale])


def _ipt(p: np.ndarray) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def _draw_robot(img: np.ndarray, centre_px: np.ndarray, heading: float, size_px: float) -> None:
    """A blue square turned to ``heading`` (radians in picture coordinates, y up), arrow, ``R``."""
    c, s = math.cos(heading), math.sin(heading)
    half = size_px / 2
    corners = np.array([[half, half], [-half, half], [-half, -half], [half, -half]])
    rot = np.array([[c, -s], [s, c]])
    pts = (corners @ rot.T) * np.array([1, -1]) + centre_px
    cv2.fillPoly(img, [pts.astype(np.int32)], ROBOT, cv2.LINE_AA)
    cv2.polylines(img, [pts.astype(np.int32)], True, BLACK, 1, cv2.LINE_AA)
    tip = centre_px + np.array([c, -s]) * half * 0.95
    cv2.arrowedLine(img, _ipt(centre_px), _ipt(tip), WHITE, 2, cv2.LINE_AA, tipLength=0.45)
    _text(img, "R", _ipt(centre_px + np.array([-half * 0.55, half * 0.5])), max(0.4, size_px / 40), WHITE, 2)


class _Labels:
    """Places ID labels beside their circles where they hide the least of what is drawn.

    Each label tries eight spots around its circle, preferring those at right angles to the
    person's walking direction (the arrow points ahead and the trail lies behind), and
    takes the one that overlaps the fewest pixels of circles, arrows and earlier labels.
    """

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.busy = np.zeros(shape[:2], dtype=np.uint8)
        self.centres: list[np.ndarray] = []  # people: a label must sit nearer its own than any other

    def block_circle(self, c: np.ndarray, r: float, person: bool = True) -> None:
        cv2.circle(self.busy, _ipt(c), int(round(r)) + 2, 1, -1)
        if person:
            self.centres.append(np.asarray(c, dtype=float))

    def block_line(self, a: np.ndarray, b: np.ndarray, thick: int = 6) -> None:
        cv2.line(self.busy, _ipt(a), _ipt(b), 1, thick)

    def place(self, img: np.ndarray, text: str, c: np.ndarray, r: float, scale: float,
              heading_px: np.ndarray | None = None) -> None:
        (w, h), base = cv2.getTextSize(text, FONT, scale, 2)
        angles = np.deg2rad([-45, -135, 45, 135, -90, 90, 0, 180])  # image y points down: -45 is up-right
        if heading_px is not None and np.linalg.norm(heading_px) > 0:
            ha = math.atan2(heading_px[1], heading_px[0])
            angles = np.array([ha + math.pi / 2, ha - math.pi / 2, ha + 3 * math.pi / 4, ha - 3 * math.pi / 4,
                               ha + math.pi / 4, ha - math.pi / 4, ha + math.pi, ha])
        best, best_cost = None, None
        height, width = self.busy.shape
        for k, a in enumerate(angles):
            d = np.array([math.cos(a), math.sin(a)])
            # Box centre at distance so the box just clears the circle in direction d.
            reach = r + 4 + abs(d[0]) * w / 2 + abs(d[1]) * (h + base) / 2
            bc = c + d * reach
            x0, y0 = int(bc[0] - w / 2) - 2, int(bc[1] - h / 2) - 3
            x1, y1 = x0 + w + 4, y0 + h + base + 4
            if x0 < 0 or y0 < 0 or x1 >= width or y1 >= height:
                continue
            cost = int(self.busy[y0:y1, x0:x1].sum()) * 10 + k
            others = [q for q in self.centres if np.linalg.norm(q - c) > 1e-6]
            if others and min(float(np.linalg.norm(q - bc)) for q in others) < reach + 2:
                cost += 100_000  # closer to someone else: the label would name the wrong person
            if best_cost is None or cost < best_cost:
                best, best_cost = (x0, y0, x1, y1), cost
        if best is None:
            x0 = int(np.clip(c[0] + r, 0, width - w - 6))
            y0 = int(np.clip(c[1] - r - h - 6, 0, height - h - base - 6))
            best = (x0, y0, x0 + w + 4, y0 + h + base + 4)
        x0, y0, x1, y1 = best
        cv2.rectangle(img, (x0, y0), (x1, y1), WHITE, -1)
        cv2.rectangle(img, (x0, y0), (x1, y1), (90, 90, 90), 1)
        cv2.putText(img, text, (x0 + 2, y1 - base - 2), FONT, scale, BLACK, 2, cv2.LINE_AA)
        self.busy[y0:y1, x0:x1] = 1


def _draw_body(img: np.ndarray, centre_px: np.ndarray, radius_px: float, colour: Colour,
               hollow: bool = False) -> None:
    if hollow:
        cv2.circle(img, _ipt(centre_px), int(round(radius_px)), colour, 3, cv2.LINE_AA)
        return
    cv2.circle(img, _ipt(centre_px), int(round(radius_px)), colour, -1, cv2.LINE_AA)
    cv2.circle(img, _ipt(centre_px), int(round(radius_px)), BLACK, 1, cv2.LINE_AA)


# ---------------------------------------------------------------------------------------
# 1. Group identification
# ---------------------------------------------------------------------------------------
def render_group_image(
    scene: Scene,
    *,
    robot_trail: np.ndarray | None = None,
    size_px: int = 768,
    trail_s: float = 4.0,
    min_half_width_m: float = 4.0,
    max_half_width_m: float = 10.0,
    focus_m: float = 8.0,
    label: str = "",
) -> np.ndarray:
    """The group-identification picture of ``scene`` (BGR, ``size_px`` wide).

    The view is the robot's frame, centred on the robot, just large enough for the people
    within ``focus_m`` of it (half-width between ``min_half_width_m`` and
    ``max_half_width_m``): the companion group is near the robot, and a far passer-by must
    not shrink it to a dot. A person beyond the view is drawn hollow at the border with its
    distance, so every ID in the prompt appears in the picture; trails are clipped at the
    border. ``robot_trail`` is a (K, 3) array of (t, x, y) in odom. ``label`` is written at
    the header's right (the example picture says ``EXAMPLE``).
    """
    robot = scene.robot
    c, s = math.cos(robot.yaw), math.sin(robot.yaw)
    to_robot = np.array([[c, s], [-s, c]])  # odom -> robot frame rotation

    def local(p: np.ndarray) -> np.ndarray:
        return (np.asarray(p, dtype=float).reshape(-1, 2) - robot.position) @ to_robot.T

    trails = {}
    for tr in scene.tracks:
        h = tr.history
        h = h[h[:, 0] >= scene.t - trail_s] if len(h) else h
        pts = h[:, 1:3] if len(h) else np.zeros((0, 2))
        trails[tr.id] = (local(np.vstack([pts, tr.position])), h[:, 0] if len(h) else np.zeros(0))
    near = [float(np.abs(local(tr.position)).max()) for tr in scene.tracks
            if np.linalg.norm(tr.position - robot.position) <= focus_m]
    half = float(np.clip(max([0.0, *near]) + 1.5, min_half_width_m, max_half_width_m))
    header = 34
    img = np.full((size_px + header, size_px, 3), 255, np.uint8)
    view = _View(origin=np.zeros(2), scale=size_px / (2 * half), centre_px=(size_px / 2, header + size_px / 2))
    ppm = view.scale

    # Grid: 1 m lines, every 5 m darker, through the robot.
    for k in range(-math.ceil(half), math.ceil(half) + 1):
        col = GRID_MAJOR if k % 5 == 0 else GRID
        x = view.px(np.array([k, 0.0]))[0][0]
        y = view.px(np.array([0.0, k]))[0][1]
        cv2.line(img, (int(round(x)), header), (int(round(x)), header + size_px), col, 1)
        cv2.line(img, (0, int(round(y))), (size_px, int(round(y))), col, 1)

    # Obstacles.
    if len(scene.obstacles):
        obs = view.px(local(scene.obstacles))
        inside = (obs[:, 0] >= 0) & (obs[:, 0] < size_px) & (obs[:, 1] >= header) & (obs[:, 1] < header + size_px)
        for p in obs[inside][:: max(1, int(inside.sum() // 3000))]:
            cv2.circle(img, _ipt(p), max(1, int(ppm * 0.04)), OBSTACLE, -1)

    # Robot trail.
    if robot_trail is not None and len(robot_trail) >= 1:
        rt = np.asarray(robot_trail, dtype=float).reshape(-1, 3)
        rt = rt[rt[:, 0] >= scene.t - trail_s]
        pts = view.px(local(np.vstack([rt[:, 1:3], robot.position])))
        cv2.polylines(img, [pts.astype(np.int32)], False, _fade(ROBOT, 0.35), max(2, int(ppm * 0.06)), cv2.LINE_AA)

    radius = max(7.0, PERSON_RADIUS_M * ppm)
    font = float(np.clip(radius / 16, 0.45, 0.7))
    colours = person_colours(scene.track_ids)
    lo, hi = np.array([radius, header + radius]), np.array([size_px - radius, header + size_px - radius])
    # Trails first, then arrows and bodies, then labels placed clear of all of them.
    for tr in scene.tracks:
        pts, times = trails[tr.id]
        px = view.px(pts)
        for i in range(len(px) - 1):
            age = (scene.t - times[i]) / trail_s if i < len(times) else 0.0
            cv2.line(img, _ipt(px[i]), _ipt(px[i + 1]), _fade(colours[tr.id], 0.75 * float(np.clip(age, 0, 1))),
                     max(2, int(ppm * 0.07)), cv2.LINE_AA)
    labels = _Labels(img.shape)
    robot_px = view.px(np.zeros(2))[0]
    robot_size = max(14.0, ROBOT_SIZE_M * ppm)
    labels.block_circle(robot_px, robot_size * 0.75, person=False)
    placed: list[tuple[str, np.ndarray, np.ndarray | None]] = []
    for tr in scene.tracks:
        p = view.px(local(tr.position))[0]
        if np.all(p >= lo) and np.all(p <= hi):
            heading = None
            if tr.speed > 0.2:
                v = tr.velocity @ to_robot.T
                heading = np.array([v[0], -v[1]]) * ppm * ARROW_S
                cv2.arrowedLine(img, _ipt(p), _ipt(p + heading), BLACK, 2, cv2.LINE_AA, tipLength=0.3)
                labels.block_line(p, p + heading)
            _draw_body(img, p, radius, colours[tr.id])
            labels.block_circle(p, radius)
            placed.append((str(tr.id), p, heading))
        else:  # beyond the view: hollow at the border, with its distance
            q = np.clip(p, lo, hi)
            dist = float(np.linalg.norm(tr.position - robot.position))
            _draw_body(img, q, radius, colours[tr.id], hollow=True)
            labels.block_circle(q, radius)
            placed.append((f"{tr.id} ({dist:.0f} m away)", q, None))
    _draw_robot(img, robot_px, 0.0, robot_size)
    for text, p, heading in placed:
        labels.place(img, text, p, radius, font, heading)

    # Scale bar, header and legend.
    x0, y0 = 14, header + size_px - 16
    cv2.line(img, (x0, y0), (int(x0 + ppm), y0), BLACK, 3)
    _text(img, "1 m", (x0, y0 - 8), 0.5, BLACK, 1, box=True)
    head = f"t = {scene.t:.1f} s   top view, robot R faces right   grid 1 m   {len(scene.tracks)} people"
    _text(img, head, (8, 23), _fit(head, size_px - 16 - _label_width(label), 0.55), BLACK, 1)
    _label(img, label, 23)
    cv2.line(img, (0, header - 1), (size_px, header - 1), (120, 120, 120), 1)
    legend = [f"circle + number = person ID; line = its path over the last {trail_s:g} s (faded = older); "
              "arrow = walking direction"]
    if cv2.getTextSize(legend[0], FONT, 0.42, 1)[0][0] > size_px - 12:  # a narrow picture: two lines
        legend = legend[0].split("; ", 1)
    footer = np.full((8 + 20 * len(legend), size_px, 3), 255, np.uint8)
    for k, line in enumerate(legend):
        _text(footer, line, (6, 18 + 20 * k), _fit(line, size_px - 12, 0.42), BLACK, 1)
    img = np.vstack([img, footer])
    return img


# ---------------------------------------------------------------------------------------
# 2. Interaction space
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GridFrame:
    """The interaction space's frame recovered from its cell centres.

    ``grid(p)`` gives fractional (col, row) for odom points: cell (r, c) has centre at
    exactly (c, r). Axes come from neighbouring centres, so no frame convention is assumed.
    """

    c11: np.ndarray
    u: np.ndarray  # odom step from column c to c+1
    v: np.ndarray  # odom step from row r to r+1
    spacing_m: float

    @classmethod
    def of(cls, space: GridLike) -> GridFrame:
        n, m = space.n_cols, space.n_rows
        if n < 2 or m < 2:
            raise ValueError(f"interaction space of {m} x {n} cells is too small to draw")
        c11 = space.cell(1, 1).position
        u = space.cell(1, 2).position - c11
        v = space.cell(2, 1).position - c11
        return cls(c11=c11, u=u, v=v, spacing_m=float(np.linalg.norm(u)))

    def grid(self, p: np.ndarray) -> np.ndarray:
        d = np.asarray(p, dtype=float).reshape(-1, 2) - self.c11
        basis = np.column_stack([self.u, self.v])
        return 1.0 + np.linalg.solve(basis, d.T).T

    def direction(self, vec: np.ndarray) -> np.ndarray:
        """An odom vector in grid units (columns, rows)."""
        return np.linalg.solve(np.column_stack([self.u, self.v]), np.asarray(vec, dtype=float))


@dataclass(frozen=True)
class SpaceLayout:
    """Pixel layout of the interaction-space picture: cell size, margins, where a cell lies."""

    n_cols: int
    n_rows: int
    cell_px: float
    margin: int
    header: int

    @classmethod
    def of(cls, n_cols: int, n_rows: int, max_px: int = 760) -> SpaceLayout:
        cell_px = float(np.clip(min(max_px / n_cols, max_px / n_rows), 22, 64))
        return cls(n_cols, n_rows, cell_px, int(max(34, cell_px * 0.9)), 62)

    @property
    def width(self) -> int:
        return int(2 * self.margin + self.n_cols * self.cell_px)

    @property
    def height(self) -> int:
        return int(self.header + 2 * self.margin + self.n_rows * self.cell_px)

    def cell_box(self, row: int, col: int) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1) pixels of cell (row, col); row 1 is the bottom row."""
        x0 = int(round(self.margin + (col - 1) * self.cell_px))
        y0 = int(round(self.header + self.margin + (self.n_rows - row) * self.cell_px))
        return x0, y0, int(round(x0 + self.cell_px)), int(round(y0 + self.cell_px))


def render_space_image(
    scene: Scene,
    group: Group,
    space: GridLike,
    *,
    previous: Cell | None = None,
    max_px: int = 760,
    robot_trail: np.ndarray | None = None,
    trail_s: float = 4.0,
    label: str = "",
) -> np.ndarray:
    """The interaction-space picture (BGR) with labelled rows and columns.

    Every person drawn carries its trail (``Track.history`` over the last ``trail_s``) and
    the robot its own (``robot_trail``: (K, 3) rows of (t, x, y) in odom), as in the group
    picture; trails are clipped to the grid so they never cover the row and column numbers.
    ``label`` is written at the header's right (``EXAMPLE`` for the one-shot example).
    """
    n, m = space.n_cols, space.n_rows
    frame = GridFrame.of(space)
    lay = SpaceLayout.of(n, m, max_px)
    cell_px, margin, header, width, height = lay.cell_px, lay.margin, lay.header, lay.width, lay.height
    img = np.full((height, width, 3), 255, np.uint8)
    ox, oy = margin, header + margin  # top-left corner of the grid; column c's centre is at ox + (c - 0.5) cell_px

    def px(g: np.ndarray) -> np.ndarray:
        g = np.asarray(g, dtype=float).reshape(-1, 2)
        return np.column_stack([ox + (g[:, 0] - 0.5) * cell_px, oy + (m - g[:, 1] + 0.5) * cell_px])

    font = float(np.clip(cell_px / 48, 0.4, 0.75))
    # Cells.
    for row in range(1, m + 1):
        for col in range(1, n + 1):
            x0, y0, x1, y1 = lay.cell_box(row, col)
            if not space.is_safe(row, col):
                cv2.rectangle(img, (x0, y0), (x1, y1), UNSAFE_FILL, -1)
                k = int(cell_px * 0.18)
                cv2.line(img, (x0 + k, y0 + k), (x1 - k, y1 - k), UNSAFE_LINE, 1, cv2.LINE_AA)
                cv2.line(img, (x0 + k, y1 - k), (x1 - k, y0 + k), UNSAFE_LINE, 1, cv2.LINE_AA)
            cv2.rectangle(img, (x0, y0), (x1, y1), (170, 170, 170), 1)
    cv2.rectangle(img, (ox, oy), (int(ox + n * cell_px), int(oy + m * cell_px)), BLACK, 2)
    # Indices: columns above and below, rows left and right.
    for col in range(1, n + 1):
        cx = int(ox + (col - 0.5) * cell_px)
        _text(img, str(col), (cx, oy - margin // 2), font, BLACK, 1, centre=True)
        _text(img, str(col), (cx, oy + int(m * cell_px) + margin // 2), font, BLACK, 1, centre=True)
    for row in range(1, m + 1):
        cy = int(oy + (m - row + 0.5) * cell_px)
        _text(img, str(row), (margin // 2, cy), font, BLACK, 1, centre=True)
        _text(img, str(row), (width - margin // 2, cy), font, BLACK, 1, centre=True)
    lo = np.array([ox, oy], dtype=float)
    hi = np.array([ox + n * cell_px, oy + m * cell_px], dtype=float)

    def inside(p: np.ndarray, pad: float = 0.0) -> bool:
        return bool(np.all(p >= lo - pad) and np.all(p <= hi + pad))

    # Obstacles inside the grid (and its margin).
    if len(scene.obstacles):
        obs = px(frame.grid(scene.obstacles))
        keep = np.all((obs >= lo - margin * 0.6) & (obs <= hi + margin * 0.6), axis=1)
        for p in obs[keep]:
            cv2.circle(img, _ipt(p), max(2, int(cell_px * 0.07)), OBSTACLE, -1, cv2.LINE_AA)

    ppm = cell_px / frame.spacing_m
    radius = max(6.0, PERSON_RADIUS_M * ppm)
    members = [tr for tr in scene.tracks if tr.id in group.members]
    colours = person_colours(scene.track_ids)

    # Trails, on a layer copied back only inside the grid: the robot's, then other people's
    # (those drawn), then the members' on top.
    layer = img.copy()
    thick = max(2, int(round(cell_px * 0.08)))
    if robot_trail is not None and len(robot_trail):
        pts, ages = _trail_points(np.asarray(robot_trail, dtype=float), scene.robot.position, scene.t, trail_s)
        _draw_trail(layer, px(frame.grid(pts)), np.zeros_like(ages), _fade(ROBOT, 0.35), thick)
    for tr in sorted(scene.tracks, key=lambda tr: tr.id in group.members):
        is_member = tr.id in group.members
        if not is_member and not inside(px(frame.grid(tr.position))[0], radius):
            continue
        pts, ages = _trail_points(tr.history, tr.position, scene.t, trail_s)
        _draw_trail(layer, px(frame.grid(pts)), ages, colours[tr.id] if is_member else OTHER, thick)
    gx0, gy0, gx1, gy1 = int(lo[0]) + 1, int(lo[1]) + 1, int(hi[0]) - 1, int(hi[1]) - 1
    img[gy0:gy1, gx0:gx1] = layer[gy0:gy1, gx0:gx1]

    labels = _Labels(img.shape)
    labels.busy[:, :margin] = 1  # keep labels off the row numbers
    labels.busy[:, width - margin:] = 1
    labels.busy[: oy, :] = 1
    labels.busy[int(hi[1]):, :] = 1
    placed: list[tuple[str, np.ndarray]] = []
    for tr in scene.tracks:
        if tr.id in group.members:
            continue
        p = px(frame.grid(tr.position))[0]
        if inside(p, radius):
            _draw_body(img, p, radius, OTHER)
            labels.block_circle(p, radius)
            placed.append((str(tr.id), p))
    for tr in members:
        p = np.clip(px(frame.grid(tr.position))[0], lo - margin * 0.4, hi + margin * 0.4)
        _draw_body(img, p, radius, colours[tr.id])
        labels.block_circle(p, radius)
        placed.append((str(tr.id), p))
    rp = np.clip(px(frame.grid(scene.robot.position))[0], lo - margin * 0.4, hi + margin * 0.4)
    robot_dir = frame.direction(np.array([math.cos(scene.robot.yaw), math.sin(scene.robot.yaw)]))
    robot_size = max(12.0, ROBOT_SIZE_M * ppm)
    _draw_robot(img, rp, math.atan2(robot_dir[1], robot_dir[0]), robot_size)
    labels.block_circle(rp, robot_size * 0.75, person=False)
    if previous is not None and 1 <= previous.row <= m and 1 <= previous.col <= n:
        x0, y0, x1, y1 = lay.cell_box(previous.row, previous.col)
        cv2.rectangle(img, (x0 + 2, y0 + 2), (x1 - 2, y1 - 2), PREVIOUS, 3)
    for text, p in placed:
        labels.place(img, text, p, radius, font)

    # Header: time, shape, and the group's walking direction (mean member velocity) as an arrow.
    _text(img, f"t = {scene.t:.1f} s   {n} columns x {m} rows   cell {frame.spacing_m:g} m", (8, 22), 0.55)
    vel = np.mean([tr.velocity for tr in members], axis=0) if members else np.zeros(2)
    if np.linalg.norm(vel) > 0.15:
        d = frame.direction(vel)
        d = d / (np.linalg.norm(d) + 1e-9) * np.array([1.0, -1.0])  # grid units -> picture (y down)
        _text(img, "group walks", (8, 48), 0.55)
        a = np.array([150.0, 42.0])
        cv2.arrowedLine(img, _ipt(a - d * 16), _ipt(a + d * 16), BLACK, 4, cv2.LINE_AA, tipLength=0.4)
    else:
        _text(img, "group stands still", (8, 48), 0.55)
    _label(img, label, 48)
    cv2.line(img, (0, header - 1), (width, header - 1), (120, 120, 120), 1)
    footer = np.full((FOOTER_PX, width, 3), 255, np.uint8)
    _text(footer, "red X = unsafe cell   green box = previous cell   R = robot", (6, 16), 0.42)
    _text(footer, "coloured = group member   grey = other person   black dots = obstacle", (6, 36), 0.42)
    _text(footer, f"line = path over the last {trail_s:g} s (faded = older)", (6, 56), 0.42)
    return np.vstack([img, footer])
