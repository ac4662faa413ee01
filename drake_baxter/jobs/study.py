"""``drake-baxter study run`` and ``study report``: one participant through a study's protocol, and the
thesis's tables and figures (6.10 to 6.15, table 6.1) from the records.

``study run --study DIR --participant ID --simulated [--seed N]`` makes the study folder if it is new
(with ``--protocol FILE``, default the thesis's diagrams/studies/thesis.yaml), enrols the participant
(or resumes an unfinished one) and has the simulated operator (jobs/task.py's run, the chapter 6 task
runner) do each task of the participant's plan, in its counterbalanced order and condition; the record
(jobs/study_records.py) is rewritten as each task starts and ends. Its survey stays empty and the
record says it is simulated. Without ``--simulated`` a person is the participant, in the console's
study page (jobs/study_live.py).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from drake_baxter.errors import ConfigurationError, Interrupted, SimulationDiverged
from drake_baxter.jobs.reproduce_ch6 import config_scenario
from drake_baxter.jobs.study_live import run_live
from drake_baxter.jobs.study_protocol import EXPERIENCE
from drake_baxter.jobs.study_records import Study
from drake_baxter.jobs.study_report import study_summary, write_report
from drake_baxter.jobs.task import run_to_folder
from drake_baxter.outputs import RunFolder

__all__ = ["add_arguments", "run", "run_participant", "simulated_task"]


def simulated_task(study, upcoming: dict, seed: int, *, progress: bool = False) -> dict:
    """The simulated operator does ``upcoming`` (Session.next_task's) into its run folder; returns the
    task report (task.json), or a failed result naming the error when the physics diverged."""

    condition = study.protocol.condition(upcoming["condition"])
    scenario = config_scenario(
        condition.configuration,
        upcoming["task"],
        condition.scenario_text or None,
        seed=seed,
        timeout_s=study.protocol.timeout_s,
    )
    try:  # force: a run folder a kill left unfinished is replaced
        return run_to_folder(upcoming["task"], scenario, seed, upcoming["run"], force=True, progress=progress)
    except SimulationDiverged as error:  # a result too: the task failed, the study goes on
        return {
            "success": False,
            "completion_time_s": None,
            "collisions": 0,
            "failures": 0,
            "gave_up": False,
            "error": str(error),
        }


def run_participant(session, do_task, say=print) -> int:
    """Does every task of the session's plan not yet done, each through ``do_task(upcoming) -> result``,
    recording its start and end; returns how many it did."""
    done = 0
    while (upcoming := session.next_task()) is not None:
        session.start_task()
        result = do_task(upcoming)
        entry = session.end_task(result)
        done += 1
        verdict = f"done in {entry['completion_time_s']:.1f} s" if entry["success"] else "NOT done"
        say(
            f"  task {entry['index'] + 1}/{len(session.record['plan'])} {entry['task']} ({entry['condition']}): "
            f"{verdict}; collisions {entry['collisions']}, failures {entry['failures']}"
        )
    return done


def _open_session(study, args):
    if study.record_path(args.participant).exists():
        session = study.resume(args.participant)
        record = session.record
        for flag, given, kept in (
            ("--experience", args.experience, record["experience"]),
            ("--seed", args.seed, record["seed"]),
        ):
            if given is not None and given != kept:
                session.close()
                raise ConfigurationError(
                    f"{flag} {given!r}: participant {args.participant!r} was enrolled with "
                    f"{kept!r}; resume without it or with the same value"
                )
        if not record["simulated"]:
            session.close()
            raise ConfigurationError(
                f"participant {args.participant!r} is a live participant; "
                "--simulated cannot continue a person's session"
            )
        return session, f"resuming at task {len(record['tasks']) + 1} of {len(record['plan'])}"
    return study.enrol(args.participant, args.experience, hours=args.hours, simulated=True, seed=args.seed), "enrolled"


def _run(args: argparse.Namespace) -> int:

    if not args.simulated:
        return run_live(args)
    if args.experience is None and not (Path(args.study) / "participants" / f"{args.participant}.json").exists():
        raise ConfigurationError("--experience is needed for a new participant (experienced or inexperienced)")
    study = Study.make(args.study, args.protocol)
    session, how = _open_session(study, args)
    with session:
        record = session.record
        print(
            f"study {study.protocol.name}: participant {args.participant} (number {record['number']}, "
            f"{record['experience']}, simulated, seed {record['seed']}) {how}; order "
            f"{' -> '.join(dict.fromkeys(entry['condition'] for entry in record['plan']))}",
            flush=True,
        )
        try:
            run_participant(
                session, lambda upcoming: simulated_task(study, upcoming, record["seed"], progress=args.progress)
            )
        except Interrupted as stop:
            stop.kept = (
                f"{len(record['tasks'])} finished tasks kept in {study.record_path(args.participant)}; "
                f"the same command resumes at task {len(record['tasks']) + 1}"
            )
            raise
    print(
        f"wrote {study.record_path(args.participant)} ({len(record['tasks'])} tasks, complete: "
        f"{record['complete']}); `drake-baxter study report --study {study.path}` tabulates the study"
    )
    return 0


def _report(args: argparse.Namespace) -> int:

    study = Study(args.study)
    out = Path(args.out) if args.out else study.path / "report"
    summary = study_summary(study.protocol, study.records())
    with RunFolder(out, "study-report", force=True) as folder:
        paths = write_report(folder.path, study.protocol, summary)
    print(
        f"study {study.protocol.name}: {summary['participants']} participants "
        f"({summary['simulated']} simulated); wrote " + ", ".join(str(p) for p in paths)
    )
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:

    jobs = parser.add_subparsers(dest="study_command", required=True)
    run_parser = jobs.add_parser("run", help="one participant through the study's protocol")
    run_parser.add_argument("--study", required=True, help="the study folder (made if new)")
    run_parser.add_argument("--participant", required=True, help="a pseudonymous id (no names): e.g. P01")
    run_parser.add_argument(
        "--protocol",
        help="a new study's protocol (default: the thesis's, "
        "diagrams/studies/thesis.yaml); a study keeps the one it began with",
    )
    run_parser.add_argument(
        "--experience",
        choices=EXPERIENCE,
        help="a new simulated participant's experience (a person gives it in the page's form)",
    )
    run_parser.add_argument("--hours", type=float, help="a new participant's hours with the system")
    run_parser.add_argument("--simulated", action="store_true", help="the simulated operator is the participant")
    run_parser.add_argument(
        "--seed", type=int, help="the simulated operator's seed (default: the participant's number)"
    )
    run_parser.add_argument("--progress", action="store_true", help="show each task's progress bar")
    run_parser.add_argument(
        "--port",
        type=int,
        default=0,
        help="a live participant's Meshcat port (default 0: any free one; 127.0.0.1 only)",
    )
    run_parser.add_argument(
        "--console-port",
        type=int,
        default=0,
        help="a live participant's console port, which "
        "serves the study's page (default 0: any free one; 127.0.0.1 only)",
    )
    run_parser.set_defaults(run=_run)
    report_parser = jobs.add_parser("report", help="table 6.1 and figures 6.10 to 6.15 from the study's records")
    report_parser.add_argument("--study", required=True, help="the study folder")
    report_parser.add_argument("--out", help="the report's folder (default: STUDY/report; replaced each time)")
    report_parser.set_defaults(run=_report)


def run(args: argparse.Namespace) -> int:
    return args.run(args)
