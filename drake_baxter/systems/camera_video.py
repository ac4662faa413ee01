"""CameraVideoRecorder: the LeafSystem that keeps each camera's frames as an MP4 file (``--record``).

Inputs ``camera.{name}.rgb`` (ImageRgba8U), the robot station's held frames (stations/cameras.py: a
ZeroOrderHold samples the sensor at the camera's rate from t = 0). A periodic publish per camera at
the same rate reads the held frame: a publish at t = k / rate sees the hold before its update at t,
that is the frame sampled at (k - 1) / rate, which goes into the video with that sample time as
its PTS (the publish at t = 0 sees the blank frame before the first sample, and is skipped). A run
of duration T (a whole number of frame periods) thus keeps T x rate frames, sampled at 0, 1 / rate,
..., T - 1 / rate. Encoding (systems/video_file.py, about a millisecond per 320 x 200 frame) runs in
the publish: no frame is dropped, whatever the load.

A file that fails (a full disk) stops that camera's video, keeps its frames so far in its partial
file, and is reported in ``errors`` (one line per camera) and once on stderr; the run goes on.
"""

from __future__ import annotations

import sys
from pathlib import Path

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from drake_baxter.systems.video_file import CameraVideoFile, VideoError

__all__ = ["CameraVideoRecorder", "video_path"]


def video_path(record: Path, camera: str) -> Path:
    """The video of ``camera`` beside the stylus recording ``record``: ``{stem}.{camera}.mp4``."""
    record = Path(record)
    return record.with_name(f"{record.stem}.{camera}.mp4")


class CameraVideoRecorder(LeafSystem):
    """One MP4 per camera: ``cameras`` are CameraConfigs, ``paths`` their files by name (opened now)."""

    def __init__(self, cameras, paths: dict):
        super().__init__()
        self.errors: dict[str, str] = {}
        self.files: dict[str, CameraVideoFile] = {}
        try:
            for config in cameras:
                self.files[config.name] = CameraVideoFile(
                    paths[config.name], config.width, config.height, config.rate_hz
                )
        except VideoError:
            self.abandon()
            raise
        for config in cameras:
            port = self.DeclareAbstractInputPort(
                f"camera.{config.name}.rgb", AbstractValue.Make(ImageRgba8U(config.width, config.height))
            )
            period = 1.0 / config.rate_hz
            self.DeclarePeriodicPublishEvent(period, 0.0, self._publisher(config.name, port, period))

    def _publisher(self, name: str, port, period: float):
        def publish(context) -> None:
            t = context.get_time()
            video = self.files[name]
            if t < 0.5 * period or name in self.errors:
                return
            try:
                video.add(port.Eval(context).data[:, :, :3], t - period)
            except VideoError as error:
                self.errors[name] = str(error)
                print(
                    f"drake-baxter: warning: {error}; the run goes on without this video", file=sys.stderr, flush=True
                )

        return publish

    def close(self) -> list[Path]:
        """Closes every video that did not fail (renaming each to its name); returns the finished files."""
        done = []
        for name, video in self.files.items():
            if name in self.errors:
                continue
            try:
                done.append(video.close())
            except VideoError as error:
                self.errors[name] = str(error)
        return done

    def abandon(self) -> None:
        for video in self.files.values():
            video.abandon()
