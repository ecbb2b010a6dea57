"""Issue 44 end to end: on a signed mission an outside Zenoh peer without the key forges weights and answers the
world's queryables; the drones count every forgery, fly the world's config and the mission equals a clean run's
bit for bit.  A drone process with another key is refused naming both keys' fingerprints; the others fly on."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from protocol import constants as C
from protocol import envelope, keys, payloads
from protocol.envelope import PayloadAuth
from protocol.session import free_port, loopback_endpoint, open_session
from protocol.signing import SigningKey

pytestmark = pytest.mark.slow
M, DRONES, TICKS, GRID = "forge", 8, 40, 40
FORGE_EVERY_S = 0.05


class _Forger(threading.Thread):
    """A peer without the mission key: the issue's negated network at version 2**40 on trainer/policy, bare and
    sealed under another key, several times a tick, and a second replier on world/config and world/join."""

    def __init__(self, endpoint: str) -> None:
        super().__init__(daemon=True)
        self.endpoint, self.stop, self.sent = endpoint, threading.Event(), 0
        from agent.learned import DEFAULT_MODEL
        from agent.qnetwork import NumpyQNetwork

        negated = {k: (-v).astype(np.float32) for k, v in NumpyQNetwork.load(DEFAULT_MODEL).arrays().items()}
        bare = payloads.encode_policy(2**40, negated)
        other = PayloadAuth(SigningKey.generate())
        self.policies = [bare, other.sealer(C.SYSID_TRAINER).seal(keys.trainer_policy(M), bare)]
        conf = json.dumps({"protocol_version": C.PROTOCOL_VERSION, "mission": M, "algo": "levy", "config": {},
                           "seed": 1, "episode_seed": 1, "sync": "lockstep", "deadline_ms": 1000.0,
                           "drones": DRONES, "ticks": 3, "tick": 0}).encode()
        self.configs = [conf, other.sealer(C.SYSID_WORLD).seal(keys.world_config(M), conf)]

    def _answer_config(self, query) -> None:
        for c in self.configs:
            query.reply(query.key_expr, c)

    def run(self) -> None:
        with open_session("peer", listen=[self.endpoint]) as s:
            handles = [s.declare_queryable(keys.world_config(M), self._answer_config),
                       s.declare_queryable(keys.world_join(M), lambda q: q.reply(q.key_expr, b"\xfd junk"))]
            pub = s.declare_publisher(keys.trainer_policy(M))
            while not self.stop.wait(FORGE_EVERY_S):
                for p in self.policies:
                    pub.put(p)
                    self.sent += 1
            for h in (pub, *handles):
                h.undeclare()


def _mission(tmp_path, cli, name: str, key: SigningKey, forge: bool) -> tuple[dict, dict, np.lib.npyio.NpzFile]:
    env = {"EMBERSWARM_SIGNING_KEY": key.to_hex()}
    ep, forger_ep = loopback_endpoint(free_port()), loopback_endpoint(free_port())
    out = tmp_path / name
    forger = _Forger(forger_ep) if forge else None
    with (tmp_path / f"{name}-world.log").open("ab") as wlog, (tmp_path / f"{name}-agent.log").open("ab") as alog:
        try:
            if forger is not None:
                forger.start()
            world = cli("world", "--listen", ep, "--mission", M, "--drones", str(DRONES), "--ticks", str(TICKS),
                        "--grid", str(GRID), "--algo", "hg", "--out", str(out), "--start-timeout", "60", env=env,
                        log=wlog)
            time.sleep(1.0)
            connect = ["--connect", ep] + (["--connect", forger_ep] if forge else [])
            agent = cli("agent", *connect, "--mission", M, "--count", str(DRONES), "--stats",
                        str(tmp_path / f"{name}-agent.json"), env=env, log=alog)
            assert world.wait(180) == 0, (tmp_path / f"{name}-world.log").read_text()[-3000:]
            assert agent.wait(60) == 0, (tmp_path / f"{name}-agent.log").read_text()[-3000:]
        finally:
            if forger is not None:
                forger.stop.set()
                forger.join(10)
    if forger is not None:
        assert forger.sent > TICKS  # forgeries went out while the drones flew
    summary = json.loads((out / "summary.json").read_text())
    return summary, json.loads((tmp_path / f"{name}-agent.json").read_text()), np.load(out / "final.npz")


def test_forged_weights_and_replies_change_nothing_and_are_counted(tmp_path, cli):
    key = SigningKey.generate()
    clean, clean_agent, clean_final = _mission(tmp_path, cli, "clean", key, forge=False)
    forged, agent, final = _mission(tmp_path, cli, "forged", key, forge=True)
    assert forged["episodes"] == clean["episodes"]
    assert sorted(final.files) == sorted(clean_final.files)
    for name in final.files:
        np.testing.assert_array_equal(final[name], clean_final[name], err_msg=name)
    assert forged["distributed"]["missed_actions"] == 0 and forged["distributed"]["rejected_total"] == 0
    assert agent["policy_swaps"] == 0 and agent["policy_version"] == clean_agent["policy_version"]
    rejected = agent["rejected_payloads"]
    assert rejected.get("unsigned", 0) >= 2 and rejected.get("wrong_key", 0) >= 2, rejected  # policies, configs
    assert clean_agent["rejected_payloads"] == {}


def test_a_drone_process_with_another_key_is_refused_by_fingerprint_and_the_others_fly(tmp_path, cli):
    world_key, wrong_key = SigningKey.generate(), SigningKey.generate()
    ep = loopback_endpoint(free_port())
    out = tmp_path / "w"
    env = {"EMBERSWARM_SIGNING_KEY": world_key.to_hex()}
    with (tmp_path / "world.log").open("ab") as wlog, (tmp_path / "good.log").open("ab") as glog, \
            (tmp_path / "bad.log").open("ab") as blog:
        world = cli("world", "--listen", ep, "--mission", M, "--drones", "2", "--ticks", "10", "--grid", str(GRID),
                    "--algo", "heuristic", "--out", str(out), "--start-timeout", "20", env=env, log=wlog)
        time.sleep(1.0)
        bad = cli("agent", "--connect", ep, "--mission", M, log=blog,
                  env={"EMBERSWARM_SIGNING_KEY": wrong_key.to_hex()})
        cli("agent", "--connect", ep, "--mission", M, "--count", "1", env=env, log=glog)
        assert bad.wait(60) == 1
        assert world.wait(120) == 0, (tmp_path / "world.log").read_text()[-3000:]
    said = (tmp_path / "bad.log").read_text()
    assert envelope.fingerprint(world_key) in said and envelope.fingerprint(wrong_key) in said, said[-2000:]
    assert world_key.to_hex() not in said and wrong_key.to_hex() not in said
    summary = json.loads((out / "summary.json").read_text())
    assert summary["distributed"]["absent_at_start"] == 1  # the good drone flew, alone
    assert summary["episodes"][0]["ticks"] == 10
