"""The Phantom Omni's ROS 1 driver as a Stylus, and the force feedback published back to it.

The driver (package ``omni_common`` of fsuarez6/phantom_omni, node ``omni_state``, with its
``omni_msgs``; read from its source, ``docs/ros.md`` says where) publishes per device, under the
device's prefix (``dual_phantom.launch`` starts two under ``/left_device/phantom`` and
``/right_device/phantom``):

- ``PREFIX/pose`` (geometry_msgs/PoseStamped): the stylus tip in the driver's frame P, in **metres**
  with the driver's default ``~units`` mm (it divides by 1000 before publishing; other ``~units``
  scale it, hence :attr:`OmniRosConfig.position_scale`). P is the OpenHaptics device frame D
  (x right, y up, z towards the operator) turned to z up: x_P = x_D, y_P = -z_D, z_P = y_D.
- ``PREFIX/button`` (omni_msgs/OmniButtonEvent), **on each change only**: grey = button 1 (our
  clutch), white = button 2 (our gripper toggle). A button state therefore never goes stale; the
  pose stream says whether the device is alive.
- it subscribes to ``PREFIX/force_feedback`` (omni_msgs/OmniFeedback): ``force`` [N] in P (it maps it
  back to D before rendering), and ``position``, where it holds the stylus when the white and grey
  buttons lock it (we send the current tip position, so a lock holds it in place). The driver keeps
  rendering the last force it got, so the operator sends zero when it stops.

:class:`OmniRosStylus` turns one device's topics into ``sample(t) -> StylusSample`` in D: a pose
message with a non-finite entry, a quaternion far from unit length, or a position no Omni can reach
(more than :data:`MAX_REACH_M` from the workspace centre: a units mistake, mm read as m) is refused
and counted; the stylus keeps the last good pose. A pose older than ``stale_s`` (the planner's
command timeout) reads with both buttons released, so the clutch lets go and the arm holds; NaN
never reaches the HapticSource. The orientation is taken as the stylus's in P
(R_DS = R_DP R_PS): a constant offset on the stylus side, as the driver applies, does not change the
command, which depends only on R_DS R_DZ^T (numerics/haptics.py).
"""

from __future__ import annotations

import collections
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.devices.stylus import StylusSample
from drake_baxter.errors import ConfigurationError
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros import messages
from drake_baxter.ros.messages import RosInputGuard, RosMessageError
from drake_baxter.validation import parse_list, positive_finite

__all__ = [
    "DEFAULT_PREFIXES",
    "MAX_REACH_M",
    "R_DP_DRIVER",
    "OmniFeedbackPublisher",
    "OmniRosConfig",
    "OmniRosStylus",
    "connect_omni_ros",
    "parse_prefixes",
    "pose_in_device_frame",
]

#: Where the driver's dual launch puts the two devices.
DEFAULT_PREFIXES = {"right": "/right_device/phantom", "left": "/left_device/phantom"}
#: The driver's frame P in the device frame D: v_D = R_DP v_P (x_P = x_D, y_P = -z_D, z_P = y_D).
R_DP_DRIVER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
#: No Phantom Omni's stylus tip gets this far from its workspace centre [m].
MAX_REACH_M = 0.3
#: Without any pose this long after the first sample, say so once [s].
_SILENT_WARNING_S = 1.0
#: A pose quaternion this far from unit norm is not a pose.
_QUATERNION_NORM_TOLERANCE = 1e-3


@dataclass
class OmniRosConfig:
    """How the Omni driver's topics map onto our stylus (defaults: the driver's, module docstring)."""

    #: side -> the device's topic prefix.
    prefixes: dict = field(default_factory=lambda: dict(DEFAULT_PREFIXES))
    #: metres per unit of the published position (1: the driver's default ~units mm).
    position_scale: float = 1.0
    #: v_D = R_DP v_P for positions, orientations and forces.
    R_DP: np.ndarray = field(default_factory=lambda: R_DP_DRIVER.copy())


def parse_prefixes(text: str, sides) -> dict[str, str]:
    """``right=/a/phantom,left=/b/phantom`` -> {side: prefix} for ``sides`` (defaults for the rest)."""
    prefixes = {side: DEFAULT_PREFIXES[side] for side in sides}
    items = parse_list(text, "--omni-topics") if text.strip() else []  # "": the defaults
    given = [item.partition("=")[0] for item in items]
    if len(set(given)) != len(given):
        raise ConfigurationError(f"--omni-topics {text!r}: an arm is given more than once")
    for item in items:
        side, sep, prefix = item.partition("=")
        if not sep or side not in spec.SIDES or not prefix.startswith("/") or prefix.endswith("/"):
            raise ConfigurationError(
                f"--omni-topics {text!r}: expected SIDE=/PREFIX pairs, e.g. "
                "right=/right_device/phantom,left=/left_device/phantom"
            )
        prefixes[side] = prefix
    return prefixes


def pose_in_device_frame(message, config: OmniRosConfig) -> tuple[np.ndarray, np.ndarray]:
    """(p_DS_D [m], R_DS) of a geometry_msgs/PoseStamped from the driver; RosMessageError if it is
    not a pose a Phantom Omni can be in."""
    position, orientation = message.pose.position, message.pose.orientation
    p_P = np.array([position.x, position.y, position.z]) * config.position_scale
    wxyz = np.array([orientation.w, orientation.x, orientation.y, orientation.z])
    if not (np.all(np.isfinite(p_P)) and np.all(np.isfinite(wxyz))):
        raise RosMessageError("non_finite", f"pose {p_P.tolist()}, {wxyz.tolist()} is not finite")
    with np.errstate(over="ignore"):  # a huge entry is refused below, as an infinite norm
        norm, reach = np.linalg.norm(wxyz), np.linalg.norm(p_P)
    if not abs(norm - 1.0) <= _QUATERNION_NORM_TOLERANCE:
        raise RosMessageError("bad_value", f"pose quaternion {wxyz.tolist()} is not of unit length")
    if not reach <= MAX_REACH_M:
        raise RosMessageError(
            "out_of_reach",
            f"stylus {reach:.3f} m from the workspace centre "
            "(is the driver's ~units mm? else set --omni-position-scale)",
        )
    R_PS = Quaternion(wxyz / norm).rotation()
    return config.R_DP @ p_P, config.R_DP @ R_PS


class OmniRosStylus:
    """One Omni over its driver's topics, as a :class:`~drake_baxter.devices.stylus.Stylus` (module
    docstring). ``on_pose`` and ``on_buttons`` are the rospy callbacks; ``rejects`` counts the refused
    messages by reason; ``stale_episodes`` counts the times the pose stream stopped."""

    def __init__(self, side: str, config: OmniRosConfig, *, stale_s: float, clock=time.monotonic):
        self.side = spec.check_side(side)
        self.config = config
        self.stale_s = positive_finite(stale_s, "stale_s")
        self._clock = clock
        self._lock = threading.Lock()
        self._guard = RosInputGuard(side)
        self._rejects: collections.Counter = collections.Counter()
        self._pose: tuple[np.ndarray, np.ndarray, float] | None = None  # p_DS_D, R_DS, arrival
        self._buttons = (False, False)
        self._stale = False
        self.stale_episodes = 0
        self._first_sample: float | None = None  # clock time of the first sample asked for
        self._told_silent = False

    @property
    def rejects(self) -> dict[str, int]:
        with self._lock:
            return dict(self._rejects + self._guard.rejects)

    def on_pose(self, message) -> None:
        try:
            p, R = pose_in_device_frame(message, self.config)
        except RosMessageError as error:
            with self._lock:
                self._rejects[error.reason] += 1
            return
        with self._lock:
            self._pose = (p, R, self._clock())

    def on_buttons(self, message) -> None:
        with self._lock:
            buttons = self._guard.buttons(message)
            if buttons is not None:
                self._buttons = buttons

    def tip_position_P(self) -> np.ndarray:
        """The newest good tip position in the driver's frame and units (zeros before any)."""
        with self._lock:
            p = np.zeros(3) if self._pose is None else self._pose[0]
        return self.config.R_DP.T @ p / self.config.position_scale

    def sample(self, t: float) -> StylusSample:
        with self._lock:
            pose, buttons, now = self._pose, self._buttons, self._clock()
        if pose is None:
            self._first_sample = now if self._first_sample is None else self._first_sample
            if not self._told_silent and now - self._first_sample > _SILENT_WARNING_S:
                self._told_silent = True
                print(
                    f"drake-baxter: no pose from the {self.side} Omni on {self.config.prefixes[self.side]}/pose "
                    f"after {_SILENT_WARNING_S:g} s: is its driver running (rostopic list)? The arm holds",
                    file=sys.stderr,
                    flush=True,
                )
            return StylusSample(np.zeros(3), np.eye(3), False, False)
        p, R, arrival = pose
        if now - arrival > self.stale_s:
            if not self._stale:
                self._stale = True
                self.stale_episodes += 1
                print(
                    f"drake-baxter: the {self.side} Omni's pose is {now - arrival:.2f} s old (t = {t:.2f} s): "
                    "clutch released, the arm holds",
                    file=sys.stderr,
                    flush=True,
                )
            return StylusSample(p, R, False, False)
        if self._stale:
            self._stale = False
            print(
                f"drake-baxter: the {self.side} Omni's pose flows again at t = {t:.2f} s; press the clutch to move",
                file=sys.stderr,
                flush=True,
            )
        return StylusSample(p, R, *buttons)


class OmniFeedbackPublisher(LeafSystem):
    """Publishes each arm's ``{side}.rendered_force`` (3, N, in D: what the HapticSource renders, within
    the Omni's limits) to its device at ``rate_hz``, turned to P, with the stylus's current position;
    a non-finite force (none is expected) is sent as zero and counted in ``non_finite``.
    ``publish(side, message)`` sends; :meth:`release` sends zero force to every device."""

    def __init__(self, styluses: dict[str, OmniRosStylus], publish, *, rate_hz: float):
        super().__init__()
        self._styluses, self._publish = styluses, publish
        self.non_finite = 0
        self._inputs = {side: self.DeclareVectorInputPort(f"{side}.rendered_force", 3) for side in styluses}
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(rate_hz, "rate_hz"), 0.0, self._send)

    def _message(self, side: str, force_D: np.ndarray):
        if not np.all(np.isfinite(force_D)):
            self.non_finite += 1
            force_D = np.zeros(3)
        stylus = self._styluses[side]
        return messages.omni_feedback(stylus.config.R_DP.T @ force_D, stylus.tip_position_P())

    def _send(self, context):
        for side, port in self._inputs.items():
            self._publish(side, self._message(side, port.Eval(context)))
        return EventStatus.Succeeded()

    def release(self) -> None:
        for side in self._styluses:
            self._publish(side, self._message(side, np.zeros(3)))


def connect_omni_ros(config: OmniRosConfig, sides, rospy, *, stale_s: float) -> tuple[dict, callable]:
    """Subscribes to each side's device topics and advertises its force feedback; returns
    ({side: OmniRosStylus}, make_feedback(rate_hz) -> OmniFeedbackPublisher)."""
    messages.ensure_ros_python(("geometry_msgs",))
    from geometry_msgs.msg import PoseStamped

    styluses, publishers = {}, {}
    Buttons = messages.message_class("omni_msgs/OmniButtonEvent")
    Feedback = messages.message_class("omni_msgs/OmniFeedback")
    for side in sides:
        prefix = config.prefixes[side]
        stylus = styluses[side] = OmniRosStylus(side, config, stale_s=stale_s)
        rospy.Subscriber(f"{prefix}/pose", PoseStamped, stylus.on_pose, queue_size=1, tcp_nodelay=True)
        rospy.Subscriber(f"{prefix}/button", Buttons, stylus.on_buttons, queue_size=10, tcp_nodelay=True)
        publishers[side] = rospy.Publisher(f"{prefix}/force_feedback", Feedback, queue_size=1, tcp_nodelay=True)

    def make_feedback(rate_hz: float) -> OmniFeedbackPublisher:
        return OmniFeedbackPublisher(styluses, lambda side, message: publishers[side].publish(message), rate_hz=rate_hz)

    return styluses, make_feedback
