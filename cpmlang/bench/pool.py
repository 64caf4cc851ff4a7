"""Running the benchmark's jobs: here, in a pool of processes that die with this one, or on Ray."""

from __future__ import annotations

import sys
from contextlib import closing

__all__ = ["run_jobs"]


def _die_with_parent() -> None:
    """Worker initializer: on Linux, have the kernel kill the worker when its parent dies.

    A killed ``bench tables`` would otherwise leave its workers training on (Lightning installs
    a SIGTERM handler in them, and the pool's own cleanup never runs in a killed parent).
    """
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


def run_jobs(
    function,
    specs: list[dict],
    workers: int | None = 1,
    progress=None,
    *,
    backend: str = "local",
    ray_address: str | None = None,
    threads: int = 1,
    follow_up=None,
) -> list[dict]:
    """Run jobs and return their results in the order they finish (see :mod:`cpmlang.parallel`).

    ``local``: in this process (``workers <= 1`` or a single job) or in a pool of fresh (spawned)
    processes that die with this one. ``ray``: as Ray tasks of ``threads`` CPUs each, ``workers``
    of them at once (None: as many as the cluster runs). ``progress(result)`` is called as each
    job finishes; ``follow_up(result)`` returns jobs that result makes possible, run in the same
    pool (:mod:`cpmlang.parallel`).
    """
    from cpmlang.parallel import make_executor

    if backend == "local" and len(specs) <= 1 and follow_up is None:
        workers = 1
    executor = make_executor(backend, workers, ray_address=ray_address, initializer=_die_with_parent, cpus_per_job=threads)
    results = []
    with closing(executor.map_unordered(function, specs, follow_up)) as finished:
        for result in finished:
            results.append(result)
            if progress:
                progress(result)
    return results
