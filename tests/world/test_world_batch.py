"""Many worlds in one step: a batch of episodes (world.episode.run_batch, one stack of worlds) gives every
episode exactly what it gives alone (world.episode.run_episode): records, final state, metrics; also when
the episodes of a batch end at different ticks, share or mix seeds, fly over a degraded link or gossip."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from agent.factory import make_policy
from core import pheromone
from core.config import load, parse_link_spec
from core.observation import Observations
from emberswarm.cli import main
from emberswarm.simulate import config_for_algo, run
from world.episode import Episode, run_batch, run_episode
from world.sensing import observe, observe_worlds
from world.state import init_state
from world.worlds import Worlds

# Fires near the base, so that drones find, report and put them out within a few dozen ticks.
SMALL = {"world": {"grid": 48, "ticks": 70, "ignitions": 3, "ignition_min_base_distance": 10},
         "drones": {"count": 10, "base_x": 6, "base_y": 6, "base_radius": 3.0}}
SEEDS = [101, 7, 55, 101]  # a seed twice: its two worlds must not share anything
LENGTHS = [70, 23, 70, 51]  # episodes of one batch ending at different ticks


def _cfg(link: str = "", **sections):
    data = {k: dict(v) for k, v in SMALL.items()}
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    data["link"] = parse_link_spec(link)
    return load(None, data)


def _digest(ep: Episode) -> str:
    """Everything an episode leaves: its record (metrics, link statistics) and its whole final world."""
    h = hashlib.sha256(json.dumps(ep.record, sort_keys=True).encode())
    for name in ep.final.ARRAYS:
        h.update(name.encode() + getattr(ep.final, name).tobytes())
    h.update(f"{ep.final.tick} {ep.final.ignited_total}".encode())
    return h.hexdigest()


def _alone_and_batched(cfg, algo: str) -> tuple[list[str], list[str]]:
    cfg = config_for_algo(cfg, algo)
    alone = [_digest(run_episode(cfg.replace(world={"ticks": t}), make_policy(algo, cfg), s))
             for s, t in zip(SEEDS, LENGTHS, strict=True)]
    batched = [_digest(ep) for ep in run_batch(cfg, make_policy(algo, cfg), SEEDS, LENGTHS)]
    return alone, batched


@pytest.mark.parametrize("algo", ["none", "heuristic", "levy", "rl", "hg"])
def test_every_algorithm_flies_each_episode_of_a_batch_as_alone(algo):
    alone, batched = _alone_and_batched(_cfg(), algo)
    assert batched == alone
    if algo != "none":  # the scenario exercises drops, not only flight
        assert sum(run_episode(_cfg(), make_policy(algo, _cfg()), SEEDS[0]).record["payload_per_interval"]) > 0
    assert len(set(alone[:3])) == 3  # the seeds matter


@pytest.mark.parametrize(("link", "lossy"), [("mode=shared,loss=0.3,latency=3,jitter=2,range=30,smoke=0.05", "up"),
                                             ("mode=gossip,range=20,gossip_hops=2,peer.loss=0.2", "peer"),
                                             ("mode=local", None)])
def test_a_batch_under_a_link_spec_or_gossip_equals_its_episodes_alone(link, lossy):
    cfg = _cfg(link)
    alone, batched = _alone_and_batched(cfg, "hg")
    assert batched == alone
    if lossy:  # the link did lose frames: the batch carried each episode's own link state
        record = run_batch(cfg, make_policy("hg", cfg), SEEDS[:1])[0].record
        assert record["link"][lossy]["dropped"] > 0


def test_other_readings_of_the_step_batch_as_alone_reflecting_border_and_team_reward():
    cfg = _cfg(pheromone={"boundary": "reflecting"}, reward={"kind": "team", "team_scope": "local"})
    alone, batched = _alone_and_batched(cfg, "heuristic")
    assert batched == alone


def test_the_numpy_reference_of_eq4_gives_a_batch_the_same_bits(monkeypatch):
    cfg = _cfg()
    compiled = [_digest(ep) for ep in run_batch(cfg, make_policy("heuristic", cfg), SEEDS[:3])]
    monkeypatch.setattr(pheromone, "_KERNELS", [None])  # the numpy path of Eq. 4
    reference = [_digest(ep) for ep in run_batch(cfg, make_policy("heuristic", cfg), SEEDS[:3])]
    assert reference == compiled


def test_a_stack_observes_each_world_as_alone_and_tells_rows_their_world():
    cfg = _cfg()
    states = [init_state(cfg, s) for s in (3, 4, 5)]
    alone = [observe(s) for s in states]
    obs = observe_worlds(Worlds.stack([s.copy() for s in states], ids=np.array([7, 8, 9])))
    assert obs.world.tolist() == [7] * 10 + [8] * 10 + [9] * 10
    for b, one in enumerate(alone):
        rows = obs.rows(slice(b * 10, (b + 1) * 10))
        for name in ("drone_id", "x", "y", "rho_fire", "seen", "burning", "drones", "n_new", "energy"):
            np.testing.assert_array_equal(getattr(rows, name), getattr(one, name), err_msg=name)
    with pytest.raises(ValueError, match="one world cannot be joined"):
        Observations.concat([alone[0], obs])


def test_a_stack_refuses_worlds_of_other_shapes_and_ticks():
    a, b = init_state(_cfg(), 1), init_state(_cfg(drones={"count": 4}), 2)
    with pytest.raises(ValueError, match="share grid and drone count"):
        Worlds.stack([a, b])
    c = init_state(_cfg(), 3)
    c.tick = 5
    with pytest.raises(ValueError, match="at one tick"):
        observe_worlds(Worlds.stack([init_state(_cfg(), 1), c]))


def test_sim_batches_give_the_records_of_one_by_one():
    cfg = _cfg()
    one, _ = run(cfg, "levy", make_policy("levy", cfg), 5, 3, batch=1)
    three, _ = run(cfg, "levy", make_policy("levy", cfg), 5, 3, batch=3)
    assert three["episodes"] == one["episodes"] and three["summary"] == one["summary"]
    assert three["timing"]["batch"] == 3


def test_a_batch_of_zero_is_refused_naming_the_flag(tmp_path, capsys):
    tiny = ["--grid", "30", "--ticks", "5", "--drones", "3", "--quiet", "--batch", "0"]
    assert main(["sim", *tiny, "--out", str(tmp_path / "r.json")]) == 2
    assert "--batch 0 must be at least 1" in capsys.readouterr().err
    assert main(["experiment", "paper", "--episodes", "1", *tiny, "--out", str(tmp_path / "p")]) == 2
    assert "--batch 0 must be at least 1" in capsys.readouterr().err


def test_each_episode_hook_of_a_batch_sees_what_its_episode_shows_alone():
    cfg = _cfg()

    def recorder(into: list):
        return lambda state, ev: into.append((state.tick, ev.tick, ev.ignited, ev.burning, ev.drops,
                                              int(state.reward.sum() * 1000), ev.fire_deposits.tolist()))

    alone = []
    for s, t in zip(SEEDS, LENGTHS, strict=True):
        seen: list = []
        run_episode(cfg.replace(world={"ticks": t}), make_policy("heuristic", cfg), s, on_tick=recorder(seen))
        alone.append(seen)
    batched: list[list] = [[] for _ in SEEDS]
    run_batch(cfg, make_policy("heuristic", cfg), SEEDS, LENGTHS, on_ticks=[recorder(b) for b in batched])
    assert batched == alone and [len(b) for b in batched] == LENGTHS
