"""Where many trials run: local worker processes, or a Dask distributed cluster.

:class:`TrialPool` is the one executor seam of everything that runs many trials (a
batch, an ablation, the console's Evaluate and Auto-tune, ``boxfish tune``). It keeps
its workers between calls of :meth:`TrialPool.run` (a search runs one generation after
another on the same workers) and gives results back as they finish, in task order at
the end.

- **Local** (the default): a process pool of ``workers`` processes (one trial per
  task). Workers ignore SIGINT (Ctrl-C reaches the command, which stops cleanly
  between generations) and may run at a lower priority (``nice``).
- **Dask** (``scheduler="tcp://HOST:PORT"`` or ``scheduler_file=``): an existing
  cluster whose workers have boxfish installed. Trials go in chunks of a few (one task
  per trial would spend more time scheduling than simulating); a worker lost mid-batch
  has its chunks re-run by the scheduler elsewhere. A trial's result depends only on
  its task (configuration and seed), so the same tasks give the same results on either.

Connecting fails within ``connect_timeout_s`` with a :class:`PoolError` naming the
address when nothing answers there, or when the cluster has no worker.
"""

from __future__ import annotations

import math
import os
import signal
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from trials.results import TrialResult

__all__ = ["PoolError", "TrialPool", "run_chunk"]

Progress = Callable[[int, int, TrialResult], None]


class PoolError(RuntimeError):
    """The cluster cannot be reached or used (one line, naming the address)."""


class Cancelled(Exception):
    """:meth:`TrialPool.run` was cancelled (results of finished tasks are lost)."""


def max_workers() -> int:
    """The most local worker processes a pool starts (4 per CPU)."""
    return 4 * (os.cpu_count() or 1)


def run_chunk(tasks: Sequence[Any]) -> list[TrialResult]:
    """Run a few tasks, in order (module level: it crosses to worker processes)."""
    from trials.batch import run_task

    return [run_task(t) for t in tasks]


def _init_worker(nice: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if nice > 0:
        try:
            os.nice(nice)
        except OSError:
            pass


class TrialPool:
    """Runs trial tasks on local processes or a Dask cluster (module docstring).

    Args:
        workers: local worker processes (default one per CPU); 1 or less runs the
            trials in the calling process, in order. Ignored with a cluster.
        scheduler: a Dask scheduler's address (``tcp://HOST:PORT``).
        scheduler_file: a Dask scheduler file (as ``dask scheduler --scheduler-file``
            writes); instead of ``scheduler``.
        nice: niceness of local worker processes (0 = as the caller).
        chunk: trials per Dask task (default: a few per worker and batch).
        connect_timeout_s: how long to wait for the scheduler and for a first worker.

    Raises:
        PoolError: the scheduler does not answer, or has no worker.
    """

    def __init__(
        self,
        workers: int | None = None,
        *,
        scheduler: str | None = None,
        scheduler_file: str | os.PathLike[str] | None = None,
        nice: int = 0,
        chunk: int | None = None,
        connect_timeout_s: float = 5.0,
    ) -> None:
        self.workers = (os.cpu_count() or 1) if workers is None else workers
        if self.workers > max_workers():
            raise PoolError(
                f"--workers {self.workers} is more than this machine can run "
                f"(at most {max_workers()}: 4 per CPU; a cluster takes --scheduler)"
            )
        self.nice = nice
        self.chunk = chunk
        self._pool: ProcessPoolExecutor | None = None
        self._client: Any = None
        self.address = scheduler or (str(scheduler_file) if scheduler_file else None)
        if scheduler and scheduler_file:
            raise PoolError("give --scheduler or --scheduler-file, not both")
        if self.address is not None:
            self._client = _connect(scheduler, scheduler_file, connect_timeout_s)

    # ---------------------------------------------------------------- what it is
    @property
    def distributed(self) -> bool:
        return self._client is not None

    def describe(self) -> str:
        """``2 local processes`` or ``Dask tcp://…: 4 workers``."""
        if self._client is not None:
            n = len(self._client.scheduler_info().get("workers", {}))
            return f"Dask {self.address}: {n} worker{'s' if n != 1 else ''}"
        if self.workers <= 1:
            return "this process"
        return f"{self.workers} local processes"

    def worker_count(self) -> int:
        if self._client is not None:
            return max(1, len(self._client.scheduler_info().get("workers", {})))
        return max(1, self.workers)

    # ---------------------------------------------------------------- running
    def run(
        self,
        tasks: Sequence[Any],
        progress: Progress | None = None,
        cancel: threading.Event | None = None,
    ) -> list[TrialResult]:
        """Run every task; the results in task order.

        Args:
            tasks: :class:`trials.batch.TrialTask` (anything :func:`run_chunk` runs).
            progress: called after each finished trial with ``(done, total, result)``,
                in the calling thread.
            cancel: when set, stop waiting, drop what is queued and raise
                :class:`Cancelled`.
        """
        n = len(tasks)
        results: list[TrialResult | None] = [None] * n
        done = 0

        def finished(i: int, r: TrialResult) -> None:
            nonlocal done
            results[i] = r
            done += 1
            if progress is not None:
                progress(done, n, r)

        if n == 0:
            return []
        if self._client is not None:
            self._run_dask(tasks, finished, cancel)
        elif self.workers <= 1 or n <= 1:
            for i, chunk in enumerate(tasks):
                if cancel is not None and cancel.is_set():
                    raise Cancelled
                finished(i, run_chunk([chunk])[0])
        else:
            self._run_local(tasks, finished, cancel)
        return [r for r in results if r is not None]

    def _local(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, initializer=_init_worker, initargs=(self.nice,)
            )
        return self._pool

    def _run_local(
        self,
        tasks: Sequence[Any],
        finished: Callable[[int, TrialResult], None],
        cancel: threading.Event | None,
    ) -> None:
        pool = self._local()
        pending: dict[Future[list[TrialResult]], int] = {
            pool.submit(run_chunk, [t]): i for i, t in enumerate(tasks)
        }
        try:
            while pending:
                ready, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                if cancel is not None and cancel.is_set():
                    raise Cancelled
                for fut in ready:
                    finished(pending.pop(fut), fut.result()[0])
        except BrokenProcessPool as e:
            # a worker died (killed, out of memory): this pool is done for; the next
            # run gets a fresh one
            self._pool = None
            raise PoolError(f"a local worker process died: {e}") from None
        finally:
            for fut in pending:
                fut.cancel()

    def _chunk_size(self, n: int) -> int:
        if self.chunk is not None:
            return max(1, self.chunk)
        # about four tasks per worker, at most 8 trials each: results come back often
        # enough for the progress bar and a lost worker costs little
        return max(1, min(8, math.ceil(n / (4 * self.worker_count()))))

    def _run_dask(
        self,
        tasks: Sequence[Any],
        finished: Callable[[int, TrialResult], None],
        cancel: threading.Event | None,
    ) -> None:
        from distributed import as_completed

        size = self._chunk_size(len(tasks))
        starts = list(range(0, len(tasks), size))
        futures = self._client.map(
            run_chunk, [list(tasks[s : s + size]) for s in starts], pure=False
        )
        where = {f.key: s for f, s in zip(futures, starts, strict=True)}
        try:
            for fut in as_completed(futures, loop=self._client.loop):
                if cancel is not None and cancel.is_set():
                    raise Cancelled
                for k, r in enumerate(fut.result()):
                    finished(where[fut.key] + k, r)
        finally:
            self._client.cancel([f for f in futures if not f.done()])

    # ---------------------------------------------------------------- closing
    def close(self, *, wait: bool = True) -> None:
        """Stop the local workers (``wait=False``: without waiting for the trials they
        run; they are terminated); disconnect from the cluster (which keeps running)."""
        if self._pool is not None:
            pool, self._pool = self._pool, None
            if not wait:
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.terminate()
            pool.shutdown(wait=wait, cancel_futures=True)
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> TrialPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _check_scheduler_file(path: str | os.PathLike[str]) -> None:
    """A scheduler file is what ``dask scheduler --scheduler-file`` writes: a UTF-8 JSON
    object with an ``address``. Anything else is one line naming the file (Dask itself
    would wait for its timeout and raise)."""
    import json

    if not os.path.isfile(path):
        raise PoolError(f"scheduler file not found: {path}")
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except UnicodeDecodeError:
        raise PoolError(f"{path}: not a scheduler file (not UTF-8 text)") from None
    except json.JSONDecodeError as e:
        raise PoolError(f"{path}:{e.lineno}: not a scheduler file (not JSON: {e.msg})") from None
    except OSError as e:
        raise PoolError(f"cannot read scheduler file {path}: {e.strerror or e}") from None
    if not isinstance(data, dict) or not isinstance(data.get("address"), str):
        raise PoolError(f"{path}: not a scheduler file (no 'address')")


def _connect(
    scheduler: str | None, scheduler_file: str | os.PathLike[str] | None, timeout_s: float
) -> Any:
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - a dependency of the project
        raise PoolError("Dask distributed is not installed (pip install distributed)") from None
    where = scheduler or f"the scheduler file {scheduler_file}"
    if scheduler_file is not None:
        _check_scheduler_file(scheduler_file)
    try:
        if scheduler is not None:
            client = Client(scheduler, timeout=timeout_s, set_as_default=False)
        else:
            client = Client(
                scheduler_file=str(scheduler_file),
                timeout=timeout_s,
                set_as_default=False,
            )
    except (OSError, TimeoutError, ValueError) as e:
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise PoolError(
            f"no Dask scheduler answers at {where} within {timeout_s:g} s ({first})"
        ) from None
    try:
        client.wait_for_workers(1, timeout=timeout_s)
    except (TimeoutError, OSError):
        client.close()
        raise PoolError(
            f"the Dask scheduler at {where} has no worker (waited {timeout_s:g} s)"
        ) from None
    return client
