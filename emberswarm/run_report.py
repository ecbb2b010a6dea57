"""What `emberswarm run` says to a person at its end: a short table of the mission's burned cells per interval
and its success, beside the dual-pheromone heuristic flown on the same fire (an in-process `sim` of the same
seed and config), and what "success" means.  The numbers are summary.json's; the table goes to stderr, after
the one JSON line on stdout that scripts read."""

from __future__ import annotations

from core.config import Config


def heuristic_episode(cfg: Config) -> dict:
    """The heuristic's episode on the mission's fire: `emberswarm sim --algo heuristic` of the same seed."""
    from agent.factory import make_policy
    from emberswarm.simulate import config_for_algo, run

    hcfg = config_for_algo(cfg, "heuristic")
    results, _ = run(hcfg, "heuristic", make_policy("heuristic", hcfg), 1, cfg.world.seed)
    return results["episodes"][0]


def table(results: dict, cfg: Config, heuristic: dict | None, summary_path: str) -> str:
    """The closing table of a mission's ``results`` (summary.json) and the ``heuristic``'s episode (None: the
    mission flew the heuristic itself)."""
    ep, step = results["episodes"][0], cfg.metrics.interval
    n = len(ep["burned_per_interval"])
    spans = [f"{k * step}-{min((k + 1) * step, cfg.world.ticks)}" for k in range(n)]
    width = max(len(s) for s in spans) + 1
    rows = [(f"{results['algo']} (this mission)", ep)]
    if heuristic is not None:
        rows.append(("heuristic (sim, same fire)", heuristic))
    label = max(len(r[0]) for r in rows) + 2
    head = "new burned cells, ticks".ljust(label) + "".join(s.rjust(width) for s in spans) + "   total  success"
    lines = [f"emberswarm run: {results['algo']} on seed {cfg.world.seed}: {cfg.drones.count} drones, "
             f"{cfg.world.ticks} ticks, {cfg.world.grid}x{cfg.world.grid} cells", head]
    for name, e in rows:
        lines.append(name.ljust(label) + "".join(str(int(v)).rjust(width) for v in e["burned_per_interval"])
                     + str(int(e["burned_total"])).rjust(8) + ("yes" if e["success"] else "no").rjust(9))
    m, cells = cfg.metrics, cfg.world.grid ** 2
    why = "metrics.success_burned_limit" if m.success_burned_limit else \
        f"{m.success_burned_fraction:.0%} of the map's {cells} cells, metrics.success_burned_fraction"
    lines.append(f"success: fewer than {m.burned_limit(cfg.world.grid)} cells burned in the whole mission ({why}); "
                 f"the JSON: {summary_path}")
    return "\n".join(lines)
