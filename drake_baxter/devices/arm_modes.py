"""Dual-arm modes: which arm each live device drives (``teleop --mode``).

- ``independent``: one device per arm.
- ``mirror``: one device drives the first arm; the other follows the mirror image about Baxter's
  sagittal plane (the base frame's x-z plane), so with mirrored start poses the two targets stay
  mirror images.
- ``coupled``: one device moves both grippers as one rigid body (carrying one object with two
  hands); the stylus is shared here and the operator station's CoupledTwist
  (:mod:`drake_baxter.systems.coupled_twist`) turns its twist into both arms' twists.
- ``switch``: one device; the switch key moves it to the other arm, and the idle arm sees its
  clutch released (it holds). The newly driven arm sees the clutch as the device has it: a held
  clutch is a new press there, which zeroes its displacement, so nothing jumps at the switch.

The mapping acts on stylus samples before the HapticSource, so a recording of what each arm's
source sampled (:mod:`drake_baxter.devices.recording`) replays any mode but ``coupled`` with
independent styluses; ``coupled`` replays with the scenario's ``coupled_arms``.
"""

from __future__ import annotations

import numpy as np

from drake_baxter.devices.live_input import stack_samples
from drake_baxter.devices.stylus import StylusSample
from drake_baxter.errors import ConfigurationError

__all__ = [
    "MODES",
    "ArmSwitch",
    "MirroredStylus",
    "device_count",
    "mirror_in_device_frame",
    "mirrored_joint_angles",
    "styluses_for_mode",
]

MODES = ("independent", "mirror", "coupled", "switch")
#: The reflection about Baxter's sagittal plane, in the base frame.
M_B = np.diag([1.0, -1.0, 1.0])
#: Joints whose angle changes sign in the mirror image (the roll joints s0, e0, w0, w2); s1, e1, w1 keep theirs.
_MIRROR_SIGNS = np.array([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])


def mirror_in_device_frame(R_BD: np.ndarray) -> np.ndarray:
    """The sagittal reflection expressed in the device frame D: ``R_BD^T M_B R_BD``."""
    R_BD = np.asarray(R_BD, dtype=float)
    return R_BD.T @ M_B @ R_BD


def mirrored_joint_angles(q: np.ndarray) -> np.ndarray:
    """The other arm's joint angles that put its tool at the mirror image of this arm's pose."""
    return _MIRROR_SIGNS * np.asarray(q, dtype=float)


def device_count(mode: str, sides) -> int:
    """How many devices ``mode`` needs for the driven ``sides``."""
    if mode not in MODES:
        raise ConfigurationError(f"--mode {mode!r}: choose one of {', '.join(MODES)}")
    if mode != "independent" and len(sides) != 2:
        raise ConfigurationError(f"--mode {mode} drives both arms: use --arms both")
    return len(sides) if mode == "independent" else 1


class MirroredStylus:
    """``stylus`` reflected by ``M_D`` (a reflection in D): p -> M p, R -> M R M."""

    def __init__(self, stylus, M_D: np.ndarray):
        self._stylus, self._M = stylus, np.asarray(M_D, dtype=float)
        if callable(getattr(stylus, "sample_many", None)):  # a script stays a script: computed in blocks
            self.sample_many = self._sample_many
        self.live = bool(getattr(stylus, "live", False))

    def _sample_many(self, times):
        p, R, b1, b2 = self._stylus.sample_many(times)
        return p @ self._M.T, self._M @ R @ self._M, b1, b2

    def sample(self, t: float) -> StylusSample:
        sample = self._stylus.sample(t)
        return StylusSample(self._M @ sample.p_DS_D, self._M @ sample.R_DS @ self._M, sample.button1, sample.button2)


class ArmSwitch:
    """One device shared by two arms, driving one at a time; ``stylus(side)`` is each arm's view.

    The device (a LiveStylus) counts the switch key's presses (``presses_at(t)``); an even count
    drives ``sides[0]``."""

    def __init__(self, device_stylus, sides):
        self._device, self._sides = device_stylus, list(sides)
        self._idle_pose = {side: (np.zeros(3), np.eye(3)) for side in self._sides}
        self.switches = 0

    def active(self, t: float) -> str:
        """The arm the device drives at tick ``t``."""
        return self._sides[self._device.presses_at(t) % 2]

    def stylus(self, side: str):
        switch = self

        class _View:
            live = True  # sampled in batches, as the LiveStylus it views

            def sample(self, t: float) -> StylusSample:
                sample = switch._device.sample(t)
                if switch.active(t) == side:
                    switch._idle_pose[side] = (sample.p_DS_D, sample.R_DS)
                    return sample
                p, R = switch._idle_pose[side]
                return StylusSample(p, R, False, False)

            def sample_many(self, times):
                return stack_samples([self.sample(float(t)) for t in np.asarray(times, dtype=float)])

        return _View()


def styluses_for_mode(mode: str, sides, devices, R_BD: np.ndarray) -> dict:
    """Each driven arm's stylus: ``devices`` are the guarded live styluses, ``device_count`` of them
    (independent: in the order of ``sides``)."""
    sides = list(sides)
    if len(devices) != device_count(mode, sides):
        raise ConfigurationError(f"--mode {mode} with arms {sides} needs {device_count(mode, sides)} devices")
    if mode == "independent":
        return dict(zip(sides, devices))
    first, second = sides
    if mode == "mirror":
        return {first: devices[0], second: MirroredStylus(devices[0], mirror_in_device_frame(R_BD))}
    if mode == "coupled":
        return {first: devices[0], second: devices[0]}
    switch = ArmSwitch(devices[0], sides)
    return {side: switch.stylus(side) for side in sides}
