"""Running a campaign: the local process pool, a Dask cluster, the loop that feeds them and
writes each result as it arrives, and the progress line."""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import Any

from quadsim.campaign.db import ResultsDB
from quadsim.campaign.spec import CampaignSpec, Configuration
from quadsim.campaign.worker import run_config
from quadsim.errors import ConfigError, one_line

IN_FLIGHT_PER_WORKER = 2


@dataclass
class CampaignReport:
    """What one invocation did. ``not_run`` counts rollouts lost to a failed worker (rerun to retry)."""

    total: int
    skipped: int
    ran: int = 0
    ok: int = 0
    diverged: int = 0
    error: int = 0
    not_run: int = 0
    elapsed: float = 0.0
    failures: list[str] = field(default_factory=list)
    recorded: int = 0
    recording_failures: list[str] = field(default_factory=list)
    interrupted: bool = False


class Progress:
    """A one-line progress bar with rate and ETA on a terminal; silent otherwise."""

    def __init__(self, total: int, stream: Any = None, enabled: bool | None = None, width: int = 28):
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.width = width
        self.started = time.monotonic()
        self._last = 0.0

    def update(self, report: CampaignReport, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < 0.1:
            return
        self._last = now
        done, total = report.ran + report.not_run, max(self.total, 1)
        elapsed = now - self.started
        rate = report.ran / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else math.inf
        filled = int(self.width * done / total)
        bar = "#" * filled + "-" * (self.width - filled)
        eta_text = "--:--" if not math.isfinite(eta) else f"{int(eta) // 60:02d}:{int(eta) % 60:02d}"
        self.stream.write(f"\r[{bar}] {done}/{self.total} {100 * done / total:3.0f}% {rate:5.2f}/s "
                          f"ETA {eta_text}  diverged {report.diverged} errors {report.error}")
        self.stream.flush()

    def close(self, report: CampaignReport) -> None:
        if self.enabled:
            self.update(report, force=True)
            self.stream.write("\n")
            self.stream.flush()


def run_campaign(spec: CampaignSpec, db: ResultsDB, executor: cf.Executor, in_flight: int,
                 progress: Progress | None = None, record: dict[str, str] | None = None) -> CampaignReport:
    """Run every configuration of ``spec`` not yet in ``db`` on ``executor``; each result is
    written as it arrives. At most ``in_flight`` rollouts are submitted at a time. ``record``
    is passed to :func:`run_config` (rerun recordings of the rollouts flown now)."""
    done = db.keys()
    todo = [c for c in spec.configurations if c.key not in done]
    report = CampaignReport(total=len(spec.configurations), skipped=len(spec.configurations) - len(todo))
    started = time.perf_counter()
    pending: dict[cf.Future, Configuration] = {}
    queue = iter(todo)
    broken = False

    def fill() -> None:
        nonlocal broken
        while not broken and len(pending) < in_flight:
            conf = next(queue, None)
            if conf is None:
                return
            try:
                pending[executor.submit(run_config, conf.config, record)] = conf
            except (cf.BrokenExecutor, RuntimeError) as exc:
                broken = True
                report.failures.append(f"executor failed: {one_line(exc) or type(exc).__name__}")
                report.not_run += 1

    def record_outcome(fut: cf.Future) -> None:
        nonlocal broken
        conf = pending.pop(fut)
        try:
            outcome = fut.result()
        except Exception as exc:  # noqa: BLE001 - the worker itself died; no row, rerun retries
            report.not_run += 1
            report.failures.append(f"{type(exc).__name__}: {one_line(exc)}")
            broken = broken or isinstance(exc, cf.BrokenExecutor)
            return
        db.insert(conf, outcome)
        report.ran += 1
        if "recording" in outcome:
            report.recorded += 1
        if "recording_error" in outcome:
            report.recording_failures.append(outcome["recording_error"])
        setattr(report, outcome["status"], getattr(report, outcome["status"]) + 1)
        if progress is not None:
            progress.update(report)

    try:
        fill()
        while pending:
            finished, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for fut in finished:
                record_outcome(fut)
            fill()
    except KeyboardInterrupt:
        # Ctrl-C (or SIGTERM, see quadsim.cli.campaign): keep every rollout already flown, then stop.
        for fut in [f for f in pending if f.done() and not f.cancelled()]:
            record_outcome(fut)
        report.interrupted = True
        if progress is not None:
            progress.close(report)
        raise
    report.not_run += sum(1 for _ in queue) if broken else 0
    report.elapsed = time.perf_counter() - started
    if progress is not None:
        progress.close(report)
    return report


def default_workers() -> int:
    """Cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


#: A local pool may have at most this many workers per core (each is a whole interpreter with
#: MuJoCo and numba, hundreds of MB): more only slows the campaign and can exhaust memory.
MAX_WORKERS_PER_CORE = 4


def check_workers(workers: int) -> int:
    """``--workers`` for a local pool: 1 to MAX_WORKERS_PER_CORE x the cores this process may
    use (ConfigError otherwise, before any process starts)."""
    limit = MAX_WORKERS_PER_CORE * default_workers()
    if not 1 <= workers <= limit:
        raise ConfigError(f"--workers must be between 1 and {limit} ({MAX_WORKERS_PER_CORE} per core of the "
                          f"{default_workers()} this process may use), got {workers}")
    return workers


BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def local_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A process pool whose workers fork from a fresh "forkserver" that has imported quadsim:
    cheap worker starts, and safe even when the caller has threads (a fork of a threaded
    process can deadlock). As with any spawn/forkserver pool, a script that calls this (or
    :func:`quadsim.analysis.bench.parallel_efficiency`) must keep its top-level work under
    ``if __name__ == "__main__":``, since the server imports the main module."""
    import multiprocessing

    # One BLAS thread per worker process. With OpenBLAS's default (a thread per core, spinning
    # after each call) two workers on two cores fight over the cores: measured here, 2-worker
    # efficiency 0.67 with the default, 0.96 with one thread. The forkserver is a fresh
    # interpreter started with this process's environment, so this takes effect there; a value
    # the user set is kept. (Dask's nanny sets the same variables for its workers.)
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["quadsim.campaign", "quadsim.loop.rollout", "quadsim.analysis.metrics"])
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_start,
                                  initargs=(os.getpid(),))


#: [s] how often a pool worker checks that the process that started the pool is alive.
ORPHAN_CHECK_INTERVAL = 0.2


def _worker_start(owner: int) -> None:
    """Initializer of each local pool worker: Ctrl-C is the owner's to handle (a terminal sends
    SIGINT to the whole process group; the owner stops the workers), and a watchdog thread ends
    the worker as soon as the owner is gone (SIGKILL leaves no chance to clean up): its parent,
    the forkserver, exits when the owner dies, so the worker's parent changes, or the owner's
    pid no longer exists. The forkserver and the resource tracker end with the last of them."""
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    server = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(ORPHAN_CHECK_INTERVAL)
            if os.getppid() != server or not _alive(owner):
                os._exit(1)

    threading.Thread(target=watch, name="quadsim-orphan-watch", daemon=True).start()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else (the pid was reused)
        return False
    return True


def stop_pool(executor: cf.ProcessPoolExecutor) -> None:
    """Stop a local pool now: cancel what has not started and end the workers (the rollouts
    they were flying are lost; each finished one is already in the database)."""
    procs = list((getattr(executor, "_processes", None) or {}).values())
    executor.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=60)


class _Executor:
    """Context manager yielding (executor, in_flight, description) for the CLI options."""

    def __init__(self, workers: int | None, address: str | None):
        self.workers, self.address = workers, address
        self.client: Any = None
        self.executor: cf.Executor | None = None

    def __enter__(self) -> tuple[cf.Executor, int, str]:
        if self.address is None:
            n = self.workers or default_workers()
            self.executor = local_pool(n)
            return self.executor, IN_FLIGHT_PER_WORKER * n, f"{n} worker{'s' if n != 1 else ''}"
        try:
            from dask.distributed import Client
        except ImportError as exc:
            raise ConfigError(f"--executor needs dask.distributed: {exc}") from None
        try:
            self.client = Client(self.address, timeout="10s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"cannot connect to the Dask scheduler at {self.address}: "
                              f"{one_line(exc) or type(exc).__name__}") from None
        threads = sum(self.client.nthreads().values())
        self.executor = self.client.get_executor(pure=False)
        where = f"Dask at {self.address} ({threads} threads)"
        return self.executor, max(IN_FLIGHT_PER_WORKER * threads, 4), where

    def __exit__(self, *exc: object) -> None:
        interrupted = exc[0] is not None
        if self.executor is not None:
            if isinstance(self.executor, cf.ProcessPoolExecutor):
                if interrupted:
                    stop_pool(self.executor)
                else:
                    self.executor.shutdown(wait=True, cancel_futures=True)
            else:
                # A Dask cluster's workers are the cluster's: the futures of this client are
                # cancelled when it closes (a running task finishes on its worker, unrecorded).
                self.executor.shutdown(wait=not interrupted)
        if self.client is not None:
            self.client.close()
