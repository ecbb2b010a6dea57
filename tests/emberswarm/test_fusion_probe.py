"""The fusion probe (issue 43) measures agreement with the heuristic: a network that flies the heuristic (the
untrained residual network, tests/trainer/test_residual_policy.py) agrees everywhere and burns what it burns;
a random network does not."""

import json

from core.config import Config
from core.observation import OBS_DIMS
from emberswarm.experiments.fusion_probe import probe
from trainer.qnet import QNetwork, save_policy

CFG = Config().replace(world={"grid": 40, "ticks": 60, "ignition_min_base_distance": 10},
                       drones={"count": 10, "base_x": 4, "base_y": 4})


def test_a_network_that_flies_the_heuristic_agrees_everywhere_and_a_random_one_does_not(tmp_path):
    (tmp_path / "nets").mkdir()
    save_policy(QNetwork(OBS_DIMS["guided"], 8, [16], 1.0, "q"), tmp_path / "nets" / "a_heuristic.safetensors")
    save_policy(QNetwork(OBS_DIMS["paper"], 8, [16]), tmp_path / "nets" / "b_random.safetensors")
    s = probe(CFG, str(tmp_path / "nets"), 2, tmp_path / "out", workers=1)
    assert json.loads((tmp_path / "out" / "summary.json").read_text()) == json.loads(json.dumps(s))
    same, rand = (s["networks"][str(tmp_path / "nets" / f)] for f in ("a_heuristic.safetensors",
                                                                      "b_random.safetensors"))
    assert same["agree_far_from_fire"] == 1.0 and same["burned_minus_heuristic"] == 0.0
    assert same["rows_near_fire_share"] > 0 and same["agree_near_fire"] == 1.0  # fire was in view, and agreed
    assert (same["drops"], same["returns"]) == (s["heuristic"]["drops"], s["heuristic"]["returns"])
    assert rand["agree_far_from_fire"] < 0.5
    assert rand["advantage_where_they_differ"]["0.5"] > 0  # where they differ, the network prefers its own move
