"""A synthetic crowd for the grouping tests: independent walkers in two opposite streams, groups among them.

Why synthetic: the failure to guard against is a dense crowd chaining into big groups, and
the two ETH sequences are sparse; a crowd of known truth and any density is built here from
plain kinematics, with each track's history as a tracker hands it to the reasoner. Walking
speeds are Weidmann's (1993: mean 1.34 m/s, spread 0.26 m/s). A pedestrian's velocity is not
constant: it wanders about its mean (an Ornstein-Uhlenbeck process, 0.12 m/s over about 4 s),
each stranger on their own, while a group shares one wander -- they slow down, speed up and
turn together, which is what tells companions from strangers who happen to keep pace.
"""

from __future__ import annotations

import numpy as np

from bt_companion.model import RobotState, Scene, Track

WANDER_MPS = 0.12  # how far a walker's velocity wanders from its mean (m/s)
WANDER_S = 4.0  # over how long (s)


def crowd_scene(seed: int, walkers: int = 40, group_sizes: tuple[int, ...] = (2, 2, 3, 3, 4, 5),
                area: tuple[float, float] = (20.0, 10.0), history_s: float = 20.0, rate_hz: float = 2.5,
                noise_m: float = 0.05) -> tuple[Scene, list[frozenset[int]]]:
    """A scene at t = ``history_s`` with ``walkers`` independent people and the groups; and the true partition.

    Everyone is inside ``area`` (metres, centred on the origin) at the end; walkers go +x or
    -x (half each) with their own speed and a slight sideways drift; a group walks abreast
    at one velocity, 0.6-0.9 m between neighbours, each member with their own small sway.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, history_s + 1e-9, 1.0 / rate_hz)
    tracks: list[Track] = []
    truth: list[frozenset[int]] = []

    def wander() -> np.ndarray:
        """(K, 2) velocity deviations about the mean: an OU process, sd ``WANDER_MPS``, time constant ``WANDER_S``."""
        dt = 1.0 / rate_hz
        a = np.exp(-dt / WANDER_S)
        out = np.zeros((len(t), 2))
        out[0] = rng.normal(0.0, WANDER_MPS, 2)
        for k in range(1, len(t)):
            out[k] = a * out[k - 1] + rng.normal(0.0, WANDER_MPS * np.sqrt(1 - a * a), 2)
        return out

    def add(pid: int, end: np.ndarray, vel: np.ndarray, sway: float, dev: np.ndarray) -> None:
        v_t = vel[None, :] + dev  # (K, 2)
        step = np.vstack([np.zeros((1, 2)), 0.5 * (v_t[1:] + v_t[:-1]) / rate_hz])
        xy = np.cumsum(step, axis=0)
        xy = xy - xy[-1] + end[None, :]  # ends at ``end``
        phase = rng.uniform(0, 2 * np.pi)
        normal = np.array([-vel[1], vel[0]]) / max(float(np.linalg.norm(vel)), 1e-9)
        xy = xy + sway * np.sin(2 * np.pi * t / 1.1 + phase)[:, None] * normal[None, :]  # gait sway
        xy = xy + rng.normal(0.0, noise_m, xy.shape)
        hist = np.column_stack([t, xy])
        v = (hist[-1, 1:] - hist[-2, 1:]) * rate_hz
        tracks.append(Track(id=pid, t=float(t[-1]), x=float(xy[-1, 0]), y=float(xy[-1, 1]), vx=float(v[0]),
                            vy=float(v[1]), history=hist))

    half = np.array(area) / 2
    placed: list[np.ndarray] = []  # end positions so far: nobody stands inside anyone

    def free(points: np.ndarray, clearance: float) -> bool:
        if not placed:
            return True
        return float(np.min(np.linalg.norm(np.vstack(placed)[None] - points[:, None], axis=2))) >= clearance

    def draw(offsets: np.ndarray, margin: float, clearance: float) -> np.ndarray:
        for _ in range(1000):
            spot = rng.uniform(-half + margin, half - margin)[None, :] + offsets
            if free(spot, clearance):
                return spot
        raise ValueError(f"no free spot for {len(offsets)} more people in {area} m: make the area bigger")

    pid = 1
    for size in group_sizes:  # groups first, apart from each other (two groups side by side are one stream)
        direction = 1.0 if rng.random() < 0.5 else -1.0
        speed = float(np.clip(rng.normal(1.2, 0.15), 0.7, 1.6))
        vel = np.array([direction * speed, rng.normal(0.0, 0.05)])
        gaps = np.cumsum(np.r_[0.0, rng.uniform(0.6, 0.9, size - 1)])
        spots = draw(np.column_stack([np.zeros(size), gaps - gaps.mean()]), 1.5, 1.5)
        members = set()
        shared = wander()
        for spot in spots:
            add(pid, spot, vel, sway=0.03, dev=shared + rng.normal(0.0, 0.02, 2))
            members.add(pid)
            pid += 1
        placed.append(spots)
        truth.append(frozenset(members))
    for k in range(walkers):
        direction = 1.0 if k % 2 == 0 else -1.0
        speed = float(np.clip(rng.normal(1.34, 0.26), 0.6, 2.0))
        vel = np.array([direction * speed, rng.normal(0.0, 0.08)])
        spot = draw(np.zeros((1, 2)), 0.0, 0.6)
        add(pid, spot[0], vel, sway=0.03, dev=wander())
        placed.append(spot)
        truth.append(frozenset({pid}))
        pid += 1
    robot = RobotState(t=float(t[-1]), x=0.0, y=0.0, yaw=0.0)
    return Scene(t=float(t[-1]), robot=robot, tracks=tuple(tracks)), truth
