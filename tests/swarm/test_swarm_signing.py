"""MAVLink signing end to end: a signed mission flies; a drone with the wrong mission secret cannot."""

import json
import os
import subprocess
import sys
import time
from collections import Counter

import pytest
from mcap.reader import make_reader

from protocol import envelope
from protocol.session import free_port, loopback_endpoint
from protocol.signing import SigningKey
from recording.wire import WireDecoder

pytestmark = pytest.mark.slow
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def test_signed_mission_flies_and_every_drone_frame_is_signed(tmp_path):
    env = {**ENV, "EMBERSWARM_SIGNING_KEY": SigningKey.generate().to_hex()}
    cmd = [sys.executable, "-m", "emberswarm.cli", "run", "--algo", "heuristic", "--drones", "3", "--ticks", "20",
           "--grid", "40", "--out", str(tmp_path), "--quiet", "--timeout", "120"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["distributed"]["rejected_total"] == 0, summary["distributed"]["rejected_frames"]
    assert summary["distributed"]["missed_actions"] == 0
    frames = 0
    wire = WireDecoder()
    shown: Counter = Counter()
    with (tmp_path / "mission.mcap").open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if "/drone/" in channel.topic:
                frames += 1
                assert message.data[2] & 0x01, channel.topic  # MAVLink 2 incompat flag: signed
            if channel.topic.endswith(("/world/status", "/world/snapshot", "/world/config")):
                assert envelope.is_sealed(message.data), channel.topic  # stored as sent: in its envelope
                shown.update(type(u).__name__ for u in wire.feed(channel.topic, message.data).updates)
    assert frames >= 3 * 20 * 2
    # the replay still reads what is inside, without the key
    assert shown["StatusUpdate"] >= 20 and shown["SnapshotUpdate"] >= 2 and shown["ConfigUpdate"] >= 1, shown
    assert not wire.rejected, wire.rejected


def test_a_drone_with_the_wrong_key_is_rejected_and_never_flies(tmp_path, cli):
    ep = loopback_endpoint(free_port())
    world_env = {"EMBERSWARM_SIGNING_KEY": SigningKey.generate().to_hex()}
    agent_env = {"EMBERSWARM_SIGNING_KEY": SigningKey.generate().to_hex()}
    out = tmp_path / "world"
    with (tmp_path / "world.log").open("ab") as wlog, (tmp_path / "agent.log").open("ab") as alog:
        world = cli("world", "--listen", ep, "--mission", "s", "--drones", "1", "--ticks", "5", "--grid", "40",
                    "--algo", "heuristic", "--out", str(out), "--start-timeout", "8", env=world_env, log=wlog)
        time.sleep(1.0)
        agent = cli("agent", "--connect", ep, "--mission", "s", env=agent_env, log=alog)
        # since issue 44 the impostor is refused before its first frame: it cannot open the world's sealed
        # config reply, says so naming the key fingerprints and exits
        assert agent.wait(60) == 1, (tmp_path / "agent.log").read_text()[-2000:]
        assert world.wait(120) == 0, (tmp_path / "world.log").read_text()[-2000:]
    assert "fingerprint" in (tmp_path / "agent.log").read_text()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["distributed"]["absent_at_start"] == 1  # the impostor never joined
    assert summary["distributed"]["rejected_total"] == 0  # and never sent a frame to be refused
