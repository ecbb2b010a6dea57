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
