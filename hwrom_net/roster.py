"""A society's signed roster, read with PyNaCl alone (robots never load x509).

The roster maps each member id to its class and its Ed25519 public key, and lists the revoked
ids. The society's Ed25519 key signs the canonical JSON of that body; a member pins the
society's public key (``society.pub``) and trusts no roster that it does not verify.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from nacl.exceptions import BadSignatureError
from nacl.signing import VerifyKey

#: member classes: what a certificate of each may do is the access-control table (``hwrom_net.acl``)
CLASSES = ("robot", "world", "router", "tool", "viewer")


def roster_body(body: dict) -> bytes:
    """The exact bytes the society's key signs: sorted keys, no spaces."""
    return json.dumps(body, sort_keys=True, separators=(",", ":")).encode()


@dataclass(frozen=True)
class Roster:
    """A verified roster. Build with :meth:`load` or :meth:`from_signed`."""

    body: dict

    @classmethod
    def from_signed(cls, signed: dict, society_pub_hex: str) -> "Roster":
        """Raises: ValueError: malformed, or the signature is not the society's."""
        try:
            body, sig = signed["body"], bytes.fromhex(signed["signature"])
            VerifyKey(bytes.fromhex(society_pub_hex.strip())).verify(roster_body(body), sig)
            members = body["members"]
            for mid, m in members.items():
                if m["class"] not in CLASSES or len(bytes.fromhex(m["ed25519"])) != 32:
                    raise ValueError(f"member {mid}")
            if not set(body["revoked"]) <= set(members):
                raise ValueError("revoked ids that are not members")
        except BadSignatureError:
            raise ValueError("roster signature does not verify against the society's key") from None
        except (KeyError, TypeError, AttributeError, ValueError) as exc:
            raise ValueError(f"malformed roster: {exc}") from None
        return cls(body)

    @classmethod
    def load(cls, path: Path, society_pub: Path) -> "Roster":
        """Raises: ValueError: a file is missing or unreadable, or the roster does not verify."""
        try:
            signed = json.loads(Path(path).read_text())
            pub = Path(society_pub).read_text()
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read roster {path}: {exc}") from None
        return cls.from_signed(signed, pub)

    @property
    def society(self) -> str:
        return self.body["society"]

    @property
    def version(self) -> int:
        return int(self.body["version"])

    def ids(self, cls: str | None = None, *, with_revoked: bool = False) -> list[str]:
        """Member ids (of one class if given), revoked ones left out unless asked for."""
        revoked = set(self.body["revoked"])
        return sorted(mid for mid, m in self.body["members"].items()
                      if (cls is None or m["class"] == cls) and (with_revoked or mid not in revoked))

    def class_of(self, mid: str) -> str | None:
        m = self.body["members"].get(mid)
        return m["class"] if m else None

    def is_revoked(self, mid: str) -> bool:
        return mid in self.body["revoked"]

    def verify_key(self, mid: str) -> VerifyKey | None:
        """The member's public key, or None for an unknown or revoked id."""
        m = self.body["members"].get(mid)
        if m is None or mid in self.body["revoked"]:
            return None
        return VerifyKey(bytes.fromhex(m["ed25519"]))
