"""Map modes over the link: shared (degraded), local, gossip (comms.maps) in the in-process simulator."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from agent.factory import make_policy
from comms.maps import MapLink
from comms.reports import report_deposits
from core.actions import Actions
from core.config import load, parse_link_spec
from core.pheromone import diffuse_evaporate
from world.episode import run_episode
from world.metrics import EpisodeMetrics
from world.sensing import observe
from world.state import init_state
from world.step import step

SMALL = {"world": {"grid": 60, "ticks": 150, "ignitions": 3, "ignition_min_base_distance": 20},
         "drones": {"count": 12}}


def _cfg(link: str = "", **sections) -> object:
    data = {k: dict(v) for k, v in SMALL.items()}
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    data["link"] = parse_link_spec(link)
    return load(None, data)


class Stay:
    name = "stay"

    def act(self, obs, seed):
        return Actions.stay(len(obs))

    def reset(self):
        pass


def _loop(cfg, seed, policy, ticks, place=None, dead=()):
    """The simulator's loop (world.episode.run_episode), with drones placed by hand."""
    state = init_state(cfg, seed)
    if place is not None:
        state.x[:], state.y[:] = np.array(place).T
    for d in dead:
        state.alive[d] = False
    link = MapLink(cfg, seed, state.n_drones)
    history = []
    for _ in range(ticks):
        obs = link.read(observe(state))
        state, events = step(state, policy.act(obs, seed), seed, inplace=True, map_reports=link.uplink)
        link.after_step(state, events)
        history.append((obs, events))
    return state, link, history


def _ideal_loop(cfg, seed, policy):
    state = init_state(cfg, seed)
    metrics = EpisodeMetrics(cfg, state)
    policy.reset()
    for _ in range(cfg.world.ticks):
        state, events = step(state, policy.act(observe(state), seed), seed, inplace=True)
        metrics.update(events)
    return state, metrics.result(seed)


@pytest.mark.parametrize("link", ["", "loss=0,latency=0,jitter=0", "down.bandwidth=5,up.bandwidth=3"])
def test_a_perfect_link_reproduces_the_ideal_results_bit_for_bit(link):
    # The last case never binds, but it makes the drones read their own maps (fed by the world's
    # patches) instead of the world's map: that path must give the same numbers too.
    cfg = _cfg(link)
    ep = run_episode(cfg, make_policy("heuristic", cfg, None), 5)
    ref, record = _ideal_loop(cfg, 5, make_policy("heuristic", cfg, None))
    for name in ("cells", "rho_fire", "rho_cov", "seen", "x", "y", "payload", "battery"):
        assert np.array_equal(getattr(ep.final, name), getattr(ref, name)), name
    assert {k: v for k, v in ep.record.items() if k != "link"} == record
    for direction in ("up", "down"):
        s = ep.record["link"][direction]
        assert s["sent"] == s["delivered"] == cfg.world.ticks * cfg.drones.count and s["dropped"] == s["late"] == 0


def test_with_loss_1_in_shared_mode_no_deposit_reaches_the_world_map():
    cfg = _cfg("up.loss=1")
    state, link, history = _loop(cfg, 3, make_policy("heuristic", cfg, None), 80)
    assert not state.rho_fire.any() and not state.rho_cov.any()
    stats = link.finish()["up"]
    assert stats["delivered"] == 0 and stats["dropped"] == stats["sent"] == 80 * 12
    assert not any(obs.rho_cov.any() or obs.rho_fire.any() for obs, _ in history)  # they read the empty map
    assert any(events.reports.burning.any() for _, events in history)  # though fire was reported


@pytest.mark.parametrize("latency", [1, 4])
def test_up_latency_delays_the_world_deposits_by_exactly_the_latency(latency):
    cfg = _cfg(f"up.latency={latency}", world={"ignitions": 0}, drones={"count": 1})
    state = init_state(cfg, 0)
    link = MapLink(cfg, 0, 1)
    first_nonzero = None
    for k in range(8):
        state, events = step(state, Actions.stay(1), 0, inplace=True, map_reports=link.uplink)
        link.after_step(state, events)
        if first_nonzero is None and state.rho_cov.any():
            first_nonzero = k
    assert first_nonzero == latency
    assert link.finish()["up"]["delay_ticks"] == {str(latency): 8 - latency}


def test_down_jitter_keeps_every_delay_within_its_bounds():
    cfg = _cfg("down.latency=3,down.jitter=2")
    ep = run_episode(cfg, make_policy("heuristic", cfg, None), 1)
    delays = {int(k) for k in ep.record["link"]["down"]["delay_ticks"]}
    assert delays == {1, 2, 3, 4, 5}
    d = ep.record["link"]["down"]
    assert d["sent"] == d["delivered"] + d["dropped"] + d["in_flight"] and d["late"] == d["delivered"]


def test_in_local_mode_a_drone_reads_only_its_own_deposits():
    cfg = _cfg("mode=local")
    state, link, history = _loop(cfg, 2, make_policy("heuristic", cfg, None), 60)
    pc = cfg.pheromone
    for d in (0, 5, 11):
        own = np.zeros_like(state.rho_cov)
        for _, events in history:
            rows = np.flatnonzero(events.reports.drone == d)
            _, _, cov, _ = report_deposits(events.reports.rows(rows), cfg.world.grid, pc.cov_deposit_radius)
            own = diffuse_evaporate(own, (cov, pc.cov_deposit), pc.mu_cov, pc.evap_cov, pc.cap)
        # Equal up to float rounding (Eq. 4 over another bounding box leaves ~1e-18 crumbs elsewhere).
        np.testing.assert_allclose(link.maps.cov[d], own, rtol=1e-6, atol=1e-12)
        assert np.array_equal(link.maps.cov[d] > 1e-12, own > 1e-12)
        assert (state.rho_cov > own + 1e-6).any()  # the others' pheromone exists, the drone never sees it
    assert all(s["sent"] == 0 for s in link.finish().values())  # nothing travels


LINE = [(10, 30), (20, 30), (30, 30)]  # A - B - C: range 12 joins neighbours, not A and C


def _a_in_view_of(link, drone):
    return link.maps.cov[drone][30, 10] > 0  # A's cell, far (for a few ticks of diffusion) from B and C


@pytest.mark.parametrize(("hops", "dead", "reaches"), [(2, (), True), (1, (), False), (5, (1,), False)])
def test_gossip_reaches_a_drone_only_through_a_chain_of_drones_in_range(hops, dead, reaches):
    cfg = _cfg(f"mode=gossip,range=12,gossip_hops={hops}", world={"ignitions": 0}, drones={"count": 3})
    _, link, _ = _loop(cfg, 0, Stay(), 4, place=LINE, dead=dead)
    assert _a_in_view_of(link, 2) == reaches
    if not dead:
        assert _a_in_view_of(link, 1)  # B hears A directly
    peer = link.finish()["peer"]
    assert peer["dropped"] == 0 and peer["delivered"] + peer["in_flight"] == peer["sent"]


def test_gossip_bandwidth_caps_the_reports_a_drone_broadcasts_per_tick():
    place = [(20 + 2 * i, 30) for i in range(5)]
    cfg = _cfg("mode=gossip,gossip_hops=3,peer.bandwidth=1", world={"ignitions": 0}, drones={"count": 5})
    _, link, _ = _loop(cfg, 0, Stay(), 10, place=place)
    peer = link.finish()["peer"]
    transmitted = peer["sent"] - peer["over_bandwidth"]
    assert transmitted == 10 * 5 * 4  # one report a tick, heard by the 4 others
    assert peer["over_bandwidth"] > 0 and peer["bytes"] == transmitted * 30


def test_gossip_over_a_perfect_radio_gives_every_drone_the_shared_map():
    cfg = _cfg("mode=gossip")
    state, link, _ = _loop(cfg, 4, make_policy("heuristic", cfg, None), 60)
    for d in (0, 7):
        np.testing.assert_allclose(link.maps.cov[d], state.rho_cov, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(link.maps.fire[d], state.rho_fire, rtol=1e-5, atol=1e-7)


def test_range_limited_uplink_counts_out_of_range_and_balances():
    cfg = _cfg("up.range=4,down.range=4")
    ep = run_episode(cfg, make_policy("heuristic", cfg, None), 0)
    for direction in ("up", "down"):
        s = ep.record["link"][direction]
        assert s["out_of_range"] > 0
        assert s["sent"] == s["delivered"] + s["dropped"] + s["in_flight"]
        assert s["dropped"] >= s["out_of_range"]


def test_smoke_on_the_line_of_sight_raises_the_loss():
    clear = run_episode(_cfg("up.loss=0.1"), make_policy("heuristic", _cfg(), None), 0).record["link"]["up"]
    smoky = run_episode(_cfg("up.loss=0.1,up.smoke=0.2"), make_policy("heuristic", _cfg(), None),
                        0).record["link"]["up"]
    assert smoky["delivered_fraction"] < clear["delivered_fraction"]


def test_sim_cli_writes_the_link_object_per_direction(tmp_path):
    out = tmp_path / "results.json"
    r = subprocess.run([sys.executable, "-m", "emberswarm.cli", "sim", "--ticks", "40", "--grid", "40", "--drones",
                        "5", "--link", "loss=0.3,latency=2", "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert res["map_mode"] == "shared" and set(res["link"]) == {"up", "down", "peer"}
    for d in ("up", "down", "peer"):
        assert {"sent", "delivered", "dropped", "late", "bytes"} <= set(res["link"][d])
    assert res["link"]["up"]["sent"] == 200 and res["link"]["up"]["late"] == res["link"]["up"]["delivered"]
    assert res["episodes"][0]["link"]["up"]["sent"] == 200
    bad = subprocess.run([sys.executable, "-m", "emberswarm.cli", "sim", "--link", "loss=2", "--out",
                          str(tmp_path / "x.json")], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "link.loss = 2" in bad.stderr
