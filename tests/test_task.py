"""``drake-baxter task``: the simulated operator does each of the four chapter 6 tasks through the Omnis
only; the stylus port it drives; bad input as one-line errors."""

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.cli import main
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptics import HapticParams, HapticState, process_sample
from drake_baxter.numerics.planner import rotation_exp
from drake_baxter.systems.stylus_port import HeldPortStylusSource, PortStylus, PortStylusSource, stylus_vector
from drake_baxter.tasks.catalog import task_named


def _port_source(value):
    builder = DiagramBuilder()
    source = builder.AddSystem(PortStylusSource(PortStylus(), rate_hz=1000.0))
    reading = None
    if value is not None:
        reading = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(reading.get_output_port(), source.GetInputPort("stylus"))
    return Simulator(builder.Build()), source, reading


def test_the_port_stylus_source_is_the_omni_on_what_the_port_holds():
    """The clutch pressed on a centred stylus, then the stylus moved: the twist is the Omni's own command
    (process_sample) for that displacement; NaN readings and an unconnected port are rejected, the arm holds."""
    p, R = np.array([0.01, -0.02, 0.005]), rotation_exp(np.array([0.0, 0.1, 0.0]))
    simulator, source, reading = _port_source(stylus_vector(np.zeros(3), np.eye(3), True, False))
    simulator.AdvanceTo(0.0055)
    reading.get_mutable_source_value(reading.GetMyMutableContextFromRoot(simulator.get_mutable_context())).set_value(
        stylus_vector(p, R, True, False)
    )
    simulator.AdvanceTo(0.0105)
    context = source.GetMyContextFromRoot(simulator.get_context())
    params = HapticParams()
    _, pressed = process_sample(HapticState.initial(), 0.0, np.zeros(3), np.eye(3), True, False, params)
    expected, _ = process_sample(pressed, 0.01, p, R, True, False, params)
    assert np.allclose(source.GetOutputPort("twist_command").Eval(context), expected[:6], atol=1e-15)
    assert np.linalg.norm(expected[:3]) > 0.05 and source.GetOutputPort("clutch").Eval(context)[0] == 1.0
    for value in (np.full(14, np.nan), None):
        simulator, source, _ = _port_source(value)
        simulator.AdvanceTo(0.0105)
        context = source.GetMyContextFromRoot(simulator.get_context())
        assert source.GetOutputPort("rejected_samples").Eval(context)[0] == 11
        assert np.all(source.GetOutputPort("twist_command").Eval(context) == 0.0)


class _Hand(LeafSystem):
    """A hand that changes the stylus every ``period`` (an unrestricted update, as SimulatedOperator's):
    the next of ``readings`` each time."""

    def __init__(self, readings, period):
        super().__init__()
        self._readings = readings
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._next)
        self.DeclareVectorOutputPort(
            "stylus",
            14,
            lambda c, out: out.SetFromVector(readings[int(c.get_discrete_state(0).get_value()[0]) % len(readings)]),
            prerequisites_of_calc={self.all_state_ticket()},
        )

    def _next(self, context, state):
        count = state.get_mutable_discrete_state(0)
        count.SetAtIndex(0, count.GetAtIndex(0) + 1)


def test_a_port_held_between_the_operators_looks_samples_in_blocks_as_the_omni_does_at_every_tick():
    """A reading held for 10 ms (a simulated operator's): the block source's outputs equal the per-tick
    source's at every time (bit for bit, through clutch presses, button-2 toggles and rejected NaN
    readings), and its command frame holds the per-tick rows of the last 11 ticks."""
    rng = np.random.default_rng(3)
    readings = []
    for i in range(40):
        p = np.full(3, np.nan) if i % 13 == 7 else rng.normal(0.0, 0.01, 3)
        readings.append(stylus_vector(p, rotation_exp(rng.normal(0.0, 0.2, 3)), i % 9 != 4, i % 6 == 0))

    def hand_and(source):  # a diagram of its own: no other system's events between the block's
        builder = DiagramBuilder()
        hand, source = builder.AddSystem(_Hand(readings, 0.01)), builder.AddSystem(source)
        builder.Connect(hand.get_output_port(), source.GetInputPort("stylus"))
        return Simulator(builder.Build()), source

    # The force at the robot's 100 Hz, as in a task: no update of the block source's state between its blocks.
    (simulator_a, per_tick), (simulator_b, blocks) = (
        hand_and(PortStylusSource(PortStylus(), rate_hz=1000.0, force_rate_hz=100.0)),
        hand_and(
            HeldPortStylusSource(PortStylus(held_period_s=0.01), rate_hz=1000.0, force_rate_hz=100.0, frame_ticks=11)
        ),
    )
    names = ("twist_command", "clutch", "gripper", "command_stamp", "rejected_samples")
    rows, compared = {}, 0
    for k in range(1, 800):
        for simulator in (simulator_a, simulator_b):
            simulator.AdvanceTo(k * 0.0005)  # at each tick and half way between
        a, b = (
            per_tick.GetMyContextFromRoot(simulator_a.get_context()),
            blocks.GetMyContextFromRoot(simulator_b.get_context()),
        )
        row = np.concatenate([per_tick.GetOutputPort(name).Eval(a) for name in names])
        assert np.array_equal(row, np.concatenate([blocks.GetOutputPort(name).Eval(b) for name in names])), k
        if k % 2:  # half way after tick (k - 1) / 2: its row
            rows[(k - 1) // 2] = row
            frame = blocks.GetOutputPort("command_frame").Eval(b)
            newest = int(frame[0])
            assert newest == (k - 1) // 2
            for i, entry in enumerate(frame[1:].reshape(11, 7)):
                tick = newest - 10 + i
                expected = np.concatenate([rows[tick][:6], rows[tick][8:9]]) if tick >= 0 else np.zeros(7)
                assert np.array_equal(entry, expected), (k, tick)
                compared += 1
    assert compared > 4000 and rows[399][9] > 0 and len({tuple(r[:6]) for r in rows.values()}) > 20
    with pytest.raises(ConfigurationError, match="whole number of device ticks"):
        HeldPortStylusSource(PortStylus(held_period_s=0.0105), rate_hz=1000.0)


# The four tasks end to end, one seed each, the recommended wiring. Each is a `drake-baxter task` process
# of its own, two at a time (the suite otherwise uses one of the machine's two cores): the longest
# first, so that the pairs are about even.
END_TO_END = {"open-a-cabinet": 0, "grip-a-bottle": 0, "grip-a-bottle-obstacles": 2, "place-a-basket-on-bookshelf": 0}


@pytest.fixture(scope="module")
def task_runs(tmp_path_factory):
    """Task name -> (exit code, stdout, stderr, its output folder), the four runs done."""
    root = tmp_path_factory.mktemp("tasks")

    def run(name):
        out = root / name
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "drake_baxter.cli",
                "task",
                name,
                "--seed",
                str(END_TO_END[name]),
                "--timeout",
                "150",
                "--out",
                str(out),
            ],
            capture_output=True,
            text=True,
            timeout=900,
        )
        return name, (done.returncode, done.stdout, done.stderr, out)

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(pool.map(run, END_TO_END))


def _report(task_runs, name):
    code, stdout, stderr, out = task_runs[name]
    assert code == 0, stderr[-3000:]
    report = json.loads((out / "task.json").read_text())
    assert report["success"] and not report["gave_up"] and f"{name} (seed {END_TO_END[name]}): done in" in stdout
    for side in ("right", "left"):
        assert report["tracking"][side]["limit_violations"] == 0
    # The detector's verdict, re-derived from the logged end: both grippers open at the end.
    log = np.load(out / "log.npz")
    assert log["right/gripper"][-1] == 0.0 and log["left/gripper"][-1] == 0.0
    return report, [entry["step"] for entry in report["steps"]], out


@pytest.mark.slow
def test_the_simulated_operator_grips_passes_and_places_the_bottle(task_runs):
    """grip-a-bottle: the bottle ends upright in the target circle, let go, with no collision, drop or
    retry; task.json says so and its steps are in order."""
    report, steps, out = _report(task_runs, "grip-a-bottle")
    assert 20.0 < report["completion_time_s"] < 120.0
    assert report["collisions"] == 0 and report["drops"] == 0 and report["failures"] == 0
    assert steps[0] == "right: above the bottle" and steps[-1] == "left: away"
    assert steps.index("right: close") < steps.index("left: close") < steps.index("right: open")
    assert (out / "task.png").stat().st_size > 0 and (out / "summary.json").exists()


@pytest.mark.slow
def test_the_simulated_operator_passes_the_bottle_between_the_red_ones(task_runs):
    """grip-a-bottle-obstacles, seed 2: done with no collision, drop or retry, and the red bottles stand
    where they stood (the lift takes the white one over them: it used to knock red bottle 1 over)."""
    report, _, _ = _report(task_runs, "grip-a-bottle-obstacles")
    assert report["drops"] == 0 and report["retries"] == 0 and report["collisions"] == 0
    assert sorted(report["obstacles_moved_m"]) == ["red_bottle_1", "red_bottle_2"]
    assert max(report["obstacles_moved_m"].values()) < 0.005


@pytest.mark.slow
def test_the_simulated_operator_opens_the_cabinet_and_shelves_the_bottle(task_runs):
    """open-a-cabinet: the door pulled open by its handle to at least the detector's 60 degrees, the bottle
    taken from inside to the marked square on the higher shelf; no collision (the door is the target),
    drop or retry; the pulls come before the bottle's steps."""
    report, steps, _ = _report(task_runs, "open-a-cabinet")
    assert 30.0 < report["completion_time_s"] < 150.0
    assert report["collisions"] == 0 and report["drops"] == 0 and report["failures"] == 0
    pulls = [i for i, step in enumerate(steps) if step.startswith("right: pull the door")]
    assert len(pulls) == 9 and steps[pulls[-1] + 1] == "right: let go of the handle"
    assert steps.index("right: close on the handle") < pulls[0] < steps.index("right: close on the bottle")


@pytest.mark.slow
def test_the_simulated_operator_puts_the_bottle_in_the_basket_and_lifts_it_onto_the_shelf_with_both_arms(task_runs):
    """place-a-basket-on-bookshelf: the right arm puts the bottle into the basket, both arms lift the basket
    by its handles onto the bookshelf's top in shared moves and let go; no drop, retry or collision."""
    report, steps, _ = _report(task_runs, "place-a-basket-on-bookshelf")
    assert 30.0 < report["completion_time_s"] < 120.0
    assert report["collisions"] == 0 and report["drops"] == 0 and report["failures"] == 0
    assert (
        steps.index("right: open")
        < steps.index("both: close")
        < steps.index("both: lift the basket")
        < steps.index("both: open")
    )


def test_the_basket_plans_first_reach_passes_over_the_bottle_not_through_its_cap():
    """The right hand's first reach (a straight line from its start, interpolate_pose) to above the
    bottle on the bookshelf: wherever the open fingers are within reach of the bottle (their tip centre
    within the bottle's radius + 5 cm of its axis), the pads' lower end (3.5 mm below the tip centre) is
    over the bottle's top by at least 1 cm. It was not (the goal held the tips at the top, the reach rose
    from below it): at a 5 ms plant step seed 2 knocked the bottle and the grasp stuck on it."""
    from drake_baxter.devices.operator_mind import Observation, PlanView
    from drake_baxter.numerics.kinematics import pose_from_vector
    from drake_baxter.numerics.operator_model import interpolate_pose
    from drake_baxter.robot.scene import scene_object_bodies
    from drake_baxter.scenario import SCENARIO_DIR, load_scenario
    from drake_baxter.stations.teleop import build_teleop_diagram
    from drake_baxter.tasks.catalog import scene_facts

    scenario = load_scenario(SCENARIO_DIR / "task_basket_bookshelf.yaml")
    handles = build_teleop_diagram(scenario, log=False)
    context = handles.diagram.CreateDefaultContext()
    handles.set_initial_state(context)
    plant, robot = handles.plant, handles.stations["robot"]
    plant_context = plant.GetMyContextFromRoot(context)
    facts = scene_facts(plant, robot.GetSubsystemByName("scene_graph"), plant_context, scenario)
    tools = {
        side: pose_from_vector(robot.GetOutputPort(f"{side}.X_WTool").Eval(robot.GetMyContextFromRoot(context)))
        for side in ("right", "left")
    }
    objects = {
        name: plant.EvalBodyPoseInWorld(plant_context, body).GetAsMatrix4()
        for name, body in scene_object_bodies(plant, scenario.scene).items()
    }
    seen = Observation(0.0, tools, objects, {"right": 0.04, "left": 0.04})
    X_goal = task_named("place-a-basket-on-bookshelf").plan(facts)[0].goal(PlanView(seen, seen, {}))["right"]
    p_bottle, radius = objects["white_bottle"][:3, 3], 0.02
    top = p_bottle[2] + facts.half_lengths["white_bottle"]
    near = 0
    for fraction in np.linspace(0.0, 1.0, 401):
        p_tip = (interpolate_pose(tools["right"], X_goal, fraction) @ facts.X_ToolTip["right"])[:3, 3]
        if np.hypot(*(p_tip[:2] - p_bottle[:2])) < radius + 0.05:
            near += 1
            assert p_tip[2] - 0.0035 >= top + 0.01, (fraction, p_tip, top)
    assert near > 0  # the check looked where the fingers come close


@pytest.mark.parametrize(
    "argv, message",
    [
        (["task", "open-the-fridge"], "invalid choice: 'open-the-fridge'"),
        (["task", "grip-a-bottle", "--seed", "-1"], "--seed -1"),
        (["task", "grip-a-bottle", "--haptic-hz", "0"], "--haptic-hz must be a finite number > 0, got 0.0"),
        (["task", "grip-a-bottle", "--robot-hz", "0"], "--robot-hz must be a finite number > 0, got 0.0"),
        (
            ["task", "grip-a-bottle", "--delay-ms", "-3"],
            "--delay-ms must be a finite number >= 0 and <= 10000, got -3.0",
        ),
        (["task", "grip-a-bottle", "--delay-ms", "nan"], "--delay-ms must be finite, got nan"),
        (["task", "grip-a-bottle", "--delay-ms", "1e9"], "--delay-ms must be at most 10000, got 1000000000.0"),
        (["task", "grip-a-bottle", "--timeout", "0"], "--timeout 0"),
        (["task", "grip-a-bottle", "--fix", "magic"], "fix must be one of"),
        (["task", "grip-a-bottle", "--haptic-hz", "-5"], "--haptic-hz must be"),
        (["task", "grip-a-bottle", "--scenario-text", "{arms: [{side: right}]}"], "needs both arms"),
        (
            [
                "task",
                "grip-a-bottle",
                "--scenario-text",
                "{scene: {models: [{file: table.sdf, name: table, X_WM: {xyz: [0.8, 0.0, -0.93]}}], objects: "
                "[{file: bottle_white.sdf, name: white_bottle, X_WO: {xyz: [0.65, -0.35, -0.05]}}]}}",
            ],
            "overlaps table",
        ),
        (
            [
                "task",
                "grip-a-bottle",
                "--scenario-text",
                "{scene: {objects: [{file: bottle_white.sdf, name: white_bottle, X_WO: {xyz: [3.0, 0.0, 0.0]}}]}}",
            ],
            "reach",
        ),
    ],
)
def test_bad_task_input_is_a_one_line_error(argv, message, tmp_path, capsys):
    if "invalid choice" in message:  # argparse's own: its usage, then the error
        with pytest.raises(SystemExit):
            main([*argv, "--out", str(tmp_path / "x")])
    else:
        assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    if "invalid choice" not in message:
        assert len(err.strip().splitlines()) == 1


def test_a_task_without_its_scene_frame_is_refused_by_its_plan():
    from drake_baxter.errors import ConfigurationError
    from drake_baxter.tasks.plans import SceneFacts

    with pytest.raises(ConfigurationError, match="target_circle"):
        task_named("grip-a-bottle").plan(SceneFacts({}, {}, {"white_bottle": 0.1}))


def test_the_cabinet_and_basket_plans_refuse_scenes_without_what_they_read():
    from drake_baxter.errors import ConfigurationError
    from drake_baxter.tasks.plans import SceneFacts

    frames = {"door_closed": np.eye(4), "shelf_target": np.eye(4)}
    with pytest.raises(ConfigurationError, match="shelf_target"):
        task_named("open-a-cabinet").plan(SceneFacts({}, {"door_closed": np.eye(4)}, {"white_bottle": 0.1}))
    with pytest.raises(ConfigurationError, match=r"door as a scene target with a handle bar"):
        task_named("open-a-cabinet").plan(SceneFacts({}, frames, {"white_bottle": 0.1}))
    with pytest.raises(ConfigurationError, match="'white_bottle'"):
        task_named("open-a-cabinet").plan(SceneFacts({}, frames, {}, {"door": np.zeros(3)}))
    with pytest.raises(ConfigurationError, match="frame named top"):
        task_named("place-a-basket-on-bookshelf").plan(SceneFacts({}, {}, {"white_bottle": 0.1, "basket": 0.0}))
    with pytest.raises(ConfigurationError, match="'basket'"):
        task_named("place-a-basket-on-bookshelf").plan(SceneFacts({}, {"top": np.eye(4)}, {"white_bottle": 0.1}))


def test_a_task_whose_physics_diverges_is_one_line_and_keeps_its_run(tmp_path, diverging_bottle, capsys):
    """A body gone non-finite (here the bottle set moving at an infinite speed at the start; in the wild a
    bottle that fell off the world spun up until its pose overflowed): Drake refuses the pose, and `task`
    says so in one line with the time, exits 2 and keeps task.json (not a success, `diverged` saying what
    happened) and the log of the run so far."""
    out = tmp_path / "run"
    assert main(["task", "grip-a-bottle", "--timeout", "1", "--out", str(out)]) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert error.startswith("drake-baxter task: error: the simulation diverged at t = 0.0"), error
    assert "kept the run so far" in error
    report = json.loads((out / "task.json").read_text())
    assert not report["success"] and report["diverged"].startswith("the simulation diverged at t = ")
    assert (out / "log.npz").exists()


def test_the_divergence_message_names_what_had_gone_far_or_non_finite():
    from drake_baxter.errors import divergence
    from drake_baxter.tasks.judge import TaskJudge

    start = {"white_bottle": np.zeros(3), "red_bottle_1": np.array([0.65, -0.23, 0.0]), "red_bottle_2": np.ones(3)}
    last = {
        "white_bottle": np.array([0.1, 0.0, 0.0]),
        "red_bottle_1": np.array([-2.4, -0.19, -845.0]),
        "red_bottle_2": np.array([np.nan, 0.0, 0.0]),
    }
    judge = TaskJudge.__new__(TaskJudge)  # only its trace: what the checks saw
    judge.trace = [(0.0, False, start, None), (44.8, False, last, None)]
    refusal = RuntimeError("SceneGraph encountered a non-finite value (e.g., NaN or infinity) on a pose input port")
    message = divergence(refusal, 44.835, judge.far_objects())
    assert message == (
        "the simulation diverged at t = 44.835 s: a body's pose became non-finite (at t = 44.8 s: "
        "red_bottle_1 845 m from its start, red_bottle_2 not finite)"
    )
    assert divergence(RuntimeError("The Hessian ... is NaN"), 0.005).endswith("a body's pose became non-finite")
    assert divergence(RuntimeError("something else"), 0.005) is None and divergence(ValueError("NaN"), 0.0) is None


def test_a_simulate_run_whose_physics_diverges_is_one_line(tmp_path, diverging_bottle, capsys):
    """`simulate` on a task's scene (no simulated operator), the same diverging bottle: one line, exit 2."""
    from drake_baxter.scenario import SCENARIO_DIR

    code = main(
        [
            "simulate",
            "--scenario",
            str(SCENARIO_DIR / "task_grip_bottle.yaml"),
            "--duration",
            "0.5",
            "--out",
            str(tmp_path / "run"),
        ]
    )
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(error) == 1, error
    assert error[0].startswith("drake-baxter simulate: error: the simulation diverged at t = 0.0")


def test_a_task_run_builds_its_plant_once(tmp_path, monkeypatch):
    """A whole `task` run (scenario checks, station, simulation) finalizes one plant with a SceneGraph:
    the station's, which the scene's start is checked on; the scenario checks build none."""
    from pydrake.multibody.plant import MultibodyPlant

    finalize, built = MultibodyPlant.Finalize, []

    def counting(plant):
        finalize(plant)
        if plant.geometry_source_is_registered():  # a robot plant, not a kinematics-only one
            built.append(plant)

    monkeypatch.setattr(MultibodyPlant, "Finalize", counting)
    assert main(["task", "grip-a-bottle", "--timeout", "0.1", "--out", str(tmp_path / "run")]) == 0
    assert len(built) == 1
