"""What a wildcard subscriber pays for each sample on a key it has not declared (protocol.session.declare_keys).

The world of a 250-drone mission in miniature: 5 "agent" processes, each with 50 drones that subscribe to
their drone/<id>/down and publish 50 samples a tick on drone/<id>/up; one "world" process subscribes to
drone/*/up (a FIFO channel) and counts the CPU of its whole process (Zenoh's threads included) per sample,
with the 250 up keys undeclared, declared, and declared but not held.  Run from the repository root:

    .venv/bin/python docs/results/bench_distributed/declared_keys.py > docs/results/bench_distributed/declared_keys.json
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

from protocol import keys
from protocol.session import declare_keys, free_port, loopback_endpoint, open_session

MISSION, AGENTS, PER_AGENT, TICKS, TICK_S = "declared-keys", 5, 50, 300, 0.04


def agent(port: int, k: int) -> None:
    with open_session(connect=[loopback_endpoint(port)]) as s:
        ids = range(k * PER_AGENT + 1, (k + 1) * PER_AGENT + 1)
        subs = [s.declare_subscriber(keys.drone_down(MISSION, i), lambda _sample: None) for i in ids]
        pubs = [s.declare_publisher(keys.drone_up(MISSION, i)) for i in ids]
        time.sleep(2.0)
        for _ in range(TICKS):
            for p in pubs:
                p.put(b"y" * 30)
            time.sleep(TICK_S)
        del subs


def world(declared: str) -> dict:
    """``declared``: "no", "yes" (the KeyExprs held while the subscriber lives) or "dropped" (declared, then
    garbage collected at once)."""
    port = free_port()
    with open_session(listen=[loopback_endpoint(port)]) as s:
        held = declare_keys(s, keys.each(MISSION, keys.DRONE_UP, AGENTS * PER_AGENT)) if declared != "no" else []
        if declared == "dropped":
            held.clear()
        import zenoh

        sub = s.declare_subscriber(keys.drones_up(MISSION), zenoh.handlers.FifoChannel(1 << 16))
        procs = [subprocess.Popen([sys.executable, __file__, "agent", str(port), str(k)]) for k in range(AGENTS)]
        try:
            sub.recv()
            n, c0 = 0, time.process_time()
            want = AGENTS * PER_AGENT * TICKS // 2  # the middle of the run: every agent is sending
            while n < want:
                sub.recv().payload.to_bytes()
                n += 1
            cpu = time.process_time() - c0
        finally:
            for p in procs:
                p.wait(timeout=60)
        held.clear()
    return {"declared": declared, "samples": n, "cpu_us_per_sample": round(cpu / n * 1e6, 1)}


if __name__ == "__main__":
    if sys.argv[1:2] == ["agent"]:
        agent(int(sys.argv[2]), int(sys.argv[3]))
    else:
        print(json.dumps({"command": " ".join(sys.argv), "runs": [world(d) for d in ("no", "yes", "dropped") * 2]}))
