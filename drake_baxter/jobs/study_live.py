"""``drake-baxter study run`` with a person: the console serves the study's page (console/study_pages.py)
and walks the participant through the protocol (docs/study.md, "The live participant").

One Meshcat and one console (jobs/teleop.py's LiveConsole, both keyboard halves driving both arms) serve
the whole session; the page at ``/study`` shows the study's screens above the console page. In order:

1. the form (a new participant only): experience (the protocol's groups), optionally hours; no names;
2. the training (the inexperienced: the protocol's minutes of wall time, a countdown; on the first task's
   scene in the participant's first condition, without a judge; its minutes are recorded when it ends,
   so a kill during it trains again);
3. per task of the plan: "ready" until the participant presses Start (Enter); then live attempts, each a
   teleop session (:class:`StudyAttempt`) with the task's judge (tasks/judge.py), until the success
   detector has held (done), the participant gives up (the page's button, Escape: the console's Stop),
   the protocol's ``timeout_s`` of simulated time has passed over the task's attempts (a timeout: not
   done, as the simulated operator's), or the log's longest duration; a task object that fell
   (tasks/failure.py) or the reset (the page's button, Backspace: the experimenter's reset after a
   failure, as the thesis restarted its last test) ends the attempt as a failure and the scene
   restarts (the thesis's "the task has to be restarted", 6.2) while the task's clock goes on; each
   restart is in the record's ``restarts``. The page's clock is the task's simulated time and what is
   left of ``timeout_s``, sent by the runner (:data:`CLOCK_PERIOD_S`). The record is written as the
   task starts and ends (jobs/study_records.py); then the difficulty score;
4. the survey (table 6.1), then done.

A closed page changes nothing (reopen the printed URL); a killed process keeps every finished task and the
same command resumes at the next unfinished one (a new URL: the token is per process).

Per task, its run folder holds one run folder per attempt (``attempt_N/``: the log, summary.json with
its ``task`` section, the plots, ``stylus.rec`` with ``replay.yaml``, which replays it through
``drake-baxter simulate``, and each camera's video ``stylus.CAMERA.mp4``, systems/camera_video.py). A
task's result: success (the last attempt's detector), completion time (simulated time from the start,
over all attempts, to the moment the detector began to hold), the collisions of all attempts, failures
(restarts, plus one for giving up, as the simulated operator's), and each restart (attempt, simulated
time into the task, why).
"""

from __future__ import annotations

import copy
import shutil

from drake_baxter.console.live import LiveConsole
from drake_baxter.console.study_pages import StudyChannel
from drake_baxter.devices import arm_modes
from drake_baxter.devices.live_input import LiveStylus
from drake_baxter.devices.recording import RecordingWriter, StylusRecorder
from drake_baxter.errors import ConfigurationError, Interrupted, SimulationDiverged
from drake_baxter.jobs.reproduce_ch6 import CONFIGS
from drake_baxter.jobs.study_protocol import EXPERIENCE
from drake_baxter.jobs.study_records import Study
from drake_baxter.jobs.task import task_scenario
from drake_baxter.jobs.teleop import LiveSession, live_scenario
from drake_baxter.outputs import RunFolder
from drake_baxter.scenario import CAMERA_NAMES, CameraConfig, validate
from drake_baxter.systems.camera_video import CameraVideoRecorder, video_path
from drake_baxter.tasks.catalog import task_state
from drake_baxter.tasks.failure import fallen_objects
from drake_baxter.tasks.judge import CHECK_S
from drake_baxter.validation import port_number

__all__ = ["CLOCK_PERIOD_S", "COMMAND", "LiveParticipant", "RESET", "StudyAttempt", "run_live"]

COMMAND = "study"
#: The arms and the keyboard halves of a live participant: both arms, WASD the left, IJKL the right.
SIDES, HALVES = ("right", "left"), ("IJKL", "WASD")
#: How often the page's task clock is sent [s of wall time] (ours: a clock that reads in whole seconds).
CLOCK_PERIOD_S = 0.25
#: A restart's reason when the page asked for it (the record's ``restarts[].why``).
RESET = "reset asked"


class StudyAttempt(LiveSession):
    """One live attempt at a task (or the training, with ``task=None``): a teleop session that also ends
    when the page gives up (``"gave up"``; the console's Stop key too), asks for a reset (:data:`RESET`), a
    task object fell (``"fallen: NAME"``), ``wall_limit_s`` of wall time has passed (``"time up"``: the
    training's countdown is the person's clock, whether or not the simulation keeps up with it), or
    ``sim_limit_s`` of simulated time (``"timeout"``: what is left of the protocol's ``timeout_s`` for the
    task). With ``sim_limit_s``, the page's clock is sent every CLOCK_PERIOD_S: the task's simulated time
    (``clock_offset_s``, the earlier attempts', plus this one's) and what is left of the limit."""

    def __init__(
        self,
        *args,
        channel,
        screen: tuple[str, dict] | None = None,
        wall_limit_s: float | None = None,
        sim_limit_s: float | None = None,
        clock_offset_s: float = 0.0,
        **kwargs,
    ):
        super().__init__(*args, **kwargs)
        self.channel, self._screen, self.wall_limit_s = channel, screen, wall_limit_s
        self.sim_limit_s, self.clock_offset_s, self._next_clock = sim_limit_s, clock_offset_s, 0.0
        self._start_state, self._next_fall_check = None, 0.0
        self._targets = [entry.name for entry in self.scenario.scene.objects if entry.target]

    def run(self, log_dir):
        """LiveSession.run, the page's ``screen`` (name, fields) shown as the diagram starts."""
        if self._screen is not None:
            self.channel.show(self._screen[0], **self._screen[1])
        return super().run(log_dir)

    def _after_step(self, t: float) -> str | None:

        reason = super()._after_step(t)
        if reason == "Stop":  # the console's Escape
            return "gave up"
        if reason is not None:
            return reason
        if self.wall_limit_s is not None and self.paced.wall_s >= self.wall_limit_s:
            return "time up"
        if self.sim_limit_s is not None and t >= self.sim_limit_s - 1e-9:
            return "timeout"
        if self.sim_limit_s is not None and self.paced.wall_s >= self._next_clock:
            self._next_clock = self.paced.wall_s + CLOCK_PERIOD_S
            self.channel.tell("clock", elapsed_s=self.clock_offset_s + t, left_s=max(self.sim_limit_s - t, 0.0))
        for message in self.channel.poll():
            if message["type"] == "give_up" and self.judge is not None:
                return "gave up"
            if message["type"] == "reset" and self.judge is not None:
                return RESET
            running = "a task" if self.judge is not None else "the training"
            self.channel.refuse(f"{message['type']}: not asked now ({running} is running)")
        if self.judge is not None and self._targets and t >= self._next_fall_check - 1e-9:
            plant = self.handles.plant
            state = task_state(
                plant,
                plant.GetMyContextFromRoot(self.paced.simulator.get_context()),
                self.judge.bodies,
                self.judge.facts,
            )
            self._start_state = self._start_state or state
            self._next_fall_check = t + CHECK_S
            fallen = fallen_objects(state, self._start_state, self._targets)
            if fallen:
                return f"fallen: {', '.join(fallen)}"
        return None


def _with_cameras(scenario, cameras):
    """``scenario`` with ``cameras`` (the console's) if it has none; its own must be the console's."""

    if not scenario.cameras:
        scenario = copy.deepcopy(scenario)
        scenario.cameras = copy.deepcopy(cameras)
        return validate(scenario)
    if [c.name for c in scenario.cameras] != [c.name for c in cameras]:
        raise ConfigurationError(
            f"scenario {scenario.name}: its cameras {[c.name for c in scenario.cameras]} differ "
            f"from the study's console's {[c.name for c in cameras]}; give every condition the same"
        )
    return scenario


class LiveParticipant:
    """Walks one enrolled participant (an open Session) through the protocol in the page."""

    def __init__(self, study, session, channel, console, meshcat, *, say=lambda text: print(text, flush=True)):
        self.study, self.session, self.channel = study, session, channel
        self.console, self.meshcat, self.say = console, meshcat, say

    # --- scenarios and attempts -------------------------------------------------------------------
    def scenario(self, task: str, condition_name: str):

        condition = self.study.protocol.condition(condition_name)
        fix, method = CONFIGS[condition.configuration]
        base = task_scenario(task, None, condition.scenario_text or None, fix=fix, method=method)
        return _with_cameras(live_scenario(base, SIDES, "independent", None), self.console.cameras)

    def attempt(
        self,
        scenario,
        folder,
        task: str | None,
        screen: tuple[str, dict],
        wall_limit_s: float | None = None,
        sim_limit_s: float | None = None,
        clock_offset_s: float = 0.0,
    ):
        """One live session in run folder ``folder``: (its StudyAttempt, its summary, what diverged or None).
        The folder keeps the stylus recording and each camera's video beside it (``stylus.CAMERA.mp4``)."""

        devices = [
            LiveStylus(device, timeout_s=scenario.planner.command_timeout_s) for device in self.console.devices()
        ]
        styluses = arm_modes.styluses_for_mode("independent", SIDES, devices, scenario.omni.R_BD())
        self.console.stop_requested = False
        with RunFolder(folder, COMMAND, force=True, meta={"scenario": scenario.name, "task": task}) as run:
            record = run.path / "stylus.rec"
            writer = RecordingWriter(
                record,
                rate_hz=scenario.omni.rate_hz,
                sides=list(styluses),
                backend="keyboard",
                mode="independent",
                scenario=scenario.name,
            )
            styluses = {side: StylusRecorder(stylus, side, writer) for side, stylus in styluses.items()}
            session, videos = None, None
            try:
                videos = CameraVideoRecorder(
                    scenario.cameras, {c.name: video_path(record, c.name) for c in scenario.cameras}
                )
                session = StudyAttempt(
                    scenario,
                    styluses,
                    self.meshcat,
                    devices=devices,
                    input_name="keyboard",
                    mode="independent",
                    task=task,
                    console=self.console,
                    channel=self.channel,
                    screen=screen,
                    wall_limit_s=wall_limit_s,
                    sim_limit_s=sim_limit_s,
                    clock_offset_s=clock_offset_s,
                    videos=videos,  # with videos, LiveSession renders every camera frame (the console's gate off)
                )
                went = session.run(run.path / "log.parts")
            finally:
                writer.close(session.paced.time if session is not None and session.paced else None)
                if videos is not None:
                    videos.close()
            summary = session.finish(run.path, record)
        for error in videos.errors.values():  # a failed video (a full disk) is reported; the study goes on
            self.say(f"    warning: {error}")
        if session.stopped_by in ("SIGINT", "SIGTERM"):
            raise Interrupted(session.stopped_by)
        return session, summary, went

    # --- the steps ----------------------------------------------------------------------------------
    def train(self) -> None:
        record = self.session.record
        minutes = record["training"]["planned_min"]
        if record["training"]["done_min"] is not None:
            return
        if minutes <= 0:
            self.session.train(0.0)
            return
        first = record["plan"][0]
        self.channel.show("training", minutes=minutes, task=first["task"])
        self.channel.wait("start")
        self.channel.show("wait", text=f"loading the training scene ({first['task']})...")
        scenario = self.scenario(first["task"], first["condition"])
        folder = self.study.path / "runs" / self.session.participant / "training"
        session, _, went = self.attempt(
            scenario, folder, None, ("training_run", {"seconds": 60.0 * minutes}), wall_limit_s=60.0 * minutes
        )
        self.session.train(min(session.paced.wall_s / 60.0, 600.0))
        self.say(
            f"  training: {session.paced.wall_s / 60:.2f} min ({session.paced.time:.1f} s simulated)"
            + (f" (ended early: {went})" if went else "")
        )

    def do_task(self, upcoming: dict) -> dict:
        """The live attempts at ``upcoming`` (Session.next_task's) until done, given up or out of time."""
        run = upcoming["run"]
        if run.exists():  # a kill left it unfinished: the task starts over
            shutil.rmtree(run)
        count = len(self.session.record["plan"])
        base = {
            "index": upcoming["index"],
            "count": count,
            "task": upcoming["task"],
            "condition": upcoming["condition"],
        }
        elapsed, collisions, restarts = 0.0, 0, []
        limit_s = self.study.protocol.timeout_s  # the protocol's time limit, over all attempts
        for attempt in range(1, 1000):
            failures, why = len(restarts), restarts[-1]["why"] if restarts else ""
            self.channel.show("wait", text=f"loading {upcoming['task']}" + (" again" if attempt > 1 else "") + "...")
            scenario = self.scenario(upcoming["task"], upcoming["condition"])
            shown = {"attempt": attempt, "failures": failures, "why": why, "elapsed_s": elapsed, "limit_s": limit_s}
            screen = ("task", {**base, **shown})
            session, summary, went = self.attempt(
                scenario,
                run / f"attempt_{attempt}",
                upcoming["task"],
                screen,
                sim_limit_s=limit_s - elapsed,
                clock_offset_s=elapsed,
            )
            collisions += summary["task"]["collisions"]
            result = {
                "success": False,
                "collisions": collisions,
                "failures": failures,
                "gave_up": False,
                "restarts": restarts,
            }
            if went is not None:
                return {**result, "error": str(SimulationDiverged(went))}
            if session.judge.done:
                return {**result, "success": True, "completion_time_s": elapsed + session.judge.success_t}
            elapsed += session.paced.time
            if session.stopped_by == "gave up":
                return {**result, "failures": failures + 1, "gave_up": True}
            if session.stopped_by == "timeout":  # not done, as the simulated operator's timeout: no failure added
                return result
            if session.stopped_by != RESET and not session.stopped_by.startswith("fallen"):  # the log's end
                return {**result, "error": f"ended by {session.stopped_by} after {elapsed:.0f} s"}
            restarts.append({"attempt": attempt, "at_s": elapsed, "why": session.stopped_by})
            self.say(f"    {upcoming['task']}: {session.stopped_by} at {elapsed:.1f} s; the scene restarts")
        raise ConfigurationError("a thousand attempts at one task")  # not reached by a person

    def ask_score(self, index: int) -> None:
        entry = self.session.record["tasks"][index]
        question = self.study.protocol.difficulty
        self.channel.show(
            "score",
            index=index,
            task=entry["task"],
            success=entry["success"],
            text=question.text,
            low=question.low,
            high=question.high,
        )
        while True:
            message = self.channel.wait("score")
            if message["index"] == index:
                self.session.score(index, message["value"])
                self.channel.accept("score")
                return
            self.channel.refuse(f"score index {message['index']}: the page asks the score of task {index}")

    def run(self) -> None:
        record = self.session.record
        self.train()
        for index, entry in enumerate(record["tasks"]):  # a kill before the score: asked first
            if entry["difficulty"] is None:
                self.ask_score(index)
        while (upcoming := self.session.next_task()) is not None:
            self.channel.show(
                "ready",
                index=upcoming["index"],
                count=len(record["plan"]),
                task=upcoming["task"],
                condition=upcoming["condition"],
                limit_s=self.study.protocol.timeout_s,
            )
            self.channel.wait("start")
            self.session.start_task()
            result = self.do_task(upcoming)
            entry = self.session.end_task(result)
            verdict = f"done in {entry['completion_time_s']:.1f} s" if entry["success"] else "NOT done"
            self.say(
                f"  task {entry['index'] + 1}/{len(record['plan'])} {entry['task']} ({entry['condition']}): "
                f"{verdict}; collisions {entry['collisions']}, failures {entry['failures']}"
            )
            self.ask_score(entry["index"])
        if any(value is None for value in record["survey"].values()):
            protocol = self.study.protocol
            self.channel.show(
                "survey",
                questions=[{"name": q.name, "text": q.text, "low": q.low, "high": q.high} for q in protocol.survey],
            )
            message = self.channel.wait("survey")
            self.session.answer_survey(message["answers"])
            self.channel.accept("survey")
        self.channel.show(
            "done", text=f"participant {self.session.participant}: every task and the survey are recorded"
        )


def _enrol(study, participant: str, channel, hours_flag):
    """The form until the study accepts it; returns the new participant's Session."""
    protocol = study.protocol
    channel.show(
        "form",
        participant=participant,
        above_hours=protocol.training.experienced_above_hours,
        training_minutes=protocol.training.inexperienced_minutes,
    )
    while True:
        form = channel.wait("form")
        hours = form["hours"] if form["hours"] is not None else hours_flag
        try:
            session = study.enrol(participant, form["experience"], hours=hours)
        except ConfigurationError as error:  # e.g. hours that contradict the experience
            channel.refuse(f"form: {error}")
            continue
        channel.accept("form")
        return session


def run_live(args) -> int:
    """``study run`` without --simulated (see the module docstring)."""
    from pydrake.geometry import Meshcat, MeshcatParams

    if args.seed is not None:
        raise ConfigurationError("--seed is the simulated operator's: a live participant has none")
    if args.experience is not None:
        raise ConfigurationError("--experience: a live participant gives it in the page's form")
    study = Study.make(args.study, args.protocol)
    session = None
    if study.record_path(args.participant).exists():
        session = study.resume(args.participant)
        if session.record["simulated"]:
            session.close()
            raise ConfigurationError(
                f"participant {args.participant!r} is a simulated participant; continue it with --simulated"
            )
    try:
        port_number(args.port, "--port")
        try:
            meshcat = Meshcat(MeshcatParams(host="127.0.0.1", port=args.port))
        except RuntimeError as error:
            raise ConfigurationError(f"--port {args.port}: Meshcat cannot listen there ({error})") from None
        channel = StudyChannel(study.protocol, EXPERIENCE)
        # The console's cameras: the first task's scenario's (a resumed participant's first planned task),
        # or Baxter's three at their defaults.
        first = (
            session.record["plan"][0]
            if session is not None
            else {"task": study.protocol.tasks[0], "condition": study.protocol.conditions[0].name}
        )
        condition = study.protocol.condition(first["condition"])
        first_scenario = task_scenario(first["task"], None, condition.scenario_text or None)
        cameras = first_scenario.cameras or [CameraConfig(name=name) for name in CAMERA_NAMES]
        console = LiveConsole(
            cameras,
            list(SIDES),
            list(HALVES),
            meshcat_url=meshcat.web_url(),
            port=args.console_port,
            mounts=[channel.mount],
            safety=live_scenario(first_scenario, SIDES, "independent", None).safety,  # the first attempt's
            head_rate_hz=first_scenario.robot.command_rate_hz,
        )
        console.start()
        try:
            how = "resuming" if session is not None else "new"
            print(
                f"drake-baxter {COMMAND}: participant {args.participant} ({how}): the participant's page is at "
                f"{channel.url}",
                flush=True,
            )
            if session is None:
                session = _enrol(study, args.participant, channel, args.hours)
            record = session.record
            print(
                f"study {study.protocol.name}: participant {args.participant} (number {record['number']}, "
                f"{record['experience']}, live); {len(record['tasks'])} of {len(record['plan'])} tasks done",
                flush=True,
            )
            try:
                LiveParticipant(study, session, channel, console, meshcat).run()
            except Interrupted as stop:
                done = len(record["tasks"])
                stop.kept = (
                    f"{done} finished tasks kept in {study.record_path(args.participant)}; the same command "
                    + (f"resumes at task {done + 1}" if done < len(record["plan"]) else "asks what is left unanswered")
                )
                raise
        finally:
            console.stop()
    finally:
        if session is not None:
            session.close()
    print(
        f"wrote {study.record_path(args.participant)} ({len(record['tasks'])} tasks, complete: "
        f"{record['complete']}); {channel.rejected} page messages refused; "
        f"`drake-baxter study report --study {study.path}` tabulates the study"
    )
    return 0
