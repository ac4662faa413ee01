"""``drake-baxter bench``: speed measured in one run on one machine, reported as ratios.

1. The planner step (forecast solve, weights, weighted solve, safety) of one arm
   at random valid states, against Drake's DoDifferentialInverseKinematics (its
   C++ QP) called from Python on the same states.
2. The default dual-arm diagram's real-time factor, against the bare plant at the
   same step with its desired state held constant (nothing of ours runs), and
   against the same diagram with Drake's DifferentialInverseKinematicsIntegrator.
3. Sweep throughput with one worker and with all cores.
4. Peak resident memory of a 60 s dual-arm simulation with logging.
5. Each chapter 6 task's real-time factor with its simulated operator.
6. The cameras (stations/cameras.py): render cost per camera per frame at the default size and at
   640 x 480, and the default diagram's real-time factor with its three cameras (``--cameras``:
   these alone).
7. The Kinect chain's and the object pose estimator's time per
   frame (bench_kinect).
8. The link's seal per frame (HMAC-SHA256 tag and counter, network/session.py): sealing and
   opening a dual-arm command frame, against encoding and decoding it alone.

``--memory-minutes N`` measures instead (alone) a long streamed run: N simulated minutes of the
default scenario written as ``simulate`` writes them, with the resident memory after each log
drain; the growth from the first drain to the end of the run, and the end step's peak
(log.npz, summary, plots).
"""

from __future__ import annotations

import dataclasses
import hashlib
import hmac
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsParameters,
    DoDifferentialInverseKinematics,
)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_baxter.analysis.dispatch_count import count_dispatches
from drake_baxter.errors import ConfigurationError
from drake_baxter.figures import save_figure
from drake_baxter.jobs.console_bench import bench_console, format_console_table
from drake_baxter.jobs.live_bench import bench_console_gate, bench_live, format_live_table, plot_live
from drake_baxter.jobs.sweep import run_sweep
from drake_baxter.jobs.task import run_task, task_scenario
from drake_baxter.network.protocol import ArmCommand, CommandMessage, decode, encode
from drake_baxter.network.session import SEAL_BYTES, Opener, Sealer
from drake_baxter.numerics.kinematics import BaxterArm
from drake_baxter.numerics.methods import planner_method
from drake_baxter.numerics.planner import PlannerSettings, PlannerState
from drake_baxter.numerics.planner_kernel import CompiledPlanner, resolve_compiled
from drake_baxter.numerics.redundancy import RateResolver, RedundancyParams
from drake_baxter.outputs import check_output_file, write_json
from drake_baxter.perception.kinect_model import kinect_depth
from drake_baxter.perception.object_pose import EstimatorSettings, estimate_boxes, one_blas_thread
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.collision_geometry import (
    filter_self_collision_capsules,
    register_self_collision_capsules,
    self_collision_pairs,
)
from drake_baxter.robot.model import READY_POSE, add_baxter, arm_position_indices
from drake_baxter.ros.round_trip import bench_ros_round_trip, format_ros_table, plot_ros_round_trip
from drake_baxter.runs.log import LOG_CHUNK_S
from drake_baxter.runs.scenario_run import run_scenario
from drake_baxter.scenario import CAMERA_NAMES, CameraConfig, PlannerConfig, SafetyConfig, load_scenario, with_overrides
from drake_baxter.stations.kinect import kinect_model
from drake_baxter.stations.robot import add_robot_plant, held_robot_station, make_robot_station
from drake_baxter.stations.teleop import build_teleop_diagram
from drake_baxter.stations.timing import plan_timing
from drake_baxter.systems.contact_safety import ContactSafety
from drake_baxter.systems.object_pose_estimator import RobotShapes
from drake_baxter.systems.self_collision_avoidance import SelfCollisionAvoidance
from drake_baxter.tasks.catalog import TASKS
from drake_baxter.validation import positive_finite

__all__ = ["run_bench", "format_table"]


def _stats_us(samples_s: list[float]) -> dict:
    us = np.asarray(samples_s) * 1e6
    return {"median": float(np.median(us)), "p95": float(np.percentile(us, 95)), "n": int(len(us))}


def bench_planner_step(n_states: int, seed: int = 0) -> dict:
    """Per-call times of our planner step and of Drake's QP on the same random states.

    Ours is timed three ways: the compiled step the planner system runs (forecast solve,
    weights, weighted solve, safety: planner_kernel.resolve_compiled), the whole compiled tick
    (kinematics, target, step: CompiledPlanner.run on one tick, Python call included), and
    the NumPy reference (redundancy.RateResolver), each called from Python, with the
    teleoperation's default method.
    """
    arm = BaxterArm("right", tool="gripper")
    limits = spec.arm_limits()
    method = PlannerConfig().method
    resolve = RateResolver(limits, method)
    params = RedundancyParams()
    lo, hi = limits.lower, limits.upper
    quarter_span_sq = 0.25 * (hi - lo) ** 2
    out = [np.empty(7), np.empty(7), np.empty(7, dtype=np.int64), np.empty(7)]
    planner = CompiledPlanner(arm, limits, PlannerSettings(method=method), dt=0.001, command_timeout_s=0.2)
    rng = np.random.default_rng(seed)
    margin = 0.05 * (limits.upper - limits.lower)
    states = rng.uniform(limits.lower + margin, limits.upper - margin, size=(n_states, 7))
    twists = rng.normal(scale=[0.1, 0.1, 0.1, 0.3, 0.3, 0.3], size=(n_states, 6))
    dt = 0.01
    drake_params = DifferentialInverseKinematicsParameters(7, 7)
    drake_params.set_time_step(dt)
    drake_params.set_joint_position_limits((limits.lower, limits.upper))
    drake_params.set_joint_velocity_limits((-limits.velocity, limits.velocity))
    compiled, tick, reference, drake = [], [], [], []
    zeros = np.zeros(7)
    clock = time.perf_counter
    weighting, post_filter = planner_method(method).kernel_codes
    for i, (q, twist) in enumerate(zip(states, twists)):
        _, J = arm.fk_and_jacobian(q)
        args = (
            J,
            twist,
            q,
            q,
            dt,
            weighting,
            post_filter,
            lo,
            hi,
            quarter_span_sq,
            limits.velocity,
            params.w0,
            params.k0,
            params.band,
            params.equal_eps,
            params.safety_allow_return,
            *out,
        )
        if i == 0:
            resolve_compiled(*args)  # load the compiled code before timing
        start = clock()
        resolve_compiled(*args)
        compiled.append(clock() - start)
        state = PlannerState.initial(arm, q)
        command = np.concatenate([twist * 0.01, [0.0]])[None, :]
        start = clock()
        planner.run(state, command, 0, 1, 1, 0, q)
        tick.append(clock() - start)
        start = clock()
        resolve(J, twist, q, q, dt)
        reference.append(clock() - start)
        # Drake orders spatial velocity [angular; linear].
        V = np.concatenate([twist[3:], twist[:3]])
        J_drake = np.vstack([J[3:], J[:3]])
        start = clock()
        DoDifferentialInverseKinematics(q, zeros, V, J_drake, drake_params)
        drake.append(clock() - start)
    return {
        "method": method,
        "ours": _stats_us(compiled),
        "ours_tick": _stats_us(tick),
        "ours_numpy": _stats_us(reference),
        "drake_qp": _stats_us(drake),
    }


def _bare_plant(scenario, sources: dict, q0: dict):
    """The scenario's plant alone, built by the robot station's own builder (same step, contact model,
    grippers, obstacles, scene), its arms and grippers driven by ``sources`` (side -> (a system whose
    output is the arm's desired state, one for the gripper's)), the arms at ``q0``; arms without a
    source are held at the ready pose. Returns (initialized simulator, plant, plant context, model instances)."""

    builder = DiagramBuilder()
    held = dataclasses.replace(scenario, arms=[arm for arm in scenario.arms if arm.side in sources])
    plant, _, instances, _ = add_robot_plant(builder, held)
    for side, (arm_source, gripper_source) in sources.items():
        builder.Connect(
            builder.AddSystem(arm_source).get_output_port(), plant.get_desired_state_input_port(instances.arms[side])
        )
        builder.Connect(
            builder.AddSystem(gripper_source).get_output_port(),
            plant.get_desired_state_input_port(instances.grippers[side]),
        )
    simulator = Simulator(builder.Build())
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    for side, q in q0.items():
        plant.SetPositions(context, instances.arms[side], q)
    simulator.Initialize()
    return simulator, plant, context, instances


def _timed_rtf(simulator, duration: float) -> float:
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    return duration / (time.perf_counter() - start)


def _plant_only_rtf(scenario, duration: float) -> float:
    """The bare plant of the scenario with its desired states held at the ready pose."""

    simulator, _, _, _ = _bare_plant(scenario, {}, READY_POSE)
    return _timed_rtf(simulator, duration)


def _plant_replay_rtf(scenario, duration: float) -> tuple[float, float]:
    """The bare plant replaying the desired states one run of ours sent it: the plant's own cost
    for the same motion and contacts. Returns (RTF, max |q_replay - q_ours| at the end [rad]).

    The recording run logs at the plant step (a logger sees the plant's input as the plant
    does at its update), so the replay is the same physics and the same trajectory.
    """

    # The speed governor off: the logged desired_state is then what the plant's PD is sent.

    recorded = with_overrides(
        scenario, log_rate_hz=1.0 / scenario.plant.time_step, safety=SafetyConfig(speed_governor=False)
    )
    logs, _ = run_scenario(recorded, progress=False)
    sources, q0 = {}, dict(READY_POSE)
    for side, log in logs.items():
        sources[side] = tuple(
            TrajectorySource(PiecewisePolynomial.ZeroOrderHold(log.t, log.signals[name].T))
            for name in ("desired_state", "gripper_desired_state")
        )
        q0[side] = log.q[0]
    simulator, plant, context, instances = _bare_plant(scenario, sources, q0)
    rtf = _timed_rtf(simulator, duration)
    deviation = max(
        float(np.max(np.abs(plant.GetPositions(context, instances.arms[side]) - log.q[-1])))
        for side, log in logs.items()
    )
    return rtf, deviation


#: The event handlers of our LeafSystems, by class: the skeleton measurement makes them no-ops.
_HANDLERS = {
    "drake_baxter.systems.forecast_wln_diff_ik.ForecastWLNDiffIK": ("_update",),
    "drake_baxter.systems.forecast_wln_diff_ik.SplitRateForecastWLNDiffIK": ("_follow", "_solve"),
    "drake_baxter.systems.forecast_wln_diff_ik.BatchedForecastWLNDiffIK": ("_commit", "_calc_pending"),
    "drake_baxter.systems.rate_mismatch_delay.RateMismatchDelay": ("_send", "_receive", "_send_at_start"),
    "drake_baxter.systems.safety_saturation.SafetySaturation": ("_update",),
    "drake_baxter.systems.haptic_source.HapticSourceBase": ("_update_force",),
    "drake_baxter.systems.haptic_source.HapticSource": ("_update_stylus",),
    "drake_baxter.systems.self_collision_avoidance.SelfCollisionAvoidance": ("_update",),
    "drake_baxter.systems.joint_speed_governor.JointSpeedGovernor": ("_update",),
}


def _skeleton_rtf(duration: float) -> float:
    """The default diagram with every event handler of ours doing nothing (in a separate process):
    the same systems, ports and event times, so what is left is Drake's and pybind11's cost of
    dispatching our events, and the plant (held: no command changes)."""
    code = (
        "import importlib, sys, time\n"
        f"handlers = {_HANDLERS!r}\n"
        "for path, names in handlers.items():\n"
        "    module, name = path.rsplit('.', 1)\n"
        "    cls = getattr(importlib.import_module(module), name)\n"
        "    for handler in names:\n"
        "        assert hasattr(cls, handler), f'{path}.{handler} is gone: update bench._HANDLERS'\n"
        "        setattr(cls, handler, lambda self, context, state: None)\n"
        "from pydrake.systems.analysis import Simulator\n"
        "from drake_baxter.scenario import load_scenario, with_overrides\n"
        "from drake_baxter.stations.teleop import build_teleop_diagram\n"
        f"handles = build_teleop_diagram(with_overrides(load_scenario(), duration_s={duration!r}))\n"
        "simulator = Simulator(handles.diagram)\n"
        "handles.set_initial_state(simulator.get_mutable_context())\n"
        "simulator.Initialize()\n"
        "start = time.perf_counter()\n"
        f"simulator.AdvanceTo({duration!r})\n"
        f"print({duration!r} / (time.perf_counter() - start))\n"
    )
    output = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    return float(output.strip().splitlines()[-1])


def bench_link_seal(frames: int) -> dict:
    """Per dual-arm command frame [us]: encode, decode, seal (counter and HMAC-SHA256 tag), open (tag,
    replay window, decode), each over ``frames`` frames; the seal's share of a frame's round trip."""
    arms = {side: ArmCommand(np.linspace(-0.5, 0.5, 7), 0.5) for side in spec.SIDES}
    messages = [CommandMessage(sequence=n, stamp=n * 1e-3, arms=arms, session=1) for n in range(frames)]
    key = bytes(range(32))

    def per_frame(make, items, repeats=5):
        # The fastest of a few passes: a shared machine's pauses are not the code's cost.
        best = np.inf
        for _ in range(repeats):
            function = make()
            start = time.perf_counter()
            out = [function(item) for item in items]
            best = min(best, time.perf_counter() - start)
        return best / len(items) * 1e6, out

    encode_us, frame_list = per_frame(lambda: encode, messages)
    decode_us, _ = per_frame(lambda: decode, frame_list)
    seal_us, sealed = per_frame(lambda: Sealer(key).seal, frame_list)
    open_us, _ = per_frame(lambda: Opener(key).open, sealed)  # a fresh window each pass: none is a replay

    def verify(item):  # the receiver's tag check alone, as Opener.open does it before decoding
        tag = hmac.new(key, item[-SEAL_BYTES:-16] + item[:-SEAL_BYTES], hashlib.sha256).digest()[:16]
        return hmac.compare_digest(tag, item[-16:])

    verify_us, _ = per_frame(lambda: verify, sealed)
    return {
        "frames": frames,
        "frame_bytes": len(frame_list[0]),
        "sealed_bytes": len(sealed[0]),
        "encode_us": encode_us,
        "decode_us": decode_us,
        "seal_us": seal_us,
        "verify_us": verify_us,
        "open_us": open_us,
        "mac_us": seal_us + verify_us,
        "mac_share": (seal_us + verify_us) / (encode_us + decode_us + seal_us + verify_us),
    }


def bench_diagram(duration: float) -> dict:
    """Real-time factors of ours, the bare plant (held, and replaying our commands) and the
    Drake-QP variant on the default scenario. Each variant is run once briefly first, so that
    one-time loading (compiled code, the stylus script) is not counted."""
    scenario = with_overrides(load_scenario(), duration_s=duration)
    variants = {
        "ours": (scenario, True),
        "ours_every_tick": (scenario, False),  # the planner updates at each of its ticks (no batches)
        "drake_qp": (with_overrides(scenario, planner=dataclasses.replace(scenario.planner, method="drake_qp")), True),
        # planner.solve_at_robot_rate: the IK step at 100 Hz, the target following at 1 kHz
        "ours_phased_ik": (
            with_overrides(scenario, planner=dataclasses.replace(scenario.planner, solve_at_robot_rate=True)),
            True,
        ),
    }
    result = {"scenario": scenario.name, "duration_s": duration, "plant_time_step_s": scenario.plant.time_step}
    result["plant_only"] = _plant_only_rtf(scenario, duration)
    result["plant_replay"], result["plant_replay_deviation_rad"] = _plant_replay_rtf(scenario, duration)
    result["skeleton"] = _skeleton_rtf(duration)
    for name, (variant, batches) in variants.items():
        run_scenario(with_overrides(variant, duration_s=0.05), progress=False, planner_batches=batches)
        _, wall = run_scenario(variant, progress=False, planner_batches=batches)
        result[name] = duration / wall
    result["dispatches"] = _dispatches(scenario, min(duration, 2.0))
    return result


def _dispatches(scenario, duration: float) -> dict:
    """Drake's calls into Python per simulated second in the default diagram (after 0.5 s of warm-up),
    in total and by function (analysis.dispatch_count)."""
    handles = build_teleop_diagram(with_overrides(scenario, duration_s=duration + 0.5))
    simulator = Simulator(handles.diagram)
    handles.set_initial_state(simulator.get_mutable_context())
    simulator.Initialize()
    simulator.AdvanceTo(0.5)
    return count_dispatches(simulator, duration)


def bench_sweep(runs: int, duration: float) -> dict:
    """Runs per minute of a small sweep with one worker and with every core, and the scaling."""
    cores = os.cpu_count() or 1
    base = load_scenario(Path(__file__).resolve().parents[2] / "diagrams" / "rate_mismatch.yaml")
    haptic = [100.0 * (i + 1) for i in range(runs)]
    result = {"runs": runs, "duration_s": duration, "cores": cores}
    for label, workers in (("1", 1), ("all", cores)):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            run_sweep(
                base,
                haptic_hz=haptic,
                robot_hz=[100.0],
                delay_ms=[0.0],
                fixes=["own_command"],
                duration=duration,
                workers=workers,
                scheduler=None,
                out_dir=Path(tmp),
                progress=False,
                plots=False,
            )
            result[f"runs_per_min_{label}"] = runs / (time.perf_counter() - start) * 60.0
    result["scaling"] = result["runs_per_min_all"] / result["runs_per_min_1"]
    return result


def bench_memory(duration: float) -> dict:
    """Peak RSS [MB] of a separate process that runs the dual-arm simulation with logging and writes it."""
    code = (
        "import resource, sys, tempfile, pathlib\n"
        "from drake_baxter.scenario import load_scenario, with_overrides\n"
        "from drake_baxter.jobs.simulate import simulate_to_directory\n"
        f"s = with_overrides(load_scenario(), duration_s={duration!r})\n"
        "with tempfile.TemporaryDirectory() as d:\n"
        "    simulate_to_directory(s, pathlib.Path(d), plots=False, progress=False)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    output = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    return {"duration_s": duration, "peak_rss_mb": int(output.strip().splitlines()[-1]) / 1024.0}


#: Measures, in the process it runs in, a run streamed by simulate_to_directory: VmRSS after each log
#: drain, and the peaks (VmHWM, reset through /proc/self/clear_refs) from the first drain to the end
#: of the run and over the end step. Prints one JSON line.
_LONG_RUN_CODE = """
import json, pathlib, sys, tempfile, time
from drake_baxter.jobs import run_log
from drake_baxter.jobs.simulate import simulate_to_directory
from drake_baxter.scenario import load_scenario, with_overrides

def status():
    fields = dict(line.split(':', 1) for line in open('/proc/self/status'))
    return {k: int(fields[k].split()[0]) / 1024.0 for k in ('VmRSS', 'VmHWM', 'RssAnon', 'RssFile')}

def reset_peak():
    try:
        pathlib.Path('/proc/self/clear_refs').write_text('5')
        return True
    except OSError:
        return False

trace, marks = [], {}
drain, finish = run_log.ChunkedRunLog.drain, run_log.ChunkedRunLog.finish

def measured_drain(self, context):
    n = drain(self, context)
    if not trace:
        marks['peak_reset'] = reset_peak()
        marks['first'] = status()
    trace.append((context.get_time(), status()['VmRSS']))
    return n

def measured_finish(self, root_context=None):
    if 'end_of_run' not in marks:
        marks['end_of_run'] = status()
        reset_peak()
    return finish(self, root_context)

run_log.ChunkedRunLog.drain, run_log.ChunkedRunLog.finish = measured_drain, measured_finish
scenario = with_overrides(load_scenario(), duration_s=float(sys.argv[1]))
start = time.perf_counter()
with tempfile.TemporaryDirectory() as folder:
    simulate_to_directory(scenario, pathlib.Path(folder) / 'run', plots=True, progress=False)
marks['after_end_step'] = status()
print(json.dumps({'trace': trace, 'marks': marks, 'wall_s': time.perf_counter() - start}))
"""


def bench_memory_minutes(minutes: float) -> dict:
    """Resident memory of a ``minutes``-long streamed run of the default scenario, in a separate process
    (its log, summary and plots written as ``simulate`` writes them) [MB]: after the first drain,
    ``run_growth_mb`` (the peak from the first drain to the end of the run, less the resident memory
    after the first drain), ``anon_growth_mb`` (the same for the process's own heap, RssAnon, at
    those two moments), ``end_step_peak_mb`` (the peak while finishing, above the end of the run), and
    ``trace`` ([simulated s, MB] after each drain)."""
    duration = 60.0 * minutes
    output = subprocess.run(
        [sys.executable, "-c", _LONG_RUN_CODE, repr(duration)], check=True, capture_output=True, text=True
    ).stdout
    measured = json.loads(output.strip().splitlines()[-1])
    first, end, after = (measured["marks"][key] for key in ("first", "end_of_run", "after_end_step"))
    return {
        "duration_s": duration,
        "wall_s": measured["wall_s"],
        "chunk_s": LOG_CHUNK_S,
        "peak_reset": measured["marks"]["peak_reset"],  # False: the peaks count from the process start
        "rss_first_chunk_mb": first["VmRSS"],
        "rss_end_of_run_mb": end["VmRSS"],
        "run_growth_mb": end["VmHWM"] - first["VmRSS"],
        "anon_growth_mb": end["RssAnon"] - first["RssAnon"],
        "end_step_peak_mb": after["VmHWM"] - end["VmRSS"],
        "trace": measured["trace"],
    }


def plot_memory(path: Path, result: dict) -> Path:
    """The resident memory after each drain against simulated time (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trace = np.asarray(result["trace"])
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(trace[:, 0] / 60.0, trace[:, 1], color="tab:blue", label="resident memory after each log drain")
    ax.axhline(result["rss_first_chunk_mb"] + 50.0, color="tab:red", linestyle=":", label="first chunk + 50 MB")
    ax.set_xlabel("simulated time [min]")
    ax.set_ylabel("VmRSS [MB]")
    ax.set_title(
        f"{result['duration_s'] / 60:.0f} min streamed dual-arm run: growth {result['run_growth_mb']:.1f} MB "
        f"(end step +{result['end_step_peak_mb']:.0f} MB)"
    )
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def format_memory_table(result: dict) -> str:
    """The Markdown rows of the long-run memory measurement."""
    minutes = result["duration_s"] / 60.0
    rows = [
        (f"resident memory after the first {result['chunk_s']:g} s chunk", f"{result['rss_first_chunk_mb']:.0f} MB"),
        (f"peak growth to the end of a {minutes:g} min run", f"{result['run_growth_mb']:.1f} MB"),
        (f"heap (RssAnon) growth over the {minutes:g} min run", f"{result['anon_growth_mb']:.1f} MB"),
        ("end step peak above the end of the run (log.npz, summary, plots)", f"{result['end_step_peak_mb']:.0f} MB"),
        ("wall time", f"{result['wall_s']:.0f} s"),
    ]
    return "\n".join(["| measurement | value |", "| --- | --- |"] + [f"| {a} | {b} |" for a, b in rows])


def bench_tasks(duration: float) -> dict:
    """Each chapter 6 task with a simulated operator's plan, its first ``duration`` simulated seconds
    (contact, the operator, both arms, no logs written): the real-time factor."""
    rates = {}
    for name in TASKS:
        result = run_task(name, task_scenario(name, timeout_s=duration), progress=False)
        rates[name] = result["end_t"] / result["wall_s"]
    return {"duration_s": duration, "rtf": rates}


#: The image sizes the camera rows render: the default (CameraConfig's) and a webcam's VGA.
CAMERA_BENCH_SIZES = ((CameraConfig().width, CameraConfig().height), (640, 480))


def _camera_render_ms(size: tuple[int, int], frames: int, depth: bool) -> dict:
    """Per camera per frame: the wall time [ms] of one render of each of the three cameras of the default
    scenario (arms at the ready pose), the head pan and the arms moved between frames so that no image
    comes from Drake's cache; ``depth`` times the depth image instead of the colour one. Also the
    process's CPU time per render (all its threads: VTK's software rasterizer has several), which
    other processes on the machine disturb less than the wall time, and the load average."""
    width, height = size
    cameras = [CameraConfig(name=name, width=width, height=height, depth=depth) for name in CAMERA_NAMES]
    scenario = with_overrides(load_scenario(), cameras=cameras)
    station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    context = station.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    sensors = [station.GetSubsystemByName(f"camera.{name}") for name in CAMERA_NAMES]
    ports = [
        (s.depth_image_32F_output_port() if depth else s.color_image_output_port(), s.GetMyContextFromRoot(context))
        for s in sensors
    ]
    head_pan = plant.GetJointByName("head_pan")
    samples, cpu = [], []
    for k in range(frames + 1):  # frame 0 warms the renderer up (its first draw loads the meshes)
        head_pan.set_angle(plant_context, 0.5 * np.sin(0.3 * k))
        for side in spec.SIDES:
            plant.SetPositions(plant_context, instances.arms[side], READY_POSE[side] + 0.05 * np.sin(0.2 * k))
        for port, sensor_context in ports:
            start, start_cpu = time.perf_counter(), time.process_time()
            port.Eval(sensor_context)
            if k:
                samples.append(time.perf_counter() - start)
                cpu.append(time.process_time() - start_cpu)
    ms = np.asarray(samples) * 1e3
    return {
        "width": width,
        "height": height,
        "median": float(np.median(ms)),
        "p95": float(np.percentile(ms, 95)),
        "cpu_median": float(np.median(cpu) * 1e3),
        "n": int(ms.size),
        "load_average": os.getloadavg()[0],
    }


def bench_cameras(frames: int, duration: float, console_s: float | None = None) -> dict:
    """Render cost per camera per frame (colour at each of CAMERA_BENCH_SIZES, depth at the default),
    and the default diagram's real-time factor with the three cameras at their default size and rate
    (against the same diagram without, run here too); with ``console_s``, also a live console session
    of that long with no page, every frame rendered against gated (live_bench.bench_console_gate)."""
    scenario = with_overrides(load_scenario(), duration_s=duration)
    with_cameras = with_overrides(scenario, cameras=[CameraConfig(name=name) for name in CAMERA_NAMES])
    rates = {}
    for name, variant in (("without", scenario), ("with", with_cameras)):
        run_scenario(with_overrides(variant, duration_s=0.05), progress=False)
        _, wall = run_scenario(variant, progress=False)
        rates[name] = duration / wall
    return {
        "rgb": [_camera_render_ms(size, frames, depth=False) for size in CAMERA_BENCH_SIZES],
        "depth": _camera_render_ms(CAMERA_BENCH_SIZES[0], frames, depth=True),
        "rate_hz": CameraConfig().rate_hz,
        "duration_s": duration,
        "diagram_rtf": rates["with"],
        "diagram_rtf_without": rates["without"],
        "console": None if console_s is None else bench_console_gate(console_s),
    }


def _held_rtf(scenario, duration: float) -> float:
    """The real-time factor of the held robot station of ``scenario`` over ``duration`` [s] (after 0.05 s)."""
    from pydrake.systems.analysis import Simulator

    diagram, _, context = held_robot_station(scenario)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.05)
    start = time.perf_counter()
    simulator.AdvanceTo(0.05 + duration)
    return duration / (time.perf_counter() - start)


def bench_kinect(frames: int, duration: float = 2.0) -> dict:
    """The Kinect chain on the default scene with the Kinect on (the robot, both hands, the table and its
    two boxes in view), per 640 x 480 frame: rendering the colour and depth images (the arms moved a
    little each frame, so the renderer cannot reuse its image), the depth model, the point cloud and the
    object pose estimator (robot removal at the measured angles, plane, clusters, boxes). Times [ms].
    Then the held robot station's real-time factor over ``duration`` [s] with the Kinect on and off
    (the estimator at 10 Hz, the Kinect rendering the frames it reads)."""

    scenario = load_scenario(overlay="kinect: {enabled: true}")
    station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    context = station.CreateDefaultContext()
    sensor, cloud_system = station.GetSubsystemByName("kinect.sensor"), station.GetSubsystemByName("kinect.point_cloud")
    depth_system = station.GetSubsystemByName("kinect.depth")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    model, settings, shapes = kinect_model(scenario.kinect), EstimatorSettings(), RobotShapes()
    times = {"render": [], "depth_model": [], "point_cloud": [], "estimator": [], "estimator_cpu": []}
    boxes = []
    for k in range(frames + 1):  # the first frame loads the scene into the renderer: not counted
        q = {arm.side: np.asarray(arm.q0) + 0.002 * k for arm in scenario.arms}
        for side, angles in q.items():
            plant.SetPositions(plant_context, instances.arms[side], angles)
        start = time.perf_counter()
        depth = sensor.depth_image_32F_output_port().Eval(sensor.GetMyContextFromRoot(context))
        color = sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(context))
        rendered = time.perf_counter()
        kinect = kinect_depth(np.asarray(depth.data), model, np.random.default_rng(k), np.asarray(color.data))
        modelled = time.perf_counter()
        depth_system.GetMyMutableContextFromRoot(context).get_mutable_abstract_state(0).set_value(((kinect,), k))
        cloud = cloud_system.point_cloud_output_port().Eval(cloud_system.GetMyContextFromRoot(context))
        clouded = time.perf_counter()
        cpu = time.process_time()  # CPU time too: on a shared machine the wall time includes others' work
        shapes.set_arms(q)
        with one_blas_thread():  # as the estimator runs (estimate_frame)
            _, boxes = estimate_boxes(cloud.xyzs(), settings, np.random.default_rng(k), shapes.primitives())
        estimated = time.perf_counter()
        if k > 0:
            times["estimator_cpu"].append(time.process_time() - cpu)
            for name, (a, b) in (
                ("render", (start, rendered)),
                ("depth_model", (rendered, modelled)),
                ("point_cloud", (modelled, clouded)),
                ("estimator", (clouded, estimated)),
            ):
                times[name].append(b - a)
    ms = {
        name: {"median": float(np.median(v)) * 1e3, "p95": float(np.percentile(v, 95)) * 1e3}
        for name, v in times.items()
    }
    chain = ms["render"]["median"] + ms["depth_model"]["median"] + ms["point_cloud"]["median"]
    return {
        "frames": frames,
        "ms": ms,
        "boxes_found": len(boxes),
        "estimator_rate_hz": 1e3 / ms["estimator"]["median"],
        "kinect_rate_hz": 1e3 / chain,
        "held_duration_s": duration,
        "held_rtf_with": _held_rtf(scenario, duration),
        "held_rtf_without": _held_rtf(load_scenario(), duration),
    }


def bench_safety(duration: float, ticks: int = 300) -> dict:
    """Self-collision avoidance: the cost of one command tick's distance queries and step (the
    avoidance's ``step`` at the ready pose, where nothing is near, and with the forearms 5 cm
    apart, where the near pairs get SceneGraph's query, gradients and the projection), and the
    default diagram's real-time factor with the avoidance on and off, alternated in one run."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    instances = add_baxter(plant, grippers=True)
    register_self_collision_capsules(plant, instances)
    plant.Finalize()
    filter_self_collision_capsules(plant, scene_graph)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context, sg_context = plant.GetMyContextFromRoot(context), scene_graph.GetMyContextFromRoot(context)
    inspector = scene_graph.model_inspector()
    q0 = {side: READY_POSE[side].copy() for side in spec.SIDES}
    avoidance = SelfCollisionAvoidance(
        plant,
        inspector,
        self_collision_pairs(plant, inspector),
        q0,
        spec.arm_limits(),
        rate_hz=100.0,
        offset_s=0.0,
        time_step=0.002,
        margin_m=0.02,
        influence_m=0.1,
        approach_time_s=0.16,
    )
    near = {side: q.copy() for side, q in q0.items()}
    near["right"][0], near["left"][0] = 0.93, -0.93  # the forearms about 5 cm apart
    costs = {}
    for label, pose in (("far", q0), ("near", near)):
        q = plant.GetPositions(plant_context)
        for side in spec.SIDES:
            q[arm_position_indices(plant, side)] = pose[side]
        plant.SetPositions(plant_context, q)
        samples = []
        for _ in range(ticks):
            start = time.perf_counter()
            query = scene_graph.get_query_output_port().Eval(sg_context)
            avoidance.step(
                query,
                plant.GetPositionsAndVelocities(plant_context),
                {side: pose[side] + 0.01 for side in spec.SIDES},
                pose,
                list(spec.SIDES),
            )
            samples.append(time.perf_counter() - start)
            plant.SetPositions(plant_context, q)  # a new context value: SceneGraph recomputes its poses
        costs[label] = _stats_us(samples)
    rtf = {"on": [], "off": []}
    for _ in range(2):
        for label, enabled in (("on", True), ("off", False)):
            scenario = with_overrides(
                load_scenario(), duration_s=duration, safety=SafetyConfig(collision_avoidance=enabled)
            )
            start = time.perf_counter()
            run_scenario(scenario, progress=False)
            rtf[label].append(duration / (time.perf_counter() - start))
    return {
        "pairs": avoidance.pair_count,
        "tick_far_us": costs["far"],
        "tick_near_us": costs["near"],
        "rtf_on": float(np.median(rtf["on"])),
        "rtf_off": float(np.median(rtf["off"])),
        "duration_s": duration,
    }


def bench_contact_safety(ticks: int = 1000) -> dict:
    """Contact safety: the cost of one arm's momentum-observer sample (ContactSafety.residual_step: the
    mass matrix, its rate along the motion, the bias and gravity terms, the update), at the ready pose
    of the default scenario's plant with the arm moving (0.5 rad/s on every joint). It runs at every
    plant step (500 Hz), per arm."""

    scenario = load_scenario()
    builder = DiagramBuilder()
    plant, _, instances, _ = add_robot_plant(builder, scenario)
    contact = ContactSafety(
        plant,
        instances,
        "right",
        READY_POSE["right"],
        spec.arm_limits(),
        time_step=plant.time_step(),
        gain=100.0,
        threshold=10.0,
        hold_s=2.0,
        return_acceleration=10.0,
    )
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, instances.arms["right"], READY_POSE["right"])
    plant.SetVelocities(context, instances.arms["right"], np.full(7, 0.5))
    state, observer, actuation = plant.GetPositionsAndVelocities(context), np.zeros(22), np.zeros(7)
    s0 = plant.num_positions() + plant.GetJointByName("right_s0").velocity_start()
    samples = []
    for tick in range(ticks):
        state[s0] = 0.5 + 1e-9 * tick  # a new state each sample (the terms of the last one are remembered)
        start = time.perf_counter()
        observer = contact.residual_step(observer, state, actuation)
        samples.append(time.perf_counter() - start)
    return {"sample_us": _stats_us(samples), "rate_hz": 1.0 / plant.time_step()}


def run_bench(*, quick: bool = False, progress: bool = True) -> dict:
    """All six measurements; ``quick`` shrinks each (for the test and a first look)."""
    steps = [
        ("planner step", lambda: bench_planner_step(300 if quick else 3000)),
        ("diagram", lambda: bench_diagram(1.0 if quick else 14.0)),
        ("sweep", lambda: bench_sweep(2 if quick else 8, 0.5 if quick else 3.0)),
        ("memory", lambda: bench_memory(2.0 if quick else 60.0)),
        ("tasks", lambda: bench_tasks(1.0 if quick else 20.0)),
        ("cameras", lambda: bench_cameras(5 if quick else 100, 0.5 if quick else 10.0, None if quick else 10.0)),
        ("kinect", lambda: bench_kinect(3 if quick else 30, 0.3 if quick else 2.0)),
        ("link seal", lambda: bench_link_seal(2000 if quick else 50_000)),
        ("safety", lambda: bench_safety(1.0 if quick else 14.0, ticks=20 if quick else 300)),
        ("contact safety", lambda: bench_contact_safety(50 if quick else 1000)),
    ]
    results = {}
    for name, step in steps:
        if progress:
            print(f"bench: {name} ...", file=sys.stderr, flush=True)
        results[name] = step()
    planner, diagram, sweep = results["planner step"], results["diagram"], results["sweep"]
    return {
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
        },
        "quick": quick,
        "drake": version("drake"),
        "planner_method": planner["method"],
        "planner_step_us": planner["ours"],
        "planner_tick_us": planner["ours_tick"],
        "planner_step_numpy_us": planner["ours_numpy"],
        "drake_qp_step_us": planner["drake_qp"],
        "diagram_rtf": {k: diagram[k] for k in ("ours", "plant_only", "plant_replay", "drake_qp")},
        "diagram": diagram,
        "sweep": sweep,
        "peak_rss_mb": results["memory"]["peak_rss_mb"],
        "memory": results["memory"],
        "tasks": results["tasks"],
        "cameras": results["cameras"],
        "kinect": results["kinect"],
        "link_seal": results["link seal"],
        "safety": results["safety"],
        "contact_safety": results["contact safety"],
    }


def format_table(result: dict) -> str:
    """The Markdown table the command prints and BENCHMARKS.md keeps."""
    p, tick, numpy_step = result["planner_step_us"], result["planner_tick_us"], result["planner_step_numpy_us"]
    d, rtf, diagram, sweep = result["drake_qp_step_us"], result["diagram_rtf"], result["diagram"], result["sweep"]

    def us(x):
        return f"{x['median']:.1f} us median, {x['p95']:.1f} us p95"

    def rtf_row(label, value):
        return (
            label,
            f"{value:.2f}x real time",
            f"{value / rtf['plant_only']:.2f} of the held plant, {value / rtf['plant_replay']:.2f} of the replay",
        )

    rows = (
        [
            (
                f"planner step, ours compiled ({result['planner_method']})",
                us(p),
                f"{d['median'] / p['median']:.1f}x faster than Drake's QP",
            ),
            (
                "planner tick, ours compiled (FK, Jacobian, target, step)",
                us(tick),
                f"{d['median'] / tick['median']:.1f}x faster than Drake's QP",
            ),
            ("planner step, NumPy reference", us(numpy_step), f"{d['median'] / numpy_step['median']:.2f}x Drake's QP"),
            ("Drake DoDifferentialInverseKinematics", us(d), "1.00x"),
            rtf_row("diagram RTF, ours (default dual arm)", rtf["ours"]),
            rtf_row("diagram RTF, ours, planner updating every tick", diagram["ours_every_tick"]),
            rtf_row("diagram RTF, ours with the IK step at the robot rate", diagram["ours_phased_ik"]),
            rtf_row("diagram RTF, Drake's DiffIK integrator", rtf["drake_qp"]),
            ("diagram RTF, bare plant, desired state held", f"{rtf['plant_only']:.2f}x real time", "1.00"),
            (
                "diagram RTF, bare plant replaying our commands",
                f"{rtf['plant_replay']:.2f}x real time",
                f"{rtf['plant_replay'] / rtf['plant_only']:.2f} of the held plant",
            ),
            (
                "diagram RTF, our diagram with every event handler a no-op",
                f"{diagram['skeleton']:.2f}x real time",
                f"{diagram['skeleton'] / rtf['plant_only']:.2f} of the held plant",
            ),
            ("ours / Drake-QP variant", f"{rtf['ours'] / rtf['drake_qp']:.2f}", ""),
            (
                "Python dispatches per simulated second, default diagram",
                f"{diagram['dispatches']['per_sim_s']:.0f}",
                ", ".join(
                    f"{name.split('.')[0]}.{name.split('.')[1].split('<')[0]} {n:.0f}"
                    for name, n in list(diagram["dispatches"]["by_function"].items())[:4]
                )
                + ", ...",
            ),
            ("sweep, 1 worker", f"{sweep['runs_per_min_1']:.1f} runs/min", ""),
            (
                f"sweep, {sweep['cores']} workers",
                f"{sweep['runs_per_min_all']:.1f} runs/min",
                f"scaling {sweep['scaling']:.2f}",
            ),
            (
                f"peak RSS, {result['memory']['duration_s']:.0f} s dual arm with logs",
                f"{result['peak_rss_mb']:.0f} MB",
                "",
            ),
        ]
        + [
            (
                f"task {name}, first {result['tasks']['duration_s']:.0f} s (contact, simulated operator)",
                f"{rate:.2f}x real time",
                f"{rate / rtf['ours']:.2f} of the default diagram",
            )
            for name, rate in result["tasks"]["rtf"].items()
        ]
        + _camera_rows(result["cameras"])
    )
    if "kinect" in result:  # (older result files have no Kinect rows)
        k = result["kinect"]["ms"]
        rows += [
            (
                "Kinect 640 x 480 frame: render colour + depth",
                f"{k['render']['median']:.1f} ms median, {k['render']['p95']:.1f} ms p95",
                "",
            ),
            (
                "Kinect frame: depth model + point cloud",
                f"{k['depth_model']['median'] + k['point_cloud']['median']:.1f} ms median",
                f"the chain sustains {result['kinect']['kinect_rate_hz']:.1f} Hz (Kinect: 30)",
            ),
            (
                "object pose estimator, one frame (default scene)",
                f"{k['estimator']['median']:.1f} ms median, {k['estimator']['p95']:.1f} ms p95",
                f"sustains {result['kinect']['estimator_rate_hz']:.1f} Hz (aim: 10)",
            ),
            ("object pose estimator, CPU time per frame", f"{k['estimator_cpu']['median']:.1f} ms median", ""),
        ]
        if "held_rtf_with" in result["kinect"]:  # (added with the estimator's speed-up)
            kinect = result["kinect"]
            rows.append(
                (
                    f"held robot station, {kinect['held_duration_s']:.0f} s, Kinect on (estimator at 10 Hz)",
                    f"{kinect['held_rtf_with']:.2f}x real time",
                    f"{kinect['held_rtf_with'] / kinect['held_rtf_without']:.2f} of the Kinect off "
                    f"({kinect['held_rtf_without']:.2f}x)",
                )
            )
    seal = result.get("link_seal")
    if seal is not None:
        rows.append(
            (
                "link seal per dual-arm command frame (HMAC-SHA256 tag, counter, replay window)",
                f"{seal['mac_us']:.1f} us (seal {seal['seal_us']:.1f}, tag check {seal['verify_us']:.1f}); "
                f"{seal['frame_bytes']} -> {seal['sealed_bytes']} bytes",
                f"{100 * seal['mac_share']:.0f}% of encode + decode + seal + check "
                f"(encode {seal['encode_us']:.1f}, decode {seal['decode_us']:.1f} us)",
            )
        )
    if "safety" in result:  # self-collision avoidance (docs/safety.md)
        safety = result["safety"]
        rows += [
            (f"self-collision tick, nothing near ({safety['pairs']} capsule pairs)", us(safety["tick_far_us"]), ""),
            ("self-collision tick, forearms 5 cm apart", us(safety["tick_near_us"]), ""),
            (
                "diagram RTF, avoidance on / off (alternated, one run)",
                f"{safety['rtf_on']:.2f}x / {safety['rtf_off']:.2f}x real time",
                f"{safety['rtf_on'] / safety['rtf_off']:.2f}",
            ),
        ]
    if "contact_safety" in result:  # the momentum observer (docs/safety.md)
        contact = result["contact_safety"]
        rows.append(
            (
                "contact safety: one arm's momentum-observer sample",
                us(contact["sample_us"]),
                f"{contact['sample_us']['median'] * contact['rate_hz'] / 1e4:.1f}% of one core per arm "
                f"at {contact['rate_hz']:.0f} Hz",
            )
        )
    lines = ["| measurement | value | ratio |", "| --- | --- | --- |"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)


def _camera_rows(cameras: dict) -> list[tuple[str, str, str]]:
    """The camera rows of the table: render cost per camera per frame, and the diagram with cameras."""
    rate = cameras["rate_hz"]

    def row(label, x):
        return (
            f"camera render, {label}, {x['width']} x {x['height']}, per camera per frame",
            f"{x['median']:.1f} ms median, {x['p95']:.1f} ms p95 ({x['cpu_median']:.1f} ms CPU)",
            f"three at {rate:g} Hz: {3 * rate * x['cpu_median'] / 10:.0f} % of a core (load {x['load_average']:.1f})",
        )

    return (
        [row("colour", x) for x in cameras["rgb"]]
        + [row("depth", cameras["depth"])]
        + [
            (
                f"diagram RTF, default dual arm with the three cameras ({cameras['rgb'][0]['width']} x "
                f"{cameras['rgb'][0]['height']} at {rate:g} Hz)",
                f"{cameras['diagram_rtf']:.2f}x real time",
                f"{cameras['diagram_rtf'] / cameras['diagram_rtf_without']:.2f} of the same run without",
            )
        ]
        + _console_rows(cameras.get("console"))
    )


def _console_rows(console: dict | None) -> list[tuple[str, str, str]]:
    """The live console's row (bench_console_gate), when it was measured."""
    if console is None:
        return []
    low, high = console["load_average"]
    return [
        (
            f"live console, dual arm, three cameras, no page ({console['seconds']:g} s): frames gated / every "
            "frame rendered",
            f"{console['gated_rate']:.2f} / {console['every_frame_rate']:.2f} of real time",
            f"{console['ratio']:.2f}x (load {low:.1f} to {high:.1f})",
        )
    ]


def format_camera_table(cameras: dict) -> str:
    """The Markdown rows of ``bench --cameras``."""
    return "\n".join(
        ["| measurement | value | ratio |", "| --- | --- | --- |"]
        + [f"| {a} | {b} | {c} |" for a, b, c in _camera_rows(cameras)]
    )


def add_arguments(parser) -> None:
    parser.add_argument("--quick", action="store_true", help="small versions of every measurement (< 20 s)")
    parser.add_argument("--json", help="also write the results as JSON here (checked before the benchmark runs)")
    parser.add_argument("--force", action="store_true", help="replace the --json file if it exists")
    parser.add_argument(
        "--memory-minutes",
        type=float,
        metavar="N",
        help="measure only the memory of an N-minute streamed run (simulated minutes; "
        "10 takes a few minutes); with --json also a PNG of the memory beside it",
    )
    parser.add_argument(
        "--ros-round-trip",
        type=int,
        metavar="N",
        help="measure only the latency of N set-point steps through a private roscore, command "
        "-> fake-baxter -> joint states (0.3 s each; needs ros-core); with --json also a "
        "PNG of the latencies beside it",
    )
    parser.add_argument(
        "--cameras",
        action="store_true",
        help="measure only the camera rows: render cost per camera per frame (320 x 200 and "
        "640 x 480), the default diagram with its three cameras and a live console session "
        "with its frames gated and not (a few minutes)",
    )
    parser.add_argument(
        "--live",
        type=float,
        metavar="S",
        help="measure only a live dual-arm keyboard session of S seconds in a real browser "
        "(Debian's chromium): real-time rate, late ticks, key-to-motion latency; with --json "
        "also a PNG of the latencies beside it",
    )
    parser.add_argument(
        "--console",
        type=float,
        metavar="S",
        help="measure only the operator's console: a dual-arm teleop --console session of S simulated "
        "seconds with the page in a real browser (Debian's chromium): key press to command "
        "from the page's clock, frame age in the page, real-time rate (docs/console.md)",
    )


def run(args) -> int:
    # Checked first: a path that cannot be written must not cost the whole benchmark.
    json_path = (
        check_output_file(args.json, "--json", force=getattr(args, "force", False)) if args.json is not None else None
    )
    minutes = getattr(args, "memory_minutes", None)
    ros_steps = getattr(args, "ros_round_trip", None)
    png_path = None
    live_s = getattr(args, "live", None)
    cameras = True if getattr(args, "cameras", False) else None
    console_s = getattr(args, "console", None)
    specials = [
        name
        for name, value in (
            ("--live", live_s),
            ("--console", console_s),
            ("--ros-round-trip", ros_steps),
            ("--memory-minutes", minutes),
            ("--cameras", cameras),
        )
        if value is not None
    ]
    if len(specials) > 1:
        raise ConfigurationError(f"{' and '.join(specials)}: give one measurement at a time")
    if specials:
        # One measurement on its own, with its plot beside --json (checked before it runs).
        if cameras:
            measure, table, plot, what = (lambda: bench_cameras(100, 10.0, 10.0)), format_camera_table, None, "cameras"
        elif console_s is not None:
            positive_finite(console_s, "--console", maximum=3600.0)
            measure, table, plot, what = (lambda: bench_console(console_s)), format_console_table, None, "console"
        elif live_s is not None:
            positive_finite(live_s, "--live", maximum=3600.0)
            measure, table, plot, what = (lambda: bench_live(live_s)), format_live_table, plot_live, "latency"
        elif ros_steps is not None:
            if not 2 <= ros_steps <= 10_000:
                raise ConfigurationError(f"--ros-round-trip {ros_steps}: give 2 to 10000 steps")
            measure, table, plot, what = (
                (lambda: bench_ros_round_trip(ros_steps)),
                format_ros_table,
                plot_ros_round_trip,
                "latency",
            )
        else:
            positive_finite(minutes, "--memory-minutes", maximum=24 * 60.0)
            measure, table, plot, what = (
                (lambda: bench_memory_minutes(minutes)),
                format_memory_table,
                plot_memory,
                "memory",
            )
        if plot is not None and json_path is not None and (json_path.is_file() or not json_path.exists()):  # a file
            png_path = check_output_file(
                json_path.with_suffix(".png"), f"--json's {what} plot", force=getattr(args, "force", False)
            )
        result = measure()
        print(table(result))
    else:
        result = run_bench(quick=args.quick)
        print(format_table(result))
    if json_path is not None:
        write_json(json_path, result)
        print(f"wrote {json_path}")
        if png_path is not None:
            print(f"wrote {plot(png_path, result)}")
    return 0
