"""Zenoh mutual TLS and access control of a secured society, built in one place.

Every secured process, router or client, gets its ``transport/link/tls`` block from
:func:`tls_pairs`; every router gets the society's access control from :func:`acl_config`,
generated from the signed roster: deny by default, and each member may write only under keys
that name it (``docs/security.md`` has the table). This module reads files and builds
configuration; it opens no session and loads no x509 (robots import it).

Traps this module exists for (``ZENOH_NOTES.md``, measured on 1.10.2): a rule without
``flows`` applies both ways, so a write rule would also stop delivery; an ACL without
``enabled: true`` is silently off; a denied put raises nothing in the client.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from .roster import Roster

#: every message kind Zenoh 1.10.2's access control knows
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")
#: what reading takes, for every member: subscribing, querying, watching tokens
READ_MESSAGES = ("declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query")

#: The policy table: what a certificate of each class may send into the router (ingress), as
#: (messages, key templates); ``{root}`` is ``hwrom/<society>``, ``{me}`` the certificate's CN.
#: Everything else a member sends is denied; every member may read (READ_MESSAGES, ingress) and
#: receive (ALL_MESSAGES, egress) anything under ``{root}/**``. A router may do everything.
WRITE_TABLE: dict[str, tuple[tuple[tuple[str, ...], tuple[str, ...]], ...]] = {
    "robot": (
        (("put",), ("{root}/bcast/{me}", "{root}/inbox/*/{me}", "{root}/tasks/status/{me}", "{root}/events/{me}",
                    "{root}/world/cmd/{me}", "{root}/world/body/{me}")),
        (("liveliness_token",), ("{root}/alive/{me}",)),
        (("declare_queryable", "reply"), ("{root}/org/{me}", "{root}/stats/{me}")),
    ),
    "world": (
        (("put",), ("{root}/world/sense/*", "{root}/world/snapshot", "{root}/world/events", "{root}/events/{me}")),
        (("liveliness_token",), ("{root}/world/alive",)),
        (("declare_queryable", "reply"), ("{root}/stats/{me}",)),
    ),
    "tool": (
        (("put",), ("{root}/tasks/submit/{me}", "{root}/inbox/*/{me}", "{root}/world/fault/*", "{root}/events/{me}")),
    ),
    "viewer": (),
    "router": ((ALL_MESSAGES, ("{root}/**",)),),
}


@dataclass(frozen=True)
class Identity:
    """One member's files in a keystore directory: what its Zenoh session presents and trusts."""

    keys_dir: Path
    member: str

    @property
    def ca(self) -> Path:
        return Path(self.keys_dir) / "ca.pem"

    @property
    def cert(self) -> Path:
        return Path(self.keys_dir) / "members" / self.member / "cert.pem"

    @property
    def key(self) -> Path:
        return Path(self.keys_dir) / "members" / self.member / "key.pem"

    @property
    def sign_key(self) -> Path:
        return Path(self.keys_dir) / "members" / self.member / "sign.key"

    def missing(self) -> list[Path]:
        """The files this identity needs that are not there (a revoked member has no key.pem)."""
        return [p for p in (self.ca, self.cert, self.key) if not p.is_file()]


def tls_pairs(ident: Identity, *, listen: bool) -> tuple[tuple[str, str], ...]:
    """``(key, json5 value)`` pairs for :class:`hwrom_net.transport.NetConfig.extra`: mutual TLS.

    A listener (a router) presents its certificate to whoever connects and asks for theirs; every
    process also presents it when it connects (a router linking to another router needs it too).
    """
    tls = {"root_ca_certificate": str(ident.ca.resolve()), "enable_mtls": True,
           "connect_certificate": str(ident.cert.resolve()), "connect_private_key": str(ident.key.resolve())}
    if listen:
        tls.update(listen_certificate=str(ident.cert.resolve()), listen_private_key=str(ident.key.resolve()))
    return tuple((f"transport/link/tls/{k}", json.dumps(v)) for k, v in sorted(tls.items()))


def acl_config(roster: Roster) -> dict:
    """The router's ``access_control`` block for the society in ``roster``; revoked ids are in no subject,
    so their certificates still connect (Zenoh reads no revocation list) and then get nothing."""
    root = f"hwrom/{roster.society}"
    members = roster.ids()
    rules: list[dict] = [
        {"id": "read", "messages": list(READ_MESSAGES), "flows": ["ingress"], "permission": "allow",
         "key_exprs": [f"{root}/**"]},
        {"id": "receive", "messages": list(ALL_MESSAGES), "flows": ["egress"], "permission": "allow",
         "key_exprs": [f"{root}/**"]},
    ]
    subjects: list[dict] = []
    policies: list[dict] = []
    if members:
        subjects.append({"id": "members", "cert_common_names": members})
        policies.append({"id": "members", "rules": ["read", "receive"], "subjects": ["members"]})
    for mid in members:
        own: list[str] = []
        for i, (messages, templates) in enumerate(WRITE_TABLE[roster.class_of(mid) or "viewer"]):
            rid = f"write-{mid}-{i}"
            rules.append({"id": rid, "messages": list(messages), "flows": ["ingress"], "permission": "allow",
                          "key_exprs": [t.format(root=root, me=mid) for t in templates]})
            own.append(rid)
        if own:
            subjects.append({"id": f"m-{mid}", "cert_common_names": [mid]})
            policies.append({"id": f"m-{mid}", "rules": own, "subjects": [f"m-{mid}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def router_pairs(ident: Identity, roster: Roster) -> tuple[tuple[str, str], ...]:
    """Mutual TLS and the society's access control for a router, as ``NetConfig.extra`` pairs."""
    return tls_pairs(ident, listen=True) + (("access_control", json.dumps(acl_config(roster))),)


def config_dict(pairs: tuple[tuple[str, str], ...]) -> dict:
    """Nest ``("a/b/c", json)`` pairs into a Zenoh JSON5 config document (for ``--zenoh-config`` files)."""
    out: dict = {}
    for key, value in pairs:
        node = out
        *path, last = key.split("/")
        for part in path:
            node = node.setdefault(part, {})
        node[last] = json.loads(value)
    return out


def write_config(path: Path, pairs: tuple[tuple[str, str], ...]) -> Path:
    """Write ``pairs`` as a Zenoh config file; it names key files by path and holds no key itself."""
    Path(path).write_text(json.dumps(config_dict(pairs), indent=1))
    return Path(path)
