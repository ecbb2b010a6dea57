"""Drone processes gossiping (comms.peer) compute what the in-process gossip (comms.maps) computes."""

from __future__ import annotations

import numpy as np
import pytest

from agent.factory import make_policy
from comms.maps import MapLink
from comms.peer import GossipPeer
from core.config import load, parse_link_spec
from core.observation import Observations
from world.sensing import observe
from world.state import init_state
from world.step import step


def _cfg(spec: str):
    return load(None, {"world": {"grid": 50, "ticks": 60, "ignitions": 3, "ignition_min_base_distance": 15},
                       "drones": {"count": 9}, "link": parse_link_spec(spec)})


def _in_process(cfg, seed):
    state, link, policy, seen = init_state(cfg, seed), None, make_policy("heuristic", cfg, None), []
    link = MapLink(cfg, seed, state.n_drones)
    for _ in range(cfg.world.ticks):
        obs = link.read(observe(state))
        seen.append((obs.rho_fire.copy(), obs.rho_cov.copy()))
        state, events = step(state, policy.act(obs, seed), seed, inplace=True, map_reports=link.uplink)
        link.after_step(state, events)
    return state, link.finish()["peer"], seen


def _processes(cfg, seed, groups):
    """The distributed flow without the network: a world that keeps no drone maps and one GossipPeer per
    drone process, every batch delivered to every process."""
    state, policy, seen = init_state(cfg, seed), make_policy("heuristic", cfg, None), []
    link = MapLink(cfg, seed, state.n_drones, peer=False)
    peers = [GossipPeer(cfg, seed, g, state.n_drones) for g in groups]
    for t in range(cfg.world.ticks):
        obs = link.read(observe(state))
        rows = [obs.rows(np.array([i - 1 for i in g])) for g in groups]
        if t >= 1:
            batches = [(p, b) for p, r in zip(peers, rows, strict=True) for b in p.outgoing(r)]
            for p in peers:
                for q, b in reversed(batches):  # in any order of arrival
                    if q is not p:
                        p.receive(b)
        parts = [p.advance(r) for p, r in zip(peers, rows, strict=True)]
        obs = Observations.concat(parts)
        order = np.argsort(obs.drone_id)
        obs = obs.rows(order)
        seen.append((obs.rho_fire.copy(), obs.rho_cov.copy()))
        state, events = step(state, policy.act(obs, seed), seed, inplace=True, map_reports=link.uplink)
        link.after_step(state, events)
    merged = {k: sum(p.finish()[k] for p in peers) for k in ("sent", "delivered", "dropped", "late", "bytes")}
    return state, merged, seen


@pytest.mark.parametrize("spec", ["mode=gossip", "mode=gossip,range=12,gossip_hops=3,loss=0.3,latency=1,jitter=1",
                                  "mode=gossip,peer.bandwidth=2,gossip_hops=2,loss=0.1"])
def test_drone_processes_read_the_same_maps_as_the_in_process_gossip(spec):
    cfg = _cfg(spec)
    ref_state, ref_stats, ref_seen = _in_process(cfg, 11)
    state, stats, seen = _processes(cfg, 11, [[1, 2, 3, 4], [5, 6], [7, 8, 9]])
    for t, (a, b) in enumerate(zip(ref_seen, seen, strict=True)):
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]), f"patches differ at tick {t}"
    assert np.array_equal(state.x, ref_state.x) and np.array_equal(state.cells, ref_state.cells)
    # The processes never broadcast the reports of the last tick (no observation follows it).
    for key in ("sent", "delivered", "dropped", "bytes"):
        assert stats[key] <= ref_stats[key]
        assert stats[key] >= ref_stats[key] * (1 - 2.5 / cfg.world.ticks) - 1, key


def test_one_gossip_model_in_process_and_in_the_drone_processes(monkeypatch):
    from comms import gossip as gossip_mod

    learned_by: list[int] = []
    real = gossip_mod.Gossip.learn

    def counting(self, t):
        learned_by.append(int(self.ids.size))
        return real(self, t)

    monkeypatch.setattr(gossip_mod.Gossip, "learn", counting)
    cfg = _cfg("mode=gossip,loss=0.2").replace(world={"ticks": 5})
    _in_process(cfg, 3)
    assert learned_by == [9] * 5  # MapLink: one model for the 9 drones, every tick
    learned_by.clear()
    _processes(cfg, 3, [[1, 2, 3, 4], [5, 6], [7, 8, 9]])
    assert sorted(learned_by) == sorted([4, 2, 3] * 4)  # each process's model for its drones (ticks 1..4)
