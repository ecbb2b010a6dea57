# EmberSwarm on one Docker host: router, world, agents, recorder, viewer (+ trainer with --profile train).
#
#   deploy/build.sh                                     # the image (emberswarm:latest); --train for emberswarm:train
#   docker-compose -f deploy/compose.yaml up --abort-on-container-exit --exit-code-from world
#   (or, from deploy/: docker-compose up ...; Compose 1.29 and v2 both find compose.yaml by default)
#
# build.sh (through deploy/prepare.sh) also made runs/, the signing key deploy/secrets/signing.key, the router's
# logins deploy/secrets/zenoh/ (one per role; keygen.sh --zenoh; both made once and kept) and deploy/.env,
# which Compose 1.28+ and v2 read from this folder: the containers run as the user
# who ran build.sh (EMBERSWARM_UID/GID; without deploy/.env, 10001), the owner of the key and of runs/.
# Output: runs/<MISSION>/summary.json, final.npz, mission.mcap at the repository root (RUNS_DIR).
# Live view: http://127.0.0.1:9090/?url=rerun%2Bhttp://127.0.0.1:9876/proxy
#
# Mission size: DRONES (50) = AGENTS (replicas, 2) x DRONES_PER_AGENT (25); TICKS (600), GRID (300), ALGO
# (heuristic), SEED (0), MISSION (main), SYNC (lockstep) / HZ (10), LEASE_MS (2000); LINK (empty = a perfect
# shared map; e.g. LINK=mode=gossip,loss=0.3: the link model of docs/COMMS.md), CONFIG (a scenario TOML
# inside the container: /scenarios/*.toml of the image, or one put in runs/ as /runs/NAME.toml).
# Ports: ROUTER_PUBLISH (127.0.0.1:7447; 0.0.0.0:7447 for agents on other hosts), VIEWER_PUBLISH
# (127.0.0.1:9090), VIEWER_GRPC_PUBLISH (127.0.0.1:9876); "127.0.0.1:" picks a free host port.
# The world exits 0 after the mission's last tick; agents run with --stay (they wait for the next mission
# and rejoin a restarted world), so the world's exit is the mission's end.
#
# Compatibility: only features that both docker-compose 1.29 (Compose v1, compose-spec format, no
# `version:` key) and Compose v2 understand: depends_on conditions (service_started/service_healthy),
# healthcheck, restart, init, profiles, file secrets (bind-mounted under /run/secrets), `scale`,
# ${VAR:-default} interpolation, x- extension fields with YAML anchors (`deploy.replicas` would work in
# both too; `scale` is used). Not used: depends_on `restart:`/`required:`, healthcheck start_interval
# (Engine 25+), `develop`, `include`, `!reset`.

x-emberswarm: &emberswarm
  image: ${EMBERSWARM_IMAGE:-emberswarm:latest}
  build: &build
    context: ..
    dockerfile: deploy/Dockerfile
    args:
      BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
  init: true
  user: "${EMBERSWARM_UID:-10001}:${EMBERSWARM_GID:-10001}"
  environment: &env
    EMBERSWARM_SIGNING_KEY_FILE: /run/secrets/signing_key
    OPENBLAS_NUM_THREADS: "1"
    OMP_NUM_THREADS: "1"
  secrets: [signing_key]
  networks: [swarm]
  stop_grace_period: 15s

x-client-health: &client-health
  # connected to the router (an established TCP connection to port 7447)
  test: ["CMD", "emberswarm-health", "connected", "7447"]
  interval: 2s
  timeout: 2s
  retries: 30

services:
  router:
    <<: *emberswarm
    environment: {<<: *env, EMBERSWARM_ZENOH_CREDENTIALS: /run/secrets/zenoh_router}
    secrets: [signing_key, zenoh_router]
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["${ROUTER_PUBLISH:-127.0.0.1:7447}:7447"]
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "emberswarm-health", "listen", "7447"]
      interval: 2s
      timeout: 2s
      retries: 30

  world:
    <<: *emberswarm
    environment: {<<: *env, EMBERSWARM_ZENOH_CREDENTIALS: /run/secrets/zenoh_world}
    secrets: [signing_key, zenoh_world]
    command: ["world", "--mode", "client", "--connect", "tcp/router:7447", "--mission", "${MISSION:-main}",
              "--drones", "${DRONES:-50}", "--ticks", "${TICKS:-600}", "--grid", "${GRID:-300}",
              "--algo", "${ALGO:-heuristic}", "--seed", "${SEED:-0}", "--sync", "${SYNC:-lockstep}",
              "--hz", "${HZ:-10}", "--start-timeout", "${START_TIMEOUT:-120}", "--lease-ms", "${LEASE_MS:-2000}",
              "--link", "${LINK:-}", "--config", "${CONFIG:-/scenarios/default.toml}", "--out", "/runs/${MISSION:-main}"]
    volumes: ["${RUNS_DIR:-../runs}:/runs"]
    # on-failure: a crash restarts it; exit 0 (mission done) and `docker stop` do not.
    restart: on-failure
    healthcheck: *client-health
    depends_on:
      router: {condition: service_healthy}
      recorder: {condition: service_healthy}

  agent:
    <<: *emberswarm
    environment: {<<: *env, EMBERSWARM_ZENOH_CREDENTIALS: /run/secrets/zenoh_drone}
    secrets: [signing_key, zenoh_drone]
    command: ["agent", "--mode", "client", "--connect", "tcp/router:7447", "--mission", "${MISSION:-main}",
              "--count", "${DRONES_PER_AGENT:-25}", "--lease-ms", "${LEASE_MS:-2000}", "--stay"]
    # N agent containers; no per-container id: the world hands ids out on join.
    scale: ${AGENTS:-2}
    restart: on-failure
    healthcheck: *client-health
    depends_on:
      router: {condition: service_healthy}
      recorder: {condition: service_healthy}

  recorder:
    <<: *emberswarm
    environment: {<<: *env, EMBERSWARM_ZENOH_CREDENTIALS: /run/secrets/zenoh_viewer}
    secrets: [signing_key, zenoh_viewer]
    # Records until stopped (SIGTERM finishes the file); add --stop-at-end through RECORD_FLAGS to stop
    # after the mission's last tick instead.
    command: ["record", "--mode", "client", "--connect", "tcp/router:7447", "--mission", "${MISSION:-main}",
              "--out", "/runs/${MISSION:-main}/mission.mcap"]
    volumes: ["${RUNS_DIR:-../runs}:/runs"]
    restart: on-failure
    healthcheck:
      # the file is open (header written) and the session is up: it is subscribed
      test: ["CMD-SHELL", "emberswarm-health file /runs/${MISSION:-main}/mission.mcap && emberswarm-health connected 7447"]
      interval: 2s
      timeout: 2s
      retries: 30
    depends_on:
      router: {condition: service_healthy}

  viewer:
    <<: *emberswarm
    environment: {<<: *env, EMBERSWARM_ZENOH_CREDENTIALS: /run/secrets/zenoh_viewer}
    secrets: [signing_key, zenoh_viewer]
    command: ["view", "--mode", "client", "--connect", "tcp/router:7447", "--mission", "${MISSION:-main}",
              "--web", "--bind", "0.0.0.0", "--port", "9090", "--grpc-port", "9876"]
    # the browser loads the viewer from 9090 and streams from the gRPC proxy on 9876
    ports: ["${VIEWER_PUBLISH:-127.0.0.1:9090}:9090", "${VIEWER_GRPC_PUBLISH:-127.0.0.1:9876}:9876"]
    restart: unless-stopped
    healthcheck: *client-health
    depends_on:
      router: {condition: service_healthy}

  mavlink:
    <<: *emberswarm
    environment: {<<: *env, EMBERSWARM_ZENOH_CREDENTIALS: /run/secrets/zenoh_gcs}
    secrets: [signing_key, zenoh_gcs]
    # The drones as MAVLink vehicles (docs/MAVLINK.md) for a ground station on this host: it connects to
    # tcp:127.0.0.1:5760 (MAVProxy: --master tcp:127.0.0.1:5760), published on loopback only by default.
    command: ["mavlink", "--mode", "client", "--connect", "tcp/router:7447", "--mission", "${MISSION:-main}",
              "--out", "tcpin:0.0.0.0:5760", "--rate", "${MAVLINK_RATE:-2}"]
    ports: ["${MAVLINK_PUBLISH:-127.0.0.1:5760}:5760"]
    restart: unless-stopped
    healthcheck: *client-health
    depends_on:
      router: {condition: service_healthy}
    profiles: ["gcs", "all"]

  trainer:
    <<: *emberswarm
    environment: {<<: *env, EMBERSWARM_ZENOH_CREDENTIALS: /run/secrets/zenoh_trainer}
    secrets: [signing_key, zenoh_trainer]
    image: ${EMBERSWARM_TRAIN_IMAGE:-emberswarm:train}
    build:
      <<: *build
      args:
        BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
        WITH_TORCH: "1"
        TORCH_INDEX_URL: ${TORCH_INDEX_URL:-}
    command: ["trainer", "--mode", "client", "--connect", "tcp/router:7447", "--mission", "${MISSION:-main}",
              "--lease-ms", "${LEASE_MS:-2000}", "--threads", "${TRAINER_THREADS:-1}", "--out", "/runs/${MISSION:-main}/trainer"]
    volumes: ["${RUNS_DIR:-../runs}:/runs"]
    restart: on-failure
    healthcheck: *client-health
    depends_on:
      router: {condition: service_healthy}
    profiles: ["train", "all"]

networks:
  swarm: {}

# Each process logs in to the router as its role (EMBERSWARM_ZENOH_CREDENTIALS, protocol/acl.py), and the router
# lets a role put, answer and declare tokens only on its own keys. ZENOH_CREDENTIALS_DIR (default ./secrets/zenoh,
# made by keygen.sh --zenoh) holds one file per role and router.txt; empty files switch both off.
secrets:
  signing_key:
    file: ${SIGNING_KEY_FILE:-./secrets/signing.key}
  zenoh_router:
    file: ${ZENOH_CREDENTIALS_DIR:-./secrets/zenoh}/router.txt
  zenoh_world:
    file: ${ZENOH_CREDENTIALS_DIR:-./secrets/zenoh}/world.txt
  zenoh_drone:
    file: ${ZENOH_CREDENTIALS_DIR:-./secrets/zenoh}/drone.txt
  zenoh_trainer:
    file: ${ZENOH_CREDENTIALS_DIR:-./secrets/zenoh}/trainer.txt
  zenoh_gcs:
    file: ${ZENOH_CREDENTIALS_DIR:-./secrets/zenoh}/gcs.txt
  zenoh_viewer:
    file: ${ZENOH_CREDENTIALS_DIR:-./secrets/zenoh}/viewer.txt
