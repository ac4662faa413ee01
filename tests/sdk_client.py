"""The Baxter SDK's own client library (../shared/reference/baxter_sdk, release 1.2.0, BSD), importable under Python 3.

The SDK's ``baxter_interface/__init__.py`` imports every module, and ``robot_enable.py`` does not
compile under Python 3 (line 141, ``except OSError, e:``). :func:`sdk_python_path` writes a stand-in
package ``baxter_interface`` whose ``__path__`` is the SDK's own folder (so ``limb``, ``gripper``,
``head``, ``settings`` load from the SDK's files, unchanged) and whose ``__init__`` exports what the
SDK's examples use: Limb, Gripper, Head, Navigator, DigitalIO, CHECK_VERSION, and RobotEnable compiled
from the SDK's robot_enable.py with that one clause rewritten as ``except OSError as e:`` (the only
change). It also gives Python 3's ``operator`` module the Python 2 name ``div`` (``truediv``, what
Python 2's ``div`` did on floats), which joint_trajectory_file_playback.py calls (line 228,
``max(map(operator.div, diffs, dflt_vel))``): the example's file stays unchanged. And on simulated
time (``/use_sim_time``, fake-baxter's /clock) it makes ``rospy.init_node`` return once the first
/clock message has come (roscpp's ``ros::Time::waitForValid``; rospy has none): rospy reads time 0
until then, so the SDK's first ``wait_for`` (its deadline computed at time 0) would expire at the
first clock message (the simulation's time, long past 1 s) before the data it waits for arrives.
Nothing of the SDK is copied into the project.
"""

import os
from pathlib import Path

from drake_baxter.ros import messages

SDK = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "baxter_sdk"
SDK_SRC = SDK / "src"
EXAMPLES = SDK / "examples" / "scripts"

_INIT = '''"""Stand-in for the Baxter SDK's baxter_interface/__init__.py (tests/sdk_client.py says why)."""
__path__ = [{sdk!r}]
import types as _types
from baxter_interface import settings
from baxter_interface.settings import (JOINT_ANGLE_TOLERANCE, HEAD_PAN_ANGLE_TOLERANCE, SDK_VERSION, CHECK_VERSION,
                                       VERSIONS_SDK2ROBOT, VERSIONS_SDK2GRIPPER)
from baxter_interface.limb import Limb
from baxter_interface.gripper import Gripper
from baxter_interface.head import Head
from baxter_interface.digital_io import DigitalIO
from baxter_interface.navigator import Navigator
import operator as _operator
if not hasattr(_operator, "div"):  # Python 2's name, used by joint_trajectory_file_playback.py
    _operator.div = _operator.truediv
_path = __path__[0] + "/robot_enable.py"
robot_enable = _types.ModuleType("baxter_interface.robot_enable")
robot_enable.__file__ = _path
import sys as _sys
_sys.modules["baxter_interface.robot_enable"] = robot_enable
with open(_path) as _file:
    exec(compile(_file.read().replace("except OSError, e:", "except OSError as e:"), _path, "exec"),
         robot_enable.__dict__)
RobotEnable = robot_enable.RobotEnable
import rospy as _rospy
import time as _time
_init_node = _rospy.init_node
def _init_node_on_valid_time(*args, **kwargs):
    _init_node(*args, **kwargs)
    if _rospy.get_param("/use_sim_time", False):  # wait for the first /clock (ros::Time::waitForValid)
        end = _time.monotonic() + 30.0
        while _rospy.get_rostime().is_zero() and _time.monotonic() < end:
            _time.sleep(0.01)
_rospy.init_node = _init_node_on_valid_time
'''


def available() -> bool:
    return (SDK_SRC / "baxter_interface" / "limb.py").is_file()


def sdk_python_path(folder: Path) -> str:
    """A PYTHONPATH (os.pathsep-joined) under which ``import baxter_interface`` gives the SDK's
    classes, with our generated baxter_core_msgs and Debian's rospy; the stand-in is written into
    ``folder``."""
    package = Path(folder) / "baxter_interface"
    package.mkdir(parents=True, exist_ok=True)
    (package / "__init__.py").write_text(_INIT.format(sdk=str((SDK_SRC / "baxter_interface").resolve())))
    generated = messages.generate_python()
    return os.pathsep.join([str(folder), str(SDK_SRC.resolve()), str(messages.DEBIAN_DIST_PACKAGES), str(generated)])
