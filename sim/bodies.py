"""People's bodies as a LiDAR sees them: legs, torso, shoulders, head and arms, sized per person, swinging as they walk.

Why articulated bodies: a detector that only ever saw one upright cylinder per person learns
"a post of about 1.75 m" and cannot tell a lamp post or a bin from a person. A real body
has a width profile over height (two legs, a wider torso, shoulders wider still with the
arms beside them, a narrow neck, a head) and, when walking, legs and arms that swing apart
and together. Every part here is a capsule (a segment and a radius; the head is a sphere,
a segment of length 0), because the LiDAR's closed-form caster meets a capsule in a dozen
numpy operations (``sim/ray_primitives.py``).

Proportions are fractions of stature H, after Drillis & Contini (1966) as drawn in Winter,
*Biomechanics and Motor Control of Human Movement* (4th ed., 2009, Fig. 4.1): hip (greater
trochanter) 0.530 H, shoulder (acromion) 0.818 H, chin 0.870 H (so the head is 0.130 H
tall), fingertip of the hanging arm 0.377 H. Widths are fractions of the shoulder
half-width ``w`` (``radius_m``: half the width across the arms, 0.225 m for the default
body, the simulator's earlier 0.45 m wide, 1.73 m tall person): the arms' outer edges and the
shoulder capsule's ends are at ``w``, the torso (two upright capsules side by side, the
rounded oblong cross-section of the old body, ~0.31 x 0.25 m by default) fills the width
between the arms up to the shoulder line, the legs span about the hip width, and a 0.11 m
neck joins the shoulders to the head, so the body narrows above the shoulders as a real one
does. Adult fractions are used for children too (a child's head is relatively larger: a
known simplification). Seen from the side a body is far less stepped than from the front:
its head (~0.21 m long) is nearly as deep as its chest (~0.25 m).

Gait: the phase advances with the distance walked, one cycle per stride of
``STRIDE_PER_HEIGHT`` x H (about 0.8 H at preferred speed, Grieve & Gear 1966); each leg
swings about its hip by ``+-A sin(phase)`` (the two legs in antiphase), each arm about its
shoulder opposite to the leg on its side, by ``ARM_SWING_RATIO`` x A. The amplitude A is a
smooth function of walking speed, 0 at rest and flat there (so the small drift of a
standing person shows no swing), ~19 deg of hip flexion at 1.1 m/s (Winter: +-20 deg at
natural cadence). Everything is vectorised over people: 12+ people are posed every 0.1 s.

The body frame is x forward (the person's heading), y to their left, z up from the ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: The default body (no ``height_m``/``radius_m`` in the scenario): the simulator's person so far.
DEFAULT_HEIGHT_M = 1.73
DEFAULT_RADIUS_M = 0.225
#: Allowed sizes (the scenario reader checks them): small children to very tall adults.
MIN_HEIGHT_M, MAX_HEIGHT_M = 0.8, 2.4
MIN_RADIUS_M, MAX_RADIUS_M = 0.08, 0.4

# Heights as fractions of stature (Drillis & Contini 1966, Winter 2009 Fig. 4.1)
HIP_Z = 0.530
SHOULDER_Z = 0.818
CROTCH_Z = 0.48  # the bottom of the trunk, a little under the hip joints
FINGERTIP_Z = 0.377
HEAD_RADIUS = 0.105 / DEFAULT_HEIGHT_M  # the old body's 0.105 m head sphere (breadth ~0.16-0.2 m)
# Widths as fractions of the shoulder half-width w
LEG_RADIUS = 0.07 / DEFAULT_RADIUS_M  # 0.07 m: a leg's mean over thigh, knee and calf
LEG_Y = 0.09 / DEFAULT_RADIUS_M  # hip joints +-0.09 m: the legs span ~0.32 m, the hip width 0.191 H (Winter)
ARM_RADIUS = 0.19
TORSO_RADIUS = 0.55  # half the torso's depth: 0.25 m by default (chest depth, ANSUR II men ~0.25, women ~0.23 m)
TORSO_Y = 0.14  # centres of the two torso capsules: width 2 (TORSO_Y + TORSO_RADIUS) w, ~0.31 m
SHOULDER_RADIUS = 0.25
SHOULDER_AXIS_Z = 0.79  # the shoulder capsule's axis (its top at ~0.82 H, the acromion) and the arms' pivots
NECK_RADIUS = 0.055 / DEFAULT_RADIUS_M  # a 0.11 m neck from the shoulder axis to the head's centre

# Gait
STRIDE_PER_HEIGHT = 0.8
MAX_SWING_RAD = 0.5
SWING_SPEED_MPS = 0.8  # the speed at which the swing is half its maximum
ARM_SWING_RATIO = 0.8

PART_NAMES = ("left_leg", "right_leg", "torso_left", "torso_right", "shoulders", "left_arm", "right_arm", "head",
              "neck")
N_PARTS = len(PART_NAMES)


def radius_for_height(height_m: float | np.ndarray) -> float | np.ndarray:
    """The shoulder half-width of a body of that height when none is given: in proportion, 0.225 m at 1.73 m.

    Written as ``R0 * (h / H0)`` so that the default height gives the default radius to the bit.
    """
    return DEFAULT_RADIUS_M * (height_m / DEFAULT_HEIGHT_M)


def resolve_size(height_m: float | None, radius_m: float | None) -> tuple[float, float]:
    """(height, shoulder half-width) of a person: the given values, else the defaults (radius from height)."""
    h = DEFAULT_HEIGHT_M if height_m is None else float(height_m)
    r = float(radius_for_height(h)) if radius_m is None else float(radius_m)
    return h, r


def swing_amplitude(speed_mps: np.ndarray | float) -> np.ndarray:
    """Hip swing amplitude (rad) at a walking speed: ``A_max x^2 / (1 + x^2)``, x = v / SWING_SPEED_MPS.

    Smooth, 0 at rest with zero slope (a standing person's drift of a few cm/s swings nothing
    visible), half of ``MAX_SWING_RAD`` at 0.8 m/s, ~0.33 rad (19 deg) at 1.1 m/s, saturating
    for a run.
    """
    x2 = (np.asarray(speed_mps, dtype=float) / SWING_SPEED_MPS) ** 2
    return MAX_SWING_RAD * x2 / (1.0 + x2)


def advance_phase(phase: np.ndarray, distance_m: np.ndarray, height_m: np.ndarray) -> np.ndarray:
    """The gait phase after walking ``distance_m``: one cycle (2 pi) per stride of STRIDE_PER_HEIGHT x height."""
    return (phase + (2.0 * math.pi / STRIDE_PER_HEIGHT) * distance_m / height_m) % (2.0 * math.pi)


@dataclass(frozen=True)
class BodyParts:
    """Each person's parts as capsules in the body frame: segment ends (a, b) and radius, arrays (P, N_PARTS).

    A sphere is a capsule with a == b (the head). Part k is ``PART_NAMES[k]``.
    """

    radius: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    az: np.ndarray
    bx: np.ndarray
    by: np.ndarray
    bz: np.ndarray

    def reach(self) -> np.ndarray:
        """Each body's bounding radius about its vertical axis (P,): the farthest any part reaches out.

        Exact for capsules: the farthest point of a capsule from an axis lies on one of its end balls.
        Computed once per instance (a scan asks twice) and read-only, as the parts are immutable.
        """
        cached = self.__dict__.get("_reach")
        if cached is None:
            ra = np.hypot(self.ax, self.ay)
            rb = np.hypot(self.bx, self.by)
            cached = (np.maximum(ra, rb) + self.radius).max(axis=1)
            cached.flags.writeable = False
            object.__setattr__(self, "_reach", cached)
        return cached

    def top(self) -> np.ndarray:
        """Each body's highest point (P,)."""
        return (np.maximum(self.az, self.bz) + self.radius).max(axis=1)

    def z_range(self) -> tuple[np.ndarray, np.ndarray]:
        """The lowest and highest point of each part, (P, N_PARTS) each: the LiDAR's height bands."""
        return np.minimum(self.az, self.bz) - self.radius, np.maximum(self.az, self.bz) + self.radius


@dataclass(frozen=True)
class Bodies:
    """Sizes and gait state of P people, arrays (P,): what poses their parts.

    ``height_m`` is the top of the head, ``half_width_m`` the shoulder half-width (the
    scenario's ``radius_m``), ``phase`` the gait phase (rad), ``swing`` the hip swing
    amplitude (rad; 0 standing).
    """

    height_m: np.ndarray
    half_width_m: np.ndarray
    phase: np.ndarray
    swing: np.ndarray

    @staticmethod
    def standard(n: int) -> Bodies:
        """n default bodies, standing."""
        return Bodies(np.full(n, DEFAULT_HEIGHT_M), np.full(n, DEFAULT_RADIUS_M), np.zeros(n), np.zeros(n))

    def __len__(self) -> int:
        return len(self.height_m)

    def take(self, idx: np.ndarray) -> Bodies:
        """The bodies ``idx`` selects."""
        return Bodies(self.height_m[idx], self.half_width_m[idx], self.phase[idx], self.swing[idx])

    def at_rest(self) -> Bodies:
        """The same bodies standing (no swing): the pose Bullet's fixed shapes have."""
        return Bodies(self.height_m, self.half_width_m, self.phase, np.zeros(len(self.height_m)))

    def parts(self) -> BodyParts:
        """Every part of every body in the body frame (module docstring)."""
        return body_parts(self.height_m, self.half_width_m, self.phase, self.swing)


def body_parts(height_m: np.ndarray, half_width_m: np.ndarray, phase: np.ndarray, swing: np.ndarray) -> BodyParts:
    """The capsules of P bodies of those sizes in that gait state (all arrays (P,)), in the body frame."""
    h = np.asarray(height_m, dtype=float)[:, None]
    w = np.asarray(half_width_m, dtype=float)[:, None]
    n = h.shape[0]
    s = (np.asarray(swing, dtype=float) * np.sin(np.asarray(phase, dtype=float)))[:, None]
    zeros = np.zeros((n, 1))

    r_leg, r_arm, r_torso, r_sh = LEG_RADIUS * w, ARM_RADIUS * w, TORSO_RADIUS * w, SHOULDER_RADIUS * w
    r_head = HEAD_RADIUS * h
    hip_z, sh_z = HIP_Z * h, SHOULDER_AXIS_Z * h
    # legs: from the hip joint down to a foot ball touching the ground at rest, turned by +-s about the hip
    leg_len = hip_z - r_leg
    leg_angle = np.concatenate([s, -s], axis=1)  # left, right: antiphase
    # arms: hanging from the shoulder to the fingertips' height at rest, opposite to the leg on their side
    arm_len = np.maximum((SHOULDER_AXIS_Z - FINGERTIP_Z) * h - r_arm, 0.0)
    arm_angle = -ARM_SWING_RATIO * leg_angle
    # torso: two upright capsules from the crotch to the shoulder line, which their tops round off
    torso_hi = np.maximum(SHOULDER_Z * h - r_torso, CROTCH_Z * h)
    torso_lo = np.minimum(CROTCH_Z * h + r_torso, torso_hi)
    head_z = h - r_head  # the top of the head is exactly at the height

    ty, ly, ay_ = TORSO_Y * w, LEG_Y * w, w - r_arm
    sh_y = w - r_sh
    one = np.ones((1, 2))
    r_neck = np.minimum(NECK_RADIUS * w, 0.6 * r_head)  # never wider than the head, nor above it
    radius = np.concatenate([r_leg * one, r_torso * one, r_sh, r_arm * one, r_head, r_neck], axis=1)
    ax = np.zeros((n, N_PARTS))
    ay = np.concatenate([ly, -ly, ty, -ty, -sh_y, ay_, -ay_, zeros, zeros], axis=1)
    az = np.concatenate([hip_z, hip_z, torso_lo, torso_lo, sh_z, sh_z, sh_z, head_z, sh_z], axis=1)
    bx = np.concatenate([leg_len * np.sin(leg_angle), zeros, zeros, zeros, arm_len * np.sin(arm_angle), zeros,
                         zeros], axis=1)
    by = np.concatenate([ly, -ly, ty, -ty, sh_y, ay_, -ay_, zeros, zeros], axis=1)
    bz = np.concatenate([hip_z - leg_len * np.cos(leg_angle), torso_hi, torso_hi, sh_z,
                         sh_z - arm_len * np.cos(arm_angle), head_z, np.maximum(head_z, sh_z)], axis=1)
    return BodyParts(radius=radius, ax=ax, ay=ay, az=az, bx=bx, by=by, bz=bz)
