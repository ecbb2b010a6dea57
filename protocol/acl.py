"""A Zenoh router's access control, derived from the key table: each role puts only on its own keys.

Defence in depth beside the MAVLink signature and the payload envelope (which every holder of the mission key
can make): a router with :func:`access_control` and user/password authentication lets a session put, answer
or declare a liveliness token only on the keys whose ``role`` (protocol.keys.KEYS) is its username's.  Every
identity may subscribe, query and receive under ``ember/*/**``.  Anything else is denied, silently: the router
drops the message (Zenoh 1.x ``access_control``, ``default_permission: "deny"``).

Credentials are files of ``user:password`` lines (deploy/keygen.sh --zenoh writes one per role and the
router's list of all of them).  :func:`credentials_config` turns one into the session's settings: a router
reads the whole file as its dictionary and applies the access control; a client or peer logs in as the
file's first line.  An empty file leaves both off.
"""

from __future__ import annotations

from pathlib import Path

from protocol import keys
from protocol.errors import ProtocolError

ENV_CREDENTIALS = "EMBERSWARM_ZENOH_CREDENTIALS"
QUERYABLE_KINDS = frozenset({keys.WORLD_JOIN, keys.WORLD_CONFIG})
MISSIONS = f"{keys.ROOT}/*"  # every mission of the router
EVERYONE_IN = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"]
EVERYONE_OUT = ["put", "delete", "reply", "query", "liveliness_token", "declare_subscriber", "declare_queryable",
                "declare_liveliness_subscriber"]


def _expr(k: keys.Key) -> str:
    return f"{MISSIONS}/{k.path.replace('{id}', '*')}"


def access_control() -> dict:
    """Zenoh's ``access_control`` section: per role, put / reply / token rights on its keys of KEYS."""
    rules = [{"id": "everyone_in", "permission": "allow", "flows": ["ingress"], "messages": EVERYONE_IN,
              "key_exprs": [f"{MISSIONS}/**"]},
             {"id": "everyone_out", "permission": "allow", "flows": ["egress"], "messages": EVERYONE_OUT,
              "key_exprs": [f"{MISSIONS}/**"]}]
    policies = []
    for role in keys.ROLES:
        mine = [k for k in keys.KEYS if k.role == role]
        rights = {"put": (["put", "delete"], [k for k in mine
                                              if k.kind not in QUERYABLE_KINDS and not k.kind.startswith("alive_")]),
                  "answer": (["declare_queryable", "reply"], [k for k in mine if k.kind in QUERYABLE_KINDS]),
                  "token": (["liveliness_token"], [k for k in mine if k.kind.startswith("alive_")])}
        ids = []
        for name, (messages, ks) in rights.items():
            if ks:
                ids.append(f"{role}_{name}")
                rules.append({"id": ids[-1], "permission": "allow", "flows": ["ingress"], "messages": messages,
                              "key_exprs": [_expr(k) for k in ks]})
        policies.append({"id": role, "rules": ["everyone_in", "everyone_out", *ids], "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": [{"id": role, "usernames": [role]} for role in keys.ROLES], "policies": policies}


def read_credentials(path: str | Path) -> list[tuple[str, str]]:
    """The ``user:password`` lines of a credentials file (blank lines skipped); ProtocolError naming the line."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ProtocolError("bad_config", f"cannot read the Zenoh credentials {str(path)!r}: {err}") from None
    out = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        user, sep, password = line.strip().partition(":")
        if not sep or not user or not password:
            raise ProtocolError("bad_config", f"{path}: line {n} is not user:password")
        out.append((user, password))
    return out


def credentials_config(mode: str, path: str | Path) -> dict:
    """The session settings of a credentials file for a session of ``mode`` ({} for an empty file)."""
    creds = read_credentials(path)
    if not creds:
        return {}
    if mode == "router":
        unknown = sorted({u for u, _ in creds} - set(keys.ROLES))
        if unknown:
            raise ProtocolError("bad_config", f"{path}: users {unknown} are no role of {list(keys.ROLES)}")
        return {"transport": {"auth": {"usrpwd": {"dictionary_file": str(path)}}}, "access_control": access_control()}
    user, password = creds[0]
    return {"transport": {"auth": {"usrpwd": {"user": user, "password": password}}}}
