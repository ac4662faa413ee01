"""Where every command writes: the output-folder rule, paths that stay inside their folder, atomic files.

The rule, the same for every command (``simulate``, ``sweep``, ``reproduce``, ``move --plots``):

- An output folder is used only if it is new or empty, or holds a previous drake-baxter run
  and ``--force`` is given: then exactly the files that run wrote are set aside first (so no old
  plot stays beside a new summary), and deleted once the new run writes a file; a run that writes
  nothing (refused when its plant is built) puts them back. A folder holding anything else is refused even with
  ``--force`` (nothing of the user's is ever deleted). ``sweep --resume`` continues the sweep
  a folder holds instead.
- Each run folder has a manifest, ``run.json`` (command, status ``running``, ``complete``,
  ``interrupted`` or ``failed``, times, the files written), and while a run writes it holds an
  exclusive lock on ``.drake-baxter.lock``: a second run into the same folder is refused at
  once, and the lock dies with its process (no stale locks after a crash).
- An output file (``--json``, ``diagram --out``) must not be a folder, and an existing file is
  replaced only with ``--force``.
- Every path is checked before the work starts, and every file is written atomically (a
  temporary name in the same folder, flushed to disk, then renamed), so a full disk or a kill
  never leaves a truncated file that looks valid.
- A name that comes from a file (a scenario's ``name``) becomes a path only through
  :func:`contained_path`, which refuses anything that would leave its folder.
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from drake_baxter.errors import Interrupted, OutputError, interruption

__all__ = [
    "LOCK_NAME",
    "MANIFEST_NAME",
    "RunFolder",
    "atomic_path",
    "check_output_file",
    "check_outside_folder",
    "contained_path",
    "read_run_status",
    "write_json",
    "write_text",
]

MANIFEST_NAME = "run.json"
LOCK_NAME = ".drake-baxter.lock"
_OURS = (MANIFEST_NAME, LOCK_NAME)
#: Where --force sets the previous run aside until the new one has written something.
_SET_ASIDE = ".replaced"

# Files are created with the permissions the user's umask gives (mkstemp alone would give 0600).
_UMASK = os.umask(0)
os.umask(_UMASK)


def _now() -> str:
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


def _reason(error: OSError) -> str:
    return error.strerror or str(error)


# --------------------------------------------------------------------------- paths


def contained_path(root, relative, what: str) -> Path:
    """``root / relative``, refused unless it stays inside ``root`` (after resolving symlinks).

    Args:
        root: the folder. relative: a name from a file (e.g. a scenario's ``name``).
        what: how messages call ``relative`` (e.g. "scenario field name").
    Raises:
        OutputError: an empty, absolute or escaping name.
    """
    text = str(relative)
    if not text or "\x00" in text:
        raise OutputError(f"{what} {text!r} cannot name a path inside {root}")
    candidate = Path(text)
    if candidate.is_absolute() or ".." in candidate.parts:
        raise OutputError(f"{what} {text!r} would leave the folder {root}; use a plain name")
    full = Path(root) / candidate
    if not full.resolve().is_relative_to(Path(root).resolve()):
        raise OutputError(f"{what} {text!r} leads outside the folder {root} (through a symbolic link)")
    return full


def _existing_ancestor(path: Path) -> Path:
    path = Path(os.path.abspath(path))
    while not path.exists():
        path = path.parent
    return path


def _probe_writable(folder: Path, what: str, target: Path) -> None:
    """Creates and removes a file in ``folder``: the one test of writability that holds for root too."""
    try:
        fd, name = tempfile.mkstemp(prefix=".drake-baxter-probe.", dir=folder)
        os.close(fd)
        os.unlink(name)
    except OSError as error:
        raise OutputError(f"{what} {target}: cannot write in {folder}: {_reason(error)}") from None


def check_output_file(path, what: str, *, force: bool = False, allow_stdout: bool = False):
    """Checks an output file before any work: returns it as a Path ("-" for stdout when allowed).

    Refuses an empty name, a folder, a location inside a file or without write permission, and
    an existing file without ``force``. Creates nothing (a missing parent folder is created when
    the file is written). A device such as /dev/null is accepted as it is.

    Raises:
        OutputError: naming ``what`` (e.g. "--json") and the reason.
    """
    text = "" if path is None else str(path)
    if not text.strip():
        raise OutputError(f"{what} is empty: name a file")
    if allow_stdout and text == "-":
        return "-"
    target = Path(text)
    if target.is_dir():
        raise OutputError(f"{what} {target} is a folder; name a file (e.g. {target / 'out.json'})")
    if target.exists():
        if not target.is_file():
            return target  # a device or a pipe: written in place
        if not force:
            raise OutputError(f"{what} {target} exists; pass --force to replace it")
    ancestor = _existing_ancestor(target.parent)
    if not ancestor.is_dir():
        raise OutputError(f"{what} {target}: {ancestor} is a file, not a folder")
    _probe_writable(ancestor, what, target)
    return target


def check_outside_folder(path, what: str, folder, folder_what: str = "--out") -> None:
    """Refuses an output file ``path`` inside the run folder ``folder`` (after resolving symlinks):
    the run writes that folder's files (a summary of the same name would overwrite it), and
    ``--force`` replaces them. OutputError naming both flags."""
    if path == "-":
        return
    target, root = Path(path).resolve(), Path(folder).resolve()
    if target == root or root in target.parents:
        raise OutputError(
            f"{what} {path} is inside the output folder {folder} ({folder_what}), whose files the run "
            f"writes and --force replaces: put it elsewhere (e.g. {Path(folder).parent / target.name})"
        )


# --------------------------------------------------------------------------- atomic files


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system lets a directory be opened
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_path(path):
    """Yields a temporary path next to ``path`` to write; on success it is flushed to disk and renamed
    onto ``path``, on any failure (an exception, a signal) removed. The temporary name keeps the
    suffix, so writers that pick a format by it (NumPy, Matplotlib) work unchanged.

    A device or pipe (e.g. /dev/null) is yielded as it is and written in place.
    """
    path = Path(path)
    if path.exists() and not path.is_file():
        yield path
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    temporary = Path(name)
    try:
        os.chmod(temporary, 0o666 & ~_UMASK)
        yield temporary
        with open(temporary, "rb+") as stream:
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def write_text(path, text: str) -> Path:
    """Writes ``text`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as temporary:
        Path(temporary).write_text(text)
    return Path(path)


def write_json(path, data, **kwargs) -> Path:
    """Writes ``data`` as indented JSON (plus a newline) to ``path`` atomically; returns the path."""
    return write_text(path, json.dumps(data, indent=kwargs.pop("indent", 2), **kwargs) + "\n")


# --------------------------------------------------------------------------- run folders


def _lock_held(folder: Path) -> bool:
    """Whether a live process holds the folder's lock now (a SIGKILLed one holds nothing)."""
    try:
        fd = os.open(folder / LOCK_NAME, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # closing releases a lock we took
    return False


def read_run_status(folder) -> dict | None:
    """The manifest (``run.json``) of the run folder ``folder``, or None if it has none; a run that
    says "running" while nobody holds the folder's lock died without finishing (SIGKILL, a power
    cut: a process cannot record its own SIGKILL) and reads "killed" (``recorded_status``: what the
    file says)."""
    folder = Path(folder)
    try:
        data = json.loads((folder / MANIFEST_NAME).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {"command": "unknown", "status": "unreadable", "files": None}
    if not isinstance(data, dict):
        return {"command": "unknown", "status": "unreadable", "files": None}
    if data.get("status") == "running" and not _lock_held(folder):
        data = {**data, "status": "killed", "recorded_status": "running"}
    return data


def _remove_empty_folders(folder: Path) -> None:
    for root, dirs, _ in os.walk(folder, topdown=False):
        for name in dirs:
            with contextlib.suppress(OSError):  # only empty folders go
                (Path(root) / name).rmdir()


def _listing(folder: Path) -> list[str]:
    """Every file below ``folder`` (relative, POSIX), without our manifest, lock and set-aside run."""
    files = []
    for root, dirs, names in os.walk(folder):
        if Path(root) == Path(folder) and _SET_ASIDE in dirs:
            dirs.remove(_SET_ASIDE)
        for name in names:
            relative = (Path(root) / name).relative_to(folder).as_posix()
            if relative not in _OURS:
                files.append(relative)
    return sorted(files)


class RunFolder:
    """The output folder of one run, under the module's rule; a context manager.

    ``with RunFolder(path, "simulate", force=...) as folder:`` checks, creates and locks the
    folder (before any work), clears the previous run with ``force``, and writes ``run.json``;
    on leaving it records the status (complete, interrupted by a signal, or failed) and the files,
    and releases the lock. A run that fails or is interrupted before writing anything leaves the
    folder as it found it.

    Args:
        path: the folder. command: the command name recorded in the manifest.
        force: replace a previous run. resume: keep a previous run of the same ``command``
            (its manifest is :attr:`previous`). what: the option that named the folder.
        meta: extra JSON data for the manifest (e.g. what a resumed sweep must match).
        check_previous: with ``resume``, called with the previous manifest before anything is
            changed; it raises to refuse the folder (e.g. a sweep of another scenario).
    """

    def __init__(
        self,
        path,
        command: str,
        *,
        force: bool = False,
        resume: bool = False,
        what: str = "--out",
        meta: dict | None = None,
        check_previous=None,
    ):
        self.path = Path(path) if str(path).strip() else None
        self.command, self.force, self.resume, self.what = command, force, resume, what
        self.check_previous = check_previous
        self.meta = dict(meta or {})
        self.previous: dict | None = None
        self._lock_fd: int | None = None
        self._set_aside: Path | None = None
        self._created = False
        self._started = ""

    # -- entering

    def __enter__(self) -> RunFolder:
        if self.path is None:
            raise OutputError(f"{self.what} is empty: name a folder")
        path, what = self.path, self.what
        if path.exists() and not path.is_dir():
            raise OutputError(f"{what} {path} is a file, not a folder")
        ancestor = _existing_ancestor(path)
        if not ancestor.is_dir():
            raise OutputError(f"{what} {path}: {ancestor} is a file, not a folder")
        self._created = not path.exists()
        lock_existed = (path / LOCK_NAME).exists()
        try:
            path.mkdir(parents=True, exist_ok=True)
            self._lock_fd = os.open(path / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as error:
            self._undo_create()
            raise OutputError(f"{what} {path}: cannot write there: {_reason(error)}") from None
        try:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self._lock_fd)
            self._lock_fd = None
            holder = (self._read_manifest() or {}).get("pid", "?")
            raise OutputError(
                f"{what} {path}: another drake-baxter run (pid {holder}) is writing there now; "
                "wait for it to end or choose another folder"
            ) from None
        try:
            self._claim()
            self._started = _now()
            self._write_manifest("running", _listing(path))
        except BaseException:
            self._restore_set_aside()
            self._release()
            if not lock_existed:  # refused: leave no trace in a folder we did not make
                (path / LOCK_NAME).unlink(missing_ok=True)
            self._undo_create()
            raise
        return self

    def _read_manifest(self) -> dict | None:
        try:
            data = json.loads((self.path / MANIFEST_NAME).read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            return {"command": "unknown", "status": "unreadable", "files": None}
        return data if isinstance(data, dict) else {"command": "unknown", "status": "unreadable", "files": None}

    def _claim(self) -> None:
        """Applies the rule to what the folder holds now (we hold its lock)."""
        path, what = self.path, self.what
        previous = self._read_manifest()
        if previous is None:
            # Only the top level is looked at: the folder may be a large tree (a home directory).
            with os.scandir(path) as entries:
                present = sorted(entry.name for entry in entries if entry.name not in _OURS)
            if present:
                shown = ", ".join(present[:5]) + (", ..." if len(present) > 5 else "")
                raise OutputError(
                    f"{what} {path} is not empty and holds no drake-baxter run ({shown}); choose a new or empty folder"
                )
            return
        present = _listing(path)
        # We hold the lock: a run that still says "running" died without finishing.
        status = "killed" if previous.get("status") == "running" else previous.get("status")
        described = (
            f"a drake-baxter {previous.get('command')} run ({status}"
            + (f", started {previous['started']}" if previous.get("started") else "")
            + ")"
        )
        if self.resume:
            if previous.get("command") != self.command:
                raise OutputError(f"{what} {path} holds {described}; --resume continues only a {self.command} run")
            if self.check_previous is not None:
                self.check_previous(previous)
            self.previous = previous
            return
        if not self.force:
            resumable = self.command == "sweep" and previous.get("command") == "sweep"
            hint = " or --resume to continue it" if resumable else ""
            raise OutputError(
                f"{what} {path} already holds {described}; pass --force to replace it{hint}, or choose another folder"
            )
        listed = previous.get("files")
        # A run that died without recording its files (status "running": killed) wrote into a folder
        # that was empty when it began, so everything there is its own.
        if previous.get("status") != "running":
            unknown = sorted(set(present) - set(listed or []))
            if listed is None or unknown:
                shown = ", ".join(unknown[:5]) if unknown else "its manifest lists no files"
                raise OutputError(
                    f"{what} {path} holds {described} and files it did not write ({shown}); "
                    "move them away, --force replaces only a run's own files"
                )
        # Set aside, not deleted: a run refused before it writes anything (a bad scene found when the
        # station is built) puts the previous one back (__exit__).
        aside = path / _SET_ASIDE
        shutil.rmtree(aside, ignore_errors=True)  # left by a run killed before its exit
        for relative in [*present, MANIFEST_NAME]:
            if (path / relative).exists():
                (aside / relative).parent.mkdir(parents=True, exist_ok=True)
                os.rename(path / relative, aside / relative)
        _remove_empty_folders(path)
        self._set_aside = aside

    # -- writing

    def file(self, name) -> Path:
        """A path inside the folder (``name`` may come from a file: it must stay inside)."""
        return contained_path(self.path, name, "output name")

    def _write_manifest(self, status: str, files: list[str]) -> None:
        data = {
            "command": self.command,
            "status": status,
            "pid": os.getpid(),
            "started": self._started,
            "argv": list(sys.argv),
            "files": files,
            **self.meta,
        }
        if status != "running":
            data["finished"] = _now()
        write_json(self.path / MANIFEST_NAME, data)

    # -- leaving

    def __exit__(self, exc_type, exc, tb) -> bool:
        stop = interruption(exc)
        if exc_type is None:
            status = "complete"
        elif stop is not None:
            status = "interrupted"
        else:
            status = "failed"
        files: list[str] = []
        restored = self._set_aside is not None
        try:
            files = _listing(self.path)
            if files or status == "complete" or self.previous is not None:
                self._write_manifest(status, files)
                self._drop_set_aside()
                restored = False
            else:  # nothing written: leave the folder as it was
                (self.path / MANIFEST_NAME).unlink(missing_ok=True)
                self._restore_set_aside()
        finally:
            self._release()
            if not files and status != "complete" and self.previous is None and not restored:
                (self.path / LOCK_NAME).unlink(missing_ok=True)
                self._undo_create()
        if isinstance(stop, Interrupted) and not stop.kept:
            stop.kept = (
                f"kept {len(files)} files in {self.path} (run.json says interrupted)"
                if files
                else "nothing was written (the run had not finished)"
            )
        return False

    def _drop_set_aside(self) -> None:
        if self._set_aside is not None:
            shutil.rmtree(self._set_aside, ignore_errors=True)
            self._set_aside = None

    def _restore_set_aside(self) -> None:
        """Puts the previous run (set aside by --force) back where it was."""
        if self._set_aside is None:
            return
        for relative in [*_listing(self._set_aside), MANIFEST_NAME]:
            if (self._set_aside / relative).exists():
                (self.path / relative).parent.mkdir(parents=True, exist_ok=True)
                os.rename(self._set_aside / relative, self.path / relative)
        shutil.rmtree(self._set_aside, ignore_errors=True)
        self._set_aside = None

    def _release(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing releases the flock
            self._lock_fd = None

    def _undo_create(self) -> None:
        if self._created:
            with contextlib.suppress(OSError):
                (self.path / LOCK_NAME).unlink(missing_ok=True)
                self.path.rmdir()
            self._created = False
