"""Measures the operator's console in headless chromium (docs/console.md, 'Measured'): the measurement
of ``drake-baxter bench --console S`` (drake_baxter/jobs/console_bench.py), printed as JSON, and with
``--screenshot`` the page's screenshot.

    PYTHONPATH=$PWD python tools/measure_console.py --duration 60 --screenshot docs/figures/console.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drake_baxter.jobs.console_bench import bench_console


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds of the session")
    parser.add_argument("--key-period", type=float, default=0.25, help="wall seconds between key presses")
    parser.add_argument("--screenshot", help="write the console's screenshot here (PNG)")
    parser.add_argument(
        "--screenshot-at",
        type=float,
        default=90.0,
        help="wall seconds after the tiles show (the Meshcat view loads slowly in software)",
    )
    parser.add_argument(
        "--every-frame",
        action="store_true",
        help="teleop --console-every-frame: render every camera frame (the gate off)",
    )
    args = parser.parse_args()
    result = bench_console(
        args.duration, args.key_period, args.screenshot, args.screenshot_at, every_frame=args.every_frame
    )
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
