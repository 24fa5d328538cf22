"""Encoding, decoding and receive-side checking of the vehicle-interface frames.

The frames are defined in ``vehicle.dbc`` next to this module (classic CAN,
11-bit ids, 8 bytes, Intel byte order):

======  ===================  =======  ===========================================
id      name                 sender   payload (byte: signal)
======  ===================  =======  ===========================================
0x100   VI_SteeringCmd       planner  2-3 SteerAngleReq, 4-5 SteerRateReq, 6 Mode
0x101   VI_AccelCmd          planner  2-3 AccelReq, 4-5 JerkReq, 6 Mode
0x180   VI_VehicleStatus     vehicle  1.4-1.6 Mode, 1.7 Ready, 2-3 Speed,
                                      4-5 SteerAngle, 6-7 Accel
======  ===================  =======  ===========================================

Protection, the same in every frame:

* byte 0 is a CRC-8/SAE-J1850 (:mod:`.crc`) computed over the byte sequence
  ``[frame_id & 0xFF, data[1], data[2], ..., data[7]]``: the low byte of the
  frame id, then every data byte except the CRC byte itself, in transmission
  order. Including the id means a payload that arrives under the wrong id fails
  the check; the ids' low bytes (0x00, 0x01, 0x80) are distinct for that.
* bits 0..3 of byte 1 are an alive counter, incremented by the sender per frame
  of that id and wrapping 15 -> 0. A receiver rejects a frame that repeats the
  previous counter of its id (a frozen or replaying sender). Gaps are accepted
  (frames get lost) and only counted.

Mode is carried in each control frame and applies to the actuator that frame
commands (steering, or drive and brake), so each frame can be acted on alone.

Out-of-range policy. The encoder *clamps* a finite value outside the DBC
``[min, max]`` of its signal to that range and reports it in
:attr:`FrameEncoder.clamp_counts` and :attr:`FrameEncoder.last_clamped`:
dropping a saturated actuator command would turn a saturation into a command
timeout on the vehicle side, which is worse. Values are never wrapped.
A non-finite value (NaN, +-inf) or an invalid mode raises ``ValueError``: those
are bugs upstream, not saturation. The decoder never clamps: a frame with a
good CRC but a value outside the DBC range is rejected as ``OUT_OF_RANGE``.
"""

from __future__ import annotations

import collections
import enum
import functools
import math
from dataclasses import dataclass
from importlib import resources
from typing import Iterable, Union

import can
import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from .crc import crc8_sae_j1850

STEERING_CMD_ID = 0x100
ACCEL_CMD_ID = 0x101
VEHICLE_STATUS_ID = 0x180

#: Ids the planner sends and the vehicle (or simulator) receives.
COMMAND_IDS: frozenset[int] = frozenset({STEERING_CMD_ID, ACCEL_CMD_ID})
#: Ids the vehicle (or simulator) sends and the planner receives.
STATUS_IDS: frozenset[int] = frozenset({VEHICLE_STATUS_ID})

CRC_SIGNAL = "CRC"
COUNTER_SIGNAL = "AliveCounter"
COUNTER_MODULO = 16
FRAME_LENGTH = 8


class VehicleMode(enum.IntEnum):
    """Values of the ``Mode`` signals (DBC value table)."""

    OFF = 0
    ACTIVE = 1
    CONTROLLED_STOP = 2


class RejectReason(str, enum.Enum):
    """Why a received frame was not accepted."""

    UNKNOWN_ID = "unknown_id"  # not a frame of this interface, or not one this receiver expects
    MALFORMED = "malformed"  # wrong length, remote, error or CAN FD frame
    CRC_ERROR = "crc_error"
    REPEATED_COUNTER = "repeated_counter"
    OUT_OF_RANGE = "out_of_range"  # good CRC, but a value outside the DBC range


class FrameRejected(ValueError):
    """Raised by :func:`decode_frame`; ``reason`` says why, ``detail`` says what."""

    def __init__(self, reason: RejectReason, detail: str) -> None:
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class SteeringCommand:
    steering_angle: float  # rad, road wheel, positive to the left
    steering_rate: float  # rad/s
    mode: VehicleMode
    counter: int


@dataclass(frozen=True)
class AccelerationCommand:
    acceleration: float  # m/s^2, positive forward
    jerk: float  # m/s^3
    mode: VehicleMode
    counter: int


@dataclass(frozen=True)
class VehicleStatus:
    speed: float  # m/s, negative when reversing
    steering_angle: float  # rad, road wheel, positive to the left
    acceleration: float  # m/s^2
    mode: VehicleMode
    ready: bool
    counter: int


Frame = Union[SteeringCommand, AccelerationCommand, VehicleStatus]


class _Kind(enum.Enum):
    PHYSICAL = "physical"  # finite float, clamped to the DBC range on encode
    MODE = "mode"  # VehicleMode
    FLAG = "flag"  # bool


@dataclass(frozen=True)
class _FrameSpec:
    frame_type: type
    # dataclass field -> (DBC signal name, kind); every signal except CRC and counter
    fields: dict[str, tuple[str, _Kind]]


_SPECS: dict[int, _FrameSpec] = {
    STEERING_CMD_ID: _FrameSpec(
        SteeringCommand,
        {
            "steering_angle": ("SteerAngleReq", _Kind.PHYSICAL),
            "steering_rate": ("SteerRateReq", _Kind.PHYSICAL),
            "mode": ("Mode", _Kind.MODE),
        },
    ),
    ACCEL_CMD_ID: _FrameSpec(
        AccelerationCommand,
        {
            "acceleration": ("AccelReq", _Kind.PHYSICAL),
            "jerk": ("JerkReq", _Kind.PHYSICAL),
            "mode": ("Mode", _Kind.MODE),
        },
    ),
    VEHICLE_STATUS_ID: _FrameSpec(
        VehicleStatus,
        {
            "speed": ("Speed", _Kind.PHYSICAL),
            "steering_angle": ("SteerAngle", _Kind.PHYSICAL),
            "acceleration": ("Accel", _Kind.PHYSICAL),
            "mode": ("Mode", _Kind.MODE),
            "ready": ("Ready", _Kind.FLAG),
        },
    ),
}


def check_layout(db: Database) -> None:
    """Raise ``ValueError`` unless ``db`` has the frames and protection layout this codec assumes.

    The codec writes the CRC into byte 0 and reads the counter from byte 1
    directly, and maps signals by name; an edited DBC that moved them would
    otherwise produce frames that no receiver accepts.
    """
    for frame_id, spec in _SPECS.items():
        try:
            message = db.get_message_by_frame_id(frame_id)
        except KeyError:
            raise ValueError(f"DBC lacks frame 0x{frame_id:03X}") from None
        where = f"frame 0x{frame_id:03X} ({message.name})"
        if message.is_extended_frame or message.length != FRAME_LENGTH or message.is_fd:
            raise ValueError(f"{where}: must be a classic 8-byte frame with an 11-bit id")
        expected = {name for name, _ in spec.fields.values()} | {CRC_SIGNAL, COUNTER_SIGNAL}
        actual = {signal.name for signal in message.signals}
        if actual != expected:
            raise ValueError(f"{where}: signals {sorted(actual)} != {sorted(expected)}")
        crc = message.get_signal_by_name(CRC_SIGNAL)
        counter = message.get_signal_by_name(COUNTER_SIGNAL)
        if (crc.start, crc.length, crc.is_signed) != (0, 8, False):
            raise ValueError(f"{where}: {CRC_SIGNAL} must be unsigned bits 0..7 (byte 0)")
        if (counter.start, counter.length, counter.is_signed) != (8, 4, False):
            raise ValueError(f"{where}: {COUNTER_SIGNAL} must be unsigned bits 8..11")
        for signal in message.signals:
            if signal.byte_order != "little_endian":
                raise ValueError(f"{where}: {signal.name} must be Intel (little endian)")
            if signal.minimum is None or signal.maximum is None:
                raise ValueError(f"{where}: {signal.name} needs a [min|max] range")


@functools.cache
def load_database() -> Database:
    """The interface DBC, parsed once and checked with :func:`check_layout`."""
    text = resources.files(__package__).joinpath("vehicle.dbc").read_text(encoding="utf-8")
    db = cantools.database.load_string(text, database_format="dbc", strict=True)
    check_layout(db)
    return db


def frame_crc(frame_id: int, data: bytes | bytearray) -> int:
    """CRC byte of a frame: CRC-8/SAE-J1850 over the id's low byte and ``data[1:8]``."""
    if len(data) != FRAME_LENGTH:
        raise ValueError(f"frame data must be {FRAME_LENGTH} bytes, got {len(data)}")
    return crc8_sae_j1850(bytes((frame_id & 0xFF,)) + bytes(data[1:]))


def _raw_limits(signal) -> tuple[int, int]:
    # Range check in the raw (integer) domain, so float rounding of scale
    # cannot make a value exactly at the limit look out of range.
    return round(signal.scaled_to_raw(signal.minimum)), round(signal.scaled_to_raw(signal.maximum))


class FrameEncoder:
    """Builds protected frames from plain values, one alive counter per frame id.

    The first frame of each id carries counter 0. A call that raises does not
    consume a counter value.
    """

    def __init__(self) -> None:
        self._db = load_database()
        self._counters: dict[int, int] = {}
        #: How often each signal (``"<frame name>.<signal>"``) was clamped.
        self.clamp_counts: collections.Counter[str] = collections.Counter()
        #: Signals clamped by the most recent successful encode; empty if none.
        self.last_clamped: tuple[str, ...] = ()

    def steering(self, steering_angle: float, steering_rate: float, mode: VehicleMode | int) -> can.Message:
        """``VI_SteeringCmd``: road-wheel angle (rad) and rate (rad/s) request."""
        return self._encode(
            STEERING_CMD_ID, steering_angle=steering_angle, steering_rate=steering_rate, mode=mode
        )

    def acceleration(self, acceleration: float, jerk: float, mode: VehicleMode | int) -> can.Message:
        """``VI_AccelCmd``: longitudinal acceleration (m/s^2) and jerk (m/s^3) request."""
        return self._encode(ACCEL_CMD_ID, acceleration=acceleration, jerk=jerk, mode=mode)

    def vehicle_status(
        self,
        speed: float,
        steering_angle: float,
        acceleration: float,
        mode: VehicleMode | int,
        ready: bool,
    ) -> can.Message:
        """``VI_VehicleStatus``: the measured state, sent by the vehicle or simulator."""
        return self._encode(
            VEHICLE_STATUS_ID,
            speed=speed,
            steering_angle=steering_angle,
            acceleration=acceleration,
            mode=mode,
            ready=ready,
        )

    def _encode(self, frame_id: int, **values: object) -> can.Message:
        message: DbcMessage = self._db.get_message_by_frame_id(frame_id)
        signals: dict[str, int | float] = {}
        clamped: list[str] = []
        for field, (signal_name, kind) in _SPECS[frame_id].fields.items():
            value = values[field]
            if kind is _Kind.MODE:
                try:
                    signals[signal_name] = int(VehicleMode(value))
                except ValueError:
                    raise ValueError(f"{field}: {value!r} is not a VehicleMode") from None
            elif kind is _Kind.FLAG:
                if value not in (True, False):
                    raise ValueError(f"{field}: {value!r} is not a bool")
                signals[signal_name] = int(bool(value))
            else:
                number = float(value)  # type: ignore[arg-type]
                if not math.isfinite(number):
                    raise ValueError(f"{field}: {number} is not finite")
                signal = message.get_signal_by_name(signal_name)
                limited = min(max(number, float(signal.minimum)), float(signal.maximum))
                if limited != number:
                    clamped.append(f"{message.name}.{signal_name}")
                signals[signal_name] = limited
        counter = (self._counters.get(frame_id, -1) + 1) % COUNTER_MODULO
        signals[COUNTER_SIGNAL] = counter
        signals[CRC_SIGNAL] = 0
        # strict=True: cantools raises rather than wraps if a value still
        # escaped the range (it cannot after the clamp; this is the backstop).
        data = bytearray(message.encode(signals, scaling=True, padding=False, strict=True))
        data[0] = frame_crc(frame_id, data)
        # Commit state only once nothing can raise any more.
        self._counters[frame_id] = counter
        self.clamp_counts.update(clamped)
        self.last_clamped = tuple(clamped)
        return can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False, is_fd=False)


def _verify(msg: can.Message, accept_ids: frozenset[int]) -> bytes:
    """Structure and CRC checks; returns the data bytes or raises FrameRejected."""
    if msg.is_extended_id or msg.arbitration_id not in accept_ids:
        kind = "extended" if msg.is_extended_id else "standard"
        raise FrameRejected(RejectReason.UNKNOWN_ID, f"{kind} id 0x{msg.arbitration_id:X}")
    if msg.is_remote_frame or msg.is_error_frame or msg.is_fd or len(msg.data) != FRAME_LENGTH:
        raise FrameRejected(
            RejectReason.MALFORMED,
            f"0x{msg.arbitration_id:03X}: remote={msg.is_remote_frame} error={msg.is_error_frame} "
            f"fd={msg.is_fd} length={len(msg.data)}",
        )
    data = bytes(msg.data)
    expected = frame_crc(msg.arbitration_id, data)
    if data[0] != expected:
        raise FrameRejected(
            RejectReason.CRC_ERROR,
            f"0x{msg.arbitration_id:03X}: CRC 0x{data[0]:02X}, computed 0x{expected:02X}",
        )
    return data


def _to_frame(db: Database, frame_id: int, data: bytes) -> Frame:
    """Range-check and convert verified data; raises FrameRejected(OUT_OF_RANGE)."""
    message: DbcMessage = db.get_message_by_frame_id(frame_id)
    raw = message.decode(data, decode_choices=False, scaling=False)
    values: dict[str, object] = {"counter": int(raw[COUNTER_SIGNAL])}
    for field, (signal_name, kind) in _SPECS[frame_id].fields.items():
        signal = message.get_signal_by_name(signal_name)
        low, high = _raw_limits(signal)
        raw_value = int(raw[signal_name])
        if not low <= raw_value <= high:
            raise FrameRejected(
                RejectReason.OUT_OF_RANGE,
                f"0x{frame_id:03X} {signal_name}: raw {raw_value} outside [{low}, {high}]",
            )
        if kind is _Kind.MODE:
            values[field] = VehicleMode(raw_value)
        elif kind is _Kind.FLAG:
            values[field] = bool(raw_value)
        else:
            values[field] = float(signal.raw_to_scaled(raw_value, decode_choices=False))
    return _SPECS[frame_id].frame_type(**values)


def decode_frame(msg: can.Message) -> Frame:
    """Decode one frame of this interface without counter tracking.

    Checks id, structure, CRC and value ranges; raises :class:`FrameRejected`
    (a ``ValueError``) with the reason. Use :class:`FrameChecker` on a receive
    path: it also rejects repeated counters and counts rejections.
    """
    data = _verify(msg, frozenset(_SPECS))
    return _to_frame(load_database(), msg.arbitration_id, data)


@dataclass(frozen=True)
class CheckResult:
    """Outcome of :meth:`FrameChecker.check`; truthy exactly when accepted."""

    frame: Frame | None
    reason: RejectReason | None = None
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.reason is None

    def __bool__(self) -> bool:
        # A dataclass is always truthy by default; `if checker.check(msg):`
        # must not accept a rejected frame.
        return self.ok


class FrameChecker:
    """Receive-side gate: CRC, alive counter per frame id, value ranges, counts.

    ``accept_ids`` restricts which ids this receiver takes (e.g.
    :data:`STATUS_IDS` on the planner side, :data:`COMMAND_IDS` on the vehicle
    side); others count as ``unknown_id``. Default: every frame of the DBC.

    The last counter of an id is updated by every frame whose CRC is good,
    including one then rejected as out of range, so the next frame is compared
    with what the sender really sent last. A frame with a bad CRC does not
    touch it: its counter bits cannot be trusted.
    """

    def __init__(self, accept_ids: Iterable[int] | None = None) -> None:
        self._db = load_database()
        ids = frozenset(_SPECS) if accept_ids is None else frozenset(accept_ids)
        unknown = ids - frozenset(_SPECS)
        if unknown:
            raise ValueError(f"not frames of this interface: {sorted(hex(i) for i in unknown)}")
        self._accept_ids = ids
        self._last_counter: dict[int, int] = {}
        #: Rejections so far, by reason; every reason is present from the start.
        self.rejections: dict[RejectReason, int] = {reason: 0 for reason in RejectReason}
        self.accepted = 0
        #: Frames inferred lost from counter gaps (a lower bound: the counter is mod 16).
        self.missed_frames = 0

    def check(self, msg: can.Message) -> CheckResult:
        try:
            data = _verify(msg, self._accept_ids)
            frame_id = msg.arbitration_id
            counter = data[1] & 0x0F
            last = self._last_counter.get(frame_id)
            if last == counter:
                raise FrameRejected(
                    RejectReason.REPEATED_COUNTER, f"0x{frame_id:03X}: counter {counter} repeated"
                )
            self._last_counter[frame_id] = counter
            if last is not None:
                self.missed_frames += (counter - last) % COUNTER_MODULO - 1
            frame = _to_frame(self._db, frame_id, data)
        except FrameRejected as rejected:
            self.rejections[rejected.reason] += 1
            return CheckResult(None, rejected.reason, rejected.detail)
        self.accepted += 1
        return CheckResult(frame)
