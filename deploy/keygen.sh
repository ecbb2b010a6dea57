#!/bin/sh
# Write a fresh 32-byte MAVLink signing key (64 hex digits) for compose's `signing_key` secret.
#   deploy/keygen.sh [FILE]     default deploy/secrets/signing.key; refuses to overwrite (FORCE=1 does)
# The file is readable by its owner only. deploy/build.sh calls this once when the default key is missing
# and makes the containers run as its owner (deploy/.env), so they can read it.
# Copy the same file to every host of a multi-host mission (docs: deploy/README.md).
set -eu
FILE="${1:-$(dirname "$0")/secrets/signing.key}"
if [ -e "$FILE" ] && [ "${FORCE:-0}" != 1 ]; then echo "keygen.sh: $FILE exists (FORCE=1 overwrites)" >&2; exit 1; fi
mkdir -p "$(dirname "$FILE")"
umask 077
od -An -tx1 -N32 /dev/urandom | tr -d ' \n' > "$FILE.tmp"
echo >> "$FILE.tmp"
mv "$FILE.tmp" "$FILE"
echo "keygen.sh: wrote $FILE" >&2
