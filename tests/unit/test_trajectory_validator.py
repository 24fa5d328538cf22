"""The trajectory validator: every check fails just past its threshold and passes just inside it.

Thresholds are read from the shipped vehicle limits and the validator's
parameter defaults, so the test follows the configuration. A maximum fails
at 1.05x and passes at 0.95x; a minimum (time step, collision margin, the
collision horizon as "no contact before") the other way round.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planning_common.resampling import straight_line_trajectory
from planning_common.scene import EgoState, ObjectClass, ObjectList, Pose2D, PredictedPath, TrackedObject
from planning_common.trajectory import Trajectory, TrajectorySource
from planning_common.vehicle import load_vehicle
from trajectory_switch_node import load_node_parameters
from trajectory_switch_node.validator import TrajectoryValidator, ValidationContext, ValidatorParams

VEHICLE = load_vehicle()
LIMITS = VEHICLE.limits.validator
DIMS = VEHICLE.dimensions
P = ValidatorParams()
STAMP = 100.0  # s
SPEED = 2.0  # m/s: slow, so curvature cases stay inside the lateral-acceleration limit


def nominal(**arrays: np.ndarray) -> Trajectory:
    """5 s straight along +x from the origin at SPEED, 0.1 s steps, with some arrays replaced.

    A replaced velocity or curvature also moves the points (and heading, arc length) onto the path they
    describe, unless x or y are given, so that the geometry checks see a consistent trajectory."""
    base = straight_line_trajectory(0.0, 0.0, 0.0, SPEED, 0.1, 50, stamp=STAMP, source=TrajectorySource.SUPERVISED)
    if not arrays:
        return base
    if {"velocity", "curvature"} & set(arrays) and not {"x", "y"} & set(arrays):
        velocity, curvature = arrays.get("velocity", base.velocity), arrays.get("curvature", base.curvature)
        ds = 0.5 * (velocity[1:] + velocity[:-1]) * np.diff(base.t)
        heading = np.concatenate(([0.0], np.cumsum(0.5 * (curvature[1:] + curvature[:-1]) * ds)))
        middle = 0.5 * (heading[1:] + heading[:-1])
        arrays = {"x": np.concatenate(([0.0], np.cumsum(np.cos(middle) * ds))),
                  "y": np.concatenate(([0.0], np.cumsum(np.sin(middle) * ds))),
                  "heading": heading, "s": np.concatenate(([0.0], np.cumsum(ds))), **arrays}
    return base.with_points(**arrays)


def kinked(angle: float) -> Trajectory:
    """Straight, then straight again turned by ``angle`` (rad) from point 25 on, the stored fields following."""
    base = nominal()
    heading = np.where(np.arange(51) >= 25, angle, 0.0)
    step = np.diff(base.s)
    direction = heading[:-1]  # segment i runs in the direction of its first point
    return base.with_points(x=np.concatenate(([0.0], np.cumsum(np.cos(direction) * step))),
                            y=np.concatenate(([0.0], np.cumsum(np.sin(direction) * step))), heading=heading)


def short_ahead(length: float) -> Trajectory:
    """At SPEED, but only ``length`` m long (a plan that does not reach as far as it should)."""
    return nominal(x=np.linspace(0.0, length, 51), s=np.linspace(0.0, length, 51))


NO_GEOMETRY = dataclasses.replace(P, geometry=dataclasses.replace(P.geometry, enable=False))
STOPPING_NEED = SPEED ** 2 / (2.0 * P.forward_length.deceleration) + SPEED * P.forward_length.time_margin  # m


def full(value: float) -> np.ndarray:
    return np.full(51, value)


def ego_at(x: float = 0.0, y: float = 0.0, heading: float = 0.0, velocity: float = SPEED) -> EgoState:
    return EgoState(STAMP, Pose2D(x, y, heading), velocity, 0.0, 0.0, 0.0)


def box_object(x: float, y: float, length: float = 4.0, width: float = 1.0, paths=()) -> TrackedObject:
    return TrackedObject(7, ObjectClass.CAR, Pose2D(x, y, 0.0), (0.0, 0.0), (0.0, 0.0), length, width, 1.5, 1.0, paths)


def context(ego: EgoState | None = None, objects: tuple = (), now: float = STAMP, previous=None,
            object_stamp: float = STAMP) -> ValidationContext:
    return ValidationContext(now=now, ego=ego or ego_at(), objects=ObjectList(object_stamp, objects), previous=previous)


def validate(trajectory: Trajectory, ctx: ValidationContext | None = None, params: ValidatorParams = P):
    return TrajectoryValidator(params, LIMITS, DIMS).validate(trajectory, ctx or context())


def uneven_times(step: float) -> np.ndarray:
    """0.1 s steps except one of ``step`` s between points 10 and 11."""
    dts = np.full(50, 0.1)
    dts[10] = step
    return np.concatenate(([0.0], np.cumsum(dts)))


def lateral_jerk_curvature(jerk: float) -> np.ndarray:
    """Curvature that makes v^2 kappa jump by ``jerk * 0.1`` m/s^2 within one 0.1 s step."""
    kappa = np.zeros(51)
    kappa[25:] = jerk * 0.1 / SPEED ** 2
    return kappa


def collision_ahead(time_of_contact: float):
    """A stopped car ahead that the inflated ego box reaches after ``time_of_contact`` s."""
    front = DIMS.rear_axle_to_front_bumper + P.collision.margin
    return box_object(SPEED * time_of_contact + front + 2.0, 0.0)


def beside(gap: float):
    """A stopped car to the left whose side is ``gap`` m from the ego body along the whole path."""
    return box_object(5.0, DIMS.width / 2.0 + gap + 0.5, length=20.0)


# name, check key, True where the threshold is a maximum, case(threshold factor) -> (trajectory, context)
CASES = [
    ("point_spacing", "point_spacing", True,
     lambda f: (nominal(x=np.arange(51) * f * P.point_spacing.max_spacing), context())),
    ("min_time_step", "monotone_time", False,
     lambda f: (nominal(t=uneven_times(f * P.monotone_time.min_time_step)), context())),
    ("curvature_high", "curvature", True, lambda f: (nominal(curvature=full(f * LIMITS.curvature[1])), context())),
    ("curvature_low", "curvature", True, lambda f: (nominal(curvature=full(f * LIMITS.curvature[0])), context())),
    ("lateral_acceleration", "lateral", True,
     # 10 m/s, so that the curvature stays inside its own limit
     lambda f: (nominal(velocity=full(10.0), curvature=full(f * LIMITS.lateral_acceleration[1] / 10.0 ** 2)),
                context(ego=ego_at(velocity=10.0)))),
    ("lateral_jerk", "lateral", True,
     lambda f: (nominal(curvature=lateral_jerk_curvature(f * P.lateral.max_lateral_jerk)), context())),
    ("velocity", "longitudinal", True,
     lambda f: (nominal(velocity=full(f * LIMITS.velocity[1])), context(ego=ego_at(velocity=f * LIMITS.velocity[1])))),
    ("acceleration_high", "longitudinal", True,
     lambda f: (nominal(acceleration=full(f * LIMITS.acceleration[1])), context())),
    ("acceleration_low", "longitudinal", True,
     lambda f: (nominal(acceleration=full(f * LIMITS.acceleration[0])), context())),
    ("jerk_high", "longitudinal", True, lambda f: (nominal(jerk=full(f * LIMITS.jerk[1])), context())),
    ("jerk_low", "longitudinal", True, lambda f: (nominal(jerk=full(f * LIMITS.jerk[0])), context())),
    ("steering_angle", "steering", True,
     lambda f: (nominal(steering_angle=full(f * LIMITS.steering_angle[1])), context())),
    ("steering_rate", "steering", True,
     lambda f: (nominal(steering_rate=full(f * LIMITS.steering_rate[0])), context())),
    ("ego_lateral", "ego_deviation", True,
     lambda f: (nominal(), context(ego=ego_at(y=f * P.ego_deviation.max_lateral)))),
    ("ego_longitudinal", "ego_deviation", True,
     lambda f: (nominal(), context(ego=ego_at(x=-f * P.ego_deviation.max_longitudinal)))),
    ("ego_yaw", "ego_deviation", True,
     lambda f: (nominal(), context(ego=ego_at(heading=f * P.ego_deviation.max_yaw)))),
    ("relative_angle", "relative_angle", True,  # the geometry check would see the kink too
     lambda f: (kinked(f * P.relative_angle.max_relative_angle), context(), NO_GEOMETRY)),
    ("heading_against_path", "geometry", True,
     lambda f: (nominal(heading=full(f * P.geometry.max_heading_error)), context())),
    ("curvature_against_path", "geometry", True,
     lambda f: (nominal(curvature=full(f * P.geometry.max_curvature_error), x=nominal().x), context())),
    ("velocity_deviation", "velocity_deviation", True,
     lambda f: (nominal(), context(ego=ego_at(velocity=SPEED + f * P.velocity_deviation.max_deviation)))),
    ("forward_length", "forward_length", False, lambda f: (short_ahead(f * STOPPING_NEED), context())),
    ("age", "age", True, lambda f: (nominal(), context(now=STAMP + f * P.age.max_age))),
    ("age_future", "age", True,  # the trajectory stamped ahead of the clock
     lambda f: (nominal(), context(now=STAMP - f * P.age.future_tolerance, object_stamp=STAMP - f * P.age.future_tolerance))),
    ("objects_future", "collision", True,
     lambda f: (nominal(), context(object_stamp=STAMP + f * P.age.future_tolerance))),
    ("shift", "shift", True,
     lambda f: (nominal(), context(previous=nominal().with_points(y=full(f * P.shift.max_shift))))),
    ("collision_margin", "collision", False, lambda f: (nominal(), context(objects=(beside(f * P.collision.margin),)))),
    ("collision_horizon", "collision", False,
     lambda f: (nominal(), context(objects=(collision_ahead(f * P.collision.horizon),)))),
]


@pytest.mark.parametrize("name, check, is_maximum, case", CASES, ids=[c[0] for c in CASES])
def test_check_fails_past_and_passes_inside_its_threshold(name, check, is_maximum, case):
    past, inside = (1.05, 0.95) if is_maximum else (0.95, 1.05)
    failing = validate(*case(past))
    assert failing.failed(check), failing.summary()
    assert [r.name for r in failing.failures] == [check], "only the check under test may fail"
    passing = validate(*case(inside))
    assert passing.valid and not passing.failures, passing.summary()


def test_nominal_trajectory_passes_every_check():
    result = validate(nominal())
    assert result.valid and not result.failures
    assert {r.name for r in result.results} == {f.name for f in dataclasses.fields(ValidatorParams)}


def test_non_finite_values_fail_and_skip_the_dependent_checks():
    velocity = full(SPEED)
    velocity[3] = math.nan
    result = validate(nominal(velocity=velocity))
    assert not result.valid and result.failed("finite")
    assert {r.name for r in result.results} == {"finite", "min_points", "monotone_time"}


def test_three_points_pass_two_fail():
    # Coming to rest, so that 0.4 m is long enough (forward_length exempts a stop).
    three = Trajectory.from_points(nominal().points()[:3], stamp=STAMP,
                                   source=TrajectorySource.SUPERVISED).with_points(velocity=np.array([SPEED, 1.0, 0.0]))
    two = Trajectory.from_points(nominal().points()[:2], stamp=STAMP, source=TrajectorySource.SUPERVISED)
    assert validate(three).valid
    assert validate(two).failed("min_points") and not validate(two).valid


def test_time_going_backwards_fails():
    t = nominal().t.copy()
    t[20] = t[18]
    assert validate(nominal(t=t)).failed("monotone_time")


def test_malformed_trajectory_is_invalid_even_with_structural_checks_disabled():
    off = dataclasses.replace(P, finite=dataclasses.replace(P.finite, enable=False))
    x = nominal().x.copy()
    x[5] = math.inf
    result = validate(nominal(x=x), params=off)
    assert not result.valid and [r.name for r in result.failures] == ["well_formed"]


def test_missing_ego_and_missing_or_stale_objects_cannot_confirm_a_trajectory():
    no_ego = validate(nominal(), ValidationContext(now=STAMP, ego=None, objects=ObjectList(STAMP)))
    assert no_ego.failed("ego_deviation")
    no_objects = validate(nominal(), ValidationContext(now=STAMP, ego=ego_at(), objects=None))
    assert no_objects.failed("collision")
    stale = validate(nominal(), context(object_stamp=STAMP - 1.05 * P.collision.max_object_age))
    assert stale.failed("collision")
    nan_object = box_object(math.nan, 10.0)
    assert validate(nominal(), context(objects=(nan_object,))).failed("collision")


def test_predicted_box_that_crosses_the_path_collides():
    # Starts 10 m to the left, drives right across the path at x = 6 m; the
    # ego's front passes there at about t = 1 s, as the object does.
    poses = np.array([[6.0, 10.0 - 10.0 * k * 0.1, -math.pi / 2] for k in range(31)])
    crossing = box_object(6.0, 10.0, paths=(PredictedPath(1.0, 0.1, poses),))
    assert validate(nominal(), context(objects=(crossing,))).failed("collision")
    assert validate(nominal(), context(objects=(box_object(6.0, 10.0),))).valid  # without the prediction: clear


def test_an_object_without_predictions_keeps_its_velocity():
    # The shared object-motion model (planning_common.object_motion): no prediction means constant
    # velocity, not standing still. 10 m left of x = 6 m, driving right at 10 m/s: on the path at t = 1 s.
    mover = dataclasses.replace(box_object(6.0, 10.0, length=1.0, width=4.0), velocity=(0.0, -10.0))
    assert validate(nominal(), context(objects=(mover,))).failed("collision")
    assert validate(nominal(), context(objects=(dataclasses.replace(mover, velocity=(0.0, 10.0)),))).valid


def test_a_short_trajectory_that_ends_at_rest_is_its_own_stop():
    stopping = short_ahead(0.5 * STOPPING_NEED)
    velocity = np.linspace(SPEED, 0.0, 51)
    assert validate(stopping.with_points(velocity=velocity)).valid
    assert validate(stopping).failed("forward_length")


def test_non_critical_failure_is_reported_but_keeps_the_trajectory_valid():
    shifted = context(previous=nominal().with_points(y=full(2.0 * P.shift.max_shift)))
    result = validate(nominal(), shifted)
    assert result.failed("shift") and result.valid and not result.failures[0].critical


def test_disabled_check_does_not_run():
    off = dataclasses.replace(P, age=dataclasses.replace(P.age, enable=False))
    result = validate(nominal(), context(now=STAMP + 10.0, object_stamp=STAMP + 10.0), params=off)
    assert "age" not in {r.name for r in result.results} and result.valid


def test_shipped_parameter_file_matches_the_defaults():
    # The file is the documented configuration; drift from the code defaults would make the tests above lie.
    assert load_node_parameters().validator == P


def test_a_safe_stop_passes_the_collision_check_without_usable_objects_and_nothing_else_does():
    """NaN, missing or stale objects: no plan can be confirmed free, but the fallback's safe stop is the
    designed answer to that fault and must reach the controller."""
    safe_stop = dataclasses.replace(nominal(), source=TrajectorySource.SAFE_STOP)
    follow = dataclasses.replace(nominal(), source=TrajectorySource.FALLBACK)
    for ctx in (context(objects=(box_object(math.nan, 10.0),)),
                ValidationContext(now=STAMP, ego=ego_at(), objects=None),
                context(object_stamp=STAMP - 1.05 * P.collision.max_object_age)):
        assert not validate(safe_stop, ctx).failed("collision")
        assert validate(follow, ctx).failed("collision")
    # With usable objects the safe stop is checked like any plan: one that runs into an object still fails.
    assert validate(safe_stop, context(objects=(collision_ahead(0.5 * P.collision.horizon),))).failed("collision")
