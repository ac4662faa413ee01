"""Stylus recordings: what each arm's Omni read at every device tick, streamed to disk, and played back.

A live session (``drake-baxter teleop --record FILE``) wraps each arm's stylus in a
:class:`StylusRecorder`; ``simulate`` plays the file back through :class:`RecordedStylus` when a
scenario names it as an arm's stylus (``arms[i].stylus.recording``). Because the HapticSource
samples a stylus only at its device ticks ``t_k = k / rate_hz``, a recording of the sample at
every tick is the whole input: replayed, the haptic source sees the same numbers bit for bit.

File format (version 1), little-endian, written as the session runs:

- line 1: ``drake-baxter stylus recording v1`` and a newline;
- line 2: a JSON object and a newline: ``rate_hz``, ``sides`` (the arms, in record order),
  ``backend``, ``mode``, ``scenario``, ``started`` (ISO time);
- records of 16 float64: ``tick, arm index, p_DS_D (3) [m], R_DS (9, row-major), button1,
  button2``. A record is written only when an arm's sample differs from its previous one
  (a keyboard session changes rarely), so a tick with no record repeats the arm's last one;
  every arm has a record at tick 0;
- a closing record ``tick = the session's last tick, arm index = -1`` (the rest zeros) when the
  session ends; records after it (a script's HapticSource samples whole blocks ahead) are ignored.

Records are buffered and flushed every :data:`FLUSH_TICKS` device ticks, so a memory bound holds
however long the session, and a killed session leaves every flushed record. A file without the
closing record is refused on load (``RecordingError`` saying how many records are whole), as are a
partial record, non-finite values (the closing record's too), a closing record that is not one
(a tick that is not a whole number in [0, 2^53], non-zero fields, a second one), an arm index not in
the header's sides, a rotation that is not one, ticks that go back, a position outside the Omni
workspace and a rate that differs from the scenario's. Only a regular file of at most
:data:`MAX_RECORDING_BYTES` is read (its size is checked before reading): ``/dev/zero`` or a FIFO is
refused at once.
"""

from __future__ import annotations

import datetime
import json
import os
import stat
from pathlib import Path

import numpy as np

from drake_baxter.devices.stylus import OMNI_WORKSPACE_HALF_EXTENTS_M, Stylus, StylusSample
from drake_baxter.errors import ConfigurationError

__all__ = [
    "FLUSH_TICKS",
    "MAGIC",
    "MAX_RECORDING_BYTES",
    "RecordedStylus",
    "RecordingError",
    "RecordingWriter",
    "StylusRecorder",
]

MAGIC = b"drake-baxter stylus recording v1\n"
#: float64 fields per record.
RECORD_FIELDS = 16
_RECORD_BYTES = 8 * RECORD_FIELDS
#: Device ticks between two flushes of the buffered records to disk (0.5 s at 1 kHz).
FLUSH_TICKS = 500
#: Largest recording read [bytes]: 1 GiB is over an hour of both arms changing at every 1 kHz tick.
MAX_RECORDING_BYTES = 1 << 30
#: Largest closing tick: float64 holds every whole number up to it exactly.
_MAX_TICK = 2.0**53
#: Longest header line [bytes].
_MAX_HEADER_BYTES = 64 * 1024
#: Largest |R R^T - I| entry of a recorded orientation (the guard let only rotations through).
_ROTATION_TOLERANCE = 1e-6
#: Workspace slack of a recorded position [m]: a live device's clamp is exact, rounding is not.
_WORKSPACE_SLACK_M = 1e-9


class RecordingError(ConfigurationError):
    """A recording file cannot be read or is not a whole, valid recording."""


def _record(tick: int, arm: int, sample: StylusSample) -> np.ndarray:
    return np.concatenate(
        [[tick, arm], sample.p_DS_D, sample.R_DS.ravel(), [float(sample.button1), float(sample.button2)]]
    )


class RecordingWriter:
    """Appends the arms' stylus samples to a recording file (see the module docstring)."""

    def __init__(self, path, *, rate_hz: float, sides, backend: str, mode: str, scenario: str):
        self.path = Path(path)
        self.sides = list(sides)
        self.rate_hz = float(rate_hz)
        header = {
            "rate_hz": self.rate_hz,
            "sides": self.sides,
            "backend": backend,
            "mode": mode,
            "scenario": scenario,
            "started": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        }
        try:
            self._file = open(self.path, "wb")
            self._file.write(MAGIC + json.dumps(header).encode() + b"\n")
        except OSError as error:
            raise RecordingError(f"--record {self.path}: cannot write: {error.strerror or error}") from None
        self._buffer: list[np.ndarray] = []
        self._last: dict[int, np.ndarray] = {}
        self._last_flush = 0
        self.last_tick = -1
        self.records = 0

    def add(self, tick: int, side: str, sample: StylusSample) -> None:
        """Records ``side``'s sample of device tick ``tick`` (if it differs from its previous one)."""
        arm = self.sides.index(side)
        row = _record(tick, arm, sample)
        previous = self._last.get(arm)
        self.last_tick = max(self.last_tick, tick)
        if previous is None or not np.array_equal(previous[2:], row[2:]):
            self._last[arm] = row
            self._buffer.append(row)
        if tick - self._last_flush >= FLUSH_TICKS:
            self.flush()

    def flush(self) -> None:
        if self._buffer:
            self._file.write(np.asarray(self._buffer, dtype="<f8").tobytes())
            self.records += len(self._buffer)
            self._buffer.clear()
        self._file.flush()
        self._last_flush = max(self.last_tick, 0)

    def close(self, end_s: float | None = None) -> None:
        """Writes the closing record (at ``end_s`` [s], the session's end; default the newest tick) and
        closes the file (a closed writer ignores a second call)."""
        if self._file.closed:
            return
        end = max(self.last_tick, 0) if end_s is None else int(round(end_s * self.rate_hz))
        self._buffer.append(np.concatenate([[end, -1.0], np.zeros(RECORD_FIELDS - 2)]))
        self.flush()
        os.fsync(self._file.fileno())
        self._file.close()


class StylusRecorder:
    """A stylus that passes ``stylus``'s samples through and records each device tick's one.

    The HapticSource of a live device samples once per tick; the tick index is ``round(t * rate)``.
    A stylus known in advance (with ``sample_many``, a script) keeps that method, so its HapticSource
    keeps computing whole blocks ahead; those ticks past the session's end are dropped on load."""

    def __init__(self, stylus: Stylus, side: str, writer: RecordingWriter):
        self._stylus, self._side, self._writer = stylus, side, writer
        if callable(getattr(stylus, "sample_many", None)):
            self.sample_many = self._sample_many
        self.live = bool(getattr(stylus, "live", False))

    def sample(self, t: float) -> StylusSample:
        sample = self._stylus.sample(t)
        self._writer.add(int(round(t * self._writer.rate_hz)), self._side, sample)
        return sample

    def _sample_many(self, times):
        readings = self._stylus.sample_many(times)
        for t, p, R, b1, b2 in zip(np.asarray(times, dtype=float), *readings):
            self._writer.add(int(round(t * self._writer.rate_hz)), self._side, StylusSample(p, R, b1, b2))
        return readings


def _read_bytes(path: Path) -> bytes:
    """The whole content of the regular file ``path``, at most MAX_RECORDING_BYTES, checked before reading."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO must not hang the open
    except OSError as error:
        raise RecordingError(f"recording {path}: cannot read: {error.strerror or error}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise RecordingError(f"recording {path}: not a regular file (a device, FIFO or folder is no recording)")
        if info.st_size > MAX_RECORDING_BYTES:
            raise RecordingError(
                f"recording {path}: {info.st_size} bytes is larger than the {MAX_RECORDING_BYTES} "
                "bytes a recording may have"
            )
        with os.fdopen(fd, "rb", closefd=False) as file:
            data = file.read(MAX_RECORDING_BYTES + 1)
    except OSError as error:
        raise RecordingError(f"recording {path}: cannot read: {error.strerror or error}") from None
    finally:
        os.close(fd)
    if len(data) > MAX_RECORDING_BYTES:
        raise RecordingError(f"recording {path}: grew past {MAX_RECORDING_BYTES} bytes while being read")
    return data


def _read(path: Path) -> tuple[dict, np.ndarray]:
    data = _read_bytes(path)
    if not data.startswith(MAGIC):
        raise RecordingError(
            f"recording {path}: not a drake-baxter stylus recording (no '{MAGIC.decode().strip()}' line)"
        )
    end = data.find(b"\n", len(MAGIC), len(MAGIC) + _MAX_HEADER_BYTES)
    if end < 0:
        raise RecordingError(f"recording {path}: the header line is missing or longer than {_MAX_HEADER_BYTES} bytes")
    try:
        header = json.loads(data[len(MAGIC) : end])
        rate_hz, sides = float(header["rate_hz"]), [str(side) for side in header["sides"]]
    except (ValueError, KeyError, TypeError) as error:
        raise RecordingError(f"recording {path}: malformed header: {error}") from None
    if not (np.isfinite(rate_hz) and rate_hz > 0) or not sides or len(set(sides)) != len(sides):
        raise RecordingError(f"recording {path}: header has a bad rate_hz {rate_hz} or sides {sides}")
    header.update(rate_hz=rate_hz, sides=sides)
    body = data[end + 1 :]
    whole = len(body) // _RECORD_BYTES
    if len(body) % _RECORD_BYTES:
        raise RecordingError(
            f"recording {path}: truncated: {len(body) % _RECORD_BYTES} bytes after the last of {whole} whole records"
        )
    records = np.frombuffer(body, dtype="<f8").reshape(whole, RECORD_FIELDS)
    if whole == 0 or records[-1, 1] != -1.0:
        raise RecordingError(
            f"recording {path}: truncated: no closing record after {whole} whole records "
            "(the session did not end cleanly)"
        )
    closing = records[-1]
    end = closing[0]
    if not (np.isfinite(end) and end == np.round(end) and 0.0 <= end <= _MAX_TICK) or np.any(closing[2:] != 0.0):
        raise RecordingError(
            f"recording {path}: the closing record is malformed (tick {end!r}: a whole number in "
            f"[0, 2^53] is expected, the other fields zero)"
        )
    arms = records[:-1, 1]
    if not np.all(np.isin(arms, np.arange(len(sides)))):
        bad = int(np.flatnonzero(~np.isin(arms, np.arange(len(sides))))[0])
        raise RecordingError(
            f"recording {path}: record {bad} has arm index {arms[bad]!r}, not one of the header's "
            f"{len(sides)} sides (or a second closing record)"
        )
    return header, records


class RecordedStylus:
    """One arm's samples of a recording, played back at the recorded device ticks.

    ``sample(t)`` and ``sample_many(times)`` give the sample of tick ``round(t * rate_hz)``: the arm's
    last record at or before it; after the closing tick the pose holds with both buttons released
    (the arm holds). Validated on load (see the module docstring)."""

    def __init__(self, path, side: str, *, rate_hz: float | None = None):
        path = Path(path)
        header, records = _read(path)
        if side not in header["sides"]:
            raise RecordingError(f"recording {path}: holds no arm {side!r} (it has {', '.join(header['sides'])})")
        if rate_hz is not None and abs(header["rate_hz"] - rate_hz) > 1e-9 * rate_hz:
            raise RecordingError(
                f"recording {path}: recorded at {header['rate_hz']} Hz, but the scenario's Omni "
                f"runs at {rate_hz} Hz (omni.rate_hz must match)"
            )
        self.header, self.rate_hz = header, header["rate_hz"]
        self.end_tick = int(records[-1, 0])
        body = records[:-1]
        if not np.all(np.isfinite(body)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(body), axis=1))[0])
            raise RecordingError(f"recording {path}: record {bad} holds a non-finite value")
        mine = body[(body[:, 1] == header["sides"].index(side)) & (body[:, 0] <= self.end_tick)]
        ticks = mine[:, 0]
        if len(mine) == 0 or ticks[0] != 0:
            raise RecordingError(f"recording {path}: arm {side!r} has no record at tick 0")
        if np.any(ticks != np.round(ticks)) or np.any(np.diff(ticks) <= 0):
            raise RecordingError(f"recording {path}: arm {side!r}'s ticks are not whole and increasing")
        outside = np.any(np.abs(mine[:, 2:5]) > OMNI_WORKSPACE_HALF_EXTENTS_M + _WORKSPACE_SLACK_M, axis=1)
        if np.any(outside):
            row = int(np.flatnonzero(outside)[0])
            raise RecordingError(
                f"recording {path}: arm {side!r} at tick {int(ticks[row])} is outside the Omni "
                f"workspace (p_DS_D = {mine[row, 2:5].tolist()} m)"
            )
        R = mine[:, 5:14].reshape(-1, 3, 3)
        error = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2))
        not_rotation = (error > _ROTATION_TOLERANCE) | (np.linalg.det(R) <= 0.0)
        if np.any(not_rotation):
            row = int(np.flatnonzero(not_rotation)[0])
            raise RecordingError(f"recording {path}: arm {side!r} at tick {int(ticks[row])}: R_DS is not a rotation")
        if np.any((mine[:, 14:] != 0.0) & (mine[:, 14:] != 1.0)):
            raise RecordingError(f"recording {path}: arm {side!r}: a button value is neither 0 nor 1")
        self._ticks = ticks.astype(np.int64)
        self._p = np.ascontiguousarray(mine[:, 2:5])
        self._R = np.ascontiguousarray(mine[:, 5:14].reshape(-1, 3, 3))
        self._buttons = mine[:, 14:] > 0.5

    @property
    def duration_s(self) -> float:
        """Time of the closing tick [s]."""
        return self.end_tick / self.rate_hz

    def sample_many(self, times):
        times = np.asarray(times, dtype=float)
        if times.ndim != 1 or not np.all(np.isfinite(times)):
            raise ConfigurationError("times must be a 1-D array of finite times [s]")
        ticks = np.round(times * self.rate_hz).astype(np.int64)
        rows = np.maximum(np.searchsorted(self._ticks, ticks, side="right") - 1, 0)
        after = ticks > self.end_tick
        buttons = self._buttons[rows] & ~after[:, None]
        return self._p[rows].copy(), self._R[rows].copy(), buttons[:, 0], buttons[:, 1]

    def sample(self, t: float) -> StylusSample:
        p, R, b1, b2 = self.sample_many(np.array([t], dtype=float))
        return StylusSample(p[0], R[0], b1[0], b2[0])
