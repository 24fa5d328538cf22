"""The ``reference-driver`` stack: :class:`planning_sim.reference_driver.ReferenceDriver` as a node.

ONLY a stand-in for the planning stack, for simulator checks, determinism
tests and benchmarks: it reads the environment topics like the real nodes do
and sends its commands over CAN like the real controller does, so the
simulator is exercised through the car's interfaces. It reads the scenario
file only to plan the route corridor the driver follows.

Run: ``python -m planning_sim.reference_driver_node --ros-args -p scenario:=FILE
-p use_sim_time:=true -p lockstep:=true``.
"""

from __future__ import annotations

import sys

import rclpy
from planning_msgs.msg import ActuatorCommand

from planning_common.interfaces import T
from planning_common.ros.conversions import ego_state_from_msg, object_list_from_msg, traffic_lights_from_msg
from planning_common.ros.lockstep import LockstepAnnouncer, declare_lockstep
from planning_common.ros.qos import create_topic_publisher, create_topic_subscription
from planning_common.ros.runner import StartupError, run_node
from planning_common.vehicle_interface import STATUS_IDS, FrameEncoder, VehicleMode, open_bus, send_frame
from planning_sim.reference_driver import ReferenceDriver
from planning_common.vehicle import load_vehicle
from planning_sim.scenario import load_map, load_scenario

PERIOD = 0.02  # s: 50 Hz, the controller's rate


class ReferenceDriverNode:
    def __init__(self, node: rclpy.node.Node) -> None:
        self.node = node
        scenario = node.declare_parameter("scenario", "").value
        if not scenario:
            raise StartupError("the parameter 'scenario' (a scenario file) is required")
        lockstep = declare_lockstep(node)
        interface = node.declare_parameter("can_interface", "udp_multicast").value
        channel = node.declare_parameter("can_channel", "").value or None
        spec = load_scenario(scenario)
        hdmap = load_map(spec.map)
        self.driver = ReferenceDriver(hdmap.corridor(hdmap.plan_route(spec.ego.start, spec.ego.goal)), load_vehicle())
        self.bus = open_bus(interface, channel, receive_ids=STATUS_IDS)
        self.encoder = FrameEncoder()
        self.ego = self.objects = self.lights = None
        # Converted on arrival: objects and lights come at 10 Hz, the cycle runs at 50 Hz.
        create_topic_subscription(node, T.EGO_STATE, lambda m: setattr(self, "ego", ego_state_from_msg(m)))
        create_topic_subscription(node, T.OBJECTS, lambda m: setattr(self, "objects", object_list_from_msg(m)))
        create_topic_subscription(node, T.TRAFFIC_LIGHTS, lambda m: setattr(self, "lights", traffic_lights_from_msg(m)))
        self.command_publisher = create_topic_publisher(node, T.ACTUATOR_COMMAND)
        self.bus_failures = 0
        self.timer = node.create_timer(PERIOD, self.cycle)
        self.lockstep = LockstepAnnouncer(node, self.timer, lockstep.after) if lockstep.enabled else None

    def close(self) -> None:
        self.bus.shutdown()

    def cycle(self) -> None:
        if self.ego is not None:
            acceleration, steering = self.driver.command(self.ego, self.objects, self.lights)
            for frame in (self.encoder.steering(steering, 0.0, VehicleMode.ACTIVE),
                          self.encoder.acceleration(acceleration, 0.0, VehicleMode.ACTIVE)):
                if not send_frame(self.bus, frame):
                    self.bus_failures += 1
            command = ActuatorCommand(mode=ActuatorCommand.MODE_ACTIVE, steering_angle=steering, acceleration=acceleration)
            command.header.stamp = self.node.get_clock().now().to_msg()
            self.command_publisher.publish(command)
        if self.lockstep is not None:
            self.lockstep.cycle_done()


#: What ``run_node`` builds on the node; the simulator's in-process engine builds the same (``planning_sim.inprocess``).
ADAPTER = ReferenceDriverNode


def main(argv: list[str] | None = None) -> int:
    return run_node("reference_driver", ADAPTER, argv)


if __name__ == "__main__":
    sys.exit(main())
