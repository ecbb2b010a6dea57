"""The live recorder's log time is each sample's arrival, also when its writer runs behind (record --nice)."""

from __future__ import annotations

import threading
import time

from mcap.reader import make_reader

from protocol import keys
from protocol.runtime import Runtime
from protocol.session import free_port, loopback_endpoint, open_session
from recording.mcap_recorder import LiveRecorder, McapRecorder
from recording.synthetic import mission_frames, publish, wait_matching

MISSION = "arrival"
HZ = 10.0


class StalledRecorder(LiveRecorder):
    """A writer that starts only once ``release`` is set: the samples wait in Zenoh's FIFO meanwhile."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.release = threading.Event()

    def _run(self) -> None:
        self.release.wait(30)
        super()._run()


def test_log_time_is_the_arrival_not_the_moment_the_writer_takes_the_sample(tmp_path):
    ep = loopback_endpoint(free_port())
    frames = list(mission_frames(MISSION, drones=2, ticks=6, grid=16, snapshot_every=0, status=False,
                                 events=False))
    pub = open_session("peer", listen=[ep])
    try:
        with Runtime("peer", connect=[ep], timestamping=True) as rt:
            live = StalledRecorder(rt, McapRecorder(tmp_path / "r.mcap", MISSION))
            live.start()
            try:
                assert wait_matching(pub, keys.world_tick(MISSION), 10)
                t_first = time.time_ns()
                publish(pub, frames, hz=HZ)
                time.sleep(1.0)  # everything has arrived, nothing is written yet
                t_release = time.time_ns()
            finally:
                live.release.set()
                stats = live.stop()
    finally:
        pub.close()
    assert stats["messages"] >= len(frames)
    with open(tmp_path / "r.mcap", "rb") as f:
        ticks = [m.log_time for _s, ch, m in make_reader(f).iter_messages() if ch.topic == keys.world_tick(MISSION)]
    assert len(ticks) == 6
    # paced at HZ by the publisher (5 intervals, 0.5 s); taken all at once after the release, stamped then,
    # they would lie microseconds apart
    assert ticks[-1] - ticks[0] > 0.8 * 5e9 / HZ, ticks
    assert ticks == sorted(ticks)
    assert t_first <= ticks[0] and ticks[-1] < t_release, (t_first, ticks, t_release)
