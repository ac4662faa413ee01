"""A user study's protocol (thesis 6.2, 6.3): tasks, conditions, design, training, survey; and the
counterbalanced order each participant gets.

A protocol is a YAML file in the study folder (``protocol.yaml``), loaded into :class:`Protocol` with
pydrake's ``yaml_load_typed`` after the bounded pre-parse of :mod:`drake_baxter.yaml_loading`, and
checked by :func:`validate_protocol` (every bad field named). The thesis's protocol is
``diagrams/studies/thesis.yaml``.

Conditions name the chapter 6 configurations of :mod:`drake_baxter.jobs.reproduce_ch6` (``CONFIGS``:
a wiring and a planner) plus optional scenario text layered over each task's scenario. Orders are
counterbalanced by a Latin square: for an even number of conditions the balanced Williams square
(each condition once in each position, each ordered pair adjacent once); for an odd number the
Williams pair of squares (the cyclic square and its mirror: each ordered pair adjacent twice in the
2k rows). Participant number n gets row n modulo the number of rows.

(No ``from __future__ import annotations`` here: ``yaml_load_typed`` needs real annotations.)
"""

import dataclasses
import re
from dataclasses import dataclass, field

from pydrake.common.yaml import yaml_load_typed

from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs.reproduce_ch6 import CONFIGS, config_scenario
from drake_baxter.scenario import SCENARIO_DIR
from drake_baxter.tasks.catalog import TASKS
from drake_baxter.yaml_loading import load_yaml_text, read_yaml_file

__all__ = [
    "DEFAULT_PROTOCOL",
    "DESIGNS",
    "EXPERIENCE",
    "PROTOCOL_NAME",
    "Condition",
    "Protocol",
    "Question",
    "Training",
    "condition_order",
    "latin_square",
    "load_protocol",
    "participant_plan",
    "validate_protocol",
]

#: The thesis's protocol (6.2, 6.3, table 6.1).
DEFAULT_PROTOCOL = SCENARIO_DIR / "studies" / "thesis.yaml"
#: The protocol's file name inside a study folder.
PROTOCOL_NAME = "protocol.yaml"
#: "within": every participant does every condition (in a counterbalanced order); "between": each
#: participant does one condition (assigned in turn from the participant's number).
DESIGNS = ("within", "between")
#: A participant's experience, as the thesis grouped its 22 subjects (6.3).
EXPERIENCE = ("experienced", "inexperienced")
#: A condition, question or study name: it becomes a folder name and a JSON key.
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
#: The widest answer scale a question may have (the thesis's are 1 to 10).
SCALE_RANGE = (0, 100)


@dataclass
class Condition:
    """One configuration the study compares."""

    # Its name (letters, digits, _ and -; at most 64): the records' and the report's label.
    name: str = "recommended"
    # A configuration of drake_baxter/jobs/reproduce_ch6.py CONFIGS (recommended, thesis_wiring, pinv,
    # drake_qp, thesis_system, measured_step): the wiring (--fix), the planner (--method) and, for
    # thesis_system, its Omni rate, collision force and joint sensing, each task runs with.
    configuration: str = "recommended"
    # YAML layered over each task's scenario (as --scenario-text), e.g. "{omni: {rate_hz: 500}}"; empty: none.
    scenario_text: str = ""


@dataclass
class Question:
    """One survey question, answered on a whole-number scale."""

    # Its key in the record's survey (letters, digits, _ and -).
    name: str = ""
    # The question as the participant reads it.
    text: str = ""
    # The scale's ends, whole numbers in [0, 100], low < high (the thesis's: 1 to 10).
    low: int = 1
    high: int = 10


@dataclass
class Training:
    """Who counts as experienced, and the training the others get first (thesis 6.3)."""

    # Hours with the system above which a participant is "experienced", in [0, 1000] (the thesis's: 4).
    experienced_above_hours: float = 4.0
    # Training before the tests for an inexperienced participant [min], in [0, 600] (the thesis's: 40).
    inexperienced_minutes: float = 40.0


@dataclass
class Protocol:
    """A user study: what each participant does, in which order, and what they are asked."""

    # The study's name (letters, digits, _ and -).
    name: str = "thesis_ch6"
    # The tasks in the order each condition's block runs them: names of drake_baxter/tasks/catalog.py.
    tasks: list[str] = field(default_factory=list)
    # The configurations compared (at least one; names unique).
    conditions: list[Condition] = field(default_factory=lambda: [Condition()])
    # One of DESIGNS.
    design: str = "within"
    # The time limit per task [s] of simulated time (the simulated operator's and a person's), in (0, 3600].
    timeout_s: float = 240.0
    training: Training = field(default_factory=Training)
    # The difficulty score asked after each task (its name is unused: the record keeps it per task).
    difficulty: Question = field(default_factory=lambda: Question("difficulty", "How difficult was this task?"))
    # The survey at the end (names unique).
    survey: list[Question] = field(default_factory=list)

    def condition(self, name: str) -> Condition:
        """The condition named ``name``."""
        for entry in self.conditions:
            if entry.name == name:
                return entry
        raise ConfigurationError(
            f"unknown condition {name!r}; the protocol's are {', '.join(c.name for c in self.conditions)}"
        )

    def question(self, name: str) -> Question:
        """The survey question named ``name``."""
        for entry in self.survey:
            if entry.name == name:
                return entry
        raise ConfigurationError(
            f"unknown survey question {name!r}; the protocol's are {', '.join(q.name for q in self.survey)}"
        )


def _plain_name(value, where: str) -> str:
    if not isinstance(value, str) or not _NAME.match(value):
        raise ConfigurationError(f"{where} {value!r}: must be a plain name (letters, digits, _ and -, at most 64)")
    return value


def _question(question: Question, where: str) -> None:
    _plain_name(question.name, f"{where}.name")
    low, high = question.low, question.high
    if not (SCALE_RANGE[0] <= low < high <= SCALE_RANGE[1]):
        raise ConfigurationError(
            f"{where}: the scale {low} to {high} must have whole-number ends in "
            f"[{SCALE_RANGE[0]}, {SCALE_RANGE[1]}], low < high"
        )


def _check_scenario_text(condition: Condition, tasks: list[str], where: str) -> None:

    for task in tasks:
        try:
            config_scenario(condition.configuration, task, condition.scenario_text)
        except ConfigurationError as error:
            raise ConfigurationError(f"{where}: {error}") from None


def validate_protocol(protocol: Protocol) -> Protocol:
    """Checks every field (the comments' ranges); returns the protocol, or raises naming the bad field."""

    _plain_name(protocol.name, "name")
    if not protocol.tasks:
        raise ConfigurationError("tasks: a protocol needs at least one task")
    for i, task in enumerate(protocol.tasks):
        if task not in TASKS:
            raise ConfigurationError(f"tasks[{i}]: unknown task {task!r}; the tasks are {', '.join(TASKS)}")
    if len(set(protocol.tasks)) != len(protocol.tasks):
        raise ConfigurationError("tasks: a task is listed twice")
    if not protocol.conditions:
        raise ConfigurationError("conditions: a protocol needs at least one condition")
    for i, condition in enumerate(protocol.conditions):
        _plain_name(condition.name, f"conditions[{i}].name")
        if condition.configuration not in CONFIGS:
            raise ConfigurationError(
                f"conditions[{i}].configuration: unknown configuration "
                f"{condition.configuration!r}; the configurations are {', '.join(CONFIGS)}"
            )
        if condition.scenario_text:  # refused now, not at the participant's third task
            _check_scenario_text(condition, protocol.tasks, f"conditions[{i}].scenario_text")
    names = [c.name for c in protocol.conditions]
    if len(set(names)) != len(names):
        raise ConfigurationError(f"conditions: two conditions are named alike ({', '.join(names)})")
    if protocol.design not in DESIGNS:
        raise ConfigurationError(f"design {protocol.design!r}: must be one of {', '.join(DESIGNS)}")
    if not (0 < protocol.timeout_s <= 3600):
        raise ConfigurationError(f"timeout_s {protocol.timeout_s!r}: must be in (0, 3600] s")
    if not (0 <= protocol.training.experienced_above_hours <= 1000):
        raise ConfigurationError("training.experienced_above_hours: must be in [0, 1000] h")
    if not (0 <= protocol.training.inexperienced_minutes <= 600):
        raise ConfigurationError("training.inexperienced_minutes: must be in [0, 600] min")
    _question(protocol.difficulty, "difficulty")
    for i, question in enumerate(protocol.survey):
        _question(question, f"survey[{i}]")
    asked = [q.name for q in protocol.survey]
    if len(set(asked)) != len(asked):
        raise ConfigurationError("survey: two questions are named alike")
    return protocol


def load_protocol(filename=None, *, data: str | None = None) -> Protocol:
    """Loads and validates a protocol file (default: the thesis's) or YAML text.

    Raises:
        ConfigurationError: "malformed protocol SOURCE...: ..." for text that is not a protocol,
            "invalid protocol SOURCE: FIELD: ..." for a value out of range or an unknown name.
    """
    if data is None:
        filename = DEFAULT_PROTOCOL if filename is None else filename
        source, text = str(filename), read_yaml_file(filename, what="protocol file")
    else:
        source, text = "<string>", data
    try:
        plain = load_yaml_text(text, source)
    except ConfigurationError as error:
        raise ConfigurationError(f"malformed protocol {error}") from None
    if not isinstance(plain, dict):
        raise ConfigurationError(f"malformed protocol {source}: must be a mapping of Protocol fields")
    known = {f.name for f in dataclasses.fields(Protocol)}
    unknown = sorted(str(key) for key in plain if key not in known)
    if unknown:
        raise ConfigurationError(
            f"malformed protocol {source}: unknown field {unknown[0]!r}; Protocol has {', '.join(sorted(known))}"
        )
    try:
        protocol = yaml_load_typed(schema=Protocol, data=text)
    except (RuntimeError, TypeError, ValueError, KeyError, AssertionError, OverflowError) as error:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ConfigurationError(f"malformed protocol {source}: {first}") from None
    try:
        return validate_protocol(protocol)
    except ConfigurationError as error:
        raise ConfigurationError(f"invalid protocol {source}: {error}") from None


def latin_square(count: int) -> list[list[int]]:
    """The rows of a Williams design for ``count`` conditions (0 .. count-1): ``count`` rows when it is
    even, 2 ``count`` when it is odd (the square and its mirror). Each column of each square holds every
    condition once; each ordered pair of conditions is adjacent once per square (even) or twice in all (odd)."""
    if not (isinstance(count, int) and 1 <= count <= 64):
        raise ConfigurationError(f"latin_square needs 1 to 64 conditions, got {count!r}")
    # The first row 0, 1, k-1, 2, k-2, ...; row r adds r to every entry (mod k).
    first, low, high = [0], 1, count - 1
    while len(first) < count:
        first.append(low)
        low += 1
        if len(first) < count:
            first.append(high)
            high -= 1
    square = [[(entry + r) % count for entry in first] for r in range(count)]
    return square if count % 2 == 0 else square + [row[::-1] for row in square]


def condition_order(protocol: Protocol, number: int) -> list[str]:
    """The conditions participant ``number`` (0, 1, ...) does, in order: a Latin square's row (within),
    or the one condition of its turn (between)."""
    if not (isinstance(number, int) and number >= 0):
        raise ConfigurationError(f"participant number {number!r}: must be a whole number >= 0")
    names = [c.name for c in protocol.conditions]
    if protocol.design == "between":
        return [names[number % len(names)]]
    rows = latin_square(len(names))
    return [names[i] for i in rows[number % len(rows)]]


def participant_plan(protocol: Protocol, number: int) -> list[dict]:
    """Every task participant ``number`` does, in order: [{"condition", "task"}], each condition's block
    running the protocol's tasks in their order."""
    return [
        {"condition": condition, "task": task}
        for condition in condition_order(protocol, number)
        for task in protocol.tasks
    ]
