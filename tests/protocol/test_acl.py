"""The router's access control (protocol/acl.py), on a real Zenoh router on loopback: each identity puts, answers
and declares tokens only on its own keys; a wrong password does not get in."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from protocol import acl, keys
from protocol.errors import ProtocolError
from protocol.session import free_port, loopback_endpoint, open_session

M = "acl"
WAIT_S = 1.0


def test_each_role_may_put_only_on_its_own_keys():
    ctl = acl.access_control()
    rules = {r["id"]: r for r in ctl["rules"]}
    assert {p["id"] for p in ctl["policies"]} == set(keys.ROLES) and ctl["default_permission"] == "deny"
    for role in keys.ROLES:
        policy = next(p for p in ctl["policies"] if p["id"] == role)
        granted = {e for rid in policy["rules"] for e in rules[rid]["key_exprs"]
                   if {"put", "reply", "liveliness_token"} & set(rules[rid]["messages"])
                   and rules[rid]["flows"] == ["ingress"]}
        want = {f"ember/*/{k.path.replace('{id}', '*')}" for k in keys.KEYS if k.role == role}
        assert granted == want, role


def test_credentials_files_are_checked(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("drone\n")
    with pytest.raises(ProtocolError, match="line 1 is not user:password"):
        acl.credentials_config("client", bad)
    stranger = tmp_path / "router.txt"
    stranger.write_text("drone:a\nmallory:b\n")
    with pytest.raises(ProtocolError, match="mallory"):
        acl.credentials_config("router", stranger)
    empty = tmp_path / "empty.txt"
    empty.write_text("")
    assert acl.credentials_config("router", empty) == {}


REFUSED_AFTER_MS = 1500


@pytest.fixture
def router(tmp_path, monkeypatch):
    """A router with every role's password; ``login(role, password=None)`` opens a client session as it."""
    passwords = {role: f"pw-{role}" for role in keys.ROLES}
    dictionary = tmp_path / "router.txt"
    dictionary.write_text("".join(f"{r}:{p}\n" for r, p in passwords.items()))
    ep = loopback_endpoint(free_port())
    monkeypatch.setenv(acl.ENV_CREDENTIALS, str(dictionary))
    sessions = [open_session("router", listen=[ep])]

    def login(role: str, password: str | None = None):
        creds = tmp_path / f"{role}-{len(sessions)}.txt"
        creds.write_text(f"{role}:{password or passwords[role]}\n")
        monkeypatch.setenv(acl.ENV_CREDENTIALS, str(creds))
        # the router is up: a client refused at its door fails after this, not after the wait for a router
        sessions.append(open_session("client", connect=[ep], connect_timeout_ms=REFUSED_AFTER_MS))
        return sessions[-1]

    try:
        yield login
    finally:
        for s in reversed(sessions):
            s.close()


def _received(sub_session, key: str, put) -> list[bytes]:
    got: list[bytes] = []
    came = threading.Event()

    def on(sample) -> None:
        got.append(sample.payload.to_bytes())
        came.set()

    sub = sub_session.declare_subscriber(key, on)
    time.sleep(0.2)  # the subscription reaches the router
    put()
    came.wait(WAIT_S)
    sub.undeclare()
    return got


def test_the_router_drops_what_a_role_may_not_say_and_refuses_a_wrong_password(router):
    viewer, trainer, drone, world = router("viewer"), router("trainer"), router("drone"), router("world")
    policy = keys.trainer_policy(M)
    assert _received(viewer, policy, lambda: trainer.put(policy, b"real")) == [b"real"]
    assert _received(viewer, policy, lambda: drone.put(policy, b"forged")) == []
    assert _received(viewer, policy, lambda: world.put(policy, b"forged")) == []
    up = keys.drone_up(M, 3)
    assert _received(viewer, up, lambda: drone.put(up, b"frame")) == [b"frame"]
    assert _received(viewer, up, lambda: trainer.put(up, b"forged")) == []
    # only the world answers on its queryables
    config = keys.world_config(M)
    impostor = drone.declare_queryable(config, lambda q: q.reply(q.key_expr, b"forged"))
    real = world.declare_queryable(config, lambda q: q.reply(q.key_expr, b"world"))
    time.sleep(0.2)
    replies = [r.ok.payload.to_bytes() for r in viewer.get(config, timeout=WAIT_S,
                                                           consolidation=zenoh.ConsolidationMode.NONE) if r.ok]
    assert replies == [b"world"]
    impostor.undeclare()
    real.undeclare()
    with pytest.raises(zenoh.ZError):
        router("trainer", password="guessed")
