"""Measures the two-process console in headless chromium (docs/console.md, "The two-process operator"):
``robot-server --cameras`` and ``operator --console --input console`` on 127.0.0.1 with the default
scenario, the page in chromium (nice 10, its group too, as ``bench --console`` starts it), KeyF (the
left arm's clutch) then ``bench --console``'s keys every ``--key-period`` s until the operator's run ends.
Prints (and with ``--json`` writes) the page's key press to ack and frame ages, both sides' real-time
factors and lateness, the CPU each process and the browser used, the load; ``--no-model`` runs the
operator with ``--no-console-model`` (its page then has no 3D view), so ``--alternate N`` runs N pairs,
model and no model in turn.

    PYTHONPATH=$PWD python tools/measure_link_console.py --duration 60 --alternate 2 --json out/link_console.json
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drake_baxter.errors import ConfigurationError, DrakeBaxterError, signals_deferred  # noqa: E402
from drake_baxter.jobs.console_bench import press_keys_while, screenshot_once  # noqa: E402
from drake_baxter.jobs.live_bench import CHROMIUM_ARGS, niced_chromium, wait_for_line  # noqa: E402
from drake_baxter.jobs.process_cpu import CpuSampler  # noqa: E402
from drake_baxter.outputs import check_output_file, write_json  # noqa: E402

#: How long either side may take to start [s] (the renderer's warm-up, Meshcat's page in software).
START_S = 300.0


def _start(argv, work: Path, name: str) -> subprocess.Popen:
    with open(work / f"{name}.out", "w") as out, open(work / f"{name}.err", "w") as err:
        return subprocess.Popen(
            [sys.executable, "-m", "drake_baxter.cli", *argv], stdout=out, stderr=err, start_new_session=True, cwd=ROOT
        )


def measure(seconds: float, key_period_s: float, model: bool, screenshot=None, screenshot_at_s: float = 60.0) -> dict:
    """One session of ``seconds`` simulated seconds; ``model``: the operator's page has its 3D view; with
    ``screenshot`` (a PNG path) the page's screenshot ``screenshot_at_s`` wall seconds after its tiles show."""
    from playwright.sync_api import sync_playwright

    scenario = ["--scenario-text", f"{{duration_s: {seconds:g}}}"]
    with tempfile.TemporaryDirectory(prefix="drake-baxter-link-console.") as folder:
        work = Path(folder)
        robot = _start(
            ["robot-server", "--listen", "127.0.0.1:0", "--cameras", *scenario, "--out", work / "robot"], work, "robot"
        )
        operator = None
        loads, presses = [], 0
        try:
            if not wait_for_line(work / "robot.out", "listening on 127.0.0.1:", robot, START_S):
                raise ConfigurationError(f"the robot-server did not start: {(work / 'robot.err').read_text()[-2000:]}")
            port = re.search(r"listening on 127\.0\.0\.1:(\d+)", (work / "robot.out").read_text()).group(1)
            argv = ["operator", "--connect", f"127.0.0.1:{port}", "--console", "--input", "console", *scenario]
            operator = _start(
                [*argv, *([] if model else ["--no-console-model"]), "--out", work / "operator"], work, "operator"
            )
            if not wait_for_line(work / "operator.out", "console is at ", operator, START_S):
                raise ConfigurationError(f"the operator did not start: {(work / 'operator.err').read_text()[-2000:]}")
            url = re.search(r"console is at (\S+)", (work / "operator.out").read_text()).group(1)
            with sync_playwright() as playwright:
                browser = playwright.chromium.launch(executable_path=niced_chromium(10), args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(url)
                page.wait_for_function("consoleStats.frames.every((n) => n >= 1)", timeout=1000 * START_S)
                page.mouse.click(1100, 700)  # the panel, not the 3D view: the page takes the keys
                page.keyboard.press("KeyF")
                cpu = CpuSampler({"robot": robot.pid, "operator": operator.pid, "here": os.getpid()})
                cpu.sample()
                started = time.time()
                shoot = screenshot_once(page, screenshot, screenshot_at_s)
                presses = press_keys_while(page, operator, key_period_s, cpu, loads, shoot)
                stats = page.evaluate("consoleStats")
                browser.close()
            ended = time.time()
            robot.wait(timeout=60)
        finally:
            for process in (operator, robot):
                if process is not None and process.poll() is None:
                    process.kill()
                    process.wait()
        if operator.returncode != 0 or robot.returncode != 0:
            raise ConfigurationError(
                f"a side failed (operator {operator.returncode}, robot {robot.returncode}): "
                f"{(work / 'operator.err').read_text()[-1500:]} {(work / 'robot.err').read_text()[-1500:]}"
            )
        summaries = {name: json.loads((work / name / "summary.json").read_text()) for name in ("robot", "operator")}
    used = cpu.per_wall_s(until_epoch_s=ended)
    keys, ages = np.array(stats["keyLatencies"], dtype=float), np.array(stats["frameAges"], dtype=float)
    return {
        "model": model,
        "seconds": seconds,
        "presses": presses + 1,
        "acked": len(keys),
        "key_ms_median": float(np.median(keys)) if len(keys) else None,
        "key_ms_p90": float(np.percentile(keys, 90)) if len(keys) else None,
        "frame_age_ms_median": float(np.median(ages)) if len(ages) else None,
        "frame_age_ms_p99": float(np.percentile(ages, 99)) if len(ages) else None,
        "frames_drawn": stats["frames"],
        **{f"{name}_realtime_factor": s["realtime_factor"] for name, s in summaries.items()},
        **{f"{name}_max_behind_s": s["max_behind_real_time_s"] for name, s in summaries.items()},
        "views_sent": summaries["robot"]["views"]["views_sent"],
        "cpu_per_wall_s": {
            "robot": used["robot"],
            "operator": used["operator"],
            "browser": used["here"] - used.get(f"pid:{os.getpid()}", 0.0),
            "measurement": used.get(f"pid:{os.getpid()}", 0.0),
        },
        "pressing_wall_s": ended - started,
        "load_average_1min": loads,
        "cores": os.cpu_count(),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds of each session")
    parser.add_argument("--key-period", type=float, default=0.25, help="wall seconds between key presses")
    parser.add_argument("--no-model", action="store_true", help="the operator without its 3D model")
    parser.add_argument("--alternate", type=int, default=0, metavar="N", help="N pairs: with the model, then without")
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--screenshot", type=Path, help="the first run's page as a PNG here")
    parser.add_argument("--screenshot-at", type=float, default=60.0, help="wall seconds after the tiles show")
    parser.add_argument("--force", action="store_true", help="replace an existing --json or --screenshot file")
    args = parser.parse_args()
    results, interrupted = [], False
    try:
        if not 10.0 <= args.duration <= 600.0 or not 0.05 <= args.key_period <= 5.0 or not 0 <= args.alternate <= 20:
            raise ConfigurationError("--duration in [10, 600] s, --key-period in [0.05, 5] s, --alternate in [0, 20]")
        for path, flag in ((args.json, "--json"), (args.screenshot, "--screenshot")):
            if path is not None:
                check_output_file(path, flag, force=args.force)
        plan = [True, False] * args.alternate if args.alternate else [not args.no_model]
        for i, model in enumerate(plan):
            print(
                f"run {i + 1} of {len(plan)}: {'with' if model else 'without'} the 3D model",
                file=sys.stderr,
                flush=True,
            )
            shot = args.screenshot if i == 0 else None
            results.append(measure(args.duration, args.key_period, model, shot, args.screenshot_at))
            print(json.dumps(results[-1]), flush=True)
    except DrakeBaxterError as error:
        parser.exit(2, f"measure_link_console: error: {error}\n")
    except KeyboardInterrupt:
        print("measure_link_console: interrupted; the finished runs are kept", file=sys.stderr)
        interrupted = True
    if args.json is not None:
        with signals_deferred():
            write_json(args.json, {"runs": results, "interrupted": interrupted}, indent=1)
    return 130 if interrupted else 0


if __name__ == "__main__":
    sys.exit(main())
