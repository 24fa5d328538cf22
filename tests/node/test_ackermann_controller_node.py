"""The controller node in-process: commands on ROS and CAN, controlled stop, bus failure, bad parameters."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import uuid
from pathlib import Path

import can
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from planning_msgs.msg import ActuatorCommand
from rclpy.parameter import Parameter

from ackermann_controller_node.node import NODE_KEY, ControllerNode
from planning_common.interfaces import T, ros_remap_args
from planning_common.resampling import straight_line_trajectory
from planning_common.ros.conversions import ego_state_to_msg, time_to_seconds, trajectory_to_msg
from planning_common.ros.qos import create_topic_publisher, create_topic_subscription
from planning_common.scene import EgoState, Pose2D
from planning_common.trajectory import TrajectorySource
from planning_common.vehicle_interface import COMMAND_IDS, FrameChecker, VehicleMode, open_bus

PROJECT_ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def channel():
    """A virtual CAN channel of this test only."""
    return f"ackermann-test-{uuid.uuid4().hex}"


@pytest.fixture
def rig(ros, channel):
    """The controller node, a test node publishing its inputs, and a vehicle-side bus."""
    node = ros.node(NODE_KEY, cli_args=ros_remap_args(NODE_KEY),
                    parameter_overrides=[Parameter("can_interface", value="virtual"),
                                         Parameter("can_channel", value=channel)])
    controller = ControllerNode(node)
    vehicle_bus = open_bus("virtual", channel, receive_ids=COMMAND_IDS)
    peer = ros.node("ackermann_test_peer")
    rig = Rig(ros, controller, peer, vehicle_bus)
    yield rig
    controller.close()
    vehicle_bus.shutdown()


class Rig:
    def __init__(self, ros, controller, peer, vehicle_bus) -> None:
        self.ros, self.controller, self.peer, self.bus = ros, controller, peer, vehicle_bus
        self.commands: list[ActuatorCommand] = []
        self.diagnostics: list[DiagnosticStatus] = []
        self.frames = []
        self.checker = FrameChecker(COMMAND_IDS)
        create_topic_subscription(peer, T.ACTUATOR_COMMAND, self.commands.append)
        create_topic_subscription(peer, T.DIAGNOSTICS, lambda m: self.diagnostics.extend(
            s for s in m.status if s.hardware_id == "ackermann_controller"))
        self._trajectory = create_topic_publisher(peer, T.SELECTED)
        self._ego = create_topic_publisher(peer, T.EGO_STATE)
        self.trajectory_age = 0.0  # s, how old each published trajectory is
        self.published: dict[int, float] = {}  # sequence number -> stamp of each published trajectory
        peer.create_timer(0.05, self.publish)

    def now(self) -> float:
        return self.peer.get_clock().now().nanoseconds * 1e-9

    def publish(self) -> None:
        now = self.now()
        trajectory = straight_line_trajectory(0.0, 0.0, 0.0, 5.0, 0.1, 50, stamp=now - self.trajectory_age,
                                              source=TrajectorySource.FALLBACK)
        trajectory = dataclasses.replace(trajectory, sequence_number=len(self.published) + 1)
        self.published[trajectory.sequence_number] = trajectory.stamp
        self._trajectory.publish(trajectory_to_msg(trajectory))
        self._ego.publish(ego_state_to_msg(EgoState(now, Pose2D(0.0, 0.3, 0.0), 4.0, 0.0, 0.0, 0.0)))

    def drain_can(self) -> None:
        while (message := self.bus.recv(0.0)) is not None:
            result = self.checker.check(message)
            if result:
                self.frames.append(result.frame)

    def spin_until(self, predicate, timeout=5.0) -> bool:
        def check():
            self.drain_can()
            return predicate()
        return self.ros.spin_until(check, timeout=timeout)


def test_active_command_on_ros_and_can(rig):
    # Before the first inputs arrive the node stops (no trajectory); from there the
    # acceleration ramps up at the jerk limit, so wait for it to turn positive.
    assert rig.spin_until(lambda: rig.commands and rig.commands[-1].mode == ActuatorCommand.MODE_ACTIVE
                          and rig.commands[-1].acceleration > 0.0  # 4 m/s against 5 m/s
                          and {type(f).__name__ for f in rig.frames if f.mode == VehicleMode.ACTIVE}
                          >= {"SteeringCommand", "AccelerationCommand"})
    active = rig.commands[-1]
    assert active.target_velocity == pytest.approx(5.0)
    assert active.steering_angle < 0.0  # 0.3 m left of the path: steer right
    assert rig.checker.accepted >= 2 and not any(rig.checker.rejections.values())  # CRC and alive counter good
    # The trace back to the plan the command follows: one of the published trajectories, by its stamp.
    assert active.selected_source == TrajectorySource.FALLBACK
    assert active.selected_sequence_number in rig.published
    # (1 us: a float of 1.8e9 s holds no finer; the published stamps lie 50 ms apart)
    assert time_to_seconds(active.selected_stamp) == pytest.approx(rig.published[active.selected_sequence_number],
                                                                   abs=1e-6)


def test_stale_trajectory_gives_controlled_stop(rig):
    rig.trajectory_age = 0.5  # s, over the 0.3 s limit
    assert rig.spin_until(lambda: any(f.mode == VehicleMode.CONTROLLED_STOP for f in rig.frames)
                          and len(rig.commands) >= 5)
    assert all(c.mode == ActuatorCommand.MODE_CONTROLLED_STOP for c in rig.commands)
    assert rig.commands[-1].target_velocity == 0.0
    # A controlled stop follows no plan: no trace.
    assert all(time_to_seconds(c.selected_stamp) == 0.0 and c.selected_source == 0 and c.selected_sequence_number == 0
               for c in rig.commands)
    assert rig.controller.last_output.reason.value == "trajectory_stale"
    def stale_status():
        return [s for s in rig.diagnostics if s.level == DiagnosticStatus.WARN
                and {kv.key: kv.value for kv in s.values}.get("reason") == "trajectory_stale"]
    assert rig.spin_until(stale_status, timeout=3.0)  # diagnostics come at 1 Hz
    values = {kv.key: kv.value for kv in stale_status()[-1].values}
    assert values["mode"] == "CONTROLLED_STOP" and float(values["processing_time_max_ms"]) > 0.0


def test_bus_failure_raises_a_diagnostic_error_and_the_node_keeps_cycling(rig):
    assert rig.spin_until(lambda: len(rig.frames) >= 2)
    rig.controller.bus.shutdown()  # every send now fails with a CanError
    assert rig.spin_until(lambda: any(s.level == DiagnosticStatus.ERROR for s in rig.diagnostics), timeout=3.0)
    before = len(rig.commands)
    assert rig.spin_until(lambda: len(rig.commands) >= before + 10)  # still publishing on ROS
    assert rig.controller.bus_failures > 0 and rig.controller.bus_error


def test_a_full_transmit_queue_drops_frames_without_blocking_and_counts_them(rig, monkeypatch):
    """A congested bus (socketcan's 'Transmit buffer full') must not hold up the loop: frames go out with
    timeout 0, and each refused one is counted in the diagnostics."""
    assert rig.spin_until(lambda: len(rig.frames) >= 2)
    timeouts = []

    def full(msg, timeout=None):
        timeouts.append(timeout)
        raise can.CanOperationError("Transmit buffer full")

    monkeypatch.setattr(rig.controller.bus, "send", full)
    before = len(rig.commands)
    assert rig.spin_until(lambda: len(rig.commands) >= before + 10)  # still cycling
    assert timeouts and set(timeouts) == {0.0}
    assert rig.spin_until(lambda: any(int({kv.key: kv.value for kv in s.values}.get("frames_dropped", "0")) > 0
                                      for s in rig.diagnostics), timeout=3.0)
    assert rig.controller.frames_dropped >= 2 * 10 and "Transmit buffer full" in rig.controller.bus_error


def test_bad_parameter_file_exits_non_zero_with_the_reason(tmp_path):
    bad = tmp_path / "params.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    node:\n      rate: 20.0\n")
    result = subprocess.run([sys.executable, "-m", "ackermann_controller_node.node", "--ros-args",
                             "-p", f"params_file:={bad}", "-p", "can_interface:=virtual"],
                            cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=30)
    assert result.returncode == 2  # planning_common.ros.runner.STARTUP_FAILED, as every node
    assert "ackermann_controller: cannot start: bad parameters" in result.stderr
    assert "node.rate" in result.stderr and "[50.0, 100.0]" in result.stderr


@pytest.mark.parametrize("orientation", [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, float("nan"), 1.0)], ids=["zero", "nan"])
def test_an_ego_state_without_orientation_stops_the_vehicle_and_the_node_lives_on(rig, orientation):
    """A NaN heading or a zero quaternion used to raise in the conversion and end the node; now it reaches
    the core, which commands its controlled stop for a non-finite ego state."""
    def bad_ego():
        msg = ego_state_to_msg(EgoState(rig.now(), Pose2D(0.0, 0.3, 0.0), 4.0, 0.0, 0.0, 0.0))
        msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = orientation
        rig._ego.publish(msg)
    rig.peer.create_timer(0.01, bad_ego)  # outnumbers the good ego states of the rig
    assert rig.spin_until(lambda: rig.controller.last_output is not None
                          and rig.controller.last_output.reason.value == "ego_not_finite")
    before = len(rig.commands)
    assert rig.spin_until(lambda: len(rig.commands) >= before + 10)  # still cycling
    assert any(c.mode == ActuatorCommand.MODE_CONTROLLED_STOP for c in rig.commands[before:])


def test_a_params_file_overrides_a_core_parameter_that_ros_then_shows(ros, channel, tmp_path):
    overrides = tmp_path / "overrides.yaml"
    overrides.write_text("/**:\n  ros__parameters:\n    controller:\n      inputs:\n        max_ego_age: 0.15\n"
                         "      longitudinal:\n        pid:\n          gains:\n"
                         "            kp: [0.7, 0.7, 0.9, 0.9, 0.7]\n")
    node = ros.node(NODE_KEY, cli_args=["--ros-args", "--params-file", str(overrides)],
                    parameter_overrides=[Parameter("can_interface", value="virtual"),
                                         Parameter("can_channel", value=channel)])
    controller = ControllerNode(node)
    params = controller.controller.params
    assert params.inputs.max_ego_age == 0.15 and params.longitudinal.pid.gains.kp == (0.7, 0.7, 0.9, 0.9, 0.7)
    assert node.get_parameter("controller.inputs.max_ego_age").value == 0.15
    assert node.describe_parameter("node.rate").floating_point_range[0].from_value == 50.0
    controller.close()


@pytest.mark.parametrize("override, named", [("inputs:\n        max_ego_agee: 0.1", "controller.inputs.max_ego_agee"),
                                             ("inputs:\n        max_ego_age: 5.0", "controller.inputs.max_ego_age")],
                         ids=["unknown", "out_of_range"])
def test_a_bad_override_stops_the_start_with_its_name(ros, channel, tmp_path, override, named):
    from planning_common.ros.runner import StartupError

    overrides = tmp_path / "overrides.yaml"
    overrides.write_text(f"/**:\n  ros__parameters:\n    controller:\n      {override}\n")
    node = ros.node(NODE_KEY, cli_args=["--ros-args", "--params-file", str(overrides)],
                    parameter_overrides=[Parameter("can_interface", value="virtual"),
                                         Parameter("can_channel", value=channel)])
    with pytest.raises(StartupError, match=named):
        ControllerNode(node)
