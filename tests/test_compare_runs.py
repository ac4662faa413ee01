"""tools/compare_runs.py: what a change leaves bit-identical, and what it adds, in two trees of runs."""

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from compare_runs import compare, json_differences, main  # noqa: E402


def _run(root: Path, arrays: dict, summary: dict) -> None:
    folder = root / "default"
    folder.mkdir(parents=True)
    np.savez(folder / "log.npz", **arrays)
    (folder / "summary.json").write_text(json.dumps(summary))


def test_identical_runs_with_additions_compare_equal(tmp_path):
    """New arrays and new summary fields are additions; wall-clock fields and NaN == NaN are no difference."""
    _run(tmp_path / "a", {"q": np.arange(3.0)}, {"lag_s": 0.02, "wall_s": 1.0, "x": float("nan")})
    _run(
        tmp_path / "b",
        {"q": np.arange(3.0), "new": np.ones(2)},
        {"lag_s": 0.02, "wall_s": 9.0, "x": float("nan"), "safety": {"holds": 0}},
    )
    differences, additions = compare(tmp_path / "a", tmp_path / "b")
    assert differences == [] and additions == ["default: array new"]
    assert main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0


def test_a_changed_bit_or_value_is_a_difference(tmp_path):
    """One ulp in an array, a changed summary value and a missing field are each reported."""
    _run(tmp_path / "a", {"q": np.array([1.0, 2.0])}, {"lag_s": 0.02, "arms": {"right": {"max": 1.0}}})
    _run(tmp_path / "b", {"q": np.array([1.0, np.nextafter(2.0, 3.0)])}, {"lag_s": 0.03, "arms": {"right": {}}})
    differences, _ = compare(tmp_path / "a", tmp_path / "b")
    assert differences == [
        "default: array q differs",
        "default/summary.json/lag_s: 0.02 != 0.03",
        "default/summary.json/arms/right/max: missing",
    ]
    assert main([str(tmp_path / "a"), str(tmp_path / "b")]) == 1
    assert json_differences([1, 2], [1, 2]) == []


def test_an_empty_first_tree_is_refused(tmp_path, capsys):
    """A first tree with no run folders is exit 2 and one line, not 'identical'."""
    (tmp_path / "a").mkdir()
    assert main([str(tmp_path / "a"), str(tmp_path)]) == 2
    assert "no run folders" in capsys.readouterr().err
