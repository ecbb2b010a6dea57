from __future__ import annotations

import time

import pytest
import zenoh

from protocol import keys
from protocol.codec import Decoder, Encoder
from protocol.errors import ProtocolError
from protocol.observation_codec import decode_action, encode_action
from protocol.session import declare_keys, free_port, loopback_endpoint, make_config, open_session


def test_default_config_is_loopback_without_multicast():
    cfg = make_config()
    assert cfg.get_json("mode") == '"peer"'
    assert "127.0.0.1" in cfg.get_json("listen/endpoints")
    assert cfg.get_json("scouting/multicast/enabled") == "false"


@pytest.mark.parametrize("kwargs", [{"mode": "server"}, {"connect": ["localhost:7447"]}, {"listen": ["tcp/ a"]},
                                    {"lease_ms": 5}])
def test_bad_config(kwargs):
    with pytest.raises(ProtocolError, match="bad_config"):
        make_config(**kwargs)


def test_pubsub_roundtrip_over_loopback():
    port = free_port()
    mission = "t1"
    key = keys.drone_up(mission, 3)
    with open_session(listen=[loopback_endpoint(port)], lease_ms=2000) as world, \
            open_session(connect=[loopback_endpoint(port)]) as drone:
        sub = world.declare_subscriber(keys.drones_up(mission))
        frame = encode_action(5, 2, 1, 9, Encoder(3, 191))
        deadline = time.monotonic() + 10
        got = None
        while got is None and time.monotonic() < deadline:
            drone.put(key, frame)
            got = sub.try_recv()
            if got is None:
                time.sleep(0.02)
        assert got is not None, "no sample within 10 s"
        info = keys.parse(str(got.key_expr))
        assert info == (mission, keys.DRONE_UP, 3)
        msg = Decoder().decode(got.payload.to_bytes(), expected_sysid=info.id)
        assert decode_action(msg) == (3, 5, 2, True, 9)
        sub.undeclare()
    assert isinstance(make_config(mode="client", connect=[loopback_endpoint(port)]), zenoh.Config)


def test_site_config_file_is_the_base_of_every_session(tmp_path, monkeypatch):
    import json as _json

    from protocol.session import CLIENT_CONNECT_TIMEOUT_MS, ENV_ZENOH_CONFIG, make_config

    site = tmp_path / "zenoh.json5"
    site.write_text('{ transport: { auth: { usrpwd: { user: "drone", password: "secret" } } } }')
    monkeypatch.setenv(ENV_ZENOH_CONFIG, str(site))
    cfg = make_config("client", connect=["tcp/127.0.0.1:7447"], lease_ms=2000)
    assert _json.loads(cfg.get_json("transport/auth/usrpwd/user")) == "drone"
    assert _json.loads(cfg.get_json("transport/link/tx/lease")) == 2000
    assert _json.loads(cfg.get_json("mode")) == "client"
    assert _json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert _json.loads(cfg.get_json("connect/timeout_ms")) == CLIENT_CONNECT_TIMEOUT_MS  # ours, over the site's


def test_a_wildcard_subscriber_with_declared_keys_still_hears_keys_it_did_not_declare():
    """declare_keys only makes routes cheap: a sample on a key left out (a drone id beyond the mission's,
    hostile traffic the world must count) still reaches the wildcard subscriber."""
    port = free_port()
    with open_session(listen=[loopback_endpoint(port)], lease_ms=2000) as world, \
            open_session(connect=[loopback_endpoint(port)]) as drone:
        declared = declare_keys(world, keys.each("t2", keys.DRONE_UP, 2))
        assert len(declared) == 2
        sub = world.declare_subscriber(keys.drones_up("t2"))
        want = {keys.drone_up("t2", 1), keys.drone_up("t2", 9)}
        got: set[str] = set()
        deadline = time.monotonic() + 10
        while got != want and time.monotonic() < deadline:
            for key in want - got:
                drone.put(key, b"x")
            time.sleep(0.02)
            while (sample := sub.try_recv()) is not None:
                got.add(str(sample.key_expr))
        assert got == want
        sub.undeclare()


def test_a_client_started_before_its_router_waits_for_it_and_gives_up_after_its_timeout():
    """Processes start in any order: a client whose router comes up 0.5 s later connects; with no router at
    all it fails once its connect timeout has passed (Zenoh's default for a client: fail at once)."""
    import threading

    from protocol.session import free_port, loopback_endpoint, open_session

    endpoint = loopback_endpoint(free_port())
    routers = []
    late = threading.Timer(0.5, lambda: routers.append(open_session("router", listen=[endpoint])))
    late.start()
    try:
        t0 = time.monotonic()
        with open_session("client", connect=[endpoint], connect_timeout_ms=10_000):
            assert 0.4 < time.monotonic() - t0 < 10
    finally:
        late.join()
        for r in routers:
            r.close()
    t0 = time.monotonic()
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        open_session("client", connect=[loopback_endpoint(free_port())], connect_timeout_ms=600)
    assert 0.5 < time.monotonic() - t0 < 5
