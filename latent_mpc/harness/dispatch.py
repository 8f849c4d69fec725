"""Where work runs: this process, a pool of local processes, or a Ray cluster, behind one call.

A :class:`Job` is a picklable function call with a unique key. :func:`run_jobs` streams results back
as jobs finish; a worker process that dies has its unfinished jobs run again (at most ``retries``
times, then a :class:`JobError` naming them); an exception raised by a job itself is not retried
(trials and trainings are deterministic) and propagates. With a :class:`JobStore` each finished
job's result is written atomically the moment it arrives, so an interrupted run resumes with only
the missing jobs. libsumo holds one simulation per process, so every backend runs a job in a process
of its own (Ray: one task per job in a Ray worker process, ``num_cpus`` = the job's CPUs).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing as mp
import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from latent_mpc.atomic import replacing

log = logging.getLogger(__name__)
#: Environment variables that travel to Ray workers (fault injection in the tests, thread caps).
FORWARD_ENV_PREFIXES = ("LATENT_MPC_", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


class JobError(RuntimeError):
    """Jobs that could not be finished (their workers kept dying); the message names them."""


@dataclass(frozen=True)
class Job:
    """One unit of work: ``fn(*args)`` in a process of its own; ``cpus`` it occupies, ``size`` for progress."""

    key: str
    fn: Callable
    args: tuple
    cpus: int = 1
    size: int = 1


class JobStore:
    """Finished job results in ``root/<key>.pkl`` (atomic writes), read back by a resumed run."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def _path(self, key: str) -> Path:
        return self.root / f"{key}.pkl"

    def has(self, key: str) -> bool:
        return self._path(key).exists()

    def load(self, key: str) -> Any:
        with open(self._path(key), "rb") as f:
            return pickle.load(f)

    def save(self, key: str, value: Any) -> None:
        with replacing(self._path(key)) as tmp, open(tmp, "wb") as f:
            pickle.dump(value, f)


def run_jobs(jobs: list[Job], backend: str = "local", workers: int = 1, ray_address: str = "", retries: int = 3,
             store: JobStore | None = None, on_result: Callable[[Job, Any], None] | None = None) -> dict[str, Any]:
    """Run ``jobs`` (results by key); those already in ``store`` are read back instead of run."""
    results: dict[str, Any] = {}
    todo = []
    for job in jobs:
        if store is not None and store.has(job.key):
            results[job.key] = store.load(job.key)
            if on_result:
                on_result(job, results[job.key])
        else:
            todo.append(job)
    if store is not None and results:
        log.info(f"[jobs] {len(results)} finished job(s) read back from {store.root}; {len(todo)} to run")

    def finished(job: Job, value: Any) -> None:
        results[job.key] = value
        if store is not None:
            store.save(job.key, value)
        if on_result:
            on_result(job, value)

    if not todo:
        return results
    if backend == "ray":
        _run_ray(todo, workers, ray_address, retries, finished)
    elif backend == "local":
        if workers == 1 and all(j.cpus == 1 for j in todo):
            for job in todo:
                finished(job, job.fn(*job.args))
        else:
            _run_pool(todo, workers, retries, finished)
    else:
        raise ValueError(f"unknown backend {backend!r}; choose 'local' or 'ray'")
    return results


def _run_pool(jobs: list[Job], workers: int, retries: int, finished) -> None:
    """A local process pool; a broken pool is replaced and its unfinished jobs run again."""
    pending = {j.key: j for j in jobs}
    slots = max(1, workers // max(j.cpus for j in jobs))
    restarts = 0
    while pending:
        with cf.ProcessPoolExecutor(slots, mp_context=mp.get_context("spawn"), initializer=_exit_with_parent,
                                    initargs=(os.getpid(),)) as pool:
            try:
                futs = {pool.submit(j.fn, *j.args): j for j in pending.values()}
                for fut in cf.as_completed(futs):
                    job = futs[fut]
                    finished(job, fut.result())
                    pending.pop(job.key)
            except cf.process.BrokenProcessPool as exc:
                restarts += 1
                if restarts > retries:
                    raise JobError(f"worker processes kept dying ({restarts} times); unfinished: "
                                   f"{', '.join(sorted(pending))}") from exc
                log.warning(f"[jobs] a worker process died ({exc}); {len(pending)} unfinished job(s) run again in "
                            f"a new pool, retry {restarts} of {retries} ({len(jobs) - len(pending)} finished job(s) "
                            "kept)")
            except BaseException:
                _abandon(pool)
                raise


def pool_processes(pool: cf.ProcessPoolExecutor) -> list:
    """The worker processes of a running pool. No public API lists them; CPython (3.8 to 3.13 at least)
    keeps ``_processes`` (pid -> Process), read here alone and checked by
    ``test_the_pool_still_lists_its_worker_processes``, which fails loudly if a Python release changes it."""
    procs = getattr(pool, "_processes", None)
    if procs is None:
        log.warning("[jobs] this Python's ProcessPoolExecutor keeps no _processes: running workers are left to "
                    "finish their job")
        return []
    return list(procs.values())


def _abandon(pool: cf.ProcessPoolExecutor) -> None:
    """Stop a pool now: leaving its ``with`` block waits for every submitted job, so a SIGTERM (SystemExit), a
    Ctrl-C or a job's own error would otherwise return only once the whole queue had run (measured: a SIGTERMed
    100-trial noise level kept its two workers busy for minutes). Queued jobs are cancelled and running ones
    killed; they are unfinished, and a ``JobStore`` keeps every finished one."""
    workers = pool_processes(pool)  # shutdown drops the pool's record of them
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in workers:
        proc.terminate()


def _exit_with_parent(parent: int, every_s: float = 0.5) -> None:
    """A pool worker's initializer: a daemon thread ends the worker once its parent is gone. A spawned
    worker holds both ends of the pool's call queue, so a SIGKILLed parent leaves it waiting forever
    (measured: two orphans of a killed compare, ~570 MB each, alive two hours later)."""
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every_s)
        os._exit(70)  # EX_SOFTWARE: nothing of the worker's is worth saving without the parent

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _ray():
    try:
        import ray
    except ImportError as exc:
        raise JobError("--backend ray needs Ray: pip install -e '.[ray]' (or use --backend local)") from exc
    return ray


@contextlib.contextmanager
def session(backend: str, workers: int, address: str):
    """Keep one Ray connection (a local instance of ``workers`` CPUs, or the cluster at ``address``)
    open across several :func:`run_jobs` calls; a no-op for the local backend or inside a session."""
    if backend != "ray":
        yield
        return
    ray = _ray()
    started = not ray.is_initialized()
    if started:
        env = {k: v for k, v in os.environ.items() if k.startswith(FORWARD_ENV_PREFIXES)}
        kw: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING,
                              "runtime_env": {"env_vars": env} if env else None}
        if address:
            ray.init(address=address, **kw)
        else:
            ray.init(num_cpus=workers, **kw)
    try:
        yield
    finally:
        if started:
            ray.shutdown()


def _run_ray(jobs: list[Job], workers: int, address: str, retries: int, finished) -> None:
    """Ray tasks, one per job; Ray reruns a task whose worker died (max_retries), then JobError."""
    ray = _ray()
    with session("ray", workers, address):
        cpus = ray.cluster_resources().get("CPU", 0)
        need = max(j.cpus for j in jobs)
        if need > cpus:
            raise JobError(f"a job needs {need} CPUs but the Ray cluster has {cpus:g} (raise --workers, or join a "
                           "larger cluster with --ray-address)")
        remote = {}
        refs = {}
        for job in jobs:
            if job.fn not in remote:
                remote[job.fn] = ray.remote(job.fn)
            opts = {"num_cpus": job.cpus, "max_retries": retries}
            refs[remote[job.fn].options(**opts).remote(*job.args)] = job
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                job = refs.pop(ref)
                try:
                    value = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:  # the job itself raised: not retried
                    raise exc.as_instanceof_cause() from None
                except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                        ray.exceptions.RaySystemError) as exc:
                    raise JobError(f"job {job.key} failed after {retries} retries of its worker ({exc}); "
                                   f"unfinished: {', '.join(sorted([job.key] + [j.key for j in refs.values()]))}") \
                        from exc
                finished(job, value)
