"""Where a sweep's independent jobs run: local processes (the default) or a Ray cluster.

A job is a module-level function of one picklable argument (an episode, a training seed) whose result depends
on that argument alone (every job is seeded), so every executor returns the same results.  ``Sweep.map``
yields them in the order of the arguments, as ``ProcessPoolExecutor.map`` does.

``batch``: how many episodes one job flies at once (world.episode.run_batch: one stack of worlds, the same
records as one by one); the experiments group their episodes into such jobs (:meth:`Sweep.batches`).

- ``local``: ``workers`` processes on this machine (1: in this process), BLAS pinned to one thread each.
- ``ray``: one task per job (1 CPU each) on the cluster at ``ray_address`` ("host:port", "ray://host:port" or
  "auto"), or on a local Ray started for the call (``workers`` CPUs) when no address is given.  The cluster's
  nodes need this project installed (docs/DISTRIBUTED.md); Ray is chosen because RLlib and Tune run the sweeps
  of this field on it, so a researcher's cluster already speaks it.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Hashable, Iterable, Iterator
from dataclasses import dataclass
from urllib.parse import urlsplit

from core.config import ConfigError
from core.threads import one_blas_thread, pin_blas_threads

EXECUTORS = ("local", "ray")
# every BLAS / OpenMP pool a job may load starts with one thread (set before the worker imports numpy)
ONE_THREAD_ENV = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
RAY_CONNECT_TIMEOUT_S = 5.0  # an address that does not answer this fast is reported, not waited on
# Episodes a job flies at once (--batch): between the sizes `emberswarm bench world --batch` measured for HG-MADQN
# on 300x300 with 50 drones (docs/PERFORMANCE.md: 4 gives 1.65x B = 1, 16 gives 2.18x), at about 8 MB of memory
# a world.
DEFAULT_BATCH = 8


@dataclass(frozen=True)
class Sweep:
    executor: str = "local"
    workers: int | None = None  # local processes, or the CPUs of a local Ray (default: all cores)
    ray_address: str | None = None
    batch: int = DEFAULT_BATCH

    def __post_init__(self) -> None:
        if self.executor not in EXECUTORS:
            raise ConfigError(f"--executor {self.executor!r} is not one of {list(EXECUTORS)}")
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"--workers {self.workers} must be at least 1")
        check_batch(self.batch)
        if self.ray_address is not None and self.executor != "ray":
            raise ConfigError(f"--ray-address {self.ray_address} needs --executor ray")

    @property
    def processes(self) -> int:
        return self.workers or os.cpu_count() or 1

    def map(self, fn: Callable, args: Iterable) -> Iterator:
        """``fn(a)`` for every ``a`` of ``args``, in that order."""
        args = list(args)
        if self.executor == "ray":
            yield from _ray_map(fn, args, self.ray_address, self.processes)
        elif self.processes == 1:
            with one_blas_thread():  # as in a pool's worker: idle BLAS threads would spin between small products
                for a in args:
                    yield fn(a)
        else:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=self.processes, initializer=pin_blas_threads) as pool:
                yield from pool.map(fn, args)


    def batches(self, items: Iterable, key: Callable[[object], Hashable]) -> list[list]:
        """``items`` grouped by ``key`` (what their episodes share but the seed: the scenario, the policy), in
        the order each group first appears, and cut into runs of at most ``batch``: one job's episodes."""
        groups: dict = {}
        for item in items:
            groups.setdefault(key(item), []).append(item)
        return [g[i:i + self.batch] for g in groups.values() for i in range(0, len(g), self.batch)]


    def map_batches(self, fn: Callable, jobs: Iterable[tuple], key: Callable[[tuple], Hashable] = lambda a: a[1:-1]
                    ) -> Iterator:
        """``fn`` over batches of ``jobs`` (:meth:`batches`; by default jobs whose arguments differ only in the
        first, a shared configuration, and the last, the episode seed, batch together), each returning one
        result per job: those results, batch after batch."""
        for done in self.map(fn, [tuple(b) for b in self.batches(jobs, key)]):
            yield from done


def check_batch(batch: int) -> None:
    if not isinstance(batch, int) or batch < 1:
        raise ConfigError(f"--batch {batch} must be at least 1 (episodes flown at once)")


def check_ray_address(address: str) -> None:
    """Raise ConfigError naming ``address`` when nothing answers there (Ray itself retries for minutes)."""
    if address == "auto":
        return
    url = urlsplit(address if "://" in address else f"ray://{address}")
    try:
        host, port = url.hostname, url.port
    except ValueError as err:
        raise ConfigError(f"--ray-address {address!r}: {err}") from None
    if not host or port is None:
        raise ConfigError(f"--ray-address {address!r} must be host:port, ray://host:port or auto")
    try:
        socket.create_connection((host, port), timeout=RAY_CONNECT_TIMEOUT_S).close()
    except OSError as err:
        raise ConfigError(f"--ray-address {address}: no Ray cluster answers at {host}:{port} ({err})") from None


def _pinned(fn: Callable, arg):
    pin_blas_threads()
    return fn(arg)


def _ray_map(fn: Callable, args: list, address: str | None, cpus: int) -> Iterator:
    if address is not None:
        check_ray_address(address)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # nothing leaves the machine but the jobs
    if address is None:
        # a Ray started for the call serves this machine alone: Ray's switch for single-machine clusters binds it
        # to loopback instead of the machine's network address (read when ray is imported)
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    env = {"env_vars": ONE_THREAD_ENV}
    if address is None:
        ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False, runtime_env=env)
    else:
        ray.init(address=address, log_to_driver=False, runtime_env=env)
    try:
        task = ray.remote(num_cpus=1)(_pinned)
        refs = [task.remote(fn, a) for a in args]
        for ref in refs:
            yield ray.get(ref)
    finally:
        ray.shutdown()
