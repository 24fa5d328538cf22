"""Unit tests for planning_common.geometry, against hand-computed values."""

import math

import numpy as np
import pytest

from planning_common.geometry import (
    OrientedBox,
    angle_difference,
    box_corners,
    box_distance,
    boxes_overlap,
    covering_circles,
    covering_circles_local,
    cumulative_arc_length,
    interpolate_polyline,
    polyline_curvature,
    polyline_heading,
    project_point,
    quaternion_to_yaw,
    to_global,
    to_local,
    vehicle_box,
    wrap_angle,
    yaw_to_quaternion,
)
from planning_common.scene import Pose2D

PI = math.pi
L_SHAPE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])


def circle_points(radius, angles, centre=(0.0, 0.0)):
    return np.column_stack((centre[0] + radius * np.cos(angles), centre[1] + radius * np.sin(angles)))


# Deliberately uneven spacing: the discrete estimators must be exact on a circle anyway.
UNEVEN_ANGLES = np.array([0.0, 0.1, 0.35, 0.4, 0.9, 1.0, 1.6, 2.5])


# --------------------------------------------------------------------------- angles


@pytest.mark.parametrize("angle, expected", [
    (0.5, 0.5), (PI, PI), (-PI, PI), (3 * PI, PI), (-3 * PI / 2, PI / 2), (2 * PI, 0.0), (7.0, 7.0 - 2 * PI),
])
def test_wrap_angle_scalars(angle, expected):
    result = wrap_angle(angle)
    assert isinstance(result, float)
    assert result == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_arrays_stay_in_half_open_interval():
    # nextafter(pi, 4) is where np.mod rounds up to 2 pi and a naive wrap returns -pi.
    angles = np.concatenate((np.linspace(-20.0, 20.0, 401), [-PI, PI, np.nextafter(-PI, -4.0), np.nextafter(PI, 4.0)]))
    wrapped = wrap_angle(angles)
    assert wrapped.shape == angles.shape
    assert np.all(wrapped > -PI) and np.all(wrapped <= PI)
    # Same direction as the input.
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(angles), atol=1e-12)
    inside = (angles > -PI) & (angles <= PI)
    np.testing.assert_array_equal(wrapped[inside], angles[inside])  # in-range angles pass through bit-exact


def test_angle_difference_takes_the_short_way_across_the_seam():
    assert angle_difference(PI - 0.1, -PI + 0.1) == pytest.approx(-0.2)
    assert angle_difference(-PI + 0.1, PI - 0.1) == pytest.approx(0.2)
    np.testing.assert_allclose(angle_difference(np.array([0.3, 0.0]), np.array([0.1, 0.5])), [0.2, -0.5])


def test_yaw_to_quaternion_values_and_round_trip():
    assert yaw_to_quaternion(PI / 2) == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))
    assert yaw_to_quaternion(0.0) == (0.0, 0.0, 0.0, 1.0)
    yaws = np.array([-3.0, -1.0, 0.0, 0.5, 2.0, PI])
    x, y, z, w = yaw_to_quaternion(yaws)
    np.testing.assert_allclose(x, 0.0)
    np.testing.assert_allclose(quaternion_to_yaw(x, y, z, w), yaws, atol=1e-12)


def test_quaternion_to_yaw_ignores_scale():
    x, y, z, w = yaw_to_quaternion(1.2)
    assert quaternion_to_yaw(3 * x, 3 * y, 3 * z, 3 * w) == pytest.approx(1.2)
    # q and -q are the same rotation.
    assert quaternion_to_yaw(-x, -y, -z, -w) == pytest.approx(1.2)


@pytest.mark.parametrize("quaternion", [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, math.nan, 1.0)])
def test_quaternion_to_yaw_rejects_degenerate(quaternion):
    with pytest.raises(ValueError):
        quaternion_to_yaw(*quaternion)


# --------------------------------------------------------------------------- frames


def test_to_local_hand_values():
    pose = Pose2D(1.0, 2.0, PI / 2)  # facing +y: ahead is +y, left is -x
    local = to_local(np.array([[1.0, 3.0], [0.0, 2.0], [1.0, 2.0]]), pose)
    np.testing.assert_allclose(local, [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]], atol=1e-12)


def test_to_global_inverts_to_local_and_keeps_shape():
    pose = Pose2D(-4.0, 7.5, 2.3)
    points = np.array([[0.0, 0.0], [3.0, -1.0], [-2.5, 8.0]])
    np.testing.assert_allclose(to_global(to_local(points, pose), pose), points, atol=1e-12)
    single = to_global(np.array([2.0, 0.0]), pose)
    assert single.shape == (2,)
    np.testing.assert_allclose(single, [-4.0 + 2 * math.cos(2.3), 7.5 + 2 * math.sin(2.3)])


def test_frame_transform_rejects_bad_shape():
    with pytest.raises(ValueError):
        to_local(np.zeros((3, 3)), Pose2D(0.0, 0.0, 0.0))


# --------------------------------------------------------------------------- polylines


def test_cumulative_arc_length_with_duplicates_and_single_point():
    points = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0], [3.0, 10.0]])
    np.testing.assert_allclose(cumulative_arc_length(points), [0.0, 5.0, 5.0, 11.0])
    np.testing.assert_array_equal(cumulative_arc_length(np.array([[1.0, 2.0]])), [0.0])


@pytest.mark.parametrize("points", [np.zeros((0, 2)), np.array([[0.0, 0.0], [math.nan, 1.0]]), np.zeros((3, 3))])
def test_cumulative_arc_length_rejects_bad_input(points):
    with pytest.raises(ValueError):
        cumulative_arc_length(points)


def test_polyline_heading_on_uneven_circle_is_the_tangent():
    heading = polyline_heading(circle_points(5.0, UNEVEN_ANGLES, centre=(2.0, -1.0)))
    # Counter-clockwise: the tangent is 90 degrees ahead of the radius.
    np.testing.assert_allclose(angle_difference(heading[1:-1], UNEVEN_ANGLES[1:-1] + PI / 2), 0.0, atol=1e-12)
    # End points take their chord, which bisects the end angles of that arc.
    assert angle_difference(heading[0], (UNEVEN_ANGLES[0] + UNEVEN_ANGLES[1]) / 2 + PI / 2) == pytest.approx(0.0, abs=1e-12)
    assert angle_difference(heading[-1], (UNEVEN_ANGLES[-2] + UNEVEN_ANGLES[-1]) / 2 + PI / 2) == pytest.approx(0.0, abs=1e-12)


def test_polyline_heading_l_shape_duplicates_and_seam():
    np.testing.assert_allclose(polyline_heading(L_SHAPE), [0.0, PI / 4, PI / 2])
    with_duplicates = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(polyline_heading(with_duplicates), [0.0, 0.0, 0.0, 0.0])
    westwards = np.array([[0.0, 0.0], [-1.0, 0.0], [-2.0, 0.0]])
    np.testing.assert_array_equal(polyline_heading(westwards), [PI, PI, PI])  # pi, never -pi


def test_polyline_curvature_on_uneven_circle_is_one_over_radius():
    ccw = circle_points(4.0, UNEVEN_ANGLES)
    np.testing.assert_allclose(polyline_curvature(ccw), 0.25, rtol=1e-12)
    np.testing.assert_allclose(polyline_curvature(ccw[::-1]), -0.25, rtol=1e-12)  # clockwise turns right


def test_polyline_curvature_straight_two_point_and_duplicates():
    np.testing.assert_allclose(polyline_curvature(np.array([[0.0, 0.0], [1.0, 1.0], [3.0, 3.0]])), 0.0, atol=1e-15)
    np.testing.assert_array_equal(polyline_curvature(np.array([[0.0, 0.0], [2.0, 0.0]])), [0.0, 0.0])
    ccw = circle_points(2.0, UNEVEN_ANGLES)
    doubled = np.repeat(ccw, 2, axis=0)
    np.testing.assert_allclose(polyline_curvature(doubled), 0.5, rtol=1e-12)


def test_polyline_reversal_has_finite_curvature_and_outgoing_heading():
    there_and_back = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(polyline_curvature(there_and_back), [PI, PI, PI])
    np.testing.assert_allclose(polyline_heading(there_and_back), [0.0, PI, PI])


@pytest.mark.parametrize("function", [polyline_heading, polyline_curvature])
@pytest.mark.parametrize("points", [
    np.array([[1.0, 1.0]]),
    np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0 + 1e-12]]),  # only one distinct point
    np.array([[0.0, 0.0], [1.0, math.nan], [2.0, 0.0]]),
    np.array([[0.0, 0.0], [math.inf, 0.0]]),
])
def test_polyline_functions_reject_degenerate(function, points):
    with pytest.raises(ValueError):
        function(points)


@pytest.mark.parametrize("point, expected", [
    ((4.0, 2.0), (4.0, 2.0, 0, 0.0)),
    ((4.0, -1.0), (4.0, -1.0, 0, 0.0)),
    ((12.0, 5.0), (15.0, -2.0, 1, PI / 2)),  # east of a northbound leg is right
    ((8.0, 5.0), (15.0, 2.0, 1, PI / 2)),  # inside the corner, closer to the second leg
    ((11.0, -1.0), (10.0, -math.sqrt(2.0), 0, 0.0)),  # outside the corner: tie, first segment
    ((-3.0, 1.0), (-3.0, 1.0, 0, 0.0)),  # before the start: extended first segment
    ((10.5, 13.0), (23.0, -0.5, 1, PI / 2)),  # past the end: extended last segment
])
def test_project_point_on_l_shape(point, expected):
    projection = project_point(point, L_SHAPE)
    assert (projection.s, projection.lateral, projection.segment_index, projection.heading) == pytest.approx(expected)


def test_project_point_segment_index_refers_to_input_with_duplicates():
    polyline = np.array([[0.0, 0.0], [0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    first = project_point((4.0, 2.0), polyline)
    second = project_point((12.0, 5.0), polyline)
    assert (first.s, first.lateral, first.segment_index) == pytest.approx((4.0, 2.0, 1))
    assert (second.s, second.lateral, second.segment_index) == pytest.approx((15.0, -2.0, 3))


def test_project_point_on_the_line_has_zero_offset():
    projection = project_point((10.0, 3.0), L_SHAPE)
    assert projection.lateral == 0.0 and projection.s == pytest.approx(13.0)


@pytest.mark.parametrize("point, polyline", [
    ((1.0, 1.0), np.array([[0.0, 0.0]])),
    ((1.0, 1.0), np.array([[0.0, 0.0], [0.0, 0.0]])),
    ((1.0, 1.0), np.array([[0.0, 0.0], [math.nan, 0.0]])),
    ((math.nan, 1.0), L_SHAPE),
])
def test_project_point_rejects_degenerate(point, polyline):
    with pytest.raises(ValueError):
        project_point(point, polyline)


def test_interpolate_polyline_on_l_shape():
    result = interpolate_polyline(L_SHAPE, np.array([0.0, 5.0, 10.0, 15.0, 20.0]))
    np.testing.assert_allclose(result, [[0, 0], [5, 0], [10, 0], [10, 5], [10, 10]])
    single = interpolate_polyline(L_SHAPE, 12.5)
    assert single.shape == (2,)
    np.testing.assert_allclose(single, [10.0, 2.5])


def test_interpolate_polyline_with_duplicates_and_extrapolation():
    polyline = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    np.testing.assert_allclose(interpolate_polyline(polyline, [9.0, 11.0]), [[9.0, 0.0], [10.0, 1.0]])
    np.testing.assert_allclose(interpolate_polyline(polyline, [-2.0, 23.0], extrapolate=True), [[-2.0, 0.0], [10.0, 13.0]])


@pytest.mark.parametrize("s", [-0.1, 20.1, math.nan])
def test_interpolate_polyline_rejects_out_of_range_and_nan(s):
    with pytest.raises(ValueError):
        interpolate_polyline(L_SHAPE, s)


# --------------------------------------------------------------------------- boxes


def test_box_corners_rotated():
    corners = box_corners(OrientedBox(1.0, 2.0, PI / 2, 4.0, 2.0))
    np.testing.assert_allclose(corners, [[0, 4], [0, 0], [2, 0], [2, 4]], atol=1e-12)


@pytest.mark.parametrize("values", [(0, 0, 0, 0.0, 1.0), (0, 0, 0, 1.0, -1.0), (math.nan, 0, 0, 1.0, 1.0)])
def test_oriented_box_rejects_invalid(values):
    with pytest.raises(ValueError):
        OrientedBox(*values)


UNIT = OrientedBox(0.0, 0.0, 0.0, 2.0, 2.0)  # spans [-1, 1] x [-1, 1]
HALF_DIAGONAL = math.sqrt(2.0)  # of a 2 x 2 square


@pytest.mark.parametrize("other, overlap, distance", [
    (OrientedBox(0.5, 0.5, 0.3, 2.0, 2.0), True, 0.0),
    (OrientedBox(2.0, 0.0, 0.0, 2.0, 2.0), True, 0.0),  # edge to edge, touching
    (OrientedBox(2.01, 0.0, 0.0, 2.0, 2.0), False, 0.01),
    (OrientedBox(1.0 + HALF_DIAGONAL, 0.0, PI / 4, 2.0, 2.0), True, 0.0),  # rotated, corner touches edge
    (OrientedBox(1.05 + HALF_DIAGONAL, 0.0, PI / 4, 2.0, 2.0), False, 0.05),
    (OrientedBox(3.0, 3.0, 0.0, 2.0, 2.0), False, HALF_DIAGONAL),  # corner to corner
    (OrientedBox(2 * HALF_DIAGONAL, 0.0, PI / 4, 2.0, 2.0), False, HALF_DIAGONAL - 1.0),  # rotated corner to edge
])
def test_box_overlap_and_distance(other, overlap, distance):
    assert boxes_overlap(UNIT, other) is overlap
    assert boxes_overlap(other, UNIT) is overlap
    assert box_distance(UNIT, other) == pytest.approx(distance, abs=1e-12)
    assert box_distance(other, UNIT) == pytest.approx(distance, abs=1e-12)


def test_sat_separates_boxes_whose_bounding_boxes_overlap():
    # A thin diagonal bar and a small square beside it: their axis-aligned
    # bounding boxes intersect, only the bar's own normal separates them.
    bar = OrientedBox(0.0, 0.0, PI / 4, 4.0, 0.2)
    square = OrientedBox(1.0, -0.2, 0.0, 0.5, 0.5)
    assert not boxes_overlap(bar, square)
    # Nearest square corner (0.75, 0.05) lies 0.7 / sqrt(2) from the bar's axis.
    assert box_distance(bar, square) == pytest.approx(0.7 / math.sqrt(2.0) - 0.1, abs=1e-12)
    assert boxes_overlap(bar, OrientedBox(0.3, 0.2, 0.0, 0.5, 0.5))


def test_vehicle_box_from_rear_axle():
    box = vehicle_box(Pose2D(10.0, 5.0, PI / 2), rear_axle_to_front=3.8, rear_axle_to_rear=1.0, width=1.8)
    assert (box.x, box.y, box.heading, box.length, box.width) == pytest.approx((10.0, 6.4, PI / 2, 4.8, 1.8))
    corners = box_corners(box)
    assert corners[:, 1].min() == pytest.approx(4.0)  # rear bumper 1 m behind the axle
    assert corners[:, 1].max() == pytest.approx(8.8)  # front bumper 3.8 m ahead


@pytest.mark.parametrize("front, rear, width", [(-1.0, 1.0, 1.8), (3.0, -0.5, 1.8), (3.0, 1.0, 0.0)])
def test_vehicle_box_rejects_invalid(front, rear, width):
    with pytest.raises(ValueError):
        vehicle_box(Pose2D(0.0, 0.0, 0.0), front, rear, width)


@pytest.mark.parametrize("length, width, xs, radius", [
    (4.5, 1.5, [-1.5, 0.0, 1.5], 0.75 * math.sqrt(2.0)),
    (4.2, 1.4, [-1.4, 0.0, 1.4], 0.7 * math.sqrt(2.0)),  # 4.2 / 1.4 rounds to 3.0000000000000004: still 3
    (1.0, 2.0, [0.0], math.sqrt(1.25)),  # shorter than wide: one circle
    (4.6, 1.5, [-1.725, -0.575, 0.575, 1.725], math.hypot(0.575, 0.75)),
])
def test_covering_circles_local_values(length, width, xs, radius):
    centres, r = covering_circles_local(length, width)
    np.testing.assert_allclose(centres, np.column_stack((xs, np.zeros(len(xs)))), atol=1e-12)
    assert r == pytest.approx(radius)


def test_covering_circles_cover_the_whole_box():
    length, width = 4.6, 1.5
    centres, radius = covering_circles_local(length, width)
    gx, gy = np.meshgrid(np.linspace(-length / 2, length / 2, 47), np.linspace(-width / 2, width / 2, 16))
    samples = np.column_stack((gx.ravel(), gy.ravel()))
    nearest = np.min(np.linalg.norm(samples[:, None, :] - centres[None, :, :], axis=2), axis=1)
    assert np.all(nearest <= radius + 1e-12)


def test_covering_circles_in_map_frame():
    centres, radius = covering_circles(OrientedBox(1.0, 2.0, PI / 2, 4.5, 1.5))
    np.testing.assert_allclose(centres, [[1.0, 0.5], [1.0, 2.0], [1.0, 3.5]], atol=1e-12)
    assert radius == pytest.approx(0.75 * math.sqrt(2.0))


@pytest.mark.parametrize("length, width", [(0.0, 1.0), (1.0, -1.0), (math.nan, 1.0)])
def test_covering_circles_reject_invalid(length, width):
    with pytest.raises(ValueError):
        covering_circles_local(length, width)
