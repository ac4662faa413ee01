"""One exception root for the project, so callers can catch everything we raise.

Every error drake_baxter raises for a bad argument, file, configuration or output path is a
:class:`DrakeBaxterError`; the ``drake-baxter`` command prints it as one line and exits 2.
:class:`Interrupted` is not an error and deliberately not under that root: it stands for
SIGINT or SIGTERM and must pass through every ``except Exception`` on its way out.
"""


class DrakeBaxterError(Exception):
    """Root of every error raised by drake_baxter."""


class ConfigurationError(DrakeBaxterError, ValueError):
    """A parameter, rate, frame, joint or scenario field is invalid."""


class PlantCheckError(ConfigurationError):
    """A scenario value the run's plant refuses (a scene object or obstacle box overlapping something at
    the start, out of reach): checked once, when the robot station builds the plant, where the scenario's
    file name is not known; the command line puts it in front."""


class CommandError(DrakeBaxterError, ValueError):
    """A command (twist, pose, joint vector) is not finite or not well formed."""


class OutputError(DrakeBaxterError):
    """An output path cannot be written, would leave its folder, or would replace a run without --force."""


class SimulationDiverged(DrakeBaxterError):
    """The physics went non-finite (Drake refused a NaN pose): no input's fault, but no result either;
    the command keeps the run so far and says where it went wrong."""


#: What Drake's refusals of a non-finite state say (SceneGraph on a pose, the contact solver on its cost).
_DIVERGED_WORDS = ("non-finite", "NaN")


def divergence(error: BaseException, t: float, detail: str = "") -> str | None:
    """What to say if ``error`` is Drake refusing a non-finite state at simulated time ``t`` (the physics
    diverged; ``detail``: what was seen of it), else None."""
    if not (isinstance(error, RuntimeError) and any(word in str(error) for word in _DIVERGED_WORDS)):
        return None
    seen = f" ({detail})" if detail else ""
    return f"the simulation diverged at t = {t:.3f} s: a body's pose became non-finite{seen}"


class Interrupted(KeyboardInterrupt):
    """SIGINT (Ctrl-C) or SIGTERM arrived: the command stops, keeps what it finished, and exits.

    A KeyboardInterrupt, so ``except Exception`` never swallows it. ``kept`` says what is on
    disk (the command line prints it in its one-line message).
    """

    def __init__(self, signal_name: str = "SIGINT", kept: str = ""):
        super().__init__(signal_name)
        self.signal_name = signal_name
        self.kept = kept


_received: list[str] = []  # the signals the command line's handler has raised since it started


def note_signal(name: str) -> None:
    """Records that the signal ``name`` arrived (the handler calls it before it raises Interrupted)."""
    _received.append(name)


def forget_signals() -> None:
    """Starts a new command with no signal on record."""
    _received.clear()
    _deferred.clear()


_deferring: list[bool] = []  # one entry per open signals_deferred() block
_deferred: list[str] = []  # the signals that arrived inside one


def signals_are_deferred() -> bool:
    """Whether a signal must wait: the command is writing what a run kept (signals_deferred)."""
    return bool(_deferring)


def defer_signal(name: str) -> bool:
    """Records a signal that arrived while signals are deferred (the handler calls it instead of
    raising); True for the first one of the block (the handler says so once)."""
    _received.append(name)
    _deferred.append(name)
    return len(_deferred) == 1


class signals_deferred:
    """A block during which SIGINT and SIGTERM are noted, not raised (the command line's handler asks
    :func:`signals_are_deferred`), so that a run's results, once being written, are written whole: a
    second or third Ctrl-C cannot cut task.json or log.npz short. At the block's end the first
    deferred signal is raised as :class:`Interrupted`, unless an exception is already leaving it.
    SIGKILL still stops at once. ``raise_after=False``: keep them deferred for an enclosing block
    (or a later one) to raise."""

    def __init__(self, raise_after: bool = True):
        self.raise_after = raise_after

    def __enter__(self):
        _deferring.append(True)
        return self

    def __exit__(self, exc_type, exc, tb):
        _deferring.pop()
        if self.raise_after and exc_type is None and not _deferring and _deferred:
            name = _deferred[0]
            _deferred.clear()
            raise Interrupted(name, "the run's files were written whole first")
        return False


def interruption(error: BaseException | None) -> KeyboardInterrupt | None:
    """The signal behind ``error``: itself if it is one, the KeyboardInterrupt a chain of
    SystemErrors carries (a signal raised inside a compiled numba call comes out wrapped so), or,
    once a signal has arrived, any other exception: pybind11 drops a KeyboardInterrupt raised while
    it converts an argument and reports the failed conversion as a TypeError instead."""
    first = error
    while error is not None and not isinstance(error, KeyboardInterrupt):
        if not isinstance(error, SystemError):
            break
        error = error.__cause__ or error.__context__
    if isinstance(error, KeyboardInterrupt):
        return error
    if isinstance(first, Exception) and _received:
        return Interrupted(_received[0])
    return None
