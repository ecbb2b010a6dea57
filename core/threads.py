"""BLAS threads: one per process wherever processes share the cores.

A forked worker inherits the parent's OpenBLAS, already started with one thread per core, so setting
``OPENBLAS_NUM_THREADS`` inside it changes nothing; on 2 cores two such workers then run four spinning
BLAS threads (measured: 4 HG-MADQN episodes on 2 workers 17.9 s unpinned, 4.5 s pinned).  The training
loop has the same problem with torch: numpy's idle BLAS threads spin between the small matrix products
of acting and steal the cores torch's update needs (one 300-tick episode: 43.6 s unpinned, 18.4 s
pinned).  threadpoolctl changes the running library's thread count, which is what works after import.
"""

from __future__ import annotations

from threadpoolctl import threadpool_limits

_LIMITS: list = []  # keep the limiter alive for the life of the process


def pin_blas_threads(threads: int = 1) -> None:
    """Limit the BLAS libraries loaded in this process to ``threads`` threads, from now on.

    Use it as a process pool's ``initializer`` (each worker then runs one thread) or at the top of a loop
    that shares the cores with torch."""
    _LIMITS.append(threadpool_limits(limits=int(threads), user_api="blas"))


def one_blas_thread():
    """A context in which the loaded BLAS libraries run one thread (restored on exit)."""
    return threadpool_limits(limits=1, user_api="blas")


def blas_threads() -> int:
    """The largest thread count among the BLAS libraries loaded now (what a test checks)."""
    from threadpoolctl import threadpool_info

    return max((lib["num_threads"] for lib in threadpool_info() if lib.get("user_api") == "blas"), default=1)
