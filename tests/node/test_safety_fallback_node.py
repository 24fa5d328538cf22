"""safety_fallback_node.node in one process: fed on the global topics it plans a FALLBACK
trajectory onto /planning/fallback, says why on /diagnostics, switches to a SAFE_STOP when
the objects go stale, publishes nothing without an ego state, and runs on /clock with
lock-step answers."""

from __future__ import annotations

import math
import time

import pytest

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from planning_common.interfaces import T, ros_remap_args
from planning_common.maps import HDMap
from planning_common.ros.conversions import (ego_state_to_msg, object_list_to_msg, route_to_msg, seconds_to_time,
                                             traffic_lights_to_msg, trajectory_from_msg)
from planning_common.ros.qos import create_topic_publisher, create_topic_subscription
from planning_common.scene import EgoState, ObjectList, Pose2D, TrafficLightStates
from planning_common.trajectory import TrajectorySource
from safety_fallback_node.node import SafetyFallbackNode

EAST = 0.0


def _fallback_status(array):
    return next((s for s in array.status if s.name == "safety_fallback"), None)


def test_plans_on_the_global_topics_and_safe_stops_on_stale_objects(ros):
    node = ros.node("safety_fallback", cli_args=ros_remap_args("safety_fallback"),
                    parameter_overrides=[Parameter("map", value="test_track")])
    SafetyFallbackNode(node)
    peer = ros.node("peer")
    publishers = {key: create_topic_publisher(peer, key) for key in (T.EGO_STATE, T.OBJECTS, T.TRAFFIC_LIGHTS, T.ROUTE)}
    trajectories, statuses = [], []
    create_topic_subscription(peer, T.FALLBACK, lambda m: trajectories.append(trajectory_from_msg(m)))
    create_topic_subscription(peer, T.DIAGNOSTICS,
                              lambda m: statuses.append(s) if (s := _fallback_status(m)) is not None else None)

    # No ego state yet: nothing on /planning/fallback, and diagnostics say why.
    assert ros.spin_until(lambda: any(s.values[0].value == "no_publish" for s in statuses), timeout=5.0)
    assert not trajectories

    track = HDMap.load_shipped("test_track")
    route = track.plan_route(Pose2D(20.0, 0.0, EAST), Pose2D(450.0, 0.0, EAST)).to_route(0.0)
    publishers[T.ROUTE].publish(route_to_msg(route))  # latched: sent once

    def now() -> float:
        return peer.get_clock().now().nanoseconds * 1e-9

    def publish(with_objects: bool) -> None:
        stamp = now()
        publishers[T.EGO_STATE].publish(ego_state_to_msg(EgoState(stamp, Pose2D(30.0, 0.0, EAST), 8.0, 0.0, 0.0, 0.0)))
        publishers[T.TRAFFIC_LIGHTS].publish(traffic_lights_to_msg(TrafficLightStates(stamp)))
        if with_objects:
            publishers[T.OBJECTS].publish(object_list_to_msg(ObjectList(stamp)))

    def feed_until(predicate, *, with_objects: bool, timeout: float) -> bool:
        return ros.spin_until(lambda: publish(with_objects) or predicate(), timeout=timeout, step=0.05)

    assert feed_until(lambda: any(t.source == TrajectorySource.FALLBACK for t in trajectories),
                      with_objects=True, timeout=10.0)
    plan = next(t for t in trajectories if t.source == TrajectorySource.FALLBACK)
    assert len(plan) == 51 and plan.velocity[0] == 8.0 and math.isclose(plan.x[0], 30.0, abs_tol=1e-6)
    assert abs(now() - plan.stamp) < 1.0
    assert feed_until(lambda: any(s.values[0].value == "follow_route" and s.level == DiagnosticStatus.OK
                                  for s in statuses), with_objects=True, timeout=2.0)

    # The objects stop coming: after the 1 s timeout the fallback brakes along the lane.
    trajectories.clear()
    assert feed_until(lambda: any(t.source == TrajectorySource.SAFE_STOP for t in trajectories),
                      with_objects=False, timeout=5.0)
    stop = next(t for t in trajectories if t.source == TrajectorySource.SAFE_STOP)
    assert stop.acceleration[-1] <= 0.0 and stop.velocity[-1] < stop.velocity[0]
    assert feed_until(lambda: any(s.values[0].value == "safe_stop" and "objects stale" in s.message
                                  and s.level == DiagnosticStatus.WARN for s in statuses), with_objects=False, timeout=2.0)


def test_runs_on_simulated_time_and_answers_lock_step(ros):
    node = ros.node("safety_fallback", cli_args=ros_remap_args("safety_fallback"),
                    parameter_overrides=[Parameter("map", value="test_track"), Parameter("use_sim_time", value=True),
                                         Parameter("lockstep", value=True)])
    SafetyFallbackNode(node)
    peer = ros.node("peer")
    publishers = {key: create_topic_publisher(peer, key)
                  for key in (T.CLOCK, T.EGO_STATE, T.OBJECTS, T.TRAFFIC_LIGHTS, T.ROUTE)}
    trajectories, acks = [], []
    create_topic_subscription(peer, T.FALLBACK, lambda m: trajectories.append(trajectory_from_msg(m)))
    create_topic_subscription(peer, T.STEP_ACK, lambda m: acks.append(m) if m.node_name == "/safety_fallback" else None)
    assert ros.spin_until(lambda: bool(acks), timeout=5.0)  # the first deadline, announced before any cycle
    assert set(acks[0].input_topics) >= {T.EGO_STATE.value, T.OBJECTS.value, T.TRAFFIC_LIGHTS.value, T.ROUTE.value}

    track = HDMap.load_shipped("test_track")
    publishers[T.ROUTE].publish(route_to_msg(track.plan_route(Pose2D(20.0, 0.0, EAST),
                                                              Pose2D(450.0, 0.0, EAST)).to_route(0.0)))
    sim_time = 1000.0  # far from the wall clock: a stamp from the wrong clock would be stale

    last_step = [-math.inf]

    def step() -> None:
        # Simulated time runs at the wall clock's pace (spin_until calls this after every callback), and the
        # inputs are stamped at the clock published the step before: the node's clock may lag what was
        # published last, and inputs stamped ahead of it beyond the tolerance are refused (future stamps).
        nonlocal sim_time
        if time.monotonic() - last_step[0] < 0.05:
            return
        last_step[0] = time.monotonic()
        sim_time += 0.05
        publishers[T.CLOCK].publish(Clock(clock=seconds_to_time(sim_time)))
        stamp = sim_time - 0.05
        publishers[T.EGO_STATE].publish(ego_state_to_msg(EgoState(stamp, Pose2D(30.0, 0.0, EAST), 5.0, 0.0,
                                                                  0.0, 0.0)))
        publishers[T.OBJECTS].publish(object_list_to_msg(ObjectList(stamp)))
        publishers[T.TRAFFIC_LIGHTS].publish(traffic_lights_to_msg(TrafficLightStates(stamp)))

    assert ros.spin_until(lambda: step() or any(t.source == TrajectorySource.FALLBACK for t in trajectories),
                          timeout=10.0, step=0.05)
    plan = next(t for t in trajectories if t.source == TrajectorySource.FALLBACK)
    assert 1000.0 <= plan.stamp <= sim_time  # on the simulated clock (inputs stamped a step behind it)
    # An answer per cycle, stamped and due on the simulated clock (the announcements before the first cycle,
    # again while the node's match counts moved, are stamped before the clock came).
    assert ros.spin_until(lambda: step() or len([a for a in acks if a.header.stamp.sec >= 1000]) >= 2,
                          timeout=5.0, step=0.02)
    assert acks[-1].header.stamp.sec >= 1000 and acks[-1].next_due.sec >= 1000


def test_a_params_file_overrides_a_core_parameter_that_ros_then_shows(ros, tmp_path):
    overrides = tmp_path / "overrides.yaml"
    overrides.write_text("/**:\n  ros__parameters:\n    objects:\n      stop_gap: 6.5\n    speed_cap: 9.0\n")
    node = ros.node("safety_fallback", cli_args=["--ros-args", "--params-file", str(overrides)],
                    parameter_overrides=[Parameter("map", value="test_track")])
    adapter = SafetyFallbackNode(node)
    assert adapter.planner.params.objects.stop_gap == 6.5 and adapter.planner.params.speed_cap == 9.0
    assert node.get_parameter("objects.stop_gap").value == 6.5  # what `ros2 param get` shows
    descriptor = node.describe_parameter("objects.stop_gap")
    assert descriptor.floating_point_range[0].from_value == 0.5 and "[m]" in descriptor.description


@pytest.mark.parametrize("override, named", [("objects:\n      stop_gapp: 6.5", "objects.stop_gapp"),
                                             ("objects:\n      stop_gap: 100.0", "objects.stop_gap")],
                         ids=["unknown", "out_of_range"])
def test_a_bad_override_stops_the_start_with_its_name(ros, tmp_path, override, named):
    from planning_common.ros.runner import StartupError

    overrides = tmp_path / "overrides.yaml"
    overrides.write_text(f"/**:\n  ros__parameters:\n    {override}\n")
    node = ros.node("safety_fallback", cli_args=["--ros-args", "--params-file", str(overrides)],
                    parameter_overrides=[Parameter("map", value="test_track")])
    with pytest.raises(StartupError, match=named):
        SafetyFallbackNode(node)
