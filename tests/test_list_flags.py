"""Issue 25, families 8 and 10: one list parser (validation.parse_list) for every list option (empty
lists, empty items, bad items and duplicates refused by name); range checks where memory would run
out; flags and addresses named as the user gave them."""

import subprocess
import sys

import pytest

from drake_baxter.errors import ConfigurationError
from drake_baxter.ros.omni import parse_prefixes
from drake_baxter.validation import parse_list


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty list"),
        (",", "empty list"),
        (" , ", "empty list"),
        ("1,,2", "empty item"),
        ("1,", "empty item"),
        ("1,x", "'x' is not valid"),
        ("1,nan", "not finite"),
        ("100,100", "100.0 given more than once"),
        ("1,2,1.0", "1.0 given more than once"),
    ],
)
def test_bad_lists_are_refused_by_name(text, match):
    """Every malformed list names the option and what is wrong."""
    with pytest.raises(ConfigurationError, match=rf"--force-hz .*{match}"):
        parse_list(text, "--force-hz", float)


def test_a_good_list_keeps_its_order_and_strips_spaces():
    """Items come back converted, in the order given."""
    assert parse_list(" 200, 100 ,50", "--force-hz", float) == [200.0, 100.0, 50.0]
    assert parse_list("a,b", "--configs") == ["a", "b"]


def test_omni_topics_refuses_an_arm_twice_and_keeps_defaults_for_empty():
    """--omni-topics: an arm named twice is refused; an empty option means the defaults."""
    with pytest.raises(ConfigurationError, match="more than once"):
        parse_prefixes("right=/a/phantom,right=/b/phantom", ["right"])
    assert parse_prefixes("", ["right"]) == parse_prefixes("right=/right_device/phantom", ["right"])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["force-study", "--force-hz", "100,100"], "--force-hz '100,100': 100.0 given more than once"),
        (["force-study", "--force-hz", ","], "--force-hz ',': an empty list"),
        (["force-study", "--force-hz", "1e9"], "--force-hz 1e9: 1e+09 is outside (0, 10000]"),
        (["force-study", "--jitter-ms", "1e6"], "--jitter-ms 1000000.0: 1e+06 is outside [0, 1000]"),
        (["force-study", "--delay-ms", "0,-5"], "is outside [0, 1000]"),
        (["reproduce", "thesis-ch6", "--tasks", "grip-a-bottle,grip-a-bottle"], "grip-a-bottle given more than once"),
        (["reproduce", "thesis-ch6", "--configs", ","], "--configs ',': an empty list"),
        # Flags named as given, not as the internal field they set; addresses refused by name.
        (["operator", "--duration", "-1"], "error: --duration -1.0: must be a finite number > 0"),
        (["task", "grip-a-bottle", "--haptic-hz", "1e9"], "error: --haptic-hz 1e+09: must be at most 5000"),
        (["robot-server", "--listen", "300.1.1.1:7600"], "--listen host 300.1.1.1: not an IPv4 address"),
        (["robot-server", "--listen", "[::1]:7600"], "IPv6 is not supported"),
        (["operator", "--connect", "localhost:99999"], "the port must be in [1, 65535]"),
    ],
)
def test_list_and_range_errors_are_one_line_and_exit_2(tmp_path, argv, message):
    """The command line refuses them before any work, in one line, exit 2."""
    result = subprocess.run(
        [sys.executable, "-m", "drake_baxter.cli", *argv, "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and message in result.stderr, result.stderr
    assert not (tmp_path / "out").exists()
