"""Running a campaign: the local process pool, a Dask cluster, and the loop that feeds them and
writes each result as it arrives (reporting each through a callback: the command line draws the
progress, :mod:`quadsim.cli.progress`)."""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadsim.campaign.db import ResultsDB
from quadsim.campaign.spec import CampaignSpec, Configuration
from quadsim.campaign.worker import run_config, run_configs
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


def run_campaign(spec: CampaignSpec, db: ResultsDB, executor: cf.Executor, in_flight: int,
                 on_progress: Callable[[CampaignReport], None] | None = None,
                 record: dict[str, str] | None = None,
                 restart: Callable[[], cf.Executor] | None = None, batch: int = 1) -> CampaignReport:
    """Run every configuration of ``spec`` not yet in ``db`` on ``executor``; each result is
    written as it arrives. At most ``in_flight`` rollouts are submitted at a time. ``record``
    is passed to :func:`run_config` (rerun recordings of the rollouts flown now).
    ``on_progress(report)`` is called as each row is written (``report.ran`` rows of the
    ``report.total - report.skipped`` to fly; for a progress display).

    ``restart`` (a local pool's): stops the broken pool and returns a new one. A worker process
    that dies (a plugin's ``os._exit``, a crash in compiled code, the kernel's out-of-memory
    killer) breaks a local pool, and every rollout in flight on it fails with it. Each of those
    is then flown again alone, in a one-worker pool of its own (:func:`fly_alone`): one that
    ends its worker again is recorded as an ``error`` row naming how the worker died
    (:func:`died_outcome`), the others as they fly; then the campaign goes on with the pool
    ``restart`` gives. Without ``restart``, or if even a new one-worker pool cannot fly, the
    rollouts left are counted in ``not_run`` (a rerun retries them).

    ``batch`` > 1: consecutive configurations (in the spec's order) of one model file and one
    controller go to a worker up to ``batch`` at a time and fly together
    (:func:`~quadsim.campaign.worker.run_configs`, :mod:`quadsim.batch`); their rows are those
    flown alone. ``in_flight`` then counts such batches."""
    done = db.keys()
    todo = [c for c in spec.configurations if c.key not in done]
    report = CampaignReport(total=len(spec.configurations), skipped=len(spec.configurations) - len(todo))
    started = time.perf_counter()
    pending: dict[cf.Future, list[Configuration]] = {}
    queue = collections.deque(todo)
    suspects: list[Configuration] = []  # in flight when the pool broke
    broken = False
    broken_by = ""

    def take() -> list[Configuration]:
        confs = [queue.popleft()]
        key = batch_key(confs[0])
        while len(confs) < batch and queue and batch_key(queue[0]) == key:
            confs.append(queue.popleft())
        return confs

    def fill() -> None:
        nonlocal broken, broken_by
        while not broken and len(pending) < in_flight and queue:
            confs = take()
            try:
                if len(confs) == 1:
                    fut = executor.submit(run_config, confs[0].config, record)
                else:
                    fut = executor.submit(run_configs, [c.config for c in confs], record)
                pending[fut] = confs
            except (cf.BrokenExecutor, RuntimeError) as exc:
                broken = True
                queue.extendleft(reversed(confs))
                broken_by = broken_by or f"executor failed: {one_line(exc) or type(exc).__name__}"

    def insert(conf: Configuration, outcome: dict[str, Any]) -> None:
        db.insert(conf, outcome)
        report.ran += 1
        if "recording" in outcome:
            report.recorded += 1
        if "recording_error" in outcome:
            report.recording_failures.append(outcome["recording_error"])
        setattr(report, outcome["status"], getattr(report, outcome["status"]) + 1)
        if on_progress is not None:
            on_progress(report)

    def record_outcome(fut: cf.Future) -> None:
        nonlocal broken, broken_by
        confs = pending.pop(fut)
        exc = fut.exception()  # done: this does not wait
        if isinstance(exc, cf.BrokenExecutor):  # a worker died: which rollout did it, if any, is found below
            broken = True
            suspects.extend(confs)
            broken_by = broken_by or f"{type(exc).__name__}: {one_line(exc)}"
        elif isinstance(exc, Exception):  # the worker could not run it; no row, rerun retries
            report.not_run += len(confs)
            report.failures.append(f"{type(exc).__name__}: {one_line(exc)}")
        elif exc is not None:  # a KeyboardInterrupt the rollout's own code raised in its worker
            for conf in confs:
                insert(conf, {"status": "error", "summary": None, "error": f"{type(exc).__name__}: {one_line(exc)}"})
        else:
            outcomes = fut.result()
            for conf, outcome in zip(confs, [outcomes] if len(confs) == 1 else outcomes, strict=True):
                insert(conf, outcome)

    try:
        while True:
            fill()
            while pending:
                finished, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for fut in finished:
                    record_outcome(fut)
                fill()
            if not broken or restart is None or not suspects:
                break
            with contextlib.closing(fly_alone(list(suspects), record)) as alone:
                for conf, outcome in alone:
                    if outcome is None:  # even a fresh one-worker pool cannot fly: give up
                        break
                    insert(conf, outcome)
                    suspects.remove(conf)
            if suspects:
                break
            executor = restart()
            broken, broken_by = False, ""
    except KeyboardInterrupt:
        # Ctrl-C, SIGTERM or SIGHUP (quadsim.interrupts): keep every rollout already flown, then stop.
        for fut in [f for f in pending if f.done() and not f.cancelled()]:
            record_outcome(fut)
        report.interrupted = True
        raise
    if broken:
        report.not_run += len(suspects) + len(queue)
        report.failures.insert(0, broken_by)
    report.elapsed = time.perf_counter() - started
    return report


def batch_key(conf: Configuration) -> tuple:
    """What configurations must share to fly in one batch: the model file and the controller
    (the fused step is the controller's kernel with the components' kinds; :mod:`quadsim.batch`
    groups further by it inside a batch)."""
    sc = conf.config["scenario"]
    return sc.get("model"), sc.get("controller")


def fly_alone(confs: list[Configuration], record: dict[str, str] | None
              ) -> Iterator[tuple[Configuration, dict[str, Any] | None]]:
    """Fly each configuration in a one-worker local pool, one at a time: ``(conf, outcome)``,
    the outcome of :func:`run_config`, or :func:`died_outcome` if the rollout ended its worker
    (the pool is then replaced for the next). ``(conf, None)`` ends it if a new pool cannot even
    run a trivial task: the pool itself is broken, not the rollout."""
    pool = None
    try:
        for conf in confs:
            if pool is None:
                pool = local_pool(1)
                try:
                    pool.submit(os.getpid).result()  # the worker is up before the rollout is blamed
                except cf.BrokenExecutor:
                    yield conf, None
                    return
            worker = next(iter(pool._processes.values()))  # noqa: SLF001 - its exit code names the cause
            try:
                outcome = pool.submit(run_config, conf.config, record).result()
            except cf.BrokenExecutor:
                worker.join(timeout=60)
                outcome = died_outcome(worker.exitcode)
                stop_pool(pool)
                pool = None
            yield conf, outcome
    finally:
        if pool is not None:
            stop_pool(pool)


def died_outcome(exitcode: int | None) -> dict[str, Any]:
    """The ``error`` outcome of a rollout whose worker process died while flying it alone."""
    if exitcode is not None and exitcode < 0:
        try:
            how = f"was killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            how = f"was killed by signal {-exitcode}"
    else:
        how = f"exited with status {exitcode}" if exitcode is not None else "died"
    return {"status": "error", "summary": None,
            "error": f"WorkerDied: the worker process flying this rollout {how} (it was flown alone)"}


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
    ``if __name__ == "__main__":``, since the server imports the main module.

    The signals that end a command (SIGINT, SIGTERM, SIGHUP: :mod:`quadsim.interrupts`) are the
    owner's: a terminal sends Ctrl-C and a hang-up to the whole process group, a job scheduler
    its SIGTERM to every process of the job, and the owner, not each worker, decides what
    happens (the rows flown are kept, then the pool is stopped). So the forkserver (and
    Python's resource tracker beside it) start with those signals blocked, and each worker
    ignores them (:func:`_worker_start`) but for a SIGTERM from the owner itself
    (:func:`stop_pool`, or the pool ending its workers when one has died). Every process of the
    pool ends with its owner, however the owner ends (SIGKILL included)."""
    ctx = start_forkserver()
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_start,
                                  initargs=(os.getpid(), _start_time(os.getpid())))


def start_forkserver():
    """Start the forkserver of :func:`local_pool` (idempotent) and return its multiprocessing
    context. The server is a fresh interpreter that imports quadsim (seconds); the command line
    calls this before it checks the spec, so that import runs beside the check instead of after
    it (measured: the first row of a campaign arrives that much sooner). A server started for a
    spec that is then refused ends with its owner; it writes nothing."""
    import multiprocessing
    from multiprocessing import forkserver, resource_tracker

    # One BLAS thread per worker process. With OpenBLAS's default (a thread per core, spinning
    # after each call) two workers on two cores fight over the cores: measured here, 2-worker
    # efficiency 0.67 with the default, 0.96 with one thread. The forkserver is a fresh
    # interpreter started with this process's environment, so this takes effect there; a value
    # the user set is kept. (Dask's nanny sets the same variables for its workers.)
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    ctx = multiprocessing.get_context("forkserver")
    # quadsim.campaign.warm flies a tiny flight in the server, so that every worker forked from it
    # starts with the MJCF, a design, numba's kernels and the LP solver loaded (a worker's first
    # row cost 1-2 s more without it).
    ctx.set_forkserver_preload(["quadsim.campaign", "quadsim.loop.rollout", "quadsim.analysis.metrics",
                                "quadsim.campaign.warm"])
    # Each process started meanwhile inherits the block (and so every worker the server forks).
    # The tracker's own start blocks SIGINT and SIGTERM and then unblocks them (it ignores them
    # itself): blocked again before the server starts.
    with _ending_signals_blocked() as block_again, _no_working_directory_on_path():
        resource_tracker.ensure_running()
        block_again()
        forkserver.ensure_running()
    return ctx


@contextlib.contextmanager
def _no_working_directory_on_path() -> Iterator[None]:
    """Start the forkserver without the working directory first on its ``sys.path``.

    The server is ``python -c ...``, which puts the working directory first on the path, and it
    imports quadsim (its preload) before it applies the owner's ``sys.path`` (Python 3.11's
    ``forkserver.main`` does not apply it at all). Run from a checkout of quadsim with quadsim
    installed normally (the README's main command: ``pip install .`` then ``quadsim paper`` in
    the checkout), it imported the checkout's ``quadsim/`` folder, which lacks
    ``quadsim.faults`` (the wheel maps ``faults/`` there), and every worker died. With
    ``PYTHONSAFEPATH`` (Python >= 3.11) the server's path starts as the owner's does; each worker
    then gets the owner's ``sys.path`` as any spawned process does."""
    saved = os.environ.get("PYTHONSAFEPATH")
    os.environ["PYTHONSAFEPATH"] = "1"
    try:
        yield
    finally:
        if saved is None:
            del os.environ["PYTHONSAFEPATH"]
        else:
            os.environ["PYTHONSAFEPATH"] = saved


@contextlib.contextmanager
def _ending_signals_blocked() -> Iterator[Callable[[], None]]:
    """Block SIGINT, SIGTERM and SIGHUP in this thread (a process started meanwhile inherits the
    mask); one that arrives meanwhile is delivered at the end. Yields a function that blocks
    them again (after a library unblocked some)."""
    from quadsim.interrupts import ENDING_SIGNALS

    def block() -> None:
        signal.pthread_sigmask(signal.SIG_BLOCK, ENDING_SIGNALS)

    if threading.current_thread() is not threading.main_thread():
        yield lambda: None  # this thread's mask is not the one a process started from here would get
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, ENDING_SIGNALS)
    try:
        yield block
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


#: [s] how often a pool worker checks that the process that started the pool is alive.
ORPHAN_CHECK_INTERVAL = 0.2


def _worker_start(owner: int, owner_started: str | None) -> None:
    """Initializer of each local pool worker. The ending signals are the owner's (see
    :func:`local_pool`): SIGINT and SIGHUP are ignored, SIGTERM is blocked and taken by a
    watchdog thread, which ends the worker only for a SIGTERM sent by the owner. The same
    thread ends the worker as soon as the owner is gone (SIGKILL leaves the owner no chance to
    clean up): the owner's pid no longer names it (exited, a zombie, or reused), or the
    worker's parent, the forkserver, has exited. The worker lets go of its copy of the
    forkserver's "alive" pipe, so the forkserver exits as soon as the owner does."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})  # threads started later inherit it
    _release_forkserver()
    server = os.getppid()

    def watch() -> None:
        while True:
            info = signal.sigtimedwait({signal.SIGTERM}, ORPHAN_CHECK_INTERVAL)
            if info is not None and info.si_pid == owner:
                os._exit(128 + signal.SIGTERM)
            if os.getppid() != server or not _alive(owner, owner_started):
                os._exit(1)

    threading.Thread(target=watch, name="quadsim-orphan-watch", daemon=True).start()


def _release_forkserver() -> None:
    """Close this worker's copy of the forkserver's "alive" pipe (each worker inherits one, and
    the server runs until every copy is closed), so the server ends with the owner."""
    try:
        from multiprocessing import forkserver

        server = forkserver._forkserver  # noqa: SLF001 - no public way to let go of it
        fd = server._forkserver_alive_fd  # noqa: SLF001
    except AttributeError:
        return
    if fd is not None:
        with contextlib.suppress(OSError):
            os.close(fd)
        server._forkserver_alive_fd = None  # noqa: SLF001


def _start_time(pid: int) -> str | None:
    """The start time of process ``pid`` (field 22 of /proc/PID/stat; None without /proc)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat[stat.rindex(")") + 2:].split()[19]


def _alive(pid: int, started: str | None = None) -> bool:
    """Whether process ``pid`` is still the one that started at ``started`` and has not exited
    (a zombie, exited but not yet reaped by its parent, counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    except OSError:
        stat = None
    if stat is not None:
        fields = stat[stat.rindex(")") + 2:].split()
        return fields[0] not in ("Z", "X", "x") and (started is None or fields[19] == started)
    try:  # no /proc
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else (the pid was reused)
        return False
    return True


def stop_pool(executor: cf.ProcessPoolExecutor) -> None:
    """Stop a local pool now: cancel what has not started and end the workers (the rollouts
    they were flying are lost; each finished one is already in the database). Returns once
    every worker has exited."""
    procs = list((getattr(executor, "_processes", None) or {}).values())
    executor.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.kill()
    for p in procs:
        p.join(timeout=60)


class _Executor:
    """Context manager yielding (executor, in_flight, description) for the CLI options; for a
    local pool, :attr:`restart` replaces a broken pool (see :func:`run_campaign`)."""

    def __init__(self, workers: int | None, address: str | None):
        self.workers, self.address = workers, address
        self.client: Any = None
        self.executor: cf.Executor | None = None
        self.restart: Callable[[], cf.Executor] | None = None

    def __enter__(self) -> tuple[cf.Executor, int, str]:
        if self.address is None:
            n = self.workers or default_workers()
            self.executor = local_pool(n)
            self.restart = self._restart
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

    def _restart(self) -> cf.Executor:
        """Stop the (broken) local pool and start a new one of the same size."""
        old, self.executor = self.executor, None
        if isinstance(old, cf.ProcessPoolExecutor):
            stop_pool(old)
        self.executor = local_pool(self.workers or default_workers())
        return self.executor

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
