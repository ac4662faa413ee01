"""Issue 15, families 2, 3 and 4: output paths checked before work, atomic files, the run-folder rule,
and names from files that must stay inside their folder."""

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from drake_baxter.errors import ConfigurationError, Interrupted, OutputError
from drake_baxter.outputs import (
    LOCK_NAME,
    MANIFEST_NAME,
    RunFolder,
    atomic_path,
    check_output_file,
    check_outside_folder,
    contained_path,
    read_run_status,
    write_text,
)

ROOT = os.geteuid() == 0  # root writes into read-only folders, not into sysfs


# --------------------------------------------------------------------------- output files


@pytest.mark.parametrize(
    "make, name, match",
    [
        (lambda tmp: None, "", "is empty"),
        (lambda tmp: (tmp / "d").mkdir(), "d", "is a folder"),
        (lambda tmp: (tmp / "f").write_text("old"), "f", "exists; pass --force"),
        (lambda tmp: (tmp / "f").write_text("x"), "f/out.json", "is a file, not a folder"),
        (lambda tmp: (tmp / "f").write_text("x"), "f/deeper/out.json", "is a file, not a folder"),
    ],
)
def test_bad_output_files_are_refused_before_work(tmp_path, make, name, match):
    """An empty name, a folder, an existing file (without --force) or a path through a file: one OutputError."""
    make(tmp_path)
    with pytest.raises(OutputError, match=match):
        check_output_file(str(tmp_path / name) if name else "", "--json")


def test_read_only_location_is_refused(tmp_path):
    """A folder this user cannot write in: a read-only one, or for root (who writes in those) sysfs, where
    nobody creates files."""
    locked = Path("/sys") if ROOT else tmp_path / "ro"
    if not ROOT:
        locked.mkdir()
        locked.chmod(0o500)
    try:
        with pytest.raises(OutputError, match="cannot write"):
            check_output_file(locked / "out.json", "--json")
        with pytest.raises(OutputError, match="cannot write"):
            RunFolder(locked / "run", "simulate").__enter__()
    finally:
        if not ROOT:
            locked.chmod(0o700)


def test_output_file_checks_create_nothing_and_accept_force_and_devices(tmp_path):
    """A missing parent is fine (created when written); --force allows replacing; /dev/null is written in place."""
    target = tmp_path / "new" / "deeper" / "out.json"
    assert check_output_file(target, "--json") == target and not (tmp_path / "new").exists()
    target.parent.mkdir(parents=True)
    target.write_text("old")
    assert check_output_file(target, "--json", force=True) == target
    assert check_output_file("-", "--json", allow_stdout=True) == "-"
    assert str(check_output_file("/dev/null", "--json")) == "/dev/null"
    write_text("/dev/null", "nothing")


def test_atomic_write_leaves_the_old_file_whole_on_a_full_disk(tmp_path):
    """A writer that fails half way (ENOSPC) leaves the previous file untouched and no temporary behind."""
    target = tmp_path / "log.npz"
    target.write_text("the previous, complete log")
    with pytest.raises(OSError):
        with atomic_path(target) as temporary:
            temporary.write_text("half a new lo")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert target.read_text() == "the previous, complete log"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.npz"]
    with atomic_path(target) as temporary:
        assert temporary.suffix == ".npz" and temporary.parent == tmp_path
        temporary.write_text("new")
    assert target.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["log.npz"]


def test_a_killed_writer_never_leaves_a_truncated_file(tmp_path):
    """SIGKILL in the middle of writing: the target is either absent or whole, never partial."""
    target = tmp_path / "sweep.json"
    code = (
        "import os, signal, sys\n"
        "from drake_baxter.outputs import atomic_path\n"
        f"with atomic_path({str(target)!r}) as t:\n"
        "    t.write_text('{\"runs\": [')\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=False)
    assert not target.exists()


# --------------------------------------------------------------------------- run folders


def _run(path, command="simulate", files=("log.npz", "summary.json"), **kwargs):
    with RunFolder(path, command, **kwargs) as folder:
        for name in files:
            write_text(folder.file(name), name)
    return json.loads((path / MANIFEST_NAME).read_text())


def test_run_folder_rule(tmp_path):
    """New or empty folders are used; a folder holding a run needs --force, which removes exactly that
    run's files; a folder holding anything else is refused even with --force."""
    out = tmp_path / "run"
    manifest = _run(out, files=("log.npz", "summary.json", "left_joint_angles.png"))
    assert manifest["status"] == "complete" and manifest["command"] == "simulate"
    assert manifest["files"] == ["left_joint_angles.png", "log.npz", "summary.json"]
    with pytest.raises(OutputError, match="already holds a drake-baxter simulate run.*--force"):
        _run(out)
    _run(out, files=("log.npz", "summary.json"), force=True)
    assert not (out / "left_joint_angles.png").exists()  # no old plot beside the new summary
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="did not write.*notes.txt"):
        _run(out, force=True)
    assert (out / "notes.txt").read_text() == "mine" and (out / "log.npz").exists()
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "thesis.pdf").write_text("x")
    for force in (False, True):
        with pytest.raises(OutputError, match="holds no drake-baxter run"):
            _run(foreign, force=force)
    assert sorted(p.name for p in foreign.iterdir()) == ["thesis.pdf"]  # no lock or manifest left behind
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _run(empty)["status"] == "complete"


@pytest.mark.parametrize("name", ["", "  "])
def test_empty_or_file_folder_names_are_refused(tmp_path, name):
    with pytest.raises(OutputError, match="empty"):
        RunFolder(name, "simulate").__enter__()
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is a file"):
        RunFolder(tmp_path / "file", "simulate").__enter__()


def test_two_runs_into_one_folder_at_once(tmp_path):
    """While one run holds the folder, a second is refused at once (not both "writing" it)."""
    out = tmp_path / "run"
    with RunFolder(out, "sweep"):
        code = (
            "import sys\nfrom drake_baxter.outputs import RunFolder\n"
            "from drake_baxter.errors import OutputError\n"
            f"try:\n    RunFolder({str(out)!r}, 'sweep').__enter__()\nexcept OutputError as e:\n"
            "    print(e); sys.exit(3)\n"
        )
        other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert other.returncode == 3 and "another drake-baxter run" in other.stdout
        with pytest.raises(OutputError, match="another drake-baxter run"):
            RunFolder(out, "sweep").__enter__()
    assert json.loads((out / MANIFEST_NAME).read_text())["status"] == "complete"


def test_failed_or_interrupted_runs(tmp_path):
    """A run that fails before writing leaves nothing; one interrupted after writing says so and keeps its files."""
    out = tmp_path / "run"
    with pytest.raises(RuntimeError):
        with RunFolder(out, "simulate"):
            raise RuntimeError("the simulation failed")
    assert not out.exists()
    stop = Interrupted("SIGTERM")
    with pytest.raises(Interrupted):
        with RunFolder(out, "sweep") as folder:
            write_text(folder.file("runs.jsonl"), "{}\n")
            raise stop
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["status"] == "interrupted" and manifest["files"] == ["runs.jsonl"]
    assert "kept 1 files" in stop.kept
    with pytest.raises(OutputError, match="--resume continues only a simulate run"):
        RunFolder(out, "simulate", resume=True).__enter__()
    with RunFolder(out, "sweep", resume=True) as folder:  # the sweep may continue it
        assert folder.previous["status"] == "interrupted"


def test_a_killed_run_can_be_replaced(tmp_path):
    """A run killed with SIGKILL leaves status "running" and a free lock: --force clears all its files."""
    out = tmp_path / "run"
    code = (
        "import os, signal\nfrom drake_baxter.outputs import RunFolder, write_text\n"
        f"folder = RunFolder({str(out)!r}, 'simulate').__enter__()\n"
        "write_text(folder.file('log.npz'), 'x')\nos.kill(os.getpid(), signal.SIGKILL)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=False)
    assert json.loads((out / MANIFEST_NAME).read_text())["status"] == "running"
    # A reader sees a dead lock holder's "running" as "killed".
    assert read_run_status(out)["status"] == "killed" and read_run_status(out)["recorded_status"] == "running"
    with pytest.raises(OutputError, match=r"already holds a drake-baxter simulate run \(killed"):
        _run(out)
    assert _run(out, force=True, files=("summary.json",))["files"] == ["summary.json"]
    assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME, MANIFEST_NAME, "summary.json"]


def test_a_live_run_reads_running_and_a_finished_one_its_status(tmp_path):
    """While its process holds the lock a run reads "running"; after, its recorded status."""
    out = tmp_path / "run"
    with RunFolder(out, "simulate"):
        assert read_run_status(out)["status"] == "running"
        write_text(out / "summary.json", "{}")
    assert read_run_status(out)["status"] == "complete"
    assert read_run_status(tmp_path / "none") is None


@pytest.mark.parametrize("inside", ["summary.json", "sub/rec.bin", "."])
def test_an_output_file_inside_the_run_folder_is_refused(tmp_path, inside):
    """--record OUT/summary.json with --out OUT: refused by name (the run writes that folder)."""
    out = tmp_path / "out"
    with pytest.raises(OutputError, match="inside the output folder"):
        check_outside_folder(out / inside, "--record", out)
    check_outside_folder(tmp_path / "rec.bin", "--record", out)
    check_outside_folder(tmp_path / "out2" / "rec.bin", "--record", out)


# --------------------------------------------------------------------------- names from files


@pytest.mark.parametrize("name", ["../..", "../outside", "/etc", "a/../../b", "", "a\x00b"])
def test_names_from_files_stay_inside_their_folder(tmp_path, name):
    with pytest.raises(OutputError, match="scenario field name"):
        contained_path(tmp_path, name, "scenario field name")


def test_a_symlink_cannot_lead_a_name_outside(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "link").symlink_to(tmp_path.parent)
    assert contained_path(tmp_path / "out", "teleop_dual", "name") == tmp_path / "out" / "teleop_dual"
    with pytest.raises(OutputError, match="symbolic link"):
        contained_path(tmp_path / "out", "link", "name")


def test_a_refused_resume_leaves_the_folder_as_it_was(tmp_path):
    """--resume of a sweep with another scenario is refused before run.json is rewritten."""
    out = tmp_path / "run"
    _run(out, command="sweep", files=("runs.jsonl",), meta={"sweep": {"fingerprint": "a"}})
    before = (out / MANIFEST_NAME).read_text()

    def other_sweep(previous):
        raise OutputError("another base scenario")

    with pytest.raises(OutputError, match="another base scenario"):
        RunFolder(out, "sweep", resume=True, check_previous=other_sweep).__enter__()
    assert (out / MANIFEST_NAME).read_text() == before


def test_force_puts_the_previous_run_back_when_the_new_one_writes_nothing(tmp_path):
    """--force sets the previous run aside: a run refused before it writes anything (an error raised in
    the block, as a bad scene found when the station is built) leaves the previous run as it was, its
    manifest too; once the new run writes a file the old files are gone."""
    out = tmp_path / "run"
    _run(out, files=("log.npz", "summary.json", "plots/left.png"))
    before = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ConfigurationError, match="bad scene"):
        with RunFolder(out, "simulate", force=True):
            assert not (out / "log.npz").exists()  # set aside while the new run works
            raise ConfigurationError("bad scene")
    after = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    manifest = _run(out, files=("summary.json",), force=True)
    assert manifest["files"] == ["summary.json"]
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == [LOCK_NAME, MANIFEST_NAME, "summary.json"]
