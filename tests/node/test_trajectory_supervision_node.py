"""trajectory_supervision_node.node in one process: fed on the global topics with a feasible reference on
test_track it publishes a SUPERVISED trajectory on /planning/supervised paired with a successful
SupervisionStatus, plus markers; a NaN reference or a missing ego state give a failed status every
cycle and no trajectory; an unconvertible message is reported, not fatal."""

from __future__ import annotations

import re

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import Marker

from planning_common.interfaces import T, ros_remap_args
from planning_common.maps import HDMap
from planning_common.ros.conversions import (ego_state_to_msg, object_list_to_msg, route_to_msg,
                                             seconds_to_time, trajectory_from_msg, trajectory_to_msg)
from planning_common.ros.qos import create_topic_publisher, create_topic_subscription
from planning_common.scene import EgoState, ObjectList, Pose2D
from planning_common.trajectory import POINT_FIELDS, Trajectory, TrajectorySource
from trajectory_supervision_node.node import TrajectorySupervisionNode

EAST = 0.0
SPEED = 8.0  # m/s
START_X = 30.0  # m, on the test_track's straight at y = 0


def _reference(stamp: float, sequence_number: int, *, nan: bool = False) -> Trajectory:
    """8 s at 0.5 s, straight east along the lane at constant speed."""
    points = np.zeros((17, len(POINT_FIELDS)))
    t = np.arange(17) * 0.5
    points[:, POINT_FIELDS.index("t")] = t
    points[:, POINT_FIELDS.index("x")] = START_X + SPEED * t
    points[:, POINT_FIELDS.index("velocity")] = SPEED
    if nan:
        points[5, POINT_FIELDS.index("y")] = np.nan
    return Trajectory.from_points(points, stamp=stamp, source=TrajectorySource.LEARNED_REFERENCE,
                                  sequence_number=sequence_number)


class Harness:
    def __init__(self, ros, *, chain: bool = True) -> None:
        self.ros = ros
        node = ros.node("trajectory_supervision", cli_args=ros_remap_args("trajectory_supervision"),
                        parameter_overrides=[Parameter("map", value="test_track"),
                                             Parameter("chain_on_arrival", value=chain)])
        self.adapter = TrajectorySupervisionNode(node)
        self.peer = ros.node("peer")
        self.publishers = {key: create_topic_publisher(self.peer, key)
                           for key in (T.REFERENCE, T.EGO_STATE, T.OBJECTS, T.ROUTE)}
        self.trajectories, self.statuses, self.markers, self.diagnostics = [], [], [], []
        # Deep queues: the node's solve blocks the shared executor, and every message must be seen.
        create_topic_subscription(self.peer, T.SUPERVISED, lambda m: self.trajectories.append(trajectory_from_msg(m)),
                                  depth=100)
        create_topic_subscription(self.peer, T.SUPERVISION_STATUS, self.statuses.append, depth=100)
        create_topic_subscription(self.peer, T.SUPERVISION_MARKERS, self.markers.append, depth=100)
        create_topic_subscription(self.peer, T.DIAGNOSTICS, lambda m: self.diagnostics.extend(
            s for s in m.status if s.name == "trajectory_supervision"), depth=100)
        self.sequence = 0

    def now(self) -> float:
        return self.peer.get_clock().now().nanoseconds * 1e-9

    def publish_route(self) -> None:
        track = HDMap.load_shipped("test_track")
        route = track.plan_route(Pose2D(20.0, 0.0, EAST), Pose2D(450.0, 0.0, EAST)).to_route(0.0)
        self.publishers[T.ROUTE].publish(route_to_msg(route))  # latched: sent once

    def publish(self, *, ego: bool = True, nan: bool = False) -> None:
        stamp = self.now()
        self.sequence += 1
        self.publishers[T.REFERENCE].publish(trajectory_to_msg(_reference(stamp, self.sequence, nan=nan)))
        if ego:
            self.publishers[T.EGO_STATE].publish(ego_state_to_msg(EgoState(stamp, Pose2D(START_X, 0.0, EAST), SPEED,
                                                                           0.0, 0.0, 0.0)))
        self.publishers[T.OBJECTS].publish(object_list_to_msg(ObjectList(stamp)))

    def feed_until(self, predicate, *, timeout: float, **kwargs) -> bool:
        return self.ros.spin_until(lambda: self.publish(**kwargs) or predicate(), timeout=timeout, step=0.05)


def test_supervises_a_feasible_reference_and_pairs_trajectory_and_status(ros):
    h = Harness(ros)
    h.publish_route()
    assert h.feed_until(lambda: bool(h.trajectories), timeout=8.0), \
        f"no supervised trajectory; statuses: {[s.reason for s in h.statuses[-3:]]}"
    plan = h.trajectories[0]
    assert plan.source == TrajectorySource.SUPERVISED and plan.is_finite() and len(plan) >= 2
    assert abs(plan.x[0] - START_X) < 2.0 and abs(plan.y[0]) < 0.5
    def paired():
        return next((s for s in h.statuses if s.output_sequence_number == plan.sequence_number), None)

    assert h.ros.spin_until(lambda: paired() is not None, timeout=2.0)
    status = paired()
    assert status.success
    assert status.output_sequence_number != 0 and status.reason == ""
    assert 1 <= status.reference_sequence_number <= h.sequence
    assert list(status.constraint_groups) and len(status.max_violation) == len(status.constraint_groups)
    # Markers every cycle: a DELETEALL first, then circles and corridor on success.
    assert h.ros.spin_until(lambda: any(any(m.ns == "ego_circles" for m in a.markers) for a in h.markers), timeout=2.0)
    success_markers = next(a for a in h.markers if any(m.ns == "ego_circles" for m in a.markers)).markers
    assert success_markers[0].action == Marker.DELETEALL and any(m.ns == "corridor" for m in success_markers)
    assert h.ros.spin_until(lambda: any(s.level == DiagnosticStatus.OK and s.message == "supervised"
                                        for s in h.diagnostics), timeout=2.0)


def test_missing_ego_and_nan_reference_fail_every_cycle_without_a_trajectory(ros):
    h = Harness(ros, chain=False)  # the timer's cycles (with chaining a cycle per reference, see below)
    h.publish_route()
    # No ego state ever: a failed status on every cycle (10 Hz), no trajectory, the reason in the markers.
    # (The cycles before the first reference arrived say "no reference received" instead.)
    assert h.feed_until(lambda: any("no ego state" in s.reason for s in h.statuses), timeout=3.0, ego=False)
    first = next(i for i, s in enumerate(h.statuses) if "no ego state" in s.reason)
    assert h.feed_until(lambda: len(h.statuses) >= first + 6, timeout=3.0, ego=False)
    # One status per 0.1 s cycle, judged on the cycles' own stamps (wall time would flake under load).
    gaps = np.diff([s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in h.statuses[first:]])
    assert np.all(gaps > 0.0) and 0.05 <= float(np.median(gaps)) <= 0.2
    assert all(not s.success and s.output_sequence_number == 0 and "no ego state" in s.reason
               for s in h.statuses[first:])
    assert not h.trajectories
    assert h.ros.spin_until(lambda: any(len(a.markers) == 2 and a.markers[1].ns == "reason"
                                        and "no ego state" in a.markers[1].text for a in h.markers), timeout=2.0)

    # A NaN reference (with an ego state): failed status naming NaN, paired with that reference, no trajectory.
    h.statuses.clear()
    assert h.feed_until(lambda: sum("NaN" in s.reason for s in h.statuses) >= 3, timeout=5.0, nan=True)
    failed = [s for s in h.statuses if "NaN" in s.reason]
    assert all(not s.success and s.output_sequence_number == 0 and 1 <= s.reference_sequence_number <= h.sequence
               for s in failed)
    assert not h.trajectories
    assert h.ros.spin_until(lambda: any(s.level == DiagnosticStatus.WARN and "NaN" in s.message
                                        for s in h.diagnostics), timeout=2.0)


def test_an_unconvertible_message_is_reported_and_the_node_lives_on(ros):
    h = Harness(ros)
    h.publish_route()
    bad = trajectory_to_msg(_reference(h.now(), 99))
    bad.source = 42  # no such TrajectorySource
    h.publishers[T.REFERENCE].publish(bad)
    assert h.ros.spin_until(lambda: any("reference message unusable" in s.reason for s in h.statuses), timeout=3.0)
    assert not h.trajectories
    # A good reference afterwards is supervised as usual.
    assert h.feed_until(lambda: bool(h.trajectories), timeout=8.0)

    # A core that raises gives a failed status and an ERROR diagnostic, and the node keeps cycling.
    def broken(inputs):
        raise RuntimeError("solver exploded")

    h.adapter.planner.plan = broken
    h.trajectories.clear()
    assert h.feed_until(lambda: sum("solver exploded" in s.reason for s in h.statuses) >= 2, timeout=3.0)
    assert h.ros.spin_until(lambda: any(s.level == DiagnosticStatus.ERROR and "internal error" in s.message
                                        for s in h.diagnostics), timeout=2.0)
    assert not [s for s in h.statuses if "solver exploded" in s.reason and s.success]
    h.trajectories.clear()
    h.feed_until(lambda: False, timeout=0.3)
    assert not h.trajectories  # nothing published while the core fails


def test_runs_on_simulated_time_and_answers_lock_step(ros):
    node = ros.node("trajectory_supervision", cli_args=ros_remap_args("trajectory_supervision"),
                    parameter_overrides=[Parameter("map", value="test_track"), Parameter("use_sim_time", value=True),
                                         Parameter("lockstep", value=True)])
    adapter = TrajectorySupervisionNode(node)
    assert adapter.settings.lockstep
    peer = ros.node("peer")
    clock = create_topic_publisher(peer, T.CLOCK)
    statuses, acks = [], []
    create_topic_subscription(peer, T.SUPERVISION_STATUS, statuses.append)
    create_topic_subscription(peer, T.STEP_ACK, lambda m: acks.append(m) if m.node_name == "/trajectory_supervision"
                              else None)
    assert ros.spin_until(lambda: bool(acks), timeout=5.0)  # the first deadline, announced before any cycle
    assert set(acks[0].input_topics) >= {T.REFERENCE.value, T.EGO_STATE.value, T.OBJECTS.value, T.ROUTE.value}
    sim_time = 1000.0

    def step() -> None:
        nonlocal sim_time
        sim_time += 0.05
        clock.publish(Clock(clock=seconds_to_time(sim_time)))

    # Answers for cycles on the simulated clock (not the announcements before the first cycle).
    assert ros.spin_until(lambda: step() or (len([a for a in acks if a.header.stamp.sec >= 1000]) >= 2
                                             and bool(statuses)), timeout=5.0, step=0.02)
    assert acks[-1].next_due.sec >= 1000 and statuses[-1].header.stamp.sec >= 1000  # on the simulated clock
    assert not statuses[-1].success and "no reference" in statuses[-1].reason


@pytest.mark.parametrize("overrides, named", [({}, "'map'"), ({"map": "test_track", "period": 2.0}, "period"),
                                              ({"map": "test_track", "params_file": "/nonexistent.yaml"},
                                               "/nonexistent.yaml")])
def test_bad_node_parameters_stop_the_start_with_the_reason(ros, overrides, named):
    from planning_common.ros.runner import StartupError

    node = ros.node("trajectory_supervision", parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    with pytest.raises(StartupError, match=re.escape(named)):
        TrajectorySupervisionNode(node)


def test_off_lockstep_each_reference_is_answered_as_it_arrives(ros):
    """``chain_on_arrival`` (the default, on the car): a cycle per reference, as it comes, not on the next tick;
    the timer's ticks run a cycle only when no reference came for a whole period."""
    h = Harness(ros)
    h.publish_route()
    for _ in range(5):
        h.publish(ego=False)  # each answered at once ("no ego state"), whatever the solve would take
        # Its own answer (a tick's cycle may answer the reference before in between: waiting for any new
        # status once let the last reference's answer arrive after the check).
        assert h.ros.spin_until(lambda: any(s.reference_sequence_number == h.sequence for s in h.statuses),
                                timeout=3.0)
    chain = h.adapter.chain
    assert chain.chained_cycles == 5
    answered = {s.reference_sequence_number for s in h.statuses}
    assert set(range(1, 6)) <= answered, answered
