"""The encoder's live input path (``planning_common.scene_history``): messages as a node receives
them become the same scene the dataset builder makes from the recording of the same drive."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from planning_common.recording import BagReader, deserialize, write_bag
from planning_common.ros.conversions import (
    ego_state_from_msg, object_list_from_msg, route_from_msg, traffic_lights_from_msg,
)
from planning_common.scene import EgoState, ObjectClass, ObjectList, Pose2D, TrackedObject
from planning_common.scene_encoder import encoder_for, load_encoder_params
from planning_common.scene_history import SceneHistory
from planning_learning.driving_log import save_log
from planning_learning.expert_data import episode_log
from planning_learning.samples import FilterReport, LogSampler
from planning_learning.to_bag import env_records
from planning_sim.expert import drive_episode
from planning_sim.scenario import load_shipped_scenario, shipped_scenario_path
from planning_sim.world import World

SCENARIO = "pedestrian_crosswalk"  # lights, a pedestrian, the ego stopping and going


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The expert's drive as a log (what the dataset is built from) and as a bag of its environment model."""
    root = tmp_path_factory.mktemp("drive")
    world = World(load_shipped_scenario(SCENARIO))
    episode = drive_episode(world)
    folder = root / "sim" / "urban" / "unit" / "0000001"
    save_log(episode_log(episode, "sim/urban/unit", "0000001", "unit test"), folder)
    shutil.copyfile(shipped_scenario_path(SCENARIO), folder / "scenario.yaml")
    bag = write_bag(root / "bag", env_records(world.route(), episode.ego, episode.objects, episode.lights))
    return folder, bag, world.hdmap


def _live_scenes(bag, hdmap, times: set[float]) -> dict[float, dict]:
    """Feed the bag's messages, converted at the edge as a node does, and encode at ``times``."""
    converters = {"/env/ego_state": ("add_ego", ego_state_from_msg), "/env/objects": ("add_objects", object_list_from_msg),
                  "/env/traffic_lights": ("set_lights", traffic_lights_from_msg),
                  "/env/route": ("set_route", route_from_msg)}
    history = SceneHistory(load_encoder_params())
    encoder = encoder_for(hdmap)
    scenes, pending = {}, None
    with BagReader(bag) as reader:
        for message in reader.messages(topics=list(converters)):
            if pending is not None and message.log_time_ns != pending:  # every message of that instant is in
                scenes[round(pending * 1e-9, 6)] = encoder.encode(history.scene_input()).arrays()
                pending = None
            method, convert = converters[message.topic]
            getattr(history, method)(convert(deserialize(message)))
            if round(message.log_time_ns * 1e-9, 6) in times and message.topic == "/env/ego_state":
                pending = message.log_time_ns
    if pending is not None:
        scenes[round(pending * 1e-9, 6)] = encoder.encode(history.scene_input()).arrays()
    return scenes


def test_a_live_scene_equals_the_scene_built_from_the_recording_of_the_same_drive(recorded):
    folder, bag, hdmap = recorded
    recorded_samples = {round(float(s["time"]), 6): s for s in
                        LogSampler(folder, stride=0.5, pseudo_ego=False).samples(FilterReport())}
    assert len(recorded_samples) >= 20
    live = _live_scenes(bag, hdmap, set(recorded_samples))
    assert set(live) == set(recorded_samples)
    agents_seen = lights_seen = 0
    for t, sample in recorded_samples.items():
        for name, array in live[t].items():
            np.testing.assert_allclose(array, sample[name], rtol=0, atol=1e-5, err_msg=f"{name} at t = {t}")
        agents_seen += int(sample["agent_mask"].sum()) - 1
        lights_seen += int(sample["map_attributes"][:, -6:].sum() > 0)
    assert agents_seen > 0 and lights_seen > 0  # the comparison covered the pedestrian and the lights


def _ego(t: float, x: float = 0.0, heading: float = 0.0) -> EgoState:
    return EgoState(t, Pose2D(x, 0.0, heading), 5.0, 0.0, 0.0, 0.0)


def _objects(t: float, *entries: tuple[int, float]) -> ObjectList:
    return ObjectList(t, tuple(TrackedObject(i, ObjectClass.CAR, Pose2D(x, 3.0, 0.0), (2.0, 0.0), (0.0, 0.0),
                                             4.5, 1.8, 1.5, 1.0, ()) for i, x in entries))


def test_out_of_order_repeated_and_non_finite_samples_are_dropped_and_counted():
    history = SceneHistory(load_encoder_params())
    assert history.add_ego(_ego(1.0)) and history.add_ego(_ego(1.1, 0.5))
    assert not history.add_ego(_ego(1.05)) and not history.add_ego(_ego(1.1))
    assert not history.add_ego(_ego(1.2, math.nan))
    history.add_objects(_objects(1.1, (7, 10.0)))
    history.add_objects(_objects(1.0, (7, 9.0)))  # older than what the track holds
    assert history.dropped == 4
    assert history.ego.stamp == 1.1 and history.scene_input().ego.states[-1, 0] == 0.5


def test_there_is_no_scene_before_an_ego_state():
    with pytest.raises(ValueError, match="no ego state"):
        SceneHistory(load_encoder_params()).scene_input()


def test_objects_behind_the_ego_state_are_carried_to_now_and_gone_ones_are_left_out():
    history = SceneHistory(load_encoder_params())
    for k in range(31):  # 3 s of ego states at 10 Hz, objects at 5 Hz
        t = round(k * 0.1, 6)
        history.add_ego(_ego(t, 5.0 * t))
        if k % 2 == 0:
            history.add_objects(_objects(t, (7, 10.0 + 2.0 * t)) if k < 30 else _objects(t))
        if k == 29:  # 0.1 s after the last object list: car 7 is carried to now
            (agent,) = history.scene_input().agents
            assert agent.id == 7 and bool(agent.valid[-1])
            assert agent.states[-1, 0] == pytest.approx(10.0 + 2.0 * 2.9)
            assert agent.valid.all()  # 2 s of history at 0.5 s, all within its track
    assert history.scene_input().agents == []  # the latest list no longer has it


def test_an_object_list_newer_than_the_ego_state_keeps_its_objects_at_the_ego_time():
    """On a car the object list may arrive after the newest ego state: its objects are there now,
    interpolated to the ego's time where their track spans it, else carried back at their velocity."""
    history = SceneHistory(load_encoder_params())
    history.add_ego(_ego(1.0, 5.0))
    history.add_objects(_objects(1.05, (7, 20.0)))  # first seen 0.05 s after the ego state
    (agent,) = history.scene_input().agents
    assert agent.id == 7 and agent.states[-1, 0] == pytest.approx(20.0 - 2.0 * 0.05)
    history.add_ego(_ego(2.0, 10.0))
    history.add_objects(_objects(1.95, (7, 21.8)))
    history.add_objects(_objects(2.05, (7, 22.2)))
    (agent,) = history.scene_input().agents
    assert agent.states[-1, 0] == pytest.approx(22.0)  # between its samples at 1.95 and 2.05 s
    history.add_objects(_objects(2.7, (7, 23.6)))  # more than one history step after the ego state
    assert history.scene_input().agents == []


def test_many_histories_at_once_equal_one_at_a_time_bit_for_bit():
    from planning_common.scene_history import TrackTable, histories_at, history_at

    rng = np.random.default_rng(3)
    tracks = []
    for length in (1, 2, 7, 26):
        t = np.sort(rng.uniform(0.0, 3.0, length)) if length > 1 else np.array([2.0])
        tracks.append(np.column_stack((np.unique(t) if length > 1 else t,
                                       rng.normal(size=(len(np.unique(t)) if length > 1 else 1, 5)))))
    # the times between samples, before and after each track, and at its own samples and ends
    times = np.concatenate(([0.5, 1.0, 1.5, 2.0, 2.5], tracks[3][[0, 5, -1], 0], [tracks[3][-1, 0] + 5e-7]))
    states, valid = histories_at(tracks, times)
    for k, track in enumerate(tracks):
        one_states, one_valid = history_at(track[:, 0], track[:, 1:], times)
        np.testing.assert_array_equal(valid[k], one_valid)
        np.testing.assert_array_equal(states[k], one_states)  # the dataset and the live scene agree exactly
    some_states, some_valid = TrackTable(tracks).at(times, np.array([3, 0]))
    np.testing.assert_array_equal(some_states, states[[3, 0]])
    np.testing.assert_array_equal(some_valid, valid[[3, 0]])
    assert histories_at([], times)[0].shape == (0, len(times), 5)
    with pytest.raises(ValueError, match="without samples"):
        TrackTable([tracks[0], np.zeros((0, 6))])
