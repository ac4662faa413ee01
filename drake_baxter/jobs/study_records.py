"""A study folder and its participants' records: what the console (later) and ``study run`` call.

A study folder holds::

    protocol.yaml            the protocol (copied in when the study is made; it governs afterwards)
    record.schema.json       RECORD_SCHEMA, the participant record's JSON Schema
    participants/ID.json     one record per participant (pseudonymous: an id and experience, no names)
    runs/ID/NN_COND_TASK/    each task's run folder (log, task.json, plots): replayed and re-scored from it

A record is rewritten atomically (outputs.write_json: a temporary file, flushed, renamed) when a
task starts and when it ends, so a kill at any moment leaves either the previous record or the new
one, never a torn file, and every finished task stays. A participant killed mid-task resumes at that
task (its unfinished run folder is replaced). While a session is open it holds an exclusive lock
(``participants/ID.lock``, flock: it dies with its process), so two sessions of one participant cannot
interleave; enrolment holds ``participants/.enrol.lock`` so two new participants get distinct numbers.

The session's calls, in the order a participant meets them: :meth:`Study.enrol` (or :meth:`Study.resume`),
:meth:`Session.train`, then per task :meth:`Session.start_task`, :meth:`Session.end_task`,
:meth:`Session.score`; at the end :meth:`Session.answer_survey`.
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import json
import os
import re
import shutil
from pathlib import Path

from drake_baxter.errors import ConfigurationError, OutputError
from drake_baxter.jobs.study_protocol import (
    DEFAULT_PROTOCOL,
    EXPERIENCE,
    PROTOCOL_NAME,
    Protocol,
    load_protocol,
    participant_plan,
)
from drake_baxter.outputs import write_json

__all__ = ["RECORD_SCHEMA", "SCHEMA_ID", "Session", "Study", "check_record"]

SCHEMA_ID = "drake-baxter/study-participant/1"
_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,31}$")
_PARTICIPANTS, _RUNS, _SCHEMA_NAME = "participants", "runs", "record.schema.json"

_COUNT = {"type": "integer", "minimum": 0}
_SECONDS = {"type": ["number", "null"], "minimum": 0}
_TIME = {"type": "string", "description": "ISO 8601 local time with its offset"}
#: The participant record, as a JSON Schema (draft 2020-12); check_record enforces it.
RECORD_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": SCHEMA_ID,
    "title": "drake-baxter study participant record",
    "type": "object",
    "required": [
        "schema",
        "study",
        "participant",
        "number",
        "experience",
        "simulated",
        "seed",
        "created",
        "updated",
        "training",
        "plan",
        "tasks",
        "current",
        "survey",
        "complete",
    ],
    "properties": {
        "schema": {"const": SCHEMA_ID},
        "study": {"type": "string", "description": "the protocol's name"},
        "participant": {"type": "string", "pattern": _ID.pattern, "description": "pseudonymous id (no names)"},
        "number": {**_COUNT, "description": "enrolment order; picks the counterbalanced order"},
        "experience": {"enum": list(EXPERIENCE)},
        "hours": {"type": ["number", "null"], "minimum": 0, "description": "hours with the system before"},
        "simulated": {"type": "boolean", "description": "true: the simulated operator did the tasks"},
        "seed": {"type": ["integer", "null"], "minimum": 0, "description": "the simulated operator's seed"},
        "created": _TIME,
        "updated": _TIME,
        "training": {
            "type": "object",
            "required": ["planned_min", "done_min"],
            "properties": {
                "planned_min": {"type": "number", "minimum": 0},
                "done_min": {"type": ["number", "null"], "minimum": 0},
            },
        },
        "plan": {
            "type": "array",
            "description": "every task in order",
            "items": {
                "type": "object",
                "required": ["condition", "task"],
                "properties": {"condition": {"type": "string"}, "task": {"type": "string"}},
            },
        },
        "tasks": {
            "type": "array",
            "description": "the finished tasks, plan[i] for tasks[i]",
            "items": {
                "type": "object",
                "required": [
                    "index",
                    "condition",
                    "task",
                    "started",
                    "ended",
                    "success",
                    "completion_time_s",
                    "collisions",
                    "failures",
                    "gave_up",
                    "difficulty",
                    "run",
                ],
                "properties": {
                    "index": _COUNT,
                    "condition": {"type": "string"},
                    "task": {"type": "string"},
                    "started": _TIME,
                    "ended": _TIME,
                    "success": {"type": "boolean"},
                    "completion_time_s": _SECONDS,
                    "collisions": _COUNT,
                    "failures": {**_COUNT, "description": "start-overs after a drop or a stuck reach, and giving up"},
                    "gave_up": {"type": "boolean"},
                    "difficulty": {"type": ["integer", "null"], "description": "the protocol's difficulty scale"},
                    "run": {"type": ["string", "null"], "description": "the run folder, relative to the study"},
                    "error": {"type": ["string", "null"]},
                    "restarts": {
                        "type": "array",
                        "description": "a live task's scene restarts (each also a failure): a fallen object or "
                        "the page's reset",
                        "items": {
                            "type": "object",
                            "required": ["attempt", "at_s", "why"],
                            "properties": {
                                "attempt": {**_COUNT, "description": "the attempt that ended (1, 2, ...)"},
                                "at_s": {"type": "number", "minimum": 0, "description": "simulated time into the task"},
                                "why": {"type": "string", "description": "'reset asked' or 'fallen: OBJECT'"},
                            },
                        },
                    },
                },
            },
        },
        "current": {
            "type": ["object", "null"],
            "description": "the task started and not ended",
            "required": ["index", "started"],
            "properties": {"index": _COUNT, "started": _TIME},
        },
        "survey": {
            "type": "object",
            "description": "question name -> answer (null: not answered)",
            "additionalProperties": {"type": ["integer", "null"]},
        },
        "complete": {"type": "boolean"},
    },
}

_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}


def _is(value, kind: str) -> bool:
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, _TYPES[kind])


def _check(value, schema: dict, where: str) -> None:
    """The subset of JSON Schema RECORD_SCHEMA uses: type, const, enum, required, properties,
    additionalProperties, items, minimum, pattern."""
    kinds = schema.get("type")
    if kinds is not None:
        kinds = [kinds] if isinstance(kinds, str) else kinds
        if not any(_is(value, kind) for kind in kinds):
            raise ConfigurationError(f"{where}: must be {' or '.join(kinds)}, got {value!r}")
    if "const" in schema and value != schema["const"]:
        raise ConfigurationError(f"{where}: must be {schema['const']!r}, got {value!r}")
    if "enum" in schema and value not in schema["enum"]:
        raise ConfigurationError(f"{where}: must be one of {', '.join(schema['enum'])}, got {value!r}")
    if "minimum" in schema and _is(value, "number") and value < schema["minimum"]:
        raise ConfigurationError(f"{where}: must be >= {schema['minimum']}, got {value!r}")
    if "pattern" in schema and isinstance(value, str) and not re.match(schema["pattern"], value):
        raise ConfigurationError(f"{where}: {value!r} does not match {schema['pattern']}")
    if isinstance(value, dict):
        for key in schema.get("required", []):
            if key not in value:
                raise ConfigurationError(f"{where}: lacks {key!r}")
        for key, item in value.items():
            sub = schema.get("properties", {}).get(key, schema.get("additionalProperties"))
            if isinstance(sub, dict):
                _check(item, sub, f"{where}.{key}")
    if isinstance(value, list) and "items" in schema:
        for i, item in enumerate(value):
            _check(item, schema["items"], f"{where}[{i}]")


def check_record(record, source: str = "record") -> dict:
    """``record`` if it is a participant record (RECORD_SCHEMA), else one error naming the bad field."""
    _check(record, RECORD_SCHEMA, source)
    return record


def _now() -> str:
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


def _participant_id(participant) -> str:
    if not isinstance(participant, str) or not _ID.match(participant):
        raise ConfigurationError(
            f"participant id {participant!r}: must be a pseudonymous code (letters, digits, "
            "_ and -, at most 32), never a name"
        )
    return participant


def _answer(value, low: int, high: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not (low <= value <= high):
        raise ConfigurationError(f"{what} {value!r}: must be a whole number from {low} to {high}")
    return value


@contextlib.contextmanager
def _flock(path: Path, busy: str):
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise OutputError(busy) from None
        yield
    finally:
        os.close(fd)


class Study:
    """A study folder (see the module docstring). ``Study(path)`` opens an existing one; ``Study.make``
    makes one (or opens it if it is one already)."""

    def __init__(self, path):
        self.path = Path(path)
        if not (self.path / PROTOCOL_NAME).is_file():
            raise ConfigurationError(f"--study {self.path}: not a study folder (no {PROTOCOL_NAME})")
        self.protocol: Protocol = load_protocol(self.path / PROTOCOL_NAME)

    @classmethod
    def make(cls, path, protocol_file=None) -> Study:
        """Makes a study folder at ``path`` with a copy of ``protocol_file`` (default: the thesis's); a
        folder that is already a study is opened (and ``protocol_file``, if given, must be its protocol)."""
        path = Path(path)
        if (path / PROTOCOL_NAME).is_file():
            study = cls(path)
            if protocol_file is not None and Path(protocol_file).read_bytes() != (path / PROTOCOL_NAME).read_bytes():
                raise ConfigurationError(
                    f"--protocol {protocol_file}: the study {path} has another protocol "
                    f"({path / PROTOCOL_NAME}); a study keeps the protocol it began with"
                )
            return study
        source = Path(protocol_file) if protocol_file is not None else DEFAULT_PROTOCOL
        load_protocol(source)  # refused before anything is made
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise OutputError(
                f"--study {path}: exists and is not a study folder (no {PROTOCOL_NAME}); choose a new or empty folder"
            )
        path.mkdir(parents=True, exist_ok=True)
        write_json(path / _SCHEMA_NAME, RECORD_SCHEMA)
        shutil.copyfile(source, path / f".{PROTOCOL_NAME}.tmp")
        os.replace(path / f".{PROTOCOL_NAME}.tmp", path / PROTOCOL_NAME)
        return cls(path)

    # -- where things are

    def record_path(self, participant: str) -> Path:
        return self.path / _PARTICIPANTS / f"{_participant_id(participant)}.json"

    def run_path(self, participant: str, index: int, entry: dict) -> Path:
        """Task ``index``'s run folder (``entry``: the plan's)."""
        return self.path / _RUNS / participant / f"{index:02d}_{entry['condition']}_{entry['task']}"

    def records(self) -> list[dict]:
        """Every participant's record, by participant number."""
        folder = self.path / _PARTICIPANTS
        found = [self._read(path) for path in sorted(folder.glob("*.json"))] if folder.is_dir() else []
        return sorted(found, key=lambda record: record["number"])

    def _read(self, path: Path) -> dict:
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as error:
            raise ConfigurationError(f"participant record {path}: unreadable ({error})") from None
        return check_record(record, f"participant record {path}")

    # -- sessions

    def enrol(
        self,
        participant: str,
        experience: str,
        *,
        hours: float | None = None,
        simulated: bool = False,
        seed: int | None = None,
    ) -> Session:
        """A new participant's session (its record written at once); a used id is refused."""
        _participant_id(participant)
        if experience not in EXPERIENCE:
            raise ConfigurationError(f"experience {experience!r}: must be one of {', '.join(EXPERIENCE)}")
        if hours is not None and not (isinstance(hours, (int, float)) and 0 <= hours <= 1e5):
            raise ConfigurationError(f"hours {hours!r}: must be a number of hours >= 0")
        above = self.protocol.training.experienced_above_hours
        if hours is not None and (hours > above) != (experience == "experienced"):
            raise ConfigurationError(
                f"experience {experience!r} with {hours:g} h: the protocol counts more than {above:g} h as experienced"
            )
        if seed is not None and not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
            raise ConfigurationError(f"--seed {seed!r}: must be a whole number >= 0")
        (self.path / _PARTICIPANTS).mkdir(parents=True, exist_ok=True)
        with _flock(
            self.path / _PARTICIPANTS / ".enrol.lock", f"--study {self.path}: another enrolment is under way; try again"
        ):
            if self.record_path(participant).exists():
                raise ConfigurationError(
                    f"participant id {participant!r} is already used in {self.path}; "
                    "choose another id (or resume that participant's unfinished session)"
                )
            protocol = self.protocol
            number = len(list((self.path / _PARTICIPANTS).glob("*.json")))
            if simulated and seed is None:  # distinct simulated participants by default
                seed = number
            now = _now()
            record = {
                "schema": SCHEMA_ID,
                "study": protocol.name,
                "participant": participant,
                "number": number,
                "experience": experience,
                "hours": hours,
                "simulated": simulated,
                "seed": seed,
                "created": now,
                "updated": now,
                "training": {
                    "planned_min": protocol.training.inexperienced_minutes if experience == "inexperienced" else 0.0,
                    "done_min": None,
                },
                "plan": participant_plan(protocol, number),
                "tasks": [],
                "current": None,
                "survey": {q.name: None for q in protocol.survey},
                "complete": False,
            }
            check_record(record)
            write_json(self.record_path(participant), record)
        return Session(self, participant)

    def resume(self, participant: str) -> Session:
        """An unfinished participant's session (a finished one is refused: its id is used)."""
        path = self.record_path(participant)
        if not path.exists():
            raise ConfigurationError(f"participant {participant!r} has no record in {self.path}")
        session = Session(self, participant)
        if session.record["complete"]:
            session.close()
            raise ConfigurationError(
                f"participant id {participant!r} is already used in {self.path} (its record is "
                "complete); choose another id"
            )
        return session


class Session:
    """One participant's session: holds the participant's lock until :meth:`close` (or the ``with``'s end)."""

    def __init__(self, study: Study, participant: str):
        self.study, self.participant = study, participant
        self._lock = _flock(
            study.path / _PARTICIPANTS / f"{participant}.lock",
            f"participant {participant!r}: another session of this participant is open now",
        )
        self._lock.__enter__()
        try:
            self.record = study._read(study.record_path(participant))
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    def close(self) -> None:
        if self._lock is not None:
            self._lock.__exit__(None, None, None)
            self._lock = None

    def _write(self) -> None:
        self.record["updated"] = _now()
        check_record(self.record)
        write_json(self.study.record_path(self.participant), self.record)

    # -- the participant's steps

    def next_task(self) -> dict | None:
        """The next task to do: {"index", "condition", "task", "run"} (the run folder), or None when all are done."""
        index = len(self.record["tasks"])
        if index >= len(self.record["plan"]):
            return None
        entry = self.record["plan"][index]
        return {"index": index, **entry, "run": self.study.run_path(self.participant, index, entry)}

    def train(self, minutes: float) -> None:
        """Records the training done [min] (the protocol plans inexperienced_minutes for the inexperienced)."""
        if isinstance(minutes, bool) or not isinstance(minutes, (int, float)) or not (0 <= minutes <= 600):
            raise ConfigurationError(f"training minutes {minutes!r}: must be in [0, 600]")
        self.record["training"]["done_min"] = float(minutes)
        self._write()

    def start_task(self) -> dict:
        """Marks the next task started (a task started before and not ended is started again)."""
        upcoming = self.next_task()
        if upcoming is None:
            raise ConfigurationError(f"participant {self.participant!r} has done every task of the protocol")
        self.record["current"] = {"index": upcoming["index"], "started": _now()}
        self._write()
        return upcoming

    def end_task(self, result: dict) -> dict:
        """Records the started task's result (a task report's success, completion_time_s, collisions,
        failures, gave_up; and error, if the run failed; a live task's restarts); written at once. Returns
        the task's entry."""
        current = self.record["current"]
        if current is None:
            raise ConfigurationError("end_task: no task was started")
        index = current["index"]
        entry = self.record["plan"][index]
        run = self.study.run_path(self.participant, index, entry)
        done = {
            "index": index,
            **entry,
            "started": current["started"],
            "ended": _now(),
            "success": bool(result.get("success")),
            "completion_time_s": result.get("completion_time_s") if result.get("success") else None,
            "collisions": result.get("collisions", 0),
            "failures": result.get("failures", 0),
            "gave_up": bool(result.get("gave_up", False)),
            "difficulty": None,
            "run": run.relative_to(self.study.path).as_posix() if run.exists() else None,
            "error": result.get("error"),
            "restarts": result.get("restarts", []),
        }
        check_record({**self.record, "tasks": [done]}, "end_task result")
        self.record["tasks"].append(done)
        self.record["current"] = None
        self._finish_if_done()
        self._write()
        return done

    def score(self, index: int, value: int) -> None:
        """The participant's difficulty score of finished task ``index``, on the protocol's scale."""
        tasks = self.record["tasks"]
        if not (isinstance(index, int) and 0 <= index < len(tasks)):
            raise ConfigurationError(f"score: task {index!r} is not a finished task (0 to {len(tasks) - 1})")
        scale = self.study.protocol.difficulty
        tasks[index]["difficulty"] = _answer(value, scale.low, scale.high, f"difficulty score of task {index}")
        self._write()

    def answer_survey(self, answers: dict) -> None:
        """The survey's answers {question name: whole number on its scale}; every question must be answered."""
        protocol = self.study.protocol
        if not isinstance(answers, dict):
            raise ConfigurationError("survey answers: must be a mapping of question name to score")
        for name, value in answers.items():
            question = protocol.question(name)
            _answer(value, question.low, question.high, f"survey answer {name}")
        missing = [q.name for q in protocol.survey if q.name not in answers]
        if missing:
            raise ConfigurationError(f"survey answers: {', '.join(missing)} not answered")
        self.record["survey"] = {q.name: answers[q.name] for q in protocol.survey}
        self._finish_if_done()
        self._write()

    def _finish_if_done(self) -> None:
        all_done = len(self.record["tasks"]) == len(self.record["plan"])
        answered = self.record["simulated"] or all(v is not None for v in self.record["survey"].values())
        self.record["complete"] = all_done and answered
