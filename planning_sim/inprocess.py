"""The in-process engine: the stack's nodes in the simulator's process, their messages handed over directly.

``hplan sim --engine inprocess`` (and ``hplan suite``) runs the same scenario as the DDS engine, with the
same node code, in one process and without DDS:

* every node of the stack is built exactly as its own process builds it -- its module's ``ADAPTER`` on an
  rclpy node with the same ``--ros-args`` (remappings, parameters, simulated time, lock-step and its
  ``lockstep_after``) -- but on an :class:`InProcessNode`, whose publishers hand each message to the
  subscriptions of the same topic in this process. The message is serialized and deserialized on the
  way, as DDS does (a float32 field rounds the same), and delivered at once: what an idle node's
  executor does with a message the moment it arrives. Endpoints match as DDS matches them (type,
  reliability, durability); a transient-local publisher's last messages reach a transient-local
  subscription created later, before the next step.
* the simulator, instead of waiting for the nodes' answers, runs at each step the cycle of every node
  due at that time, in the stack's order -- the order the lock-step protocol imposes on the processes
  (``planning_common.ros.lockstep``). A cycle is run as rclpy's executor runs a timer (``call_timer``,
  then the callback), so the node's own lock-step announcer answers, and the simulator's
  ``LockstepBook`` checks that everyone due has answered, as on DDS.
* CAN goes over python-can's in-process ``virtual`` bus, on a channel of its own per run.

So the per-step actuator commands and the summary are those of the DDS engine (a test compares them);
what is left out is the deployed wiring itself -- discovery, transport, separate processes -- which the
DDS engine keeps proving. A node whose cycle raises ends as its process would (exit status 1, its
traceback logged); the simulator stops waiting for it and the others go on.
"""

from __future__ import annotations

import importlib
import itertools
import logging
import time
import traceback
from collections import Counter, defaultdict, deque
from dataclasses import dataclass
from typing import Any, Callable

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription

from planning_common.ros.runner import StartupError
from planning_sim.scenario import Scenario
from planning_sim.stacks import NodeLaunch, Stack

_LOG = logging.getLogger(__name__)
_CHANNELS = itertools.count()  # one in-process CAN channel per run, so two runs in one process never cross


def _matches(publisher: Any, subscription: Any) -> bool:
    """Whether DDS would match the two endpoints: same type, and the offer meets the request."""
    if publisher.msg_type is not subscription.msg_type:
        return False
    offered, requested = publisher.qos_profile, subscription.qos_profile
    if requested.reliability == ReliabilityPolicy.RELIABLE and offered.reliability != ReliabilityPolicy.RELIABLE:
        return False
    return not (requested.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and offered.durability != DurabilityPolicy.TRANSIENT_LOCAL)


class InProcessEngine:
    """The message exchange between the :class:`InProcessNode` s of one run."""

    def __init__(self, context: Any) -> None:
        self.context = context
        self._subscriptions: dict[str, list[Any]] = defaultdict(list)
        # The last messages (depth of the offer) of each transient-local publisher, for late subscriptions.
        self._history: dict[Any, deque] = {}
        self._late: list[Any] = []  # transient-local subscriptions that have not been given that history yet
        self._owners: dict[Any, InProcessNode] = {}  # subscription -> its node
        self.published: Counter[str] = Counter()  # topic -> messages published

    def create_node(self, name: str, ros_arguments: list[str] | None = None, *,
                    contain_failures: bool = False) -> "InProcessNode":
        """A node on this engine; with ``contain_failures`` (the stack's nodes) an exception in one of its
        callbacks ends that node, as it would end its process, instead of the run."""
        return InProcessNode(name, engine=self, contain_failures=contain_failures, context=self.context,
                             cli_args=ros_arguments, use_global_arguments=False)

    # ------------------------------------------------------------------ endpoints (called by InProcessNode)

    def attach_publisher(self, publisher: Any) -> None:
        if publisher.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL:
            self._history[publisher] = deque(maxlen=max(1, publisher.qos_profile.depth))
        publisher.publish = lambda msg, publisher=publisher: self.publish(publisher, msg)

    def attach_subscription(self, subscription: Any, node: "InProcessNode") -> None:
        self._owners[subscription] = node
        if subscription._callback_type not in (Subscription.CallbackType.MessageOnly,  # noqa: SLF001
                                               Subscription.CallbackType.WithMessageInfo):
            raise TypeError(f"subscription to {subscription.topic_name}: unknown callback type")
        self._subscriptions[subscription.topic_name].append(subscription)
        if subscription.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL:
            self._late.append(subscription)

    def detach_subscription(self, subscription: Any) -> None:
        subscriptions = self._subscriptions.get(subscription.topic_name, [])
        if subscription in subscriptions:
            subscriptions.remove(subscription)
        if subscription in self._late:
            self._late.remove(subscription)

    # ------------------------------------------------------------------ delivery

    def publish(self, publisher: Any, msg: Any) -> None:
        if isinstance(msg, bytes):
            data = msg
        elif isinstance(msg, publisher.msg_type):
            data = serialize_message(msg)
        else:  # what rclpy's own publish raises
            raise TypeError(f"Expected {publisher.msg_type}, got {type(msg)}")
        topic = publisher.topic_name
        self.published[topic] += 1
        if publisher in self._history:
            self._history[publisher].append(data)
        receivers = [s for s in self._subscriptions.get(topic, ()) if _matches(publisher, s)]
        self._deliver(receivers, publisher.msg_type, data)

    def _deliver(self, receivers: list[Any], msg_type: type, data: bytes) -> None:
        message = None
        for subscription in receivers:
            owner = self._owners[subscription]
            if owner.ended is not None:
                continue  # a node that ended receives nothing, as a process that exited
            if subscription.raw:
                payload = data
            else:
                # One deserialized copy per message: the nodes convert it at once and never change it.
                message = deserialize_message(data, msg_type) if message is None else message
                payload = message
            if subscription._callback_type is Subscription.CallbackType.MessageOnly:  # noqa: SLF001
                owner.call(subscription.callback, payload)
            else:  # the message info a recorder reads its times from (DDS's source and reception stamps)
                now = time.time_ns()
                owner.call(subscription.callback, payload, {"source_timestamp": now, "received_timestamp": now})

    def deliver_history(self) -> None:
        """Give transient-local subscriptions created since the last call what their publishers keep
        (DDS does this on matching; here before the next step)."""
        late, self._late = self._late, []
        for subscription in late:
            for publisher, kept in self._history.items():
                if publisher.topic_name == subscription.topic_name and _matches(publisher, subscription):
                    for data in list(kept):
                        self._deliver([subscription], publisher.msg_type, data)


class InProcessNode(Node):
    """An rclpy node whose publishers and subscriptions are joined through an :class:`InProcessEngine`
    (its DDS endpoints exist, so the graph shows them, but no message goes through DDS)."""

    def __init__(self, node_name: str, *, engine: InProcessEngine, contain_failures: bool = False,
                 **kwargs: Any) -> None:
        self._engine = engine  # before Node.__init__: it creates the parameter-events publisher
        self._contain_failures = contain_failures
        self.ended: int | None = None  # the exit status its process would have had, once a callback raised
        super().__init__(node_name, **kwargs)

    def call(self, callback: Callable[..., Any], *args: Any) -> None:
        """Run one of the node's callbacks; with ``contain_failures`` an exception ends the node (logged with
        its traceback, exit status 1), as an exception out of ``rclpy.spin`` ends its process."""
        if not self._contain_failures:
            callback(*args)
            return
        try:
            callback(*args)
        except Exception:  # noqa: BLE001 -- the node ends; the run goes on
            self.ended = 1
            self.get_logger().error(f"a callback raised; the node ends:\n{traceback.format_exc()}")

    def create_publisher(self, *args: Any, **kwargs: Any) -> Any:
        publisher = super().create_publisher(*args, **kwargs)
        self._engine.attach_publisher(publisher)
        return publisher

    def create_subscription(self, *args: Any, **kwargs: Any) -> Any:
        subscription = super().create_subscription(*args, **kwargs)
        self._engine.attach_subscription(subscription, self)
        return subscription

    def destroy_subscription(self, subscription: Any) -> bool:
        self._engine.detach_subscription(subscription)
        return super().destroy_subscription(subscription)


@dataclass
class _Member:
    launch: NodeLaunch
    node: InProcessNode
    adapter: Any


#: The exit status of a node process that refuses to start (``planning_common.ros.runner``).
STARTUP_FAILURE_STATUS = 2


class InProcessStack:
    """A stack's nodes built in this process on ``engine``'s nodes; :meth:`run_cycles` steps them.

    ``can_channel`` is the in-process CAN channel of the run's simulator (``SimulatorParams.can_channel``
    with ``can_interface: virtual``).

    A node that cannot be built (a missing model file, bad parameters) is what its process would be: it logs
    ``<node>: cannot start: <reason>``, counts as exited with status 2 from the start (``dead``,
    ``exited_participants``) and the others drive on, as on DDS, where the simulator stops waiting for it.
    """

    def __init__(self, stack: Stack, engine: InProcessEngine, *, scenario: Scenario | None = None,
                 can_channel: str | None = None) -> None:
        self.stack = stack
        self.engine = engine
        self.can_channel = can_channel or f"hplan-inprocess-{next(_CHANNELS)}"
        self.members: list[_Member] = []
        self.refused: list[tuple[NodeLaunch, str]] = []  # the nodes that could not start, and why
        try:
            for launch in stack.nodes:
                extra = (("-p", "can_interface:=virtual", "-p", f"can_channel:={self.can_channel}") if launch.can_bus
                         else ())
                arguments = launch.ros_arguments(scenario=scenario, after=stack.predecessors(launch), extra=extra)
                adapter_class = importlib.import_module(launch.module).ADAPTER
                node = engine.create_node(launch.name, arguments, contain_failures=True)
                try:
                    adapter = adapter_class(node)
                except StartupError as error:
                    self._refuse(launch, node, str(error))
                    continue
                except Exception as error:  # noqa: BLE001 -- as run_node: one line naming the node and the reason
                    self._refuse(launch, node, f"{type(error).__name__}: {error}")
                    continue
                self.members.append(_Member(launch, node, adapter))
        except BaseException:
            self.close()
            raise

    def _refuse(self, launch: NodeLaunch, node: Any, reason: str) -> None:
        node.destroy_node()
        _LOG.error("%s: cannot start: %s", launch.name, reason)
        self.refused.append((launch, reason))

    def run_cycles(self, now_ns: int) -> None:
        """Run, in the stack's order, the cycle of every living node whose timer is due at ``now_ns``
        (the node clocks have been set to it by the step's ``/clock``)."""
        for member in self.members:
            for timer in member.node.timers:
                if member.node.ended is not None or timer.is_canceled():
                    continue
                until = timer.time_until_next_call()
                if until is None or until > 0:
                    continue
                with timer.handle:
                    timer.handle.call_timer()
                member.node.call(timer.callback)

    def exited_participants(self) -> list[str]:
        """The lock-step names of the nodes that ended (for ``Simulator(exited=...)``)."""
        return [*(launch.fully_qualified_name for launch, _ in self.refused),
                *(m.launch.fully_qualified_name for m in self.members if m.node.ended is not None)]

    def dead(self) -> dict[str, int]:
        """Node name -> exit status of the nodes that ended or never started (as ``StackProcesses.dead``)."""
        return {**{launch.name: STARTUP_FAILURE_STATUS for launch, _ in self.refused},
                **{m.launch.name: m.node.ended for m in self.members if m.node.ended is not None}}

    def close(self) -> None:
        for member in reversed(self.members):
            if hasattr(member.adapter, "close"):
                try:
                    member.adapter.close()
                except Exception as error:  # noqa: BLE001 -- closing one must not keep the others open
                    _LOG.warning("closing %s: %r", member.launch.name, error)
            member.node.destroy_node()
        self.members = []


#: The engines ``run_scenario`` knows (``--engine``).
ENGINES: tuple[str, ...] = ("ros", "inprocess")


def check_engine(name: str) -> str:
    if name not in ENGINES:
        raise ValueError(f"unknown engine {name!r}; known: {', '.join(ENGINES)}")
    return name


__all__ = ["ENGINES", "InProcessEngine", "InProcessNode", "InProcessStack", "STARTUP_FAILURE_STATUS", "check_engine"]
