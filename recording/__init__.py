"""Recording and visualisation of a running mission: MCAP recorder, Rerun sink (live and replay).

Everything here works from the wire alone (the Zenoh key space of docs/PROTOCOL.md): nothing imports
the world server or the agents; the processes that record and show a mission are nodes/recorder.py and
nodes/viewer.py.  See docs/RECORDING.md.
"""

import os

from protocol import keys

RECORDER_VIEW_MODES = ("after", "live")  # run --record-views: decode the views after the mission or while it runs
RECORDER_SCHEDS = ("idle", "normal")  # run --record-sched: SCHED_IDLE on top of the recorder's nice, or nice only
# How long a recorder or viewer that stops at the mission's end goes on after its last tick: the frames the
# mission publishes after that tick still come in.
END_GRACE_S = 0.5


def web_url(host: str = "127.0.0.1", port: int = 9090, grpc_port: int = 9876) -> str:
    """The page of the Rerun web viewer that opens the live stream (the bare http://host:port opens
    Rerun's welcome screen, with no data)."""
    return f"http://{host}:{port}/?url=rerun%2Bhttp://{host}:{grpc_port}/proxy"


def viewer_token_key(mission: str) -> str:
    """The liveliness key this process (a recorder or a live viewer) declares once it is subscribed: `emberswarm
    run` waits for it before the drones join.  Its id (1..250) comes from the pid."""
    return keys.alive_viewer(mission, 1 + os.getpid() % 250)
