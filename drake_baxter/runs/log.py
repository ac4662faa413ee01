"""A run's log streamed to disk in parts while the simulator advances, so memory stays flat.

Without it every VectorLogSink holds the whole run (about 0.3 MB of samples per simulated
second for both arms, more with the sink's spare capacity): an hour of live teleoperation
would take gigabytes. With it the caller advances the simulator in chunks of simulated time
and drains the sinks after each; the sinks then never hold more than one chunk.

**On disk** (one folder, e.g. ``out/log.parts/``):

- ``part-000000.npz``, ``part-000001.npz``, ...: numbered from 0 without gaps, each the samples
  logged since the previous part, with exactly the keys and column layout of ``log.npz``
  (``t`` and ``{side}/{signal}``, every array (n, size), float64; the recomputed signals
  included), compressed. Each part is written atomically (outputs.atomic_path), so a run
  killed at any moment, even with SIGKILL, leaves only whole parts: :func:`read_parts` reads
  them back as one log (``commanded_path`` is not in the parts: it is computed from them).
- after :meth:`ChunkedRunLog.finish`, ``arrays/t.npy`` and ``arrays/{side}/{signal}.npy``: the
  whole run per signal, written part by part, read back memory-mapped.

**API** (``simulate``, ``task`` and ``teleop`` use it through runs.loop.run_logged, which
advances and drains so; a live command can use it alone)::

    run_log = ChunkedRunLog(folder, loggers, derive)  # loggers: side -> stations.arm_log.ArmLogger
    while ...:
        simulator.AdvanceTo(t_next)           # e.g. every LOG_CHUNK_S of simulated time
        run_log.drain(root_context)           # the sinks' samples -> the next part; sinks emptied
    logs = run_log.finish(root_context)       # side -> ArmLog of read-only memory-mapped arrays
    run_log.write_npz(out / "log.npz", extra) # log.npz, streamed from the array files (or all
                                              # outputs: jobs.simulate.write_outputs(..., run_log=run_log))
    del logs; run_log.remove()                # the folder goes; log.npz stays

``derive(side, signals) -> dict`` adds the signals recomputed from logged ones (the robot
side's tool pose and collision feedback, stations.arm_log.robot_side_signals); it is applied
to each part, which gives the same samples as applying it to the whole run (each row depends
on its own sample only). ``drain`` is idempotent: it writes only samples newer than the last
part, so a signal between writing a part and emptying the sinks loses or repeats nothing.

``background=True`` (a live run) moves the deriving and writing of each part to one worker thread,
in order, so a drain stops the simulation only to copy the samples; :meth:`finish` waits for the
parts, and a part that failed (a full disk) raises at the next drain or at finish.

Memory: the sinks hold at most one chunk; ``finish`` and ``write_npz`` hold one part at a time
(plus the ``extra`` arrays); the metrics and plots then read the memory-mapped arrays (plots
draw a long curve's envelope, jobs.plots). ``drake-baxter bench --memory-minutes N`` measures it.
"""

from __future__ import annotations

import re
import shutil
import zipfile
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from drake_baxter.errors import DrakeBaxterError
from drake_baxter.outputs import atomic_path
from drake_baxter.stations.arm_log import ArmLog, ArmLogger

__all__ = ["ChunkedRunLog", "LOG_CHUNK_S", "PARTS_NAME", "RunLogError", "read_parts"]

#: Simulated seconds per part: 400 samples per arm at 200 Hz (about 0.6 MB in memory at most).
LOG_CHUNK_S = 2.0
#: The parts' folder inside a run folder.
PARTS_NAME = "log.parts"

_PART = re.compile(r"part-(\d{6})\.npz")


class RunLogError(DrakeBaxterError, ValueError):
    """A streamed log's folder is missing a part, or a part is truncated, corrupted or inconsistent."""


def _part_name(index: int) -> str:
    return f"part-{index:06d}.npz"


def _read_part(path: Path) -> dict[str, np.ndarray]:
    """A part's arrays, or RunLogError naming the part (a bad zip, a failed checksum, bad shapes)."""
    try:
        with np.load(path, allow_pickle=False) as part:
            arrays = {key: part[key] for key in part.files}
    except Exception as error:  # noqa: BLE001 - whatever a damaged zip, deflate stream or header raises
        raise RunLogError(f"log part {path} is truncated or corrupted ({type(error).__name__}: {error})") from None
    t = arrays.get("t")
    if t is None or t.ndim != 1:
        raise RunLogError(f"log part {path} has no sample times 't'")
    for key, data in arrays.items():
        if data.dtype != np.float64:
            raise RunLogError(f"log part {path}: {key} is {data.dtype}, expected float64")
        if key != "t" and ("/" not in key or data.ndim != 2 or len(data) != len(t)):
            raise RunLogError(
                f"log part {path}: {key} with shape {data.shape} is not a {{side}}/{{signal}} array of {len(t)} samples"
            )
    return arrays


def _part_paths(folder: Path) -> list[Path]:
    """The parts in order, refused unless numbered from 0 without a gap."""
    if not folder.is_dir():
        raise RunLogError(f"{folder} is not a streamed log's folder")
    numbers = sorted(int(match.group(1)) for match in map(_PART.fullmatch, (p.name for p in folder.iterdir())) if match)
    if numbers != list(range(len(numbers))):
        missing = sorted(set(range(numbers[-1] + 1)) - set(numbers)) if numbers else [0]
        raise RunLogError(f"log folder {folder} is missing {_part_name(missing[0])}")
    return [folder / _part_name(i) for i in numbers]


def _iter_parts(folder: Path):
    """Yields each part's arrays in order, checked against the first (same keys and columns, time
    increasing across parts)."""
    first, last_t = None, -np.inf
    for path in _part_paths(folder):
        arrays = _read_part(path)
        layout = {key: data.shape[1:] for key, data in arrays.items()}
        if first is None:
            first = layout
        elif layout != first:
            raise RunLogError(f"log part {path} has other signals or sizes than {_part_name(0)}")
        t = arrays["t"]
        if len(t) and (t[0] <= last_t or np.any(np.diff(t) <= 0)):
            raise RunLogError(f"log part {path}: sample times do not increase from the previous part")
        last_t = t[-1] if len(t) else last_t
        yield arrays


def _as_logs(arrays: dict[str, np.ndarray]) -> dict[str, ArmLog]:
    """log.npz-style arrays (``t``, ``{side}/{signal}``) as ArmLogs, in the keys' order."""
    logs: dict[str, ArmLog] = {}
    for key, data in arrays.items():
        if key != "t":
            side, signal = key.split("/", 1)
            logs.setdefault(side, ArmLog(t=arrays["t"], signals={})).signals[signal] = data
    return logs


def read_parts(folder) -> dict[str, ArmLog]:
    """The log of the parts in ``folder`` (a finished, interrupted or killed run), in memory.

    Raises:
        RunLogError: no part, a missing, truncated or corrupted part, or inconsistent parts.
    """
    parts = list(_iter_parts(Path(folder)))
    if not parts:
        raise RunLogError(f"log folder {folder} holds no part yet")
    return _as_logs({key: np.concatenate([part[key] for part in parts]) for key in parts[0]})


class ChunkedRunLog:
    """Streams the sinks of ``loggers`` (side -> ArmLogger, all at one log rate) into parts in
    ``folder`` (created; it must be new or empty); see the module docstring.

    Args:
        folder: where the parts go. loggers: the arms' loggers (their sinks are emptied by drain).
        derive: ``(side, signals) -> {name: (n, size)}``, signals recomputed from each part's samples.
    """

    def __init__(
        self,
        folder,
        loggers: dict[str, ArmLogger],
        derive: Callable[[str, dict[str, np.ndarray]], dict[str, np.ndarray]] | None = None,
        *,
        background: bool = False,
    ):
        self.folder = Path(folder)
        if self.folder.exists() and any(self.folder.iterdir()):
            raise RunLogError(f"log folder {self.folder} is not empty")
        self.folder.mkdir(parents=True, exist_ok=True)
        self.loggers, self.derive = dict(loggers), derive
        self.parts = 0  # parts written
        self.samples = 0  # samples per arm written
        self._t_end = -np.inf  # time of the newest sample written
        self._arrays: dict[str, Path] | None = None  # after finish: key -> its .npy file
        # background: a live run's parts are derived and written by one worker thread, in order, so a
        # drain holds the simulation for the copy of the samples only (not ~40 ms of recomputing and
        # compressing); finish() and remove() wait for it.
        self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="run-log") if background else None
        self._pending: list = []

    def drain(self, root_context) -> int:
        """Writes what the sinks hold (samples newer than the last part) as the next part and empties
        the sinks; returns the samples per arm written (0 writes nothing)."""
        if self._arrays is not None:
            raise RunLogError(f"log {self.folder} is finished; it takes no more samples")
        self._raise_failed()
        read = {side: logger.signals(root_context, after=self._t_end) for side, logger in self.loggers.items()}
        # A signal inside a simulation step can leave one arm's sink a sample ahead of another's (its
        # publish ran, the other's did not): the log is the samples every arm has; that step's rest goes.
        common = min((len(t_side) for t_side, _ in read.values()), default=0)
        t, taken = None, {}
        for side, (t_side, signals) in read.items():
            if len(t_side) > common + 1:
                raise RunLogError(f"the {side} arm's log has other sample times than the first arm's")
            if t is None:
                t = t_side[:common]
            elif not np.array_equal(t, t_side[:common]):
                raise RunLogError(f"the {side} arm's log has other sample times than the first arm's")
            taken[side] = {name: data[:common] for name, data in signals.items()}
        if t is not None and len(t):
            # Counted once written: a signal inside the write (it leaves no part) leaves the sinks and the
            # count as they were, and the next drain writes that part whole.
            if self._writer is None:
                self._write_part(self.parts, t, taken)
            else:
                self._pending.append(self._writer.submit(self._write_part, self.parts, t, taken))
            self.parts, self.samples, self._t_end = self.parts + 1, self.samples + len(t), float(t[-1])
        for logger in self.loggers.values():
            logger.clear(root_context)
        return 0 if t is None else len(t)

    def _write_part(self, part: int, t: np.ndarray, taken: dict[str, dict[str, np.ndarray]]) -> None:
        arrays = {}
        for side, signals in taken.items():
            if self.derive is not None:
                signals.update(self.derive(side, signals))
            arrays.update({f"{side}/{name}": data for name, data in signals.items()})
        with atomic_path(self.folder / _part_name(part)) as temporary:
            np.savez_compressed(temporary, t=t, **arrays)

    def _raise_failed(self, wait: bool = False) -> None:
        """Re-raises a background part's failure (a full disk) here; with ``wait``, once all are written."""
        pending, self._pending = self._pending, []
        for future in pending:
            if wait or future.done():
                future.result()
            else:
                self._pending.append(future)

    def finish(self, root_context=None) -> dict[str, ArmLog]:
        """Drains the sinks (given ``root_context``), then writes each signal of the whole run into its
        own ``.npy`` file, one part at a time; returns side -> ArmLog of read-only memory-mapped arrays.

        Raises:
            RunLogError: nothing was logged.
        """
        if self._arrays is None:
            if root_context is not None:
                self.drain(root_context)
            self._raise_failed(wait=True)
            if self.parts == 0:
                raise RunLogError(f"log {self.folder} holds no sample")
            self._arrays = self._write_arrays()
        return _as_logs({key: np.load(path, mmap_mode="r") for key, path in self._arrays.items()})

    def _write_arrays(self) -> dict[str, Path]:
        parts = _part_paths(self.folder)
        layout = {key: data.shape[1:] for key, data in _read_part(parts[0]).items()}
        paths = {key: self.folder / "arrays" / f"{key}.npy" for key in layout}
        streams = {}
        try:
            for key, columns in layout.items():
                paths[key].parent.mkdir(parents=True, exist_ok=True)
                streams[key] = open(paths[key], "wb")
                header = {
                    "descr": np.lib.format.dtype_to_descr(np.dtype(np.float64)),
                    "fortran_order": False,
                    "shape": (self.samples, *columns),
                }
                np.lib.format.write_array_header_1_0(streams[key], header)
            for arrays in _iter_parts(self.folder):
                for key, data in arrays.items():
                    streams[key].write(np.ascontiguousarray(data, dtype=np.float64).tobytes())
        finally:
            for stream in streams.values():
                stream.close()
        return paths

    def write_npz(self, path, extra: dict[str, np.ndarray] | None = None) -> Path:
        """``log.npz`` (``t``, ``{side}/{signal}``, then ``extra`` by name), atomically, each signal
        copied from its array file (compressed as numpy.savez_compressed does); after :meth:`finish`."""
        if self._arrays is None:
            raise RunLogError(f"log {self.folder} is not finished: call finish() first")
        with atomic_path(path) as temporary:
            with zipfile.ZipFile(temporary, mode="w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
                for key, source in self._arrays.items():
                    archive.write(source, arcname=f"{key}.npy")
                for key, data in (extra or {}).items():
                    with archive.open(f"{key}.npy", "w", force_zip64=True) as member:
                        np.lib.format.write_array(member, np.asanyarray(data), allow_pickle=False)
        return Path(path)

    def remove(self) -> None:
        """Deletes the folder (parts and arrays); the logs of :meth:`finish` must no longer be used."""
        if self._writer is not None:
            self._writer.shutdown(wait=True)
        shutil.rmtree(self.folder, ignore_errors=True)
