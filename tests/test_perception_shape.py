"""The shape evidence of bt_companion.perception.shape: head step, top in view, shadows, scan memory."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom

from bt_companion.perception.shape import (
    HEAD_BAND,
    TORSO_BAND,
    ScanMemory,
    ShadowTest,
    head_step_evidence,
    head_step_evidence_many,
    logistic,
    top_in_view,
    tops_in_view,
    wrap_pi,
)

SENSOR_Z = 0.4
RATIO = (0.3, 0.8)  # the detector's default head_width_min/max
FOV_UP = 52.0


def _elev(z: np.ndarray | float, range_m: float) -> np.ndarray:
    return np.arctan2(np.asarray(z, dtype=float) - SENSOR_Z, range_m)


def _profile(range_m: float, top_m: float, head_ratio: float, rings: int = 400,
             per_ring: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Heights and return counts of a column sampled on an even grid of elevation angles.

    Each ring gets ``per_ring`` returns on the torso and ``head_ratio`` of that on the head
    (the top ``1 - HEAD_BAND[0]`` of the column): counts proportional to width, as a
    LiDAR sampling a surface evenly in azimuth gives.
    """
    el = np.linspace(float(_elev(0.15, range_m)), float(_elev(top_m, range_m)), rings)
    z = SENSOR_Z + range_m * np.tan(el)
    head = z >= HEAD_BAND[0] * z.max()
    counts = np.where(head, head_ratio * per_ring, per_ring).astype(float)
    return z, counts


def _random_column(rng: np.random.Generator, range_m: float, top_m: float, n: int,
                   head_ratio: float = 1.0) -> np.ndarray:
    """Heights of ``n`` returns drawn uniformly in elevation angle (as a LiDAR samples) from a column.

    With ``head_ratio`` < 1 the top ``1 - HEAD_BAND[0]`` of the column keeps each return with
    that probability: a head narrower than the body under it.
    """
    el = rng.uniform(float(_elev(0.15, range_m)), float(_elev(top_m, range_m)), n)
    z = SENSOR_Z + range_m * np.tan(el)
    keep = (z < HEAD_BAND[0] * top_m) | (rng.random(n) < head_ratio)
    return z[keep]


# -- head_step_evidence ----------------------------------------------------------------

@pytest.mark.parametrize("range_m", [1.5, 4.0, 8.0])
def test_a_person_like_profile_is_evidence_for_a_person_and_a_uniform_column_against(range_m):
    z, person_counts = _profile(range_m, 1.75, head_ratio=1.0 / 3.0)
    _, column_counts = _profile(range_m, 1.75, head_ratio=1.0)
    assert head_step_evidence(z, range_m, SENSOR_Z, RATIO, weights=person_counts) > 10.0
    # weaker: the nearest person hypothesis (a head 0.8 as wide) is not far from a uniform column
    assert head_step_evidence(z, range_m, SENSOR_Z, RATIO, weights=column_counts) < -1.0


def test_the_evidence_is_the_binomial_log_likelihood_ratio_of_the_head_band_share():
    """Head and torso counts, the bands' spans in elevation, and the fitted ratio, computed here independently."""
    range_m, top = 3.0, 1.6
    # legs, hips, torso band (0.96-1.28 m), neck (between the bands), head band (from 1.424 m)
    z = np.array([0.3, 0.9, 0.97, 1.0, 1.05, 1.1, 1.2, 1.25, 1.35, 1.45, 1.5, 1.6])
    w = np.array([5.0, 4.0, 3.0, 2.0, 2.0, 3.0, 1.0, 3.0, 7.0, 1.0, 1.0, 2.0])
    head = z >= HEAD_BAND[0] * top
    torso = (z >= TORSO_BAND[0] * top) & (z < TORSO_BAND[1] * top)
    n_head, n_torso = int(w[head].sum()), int(w[torso].sum())
    assert (n_head, n_torso) == (4, 14)
    s = float((_elev(top, range_m) - _elev(HEAD_BAND[0] * top, range_m))
              / (_elev(TORSO_BAND[1] * top, range_m) - _elev(TORSO_BAND[0] * top, range_m)))
    n = n_head + n_torso
    p_clutter = s / (1.0 + s)
    p_fit = n_head / n  # inside the person range here: the fit is the maximum-likelihood share itself
    assert RATIO[0] * s / (1 + RATIO[0] * s) < p_fit < RATIO[1] * s / (1 + RATIO[1] * s)
    expected = binom.logpmf(n_head, n, p_fit) - binom.logpmf(n_head, n, p_clutter)
    assert head_step_evidence(z, range_m, SENSOR_Z, RATIO, weights=w) == pytest.approx(expected, rel=1e-6)
    # a share outside the range is clipped to its nearest end (no min_head_returns: a head a tenth as
    # wide as this torso would get under one return)
    lo_end = 0.1 * s / (1 + 0.1 * s)
    expected_clipped = binom.logpmf(n_head, n, lo_end) - binom.logpmf(n_head, n, p_clutter)
    clipped = head_step_evidence(z, range_m, SENSOR_Z, (0.05, 0.1), min_head_returns=0.0, weights=w)
    assert clipped == pytest.approx(expected_clipped, rel=1e-6)
    assert head_step_evidence(z, range_m, SENSOR_Z, (0.05, 0.1), weights=w) == 0.0


def test_no_say_where_a_head_would_get_too_few_returns():
    range_m = 8.0
    z, counts = _profile(range_m, 1.75, head_ratio=1.0 / 3.0, rings=6, per_ring=1)
    assert head_step_evidence(z, range_m, SENSOR_Z, RATIO, min_head_returns=2.0, weights=counts) == 0.0
    # the same heights with enough returns on each ring do speak
    assert head_step_evidence(z, range_m, SENSOR_Z, RATIO, min_head_returns=2.0, weights=counts * 20) != 0.0
    # and a dense profile is silenced by a high enough min_head_returns
    dense_z, dense_counts = _profile(range_m, 1.75, head_ratio=1.0)
    n_torso = dense_counts[(dense_z >= TORSO_BAND[0] * dense_z.max()) & (dense_z < TORSO_BAND[1] * dense_z.max())].sum()
    assert head_step_evidence(dense_z, range_m, SENSOR_Z, RATIO, min_head_returns=n_torso,
                              weights=dense_counts) == 0.0
    # the line is the head's expected count at the widest person ratio: torso count x ratio x span ratio
    top = dense_z.max()
    span = float((_elev(top, range_m) - _elev(HEAD_BAND[0] * top, range_m))
                 / (_elev(TORSO_BAND[1] * top, range_m) - _elev(TORSO_BAND[0] * top, range_m)))
    line = n_torso * RATIO[1] * span
    assert head_step_evidence(dense_z, range_m, SENSOR_Z, RATIO, min_head_returns=line * 0.999,
                              weights=dense_counts) != 0.0
    assert head_step_evidence(dense_z, range_m, SENSOR_Z, RATIO, min_head_returns=line * 1.001,
                              weights=dense_counts) == 0.0
    assert head_step_evidence(np.zeros(0), range_m, SENSOR_Z, RATIO) == 0.0


def test_the_sign_follows_the_person_hypothesis_range():
    range_m = 4.0
    z, third = _profile(range_m, 1.75, head_ratio=1.0 / 3.0)
    _, uniform = _profile(range_m, 1.75, head_ratio=1.0)
    # a head a third as wide: for a person whose head is 0.3-0.8 as wide, against one whose head is wider
    assert head_step_evidence(z, range_m, SENSOR_Z, (0.3, 0.8), weights=third) > 0
    assert head_step_evidence(z, range_m, SENSOR_Z, (1.5, 2.0), weights=third) < 0
    # a uniform column: against 0.3-0.8, and never against a range that holds its own ratio 1
    assert head_step_evidence(z, range_m, SENSOR_Z, (0.3, 0.8), weights=uniform) < 0
    assert head_step_evidence(z, range_m, SENSOR_Z, (0.5, 1.2), weights=uniform) >= 0
    # a head 0.6 as wide is nearer a uniform column than a head a tenth as wide
    _, sixty = _profile(range_m, 1.75, head_ratio=0.6)
    assert head_step_evidence(z, range_m, SENSOR_Z, (0.3, 0.8), weights=sixty) > 0
    assert head_step_evidence(z, range_m, SENSOR_Z, (0.05, 0.1), weights=sixty) < 0


def test_weights_count_exactly_as_duplicated_points():
    rng = np.random.default_rng(3)
    z = _random_column(rng, 3.0, 1.7, 120, head_ratio=0.4)
    w = rng.integers(1, 6, z.shape[0])
    duplicated = np.repeat(z, w)
    weighted = head_step_evidence(z, 3.0, SENSOR_Z, RATIO, weights=w.astype(float))
    assert weighted == pytest.approx(head_step_evidence(duplicated, 3.0, SENSOR_Z, RATIO), rel=1e-12)
    assert weighted != pytest.approx(head_step_evidence(z, 3.0, SENSOR_Z, RATIO))  # the weights matter here
    assert head_step_evidence(z, 3.0, SENSOR_Z, RATIO, weights=np.ones(z.shape[0])) == pytest.approx(
        head_step_evidence(z, 3.0, SENSOR_Z, RATIO), rel=1e-12)


@pytest.mark.parametrize("range_m", [1.5, 8.0])
def test_the_elevation_correction_keeps_near_and_far_columns_on_the_clutter_side(range_m):
    """Sampled evenly in elevation, a near column's head band gets fewer returns per metre than its torso band.

    Without the correction for the band's span in elevation a uniform column 1.5 m away
    would look as if it had a narrow head. Its mean evidence, and a far one's, stays
    negative, and a person's positive, at both ranges.
    """
    rng = np.random.default_rng(11)
    column = np.array([head_step_evidence(_random_column(rng, range_m, 1.75, 300), range_m, SENSOR_Z, RATIO)
                       for _ in range(300)])
    person = np.array([head_step_evidence(_random_column(rng, range_m, 1.75, 300, head_ratio=1.0 / 3.0), range_m,
                                          SENSOR_Z, RATIO) for _ in range(300)])
    # the mean's standard error is about 0.06 here: -0.2 is several of them from zero
    assert column.mean() < -0.2
    assert np.mean(column < 0) > 0.6
    assert person.mean() > 2.0
    assert np.mean(person > 0) > 0.95


def test_a_naive_count_per_metre_would_call_a_near_uniform_column_a_person():
    """What the elevation correction is for: at 1.5 m the head band gets far fewer returns per metre of height."""
    rng = np.random.default_rng(5)
    z = _random_column(rng, 1.5, 1.75, 20000)
    top = z.max()
    n_head = np.sum(z >= HEAD_BAND[0] * top)
    n_torso = np.sum((z >= TORSO_BAND[0] * top) & (z < TORSO_BAND[1] * top))
    per_metre = (n_head / ((1 - HEAD_BAND[0]) * top)) / (n_torso / ((TORSO_BAND[1] - TORSO_BAND[0]) * top))
    assert per_metre < 0.8  # narrower "head" per metre, though the column is uniform
    assert head_step_evidence(z, 1.5, SENSOR_Z, RATIO) < 0


# -- top_in_view -----------------------------------------------------------------------

def _edge(range_m: float) -> float:
    return SENSOR_Z + range_m * math.tan(math.radians(FOV_UP))


def test_top_in_view_for_a_body_well_inside_the_field_of_view():
    body = np.array([[4.0, 0.0, 0.2], [4.0, 0.1, 1.0], [4.05, -0.1, 1.75]])
    assert top_in_view(body, np.zeros(2), SENSOR_Z, FOV_UP, 0.08)
    # ranges are from the sensor: the same body and sensor, moved elsewhere in odom
    assert top_in_view(body + np.array([10.0, 5.0, 0.0]), np.array([10.0, 5.0]), SENSOR_Z, FOV_UP, 0.08)


def test_top_not_in_view_within_the_margin_of_the_upper_edge_at_its_own_range():
    margin = 0.08
    r = 1.0
    just_under = np.array([[r, 0.0, 0.5], [r, 0.0, _edge(r) - margin - 1e-3]])
    just_over = np.array([[r, 0.0, 0.5], [r, 0.0, _edge(r) - margin + 1e-3]])
    assert top_in_view(just_under, np.zeros(2), SENSOR_Z, FOV_UP, margin)
    assert not top_in_view(just_over, np.zeros(2), SENSOR_Z, FOV_UP, margin)
    # each return at its own range: a lower return nearer by can be the one at the edge
    near_low = np.array([[1.2, 0.0, _edge(1.2) - 0.3], [0.8, 0.0, _edge(0.8) - margin + 1e-3]])
    assert near_low[1, 2] < near_low[0, 2]
    assert not top_in_view(near_low, np.zeros(2), SENSOR_Z, FOV_UP, margin)


# -- ShadowTest ------------------------------------------------------------------------

def _column(x: float, y: float, top: float, n_z: int = 12, bottom: float = 0.2) -> np.ndarray:
    z = np.linspace(bottom, top, n_z)
    return np.stack([np.full(n_z, x), np.full(n_z, y), z], axis=1)


def _wide_piece(x: float, top: float = 1.7) -> tuple[np.ndarray, np.ndarray]:
    """A person-wide piece at range ``x`` on the x axis: columns at y = -0.2 .. 0.2, every 0.05 m."""
    ys = np.round(np.arange(-0.2, 0.2001, 0.05), 3)
    piece = np.concatenate([_column(x, y, top) for y in ys])
    return piece, np.repeat(ys, 12)


def _rotate(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    out = points.copy()
    out[:, 0] = c * points[:, 0] - s * points[:, 1]
    out[:, 1] = s * points[:, 0] + c * points[:, 1]
    return out


def test_a_taller_nearer_object_shadows_the_piece_in_its_own_bearing_only():
    piece, ys = _wide_piece(5.0)
    pole = _column(3.0, 0.0, 2.0)
    mask = ShadowTest(np.concatenate([piece, pole]), np.zeros(2), SENSOR_Z).unshadowed(piece)
    # the pole's shadow: its bearing +- atan(0.04 / 3) rad, i.e. |y| < 0.067 m at the piece's 5 m
    assert np.array_equal(mask, np.abs(ys) > 0.07)
    assert 0 < mask.sum() < mask.size


def test_nothing_nearer_means_nothing_shadowed():
    piece, _ = _wide_piece(5.0)
    behind = _column(7.0, 0.0, 2.5)  # farther away: never in front of the piece
    assert ShadowTest(np.concatenate([piece, behind]), np.zeros(2), SENSOR_Z).unshadowed(piece).all()


def test_a_lower_nearer_object_does_not_shadow_the_upper_bands():
    """A bollard in front of a person's legs: its shadow at the piece's range stays under the torso band."""
    piece, _ = _wide_piece(5.0, top=1.75)
    bollard = _column(3.0, 0.0, 0.6)
    assert ShadowTest(np.concatenate([piece, bollard]), np.zeros(2), SENSOR_Z).unshadowed(piece).all()


def test_the_shadow_height_is_the_ray_over_the_occluder_carried_to_the_piece():
    """An occluder return shadows when the ray over it reaches the piece above the torso band's floor."""
    top, near, r_o = 1.75, 5.0, 3.0
    piece, ys = _wide_piece(near, top=top)
    floor = TORSO_BAND[0] * top
    z_at = SENSOR_Z + (floor - SENSOR_Z) * r_o / near  # the occluder height whose ray reaches ``floor`` at 5 m
    for dz, shadowed in ((0.01, True), (-0.01, False)):
        occluder = np.array([[r_o, 0.0, z_at + dz]])
        mask = ShadowTest(np.concatenate([piece, occluder]), np.zeros(2), SENSOR_Z).unshadowed(piece)
        assert (not mask[ys == 0.0].any()) is shadowed
        assert mask[np.abs(ys) > 0.07].all()


def test_nearer_by_less_than_0_3_m_is_the_same_object():
    piece, ys = _wide_piece(5.0)
    for gap, shadowed in ((0.25, False), (0.35, True)):
        arm = _column(5.0 - gap, 0.0, 2.0)
        mask = ShadowTest(np.concatenate([piece, arm]), np.zeros(2), SENSOR_Z).unshadowed(piece)
        assert (not mask[ys == 0.0].all()) is shadowed


@pytest.mark.parametrize("angle", [math.pi, math.pi - 0.01, -math.pi + 0.02, 0.5 * math.pi, 2.0])
def test_shadows_do_not_depend_on_the_bearing_across_plus_minus_pi(angle):
    """The scene turned about the sensor gives the same mask, also where it straddles the +-pi cut."""
    piece, _ = _wide_piece(5.0)
    pole = _column(3.0, 0.02, 2.0)
    reference = ShadowTest(np.concatenate([piece, pole]), np.zeros(2), SENSOR_Z).unshadowed(piece)
    sensor = np.array([2.0, -1.0])
    offset = np.array([sensor[0], sensor[1], 0.0])
    turned_piece = _rotate(piece, angle) + offset
    turned_pole = _rotate(pole, angle) + offset
    mask = ShadowTest(np.concatenate([turned_piece, turned_pole]), sensor, SENSOR_Z).unshadowed(turned_piece)
    assert np.array_equal(mask, reference)
    assert not mask.all()


def test_wrap_pi_maps_angles_into_one_turn():
    a = np.array([0.0, math.pi, -math.pi, 3 * math.pi + 0.25, -7.0, 1.0])
    w = wrap_pi(a)
    assert np.all((w >= -math.pi) & (w < math.pi))
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))
    assert w[5] == pytest.approx(1.0) and w[3] == pytest.approx(-math.pi + 0.25)


# -- ScanMemory ------------------------------------------------------------------------

def _pts(*xyz: tuple[float, float, float]) -> np.ndarray:
    return np.array(xyz, dtype=float).reshape(-1, 3)


def test_memory_returns_the_remembered_points_of_the_pieces_cells_and_nothing_else():
    mem = ScanMemory(scans=5, cell_m=0.1)
    scan = _pts((1.01, 1.09, 0.5),   # same cell as the piece's (1.04, 1.04)
                (1.11, 1.04, 0.6),   # the next cell over in x
                (1.04, 1.21, 0.7),   # the piece's other cell
                (-1.01, -2.09, 0.8),  # the piece's cell at negative coordinates
                (-0.99, -2.04, 0.9),  # next to it: another cell
                (5.0, 5.0, 1.0))
    mem.add(scan, np.array([2.0, 3.0, 4.0, 5.0, 6.0, 7.0]))
    piece = _pts((1.04, 1.04, 1.5), (1.05, 1.25, 1.6), (-1.04, -2.04, 1.7))
    pts, w = mem.around(piece, np.array([1.0, 1.0, 1.0]))
    assert np.array_equal(pts[:3], piece)  # the piece's own returns first
    remembered = {tuple(np.round(p, 3)): float(v) for p, v in zip(pts[3:], w[3:], strict=True)}
    assert remembered == {(1.01, 1.09, 0.5): 2.0, (1.04, 1.21, 0.7): 4.0, (-1.01, -2.09, 0.8): 5.0}


def test_memory_without_weights_counts_each_return_once():
    mem = ScanMemory(scans=2, cell_m=0.1)
    mem.add(_pts((0.55, 0.55, 1.0), (0.56, 0.57, 1.1)))
    pts, w = mem.around(_pts((0.51, 0.51, 0.3)), np.array([3.0]))
    assert pts.shape == (3, 3)
    assert np.array_equal(w, [3.0, 1.0, 1.0])


def test_memory_keeps_only_the_last_scans():
    mem = ScanMemory(scans=3, cell_m=0.1)
    for k in range(5):
        mem.add(_pts((0.55, 0.55, float(k))))
    pts, _ = mem.around(_pts((0.52, 0.58, 9.0)), np.ones(1))
    assert sorted(pts[:, 2]) == [2.0, 3.0, 4.0, 9.0]  # scans 0 and 1 dropped out


def test_memory_reset_and_zero_scans_remember_nothing():
    piece = _pts((0.52, 0.58, 9.0))
    mem = ScanMemory(scans=3, cell_m=0.1)
    mem.add(_pts((0.55, 0.55, 1.0)))
    assert mem.around(piece, np.ones(1))[0].shape[0] == 2
    mem.reset()
    pts, w = mem.around(piece, np.ones(1))
    assert np.array_equal(pts, piece) and np.array_equal(w, [1.0])
    none = ScanMemory(scans=0, cell_m=0.1)
    for _ in range(3):
        none.add(_pts((0.55, 0.55, 1.0)))
    assert np.array_equal(none.around(piece, np.ones(1))[0], piece)


def test_memory_around_many_gathers_every_remembered_return_in_each_pieces_cells():
    rng = np.random.default_rng(2)
    mem = ScanMemory(scans=4, cell_m=0.1)
    clouds = []
    for _ in range(5):  # one more than the memory holds: the oldest is forgotten
        cloud = np.c_[rng.uniform(-2, 2, (400, 2)), rng.uniform(0.2, 1.8, 400)]
        w = rng.integers(1, 4, 400).astype(float)
        mem.add(cloud, w)
        clouds.append((cloud, w))
    pieces = [np.c_[rng.uniform(-0.3, 0.3, (20, 2)) + c, rng.uniform(0.2, 1.8, 20)]
              for c in ([0.0, 0.0], [1.0, -1.0], [-1.5, 1.2])]
    pieces.insert(1, np.zeros((0, 3)))
    weights = [np.full(p.shape[0], 7.0) for p in pieces]
    many = mem.around_many(pieces, weights)
    assert len(many) == len(pieces)

    def cells(xy: np.ndarray) -> set[tuple[int, int]]:
        return {(int(i), int(j)) for i, j in np.floor(xy / 0.1).astype(int)}

    for (pts, w), piece in zip(many, pieces, strict=True):
        n = piece.shape[0]
        assert np.array_equal(pts[:n], piece) and np.all(w[:n] == 7.0)  # the piece's own returns first
        own = cells(piece[:, :2])
        expected = [(tuple(q), wq) for cloud, cw in clouds[1:] for q, wq in zip(cloud, cw, strict=True)
                    if (int(math.floor(q[0] / 0.1)), int(math.floor(q[1] / 0.1))) in own]
        got = [(tuple(q), wq) for q, wq in zip(pts[n:], w[n:], strict=True)]
        assert sorted(got) == sorted(expected)
        assert mem.around(piece, np.full(n, 7.0))[0].shape == pts.shape
    assert many[1][0].shape == (0, 3)  # an empty piece gathers nothing
    assert all(m[0].shape[0] > p.shape[0] for m, p in zip(many, pieces, strict=True) if p.shape[0])


def test_unshadowed_many_agrees_with_one_piece_at_a_time():
    rng = np.random.default_rng(5)
    for _ in range(20):
        pieces = []
        for _ in range(int(rng.integers(1, 8))):
            r, b = rng.uniform(1.0, 9.0), rng.uniform(-math.pi, math.pi)
            centre = np.array([r * math.cos(b), r * math.sin(b)])
            pieces.append(np.c_[centre + rng.normal(0, 0.12, (30, 2)), rng.uniform(0.2, 1.9, 30)])
        scene = np.concatenate(pieces)
        shadows = ShadowTest(scene, np.zeros(2), SENSOR_Z)
        masks = shadows.unshadowed_many(pieces)
        assert len(masks) == len(pieces)
        for mask, piece in zip(masks, pieces, strict=True):
            assert np.array_equal(mask, shadows.unshadowed(piece))
    piece, ys = _wide_piece(5.0)
    pole = _column(3.0, 0.0, 2.0)
    masks = ShadowTest(np.concatenate([piece, pole]), np.zeros(2), SENSOR_Z).unshadowed_many([piece, pole])
    assert np.array_equal(masks[0], np.abs(ys) > 0.07) and masks[1].all()
    assert ShadowTest(piece, np.zeros(2), SENSOR_Z).unshadowed_many([]) == []


# -- logistic --------------------------------------------------------------------------

def test_logistic_is_the_standard_sigmoid_and_safe_at_large_magnitudes():
    for x in (-30.0, -2.5, -0.1, 0.0, 0.7, 4.0, 30.0):
        assert logistic(x) == pytest.approx(1.0 / (1.0 + math.exp(-x)), rel=1e-12)
        assert logistic(x) + logistic(-x) == pytest.approx(1.0, abs=1e-15)
    assert logistic(0.0) == 0.5
    assert logistic(1000.0) == 1.0
    assert logistic(-1000.0) == 0.0


def test_evidence_and_top_in_view_of_many_pieces_are_each_pieces_own():
    rng = np.random.default_rng(8)
    pieces, ranges = [], []
    for k in range(10):
        range_m = float(rng.uniform(1.5, 9.0))
        top = float(rng.uniform(1.0, 2.1))
        ratio = (0.35, 1.0)[k % 2]  # people and uniform clutter
        z, counts = _profile(range_m, top, ratio, rings=int(rng.integers(20, 300)))
        keep = counts > 0
        bearing = float(rng.uniform(-math.pi, math.pi))
        xy = range_m * np.array([math.cos(bearing), math.sin(bearing)])
        pts = np.c_[np.tile(xy, (int(keep.sum()), 1)), z[keep]]
        pieces.append((pts, counts[keep]))
        ranges.append(range_m)
    sizes = np.array([p.shape[0] for p, _ in pieces])
    z = np.concatenate([p[:, 2] for p, _ in pieces])
    w = np.concatenate([c for _, c in pieces])
    many = head_step_evidence_many(z, w, sizes, np.array(ranges), SENSOR_Z, RATIO)
    one = [head_step_evidence(p[:, 2], r, SENSOR_Z, RATIO, weights=c) for (p, c), r in zip(pieces, ranges, strict=True)]
    assert many == pytest.approx(one, rel=1e-12, abs=1e-12)
    assert (many[0::2] > 0).all() and (many[1::2] < 0).all()  # people above, clutter below
    cat = np.concatenate([p for p, _ in pieces])
    assert tops_in_view(cat, sizes, np.zeros(2), SENSOR_Z, FOV_UP, 0.08).tolist() == [
        top_in_view(p, np.zeros(2), SENSOR_Z, FOV_UP, 0.08) for p, _ in pieces]
    with pytest.raises(ValueError, match="no empty piece"):
        head_step_evidence_many(z, w, np.r_[sizes, 0], np.r_[ranges, 1.0], SENSOR_Z, RATIO)
