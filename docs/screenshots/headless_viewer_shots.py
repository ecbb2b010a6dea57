"""Screenshots and the transform graph from Rerun 0.41's headless native viewer (rerun.experimental.ViewerClient).

    python docs/screenshots/headless_viewer_shots.py plain MISSION.mcap OUT.png --tick 120 [--graph OUT.json]
    python docs/screenshots/headless_viewer_shots.py live rerun+http://127.0.0.1:9876/proxy OUT.png --after 12

``plain`` opens a recording with Rerun's own MCAP loader (what ``rerun MISSION.mcap`` does: default views, no
blueprint of ours), pauses at the receive time of tick ``--tick`` and writes the screenshot, plus the named
transform graph at that time and each view's error reports (``--graph``).  ``live`` opens the gRPC stream that
``emberswarm run --view`` serves, waits ``--after`` seconds and writes what the viewer shows then.

Needs a Vulkan driver (on a machine without a GPU: ``apt-get install mesa-vulkan-drivers``); no X server.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import rerun.experimental as rre
from mcap.reader import make_reader

VIEWER_PORT = 9879  # the headless viewer's own gRPC port (not run --view's 9876)


def _viewer() -> rre.ViewerClient:
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    return rre.ViewerClient.spawn(headless=True, port=VIEWER_PORT, hide_welcome_screen=True, executable_path=exe)


def tick_receive_ns(mcap: Path, tick: int) -> int:
    """Receive (log) time of the ``tick``-th EMBER_TICK frame in the recording."""
    with open(mcap, "rb") as f:
        reader = make_reader(f)
        topic = next(c.topic for c in reader.get_summary().channels.values() if c.topic.endswith("/world/tick"))
        for i, (_, _, m) in enumerate(reader.iter_messages(topics=[topic])):
            if i == tick:
                return m.log_time
    raise SystemExit(f"{mcap} holds fewer than {tick + 1} ticks")


def plain(mcap: Path, out: Path, tick: int, graph: Path | None) -> None:
    at_ns = tick_receive_ns(mcap, tick) + 50_000_000  # the tick's observations and snapshot are in by then
    v = _viewer()
    try:
        v.open(str(mcap.resolve()))
        v.set_time("message_log_time", timestamp=at_ns / 1e9, play_state="paused")
        time.sleep(2.0)  # let the views settle on the new cursor
        v.save_screenshot(str(out))
        if graph is not None:
            report = {"mcap": str(mcap), "tick": tick, "time_ns": at_ns,
                      "transform_graph": v.get_transform_graph(frame_filter="named"),
                      "views": [{"name": view.name, "class": view.view_class, "origin": view.origin,
                                 "reports": [str(r) for r in view.reports]} for view in v.get_state().views]}
            graph.write_text(json.dumps(report, indent=1, default=str) + "\n")
    finally:
        v.quit()


def live(url: str, out: Path, after: float) -> None:
    v = _viewer()
    try:
        v.open(url)
        time.sleep(after)
        v.save_screenshot(str(out))
    finally:
        v.quit()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("plain", help="a recording through Rerun's own MCAP loader, paused at one tick")
    a.add_argument("mcap", type=Path)
    a.add_argument("out", type=Path)
    a.add_argument("--tick", type=int, default=120)
    a.add_argument("--graph", type=Path, default=None, help="write the transform graph and view reports here")
    b = sub.add_parser("live", help="the live stream of `emberswarm run --view`")
    b.add_argument("url")
    b.add_argument("out", type=Path)
    b.add_argument("--after", type=float, default=10.0, help="seconds to watch before the screenshot")
    args = p.parse_args(argv)
    if args.cmd == "plain":
        plain(args.mcap, args.out, args.tick, args.graph)
    else:
        live(args.url, args.out, args.after)


if __name__ == "__main__":
    main()
