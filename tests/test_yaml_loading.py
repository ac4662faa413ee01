"""Issue 15, family 1 (and the YAML part of 6 and 9): the bounded YAML pre-parse every scenario goes through."""

import re

import pytest

from drake_baxter.errors import ConfigurationError
from drake_baxter.scenario import load_scenario
from drake_baxter.yaml_loading import MAX_YAML_BYTES, MAX_YAML_DEPTH, MAX_YAML_NODES, load_yaml_text, read_yaml_file


@pytest.mark.parametrize(
    "text, line, column",
    [
        ("omni: {rate_hz: 10\nplanner: {}\n", 2, 8),  # a missing bracket: found where the parser gives up
        ("omni:\n\trate_hz: 10\n", 2, 1),  # a tab
        ("duration_s: *nowhere\n", 1, 13),  # an undefined alias
        ("duration_s: 1\n---\nduration_s: 2\n", 2, 1),  # two documents
        ("duration_s: !seconds 3\n", 1, 13),  # a tag outside the core schema
        ("a: 1\n  b: 2\n", 2, 4),  # bad indentation
    ],
)
def test_syntax_errors_name_file_line_and_column(text, line, column):
    """Text that does not parse is one ConfigurationError "source:line:column: problem", no PyYAML traceback."""
    with pytest.raises(ConfigurationError) as caught:
        load_yaml_text(text, "s.yaml")
    assert str(caught.value).startswith(f"s.yaml:{line}:{column}: ")
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize(
    "text, key, line",
    [
        ("omni: {rate_hz: 1}\nomni: {rate_hz: 2}\n", "omni", 2),
        ("omni:\n  rate_hz: 1\n  rate_hz: 2\n", "rate_hz", 3),
        ("arms:\n  - {side: right, side: left}\n", "side", 2),
        ("duration_s: 1\n'duration_s': 2\n", "duration_s", 2),  # quoting does not make it another key
    ],
)
def test_a_key_given_twice_is_refused(text, key, line):
    """The last of two equal keys no longer wins silently: both places are named."""
    with pytest.raises(ConfigurationError, match=rf"s.yaml:{line}:\d+: key '{key}' is given twice"):
        load_yaml_text(text, "s.yaml")


def test_merge_keys_may_still_be_overridden():
    """``<<: *base`` then an explicit key is YAML's override, not a repeated key."""
    assert load_yaml_text("_b: &b {x: 1, y: 2}\nc:\n  <<: *b\n  x: 3\n")["c"] == {"x": 3, "y": 2}


def test_alias_bomb_is_refused_before_it_is_walked():
    """Nested aliases that expand past MAX_YAML_NODES nodes ("billion laughs") fail fast, naming the limit."""
    levels = ["l0: &l0 [" + ", ".join(["1"] * 10) + "]"]
    for i in range(1, 7):  # 10^7 nodes once expanded, from 80 lines
        levels.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 10) + "]")
    with pytest.raises(ConfigurationError, match=f"more than {MAX_YAML_NODES} nodes"):
        load_yaml_text("\n".join(levels) + "\n")


@pytest.mark.parametrize(
    "text, match",
    [
        ("a: &a [1, *a]\n", "refers to a node that contains it"),
        ("a:\n" + "".join("  " * i + "-\n" for i in range(1, MAX_YAML_DEPTH + 3)), "nested deeper"),
        ("[" * 5000, "depth"),
        ("duration_s: 1\n" + "#" * MAX_YAML_BYTES, "larger than"),
    ],
)
def test_recursive_deep_and_large_documents_are_refused(text, match):
    """Recursive aliases, deep nesting and oversized texts are refused with a message, not a RecursionError."""
    with pytest.raises(ConfigurationError, match=match):
        load_yaml_text(text)


def test_large_file_is_refused_before_it_is_read(tmp_path):
    """A 50 MB scenario file is refused from its size alone."""
    big = tmp_path / "big.yaml"
    with big.open("wb") as stream:
        stream.truncate(50 * 1024 * 1024)
    with pytest.raises(ConfigurationError, match="larger than"):
        read_yaml_file(big, "scenario file")


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda p: p.mkdir(), "not a regular file"),
        (lambda p: p.write_bytes(b"duration_s: \xff\xfe\n"), "not UTF-8"),
        (lambda p: None, "not found"),
    ],
)
def test_unreadable_scenario_files(tmp_path, make, match):
    """A folder, a binary file or a missing file as --scenario: one line naming the file."""
    path = tmp_path / "s.yaml"
    make(path)
    with pytest.raises(ConfigurationError, match=match):
        load_scenario(path)


def test_scenario_errors_carry_the_file_line_and_column(tmp_path):
    """load_scenario reports a syntax error as "malformed scenario FILE:LINE:COLUMN: ...", also for the overlay."""
    path = tmp_path / "broken.yaml"
    path.write_text("name: broken\nomni: {rate_hz: 100\n")
    with pytest.raises(ConfigurationError, match=re.escape(f"malformed scenario {path}:3:1:")):
        load_scenario(path)
    with pytest.raises(ConfigurationError, match=re.escape("malformed scenario --scenario-text:2:1:")):
        load_scenario(overlay="omni: [1, 2")
