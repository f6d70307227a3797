"""A society's keystore: its certificate authority, one certificate per member, and a signed roster.

Layout of a keystore directory (private files 0600, the directory 0700)::

    society.json            the society's name
    ca.pem, ca.key          the society's CA (ECDSA P-256, PKCS8 PEM), which signs every certificate
    society.pub, society.key  the society's Ed25519 key (hex), which signs the roster
    roster.json             id -> class and Ed25519 public key, revoked ids, signed by society.key
    members/<id>/cert.pem, key.pem   the member's TLS certificate (CN = id) and its private key
    members/<id>/sign.key   the member's Ed25519 signing seed (hex)

Robots verify the roster with PyNaCl only (:mod:`hwrom_net.roster`); only this module and the
CLI's pre-flight check load x509. Every error a user can cause is a :class:`KeystoreError`
with a one-line message.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID
from nacl.signing import SigningKey

from hwrom_net.keys import check_ident
from hwrom_net.roster import CLASSES, Roster, roster_body

#: the tools every society has: two that may submit tasks and inject faults, one that only reads
DEFAULT_TOOLS = {"cli": "tool", "harness": "tool", "viewer": "viewer"}
VALID_DAYS = 365


class KeystoreError(Exception):
    """A keystore that cannot be made or used as asked; the message is one line."""


def _write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to a file that is 0600 from its first byte (never world-readable, even briefly)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)
    os.chmod(path, 0o600)


def _write_public(path: Path, data: bytes) -> None:
    path.write_bytes(data)
    os.chmod(path, 0o644)


def _name(cn: str, society: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, f"hwrom {society}"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


@dataclass(frozen=True)
class Member:
    id: str
    cls: str
    revoked: bool


class Keystore:
    """One society's keystore directory. Open an existing one with :meth:`open`, make one with :meth:`init`."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    # --- paths ----------------------------------------------------------------------
    @property
    def ca_cert(self) -> Path:
        return self.root / "ca.pem"

    @property
    def roster_path(self) -> Path:
        return self.root / "roster.json"

    @property
    def society_pub(self) -> Path:
        return self.root / "society.pub"

    def member_dir(self, mid: str) -> Path:
        return self.root / "members" / mid

    def cert(self, mid: str) -> Path:
        return self.member_dir(mid) / "cert.pem"

    def key(self, mid: str) -> Path:
        return self.member_dir(mid) / "key.pem"

    def sign_key(self, mid: str) -> Path:
        return self.member_dir(mid) / "sign.key"

    # --- making ----------------------------------------------------------------------
    @classmethod
    def init(cls, root: Path, society: str, robots: list[str] = (), *, with_defaults: bool = True) -> "Keystore":
        """Make a new keystore in ``root`` (which must not hold one) with the society's CA and roster key,
        a world, a router, the default tools, and one robot per id in ``robots``.

        Raises:
            KeystoreError: a bad society or id, or ``root`` already holds a keystore.
        """
        try:
            check_ident(society, "society")
        except ValueError as exc:
            raise KeystoreError(str(exc)) from None
        root = Path(root)
        if (root / "society.json").exists():
            raise KeystoreError(f"{root} already holds a keystore (society "
                                f"{json.loads((root / 'society.json').read_text())['society']})")
        root.mkdir(parents=True, exist_ok=True)
        os.chmod(root, 0o700)
        (root / "members").mkdir(exist_ok=True)
        ca_key = ec.generate_private_key(ec.SECP256R1())
        now = dt.datetime.now(dt.timezone.utc)
        ca = (x509.CertificateBuilder().subject_name(_name(f"{society} CA", society))
              .issuer_name(_name(f"{society} CA", society)).public_key(ca_key.public_key())
              .serial_number(x509.random_serial_number())
              .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=VALID_DAYS))
              .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
              .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                           content_commitment=False, key_encipherment=False, data_encipherment=False,
                                           key_agreement=False, encipher_only=False, decipher_only=False),
                             critical=True)
              .sign(ca_key, hashes.SHA256()))
        _write_public(root / "ca.pem", ca.public_bytes(serialization.Encoding.PEM))
        _write_private(root / "ca.key", _pem_key(ca_key))
        society_key = SigningKey.generate()
        _write_private(root / "society.key", society_key.encode().hex().encode())
        _write_public(root / "society.pub", society_key.verify_key.encode().hex().encode())
        _write_public(root / "society.json", json.dumps({"society": society}).encode())
        store = cls(root)
        store._save_roster({"society": society, "version": 0, "members": {}, "revoked": []})
        members = dict(DEFAULT_TOOLS, world="world", router="router") if with_defaults else {}
        for mid in robots:
            members[mid] = "robot"
        for mid, mcls in members.items():
            store.add(mid, mcls)
        return store

    @classmethod
    def open(cls, root: Path) -> "Keystore":
        """Raises: KeystoreError: ``root`` holds no keystore."""
        root = Path(root)
        if not (root / "society.json").is_file() or not (root / "roster.json").is_file():
            raise KeystoreError(f"{root} is not a keystore (no society.json; make one with `hwrom keys init`)")
        return cls(root)

    @property
    def society(self) -> str:
        return json.loads((self.root / "society.json").read_text())["society"]

    def add(self, mid: str, mcls: str = "robot") -> Member:
        """Issue a certificate and a signing key for a new member of class ``mcls``, and sign it into the roster.

        Raises:
            KeystoreError: a bad id or class, or the id is already a member (revoked ids are never reissued).
        """
        try:
            check_ident(mid, "id")
        except ValueError as exc:
            raise KeystoreError(str(exc)) from None
        if mcls not in CLASSES:
            raise KeystoreError(f"class {mcls!r} must be one of {', '.join(CLASSES)}")
        body = self._load_body()
        if mid in body["members"]:
            state = "revoked" if mid in body["revoked"] else "a member"
            raise KeystoreError(f"{mid} is already {state} of society {body['society']}")
        ca_key = serialization.load_pem_private_key((self.root / "ca.key").read_bytes(), None)
        ca = x509.load_pem_x509_certificate(self.ca_cert.read_bytes())
        key = ec.generate_private_key(ec.SECP256R1())
        now = dt.datetime.now(dt.timezone.utc)
        builder = (x509.CertificateBuilder().subject_name(_name(mid, body["society"])).issuer_name(ca.subject)
                   .public_key(key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(now - dt.timedelta(minutes=5))
                   .not_valid_after(now + dt.timedelta(days=VALID_DAYS))
                   .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True))
        # Every member may listen as well as connect (a router, a peer-mode robot), so every certificate
        # names loopback: the TLS server's name check needs it (ZENOH_NOTES, mTLS).
        builder = builder.add_extension(x509.SubjectAlternativeName(
            [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1")), x509.DNSName(mid)]),
            critical=False)
        cert = builder.sign(ca_key, hashes.SHA256())
        d = self.member_dir(mid)
        d.mkdir(parents=True, exist_ok=False)
        os.chmod(d, 0o700)
        _write_public(self.cert(mid), cert.public_bytes(serialization.Encoding.PEM))
        _write_private(self.key(mid), _pem_key(key))
        sign = SigningKey.generate()
        _write_private(self.sign_key(mid), sign.encode().hex().encode())
        body["members"][mid] = {"class": mcls, "ed25519": sign.verify_key.encode().hex()}
        self._save_roster(body)
        return Member(mid, mcls, False)

    def revoke(self, mid: str) -> Member:
        """Mark ``mid`` revoked in the signed roster and delete its private keys from this keystore.

        Raises:
            KeystoreError: ``mid`` is not a member, or is already revoked.
        """
        body = self._load_body()
        if mid not in body["members"]:
            raise KeystoreError(f"{mid} is not a member of society {body['society']}")
        if mid in body["revoked"]:
            raise KeystoreError(f"{mid} is already revoked")
        body["revoked"] = sorted(set(body["revoked"]) | {mid})
        self._save_roster(body)
        for path in (self.key(mid), self.sign_key(mid)):
            path.unlink(missing_ok=True)
        return Member(mid, body["members"][mid]["class"], True)

    def members(self) -> list[Member]:
        body = self._load_body()
        return [Member(mid, m["class"], mid in body["revoked"]) for mid, m in sorted(body["members"].items())]

    def roster(self) -> Roster:
        """The roster, its signature checked against ``society.pub``.

        Raises:
            KeystoreError: the roster's signature does not verify.
        """
        try:
            return Roster.load(self.roster_path, self.society_pub)
        except ValueError as exc:
            raise KeystoreError(str(exc)) from None

    # --- roster ----------------------------------------------------------------------
    def _load_body(self) -> dict:
        body = self.roster().body
        return {"society": body["society"], "version": body["version"], "members": dict(body["members"]),
                "revoked": list(body["revoked"])}

    def _save_roster(self, body: dict) -> None:
        key = SigningKey(bytes.fromhex((self.root / "society.key").read_text().strip()))
        body = dict(body, version=int(body["version"]) + 1)
        signed = key.sign(roster_body(body)).signature.hex()
        tmp = self.roster_path.with_suffix(".tmp")
        _write_public(tmp, json.dumps({"body": body, "signature": signed}, indent=1, sort_keys=True).encode())
        tmp.replace(self.roster_path)
