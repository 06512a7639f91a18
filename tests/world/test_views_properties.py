"""View and candidate geometry (LANGNAV_FORMAT §3) as hypothesis properties: pointIds stay in
0..35 and look at the neighbour, the start view is on the horizon, and `candidate_order` is a
permutation in which every candidate is met by the first view that sees it."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from core.world.views import (
    VISIBLE_HALF_ANGLE, NeighbourBearing, candidate_order, elevation_of, elevation_row, heading_bin,
    heading_of, point_id, start_view, view_elevation, view_heading, wrap_angle,
)

EPS = 1e-9
coords = st.floats(min_value=-20, max_value=20, allow_nan=False)
headings = st.floats(min_value=-50, max_value=50, allow_nan=False)
elevations = st.floats(min_value=-math.pi / 2, max_value=math.pi / 2, allow_nan=False)
displacements = st.tuples(coords, coords, coords).filter(lambda d: math.hypot(d[0], d[1]) > 1e-3)


@given(headings, elevations)
def test_point_id_range_and_aim(heading, elevation):
    view = point_id(heading, elevation)
    assert 0 <= view < 36
    assert abs(wrap_angle(view_heading(view) - heading)) <= math.radians(15) + EPS
    row = view // 12
    assert row == elevation_row(elevation)
    assert (row == 0) == (elevation < -math.radians(15)) and (row == 2) == (elevation > math.radians(15))


@given(headings)
def test_start_view_is_on_the_horizon_nearest_the_heading(heading):
    view = start_view(heading)
    assert 12 <= view < 24 and view == heading_bin(heading) + 12
    assert view_elevation(view) == 0.0


@given(displacements)
def test_heading_and_elevation_ranges(d):
    heading, elevation = heading_of(d[0], d[1]), elevation_of(*d)
    assert 0 <= heading < 2 * math.pi
    assert -math.pi / 2 <= elevation <= math.pi / 2
    # heading 0 = +y, clockwise: a displacement to +x reads as 90°
    assert math.isclose(math.sin(heading) * math.hypot(d[0], d[1]), d[0], abs_tol=1e-9)


def first_view_seeing(bearing: NeighbourBearing) -> int:
    return next(v for v in range(36) if abs(wrap_angle(bearing.heading - view_heading(v))) <= VISIBLE_HALF_ANGLE)


@given(st.lists(displacements, min_size=0, max_size=8))
def test_candidate_order_is_a_permutation_met_view_by_view(points):
    bearings = [NeighbourBearing(f"n{i}", heading_of(dx, dy), elevation_of(dx, dy, dz), math.dist((0, 0, 0), (dx, dy, dz)))
                for i, (dx, dy, dz) in enumerate(points)]
    ordered = candidate_order(bearings)
    assert sorted(b.viewpoint for b in ordered) == sorted(b.viewpoint for b in bearings)
    firsts = [first_view_seeing(b) for b in ordered]  # every candidate is visible from some view
    assert firsts == sorted(firsts)
    for view in set(firsts):  # within one view: by angular distance from the view's centre
        met = [b for b, f in zip(ordered, firsts) if f == view]
        keys = [math.hypot(wrap_angle(b.heading - view_heading(view)), b.elevation - view_elevation(view)) for b in met]
        assert keys == sorted(keys)


def test_tiny_negative_angles_stay_in_range():
    """Regression: ``atan2(-1e-219, 1) % 2π`` rounds up to exactly 2π."""
    assert heading_of(-2.8e-219, 1.0) == 0.0
    assert wrap_angle(math.nextafter(-math.pi, -math.inf)) == -math.pi  # was +π, outside [−π, π)
