"""`emberswarm run`: a whole distributed mission on this machine (world, agents, trainer) under one roof.

The processes talk over the embedded default: Zenoh peer mode on loopback, multicast scouting off, the
world listening on a free ``127.0.0.1`` port and every other process connecting to it.  Every child runs
in its own process group with its log in ``DIR/logs/<name>.log`` (pids in ``DIR/logs/pids.json``); on
exit -- normal, error, Ctrl-C or SIGTERM -- each group gets SIGTERM, then SIGKILL after ``--stop-timeout``.

Losing drones is what a swarm is for, so only the world's death ends a mission early (non-zero exit, one
line naming it).  A dead agent process is reported (``summary.json``: ``lost_drones``, ``lost_at_tick``,
``distributed.process_deaths``) and, with ``--restart-agents``, started again: its drones rejoin at the
base.  A dead recorder is started again on a new file (``mission.<k>.mcap``; the gap is logged and kept in
``recording.gaps``); the old file keeps what it held (``emberswarm record --recover``).
"""

from __future__ import annotations

import json
import signal
import sys
import time
from collections import Counter
from pathlib import Path

from tqdm import tqdm

from agent.learned import DEFAULT_MODEL, DEFAULT_RL_MODEL
from comms.link import merge_stats
from core.config import base_radius_note, from_args
from emberswarm import run_report
from emberswarm.atomic import write_json
from emberswarm.supervisor import Child, Interrupted, Supervisor, wait_for_exits, wait_for_recorder, wait_for_token
from protocol import constants as C
from protocol import keys
from protocol.envelope import PayloadAuth
from protocol.session import free_port, loopback_endpoint, open_session
from recording import RECORDER_SCHEDS, web_url
from world.state import check_base_fits

# The recorder runs at the lowest CPU priority: on a machine as busy as the mission makes it, it writes in
# the idle gaps of the lockstep (and after the last tick) instead of taking cycles from the world and the
# drones.  Its queue is unbounded, so nothing is dropped; docs/RECORDING.md has the measured cost.
RECORDER_NICE = 19
# "normal": nice only; "idle" adds Linux's SCHED_IDLE (record --sched-idle).  Measured at 250 drones, it
# did not beat nice 19 alone (docs/RECORDING.md), so the default stays the simpler one.
RECORDER_SCHED = "normal"
# After the last tick, the time the recorder may take to write what it still holds before it is stopped.
RECORDER_DRAIN_S = 120.0
# The recorder decodes its views after the mission (record --views-after): decoding them live cost the
# 250-drone mission about 4 points of tick rate (docs/RECORDING.md).
RECORDER_VIEWS = "after"
# ... and run waits for that pass beyond RECORDER_DRAIN_S: it took 1.6-2.0 s of CPU for 250 drones x 100 ticks
# (75 us a drone-tick, docs/results/record_cost/250x1000_5x50_after.json); four times that is allowed.
VIEWS_PASS_S_PER_DRONE_TICK = 3e-4


def _scenario_args(args) -> list[str]:
    out = []
    for flag, value in (("--config", args.config), ("--drones", args.drones), ("--ticks", args.ticks),
                        ("--grid", args.grid), ("--seed", args.seed), ("--link", getattr(args, "link", None))):
        if value is not None:
            out += [flag, str(value)]
    return out


def _peer_stats(logs: Path, ticks: int, drones: int) -> dict:
    """The peer link of a gossip mission: the sum of what every drone process received."""
    parts = []
    for f in sorted(logs.glob("agent-*.stats.json")):
        peer = json.loads(f.read_text()).get("link_peer")
        if peer is not None:
            parts.append({"peer": peer})
    merged = merge_stats(parts).get("peer", {})
    if merged:
        per = max(ticks * drones, 1)
        merged["messages_per_drone_tick"] = merged["sent"] / per
        merged["bytes_per_drone_tick"] = merged["bytes"] / per
    return merged


class _Bar:
    def __init__(self, total: int, quiet: bool, mission: str) -> None:
        self.bar = tqdm(total=total, desc="run", unit="tick", file=sys.stderr, disable=quiet)
        self.done = 0
        self.status: dict | None = None
        self.auth, self.key = PayloadAuth.from_env(), keys.world_status(mission)  # the world seals its status

    def on_status(self, sample) -> None:
        payload = self.auth.try_open(self.key, sample.payload.to_bytes(), senders={C.SYSID_WORLD})
        try:
            self.status = json.loads(payload) if payload is not None else self.status
        except ValueError:
            pass

    def refresh(self) -> None:
        s = self.status
        if s is None:
            return
        tick = int(s.get("tick", 0))
        if tick > self.done:
            self.bar.update(tick - self.done)
            self.done = tick
            self.bar.set_postfix(burning=s.get("burning"), burned=s.get("burned"), payload=s.get("payload"),
                                 seen=f"{100 * s.get('seen', 0):.1f}%", tps=s.get("ticks_per_s"),
                                 dropped=s.get("missed", 0) + s.get("rejected", 0), drones=s.get("drones"),
                                 refresh=False)

    @property
    def tick(self) -> int:
        """The world's last reported tick (0 before its first status)."""
        return int(self.status.get("tick", 0)) if self.status else 0

    def close(self) -> None:
        self.bar.close()


def run_mission(args) -> int:
    """The body of `emberswarm run` (``args`` as parsed by emberswarm/commands/run.py); returns the exit code."""
    cfg = from_args(args)
    if (note := base_radius_note(cfg)) is not None:
        print(f"emberswarm run: {note}", file=sys.stderr)
    check_base_fits(cfg)  # a config error is printed here, in one line, before any process is spawned
    record_nice = _record_nice(args)
    missing = _missing_policy(args)
    if missing is not None:
        print(missing, file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").unlink(missing_ok=True)
    sup = Supervisor(out / "logs", stop_timeout=args.stop_timeout)
    mission = _Mission(args, cfg, out, sup)
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def on_signal(signum, frame):
        raise Interrupted(signum)

    for s in old:
        signal.signal(s, on_signal)
    try:
        mission.start(record_nice)
        rc = mission.follow()
        return rc if rc is not None else mission.finish()
    except Interrupted as err:
        if mission.bar is not None:
            mission.bar.close()
        print(f"emberswarm run: {err}: stopping {len(sup.children)} processes", file=sys.stderr)
        return 128 + err.signum
    finally:
        # a second Ctrl-C must not interrupt the cleanup
        for s in old:
            signal.signal(s, signal.SIG_IGN)
        sup.stop()
        mission.close()
        for s, h in old.items():
            signal.signal(s, h)


def _missing_policy(args) -> str | None:
    """The error line when ``--algo rl|hg`` has no network to fly (no --policy, no --train, none shipped)."""
    if args.algo not in ("rl", "hg") or args.train or args.policy is not None:
        return None

    shipped = DEFAULT_RL_MODEL if args.algo == "rl" else DEFAULT_MODEL
    if shipped.exists():
        return None
    return f"emberswarm run: --algo {args.algo} needs --policy PATH (no shipped model at {shipped}) or --train"


class _Mission:
    """One `run`: its processes in the order they must come up, the wait for the world, the summary."""

    def __init__(self, args, cfg, out: Path, sup: Supervisor) -> None:
        self.args, self.cfg, self.out, self.sup = args, cfg, out, sup
        self.quiet = getattr(args, "quiet", False)
        self.endpoint = loopback_endpoint(free_port())
        self.common = ["--connect", self.endpoint, "--mission", args.mission]
        # Every process that listens to the drones listens on its own endpoint, and the drone processes
        # connect to each of them at start.  Peers connected only through the world meet by Zenoh's gossip
        # a little later, and what a drone publishes before that never reaches them (its first frames lost
        # to the recording, or its first transitions to the trainer).
        self.listeners: list[str] = []
        raw_only = getattr(args, "record_raw_only", False)
        self.views_pass = not raw_only and recorder_views(args) == "after"  # the recorder adds its views at the end
        self.bar: _Bar | None = None
        self.watch: _Watch | None = None
        self.session = None  # this process's own Zenoh session: liveliness waits and the world's status
        self._status = None  # its subscriber to the world's status (the progress bar)

    def _listening(self) -> list[str]:
        self.listeners.append(loopback_endpoint(free_port()))
        return ["--listen", self.listeners[-1]]

    @property
    def world(self) -> Child:
        return self.sup.children[0]

    def start(self, record_nice: int) -> None:
        """The world, then every listener (each up before the drones join), then the drone processes."""
        args, sup, mission = self.args, self.sup, self.args.mission
        sup.spawn("world", "world", ["world", "--listen", self.endpoint, "--mission", mission, "--out", str(self.out),
                                     "--algo", args.algo, "--sync", args.sync, "--hz", str(args.hz),
                                     "--deadline-ms", str(args.deadline_ms), "--start-timeout",
                                     str(args.start_timeout), *_scenario_args(args)])
        self.session = open_session("peer", [self.endpoint])
        if not args.no_record:
            self._start_recorder(record_nice)
        if args.view:
            viewer = sup.spawn("viewer", "viewer", ["view", *self.common, *self._listening(), "--web", "--until-end"])
            # the drones join once it is subscribed, so the live view starts with the mission's first tick
            wait_for_token(self.session, keys.alive_viewer(mission, 1 + viewer.pid % 250), viewer, "viewer",
                           timeout=60.0, world=self.world)
            print(f"emberswarm run: Rerun web viewer on {web_url()}", file=sys.stderr)
        if getattr(args, "mavlink", None):
            sup.spawn("mavlink", "mavlink", ["mavlink", *self.common, *self._listening(), "--out", args.mavlink,
                                             "--until-end", "--rate", str(args.mavlink_rate),
                                             *(["--status-text"] if getattr(args, "mavlink_status_text", False)
                                               else [])])
            print(f"emberswarm run: MAVLink vehicles on {args.mavlink} (a ground station listening there sees "
                  f"{self.cfg.drones.count} drones and the world, system {C.SYSID_WORLD})", file=sys.stderr)
        if args.train:
            self._start_trainer()
        self._start_agents()
        self.bar = _Bar(self.cfg.world.ticks, self.quiet, mission)
        self._status = self.session.declare_subscriber(keys.world_status(mission), self.bar.on_status)
        self.watch = _Watch(sup, self.out, self.bar, self.session, mission,
                            restart_agents=getattr(args, "restart_agents", False),
                            max_restarts=getattr(args, "max_restarts", 5))

    def _start_recorder(self, record_nice: int) -> None:
        args = self.args
        raw_only = getattr(args, "record_raw_only", False)
        view_px = getattr(args, "record_view_max_px", None)
        self.sup.spawn("recorder", "recorder", [
            "record", *self.common, *self._listening(), "--out", str(self.out / "mission.mcap"), "--stop-at-end",
            "--nice", str(record_nice), *_record_sched_args(args),
            *([] if view_px is None else ["--view-max-px", str(view_px)]), *(["--raw-only"] if raw_only else []),
            *(["--views-after"] if self.views_pass else [])])
        wait_for_recorder(self.session, args.mission, self.sup.children[-1], timeout=30.0, world=self.world)

    def _start_trainer(self) -> None:
        args = self.args
        trainer_args = ["trainer", *self.common, *self._listening(), "--out", str(self.out),
                        *(["--config", args.config] if args.config else [])]
        init = args.policy
        if init is None:
            init = str(DEFAULT_MODEL) if DEFAULT_MODEL.exists() else None
        if init:
            trainer_args += ["--init-policy", init]
        self.sup.spawn("trainer", "trainer", trainer_args)
        # no transition may be lost before the trainer listens: the drones join once it is up
        wait_for_token(self.session, keys.alive_trainer(args.mission), self.sup.children[-1], "trainer",
                       timeout=60.0, world=self.world)

    def _start_agents(self) -> None:
        args = self.args
        n = self.cfg.drones.count if args.algo != "none" else 0
        k = max(1, args.drones_per_process)
        agent_extra = ["--algo", args.algo] + (["--policy", args.policy] if args.policy else [])
        direct = [a for ep in self.listeners for a in ("--connect", ep)]
        for j, first in enumerate(range(0, n, k)):
            stats = str(self.out / "logs" / f"agent-{j:03d}.stats.json")
            self.sup.spawn(f"agent-{j:03d}", "agent", ["agent", *self.common, *direct, "--count",
                                                       str(min(k, n - first)), *agent_extra, "--stats", stats])

    def follow(self) -> int | None:
        """Until the world exits: the progress bar, deaths and restarts.  None when it ended the mission
        (exit 0); otherwise the exit code of `run`."""
        bar, world, args = self.bar, self.world, self.args
        deadline = time.monotonic() + args.timeout if args.timeout else None
        while True:
            bar.refresh()
            rc = world.proc.poll()
            if rc is not None:
                if rc != 0:
                    return _world_died(world, rc, bar)
                break
            self.watch.check()
            if deadline is not None and time.monotonic() > deadline:
                bar.close()
                print(f"emberswarm run: timed out after {args.timeout} s", file=sys.stderr)
                return 1
            time.sleep(0.1)
        bar.refresh()
        bar.close()
        return None

    def finish(self) -> int:
        """Wait for the processes that end by themselves, then complete the world's summary.json."""
        sup, cfg, out = self.sup, self.cfg, self.out
        wait_for_exits([c for c in sup.children if c.role == "agent"], 15.0)
        recorder = [c for c in sup.children if c.role == "recorder"]
        if recorder and recorder[0].proc.poll() is None and not self.quiet:
            print("emberswarm run: the mission ended; waiting for the recorder to write what it holds"
                  + (" and add its views" if self.views_pass else ""), file=sys.stderr)
        drone_ticks = cfg.world.ticks * cfg.drones.count
        wait_for_exits(recorder, RECORDER_DRAIN_S
                       + (VIEWS_PASS_S_PER_DRONE_TICK * drone_ticks if self.views_pass else 0.0))
        wait_for_exits([c for c in sup.children if c.role == "mavlink"], 15.0)
        summary_path = out / "summary.json"
        if not summary_path.exists():
            print("emberswarm run: the world exited without writing summary.json", file=sys.stderr)
            return 1
        results = json.loads(summary_path.read_text())
        results.setdefault("distributed", {})["processes"] = {c.name: c.pid for c in sup.children}
        results["distributed"]["agent_stats"] = _agent_stats(out / "logs")
        results["distributed"]["rejected_payloads"] = _rejected_payloads(results["distributed"], out,
                                                                         self.bar.auth.rejected)
        self.watch.check(after_end=True)
        self.watch.report(results)
        if getattr(self.args, "mavlink", None):
            results["mavlink"] = _last_json_line(out / "logs" / "mavlink.log")
        if results.get("map_mode") == "gossip":  # the drones gossiped: their processes counted the peer link
            results["link"]["peer"] = _peer_stats(out / "logs", cfg.world.ticks, cfg.drones.count)
        write_json(summary_path, results)
        if not getattr(self.args, "bench", False):
            print(json.dumps(_headline(results, summary_path)), flush=True)
            if not self.quiet:  # then, for a person, the table (emberswarm.run_report)
                heuristic = None if results["algo"] == "heuristic" else run_report.heuristic_episode(cfg)
                print(run_report.table(results, cfg, heuristic, str(summary_path)), file=sys.stderr)
        return 0

    def close(self) -> None:
        if self.session is not None:
            try:
                self.session.close()
            except Exception:
                pass


def _headline(results: dict, summary_path: Path) -> dict:
    """The one JSON line `run` prints at the end."""
    ep, d = results["episodes"][0], results["distributed"]
    return {"algo": results["algo"], "ticks": ep["ticks"], "burned_per_interval": ep["burned_per_interval"],
            "payload_per_interval": ep["payload_per_interval"], "success": ep["success"],
            "burned_total": ep["burned_total"], "ticks_per_s": round(results["timing"]["ticks_per_s"], 2),
            "missed_actions": d["missed_actions"], "rejected_total": d["rejected_total"],
            "lost_drones": d["lost_drones"], "out": str(summary_path)}


def _last_json_line(log: Path) -> dict:
    """The stats a child printed as its last JSON line (an empty dict when it printed none)."""
    lines = [ln for ln in (log.read_text().splitlines() if log.exists() else []) if ln.startswith("{")]
    return json.loads(lines[-1]) if lines else {}


def _record_sched_args(args) -> list[str]:
    sched = getattr(args, "record_sched", None) or RECORDER_SCHED
    if sched not in RECORDER_SCHEDS:
        raise SystemExit(f"emberswarm run: --record-sched {sched!r} is not one of {', '.join(RECORDER_SCHEDS)}")
    return ["--sched-idle"] if sched == "idle" else []


def recorder_views(args) -> str:
    return getattr(args, "record_views", None) or RECORDER_VIEWS


def _record_nice(args) -> int:
    nice = getattr(args, "record_nice", None)
    nice = RECORDER_NICE if nice is None else nice
    if not 0 <= nice <= 19:
        raise SystemExit(f"emberswarm run: --record-nice {nice} is outside 0..19")
    return nice


def _read_stats(paths) -> list[dict]:
    """The stats files the children wrote (JSON), each that could be read; a missing or half-written one is
    left out."""
    out = []
    for p in paths:
        try:
            out.append(json.loads(Path(p).read_text()))
        except (OSError, ValueError):
            continue
    return out


def _agent_stats(logs: Path) -> dict:
    total = {"processes": 0, "drones": 0, "cpu_mission_s": 0.0, "actions": 0, "transitions_sent": 0,
             "policy_version_max": 0}
    for s in _read_stats(sorted(logs.glob("agent-*.stats.json"))):
        total["processes"] += 1
        total["drones"] += int(s.get("drones", 0))
        total["cpu_mission_s"] += float(s.get("cpu_mission_s", 0.0))
        total["actions"] += int(s.get("actions", 0))
        total["transitions_sent"] += int(s.get("transitions_sent", 0))
        total["policy_version_max"] = max(total["policy_version_max"], int(s.get("policy_version", 0)))
    return total


def _rejected_payloads(distributed: dict, out: Path, launcher: Counter[str] | None = None) -> dict:
    """The payloads refused by reason (protocol.envelope) over the mission's processes: the world's (in its
    summary), every agent's (logs/agent-*.stats.json), the trainer's (trainer_status.json) and this launcher's
    own (the status it reads for the progress bar)."""
    total: Counter[str] = Counter(distributed.get("rejected_payloads", {}))
    total.update(launcher or {})
    for s in _read_stats(sorted((out / "logs").glob("agent-*.stats.json")) + [out / "trainer_status.json"]):
        total.update(s.get("rejected_payloads", {}))
    return dict(sorted(total.items()))


def _world_died(world: Child, rc: int, bar) -> int:
    if bar is not None:
        bar.close()
    tick = bar.tick if bar is not None else 0
    print(f"emberswarm run: the world (pid {world.pid}) died with code {rc} at tick {tick}; every process "
          f"stopped; log: {world.log_path}", file=sys.stderr)
    return 1


class _Watch:
    """What `run` does when a child other than the world exits before the mission ended.

    agent     lost: its drones are reported; restarted with ``--restart-agents`` (its drones rejoin)
    trainer   restarted with ``--restart-agents`` (it resumes from DIR/trainer.pt); else the drones fly on
    recorder  restarted on DIR/mission.<k>.mcap; the gap (ticks without a recorder) is logged
    viewer    logged; the mission goes on
    A child that exits 0 has finished (agents and recorder do so at the end of the mission)."""

    def __init__(self, sup: Supervisor, out: Path, bar: _Bar, session, mission: str, *, restart_agents: bool,
                 max_restarts: int) -> None:
        self.sup, self.out, self.bar, self.session, self.mission = sup, out, bar, session, mission
        self.restart_agents, self.max_restarts = restart_agents, max_restarts
        self.deaths: list[dict] = []
        self.recordings = [out / "mission.mcap"]
        self.gaps: list[dict] = []

    def _say(self, msg: str) -> None:
        self.bar.bar.write(f"emberswarm run: {msg}", file=sys.stderr)

    def check(self, after_end: bool = False) -> None:
        for c in list(self.sup.children[1:]):
            rc = c.proc.poll()
            if rc is None or c.handled:
                continue
            c.handled = True
            if rc == 0:
                continue
            death = {"process": c.name, "role": c.role, "pid": c.pid, "code": rc, "tick": self.bar.tick,
                     "after_end": after_end, "restarted": False}
            if c.role == "agent":
                death["drones"] = _agent_ids(self.out / "logs" / f"{c.name}.stats.json")
            self.deaths.append(death)
            what = f"{c.name} (pid {c.pid}) died with code {rc} at tick {self.bar.tick}"
            if after_end:
                self._say(f"{what}, after the mission ended")
                continue
            if c.role == "recorder":
                self._restart_recorder(c, death, what)
            elif c.role in ("agent", "trainer") and self.restart_agents and c.restarts < self.max_restarts:
                self.sup.respawn(c)
                death["restarted"] = True
                self._say(f"{what}; restarted" + (" (its drones rejoin at the base)" if c.role == "agent" else ""))
            else:
                goes_on = {"agent": f"the mission goes on without drones {death.get('drones', '?')}",
                           "trainer": "the drones fly on with their last weights"}.get(c.role, "the mission goes on")
                self._say(f"{what}; {goes_on}")

    def _restart_recorder(self, c: Child, death: dict, what: str) -> None:
        if c.restarts >= self.max_restarts:
            self._say(f"{what}; not restarted again (--max-restarts): ticks from {self.bar.tick} are not recorded")
            self.gaps.append({"from_tick": self.bar.tick, "to_tick": None, "file": None})
            return
        path = self.out / f"mission.{c.restarts + 1}.mcap"
        args = list(c.args)
        args[args.index("--out") + 1] = str(path)
        new = self.sup.respawn(c, args)
        death["restarted"] = True
        wait_for_recorder(self.session, self.mission, new, timeout=30.0)
        gap = {"from_tick": death["tick"], "to_tick": self.bar.tick, "file": path.name}
        self.gaps.append(gap)
        self.recordings.append(path)
        self._say(f"{what}; restarted on {path.name}: ticks {gap['from_tick']}..{gap['to_tick']} are missing "
                  f"from the recording ({self.recordings[-2].name} keeps what it held: emberswarm record "
                  f"--recover, then --add-views)")

    def report(self, results: dict) -> None:
        """Add the deaths, restarts and lost drones to a summary.json's dict."""
        d = results.setdefault("distributed", {})
        lost = d.get("lost", [])
        first: dict[str, int] = {}
        for e in lost:
            first.setdefault(str(e["drone"]), int(e["tick"]))
        results["lost_drones"] = sorted({int(e["drone"]) for e in lost})
        results["lost_at_tick"] = first
        results["rejoins"] = int(d.get("rejoins", 0))
        d["process_deaths"] = self.deaths
        d["restarts"] = sum(1 for e in self.deaths if e["restarted"])
        if self.recordings[0].exists() or len(self.recordings) > 1:
            results["recording"] = {"files": [p.name for p in self.recordings], "gaps": self.gaps}


def _agent_ids(stats: Path) -> list[int]:
    """The drone ids an agent process flew (it writes them when it has joined)."""
    try:
        return [int(i) for i in json.loads(stats.read_text()).get("ids", [])]
    except (OSError, ValueError):
        return []
