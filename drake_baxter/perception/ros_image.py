"""``sensor_msgs/Image`` to and from an image array, with garbage refused (issue 22, item 4).

Plain functions on the message's fields (``height``, ``width``, ``encoding``, ``is_bigendian``,
``step``, ``data``), so they run without rospy: any object with those attributes is a message. A
Baxter's cameras (``/cameras/{name}/image``) send ``bgra8`` (our reading of the brief; the Baxter SDK
in /work/shared/reference does not name the encoding, its xdisplay_image.py sends ``bgr8`` to the
screen); the decoder also takes the other 8-bit colour layouts (``bgr8``, ``rgb8``, ``rgba8``) and
``mono8``, so a camera driver set otherwise still shows.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from drake_baxter.errors import DrakeBaxterError

__all__ = [
    "ENCODINGS",
    "MAX_IMAGE_HEIGHT",
    "MAX_IMAGE_WIDTH",
    "BAXTER_ENCODING",
    "ImageMessageError",
    "image_fields",
    "rgb_from_image",
]

#: The encoding a fake Baxter publishes.
BAXTER_ENCODING = "bgra8"
#: encoding -> (bytes per pixel, the channels that are R, G, B). Every one is 8 bits per channel, so
#: ``is_bigendian`` does not change the bytes (it must still be 0 or 1).
ENCODINGS = {
    "bgra8": (4, (2, 1, 0)),
    "bgr8": (3, (2, 1, 0)),
    "rgba8": (4, (0, 1, 2)),
    "rgb8": (3, (0, 1, 2)),
    "mono8": (1, (0, 0, 0)),
}
#: The largest image taken [pixels]: the scenario's camera range (a 1920 x 1080 webcam; Baxter's own
#: cameras go up to 1280 x 800). Larger, or a step past four bytes a pixel plus 64 bytes of padding, is
#: refused before the data is read.
MAX_IMAGE_WIDTH, MAX_IMAGE_HEIGHT = 1920, 1200
_MAX_ROW_PADDING = 64


class ImageMessageError(DrakeBaxterError, ValueError):
    """An Image message that is refused; ``reason`` names the check (counted by the ROS subscriber)."""

    def __init__(self, reason: str, message: str):
        super().__init__(f"{reason}: {message}")
        self.reason = reason


def image_fields(rgba: np.ndarray, encoding: str = BAXTER_ENCODING, frame_id: str = "") -> SimpleNamespace:
    """The Image fields of an (h, w, 4) RGBA uint8 image in ``encoding`` (a colour one of ENCODINGS),
    rows packed (step = width times the pixel's bytes), alpha 255 where the layout has one."""
    rgba = np.asarray(rgba)
    if rgba.dtype != np.uint8 or rgba.ndim != 3 or rgba.shape[2] != 4:
        raise ImageMessageError("bad_value", f"an RGBA image is (h, w, 4) uint8, got {rgba.shape} {rgba.dtype}")
    if encoding not in ENCODINGS or encoding == "mono8":
        raise ImageMessageError("wrong_encoding", f"{encoding!r}: not one of {sorted(set(ENCODINGS) - {'mono8'})}")
    channels, rgb = ENCODINGS[encoding]
    height, width = rgba.shape[:2]
    pixels = np.empty((height, width, channels), dtype=np.uint8)
    pixels[:, :, list(rgb)] = rgba[:, :, :3]
    if channels == 4:
        pixels[:, :, 3] = 255
    return SimpleNamespace(
        header=SimpleNamespace(frame_id=frame_id),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=width * channels,
        data=pixels.tobytes(),
    )


def rgb_from_image(message, what: str = "Image", size: tuple[int, int] | None = None) -> np.ndarray:
    """The message's pixels as an (h, w, 3) RGB uint8 array (mono8 repeated in the three). An
    ImageMessageError naming ``what`` and the check for: a message without the fields, an encoding not
    in ENCODINGS, a size of zero or past MAX_IMAGE_WIDTH x MAX_IMAGE_HEIGHT (or not ``size`` = (width,
    height) when given), is_bigendian not 0 or 1, a step shorter than a row or absurdly long, or data
    that is not step times height bytes."""
    try:
        height, width, step = int(message.height), int(message.width), int(message.step)
        encoding, bigendian = str(message.encoding), int(message.is_bigendian)
        data = message.data
        length = len(data)
    except (AttributeError, TypeError, ValueError) as error:
        raise ImageMessageError("bad_value", f"{what}: not an Image ({error})") from None
    if encoding not in ENCODINGS:
        raise ImageMessageError(
            "wrong_encoding", f"{what}: encoding {encoding[:40]!r} is not one of {sorted(ENCODINGS)}"
        )
    if not (1 <= width <= MAX_IMAGE_WIDTH and 1 <= height <= MAX_IMAGE_HEIGHT):
        raise ImageMessageError(
            "bad_size",
            f"{what}: {width} x {height} pixels is not within 1 x 1 to {MAX_IMAGE_WIDTH} x {MAX_IMAGE_HEIGHT}",
        )
    if size is not None and (width, height) != tuple(size):
        raise ImageMessageError(
            "wrong_size",
            f"{what}: {width} x {height} pixels, the camera is set to "
            f"{size[0]} x {size[1]} (set the scenario's camera width and height to the robot's)",
        )
    if bigendian not in (0, 1):
        raise ImageMessageError("bad_value", f"{what}: is_bigendian must be 0 or 1, got {bigendian}")
    channels, rgb = ENCODINGS[encoding]
    if not width * channels <= step <= width * channels + _MAX_ROW_PADDING:
        raise ImageMessageError(
            "bad_step",
            f"{what}: step {step} bytes for {width} pixels of {channels} bytes "
            f"(at least {width * channels}, at most {_MAX_ROW_PADDING} more)",
        )
    if length != step * height:
        raise ImageMessageError(
            "bad_length", f"{what}: {length} bytes of data, {step} x {height} = {step * height} expected"
        )
    try:
        buffer = np.frombuffer(data if isinstance(data, (bytes, bytearray)) else bytes(data), dtype=np.uint8)
    except (TypeError, ValueError) as error:
        raise ImageMessageError("bad_value", f"{what}: data is not bytes ({error})") from None
    rows = buffer.reshape(height, step)[:, : width * channels].reshape(height, width, channels)
    return np.ascontiguousarray(rows[:, :, list(rgb)])
