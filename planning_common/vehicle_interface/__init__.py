"""CAN vehicle interface shared by the Ackermann controller and the simulator.

The controller encodes steering and acceleration commands and checks the
vehicle status it receives; the closed-loop simulator does the reverse. Neither
imports the other: both use this package.

* :mod:`.crc`: CRC-8/SAE-J1850.
* :mod:`.codec`: the frames of ``vehicle.dbc``, :class:`FrameEncoder`,
  :func:`decode_frame` and the receive-side :class:`FrameChecker`. The frame
  layout, CRC coverage and out-of-range policy are documented there.
* :mod:`.transport`: :func:`open_bus` (virtual, udp_multicast with hop limit 0,
  socketcan) and the error-wrapping :func:`send_frame` / :func:`receive_frame`.

Typical planner side::

    bus = open_bus("udp_multicast", receive_ids=STATUS_IDS)
    encoder, checker = FrameEncoder(), FrameChecker(STATUS_IDS)
    sent = send_frame(bus, encoder.steering(0.05, 0.0, VehicleMode.ACTIVE))
    received = receive_frame(bus, timeout=0.02)
    if received and (result := checker.check(received.message)):
        status = result.frame
"""

from .codec import (
    ACCEL_CMD_ID,
    COMMAND_IDS,
    STATUS_IDS,
    STEERING_CMD_ID,
    VEHICLE_STATUS_ID,
    AccelerationCommand,
    CheckResult,
    Frame,
    FrameChecker,
    FrameEncoder,
    FrameRejected,
    RejectReason,
    SteeringCommand,
    VehicleMode,
    VehicleStatus,
    check_layout,
    decode_frame,
    frame_crc,
    load_database,
)
from .crc import crc8_sae_j1850
from .transport import (
    UDP_MULTICAST_BASE_PORT,
    ReceiveResult,
    SendResult,
    open_bus,
    receive_frame,
    ros_domain_id,
    send_frame,
    udp_multicast_port,
)

__all__ = [
    "ACCEL_CMD_ID",
    "COMMAND_IDS",
    "STATUS_IDS",
    "STEERING_CMD_ID",
    "UDP_MULTICAST_BASE_PORT",
    "VEHICLE_STATUS_ID",
    "AccelerationCommand",
    "CheckResult",
    "Frame",
    "FrameChecker",
    "FrameEncoder",
    "FrameRejected",
    "ReceiveResult",
    "RejectReason",
    "SendResult",
    "SteeringCommand",
    "VehicleMode",
    "VehicleStatus",
    "check_layout",
    "crc8_sae_j1850",
    "decode_frame",
    "frame_crc",
    "load_database",
    "open_bus",
    "receive_frame",
    "ros_domain_id",
    "send_frame",
    "udp_multicast_port",
]
