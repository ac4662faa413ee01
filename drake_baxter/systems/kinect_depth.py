"""KinectDepth: an RgbdSensor's ideal depth image as the Kinect reports it, frame by frame, late.

A thin wrapper of :func:`drake_baxter.perception.kinect_model.kinect_depth`: at the Kinect's frame rate it
samples the ideal depth (and the colour image, for the dark surfaces), applies the error model with a
random draw seeded by (seed, frame number), and puts the frame at the back of a queue; the output is the
frame ``latency_frames`` older than the newest (all zero, "no measurement", before the first).

With ``read_every`` = s > 1 (a reader that samples the output every s frame periods, at times that are
whole multiples of s periods: the object pose estimator at 10 Hz reads every third 30 Hz frame), only
the frames such a reader sees are taken (rendered): frame numbers n = s - 1 - latency_frames (mod s). The
reader gets the very frame, with the very noise draw, that it would get with s = 1 (the noise is seeded
by the frame number, not by how many frames were taken); rendering, the Kinect's main cost, falls s
times.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from drake_baxter.errors import ConfigurationError
from drake_baxter.perception.kinect_model import (
    KINECT_FRAME_RATE_HZ,
    KinectModel,
    kinect_depth,
)
from drake_baxter.validation import positive_finite, whole_number

__all__ = ["KinectDepth"]


class KinectDepth(LeafSystem):
    """Ideal depth in, Kinect depth out.

    .. pydrake_system::

        name: KinectDepth
        input_ports:
        - depth_image_ideal
        - color_image
        output_ports:
        - depth_image

    Ports:
        depth_image_ideal: ImageDepth32F [m] (the RgbdSensor's ``depth_image_32f``).
        color_image: ImageRgba8U (optional: unconnected, no surface is too dark).
        depth_image: ImageDepth32F [m], 0 where the Kinect measures nothing.

    Args:
        width, height: the image size [px] (the sensor's).
        model: the error model.
        seed: the random draws' seed (the scenario's random_seed).
        rate_hz: frames per second, in (0, 1000] (the Kinect: 30).
        latency_frames: how many frame periods late a frame comes out, in [0, 30].
        read_every: take only the frames a reader sampling every ``read_every`` periods sees, in [1, 30]
            (see the module docstring; 1: every frame).
    """

    def __init__(
        self,
        width: int,
        height: int,
        model: KinectModel,
        *,
        seed: int = 0,
        rate_hz: float = KINECT_FRAME_RATE_HZ,
        latency_frames: int = 1,
        read_every: int = 1,
    ):
        super().__init__()
        whole_number(width, "KinectDepth width", minimum=1, maximum=8192)
        whole_number(height, "KinectDepth height", minimum=1, maximum=8192)
        if not isinstance(model, KinectModel):
            raise ConfigurationError(f"KinectDepth model must be a KinectModel, got {type(model).__name__}")
        self._seed = whole_number(seed, "KinectDepth seed", minimum=0, maximum=2**63 - 1)
        positive_finite(rate_hz, "KinectDepth rate_hz", maximum=1000.0)
        whole_number(latency_frames, "KinectDepth latency_frames", minimum=0, maximum=30)
        whole_number(read_every, "KinectDepth read_every", minimum=1, maximum=30)
        # The first frame taken and the step between frames taken; the queue holds what the reader needs.
        self._first, self._stride = (read_every - 1 - latency_frames) % read_every, read_every
        self._model, self._shape = model, (height, width)
        self._depth_in = self.DeclareAbstractInputPort(
            "depth_image_ideal", AbstractValue.Make(ImageDepth32F(width, height))
        )
        self._color_in = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U(width, height)))
        blank = np.zeros(self._shape, dtype=np.float32)
        # The queue (oldest first, latency_frames // read_every + 1 frames) and the number of frames taken.
        self._queue = self.DeclareAbstractState(
            AbstractValue.Make((tuple([blank] * (latency_frames // read_every + 1)), 0))
        )
        #: When frames are taken (rendered): (period [s], offset [s]) of the periodic event (fake-kinect sets the
        #: arms just before each).
        self.take_schedule_s = (read_every / rate_hz, self._first / rate_hz)
        self.DeclarePeriodicUnrestrictedUpdateEvent(*self.take_schedule_s, self._take_frame)
        self._depth_out = self.DeclareAbstractOutputPort(
            "depth_image",
            lambda: AbstractValue.Make(ImageDepth32F(width, height)),
            self._calc_depth,
            prerequisites_of_calc={self.abstract_state_ticket(self._queue)},
        )

    def _take_frame(self, context, state) -> None:
        frames, count = context.get_abstract_state(self._queue).get_value()
        ideal = np.asarray(self._depth_in.Eval(context).data)
        if ideal.shape[:2] != self._shape:
            raise ConfigurationError(
                f"KinectDepth: depth_image_ideal is {ideal.shape[1]} x {ideal.shape[0]}, "
                f"expected {self._shape[1]} x {self._shape[0]}"
            )
        rgba = np.asarray(self._color_in.Eval(context).data) if self._color_in.HasValue(context) else None
        rng = np.random.default_rng([self._seed, self._first + self._stride * count])  # by frame number
        frame = kinect_depth(ideal, self._model, rng, rgba)
        state.get_mutable_abstract_state(self._queue).set_value((frames[1:] + (frame,), count + 1))

    def _calc_depth(self, context, output) -> None:
        frames, _ = context.get_abstract_state(self._queue).get_value()
        image = output.get_mutable_value()
        image.mutable_data[:, :, 0] = frames[0]
