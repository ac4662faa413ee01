"""One camera's frames as an H.264 MP4 file (PyAV), timed by the simulated clock; and read back.

``CameraVideoFile`` writes a fragmented MP4 (``movflags=frag_keyframe+empty_moov``: the file is a
playable video after each fragment, a keyframe every second) under ``NAME.partial`` and renames it
to ``NAME`` when it is closed: a finished video is never replaced by a half-written one, and a
session that crashes leaves ``NAME.partial`` holding every fragment written (all but at most the
last second). A frame's presentation time is its simulated sample time in the stream's time base
(1 / rate): PTS = round(t x rate).

Codec: H.264 (libx264, the encoder every browser and player decodes) in yuv420p at CRF 18, preset
``veryfast``: CRF 18 is x264's "visually lossless" level; the colour planes are halved in each
direction (yuv420p), so colour edges blur over two pixels. The mean absolute difference between
a decoded frame and the rendered one is bounded in tests/test_camera_video.py (VIDEO_MAD_BOUND).

A write that fails (a full disk, an unwritable folder) raises ``VideoError`` naming the file and
the reason, once; the frames written so far stay in ``NAME.partial``.
"""

from __future__ import annotations

import errno
import os
from fractions import Fraction
from pathlib import Path

import numpy as np

from drake_baxter.errors import ConfigurationError

__all__ = ["CRF", "PARTIAL_SUFFIX", "PRESET", "CameraVideoFile", "VideoError", "read_video"]

#: x264's constant rate factor: 18 is its "visually lossless" level (0 lossless, 51 worst).
CRF = 18
#: x264's speed preset: veryfast costs about a millisecond per 320 x 200 frame (measured in the bench row).
PRESET = "veryfast"
#: The name a video has while it is written.
PARTIAL_SUFFIX = ".partial"


class VideoError(ConfigurationError):
    """A camera video cannot be written or read."""


def _rate(rate_hz: float) -> Fraction:
    rate = Fraction(rate_hz).limit_denominator(1001)
    if rate <= 0 or abs(float(rate) - rate_hz) > 1e-9 * rate_hz:
        raise VideoError(f"video rate {rate_hz!r} Hz: not a ratio of whole numbers with a denominator up to 1001")
    return rate


def _open_new(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    return open(path, "wb")


class CameraVideoFile:
    """Frames of ``width`` x ``height`` RGB at ``rate_hz`` into the MP4 ``path`` (see the module docstring).
    ``opener(path)`` opens the binary file (a test passes one that fails)."""

    def __init__(self, path, width: int, height: int, rate_hz: float, *, opener=None):
        import av

        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.width, self.height = int(width), int(height)
        if self.width % 2 or self.height % 2:  # yuv420p halves the colour planes
            raise VideoError(f"video {self.path}: {self.width} x {self.height}: H.264 in yuv420p needs even sizes")
        self.rate = _rate(rate_hz)
        self.frames = 0
        self.last_pts = -1
        try:
            self._file = (opener or _open_new)(self.partial)
        except OSError as error:
            raise VideoError(f"video {self.path}: cannot write: {error.strerror or error}") from None
        self._closed = False
        try:
            self._container = av.open(
                self._file, "w", format="mp4", options={"movflags": "frag_keyframe+empty_moov+default_base_moof"}
            )
            stream = self._container.add_stream("libx264", rate=self.rate)
            stream.width, stream.height, stream.pix_fmt = self.width, self.height, "yuv420p"
            stream.time_base = 1 / self.rate
            stream.codec_context.time_base = 1 / self.rate
            # A keyframe (hence a fragment) every second; no B-frames: each frame leaves the encoder at once.
            stream.options = {"crf": str(CRF), "preset": PRESET, "g": str(max(1, round(float(self.rate)))), "bf": "0"}
            self._stream = stream
        except Exception as error:  # av's errors (and OSError from the file) at the header
            self.abandon()
            raise self._error(error) from None

    def _error(self, error: BaseException) -> VideoError:
        reason = getattr(error, "strerror", None) or str(error)
        if getattr(error, "errno", None) == errno.ENOSPC:
            reason = "No space left on device"
        return VideoError(
            f"video {self.path}: cannot write: {reason} (after {self.frames} frames; the fragments "
            f"written so far are in {self.partial})"
        )

    def add(self, rgb: np.ndarray, t_s: float) -> None:
        """Appends the frame ``rgb`` (height x width x 3 uint8) sampled at simulated time ``t_s`` [s]."""
        import av

        if self._closed:
            raise VideoError(f"video {self.path}: already closed")
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        if rgb.shape != (self.height, self.width, 3):
            raise VideoError(f"video {self.path}: a frame of {rgb.shape}, expected {(self.height, self.width, 3)}")
        pts = int(round(t_s * self.rate))
        if not (np.isfinite(t_s) and pts > self.last_pts):
            raise VideoError(f"video {self.path}: frame time {t_s!r} s is not after the last frame's")
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts, frame.time_base = pts, 1 / self.rate
        try:
            self._container.mux(self._stream.encode(frame))
        except Exception as error:
            self.abandon()
            raise self._error(error) from None
        self.frames += 1
        self.last_pts = pts

    def close(self) -> Path:
        """Flushes the encoder, closes the file and renames it to ``path``; returns ``path``."""
        if self._closed:
            return self.path
        try:
            self._container.mux(self._stream.encode(None))
            self._container.close()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self.partial, self.path)
        except Exception as error:
            self.abandon()
            raise self._error(error) from None
        self._closed = True
        return self.path

    def abandon(self) -> None:
        """Closes what can be closed after a failure, leaving the partial file as it is."""
        self._closed = True
        for close in (getattr(getattr(self, "_container", None), "close", None), self._file.close):
            if close is not None:
                try:
                    close()
                except Exception:  # the first error is the one reported
                    pass


def read_video(path) -> tuple[list[np.ndarray], list[float], float]:
    """The frames (RGB uint8 arrays), their times [s] (PTS x time base) and the stream's rate [Hz] of an MP4."""
    import av

    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            frames, times = [], []
            for frame in container.decode(stream):
                frames.append(frame.to_ndarray(format="rgb24"))
                times.append(float(frame.pts * stream.time_base))
            return frames, times, float(stream.average_rate or stream.base_rate)
    except (OSError, av.error.FFmpegError) as error:
        raise VideoError(f"video {path}: cannot read: {error}") from None
