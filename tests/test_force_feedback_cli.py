"""The force-feedback study from the command line: `drake-baxter force-study` and `drake-baxter sweep --stiffness`."""

import csv
import json

import pytest

from drake_baxter.analysis.force_feedback_stability import remedy_table
from drake_baxter.cli import main


def test_force_study_subcommand_writes_the_study_and_keeps_the_folder_rule(tmp_path, capsys):
    """force-study runs the study (one cell, no plots) into a run folder; a second run needs --force."""
    out = tmp_path / "study"
    argv = [
        "force-study",
        "--out",
        str(out),
        "--force-hz",
        "1000",
        "--delay-ms",
        "10",
        "--jitter-ms",
        "1",
        "--no-plots",
    ]
    assert main(argv) == 0
    summary = json.loads((out / "force_feedback_stability.json").read_text())
    assert summary["recommended_remedy"] == "local_wall"
    assert json.loads((out / "run.json").read_text())["command"] == "force-study"
    assert main(argv) == 2 and "--force" in capsys.readouterr().err
    assert main(argv + ["--force"]) == 0


def test_sweep_stiffness_maps_the_remedies(tmp_path):
    """sweep --stiffness: stiffness x force rate x delay x remedy rows, the study's own numbers; the plain
    wall is active above its boundary (about 170 N/m at 100 Hz, 10 ms), the local wall calm."""
    out = tmp_path / "map"
    assert (
        main(
            [
                "sweep",
                "--stiffness",
                "100,400",
                "--remedy",
                "none,local_wall",
                "--robot-hz",
                "100",
                "--delay-ms",
                "10",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    rows = list(csv.DictReader((out / "remedy_map.csv").open()))
    assert [(r["remedy"], float(r["stiffness_N_per_m"])) for r in rows] == [
        ("none", 100.0),
        ("none", 400.0),
        ("local_wall", 100.0),
        ("local_wall", 400.0),
    ]
    verdict = {(r["remedy"], float(r["stiffness_N_per_m"])): r["active"] == "True" for r in rows}
    assert verdict == {
        ("none", 100.0): False,
        ("none", 400.0): True,
        ("local_wall", 100.0): False,
        ("local_wall", 400.0): False,
    }
    study = remedy_table([100.0], [0.01], 0.002, (100.0, 400.0), remedies=("none", "local_wall"))
    assert [float(r["measured_boundary_N_per_m"]) for r in rows] == [r["measured_boundary_N_per_m"] for r in study]
    assert json.loads((out / "remedy_map.json").read_text())["recommended_remedy"] == "local_wall"
    assert (out / "remedy_map.png").stat().st_size > 0


def test_sweep_stiffness_refuses_the_diagrams_axes(tmp_path, capsys):
    """A diagram-only option with --stiffness, or an unknown remedy, is one line, exit 2, nothing written."""
    for extra in (["--fix", "none"], ["--servo-rad-s", "25"], ["--haptic-hz", "1000"]):
        assert main(["sweep", "--stiffness", "100", "--out", str(tmp_path / "x"), *extra]) == 2
        assert extra[0] in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:  # argparse's usage line
        main(["sweep", "--stiffness", "100", "--remedy", "magic", "--out", str(tmp_path / "x")])
    assert stop.value.code == 2 and "unknown remedy" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:  # the one list parser refuses it as argparse parses it
        main(["sweep", "--stiffness", "100,nan", "--out", str(tmp_path / "x")])
    assert stop.value.code == 2 and "'nan' is not finite" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
