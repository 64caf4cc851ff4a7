"""Running independent jobs in parallel: the one executor behind ``data generate`` and ``bench tables``.

An executor takes a picklable top-level ``function`` and a list of ``jobs`` (one argument each)
and yields ``function(job)`` for every job, **in the order they finish**. The jobs must not
depend on each other or on the order they run in; each writes its own result file (a data shard,
a trained model, an evaluation) atomically, so a run killed part-way resumes at the missing files
with either backend. A job that needs another's result is a *follow-up*: ``follow_up(result)``
(called in this process as each result arrives) returns the jobs that result makes possible, and
they join the same pool ahead of every job not yet started, so a worker is never left idle
waiting for the last of the first jobs and what a finished job began is completed first
(``bench tables`` evaluates each model as soon as its training ends, before the next training
starts: a run killed at a session's end loses the least). The local pools therefore hold no more
jobs in flight than they have workers.

Backends (``--backend`` on the command line):

* ``local`` (the default): this machine. ``workers <= 1`` runs the jobs one after another in this
  process; otherwise a process pool of ``workers`` processes, either forked
  (``start_method="fork"``: a :class:`multiprocessing.Pool`, workers recycled after
  ``max_tasks_per_child`` jobs) or spawned (``"spawn"``: a
  :class:`~concurrent.futures.ProcessPoolExecutor` of fresh interpreters).
* ``ray``: each job is a Ray remote task (``num_cpus=cpus_per_job``) on the cluster that
  ``ray.init(address=...)`` finds: ``ray_address``, else ``RAY_ADDRESS``, else a new local
  instance. ``workers`` caps the tasks in flight (``None``: as many as the cluster schedules).
  A task runs in the driver's working directory with the driver's ``CPMLANG_*`` variables, so
  relative paths mean the same as locally; on several machines the data and cache folders must
  be on a file system every node mounts at the same path, and every node needs the same cpmlang
  installed. Ray is optional (``pip install 'cpmlang[ray]'``) and imported only by this backend.

An exception raised by a job is re-raised in the caller as the same exception with either
backend (a :class:`~cpmlang.errors.CpmError` stays a ``CpmError`` with its message), and the jobs
not yet finished are cancelled.
"""

from __future__ import annotations

import os
import queue
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from cpmlang.errors import CpmError
from cpmlang.numerics import PORTABLE_ENVIRONMENT

__all__ = ["BACKENDS", "Executor", "LocalExecutor", "RayExecutor", "make_executor"]

BACKENDS = ("local", "ray")

RAY_MISSING = "--backend ray needs Ray, which is not installed: pip install 'cpmlang[ray]'"


class Executor:
    """Runs independent jobs; see the module docstring."""

    def map_unordered(
        self,
        function: Callable[[Any], Any],
        jobs: Iterable[Any],
        follow_up: Callable[[Any], Iterable[Any]] | None = None,
    ) -> Iterator[Any]:
        """Yield ``function(job)`` for each job as it finishes (in no fixed order), and for each
        job that ``follow_up`` returns for a finished one's result (see the module docstring)."""
        raise NotImplementedError


def _follow_ups(follow_up: Callable[[Any], Iterable[Any]] | None, result: Any) -> list:
    return list(follow_up(result)) if follow_up else []


class LocalExecutor(Executor):
    """This process (``workers <= 1``) or a local pool of ``workers`` forked or spawned processes."""

    def __init__(
        self,
        workers: int | None = 1,
        *,
        start_method: str = "spawn",
        initializer: Callable[[], None] | None = None,
        max_tasks_per_child: int | None = None,
    ) -> None:
        if start_method not in ("fork", "spawn"):
            raise ValueError(f"start_method must be 'fork' or 'spawn', not {start_method!r}")
        self.workers = workers or 1
        self.start_method = start_method
        self.initializer = initializer
        self.max_tasks_per_child = max_tasks_per_child

    def map_unordered(self, function, jobs, follow_up=None):
        waiting = deque(jobs)
        if self.workers <= 1:
            while waiting:
                result = function(waiting.popleft())
                waiting.extendleft(reversed(_follow_ups(follow_up, result)))
                yield result
        elif self.start_method == "fork":
            import multiprocessing

            pool = multiprocessing.get_context("fork").Pool(
                self.workers, _worker_start, (self.initializer,), maxtasksperchild=self.max_tasks_per_child
            )
            finished: queue.SimpleQueue = queue.SimpleQueue()  # (ok, result or exception), from the pool's threads
            try:
                running = 0
                while waiting or running:
                    while waiting and running < self.workers:
                        pool.apply_async(
                            function,
                            (waiting.popleft(),),
                            callback=lambda r: finished.put((True, r)),
                            error_callback=lambda e: finished.put((False, e)),
                        )
                        running += 1
                    ok, result = finished.get()
                    running -= 1
                    if not ok:
                        raise result
                    waiting.extendleft(reversed(_follow_ups(follow_up, result)))
                    yield result
            finally:
                pool.terminate()
        else:
            import multiprocessing
            from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

            with ProcessPoolExecutor(
                self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_start,
                initargs=(self.initializer,),
                max_tasks_per_child=self.max_tasks_per_child,
            ) as pool:
                running: set = set()
                try:
                    while waiting or running:
                        while waiting and len(running) < self.workers:
                            running.add(pool.submit(function, waiting.popleft()))
                        done, running = wait(running, return_when=FIRST_COMPLETED)
                        for future in done:
                            result = future.result()
                            waiting.extendleft(reversed(_follow_ups(follow_up, result)))
                            yield result
                finally:
                    for future in running:
                        future.cancel()


def _worker_start(initializer: Callable[[], None] | None) -> None:
    """Every local worker ignores SIGINT: Ctrl-C reaches the whole process group, and the parent
    alone answers it (it ends the pool) so the user sees one "interrupted", not a traceback per worker."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer()


def import_ray():
    """The ``ray`` module, or a :class:`CpmError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise CpmError(RAY_MISSING) from None
    return ray


def _ray_task(cwd: str, environment: dict[str, str], function, job):
    """What a Ray worker runs: ``function(job)`` in the driver's folder and ``CPMLANG_*`` variables."""
    import socket

    if not os.path.isdir(cwd):
        raise CpmError(
            f"Ray worker on {socket.gethostname()}: the driver's working directory {cwd} does not exist there; "
            "--backend ray on several machines needs the data and cache folders on a file system every node shares"
        )
    os.chdir(cwd)
    for name in [n for n in os.environ if n.startswith("CPMLANG_") and n not in environment]:
        del os.environ[name]
    os.environ.update(environment)
    return function(job)


class RayExecutor(Executor):
    """Ray remote tasks on a cluster (see the module docstring)."""

    def __init__(self, workers: int | None = None, *, address: str | None = None, cpus_per_job: float = 1) -> None:
        self.ray = import_ray()  # fails fast, before any job, when Ray is not installed
        self.workers = workers
        self.address = address
        self.cpus_per_job = cpus_per_job

    def connect(self) -> None:
        """Join the cluster (``address``, ``RAY_ADDRESS`` or a new local instance), once per process."""
        ray = self.ray
        if ray.is_initialized():
            return
        try:
            ray.init(address=self.address, logging_level="WARNING")
        except (ConnectionError, ValueError, RuntimeError) as error:  # unreachable, malformed, incompatible
            where = self.address or os.environ.get("RAY_ADDRESS") or "a new local instance"
            raise CpmError(f"cannot join the Ray cluster ({where}): {error}") from None

    def map_unordered(self, function, jobs, follow_up=None):
        jobs = list(jobs)
        if not jobs:
            return
        self.connect()
        ray = self.ray
        # Ray retries a task whose worker died (a lost node); a job raising an error is not retried.
        # The numerics pins (cpmlang.numerics) must be set when a worker process starts, before
        # Ray's own imports load numpy there, so they go as the task's runtime environment.
        pinned = {name: os.environ[name] for name in PORTABLE_ENVIRONMENT if name in os.environ}
        options = {"runtime_env": {"env_vars": pinned}} if pinned else {}
        task = ray.remote(num_cpus=self.cpus_per_job, **options)(_ray_task)
        cwd = os.getcwd()
        environment = {k: v for k, v in os.environ.items() if k.startswith("CPMLANG_")}
        limit = self.workers or None
        waiting = list(reversed(jobs))
        running: list = []
        try:
            while waiting or running:
                while waiting and (limit is None or len(running) < limit):
                    running.append(task.remote(cwd, environment, function, waiting.pop()))
                (done,), running = ray.wait(running, num_returns=1)
                try:
                    result = ray.get(done)
                except ray.exceptions.RayTaskError as error:
                    cause = getattr(error, "cause", None)
                    if isinstance(cause, BaseException):
                        raise cause from error
                    raise
                waiting.extend(reversed(_follow_ups(follow_up, result)))  # popped from the end: next
                yield result
        finally:
            for ref in running:
                ray.cancel(ref, force=True)


def make_executor(
    backend: str = "local",
    workers: int | None = 1,
    *,
    ray_address: str | None = None,
    start_method: str = "spawn",
    initializer: Callable[[], None] | None = None,
    max_tasks_per_child: int | None = None,
    cpus_per_job: float = 1,
) -> Executor:
    """The executor of ``backend`` (``local`` or ``ray``).

    Args:
        backend: ``local`` or ``ray``.
        workers: jobs running at once (local: processes, ``None`` = 1; ray: tasks in flight,
            ``None`` = as many as the cluster schedules).
        ray_address: ray only: the cluster to join (default ``RAY_ADDRESS`` or a new local one).
        start_method, initializer, max_tasks_per_child: local pool only (see :class:`LocalExecutor`).
        cpus_per_job: ray only: the CPUs Ray reserves for each job (its torch threads).

    Raises:
        CpmError: an unknown backend, ``ray_address`` with the local backend, or Ray missing.
    """
    if backend == "local":
        if ray_address:
            raise CpmError("--ray-address needs --backend ray")
        return LocalExecutor(workers, start_method=start_method, initializer=initializer, max_tasks_per_child=max_tasks_per_child)
    if backend == "ray":
        return RayExecutor(workers, address=ray_address, cpus_per_job=cpus_per_job)
    raise CpmError(f"unknown backend {backend!r}: expected {' or '.join(BACKENDS)}")
