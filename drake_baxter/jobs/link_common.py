"""What ``robot-server`` and ``operator`` share: addresses, the real-time loop, per-second lines, logs.

Both run a Drake simulator paced at real time (the sockets live outside the Context, so the
two processes meet only in wall time), advanced in short slices so that a lost peer or a signal
is noticed within a slice, and print one line per simulated second.
"""

from __future__ import annotations

import dataclasses
import hashlib
import sys
import time
from dataclasses import dataclass

import numpy as np
from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.errors import ConfigurationError, DrakeBaxterError
from drake_baxter.network.keys import KEY_FILE_ENV, key_from_arguments
from drake_baxter.network.session import SessionConfig
from drake_baxter.network.transport import TransportError, UdpEndpoint, resolve_ipv4

__all__ = [
    "DEFAULT_PORT",
    "LINK_LOG_CHUNK_S",
    "UDP_SILENCE_S",
    "LinkFailure",
    "PacedRun",
    "PacingMonitor",
    "add_key_argument",
    "add_transport_argument",
    "link_security",
    "missed_ticks",
    "parse_address",
    "peer_gone",
    "scenario_fingerprint",
    "sleep_until",
    "warn",
]

#: The robot-server's default port (TCP or UDP).
DEFAULT_PORT = 7600
#: Over UDP there is no connection to lose: a peer that sent no valid frame for this long has gone.
#: Longer than the robot's 0.2 s command timeout plus the hold logged after it, so a killed operator's
#: hold is in the log; far longer than any gap of a live peer (its frames come every 10 ms) [s].
UDP_SILENCE_S = 0.5
#: Simulated seconds between two drains of the log to disk (runs.log): what a SIGKILL can lose [s].
LINK_LOG_CHUNK_S = 1.0
#: Simulated seconds per slice of AdvanceTo: how soon a lost peer or a full run is noticed [s].
SLICE_S = 0.05
#: Falling this far behind real time is worth a warning: the other side's frames then meet a
#: clock that is not the wall clock [s].
BEHIND_WARNING_S = 0.1


class LinkFailure(DrakeBaxterError):
    """The network failed at run time (no peer came, the peer went away): the run did not succeed
    (exit 1), unlike a refused input (exit 2)."""


def parse_address(text: str, what: str, *, allow_any_port: bool = False) -> tuple[str, int]:
    """(host, port) of ``HOST:PORT``, the host an IPv4 address (a name is resolved here);
    ``allow_any_port``: port 0 means any free port (a server). ConfigurationError naming ``what``
    for IPv6, an out-of-range address or port, or a name with no IPv4 address."""
    host, sep, port_text = str(text).strip().rpartition(":")
    example = f"e.g. 127.0.0.1:{DEFAULT_PORT}"
    if host.count(":") or host.startswith("[") or (not sep and str(text).count(":") > 1):
        raise ConfigurationError(f"{what} {text!r}: IPv6 is not supported (the link is IPv4), {example}")
    if not sep or not host or not port_text:
        raise ConfigurationError(f"{what} {text!r}: expected HOST:PORT, {example}")
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigurationError(f"{what} {text!r}: the port must be a whole number, {example}") from None
    low = 0 if allow_any_port else 1
    if not low <= port <= 65535:
        raise ConfigurationError(f"{what} {text!r}: the port must be in [{low}, 65535]")
    try:
        host = resolve_ipv4(host, what)
    except TransportError as error:
        raise ConfigurationError(str(error)) from None
    return host, port


def add_key_argument(parser) -> None:
    """The ``--key-file PATH`` option robot-server and operator share."""
    parser.add_argument(
        "--key-file",
        metavar="PATH",
        help=f"the link's pre-shared key, a file only you may read (default: the file "
        f"${KEY_FILE_ENV} names; none: loopback only). Both sides need the same one; "
        "docs/protocol.md says how to make one and what it protects",
    )


def scenario_fingerprint(scenario) -> bytes:
    """SHA-256 of the scenario as YAML with its duration left out (the two sides may run different
    durations; everything else they must share) [32 bytes]."""
    text = yaml_dump_typed(dataclasses.replace(scenario, duration_s=1.0))
    return hashlib.sha256(text.encode("utf-8")).digest()


def link_security(args, scenario) -> SessionConfig:
    """The SessionConfig of a robot-server or operator: the key of ``--key-file`` (or
    $DRAKE_BAXTER_KEY_FILE), the scenario's fingerprint and name."""
    return SessionConfig(
        key=key_from_arguments(getattr(args, "key_file", None)),
        fingerprint=scenario_fingerprint(scenario),
        name=scenario.name,
    )


def add_transport_argument(parser) -> None:
    """The ``--transport tcp|udp`` option robot-server and operator share."""
    parser.add_argument(
        "--transport",
        choices=["tcp", "udp"],
        default="tcp",
        help="tcp (default; the thesis's choice) or udp (newest wins, nothing resent; "
        "docs/protocol.md); both sides must use the same",
    )


def peer_gone(endpoint) -> bool:
    """Whether the peer of ``endpoint`` has gone: a TCP connection lost, or (UDP) no valid frame for
    UDP_SILENCE_S after the first one."""
    if not isinstance(endpoint, UdpEndpoint):
        return endpoint.stats.disconnections > 0
    last = endpoint.last_received_at
    return last is not None and time.monotonic() - last > UDP_SILENCE_S


class PacingMonitor(LeafSystem):
    """Records how late on the wall clock the simulator reaches each of its ticks at ``rate_hz``: a
    discrete update fires once the pacing has let the simulated time reach the tick, so its wall time
    minus (origin + tick time) is the lateness the other process sees the frames of that tick with.

    Memory stays flat however long the run: the lateness goes into a histogram of 0.1 ms bins up to
    10 s (percentiles to 0.1 ms), with its exact maximum, and the count of ticks later than
    ``late_after_s`` (default: one period). The samples live outside the Context (like the sockets):
    one simulation at a time."""

    BIN_S = 1e-4
    BINS = 100_000

    def __init__(self, rate_hz: float, late_after_s: float | None = None):
        super().__init__()
        self.origin: float | None = None  # monotonic wall time of simulated t = 0 [s]
        self.late_after_s = 1.0 / rate_hz if late_after_s is None else late_after_s
        self.histogram = np.zeros(self.BINS + 1, dtype=np.int64)  # the last bin: later than 10 s
        self.ticks = self.late = 0
        self.max_s = -np.inf
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate_hz, 0.0, self._tick)

    def _tick(self, context, discrete_state):
        if self.origin is not None:
            lateness = time.monotonic() - self.origin - context.get_time()
            self.histogram[min(max(int(lateness / self.BIN_S), 0), self.BINS)] += 1
            self.ticks += 1
            self.late += lateness > self.late_after_s
            self.max_s = max(self.max_s, lateness)
        return EventStatus.DidNothing()

    def summary(self) -> dict:
        """Lateness percentiles [s] (p50, p99, to the bin), its maximum, the ticks and the late ones."""
        if not self.ticks:
            return {"p50_s": 0.0, "p99_s": 0.0, "max_s": 0.0, "ticks": 0, "late_ticks": 0}
        cumulative = np.cumsum(self.histogram)
        p50, p99 = (float(np.searchsorted(cumulative, q * self.ticks) * self.BIN_S) for q in (0.5, 0.99))
        return {
            "p50_s": p50,
            "p99_s": p99,
            "max_s": float(self.max_s),
            "ticks": self.ticks,
            "late_ticks": int(self.late),
        }


@dataclass
class PacedRun:
    """A simulator paced at real time, advanced slice by slice; tracks how far it falls behind."""

    simulator: Simulator
    name: str
    command: str
    wall_start: float = 0.0
    #: Largest (wall time since start - simulated time) seen at a slice's end [s].
    max_behind_s: float = 0.0
    #: Largest (wall time since start - simulated time) at a slice's end since take_line_behind [s].
    line_behind_s: float = 0.0
    next_line_s: float = 1.0
    warned: bool = False

    monitor: PacingMonitor | None = None

    @classmethod
    def start(
        cls,
        diagram,
        config,
        name: str,
        command: str,
        set_state=None,
        at: float | None = None,
        monitor: PacingMonitor | None = None,
    ) -> PacedRun:
        """Builds the simulator and starts its clock (Drake's real-time origin is Initialize) now, or
        at the monotonic wall time ``at`` [s]; ``monitor``, the diagram's PacingMonitor, gets that origin."""
        simulator = Simulator(diagram)
        ApplySimulatorConfig(config, simulator)
        simulator.set_target_realtime_rate(1.0)
        if set_state is not None:
            set_state(simulator.get_mutable_context())
        if at is not None:
            sleep_until(at)
        run = cls(simulator, name, command, monitor=monitor)
        run.wall_start = time.monotonic()
        if monitor is not None:
            monitor.origin = run.wall_start
        simulator.Initialize()
        return run

    @property
    def time(self) -> float:
        return self.simulator.get_context().get_time()

    @property
    def wall_s(self) -> float:
        return time.monotonic() - self.wall_start

    def advance(self, until: float) -> None:
        """Advances one slice towards ``until`` [s]."""
        self.simulator.AdvanceTo(min(until, self.time + SLICE_S))
        behind = self.wall_s - self.time
        self.max_behind_s = max(self.max_behind_s, behind)
        self.line_behind_s = max(self.line_behind_s, behind)
        if behind > BEHIND_WARNING_S and not self.warned:
            self.warned = True
            print(
                f"drake-baxter {self.command}: warning: {behind:.2f} s behind real time at t = {self.time:.2f} s "
                "(the machine is too busy): the link's timing is no longer that of a real-time "
                f"{self.name}",
                file=sys.stderr,
                flush=True,
            )

    def line_due(self) -> bool:
        """True once per simulated second (then the caller prints its line)."""
        if self.time + 1e-9 < self.next_line_s:
            return False
        self.next_line_s += 1.0
        return True

    def say(self, text: str) -> None:
        print(f"{self.name} t = {self.time:5.1f} s  {text}", flush=True)

    def take_line_behind(self) -> float:
        """The most it fell behind real time since the last call [s, >= 0]; starts the next count."""
        behind, self.line_behind_s = max(0.0, self.line_behind_s), 0.0
        return behind


def missed_ticks(t: np.ndarray, delivered: np.ndarray, period_s: float) -> int:
    """Receiver ticks between the first and the last delivery that brought nothing new [-], from a
    log of the link's ``delivered_count`` (one count per tick that took a new frame) at times ``t``."""
    changed = np.flatnonzero(np.diff(delivered, prepend=0.0) > 0)
    if changed.size < 2:
        return 0
    ticks = int(round((t[changed[-1]] - t[changed[0]]) / period_s)) + 1
    return max(0, ticks - int(delivered[changed[-1]] - delivered[changed[0]] + 1))


def sleep_until(deadline: float) -> None:
    """Sleeps until the monotonic wall time ``deadline`` [s] (signals still interrupt)."""
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            return
        time.sleep(min(remaining, 0.1))


def warn(command: str, text: str) -> None:
    print(f"drake-baxter {command}: warning: {text}", file=sys.stderr, flush=True)
