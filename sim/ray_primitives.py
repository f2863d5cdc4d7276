"""Exact first-hit distances of LiDAR rays against the sim's primitive shapes, in closed form.

Why not Bullet: every body in the world is an upright box, an upright cylinder, a capsule
(upright, or tilted: a swinging leg or arm) or a sphere, and for these the first point a ray
meets is a quadratic or a slab test. pybullet's ``rayTestBatch`` runs a convex cast per ray and body (3-15 us each, the
larger part of an episode's CPU time with the 20k-ray LiDAR), and returns one Python tuple a
ray. Here a few hundred rays against one shape are a dozen numpy operations.

All rays start at one sensor point ``(x, y, z)``. A ray is given by its horizontal unit
direction ``(ca, sa)`` and its slope ``tn`` (the tangent of its elevation), and distances
are *horizontal*: the ray's point at ``h`` is ``(x + h ca, y + h sa, z + h tn)`` (its slant
range is ``h / cos(elevation)``). Each function returns, per ray, the horizontal distance at
which the ray enters the shape, ``inf`` where it misses it or where it starts inside (a
sensor inside a body sees out of it, as Bullet's ray test does).
"""

from __future__ import annotations

import numpy as np

_INF = np.inf


def _slab(o: float | np.ndarray, d: np.ndarray, lo: float | np.ndarray,
          hi: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The interval of h on which ``o + h d`` lies in [lo, hi] (empty: lo > hi); d may be 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    inside = (o >= lo) & (o <= hi)
    flat = d == 0.0
    a = np.where(flat, np.where(inside, -_INF, _INF), np.minimum(t1, t2))
    b = np.where(flat, np.where(inside, _INF, -_INF), np.maximum(t1, t2))
    return a, b


def _entry(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The entry distance of an interval [a, b] met from h = 0 (inf: missed, or started inside)."""
    return np.where((a <= b) & (a > 0.0), a, _INF)


def upright_box(x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray, tn: np.ndarray, cx: float,
                cy: float, hx: float, hy: float, yaw: float, z_lo: float, z_hi: float) -> np.ndarray:
    """Rays into a box with footprint centre (cx, cy), half sizes (hx, hy), heading yaw, z in [z_lo, z_hi]."""
    cb, sb = np.cos(yaw), np.sin(yaw)
    ox, oy = (x - cx) * cb + (y - cy) * sb, (cx - x) * sb + (y - cy) * cb  # the sensor in the box frame
    ax, bx = _slab(ox, ca * cb + sa * sb, -hx, hx)
    ay, by = _slab(oy, sa * cb - ca * sb, -hy, hy)
    az, bz = _slab(z, tn, z_lo, z_hi)
    return _entry(np.maximum(np.maximum(ax, ay), az), np.minimum(np.minimum(bx, by), bz))


def cylinder_entry(dx: np.ndarray, dy: np.ndarray, z: float, ca: np.ndarray, sa: np.ndarray, tn: np.ndarray,
                    radius: float | np.ndarray, z_lo: float | np.ndarray, z_hi: float | np.ndarray) -> np.ndarray:
    """Entry into upright cylinders whose axes lie at (dx, dy) from the sensor; all arguments broadcast."""
    along = dx * ca + dy * sa  # horizontal distance to the ray's closest approach to the axis
    perp = dx * sa - dy * ca
    w2 = radius * radius - perp * perp
    w = np.sqrt(np.maximum(w2, 0.0))
    a, b = np.where(w2 >= 0.0, along - w, _INF), np.where(w2 >= 0.0, along + w, -_INF)
    az, bz = _slab(z, tn, z_lo, z_hi)
    return _entry(np.maximum(a, az), np.minimum(b, bz))


def sphere_entry(dx: np.ndarray, dy: np.ndarray, dz: float | np.ndarray, ca: np.ndarray, sa: np.ndarray,
                  tn: np.ndarray, radius: float | np.ndarray) -> np.ndarray:
    """Entry into spheres centred (dx, dy, dz) from the sensor; all arguments broadcast.

    |h v - d|^2 = r^2 with v = (ca, sa, tn): a quadratic in h whose smaller root is the entry.
    """
    qa = 1.0 + tn * tn
    qb = dx * ca + dy * sa + dz * tn  # minus half the linear coefficient
    qc = dx * dx + dy * dy + dz * dz - radius * radius
    disc = qb * qb - qa * qc
    root = np.sqrt(np.maximum(disc, 0.0))
    a = np.where(disc >= 0.0, (qb - root) / qa, _INF)
    b = np.where(disc >= 0.0, (qb + root) / qa, -_INF)
    return _entry(a, b)


def upright_cylinders(x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray, tn: np.ndarray,
                      cx: np.ndarray, cy: np.ndarray, radius: np.ndarray, z_lo: np.ndarray,
                      z_hi: np.ndarray) -> np.ndarray:
    """Rays (k,) into each of C upright cylinders (centres cx, cy, radius, z in [z_lo, z_hi], all (C,)): (C, k)."""
    return cylinder_entry((cx - x)[:, None], (cy - y)[:, None], z, ca, sa, tn, radius[:, None], z_lo[:, None],
                           z_hi[:, None])


def spheres(x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray, tn: np.ndarray, cx: np.ndarray,
            cy: np.ndarray, cz: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Rays (k,) into each of C spheres (centres cx, cy, cz, radius, all (C,)): (C, k)."""
    return sphere_entry((cx - x)[:, None], (cy - y)[:, None], (cz - z)[:, None], ca, sa, tn, radius[:, None])


def upright_capsules(x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray, tn: np.ndarray,
                     cx: np.ndarray, cy: np.ndarray, radius: np.ndarray, z_lo: np.ndarray,
                     z_hi: np.ndarray) -> np.ndarray:
    """Rays (k,) into each of C upright capsules (core segment at (cx, cy) from z_lo to z_hi): (C, k).

    A capsule is the union of the cylinder round its core and the balls at the core's ends; a
    ray from outside enters the union where it enters the first of the three. A sphere is a
    capsule with z_lo == z_hi.
    """
    body = upright_cylinders(x, y, z, ca, sa, tn, cx, cy, radius, z_lo, z_hi)
    low = spheres(x, y, z, ca, sa, tn, cx, cy, z_lo, radius)
    high = spheres(x, y, z, ca, sa, tn, cx, cy, z_hi, radius)
    return np.minimum(body, np.minimum(low, high))


def nearest_capsule_entry(x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray, tn: np.ndarray,
                          cx: np.ndarray, cy: np.ndarray, radius: np.ndarray, z_lo: np.ndarray,
                          z_hi: np.ndarray) -> np.ndarray:
    """Rays (k,) into the union of C upright capsules (spheres where z_lo == z_hi): the nearest entry, (k,).

    The same as ``upright_capsules(...).min(axis=0)``, in two array passes (one for the
    cylinders, one for all the end balls) rather than three per capsule: a person is made of
    five primitives, and this runs once per person per scan.
    """
    long = z_hi > z_lo
    balls_x = np.concatenate([cx, cx[long]])
    balls_y = np.concatenate([cy, cy[long]])
    balls_z = np.concatenate([z_lo, z_hi[long]])
    balls_r = np.concatenate([radius, radius[long]])
    h = spheres(x, y, z, ca, sa, tn, balls_x, balls_y, balls_z, balls_r).min(axis=0)
    if long.any():
        h = np.minimum(h, upright_cylinders(x, y, z, ca, sa, tn, cx[long], cy[long], radius[long], z_lo[long],
                                            z_hi[long]).min(axis=0))
    return h


def capsule_entry(ax: np.ndarray, ay: np.ndarray, az: np.ndarray, ex: np.ndarray, ey: np.ndarray, ez: np.ndarray,
                  ca: np.ndarray, sa: np.ndarray, tn: np.ndarray, radius: float | np.ndarray,
                  inside: float = _INF) -> np.ndarray:
    """Entry into capsules of any orientation: core segments from A = (ax, ay, az) (from the sensor) to A + E.

    All arguments broadcast; E = (ex, ey, ez) may be zero (a sphere). ``inside`` is returned
    where the ray starts inside the capsule (inf by default, as the other entries do).

    With the ray ``p(h) = h v``, ``v = (ca, sa, tn)``, ``m = -A`` (the sensor from A), the
    axial coordinate is ``y(h) = (m + h v).E`` (0 at A, ``E.E`` at the far end) and the squared
    distance from the infinite axis times ``E.E`` is the quadratic
    ``a h^2 + 2 b h + c`` with ``a = |E|^2 |v|^2 - (v.E)^2``, ``b = |E|^2 (m.v) - (v.E)(m.E)``,
    ``c = |E|^2 (|m|^2 - r^2) - (m.E)^2``. The capsule is the finite cylinder round the segment
    and the two end balls:
    - from outside the infinite cylinder (c > 0), the ray first meets the capsule on the
      cylinder's side if it enters it there with 0 <= y <= E.E; if it enters the infinite
      cylinder beyond an end, the capsule's first point is on that end's ball (a point of the
      capsule beyond an end is nearer that end than the other, and from there the finite part
      is reached only through that end's cap disc, which lies in the ball); a ray that misses
      the infinite cylinder, or is parallel to the axis, misses the capsule;
    - from inside the infinite cylinder (c <= 0), beyond an end (y(0) < 0 or > E.E), the same
      argument leaves only that end's ball; between the ends the ray starts inside.
    So one sphere test a ray suffices, not two.
    """
    mx, my, mz = -ax, -ay, -az
    ee = ex * ex + ey * ey + ez * ez
    ve = ca * ex + sa * ey + tn * ez
    me = mx * ex + my * ey + mz * ez
    mv = mx * ca + my * sa + mz * tn
    vv = 1.0 + tn * tn
    r2 = radius * radius
    mm = mx * mx + my * my + mz * mz
    qa = ee * vv - ve * ve
    qb = ee * mv - ve * me
    qc = ee * (mm - r2) - me * me
    disc = qb * qb - qa * qc
    outside = qc > 0.0
    crosses = outside & (disc >= 0.0) & (qa > 1e-12 * ee * vv)  # meets the infinite cylinder, not parallel to it
    with np.errstate(divide="ignore", invalid="ignore"):
        h_side = (-qb - np.sqrt(np.maximum(disc, 0.0))) / qa
    y_side = me + h_side * ve
    on_side = crosses & (y_side >= 0.0) & (y_side <= ee) & (h_side > 0.0)
    # the one end ball that can be met first: by where the ray enters the infinite cylinder, or
    # (from inside it) by where it starts
    y_end = np.where(outside, y_side, me)
    far = y_end > 0.0  # beyond the far end (or on the side; then unused)
    cx, cy, cz = np.where(far, ax + ex, ax), np.where(far, ay + ey, ay), np.where(far, az + ez, az)
    sb = cx * ca + cy * sa + cz * tn
    sc = cx * cx + cy * cy + cz * cz - r2
    sdisc = sb * sb - vv * sc
    h_ball = (sb - np.sqrt(np.maximum(sdisc, 0.0))) / vv
    beyond_end = (me < 0.0) | (me > ee) | (ee == 0.0)  # from inside the infinite cylinder (a sphere: always)
    ball_ok = (sdisc >= 0.0) & (h_ball > 0.0) & (sc > 0.0) & np.where(outside, crosses, beyond_end)
    h = np.where(on_side, h_side, np.where(ball_ok, h_ball, _INF))
    if inside != _INF:  # the sensor's squared distance to the segment, against r^2
        far_end = (mx - ex) ** 2 + (my - ey) ** 2 + (mz - ez) ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            dist2 = np.where(me <= 0.0, mm, np.where(me >= ee, far_end, mm - me * me / ee))
        h = np.where(dist2 <= r2, inside, h)
    return h
