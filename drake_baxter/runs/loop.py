"""The logged advance every run of a job shares: step, drain the log every chunk, end on a signal or
a divergence with what was simulated so far.

``simulate`` (jobs/simulate.py), ``task`` (jobs/task.py) and ``teleop`` (jobs/teleop.py) each call
:func:`run_logged` with what differs: how one step advances (a fixed step, or a real-time paced
slice), what runs after each step (a progress bar, the task's judge, the live page's stop button
and status), and what a divergence message names. The loop:

- advances until the simulated time reaches ``end_s`` or ``after_step`` names a reason to stop;
- drains the streamed log (runs.log.ChunkedRunLog) each time ``chunk_s`` more simulated seconds
  have passed, and once more however the loop ends (the sinks then hold at most one chunk);
- turns a signal (SIGINT, SIGTERM: errors.interruption) and a non-finite physics state
  (errors.divergence, one line) into a :class:`RunEnd` the job writes out; any other error is raised.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from drake_baxter.errors import divergence, interruption
from drake_baxter.runs.log import LOG_CHUNK_S, ChunkedRunLog

__all__ = ["RunEnd", "TIME_TOLERANCE_S", "fixed_steps", "run_logged"]

#: A simulated time within this of a boundary (the end, a chunk's end) has reached it [s].
TIME_TOLERANCE_S = 1e-9


@dataclass
class RunEnd:
    """How a logged run ended."""

    t: float  #: the simulated time reached [s]
    wall_s: float  #: wall time from the start (``start``, then the steps) to the last drain [s]
    stopped_by: str | None = None  #: what ``after_step`` returned to stop the run, else None
    signal: KeyboardInterrupt | None = None  #: the signal that stopped it (errors.interruption)
    diverged: str | None = None  #: what went non-finite (errors.divergence's one line), else None

    @property
    def interrupted(self) -> str | None:
        """The name of the signal that stopped the run ("SIGINT", "SIGTERM"), else None."""
        return None if self.signal is None else getattr(self.signal, "signal_name", "SIGINT")


def fixed_steps(simulator, end_s: float, step_s: float) -> Callable[[], float]:
    """An ``advance`` for :func:`run_logged`: each call advances ``simulator`` to the next multiple of
    ``step_s`` [s] (``end_s`` at most) and returns the time reached."""
    step = 0

    def advance() -> float:
        nonlocal step
        step += 1
        simulator.AdvanceTo(min(end_s, step * step_s))
        return simulator.get_context().get_time()

    return advance


def run_logged(
    context,
    advance: Callable[[], float],
    end_s: float,
    run_log: ChunkedRunLog | None,
    *,
    chunk_s: float = LOG_CHUNK_S,
    start: Callable[[], object] | None = None,
    after_step: Callable[[float], str | None] | None = None,
    detail: Callable[[], str] | None = None,
) -> RunEnd:
    """Advances the simulator whose root context is ``context`` to ``end_s`` [s], ``advance()`` one
    step at a time (it returns the time reached), its log streamed into ``run_log`` (None: no log).

    Args:
        chunk_s: simulated seconds between drains of the log.
        start: called first, inside the loop's handling (e.g. ``simulator.Initialize``).
        after_step: called with the time after each step (after its drain); a string it returns
            stops the run (``RunEnd.stopped_by``).
        detail: what a divergence message adds in parentheses (e.g. the judge's far objects).

    Returns:
        the RunEnd: a signal or a divergence is in it, not raised. Any other error is raised (after
        the last drain).
    """
    began = time.perf_counter()
    next_drain, stopped_by, signal, went = chunk_s, None, None, None
    try:
        if start is not None:
            start()
        while context.get_time() < end_s - TIME_TOLERANCE_S:
            t = advance()
            if run_log is not None and t >= next_drain - TIME_TOLERANCE_S:
                run_log.drain(context)
                next_drain += chunk_s
            if after_step is not None:
                stopped_by = after_step(t)
                if stopped_by:
                    break
    except BaseException as error:  # the run so far is a result too: the job writes it
        signal = interruption(error)
        went = divergence(error, context.get_time(), detail() if detail is not None else "")
        if signal is None and went is None:
            raise
    finally:
        # The sinks hold every sample since the last part, up to the step a signal interrupted.
        if run_log is not None:
            run_log.drain(context)
    return RunEnd(context.get_time(), time.perf_counter() - began, stopped_by, signal, went)
