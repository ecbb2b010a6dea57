"""deploy/: the image, the compose file and faults on a real Docker engine (issue 7).

The slow tests build (or reuse) the image with ``deploy/build.sh --if-changed`` (a local Debian base image
from ``deploy/base-image.sh`` when no registry answers; the image is tagged and rebuilt only when the files
it is built from change), then run small missions with docker-compose under a unique project name and
always ``down -v --remove-orphans`` in a ``finally``.  They skip only when there is no Docker engine or
no docker-compose.  Timings (build, time to first tick) are printed; run with ``-s`` to see them.
"""

from __future__ import annotations

import calendar
import json
import os
import re
import shutil
import subprocess
import threading
import time
import urllib.request
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
COMPOSE_FILE = DEPLOY / "compose.yaml"
IMAGE = "emberswarm:latest"
CONTAINER_UID = 10001


def _compose_cmd() -> list[str] | None:
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    return None


def _engine_reason() -> str | None:
    if not shutil.which("docker"):
        return "no docker CLI on this machine"
    r = subprocess.run(["docker", "info", "--format", "{{.ServerVersion}}"], capture_output=True, text=True)
    if r.returncode != 0:
        return f"no Docker engine reachable ({(r.stderr or r.stdout).strip()[:200]})"
    if _compose_cmd() is None:
        return "neither docker-compose nor the docker compose plugin is installed"
    return None


def _run(cmd: list[str], timeout: float = 120, check: bool = True, env: dict | None = None,
         cwd: Path = ROOT) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd)
    if check and r.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} -> {r.returncode}\n{r.stdout[-4000:]}\n{r.stderr[-4000:]}")
    return r


@pytest.fixture(scope="module")
def engine():
    reason = _engine_reason()
    if reason:
        pytest.skip(reason)
    return _compose_cmd()


@pytest.fixture(scope="module")
def image(engine, background_build):
    """emberswarm:latest, built only if missing or when its files changed (label emberswarm.context-hash)."""
    return _build(background_build, "core", [], IMAGE)


def _build(background_build, step: str, flags: list[str], tag: str) -> dict:
    """Wait for the background build of ``step`` (conftest.py), then check with ``build.sh --if-changed``
    (6 s when up to date; it builds here when no background build ran, or when that one failed)."""
    bg = background_build(step)
    t0 = time.monotonic()
    r = _run(["nice", "-n", "15", str(DEPLOY / "build.sh"), *flags, "--if-changed"], timeout=3000)
    took = time.monotonic() - t0
    cached = "up to date" in r.stderr
    if bg is not None:
        print(f"\n[deploy] image {tag}: background build {bg['seconds']:.0f} s (rc {bg['rc']}, log {bg['log']}); "
              f"check {'up to date' if cached else 'built'} in {took:.1f} s")
    else:
        print(f"\n[deploy] image {tag}: {'cached' if cached else 'built'} in {took:.1f} s")
    return {"seconds": took, "cached": cached, "background": bg}


class Project:
    """One docker-compose project (unique name) with its runs/ in a temporary folder, started the way the
    README says: after build.sh, nothing else."""

    def __init__(self, compose: list[str], tmp: Path, **env: str) -> None:
        self.name = "estest" + uuid.uuid4().hex[:8]
        self.compose = compose
        self.runs = tmp / "runs"
        self.runs.mkdir()  # as whoever runs the suite, mode 0755: no chmod, no keygen, no uid export.
        # build.sh (the `image` fixture) made the default key and deploy/.env; the containers run as us.
        self.env = {k: v for k, v in os.environ.items()
                    if k not in ("EMBERSWARM_UID", "EMBERSWARM_GID", "SIGNING_KEY_FILE")}
        self.env = {**self.env, "RUNS_DIR": str(self.runs),
                    "ROUTER_PUBLISH": "127.0.0.1:", "VIEWER_PUBLISH": "127.0.0.1:", "VIEWER_GRPC_PUBLISH": "127.0.0.1:",
                    "GRID": "80", "ALGO": "heuristic", "SEED": "3", **env}
        self.mission = self.env.get("MISSION", "main")

    def dc(self, *args: str, timeout: float = 180, check: bool = True) -> subprocess.CompletedProcess:
        return _run([*self.compose, "-p", self.name, "-f", str(COMPOSE_FILE), *args], timeout=timeout, check=check,
                    env=self.env)

    def container(self, service: str, index: int = 1) -> str:
        out = _run(["docker", "ps", "-aq", "--filter", f"label=com.docker.compose.project={self.name}",
                    "--filter", f"label=com.docker.compose.service={service}",
                    "--filter", f"label=com.docker.compose.container-number={index}"]).stdout.split()
        assert out, f"no container {service}#{index} in {self.name}"
        return out[0]

    def logs(self, container: str, timestamps: bool = False) -> str:
        r = _run(["docker", "logs", *(["-t"] if timestamps else []), container], check=False)
        return r.stdout + r.stderr

    def wait_log(self, container: str, pattern: str, count: int = 1, timeout: float = 60) -> list[str]:
        rx = re.compile(pattern)
        end = time.monotonic() + timeout
        while True:
            hits = [ln for ln in self.logs(container).splitlines() if rx.search(ln)]
            if len(hits) >= count:
                return hits
            if time.monotonic() > end:
                raise AssertionError(f"{pattern!r} x{count} not in the log of {container} within {timeout} s:\n"
                                     + self.logs(container)[-3000:])
            time.sleep(0.5)

    def down(self) -> None:
        self.dc("down", "-v", "--remove-orphans", "-t", "5", timeout=180, check=False)

    def leftovers(self) -> tuple[list[str], list[str]]:
        label = f"label=com.docker.compose.project={self.name}"
        cs = _run(["docker", "ps", "-aq", "--filter", label]).stdout.split()
        ns = _run(["docker", "network", "ls", "-q", "--filter", label]).stdout.split()
        return cs, ns


def _mcap_drone_frames(path: Path, mission: str) -> dict[int, int]:
    from mcap.reader import make_reader

    rx = re.compile(rf"^ember/{re.escape(mission)}/drone/(\d+)/down$")
    counts: dict[int, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None, "MCAP has no summary: the recorder did not finish the file"
        for _schema, channel, _message in reader.iter_messages():
            m = rx.match(channel.topic)
            if m:
                counts[int(m.group(1))] = counts.get(int(m.group(1)), 0) + 1
    return counts


# ------------------------------------------------------------------------------------------ fast checks


def test_compose_file_resolves_from_root_and_from_deploy(tmp_path):
    compose = _compose_cmd()
    if compose is None:
        pytest.skip("neither docker-compose nor the docker compose plugin is installed")
    key = tmp_path / "k"
    key.write_text("00" * 32)
    env = {**os.environ, "SIGNING_KEY_FILE": str(key)}
    env.pop("RUNS_DIR", None)
    a = _run([*compose, "-f", "deploy/compose.yaml", "config"], env=env, cwd=ROOT).stdout
    b = _run([*compose, "config"], env=env, cwd=DEPLOY).stdout
    assert a == b
    assert f"{ROOT / 'runs'}:/runs" in a  # runs/ at the repository root, both ways
    services = set(_run([*compose, "-f", "deploy/compose.yaml", "--profile", "train", "config", "--services"],
                        env=env).stdout.split())
    assert services == {"router", "world", "agent", "recorder", "viewer", "trainer", "mavlink"}
    gcs = _run([*compose, "-f", "deploy/compose.yaml", "--profile", "gcs", "config"], env=env).stdout
    assert "mavlink" in gcs and "tcpin:0.0.0.0:5760" in gcs
    # loopback only (docker-compose 1.x writes 127.0.0.1:5760:5760/tcp, Compose v2 a host_ip mapping)
    assert re.search(r"127\.0\.0\.1:5760:5760|host_ip: 127\.0\.0\.1[^-]*published: .?5760", gcs), gcs


def test_everyday_image_has_no_torch():
    """emberswarm:latest installs [project].dependencies only; torch is the `train` extra of the trainer image."""
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = {re.split(r"[<>=!~\[ ;]", d, maxsplit=1)[0].lower() for d in project["dependencies"]}
    assert "torch" not in names and any(d.startswith("torch") for d in project["optional-dependencies"]["train"])
    dockerfile = (DEPLOY / "Dockerfile").read_text()
    assert "ARG WITH_TORCH=0" in dockerfile and "if [ \"$WITH_TORCH\" = \"1\" ]" in dockerfile
    # torch is chosen after the dependencies' venv, so both images share every layer up to it
    assert dockerfile.index("COPY --from=build /opt/emberswarm") < dockerfile.index("ARG WITH_TORCH=0")
    # and its wheels never travel in the build context (build.sh serves them on loopback instead)
    assert "--exclude=deploy/wheels/train" in (DEPLOY / "build.sh").read_text()


# ------------------------------------------------------------------------------------------ slow checks


@pytest.fixture(scope="module")
def train_image(engine, background_build):
    """emberswarm:train (the image + torch, for the trainer), built only if missing or changed."""
    return _build(background_build, "train", ["--train"], "emberswarm:train")


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_image_build_is_cached(image):
    t0 = time.monotonic()
    r = _run([str(DEPLOY / "build.sh"), "--if-changed"], timeout=600)
    took = time.monotonic() - t0
    print(f"\n[deploy] warm build check: {took:.1f} s ({r.stderr.strip().splitlines()[-1]})")
    assert "up to date" in r.stderr
    assert took < 60
    user = _run(["docker", "image", "inspect", "-f", "{{.Config.User}} {{json .Config.Entrypoint}}", IMAGE]).stdout
    assert user.split()[0] == f"{CONTAINER_UID}:{CONTAINER_UID}" and '"emberswarm"' in user
    sizes = _run(["docker", "image", "ls", "--format", "{{.Repository}}:{{.Tag}} {{.Size}}", "emberswarm*"]).stdout
    print("[deploy] images:\n" + sizes)
    no_torch = _run(["docker", "run", "--rm", "--entrypoint", "python", IMAGE, "-c",
                     "import importlib.util, sys; sys.exit(importlib.util.find_spec('torch') is not None)"],
                    check=False)
    assert no_torch.returncode == 0, "emberswarm:latest has torch"


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_trainer_image_adds_torch_on_the_everyday_images_dependency_layers(image, train_image):
    """emberswarm:train = emberswarm:latest's layers up to the dependencies' venv, then torch in one layer:
    the venv is stored once, and torch's GBs are written once (no build-stage copy of them)."""
    def layers(tag: str) -> list[str]:
        return json.loads(_run(["docker", "image", "inspect", "-f", "{{json .RootFS.Layers}}", tag]).stdout)

    def sizes(tag: str) -> list[int]:  # newest first, as docker history lists them
        out = _run(["docker", "history", "--no-trunc", "--format", "{{.Size}}", "-H=false", tag]).stdout
        return [int(x) for x in out.split()]

    latest, train = layers(IMAGE), layers("emberswarm:train")
    base = layers(_run(["docker", "image", "inspect", "-f", '{{index .Config.Labels "emberswarm.base-image"}}',
                        IMAGE]).stdout.strip())
    shared = next(i for i, (a, b) in enumerate(zip(latest, train, strict=False)) if a != b)
    assert shared >= len(base) + 2  # the base image, the user, and the venv of the dependencies
    big = [s for s in sizes("emberswarm:train") if s > 1_000_000_000 and s not in sizes(IMAGE)]
    assert len(big) == 1, f"torch's GBs should be one layer: {sizes('emberswarm:train')}"
    has_torch = _run(["docker", "run", "--rm", "--entrypoint", "python", "emberswarm:train", "-c",
                     "import torch, trainer.dqn; print(torch.__version__)"], timeout=300)
    assert has_torch.stdout.strip()


class _GroundStation(threading.Thread):
    """pymavlink's mavutil on the `mavlink` service's published tcp 5760, from the moment it is published:
    the (system, component) pairs that sent a HEARTBEAT."""

    def __init__(self, project: Project, deadline_s: float) -> None:
        super().__init__(daemon=True)
        self.project, self.deadline = project, time.monotonic() + deadline_s
        self.seen: set[tuple[int, int]] = set()
        self.stop = threading.Event()

    def run(self) -> None:
        from pymavlink import mavutil

        conn = None
        while not self.stop.is_set() and time.monotonic() < self.deadline:
            if conn is None:
                r = self.project.dc("--profile", "gcs", "port", "mavlink", "5760", check=False, timeout=30)
                try:
                    port = int(r.stdout.strip().rsplit(":", 1)[1])
                    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255,
                                                      source_component=190, dialect="common", autoreconnect=True)
                except (ValueError, IndexError, OSError):
                    time.sleep(1.0)
                    continue
            try:
                m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            except OSError:  # the stack stopping at the mission's end (or not listening yet): connect again
                self._close(conn)
                conn = None
                time.sleep(1.0)
                continue
            if m is not None:
                self.seen.add((m.get_srcSystem(), m.get_srcComponent()))
        if conn is not None:
            self._close(conn)

    @staticmethod
    def _close(conn) -> None:
        # after a failed reconnect pymavlink has dropped its socket (port None), and close() would raise
        if getattr(conn, "port", None) is not None:
            conn.close()


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_compose_mission_writes_summary_and_mcap_and_shows_every_drone_to_a_ground_station(image, engine, tmp_path):
    """One stack for two checks (issue 13: deploy tests share a stack where they can). The newcomer's
    command, `up --abort-on-container-exit --exit-code-from world`, with --profile gcs: the mission ends
    with exit 0 and leaves summary.json and mission.mcap; meanwhile the `mavlink` service, published on
    loopback, shows a ground station (pymavlink's mavutil) a HEARTBEAT of every drone (component 1) and
    of the world (system 251, component 190)."""
    drones = 10
    p = Project(engine, tmp_path, MISSION="ci", DRONES=str(drones), AGENTS="5", DRONES_PER_AGENT="2", TICKS="400",
                SYNC="realtime", HZ="20", MAVLINK_PUBLISH="127.0.0.1:")
    gcs = _GroundStation(p, deadline_s=300)
    try:
        t0 = time.time()
        gcs.start()
        r = p.dc("--profile", "gcs", "up", "--abort-on-container-exit", "--exit-code-from", "world",
                 "router", "world", "agent", "recorder", "mavlink", timeout=600, check=False)
        took = time.time() - t0
        gcs.stop.set()
        gcs.join(10)
        assert r.returncode == 0, f"world exit {r.returncode}\n{r.stdout[-5000:]}\n{r.stderr[-3000:]}"
        world_log = p.logs(p.container("world"), timestamps=True)
        start = [ln for ln in world_log.splitlines() if f"starting with {drones} of {drones} drones" in ln]
        assert start, world_log[-3000:]
        stamp = start[0].split()[0]  # RFC 3339 with nanoseconds
        first_tick = calendar.timegm(time.strptime(stamp[:19], "%Y-%m-%dT%H:%M:%S")) + float("0." + stamp[20:29])
        print(f"\n[deploy] compose up -> first tick {first_tick - t0:.1f} s; whole mission {took:.1f} s")

        out = p.runs / "ci"
        summary = json.loads((out / "summary.json").read_text())
        assert summary["episodes"][0]["ticks"] == 400
        assert summary["distributed"]["drones_configured"] == drones
        assert summary["distributed"]["lost_drones"] == 0
        assert (out / "final.npz").is_file()
        frames = _mcap_drone_frames(out / "mission.mcap", "ci")
        assert sorted(frames) == list(range(1, drones + 1)), frames
        assert all(n >= 390 for n in frames.values()), frames
        # every drone's autopilot (component 1), and the world as a ground station (component 190: not one a
        # ground station takes for an autopilot)
        want = {(d, 1) for d in range(1, drones + 1)} | {(251, 190)}
        assert want <= gcs.seen, (gcs.seen, p.logs(p.container("mavlink"))[-3000:])
    finally:
        gcs.stop.set()
        p.down()
    assert p.leftovers() == ([], [])


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_compose_faults_network_loss_rejoin_and_world_restart(image, engine, tmp_path):
    """Realtime at 10 Hz so the mission lasts long enough to break things while it runs."""
    p = Project(engine, tmp_path, MISSION="faults", DRONES="10", AGENTS="5", DRONES_PER_AGENT="2", TICKS="450",
                SYNC="realtime", HZ="10", LEASE_MS="2000")
    try:
        p.dc("up", "-d", "router", "world", "agent", "recorder", "viewer", timeout=300)
        world = p.container("world")
        p.wait_log(world, r"starting with 10 of 10 drones", timeout=120)

        # The viewer serves the Rerun web viewer on the published port.
        port = p.dc("port", "viewer", "9090").stdout.strip().rsplit(":", 1)[1]
        end = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as resp:
                    assert resp.status == 200
                    break
            except OSError:
                if time.monotonic() > end:
                    raise
                time.sleep(1)

        # 1. Cut one agent container off the network: the world marks its drones lost, the mission goes on.
        agent = p.container("agent", 1)
        ids = [int(x) for x in re.search(r"flying drones \[([\d, ]+)\]", p.logs(agent)).group(1).split(",")]
        network = f"{p.name}_swarm"
        joins_before = len(re.findall(r"drone \d+ joined", p.logs(world)))
        t_cut = time.monotonic()
        _run(["docker", "network", "disconnect", network, agent])
        for i in ids:
            p.wait_log(world, rf"drone {i} lost at tick \d+", timeout=15)
        lost_after = time.monotonic() - t_cut
        print(f"\n[deploy] network cut -> drones {ids} lost after {lost_after:.1f} s")
        assert lost_after < 10
        time.sleep(2)
        assert _run(["docker", "inspect", "-f", "{{.State.Running}}", world]).stdout.strip() == "true"

        # 2. Reconnect: the agent joins again (new or the same ids, at the base).
        t_back = time.monotonic()
        _run(["docker", "network", "connect", network, agent])
        p.wait_log(world, r"drone \d+ joined", count=joins_before + len(ids), timeout=60)
        print(f"[deploy] reconnect -> rejoined after {time.monotonic() - t_back:.1f} s")

        # 3. Stop the world: agents stay up and wait; the restarted world starts the mission over (tick 0).
        _run(["docker", "stop", "-t", "10", world], timeout=60)
        time.sleep(3)
        for k in range(1, 6):
            c = p.container("agent", k)
            assert _run(["docker", "inspect", "-f", "{{.State.Running}}", c]).stdout.strip() == "true", p.logs(c)
        p.wait_log(agent, r"the world went away: joining again", timeout=30)
        t_restart = time.monotonic()
        _run(["docker", "start", world])
        p.wait_log(world, r"starting with 10 of 10 drones", count=2, timeout=120)
        print(f"[deploy] world restart -> new mission started after {time.monotonic() - t_restart:.1f} s")
        rc = _run(["docker", "wait", world], timeout=300).stdout.strip()
        assert rc == "0", p.logs(world)[-3000:]
        summary = json.loads((p.runs / "faults" / "summary.json").read_text())
        assert summary["episodes"][0]["ticks"] == 450
        assert summary["distributed"]["drones_alive_at_end"] == 10
    finally:
        p.down()
    assert p.leftovers() == ([], [])
    # The recorder was stopped by `down` (SIGTERM finishes the file): both missions are in it.
    frames = _mcap_drone_frames(p.runs / "faults" / "mission.mcap", "faults")
    assert sorted(frames) == list(range(1, 11))


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_agents_yaml_joins_a_router_published_by_another_project(image, engine, tmp_path):
    """The multi-host layout on one engine: project A (router, world, recorder, no agents) publishes the
    router on the docker0 address; project B runs only deploy/agents.yaml with ROUTER=tcp/<that>:<port>."""
    ipam = json.loads(_run(["docker", "network", "inspect", "bridge", "-f", "{{json .IPAM.Config}}"]).stdout)
    gw = ipam[0].get("Gateway") or ipam[0]["Subnet"].split("/")[0].rsplit(".", 1)[0] + ".1"  # docker0
    a = Project(engine, tmp_path, MISSION="multi", DRONES="4", AGENTS="0", TICKS="100", ROUTER_PUBLISH=f"{gw}:")
    (tmp_path / "b").mkdir()
    b = Project(engine, tmp_path / "b", MISSION="multi", AGENTS="2", DRONES_PER_AGENT="2")
    # the documented multi-host step: copy host A's key to host B
    key_b = tmp_path / "b" / "signing.key"
    shutil.copy2(DEPLOY / "secrets" / "signing.key", key_b)
    b.env["SIGNING_KEY_FILE"] = str(key_b)
    login_b = tmp_path / "b" / "drone.txt"  # and the drones' login to A's router
    shutil.copy2(DEPLOY / "secrets" / "zenoh" / "drone.txt", login_b)
    b.env["ZENOH_LOGIN_FILE"] = str(login_b)
    try:
        a.dc("up", "-d", "router", "world", "recorder", timeout=300)
        port = a.dc("port", "router", "7447").stdout.strip().rsplit(":", 1)[1]
        b.env.update(ROUTER=f"tcp/{gw}:{port}", ROUTER_PORT=port, CERTS_DIR=str(tmp_path / "certs"))
        _run([*b.compose, "-p", b.name, "-f", str(DEPLOY / "agents.yaml"), "up", "-d"], env=b.env, timeout=300)
        world = a.container("world")
        rc = _run(["docker", "wait", world], timeout=300).stdout.strip()
        assert rc == "0", a.logs(world)[-3000:]
        summary = json.loads((a.runs / "multi" / "summary.json").read_text())
        assert summary["distributed"]["drones_alive_at_end"] == 4
    finally:
        _run([*b.compose, "-p", b.name, "-f", str(DEPLOY / "agents.yaml"), "down", "-v", "--remove-orphans", "-t", "5"],
             env=b.env, check=False, timeout=180)
        a.down()
    assert a.leftovers() == ([], []) and b.leftovers() == ([], [])


# Run inside the image on the project's network: who the router lets put on trainer/policy, and a wrong password.
_ACL_PROBE = """
import json, os, time, zenoh
from protocol.acl import ENV_CREDENTIALS
from protocol.session import open_session
def login(path):
    os.environ[ENV_CREDENTIALS] = path
    return open_session("client", connect=["tcp/router:7447"], connect_timeout_ms=3000)  # the router is up
key, got = "ember/{mission}/trainer/policy", []
viewer = login("/z/viewer.txt")
sub = viewer.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes().decode()))
drone, trainer = login("/z/drone.txt"), login("/z/trainer.txt")
time.sleep(1.0)
drone.put(key, b"from-drone")
trainer.put(key, b"from-trainer")
time.sleep(2.0)
with open("/tmp/guess.txt", "w") as f:
    f.write("trainer:guessed\\n")
try:
    login("/tmp/guess.txt").close()
    refused = False
except zenoh.ZError:
    refused = True
print(json.dumps({{"got": got, "wrong_password_refused": refused}}))
for s in (drone, trainer, viewer):
    s.close()
"""


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_compose_router_refuses_the_wrong_identity_and_the_mission_flies(image, engine, tmp_path):
    """Issue 44: the router of `up` (logins made by build.sh) drops a put of the drones' identity on the
    trainer's key and refuses a wrong password, while the mission flies to its end."""
    p = Project(engine, tmp_path, MISSION="acl", DRONES="4", AGENTS="2", DRONES_PER_AGENT="2", TICKS="150",
                SYNC="realtime", HZ="10")
    try:
        p.dc("up", "-d", "router", "world", "agent", "recorder", timeout=300)
        world = p.container("world")
        p.wait_log(world, "starting with 4 of 4 drones", timeout=120)
        probe = _run(["docker", "run", "--rm", "--network", f"{p.name}_swarm", "--user",
                      f"{os.getuid()}:{os.getgid()}", "-v", f"{DEPLOY / 'secrets' / 'zenoh'}:/z:ro", "--entrypoint",
                      "python", IMAGE, "-c", _ACL_PROBE.format(mission="acl")], timeout=120)
        seen = json.loads(probe.stdout.strip().splitlines()[-1])
        assert seen == {"got": ["from-trainer"], "wrong_password_refused": True}, probe.stdout + probe.stderr
        rc = _run(["docker", "wait", world], timeout=300).stdout.strip()
        assert rc == "0", p.logs(world)[-3000:]
        assert "each role puts only on its own keys" in p.logs(p.container("router"))
        summary = json.loads((p.runs / "acl" / "summary.json").read_text())
        assert summary["episodes"][0]["ticks"] == 150 and summary["distributed"]["lost_drones"] == 0
        assert summary["distributed"]["payloads_signed"] and summary["distributed"]["rejected_total"] == 0
    finally:
        p.down()
    assert p.leftovers() == ([], [])


SMALL_TRAIN = (Path(__file__).resolve().parents[1] / "small_train.toml").read_text()


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_compose_train_profile_learns_online(image, train_image, engine, tmp_path):
    """--profile train: the trainer container (torch) learns from the agents' transitions and the agents
    fly its weights (the image ships no policy file, so every action of hg comes from the trainer)."""
    p = Project(engine, tmp_path, MISSION="train", DRONES="4", AGENTS="2", DRONES_PER_AGENT="2", TICKS="300",
                ALGO="hg", SYNC="realtime", HZ="15", CONFIG="/runs/train.toml")
    scen = p.runs / "train.toml"
    scen.write_text(SMALL_TRAIN)
    scen.chmod(0o644)
    try:
        r = p.dc("--profile", "train", "up", "--abort-on-container-exit", "--exit-code-from", "world",
                 "router", "world", "agent", "recorder", "trainer", timeout=900, check=False)
        assert r.returncode == 0, f"world exit {r.returncode}\n{r.stdout[-5000:]}\n{r.stderr[-3000:]}"
        summary = json.loads((p.runs / "train" / "summary.json").read_text())
        assert summary["episodes"][0]["ticks"] == 300
        assert summary["distributed"]["policy_version_max"] > 1  # the agents flew newer and newer weights
        trainer_log = p.logs(p.container("trainer"))
        assert (p.runs / "train" / "trainer" / "policy.safetensors").is_file(), trainer_log[-3000:]
    finally:
        p.down()
    assert p.leftovers() == ([], [])


def test_prepare_makes_compose_need_nothing_else(tmp_path):
    """deploy/prepare.sh (run by build.sh) in a copy of the repository's layout: runs/, a key readable by
    its owner only and kept on the next call, deploy/.env naming us; compose then runs the containers as us."""
    compose = _compose_cmd()
    if compose is None:
        pytest.skip("neither docker-compose nor the docker compose plugin is installed")
    dep = tmp_path / "deploy"
    dep.mkdir()
    for f in ("prepare.sh", "keygen.sh", "compose.yaml"):
        shutil.copy2(DEPLOY / f, dep / f)
    _run(["sh", str(dep / "prepare.sh")], cwd=tmp_path)
    key = dep / "secrets" / "signing.key"
    st = key.stat()
    assert (tmp_path / "runs").is_dir() and st.st_uid == os.getuid() and st.st_mode & 0o777 == 0o600
    assert re.fullmatch(r"[0-9a-f]{64}\n", key.read_text())
    logins = dep / "secrets" / "zenoh"
    from protocol.keys import ROLES

    assert sorted(f.name for f in logins.iterdir()) == sorted([*(f"{r}.txt" for r in ROLES), "router.txt"])
    assert all(f.stat().st_mode & 0o777 == 0o600 for f in logins.iterdir())
    router = (logins / "router.txt").read_text()
    assert router == "".join((logins / f"{r}.txt").read_text() for r in ROLES)  # the dictionary: every login
    assert len({ln.split(":")[1] for ln in router.splitlines()}) == len(ROLES)  # a password of its own each
    first = key.read_text()
    _run(["sh", str(dep / "prepare.sh")], cwd=tmp_path)
    assert key.read_text() == first and (logins / "router.txt").read_text() == router  # made once, kept
    env = {k: v for k, v in os.environ.items() if k not in ("EMBERSWARM_UID", "EMBERSWARM_GID", "SIGNING_KEY_FILE")}
    config = _run([*compose, "-f", str(dep / "compose.yaml"), "config"], env=env, cwd=tmp_path).stdout
    users = set(re.findall(r"user: '?([0-9]+:[0-9]+)'?", config))
    assert users == {f"{os.getuid()}:{os.getgid()}"}, users
    assert str(key) in config  # the secret is the generated key
    # a deploy/.env of the user's own is left alone
    (dep / ".env").write_text("EMBERSWARM_UID=4242\nEMBERSWARM_GID=4242\n")
    _run(["sh", str(dep / "prepare.sh")], cwd=tmp_path)
    assert (dep / ".env").read_text().startswith("EMBERSWARM_UID=4242")
