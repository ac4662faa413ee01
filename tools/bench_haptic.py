"""Micro-benchmark of HapticSource: wall time per simulated second of one source.

Each case simulates a small diagram: one HapticSource at 1 kHz whose twist and stamp are
pulled at 100 Hz by zero-order holds (the planner's rate), whose rendered force is logged
at 100 Hz, and whose force input is a constant. The same diagram with constant sources in
place of the HapticSource is the baseline; the reported cost is the difference, divided by
the simulated duration [ms of wall time per simulated second]. The best of ``--repeats``
runs is kept, each on a freshly built diagram (so the precomputed path pays for computing
its command blocks).

Cases:
    per_tick: a stylus without ``sample_many`` (a live device, readings tabulated so that
        they cost nothing): periodic update at 1 kHz.
    precomputed: a ScriptedStylus, force rendering at 1 kHz (the constructor default).
    precomputed_force_100hz: a ScriptedStylus, force rendering at 100 Hz.

Run from the project root:  python tools/bench_haptic.py [--duration 10] [--repeats 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder  # noqa: E402
from pydrake.systems.primitives import (  # noqa: E402
    ConstantVectorSource,
    VectorLogSink,
    ZeroOrderHold,
)

from drake_baxter.devices.stylus import ScriptedStylus, StylusSample  # noqa: E402
from drake_baxter.systems.haptic_source import BatchedHapticSource, HapticSource  # noqa: E402

RATE_HZ = 1000.0
CONSUMER_PERIOD_S = 0.01


class LiveStylus:
    """A stylus with ``sample(t)`` only, as a live driver, whose readings cost next to
    nothing: those of a ScriptedStylus on the device ticks, tabulated in advance, so that
    the per-tick case measures HapticSource alone."""

    def __init__(self, stylus: ScriptedStylus, duration_s: float, rate_hz: float = RATE_HZ):
        self._rate_hz = rate_hz
        times = np.arange(int(duration_s * rate_hz) + 2) / rate_hz
        self._samples = [StylusSample(*reading) for reading in zip(*stylus.sample_many(times))]

    def sample(self, t):
        return self._samples[round(t * self._rate_hz)]


def bench_stylus(duration_s: float) -> ScriptedStylus:
    """A script that keeps the clutch held (the costly case), with a re-clutch each second."""
    times = np.arange(0.0, duration_s + 0.5, 0.25)
    keyframes = [
        (
            t,
            [0.03 * np.sin(t), 0.02 * np.cos(1.3 * t), 0.01 * np.sin(0.7 * t)],
            [0.2 * np.sin(t), 0.1 * np.cos(t), 0.3 * np.sin(0.5 * t)],
        )
        for t in times
    ]
    buttons = []
    for second in range(int(duration_s) + 1):
        buttons += [
            (second + 0.01, 1, True),
            (second + 0.9, 1, False),
            (second + 0.5, 2, True),
            (second + 0.6, 2, False),
        ]
    buttons.sort(key=lambda event: event[0])
    return ScriptedStylus(keyframes, buttons)


def _simulate(make_source, duration_s: float) -> float:
    builder = DiagramBuilder()
    force = builder.AddSystem(ConstantVectorSource([0.2, -0.1, 0.3]))
    if make_source is None:
        twist = builder.AddSystem(ConstantVectorSource(np.zeros(6))).get_output_port()
        stamp = builder.AddSystem(ConstantVectorSource(np.zeros(1))).get_output_port()
        rendered = force.get_output_port()
    else:
        haptic = builder.AddSystem(make_source())
        builder.Connect(force.get_output_port(), haptic.GetInputPort("force_W"))
        twist = haptic.GetOutputPort("twist_command")
        stamp = haptic.GetOutputPort("command_stamp")
        rendered = haptic.GetOutputPort("rendered_force")
    for port in (twist, stamp):
        hold = builder.AddSystem(ZeroOrderHold(CONSUMER_PERIOD_S, port.size()))
        builder.Connect(port, hold.get_input_port())
    log = builder.AddSystem(VectorLogSink(3, CONSUMER_PERIOD_S))
    builder.Connect(rendered, log.get_input_port())
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration_s)
    return time.perf_counter() - start


def cost_ms_per_simulated_s(make_source, duration_s: float, repeats: int) -> float:
    """Wall time [ms] per simulated second that ``make_source()`` adds to the baseline."""
    baseline = min(_simulate(None, duration_s) for _ in range(repeats))
    with_source = min(_simulate(make_source, duration_s) for _ in range(repeats))
    return 1e3 * (with_source - baseline) / duration_s


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per case, best kept")
    args = parser.parse_args(argv)
    stylus = bench_stylus(args.duration)
    cases = {
        "per_tick": lambda: HapticSource(LiveStylus(stylus, args.duration), rate_hz=RATE_HZ),
        "precomputed": lambda: BatchedHapticSource(stylus, rate_hz=RATE_HZ),
        "precomputed_force_100hz": lambda: BatchedHapticSource(
            stylus, rate_hz=RATE_HZ, force_rate_hz=1.0 / CONSUMER_PERIOD_S
        ),
    }
    print(f"HapticSource at {RATE_HZ:g} Hz, {args.duration:g} s simulated, best of {args.repeats}")
    print(f"{'case':<26} {'ms wall / simulated s':>22}")
    for name, make_source in cases.items():
        cost = cost_ms_per_simulated_s(make_source, args.duration, args.repeats)
        print(f"{name:<26} {cost:>22.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
