#!/bin/sh
# What `docker-compose -f deploy/compose.yaml up` needs besides the image; deploy/build.sh runs it.
#   runs/                      the missions' output folder (RUNS_DIR's default)
#   deploy/secrets/signing.key generated once by keygen.sh when missing (mode 0600), kept for later missions
#   deploy/secrets/zenoh/      the router's logins, one per role (keygen.sh --zenoh), generated once likewise;
#                              compose's router then enforces who puts where (protocol/acl.py)
#   deploy/.env                EMBERSWARM_UID/GID = whoever runs this, the owner of the key and of runs/.
#                              Compose 1.28+ and v2 read it from deploy/ by themselves; exported variables
#                              override it; a deploy/.env without this script's first line is left alone.
set -eu
cd "$(dirname "$0")/.."
mkdir -p runs
[ -e deploy/secrets/signing.key ] || deploy/keygen.sh deploy/secrets/signing.key
[ -e deploy/secrets/zenoh/router.txt ] || deploy/keygen.sh --zenoh deploy/secrets/zenoh
marker="# written by deploy/prepare.sh"
if [ ! -e deploy/.env ] || [ "$(head -n1 deploy/.env)" = "$marker" ]; then
    printf '%s: the containers run as the user who built the images (owner of runs/ and the key)\nEMBERSWARM_UID=%s\nEMBERSWARM_GID=%s\n' \
        "$marker" "$(id -u)" "$(id -g)" > deploy/.env.tmp
    mv deploy/.env.tmp deploy/.env
fi
