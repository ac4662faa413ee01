"""One rospy node per process, a master that answers before anything waits on it, and a watch on it.

rospy's ``init_node`` blocks until the master answers, and topics already connected keep flowing
after the master dies (ROS 1 connects publishers and subscribers peer to peer). So a bridge here
first asks the master for its pid with a short socket timeout (:func:`check_master`: a dead or
unreachable roscore is one clear error, not a hang), then starts the node without rospy's signal
handlers (the CLI's own Ctrl-C handling stays in charge), and watches the master from a thread
(:class:`MasterWatch`), so that a roscore killed mid-run stops the run with a clear error instead of
leaving it running on connections nobody can re-establish.
"""

from __future__ import annotations

import gc
import http.client
import os
import sys
import threading
import xmlrpc.client

from drake_baxter.errors import DrakeBaxterError
from drake_baxter.ros.messages import ensure_ros_python

__all__ = [
    "MASTER_TIMEOUT_S",
    "MasterWatch",
    "RosMasterError",
    "check_master",
    "master_uri",
    "publishers_of",
    "shutdown",
    "start_node",
]

#: How long one question to the master may take before it counts as unreachable [s].
MASTER_TIMEOUT_S = 2.0
#: How often the watch asks the master whether it is still there [s].
WATCH_PERIOD_S = 0.5


class RosMasterError(DrakeBaxterError):
    """The ROS master cannot be reached (not started, wrong URI, or gone during the run)."""


class _TimeoutTransport(xmlrpc.client.Transport):
    def __init__(self, timeout_s: float):
        super().__init__()
        self._timeout_s = timeout_s

    def make_connection(self, host):
        connection = super().make_connection(host)
        connection.timeout = self._timeout_s
        return connection


def master_uri(uri: str | None = None) -> str:
    """``uri``, else $ROS_MASTER_URI, else ROS's default http://localhost:11311."""
    text = (uri or os.environ.get("ROS_MASTER_URI") or "http://localhost:11311").strip()
    if not text.startswith("http://") or text.count(":") != 2:
        raise RosMasterError(f"--ros-master {text!r}: expected http://HOST:PORT, e.g. http://127.0.0.1:11311")
    return text


def check_master(uri: str, timeout_s: float = MASTER_TIMEOUT_S) -> int:
    """The master's pid; RosMasterError within about ``timeout_s`` if it does not answer."""
    proxy = xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout_s))
    try:
        code, message, pid = proxy.getPid("/drake_baxter")
    except (OSError, http.client.HTTPException, xmlrpc.client.Error) as error:
        raise RosMasterError(
            f"no ROS master answers at {uri} ({error}); start one with `roscore` "
            "or give its address with --ros-master / ROS_MASTER_URI"
        ) from None
    if code != 1:
        raise RosMasterError(f"the ROS master at {uri} refused getPid: {message}")
    return int(pid)


def publishers_of(uri: str, topic: str, timeout_s: float = MASTER_TIMEOUT_S) -> list[str]:
    """The nodes the master at ``uri`` lists as publishing ``topic`` (sorted)."""
    proxy = xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout_s))
    try:
        code, message, (publishers, _, _) = proxy.getSystemState("/drake_baxter")
    except (OSError, http.client.HTTPException, xmlrpc.client.Error) as error:
        raise RosMasterError(f"no ROS master answers at {uri} ({error})") from None
    if code != 1:
        raise RosMasterError(f"the ROS master at {uri} refused getSystemState: {message}")
    return sorted(node for name, nodes in publishers if name == topic for node in nodes)


_NODE_LOCK = threading.Lock()


def start_node(name: str, uri: str | None = None):
    """Starts this process's rospy node (anonymous ``name``) on the master at ``uri`` (checked first)
    and returns the rospy module; a second call in the process returns the running node."""
    uri = master_uri(uri)
    check_master(uri)
    ensure_ros_python(("rospy", "rosgraph", "sensor_msgs", "geometry_msgs"))
    with _NODE_LOCK:
        import rospy

        if not rospy.core.is_initialized():
            os.environ["ROS_MASTER_URI"] = uri
            # disable_signals: our CLI handles SIGINT/SIGTERM; rosout logs stay out of the terminal.
            rospy.init_node(name, anonymous=True, disable_signals=True)
        elif os.environ.get("ROS_MASTER_URI") != uri:
            raise RosMasterError(
                f"this process's ROS node already runs on {os.environ.get('ROS_MASTER_URI')}, not {uri}"
            )
    return rospy


class MasterWatch:
    """Asks the master for its pid every WATCH_PERIOD_S from a daemon thread; :meth:`check` raises
    RosMasterError once it failed to answer (or answered with another pid: a new roscore knows none
    of our topics)."""

    def __init__(self, uri: str, pid: int | None = None):
        self.uri = master_uri(uri)
        self._pid = check_master(self.uri) if pid is None else pid
        self._error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ros-master-watch", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(WATCH_PERIOD_S):
            try:
                pid = check_master(self.uri)
            except RosMasterError as error:
                self._error = f"the ROS master went away during the run: {error}"
                return
            if pid != self._pid:
                self._error = (
                    f"the ROS master at {self.uri} was restarted during the run (pid {self._pid} -> {pid}); "
                    "its topics are gone"
                )
                return

    @property
    def lost(self) -> bool:
        return self._error is not None

    @property
    def error(self) -> str | None:
        """Why the master counts as lost, or None."""
        return self._error

    def check(self) -> None:
        if self._error is not None:
            raise RosMasterError(self._error)

    def close(self) -> None:
        self._stop.set()


def shutdown(reason: str) -> None:
    """Ends this process's rospy node, if one runs, within a bounded time (with the master gone,
    unregistering fails fast)."""
    rospy = sys.modules.get("rospy")
    if rospy is not None and rospy.core.is_initialized() and not rospy.core.is_shutdown():
        done = threading.Thread(target=rospy.signal_shutdown, args=(reason,), daemon=True)
        done.start()
        done.join(timeout=3.0)


MASTER_HELP = "the ROS master (default: $ROS_MASTER_URI, else http://localhost:11311)"


def add_master_argument(parser, when: str = "") -> None:
    """``--ros-master URI``; ``when`` prefixes its help (for example "with --backend ros: ")."""
    parser.add_argument("--ros-master", metavar="URI", help=when + MASTER_HELP)


def run_node(command: str, serve, args) -> int:
    """``serve(args)``'s exit code, or 1 with a one-line error when the ROS master went away; the node is
    shut down either way."""
    try:
        return serve(args)
    except RosMasterError as error:
        print(f"drake-baxter {command}: error: {error}", file=sys.stderr, flush=True)
        return 1
    finally:
        shutdown(f"{command} done")
        # The interpreter's exit would spend ~3 s collecting the heap (Drake, rospy, the ROS message
        # classes): a SIGTERM must end the node at once. Frozen objects are not collected, only freed.
        gc.freeze()
