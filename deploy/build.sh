#!/bin/sh
# Build the EmberSwarm images from a filtered build context (only what the image needs: no .venv, runs/,
# .git), so it works without a .dockerignore and with the classic builder of Docker 20.10.
#
#   deploy/build.sh                  emberswarm:latest (router, world, agent, recorder, viewer; no torch)
#   deploy/build.sh --train          emberswarm:train  (the same + torch, for the trainer)
#   deploy/build.sh --if-changed     skip when the image exists and was built from the same files
#   deploy/build.sh --download-wheels  first `pip download` every wheel into deploy/wheels (hosts whose
#                                    containers cannot reach PyPI, e.g. behind a TLS-intercepting proxy;
#                                    the host must be Linux x86_64 with Python 3.11, like the image)
#
# Environment:
#   BASE_IMAGE   base image; default: emberswarm/base:bookworm if it exists, else python:3.11-slim if it
#                exists or can be pulled, else deploy/base-image.sh builds emberswarm/base:bookworm
#   IMAGE        tag (default emberswarm:latest, or emberswarm:train with --train)
#   TORCH_INDEX_URL, PIP_INDEX_URL   passed on as build args
#   PIP          pip used by --download-wheels (default: .venv/bin/pip if present, else python3 -m pip)
set -eu
cd "$(dirname "$0")/.."
TRAIN=0; IF_CHANGED=0; DOWNLOAD=0
for a in "$@"; do
    case "$a" in
        --train) TRAIN=1 ;;
        --if-changed) IF_CHANGED=1 ;;
        --download-wheels) DOWNLOAD=1 ;;
        -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
        *) echo "build.sh: unknown option $a" >&2; exit 2 ;;
    esac
done
if [ "$TRAIN" = 1 ]; then IMAGE="${IMAGE:-emberswarm:train}"; else IMAGE="${IMAGE:-emberswarm:latest}"; fi

if [ "$DOWNLOAD" = 1 ]; then
    if [ -z "${PIP:-}" ]; then if [ -x .venv/bin/pip ]; then PIP=.venv/bin/pip; else PIP="python3 -m pip"; fi; fi
    DEPS=$(python3 -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; d = p['dependencies'] + (p['optional-dependencies']['train'] if $TRAIN else []); print(' '.join(repr(x) for x in d))")
    eval "$PIP download -d deploy/wheels -c constraints.txt --only-binary=:all: $DEPS 'setuptools>=68' wheel"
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
trap 'rm -f "$CTX"' EXIT INT TERM
FILES="pyproject.toml constraints.txt README.md emberswarm world agent trainer protocol scenarios deploy/Dockerfile deploy/healthcheck.sh"
if ls deploy/wheels/*.whl >/dev/null 2>&1; then FILES="$FILES deploy/wheels"; fi
# Deterministic tar (sorted names, fixed owner and mtime): its hash says whether anything changed.
# shellcheck disable=SC2086
tar -cf "$CTX" --sort=name --mtime=@0 --owner=0 --group=0 --numeric-owner \
    --exclude=__pycache__ --exclude='*.pyc' --exclude='*.egg-info' --exclude=protocol/_generated $FILES
BASE_ID=$(docker image inspect -f '{{.Id}}' "$BASE_IMAGE" 2>/dev/null || echo "$BASE_IMAGE")
HASH=$( { sha256sum < "$CTX"; echo "$BASE_ID $TRAIN ${TORCH_INDEX_URL:-} ${PIP_INDEX_URL:-}"; } | sha256sum | cut -c1-16)

if [ "$IF_CHANGED" = 1 ] && [ "$(docker image inspect -f '{{index .Config.Labels "emberswarm.context-hash"}}' "$IMAGE" 2>/dev/null || true)" = "$HASH" ]; then
    echo "build.sh: $IMAGE is up to date ($HASH)" >&2
    exit 0
fi
echo "build.sh: building $IMAGE from $BASE_IMAGE (torch=$TRAIN, context $HASH)" >&2
docker build -f deploy/Dockerfile -t "$IMAGE" \
    --build-arg BASE_IMAGE="$BASE_IMAGE" --build-arg WITH_TORCH="$TRAIN" \
    --build-arg TORCH_INDEX_URL="${TORCH_INDEX_URL:-}" --build-arg PIP_INDEX_URL="${PIP_INDEX_URL:-}" \
    --label emberswarm.context-hash="$HASH" --label emberswarm.base-image="$BASE_IMAGE" - < "$CTX"
docker image ls "$IMAGE"
