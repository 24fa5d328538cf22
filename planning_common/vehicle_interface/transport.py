"""Opening the CAN bus between the planner and the vehicle or simulator.

Three python-can interfaces are allowed, nothing else:

``virtual``
    In one process (unit tests). ``channel`` names the shared bus
    (default ``"vehicle_interface"``); a bus does not receive its own frames.

``udp_multicast``
    Between processes on *this machine* (controller and closed-loop
    simulator). python-can's ``UdpMulticastBus`` is always opened with
    ``hop_limit=0`` (IPv6 hop limit, or IPv4 TTL): the kernel then delivers the
    datagrams to the group's members on this host and transmits nothing on any
    link. A ``hop_limit > 0`` is refused unless ``allow_network=True`` is passed.
    ``channel`` is a literal multicast address, default python-can's
    ``UdpMulticastBus.DEFAULT_GROUP_IPv6`` (``ff15:7079:7468:6f6e:6465:6d6f:6d63:6173``,
    site-local scope); ``UdpMulticastBus.DEFAULT_GROUP_IPv4`` (``239.74.163.2``)
    works as well. The UDP port is ``UDP_MULTICAST_BASE_PORT + ROS_DOMAIN_ID``
    (domain 0 when the variable is unset or empty), so runs in different ROS
    domains do not hear each other.

    Two properties of this bus to know about:

    * it hands a process its own frames back (multicast loopback reaches the
      sending socket too), unlike ``virtual``. Pass ``receive_ids`` (e.g.
      ``STATUS_IDS`` on the planner) so each side only sees the other's frames;
    * joining the group makes the kernel send the usual MLD (IPv6) or IGMP
      (IPv4) membership report on the interface of the multicast route, on
      open and on close. Those carry no frame data; the frames themselves never
      leave the host.

``socketcan``
    The car. ``channel`` (e.g. ``"can0"``) is required; further keyword
    arguments go to python-can's ``SocketcanBus``.

The bus classes are constructed directly, not through ``can.Bus``, so that
python-can's configuration files and ``CAN_*`` environment variables cannot
change the interface, channel, port or hop limit behind the caller's back.

:func:`send_frame` and :func:`receive_frame` turn ``can.CanError`` into a
result with a reason, so a control loop survives a bus fault (e.g. a full
transmit queue, a bus that was shut down, a stray datagram on the port).
"""

from __future__ import annotations

import ipaddress
import os
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import can

VIRTUAL = "virtual"
UDP_MULTICAST = "udp_multicast"
SOCKETCAN = "socketcan"
INTERFACES = (VIRTUAL, UDP_MULTICAST, SOCKETCAN)

DEFAULT_VIRTUAL_CHANNEL = "vehicle_interface"
#: UDP port of ROS domain 0; domain ``d`` uses ``UDP_MULTICAST_BASE_PORT + d``.
UDP_MULTICAST_BASE_PORT = 43000
#: Largest ROS_DOMAIN_ID ROS 2 allows (the DDS port formula runs out above it).
MAX_ROS_DOMAIN_ID = 232


def ros_domain_id(environ: Mapping[str, str] | None = None) -> int:
    """ROS_DOMAIN_ID from ``environ`` (default ``os.environ``); 0 if unset or empty."""
    value = (os.environ if environ is None else environ).get("ROS_DOMAIN_ID", "").strip()
    if not value:
        return 0
    try:
        domain_id = int(value)
    except ValueError:
        raise ValueError(f"ROS_DOMAIN_ID={value!r} is not an integer") from None
    if not 0 <= domain_id <= MAX_ROS_DOMAIN_ID:
        raise ValueError(f"ROS_DOMAIN_ID={domain_id} outside 0..{MAX_ROS_DOMAIN_ID}")
    return domain_id


def udp_multicast_port(domain_id: int | None = None) -> int:
    """UDP port of the multicast bus for ``domain_id`` (default: from ROS_DOMAIN_ID)."""
    if domain_id is None:
        domain_id = ros_domain_id()
    if not 0 <= domain_id <= MAX_ROS_DOMAIN_ID:
        raise ValueError(f"domain id {domain_id} outside 0..{MAX_ROS_DOMAIN_ID}")
    return UDP_MULTICAST_BASE_PORT + domain_id


def _multicast_group(channel: str | None) -> str:
    from can.interfaces.udp_multicast import UdpMulticastBus

    group = UdpMulticastBus.DEFAULT_GROUP_IPv6 if channel is None else channel
    try:
        address = ipaddress.ip_address(group)
    except ValueError:
        # No host names: resolving one could pick a unicast address.
        raise ValueError(f"udp_multicast channel {group!r} is not a literal IP address") from None
    if not address.is_multicast:
        # The hop limit applies to multicast only; a unicast destination
        # would be routed with the normal TTL.
        raise ValueError(f"udp_multicast channel {group!r} is not a multicast address")
    return group


def open_bus(
    interface: str,
    channel: str | None = None,
    *,
    receive_ids: Iterable[int] | None = None,
    hop_limit: int = 0,
    allow_network: bool = False,
    port: int | None = None,
    **kwargs: Any,
) -> can.BusABC:
    """Open the vehicle-interface bus.

    ``receive_ids`` installs exact-match filters for those 11-bit ids.
    ``hop_limit``, ``allow_network`` and ``port`` apply to ``udp_multicast``
    only (``port`` overrides the ROS_DOMAIN_ID-derived one). Raises
    ``ValueError`` for an unknown interface or a refused configuration.
    """
    if interface not in INTERFACES:
        raise ValueError(f"interface {interface!r} not supported; use one of {INTERFACES}")
    if receive_ids is not None:
        if "can_filters" in kwargs:
            raise ValueError("pass receive_ids or can_filters, not both")
        kwargs["can_filters"] = [
            {"can_id": frame_id, "can_mask": 0x7FF, "extended": False}
            for frame_id in sorted(set(receive_ids))
        ]
    if interface != UDP_MULTICAST:
        if hop_limit != 0 or allow_network or port is not None:
            raise ValueError("hop_limit, allow_network and port apply to udp_multicast only")
    if interface == VIRTUAL:
        from can.interfaces.virtual import VirtualBus

        return VirtualBus(channel=DEFAULT_VIRTUAL_CHANNEL if channel is None else channel, **kwargs)
    if interface == SOCKETCAN:
        if not channel:
            raise ValueError("socketcan needs a channel, e.g. 'can0'")
        from can.interfaces.socketcan import SocketcanBus

        return SocketcanBus(channel=channel, **kwargs)

    from can.interfaces.udp_multicast import UdpMulticastBus

    if isinstance(hop_limit, bool) or not isinstance(hop_limit, int) or hop_limit < 0:
        raise ValueError(f"hop_limit must be an int >= 0, got {hop_limit!r}")
    if hop_limit > 0 and not allow_network:
        raise ValueError(
            f"udp_multicast with hop_limit={hop_limit} would put frames on the network; "
            "pass allow_network=True if that is really intended"
        )
    group = _multicast_group(channel)
    if port is None:
        port = udp_multicast_port()
    elif not 1 <= port <= 65535:
        raise ValueError(f"port {port} outside 1..65535")
    # fd=False: the interface is classic CAN; python-can then refuses to send
    # and drops received CAN FD frames.
    return UdpMulticastBus(channel=group, port=port, hop_limit=hop_limit, fd=False, **kwargs)


@dataclass(frozen=True)
class SendResult:
    """Outcome of :func:`send_frame`; truthy exactly when sent."""

    ok: bool
    reason: str = ""

    def __bool__(self) -> bool:
        return self.ok


@dataclass(frozen=True)
class ReceiveResult:
    """Outcome of :func:`receive_frame`.

    ``message`` is None on a timeout (``error`` empty) or a bus error
    (``error`` says which); truthy exactly when a message arrived.
    """

    message: can.Message | None
    error: str = ""

    def __bool__(self) -> bool:
        return self.message is not None


def _describe(error: can.CanError) -> str:
    cause = error.__cause__
    text = f"{type(error).__name__}: {error}"
    return f"{text} ({type(cause).__name__}: {cause})" if cause is not None else text


def send_frame(bus: can.BusABC, msg: can.Message, timeout: float | None = 0.1) -> SendResult:
    """Send ``msg``; a ``can.CanError`` becomes ``SendResult(False, reason)``.

    ``timeout`` bounds a blocking send (a full socketcan queue) so a control
    loop is not stalled; ``None`` blocks.
    """
    try:
        bus.send(msg, timeout=timeout)
    except can.CanError as error:
        return SendResult(False, _describe(error))
    return SendResult(True)


def receive_frame(bus: can.BusABC, timeout: float | None = 0.1) -> ReceiveResult:
    """Receive one message; a ``can.CanError`` becomes a result with ``error`` set."""
    try:
        return ReceiveResult(bus.recv(timeout))
    except can.CanError as error:
        return ReceiveResult(None, _describe(error))
