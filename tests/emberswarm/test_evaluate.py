"""`emberswarm evaluate` (issue 43): a recipe's networks flown on a named seed set, batched and on workers,
give the table that flying each network on each seed alone gives; its provenance names what made it."""

import hashlib
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from agent.heuristic import HeuristicPolicy
from agent.learned import hg_policy, load_qnet, rl_policy
from core.config import ConfigError, TrainConfig, load
from core.seeds import seed_set
from emberswarm.cli import main
from emberswarm.evaluate import parse_arm
from trainer.dqn import DQN
from world.episode import run_episode

SCENARIO = Path(__file__).resolve().parent / "tiny_experiment.toml"
TINY = ["--ticks", "40", "--grid", "40", "--drones", "6", "--config", str(SCENARIO)]


def _recipe(tmp_path: Path) -> Path:
    nets = tmp_path / "recipe"
    for s in (1, 2):
        (nets / f"seed{s}").mkdir(parents=True)
        DQN(TrainConfig(hidden=[16]), seed=s, obs_dim=54).save_policy(nets / f"seed{s}" / "policy.safetensors")
    return nets


def test_evaluate_equals_flying_each_network_alone_and_records_its_provenance(tmp_path):
    nets = _recipe(tmp_path)
    out = tmp_path / "out"
    argv = ["evaluate", "--seed-set", "validation", "--episodes", "3", *TINY, "--workers", "2", "--batch", "2",
            "--quiet", "--out", str(out), f"hg=hg:{nets}", f"gated=hg:{nets},mode=gated,threshold=0.1",
            f"alone=rl:{nets / 'seed2' / 'policy.safetensors'}"]
    assert main(argv) == 0
    s = json.loads((out / "summary.json").read_text())
    seeds = seed_set("validation", 3)
    assert s["seed_set"] == {"name": "validation", "size": 3, "seeds": seeds}
    cfg = load(SCENARIO, {"world": {"ticks": 40, "grid": 40}, "drones": {"count": 6}})
    files = sorted(nets.glob("*/policy.safetensors"))
    for arm, make in (("hg", lambda f: hg_policy(cfg, load_qnet(f))),
                      ("gated", lambda f: hg_policy(cfg.replace(fusion={"mode": "gated", "threshold": 0.1}),
                                                    load_qnet(f)))):
        alone = [[run_episode(cfg, make(f), sd).record["burned_total"] for sd in seeds] for f in files]
        assert s["arms"][arm]["burned_total_by_network"] == alone
        assert [n["sha256"] for n in s["arms"][arm]["networks"]] == [
            hashlib.sha256(f.read_bytes()).hexdigest() for f in files]
        assert [n["path"] for n in s["arms"][arm]["networks"]] == [str(f) for f in files]
    one = files[1]
    assert s["arms"]["alone"]["burned_total_by_network"] == [
        [run_episode(cfg, rl_policy(cfg, load_qnet(one)), sd).record["burned_total"] for sd in seeds]]
    heuristic = [run_episode(cfg, HeuristicPolicy(cfg), sd).record["burned_total"] for sd in seeds]
    assert s["arms"]["heuristic"]["burned_total_by_network"] == [heuristic]
    diff = np.array(s["arms"]["hg"]["burned_total_by_network"], dtype=float) - heuristic
    assert s["paired"]["hg"]["mean"] == pytest.approx(diff.mean())
    lo, hi = s["paired"]["hg"]["ci95"]
    assert s["paired"]["hg"]["networks"] == 2 and lo <= diff.mean() <= hi
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False,
                          cwd=Path(__file__).resolve().parents[2]).stdout.strip()
    assert s["commit"] == (head or None) and isinstance(s["dirty"], bool) and s["time"].endswith("Z")
    assert s["command"] == ["emberswarm", *argv]
    assert "| hg | 2 |" in (out / "report.md").read_text()


@pytest.mark.parametrize("text, match", [("x", "NAME=ALGO"), ("a=dqn", "'dqn' is not one of"),
                                         ("a=heuristic:p.safetensors", "takes no policy file"),
                                         ("a=hg,mode=vote", None), ("a=hg,beta=1", "key=value"),
                                         ("a=hg,threshold=high", "'high' is not a number")])
def test_a_bad_arm_is_named(text, match):
    if match is None:  # parsed, then refused where the config is built, naming the key
        arm = parse_arm(text)
        with pytest.raises(ConfigError, match="fusion.mode"):
            arm.config(load(None))
        return
    with pytest.raises(ConfigError, match=match):
        parse_arm(text)


def test_a_set_too_small_for_the_episodes_is_refused(tmp_path):
    assert main(["evaluate", "--seed-set", "test", "--episodes", "21", *TINY, "--quiet", "--out", str(tmp_path),
                 "h=heuristic"]) == 2


def test_compare_pairs_two_arms_of_the_same_seeds_and_refuses_others():
    from emberswarm.evaluate import compare
    from emberswarm.stats import difference_ci

    seeds = {"name": "validation", "size": 3, "seeds": [1, 2, 3]}
    a = {"seed_set": seeds, "arms": {"x": {"burned_total_by_network": [[10, 20, 30], [12, 18, 33]]}}}
    b = {"seed_set": seeds, "arms": {"y": {"burned_total_by_network": [[11, 25, 30]]}}}
    c = compare(a, "x", "y", b)
    assert c["paired_mean"] == pytest.approx(np.mean([[10, 20, 30], [12, 18, 33]]) - np.mean([11, 25, 30]))
    assert c["ci95"] == difference_ci(np.array([[10, 20, 30], [12, 18, 33]]), np.array([[11, 25, 30]]))
    assert c["on_lower"] == 1 and c["n"] == 3  # per-seed means 11, 19, 31.5 against 11, 25, 30
    with pytest.raises(ValueError, match="same seeds"):
        compare(a, "x", "y", {**b, "seed_set": {**seeds, "name": "final_test"}})
