#!/bin/sh
# Build the EmberSwarm images from a filtered build context (only what the image needs: no .venv, runs/,
# .git), so it works without a .dockerignore and with the classic builder of Docker 20.10.
#
#   deploy/build.sh                  emberswarm:latest (router, world, agent, recorder, viewer; no torch)
#   deploy/build.sh --train          emberswarm:train  (the same + torch, for the trainer)
#   deploy/build.sh --if-changed     skip when the image exists and was built from the same files
#   deploy/build.sh --download-wheels  download the wheels again even when the wheel cache is current
#   deploy/build.sh --no-wheels      skip the wheels: the build container installs from the index itself
#
# By default the host first `pip download`s every wheel the image needs (Linux x86_64, CPython 3.11,
# whatever the host is) into a machine-wide cache (EMBERSWARM_WHEEL_CACHE, default
# ~/.cache/emberswarm/wheels), links them into deploy/wheels, and the image installs from there with
# --no-index. The host's pip is the one that works here (its proxy and certificates); a build container
# often cannot reach the index (no network, or a TLS-intercepting proxy whose CA only the host trusts).
# A .stamp per folder records which constraints.txt + dependency list the wheels were downloaded for, so
# this runs once per machine, not once per clone.
#
# It first runs deploy/prepare.sh, so that `docker-compose -f deploy/compose.yaml up` needs nothing else:
# runs/, the signing key (generated once, kept) and deploy/.env (the containers run as the user who ran
# build.sh, the owner of that key and of runs/).
#
# Environment:
#   BASE_IMAGE   base image; default: emberswarm/base:bookworm if it exists, else python:3.11-slim if it
#                exists or can be pulled, else deploy/base-image.sh builds emberswarm/base:bookworm
#   IMAGE        tag (default emberswarm:latest, or emberswarm:train with --train)
#   TORCH_INDEX_URL, PIP_INDEX_URL   passed on as build args
#   PIP          pip that downloads the wheels (default: .venv/bin/pip if present, else python3 -m pip)
#   BUILD_CPU_SHARES  CPU share of the build steps (docker build --cpu-shares; Docker's default is 1024):
#                the test suite builds in the background with 2, so that its other tests keep the CPU
#   EMBERSWARM_WHEEL_PORT  loopback port on which --train serves torch's wheels to the build (default 47448).
#                Keep it fixed: it is part of the torch layer's build cache key.
#
# torch's wheels (GBs) never enter the build context: for --train this script serves the wheel cache's
# train/ folder on 127.0.0.1 while `docker build --network host` runs, and the image's one torch layer
# installs from there (deploy/Dockerfile, TORCH_WHEELS_URL). That spares a 3 GB context tar, its copy into
# the engine and a COPY layer of it.
set -eu
cd "$(dirname "$0")/.."
TRAIN=0; IF_CHANGED=0; DOWNLOAD=auto
for a in "$@"; do
    case "$a" in
        --train) TRAIN=1 ;;
        --if-changed) IF_CHANGED=1 ;;
        --download-wheels) DOWNLOAD=1 ;;
        --no-wheels) DOWNLOAD=0 ;;
        -h|--help) sed -n '2,/^set -eu/{/^#/p}' "$0"; exit 0 ;;
        *) echo "build.sh: unknown option $a" >&2; exit 2 ;;
    esac
done
if [ "$TRAIN" = 1 ]; then IMAGE="${IMAGE:-emberswarm:train}"; else IMAGE="${IMAGE:-emberswarm:latest}"; fi

deploy/prepare.sh

# The wheels live in a cache shared by every clone on this machine (a fresh clone downloads nothing), and
# are hard-linked (else copied) into deploy/wheels/, the build context's copy.
WHEEL_CACHE="${EMBERSWARM_WHEEL_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/emberswarm/wheels}"

# link_wheels CACHE DIR: DIR holds exactly CACHE's wheels and stamp.
link_wheels() {
    if [ "$(cat "$2/.stamp" 2>/dev/null || true)" = "$(cat "$1/.stamp")" ]; then return 0; fi
    mkdir -p "$2"
    find "$2" -maxdepth 1 -name '*.whl' -delete
    for f in "$1"/*.whl; do ln -f "$f" "$2/" 2>/dev/null || cp -f "$f" "$2/"; done
    cp -f "$1/.stamp" "$2/.stamp"
}

# download_wheels DIR EXTRA...: the wheels of the project's dependencies (or of the named extras) into DIR.
download_wheels() {
    dir=$1; shift
    deps=$(python3 -c "import sys, tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; d = [x for e in sys.argv[1:] for x in p['optional-dependencies'][e]] if sys.argv[1:] else p['dependencies']; print(' '.join(repr(x) for x in d))" "$@")
    want=$( { cat constraints.txt; echo "$deps"; } | sha256sum | cut -c1-16)
    if [ "$DOWNLOAD" = auto ] && [ "$(cat "$dir/.stamp" 2>/dev/null || true)" = "$want" ]; then return 0; fi
    if [ -z "${PIP:-}" ]; then if [ -x .venv/bin/pip ]; then PIP=.venv/bin/pip; else PIP="python3 -m pip"; fi; fi
    echo "build.sh: downloading wheels into $dir ($PIP)" >&2
    mkdir -p "$dir"
    # The image's platform, not the host's: CPython 3.11 on glibc <= 2.36 (bookworm). pip matches each
    # --platform exactly, so every manylinux level a wheel may carry is named, the legacy aliases too.
    platforms="--platform manylinux2014_x86_64 --platform manylinux2010_x86_64 --platform manylinux1_x86_64"
    for v in 36 35 34 33 32 31 30 29 28 27 26 25 24 23 22 21 20 19 18 17 12 5; do
        platforms="$platforms --platform manylinux_2_${v}_x86_64"
    done
    eval "$PIP download -q -d $dir -c constraints.txt --only-binary=:all: $platforms \
        --python-version 3.11 --implementation cp --abi cp311 $deps 'setuptools>=68' wheel" >&2
    echo "$want" > "$dir/.stamp"
}
if [ "$DOWNLOAD" != 0 ]; then
    # a checkout that downloaded before the cache existed seeds it
    if [ ! -e "$WHEEL_CACHE/core/.stamp" ] && [ -e deploy/wheels/.stamp ]; then link_wheels deploy/wheels "$WHEEL_CACHE/core"; fi
    if [ "$TRAIN" = 1 ] && [ ! -e "$WHEEL_CACHE/train/.stamp" ] && [ -e deploy/wheels/train/.stamp ]; then
        link_wheels deploy/wheels/train "$WHEEL_CACHE/train"
    fi
    download_wheels "$WHEEL_CACHE/core"
    link_wheels "$WHEEL_CACHE/core" deploy/wheels
    if [ "$TRAIN" = 1 ]; then
        download_wheels "$WHEEL_CACHE/train" train
    fi
fi

if [ -z "${BASE_IMAGE:-}" ]; then
    if docker image inspect emberswarm/base:bookworm >/dev/null 2>&1; then BASE_IMAGE=emberswarm/base:bookworm
    elif docker image inspect python:3.11-slim >/dev/null 2>&1; then BASE_IMAGE=python:3.11-slim
    elif timeout 60 docker pull -q python:3.11-slim >/dev/null 2>&1; then BASE_IMAGE=python:3.11-slim
    else
        echo "build.sh: no registry reachable: building the base image from Debian packages" >&2
        deploy/base-image.sh emberswarm/base:bookworm >&2
        BASE_IMAGE=emberswarm/base:bookworm
    fi
fi

CTX=$(mktemp /tmp/emberswarm-ctx.XXXXXX.tar)
SERVER=""
cleanup() { rm -f "$CTX"; if [ -n "$SERVER" ]; then kill "$SERVER" 2>/dev/null || true; fi; }
trap cleanup EXIT
trap 'exit 130' INT TERM
FILES="pyproject.toml constraints.txt README.md core emberswarm world agent trainer protocol comms recording nodes scenarios deploy/Dockerfile deploy/healthcheck.sh"
if [ "$DOWNLOAD" != 0 ] && ls deploy/wheels/*.whl >/dev/null 2>&1; then FILES="$FILES deploy/wheels"; fi
# Deterministic tar (sorted names, fixed owner and mtime): its hash says whether anything changed.
# deploy/wheels/train is a leftover of checkouts whose build sent torch's wheels in the context.
# shellcheck disable=SC2086
tar -cf "$CTX" --sort=name --mtime=@0 --owner=0 --group=0 --numeric-owner --exclude=deploy/wheels/train \
    --exclude=__pycache__ --exclude='*.pyc' --exclude='*.egg-info' --exclude=protocol/_generated $FILES
TORCH_WHEELS=""
if [ "$TRAIN" = 1 ] && [ "$DOWNLOAD" != 0 ]; then TORCH_WHEELS="$WHEEL_CACHE/train"; fi
BASE_ID=$(docker image inspect -f '{{.Id}}' "$BASE_IMAGE" 2>/dev/null || echo "$BASE_IMAGE")
HASH=$( { sha256sum < "$CTX"; echo "$BASE_ID $TRAIN ${TORCH_INDEX_URL:-} ${PIP_INDEX_URL:-}";
          if [ -n "$TORCH_WHEELS" ]; then cat "$TORCH_WHEELS/.stamp"; fi; } | sha256sum | cut -c1-16)

if [ "$IF_CHANGED" = 1 ] && [ "$(docker image inspect -f '{{index .Config.Labels "emberswarm.context-hash"}}' "$IMAGE" 2>/dev/null || true)" = "$HASH" ]; then
    echo "build.sh: $IMAGE is up to date ($HASH)" >&2
    exit 0
fi
echo "build.sh: building $IMAGE from $BASE_IMAGE (torch=$TRAIN, context $HASH)" >&2
NETWORK=""; TORCH_WHEELS_URL=""
if [ -n "$TORCH_WHEELS" ]; then
    PORT="${EMBERSWARM_WHEEL_PORT:-47448}"
    python3 -c 'import functools, http.server, sys
quiet = type("Quiet", (http.server.SimpleHTTPRequestHandler,), {"log_message": lambda *a: None})
handler = functools.partial(quiet, directory=sys.argv[1])
http.server.ThreadingHTTPServer(("127.0.0.1", int(sys.argv[2])), handler).serve_forever()' "$TORCH_WHEELS" "$PORT" &
    SERVER=$!
    i=0
    until python3 -c 'import socket, sys; socket.create_connection(("127.0.0.1", int(sys.argv[1])), 1).close()' "$PORT" 2>/dev/null; do
        i=$((i + 1))
        if ! kill -0 "$SERVER" 2>/dev/null || [ "$i" -ge 100 ]; then
            echo "build.sh: cannot serve the wheels on 127.0.0.1:$PORT (in use?): set EMBERSWARM_WHEEL_PORT" >&2
            exit 1
        fi
        sleep 0.1
    done
    NETWORK="--network host"; TORCH_WHEELS_URL="http://127.0.0.1:$PORT/"
fi
# shellcheck disable=SC2086
docker build -f deploy/Dockerfile -t "$IMAGE" ${BUILD_CPU_SHARES:+--cpu-shares "$BUILD_CPU_SHARES"} $NETWORK \
    --build-arg BASE_IMAGE="$BASE_IMAGE" --build-arg WITH_TORCH="$TRAIN" --build-arg TORCH_WHEELS_URL="$TORCH_WHEELS_URL" \
    --build-arg TORCH_INDEX_URL="${TORCH_INDEX_URL:-}" --build-arg PIP_INDEX_URL="${PIP_INDEX_URL:-}" \
    --label emberswarm.context-hash="$HASH" --label emberswarm.base-image="$BASE_IMAGE" - < "$CTX"
docker image ls "$IMAGE"
