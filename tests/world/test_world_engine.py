"""The one tick engine (world.engine): a pure advance, and every tick loop of the project runs through it."""

from __future__ import annotations

import csv
import threading

import numpy as np
import pytest

from agent.heuristic import HeuristicPolicy
from core.actions import Actions
from core.config import Config
from world import engine as engine_mod
from world.engine import Engine, advance, init_sim, observe_sim
from world.sensing import observe
from world.state import init_state
from world.step import step

SEED = 11


def small(**link) -> Config:
    return Config().replace(world={"grid": 40, "ticks": 30}, drones={"count": 6, "base_x": 5, "base_y": 5},
                            link=link)


def heuristic_actions(cfg: Config, sim) -> Actions:
    return HeuristicPolicy(cfg).act(observe_sim(sim), SEED)


def sim_arrays(sim) -> dict[str, np.ndarray]:
    w = sim.world
    out = {k: getattr(w, k).copy() for k in w.ARRAYS}
    if sim.link.maps is not None:
        out["own_fire"] = np.stack(sim.link.maps.fire)
        out["own_cov"] = np.stack(sim.link.maps.cov)
    out["in_flight"] = np.array([len(r) for _, r in sim.link.up_queue] + [q.drone.size for q in sim.link.down_queue])
    return out


def test_advance_is_pure_same_inputs_same_outputs_and_the_input_untouched():
    cfg = small(loss=0.4, latency=2, jitter=1)  # own maps and messages in flight: link state that must be carried
    sim = init_sim(cfg, SEED)
    for _ in range(5):
        sim, _ = advance(sim, heuristic_actions(cfg, sim), SEED, inplace=True)
    assert sim_arrays(sim)["in_flight"].sum() > 0  # the case is not trivial: late messages are queued
    before = sim_arrays(sim)
    actions = heuristic_actions(cfg, sim)
    a, ev_a = advance(sim, actions, SEED)
    b, ev_b = advance(sim, actions, SEED)
    for k, v in before.items():
        assert np.array_equal(sim_arrays(sim)[k], v), f"advance changed its input's {k}"
    for k, v in sim_arrays(a).items():
        assert np.array_equal(sim_arrays(b)[k], v), f"two advances of one input differ in {k}"
    assert a.link.finish() == b.link.finish() and ev_a.burning == ev_b.burning
    assert a.world.tick == sim.world.tick + 1


def test_with_a_perfect_link_the_engine_is_the_bare_step_bit_for_bit():
    cfg = small()
    eng = Engine(cfg, SEED)
    state = init_state(cfg, SEED)
    policy_a, policy_b = HeuristicPolicy(cfg), HeuristicPolicy(cfg)
    for _ in range(cfg.world.ticks):
        eng.tick(lambda o: policy_a.act(o, SEED))
        state, _ = step(state, policy_b.act(observe(state), SEED), SEED)
    for k in state.ARRAYS:
        assert np.array_equal(getattr(eng.state, k), getattr(state, k)), k
    assert eng.result()["link"]["up"]["delivered"] == cfg.world.ticks * cfg.drones.count


@pytest.fixture
def counted(monkeypatch):
    """world.engine.advance_worlds wrapped (the advance of one world or of a batch): every stage change made there
    reaches every caller of the engine.  Each world's tick is counted."""
    calls: list[int] = []
    real = engine_mod.advance_worlds

    def counting(worlds, sims, actions, seeds):
        calls.extend(sim.world.tick for sim in sims)
        return real(worlds, sims, actions, seeds)

    monkeypatch.setattr(engine_mod, "advance_worlds", counting)
    return calls


def test_the_simulator_runs_its_ticks_through_the_engine(counted):
    from world.episode import run_episode

    cfg = small()
    run_episode(cfg, HeuristicPolicy(cfg), SEED)
    assert counted == list(range(cfg.world.ticks))


def test_the_trainer_runs_its_ticks_and_evaluations_through_the_engine(counted, tmp_path):
    from trainer.train import train

    cfg = small().replace(world={"ticks": 20}, train={"episodes": 1, "eval_episodes": 1, "eval_every": 1,
                                                       "hidden": [16], "batch": 16, "learning_starts": 16})
    train(cfg, tmp_path, progress=False)
    # one training episode, then the heuristic, the fusion and pure RL on the one evaluation seed
    assert counted == list(range(20)) * 4


def test_the_pettingzoo_env_runs_its_ticks_through_the_engine(counted):
    pytest.importorskip("pettingzoo")
    from emberswarm.pettingzoo_env import EmberSwarmParallelEnv

    env = EmberSwarmParallelEnv(small())
    env.reset(seed=SEED)
    for _ in range(3):
        env.step({a: 1 for a in env.agents})
    assert counted == [0, 1, 2]


def test_the_world_server_runs_its_ticks_through_the_engine(counted):
    from nodes.world import WorldNode

    cfg = small().replace(world={"ticks": 4})
    # no drone joins: the mission starts after its start timeout with every drone absent and still ticks
    server = WorldNode(cfg, "heuristic", mission="engine-test", listen=["tcp/127.0.0.1:0"], start_timeout=0.2,
                         linger_s=0.0, log=lambda m: None)
    result: dict = {}
    t = threading.Thread(target=lambda: result.update(server.run()), daemon=True)
    t.start()
    t.join(timeout=60)
    assert not t.is_alive(), "the world server did not finish its 4 ticks"
    assert counted == [0, 1, 2, 3]
    assert result["distributed"]["absent_at_start"] == cfg.drones.count


def test_train_link_puts_the_link_statistics_in_the_training_log(tmp_path):
    from emberswarm.cli import main

    common = ["train", "--config", "tests/online_train.toml", "--drones", "4", "--ticks", "25", "--episodes", "2",
              "--quiet"]
    assert main([*common, "--out", str(tmp_path / "lossy"), "--link", "loss=0.5"]) == 0
    assert main([*common, "--out", str(tmp_path / "perfect")]) == 0
    lossy = list(csv.DictReader((tmp_path / "lossy" / "train_log.csv").open()))
    perfect = list(csv.DictReader((tmp_path / "perfect" / "train_log.csv").open()))
    assert len(lossy) == len(perfect) == 2
    for row in perfect:
        assert int(row["link_up_sent"]) == int(row["link_up_delivered"]) == 25 * 4
        assert int(row["link_down_delivered"]) == 25 * 4
    for row in lossy:
        sent, delivered = int(row["link_up_sent"]), int(row["link_up_delivered"])
        assert sent == 25 * 4 and 0.25 * sent < delivered < 0.75 * sent  # loss 0.5 of 100 reports
        assert int(row["link_down_delivered"]) < int(row["link_down_sent"])


def test_the_seen_fraction_counts_the_seen_grid_each_tick():
    """EpisodeMetrics counts the cells seen from the step's events (no scan): each tick it equals the grid's count,
    drones lost on the way included."""
    cfg = small()
    engine = Engine(cfg, SEED)
    policy = HeuristicPolicy(cfg)
    counts = []
    for t in range(cfg.world.ticks):
        if t == 10:
            engine.sim.world.alive[:2] = False  # lost drones see nothing more
        engine.tick(lambda obs: policy.act(obs, SEED))
        counts.append(np.count_nonzero(engine.sim.world.seen) / cfg.world.grid**2)
    seen = engine.result()["seen_fraction"]
    assert seen == [round(c, 6) for c in counts] and seen[-1] > seen[0] > 0
