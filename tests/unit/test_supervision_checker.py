"""The supervision's independent constraint checker against hand-built trajectories.

Clean trajectories are exact solutions of the single-track model (a straight line,
a circle, a constant deceleration), written analytically here, so the checker's RK4
is tested against the physics rather than against a copy of itself. Each violation
is seeded by hand and must raise its group (and only the groups it implies).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planning_common.geometry import covering_circles_local
from planning_common.maps import HDMap
from planning_common.ros.conversions import object_list_to_msg, trajectory_to_msg
from planning_common.scene import ObjectClass, ObjectList, Pose2D, PredictedPath, TrackedObject
from planning_common.trajectory import POINT_FIELDS, Trajectory, TrajectorySource
from planning_common.vehicle import load_vehicle
from trajectory_supervision_node.checker import (
    CONSTRAINT_GROUPS, GROUP_UNITS, NON_FINITE_VIOLATION, CheckReport, check_messages, check_trajectory,
)
from trajectory_supervision_node.params import SupervisionParams

TOL = 1e-6
STAMP = 12.5  # s, exact in a builtin_interfaces/Time
N, DT, V = 51, 0.1, 10.0
X0 = 100.0  # m, on the test track's first straight (y = 0, eastbound)

VEHICLE = load_vehicle()
PARAMS = SupervisionParams()
L = VEHICLE.dimensions.wheelbase
EGO_OFFSETS = covering_circles_local(VEHICLE.dimensions.length, VEHICLE.dimensions.width)[0][:, 0] \
    + VEHICLE.dimensions.center_offset  # ego circle centres ahead of the rear axle: -0.2, 1.4, 3.0 m
EGO_RADIUS = covering_circles_local(VEHICLE.dimensions.length, VEHICLE.dimensions.width)[1]


def make(n: int = N, dt: float = DT, **columns) -> Trajectory:
    points = {name: np.zeros(n) for name in POINT_FIELDS}
    points["t"] = np.arange(n) * dt
    for name, value in columns.items():
        points[name] = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)).copy()
    return Trajectory.from_points(np.column_stack([points[name] for name in POINT_FIELDS]), stamp=STAMP,
                                  source=TrajectorySource.SUPERVISED)


def straight(v: float = V, x0: float = X0, y0: float = 0.0, heading: float = 0.0) -> Trajectory:
    t = np.arange(N) * DT
    return make(x=x0 + v * t * math.cos(heading), y=y0 + v * t * math.sin(heading), heading=heading, s=v * t,
                velocity=v)


def arc(v: float, kappa: float) -> Trajectory:
    """The exact circle of constant speed and steering, starting east at (X0, 0), turning left."""
    t = np.arange(N) * DT
    psi = v * kappa * t
    return make(x=X0 + np.sin(psi) / kappa, y=(1.0 - np.cos(psi)) / kappa, heading=psi, s=v * t, velocity=v,
                curvature=kappa, steering_angle=math.atan(kappa * L))


def deceleration(v0: float, a: float, n: int = 11) -> Trajectory:
    t = np.arange(n) * DT
    return make(n=n, x=X0 + v0 * t + 0.5 * a * t**2, s=v0 * t + 0.5 * a * t**2, velocity=v0 + a * t, acceleration=a)


def seeded(trajectory: Trajectory, index: int, **values) -> Trajectory:
    arrays = {}
    for name, value in values.items():
        array = getattr(trajectory, name).copy()
        array[index] = value
        arrays[name] = array
    return trajectory.with_points(**arrays)


def flagged(report: CheckReport) -> set[str]:
    return set(report.violated(TOL))


def obj(x: float, y: float, *, vx: float = 0.0, vy: float = 0.0, length: float = 1.0, width: float = 1.0,
        probability: float = 1.0, paths=(), heading: float = 0.0, id: int = 1) -> TrackedObject:
    return TrackedObject(id=id, object_class=ObjectClass.CAR, pose=Pose2D(x, y, heading), velocity=(vx, vy),
                         acceleration=(0.0, 0.0), length=length, width=width, height=1.5,
                         existence_probability=probability, predicted_paths=tuple(paths))


def objects(*items: TrackedObject) -> ObjectList:
    return ObjectList(stamp=STAMP, objects=tuple(items))


@pytest.fixture(scope="module")
def corridor():
    track = HDMap.load_shipped("test_track")
    return track.corridor(track.plan_route(Pose2D(50.0, 0.0, 0.0), Pose2D(450.0, 0.0, 0.0)))


def check(trajectory, **kwargs) -> CheckReport:
    return check_trajectory(trajectory, vehicle=VEHICLE, params=PARAMS, **kwargs)


# --------------------------------------------------------------------------- report and clean trajectories


def test_report_api_orders_groups_and_takes_the_maximum():
    assert set(GROUP_UNITS) == set(CONSTRAINT_GROUPS) and len(CONSTRAINT_GROUPS) == 11
    values = dict.fromkeys(CONSTRAINT_GROUPS, 0.0) | {"obstacles": 0.5, "velocity": 2e-4, "jerk": 3.0}
    index = {g: (7 if v else -1) for g, v in values.items()}
    report = CheckReport(values, index)
    assert report.violated(1e-4) == ["velocity", "jerk", "obstacles"]
    assert report.violated(1.0) == ["jerk"]
    assert report.max_overall == 3.0


@pytest.mark.parametrize("trajectory", [straight(), arc(10.0, 0.02), arc(4.0, -0.15), straight(v=0.0)],
                         ids=["straight", "left_arc", "tight_right_arc", "standstill"])
def test_clean_trajectories_pass_every_group(trajectory, corridor):
    near = obj(X0 + 60.0, 30.0)  # well clear of every path
    report = check(trajectory, corridor=corridor if np.all(trajectory.y == 0.0) else None, objects=objects(near))
    assert set(report.max_violation) == set(CONSTRAINT_GROUPS) == set(report.worst_index)
    assert all(0.0 <= report.max_violation[g] <= TOL for g in CONSTRAINT_GROUPS), report
    assert report.violated(TOL) == []
    assert all(i == -1 for g, i in report.worst_index.items() if report.max_violation[g] == 0.0)


def test_analytic_arc_meets_the_rk4_to_high_accuracy():
    report = check(arc(10.0, 0.02))
    assert report.max_violation["dynamics"] < 1e-7  # RK4's local error at omega dt = 0.02


# --------------------------------------------------------------------------- bounds groups


@pytest.mark.parametrize(("values", "group", "magnitude", "implied"), [
    ({"velocity": 21.5}, "velocity", 0.7, {"dynamics"}),
    ({"velocity": -0.5}, "velocity", 0.5, {"dynamics"}),
    ({"acceleration": -5.0}, "acceleration", 0.5, {"dynamics"}),
    ({"acceleration": 2.3}, "acceleration", 0.3, {"dynamics"}),
    ({"jerk": -4.5}, "jerk", 0.5, {"dynamics"}),
    ({"jerk": 2.5}, "jerk", 0.5, {"dynamics"}),
    ({"steering_rate": -0.9}, "steering_rate", 0.17, {"dynamics"}),
    # 0.6 rad also exceeds the curvature, a_n = v^2 tan(delta) / L and the friction circle
    ({"steering_angle": 0.6, "curvature": math.tan(0.6) / L}, "steering_angle", 0.06,
     {"curvature", "lateral_acceleration", "friction", "dynamics"}),
    ({"steering_angle": 0.53, "curvature": math.tan(0.53) / L}, "curvature", math.tan(0.53) / L - 0.2,
     {"lateral_acceleration", "friction", "dynamics"}),
])
def test_one_seeded_bound_violation_flags_its_group_at_its_point(values, group, magnitude, implied):
    report = check(seeded(straight(), 20, **values), first_point=1)
    assert flagged(report) == {group} | implied
    assert report.max_violation[group] == pytest.approx(magnitude, abs=1e-9)
    assert report.worst_index[group] == 20


def test_points_before_first_point_are_skipped_except_by_dynamics():
    trajectory = seeded(straight(), 0, velocity=21.5)
    assert flagged(check(trajectory)) == {"velocity", "dynamics"}
    report = check(trajectory, first_point=1)
    assert flagged(report) == {"dynamics"}
    assert report.worst_index["dynamics"] == 1  # point 1 does not follow from point 0


def test_lateral_acceleration_on_a_consistent_arc():
    kappa = 3.5 / 10.0**2  # a_n = 3.5 m/s^2 at 10 m/s, steering and curvature inside their bounds
    report = check(arc(10.0, kappa), first_point=1)
    assert flagged(report) == {"lateral_acceleration"}
    assert report.max_violation["lateral_acceleration"] == pytest.approx(0.5, abs=1e-9)
    assert report.worst_index["lateral_acceleration"] == 1


def test_friction_circle_with_widened_acceleration_bounds():
    ocp = dataclasses.replace(VEHICLE.limits.ocp, acceleration=(-12.0, 2.0))
    vehicle = dataclasses.replace(VEHICLE, limits=dataclasses.replace(VEHICLE.limits, ocp=ocp))
    trajectory = deceleration(20.0, -10.0)
    report = check_trajectory(trajectory, vehicle=vehicle, params=PARAMS)
    assert flagged(report) == {"friction"}
    assert report.max_violation["friction"] == pytest.approx(10.0 - 9.81, abs=1e-9)
    # The shipped bounds reject the same trajectory for its acceleration as well.
    assert flagged(check(trajectory)) == {"acceleration", "friction"}


# --------------------------------------------------------------------------- dynamics


def test_displaced_point_is_a_dynamics_defect():
    report = check(seeded(straight(), 20, y=0.3), first_point=1)
    assert flagged(report) == {"dynamics"}
    assert report.max_violation["dynamics"] == pytest.approx(0.3, abs=1e-9)
    assert report.worst_index["dynamics"] == 20


def test_dynamics_defects_on_the_arc():
    clean = arc(10.0, 0.02)
    wrapped = seeded(clean, 30, heading=clean.heading[30] + 2.0 * math.pi)
    assert check(wrapped).max_violation["dynamics"] < 1e-7  # headings compare wrapped
    turned = check(seeded(clean, 30, heading=clean.heading[30] + 0.05))
    assert turned.max_violation["dynamics"] > 0.04 and turned.worst_index["dynamics"] in (30, 31)
    curvature = check(seeded(clean, 30, curvature=0.03))  # the field must equal tan(delta) / L
    assert curvature.max_violation["dynamics"] == pytest.approx(0.01, abs=1e-7)
    assert curvature.worst_index["dynamics"] == 30
    slow = check(clean.with_points(velocity=clean.velocity * 0.9))  # positions no longer follow v
    assert slow.max_violation["dynamics"] == pytest.approx(0.1, abs=1e-3)  # 1 m/s * 0.1 s per step


def test_non_increasing_time_is_reported_without_crashing():
    trajectory = straight()
    t = trajectory.t.copy()
    t[30] = t[29]
    report = check(trajectory.with_points(t=t))
    assert report.max_violation["dynamics"] == NON_FINITE_VIOLATION
    assert report.worst_index["dynamics"] == 30


# --------------------------------------------------------------------------- corridor


@pytest.mark.parametrize(("y0", "heading", "edge"), [(-0.3, -0.01, -1.75), (4.0, 0.01, 5.25)],
                         ids=["right", "left"])
def test_corridor_flags_a_trajectory_drifting_out_of_the_lanes(corridor, y0, heading, edge):
    # The lanes span y in [-1.75, 5.25] m (right lane plus the passing lane). The line drifts
    # 0.5 m over 50 m, so the front circle (3.0 m ahead of the rear axle) at the last point is worst.
    assert check(straight(), corridor=corridor).max_violation["corridor"] == 0.0
    trajectory = straight(y0=y0, heading=heading)
    report = check(trajectory, corridor=corridor, first_point=1)
    assert flagged(report) == {"corridor"}
    lateral = trajectory.y[-1] + EGO_OFFSETS[-1] * math.sin(heading)
    expected = EGO_RADIUS + PARAMS.corridor.margin - abs(lateral - edge)
    assert 0.3 < expected < 0.7
    assert report.max_violation["corridor"] == pytest.approx(expected, abs=1e-5)
    assert report.worst_index["corridor"] == N - 1
    hinted = check(trajectory, corridor=corridor, first_point=1, corridor_s_hint=X0)
    assert hinted.max_violation["corridor"] == pytest.approx(report.max_violation["corridor"], abs=1e-12)


def test_corridor_is_skipped_without_a_corridor():
    assert check(straight(y0=-3.0)).max_violation["corridor"] == 0.0


# --------------------------------------------------------------------------- obstacles


def test_object_on_the_path_at_the_right_time():
    # Ego circles are 3.0 m, 1.4 m and -0.2 m ahead of the rear axle at x = 100 + 10 t. A 1 m box
    # (one circle) crossing at vy = 5 m/s reaches (133, 0) at t = 3 s, exactly the front circle then.
    crossing = obj(133.0, -15.0, vy=5.0)
    report = check(straight(), objects=objects(crossing), first_point=1)
    assert flagged(report) == {"obstacles"}
    assert report.max_violation["obstacles"] == pytest.approx(1.0, abs=1e-9)
    assert report.worst_index["obstacles"] == 30
    early = obj(133.0, -5.0, vy=5.0)  # on the line at t = 1 s, gone 10 m by the time the ego gets there
    assert check(straight(), objects=objects(early)).max_violation["obstacles"] == 0.0


def test_ellipse_margins_set_the_violation_magnitude():
    # A stationary 1 m box 1.0 m to the side of the path: d_lon = 0 at t = 3 s (front circle),
    # so h = (1.0 / B)^2 with B = r_ego + r_obj + lateral_margin.
    beside = obj(133.0, 1.0)
    report = check(straight(), objects=objects(beside), first_point=1)
    b = EGO_RADIUS + math.sqrt(0.5) + PARAMS.obstacles.lateral_margin
    assert report.max_violation["obstacles"] == pytest.approx(1.0 - (1.0 / b) ** 2, abs=1e-9)
    assert report.worst_index["obstacles"] == 30


def _path(probability: float, poses) -> PredictedPath:
    return PredictedPath(probability=probability, time_step=0.5, poses=np.asarray(poses, dtype=np.float64))


STAY = [[133.0, -15.0, 0.0]] * 12  # 5.5 s parked beside the road
CROSS = [[133.0, -15.0 + 2.5 * k, 0.0] for k in range(12)]  # 5 m/s north, on the line at t = 3 s


@pytest.mark.parametrize(("vy", "paths", "expect"), [
    (5.0, (), 1.0),  # no prediction: constant velocity crosses at t = 3 s
    (5.0, (_path(0.9, STAY),), 0.0),  # the predicted path wins over the velocity
    (0.0, (_path(0.9, CROSS),), 1.0),  # a standing object predicted to cross
    (0.0, (_path(0.05, CROSS),), 0.0),  # an unlikely path is ignored: constant (zero) velocity
    (0.0, (_path(0.6, STAY), _path(0.4, CROSS)), 1.0),  # every likely hypothesis counts
])
def test_constant_velocity_versus_predicted_paths(vy, paths, expect):
    report = check(straight(), objects=objects(obj(133.0, -15.0, vy=vy, paths=paths)), first_point=1)
    assert report.max_violation["obstacles"] == pytest.approx(expect, abs=1e-9)
    assert report.worst_index["obstacles"] == (30 if expect else -1)


@pytest.mark.parametrize(("x", "considered"), [(97.0, False), (98.5, True)], ids=["behind", "beside"])
def test_objects_behind_the_rear_axle_are_ignored(x, considered):
    faster = obj(x, 0.0, vx=12.0)  # catches up with the ego's rear circle within 1.4 s
    report = check(straight(), objects=objects(faster), first_point=1)
    assert (report.max_violation["obstacles"] > 0.1) is considered


def test_unlikely_objects_are_ignored():
    ghost = obj(133.0, 0.0, probability=0.05)
    assert check(straight(), objects=objects(ghost)).max_violation["obstacles"] == 0.0
    assert check(straight(), objects=objects()).max_violation["obstacles"] == 0.0


def test_many_objects_are_checked_as_each_one_alone(corridor):
    """15 objects in one list: the worst obstacle violation is the worst of the objects checked one by one
    (nothing is skipped or mixed up when the list is long; how fast is `hplan bench supervision`'s to say)."""
    items = [obj(110.0 + 6.0 * i, (-1) ** i * (4.0 if i % 4 else 0.5), vx=3.0, length=4.5, width=1.8, id=i,
                 paths=(_path(0.7, [[110.0 + 6.0 * i + k, 4.0, 0.0] for k in range(12)]),) if i % 3 == 0 else ())
             for i in range(15)]
    trajectory = straight()
    together = check(trajectory, objects=objects(*items), corridor=corridor, first_point=1)
    alone = [check(trajectory, objects=objects(item), corridor=corridor, first_point=1).max_violation["obstacles"]
             for item in items]
    assert max(alone) > 0.0  # some objects are in the way
    assert together.max_violation["obstacles"] == pytest.approx(max(alone))


# --------------------------------------------------------------------------- non-finite input


@pytest.mark.parametrize(("field", "expected"), [
    ("x", {"dynamics", "corridor", "obstacles"}),
    ("velocity", {"velocity", "lateral_acceleration", "friction", "dynamics", "obstacles"}),
    ("steering_angle", {"steering_angle", "curvature", "lateral_acceleration", "friction", "dynamics"}),
    ("jerk", {"jerk", "dynamics"}),
    ("t", {"dynamics", "obstacles"}),
    ("heading", {"dynamics", "corridor", "obstacles"}),
])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_points_are_flagged_not_crashing(corridor, field, expected, bad):
    near = obj(140.0, 6.0)
    report = check(seeded(straight(), 10, **{field: bad}), corridor=corridor, objects=objects(near), first_point=1)
    assert expected <= flagged(report)
    assert all(report.max_violation[g] == NON_FINITE_VIOLATION for g in expected)
    assert all(math.isfinite(v) for v in report.max_violation.values())


@pytest.mark.parametrize("bad", [
    {"x": math.nan}, {"probability": math.nan}, {"length": math.nan}, {"vx": math.inf},
    {"paths": (_path(0.9, [[133.0, math.nan, 0.0]] * 12),)},
])
def test_non_finite_objects_are_flagged(bad):
    kwargs = {"x": 160.0, "y": 20.0} | bad
    report = check(straight(), objects=objects(obj(**kwargs)), first_point=1)
    assert report.max_violation["obstacles"] == NON_FINITE_VIOLATION


def test_empty_and_single_point_trajectories_do_not_crash():
    assert check(make(n=0)).violated(TOL) == ["dynamics"]
    assert check(make(n=1, velocity=5.0), objects=objects(obj(101.0, 0.0))).violated(TOL) == []


# --------------------------------------------------------------------------- messages


def test_check_messages_equals_check_trajectory(corridor):
    trajectory = seeded(straight(y0=-0.8), 20, velocity=21.0)
    scene = objects(obj(133.0, -15.0, vy=5.0, id=3),
                    obj(150.0, -15.0, length=4.5, width=1.8, id=4, paths=(_path(0.8, CROSS),)))
    direct = check(trajectory, corridor=corridor, objects=scene, first_point=1)
    assert {"velocity", "dynamics", "corridor", "obstacles"} <= flagged(direct)
    via = check_messages(trajectory_to_msg(trajectory), vehicle=VEHICLE, params=PARAMS,
                         objects_msg=object_list_to_msg(scene), corridor=corridor, first_point=1)
    assert via == direct
