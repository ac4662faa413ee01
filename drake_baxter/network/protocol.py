"""The wire protocol between the operator station and the robot (thesis 5.2); ``docs/protocol.md``.

A frame is a 32-byte header, a payload of per-arm entries and a CRC32, all little-endian::

    offset size field
    0      4    magic           b"DBXT"
    4      1    version         1
    5      1    type            1 = command (operator -> robot), 2 = feedback (robot -> operator),
                                3 = camera view (robot -> operator), 4 = head pan (operator -> robot),
                                5 = IR range (robot -> operator), 6 = safety state (robot -> operator)
    6      2    flags           bit 0 right arm present, bit 1 left arm present,
                                bit 2 right gripper command valid, bit 3 left (command frames only)
    8      4    payload_length  bytes of payload: arms x 64 (command), arms x 96 (feedback), arms x 8 (range),
                                arms x 40 + the names' bytes (safety)
    12     4    session         the sender's run id: a new session resets the receiver's sequence filter
    16     8    sequence        the sender's tick count (uint64)
    24     8    stamp           the sender's clock at that tick [s] (float64, finite, >= 0)
    32     n    payload         right arm entry first, then left; float64 each
    32+n   4    crc32           zlib CRC32 of bytes [0, 32 + n)

Command arm entry (8 float64): q_command (7) [rad], gripper [-] (0 open .. 1 closed; 0.0 when its
flag is clear). Feedback arm entry (12 float64): q measured (7) [rad], force_W (3) [N], distance [m]
(signed, <= 0 in contact), contact (0 or 1). Range arm entry (1 float64): the wrist IR sensor's
reading [m], >= 0, +inf with no return, -inf nearer than its minimum. Safety arm entry (5 float64):
held, other_arm (0 or 1: the self-collision avoidance holds the arm, the other arm among what holds
it), min_distance [m] (the smallest checked signed distance, +inf with nothing checked), impact (0 or
1: contact safety stopped the arm), impacts (a whole count >= 0). Those are the only infinities a frame
may carry. After a safety frame's entries, per arm in the same order: what holds it, a count (u8, at
most MAX_HELD_BY) then each name as its length (u8, 1 to MAX_NAME_BYTES) and that many bytes of
printable UTF-8 (the robot's body names).

The console's two kinds (no arm; docs/protocol.md "Camera views and the head pan"): a camera view
(type 3; flag bit 0: the head pan is known) is a 24-byte view header (camera index u8, 3 pad bytes,
width, height u16, head pan [rad] f64, the robot's wall clock at the frame [ms since the epoch] f64)
then one JPEG image, at most MAX_VIEW_PAYLOAD_BYTES in all; a head pan command (type 4, flags 0) is
target [rad] and speed ratio (2 float64); an IR range frame (type 5, the arm bits) carries the range
arm entries, a safety frame (type 6, the arm bits) the safety arm entries.

:func:`decode` is strict: a frame is either returned whole and valid or refused with a
:class:`ProtocolError` whose ``reason`` is one of :data:`REASONS`. :class:`FrameReader` cuts frames out
of a TCP byte stream, resynchronising on the magic after garbage; :class:`SequenceFilter` keeps the
newest frame per stream (duplicates and older frames are dropped and counted).
"""

from __future__ import annotations

import collections
import math
import numbers
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

from drake_baxter.errors import DrakeBaxterError
from drake_baxter.robot.baxter_spec import SIDES
from drake_baxter.validation import finite_real, finite_vector, whole_number

__all__ = [
    "ARM_BITS",
    "CAMERA",
    "COMMAND",
    "FEEDBACK",
    "HEAD",
    "HEADER",
    "MAGIC",
    "MAX_FRAME_BYTES",
    "MAX_HELD_BY",
    "MAX_LINK_FRAME_BYTES",
    "MAX_NAME_BYTES",
    "MAX_PAYLOAD_BYTES",
    "MAX_VIEW_PAYLOAD_BYTES",
    "MAX_V1_FRAME_BYTES",
    "MAX_JOINT_ANGLE_RAD",
    "REASONS",
    "VERSION",
    "VIEW_HEADER",
    "ArmCommand",
    "ArmFeedback",
    "ArmSafety",
    "CameraView",
    "CommandMessage",
    "FeedbackMessage",
    "HeadCommand",
    "RangeMessage",
    "SafetyMessage",
    "FrameReader",
    "GRIPPER_BITS",
    "HEAD_PAN_BIT",
    "ProtocolError",
    "SequenceFilter",
    "decode",
    "encode",
    "frame_length",
]

MAGIC = b"DBXT"
VERSION = 1
COMMAND, FEEDBACK, CAMERA, HEAD, RANGE, SAFETY = 1, 2, 3, 4, 5, 6
HEADER = struct.Struct("<4sBBHIIQd")
_CRC = struct.Struct("<I")
#: Header flag bits of each arm's presence, and of each arm's gripper command (command frames).
ARM_BITS = {"right": 0x1, "left": 0x2}
GRIPPER_BITS = {"right": 0x4, "left": 0x8}
_KNOWN_FLAGS = {COMMAND: 0xF, FEEDBACK: 0x3, CAMERA: 0x1, HEAD: 0x0, RANGE: 0x3, SAFETY: 0x3}
#: A camera view's flag: its head pan is known (a robot without the head's state clears it, pan 0.0).
HEAD_PAN_BIT = 0x1
_ENTRY_FLOATS = {COMMAND: 8, FEEDBACK: 12, RANGE: 1, SAFETY: 5}
#: A safety entry's impact count is at most this (a float64 holds every whole number up to it).
MAX_IMPACTS = 2**53
#: A safety entry names at most this many bodies holding its arm (Baxter has fewer with collision
#: geometry), each 1 to MAX_NAME_BYTES bytes of UTF-8 (its longest body name is 21): both arms' fit
#: MAX_PAYLOAD_BYTES.
MAX_HELD_BY, MAX_NAME_BYTES = 32, 48
#: A payload longer than this is refused before it is waited for: no version of this protocol
#: needs it, so such a length field is garbage (the "absurd length" case) [bytes].
MAX_PAYLOAD_BYTES = 4096
MAX_FRAME_BYTES = HEADER.size + MAX_PAYLOAD_BYTES + _CRC.size
#: A camera view's payload may be longer (a JPEG), up to this: with its header, CRC and seal one
#: view still fits one UDP datagram (65,507 bytes) [bytes].
MAX_VIEW_PAYLOAD_BYTES = 65000
#: The longest frame of any kind [bytes].
MAX_LINK_FRAME_BYTES = HEADER.size + MAX_VIEW_PAYLOAD_BYTES + _CRC.size
#: A camera view's own header: camera index, 3 pad bytes, width, height, head pan [rad], the robot's
#: wall clock at the frame [ms since the epoch].
VIEW_HEADER = struct.Struct("<B3xHHdd")
#: Camera indices (the scenario's cameras, in order) and image sides a view may carry.
MAX_CAMERAS, MAX_IMAGE_SIDE = 16, 4096
_HEAD_FLOATS = 2
#: The longest version-1 frame: a feedback frame with both arms (32 + 192 + 4) [bytes].
MAX_V1_FRAME_BYTES = HEADER.size + 2 * 8 * _ENTRY_FLOATS[FEEDBACK] + _CRC.size
#: Joint angles beyond a full turn either way are a corrupt frame, not a pose: every Baxter joint
#: range lies within +-3.06 rad [rad].
MAX_JOINT_ANGLE_RAD = 2.0 * math.pi
_UINT32, _UINT64 = (1 << 32) - 1, (1 << 64) - 1

#: Why a frame was refused (the keys of every reject counter).
REASONS = (
    "truncated",  # shorter than its header or its declared length
    "bad_magic",  # no magic where a frame must start (counted once per run of garbage)
    "bad_version",  # a version this build does not speak
    "bad_type",  # not a command, feedback, camera view, head pan, range or safety frame
    "bad_flags",  # unknown bits, no arm, or a gripper bit without its arm / on feedback
    "absurd_length",  # payload length above MAX_PAYLOAD_BYTES
    "wrong_length",  # payload length not what type and flags imply, or bytes past the CRC
    "bad_crc",  # checksum mismatch
    "non_finite",  # NaN or infinity in a value or the stamp
    "bad_text",  # a name that is not printable UTF-8
    "out_of_range",  # a finite value outside its domain (joint angle, gripper, contact, stamp)
    "duplicate",  # a sequence number already accepted on this stream
    "out_of_order",  # older than the newest accepted on this stream
    "stale_session",  # from a session that a newer one replaced
    "bad_mac",  # a sealed frame whose tag fails: spoofed, altered, or of another session (session.py)
    "replayed",  # a sealed frame whose counter was seen before or is too old (session.py)
)


class ProtocolError(DrakeBaxterError, ValueError):
    """A frame or message that does not follow the wire protocol; ``reason`` is one of REASONS."""

    def __init__(self, reason: str, message: str):
        super().__init__(f"{reason}: {message}")
        self.reason = reason


@dataclass(frozen=True)
class ArmCommand:
    """One arm's command: joint positions [rad] and, optionally, the gripper (0 open .. 1 closed)."""

    q: np.ndarray
    gripper: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "q", _joint_vector(self.q, "q"))
        if self.gripper is not None:
            gripper = _finite(self.gripper, "gripper")
            if not 0.0 <= gripper <= 1.0:
                raise ProtocolError("out_of_range", f"gripper must be in [0, 1], got {gripper!r}")
            object.__setattr__(self, "gripper", gripper)

    def __eq__(self, other):
        return isinstance(other, ArmCommand) and np.array_equal(self.q, other.q) and self.gripper == other.gripper


@dataclass(frozen=True)
class ArmFeedback:
    """One arm's feedback: measured q [rad], force_W [N], signed distance [m], contact."""

    q: np.ndarray
    force_W: np.ndarray
    distance: float
    contact: bool

    def __post_init__(self):
        object.__setattr__(self, "q", _joint_vector(self.q, "q"))
        object.__setattr__(self, "force_W", _vector(self.force_W, "force_W", 3))
        object.__setattr__(self, "distance", _finite(self.distance, "distance"))
        if isinstance(self.contact, (bool, np.bool_)):
            contact = bool(self.contact)
        else:
            number = _finite(self.contact, "contact")
            if number not in (0.0, 1.0):
                raise ProtocolError("out_of_range", f"contact must be 0 or 1, got {number!r}")
            contact = number == 1.0
        object.__setattr__(self, "contact", contact)

    def __eq__(self, other):
        return (
            isinstance(other, ArmFeedback)
            and np.array_equal(self.q, other.q)
            and np.array_equal(self.force_W, other.force_W)
            and self.distance == other.distance
            and self.contact == other.contact
        )


@dataclass(frozen=True)
class _Message:
    sequence: int
    stamp: float
    arms: dict
    session: int = 0

    def __post_init__(self):
        _check_meta(self)
        if not isinstance(self.arms, dict) or not self.arms or not set(self.arms) <= set(SIDES):
            raise ProtocolError("bad_flags", f"arms must map one or both of {SIDES} to entries, got {self.arms!r}")
        if isinstance(self, RangeMessage):  # a reading per arm, checked and made a float
            object.__setattr__(self, "arms", {side: _range(value, side) for side, value in self.arms.items()})
        entry = {
            CommandMessage: ArmCommand,
            FeedbackMessage: ArmFeedback,
            RangeMessage: float,
            SafetyMessage: ArmSafety,
        }[type(self)]
        for side, value in self.arms.items():
            if not isinstance(value, entry):
                raise ProtocolError("bad_type", f"arms[{side!r}] must be an {entry.__name__}, got {value!r}")
        # Wire order, whatever order the caller built the dict in.
        object.__setattr__(self, "arms", {side: self.arms[side] for side in SIDES if side in self.arms})


@dataclass(frozen=True)
class CommandMessage(_Message):
    """Operator -> robot: per arm the joint command and gripper; the sender's tick and clock."""

    arms: dict[str, ArmCommand] = field(default_factory=dict)


@dataclass(frozen=True)
class FeedbackMessage(_Message):
    """Robot -> operator: per arm measured joints, force, distance, contact; the sender's tick and clock."""

    arms: dict[str, ArmFeedback] = field(default_factory=dict)


@dataclass(frozen=True)
class RangeMessage(_Message):
    """Robot -> operator: per arm the wrist IR sensor's reading [m] (+inf no return, -inf nearer than its
    minimum), for the operator's console (the thesis's IR bar); the robot's tick and clock."""

    arms: dict[str, float] = field(default_factory=dict)


def _range(value, side: str) -> float:
    """An IR reading [m]: >= 0, or +-inf; NaN and negative finite values refused."""
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        raise ProtocolError("bad_type", f"{side} IR range must be a number, got {value!r}")
    value = float(value)
    if math.isnan(value):
        raise ProtocolError("non_finite", f"{side} IR range must not be NaN")
    if math.isfinite(value) and value < 0.0:
        raise ProtocolError("out_of_range", f"{side} IR range must be >= 0 m or +-inf, got {value!r}")
    return value


def _flag(value, name: str) -> bool:
    """A 0-or-1 field (a bool, or the numbers 0 and 1)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    number = _finite(value, name)
    if number not in (0.0, 1.0):
        raise ProtocolError("out_of_range", f"{name} must be 0 or 1, got {number!r}")
    return number == 1.0


@dataclass(frozen=True)
class ArmSafety:
    """One arm's safety state, as the robot's console shows it (docs/safety.md): the self-collision
    avoidance holds the arm (``held``), the other arm among what holds it (``other_arm``), the smallest
    checked signed distance [m] (``min_distance_m``; None with nothing checked), contact safety stopped the
    arm (``impact``), its impacts so far (``impacts``), the names of the bodies that hold it (``held_by``:
    at most MAX_HELD_BY, each printable and 1 to MAX_NAME_BYTES bytes of UTF-8)."""

    held: bool
    other_arm: bool
    min_distance_m: float | None
    impact: bool
    impacts: int
    held_by: tuple = ()

    def __post_init__(self):
        for name in ("held", "other_arm", "impact"):
            object.__setattr__(self, name, _flag(getattr(self, name), name))
        if self.min_distance_m is not None:
            object.__setattr__(self, "min_distance_m", _finite(self.min_distance_m, "min_distance_m"))
        impacts = self.impacts
        if isinstance(impacts, float) and math.isfinite(impacts) and impacts == int(impacts):
            impacts = int(impacts)  # the wire's float64
        elif isinstance(impacts, float) and not math.isfinite(impacts):
            raise ProtocolError("non_finite", f"impacts must be finite, got {impacts!r}")
        object.__setattr__(self, "impacts", _uint(impacts, "impacts", MAX_IMPACTS))
        if isinstance(self.held_by, (str, bytes)) or not isinstance(self.held_by, (tuple, list)):
            raise ProtocolError("bad_type", f"held_by must be a sequence of names, got {self.held_by!r}")
        if len(self.held_by) > MAX_HELD_BY:
            raise ProtocolError("out_of_range", f"held_by names {len(self.held_by)} bodies, at most {MAX_HELD_BY}")
        for name in self.held_by:
            _name_bytes(name)
        object.__setattr__(self, "held_by", tuple(self.held_by))

    def wire(self) -> list[float]:
        """The entry's 5 float64 (+inf for a distance not measured)."""
        distance = math.inf if self.min_distance_m is None else self.min_distance_m
        return [float(self.held), float(self.other_arm), distance, float(self.impact), float(self.impacts)]

    def wire_names(self) -> bytes:
        """``held_by`` as the frame's names block: the count, then each name's length and bytes."""
        return bytes([len(self.held_by)]) + b"".join(
            bytes([len(encoded)]) + encoded for encoded in map(_name_bytes, self.held_by)
        )


def _name_bytes(name) -> bytes:
    """A body name's UTF-8 (refused: not a string, empty, over MAX_NAME_BYTES, not printable)."""
    if not isinstance(name, str):
        raise ProtocolError("bad_type", f"a held_by name must be a string, got {name!r}")
    try:
        encoded = name.encode("utf-8")
    except UnicodeEncodeError:  # a lone surrogate
        encoded = b""
    if not name.isprintable() or (name and not encoded):
        raise ProtocolError("bad_text", f"a held_by name must be printable UTF-8, got {name[:60]!r}")
    if not name or len(encoded) > MAX_NAME_BYTES:
        raise ProtocolError("out_of_range", f"a held_by name must be 1 to {MAX_NAME_BYTES} bytes, got {len(encoded)}")
    return encoded


@dataclass(frozen=True)
class SafetyMessage(_Message):
    """Robot -> operator: per arm Baxter's own safety state (:class:`ArmSafety`), for the operator's
    console; the robot's tick and clock."""

    arms: dict[str, ArmSafety] = field(default_factory=dict)


@dataclass(frozen=True)
class CameraView:
    """Robot -> operator: one camera's frame as JPEG (``jpeg``: starts FF D8, ends FF D9), its
    ``camera`` index, ``width`` x ``height`` [px], the head pan then [rad] (None: not known) and the robot's wall clock
    at the frame [ms since the epoch]; ``stamp`` the robot's simulated time of the frame [s]."""

    sequence: int
    stamp: float
    camera: int
    width: int
    height: int
    head_pan_rad: float | None
    taken_epoch_ms: float
    jpeg: bytes
    session: int = 0
    arms = ()  # no arm: one stream of views per session (protocol.SequenceFilter)

    def __post_init__(self):
        _check_meta(self)
        object.__setattr__(self, "camera", _uint(self.camera, "camera", MAX_CAMERAS - 1))
        for name in ("width", "height"):
            value = _uint(getattr(self, name), name, MAX_IMAGE_SIDE)
            if value == 0:
                raise ProtocolError("out_of_range", f"{name} must be at least 1 px, got 0")
            object.__setattr__(self, name, value)
        if self.head_pan_rad is not None:
            pan = _finite(self.head_pan_rad, "head_pan_rad")
            if abs(pan) > math.pi:
                raise ProtocolError("out_of_range", f"head_pan_rad must be within +-pi, got {pan!r}")
            object.__setattr__(self, "head_pan_rad", pan)
        object.__setattr__(self, "taken_epoch_ms", _finite(self.taken_epoch_ms, "taken_epoch_ms"))
        if not isinstance(self.jpeg, (bytes, bytearray)):
            raise ProtocolError("bad_type", f"jpeg must be bytes, got {type(self.jpeg).__name__}")
        object.__setattr__(self, "jpeg", bytes(self.jpeg))
        _check_jpeg(self.jpeg)


@dataclass(frozen=True)
class HeadCommand:
    """Operator -> robot: the head pan's HeadPanCommand, ``target_rad`` (within +-2 pi; the robot
    clamps it to the joint's limits) and ``speed_ratio`` in [0, 1]."""

    sequence: int
    stamp: float
    target_rad: float
    speed_ratio: float
    session: int = 0
    arms = ()

    def __post_init__(self):
        _check_meta(self)
        _check_head(_finite(self.target_rad, "target_rad"), _finite(self.speed_ratio, "speed_ratio"))
        object.__setattr__(self, "target_rad", float(self.target_rad))
        object.__setattr__(self, "speed_ratio", float(self.speed_ratio))


def _check_meta(message) -> None:
    """Every message's sequence, session and stamp, checked and normalised in place."""
    object.__setattr__(message, "sequence", _uint(message.sequence, "sequence", _UINT64))
    object.__setattr__(message, "session", _uint(message.session, "session", _UINT32))
    stamp = _finite(message.stamp, "stamp")
    if stamp < 0.0:
        raise ProtocolError("out_of_range", f"stamp must be >= 0 s, got {stamp!r}")
    object.__setattr__(message, "stamp", stamp)


def _check_head(target: float, ratio: float) -> None:
    if abs(target) > MAX_JOINT_ANGLE_RAD:
        raise ProtocolError(
            "out_of_range", f"head target must be within +-{MAX_JOINT_ANGLE_RAD:.4f} rad, got {target!r}"
        )
    if not 0.0 <= ratio <= 1.0:
        raise ProtocolError("out_of_range", f"head speed_ratio must be in [0, 1], got {ratio!r}")


def _check_jpeg(jpeg: bytes) -> None:
    if len(jpeg) < 4 or jpeg[:2] != b"\xff\xd8" or jpeg[-2:] != b"\xff\xd9":
        raise ProtocolError("out_of_range", f"a view's image must be one JPEG (FF D8 .. FF D9), got {len(jpeg)} bytes")
    if VIEW_HEADER.size + len(jpeg) > MAX_VIEW_PAYLOAD_BYTES:
        raise ProtocolError(
            "absurd_length", f"a JPEG of {len(jpeg)} bytes exceeds the view's {MAX_VIEW_PAYLOAD_BYTES}-byte payload"
        )


_TYPES = {
    COMMAND: CommandMessage,
    FEEDBACK: FeedbackMessage,
    CAMERA: CameraView,
    HEAD: HeadCommand,
    RANGE: RangeMessage,
    SAFETY: SafetyMessage,
}


class _Invalid(ValueError):
    pass


# The shared validators word the errors; the reason codes come from our own checks, not their text.
def _finite(value, name: str) -> float:
    if isinstance(value, numbers.Real) and not isinstance(value, bool) and not math.isfinite(float(value)):
        raise ProtocolError("non_finite", f"{name} must be finite, got {value!r}")
    try:
        return finite_real(value, name, error=_Invalid)
    except _Invalid as error:
        raise ProtocolError("out_of_range", str(error)) from None


def _vector(value, name: str, size: int) -> np.ndarray:
    try:
        shape = np.shape(value)
        finite = bool(np.all(np.isfinite(np.asarray(value, dtype=float))))
    except (TypeError, ValueError):
        shape, finite = None, True
    if shape is not None and shape != (size,):
        raise ProtocolError("wrong_length", f"{name} must have {size} entries, got shape {shape}")
    if not finite:
        raise ProtocolError("non_finite", f"{name} must be finite, got {np.asarray(value).tolist()}")
    try:
        array = finite_vector(value, name, size, error=_Invalid)
    except _Invalid as error:
        raise ProtocolError("out_of_range", str(error)) from None
    array.setflags(write=False)
    return array


def _joint_vector(value, name: str) -> np.ndarray:
    array = _vector(value, name, 7)
    if np.any(np.abs(array) > MAX_JOINT_ANGLE_RAD):
        raise ProtocolError(
            "out_of_range", f"{name} must be within +-{MAX_JOINT_ANGLE_RAD:.4f} rad, got {array.tolist()}"
        )
    return array


def _uint(value, name: str, maximum: int) -> int:
    try:
        return whole_number(value, name, minimum=0, maximum=maximum, error=_Invalid)
    except _Invalid as error:
        raise ProtocolError("out_of_range", str(error)) from None


def _payload_length(kind: int, flags: int) -> int:
    arms = bin(flags & 0x3).count("1")
    return arms * 8 * _ENTRY_FLOATS[kind]


def _frame(kind: int, flags: int, message, payload: bytes) -> bytes:
    header = HEADER.pack(MAGIC, VERSION, kind, flags, len(payload), message.session, message.sequence, message.stamp)
    body = header + payload
    return body + _CRC.pack(zlib.crc32(body))


def encode(message) -> bytes:
    """The frame of ``message`` (a CommandMessage, FeedbackMessage, CameraView, HeadCommand, RangeMessage or
    SafetyMessage), ready to send."""
    if isinstance(message, CameraView):
        pan = message.head_pan_rad
        view = VIEW_HEADER.pack(
            message.camera, message.width, message.height, 0.0 if pan is None else pan, message.taken_epoch_ms
        )
        return _frame(CAMERA, 0 if pan is None else HEAD_PAN_BIT, message, view + message.jpeg)
    if isinstance(message, HeadCommand):
        return _frame(HEAD, 0, message, struct.pack("<2d", message.target_rad, message.speed_ratio))
    if isinstance(message, RangeMessage):
        flags = sum(ARM_BITS[side] for side in message.arms)
        return _frame(RANGE, flags, message, np.asarray(list(message.arms.values()), dtype="<f8").tobytes())
    if isinstance(message, SafetyMessage):
        flags = sum(ARM_BITS[side] for side in message.arms)
        values = np.asarray([value for arm in message.arms.values() for value in arm.wire()], dtype="<f8").tobytes()
        return _frame(SAFETY, flags, message, values + b"".join(arm.wire_names() for arm in message.arms.values()))
    if isinstance(message, CommandMessage):
        kind = COMMAND
    elif isinstance(message, FeedbackMessage):
        kind = FEEDBACK
    else:
        raise ProtocolError(
            "bad_type",
            "can only encode CommandMessage, FeedbackMessage, CameraView, HeadCommand, RangeMessage or SafetyMessage, "
            f"got {message!r}",
        )
    flags, values = 0, []
    for side, arm in message.arms.items():
        flags |= ARM_BITS[side]
        if kind == COMMAND:
            values.extend(arm.q)
            if arm.gripper is not None:
                flags |= GRIPPER_BITS[side]
            values.append(0.0 if arm.gripper is None else arm.gripper)
        else:
            values.extend(arm.q)
            values.extend(arm.force_W)
            values.extend((arm.distance, 1.0 if arm.contact else 0.0))
    return _frame(kind, flags, message, np.asarray(values, dtype="<f8").tobytes())


def _check_header(header: bytes) -> tuple[int, int, int]:
    """(type, flags, payload length) of a valid header, else ProtocolError; no CRC check yet."""
    magic, version, kind, flags, length, _session, _sequence, _stamp = HEADER.unpack(header)
    if magic != MAGIC:
        raise ProtocolError("bad_magic", f"frame must start with {MAGIC!r}, got {magic!r}")
    if version != VERSION:
        raise ProtocolError("bad_version", f"protocol version {version} is not supported (this is {VERSION})")
    limit = MAX_VIEW_PAYLOAD_BYTES if kind == CAMERA else MAX_PAYLOAD_BYTES
    if length > limit:
        raise ProtocolError("absurd_length", f"payload length {length} exceeds {limit} bytes")
    if kind not in _TYPES:
        raise ProtocolError(
            "bad_type",
            f"frame type must be {COMMAND} (command), {FEEDBACK} (feedback), {CAMERA} (camera view), "
            f"{HEAD} (head pan), {RANGE} (IR range) or {SAFETY} (safety state), got {kind}",
        )
    if kind in (CAMERA, HEAD):
        if flags & ~_KNOWN_FLAGS[kind]:
            raise ProtocolError("bad_flags", f"flags 0x{flags:04x} are not valid for a {_TYPES[kind].__name__}")
        if kind == HEAD and length != 8 * _HEAD_FLOATS:
            raise ProtocolError(
                "wrong_length", f"payload length {length} bytes, a head pan command has {8 * _HEAD_FLOATS}"
            )
        if kind == CAMERA and length < VIEW_HEADER.size + 4:
            raise ProtocolError("wrong_length", f"payload length {length} bytes is too short for a camera view")
        return kind, flags, length
    arms = flags & 0x3
    grippers = (flags >> 2) & 0x3
    if flags & ~_KNOWN_FLAGS[kind] or not arms or grippers & ~arms:
        raise ProtocolError("bad_flags", f"flags 0x{flags:04x} are not valid for a {_TYPES[kind].__name__}")
    expected = _payload_length(kind, flags)
    if kind == SAFETY:  # the entries, then at least each arm's name count
        minimum = expected + bin(arms).count("1")
        if length < minimum:
            raise ProtocolError(
                "wrong_length", f"payload length {length} bytes, a safety frame of these arms has {minimum} or more"
            )
        return kind, flags, length
    if length != expected:
        raise ProtocolError("wrong_length", f"payload length {length} bytes, flags 0x{flags:04x} imply {expected}")
    return kind, flags, length


def frame_length(header: bytes) -> int:
    """Total length of the frame that starts with the valid 32-byte ``header`` [bytes]."""
    return HEADER.size + _check_header(header)[2] + _CRC.size


def decode(frame: bytes) -> CommandMessage | FeedbackMessage:
    """The message in exactly one whole ``frame``; ProtocolError (with a ``reason``) for anything else."""
    frame = bytes(frame)
    if len(frame) < HEADER.size:
        raise ProtocolError("truncated", f"{len(frame)} bytes is shorter than the {HEADER.size}-byte header")
    kind, flags, length = _check_header(frame[: HEADER.size])
    total = HEADER.size + length + _CRC.size
    if len(frame) < total:
        raise ProtocolError("truncated", f"{len(frame)} bytes, the header declares a {total}-byte frame")
    if len(frame) > total:
        raise ProtocolError("wrong_length", f"{len(frame) - total} bytes past the end of a {total}-byte frame")
    (crc,) = _CRC.unpack_from(frame, total - _CRC.size)
    if crc != zlib.crc32(frame[: total - _CRC.size]):
        raise ProtocolError("bad_crc", "checksum does not match header and payload")
    return _parse(kind, flags, frame[: total - _CRC.size])


def _trusted(cls, **fields):
    """An instance built from fields _parse has already checked (decoding runs at 1 kHz per link;
    the constructors' per-field validation would be most of its cost)."""
    instance = object.__new__(cls)
    for name, value in fields.items():
        object.__setattr__(instance, name, value)
    return instance


def _parse_view(body: bytes, flags: int, session: int, sequence: int, stamp: float) -> CameraView:
    camera, width, height, pan, epoch_ms = VIEW_HEADER.unpack_from(body, HEADER.size)
    if not all(math.isfinite(x) for x in (stamp, pan, epoch_ms)):
        raise ProtocolError("non_finite", "the view carries NaN or infinite values")
    if stamp < 0.0 or camera >= MAX_CAMERAS or not (0 < width <= MAX_IMAGE_SIDE and 0 < height <= MAX_IMAGE_SIDE):
        raise ProtocolError("out_of_range", f"a view of camera {camera}, {width} x {height} px at stamp {stamp!r}")
    if abs(pan) > math.pi or (not flags & HEAD_PAN_BIT and pan != 0.0):
        raise ProtocolError("out_of_range", f"head pan {pan!r} rad outside +-pi, or not 0 with its flag clear")
    jpeg = body[HEADER.size + VIEW_HEADER.size :]
    _check_jpeg(jpeg)
    return _trusted(
        CameraView,
        sequence=sequence,
        stamp=stamp,
        camera=camera,
        width=width,
        height=height,
        head_pan_rad=pan if flags & HEAD_PAN_BIT else None,
        taken_epoch_ms=epoch_ms,
        jpeg=jpeg,
        session=session,
    )


def _parse_head(body: bytes, session: int, sequence: int, stamp: float) -> HeadCommand:
    target, ratio = struct.unpack_from("<2d", body, HEADER.size)
    if not all(math.isfinite(x) for x in (stamp, target, ratio)):
        raise ProtocolError("non_finite", "the head pan command carries NaN or infinite values")
    if stamp < 0.0:
        raise ProtocolError("out_of_range", f"stamp must be >= 0 s, got {stamp!r}")
    _check_head(target, ratio)
    return _trusted(HeadCommand, sequence=sequence, stamp=stamp, target_rad=target, speed_ratio=ratio, session=session)


def _check_stamp(stamp: float, what: str) -> None:
    if not math.isfinite(stamp):
        raise ProtocolError("non_finite", f"the {what} frame's stamp is not finite")
    if stamp < 0.0:
        raise ProtocolError("out_of_range", f"stamp must be >= 0 s, got {stamp!r}")


def _parse_range(values: np.ndarray, flags: int, session: int, sequence: int, stamp: float) -> RangeMessage:
    _check_stamp(stamp, "range")
    present = [side for side in SIDES if flags & ARM_BITS[side]]
    arms = {side: _range(float(value), side) for side, value in zip(present, values)}  # the constructor's rule
    return _trusted(RangeMessage, sequence=sequence, stamp=stamp, arms=arms, session=session)


def _parse_names(block: bytes, side: str, at: int) -> tuple[tuple[str, ...], int]:
    """(the names of ``side``'s held_by block starting at byte ``at`` of ``block``, the byte after it)."""
    count, at = block[at], at + 1
    if count > MAX_HELD_BY:
        raise ProtocolError("out_of_range", f"{side} arm: held_by names {count} bodies, at most {MAX_HELD_BY}")
    names = []
    for _ in range(count):
        if at >= len(block) or at + 1 + block[at] > len(block):
            raise ProtocolError("wrong_length", f"{side} arm: its held_by names run past the payload")
        size, at = block[at], at + 1
        try:
            name = block[at : at + size].decode("utf-8")
        except UnicodeDecodeError:
            raise ProtocolError("bad_text", f"{side} arm: a held_by name is not UTF-8") from None
        names.append(name)
        at += size
    return tuple(names), at


def _parse_safety(body: bytes, flags: int, session: int, sequence: int, stamp: float) -> SafetyMessage:
    _check_stamp(stamp, "safety")
    present = [side for side in SIDES if flags & ARM_BITS[side]]
    size = len(present) * _ENTRY_FLOATS[SAFETY]
    values = np.frombuffer(body, dtype="<f8", count=size, offset=HEADER.size).astype(float)
    block, at = body[HEADER.size + 8 * size :], 0
    arms = {}
    for side, entry in zip(present, values.reshape(-1, _ENTRY_FLOATS[SAFETY])):
        held, other_arm, distance, impact, impacts = (float(x) for x in entry)
        if math.isnan(distance) or distance == -math.inf:
            raise ProtocolError("non_finite", f"{side} min_distance must be a number or +inf, got {distance!r}")
        if at >= len(block):
            raise ProtocolError("wrong_length", f"{side} arm: its held_by count is past the payload")
        held_by, at = _parse_names(block, side, at)
        try:  # the constructor's rules, each field's error named with the arm
            distance_m = None if distance == math.inf else distance
            arms[side] = ArmSafety(held, other_arm, distance_m, impact, impacts, held_by)
        except ProtocolError as error:
            raise ProtocolError(error.reason, f"{side} arm: {str(error).split(': ', 1)[1]}") from None
    if at != len(block):
        raise ProtocolError("wrong_length", f"{len(block) - at} bytes past the safety frame's names")
    return _trusted(SafetyMessage, sequence=sequence, stamp=stamp, arms=arms, session=session)


def _parse(kind: int, flags: int, body: bytes):
    _magic, _version, _kind, _flags, _length, session, sequence, stamp = HEADER.unpack_from(body)
    if kind == CAMERA:
        return _parse_view(body, flags, session, sequence, stamp)
    if kind == HEAD:
        return _parse_head(body, session, sequence, stamp)
    if kind == SAFETY:
        return _parse_safety(body, flags, session, sequence, stamp)
    values = np.frombuffer(body, dtype="<f8", offset=HEADER.size).astype(float)
    if kind == RANGE:
        return _parse_range(values, flags, session, sequence, stamp)
    if not math.isfinite(stamp) or not np.all(np.isfinite(values)):
        raise ProtocolError("non_finite", "the frame carries NaN or infinite values")
    if stamp < 0.0:
        raise ProtocolError("out_of_range", f"stamp must be >= 0 s, got {stamp!r}")
    entries = values.reshape(-1, _ENTRY_FLOATS[kind])
    entries.setflags(write=False)
    if np.any(np.abs(entries[:, :7]) > MAX_JOINT_ANGLE_RAD):
        raise ProtocolError("out_of_range", f"joint angles must be within +-{MAX_JOINT_ANGLE_RAD:.4f} rad")
    arms = {}
    present = [side for side in SIDES if flags & ARM_BITS[side]]
    for side, entry in zip(present, entries):
        if kind == COMMAND:
            gripper = float(entry[7])
            if flags & GRIPPER_BITS[side]:
                if not 0.0 <= gripper <= 1.0:
                    raise ProtocolError("out_of_range", f"{side} gripper must be in [0, 1], got {gripper!r}")
            elif gripper != 0.0:
                raise ProtocolError("out_of_range", f"{side} gripper must be 0 when its flag is clear, got {gripper!r}")
            else:
                gripper = None
            arms[side] = _trusted(ArmCommand, q=entry[:7], gripper=gripper)
        else:
            contact = float(entry[11])
            if contact not in (0.0, 1.0):
                raise ProtocolError("out_of_range", f"{side} contact must be 0 or 1, got {contact!r}")
            arms[side] = _trusted(
                ArmFeedback, q=entry[:7], force_W=entry[7:10], distance=float(entry[10]), contact=contact == 1.0
            )
    return _trusted(_TYPES[kind], sequence=sequence, stamp=stamp, arms=arms, session=session)


class FrameReader:
    """Cuts frames out of a byte stream fed in arbitrary pieces (TCP), resynchronising after garbage.

    ``feed(data)`` returns the valid messages completed by ``data``. Garbage between frames is
    skipped up to the next magic (``garbage_bytes`` counts it; each run counts one ``bad_magic``);
    a header that cannot be valid, or a frame whose CRC fails, is refused and the search restarts
    one byte after its magic, so a corrupt length can never make the reader wait for bytes that
    are not a frame; a plausible header whose claimed span already holds a whole valid frame is
    dropped for that frame (``truncated``). A frame with a good CRC and bad values is refused and
    skipped whole. The buffer never holds more than one incomplete frame (at most MAX_LINK_FRAME_BYTES).
    """

    def __init__(self):
        self._buffer = bytearray()
        self.rejects: collections.Counter = collections.Counter()
        self.garbage_bytes = 0
        self._in_garbage = False

    @property
    def buffered(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buffer)

    def reset(self) -> int:
        """Drops a partial frame (a closed connection); counts it ``truncated``; returns the bytes dropped."""
        dropped = len(self._buffer)
        if dropped:
            self.rejects["truncated"] += 1
        self._buffer.clear()
        self._in_garbage = False
        return dropped

    def _skip(self, count: int) -> None:
        del self._buffer[:count]
        self.garbage_bytes += count
        if not self._in_garbage:
            self.rejects["bad_magic"] += 1
            self._in_garbage = True

    def feed(self, data: bytes) -> list:
        self._buffer += data
        messages = []
        buffer = self._buffer
        while True:
            start = buffer.find(MAGIC)
            if start < 0:
                # Keep a tail that may be the start of a magic split across reads.
                keep = next((k for k in (3, 2, 1) if buffer.endswith(MAGIC[:k])), 0)
                if len(buffer) > keep:
                    self._skip(len(buffer) - keep)
                return messages
            if start:
                self._skip(start)
            if len(buffer) < HEADER.size:
                return messages
            try:
                kind, flags, length = _check_header(bytes(buffer[: HEADER.size]))
            except ProtocolError as error:
                self.rejects[error.reason] += 1
                self._in_garbage = False
                self._skip_after_magic()
                continue
            total = HEADER.size + length + _CRC.size
            if len(buffer) < total:
                # A plausible header may be garbage too: if a whole valid frame already starts
                # inside the span it claims, that frame wins and the claim is dropped, so a fake
                # header cannot hold a real frame back.
                later = self._later_frame(total)
                if later < 0:
                    return messages
                self.rejects["truncated"] += 1
                del buffer[:later]
                self.garbage_bytes += later
                continue
            body = bytes(buffer[: total - _CRC.size])
            (crc,) = _CRC.unpack_from(buffer, total - _CRC.size)
            if crc != zlib.crc32(body):
                self.rejects["bad_crc"] += 1
                self._in_garbage = False
                self._skip_after_magic()
                continue
            del buffer[:total]  # framing is trusted from here on: a value error skips the frame
            self._in_garbage = False
            try:
                messages.append(_parse(kind, flags, body))
            except ProtocolError as error:
                self.rejects[error.reason] += 1

    def _later_frame(self, claimed: int) -> int:
        """Offset of the first complete, CRC-valid frame starting after offset 0 and before
        ``claimed``, or -1."""
        buffer = self._buffer
        start = buffer.find(MAGIC, 1, claimed)
        while start >= 0:
            if len(buffer) - start >= HEADER.size:
                try:
                    _, _, length = _check_header(bytes(buffer[start : start + HEADER.size]))
                except ProtocolError:
                    pass
                else:
                    end = start + HEADER.size + length
                    if len(buffer) >= end + _CRC.size and _CRC.unpack_from(buffer, end)[0] == zlib.crc32(
                        buffer[start:end]
                    ):
                        return start
            start = buffer.find(MAGIC, start + 1, claimed)
        return -1

    def _skip_after_magic(self) -> None:
        # The refused bytes count as garbage, but their run is already counted by its own reason.
        del self._buffer[:1]
        self.garbage_bytes += 1
        self._in_garbage = True


class SequenceFilter:
    """Newest wins, per stream: a stream is (type, arms present) within a sender session.

    ``check(message)`` returns None if the message is newer than every one accepted on its stream
    (and records it), else the reject reason: ``duplicate`` (same sequence), ``out_of_order``
    (older), ``stale_session`` (from a session a newer one replaced on that stream; the last
    ``remembered_sessions`` retired ids are kept). A new session id starts the stream over: a
    restarted sender counts its ticks from 0 again.
    """

    def __init__(self, remembered_sessions: int = 16):
        self._newest: dict[tuple, tuple[int, int]] = {}
        self._retired: dict[tuple, collections.deque] = {}
        self._remembered = whole_number(remembered_sessions, "remembered_sessions", minimum=1)
        self.rejects: collections.Counter = collections.Counter()

    @staticmethod
    def stream(message) -> tuple:
        return (type(message).__name__, tuple(message.arms))

    def newest(self, message_or_stream) -> tuple[int, int] | None:
        """(session, sequence) last accepted on a stream, or None."""
        key = message_or_stream if isinstance(message_or_stream, tuple) else self.stream(message_or_stream)
        return self._newest.get(key)

    def check(self, message) -> str | None:
        key = self.stream(message)
        last = self._newest.get(key)
        reason = None
        if last is not None:
            session, sequence = last
            if message.session != session:
                retired = self._retired.setdefault(key, collections.deque(maxlen=self._remembered))
                if message.session in retired:
                    reason = "stale_session"
                else:
                    retired.append(session)
            elif message.sequence == sequence:
                reason = "duplicate"
            elif message.sequence < sequence:
                reason = "out_of_order"
        if reason is not None:
            self.rejects[reason] += 1
            return reason
        self._newest[key] = (message.session, message.sequence)
        return None
