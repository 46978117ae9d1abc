"""Trials on a real Dask cluster (:mod:`trials.executor`): a scheduler and workers
started as processes, the same results as local processes (a batch, a tiny tuning
run), a worker lost mid-batch, and the refusals of a scheduler that is not there."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import pytest

from console import cli
from core.config import Config
from trials.batch import TrialTask, run_batch
from trials.executor import PoolError, TrialPool
from trials.results import TrialResult
from trials.space import load_space
from trials.tune import Search, TuneSettings

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
BIN = ROOT / ".venv" / "bin"
DASK = str(BIN / "dask") if (BIN / "dask").exists() else str(Path(sys.executable).parent / "dask")
GUARD_S = 90.0
"""Hang guard of every wait here [s]: each returns as soon as its state is reached;
only a cluster that never gets there (broken, or hung) runs into it."""
TIME_LIMIT_S = 25.0
SEED = 100_000

T = TypeVar("T")


def wait_until(pred: Callable[[], T], what: str, seen: Callable[[], object]) -> T:
    """Poll ``pred`` until it is truthy (within the hang guard) and return it."""
    deadline = time.monotonic() + GUARD_S
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"waited {GUARD_S:g} s (hang guard) for {what}; saw {seen()}")
        time.sleep(0.05)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def session_members(sid: int) -> list[str]:
    """The live (not zombie) processes of session ``sid``: ``pid state command``."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        state, session = fields[0], int(fields[3])
        if session == sid and state != "Z":
            out.append(f"{entry} {state} {cmd.strip()[:120]}")
    return out


def session_of(pid: int) -> int | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat[stat.rindex(")") + 2 :].split()[3])


class Cluster:
    """A Dask scheduler and worker processes, each in a session of its own, so that a
    worker process and the processes its nanny starts go (and are checked gone)
    together."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.file = root / "scheduler.json"
        self.procs: list[subprocess.Popen[bytes]] = []
        self.logs: list[Path] = []
        self._client: Any = None
        self.scheduler = self._start(
            "scheduler",
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(self.file)],
        )  # fmt: skip
        wait_until(
            lambda: self.file.is_file() and self.file.stat().st_size > 0,
            f"the scheduler to write {self.file}",
            self.tail,
        )

    def _start(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        log = self.root / f"{name}-{len(self.procs)}.log"
        with log.open("wb") as fh:
            proc = subprocess.Popen(
                argv, cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True
            )
        self.procs.append(proc)
        self.logs.append(log)
        return proc

    def add_worker(self, nworkers: int) -> subprocess.Popen[bytes]:
        scratch = self.root / f"scratch-{len(self.procs)}"
        return self._start(
            "worker",
            [DASK, "worker", "--scheduler-file", str(self.file), "--nworkers", str(nworkers),
             "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard",
             "--local-directory", str(scratch), "--death-timeout", "60"],
        )  # fmt: skip

    @property
    def client(self) -> Any:
        if self._client is None:
            from distributed import Client

            self._client = Client(
                scheduler_file=str(self.file), timeout=GUARD_S, set_as_default=False
            )
        return self._client

    def workers(self) -> int:
        return len(self.client.scheduler_info()["workers"])

    def wait_workers(self, n: int) -> None:
        """Until the scheduler reports exactly ``n`` workers."""
        wait_until(lambda: self.workers() == n, f"the scheduler to report {n} workers",
                   lambda: f"{self.workers()} workers; {self.tail()}")  # fmt: skip

    def holding(self) -> dict[int, int]:
        """For each worker process started here (by pid): how many keys its workers
        hold in memory or are running."""
        running, stored = self.client.processing(), self.client.has_what()
        out = {p.pid: 0 for p in self.procs[1:]}
        for addr, pid in self.client.run(os.getpid).items():
            sid = session_of(int(pid))
            if sid in out:
                out[sid] += len(running.get(addr, ())) + len(stored.get(addr, ()))
        return out

    def tail(self) -> str:
        parts = []
        for proc, log in zip(self.procs, self.logs):
            text = log.read_text(errors="replace") if log.exists() else ""
            parts.append(f"[{log.name}: exit {proc.poll()}] {text[-600:]!r}")
        return " ".join(parts)

    def kill(self, proc: subprocess.Popen[bytes]) -> None:
        """SIGKILL a process's whole session, at once, and reap it."""
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=GUARD_S)
        wait_until(lambda: not session_members(proc.pid), f"session {proc.pid} to be gone",
                   lambda: session_members(proc.pid))  # fmt: skip

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        for proc in reversed(self.procs):  # workers first, the scheduler last
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for proc in reversed(self.procs):
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass
            # whatever is left of the session (a nanny's worker that outlived it)
            if proc.poll() is None or session_members(proc.pid):
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait(timeout=GUARD_S)
        left = {p.pid: session_members(p.pid) for p in self.procs}
        deadline = time.monotonic() + GUARD_S
        while any(left.values()) and time.monotonic() < deadline:
            time.sleep(0.05)
            left = {p.pid: session_members(p.pid) for p in self.procs}
        assert not any(left.values()), f"left running after the cluster's end: {left}"
        assert all(p.returncode is not None for p in self.procs)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """A scheduler and one `dask worker --nworkers 2` (two worker processes)."""
    c = Cluster(tmp_path_factory.mktemp("dask"))
    try:
        c.add_worker(2)
        c.wait_workers(2)
        yield c
    finally:
        c.close()


@pytest.fixture
def two_workers(tmp_path: Path) -> Iterator[Cluster]:
    """A scheduler and two separate `dask worker --nworkers 1` processes."""
    c = Cluster(tmp_path)
    try:
        c.add_worker(1)
        c.add_worker(1)
        c.wait_workers(2)
        yield c
    finally:
        c.close()


# ------------------------------------------------------------------ the same results


def test_a_batch_on_the_cluster_is_the_local_batch_trial_for_trial(cluster: Cluster) -> None:
    local = run_batch(Config(), 20, seed=SEED, workers=2, time_limit_s=TIME_LIMIT_S)
    progress: list[tuple[int, int, TrialResult]] = []
    with TrialPool(scheduler_file=cluster.file) as pool:
        assert pool.distributed and pool.worker_count() == 2
        assert pool.describe() == f"Dask {cluster.file}: 2 workers"
        remote = run_batch(
            Config(), 20, seed=SEED, pool=pool, time_limit_s=TIME_LIMIT_S,
            progress=lambda d, n, r: progress.append((d, n, r)),
        )  # fmt: skip
    assert [r.seed for r in remote.results] == list(range(SEED, SEED + 20))
    assert remote.results == local.results
    assert remote.success_rate == local.success_rate
    assert [(d, n) for d, n, _ in progress] == [(i, 20) for i in range(1, 21)]
    by_seed = {r.seed: r for _, _, r in progress}
    assert sorted(by_seed) == list(range(SEED, SEED + 20))
    assert [by_seed[r.seed] for r in local.results] == list(local.results)
    assert cluster.workers() == 2  # the cluster keeps running after the pool is closed


def test_a_tiny_tuning_run_on_the_cluster_is_the_local_one(
    cluster: Cluster, tmp_path: Path
) -> None:
    path = tmp_path / "space.toml"
    path.write_text(
        '[tune]\n"control.heading_gain" = [1.0, 2.5]\n"control.contact_gain" = [0.5, 2.0]\n',
        encoding="utf-8",
    )
    config = Config()
    space = load_space(path, config)
    settings = TuneSettings(budget=2, per_candidate=2, seed=100_006, holdout=2,
                            time_limit_s=TIME_LIMIT_S)  # fmt: skip

    def tune(pool: TrialPool, study: Path) -> tuple[list[Any], Any]:
        search = Search(config, space, settings, study)
        search.run(pool)
        got = [(c.number, c.values, c.successes, c.trials, c.score, c.median_time_s, c.baseline)
               for c in search.candidates()]  # fmt: skip
        return got, search.validate(pool)

    with TrialPool(2) as pool:
        local, local_h = tune(pool, tmp_path / "local")
    with TrialPool(scheduler_file=cluster.file) as pool:
        remote, remote_h = tune(pool, tmp_path / "remote")
    assert len(local) == 3 and local[0][-1] is True
    assert remote == local
    assert remote_h == local_h


# ------------------------------------------------------------------ a worker lost


def test_a_worker_lost_mid_batch_has_its_trials_run_elsewhere(two_workers: Cluster) -> None:
    c = two_workers
    n = 12
    tasks = [TrialTask(Config(), SEED + i, TIME_LIMIT_S) for i in range(n)]
    local = list(run_batch(Config(), n, seed=SEED, workers=2, time_limit_s=TIME_LIMIT_S).results)
    first, killed = threading.Event(), threading.Event()
    got: dict[str, Any] = {}
    seen: list[int] = []

    def progress(done: int, total: int, _r: TrialResult) -> None:
        seen.append(done)
        if done == 1:
            first.set()
            # hold the batch here until the worker is gone: whatever the lost worker
            # finished and this side has not fetched yet is lost with it
            assert killed.wait(GUARD_S), "the worker was not killed"

    def run() -> None:
        try:
            with TrialPool(scheduler_file=c.file, chunk=1) as pool:
                got["results"] = pool.run(tasks, progress)
        except BaseException as e:  # reported by the test's thread
            got["error"] = e

    thread = threading.Thread(target=run, name="batch", daemon=True)
    thread.start()
    try:
        assert first.wait(GUARD_S), f"no trial finished on the cluster; {c.tail()}"
        assert "error" not in got, got.get("error")
        # the worker process with the most of the batch (running it, or finished and
        # not fetched yet)
        holding = c.holding()
        victim = max(c.procs[1:], key=lambda p: holding[p.pid])
        assert holding[victim.pid] >= 1, f"no worker holds any of the batch: {holding}"
        c.kill(victim)
        assert victim.returncode == -signal.SIGKILL
        c.wait_workers(1)
    finally:
        killed.set()
    thread.join(GUARD_S)
    assert not thread.is_alive(), f"the batch never finished; {c.tail()}"
    if "error" in got:
        raise got["error"]
    assert seen == list(range(1, n + 1))
    assert got["results"] == local
    assert c.workers() == 1


# ------------------------------------------------------------------ no scheduler there


def test_a_scheduler_that_does_not_answer_is_refused_naming_the_address() -> None:
    address = f"tcp://127.0.0.1:{free_port()}"
    with pytest.raises(PoolError) as e:
        TrialPool(scheduler=address, connect_timeout_s=2)
    assert address in str(e.value) and "\n" not in str(e.value)


def test_a_missing_scheduler_file_and_both_addresses_are_refused(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.json"
    with pytest.raises(PoolError, match="scheduler file not found") as e:
        TrialPool(scheduler_file=missing)
    assert str(missing) in str(e.value)
    with pytest.raises(PoolError, match="not both"):
        TrialPool(scheduler="tcp://127.0.0.1:1", scheduler_file=missing)


def test_a_scheduler_without_workers_is_refused(tmp_path: Path) -> None:
    c = Cluster(tmp_path)
    try:
        assert c.workers() == 0
        with pytest.raises(PoolError, match="has no worker") as e:
            TrialPool(scheduler_file=c.file, connect_timeout_s=2)
        assert str(c.file) in str(e.value)
    finally:
        c.close()


def test_boxfish_batch_with_no_scheduler_there_exits_2_in_one_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    address = f"tcp://127.0.0.1:{free_port()}"
    assert cli.main(["batch", "--trials", "2", "--scheduler", address]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("boxfish: cluster: ") and address in lines[0]
    assert captured.out == ""


def test_more_local_workers_than_the_machine_can_run_are_refused() -> None:
    from trials.executor import max_workers

    with pytest.raises(PoolError, match="more than this machine can run"):
        TrialPool(max_workers() + 1)


def test_a_worker_process_that_dies_is_one_error_and_the_next_run_gets_a_fresh_pool() -> None:
    """A killed local worker breaks its process pool: the run says so in one line
    (PoolError), and the same TrialPool runs the next batch on new workers."""
    config = Config()
    tasks = [TrialTask(config, SEED + i, TIME_LIMIT_S) for i in range(6)]
    with TrialPool(2) as pool:
        killed = threading.Event()

        def kill_one(done: int, _n: int, _r: TrialResult) -> None:
            if not killed.is_set():
                procs = list(pool._pool._processes.values())  # noqa: SLF001
                os.kill(procs[0].pid, signal.SIGKILL)
                killed.set()

        with pytest.raises(PoolError, match="worker process died"):
            pool.run(tasks, kill_one)
        again = pool.run(tasks[:2])
    assert [r.seed for r in again] == [SEED, SEED + 1]


def test_the_consoles_evaluate_and_auto_tune_run_on_the_cluster(
    cluster: Cluster, tmp_path: Path
) -> None:
    """`boxfish console --scheduler`: the console's one pool is the cluster, for
    Evaluate (the same figures as the local batch) and Auto-tune alike."""
    import dataclasses

    from console.app import Console

    config = Config.default()
    config = config.replace(console=dataclasses.replace(config.console, port=free_port()))
    pool = TrialPool(scheduler_file=cluster.file)
    console = Console(config, pool=pool)
    try:
        wb = console.workbench
        wb.evaluate_time_limit_s = TIME_LIMIT_S
        wb.autotuner.runs_dir = tmp_path / "runs"
        operator = 1  # the loopback console trusts every client id
        assert wb.evaluate(operator, 3, seed=SEED)
        status = wb.evaluator.wait(GUARD_S)
        assert status.error is None and not status.running, status
        local = run_batch(config, 3, seed=SEED, workers=1, time_limit_s=TIME_LIMIT_S)
        assert status.comparison is not None
        assert status.comparison.current.success_rate == local.success_rate
        assert wb.autotune.start(operator, "control", 1, 2)
        tuned = wb.autotuner.wait(GUARD_S)
        assert tuned.error is None and tuned.best is not None, tuned
        assert wb.autotuner._pool is pool  # noqa: SLF001 (the cluster, not local workers)
    finally:
        console.close()
    assert pool._client is None  # noqa: SLF001 (the console closed its cluster connection)
