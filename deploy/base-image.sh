#!/bin/sh
# Build a local base image from Debian's own packages, for hosts without an image registry.
#
#   deploy/base-image.sh [TAG]            # default TAG: emberswarm/base:bookworm
#   docker build -f deploy/Dockerfile --build-arg BASE_IMAGE=emberswarm/base:bookworm -t emberswarm:latest .
#
# It runs mmdebstrap (Debian 12 "bookworm": python3 is 3.11, matching constraints.txt) against the host's
# own apt sources (SOURCES, default /etc/apt/sources.list.d/debian.sources, deb822 or one-line format, or
# a mirror URL) and pipes the root file system as a tar stream into `docker import`. Nothing is pulled
# from a registry. Users with a registry never need this: the Dockerfile defaults to python:3.11-slim.
#
# Needs: mmdebstrap (installed here with apt-get when missing and run as root), docker, and root (or a
# working `unshare` mode).
# Environment: SOURCES, SUITE (bookworm), MODE (mmdebstrap --mode, default auto).
set -eu

TAG="${1:-emberswarm/base:bookworm}"
SUITE="${SUITE:-bookworm}"
SOURCES="${SOURCES:-/etc/apt/sources.list.d/debian.sources}"
MODE="${MODE:-auto}"
if [ ! -e "$SOURCES" ] && [ -e /etc/apt/sources.list ]; then
    SOURCES=/etc/apt/sources.list
fi
if ! command -v mmdebstrap >/dev/null; then
    # A fresh host: install it from Debian's packages when we may (root + apt), else say what is missing.
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "base-image.sh: installing mmdebstrap (apt-get)" >&2
        apt-get update -q >&2 && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends mmdebstrap >&2
    else
        echo "base-image.sh: mmdebstrap is not installed (apt-get install mmdebstrap)" >&2; exit 2
    fi
fi
command -v docker >/dev/null || { echo "base-image.sh: docker is not installed" >&2; exit 2; }

echo "base-image.sh: building $TAG from $SUITE ($SOURCES)" >&2
# --variant=apt: Essential packages + apt only; docs, man pages and locales are left out.
mmdebstrap --mode="$MODE" --variant=apt \
    --include=python3,python3-venv,python3-pip,ca-certificates,tzdata \
    --dpkgopt='path-exclude=/usr/share/man/*' \
    --dpkgopt='path-exclude=/usr/share/locale/*' \
    --dpkgopt='path-exclude=/usr/share/doc/*' \
    --dpkgopt='path-include=/usr/share/doc/*/copyright' \
    --customize-hook='rm -rf "$1"/var/lib/apt/lists/* "$1"/var/cache/apt/*.bin "$1"/var/log/*.log' \
    --format=tar \
    "$SUITE" - "$SOURCES" \
  | docker import \
        --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'ENV LANG=C.UTF-8' \
        --change 'CMD ["python3"]' \
        --message "emberswarm base: Debian $SUITE + python3 (mmdebstrap)" \
        - "$TAG"
docker image ls "$TAG"
