"""Fuzzing every node in-process with hypothesis: bad messages never kill a node, and each bad
input class gets its designed reaction.

Each example starts from a valid scene on the test track (ego at 8 m/s on its route, a car
ahead, lights, a route, a reference and a supervision status) and corrupts some of its messages:
NaN, +-inf, zero and denormal quaternions, huge values, empty and mismatched arrays, stamps far
in the future or the past. The messages go straight to the node's own subscription callbacks,
then one cycle runs (no DDS in between: the property is about the node, and this keeps hundreds
of examples affordable). Always asserted:

* no exception escapes a callback or the cycle;
* a planner publishes nothing, or a trajectory that passes the validator's checks of the
  trajectory itself (structure, spacing, angles, geometry, curvature, lateral and longitudinal
  limits, steering);
* every controller command is finite and within the vehicle file's ``controller`` limits.

The oracle -- input class to designed reaction -- is :data:`ORACLE`. ``make test`` runs a quick
profile (``QUICK`` examples per node); the slow tier runs ``LONG`` per node.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter

from planning_common.interfaces import ros_remap_args
from planning_common.maps import HDMap
from planning_common.ros.conversions import (ego_state_to_msg, object_list_to_msg, route_to_msg, seconds_to_time,
                                             traffic_lights_to_msg, trajectory_from_msg, trajectory_to_msg)
from planning_common.resampling import straight_line_trajectory
from planning_common.scene import EgoState, ObjectClass, ObjectList, Pose2D, TrackedObject, TrafficLightStates
from planning_common.trajectory import TrajectorySource
from planning_common.vehicle import load_vehicle
from planning_msgs.msg import SupervisionStatus
from trajectory_switch_node import load_node_parameters
from trajectory_switch_node.validator import TrajectoryValidator, ValidationContext

QUICK, LONG = 15, 500
VEHICLE = load_vehicle()
EAST = 0.0

NASTY_FLOATS = [math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, 1e-310, 1e308, -1e308, 1e12]
NASTY_QUATERNIONS = [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, math.nan, 1.0), (0.0, 0.0, 1e-320, 1e-320),
                     (0.0, 0.0, 1e308, 1e308), (math.inf, 0.0, 0.0, 1.0)]
STAMP_OFFSETS = [0.0, -0.05, -0.5, -5.0, -1e6, 0.5, 10.0, 1e6]  # s from now


# --------------------------------------------------------------------------- the oracle
#: Input class -> the designed reaction, per node. Checked by ``_check_oracle`` on examples of that class.
ORACLE = {
    "ego non-finite": {"behavior_planner": "publishes no reference, says why",
                       "safety_fallback": "publishes nothing (no_publish)",
                       "trajectory_supervision": "publishes no trajectory, a failed status",
                       "ackermann_controller": "controlled stop"},
    "objects non-finite": {"behavior_planner": "publishes no reference, names the object",
                           "safety_fallback": "safe stop (a SAFE_STOP trajectory)"},
    "selected trajectory unusable (empty, NaN, bad enum)": {"ackermann_controller": "controlled stop"},
    "fallback trajectory non-finite, nothing supervised": {"trajectory_switch": "selects nothing"},
}


# --------------------------------------------------------------------------- the scene


def _now(node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def _valid_scene(now: float, track: HDMap) -> dict[str, object]:
    ego = EgoState(now, Pose2D(30.0, 0.0, EAST), 8.0, 0.0, 0.0, 0.0)
    lead = TrackedObject(5, ObjectClass.CAR, Pose2D(80.0, 0.0, EAST), (6.0, 0.0), (0.0, 0.0), 4.5, 1.8, 1.5, 1.0)
    reference = straight_line_trajectory(30.0, 0.0, EAST, 8.0, 0.5, 16, stamp=now,
                                         source=TrajectorySource.LEARNED_REFERENCE)
    status = SupervisionStatus(success=True, reason="", solver_status="Solve_Succeeded")
    status.header.stamp = seconds_to_time(now)
    return {
        "ego": ego_state_to_msg(ego),
        "objects": object_list_to_msg(ObjectList(now, (lead,))),
        "lights": traffic_lights_to_msg(TrafficLightStates(now)),
        "route": route_to_msg(track.plan_route(Pose2D(20.0, 0.0, EAST), Pose2D(450.0, 0.0, EAST)).to_route(now)),
        "reference": trajectory_to_msg(reference),
        "fallback": trajectory_to_msg(dataclasses.replace(reference, source=TrajectorySource.FALLBACK)),
        "supervised": trajectory_to_msg(dataclasses.replace(reference, source=TrajectorySource.SUPERVISED)),
        "status": status,
    }


def _set_stamp(msg, seconds: float) -> None:
    try:
        msg.header.stamp = seconds_to_time(seconds)
    except (ValueError, OverflowError, AssertionError):  # beyond what a Time holds: keep the old stamp
        pass


def _corrupt(data, key: str, msg, now: float) -> str:
    """Corrupt ``msg`` (message ``key``) in place; returns the input class it now belongs to ('' if still valid)."""
    kind = data.draw(st.sampled_from(["value", "quaternion", "stamp", "empty", "huge_array", "none"]), label=key)
    value = data.draw(st.sampled_from(NASTY_FLOATS), label=f"{key} value")
    if kind == "stamp":
        _set_stamp(msg, now + data.draw(st.sampled_from(STAMP_OFFSETS), label=f"{key} stamp"))
        return "stamp"
    if key == "ego":
        if kind == "quaternion":
            msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = \
                data.draw(st.sampled_from(NASTY_QUATERNIONS), label="ego quaternion")
            return "ego non-finite" if not all(map(math.isfinite, (msg.pose.orientation.z, msg.pose.orientation.w))) \
                else "ego bad quaternion"
        field = data.draw(st.sampled_from(["x", "y", "velocity", "acceleration", "yaw_rate", "steering_angle"]))
        if field in ("x", "y"):
            setattr(msg.pose.position, field, value)
        else:
            setattr(msg, field, value)
        return "ego non-finite" if not math.isfinite(value) else "ego extreme"
    if key == "objects":
        if kind == "empty":
            msg.objects = []
            return "objects empty"
        obj = msg.objects[0]
        if kind == "quaternion":
            obj.pose.orientation.x, obj.pose.orientation.y, obj.pose.orientation.z, obj.pose.orientation.w = \
                data.draw(st.sampled_from(NASTY_QUATERNIONS), label="object quaternion")
            return "objects bad quaternion"
        if kind == "huge_array":
            msg.objects = [obj] * 300
            return "objects many"
        field = data.draw(st.sampled_from(["x", "y", "vx", "length", "existence"]))
        target = {"x": (obj.pose.position, "x"), "y": (obj.pose.position, "y"), "vx": (obj.velocity, "x"),
                  "length": (obj.dimensions, "x"), "existence": (obj, "existence_probability")}[field]
        setattr(*target, value)
        return "objects non-finite" if not math.isfinite(value) else "objects extreme"
    if key in ("reference", "fallback", "supervised"):
        if kind == "empty":
            msg.points = []
            return f"{key} unusable"
        if kind == "huge_array":
            msg.points = msg.points[:1] * 2  # two points at the same time: time does not advance
            return f"{key} unusable"
        if kind == "quaternion":
            msg.source = 42  # no such source
            return f"{key} unusable"
        point = msg.points[data.draw(st.integers(0, len(msg.points) - 1), label=f"{key} point")]
        setattr(point, data.draw(st.sampled_from(["x", "y", "heading", "velocity", "time_from_start", "curvature"])),
                value)
        return f"{key} unusable" if not math.isfinite(value) else f"{key} extreme"
    if key == "status":
        if kind in ("empty", "huge_array"):
            msg.constraint_groups, msg.max_violation, msg.max_slack = ["a", "b"], [1.0], []  # mismatched arrays
            return "status malformed"
        msg.initialization = 200  # no such initialization
        return "status malformed"
    if key == "route":
        if kind == "empty":
            msg.lanelet_ids = []
            return "route empty"
        msg.goal_pose.position.x = value
        return "route bad goal"
    if key == "lights":
        if kind == "empty":
            msg.lights = []
            return ""
        _set_stamp(msg, now + data.draw(st.sampled_from(STAMP_OFFSETS)))
        return "stamp"
    return ""


def _draw_scene(data, node, track: HDMap, keys: tuple[str, ...]) -> tuple[dict[str, object], set[str]]:
    """A scene with some of ``keys`` corrupted or missing; the set of input classes it holds."""
    now = _now(node)
    scene, classes = _valid_scene(now, track), set()
    for key in keys:
        if data.draw(st.booleans(), label=f"corrupt {key}"):
            if data.draw(st.integers(0, 9), label=f"drop {key}") == 0:
                scene[key] = None
                classes.add(f"{key} missing")
            else:
                classes.add(_corrupt(data, key, scene[key], now) or "")
    classes.discard("")
    return scene, classes


# --------------------------------------------------------------------------- what every output must be

INTRINSIC = dataclasses.replace(
    load_node_parameters().validator,
    **{name: dataclasses.replace(getattr(load_node_parameters().validator, name), enable=False)
       for name in ("ego_deviation", "velocity_deviation", "forward_length", "age", "shift", "collision",
                    "stop_line")})
VALIDATOR = TrajectoryValidator(INTRINSIC, VEHICLE.limits.validator, VEHICLE.dimensions)


def _assert_drivable(msgs) -> None:
    for msg in msgs:
        trajectory = trajectory_from_msg(msg)
        result = VALIDATOR.validate(trajectory, ValidationContext(now=trajectory.stamp))
        assert result.valid, f"published an undrivable trajectory: {result.summary()}"


def _assert_within_controller_limits(commands) -> None:
    limits = VEHICLE.limits.controller
    for command in commands:
        for name, value, (low, high) in (("acceleration", command.acceleration, limits.acceleration),
                                         ("steering angle", command.steering_angle, limits.steering_angle),
                                         ("steering rate", command.steering_rate, limits.steering_rate)):
            assert math.isfinite(value) and low - 1e-9 <= value <= high + 1e-9, f"{name} {value} outside [{low}, {high}]"


def _capture(publisher) -> list:
    sent: list = []
    publisher.publish = sent.append
    return sent


# --------------------------------------------------------------------------- the nodes


def _planner_node(ros, module: str, name: str, *overrides: Parameter):
    import importlib

    cls = {"safety_fallback": "SafetyFallbackNode", "trajectory_supervision": "TrajectorySupervisionNode",
           "behavior_planner": "BehaviorPlannerNode"}[name]
    # The test runs the cycles: none on the timer, none chained on an input's arrival.
    node = ros.node(name, cli_args=ros_remap_args(name),
                    parameter_overrides=[Parameter("map", value="test_track"), Parameter("chain_on_arrival", value=False),
                                         *overrides])
    adapter = getattr(importlib.import_module(module), cls)(node)
    adapter.timer.cancel()
    return adapter


def _run_planner(adapter, scene, keys):
    ports = {port.key: port for port in adapter.INPUTS}
    for key in keys:
        if scene[key] is not None and key in ports:
            adapter._receive(ports[key], scene[key])
    trajectories = _capture(adapter.trajectory_publisher)
    diagnostics = _capture(adapter.diagnostics_publisher)
    adapter.cycle()
    return trajectories, diagnostics


def _fuzz_fallback(ros, track, examples: int) -> None:
    adapter = _planner_node(ros, "safety_fallback_node.node", "safety_fallback")
    keys = ("ego", "objects", "lights", "route")

    @settings(max_examples=examples, deadline=None, database=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(st.data())
    def run(data):
        scene, classes = _draw_scene(data, adapter.node, track, keys)
        trajectories, diagnostics = _run_planner(adapter, scene, keys)
        _assert_drivable(trajectories)
        state = diagnostics[-1].status[0].values[0].value
        if classes == {"ego non-finite"}:
            assert not trajectories and state == "no_publish", ORACLE["ego non-finite"]["safety_fallback"]
        if classes == {"objects non-finite"}:
            assert state == "safe_stop" and trajectories and trajectories[-1].source == TrajectorySource.SAFE_STOP, \
                ORACLE["objects non-finite"]["safety_fallback"]

    run()


def _fuzz_behavior_planner(ros, track, examples: int, tmp_path) -> None:
    from tests.fixtures.planner_models.make_models import model_folder

    model = model_folder(tmp_path / "model")
    adapter = _planner_node(ros, "behavior_planner_node.node", "behavior_planner",
                            Parameter("model", value=str(model)))
    keys = ("ego", "objects", "lights", "route")
    explanations = _capture(adapter.explanation_publisher)

    @settings(max_examples=examples, deadline=None, database=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(st.data())
    def run(data):
        scene, classes = _draw_scene(data, adapter.node, track, keys)
        explanations.clear()
        references, diagnostics = _run_planner(adapter, scene, keys)
        # a reference is a proposal the supervision makes drivable: judged on its structure only
        for msg in references:
            reference = trajectory_from_msg(msg)
            assert len(reference) == 17 and np.all(np.diff(reference.t) > 0)
            assert all(np.all(np.isfinite(getattr(reference, f))) for f in ("x", "y", "heading", "velocity"))
        assert len(explanations) == len(references), "an explanation beside every reference"
        message = diagnostics[-1].status[0].message
        if classes == {"ego non-finite"}:
            assert not references and "ego state" in message, ORACLE["ego non-finite"]["behavior_planner"]
        if classes == {"objects non-finite"}:
            assert not references and "non-finite values in object(s) 5" in message, \
                ORACLE["objects non-finite"]["behavior_planner"]

    run()


def _fuzz_supervision(ros, track, examples: int) -> None:
    adapter = _planner_node(ros, "trajectory_supervision_node.node", "trajectory_supervision")
    keys = ("reference", "ego", "objects", "route")
    statuses = _capture(adapter.status_publisher)

    @settings(max_examples=examples, deadline=None, database=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(st.data())
    def run(data):
        scene, classes = _draw_scene(data, adapter.node, track, keys)
        statuses.clear()
        trajectories, _ = _run_planner(adapter, scene, keys)
        _assert_drivable(trajectories)
        assert len(statuses) == 1, "a status every cycle"
        if classes == {"ego non-finite"}:
            assert not trajectories and not statuses[0].success, ORACLE["ego non-finite"]["trajectory_supervision"]

    run()


def _fuzz_switch(ros, track, examples: int, tmp_path) -> None:
    from trajectory_switch_node.node import INPUTS, TrajectorySwitchNode

    params = load_node_parameters()
    params = dataclasses.replace(params, events=dataclasses.replace(params.events, folder=str(tmp_path)))
    node = ros.node("trajectory_switch", cli_args=ros_remap_args("trajectory_switch"),
                    parameter_overrides=[Parameter("map", value="test_track"), Parameter("chain_on_arrival", value=False)])
    adapter = TrajectorySwitchNode(node, params)
    adapter.timer.cancel()  # the test runs the cycles
    keys = ("supervised", "status", "fallback", "ego", "objects", "lights", "route")
    to_key = {"status": "supervision_status", "ego": "ego_state", "lights": "traffic_lights"}
    assert set(to_key.get(k, k) for k in keys) == set(INPUTS.values())
    selected = _capture(adapter.trajectory_publisher)

    @settings(max_examples=examples, deadline=None, database=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(st.data())
    def run(data):
        scene, classes = _draw_scene(data, node, track, keys)
        scene["supervised"] = None if data.draw(st.booleans(), label="no supervised") else scene["supervised"]
        adapter.latest = dict.fromkeys(INPUTS.values())  # each example on its own
        for key in keys:
            if scene[key] is not None:
                adapter._receive(to_key.get(key, key), scene[key])
        selected.clear()
        adapter.cycle()
        for msg in selected:  # what it selects is one of its inputs, usable as it is
            assert msg is scene["supervised"] or msg is scene["fallback"]
            _assert_drivable([msg])
        if scene["supervised"] is None and "fallback unusable" in classes:
            assert not selected, ORACLE["fallback trajectory non-finite, nothing supervised"]["trajectory_switch"]

    run()


def _fuzz_controller(ros, track, examples: int) -> None:
    from ackermann_controller_node.core import ControlMode
    from ackermann_controller_node.node import ControllerNode

    node = ros.node("ackermann_controller", cli_args=ros_remap_args("ackermann_controller"),
                    parameter_overrides=[Parameter("can_interface", value="virtual")])
    adapter = ControllerNode(node)
    adapter.timer.cancel()
    commands = _capture(adapter._command_publisher)
    keys = ("supervised", "ego")

    @settings(max_examples=examples, deadline=None, database=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(st.data())
    def run(data):
        scene, classes = _draw_scene(data, node, track, keys)
        adapter._trajectory = adapter._ego = None  # each example on its own
        for key, callback in (("supervised", adapter._on_trajectory), ("ego", adapter._on_ego)):
            if scene[key] is not None:
                callback(scene[key])
        commands.clear()
        adapter.cycle()
        _assert_within_controller_limits(commands)
        if classes & {"ego non-finite", "supervised unusable", "supervised missing", "ego missing"}:
            assert adapter.last_output.mode is ControlMode.CONTROLLED_STOP, \
                ORACLE["ego non-finite"]["ackermann_controller"]

    run()


FUZZERS = {"behavior_planner": _fuzz_behavior_planner, "safety_fallback": _fuzz_fallback, "trajectory_supervision": _fuzz_supervision,
           "trajectory_switch": _fuzz_switch, "ackermann_controller": _fuzz_controller}


@pytest.fixture(scope="module")
def track() -> HDMap:
    return HDMap.load_shipped("test_track")


def _fuzz(name, ros, track, examples, tmp_path):
    if name in ("trajectory_switch", "behavior_planner"):
        FUZZERS[name](ros, track, examples, tmp_path)
    else:
        FUZZERS[name](ros, track, examples)


@pytest.mark.parametrize("name", sorted(FUZZERS))
def test_no_node_dies_and_each_bad_input_gets_its_reaction_quick(name, ros, track, tmp_path):
    _fuzz(name, ros, track, QUICK, tmp_path)


@pytest.mark.long
@pytest.mark.parametrize("name", sorted(FUZZERS))
def test_no_node_dies_and_each_bad_input_gets_its_reaction(name, ros, track, tmp_path):
    _fuzz(name, ros, track, LONG, tmp_path)


def test_the_oracle_names_only_nodes_that_are_fuzzed():
    assert {node for reactions in ORACLE.values() for node in reactions} <= set(FUZZERS)
    assert np.all([isinstance(reaction, str) and reaction for r in ORACLE.values() for reaction in r.values()])
