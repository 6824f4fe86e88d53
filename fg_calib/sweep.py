"""Sweeps: many independent tasks (a scene each, a robot each, a seed each) mapped either in this process
or on Dask (``dask.distributed``), with the same results either way (docs/architecture.md, "Sweeps and
fleets").

* :class:`Engine` says where: ``workers=1`` in this process, one task after the other (today's
  behaviour); ``workers=N`` a LocalCluster of N single-threaded worker processes on this machine
  (``workers=0``: one per core); ``scheduler=ADDRESS`` the workers of a running Dask cluster.
* :func:`session` opens the engine for one or more :meth:`Pool.map` calls (a LocalCluster starts at the
  first map, in ~1 s, and serves the later ones); :func:`run` is one map in its own session.
* A task is ``fn(shared, task)``: ``fn`` a module-level function (workers import it by name),
  ``shared`` the data every task reads (sent to each worker once), ``task`` its own input. Results come
  back in input order. Determinism is the task's: anything random must come from its own input (a
  seed), never from global state, so that a task gives the same bits wherever it runs.
* A task that raises makes the map raise that error (an InputError stays one, so the CLI prints its
  one ``error:`` line); of several failures the first in input order wins, as it would serially.
* Progress is the caller's ``progress(done, total)`` in this process; workers print nothing.
* Ctrl-C / SIGTERM (interrupts.py): the worker processes never see SIGINT (the terminal sends it to the
  whole process group; they start with it blocked, see _connect); the parent's interrupt cancels the
  tasks and shuts the cluster down before it propagates, so a caller's staging folder is removed only
  once no worker writes into it.

dask is imported here only, and only when a cluster is asked for (``fgcalib --help`` stays fast).
"""

from __future__ import annotations

import logging
import os
import signal
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

from fg_calib import interrupts
from fg_calib.errors import SweepError

S = TypeVar("S")
T = TypeVar("T")
R = TypeVar("R")
Progress = Callable[[int, int], None]  # (tasks done, tasks in the map)

CONNECT_TIMEOUT_S = 10.0  # to reach an existing scheduler
CLOSE_TIMEOUT_S = 10.0  # for the LocalCluster to stop its workers
BLAS_THREADS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")  # set to 1 in the workers


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class Engine:
    """Where a sweep's tasks run (see the module doc)."""

    workers: int = 1  # 1: this process; N >= 2: a LocalCluster of N processes; 0: one per core
    scheduler: str | None = None  # address of a running Dask scheduler (tcp://host:8786); workers unused

    def __post_init__(self) -> None:
        if self.workers < 0:
            raise SweepError(f"--workers {self.workers}: expected 1 (serial), N >= 2 worker processes or 0 / auto "
                             "(one per core)")

    @property
    def serial(self) -> bool:
        return self.scheduler is None and self.local_workers() == 1

    def local_workers(self, tasks: int | None = None) -> int:
        """Worker processes of the LocalCluster: never more than there are tasks."""
        n = self.workers or cores()
        return max(1, min(n, tasks)) if tasks is not None else n

    def describe(self, tasks: int | None = None) -> str:
        if self.scheduler is not None:
            return f"the Dask scheduler at {self.scheduler}"
        n = self.local_workers(tasks)
        return "serial (this process)" if n == 1 else f"a Dask LocalCluster of {n} worker processes"


def parse_workers(text: str | int) -> int:
    """``--workers``: a count (1: serial) or ``auto`` / 0 (one per core)."""
    if isinstance(text, int):
        value = text
    elif text.strip().lower() == "auto":
        value = 0
    else:
        try:
            value = int(text)
        except ValueError:
            raise SweepError(f"--workers {text!r}: expected a number of worker processes (1: serial) or 'auto' "
                             "(one per core)") from None
    Engine(value)  # the range check
    return value


class Pool:
    """An open engine: :meth:`map` runs tasks on it. The cluster starts at the first map that needs one
    (with no more workers than that map has tasks) and stops when the :func:`session` ends."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.client: Any = None  # the Dask client once connected
        self.cluster: Any = None  # the LocalCluster it started, if any
        self.warming: list[Any] = []  # the workers' warm-up tasks (futures)

    def map(self, fn: Callable[[S, T], R], tasks: Sequence[T], shared: S, progress: Progress | None = None,
            name: str = "task") -> list[R]:
        """``[fn(shared, t) for t in tasks]`` on the engine; ``progress(done, total)`` at the start (0) and
        after each task."""
        total = len(tasks)
        if progress is not None:
            progress(0, total)
        if self.client is None and (self.engine.scheduler is None and self.engine.local_workers(total) == 1):
            out = []
            for i, t in enumerate(tasks):
                out.append(fn(shared, t))
                if progress is not None:
                    progress(i + 1, total)
            return out
        if self.client is None:
            self.start(tasks=total)
        return _map_dask(self.client, fn, tasks, shared, progress, name)

    def start(self, warm: Sequence[str] = (), tasks: int | None = None) -> None:
        """Connect now (a LocalCluster of up to ``tasks`` workers) and have the workers import the modules
        ``warm`` names in the background: what the caller does meanwhile (reading the data) overlaps the
        workers' start-up instead of preceding it."""
        if self.client is not None or self.engine.serial:
            return
        self.cluster, self.client = _connect(self.engine, tasks)
        if warm:  # one task per worker, not waited for (kept referenced, or the scheduler would drop them)
            self.warming = [self.client.submit(warm_up, *warm, workers=[w], allow_other_workers=False, pure=False,
                                               key=f"warm-up-{uuid.uuid4().hex[:8]}")
                            for w in self.client.scheduler_info().get("workers", {})]

    def close(self) -> None:
        with interrupts.shielded():  # a second Ctrl-C must not leave workers running
            client, cluster, self.client, self.cluster, self.warming = self.client, self.cluster, None, None, []
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close(timeout=CLOSE_TIMEOUT_S)


def _map_dask(client: Any, fn: Callable[[S, T], R], tasks: Sequence[T], shared: S, progress: Progress | None,
              name: str) -> list[R]:
    from distributed import as_completed

    total = len(tasks)
    if not total:
        return []
    tag = uuid.uuid4().hex[:8]  # keys unique per map: the scheduler must not reuse an earlier map's results
    [data] = client.scatter([shared], broadcast=True, hash=False)
    futures = [client.submit(fn, data, t, key=f"{name}-{tag}-{i}", pure=False) for i, t in enumerate(tasks)]
    index = {f.key: i for i, f in enumerate(futures)}
    done: set[int] = set()
    failed: dict[int, BaseException] = {}
    try:
        for fut in as_completed(futures):
            i = index[fut.key]
            done.add(i)
            if fut.status == "error":
                failed[i] = fut.exception()
            if progress is not None:
                progress(len(done), total)
            if failed:
                first = min(failed)
                if all(j in done for j in range(first)):  # the first failure in input order, as serially
                    raise failed[first]
        return [f.result() for f in futures]
    finally:
        client.cancel(futures, force=True)  # nothing of this map keeps running (after an error or Ctrl-C)


@contextmanager
def session(engine: Engine, warm: Sequence[str] = ()) -> Iterator[Pool]:
    """The engine open for :meth:`Pool.map`; closed (the LocalCluster stopped, its workers gone) on leaving,
    also after an error or Ctrl-C. ``warm``: the session will map tasks of these modules, so the cluster
    starts at once and its workers import them while the caller prepares the tasks (:meth:`Pool.start`);
    without, it starts at the first map that needs it."""
    quiet = _quiet_logs() if not engine.serial else None
    pool = Pool(engine)
    interrupted = False
    try:
        if warm:
            pool.start(warm)
        yield pool
    except BaseException:
        # The scheduler runs in this process: a request it was serving when the workers stopped (a
        # scatter's replication, say) ends as an asyncio task whose error nobody retrieves, logged when
        # the task is collected, which can be after this block. The process is leaving with our own
        # error line, so its loggers stay quiet rather than print the engine's traceback after it.
        interrupted = True
        raise
    finally:
        pool.close()
        if quiet is not None and not interrupted:
            quiet.restore()


def run(fn: Callable[[S, T], R], tasks: Sequence[T], shared: S, engine: Engine = Engine(),
        progress: Progress | None = None, name: str = "task") -> list[R]:
    """One map in its own session."""
    with session(engine) as pool:
        return pool.map(fn, tasks, shared, progress, name)


def _connect(engine: Engine, tasks: int | None) -> tuple[Any, Any]:
    # SIGINT blocked from the import on (the threads dask starts then inherit the mask; see below)
    old = _block_sigint() if engine.scheduler is None else None
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError as err:
        _restore_mask(old)
        raise SweepError(f"{engine.describe(tasks)} needs dask.distributed, which is not installed "
                         f"({err}): pip install 'dask[distributed]', or run serially with --workers 1") from err
    if engine.scheduler is not None:
        try:
            return None, Client(engine.scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as err:
            raise SweepError(f"--scheduler {engine.scheduler}: cannot connect to a Dask scheduler there "
                             f"({type(err).__name__}: {' '.join(str(err).split()) or 'no answer'}): start one "
                             "('dask scheduler' and 'dask worker ADDRESS'), or leave --scheduler out to use "
                             "this machine") from err
    # one thread per worker process: the tasks are Python-bound (the GIL), the processes give the parallelism.
    # SIGINT is blocked while the cluster starts: its event-loop thread, which spawns the workers (also any
    # restarted later), inherits the mask, and so do the workers, whom a terminal's Ctrl-C (sent to the whole
    # process group) then never reaches; an interrupt meanwhile stays pending and is raised once unblocked.
    # the workers inherit this process's dask config: no statistical profiler sampling the task thread every
    # 10 ms and no GIL monitor (they cost the tasks CPU and nothing here reads them); no memory limit (the
    # tasks are small; a limit would only add a monitor polling the process every 100 ms); one BLAS thread
    # per worker (the processes are the parallelism) but malloc left as it is (dask's aggressive trimming,
    # MALLOC_TRIM_THRESHOLD_, costs numpy-heavy tasks page faults)
    dask.config.set({"distributed.worker.profile.enabled": False,
                     "distributed.admin.system-monitor.gil.enabled": False,
                     "distributed.admin.system-monitor.interval": "2s",
                     "distributed.nanny.pre-spawn-environ": {k: 1 for k in BLAS_THREADS}})
    try:
        cluster = LocalCluster(n_workers=engine.local_workers(tasks), threads_per_worker=1, processes=True,
                               memory_limit=0, dashboard_address=None, silence_logs=logging.CRITICAL,
                               preload=[__name__])
    except BaseException:
        _restore_mask(old)
        raise
    try:
        _restore_mask(old)  # a pending interrupt is raised here, with the cluster to close
        return cluster, Client(cluster)
    except BaseException:
        with interrupts.shielded():
            cluster.close(timeout=CLOSE_TIMEOUT_S)
        raise


def _block_sigint() -> set[int | signal.Signals] | None:
    if not hasattr(signal, "pthread_sigmask"):
        return None
    # multiprocessing's resource tracker, started on the first spawn, unblocks SIGINT in the thread that
    # starts it (after starting itself with it blocked): started here first, so that it leaves ours alone
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    return set(signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}))


def _restore_mask(old: set[int | signal.Signals] | None) -> None:
    if old is not None:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def warm_up(*modules: str) -> None:
    """Import ``modules`` (in a worker, ahead of its first task)."""
    import importlib

    for name in modules:
        importlib.import_module(name)


def dask_setup(worker: Any) -> None:
    """Dask's preload hook, run in each LocalCluster worker process as it starts (main thread): ignore
    SIGINT (also where the platform has no signal masks), which the terminal sends to the whole process
    group on Ctrl-C; the parent stops the workers. Keeps the workers' own logs quiet (stderr is the
    parent's terminal)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


@dataclass
class _Quiet:
    levels: dict[str, int]

    def restore(self) -> None:
        for name, level in self.levels.items():
            logging.getLogger(name).setLevel(level)


def _quiet_logs() -> _Quiet:
    """Dask's warnings (a worker stopped while it computed, a slow close) are about the engine, not the
    user's input: kept off the terminal, where the command's own lines are."""
    names = ("distributed", "dask", "tornado", "asyncio")
    out = _Quiet({n: logging.getLogger(n).level for n in names})
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL)
    return out
