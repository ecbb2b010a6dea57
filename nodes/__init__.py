"""The processes of a distributed mission: one class each, around the pure packages below.

- :mod:`nodes.world`: the world (its grids, the drone bodies, the tick engine) behind Zenoh;
- :mod:`nodes.agent`: a drone process flying K drones (their policies, experience and gossip);
- :mod:`nodes.trainer`: the learner of the shared Q-network (transitions in, weights out).

Each node owns its Zenoh runtime (protocol.runtime), publishers and subscribers, and composes the pure
loop of its package; world/, agent/ and core/ import no Zenoh (pyproject.toml's import contracts).
"""
