"""`emberswarm bench maps`: the drones' own pheromone maps (a degraded link, gossip, local maps), on the
compiled Eq. 4 (core.pheromone_kernel) against the numpy reference, alternating in one run.

Each round flies the same heuristic episode under the link with either kernel, the order alternating, and
the perfect link's episode beside them: what the maps cost and what the kernel saves.  Both kernels must
fly the same episode bit for bit (``identical``: observations, moves and the final maps hashed)."""

from __future__ import annotations

import hashlib
import time

import numpy as np

from agent.heuristic import HeuristicPolicy
from core import pheromone
from core.config import Config, ConfigError, parse_link_spec
from world.engine import Engine

from ..flags import CONFIG, DRONES, GRID, TICKS, flag
from . import bench_config


def _episode(cfg: Config, seed: int) -> tuple[float, str]:
    """(seconds, digest) of one heuristic episode."""
    policy = HeuristicPolicy(cfg)
    engine = Engine(cfg, seed)
    h = hashlib.sha256()
    start = time.perf_counter()
    for _ in range(cfg.world.ticks):
        tick = engine.tick(lambda obs: policy.act(obs, seed))
        h.update(tick.obs.rho_fire.tobytes() + tick.obs.rho_cov.tobytes() + tick.actions.move.tobytes())
    seconds = time.perf_counter() - start
    if engine.link.maps is not None:
        h.update(engine.link.maps.fire.tobytes() + engine.link.maps.cov.tobytes())
    return seconds, h.hexdigest()


def run_bench(cfg: Config, link: str = "loss=0.5", repeats: int = 2, seed: int = 0) -> dict:
    """ms per tick of the heuristic under ``link`` with each kernel (``repeats`` rounds, alternating) and
    under the perfect link; the speed-up is the ratio of the medians."""
    if repeats < 1:
        raise ConfigError(f"--repeats {repeats} must be at least 1")
    lossy = cfg.replace(link=parse_link_spec(link))
    saved = list(pheromone._KERNELS)
    times: dict[str, list[float]] = {"numba": [], "numpy": []}
    digests: dict[str, set[str]] = {"numba": set(), "numpy": set()}
    try:
        pheromone.use_kernel("numba")
        if pheromone.compiled_kernels() is None:
            raise SystemExit("emberswarm bench maps: numba is not installed (pip install -e '.[fast]')")
        pheromone.warm_kernel()
        for k in range(repeats):
            for name in (("numba", "numpy") if k % 2 == 0 else ("numpy", "numba")):
                pheromone.use_kernel(name)
                seconds, digest = _episode(lossy, seed)
                times[name].append(seconds)
                digests[name].add(digest)
    finally:
        pheromone._KERNELS[:] = saved
    perfect_s, _ = _episode(cfg, seed)
    per_tick = {name: float(np.median(t)) / cfg.world.ticks * 1e3 for name, t in times.items()}
    return {
        "grid": cfg.world.grid, "drones": cfg.drones.count, "ticks": cfg.world.ticks, "link": link,
        "repeats": repeats, "seed": seed,
        "ms_per_tick_numba": round(per_tick["numba"], 3), "ms_per_tick_numpy": round(per_tick["numpy"], 3),
        "ms_per_tick_perfect_link": round(perfect_s / cfg.world.ticks * 1e3, 3),
        "speedup_vs_numpy": round(per_tick["numpy"] / per_tick["numba"], 2),
        "identical": len(digests["numba"] | digests["numpy"]) == 1,
        "seconds": {name: [round(s, 3) for s in t] for name, t in times.items()},
    }


# ---------------------------------------------------------------------------------------------- the command
FLAGS = (
    CONFIG, GRID, DRONES, TICKS,
    flag("--link", metavar="SPEC", help="the link the drones' maps fly under (default loss=0.5)"),
    flag("--repeats", type=int, default=1, help="rounds of one episode on each kernel"),
)


def command(args) -> dict:
    """`emberswarm bench maps`: the drones' own maps under a degraded link, compiled kernel against numpy."""
    return run_bench(bench_config(args), link=args.link or "loss=0.5", repeats=args.repeats)
