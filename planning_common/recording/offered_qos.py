"""The QoS a topic's publishers offered, as rosbag2 stores it per topic.

rosbag2 (metadata version 8, the layout written here) keeps ``offered_qos_profiles``
as a YAML *string* holding a list of profiles with rmw enum values and durations
split into ``sec``/``nsec``. The same string goes into the MCAP channel metadata,
so readers that match channels against metadata.yaml (rosbags does) see one value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

import yaml

from planning_common.interfaces import Durability, QosSpec, Reliability

#: rmw enum values (rmw/types.h); rosbag2 metadata version 8 stores these integers.
HISTORY_KEEP_LAST = 1
RELIABILITY_RELIABLE, RELIABILITY_BEST_EFFORT = 1, 2
DURABILITY_TRANSIENT_LOCAL, DURABILITY_VOLATILE = 1, 2
LIVELINESS_AUTOMATIC = 1
#: RMW_DURATION_INFINITE in ns; what the graph reports for "no deadline / lifespan / lease".
INFINITE_NS = 2**63 - 1

_NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class OfferedQos:
    """One publisher's offered QoS profile (rmw enum values; durations in ns)."""

    reliability: int
    durability: int
    history: int = HISTORY_KEEP_LAST
    depth: int = 0
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: int = LIVELINESS_AUTOMATIC
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    @property
    def reliable(self) -> bool:
        return self.reliability == RELIABILITY_RELIABLE

    @property
    def transient_local(self) -> bool:
        return self.durability == DURABILITY_TRANSIENT_LOCAL

    @classmethod
    def from_spec(cls, spec: QosSpec) -> OfferedQos:
        """What a publisher created from the interface table offers."""
        return cls(
            reliability=RELIABILITY_RELIABLE if spec.reliability is Reliability.RELIABLE else RELIABILITY_BEST_EFFORT,
            durability=DURABILITY_TRANSIENT_LOCAL if spec.durability is Durability.TRANSIENT_LOCAL else DURABILITY_VOLATILE,
            depth=spec.depth,
        )

    @classmethod
    def from_rclpy(cls, profile: Any) -> OfferedQos:
        """From an ``rclpy.qos.QoSProfile``, e.g. a publisher's as ``get_publishers_info_by_topic`` reports it."""
        return cls(
            reliability=int(profile.reliability), durability=int(profile.durability), history=int(profile.history),
            depth=int(profile.depth), deadline_ns=profile.deadline.nanoseconds, lifespan_ns=profile.lifespan.nanoseconds,
            liveliness=int(profile.liveliness),
            liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
            avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
        )

    @classmethod
    def from_rosbags(cls, qos: Any) -> OfferedQos:
        """From a ``rosbags.interfaces.Qos`` (what rosbags parses out of a bag)."""

        def ns(time: Any) -> int:
            return time.sec * _NS_PER_S + time.nsec

        return cls(
            reliability=qos.reliability.value, durability=qos.durability.value, history=qos.history.value,
            depth=qos.depth, deadline_ns=ns(qos.deadline), lifespan_ns=ns(qos.lifespan),
            liveliness=qos.liveliness.value, liveliness_lease_duration_ns=ns(qos.liveliness_lease_duration),
            avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions,
        )

    def to_dict(self) -> dict[str, Any]:
        """The rosbag2 (version 8) mapping, keys in rosbag2's order."""

        def time(ns: int) -> dict[str, int]:
            return {"sec": ns // _NS_PER_S, "nsec": ns % _NS_PER_S}

        return {
            "history": self.history, "depth": self.depth, "reliability": self.reliability,
            "durability": self.durability, "deadline": time(self.deadline_ns), "lifespan": time(self.lifespan_ns),
            "liveliness": self.liveliness, "liveliness_lease_duration": time(self.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }


def offered_qos_yaml(profiles: Iterable[OfferedQos]) -> str:
    """The ``offered_qos_profiles`` string: a YAML list of profiles ("" for none, as rosbag2 writes it)."""
    dicts = [profile.to_dict() for profile in profiles]
    if not dicts:
        return ""
    return yaml.safe_dump(dicts, sort_keys=False, default_flow_style=False).strip()
