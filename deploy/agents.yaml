# Drone agents only, for the hosts that fly drones of a mission whose router runs elsewhere (host A).
#
#   ROUTER=tcp/A:7447 AGENTS=1 DRONES_PER_AGENT=25 docker-compose -f deploy/agents.yaml up -d
#   docker-compose -f deploy/agents.yaml logs -f ; docker-compose -f deploy/agents.yaml down
#
# The image must exist on this host (deploy/build.sh, or `docker save emberswarm:latest | ssh B docker load`),
# and so must the mission's signing key (SIGNING_KEY_FILE, default deploy/secrets/signing.key: the same file
# on every host) and, when host A's router checks logins, the drones' login (ZENOH_LOGIN_FILE, default
# deploy/secrets/zenoh/drone.txt, copied from A; an empty file logs in as nobody). ROUTER is any Zenoh endpoint, also tls/A:7447#root_ca_certificate_file=/certs/ca.pem
# (mount the CA with CERTS_DIR, see deploy/README.md). The same compatibility rules as compose.yaml hold
# (docker-compose 1.29 and Compose v2).
services:
  agent:
    image: ${EMBERSWARM_IMAGE:-emberswarm:latest}
    init: true
    user: "${EMBERSWARM_UID:-10001}:${EMBERSWARM_GID:-10001}"
    command: ["agent", "--mode", "client", "--connect", "${ROUTER:?set ROUTER=tcp/HOST:7447}", "--mission", "${MISSION:-main}",
              "--count", "${DRONES_PER_AGENT:-25}", "--lease-ms", "${LEASE_MS:-2000}", "--stay"]
    scale: ${AGENTS:-1}
    environment:
      EMBERSWARM_SIGNING_KEY_FILE: /run/secrets/signing_key
      EMBERSWARM_ZENOH_CREDENTIALS: /run/secrets/zenoh_drone
      OPENBLAS_NUM_THREADS: "1"
      OMP_NUM_THREADS: "1"
    secrets: [signing_key, zenoh_drone]
    volumes: ["${CERTS_DIR:-./certs}:/certs:ro"]
    restart: on-failure
    stop_grace_period: 15s
    healthcheck:
      test: ["CMD", "emberswarm-health", "connected", "${ROUTER_PORT:-7447}"]
      interval: 5s
      timeout: 2s
      retries: 30

secrets:
  signing_key:
    file: ${SIGNING_KEY_FILE:-./secrets/signing.key}
  zenoh_drone:
    file: ${ZENOH_LOGIN_FILE:-./secrets/zenoh/drone.txt}
