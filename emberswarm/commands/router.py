"""`emberswarm router`: a Zenoh router, for missions over several hosts (docs/DISTRIBUTED.md)."""

from __future__ import annotations

import argparse
import os
import threading
from dataclasses import replace

from nodes.signals import stop_on_signals
from protocol.acl import ENV_CREDENTIALS, read_credentials
from protocol.session import open_session

from ..flags import CONNECT, add_flags, flag


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, [flag("--listen", action="append", default=[], metavar="E", help="default tcp/0.0.0.0:7447"),
                  replace(CONNECT, help="other routers")])


def run(args: argparse.Namespace) -> int:
    listen = args.listen or ["tcp/0.0.0.0:7447"]
    creds = os.environ.get(ENV_CREDENTIALS)
    with stop_on_signals(threading.Event()) as stop, open_session("router", args.connect, listen):
        print(f"[router] listening on {listen}", flush=True)
        if creds and read_credentials(creds):
            print(f"[router] logins of {creds}; each role puts only on its own keys (protocol/acl.py)", flush=True)
        while not stop.wait(0.5):
            pass
    return 0
