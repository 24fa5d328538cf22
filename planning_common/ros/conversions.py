"""The one place where planning_msgs messages and core types meet.

Node adapters convert at the edge with these functions and hand cores plain
dataclasses. Conversions carry values faithfully -- NaN and absurd numbers
included -- because validation belongs to the nodes' cores, not to transport.
Every pair round-trips (tests/unit/test_conversions.py).
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose
from planning_msgs import msg as pm

from planning_common.explanation import ObjectPrediction, PlannerExplanation
from planning_common.geometry import quaternion_to_yaw, yaw_to_quaternion
from planning_common.scene import (EgoState, LightState, ObjectClass, ObjectList, Pose2D, PredictedPath, Route,
                                   TrackedObject, TrafficLight, TrafficLightStates)
from planning_common.supervision import Initialization, SupervisionReport
from planning_common.trajectory import POINT_FIELDS, Trajectory, TrajectorySource

_MSG_POINT_FIELDS = ("time_from_start",) + POINT_FIELDS[1:]  # the msg spells t as time_from_start


# ------------------------------------------------------------------ time


def time_to_seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def time_to_nanoseconds(stamp: Time) -> int:
    """Exact integer nanoseconds (lock-step bookkeeping must not round)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def seconds_to_time(seconds: float) -> Time:
    """builtin_interfaces/Time of a non-negative, finite time in seconds (rounded to the nanosecond)."""
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ValueError(f"a ROS time must be finite and non-negative, got {seconds}")
    nanoseconds = round(seconds * 1e9)
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


# ------------------------------------------------------------------ poses


def pose_to_msg(pose: Pose2D, z: float = 0.0) -> Pose:
    msg = Pose()
    msg.position.x, msg.position.y, msg.position.z = float(pose.x), float(pose.y), float(z)
    qx, qy, qz, qw = yaw_to_quaternion(pose.heading)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = qx, qy, qz, qw
    return msg


def pose_from_msg(msg: Pose) -> Pose2D:
    """Total: a quaternion without an orientation (zero, NaN or infinite) gives a NaN heading, so that
    the core receiving it decides (a controller stops, a planner rejects it), not the conversion."""
    q = msg.orientation
    try:
        heading = float(quaternion_to_yaw(q.x, q.y, q.z, q.w))
    except ValueError:
        heading = math.nan
    return Pose2D(msg.position.x, msg.position.y, heading)


# ------------------------------------------------------------------ trajectory


def trajectory_to_msg(trajectory: Trajectory) -> pm.Trajectory:
    msg = pm.Trajectory()
    msg.header.frame_id = trajectory.frame_id
    msg.header.stamp = seconds_to_time(trajectory.stamp)
    msg.source = int(trajectory.source)
    msg.sequence_number = int(trajectory.sequence_number)
    msg.initialized_from_vehicle_state = bool(trajectory.initialized_from_vehicle_state)
    points = []
    for row in trajectory.points():
        point = pm.TrajectoryPoint()
        for name, value in zip(_MSG_POINT_FIELDS, row):
            setattr(point, name, float(value))
        points.append(point)
    msg.points = points
    return msg


def trajectory_from_msg(msg: pm.Trajectory) -> Trajectory:
    """A Trajectory from a message; an unknown source enum raises ValueError."""
    rows = np.array([[getattr(p, name) for name in _MSG_POINT_FIELDS] for p in msg.points], dtype=np.float64)
    return Trajectory.from_points(
        rows.reshape(-1, len(POINT_FIELDS)),
        stamp=time_to_seconds(msg.header.stamp),
        source=TrajectorySource(msg.source),
        sequence_number=msg.sequence_number,
        initialized_from_vehicle_state=msg.initialized_from_vehicle_state,
        frame_id=msg.header.frame_id,
    )


# ------------------------------------------------------------------ ego


def ego_state_to_msg(state: EgoState) -> pm.EgoState:
    msg = pm.EgoState()
    msg.header.frame_id = state.frame_id
    msg.header.stamp = seconds_to_time(state.stamp)
    msg.pose = pose_to_msg(state.pose)
    msg.velocity, msg.acceleration = float(state.velocity), float(state.acceleration)
    msg.yaw_rate, msg.steering_angle = float(state.yaw_rate), float(state.steering_angle)
    return msg


def ego_state_from_msg(msg: pm.EgoState) -> EgoState:
    return EgoState(stamp=time_to_seconds(msg.header.stamp), pose=pose_from_msg(msg.pose), velocity=msg.velocity,
                    acceleration=msg.acceleration, yaw_rate=msg.yaw_rate, steering_angle=msg.steering_angle,
                    frame_id=msg.header.frame_id)


# ------------------------------------------------------------------ objects


def predicted_path_to_msg(path: PredictedPath) -> pm.PredictedPath:
    msg = pm.PredictedPath()
    msg.probability, msg.time_step = float(path.probability), float(path.time_step)
    msg.poses = poses_to_msgs(path.poses)
    return msg


def poses_to_msgs(poses: np.ndarray) -> list[Pose]:
    """``Pose`` messages of an ``(n, 3)`` array of x, y and heading, as :func:`pose_to_msg` makes them one by
    one, with the quaternions computed at once (a predicted path: the planner's cycle budget)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    _, _, qz, qw = yaw_to_quaternion(poses[:, 2])
    messages = []
    for x, y, z, w in zip(poses[:, 0].tolist(), poses[:, 1].tolist(), qz.tolist(), qw.tolist()):
        msg = Pose()  # position.z, orientation.x and .y: 0.0
        msg.position.x, msg.position.y = x, y
        msg.orientation.z, msg.orientation.w = z, w
        messages.append(msg)
    return messages


def predicted_path_from_msg(msg: pm.PredictedPath) -> PredictedPath:
    poses = [(p.x, p.y, p.heading) for p in map(pose_from_msg, msg.poses)]
    return PredictedPath(probability=msg.probability, time_step=msg.time_step, poses=np.array(poses).reshape(-1, 3))


def object_to_msg(obj: TrackedObject) -> pm.Object:
    msg = pm.Object()
    msg.id, msg.object_class = int(obj.id), int(obj.object_class)
    msg.pose = pose_to_msg(obj.pose)
    msg.velocity.x, msg.velocity.y = (float(v) for v in obj.velocity)
    msg.acceleration.x, msg.acceleration.y = (float(a) for a in obj.acceleration)
    msg.dimensions.x, msg.dimensions.y, msg.dimensions.z = float(obj.length), float(obj.width), float(obj.height)
    msg.existence_probability = float(obj.existence_probability)
    msg.predicted_paths = [predicted_path_to_msg(p) for p in obj.predicted_paths]
    return msg


def object_from_msg(msg: pm.Object) -> TrackedObject:
    """A TrackedObject; an unknown class enum raises ValueError."""
    return TrackedObject(
        id=msg.id, object_class=ObjectClass(msg.object_class), pose=pose_from_msg(msg.pose),
        velocity=(msg.velocity.x, msg.velocity.y), acceleration=(msg.acceleration.x, msg.acceleration.y),
        length=msg.dimensions.x, width=msg.dimensions.y, height=msg.dimensions.z,
        existence_probability=msg.existence_probability,
        predicted_paths=tuple(predicted_path_from_msg(p) for p in msg.predicted_paths),
    )


def object_list_to_msg(objects: ObjectList) -> pm.ObjectList:
    msg = pm.ObjectList()
    msg.header.frame_id = objects.frame_id
    msg.header.stamp = seconds_to_time(objects.stamp)
    msg.objects = [object_to_msg(o) for o in objects.objects]
    return msg


def object_list_from_msg(msg: pm.ObjectList) -> ObjectList:
    return ObjectList(stamp=time_to_seconds(msg.header.stamp), objects=tuple(object_from_msg(o) for o in msg.objects),
                      frame_id=msg.header.frame_id)


# ------------------------------------------------------------------ lights, route


def traffic_lights_to_msg(lights: TrafficLightStates) -> pm.TrafficLightStates:
    msg = pm.TrafficLightStates()
    msg.header.frame_id = "map"
    msg.header.stamp = seconds_to_time(lights.stamp)
    msg.lights = [pm.TrafficLightState(regulatory_element_id=int(light.regulatory_element_id), state=int(light.state))
                  for light in lights.lights]
    return msg


def traffic_lights_from_msg(msg: pm.TrafficLightStates) -> TrafficLightStates:
    """TrafficLightStates; an unknown state enum raises ValueError."""
    return TrafficLightStates(stamp=time_to_seconds(msg.header.stamp), lights=tuple(
        TrafficLight(light.regulatory_element_id, LightState(light.state)) for light in msg.lights))


def route_to_msg(route: Route) -> pm.Route:
    msg = pm.Route()
    msg.header.frame_id = route.frame_id
    msg.header.stamp = seconds_to_time(route.stamp)
    msg.map_id = route.map_id
    msg.lanelet_ids = [int(i) for i in route.lanelet_ids]
    msg.goal_pose = pose_to_msg(route.goal)
    return msg


def route_from_msg(msg: pm.Route) -> Route:
    return Route(stamp=time_to_seconds(msg.header.stamp), map_id=msg.map_id,
                 lanelet_ids=tuple(int(i) for i in msg.lanelet_ids), goal=pose_from_msg(msg.goal_pose),
                 frame_id=msg.header.frame_id)


# ------------------------------------------------------------------ supervision status


def explanation_to_msg(explanation: PlannerExplanation) -> pm.PlannerExplanation:
    msg = pm.PlannerExplanation()
    msg.header.frame_id = "map"
    msg.header.stamp = seconds_to_time(explanation.stamp)
    msg.reference_sequence_number = int(explanation.reference_sequence_number)
    msg.agent_ids = [int(v) for v in explanation.agent_ids]
    msg.agent_attention = [float(v) for v in explanation.agent_attention]
    msg.map_element_ids = [int(v) for v in explanation.map_element_ids]
    msg.map_element_attention = [float(v) for v in explanation.map_element_attention]
    msg.object_predictions = [pm.ObjectPrediction(object_id=int(p.object_id),
                                                  predicted_paths=[predicted_path_to_msg(path)
                                                                   for path in p.predicted_paths])
                              for p in explanation.object_predictions]
    msg.grounding_time_step = float(explanation.grounding_time_step)
    msg.lateral_offset_to_route = [float(v) for v in explanation.lateral_offset_to_route]
    msg.distance_to_corridor = [float(v) for v in explanation.distance_to_corridor]
    return msg


def explanation_from_msg(msg: pm.PlannerExplanation) -> PlannerExplanation:
    return PlannerExplanation(
        stamp=time_to_seconds(msg.header.stamp), reference_sequence_number=msg.reference_sequence_number,
        agent_ids=np.array(msg.agent_ids, dtype=np.int64), agent_attention=np.array(msg.agent_attention),
        map_element_ids=np.array(msg.map_element_ids, dtype=np.int64),
        map_element_attention=np.array(msg.map_element_attention),
        object_predictions=tuple(ObjectPrediction(p.object_id, tuple(predicted_path_from_msg(path)
                                                                     for path in p.predicted_paths))
                                 for p in msg.object_predictions),
        grounding_time_step=msg.grounding_time_step,
        lateral_offset_to_route=np.array(msg.lateral_offset_to_route),
        distance_to_corridor=np.array(msg.distance_to_corridor))


def supervision_report_to_msg(report: SupervisionReport) -> pm.SupervisionStatus:
    """``planning_msgs/SupervisionStatus`` of a ``planning_common.supervision.SupervisionReport``.

    The per-group dictionaries become the parallel arrays ``constraint_groups`` /
    ``max_violation`` / ``max_slack`` in ``max_violation``'s key order.
    """
    msg = pm.SupervisionStatus()
    msg.header.frame_id = "map"
    msg.header.stamp = seconds_to_time(report.stamp)
    msg.reference_sequence_number = int(report.reference_sequence_number)
    msg.reference_source = int(report.reference_source)
    msg.output_sequence_number = int(report.output_sequence_number)
    msg.success = bool(report.success)
    msg.solver_status = str(report.solver_status)
    msg.iterations = int(report.iterations)
    msg.solve_time = float(report.solve_time)
    msg.realtime_budget_exceeded = bool(report.realtime_budget_exceeded)
    msg.initialization = int(report.initialization)
    groups = list(report.max_violation)
    if set(report.max_slack) != set(groups):
        raise ValueError(f"max_slack groups {sorted(report.max_slack)} differ from max_violation's {sorted(groups)}")
    msg.constraint_groups = [str(g) for g in groups]
    msg.max_violation = [float(report.max_violation[g]) for g in groups]
    msg.max_slack = [float(report.max_slack[g]) for g in groups]
    msg.reason = str(report.reason)
    return msg


def supervision_report_from_msg(msg: pm.SupervisionStatus) -> SupervisionReport:
    """A ``SupervisionReport``; an unknown initialization or source enum or unequal array lengths raise
    ValueError."""
    groups, violations, slacks = list(msg.constraint_groups), list(msg.max_violation), list(msg.max_slack)
    if not len(groups) == len(violations) == len(slacks):
        raise ValueError(f"constraint_groups, max_violation and max_slack have {len(groups)}, {len(violations)} "
                         f"and {len(slacks)} entries; they must be parallel")
    return SupervisionReport(
        stamp=time_to_seconds(msg.header.stamp), reference_sequence_number=int(msg.reference_sequence_number),
        reference_source=TrajectorySource(msg.reference_source),
        output_sequence_number=int(msg.output_sequence_number), success=bool(msg.success),
        solver_status=msg.solver_status, iterations=int(msg.iterations), solve_time=float(msg.solve_time),
        realtime_budget_exceeded=bool(msg.realtime_budget_exceeded),
        initialization=Initialization(msg.initialization),
        max_violation={g: float(v) for g, v in zip(groups, violations)},
        max_slack={g: float(s) for g, s in zip(groups, slacks)},
        reason=msg.reason,
    )
