"""How often Drake calls into Python while a diagram simulates: event handlers and output, cache
and other computations of Python systems, counted per simulated second.

Drake's C++ calls into Python from inside a call from Python into pydrake (``AdvanceTo`` at
the top, and every ``Eval`` a Python handler makes). A profile hook keeps the stack of
pending pydrake calls and counts each Python function entered directly from one of them:
those are the dispatches, however deep (an output computed lazily inside another system's
handler counts too). Calls between Python functions cost no dispatch and are not counted.
"""

from __future__ import annotations

import sys
from collections import Counter

from pydrake.systems.analysis import Simulator

__all__ = ["count_dispatches"]


def count_dispatches(simulator: Simulator, duration_s: float) -> dict:
    """Advances ``simulator`` (initialized) by ``duration_s`` [s] counting Drake's calls into Python.

    Returns ``{"per_sim_s": total per simulated second, "by_function": {qualified name: per
    simulated second}}``, the functions sorted by count, most first.
    """
    counts: Counter = Counter()
    pending = []  # frames that are inside a call into pydrake, innermost last

    def profile(frame, event, arg):
        if event == "c_call":
            owner = getattr(arg, "__self__", None)
            module = getattr(arg, "__module__", None) or type(owner).__module__
            pending.append(frame if str(module).startswith("pydrake") else None)
        elif event in ("c_return", "c_exception"):
            if pending:
                pending.pop()
        elif event == "call" and pending and pending[-1] is not None and frame.f_back is pending[-1]:
            code = frame.f_code
            counts[getattr(code, "co_qualname", code.co_name)] += 1

    end = simulator.get_context().get_time() + duration_s
    sys.setprofile(profile)
    try:
        simulator.AdvanceTo(end)
    finally:
        sys.setprofile(None)
    return {
        "per_sim_s": sum(counts.values()) / duration_s,
        "by_function": {name: n / duration_s for name, n in counts.most_common()},
    }
