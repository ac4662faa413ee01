"""ROS 1 messages of the Baxter SDK and the Omni driver: md5sums, generated classes, checked conversions.

ROS 1 refuses a connection whose message md5 differs from the peer's, so our ``.msg`` files (in
``msg/<package>/``, written from the field lists of baxter_core_msgs and omni_msgs, with the
std_msgs and geometry_msgs types they use) must hash exactly like the originals. The hash is
genmsg's (:func:`md5sum`); the Python classes come from genpy (:func:`generate_python`), written at
run time into a cache folder (``build/ros_msgs/`` of a source checkout, else
``~/.cache/drake_baxter/ros_msgs``; ``DRAKE_BAXTER_ROS_CACHE`` overrides), never committed. An
action (``.action``: goal, result, feedback) becomes the seven messages catkin's genaction makes of it
(:func:`expand_action`), written into the same cache (:func:`action_folder`) and hashed and
generated like the others.

genmsg, genpy and rospy are Debian packages (python3-genmsg, python3-genpy, python3-rospy), installed
for the system python3 in ``/usr/lib/python3/dist-packages``; they are pure Python, so
:func:`ensure_ros_python` appends that folder to ``sys.path`` (last, so a virtualenv's own packages
keep priority) when they are not importable otherwise.

Messages coming in from ROS (a joint command, the robot's joint states, the Omni's buttons) go
through :class:`RosInputGuard`: a wrong joint count, missing or repeated joint names, NaN or an
out-of-range value is refused with a :class:`RosMessageError`, counted by reason, and never returned.
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import importlib
import importlib.util
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from drake_baxter.errors import DrakeBaxterError
from drake_baxter.robot.baxter_spec import arm_joint_names, check_side

__all__ = [
    "DEBIAN_DIST_PACKAGES",
    "MSG_ROOT",
    "PACKAGES",
    "RejectCounter",
    "RosInputGuard",
    "RosMessageError",
    "RosUnavailableError",
    "action_folder",
    "action_types",
    "cache_dir",
    "expand_action",
    "ensure_ros_python",
    "full_text",
    "generate_python",
    "joint_command",
    "load_message_classes",
    "md5sum",
    "md5sums",
    "message_class",
    "message_types",
    "omni_feedback",
    "pick_joints",
    "search_path",
    "service_class",
    "service_md5sum",
    "service_types",
]

MSG_ROOT = Path(__file__).resolve().parent / "msg"
#: Our message packages, dependencies first.
PACKAGES = (
    "std_msgs",
    "geometry_msgs",
    "sensor_msgs",
    "actionlib_msgs",
    "trajectory_msgs",
    "baxter_core_msgs",
    "omni_msgs",
    "control_msgs",
)
DEBIAN_DIST_PACKAGES = Path("/usr/lib/python3/dist-packages")
_INSTALL_HINT = (
    "install Debian's ROS Python packages: apt-get install python3-genmsg python3-genpy "
    "python3-rospy python3-std-msgs python3-geometry-msgs python3-sensor-msgs python3-actionlib "
    "python3-actionlib-msgs python3-trajectory-msgs"
)
#: baxter_core_msgs/JointCommand modes.
POSITION_MODE, VELOCITY_MODE, TORQUE_MODE, RAW_POSITION_MODE = 1, 2, 3, 4


class RosUnavailableError(DrakeBaxterError, ImportError):
    """genmsg, genpy or rospy cannot be imported; the message says what to install."""


class RosMessageError(DrakeBaxterError, ValueError):
    """A ROS message that the project refuses; ``reason`` names the check that failed."""

    def __init__(self, reason: str, message: str):
        super().__init__(f"{reason}: {message}")
        self.reason = reason


def ensure_ros_python(modules=("genmsg", "genpy")) -> None:
    """Makes ``modules`` importable, adding Debian's dist-packages at the end of ``sys.path`` if
    needed; RosUnavailableError with the apt line if they are still missing."""
    missing = [name for name in modules if importlib.util.find_spec(name) is None]
    if missing and DEBIAN_DIST_PACKAGES.is_dir() and str(DEBIAN_DIST_PACKAGES) not in sys.path:
        sys.path.append(str(DEBIAN_DIST_PACKAGES))
        importlib.invalidate_caches()
        missing = [name for name in modules if importlib.util.find_spec(name) is None]
    if missing:
        raise RosUnavailableError(f"cannot import {', '.join(missing)}: {_INSTALL_HINT}")


def message_types(root: Path = MSG_ROOT, packages=PACKAGES) -> list[str]:
    """Every "package/Type" defined under ``root`` for ``packages`` (an action's seven included), sorted
    by package, then name."""
    types = []
    for package in packages:
        folder = Path(root) / package
        names = {path.stem for path in folder.glob("*.msg")}
        for action in sorted(folder.glob("*.action")):
            names.update(expand_action(action.stem, action.read_text()))
        types.extend(f"{package}/{name}" for name in sorted(names))
    return types


def action_types(root: Path = MSG_ROOT, packages=PACKAGES) -> list[str]:
    """Every "package/Action" (a ``.action`` file) under ``root``, sorted."""
    return [
        f"{package}/{path.stem}" for package in packages for path in sorted((Path(root) / package).glob("*.action"))
    ]


def expand_action(name: str, text: str) -> dict[str, str]:
    """The seven message definitions of the action ``name`` (its ``.action`` text: goal, result and
    feedback parted by ``---`` lines), as catkin's genaction writes them: {name}Goal, {name}Result,
    {name}Feedback, {name}ActionGoal (header, goal_id, goal), {name}ActionResult and
    {name}ActionFeedback (header, status, result or feedback) and {name}Action (the three)."""
    parts, current = [], []
    for line in text.splitlines():
        if line.strip() == "---":
            parts.append(current)
            current = []
        else:
            current.append(line)
    parts.append(current)
    if len(parts) != 3:
        raise RosMessageError(
            "bad_definition", f"action {name} has {len(parts)} parts, expected goal, result, feedback"
        )
    goal, result, feedback = ("\n".join(part) + "\n" for part in parts)
    return {
        f"{name}Goal": goal,
        f"{name}Result": result,
        f"{name}Feedback": feedback,
        f"{name}ActionGoal": f"Header header\nactionlib_msgs/GoalID goal_id\n{name}Goal goal\n",
        f"{name}ActionResult": f"Header header\nactionlib_msgs/GoalStatus status\n{name}Result result\n",
        f"{name}ActionFeedback": f"Header header\nactionlib_msgs/GoalStatus status\n{name}Feedback feedback\n",
        f"{name}Action": (
            f"{name}ActionGoal action_goal\n{name}ActionResult action_result\n{name}ActionFeedback action_feedback\n"
        ),
    }


def action_folder(root: Path = MSG_ROOT) -> Path | None:
    """A folder holding, per package, the ``.msg`` files of the actions under ``root`` (written once
    per content into the cache), or None when there is no action."""
    actions = sorted(Path(root).glob("*/*.action"))
    if not actions:
        return None
    digest = hashlib.sha256(
        b"".join(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() for path in actions)
    ).hexdigest()[:16]
    target = cache_dir() / "actions" / digest
    if (target / ".complete").is_file():
        return target
    with _written_once(target, f"expanded from the actions under {root}") as staging:
        for path in actions:
            (staging / path.parent.name).mkdir(exist_ok=True)
            for msg_name, msg_text in expand_action(path.stem, path.read_text()).items():
                (staging / path.parent.name / f"{msg_name}.msg").write_text(msg_text)
    return target


@contextlib.contextmanager
def _written_once(target: Path, note: str):
    """A temporary folder beside ``target`` to fill, renamed to ``target`` with a ``.complete`` file
    (``note``) when the block ends without an error: several processes may write it at once, the first
    rename wins and the others' copies are dropped."""
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".writing-", dir=target.parent))
    try:
        yield staging
        (staging / ".complete").write_text(note + "\n")
        try:
            os.rename(staging, target)
        except OSError:
            if not (target / ".complete").is_file():
                raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def service_types(root: Path = MSG_ROOT, packages=PACKAGES) -> list[str]:
    """Every "package/Service" (a ``.srv`` beside the package's ``.msg`` files) under ``root``, sorted."""
    return [f"{package}/{path.stem}" for package in packages for path in sorted((Path(root) / package).glob("*.srv"))]


def search_path(root: Path = MSG_ROOT, overrides: dict | None = None) -> dict[str, list[str]]:
    """genmsg's search path: package -> folders of .msg files; ``overrides`` replaces packages
    (e.g. the reference's baxter_core_msgs with ours for the dependencies)."""
    path = {package: [str(Path(root) / package)] for package in PACKAGES if (Path(root) / package).is_dir()}
    actions = action_folder(root)
    for folder in sorted(actions.iterdir()) if actions is not None else ():
        if folder.is_dir() and folder.name in path:
            path[folder.name].append(str(folder))
    for package, folders in (overrides or {}).items():
        path[package] = [str(folder) for folder in folders]
    return path


def _spec(msg_type: str, path: dict):
    ensure_ros_python()
    import genmsg.msg_loader

    context = genmsg.msg_loader.MsgContext.create_default()
    try:
        spec = genmsg.msg_loader.load_msg_by_type(context, msg_type, path)
        genmsg.msg_loader.load_depends(context, spec, path)
    except (genmsg.msg_loader.MsgNotFound, genmsg.InvalidMsgSpec) as error:
        raise RosMessageError("bad_definition", f"cannot load {msg_type}: {error}") from None
    return context, spec


def md5sum(msg_type: str, path: dict | None = None) -> str:
    """ROS's md5 of ``msg_type`` ("package/Type") as genmsg computes it (comments and whitespace
    dropped, constants first, each nested type replaced by its own md5)."""
    import_path = search_path() if path is None else path
    context, spec = _spec(msg_type, import_path)
    import genmsg.gentools

    return genmsg.gentools.compute_md5(context, spec)


def service_md5sum(srv_type: str, path: dict | None = None) -> str:
    """ROS's md5 of the service ``srv_type`` (request and response texts, as genmsg computes it)."""
    ensure_ros_python()
    import genmsg.gentools
    import genmsg.msg_loader

    import_path = search_path() if path is None else path
    context = genmsg.msg_loader.MsgContext.create_default()
    try:
        spec = genmsg.msg_loader.load_srv_by_type(context, srv_type, import_path)
        genmsg.msg_loader.load_depends(context, spec, import_path)
    except (genmsg.msg_loader.MsgNotFound, genmsg.InvalidMsgSpec) as error:
        raise RosMessageError("bad_definition", f"cannot load {srv_type}: {error}") from None
    return genmsg.gentools.compute_md5(context, spec)


def full_text(msg_type: str, path: dict | None = None) -> str:
    """The definition with every nested type's text appended (what ROS sends as message_definition)."""
    context, spec = _spec(msg_type, search_path() if path is None else path)
    import genmsg.gentools

    return genmsg.gentools.compute_full_text(context, spec)


def md5sums(root: Path = MSG_ROOT, packages=PACKAGES, path: dict | None = None) -> dict[str, str]:
    """{"package/Type": md5} of every message under ``root`` in ``packages``."""
    path = search_path(root) if path is None else path
    return {msg_type: md5sum(msg_type, path) for msg_type in message_types(root, packages)}


def cache_dir() -> Path:
    """Where generated classes go: $DRAKE_BAXTER_ROS_CACHE, a source checkout's build/ros_msgs, or
    ~/.cache/drake_baxter/ros_msgs."""
    override = os.environ.get("DRAKE_BAXTER_ROS_CACHE")
    if override:
        return Path(override)
    checkout = Path(__file__).resolve().parents[2]
    if (checkout / "pyproject.toml").is_file() and os.access(checkout, os.W_OK):
        return checkout / "build" / "ros_msgs"
    return Path.home() / ".cache" / "drake_baxter" / "ros_msgs"


def _digest(root: Path) -> str:
    import genpy

    digest = hashlib.sha256(getattr(genpy, "__version__", "genpy").encode())
    for kind, types in (("msg", message_types(root)), ("srv", service_types(root)), ("action", action_types(root))):
        for msg_type in types:
            package, name = msg_type.split("/")
            source = Path(root) / package / f"{name}.{kind}"
            if source.is_file():  # an action's seven messages are hashed through the action
                digest.update(msg_type.encode() + b"\0" + source.read_bytes())
    return digest.hexdigest()[:16]


def generate_python(out_dir: Path | None = None, root: Path = MSG_ROOT) -> Path:
    """Generates the Python classes of every package under ``root`` with genpy, once per content
    (the folder's name is a hash of the definitions and genpy's version); returns the folder to put
    on ``sys.path``. Safe when several processes generate at once (each writes a temporary folder
    and renames it into place)."""
    ensure_ros_python()
    import genpy.generate_initpy
    import genpy.generator

    base = Path(out_dir) if out_dir is not None else cache_dir()
    target = base / _digest(root)
    if (target / ".complete").is_file():
        return target
    with _written_once(target, "generated by drake_baxter.ros.messages") as staging:
        path = search_path(root)
        for package in PACKAGES:
            files = sorted(str(p) for folder in path.get(package, []) for p in Path(folder).glob("*.msg"))
            if not files:
                continue
            msg_dir = staging / package / "msg"
            code = genpy.generator.MsgGenerator().generate_messages(package, files, str(msg_dir), path)
            if code != 0:
                raise RosMessageError("bad_definition", f"genpy could not generate {package} (see stderr)")
            genpy.generate_initpy.write_modules(str(msg_dir))
            services = sorted(str(p) for p in (Path(root) / package).glob("*.srv"))
            if services:
                srv_dir = staging / package / "srv"
                if genpy.generator.SrvGenerator().generate_messages(package, services, str(srv_dir), path) != 0:
                    raise RosMessageError("bad_definition", f"genpy could not generate {package}'s services")
                genpy.generate_initpy.write_modules(str(srv_dir))
            (staging / package / "__init__.py").write_text("")
    return target


def load_message_classes(out_dir: Path | None = None) -> dict[str, type]:
    """{"package/Type": class} for our messages. Packages already importable (Debian's std_msgs and
    geometry_msgs, or a ROS install's baxter_core_msgs) are used as they are; the generated ones fill
    the gaps. Each class's md5 is checked against ours, so a mismatching installed version fails
    here and not at the first connection."""
    folder = str(generate_python(out_dir))
    if folder not in sys.path:
        sys.path.append(folder)
        importlib.invalidate_caches()
    ours = md5sums()
    classes = {}
    for msg_type, md5 in ours.items():
        package, name = msg_type.split("/")
        cls = getattr(importlib.import_module(f"{package}.msg"), name)
        if cls._md5sum != md5:
            raise RosMessageError(
                "md5_mismatch",
                f"{msg_type} imported from {sys.modules[cls.__module__].__file__} has md5 {cls._md5sum}, ours is {md5}",
            )
        classes[msg_type] = cls
    return classes


_CLASSES: dict[str, type] = {}


def service_class(srv_type: str) -> type:
    """The class of one of our services, e.g. ``service_class("baxter_core_msgs/SolvePositionIK")``
    (generated on first use; its md5 checked against ours)."""
    if srv_type not in service_types():
        raise RosMessageError("unknown_type", f"{srv_type!r} is not one of {service_types()}")
    message_class("baxter_core_msgs/JointCommand")  # generates and puts the folder on sys.path
    package, name = srv_type.split("/")
    cls = getattr(importlib.import_module(f"{package}.srv"), name)
    if cls._md5sum != service_md5sum(srv_type):
        raise RosMessageError(
            "md5_mismatch",
            f"{srv_type} imported from {sys.modules[cls.__module__].__file__} "
            f"has md5 {cls._md5sum}, ours is {service_md5sum(srv_type)}",
        )
    return cls


def message_class(msg_type: str) -> type:
    """The class of one of our message types, e.g. ``message_class("baxter_core_msgs/JointCommand")``
    (generated and checked on first use, then kept)."""
    if not _CLASSES:
        _CLASSES.update(load_message_classes())
    classes = _CLASSES
    if msg_type not in classes:
        raise RosMessageError("unknown_type", f"{msg_type!r} is not one of {sorted(classes)}")
    return classes[msg_type]


def joint_command(side: str, q, mode: int = POSITION_MODE):
    """A baxter_core_msgs/JointCommand for one arm: its seven joint names and ``q`` [rad] (position
    modes); RosMessageError if q is not 7 finite numbers."""
    names = arm_joint_names(check_side(side))
    values = _finite_array(q, "q", len(names))
    if mode not in (POSITION_MODE, VELOCITY_MODE, TORQUE_MODE, RAW_POSITION_MODE):
        raise RosMessageError("bad_mode", f"mode must be 1 to 4, got {mode!r}")
    return message_class("baxter_core_msgs/JointCommand")(mode=mode, command=values.tolist(), names=names)


def omni_feedback(force_N, position_m):
    """An omni_msgs/OmniFeedback: the force to render [N] at ``position_m`` [m]."""
    vector = message_class("geometry_msgs/Vector3")
    force = _finite_array(force_N, "force", 3)
    position = _finite_array(position_m, "position", 3)
    return message_class("omni_msgs/OmniFeedback")(force=vector(*force), position=vector(*position))


def _finite_array(values, name: str, size: int) -> np.ndarray:
    try:
        array = np.array(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise RosMessageError("bad_value", f"{name} must be {size} numbers, got {values!r}") from None
    if array.size != size:
        raise RosMessageError("wrong_count", f"{name} has {array.size} entries, expected {size}")
    if not np.all(np.isfinite(array)):
        raise RosMessageError("non_finite", f"{name} must be finite, got {array.tolist()}")
    return array


def pick_joints(names, values, side: str, what: str) -> np.ndarray:
    """The side's seven joints picked out of (names, values) by name, in Baxter's joint order."""
    names, wanted = list(names), arm_joint_names(side)
    if len(values) != len(names):
        raise RosMessageError("wrong_count", f"{what} has {len(values)} values for {len(names)} names")
    if len(set(names)) != len(names):
        raise RosMessageError("bad_names", f"{what} repeats a joint name: {names}")
    missing = [name for name in wanted if name not in names]
    if missing:
        raise RosMessageError("bad_names", f"{what} lacks {missing} (has {names})")
    picked = np.array([values[names.index(name)] for name in wanted], dtype=float)
    if not np.all(np.isfinite(picked)):
        raise RosMessageError("non_finite", f"{what} has a non-finite {side} joint value: {picked.tolist()}")
    return picked


class RejectCounter:
    """Counts the messages a ROS callback refused, by reason (``rejects``), and those it took."""

    def __init__(self):
        self.rejects: collections.Counter = collections.Counter()
        self.accepted = 0

    @property
    def rejected(self) -> int:
        return sum(self.rejects.values())

    def _guard(self, check, message):
        """``check(message)``, or None with its RosMessageError's reason counted."""
        try:
            value = check(message)
        except RosMessageError as error:
            self.rejects[error.reason] += 1
            return None
        self.accepted += 1
        return value


class RosInputGuard(RejectCounter):
    """Checks messages coming in from ROS for one arm; refused ones are counted in ``rejects``.

    Each method returns the checked value, or None (and counts the reason) for a refused message,
    so a ROS callback can never pass a malformed message on.
    """

    def __init__(self, side: str):
        super().__init__()
        self.side = check_side(side)

    def joint_command(self, message) -> np.ndarray | None:
        """q [rad] of a position-mode baxter_core_msgs/JointCommand for exactly this arm's 7 joints."""

        def check(msg):
            if msg.mode not in (POSITION_MODE, RAW_POSITION_MODE):
                raise RosMessageError("bad_mode", f"only position modes are taken, got mode {msg.mode}")
            if len(msg.names) != 7:
                raise RosMessageError("wrong_count", f"a joint command needs 7 joints, got {len(msg.names)}")
            return pick_joints(msg.names, list(msg.command), self.side, "joint command")

        return self._guard(check, message)

    def joint_state(self, message) -> np.ndarray | None:
        """This arm's 7 measured positions [rad] from a sensor_msgs/JointState (which lists every joint
        of the robot, in any order)."""
        return self._guard(lambda msg: pick_joints(msg.name, list(msg.position), self.side, "joint state"), message)

    def buttons(self, message) -> tuple[bool, bool] | None:
        """(grey, white) pressed from an omni_msgs/OmniButtonEvent (each 0 or 1)."""

        def check(msg):
            values = (msg.grey_button, msg.white_button)
            if any(value not in (0, 1) for value in values):
                raise RosMessageError("bad_value", f"buttons must be 0 or 1, got {values}")
            return bool(values[0]), bool(values[1])

        return self._guard(check, message)

    def feedback_force(self, message) -> np.ndarray | None:
        """The force [N] of an omni_msgs/OmniFeedback, finite."""

        def check(msg):
            force = (msg.force.x, msg.force.y, msg.force.z)
            if not all(math.isfinite(value) for value in force):
                raise RosMessageError("non_finite", f"force must be finite, got {force}")
            return np.array(force)

        return self._guard(check, message)
