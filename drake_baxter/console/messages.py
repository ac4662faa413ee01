"""The console's message schema (docs/console.md), as plain functions: no Drake, no server.

Server to page: JSON text messages (``hello`` once, ``status`` at the tap's rate, ``ack`` per key
delivered to the diagram, ``refused`` per bad message) and binary camera frames: a fixed
:data:`FRAME_HEADER` then the JPEG bytes. Page to server: JSON ``key`` messages with the page's
own clock (``performance.now()`` at the keydown, ms), echoed in the ``ack``.
"""

from __future__ import annotations

import json
import math
import struct

from drake_baxter.errors import DrakeBaxterError

__all__ = [
    "FRAME_HEADER",
    "FRAME_MAGIC",
    "MAX_PAGE_MESSAGE_BYTES",
    "ConsoleInputError",
    "KeyEvent",
    "pack_frame",
    "parse_page_message",
    "status_message",
    "unpack_frame_header",
]

#: Binary frame: magic b"BXF1", camera index (u8), 3 pad bytes, width, height (u16), simulated time of
#: the render [s] (f64), wall time of the render [epoch ms] (f64), JPEG length (u32); little-endian.
FRAME_MAGIC = b"BXF1"
FRAME_HEADER = struct.Struct("<4sB3xHHddI")
#: A key message is about 60 bytes; anything past this is refused unread.
MAX_PAGE_MESSAGE_BYTES = 512


class ConsoleInputError(DrakeBaxterError):
    """A message from the page that the console refuses (counted, answered with ``refused``)."""


class KeyEvent:
    """A key press from the page: its ``code`` (KeyboardEvent.code) and the page's clock [ms]."""

    __slots__ = ("code", "page_ms")

    def __init__(self, code: str, page_ms: float):
        self.code, self.page_ms = code, page_ms

    def __repr__(self) -> str:
        return f"KeyEvent({self.code!r}, {self.page_ms})"


def pack_frame(index: int, width: int, height: int, sim_t: float, render_epoch_ms: float, jpeg: bytes) -> bytes:
    """One binary frame message: the header then the JPEG."""
    return FRAME_HEADER.pack(FRAME_MAGIC, index, width, height, sim_t, render_epoch_ms, len(jpeg)) + jpeg


def unpack_frame_header(message: bytes) -> dict:
    """The header of a binary frame message as a dict (what console.js reads); refuses a malformed one."""
    if len(message) < FRAME_HEADER.size:
        raise ConsoleInputError(f"frame of {len(message)} bytes: shorter than its {FRAME_HEADER.size}-byte header")
    magic, index, width, height, sim_t, epoch_ms, length = FRAME_HEADER.unpack_from(message)
    if magic != FRAME_MAGIC or length != len(message) - FRAME_HEADER.size:
        raise ConsoleInputError(
            f"frame header {magic!r} with length {length}: not a console frame of "
            f"{len(message) - FRAME_HEADER.size} JPEG bytes"
        )
    return {
        "camera": index,
        "width": width,
        "height": height,
        "sim_t": sim_t,
        "render_epoch_ms": epoch_ms,
        "jpeg_bytes": length,
    }


def parse_page_message(text, known_codes) -> KeyEvent:
    """A page's message as a KeyEvent; ConsoleInputError (one line) for anything else: binary, too
    long, not JSON, not ``{"type": "key", "code": str, "t": finite number}``, a code not in ``known_codes``."""
    if not isinstance(text, str):
        raise ConsoleInputError("binary message from the page: the page sends JSON text only")
    if len(text) > MAX_PAGE_MESSAGE_BYTES:
        raise ConsoleInputError(f"message of {len(text)} characters: at most {MAX_PAGE_MESSAGE_BYTES}")
    try:
        message = json.loads(text)
    except ValueError as error:
        raise ConsoleInputError(f"not JSON ({error.msg} at character {error.pos})") from None
    if not isinstance(message, dict) or message.get("type") != "key":
        raise ConsoleInputError('not a key message: expected {"type": "key", "code": ..., "t": ...}')
    code, page_ms = message.get("code"), message.get("t")
    if not isinstance(code, str) or code not in known_codes:
        raise ConsoleInputError(f"unknown key code {str(code)[:40]!r}")
    if isinstance(page_ms, bool) or not isinstance(page_ms, (int, float)) or not math.isfinite(page_ms):
        raise ConsoleInputError(f"key time {str(page_ms)[:40]!r}: must be a finite number of milliseconds")
    return KeyEvent(code, float(page_ms))


def _finite(x: float) -> float | None:
    """JSON has no inf or NaN: an absent reading (no obstacle in range) is null."""
    x = float(x)
    return x if math.isfinite(x) else None


def _safety(safety: dict | None) -> dict | None:
    """An arm's safety state as JSON values (docs/console.md); None (null: not on the link, the
    two-process operator's before the robot's first safety frame or from a ROS robot) stays None."""
    if safety is None:
        return None
    distance = safety["min_distance_m"]
    return {
        "held": bool(safety["held"]),
        "other_arm": bool(safety["other_arm"]),
        "collision_objects": [str(name) for name in safety["collision_objects"]],
        "min_distance_m": None if distance is None else _finite(distance),
        "impact": bool(safety["impact"]),
        "impacts": int(safety["impacts"]),
    }


def status_message(sim_t: float, rate: float, behind: bool, arms: dict, head_pan_rad: float, rejected: int) -> str:
    """The ``status`` JSON: ``arms`` is side -> dict(distance_m, ir_fraction, force_W (3,), clutch, gripper,
    safety: dict(held, other_arm, collision_objects (names), min_distance_m (None: not measured), impact,
    impacts) or None (not on the link))."""
    return json.dumps(
        {
            "type": "status",
            "sim_t": _finite(sim_t),
            "realtime_rate": _finite(rate),
            "behind": bool(behind),
            "head_pan_rad": _finite(head_pan_rad),
            "rejected": int(rejected),
            "arms": {
                side: {
                    "distance_m": _finite(arm["distance_m"]),
                    "ir_fraction": _finite(arm["ir_fraction"]),
                    "force_W": [_finite(f) for f in arm["force_W"]],
                    "clutch": bool(arm["clutch"]),
                    "gripper": bool(arm["gripper"]),
                    "safety": _safety(arm["safety"]),
                }
                for side, arm in arms.items()
            },
        },
        allow_nan=False,
    )
