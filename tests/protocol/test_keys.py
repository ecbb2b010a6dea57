from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import keys
from protocol.errors import ProtocolError

missions = st.text(st.sampled_from("abcXYZ019_-"), min_size=1, max_size=64)
ids = st.integers(1, 250)


def test_layout():
    assert keys.drone_up("m1", 7) == "ember/m1/drone/7/up"
    assert keys.drone_down("m1", 250) == "ember/m1/drone/250/down"
    assert keys.world_tick("m1") == "ember/m1/world/tick"
    assert keys.world_snapshot("m1") == "ember/m1/world/snapshot"
    assert keys.world_join("m1") == "ember/m1/world/join"
    assert keys.trainer_transitions("m1") == "ember/m1/trainer/transitions"
    assert keys.trainer_policy("m1") == "ember/m1/trainer/policy"
    assert keys.alive_drone("m1", 1) == "ember/m1/alive/drone/1"
    assert keys.alive_world("m1") == "ember/m1/alive/world"
    assert keys.alive_trainer("m1") == "ember/m1/alive/trainer"
    assert keys.mission_all("m1") == "ember/m1/**"
    assert keys.drones_up("m1") == "ember/m1/drone/*/up"
    assert keys.alive_drones("m1") == "ember/m1/alive/drone/*"


@given(missions, ids)
def test_roundtrip(mission, drone):
    for k in keys.KEYS:  # every kind of the table
        per_id = "{id}" in k.path
        built = keys.build(mission, k.kind, drone if per_id else None)
        assert built == f"ember/{mission}/" + k.path.replace("{id}", str(drone))
        assert keys.parse(built) == (mission, k.kind, drone if per_id else None)


def test_the_docs_table_is_the_key_table():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "PROTOCOL.md").read_text()
    assert keys.markdown_table() in doc, "docs/PROTOCOL.md's key table is stale: print keys.markdown_table()"
    assert len({k.kind for k in keys.KEYS}) == len(keys.KEYS) == len({k.path for k in keys.KEYS})


@pytest.mark.parametrize("mission", ["", "a/b", "a*", "a b", "ä", "x" * 65, None, "**", "a$"])
def test_bad_missions(mission):
    with pytest.raises(ProtocolError, match="bad_key"):
        keys.drone_up(mission, 1)
    with pytest.raises(ProtocolError):
        keys.world_tick(mission)


@pytest.mark.parametrize("drone", [0, 251, -1, 1000, True, 1.0, "3", None])
def test_bad_ids(drone):
    with pytest.raises(ProtocolError):
        keys.drone_up("m", drone)
    with pytest.raises(ProtocolError):
        keys.alive_drone("m", drone)


@pytest.mark.parametrize("key", [
    "ember/m/drone/0/up", "ember/m/drone/251/up", "ember/m/drone/07/up", "ember/m/drone/x/up", "ember/m/drone/3",
    "ember/m/drone/3/sideways", "ember/m/world/tock", "other/m/world/tick", "ember/m/world/tick/extra",
    "ember/m/**", "ember//world/tick", "", "ember/m/alive/drone/+1", 42, "ember/m/drone//up",
    "ember/m/drone/3/4", "ember/m/alive/world/3"])
def test_parse_rejects(key):
    with pytest.raises(ProtocolError):
        keys.parse(key)


def test_build_rejects_unknown_kind_and_id_misuse():
    with pytest.raises(ProtocolError):
        keys.build("m", "nope")
    with pytest.raises(ProtocolError):
        keys.build("m", keys.WORLD_TICK, 3)
    with pytest.raises(ProtocolError):
        keys.build("m", keys.DRONE_UP)


def test_peer_keys_build_and_parse():
    from protocol import keys

    k = keys.drone_peer("m1", 42)
    assert k == "ember/m1/drone/42/peer"
    assert keys.parse(k) == keys.KeyInfo("m1", keys.DRONE_PEER, 42)
    assert keys.build("m1", keys.DRONE_PEER, 42) == k
    assert keys.drones_peer("m1") == "ember/m1/drone/*/peer"


def test_each_and_mission_concrete_are_the_concrete_keys_of_their_kinds():
    up = keys.each("m", keys.DRONE_UP, 3)
    assert up == [keys.drone_up("m", i) for i in (1, 2, 3)]
    assert [keys.parse(k) for k in keys.each("m", keys.DRONE_PEER)] == [
        ("m", keys.DRONE_PEER, i) for i in range(1, 251)]
    with pytest.raises(ProtocolError, match="not a per-id kind"):
        keys.each("m", keys.WORLD_TICK)
    every = keys.mission_concrete("m")
    kinds = {keys.parse(k).kind for k in every}
    assert kinds == {k.kind for k in keys.KEYS if not k.kind.startswith("alive_")}
    assert len(every) == len(set(every)) == 3 * 250 + len(kinds) - 3


def test_every_key_names_its_publisher_role_and_authentication():
    for k in keys.KEYS:
        assert k.role in keys.ROLES, (k.kind, k.role)
        assert k.publisher.strip() and k.forged.strip(), k.kind
        assert k.auth in keys.AUTHENTICATIONS, (k.kind, k.auth)
        assert (k.auth == keys.NONE_TOKEN) == k.kind.startswith("alive_"), k.kind


def test_the_enveloped_keys_are_the_ones_that_carry_payloads():
    """What the table says is sealed is what the readers unwrap (recording.wire's payload and JSON kinds)."""
    from recording.wire import JSON_KINDS, MAVLINK_KINDS, PAYLOAD_KINDS

    sealed = {k.kind for k in keys.KEYS if k.auth == keys.ENVELOPE}
    assert sealed == set(PAYLOAD_KINDS) | set(JSON_KINDS)
    assert {k.kind for k in keys.KEYS if k.auth == keys.MAVLINK_SIGNED} == set(MAVLINK_KINDS)


def test_the_docs_trust_table_is_the_key_table():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "PROTOCOL.md").read_text()
    assert keys.trust_table() in doc, "docs/PROTOCOL.md's trust table is stale: print keys.trust_table()"
