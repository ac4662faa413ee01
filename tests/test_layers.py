"""The layering contracts of pyproject.toml ([tool.importlinter]) hold, checked by import-linter's `lint-imports`."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _lint_imports(config: Path) -> subprocess.CompletedProcess:
    """`lint-imports` on ``config``, importing this checkout's package."""
    program = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or shutil.which("lint-imports")
    if program is None:
        pytest.fail("lint-imports is missing: pip install -e '.[test]' installs import-linter")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run(
        [program, "--config", str(config), "--no-cache"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300
    )


def test_every_layering_contract_is_kept():
    """Each package imports only the layers below it (pyproject.toml's contracts, none broken)."""
    result = _lint_imports(ROOT / "pyproject.toml")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "0 broken" in result.stdout


def test_a_broken_contract_fails_the_check(tmp_path):
    """A contract the code breaks (errors as a layer above jobs, so jobs may not import errors, and it does)
    is reported BROKEN with a non-zero exit: the check can fail."""
    config = tmp_path / "broken.toml"
    config.write_text(
        '[tool.importlinter]\nroot_package = "drake_baxter"\n\n'
        '[[tool.importlinter.contracts]]\nname = "errors above jobs"\ntype = "layers"\n'
        'layers = ["drake_baxter.errors", "drake_baxter.jobs"]\n'
    )
    result = _lint_imports(config)
    assert result.returncode != 0 and "BROKEN" in result.stdout
