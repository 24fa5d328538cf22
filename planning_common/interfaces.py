"""The stack's ROS interfaces in one table: topics, their types and QoS, and
which private port of which node maps to which topic.

Every node imports this module; nobody spells a topic name or a QoS elsewhere.
Nodes create their publishers and subscriptions on private names
(``~/input/...``, ``~/output/...``); ``remappings(node)`` maps those onto the
global topics below, so one place decides the wiring.

Conventions (all nodes):

* Frames: everything in ``map`` (the Lanelet2 map's local projection). The
  EgoState pose is the rear-axle centre; object poses are box centres.
* Time: a trajectory's ``header.stamp`` is the time of its first point, equal
  to the stamp of the EgoState it was planned from. Age = node clock - stamp.
  Object predictions are relative to the ObjectList stamp.

Pure Python: QoS is described here as data; ``planning_common.ros.qos`` turns
it into rclpy profiles.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

MAP_FRAME = "map"


class Reliability(enum.Enum):
    RELIABLE = "reliable"
    BEST_EFFORT = "best_effort"


class Durability(enum.Enum):
    VOLATILE = "volatile"
    TRANSIENT_LOCAL = "transient_local"  # late joiners get the last sample: latched


@dataclass(frozen=True)
class QosSpec:
    """A keep-last QoS profile."""

    reliability: Reliability
    durability: Durability
    depth: int


#: Periodic state streams: every consumer caches the newest sample and nothing older, so the
#: queue holds one. (Deeper queues let a node's timer fire between two queued samples -- rclpy
#: takes one sample per subscription per wait -- and act on a stale one.) Recorders ask for more.
STREAM = QosSpec(Reliability.RELIABLE, Durability.VOLATILE, depth=1)
#: State that stays valid until replaced: late subscribers must still receive it.
LATCHED = QosSpec(Reliability.RELIABLE, Durability.TRANSIENT_LOCAL, depth=1)
#: Events and diagnostics: keep a little more so bursts are not lost.
EVENTS = QosSpec(Reliability.RELIABLE, Durability.VOLATILE, depth=20)


@dataclass(frozen=True)
class Topic:
    name: str
    msg_type: str  # "package/msg/Type"
    qos: QosSpec
    rate_hz: float | None  # nominal publishing rate; None for latched or event topics
    description: str


class T(enum.Enum):
    """Topic keys. Values are the global names."""

    EGO_STATE = "/env/ego_state"
    OBJECTS = "/env/objects"
    TRAFFIC_LIGHTS = "/env/traffic_lights"
    ROUTE = "/env/route"
    REFERENCE = "/planning/reference"
    EXPLANATION = "/planning/explanation"
    SUPERVISED = "/planning/supervised"
    SUPERVISION_STATUS = "/planning/supervision_status"
    SUPERVISION_MARKERS = "/planning/supervision_markers"
    FALLBACK = "/planning/fallback"
    SELECTED = "/planning/selected"
    SWITCH_DECISION = "/planning/switch_decision"
    ACTUATOR_COMMAND = "/control/actuator_command"
    DIAGNOSTICS = "/diagnostics"
    CLOCK = "/clock"
    STEP_ACK = "/sim/step_ack"
    RESAMPLED_REFERENCE = "/sim/resampled_reference"


def _topic(key: T, msg_type: str, qos: QosSpec, rate_hz: float | None, description: str) -> tuple[T, Topic]:
    return key, Topic(key.value, msg_type, qos, rate_hz, description)


TOPICS: dict[T, Topic] = dict([
    _topic(T.EGO_STATE, "planning_msgs/msg/EgoState", STREAM, 50.0, "measured ego state, rear-axle pose"),
    _topic(T.OBJECTS, "planning_msgs/msg/ObjectList", STREAM, 10.0, "tracked objects with predictions"),
    _topic(T.TRAFFIC_LIGHTS, "planning_msgs/msg/TrafficLightStates", STREAM, 10.0, "light states by regulatory element"),
    _topic(T.ROUTE, "planning_msgs/msg/Route", LATCHED, None, "route as Lanelet2 lanelets; valid until replaced"),
    _topic(T.REFERENCE, "planning_msgs/msg/Trajectory", STREAM, 10.0, "learned reference, 8 s at 0.5 s"),
    _topic(T.EXPLANATION, "planning_msgs/msg/PlannerExplanation", STREAM, 10.0, "learned planner's attention and aux outputs"),
    _topic(T.SUPERVISED, "planning_msgs/msg/Trajectory", STREAM, 10.0, "supervised trajectory, 5 s at 0.1 s"),
    _topic(T.SUPERVISION_STATUS, "planning_msgs/msg/SupervisionStatus", STREAM, 10.0, "verdict on each reference"),
    _topic(T.SUPERVISION_MARKERS, "visualization_msgs/msg/MarkerArray", STREAM, 10.0, "covering circles and corridor"),
    _topic(T.FALLBACK, "planning_msgs/msg/Trajectory", STREAM, 10.0, "centerline fallback or safe stop"),
    _topic(T.SELECTED, "planning_msgs/msg/Trajectory", STREAM, 10.0, "the trajectory the controller follows"),
    _topic(T.SWITCH_DECISION, "planning_msgs/msg/SwitchDecision", STREAM, 10.0, "which source was selected and why"),
    _topic(T.ACTUATOR_COMMAND, "planning_msgs/msg/ActuatorCommand", STREAM, 50.0,
           "controller output, mirrored from CAN (node.rate, 50 Hz shipped, up to 100 Hz)"),
    _topic(T.DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", EVENTS, None, "node status"),
    _topic(T.CLOCK, "rosgraph_msgs/msg/Clock", QosSpec(Reliability.RELIABLE, Durability.VOLATILE, depth=1), None,
           "simulation time for use_sim_time"),
    # Latched, and deep: several nodes answer at once on this one unkeyed topic, and a reader's
    # keep-last queue is shared by all writers -- with depth 1 simultaneous answers overwrite each other.
    _topic(T.STEP_ACK, "planning_msgs/msg/StepAck", QosSpec(Reliability.RELIABLE, Durability.TRANSIENT_LOCAL, depth=50), None,
           "lock-step simulation: a node completed a cycle; latched per node so a late simulator sees it"),
    _topic(T.RESAMPLED_REFERENCE, "planning_msgs/msg/Trajectory", STREAM, 10.0,
           "simulation only (learned-unsupervised): the learned reference at 0.1 s, for the switch"),
])


@dataclass(frozen=True)
class Port:
    """A node's private endpoint and the topic it is wired to."""

    name: str  # private name, "~/input/..." or "~/output/..."
    topic: T

    @property
    def is_input(self) -> bool:
        return self.name.startswith("~/input/")


def _ports(*pairs: tuple[str, T]) -> tuple[Port, ...]:
    return tuple(Port(name, topic) for name, topic in pairs)


#: Node name -> its ports. /diagnostics and /clock are used by their global names.
NODE_PORTS: dict[str, tuple[Port, ...]] = {
    "behavior_planner": _ports(
        ("~/input/ego_state", T.EGO_STATE), ("~/input/objects", T.OBJECTS),
        ("~/input/traffic_lights", T.TRAFFIC_LIGHTS), ("~/input/route", T.ROUTE),
        ("~/output/trajectory", T.REFERENCE), ("~/output/explanation", T.EXPLANATION),
    ),
    "trajectory_supervision": _ports(
        ("~/input/reference", T.REFERENCE), ("~/input/ego_state", T.EGO_STATE),
        ("~/input/objects", T.OBJECTS), ("~/input/route", T.ROUTE),
        ("~/output/trajectory", T.SUPERVISED), ("~/output/status", T.SUPERVISION_STATUS),
        ("~/output/markers", T.SUPERVISION_MARKERS),
    ),
    "safety_fallback": _ports(
        ("~/input/ego_state", T.EGO_STATE), ("~/input/objects", T.OBJECTS),
        ("~/input/traffic_lights", T.TRAFFIC_LIGHTS), ("~/input/route", T.ROUTE),
        ("~/output/trajectory", T.FALLBACK),
    ),
    "trajectory_switch": _ports(
        ("~/input/supervised", T.SUPERVISED), ("~/input/supervision_status", T.SUPERVISION_STATUS),
        ("~/input/fallback", T.FALLBACK), ("~/input/ego_state", T.EGO_STATE), ("~/input/objects", T.OBJECTS),
        ("~/input/traffic_lights", T.TRAFFIC_LIGHTS), ("~/input/route", T.ROUTE),
        ("~/input/reference", T.REFERENCE), ("~/input/explanation", T.EXPLANATION),  # recorded into event bags
        ("~/output/trajectory", T.SELECTED), ("~/output/decision", T.SWITCH_DECISION),
    ),
    # Simulation only (stack learned-unsupervised): the learned reference at the switch's 0.1 s, no supervision.
    "reference_resampler": _ports(
        ("~/input/reference", T.REFERENCE), ("~/output/trajectory", T.RESAMPLED_REFERENCE),
    ),
    "ackermann_controller": _ports(
        ("~/input/trajectory", T.SELECTED), ("~/input/ego_state", T.EGO_STATE),
        ("~/output/command", T.ACTUATOR_COMMAND),
    ),
}


def port(node: str, name: str) -> Port:
    """One port of a node; KeyError naming the node and port when it does not exist."""
    for candidate in NODE_PORTS[node]:
        if candidate.name == name:
            return candidate
    raise KeyError(f"node {node!r} has no port {name!r}; ports: {[p.name for p in NODE_PORTS[node]]}")


def remappings(node: str) -> list[str]:
    """ROS remapping rules (``from:=to``) wiring a node's private ports to the global topics."""
    return [f"{p.name}:={p.topic.value}" for p in NODE_PORTS[node]]


def ros_remap_args(node: str) -> list[str]:
    """Command-line arguments that apply ``remappings(node)`` to a node process."""
    args = ["--ros-args"]
    for rule in remappings(node):
        args += ["-r", rule]
    return args
