"""Tests of planning_common.vehicle_interface: CRC, DBC, codec, checker, transport.

The udp_multicast tests only ever open buses with hop_limit=0 (the package
refuses anything else without allow_network, and no test passes that flag), so
no frame leaves the machine.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import textwrap
import time
import uuid
from importlib import resources
from pathlib import Path

import can
import cantools
import pytest

from planning_common.vehicle_interface import (
    ACCEL_CMD_ID,
    COMMAND_IDS,
    STATUS_IDS,
    STEERING_CMD_ID,
    UDP_MULTICAST_BASE_PORT,
    VEHICLE_STATUS_ID,
    AccelerationCommand,
    FrameChecker,
    FrameEncoder,
    FrameRejected,
    RejectReason,
    SteeringCommand,
    VehicleMode,
    VehicleStatus,
    check_layout,
    crc8_sae_j1850,
    decode_frame,
    frame_crc,
    load_database,
    open_bus,
    receive_frame,
    ros_domain_id,
    send_frame,
    udp_multicast_port,
)

REPO_ROOT = Path(__file__).resolve().parents[2]
DBC_TEXT = resources.files("planning_common.vehicle_interface").joinpath("vehicle.dbc").read_text()

# One set of in-range values per frame: (encoder method, kwargs, decoded type,
# DBC signal of each kwarg). The signal names are spelled out here rather than
# taken from the codec, so the round trip also checks the codec's mapping.
FRAMES = {
    STEERING_CMD_ID: (
        "steering",
        dict(steering_angle=-0.512, steering_rate=0.25, mode=VehicleMode.ACTIVE),
        SteeringCommand,
        dict(steering_angle="SteerAngleReq", steering_rate="SteerRateReq", mode="Mode"),
    ),
    ACCEL_CMD_ID: (
        "acceleration",
        dict(acceleration=-3.21, jerk=1.5, mode=VehicleMode.CONTROLLED_STOP),
        AccelerationCommand,
        dict(acceleration="AccelReq", jerk="JerkReq", mode="Mode"),
    ),
    VEHICLE_STATUS_ID: (
        "vehicle_status",
        dict(speed=13.37, steering_angle=0.123, acceleration=-0.42, mode=VehicleMode.OFF, ready=True),
        VehicleStatus,
        dict(speed="Speed", steering_angle="SteerAngle", acceleration="Accel", mode="Mode", ready="Ready"),
    ),
}
PHYSICAL_ARGS = [
    (frame_id, name)
    for frame_id, (_, kwargs, _, _) in FRAMES.items()
    for name, value in kwargs.items()
    if name not in ("mode", "ready")
]


def encode(encoder: FrameEncoder, frame_id: int, **overrides) -> can.Message:
    method, kwargs, _, _ = FRAMES[frame_id]
    return getattr(encoder, method)(**{**kwargs, **overrides})


def with_valid_crc(frame_id: int, data: bytes) -> can.Message:
    """A frame with arbitrary payload and a correct CRC, to reach the checks behind the CRC."""
    data = bytearray(data)
    data[0] = frame_crc(frame_id, data)
    return can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False)


# --- CRC ---------------------------------------------------------------------


def test_crc_check_value():
    assert crc8_sae_j1850(b"123456789") == 0x4B


@pytest.mark.parametrize(
    "data, crc",
    [
        # Example results from the AUTOSAR "Specification of CRC Routines"
        # for CRC8 (SAE J1850): independent of the check value above.
        ("00000000", 0x59),
        ("F20183", 0x37),
        ("0FAA0055", 0x79),
        ("00FF5511", 0xB8),
        ("332255AABBCCDDEEFF", 0xCB),
        ("926B55", 0x8C),
        ("FFFFFFFF", 0x74),
    ],
)
def test_crc_autosar_examples(data, crc):
    assert crc8_sae_j1850(bytes.fromhex(data)) == crc


# --- DBC ---------------------------------------------------------------------


def test_dbc_meets_the_interface_requirements():
    db = load_database()
    for frame_id in FRAMES:
        message = db.get_message_by_frame_id(frame_id)
        assert frame_id <= 0x7FF and not message.is_extended_frame and message.length == 8
        assert all(signal.byte_order == "little_endian" for signal in message.signals)
    angle = db.get_message_by_frame_id(STEERING_CMD_ID).get_signal_by_name("SteerAngleReq")
    assert angle.is_signed and angle.scale <= 0.001 and angle.minimum <= -0.7 and angle.maximum >= 0.7
    assert angle.unit == "rad"
    accel = db.get_message_by_frame_id(ACCEL_CMD_ID).get_signal_by_name("AccelReq")
    assert accel.is_signed and accel.scale <= 0.01 and accel.minimum <= -10 and accel.maximum >= 5
    assert accel.unit == "m/s^2"
    # The DBC's mode value table and the Python enum must agree.
    for frame_id in FRAMES:
        choices = db.get_message_by_frame_id(frame_id).get_signal_by_name("Mode").choices
        assert {int(k): str(v) for k, v in choices.items()} == {m.value: m.name for m in VehicleMode}


@pytest.mark.parametrize(
    "old, new, complaint",
    [
        # CRC of the status frame shortened to 7 bits.
        ('SG_ CRC : 0|8@1+ (1,0) [0|255] "" Planner', 'SG_ CRC : 0|7@1+ (1,0) [0|127] "" Planner', "byte 0"),
        # Alive counter of the status frame made signed.
        ('AliveCounter : 8|4@1+ (1,0) [0|15] "" Planner', 'AliveCounter : 8|4@1- (1,0) [-8|7] "" Planner',
         "AliveCounter"),
        # A frame renumbered: the codec would not find it.
        (" 384 ", " 512 ", "lacks frame 0x180"),
        # Signals renamed: the codec maps fields to signals by name.
        ("SG_ JerkReq", "SG_ Jerk", "JerkReq"),
        (" SG_ AliveCounter :", " SG_ Counter :", "AliveCounter"),
        # Motorola byte order for a signal.
        ("SteerRateReq : 32|16@1-", "SteerRateReq : 39|16@0-", "Intel"),
    ],
)
def test_check_layout_refuses_an_edited_dbc(old, new, complaint):
    assert old in DBC_TEXT
    db = cantools.database.load_string(DBC_TEXT.replace(old, new), database_format="dbc")
    with pytest.raises(ValueError, match=complaint):
        check_layout(db)


def test_frame_ids_have_distinct_low_bytes():
    # The CRC covers only the id's low byte; two ids sharing it could not be
    # told apart by the CRC.
    assert len({frame_id & 0xFF for frame_id in FRAMES}) == len(FRAMES)


# --- codec ---------------------------------------------------------------------


@pytest.mark.parametrize("frame_id", FRAMES)
def test_round_trip(frame_id):
    _, kwargs, frame_type, signals = FRAMES[frame_id]
    msg = encode(FrameEncoder(), frame_id)
    assert msg.arbitration_id == frame_id and not msg.is_extended_id and len(msg.data) == 8
    decoded = decode_frame(msg)
    assert type(decoded) is frame_type and decoded.counter == 0
    # Read the wire bytes with cantools alone as well: the values must sit in
    # the DBC signals they are documented in.
    message = load_database().get_message_by_frame_id(frame_id)
    on_wire = message.decode(msg.data, decode_choices=False)
    for name, value in kwargs.items():
        got = getattr(decoded, name)
        if name in ("mode", "ready"):
            assert got == value and type(got) is type(value)
            assert on_wire[signals[name]] == int(value)
        else:
            # Quantisation to the DBC resolution is the only change.
            half_step = message.get_signal_by_name(signals[name]).scale / 2
            assert abs(got - value) <= half_step and abs(on_wire[signals[name]] - value) <= half_step, name
    # The checker accepts what the encoder produces.
    assert FrameChecker().check(msg).frame == decoded


@pytest.mark.parametrize("frame_id", FRAMES)
def test_every_single_bit_flip_is_a_crc_error(frame_id):
    good = encode(FrameEncoder(), frame_id)
    for bit in range(64):
        data = bytearray(good.data)
        data[bit // 8] ^= 1 << (bit % 8)
        bad = can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False)
        with pytest.raises(FrameRejected) as rejected:
            decode_frame(bad)
        assert rejected.value.reason is RejectReason.CRC_ERROR, bit
        # A fresh checker each time: the counter must not be what rejects it.
        assert FrameChecker().check(bad).reason is RejectReason.CRC_ERROR


def test_payload_under_another_id_fails_the_crc():
    # The id's low byte is covered, so a steering payload arriving as an
    # acceleration command (same layout of bytes) is not taken for one.
    steering = encode(FrameEncoder(), STEERING_CMD_ID)
    moved = can.Message(arbitration_id=ACCEL_CMD_ID, data=steering.data, is_extended_id=False)
    assert FrameChecker().check(moved).reason is RejectReason.CRC_ERROR


def test_repeated_counter_is_rejected():
    checker = FrameChecker()
    msg = encode(FrameEncoder(), STEERING_CMD_ID)
    assert checker.check(msg)
    second = checker.check(msg)
    assert not second and second.reason is RejectReason.REPEATED_COUNTER and second.frame is None
    assert checker.rejections[RejectReason.REPEATED_COUNTER] == 1 and checker.accepted == 1


def test_counter_wraps_from_15_to_0_and_is_accepted():
    encoder, checker = FrameEncoder(), FrameChecker()
    counters = []
    for _ in range(18):
        result = checker.check(encode(encoder, ACCEL_CMD_ID))
        assert result.ok, result.detail
        counters.append(result.frame.counter)
    assert counters == list(range(16)) + [0, 1]
    assert checker.missed_frames == 0 and checker.accepted == 18


def test_counters_are_independent_per_frame_id():
    encoder, checker = FrameEncoder(), FrameChecker()
    # Steering and acceleration both start at counter 0: not a repeat, other id.
    assert checker.check(encode(encoder, STEERING_CMD_ID))
    assert checker.check(encode(encoder, ACCEL_CMD_ID))
    assert checker.check(encode(encoder, STEERING_CMD_ID)).frame.counter == 1


def test_lost_frames_are_accepted_and_counted():
    encoder, checker = FrameEncoder(), FrameChecker()
    assert checker.check(encode(encoder, VEHICLE_STATUS_ID))
    for _ in range(3):
        encode(encoder, VEHICLE_STATUS_ID)  # lost on the way
    result = checker.check(encode(encoder, VEHICLE_STATUS_ID))
    assert result.ok and result.frame.counter == 4 and checker.missed_frames == 3


def test_rejections_are_counted_by_reason():
    encoder = FrameEncoder()
    checker = FrameChecker(accept_ids=COMMAND_IDS)  # the vehicle side
    steering = encode(encoder, STEERING_CMD_ID)
    corrupted = bytearray(steering.data)
    corrupted[3] ^= 0x10
    out_of_range = bytearray(encode(encoder, STEERING_CMD_ID).data)
    out_of_range[2:4] = (1500).to_bytes(2, "little", signed=True)  # 1.5 rad > 1 rad
    frames = [
        steering,  # accepted
        steering,  # repeated counter
        can.Message(arbitration_id=STEERING_CMD_ID, data=bytes(corrupted), is_extended_id=False),  # crc
        # crc: the id is covered, so the steering payload fails as 0x101
        can.Message(arbitration_id=ACCEL_CMD_ID, data=bytes(steering.data), is_extended_id=False),
        can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False),  # unknown id
        encode(encoder, VEHICLE_STATUS_ID),  # known frame, but not one the vehicle receives
        # unknown id: an extended 0x100 is not the standard 0x100
        can.Message(arbitration_id=STEERING_CMD_ID, data=bytes(steering.data), is_extended_id=True),
        can.Message(arbitration_id=ACCEL_CMD_ID, data=bytes(7), is_extended_id=False),  # malformed
        with_valid_crc(STEERING_CMD_ID, bytes(out_of_range)),  # out of range
        encode(encoder, ACCEL_CMD_ID),  # accepted
    ]
    results = [checker.check(frame) for frame in frames]
    assert checker.accepted == 2 and [bool(r) for r in results].count(True) == 2
    assert checker.rejections == {
        RejectReason.UNKNOWN_ID: 3,
        RejectReason.MALFORMED: 1,
        RejectReason.CRC_ERROR: 2,
        RejectReason.REPEATED_COUNTER: 1,
        RejectReason.OUT_OF_RANGE: 1,
    }
    assert "1500" in results[8].detail  # the detail names the offending raw value


def test_checker_refuses_ids_not_in_the_dbc():
    with pytest.raises(ValueError, match="0x123"):
        FrameChecker(accept_ids={STEERING_CMD_ID, 0x123})


@pytest.mark.parametrize("frame_id, name", PHYSICAL_ARGS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_raises_and_does_not_consume_a_counter(frame_id, name, bad):
    encoder = FrameEncoder()
    with pytest.raises(ValueError, match=name):
        encode(encoder, frame_id, **{name: bad})
    assert decode_frame(encode(encoder, frame_id)).counter == 0


@pytest.mark.parametrize(
    "frame_id, name, requested, expected, signal",
    [
        # 40 rad would wrap to a negative int16 (40000 > 32767) if not clamped.
        (STEERING_CMD_ID, "steering_angle", 40.0, 1.0, "VI_SteeringCmd.SteerAngleReq"),
        (STEERING_CMD_ID, "steering_angle", -0.9999, -1.0, None),  # in range: rounded, not clamped
        (STEERING_CMD_ID, "steering_rate", -3.0, -2.0, "VI_SteeringCmd.SteerRateReq"),
        (ACCEL_CMD_ID, "acceleration", -12.5, -10.0, "VI_AccelCmd.AccelReq"),
        (ACCEL_CMD_ID, "acceleration", 400.0, 5.0, "VI_AccelCmd.AccelReq"),
        (ACCEL_CMD_ID, "jerk", 1e9, 50.0, "VI_AccelCmd.JerkReq"),
        (VEHICLE_STATUS_ID, "speed", -400.0, -50.0, "VI_VehicleStatus.Speed"),
    ],
)
def test_out_of_range_input_is_clamped_and_reported(frame_id, name, requested, expected, signal):
    encoder = FrameEncoder()
    decoded = decode_frame(encode(encoder, frame_id, **{name: requested}))
    assert getattr(decoded, name) == pytest.approx(expected, abs=1e-9)
    if signal is None:
        assert encoder.last_clamped == () and not encoder.clamp_counts
    else:
        assert encoder.last_clamped == (signal,) and encoder.clamp_counts == {signal: 1}
        # The report is per call: an in-range frame clears last_clamped, the count stays.
        encode(encoder, frame_id)
        assert encoder.last_clamped == () and encoder.clamp_counts == {signal: 1}


@pytest.mark.parametrize("frame_id", FRAMES)
@pytest.mark.parametrize("mode", [3, 7, -1, 1.5, math.nan, "ACTIVE"])
def test_invalid_mode_raises(frame_id, mode):
    with pytest.raises(ValueError, match="mode"):
        encode(FrameEncoder(), frame_id, mode=mode)


@pytest.mark.parametrize("ready", [2, math.nan, "yes", None])
def test_invalid_ready_flag_raises(ready):
    with pytest.raises(ValueError, match="ready"):
        encode(FrameEncoder(), VEHICLE_STATUS_ID, ready=ready)


def test_out_of_range_on_the_wire_is_rejected_not_clamped():
    data = bytearray(8)
    data[6] = 3  # Mode 3 is not in the value table
    with pytest.raises(FrameRejected) as rejected:
        decode_frame(with_valid_crc(ACCEL_CMD_ID, bytes(data)))
    assert rejected.value.reason is RejectReason.OUT_OF_RANGE and "Mode" in rejected.value.detail
    assert isinstance(rejected.value, ValueError)


# --- transport: virtual ----------------------------------------------------------


def test_virtual_bus_carries_a_frame_between_two_bus_objects():
    channel = f"test-{uuid.uuid4()}"
    other_channel = f"test-{uuid.uuid4()}"
    sender, receiver, bystander = (open_bus("virtual", c) for c in (channel, channel, other_channel))
    try:
        msg = FrameEncoder().steering(0.3, 0.0, VehicleMode.ACTIVE)
        assert send_frame(sender, msg)
        received = receive_frame(receiver, timeout=1.0)
        assert received and FrameChecker(COMMAND_IDS).check(received.message).frame.steering_angle == 0.3
        assert not receive_frame(bystander, timeout=0.05)  # another channel hears nothing
        assert not receive_frame(sender, timeout=0.05)  # no echo of its own frame
    finally:
        for bus in (sender, receiver, bystander):
            bus.shutdown()


def test_receive_ids_filter_frames():
    channel = f"test-{uuid.uuid4()}"
    sender, planner = open_bus("virtual", channel), open_bus("virtual", channel, receive_ids=STATUS_IDS)
    try:
        encoder = FrameEncoder()
        assert send_frame(sender, encoder.steering(0.1, 0.0, VehicleMode.ACTIVE))
        assert send_frame(sender, encoder.vehicle_status(1.0, 0.0, 0.0, VehicleMode.ACTIVE, True))
        first = receive_frame(planner, timeout=1.0)
        assert first and first.message.arbitration_id == VEHICLE_STATUS_ID
        assert not receive_frame(planner, timeout=0.05)
    finally:
        sender.shutdown()
        planner.shutdown()


def test_bus_errors_become_results():
    bus = open_bus("virtual", f"test-{uuid.uuid4()}")
    bus.shutdown()  # python-can raises CanOperationError on a closed bus
    sent = send_frame(bus, FrameEncoder().steering(0.0, 0.0, VehicleMode.OFF))
    assert not sent and sent.ok is False and "CanOperationError" in sent.reason
    received = receive_frame(bus, timeout=0.01)
    assert not received and received.message is None and "CanOperationError" in received.error


@pytest.mark.parametrize(
    "kwargs, complaint",
    [
        (dict(interface="udp"), "not supported"),
        (dict(interface="socketcand", channel="127.0.0.1"), "not supported"),
        (dict(interface="udp_multicast", hop_limit=1), "allow_network"),
        (dict(interface="udp_multicast", hop_limit=-1), "hop_limit"),
        (dict(interface="udp_multicast", hop_limit=True), "hop_limit"),
        (dict(interface="udp_multicast", channel="127.0.0.1"), "not a multicast"),
        (dict(interface="udp_multicast", channel="fd00::2"), "not a multicast"),
        (dict(interface="udp_multicast", channel="localhost"), "literal"),
        (dict(interface="udp_multicast", port=70000), "port"),
        (dict(interface="virtual", hop_limit=1, allow_network=True), "udp_multicast only"),
        (dict(interface="virtual", port=43001), "udp_multicast only"),
        (dict(interface="socketcan"), "channel"),
        (dict(interface="virtual", receive_ids=STATUS_IDS, can_filters=[]), "not both"),
    ],
)
def test_open_bus_refuses(kwargs, complaint):
    with pytest.raises(ValueError, match=complaint):
        open_bus(**kwargs)


def test_ros_domain_id_and_port():
    assert ros_domain_id({}) == 0 and ros_domain_id({"ROS_DOMAIN_ID": " "}) == 0
    assert ros_domain_id({"ROS_DOMAIN_ID": "42"}) == 42
    for bad in ("abc", "-1", "233"):
        with pytest.raises(ValueError, match="ROS_DOMAIN_ID"):
            ros_domain_id({"ROS_DOMAIN_ID": bad})
    assert udp_multicast_port(7) == UDP_MULTICAST_BASE_PORT + 7
    with pytest.raises(ValueError):
        udp_multicast_port(233)


# --- transport: udp_multicast ------------------------------------------------------


@pytest.fixture
def udp_domain():
    """The session's ROS domain id: claimed for this run alone (tests/conftest.py), so its UDP port is too."""
    return int(os.environ["ROS_DOMAIN_ID"])


def open_udp_or_skip(**kwargs) -> can.BusABC:
    try:
        return open_bus("udp_multicast", **kwargs)
    except can.CanInitializationError as error:
        pytest.skip(f"IP multicast unavailable on this machine: {error!r} ({error.__cause__!r})")


@pytest.mark.parametrize("group, level, option", [
    (None, socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS),
    ("239.74.163.2", socket.IPPROTO_IP, socket.IP_MULTICAST_TTL),
])
def test_udp_multicast_socket_has_hop_limit_zero(udp_domain, group, level, option):
    bus = open_udp_or_skip(channel=group)
    try:
        # The safety property lives in the socket option; python-can exposes
        # the socket only through its private attributes.
        sock = bus._multicast._socket
        assert sock.getsockopt(level, option) == 0
        assert sock.getsockname()[1] == UDP_MULTICAST_BASE_PORT + udp_domain
    finally:
        bus.shutdown()


def test_udp_multicast_echoes_own_frames_unless_filtered(udp_domain):
    plain, filtered = open_udp_or_skip(), open_udp_or_skip(receive_ids=STATUS_IDS)
    try:
        msg = FrameEncoder().steering(0.2, 0.0, VehicleMode.ACTIVE)
        sent = send_frame(plain, msg)
        if not sent:
            pytest.skip(f"IP multicast send unavailable on this machine: {sent.reason}")
        echo = receive_frame(plain, timeout=1.0)
        assert echo and echo.message.arbitration_id == STEERING_CMD_ID
        assert send_frame(filtered, msg)
        assert not receive_frame(filtered, timeout=0.2)
    finally:
        plain.shutdown()
        filtered.shutdown()


def test_udp_multicast_stray_datagram_is_an_error_result(udp_domain):
    bus = open_udp_or_skip()
    stray = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    try:
        stray.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, 0)  # stays on this host
        stray.sendto(b"not msgpack", (can.interfaces.udp_multicast.UdpMulticastBus.DEFAULT_GROUP_IPv6,
                                      udp_multicast_port()))
        received = receive_frame(bus, timeout=1.0)
        assert received.message is None and "could not unpack" in received.error
    finally:
        stray.close()
        bus.shutdown()


CHILD = textwrap.dedent(
    """
    import json, sys, time
    from planning_common.vehicle_interface import *

    bus = open_bus("udp_multicast", receive_ids=COMMAND_IDS)
    checker, encoder = FrameChecker(COMMAND_IDS), FrameEncoder()
    print("READY", flush=True)
    deadline = time.monotonic() + 5.0
    command = None
    while command is None and time.monotonic() < deadline:
        received = receive_frame(bus, timeout=0.1)
        if received:
            result = checker.check(received.message)
            if result and isinstance(result.frame, SteeringCommand):
                command = result.frame
    if command is not None:
        # Echo the commanded angle as the measured one, so the parent sees
        # that the frame was decoded, not just that something arrived.
        for _ in range(3):
            send_frame(bus, encoder.vehicle_status(7.5, command.steering_angle, 0.0, command.mode, True))
            time.sleep(0.05)
    print(json.dumps({"port": udp_multicast_port(), "got": command is not None,
                      "rejections": {k.value: v for k, v in checker.rejections.items()}}), flush=True)
    bus.shutdown()
    sys.exit(0 if command is not None else 1)
    """
)


def test_udp_multicast_between_two_processes(udp_domain):
    parent = open_udp_or_skip(receive_ids=STATUS_IDS)
    env = dict(os.environ, ROS_DOMAIN_ID=str(udp_domain))
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO_ROOT), env.get("PYTHONPATH")]))
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout.readline().strip() == "READY", child.communicate(timeout=10)
        encoder, checker = FrameEncoder(), FrameChecker(STATUS_IDS)
        status = None
        deadline = time.monotonic() + 5.0
        # UDP may drop a datagram: keep commanding until the status comes back.
        while status is None and time.monotonic() < deadline:
            assert send_frame(parent, encoder.steering(-0.25, 0.0, VehicleMode.ACTIVE))
            received = receive_frame(parent, timeout=0.05)
            if received:
                result = checker.check(received.message)
                status = result.frame if result else None
        out, err = child.communicate(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        parent.shutdown()
    assert child.returncode == 0, err
    report = json.loads(out.strip().splitlines()[-1])
    assert report["port"] == UDP_MULTICAST_BASE_PORT + udp_domain
    assert set(report["rejections"].values()) == {0}
    assert isinstance(status, VehicleStatus)
    assert status.steering_angle == -0.25 and status.speed == 7.5 and status.mode is VehicleMode.ACTIVE
