"""Issue 44 in-process: what the agent, trainer and world do with sealed, forged and replayed payloads (no Zenoh
session, no processes; the callbacks are fed samples as Zenoh would)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from zenoh_fakes import Query, Sample  # this folder is on sys.path

from core.config import Config
from nodes.agent import AgentNode
from nodes.trainer import TrainerNode
from nodes.world import WorldNode
from protocol import constants as C
from protocol import keys, payloads
from protocol.envelope import PayloadAuth
from protocol.signing import ENV_KEY, SigningKey
from protocol.world_config import ConfigReader

M = "t"


@pytest.fixture
def mission_key(monkeypatch) -> SigningKey:
    key = SigningKey.generate()
    monkeypatch.setenv(ENV_KEY, key.to_hex())
    return key


def _shipped_tensors(sign: float = 1.0) -> dict[str, np.ndarray]:
    from agent.learned import DEFAULT_MODEL
    from agent.qnetwork import NumpyQNetwork

    arrays = NumpyQNetwork.load(DEFAULT_MODEL).arrays()
    return {k: (sign * v).astype(np.float32) for k, v in arrays.items()}


def _agent() -> AgentNode:
    from agent.factory import make_policy

    node = AgentNode(mission=M, log=lambda msg: None)
    node.policy = make_policy("hg", Config())
    node.policy.policy_version = 100
    return node


def test_forged_policies_are_counted_and_never_flown(mission_key):
    node = _agent()
    key = keys.trainer_policy(M)
    flown = node.policy.qnet
    negated = payloads.encode_policy(2**40, _shipped_tensors(-1.0))  # the forgery
    forgeries = {
        "unsigned": negated,
        "wrong_key": PayloadAuth(SigningKey.generate()).sealer(C.SYSID_TRAINER).seal(key, negated),
        "wrong_sender": PayloadAuth(mission_key).sealer(7).seal(key, negated),  # a drone's sender (an insider)
        "bad_tag": PayloadAuth(mission_key).sealer(C.SYSID_TRAINER).seal(keys.world_status(M), negated),
        "truncated": PayloadAuth(mission_key).sealer(C.SYSID_TRAINER).seal(key, negated)[:-1],
    }
    for data in forgeries.values():
        node.policies.on_policy(Sample(key, data))
        node.policies.maybe_swap(node.policy, node._drop_transitions_in_flight)
    assert node.policy.qnet is flown and node.policy.policy_version == 100
    assert dict(node.auth.rejected) == {reason: 1 for reason in forgeries}
    # a key holder's huge versions are refused at the swap; the trainer's next real update is still taken
    trainer = PayloadAuth(mission_key).sealer(C.SYSID_TRAINER)
    jump = payloads.encode_policy(101 + C.POLICY_VERSION_STEP_MAX, _shipped_tensors(-1.0))
    for data in (negated, jump):
        node.policies.on_policy(Sample(key, trainer.seal(key, data)))
        node.policies.maybe_swap(node.policy, node._drop_transitions_in_flight)
    assert node.policy.qnet is flown and node.policy.policy_version == 100
    assert node.auth.rejected["version_range"] == 1 and node.auth.rejected["version_step"] == 1
    real = trainer.seal(key, payloads.encode_policy(150, _shipped_tensors()))
    node.policies.on_policy(Sample(key, real))
    node.policies.maybe_swap(node.policy, node._drop_transitions_in_flight)
    assert node.policy.policy_version == 150 and node.stats["policy_swaps"] == 1
    node.policies.on_policy(Sample(key, real))  # the same sample replayed
    assert node.policies.newest is None and node.auth.rejected["replay"] == 1


def test_the_first_policy_and_a_swap_are_judged_by_one_decoder(mission_key):
    """The agent that waits for its first weights (no policy file) and the one that swaps judge a payload the
    same way (nodes.policy_swap.PolicySwap.decoded): malformed is counted and survived, out of range refused; the first
    policy may have any version in range, a swap only a newer one within the step."""
    node = _agent()
    good = payloads.encode_policy(7, _shipped_tensors())
    for current in (None, 100):
        assert node.policies.decoded(b"not a policy", current) is None
        assert node.policies.decoded(payloads.encode_policy(C.POLICY_VERSION_MAX + 1, _shipped_tensors()),
                                    current) is None
    assert node.stats["rejected"]["policy"] == 2 and node.auth.rejected["version_range"] == 2
    version, qnet = node.policies.decoded(good, None)
    assert version == 7 and qnet.n_actions == node.policy.qnet.n_actions
    assert node.policies.decoded(good, 100) is None  # not newer: ignored, not counted
    assert node.policies.decoded(good, 6)[0] == 7
    assert node.policies.decoded(payloads.encode_policy(7 + C.POLICY_VERSION_STEP_MAX, _shipped_tensors()), 6) is None
    assert node.auth.rejected["version_step"] == 1


def test_forged_and_replayed_transitions_never_reach_the_replay_buffer(mission_key, tmp_path):
    cfg = Config()
    cfg.train.hidden = [16, 8]
    node = TrainerNode(tmp_path, cfg=cfg, mission=M, log=lambda msg: None)
    dqn = node._dqn(cfg)
    key = keys.trainer_transitions(M)

    def batch(drone: int) -> bytes:
        b, rng = 4, np.random.default_rng(drone)
        obs = rng.random((b, dqn.obs_dim), dtype=np.float32)
        return payloads.encode_transitions(payloads.Transitions(
            drone, 1, obs, np.zeros(b, dtype=np.int64), np.ones(b, dtype=np.float32), obs, np.zeros(b, dtype=bool)))

    drone3 = PayloadAuth(mission_key).sealer(3)
    genuine = drone3.seal(key, batch(3))
    for data in (batch(3), PayloadAuth(SigningKey.generate()).sealer(3).seal(key, batch(3)), genuine, genuine,
                 drone3.seal(key, batch(5)), PayloadAuth(mission_key).sealer(C.SYSID_TRAINER).seal(key, batch(3))):
        node._on_transitions(Sample(key, data))
    added = 0
    while not node.inbox.empty():
        added += node._drain(dqn, node.inbox.get_nowait(), budget=0.0)
    assert added == 4 and len(dqn.replay) == 4  # the genuine batch, once
    assert dict(node.auth.rejected) == {"unsigned": 1, "wrong_key": 1, "replay": 1, "wrong_sender": 2}


def test_the_world_seals_its_config_for_the_query_and_a_drone_with_another_key_is_told(mission_key):
    world = WorldNode(Config(), "heuristic", mission=M, log=lambda msg: None)
    reader = ConfigReader(PayloadAuth(mission_key), M)
    request = reader.request()
    query = Query(reader.key, request)
    world._on_config(query)
    assert reader.accept(request, query.replies[0])["algo"] == "heuristic"
    assert reader.accept(reader.request(), query.replies[0]) is None  # replayed to another query
    # a second replier without the key: its config is refused, the world's still taken
    forged = json.dumps({"config": {}, "algo": "levy"}).encode()
    assert reader.accept(request, forged) is None and reader.auth.rejected["unsigned"] == 1
    wrong = ConfigReader(PayloadAuth(SigningKey.generate()), M)
    assert wrong.accept(request, query.replies[0]) is None
    assert world.auth.fingerprint in wrong.mismatch and wrong.auth.fingerprint in wrong.mismatch
    keyless = ConfigReader(PayloadAuth(None), M)
    assert keyless.accept(request, query.replies[0]) is None and "EMBERSWARM_SIGNING_KEY" in keyless.mismatch


def test_policy_versions_rise_by_a_bounded_step_and_fit_the_action_frame():
    from nodes.policy_swap import policy_version_refusal

    assert policy_version_refusal(0, 5) is None and policy_version_refusal(5, 5 + C.POLICY_VERSION_STEP_MAX) is None
    assert policy_version_refusal(5, 6 + C.POLICY_VERSION_STEP_MAX)[0] == "version_step"
    assert policy_version_refusal(0, 2**40)[0] == "version_range"  # the first policy of a drone with no file
    assert policy_version_refusal(0, C.POLICY_VERSION_MAX) is None
