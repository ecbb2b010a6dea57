#!/bin/sh
# Container health probes without network traffic or a Python start (cheap enough for a 2 s interval).
#   emberswarm-health listen PORT      a socket LISTENs on TCP PORT (the router)
#   emberswarm-health connected PORT   an ESTABLISHED TCP connection to remote PORT (a Zenoh client)
#   emberswarm-health file PATH        PATH exists and is not empty
# Only sh, printf, cat and grep are used (all Essential in Debian).
set -eu
case "${1:-}" in
    listen)
        P=$(printf '%04X' "$2")
        cat /proc/net/tcp /proc/net/tcp6 2>/dev/null | grep -Eq "^ *[0-9]+: [0-9A-F]+:$P [0-9A-F]+:[0-9A-F]{4} 0A " ;;
    connected)
        P=$(printf '%04X' "$2")
        cat /proc/net/tcp /proc/net/tcp6 2>/dev/null | grep -Eq "^ *[0-9]+: [0-9A-F]+:[0-9A-F]{4} [0-9A-F]+:$P 01 " ;;
    file)
        test -s "$2" ;;
    *)
        echo "usage: emberswarm-health listen PORT | connected PORT | file PATH" >&2; exit 2 ;;
esac
