"""The house's lint rules (pyproject.toml's [tool.ruff]: pyflakes, isort, pyupgrade, the line length) and its
formatting (`ruff format`) hold on the package, tests and tools."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff() -> str:
    program = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if program is None:
        pytest.fail("ruff is missing: pip install -e '.[test]' installs it")
    return program


def test_ruff_finds_nothing():
    """`ruff check` on drake_baxter, tests and tools reports no finding."""
    result = subprocess.run(
        [_ruff(), "check", "--no-cache", "drake_baxter", "tests", "tools"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-1000:]


def test_the_code_is_formatted():
    """`ruff format --check` on drake_baxter, tests and tools would change no file."""
    result = subprocess.run(
        [_ruff(), "format", "--check", "--no-cache", "drake_baxter", "tests", "tools"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-1000:]


def test_ruff_format_would_change_an_unformatted_file(tmp_path):
    """The same configuration finds a badly formatted file: the format check can fail."""
    bad = tmp_path / "bad.py"
    bad.write_text("x = {  'a':1 }\n")
    result = subprocess.run(
        [_ruff(), "format", "--check", "--no-cache", "--config", str(ROOT / "pyproject.toml"), str(bad)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode != 0 and "bad.py" in result.stdout


def test_ruff_reports_an_unused_import(tmp_path):
    """The same configuration fails on a file with an unused import and unsorted imports: the check can fail."""
    bad = tmp_path / "bad.py"
    bad.write_text("import sys\nimport os\n")
    result = subprocess.run(
        [_ruff(), "check", "--no-cache", "--config", str(ROOT / "pyproject.toml"), str(bad)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode != 0 and "F401" in result.stdout
