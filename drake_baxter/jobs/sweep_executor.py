"""Where a sweep's runs go: a local process pool or a Dask cluster (:func:`map_jobs`).

Local runs use the spawn context (pydrake objects are not picklable, so a worker gets the job's
dataclasses and builds its own diagram); a worker process that dies (a C++ abort) is retried alone
before its row is marked failed. A signal ends the workers (or cancels the cluster's tasks).
"""

from __future__ import annotations

import os
import re
import signal
import socket
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context

from tqdm import tqdm

from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs.sweep_grid import nan_row, run_one

__all__ = ["check_scheduler", "map_jobs"]

#: How long a Dask scheduler gets to answer [s].
_DASK_CONNECT_TIMEOUT_S = 5.0


def _progress_bar(total: int, enabled: bool, desc: str = "sweep"):
    return tqdm(total=total, unit="run", desc=desc, disable=not enabled)


def _ignore_sigint() -> None:
    """Worker initializer. Ctrl-C reaches the whole foreground process group; only the main process
    acts on it (it ends the workers), so a worker neither dies mid-row nor prints a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _end_pool(pool: ProcessPoolExecutor) -> None:
    """Ends the workers now: shutdown() alone waits for the runs in progress (minutes, for a long cell)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # no public handle before Python 3.14
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(timeout=2.0)
        if process.is_alive():
            process.kill()
            process.join(timeout=1.0)


def _map_local(jobs: list[dict], function, failed_row, workers: int, bar, on_row) -> list[dict]:
    """Process pool; a pool broken by a dying worker is rebuilt, and suspects re-run alone."""
    results: dict[int, dict] = {}
    pending = list(range(len(jobs)))
    breaks = {i: 0 for i in pending}
    context = get_context("spawn")
    while pending:
        alone = [i for i in pending if breaks[i] >= 1]
        batch = alone[:1] if alone else pending
        pool = ProcessPoolExecutor(
            max_workers=1 if alone else max(1, min(workers, len(batch))), mp_context=context, initializer=_ignore_sigint
        )
        try:
            futures = {pool.submit(function, jobs[i]): i for i in batch}
            for future in as_completed(futures):
                i = futures[future]
                try:
                    results[i] = future.result()
                except BrokenProcessPool:
                    breaks[i] += 1
                    if alone:
                        results[i] = failed_row(jobs[i], "worker process died (e.g. a C++ abort)")
                    else:
                        continue
                on_row(i, results[i])
                bar.update(1)
            pool.shutdown(wait=True)
        except BaseException:  # a signal or an error of ours: no worker may outlive the sweep
            _end_pool(pool)
            raise
        pending = [i for i in pending if i not in results]
    return [results[i] for i in range(len(jobs))]


def check_scheduler(address) -> str:
    """Refuses, within seconds, a Dask scheduler address that is malformed or where nothing answers.

    ``tcp://HOST:PORT`` or ``HOST:PORT`` is probed with a plain TCP connection (a closed port
    answers at once); other protocols (tls://, inproc://, ...) are left to the client's timeout.

    Raises:
        ConfigurationError: naming the address and the reason.
    """
    if not isinstance(address, str) or not address.strip():
        raise ConfigurationError(f"sweep scheduler must be an address such as tcp://HOST:8786, got {address!r}")
    match = re.fullmatch(r"(?:tcp://)?\[?([A-Za-z0-9_.:-]+?)\]?:(\d+)/?", address.strip())
    if match is None:
        if re.fullmatch(r"[a-z]+://.+", address.strip()) and not address.startswith("tcp://"):
            return address
        raise ConfigurationError(f"sweep scheduler {address!r} is not an address such as tcp://HOST:8786")
    host, port = match.group(1), int(match.group(2))
    if not 0 < port < 65536:
        raise ConfigurationError(f"sweep scheduler {address!r}: port {port} is not in 1..65535")
    try:
        with socket.create_connection((host, port), timeout=_DASK_CONNECT_TIMEOUT_S):
            pass
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise ConfigurationError(
            f"sweep scheduler {address!r}: nothing answers at {host}:{port} ({reason}); start "
            "the scheduler (`dask scheduler`) or fix the address"
        ) from None
    return address


def _dask_client(scheduler: str):
    check_scheduler(scheduler)
    try:
        from distributed import Client
    except ImportError:
        raise ConfigurationError("sweep scheduler: Dask is not installed (pip install -e '.[dask]')") from None
    try:
        return Client(scheduler, timeout=_DASK_CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as error:
        raise ConfigurationError(
            f"sweep scheduler {scheduler!r}: cannot connect within {_DASK_CONNECT_TIMEOUT_S:g} s: {error}"
        ) from None


def _map_dask(jobs: list[dict], function, failed_row, scheduler: str, bar, on_row) -> list[dict]:
    from distributed import as_completed as dask_as_completed

    client = _dask_client(scheduler)
    futures = []
    try:
        futures = client.map(function, jobs, pure=False)
        index = {future.key: i for i, future in enumerate(futures)}
        results: dict[int, dict] = {}
        for future in dask_as_completed(futures):
            i = index[future.key]
            try:
                results[i] = future.result()
            except Exception as error:  # noqa: BLE001 (a lost worker fails only its runs)
                results[i] = failed_row(jobs[i], f"{type(error).__name__}: {error}")
            on_row(i, results[i])
            bar.update(1)
    except BaseException:  # a signal: the cluster stops working for us
        client.cancel(futures)
        raise
    finally:
        client.close()
    return [results[i] for i in range(len(jobs))]


def map_jobs(
    jobs: list[dict],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    on_row=None,
    function=None,
    failed_row=None,
    desc: str = "sweep",
) -> list[dict]:
    """Runs ``function`` (default :func:`run_one`; a module-level function that never raises, returning
    a row) on every job, locally (``workers`` processes) or on a Dask cluster; ``failed_row(job, error)``
    (default the sweep's) is the row of a job whose worker died; ``desc`` names the progress bar.

    ``on_row(index, row)`` is called in the main process as each row arrives (the sweep journals
    it). Returns the rows in the order of ``jobs``, whichever backend ran them. A signal ends the
    local workers (or cancels the cluster's tasks) before it propagates.
    """
    on_row = on_row or (lambda index, row: None)
    function, failed_row = function or run_one, failed_row or nan_row
    with _progress_bar(len(jobs), progress, desc) as bar:
        if scheduler is not None:
            return _map_dask(jobs, function, failed_row, scheduler, bar, on_row)
        return _map_local(jobs, function, failed_row, workers or os.cpu_count() or 1, bar, on_row)
