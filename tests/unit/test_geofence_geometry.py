"""navigation/geofence.py: inside/outside for polygons and circles, inclusion and exclusion together, the distance
past the boundary, GF_MAX_HOR_DIST / GF_MAX_VER_DIST from home, and the closest safe point of a return."""

from __future__ import annotations

import math
import random

import pytest

from autopilot.navigation.geofence import (
    Circle,
    Geofence,
    GeofenceError,
    Polygon,
    RallyPoint,
    closest_safe_point,
    distance_breach,
)

SQUARE = ((-10.0, -10.0), (10.0, -10.0), (10.0, 10.0), (-10.0, 10.0))  # 20 m square around the origin


def test_a_point_in_a_square_is_inside_and_its_clearance_is_the_distance_to_the_nearest_edge():
    fence = Geofence([Polygon(SQUARE)])
    assert fence.breach(0.0, 0.0) is None
    assert fence.clearance_m(0.0, 0.0) == pytest.approx(10.0)
    assert fence.clearance_m(7.0, -2.0) == pytest.approx(3.0)
    breach = fence.breach(12.5, 0.0)
    assert breach.kind == "inclusion" and breach.distance_m == pytest.approx(2.5)
    # Past a corner the distance is to the corner, not to either edge's line.
    assert fence.breach(13.0, 14.0).distance_m == pytest.approx(5.0)
    assert fence.clearance_m(13.0, 14.0) == pytest.approx(-5.0)


def test_vertex_order_does_not_matter_and_a_concave_polygon_is_right_in_its_notch():
    u_shape = ((0.0, 0.0), (0.0, 30.0), (30.0, 30.0), (30.0, 20.0), (10.0, 20.0), (10.0, 10.0), (30.0, 10.0),
               (30.0, 0.0))
    for vertices in (u_shape, tuple(reversed(u_shape))):
        fence = Geofence([Polygon(vertices)])
        assert fence.breach(5.0, 15.0) is None  # the U's base
        assert fence.breach(20.0, 5.0) is None  # a leg
        notch = fence.breach(20.0, 15.0)  # between the legs: outside
        assert notch is not None and notch.distance_m == pytest.approx(5.0)


def test_against_a_brute_force_reference_on_random_points():
    """Random points against a circle approximated by a 64-gon: inside agrees with the circle's own test except
    within the chord's sagitta of the boundary."""
    rng = random.Random(4)
    n, r = 64, 50.0
    polygon = Polygon(tuple((r * math.cos(2 * math.pi * k / n), r * math.sin(2 * math.pi * k / n))
                            for k in range(n)))
    sagitta = r * (1 - math.cos(math.pi / n))
    for _ in range(2000):
        x, y = rng.uniform(-70, 70), rng.uniform(-70, 70)
        d = math.hypot(x, y)
        if abs(d - r) > sagitta:
            assert polygon.contains(x, y) == (d < r), (x, y)
            assert polygon.edge_distance_m(x, y) == pytest.approx(abs(d - r), abs=sagitta + 1e-9)


def test_an_exclusion_circle_inside_an_inclusion_square():
    fence = Geofence([Polygon(SQUARE), Circle(5.0, 0.0, 2.0, inclusion=False)])
    assert fence.breach(0.0, 0.0) is None
    inside_zone = fence.breach(5.5, 0.0)
    assert inside_zone.kind == "exclusion" and inside_zone.distance_m == pytest.approx(1.5)
    assert fence.clearance_m(0.0, 0.0) == pytest.approx(3.0)  # the zone's edge is nearer than the square's
    assert fence.breach(11.0, 0.0).kind == "inclusion"


def test_inclusions_are_a_union_and_exclusions_alone_allow_everything_else():
    two = Geofence([Circle(0.0, 0.0, 5.0), Circle(20.0, 0.0, 5.0)])
    assert two.breach(1.0, 0.0) is None and two.breach(21.0, 0.0) is None
    assert two.breach(10.0, 0.0).distance_m == pytest.approx(5.0)
    only_out = Geofence([Polygon(SQUARE, inclusion=False)])
    assert only_out.breach(100.0, 100.0) is None and only_out.breach(0.0, 0.0).kind == "exclusion"
    assert Geofence().breach(1e4, 1e4) is None and Geofence().clearance_m(0.0, 0.0) == math.inf


@pytest.mark.parametrize("shape, words", [
    (Polygon(((0.0, 0.0), (1.0, 0.0))), "at least 3"),
    (Polygon(((0.0, 0.0), (1.0, 0.0), (math.nan, 1.0))), "finite"),
    (Circle(0.0, 0.0, 0.0), "radius"),
    (Circle(0.0, math.inf, 1.0), "centre"),
    ((0.0, 0.0, 1.0), "not a Polygon"),
])
def test_a_bad_shape_is_refused_with_its_index(shape, words):
    with pytest.raises(GeofenceError, match=words) as e:
        Geofence([Circle(0.0, 0.0, 1.0), shape])
    assert "shape 1" in str(e.value)


def test_max_distances_from_home_zero_is_off():
    home = (5.0, 5.0, -1.0)
    assert distance_breach((5.0, 105.0, -1.0), home, 0.0, 0.0) is None
    h = distance_breach((5.0, 105.0, -1.0), home, 80.0, 0.0)
    assert h.kind == "horizontal" and h.distance_m == pytest.approx(20.0)
    assert "max horizontal distance by 20.0 m" in h.describe()
    v = distance_breach((5.0, 5.0, -13.0), home, 80.0, 10.0)  # 12 m above home
    assert v.kind == "vertical" and v.distance_m == pytest.approx(2.0)
    assert v.describe().startswith("Geofence exceeded max vertical distance")
    assert distance_breach((5.0, 5.0, 30.0), home, 80.0, 10.0) is None  # below home is no vertical breach


def test_the_closest_safe_point_is_home_or_a_rally_point():
    home = (0.0, 0.0, 0.0)
    rally = (RallyPoint(100.0, -100.0, -5.0), RallyPoint(30.0, 0.0, -5.0))
    assert closest_safe_point(40.0, 0.0, home, rally) == (30.0, 0.0)
    assert closest_safe_point(5.0, 0.0, home, rally) == (0.0, 0.0)
    assert closest_safe_point(90.0, -90.0, home, rally) == (100.0, -100.0)
    assert closest_safe_point(15.0, 0.0, home, rally) == (0.0, 0.0)  # a tie: home
    assert closest_safe_point(40.0, 0.0, home, ()) == (0.0, 0.0)
    # RTL_TYPE 1: a rally point even when home is nearer; home only without any.
    assert closest_safe_point(5.0, 0.0, home, rally, include_home=False) == (30.0, 0.0)
    assert closest_safe_point(5.0, 0.0, home, (), include_home=False) == (0.0, 0.0)


def test_the_contingency_geofence_is_the_fence_and_gf_max_hor_dist_moved_in_by_the_margin():
    from autopilot.navigation.geofence import contingency_breach

    fence = Geofence([Polygon(((-100.0, -100.0), (100.0, -100.0), (100.0, 100.0), (-100.0, 100.0)))])
    home = (0.0, 0.0, 0.0)
    assert contingency_breach(fence, (85.0, 0.0, 0.0), home, 0.0, 0.0) is None  # margin 0: off
    assert contingency_breach(fence, (75.0, 0.0, 0.0), home, 0.0, 20.0) is None  # 25 m from the fence
    inside = contingency_breach(fence, (85.0, 0.0, 0.0), home, 0.0, 20.0)
    assert inside.kind == "contingency" and inside.distance_m == pytest.approx(5.0)
    assert contingency_breach(fence, (110.0, 0.0, 0.0), home, 0.0, 20.0).distance_m == pytest.approx(30.0)
    # GF_MAX_HOR_DIST 50 with a 20 m margin: beyond 30 m of home, also without shapes
    assert contingency_breach(Geofence(), (29.0, 0.0, -50.0), home, 50.0, 20.0) is None
    assert contingency_breach(Geofence(), (0.0, 32.0, 0.0), home, 50.0, 20.0).distance_m == pytest.approx(2.0)
    # a margin wider than the limit: breached everywhere, as PX4's (not switched off)
    assert contingency_breach(Geofence(), (0.0, 0.0, 0.0), home, 50.0, 60.0) is not None


def _path_length(start, path):
    length, here = 0.0, start
    for p in path:
        length += math.hypot(p[0] - here[0], p[1] - here[1])
        here = p
    return length


def test_a_return_path_goes_around_an_exclusion_and_keeps_its_clearance():
    from autopilot.navigation.geofence import PATH_SEGMENT_CLEARANCE_M, avoiding_path, segment_clearance_m

    wall = Polygon(((-10.0, -60.0), (10.0, -60.0), (10.0, 60.0), (-10.0, 60.0)), inclusion=False)
    fence = Geofence([Polygon(((-200.0, -200.0), (200.0, -200.0), (200.0, 200.0), (-200.0, 200.0))), wall])
    start, goal = (80.0, 0.0), (-80.0, 0.0)
    assert segment_clearance_m(fence, start, goal) < 0.0  # the straight way crosses the wall
    path = avoiding_path(fence, start, goal)
    assert path[-1] == goal and len(path) == 3  # round one end of the wall: two corners
    here = start
    for p in path:
        assert segment_clearance_m(fence, here, p) >= 0.5 * PATH_SEGMENT_CLEARANCE_M
        here = p
    # about the shortest way round: via (10+8, 68) and (-18, 68), not far beyond it
    best = 2 * math.hypot(80.0 - 18.0, 68.0) + 36.0
    assert best - 1.0 < _path_length(start, path) < best + 5.0


def test_a_return_path_is_straight_when_clear_or_when_starting_outside():
    from autopilot.navigation.geofence import avoiding_path

    zone = Circle(0.0, 50.0, 20.0, inclusion=False)
    fence = Geofence([zone])
    assert avoiding_path(fence, (50.0, 0.0), (-50.0, 0.0)) == [(-50.0, 0.0)]  # passes 50 m from it
    around = avoiding_path(fence, (0.0, 100.0), (0.0, 0.0))
    assert len(around) >= 2 and all(math.hypot(p[0], p[1] - 50.0) > 20.0 for p in around)
    assert avoiding_path(fence, (0.0, 50.0), (0.0, 0.0)) == [(0.0, 0.0)]  # inside it: the recovery flies straight
    assert avoiding_path(Geofence(), (0.0, 100.0), (0.0, 0.0)) == [(0.0, 0.0)]
