"""Compares two trees of run folders (``simulate`` / ``task`` outputs): is every log array and every
summary.json / task.json value of the first tree the same, bit for bit, in the second?

What the second tree adds (new arrays, new summary fields) is listed, not counted as a difference;
wall-clock fields are skipped. Used to show a change leaves what a user sees unchanged (issue 21).

    bash tools/make_reference_runs.sh OLD_CHECKOUT out/before
    bash tools/make_reference_runs.sh .            out/after
    python tools/compare_runs.py out/before out/after
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

#: Wall-clock fields: they differ from run to run of the same code.
WALL_CLOCK_KEYS = {
    "wall_time_s",
    "real_time_factor",
    "started",
    "finished",
    "elapsed_s",
    "wall_s",
    "realtime_factor",
    "realtime_rate",
}


def json_differences(a, b, path: str = "") -> list[str]:
    """Where ``b`` differs from ``a`` (NaN equal to NaN), skipping wall-clock keys; keys only ``b`` has are fine."""
    if isinstance(a, dict):
        if not isinstance(b, dict):
            return [f"{path or '/'}: not an object"]
        found = []
        for key, value in a.items():
            if key in WALL_CLOCK_KEYS:
                continue
            if key not in b:
                found.append(f"{path}/{key}: missing")
            else:
                found += json_differences(value, b[key], f"{path}/{key}")
        return found
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return []
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def compare(before: Path, after: Path) -> tuple[list[str], list[str]]:
    """(differences, additions) of the run folders under ``after`` against those under ``before``."""
    differences, additions = [], []
    for log in sorted(before.glob("*/log.npz")):
        run = log.parent.name
        other = after / log.relative_to(before)
        if not other.is_file():
            differences.append(f"{run}: no log.npz")
            continue
        with np.load(log) as a, np.load(other) as b:
            additions += [f"{run}: array {key}" for key in sorted(set(b.files) - set(a.files))]
            for key in a.files:
                if key not in b.files:
                    differences.append(f"{run}: array {key} missing")
                elif a[key].shape != b[key].shape or a[key].tobytes() != b[key].tobytes():
                    differences.append(f"{run}: array {key} differs")
        for name in ("summary.json", "task.json"):
            if (log.parent / name).is_file():
                old = json.loads((log.parent / name).read_text())
                new = json.loads((other.parent / name).read_text()) if (other.parent / name).is_file() else None
                differences += [f"{run}/{name}{where}" for where in json_differences(old, new)]
    return differences, additions


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    args = parser.parse_args(argv)
    if not any(args.before.glob("*/log.npz")):
        print(f"compare_runs: no run folders (*/log.npz) in {args.before}", file=sys.stderr)
        return 2
    differences, additions = compare(args.before, args.after)
    for line in additions:
        print("added:", line)
    for line in differences:
        print("DIFFERS:", line)
    print("identical where the first tree has a value" if not differences else f"{len(differences)} differences")
    return 1 if differences else 0


if __name__ == "__main__":
    sys.exit(main())
