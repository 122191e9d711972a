"""Running a sweep's :class:`~fleet.run.sweep.RunSpec` s: one worker function, a cache, two executors.

:func:`run_one` is the unit of work: plain data in (the scenario's TOML text and a run id), a plain
row out, so a run gives the same row in this process, in a local process pool or on a Dask worker.
:func:`run_sweep` skips the runs whose row is cached under ``<out>/cache/<key>.json``, runs the
others on a local :class:`~concurrent.futures.ProcessPoolExecutor` or on a Dask cluster
(``distributed.Client(address)``), caches each row as it arrives (atomically) and stops cleanly on
Ctrl-C, keeping what finished.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import signal
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Literal

from fleet.net.shell import die_with_parent, safe_path
from fleet.run.sweep import RunSpec

KeepLogs = Literal["none", "failed", "all"]
# The worker's row, in column order; ``key`` (the cache key) is added by :func:`run_sweep`.
ROW_COLUMNS = ("ok", "error", "brains", "task", "figures", "attempts", "captured_attempt", "err_x_mm", "err_y_mm", "err_psi_deg",
               "err_y_mm_by_attempt", "captured_by_attempt", "min_distance_m", "collisions", "near_misses", "time_to_formation_s", "solve_ms_median",
               "solve_ms_p99", "duration_s")
TIMING_COLUMNS = ("solve_ms_median", "solve_ms_p99", "duration_s")  # vary from machine to machine
LOG_FIELD = "mcap"  # the row's field carrying a kept log's bytes from the worker; never cached
LOST_FIELD = "lost"  # marks the row of a run whose worker died (not a run that raised); never cached
SOURCE_PACKAGES = ("fleet", "world", "vessel_agent")


@functools.cache
def code_version() -> str:
    """``usv-fleet`` version + sha256 of the Python sources of fleet/, world/ and vessel_agent/."""
    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for package in SOURCE_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    try:
        version = metadata.version("usv-fleet")
    except metadata.PackageNotFoundError:  # a source tree on sys.path, not installed
        version = "source"
    return f"{version}+{digest.hexdigest()[:16]}"


def _finite(x: float | None) -> float | None:
    return x if x is not None and math.isfinite(x) else None


def _mm(x: float | None) -> float | None:
    return None if _finite(x) is None else x * 1000.0


def outcome_row(summary) -> dict[str, Any]:
    """A :class:`fleet.logs.outcome.Summary` as a row of :data:`ROW_COLUMNS` (without ``duration_s``).

    Docking figures are of attempt 1, the worst over the docking vessels (errors in mm and deg), and
    ``err_y_mm_by_attempt`` the worst |y| error of each attempt in turn, ``captured_by_attempt``
    whether every docking vessel captured in each attempt in turn;
    ``captured_attempt`` is the attempt of each docking vessel's first capture, the latest over the
    vessels (None if one never captured); solve times (ms) are the median of the attempts' medians
    and the largest attempt p99. Non-finite figures and figures a kind of run lacks are None.
    ``task`` and ``figures`` are the task's name and its figures, as the world's referee gave them.
    """
    first = [a for a in summary.attempts if a.attempt == 1]
    docking = sorted({a.vessel for a in summary.attempts})
    captures = [min((a.attempt for a in summary.attempts if a.vessel == v and a.captured), default=None)
                for v in docking]

    def worst(field: str) -> float | None:
        values = [v for v in (_finite(getattr(a, field)) for a in first) if v is not None]
        return max(values) if values else None

    medians = sorted(a.solve_ms_median for a in summary.attempts)
    names = set(summary.brains.values())
    numbers = sorted({a.attempt for a in summary.attempts})
    by_attempt = [_mm(max((a.max_err_y for a in summary.attempts if a.attempt == k), default=None)) for k in numbers]
    captured_by = [all(a.captured for a in summary.attempts if a.attempt == k) for k in numbers]
    return {
        "ok": summary.ok, "error": "",
        "brains": names.pop() if len(names) == 1 else " ".join(f"{v}:{b}" for v, b in summary.brains.items()),
        "task": summary.kind, "figures": summary.figures,
        "attempts": len(summary.attempts),
        "captured_attempt": max(captures) if captures and None not in captures else None,
        "err_x_mm": _mm(worst("max_err_x")), "err_y_mm": _mm(worst("max_err_y")),
        "err_psi_deg": worst("max_err_psi_deg"), "err_y_mm_by_attempt": by_attempt,
        "captured_by_attempt": captured_by,
        "min_distance_m": _finite(summary.min_distance),
        "collisions": summary.collisions, "near_misses": summary.near_misses,
        "time_to_formation_s": summary.time_to_formation,
        "solve_ms_median": _finite(medians[len(medians) // 2]) if medians else None,
        "solve_ms_p99": _finite(max(a.solve_ms_p99 for a in summary.attempts)) if summary.attempts else None,
    }


def error_text(exc: BaseException) -> str:
    """``Type: message (package/file.py:line)`` of the exception's last traceback frame."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = ""
    if frames:
        path = Path(frames[-1].filename)
        where = f" ({path.parent.name}/{path.name}:{frames[-1].lineno})"
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}{where}"


def _mcap_bytes(scenario_toml: str, run: str, dt_control: float, messages) -> bytes:
    from world.recorder import Recorder

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{run}.mcap"
        with Recorder(path, run, scenario_toml, dt_control) as recorder:
            for key, payload, log_time_ns in messages:
                recorder.record(key, payload, log_time_ns)
        return path.read_bytes()


def run_one(scenario_toml: str, run: str, keep_log: KeepLogs = "none", beside: str | None = None) -> dict[str, Any]:
    """Run one scenario in process and return its row (:data:`ROW_COLUMNS`); ``beside``: the
    scenario file's folder, where a brain named module:Class may sit.

    A run that raises is a row with ``ok`` false and the exception in ``error``. With ``keep_log``
    "all" (or "failed" and the run not ok), the row also carries the run's MCAP log as bytes in
    :data:`LOG_FIELD`.
    """
    from fleet.logs.outcome import summarise
    from fleet.run.inprocess import MemorySink, run_inprocess
    from fleet.scenario import parse_scenario

    started = time.perf_counter()
    sink, scenario = MemorySink(), None
    try:
        scenario = parse_scenario(scenario_toml, run)
        run_inprocess(scenario, run, sink, beside=Path(beside) if beside else None)
        row = outcome_row(summarise(scenario, ((k, p) for k, p, _ in sink.messages)))
    except Exception as exc:
        row = {column: None for column in ROW_COLUMNS} | {"ok": False, "error": error_text(exc)}
    row["duration_s"] = time.perf_counter() - started
    if scenario is not None and sink.messages and (keep_log == "all" or (keep_log == "failed" and not row["ok"])):
        row[LOG_FIELD] = _mcap_bytes(scenario_toml, run, scenario.sim.dt_control, sink.messages)
    return row


def _write_atomically(path: Path, data: bytes) -> None:
    with tempfile.NamedTemporaryFile(dir=path.parent, prefix=f".{path.name}.", delete=False) as f:
        f.write(data)
    os.replace(f.name, path)


@dataclass
class SweepResult:
    """Rows of the finished runs in spec order (``run``, the overrides, :data:`ROW_COLUMNS`, ``key``),
    how many came from the cache and how many ran, and whether Ctrl-C stopped the sweep."""

    rows: list[dict[str, Any]]
    cached: int
    executed: int
    interrupted: bool = False


def _cached(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())["row"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _wants_log(keep_logs: KeepLogs, row: dict[str, Any]) -> bool:
    return keep_logs == "all" or (keep_logs == "failed" and not row["ok"])


def _start_worker(sweep: int) -> None:
    """A pool worker leaves Ctrl-C to the sweep, which stops it (a worker that caught it would go
    on with the runs queued for it), and dies with the sweep (pid ``sweep``) however the sweep
    dies, ``kill -9`` and before the worker has started included (the parent-death signal of
    :func:`fleet.net.shell.die_with_parent`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(sweep)


def _local(specs: list[RunSpec], keep_logs: KeepLogs, jobs: int) -> Iterator[tuple[RunSpec, dict[str, Any]]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # Fresh interpreters: the same start as a Dask worker's, and no fork of a threaded parent. The
    # workers and the resource tracker start (as ``python -c``) here, importing nothing from the
    # working folder.
    with safe_path():
        pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_start_worker, initargs=(os.getpid(),))
        futures = {pool.submit(run_one, s.toml, s.run, keep_logs, s.beside): s for s in specs}
    try:
        for future in as_completed(futures):
            yield futures[future], _result(future.result)
    except BaseException:  # Ctrl-C, or the sweep stopped taking rows: end the runs under way
        workers = multiprocessing.active_children()  # the pool's workers: the sweep starts no other
        pool.shutdown(wait=False, cancel_futures=True)
        for worker in workers:
            worker.terminate()
        raise
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _dask(specs: list[RunSpec], keep_logs: KeepLogs, address: str) -> Iterator[tuple[RunSpec, dict[str, Any]]]:
    from distributed import Client, as_completed

    with Client(address, timeout="10s") as client:
        futures = {client.submit(run_one, s.toml, s.run, keep_logs, s.beside, pure=False): s for s in specs}
        try:
            for future in as_completed(futures):
                yield futures[future], _result(future.result)
        finally:
            client.cancel(list(futures))


def _result(get: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """The worker's row; a worker that died (not a run that raised) gives an error row not cached."""
    try:
        return get()
    except Exception as exc:
        return {column: None for column in ROW_COLUMNS} | {"ok": False, "error": error_text(exc), LOST_FIELD: True}


def run_sweep(specs: list[RunSpec], out: Path, jobs: int | None = None, scheduler: str | None = None,
              keep_logs: KeepLogs = "none", progress: Callable[[int, int, int], None] | None = None,
              ) -> SweepResult:
    """Run the specs not cached in ``out/cache`` and return every finished row.

    Parameters
    ----------
    specs
        The runs, from :func:`fleet.run.sweep.plan`.
    out
        The sweep's folder: ``cache/<key>.json`` per row, ``logs/<run>.mcap`` per kept log.
    jobs
        Processes of the local pool (default ``os.cpu_count()``); unused with ``scheduler``.
    scheduler
        Address of a Dask scheduler (``tcp://host:8786``) to run on instead of the local pool.
    keep_logs
        Which runs' MCAP logs to write: "none", "failed" (not ok) or "all". A cached run whose wanted
        log is missing runs again.
    progress
        Called as ``progress(done, to_run, cached)`` before the first run and after each.
    """
    cache, logs = out / "cache", out / "logs"
    cache.mkdir(parents=True, exist_ok=True)
    rows: dict[int, dict[str, Any]] = {}
    pending = []
    for s in specs:
        row = _cached(cache / f"{s.key}.json")
        if row is not None and not (_wants_log(keep_logs, row) and not (logs / f"{s.run}.mcap").exists()):
            rows[s.index] = row
        else:
            pending.append(s)
    cached, done, interrupted, lost = len(rows), 0, False, set()
    if progress:
        progress(0, len(pending), cached)
    if pending:
        runs = (_dask(pending, keep_logs, scheduler) if scheduler
                else _local(pending, keep_logs, min(jobs or os.cpu_count() or 1, len(pending))))
        try:
            for spec, row in runs:
                log = row.pop(LOG_FIELD, None)
                if log is not None:
                    logs.mkdir(exist_ok=True)
                    _write_atomically(logs / f"{spec.run}.mcap", log)
                if row.pop(LOST_FIELD, False):
                    lost.add(spec.index)
                else:
                    record = {"run": spec.run, "overrides": spec.overrides, "row": row}
                    _write_atomically(cache / f"{spec.key}.json", json.dumps(record, allow_nan=False).encode())
                rows[spec.index] = row
                done += 1
                if progress:
                    progress(done, len(pending), cached)
        except KeyboardInterrupt:
            interrupted = True  # a worker that died of the same Ctrl-C did not finish its run
            done -= len(lost)
            rows = {i: r for i, r in rows.items() if i not in lost}
        finally:
            runs.close()
    finished = [{"run": s.run, **s.overrides, **rows[s.index], "key": s.key} for s in specs if s.index in rows]
    return SweepResult(finished, cached, done, interrupted)
