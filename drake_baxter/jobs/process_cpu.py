"""Where a benchmark's CPU goes: each process tree's CPU seconds over a window, read from ``/proc``.

``bench --console`` runs a session, its camera process and a browser on the same cores; whether real
time is possible at all is a budget: the CPU seconds all of them need per simulated second against the
cores there are. :class:`CpuSampler` samples every process's user + system time (``/proc/PID/stat``)
and sums them per named group (a process and its descendants) over the window between its first and
last sample. A process that starts inside the window counts from zero; one that ends counts up to its
last sample (its last moments before exiting are not seen: at most one sampling period of it).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

__all__ = ["CpuSampler", "descendants", "read_proc_stat"]

_TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def read_proc_stat(text: str) -> tuple[int, float]:
    """(parent pid, user + system CPU [s]) from the text of ``/proc/PID/stat``; ValueError if malformed.

    The command name (field 2) is in parentheses and may hold spaces or parentheses itself, so the
    fields are counted from its last ``)``."""
    fields = text[text.rindex(")") + 2 :].split()
    # After the name: state (3), ppid (4), ... utime (14), stime (15), counted from field 3.
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / _TICKS_PER_S


def descendants(root: int, parents: dict[int, int]) -> set[int]:
    """``root`` and every process below it, from a pid -> parent pid map."""
    children: dict[int, list[int]] = {}
    for pid, parent in parents.items():
        children.setdefault(parent, []).append(pid)
    found, stack = set(), [root]
    while stack:
        pid = stack.pop()
        if pid not in found:
            found.add(pid)
            stack.extend(children.get(pid, ()))
    return found


def _processes(proc: Path) -> dict[int, tuple[int, float]]:
    """pid -> (parent pid, CPU [s]) of every process readable now (one that ends meanwhile is skipped)."""
    table = {}
    for entry in proc.iterdir():
        if entry.name.isdigit():
            try:
                table[int(entry.name)] = read_proc_stat((entry / "stat").read_text())
            except (OSError, ValueError, IndexError):
                continue
    return table


class CpuSampler:
    """CPU seconds per wall second of named process groups, from the first sample to a chosen last one.

    ``groups``: name -> root pid; a process belongs to the first group (in order) whose root it is
    under, so a group listed before an enclosing one is taken out of it. Samples are stamped with the
    epoch time, so a window can end where another process says its work ended."""

    def __init__(self, groups: dict[str, int], proc: str | os.PathLike = "/proc"):
        self.groups, self._proc = dict(groups), Path(proc)
        self._samples: list[tuple[float, dict[int, float]]] = []  # (epoch time [s], pid -> CPU [s])
        self._group_of: dict[int, str] = {}

    def sample(self) -> None:
        table = _processes(self._proc)
        parents = {pid: parent for pid, (parent, _) in table.items()}
        members = {name: descendants(root, parents) for name, root in self.groups.items()}
        cpu = {}
        for pid, (_, seconds) in table.items():
            group = next((name for name in self.groups if pid in members[name]), None)
            if group is not None and self._group_of.setdefault(pid, group) == group:
                cpu[pid] = seconds
        self._samples.append((time.time(), cpu))

    def per_wall_s(self, until_epoch_s: float | None = None) -> dict[str, float]:
        """Group name -> CPU seconds per wall second from the first sample to the last one taken at or
        before ``until_epoch_s`` (the last of all without it); also ``"pid:N"`` -> that process's.
        ValueError without two samples some time apart in the window."""
        window = [s for s in self._samples if until_epoch_s is None or s[0] <= until_epoch_s]
        if len(window) < 2 or window[-1][0] <= window[0][0]:
            raise ValueError("CpuSampler: the window needs two samples some time apart")
        (t0, first), (t1, _) = window[0], window[-1]
        last: dict[int, float] = {}
        for _, cpu in window:  # a process that ended inside the window keeps its last reading
            last.update(cpu)
        totals = dict.fromkeys(self.groups, 0.0)
        rates = {}
        for pid, seconds in last.items():
            used = seconds - first.get(pid, 0.0)  # one that started inside the window counts from zero
            totals[self._group_of[pid]] += used
            rates[f"pid:{pid}"] = used / (t1 - t0)
        return {**{name: total / (t1 - t0) for name, total in totals.items()}, **rates}
