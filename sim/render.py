"""Top-down drawings of an episode with OpenCV: the static map, people, the robot, trajectories.

One drawing module serves both the summary plot (like the paper's motion figure: people
coloured by group, time markers, the robot's path) and the video frames, so that they look
alike. Colours are BGR. Companion members get shades of blue/teal/violet, people outside the
companion group (passers-by, a member after leaving) orange/brown, and the robot red.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike

from bt_companion.sim.scenario import BoxObstacle, Scenario
from bt_companion.sim.world import PERSON_DEPTH_M, PERSON_SHOULDER_M, ROBOT_LENGTH_M, ROBOT_WIDTH_M, box_corners

COMPANION_COLOURS = [(200, 90, 20), (150, 150, 0), (170, 40, 130), (220, 150, 60), (90, 120, 0), (210, 60, 180)]
OTHER_COLOURS = [(0, 130, 240), (30, 90, 170), (60, 160, 230), (20, 60, 120)]
ROBOT_COLOUR = (30, 30, 220)
OBSTACLE_COLOUR = (150, 150, 150)
GRID_COLOUR = (235, 235, 235)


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

    def person(self, img: np.ndarray, x: float, y: float, yaw: float, colour, label: str | None = None) -> None:
        c = self.px([[x, y]])[0]
        axes = (max(1, int(0.5 * PERSON_DEPTH_M * self.s)), max(1, int(0.5 * PERSON_SHOULDER_M * self.s)))
        cv2.ellipse(img, tuple(c), axes, -math.degrees(yaw), 0, 360, colour, -1, cv2.LINE_AA)
        nose = self.px([[x + 0.25 * math.cos(yaw), y + 0.25 * math.sin(yaw)]])[0]
        cv2.line(img, tuple(c), tuple(nose), (40, 40, 40), 1, cv2.LINE_AA)
        if label:
            cv2.putText(img, label, (int(c[0]) + axes[1] + 2, int(c[1]) - axes[1]), cv2.FONT_HERSHEY_SIMPLEX,
                        0.4, (20, 20, 20), 1, cv2.LINE_AA)

    def polyline(self, img: np.ndarray, xy: np.ndarray, colour, thickness: int = 2) -> None:
        if len(xy) >= 2:
            cv2.polylines(img, [self.px(xy)], False, colour, thickness, cv2.LINE_AA)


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
