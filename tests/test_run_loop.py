"""The one logged advance of simulate, task and teleop (runs/loop.py): drains, ends, signals, divergence."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.errors import Interrupted
from drake_baxter.runs.loop import fixed_steps, run_logged


class Clock:
    """A root context's clock, moved by the fake advance below."""

    def __init__(self):
        self.t = 0.0

    def get_time(self):
        return self.t


class Drains:
    """A ChunkedRunLog stand-in recording the times it was drained at."""

    def __init__(self, clock):
        self.clock, self.times = clock, []

    def drain(self, context):
        self.times.append(self.clock.t)


def stepper(clock, step_s, fail_at=None, error=None):
    def advance():
        clock.t = round(clock.t + step_s, 12)
        if fail_at is not None and clock.t >= fail_at:
            raise error
        return clock.t

    return advance


def test_drains_every_chunk_and_once_at_the_end():
    """0.25 s steps to 5 s with 2 s chunks: drains at 2 s, 4 s and the end, and the end time is reached."""
    clock = Clock()
    log = Drains(clock)
    end = run_logged(clock, stepper(clock, 0.25), 5.0, log, chunk_s=2.0)
    assert log.times == [2.0, 4.0, 5.0]
    assert end.t == 5.0 and end.stopped_by is None and end.signal is None and end.diverged is None
    assert end.wall_s >= 0.0


def test_after_step_stops_the_run_with_its_reason():
    """A reason returned after a step ends the loop there, and the log is still drained."""
    clock = Clock()
    log = Drains(clock)
    end = run_logged(
        clock, stepper(clock, 0.5), 10.0, log, chunk_s=2.0, after_step=lambda t: "task done" if t >= 3.0 else None
    )
    assert end.stopped_by == "task done" and end.t == 3.0 and log.times == [2.0, 3.0]


@pytest.mark.parametrize("signal", ["SIGINT", "SIGTERM"])
def test_a_signal_is_returned_with_the_log_drained_to_it(signal):
    """A signal during a step is not raised: the RunEnd names it, and the log is drained at that time."""
    clock = Clock()
    log = Drains(clock)
    end = run_logged(clock, stepper(clock, 0.25, fail_at=1.5, error=Interrupted(signal)), 5.0, log)
    assert end.interrupted == signal and end.t == 1.5 and log.times == [1.5] and end.diverged is None


def test_a_divergence_is_one_line_naming_the_detail():
    """Drake refusing a non-finite state is returned as errors.divergence's one line with the detail."""
    clock = Clock()
    error = RuntimeError("MultibodyPlant's discrete update: the state is not finite (NaN)")
    end = run_logged(
        clock,
        stepper(clock, 0.25, fail_at=0.75, error=error),
        5.0,
        Drains(clock),
        detail=lambda: "the bottle is 40 m away",
    )
    from drake_baxter.errors import divergence

    assert end.diverged == divergence(error, 0.75, "the bottle is 40 m away")
    assert end.diverged is not None and "\n" not in end.diverged and end.signal is None


def test_any_other_error_is_raised_after_the_last_drain():
    """An error that is neither a signal nor a divergence propagates, after the log is drained."""
    clock = Clock()
    log = Drains(clock)
    with pytest.raises(ValueError, match="broken"):
        run_logged(clock, stepper(clock, 0.25, fail_at=0.5, error=ValueError("broken")), 5.0, log)
    assert log.times == [0.5]


def test_fixed_steps_land_on_multiples_of_the_step_and_the_end():
    """fixed_steps advances a Simulator to k * step_s, the last step to the end exactly."""
    simulator = Simulator(ConstantVectorSource(np.zeros(1)))
    advance = fixed_steps(simulator, 1.0, 0.3)
    reached = [advance() for _ in range(4)]
    assert reached == [0.3, 0.6, 3 * 0.3, 1.0]
