#!/bin/sh
# Mission secrets for compose, each readable by its owner only; refuses to overwrite (FORCE=1 does).
#   deploy/keygen.sh [FILE]          a fresh 32-byte MAVLink signing key (64 hex digits) for the `signing_key`
#                                    secret; default deploy/secrets/signing.key
#   deploy/keygen.sh --zenoh [DIR]   the router's logins, one per role of protocol/keys.py (ROLES): DIR/<role>.txt
#                                    holds "<role>:<password>" for the processes of that role, DIR/router.txt all
#                                    of them (the router's dictionary); default deploy/secrets/zenoh. The router
#                                    then lets each role put only on its own keys (protocol/acl.py).
# deploy/build.sh (through prepare.sh) calls this once for each when missing, and makes the containers run as
# their owner (deploy/.env), so they can read them. Copy the same files to every host of a multi-host mission
# (an agent host needs signing.key and zenoh/drone.txt; docs: deploy/README.md).
set -eu
ROLES="drone world trainer gcs viewer"
umask 077
random_hex() { od -An -tx1 -N"$1" /dev/urandom | tr -d ' \n'; }
refuse_existing() {
    if [ -e "$1" ] && [ "${FORCE:-0}" != 1 ]; then echo "keygen.sh: $1 exists (FORCE=1 overwrites)" >&2; exit 1; fi
}
if [ "${1:-}" = "--zenoh" ]; then
    DIR="${2:-$(dirname "$0")/secrets/zenoh}"
    refuse_existing "$DIR/router.txt"
    mkdir -p "$DIR"
    : > "$DIR/router.txt.tmp"
    for role in $ROLES; do
        line="$role:$(random_hex 24)"
        echo "$line" > "$DIR/$role.txt.tmp"
        mv "$DIR/$role.txt.tmp" "$DIR/$role.txt"
        echo "$line" >> "$DIR/router.txt.tmp"
    done
    mv "$DIR/router.txt.tmp" "$DIR/router.txt"
    echo "keygen.sh: wrote the router's logins in $DIR ($ROLES)" >&2
    exit 0
fi
FILE="${1:-$(dirname "$0")/secrets/signing.key}"
refuse_existing "$FILE"
mkdir -p "$(dirname "$FILE")"
random_hex 32 > "$FILE.tmp"
echo >> "$FILE.tmp"
mv "$FILE.tmp" "$FILE"
echo "keygen.sh: wrote $FILE" >&2
