import numpy as np
import pytest

pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test  # noqa: E402

from emberswarm.pettingzoo_env import parallel_env  # noqa: E402


def test_passes_pettingzoo_parallel_api_test():
    env = parallel_env(grid=40, drones=5, ticks=30)
    parallel_api_test(env, num_cycles=40)


def test_spaces_names_and_truncation():
    env = parallel_env(grid=40, drones=4, ticks=5)
    obs, _ = env.reset(seed=1)
    assert env.agents == ["drone_0", "drone_1", "drone_2", "drone_3"]
    assert env.observation_space("drone_0").shape == (54,)
    assert env.action_space("drone_0").n == 8
    for _ in range(5):
        obs, rew, term, trunc, _ = env.step({a: 0 for a in env.agents})
    assert all(trunc.values()) and not any(term.values())
    assert env.agents == []
    assert all(np.isfinite(v) for v in rew.values())


def test_a_move_out_of_range_is_refused_naming_its_agent():
    env = parallel_env(grid=40, drones=3, ticks=5)
    env.reset(seed=1)
    with pytest.raises(ValueError, match=r"drone_2: move 9 is not in 0\.\.8"):
        env.step({"drone_0": 0, "drone_1": 8, "drone_2": 9})
    with pytest.raises(ValueError, match="drone_0: move -1"):
        env.step({"drone_0": -1})
    env.step({"drone_0": 0, "drone_1": 8, "drone_2": 7})  # STAY (8) and every move are taken


def test_the_link_of_the_scenario_applies_to_the_env():
    from core.config import load, parse_link_spec

    cut = parallel_env(config=load(None, {"link": parse_link_spec("up.loss=1")}), grid=60, drones=5, ticks=30)
    ideal = parallel_env(grid=60, drones=5, ticks=30)
    rho_cut = rho_ideal = 0.0
    for env in (cut, ideal):
        obs, _ = env.reset(seed=2)
        total = 0.0
        for _ in range(30):
            obs, _, _, _, info = env.step({a: 0 for a in env.agents})
            total += sum(float(o[2:52].sum()) for o in obs.values())
        if env is cut:
            rho_cut, link = total, info["drone_0"]["link"]
        else:
            rho_ideal = total
    assert rho_cut == 0.0 < rho_ideal  # no report reaches the shared map: the drones read none
    assert link["up"]["sent"] == 150 and link["up"]["delivered"] == 0
