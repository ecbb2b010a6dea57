"""`emberswarm run`: a distributed mission on this machine (world, agents, recorder; trainer, viewer, bridge)."""

from __future__ import annotations

import argparse

from core.config import POLICIES
from emberswarm.run import run_mission
from protocol.gcs_links import DEFAULT_OUT, DEFAULT_RATE_HZ
from recording import RECORDER_SCHEDS, RECORDER_VIEW_MODES

from ..flags import SCENARIO, SYNC, add_flags, flag, positive_float, view_max_px


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, SCENARIO, [
        flag("--algo", choices=POLICIES, default="hg"),
        flag("--train", action="store_true", help="also start a trainer; agents hot-swap its weights"),
        flag("--drones-per-process", type=int, default=1, help="K drones per agent process"),
        flag("--no-record", action="store_true", help="do not record the mission to DIR/mission.mcap"),
        flag("--record-nice", type=int, metavar="N",
             help="CPU priority the recorder gives up (nice 0..19; default 19): it writes in the mission's idle time"),
        flag("--record-sched", choices=RECORDER_SCHEDS,
             help="the recorder's scheduling on top of its nice: normal (default) = nice only; idle = Linux "
                  "SCHED_IDLE too, any mission thread that wakes takes the core at once"),
        flag("--record-view-max-px", type=view_max_px, metavar="N",
             help="the recorder's widest image / Grid view (record --view-max-px; default 512, 0 = full size)"),
        flag("--record-raw-only", action="store_true",
             help="the recorder writes the wire only, no decoded views (record --raw-only)"),
        flag("--record-views", choices=RECORDER_VIEW_MODES,
             help="when the recorder decodes its Foxglove views: after the mission (default; record --views-after), "
                  "or live while it runs"),
        flag("--view", action="store_true", help="also serve the live Rerun web viewer on 127.0.0.1:9090"),
        flag("--mavlink", metavar="URL", nargs="?", const=DEFAULT_OUT,
             help=f"also bridge the drones to MAVLink ground stations (`emberswarm mavlink --out URL`; default "
                  f"{DEFAULT_OUT})"),
        flag("--mavlink-rate", type=positive_float, default=DEFAULT_RATE_HZ, help="telemetry intervals per second"),
        flag("--mavlink-status-text", action="store_true",
             help="the bridge also sends the world's tick STATUSTEXT (`emberswarm mavlink --status-text`)"),
        flag("--policy", help="policy.safetensors for rl/hg"),
        flag("--mission", default="run"),
    ], SYNC, [
        flag("--timeout", type=float, default=0.0, help="give up after this many seconds (0 = never)"),
        flag("--stop-timeout", type=float, default=5.0, help="SIGTERM -> SIGKILL grace per process"),
        flag("--restart-agents", action="store_true",
             help="start a dead agent (or trainer) process again: its drones rejoin at the base"),
        flag("--max-restarts", type=int, default=5,
             help="restarts per agent, trainer or recorder process (a recorder is always restarted)"),
        flag("--out", required=True, help="folder: summary.json, final.npz, logs/"),
        flag("--quiet", action="store_true", help="no progress bar")])


def run(args: argparse.Namespace) -> int:
    return run_mission(args)
