"""The processes of a distributed mission: one class each, around the pure packages below.

- :mod:`nodes.world`: the world (its grids, the drone bodies, the tick engine) behind Zenoh;
- :mod:`nodes.agent`: a drone process flying K drones (their policies, experience and gossip);
- :mod:`nodes.trainer`: the learner of the shared Q-network (transitions in, weights out);
- :mod:`nodes.recorder`: the mission's wire traffic into an MCAP file (recording/mcap_recorder.py);
- :mod:`nodes.viewer`: the mission live in Rerun (recording/rerun_sink.py, recording/live.py);
- :mod:`nodes.bridge`: the mission as MAVLink vehicles for ground stations (protocol/gcs.py).

Each node owns its Zenoh runtime (protocol.runtime: the session, publishers, subscribers and tokens, all
released on exit; tests/nodes/test_sessions_through_runtime.py checks that no node opens a session
otherwise), stops on SIGINT/SIGTERM through :mod:`nodes.signals`, and composes the pure loop of its
package; world/, agent/ and core/ import no Zenoh (pyproject.toml's import contracts).
"""
