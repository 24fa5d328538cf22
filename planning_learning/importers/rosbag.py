"""This project's own rosbag2 recordings as normalised logs: simulator runs (``hplan sim
--record``), the switch's fallback-event bags and ``hplan data to-bag`` output.

The log holds what the environment model reported: the ego (``EgoState``, rear axle), every
object by its id with its own stamps (``ObjectList``) and the lights by regulatory element
(``TrafficLightStates``; ``driving_log.log_from_states``). Messages are picked by type, so remapped
topics serve too; where a type is on several topics the ``/env/...`` one is taken, and without
one the bag is refused as ambiguous. Times become seconds since the first ego state.

**The map** is the one the bag's ids refer to: ``custom_data`` ``hplan.map`` (a shipped map name or
an ``.osm`` path) and ``hplan.map_origin``, which the simulator's recorder, the switch and
``hplan data to-bag`` write; ``map_ref`` (``hplan data import --map``) supplies it for a bag that
names none, or overrides it. The map must carry the id of the bag's ``/env/route``: the ids of the
route, the lights and the stop lines mean nothing on another map.

**The frame** is the map's own, the one every node uses: such a log is not re-centred (its map is
copied unchanged, with its id), unlike a dataset's log, whose city coordinates are moved to the
origin.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from planning_common.maps.hdmap import DEFAULT_ORIGIN, SHIPPED_MAPS, map_id_of, shipped_map_path
from planning_learning.driving_log import DrivingLog, finite_track, log_from_states
from planning_learning.importers import SourceError

EGO_TYPE = "planning_msgs/msg/EgoState"
OBJECTS_TYPE = "planning_msgs/msg/ObjectList"
LIGHTS_TYPE = "planning_msgs/msg/TrafficLightStates"
ROUTE_TYPE = "planning_msgs/msg/Route"
#: fewer ego states than this make no log (2 s at the simulator's 50 Hz would be 100)
MIN_EGO_STATES = 10


@dataclass(frozen=True)
class ExistingMap:
    """A Lanelet2 map the log already refers to (copied, not converted)."""

    path: Path
    origin: tuple[float, float]
    map_id: str


def is_own_bag(path: Path) -> bool:
    """Whether ``path`` is a rosbag2 directory with an ego-state topic (a bag of this stack)."""
    metadata = path / "metadata.yaml"
    if not metadata.is_file():
        return False
    try:
        information = yaml.safe_load(metadata.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        return any(entry["topic_metadata"]["type"] == EGO_TYPE for entry in information["topics_with_message_count"])
    except (yaml.YAMLError, UnicodeDecodeError, KeyError, TypeError):
        return True  # a damaged bag of ours, most likely: reading it names the problem


def _topic(topics: dict, msg_type: str, required: bool, path: Path) -> str | None:
    names = sorted(name for name, topic in topics.items() if topic.msg_type == msg_type)
    if not names:
        if required:
            raise SourceError(f"{path}: no {msg_type} topic")
        return None
    if len(names) == 1:
        return names[0]
    env = [n for n in names if n.startswith("/env/")]
    if len(env) == 1:
        return env[0]
    raise SourceError(f"{path}: {msg_type} on several topics ({', '.join(names)}); cannot tell which one the "
                      "environment model published")


def _resolve_map(path: Path, custom: dict[str, str], map_ref: str | None, route_map_id: str | None) -> ExistingMap:
    from planning_common.recording import read_map_note

    try:
        noted, noted_origin = read_map_note(custom)
    except ValueError as error:
        raise SourceError(f"{path}: {error}") from None
    ref = map_ref or noted
    if not ref:
        raise SourceError(f"{path}: the bag names no map (no hplan.map in its custom_data); give it with --map")
    origin = noted_origin if map_ref is None and noted_origin is not None else DEFAULT_ORIGIN
    if ref in SHIPPED_MAPS:
        existing = ExistingMap(shipped_map_path(ref), DEFAULT_ORIGIN, ref)
    else:
        file = Path(ref)
        if not file.is_file():
            raise SourceError(f"{path}: the bag's map {ref} does not exist here; give it with --map")
        existing = ExistingMap(file.resolve(), origin, map_id_of(file))  # loaded once, by the importer
    if route_map_id is not None and route_map_id != existing.map_id:
        raise SourceError(f"{path}: the bag's route refers to map {route_map_id!r}, the map {ref} is "
                          f"{existing.map_id!r}")
    return existing


def read_own_bag(path: Path, domain: str, map_ref: str | None = None) -> tuple[DrivingLog, ExistingMap, dict]:
    """The log of one of this project's bags, the map it refers to, and counts. Raises SourceError."""
    from planning_common.recording import BagError, BagReader, deserialize
    from planning_common.ros.conversions import (
        ego_state_from_msg, object_list_from_msg, route_from_msg, traffic_lights_from_msg,
    )

    converters = {EGO_TYPE: ego_state_from_msg, OBJECTS_TYPE: object_list_from_msg,
                  LIGHTS_TYPE: traffic_lights_from_msg, ROUTE_TYPE: route_from_msg}
    received: dict[str, list] = {t: [] for t in converters}
    rejected = 0
    try:
        with BagReader(path) as bag:
            topics = {t: _topic(bag.topics, t, t == EGO_TYPE, path) for t in converters}
            by_topic = {topic: msg_type for msg_type, topic in topics.items() if topic is not None}
            for message in bag.messages(topics=list(by_topic)):
                msg_type = by_topic[message.topic]
                try:
                    received[msg_type].append(converters[msg_type](deserialize(message)))
                except (ValueError, TypeError):  # a malformed message is counted, not fatal
                    rejected += 1
            custom = bag.custom_data
    except BagError as error:
        raise SourceError(str(error)) from None
    egos = sorted((e for e in received[EGO_TYPE] if _finite_ego(e)), key=lambda e: e.stamp)
    egos = [e for k, e in enumerate(egos) if k == 0 or e.stamp > egos[k - 1].stamp]
    dropped_ego = len(received[EGO_TYPE]) - len(egos)  # non-finite or repeated stamps
    if len(egos) < MIN_EGO_STATES:
        raise SourceError(f"{path}: {len(egos)} usable ego states, at least {MIN_EGO_STATES} needed")
    routes = received[ROUTE_TYPE]
    existing = _resolve_map(path, custom, map_ref, routes[-1].map_id if routes else None)
    t0 = egos[0].stamp
    shift = _shifter(t0)
    log = log_from_states(domain, path.name, "rosbag2", str(path), [shift(e) for e in egos],
                          sorted((shift(o) for o in received[OBJECTS_TYPE] if math.isfinite(o.stamp)),
                                 key=lambda o: o.stamp),
                          sorted((shift(lt) for lt in received[LIGHTS_TYPE] if math.isfinite(lt.stamp)),
                                 key=lambda lt: lt.stamp))
    agents = tuple(track for track in (finite_track(a) for a in log.agents) if len(track.t) >= 2)
    log = DrivingLog(log.domain, log.log_id, log.source_format, log.source_path, log.ego, agents, log.lights,
                     city=existing.map_id, notes=(f"recorded at t0 = {t0:.3f} s of the bag's clock",))
    counts = {"agents": len(agents), "dropped_tracks": len(_object_ids(received[OBJECTS_TYPE])) - len(agents),
              "ego_samples": len(egos), "dropped_ego_samples": dropped_ego, "rejected_messages": rejected,
              "lights": len(log.lights), "routes": len(routes), "clock_start_s": t0}
    return log, existing, counts


def _object_ids(object_lists) -> set[int]:
    return {obj.id for objects in object_lists for obj in objects.objects}


def _finite_ego(ego) -> bool:
    return all(math.isfinite(v) for v in (ego.stamp, ego.pose.x, ego.pose.y, ego.pose.heading, ego.velocity))


def _shifter(t0: float):
    """Re-stamps a converted message ``t0`` s earlier (a log's times start at its first ego state)."""
    def shift(item):
        return dataclasses.replace(item, stamp=item.stamp - t0)

    return shift


__all__ = ["ExistingMap", "is_own_bag", "read_own_bag"]
