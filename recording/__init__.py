"""Recording and visualisation of a running mission: MCAP recorder, Rerun sink (live and replay).

Everything here works from the wire alone (the Zenoh key space of docs/PROTOCOL.md): nothing imports
the world server or the agents.  See docs/RECORDING.md.
"""

RECORDER_VIEW_MODES = ("after", "live")  # run --record-views: decode the views after the mission or while it runs
RECORDER_SCHEDS = ("idle", "normal")  # run --record-sched: SCHED_IDLE on top of the recorder's nice, or nice only


def web_url(host: str = "127.0.0.1", port: int = 9090, grpc_port: int = 9876) -> str:
    """The page of the Rerun web viewer that opens the live stream (the bare http://host:port opens
    Rerun's welcome screen, with no data)."""
    return f"http://{host}:{port}/?url=rerun%2Bhttp://{host}:{grpc_port}/proxy"
