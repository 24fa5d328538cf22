"""The container images' entry point (planning_common.container): command lines, settings, liveness."""

from __future__ import annotations

import json
import os
import time

import pytest

from planning_common import container
from planning_common.interfaces import remappings

SWITCH = {"image": "trajectory-switch", "node": "trajectory_switch", "module": "trajectory_switch_node.node",
          "command": None, "default_arguments": []}
CONTROLLER = dict(SWITCH, image="ackermann-controller", node="ackermann_controller",
                  module="ackermann_controller_node.node")


def parameters(args: list[str]) -> dict[str, str]:
    values = [args[i + 1] for i, flag in enumerate(args) if flag == "-p"]
    return dict(value.split(":=", 1) for value in values)


def test_a_node_gets_the_interface_tables_wiring_and_its_name():
    args = container.node_arguments(SWITCH, {})
    assert args[0] == "--ros-args" and args.count("--ros-args") == 1
    rules = [args[i + 1] for i, flag in enumerate(args) if flag == "-r"]
    assert rules == remappings("trajectory_switch") + ["__node:=trajectory_switch"]
    assert parameters(args) == {}


def test_environment_settings_become_parameters_and_each_node_takes_only_its_own(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("/**:\n  ros__parameters: {}\n")
    env = {"HPLAN_MAP": "test_track", "HPLAN_PARAMS_FILE": str(params), "HPLAN_USE_SIM_TIME": "true",
           "HPLAN_CAN_INTERFACE": "socketcan", "HPLAN_CAN_CHANNEL": "can0", "HPLAN_MODEL": str(tmp_path)}
    assert parameters(container.node_arguments(SWITCH, env)) == {
        "map": "test_track", "params_file": str(params), "use_sim_time": "true"}
    assert parameters(container.node_arguments(CONTROLLER, env)) == {
        "params_file": str(params), "use_sim_time": "true", "can_interface": "socketcan", "can_channel": "can0"}


def test_the_containers_command_comes_last_and_overrides(tmp_path):
    image = dict(SWITCH, default_arguments=["-p", "x:=1"])
    args = container.node_arguments(image, {"HPLAN_MAP": "test_track"}, ["--ros-args", "-p", "map:=other", "-p", "x:=2"])
    assert args.count("--ros-args") == 1
    assert args[-4:] == ["-p", "map:=other", "-p", "x:=2"]
    assert args.index("map:=test_track") < args.index("x:=1") < args.index("map:=other")


def test_a_named_file_that_is_not_there_is_an_error_naming_variable_and_path(tmp_path):
    missing = tmp_path / "not-mounted.yaml"
    with pytest.raises(container.SettingsError, match=r"HPLAN_PARAMS_FILE=.*not-mounted\.yaml: no such file"):
        container.node_arguments(SWITCH, {"HPLAN_PARAMS_FILE": str(missing)})


def test_run_refuses_an_unreadable_image_description(tmp_path, monkeypatch, capsys):
    bad = tmp_path / "image.json"
    bad.write_text("{not json")
    monkeypatch.setattr(container, "IMAGE_FILE", bad)
    assert container.run([], environ={}) == container.SETTINGS_INVALID
    assert "cannot read the image description" in capsys.readouterr().err
    bad.write_text(json.dumps({"image": "x"}))
    assert container.run([], environ={}) == container.SETTINGS_INVALID
    assert "neither a node module nor a command" in capsys.readouterr().err


def test_health_follows_the_heartbeat(tmp_path, capsys):
    beat = tmp_path / "heartbeat"
    env = {"HPLAN_HEARTBEAT": str(beat), "HPLAN_HEALTH_MAX_AGE": "2"}
    assert container.health(env) == 1
    assert "nothing published" in capsys.readouterr().out
    beat.touch()
    assert container.health(env) == 0
    old = time.time() - 5.0
    os.utime(beat, (old, old))
    assert container.health(env) == 1
    assert "more than 2 s" in capsys.readouterr().out
    assert container.health({"HPLAN_HEARTBEAT": str(beat), "HPLAN_HEALTH_MAX_AGE": "soon"}) == 1
    assert container.health({}) == 1


def test_publishing_touches_the_heartbeat_at_most_every_interval(tmp_path, monkeypatch):
    import rclpy
    from rclpy.publisher import Publisher
    from std_msgs.msg import String

    monkeypatch.setattr(Publisher, "publish", Publisher.publish)  # restored after the test
    now = [100.0]
    beat = tmp_path / "heartbeat"
    container.install_heartbeat(str(beat), clock=lambda: now[0])
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("heartbeat_test", context=context)
        publisher = node.create_publisher(String, "/heartbeat_test", 1)
        beat.unlink(missing_ok=True)  # (creating the node published its parameter events)
        now[0] += container.HEARTBEAT_INTERVAL
        publisher.publish(String(data="a"))
        assert beat.exists()
        old = time.time() - 10.0
        os.utime(beat, (old, old))
        now[0] += container.HEARTBEAT_INTERVAL / 2
        publisher.publish(String(data="b"))
        assert beat.stat().st_mtime == pytest.approx(old)  # too soon: not touched
        now[0] += container.HEARTBEAT_INTERVAL
        publisher.publish(String(data="c"))
        assert beat.stat().st_mtime > old + 5.0
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_a_heartbeat_that_cannot_be_written_does_not_stop_publishing(tmp_path, monkeypatch, capsys):
    import rclpy
    from rclpy.publisher import Publisher
    from std_msgs.msg import String

    monkeypatch.setattr(Publisher, "publish", Publisher.publish)
    container.install_heartbeat(str(tmp_path / "no" / "such" / "folder" / "heartbeat"))
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("heartbeat_test_unwritable", context=context)
        publisher = node.create_publisher(String, "/heartbeat_test", 1)
        publisher.publish(String(data="a"))
        publisher.publish(String(data="b"))
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert capsys.readouterr().err.count("cannot write the heartbeat") == 1


def test_lockstep_settings_for_the_bench():
    env = {"HPLAN_LOCKSTEP": "true", "HPLAN_LOCKSTEP_AFTER": "/behavior_planner, /safety_fallback"}
    assert parameters(container.node_arguments(SWITCH, env)) == {
        "lockstep": "true", "lockstep_after": "['/behavior_planner', '/safety_fallback']"}
    # Without lock-step the order means nothing and is left out.
    assert parameters(container.node_arguments(SWITCH, dict(env, HPLAN_LOCKSTEP="false"))) == {"lockstep": "false"}
