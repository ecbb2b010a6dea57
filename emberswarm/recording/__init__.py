"""Recording and visualisation of a running mission: MCAP recorder, Rerun sink (live and replay).

Everything here works from the wire alone (the Zenoh key space of docs/PROTOCOL.md): nothing imports
the world server or the agents.  See docs/RECORDING.md.
"""
