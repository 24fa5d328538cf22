"""behavior_planner_node.node in one process: fed on the global topics it publishes a learned
reference on /planning/reference and its explanation on /planning/explanation (same stamp and
sequence number), with the model and the timing on /diagnostics; it publishes no reference for a
stale ego state, a NaN in the scene or a non-finite network output, says why, and lives on."""

from __future__ import annotations

import math

import pytest

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter

from behavior_planner_node.node import BehaviorPlannerNode
from planning_common.interfaces import T, ros_remap_args
from planning_common.maps import HDMap
from planning_common.ros.conversions import (ego_state_to_msg, explanation_from_msg, object_list_to_msg, route_to_msg,
                                             traffic_lights_to_msg, trajectory_from_msg)
from planning_common.ros.qos import create_topic_publisher, create_topic_subscription
from planning_common.scene import EgoState, ObjectClass, ObjectList, Pose2D, TrackedObject, TrafficLightStates
from planning_common.scene_encoder import DEFAULT_CONFIG, load_encoder_params
from planning_common.trajectory import TrajectorySource
from tests.fixtures.planner_models.make_models import model_folder

EAST = 0.0
ROUTE_STOPS = DEFAULT_CONFIG.with_name("scene_encoder_route_stops.yaml")  # a light-rule model's encoder


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("planner_node_models")
    return {"good": model_folder(root / "good"), "nan": model_folder(root / "nan", nan_weights=True),
            "route_stops": model_folder(root / "route_stops", encoder=load_encoder_params(ROUTE_STOPS))}


def _status(array):
    return next((s for s in array.status if s.name == "behavior_planner"), None)


class _Feed:
    """A peer node publishing a drive east at 8 m/s with a car ahead, and recording the outputs."""

    def __init__(self, ros, model, backend="onnxruntime", scene_encoder=""):
        node = ros.node("behavior_planner", cli_args=ros_remap_args("behavior_planner"),
                        parameter_overrides=[Parameter("map", value="test_track"),
                                             Parameter("model", value=str(model)),
                                             Parameter("scene_encoder", value=scene_encoder),
                                             Parameter("backend", value=backend)])
        self.adapter = BehaviorPlannerNode(node)
        self.ros, self.peer = ros, ros.node("peer")
        self.publishers = {key: create_topic_publisher(self.peer, key)
                           for key in (T.EGO_STATE, T.OBJECTS, T.TRAFFIC_LIGHTS, T.ROUTE)}
        self.references, self.explanations, self.statuses = [], [], []
        create_topic_subscription(self.peer, T.REFERENCE, lambda m: self.references.append(trajectory_from_msg(m)))
        create_topic_subscription(self.peer, T.EXPLANATION,
                                  lambda m: self.explanations.append(explanation_from_msg(m)))
        create_topic_subscription(self.peer, T.DIAGNOSTICS,
                                  lambda m: self.statuses.append(s) if (s := _status(m)) is not None else None)
        route = HDMap.load_shipped("test_track").plan_route(Pose2D(20.0, 0.0, EAST), Pose2D(450.0, 0.0, EAST))
        self.publishers[T.ROUTE].publish(route_to_msg(route.to_route(0.0)))
        self.start = self.now()

    def now(self) -> float:
        return self.peer.get_clock().now().nanoseconds * 1e-9

    def publish(self, *, ego=True, car_x=None) -> None:
        stamp = self.now()
        x = 30.0 + 8.0 * min(stamp - self.start, 20.0)
        if ego:
            self.publishers[T.EGO_STATE].publish(ego_state_to_msg(EgoState(stamp, Pose2D(x, 0.0, EAST), 8.0, 0, 0, 0)))
        car = TrackedObject(id=7, object_class=ObjectClass.CAR, pose=Pose2D(x + 30.0 if car_x is None else car_x, 0.0,
                                                                            EAST),
                            velocity=(6.0, 0.0), acceleration=(0.0, 0.0), length=4.5, width=1.8, height=1.5,
                            existence_probability=1.0)
        self.publishers[T.OBJECTS].publish(object_list_to_msg(ObjectList(stamp, (car,))))
        self.publishers[T.TRAFFIC_LIGHTS].publish(traffic_lights_to_msg(TrafficLightStates(stamp)))

    def until(self, predicate, timeout=10.0, **publish) -> bool:
        return self.ros.spin_until(lambda: self.publish(**publish) or predicate(), timeout=timeout, step=0.05)

    def says(self, text: str, level=DiagnosticStatus.ERROR):
        return lambda: any(text in s.message and s.level == level for s in self.statuses)


def test_publishes_a_reference_and_its_explanation_for_a_live_scene(ros, models):
    feed = _Feed(ros, models["good"])
    assert feed.until(lambda: len(feed.references) >= 3 and len(feed.explanations) >= 3)
    reference = feed.references[-1]
    assert reference.source == TrajectorySource.LEARNED_REFERENCE and len(reference) == 17
    assert reference.t[-1] == pytest.approx(8.0) and abs(feed.now() - reference.stamp) < 1.0
    explanation = next(e for e in feed.explanations if e.reference_sequence_number == reference.sequence_number)
    assert explanation.stamp == pytest.approx(reference.stamp, abs=1e-9) and list(explanation.agent_ids) == [7]
    assert explanation.object_predictions[0].object_id == 7 and len(explanation.distance_to_corridor) == 16
    assert feed.until(feed.says("learned reference", DiagnosticStatus.OK))
    values = {kv.key: kv.value for kv in feed.statuses[-1].values}
    assert values["model_version"] == "0.0.1" and values["backend"] == "onnxruntime"
    assert float(values["inference_time_ms"]) > 0 and float(values["scene_build_time_ms"]) > 0

    # the ego state stops coming: no reference once it is stale, and the reason
    assert feed.until(feed.says("ego state stale"), ego=False)
    count = len(feed.references)
    assert not feed.until(lambda: len(feed.references) > count, timeout=0.5, ego=False)

    # a NaN in the scene: no reference, the object named; the node lives on and recovers
    assert feed.until(feed.says("non-finite values in object(s) 7"), car_x=math.nan)
    count = len(feed.references)
    assert not feed.until(lambda: len(feed.references) > count, timeout=0.5, car_x=math.nan)
    assert feed.until(lambda: len(feed.references) > count + 2)


def test_a_non_finite_network_output_publishes_no_reference(ros, models):
    feed = _Feed(ros, models["nan"], backend="torch")
    assert feed.until(feed.says("non-finite network output"))
    assert not feed.references and not feed.explanations


@pytest.mark.parametrize("named", [True, False], ids=["its encoder file named", "no encoder file named"])
def test_a_model_of_another_encoder_plans_with_the_encoder_it_records(ros, models, named):
    feed = _Feed(ros, models["route_stops"], scene_encoder=str(ROUTE_STOPS) if named else "")
    assert feed.adapter.planner.encoder.params == load_encoder_params(ROUTE_STOPS) != load_encoder_params()
    assert feed.until(lambda: len(feed.references) >= 2)
    assert feed.references[-1].source == TrajectorySource.LEARNED_REFERENCE
