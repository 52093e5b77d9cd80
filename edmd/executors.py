"""Executors for ensemble work units: serial, a local process pool, or a Dask cluster.

Every executor has one method that matters::

    for key, result, error in executor.imap_unordered(fn, tasks):   # tasks: iterable of (key, args)
        ...   # error: the exception the unit raised (result None), or None

A failing unit does not stop the others: its exception is handed back with its
key, and the caller decides (the ensemble runner keeps going and reports).
KeyboardInterrupt is never caught here.

``fn`` must be a top-level (picklable) function of plain data; results come
back as they complete, in any order. At most ``window`` tasks are in flight,
so a 300000-unit run neither floods the scheduler nor loses more than the
in-flight units on interruption. Because every unit is a pure function of its
arguments, which executor runs it and in what order cannot change a single
bit of the results.

Dask is imported only by :class:`DaskExecutor`, so the local pool needs no
``distributed`` at import time. ``DaskExecutor("tcp://host:8786")`` connects to
any Dask scheduler: ``distributed.LocalCluster``, dask-jobqueue's SLURMCluster,
dask-kubernetes ... the code path is the same.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import multiprocessing
import os
from typing import Any, Callable, Iterable, Iterator
from edmd.interrupts import stop_requested

__all__ = ["SerialExecutor", "PoolExecutor", "DaskExecutor", "SchedulerFileExecutor", "SchedulerFileError",
           "read_scheduler_file", "make_executor", "default_workers"]

Task = tuple[Any, tuple]


def default_workers() -> int:
    """Usable CPU count (affinity-aware)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def _die_with_parent(parent_pid: int) -> None:
    """Pool worker initializer: end this worker when the parent process ends, however it ends.

    SIGTERM and Ctrl-C of the parent already shut the pool down; SIGKILL cannot be
    caught, so the worker asks the kernel for SIGKILL when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``, Linux; the pool spawns its workers from the main
    thread, whose exit is the process's) and, as a fallback elsewhere or if the
    parent died before this ran, a daemon thread checks every second that the parent
    is still its parent and exits otherwise.
    """
    import signal
    import sys
    import threading
    import time

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl: the thread below still works
            pass
    if os.getppid() != parent_pid:  # the parent is already gone
        os._exit(1)

    def watch():
        while True:
            time.sleep(1.0)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="tapsuite-parent-watch", daemon=True).start()


class Executor:
    """The protocol every executor follows: ``imap_unordered(fn, tasks)`` yields
    ``(key, result, error)`` as units finish; ``close(cancel)``; a context manager."""

    def close(self, cancel: bool = False) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close(cancel=exc[0] is not None)


class SerialExecutor(Executor):
    """Runs each unit in this process, lazily, one at a time (tests, debugging, profiling)."""

    workers = 1
    description = "serial (in-process)"

    def imap_unordered(self, fn: Callable, tasks: Iterable[Task]) -> Iterator[tuple[Any, Any, BaseException | None]]:
        for key, args in tasks:
            try:
                result = fn(*args)
            except Exception as exc:  # noqa: BLE001 - handed to the caller with its key
                yield key, None, exc
            else:
                yield key, result, None


class PoolExecutor(SerialExecutor):
    """A local ``ProcessPoolExecutor`` with ``workers`` processes (spawn start method:
    no inherited HDF5 handles or threads in the children)."""

    def __init__(self, workers: int | None = None, *, window: int | None = None):
        self.workers = int(workers or default_workers())
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.window = int(window or 2 * self.workers)
        self.description = f"local process pool, {self.workers} worker{'s' if self.workers != 1 else ''}"
        self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=_die_with_parent, initargs=(os.getpid(),))

    def imap_unordered(self, fn, tasks):
        it = iter(tasks)
        pending: dict[cf.Future, Any] = {}

        def fill():
            while len(pending) < self.window:
                try:
                    key, args = next(it)
                except StopIteration:
                    return
                pending[self._pool.submit(fn, *args)] = key


        fill()
        while pending:
            done, _ = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            if stop_requested():  # SIGTERM: stop here, a safe point, within 0.2 s
                raise KeyboardInterrupt
            for fut in done:
                key = pending.pop(fut)
                exc = fut.exception()
                if exc is not None and not isinstance(exc, Exception):
                    raise exc
                if isinstance(exc, cf.process.BrokenProcessPool):
                    raise exc  # the pool is gone: nothing more will complete
                yield key, (None if exc else fut.result()), exc
            fill()

    def close(self, cancel: bool = False) -> None:
        if self._pool is not None:
            procs = list((getattr(self._pool, "_processes", None) or {}).values())
            self._pool.shutdown(wait=not cancel, cancel_futures=cancel)
            if cancel:  # do not leave spawned children computing units nobody will write
                for p in procs:
                    if p.is_alive():
                        p.terminate()
                for p in procs:
                    p.join(timeout=5)
            self._pool = None


class DaskExecutor(SerialExecutor):
    """Work units on a Dask distributed cluster: ``Client(address).submit`` + ``as_completed``.

    The window (units in flight) is ``window`` if given, else two per worker thread
    connected *now*: it is counted again after every completed unit, so workers that join
    during the run (batch jobs still queued when the driver connected) get units at the next
    completion, and workers that leave shrink it.
    """

    def __init__(self, address: str, *, window: int | None = None, timeout: float = 30.0):
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            raise RuntimeError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from exc
        try:
            self._client = Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise RuntimeError(f"cannot connect to the Dask scheduler at {address}: {exc}") from exc
        nthreads = self._client.nthreads()
        self.workers = max(1, sum(nthreads.values()))
        self._fixed_window = int(window) if window else None
        self.window = self._fixed_window or 2 * self.workers
        self.address = address
        self.description = f"Dask scheduler {address}, {len(nthreads)} workers / {self.workers} threads"
        self._live: dict[str, Any] = {}

    def refresh_window(self) -> int:
        """The units to keep in flight now: the fixed ``window``, else two per worker thread
        connected at this moment (one scheduler call; the last count if it does not answer)."""
        if self._fixed_window is None:
            try:
                threads = sum(self._client.nthreads().values())
            except Exception:  # noqa: BLE001 - as_completed reports a scheduler that is gone
                threads = self.workers
            self.workers = max(1, threads)
            self.window = 2 * self.workers
        return self.window

    def imap_unordered(self, fn, tasks):
        from distributed import as_completed

        it = iter(tasks)
        keys: dict[str, Any] = {}
        ac = None

        def submit_one():
            try:
                key, args = next(it)
            except StopIteration:
                return None
            fut = self._client.submit(fn, *args, pure=False)
            keys[fut.key] = key
            self._live[fut.key] = fut
            if ac is not None:
                ac.add(fut)
            return fut

        first = []
        for _ in range(self.window):
            fut = submit_one()
            if fut is None:
                break
            first.append(fut)
        if not first:
            return
        ac = as_completed(first, loop=self._client.loop, with_results=False)  # our client, not a default one
        for fut in ac:
            key = keys.pop(fut.key)
            self._live.pop(fut.key, None)
            if fut.status == "error":
                exc, result = fut.exception(), None
            else:
                exc, result = None, fut.result()
            fut.release()
            target = self.refresh_window()  # workers that joined since the last unit get work now
            while len(keys) < target and submit_one() is not None:
                pass
            yield key, result, exc

    def close(self, cancel: bool = False) -> None:
        if self._client is not None:
            if cancel:
                try:
                    if self._live:
                        self._client.cancel(list(self._live.values()))
                except Exception:  # noqa: BLE001 - best effort on the way out
                    pass
            self._client.close()
            self._client = None


class SchedulerFileError(ValueError):
    """A Dask scheduler file that is missing, unreadable or not a scheduler file (bad input)."""


def read_scheduler_file(path, *, timeout: float = 30.0) -> str:
    """The scheduler address in the Dask scheduler file ``path`` (JSON with an ``address``,
    as ``dask scheduler --scheduler-file``, ``dask-mpi --scheduler-file``,
    ``Scheduler(scheduler_file=...)`` and ``cluster/slurm_cluster.py`` write it).

    A batch driver may start before the scheduler has written its file, so a missing file is
    waited for up to ``timeout`` seconds (and a file still being written is read again).
    Every failure is a :class:`SchedulerFileError` naming the file.
    """
    import json
    import time

    path = os.fspath(path)
    deadline = time.monotonic() + timeout
    while True:
        problem = None
        try:
            with open(path, encoding="utf-8") as fh:
                text = fh.read()
        except FileNotFoundError:
            problem = (f"--scheduler-file {path}: no such file (waited {timeout:g} s, --connect-timeout): start "
                       "the Dask scheduler with --scheduler-file at this path first, or check the path")
        except IsADirectoryError:
            raise SchedulerFileError(f"--scheduler-file {path}: is a folder, not a Dask scheduler file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise SchedulerFileError(f"--scheduler-file {path}: cannot read it ({exc})") from None
        else:
            try:
                info = json.loads(text)
            except json.JSONDecodeError as exc:
                problem = (f"--scheduler-file {path}: not a Dask scheduler file (not JSON: {exc}); it is "
                           "the JSON file the scheduler writes, e.g. `dask scheduler --scheduler-file PATH`")
            else:
                address = info.get("address") if isinstance(info, dict) else None
                if isinstance(address, str) and address:
                    return address
                problem = (f"--scheduler-file {path}: not a Dask scheduler file (no \"address\" in its JSON); "
                           "it is the JSON file the scheduler writes, e.g. `dask scheduler --scheduler-file PATH`")
        if time.monotonic() >= deadline:
            raise SchedulerFileError(problem)
        time.sleep(0.1)  # not there yet, or still being written


class SchedulerFileExecutor(DaskExecutor):
    """:class:`DaskExecutor` on the scheduler that a scheduler file names, the way dask-jobqueue
    and dask-mpi hand a cluster to its driver. It does what ``distributed.Client(scheduler_file=
    PATH)`` does — read the file's ``address`` and connect — but with the wait for the file
    bounded (``Client(scheduler_file=...)`` waits for a missing file forever, timeout or not, and fails with a
    bare AssertionError on a JSON file without an address; distributed 2026.11) and every error naming the file. ``timeout`` bounds
    the wait for the file, the connection and, when the scheduler has no worker yet, the wait
    for the first one.

    As for :class:`DaskExecutor`, the window (units in flight) is two per worker thread
    connected, counted again after every completed unit, so workers that join later (queued
    jobs) get units too; ``cluster/slurm_cluster.py`` writes the file once its workers are up
    all the same, so that the first units are spread over all of them.
    """

    def __init__(self, path, *, window: int | None = None, timeout: float = 30.0):
        import time

        t0 = time.monotonic()
        path = os.fspath(path)
        address = read_scheduler_file(path, timeout=timeout)  # named errors, before any Client
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            raise RuntimeError("--scheduler-file needs dask.distributed: pip install 'dask[distributed]'") from exc
        left = max(timeout - (time.monotonic() - t0), 1.0)
        try:
            self._client = Client(address, timeout=left, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise RuntimeError(f"--scheduler-file {path}: cannot connect to the Dask scheduler at {address} "
                               f"that it names ({exc}); is that scheduler still running? (a killed "
                               "scheduler leaves its file behind)") from exc
        nthreads = self._client.nthreads()
        if not nthreads:  # the window is sized on the workers there now: wait for the first ones
            try:
                self._client.wait_for_workers(1, timeout=max(timeout - (time.monotonic() - t0), 1.0))
            except TimeoutError:
                self._client.close()
                raise RuntimeError(f"--scheduler-file {path}: the Dask scheduler at {address} has no workers "
                                   f"(waited {timeout:g} s, --connect-timeout): start them, or write the "
                                   "scheduler file once they are up (cluster/slurm_cluster.py does)") from None
            nthreads = self._client.nthreads()
        self.workers = max(1, sum(nthreads.values()))
        self._fixed_window = int(window) if window else None
        self.window = self._fixed_window or 2 * self.workers
        self.address = address
        self.scheduler_file = path
        self.description = (f"Dask scheduler {address} (from {path}), {len(nthreads)} workers / "
                            f"{self.workers} threads")
        self._live = {}


def make_executor(*, workers: int | None = None, scheduler: str | None = None, serial: bool = False,
                  timeout: float = 30.0, scheduler_file=None):
    """The executor the CLI flags ask for: ``--scheduler-file`` or ``--scheduler`` > ``--workers``
    (pool; 0 = serial)."""
    if scheduler_file:
        return SchedulerFileExecutor(scheduler_file, timeout=timeout)
    if scheduler:
        return DaskExecutor(scheduler, timeout=timeout)
    if serial or workers == 0:
        return SerialExecutor()
    return PoolExecutor(workers)
